"""The numbers of docs/tuning.md: weighing Psi_E against Psi_C, phi, substeps, horizons.

    python3 benchmarks/tuning.py [--quick] [--json out/tuning.json]

1. Weights (a 4-state cart-pole, Ts = 0.05 s, Ne = 10, Nc = 15, bounds on every state,
   |u| and |du|): the simultaneous and the independent controller with Qe = Re = 1e3 against
   Qc = diag(10, 40, 0.5, 0.5) at phi = 0.85, then with Qe and Re multiplied by 100, then a few
   values of phi and of Qe = Re; then Ne = 2..20 at the working weights; closed-loop MSE, softened/fallback steps, the largest |pole angle|, the
   estimation error and the condition number of the condensed Hessian.
2. Substeps: the RK4 map of a 10 ms first-order lag sampled at 0.1 s, 1..10 substeps, against
   the exact exponential.
3. Horizons: ``rtmhempc.design.control_horizon`` on the cart-pole (L_i, omega(N_c), the formula's
   N_c and the smallest N_c with delta * omega < 1).

Prints a table per part; ``--json`` writes every figure. ``--quick`` shortens the runs (a smoke
test of the script, not the page's numbers).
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
from rtmhempc import design  # noqa: E402

TS, NE, NC = 0.05, 10, 15
QC = np.diag([10.0, 40.0, 0.5, 0.5])
X0 = np.array([0.0, 0.2, 0.0, 0.0])        # a 0.2 rad tilt; the estimator starts at rest upright
NOISE = 0.005                              # U(-0.005, 0.005) on both outputs (m, rad)
SOLVER = None                              # the controllers' default QP solver unless --solver


def cart_pole_problem(Qe=1e3, Re=1e3, phi=0.85, Nc=NC, Ne=NE, **kw):
    """``rm.examples.cart_pole_model`` regulated to the upright with the weights of this page.

    Qc = diag(10, 40, 0.5, 0.5), Rc = 0.05, S by DARE, P0 = 1 and the estimation weights given
    (``rm.examples.cart_pole_problem`` has the same bounds and control weights, Qe = Re = 1e5).
    """
    args = dict(P0=1.0, Qe=Qe, Re=Re, Qc=QC, Rc=0.05, S="dare",
                x_bounds=([-1.5, -0.6, -3.0, -6.0], [1.5, 0.6, 3.0, 6.0]),
                u_bounds=(-10.0, 10.0), du_bounds=(-4.0, 4.0))
    args.update(kw)
    return rm.Problem(rm.examples.cart_pole_model(TS), Ne, Nc, phi, **args)


def _record_hessians(ctrl):
    """Wrap the controller's condenser(s) so that every built QP's Hessian condition is kept."""
    conds = []
    solvers = [ctrl.solver] if hasattr(ctrl, "solver") else [ctrl.mhe, ctrl.mpc]
    for s in solvers:
        build = s.cond.build

        def wrapped(*a, _build=build, **k):
            qp = _build(*a, **k)
            if np.isfinite(qp.H).all():
                conds.append(float(np.linalg.cond(qp.H)))
            return qp
        s.cond.build = wrapped
    return conds


def run_case(name, problem, controller, steps, seed=0):
    """One closed loop; the figures the tuning page quotes."""
    cls = {"simultaneous": rm.SimultaneousController, "independent": rm.IndependentController}[controller]
    ctrl = cls(problem, x_prior=np.zeros(4), **({"solver": SOLVER} if SOLVER else {}))
    conds = _record_hessians(ctrl)
    t0 = time.perf_counter()
    r = rm.closed_loop(ctrl, X0, steps, v=rm.sim.uniform_noise(-NOISE, NOISE), seed=seed)
    status = [i.status for i in r.info]
    finite = np.isfinite(r.x).all()
    return {"case": name, "controller": controller, "phi": problem.phi,
            "Qe": float(problem.Qe[0, 0]), "Re": float(problem.Re[0, 0]), "steps": steps,
            "mse": r.mse if finite else float("inf"),
            "estimation_mse": r.estimation_mse if finite else float("inf"),
            "max_abs_theta": float(np.max(np.abs(r.x[:, 1]))),
            "final_abs_x": float(np.max(np.abs(r.x[-1]))),
            "softened": status.count("softened"), "fallback": status.count("fallback"),
            "cond_H_median": float(np.median(conds)) if conds else float("nan"),
            "cond_H_max": float(np.max(conds)) if conds else float("nan"),
            "seconds": time.perf_counter() - t0}


def ratio(problem):
    """phi min(Qe, Re) / ((1 - phi) max Qc): how much the estimate outweighs the control cost."""
    e = min(np.linalg.eigvalsh(problem.Qe).min(), np.linalg.eigvalsh(problem.Re).min())
    c = np.linalg.eigvalsh(problem.Qc).max()
    return float(problem.phi * e / ((1 - problem.phi) * c)) if problem.phi < 1 else float("inf")


def weights(steps):
    rows = []
    for name, scale in (("Qe = Re = 1e3", 1.0), ("Qe = Re = 1e5 (x100)", 100.0)):
        p = cart_pole_problem(Qe=1e3 * scale, Re=1e3 * scale)
        for c in ("simultaneous", "independent"):
            rows.append(run_case(name, p, c, steps))
    for phi in (0.5, 0.95, 0.99):
        rows.append(run_case("Qe = Re = 1e3", cart_pole_problem(phi=phi), "simultaneous", steps))
    for q in (2e3, 3e3, 5e3, 1e4):
        rows.append(run_case(f"Qe = Re = {q:.0e}", cart_pole_problem(Qe=q, Re=q), "simultaneous", steps))
    for r in rows:
        r["ratio"] = ratio(cart_pole_problem(Qe=r["Qe"], Re=r["Re"], phi=r["phi"]))
    return rows


def windows(steps):
    """The estimation window Ne at the working weights (Qe = Re = 1e5, phi = 0.85)."""
    rows = []
    for ne in (2, 5, 10, 20):
        r = run_case(f"Ne = {ne}", cart_pole_problem(Qe=1e5, Re=1e5, Ne=ne), "simultaneous", steps)
        r["Ne"] = ne
        r["ratio"] = ratio(cart_pole_problem(Qe=1e5, Re=1e5))
        rows.append(r)
    return rows


def substeps(tau=0.01, Ts=0.1):
    """RK4 one-sample map of dx/dt = (u - x)/tau against exp(-Ts/tau)."""
    exact = float(np.exp(-Ts / tau))
    rows = []
    for n in (1, 2, 3, 4, 5, 10):
        m = rm.Model(lambda x, u: (u - x) / tau, lambda x: x, 1, 1, 1, Ts=Ts, substeps=n, name="lag")
        a = float(np.asarray(m.F([1.0], [0.0])).ravel()[0])
        rows.append({"substeps": n, "h_over_tau": Ts / n / tau, "F(1, 0)": a, "exact": exact,
                     "stable": abs(a) < 1})
    return rows


def horizons(n_max, steps):
    def make(Nc, Ne=NE, **kw):
        return cart_pole_problem(Qe=1e5, Re=1e5, Nc=Nc, Ne=Ne, **kw)
    d = design.control_horizon(make, X0, np.zeros(4), "simultaneous", N_max=n_max, steps=steps,
                               v=rm.sim.uniform_noise(-NOISE, NOISE))
    return {"L": d.L, "Nc_formula": d.Nc, "Nc_simulated": d.Nc_simulated, "omega": d.omega,
            "L_i": d.L_i, "diverged": d.diverged, "fallbacks": d.fallbacks}


def _print_weights(rows):
    print(f"{'case':<22}{'controller':<14}{'phi':>5}{'ratio':>9}{'MSE':>10}{'est MSE':>10}{'max|th|':>8}"
          f"{'soft':>6}{'fallb':>6}{'cond(H) med':>13}")
    for r in rows:
        print(f"{r['case']:<22}{r['controller']:<14}{r['phi']:>5.2f}{r.get('ratio', np.nan):>9.3g}{r['mse']:>10.4g}"
              f"{r['estimation_mse']:>10.3g}{r['max_abs_theta']:>8.3f}{r['softened']:>6d}"
              f"{r['fallback']:>6d}{r['cond_H_median']:>13.3g}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    ap.add_argument("--json", help="write all figures to this file")
    ap.add_argument("--solver", help="QP solver of the closed loops (default: the controllers' default)")
    a = ap.parse_args(argv)
    global SOLVER
    SOLVER = a.solver
    steps = 20 if a.quick else 150
    import inspect
    solver = a.solver or inspect.signature(rm.SimultaneousController).parameters["solver"].default
    res = {"solver": solver, "weights": weights(steps), "windows": windows(steps), "substeps": substeps()}
    res["horizons"] = horizons(3 if a.quick else 30, 5 if a.quick else 20)
    print("1. weights: cart-pole, Ts = 0.05 s, Ne = 10, Nc = 15, x0 = (0, 0.2, 0, 0), prior 0,"
          f" {steps} samples, output noise U(+-{NOISE}), QP solver {solver}")
    _print_weights(res["weights"])
    print("\n   estimation window (Qe = Re = 1e5, phi = 0.85, simultaneous)")
    _print_weights(res["windows"])
    print("\n2. substeps: RK4 map of a 10 ms lag at Ts = 0.1 s (exact exp(-10) = 4.5e-5)")
    for r in res["substeps"]:
        print(f"  substeps {r['substeps']:>2}  h/tau {r['h_over_tau']:>5.2f}  F(1,0) = {r['F(1, 0)']:>10.4g}"
              f"  {'stable' if r['stable'] else 'UNSTABLE'}")
    h = res["horizons"]
    print(f"\n3. horizons (design.control_horizon, simultaneous, Qe = Re = 1e5): L = {h['L']:.4g}, "
          f"formula N_c = {h['Nc_formula']}, smallest N_c with omega < 1: {h['Nc_simulated']}, "
          f"diverged at N_c = {h['diverged']}")
    print("   omega(N_c) =", ", ".join(f"{i}: {o:.3g}" for i, o in enumerate(h["omega"]) if i))
    if a.json:
        os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1, sort_keys=True, default=float)
    return res


if __name__ == "__main__":
    main()
