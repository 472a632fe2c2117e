"""Closed-loop behaviour: SQP-iterated LTV equals the NLP; regulation with bounds held."""
import numpy as np
import pytest

import rtmhempc as rm

from conftest import TIGHT_OSQP, vdp_noise


@pytest.mark.parametrize("eps,solver", [(0.1, "daqp"), (1.0, "daqp"), (1.0, "osqp")])
def test_iterated_ltv_equals_nlp_step_by_step(eps, solver):
    p = rm.examples.van_der_pol_problem(eps=eps, Ne=6, Nc=8)
    sqp = rm.SimultaneousController(p, [0, 0], sqp_iterations=40, sqp_tol=1e-11, solver=solver,
                                    solver_options=TIGHT_OSQP if solver == "osqp" else None)
    nlp = rm.NLPController(p, [0, 0], ipopt_options=dict(tol=1e-12))
    rng = np.random.default_rng(1)
    x, u_prev = np.array([1.5, -1.0]), None
    for k in range(40):
        y = np.asarray(p.model.h(x)).ravel() + rng.uniform(0, 0.025, 1)
        u = sqp.step(y)
        un = nlp.step(y, u_applied=u_prev)   # the same applied inputs: the same problem every step
        assert sqp.last.status == "ok" and nlp.last.status == "ok"
        np.testing.assert_allclose(u, un, atol=1e-5, err_msg=f"u at step {k}")
        np.testing.assert_allclose(sqp.x_hat, nlp.x_hat, atol=1e-5, err_msg=f"x_hat at step {k}")
        np.testing.assert_allclose(sqp.last.cost_estimation, nlp.last.cost_estimation, rtol=1e-5, atol=1e-8)
        u_prev = u
        x = np.asarray(p.model.F(x, u)).ravel() + 0.1 * rng.uniform(0, 0.25, 2)


def _check_bounds(p, r):
    # inputs are projected onto U and dU exactly; states hold to the QP tolerance
    assert np.all(np.abs(r.u) <= 5 + 1e-12)
    du = np.diff(np.vstack([np.zeros((1, 1)), r.u]), axis=0)
    assert np.all(np.abs(du) <= 2 + 1e-12)
    assert np.all(np.abs(r.x) <= 5 + 1e-4)


@pytest.mark.parametrize("eps", [0.1, 1.0, 3.0])
@pytest.mark.parametrize("controller", [rm.SimultaneousController, rm.IndependentController])
def test_van_der_pol_regulates(eps, controller):
    p = rm.examples.van_der_pol_problem(eps=eps, Ne=10, Nc=10)
    w, v = vdp_noise()
    r = rm.closed_loop(controller(p, x_prior=[0.0, 0.0]), [1.5, -1.0], 150, w=w, v=v, seed=3)
    assert all(i.status == "ok" for i in r.info)
    _check_bounds(p, r)
    # regulated: the last 50 samples stay near the origin (noise is U(0, 0.25) on the rate)
    assert np.max(np.abs(r.x[-50:])) < 0.5
    # estimate converges from the wrong prior
    err = np.abs(r.x[:-1] - r.x_hat)
    assert err[:3].max() > 0.5
    assert err[-50:].max() < 0.2


@pytest.mark.parametrize("controller", [rm.SimultaneousController, rm.IndependentController])
@pytest.mark.parametrize("x0", [0.766, -0.766])
def test_cubic_regulates(controller, x0):
    p = rm.examples.cubic_problem("S01", Ne=10, Nc=20)
    r = rm.closed_loop(controller(p, x_prior=[-2.5]), [x0], 100,
                       w=rm.sim.uniform_noise(0, 0.01), v=lambda g, n: g.normal(0, 0.02, n), seed=0)
    assert all(i.status == "ok" for i in r.info)
    assert np.all(np.abs(r.u) <= 2.5 + 1e-12)
    assert np.all(np.abs(r.x) <= 0.8 + 1e-4)
    assert np.max(np.abs(r.x[-30:])) < 0.05
    assert np.max(np.abs(r.x[-30:, 0] - r.x_hat[-30:, 0])) < 0.08


def test_reset_restarts_identically(vdp_problem):
    c = rm.SimultaneousController(vdp_problem, [0.0, 0.0])
    ys = [[0.2], [0.25], [0.3], [0.1]]
    first = [c.step(y) for y in ys]
    c.reset()
    again = [c.step(y) for y in ys]
    np.testing.assert_allclose(first, again, atol=1e-9)
    c.reset(x_prior=[1.0, 1.0])
    assert np.allclose(c.x_hat, [1.0, 1.0]) and c.last is None


def test_qpsolvers_backend_matches_osqp(vdp_problem):
    w, v = vdp_noise()
    tight = rm.SimultaneousController(vdp_problem, [0, 0], solver="osqp", solver_options=TIGHT_OSQP)
    other = rm.SimultaneousController(vdp_problem, [0, 0], solver="clarabel",
                                     solver_options=dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10))
    r1 = rm.closed_loop(tight, [1.5, -1.0], 30, w=w, v=v, seed=2)
    r2 = rm.closed_loop(other, [1.5, -1.0], 30, w=w, v=v, seed=2)
    np.testing.assert_allclose(r1.u, r2.u, atol=1e-5)


def test_step_info_reports(vdp_problem):
    c = rm.SimultaneousController(vdp_problem, [0.0, 0.0])
    c.step([0.3])
    info = c.last
    assert info.k == 0 and info.status == "ok" and info.qp_status == "solved"
    assert info.iterations > 0 and info.solve_time > 0 and info.step_time >= info.solve_time
    assert np.isfinite(info.cost_estimation) and np.isfinite(info.cost_control)
    assert c.plan.shape == (vdp_problem.Nc, 1)
    np.testing.assert_allclose(c.plan[0], info.u)


def test_independent_uses_two_qps(vdp_problem):
    c = rm.IndependentController(vdp_problem, [0.0, 0.0])
    c.step([0.3])
    assert c.last.sqp_iterations == 2


def test_nonfinite_measurement_is_dropped_not_fatal(vdp_problem):
    c = rm.SimultaneousController(vdp_problem, [0.0, 0.0])
    for y in ([0.3], [np.nan], [np.inf], [0.2]):
        u = c.step(y)
        assert np.all(np.isfinite(u)) and abs(u[0]) <= 5
    assert c.last.status == "ok"


def test_osqp_refusing_the_data_is_a_failed_solve_not_an_exception(vdp_problem):
    from rtmhempc.condense import Condenser
    from rtmhempc.qp import OSQPBackend

    cond = Condenser(vdp_problem)
    qp = cond.build(0, np.zeros(2), np.zeros((0, 2)), np.zeros((vdp_problem.Nc, 1)), np.zeros((1, 1)),
                    np.zeros((0, 1)), np.zeros(2), np.eye(2), np.zeros(1))
    be = OSQPBackend(cond)
    assert be.solve(qp).ok
    qp.l[0], qp.u[0] = 1.0, -1.0          # l > u: OSQP refuses the update
    res = be.solve(qp)
    assert res.status == "failed" and not res.ok


def test_steps_import_nothing():
    """Everything a step needs is loaded at construction: a lazy import in the step path made
    the first step ~75 ms (scipy's LAPACK); the real-time loop would miss its first deadline."""
    import subprocess
    import sys
    code = ("import sys, warnings; warnings.simplefilter('ignore'); import rtmhempc as rm\n"
            "p = rm.examples.van_der_pol_problem(Ne=10, Nc=10)\n"
            "for cls in (rm.SimultaneousController, rm.IndependentController):\n"
            "    c = cls(p, [0.0, 0.0]); before = set(sys.modules)\n"
            "    rm.closed_loop(c, [1.5, -1.0], 15)\n"
            "    new = sorted(set(sys.modules) - before)\n"
            "    assert not new, (cls.__name__, new)\n")
    subprocess.run([sys.executable, "-c", code], check=True)
