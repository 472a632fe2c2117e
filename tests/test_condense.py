"""The condensed QP equals an independent sparse formulation (states as variables) in CVXPY."""
import cvxpy as cp
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.condense import Condenser
from rtmhempc.qp import OSQPBackend
from rtmhempc.sparse import sparse_ltv_problem

from conftest import TIGHT_OSQP


def _problem():
    return rm.examples.van_der_pol_problem(
        eps=1.0, Ne=4, Nc=5, phi=0.7,
        x_bounds=([-5, -0.6], [5, 5]), u_bounds=(-1.0, 1.0), du_bounds=(-0.5, 0.5),
        w_bounds=(-0.3, 0.3), v_bounds=(-0.2, 0.2), terminal_bounds=(-0.5, 0.5),
        x_ref=[0.1, 0.0])


def _sparse_solution(p, ne, x0bar, wbar, ubar, Y, Ua, prior, Pinv, u_prev, mask):
    """The same LTV QP with the states as variables, linearised independently (rtmhempc.sparse)."""
    prob, x, w, u = sparse_ltv_problem(p, ne, x0bar, wbar, ubar, Y, Ua, prior, Pinv, u_prev, mask)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    assert prob.status == "optimal"
    return x.value[0], (w.value if ne else np.zeros((0, 2))), u.value, x.value


@pytest.mark.parametrize("ne,missing", [(4, False), (2, False), (0, False), (4, True)])
def test_condensed_equals_sparse(ne, missing):
    p = _problem()
    rng = np.random.default_rng(ne + 10 * missing)
    nx, nu, ny, Nc = 2, 1, 1, p.Nc
    x0bar = np.array([0.4, -0.2]) + 0.05 * rng.standard_normal(2)
    wbar = 0.02 * rng.standard_normal((ne, nx))
    ubar = 0.1 * rng.standard_normal((Nc, nu))
    Ua = 0.3 * rng.standard_normal((ne, nu))
    Xtrue = p.model.simulate(x0bar + 0.05, np.vstack([Ua, ubar]))
    Y = np.array([np.asarray(p.model.h(Xtrue[j])).ravel() for j in range(ne + 1)]) \
        + 0.01 * rng.standard_normal((ne + 1, ny))
    mask = np.ones((ne + 1, ny), bool)
    if missing:
        mask[1] = False
        Y[1] = np.nan
    prior = x0bar + 0.1
    Pinv = np.diag([2.0, 3.0])
    u_prev = np.array([0.05])

    cond = Condenser(p)
    qp = cond.build(ne, x0bar, wbar, ubar, Y, Ua, prior, Pinv, u_prev, Y_mask=mask)
    res = OSQPBackend(cond, TIGHT_OSQP).solve(qp)
    assert res.status == "solved"
    x0s, ws, us, Xs = _sparse_solution(p, ne, x0bar, wbar, ubar, Y, Ua, prior, Pinv, u_prev, mask)
    z = res.x
    np.testing.assert_allclose(z[:nx], x0s, atol=1e-6)
    np.testing.assert_allclose(z[nx:nx + ne * nx].reshape(ne, nx), ws, atol=1e-6)
    np.testing.assert_allclose(z[cond.iu0:].reshape(Nc, nu), us, atol=1e-6)
    np.testing.assert_allclose(qp.states(z), Xs, atol=1e-6)
    # padded w of a short window stay at zero
    np.testing.assert_allclose(z[nx + ne * nx:cond.iu0], 0.0, atol=1e-9)
    # the window's state rows: A z - l and u - A z are each state's distances to its box
    b, n = cond.blocks["x_est"], (ne + 1) * 2
    Xw, Az = qp.states(z)[:ne + 1], qp.A @ z
    lo, up = np.asarray(p.x_bounds.lower), np.asarray(p.x_bounds.upper)
    np.testing.assert_allclose((Az - qp.l)[b.start:b.start + n], (Xw - lo).ravel(), atol=1e-12)
    np.testing.assert_allclose((qp.u - Az)[b.start:b.start + n], (up - Xw).ravel(), atol=1e-12)


def test_pattern_is_fixed_across_window_lengths():
    p = _problem()
    cond = Condenser(p)
    sizes = set()
    for ne in range(p.Ne + 1):
        qp = cond.build(ne, np.zeros(2), np.zeros((ne, 2)), np.zeros((p.Nc, 1)), np.zeros((ne + 1, 1)),
                        np.zeros((ne, 1)), np.zeros(2), np.eye(2), np.zeros(1))
        assert qp.A.shape == (cond.m_rows, cond.nz)
        # every nonzero lies inside the fixed pattern
        S = np.zeros_like(qp.A, bool); S[cond.A_rows, cond.A_cols] = True
        assert not np.any((qp.A != 0) & ~S)
        sizes.add(len(cond.values(qp)[1]))
    assert len(sizes) == 1


def test_window_call_equals_casadi_with_structural_zeros():
    """Model.window (one buffered CasADi call) = the separate functions, also when the
    Jacobians have structural zeros (identity output map, input in one state only)."""
    import casadi as ca

    m = rm.Model(lambda x, u: [(1 - x[1] ** 2) * x[0] - 2 * x[1] + u[0], 2 * x[0]],
                 lambda x: [x[0], x[1]], 2, 1, 2, Ts=0.1, name="sz")
    rng = np.random.default_rng(0)
    for N, n_out in [(8, 1), (9, 2), (14, 7)]:
        args = (rng.standard_normal(2), rng.standard_normal((1, N)),
                0.1 * rng.standard_normal((2, N)), -5 * np.ones(2), 5 * np.ones(2))
        got = m.window(N, n_out)(*args)
        x0, U, W, lo, hi, P = m._window_symbols(N)         # P: n_p = 0 rows
        X, Fv, A, B = m.trajectory(N)(x0, U, W, lo, hi, P)
        Yh, C = m.outputs(n_out)(X[:, :n_out], ca.DM.zeros(1, n_out), ca.DM(0, n_out))  # U held, P
        for g, e in zip(got, (X, Fv, A, B, Yh, C)):
            ref = np.array(ca.Function("r", [x0, U, W, lo, hi], [e])(*args))
            np.testing.assert_allclose(g, ref, rtol=0, atol=1e-14)
