"""The figure and table of docs/estimation.md: the batch reactor (Haseltine & Rawlings 2005;
Rawlings & Mayne 2009, Example 4.27), EKF against MHE, unconstrained against x >= 0.

Ts 0.25, 80 samples, sigma_w 0.001, sigma_v 0.25, prior (1, 0, 4), P0 = 0.5^2 I, true start
(0.5, 0.05, 0) (rtmhempc.examples.batch_reactor_*); one noise realisation (seed 0). Estimators:
Ne = 0 with arrival="ekf" is the EKF; Ne = 10 with arrival="ekf" the MHE; each with and without
x >= 0. Prints mean |x_hat - x| over k >= 20 and the largest over k >= 40; with --c, the generated
C estimator's largest difference to the Python one.

    PYTHONPATH=. python3 sims/batch_reactor.py [--plot docs/img/estimation_batch_reactor.png] [--c]
"""
import argparse
import tempfile

import numpy as np

import rtmhempc as rm

CASES = (("EKF", dict(Ne=0, constrained=False)), ("EKF, x >= 0", dict(Ne=0)),
         ("MHE Ne = 10", dict(constrained=False)), ("MHE Ne = 10, x >= 0", dict()))


def run(steps=80, seed=0):
    """``(X, {name: X_hat})`` of the four estimators on one realisation."""
    X, Y = rm.examples.batch_reactor_data(steps, seed=seed)
    out = {}
    for name, kw in CASES:
        p, _, xp = rm.examples.batch_reactor_case(**kw)
        est = rm.Estimator(p, xp)
        out[name] = np.array([est.step(y) for y in Y])
    return X, Y, out


def c_difference(Y):
    """Largest |x_hat_C - x_hat_Py| of the generated double estimator (constrained MHE)."""
    p, _, xp = rm.examples.batch_reactor_case()
    with tempfile.TemporaryDirectory() as d:
        c = rm.codegen.generate(p, d, prefix="brdoc_", x_prior=xp, verbose=False).build()
        py = rm.Estimator(p, xp)
        return max(float(np.abs(c.step(y) - py.step(y)).max()) for y in Y)


def plot(X, XH, path, Ts=0.25):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = Ts * np.arange(len(X))
    fig, ax = plt.subplots(1, 3, figsize=(11, 3.4), sharex=True)
    styles = {"EKF": "C3--", "EKF, x >= 0": "C1:", "MHE Ne = 10": "C0-.", "MHE Ne = 10, x >= 0": "C2-"}
    for i, name in enumerate(("c_A", "c_B", "c_C")):
        ax[i].plot(t, X[:, i], "k", lw=2, label="true")
        for case, XHc in XH.items():
            ax[i].plot(t, XHc[:, i], styles[case], lw=1.3, label=case)
        ax[i].set_title(f"${name}$")
        ax[i].set_xlabel("t")
        ax[i].axhline(0, color="0.6", lw=0.6)
        ax[i].grid(True, alpha=0.3)
    ax[0].legend(fontsize=7)
    fig.suptitle("batch reactor (Haseltine & Rawlings 2005): EKF vs MHE, constrained vs not",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plot", help="write the figure here")
    ap.add_argument("--c", action="store_true", help="also compare the generated C estimator")
    a = ap.parse_args(argv)
    X, Y, XH = run()
    print(f"{'estimator':<22}{'mean |e|, k>=20':>16}{'max |e|, k>=40':>16}{'min x_hat':>11}")
    for name, XHc in XH.items():
        e = np.abs(XHc - X)
        print(f"{name:<22}{e[20:].mean():>16.4f}{e[40:].max():>16.4f}{XHc.min():>11.3f}")
    if a.c:
        print(f"generated C (double) vs Python, constrained MHE: max |dx_hat| = {c_difference(Y):.2g}")
    if a.plot:
        plot(X, XH, a.plot)


if __name__ == "__main__":
    main()
