"""What a generated tree is built from: compiler flags, the runtime's files and the choices of
``generate`` (schemes, roles, QP solvers, linear-system solvers, softening per target).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .modes import RUNTIME_FILES as MODE_FILES
from .templates import CODEGEN_DIR
from .. import contract
from ..contract import by_name


RUNTIME_DIR = CODEGEN_DIR / "runtime"


#: Flags for the project's own C (runtime, data, main): warnings are errors.
PROJECT_CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror"]


#: Vendored OSQP sources: known harmless warnings off (codegen/NOTES-embedded.md).
OSQP_CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-Wno-unused-function",
               "-Wno-unused-parameter", "-Wno-empty-body", "-Wno-parentheses",
               "-Wno-missing-field-initializers"]


#: Vendored DAQP sources: clean under -Wall -Wextra (gcc, clang) in double and float.
DAQP_CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror"]


#: CasADi output: unused iw/w/mem arguments.
CASADI_CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter"]


#: Cortex-M4F (hard float, single-precision FPU): the generated Makefile's TARGET=cortex-m4, the
#: CMake toolchain file and the replay firmware (rtmhempc.codegen.target)
M4_ARCH = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]


#: with the replay firmware's QEMU instruction-counter define (not in the generated build files)
M4_COMMON = ["-g", "-ffunction-sections", "-fdata-sections", "-DRT_ICOUNT_SHIFT=6", "-ffp-contract=fast"]


#: default of ``generate(soften=...)`` per target: on everywhere (with DAQP the softened QP
#: shares the hard QP's workspace: van der Pol Ne = Nc = 10, float, Cortex-M4F: docs/codegen.md)
SOFTEN_DEFAULT = {"host": True, "cortex-m4": True}


ROW_KINDS = by_name(contract.ROW_KINDS)


#: ``generate(scheme=...)``
SCHEMES = ("simultaneous", "independent", "estimator", "mpc")


#: RTM_ROLE of a generated tree (rtm_internal.h): condense.Condenser's roles
ROLES = ("simultaneous", "estimation", "control")


RUNTIME_FILES = ("rtm_internal.h", "rtm_condense.c", "rtm_step.c", "rtm_linsys.h", "rtm_linsys.c",
                 "rtm_reference.c", "rtm_parameter.c", "rtm_bounds.c", "rtm_daqp.c", "rtm_daqp_shim.c",
                 "rtm_riccati.c", "rtm_huber.c", "float_math.h") + MODE_FILES


#: QP solvers of the hard QP (``generate(qp_solver=...)``)
QP_SOLVERS = ("daqp", "osqp", "riccati")


#: RTM_QP_* codes of the public header's QP status enum (binding._QP_STATUS order)
QP_STATUS_CODES = by_name(contract.QP_STATUSES)


#: linear-system solvers of the hard QP's OSQP workspace (``generate(linsys=...)``)
LINSYS = ("dense", "qdldl")


@dataclass(frozen=True)
class TreeOptions:
    """``generate``'s choices for one tree, checked (the independent scheme's sub-trees differ
    in ``prefix`` only): what the pipeline's steps read."""

    precision: str
    prefix: str
    solver_options: Any = None
    x_prior: Any = None
    soften: Any = None              # None: SOFTEN_DEFAULT[target]
    target: str = "host"
    soft_solver_options: Any = None
    linsys: str = "dense"
    qp_solver: str = "daqp"
    daqp_source: Any = None
    sqp: tuple = (1, 0.0)           # (sqp_iterations, sqp_tol) of the structured step
