"""The SQP loop of the structured path in generated C (``generate(qp_solver="riccati",
sqp_iterations=..., sqp_tol=...)``) against Python's ``SimultaneousController(solver="riccati",
sqp_iterations=..., sqp_tol=...)``, and what it is for: the unstable cubic (S02, Ne 30, Nc 70),
where one QP per step at the shifted nominal (the real-time iteration) lets the plant escape
once the estimate jumps with the measurement noise, and re-linearising at the QP's solution
holds it (docs/conditioning.md)."""
import sys
from pathlib import Path

import numpy as np
import pytest

import rtmhempc as rm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from sims import example1 as ex1  # noqa: E402

SQP = dict(sqp_iterations=3, sqp_tol=1e-3)


def _s02():
    p = rm.examples.cubic_problem("S02", Ne=30, Nc=70, x_bounds=ex1.S02_X_BOX)
    wmax, vsd = ex1.NOISE["S02"]
    return p, np.array([0.766]), np.array([ex1.S02_PRIOR]), wmax, vsd


def _loop(ctrl, p, x0, wmax, vsd, steps, seed=0, twin=None):
    """The S02 loop (``x+ = F(x, u) + Ts w``, ``w ~ U(0, wmax)``, ``y = x + N(0, vsd^2)``);
    returns the states, the step infos and, with ``twin``, its largest input/estimate gaps."""
    rng = np.random.default_rng(seed)
    x, xs, infos, gap = x0.astype(float), [x0.astype(float)], [], 0.0
    for _ in range(steps):
        y = x + rng.normal(0.0, vsd, 1)
        u = ctrl.step(y)
        infos.append(ctrl.last)
        if twin is not None:
            ut = twin.step(y)
            gap = max(gap, np.abs(u - ut).max(), np.abs(ctrl.x_hat - twin.x_hat).max())
            assert (twin.last.status, twin.last.iterations, twin.last.sqp_iterations) == \
                (ctrl.last.status, ctrl.last.iterations, ctrl.last.sqp_iterations)
        x = np.asarray(p.model.F(x, u), float).reshape(-1) + p.model.Ts * rng.uniform(0, wmax, 1)
        xs.append(x)
        if abs(x[0]) > ex1.DIVERGE_AT:
            break
    return np.array(xs)[:, 0], infos, gap


def test_c_sqp_equals_python(tmp_path):
    """Same QPs, iterations and QP counts per step; inputs and estimates to 1e-6 (measured
    ~1e-15)."""
    p, x0, xp, wmax, vsd = _s02()
    g = rm.codegen.generate(p, tmp_path / "g", prefix="sq_", x_prior=xp, qp_solver="riccati",
                            verbose=False, **SQP)
    c = g.build()
    c.reset(xp, None)
    py = rm.SimultaneousController(p, xp, solver="riccati", **SQP)
    _, infos, gap = _loop(py, p, x0, wmax, vsd, 30, twin=c)
    assert gap < 1e-6
    assert max(i.sqp_iterations for i in infos) == 3   # the loop ran, in both
    assert all(i.status == "ok" for i in infos)


def test_relinearising_holds_the_cubic_the_real_time_iteration_loses(tmp_path):
    """Seed 0: with one QP per step the plant escapes (|x| > 2 within 20 steps); with the SQP
    loop the same noise is regulated over 200 steps (tail RMS <= 0.3), every step ok."""
    p, x0, xp, wmax, vsd = _s02()
    out = {}
    for name, kw in (("rti", {}), ("sqp", SQP)):
        g = rm.codegen.generate(p, tmp_path / name, prefix=f"{name}_", x_prior=xp,
                                qp_solver="riccati", verbose=False, **kw)
        c = g.build()
        c.reset(xp, None)
        out[name] = _loop(c, p, x0, wmax, vsd, 200)
    x, _, _ = out["rti"]
    assert abs(x[-1]) > ex1.DIVERGE_AT and len(x) < 25
    x, infos, _ = out["sqp"]
    assert len(x) == 201 and np.abs(x).max() <= 1.0
    assert np.sqrt(np.mean(x[-50:] ** 2)) <= ex1.REG_RMS
    assert all(i.status == "ok" for i in infos)
    counts = [i.sqp_iterations for i in infos]
    assert min(counts) < 3 and max(counts) == 3           # converged steps and capped ones


def test_float_sqp_is_close_to_double_python(tmp_path):
    """Float C within 5e-3 of double Python on the input, every step ok, at Nc = 20 (Nc = 70
    in float, one QP per step: the next test)."""
    p, x0, xp, wmax, vsd = _s02()
    p = p.replace(Nc=20)
    g = rm.codegen.generate(p, tmp_path / "g", precision="float", prefix="sqf_", x_prior=xp,
                            qp_solver="riccati", verbose=False, **SQP)
    c = g.build()
    c.reset(xp, None)
    py = rm.SimultaneousController(p, xp, solver="riccati", **SQP)
    rng = np.random.default_rng(1)
    x = x0.astype(float)
    for _ in range(15):
        y = x + rng.normal(0.0, vsd, 1)
        up, uc = py.step(y), c.step(y)
        assert np.abs(up - uc).max() < 5e-3 and c.last.status == "ok"
        x = np.asarray(p.model.F(x, up), float).reshape(-1)


def test_float_long_unstable_horizon_passes_the_reach_check(tmp_path):
    """The float structured tree of cubic S02 at Nc = 70, one QP per step: every step ok and
    within 5e-3 of double Python. The reach check reads the multistage QP's own node states: a
    rollout of z through 100 linearised stages of the unstable cubic amplified float round-off
    past the box, and 14 of 15 steps fell back (6c61ca5)."""
    p, x0, xp, wmax, vsd = _s02()
    g = rm.codegen.generate(p, tmp_path / "g", precision="float", prefix="sql_", x_prior=xp,
                            qp_solver="riccati", verbose=False)
    c = g.build()
    c.reset(xp, None)
    py = rm.SimultaneousController(p, xp, solver="riccati")
    rng = np.random.default_rng(1)
    x = x0.astype(float)
    for _ in range(15):
        y = x + rng.normal(0.0, vsd, 1)
        up, uc = py.step(y), c.step(y)
        assert c.last.status == "ok" and py.last.status == "ok", (c.last, py.last)
        assert np.abs(up - uc).max() < 5e-3
        x = np.asarray(p.model.F(x, up), float).reshape(-1)


def test_refusals(tmp_path):
    vdp = rm.examples.van_der_pol_problem()
    with pytest.raises(ValueError, match="sqp_iterations=2.*qp_solver='riccati'"):
        rm.codegen.generate(vdp, tmp_path / "a", qp_solver="daqp", sqp_iterations=2,
                            verbose=False)
    with pytest.raises(ValueError, match="sqp_iterations=2.*scheme='simultaneous'"):
        rm.codegen.generate(vdp, tmp_path / "b", qp_solver="riccati", sqp_iterations=2,
                            scheme="independent", verbose=False)
    with pytest.raises(ValueError, match="sqp_tol"):
        rm.codegen.generate(vdp, tmp_path / "c", qp_solver="riccati", sqp_iterations=2,
                            sqp_tol=-1.0, verbose=False)
    with pytest.raises(ValueError, match="sqp_iterations"):
        rm.codegen.generate(vdp, tmp_path / "d", qp_solver="riccati", sqp_iterations=0,
                            verbose=False)


def test_c_sqp_with_input_blocks_equals_python(tmp_path):
    """Held inputs (``u_blocks``): each re-linearisation starts from the plan per stage, every
    block's input held (measured 1.5e-14)."""
    p = rm.examples.van_der_pol_problem(3.0, Ne=10, Nc=10, u_blocks=[2, 3, 5])
    kw = dict(sqp_iterations=3, sqp_tol=1e-6)
    g = rm.codegen.generate(p, tmp_path / "g", prefix="sqb_", qp_solver="riccati",
                            verbose=False, **kw)
    c = g.build()
    c.reset([0.0, 0.0], None)
    py = rm.SimultaneousController(p, [0.0, 0.0], solver="riccati", **kw)
    x, rng = np.array([1.5, -1.0]), np.random.default_rng(0)
    for _ in range(20):
        y = np.atleast_1d(p.model.h(x)).astype(float).ravel() + rng.uniform(0, 0.025, 1)
        up, uc = py.step(y), c.step(y)
        assert np.abs(up - uc).max() < 1e-6 and np.abs(py.x_hat - c.x_hat).max() < 1e-6
        assert py.last.sqp_iterations == c.last.sqp_iterations > 1
        x = np.asarray(p.model.F(x, up), float).ravel()
