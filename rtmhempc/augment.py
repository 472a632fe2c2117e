"""Estimated parameters and offset-free disturbances as extra states.

A problem whose model has estimated parameters ``theta`` (``Model(n_theta=J)``)
or that asks for offset-free tracking (``Problem(offset_free="input" |
"output")``) is solved as the problem of an augmented state

    x_a = [x; theta; d],    theta_{k+1} = theta_k + w_theta,    d_{k+1} = d_k + w_d

(:meth:`rtmhempc.Model.augmented`): the MHE part estimates ``theta`` and ``d``
with the other states, the arrival cost covers them (``P0_theta``, ``P0_d``),
their random-walk weights are ``Q_theta`` and ``Q_d`` (``Q_theta=None``: the
rows of ``w_theta`` are held at zero, ``theta`` is constant), the control part
gives them no weight (``Qc``, ``S`` zero, ``x_ref`` NaN) and the future
disturbances on them are zero. Every controller, the NLP and the generated C
solve that problem (``Problem.core``); :class:`Augmentation` maps between the
user's quantities (``nx`` states) and the augmented ones.

Offset-free tracking moves the cost's references to the steady-state target of
the estimated disturbance ``d_hat``::

    x_s = x_ref + Tx d_hat,    u_s = u_ref + Tu d_hat

``"input"``: ``Tx = 0``, ``Tu = -I`` (the model sees ``u + d``, so the input
that gives the plant the steady input ``u_ref`` is ``u_ref - d_hat``).
``"output"``: ``[Tx; Tu]`` is the least-norm solution of the linearised
steady-state equations at ``(x_ref, u_ref)``, ``(A - I) dx + B du = 0``,
``C dx + D du = -d_hat`` (``D = dh/du`` for a model with feed-through, else 0): the target at which the model's output plus ``d_hat`` equals
the output of the reference.
"""
from __future__ import annotations

import numpy as np

__all__ = ["Augmentation", "OFFSET_FREE_MODES"]

#: accepted values of ``Problem(offset_free=...)``
OFFSET_FREE_MODES = (None, "input", "output")


class Augmentation:
    """Sizes and maps of an augmented problem (``Problem.augmentation``).

    Parameters
    ----------
    nx, n_theta, n_d : int
        Physical states, estimated parameters, disturbance states.
    offset_free : {None, "input", "output"}
    theta_prior : ndarray (n_theta,)
    Tx, Tu : ndarray (nx, n_d), (nu, n_d)
        Steady-state target maps (zero when ``offset_free`` is None).
    """

    def __init__(self, nx, n_theta, n_d, offset_free, theta_prior, Tx, Tu):
        self.nx, self.n_theta, self.n_d = nx, n_theta, n_d
        self.offset_free = offset_free
        self.theta_prior = np.asarray(theta_prior, float)
        self.Tx, self.Tu = np.asarray(Tx, float), np.asarray(Tu, float)
        self.nxa = nx + n_theta + n_d

    def prior(self, x_prior):
        """``[x_prior; theta_prior; 0]`` from a prior of ``nx`` values (one of ``nx_a`` is kept)."""
        try:
            v = np.asarray(x_prior, float).reshape(-1)
        except (TypeError, ValueError):
            raise TypeError(f"x_prior must be numeric with {self.nx} entries") from None
        if v.shape[0] == self.nxa:
            return v.copy()
        if v.shape[0] != self.nx:
            raise ValueError(f"x_prior has {v.shape[0]} entries, expected {self.nx} (the states; "
                             f"or {self.nxa} with theta and d)")
        return np.concatenate([v, self.theta_prior, np.zeros(self.n_d)])   # finite: checked later

    def theta(self, xa):
        """The ``theta`` part of an augmented state."""
        return np.asarray(xa, float)[self.nx:self.nx + self.n_theta].copy()

    def d(self, xa):
        """The disturbance part of an augmented state."""
        return np.asarray(xa, float)[self.nx + self.n_theta:].copy()

    def pad_x_ref(self, x_ref, rows):
        """A user ``x_ref`` ((nx,) or (rows, nx), validated) with NaN on the augmented states."""
        from .reference import _trajectory

        x = _trajectory("x_ref", x_ref, rows, self.nx, allow_nan=True)
        return np.hstack([x, np.full((rows, self.nxa - self.nx), np.nan)])

    def target(self, ref, xa_hat):
        """``ref`` (a core :class:`~rtmhempc.reference.Reference`) moved to the steady-state
        target of the estimated disturbance in ``xa_hat``; ``ref`` itself without one."""
        if not self.n_d:
            return ref
        from .reference import Reference

        d = self.d(xa_hat)
        x = ref.x.copy()
        x[:, :self.nx] += self.Tx @ d          # NaN (unweighted) entries stay NaN
        u = ref.u + self.Tu @ d
        return Reference(ref.problem, x, u)


def target_maps(core, nx, nu, n_theta, mode):
    """``(Tx, Tu)`` of ``mode`` for the augmented problem ``core`` (see the module text)."""
    if mode is None:
        return np.zeros((nx, 0)), np.zeros((nu, 0))
    if mode == "input":
        return np.zeros((nx, nu)), -np.eye(nu)
    m = core.model
    xa = core.x_ref_point.copy()                   # theta at its prior, d = 0
    xa[nx:nx + n_theta] = core.augmentation_theta_prior
    A = np.asarray(m.Fp_x(xa, core.u_ref, m.p_zero()))[:nx, :nx]
    B = np.asarray(m.Fp_u(xa, core.u_ref, m.p_zero()))[:nx]
    # at the target the input is constant, so a feed-through output sees u_s: D = dh/du
    C = np.asarray(m.hpu_x(xa, core.u_ref, m.p_zero()))[:, :nx]
    D = np.asarray(m.hpu_u(xa, core.u_ref, m.p_zero()))
    M = np.block([[A - np.eye(nx), B], [C, D]])
    ny = C.shape[0]
    rhs = np.vstack([np.zeros((nx, ny)), -np.eye(ny)])
    T = np.linalg.lstsq(M, rhs, rcond=None)[0]
    return T[:nx], T[nx:]
