"""Timing budget: deterministic worst-case cost of one generated step, against a deadline.

Measurement (deterministic, no wall clock):

* ``target="host"``: the generated C (``gcc -O2``) runs a replay main that
  feeds a recorded closed-loop measurement sequence (van der Pol from
  ``x0 = (1.5, -1)`` saturates ``u`` and the rate limit, so input and
  rate constraints are active) to ``<prefix>step()``. It runs under
  ``valgrind --tool=callgrind --toggle-collect=<prefix>step
  --dump-after=<prefix>step``: every dump holds the instructions (``Ir``)
  of exactly one call of ``step`` and its callees, so the counts are
  **per step**, not a loop total divided by the steps.
* ``target="cortex-m4"``: the same replay main cross-compiled with
  arm-none-eabi-gcc for the Cortex-M4F and run under QEMU ``mps2-an386``
  with ``-icount shift=6``; ``rt_insn_counter()`` read around each
  ``step()`` gives the instructions retired per step (exact to 1).

Both runs also print the QP iterations of every step. OSQP (``qp_solver="osqp"``):
the counts are fitted as ``instructions = a + b * iterations`` (least squares
for ``b``; ``a_worst = max_k(instructions_k - b * iterations_k)``, the worst
fixed part: linearisation, condensing, matrix update and KKT factorisation);
its ADMM iterations all cost the same. DAQP (``qp_solver="daqp"``, the
default): an iteration adds or removes one constraint of the working set and
its cost grows with the set, so ``b`` is the *worst* per-iteration cost seen in
the replay, ``b = max_k (instructions_k - a) / iterations_k`` over the steps
that called DAQP (``a`` the least-squares intercept of those steps), and
``a_worst = max_k(instructions_k - b * iterations_k)`` over all steps. Since the
generated solver stops at its cap (OSQP ``max_iter``, DAQP ``iter_limit``),
``a_worst + b * cap`` bounds a step (the worst case over the data's fixed parts;
a step with a different active set can still differ by a little, see
``docs/budget.md``).

Time model: ``seconds = instructions * CPI / clock``. The CPI is stated, not
measured: Cortex-M4F at 168 MHz with flash wait states and the ART
accelerator (STM32F4 class) ``CPI in [1.0, 1.5]``, 1.5 used for the verdict
(single-cycle ALU/FPU ops, 2-cycle loads, branch refills and wait states
on cache misses); host (out-of-order x86-64) ``CPI in [0.3, 1.0]``, 1.0 used
for the verdict (conservative; the real figure is nearer 0.3-0.5). Doubles
on the M4F are soft-float (~10-20x the float cost); the M4 default is float.
"""
from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .templates import render

__all__ = ["CPI_MODELS", "BudgetReport", "fit_counts", "fit_active_set", "verdict", "measure",
           "check", "replay_measurements", "default_cap", "NO_ITERATIONS"]

#: Cycles-per-instruction models: (optimistic, worst); the verdict uses the worst.
CPI_MODELS = {
    "cortex-m4": dict(cpi=(1.0, 1.5), precision="float", clock=168e6,
                      note="Cortex-M4F, flash wait states with ART accelerator; 1.5 for the verdict"),
    "host": dict(cpi=(0.3, 1.0), precision="double", clock=3.0e9,
                 note="out-of-order x86-64; 1.0 for the verdict (conservative)"),
}


def fit_active_set(instructions, iterations, solver_instructions=None):
    """Fit of an active-set solver's counts: worst per-iteration cost over the steps that ran it.

    With ``solver_instructions`` (the instructions of the solver's iteration loop in each
    step, DAQP's ``daqp_ldp``, measured): ``b = max_k solver_k / iterations_k`` over the steps
    that ran it (the dearest iterations seen, loop overhead included) and the fixed part of
    step k is ``instructions_k - solver_k``, ``a_worst`` its maximum. Without: ``a`` is the
    least-squares intercept of the steps with ``iterations >= 1`` (:func:`fit_counts` on
    them), ``b = max_k (instructions_k - a) / iterations_k`` over them and ``a_worst =
    max_k(instructions_k - b * iterations_k)`` over all steps (shortcut steps included).
    """
    ins = np.asarray(instructions, float).ravel()
    it = np.asarray(iterations, float).ravel()
    if ins.shape != it.shape or ins.size == 0:
        raise ValueError("instructions and iterations must be non-empty and of equal length")
    on = it >= 1
    if solver_instructions is not None:
        sv = np.asarray(solver_instructions, float).ravel()
        if sv.shape != ins.shape or np.any(sv < 0) or np.any(sv > ins):
            raise ValueError("solver_instructions must be one count per step within the step's")
        b = float(np.max(sv[on] / it[on])) if on.any() else 0.0
        fixed = ins - sv
        return dict(a=float(np.median(fixed)), b=b, a_worst=float(np.max(fixed)), r2=1.0)
    if not on.any():
        return dict(a=float(ins.mean()), b=0.0, a_worst=float(ins.max()), r2=0.0)
    f = fit_counts(ins[on], it[on])
    b = max(float(np.max((ins[on] - f["a"]) / it[on])), f["b"], 0.0)
    return dict(a=f["a"], b=b, a_worst=float(np.max(ins - b * it)), r2=f["r2"])


def fit_counts(instructions, iterations):
    """Fit ``instructions = a + b * iterations``.

    Returns
    -------
    dict with ``a`` (least-squares intercept), ``b`` (instructions per OSQP
    iteration), ``a_worst = max(instructions - b * iterations)`` and ``r2``.
    With one distinct iteration count ``b`` is 0 and ``a_worst`` the maximum.
    """
    ins = np.asarray(instructions, float).ravel()
    it = np.asarray(iterations, float).ravel()
    if ins.shape != it.shape or ins.size == 0:
        raise ValueError("instructions and iterations must be non-empty and of equal length")
    if np.ptp(it) == 0:
        return dict(a=float(ins.mean()), b=0.0, a_worst=float(ins.max()), r2=0.0)
    A = np.column_stack([np.ones_like(it), it])
    (a, b), *_ = np.linalg.lstsq(A, ins, rcond=None)
    b = max(float(b), 0.0)
    res = ins - (a + b * it)
    ss = np.sum((ins - ins.mean()) ** 2)
    return dict(a=float(a), b=b, a_worst=float(np.max(ins - b * it)),
                r2=float(1 - np.sum(res ** 2) / ss) if ss > 0 else 1.0)


@dataclass
class BudgetReport:
    """Verdict of one budget check (times in seconds)."""

    target: str
    clock: float
    budget: float
    cpi: tuple
    max_iter: int
    steps: int
    instructions_max: int
    instructions_median: float
    iterations_max: int
    iterations_median: float
    hit_cap_steps: int
    a: float
    b: float
    a_worst: float
    r2: float
    bound_instructions: float
    time_measured_worst: float
    time_bound: float
    passed: bool
    margin: float
    suggested_max_iter: int
    method: str = ""
    precision: str = ""
    problem: dict = field(default_factory=dict)
    horizons: list = field(default_factory=list)
    nonok_steps: int = -1      # steps whose C status was not ok (e.g. fallback at the cap); -1 unknown
    refused: str = ""          # why the verdict is refused (the replay left the bounds / diverged)
    qp_solver: str = "osqp"

    def table(self):
        lo, hi = self.cpi
        ok = "PASS" if self.passed else ("REFUSED" if self.refused else "FAIL")
        lines = [
            f"budget check: {self.target} ({self.precision}) at {self.clock / 1e6:g} MHz, "
            f"budget {self.budget * 1e3:.4g} ms, CPI {lo}-{hi} (verdict at {hi})",
            f"  method: {self.method}",
            f"  QP solver: {_CAP_MEANING[self.qp_solver]}",
            f"  steps measured {self.steps}; {self.qp_solver.upper()} iterations median "
            f"{self.iterations_median:g}, max {self.iterations_max} (cap {_CAP_NAME[self.qp_solver]}="
            f"{self.max_iter}, hit in {self.hit_cap_steps})",
            f"  instructions/step: median {self.instructions_median:,.0f}, max {self.instructions_max:,}",
            (f"  fit: instructions = {self.a:,.0f} + {self.b:,.0f} * iterations (r2 {self.r2:.3f}); "
             if self.qp_solver in ("osqp", "riccati") else
             f"  DAQP iterations: worst measured cost per iteration {self.b:,.0f} "
             f"(fixed part median {self.a:,.0f}); ") +
            f"worst fixed part {self.a_worst:,.0f}",
            f"  worst measured step: {self.time_measured_worst * 1e3:.4g} ms; bound at the cap "
            f"({self.bound_instructions:,.0f} instr): {self.time_bound * 1e3:.4g} ms",
            f"  verdict: {ok}, margin {self.margin * 1e3:+.4g} ms "
            f"({100 * self.margin / self.budget:+.1f} % of the budget)",
            f"  largest {_CAP_NAME[self.qp_solver]} that fits: {self.suggested_max_iter} (zero "
            f"margin: re-check at the chosen cap, capped steps change the replay)"
            if self.suggested_max_iter >= 0 else
            f"  largest {_CAP_NAME[self.qp_solver]} that fits: unknown (no iteration measured)",
        ]
        if self.refused:
            lines.append(f"  verdict refused: {self.refused}")
        if self.nonok_steps >= 0:
            lines.insert(3, f"  steps with a non-ok C status (fallback after the cap etc.): "
                            f"{self.nonok_steps}")
        for h in self.horizons:
            lines.append(f"  horizon Ne=Nc={h['N']}: worst fixed {h['a_worst']:,.0f} + "
                         f"{h['b']:,.0f}/iter -> bound {h['time_bound'] * 1e3:.4g} ms "
                         f"({'fits' if h['passed'] else 'does not fit'}; max_iter that fits "
                         f"{h['suggested_max_iter']})")
        return "\n".join(lines)

    def to_dict(self):
        d = asdict(self)
        d["cpi"] = list(self.cpi)
        return d


_CAP_NAME = {"osqp": "max_iter", "daqp": "iter_limit", "riccati": "iter_limit"}
_CAP_MEANING = {
    "osqp": "OSQP (ADMM); the cap max_iter bounds the ADMM iterations, each of equal cost "
            "(two triangular solves and products with A)",
    "daqp": "DAQP (dense dual active set); the cap iter_limit bounds the working-set changes "
            "(one constraint added or removed each), each priced at the worst one measured",
    "riccati": "structured path (Riccati-factored interior point); the cap iter_limit bounds "
               "the interior-point iterations, each of equal cost (two Riccati recursions over "
               "the stages and the sides' updates)",
}


def verdict(instructions, iterations, clock, budget, max_iter, cpi=(1.0, 1.5), target="custom",
            method="", precision="", problem=None, qp_solver="osqp", solver_instructions=None,
            qps=1):
    """Map per-step instruction counts to time and decide pass/fail.

    Parameters
    ----------
    instructions, iterations : array_like (steps,)
        Instructions and OSQP iterations of each measured step.
    clock : float
        Core clock in Hz.
    budget : float
        Seconds available per step.
    max_iter : int
        Iteration cap of the generated solver (OSQP ``max_iter``, DAQP ``iter_limit``).
    cpi : (float, float)
        Optimistic and worst cycles per instruction; the verdict uses the worst.
    qps : int
        QPs per step, each with the cap (the independent scheme: 2, its iterations summed):
        the bound prices ``qps * max_iter`` iterations.

    Returns
    -------
    BudgetReport
    """
    if not (np.isfinite(clock) and clock > 0):
        raise ValueError(f"clock must be a positive frequency in Hz, got {clock!r}")
    if not (np.isfinite(budget) and budget > 0):
        raise ValueError(f"budget must be a positive number of seconds, got {budget!r}")
    if isinstance(max_iter, bool) or int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    lo, hi = float(cpi[0]), float(cpi[1])
    if not 0 < lo <= hi:
        raise ValueError(f"cpi must be (optimistic, worst) with 0 < optimistic <= worst, got {cpi!r}")
    if qp_solver not in _CAP_NAME:
        raise ValueError(f"qp_solver must be one of {sorted(_CAP_NAME)}, got {qp_solver!r}")
    ins = np.asarray(instructions, float).ravel()
    its = np.asarray(iterations, int).ravel()
    fit = fit_counts(ins, its) if qp_solver in ("osqp", "riccati") else \
        fit_active_set(ins, its, solver_instructions)
    bound = max(fit["a_worst"] + fit["b"] * qps * max_iter, float(ins.max()))
    t_bound = bound * hi / clock
    cyc = budget * clock / hi
    if fit["b"] > 0:
        sug = int(math.floor((cyc - fit["a_worst"]) / (fit["b"] * qps)))
    else:
        sug = int(max_iter) if fit["a_worst"] <= cyc else 0
    sug = max(sug, 0)
    unpriced = its.max() < 1    # no step ran the solver: its iterations have no measured cost
    rep = BudgetReport(target, float(clock), float(budget), (lo, hi), int(max_iter), int(ins.size),
                        int(ins.max()), float(np.median(ins)), int(its.max()), float(np.median(its)),
                        int(np.sum(its >= max_iter)), fit["a"], fit["b"], fit["a_worst"], fit["r2"],
                        bound, float(ins.max()) * hi / clock, t_bound, bool(t_bound <= budget),
                        budget - t_bound, sug, method, precision, problem or {},
                        qp_solver=qp_solver)
    if unpriced:
        rep.passed, rep.suggested_max_iter, rep.refused = False, -1, NO_ITERATIONS
    return rep


#: why a verdict is refused when the replay never ran the QP solver
NO_ITERATIONS = ("no step of the replay ran the QP solver (0 iterations in every step: the "
                 "unconstrained shortcut or x0 = prior without noise), so the cost of its "
                 "iterations is unmeasured and the bound at the cap would price them at 0; "
                 "replay a transient (an x0 away from the prior, noise, or recorded measurements)")


# --- measurement on generated code ---------------------------------------------------------

def _main_source():
    """The replay program (one static file of the templates)."""
    return render("budget_replay_main.c")


def replay_measurements(problem, steps=60, x0=None, x_prior=None, seed=0, noise=None,
                        solver_options=None, measurements=None, warn=True, solver="daqp",
                        scheme="simultaneous"):
    """Measurements to replay on the generated step, with the Python reference.

    Parameters
    ----------
    problem : Problem
    steps : int
        Samples of the recorded closed loop (ignored with ``measurements``).
    x0 : array_like (nx,), optional
        True initial state of the recorded loop (default: ``x_prior``). Start it where the
        constraints become active to measure the worst steps (the examples use
        (1.5, -1) for van der Pol, 0.5 for the cubic system).
    x_prior : array_like (nx,), optional
        Prior of the controllers (default zeros).
    seed : int
    noise : (w, v), optional
        Process and output noise generators ``(rng, n) -> ndarray`` (default none).
    solver_options : dict, optional
        Settings of the Python reference (the generated code's).
    solver : str
        QP solver of the Python reference (the generated code's ``qp_solver``).
    measurements : array_like (steps, ny) or str/Path, optional
        The user's own measurements (``.npy``/``.csv``) instead of a recorded loop.
    warn : bool
        ``RuntimeWarning`` when the loop (or, for measurements, the estimate) leaves the
        state bounds or diverges.
    scheme : {"simultaneous", "independent"}
        The Python reference (``IndependentController`` for ``"independent"``).

    Returns
    -------
    rtmhempc.codegen.target.Replay
        ``y``, ``x_prior``, the reference ``u`` and the flags ``ok``, ``left_bounds``,
        ``diverged``, ``warnings``.
    """
    from .target import record_closed_loop, reference_on_measurements

    if measurements is not None:
        return reference_on_measurements(problem, measurements, x_prior,
                                         solver_options=solver_options, solver=solver, warn=warn,
                                         scheme=scheme)
    return record_closed_loop(problem, x0, x_prior, steps, solver_options=solver_options,
                              seed=seed, noise=noise, solver=solver, warn=warn, scheme=scheme)


def _parse(out, m4):
    rows = []
    for line in out.splitlines():
        f = line.split()
        if f and f[0] == "S":
            rows.append([int(v) for v in f[1:]])
    if not rows:
        raise RuntimeError(f"no step lines in the replay output:\n{out[-1500:]}")
    if len({len(r) for r in rows}) != 1:
        raise RuntimeError(f"replay step lines of different lengths:\n{out[-1500:]}")
    rows = np.array(rows)
    return rows[:, 1], rows[:, 2], (rows[:, 3] if m4 else None), \
        (rows[:, 4] if m4 and rows.shape[1] > 4 else None)


def _host_counts(gen, build, Y, x_prior, prefix):
    from .binding import compile_objects, run
    from .generator import PROJECT_CFLAGS
    from .target import _write_replay

    if shutil.which("valgrind") is None:
        raise RuntimeError("target host needs valgrind on PATH (apt: valgrind)")
    replay = gen.out_dir / "rtm_replay_data.c"
    _write_replay(gen, replay, Y, x_prior)
    main = build / "budget_main.c"
    main.write_text(_main_source())
    objs = compile_objects(gen, build, cc="gcc", opt="-O2", extra=["-g"])
    inc = [f"-I{d}" for d in gen.include_dirs]
    fl = ["-fsingle-precision-constant"] if gen.precision == "float" else []
    for s in (main, replay):
        o = build / "obj" / f"budget_{s.stem}.o"
        run(["gcc", "-O2", "-g", *PROJECT_CFLAGS, *fl, *inc, "-c", str(s), "-o", str(o)])
        objs.append(o)
    exe = build / "budget_replay"
    run(["gcc", *map(str, objs), "-lm", "-o", str(exe)])
    outbase = build / "callgrind.out"
    for old in build.glob("callgrind.out*"):
        old.unlink()
    cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={outbase}",
           f"--toggle-collect={prefix}step", f"--dump-after={prefix}step", "--dump-instr=no",
           str(exe)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    if p.returncode != 0:
        raise RuntimeError(f"callgrind failed: {' '.join(cmd)}\n{p.stderr[-2000:]}")
    status, iters, _, _ = _parse(p.stdout, False)
    dumps = sorted(build.glob("callgrind.out.*"), key=lambda q: int(q.suffix[1:]))
    counts, ldp = [], []
    for d in dumps:
        text = d.read_text()
        m = re.search(r"^(?:summary|totals):\s+(\d+)", text, re.M)
        if m and int(m.group(1)) > 0:
            counts.append(int(m.group(1)))
            # DAQP's iterations: the controller's solver, or both of the independent scheme's
            ldp.append(sum(_inclusive_calls(text, f"{part.prefix}daqp__daqp_ldp")
                           for part in gen.parts or (gen,)))
    if len(counts) != len(iters):
        raise RuntimeError(f"{len(counts)} callgrind dumps for {len(iters)} steps")
    solver = np.array(ldp) if gen.qp_solver == "daqp" else None
    return np.array(counts), iters, status, " ".join(cmd), solver


def _inclusive_calls(text, name):
    """Inclusive instructions of all calls to function ``name`` in one callgrind dump (the
    cost line after each ``cfn=<name>`` / ``calls=`` pair; names may be compressed to ids)."""
    ids, total, want = {}, 0, False
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith(("fn=", "cfn=")):
            m = re.match(r"c?fn=(?:\((\d+)\))?\s*(.*)", line)
            fid, fname = m.group(1), m.group(2).strip()
            if fid and fname:
                ids[fid] = fname
            cur = fname or ids.get(fid, "")
            want = line.startswith("cfn=") and cur == name
        elif line.startswith("calls=") and want and i + 1 < len(lines):
            parts = lines[i + 1].split()
            if len(parts) >= 2:
                total += int(parts[1])
            want = False
    return total


def _m4_counts(gen, build, Y, x_prior):
    from .generator import PROJECT_CFLAGS
    from .binding import compile_objects, run
    from .target import (M4_ARCH, M4_COMMON, QEMU_CMD, TARGET_DIR, _write_replay,
                                 require_arm_toolchain)

    require_arm_toolchain()
    replay = gen.out_dir / "rtm_replay_data.c"
    _write_replay(gen, replay, Y, x_prior)
    main = build / "budget_main.c"
    main.write_text(_main_source())
    objs = compile_objects(gen, build, cc="arm-none-eabi-gcc", arch=M4_ARCH, opt="-O2",
                           extra=[*M4_COMMON, "-DRTM_DAQP_PROFILE", f"-I{TARGET_DIR}"])
    inc = [f"-I{d}" for d in gen.include_dirs] + [f"-I{TARGET_DIR}"]
    fl = ["-fsingle-precision-constant"] if gen.precision == "float" else []
    srcs = [(main, fl + ["-DRTM_BUDGET_M4"]), (replay, fl), (TARGET_DIR / "startup.c", []),
            (TARGET_DIR / "semihost.c", []), (TARGET_DIR / "rt_target.c", [])]
    for s, extra in srcs:
        o = build / "obj" / f"m4b_{Path(s).stem}.o"
        run(["arm-none-eabi-gcc", *M4_ARCH, "-O2", *PROJECT_CFLAGS, *M4_COMMON, *extra, *inc,
             "-c", str(s), "-o", str(o)])
        objs.append(o)
    elf = build / "budget.elf"
    run(["arm-none-eabi-gcc", *M4_ARCH, "--specs=rdimon.specs", "-nostartfiles",
         "-T", str(TARGET_DIR / "mps2_an386.ld"), "-Wl,--gc-sections", *map(str, objs), "-lm",
         "-o", str(elf)])
    log = build / "budget.out"
    if log.exists():
        log.unlink()
    cmd = [*QEMU_CMD, "-chardev", f"file,id=shc,path={log}",
           "-semihosting-config", "enable=on,target=native,chardev=shc", "-kernel", str(elf)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL)
    out = log.read_text() if log.exists() else ""
    if p.returncode != 0:
        raise RuntimeError(f"QEMU run failed ({p.returncode}): {' '.join(cmd)}\n{out[-1500:]}")
    status, iters, counts, ldp = _parse(out, True)
    return counts, iters, status, " ".join(cmd), ldp


def _solver_of(problem, qp_solver):
    """The generated code's QP solver: ``qp_solver``, or generate's default for ``problem``."""
    if qp_solver is not None:
        return qp_solver
    from .generator import default_qp_solver

    return default_qp_solver(problem)


def default_cap(qp_solver):
    """The iteration cap of the generated solver when none is given (its default setting)."""
    from . import generator as codegen

    if qp_solver == "daqp":
        return int(codegen.daqp_codegen_settings()["iter_limit"])
    if qp_solver == "riccati":
        return int(codegen.riccati_codegen_settings()["iter_limit"])
    return int(codegen.codegen_defaults("double")["max_iter"])


def _generated_options(qp_solver, precision, solver_options, max_iter):
    """Settings of the measured build (and of its Python reference) with the cap ``max_iter``."""
    from . import generator as codegen

    if qp_solver == "daqp":
        opts = codegen.daqp_codegen_settings(solver_options)
        opts["iter_limit"] = int(max_iter)
    elif qp_solver == "riccati":
        opts = codegen.riccati_codegen_settings(dict(solver_options or {}, iter_limit=int(max_iter)),
                                                precision)
    else:
        opts = codegen.codegen_defaults(precision)
        opts.update(solver_options or {})
        opts["max_iter"] = int(max_iter)
    return opts


def measure(problem, target="host", max_iter=None, steps=60, precision=None, build_dir=None,
            solver_options=None, Y=None, x_prior=None, linsys="dense", x0=None, noise=None,
            seed=0, qp_solver="daqp", scheme="simultaneous"):
    """Per-step instruction counts and QP iterations of the generated step of ``problem``.

    ``solver_options`` (e.g. ``unconstrained_first``), ``qp_solver`` and ``linsys`` go to
    :func:`rtmhempc.codegen.generate` (the replayed Python loop gets the same solver and
    options); ``max_iter`` (default :func:`default_cap`) is the solver's cap (OSQP
    ``max_iter``, DAQP ``iter_limit``). ``scheme`` as ``generate``: with ``"independent"`` a
    step is both QPs (its iterations summed; each QP has the cap).
    ``Y`` (array (steps, ny), or a ``Replay``) is replayed as given; otherwise
    :func:`replay_measurements` records a loop from ``x0``, ``x_prior``, ``noise``, ``seed``.

    Returns
    -------
    dict with ``instructions``, ``iterations``, ``status`` (arrays), ``method``
    (the exact command), ``precision`` and ``replay`` (the Replay, or None for a plain ``Y``).
    """
    from . import generator as codegen

    if target not in CPI_MODELS:
        raise ValueError(f"target must be one of {sorted(CPI_MODELS)}, got {target!r}")
    precision = precision or CPI_MODELS[target]["precision"]
    qp_solver = _solver_of(problem, qp_solver)
    max_iter = default_cap(qp_solver) if max_iter is None else max_iter
    opts = _generated_options(qp_solver, precision, solver_options, max_iter)
    build = Path(build_dir) if build_dir else Path(tempfile.mkdtemp(prefix="rtmhempc_budget_"))
    build.mkdir(parents=True, exist_ok=True)
    from .target import Replay

    replay = None
    if Y is None:
        Y = replay_measurements(problem, steps, x0=x0, x_prior=x_prior, seed=seed, noise=noise,
                                solver_options=opts, solver=qp_solver, scheme=scheme)
    if isinstance(Y, Replay):
        replay, Y, x_prior = Y, Y.y, Y.x_prior if x_prior is None else x_prior
    x_prior = np.zeros(problem.model.nx) if x_prior is None else x_prior
    gen = codegen.generate(problem, build / "gen", precision=precision, solver_options=opts,
                           x_prior=x_prior, target=target, linsys=linsys, verbose=False,
                           qp_solver=qp_solver, scheme=scheme)
    if target == "host":
        ins, its, st, cmd, ldp = _host_counts(gen, build, Y, x_prior, gen.prefix)
        method = (f"callgrind Ir per call of {gen.prefix}step (toggle-collect + dump-after), "
                  f"gcc -O2, {precision}: {cmd}")
    else:
        ins, its, st, cmd, ldp = _m4_counts(gen, build, Y, x_prior)
        method = (f"QEMU mps2-an386 -icount shift=6, rt_insn_counter() around each "
                  f"{gen.prefix}step, arm-none-eabi-gcc -O2 -mfpu=fpv4-sp-d16, {precision}")
    method += (f"; scheme={scheme}, qp_solver={qp_solver}" + (f", linsys={linsys}" if qp_solver == "osqp" else "")
               + f", unconstrained_first={opts['unconstrained_first']}")
    return dict(instructions=ins, iterations=its, status=st, method=method, precision=precision,
                build_dir=str(build), replay=replay, solver_instructions=ldp)


def check(problem, target="host", clock=None, budget=0.01, max_iter=None, steps=60, cpi=None,
          precision=None, build_dir=None, horizons=(), problem_factory=None,
          solver_options=None, linsys="dense", x0=None, x_prior=None, measurements=None,
          noise=None, seed=0, qp_solver="daqp", scheme="simultaneous"):
    """Measure and judge: :func:`measure` then :func:`verdict` (``scheme`` as ``generate``).

    ``horizons`` (with ``problem_factory(N) -> Problem``) repeats the
    measurement for ``Ne = Nc = N`` and reports which horizons fit.
    The replay is :func:`replay_measurements` (``x0``, ``x_prior``, ``noise``, ``seed``, or
    the user's ``measurements``): when it leaves the state bounds or diverges, the verdict
    is refused (``passed`` False, ``refused`` says why) since such steps say nothing about
    the controller in operation.
    """
    m = CPI_MODELS.get(target)
    if m is None:
        raise ValueError(f"target must be one of {sorted(CPI_MODELS)}, got {target!r}")
    clock = m["clock"] if clock is None else clock
    cpi = m["cpi"] if cpi is None else cpi
    qp_solver = _solver_of(problem, qp_solver)
    max_iter = default_cap(qp_solver) if max_iter is None else max_iter
    replay = _check_replay(problem, steps, x0, x_prior, seed, noise, solver_options, precision,
                           target, max_iter, measurements, qp_solver, scheme)
    r = measure(problem, target, max_iter, steps, precision, build_dir, solver_options,
                Y=replay, linsys=linsys, qp_solver=qp_solver, scheme=scheme)
    rep = verdict(r["instructions"], r["iterations"], clock, budget, max_iter, cpi, target,
                  r["method"], r["precision"],
                  dict(model=problem.model.name, Ne=problem.Ne, Nc=problem.Nc, scheme=scheme),
                  qp_solver, r["solver_instructions"], qps=2 if scheme == "independent" else 1)
    rep.nonok_steps = int(np.sum(np.asarray(r["status"]) != 0))
    if not replay.ok:
        rep.passed = False
        rep.refused = "; ".join(([rep.refused] if rep.refused else []) + list(replay.warnings))
    for N in horizons:
        pN = problem_factory(N)
        rpN = replay if measurements is not None else \
            _check_replay(pN, steps, x0, x_prior, seed, noise, solver_options, precision, target,
                          max_iter, None, qp_solver, scheme)
        rN = measure(pN, target, max_iter, steps, precision, solver_options=solver_options,
                     linsys=linsys, Y=rpN, qp_solver=qp_solver, scheme=scheme)
        vN = verdict(rN["instructions"], rN["iterations"], clock, budget, max_iter, cpi, target,
                     qp_solver=qp_solver, solver_instructions=rN["solver_instructions"],
                     qps=2 if scheme == "independent" else 1)
        vN.passed = vN.passed and rpN.ok
        rep.horizons.append(dict(N=N, a_worst=vN.a_worst, b=vN.b, time_bound=vN.time_bound,
                                 passed=vN.passed, suggested_max_iter=vN.suggested_max_iter,
                                 instructions_max=vN.instructions_max))
    return rep


def _check_replay(problem, steps, x0, x_prior, seed, noise, solver_options, precision, target,
                  max_iter, measurements, qp_solver="daqp", scheme="simultaneous"):
    """The replay of :func:`check`, recorded with the solver and options :func:`measure`
    generates."""
    opts = _generated_options(qp_solver, precision or CPI_MODELS[target]["precision"],
                              solver_options, max_iter)
    return replay_measurements(problem, steps, x0=x0, x_prior=x_prior, seed=seed, noise=noise,
                               solver_options=opts, measurements=measurements, solver=qp_solver,
                               scheme=scheme)


def save_json(report, path):
    with open(path, "w") as fh:
        json.dump(report.to_dict(), fh, indent=1)
    return path
