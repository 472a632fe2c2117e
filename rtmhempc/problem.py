"""The simultaneous MHE-MPC problem: horizons, weights, bounds (docs/formulation.md).

Everything is validated here, once; the controllers and the code generator
trust a ``Problem``.
"""
from __future__ import annotations

import inspect
import numbers

import numpy as np

from .model import Model, _positive_int
from .sanity import check_definite_blocks as _check_definite

__all__ = ["Problem", "Bounds", "PROBLEM_FIELDS"]

DISTURBANCE_MODES = ("none", "worst_case")
#: largest weight entry accepted (a residual of 1e5 squared times it stays below 1e308)
MAX_WEIGHT = 1e150
ARRIVAL_MODES = ("fixed", "ekf", "adaptive")


class Bounds:
    """A box ``lower <= z <= upper``; infinite entries mean "no bound"."""

    def __init__(self, lower, upper):
        self.lower = lower
        self.upper = upper

    @property
    def finite(self):
        """Mask of the components with at least one finite side."""
        return np.isfinite(self.lower) | np.isfinite(self.upper)

    def contains(self, z, tol=0.0):
        z = np.asarray(z, float)
        return bool(np.all(z >= self.lower - tol) and np.all(z <= self.upper + tol))

    def violation(self, z):
        z = np.asarray(z, float)
        return float(np.max(np.concatenate([[0.0], self.lower - z, z - self.upper])))

    def __repr__(self):
        return f"Bounds({self.lower.tolist()}, {self.upper.tolist()})"


def _weight(name, value, n, definite=False):
    """A scalar (times I), a vector (diagonal) or an n x n matrix, symmetric PSD/PD."""
    try:
        M = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number or an array of numbers") from None
    if M.ndim == 0:
        M = float(M) * np.eye(n)
    elif M.ndim == 1:
        if M.shape[0] != n:
            raise ValueError(f"{name} has {M.shape[0]} diagonal entries, expected {n}")
        M = np.diag(M)
    elif M.shape != (n, n):
        raise ValueError(f"{name} has shape {M.shape}, expected ({n}, {n})")
    if n == 0:                                   # Model(nu=0): an empty input weight
        return np.zeros((0, 0))
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} must be finite")
    if np.abs(M).max(initial=0.0) > MAX_WEIGHT:
        raise ValueError(f"{name} has entries up to {np.abs(M).max():.3g}: beyond {MAX_WEIGHT:.0e} "
                         "the condensed QP (weights times squared residuals) overflows double "
                         "precision; rescale the weights")
    if not np.allclose(M, M.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(M).max())):
        raise ValueError(f"{name} must be symmetric")
    M = 0.5 * (M + M.T)
    eig = np.linalg.eigvalsh(M)
    scale = max(1.0, np.abs(eig).max())
    if definite:
        _check_definite(name, M)
    if eig.min() < -1e-10 * scale:
        raise ValueError(f"{name} must be positive semidefinite (smallest eigenvalue {eig.min():.3g})")
    return M


def _array(name, value, n, what="must be a number or an array of numbers"):
    """A scalar (broadcast) or n entries as a float vector; TypeError/ValueError name ``name``."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} {what}") from None
    a = np.full(n, float(a)) if a.ndim == 0 else a.reshape(-1)
    if a.shape[0] != n:
        raise ValueError(f"{name} has {a.shape[0]} entries, expected {n}")
    return a


def _vector(name, value, n, default=0.0):
    if value is None:
        return np.full(n, float(default))
    v = _array(name, value, n)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite")
    return v


def _scale(name, value, n):
    """Positive finite scales, a scalar or one per component (default 1)."""
    v = _vector(name, value, n, default=1.0)
    if np.any(v <= 0):
        raise ValueError(f"{name} must be positive, got {v.tolist()}")
    return v


def _no_trajectory(name, value, n, rows):
    """A Problem's reference is a set point: a (rows, n) trajectory is refused naming step()."""
    if np.ndim(value) == 2 and np.shape(value) != (1, n):
        raise ValueError(f"{name} of a Problem is a set point ({n},), got shape {np.shape(value)}; "
                         f"a trajectory ({rows}, {n}) goes to step({name}=...) (C: set_reference)")


def _huber(name, value, n):
    """The Huber threshold: None (least squares) or positive finite values, a scalar or n."""
    if value is None:
        return None
    v = _array(name, value, n, "must be None, a positive number or an array of them (units of y)")
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ValueError(f"{name} must be positive and finite (None: least squares), got "
                         f"{v.tolist()}")
    return v


def _reference_point(value, n, Nc=None):
    """``x_ref``: finite or NaN (NaN = that state is not weighted)."""
    if value is None:
        return np.zeros(n)
    _no_trajectory("x_ref", value, n, "Nc+1" if Nc is None else Nc + 1)
    v = _array("x_ref", value, n)
    if np.any(np.isinf(v)):
        raise ValueError("x_ref must be finite or NaN (NaN: state not weighted)")
    return v


def _bounds(name, value, n):
    if value is None:
        return None
    if isinstance(value, Bounds):
        value = (value.lower, value.upper)
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise TypeError(f"{name} must be a (lower, upper) pair, got {type(value).__name__}")
    sides = []
    for side, v, fill in (("lower", value[0], -np.inf), ("upper", value[1], np.inf)):
        if v is None:
            v = fill
        elif isinstance(v, (list, tuple)):
            v = [fill if e is None else e for e in v]   # None per entry: no bound there
        a = _array(f"{name} {side} bound", v, n, what="must be numeric")
        if np.any(np.isnan(a)):
            raise ValueError(f"{name} {side} bound contains NaN")
        sides.append(a)
    lo, up = sides
    if np.any(lo == np.inf) or np.any(up == -np.inf):
        raise ValueError(f"{name}: a lower bound of +inf or an upper bound of -inf is infeasible")
    if np.any(lo > up):
        i = int(np.argmax(lo > up))
        raise ValueError(f"{name}: lower bound {lo[i]} > upper bound {up[i]} at index {i}")
    if not np.any(np.isfinite(lo) | np.isfinite(up)):
        return None
    return Bounds(lo, up)


def _channels(G, nx):
    """``Problem(G=...)``: None (the identity) or a finite (nx, nw) matrix, nw >= 1."""
    if G is None:
        return None
    try:
        M = np.asarray(G, dtype=float)
    except (TypeError, ValueError):
        raise TypeError("G must be an (nx, nw) array of numbers") from None
    if M.ndim != 2 or M.shape[0] != nx or M.shape[1] < 1:
        raise ValueError(f"G has shape {M.shape}, expected ({nx}, nw) with nw >= 1 "
                         "(x+ = F(x, u) + G w)")
    if not np.all(np.isfinite(M)):
        raise ValueError("G must be finite")
    if np.linalg.matrix_rank(M) < M.shape[1]:
        raise ValueError(f"G ({nx} x {M.shape[1]}) has dependent columns: two noise channels "
                         "move the states the same way; drop one")
    return M.copy()


def _blocks(u_blocks, Nc):
    """``Problem(u_blocks=...)``: None or a tuple of positive ints summing to ``Nc``."""
    if u_blocks is None:
        return None
    try:
        b = [int(v) for v in u_blocks]
        exact = all(float(v) == int(v) and not isinstance(v, bool) for v in u_blocks)
    except (TypeError, ValueError):
        raise TypeError(f"u_blocks must be a sequence of positive ints, got {u_blocks!r}") from None
    if not exact:
        raise TypeError(f"u_blocks must be a sequence of positive ints, got {list(u_blocks)!r}")
    if not b or min(b) < 1:
        raise ValueError(f"u_blocks must be positive block lengths, got {b}")
    if sum(b) != Nc:
        raise ValueError(f"u_blocks {b} sum to {sum(b)}, expected Nc = {Nc}")
    return tuple(b)


def psd_sqrt(M):
    """Symmetric square root ``L`` with ``L.T @ L = M`` (PSD ``M``)."""
    w, V = np.linalg.eigh(M)
    return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T


#: relative margin below which H_w counts as not positive definite
CONCAVITY_TOL = 1e-9


def gamma_w(A_list, nx, G=None):
    """``Gamma_w``: ``(Nc+1, nx, Nc*nw)``, ``d x_i / d w`` on the control window.

    ``A_list`` holds the stage Jacobians ``A_0..A_{Nc-1}`` of the control window;
    ``G`` (nx, nw) the noise channels (None: the identity, nw = nx).
    """
    Nc = len(A_list)
    nw = nx if G is None else G.shape[1]
    E = np.eye(nx) if G is None else G
    Gam = np.zeros((Nc + 1, nx, Nc * nw))
    for i in range(1, Nc + 1):
        Gam[i] = A_list[i - 1] @ Gam[i - 1]
        Gam[i][:, (i - 1) * nw:i * nw] += E
    return Gam


def _weighted_rows(Gam, LQc, LS, nu):
    """``G``: the w-columns of the control residual rows ``[Jx; JS; Ju]``."""
    Nc = Gam.shape[0] - 1
    nw = Gam.shape[2]
    Gx = np.einsum("ab,nbw->naw", LQc, Gam[:Nc]).reshape(-1, nw)
    return np.vstack([Gx, LS @ Gam[Nc], np.zeros((Nc * nu, nw))])


def concavity(problem, A_list=None):
    """``(H_w, G, Qwc_blk)`` for the problem, at ``A_list`` or at ``(x_ref, u_ref)``."""
    m = problem.model
    nx, Nc = m.nx, problem.Nc
    if A_list is None:
        A = np.asarray(m.Fp_x(problem.x_ref_point, problem.u_ref, m.p_zero()))
        A_list = [A] * Nc
    Gam = gamma_w(A_list, nx, problem.G)
    G = _weighted_rows(Gam, psd_sqrt(problem.Qc), psd_sqrt(problem.S), m.nu)
    Qblk = np.kron(np.eye(Nc), problem.Qwc)
    return Qblk - G.T @ G, G, Qblk


def check_qwc(problem):
    """Raise ``ValueError`` when ``Qwc`` does not make the inner max concave at the reference.

    The message gives the smallest factor ``c`` such that ``c * Qwc`` works.
    """
    with np.errstate(all="ignore"):
        Hw, G, Qblk = concavity(problem)
    if not np.isfinite(Hw).all():
        raise ValueError("disturbance='worst_case': the model's Jacobian dF/dx at the reference "
                         f"(x_ref={problem.x_ref.tolist()}, u_ref={problem.u_ref.tolist()}) is not "
                         "finite, so the concavity of the inner max cannot be checked there; "
                         "choose a reference where the model is differentiable")
    emin = float(np.linalg.eigvalsh(Hw).min())
    scale = max(1.0, float(np.abs(np.linalg.eigvalsh(Qblk)).max()))
    if emin > CONCAVITY_TOL * scale:
        return emin
    Li = np.linalg.inv(np.linalg.cholesky(Qblk))
    T = Li @ (G.T @ G) @ Li.T
    cmin = float(np.linalg.eigvalsh(0.5 * (T + T.T)).max())
    sug = problem.Qwc * cmin * 1.01
    sug_s = f"{sug[0, 0]:.4g}" if np.allclose(sug, sug[0, 0] * np.eye(len(sug))) else "that matrix"
    raise ValueError(
        f"Qwc is too small for disturbance='worst_case': H_w = Qwc_blk - Gamma_w' Qbar Gamma_w has "
        f"smallest eigenvalue {emin:.4g} at the reference linearisation (x_ref, u_ref), so the "
        f"maximisation over the future disturbances is not concave. Qwc must exceed {cmin:.6g} "
        f"times the given Qwc (e.g. Qwc = {sug_s}).")


class Problem:
    """Simultaneous MHE-MPC problem at every sample (docs/formulation.md).

    ``Psi = phi * Psi_E + (1 - phi) * Psi_C`` with the arrival cost
    ``||x_{k-Ne} - xbar||^2_{P^-1}``, process noise ``||w||^2_Qe`` and output
    residuals ``||y - h(x)||^2_Re`` over the backward window, and
    ``||x - x_ref||^2_Qc + ||u - u_ref||^2_Rc`` plus ``||x_N - x_ref||^2_S``
    over the forward window. ``||a||^2_M = a' M a`` (no factor 1/2).

    Parameters
    ----------
    model : Model
    Ne : int
        Estimation (backward) window, >= 0 samples.
    Nc : int
        Control (forward) window, >= 0 samples. ``Nc = 0``: an estimation
        problem (:class:`rtmhempc.Estimator`; the control weights are then
        optional and unused).
    phi : float
        Estimation/control trade-off in [0, 1].
    P0 : float or array_like
        Initial arrival covariance (its inverse weights the arrival cost), PD.
    Qe, Re : float or array_like
        Weights of the estimated process noise (nw) and output residual (ny).
    Qc, Rc : float or array_like
        Control stage weights on the state (nx) and input (nu); required
        when ``Nc > 0``.
    S : float, array_like or "dare"
        Terminal weight (required when ``Nc > 0``); ``"dare"`` solves the discrete Riccati equation of
        the model linearised at ``(x_ref, u_ref)`` with ``Qc, Rc``.
    x_bounds, u_bounds, du_bounds, w_bounds, v_bounds, terminal_bounds : (lower, upper), optional
        Boxes on the states (both windows), inputs, input increments, estimated
        process noise, estimated output noise and the terminal state.
    x_ref, u_ref : array_like, optional
        Initial set point (default zero); a controller's ``step(..., x_ref=,
        u_ref=)`` changes it at run time (see :mod:`rtmhempc.reference`).
        NaN in ``x_ref``: that state is not weighted.
    Rd : float or array_like, optional
        Input-rate weight (nu): ``sum_j ||u_j - u_{j-1}||^2_Rd`` in Psi_C over
        the control window, ``u_{-1}`` the last applied input. Default none.
    v_huber : float or array_like (ny,), optional
        Huber threshold ``delta`` of the output residuals, in the units of
        ``y``: a residual ``v`` of output ``i`` costs ``Re_ii v^2`` while
        ``|v| <= delta_i`` and ``Re_ii (2 delta_i |v| - delta_i^2)`` beyond
        (for a diagonal ``Re``; docs/robust-estimation.md), so one gross
        outlier pulls the estimate with a bounded force. Default None: least
        squares. A few noise standard deviations is a good choice.
    disturbance : {"none", "worst_case"}
        Treatment of the future disturbances (docs/worst-case.md).
    Qwc : float or array_like, optional
        Weight of the maximised future disturbances (``"worst_case"`` only).
    arrival : {"fixed", "ekf", "adaptive"}
        Arrival-cost update (docs/arrival-cost.md).
    nominal_bounds : (lower, upper), optional
        Box the nominal rollout (the linearisation point) is held in; it
        constrains nothing in the QP. Default: ``x_bounds``, else +-1e6. Give
        one for an unstable model without state bounds, whose rollout over a
        long horizon would otherwise reach absurd linearisation points. A
        QP solution with a state more than this box's width outside it is
        treated as a failed QP (docs/reliability.md).
    x_scale, u_scale : float or array_like (nx,) / (nu,), optional
        Typical magnitudes of the states and inputs: the QP is solved in the
        variables ``x / x_scale`` and ``u / u_scale`` (for ``x_{k-Ne}``, the
        ``w`` and the ``u`` of ``z``). Default 1. DAQP (the default solver)
        equilibrates every QP itself (Jacobi scaling), which a diagonal
        change of variables cannot change; the scales matter for OSQP, whose
        tolerances are absolute — give them in the units of a badly scaled
        plant (e.g. a reactor temperature in K beside a concentration).
    theta_prior : array_like (n_theta,), optional
        Prior of the estimated parameters (a model with ``n_theta > 0``:
        required). It must lie inside ``theta_bounds``.
    P0_theta : float or array_like, optional
        Arrival covariance of ``theta`` (PD; required with ``n_theta > 0``):
        the arrival cost is ``||[x; theta] - [xbar; thetabar]||^2`` weighted by
        the inverse of ``blockdiag(P0, P0_theta)``, and the ``"ekf"`` /
        ``"adaptive"`` arrival updates cover ``theta`` too.
    Q_theta : float or array_like, optional
        Weight (PD) of the random walk ``theta_{k+1} = theta_k + w_theta`` in
        the estimation window. Default None: ``theta`` is constant (the rows
        of ``w_theta`` are held at zero).
    theta_bounds : (lower, upper), optional
        Box on the estimated parameters (both windows).
    offset_free : {None, "input", "output"}, optional
        Offset-free tracking: a constant disturbance ``d`` estimated as a
        random walk, on the inputs (the model sees ``u + d``, ``nu`` values)
        or on the outputs (``y = h(x) + d``, ``ny`` values), and the cost's
        references moved to the steady-state target of ``d_hat``
        (:mod:`rtmhempc.augment`, docs/tracking.md). Default None.
    P0_d, Q_d : float or array_like, optional
        Arrival covariance (PD, default 1) and random-walk weight (PD,
        default 1e3) of ``d`` (``offset_free`` only). A smaller ``P0_d`` and
        a larger ``Q_d`` make ``d_hat`` slower; the simultaneous scheme with
        ``offset_free="output"`` needs a slow one (docs/tracking.md).

    G : array_like (nx, nw), optional
        Process-noise channels: the model is ``x+ = F(x, u) + G w`` with ``nw``
        noise components (``Qe``, ``w_bounds`` and ``Qwc`` are then of size
        ``nw``). Default None: the identity (noise on every state, nw = nx).
    u_blocks : sequence of int, optional
        Input blocking: positive lengths summing to ``Nc``; the planned input
        is held within a block, so the QP has one input per block (input
        bounds once per block, ``du_bounds`` and ``Rd`` between blocks).
        Default None: every sample its own block. ``plan`` still holds ``Nc``
        inputs.

    Notes
    -----
    With ``n_theta > 0`` or ``offset_free``, :attr:`core` is the problem of
    the augmented state ``[x; theta; d]`` that the controllers, the NLP and
    the generated C solve (:mod:`rtmhempc.augment`); :attr:`augmentation`
    maps between the two. Otherwise ``core`` is the problem itself and
    ``augmentation`` None.
    """

    def __init__(self, model, Ne, Nc, phi, P0, Qe, Re, Qc=None, Rc=None, S=None,
                 x_bounds=None, u_bounds=None, du_bounds=None, w_bounds=None, v_bounds=None,
                 x_ref=None, u_ref=None, disturbance="none", Qwc=None, arrival="fixed",
                 terminal_bounds=None, arrival_options=None, nominal_bounds=None,
                 x_scale=None, u_scale=None, Rd=None, offset_free=None, theta_prior=None,
                 P0_theta=None, Q_theta=None, theta_bounds=None, P0_d=None, Q_d=None,
                 G=None, u_blocks=None, v_huber=None):
        if not isinstance(model, Model):
            raise TypeError(f"model must be an rtmhempc.Model, got {type(model).__name__}")
        self.model = model
        nx, nu, ny = model.nx, model.nu, model.ny
        self.Ne = _positive_int("Ne", Ne, minimum=0)
        self.Nc = _positive_int("Nc", Nc, minimum=0)
        Qc, Rc, S = self._control_weights(model, Qc, Rc, S)
        if isinstance(phi, bool) or not isinstance(phi, numbers.Real) or not np.isfinite(phi):
            raise TypeError(f"phi must be a real number in [0, 1], got {phi!r}")
        if not 0.0 <= phi <= 1.0:
            raise ValueError(f"phi must be in [0, 1], got {phi}")
        self.phi = float(phi)
        self.P0 = _weight("P0", P0, nx, definite=True)
        self.G = _channels(G, nx)
        self.nw = nx if self.G is None else self.G.shape[1]
        self.u_blocks = _blocks(u_blocks, self.Nc)
        self.Qe = _weight("Qe", Qe, self.nw)
        self.Re = _weight("Re", Re, ny)
        self.Qc = _weight("Qc", Qc, nx)
        self.Rc = _weight("Rc", Rc, nu)
        self.x_ref = _reference_point(x_ref, nx, self.Nc)
        if u_ref is not None:
            _no_trajectory("u_ref", u_ref, nu, self.Nc)
        self.u_ref = _vector("u_ref", u_ref, nu)
        self.Rd = None if Rd is None else _weight("Rd", Rd, nu)
        self.x_bounds = _bounds("x_bounds", x_bounds, nx)
        self.u_bounds = _bounds("u_bounds", u_bounds, nu)
        self.du_bounds = _bounds("du_bounds", du_bounds, nu)
        if self.du_bounds is not None and not self.du_bounds.contains(np.zeros(nu)):
            raise ValueError(f"du_bounds {self.du_bounds} exclude 0: the input could never be held "
                             "constant (every step would have to move it), so no plan is feasible "
                             "for long; a rate box must contain 0")
        self.w_bounds = _bounds("w_bounds", w_bounds, self.nw)
        self.v_bounds = _bounds("v_bounds", v_bounds, ny)
        self.v_huber = _huber("v_huber", v_huber, ny)
        self.terminal_bounds = _bounds("terminal_bounds", terminal_bounds, nx)
        self.nominal_bounds = _bounds("nominal_bounds", nominal_bounds, nx)
        self.x_scale = _scale("x_scale", x_scale, nx)
        self.u_scale = _scale("u_scale", u_scale, nu)
        for nm, b in (("x_ref", self.x_bounds), ("u_ref", self.u_bounds)):
            ref = self.x_ref if nm == "x_ref" else self.u_ref
            if b is not None and not b.contains(np.where(np.isnan(ref), b.lower, ref)):
                raise ValueError(f"{nm} lies outside its bounds {b}")
        self._augmentation_args(model, offset_free, theta_prior, P0_theta, Q_theta, theta_bounds,
                                P0_d, Q_d)
        if isinstance(S, str):
            if S != "dare":
                raise ValueError(f"S must be a weight or 'dare', got {S!r}")
            self.S = self._dare()
            self.S_source = "dare"
        else:
            self.S = _weight("S", S, nx)
            self.S_source = "given"
        if disturbance not in DISTURBANCE_MODES:
            raise ValueError(f"disturbance must be one of {DISTURBANCE_MODES}, got {disturbance!r}")
        self.disturbance = disturbance
        if disturbance == "none":
            if Qwc is not None:
                raise ValueError("Qwc is only used with disturbance='worst_case'")
            self.Qwc = None
        else:
            if Qwc is None:
                raise ValueError("disturbance='worst_case' needs Qwc, the weight of the "
                                 "maximised future disturbances")
            if self._core_model is not None:
                raise ValueError("disturbance='worst_case' is not supported with estimated "
                                 "parameters (n_theta > 0) or offset_free")
            self.Qwc = _weight("Qwc", Qwc, self.nw, definite=True)
            if self.v_huber is not None:
                raise ValueError("v_huber is not supported with disturbance='worst_case'")
            check_qwc(self)
        if arrival not in ARRIVAL_MODES:
            raise ValueError(f"arrival must be one of {ARRIVAL_MODES}, got {arrival!r}")
        if model.n_p and (arrival != "fixed" or disturbance != "none"):
            raise ValueError("a model with known parameters (n_p > 0) supports arrival='fixed' and "
                             "disturbance='none' only")
        self.arrival = arrival
        if arrival == "fixed":
            if arrival_options:
                raise ValueError("arrival_options is only used with arrival='ekf' or 'adaptive'")
            self.arrival_options = {}
        else:
            from .arrival import arrival_options as _arrival_options
            self.arrival_options = _arrival_options(self, arrival, arrival_options)
        self.P0_inv = np.linalg.inv(self.P0)
        self._build_core()
        self._freeze()

    def _control_weights(self, model, Qc, Rc, S):
        """``(Qc, Rc, S)``: required with a control window; zero by default without one
        (``Nc = 0``, an estimation problem)."""
        if self.Nc == 0:
            return (np.zeros((model.nx, model.nx)) if Qc is None else Qc,
                    np.zeros((model.nu, model.nu)) if Rc is None else Rc,
                    np.zeros((model.nx, model.nx)) if S is None else S)
        if model.nu == 0:
            raise ValueError(f"Nc = {self.Nc}: a control window needs an input, the model has "
                             "nu = 0; an estimation problem has Nc = 0 (rtmhempc.Estimator)")
        for name, v in (("Qc", Qc), ("Rc", Rc), ("S", S)):
            if v is None:
                raise ValueError(f"{name} is required with a control window (Nc = {self.Nc} > 0); "
                                 "only an estimation problem (Nc = 0) may omit the control weights")
        return Qc, Rc, S

    def _augmentation_args(self, model, offset_free, theta_prior, P0_theta, Q_theta, theta_bounds,
                           P0_d, Q_d):
        """Validate the arguments of the estimated parameters and the offset-free disturbance."""
        from .augment import OFFSET_FREE_MODES

        J = model.n_theta
        if J == 0:
            for name, v in (("theta_prior", theta_prior), ("P0_theta", P0_theta),
                            ("Q_theta", Q_theta), ("theta_bounds", theta_bounds)):
                if v is not None:
                    raise ValueError(f"{name} is only used with a model that has estimated "
                                     "parameters (Model(..., n_theta > 0))")
            self.theta_prior = np.zeros(0)
            self.P0_theta = self.Q_theta = None
            self.theta_bounds = None
        else:
            for name, v in (("theta_prior", theta_prior), ("P0_theta", P0_theta)):
                if v is None:
                    raise ValueError(f"{name} is required: the model has n_theta = {J} estimated "
                                     "parameters")
            self.theta_prior = _vector("theta_prior", theta_prior, J)
            self.P0_theta = _weight("P0_theta", P0_theta, J, definite=True)
            self.Q_theta = None if Q_theta is None else _weight("Q_theta", Q_theta, J, definite=True)
            self.theta_bounds = _bounds("theta_bounds", theta_bounds, J)
            if self.theta_bounds is not None and not self.theta_bounds.contains(self.theta_prior):
                raise ValueError(f"theta_prior {self.theta_prior.tolist()} lies outside "
                                 f"theta_bounds {self.theta_bounds}")
        if offset_free not in OFFSET_FREE_MODES:
            raise ValueError(f"offset_free must be one of {OFFSET_FREE_MODES}, got {offset_free!r}")
        self.offset_free = offset_free
        nd = {None: 0, "input": model.nu, "output": model.ny}[offset_free]
        if nd == 0:
            for name, v in (("P0_d", P0_d), ("Q_d", Q_d)):
                if v is not None:
                    raise ValueError(f"{name} is only used with offset_free='input' or 'output'")
            self.P0_d = self.Q_d = None
        else:
            self.P0_d = _weight("P0_d", 1.0 if P0_d is None else P0_d, nd, definite=True)
            self.Q_d = _weight("Q_d", 1e3 if Q_d is None else Q_d, nd, definite=True)
        self.n_d = nd
        self._core_model = model.augmented(nd, offset_free or "input") if (J or nd) else None

    def _build_core(self):
        """``self.core``: the problem of the augmented state (``self`` when nothing is added)."""
        from scipy.linalg import block_diag

        from .augment import Augmentation, target_maps

        self.augmentation = None
        self.core = self
        if self._core_model is None:
            return
        m = self.model
        nx, J, nd = m.nx, m.n_theta, self.n_d
        na = J + nd
        inf = np.full(na, np.inf)
        zero = np.zeros((na, na))

        def box(b, extra_lo, extra_up, n=nx):
            lo = np.full(n, -np.inf) if b is None else b.lower
            up = np.full(n, np.inf) if b is None else b.upper
            return (np.concatenate([lo, extra_lo]), np.concatenate([up, extra_up]))

        th_lo = self.theta_bounds.lower if self.theta_bounds is not None else np.full(J, -np.inf)
        th_up = self.theta_bounds.upper if self.theta_bounds is not None else np.full(J, np.inf)
        aug_lo = np.concatenate([th_lo, np.full(nd, -np.inf)])
        aug_up = np.concatenate([th_up, np.full(nd, np.inf)])
        parts_P0 = [self.P0] + ([self.P0_theta] if J else []) + ([self.P0_d] if nd else [])
        if J and self.Q_theta is None:
            # theta constant: its w rows are held at zero by the W box; the weight only keeps
            # the Hessian definite and gives the ekf/adaptive updates a tiny process covariance
            Qth = 1e4 * np.linalg.inv(self.P0_theta)
            w_lo_th, w_up_th = np.zeros(J), np.zeros(J)
        else:
            Qth = self.Q_theta if J else np.zeros((0, 0))
            w_lo_th, w_up_th = np.full(J, -np.inf), np.full(J, np.inf)
        parts_Qe = [self.Qe] + ([Qth] if J else []) + ([self.Q_d] if nd else [])
        w_b = None
        if self.w_bounds is not None or np.isfinite(w_lo_th).any():
            w_b = box(self.w_bounds, np.concatenate([w_lo_th, -np.full(nd, np.inf)]),
                      np.concatenate([w_up_th, np.full(nd, np.inf)]), n=self.nw)
        core = Problem(
            self._core_model, self.Ne, self.Nc, self.phi, block_diag(*parts_P0),
            block_diag(*parts_Qe), self.Re, block_diag(self.Qc, zero), self.Rc,
            block_diag(self.S, zero),
            x_bounds=box(self.x_bounds, aug_lo, aug_up), u_bounds=self.u_bounds,
            du_bounds=self.du_bounds, w_bounds=w_b, v_bounds=self.v_bounds,
            x_ref=np.concatenate([self.x_ref, np.full(na, np.nan)]), u_ref=self.u_ref,
            disturbance="none", arrival=self.arrival,
            terminal_bounds=None if self.terminal_bounds is None else box(self.terminal_bounds, -inf, inf),
            arrival_options=self.arrival_options or None,
            nominal_bounds=None if self.nominal_bounds is None else box(self.nominal_bounds,
                                                                        aug_lo, aug_up),
            x_scale=np.concatenate([self.x_scale, np.ones(na)]), u_scale=self.u_scale, Rd=self.Rd,
            G=None if self.G is None else block_diag(self.G, np.eye(na)), u_blocks=self.u_blocks,
            v_huber=self.v_huber)
        object.__setattr__(core, "augmentation_theta_prior", self.theta_prior)  # core is frozen:
        Tx, Tu = target_maps(core, nx, m.nu, J, self.offset_free)              # completed here
        aug = Augmentation(nx, J, nd, self.offset_free, self.theta_prior, Tx, Tu)
        object.__setattr__(core, "augmentation", aug)
        self.augmentation = aug
        self.core = core

    @property
    def x_ref_point(self):
        """``x_ref`` with its unweighted (NaN) entries at zero: the linearisation point."""
        return np.where(np.isnan(self.x_ref), 0.0, self.x_ref)

    def state_box(self):
        """``(lo, hi)`` that nominal rollouts are held in: ``nominal_bounds``, else the
        state bounds, else +-1e6.

        A linearisation point of an unstable model must stay finite; inside
        the state bounds holding changes nothing.
        """
        xb, big = self.nominal_bounds or self.x_bounds, np.full(self.model.nx, 1e6)
        if xb is None:
            return -big, big
        return np.maximum(xb.lower, -big), np.minimum(xb.upper, big)

    def _dare(self):
        import control

        m, nx = self.model, self.model.nx
        if self._core_model is not None:       # the physical block at theta_prior, d = 0
            m = self._core_model
            xa = np.concatenate([self.x_ref_point, self.theta_prior, np.zeros(self.n_d)])
        else:
            xa = self.x_ref_point
        A = np.asarray(m.Fp_x(xa, self.u_ref, m.p_zero()))[:nx, :nx]   # at p = 0
        B = np.asarray(m.Fp_u(xa, self.u_ref, m.p_zero()))[:nx]
        try:
            S, _, _ = control.dare(A, B, self.Qc, self.Rc)
        except Exception as exc:
            raise ValueError(f"S='dare': the Riccati equation at (x_ref, u_ref) has no stabilising "
                             f"solution ({exc})") from exc
        return 0.5 * (np.asarray(S) + np.asarray(S).T)

    def fields(self):
        """``{argument: value}`` of every constructor argument, as validated (``Problem(**f)``
        rebuilds an equal problem); the names are :data:`PROBLEM_FIELDS`."""
        own = vars(self)
        return {n: _FIELD_VALUE[n](self) if n in _FIELD_VALUE else own[n] for n in PROBLEM_FIELDS}

    def replace(self, **changes):
        """A copy of the problem with some arguments changed (validated again)."""
        unknown = sorted(set(changes) - set(PROBLEM_FIELDS))
        if unknown:
            raise TypeError(f"replace() got unknown arguments {unknown}; a Problem takes "
                            f"{list(PROBLEM_FIELDS)}")
        return Problem(**{**self.fields(), **changes})

    def __setattr__(self, name, value):
        if self.__dict__.get("_frozen"):
            raise AttributeError(f"Problem is immutable: use problem.replace({name}=...)")
        object.__setattr__(self, name, value)

    def _freeze(self):
        object.__setattr__(self, "_frozen", True)

    def __repr__(self):
        m = self.model
        extra = (f", n_theta={m.n_theta}" if m.n_theta else "") + \
            (f", offset_free={self.offset_free!r}" if self.offset_free else "")
        return (f"Problem({m.name}, Ne={self.Ne}, Nc={self.Nc}, phi={self.phi}, "
                f"disturbance={self.disturbance!r}, arrival={self.arrival!r}{extra})")


#: the constructor's arguments, in order (what :meth:`Problem.replace` and :meth:`Problem.fields`
#: carry over)
PROBLEM_FIELDS = tuple(inspect.signature(Problem.__init__).parameters)[1:]
#: fields whose stored value differs from the argument that reproduces it
_FIELD_VALUE = {"arrival_options": lambda p: p.arrival_options or None,
                "theta_prior": lambda p: p.theta_prior if p.model.n_theta else None}
