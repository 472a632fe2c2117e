"""``rtmhempc sim``: argument handling (the parser lives in ``rtmhempc.cli._add_sim``)."""
from __future__ import annotations

import json
import os
import time

__all__ = ["QUICK", "FULL", "run_sim"]

#: --quick: fewer and shorter runs, same grid (sized from measured run times on 2 cores)
QUICK = {"example1": dict(runs=20, steps=120, design_n_max=30), "example2": dict(runs=10, steps=100, nlp_runs=3)}
#: default (full) settings: the paper's 100 runs
FULL = {"example1": dict(runs=100, steps=200, design_n_max=70), "example2": dict(runs=100, steps=150, nlp_runs=20)}


def run_sim(args):
    cfg = dict((QUICK if args.quick else FULL)[args.example])
    if args.runs is not None:
        cfg["runs"] = args.runs
    if args.steps is not None:
        cfg["steps"] = args.steps
    if args.nlp_runs is not None and args.example == "example2":
        cfg["nlp_runs"] = args.nlp_runs
    grid = json.loads(args.grid) if args.grid else {}
    if args.example == "example1":
        grid = {"design_n_max": cfg["design_n_max"], **grid}
    out = args.out or os.path.join("out", args.example)
    common = dict(seed=args.seed, out=out, json_path=args.json, workers=args.workers,
                  scheduler=args.scheduler, progress=not args.no_progress, grid=grid or None,
                  solver=args.solver)
    t0 = time.perf_counter()
    if args.example == "example2":
        from . import example2
        res = example2.main(runs=cfg["runs"], steps=cfg["steps"], nlp_runs=cfg["nlp_runs"], **common)
        print(example2.format_table(res["cells"]))
    else:
        from . import example1
        res = example1.main(runs=cfg["runs"], mc_steps=cfg["steps"], **common)
        print(example1.format_summary(res["summary"]))
    print(f"{len(res['records'])} runs in {time.perf_counter() - t0:.1f} s; records, plots in {out}/")
    for p in res["pngs"]:
        print(f"plot: {p}")
    if args.json:
        print(f"json: {args.json}")
    return 0
