"""Scaling table: generated-C instructions per step and static RAM against the horizon and nx.

    python benchmarks/scaling.py                 # short sweep (minutes)
    python benchmarks/scaling.py --full          # Ne + Nc in {20, 40, 80, 160}, nx in {2, 4, 8, 12}
    python benchmarks/scaling.py --N 20 40 --nx 2 12 --steps 5 --out table.md

One plant per state dimension, each from :mod:`rtmhempc.examples` with ``Ne = Nc = N / 2``:
van der Pol (nx = 2), the cart-pole (4), the rotating masses (8), the quadrotor with noise on
every state (12). For each QP path of the code generator (``qp_solver``: dense DAQP, and the
structured one when this version has it) and each (N, nx):

* instructions per step: callgrind's ``Ir`` per call of the generated ``step`` (host, double,
  gcc -O2), median and max over a replay of ``--steps`` closed-loop steps recorded with the
  Python twin (``rtmhempc.codegen.budget.measure``);
* static RAM: ``rtmhempc.codegen.size.estimate`` of the Cortex-M4F float tree (``.data +
  .bss``, the generator's own estimate; the softened QP off, so that the figure is the QP's).

The growth exponent is the least-squares slope of ``log(value)`` against ``log(N)`` (per nx)
and against ``log(nx)`` (per N): 1 is linear, 2 quadratic. Figures are measured, never
asserted; a cell that cannot be measured says why.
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

import rtmhempc as rm  # noqa: E402

#: plant of each state dimension: (label, problem factory of (Ne, Nc), x0, x_prior)
PLANTS = {
    2: ("van der Pol", lambda Ne, Nc: rm.examples.van_der_pol_problem(Ne=Ne, Nc=Nc),
        [1.5, -1.0], [0.0, 0.0]),
    4: ("cart-pole", lambda Ne, Nc: rm.examples.cart_pole_problem(Ne=Ne, Nc=Nc),
        list(rm.examples.CART_POLE_X0), [0.0] * 4),
    8: ("rotating masses", lambda Ne, Nc: rm.examples.rotating_masses_problem(Ne=Ne, Nc=Nc),
        list(rm.examples.ROTATING_MASSES_X0), [0.0] * 8),
    12: ("quadrotor", lambda Ne, Nc: rm.examples.quadrotor_problem(Ne=Ne, Nc=Nc),
         list(rm.examples.QUADROTOR_X0), [0.0] * 12),
}
#: the generator's QP paths, in the order of the table ("riccati": the structured path)
PATHS = ("daqp", "riccati")
FULL_N, FULL_NX = (20, 40, 80, 160), (2, 4, 8, 12)
SHORT_N, SHORT_NX = (20, 40), (2, 4, 8, 12)


def available_paths():
    """The paths of :data:`PATHS` that this version's ``generate`` accepts."""
    from rtmhempc.codegen import generator
    have = getattr(generator, "QP_SOLVERS", ("daqp", "osqp"))
    return [p for p in PATHS if p in have]


def _short(exc, limit=160):
    s = " ".join(str(exc).split())
    return s if len(s) <= limit else s[:limit - 3] + "..."


def measure_cell(nx, N, path, steps, work):
    """``dict(ins_med, ins_max, ram, nz, m, seconds)`` of one (nx, N, path), or ``dict(error)``."""
    from rtmhempc.codegen import budget
    from rtmhempc.codegen.size import estimate

    label, make, x0, xp = PLANTS[nx]
    t0 = time.perf_counter()
    try:
        p = make(N // 2, N - N // 2)
        gen = rm.codegen.generate(p, Path(work) / f"ram_{nx}_{N}_{path}", precision="float",
                                  target="cortex-m4", qp_solver=path, soften=False,
                                  x_prior=np.asarray(xp, float), verbose=False)
        ram = estimate(gen, "cortex-m4").ram_bytes
        r = budget.measure(p, "host", steps=steps, precision="double", x0=np.asarray(x0, float),
                           x_prior=np.asarray(xp, float), qp_solver=path,
                           build_dir=Path(work) / f"ins_{nx}_{N}_{path}")
    except Exception as exc:        # a cell that cannot be measured says why; the table goes on
        return dict(error=f"{type(exc).__name__}: {_short(exc)}")
    ins = np.asarray(r["instructions"], float)
    return dict(ins_med=float(np.median(ins)), ins_max=float(ins.max()), ram=int(ram),
                nz=int(gen.dims["nz"]), m=int(gen.dims["m"]), seconds=time.perf_counter() - t0,
                ok=int(np.sum(np.asarray(r["status"]) == 0)), steps=len(ins))


def growth(xs, ys):
    """Least-squares slope of log(y) against log(x) (NaN with fewer than two points)."""
    pts = [(x, y) for x, y in zip(xs, ys) if y is not None and np.isfinite(y) and y > 0]
    if len(pts) < 2:
        return float("nan")
    lx, ly = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(lx, ly, 1)[0])


def _fmt(v, unit):
    if v is None or not np.isfinite(v):
        return "-"
    if unit == "M":
        return f"{v / 1e6:.3g} M"
    return f"{v / 1024:.1f} KiB"


def _exp(v):
    return "-" if not np.isfinite(v) else f"{v:.2f}"


def table(results, Ns, nxs, path, key, unit, title):
    """Markdown lines: one row per nx, one column per N, the exponents in N and in nx."""
    val = lambda nx, N: results.get((nx, N, path), {}).get(key)  # noqa: E731
    lines = [f"**{title}** (`qp_solver=\"{path}\"`)", "",
             "| nx (plant) | " + " | ".join(f"N = {N}" for N in Ns) + " | exponent in N |",
             "|---|" + "---:|" * (len(Ns) + 1)]
    for nx in nxs:
        cells = []
        for N in Ns:
            c = results.get((nx, N, path), {})
            cells.append(f"not measured: {c['error']}" if "error" in c else _fmt(val(nx, N), unit))
        lines.append(f"| {nx} ({PLANTS[nx][0]}) | " + " | ".join(cells) +
                     f" | {_exp(growth(Ns, [val(nx, N) for N in Ns]))} |")
    lines.append("| exponent in nx | " + " | ".join(
        _exp(growth(nxs, [val(nx, N) for nx in nxs])) for N in Ns) + " | |")
    return lines + [""]


def report(results, Ns, nxs, paths, steps, missing):
    """The whole table as markdown lines."""
    lines = [f"Ne = Nc = N / 2; {steps} replayed steps per cell; instructions: callgrind Ir of the "
             "generated double step (host, gcc -O2); RAM: the generator's Cortex-M4F float "
             "estimate (.data + .bss, softened QP off).", ""]
    for path in paths:
        lines += table(results, Ns, nxs, path, "ins_med", "M", "C instructions per step (median)")
        lines += table(results, Ns, nxs, path, "ins_max", "M", "C instructions per step (max)")
        lines += table(results, Ns, nxs, path, "ram", "K", "static RAM, Cortex-M4F float")
    for path in missing:
        lines += [f"`qp_solver=\"{path}\"`: not in this version of the code generator.", ""]
    return lines


def page_header(cmd):
    """The heading and introduction of the docs page ``--out`` writes."""
    return ["# Scaling of the generated C with the horizon and the state dimension", "",
            f"Generated by `{cmd or 'python benchmarks/scaling.py'}` (see the script's docstring "
            "for the plants and the method; `--full` runs Ne + Nc in {20, 40, 80, 160} and nx in "
            "{2, 4, 8, 12}). The dense path forms the condensed Hessian (nz = nx (1 + Ne) + nu Nc "
            "variables) and factors it: its time grows as N nx nz^2 + nz^3 and its static RAM as "
            "nz^2 + (N + 1) nk nz + m nz (nk of the nx state rows kept: the boxed ones), so the "
            "exponent in N approaches 3 for time and 2 for RAM as the horizon grows. "
            "[benchmarks.md](benchmarks.md) has the closed-loop times.", ""]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true",
                    help=f"the whole grid: N in {FULL_N}, nx in {FULL_NX} (long)")
    ap.add_argument("--N", type=int, nargs="+", help="Ne + Nc values (even)")
    ap.add_argument("--nx", type=int, nargs="+", choices=sorted(PLANTS), help="state dimensions")
    ap.add_argument("--steps", type=int, default=5, help="replayed steps per cell (default 5)")
    ap.add_argument("--paths", nargs="+", choices=PATHS, help="QP paths (default: all available)")
    ap.add_argument("--out", help="also write the markdown table to this file")
    a = ap.parse_args(argv)
    argv = sys.argv[1:] if argv is None else argv
    Ns = tuple(a.N or (FULL_N if a.full else SHORT_N))
    nxs = tuple(a.nx or (FULL_NX if a.full else SHORT_NX))
    if any(N < 2 or N % 2 for N in Ns):
        ap.error("--N values must be even and >= 2 (Ne = Nc = N / 2)")
    have = available_paths()
    paths = [p for p in (a.paths or PATHS) if p in have]
    missing = [p for p in (a.paths or PATHS) if p not in have]
    results = {}
    with tempfile.TemporaryDirectory(prefix="rtm_scaling_") as work:
        for path in paths:
            for nx in nxs:
                for N in Ns:
                    c = measure_cell(nx, N, path, a.steps, work)
                    results[(nx, N, path)] = c
                    msg = c.get("error") or (f"{c['ins_med'] / 1e6:.3g} M instr median, "
                                             f"{c['ram'] / 1024:.1f} KiB RAM, nz {c['nz']}, "
                                             f"{c['ok']}/{c['steps']} ok, {c['seconds']:.0f} s")
                    print(f"{path} nx={nx} N={N}: {msg}", flush=True)
    lines = report(results, Ns, nxs, paths, a.steps, missing)
    print("\n".join(lines))
    if a.out:
        shown = [v for v in argv if not v.startswith("--out") and v != a.out]
        cmd = " ".join(["python benchmarks/scaling.py"] + shown)
        Path(a.out).write_text("\n".join(page_header(cmd) + lines) + "\n")
    return results


if __name__ == "__main__":
    main()
