"""The user's own problem for the command line: ``--problem FILE.py:FUNC``.

``FUNC()`` (no arguments) returns a :class:`~rtmhempc.Problem`, or a tuple
``(problem, x0, x_prior)`` (the true initial state and the estimator's prior;
either may be None). The file is imported as a module of its own, with its
directory first on ``sys.path`` while it runs (so it may import its neighbours).
"""
from __future__ import annotations

import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .problem import Problem

__all__ = ["ProblemSpec", "load_problem", "state_vector"]


@dataclass
class ProblemSpec:
    """What ``FUNC`` gave: the problem and, when it said, ``x0`` and ``x_prior`` (else None)."""

    problem: Problem
    x0: np.ndarray = None
    x_prior: np.ndarray = None
    source: str = ""


def state_vector(name, value, nx):
    """``value`` as a finite ``(nx,)`` array (None stays None); ValueError naming ``name``."""
    if value is None:
        return None
    a = np.asarray(value, float).ravel()
    if a.shape != (nx,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be {nx} finite numbers (nx = {nx}), got {value!r}")
    return a


def load_problem(spec):
    """Import ``FILE.py`` and call ``FUNC`` of ``spec = "FILE.py:FUNC"``.

    Parameters
    ----------
    spec : str
        ``path/to/file.py:function``.

    Returns
    -------
    ProblemSpec

    Raises
    ------
    ValueError
        Malformed spec, missing file or function.
    TypeError
        ``FUNC`` returned something other than a Problem or ``(problem, x0, x_prior)``.
    """
    if not isinstance(spec, str) or ":" not in spec:
        raise ValueError(f"--problem must be FILE.py:FUNC, got {spec!r}")
    fname, func = spec.rsplit(":", 1)
    path = Path(fname)
    if path.suffix != ".py" or not func.isidentifier():
        raise ValueError(f"--problem must be FILE.py:FUNC (a Python file and a function name), "
                         f"got {spec!r}")
    if not path.is_file():
        raise ValueError(f"--problem: file {fname!r} does not exist")
    name = f"rtmhempc_user_{abs(hash(str(path.resolve())))}"
    mod_spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(mod_spec)
    sys.path.insert(0, str(path.resolve().parent))
    try:
        mod_spec.loader.exec_module(mod)
    finally:
        sys.path.pop(0)
    fn = getattr(mod, func, None)
    if not callable(fn):
        raise ValueError(f"--problem: {fname!r} has no function {func!r}")
    out = fn()
    x0 = x_prior = None
    if isinstance(out, tuple):
        if len(out) != 3:
            raise TypeError(f"--problem: {func}() must return a Problem or (problem, x0, x_prior), "
                            f"got a tuple of {len(out)}")
        out, x0, x_prior = out
    if not isinstance(out, Problem):
        raise TypeError(f"--problem: {func}() must return an rtmhempc.Problem or "
                        f"(problem, x0, x_prior), got {type(out).__name__}")
    nx = out.model.nx
    return ProblemSpec(out, state_vector(f"{func}()'s x0", x0, nx),
                       state_vector(f"{func}()'s x_prior", x_prior, nx), spec)
