"""Softened condensed QP: what a step solves when the hard QP is infeasible.

Only used after the hard QP of a step was reported infeasible (or failed):
the feasible default path never builds it, so its numerics (and the generated
C that mirrors them) are untouched.

Every row of the state box (estimation and control nodes, terminal box) and
of ``v_hat`` (V) gets an elastic slack pair ``s+, s- >= 0``; input rows (U,
dU) and the pin of the independent MPC stay hard, so an applied input always
satisfies U and dU. The W rows stay hard as well: they bound decision
variables directly, so they can never make the QP infeasible on their own,
and keeping them hard is what bounds the effect of an outlier on the estimate
(it can move ``x_hat`` by at most the W box per sample). With
``s = s+ - s-``:

    l_r <= a_r z + s_r <= u_r        (softened rows, same place as in the hard QP)
    s+, s- >= 0                      (2 ns rows appended)
    cost += rho_r * sum(s+ + s-)     (L1 penalty)

For a V row the slack is the *outlier part* of the measurement: the modelled
noise is ``v_hat = y - h(x_hat) - s`` in both the V row and the residual
``|v_hat|^2_Re`` of Psi_E, so a measurement far outside V pulls the estimate
with a bounded force (at most ``rho`` per unit, like a Huber loss) instead of a
quadratic one.

Penalties. State rows: the exact penalty ``rho = SOFT_PENALTY * max weight``
with ``SOFT_PENALTY = 1e2`` and the max weight the largest eigenvalue of
P0^-1, Qe, Re, Qc, Rc and S (large enough that the softened QP returns the
hard solution when one exists, tested; 1e4 was tried first but OSQP then
rarely converged within 20000 iterations on the van der Pol example). The
softened workspace runs with ``SOFT_OSQP`` (eps 1e-5, max_iter 20000) over the
controller's settings, so a softened step can take longer than a hard one. V rows:
the Huber rate ``rho_v = 2 phi lambda_max(Re) max|V|``, the pull of a
measurement at the edge of V, so an outlier pulls the estimate no harder than
a measurement at the edge of V would (with the exact rate it would drag the
estimate as far as the W box allows). The violation reported in
``StepInfo.violation`` is ``sum(s+ + s-)`` over all softened rows.

The pattern of the softened QP is fixed too (the hard pattern, the slack
columns and the slack rows; in the cost the hard H plus the coupling of the V
slacks, ``SoftCondenser.P_mask``); it has its own OSQP workspace, set up the first
time a step needs it and only updated (``update()``) afterwards.

With DAQP (``solver="daqp"``, the default, and the generated C's ``qp_solver="daqp"``) the
same penalties go to DAQP as soft constraints (:class:`DAQPSoftCondenser`): no slack pairs,
one slack variable per V row whose slack enters the residual; :func:`soft_condenser` picks
the form for a back end.
"""
from __future__ import annotations

import numpy as np

from .condense import INF, CondensedQP, FixedPattern
from .condenser_protocol import CondenserBase

__all__ = ["SoftCondenser", "DAQPSoftCondenser", "soft_condenser", "with_slacks",
           "SOFT_PENALTY", "SOFT_BLOCKS", "SOFT_SETTINGS", "soft_rates",
           "StructuredSoftening"]

#: rho = SOFT_PENALTY * (largest weight of the problem)
SOFT_PENALTY = 1e2
#: OSQP settings of the softened workspace (over the controller's own)
SOFT_OSQP = dict(eps_abs=1e-5, eps_rel=1e-5, max_iter=20000, unconstrained_first=False)
#: settings of the softened QP per solver, over the controller's own (DAQP: the unconstrained
#: shortcut cannot apply, so it is not tried; a softened step of van der Pol takes 11-30
#: working-set changes with DAQPSoftCondenser (114-129 with slack pairs), a cold start can take
#: more than the hard QP's cap of 60, so it keeps DAQP's earlier 1000)
SOFT_SETTINGS = {"osqp": SOFT_OSQP, "daqp": dict(unconstrained_first=False, iter_limit=1000),
                 "riccati": dict(unconstrained_first=False, iter_limit=50)}
#: row blocks of the hard QP that are softened
SOFT_BLOCKS = ("x_est", "x_ctl", "x_term", "v")


def _max_weight(problem):
    mats = [problem.P0_inv, problem.Qe, problem.Re, problem.Qc, problem.Rc, problem.S]
    if problem.Rd is not None:
        mats.append(problem.Rd)
    return max(float(np.max(np.linalg.eigvalsh(0.5 * (M + M.T)))) for M in mats if M.size)


def soft_rates(problem, phi, vlo, vup):
    """``(rho, rho_v)``: the L1 rate of a softened state row and of a softened V row.

    ``rho = SOFT_PENALTY * max weight`` (exact penalty); ``rho_v = 2 phi lambda_max(Re) max|V|``,
    the pull of a measurement at the edge of V (at least 1e-6). ``vlo, vup``: the finite V box
    sides (``-INF``/``INF`` where there is none).
    """
    rho = SOFT_PENALTY * max(_max_weight(problem), 1.0)
    vmax = max(np.max(np.abs(vlo[vlo > -INF]), initial=0.0),
               np.max(np.abs(vup[vup < INF]), initial=0.0))
    lre = float(np.max(np.linalg.eigvalsh(problem.Re)))
    return rho, max(2 * phi * lre * max(vmax, 1e-3), 1e-6)


def _v_residual_map(qp, base, v_rows, slack_rows, n):
    """``(Jz, E)``: the Psi_E residual's Jacobian in ``z`` (padded to ``n`` columns) and in the
    slacks of ``slack_rows`` (the outlier part of a softened V row leaves the residual too), or
    None when the residual has no measurement part."""
    JE, ne, ny = qp.JE, qp.ne, base.ny
    nw = base.base.nw                                     # noise components per stage
    if JE.shape[0] != base.nx + ne * nw + (ne + 1) * ny:
        return None
    E = np.zeros((JE.shape[0], len(slack_rows)))          # d(JE z_soft)/d slack
    r0 = base.nx + ne * nw
    nv = len(base.vi)
    pos = {r: i for i, r in enumerate(slack_rows)}
    for j in range(ne + 1):
        for q, c in enumerate(base.vi):
            row = v_rows[j * nv + q]
            if row not in pos or (qp.l[row] <= -INF and qp.u[row] >= INF):
                continue                                  # no slack, or missing measurement
            E[r0 + j * ny:r0 + (j + 1) * ny, pos[row]] = base.LRe[:, c]
    Jz = JE[:, :n] if JE.shape[1] >= n else np.hstack([JE, np.zeros((JE.shape[0], n - JE.shape[1]))])
    return Jz, E


def with_slacks(qp, nt, lo_t, up_t, phi=0.0, vmap=None, rows=None, linear=None,
                residual=False):
    """``qp`` with ``nt`` slack columns ``t`` appended (``[z; t]``, a ``CondensedQP``).

    Parameters
    ----------
    qp : CondensedQP
        The QP of ``n`` variables and ``m`` rows.
    nt : int
        Number of slack columns.
    lo_t, up_t : (nt,) arrays
        Bounds of the ``nt`` rows ``lo_t <= t <= up_t`` appended after the ``m`` rows.
    phi : float
        Weight of Psi_E in the objective.
    vmap : (Jz, E), optional
        Psi_E's residual is ``Jz z + E t - rE``: the couplings ``2 phi Jz'E``, ``2 phi E'E``
        and ``-2 phi E'rE`` enter H and g. None: the slacks have no quadratic cost.
    rows : (nt,) ints, optional
        Hard row that each slack enters with coefficient 1 (``l <= a z + t <= u``).
    linear : (nt,) array, optional
        Linear cost of the slacks (an L1 rate on a slack that is ``>= 0``).
    residual : bool
        Keep ``[Jz, E]`` as the result's ``JE`` (a later softening sees the slacks in the
        residual); else ``JE`` is the hard QP's.
    """
    n, m = len(qp.g), len(qp.l)
    N = n + nt
    A = np.zeros((m + nt, N))
    A[:m, :n] = qp.A
    if rows is not None:
        A[rows, n + np.arange(nt)] = 1.0
    A[m + np.arange(nt), n + np.arange(nt)] = 1.0
    H = np.zeros((N, N))
    H[:n, :n] = qp.H
    g = np.concatenate([qp.g, np.zeros(nt) if linear is None else linear])
    JE = qp.JE
    if vmap is not None:
        Jz, E = vmap
        B = 2 * phi * (Jz.T @ E)
        H[:n, n:] = B
        H[n:, :n] = B.T
        H[n:, n:] = 2 * phi * (E.T @ E)
        g[n:] -= 2 * phi * (E.T @ qp.rE)
        if residual:
            JE = np.hstack([Jz, E])
    zbar = np.concatenate([qp.zbar, np.zeros(nt)]) if len(qp.zbar) == n else np.zeros(N)
    return CondensedQP(H, g, A, np.concatenate([qp.l, lo_t]), np.concatenate([qp.u, up_t]),
                       qp.M, qp.m, JE, qp.rE, qp.JC, qp.rC, qp.ne, zbar, qp.Aj)


class SoftCondenser(CondenserBase, FixedPattern):
    """The softened QP of a condenser (``z_soft = [z; s+; s-]``).

    Parameters
    ----------
    cond : Condenser
        The hard condenser (any role; a worst-case condenser is softened on
        the rows of its base condenser).
    """

    def __init__(self, cond):
        self.cond = cond
        self.base = base = cond.base
        self.problem = cond.problem
        self.phi = cond.phi
        rows = [np.arange(base.blocks[b].start, base.blocks[b].stop) for b in SOFT_BLOCKS
                if b in base.blocks]
        self.rows = np.concatenate(rows).astype(int) if rows else np.zeros(0, int)
        self.ns = len(self.rows)
        self.rho, rho_v = soft_rates(self.problem, self.phi, base.vlo, base.vup)
        vb = base.blocks.get("v", slice(0, 0))
        self.v_rows = np.arange(vb.start, vb.stop)
        rates = np.full(self.ns, self.rho)
        if len(self.v_rows):
            rates[np.isin(self.rows, self.v_rows)] = rho_v
        self.rates = np.concatenate([rates, rates])
        self._pattern_ready = False

    # -- pattern ---------------------------------------------------------------
    def _make_pattern(self, qp):
        _, A = self.cond.csc(qp)
        n, m, ns = len(qp.g), len(qp.l), self.ns
        self.n, self.m = n, m
        S = np.zeros((m + 2 * ns, n + 2 * ns), bool)
        A = A.tocoo()
        S[A.row, A.col] = True
        S[self.rows, n + np.arange(ns)] = True
        S[self.rows, n + ns + np.arange(ns)] = True
        S[m + np.arange(2 * ns), n + np.arange(2 * ns)] = True
        self._set_pattern(S, self.P_mask(n))
        self._pattern_ready = True

    def coupled(self):
        """Slack columns (of the 2 ns) with cost terms: the V slacks when phi > 0."""
        cv = np.isin(self.rows, self.v_rows) if self.phi > 0 else np.zeros(self.ns, bool)
        return np.concatenate([cv, cv])

    def P_mask(self, n):
        """Structural nonzeros of triu(H_soft): the hard H (dense triu), and for each coupled
        slack column the z rows and the coupled slack rows (the generated C fills the same)."""
        ns = self.ns
        P = np.zeros((n + 2 * ns, n + 2 * ns), bool)
        P[:n, :n] = True
        c = np.flatnonzero(self.coupled())
        P[:n, n + c] = True
        P[np.ix_(n + c, n + c)] = True
        return np.triu(P)

    # -- per step --------------------------------------------------------------
    def soften(self, qp):
        """The softened QP of a hard condensed QP (a ``CondensedQP`` in ``[z; s+; s-]``)."""
        if not self._pattern_ready:
            self._make_pattern(qp)
        n, m, ns = self.n, self.m, self.ns
        N = n + 2 * ns
        # slack -> row map: D (m x ns), a_r z + (s+ - s-)_r
        D = np.zeros((m, ns))
        D[self.rows, np.arange(ns)] = 1.0
        A = np.zeros((m + 2 * ns, N))
        A[:m, :n] = qp.A
        A[:m, n:n + ns] = D
        A[:m, n + ns:] = -D
        A[m:, n:] = np.eye(2 * ns)
        lo = np.concatenate([qp.l, np.zeros(2 * ns)])
        up = np.concatenate([qp.u, np.full(2 * ns, INF)])
        H = np.zeros((N, N))
        H[:n, :n] = qp.H
        g = np.concatenate([qp.g, self.rates])
        # V slacks: the outlier part leaves the residual of Psi_E too
        vmap = _v_residual_map(qp, self.base, self.v_rows, self.rows, n) \
            if self.phi > 0 and len(self.base.vi) else None
        if vmap is not None:
            Jz, E = vmap
            J = np.hstack([Jz, E, -E])
            J0 = np.hstack([Jz, np.zeros((Jz.shape[0], 2 * ns))])
            H += 2 * self.phi * (J.T @ J - J0.T @ J0)
            g -= 2 * self.phi * ((J - J0).T @ qp.rE)
        zbar = np.concatenate([qp.zbar, np.zeros(2 * ns)]) if len(qp.zbar) == n else None
        sq = CondensedQP(H, g, A, lo, up, qp.M, qp.m, qp.JE, qp.rE, qp.JC, qp.rC, qp.ne,
                         zbar if zbar is not None else np.zeros(N), qp.Aj)
        return sq

    def slack_columns(self, n):
        """Columns of the slacks ``s+, s-`` in a softened QP of ``n`` variables."""
        return np.arange(n - 2 * self.ns, n)

    def bound_rows(self, n, m):
        """Simple-bound rows (see ``Condenser.bound_rows``): the hard QP's unsoftened ones
        and the ``s >= 0`` rows of the slacks."""
        ns = self.ns
        r, c = self.cond.bound_rows(n - 2 * ns, m - 2 * ns)
        keep = ~np.isin(r, self.rows)
        return (np.concatenate([r[keep], m - 2 * ns + np.arange(2 * ns)]),
                np.concatenate([c[keep], n - 2 * ns + np.arange(2 * ns)]))

    def split(self, x):
        """``(x_hard, violation)`` of a softened solution: the hard QP's variables and sum(s)."""
        n, ns = self.n, self.ns
        s = np.maximum(x[n:n + 2 * ns], 0.0)
        return x[:n], float(np.sum(s))

    def warm_primal(self, qp_hard, x_hard):
        return np.concatenate([x_hard, np.zeros(2 * self.ns)])


class DAQPSoftCondenser(SoftCondenser):
    """The softened QP in the form DAQP solves it: the same penalties without slack pairs.

    DAQP relaxes a constraint marked soft itself: the objective gains
    ``w s + s^2 / (2 rho)`` for its violation ``s >= 0`` (its slack is implicit, it costs no
    variable), which is the L1 rate of :class:`SoftCondenser` plus the small quadratic weight
    ``qp.DAQP_REGULARISATION`` the slack pairs got. So:

    * the state rows (and the V rows when ``phi = 0``) are DAQP soft constraints, in place,
      with their rates (``soft_rows``, ``soft_rates``); the box of ``x_{k-ne}`` stays a
      simple bound (a soft one);
    * a V row whose slack enters the residual of Psi_E (``phi > 0``) gets one free slack
      variable ``t`` (``= s+ - s-``): ``l <= a z + t <= u`` stays hard, ``t`` is in the
      residual as in :meth:`SoftCondenser.soften`, and its L1 rate is a soft simple bound
      ``0 <= t <= 0`` (rows ``m .. m + nt`` appended).

    ``z_soft = [z; t]`` has ``nt`` (0 without coupled V rows) variables more than the hard QP
    instead of ``2 ns``: van der Pol Ne = Nc = 10 with a V box 43 against 138, which is what
    lets DAQP's dense workspace of the softened QP fit the Cortex-M4 (docs/codegen.md).
    """

    def __init__(self, cond):
        super().__init__(cond)
        cv = self.coupled()[:self.ns]
        self.t_rows = self.rows[cv]             # hard rows with a slack variable t
        self.t_rates = self.rates[:self.ns][cv]
        self.nt = len(self.t_rows)
        self.native_rows = self.rows[~cv]       # hard rows DAQP softens in place
        self.native_rates = self.rates[:self.ns][~cv]
        self._last = None

    def soften(self, qp):
        """The softened QP of a hard condensed QP (a ``CondensedQP`` in ``[z; t]``)."""
        n, m, nt = len(qp.g), len(qp.l), self.nt
        self.n, self.m = n, m
        vmap = _v_residual_map(qp, self.base, self.v_rows, self.t_rows, n) if nt else None
        sq = with_slacks(qp, nt, np.zeros(nt), np.zeros(nt), self.phi, vmap, rows=self.t_rows)
        self._last = sq
        return sq

    def soft_rows(self, n, m):
        """``(rows, rates)``: the rows of a softened QP of ``n`` variables and ``m`` rows that
        are DAQP soft constraints, and their L1 rates (with those of a hard QP that has soft
        rows of its own, the Huber QP of :mod:`rtmhempc.huber`)."""
        rows = [self.native_rows, m - self.nt + np.arange(self.nt)]
        rates = [self.native_rates, self.t_rates]
        inner = self.cond.soft_rows
        if inner is not None:
            r, w = inner(n - self.nt, m - self.nt)
            rows.append(r)
            rates.append(w)
        return np.concatenate(rows), np.concatenate(rates)

    def slack_columns(self, n):
        """Columns of the slack variables ``t`` in a softened QP of ``n`` variables (and the
        hard QP's own slack columns, if it has any)."""
        inner = self.cond.slack_columns
        own = np.arange(n - self.nt, n)
        return own if inner is None else np.concatenate([inner(n - self.nt), own])

    def bound_rows(self, n, m):
        """Simple-bound rows: all of the hard QP's (softened in place where they are state rows)
        and the rows ``0 <= t <= 0`` of the slack variables."""
        nt = self.nt
        r, c = self.cond.bound_rows(n - nt, m - nt)
        return (np.concatenate([r, m - nt + np.arange(nt)]),
                np.concatenate([c, n - nt + np.arange(nt)]))

    def split(self, x):
        """``(x_hard, violation)``: the hard QP's variables and the sum of the slacks (the
        violations of the soft rows by the solution and ``|t|``)."""
        n, sq = self.n, self._last
        r = self.native_rows
        az = sq.A[r] @ x
        viol = np.maximum(np.maximum(sq.l[r] - az, az - sq.u[r]), 0.0)
        return x[:n], float(np.sum(viol) + np.sum(np.abs(x[n:n + self.nt])))

    def warm_primal(self, qp_hard, x_hard):
        return np.concatenate([x_hard, np.zeros(self.nt)])


def soft_condenser(cond, solver):
    """The softened QP of ``cond`` for a back end: :class:`DAQPSoftCondenser` for ``"daqp"``,
    else :class:`SoftCondenser` (slack pairs)."""
    if cond.structured:
        return StructuredSoftening()
    return DAQPSoftCondenser(cond) if solver == "daqp" else SoftCondenser(cond)


class StructuredSoftening(CondenserBase):
    """The softened QP of the structured path: the stage QP's own softened form
    (:meth:`rtmhempc.stages.StageQP.softened`); its solution is ``[z; sig]``, ``sig`` the soft
    sides' violations."""

    structured = True

    def __init__(self):
        self.nz = None

    def soften(self, qp):
        self.nz = len(qp.zbar)
        return qp.softened()

    def warm_primal(self, qp_hard, x_hard):
        return x_hard

    def split(self, x):
        """``(z, violation)``: the hard QP's variables and the sum of the slacks."""
        return x[:self.nz], float(np.sum(np.maximum(x[self.nz:], 0.0)))
