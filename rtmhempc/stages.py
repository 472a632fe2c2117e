"""The window's LTV QP as a multistage QP (no condensing): the structured path's condenser.

Same linearisation, data and decision variables as :class:`rtmhempc.condense.Condenser`, but the
states are kept as stage variables instead of being eliminated. Stages ``n = 0..N``,
``N = ne + Nc``; node ``n`` has the state ``x_n``; stage ``n`` has the input ``q_n``: the noise
``w_n`` (``nw`` components, ``Problem(G=...)``) in the estimation window (``n < ne``), ``u_i``
(``i = n - ne``) at the first stage of each input block in the control window, none inside a
block (``Problem(u_blocks=...)``: ``u_i = u_{i-1}``) and at the last node. The dynamics are the
condenser's linearisation along the nominal::

    x_{n+1} = Fv_n + A_n (x_n - X_n) + G w_n                (n < ne; G = I without channels)
    x_{n+1} = Fv_n + A_n (x_n - X_n) + B_n (u_i - ubar_i)   (n = ne + i)

A control node ``ne + i`` (``0 < i < Nc``) carries ``u_{i-1}`` in its state (``nx + nu``) where
stage ``i`` needs it: inside a block (its input is the carried one, no free input) and, with
input-rate terms (``Rd``, ``du_bounds``), at a block's first stage, so ``u_i - u_{i-1}`` is a row
of that stage (``u_{-1}``, the last applied input, is data: the first rate row is an input row).
As on the dense path, ``Rc`` weighs every stage, the input rows and the rate terms are once per
block. Costs are the condenser's residual blocks, each on the stage it touches (arrival on
``x_0``, the output residuals on the estimation nodes, Qe on ``w``, Qc/S on the control nodes,
Rc and Rd on the inputs), with the condenser's weights ``2 phi`` and ``2 (1 - phi)``; bounds are
rows of their stage. The independent MPC's pin is ``x_0`` given, not a row. The solution maps
back to the condenser's ``z`` (the padded noises zero), so the controllers read it the same way.

The softened QP (:meth:`StageQP.softened`) softens the rows the dense path softens (state box,
terminal box, V) with the same L1 rates (:func:`rtmhempc.soft.soft_rates`); with ``phi > 0`` a V
row's violation is a variable ``t`` of its stage that also leaves the output residual (the
outlier part), as in :class:`rtmhempc.soft.DAQPSoftCondenser`.
"""
from __future__ import annotations

import numpy as np

from .condense import INF, RoleLayout
from .condenser_protocol import CondenserBase
from .problem import psd_sqrt
from .reference import Reference
from .riccati import SOFT_REGULARISATION, MultistageQP
from .soft import soft_rates

__all__ = ["StageCondenser", "StageQP", "default_solver", "STRUCTURED_NX", "STRUCTURED_N"]

#: the generated C's default (``generate(qp_solver=None)``) takes the structured path for plants
#: of at least this many states (the augmented ones included) ...
STRUCTURED_NX = 8
#: ... and both defaults (``solver="auto"`` too) for windows of at least this many stages
#: (Ne + Nc): the condensed Hessian of an unstable plant grows with the square of the horizon's
#: growth factor (docs/structured.md)
STRUCTURED_N = 60


def default_solver(problem, generated=False, dense_ram=None, ram=None):
    """``"riccati"`` or ``"daqp"``: the QP solver the default picks for ``problem``.

    The rule, measured in docs/structured.md: the structured path for ``Ne + Nc >= STRUCTURED_N``
    (long horizons, where the dense Hessian of an unstable plant is singular to double
    precision) and, in generated C (``generated=True``), for ``nx >= STRUCTURED_NX`` too (there
    its step takes fewer instructions than condensing, the unconstrained shortcut included; the
    Python reference loops over the stages in NumPy and stays slower than the dense Python
    path); dense DAQP otherwise, and always for ``disturbance="worst_case"`` (its
    maximisation is a dense problem). In generated C, also the structured path when the dense
    tree's static RAM estimate ``dense_ram`` exceeds the target's RAM ``ram`` (``generate``
    then keeps the structured tree where its own estimate fits ``ram``; bytes; the
    structured path's memory is linear in the horizon: the cart-pole with the softened QP,
    float on the Cortex-M4F, 141 KB dense against 62 KB, docs/structured.md).

    Parameters
    ----------
    problem : Problem
    generated : bool
        The rule of ``generate(qp_solver=None)`` (else of ``solver="auto"``).
    dense_ram, ram : int, optional
        The dense tree's RAM estimate (``codegen.size.estimate``) and the target's RAM.
    """
    core = problem.core
    if core.disturbance == "worst_case" or not structured_supports(problem):
        return "daqp"
    if core.Ne + core.Nc >= STRUCTURED_N or (generated and core.model.nx >= STRUCTURED_NX):
        return "riccati"
    if generated and dense_ram is not None and ram is not None and dense_ram > ram:
        return "riccati"
    return "daqp"


def structured_supports(problem):
    """Whether the structured path takes ``problem``'s stage form: noise channels (``G``) and
    input blocking (``u_blocks``) it does; not yet the Huber measurement cost (``v_huber``,
    rtmhempc.huber)."""
    return problem.v_huber is None


def check_structured(problem, name="solver"):
    """``ValueError`` naming ``name`` where the structured path does not take ``problem``."""
    if not structured_supports(problem):
        raise ValueError(f"{name}='riccati' (the structured path) does not take v_huber yet "
                         f"(the stage form with outlier parts is not wired); use "
                         f"{name}='daqp' (or 'osqp'), the default for it")


class _Block:
    """A residual ``Jx x_n + Jq q_n - r`` of stage ``n`` with weight ``wt`` in the objective
    (``wt |.|^2``) and its cost tag (``"E"``: Psi_E, ``"C"``: Psi_C)."""

    __slots__ = ("n", "Jx", "Jq", "r", "wt", "tag", "kind")

    def __init__(self, n, Jx, Jq, r, wt, tag, kind=None):
        self.n, self.Jx, self.Jq, self.r, self.wt, self.tag = n, Jx, Jq, r, wt, tag
        self.kind = kind


class _Rows:
    """Rows ``l <= Dx x_n + Dq q_n <= u`` of stage ``n`` with a soft rate (NaN: stays hard)."""

    __slots__ = ("n", "Dx", "Dq", "lo", "up", "rate", "kind", "present")

    def __init__(self, n, Dx, Dq, lo, up, rate, kind=None, present=None):
        self.n, self.Dx, self.Dq, self.lo, self.up, self.rate = n, Dx, Dq, lo, up, rate
        self.kind, self.present = kind, present


def _unit(idx, n):
    E = np.zeros((len(idx), n))
    E[np.arange(len(idx)), idx] = 1.0
    return E


class StageQP:
    """One step's multistage QP plus what the controllers read (``zbar``, ``states``, ``costs``).

    ``stage_qp`` is the :class:`rtmhempc.riccati.MultistageQP` the solver takes; ``to_z`` and
    ``from_z`` map between its stage variables and the condenser's ``z``.
    """

    structured = True

    def __init__(self, cond, lin, soft=False):
        self.cond, self.lin, self.soft = cond, lin, soft
        self.ne = lin["ne"]
        self.zbar = lin["zbar"]
        self.infeasible = False
        self._assemble()
        # what the controllers' generic code reads (no dense H, A: zero-size stand-ins)
        self.g = np.zeros(cond.nz)
        self.l = self.u = np.zeros(0)
        self.H, self.A = np.zeros((0, 0)), np.zeros((0, cond.nz))
        self.Aj, self.m = lin["A"], lin["X"]

    # -- assembly ----------------------------------------------------------------------
    def _assemble(self):
        c, L = self.cond, self.lin
        ne, N = L["ne"], L["N"]
        nxs = [c.node_dim(n, ne) for n in range(N + 1)]
        nq0 = [c.input_dim(n, ne) for n in range(N + 1)]
        blocks, rows = c.blocks_of(L, nxs, nq0)
        self.nt = [0] * (N + 1)
        if self.soft:
            blocks, rows = self._soft_slacks(blocks, rows, nxs, nq0)
        nqs = [q + t for q, t in zip(nq0, self.nt)]
        self.nxs, self.nqs, self.nq0 = nxs, nqs, nq0
        self.blocks = [self._padded_block(b, nqs) for b in blocks]
        Q = [np.zeros((nxs[n], nxs[n])) for n in range(N + 1)]
        S = [np.zeros((nqs[n], nxs[n])) for n in range(N + 1)]
        R = [np.zeros((nqs[n], nqs[n])) for n in range(N + 1)]
        qv = [np.zeros(nxs[n]) for n in range(N + 1)]
        rv = [np.zeros(nqs[n]) for n in range(N + 1)]
        for b in self.blocks:
            w = 2.0 * b.wt
            n = b.n
            Q[n] += w * (b.Jx.T @ b.Jx)
            S[n] += w * (b.Jq.T @ b.Jx)
            R[n] += w * (b.Jq.T @ b.Jq)
            qv[n] -= w * (b.Jx.T @ b.r)
            rv[n] -= w * (b.Jq.T @ b.r)
        A, B, bb = c.dynamics_of(L, nxs, nqs)
        G, h, rate = self._sides(rows, nxs, nqs)
        x0 = L["x_pin"] if c.pin else None
        diag = [float(np.max(np.diag(M), initial=0.0)) for M in Q + R if M.size]
        reg = SOFT_REGULARISATION * max([1.0] + diag)
        for n, nt in enumerate(self.nt):      # a slack t without a cost (a missing measurement)
            if nt:
                d = np.arange(self.nq0[n], self.nqs[n])
                R[n][d, d] += np.where(np.diag(R[n])[d] > 0, 0.0, reg)
        self.stage_qp = MultistageQP(Q, S, R, qv, rv, A, B, bb, G, h, rate, x0, reg)

    def _padded_block(self, b, nqs):
        Jq = b.Jq
        if Jq.shape[1] < nqs[b.n]:
            Jq = np.hstack([Jq, np.zeros((Jq.shape[0], nqs[b.n] - Jq.shape[1]))])
        return _Block(b.n, b.Jx, Jq, b.r, b.wt, b.tag, b.kind)

    def _soft_slacks(self, blocks, rows, nxs, nq0):
        """The V rows' slack variables ``t`` (``phi > 0``): columns of their stage's input,
        in the V row and in the output residual; ``0 <= t <= 0`` soft with the V rate."""
        c = self.cond
        if not (c.phi > 0 and c.role != "control" and len(c.vi)):
            return blocks, rows
        out_rows, t_mask = [], {}
        for rw in rows:
            if rw.kind != "v":
                out_rows.append(rw)
                continue
            nv = len(rw.lo)
            self.nt[rw.n] = nv
            Dq = np.hstack([rw.Dq, np.eye(nv)])
            out_rows.append(_Rows(rw.n, rw.Dx, Dq, rw.lo, rw.up, np.full(nv, np.nan)))
            out_rows.append(_Rows(rw.n, np.zeros((nv, nxs[rw.n])),
                                  np.hstack([np.zeros((nv, nq0[rw.n])), np.eye(nv)]),
                                  np.zeros(nv), np.zeros(nv), rw.rate))
            t_mask[rw.n] = rw.present
        out_blocks = []
        for b in blocks:
            if b.kind == "y" and self.nt[b.n]:
                E = c.LRe[:, c.vi] * t_mask[b.n][None, :]
                out_blocks.append(_Block(b.n, b.Jx, np.hstack([b.Jq, E]), b.r, b.wt, b.tag, "y"))
            else:
                out_blocks.append(b)
        return out_blocks, out_rows

    def _sides(self, rows, nxs, nqs):
        """Per stage: ``G [x; q] - h >= 0`` for each finite side and its rate."""
        c = self.cond
        N = len(nxs) - 1
        G = [[] for _ in range(N + 1)]
        h = [[] for _ in range(N + 1)]
        rate = [[] for _ in range(N + 1)]
        for rw in rows:
            n = rw.n
            soft = self.soft and np.isfinite(rw.rate).any()
            Dq = rw.Dq
            if Dq.shape[1] < nqs[n]:
                Dq = np.hstack([Dq, np.zeros((Dq.shape[0], nqs[n] - Dq.shape[1]))])
            D = np.hstack([rw.Dx, Dq])
            rr = rw.rate if soft else np.full(len(rw.lo), np.nan)
            if c.pin and n == 0 and not np.any(Dq) and not soft:
                # rows of the pinned x_0 alone are constants: met (dropped) or infeasible
                v = rw.Dx @ self.lin["x_pin"]
                if np.any(v < rw.lo) or np.any(v > rw.up):
                    self.infeasible = True
                continue
            lo_ok, up_ok = rw.lo > -INF, rw.up < INF
            G[n] += [D[lo_ok], -D[up_ok]]
            h[n] += [rw.lo[lo_ok], -rw.up[up_ok]]
            rate[n] += [rr[lo_ok], rr[up_ok]]
        cat = lambda parts, w: np.vstack(parts) if parts else np.zeros((0, w))  # noqa: E731
        G = [cat(G[n], nxs[n] + nqs[n]) for n in range(N + 1)]
        h = [np.concatenate(v) if v else np.zeros(0) for v in h]
        rate = [np.concatenate(v) if v else np.zeros(0) for v in rate]
        return G, h, rate

    # -- the solver's view ----------------------------------------------------------
    def softened(self):
        """The softened QP of this step (the same linearisation)."""
        return StageQP(self.cond, self.lin, soft=True)

    def to_z(self, xs, qs):
        """The condenser's ``z`` of a stage solution (a block's input from its first stage)."""
        c, ne, nw, nu = self.cond, self.ne, self.cond.nw, self.cond.nu
        z = np.zeros(c.nz)
        z[:c.nx] = xs[0][:c.nx]
        for n in range(ne):
            z[c.iw0 + n * nw:c.iw0 + (n + 1) * nw] = qs[n][:nw]
        for b, i in enumerate(c.u_start):
            z[c.iu0 + b * nu:c.iu0 + (b + 1) * nu] = qs[ne + i][:nu]
        return z

    def from_z(self, z):
        """``(xs, qs)``: the stage variables of ``z`` (states by the stage dynamics, t = 0)."""
        c, ne, sq, nw, nu = self.cond, self.ne, self.stage_qp, self.cond.nw, self.cond.nu
        qs = []
        for n in range(sq.N + 1):
            q = np.zeros(self.nqs[n])
            if n < ne:
                q[:nw] = z[c.iw0 + n * nw:c.iw0 + (n + 1) * nw]
            elif self.nq0[n]:
                b = c.u_block[n - ne]
                q[:nu] = z[c.iu0 + b * nu:c.iu0 + (b + 1) * nu]
            qs.append(q)
        x = z[:c.nx].copy()
        xs = [x]
        for n in range(sq.N):
            x = sq.A[n] @ x + sq.B[n] @ qs[n] + sq.b[n]
            xs.append(x)
        return xs, qs

    # -- what the controllers read ------------------------------------------------------
    def states(self, z):
        """Predicted states of all window nodes (nodes x nx) at ``z``."""
        xs, _ = self.from_z(z)
        return np.array([x[:self.cond.nx] for x in xs])

    def costs(self, z):
        """``(Psi_E, Psi_C)`` of the LTV model at ``z``."""
        xs, qs = self.from_z(z)
        out = {"E": 0.0, "C": 0.0}
        for b in self.blocks:
            e = b.Jx @ xs[b.n] + b.Jq @ qs[b.n] - b.r
            out[b.tag] += float(e @ e)
        return out["E"], out["C"]

    def finite(self):
        """True when the stage data is usable (finite, bounds not crossed)."""
        sq = self.stage_qp
        mats = sq.Q + sq.S + sq.R + sq.q + sq.r + sq.A + sq.B + sq.b + sq.G
        if not all(np.isfinite(M).all() for M in mats):
            return False
        return not any(np.isnan(v).any() for v in sq.h)


class StageCondenser(CondenserBase, RoleLayout):
    """Builds the multistage QP of a problem in one of the condenser's three roles.

    Parameters
    ----------
    problem : Problem
    role : {"simultaneous", "estimation", "control"}
        As for :class:`rtmhempc.condense.Condenser`.

    Raises
    ------
    ValueError
        For ``disturbance="worst_case"`` (its inner maximisation is a dense problem; use the
        dense path, ``solver="daqp"``).
    """

    step_faults = ()
    structured = True

    def __init__(self, problem, role="simultaneous"):
        check_structured(problem)
        if problem.disturbance == "worst_case" and role != "estimation":
            raise ValueError("solver='riccati' (the structured path) does not take "
                             "disturbance='worst_case': its maximisation over the future w is "
                             "solved on the dense path; use solver='daqp' (or 'osqp')")
        self._role_layout(problem, role)
        mdl, Ne, Nc = problem.model, self.Ne, self.Nc
        self.zscale = np.ones(self.nz)      # the Riccati recursion needs no variable scaling
        self.LRd = psd_sqrt(problem.Rd) if problem.Rd is not None and Nc else None
        #: nodes after the first control stage carry u_{i-1} (input-rate terms present)
        self.rate = bool(Nc) and (self.LRd is not None or len(self.di) > 0)
        self.box_lo, self.box_hi = problem.state_box()
        self.reference0 = Reference(problem) if Nc else None
        self.x_rate, self.v_rate = soft_rates(problem, self.phi, self.vlo, self.vup)
        self._LP_key, self._LP = None, None
        for ne in range(Ne + 1):             # compile every window length's function now
            mdl.window(ne + Nc, 0 if role == "control" else ne + 1, None)

    def block_start(self, i):
        """True when control stage ``i`` starts an input block (it has a free input)."""
        return not self.blocked or self.u_start[self.u_block[i]] == i

    def carries(self, i):
        """True when control node ``i`` (``0 < i < Nc``) carries ``u_{i-1}`` in its state: its
        stage holds it (inside a block) or rates it (input-rate terms)."""
        return 0 < i < self.Nc and (self.rate or not self.block_start(i))

    def node_dim(self, n, ne):
        """State size of node ``n`` in a window of ``ne`` estimation stages."""
        return self.nx + (self.nu if n > ne and self.carries(n - ne) else 0)

    def input_dim(self, n, ne):
        """Input size of stage ``n`` (without the softened V slacks): ``nw`` in the estimation
        window, ``nu`` at a block's first control stage, else 0."""
        if n < ne:
            return self.nw
        return self.nu if n < ne + self.Nc and self.block_start(n - ne) else 0

    # -- per step ---------------------------------------------------------------------
    def build(self, ne, x0bar, wbar, ubar, Y, U_applied, prior, P_inv, u_prev, x_pin=None,
              Y_mask=None, ref=None, params=None, U_out=None):
        """Linearise along the nominal (as ``Condenser.build``) and keep the stages.

        Same arguments as :meth:`rtmhempc.condense.Condenser.build`; returns a
        :class:`StageQP`.
        """
        nx, nu, ny, Nc = self.nx, self.nu, self.ny, self.Nc
        mdl = self.problem.model
        N = ne + Nc
        x0bar = np.clip(x0bar, self.box_lo, self.box_hi)
        ub, Uc = self.u_nominal(ubar) if Nc else (np.zeros((0, nu)), np.zeros((0, nu)))
        wbar = np.asarray(wbar, float).reshape(ne, self.nw)
        Uall = np.vstack([np.asarray(U_applied).reshape(ne, nu), Uc])
        Wall = np.vstack([self.noise_states(wbar), np.zeros((Nc, nx))])
        n_out = 0 if self.role == "control" else ne + 1
        Ps, Po = (None, None) if params is None else params
        X, Fv, Aj, Bj, hX, C = mdl.window(N, n_out, None)(
            x0bar, Uall.T, Wall.T, self.box_lo, self.box_hi,
            None if Ps is None else np.asarray(Ps).T, None if Po is None else np.asarray(Po)[:n_out].T,
            None if U_out is None else np.asarray(U_out, float).reshape(-1, nu)[:n_out].T)
        zbar = np.zeros(self.nz)
        zbar[:nx] = x0bar
        zbar[self.iw0:self.iw0 + ne * self.nw] = wbar.reshape(-1)
        zbar[self.iu0:] = ub.reshape(-1)
        lin = dict(ne=ne, N=N, zbar=zbar, X=np.asarray(X).T, Fv=np.asarray(Fv).T,
                   A=np.asarray(Aj).reshape(nx, N, nx).transpose(1, 0, 2),
                   B=np.asarray(Bj).reshape(nx, N, nu).transpose(1, 0, 2),
                   hX=np.asarray(hX).T, C=np.asarray(C).reshape(ny, n_out, nx).transpose(1, 0, 2),
                   Y=np.asarray(Y, float), mask=Y_mask, ubar=Uc,
                   prior=np.asarray(prior, float), P_inv=P_inv, u_prev=np.asarray(u_prev, float),
                   x_pin=None if x_pin is None else np.asarray(x_pin, float),
                   ref=(self.reference0 if ref is None else ref) if Nc else None)
        return StageQP(self, lin)

    def dynamics_of(self, L, nxs, nqs):
        """``(A, B, b)`` of the stages (the condenser's linearisation, held inputs carried)."""
        nx, nu, ne, N = self.nx, self.nu, L["ne"], L["N"]
        A, B, b = [], [], []
        for n in range(N):
            An = np.zeros((nxs[n + 1], nxs[n]))
            Bn = np.zeros((nxs[n + 1], nqs[n]))
            bn = np.zeros(nxs[n + 1])
            An[:nx, :nx] = L["A"][n]
            bn[:nx] = L["Fv"][n] - L["A"][n] @ L["X"][n]
            if n < ne:
                Bn[:nx, :self.nw] = np.eye(nx) if self.G is None else self.G
            else:
                i = n - ne
                bn[:nx] -= L["B"][n] @ L["ubar"][i]
                free = self.block_start(i)    # u_i: the stage's input, or the carried u_{i-1}
                if free:
                    Bn[:nx, :nu] = L["B"][n]
                else:
                    An[:nx, nx:nx + nu] = L["B"][n]
                if nxs[n + 1] > nx:           # node i + 1 carries u_i
                    if free:
                        Bn[nx:nx + nu, :nu] = np.eye(nu)
                    else:
                        An[nx:nx + nu, nx:nx + nu] = np.eye(nu)
            A.append(An)
            B.append(Bn)
            b.append(bn)
        return A, B, b

    def _arrival_sqrt(self, P_inv):
        if self._LP_key is None or not np.array_equal(self._LP_key, P_inv):
            self._LP_key, self._LP = np.array(P_inv, copy=True), psd_sqrt(P_inv)
        return self._LP

    def blocks_of(self, L, nxs, nqs):
        """The residual blocks and the rows of one window's stages."""
        blocks, rows = [], []
        if self.role != "control":
            self._estimation(L, nxs, nqs, blocks, rows)
        if self.Nc:
            self._control(L, nxs, nqs, blocks, rows)
        self._state_rows(L, nxs, nqs, rows)
        return blocks, rows

    def _estimation(self, L, nxs, nqs, blocks, rows):
        nx, ne, phi = self.nx, L["ne"], self.phi
        LP = self._arrival_sqrt(L["P_inv"])
        blocks.append(_Block(0, LP, np.zeros((nx, nqs[0])), LP @ L["prior"], phi, "E"))
        nw = self.nw
        for n in range(ne):
            Jq = np.zeros((nw, nqs[n]))
            Jq[:, :nw] = self.LQe
            blocks.append(_Block(n, np.zeros((nw, nxs[n])), Jq, np.zeros(nw), phi, "E"))
        Y, C, X, hX = L["Y"], L["C"], L["X"], L["hX"]
        mask = np.ones(Y.shape, bool) if L["mask"] is None else np.asarray(L["mask"], bool)
        for j in range(ne + 1):
            Cj = C[j] * mask[j][:, None]
            rj = np.where(mask[j], np.where(np.isfinite(Y[j]), Y[j], 0.0) - hX[j] + C[j] @ X[j], 0.0)
            Jx = np.zeros((self.ny, nxs[j]))
            Jx[:, :nx] = self.LRe @ Cj
            blocks.append(_Block(j, Jx, np.zeros((self.ny, nqs[j])), self.LRe @ rj, phi, "E", "y"))
            if len(self.vi):
                present = mask[j][self.vi]
                lo = np.where(present, rj[self.vi] - self.vup, -INF)
                up = np.where(present, rj[self.vi] - self.vlo, INF)
                Dx = np.zeros((len(self.vi), nxs[j]))
                Dx[:, :nx] = C[j][self.vi]
                rows.append(_Rows(j, Dx, np.zeros((len(self.vi), nqs[j])), lo, up,
                                  np.full(len(self.vi), self.v_rate), "v", present.astype(float)))
        for n in range(ne):
            if len(self.wi):
                rows.append(_Rows(n, np.zeros((len(self.wi), nxs[n])), _unit(self.wi, nqs[n]),
                                  self.wlo, self.wup, np.full(len(self.wi), np.nan)))

    def _control(self, L, nxs, nqs, blocks, rows):
        nx, nu, ne, Nc = self.nx, self.nu, L["ne"], self.Nc
        wt = 1.0 - self.phi
        ref = L["ref"]
        w = ref.weighted
        for i in range(Nc + 1):
            n = ne + i
            Lc = (self.LQc if i < Nc else self.LS) * w[i][None, :]
            Jx = np.zeros((nx, nxs[n]))
            Jx[:, :nx] = Lc
            blocks.append(_Block(n, Jx, np.zeros((nx, nqs[n])), Lc @ ref.x_filled[i], wt, "C"))
        for i in range(Nc):
            n = ne + i
            Jq = np.zeros((nu, nqs[n]))
            Jx = np.zeros((nu, nxs[n]))
            if not self.block_start(i):       # the held input: Rc on the carried u_{i-1}
                Jx[:, nx:nx + nu] = self.LRc
                blocks.append(_Block(n, Jx, Jq, self.LRc @ ref.u[i], wt, "C"))
                continue
            Jq[:, :nu] = self.LRc
            blocks.append(_Block(n, Jx, Jq, self.LRc @ ref.u[i], wt, "C"))
            if self.LRd is not None:
                Jq = np.zeros((nu, nqs[n]))
                Jq[:, :nu] = self.LRd
                Jx = np.zeros((nu, nxs[n]))
                r = np.zeros(nu)
                if i == 0:
                    r = self.LRd @ L["u_prev"]
                else:
                    Jx[:, nx:nx + nu] = -self.LRd
                blocks.append(_Block(n, Jx, Jq, r, wt, "C"))
            hard = np.full(len(self.ui), np.nan)
            if len(self.ui):
                rows.append(_Rows(n, np.zeros((len(self.ui), nxs[n])), _unit(self.ui, nqs[n]),
                                  self.ulo, self.uup, hard))
            if len(self.di):
                Dx = np.zeros((len(self.di), nxs[n]))
                lo, up = self.dlo.copy(), self.dup.copy()
                if i == 0:
                    lo, up = lo + L["u_prev"][self.di], up + L["u_prev"][self.di]
                else:
                    Dx[np.arange(len(self.di)), nx + self.di] = -1.0
                rows.append(_Rows(n, Dx, _unit(self.di, nqs[n]), lo, up,
                                  np.full(len(self.di), np.nan)))

    def _state_rows(self, L, nxs, nqs, rows):
        N = L["N"]
        for n in range(N + 1):
            if len(self.xi):
                rows.append(_Rows(n, _unit(self.xi, nxs[n]), np.zeros((len(self.xi), nqs[n])),
                                  self.xlo, self.xup, np.full(len(self.xi), self.x_rate)))
        if len(self.ti):
            rows.append(_Rows(N, _unit(self.ti, nxs[N]), np.zeros((len(self.ti), nqs[N])),
                              self.tlo, self.tup, np.full(len(self.ti), self.x_rate)))

    # -- what the controllers call on every condenser -------------------------------------
    def dual_shift(self, ne_prev, ne):
        """No dual warm start (the interior point starts from the unconstrained solution)."""
        return np.zeros(0, int)

    def warm_primal(self, qp):
        return qp.zbar

    def primal(self, x, qp):
        return x[:self.nz]
