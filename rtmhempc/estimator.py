"""Estimation alone and state feedback alone: the two QPs of the independent scheme, public.

``Estimator`` is the MHE of :class:`~rtmhempc.IndependentController` (the
estimation QP, phi = 1, no control window) for a problem with ``Nc = 0``
(any ``Nc`` is accepted; its control part is ignored) and a model that may
have no input (``Model(nu=0)``). ``MPCController`` is its MPC (the control
QP with ``x_k`` pinned at a measured state, no estimation window). Both use
the same condensing, solvers, softened QP, transactions and pickling as the
output-feedback controllers (docs/estimation.md).
"""
from __future__ import annotations

import time

import numpy as np

from .contract import NOMINAL_NONFINITE
from .step import with_unconstrained_first
from .controllers import (_arguments, _Base, _LTVSolver, _vector_arg, require_problem,
                          transactional)

__all__ = ["Estimator", "MPCController", "held_input"]


def held_input(window, u_applied, nu):
    """The input of an estimator's last interval: ``u_applied`` (validated) or the one held."""
    if u_applied is None:
        return window.u_last
    u_applied = _vector_arg("u_applied", u_applied, nu)
    if not np.all(np.isfinite(u_applied)):
        raise ValueError("u_applied must be finite")
    return u_applied


class Estimator(_Base):
    """Moving-horizon estimator: one condensed LTV QP on the backward window per step.

    Parameters
    ----------
    problem : Problem
        Its estimation part (``Ne``, ``P0``, ``Qe``, ``Re``, ``x_bounds``,
        ``w_bounds``, ``v_bounds``, ``arrival``, estimated parameters,
        offset-free disturbance) is used; ``Nc = 0`` is the estimation problem
        (a control window, if any, is ignored, and so is ``phi``). ``Ne = 0``
        is an extended Kalman filter step with ``arrival="ekf"``.
    x_prior : array_like (nx,)
        Prior of the initial state ``x_0`` (weighted by ``P0``).
    sqp_iterations, sqp_tol, solver, solver_options, unconstrained_first
        As for :class:`~rtmhempc.SimultaneousController`.
    u_prev : array_like (nu,), optional
        The input held before sample 0 (default zero); the inputs after it come
        with :meth:`step` (``u_applied``).

    Notes
    -----
    ``last`` is a :class:`~rtmhempc.StepInfo` whose ``u`` is the input held
    over the last sampling interval (``u_applied``, or the one held before)
    and whose ``cost_control`` is 0.

    Examples
    --------
    >>> import numpy as np, rtmhempc as rm
    >>> p, x0, x_prior = rm.examples.batch_reactor_case()
    >>> est = rm.Estimator(p, x_prior)
    >>> x_hat = est.step([32.84 * 0.55])
    >>> bool(np.all(x_hat >= 0))
    True
    """

    #: ``step`` returns the estimate, not an input (rtmhempc.sim.closed_loop)
    estimates_only = True

    def __init__(self, problem, x_prior, sqp_iterations=1, sqp_tol=0.0, solver="auto",
                 solver_options=None, u_prev=None, unconstrained_first=None):
        self._ctor = _arguments(locals())
        solver_options = with_unconstrained_first(solver_options, unconstrained_first)
        self._init_common(problem, x_prior, u_prev, sqp_iterations, sqp_tol)
        solver = self._resolve_solver(solver)
        self.mhe = _LTVSolver(self.problem, "estimation", solver, solver_options, sqp_iterations,
                              sqp_tol)
        self.reset()

    @transactional
    def reset(self, x_prior=None, u_prev=None):
        """Start again from sample 0 with a new prior and held input (default: the initial ones).

        Run-time bounds are kept (they hold until changed); the outputs after a reset equal a
        fresh estimator's.
        """
        w = self.window
        w.restart(x_prior, u_prev)
        self.mhe.reset(w.prior, w.u_last)
        self._x_hat = w.prior.copy()
        self._plan = np.zeros((0, self.model.nu))
        self.last = None

    @transactional
    def step(self, y, u_applied=None, *, p=None, y_late=None, x_bounds=None):
        """Push ``y_k`` and return the estimate ``x_{k|k}`` (nx,).

        Parameters
        ----------
        y : array_like (ny,)
            Measurement ``y_k``; non-finite entries are missing (a slow sensor
            between its samples: docs/estimation.md, multi-rate).
        u_applied : array_like (nu,), optional
            The input applied over ``[t_{k-1}, t_k)`` (``u_{k-1}``; at k = 0 the
            one held before the start). Held until given again (default: the
            last one given, else ``u_prev``).
        p : array_like (n_p,), optional
            Known parameters at sample k, held until given again.
        y_late : dict, optional
            ``{d: y_{k-d}}`` (``1 <= d <= Ne``): measurements that arrive late fill
            the missing entries of their sample in the window.
        x_bounds : (lower, upper), optional
            New state box from this step on (:mod:`rtmhempc.online`).

        A refused argument (``TypeError``/``ValueError`` naming it) leaves the
        estimator unchanged.
        """
        w = self.window
        held = held_input(w, u_applied, self.model.nu)
        if self.problem.Ne == 0 and w.k > 0:
            # no backward window: the prior is the prediction F(x_hat_{k-1}, u_{k-1}, p_{k-1})
            self._predict_prior(self.mhe, self._x_hat, held, w.p_last)
        _, p, _, t0, ne, faults = self._start(y, held, None, None, p, None, y_late,
                                              dict(x=x_bounds))
        P_out, P_past, _ = w.push_parameters(p, None, 0)
        x_hat, est, st = self._mhe_part(self.mhe, ne, P_past, P_out, faults, "")
        if self.mhe.repaired:
            faults.append(NOMINAL_NONFINITE.name)
        status, qp_status = ("ok", est[2]) if est else ("fallback", "failed")
        costs = (est[1].costs(est[0])[0], 0.0) if est else (np.nan, np.nan)
        status, violation = self._solver_faults((("", self.mhe),), status, faults)
        self._finish(t0, held, x_hat, status, qp_status, st[0], st[1], st[2], costs, faults,
                     violation)
        return self.x_hat


class MPCController(_Base):
    """State-feedback MPC: one condensed LTV QP on the forward window, ``x_k`` measured.

    Parameters
    ----------
    problem : Problem
        Its control part (``Nc >= 1``, ``Qc``, ``Rc``, ``S``, ``Rd``, the
        bounds, references, worst case) is used; the estimation part and
        ``phi`` are ignored. Estimated parameters and offset-free
        disturbances need an estimator: refused.
    x0 : array_like (nx,), optional
        State the first QP is set up at (default zero).
    sqp_iterations, sqp_tol, solver, solver_options, u_prev, unconstrained_first
        As for :class:`~rtmhempc.SimultaneousController`.

    Examples
    --------
    >>> import rtmhempc as rm
    >>> mpc = rm.MPCController(rm.examples.van_der_pol_problem(Nc=10))
    >>> u = mpc.step([1.5, -1.0])
    >>> mpc.last.status
    'ok'
    """

    def __init__(self, problem, x0=None, sqp_iterations=1, sqp_tol=0.0, solver="auto",
                 solver_options=None, u_prev=None, unconstrained_first=None):
        self._ctor = _arguments(locals())
        solver_options = with_unconstrained_first(solver_options, unconstrained_first)
        require_problem(problem)
        if problem.augmentation is not None:
            raise ValueError("problem: MPCController is state feedback; estimated parameters "
                             "(n_theta > 0) and offset_free need an estimate (use "
                             "IndependentController, or an Estimator in front)")
        if problem.Nc == 0:
            raise ValueError("problem has Nc = 0: no control window to plan over")
        nx = problem.model.nx
        self._init_common(problem, np.zeros(nx) if x0 is None else x0, u_prev, sqp_iterations,
                          sqp_tol)
        solver = self._resolve_solver(solver)
        self.mpc = _LTVSolver(self.problem, "control", solver, solver_options, sqp_iterations,
                              sqp_tol)
        self.reset()

    @transactional
    def reset(self, x0=None, u_prev=None):
        """Start again from sample 0 (references and run-time bounds are kept)."""
        w = self.window
        w.restart(x0, u_prev)
        self.mpc.reset(w.prior, self._clip_input(w.u_last, w.u_last))
        self._x_hat = w.prior.copy()
        self._plan = self.mpc.ubar.copy()
        self.last = None

    @transactional
    def step(self, x, *, x_ref=None, u_ref=None, p=None, p_preview=None, x_bounds=None,
             u_bounds=None, du_bounds=None):
        """Return ``u_k`` (nu,) for the measured state ``x_k``.

        Parameters
        ----------
        x : array_like (nx,)
            The state at sample k (finite).
        x_ref, u_ref, p, p_preview, x_bounds, u_bounds, du_bounds
            As for :meth:`SimultaneousController.step` (held until changed).
        """
        t0 = time.perf_counter()
        m, w = self.model, self.window
        x = _vector_arg("x", x, m.nx)
        if not np.all(np.isfinite(x)):
            raise ValueError("x must be finite (a state-feedback controller needs the whole state)")
        ref = self._updated_reference(x_ref, u_ref)
        p, p_preview = self._checked_parameters(p, p_preview)
        self._apply_bounds(self.bounds.updated(x=x_bounds, u=u_bounds, du=du_bounds))
        self.reference = ref
        if p is not None:
            w.p_last = p
        P_ctrl = np.tile(w.p_last, (self.problem.Nc, 1)) if p_preview is None else p_preview
        faults = []
        u, ctl, st = self._mpc_part(self.mpc, x, ref, P_ctrl, faults, "")
        status, qp_status = ("ok", ctl[2]) if ctl else ("fallback", "failed")
        costs = (0.0, ctl[1].costs(ctl[0])[1]) if ctl else (np.nan, np.nan)
        status, violation = self._solver_faults((("", self.mpc),), status, faults)
        return self._finish(t0, u, x.copy(), status, qp_status, st[0], st[1], st[2], costs, faults,
                            violation)
