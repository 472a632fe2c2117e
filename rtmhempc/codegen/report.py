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
    from .. import examples

    if name == "vdp":
        return examples.van_der_pol_problem(Ne=Ne, Nc=Nc), np.array([1.5, -1.0]), np.zeros(2)
    if name == "cubic":
        return examples.cubic_problem("S01", Ne=Ne, Nc=Nc), np.array([0.5]), np.zeros(1)
    raise ValueError(f"example must be 'vdp' or 'cubic', got {name!r}")


def _plant_step(m, x, u):
    """The closed loop's plant: the problem's model with its known parameters at zero (as the
    Python reference, which is given none)."""
    return np.asarray(m.Fp(x, u, m.p_zero()), float).reshape(-1)


def host_run(problem, cctrl, x0, x_prior, steps, solver_options, solver="daqp",
             scheme="simultaneous", statuses=None):
    """Python and C side by side on the Python closed loop: (U_py, U_c, t_py, t_c); the Python
    controller of ``scheme`` (``IndependentController`` for ``"independent"``). ``statuses``, a
    list, gets the C step's status of every step."""
    from .target import _reference

    py, _ = _reference(problem, x_prior, solver_options, solver, scheme)
    cctrl.reset(x_prior, np.zeros(problem.model.nu))
    m = problem.model
    x = np.asarray(x0, float)
    Up, Uc, tp, tc = [], [], [], []
    held = np.zeros(m.nu)                       # the input held at the sample (feed-through)
    for _ in range(steps):
        y = m.output(x, held)
        t0 = time.perf_counter()
        up = py.step(y)
        t1 = time.perf_counter()
        # with feed-through C is told the input the plant really got (Python's)
        uc = cctrl.step(y, u_applied=held if (m.feedthrough and Up) else None)
        t2 = time.perf_counter()
        Up.append(up); Uc.append(uc); tp.append(t1 - t0); tc.append(t2 - t1)
        if statuses is not None:
            statuses.append(cctrl.last.status)
        x = _plant_step(m, x, up)
        held = up
    return np.array(Up), np.array(Uc), np.array(tp), np.array(tc)


def timing(problem, cctrl, x0, x_prior, steps, solver_options, nlp_steps, solver="daqp",
           scheme="simultaneous"):
    """Per-step wall-clock times (s) of C, Python LTV-QP and NLP, measured in one run."""
    from ..nlp import NLPController

    st = []
    Up, Uc, tp, tc = host_run(problem, cctrl, x0, x_prior, steps, solver_options, solver, scheme,
                              statuses=st)
    c_only = []
    cctrl.reset(x_prior, np.zeros(problem.model.nu))
    m = problem.model
    x = np.asarray(x0, float)
    u = np.zeros(m.nu)
    for k in range(steps):                      # C alone in its own loop (no Python solve between)
        y = m.output(x, u)
        t0 = time.perf_counter()
        u = cctrl.step(y)
        c_only.append(time.perf_counter() - t0)
        x = _plant_step(m, x, u)
    out = dict(c_step_s=_stats(np.array(c_only)), c_step_side_by_side_s=_stats(tc),
               python_ltv_step_s=_stats(tp), max_abs_u_diff=float(np.max(np.abs(Up - Uc))),
               c_statuses={s: st.count(s) for s in sorted(set(st))})
    if nlp_steps:
        nlp = NLPController(problem, x_prior)
        x = np.asarray(x0, float)
        tn = []
        u = np.zeros(m.nu)
        for _ in range(nlp_steps):
            y = m.output(x, u)
            t0 = time.perf_counter()
            u = nlp.step(y)
            tn.append(time.perf_counter() - t0)
            x = _plant_step(m, x, u)
        out["nlp_step_s"] = _stats(np.array(tn))
    return out


def _stats(t):
    return dict(median=float(np.median(t)), max=float(np.max(t)), mean=float(np.mean(t)),
                n=int(len(t)))


def measurement_run(problem, cctrl, replay):
    """Python reference and C on recorded measurements: report entries (gap, C step times)."""
    cctrl.reset(replay.x_prior, np.zeros(problem.model.nu))
    Uc, tc = [], []
    for y in replay.y:
        t0 = time.perf_counter()
        Uc.append(cctrl.step(y))
        tc.append(time.perf_counter() - t0)
    return dict(c_step_s=_stats(np.array(tc)),
                max_abs_u_diff=float(np.max(np.abs(np.array(Uc) - replay.u))))


def _replay_summary(replay):
    for w in replay.warnings:
        print(f"warning: {w}")
    return dict(replay_ok=replay.ok, replay_left_bounds=replay.left_bounds,
                replay_diverged=replay.diverged, replay_warnings=list(replay.warnings))


def run_codegen(args, p=None, x0=None, x_prior=None):
    """The ``rtmhempc codegen`` command (see ``cli._add_codegen``).

    ``p, x0, x_prior``: the problem to generate (default: ``--example``'s).
    """
    import warnings

    from . import generator as codegen
    from . import target as ct

    if p is None:
        p, x0, x_prior = example_problem(args.example, args.Ne, args.Nc)
    meas = getattr(args, "measurements", None)
    if p.model.n_theta and meas is None:
        raise ValueError("--problem: a model with estimated parameters (n_theta > 0) is not a plant "
                         "to run the C and Python controllers on; give --measurements FILE "
                         "(outputs recorded on the plant)")
    if meas is not None:          # checked before any C is generated
        meas = ct.load_measurements(meas, p.model.ny)
    name = getattr(args, "problem", None) or args.example
    out = Path(args.out)
    prefix = None if getattr(args, "problem", None) else f"{args.example}_"   # None: the model's name
    scheme = getattr(args, "scheme", "simultaneous")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", codegen.MemoryBudgetWarning)
        gen = codegen.generate(p, out / "gen", precision=args.precision, prefix=prefix,
                               x_prior=x_prior, target=args.target, linsys=args.linsys,
                               qp_solver=args.qp_solver, soften=args.soften, scheme=scheme,
                               solver_options={"unconstrained_first": not args.osqp_every_step},
                               flash=getattr(args, "flash", None), ram=getattr(args, "ram", None))
    over = [str(w.message) for w in caught if issubclass(w.category, codegen.MemoryBudgetWarning)]
    for w in caught:
        if not issubclass(w.category, codegen.MemoryBudgetWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    ref_opts = dict(gen.solver_options)        # the Python (double) reference uses the same
    report = dict(example=name, precision=args.precision, target=args.target,
                  Ne=p.Ne, Nc=p.Nc, dims=gen.dims, prefix=gen.prefix, out=str(gen.out_dir),
                  soften=gen.soften, linsys=gen.linsys, qp_solver=gen.qp_solver,
                  arrival=p.arrival, disturbance=p.disturbance, scheme=scheme,
                  solver_options={k: gen.solver_options[k] for k in sorted(gen.solver_options)})
    print(f"generated {gen.out_dir} ({args.precision}, prefix {gen.prefix}, nz={gen.dims['nz']}, "
          f"m={gen.dims['m']}, arrival={p.arrival}, disturbance={p.disturbance}, scheme={scheme})")
    if gen.sizes is not None:
        report["size_estimate"] = gen.sizes.to_dict()
    for msg in over:
        print(f"warning: {msg}")
    report["over_budget"] = over
    replay = None
    if meas is not None:
        replay = ct.reference_on_measurements(p, meas, x_prior, solver_options=ref_opts,
                                              solver=gen.qp_solver, warn=False, scheme=scheme)
        report.update(measurements=str(args.measurements), steps=replay.steps,
                      **_replay_summary(replay))
    if args.target == "host":
        c = gen.build(out / "build")
        print(f"built {c.lib_path}")
        if getattr(args, "fmu", None):
            report["fmu"] = str(gen.export_fmu(args.fmu))
            print(f"FMU {report['fmu']} (FMI 2.0 co-simulation, step {p.model.Ts:g} s)")
        if replay is not None:
            t = measurement_run(p, c, replay)
            report.update(**t)
            print(f"max |u_C - u_Python| over the {replay.steps} measurements: "
                  f"{t['max_abs_u_diff']:.3g}; C step median {t['c_step_s']['median'] * 1e3:.3f} ms")
        else:
            t = timing(p, c, x0, x_prior, args.steps, gen.solver_options, args.nlp_steps,
                       gen.qp_solver, scheme)
            report.update(steps=args.steps, **t)
            print(f"max |u_C - u_Python| over {args.steps} steps: {t['max_abs_u_diff']:.3g}")
            if set(t["c_statuses"]) != {"ok"}:
                print(f"C step statuses: {t['c_statuses']}")
            line = f"per-step median: C {t['c_step_s']['median'] * 1e3:.3f} ms, " \
                   f"Python LTV-QP {t['python_ltv_step_s']['median'] * 1e3:.3f} ms"
            if "nlp_step_s" in t:
                line += f", NLP {t['nlp_step_s']['median'] * 1e3:.3f} ms"
            print(line)
    else:
        if replay is None:
            replay = ct.record_closed_loop(p, x0, x_prior, args.steps, solver_options=ref_opts,
                                           solver=gen.qp_solver, warn=False, scheme=scheme)
            report.update(**_replay_summary(replay))
        res = ct.build_cortex_m4(gen, out / "m4", replay)
        print(f"firmware {res.elf}: flash {res.flash_bytes} B, .data {res.data_bytes} B, "
              f".bss {res.bss_bytes} B")
        if args.qemu:
            ct.run_cortex_m4(res)
            rep = res.report(replay.u)
            print(f"QEMU: {rep['steps']} steps, max |u_M4 - u_Python(double)| "
                  f"{rep['max_abs_u_diff']:.3g}, stack {res.stack_bytes} B, RAM {res.ram_bytes} B, "
                  f"instructions/step max {rep['instructions_per_step_max']} "
                  f"median {rep['instructions_per_step_median']:.0f}")
        else:
            rep = res.report()
        report.update(rep)
        report["sections"] = {k: v for k, v in res.sections.items() if not k.startswith(".debug")}
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1, sort_keys=True) + "\n")
        print(f"json: {args.json}")
    return 0
