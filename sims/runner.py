"""Monte Carlo engine: reproducible seeds, local processes or a Dask cluster.

A *task* is a plain dict (picklable, JSON-able) naming what to run; a
*record* is the plain dict one run returns. ``run_sweep`` maps a task
function over tasks either with a ``ProcessPoolExecutor`` (default, one
worker per core) or on a Dask distributed cluster (``scheduler=ADDRESS`` or
an existing ``Client``), and returns the records in task order, so the two
paths give identical records for the same tasks.

Seeds: run ``i`` of a sweep with base seed ``b`` uses the integer
``run_seed(b, i)`` drawn from ``numpy.random.SeedSequence([b, i])``. Every
cell and every method of a sweep uses the same seed for the same run index
(common random numbers: same initial state, same noise sequence), so the
comparisons between methods are paired.
"""
from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

__all__ = ["run_seed", "run_sweep", "save_records", "save_json", "load_records", "flatten", "quiet_stdout"]


def run_seed(base_seed, run_index):
    """The integer seed of run ``run_index`` of a sweep with ``base_seed``."""
    ss = np.random.SeedSequence([int(base_seed), int(run_index)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


@contextlib.contextmanager
def quiet_stdout():
    """Silence C-level writes to fd 1 (OSQP prints update errors with printf)."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        try:
            sys.stdout.flush()
        except ValueError:
            pass
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _call(fn, task):
    with quiet_stdout():
        return fn(task)


def _progress(total, desc, enabled):
    if not enabled:
        return None
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="run", file=sys.stderr, dynamic_ncols=True)


def run_sweep(fn, tasks, workers=None, scheduler=None, progress=True, desc="runs"):
    """Run ``fn(task)`` for every task; return the records in task order.

    Parameters
    ----------
    fn : callable
        Module-level (picklable) function ``task -> record``.
    tasks : list of dict
    workers : int, optional
        Local worker processes (default ``os.cpu_count()``); 1 runs in this
        process. Ignored with a scheduler.
    scheduler : str or distributed.Client, optional
        Address of a Dask scheduler (``tcp://host:8786``), or a Client.
    progress : bool
        Show a tqdm progress bar on stderr.
    """
    tasks = list(tasks)
    bar = _progress(len(tasks), desc, progress)
    try:
        if scheduler is not None:
            return _run_dask(fn, tasks, scheduler, bar)
        workers = (os.cpu_count() or 1) if workers is None else int(workers)
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        if workers == 1 or len(tasks) <= 1:
            out = []
            for t in tasks:
                out.append(_call(fn, t))
                if bar is not None:
                    bar.update()
            return out
        out = [None] * len(tasks)
        with ProcessPoolExecutor(max_workers=workers) as ex:
            futs = {ex.submit(_call, fn, t): i for i, t in enumerate(tasks)}
            for f in as_completed(futs):
                out[futs[f]] = f.result()
                if bar is not None:
                    bar.update()
        return out
    finally:
        if bar is not None:
            bar.close()


def _run_dask(fn, tasks, scheduler, bar):
    from dask.distributed import Client, as_completed as das_completed

    own = not isinstance(scheduler, Client)
    client = Client(scheduler) if own else scheduler
    try:
        futs = client.map(_call, [fn] * len(tasks), tasks, pure=False)
        for _ in das_completed(futs):
            if bar is not None:
                bar.update()
        return list(client.gather(futs))
    finally:
        if own:
            client.close()


# ---------------------------------------------------------------- records I/O

def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if math.isfinite(v) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def flatten(record, prefix=""):
    """One CSV row: nested dicts become ``a.b`` columns; lists are dropped."""
    row = {}
    for k, v in record.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            row.update(flatten(v, key + "."))
        elif isinstance(v, (list, tuple, np.ndarray)):
            continue
        else:
            row[key] = v
    return row


def save_records(records, json_path=None, csv_path=None):
    """Write records as a JSON list and/or CSV (scalar fields only)."""
    records = [_jsonable(r) for r in records]
    if json_path:
        os.makedirs(os.path.dirname(os.path.abspath(json_path)), exist_ok=True)
        with open(json_path, "w") as fh:
            json.dump(records, fh, indent=1, sort_keys=True)
    if csv_path:
        os.makedirs(os.path.dirname(os.path.abspath(csv_path)), exist_ok=True)
        rows = [flatten(r) for r in records]
        cols = []
        for r in rows:
            cols += [c for c in r if c not in cols]
        with open(csv_path, "w", newline="") as fh:
            wr = csv.DictWriter(fh, fieldnames=cols)
            wr.writeheader()
            for r in rows:
                wr.writerow(r)
    return records


def save_json(obj, path):
    """Write any JSON-able object (numpy scalars/arrays converted, NaN -> null)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        json.dump(_jsonable(obj), fh, indent=1, sort_keys=True)
    return path


def load_records(json_path):
    with open(json_path) as fh:
        return json.load(fh)
