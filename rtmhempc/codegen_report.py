"""``rtmhempc codegen``: generate, build, run and compare, with a JSON report.

Host target: the C controller (ctypes) and the Python SimultaneousController
run side by side on the Python closed loop; the report has the input gap and
per-step times of C, Python LTV-QP and (optionally) the NLP reference, all
measured in the same run. Cortex-M4 target: cross-compile the replay
firmware of the recorded measurements, optionally run it under QEMU, and
report flash/RAM/stack, instructions per step and the input gap.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

__all__ = ["example_problem", "host_run", "timing", "run_codegen"]


def example_problem(name, Ne, Nc):
    """(problem, true x0, prior) of the paper's examples."""
    from . import examples

    if name == "vdp":
        return examples.van_der_pol_problem(Ne=Ne, Nc=Nc), np.array([1.5, -1.0]), np.zeros(2)
    if name == "cubic":
        return examples.cubic_problem("S01", Ne=Ne, Nc=Nc), np.array([0.5]), np.zeros(1)
    raise ValueError(f"example must be 'vdp' or 'cubic', got {name!r}")


def host_run(problem, cctrl, x0, x_prior, steps, solver_options):
    """Python and C side by side on the Python closed loop: (U_py, U_c, t_py, t_c)."""
    from .controllers import SimultaneousController

    py = SimultaneousController(problem, x_prior, solver="osqp", solver_options=solver_options)
    cctrl.reset(x_prior, np.zeros(problem.model.nu))
    m = problem.model
    x = np.asarray(x0, float)
    Up, Uc, tp, tc = [], [], [], []
    for _ in range(steps):
        y = np.asarray(m.h(x), float).reshape(-1)
        t0 = time.perf_counter()
        up = py.step(y)
        t1 = time.perf_counter()
        uc = cctrl.step(y)
        t2 = time.perf_counter()
        Up.append(up); Uc.append(uc); tp.append(t1 - t0); tc.append(t2 - t1)
        x = np.asarray(m.F(x, up), float).reshape(-1)
    return np.array(Up), np.array(Uc), np.array(tp), np.array(tc)


def timing(problem, cctrl, x0, x_prior, steps, solver_options, nlp_steps):
    """Per-step wall-clock times (s) of C, Python LTV-QP and NLP, measured in one run."""
    from .nlp import NLPController

    Up, Uc, tp, tc = host_run(problem, cctrl, x0, x_prior, steps, solver_options)
    c_only = []
    cctrl.reset(x_prior, np.zeros(problem.model.nu))
    m = problem.model
    x = np.asarray(x0, float)
    for k in range(steps):                      # C alone in its own loop (no Python solve between)
        y = np.asarray(m.h(x), float).reshape(-1)
        t0 = time.perf_counter()
        u = cctrl.step(y)
        c_only.append(time.perf_counter() - t0)
        x = np.asarray(m.F(x, u), float).reshape(-1)
    out = dict(c_step_s=_stats(np.array(c_only)), c_step_side_by_side_s=_stats(tc),
               python_ltv_step_s=_stats(tp), max_abs_u_diff=float(np.max(np.abs(Up - Uc))))
    if nlp_steps:
        nlp = NLPController(problem, x_prior)
        x = np.asarray(x0, float)
        tn = []
        for _ in range(nlp_steps):
            y = np.asarray(m.h(x), float).reshape(-1)
            t0 = time.perf_counter()
            u = nlp.step(y)
            tn.append(time.perf_counter() - t0)
            x = np.asarray(m.F(x, u), float).reshape(-1)
        out["nlp_step_s"] = _stats(np.array(tn))
    return out


def _stats(t):
    return dict(median=float(np.median(t)), max=float(np.max(t)), mean=float(np.mean(t)),
                n=int(len(t)))


def run_codegen(args):
    """The ``rtmhempc codegen`` command (see ``cli._add_codegen``)."""
    from . import codegen
    from . import codegen_target as ct

    p, x0, x_prior = example_problem(args.example, args.Ne, args.Nc)
    out = Path(args.out)
    prefix = f"{args.example}_"
    gen = codegen.generate(p, out / "gen", precision=args.precision, prefix=prefix,
                           x_prior=x_prior, target=args.target, linsys=args.linsys,
                           solver_options={"unconstrained_first": not args.osqp_every_step})
    ref_opts = dict(gen.solver_options)        # the Python (double) reference uses the same
    report = dict(example=args.example, precision=args.precision, target=args.target,
                  Ne=p.Ne, Nc=p.Nc, dims=gen.dims, prefix=prefix, out=str(gen.out_dir),
                  soften=gen.soften, linsys=gen.linsys,
                  solver_options={k: gen.solver_options[k] for k in sorted(gen.solver_options)})
    print(f"generated {gen.out_dir} ({args.precision}, prefix {prefix}, nz={gen.dims['nz']}, "
          f"m={gen.dims['m']})")
    if args.target == "host":
        c = gen.build(out / "build")
        print(f"built {c.lib_path}")
        t = timing(p, c, x0, x_prior, args.steps, gen.solver_options, args.nlp_steps)
        report.update(steps=args.steps, **t)
        print(f"max |u_C - u_Python| over {args.steps} steps: {t['max_abs_u_diff']:.3g}")
        line = f"per-step median: C {t['c_step_s']['median'] * 1e3:.3f} ms, " \
               f"Python LTV-QP {t['python_ltv_step_s']['median'] * 1e3:.3f} ms"
        if "nlp_step_s" in t:
            line += f", NLP {t['nlp_step_s']['median'] * 1e3:.3f} ms"
        print(line)
    else:
        cl = ct.record_closed_loop(p, x0, x_prior, args.steps, solver_options=ref_opts)
        res = ct.build_cortex_m4(gen, out / "m4", cl.y)
        print(f"firmware {res.elf}: flash {res.flash_bytes} B, .data {res.data_bytes} B, "
              f".bss {res.bss_bytes} B")
        if args.qemu:
            ct.run_cortex_m4(res, p.model.nu, args.precision)
            rep = res.report(cl.u)
            print(f"QEMU: {rep['steps']} steps, max |u_M4 - u_Python(double)| "
                  f"{rep['max_abs_u_diff']:.3g}, stack {res.stack_bytes} B, RAM {res.ram_bytes} B, "
                  f"instructions/step max {rep['instructions_per_step_max']} "
                  f"median {rep['instructions_per_step_median']:.0f}")
        else:
            rep = res.report()
        report.update(rep)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1, sort_keys=True) + "\n")
        print(f"json: {args.json}")
    return 0
