"""Command line: ``rtmhempc demo | validate | ...``.

Each sub-command lives in its own ``_add_<name>(sub)`` function that
registers a parser and its handler; ``main`` only dispatches.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

__all__ = ["main"]


def _vdp_setup(args):
    from . import examples
    from .sim import uniform_noise

    p = examples.van_der_pol_problem(eps=args.eps, Ne=args.Ne, Nc=args.Nc, phi=args.phi)
    return p, uniform_noise(0.0, 0.25), uniform_noise(0.0, 0.025)


def _common(sp, steps=100):
    sp.add_argument("--eps", type=float, default=1.0, help="van der Pol epsilon (default 1)")
    sp.add_argument("--Ne", type=int, default=10, help="estimation window (default 10)")
    sp.add_argument("--Nc", type=int, default=10, help="control window (default 10)")
    sp.add_argument("--phi", type=float, default=None, help="phi (default: the paper's for Ne)")
    sp.add_argument("--steps", type=int, default=steps, help=f"samples (default {steps})")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--x0", type=float, nargs="+", default=[1.5, -1.0], help="true initial state")
    sp.add_argument("--prior", type=float, nargs="+", default=[0.0, 0.0], help="prior of x0")
    sp.add_argument("--out", default="out", help="directory for PNG/JSON (default ./out)")
    sp.add_argument("--json", default=None, help="write the JSON report to this file")


def _run_demo(args):
    from .validate import validate, save_json

    p, w, v = _vdp_setup(args)
    print(f"van der Pol, eps={args.eps}, Ne={p.Ne}, Nc={p.Nc}, phi={p.phi}, Ts={p.model.Ts}s, "
          f"{args.steps} samples; x0={args.x0}, prior={args.prior}; w~U(0,0.25), v~U(0,0.025)")
    rep = validate(p, args.x0, args.prior, steps=args.steps, seed=args.seed, w=w, v=v, progress=True)
    print(rep.table())
    os.makedirs(args.out, exist_ok=True)
    png = rep.plot(os.path.join(args.out, "demo.png"))
    print(f"plot: {png}")
    if args.json:
        save_json(rep, args.json)
        print(f"json: {args.json}")
    return 0


def _add_demo(sub):
    sp = sub.add_parser("demo", help="van der Pol closed loop: simultaneous vs independent vs NLP")
    _common(sp)
    sp.set_defaults(func=_run_demo)


def _run_validate(args):
    from . import examples
    from .sim import uniform_noise
    from .validate import validate, save_json

    if args.example == "vdp":
        p, w, v = _vdp_setup(args)
        x0, prior = args.x0, args.prior
    else:
        p = examples.cubic_problem(args.constraints, Ne=args.Ne, Nc=args.Nc,
                                   phi=0.5 if args.phi is None else args.phi)
        lim = (0.0, 0.01) if args.constraints == "S01" else (0.0, 0.1)
        sd = 0.02 if args.constraints == "S01" else 0.2
        w = uniform_noise(*lim)
        v = lambda rng, n: rng.normal(0.0, sd, n)  # noqa: E731
        x0, prior = args.x0[:1] if len(args.x0) != 1 else args.x0, args.prior[:1]
    rep = validate(p, x0, prior, steps=args.steps, seed=args.seed, w=w, v=v,
                   sqp_iterations=args.sqp_iterations, progress=True)
    print(rep.table())
    os.makedirs(args.out, exist_ok=True)
    print(f"plot: {rep.plot(os.path.join(args.out, 'validate.png'))}")
    if args.json:
        save_json(rep, args.json)
        print(f"json: {args.json}")
    return 0


def _add_validate(sub):
    sp = sub.add_parser("validate", help="LTV-QP vs full NLP: per-step gaps and closed loop")
    _common(sp, steps=60)
    sp.add_argument("--example", choices=["vdp", "cubic"], default="vdp")
    sp.add_argument("--constraints", choices=["S01", "S02"], default="S01", help="cubic example set")
    sp.add_argument("--sqp-iterations", type=int, default=1)
    sp.set_defaults(func=_run_validate)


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
