"""The DAQP back end (the default solver): same solutions as a tight reference, simple
bounds mapped right, warm start, infeasibility to the softened QP, variable scaling."""
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.condense import INF, Condenser
from rtmhempc.qp import DAQPBackend, OSQPBackend

from conftest import TIGHT_OSQP, vdp_noise


def _recorded_qps(problem, steps=40):
    """The condensed QPs of a closed loop (with their shifted dual warm starts)."""
    ctrl = rm.SimultaneousController(problem, [0.0, 0.0])
    qps = []
    orig = ctrl.solver.backend.solve

    def rec(qp, x0=None, y0=None):
        qps.append((qp, y0))
        return orig(qp, x0, y0)

    ctrl.solver.backend.solve = rec
    w, v = vdp_noise()
    rm.closed_loop(ctrl, [1.5, -1.0], steps, w=w, v=v, seed=0)
    return ctrl.solver.cond, qps


def _kkt_ok(qp, x, y, tol=1e-6):
    """Stationarity, primal feasibility and complementarity of (x, y) for l <= Az <= u."""
    Az = qp.A @ x
    scale = max(1.0, np.abs(qp.g).max())
    stat = qp.H @ x + qp.g + qp.A.T @ y
    assert np.abs(stat).max() < tol * scale * 10
    assert np.all(Az >= qp.l - tol) and np.all(Az <= qp.u + tol)
    act_up = y > 1e-9
    act_lo = y < -1e-9
    assert np.all(np.abs(Az[act_up] - qp.u[act_up]) < 1e-5)
    assert np.all(np.abs(Az[act_lo] - qp.l[act_lo]) < 1e-5)


def test_daqp_solves_the_condensed_qps_like_tight_osqp():
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    cond, qps = _recorded_qps(p)
    daqp = DAQPBackend(cond, {"unconstrained_first": False})
    osqp = OSQPBackend(cond, dict(TIGHT_OSQP, unconstrained_first=False))
    constrained = 0
    for qp, y0 in qps:
        r1, r2 = daqp.solve(qp, qp.zbar, y0), osqp.solve(qp, qp.zbar, y0)
        assert r1.status == "solved" and r2.status == "solved"
        np.testing.assert_allclose(r1.x, r2.x, atol=1e-6)
        _kkt_ok(qp, r1.x, r1.y)
        constrained += np.any(r1.y != 0)
    assert constrained >= 5            # the loop has active bounds (du at the first steps)


@pytest.mark.parametrize("role", ["simultaneous", "estimation", "control"])
def test_bound_rows_are_unit_rows_on_distinct_variables(role):
    p = rm.examples.van_der_pol_problem(Ne=4, Nc=5, w_bounds=(-1, 1), v_bounds=(-2, 2))
    cond = Condenser(p, role)
    ne = 0 if role == "control" else 3
    qp = cond.build(ne, np.array([0.1, 0.2]), np.zeros((ne, 2)), np.zeros((cond.Nc, 1)),
                    np.zeros((ne + 1, 1)), np.zeros((ne, 1)), np.zeros(2), p.P0_inv, np.zeros(1),
                    np.zeros(2) if role == "control" else None)
    rows, cols = cond.bound_rows(len(qp.g), len(qp.l))
    assert len(set(cols)) == len(cols) and len(set(rows)) == len(rows)
    for r, c in zip(rows, cols):
        e = np.zeros(cond.nz); e[c] = 1.0
        np.testing.assert_array_equal(qp.A[r], e)
    # every W and U row is a bound; the pin replaces the x box of x_k in the control role
    nb = {"simultaneous": 2 + 4 * 2 + 5, "estimation": 2 + 4 * 2, "control": 2 + 5}[role]
    assert len(rows) == nb


def test_warm_start_saves_iterations():
    # tight U and dU: many active bounds (vdp Ne = Nc = 10: 352 against 833 iterations cold)
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10, u_bounds=(-1, 1), du_bounds=(-0.3, 0.3))
    cond, qps = _recorded_qps(p, 60)
    b = DAQPBackend(cond, {"unconstrained_first": False})
    warm = sum(b.solve(qp, qp.zbar, y0).iterations for qp, y0 in qps)
    cold = sum(b.solve(qp, qp.zbar, None).iterations for qp, _ in qps)
    assert warm < 0.6 * cold


def test_infeasible_qp_is_softened_in_the_same_step():
    # |x| <= 5 and |v| <= 0.5 cannot both hold for y = 20 = (x1 + x2) / 2
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10, v_bounds=(-0.5, 0.5))
    c = rm.SimultaneousController(p, [0.0, 0.0])
    for k in range(8):
        u = c.step([20.0 if k >= 5 else 0.1])
        if k >= 5:
            assert c.last.status == "softened"
            assert "qp_infeasible" in c.last.faults and c.last.violation > 0
            assert np.all(np.abs(c.x_hat) <= 5 + 1e-6) and np.all(np.abs(u) <= 5)


def test_variable_scaling_changes_nothing_but_the_solver_variables():
    p = rm.examples.van_der_pol_problem(Ne=6, Nc=8)
    ps = p.replace(x_scale=[3.0, 0.5], u_scale=4.0)
    w, v = vdp_noise()
    for solver, opts in (("daqp", None), ("osqp", dict(eps_abs=1e-9, eps_rel=1e-9))):
        a = rm.closed_loop(rm.SimultaneousController(p, [0, 0], solver=solver, solver_options=opts),
                           [1.5, -1.0], 40, w=w, v=v, seed=3)
        b = rm.closed_loop(rm.SimultaneousController(ps, [0, 0], solver=solver, solver_options=opts),
                           [1.5, -1.0], 40, w=w, v=v, seed=3)
        np.testing.assert_allclose(a.u, b.u, atol=1e-9 if solver == "daqp" else 1e-5)


@pytest.mark.parametrize("kw,match", [(dict(x_scale=[1.0, 0.0]), "x_scale must be positive"),
                                      (dict(u_scale=np.inf), "u_scale must be finite"),
                                      (dict(x_scale=[1.0, 2.0, 3.0]), "x_scale has 3")])
def test_bad_scales_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        rm.examples.van_der_pol_problem(**kw)


@pytest.mark.parametrize("opts,match", [(dict(eps_abs=1e-6), "'eps_abs' is not a DAQP setting"),
                                        (dict(iter_limit=0), "iter_limit must be >= 1"),
                                        (dict(primal_tol="a"), "primal_tol must be a finite number")])
def test_bad_daqp_options_are_refused(opts, match):
    with pytest.raises(ValueError, match=match):
        rm.SimultaneousController(rm.examples.van_der_pol_problem(), [0, 0], solver_options=opts)


def test_independent_controller_runs_on_daqp_and_matches_osqp():
    p = rm.examples.van_der_pol_problem(Ne=6, Nc=8)
    w, v = vdp_noise()
    a = rm.closed_loop(rm.IndependentController(p, [0, 0]), [1.5, -1.0], 40, w=w, v=v, seed=1)
    b = rm.closed_loop(rm.IndependentController(p, [0, 0], solver="osqp",
                                                solver_options=TIGHT_OSQP), [1.5, -1.0], 40,
                       w=w, v=v, seed=1)
    assert all(i.status == "ok" for i in a.info)
    np.testing.assert_allclose(a.u, b.u, atol=1e-5)


def test_softened_qp_with_a_v_box_solves_every_step():
    """Cart-pole, |theta| <= 1 and |v| <= 0.05, fed y = (0, 1.5): every hard QP is infeasible.
    The softened QP (slacks with only an L1 rate) solves on every step through DAQP: its slacks get
    a small quadratic weight (qp.DAQP_REGULARISATION); with DAQP's proximal iterations 38 of 40
    steps fell back."""
    p = rm.examples.cart_pole_problem(x_bounds=([-1.5, -1.0, -3.0, -6.0], [1.5, 1.0, 3.0, 6.0]),
                                      v_bounds=([-0.05, -0.05], [0.05, 0.05]))
    c = rm.SimultaneousController(p, np.zeros(4))
    for _ in range(40):
        u = c.step([0.0, 1.5])
        assert c.last.status == "softened", c.last
        assert abs(u[0]) <= 10 and np.all(np.abs(c.x_hat[:2]) <= [1.5, 1.0 + 1e-6])
