"""QP back ends for the condensed problem.

``OSQPBackend`` keeps one OSQP workspace for the whole run: it is set up
once with the fixed pattern and then only ``update()``d and warm-started.
``QpsolversBackend`` sends the same QP to any solver qpsolvers knows, for
comparisons (it has no persistent workspace).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs   # LAPACK directly: scipy's wrappers cost more

from .condense import INF

__all__ = ["QPResult", "OSQPBackend", "QpsolversBackend", "make_backend", "OSQP_DEFAULTS",
           "unconstrained_minimiser"]

# scaling=2: OSQP re-runs its Ruiz equilibration on every matrix update (10 passes: 28 % of a
# generated step on the host). Without it (0) the step is cheapest but ill-conditioned long
# horizons of unstable models fail (cubic S02, Nc = 70: 2/12 and 0/12 runs regulated against
# 5/12 and 3/12 with 10 passes); 2 passes keep that robustness (4/12, 7/12) and van der Pol's
# iteration counts, at a C step of 0.23 ms instead of 0.30 (0 passes: 0.20 ms).
OSQP_DEFAULTS = dict(eps_abs=1e-6, eps_rel=1e-6, max_iter=4000, polishing=False,
                     warm_starting=True, verbose=False, check_termination=10, scaling=2)


def unconstrained_minimiser(qp):
    """``-H^-1 g`` when it satisfies ``l <= A z <= u``, else None.

    For a convex QP whose unconstrained minimiser is feasible, that minimiser
    *is* the solution (KKT with all multipliers zero): one Cholesky factorisation
    of the condensed Hessian (upper triangle, as the C runtime) instead of ADMM
    iterations. None when H is not positive definite, a row is an equality or
    any bound is active or violated; then the QP goes to the solver as usual.
    """
    if (qp.l == qp.u).any():   # an equality row (e.g. the pinned x of the MPC role): not the case
        return None
    U, info = dpotrf(qp.H, lower=0, clean=0)
    if info != 0:
        return None
    z, info = dpotrs(U, qp.g, lower=0)
    z = -z
    if info != 0 or not np.isfinite(z).all():
        return None
    Az = qp.A @ z
    return z if (Az >= qp.l).all() and (Az <= qp.u).all() else None


def _unconstrained_result(qp, t0):
    z = unconstrained_minimiser(qp)
    if z is None:
        return None
    return QPResult(z, np.zeros(len(qp.l)), "solved", 0, time.perf_counter() - t0)


def _pop_unconstrained_first(options, default):
    flag = options.pop("unconstrained_first", default)
    if not isinstance(flag, (bool, np.bool_)):
        raise TypeError(f"solver_options: unconstrained_first must be True or False, got {flag!r}")
    return bool(flag)


@dataclass
class QPResult:
    x: np.ndarray
    y: np.ndarray
    status: str          # "solved", "solved_inaccurate", "max_iter_reached", "infeasible", "failed"
    iterations: int
    solve_time: float    # seconds, wall clock of the solver call

    @property
    def ok(self):
        return self.status in ("solved", "solved_inaccurate")


_OSQP_STATUS = {"solved": "solved", "solved inaccurate": "solved_inaccurate",
                "maximum iterations reached": "max_iter_reached",
                "primal infeasible": "infeasible", "dual infeasible": "infeasible",
                "primal infeasible inaccurate": "infeasible",
                "dual infeasible inaccurate": "infeasible", "run time limit reached": "max_iter_reached"}


class OSQPBackend:
    """Persistent OSQP workspace with the condenser's fixed pattern.

    ``options`` are OSQP settings plus ``unconstrained_first`` (default True):
    try :func:`unconstrained_minimiser` first and call OSQP only when a bound
    is active (the result then has 0 iterations).
    """

    name = "osqp"

    def __init__(self, condenser, options=None):
        import osqp

        self._osqp = osqp
        self.condenser = condenser
        self.options = dict(OSQP_DEFAULTS)
        self.options.update(getattr(condenser, "osqp_defaults", {}))   # a QP family's own needs
        self.options.update(options or {})
        self.unconstrained_first = _pop_unconstrained_first(self.options, True)
        self.solver = None

    def reset(self):
        """Back to the initial step size so a restarted run repeats the first one."""
        if self.solver is not None:
            self.solver._solver.update_rho(self.options.get("rho", 0.1))

    def prepare(self, qp):
        """Set the workspace up on a representative QP (any QP of the pattern)."""
        P, A = self.condenser.csc(qp)
        self.solver = self._osqp.OSQP()
        try:
            self.solver.setup(P, qp.g, A, qp.l, qp.u, **self.options)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"solver_options: {exc}") from exc

    def solve(self, qp, x0=None, y0=None):
        t0 = time.perf_counter()
        if np.any(np.maximum(qp.l, -INF) > np.minimum(qp.u, INF)):
            # OSQP would print an error and keep the previous vectors: never solve stale data
            return QPResult(np.full(len(qp.g), np.nan), np.zeros(len(qp.l)), "failed", 0, 0.0)
        if self.unconstrained_first:
            res = _unconstrained_result(qp, t0)
            if res is not None:
                if self.solver is None:
                    self.prepare(qp)
                return res
        try:
            if self.solver is None:
                self.prepare(qp)
            else:
                Px, Ax = self.condenser.values(qp)
                self.solver.update(q=qp.g, l=qp.l, u=qp.u, Px=Px, Ax=Ax)
            if x0 is not None:
                self.solver.warm_start(x=x0, y=y0 if y0 is not None else np.zeros(len(qp.l)))
            t0 = time.perf_counter()
            res = self.solver.solve(raise_error=False)
        except self._osqp.OSQPException:   # data OSQP refuses (e.g. not quasi-definite): a failed solve
            return QPResult(np.full(len(qp.g), np.nan), np.zeros(len(qp.l)), "failed", 0,
                            time.perf_counter() - t0)
        dt = time.perf_counter() - t0
        status = _OSQP_STATUS.get(res.info.status, "failed")
        x = np.asarray(res.x, float)
        y = np.asarray(res.y, float)
        if status in ("solved", "solved_inaccurate") and not np.all(np.isfinite(x)):
            status = "failed"
        return QPResult(x, y, status, int(res.info.iter), dt)


class QpsolversBackend:
    """Any qpsolvers back end on the same condensed QP (no warm workspace).

    ``options`` go to the solver; ``unconstrained_first`` (default False here:
    comparisons time the solver) works as in :class:`OSQPBackend`.
    """

    def __init__(self, condenser, solver, options=None):
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            raise ValueError(f"solver {solver!r} is not installed; qpsolvers has "
                             f"{sorted(qpsolvers.available_solvers)}")
        self._qps = qpsolvers
        self.name = solver
        self.condenser = condenser
        self.options = dict(options or {})
        self.unconstrained_first = _pop_unconstrained_first(self.options, False)

    def reset(self):
        pass

    def prepare(self, qp):
        pass

    def solve(self, qp, x0=None, y0=None):
        import scipy.sparse as sp

        if self.unconstrained_first:
            res = _unconstrained_result(qp, time.perf_counter())
            if res is not None:
                return res
        lo, up = qp.l, qp.u
        eq = (lo == up)
        hi_rows = ~eq & (up < INF)
        lo_rows = ~eq & (lo > -INF)
        A = qp.A
        G = np.vstack([A[hi_rows], -A[lo_rows]])
        h = np.concatenate([up[hi_rows], -lo[lo_rows]])
        problem = self._qps.Problem(sp.csc_matrix(qp.H), qp.g,
                                    sp.csc_matrix(G) if len(h) else None, h if len(h) else None,
                                    sp.csc_matrix(A[eq]) if eq.any() else None,
                                    lo[eq] if eq.any() else None)
        t0 = time.perf_counter()
        try:
            sol = self._qps.solve_problem(problem, solver=self.name, initvals=x0, **self.options)
            ok = sol.found and sol.x is not None and np.all(np.isfinite(sol.x))
        except Exception:  # a back end that raises is a failed solve, not a crash
            sol, ok = None, False
        dt = time.perf_counter() - t0
        if not ok:
            return QPResult(np.full(len(qp.g), np.nan), np.zeros(len(lo)), "failed", 0, dt)
        # duals back to l <= Az <= u convention (y = y_upper - y_lower)
        y = np.zeros(len(lo))
        if sol.z is not None and len(h):
            nh = int(hi_rows.sum())
            y[hi_rows] += sol.z[:nh]
            y[lo_rows] -= sol.z[nh:]
        if sol.y is not None and eq.any():
            y[eq] = sol.y
        iters = int(getattr(sol, "extras", {}).get("iter", 0) or 0) if isinstance(getattr(sol, "extras", None), dict) else 0
        return QPResult(np.asarray(sol.x, float), y, "solved", iters, dt)


DAQP_DEFAULTS = dict(iter_limit=1000, primal_tol=1e-6, dual_tol=1e-12, unconstrained_first=True)

_DAQP_STATUS = {1: "solved", 2: "solved", -1: "infeasible", -2: "failed", -3: "infeasible",
                -4: "max_iter_reached", -5: "failed", -6: "failed"}

ACTIVE, LOWER, IMMUTABLE = 1, 2, 4


class DAQPBackend:
    """Persistent DAQP workspace (dense dual active-set) with simple bounds and warm start."""

    name = "daqp"

    def __init__(self, condenser, options=None):
        import daqp
        self._daqp = daqp
        self.condenser = condenser
        self.options = dict(DAQP_DEFAULTS)
        self.options.update(options or {})
        self.unconstrained_first = _pop_unconstrained_first(self.options, True)
        self.model = None

    def reset(self):
        self.sense_prev = None

    def _layout(self, qp):
        n, m = len(qp.g), len(qp.l)
        br, bc = self.condenser.bound_rows(n, m)
        self.brow = np.full(n, -1, int)
        self.brow[bc] = br
        gen = np.ones(m, bool); gen[br] = False
        self.grow = np.flatnonzero(gen)
        # DAQP order: n simple bounds, then the general rows; cons[i] = condenser row or -1
        self.cons = np.concatenate([self.brow, self.grow])
        self.n, self.m = n, m

    def _data(self, qp):
        n = self.n
        d = np.sqrt(np.diag(qp.H).copy())
        d = np.where(d > 0, 1.0 / np.where(d > 0, d, 1.0), 1.0)
        Hs = qp.H * d[:, None] * d[None, :]
        fs = qp.g * d
        As = qp.A[self.grow] * d[None, :]
        lo = np.full(n + len(self.grow), -INF); up = np.full(n + len(self.grow), INF)
        has = self.brow >= 0
        lb = qp.l[self.brow[has]]; ub = qp.u[self.brow[has]]
        lo[:n][has] = np.where(lb > -INF, lb / d[has], -INF)
        up[:n][has] = np.where(ub < INF, ub / d[has], INF)
        lo[n:] = qp.l[self.grow]; up[n:] = qp.u[self.grow]
        return Hs, fs, As, up, lo, d

    def prepare(self, qp):
        self._layout(qp)
        Hs, fs, As, up, lo, d = self._data(qp)
        self.model = self._daqp.Model()
        opts = {k: v for k, v in self.options.items()}
        self.model.settings = opts
        ef, _ = self.model.setup(Hs, fs, As, up, lo, np.zeros(len(up), np.int32))

    def solve(self, qp, x0=None, y0=None):
        t0 = time.perf_counter()
        if self.unconstrained_first:
            res = _unconstrained_result(qp, t0)
            if res is not None:
                if self.model is None:
                    self.prepare(qp)
                return res
        if self.model is None:
            self.prepare(qp)
        Hs, fs, As, up, lo, d = self._data(qp)
        sense = np.zeros(len(up), np.int32)
        sense[lo == up] = ACTIVE | IMMUTABLE
        if y0 is not None:
            yc = np.where(self.cons >= 0, y0[np.maximum(self.cons, 0)], 0.0)
            sense[yc > 0] |= ACTIVE
            sense[yc < 0] |= ACTIVE | LOWER
        self.model.update(H=Hs, f=fs, A=As, bupper=up, blower=lo, sense=sense)
        t0 = time.perf_counter()
        x, fval, ef, info = self.model.solve()
        dt = time.perf_counter() - t0
        status = _DAQP_STATUS.get(int(ef), "failed")
        x = np.asarray(x, float) * d
        lam = np.asarray(info["lam"], float)
        y = np.zeros(self.m)
        yb = lam[:self.n] / d
        has = self.brow >= 0
        y[self.brow[has]] = yb[has]
        y[self.grow] = lam[self.n:]
        if status == "solved" and not np.all(np.isfinite(x)):
            status = "failed"
        return QPResult(x, y, status, int(info["iterations"]), dt)


def make_backend(condenser, solver="osqp", options=None):
    if not isinstance(solver, str):
        raise TypeError(f"solver must be a string, got {type(solver).__name__}")
    if solver == "osqp":
        return OSQPBackend(condenser, options)
    if solver == "daqp":
        return DAQPBackend(condenser, options)
    return QpsolversBackend(condenser, solver, options)
