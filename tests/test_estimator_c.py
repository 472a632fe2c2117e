"""The estimator and state-feedback trees of the generated C (issue 20 items 1-2): generate() of an
estimation problem (Nc = 0, a plant without input) is rm.Estimator (<prefix>estimate), on the host
in double to 1e-9 and on the Cortex-M4F under QEMU in float; scheme="mpc" is rm.MPCController
(<prefix>step_state)."""
import shutil

import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.codegen import target as ct


@pytest.fixture(scope="module")
def reactor():
    X, Y = rm.examples.batch_reactor_data(80, seed=0)
    return X, Y


@pytest.mark.parametrize("case", [dict(), dict(Ne=0, constrained=False), dict(arrival="adaptive")])
def test_estimator_double_equals_python(tmp_path, reactor, case):
    """80 steps of the batch reactor: |x_hat_C - x_hat_Py| <= 1e-9 at every step (measured: MHE
    x >= 0, EKF arrival 2.0e-13; the EKF 3.5e-12), same statuses and QP iterations."""
    _, Y = reactor
    p, _, xp = rm.examples.batch_reactor_case(**case)
    prefix = "br" + str(len(case)) + ("a" if case.get("arrival") else "") + "_"
    g = rm.codegen.generate(p, tmp_path / "gen", prefix=prefix, x_prior=xp, verbose=False)
    assert g.scheme == "estimator" and g.dims["nu"] == 0 and g.dims["Nc"] == 0
    assert "estimate(const" in (tmp_path / "gen" / f"{prefix}controller.h").read_text()
    c = g.build(build_dir=tmp_path / "build")
    assert isinstance(c, rm.codegen.binding.CEstimator)
    py = rm.Estimator(p, xp, solver=g.qp_solver, solver_options=g.solver_options)
    for k, y in enumerate(Y):
        xc, xq = c.step(y), py.step(y)
        np.testing.assert_allclose(xc, xq, atol=1e-9, rtol=0, err_msg=f"step {k}")
        assert c.last.status == py.last.status and c.last.qp_status == py.last.qp_status
        assert c.last.iterations == py.last.iterations
    np.testing.assert_allclose(c.arrival_weight, py.window.P_inv, rtol=1e-9, atol=1e-6)


def test_estimator_with_input_double_equals_python(tmp_path):
    """An estimator next to another controller: van der Pol (nu = 1) with u_applied given, held
    when omitted; C = Python to 1e-9 over 60 steps."""
    p = rm.examples.van_der_pol_problem(Ne=8, Nc=0, phi=1.0)
    g = rm.codegen.generate(p, tmp_path / "gen", prefix="vest_", verbose=False)
    c = g.build(build_dir=tmp_path / "build")
    py = rm.Estimator(p, np.zeros(2))
    x, rng = np.array([1.0, -0.5]), np.random.default_rng(1)
    for k in range(60):
        y = np.asarray(p.model.h(x)).ravel() + 0.01 * rng.standard_normal(1)
        ua = None if k % 7 == 3 or k == 0 else [np.sin(0.2 * k)]
        np.testing.assert_allclose(c.step(y, ua), py.step(y, ua), atol=1e-9, rtol=0,
                                   err_msg=f"step {k}")
        u = np.array([np.sin(0.2 * (k + 1))]) if k % 7 != 2 else py.last.u
        x = np.asarray(p.model.F(x, u)).ravel()


def test_estimator_m4_float_under_qemu(tmp_path, reactor):
    """The float estimator on the Cortex-M4F (QEMU): x_hat within 2e-3 of the Python estimator
    over 80 steps, no fallback."""
    for tool in ("arm-none-eabi-gcc", "qemu-system-arm"):
        assert shutil.which(tool), f"{tool} is required (CI installs it)"
    _, Y = reactor
    p, _, xp = rm.examples.batch_reactor_case()
    g = rm.codegen.generate(p, tmp_path / "gen", precision="float", prefix="brm_", x_prior=xp,
                            target="cortex-m4", verbose=False)
    res = ct.build_cortex_m4_firmware([g], tmp_path / "m4", [Y], [xp])
    ct.run_cortex_m4(res)
    r = res.controllers[0]
    py = rm.Estimator(p, xp, solver_options=g.solver_options)
    XP = np.array([py.step(y) for y in Y])
    assert len(r.u) == 80 and not np.any(r.status == 1)
    assert np.abs(r.u - XP).max() < 2e-3, np.abs(r.u - XP).max()


def test_mpc_tree_double_equals_python(tmp_path):
    """generate(..., scheme="mpc"): van der Pol regulated from (1.5, -1) by the C step_state,
    C = Python to 1e-9 over 60 steps (plant driven by the C input)."""
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    g = rm.codegen.generate(p, tmp_path / "gen", prefix="vmpc_", scheme="mpc", verbose=False)
    assert "step_state(const" in (tmp_path / "gen" / "vmpc_controller.h").read_text()
    c = g.build(build_dir=tmp_path / "build")
    py = rm.MPCController(p, solver_options=g.solver_options)
    x = np.array([1.5, -1.0])
    for k in range(60):
        uc, up = c.step(x), py.step(x)
        np.testing.assert_allclose(uc, up, atol=1e-9, rtol=0, err_msg=f"step {k}")
        assert c.last.status == py.last.status == "ok"
        x = np.asarray(p.model.F(x, uc)).ravel()
    assert np.abs(x).max() < 1e-3
    np.testing.assert_allclose(c.plan, py.plan, atol=1e-9)
    with pytest.raises(ValueError, match="scheme='mpc'"):
        rm.codegen.generate(rm.examples.batch_reactor_problem(), tmp_path / "x", scheme="mpc",
                            verbose=False)
