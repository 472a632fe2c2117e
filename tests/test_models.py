"""The test plants of rtmhempc.examples: the cart-pole and the rotating masses."""
import casadi as ca
import numpy as np
import pytest
import scipy.linalg

import rtmhempc as rm
from rtmhempc.sim import uniform_noise

CASES = {
    # case function, output noise, steps, tolerance on the final |x|
    "cart_pole": (rm.examples.cart_pole_case, uniform_noise(-0.005, 0.005), 80, 0.08),
    "rotating_masses": (rm.examples.rotating_masses_case, uniform_noise(-0.01, 0.01), 40, 0.1),
}


def test_cart_pole_linearisation_matches_the_analytic_upright_pole():
    m = rm.examples.cart_pole_model()
    assert (m.nx, m.nu, m.ny, m.Ts) == (4, 1, 2, 0.05)
    J = ca.Function("J", [m.x_sym, m.u_sym], [ca.jacobian(m.f_expr, m.x_sym)])
    A = np.asarray(J(np.zeros(4), np.zeros(1)))
    mt, l, g = 1.1, 0.5, 9.81
    pole = np.sqrt(g / (l * (4 / 3 - 0.1 / mt)))
    assert np.max(np.linalg.eigvals(A).real) == pytest.approx(pole, rel=1e-12)
    # the pole falls the way it leans, the cart is pushed by the force
    x = np.asarray(m.F([0, 0.05, 0, 0], [0.0])).ravel()
    assert x[1] > 0.05 and x[3] > 0
    assert np.asarray(m.F([0, 0, 0, 0], [1.0])).ravel()[2] > 0


def test_rotating_masses_is_do_mpcs_linear_model_discretised_exactly():
    m = rm.examples.rotating_masses_model()
    assert (m.nx, m.nu, m.ny, m.Ts, m.substeps) == (8, 2, 3, 0.1, 10)
    c = np.array([2.697, 2.66, 3.05, 2.86]) * 1e-3
    d = np.array([6.78, 8.01, 8.82]) * 1e-5
    th, tau = 2.25e-4, 1e-2
    Ac = np.zeros((8, 8)); Bc = np.zeros((8, 2))
    Ac[0:3, 3:6] = np.eye(3)
    Ac[3, [0, 1, 6, 3]] = [-(c[0] + c[1]) / th, c[1] / th, c[0] / th, -d[0] / th]
    Ac[4, [0, 1, 2, 4]] = [c[1] / th, -(c[1] + c[2]) / th, c[2] / th, -d[1] / th]
    Ac[5, [1, 2, 7, 5]] = [c[2] / th, -(c[2] + c[3]) / th, c[3] / th, -d[2] / th]
    Ac[6, 6] = Ac[7, 7] = -1 / tau
    Bc[6, 0] = Bc[7, 1] = 1 / tau
    E = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((2, 10))]]) * 0.1)
    rng = np.random.default_rng(0)
    for _ in range(3):
        x, u = rng.uniform(-3, 3, 8), rng.uniform(-3, 3, 2)
        exact = E[:8, :8] @ x + E[:8, 8:] @ u
        # RK4 with h = 10 ms: fourth order; measured 1.2e-5, 3.2e-5, 1.9e-5 over 0.1 s here
        assert np.asarray(m.F(x, u)).ravel() == pytest.approx(exact, abs=3e-4)
    np.testing.assert_allclose(np.asarray(m.h(np.arange(8.0))).ravel(), [0, 1, 2])


@pytest.mark.parametrize("bad", [dict(m_cart=0.0), dict(half_length=-1.0), dict(g=np.nan)])
def test_cart_pole_rejects_bad_parameters(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        rm.examples.cart_pole_model(**bad)


@pytest.mark.parametrize("bad", [dict(inertia=0.0), dict(tau=-1e-2)])
def test_rotating_masses_rejects_bad_parameters(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        rm.examples.rotating_masses_model(**bad)


def test_overrides_reach_the_problem():
    p = rm.examples.cart_pole_problem(Nc=7, Rc=0.5)
    assert p.Nc == 7 and p.Rc[0, 0] == 0.5 and p.Ne == 10
    p = rm.examples.rotating_masses_problem(Ne=4, u_bounds=(-1, 1))
    assert p.Ne == 4 and p.u_bounds.upper.tolist() == [1, 1] and p.Nc == 20
    # do-mpc's rterm: a weight on input moves, none on the inputs themselves
    assert np.all(p.Rc == 0) and np.allclose(p.Rd, 1e-2 * np.eye(2))


@pytest.mark.parametrize("solver", [None, "osqp", "daqp"])
@pytest.mark.parametrize("controller", ["simultaneous", "independent"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_closed_loop_regulates_without_fallback(case, controller, solver):
    make, v, steps, tol = CASES[case]
    problem, x0, x_prior = make()
    cls = {"simultaneous": rm.SimultaneousController, "independent": rm.IndependentController}[controller]
    ctrl = cls(problem, x_prior) if solver is None else cls(problem, x_prior, solver=solver)
    cl = rm.closed_loop(ctrl, x0, steps, v=v, seed=0)
    statuses = [i.status for i in cl.info]
    assert "fallback" not in statuses and "softened" not in statuses
    assert np.max(np.abs(cl.x[-1])) < tol                         # regulated
    assert np.max(np.abs(cl.x[0])) > 2 * tol                      # from a state that needed it
    assert max(problem.x_bounds.violation(x) for x in cl.x) <= 1e-6   # state bounds held
    assert all(problem.u_bounds.contains(u, tol=1e-9) for u in cl.u)
    if problem.du_bounds is not None:
        du = np.diff(np.vstack([np.zeros(problem.model.nu), cl.u]), axis=0)
        assert all(problem.du_bounds.contains(d, tol=1e-9) for d in du)
    # the estimate follows the true state (output noise only)
    assert np.max(np.abs(cl.x[-2] - cl.x_hat[-1])) < tol          # x_hat[k] estimates x[k]


def test_cart_pole_nlp_regulates_like_the_qp_controller():
    problem, x0, x_prior = rm.examples.cart_pole_case()
    v = CASES["cart_pole"][1]
    nlp = rm.closed_loop(rm.NLPController(problem, x_prior), x0, 40, v=v, seed=0)
    qp = rm.closed_loop(rm.SimultaneousController(problem, x_prior), x0, 40, v=v, seed=0)
    assert all(i.status == "ok" for i in nlp.info)
    assert np.max(np.abs(nlp.x[-1])) < 0.15 < np.max(np.abs(nlp.x[0]))
    # one LTV QP per step against the converged NLP: the same closed loop to a few percent of the tilt
    assert np.max(np.abs(nlp.x - qp.x)) < 0.02
