"""Closed-loop simulation of a controller against a plant model.

The plant is the controller's discrete model unless another is given; the
process disturbance enters additively after each sample, scaled by ``Ts``
for continuous models (``x+ = F(x, u) + Ts w``: the paper's ``w`` is a rate
inside ``dx/dt``, held over the sample), and the output noise is added to
``h(x)``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ClosedLoop", "closed_loop", "uniform_noise", "reference_at"]

_MISSING = object()


def optional(controller, path, default=None):
    """The optional attribute ``path`` (dotted: ``"problem.Ne"``) of a loop's controller, or
    ``default`` where a name on the path is missing.

    The loops (:func:`closed_loop`, :func:`rtmhempc.realtime.run`) take any object with
    ``step``, ``x_hat``, ``model`` and ``last``: this package's controllers, a generated one
    (:class:`rtmhempc.codegen.binding.GeneratedController`) or a user's wrapper of either. What
    they read only when it is there: ``window.u_last`` or ``u_prev0`` (the input before the
    first step), ``x_ref``, ``problem`` (``x_ref``, ``Ne``, ``Nc``), ``augmentation``,
    ``estimates_only``, ``reset`` and ``last.iterations``.
    """
    obj = controller
    for name in path.split("."):
        obj = getattr(obj, name, _MISSING)
        if obj is _MISSING:
            return default
    return obj


@dataclass
class ClosedLoop:
    """Trajectories of one closed-loop run (arrays indexed by sample)."""

    t: np.ndarray
    x: np.ndarray        # (steps+1, nx) true states
    y: np.ndarray        # (steps, ny) measurements
    u: np.ndarray        # (steps, nu) applied inputs
    x_hat: np.ndarray    # (steps, nx) estimates x_{k|k}
    info: list = field(default_factory=list)
    x_ref: np.ndarray = None   # (steps, nx) state reference in force at sample k (NaN: unweighted)

    @property
    def mse(self):
        """Mean over samples and states of ``|x|^2`` (regulation to zero)."""
        return float(np.mean(self.x[1:] ** 2))

    @property
    def reference_error(self):
        """``x_k - x_ref`` per sample (steps, nx); NaN where a state is not weighted.

        The reference is the one in force at sample k (node k of the control
        window); zero when the run had none.
        """
        ref = np.zeros_like(self.x[:-1]) if self.x_ref is None else self.x_ref
        return self.x[:-1] - ref

    @property
    def tracking_mse(self):
        """Mean of ``|x_k - x_ref|^2`` over samples and weighted states."""
        return float(np.nanmean(self.reference_error ** 2))

    @property
    def estimation_mse(self):
        return float(np.mean((self.x[:-1] - self.x_hat) ** 2))

    @property
    def step_times(self):
        return np.array([i.step_time for i in self.info])


def uniform_noise(low, high):
    """A noise generator ``rng, shape -> U(low, high)``."""
    return lambda rng, n: rng.uniform(low, high, n)


def check_references(references):
    """Validate a reference schedule argument (``references`` of :func:`closed_loop`).

    None, a callable ``k -> dict``, or a mapping whose keys are sample indices (ints >= 0)
    and whose values are dicts with ``x_ref`` and/or ``u_ref``; anything else raises
    ``TypeError``/``ValueError`` naming ``references`` and the offending entry (the values
    themselves are checked by the controller's ``step()``).
    """
    from collections.abc import Mapping

    if references is None or callable(references):
        return
    if not isinstance(references, Mapping):
        raise TypeError(f"references must be a mapping {{k: {{'x_ref': ..., 'u_ref': ...}}}} of "
                        f"sample indices or a callable k -> dict, got {type(references).__name__}"
                        " (a list of references: key them by their sample, e.g. dict(enumerate(...)))")
    for k, kw in references.items():
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ValueError(f"references: key {k!r} is not a sample index (an int >= 0); "
                             "an entry at another key would never be applied")
        if not isinstance(kw, Mapping) or set(kw) - {"x_ref", "u_ref"}:
            raise ValueError(f"references[{k}]: expected a dict with x_ref and/or u_ref, "
                             f"got {kw!r}")


def reference_at(references, k):
    """``step()`` keyword arguments of sample ``k`` from a reference schedule.

    ``references`` is None, a mapping ``{k: {"x_ref": ..., "u_ref": ...}}``
    (a reference holds until the next entry) or a callable ``k -> dict``.
    """
    if references is None:
        return {}
    kw = references(k) if callable(references) else references.get(k)
    return dict(kw or {})


def _u_prev(controller, nu):
    """The input a controller assumes applied before its first step (zeros if it does not say)."""
    w = optional(controller, "window")
    u = optional(w, "u_last") if w is not None else optional(controller, "u_prev0")
    return np.zeros(nu) if u is None else np.asarray(u, float).reshape(nu)


def closed_loop(controller, x0, steps, w=None, v=None, seed=0, plant=None, progress=False,
                references=None, parameters=None, measured=True, preview=False, inputs=None):
    """Run ``steps`` samples of ``controller`` on ``plant`` from the true state ``x0``.

    Parameters
    ----------
    controller : object with ``step(y)``, ``x_hat`` and ``last``
        A controller, or an estimator (``estimates_only`` True: :class:`~rtmhempc.Estimator`,
        its generated twin): it is given ``u_applied`` and the plant runs with ``inputs``.
    x0 : array_like (nx,)
    steps : int
    w, v : callable ``(rng, n) -> ndarray``, optional
        Process (rate) and output noise generators; none by default.
    seed : int
        Seed of the noise generator.
    plant : Model, optional
        Plant model (default: the controller's model).
    progress : bool
        Show a progress bar.
    references : dict or callable, optional
        Reference schedule (see :func:`reference_at`): ``x_ref``/``u_ref``
        passed to ``controller.step`` at the samples it names.
    parameters : array_like (steps, n_p) or callable ``k -> p_k``, optional
        Known parameters of a model with ``n_p > 0``: the plant runs with them.
    measured : bool
        Give ``p_k`` to the controller (``step(..., p=p_k)``); False: the
        controller never sees them (its p stays zero).
    preview : bool
        Also give ``p_preview = p_{k..k+Nc-1}`` (the last value repeated past the run;
        array ``parameters`` only).
    inputs : array_like (steps, nu), optional
        The plant's inputs when ``controller`` is an estimator (default zero).
    """
    if plant is None and optional(controller, "augmentation") is not None:
        raise ValueError("plant: a controller that estimates parameters or a disturbance "
                         "(n_theta > 0 or offset_free) has no default plant; pass plant=Model(...), "
                         "the system it controls")
    check_references(references)
    model = plant if plant is not None else controller.model
    rng = np.random.default_rng(seed)
    nx, ny, nu = model.nx, model.ny, model.nu
    scale = model.Ts if model.continuous else 1.0
    X = np.zeros((steps + 1, nx)); X[0] = np.asarray(x0, float)
    Y = np.zeros((steps, ny)); U = np.zeros((steps, nu)); XH = np.zeros((steps, nx))
    info = []
    XR = np.zeros((steps, nx))
    n_p = model.n_p
    if parameters is None:
        p_at = lambda k: np.zeros(n_p)  # noqa: E731
    elif callable(parameters):
        p_at = lambda k: np.asarray(parameters(k), float).reshape(n_p)  # noqa: E731
    else:
        Pa = np.asarray(parameters, float).reshape(-1, n_p)
        if Pa.shape[0] < steps:
            raise ValueError(f"parameters has {Pa.shape[0]} rows, expected {steps} (one per sample)")
        p_at = lambda k: Pa[k]  # noqa: E731
    if preview and (parameters is None or callable(parameters)):
        raise ValueError("preview needs parameters as an array (steps, n_p)")
    it = range(steps)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc="closed loop", leave=False)
    for k in it:
        vk = v(rng, ny) if v is not None else np.zeros(ny)
        pk = p_at(k)
        # with feed-through the sensor sees the input held at t_k: u_{k-1} (u_prev at k = 0)
        Y[k] = model.output(X[k], U[k - 1] if k else _u_prev(controller, nu), pk) + vk
        kw = reference_at(references, k)
        if n_p and measured:
            kw["p"] = pk
            if preview:
                Nc = controller.problem.Nc
                kw["p_preview"] = Pa[np.minimum(np.arange(k, k + Nc), len(Pa) - 1)]
        if optional(controller, "estimates_only", False):
            controller.step(Y[k], None if k == 0 else U[k - 1], **kw)
            U[k] = 0.0 if inputs is None else np.asarray(inputs, float).reshape(steps, nu)[k]
        else:
            U[k] = controller.step(Y[k], **kw)
        XH[k] = controller.x_hat
        ref = optional(controller, "x_ref")
        XR[k] = ref[0] if ref is not None else 0.0
        info.append(controller.last)
        wk = w(rng, nx) if w is not None else np.zeros(nx)
        X[k + 1] = np.asarray(model.Fp(X[k], U[k], pk)).reshape(-1) + scale * wk
    return ClosedLoop(np.arange(steps + 1) * model.Ts, X, Y, U, XH, info, XR)
