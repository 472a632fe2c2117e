"""Cortex-M4F size and instruction counts of the generated C per problem mode (QEMU).

    PYTHONPATH=. python3 benchmarks/codegen_modes_m4.py [--steps 100]

Float van der Pol, Ne = Nc = 10, cortex-m4 defaults: arrival fixed / adaptive (P0 = 1e-2),
disturbance none / worst_case (Qwc = 2 x the concavity bound at the reference). Each firmware
replays the measurements of a Python closed loop (``SimultaneousController`` with the generated
code's QP solver and settings)
under qemu-system-arm; prints flash, RAM (.data + .bss + worst stack), instructions per step
and the largest input difference to Python, then JSON.
"""
import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

import rtmhempc as rm
from rtmhempc.codegen import target as ct
from rtmhempc.worstcase import concavity


def modes():
    """(label, Problem keyword arguments) of the measured configurations."""
    base = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    _, G, _ = concavity(base.replace(disturbance="worst_case", Qwc=1e9))
    wc = dict(disturbance="worst_case", Qwc=2.0 * np.linalg.eigvalsh(G.T @ G).max())
    ad = dict(arrival="adaptive", P0=1e-2)
    return [("fixed, none", {}), ("adaptive", ad), ("worst_case", wc),
            ("adaptive + worst_case", dict(ad, **wc))]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100)
    a = ap.parse_args()
    rows = {}
    with tempfile.TemporaryDirectory() as d:
        for i, (label, kw) in enumerate(modes()):
            p = rm.examples.van_der_pol_problem(Ne=10, Nc=10, **kw)
            g = rm.codegen.generate(p, Path(d) / f"m{i}", precision="float", prefix="vdp_",
                                    target="cortex-m4")
            cl = ct.record_closed_loop(p, [1.5, -1.0], [0.0, 0.0], a.steps,
                                       solver_options=g.solver_options, solver=g.qp_solver)
            res = ct.build_cortex_m4(g, Path(d) / f"m{i}" / "m4", cl.y)
            ct.run_cortex_m4(res, 1, "float")
            r = res.report(cl.u)
            rows[label] = r
            print(f"{label:22s} flash {r['flash_bytes']:6d} B  RAM {r['ram_bytes']:6d} B  "
                  f"instr/step median {r['instructions_per_step_median']:9.0f}  "
                  f"max {r['instructions_per_step_max']:9d}  fallback {r['fallback_steps']}  "
                  f"max|du| {r['max_abs_u_diff']:.2e}")
    print(json.dumps(rows, sort_keys=True))


if __name__ == "__main__":
    main()
