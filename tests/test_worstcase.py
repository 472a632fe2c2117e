"""disturbance="worst_case": concavity checks, the saddle point of the LTV min-max, closed loop, NLP."""
import re

import cvxpy as cp
import numpy as np
import osqp
import pytest

import rtmhempc as rm
from rtmhempc.sim import uniform_noise
from rtmhempc.worstcase import WorstCaseCondenser, concavity, inner_max

TIGHT = dict(eps_abs=1e-10, eps_rel=1e-10, max_iter=200000)


def _qwc_min(problem_kwargs, q=1.0):
    p = rm.examples.van_der_pol_problem(**problem_kwargs)
    with pytest.raises(ValueError) as e:
        p.replace(disturbance="worst_case", Qwc=q)
    return float(re.search(r"must exceed ([0-9.e+]+) times", str(e.value)).group(1))


def test_refuses_too_small_qwc_and_says_how_large():
    kw = dict(Ne=3, Nc=4)
    cmin = _qwc_min(kw)
    with pytest.raises(ValueError, match="Qwc"):
        rm.examples.van_der_pol_problem(disturbance="worst_case", Qwc=0.99 * cmin, **kw)
    p = rm.examples.van_der_pol_problem(disturbance="worst_case", Qwc=1.01 * cmin, **kw)
    Hw, _, _ = concavity(p)
    assert np.linalg.eigvalsh(Hw).min() > 0
    with pytest.raises(ValueError, match="needs Qwc"):
        rm.examples.van_der_pol_problem(disturbance="worst_case", **kw)


def _small_qp(box):
    kw = dict(Ne=2, Nc=3)
    cmin = _qwc_min(kw)
    extra = dict(w_bounds=(-0.01, 0.01)) if box else {}
    p = rm.examples.van_der_pol_problem(disturbance="worst_case", Qwc=1.5 * cmin, phi=0.6,
                                        **kw, **extra)
    c = WorstCaseCondenser(p, "simultaneous")
    rng = np.random.default_rng(1)
    ne = 2
    qp = c.build(ne, np.array([0.8, -0.5]), np.zeros((ne, 2)), np.array([[0.3], [0.1], [-0.2]]),
                 rng.normal(0, 0.3, (ne + 1, 1)), np.array([[0.2], [0.1]]), np.array([1.0, -0.6]),
                 p.P0_inv * 1e4, np.zeros(1), None, np.ones((ne + 1, 1), bool))
    P, A = c.csc(qp)
    s = osqp.OSQP()
    s.setup(P, qp.g, A, qp.l, qp.u, verbose=False, polishing=True, **TIGHT)
    r = s.solve()
    assert r.info.status == "solved"
    z = c.primal(r.x, qp)
    return p, c, qp, z, qp.wc_w.reshape(-1)


@pytest.mark.parametrize("box", [False, True])
def test_ltv_minmax_is_the_saddle_point(box):
    p, c, qp, z, w = _small_qp(box)
    Hw, G, concave = c.linearised(qp)
    assert concave
    phi = p.phi
    bounds = (c.wlo_full, c.wup_full) if box else None
    e = qp.JC @ z - qp.rC
    # (1) w is the true maximiser for this z (independent active-set solve; cvxpy too)
    w_ref = inner_max(Hw, G.T @ e, bounds)
    assert np.allclose(w, w_ref, atol=1e-7)
    wv = cp.Variable(len(w))
    cons = [wv >= c.wlo_full, wv <= c.wup_full] if box else []
    cp.Problem(cp.Maximize(2 * (G.T @ e) @ wv - cp.quad_form(wv, cp.psd_wrap(Hw))), cons).solve()
    assert np.allclose(w, wv.value, atol=1e-6)
    if box:
        assert np.any(np.abs(np.abs(w) - 0.01) < 1e-9), "the box should be active in this instance"
    # (2) z minimises f(., w*) over the constraints (saddle point of a convex-concave f)
    Ab, lb, ub = qp.A[:c.base.m_rows, :c.nzb], qp.l[:c.base.m_rows], qp.u[:c.base.m_rows]
    zv = cp.Variable(c.nzb)
    obj = (phi * cp.sum_squares(qp.JE @ zv - qp.rE)
           + (1 - phi) * cp.sum_squares(qp.JC @ zv - qp.rC + G @ w))
    fin_l, fin_u = lb > -1e20, ub < 1e20
    cp.Problem(cp.Minimize(obj), [Ab[fin_l] @ zv >= lb[fin_l], Ab[fin_u] @ zv <= ub[fin_u]]).solve(
        solver=cp.CLARABEL)
    assert np.allclose(z, zv.value, atol=1e-5 * (1 + np.abs(z).max()))

    # (3) brute force: Phi(z) = max_w f(z, w) is not improved by feasible perturbations
    def Phi(zz):
        ee = qp.JC @ zz - qp.rC
        ww = inner_max(Hw, G.T @ ee, bounds)
        eE = qp.JE @ zz - qp.rE
        return phi * eE @ eE + (1 - phi) * ((ee + G @ ww) @ (ee + G @ ww) - ww @ c.Qblk @ ww)
    f0 = Phi(z)
    rng = np.random.default_rng(0)
    for _ in range(200):
        d = rng.normal(0, 1e-3, c.nzb)
        zz = z + d
        if np.all(Ab @ zz >= lb - 1e-12) and np.all(Ab @ zz <= ub + 1e-12):
            assert Phi(zz) >= f0 - 1e-9 * (1 + abs(f0))
    # the reported control cost is Psi_C at (z, w*)
    assert np.isclose(qp.costs(z)[1], (e + G @ w) @ (e + G @ w) - w @ c.Qblk @ w, rtol=1e-9)


@pytest.mark.parametrize("box", [None, (-0.05, 0.05)])
@pytest.mark.parametrize("C", [rm.SimultaneousController, rm.IndependentController])
def test_closed_loop_vdp_regulates(C, box):
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10, disturbance="worst_case", Qwc=3e4,
                                        w_bounds=box)
    ctrl = C(p, [0.0, 0.0])
    r = rm.closed_loop(ctrl, [1.5, -1.0], 80, w=uniform_noise(0, 0.25), v=uniform_noise(0, 0.025))
    assert all(i.status == "ok" for i in r.info)
    assert np.max(np.abs(r.x[-20:])) < 0.2
    assert ctrl.worst_case_w.shape == (10, 2)
    assert np.abs(ctrl.worst_case_w).max() > 0


def test_lost_concavity_is_solved_without_maximiser_and_reported():
    # cubic: the origin is the most stable linearisation, so Qwc barely above the minimum there
    # loses concavity away from it
    base = rm.examples.cubic_problem("S01", Ne=3, Nc=5)
    Hw, G, Qblk = concavity(base.replace(disturbance="worst_case", Qwc=1e6))
    cmin = np.linalg.eigvalsh(G.T @ G).max()
    p = base.replace(disturbance="worst_case", Qwc=1.01 * cmin)
    ctrl = rm.SimultaneousController(p, [0.7])
    ctrl.step([0.7])
    assert "worst_case_nonconcave" in ctrl.last.faults
    assert ctrl.last.status == "ok"
    assert np.all(ctrl.worst_case_w == 0)


@pytest.mark.parametrize("box", [None, (-0.002, 0.002)])
def test_sqp_converged_ltv_matches_nlp(box):
    p = rm.examples.van_der_pol_problem(Ne=3, Nc=4, disturbance="worst_case", Qwc=2e4, w_bounds=box)
    ltv = rm.SimultaneousController(p, [0, 0], sqp_iterations=30, sqp_tol=1e-11)
    nlp = rm.NLPController(p, [0, 0])
    x = np.array([1.5, -1.0])
    for _ in range(4):
        y = np.asarray(p.model.h(x)).ravel()
        u = ltv.step(y)
        un = nlp.step(y)
        assert nlp.last.status == "ok"
        # the LTV linearises around w = 0 on the control window: O(|w*|^2) apart
        assert np.max(np.abs(u - un)) < 1e-4
        assert np.max(np.abs(ltv.worst_case_w - nlp.worst_case_w)) < 1e-5
        x = np.asarray(p.model.F(x, u)).ravel()
    if box:
        assert np.isclose(np.abs(nlp.worst_case_w).max(), 0.002, atol=1e-6)
