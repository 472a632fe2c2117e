"""Example 1 of the paper: the scalar cubic system ``dx/dt = a x^3 + w + u``, ``y = x + v``.

Paper parameters: ``a = 1``, ``P0 = 1e5``, ``Qe = 15``, ``Re = 1e3``,
``Qc = Rc = 5``, ``S = Qc``, ``phi = 0.5``, ``mu = 0.05``. Choices the paper
leaves open (stated in docs/paper-reproduction.md):

* ``Ts = 0.1 s``, one RK4 step; plant ``x+ = F(x, u) + Ts w``;
* S01 (``|x| <= 0.8``, ``|u| <= 2.5``; ``w ~ U(0, 0.01)``, ``v ~ N(0, 0.02^2)``):
  ``Ne = 30``, ``Nc = 10``, two runs from ``x0 = +0.766`` and ``-0.766``
  with prior ``-2.5``, independent noise realisations, ``PAIR_STEPS``
  samples;
* S02 (``|u| <= 0.6``, ``|w_hat| <= 0.4``, ``|v_hat| <= 0.8``;
  ``w ~ U(0, 0.1)``, ``v ~ N(0, 0.2^2)``): ``Ne = 30``, ``Nc in {20, 70}``,
  ``x0 = 0.766``, prior ``0`` and a state box ``|x| <= 1`` in both
  controllers (workaround, see ``S02_X_BOX``),
  ``MC_STEPS`` samples per realisation;
* "regulates": the true state never leaves ``|x| <= DIVERGE_AT`` (beyond
  ``(0.6)^(1/3) ~ 0.84`` the input bound of S02 cannot pull it back and the
  cubic escapes in finite time) **and** the RMS of ``x`` over the last
  quarter of the run is below ``REG_RMS``;
* controller gain ``K_k = -u_k / x_hat_k`` on the steps with
  ``|x_hat_k| >= K_MIN_ABS_X`` (near the origin the ratio is 0/0);
  ``K`` of the bounds is the minimum over the run(s);
* ``omega(Nc) = max_k S x_{k+Nc|k}^2 / (Qc x_hat_k^2 + Rc u_k^2) + Delta/delta``
  with ``delta = 1``, ``Delta = 0.1`` over a closed-loop run of
  ``OMEGA_STEPS`` samples from the worst initial state ``x0 = 0.8`` (the
  edge of S01's X) with an exact prior, on the steps with ``|x_hat| >= 0.05``.
"""
from __future__ import annotations

import math
import os

import numpy as np

import rtmhempc as rm

from .loop import run_loop, task_controller, timing_summary
from .runner import run_seed, run_sweep, save_json, save_records

__all__ = ["build_tasks", "run_task", "regulation_shares", "ne_minimum", "iioss_bound",
           "estimation_error_bound", "main"]

A = 1.0
P0, QE, RE, QC, RC = 1e5, 15.0, 1e3, 5.0, 5.0
MU = 0.05
X0_PAIR = (0.766, -0.766)
PRIOR = -2.5
#: S02 has no state set in the paper. Without one the LTV nominal rollout of
#: the unstable cubic overflows and OSQP refuses the data at the first step
#: for Nc >= ~8 (both controllers). Workaround: a box |x| <= 1 for both
#: controllers (wider than the region |x| < 0.84 from which |u| <= 0.6 can
#: still pull the plant back), prior 0 instead of -2.5.
S02_X_BOX = (-1.0, 1.0)
S02_PRIOR = 0.0
NE = 30
NC_S01 = 10
NC_S02 = (20, 70)
PAIR_STEPS = 100
MC_STEPS = 200
OMEGA_STEPS = 30
OMEGA_NC = (2, 5, 10, 15, 20, 30, 40, 50, 70)
OMEGA_X0 = 0.8
#: with rtmhempc.design: samples of each design closed loop (its default)
DESIGN_STEPS = 20
DELTA, DELTA_W = 1.0, 0.1
DIVERGE_AT = 2.0
REG_RMS = 0.3
K_MIN_ABS_X = 0.1
NOISE = {"S01": (0.01, 0.02), "S02": (0.1, 0.2)}    # w ~ U(0, a), v ~ N(0, b^2)
METHODS = ("simultaneous", "independent")


def _noises(sets):
    wmax, vsd = NOISE[sets]
    return (lambda rng, n: rng.uniform(0.0, wmax, n)), (lambda rng, n: rng.normal(0.0, vsd, n))


def _gains(u, xh):
    u, xh = np.asarray(u, float).reshape(-1), np.asarray(xh, float).reshape(-1)
    ok = np.isfinite(u) & np.isfinite(xh) & (np.abs(xh) >= K_MIN_ABS_X)
    return -u[ok] / xh[ok]


def _design_task(task):
    """omega(Nc), L and Theorem 1's N_c for one (set, method) with ``rtmhempc.design``."""
    from rtmhempc import design

    sets, box = task["set"], task.get("x_box")
    extra = {} if box is None else dict(x_bounds=tuple(box))

    def make(Nc, Ne=NE, **kw):
        return rm.examples.cubic_problem(sets, Ne=Ne, Nc=Nc, phi=0.5, **{**extra, **kw})

    _, cands, prior, w, v = design.paper_setup("cubic", sets)
    rec = {k: task[k] for k in ("example", "kind", "set", "method", "seed", "steps")}
    rec.update(N_max=task["N_max"], x_box=box, error=None)
    try:
        x0 = design._worst_x0(make, cands, prior, task["method"])
        cd = design.control_horizon(make, x0, prior, task["method"], N_max=int(task["N_max"]),
                                    steps=int(task["steps"]), w=w, v=v, seed=int(task["seed"]),
                                    delta=DELTA, delta_w=DELTA_W)
        rec.update(x0=cd.x0, omega=cd.omega, L_i=cd.L_i, L=cd.L, Nc_formula=cd.Nc,
                   Nc_simulated=cd.Nc_simulated, fallbacks=cd.fallbacks)
    except Exception as exc:   # S02 without a state box: OSQP refuses the first QP
        rec.update(error=f"{type(exc).__name__}: {exc}")
    return rec


def run_task(task):
    """One closed-loop run of example 1 (kind "pair", "mc", "omega" or "design") -> record."""
    kind, sets = task["kind"], task["set"]
    if kind == "design":
        return _design_task(task)
    rng = np.random.default_rng(int(task["seed"]))
    w, v = _noises(sets)
    extra = {} if task.get("x_box") is None else dict(x_bounds=tuple(task["x_box"]))
    p = rm.examples.cubic_problem(sets, Ne=task["Ne"], Nc=task["Nc"], phi=task["phi"], a=A, **extra)
    ctrl = task_controller(task, p, [task["prior"]])
    r = run_loop(ctrl, [task["x0"]], int(task["steps"]), w, v, rng, diverge_at=DIVERGE_AT,
                 plan_states=(kind == "omega"))
    x = r["x"][:, 0]
    K = _gains(r["u"], r["x_hat"])
    rec = {k: task[k] for k in ("example", "kind", "set", "Ne", "Nc", "phi", "method", "run",
                                 "seed", "steps", "x0", "prior")}
    tail = x[-max(1, len(x) // 4):]
    rms_tail = float(np.sqrt(np.mean(tail ** 2))) if np.all(np.isfinite(tail)) else None
    rec.update(
        diverged=bool(r["diverged"]),
        rms_tail=rms_tail,
        regulated=bool(not r["diverged"] and rms_tail is not None and rms_tail <= REG_RMS),
        mse=float(np.nanmean(x[1:] ** 2)) if not r["diverged"] else None,
        K_min=float(K.min()) if K.size and np.any(K > 0) else None,
        K_min_positive=float(K[K > 0].min()) if np.any(K > 0) else None,
        failures=dict(fallback_steps=r["fallback"], dead_at=r["dead_at"], error=r["error"], diverged=bool(r["diverged"]),
                      failed=bool(r["fallback"] or r["dead_at"] is not None or r["diverged"])),
        timing=timing_summary(r["step_time"]),
    )
    if kind in ("pair", "mc"):
        rec["traj"] = dict(x=r["x"][:, 0], x_hat=r["x_hat"][:, 0], u=r["u"][:, 0],
                           y=r["y"][:, 0])
    if kind == "pair":
        # the two noise sequences, for the i-IOSS bound (re-drawn with the same seed)
        rng2 = np.random.default_rng(int(task["seed"]))
        ws = []
        for _ in range(int(task["steps"])):
            v(rng2, 1)
            ws.append(w(rng2, 1)[0])
        rec["traj"]["w"] = np.array(ws)
    if kind == "omega":
        xn = r["x_terminal"][:, 0]
        xh, u = r["x_hat"][:, 0], r["u"][:, 0]
        ok = np.isfinite(xn) & np.isfinite(xh) & (np.abs(xh) >= 0.05)
        ratio = QC * xn[ok] ** 2 / (QC * xh[ok] ** 2 + RC * u[ok] ** 2)
        rec["omega"] = float(ratio.max() + DELTA_W / DELTA) if ratio.size else None
    return rec


def build_tasks(runs, mc_steps=MC_STEPS, pair_steps=PAIR_STEPS, omega_steps=OMEGA_STEPS,
                seed=0, nc_s02=NC_S02, omega_nc=OMEGA_NC, methods=METHODS, design_n_max=70):
    """Tasks: the S01 pair, the S02 Monte Carlo (``runs`` per Nc and method), omega(Nc)."""
    base = dict(example="example1", Ne=NE, phi=0.5, prior=PRIOR)
    tasks = []
    for m in methods:
        for i, x0 in enumerate(X0_PAIR):
            tasks.append(dict(base, kind="pair", set="S01", Nc=NC_S01, method=m, run=i,
                              seed=run_seed(seed, 10_000 + i), steps=int(pair_steps), x0=x0))
        for nc in nc_s02:
            for i in range(runs):
                tasks.append(dict(base, kind="mc", set="S02", Nc=int(nc), method=m, run=i,
                                  seed=run_seed(seed, i), steps=int(mc_steps), x0=X0_PAIR[0],
                                  prior=S02_PRIOR, x_box=S02_X_BOX))
        for sets in ("S01", "S02"):
            if _design_module() is not None and design_n_max:
                tasks.append(dict(example="example1", kind="design", set=sets, method=m, Nc=0,
                                  seed=seed, steps=DESIGN_STEPS, N_max=int(design_n_max),
                                  x_box=S02_X_BOX if sets == "S02" else None))
                continue
            for nc in omega_nc:
                tasks.append(dict(base, kind="omega", set=sets, Nc=int(nc), method=m, run=0,
                                  seed=run_seed(seed, 20_000), steps=int(omega_steps),
                                  x0=OMEGA_X0, prior=OMEGA_X0,
                                  x_box=S02_X_BOX if sets == "S02" else None))
    tasks.sort(key=lambda t: -(t["Nc"] * t["steps"] if t["kind"] != "design" else 10 ** 9))
    return tasks


# ------------------------------------------------------------------ theory

def g_constant(x0max):
    """``g = h(x1)^2 + h(x1) h(x2) + h(x2)^2 <= 3 x0max^2`` (the paper's text prints x0max^3)."""
    return 3.0 * x0max ** 2


def ne_minimum(K, P_inv=1.0 / P0, Qe=QE, Re=RE, a=A, g=None):
    """Eq. (Ne example 1): ``ceil(4 (2 + (sqrt(P^-1 Re) + sqrt(P^-1 Qe) a g) / (sqrt(Qe Re) K))^2)``."""
    g = g_constant(max(abs(x) for x in X0_PAIR)) if g is None else g
    if K is None or not K > 0:
        return None
    c = (math.sqrt(P_inv * Re) + math.sqrt(P_inv * Qe) * a * g) / (math.sqrt(Qe * Re) * K)
    return int(math.ceil(4 * (2 + c) ** 2))


def iioss_bound(t, dx0, dw, dy, K, a=A, g=None):
    """Eq. (i-IOSS bound example 1): ``|dx0| e^{-K t} + ||dw_{0:t}||/K + a g ||dy_{0:t}||/K``
    with sup norms over [0, t]."""
    g = g_constant(max(abs(x) for x in X0_PAIR)) if g is None else g
    dw_sup = np.maximum.accumulate(np.abs(np.asarray(dw, float)))
    dy_sup = np.maximum.accumulate(np.abs(np.asarray(dy, float)))
    return abs(dx0) * np.exp(-K * np.asarray(t)) + dw_sup / K + a * g * dy_sup / K


def estimation_error_bound(k, e0, w_sup, v_sup, K, Ne=NE, Ne_min=None, P_inv=1.0 / P0,
                           Qe=QE, Re=RE, a=A, mu=MU, g=None):
    """Eq. (estimation error bound example 1), ``i = floor(k / Ne)``."""
    g = g_constant(max(abs(x) for x in X0_PAIR)) if g is None else g
    Ne_min = ne_minimum(K, P_inv, Qe, Re, a, g) if Ne_min is None else Ne_min
    theta = (2 + mu) / (2 * (1 + mu))
    i = np.floor(np.asarray(k) / Ne)
    sPR, sPQ, sQR = math.sqrt(P_inv * Re), math.sqrt(P_inv * Qe), math.sqrt(Qe * Re)
    t1 = abs(e0) * (theta * Ne_min / (2 * Ne)) ** i * (2 + (sPR + sPQ * a * g) / (sQR * K))
    t2 = 2 * (1 + mu) * w_sup * (2 / K + (sQR * K + sPQ * a * g) / (sPQ * K))
    t3 = 2 * (1 + mu) * v_sup * (2 * g / K + (sQR * K + sPR) / (sPQ * K))
    return t1 + t2 + t3


# -------------------------------------------------------------- aggregation

def regulation_shares(records):
    """Per (method, Nc) of the S02 Monte Carlo: share of realisations regulated."""
    out = {}
    for r in records:
        if r["kind"] != "mc":
            continue
        out.setdefault((r["method"], r["Nc"]), []).append(r)
    rows = []
    for (m, nc), rs in sorted(out.items()):
        rows.append(dict(method=m, Nc=nc, Ne=rs[0]["Ne"], runs=len(rs),
                         regulated=int(sum(r["regulated"] for r in rs)),
                         share=float(np.mean([r["regulated"] for r in rs])),
                         diverged=int(sum(r["diverged"] for r in rs)),
                         K_min_all=_min([r["K_min_positive"] for r in rs]),
                         # N_e uses the regulated runs: a diverging run's last steps (input
                         # saturated the wrong way) give K ~ 0 and an unbounded N_e
                         K_min=_min([r["K_min_positive"] for r in rs if r["regulated"]])))
    return rows


def _min(vals):
    vals = [v for v in vals if v is not None]
    return float(min(vals)) if vals else None


def pair_analysis(records):
    """S01 pair per method: K_min, the trajectory difference and its bounds."""
    out = {}
    for m in METHODS:
        rs = sorted([r for r in records if r["kind"] == "pair" and r["method"] == m],
                    key=lambda r: r["run"])
        if len(rs) != 2:
            continue
        x1, x2 = (np.asarray(r["traj"]["x"], float) for r in rs)
        y1, y2 = (np.asarray(r["traj"]["y"], float) for r in rs)
        w1, w2 = (np.asarray(r["traj"]["w"], float) for r in rs)
        n = min(len(y1), len(y2))
        K = _min([r["K_min_positive"] for r in rs])
        t = np.arange(n) * 0.1
        diff = np.abs(x1[:n] - x2[:n])
        bound = iioss_bound(t, x1[0] - x2[0], w1[:n] - w2[:n], y1[:n] - y2[:n], K) if K else None
        est = []
        for r, x in zip(rs, (x1, x2)):
            wmax, vsd = NOISE["S01"]
            est.append(estimation_error_bound(np.arange(n), x[0] - PRIOR, wmax, 3 * vsd, K)
                       if K else None)
        out[m] = dict(K_min=K, t=t, diff=diff, bound=bound, x=(x1, x2),
                      x_hat=tuple(np.asarray(r["traj"]["x_hat"], float) for r in rs),
                      est_err=tuple(np.abs(x[:n] - np.asarray(r["traj"]["x_hat"], float)[:n])
                                    for r, x in zip(rs, (x1, x2))),
                      est_bound=est, bound_holds=bool(np.all(diff <= bound)) if K else None)
    return out


def omega_curves(records):
    """{(set, method): [(Nc, omega), ...]} from the design records (or the fallback runs)."""
    out = {}
    for r in records:
        if r["kind"] == "omega":
            out.setdefault((r["set"], r["method"]), []).append((r["Nc"], r["omega"]))
        elif r["kind"] == "design" and r.get("omega"):
            out[(r["set"], r["method"])] = [(i, o) for i, o in enumerate(r["omega"]) if i >= 1]
    return {k: sorted(v) for k, v in out.items()}


def design_rows(records):
    return [dict(set=r["set"], method=r["method"], x0=r.get("x0"), L=r.get("L"),
                 Nc_formula=r.get("Nc_formula"), Nc_simulated=r.get("Nc_simulated"),
                 x_box=r.get("x_box"), error=r.get("error"))
            for r in records if r["kind"] == "design"]


def ne_minima(records, pair):
    """N_e minima from eq. (Ne example 1) with each method's K_min (S01 pair, S02 runs)."""
    design = _design_module()
    rows = []
    shares = regulation_shares(records)
    for m in METHODS:
        k01 = pair.get(m, {}).get("K_min")
        k02 = _min([s["K_min"] for s in shares if s["method"] == m])
        for sets, K, paper in (("S01", k01, 27), ("S02", k02, 98 if m == "independent" else 52)):
            row = dict(set=sets, method=m, K_min=K, paper_Ne_min=paper,
                       g=g_constant(max(abs(x) for x in X0_PAIR)), Ne_min=ne_minimum(K),
                       source="rtmhempc.sims.example1.ne_minimum")
            if design is not None and K:
                # rtmhempc.design's formula with its g = 3 x0max^3 (x0max = 0.8), same K
                row["Ne_min_design"] = design.ne_formula(1.0 / P0, QE, RE, A, 3 * 0.8 ** 3, K)
            rows.append(row)
    return rows


def _design_module():
    try:
        from rtmhempc import design  # noqa: F401
        return design
    except ImportError:
        return None


# -------------------------------------------------------------------- plots

def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


COLORS = dict(simultaneous="tab:blue", independent="tab:red")


def plot_pair(pair, path):
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for m, d in pair.items():
        ls = "--" if m == "simultaneous" else "-"
        for j, x in enumerate(d["x"]):
            axes[0].plot(np.arange(len(x)) * 0.1, x, ls, color=COLORS[m], lw=1.2,
                         label=f"{m}" if j == 0 else None)
        axes[1].plot(d["t"], d["diff"], ls, color=COLORS[m], label=f"|x1-x2| {m}")
        if d["bound"] is not None:
            axes[1].plot(d["t"], d["bound"], ":", color=COLORS[m], lw=2,
                         label=f"i-IOSS bound {m} (K={d['K_min']:.3f})")
        for j, e in enumerate(d["est_err"]):
            axes[2].semilogy(np.arange(len(e)) * 0.1, np.maximum(e, 1e-6), ls, color=COLORS[m],
                             lw=1, label=f"|x-x_hat| {m}" if j == 0 else None)
        if d["est_bound"][0] is not None:
            axes[2].semilogy(np.arange(len(d["est_bound"][0])) * 0.1, d["est_bound"][0], ":",
                             color=COLORS[m], lw=2, label=f"estimation bound {m}")
    axes[0].set_title("S01: x from x0 = +/-0.766, prior -2.5 (Ne=30, Nc=10)")
    axes[1].set_title("difference of the two trajectories and its i-IOSS bound")
    axes[2].set_title("estimation error and its bound (eq. example 1)")
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_mc(records, path):
    plt = _plt()
    ncs = sorted({r["Nc"] for r in records if r["kind"] == "mc"})
    fig, axes = plt.subplots(1, len(ncs), figsize=(6.5 * len(ncs), 4), squeeze=False)
    shares = {(s["method"], s["Nc"]): s for s in regulation_shares(records)}
    for ax, nc in zip(axes[0], ncs):
        for r in records:
            if r["kind"] != "mc" or r["Nc"] != nc:
                continue
            x = np.asarray(r["traj"]["x"], float)
            ax.plot(np.arange(len(x)) * 0.1, x, "--" if r["method"] == "simultaneous" else "-",
                    color=COLORS[r["method"]], lw=0.7, alpha=0.5)
        lab = ", ".join(f"{m}: {shares[(m, nc)]['regulated']}/{shares[(m, nc)]['runs']} regulated"
                        for m in METHODS if (m, nc) in shares)
        ax.set_title(f"S02, Ne=30, Nc={nc}\n{lab}", fontsize=9)
        ax.set_ylim(-1.0, DIVERGE_AT)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
        for m in METHODS:
            ax.plot([], [], color=COLORS[m], label=m)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_omega(curves, path):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for ax, sets in zip(axes, ("S01", "S02")):
        for m in METHODS:
            c = curves.get((sets, m))
            if not c:
                continue
            nc, om = zip(*c)
            ax.plot(nc, [np.nan if o is None else o for o in om], "o-", color=COLORS[m], label=m)
        ax.axhline(1.0 / DELTA, color="k", lw=0.7, ls=":", label="delta*omega = 1")
        ax.set_title(f"omega(Nc), {sets}, delta={DELTA}, Delta_c^w={DELTA_W}")
        ax.set_xlabel("Nc")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --------------------------------------------------------------------- main

def main(runs=100, mc_steps=MC_STEPS, pair_steps=PAIR_STEPS, omega_steps=OMEGA_STEPS, seed=0,
         out="out/example1", json_path=None, workers=None, scheduler=None, progress=True,
         grid=None, solver=None):
    """Run example 1; write records (JSON + CSV), plots, summary; return the summary.

    ``solver`` names the LTV controllers' QP solver (default: theirs, DAQP)."""
    kw = dict(mc_steps=mc_steps, pair_steps=pair_steps, omega_steps=omega_steps, seed=seed)
    kw.update(grid or {})
    tasks = [dict(t, solver=solver) for t in build_tasks(runs, **kw)]
    records = run_sweep(run_task, tasks, workers=workers, scheduler=scheduler, progress=progress,
                        desc="example1")
    records.sort(key=lambda r: (r["kind"], r["set"], r["method"], r.get("Nc", 0), r.get("run", 0)))
    os.makedirs(out, exist_ok=True)
    save_records(records, os.path.join(out, "records.json"), os.path.join(out, "records.csv"))
    config = dict(runs=runs, mc_steps=mc_steps, pair_steps=pair_steps, omega_steps=omega_steps,
                  seed=seed, Ts=0.1, Ne=NE, reg_rms=REG_RMS, diverge_at=DIVERGE_AT,
                  solver=solver or "default")
    return summarize(records, out, json_path, config)


def summarize(records, out, json_path=None, config=None):
    """Tables, plots and summary.json from the records (also from a saved records.json)."""
    pair = pair_analysis(records)
    shares = regulation_shares(records)
    curves = omega_curves(records)
    minima = ne_minima(records, pair)
    pngs = [plot_pair(pair, os.path.join(out, "example1_pair.png")),
            plot_mc(records, os.path.join(out, "example1_s02.png")),
            plot_omega(curves, os.path.join(out, "example1_omega.png"))]
    summary = dict(
        config=config or {},
        regulation=shares,
        Ne_minima=minima,
        design=design_rows(records),
        pair={m: dict(K_min=d["K_min"], bound_holds=d["bound_holds"],
                      max_diff_tail=float(np.nanmax(d["diff"][-20:])))
              for m, d in pair.items()},
        omega={f"{s} {m}": c for (s, m), c in curves.items()},
    )
    save_json(summary, os.path.join(out, "summary.json"))
    if json_path:
        save_json(dict(regulation=shares, Ne_minima=minima), json_path)
    return dict(records=records, summary=summary, pngs=pngs)


def format_summary(summary):
    """Markdown tables: S02 regulation shares, N_e minima, S01 pair."""
    lines = ["| method | Nc | regulated / runs | share | diverged | K_min |", "|---|---|---|---|---|---|"]
    for s in summary["regulation"]:
        k = f"{s['K_min']:.4f}" if s["K_min"] is not None else "-"
        lines.append(f"| {s['method']} | {s['Nc']} | {s['regulated']}/{s['runs']} | {s['share']:.2f} | "
                     f"{s['diverged']} | {k} |")
    lines += ["", "| set | method | K_min | N_e min, g=3x0^2 | N_e min, g=3x0^3 (design) | paper |",
              "|---|---|---|---|---|---|"]
    for r in summary["Ne_minima"]:
        k = f"{r['K_min']:.4f}" if r["K_min"] is not None else "-"
        lines.append(f"| {r['set']} | {r['method']} | {k} | {r['Ne_min']} | "
                     f"{r.get('Ne_min_design', '-')} | {r['paper_Ne_min']} |")
    if summary.get("design"):
        lines += ["", "| set | method | worst x0 | L | N_c (Theorem 1) | smallest Nc with omega<1 | note |",
                  "|---|---|---|---|---|---|---|"]
        for d in summary["design"]:
            L = f"{d['L']:.3f}" if d.get("L") is not None else "-"
            lines.append(f"| {d['set']} | {d['method']} | {d.get('x0')} | {L} | {d.get('Nc_formula')} | "
                         f"{d.get('Nc_simulated')} | {d.get('error') or ('box ' + str(d['x_box']) if d.get('x_box') else '')} |")
    lines += ["", "| S01 pair | K_min | |x1-x2| <= i-IOSS bound | max |x1-x2| last 2 s |",
              "|---|---|---|---|"]
    for m, d in summary["pair"].items():
        lines.append(f"| {m} | {d['K_min']:.4f} | {d['bound_holds']} | {d['max_diff_tail']:.4f} |")
    return "\n".join(lines)
