"""A multistage QP and its structure-exploiting solver: Riccati recursion, primal-dual interior point.

The QP (stages ``n = 0..N``, stage-varying sizes ``nx_n``, ``nq_n``; ``q_N`` may exist and then
enters no dynamics)::

    min  sum_n 1/2 [x_n; q_n]' [Q_n S_n'; S_n R_n] [x_n; q_n] + [qv_n; rv_n]' [x_n; q_n]
         + sum_{soft sides i} rho_i sig_i + reg/2 sig_i^2
    s.t. x_{n+1} = A_n x_n + B_n q_n + b_n                       (n < N)
         G_n [x_n; q_n] - h_n >= 0          (hard sides)
         G_n [x_n; q_n] - h_n + sig >= 0,  sig >= 0   (soft sides: exact L1 penalty)
         x_0 = x0 (when given; else x_0 is free)

A side is one finite half of a row ``l <= d'z <= u`` (``d'z - l >= 0`` or ``u - d'z >= 0``).

:func:`solve` first takes the equality-only (unconstrained) Riccati solution: when it meets every
side it is the solution (KKT with all multipliers zero), the common step in regulation. Otherwise a
Mehrotra predictor-corrector interior point (Rao, Wright and Rawlings 1998; HPIPM's algorithm)
starts from it: each Newton step eliminates the slacks and multipliers per side (a soft side's
``sig`` too, in closed form) and leaves an equality-constrained LQ problem with the Hessian
``H + G' D G``, solved by one backward Riccati and one forward pass; the corrector reuses the
predictor's factorisation (same ``D``) and solves only the vector recursion: ``O(N (nx + nq)^3)``
per iteration and ``O(N (nx + nq)^2)`` memory. The same algorithm runs in the generated C
(``codegen/runtime/rtm_riccati.c``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cho_factor, cho_solve

__all__ = ["MultistageQP", "MultistageSolution", "RICCATI_DEFAULTS", "lq_solve", "solve",
           "definite", "SOFT_REGULARISATION"]

#: interior-point settings. iter_limit: the fixed cap the budget tool prices (the example loops
#: take 6-14 iterations on the steps that reach the interior point, docs/structured.md); tol: the
#: stopping rule on the primal and dual residuals, relative to the data's scale; mu_tol: on the
#: mean complementarity s'lam / m, relative to the cost's scale (a weakly active bound, dual
#: 1e-3, is only met to mu / lam: 1e-16 keeps the solution within 1e-9 of the exact one on the
#: example loops, 1e-12 left 6e-4 on the cart-pole).
RICCATI_DEFAULTS = dict(iter_limit=30, tol=1e-10, mu_tol=1e-16, unconstrained_first=True)
#: quadratic weight of a soft side's slack relative to the largest stage-Hessian diagonal (the
#: value of the dense path's qp.DAQP_REGULARISATION)
SOFT_REGULARISATION = 1e-6


@dataclass
class MultistageQP:
    """The stage data of a multistage QP (lists over stages; see the module docstring)."""

    Q: list
    S: list
    R: list
    q: list
    r: list
    A: list
    B: list
    b: list
    G: list
    h: list
    rate: list          # per side: the L1 rate of a soft side, NaN for a hard one
    x0: np.ndarray = None
    reg: float = 1e-6   # quadratic weight of the soft sides' slacks

    @property
    def N(self):
        return len(self.A)

    @property
    def sizes(self):
        """``(nx_n, nq_n, m_n)`` per stage."""
        return [(Qn.shape[0], Rn.shape[0], Gn.shape[0]) for Qn, Rn, Gn in zip(self.Q, self.R, self.G)]

    def sides(self, xs, qs):
        """``G_n [x_n; q_n] - h_n`` of every stage, concatenated."""
        out = [Gn @ np.concatenate([x, q]) - hn for Gn, hn, x, q in zip(self.G, self.h, xs, qs)]
        return np.concatenate(out) if out else np.zeros(0)

    def objective(self, xs, qs):
        """The quadratic objective (without the soft penalties)."""
        f = 0.0
        for n, (x, q) in enumerate(zip(xs, qs)):
            f += 0.5 * x @ self.Q[n] @ x + q @ self.S[n] @ x + 0.5 * q @ self.R[n] @ q \
                + self.q[n] @ x + self.r[n] @ q
        return float(f)


@dataclass
class MultistageSolution:
    xs: list
    qs: list
    status: str          # "solved", "solved_inaccurate", "max_iter_reached", "infeasible", "failed"
    iterations: int
    sig: np.ndarray = field(default_factory=lambda: np.zeros(0))   # soft sides' violations


def _chol(M):
    try:
        return cho_factor(M, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return None


def lq_solve(Q, S, R, q, r, A, B, b, x0=None, factors=None):
    """Equality-constrained LQ problem by the Riccati recursion.

    Returns ``(xs, qs, nus)`` (``nus[n]`` the multiplier of the dynamics of stage ``n``), or None
    when a pivot ``R_n + B_n' P_{n+1} B_n`` (or ``P_0`` for a free ``x_0``) is not positive
    definite or not finite. ``factors`` (a dict, optional) receives the factorisation for
    :func:`lq_resolve`.
    """
    N = len(A)
    P, p, K, k = [None] * (N + 1), [None] * (N + 1), [None] * (N + 1), [None] * (N + 1)
    fac = [None] * (N + 1)
    for n in range(N, -1, -1):
        if n == N:
            Qh, Sh, Rh, qh, rh = Q[n], S[n], R[n], q[n], r[n]
        else:
            PA, PB = P[n + 1] @ A[n], P[n + 1] @ B[n]
            c = P[n + 1] @ b[n] + p[n + 1]
            Qh = Q[n] + A[n].T @ PA
            Sh = S[n] + B[n].T @ PA
            Rh = R[n] + B[n].T @ PB
            qh = q[n] + A[n].T @ c
            rh = r[n] + B[n].T @ c
        if Rh.shape[0]:
            f = fac[n] = _chol(Rh)
            if f is None:
                return None
            K[n], k[n] = -cho_solve(f, Sh), -cho_solve(f, rh)
            Pn, p[n] = Qh + Sh.T @ K[n], qh + Sh.T @ k[n]
        else:
            K[n], k[n] = np.zeros((0, Qh.shape[0])), np.zeros(0)
            Pn, p[n] = Qh, qh
        P[n] = 0.5 * (Pn + Pn.T)
        if not (np.isfinite(P[n]).all() and np.isfinite(p[n]).all()):
            return None
    f0 = None
    if x0 is None:
        f0 = _chol(P[0])
        if f0 is None:
            return None
    if factors is not None:
        factors.update(P=P, K=K, fac=fac, f0=f0)
    return _forward(P, p, K, k, A, B, b, x0, f0)


def lq_resolve(factors, q, r, A, B, b, x0=None):
    """The LQ problem of :func:`lq_solve`'s ``factors`` with new linear terms ``q, r`` and
    offsets ``b``: the vector part of the backward recursion (``p_n = qh + K_n' rh``) and the
    forward pass. None when not finite."""
    P, K, fac = factors["P"], factors["K"], factors["fac"]
    N = len(A)
    p, k = [None] * (N + 1), [None] * (N + 1)
    for n in range(N, -1, -1):
        qh, rh = q[n], r[n]
        if n < N:
            c = P[n + 1] @ b[n] + p[n + 1]
            qh, rh = qh + A[n].T @ c, rh + B[n].T @ c
        if len(rh):
            k[n] = -cho_solve(fac[n], rh)
            p[n] = qh + K[n].T @ rh
        else:
            k[n], p[n] = np.zeros(0), qh
        if not np.isfinite(p[n]).all():
            return None
    return _forward(P, p, K, k, A, B, b, x0, factors["f0"])


def _forward(P, p, K, k, A, B, b, x0, f0):
    """``x_0`` (given, or ``-P_0^-1 p_0``), ``q_n = K_n x_n + k_n``, the dynamics and the
    multipliers ``nu_n = P_{n+1} x_{n+1} + p_{n+1}``."""
    N = len(A)
    x = -cho_solve(f0, p[0]) if x0 is None else np.asarray(x0, float)
    xs, qs, nus = [], [], []
    for n in range(N + 1):
        xs.append(x)
        qs.append(K[n] @ x + k[n])
        if n < N:
            x = A[n] @ x + B[n] @ qs[n] + b[n]
            nus.append(P[n + 1] @ x + p[n + 1])
    return xs, qs, nus


def definite(qp):
    """True when the multistage QP's equality-constrained Hessian is positive definite (every
    Riccati pivot is): its solution is unique."""
    return lq_solve(qp.Q, qp.S, qp.R, qp.q, qp.r, qp.A, qp.B, qp.b, qp.x0) is not None


class _Sides:
    """The per-side data of the interior point, stacked over the stages."""

    def __init__(self, qp):
        self.qp = qp
        sz = qp.sizes
        self.off = np.concatenate([[0], np.cumsum([m for _, _, m in sz])]).astype(int)
        self.m = int(self.off[-1])
        self.h = np.concatenate(qp.h) if self.m else np.zeros(0)
        rate = np.concatenate(qp.rate) if self.m else np.zeros(0)
        self.soft = np.isfinite(rate)
        self.rho = np.where(self.soft, rate, 0.0)

    def split(self, v, n):
        return v[self.off[n]:self.off[n + 1]]


def _dual_residual(qp, xs, qs, nus, lam):
    """Stationarity of the Lagrangian in x_n, q_n: lists of residual vectors per stage (the
    x part of stage 0 is absent when x_0 is given)."""
    N = qp.N
    out = []
    for n in range(N + 1):
        nx = qp.Q[n].shape[0]
        gl = qp.G[n].T @ lam[n] if len(lam[n]) else np.zeros(nx + qp.R[n].shape[0])
        rx = qp.Q[n] @ xs[n] + qp.S[n].T @ qs[n] + qp.q[n] - gl[:nx]
        rq = qp.S[n] @ xs[n] + qp.R[n] @ qs[n] + qp.r[n] - gl[nx:]
        if n < N:
            rx = rx + qp.A[n].T @ nus[n]
            rq = rq + qp.B[n].T @ nus[n]
        if n > 0:
            rx = rx - nus[n - 1]
        elif qp.x0 is not None:
            rx = np.zeros(0)
        out.append((rx, rq))
    return out


def _newton(qp, sd, rd, rdyn, rds, rp1, rp2, rc1, rc2, s1, l1, s2, l2, factors):
    """One Newton step of the interior point: ``(dxs, dqs, dnus, dsig, ...)`` or None.

    The sides' slacks and multipliers (and a soft side's ``sig``) are eliminated per side; what
    is left is the LQ problem with ``H + G' diag(Dh) G`` and the linear term ``rd + G' f``.
    ``factors``: an empty dict (the predictor) receives the factorisation; a filled one (the
    corrector, same ``D``) is reused, only the linear terms change.
    """
    D1 = l1 / s1
    e1 = (rc1 + l1 * rp1) / s1
    soft = sd.soft
    D2 = np.where(soft, l2 / np.where(soft, s2, 1.0), 0.0)
    e2 = np.where(soft, (rc2 + l2 * rp2) / np.where(soft, s2, 1.0), 0.0)
    T = np.where(soft, qp.reg + D1 + D2, 1.0)
    Dh = np.where(soft, D1 * (qp.reg + D2) / T, D1)
    f = np.where(soft, e1 - D1 * (rds + e1 + e2) / T, e1)
    Q, S, R, qv, rv = [], [], [], [], []
    reuse = bool(factors)
    for n in range(qp.N + 1):
        nx = qp.Q[n].shape[0]
        Gn = qp.G[n]
        lin = Gn.T @ sd.split(f, n)
        rx, rq = rd[n]
        qv.append((rx if len(rx) else 0.0) + lin[:nx])
        rv.append(rq + lin[nx:])
        if not reuse:
            W = Gn.T @ (sd.split(Dh, n)[:, None] * Gn)
            Q.append(qp.Q[n] + W[:nx, :nx])
            S.append(qp.S[n] + W[nx:, :nx])
            R.append(qp.R[n] + W[nx:, nx:])
    x0 = None if qp.x0 is None else np.zeros(qp.Q[0].shape[0])
    sol = lq_resolve(factors, qv, rv, qp.A, qp.B, rdyn, x0) if reuse else \
        lq_solve(Q, S, R, qv, rv, qp.A, qp.B, rdyn, x0, factors)
    if sol is None:
        return None
    dxs, dqs, dnus = sol
    Gdz = np.concatenate([qp.G[n] @ np.concatenate([dxs[n], dqs[n]]) for n in range(qp.N + 1)]) \
        if sd.m else np.zeros(0)
    dsig = np.where(soft, -(rds + e1 + e2 + D1 * Gdz) / T, 0.0)
    ds1 = Gdz + dsig + rp1
    dl1 = -(rc1 + l1 * ds1) / s1
    ds2 = np.where(soft, dsig + rp2, 0.0)
    dl2 = np.where(soft, -(rc2 + l2 * ds2) / np.where(soft, s2, 1.0), 0.0)
    return dxs, dqs, dnus, dsig, ds1, dl1, ds2, dl2


def _max_step(v, dv, mask=None):
    neg = dv < 0
    if mask is not None:
        neg &= mask
    if not neg.any():
        return 1.0
    return float(min(1.0, np.min(-v[neg] / dv[neg])))


def _unconstrained(qp):
    sol = lq_solve(qp.Q, qp.S, qp.R, qp.q, qp.r, qp.A, qp.B, qp.b, qp.x0)
    return sol


def solve(qp, iter_limit=RICCATI_DEFAULTS["iter_limit"], tol=RICCATI_DEFAULTS["tol"],
          mu_tol=RICCATI_DEFAULTS["mu_tol"], unconstrained_first=True):
    """Solve a :class:`MultistageQP`: the unconstrained shortcut, then the interior point.

    Returns a :class:`MultistageSolution`. Statuses: ``"solved"``; ``"solved_inaccurate"`` at the
    cap with the residuals within ``sqrt(tol)`` (usable, reported as inaccurate);
    ``"infeasible"`` at the cap with a primal residual above it (an interior point without a
    certificate: a hard QP without a feasible point does not converge); ``"failed"`` when a
    Riccati pivot is not positive definite or the data is not finite.
    """
    sol = _unconstrained(qp)
    if sol is None:
        return MultistageSolution(None, None, "failed", 0)
    xs, qs, nus = sol
    sd = _Sides(qp)
    c = qp.sides(xs, qs)
    if sd.m == 0 or (unconstrained_first and (c >= 0).all()):
        return MultistageSolution(xs, qs, "solved", 0, np.zeros(int(sd.soft.sum())))
    return _interior_point(qp, sd, xs, qs, nus, c, iter_limit, tol, mu_tol)


def _scales(qp, sd):
    """Scale of the dual residual (the data's gradient and Hessian entries) and of the primal one."""
    gmax = max([1.0] + [float(np.abs(v).max()) for v in qp.q + qp.r if len(v)]
               + [float(np.abs(M).max()) for M in qp.Q + qp.R if M.size])
    pmax = max([1.0, float(np.abs(sd.h).max()) if sd.m else 1.0]
               + [float(np.abs(v).max()) for v in qp.b if len(v)])
    return gmax, pmax


def _verdict(res_d, res_p, mu, tol, mu_tol):
    """Status of an iterate that did not meet the stopping rule (relative residuals): within
    the square roots of the tolerances it is usable ("solved_inaccurate"); a primal residual
    above it means no feasible point was approached ("infeasible"); else "max_iter_reached"."""
    rt = np.sqrt(tol)
    if res_d <= rt and res_p <= rt and mu <= np.sqrt(mu_tol):
        return "solved_inaccurate"
    if res_p > rt:
        return "infeasible"
    return "max_iter_reached"


def _interior_point(qp, sd, xs, qs, nus, c, iter_limit, tol, mu_tol):
    soft = sd.soft
    m = sd.m
    sig = np.where(soft, np.maximum(-c, 0.0) + 1.0, 0.0)
    s1 = np.maximum(c + sig, 1.0)
    l1 = np.where(soft, 0.5 * sd.rho, 1.0)
    s2 = np.where(soft, sig, 1.0)
    l2 = np.where(soft, 0.5 * sd.rho, 0.0)
    nsoft = int(soft.sum())
    mtot = m + nsoft
    gscale, pscale = _scales(qp, sd)
    gscale = max(gscale, float(sd.rho.max(initial=0.0)))
    it = 0
    status = "max_iter_reached"
    while True:
        lam = [sd.split(l1, n) for n in range(qp.N + 1)]
        rd = _dual_residual(qp, xs, qs, nus, lam)
        rdyn = [qp.A[n] @ xs[n] + qp.B[n] @ qs[n] + qp.b[n] - xs[n + 1] for n in range(qp.N)]
        rds = np.where(soft, qp.reg * sig + sd.rho - l1 - l2, 0.0)
        rp1 = qp.sides(xs, qs) + sig - s1
        rp2 = np.where(soft, sig - s2, 0.0)
        mu = (s1 @ l1 + (s2 @ l2 if nsoft else 0.0)) / mtot
        res_d = max([0.0] + [float(np.abs(v).max()) for a, bq in rd for v in (a, bq) if len(v)]
                    + [float(np.abs(rds).max()) if nsoft else 0.0])
        res_p = max([0.0, float(np.abs(rp1).max()), float(np.abs(rp2).max()) if nsoft else 0.0]
                    + [float(np.abs(v).max()) for v in rdyn if len(v)])
        if res_d <= tol * gscale and res_p <= tol * pscale and mu <= mu_tol * gscale:
            status = "solved"
            break
        verdict = _verdict(res_d / gscale, res_p / pscale, mu / gscale, tol, mu_tol)
        res_p0 = res_p if it == 0 else res_p0
        if it >= iter_limit:
            # at the cap, "infeasible" only when the primal residual made no progress
            status = "max_iter_reached" if verdict == "infeasible" and res_p < 0.1 * res_p0 \
                else verdict
            break
        args = (rd, rdyn, rds, rp1, rp2)
        factors = {}
        aff = _newton(qp, sd, *args, s1 * l1, np.where(soft, s2 * l2, 0.0), s1, l1, s2, l2,
                      factors)
        if aff is None:      # a pivot lost definiteness (the barrier's weights at the round-off)
            status = "failed" if verdict == "max_iter_reached" else verdict
            break
        _, _, _, _, ds1, dl1, ds2, dl2 = aff
        a = min(_max_step(s1, ds1), _max_step(l1, dl1), _max_step(s2, ds2, soft),
                _max_step(l2, dl2, soft))
        mu_aff = ((s1 + a * ds1) @ (l1 + a * dl1)
                  + (((s2 + a * ds2) @ (l2 + a * dl2)) if nsoft else 0.0)) / mtot
        cen = (mu_aff / mu) ** 3
        rc1 = s1 * l1 + ds1 * dl1 - cen * mu
        rc2 = np.where(soft, s2 * l2 + ds2 * dl2 - cen * mu, 0.0)
        step = _newton(qp, sd, *args, rc1, rc2, s1, l1, s2, l2, factors)
        if step is None:
            status = "failed" if verdict == "max_iter_reached" else verdict
            break
        dxs, dqs, dnus, dsig, ds1, dl1, ds2, dl2 = step
        a = 0.995 * min(_max_step(s1, ds1), _max_step(l1, dl1), _max_step(s2, ds2, soft),
                        _max_step(l2, dl2, soft))
        a = min(a, 1.0)
        xs = [x + a * d for x, d in zip(xs, dxs)]
        qs = [q + a * d for q, d in zip(qs, dqs)]
        nus = [v + a * d for v, d in zip(nus, dnus)]
        sig = sig + a * dsig
        s1, l1 = s1 + a * ds1, l1 + a * dl1
        s2 = np.where(soft, s2 + a * ds2, 1.0)
        l2 = np.where(soft, l2 + a * dl2, 0.0)
        it += 1
    ok = status in ("solved", "solved_inaccurate")
    if ok and not all(np.isfinite(v).all() for v in xs + qs):
        status = "failed"
    return MultistageSolution(xs, qs, status, it, sig[soft] if nsoft else np.zeros(0))
