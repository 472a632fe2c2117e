"""Cortex-M4F (QEMU mps2-an386) build and replay run of generated code.

The firmware replays a measurement sequence recorded from a Python closed
loop (embedded as a const array), prints the raw bits of every ``u_k`` and
the instructions retired per step, and ends with the stack high-water mark;
``run_cortex_m4`` parses that and compares the inputs with a reference.
Reuses ``codegen/targets/cortex-m4`` (startup, linker script, semihosting,
``rt_insn_counter`` under ``-icount shift=6``, stack painting).
"""
from __future__ import annotations


import shutil
import struct
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .codegen import CODEGEN_DIR, PROJECT_CFLAGS, _carray, _fmt
from .codegen_binding import BuildError, compile_objects, run

__all__ = ["TARGET_DIR", "M4_ARCH", "build_cortex_m4", "run_cortex_m4", "M4Result",
           "require_arm_toolchain"]

TARGET_DIR = CODEGEN_DIR / "targets" / "cortex-m4"
M4_ARCH = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
M4_COMMON = ["-g", "-ffunction-sections", "-fdata-sections", "-DRT_ICOUNT_SHIFT=6", "-ffp-contract=fast"]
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
    """Sizes and the replay run of one firmware."""

    elf: Path
    flash_bytes: int
    data_bytes: int
    bss_bytes: int
    stack_bytes: int = 0
    u: np.ndarray = None
    status: np.ndarray = None
    instructions: np.ndarray = None
    sections: dict = field(default_factory=dict)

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
                       fallback_steps=int(np.sum(self.status != 0)))
        if u_ref is not None and self.u is not None:
            rep["max_abs_u_diff"] = float(np.max(np.abs(self.u - np.asarray(u_ref)[:len(self.u)])))
        return rep


def _write_replay(gen, path, Y, x_prior):
    fr = _fmt(gen.precision)
    Y = np.asarray(Y, float).reshape(-1, gen.dims["ny"])
    if not np.all(np.isfinite(Y)):
        fr_ = fr
        fr = lambda v: fr_(v) if np.isfinite(v) else ("(real)NAN")  # noqa: E731
    text = ["/* Generated: measurement sequence replayed by rtm_replay_main.c. */",
            "#include <math.h>", "#include <stdint.h>", '#include "rtm_config.h"', "",
            f"const int32_t rtm_replay_steps = {len(Y)};",
            _carray("real", "rtm_replay_y", Y.ravel(), fr),
            _carray("real", "rtm_replay_x_prior", np.asarray(x_prior, float).ravel(), _fmt(gen.precision))]
    Path(path).write_text("\n".join(text))


def build_cortex_m4(gen, build_dir, Y, x_prior=None, opt="-O2", jobs=2):
    """Cross-compile the replay firmware of ``gen`` for measurements ``Y`` (steps x ny)."""
    require_arm_toolchain()
    build_dir = Path(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    x_prior = gen.x_prior if x_prior is None else x_prior
    replay = gen.out_dir / "rtm_replay_data.c"
    _write_replay(gen, replay, Y, x_prior)
    objs = compile_objects(gen, build_dir, cc="arm-none-eabi-gcc", arch=M4_ARCH, opt=opt,
                           extra=M4_COMMON, jobs=jobs)
    inc = [f"-I{d}" for d in gen.include_dirs] + [f"-I{TARGET_DIR}"]
    fl = ["-fsingle-precision-constant"] if gen.precision == "float" else []
    srcs = [TARGET_DIR / "rtm_replay_main.c", replay,
            TARGET_DIR / "startup.c", TARGET_DIR / "semihost.c", TARGET_DIR / "rt_target.c"]
    for s in srcs:
        o = build_dir / "obj" / f"m4_{Path(s).stem}.o"
        extra = fl if s in srcs[:2] else []
        run(["arm-none-eabi-gcc", *M4_ARCH, opt, *PROJECT_CFLAGS, *M4_COMMON, *extra, *inc,
             "-c", s, "-o", o])
        objs.append(o)
    elf = build_dir / f"{gen.prefix}replay.elf"
    run(["arm-none-eabi-gcc", *M4_ARCH, "--specs=rdimon.specs", "-nostartfiles",
         "-T", TARGET_DIR / "mps2_an386.ld", "-Wl,--gc-sections",
         f"-Wl,-Map={build_dir / (gen.prefix + 'replay.map')}", *objs, "-lm", "-o", elf])
    return sizes(elf)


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


def run_cortex_m4(res, nu, precision, timeout=300):
    """Run the replay firmware under QEMU; fills ``res.u``, ``instructions``, ``stack_bytes``."""
    require_arm_toolchain()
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
    U, S, I = {}, {}, {}
    words = 1 if precision == "float" else 2
    for line in out.splitlines():
        f = line.split()
        if not f:
            continue
        if f[0] == "U":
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
        elif f[0] == "I":
            I[int(f[1])] = int(f[2])
        elif f[0] == "STACK":
            res.stack_bytes = int(f[1])
    n = len(U)
    if n == 0 or sorted(U) != list(range(n)):
        raise BuildError(f"unexpected firmware output:\n{out[-2000:]}")
    res.u = np.array([U[k] for k in range(n)], float)
    res.status = np.array([S[k] for k in range(n)], int)
    res.instructions = np.array([I[k] for k in range(n)], int)
    return res


def record_closed_loop(problem, x0, x_prior, steps, solver_options=None, seed=0, noise=None):
    """Python SimultaneousController closed loop: (Y, U) to replay and compare with."""
    from .controllers import SimultaneousController
    from .sim import closed_loop

    ctrl = SimultaneousController(problem, x_prior, solver="osqp", solver_options=solver_options)
    w, v = noise if noise is not None else (None, None)
    cl = closed_loop(ctrl, x0, steps, w=w, v=v, seed=seed)
    return cl



