"""Timing budget: fit/verdict logic on synthetic counts, and deterministic counts of the
generated van der Pol step (callgrind on the host, QEMU icount on the Cortex-M4F).
Both fail, never skip, without valgrind / the arm toolchain (CI installs them)."""
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.codegen import budget


def test_fit_recovers_affine_model():
    it = np.array([10, 20, 30, 40, 25, 100])
    ins = 1_000_000 + 40_000 * it
    ins[2] += 5_000          # one step with a heavier fixed part
    f = budget.fit_counts(ins, it)
    assert abs(f["b"] - 40_000) < 200
    assert f["a_worst"] >= 1_000_000 + 5_000 - 1e-6 + (40_000 - f["b"]) * 30 - 1
    assert f["r2"] > 0.999


def test_verdict_pass_fail_and_suggestion():
    it = np.array([10, 20, 30, 40])
    ins = 1_000_000 + 40_000 * it
    # 168 MHz, CPI 1.5: 10 ms = 1.12e6 instructions
    rep = budget.verdict(ins, it, 168e6, 0.010, max_iter=500, cpi=(1.0, 1.5))
    assert not rep.passed and rep.margin < 0
    assert rep.bound_instructions == pytest.approx(1_000_000 + 40_000 * 500)
    assert rep.suggested_max_iter == 3      # floor((1.12e6 - 1e6) / 4e4)
    rep2 = budget.verdict(ins, it, 168e6, 0.2, max_iter=500)
    assert rep2.passed and rep2.margin > 0
    assert rep2.time_bound == pytest.approx(21e6 * 1.5 / 168e6)
    assert "PASS" in rep2.table() and "FAIL" in rep.table()
    with pytest.raises(ValueError, match="clock"):
        budget.verdict(ins, it, 0, 0.01, 10)
    with pytest.raises(ValueError, match="cpi"):
        budget.verdict(ins, it, 1e6, 0.01, 10, cpi=(2.0, 1.0))
    with pytest.raises(ValueError, match="max_iter"):
        budget.verdict(ins, it, 1e6, 0.01, 0)


def test_constant_iterations():
    rep = budget.verdict([5, 7, 6], [3, 3, 3], 1e6, 1.0, 10)
    assert rep.b == 0 and rep.a_worst == 7 and rep.passed


@pytest.fixture(scope="module")
def vdp():
    return rm.examples.van_der_pol_problem(Ne=10, Nc=10)


#: the example's replay: from x0 = (1.5, -1) u hits its bound and the rate limit
VDP_REPLAY = dict(x0=[1.5, -1.0], x_prior=[0.0, 0.0],
                  noise=(rm.sim.uniform_noise(0.0, 0.25), rm.sim.uniform_noise(0.0, 0.025)))


def test_host_counts_deterministic_and_within_budget(vdp, tmp_path):
    rp = budget.replay_measurements(vdp, steps=25, solver="osqp",
                                    solver_options=dict(rm.codegen.codegen_defaults("double"),
                                                        max_iter=500), **VDP_REPLAY)
    assert rp.ok and rp.y.shape == (25, 1) and rp.u.shape == (25, 1) and not rp.warnings
    r1 = budget.measure(vdp, "host", max_iter=500, Y=rp.y, x_prior=rp.x_prior,
                        build_dir=tmp_path / "a", qp_solver="osqp")
    r2 = budget.measure(vdp, "host", max_iter=500, Y=rp, build_dir=tmp_path / "b",
                        qp_solver="osqp")
    np.testing.assert_array_equal(r1["instructions"], r2["instructions"])
    np.testing.assert_array_equal(r1["iterations"], r2["iterations"])
    assert len(r1["instructions"]) == 25
    # stated budget: <= 30e6 instructions per step at max_iter = 500 (measured ~22e6 bound)
    rep = budget.verdict(r1["instructions"], r1["iterations"], 3e9, 0.1, 500, cpi=(0.3, 1.0))
    assert rep.bound_instructions <= 30e6
    # the fit: ~31k instructions per OSQP iteration (dense linsys; 40k with QDLDL); the
    # replay mixes shortcut steps (0 iterations) and 20-500-iteration steps, r^2 > 0.7 asserted
    assert rep.r2 > 0.7 and 20_000 < rep.b < 80_000
    assert rep.passed      # 3 GHz host, Ts = 0.1 s


def test_cortex_m4_counts_against_168mhz_budget(vdp, tmp_path):
    # stated budget: Ts = 0.1 s on a 168 MHz Cortex-M4F at CPI 1.5 -> 11.2e6 instructions
    rep = budget.check(vdp, "cortex-m4", clock=168e6, budget=0.1, max_iter=200, steps=40,
                       build_dir=tmp_path, qp_solver="osqp", **VDP_REPLAY)
    assert rep.precision == "float"
    assert rep.instructions_max <= 11.2e6
    assert rep.passed and rep.suggested_max_iter >= 200
    # the default cap (500) does not fit the bound: the verdict on the measured fit (its fixed
    # part and cost per iteration) priced at 500 iterations says FAIL, and suggests the same cap
    assert rep.a_worst + 500 * rep.b > 11.2e6 >= rep.a_worst + 200 * rep.b
    rep500 = budget.verdict([rep.a_worst, rep.a_worst + rep.b], [0, 1], 168e6, 0.1, 500)
    assert rep500.bound_instructions == pytest.approx(rep.a_worst + 500 * rep.b)
    assert not rep500.passed and rep500.margin < 0 and "FAIL" in rep500.table()
    assert rep500.suggested_max_iter == rep.suggested_max_iter < 500


def test_active_set_fit_prices_every_iteration_at_the_worst():
    # shortcut steps (0 iterations) and DAQP steps whose iterations cost 10k-20k on top of 100k
    ins, it = [50_000, 120_000, 160_000, 130_000], [0, 1, 3, 2]
    rep = budget.verdict(ins, it, 1e6, 1.0, 10, cpi=(1.0, 1.0), qp_solver="daqp")
    f = budget.fit_counts(ins[1:], it[1:])
    assert rep.b == pytest.approx(max((i - f["a"]) / n for i, n in zip(ins[1:], it[1:])))
    assert rep.b >= f["b"] and rep.a_worst == max(i - rep.b * n for i, n in zip(ins, it))
    assert rep.bound_instructions == pytest.approx(rep.a_worst + 10 * rep.b)
    assert "iter_limit" in rep.table() and "active set" in rep.table()
    with pytest.raises(ValueError, match="qp_solver"):
        budget.verdict(ins, it, 1e6, 1.0, 10, qp_solver="hpipm")


def test_cortex_m4_daqp_passes_10ms_at_the_default_cap(vdp, tmp_path):
    """Issue 11: the default generated step (DAQP) fits 10 ms at 168 MHz (CPI 1.5) with the
    iteration cap priced at the worst measured iteration; the replay never reaches the cap."""
    rep = budget.check(vdp, "cortex-m4", clock=168e6, budget=0.01, steps=60, build_dir=tmp_path,
                       **VDP_REPLAY)
    assert rep.qp_solver == "daqp" and rep.max_iter == budget.default_cap("daqp")
    assert rep.max_iter == rm.qp.DAQP_DEFAULTS["iter_limit"]
    assert rep.passed, rep.table()
    assert rep.hit_cap_steps == 0 and rep.nonok_steps == 0 and rep.iterations_max >= 1
    assert rep.instructions_max <= 1_500_000


def test_active_set_bound_from_the_measured_iteration_loop():
    # per step: total instructions, DAQP iterations and the instructions of DAQP's iteration loop
    ins, it, loop = [50_000, 120_000, 160_000, 130_000], [0, 1, 3, 2], [0, 9_000, 30_000, 16_000]
    rep = budget.verdict(ins, it, 1e6, 1.0, 10, cpi=(1.0, 1.0), qp_solver="daqp",
                         solver_instructions=loop)
    assert rep.b == 10_000                          # the dearest iterations: 30k over 3
    assert rep.a_worst == 130_000                   # fixed parts 50k, 111k, 130k, 114k
    assert rep.bound_instructions == 130_000 + 10 * 10_000
    with pytest.raises(ValueError, match="solver_instructions"):
        budget.verdict(ins, it, 1e6, 1.0, 10, qp_solver="daqp", solver_instructions=[0, 1, 2])
