"""Run-time references of the control window: ``x_ref`` and ``u_ref`` trajectories.

A reference is held as a trajectory over the control window, relative to
the current sample: ``x_ref`` ``(Nc + 1, nx)`` for the nodes ``k..k+Nc``
(the last row is the terminal reference, weighted by ``S``) and ``u_ref``
``(Nc, nu)`` for the inputs ``k..k+Nc-1``. A set point ``(nx,)`` / ``(nu,)``
fills every row. A reference holds until it is replaced (it is not shifted
from one sample to the next: pass a new trajectory every sample to follow a
moving schedule).

NaN in ``x_ref`` means "this state is not weighted" at that node: its
column of ``Qc`` (``S`` at the terminal node) is dropped from the residual,
``||D (x - x_ref)||^2_Qc`` with ``D`` zeroing the NaN components. ``u_ref``
must be finite. Finite entries must lie inside ``x_bounds`` / ``u_bounds``.
"""
from __future__ import annotations

import re

import numpy as np

__all__ = ["Reference", "load_schedule", "REFERENCE_LIMIT"]

#: largest magnitude of a reference entry: the QP's infinity (``condense.INF``, "no bound"),
#: which the generated code also refuses beyond
REFERENCE_LIMIT = 1e30


def _trajectory(name, value, rows, n, allow_nan):
    """A set point (n,) or a trajectory (rows, n) as a (rows, n) float array."""
    try:
        if np.iscomplexobj(value):
            raise TypeError(f"{name} must be real, got complex values")
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        if "complex" in str(exc):
            raise
        kind = ValueError if "inhomogeneous" in str(exc) or "sequence" in str(exc) else TypeError
        if kind is TypeError:
            raise TypeError(f"{name} must be a numeric array of shape ({n},) or ({rows}, {n})") \
                from None
        raise ValueError(f"{name} is ragged (rows of different lengths): expected an array of "
                         f"shape ({n},) or ({rows}, {n})") from None
    if a.ndim == 0 and n == 1:
        a = a.reshape(1)
    if a.shape == (n,):
        a = np.tile(a, (rows, 1))
    elif a.shape != (rows, n):
        raise ValueError(f"{name} has shape {a.shape}, expected ({n},) or ({rows}, {n})")
    bad = np.isinf(a) if allow_nan else ~np.isfinite(a)
    if bad.any():
        what = "finite or NaN (NaN: state not weighted)" if allow_nan else "finite"
        raise ValueError(f"{name} must be {what}; entry {tuple(int(i) for i in np.argwhere(bad)[0])} "
                         f"is {a[bad][0]}")
    with np.errstate(invalid="ignore"):
        huge = np.abs(a) > REFERENCE_LIMIT
    if huge.any():
        raise ValueError(f"{name}: entry {tuple(int(i) for i in np.argwhere(huge)[0])} is "
                         f"{a[huge][0]:g}, beyond {REFERENCE_LIMIT:g} (the QP's infinity: no "
                         "reference that large is meaningful)")
    return a


def _inside(name, a, bounds):
    """Raise ValueError naming ``name`` when a finite entry of ``a`` lies outside ``bounds``."""
    if bounds is None:
        return
    with np.errstate(invalid="ignore"):
        out = np.isfinite(a) & ((a < bounds.lower) | (a > bounds.upper))
    if out.any():
        i, c = (int(v) for v in np.argwhere(out)[0])
        raise ValueError(f"{name}[{i}, {c}] = {a[i, c]} lies outside its bounds "
                         f"[{bounds.lower[c]}, {bounds.upper[c]}]")


class Reference:
    """The references of a controller (validated; immutable: ``updated`` returns a new one).

    Parameters
    ----------
    problem : Problem
        Gives the sizes, the bounds and the initial set point
        (``problem.x_ref``, ``problem.u_ref``).

    Attributes
    ----------
    x : ndarray (Nc + 1, nx)
        State reference of the nodes ``k..k+Nc`` (NaN: not weighted).
    u : ndarray (Nc, nu)
        Input reference of ``k..k+Nc-1``.
    """

    def __init__(self, problem, x=None, u=None):
        self.problem = problem
        Nc, nx, nu = problem.Nc, problem.model.nx, problem.model.nu
        self.x = np.tile(problem.x_ref, (Nc + 1, 1)) if x is None else x
        self.u = np.tile(problem.u_ref, (Nc, 1)) if u is None else u
        self.x.setflags(write=False)
        self.u.setflags(write=False)
        self.shape_x, self.shape_u = (Nc + 1, nx), (Nc, nu)

    def updated(self, x_ref=None, u_ref=None):
        """A new Reference with ``x_ref`` and/or ``u_ref`` replaced (None: kept).

        Raises ``TypeError``/``ValueError`` naming the argument; ``self`` is
        never changed.
        """
        p = self.problem
        x, u = self.x, self.u
        if x_ref is not None:
            x = _trajectory("x_ref", x_ref, *self.shape_x, allow_nan=True)
            _inside("x_ref", x, p.x_bounds)
        if u_ref is not None:
            u = _trajectory("u_ref", u_ref, *self.shape_u, allow_nan=False)
            _inside("u_ref", u, p.u_bounds)
        if x is self.x and u is self.u:
            return self
        return Reference(p, x.copy() if x is not self.x else x, u.copy() if u is not self.u else u)

    @property
    def weighted(self):
        """``(Nc + 1, nx)`` bool: the weighted entries of ``x`` (not NaN)."""
        return np.isfinite(self.x)

    @property
    def x_filled(self):
        """``x`` with the unweighted (NaN) entries set to zero."""
        return np.where(np.isfinite(self.x), self.x, 0.0)


def load_schedule(path, problem):
    """A reference schedule from a JSON file, checked against ``problem``.

    The file maps sample indices to ``step()`` references, each holding until
    the next entry: ``{"0": {"x_ref": [0, 0.5], "u_ref": [1.0]}, "100": ...}``;
    ``null`` in ``x_ref`` is NaN (that state not weighted). Returns
    ``{k: {"x_ref": ..., "u_ref": ...}}`` for :func:`rtmhempc.closed_loop`;
    a malformed file raises ``ValueError`` naming the sample and argument.
    """
    import json

    try:
        with open(path) as fh:
            raw = json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"reference schedule {path}: {exc}") from None
    if not isinstance(raw, dict):
        raise ValueError(f"reference schedule {path}: expected an object of sample -> references")
    out, ref = {}, Reference(problem)
    bad = [key for key in raw if not _SAMPLE.match(str(key))]
    if bad:
        raise ValueError(f"reference schedule {path}: sample {bad[0]!r} is not an integer sample "
                         "index (>= 0, in digits: no sign, fraction or leading zeros)")
    for key in sorted(raw, key=int):
        k = int(key)
        entry = raw[key]
        if not isinstance(entry, dict) or not entry or set(entry) - {"x_ref", "u_ref"}:
            raise ValueError(f"reference schedule {path}, sample {k}: expected an object with "
                             f"x_ref and/or u_ref, got {entry!r}")
        kw = {}
        for name, val in entry.items():
            kw[name] = _json_array(val, f"reference schedule {path}, sample {k}, {name}")
        try:
            ref = ref.updated(**kw)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"reference schedule {path}, sample {k}: {exc}") from None
        out[k] = kw
    return out


_SAMPLE = re.compile(r"^(0|[1-9][0-9]*)$")


def _json_array(val, where):
    """A JSON number list (``null``: NaN) as a float array; ValueError saying ``where``."""
    try:
        a = np.array(val, dtype=object)
        return np.where(a == None, np.nan, a).astype(float)  # noqa: E711 (JSON null)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected numbers (null: not weighted) in a list or a list "
                         f"of equal-length rows, got {val!r}") from None
