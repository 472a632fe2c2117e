"""Dense (DAQP) against structured (Riccati) path: generated C step time, iterations, static RAM.

    python benchmarks/structured.py [--steps 100] [--cases rm,quad12] [--ram] [--python]

1. Per case, one generated C tree per path (double, host), the same closed loop (the Python
   plant, the C controller): the C step's median / max time (``last.solve_time``, the whole C
   step), the iterations (max, and how many steps ran the solver past the unconstrained
   shortcut) and the static RAM the generator estimates (host double, and Cortex-M4F float).
2. ``--ram``: the 12-state plant's M4F float RAM estimate against Ne = Nc in {10, 20, 40} per
   path, and the ratio per doubling.
3. ``--python``: the same loops in Python (``solver="daqp"`` and ``"riccati"``): step times
   and the largest difference of the inputs.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "data"))

import rtmhempc as rm  # noqa: E402
from rtmhempc.codegen.size import estimate  # noqa: E402


def cases():
    import quadrotor12

    vdp = rm.examples.van_der_pol_problem()
    return {"vdp": (vdp, np.array([1.5, -1.0]), np.zeros(2)),
            "cart-pole": rm.examples.cart_pole_case(),
            "cart-pole Nc 60": rm.examples.cart_pole_case(Nc=60),
            "rm": rm.examples.rotating_masses_case(),
            "quad12": quadrotor12.make()}


def c_loop(problem, x0, xp, qp_solver, steps, tmp, tag):
    gen = rm.codegen.generate(problem, Path(tmp) / tag, precision="double", prefix=f"b{tag}_",
                              x_prior=xp, qp_solver=qp_solver, verbose=False)
    c = gen.build()
    c.reset(xp, None)
    cl = rm.closed_loop(c, x0, steps)
    t = np.array([i.solve_time for i in cl.info[1:]]) * 1e3
    its = np.array([i.iterations for i in cl.info])
    ok = sum(i.status == "ok" for i in cl.info)
    m4 = rm.codegen.generate(problem, Path(tmp) / f"{tag}_m4", precision="float",
                             prefix=f"b{tag}m_", x_prior=xp, qp_solver=qp_solver,
                             target="cortex-m4", verbose=False)
    return dict(median=float(np.median(t)), max=float(t.max()), it_max=int(its.max()),
                solver_steps=int((its > 0).sum()), ok=ok, steps=steps,
                ram_host=gen.sizes.ram_bytes, ram_m4=estimate(m4, "cortex-m4").ram_bytes,
                u=cl.u)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--cases", default="rm,quad12")
    ap.add_argument("--ram", action="store_true")
    ap.add_argument("--python", action="store_true")
    a = ap.parse_args(argv)
    allc = cases()
    print("| case | path | C step median / max [ms] | iterations max | solver steps | ok | "
          "static RAM host double / M4F float [KB] |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.cases.split(","):
            p, x0, xp = allc[name]
            res = {}
            for qp in ("daqp", "riccati"):
                tag = f"{name.replace(' ', '').replace('-', '')}{qp[0]}"
                try:
                    r = c_loop(p, x0, xp, qp, a.steps, tmp, tag)
                except ValueError as exc:       # the dense path refuses the problem
                    print(f"| {name} | {qp} | refused: {str(exc)[:60]}... | | | | |")
                    continue
                res[qp] = r
                print(f"| {name} | {qp} | {r['median']:.3f} / {r['max']:.3f} | {r['it_max']} | "
                      f"{r['solver_steps']}/{r['steps']} | {r['ok']}/{r['steps']} | "
                      f"{r['ram_host'] / 1e3:.1f} / {r['ram_m4'] / 1e3:.1f} |", flush=True)
            if len(res) == 2:
                print(f"|  | max abs u diff (C dense vs C structured) | "
                      f"{np.abs(res['daqp']['u'] - res['riccati']['u']).max():.2e} | | | | |")
            if a.python:
                for s in ("daqp", "riccati"):
                    c = rm.SimultaneousController(p, xp, solver=s)
                    t0 = time.perf_counter()
                    cl = rm.closed_loop(c, x0, a.steps)
                    t = np.array([i.step_time for i in cl.info]) * 1e3
                    print(f"|  | Python {s} | {np.median(t):.3f} / {t.max():.3f} | "
                          f"{max(i.iterations for i in cl.info)} | | | "
                          f"({time.perf_counter() - t0:.1f} s) |", flush=True)
        if a.ram:
            import quadrotor12

            print("\n| path | Ne = Nc | M4F float RAM estimate [KB] | ratio per doubling |")
            print("|---|---|---|---|")
            for qp in ("daqp", "riccati"):
                prev = None
                for N in (10, 20, 40):
                    p, _, xp = quadrotor12.make(Ne=N, Nc=N)
                    g = rm.codegen.generate(p, Path(tmp) / f"ram{qp}{N}", precision="float",
                                            prefix=f"r{qp[0]}{N}_", x_prior=xp, qp_solver=qp,
                                            target="cortex-m4", verbose=False)
                    ram = estimate(g, "cortex-m4").ram_bytes
                    ratio = "" if prev is None else f"{ram / prev:.2f}"
                    print(f"| {qp} | {N} | {ram / 1e3:.1f} | {ratio} |", flush=True)
                    prev = ram


if __name__ == "__main__":
    main()
