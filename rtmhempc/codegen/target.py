"""Cortex-M4F (QEMU mps2-an386) build and replay run of generated code.

The firmware replays a measurement sequence recorded from a Python closed
loop (embedded as a const array), prints the raw bits of every ``u_k`` and
the instructions retired per step, and ends with the stack high-water mark;
``run_cortex_m4`` parses that and compares the inputs with a reference.
Reuses ``codegen/targets/cortex-m4`` (startup, linker script, semihosting,
``rt_insn_counter`` under ``-icount shift=6``, stack painting).

Public API (docs/codegen.md): :func:`record_closed_loop` (a Python closed
loop to replay, checked against the state bounds) or
:func:`reference_on_measurements` (the user's own measurements), both
giving a :class:`Replay`; :func:`build_cortex_m4` / :func:`run_cortex_m4`
(or :func:`replay_cortex_m4`, both in one call) giving an :class:`M4Result`;
:func:`load_measurements` reads a ``.npy``/``.csv`` file.
:func:`build_cortex_m4_firmware` links several generated trees (any mix of
precisions, models and QP solvers, distinct prefixes) and the user's own C
into one firmware that steps every controller in turn; :func:`run_cortex_m4`
runs it too (one :class:`M4Result` per controller in ``controllers``).
"""
from __future__ import annotations


import re
import shutil
import struct
import subprocess
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .ctext import _carray, _fmt
from .options import M4_ARCH, M4_COMMON, PROJECT_CFLAGS
from .templates import CODEGEN_DIR
from .binding import BuildError, compile_objects, run
from .contract_c import include
from .templates import render

__all__ = ["TARGET_DIR", "M4_ARCH", "build_cortex_m4", "build_cortex_m4_firmware",
           "run_cortex_m4", "replay_cortex_m4",
           "M4Result", "Replay", "record_closed_loop", "reference_on_measurements",
           "load_measurements", "trajectory_faults", "require_arm_toolchain"]

#: a replayed trajectory "diverges" when some |x_i| exceeds this factor times
#: max(1, |x0|, |x_ref|, |x_prior|) (or is not finite)
DIVERGENCE_FACTOR = 10.0

TARGET_DIR = CODEGEN_DIR / "targets" / "cortex-m4"
# semihosting console into a file (QEMU otherwise writes it to the controlling terminal)
QEMU_CMD = ["qemu-system-arm", "-M", "mps2-an386", "-nographic", "-monitor", "none",
            "-serial", "none", "-icount", "shift=6,align=off,sleep=off"]
FLASH_SECTIONS = (".isr_vector", ".text", ".rodata", ".ARM.extab", ".ARM.exidx",
                  ".preinit_array", ".init_array", ".fini_array", ".data")


def require_arm_toolchain():
    """Raise RuntimeError naming what is missing (arm-none-eabi-gcc, qemu-system-arm)."""
    missing = [t for t in ("arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm")
               if shutil.which(t) is None]
    if missing:
        raise RuntimeError(f"Cortex-M4 target needs {', '.join(missing)} on PATH "
                           "(apt: gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")


@dataclass
class M4Result:
    """Sizes and the replay run of one firmware.

    Attributes
    ----------
    elf : Path
    flash_bytes, data_bytes, bss_bytes : int
        From ``arm-none-eabi-size -A`` (flash = code, rodata and the .data image).
    stack_bytes : int
        Worst stack measured by stack painting (after :func:`run_cortex_m4`).
    u, status, instructions : ndarray or None
        Per replayed step: input (steps, nu), C status, instructions retired.
    sections : dict
        Every section's size.
    nu : int
    precision : str
    prefix : str
        Prefix of the controller (empty for the firmware of several).
    hook : ndarray or None
        Values printed by the user's hook at every sample (:func:`build_cortex_m4_firmware`).
    controllers : list of M4Result
        For a firmware of :func:`build_cortex_m4_firmware`: one result per controller (same
        ``elf``, no sizes; ``u``, ``status`` and ``instructions`` after :func:`run_cortex_m4`).
        Empty for the replay firmware of one controller.
    """

    elf: Path
    flash_bytes: int
    data_bytes: int
    bss_bytes: int
    stack_bytes: int = 0
    u: np.ndarray = None
    status: np.ndarray = None
    instructions: np.ndarray = None
    sections: dict = field(default_factory=dict)
    nu: int = 0
    precision: str = ""
    prefix: str = ""
    hook: np.ndarray = None
    controllers: list = field(default_factory=list)

    @property
    def ram_bytes(self):
        """.data + .bss + measured worst stack."""
        return self.data_bytes + self.bss_bytes + self.stack_bytes

    def report(self, u_ref=None):
        """JSON-ready figures (``max_abs_u_diff`` against ``u_ref`` when given)."""
        ins = self.instructions
        rep = dict(flash_bytes=self.flash_bytes, ram_bytes=self.ram_bytes,
                   data_bytes=self.data_bytes, bss_bytes=self.bss_bytes,
                   stack_bytes=self.stack_bytes, steps=0 if self.u is None else len(self.u))
        if ins is not None and len(ins):
            rep.update(instructions_per_step_max=int(ins.max()),
                       instructions_per_step_median=float(np.median(ins)),
                       instructions_per_step_mean=float(ins.mean()),
                       fallback_steps=int(np.sum(self.status == 1)),
                       softened_steps=int(np.sum(self.status == 3)))
        if u_ref is not None and self.u is not None:
            rep["max_abs_u_diff"] = float(np.max(np.abs(self.u - np.asarray(u_ref)[:len(self.u)])))
        return rep


def _replay_arrays(gen, Y, x_prior, ctype="real", name="rtm_replay", U=None):
    """C definitions of one controller's replay data: ``<name>_steps``, ``<name>_y`` (steps x ny,
    NaN = missing) and ``<name>_x_prior`` of element type ``ctype``; ``<name>_applied`` (1 when
    ``U`` is given) and ``<name>_u`` (``U``, the inputs the plant got: step k is told
    ``U[k-1]`` through ``step_applied``)."""
    fr = _fmt(gen.precision)
    nu = gen.dims["nu"]
    Ua = np.zeros((0, nu)) if U is None else np.asarray(U, float).reshape(-1, nu)
    Y = np.asarray(Y, float).reshape(-1, gen.dims["ny"])
    if not np.all(np.isfinite(Y)):
        fr_ = fr
        fr = lambda v: fr_(v) if np.isfinite(v) else f"({ctype})NAN"  # noqa: E731
    return [f"const int32_t {name}_steps = {len(Y)};",
            f"const int32_t {name}_applied = {0 if U is None else 1};",
            _carray(ctype, f"{name}_u", Ua.ravel(), _fmt(gen.precision)),
            _carray(ctype, f"{name}_y", Y.ravel(), fr),
            _carray(ctype, f"{name}_x_prior", np.asarray(x_prior, float).ravel(),
                    _fmt(gen.precision))]


def _write_replay(gen, path, Y, x_prior, U=None):
    text = ["/* Generated: measurement sequence replayed by rtm_replay_main.c. */",
            include("math.h", True), include("stdint.h", True), include("rtm_config.h"), "",
            *_replay_arrays(gen, Y, x_prior, U=U)]
    Path(path).write_text("\n".join(text))


def _measurements(gen, Y, x_prior, what="Y"):
    """(Y as (steps, ny), x_prior, U) from a Replay or an array; the prior defaults to ``gen``'s.
    ``U``: the Replay's inputs for a model with feed-through (each step is told the input the
    plant got: a controller that is not attributes the gap between its own and the plant's input
    to the state, and in a replay that gap is never closed), else None."""
    U = None
    if isinstance(Y, Replay):
        x_prior = Y.x_prior if x_prior is None else x_prior
        if gen.problem.model.feedthrough:
            U = Y.u
        Y = Y.y
    Y = np.asarray(Y, float)
    if Y.ndim == 1 and gen.dims["ny"] == 1:
        Y = Y[:, None]
    if Y.ndim != 2 or Y.shape[1] != gen.dims["ny"] or len(Y) == 0:
        raise ValueError(f"{what} must be (steps, ny={gen.dims['ny']}) with steps >= 1, "
                         f"got shape {Y.shape}")
    return Y, (gen.x_prior if x_prior is None else x_prior), U


def _link_firmware(build_dir, name, objs, app_sources, inc, opt, flags=None):
    """Compile ``app_sources`` and the target's start-up/semihosting/counter sources, link them
    with ``objs`` into ``<build_dir>/<name>.elf`` (map file beside it); returns its sizes.
    ``flags`` maps a source to its extra compiler flags."""
    flags = flags or {}
    objs = list(objs)
    srcs = [*app_sources, TARGET_DIR / "startup.c", TARGET_DIR / "semihost.c",
            TARGET_DIR / "rt_target.c"]
    (build_dir / "obj").mkdir(parents=True, exist_ok=True)
    for s in srcs:
        o = build_dir / "obj" / f"m4_{Path(s).stem}.o"
        run(["arm-none-eabi-gcc", *M4_ARCH, opt, *PROJECT_CFLAGS, *M4_COMMON, *flags.get(s, ()),
             *inc, f"-I{TARGET_DIR}", "-c", s, "-o", o])
        objs.append(o)
    elf = build_dir / f"{name}.elf"
    run(["arm-none-eabi-gcc", *M4_ARCH, "--specs=rdimon.specs", "-nostartfiles",
         "-T", TARGET_DIR / "mps2_an386.ld", "-Wl,--gc-sections",
         f"-Wl,-Map={build_dir / (name + '.map')}", *objs, "-lm", "-o", elf])
    return sizes(elf)


def build_cortex_m4(gen, build_dir, Y, x_prior=None, opt="-O2", jobs=2):
    """Cross-compile the replay firmware of ``gen`` for measurements ``Y``.

    Parameters
    ----------
    gen : GeneratedCode
    build_dir : str or Path
        Objects, ELF and map file go here.
    Y : array_like (steps, ny) or Replay
        Measurements embedded in the firmware as a const array (NaN = missing).
    x_prior : array_like (nx,), optional
        Prior passed to ``init`` (default: ``Y.x_prior`` of a Replay, else ``gen.x_prior``).
    opt : str
        Optimisation flag of arm-none-eabi-gcc.
    jobs : int
        Parallel compiles.

    Returns
    -------
    M4Result
        Sizes of the ELF; run it with :func:`run_cortex_m4`.
    """
    require_arm_toolchain()
    Y, x_prior, U = _measurements(gen, Y, x_prior)
    build_dir = Path(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    replay = gen.out_dir / "rtm_replay_data.c"
    _write_replay(gen, replay, Y, x_prior, U)
    objs = compile_objects(gen, build_dir, cc="arm-none-eabi-gcc", arch=M4_ARCH, opt=opt,
                           extra=M4_COMMON, jobs=jobs)
    fl = ["-fsingle-precision-constant"] if gen.precision == "float" else []
    main = TARGET_DIR / "rtm_replay_main.c"
    res = _link_firmware(build_dir, f"{gen.prefix}replay", objs, [main, replay],
                         [f"-I{d}" for d in gen.include_dirs], opt, {main: fl, replay: fl})
    res.nu, res.precision, res.prefix = gen.dims["nu"], gen.precision, gen.prefix
    return res


def build_cortex_m4_firmware(gens, build_dir, replays, x_priors=None, user_sources=(),
                             user_flags=(), user_hook=None, name="firmware", opt="-O2", jobs=2):
    """Cross-compile one firmware that runs several generated controllers side by side.

    Each tree is compiled on its own (its flags; its own copy of DAQP/OSQP, every symbol of
    which carries the tree's prefix), then linked with the user's sources and a generated
    ``main`` (``<build_dir>/firmware_main.c``): ``<prefix>init`` for every controller, then at
    every sample ``k`` ``<prefix>step`` of each controller (``<prefix>estimate`` of an
    estimator tree, whose printed ``u`` is ``x_hat``) (in the order given) on its own
    measurement ``y_k`` while it has one. Over semihosting it prints, for controller ``j``,
    ``U<j> <k> <status> <hex words of u>`` and ``I<j> <k> <instructions>``, at the end
    ``STACK <bytes>``; :func:`run_cortex_m4` parses that.

    Parameters
    ----------
    gens : sequence of GeneratedCode
        Generated for any target (the M4F flags are applied here), distinct prefixes; float and
        double trees may be mixed (double runs in software on the M4F's single-precision FPU).
    build_dir : str or Path
        Objects (``<build_dir>/<prefix>/obj`` per tree), ELF ``<name>.elf`` and its map file.
    replays : sequence of (Replay or array_like (steps, ny))
        Measurements of each controller, embedded as const arrays (NaN = missing); the numbers
        of steps may differ.
    x_priors : sequence of (array_like (nx,) or None), optional
        Prior passed to each ``init`` (default: the Replay's, else the tree's ``x_prior``).
    user_sources : sequence of str or Path
        The user's own C files linked in (compiled with the M4F flags and
        ``-std=c99 -Wall -Wextra -Werror``, every tree's directory on the include path); they
        must not define ``main``.
    user_flags : sequence of str
        Extra compiler flags of ``user_sources``.
    user_hook : str, optional
        Name of a function ``int <name>(int k)`` of ``user_sources`` that ``main`` calls after
        the controllers' steps of sample ``k``; it prints ``H <k> <value>`` (``hook`` of the
        result after :func:`run_cortex_m4`).
    name : str
        Base name of the ELF.
    opt : str
        Optimisation flag of arm-none-eabi-gcc.
    jobs : int
        Parallel compiles.

    Returns
    -------
    M4Result
        Sizes of the whole ELF; ``controllers`` holds one result per tree (``nu``,
        ``precision``, ``prefix``), filled by :func:`run_cortex_m4`.
    """
    require_arm_toolchain()
    gens = list(gens)
    replays = list(replays)
    if not gens:
        raise ValueError("gens must hold at least one GeneratedCode")
    prefixes = [g.prefix for g in gens]
    if len(set(prefixes)) != len(prefixes):
        raise ValueError(f"gens must have distinct prefixes (their symbols would clash), got "
                         f"{prefixes}")
    if len(replays) != len(gens):
        raise ValueError(f"replays must give one measurement sequence per controller "
                         f"({len(gens)}), got {len(replays)}")
    x_priors = [None] * len(gens) if x_priors is None else list(x_priors)
    if len(x_priors) != len(gens):
        raise ValueError(f"x_priors must give one prior (or None) per controller ({len(gens)}), "
                         f"got {len(x_priors)}")
    build_dir = Path(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    if user_hook is not None and not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", str(user_hook)):
        raise ValueError(f"user_hook must be a C function name, got {user_hook!r}")
    user_sources = [Path(u) for u in user_sources]
    for u in user_sources:
        if not u.is_file():
            raise ValueError(f"user_sources: {str(u)!r} does not exist")
    objs, data, calls = [], [], []
    for j, (g, Y, xp) in enumerate(zip(gens, replays, x_priors)):
        Y, xp, Ua = _measurements(g, Y, xp, what=f"replays[{j}]")
        objs += compile_objects(g, build_dir / g.prefix, cc="arm-none-eabi-gcc", arch=M4_ARCH,
                                opt=opt, extra=M4_COMMON, jobs=jobs)
        r, P, n = f"{g.prefix}real", g.prefix, f"rtm_fw{j}"
        data += [include(f"{P}controller.h"),
                 *_replay_arrays(g, Y, xp, ctype=r, name=n, U=Ua)]
        # an estimator tree prints x_hat (nx) where a controller prints u (nu)
        est = g.scheme == "estimator"
        nout, fn = (g.dims["nx"], "estimate") if est else (g.dims["nu"], "step_applied")
        calls.append(render("firmware_call.c.in", n=n, r=r, nout=nout, nu=g.dims["nu"], P=P, fn=fn,
                            ny=g.dims["ny"], j=j))
    inits = "\n".join(render("firmware_init.c.in", prefix=g.prefix, j=j) for j, g in enumerate(gens))
    main = build_dir / "firmware_main.c"
    hook_decl, hook_call = "", ""
    if user_hook is not None:
        hook_decl = f"int {user_hook}(int k);"
        hook_call = render("firmware_hook.c.in", user_hook=user_hook)
    main.write_text(render(
        "firmware_main.c.in", n=len(gens), data="\n".join(data + [hook_decl]), inits=inits,
        calls="\n".join(calls + [hook_call]),
        longest="\n".join(render("firmware_longest.c.in", j=j) for j in range(len(gens)))))
    inc = [f"-I{g.out_dir}" for g in gens]
    res = _link_firmware(build_dir, name, objs, [main, *user_sources], inc, opt,
                         {u: list(user_flags) for u in user_sources})
    res.controllers = [M4Result(res.elf, 0, 0, 0, precision=g.precision, prefix=g.prefix,
                                nu=g.dims["nx" if g.scheme == "estimator"
                                          else "nu"]) for g in gens]
    return res


def sizes(elf):
    """Flash (code, rodata, .data image) and RAM (.data, .bss) of an ELF, in bytes."""
    out = run(["arm-none-eabi-size", "-A", elf])
    sec = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[0].startswith(".") and parts[1].isdigit():
            sec[parts[0]] = int(parts[1])
    flash = sum(v for k, v in sec.items() if k in FLASH_SECTIONS)
    return M4Result(Path(elf), flash, sec.get(".data", 0), sec.get(".bss", 0), sections=sec)


def run_cortex_m4(res, nu=None, precision=None, timeout=300):
    """Run a firmware under QEMU (``mps2-an386``, ``-icount shift=6``) and parse its output.

    Parameters
    ----------
    res : M4Result
        From :func:`build_cortex_m4` or :func:`build_cortex_m4_firmware`; filled in place.
    nu, precision : optional
        Default: those ``res`` was built for (ignored for a firmware of several controllers,
        whose ``controllers`` know theirs).
    timeout : float
        Seconds before QEMU is stopped.

    Returns
    -------
    M4Result
        ``res`` with ``u``, ``status``, ``instructions`` (each of ``res.controllers`` for a
        firmware of several) and ``stack_bytes``.
    """
    require_arm_toolchain()
    nu = res.nu if nu is None else nu
    precision = res.precision if precision is None else precision
    parts = [(c, f"U{j}", f"I{j}") for j, c in enumerate(res.controllers)] or \
        [(res, "U", "I")]
    if not res.controllers and (not nu or precision not in ("double", "float")):
        raise ValueError("run_cortex_m4 needs nu and precision (give them, or build with "
                         "build_cortex_m4)")
    log = Path(str(res.elf) + ".out")
    if log.exists():
        log.unlink()
    cmd = [*QEMU_CMD, "-chardev", f"file,id=shc,path={log}",
           "-semihosting-config", "enable=on,target=native,chardev=shc", "-kernel", str(res.elf)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                       stdin=subprocess.DEVNULL)
    out = log.read_text() if log.exists() else ""
    if p.returncode != 0:
        raise BuildError(f"QEMU run failed ({p.returncode}): {' '.join(cmd)}\n{out[-2000:]}"
                         f"{p.stderr[-2000:]}")
    lines = [ln.split() for ln in out.splitlines() if ln.split()]
    hook = {}
    for f in lines:
        if f[0] == "STACK":
            res.stack_bytes = int(f[1])
        elif f[0] == "H":
            hook[int(f[1])] = int(f[2])
    if hook:
        res.hook = np.array([hook[k] for k in sorted(hook)], int)
    for r, tag_u, tag_i in parts:
        if r is not res:
            r.stack_bytes = res.stack_bytes
        _parse_steps(r, lines, tag_u, tag_i, nu if r is res else r.nu,
                     precision if r is res else r.precision, out)
    return res


def _parse_steps(r, lines, tag_u, tag_i, nu, precision, out):
    """Fill ``r.u``, ``r.status``, ``r.instructions`` from the lines tagged ``tag_u``/``tag_i``."""
    U, S, I = {}, {}, {}
    words = 1 if precision == "float" else 2
    for f in lines:
        if f[0] == tag_u:
            k = int(f[1])
            S[k] = int(f[2])
            hx = [int(h, 16) for h in f[3:]]
            vals = []
            for i in range(nu):
                w = hx[i * words:(i + 1) * words]
                if words == 1:
                    vals.append(struct.unpack("<f", struct.pack("<I", w[0]))[0])
                else:
                    vals.append(struct.unpack("<d", struct.pack("<II", w[1], w[0]))[0])
            U[k] = vals
        elif f[0] == tag_i:
            I[int(f[1])] = int(f[2])
    n = len(U)
    if n == 0 or sorted(U) != list(range(n)):
        raise BuildError(f"unexpected firmware output{' of ' + r.prefix if r.prefix else ''}:"
                         f"\n{out[-2000:]}")
    r.u = np.array([U[k] for k in range(n)], float)
    r.status = np.array([S[k] for k in range(n)], int)
    r.instructions = np.array([I[k] for k in range(n)], int)


def replay_cortex_m4(gen, replay, build_dir, timeout=300):
    """Build the firmware for ``replay`` and run it under QEMU.

    Parameters
    ----------
    gen : GeneratedCode
    replay : Replay or array_like (steps, ny)
        Measurements (a :class:`Replay` also gives the prior and the Python inputs).
    build_dir : str or Path
    timeout : float

    Returns
    -------
    M4Result
        ``report(replay.u)`` gives the gap to the Python reference.
    """
    res = build_cortex_m4(gen, build_dir, replay)
    return run_cortex_m4(res, timeout=timeout)


@dataclass
class Replay:
    """Measurements to replay on generated code, with the Python reference inputs.

    Attributes
    ----------
    y : ndarray (steps, ny)
        Measurements, one row per sample.
    u : ndarray (steps, nu)
        Inputs of the Python ``SimultaneousController`` on ``y``.
    x_prior : ndarray (nx,)
        Prior the controllers start from.
    x : ndarray (steps + 1, nx) or None
        True states of a recorded closed loop (None for the user's measurements).
    x_hat : ndarray (steps, nx)
        Python estimates.
    x0 : ndarray (nx,) or None
        True initial state of a recorded closed loop.
    left_bounds, diverged : bool
        The states (or, for measurements, the estimates) left the state bounds / grew
        beyond ``DIVERGENCE_FACTOR`` x their scale or became non-finite.
    warnings : list of str
        What was found (also issued as ``RuntimeWarning``).
    """

    y: np.ndarray
    u: np.ndarray
    x_prior: np.ndarray
    x: np.ndarray = None
    x_hat: np.ndarray = None
    x0: np.ndarray = None
    left_bounds: bool = False
    diverged: bool = False
    warnings: list = field(default_factory=list)

    @property
    def steps(self):
        return len(self.y)

    @property
    def ok(self):
        """Neither left the state bounds nor diverged."""
        return not (self.left_bounds or self.diverged)


def trajectory_faults(problem, X, scale_from=(), what="state"):
    """Check a trajectory against the state bounds and for divergence.

    Parameters
    ----------
    problem : Problem
    X : array_like (n, nx)
    scale_from : sequence of array_like
        Vectors (x0, prior) whose size sets the divergence scale with ``x_ref``.
    what : str
        Name used in the messages ("state", "estimate").

    Returns
    -------
    left_bounds : bool
    diverged : bool
    messages : list of str
    """
    X = np.atleast_2d(np.asarray(X, float))
    msgs, left, div = [], False, False
    bad = ~np.all(np.isfinite(X), axis=1)
    if bad.any():
        div = True
        msgs.append(f"the replayed {what} is not finite from sample {int(np.argmax(bad))} on")
    Xf = X[~bad]
    xb = problem.x_bounds
    if xb is not None and len(Xf):
        tol = 1e-6 * (1.0 + np.where(np.isfinite(xb.lower), np.abs(xb.lower), 0.0))
        over = np.maximum(xb.lower - tol - Xf, Xf - xb.upper - tol)
        if np.any(over > 0):
            left = True
            k, i = np.unravel_index(int(np.argmax(over)), over.shape)
            first = int(np.argmax(np.any(over > 0, axis=1)))
            msgs.append(f"the replayed {what} leaves the state bounds (first at sample {first}; "
                        f"worst x[{i}] = {Xf[k, i]:.4g} at sample {k}, bounds "
                        f"[{xb.lower[i]:.4g}, {xb.upper[i]:.4g}])")
    ref = [np.abs(np.asarray(v, float)).max(initial=0.0) for v in (problem.x_ref, *scale_from)
           if v is not None]
    lim = DIVERGENCE_FACTOR * max([1.0] + ref)
    if len(Xf) and np.abs(Xf).max() > lim:
        div = True
        msgs.append(f"the replayed {what} diverges: max |x| = {np.abs(Xf).max():.4g} > {lim:.4g} "
                    f"({DIVERGENCE_FACTOR:g} x max(1, |x0|, |x_prior|, |x_ref|))")
    return left, div, msgs


def _finish(rep, problem, X, scale_from, what, warn):
    rep.left_bounds, rep.diverged, rep.warnings = trajectory_faults(problem, X, scale_from, what)
    if warn:
        for m in rep.warnings:
            warnings.warn(m + ": results of this replay do not describe the controller in "
                          "operation (choose x0/x_prior/noise or measurements it regulates)",
                          RuntimeWarning, stacklevel=3)
    return rep


def _reference(problem, x_prior, solver_options, solver, scheme="simultaneous"):
    """The Python controller the generated code of ``scheme`` equals (and its prior)."""
    from ..controllers import IndependentController, SimultaneousController

    nx = problem.model.nx
    x_prior = np.zeros(nx) if x_prior is None else _vec("x_prior", x_prior, nx)
    if scheme not in ("simultaneous", "independent"):
        raise ValueError(f"scheme must be 'simultaneous' or 'independent', got {scheme!r}")
    cls = IndependentController if scheme == "independent" else SimultaneousController
    return cls(problem, x_prior, solver=solver, solver_options=solver_options), x_prior


def _vec(name, v, n):
    a = np.asarray(v, float).ravel()
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be {n} finite numbers, got {v!r}")
    return a


def record_closed_loop(problem, x0=None, x_prior=None, steps=60, solver_options=None, seed=0,
                       noise=None, solver="daqp", warn=True, scheme="simultaneous"):
    """A Python ``SimultaneousController`` closed loop whose measurements are replayed
    (``scheme="independent"``: an ``IndependentController``'s, for that generated code).

    Parameters
    ----------
    problem : Problem
    x0 : array_like (nx,), optional
        True initial state (default: ``x_prior``).
    x_prior : array_like (nx,), optional
        Prior of the controller (default zeros).
    steps : int
    solver_options : dict, optional
        Settings of the reference solver (use the generated code's ``solver_options``).
    seed : int
        Seed of the noise.
    noise : (w, v), optional
        Process and output noise generators ``(rng, n) -> ndarray`` (default none).
    solver : str
        Reference QP solver (the generated code's ``qp_solver``; default ``"daqp"``, as generate).
    warn : bool
        Issue a ``RuntimeWarning`` when the loop leaves the state bounds or diverges.
    scheme : {"simultaneous", "independent"}
        The Python controller (that of ``generate(..., scheme=...)``).

    Returns
    -------
    Replay
    """
    from ..sim import closed_loop

    if isinstance(steps, bool) or int(steps) != steps or steps < 1:
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    ctrl, x_prior = _reference(problem, x_prior, solver_options, solver, scheme)
    x0 = x_prior.copy() if x0 is None else _vec("x0", x0, problem.model.nx)
    w, v = noise if noise is not None else (None, None)
    cl = closed_loop(ctrl, x0, int(steps), w=w, v=v, seed=seed)
    rep = Replay(cl.y, cl.u, x_prior, x=cl.x, x_hat=cl.x_hat, x0=x0)
    return _finish(rep, problem, cl.x, (x0, x_prior), "state", warn)


def reference_on_measurements(problem, measurements, x_prior=None, solver_options=None,
                              solver="daqp", warn=True, scheme="simultaneous"):
    """The Python ``SimultaneousController`` on recorded measurements (no plant;
    ``scheme="independent"``: an ``IndependentController``).

    Parameters
    ----------
    problem : Problem
    measurements : array_like (steps, ny) or str/Path
        One row per sample (a ``.npy``/``.csv`` file is read with :func:`load_measurements`).
    x_prior : array_like (nx,), optional
        Default zeros.
    solver_options, solver, warn, scheme
        As :func:`record_closed_loop` (the estimates are checked).

    Returns
    -------
    Replay
        ``x`` is None; ``u`` and ``x_hat`` are the controller's.
    """
    if isinstance(measurements, (str, Path)):
        Y = load_measurements(measurements, problem.model.ny)
    else:
        Y = _as_rows(measurements, problem.model.ny, "measurements")
    ctrl, x_prior = _reference(problem, x_prior, solver_options, solver, scheme)
    U, XH = [], []
    for y in Y:
        U.append(np.asarray(ctrl.step(y), float))
        XH.append(np.asarray(ctrl.x_hat, float))
    rep = Replay(Y, np.array(U), x_prior, x_hat=np.array(XH))
    return _finish(rep, problem, rep.x_hat, (x_prior,), "estimate", warn)


def _as_rows(Y, ny, name):
    Y = np.asarray(Y, float)
    if Y.ndim == 1 and ny == 1:
        Y = Y[:, None]
    if Y.ndim != 2 or Y.shape[1] != ny or len(Y) == 0:
        raise ValueError(f"{name} must hold one row of ny={ny} values per sample, got shape "
                         f"{Y.shape}")
    return Y


def load_measurements(path, ny):
    """Read measurements, one row per sample, from a ``.npy`` or ``.csv`` file.

    Parameters
    ----------
    path : str or Path
        ``.npy`` (array (steps, ny), or (steps,) when ny = 1) or ``.csv`` (comma separated,
        ``#`` comments; a header line of names is skipped; ``nan`` marks a missing value).
    ny : int
        Outputs of the model.

    Returns
    -------
    ndarray (steps, ny)
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"measurements file {str(path)!r} does not exist")
    if path.suffix == ".npy":
        try:
            Y = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ValueError(f"measurements file {str(path)!r} is not a NumPy .npy array "
                             f"({exc.__class__.__name__}: {str(exc)[:80]}); write it with "
                             "numpy.save, or give a text file the suffix .csv") from None
        if Y.dtype.kind not in "biuf":
            raise ValueError(f"measurements file {str(path)!r} holds {Y.dtype} values, not numbers")
    elif path.suffix in (".csv", ".txt"):
        lines = [ln for ln in path.read_text().splitlines() if ln.strip() and
                 not ln.lstrip().startswith("#")]
        try:
            float(lines[0].split(",")[0])
        except (ValueError, IndexError):
            lines = lines[1:]                                   # header of names
        try:
            Y = np.array([[float(c) for c in ln.split(",")] for ln in lines], float)
        except ValueError as exc:
            raise ValueError(f"measurements file {str(path)!r}: {exc}") from None
    else:
        raise ValueError(f"measurements file must be .npy or .csv, got {str(path)!r}")
    return _as_rows(Y, ny, f"measurements in {str(path)!r}")
