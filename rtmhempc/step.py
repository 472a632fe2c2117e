"""What one controller step reads and reports: ``StepInfo``, the checks of a step's arguments,
the measurement window, and the definiteness check of the first condensed QP.

:mod:`rtmhempc.controllers` re-exports the public names (``StepInfo``, ``check_measurement``,
``check_parameters``, ...).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


#: hard-QP statuses after which the softened QP is tried (max_iter_reached falls back directly)
SOFTEN_ON = ("infeasible", "failed")
#: QP statuses reported as the fault "qp_inaccurate" (the solver stopped at its cap or its
#: tolerance was not met): never a silent "ok"
INACCURATE = ("solved_inaccurate", "max_iter_reached")
#: consecutive estimator fallbacks from which every further one re-anchors the arrival
#: (:meth:`_Base._estimator_outcome`; the generated C's ``RTM_REANCHOR_AFTER``)
REANCHOR_AFTER = 2


@dataclass
class StepInfo:
    """What one ``step()`` did; shared by the Python controllers and the C binding.

    Attributes
    ----------
    k : int
        Sample index of this step.
    u : ndarray (nu,)
        Applied input ``u_k``.
    x_hat : ndarray (nx,)
        Estimate ``x_{k|k}``.
    status : str
        ``"ok"``, ``"softened"`` when the hard QP was infeasible (or failed)
        and the softened QP was solved instead, or ``"fallback"`` when no QP
        gave a solution and the shifted previous plan was applied.
    qp_status : str
        Status of the (last) QP solve.
    iterations : int
        QP solver iterations summed over the step's QPs.
    sqp_iterations : int
        QPs solved in this step.
    solve_time, step_time : float
        Seconds in the QP solver(s) and in the whole step.
    cost_estimation, cost_control : float
        Psi_E and Psi_C of the LTV model at the solution.
    faults : tuple of str
        Faults handled this step (e.g. ``"measurement_nonfinite"``).
    violation : float
        Sum of the slacks when the step solved the softened QP (status
        ``"softened"``, see :mod:`rtmhempc.soft`), else 0.
    """

    k: int
    u: np.ndarray
    x_hat: np.ndarray
    status: str
    qp_status: str
    iterations: int
    sqp_iterations: int
    solve_time: float
    step_time: float
    cost_estimation: float
    cost_control: float
    faults: tuple = field(default_factory=tuple)
    violation: float = 0.0

    @property
    def cost(self):
        """Psi_E + Psi_C (unweighted sum; the QP minimises the phi-weighted one)."""
        return self.cost_estimation + self.cost_control


_BLAS_LIMITED = False


def limit_blas_threads():
    """Limit the process's BLAS/LAPACK to one thread (once; called by every controller).

    The step's dense products and factorisations are small (nz ~ 10-200):
    BLAS threads cost more than they save, and on a loaded machine their
    spinning stalls a step by up to 100x (rotating masses, nz = 128: Cholesky
    0.1 ms -> 135 ms with two OpenBLAS threads and other processes running).
    This is a process-wide setting (threadpoolctl); set the environment
    variable ``RTMHEMPC_BLAS_THREADS`` to another count (or ``0``: leave BLAS
    alone) before the first controller is built.
    """
    global _BLAS_LIMITED
    if _BLAS_LIMITED:
        return
    _BLAS_LIMITED = True
    import os

    n = int(os.environ.get("RTMHEMPC_BLAS_THREADS", "1"))
    if n > 0:
        from threadpoolctl import threadpool_limits
        threadpool_limits(limits=n, user_api="blas")


def _vector_arg(name, value, n):
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be numeric with {n} entries") from None
    if v.shape[0] != n:
        raise ValueError(f"{name} has {v.shape[0]} entries, expected {n}")
    return v


def check_measurement(y, ny):
    """Validate a measurement: shape errors raise; non-finite entries are returned masked."""
    try:
        complex_ = np.iscomplexobj(y)
        arr = None if complex_ else np.asarray(y, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"y must be a numeric array of {ny} entries, got {type(y).__name__}") from None
    if complex_:
        raise TypeError("y must be real, got complex values")
    if arr.ndim > 1 and arr.size == ny:
        arr = arr.reshape(-1)
    if arr.ndim == 0 and ny == 1:
        arr = arr.reshape(1)
    if arr.shape != (ny,):
        raise ValueError(f"y has shape {arr.shape}, expected ({ny},)")
    return arr, np.isfinite(arr)


def check_parameters(problem, p, p_preview):
    """``(p, p_preview)`` of a ``step()`` validated against ``problem`` (None kept).

    ``p`` (n_p,) and ``p_preview`` (Nc, n_p) must be finite; a model without
    parameters refuses both. ``ValueError``/``TypeError`` name the argument.
    """
    n_p, Nc = problem.model.n_p, problem.Nc
    if n_p == 0:
        if p is not None or p_preview is not None:
            raise ValueError("p/p_preview: the model has no known parameters (n_p = 0)")
        return None, None
    if p is not None:
        p = _vector_arg("p", p, n_p)
        if not np.all(np.isfinite(p)):
            raise ValueError("p must be finite")
    if p_preview is not None:
        try:
            pp = np.asarray(p_preview, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"p_preview must be numeric of shape ({Nc}, {n_p})") from None
        if pp.shape != (Nc, n_p):
            raise ValueError(f"p_preview has shape {pp.shape}, expected ({Nc}, {n_p})")
        if not np.all(np.isfinite(pp)):
            raise ValueError("p_preview must be finite")
        p_preview = pp.copy()
    return p, p_preview


class _Window:
    """Measurements and applied inputs of the backward window, plus the prior."""

    def __init__(self, problem, x_prior, u_prev):
        self.problem = problem
        self.Ne = problem.Ne
        m = problem.model
        self.nx, self.nu, self.ny = m.nx, m.nu, m.ny
        self.reset(x_prior, u_prev)

    def restart(self, x_prior=None, u_prev=None):
        """``reset`` with the initial prior / held input where an argument is None (what every
        controller's ``reset`` does)."""
        self.reset(self.x_prior0 if x_prior is None else x_prior,
                   self.u_prev0 if u_prev is None else u_prev)

    def reset(self, x_prior, u_prev):
        aug = self.problem.augmentation
        if aug is not None:        # a prior of the physical states: theta_prior, d = 0 appended
            x_prior = aug.prior(x_prior)
        x_prior = _vector_arg("x_prior", x_prior, self.nx)
        if not np.all(np.isfinite(x_prior)):
            raise ValueError("x_prior must be finite")
        u_prev = np.zeros(self.nu) if u_prev is None else _vector_arg("u_prev", u_prev, self.nu)
        if not np.all(np.isfinite(u_prev)):
            raise ValueError("u_prev must be finite")
        ub = self.problem.u_bounds
        if ub is not None and not ub.contains(u_prev):
            raise ValueError(f"u_prev {u_prev.tolist()} (default: zeros) lies outside u_bounds {ub}: "
                             "no input the controller may apply; pass the input applied before the "
                             "start, inside U")
        self.x_prior0, self.u_prev0 = x_prior.copy(), u_prev.copy()   # what reset() returns to
        self.k = 0
        self.Y, self.mask = [], []
        self.Uo = []                          # input held at each node's sample (u_{j-1})
        self.Pk = []                          # known parameters p of the window's nodes
        self.p_last = np.zeros(self.problem.model.n_p)    # p holds until given again
        self.prior = x_prior.copy()
        self.P_inv = self.problem.P0_inv.copy()
        self.u_last = u_prev.copy()
        self.fails = 0                        # consecutive estimator fallbacks

    def push(self, y, mask, u_applied):
        held = self.u_last if u_applied is None else u_applied   # u_prev at k = 0
        self.Y.append(y)
        self.mask.append(mask)
        self.Uo.append(held)
        ne = min(self.k, self.Ne)
        self.Y, self.mask = self.Y[-(ne + 1):], self.mask[-(ne + 1):]
        self.Uo = self.Uo[-(ne + 1):]
        return ne

    def fill_late(self, late):
        """Put late measurements ``[(d, y_{k-d})]`` into the window (after this step's push):
        each fills the missing entries of its sample; measured entries are kept."""
        for d, y in late:
            j = len(self.Y) - 1 - d
            fill = ~self.mask[j] & np.isfinite(y)
            if fill.any():
                self.Y[j] = np.where(fill, y, self.Y[j])
                self.mask[j] = self.mask[j] | fill

    @property
    def U(self):
        """The inputs applied at the window's past stages k-ne..k-1: the input held at each
        later node's sample."""
        return self.Uo[1:]

    def held(self):
        """(ne+1, nu): the input held when each window measurement was sampled (``u_{j-1}``;
        the output map's ``u`` for a model with feed-through)."""
        return np.array(self.Uo).reshape(len(self.Y), self.nu)

    def push_parameters(self, p, p_preview, Nc):
        """Record ``p_k`` (None: the held one); ``(P_out, P_past, P_ctrl)`` of this step:
        the output nodes k-ne..k, the past stages k-ne..k-1, the control stages k..k+Nc-1
        (``p_preview`` or ``p_k`` held)."""
        if p is not None:
            self.p_last = p
        self.Pk.append(self.p_last)
        self.Pk = self.Pk[-len(self.Y):]
        P_out = np.array(self.Pk).reshape(len(self.Y), -1)
        P_ctrl = np.tile(self.p_last, (Nc, 1)) if p_preview is None else p_preview
        return P_out, P_out[:-1], P_ctrl

    def data(self):
        ne = len(self.Y) - 1
        return (np.array(self.Y), np.array(self.mask),
                np.array(self.U).reshape(ne, self.nu))

    @property
    def shift(self):
        """1 when the window start moves at the next step."""
        return 1 if self.k >= self.Ne else 0


#: smallest eigenvalue / largest of the condensed Hessian (free variables) that is accepted
DEFINITE_TOL = 1e-13


def _hard_part(qp, cond):
    """The plain condensed QP inside a worst-case one (its dual variables have no Hessian)."""
    n, m = cond.hard_size(qp)
    if n == len(qp.g):
        return qp
    from types import SimpleNamespace
    return SimpleNamespace(H=qp.H[:n, :n], g=qp.g[:n], A=qp.A[:m, :n], l=qp.l[:m], u=qp.u[:m],
                           structured=False)


def check_definite(qp, role):
    """Refuse a condensed Hessian that is singular (to double precision) on the variables the
    equality rows leave free: some direction has no cost (e.g. ``Rc = 0`` with nothing else on
    the inputs, or weights 1e300 next to 1e-2), so the QP's solution is not unique."""
    if qp.structured:
        from .riccati import definite

        if not definite(qp.stage_qp):
            raise ValueError(f"the multistage QP of the first step ({role}) is singular: a Riccati "
                             "pivot is not positive definite, so some decision variable has no (or "
                             "a negligible) cost, e.g. Rc = 0 with nothing else weighting the "
                             "inputs or phi = 1 in the simultaneous problem. Give every input and "
                             "state a positive weight")
        return
    n = len(qp.g)
    fixed = np.zeros(n, bool)
    for r in np.flatnonzero(qp.l == qp.u):   # rows that pin one variable (the MPC's x_k)
        nzc = np.flatnonzero(qp.A[r])
        if len(nzc) == 1:
            fixed[nzc] = True
    H = qp.H[np.ix_(~fixed, ~fixed)]
    if not H.size:
        return
    eig = np.linalg.eigvalsh(0.5 * (H + H.T))
    if eig.min() <= DEFINITE_TOL * max(abs(eig.max()), 1e-300):
        raise ValueError(f"the condensed Hessian of the first QP ({role}) is singular: smallest "
                         f"eigenvalue {eig.min():.3g} against largest {eig.max():.3g}; some decision "
                         "variable has no (or a negligible) cost, e.g. Rc = 0 with nothing else "
                         "weighting the inputs, or weights spanning more than 1e13 (give every "
                         "input and state a positive weight within a few decades of the others); "
                         "a simultaneous problem with phi = 1 plans inputs at no cost: for "
                         "estimation alone use rtmhempc.Estimator (Problem(Nc=0))")


def with_unconstrained_first(solver_options, unconstrained_first):
    """``solver_options`` with the controller option ``unconstrained_first`` (None: as given).

    The shortcut (:func:`rtmhempc.qp.unconstrained_minimiser`: solve ``H z = -g`` first and
    skip the solver when no bound is active) is the controller's choice, not a solver setting;
    the back ends also read it from ``solver_options`` (the older spelling).
    """
    if unconstrained_first is None:
        return solver_options
    if not isinstance(unconstrained_first, (bool, np.bool_)):
        raise TypeError(f"unconstrained_first must be True or False, got {unconstrained_first!r}")
    if solver_options is not None and not isinstance(solver_options, dict):
        raise TypeError(f"solver_options must be a dict, got {type(solver_options).__name__}")
    given = (solver_options or {}).get("unconstrained_first")
    if given is not None and bool(given) != bool(unconstrained_first):
        raise ValueError(f"unconstrained_first={unconstrained_first!r} contradicts "
                         f"solver_options['unconstrained_first']={given!r}; give one of them")
    return dict(solver_options or {}, unconstrained_first=bool(unconstrained_first))
