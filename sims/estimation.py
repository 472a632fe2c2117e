"""The figures of docs/tracking.md: estimated parameters and offset-free tracking.

1. van der Pol with eps as theta (true 1.0, prior 0.5, P0_theta = 1, in [0, 3]; rm.examples'
   weights, Ne = Nc = 10), v ~ U(-0.0125, 0.0125): x2 follows 0.8 sin(pi t) (a trajectory given
   at every sample) or set points +-1 switched every 10 samples; theta_hat at sample 100 and its
   largest error over samples 50..99, for the simultaneous scheme at several phi and arrival laws,
   the independent scheme, the NLP and the generated C (double, float).
2. The second-order plant x1' = x2, x2' = -x1 - 0.6 x2 + b u with a 20 % input-gain error
   (b = 0.8 in the plant, 1 in the model) and a constant input disturbance 0.3, set point
   x1 = 1: mean error over the last 50 of 200 samples with and without ``offset_free``.

The set-ups are those of tests/test_theta.py and tests/test_offset_free.py.

    PYTHONPATH=. python3 sims/estimation.py [--json out.json] [--no-c] [--plot-dir docs/img]
"""
import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

import rtmhempc as rm

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import test_offset_free as OF  # noqa: E402
import test_theta as TH  # noqa: E402


def square_reference(k):
    """x2 set point +-1, switched every 10 samples (x_ref = (0, r), u_ref = 2 r)."""
    r = 1.0 if (k // 10) % 2 == 0 else -1.0
    return [0.0, r], [2 * r]


def theta_table(with_c=True):
    """theta_hat at sample 100 and max |theta_hat - 1| over samples 50..99."""
    rows, curves = {}, {}

    def record(name, th):
        rows[name] = (float(th[-1]), float(np.abs(th[50:] - TH.EPS_TRUE).max()))

    for ref_name, ref in (("sine", TH.sine_reference), ("steps", square_reference)):
        for phi in (0.85, 0.99, 0.999):
            for arrival in ("fixed", "ekf"):
                th, _ = TH.run(rm.SimultaneousController(TH.vdp_theta_problem(phi, arrival),
                                                         [0, 0]), reference=ref)
                record(f"{ref_name}: simultaneous phi={phi} {arrival}", th)
                if phi == 0.85 and arrival == "ekf":
                    curves[f"simultaneous, {ref_name}"] = th
        th, _ = TH.run(rm.IndependentController(TH.vdp_theta_problem(), [0, 0]), reference=ref)
        record(f"{ref_name}: independent ekf", th)
        if ref_name == "sine":
            curves["independent, sine"] = th
    th, _ = TH.run(rm.NLPController(TH.vdp_theta_problem(), [0, 0]))
    record("sine: nlp phi=0.85 ekf", th)
    th_py, u_py = TH.run(rm.SimultaneousController(TH.vdp_theta_problem(), [0, 0]))
    if with_c:
        with tempfile.TemporaryDirectory() as tmp:
            for prec in ("double", "float"):
                g = rm.codegen.generate(TH.vdp_theta_problem(), Path(tmp) / prec, precision=prec,
                                        prefix="vdpth_", verbose=False)
                th_c, u_c = TH.run(g.build())
                record(f"sine: C {prec} phi=0.85 ekf", th_c)
                rows[f"C {prec}: max |u_C - u_Python|, |theta_C - theta_Python|"] = (
                    float(np.abs(u_c - u_py).max()), float(np.abs(th_c - th_py).max()))
    return rows, curves


def offset_table(with_c=True):
    rows, curves = {}, {}
    for name, cls in (("simultaneous", rm.SimultaneousController),
                      ("independent", rm.IndependentController), ("nlp", rm.NLPController)):
        for of in ("input", None, "output"):
            kw = dict(P0_d=0.01, Q_d=1e4) if (of == "output" and name != "independent") else {}
            X, _ = OF.run(cls(OF.problem(offset_free=of, **kw), [0.0, 0.0]))
            rows[f"{name} offset_free={of}{' slow d' if kw else ''}"] = OF.offset(X)
            if name == "simultaneous" and of != "output":
                curves[f"offset_free={of}"] = X
    if with_c:
        _, u_py = OF.run(rm.SimultaneousController(OF.problem(), [0.0, 0.0]))
        with tempfile.TemporaryDirectory() as tmp:
            for prec in ("double", "float"):
                g = rm.codegen.generate(OF.problem(), Path(tmp) / prec, precision=prec,
                                        prefix="osc_", verbose=False)
                X, u_c = OF.run(g.build())
                rows[f"C {prec} offset_free=input"] = OF.offset(X)
                rows[f"C {prec}: max |u_C - u_Python|"] = float(np.abs(u_c - u_py).max())
    return rows, curves


def plot(theta_curves, offset_curves, out_dir):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.2))
    for k, v in theta_curves.items():
        ax[0].plot(v, label=k, lw=1.2)
    ax[0].axhline(TH.EPS_TRUE, color="k", lw=0.8, ls="--")
    ax[0].set(xlabel="sample", ylabel="theta_hat (eps)", title="van der Pol: eps estimated")
    ax[0].legend(fontsize=8)
    for k, v in offset_curves.items():
        ax[1].plot(v, label=k)
    ax[1].axhline(OF.R, color="k", lw=0.8, ls="--")
    ax[1].set(xlabel="sample", ylabel="x1", title="gain error + input disturbance")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    fig.savefig(Path(out_dir) / "estimation.png", dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    ap.add_argument("--no-c", action="store_true")
    ap.add_argument("--plot-dir")
    a = ap.parse_args(argv)
    th, thc = theta_table(not a.no_c)
    of, ofc = offset_table(not a.no_c)
    for title, rows in (("theta_hat at 100, max |theta_hat - 1| over 50..99 (true 1, prior 0.5)",
                         th), ("mean x1 - 1 over the last 50 of 200 samples", of)):
        print(title)
        for k, v in rows.items():
            v = v if isinstance(v, tuple) else (v,)
            print(f"  {k:60s} " + "  ".join(f"{e: .4g}" for e in v))
    if a.json:
        Path(a.json).write_text(json.dumps(dict(theta=th, offset=of), indent=1))
    if a.plot_dir:
        plot(thc, ofc, a.plot_dir)


if __name__ == "__main__":
    main()
