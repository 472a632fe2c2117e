"""Side checks behind the reproduction report (``python -m rtmhempc.sims.checks``).

* ``phi_sensitivity``: example 2, one cell, the simultaneous controller with
  phi moved towards 1 (estimation-dominated) next to the independent one —
  whether the gap to the independent controller comes from the weighting.
* ``x0_sensitivity``: example 2 from ``x0 = 0`` (pure noise regulation) — the
  gap is not an artefact of the initial-state distribution.

Same engine, seeds and records as ``rtmhempc sim example2``.
"""
from __future__ import annotations

import json
import sys

import numpy as np

from . import example2
from .runner import run_seed, run_sweep

__all__ = ["phi_sensitivity", "x0_sensitivity", "main"]


def _tasks(eps, Ne, Nc, phis, runs, steps, seed=0, x0_zero=False):
    tasks = []
    for phi, method in phis:
        for i in range(runs):
            tasks.append(dict(example="example2", eps=float(eps), Ne=Ne, Nc=Nc, phi=float(phi),
                              method=method, run=i, seed=run_seed(seed, i), steps=steps,
                              x0_zero=x0_zero))
    return tasks


def _table(records):
    rows = {}
    for r in records:
        rows.setdefault((r["eps"], r["method"], r["phi"]), []).append(r)
    out = []
    for (e, m, phi), rs in sorted(rows.items()):
        out.append(dict(eps=e, method=m, phi=phi, runs=len(rs),
                        mse=float(np.mean([r["mse"] for r in rs])),
                        est_mse=float(np.median([r["est_mse"] for r in rs]))))
    return out


def phi_sensitivity(runs=10, steps=100, Ne=10, Nc=10, workers=None):
    phis = [(0.85, "simultaneous"), (0.95, "simultaneous"), (0.99, "simultaneous"),
            (0.999, "simultaneous"), (0.85, "independent")]
    tasks = [t for e in example2.EPS for t in _tasks(e, Ne, Nc, phis, runs, steps)]
    return _table(run_sweep(example2.run_task, tasks, workers=workers, desc="phi check"))


def x0_sensitivity(runs=10, steps=100, Ne=10, Nc=10, workers=None):
    phis = [(0.85, "simultaneous"), (0.85, "independent")]
    tasks = [t for e in example2.EPS for t in _tasks(e, Ne, Nc, phis, runs, steps, x0_zero=True)]
    return _table(run_sweep(example2.run_task, tasks, workers=workers, desc="x0=0 check"))


def main(argv=None):
    res = dict(phi=phi_sensitivity(), x0_zero=x0_sensitivity())
    json.dump(res, sys.stdout, indent=1)
    print()
    return res


if __name__ == "__main__":
    main()
