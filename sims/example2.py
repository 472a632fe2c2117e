"""Example 2 of the paper: van der Pol oscillator, eps in {0.1, 3}.

Choices the paper leaves open (all stated in docs/paper-reproduction.md):

* sample time ``Ts = 0.1 s`` (``rtmhempc.examples``), one RK4 step;
* plant = the controller's discrete model, ``x+ = F(x, u) + Ts w`` with
  ``w ~ U(0, 0.25)`` on both states (a rate held over the sample) and
  ``y = (x1 + x2)/2 + v``, ``v ~ U(0, 0.025)``;
* run length ``STEPS = 150`` samples (15 s, ~5 periods of the linearised
  oscillator), ``--quick`` uses fewer;
* initial state per run ``x0 ~ U([-1.5, 1.5]^2)``, prior ``x_bar_0 = 0``
  (the same draw for every cell and method: paired comparison);
* MSE of a run = mean over samples ``k = 1..T`` and both states of
  ``x_k^2`` (regulation to the origin, true state); a cell's MSE is the
  mean over its runs.
"""
from __future__ import annotations

import os

import numpy as np

import rtmhempc as rm

from .loop import run_loop, task_controller, timing_summary
from .runner import run_seed, run_sweep, save_records

__all__ = ["EPS", "NE", "NC", "STEPS", "X0_HALF_WIDTH", "build_tasks", "run_task", "aggregate",
           "main"]

EPS = (0.1, 3.0)
NE = (2, 5, 10, 20)
NC = (5, 10, 35)
STEPS = 150
X0_HALF_WIDTH = 1.5
W_HIGH, V_HIGH = 0.25, 0.025
#: cells where the NLP reference is run too (a subset: it costs 5-15 ms/step)
NLP_CELLS = ((2, 10), (10, 10), (20, 10))
TRAJ_CELL = dict(eps=0.1, Nc=35, Ne=(2, 20), runs=2)


def _w(rng, n):
    return rng.uniform(0.0, W_HIGH, n)


def _v(rng, n):
    return rng.uniform(0.0, V_HIGH, n)


def run_task(task):
    """One closed-loop run of example 2 -> record."""
    seed = int(task["seed"])
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-X0_HALF_WIDTH, X0_HALF_WIDTH, 2)
    if task.get("x0_zero"):       # side check: regulation of the noise only (same noise draws)
        x0 = np.zeros(2)
    p = rm.examples.van_der_pol_problem(eps=task["eps"], Ne=task["Ne"], Nc=task["Nc"],
                                        phi=task["phi"])
    ctrl = task_controller(task, p, np.zeros(2))
    r = run_loop(ctrl, x0, int(task["steps"]), _w, _v, rng)
    X = r["x"][1:]
    ok = np.all(np.isfinite(X), axis=1)
    Xk = X[ok]
    e = (r["x"][:-1] - r["x_hat"])
    e = e[np.all(np.isfinite(e), axis=1)]
    rec = {k: task[k] for k in ("example", "eps", "Ne", "Nc", "phi", "method", "run", "seed",
                                 "steps")}
    rec.update(
        x0=x0.tolist(),
        mse=float(np.mean(Xk ** 2)) if Xk.size else None,
        mse_x1=float(np.mean(Xk[:, 0] ** 2)) if Xk.size else None,
        mse_x2=float(np.mean(Xk[:, 1] ** 2)) if Xk.size else None,
        est_mse=float(np.mean(e ** 2)) if e.size else None,
        failures=dict(fallback_steps=r["fallback"], dead_at=r["dead_at"], error=r["error"],
                      diverged=bool(r["diverged"]),
                      failed=bool(r["fallback"] or r["dead_at"] is not None or r["diverged"])),
        timing=timing_summary(r["step_time"]),
        iterations=r["iterations"],
    )
    if task.get("keep_traj"):
        rec["traj"] = dict(x=r["x"], x_hat=r["x_hat"], u=r["u"])
    if task.get("keep_times"):
        rec["step_time"] = r["step_time"]
    return rec


def build_tasks(runs, steps, seed=0, nlp_runs=0, eps=EPS, Ne=NE, Nc=NC, methods=None):
    """The sweep: every (eps, Ne, Nc) x method x run, plus NLP on ``NLP_CELLS``."""
    methods = methods or ("simultaneous", "independent")
    tasks = []
    for e in eps:
        for ne in Ne:
            for nc in Nc:
                phi = rm.examples.PAPER_PHI.get(ne, 0.85)
                for m in list(methods) + (["nlp"] if nlp_runs and (ne, nc) in NLP_CELLS else []):
                    n = nlp_runs if m == "nlp" else runs
                    for i in range(n):
                        traj = (e == TRAJ_CELL["eps"] and nc == TRAJ_CELL["Nc"]
                                and ne in TRAJ_CELL["Ne"] and i < TRAJ_CELL["runs"])
                        tasks.append(dict(example="example2", eps=float(e), Ne=int(ne),
                                          Nc=int(nc), phi=float(phi), method=m, run=i,
                                          seed=run_seed(seed, i), steps=int(steps),
                                          keep_traj=bool(traj), keep_times=(ne == 10 and nc == 10)))
    # longest first: better load balance over the pool
    tasks.sort(key=lambda t: -(t["Ne"] + 2 * t["Nc"]) * (3 if t["method"] == "nlp" else 1))
    return tasks


def aggregate(records):
    """Per (eps, Ne, Nc, method): mean MSE over runs, failures, timing."""
    cells = {}
    for r in records:
        cells.setdefault((r["eps"], r["Ne"], r["Nc"], r["method"]), []).append(r)
    out = []
    for (e, ne, nc, m), rs in sorted(cells.items()):
        mse = np.array([r["mse"] if r["mse"] is not None else np.nan for r in rs], float)
        st = [r["timing"]["mean_step_s"] for r in rs if r["timing"]["mean_step_s"] is not None]
        out.append(dict(eps=e, Ne=ne, Nc=nc, phi=rs[0]["phi"], method=m, runs=len(rs),
                        mse=float(np.nanmean(mse)), mse_median=float(np.nanmedian(mse)),
                        mse_std=float(np.nanstd(mse)),
                        mse_x1=float(np.nanmean([r["mse_x1"] or np.nan for r in rs])),
                        mse_x2=float(np.nanmean([r["mse_x2"] or np.nan for r in rs])),
                        est_mse=float(np.nanmean([r["est_mse"] or np.nan for r in rs])),
                        failed_runs=int(sum(r["failures"]["failed"] for r in rs)),
                        mean_step_ms=1e3 * float(np.mean(st)) if st else None))
    return out


def compare(cells):
    """Paired view: for each (eps, Ne, Nc) the MSE of each method and who wins."""
    by = {}
    for c in cells:
        by.setdefault((c["eps"], c["Ne"], c["Nc"]), {})[c["method"]] = c
    rows = []
    for key, d in sorted(by.items()):
        s, i = d.get("simultaneous"), d.get("independent")
        row = dict(eps=key[0], Ne=key[1], Nc=key[2])
        for m, c in d.items():
            row[m] = c["mse"]
            row[m + "_failed"] = c["failed_runs"]
        if s and i:
            row["simultaneous_lower"] = bool(s["mse"] < i["mse"])
        rows.append(row)
    return rows


def paired_wins(records):
    """Share of runs (per cell) where simultaneous has the lower MSE than independent."""
    idx = {}
    for r in records:
        idx[(r["eps"], r["Ne"], r["Nc"], r["method"], r["run"])] = r["mse"]
    out = {}
    for (e, ne, nc, m, i), v in idx.items():
        if m != "simultaneous":
            continue
        o = idx.get((e, ne, nc, "independent", i))
        if o is None or v is None:
            continue
        out.setdefault((e, ne, nc), []).append(v < o)
    return {k: float(np.mean(v)) for k, v in out.items()}


# --------------------------------------------------------------------- plots

def plot_mse(cells, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [m for m in ("simultaneous", "independent", "nlp") if any(c["method"] == m for c in cells)]
    colors = dict(simultaneous="tab:blue", independent="tab:red", nlp="tab:green")
    eps_list = sorted({c["eps"] for c in cells})
    fig, axes = plt.subplots(1, len(eps_list), figsize=(6.5 * len(eps_list), 4.2), squeeze=False)
    for ax, e in zip(axes[0], eps_list):
        keys = sorted({(c["Ne"], c["Nc"]) for c in cells if c["eps"] == e})
        x = np.arange(len(keys))
        width = 0.8 / len(methods)
        for j, m in enumerate(methods):
            vals = []
            for ne, nc in keys:
                c = [c for c in cells if c["eps"] == e and c["Ne"] == ne and c["Nc"] == nc
                     and c["method"] == m]
                vals.append(c[0]["mse"] if c else np.nan)
            ax.bar(x + (j - (len(methods) - 1) / 2) * width, vals, width, label=m, color=colors[m])
        ax.set_xticks(x)
        ax.set_xticklabels([f"{ne}-{nc}" for ne, nc in keys], rotation=60, fontsize=8)
        ax.set_xlabel("Ne-Nc")
        ax.set_ylabel("MSE (mean over runs)")
        if any(c["mse"] > 0 for c in cells if c["eps"] == e):
            ax.set_yscale("log")
        runs = max((c["runs"] for c in cells if c["eps"] == e), default=0)
        ax.set_title(f"eps = {e}  ({runs} runs per cell)")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_trajectories(records, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rs = [r for r in records if "traj" in r and r["method"] in ("simultaneous", "independent")]
    fig, axes = plt.subplots(2, 2, figsize=(12, 6.5), sharex=True)
    style = dict(simultaneous=dict(color="tab:blue", ls="--"), independent=dict(color="tab:red", ls="-"))
    for row, ne in enumerate(TRAJ_CELL["Ne"]):
        for r in rs:
            if r["Ne"] != ne:
                continue
            X = np.asarray(r["traj"]["x"], float)
            t = np.arange(len(X)) * 0.1
            for col in range(2):
                axes[row, col].plot(t, X[:, col], lw=1.1, alpha=0.85 if r["run"] == 0 else 0.55,
                                    label=f"{r['method']} run {r['run']}", **style[r["method"]])
        for col in range(2):
            ax = axes[row, col]
            ax.axhline(0, color="k", lw=0.5)
            ax.set_title(f"x{col + 1}, eps={TRAJ_CELL['eps']}, Ne={ne}, Nc={TRAJ_CELL['Nc']}")
            ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def step_time_profile(records, eps=None):
    """Mean per-step time along the run (ms) for the Ne = Nc = 10 cells."""
    prof = {}
    for r in records:
        if "step_time" not in r or (eps is not None and r["eps"] != eps):
            continue
        prof.setdefault(r["method"], []).append(np.asarray(r["step_time"], float))
    return {m: 1e3 * np.nanmean(np.vstack(v), axis=0) for m, v in prof.items()}


def plot_times(records, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = dict(simultaneous="tab:blue", independent="tab:red", nlp="tab:green")
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.8), sharey=True)
    for ax, e in zip(axes, EPS):
        prof = step_time_profile(records, e)
        n = {m: sum(1 for r in records if "step_time" in r and r["eps"] == e and r["method"] == m)
             for m in prof}
        for m, y in prof.items():
            ax.plot(np.arange(len(y)), y, color=colors[m],
                    label=f"{m} (mean {np.nanmean(y):.2f} ms, {n[m]} trials)")
        ax.set_title(f"per-step time, Ne = Nc = 10, eps = {e}")
        ax.set_xlabel("sample k")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("ms")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------- main

def main(runs=100, steps=STEPS, nlp_runs=20, seed=0, out="out/example2", json_path=None,
         workers=None, scheduler=None, progress=True, grid=None, solver=None):
    """Run the sweep, write records (JSON + CSV), cells, plots; return the summary.

    ``solver`` names the LTV controllers' QP solver (default: theirs, DAQP)."""
    import json

    grid = grid or {}
    tasks = [dict(t, solver=solver) for t in build_tasks(runs, steps, seed=seed, nlp_runs=nlp_runs,
                                                         **grid)]
    records = run_sweep(run_task, tasks, workers=workers, scheduler=scheduler, progress=progress,
                        desc="example2")
    records.sort(key=lambda r: (r["eps"], r["Ne"], r["Nc"], r["method"], r["run"]))
    os.makedirs(out, exist_ok=True)
    save_records(records, os.path.join(out, "records.json"), os.path.join(out, "records.csv"))
    cells = aggregate(records)
    save_records(cells, os.path.join(out, "cells.json"), os.path.join(out, "cells.csv"))
    pngs = [plot_mse(cells, os.path.join(out, "example2_mse.png"))]
    if any("traj" in r for r in records):
        pngs.append(plot_trajectories(records, os.path.join(out, "example2_trajectories.png")))
    if any("step_time" in r for r in records):
        pngs.append(plot_times(records, os.path.join(out, "example2_step_times.png")))
    summary = [dict(eps=c["eps"], Ne=c["Ne"], Nc=c["Nc"], method=c["method"], mse=c["mse"],
                    runs=c["runs"], failed_runs=c["failed_runs"], mean_step_ms=c["mean_step_ms"])
               for c in cells]
    if json_path:
        save_records(summary, json_path)
    times = {}
    for e in EPS:
        for m, y in step_time_profile(records, e).items():
            times[f"eps={e} {m}"] = float(np.nanmean(y))
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(dict(config=dict(runs=runs, steps=steps, nlp_runs=nlp_runs, seed=seed,
                                   Ts=0.1, x0=f"U(-{X0_HALF_WIDTH},{X0_HALF_WIDTH})^2",
                                   prior=[0, 0], solver=solver or "default"),
                       compare=compare(cells),
                       paired_wins={f"{k}": v for k, v in paired_wins(records).items()},
                       step_time_ms_Ne10_Nc10=times), fh, indent=1, default=float)
    return dict(records=records, cells=cells, summary=summary, pngs=pngs, times=times)


def format_table(cells):
    """Markdown table: one row per (eps, Ne, Nc), MSE per method, who is lower."""
    rows = compare(cells)
    methods = [m for m in ("simultaneous", "independent", "nlp") if any(m in r for r in rows)]
    head = "| eps | Ne | Nc | " + " | ".join(f"MSE {m}" for m in methods) + " | sim < ind | failed runs s/i |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        vals = " | ".join(f"{r[m]:.4f}" if m in r and r[m] is not None else "" for m in methods)
        lines.append(f"| {r['eps']} | {r['Ne']} | {r['Nc']} | {vals} | "
                     f"{'yes' if r.get('simultaneous_lower') else 'no'} | "
                     f"{r.get('simultaneous_failed', '')}/{r.get('independent_failed', '')} |")
    return "\n".join(lines)
