"""Condensing: the LTV approximation of one window as a dense QP in ``z``.

``z = [x_{k-ne}; w_{k-ne..k-1} (padded to Ne); u_{k..k+Nc-1}]``, ``nw`` noise
components per stage (``Problem(G=...)``: ``x+ = F(x, u) + G w``; nx without)
and one input per block of ``Problem(u_blocks=...)`` (per sample without). States are
eliminated, ``x_n = M_n z + m_n``, linearised at the nodes of a nominal
rollout (held inside the state box, so it may have defects where an
unstable nominal would leave it; ``m`` carries them). The QP is

    min 1/2 z'Hz + g'z   s.t.  l <= A z <= u

with a constraint pattern that is fixed for the problem: rows of absent
bound components are never created, rows of window nodes that do not exist
yet (k < Ne) keep their place with zero coefficients and infinite bounds.
That keeps one OSQP workspace valid for the whole run.

Row order (each block only for the components with a finite bound):
X on estimation nodes 0..Ne, X on control nodes 1..Nc, terminal box on node
Nc, V on estimation nodes 0..Ne, W on w_0..w_{Ne-1}, U on u_0..u_{Nc-1},
dU on u_0..u_{Nc-1} (u_{-1} is the last applied input; with u_blocks: U and dU
once per block), and, for the MPC of
the independent scheme, nx rows pinning x_k to the given estimate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .condenser_protocol import CondenserBase
from .problem import psd_sqrt
from .reference import Reference

__all__ = ["Condenser", "CondensedQP", "INF", "RoleLayout"]

INF = 1e30  # OSQP_INFTY: what "no bound" becomes in the QP


@dataclass
class CondensedQP:
    """One step's QP plus what is needed to read the solution back."""

    structured = False   # a dense QP in z (the structured path's is rtmhempc.stages.StageQP)

    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    M: np.ndarray      # (nodes, nx, nz) state sensitivities
    m: np.ndarray      # (nodes, nx) state offsets
    JE: np.ndarray     # estimation residual rows, Psi_E = |JE z - rE|^2
    rE: np.ndarray
    JC: np.ndarray     # control residual rows, Psi_C = |JC z - rC|^2
    rC: np.ndarray
    ne: int
    zbar: np.ndarray
    Aj: np.ndarray = None  # (nodes-1, nx, nx) stage Jacobians dF/dx of the nominal (for extensions)
    LC: np.ndarray = None  # (Nc+1, nx, nx) state weights' square roots of JC's first rows (NaN refs off)

    def scaled(self, d):
        """The same QP in the variables ``z~ = z / d`` (``d`` pads with ones past ``len(d)``).

        ``H, g, A`` and the residual/sensitivity rows take the column scaling;
        rows, bounds and duals are unchanged.
        """
        n = len(self.g)
        d = np.concatenate([d, np.ones(n - len(d))])
        dz = d[:self.M.shape[2]]
        return CondensedQP(self.H * d[:, None] * d[None, :], self.g * d, self.A * d[None, :],
                           self.l, self.u, self.M * dz, self.m, self.JE * d[:self.JE.shape[1]],
                           self.rE, self.JC * d[:self.JC.shape[1]], self.rC, self.ne,
                           self.zbar / d[:len(self.zbar)], self.Aj, self.LC)

    def states(self, z):
        """Predicted states ``x_n = M_n z + m_n`` of all window nodes (nodes x nx)."""
        return self.M @ z + self.m

    def costs(self, z):
        """``(Psi_E, Psi_C)`` of the LTV model at ``z``."""
        eE = self.JE @ z - self.rE
        eC = self.JC @ z - self.rC
        return float(eE @ eE), float(eC @ eC)


def thin_factor(W):
    """``T`` (rank x n) with ``T'T = W`` (PSD ``W``): the rows of zero weight dropped.

    A state weight on a few of the states (the rotating masses weigh 3 of 8)
    then costs rank, not n, rows in the Hessian's dense products.
    """
    w, V = np.linalg.eigh(W)
    keep = w > 1e-14 * max(1.0, float(np.abs(w).max()))
    return (V[:, keep] * np.sqrt(w[keep])).T


def _box_rows(bounds):
    """Indices and sides of the finite components of a Bounds (or none)."""
    if bounds is None:
        return np.zeros(0, int), np.zeros(0), np.zeros(0)
    idx = np.flatnonzero(bounds.finite)
    lo = np.where(np.isfinite(bounds.lower[idx]), bounds.lower[idx], -INF)
    up = np.where(np.isfinite(bounds.upper[idx]), bounds.upper[idx], INF)
    return idx, lo, up


class FixedPattern:
    """A QP whose A and triu(H) keep one sparsity pattern (explicit zeros kept).

    ``_set_pattern`` records the structural nonzeros in CSC order; ``csc`` and
    ``values`` read them out of the dense ``qp.H`` and ``qp.A``, which is all
    a persistent OSQP workspace needs (setup once, update values after).
    """

    def _set_pattern(self, A_mask, P_mask=None):
        nz = A_mask.shape[1]
        if P_mask is None:
            P_mask = np.triu(np.ones((nz, nz), bool))
        self.m_rows, self.nz = A_mask.shape
        cols, rows = np.nonzero(A_mask.T)          # column-major = CSC order
        self.A_rows, self.A_cols = rows, cols
        self.A_indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=nz))])
        tc, tr = np.nonzero(np.triu(P_mask).T)
        self.P_rows, self.P_cols = tr, tc
        self.P_indptr = np.concatenate([[0], np.cumsum(np.bincount(tc, minlength=nz))])

    def csc(self, qp):
        """``(P, A)`` as scipy CSC matrices with the fixed pattern (for setup)."""
        P = sp.csc_matrix((qp.H[self.P_rows, self.P_cols], self.P_rows, self.P_indptr),
                          shape=(self.nz, self.nz))
        A = sp.csc_matrix((qp.A[self.A_rows, self.A_cols], self.A_rows, self.A_indptr),
                          shape=(self.m_rows, self.nz))
        return P, A

    def values(self, qp):
        """``(Px, Ax)``: the pattern's values for ``OSQP.update``."""
        return qp.H[self.P_rows, self.P_cols], qp.A[self.A_rows, self.A_cols]


class RoleLayout:
    """What a role of a problem's window fixes for its QP: sizes, ``z``'s layout, the weights'
    square roots and the box rows (shared by the dense and the structured condenser)."""

    def _role_layout(self, problem, role):
        if role not in ("simultaneous", "estimation", "control"):
            raise ValueError(f"role must be simultaneous, estimation or control, got {role!r}")
        self.problem, self.role = problem, role
        mdl = problem.model
        nx, nu, ny = mdl.nx, mdl.nu, mdl.ny
        self.nx, self.nu, self.ny = nx, nu, ny
        self.Ne = Ne = 0 if role == "control" else problem.Ne
        self.Nc = Nc = 0 if role == "estimation" else problem.Nc
        self.phi = {"simultaneous": problem.phi, "estimation": 1.0, "control": 0.0}[role]
        self.pin = role == "control"
        #: noise channels (None: the identity) and components per stage
        self.G, self.nw = problem.G, problem.nw
        #: input blocks: their number, the block of each control stage, the blocks' first stages
        lengths = (problem.u_blocks or (1,) * Nc) if Nc else ()
        self.nb = len(lengths)
        self.u_block = np.repeat(np.arange(self.nb), lengths).astype(int)
        self.u_start = np.cumsum((0,) + tuple(lengths))[:-1].astype(int)
        self.blocked = problem.u_blocks is not None and Nc > 0
        self.nz = nx + Ne * self.nw + self.nb * nu
        self.iw0, self.iu0 = nx, nx + Ne * self.nw
        self.LQe, self.LRe = psd_sqrt(problem.Qe), psd_sqrt(problem.Re)
        self.LQc, self.LRc, self.LS = psd_sqrt(problem.Qc), psd_sqrt(problem.Rc), psd_sqrt(problem.S)
        self.xi, self.xlo, self.xup = _box_rows(problem.x_bounds)
        self.ti, self.tlo, self.tup = _box_rows(problem.terminal_bounds if Nc else None)
        self.vi, self.vlo, self.vup = _box_rows(problem.v_bounds if role != "control" else None)
        self.wi, self.wlo, self.wup = _box_rows(problem.w_bounds if Ne else None)
        self.ui, self.ulo, self.uup = _box_rows(problem.u_bounds if Nc else None)
        self.di, self.dlo, self.dup = _box_rows(problem.du_bounds if Nc else None)

    def u_nominal(self, ubar):
        """``(ub, Uc)``: the nominal inputs of z's blocks (each block's first stage of the
        ``(Nc, nu)`` plan ``ubar``) and of the control stages (held within blocks)."""
        ubar = np.asarray(ubar, float).reshape(self.Nc, self.nu)
        if not self.blocked:
            return ubar, ubar
        ub = ubar[self.u_start]
        return ub, ub[self.u_block]

    def u_plan(self, zu):
        """The ``(Nc, nu)`` plan of z's input part ``zu`` (each block's input repeated)."""
        zu = np.asarray(zu).reshape(self.nb, self.nu)
        return zu[self.u_block] if self.blocked else zu

    def noise_states(self, w):
        """``G w`` per stage of a ``(n, nw)`` noise sequence (``w`` itself without G)."""
        return w if self.G is None else w @ self.G.T

    def set_bounds(self, name, bounds):
        """Run-time box ``name`` (``"x"``, ``"u"``, ``"du"``; :mod:`rtmhempc.online`):
        new sides on the components that have rows (the pattern is kept; ``bounds`` None or
        infinite there: the rows stay, unbounded)."""
        attr = {"x": ("xi", "xlo", "xup"), "u": ("ui", "ulo", "uup"), "du": ("di", "dlo", "dup")}
        idx_name, lo_name, up_name = attr[name]
        idx = getattr(self, idx_name)
        if not len(idx):
            return
        n = self.nx if name == "x" else self.nu
        lo = np.full(n, -np.inf) if bounds is None else bounds.lower
        up = np.full(n, np.inf) if bounds is None else bounds.upper
        setattr(self, lo_name, np.where(np.isfinite(lo[idx]), lo[idx], -INF))
        setattr(self, up_name, np.where(np.isfinite(up[idx]), up[idx], INF))
        self._bounds_changed(name)

    def _bounds_changed(self, name):
        """What a layout derives from the boxes (the dense condenser: its static rows)."""


class Condenser(CondenserBase, FixedPattern, RoleLayout):
    """Builds the condensed QP of a problem in one of three roles.

    Parameters
    ----------
    problem : Problem
    role : {"simultaneous", "estimation", "control"}
        ``"estimation"`` is the MHE of the independent scheme (Nc = 0,
        phi = 1), ``"control"`` its MPC (Ne = 0, phi = 0, x_k pinned).
    """

    #: faults of the last ``build`` (extensions report e.g. a lost concavity here)
    step_faults = ()

    def __init__(self, problem, role="simultaneous"):
        self._role_layout(problem, role)
        nx, nu, Ne, Nc = self.nx, self.nu, self.Ne, self.Nc
        #: variable scales of z (Problem.x_scale/u_scale): the solver works in z / zscale
        w_scale = problem.x_scale if self.G is None else np.ones(self.nw)
        self.zscale = np.concatenate([problem.x_scale, np.tile(w_scale, Ne),
                                      np.tile(problem.u_scale, self.nb)])
        nb = lambda idx, n: len(idx) * n  # noqa: E731
        sizes = [("x_est", nb(self.xi, Ne + 1)), ("x_ctl", nb(self.xi, Nc)), ("x_term", len(self.ti)),
                 ("v", nb(self.vi, Ne + 1)), ("w", nb(self.wi, Ne)), ("u", nb(self.ui, self.nb)),
                 ("du", nb(self.di, self.nb)), ("pin", nx if self.pin else 0)]
        self.blocks, off = {}, 0
        for name, n in sizes:
            self.blocks[name] = slice(off, off + n)
            off += n
        self.m_rows = off
        self.box_lo, self.box_hi = problem.state_box()
        self._static_rows()
        self._pattern()
        self._keys_cache = {}
        self._LP_key, self._LP, self._Jw_cache = None, None, {}
        nu = self.nu
        self._Ju = np.zeros((Nc * nu, self.nz))
        for i in range(Nc):
            c = self.iu0 + self.u_block[i] * nu
            self._Ju[i * nu:(i + 1) * nu, c:c + nu] = self.LRc
        # what _hessian adds per block: L'L of the block residuals, and thin factors of Qc, S
        self._QeQe, self._RcRc = self.LQe.T @ self.LQe, self.LRc.T @ self.LRc
        self._thin = (thin_factor(problem.Qc), thin_factor(problem.S))
        self._JR = None            # input-rate rows LRd (u_i - u_{i-1}), Problem(Rd=...)
        if problem.Rd is not None and Nc:
            self.LRd = psd_sqrt(problem.Rd)
            self._JR = np.zeros((self.nb * nu, self.nz))
            for i in range(self.nb):                           # between blocks
                c = self.iu0 + i * nu
                self._JR[i * nu:(i + 1) * nu, c:c + nu] = self.LRd
                if i:
                    self._JR[i * nu:(i + 1) * nu, c - nu:c] = -self.LRd
        # per-node factors of the state weights (Qc on nodes 0..Nc-1, S on Nc), columns of
        # unweighted (NaN) references zeroed per step
        self._LC_full = np.stack([self.LQc] * Nc + [self.LS]) if Nc else np.zeros((0, nx, nx))
        Tq, Ts = self._thin
        self._TC_full = (np.stack([Tq] * Nc) if Nc else np.zeros((0,) + Tq.shape), Ts)
        self._LC_cache = {}
        self.reference0 = Reference(problem) if Nc else None
        # compile every window length's CasADi function now, not in the first Ne steps
        for ne in range(Ne + 1):
            problem.model.window(ne + Nc, 0 if role == "control" else ne + 1, self._sens(ne))

    def _sens(self, ne):
        """``Model.window``'s ``sens`` argument for a window of ``ne`` estimation stages."""
        if self.G is None and not self.blocked:
            return (ne, self.iw0, self.iu0, self.nz)
        G = None if self.G is None else tuple(map(tuple, self.G.tolist()))
        blk = tuple(self.u_block.tolist()) if self.blocked else None
        return (ne, self.iw0, self.iu0, self.nz, G, blk)

    def _bounds_changed(self, name):
        if name != "x":
            self._static_rows()

    # -- fixed structure -------------------------------------------------------
    def _static_rows(self):
        """Rows of A that never change (W, U, dU, pin) and their constant bounds."""
        nx, nu, nw, Ne, nb, nz = self.nx, self.nu, self.nw, self.Ne, self.nb, self.nz
        rows, lo, up = [], [], []
        for j in range(Ne):
            for c, lw, uw in zip(self.wi, self.wlo, self.wup):
                r = np.zeros(nz); r[self.iw0 + j * nw + c] = 1.0
                rows.append(r); lo.append(lw); up.append(uw)
        for i in range(nb):
            for c, lu, uu in zip(self.ui, self.ulo, self.uup):
                r = np.zeros(nz); r[self.iu0 + i * nu + c] = 1.0
                rows.append(r); lo.append(lu); up.append(uu)
        for i in range(nb):
            for c, ld, ud in zip(self.di, self.dlo, self.dup):
                r = np.zeros(nz); r[self.iu0 + i * nu + c] = 1.0
                if i > 0:
                    r[self.iu0 + (i - 1) * nu + c] = -1.0
                rows.append(r); lo.append(ld); up.append(ud)
        if self.pin:
            for c in range(nx):
                r = np.zeros(nz); r[c] = 1.0
                rows.append(r); lo.append(0.0); up.append(0.0)
        self.A_static = np.array(rows).reshape(-1, nz)
        self.l_static, self.u_static = np.array(lo, float), np.array(up, float)
        self.static_start = self.blocks["w"].start

    def _pattern(self):
        """Structural nonzeros of A (explicit zeros kept) and of triu(H), CSC order."""
        nx, Ne, Nc, nz = self.nx, self.Ne, self.Nc, self.nz
        S = np.zeros((self.m_rows, nz), bool)

        def dep_est(j):  # est node j depends on x0 and w_0..w_{j-1}
            d = np.zeros(nz, bool); d[:nx + j * self.nw] = True
            return d

        def dep_ctl(i):  # control node i on x0, every w and the blocks of u_0..u_{i-1}
            d = np.zeros(nz, bool); d[:self.u_col_end(i)] = True
            return d

        r = 0
        for j in range(Ne + 1):
            S[r:r + len(self.xi)] = dep_est(j); r += len(self.xi)
        for i in range(1, Nc + 1):
            S[r:r + len(self.xi)] = dep_ctl(i); r += len(self.xi)
        if len(self.ti):
            S[r:r + len(self.ti)] = dep_ctl(Nc); r += len(self.ti)
        for j in range(Ne + 1):
            S[r:r + len(self.vi)] = dep_est(j); r += len(self.vi)
        S[r:] = self.A_static != 0
        self._set_pattern(S)

    def u_col_end(self, i):
        """End of the input columns that control node ``i`` depends on (u_0..u_{i-1})."""
        return self.iu0 + (self.u_block[i - 1] + 1) * self.nu if i else self.iu0

    # -- per step --------------------------------------------------------------
    def build(self, ne, x0bar, wbar, ubar, Y, U_applied, prior, P_inv, u_prev, x_pin=None,
              Y_mask=None, ref=None, params=None, U_out=None):
        """Linearise along the nominal trajectory and condense.

        Parameters
        ----------
        ne : int
            Current backward-window length (``min(k, Ne)``).
        x0bar : (nx,) nominal first node; wbar : (ne, nw); ubar : (Nc, nu)
            Nominal decision variables (the shifted previous solution); with input
            blocks each block's first stage gives its nominal input.
        Y : (ne+1, ny) measurements; U_applied : (ne, nu) applied inputs.
        prior : (nx,) arrival prior; P_inv : (nx, nx) arrival weight.
        u_prev : (nu,) last applied input (for dU); x_pin : (nx,) for role "control".
        Y_mask : (ne+1, ny) bool, optional
            False where a measurement is missing: its residual and V rows are off.
        ref : Reference, optional
            References of the control window (default: the problem's set point).
        params : (P_stage (ne+Nc, n_p), P_out (ne+1, n_p)), optional
            Known parameters of the stages and of the output nodes (default zero).
        U_out : (ne+1, nu), optional
            Inputs held when the window's measurements were sampled (``u_{j-1}`` for node
            ``j``; default zero): the output map's ``u`` for a model with feed-through. They
            are data, so only the linearisation point (``h`` and ``C`` at ``(X_j, u_{j-1})``)
            and the residuals' constants change: ``dh/du`` multiplies no decision variable.
        """
        nx, nu, ny, Ne, Nc, nz = self.nx, self.nu, self.ny, self.Ne, self.Nc, self.nz
        mdl = self.problem.model
        N = ne + Nc
        x0bar = np.clip(x0bar, self.box_lo, self.box_hi)
        ub, Uc = self.u_nominal(ubar)
        Uall = np.vstack([U_applied.reshape(ne, nu), Uc])
        wbar = np.asarray(wbar, float).reshape(ne, self.nw)
        Wall = np.vstack([self.noise_states(wbar), np.zeros((Nc, nx))])
        n_out = 0 if self.role == "control" else ne + 1
        Ps, Po = (None, None) if params is None else params
        X, Fv, Aj, _, hX, C, M = mdl.window(N, n_out, self._sens(ne))(
            x0bar, Uall.T, Wall.T, self.box_lo, self.box_hi,
            None if Ps is None else np.asarray(Ps).T, None if Po is None else np.asarray(Po)[:n_out].T,
            None if U_out is None else np.asarray(U_out, float).reshape(len(U_out), nu)[:n_out].T)
        X = np.asarray(X).T                                     # (N+1, nx)
        Fv = np.asarray(Fv).T                                   # (N, nx)
        Aj = np.asarray(Aj).reshape(nx, N, nx).transpose(1, 0, 2)
        hX = np.asarray(hX).T
        C = np.asarray(C).reshape(ny, n_out, nx).transpose(1, 0, 2)

        zbar = np.zeros(nz)
        zbar[:nx] = x0bar
        zbar[self.iw0:self.iw0 + ne * self.nw] = wbar.reshape(-1)
        zbar[self.iu0:] = ub.reshape(-1)

        # x_{n+1} = Fv_n + A_n (x_n - X_n) [+ B_n (u_i - ubar_i) | + w_n]  =>  x_n = M_n z + m_n
        # i.e. x_n = X_n + M_n (z - zbar) + D_n, D_{n+1} = A_n D_n + defect_n (zero unless clipped);
        # M_{n+1} = A_n M_n + [G at w_n | B_n at u_n's block] comes from the window call
        # (Model.window)
        m = X - M @ zbar
        defect = Fv + Wall - X[1:]
        if np.any(defect):
            D = np.zeros(nx)
            for n in range(N):
                D = Aj[n] @ D + defect[n]
                m[n + 1] += D

        JE = np.zeros((0, nz)); rE = np.zeros(0)
        JC = np.zeros((0, nz)); rC = np.zeros(0)
        rho = np.zeros((ne + 1, ny)); CM = np.zeros((ne + 1, ny, nz))
        est, ctl = None, None
        if self.role != "control":
            CM = C @ M[:ne + 1]                                   # (ne+1, ny, nz)
            rho = (np.where(np.isfinite(Y), Y, 0.0) - hX
                   - (C @ (m[:ne + 1] - X[:ne + 1])[:, :, None])[:, :, 0])
            if Y_mask is not None and not Y_mask.all():
                CM = CM * Y_mask[:, :, None]
                rho = rho * Y_mask
            LP, LPLP = self._arrival_sqrt(P_inv)
            Ja = np.zeros((nx, nz)); Ja[:, :nx] = LP
            Jv = (self.LRe @ CM).reshape(-1, nz)
            rv = (rho @ self.LRe.T).reshape(-1)
            rp = LP @ prior
            JE = np.vstack([Ja, self._Jw(ne), Jv])
            rE = np.concatenate([rp, np.zeros(ne * self.nw), rv])
            est = (LPLP, LP.T @ rp, Jv, rv)
        if self.role != "estimation":
            ref = self.reference0 if ref is None else ref
            Mc, mc = M[ne:], m[ne:]                           # control nodes 0..Nc
            LC, TC = self._state_sqrt(ref)
            ex = ref.x_filled - mc                            # (Nc+1, nx)
            Jx = (LC @ Mc).reshape(-1, nz)                    # batched matmul: einsum is 5x slower
            rx = (LC @ ex[:, :, None]).reshape(-1)
            ru = (ref.u @ self.LRc.T).reshape(-1)             # read every step: u_ref may change
            J, r = [Jx, self._Ju], [rx, ru]
            # the same state rows through the thin factors (no rows of zero weight) for H and g
            Tq, Ts = TC
            Jt = np.concatenate([(Tq @ Mc[:Nc]).reshape(-1, nz), Ts @ Mc[Nc]])
            rt = np.concatenate([(Tq @ ex[:Nc, :, None]).reshape(-1), Ts @ ex[Nc]])
            if self._JR is not None:                          # rate rows, u_{-1} = u_prev
                rR = np.concatenate([self.LRd @ u_prev, np.zeros((self.nb - 1) * nu)])
                J.append(self._JR)
                r.append(rR)
                Jt = np.concatenate([Jt, self._JR])
                rt = np.concatenate([rt, rR])
            JC = np.vstack(J)
            rC = np.concatenate(r)
            ctl = (Jt, rt, (ref.u @ self._RcRc).reshape(-1))
        H, g = self._hessian(ne, est, ctl)
        if self.pin:
            # a pinned state without cost (offset_free="output": d does not move the states)
            # would leave H singular; + (z_i - x_pin_i)^2 / 2 is zero with its gradient on the pin
            free = np.flatnonzero(~(np.diag(H)[:self.nx] > 0))
            H[free, free] += 1.0
            g[free] -= np.asarray(x_pin, float)[free]

        A, lo, up = self._constraints(ne, M, m, CM, rho, u_prev, x_pin, Y_mask)
        return CondensedQP(H, g, A, lo, up, M, m, JE, rE, JC, rC, ne, zbar, Aj,
                           LC if self.role != "estimation" else None)

    def _state_sqrt(self, ref):
        """``(LC, (TQ, TS))``: per node, the square root (nx, nx), and the thin factors of Qc
        (stacked for nodes 0..Nc-1) and of S (node Nc), with the columns of unweighted (NaN)
        references zeroed."""
        w = ref.weighted
        if w.all():
            return self._LC_full, self._TC_full
        key = w.tobytes()
        if key not in self._LC_cache:
            if len(self._LC_cache) > 64:
                self._LC_cache.clear()
            Tq, Ts = self._TC_full
            self._LC_cache[key] = (self._LC_full * w[:, None, :],
                                   (Tq * w[:-1, None, :], Ts * w[-1][None, :]))
        return self._LC_cache[key]

    def _hessian(self, ne, est, ctl):
        """``H = 2 sum wt J'J``, ``g = -2 sum wt J'r`` over the residual blocks, block by block.

        The same sums as ``JE'JE`` and ``JC'JC`` (and the order of rtm_condense.c's
        ``cost``): the arrival, process-noise and input residuals touch one
        diagonal block each and are added as ``L'L`` blocks; the output
        residuals only touch the columns of ``x_{k-ne}`` and the ``ne`` noises;
        the state residuals go through the thin factors of ``Qc`` and ``S``. Dense
        products only where the rows are dense, each one BLAS call.
        """
        nx, nu, nw, nz, phi = self.nx, self.nu, self.nw, self.nz, self.phi
        H = np.zeros((nz, nz))
        g = np.zeros(nz)
        if phi > 0 and est is not None:
            wt = 2 * phi
            LPLP, gp, Jv, rv = est
            H[:nx, :nx] += wt * LPLP
            g[:nx] -= wt * gp
            if ne:
                b = slice(self.iw0, self.iw0 + ne * nw)
                r = np.arange(ne)
                H[b, b].reshape(ne, nw, ne, nw)[r, :, r, :] += wt * self._QeQe
            ce = self.iw0 + ne * nw                          # outputs depend on x0 and w_0..w_{ne-1}
            Jv = np.ascontiguousarray(Jv[:, :ce])
            H[:ce, :ce] += wt * (Jv.T @ Jv)
            g[:ce] -= wt * (Jv.T @ rv)
        if phi < 1 and ctl is not None:
            wt = 2 * (1 - phi)
            Jt, rt, gu = ctl
            H += wt * (Jt.T @ Jt)
            g -= wt * (Jt.T @ rt)
            b = slice(self.iu0, nz)
            nb = self.nb
            r = np.arange(nb)
            if self.blocked:    # a block holds its input over its stages: their sum
                lengths = np.bincount(self.u_block, minlength=nb).astype(float)
                H[b, b].reshape(nb, nu, nb, nu)[r, :, r, :] += \
                    wt * lengths[:, None, None] * self._RcRc
                gu = np.add.reduceat(gu.reshape(-1, nu), self.u_start, axis=0).reshape(-1)
            else:
                H[b, b].reshape(nb, nu, nb, nu)[r, :, r, :] += wt * self._RcRc
            g[b] -= wt * gu
        pad = np.arange(self.iw0 + ne * nw, self.iu0)           # padded w: decoupled, at zero
        H[pad, pad] += 1.0
        return H, g

    def _arrival_sqrt(self, P_inv):
        """``(L, L'L)``, L the psd_sqrt of the arrival weight, recomputed only when it changes."""
        if self._LP_key is None or not np.array_equal(self._LP_key, P_inv):
            L = psd_sqrt(P_inv)
            self._LP_key, self._LP = np.array(P_inv, copy=True), (L, L.T @ L)
        return self._LP

    def _Jw(self, ne):
        """Residual rows of the process-noise cost for a window of ``ne`` (cached)."""
        if ne not in self._Jw_cache:
            nw = self.nw
            Jw = np.zeros((ne * nw, self.nz))
            for j in range(ne):
                Jw[j * nw:(j + 1) * nw, self.iw0 + j * nw:self.iw0 + (j + 1) * nw] = self.LQe
            self._Jw_cache[ne] = Jw
        return self._Jw_cache[ne]

    def _constraints(self, ne, M, m, CM, rho, u_prev, x_pin, Y_mask=None):
        Ne, Nc, nz = self.Ne, self.Nc, self.nz
        A = np.zeros((self.m_rows, nz))
        lo = np.full(self.m_rows, -INF)
        up = np.full(self.m_rows, INF)
        xi = self.xi
        if len(xi):
            b = self.blocks["x_est"]
            rows = M[:ne + 1][:, xi, :].reshape(-1, nz)
            off = m[:ne + 1][:, xi]
            n = rows.shape[0]
            A[b.start:b.start + n] = rows
            lo[b.start:b.start + n] = (self.xlo - off).reshape(-1)
            up[b.start:b.start + n] = (self.xup - off).reshape(-1)
            b = self.blocks["x_ctl"]
            A[b] = M[ne + 1:][:, xi, :].reshape(-1, nz)
            off = m[ne + 1:][:, xi]
            lo[b] = (self.xlo - off).reshape(-1)
            up[b] = (self.xup - off).reshape(-1)
        if len(self.ti):
            b = self.blocks["x_term"]
            A[b] = M[ne + Nc][self.ti]
            lo[b] = self.tlo - m[ne + Nc][self.ti]
            up[b] = self.tup - m[ne + Nc][self.ti]
        if len(self.vi):
            # v = rho - CM z  in [vlo, vup]  <=>  CM z in [rho - vup, rho - vlo]
            b = self.blocks["v"]
            n = (ne + 1) * len(self.vi)
            A[b.start:b.start + n] = CM[:, self.vi, :].reshape(-1, nz)
            lo[b.start:b.start + n] = (rho[:, self.vi] - self.vup).reshape(-1)
            up[b.start:b.start + n] = (rho[:, self.vi] - self.vlo).reshape(-1)
            if Y_mask is not None and not Y_mask.all():
                off = ~Y_mask[:, self.vi].reshape(-1)
                lo[b.start:b.start + n][off] = -INF
                up[b.start:b.start + n][off] = INF
        s = self.static_start
        A[s:] = self.A_static
        lo[s:] = self.l_static
        up[s:] = self.u_static
        if len(self.wi) and ne < Ne:                             # padded w rows are free
            b = self.blocks["w"]
            k = ne * len(self.wi)
            lo[b.start + k:b.stop] = -INF
            up[b.start + k:b.stop] = INF
        if len(self.di):
            b = self.blocks["du"]
            n = len(self.di)
            lo[b.start:b.start + n] += u_prev[self.di]
            up[b.start:b.start + n] += u_prev[self.di]
        if self.pin:
            b = self.blocks["pin"]
            lo[b] = x_pin
            up[b] = x_pin
        return A, lo, up

    def bound_rows(self, n, m):
        """``(rows, cols)``: rows of A that are simple bounds ``l <= z_col <= u`` (unit rows).

        At most one row per variable: the pin of the independent MPC, then the
        state box of the first estimation node (``x_{k-ne} = z[:nx]``), the W
        box and the U box. A dense active-set solver takes them as bounds.
        """
        rows, cols = [], []
        if self.pin:
            b = self.blocks["pin"]
            rows += list(range(b.start, b.stop)); cols += list(range(self.nx))
        else:
            b = self.blocks["x_est"]
            rows += list(range(b.start, b.start + len(self.xi))); cols += list(self.xi)
        b = self.blocks["w"]
        for j in range(self.Ne):
            rows += list(range(b.start + j * len(self.wi), b.start + (j + 1) * len(self.wi)))
            cols += [self.iw0 + j * self.nw + c for c in self.wi]
        b = self.blocks["u"]
        for i in range(self.nb):
            rows += list(range(b.start + i * len(self.ui), b.start + (i + 1) * len(self.ui)))
            cols += [self.iu0 + i * self.nu + c for c in self.ui]
        return np.array(rows, int), np.array(cols, int)

    def warm_primal(self, qp):
        """Primal warm start of the solver for this QP (the nominal ``z``)."""
        return qp.zbar

    def primal(self, x, qp):
        """The ``z`` part of a solver solution (identity here; extensions add variables)."""
        return x

    # -- warm start of the dual ------------------------------------------------
    def _row_keys(self, ne):
        """(kind, time relative to k, component) of every row; None for padding."""
        keys = []
        for j in range(self.Ne + 1):
            keys += [("x", j - ne, c) if j <= ne else None for c in self.xi]
        for i in range(1, self.Nc + 1):
            keys += [("x", i, c) for c in self.xi]
        keys += [("xf", self.Nc, c) for c in self.ti]
        for j in range(self.Ne + 1):
            keys += [("v", j - ne, c) if j <= ne else None for c in self.vi]
        for j in range(self.Ne):
            keys += [("w", j - ne, c) if j < ne else None for c in self.wi]
        for i in range(self.nb):
            keys += [("u", i, c) for c in self.ui]
        for i in range(self.nb):
            keys += [("du", i, c) for c in self.di]
        keys += [("pin", 1, c) for c in range(self.nx if self.pin else 0)]
        return keys

    def dual_shift(self, ne_prev, ne):
        """Index map: row r now takes the dual of row ``map[r]`` of the previous step (-1: zero)."""
        key = (ne_prev, ne)
        if key not in self._keys_cache:
            prev = {k: r for r, k in enumerate(self._row_keys(ne_prev)) if k is not None}
            idx = []
            for k in self._row_keys(ne):
                if k is None:
                    idx.append(-1)
                    continue
                kind, t, c = k
                if kind == "pin":
                    idx.append(prev.get(k, -1))
                    continue
                idx.append(prev.get((kind, t + 1, c), prev.get(k, -1) if kind in ("u", "du", "xf") else -1))
            self._keys_cache[key] = np.array(idx, int)
        return self._keys_cache[key]
