"""Run-time data of a step besides ``y_k``: late measurements and bounds.

``step(..., y_late={d: y_{k-d}})`` hands over measurements that arrive ``d``
samples after their sample time (``1 <= d <= Ne``): each value fills the
missing (non-finite) entries of sample ``k - d`` in the estimation window;
entries already measured are kept, NaN entries of the late value stay missing.

``step(..., x_bounds=, u_bounds=, du_bounds=)`` replaces a box from this step
on (held until changed, like the references). The QP's constraint pattern is
fixed at construction (and in generated C at generation): a component that
had no bound (both sides infinite) cannot get one at run time; a component
with a bound may take any new values, infinite ones included
(docs/estimation.md).
"""
from __future__ import annotations

import numbers

import numpy as np

from .problem import _bounds

__all__ = ["check_late", "RuntimeBounds", "RUNTIME_BOUNDS"]

#: the boxes a step may change: ``step(..., <name>_bounds=)``
RUNTIME_BOUNDS = ("x", "u", "du")


def check_late(y_late, ny, Ne, k):
    """``y_late`` validated: a list of ``(d, y (ny,))`` (empty for None).

    Parameters
    ----------
    y_late : dict or None
        ``{d: y_{k-d}}``.
    ny, Ne : int
        Output count and estimation window.
    k : int
        Sample index of the step the late values come with.

    Raises
    ------
    TypeError, ValueError
        Naming ``y_late``: not a dict, a delay that is not an integer in
        ``1..Ne``, older than sample 0, or a value of the wrong shape.
    """
    if y_late is None:
        return []
    if not isinstance(y_late, dict):
        raise TypeError(f"y_late must be a dict {{d: y_(k-d)}}, got {type(y_late).__name__}")
    out = []
    for d, y in sorted(y_late.items(), key=lambda kv: int(kv[0]) if _is_int(kv[0]) else 0):
        if not _is_int(d):
            raise TypeError(f"y_late: a delay must be an integer, got {d!r}")
        d = int(d)
        if d < 1:
            raise ValueError(f"y_late: delay {d} must be >= 1 (d = 0 is this step's y)")
        if d > Ne:
            raise ValueError(f"y_late: a measurement {d} samples late is older than the "
                             f"estimation window (Ne = {Ne}): sample k-{d} has left it; "
                             "drop it, or use a longer window")
        if d > k:
            raise ValueError(f"y_late: delay {d} at sample k = {k} points before sample 0")
        if np.iscomplexobj(y):
            raise TypeError(f"y_late[{d}] must be real")
        try:
            a = np.asarray(y, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise TypeError(f"y_late[{d}] must be numeric with {ny} entries") from None
        if a.shape != (ny,):
            raise ValueError(f"y_late[{d}] has {a.size} entries, expected {ny}")
        out.append((d, a.copy()))
    return out


def _is_int(v):
    return isinstance(v, (numbers.Integral, np.integer)) and not isinstance(v, bool)


class RuntimeBounds:
    """The boxes a controller applies now, within the pattern fixed by its problem.

    Parameters
    ----------
    problem : Problem
        The problem solved (its ``core``); its boxes are the initial ones and
        fix which components have constraint rows.
    n_phys : int
        States the user sees (``x_bounds`` of an augmented problem pads the
        extra states with their current bounds).
    """

    def __init__(self, problem, n_phys):
        self.n = {"x": problem.model.nx, "u": problem.model.nu, "du": problem.model.nu}
        self.n_phys = n_phys
        self.current = {name: getattr(problem, f"{name}_bounds") for name in RUNTIME_BOUNDS}
        #: True where a component has constraint rows (a finite side at construction)
        self.rows = {name: (np.zeros(self.n[name], bool) if b is None else b.finite.copy())
                     for name, b in self.current.items()}

    def updated(self, **given):
        """The boxes after ``step(..., x_bounds=, u_bounds=, du_bounds=)`` (None: keep).

        Returns a dict of the changed boxes (``Bounds`` or None); ``self`` is not changed.
        ``ValueError`` names the argument: lower > upper, a finite bound on a component that
        has none in the problem (its constraint rows do not exist), a rate box without 0.
        """
        out = {}
        for name, value in given.items():
            if value is None:
                continue
            arg = f"{name}_bounds"
            n = self.n[name]
            if name == "x" and self.n_phys != n:
                value = self._pad_x(value)
            b = _bounds(arg, value, n)
            finite = np.zeros(n, bool) if b is None else b.finite
            extra = finite & ~self.rows[name]
            if extra.any():
                i = int(np.flatnonzero(extra)[0])
                raise ValueError(f"{arg}: component {i} has no bound in the problem, so its "
                                 "constraint rows do not exist (the pattern is fixed at "
                                 "construction, and in generated C at generation); give it a "
                                 "bound in the Problem (a wide one) to change it at run time")
            if name == "du" and b is not None and not b.contains(np.zeros(n)):
                raise ValueError(f"{arg} {b} exclude 0: a rate box must contain 0")
            out[name] = b
        return out

    def _pad_x(self, value):
        """A box of the physical states extended by the current bounds of the added ones."""
        b = _bounds("x_bounds", value, self.n_phys)
        cur, n = self.current["x"], self.n["x"]
        lo = np.full(n, -np.inf) if cur is None else cur.lower.copy()
        up = np.full(n, np.inf) if cur is None else cur.upper.copy()
        lo[:self.n_phys] = -np.inf if b is None else b.lower
        up[:self.n_phys] = np.inf if b is None else b.upper
        return (lo, up)
