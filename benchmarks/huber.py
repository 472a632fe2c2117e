"""Gross measurement outliers and the Huber measurement cost (docs/robust-estimation.md).

    python3 benchmarks/huber.py [--seeds 10] [--steps 80] [--delta 0.02] [--json FILE]
                                [--plot docs/img/robust-estimation.png] [--quick]

1. Study: the cart-pole of ``rm.examples.cart_pole_case`` (Ne 10, Nc 15, both outputs measured,
   bounds on every state), ``--steps`` samples from its 0.2 rad tilt, output noise N(0, 0.005) and
   in 5 % of the samples a gross outlier N(0, 1) added to both outputs; per seed and scheme
   (simultaneous, independent) least squares against ``Problem(v_huber=delta)``: falls
   (``|theta| > 0.5`` at the end), steps at a QP's iteration cap (``qp_inaccurate``), the largest
   QP iterations of a step, softened and fallback steps.
2. Without outliers: the closed-loop MSE of both schemes with and without ``v_huber``.
3. Influence of one outlier (``--plot``): the simultaneous controller at rest on the upright, one
   outlier of size A on the pole angle at sample 20; the estimate's largest deviation against A
   for least squares, Huber and a V box of +-4 sigma, and the estimate over time for A = 0.5.

Prints a table per part; ``--json`` writes every figure. ``--quick`` runs 2 seeds of 30 samples
(a smoke test of the script, not the page's numbers).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import rtmhempc as rm  # noqa: E402

SIGMA = 0.005           # output noise, m and rad
P_OUTLIER = 0.05        # share of the samples with a gross outlier ...
SIGMA_OUTLIER = 1.0     # ... N(0, 1) added to both outputs
SCHEMES = {"simultaneous": rm.SimultaneousController, "independent": rm.IndependentController}
CAP_FAULTS = ("qp_inaccurate",)


def noise(outliers=True):
    """The output noise ``(rng, n) -> v``: N(0, SIGMA) plus, with probability P_OUTLIER, a gross
    outlier N(0, SIGMA_OUTLIER) on every output."""
    def v(rng, n):
        e = rng.normal(0.0, SIGMA, n)
        if outliers and rng.random() < P_OUTLIER:
            e = e + rng.normal(0.0, SIGMA_OUTLIER, n)
        return e
    return v


def run(scheme, delta, seed, steps=80, outliers=True, solver="daqp"):
    """One closed-loop run; a dict of its figures."""
    problem, x0, x_prior = rm.examples.cart_pole_case()
    if delta is not None:
        problem = problem.replace(v_huber=delta)
    ctrl = SCHEMES[scheme](problem, x_prior, solver=solver)
    t0 = time.perf_counter()
    r = rm.sim.closed_loop(ctrl, x0, steps, v=noise(outliers), seed=seed)
    info = r.info
    return dict(scheme=scheme, delta=delta, seed=seed, steps=steps, outliers=outliers,
                fell=bool(abs(r.x[-1, 1]) > 0.5), mse=r.mse, estimation_mse=r.estimation_mse,
                cap_steps=sum(any(f in i.faults for f in CAP_FAULTS) for i in info),
                max_iterations=max(i.iterations for i in info),
                softened=sum(i.status == "softened" for i in info),
                fallback=sum(i.status == "fallback" for i in info),
                wall_s=time.perf_counter() - t0)


def study(seeds, steps, delta, solver="daqp"):
    """Part 1: every seed, both schemes, least squares and Huber."""
    return [run(s, d, seed, steps, True, solver) for s in SCHEMES for d in (None, delta)
            for seed in range(seeds)]


def no_outliers(seeds, steps, delta, solver="daqp"):
    """Part 2: the closed-loop MSE without outliers."""
    return [run(s, d, seed, steps, False, solver) for s in SCHEMES for d in (None, delta)
            for seed in range(seeds)]


def summarise(rows):
    """Per (scheme, delta): falls, runs and steps at the cap, largest iterations, mean MSE."""
    out = []
    for s in SCHEMES:
        for d in sorted({r["delta"] for r in rows}, key=lambda v: -1 if v is None else v):
            rs = [r for r in rows if r["scheme"] == s and r["delta"] == d]
            if not rs:
                continue
            out.append(dict(scheme=s, delta=d, runs=len(rs), falls=sum(r["fell"] for r in rs),
                            runs_at_cap=sum(r["cap_steps"] > 0 for r in rs),
                            cap_steps_max=max(r["cap_steps"] for r in rs),
                            max_iterations=max(r["max_iterations"] for r in rs),
                            softened=sum(r["softened"] for r in rs),
                            fallback=sum(r["fallback"] for r in rs),
                            mse_mean=float(np.mean([r["mse"] for r in rs])),
                            estimation_mse_mean=float(np.mean([r["estimation_mse"] for r in rs]))))
    return out


def influence(delta, sizes, k0=20, steps=40, solver="daqp"):
    """Part 3: one outlier of size A on the pole angle at sample ``k0``, the plant at rest.

    Returns the largest ``|theta_hat - theta|`` per size for least squares, Huber and a V box of
    ``+-4 SIGMA`` on both outputs, and the estimates over time for the largest size."""
    problem, _, _ = rm.examples.cart_pole_case()
    variants = {"least squares": problem, f"Huber, delta = {delta:g}": problem.replace(v_huber=delta),
                f"V box +-{4 * SIGMA:g}": problem.replace(v_bounds=(-4 * SIGMA, 4 * SIGMA))}
    rng = np.random.default_rng(1)
    base = rng.normal(0.0, SIGMA, (steps, 2))
    out = {"sizes": list(sizes), "deviation": {}, "trace": {}, "k0": k0}
    for name, p in variants.items():
        dev = []
        for a in sizes:
            ctrl = rm.SimultaneousController(p, np.zeros(4), solver=solver)
            th = []
            for k in range(steps):
                y = base[k].copy()
                if k == k0:
                    y[1] += a
                ctrl.step(y)
                th.append(ctrl.x_hat[1])
            dev.append(float(np.max(np.abs(th))))
            if a == sizes[-1]:
                out["trace"][name] = th
        out["deviation"][name] = dev
    return out


def plot(inf, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for name, dev in inf["deviation"].items():
        ax[0].plot(inf["sizes"], dev, marker="o", ms=3, label=name)
        ax[1].plot(inf["trace"][name], label=name)
    ax[0].set_xlabel("outlier on the pole angle at one sample [rad]")
    ax[0].set_ylabel("largest |estimated angle| [rad]")
    ax[0].set_title("influence of one outlier")
    ax[1].axvline(inf["k0"], color="k", lw=0.6, ls=":")
    ax[1].set_xlabel("sample")
    ax[1].set_ylabel("estimated angle [rad]")
    ax[1].set_title(f"estimate, outlier of {inf['sizes'][-1]:g} rad at sample {inf['k0']}")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _table(rows, title):
    lines = [title, f"{'scheme':<14}{'v_huber':>9}{'runs':>6}{'falls':>7}{'runs@cap':>10}"
             f"{'cap steps':>11}{'max it':>8}{'softened':>10}{'fallback':>10}{'MSE':>10}"]
    for r in rows:
        d = "none" if r["delta"] is None else f"{r['delta']:g}"
        lines.append(f"{r['scheme']:<14}{d:>9}{r['runs']:>6}{r['falls']:>7}{r['runs_at_cap']:>10}"
                     f"{r['cap_steps_max']:>11}{r['max_iterations']:>8}{r['softened']:>10}"
                     f"{r['fallback']:>10}{r['mse_mean']:>10.4g}")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--delta", type=float, default=4 * SIGMA, help="v_huber (default 4 sigma)")
    ap.add_argument("--solver", default="daqp")
    ap.add_argument("--json", help="write every figure to this file")
    ap.add_argument("--plot", help="write the influence figure (part 3) to this PNG")
    ap.add_argument("--quick", action="store_true", help="2 seeds of 30 samples")
    a = ap.parse_args(argv)
    seeds, steps = (2, 30) if a.quick else (a.seeds, a.steps)
    res = {"seeds": seeds, "steps": steps, "delta": a.delta, "solver": a.solver}
    runs = study(seeds, steps, a.delta, a.solver)
    res["study"], res["study_summary"] = runs, summarise(runs)
    print(_table(res["study_summary"], f"1. outliers ({seeds} seeds, {steps} samples)"))
    clean = no_outliers(seeds, steps, a.delta, a.solver)
    res["no_outliers"], res["no_outliers_summary"] = clean, summarise(clean)
    print(_table(res["no_outliers_summary"], "\n2. no outliers"))
    if a.plot:
        sizes = [0.0, 0.05, 0.1, 0.2, 0.5] if a.quick else [0.0, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5]
        inf = influence(a.delta, sizes, steps=30 if a.quick else 40)
        res["influence"] = inf
        plot(inf, a.plot)
        print("\n3. influence of one outlier (largest |theta_hat| per size)")
        for name, dev in inf["deviation"].items():
            print(f"{name:<22}" + "".join(f"{v:>9.4f}" for v in dev))
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(res, indent=1, sort_keys=True))
    return res


if __name__ == "__main__":
    main()
