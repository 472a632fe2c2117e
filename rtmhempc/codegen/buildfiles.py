"""The build files of a generated tree, rendered from templates: Makefile, CMakeLists.txt, the
Cortex-M4F toolchain file, README.md and the example ``main.c``.
"""
from __future__ import annotations

import shutil

from .modes import RUNTIME_FILES as MODE_FILES
from .options import CASADI_CFLAGS, DAQP_CFLAGS, M4_ARCH, M4_COMMON, OSQP_CFLAGS, PROJECT_CFLAGS
from .templates import render


def _m4_flags():
    """The firmware's M4F flags without the replay firmware's own define (QEMU counter)."""
    return " ".join(M4_ARCH + [f for f in M4_COMMON if not f.startswith("-DRT_")])



def _make_targets(prefix):
    """The generated Makefile's TARGET switch (host | cortex-m4): CC, AR, ARCH, PIC, BUILD,
    OUTPUTS."""
    return render("make_targets.mk.in", m4=_m4_flags(), prefix=prefix)



def _cmake_preamble(prefix):
    """The generated CMakeLists.txt's first lines: project, Release by default, C99, PIC on
    the host."""
    return render("cmake_preamble.cmake.in", prefix=prefix)



def _cmake_example(prefix):
    """The generated CMakeLists.txt's host example (not when cross-compiling)."""
    return render("cmake_example.cmake.in", prefix=prefix, cflags=";".join(PROJECT_CFLAGS))



def _write_independent_build_files(out, prefix, precision):
    """Makefile (the sub-trees' own Makefiles, then one archive), CMakeLists.txt (the
    sub-trees as subdirectories), the toolchain file, README.md and main.c of the
    independent tree."""
    fall = "-fsingle-precision-constant" if precision == "float" else ""
    m4 = _m4_flags()
    subs = (f"{prefix}mhe_", f"{prefix}mpc_")
    libs = " ".join(f"$(SUB)/{d}/lib{s}ctrl.a" for d, s in zip(("mhe", "mpc"), subs))
    mk = render("independent/Makefile.in", prefix=prefix, targets=_make_targets(prefix),
                strict=" ".join(PROJECT_CFLAGS), fall=fall, libs=libs, mhe=subs[0], mpc=subs[1])
    (out / "Makefile").write_text(mk)
    cm = render("independent/CMakeLists.txt.in", prefix=prefix, preamble=_cmake_preamble(prefix),
                mhe=subs[0], mpc=subs[1], cflags=";".join(PROJECT_CFLAGS + ([fall] if fall else [])),
                example=_cmake_example(prefix))
    (out / "CMakeLists.txt").write_text(cm)
    (out / "cmake").mkdir(exist_ok=True)
    shutil.copyfile(out / "mhe" / "cmake" / "cortex-m4.cmake", out / "cmake" / "cortex-m4.cmake")
    txt = render("independent/README.md.in", prefix=prefix, precision=precision, mhe=subs[0],
                 mpc=subs[1], m4=m4)
    (out / "README.md").write_text(txt)
    _write_example(out, prefix, precision, model_prefix=subs[0])


#: the runtime's C compiled in every build (then the modes' files, modes.RUNTIME_FILES)
_CORE_RUNTIME_SRC = ("rtm_condense.c", "rtm_step.c", "rtm_linsys.c", "rtm_reference.c",
                     "rtm_parameter.c", "rtm_bounds.c", "rtm_riccati.c", "rtm_huber.c")



def _write_readme(out, prefix, precision, inc_dirs, fall, m4, runtime_src):
    """``README.md`` of the tree: how to add the controller to a firmware project."""
    incs = ", ".join(f"`{d}`" for d in inc_dirs.split())
    fl = f"`{fall}` on every file and `-include runtime/float_math.h` on `{prefix}model.c` (float" \
         " math functions instead of double ones: no soft-double call on the M4F)" \
        if precision == "float" else "none"
    osqp = (out / "osqp").is_dir()
    daqp = (out / "daqp").is_dir()
    rt = ", ".join(f"`{f}`" for f in runtime_src)
    srcs = "".join([", `daqp/src/*.c`" if daqp else "", ", `osqp/*.c` and `osqp/src/*.c`" if osqp else ""])
    daqp_note = (f" DAQP's sources and `runtime/rtm_daqp*.c` need `-include daqp/{prefix}daqp_names.h`"
                 f" (it renames DAQP's symbols to `{prefix}daqp__*`).") if daqp else ""
    osqp_note = (f" OSQP's library functions (`osqp/src/*.c`) are renamed `{prefix}osqp__*` by"
                 f" `osqp/{prefix}osqp_names.h`, which `osqp/osqp_configure.h` includes.") if osqp else ""
    txt = render("README.md.in", prefix=prefix, precision=precision, m4=m4, rt=rt, srcs=srcs,
                 incs=incs, fl=fl, daqp_note=daqp_note, P=prefix.upper(), osqp_note=osqp_note)
    (out / "README.md").write_text(txt)



def _write_build_files(out, prefix, precision, qp_solver="osqp", soften=True):
    mode_src = " ".join(f"runtime/{f}" for f in _CORE_RUNTIME_SRC + MODE_FILES)
    fsrc = "-include runtime/float_math.h -fsingle-precision-constant" if precision == "float" else ""
    fall = "-fsingle-precision-constant" if precision == "float" else ""
    daqp = qp_solver == "daqp"
    osqp = qp_solver == "osqp"
    inc_dirs = ". runtime" + (" osqp osqp/inc/public osqp/inc/private" if osqp else "") + \
        (" daqp/include" if daqp else "")
    names = f"daqp/{prefix}daqp_names.h"
    m4 = _m4_flags()
    mk = render("Makefile.in", prefix=prefix, targets=_make_targets(prefix),
                includes=" ".join("-I" + d for d in inc_dirs.split()),
                strict=" ".join(PROJECT_CFLAGS), osqp_cflags=" ".join(OSQP_CFLAGS),
                daqp_cflags=" ".join(DAQP_CFLAGS), names=names, casadi_cflags=" ".join(CASADI_CFLAGS),
                fsrc=fsrc, fall=fall, mode_src=mode_src,
                daqp_src="runtime/rtm_daqp.c runtime/rtm_daqp_shim.c $(wildcard daqp/src/*.c)" if daqp else "")
    (out / "Makefile").write_text(mk)
    float_inc = ["-include", "${CMAKE_CURRENT_SOURCE_DIR}/runtime/float_math.h"] if precision == "float" else []
    cm = render("CMakeLists.txt.in", prefix=prefix, preamble=_cmake_preamble(prefix),
                daqp_src="runtime/rtm_daqp.c runtime/rtm_daqp_shim.c ${DAQP_LIB}" if daqp else "",
                mode_src=mode_src, inc_dirs=inc_dirs, fall=fall, strict=";".join(PROJECT_CFLAGS),
                casadi_cflags=";".join(CASADI_CFLAGS + float_inc), osqp_cflags=";".join(OSQP_CFLAGS),
                daqp_cflags=";".join(DAQP_CFLAGS), names=names, example=_cmake_example(prefix))
    (out / "CMakeLists.txt").write_text(cm)
    (out / "cmake").mkdir(exist_ok=True)
    (out / "cmake" / "cortex-m4.cmake").write_text(render("cortex-m4.cmake.in", m4=m4))
    _write_readme(out, prefix, precision, inc_dirs, fall, m4,
                  mode_src.split() + (['runtime/rtm_daqp.c', 'runtime/rtm_daqp_shim.c'] if daqp else []))
    _write_example(out, prefix, precision)



def _write_example(out, prefix, precision, model_prefix=None):
    """``main.c``: a host closed loop of the controller on its model (``<model_prefix>stage``,
    default the controller's own)."""
    mp = prefix if model_prefix is None else model_prefix
    fmt = "%.17g" if precision == "double" else "%.9g"
    main = render("main.c.in", prefix=prefix, mp=mp, P=prefix.upper(), fmt=fmt)
    (out / "main.c").write_text(main)
