"""Python step time on the stiff 8-state model against the NLP (one run).

    python benchmarks/stiff_step.py [--steps N] [--solvers osqp,daqp]

The rotating oscillating masses (``rm.examples.rotating_masses_case()``: 8
states, a 10 ms motor lag, RK4 with ``substeps = 10``, Ne = 10, Nc = 20),
closed loop from do-mpc's initial state with output noise U(-0.01, 0.01):
median and max of the whole ``step()`` of SimultaneousController for each
QP solver, of ``Condenser.build`` alone inside those steps, and of
NLPController (IPOPT), all in the same run; then the ratio of the medians.
Each controller first runs an untimed warm-up loop and is reset; the loop is
then run ``--repeat`` times (identical: same seed, reset between) and each
step keeps its shortest time, which filters out what other processes on a
shared machine add.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")   # single-threaded BLAS on a shared machine (see run.py)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rtmhempc as rm  # noqa: E402
from rtmhempc.sim import uniform_noise  # noqa: E402

NOISE = uniform_noise(-0.01, 0.01)


def timed_loop(ctrl, x0, steps, cond=None, repeat=1):
    """Per-step shortest times of ``ctrl`` (and of ``cond.build``) over ``repeat`` identical loops."""
    runs = [_timed_once(ctrl, x0, steps, cond) for _ in range(repeat)]
    out = dict(runs[0])
    out["step"] = np.min([r["step"] for r in runs], axis=0)
    if cond is not None:
        out["build"] = np.min([r["build"] for r in runs], axis=0)
    return out


def _timed_once(ctrl, x0, steps, cond=None):
    rm.closed_loop(ctrl, x0, 12, v=NOISE, seed=1)        # warm-up: every window length compiled
    ctrl.reset()
    builds = []
    if cond is not None:
        inner = cond.build

        def build(*a, **k):
            t0 = time.perf_counter()
            qp = inner(*a, **k)
            builds.append(time.perf_counter() - t0)
            return qp

        cond.build = build
    cl = rm.closed_loop(ctrl, x0, steps, v=NOISE, seed=0)
    if cond is not None:
        del cond.build
    st = [i.status for i in cl.info]
    return dict(step=cl.step_times, build=np.array(builds), mse=cl.mse,
                fallbacks=st.count("fallback"), iters=np.array([i.iterations for i in cl.info]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--solvers", default="osqp,daqp")
    ap.add_argument("--repeat", type=int, default=3, help="identical loops; each step keeps its minimum")
    args = ap.parse_args(argv)
    problem, x0, x_prior = rm.examples.rotating_masses_case()
    rows = []
    for solver in args.solvers.split(","):
        ctrl = rm.SimultaneousController(problem, x_prior, solver=solver)
        rows.append((f"SimultaneousController ({solver})",
                     timed_loop(ctrl, x0, args.steps, ctrl.solver.cond, args.repeat)))
    rows.append(("NLPController (IPOPT)", timed_loop(rm.NLPController(problem, x_prior), x0,
                                                     args.steps, repeat=args.repeat)))
    nlp = np.median(rows[-1][1]["step"])
    print(f"rotating masses (nx 8, nu 2, ny 3, substeps 10, Ne 10, Nc 20), {args.steps} steps, "
          f"one run, per step the shortest of {args.repeat} identical loops")
    print(f"{'controller':34s} {'step med':>9s} {'step max':>9s} {'build med':>9s} {'build max':>9s} "
          f"{'NLP/step':>8s} {'iters med/max':>13s} {'fallbacks':>9s} {'MSE':>8s}")
    for name, r in rows:
        b = r["build"]
        bm = (f"{1e3 * np.median(b):9.3f} {1e3 * b.max():9.3f}" if len(b) else f"{'':9s} {'':9s}")
        print(f"{name:34s} {1e3 * np.median(r['step']):9.3f} {1e3 * r['step'].max():9.3f} {bm} "
              f"{nlp / np.median(r['step']):8.1f} {np.median(r['iters']):6.0f}/{r['iters'].max():<6d} "
              f"{r['fallbacks']:9d} {r['mse']:8.4f}")
    print("times in ms")


if __name__ == "__main__":
    main()
