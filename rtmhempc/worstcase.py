"""The max over future disturbances (docs/worst-case.md): ``disturbance="worst_case"``.

On the control window the paper maximises ``Psi_C`` over the future
disturbances ``w_0..w_{Nc-1}`` with the penalty ``-||w||^2_Qwc``. In the LTV
approximation the control states are affine in them,
``x = M z + Gamma_w w + m`` (``x_{i+1} = A_i x_i + B_i u_i + w_i``), so with
``e = JC z - rC`` (the control residual at ``w = 0``) and ``G`` the rows of
``Gamma_w`` weighted like ``JC``::

    Psi_C(z, w) = |e + G w|^2 - w' Qwc_blk w = e'e + 2 e'G w - w' H_w w,
    H_w = Qwc_blk - Gamma_w' Qbar Gamma_w     (Qbar = blkdiag(Qc, ..., Qc, S)).

``(1 - phi)`` multiplies both terms, so concavity does not depend on phi:
the inner max is strictly concave iff ``H_w > 0``.

* No W bound: ``w*(z) = H_w^-1 G' e`` and ``max_w Psi_C = e' (I + G H_w^-1 G') e``;
  the condensed QP in ``z`` keeps its size and pattern, only ``H`` and ``g``
  change (Schur complement).
* A W box ``wl <= w <= wu``: Lagrange (Wolfe) duality of the concave box QP.
  With multipliers ``lam+ >= 0`` (upper sides) and ``lam- >= 0`` (lower
  sides), ``max_w = min_{w, lam} e'e + w'H_w w + lam+'wu - lam-'wl`` subject to
  the stationarity ``H_w w = G'e - lam+/2 + lam-/2``; the min over ``z`` of
  that is one convex QP in ``(z, w, lam+, lam-)`` (the redundant box rows on
  ``w`` are kept for the solver's sake). At its solution ``w`` is the true
  maximiser for the returned ``z`` (strong duality, unique maximiser).

State and terminal boxes on the control window are imposed on the nominal
(``w = 0``) prediction, as in the default mode: the maximiser shapes the
cost, it does not tighten the constraints (no tubes). The linearisation is
the default one (nominal rollout with ``w = 0`` on the control window).

Concavity is checked when the ``Problem`` is built, at the model linearised at
``(x_ref, u_ref)`` (:func:`concavity`), and again at every step at that
step's linearisation; a step that loses it is solved without the maximiser
(``w = 0``) and reports ``"worst_case_nonconcave"`` in ``ctrl.last.faults``.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .contract import WORST_CASE_NONCONCAVE
from .condense import INF, Condenser, CondensedQP, FixedPattern
from .condenser_protocol import CondenserBase, from_base
# the concavity condition is part of validating a Problem, so it lives below this module
from .problem import CONCAVITY_TOL, check_qwc, concavity, gamma_w, psd_sqrt

__all__ = ["WorstCaseCondenser", "WorstCaseQP", "make_condenser", "concavity", "gamma_w", "check_qwc",
           "inner_max", "nlp_worst_case"]

def make_condenser(problem, role="simultaneous"):
    """The condenser for a problem and role.

    Parameters
    ----------
    problem : Problem
        The problem to condense.
    role : {"simultaneous", "estimation", "control"}
        Which part of the problem the QP covers (the independent scheme uses
        "estimation" then "control").

    Returns
    -------
    Condenser or WorstCaseCondenser
        The worst-case condenser when ``problem.disturbance == "worst_case"``
        and the role has a control window, the plain one otherwise.
    """
    if problem.disturbance == "worst_case" and role != "estimation":
        return WorstCaseCondenser(problem, role)
    return Condenser(problem, role)


def inner_max(Hw, Gte, bounds=None, tol=1e-12, max_iter=10000):
    """Maximiser of ``2 Gte'w - w'H_w w`` over a box (or unbounded): a reference solver.

    ``bounds`` is ``(lo, up)`` in the stacked w space (infinite entries allowed).
    Solved as the convex box QP ``min w'H_w w - 2 Gte'w`` by projected Newton /
    active-set iterations (exact for small dense problems).
    """
    if bounds is None:
        return np.linalg.solve(Hw, Gte)
    lo, up = bounds
    n = len(Gte)
    w = np.clip(np.linalg.solve(Hw, Gte), lo, up)
    free = np.ones(n, bool)
    for _ in range(max_iter):
        grad = 2 * (Hw @ w - Gte)          # gradient of the minimised function
        at_lo = (w <= lo + tol) & (grad > 0)
        at_up = (w >= up - tol) & (grad < 0)
        new_free = ~(at_lo | at_up)
        wn = w.copy()
        if new_free.any():
            f = new_free
            rhs = Gte[f] - Hw[np.ix_(f, ~f)] @ w[~f]
            wn[f] = np.linalg.solve(Hw[np.ix_(f, f)], rhs)
        wn = np.clip(wn, lo, up)
        if np.array_equal(new_free, free) and np.max(np.abs(wn - w)) <= 1e-14 * (1 + np.abs(w).max()):
            return wn
        w, free = wn, new_free
    return w


class WorstCaseQP(CondensedQP):
    """A condensed QP whose control cost includes the maximised disturbances."""

    def costs(self, z):
        """``(Psi_E, Psi_C)`` at ``z`` and its worst-case ``w`` (from the solve)."""
        eE = self.JE @ z - self.rE
        pe = float(eE @ eE)
        if self.JC.shape[0] == 0:
            return pe, 0.0
        w = self.wc_w.reshape(-1)
        eC = self.JC @ z - self.rC + self.wc_G @ w
        return pe, float(eC @ eC - w @ self.wc_Qblk @ w)


def _as_wcqp(qp, **extra):
    d = {f: vars(qp)[f] for f in qp.__dataclass_fields__}
    d.update(extra)
    out = WorstCaseQP(**{k: v for k, v in d.items() if k in qp.__dataclass_fields__})
    for k, v in extra.items():
        if k not in qp.__dataclass_fields__:
            setattr(out, k, v)
    return out


@from_base("nx", "nu", "ny", "Ne", "Nc", "phi", "pin", "iw0", "iu0", "LQc", "LS", "box_lo", "box_hi")
class WorstCaseCondenser(CondenserBase, FixedPattern):
    """Condenser for ``disturbance="worst_case"`` (roles "simultaneous" and "control").

    Wraps the default :class:`~rtmhempc.condense.Condenser` (same ``z``, same
    rows) and adds the maximiser: in closed form without a W bound, by
    duality with one. Exposes the same interface to the controllers and the
    QP back ends (``build``, ``csc``, ``values``, ``warm_primal``, ``primal``,
    ``dual_shift``); ``worst_case_w`` is the maximiser ``(Nc, nx)`` of the
    last solve (``(Nc, nw)`` with ``Problem(G=...)``), ``step_faults`` the faults of the last build.
    """

    def __init__(self, problem, role="simultaneous"):
        if role == "estimation":
            raise ValueError("the estimation role has no control window to maximise over")
        self.base = base = Condenser(problem, role)
        self.problem, self.role = problem, role
        Nc = self.Nc
        self.nws = nws = problem.nw           # noise components per stage (Problem(G=...))
        self.nw = Nc * nws
        self.Qblk = np.kron(np.eye(Nc), problem.Qwc)
        self.scale = max(1.0, float(np.abs(np.linalg.eigvalsh(problem.Qwc)).max()))
        self.nzb, self.mb = base.nz, base.m_rows
        self.box = problem.w_bounds is not None
        self.worst_case_w = np.zeros((Nc, nws))
        self.step_faults = ()
        self._x_last = None
        if not self.box:
            self.nz, self.m_rows = base.nz, base.m_rows
            self.A_rows, self.A_cols, self.A_indptr = base.A_rows, base.A_cols, base.A_indptr
            self.P_rows, self.P_cols, self.P_indptr = base.P_rows, base.P_cols, base.P_indptr
            return
        # the dual QP in (z, w, lam+, lam-) mixes very different scales: it needs OSQP's
        # equilibration, which the plain condensed QP does without (qp.OSQP_DEFAULTS)
        self.osqp_defaults = {"scaling": 10}
        wb = problem.w_bounds
        lo = np.tile(wb.lower, Nc)
        up = np.tile(wb.upper, Nc)
        self.wlo_full, self.wup_full = lo, up
        self.ip = np.flatnonzero(np.isfinite(up))       # w components with an upper side
        self.im = np.flatnonzero(np.isfinite(lo))       # ... with a lower side
        self.ib = np.flatnonzero(np.isfinite(lo) | np.isfinite(up))
        npl, nmi, nb = len(self.ip), len(self.im), len(self.ib)
        self.iw = self.nzb
        self.ilp = self.iw + self.nw
        self.ilm = self.ilp + npl
        self.nz = self.ilm + nmi
        self.r_eq = self.mb
        self.r_lam = self.r_eq + self.nw
        self.r_box = self.r_lam + npl + nmi
        self.m_rows = self.r_box + nb
        # fixed pattern
        S = np.zeros((self.m_rows, self.nz), bool)
        S[base.A_rows, base.A_cols] = True
        S[self.r_eq:self.r_lam, :self.ilp] = True                   # dense in z and w
        S[self.r_eq + self.ip, self.ilp + np.arange(npl)] = True
        S[self.r_eq + self.im, self.ilm + np.arange(nmi)] = True
        S[self.r_lam + np.arange(npl + nmi), self.ilp + np.arange(npl + nmi)] = True
        S[self.r_box + np.arange(nb), self.iw + self.ib] = True
        T = np.zeros((self.nz, self.nz), bool)
        T[:self.ilp, :self.ilp] = True
        self._set_pattern(S, T)
        self.blo = np.where(np.isfinite(lo[self.ib]), lo[self.ib], -INF)
        self.bup = np.where(np.isfinite(up[self.ib]), up[self.ib], INF)

    # -- the pattern interface used by the back ends (csc, values) come from FixedPattern

    def hard_size(self, qp):
        """``(nzb, mb)``: the base QP's variables and rows come first."""
        return self.nzb, self.mb

    def reset_state(self):
        """Forget the previous solve (warm start of the maximiser): a restarted run is fresh."""
        self.worst_case_w = np.zeros((self.Nc, self.nws))
        self.step_faults = ()
        self._x_last = None

    def bound_rows(self, n, m):
        """The base QP's simple-bound rows (its rows and columns come first)."""
        return self.base.bound_rows(self.nzb, self.mb)

    def dual_shift(self, ne_prev, ne):
        idx = self.base.dual_shift(ne_prev, ne)
        return np.concatenate([idx, np.full(self.m_rows - self.mb, -1, int)])

    # -- per step -------------------------------------------------------------------
    def linearised(self, qp):
        """``(H_w, G, concave)`` at the QP's own linearisation; ``concave`` is None when the
        linearisation is not finite (the step then falls back as "qp_nonfinite")."""
        ne, Nc = qp.ne, self.Nc
        Gam = gamma_w(list(qp.Aj[ne:ne + Nc]), self.nx, self.problem.G)
        # G: the w-columns of JC's rows, weighted like them (LC drops unweighted references);
        # the input and input-rate rows do not depend on w
        Gx = np.einsum("nab,nbw->naw", qp.LC, Gam).reshape(-1, self.nw)
        G = np.vstack([Gx, np.zeros((qp.JC.shape[0] - Gx.shape[0], self.nw))])
        with np.errstate(all="ignore"):
            Hw = self.Qblk - G.T @ G
        Hw = 0.5 * (Hw + Hw.T)
        if not np.isfinite(Hw).all():   # eigvalsh would raise: no concavity to speak of
            return Hw, G, None
        concave = float(np.linalg.eigvalsh(Hw).min()) > CONCAVITY_TOL * self.scale
        return Hw, G, concave

    def build(self, ne, *args, **kwargs):
        qp = self.base.build(ne, *args, **kwargs)
        Hw, G, concave = self.linearised(qp)
        c = 1.0 - self.phi
        active = bool(concave) and c > 0
        # a non-finite linearisation (concave None) is no concavity fault: the base QP's
        # H is non-finite too (its M holds the same Jacobians) and _finite_qp refuses it
        self.step_faults = () if concave or concave is None else (WORST_CASE_NONCONCAVE.name,)
        JC, rC = qp.JC, qp.rC
        nws, Nc = self.nws, self.Nc
        if not self.box:
            if active:
                Kw = np.linalg.solve(Hw, G.T)            # w* = Kw (JC z - rC)
                Wm = G @ Kw
                Wm = 0.5 * (Wm + Wm.T)
                H = qp.H + 2 * c * JC.T @ Wm @ JC
                g = qp.g - 2 * c * JC.T @ (Wm @ rC)
                wmap = (Kw @ JC, Kw @ rC)
            else:
                H, g = qp.H, qp.g
                wmap = (np.zeros((self.nw, self.nzb)), np.zeros(self.nw))
            out = _as_wcqp(qp, H=H, g=g, wc_G=G, wc_Qblk=self.Qblk, wc_w=np.zeros((Nc, nws)),
                           wc_map=wmap, wc_active=active)
            return out
        nzb, nz, iw, ilp, ilm = self.nzb, self.nz, self.iw, self.ilp, self.ilm
        npl, nmi = len(self.ip), len(self.im)
        H = np.zeros((nz, nz))
        H[:nzb, :nzb] = qp.H
        g = np.zeros(nz)
        g[:nzb] = qp.g
        A = np.zeros((self.m_rows, nz))
        lo = np.full(self.m_rows, -INF)
        up = np.full(self.m_rows, INF)
        A[:self.mb, :nzb], lo[:self.mb], up[:self.mb] = qp.A, qp.l, qp.u
        eq = slice(self.r_eq, self.r_lam)
        lam = slice(self.r_lam, self.r_box)
        if active:
            H[iw:ilp, iw:ilp] = 2 * c * Hw
            g[ilp:ilm] = c * self.wup_full[self.ip]
            g[ilm:nz] = -c * self.wlo_full[self.im]
            # H_w w - G'JC z + lam+/2 - lam-/2 = -G'rC
            A[eq, :nzb] = -G.T @ JC
            A[eq, iw:ilp] = Hw
            A[self.r_eq + self.ip, ilp + np.arange(npl)] = 0.5
            A[self.r_eq + self.im, ilm + np.arange(nmi)] = -0.5
            lo[eq] = up[eq] = -G.T @ rC
            lo[lam], up[lam] = 0.0, INF
        else:                                            # w = 0, lam = 0: no maximiser
            H[iw:ilp, iw:ilp] = np.eye(self.nw)
            A[eq, iw:ilp] = np.eye(self.nw)
            lo[eq] = up[eq] = 0.0
            lo[lam] = up[lam] = 0.0
        A[self.r_lam + np.arange(npl + nmi), ilp + np.arange(npl + nmi)] = 1.0
        A[self.r_box + np.arange(len(self.ib)), iw + self.ib] = 1.0
        lo[self.r_box:], up[self.r_box:] = self.blo, self.bup
        return _as_wcqp(qp, H=H, g=g, A=A, l=lo, u=up, wc_G=G, wc_Qblk=self.Qblk,
                        wc_w=np.zeros((Nc, nws)), wc_active=active)

    def warm_primal(self, qp):
        if not self.box:
            return qp.zbar
        x = np.zeros(self.nz)
        x[:self.nzb] = qp.zbar
        if self._x_last is not None:
            w = self._x_last[self.iw:self.ilp].reshape(self.Nc, self.nws)
            x[self.iw:self.ilp] = np.vstack([w[1:], np.zeros((1, self.nws))]).reshape(-1)
        return x

    def primal(self, x, qp):
        z = np.asarray(x[:self.nzb])
        if not qp.wc_active:
            w = np.zeros(self.nw)
        elif self.box:
            w = np.clip(x[self.iw:self.ilp], self.wlo_full, self.wup_full)
            self._x_last = np.asarray(x).copy()
        else:
            Kz, kr = qp.wc_map
            w = Kz @ z - kr
        qp.wc_w = w.reshape(self.Nc, self.nws)
        self.worst_case_w = qp.wc_w.copy()
        return z


# -- the NLP (CasADi) -----------------------------------------------------------------------
def nlp_worst_case(problem, xk, U, Xr=None, Xw=None, Ur=None, tau=1e-10):
    """Worst-case terms of the full NLP on the control window.

    The inner max is replaced by its first-order (KKT) conditions, exact when
    it is strictly concave: variables ``Wc`` (nx x Nc) and, with a W box,
    multipliers ``lam+ >= 0``, ``lam- >= 0`` with relaxed complementarity
    ``lam * slack <= tau``. The worst-case states are a single-shooting
    rollout from ``xk`` (the nominal multiple-shooting states keep the
    constraints). Returns a dict with ``psiC``, ``vars``, ``g``, ``lbg``,
    ``ubg``, ``lbx``, ``ubx``. ``Xr``, ``Xw`` (nx x Nc+1) and ``Ur`` (nu x Nc)
    are the references and the state weight mask (default: the problem's set
    point, every state weighted).
    """
    p, mdl = problem, problem.model
    nx, Nc, nwc = mdl.nx, p.Nc, p.nw
    if Xr is None:
        Xr = ca.DM(np.tile(p.x_ref_point[:, None], (1, Nc + 1)))
        Xw = ca.DM(np.tile(np.isfinite(p.x_ref).astype(float)[:, None], (1, Nc + 1)))
        Ur = ca.DM(np.tile(p.u_ref[:, None], (1, Nc)))
    Wc = ca.SX.sym("Wc", nwc, Nc)
    Gw = Wc if p.G is None else ca.mtimes(ca.DM(p.G), Wc)
    xw, psi = xk, 0
    for i in range(Nc):
        ex, eu = Xw[:, i] * (xw - Xr[:, i]), U[:, i] - Ur[:, i]
        psi += ca.dot(ex, ca.mtimes(p.Qc, ex)) + ca.dot(eu, ca.mtimes(p.Rc, eu)) \
            - ca.dot(Wc[:, i], ca.mtimes(p.Qwc, Wc[:, i]))
        xw = mdl.F(xw, U[:, i]) + Gw[:, i]
    eN = Xw[:, Nc] * (xw - Xr[:, Nc])
    psi += ca.dot(eN, ca.mtimes(p.S, eN))
    w = ca.vec(Wc)
    grad = ca.gradient(psi, w)
    nw = nwc * Nc
    if p.w_bounds is None:
        return dict(psiC=psi, vars=w, g=[grad], lbg=np.zeros(nw), ubg=np.zeros(nw),
                    lbx=np.full(nw, -np.inf), ubx=np.full(nw, np.inf), n_lam=0)
    lo = np.tile(p.w_bounds.lower, Nc)
    up = np.tile(p.w_bounds.upper, Nc)
    ip, im = np.flatnonzero(np.isfinite(up)), np.flatnonzero(np.isfinite(lo))
    Lp = ca.SX.sym("lam_p", len(ip))
    Lm = ca.SX.sym("lam_m", len(im))
    stat = grad
    Ep = np.zeros((nw, len(ip))); Ep[ip, np.arange(len(ip))] = 1.0
    Em = np.zeros((nw, len(im))); Em[im, np.arange(len(im))] = 1.0
    stat = grad - ca.mtimes(ca.DM(Ep), Lp) + ca.mtimes(ca.DM(Em), Lm)
    comp = ca.vertcat(Lp * (ca.DM(up[ip]) - w[ip.tolist()]), Lm * (w[im.tolist()] - ca.DM(lo[im])))
    nc = len(ip) + len(im)
    return dict(psiC=psi, vars=ca.vertcat(w, Lp, Lm), g=[stat, comp],
                lbg=np.concatenate([np.zeros(nw), np.full(nc, -np.inf)]),
                ubg=np.concatenate([np.zeros(nw), np.full(nc, tau)]),
                lbx=np.concatenate([lo, np.zeros(nc)]), ubx=np.concatenate([up, np.full(nc, np.inf)]),
                n_lam=nc)
