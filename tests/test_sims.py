"""The paper-reproduction engine (package ``rtmhempc.sims``): seeds, records, Dask path, CLI smoke."""
import json
import os

import numpy as np
import pytest

from rtmhempc.sims import example1, example2
from rtmhempc.sims.runner import run_seed, run_sweep, save_records, flatten

TINY = dict(eps=(0.1,), Ne=(2,), Nc=(5,))


def _strip(records):
    """Records without wall-clock fields (the only non-deterministic part)."""
    out = []
    for r in records:
        r = {k: v for k, v in r.items() if k not in ("timing", "step_time")}
        out.append(json.loads(json.dumps(save_records([r])[0], sort_keys=True)))
    return out


def _tiny_tasks(runs=2, steps=12):
    return example2.build_tasks(runs, steps, seed=7, **TINY)


def test_run_seed_is_deterministic_and_distinct():
    assert run_seed(0, 3) == run_seed(0, 3)
    seeds = {run_seed(0, i) for i in range(50)}
    assert len(seeds) == 50
    assert run_seed(1, 0) != run_seed(0, 0)


def test_same_seed_same_records():
    tasks = _tiny_tasks()
    a = run_sweep(example2.run_task, tasks, workers=1, progress=False)
    b = run_sweep(example2.run_task, tasks, workers=1, progress=False)
    assert _strip(a) == _strip(b)
    # paired: both methods of run i see the same initial state
    x0 = {(r["method"], r["run"]): tuple(r["x0"]) for r in a}
    assert x0[("simultaneous", 0)] == x0[("independent", 0)]
    assert x0[("simultaneous", 0)] != x0[("simultaneous", 1)]


def test_record_schema():
    rec = example2.run_task(_tiny_tasks(1, 10)[0])
    for key in ("example", "eps", "Ne", "Nc", "phi", "method", "seed", "mse", "failures", "timing"):
        assert key in rec
    assert rec["example"] == "example2" and rec["method"] in ("simultaneous", "independent")
    assert np.isfinite(rec["mse"]) and rec["mse"] >= 0
    assert set(rec["failures"]) >= {"fallback_steps", "dead_at", "diverged", "failed"}
    assert rec["timing"]["mean_step_s"] > 0
    row = flatten(rec)
    assert "timing.mean_step_s" in row and "failures.failed" in row
    cells = example2.aggregate([rec])
    assert cells[0]["mse"] == pytest.approx(rec["mse"])


def test_process_pool_matches_serial():
    tasks = _tiny_tasks()
    a = run_sweep(example2.run_task, tasks, workers=1, progress=False)
    b = run_sweep(example2.run_task, tasks, workers=2, progress=False)
    assert _strip(a) == _strip(b)


def test_dask_local_cluster_matches_local():
    distributed = pytest.importorskip("dask.distributed")
    tasks = _tiny_tasks()
    local = run_sweep(example2.run_task, tasks, workers=1, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        via_address = run_sweep(example2.run_task, tasks, scheduler=cluster.scheduler_address,
                                progress=False)
    assert _strip(local) == _strip(via_address)


def test_cli_example2_smoke(tmp_path):
    from rtmhempc.cli import main

    js = tmp_path / "e2.json"
    rc = main(["sim", "example2", "--runs", "1", "--steps", "15", "--nlp-runs", "0",
               "--grid", json.dumps({"eps": [0.1], "Ne": [2], "Nc": [5]}), "--workers", "1",
               "--out", str(tmp_path / "out"), "--json", str(js), "--no-progress"])
    assert rc == 0
    data = json.loads(js.read_text())
    assert {(d["method"]) for d in data} == {"simultaneous", "independent"}
    for d in data:
        assert set(d) >= {"eps", "Ne", "Nc", "method", "mse"}
    out = tmp_path / "out"
    for f in ("records.json", "records.csv", "cells.csv", "example2_mse.png"):
        assert (out / f).stat().st_size > 0


def test_cli_example1_smoke(tmp_path):
    from rtmhempc.cli import main

    js = tmp_path / "e1.json"
    grid = {"nc_s02": [20], "design_n_max": 0, "omega_nc": [2], "pair_steps": 20, "omega_steps": 5}
    rc = main(["sim", "example1", "--runs", "1", "--steps", "20", "--grid", json.dumps(grid),
               "--workers", "2", "--out", str(tmp_path / "out"), "--json", str(js),
               "--no-progress"])
    assert rc == 0
    data = json.loads(js.read_text())
    assert {r["method"] for r in data["regulation"]} == {"simultaneous", "independent"}
    assert all(0.0 <= r["share"] <= 1.0 for r in data["regulation"])
    assert {r["set"] for r in data["Ne_minima"]} == {"S01", "S02"}
    out = tmp_path / "out"
    for f in ("records.json", "records.csv", "example1_pair.png", "example1_s02.png",
              "example1_omega.png"):
        assert (out / f).stat().st_size > 0


def test_ne_formula_matches_hand_computation():
    # P0 = 1e5, Qe = 15, Re = 1e3, a = 1, g = 3 * 0.766^2, K = 0.7326 (the paper's K)
    K, g = 0.7326, 3 * 0.766 ** 2
    c = (np.sqrt(1e-5 * 1e3) + np.sqrt(1e-5 * 15) * g) / (np.sqrt(15 * 1e3) * K)
    assert example1.ne_minimum(K) == int(np.ceil(4 * (2 + c) ** 2)) == 17
