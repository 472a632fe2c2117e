"""Checks a controller makes once, at construction, on the model at its starting point.

A controller built on a model it cannot linearise, or on an RK4 discretisation that is
unstable where the continuous model is stable, used to be accepted and then fail in the
loop (a bare solver exception, or a silent divergence). These checks refuse it with a
``ValueError`` that says what is wrong and where, and for an unstable RK4 step which
``substeps`` make it stable; and the block-wise definiteness test of a Problem's weights.
"""
from __future__ import annotations

import numpy as np

__all__ = ["rk4_gain", "stable_substeps", "check_start", "describe_nonfinite", "check_definite_blocks",
           "DEFINITE_RTOL"]

#: largest number of RK4 sub-steps suggested (beyond it Ts is the problem)
MAX_SUBSTEPS = 10**6


def rk4_gain(z):
    """``|R(z)|`` of one classical RK4 step, ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``."""
    z = np.asarray(z, complex)
    return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


def stable_substeps(eigs, Ts):
    """Smallest ``substeps`` whose RK4 step is stable (``|R| <= 1``) for the eigenvalues ``eigs``
    with negative real part; None above :data:`MAX_SUBSTEPS`."""
    lam = np.asarray(eigs, complex)
    lam = lam[lam.real < 0]
    if not len(lam):
        return 1
    n = max(1, int(np.ceil(np.max(np.abs(lam)) * Ts / 2.785)))   # real-axis stability limit
    while n <= MAX_SUBSTEPS:
        if np.all(rk4_gain(lam * Ts / n) <= 1 + 1e-12):
            return n
        n = int(np.ceil(n * 1.1)) if n > 10 else n + 1
    return None


def describe_nonfinite(qp):
    """Which parts of a condensed QP are not finite, as a short phrase."""
    parts = []
    for name, v in (("the nominal rollout", qp.m), ("the Jacobians dF/dx", qp.Aj),
                    ("the Hessian H", qp.H), ("the gradient g", qp.g), ("the constraint matrix A", qp.A)):
        if v is not None and not np.all(np.isfinite(np.asarray(v, float))):
            parts.append(name)
    if np.isnan(qp.l).any() or np.isnan(qp.u).any():
        parts.append("the constraint bounds")
    return ", ".join(parts) or "the constraint bounds (a lower bound above an upper one)"


def check_start(model, x, u):
    """Refuse a model that cannot start at ``(x, u)``: F or its Jacobians not finite there, or
    (continuous models) an RK4 step that is unstable where ``df/dx`` is stable.

    Raises
    ------
    ValueError
        Naming the non-finite quantity, or the RK4 gain and the ``substeps`` that fix it.
    """
    x = np.asarray(x, float)
    u = np.asarray(u, float)
    with np.errstate(all="ignore"):
        p0 = model.p_zero()                 # known parameters: checked at p = 0
        F = np.asarray(model.Fp(x, u, p0), float).ravel()
        A = np.asarray(model.Fp_x(x, u, p0), float)
        B = np.asarray(model.Fp_u(x, u, p0), float)
        C = np.asarray(model.hpu_x(x, u, p0), float)
        y = np.asarray(model.hpu(x, u, p0), float).ravel()
    where = f"at x_prior={x.tolist()}, u={u.tolist()}"
    for name, v in (("F(x, u)", F), ("dF/dx", A), ("dF/du", B), ("h(x)", y), ("dh/dx", C)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"the model's {name} is not finite {where} (Ts={model.Ts}); the first "
                             "QP would be non-finite. Start from a prior where f and h are "
                             "differentiable (e.g. away from sqrt(0), a division by zero), or "
                             "check Ts")
    if not model.continuous:
        return
    pa = [p0] if model.n_p else []
    Jc = np.asarray(model.f_x(x, u, *pa), float) if hasattr(model, "f_x") else None
    if Jc is None or not np.all(np.isfinite(Jc)):
        return
    lam = np.linalg.eigvals(Jc)
    h = model.Ts / model.substeps
    gains = rk4_gain(lam[lam.real < 0] * h)
    if len(gains) and gains.max() > 1 + 1e-9:
        n = stable_substeps(lam, model.Ts)
        fix = (f"use substeps={n} or more (Model(..., substeps={n}))" if n is not None else
               f"Ts={model.Ts} is too large for this model (more than {MAX_SUBSTEPS} substeps)")
        raise ValueError(f"the RK4 discretisation is unstable {where}: df/dx has stable "
                         f"eigenvalues down to {lam.real.min():.4g} 1/s but one RK4 step of "
                         f"{h:.4g} s amplifies them by {gains.max():.4g}; {fix}")


#: an eigenvalue of a block of a definite weight at most this times the block's largest one
#: counts as zero (numerically singular)
DEFINITE_RTOL = 1e-12


def check_definite_blocks(name, M, why=""):
    """Refuse ``M`` unless positive definite, block by block: the decoupled blocks of a
    block-diagonal weight (a diagonal one: each entry) are judged each against its own
    largest eigenvalue, so ``blockdiag(1e5, 1e-8)`` is definite; the message says whether
    an eigenvalue is not positive or only negligible next to its block's largest (``why``:
    appended to the message)."""
    from scipy.sparse.csgraph import connected_components

    n_blocks, label = connected_components(M != 0, directed=False)
    for b in range(n_blocks):
        idx = np.flatnonzero(label == b)
        eig = np.linalg.eigvalsh(M[np.ix_(idx, idx)])
        tail = f" ({why})" if why else ""
        if eig.min() <= 0:
            raise ValueError(f"{name} must be positive definite{tail}: smallest eigenvalue "
                             f"{eig.min():.3g} (entries {idx.tolist()})")
        if eig.min() <= DEFINITE_RTOL * eig.max():
            raise ValueError(f"{name} must be positive definite{tail}: it is numerically "
                             f"singular, smallest eigenvalue {eig.min():.3g} against its largest "
                             f"{eig.max():.3g} (ratio below {DEFINITE_RTOL:g}, entries "
                             f"{idx.tolist()}); make the block better conditioned")
