"""The structured path in generated C (``generate(qp_solver="riccati")``, runtime/rtm_riccati.c)
against Python's ``solver="riccati"``: closed loops equal to 1e-6 in double (measured 5e-14),
float close (1e-3 against double Python); noise channels and input blocks; the independent
scheme; softened steps; static memory linear in the horizon; the refusals; the default rule;
the Cortex-M4F trees under QEMU."""
import sys
from pathlib import Path

import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.codegen.size import estimate, riccati_workspace
from rtmhempc.stages import STRUCTURED_N, STRUCTURED_NX, default_solver

sys.path.insert(0, str(Path(__file__).resolve().parent / "data"))
import quadrotor12  # noqa: E402


def _side_by_side(problem, c, py, x0, xp, steps):
    c.reset(xp, None)
    x = np.asarray(x0, float)
    du, dx, infos = [], [], []
    for _ in range(steps):
        y = np.asarray(problem.model.h(x), float).reshape(-1)
        up, uc = py.step(y), c.step(y)
        du.append(np.abs(up - uc).max())
        dx.append(np.abs(py.x_hat - c.x_hat).max())
        infos.append((py.last, c.last))
        x = np.asarray(problem.model.F(x, up), float).reshape(-1)
    return np.array(du), np.array(dx), infos


CASES = {"vdp": lambda: (rm.examples.van_der_pol_problem(), [1.5, -1.0], [0.0, 0.0]),
         "rotating masses": rm.examples.rotating_masses_case}


@pytest.mark.parametrize("name", sorted(CASES))
def test_c_closed_loop_equals_python(name, tmp_path):
    p, x0, xp = CASES[name]()
    g = rm.codegen.generate(p, tmp_path / "g", prefix="rc_", x_prior=xp, qp_solver="riccati",
                            verbose=False)
    assert g.qp_solver == "riccati" and not (g.out_dir / "daqp").exists() \
        and not (g.out_dir / "osqp").exists()
    py = rm.SimultaneousController(p, xp, solver="riccati")
    du, dx, infos = _side_by_side(p, g.build(), py, x0, xp, 30)
    assert du.max() < 1e-6 and dx.max() < 1e-6
    assert [i.iterations for i, _ in infos] == [i.iterations for _, i in infos]
    assert any(i.iterations > 0 for i, _ in infos)      # the interior point ran in C too


G_VDP = np.array([[0.3], [1.0]])
#: noise channels (nw = 1, its box), input blocks with a rate weight and a rate box
VDP_GB = dict(G=G_VDP, Qe=50.0, w_bounds=(-0.3, 0.3), u_blocks=[1, 1, 3, 3], Rd=2.0,
              du_bounds=(-0.5, 0.5))


@pytest.mark.parametrize("scheme", ["simultaneous", "independent"])
def test_c_noise_channels_and_blocks_equal_python(scheme, tmp_path):
    """G and u_blocks on the structured path: double C = Python to 1e-6 in a closed loop
    (measured 7e-12), the same interior-point iterations, bounds active."""
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=6, Nc=8).replace(**VDP_GB)
    x0, xp = [1.5, -1.0], [0.0, 0.0]
    g = rm.codegen.generate(p, tmp_path / "g", prefix="rgb_", x_prior=xp, qp_solver="riccati",
                            scheme=scheme, verbose=False)
    cls = rm.SimultaneousController if scheme == "simultaneous" else rm.IndependentController
    py = cls(p, xp, solver="riccati")
    du, dx, infos = _side_by_side(p, g.build(), py, x0, xp, 30)
    assert du.max() < 1e-6 and dx.max() < 1e-6
    assert [i.iterations for i, _ in infos] == [i.iterations for _, i in infos]
    assert any(i.iterations > 0 for i, _ in infos)
    plan = py.plan                             # held within each block
    assert np.all(plan[2:5] == plan[2]) and np.all(plan[5:] == plan[5])


@pytest.mark.parametrize("precision,tol", [("double", 1e-6), ("float", 1e-3)])
def test_c_quadrotor_with_channels_and_blocks(precision, tmp_path, tol):
    """The quadrotor with noise on its 6 velocity and rate states and six input blocks: C =
    Python to 1e-6 in double (measured 4e-14), 1e-3 in float against double Python
    (measured 1.3e-5), every step ok."""
    p, x0, xp = rm.examples.quadrotor_case(noise="velocities", u_blocks=[1, 1, 2, 3, 4, 4])
    g = rm.codegen.generate(p, tmp_path / "g", prefix="qgb_", x_prior=xp, qp_solver="riccati",
                            precision=precision, verbose=False)
    py = rm.SimultaneousController(p, xp, solver="riccati")
    du, dx, infos = _side_by_side(p, g.build(), py, x0, xp, 25)
    assert du.max() < tol and dx.max() < tol
    assert all(c.status == "ok" for _, c in infos)
    assert any(i.iterations > 0 for i, _ in infos)


def test_c_float_is_close_to_double_python(tmp_path):
    p, x0, xp = CASES["vdp"]()
    g = rm.codegen.generate(p, tmp_path / "g", precision="float", prefix="rcf_", x_prior=xp,
                            qp_solver="riccati", verbose=False)
    py = rm.SimultaneousController(p, xp, solver="riccati")
    du, dx, infos = _side_by_side(p, g.build(), py, x0, xp, 30)
    assert du.max() < 1e-3 and all(c.status == "ok" for _, c in infos)


def test_c_independent_scheme_equals_python(tmp_path):
    p, x0, xp = CASES["vdp"]()
    g = rm.codegen.generate(p, tmp_path / "g", prefix="rci_", x_prior=xp, qp_solver="riccati",
                            scheme="independent", verbose=False)
    py = rm.IndependentController(p, xp, solver="riccati")
    du, dx, _ = _side_by_side(p, g.build(), py, x0, xp, 25)
    assert du.max() < 1e-6 and dx.max() < 1e-6


def test_c_softened_steps_equal_python(tmp_path):
    """An infeasible hard QP (a V box no state in X explains): both solve the softened stage QP
    (V slacks in the residual) and report it."""
    p = rm.examples.van_der_pol_problem(Ne=5, Nc=5, x_bounds=([-0.5, -0.5], [0.5, 0.5]),
                                        v_bounds=([-0.1], [0.1]))
    g = rm.codegen.generate(p, tmp_path / "g", prefix="rcs_", qp_solver="riccati",
                            verbose=False)
    c = g.build()
    c.reset([0.0, 0.0], None)
    py = rm.SimultaneousController(p, [0.0, 0.0], solver="riccati")
    for y in (0.3, 0.9, 1.2, 0.2):
        up, uc = py.step([y]), c.step([y])
        assert py.last.status == c.last.status
        assert np.abs(up - uc).max() < 1e-6
        assert abs(py.last.violation - c.last.violation) < 1e-6
    assert c.last.status == "softened" and "qp_infeasible" in c.last.faults


def test_static_ram_grows_linearly_with_the_horizon(tmp_path):
    """The 12-state plant's M4F float tree: the structured path's RAM at Ne = Nc = 40 is at most
    2.3 times the one at 20 (the dense path: ~3.9)."""
    ram = {}
    for N in (20, 40):
        p, _, xp = quadrotor12.make(Ne=N, Nc=N)
        g = rm.codegen.generate(p, tmp_path / f"q{N}", precision="float", prefix=f"q{N}_",
                                qp_solver="riccati", target="cortex-m4", verbose=False)
        est = estimate(g, "cortex-m4")
        ram[N] = est.ram_bytes
        # the size module's formula of the stage workspace is what the preprocessed tree holds
        formula, text = riccati_workspace(g, 4)
        assert abs(formula - est.by_file["runtime/rtm_riccati.c"][".bss"]) <= 0.01 * formula
        assert "stage workspace" in est.note and f"N+1 = {2 * N + 1}" in text
    assert ram[40] / ram[20] <= 2.3


def test_refusals(tmp_path):
    p = rm.examples.van_der_pol_problem(Ne=3, Nc=4, disturbance="worst_case", Qwc=1e6)
    with pytest.raises(ValueError, match="riccati.*worst_case"):
        rm.codegen.generate(p, tmp_path / "g", qp_solver="riccati", verbose=False)
    with pytest.raises(ValueError, match="iter_limit"):
        rm.codegen.generate(rm.examples.van_der_pol_problem(), tmp_path / "h",
                            qp_solver="riccati", solver_options=dict(iter_limit=0), verbose=False)


def test_default_rule_keeps_the_small_examples_dense(tmp_path):
    for p in (rm.examples.van_der_pol_problem(), rm.examples.cubic_problem("S02", Ne=30, Nc=20),
              rm.examples.cart_pole_case()[0]):
        assert default_solver(p) == default_solver(p, generated=True) == "daqp"
    masses = rm.examples.rotating_masses_case()[0]                     # nx = 8
    assert default_solver(masses) == "daqp" and default_solver(masses, generated=True) == "riccati"
    for p in (rm.examples.cart_pole_case(Nc=60)[0],                     # Ne + Nc = 70
              rm.examples.cubic_problem("S02", Ne=30, Nc=70)):
        assert default_solver(p) == default_solver(p, generated=True) == "riccati"
    # noise channels and input blocks take the structured path too: the 12-state quadrotor's
    # generated tree by the nx rule (its dense RAM, 535 460 B on the M4F, exceeds 192 KiB)
    qgb = rm.examples.quadrotor_case(noise="velocities", u_blocks=[1, 1, 2, 3, 4, 4])[0]
    assert default_solver(qgb) == "daqp" and default_solver(qgb, generated=True) == "riccati"
    wc = rm.examples.van_der_pol_problem(Ne=30, Nc=40, disturbance="worst_case", Qwc=1e9)
    assert default_solver(wc, generated=True) == "daqp"
    assert STRUCTURED_NX == 8 and STRUCTURED_N == 60
    c = rm.SimultaneousController(rm.examples.cart_pole_case(Nc=60)[0],
                                  rm.examples.cart_pole_case()[2])
    assert c.qp_solver == "riccati"
    g = rm.codegen.generate(masses, tmp_path / "g", prefix="rmd_", verbose=False)
    assert g.qp_solver == "riccati"


def test_m4_float_cart_pole_structured_fits_with_the_softened_qp(tmp_path):
    """The cart-pole (Ne 10, Nc 15), float on the Cortex-M4F under QEMU, structured path with the
    softened QP on: no fallback, within 1e-3 of double Python, flash <= 128 KiB, RAM (data + bss
    + stack) <= 96 KiB (measured 45 160 B flash, 71 620 B RAM, 1.73 M instructions worst)."""
    import shutil

    import rtmhempc.codegen.target as ct

    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None:
        pytest.fail("arm-none-eabi-gcc and qemu-system-arm are required for the Cortex-M4 "
                    "tests (apt: gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    p, x0, xp = rm.examples.cart_pole_case()
    g = rm.codegen.generate(p, tmp_path / "gen", precision="float", prefix="cps_", x_prior=xp,
                            target="cortex-m4", qp_solver="riccati", verbose=False)
    assert g.soften
    cl = ct.record_closed_loop(p, x0, xp, 80, solver_options=g.solver_options, solver="riccati",
                               noise=(None, rm.sim.uniform_noise(-0.005, 0.005)))
    res = ct.build_cortex_m4(g, tmp_path / "m4", cl.y, xp)
    ct.run_cortex_m4(res, 1, "float")
    rep = res.report(cl.u)
    assert rep["steps"] == 80 and rep["fallback_steps"] == 0, rep
    assert rep["max_abs_u_diff"] <= 1e-3, rep
    assert res.flash_bytes <= 128 * 1024 and res.ram_bytes <= 96 * 1024, res.sections


def test_m4_float_quadrotor_channels_and_blocks_structured(tmp_path):
    """The must-show tree: the quadrotor with noise on its 6 velocity/rate states (G) and
    u_blocks = [1, 1, 2, 3, 4, 4], float on the Cortex-M4F under QEMU with generate's default
    (the structured path: nx >= STRUCTURED_NX), softened QP on: no fallback, the double Python
    twin's inputs to 1e-3 (measured 7e-6), flash <= 512 KiB (measured 78 304 B), RAM (data +
    bss + stack) <= 192 KiB (measured 194 768 B; the dense path needs 535 460 B)."""
    import shutil

    import rtmhempc.codegen.target as ct

    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None:
        pytest.fail("arm-none-eabi-gcc and qemu-system-arm are required for the Cortex-M4 "
                    "tests (apt: gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    p, x0, xp = rm.examples.quadrotor_case(noise="velocities", u_blocks=[1, 1, 2, 3, 4, 4])
    g = rm.codegen.generate(p, tmp_path / "gen", precision="float", prefix="qgm_", x_prior=xp,
                            target="cortex-m4", verbose=False)
    assert g.qp_solver == "riccati" and g.soften
    cl = ct.record_closed_loop(p, x0, xp, 40, solver_options=g.solver_options, solver="riccati",
                               noise=(None, rm.sim.uniform_noise(-0.01, 0.01)))
    res = ct.build_cortex_m4(g, tmp_path / "m4", cl.y, xp)
    ct.run_cortex_m4(res, p.model.nu, "float", timeout=1200)
    rep = res.report(cl.u)
    assert rep["steps"] == 40 and rep["fallback_steps"] == 0, rep
    assert rep["max_abs_u_diff"] <= 1e-3, rep
    assert res.flash_bytes <= 512 * 1024 and res.ram_bytes <= 192 * 1024, res.sections


def test_runtime_bounds_on_the_structured_path(tmp_path):
    """The run-time bounds schedule of tests/test_bounds.py (u tightened, the rate, a state box
    the state violates: softened, everything back): the structured path follows it as the dense
    one in Python (1e-6 in u, same statuses) and its C as its Python (1e-9)."""
    from test_bounds import _run, _vdp

    p = _vdp(x_bounds=([-5, -5], [5, 5]))
    ud, Sd = _run(rm.SimultaneousController(p, [0.0, 0.0], solver="daqp"), p)
    ur, Sr = _run(rm.SimultaneousController(p, [0.0, 0.0], solver="riccati"), p)
    assert Sd == Sr and "softened" in Sr
    np.testing.assert_allclose(ur, ud, atol=1e-6, rtol=0)
    g = rm.codegen.generate(p, tmp_path / "gen", prefix="rb_", qp_solver="riccati",
                            verbose=False)
    uc, Sc = _run(g.build(build_dir=tmp_path / "build"), p)
    assert Sc == Sr
    np.testing.assert_allclose(uc, ur, atol=1e-9, rtol=0)
