"""Host per-step time: generated C (ctypes) vs Python SimultaneousController vs NLPController.

    python benchmarks/codegen_step_time.py [--example vdp|cubic] [--steps 200] [--nlp-steps 50]

All three are measured in one run on the same machine; prints a table and JSON.
"""
import argparse
import json
import tempfile

import rtmhempc as rm
from rtmhempc.codegen.report import example_problem, timing


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--example", choices=["vdp", "cubic"], default="vdp")
    ap.add_argument("--Ne", type=int, default=10)
    ap.add_argument("--Nc", type=int, default=10)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--nlp-steps", type=int, default=50)
    a = ap.parse_args()
    p, x0, prior = example_problem(a.example, a.Ne, a.Nc)
    with tempfile.TemporaryDirectory() as d:
        g = rm.codegen.generate(p, d, precision="double", prefix=f"{a.example}_", x_prior=prior)
        c = g.build()
        t = timing(p, c, x0, prior, a.steps, g.solver_options, a.nlp_steps, g.qp_solver)
    print(f"{a.example} Ne={a.Ne} Nc={a.Nc}: max |u_C - u_Py| = {t['max_abs_u_diff']:.3g}")
    for key, name in (("c_step_s", "C (ctypes)"), ("python_ltv_step_s", "Python LTV-QP"),
                      ("nlp_step_s", "NLP (IPOPT)")):
        if key in t:
            s = t[key]
            print(f"  {name:14s} median {s['median'] * 1e3:8.3f} ms  max {s['max'] * 1e3:8.3f} ms"
                  f"  (n={s['n']})")
    print(json.dumps(t, sort_keys=True))


if __name__ == "__main__":
    main()
