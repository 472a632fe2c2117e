"""The independent scheme in the generated C against its Python reference and against the
simultaneous C on the Cortex-M4F (QEMU).

    PYTHONPATH=. python3 benchmarks/codegen_independent.py [--steps 200] [--m4-steps 100]

Host: double and float C of ``generate(..., scheme="independent")`` against
``IndependentController`` over a closed loop (van der Pol Ne = Nc = 10 from (1, 0.5); the
3-state, 2-input plant of tests/data/my_plant.py; van der Pol with arrival="ekf", with the
closed-form worst case, with Ne = 0): the largest |u_C - u_Py|, |x_hat_C - x_hat_Py| and
|worst_case_w_C - worst_case_w_Py| (double: the plant driven by Python's
inputs; float: by the C's, and the final |x|). Cortex-M4F: float vdp, cortex-m4 defaults, the
replay of a Python closed loop of each scheme: flash, RAM (.data + .bss + worst stack),
instructions per step, largest input difference. Prints a table, then JSON.
"""
import argparse
import importlib.util
import json
import tempfile
from pathlib import Path

import numpy as np

import rtmhempc as rm
from rtmhempc.codegen import target as ct

ROOT = Path(__file__).resolve().parents[1]


def _my_plant():
    spec = importlib.util.spec_from_file_location("my_plant", ROOT / "tests" / "data" / "my_plant.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.make()


def cases():
    vdp = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    x0, xp = np.array([1.0, 0.5]), np.zeros(2)
    return [("vdp", vdp, x0, xp), ("my_plant", *_my_plant()),
            ("vdp ekf", vdp.replace(arrival="ekf"), x0, xp),
            ("vdp worst_case", rm.codegen.modes.with_modes(vdp, disturbance="worst_case"), x0, xp),
            ("vdp Ne=0", rm.examples.van_der_pol_problem(Ne=0, Nc=10), x0, xp)]


def host(d, label, p, x0, xp, precision, steps):
    g = rm.codegen.generate(p, d / "gen", precision=precision, prefix="ind_", scheme="independent",
                            verbose=False)
    c = g.build(build_dir=d / "build", x_prior=xp)
    py = rm.IndependentController(p, xp)
    x = np.array(x0, float)
    du = dx = dw = 0.0
    for _ in range(steps):
        y = np.asarray(p.model.h(x)).ravel()
        up, uc = py.step(y), c.step(y)
        du, dx = max(du, np.abs(up - uc).max()), max(dx, np.abs(py.x_hat - c.x_hat).max())
        dw = max(dw, np.abs(py.worst_case_w - c.worst_case_w).max())
        x = np.asarray(p.model.F(x, up if precision == "double" else uc)).ravel()
    return dict(case=label, precision=precision, max_du=float(du), max_dx=float(dx),
                max_dw=float(dw), final_abs_x=float(np.abs(x).max()))


def m4(d, scheme, steps):
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    g = rm.codegen.generate(p, d / "gen", precision="float", prefix="vdp_", scheme=scheme,
                            target="cortex-m4", verbose=False)
    cl = ct.record_closed_loop(p, [1.5, -1.0], [0.0, 0.0], steps, solver_options=g.solver_options,
                               scheme=scheme)
    res = ct.run_cortex_m4(ct.build_cortex_m4(g, d / "m4", cl.y))
    rep = res.report(cl.u)
    return dict(scheme=scheme, flash=res.flash_bytes, ram=res.ram_bytes,
                median=rep["instructions_per_step_median"], max=rep["instructions_per_step_max"],
                max_du=rep["max_abs_u_diff"], fallback=rep["fallback_steps"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--m4-steps", type=int, default=100)
    a = ap.parse_args()
    out = dict(host=[], m4=[])
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for i, (label, p, x0, xp) in enumerate(cases()):
            for prec in ("double", "float") if i < 2 else ("double",):
                r = host(tmp / f"h{i}{prec}", label, p, x0, xp, prec, a.steps)
                out["host"].append(r)
                print(f"{label:14s} {prec:6s} max|du| {r['max_du']:.2g}  max|dx_hat| "
                      f"{r['max_dx']:.2g}  max|dw| {r['max_dw']:.2g}  final |x| "
                      f"{r['final_abs_x']:.2g}")
        for scheme in ("simultaneous", "independent"):
            r = m4(tmp / f"m4{scheme}", scheme, a.m4_steps)
            out["m4"].append(r)
            print(f"M4F {scheme:12s} flash {r['flash']} B, RAM {r['ram']} B, instructions/step "
                  f"median {r['median']:.0f} max {r['max']}, max|du| {r['max_du']:.2g}, "
                  f"fallbacks {r['fallback']}")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
