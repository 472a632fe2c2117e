"""The figures of docs/tracking.md: run-time set points and the input-rate weight.

1. van der Pol (eps = 1, the paper's weights, Ne = Nc = 10): the x2 set point goes 0 -> 0.5 -> -0.5
   (x_ref = (0, r), u_ref = 2 r) at samples 0, 100, 200, changed at run time in the simultaneous,
   independent and NLP controllers and the generated C (double, OSQP at eps 1e-9, against the
   Python controller on OSQP with the same settings). Noise of the paper's widths centred on zero:
   w ~ U(-0.125, 0.125) (rate, x Ts per sample), v ~ U(-0.0125, 0.0125), seed 0; with the paper's
   non-zero mean, x2' = 2 x1 + w2 holds x1 at -mean(w2)/2 at rest, so only x2 reaches its
   reference (reported as well).
2. do-mpc's CSTR, scaled (``rm.examples.cstr_problem``): C_b to 0.6, v ~ U(-0.005, 0.005), 100
   samples, with and without ``Rd = (10, 10)``: total variation of the applied inputs and the mean
   |C_b - 0.6|.

    PYTHONPATH=. python3 sims/tracking.py [--json out.json] [--plot-dir docs/img] [--no-c]
"""
import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

import rtmhempc as rm
from rtmhempc.sim import uniform_noise

SEGMENTS, SEG_LEN = (0.0, 0.5, -0.5), 100
TIGHT = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=4000)


def schedule():
    return {i * SEG_LEN: dict(x_ref=[0.0, r], u_ref=[2.0 * r]) for i, r in enumerate(SEGMENTS)}


def segment_errors(run, last=30):
    """mean |x - x_ref| over the last ``last`` samples of each segment: all states, and per state."""
    e = np.abs(run.reference_error)
    seg = [e[(s + 1) * SEG_LEN - last:(s + 1) * SEG_LEN] for s in range(len(SEGMENTS))]
    return [float(a.mean()) for a in seg], [a.mean(0).tolist() for a in seg]


def vdp_runs(with_c=True):
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=10, Nc=10)
    steps = SEG_LEN * len(SEGMENTS)
    out, runs = {}, {}
    for noise, (w, v) in (("zero_mean", (uniform_noise(-0.125, 0.125), uniform_noise(-0.0125, 0.0125))),
                          ("paper", (uniform_noise(0.0, 0.25), uniform_noise(0.0, 0.025)))):
        ctrls = {m: rm.nlp.make_controller(m, p, [0.0, 0.0]) for m in rm.nlp.METHODS}
        if with_c and noise == "zero_mean":
            ctrls["python_osqp"] = rm.SimultaneousController(p, [0.0, 0.0], solver="osqp",
                                                             solver_options=TIGHT)
            g = rm.codegen.generate(p, Path(tempfile.mkdtemp(prefix="rtm_track_")) / "gen",
                                    prefix="vdpt_", solver_options=TIGHT)
            ctrls["c"] = g.build()
        for name, c in ctrls.items():
            r = rm.closed_loop(c, [0.0, 0.0], steps, w=w, v=v, seed=0, references=schedule())
            runs[(noise, name)] = r
            tot, per = segment_errors(r)
            out[f"{noise}/{name}"] = dict(segment_error=tot, segment_error_per_state=per,
                                          fallbacks=sum(i.status != "ok" for i in r.info))
    if with_c:
        a, b = runs[("zero_mean", "c")], runs[("zero_mean", "python_osqp")]
        out["c_vs_python_max_abs_du"] = float(np.max(np.abs(a.u - b.u)))
    return out, runs


def cstr_runs():
    out, runs = {}, {}
    x0, u0 = rm.examples.CSTR_X0, rm.examples.CSTR_U0
    for label, Rd in (("no_Rd", None), ("Rd_10", [10.0, 10.0])):
        for method in ("simultaneous", "independent", "nlp"):
            p = rm.examples.cstr_problem(Rd=Rd)
            c = rm.nlp.make_controller(method, p, x0, u_prev=u0)
            r = rm.closed_loop(c, x0, 100, v=uniform_noise(-0.005, 0.005), seed=0)
            runs[(label, method)] = r
            tv = np.abs(np.diff(r.u, axis=0)).sum(0)
            out[f"{label}/{method}"] = dict(total_variation=float(tv.sum()), tv_per_input=tv.tolist(),
                                            mean_abs_cb_error=float(np.abs(r.x[1:, 1] - 0.6).mean()))
    return out, runs


def plot(vdp, cstr, plot_dir):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_dir = Path(plot_dir)
    fig, ax = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for name in ("simultaneous", "independent", "nlp", "c"):
        r = vdp.get(("zero_mean", name))
        if r is None:
            continue
        ax[0].plot(r.t[:-1], r.x[:-1, 0], label=name)
        ax[1].plot(r.t[:-1], r.x[:-1, 1], label=name)
        ax[2].step(r.t[:-1], r.u[:, 0], where="post", label=name)
    r = vdp[("zero_mean", "simultaneous")]
    ax[0].plot(r.t[:-1], r.x_ref[:, 0], "k--", lw=0.8, label="x_ref")
    ax[1].plot(r.t[:-1], r.x_ref[:, 1], "k--", lw=0.8, label="x_ref")
    for a, lab in zip(ax, ("x1", "x2", "u")):
        a.set_ylabel(lab)
        a.grid(True, alpha=0.3)
    ax[0].legend(fontsize=7, ncol=5)
    ax[2].set_xlabel("t [s]")
    ax[0].set_title("van der Pol: x2 set point 0 -> 0.5 -> -0.5 changed at run time")
    fig.tight_layout()
    fig.savefig(plot_dir / "tracking_vdp.png", dpi=100)
    plt.close(fig)
    fig, ax = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for label in ("no_Rd", "Rd_10"):
        r = cstr[(label, "simultaneous")]
        ax[0].plot(r.t[1:], r.x[1:, 1], label=label)
        ax[1].step(r.t[:-1], r.u[:, 0], where="post", label=label)
        ax[2].step(r.t[:-1], r.u[:, 1], where="post", label=label)
    ax[0].axhline(0.6, color="k", ls="--", lw=0.8)
    for a, lab in zip(ax, ("C_b [mol/l]", "F / 100 [1/h]", "Q_dot / 1e4 [kJ/h]")):
        a.set_ylabel(lab)
        a.grid(True, alpha=0.3)
    ax[0].legend(fontsize=8)
    ax[2].set_xlabel("t [h]")
    ax[0].set_title("CSTR (do-mpc, scaled): input-rate weight Rd = (10, 10)")
    fig.tight_layout()
    fig.savefig(plot_dir / "tracking_cstr.png", dpi=100)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default=None)
    ap.add_argument("--plot-dir", default=None)
    ap.add_argument("--no-c", action="store_true")
    a = ap.parse_args()
    v, vr = vdp_runs(not a.no_c)
    c, cr = cstr_runs()
    res = dict(vdp=v, cstr=c)
    print(json.dumps(res, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1, sort_keys=True) + "\n")
    if a.plot_dir:
        plot(vr, cr, a.plot_dir)


if __name__ == "__main__":
    main()
