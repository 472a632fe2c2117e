"""Problem(v_huber=...): the Huber measurement cost (rtmhempc/huber.py, docs/robust-estimation.md)."""
import importlib.util
import pathlib

import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.huber import (DAQPHuberCondenser, HuberCondenser, huber, huber_condenser,
                            huber_split)
from rtmhempc.qp import DAQPBackend, OSQPBackend
from rtmhempc.worstcase import make_condenser

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "huber.py"


def _case(**kw):
    return rm.examples.cart_pole_case(**kw)


# -- validation -----------------------------------------------------------------------------
@pytest.mark.parametrize("bad, exc", [(-0.1, ValueError), (0.0, ValueError), (np.inf, ValueError),
                                      ([0.1, np.nan], ValueError), ([0.1, 0.2, 0.3], ValueError),
                                      ("big", TypeError)])
def test_bad_v_huber_is_refused_naming_it(bad, exc):
    p, _, _ = _case()
    with pytest.raises(exc, match="v_huber"):
        p.replace(v_huber=bad)


def test_v_huber_broadcasts_and_survives_replace():
    p, _, _ = _case()
    q = p.replace(v_huber=0.02)
    assert np.array_equal(q.v_huber, [0.02, 0.02])
    assert np.array_equal(q.replace(phi=0.4).v_huber, [0.02, 0.02])
    assert p.v_huber is None
    assert np.array_equal(p.replace(v_huber=[0.01, 0.03]).v_huber, [0.01, 0.03])


def test_v_huber_with_worst_case_is_refused():
    p = rm.examples.van_der_pol_problem(Ne=3, Nc=3)
    with pytest.raises(ValueError, match="v_huber"):
        p.replace(disturbance="worst_case", Qwc=1e3, v_huber=0.1)


def test_huber_split_is_the_soft_threshold_and_its_cost_the_huber_function():
    Re = np.diag([4.0, 9.0])
    d = np.array([0.1, 0.2])
    c = 2 * np.diag(Re) * d
    for v in ([0.05, -0.5], [-0.3, 0.1], [2.0, -3.0]):
        v = np.array(v)
        t = huber_split(v, Re, c)
        s = v - t
        assert np.allclose(s @ Re @ s + c @ np.abs(t), np.diag(Re) @ huber(v, d))
    # a full Re: the proximal iterations reach the minimum of the split cost (checked by sampling)
    R = np.array([[4.0, 1.0], [1.0, 3.0]])
    v = np.array([0.8, -0.4])
    t = huber_split(v, R, c, iterations=2000)
    f = lambda t: (v - t) @ R @ (v - t) + c @ np.abs(t)   # noqa: E731
    rng = np.random.default_rng(0)
    assert all(f(t) <= f(t + 0.01 * rng.normal(size=2)) + 1e-12 for _ in range(200))


# -- the QP ---------------------------------------------------------------------------------
def _window_qp(cond, problem, Y):
    nx, nu = problem.model.nx, problem.model.nu
    ne = len(Y) - 1
    return cond.build(ne, np.zeros(nx), np.zeros((ne, nx)), np.zeros((cond.Nc, nu)), Y,
                      np.zeros((ne, nu)), np.zeros(nx), problem.P0_inv, np.zeros(nu))


def _huber_objective(qp, problem, phi):
    """``(f, H, g, J, r, w, delta)``: the Huber QP's objective in z written independently, the
    least-squares objective without its output rows plus phi sum_i Re_ii huber(v_i, delta_i)."""
    hard = qp.hub_hard
    nx, ne = problem.model.nx, hard.ne
    r0 = nx + ne * problem.nw
    J, r = hard.JE[r0:], hard.rE[r0:]
    H = hard.H - 2 * phi * J.T @ J
    g = hard.g + 2 * phi * J.T @ r
    sre = np.tile(np.sqrt(np.diag(problem.Re)), ne + 1)
    # the Schweppe factor of each residual (a diagonal Re: one row of J per part): its
    # leverage in the least-squares QP, the diagonal of 2 phi J H_ls^-1 J'
    lev = 2 * phi * np.einsum("ij,ji->i", J, np.linalg.solve(hard.H, J.T))
    delta = np.tile(problem.v_huber, ne + 1) * np.sqrt(1.0 - lev)
    w = sre ** 2

    def f(z):
        v = -(J @ z - r) / sre                                 # y - h(x) in units of y
        return 0.5 * z @ H @ z + g @ z + phi * w @ huber(v, delta)
    return f, H, g, J, r, sre, w, delta


def _cvxpy_reference(qp, problem, phi, ridge=None):
    """The Huber QP's z from cvxpy, an independent formulation: ``ridge=None`` cvxpy's huber
    atom (the exact Huber cost), else the DAQP form's explicit split v = s + t, phi sum Re_ii
    (s^2 + 2 delta_i |t| + ridge t^2) (every part measured here)."""
    import cvxpy as cp

    hard = qp.hub_hard
    _, H, g, J, r, sre, w, delta = _huber_objective(qp, problem, phi)
    z = cp.Variable(len(g))
    v = cp.multiply(1 / sre, -(J @ z - r))
    if ridge is None:
        out = cp.sum(cp.multiply(w * delta ** 2, cp.huber(cp.multiply(1 / delta, v), 1.0)))
    else:
        t = cp.Variable(len(w))
        out = cp.sum(cp.multiply(w, cp.square(v - t))) + cp.sum(cp.multiply(2 * w * delta, cp.abs(t))) \
            + ridge * cp.sum(cp.multiply(w, cp.square(t)))
    obj = 0.5 * cp.quad_form(z, cp.psd_wrap(0.5 * (H + H.T))) + g @ z + phi * out
    lo, up = hard.l, hard.u
    fin_l, fin_u = lo > -1e29, up < 1e29
    cons = [hard.A[fin_u] @ z <= up[fin_u], hard.A[fin_l] @ z >= lo[fin_l]]
    cp.Problem(cp.Minimize(obj), cons).solve(solver="CLARABEL", tol_gap_abs=1e-12,
                                              tol_gap_rel=1e-12, tol_feas=1e-12)
    return z.value


@pytest.mark.parametrize("role", ["simultaneous", "estimation"])
def test_huber_qp_solution_matches_cvxpy_in_both_forms(role):
    """The pair form (OSQP) against cvxpy's huber atom, the DAQP form (with its ridge) against
    the explicit split in cvxpy: the same estimated window, the outlier found at node 2."""
    from rtmhempc.huber import HUBER_RIDGE

    p, _, _ = _case(Ne=4, Nc=5)
    p = p.replace(v_huber=[0.02, 0.01])
    rng = np.random.default_rng(3)
    Y = 0.005 * rng.normal(size=(5, 2))
    Y[2] += [0.8, -0.6]                               # a gross outlier at node 2
    base = make_condenser(p, role)
    phi = base.phi
    for cls, back, tol in ((DAQPHuberCondenser, DAQPBackend, 1e-5),   # DAQP: + reg t^2 / 2
                           (HuberCondenser, OSQPBackend, 1e-5)):     # OSQP: to its tolerance
        cond = cls(base)
        qp = _window_qp(cond, p, Y)
        opts = dict(eps_abs=1e-10, eps_rel=1e-10, max_iter=200000) if back is OSQPBackend else {}
        res = back(cond, opts).solve(qp, cond.warm_primal(qp))
        assert res.status == "solved"
        z = cond.primal(res.x, qp)
        ref = _cvxpy_reference(qp, p, phi, HUBER_RIDGE if cls is DAQPHuberCondenser else None)
        if cls is HuberCondenser:                     # the exact Huber objective: the minimum
            f = _huber_objective(qp, p, phi)[0]
            assert f(z) <= f(ref) + 1e-7 * abs(f(ref))
        ce = base.iu0                                 # the estimated window (inputs: Rc 0.05
        assert np.max(np.abs(z[:ce] - ref[:ce])) < tol   # against Re 1e5, weakly determined)
        t = qp.hub_t.reshape(5, 2)
        assert np.all(np.abs(t[2]) > 0.1) and np.all(np.abs(np.delete(t, 2, 0)) < 1e-6)
        delta = _huber_objective(qp, p, phi)[-1]
        assert np.allclose(qp.hub_scale[:10] * np.tile(p.v_huber, 5), delta, rtol=1e-9)


def test_without_outliers_the_shortcut_gives_the_least_squares_solution():
    p, x0, xp = _case()
    rng = np.random.default_rng(0)
    v = lambda r, n: rng.normal(0.0, 0.005, n)     # noqa: E731
    ls = rm.sim.closed_loop(rm.SimultaneousController(p, xp), x0, 25, v=v, seed=0)
    rng = np.random.default_rng(0)
    hub = rm.sim.closed_loop(rm.SimultaneousController(p.replace(v_huber=1.0), xp), x0, 25, v=v,
                             seed=0)
    assert np.max(np.abs(ls.u - hub.u)) < 1e-9
    # where the least-squares QP took the unconstrained shortcut, so does the Huber QP
    its = [(a.iterations, b.iterations) for a, b in zip(ls.info, hub.info)]
    assert sum(a == 0 for a, _ in its) >= 10 and all(b == 0 for a, b in its if a == 0)


def test_huber_condenser_only_where_a_role_measures():
    p, _, _ = _case()
    q = p.replace(v_huber=0.02)
    assert type(huber_condenser(make_condenser(q, "control"), "daqp")).__name__ == "Condenser"
    assert isinstance(huber_condenser(make_condenser(q, "estimation"), "daqp"), DAQPHuberCondenser)
    assert type(huber_condenser(make_condenser(q, "simultaneous"), "osqp")) is HuberCondenser
    assert type(huber_condenser(make_condenser(p, "simultaneous"), "daqp")).__name__ == "Condenser"
    assert type(huber_condenser(make_condenser(q.replace(phi=0.0), "simultaneous"),
                                "daqp")).__name__ == "Condenser"


def test_outlier_parts_shift_with_the_window():
    p, _, _ = _case(Ne=3, Nc=4)
    c = DAQPHuberCondenser(make_condenser(p.replace(v_huber=0.02), "simultaneous"))
    idx = c.dual_shift(3, 3)
    parts = idx[c.mb:]
    # node j now is node j + 1 before; the newest node has no predecessor
    assert list(parts) == [c.mb + 2, c.mb + 3, c.mb + 4, c.mb + 5, c.mb + 6, c.mb + 7, -1, -1]
    assert list(c.dual_shift(1, 2)[c.mb:]) == [c.mb, c.mb + 1, c.mb + 2, c.mb + 3, -1, -1, -1, -1]


# -- closed loop ------------------------------------------------------------------------------
def _outlier_noise(at, size):
    def v(rng, n):
        e = rng.normal(0.0, 0.005, n)
        return e + size if v.k in at else e
    v.k = -1

    def counted(rng, n):
        v.k += 1
        return v(rng, n)
    return counted


@pytest.mark.parametrize("scheme", [rm.SimultaneousController, rm.IndependentController])
def test_one_outlier_moves_the_huber_estimate_far_less(scheme):
    p, _, _ = _case()
    dev = {}
    for d in (None, 0.02):
        q = p if d is None else p.replace(v_huber=d)
        r = rm.sim.closed_loop(scheme(q, np.zeros(4)), np.zeros(4), 26,
                               v=_outlier_noise({20}, 0.3), seed=1)
        dev[d] = np.max(np.abs(r.x_hat[20:, 1] - r.x[20:26, 1]))
        assert not any("qp_inaccurate" in i.faults for i in r.info)
    assert dev[0.02] < 0.25 * dev[None]


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_huber_with_a_v_box_softens_an_infeasible_step(solver):
    """A V box that the outlier makes infeasible: the softened QP of the Huber QP solves it."""
    p, _, _ = _case(Ne=5, Nc=6)
    q = p.replace(v_huber=0.02, v_bounds=(-0.02, 0.02))
    ctrl = rm.SimultaneousController(q, np.zeros(4), solver=solver)
    statuses = []
    for k in range(8):
        ctrl.step([0.0, 0.7] if k == 6 else [0.0, 0.0])   # |theta| <= 0.6: V cannot hold
        statuses.append(ctrl.last.status)
        assert np.all(np.isfinite(ctrl.last.u))
    assert statuses[6] == "softened" and "softened" not in statuses[:6]


def test_converged_sqp_reaches_the_nlp_with_huber():
    p, _, _ = _case(Ne=4, Nc=6)
    q = p.replace(v_huber=0.02)
    ltv = rm.SimultaneousController(q, np.zeros(4), sqp_iterations=30, sqp_tol=1e-11,
                                    solver="osqp", solver_options=dict(eps_abs=1e-11, eps_rel=1e-11,
                                                                       max_iter=100000))
    nlp = rm.NLPController(q, np.zeros(4))
    rng = np.random.default_rng(2)
    for k in range(7):
        y = 0.005 * rng.normal(size=2) + ([0.5, -0.4] if k == 4 else 0.0)
        u1 = ltv.step(y)
        u2 = nlp.step(y)
        assert np.max(np.abs(u1 - u2)) < 1e-5
        assert np.max(np.abs(ltv.x_hat - nlp.x_hat)) < 1e-6
        assert abs(ltv.last.cost_estimation - nlp.last.cost_estimation) < \
            1e-5 * max(1.0, nlp.last.cost_estimation)


def _script():
    spec = importlib.util.spec_from_file_location("huber_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_study_two_seeds_least_squares_falls_huber_does_not():
    """benchmarks/huber.py's study on 2 seeds (the page's 10-seed figures: docs/robust-estimation.md)."""
    mod = _script()
    for scheme in ("simultaneous", "independent"):
        for seed in (1, 2):
            ls = mod.run(scheme, None, seed)
            hub = mod.run(scheme, 0.02, seed)
            assert ls["fell"], (scheme, seed)
            assert not hub["fell"] and hub["cap_steps"] == 0 and hub["fallback"] == 0, hub
            assert hub["max_iterations"] < 60


def test_a_lone_sample_gets_the_schweppe_factor_of_an_innovation_test():
    """The first sample against the prior (ne = 0, both outputs measure a state directly):
    leverage Re / (Re + P0^-1), so the factor is sqrt(P0^-1 / (P0^-1 + Re)); the window's
    middle samples keep most of their rate, its ends less."""
    p, _, _ = _case()
    p = p.replace(v_huber=0.02)
    cond = DAQPHuberCondenser(make_condenser(p, "estimation"))
    qp = _window_qp(cond, p, 0.005 * np.ones((1, 2)))
    assert np.allclose(qp.hub_scale[:2], np.sqrt(1.0 / (1.0 + 1e5)), rtol=1e-6)
    assert np.array_equal(qp.hub_scale[2:], np.ones(len(qp.hub_scale) - 2))   # not in the window
    assert np.allclose(qp.hub_qrate, cond.rate * qp.hub_scale)
    full = _window_qp(cond, p, 0.005 * np.ones((p.Ne + 1, 2)))
    s = full.hub_scale.reshape(-1, 2)
    assert np.all((s > 0) & (s < 1))
    assert s[p.Ne // 2].min() > max(s[0].max(), s[-1].max())


def test_outliers_in_the_first_samples_do_not_push_the_independent_scheme_to_the_cap(monkeypatch):
    """Seed 0 of the study: outliers at samples 0 and 3 while the MHE's window fills (P0 = 1
    against Re = 1e5). With each part's rate scaled by sqrt(1 - leverage) the MHE flags sample 0
    from step 2 on and no step reaches the iteration cap; with the plain rates (the factor
    forced to 1) its convex optimum keeps sample 0 and flags the good samples, the cart leaves
    the box and the MPC's QPs reach the cap."""
    mod = _script()
    hub = mod.run("independent", 0.02, 0)
    assert not hub["fell"] and hub["cap_steps"] == 0 and hub["fallback"] == 0, hub
    import rtmhempc.huber as hb
    monkeypatch.setattr(hb, "leverage_scale", lambda H, V, n2, phi: np.ones(V.shape[1]))
    plain = mod.run("independent", 0.02, 0)
    assert plain["cap_steps"] > 0, plain


def test_codegen_refuses_v_huber_with_osqp(tmp_path):
    """The C runtime of the Huber QP is DAQP's (rtm_huber.c); OSQP is refused naming v_huber."""
    p, _, _ = _case(Ne=3, Nc=4)
    with pytest.raises(ValueError, match="v_huber"):
        rm.codegen.generate(p.replace(v_huber=0.02), tmp_path / "c", qp_solver="osqp")
    assert not (tmp_path / "c").exists()


def test_validation_holds_the_huber_ltv_qp_against_the_nlp():
    """rm.validate on a Huber problem: the NLP's objective of the LTV solution takes the best
    split of its residuals, so the cost gap is the LTV approximation's, not the missing L1 part."""
    p, x0, xp = _case(Ne=4, Nc=6)
    q = p.replace(v_huber=0.02)
    hits = {7}

    def v(rng, n):
        v.k += 1
        return rng.normal(0.0, 0.005, n) + (0.4 if v.k in hits else 0.0)
    v.k = -1
    rep = rm.validate(q, x0, xp, steps=12, v=v, sqp_iterations=1)
    assert np.max(rep.dx_hat) < 0.01
    # measured: |gap| <= 3e-4, 4e-6 while the outlier is in the window (with the least-squares
    # objective of the same solution it would be ~10 there); never below the NLP's optimum by
    # more than rounding
    assert np.max(rep.cost_gap[7:]) < 1e-4 and np.max(rep.cost_gap) < 1e-3
    assert np.min(rep.cost_gap) > -1e-5
