"""The same LTV QP as ``condense`` with the states kept as variables, in CVXPY.

An independent, readable formulation: the reference the condensing is tested
against and the "sparse" entry of the benchmarks. It linearises with the
model's own ``F``, ``F_x``, ``F_u``, ``h``, ``h_x`` stage by stage (slow, on
purpose: nothing is shared with ``condense``). Needs ``cvxpy``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["sparse_ltv_problem"]


def sparse_ltv_problem(p, ne, x0bar, wbar, ubar, Y, Ua, prior, Pinv, u_prev, Y_mask=None):
    """Build the LTV QP of one step (disturbance "none") with the states as variables.

    Parameters are those of :meth:`rtmhempc.condense.Condenser.build`.

    Returns
    -------
    problem : cvxpy.Problem
    x, w, u : cvxpy.Variable
        States (ne+Nc+1, nx), past process noise (ne, nx) or None, inputs (Nc, nu).
    """
    import cvxpy as cp

    m, Nc = p.model, p.Nc
    if m.feedthrough:
        raise ValueError("sparse_ltv_problem: the model's output depends on u (feed-through), "
                         "which this reference does not take; use Condenser.build(U_out=...)")
    nx, nu = m.nx, m.nu
    mask = np.ones((ne + 1, m.ny), bool) if Y_mask is None else Y_mask
    N = ne + Nc
    Uall = np.vstack([np.asarray(Ua, float).reshape(ne, nu), ubar])
    Wall = np.vstack([np.asarray(wbar, float).reshape(-1, nx)[:ne], np.zeros((Nc, nx))])
    xb = [np.asarray(x0bar, float)]
    for n in range(N):
        xb.append(np.asarray(m.F(xb[n], Uall[n])).ravel() + Wall[n])
    x = cp.Variable((N + 1, nx))
    w = cp.Variable((ne, nx)) if ne else None
    u = cp.Variable((Nc, nu))
    cons, psiE, psiC = [], 0, 0
    for n in range(N):
        A = np.asarray(m.F_x(xb[n], Uall[n])); B = np.asarray(m.F_u(xb[n], Uall[n]))
        Fb = np.asarray(m.F(xb[n], Uall[n])).ravel()
        if n < ne:
            cons.append(x[n + 1] == Fb + A @ (x[n] - xb[n]) + w[n])
        else:
            i = n - ne
            cons.append(x[n + 1] == Fb + A @ (x[n] - xb[n]) + B @ (u[i] - ubar[i]))
    psiE += cp.quad_form(x[0] - prior, cp.psd_wrap(Pinv))
    for j in range(ne):
        psiE += cp.quad_form(w[j], cp.psd_wrap(p.Qe))
        if p.w_bounds is not None:
            cons += [w[j] >= p.w_bounds.lower, w[j] <= p.w_bounds.upper]
    for j in range(ne + 1):
        C = np.asarray(m.h_x(xb[j])); hb = np.asarray(m.h(xb[j])).ravel()
        v = cp.multiply(mask[j].astype(float), np.where(mask[j], Y[j], 0.0) - hb - C @ (x[j] - xb[j]))
        psiE += cp.quad_form(v, cp.psd_wrap(p.Re))
        if p.v_bounds is not None and mask[j].all():
            cons += [v >= p.v_bounds.lower, v <= p.v_bounds.upper]
    for i in range(Nc):
        psiC += cp.quad_form(x[ne + i] - p.x_ref, cp.psd_wrap(p.Qc))
        psiC += cp.quad_form(u[i] - p.u_ref, cp.psd_wrap(p.Rc))
        if p.u_bounds is not None:
            cons += [u[i] >= p.u_bounds.lower, u[i] <= p.u_bounds.upper]
        if p.du_bounds is not None:
            du = u[i] - (u[i - 1] if i else u_prev)
            cons += [du >= p.du_bounds.lower, du <= p.du_bounds.upper]
    psiC += cp.quad_form(x[N] - p.x_ref, cp.psd_wrap(p.S))
    if p.x_bounds is not None:
        cons += [x >= np.tile(p.x_bounds.lower, (N + 1, 1)), x <= np.tile(p.x_bounds.upper, (N + 1, 1))]
    if p.terminal_bounds is not None:
        cons += [x[N] >= p.terminal_bounds.lower, x[N] <= p.terminal_bounds.upper]
    prob = cp.Problem(cp.Minimize(p.phi * psiE + (1 - p.phi) * psiC), cons)
    return prob, x, w, u
