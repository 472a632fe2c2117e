"""Output-feedback controllers on the condensed LTV QP.

``SimultaneousController`` solves estimation and control as one QP per step;
``IndependentController`` is the classic baseline, an MHE (phi = 1) and then
an MPC (phi = 0) started at the MHE's estimate, through the same machinery.
"""
from __future__ import annotations

import functools
import threading
import time

import numpy as np

from .condense import INF
from .huber import HuberQP, huber_condenser
from .online import RuntimeBounds, check_late
from .qp import DAQPBackend, OSQPBackend, make_backend
from .contract import (MEASUREMENT_NONFINITE, NOMINAL_NONFINITE, QP_INACCURATE, REANCHORED,
                       RELINEARISED, SOFTENED, STATUS_SOFTENED, qp_fault)
from .reference import Reference
from .sanity import check_start, describe_nonfinite
from .step import (INACCURATE, REANCHOR_AFTER, SOFTEN_ON, StepInfo, _Window, _hard_part,
                   _vector_arg, check_definite, check_measurement, check_parameters,
                   limit_blas_threads, with_unconstrained_first)
from .worstcase import WorstCaseQP, make_condenser

__all__ = ["StepInfo", "SimultaneousController", "IndependentController", "check_measurement",
           "check_parameters", "SOFTEN_ON", "INACCURATE", "limit_blas_threads"]


def require_problem(problem):
    """``TypeError`` naming the argument unless ``problem`` is a :class:`rtmhempc.Problem`."""
    from .problem import Problem

    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be an rtmhempc.Problem, got {type(problem).__name__}")


def _maximiser(qp):
    """The maximiser of a worst-case QP's solve (None for another QP)."""
    return qp.wc_w if isinstance(qp, WorstCaseQP) else None


def _finite_qp(qp):
    """True when the condensed QP data is usable: H, g, A finite, bounds not NaN and
    ``l <= u`` once clipped to +-INF (what the solver sees; huge but finite entries are
    left to OSQP's equilibration, which copes with them better than a fallback)."""
    if qp.structured:
        return qp.finite()
    if not (np.isfinite(qp.H).all() and np.isfinite(qp.g).all() and np.isfinite(qp.A).all()):
        return False
    if np.isnan(qp.l).any() or np.isnan(qp.u).any():
        return False
    return bool((np.maximum(qp.l, -INF) <= np.minimum(qp.u, INF)).all())


def out_of_reach(X, lo, hi):
    """True when a state of ``X`` (nodes x nx) is not finite or lies more than the state box's
    width outside it (``[lo, hi]``, ``Problem.state_box``; a zero-width component: more than
    ``max(1, |lo|)``).

    A QP solution whose states are that far out is no estimate (the softened MHE on a diverging
    window rollout returned ``solved_inaccurate`` with a state of -2.6e6 against a box of +-5):
    it is treated as a failed QP, in Python and in the generated C alike.
    """
    w = np.where(hi > lo, hi - lo, np.maximum(1.0, np.abs(lo)))
    return not bool(np.all((X >= lo - w) & (X <= hi + w)))


class _LTVSolver:
    """One condenser + one QP workspace + the nominal (shifted) solution."""

    def __init__(self, problem, role, solver, options, sqp_iterations, sqp_tol):
        if solver == "riccati":
            if problem.v_huber is not None:
                raise ValueError("v_huber: the structured path (solver='riccati') has no Huber "
                                 "measurement cost; use solver='daqp'")
            from .stages import StageCondenser
            self.cond = StageCondenser(problem, role)
        else:
            self.cond = huber_condenser(make_condenser(problem, role), solver)   # v_huber
        self.backend = make_backend(self.cond, solver, options)   # validates the options now
        self.sqp_iterations, self.sqp_tol = sqp_iterations, sqp_tol
        c = self.cond
        self.nx, self.nu = c.nx, c.nu
        self.plain = c.base                   # the plain Condenser (z's layout)
        self.nw = self.plain.nw
        self._solver_args = (solver, options)
        self.soft = None          # softened QP + its own workspace, set up in reset()
        self.softened = None      # (hard status, violation) of the last solve, None if hard
        self.repaired = False     # the last advance() had to repair a non-finite nominal
        zs = self.plain.zscale
        self.zscale = None if np.all(zs == 1.0) else zs
        self.relinearised = False  # the last solve re-linearised at the last good nominal
        self._used = False

    def reset(self, x0bar, ubar):
        c = self.cond
        if self._used:
            # new workspaces: a solver's internal state (OSQP's step size and the rounding of
            # its rescaled data, the softened workspace) would otherwise make a restarted run
            # differ from a fresh controller's
            self.backend = make_backend(c, *self._solver_args)
            self.soft = None
        self._used = True
        c.reset_state()
        self.x0bar = x0bar.copy()
        self.wbar = np.zeros((0, self.nw))
        self.ubar = np.tile(ubar, (c.Nc, 1))
        self.good = (self.x0bar.copy(), self.ubar.copy())   # last nominal with a finite QP
        self.y_prev, self.ne_prev = None, None
        self.backend.reset()
        # the k = 0 QP (zero measurements): refuse a start the QP cannot be built at, and set
        # the workspaces up now, not in the first step
        qp = c.build(0, self.x0bar, self.wbar, self.ubar, np.zeros((1, c.ny)), np.zeros((0, c.nu)),
                     self.x0bar, c.problem.P0_inv, self.ubar[0] if c.Nc else np.zeros(c.nu),
                     self.x0bar if c.pin else None)
        if not _finite_qp(qp):
            raise ValueError(f"the first QP ({c.role}) is not finite at x_prior={x0bar.tolist()}: "
                             f"{describe_nonfinite(qp)}; start from a prior where the model is "
                             "differentiable and its rollout over the horizon stays finite")
        check_definite(_hard_part(qp, c), c.role)
        if isinstance(self.backend, (OSQPBackend, DAQPBackend)) and self.backend.solver is None:
            self.backend.prepare(qp)
            sc, backend = self._soft_solver()   # the softened QP's workspace too: no set-up mid-run
            backend.prepare(sc.soften(qp))

    def split(self, z, ne):
        """``(x_{k-ne}, w (ne, nw), plan (Nc, nu))`` of a solution ``z`` (blocks expanded)."""
        c, nw = self.plain, self.nw
        return (z[:c.nx], z[c.iw0:c.iw0 + ne * nw].reshape(ne, nw), c.u_plan(z[c.iu0:c.nz]))

    def solve(self, ne, Y, mask, U, prior, P_inv, u_prev, x_pin=None, ref=None, params=None,
              U_out=None):
        """SQP loop (one QP by default). Returns (z, qp, result, n_qp, iterations).

        ``ref``: the control window's references (``Reference``; None: the problem's);
        ``params``: the known parameters ``(P_stage, P_out)``, ``U_out`` the inputs held at the
        output nodes (``Condenser.build``).
        """
        c = self.cond
        if x_pin is not None:
            self.x0bar = x_pin.copy()
        y0 = None
        if self.y_prev is not None:
            idx = c.dual_shift(self.ne_prev, ne)
            y0 = np.where(idx >= 0, self.y_prev[np.maximum(idx, 0)], 0.0)
        iters, solve_time = 0, 0.0
        self.softened = None
        self.inaccurate = False
        x0bar, wbar, ubar = self.x0bar, self.wbar, self.ubar
        self.relinearised = False
        hold = {}        # v_huber: the parts' rates of the step's first QP hold in its SQP loop
        for it in range(self.sqp_iterations):
            qp = c.build(ne, x0bar, wbar, ubar, Y, U, prior, P_inv, u_prev, x_pin, mask, ref=ref,
                         params=params, U_out=U_out, **hold)
            finite = _finite_qp(qp)
            if not finite and it == 0:
                # the nominal may sit where the model is not differentiable (a repaired estimate
                # clipped onto sqrt(0)): linearise at the last nominal that gave a finite QP
                # instead; recovery must not depend on the repaired point being differentiable
                gx, gu = self.good
                qp2 = c.build(ne, gx, np.zeros_like(wbar), gu, Y, U, prior, P_inv, u_prev, x_pin,
                              mask, ref=ref, params=params, U_out=U_out)
                if _finite_qp(qp2):
                    qp, x0bar, wbar, ubar = qp2, gx, np.zeros_like(wbar), gu
                    finite = self.relinearised = True
            if finite and it == 0:
                self.good = (np.clip(x0bar, c.box_lo, c.box_hi), np.asarray(ubar).copy())
                if isinstance(qp, HuberQP):
                    hold = {"hub_scale": qp.hub_scale}
            if not finite:   # overflowed linearisation: never hand it to the solver
                from .qp import QPResult
                res = QPResult(np.zeros(len(qp.g)), np.zeros(len(qp.l)), "nonfinite", 0, 0.0)
                return None, qp, res, it + 1, iters, solve_time
            qs, d = self._scaled(qp)
            res = self.backend.solve(qs, c.warm_primal(qp) / d, y0)
            res.x = res.x * d
            res = self._usable(res, qp)
            iters += res.iterations
            solve_time += res.solve_time
            self.inaccurate |= res.status in INACCURATE
            if not res.ok and res.status in SOFTEN_ON:
                sres = self._solve_soft(qs, res, c.warm_primal(qp) / d)
                if sres is not None:
                    sres.x = sres.x * d
                    sres = self._usable(sres, qp)
                    iters += sres.iterations
                    solve_time += sres.solve_time
                if sres is not None and sres.ok:
                    self.inaccurate |= sres.status in INACCURATE
                    return c.primal(sres.x, qp), qp, sres, it + 1, iters, solve_time
                self.softened = None
            if not res.ok:
                return None, qp, res, it + 1, iters, solve_time
            y0 = res.y
            z = c.primal(res.x, qp)
            x0bar, wbar, ubar = self.split(z, ne)
            if it + 1 < self.sqp_iterations and np.max(np.abs(z - qp.zbar)) <= self.sqp_tol:
                break
        return z, qp, res, it + 1, iters, solve_time

    def _usable(self, res, qp):
        """``res``, its status set to ``"failed"`` when a solution the solver calls usable is
        not: a non-finite entry, or estimated states (the window's nodes 0..ne) out of the state
        box's reach (:func:`out_of_reach`; the generated C's ``in_reach``). The control
        horizon's predictions are not checked: from an estimate at the box's edge a softened
        plan may rightly predict states far outside it."""
        if not res.ok:
            return res
        bad = not np.all(np.isfinite(res.x))
        if not bad and self.cond.role != "control":
            X = qp.states(res.x[:len(qp.zbar)])[:qp.ne + 1]
            bad = out_of_reach(X, self.cond.box_lo, self.cond.box_hi)
        if bad:
            res.status = "failed"
        return res

    def _soft_solver(self):
        """The softened QP's condenser and back end (created once)."""
        if self.soft is None:
            from .soft import SOFT_SETTINGS, soft_condenser

            solver, options = self._solver_args
            sc = soft_condenser(self.cond, solver)
            if solver in SOFT_SETTINGS:
                options = dict(options or {}, **SOFT_SETTINGS[solver])
            self.soft = (sc, make_backend(sc, solver, options))
        return self.soft

    def _scaled(self, qp):
        """``(qp in z / d, d)`` with the problem's variable scales (``qp, 1.0`` when all are 1)."""
        if self.zscale is None:
            return qp, 1.0
        n = len(qp.g)
        return qp.scaled(self.zscale), np.concatenate([self.zscale, np.ones(n - len(self.zscale))])

    def _solve_soft(self, qp, hard, x_warm):
        """Solve the softened QP of ``qp`` (see :mod:`rtmhempc.soft`); None if it fails too."""
        from .qp import QPResult

        sc, backend = self._soft_solver()
        sq = sc.soften(qp)
        x0 = sc.warm_primal(qp, x_warm)
        res = backend.solve(sq, x0, None)
        if not res.ok:
            return None
        x, violation = sc.split(res.x)
        self.softened = (hard.status, violation)
        # the hard rows keep their place: their duals warm-start the next (hard) QP
        return QPResult(x, res.y[:len(qp.l)], res.status, res.iterations, res.solve_time)

    def advance(self, z, qp, res, ne, shift, ne_next):
        """Shift the solution into the next step's nominal (and remember the dual)."""
        X = qp.states(z)
        self.repaired = not (np.all(np.isfinite(X)) and np.all(np.isfinite(z)))
        if self.repaired or res is None:
            # keep the nominal finite so the next steps can recover; a fallback's states (the
            # rollout of the nominal, which may diverge) never leave the state box
            lo, hi = self.cond.box_lo, self.cond.box_hi
            X = np.clip(np.nan_to_num(X, nan=0.0, posinf=hi.max(), neginf=lo.min()), lo, hi)
            z = np.nan_to_num(z, nan=0.0, posinf=0.0, neginf=0.0)
        x0, w, u = self.split(z, ne)
        self.x0bar = X[shift].copy()
        self.wbar = np.vstack([w[shift:], np.zeros((1, self.nw))])[:ne_next]
        if self.cond.Nc:
            self.ubar = np.vstack([u[1:], u[-1:]])
        self.y_prev, self.ne_prev = (res.y.copy() if res is not None else None), ne
        return X




def _arguments(local_vars):
    """A constructor's arguments (its ``locals()`` on entry), kept for pickling."""
    return {k: v for k, v in local_vars.items() if k not in ("self", "__class__")}


def _rebuild(cls, args):
    """Unpickling a controller: a fresh one from the same constructor arguments."""
    return cls(**args)


def transactional(method):
    """``step``/``reset`` as a transaction: an exception inside (a refused argument, a
    KeyboardInterrupt) leaves the controller exactly as it was; a call entered while another
    runs on the same controller (another thread) raises ``RuntimeError``."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        if not self._lock.acquire(blocking=False):
            raise RuntimeError(f"{type(self).__name__}.{method.__name__}() called while another "
                               "step()/reset() of the same controller runs (from another thread?). "
                               "A controller is not shared between threads: use one per thread, or "
                               "serialise the calls with a lock (docs/reliability.md)")
        try:
            saved = self._save()
            try:
                return method(self, *args, **kwargs)
            except BaseException:   # KeyboardInterrupt too: nothing half done stays behind
                self._restore(saved)
                raise
        finally:
            self._lock.release()
    return wrapper


class _Base:
    """Common API: ``step(y)``, ``x_hat``, ``plan``, ``last``, ``reset()``.

    ``step`` and ``reset`` are transactions (:func:`transactional`). One controller serves one
    thread at a time. A controller pickles (and deep-copies) as its constructor arguments,
    before its first step; a running one refuses with a ``TypeError``.
    """

    _worst_case_w = None     # the maximiser of the last step (disturbance="worst_case")

    def _init_common(self, problem, x_prior, u_prev, sqp_iterations, sqp_tol):
        require_problem(problem)
        if isinstance(sqp_iterations, bool) or not isinstance(sqp_iterations, (int, np.integer)) \
                or sqp_iterations < 1:
            raise ValueError(f"sqp_iterations must be an integer >= 1, got {sqp_iterations!r}")
        if isinstance(sqp_tol, (bool, np.bool_)) or not isinstance(sqp_tol, (int, float, np.integer,
                                                                             np.floating)):
            raise TypeError(f"sqp_tol must be a number >= 0, got {type(sqp_tol).__name__} {sqp_tol!r}")
        if not np.isfinite(sqp_tol) or sqp_tol < 0:
            raise ValueError(f"sqp_tol must be >= 0, got {sqp_tol!r}")
        limit_blas_threads()
        # estimated parameters / offset-free disturbances: the controller solves the problem of
        # the augmented state (rtmhempc.augment); x_hat, x_ref and theta_hat map back
        self.user_problem = problem
        problem = problem.core
        self.augmentation = problem.augmentation
        self.problem = problem
        self.model = problem.model
        self.window = _Window(problem, x_prior, u_prev)
        self.reference = Reference(problem)
        self.bounds = RuntimeBounds(problem, self._n_phys)
        self.last = None
        self._lock = threading.Lock()
        w = self.window
        check_start(problem.model, w.prior, self._clip_input(w.u_last, w.u_last))

    # -- transactions, pickling ---------------------------------------------------------
    def _state_objects(self):
        objs = [self, self.window, self.bounds]
        for v in list(vars(self).values()):
            if isinstance(v, _LTVSolver):
                objs += [v, v.cond] + ([v.cond.base] if v.cond.wraps else [])
        return objs

    def _save(self):
        """What a step may rebind (lists copied: the window appends to them)."""
        return [(o, {k: list(v) if isinstance(v, list) else v for k, v in vars(o).items()})
                for o in self._state_objects()]

    @staticmethod
    def _restore(saved):
        for o, d in saved:
            o.__dict__.clear()
            o.__dict__.update(d)

    def __reduce__(self):
        if self.window.k:
            raise TypeError(f"a running {type(self).__name__} (k = {self.window.k}) cannot be pickled "
                            "or copied: its solver workspace is not picklable. Pickle its Problem "
                            "and build the controller inside the worker (or pickle it before its "
                            "first step: it is rebuilt from its constructor arguments)")
        return (_rebuild, (type(self), dict(self._ctor)))

    def _resolve_solver(self, solver):
        """The QP solver's name: ``"auto"`` resolved by :func:`rtmhempc.stages.default_solver`
        (kept as ``qp_solver``)."""
        if isinstance(solver, str) and solver == "auto":
            from .stages import default_solver
            solver = default_solver(self.problem)
        self.qp_solver = solver
        return solver

    def _checked_parameters(self, p, p_preview):
        """``(p, p_preview)`` validated (None kept); ValueError/TypeError name the argument."""
        return check_parameters(self.problem, p, p_preview)

    def _updated_reference(self, x_ref, u_ref):
        """The references for this step (validated; ``self.reference`` is not changed)."""
        if x_ref is not None and self.augmentation is not None:
            x_ref = self.augmentation.pad_x_ref(x_ref, self.problem.Nc + 1)
        return self.reference.updated(x_ref, u_ref)

    def _cost_reference(self, ref, xa_hat):
        """``ref`` at the steady-state target of the estimated disturbance (offset-free)."""
        return ref if self.augmentation is None else self.augmentation.target(ref, xa_hat)

    @property
    def _n_phys(self):
        return self.model.nx if self.augmentation is None else self.augmentation.nx

    @property
    def x_ref(self):
        """Current state reference ``(Nc + 1, nx)`` over ``k..k+Nc`` (NaN: not weighted)."""
        return np.array(self.reference.x[:, :self._n_phys])

    @property
    def u_ref(self):
        """Current input reference ``(Nc, nu)`` over ``k..k+Nc-1``."""
        return np.array(self.reference.u)

    def _arrival_step(self, x_first, u_first):
        """Next arrival weight (docs/arrival-cost.md); nothing for ``arrival="fixed"``."""
        if self.problem.arrival == "fixed":
            return
        from .arrival import update

        w = self.window
        Y, mask, _ = w.data()
        w.P_inv, self.arrival_info = update(self.problem, w.P_inv, x_first, w.prior, Y[0],
                                            mask[0], u_first, w.held()[0])

    @property
    def worst_case_w(self):
        """Maximising future disturbances ``w_{k..k+Nc-1|k}`` (Nc x nx) of the last step.

        Zero unless ``disturbance="worst_case"`` (and zero for a step that
        lost concavity, see ``last.faults``).
        """
        wc = self._worst_case_w
        return np.zeros((self.problem.Nc, self.model.nx)) if wc is None else wc.copy()

    @property
    def x_hat(self):
        """Current estimate ``x_{k|k}`` (the prior before the first step), ``nx`` values."""
        return self._x_hat[:self._n_phys].copy()

    @property
    def theta_hat(self):
        """Current estimate of the estimated parameters (n_theta,); empty without them."""
        a = self.augmentation
        return np.zeros(0) if a is None else a.theta(self._x_hat)

    @property
    def d_hat(self):
        """Current estimate of the offset-free disturbance (nu or ny,); empty without one."""
        a = self.augmentation
        return np.zeros(0) if a is None else a.d(self._x_hat)

    @property
    def plan(self):
        """Planned inputs ``u_{k..k+Nc-1|k}`` (Nc x nu) of the last step."""
        return self._plan.copy()

    def _clip_input(self, u, u_prev):
        """Project an input onto U and the dU box around ``u_prev``."""
        du, ub = self.bounds.current["du"], self.bounds.current["u"]
        if du is not None:
            u = np.clip(u, u_prev + du.lower, u_prev + du.upper)
        if ub is not None:
            u = np.clip(u, ub.lower, ub.upper)
        return u

    def _start(self, y, u_applied, x_ref, u_ref, p, p_preview, y_late=None, bounds=None):
        """Check a step's references, parameters, late measurements and bounds, then push
        ``y``: ``(ref, p, p_preview, t0, ne, faults)``. Nothing is pushed when an argument is
        refused (and the transaction undoes the rest)."""
        ref = self._updated_reference(x_ref, u_ref)
        p, p_preview = self._checked_parameters(p, p_preview)
        late = check_late(y_late, self.model.ny, self.problem.Ne, self.window.k)
        changed = self.bounds.updated(**(bounds or {}))
        t0, ne, faults = self._begin(y, u_applied)
        self.window.fill_late(late)
        self._apply_bounds(changed)
        self.reference = ref
        return ref, p, p_preview, t0, ne, faults

    def _apply_bounds(self, changed):
        """Make the run-time boxes ``changed`` (name -> Bounds or None) current in every QP."""
        if not changed:
            return
        self.bounds.current = {**self.bounds.current, **changed}
        for sv in vars(self).values():
            if isinstance(sv, _LTVSolver):
                cond = sv.cond.base
                for name, b in changed.items():
                    cond.set_bounds(name, b)

    def _estimator_outcome(self, est, solved):
        """After the estimation QP of a step: True when the arrival was re-anchored.

        A solved step resets the count of consecutive fallbacks; from the
        :data:`REANCHOR_AFTER`-th consecutive fallback on, each re-anchors: the prior's
        physical states (the nominal's prediction from the last solved estimate) clipped into
        the state box, ``theta`` and ``d`` back to their priors (``theta_prior``, 0), the
        arrival weight back to ``P0^-1`` and the nominal that prior with ``w = 0``. A window
        whose linearisation diverges (a parameter pushed to its bound by an outlier makes the
        RK4 rollout unstable) is thereby rebuilt around a point whose rollout stays bounded.
        """
        w = self.window
        if solved:
            w.fails = 0
            return False
        w.fails += 1
        if w.fails < REANCHOR_AFTER or self.problem.Ne == 0:
            return False
        n = self._n_phys
        prior = np.concatenate([w.prior[:n], w.x_prior0[n:]])
        w.prior = np.clip(prior, est.cond.box_lo, est.cond.box_hi)
        w.P_inv = self.problem.P0_inv.copy()
        est.x0bar = w.prior.copy()
        est.wbar = np.zeros_like(est.wbar)
        return True

    def _begin(self, y, u_applied):
        t0 = time.perf_counter()
        y, mask = check_measurement(y, self.model.ny)
        faults = []
        if not mask.all():
            faults.append(MEASUREMENT_NONFINITE.name)
        if u_applied is not None:
            u_applied = _vector_arg("u_applied", u_applied, self.model.nu)
            if not np.all(np.isfinite(u_applied)):
                raise ValueError("u_applied must be finite")
        ne = self.window.push(y, mask, u_applied)
        return t0, ne, faults

    # -- the two QPs of the independent scheme (also Estimator and MPCController) ------
    def _mhe_part(self, solver, ne, P_past, P_out, faults, tag):
        """The estimation QP on the window: ``(x_hat, (z, qp, QP status) or None after a
        fallback, (iterations, QPs, solve time))``; shifts the nominal, prior and arrival weight."""
        w = self.window
        Y, mask, U = w.data()
        ne_next = min(w.k + 1, w.Ne)
        z, qp, res, nqp, iters, st = solver.solve(ne, Y, mask, U, w.prior, w.P_inv, w.u_last,
                                                  params=(P_past, P_out), U_out=w.held())
        est = (z, qp, res.status)
        if z is None:
            faults.append(qp_fault(res.status, tag))
            z, res, est = qp.zbar, None, None
        window = self.problem.Ne > 0   # Ne = 0: the next prior is a prediction (_predict_prior)
        X = solver.advance(z, qp, res, ne, w.shift if window else 0, ne_next)
        if w.shift and window:
            self._arrival_step(X[0], U[0] if ne else w.u_last)
            w.prior = X[1].copy()
        if self._estimator_outcome(solver, est is not None):
            faults.append(REANCHORED.tagged(tag))
        return X[ne].copy(), est, (iters, nqp, st)

    def _mpc_part(self, solver, x, ref, P_ctrl, faults, tag):
        """The control QP with ``x_k`` pinned at ``x``: ``(u, (z, qp, QP status) or None after a
        fallback, (iterations, QPs, solve time))``; sets the plan and shifts the nominal."""
        w, m = self.window, self.model
        z, qp, res, nqp, iters, st = solver.solve(
            0, np.zeros((0, m.ny)), np.zeros((0, m.ny), bool), np.zeros((0, m.nu)), x, w.P_inv,
            w.u_last, x_pin=x, ref=ref, params=(P_ctrl, np.zeros((0, m.n_p))))
        ctl = (z, qp, res.status)
        iu0 = solver.cond.iu0
        if z is None:
            faults.append(qp_fault(res.status, tag))
            z, res, ctl = qp.zbar, None, None
            u = self._clip_input(solver.ubar[0], w.u_last)
        else:
            u = self._clip_input(z[iu0:iu0 + solver.nu], w.u_last)
        faults.extend(solver.cond.step_faults)
        if self.problem.disturbance == "worst_case":
            self._worst_case_w = _maximiser(qp) if res is not None else None
        self._plan = solver.split(z, 0)[2].copy()
        solver.advance(z, qp, res, 0, 1, 0)
        return u, ctl, (iters, nqp, st)

    def _predict_prior(self, solver, x_hat, u, p):
        """Without a backward window (Ne = 0): the arrival step at ``(x_hat, u)`` and the next
        prior and nominal ``x_{k+1|k} = F(x_hat, u, p)``, held finite inside the box (the
        nominal of ``solver``, if one is given)."""
        self._arrival_step(x_hat, u)
        pred = np.asarray(self.model.Fp(x_hat, u, p), float).reshape(-1)
        lo, hi = self.problem.state_box()
        pred = np.clip(np.nan_to_num(pred, nan=0.0, posinf=hi.max(), neginf=lo.min()), lo, hi)
        self.window.prior = pred.copy()
        if solver is not None:
            solver.x0bar = pred

    @staticmethod
    def _solver_faults(parts, status, faults):
        """Re-linearisation, inaccuracy and softening of the step's QPs (``(tag, solver)``)
        added to ``faults``; ``(status, violation)``."""
        for tag, sv in parts:
            if sv.relinearised:
                faults.append(RELINEARISED.tagged(tag))
        if any(sv.inaccurate for _, sv in parts):
            faults.append(QP_INACCURATE.name)
        violation = 0.0
        for tag, sv in parts:
            if sv.softened is not None:
                faults += [qp_fault(sv.softened[0], tag), SOFTENED.tagged(tag)]
                violation += sv.softened[1]
                if status == "ok":
                    status = STATUS_SOFTENED.name
        return status, violation

    def _finish(self, t0, u, x_hat, status, qp_status, iters, nqp, solve_time, costs, faults,
                violation=0.0):
        w = self.window
        w.u_last = u.copy()
        self._x_hat, self._u = x_hat, u
        self.last = StepInfo(w.k, u.copy(), x_hat[:self._n_phys].copy(), status, qp_status, iters, nqp,
                             solve_time, time.perf_counter() - t0, costs[0], costs[1], tuple(faults),
                             float(violation))
        w.k += 1
        return u.copy()


#: samples of the self-test of ``offset_free="output"`` in the simultaneous scheme, and the
#: range its response ratio must lie in (1: the estimate converged to the offset)
OUTPUT_D_SAMPLES, OUTPUT_D_RATIO = 60, (0.25, 1.75)


def check_output_disturbance(problem, solver="daqp", options=None):
    """Refuse ``offset_free="output"`` where the simultaneous scheme's estimate runs away.

    In the simultaneous QP the control cost pulls ``x_hat`` towards the target ``x_s``; with an
    output disturbance the estimation then explains the data by a larger ``d_hat``, which
    moves ``x_s`` further. Whether that loop settles depends on the window, ``phi`` and the
    weights (van der Pol with ``P0_d = 0.01, Q_d = 1e4``: right at ``Ne = 10``, at ``Ne = 4``
    ``d_hat`` drifts away from the offset and ``x2`` settled at -0.08 against 0.5). The test:
    the controller on its own model from ``(x_ref, u_ref)`` for :data:`OUTPUT_D_SAMPLES`
    samples, with and without a small constant output offset ``delta``; the difference of the
    two ``d_hat`` over ``delta`` (1 when the estimate found the offset) must lie in
    :data:`OUTPUT_D_RATIO`, else ``ValueError``. Inconclusive runs (a step not ``ok``, a model
    with ``theta``: no plant) are not refused.
    """
    m = problem.model
    if problem.offset_free != "output" or m.n_theta or problem.Ne == 0:
        return
    x0 = problem.x_ref_point
    ub = problem.u_bounds
    u0 = problem.u_ref if ub is None else np.clip(problem.u_ref, ub.lower, ub.upper)
    y0 = m.output(x0, u0)
    delta = 1e-3 * np.maximum(1.0, np.abs(y0))
    d_end = []
    for off in (0.0, delta):
        c = SimultaneousController(problem, x0, solver=solver, solver_options=options,
                                   u_prev=u0, _self_test=False)
        x, u = np.array(x0, float), u0
        for _ in range(OUTPUT_D_SAMPLES):
            u = c.step(m.output(x, u) + off)
            if c.last.status != "ok":
                return
            x = np.asarray(m.Fp(x, u, m.p_zero()), float).reshape(-1)
        d_end.append(c.d_hat)
    ratio = (d_end[1] - d_end[0]) / delta
    lo, hi = OUTPUT_D_RATIO
    if np.all((ratio >= lo) & (ratio <= hi)):
        return
    raise ValueError(
        f"offset_free='output' with the SimultaneousController: on its own model at (x_ref, "
        f"u_ref) a constant output offset gives d_hat = {np.round(ratio, 3).tolist()} x the "
        f"offset after {OUTPUT_D_SAMPLES} samples (1 = found; outside {list(OUTPUT_D_RATIO)}: "
        "the control cost pulls the estimate away, and the loop settles off its reference). "
        f"Use the IndependentController, a longer window (Ne = {problem.Ne} now), a slower "
        "disturbance (smaller P0_d, larger Q_d) or offset_free='input' (docs/tracking.md)")


class SimultaneousController(_Base):
    """Simultaneous MHE-MPC: one LTV QP per step (dense DAQP or the structured path).

    Parameters
    ----------
    problem : Problem
    x_prior : array_like (nx,)
        Prior of the initial state ``x_0``.
    sqp_iterations : int, optional
        QPs per step; 1 is the real-time mode, more re-linearise around the
        new solution (converging to the NLP's solution).
    sqp_tol : float, optional
        Stop the SQP loop early when ``max|z - zbar|`` falls below it.
    solver : str, optional
        ``"auto"`` (default): ``"daqp"``, or ``"riccati"`` for ``Ne + Nc >= 60`` (the measured
        rule of :func:`rtmhempc.stages.default_solver`; ``qp_solver`` tells which); ``"daqp"``: the
        dense condensed QP by DAQP's dual active set (persistent workspace, warm-started
        active set); ``"riccati"``: the structured path, the window kept as a multistage QP
        (:mod:`rtmhempc.stages`) and solved by the Riccati recursion and a Riccati-factored
        interior point (:mod:`rtmhempc.riccati`; refuses ``disturbance="worst_case"``);
        ``"osqp"`` (ADMM, persistent warm-started workspace) or any qpsolvers name (cold
        solve per step, for comparisons).
    solver_options : dict, optional
        Settings passed to the solver (defaults: ``qp.DAQP_DEFAULTS``,
        ``qp.OSQP_DEFAULTS``).
    u_prev : array_like (nu,), optional
        ``u_{-1}`` for the rate limits (default zero).
    unconstrained_first : bool, optional
        Solve ``H z = -g`` first and skip the QP solver when no bound is active
        (:func:`rtmhempc.qp.unconstrained_minimiser`). Default None: the back end's default
        (on for OSQP, DAQP and the structured path), or ``solver_options["unconstrained_first"]``
        where given (the older spelling; both given and different is an error).

    Examples
    --------
    >>> import rtmhempc as rm
    >>> p = rm.examples.van_der_pol_problem(Ne=5, Nc=5)
    >>> ctrl = rm.SimultaneousController(p, x_prior=[0.0, 0.0])
    >>> u = ctrl.step([0.1])
    >>> ctrl.last.status
    'ok'
    """

    def __init__(self, problem, x_prior, sqp_iterations=1, sqp_tol=0.0, solver="auto",
                 solver_options=None, u_prev=None, unconstrained_first=None, _self_test=True):
        self._ctor = _arguments(locals())
        solver_options = with_unconstrained_first(solver_options, unconstrained_first)
        self._init_common(problem, x_prior, u_prev, sqp_iterations, sqp_tol)
        solver = self._resolve_solver(solver)
        self.solver = _LTVSolver(self.problem, "simultaneous", solver, solver_options, sqp_iterations, sqp_tol)
        self.reset()
        if _self_test:
            check_output_disturbance(problem, solver, solver_options)

    @transactional
    def reset(self, x_prior=None, u_prev=None):
        """Start again from sample 0, with a new prior and ``u_{-1}`` (default: the initial ones).

        The references (``x_ref``, ``u_ref``) are kept: they hold until changed. The outputs
        after a reset equal a fresh controller's bit for bit; a refused argument changes nothing.
        """
        w = self.window
        w.restart(x_prior, u_prev)
        self.solver.reset(w.prior, self._clip_input(w.u_last, w.u_last))
        self._x_hat = w.prior.copy()
        self._plan = self.solver.ubar.copy()
        self.last = None

    @transactional
    def step(self, y, u_applied=None, *, x_ref=None, u_ref=None, p=None, p_preview=None,
             x_bounds=None, u_bounds=None, du_bounds=None, y_late=None):
        """Push ``y_k`` and return ``u_k`` (nu,).

        Parameters
        ----------
        y : array_like (ny,)
            Measurement ``y_k`` (non-finite entries: missing).
        u_applied : array_like (nu,), optional
            The input really applied at k-1 (if it differed from the one this
            controller returned).
        x_ref : array_like (nx,) or (Nc + 1, nx), optional
            New state reference (set point or trajectory over ``k..k+Nc``;
            NaN: that state not weighted). Held until changed.
        u_ref : array_like (nu,) or (Nc, nu), optional
            New input reference over ``k..k+Nc-1``. Held until changed.
        p : array_like (n_p,), optional
            Known parameters at sample k (models with ``n_p > 0``); held until
            given again (zero before the first).
        p_preview : array_like (Nc, n_p), optional
            Their forecast over the control stages ``k..k+Nc-1`` for this step
            (default: ``p_k`` held over the window).
        x_bounds, u_bounds, du_bounds : (lower, upper), optional
            New boxes from this step on, held until changed; only components
            bounded in the problem may be bounded (:mod:`rtmhempc.online`).
        y_late : dict, optional
            ``{d: y_{k-d}}``, measurements that arrive ``d`` samples late
            (``1 <= d <= Ne``): they fill the missing entries of their sample.

        A refused argument (``TypeError``/``ValueError`` naming it) leaves the
        controller unchanged.
        """
        ref, p, p_preview, t0, ne, faults = self._start(
            y, u_applied, x_ref, u_ref, p, p_preview, y_late,
            dict(x=x_bounds, u=u_bounds, du=du_bounds))
        ref = self._cost_reference(ref, self._x_hat)     # offset-free: d_hat of step k-1
        w, s = self.window, self.solver
        P_out, P_past, P_ctrl = w.push_parameters(p, p_preview, self.problem.Nc)
        Y, mask, U = w.data()
        z, qp, res, nqp, iters, st = s.solve(ne, Y, mask, U, w.prior, w.P_inv, w.u_last, ref=ref,
                                             params=(np.vstack([P_past, P_ctrl]), P_out),
                                             U_out=w.held())
        ne_next = min(w.k + 1, w.Ne)
        qp_status = res.status
        if z is None:   # QP failed: apply the shifted previous plan, keep the loop alive
            faults.append(qp_fault(res.status))
            z = qp.zbar
            u = self._clip_input(s.ubar[0], w.u_last)
            status, costs = "fallback", (np.nan, np.nan)
            res = None
        else:
            # project onto U and dU: the QP meets them only to its tolerance
            u = self._clip_input(z[s.cond.iu0:s.cond.iu0 + s.nu], w.u_last)
            status, costs = "ok", qp.costs(z)
        violation = 0.0
        if s.softened is not None and status == "ok":
            faults += [qp_fault(s.softened[0]), SOFTENED.name]
            status, violation = STATUS_SOFTENED.name, s.softened[1]
        if s.inaccurate:
            faults.append(QP_INACCURATE.name)
        self.solution = (ne, *s.split(z, ne))   # (ne, x_{k-ne}, w, plan) for validation
        faults.extend(s.cond.step_faults)
        if s.relinearised:
            faults.append(RELINEARISED.name)
        if self.problem.disturbance == "worst_case":
            self._worst_case_w = _maximiser(qp) if status == "ok" else None
        X = s.advance(z, qp, res, ne, w.shift, ne_next)
        if s.repaired:
            faults.append(NOMINAL_NONFINITE.name)
        if w.shift:
            self._arrival_step(X[0], U[0] if ne else u)
            w.prior = X[1].copy()
        if self._estimator_outcome(s, status != "fallback"):
            faults.append(REANCHORED.name)
        self._plan = s.split(z, ne)[2].copy()
        return self._finish(t0, u, X[ne].copy(), status, qp_status, iters, nqp, st, costs, faults,
                            violation)


class IndependentController(_Base):
    """Independent MHE + MPC: an MHE (phi = 1) then an MPC (phi = 0) from its estimate.

    Both QPs use the same condensing and solver as
    :class:`SimultaneousController`; ``last.iterations`` and
    ``last.solve_time`` add up both solves.

    Parameters
    ----------
    problem : Problem
        Its ``phi`` is ignored: the MHE uses 1, the MPC 0.
    x_prior : array_like (nx,)
    sqp_iterations, sqp_tol, solver, solver_options, u_prev, unconstrained_first
        As for :class:`SimultaneousController`, applied to both QPs.
    """

    def __init__(self, problem, x_prior, sqp_iterations=1, sqp_tol=0.0, solver="auto",
                 solver_options=None, u_prev=None, unconstrained_first=None):
        self._ctor = _arguments(locals())
        solver_options = with_unconstrained_first(solver_options, unconstrained_first)
        self._init_common(problem, x_prior, u_prev, sqp_iterations, sqp_tol)
        solver = self._resolve_solver(solver)
        self.mhe = _LTVSolver(self.problem, "estimation", solver, solver_options, sqp_iterations, sqp_tol)
        self.mpc = _LTVSolver(self.problem, "control", solver, solver_options, sqp_iterations, sqp_tol)
        self.reset()

    @transactional
    def reset(self, x_prior=None, u_prev=None):
        """Start again from sample 0; see :meth:`SimultaneousController.reset`."""
        w = self.window
        w.restart(x_prior, u_prev)
        u0 = self._clip_input(w.u_last, w.u_last)
        self.mhe.reset(w.prior, u0)
        self.mpc.reset(w.prior, u0)
        self._x_hat = w.prior.copy()
        self._plan = self.mpc.ubar.copy()
        self.last = None

    @transactional
    def step(self, y, u_applied=None, *, x_ref=None, u_ref=None, p=None, p_preview=None,
             x_bounds=None, u_bounds=None, du_bounds=None, y_late=None):
        """Push ``y_k`` and return ``u_k`` (nu,); see :meth:`SimultaneousController.step`."""
        ref, p, p_preview, t0, ne, faults = self._start(
            y, u_applied, x_ref, u_ref, p, p_preview, y_late,
            dict(x=x_bounds, u=u_bounds, du=du_bounds))
        P_out, P_past, P_ctrl = self.window.push_parameters(p, p_preview, self.problem.Nc)
        w = self.window
        x_hat, est, st_e = self._mhe_part(self.mhe, ne, P_past, P_out, faults, "mhe")
        ref = self._cost_reference(ref, x_hat)           # offset-free: this step's d_hat
        u, ctl, st_c = self._mpc_part(self.mpc, x_hat, ref, P_ctrl, faults, "mpc")
        if self.problem.Ne == 0:
            # no backward window: x_{k+1|k} = F(x_hat, u_k) is the next prior and MHE nominal
            # (what X[1] of the simultaneous problem is); the arrival step uses u_k too
            self._predict_prior(self.mhe, x_hat, u, P_ctrl[0])
        ok = est is not None and ctl is not None
        status, qp_status = ("ok", "solved") if ok else ("fallback", "failed")
        costs = (est[1].costs(est[0])[0], ctl[1].costs(ctl[0])[1]) if ok else (np.nan, np.nan)
        status, violation = self._solver_faults(((("mhe", self.mhe), ("mpc", self.mpc))),
                                                status, faults)
        return self._finish(t0, u, x_hat, status, qp_status, st_e[0] + st_c[0],
                            st_e[1] + st_c[1], st_e[2] + st_c[2], costs, faults, violation)
