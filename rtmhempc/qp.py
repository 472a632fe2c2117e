"""QP back ends for the condensed problem.

``OSQPBackend`` keeps one OSQP workspace for the whole run: it is set up
once with the fixed pattern and then only ``update()``d and warm-started.
``DAQPBackend`` (the default) does the same with DAQP, a dense dual
active-set solver. ``QpsolversBackend`` sends the same QP to any solver qpsolvers knows, for
comparisons (it has no persistent workspace).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs   # LAPACK directly: scipy's wrappers cost more

from .condense import INF
from .condenser_protocol import CondenserBase

__all__ = ["QPResult", "OSQPBackend", "QpsolversBackend", "make_backend", "OSQP_DEFAULTS",
           "unconstrained_minimiser", "DAQPBackend", "DAQP_DEFAULTS", "RiccatiBackend"]

# scaling=2: OSQP re-runs its Ruiz equilibration on every matrix update (10 passes: 28 % of a
# generated step on the host). Without it (0) the step is cheapest but ill-conditioned long
# horizons of unstable models fail (cubic S02, Nc = 70: 2/12 and 0/12 runs regulated against
# 5/12 and 3/12 with 10 passes); 2 passes keep that robustness (4/12, 7/12) and van der Pol's
# iteration counts, at a C step of 0.23 ms instead of 0.30 (0 passes: 0.20 ms).
OSQP_DEFAULTS = dict(eps_abs=1e-6, eps_rel=1e-6, max_iter=4000, polishing=False,
                     warm_starting=True, verbose=False, check_termination=10, scaling=2)


def unconstrained_minimiser(qp, feasible=True):
    """``-H^-1 g`` when it satisfies ``l <= A z <= u`` (``feasible=False``: in any case), else
    None.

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
    if not feasible:
        return z
    Az = qp.A @ z
    return z if (Az >= qp.l).all() and (Az <= qp.u).all() else None


#: the hooks of a back end built without a condenser (``condenser=None``): the defaults
_NO_CONDENSER = CondenserBase()


def hooks(condenser):
    """``condenser``, or the interface's defaults for None (a back end used on bare QPs)."""
    return _NO_CONDENSER if condenser is None else condenser


def _unconstrained_result(qp, t0, condenser=None):
    # a QP family with its own shortcut (the Huber QP, rtmhempc.huber) finds it from this one
    own = hooks(condenser).unconstrained
    z = unconstrained_minimiser(qp) if own is None else own(qp, unconstrained_minimiser)
    if z is None:
        return None
    return QPResult(z, np.zeros(len(qp.l)), "solved", 0, time.perf_counter() - t0)


def _before_solver(backend, qp, t0):
    """What a persistent back end returns without calling its solver, or None.

    Bounds with ``l > u`` (once clipped to +-INF) are a failed solve: OSQP would print an error
    and keep its previous vectors, DAQP would report infeasibility of data that is wrong. The
    unconstrained minimiser, when feasible, is the solution (the workspace is still set up, so
    no step later pays for it).
    """
    if np.any(np.maximum(qp.l, -INF) > np.minimum(qp.u, INF)):
        return QPResult(np.full(len(qp.g), np.nan), np.zeros(len(qp.l)), "failed", 0, 0.0)
    if backend.unconstrained_first:
        res = _unconstrained_result(qp, t0, backend.condenser)
        if res is not None:
            if backend.solver is None:
                backend.prepare(qp)
            return res
    return None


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


#: OSQP's numeric settings and the range each must lie in (OSQP's own checks, named)
_OSQP_RANGES = {"eps_abs": (0.0, False), "eps_rel": (0.0, False), "eps_prim_inf": (0.0, True),
                "eps_dual_inf": (0.0, True), "rho": (0.0, True), "sigma": (0.0, True),
                "max_iter": (1, False), "alpha": (0.0, True), "scaling": (0, False),
                "time_limit": (0.0, False), "check_termination": (0, False),
                "adaptive_rho_interval": (0, False), "adaptive_rho_tolerance": (1.0, False)}


def _check_osqp_settings(options):
    """ValueError naming the setting when a numeric OSQP setting is out of range (OSQP itself
    only raises ``OSQPException: 2`` for the whole settings struct)."""
    for key, (lo, strict) in _OSQP_RANGES.items():
        if key not in options:
            continue
        v = options[key]
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not np.isfinite(v) or (v <= lo if strict else v < lo):
            raise ValueError(f"solver_options: {key} must be a number {'>' if strict else '>='} "
                             f"{lo}, got {v!r}")
    if "alpha" in options and not options["alpha"] < 2:
        raise ValueError(f"solver_options: alpha must lie in (0, 2), got {options['alpha']!r}")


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
        self.options.update(hooks(condenser).osqp_defaults)   # a QP family's own needs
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
        _check_osqp_settings(self.options)
        self.solver = self._osqp.OSQP()
        try:
            self.solver.setup(P, qp.g, A, qp.l, qp.u, **self.options)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"solver_options: {exc}") from exc
        except self._osqp.OSQPException as exc:   # OSQP refused the settings or the data
            raise ValueError(f"solver_options / first QP refused by OSQP's setup ({exc!r}); "
                             f"settings {self.options}") from exc

    def solve(self, qp, x0=None, y0=None):
        t0 = time.perf_counter()
        res = _before_solver(self, qp, t0)
        if res is not None:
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
            res = _unconstrained_result(qp, time.perf_counter(), self.condenser)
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
        extras = sol.extras                  # qpsolvers' solver-specific output (a dict)
        iters = int(extras.get("iter", 0) or 0) if isinstance(extras, dict) else 0
        return QPResult(np.asarray(sol.x, float), y, "solved", iters, dt)


#: DAQP settings of the Python back end and the generated C (one dict for both; the C reads it
#: through codegen.daqp_codegen_settings). iter_limit 60: the cap of a step's working-set
#: changes; no replay of the examples reaches it (benchmark loops: van der Pol Ne = Nc = 10: 3,
#: cart-pole 3, rotating masses 6, CSTR 50 from its start) and, each iteration priced at the
#: dearest one measured, it keeps the van der Pol step on a 168 MHz Cortex-M4F within 10 ms
#: (`rtmhempc budget`: up to 64 fit). A cold start of a long horizon can need more (van der Pol
#: eps = 3, Ne = 25, Nc = 30: 71 in its first steps): raise it there. The softened QP (~130
#: iterations) has its own cap (soft.SOFT_SETTINGS). eq_reduction -1: DAQP's equality
#: elimination off (the generated C does not vendor it; the condensed QPs have their
#: equalities, the pins, among the simple bounds, where it does not apply).
DAQP_DEFAULTS = dict(iter_limit=60, primal_tol=1e-6, dual_tol=1e-12, eq_reduction=-1,
                     unconstrained_first=True)

#: quadratic weight of the softened QP's slacks, relative to the largest diagonal of H (DAQP's
#: soft constraints: ``s^2 / (2 rho)`` with ``rho = 1 / weight``; the slack variables of coupled
#: V rows: added to their diagonal where it is zero)
DAQP_REGULARISATION = 1e-6

# exit flag -> status (the generated C maps with the same table); 4 = optimal after DAQP's
# noise-floor cycling guard with a constraint violated beyond primal_tol: inaccurate
_DAQP_STATUS = {1: "solved", 2: "solved", 4: "solved_inaccurate", -1: "infeasible", -2: "failed",
                -3: "infeasible", -4: "max_iter_reached", -5: "failed", -6: "failed"}

#: DAQP constraint-sense flags (daqp constants.h)
DAQP_ACTIVE, DAQP_LOWER, DAQP_IMMUTABLE, DAQP_SOFT = 1, 2, 4, 8
#: a soft constraint's slack is zero (its multiplier below the L1 rate); unset: the slack is free
DAQP_SLACK_FIXED = 32


class DAQPBackend:
    """Persistent DAQP workspace (dense dual active-set solver) for the condensed QP.

    Set up once, then updated (``update()``) with each step's data. The QP DAQP sees:

    * every variable has a *simple bound* (DAQP's ``ms = n``): the rows that
      :meth:`Condenser.bound_rows` names (pin, box of ``x_{k-ne}``, W, U),
      +-``INF`` where there is none; the other rows of ``A`` are general rows,
      in their order;
    * Jacobi scaling ``z = D z~``, ``D = diag(H)^-1/2``: the condensed Hessian
      of weights 1e5 against 1e-2 has cond ~1e9, D H D ~1e5 (docs/conditioning.md);
    * the active set warm-started from the shifted duals of the previous step
      (a nonzero dual marks the row active, a negative one at its lower side);
    * with a softened QP (:class:`rtmhempc.soft.DAQPSoftCondenser`) its soft rows are DAQP soft
      constraints, each with its L1 rate ``w`` and ``rho = 1 / reg``, ``reg`` the slack weight
      ``DAQP_REGULARISATION * max(diag H, 1)`` (on a simple bound both in the bound's scaled
      units: ``w div`` and ``rho / div^2``).

    ``options`` are DAQP settings (``qp.DAQP_DEFAULTS``) plus
    ``unconstrained_first`` (default True, as :class:`OSQPBackend`).
    """

    name = "daqp"

    def __init__(self, condenser, options=None):
        import daqp

        self._daqp = daqp
        self.condenser = condenser
        self.options = dict(DAQP_DEFAULTS)
        self.options.update(options or {})
        self.unconstrained_first = _pop_unconstrained_first(self.options, True)
        known = daqp.Model().settings
        for key, val in self.options.items():
            if key not in known:
                raise ValueError(f"solver_options: {key!r} is not a DAQP setting; "
                                 f"known: {sorted(known)}")
            if isinstance(val, bool) or not isinstance(val, (int, float, np.integer, np.floating)) \
                    or not np.isfinite(val):
                raise ValueError(f"solver_options: {key} must be a finite number, got {val!r}")
        if self.options["iter_limit"] < 1 or self.options["primal_tol"] <= 0:
            raise ValueError("solver_options: iter_limit must be >= 1 and primal_tol > 0, got "
                             f"{self.options['iter_limit']!r}, {self.options['primal_tol']!r}")
        self.solver = None

    def reset(self):
        pass   # the warm start comes from the duals passed to solve(); the workspace holds none

    def _layout(self, n, m):
        rows, cols = self.condenser.bound_rows(n, m)
        self.brow = np.full(n, -1, int)
        self.brow[cols] = rows
        self.has = self.brow >= 0
        self.bcol = np.flatnonzero(self.has)
        general = np.ones(m, bool)
        general[rows] = False
        self.grow = np.flatnonzero(general)
        self.cons = np.concatenate([self.brow, self.grow])   # DAQP constraint -> QP row (-1: none)
        self.n, self.m = n, m
        slack = hooks(self.condenser).slack_columns
        self.slacks = None if slack is None else slack(n)
        self.soft = self.rate = None
        self._soft_rates(n, m)
        # soft equalities that start active with their slack fixed (the Huber QP's outlier
        # parts: every measurement an inlier) unless the warm dual reached the L1 rate
        fixed = hooks(self.condenser).soft_fixed_start
        self.fixed_start = np.zeros(0, int) if fixed is None or self.soft is None else \
            np.flatnonzero(np.isin(self.cons, fixed(n, m)) & (self.cons >= 0))

    def _soft_rates(self, n, m):
        """``self.rate`` (DAQP constraint -> L1 rate, NaN: hard) and ``self.soft`` from the
        condenser's ``soft_rows`` (those of the QP it built last)."""
        soft_rows = hooks(self.condenser).soft_rows
        if soft_rows is None:
            return
        r, rates = soft_rows(n, m)
        rate = np.full(m, np.nan)
        rate[r] = rates
        self.rate = np.where(self.cons >= 0, rate[np.maximum(self.cons, 0)], np.nan) \
            if m else np.full(len(self.cons), np.nan)
        self.soft = np.isfinite(self.rate)

    def _data(self, qp):
        """DAQP's (H, f, A, bupper, blower) of the Jacobi-scaled QP, the scaling D and the
        bound rows' divisors (their coefficient times D: a bound row is ``a z_c``, a > 0)."""
        n, has = self.n, self.has
        dh = np.diag(qp.H)
        H = qp.H
        self.reg = DAQP_REGULARISATION * max(float(dh.max()), 1.0) if len(dh) else 1.0
        if self.slacks is not None:
            # a slack variable without a cost (a V slack at a missing measurement, the slack
            # pairs) has only its L1 rate: a small quadratic term keeps H definite, so DAQP
            # needs no proximal iterations (which failed on the cart-pole's softened QPs with
            # a V box: 38 of 40 steps fell back)
            reg = np.zeros(len(dh))
            reg[self.slacks] = np.where(dh[self.slacks] > 0, 0.0, self.reg)
            H = H + np.diag(reg)
            dh = dh + reg
        dh = np.where(dh > 0, dh, 1.0)
        d = 1.0 / np.sqrt(dh)
        H = H * d[:, None] * d[None, :]
        lo = np.concatenate([np.full(n, -INF), qp.l[self.grow]])
        up = np.concatenate([np.full(n, INF), qp.u[self.grow]])
        r, c = self.brow[has], self.bcol
        div = qp.A[r, c] * d[c]
        lb, ub = qp.l[r], qp.u[r]
        lo[c] = np.where(lb > -INF, lb / div, -INF)
        up[c] = np.where(ub < INF, ub / div, INF)
        return H, qp.g * d, qp.A[self.grow] * d[None, :], up, lo, d, div

    def prepare(self, qp):
        """Set the workspace up on a representative QP (any QP of the pattern)."""
        self._layout(len(qp.g), len(qp.l))
        H, f, A, up, lo, _, _ = self._data(qp)
        self.solver = self._daqp.Model()
        self.solver.settings = self.options
        sense = np.zeros(len(up), np.int32)
        if self.soft is not None:   # DAQP sizes its working set by the soft constraints (n + ns)
            sense[self.soft] = DAQP_SOFT
        self.solver.setup(H, f, A, up, lo, sense)

    def _fixed_start(self, sense, qp, x0, y0):
        """Mark ``fixed_start`` constraints (simple bounds of slack columns) active with their
        slack fixed, unless their dual reached the L1 rate: then active with the slack free.
        The dual is the condenser's ``dual_guess`` when it has one, else the warm one, or where
        that is zero (a new measurement, a step after the shortcut) the one the gradient at the
        warm primal ``x0`` implies, ``-(H x0 + g)``."""
        c = self.fixed_start
        if not len(c):
            return
        yc = np.zeros(len(c)) if y0 is None or not len(y0) else y0[self.cons[c]]
        cold = yc == 0
        guess = hooks(self.condenser).dual_guess(qp)
        if guess is not None:
            yc = guess[c - c[0]]
        elif x0 is not None:
            grad = qp.H[c[cold]] @ x0 + qp.g[c[cold]]
            yc[cold] = -grad / qp.A[self.cons[c[cold]], c[cold]]
        inside = np.abs(yc) < self.rate[c]
        sense[c] |= DAQP_ACTIVE
        sense[c[inside]] |= DAQP_SLACK_FIXED
        sense[c[yc < 0]] |= DAQP_LOWER

    def solve(self, qp, x0=None, y0=None):
        t0 = time.perf_counter()
        res = _before_solver(self, qp, t0)
        if res is not None:
            return res
        if self.solver is None:
            self.prepare(qp)
        H, f, A, up, lo, d, div = self._data(qp)
        sense = np.zeros(len(up), np.int32)
        if y0 is not None and len(y0):   # a QP without rows (an MHE with no bounds) has no duals
            yc = np.where(self.cons >= 0, y0[np.maximum(self.cons, 0)], 0.0)
            sense[yc > 0] = DAQP_ACTIVE
            sense[yc < 0] = DAQP_ACTIVE | DAQP_LOWER
        if self.soft is not None:
            self._soft_rates(self.n, self.m)   # a condenser's rates may vary per QP (Huber)
            sense[(lo == up) & ~self.soft] = DAQP_ACTIVE | DAQP_IMMUTABLE
            sense[self.soft] |= DAQP_SOFT
            self._fixed_start(sense, qp, x0, y0)
            # weights in the units of DAQP's constraint: a simple bound is the row over div
            scale = np.ones(len(up))
            scale[self.bcol] = div
            w = np.where(self.soft, np.nan_to_num(self.rate) * scale, 0.0)
            rho = np.where(self.soft, 1.0 / (self.reg * scale ** 2), 0.0)
            self.solver.soft_weights(rho_l=rho, rho_u=rho, w_l=w, w_u=w)
        else:
            sense[lo == up] = DAQP_ACTIVE | DAQP_IMMUTABLE
        t0 = time.perf_counter()
        ef = self.solver.update(H=H, f=f, A=A if len(self.grow) else None,   # daqp: no empty A
                                bupper=up, blower=lo, sense=sense)
        if ef < 0:   # H not positive definite (the LDP transform needs its Cholesky factor)
            return QPResult(np.full(len(qp.g), np.nan), np.zeros(len(qp.l)), "failed", 0,
                            time.perf_counter() - t0)
        x, _, exitflag, info = self.solver.solve()
        dt = time.perf_counter() - t0
        status = _DAQP_STATUS.get(int(exitflag), "failed")
        x = np.asarray(x, float) * d
        lam = np.asarray(info["lam"], float)
        y = np.zeros(self.m)
        y[self.brow[self.has]] = lam[self.bcol] / div
        y[self.grow] = lam[self.n:]
        if status in ("solved", "solved_inaccurate") and not np.all(np.isfinite(x)):
            status = "failed"
        return QPResult(x, y, status, int(info["iterations"]), dt)


class RiccatiBackend:
    """The structured path's solver (:mod:`rtmhempc.riccati`) on a stage QP
    (:class:`rtmhempc.stages.StageQP`): the unconstrained Riccati solution when it meets every
    bound, else a Riccati-factored primal-dual interior point with a fixed iteration cap.

    ``options``: ``riccati.RICCATI_DEFAULTS`` (``iter_limit``, ``tol``, ``unconstrained_first``).
    The result's ``y`` is empty (the interior point takes no dual warm start); a softened QP's
    ``x`` is ``[z; sig]``.
    """

    name = "riccati"

    def __init__(self, condenser, options=None):
        from .riccati import RICCATI_DEFAULTS

        self.condenser = condenser
        self.options = dict(RICCATI_DEFAULTS)
        for key, val in (options or {}).items():
            if key not in RICCATI_DEFAULTS:
                raise ValueError(f"solver_options: {key!r} is not a setting of the riccati "
                                 f"solver; known: {sorted(RICCATI_DEFAULTS)}")
            self.options[key] = val
        it, tol, mu_tol = (self.options[k] for k in ("iter_limit", "tol", "mu_tol"))
        if isinstance(it, bool) or not isinstance(it, (int, np.integer)) or it < 1:
            raise ValueError(f"solver_options: iter_limit must be an integer >= 1, got {it!r}")
        if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating)) \
                or not 0 < tol < 1:
            raise ValueError(f"solver_options: tol must be a number in (0, 1), got {tol!r}")
        if isinstance(mu_tol, bool) or not isinstance(mu_tol, (int, float, np.floating)) \
                or not 0 < mu_tol < 1:
            raise ValueError(f"solver_options: mu_tol must be a number in (0, 1), got {mu_tol!r}")
        self.unconstrained_first = _pop_unconstrained_first(dict(self.options), True)
        self.solver = True   # no workspace to set up

    def reset(self):
        pass

    def prepare(self, qp):
        pass

    def solve(self, qp, x0=None, y0=None):
        from .riccati import solve

        t0 = time.perf_counter()
        n = len(qp.zbar)
        if qp.infeasible:
            return QPResult(np.full(n, np.nan), np.zeros(0), "infeasible", 0, 0.0)
        o = self.options
        sol = solve(qp.stage_qp, o["iter_limit"], o["tol"], o["mu_tol"], self.unconstrained_first)
        dt = time.perf_counter() - t0
        if sol.xs is None:
            return QPResult(np.full(n, np.nan), np.zeros(0), sol.status, sol.iterations, dt)
        z = qp.to_z(sol.xs, sol.qs)
        if qp.soft:
            z = np.concatenate([z, sol.sig])
        return QPResult(z, np.zeros(0), sol.status, sol.iterations, dt)


def make_backend(condenser, solver="osqp", options=None):
    if not isinstance(solver, str):
        raise TypeError(f"solver must be a string, got {type(solver).__name__}")
    if hooks(condenser).structured != (solver == "riccati"):
        raise ValueError(f"solver {solver!r} does not take a "
                         f"{type(condenser).__name__}'s QP")
    if solver == "riccati":
        return RiccatiBackend(condenser, options)
    if solver == "osqp":
        return OSQPBackend(condenser, options)
    if solver == "daqp":
        return DAQPBackend(condenser, options)
    return QpsolversBackend(condenser, solver, options)
