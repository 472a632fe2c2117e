"""rtmhempc: simultaneous MHE-MPC as one LTV QP per step, generated as static C.

Each sub-command lives in its own ``_add_<name>(sub)`` function that
registers a parser and its handler; ``main`` only dispatches.
"""
from __future__ import annotations

import argparse
import os
import sys


__all__ = ["main"]


def _problem_args(sp, measurements=False):
    """``--problem FILE.py:FUNC``, ``--x0``, ``--x-prior`` (and ``--measurements``)."""
    sp.add_argument("--problem", default=None, metavar="FILE.py:FUNC",
                    help="your own problem: FUNC() returns a Problem or (problem, x0, x_prior); "
                         "replaces --example (its --Ne/--Nc/--eps/--phi do not apply)")
    sp.add_argument("--x0", type=float, nargs="+", default=None,
                    help="true initial state (default: FUNC's x0, else x_prior; examples: theirs)")
    sp.add_argument("--x-prior", "--prior", dest="x_prior", type=float, nargs="+", default=None,
                    help="prior of the estimator (default: FUNC's x_prior, else zeros)")
    if measurements:
        sp.add_argument("--measurements", default=None, metavar="FILE",
                        help=".npy or .csv, one row of ny outputs per sample: replay these "
                             "instead of a recorded closed loop (with --problem or --example)")


class _Setup:
    """Problem, true x0, prior, noise (w, v) and horizon factory of a command's run."""

    def __init__(self, problem, x0, x_prior, w=None, v=None, factory=None, label=""):
        self.problem, self.x0, self.x_prior, self.w, self.v = problem, x0, x_prior, w, v
        self.factory = factory or (lambda N: problem.replace(Ne=N, Nc=N))
        self.label = label


def _check_plant(args, p):
    """The command line runs a --problem's model as the plant: refuse, naming the way out, the
    commands that would need another one (estimated parameters, offset-free tracking)."""
    if p.augmentation is None or getattr(args, "measurements", None) is not None \
            or args.command not in ("validate", "demo", "realtime", "codegen", "budget"):
        return
    what = "estimated parameters (n_theta > 0)" if p.model.n_theta else "offset_free"
    host_codegen = args.command == "codegen" and args.target == "host" and not p.model.n_theta
    if not host_codegen:
        alt = " or give --measurements FILE (outputs recorded on the plant)" \
            if args.command in ("codegen", "budget") else ""
        raise ValueError(f"--problem: a problem with {what} has no plant on the command line "
                         f"(its model is not the system it controls); run it from Python with "
                         f"plant=Model(...) (rm.validate, rm.closed_loop, rm.realtime.run){alt}")


def _setup(args, example=None):
    """The run's problem: ``--problem`` or the example's (``example(args) -> _Setup``)."""
    import numpy as np
    from .problem_file import load_problem, state_vector

    if getattr(args, "problem", None):
        spec = load_problem(args.problem)
        p = spec.problem
        nx = p.model.nx
        prior = state_vector("--x-prior", args.x_prior, nx)
        prior = (spec.x_prior if spec.x_prior is not None else np.zeros(nx)) if prior is None \
            else prior
        x0 = state_vector("--x0", args.x0, nx)
        x0 = (spec.x0 if spec.x0 is not None else prior.copy()) if x0 is None else x0
        _check_plant(args, p)
        if p.u_bounds is not None and not p.u_bounds.contains(np.zeros(p.model.nu)):
            raise ValueError(f"--problem: u_bounds {p.u_bounds} exclude u = 0, the input applied "
                             f"before the start (u_prev) that the commands start from; from Python "
                             f"pass u_prev= to the controllers and to build()")
        return _Setup(p, x0, prior, label=f"{args.problem} ({p.model.name})")
    st = example(args)
    nx = st.problem.model.nx
    if args.x0 is not None:
        st.x0 = state_vector("--x0", args.x0, nx)
    if args.x_prior is not None:
        st.x_prior = state_vector("--x-prior", args.x_prior, nx)
    return st


def _vdp(args):
    from . import examples
    from .sim import uniform_noise

    p = examples.van_der_pol_problem(eps=args.eps, Ne=args.Ne, Nc=args.Nc, phi=args.phi)
    return _Setup(p, [1.5, -1.0], [0.0, 0.0], uniform_noise(0.0, 0.25), uniform_noise(0.0, 0.025),
                  label=f"van der Pol, eps={args.eps}")


def _common(sp, steps=100):
    sp.add_argument("--eps", type=float, default=1.0, help="van der Pol epsilon (default 1)")
    sp.add_argument("--Ne", type=int, default=10, help="estimation window (default 10)")
    sp.add_argument("--Nc", type=int, default=10, help="control window (default 10)")
    sp.add_argument("--phi", type=float, default=None, help="phi (default: the paper's for Ne)")
    sp.add_argument("--steps", type=int, default=steps, help=f"samples (default {steps})")
    sp.add_argument("--seed", type=int, default=0)
    _problem_args(sp)
    _reference_arg(sp)
    sp.add_argument("--out", default="out", help="directory for PNG/JSON (default ./out)")
    sp.add_argument("--json", default=None, help="write the JSON report to this file")


def _reference_arg(sp):
    sp.add_argument("--reference", default=None, metavar="FILE.json",
                    help='reference schedule {"<sample>": {"x_ref": [...], "u_ref": [...]}}, each '
                         "entry held until the next; null in x_ref = state not weighted "
                         "(docs/tracking.md)")


def _schedule(args, problem):
    """``--reference FILE.json`` as a schedule for ``closed_loop``/``validate`` (or None)."""
    if not getattr(args, "reference", None):
        return None
    from .reference import load_schedule

    return load_schedule(args.reference, problem)


def _noise_text(st):
    return "w~U(0,0.25), v~U(0,0.025)" if st.w is not None else "no noise"


def _run_demo(args):
    from .validate import validate

    st = _setup(args, _vdp)
    p = st.problem
    print(f"{st.label}, Ne={p.Ne}, Nc={p.Nc}, phi={p.phi}, Ts={p.model.Ts}s, "
          f"{args.steps} samples; x0={list(st.x0)}, prior={list(st.x_prior)}; {_noise_text(st)}")
    rep = validate(p, st.x0, st.x_prior, steps=args.steps, seed=args.seed, w=st.w, v=st.v,
                   progress=True, references=_schedule(args, p))
    return _validation_report(rep, args, "demo.png")


def _report(table, plots, args, save_json):
    """Print a command's table and plot paths; write its JSON report when asked."""
    print(table)
    for pth in plots:
        print(f"plot: {pth}")
    if args.json:
        save_json(args.json)
        print(f"json: {args.json}")
    return 0


def _validation_report(rep, args, png_name):
    from .validate import save_json

    os.makedirs(args.out, exist_ok=True)
    return _report(rep.table(), [rep.plot(os.path.join(args.out, png_name))], args,
                   lambda path: save_json(rep, path))


def _add_demo(sub):
    sp = sub.add_parser("demo", help="van der Pol closed loop: simultaneous vs independent vs NLP")
    _common(sp)
    sp.set_defaults(func=_run_demo)


def _validate_example(args):
    from . import examples
    from .sim import uniform_noise

    if args.example == "vdp":
        return _vdp(args)
    p = examples.cubic_problem(args.constraints, Ne=args.Ne, Nc=args.Nc,
                               phi=0.5 if args.phi is None else args.phi)
    lim = (0.0, 0.01) if args.constraints == "S01" else (0.0, 0.1)
    sd = 0.02 if args.constraints == "S01" else 0.2
    v = lambda rng, n: rng.normal(0.0, sd, n)  # noqa: E731
    return _Setup(p, [0.5], [0.0], uniform_noise(*lim), v, label=f"cubic {args.constraints}")


def _run_validate(args):
    from .validate import validate

    st = _setup(args, _validate_example)
    rep = validate(st.problem, st.x0, st.x_prior, steps=args.steps, seed=args.seed, w=st.w,
                   v=st.v, sqp_iterations=args.sqp_iterations, progress=True,
                   references=_schedule(args, st.problem))
    return _validation_report(rep, args, "validate.png")


def _add_validate(sub):
    sp = sub.add_parser("validate", help="LTV-QP vs full NLP: per-step gaps and closed loop")
    _common(sp, steps=60)
    sp.add_argument("--example", choices=["vdp", "cubic"], default="vdp")
    sp.add_argument("--constraints", choices=["S01", "S02"], default="S01", help="cubic example set")
    sp.add_argument("--sqp-iterations", type=int, default=1)
    sp.set_defaults(func=_run_validate)


def _example_setup(example, rate, Ne=None, Nc=None):
    """Problem (sampled at ``rate``), true x0, prior and noise of an example."""
    from . import examples
    from .sim import uniform_noise

    Ts = 1.0 / rate if rate else 0.1
    if example == "vdp":
        p = examples.van_der_pol_problem(Ne=Ne or 10, Nc=Nc or 10, Ts=Ts)
        return p, [1.5, -1.0], [0.0, 0.0], uniform_noise(0.0, 0.25), uniform_noise(0.0, 0.025)
    p = examples.cubic_problem("S01", Ne=Ne or 10, Nc=Nc or 20, Ts=Ts)
    return p, [0.5], [0.0], uniform_noise(0.0, 0.01), (lambda rng, n: rng.normal(0.0, 0.02, n))


def _make_controller(kind, problem, prior, build_dir=None):
    from .nlp import METHODS, make_controller

    if kind in METHODS:
        return make_controller(kind, problem, prior)
    import tempfile
    from . import codegen

    out = build_dir or tempfile.mkdtemp(prefix="rtmhempc_rt_")
    gen = codegen.generate(problem, os.path.join(out, "gen"), precision="double", x_prior=prior,
                           verbose=False)
    return gen.build()


def _run_realtime(args):
    import warnings
    from . import realtime

    if args.problem:
        st = _setup(args)
        rate = args.rate or 1.0 / st.problem.model.Ts
        name = st.problem.model.name
    else:
        rate = args.rate or 100.0

        def example(a):
            p, x0, prior, w, v = _example_setup(a.example, rate, a.Ne, a.Nc)
            return _Setup(p, x0, prior, w, v)
        st = _setup(args, example)
        name = args.example
    p = st.problem
    duration = args.duration if args.steps is None else args.steps / rate
    if args.noise and st.w is None:
        raise ValueError("--noise: a --problem file has no noise model (the examples' only)")
    ctrl = _make_controller(args.controller, p, st.x_prior)
    print(f"{name}: {type(ctrl).__name__}, Ne={p.Ne}, Nc={p.Nc}, Ts={p.model.Ts:g} s, "
          f"{rate:g} Hz for {duration:g} s, latency {args.latency:g} s, "
          f"overrun policy {args.overrun}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = realtime.run(ctrl, x0=st.x0, rate=rate, duration=duration, latency=args.latency,
                           overrun=args.overrun, w=st.w if args.noise else None,
                           v=st.v if args.noise else None, seed=args.seed, live=args.live,
                           pause_gc=not args.keep_gc, references=_schedule(args, p))
    os.makedirs(args.out, exist_ok=True)
    png = res.plot(os.path.join(args.out, f"realtime_{name}_{args.controller}.png"))
    return _report(res.table(), [png], args, res.save_json)


def _add_realtime(sub):
    sp = sub.add_parser("realtime", help="fixed-rate controller against a wall-clock plant: "
                                         "compute time, jitter, deadline misses")
    sp.add_argument("--example", choices=["vdp", "cubic"], default="vdp")
    sp.add_argument("--rate", type=float, default=None,
                    help="controller rate in Hz; an example is sampled at 1/rate (default 100; "
                         "--problem: 1/Ts of its model)")
    sp.add_argument("--duration", type=float, default=5.0, help="seconds (default 5)")
    sp.add_argument("--steps", type=int, default=None,
                    help="ticks instead of --duration (duration = steps / rate)")
    _problem_args(sp)
    sp.add_argument("--latency", type=float, default=0.0,
                    help="fixed actuation latency in s (0: apply when computed, deadline = period)")
    sp.add_argument("--overrun", choices=["hold", "plan"], default="hold",
                    help="input at a missed deadline: hold the last one or the next of the last plan")
    sp.add_argument("--controller", choices=["simultaneous", "independent", "nlp", "c"],
                    default="simultaneous")
    sp.add_argument("--Ne", type=int, default=None)
    sp.add_argument("--Nc", type=int, default=None)
    sp.add_argument("--noise", action="store_true", help="add the example's process/output noise")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--live", action="store_true", help="live plot (needs a display)")
    _reference_arg(sp)
    sp.add_argument("--keep-gc", action="store_true",
                    help="leave Python's garbage collector running during the loop (default: paused)")
    sp.add_argument("--out", default="out", help="directory for the PNG (default ./out)")
    sp.add_argument("--json", default=None, help="write the JSON report to this file")
    sp.set_defaults(func=_run_realtime)


def _add_sim(sub):
    """``rtmhempc sim example1|example2``: the paper's examples (package ``rtmhempc.sims``)."""
    sp = sub.add_parser("sim", help="reproduce the paper's examples (Monte Carlo, plots, records)")
    sp.add_argument("example", choices=["example1", "example2"])
    sp.add_argument("--quick", action="store_true",
                    help="fewer and shorter runs (same grid); ~5 min per example on 2 cores")
    sp.add_argument("--json", default=None, help="write the summary JSON to this file")
    sp.add_argument("--out", default=None, help="directory for records/plots (default out/<example>)")
    sp.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:8786)")
    sp.add_argument("--workers", type=int, default=None, help="local processes (default: all cores)")
    sp.add_argument("--runs", type=int, default=None, help="Monte Carlo runs per cell (default 100)")
    sp.add_argument("--steps", type=int, default=None, help="samples per run (default per example)")
    sp.add_argument("--nlp-runs", type=int, default=None, help="example2: runs of the NLP row")
    sp.add_argument("--seed", type=int, default=0, help="base seed of the sweep")
    sp.add_argument("--solver", choices=["daqp", "osqp"], default=None,
                    help="QP solver of the LTV controllers (default: theirs, daqp)")
    sp.add_argument("--grid", default=None, help=argparse.SUPPRESS)   # tests: reduced grid (JSON)
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")

    def run(args):
        from .sims.cli import run_sim
        return run_sim(args)

    sp.set_defaults(func=run)


def _solver_variant_args(sp):
    sp.add_argument("--qp-solver", choices=["daqp", "osqp", "riccati"], default=None,
                    help="QP solver of the generated C (default: riccati, the structured path, "
                         "for nx >= 8 or Ne + Nc >= 60, else daqp, the dense active set; osqp for "
                         "the worst case with a W box)")
    sp.add_argument("--linsys", choices=["dense", "qdldl"], default="dense",
                    help="OSQP linear-system solver of the generated QP (default dense)")
    sp.add_argument("--osqp-every-step", action="store_true",
                    help="call the QP solver on every step (no unconstrained-minimiser shortcut)")
    sp.add_argument("--soften", action=argparse.BooleanOptionalAction, default=None,
                    help="also generate the softened QP (default: on, every target)")
    sp.add_argument("--scheme", choices=["simultaneous", "independent"], default="simultaneous",
                    help="simultaneous (one QP per step, default) or independent (the MHE QP, "
                         "then the MPC QP: IndependentController, the baseline)")


def _mode_args(sp):
    """``--arrival``, ``--disturbance``, ``--qwc``: the generated controller's problem modes."""
    sp.add_argument("--arrival", choices=["fixed", "ekf", "adaptive"], default=None,
                    help="arrival cost of the generated controller (default: the problem's)")
    sp.add_argument("--disturbance", choices=["none", "worst_case"], default=None,
                    help="future disturbances: worst_case maximises them in closed form "
                         "(no W box; default: the problem's)")
    sp.add_argument("--qwc", type=float, default=None, metavar="Q",
                    help="worst_case: Qwc = Q I (default: the problem's, else twice the "
                         "smallest value concave at the reference)")


def _with_modes(st, args):
    """The setup with the ``_mode_args`` applied (to its problem and its horizon factory)."""
    from .codegen.modes import with_modes

    modes = (args.arrival, args.disturbance, args.qwc)
    if modes == (None, None, None):
        return st
    factory = st.factory
    return _Setup(with_modes(st.problem, *modes), st.x0, st.x_prior, st.w, st.v,
                  factory=lambda N: with_modes(factory(N), *modes), label=st.label)


def _add_codegen(sub):
    sp = sub.add_parser("codegen", help="generate the C controller, build it for host or "
                        "Cortex-M4F (QEMU) and compare with Python")
    sp.add_argument("--example", choices=["vdp", "cubic"], default="vdp")
    sp.add_argument("--precision", choices=["double", "float"], default="double")
    sp.add_argument("--target", choices=["host", "cortex-m4"], default="host")
    sp.add_argument("--qemu", action="store_true", help="cortex-m4: run the replay under QEMU")
    sp.add_argument("--json", default=None, help="write the JSON report to this file")
    sp.add_argument("--out", default=None, help="output directory (gen/, build/, m4/); "
                    "required unless --fmu is given (then a temporary one by default)")
    sp.add_argument("--fmu", default=None, metavar="FILE.fmu",
                    help="host: also write the controller as an FMI 2.0 co-simulation FMU "
                         "(needs FMPy's FMI headers: pip install 'rtmhempc[fmu]'; docs/fmu.md)")
    sp.add_argument("--Ne", type=int, default=10, help="estimation window (default 10)")
    sp.add_argument("--Nc", type=int, default=10, help="control window (default 10)")
    sp.add_argument("--steps", type=int, default=120, help="closed-loop steps (default 120)")
    sp.add_argument("--nlp-steps", type=int, default=0,
                    help="host: also time this many NLPController steps (default 0)")
    sp.add_argument("--flash", type=int, default=None, metavar="BYTES",
                    help="flash budget: warn (before compiling) when the estimate exceeds it")
    sp.add_argument("--ram", type=int, default=None, metavar="BYTES",
                    help="RAM budget (.data + .bss): warn when the estimate exceeds it")
    _mode_args(sp)
    _problem_args(sp, measurements=True)
    _solver_variant_args(sp)

    def _run(args):
        from .codegen.report import example_problem, run_codegen

        import tempfile

        if args.out is None and args.fmu is None:
            raise ValueError("--out DIR is required (unless --fmu FILE.fmu is given)")
        if args.fmu is not None and args.target != "host":
            raise ValueError("--fmu needs --target host (the FMU's binary is built for Linux "
                             "x86_64)")
        st = _with_modes(_setup(args, lambda a: _Setup(*example_problem(a.example, a.Ne, a.Nc))),
                         args)
        if st.problem.Nc == 0:
            raise ValueError("codegen --problem: an estimation problem (Nc = 0) has no input for "
                             "this command's closed loop; generate its estimator with "
                             "rtmhempc.codegen.generate(problem, out_dir) (docs/estimation.md)")
        if args.out is not None:
            return run_codegen(args, st.problem, st.x0, st.x_prior)
        with tempfile.TemporaryDirectory(prefix="rtmhempc_codegen_") as tmp:
            args.out = tmp
            return run_codegen(args, st.problem, st.x0, st.x_prior)

    sp.set_defaults(func=_run)


def _design_problem(args):
    """Theorem 1's N_c for both controllers on a ``--problem`` (from its x0; no N_e design,
    that formula is example 1's)."""
    from dataclasses import asdict
    from . import design

    st = _setup(args)
    p = st.problem
    if not design._sigma(p, st.x0) > 0:
        raise ValueError("design --problem needs an initial state away from x_ref: --x0 or a "
                         "FUNC returning (problem, x0, x_prior)")
    Ne = p.Ne if args.Ne is None else args.Ne
    make = lambda Nc, **kw: p.replace(Nc=Nc, Ne=Ne, **kw)  # noqa: E731
    res = {"example": p.model.name, "constraints": None, "control": {}, "estimation": {},
           "problem": args.problem}
    for name in design.CONTROLLERS:
        cd = design.control_horizon(make, st.x0, st.x_prior, name, N_max=args.N_max,
                                    steps=args.steps, seed=args.seed, delta=args.delta,
                                    delta_w=args.delta_w, Qwc=args.qwc, w_max=args.w_max)
        res["control"][name] = asdict(cd)
    res["plots"] = design.plot(res, args.out)
    return res


def _run_design(args):
    from . import design

    if args.problem:
        res = _design_problem(args)
    else:
        if args.x0 is not None or args.x_prior is not None:
            raise ValueError("--x0/--x-prior apply to --problem; the examples' design searches "
                             "its own initial states")
        res = design.design_example(args.example, args.constraints, N_max=args.N_max,
                                    steps=args.steps, est_steps=args.est_steps, Ne=args.Ne,
                                    Nc=args.Nc, seed=args.seed, delta=args.delta,
                                    delta_w=args.delta_w, Qwc=args.qwc, w_max=args.w_max,
                                    out=args.out)
    return _report(design.table(res), res.get("plots", []), args,
                   lambda path: design.save_json(res, path))


def _add_design(sub):
    sp = sub.add_parser("design", help="minimum horizons: Theorem 1's N_c (omega curves) and "
                                       "example 1's N_e")
    sp.add_argument("--example", choices=["cubic", "vdp"], default="cubic")
    sp.add_argument("--constraints", choices=["S01", "S02"], default="S01", help="cubic example set")
    sp.add_argument("--N-max", dest="N_max", type=int, default=30, help="largest N_c tried (30)")
    sp.add_argument("--steps", type=int, default=20, help="closed-loop samples per N_c (20)")
    sp.add_argument("--est-steps", type=int, default=60, help="samples of the N_e run (60)")
    sp.add_argument("--Ne", type=int, default=None, help="estimation window of the N_e run (30)")
    sp.add_argument("--Nc", type=int, default=10, help="control window of the N_e run (10)")
    sp.add_argument("--delta", type=float, default=1.0, help="delta of Assumption 3 (1)")
    sp.add_argument("--delta-w", dest="delta_w", type=float, default=None,
                    help="Delta^w_c (default: the paper's 0.1, or from --qwc/--w-max)")
    sp.add_argument("--qwc", type=float, default=None, help="Qwc for computing Delta^w_c")
    sp.add_argument("--w-max", dest="w_max", type=float, default=None, help="|w| bound for Delta^w_c")
    sp.add_argument("--seed", type=int, default=0)
    _problem_args(sp)
    sp.add_argument("--out", default="out", help="directory for the PNGs (default ./out)")
    sp.add_argument("--json", default=None, help="write the numbers to this JSON file")
    sp.set_defaults(func=_run_design)


def _budget_example(args):
    """The examples' replay: van der Pol from (1.5, -1), the cubic system from 0.5, with noise."""
    from . import examples
    from .sim import uniform_noise

    if args.example == "vdp":
        return _Setup(examples.van_der_pol_problem(Ne=args.Ne, Nc=args.Nc), [1.5, -1.0],
                      [0.0, 0.0], uniform_noise(0.0, 0.25), uniform_noise(0.0, 0.025),
                      factory=lambda N: examples.van_der_pol_problem(Ne=N, Nc=N))
    return _Setup(examples.cubic_problem("S01", Ne=args.Ne, Nc=args.Nc), [0.5], [0.0],
                  uniform_noise(0.0, 0.01), lambda rng, n: rng.normal(0.0, 0.02, n),
                  factory=lambda N: examples.cubic_problem("S01", Ne=N, Nc=N))


def _run_budget(args):
    import numpy as np
    from .codegen import budget

    st = _with_modes(_setup(args, _budget_example), args)
    p = st.problem
    meas = None
    if args.measurements is not None:     # checked before any C is generated
        from .codegen.target import load_measurements
        meas = load_measurements(args.measurements, p.model.ny)
    bud = p.model.Ts if args.budget is None else args.budget
    rep = budget.check(p, args.target, clock=args.clock, budget=bud, max_iter=args.max_iter,
                       steps=args.steps, precision=args.precision, build_dir=args.build_dir,
                       horizons=args.horizons or (), problem_factory=st.factory,
                       cpi=tuple(args.cpi) if args.cpi else None, linsys=args.linsys,
                       solver_options={"unconstrained_first": not args.osqp_every_step},
                       x0=np.asarray(st.x0, float), x_prior=np.asarray(st.x_prior, float),
                       noise=(st.w, st.v) if st.w is not None else None,
                       measurements=meas, qp_solver=args.qp_solver,
                       scheme=args.scheme)
    print(rep.table())
    if args.json:
        budget.save_json(rep, args.json)
        print(f"json: {args.json}")
    return 0 if rep.passed else 1


def _add_budget(sub):
    sp = sub.add_parser("budget", help="deterministic worst-case instructions per generated step "
                                       "against a time budget (callgrind / QEMU icount)")
    sp.add_argument("--example", choices=["vdp", "cubic"], default="vdp")
    sp.add_argument("--target", choices=["host", "cortex-m4"], default="host")
    sp.add_argument("--clock", type=float, default=None,
                    help="core clock in Hz (default 3e9 host, 168e6 cortex-m4)")
    sp.add_argument("--budget", type=float, default=None,
                    help="seconds per step (default: the model's Ts)")
    sp.add_argument("--max-iter", type=int, default=None,
                    help="iteration cap of the QP solver (DAQP iter_limit, OSQP max_iter; "
                         "default: the solver's setting)")
    sp.add_argument("--cpi", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                    help="cycles per instruction, optimistic and worst (verdict uses HI)")
    sp.add_argument("--precision", choices=["double", "float"], default=None,
                    help="default double on host, float on cortex-m4")
    sp.add_argument("--Ne", type=int, default=10)
    sp.add_argument("--Nc", type=int, default=10)
    sp.add_argument("--steps", type=int, default=60, help="replayed closed-loop steps (default 60)")
    sp.add_argument("--horizons", type=int, nargs="*", default=None,
                    help="also measure Ne=Nc=N for these N and say which fit")
    sp.add_argument("--build-dir", default=None)
    sp.add_argument("--json", default=None)
    _mode_args(sp)
    _problem_args(sp, measurements=True)
    _solver_variant_args(sp)
    sp.set_defaults(func=_run_budget)


def _parser():
    ap = argparse.ArgumentParser(prog="rtmhempc", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    for name, fn in sorted(globals().items()):
        if name.startswith("_add_") and callable(fn):
            fn(sub)
    return ap


def main(argv=None):
    args = _parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, TypeError) as exc:
        print(f"rtmhempc {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
