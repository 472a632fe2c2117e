"""The van der Pol controller as an FMU (FMI 2.0 co-simulation), run by FMPy in a closed loop
against the plant simulated in Python, beside the Python controller on the same measurements.

    PYTHONPATH=. python3 benchmarks/fmu_closed_loop.py [--steps 150] [--scheme simultaneous]
        [--png docs/img/fmu_vdp.png]

Generates the controller (Ne = Nc = 10, double, DAQP), exports ``vdp.fmu``, checks it with
FMPy's validator, then drives the plant (the model with output noise of standard deviation
0.02, seed 0) from x0 = (1.5, -1.0) with the FMU's input: per sample ``setReal(y)``,
``doStep(t_k, Ts)``, ``getReal(u)``. The Python controller of the scheme (the generated code's
solver and options) gets the same measurements. Prints the largest |u_FMU - u_Python| and
|x_hat_FMU - x_hat_Python|, the median doStep time, and writes the plot (docs/fmu.md).
"""
import argparse
import tempfile
import time
from pathlib import Path

import fmpy
import numpy as np
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

import rtmhempc as rm
from rtmhempc.codegen import target as ct

X0 = np.array([1.5, -1.0])


def closed_loop(path, problem, py, steps, noise=0.02, seed=0):
    """The FMU against the Python plant, ``py`` on the same measurements: a dict of arrays."""
    md = fmpy.read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    m, Ts = problem.model, problem.model.Ts
    vy = [vr[f"y[{i + 1}]"] for i in range(m.ny)]
    vu = [vr[f"u[{i + 1}]"] for i in range(m.nu)]
    vx = [vr[f"x_hat[{i + 1}]"] for i in range(m.nx)]
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="controller")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    rng = np.random.default_rng(seed)
    x, u = X0.copy(), np.zeros(m.nu)
    out = {k: [] for k in ("x", "y", "u", "x_hat", "u_py", "x_hat_py", "t_step")}
    for k in range(steps):
        y = np.asarray(m.output(x, u), float) + noise * rng.standard_normal(m.ny)
        fmu.setReal(vy, list(y))
        t0 = time.perf_counter()
        fmu.doStep(k * Ts, Ts)                     # u_k from y_k: applied on [t_k, t_k + Ts)
        out["t_step"].append(time.perf_counter() - t0)
        u = np.array(fmu.getReal(vu))
        for name, v in (("x", x), ("y", y), ("u", u), ("x_hat", fmu.getReal(vx)),
                        ("u_py", py.step(y)), ("x_hat_py", py.x_hat)):
            out[name].append(np.array(v, float))
        x = np.asarray(m.F(x, u), float).reshape(-1)
    fmu.terminate()
    fmu.freeInstance()
    return {k: np.array(v) for k, v in out.items()}


def plot(r, Ts, png):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(len(r["u"])) * Ts
    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for i, c in enumerate(("C0", "C1")):
        ax[0].plot(t, r["x"][:, i], c, lw=1.5, label=f"plant x{i + 1}")
        ax[0].plot(t, r["x_hat"][:, i], c + "--", lw=1, label=f"FMU x_hat{i + 1}")
    ax[0].plot(t, r["y"][:, 0], ".", color="0.6", ms=3, label="y (noisy)")
    ax[0].set_ylabel("state")
    ax[0].legend(ncol=3, fontsize=8)
    ax[1].step(t, r["u"][:, 0], where="post", lw=1.5, label="u from the FMU (FMPy)")
    ax[1].step(t, r["u_py"][:, 0], "--", where="post", lw=1, label="u of the Python controller")
    ax[1].set_ylabel("input")
    ax[1].legend(fontsize=8)
    ax[2].semilogy(t, np.maximum(np.abs(r["u"] - r["u_py"])[:, 0], 1e-17), ".", ms=3)
    ax[2].set_ylabel("|u_FMU - u_Python|")
    ax[2].set_xlabel("time [s]")
    fig.suptitle("van der Pol controller FMU in closed loop (FMI 2.0 co-simulation)")
    fig.tight_layout()
    Path(png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--scheme", choices=["simultaneous", "independent"], default="simultaneous")
    ap.add_argument("--png", default=None, help="write the plot here (e.g. docs/img/fmu_vdp.png)")
    a = ap.parse_args(argv)
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    with tempfile.TemporaryDirectory() as tmp:
        gen = rm.codegen.generate(p, Path(tmp) / "gen", prefix="vdp_", scheme=a.scheme,
                                  verbose=False)
        path = gen.export_fmu(Path(tmp) / "vdp.fmu")
        problems = validate_fmu(str(path))
        py, _ = ct._reference(p, np.zeros(2), gen.solver_options, gen.qp_solver, a.scheme)
        r = closed_loop(path, p, py, a.steps)
    print(f"validate_fmu: {problems}")
    print(f"{a.scheme}, {a.steps} steps: max |u_FMU - u_Python| "
          f"{np.max(np.abs(r['u'] - r['u_py'])):.3g}, max |x_hat_FMU - x_hat_Python| "
          f"{np.max(np.abs(r['x_hat'] - r['x_hat_py'])):.3g}, doStep median "
          f"{np.median(r['t_step']) * 1e3:.3f} ms, max {np.max(r['t_step']) * 1e3:.3f} ms")
    if a.png:
        plot(r, p.model.Ts, a.png)
        print(f"plot: {a.png}")


if __name__ == "__main__":
    main()
