"""Generate a self-contained C99 controller for a Problem (docs/codegen.md).

``generate(problem, out_dir)`` writes a C tree that performs the whole
:class:`~rtmhempc.SimultaneousController` step (``sqp_iterations=1``; every
arrival and disturbance mode, see :mod:`rtmhempc.codegen.modes`):

* the model's stage function (RK4 rollout + Jacobians) and output map with
  Jacobian, from CasADi's C code generator (``<prefix>model.c``);
* the OSQP workspace from ``osqp.OSQP.codegen(..., parameters="matrices")``
  set up once with the fixed pattern of a representative first QP (``osqp/``);
* constant data: weights' square roots, bounds, the CSC index arrays of the
  fixed pattern, the dual warm-start row maps (``<prefix>data.c``);
* dimensions and the ``real`` typedef (``<prefix>config.h``) and the public
  header ``<prefix>controller.h``;
* a copy of the project's hand-written runtime (``codegen/runtime``:
  condensing and the step), which is not generated per problem;
* ``Makefile`` (host, and ``TARGET=cortex-m4``), ``CMakeLists.txt`` with the
  toolchain file ``cmake/cortex-m4.cmake``, a ``README.md`` on adding the tree
  to a firmware project, and an example ``main.c``.

``GeneratedCode.build()`` compiles a shared library and loads it with ctypes
(:mod:`rtmhempc.codegen.binding`); the Cortex-M4F/QEMU flow is in
:mod:`rtmhempc.codegen.target`.
"""
from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import casadi as ca
import numpy as np

from .size import MemoryBudgetWarning, check_budget, report_sizes
from .templates import CODEGEN_DIR, render
from .vendor_osqp import prefix_osqp
from .contract_c import ZERO_INIT, c_header, c_lines, include, public_contract, runtime_contract
from .. import contract
from ..condense import INF
from ..contract import by_name
from ..controllers import REANCHOR_AFTER, check_output_disturbance
from ..huber import HUBER_RIDGE, huber_rates
from ..problem import Problem, psd_sqrt
from .modes import (RUNTIME_FILES as MODE_FILES, check_modes, condenser, data_parts,
                            extra_rows, has_w_box, write_modes_header)
from ..qp import (DAQP_DEFAULTS, DAQP_REGULARISATION, OSQP_DEFAULTS, _DAQP_STATUS,
                  _pop_unconstrained_first)

__all__ = ["generate", "GeneratedCode", "IndependentCode", "SCHEMES", "MemoryBudgetWarning", "CODEGEN_DIR", "RUNTIME_DIR",
           "codegen_defaults", "daqp_codegen_settings", "PROJECT_CFLAGS", "OSQP_CFLAGS",
           "DAQP_CFLAGS", "CASADI_CFLAGS", "SOFTEN_DEFAULT", "QP_SOLVERS"]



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
#: DAQPSettings fields that are ints (the rest are c_float)
_DAQP_INT_SETTINGS = ("cycle_tol", "iter_limit", "eq_reduction", "presolve")
#: linear-system solvers of the hard QP's OSQP workspace (``generate(linsys=...)``)
LINSYS = ("dense", "qdldl")


def codegen_defaults(precision):
    """OSQP settings used by ``generate(qp_solver="osqp")`` unless ``solver_options`` overrides them.

    ``qp.OSQP_DEFAULTS`` as they are, for both precisions: the Python
    ``OSQPBackend`` and the generated C run the same settings, the same cap
    (``max_iter`` 4000) included, so the two agree step by step (with 500 in C and
    4000 in Python a capped step made them differ by 3e-3 in u). The cap is the
    one that keeps Python's OSQP robust on the ill-conditioned long horizons; the
    time it costs a generated step at the cap is what ``rtmhempc budget --qp-solver
    osqp`` reports (with the largest cap that fits a budget, to pass as
    ``solver_options={"max_iter": ...}``). (Loosening eps for float, e.g. 1e-4,
    stops the badly scaled van der Pol QPs after ~10 iterations with inputs 0.4 off;
    at 1e-6 the float solve still converges there and stays within 2e-2 of the
    double path.)
    """
    if precision not in ("double", "float"):
        raise ValueError(f"precision must be 'double' or 'float', got {precision!r}")
    opts = dict(OSQP_DEFAULTS)
    opts["unconstrained_first"] = True    # see qp.unconstrained_minimiser (not an OSQP setting)
    return opts


def daqp_codegen_settings(solver_options=None):
    """DAQP settings of the generated workspace: DAQP's own defaults, then
    ``qp.DAQP_DEFAULTS`` (what ``DAQPBackend`` uses in Python), then ``solver_options``.

    Also returns ``unconstrained_first`` (the shortcut before DAQP). The equality
    elimination and the mixed-integer presolve are not vendored: ``eq_reduction``
    must be off (-1) and ``presolve`` 0 (no binary constraints: nothing to presolve).
    """
    import daqp

    opts = dict(daqp.Model().settings)
    opts.update(DAQP_DEFAULTS)
    if solver_options:
        if not isinstance(solver_options, dict):
            raise TypeError("solver_options must be a dict of DAQP settings")
        opts.update(solver_options)
    uf = _pop_unconstrained_first(opts, True)
    known = set(daqp.Model().settings)
    bad = sorted(set(opts) - known)
    if bad:
        raise ValueError(f"solver_options: unknown DAQP setting(s) {bad}; DAQP has {sorted(known)}")
    if opts.get("eq_reduction", -1) != -1:
        raise ValueError("solver_options: eq_reduction must be -1 (off) in generated code "
                         "(DAQP's equality elimination is not vendored)")
    opts["eq_reduction"], opts["presolve"] = -1, 0
    if opts.get("time_limit", 0):
        raise ValueError("solver_options: time_limit needs DAQP's profiling timer; "
                         "bound the work with iter_limit")
    opts["unconstrained_first"] = uf
    return opts


#: stopping rule of the structured path in float (the double one, 1e-10 / 1e-16, is below the
#: round-off of float: every constrained step would end at the cap)
RICCATI_FLOAT = dict(tol=1e-5, mu_tol=1e-9)


def default_qp_solver(problem):
    """``generate(qp_solver=None)``: :func:`rtmhempc.stages.default_solver` for generated code,
    but OSQP for the worst case with a W box."""
    from ..stages import default_solver

    return "osqp" if has_w_box(problem) else default_solver(problem, generated=True)


def riccati_codegen_settings(solver_options=None, precision="double"):
    """Settings of the generated structured path: ``riccati.RICCATI_DEFAULTS`` (what
    ``RiccatiBackend`` uses in Python; in float :data:`RICCATI_FLOAT` over them), then
    ``solver_options`` (validated as the back end)."""
    from ..qp import RiccatiBackend

    if solver_options is not None and not isinstance(solver_options, dict):
        raise TypeError("solver_options must be a dict of riccati settings")
    base = dict(RICCATI_FLOAT) if precision == "float" else {}
    be = RiccatiBackend(None, dict(base, **(solver_options or {})))
    return dict(be.options, unconstrained_first=be.unconstrained_first)


def _riccati_config(cond, opts, soft_opts, riccati):
    """``RTM_RC_*`` of the structured path (rtm_riccati.c): the stage sizes it is compiled
    for, the sides' buffer, the soft rates, the iteration caps and tolerances."""
    if not riccati:
        return [("QP_RICCATI", "0")]
    from ..riccati import SOFT_REGULARISATION
    from ..soft import soft_rates

    nx, nu, Ne, Nc = cond.nx, cond.nu, cond.Ne, cond.Nc
    rate = bool(Nc) and (cond.problem.Rd is not None or len(cond.di) > 0)
    nv = len(cond.vi)
    nqm = max(nx if Ne else 0, nu if Nc else 0) + nv
    x_rate, v_rate = soft_rates(cond.problem, cond.phi, cond.vlo, cond.vup)
    fr = lambda v: repr_float(v, 17)  # noqa: E731
    so = soft_opts or opts
    return [("QP_RICCATI", "1"),
            ("RC_RATE", 1 if rate else 0),
            ("RC_NXM", nx + (nu if rate else 0)),
            ("RC_NQM", max(nqm, 1)),
            ("RC_NV", nv),
            ("RC_SBUF", max(2 * cond.m_rows + 2 * nv * (Ne + 1), 1)),
            ("RC_XRATE", fr(x_rate)), ("RC_VRATE", fr(v_rate)),
            ("RC_REG", fr(SOFT_REGULARISATION)),
            ("RC_ITER", int(opts['iter_limit'])),
            ("RC_SOFT_ITER", int(so['iter_limit'])),
            ("RC_TOL", fr(opts['tol'])), ("RC_MU_TOL", fr(opts['mu_tol']))]


def _fmt(precision):
    if precision == "double":
        return lambda v: repr_float(v, 17)
    return lambda v: repr_float(v, 9) + "f"


def repr_float(v, digits):
    """Deterministic C literal (``%.17g`` / ``%.9g``) with a decimal point or exponent."""
    s = "%.*g" % (digits, float(v))
    if "inf" in s or "nan" in s:
        raise ValueError(f"non-finite constant {v!r} in generated data")
    if not any(ch in s for ch in ".e"):
        s += ".0"
    return s


def _carray(ctype, name, values, fmt, per_line=8, const=True):
    vals = list(values)
    n = len(vals)
    if n == 0:                 # C99 has no empty arrays: one padding entry
        vals = [0]
    body = []
    for i in range(0, len(vals), per_line):
        body.append("    " + ", ".join(fmt(v) for v in vals[i:i + per_line]) + ",")
    q = "const " if const else ""
    return f"{q}{ctype} {name}[{max(n, 1)}] = {{\n" + "\n".join(body) + "\n};\n"


class GeneratedCode:
    """A generated C tree; ``build()`` turns it into a controller object.

    Attributes
    ----------
    out_dir : Path
    problem : Problem
    precision : {"double", "float"}
    prefix : str
    solver_options : dict
        The OSQP settings baked into the workspace (pass the same ones to a
        Python ``SimultaneousController`` to compare).
    dims : dict
        nx, nu, ny, Ne, Nc, nz, m, nnz_A, nnz_P.
    x_prior : ndarray
        Prior used for the representative QP (and the default of ``init``).
    soften : bool
        Whether the C solves the softened QP after an infeasible/failed hard one.
    soft_options : dict or None
        OSQP settings of the softened workspace (``solver_options`` + ``soft.SOFT_OSQP``).
    linsys : {"dense", "qdldl"} or None
        Linear-system solver of the hard QP's OSQP workspace (None with DAQP).
    qp_solver : {"daqp", "osqp"}
        Solver of the hard QP (see ``generate``).
    target : {"host", "cortex-m4"}
    sizes : SizeEstimate or None
        Static bytes by section estimated before compiling (:mod:`rtmhempc.codegen.size`).
    """

    target = "host"
    sizes = None
    #: ``generate(scheme=...)``
    scheme = "simultaneous"

    def __init__(self, out_dir, problem, precision, prefix, solver_options, dims, x_prior,
                 soften=True, soft_options=None, linsys="dense", qp_solver="osqp"):
        self.out_dir = Path(out_dir)
        self.linsys = linsys
        self.qp_solver = qp_solver
        self.problem, self.precision, self.prefix = problem, precision, prefix
        self.solver_options, self.dims, self.x_prior = solver_options, dims, x_prior
        self.soften, self.soft_options = soften, soft_options

    # -- sources -------------------------------------------------------------
    @property
    def project_sources(self):
        """The project's own C (compiled with warnings as errors)."""
        o = self.out_dir
        return [*(o / "runtime" / f for f in _CORE_RUNTIME_SRC),
                o / "runtime" / "rtm_daqp.c", o / "runtime" / "rtm_daqp_shim.c",
                *(o / "runtime" / f for f in MODE_FILES),
                o / f"{self.prefix}data.c"]

    @property
    def model_sources(self):
        return [self.out_dir / f"{self.prefix}model.c"]

    @property
    def workspace_sources(self):
        """The OSQP workspaces (hard QP with qp_solver="osqp", softened QP) and, with DAQP,
        DAQP's (prefixed) sources: compiled once per controller."""
        ws = [self.out_dir / "osqp" / f"{self.prefix}qp_workspace.c"] \
            if self.qp_solver == "osqp" else []
        if self.soften and self.qp_solver == "osqp":
            ws.append(self.out_dir / "osqp" / f"{self.prefix}sqp_workspace.c")
        return ws + self.daqp_sources

    @property
    def daqp_sources(self):
        """DAQP's vendored sources (every symbol prefixed; empty with qp_solver="osqp")."""
        return sorted((self.out_dir / "daqp" / "src").glob("*.c")) \
            if self.qp_solver == "daqp" else []

    @property
    def daqp_names_header(self):
        """The header renaming DAQP's symbols, force-included where DAQP is compiled."""
        return self.out_dir / "daqp" / f"{self.prefix}daqp_names.h"

    @property
    def osqp_library_sources(self):
        """OSQP's library (every symbol renamed ``<prefix>osqp__*``): compiled per controller."""
        if self.qp_solver != "osqp":
            return []
        return sorted((self.out_dir / "osqp" / "src").glob("*.c"))

    @property
    def include_dirs(self):
        o = self.out_dir
        inc = [o, o / "runtime"]
        if self.qp_solver == "osqp":
            inc += [o / "osqp", o / "osqp" / "inc" / "public", o / "osqp" / "inc" / "private"]
        if self.qp_solver == "daqp":
            inc += [o / "daqp" / "include"]
        return inc

    def include_dirs_for(self, src):
        """Include directories of one source file (every file of a simultaneous tree: the same)."""
        return self.include_dirs

    def flags_for(self, src):
        """Warning flags for one source file (strict for the project's C)."""
        src = Path(src)
        o = self.out_dir
        if src in self.daqp_sources or src in (o / "runtime" / "rtm_daqp.c",
                                               o / "runtime" / "rtm_daqp_shim.c"):
            names = ["-include", str(self.daqp_names_header)] if self.qp_solver == "daqp" else []
            return (list(DAQP_CFLAGS) if src in self.daqp_sources else list(PROJECT_CFLAGS)) + names
        if src in self.osqp_library_sources or src in self.workspace_sources:
            return list(OSQP_CFLAGS)
        if src in self.model_sources:
            extra = ["-include", str(self.out_dir / "runtime" / "float_math.h")] \
                if self.precision == "float" else []
            return list(CASADI_CFLAGS) + extra
        return list(PROJECT_CFLAGS)

    def build(self, build_dir=None, cc="gcc", opt="-O2", jobs=2, x_prior=None, u_prev=None):
        """Compile a shared library with ``cc`` and load it (see :mod:`rtmhempc.codegen.binding`).

        ``x_prior`` and ``u_prev`` start the controller (default: the generation's prior and
        ``u_{-1} = 0``, which ``init()`` refuses when U excludes 0: give ``u_prev`` then).
        """
        from .binding import build_shared, binding_class

        lib = build_shared(self, build_dir, cc=cc, opt=opt, jobs=jobs)
        return binding_class(self.scheme)(self, lib, x_prior=x_prior, u_prev=u_prev)

    def export_fmu(self, path, fmi_version=2, cc="gcc", opt="-O2", jobs=2):
        """Write an FMI 2.0 co-simulation FMU of this controller (docs/fmu.md).

        The FMU holds the model description, the sources and a Linux x86_64 binary built now
        from them with the FMI headers of the installed FMPy (:mod:`rtmhempc.codegen.fmu`).
        The variables follow the scheme: a controller (``y`` -> ``u``, ``x_hat``), an estimator
        (``scheme="estimator"``: ``y``, ``u_applied`` -> ``x_hat``) or a state-feedback MPC
        (``scheme="mpc"``: ``x`` -> ``u``).

        Parameters
        ----------
        path : str or Path
            The ``.fmu`` file to write (its directory is created).
        fmi_version : int
            2 (FMI 2.0; the only one).
        cc, opt, jobs
            Compiler, optimisation flag and parallel jobs of the binary's build.

        Returns
        -------
        Path
            ``path``.
        """
        from .fmu import write_fmu

        return write_fmu(self, path, CODEGEN_DIR / "fmu", fmi_version=fmi_version, cc=cc,
                         opt=opt, jobs=jobs)

    def __repr__(self):
        return f"GeneratedCode({str(self.out_dir)!r}, prefix={self.prefix!r}, {self.precision})"


class IndependentCode(GeneratedCode):
    """The tree of ``generate(..., scheme="independent")``: two sub-controllers and a wrapper.

    ``parts`` are the :class:`GeneratedCode` of the MHE (``<prefix>mhe_``, ``out_dir/mhe``)
    and of the MPC (``<prefix>mpc_``, ``out_dir/mpc``); ``runtime/rtm_independent.c`` gives
    them the public API of ``<prefix>controller.h``. Every source compiles with the include
    directories and flags of the sub-tree it belongs to (:meth:`include_dirs_for`);
    :attr:`include_dirs` are those of a program that calls the controller.
    """

    scheme = "independent"

    def __init__(self, out_dir, problem, precision, prefix, parts, dims, x_prior):
        mhe = parts[0]
        super().__init__(out_dir, problem, precision, prefix, mhe.solver_options, dims, x_prior,
                         mhe.soften, mhe.soft_options, mhe.linsys, mhe.qp_solver)
        self.parts = tuple(parts)

    @property
    def wrapper_source(self):
        return self.out_dir / "runtime" / "rtm_independent.c"

    def _all(self, name):
        return [s for part in self.parts for s in getattr(part, name)]

    @property
    def project_sources(self):
        return self._all("project_sources") + [self.wrapper_source]

    # the sub-trees' sources of each kind, MHE's first
    model_sources = property(lambda self: self._all("model_sources"))
    workspace_sources = property(lambda self: self._all("workspace_sources"))
    daqp_sources = property(lambda self: self._all("daqp_sources"))
    osqp_library_sources = property(lambda self: self._all("osqp_library_sources"))

    @property
    def include_dirs(self):
        return [self.out_dir]

    def _part(self, src):
        src = Path(src)
        return next((p for p in self.parts if p.out_dir in src.parents), None)

    def include_dirs_for(self, src):
        part = self._part(src)
        if part is not None:
            return part.include_dirs_for(src)
        return [self.out_dir] + [p.out_dir for p in self.parts]

    def flags_for(self, src):
        part = self._part(src)
        return part.flags_for(src) if part is not None else list(PROJECT_CFLAGS)


def _check(problem, precision, prefix, sqp_iterations, disturbance, arrival):
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be an rtmhempc.Problem, got {type(problem).__name__}")
    if precision not in ("double", "float"):
        raise ValueError(f"precision must be 'double' or 'float', got {precision!r}")
    if sqp_iterations != 1:
        raise ValueError(f"sqp_iterations={sqp_iterations!r}: generated code does one QP per "
                         "step (sqp_iterations=1)")
    check_modes(problem, disturbance, arrival)
    if not isinstance(prefix, str) or not prefix.isidentifier() or not prefix.endswith("_"):
        raise ValueError(f"prefix must be a C identifier ending in '_', got {prefix!r}")
    if prefix.lower() != prefix:
        raise ValueError(f"prefix must be lower case (enum constants use its upper case), "
                         f"got {prefix!r}")
    if not re.fullmatch(r"[a-z][a-z0-9]*(_[a-z0-9]+)*_", prefix):
        raise ValueError(f"prefix must start with a letter and hold only a-z, 0-9 and single '_' "
                         f"(CasADi's function names refuse '__'), got {prefix!r}")


def generate(problem, out_dir, precision="double", prefix=None, solver_options=None,
             x_prior=None, sqp_iterations=1, disturbance=None, arrival=None, soften=None,
             target="host", soft_solver_options=None, linsys="dense", flash=None, ram=None,
             verbose=True, qp_solver=None, daqp_source=None, scheme="simultaneous"):
    """Write the C controller of ``problem`` into ``out_dir``.

    Parameters
    ----------
    problem : Problem
    out_dir : str or Path
        Created if missing; generated files are overwritten.
    precision : {"double", "float"}
    prefix : str, optional
        Lower-case C identifier ending in ``_`` put on every exported symbol
        (default ``"<model.name>_"``, lower case, runs of ``_`` made one); enum constants use
        its upper case.
    solver_options : dict, optional
        OSQP settings overriding :func:`codegen_defaults` (e.g. tighter eps), and
        ``unconstrained_first`` (default True): as the Python controllers, solve
        ``H z = -g`` by Cholesky first and skip OSQP when no bound is active
        (:func:`rtmhempc.qp.unconstrained_minimiser`).
    x_prior : array_like (nx,), optional
        Prior for the representative first QP (default zeros).
    sqp_iterations : int
        Must be 1 (one QP per step); other values are refused.
    disturbance, arrival : str, optional
        Default: the problem's; when given they must equal it
        (:func:`rtmhempc.codegen.modes.check_modes`). ``"worst_case"`` with a W
        box generates the dualised QP with ``linsys="qdldl"`` and without the
        softened QP (``soften=True`` is refused).
    soften : bool, optional
        Also generate the softened QP (:mod:`rtmhempc.soft`, its own OSQP
        workspace ``<prefix>sqp_``): when the hard QP is infeasible or fails
        the C solves it like ``SimultaneousController`` (status ``SOFTENED``).
        ``False`` saves its flash/RAM; such steps then fall back. Default:
        ``SOFTEN_DEFAULT[target]`` (on for ``"host"``, off for ``"cortex-m4"``).
    target : {"host", "cortex-m4"}
        Only selects the defaults above.
    soft_solver_options : dict, optional
        Settings of the softened workspace over ``solver_options`` +
        ``soft.SOFT_OSQP`` (what ``SimultaneousController`` uses); e.g. a lower
        ``max_iter`` to bound a softened step's time (then it differs from Python).

    qp_solver : {"daqp", "osqp", "riccati"}, optional
        Solver of the hard QP (default None: the measured rule of
        :func:`rtmhempc.stages.default_solver` for generated code, the structured path for
        ``nx >= 8`` or ``Ne + Nc >= 60``, else ``"daqp"``; ``"osqp"`` for the worst case with
        a W box, whose dualised QP is generated for OSQP only). ``"riccati"``: the
        structured path (``runtime/rtm_riccati.c``: the window as a multistage QP, the
        Riccati recursion and a Riccati-factored interior point with the cap ``iter_limit``,
        static memory linear in the horizon; ``solver_options`` over
        ``riccati.RICCATI_DEFAULTS``, in float over :data:`RICCATI_FLOAT`); Python's
        ``solver="riccati"`` gives the same answers. ``"daqp"``: DAQP's dense dual
        active-set method (``runtime/rtm_daqp.c``; C sources from the pinned
        PyPI sdist, :mod:`rtmhempc.codegen.vendor_daqp`), the QP of
        :class:`rtmhempc.qp.DAQPBackend` with ``solver_options`` over
        ``qp.DAQP_DEFAULTS``; Python's ``solver="daqp"`` gives the same answers.
        ``"osqp"``: OSQP's ADMM workspace (``solver_options`` over
        :func:`codegen_defaults`; see ``linsys``). The softened QP
        (``soften``) is solved by OSQP in both cases.
    daqp_source : str or Path, optional
        A local DAQP sdist or ``csrc`` folder (default ``$RTMHEMPC_DAQP_SOURCE``,
        else the pinned sdist downloaded once into ``~/.cache/rtmhempc``).
    linsys : {"dense", "qdldl"}
        Linear-system solver of the hard QP's OSQP workspace (``qp_solver="osqp"``). ``"dense"``
        (default): OSQP's ADMM with its KKT system reduced to the nz x nz
        matrix P + sigma I + A' diag(rho) A and a dense Cholesky
        (``runtime/rtm_linsys.c``): the condensed QP's P and rows of A are
        dense, and the sparse LDL' of the (nz + m) KKT matrix cost ~2.5 times
        as many instructions (van der Pol Ne = Nc = 10). ``"qdldl"``: OSQP's
        own sparse LDL', as generated by OSQP. Same iterates up to round-off.
        The softened QP always keeps QDLDL (its slack columns are sparse).
    flash, ram : int, optional
        Budgets in bytes: a :class:`MemoryBudgetWarning` when the estimate of
        the generated arrays (``.text + .rodata + .data`` / ``.data + .bss``,
        :func:`rtmhempc.codegen.size.estimate`) exceeds them, before anything is compiled.
    verbose : bool
        Print the sizes (nz, m, estimated static bytes by section).
    scheme : {"simultaneous", "independent", "estimator", "mpc"}
        ``"simultaneous"`` (default): :class:`~rtmhempc.SimultaneousController`'s one QP per
        step; for a problem with ``Nc = 0`` the default is ``"estimator"``:
        :class:`~rtmhempc.Estimator` (``<prefix>estimate(y, u_applied, x_hat)``; its
        ``build()`` has ``step(y)`` return ``x_hat``). ``"mpc"``:
        :class:`~rtmhempc.MPCController` (``<prefix>step_state(x, u)``). ``"independent"``: :class:`~rtmhempc.IndependentController`, the MHE QP
        (phi = 1) then the MPC QP (phi = 0, x_k pinned at the MHE's estimate), generated as
        two sub-controllers ``<prefix>mhe_`` (``out_dir/mhe``) and ``<prefix>mpc_``
        (``out_dir/mpc``), each with its own condensing data and solver workspaces, behind
        the same public header ``<prefix>controller.h``
        (``runtime/rtm_independent.c``). The closed-form worst case is the MPC's (as
        :func:`rtmhempc.worstcase.make_condenser`); refused: the worst case's W box.

    Returns
    -------
    GeneratedCode
        (an :class:`IndependentCode` for ``scheme="independent"``)
    """
    if isinstance(problem, Problem) and scheme == "simultaneous":
        check_output_disturbance(problem, qp_solver or "daqp")   # the Python controller's refusal
    if isinstance(problem, Problem):    # estimated parameters / offset-free: the augmented state
        problem = problem.core
    if prefix is None and isinstance(problem, Problem):    # a valid prefix from any model name
        prefix = re.sub(r"_+", "_", problem.model.name.lower()).strip("_") + "_"
    _check(problem, precision, prefix, sqp_iterations, disturbance, arrival)
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    if problem.Nc == 0 and scheme == "simultaneous":    # an estimation problem: the estimator
        scheme = "estimator"
    if problem.Nc == 0 and scheme != "estimator":
        raise ValueError(f"scheme={scheme!r}: the problem has Nc = 0 (no control window); "
                         "an estimation problem generates scheme='estimator'")
    if scheme == "independent" and has_w_box(problem):
        raise ValueError("scheme='independent' is generated without the worst case's W box: "
                         "disturbance='worst_case' with w_bounds needs scheme='simultaneous' "
                         "(or no w_bounds: the closed-form worst case in the MPC)")
    check_budget("flash", flash)
    check_budget("ram", ram)
    if linsys not in LINSYS:
        raise ValueError(f"linsys must be one of {LINSYS}, got {linsys!r}")
    if qp_solver is None:    # the Python default's rule; the W-box worst case's QP is OSQP's
        qp_solver = default_qp_solver(problem)
    if qp_solver not in QP_SOLVERS:
        raise ValueError(f"qp_solver must be one of {QP_SOLVERS} or None, got {qp_solver!r}")
    daqp = qp_solver == "daqp"
    if qp_solver == "riccati":
        from ..stages import check_structured

        check_structured(problem, "qp_solver")
    if qp_solver == "riccati" and problem.disturbance == "worst_case":
        raise ValueError("qp_solver='riccati' (the structured path) does not take "
                         "disturbance='worst_case': its maximisation over the future w is "
                         "generated on the dense path; use qp_solver='daqp' (or 'osqp')")
    if problem.v_huber is not None and not daqp:
        # the Huber QP's C runtime (rtm_huber.c) is DAQP's (soft constraints); OSQP's pairs
        # converge slowly (rtmhempc.huber.HuberCondenser), the structured path has none
        raise ValueError("v_huber: generated code solves the Huber measurement cost with "
                         "qp_solver='daqp' only")
    if daqp and has_w_box(problem):
        raise ValueError("qp_solver='daqp': the worst case with a W box (its dualised QP) is "
                         "generated for OSQP only; pass qp_solver='osqp' (or None)")
    if qp_solver == "osqp" and not (np.all(problem.x_scale == 1) and np.all(problem.u_scale == 1)):
        # DAQP's Jacobi scaling makes the variable scales drop out (D already normalises
        # every column); OSQP's iterates depend on them and the C does not apply them
        raise ValueError("qp_solver='osqp' in generated code needs x_scale = u_scale = 1 "
                         "(use qp_solver='daqp', which is invariant to them)")
    if target not in SOFTEN_DEFAULT:
        raise ValueError(f"target must be one of {sorted(SOFTEN_DEFAULT)}, got {target!r}")
    args = (precision, prefix, solver_options, x_prior, soften, target, soft_solver_options,
            linsys, qp_solver, daqp_source)
    if scheme == "independent":
        gen = _write_independent(problem, Path(out_dir), *args)
    elif scheme == "estimator":     # the independent scheme's MHE, public
        gen = _write_tree(_estimation_part(problem), Path(out_dir), *args, role="estimation")
    elif scheme == "mpc":           # the independent scheme's MPC, public
        gen = _write_tree(_control_part(problem), Path(out_dir), *args, role="control")
    else:
        gen = _write_tree(problem, Path(out_dir), *args)
    gen.scheme = scheme
    gen.target = target
    gen.sizes = report_sizes(gen, target, flash, ram, verbose)
    return gen


def _write_tree(problem, out, precision, prefix, solver_options, x_prior, soften, target,
                soft_solver_options, linsys, qp_solver, daqp_source, role="simultaneous"):
    """One controller's tree in ``out`` (``generate``'s arguments, checked); ``role`` as
    :class:`rtmhempc.condense.Condenser`: the independent scheme's sub-controllers."""
    daqp = qp_solver == "daqp"
    riccati = qp_solver == "riccati"
    cond = condenser(problem, role)
    if daqp:
        opts = daqp_codegen_settings(solver_options)
        osqp_opts = None
    elif riccati:
        opts = riccati_codegen_settings(solver_options, precision)
        osqp_opts = None
    else:
        opts = codegen_defaults(precision)
        opts.update(getattr(cond, "osqp_defaults", {}))     # as qp.OSQPBackend: a QP family's needs
        if has_w_box(problem):
            # the dualised QP's rows are not contiguous column ranges (rtm_linsys.c) and it has no
            # softened form: QDLDL, no softening
            if soften:
                raise ValueError("soften=True: the worst case with a W box is generated without "
                                 "the softened QP")
            linsys, soften = "qdldl", False
        if solver_options:
            if not isinstance(solver_options, dict):
                raise TypeError("solver_options must be a dict of OSQP settings")
            opts.update(solver_options)
        opts["unconstrained_first"] = _pop_unconstrained_first(opts, True)   # validated
        osqp_opts = opts
    mdl = problem.model
    nx, nu, ny = mdl.nx, mdl.nu, mdl.ny
    aug = problem.augmentation
    if aug is not None:
        x_prior = aug.prior(np.zeros(aug.nx) if x_prior is None else x_prior)
    x_prior = np.zeros(nx) if x_prior is None else np.asarray(x_prior, float).reshape(nx)
    out.mkdir(parents=True, exist_ok=True)

    soften = SOFTEN_DEFAULT[target] if soften is None else soften
    if not isinstance(soften, bool):
        raise TypeError(f"soften must be True or False, got {soften!r}")
    qp0 = _representative_qp(cond, problem, x_prior)
    if daqp:
        from .vendor_daqp import vendor_daqp

        vendor_daqp(out / "daqp", prefix, precision, daqp_source)
        _daqp_layout(cond, qp0)          # checks the bound rows
        linsys = None
    elif (out / "daqp").exists():
        shutil.rmtree(out / "daqp")
    if riccati:
        linsys = None
    if qp_solver == "osqp":
        _write_osqp(cond, qp0, osqp_opts, out / "osqp", prefix, precision)
        if linsys == "dense":
            _use_dense_linsys(out / "osqp" / f"{prefix}qp_workspace.c", f"{prefix}qp_")
    elif (out / "osqp").exists():
        shutil.rmtree(out / "osqp")
    sc, sopts = None, None
    soft_ws = [out / "osqp" / f"{prefix}sqp_workspace.{e}" for e in ("c", "h")]
    for f in soft_ws:
        if f.exists():
            f.unlink()
    if soften:
        if soft_solver_options is not None and not isinstance(soft_solver_options, dict):
            raise TypeError("soft_solver_options must be a dict of "
                            f"{'DAQP' if daqp else 'OSQP'} settings")
        if daqp:
            sc, sopts = _soft_daqp(cond, solver_options, soft_solver_options)
        elif riccati:
            from ..soft import SOFT_SETTINGS
            sopts = riccati_codegen_settings(dict(solver_options or {}, **SOFT_SETTINGS["riccati"],
                                                  **(soft_solver_options or {})), precision)
        else:
            sc, sopts = _write_soft_osqp(cond, qp0, osqp_opts, out, prefix, precision,
                                         soft_solver_options)
    _write_model(mdl, out, prefix, precision)
    (out / "runtime").mkdir(exist_ok=True)
    for f in RUNTIME_FILES:
        shutil.copyfile(RUNTIME_DIR / f, out / "runtime" / f)
    dims = dict(nx=nx, nu=nu, ny=ny, Ne=cond.Ne, Nc=cond.Nc, nz=cond.nz, m=cond.m_rows,
                nnz_A=0 if riccati else int(len(cond.A_rows)),
                nnz_P=0 if riccati else int(len(cond.P_rows)),
                ns=sc.ns if sc else (1 if riccati and soften else 0), nnz_A_soft=int(len(sc.A_rows)) if sc and not daqp else 0,
                nnz_P_soft=int(len(sc.P_rows)) if sc and not daqp else 0,
                nt=sc.nt if sc and daqp else 0, nth=_huber_parts(problem, cond),
                nxp=aug.nx if aug else nx, n_theta=aug.n_theta if aug else 0,
                n_d=aug.n_d if aug else 0)
    _write_config(out, problem, cond, prefix, precision, dims, opts, linsys, qp_solver, soften,
                  role, sopts)
    _write_public_header(out, prefix, precision, dims,
                         scheme={"estimation": "estimator", "control": "mpc"}.get(role, role),
                         role=role)
    _write_data(out, problem, cond, prefix, precision, sc, linsys, qp_solver)
    write_modes_header(out, problem, prefix, _fmt(precision), cond)
    _write_build_files(out, prefix, precision, qp_solver, soften)
    meta = dict(prefix=prefix, precision=precision, dims=dims, qp_solver=qp_solver,
                solver_options={k: opts[k] for k in sorted(opts)}, model=mdl.name,
                problem=repr(problem), soften=soften, linsys=linsys, role=role,
                soft_options={k: sopts[k] for k in sorted(sopts)} if sopts else None)
    (out / "rtmhempc_codegen.json").write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
    gen = GeneratedCode(out, problem, precision, prefix, opts, dims, x_prior, soften, sopts,
                        linsys, qp_solver)
    gen.target = target
    return gen


def _control_part(problem):
    """The problem of an MPC tree: no arrival cost (phi = 0), so no arrival update."""
    return problem if problem.arrival == "fixed" else \
        problem.replace(arrival="fixed", arrival_options=None)


def _estimation_part(problem):
    """The problem of an MHE tree: no future disturbances (worstcase.make_condenser: the worst
    case is the MPC's)."""
    return problem if problem.disturbance == "none" else \
        problem.replace(disturbance="none", Qwc=None)


def _write_independent(problem, out, precision, prefix, solver_options, x_prior, soften, target,
                       soft_solver_options, linsys, qp_solver, daqp_source):
    """The tree of ``scheme="independent"``: the MHE and MPC sub-controllers (``mhe/``,
    ``mpc/``: each a whole tree of :func:`_write_tree`, role ``"estimation"`` / ``"control"``)
    and, at the top, the public header, ``rtm_config.h`` (for the wrapper and for programs
    around the controller), ``runtime/rtm_independent.c`` and the build files."""
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("osqp", "daqp", "runtime"):          # a simultaneous tree generated here before
        if (out / stale).is_dir():
            shutil.rmtree(out / stale)
    for stale in (f"{prefix}data.c", f"{prefix}model.c", f"{prefix}model.h", f"{prefix}config.h",
                  f"{prefix}modes.h"):
        if (out / stale).exists():
            (out / stale).unlink()
    ctl, est = _control_part(problem), _estimation_part(problem)
    rest = (solver_options, x_prior, soften, target, soft_solver_options, linsys, qp_solver,
            daqp_source)
    parts = (_write_tree(est, out / "mhe", precision, f"{prefix}mhe_", *rest,
                         role="estimation"),
             _write_tree(ctl, out / "mpc", precision, f"{prefix}mpc_", *rest, role="control"))
    mhe, mpc = parts
    mdl = problem.model
    dims = dict(nx=mdl.nx, nu=mdl.nu, ny=mdl.ny, Ne=problem.Ne, Nc=problem.Nc,
                nz=mhe.dims["nz"] + mpc.dims["nz"], m=mhe.dims["m"] + mpc.dims["m"],
                nxp=mhe.dims["nxp"], n_theta=mhe.dims["n_theta"], n_d=mhe.dims["n_d"],
                mhe=mhe.dims, mpc=mpc.dims)
    _write_public_header(out, prefix, precision, dims, scheme="independent")
    P = prefix.upper()
    (out / "rtm_config.h").write_text(c_header(f"{P}RTM_CONFIG_H", (
        "Generated by rtmhempc.codegen: the independent scheme's wrapper configuration\n"
        " * (runtime/rtm_independent.c) and what a program around the controller needs."), [
        include(f"{prefix}controller.h"),
        ("PREFIX", prefix),
        ("MHE_PREFIX", f"{prefix}mhe_"), ("MPC_PREFIX", f"{prefix}mpc_"),
        ("MHE_HEADER", f'"{prefix}mhe_controller.h"'),
        ("MPC_HEADER", f'"{prefix}mpc_controller.h"'),
        f"typedef {prefix}real real;",
        ("NX", mdl.nx), ("NU", mdl.nu), ("NY", mdl.ny),
        ("NE", problem.Ne), ("NC", problem.Nc), ("NP", mdl.n_p),
        ("OK", f"{P}OK"), ("FALLBACK", f"{P}FALLBACK"),
        ("BAD_ARGUMENT", f"{P}BAD_ARGUMENT"), ("SOFTENED", f"{P}SOFTENED"),
        ("QP_SOLVED", f"{P}QP_SOLVED"), ("QP_FAILED", f"{P}QP_FAILED"),
        ("QP_NONE", f"{P}QP_NONE")]))
    (out / "runtime").mkdir(exist_ok=True)
    shutil.copyfile(RUNTIME_DIR / "rtm_independent.c", out / "runtime" / "rtm_independent.c")
    _write_independent_build_files(out, prefix, precision)
    meta = dict(prefix=prefix, precision=precision, dims=dims, scheme="independent",
                qp_solver=qp_solver, model=mdl.name, problem=repr(problem), soften=mhe.soften,
                parts={"mhe": f"{prefix}mhe_", "mpc": f"{prefix}mpc_"})
    (out / "rtmhempc_codegen.json").write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
    gen = IndependentCode(out, problem, precision, prefix, parts, dims, mhe.x_prior)
    gen.target = target
    return gen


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


def _soft_daqp(cond, solver_options, extra=None):
    """The softened QP through DAQP (:class:`rtmhempc.soft.DAQPSoftCondenser`) and its settings
    (as ``_LTVSolver._soft_solver``: the controller's, then ``SOFT_SETTINGS["daqp"]``, then
    ``extra``). Checks the layout the C runtime assumes: the slack variables belong to the V
    rows, a contiguous block, in order."""
    from ..soft import SOFT_SETTINGS, DAQPSoftCondenser

    sc = DAQPSoftCondenser(cond)
    vb = cond.blocks.get("v", slice(0, 0))
    if sc.nt and not np.array_equal(sc.t_rows, np.arange(vb.start, vb.stop)):
        raise RuntimeError("the slack variables of the softened QP are not the V rows")
    sopts = daqp_codegen_settings(dict(solver_options or {}, **SOFT_SETTINGS["daqp"],
                                       **(extra or {})))
    return sc, sopts


def _write_soft_osqp(cond, qp0, opts, out, prefix, precision, extra=None):
    """Second workspace ``<prefix>sqp_``: the softened QP of the representative QP.

    Settings as ``_LTVSolver._solve_soft``: the controller's, then ``SOFT_OSQP``.
    Only the workspace files are kept; the OSQP library is the one of ``osqp/``.
    Also checks that the slack structure is the one the C runtime assumes.
    """
    import tempfile

    from ..soft import SOFT_OSQP, SoftCondenser

    sc = SoftCondenser(cond)
    sq0 = sc.soften(qp0)
    n, m, ns = cond.nz, cond.m_rows, sc.ns
    if not np.array_equal(sc.rows, np.arange(ns)):
        raise RuntimeError("softened rows are not the leading block of the hard rows")
    # C fills A_soft as [hard columns; per slack column (row k, row m+k)] and triu(H_soft) as
    # the hard triu followed, per coupled slack column, by all z rows and the coupled slack rows
    exp_r, cpl = [], np.flatnonzero(sc.coupled())
    for j in range(2 * ns):
        if j in set(cpl):
            exp_r += list(range(n)) + [n + i for i in cpl if i <= j]
    if not (np.array_equal(sc.A_rows[len(cond.A_rows):],
                           np.ravel([[j % ns, m + j] for j in range(2 * ns)]).astype(int))
            and np.array_equal(sc.A_rows[:len(cond.A_rows)], cond.A_rows)
            and np.array_equal(sc.P_rows[:len(cond.P_rows)], cond.P_rows)
            and np.array_equal(sc.P_rows[len(cond.P_rows):], np.array(exp_r, int))):
        raise RuntimeError("softened QP pattern differs from the one the C runtime fills")
    sopts = dict(opts, **SOFT_OSQP)
    sopts.update(extra or {})
    with tempfile.TemporaryDirectory() as tmp:
        _write_osqp(sc, sq0, sopts, Path(tmp) / "osqp", f"{prefix}s", precision)
        for e in ("c", "h"):
            shutil.copyfile(Path(tmp) / "osqp" / f"{prefix}sqp_workspace.{e}",
                            out / "osqp" / f"{prefix}sqp_workspace.{e}")
    return sc, sopts


def _representative_qp(cond, problem, x_prior):
    """The QP of step 0 from ``x_prior`` (what SimultaneousController sets up first)."""
    mdl = problem.model
    y0 = mdl.output(x_prior).reshape(1, mdl.ny)
    u_prev = np.zeros(mdl.nu)
    ubar = np.zeros((cond.Nc, mdl.nu))
    return cond.build(0, x_prior, np.zeros((0, mdl.nx)), ubar, y0, np.zeros((0, mdl.nu)),
                      x_prior, problem.P0_inv, u_prev, x_prior if cond.pin else None,
                      np.ones((1, mdl.ny), bool))


def _write_osqp(cond, qp0, opts, dest, prefix, precision):
    import osqp

    P, A = cond.csc(qp0)
    solver = osqp.OSQP()
    settings = {k: v for k, v in opts.items() if k != "unconstrained_first"}
    settings["verbose"] = False
    try:
        solver.setup(P, qp0.g, A, np.maximum(qp0.l, -INF), np.minimum(qp0.u, INF), **settings)
    except TypeError as exc:
        raise ValueError(f"solver_options: {exc}") from exc
    if dest.exists():
        shutil.rmtree(dest)
    solver.codegen(str(dest), prefix=f"{prefix}qp_", parameters="matrices",
                   use_float=(precision == "float"), force_rewrite=True)
    for extra in ("emosqp.c", "setup.py", "bindings.cpp", "Makefile", "CMakeLists.txt"):
        p = dest / extra
        if p.exists():
            p.unlink()
    for f in [*dest.glob("*.c"), *dest.glob("*.h")]:   # no date stamp: regenerating is no diff
        f.write_text(_OSQP_STAMP.sub("autogenerated by OSQP", f.read_text()))
    prefix_osqp(dest, prefix)     # <prefix>osqp__<name>: no clash with user code or other controllers


_OSQP_STAMP = re.compile(r"autogenerated by OSQP on [^\n]*")


_LINSYS_DEF = re.compile(r"^(?:OSQPInt|OSQPFloat|OSQPCscMatrix|QDLDL_int|QDLDL_bool|QDLDL_float"
                        r"|qdldl_solver)\s+(\w+)")


def _use_dense_linsys(ws_file, ws):
    """Point OSQP's workspace ``ws`` at ``<ws>dense`` (runtime/rtm_linsys.c) and drop QDLDL's data.

    OSQP's codegen writes the factorised KKT system as ``<ws>linsys*`` definitions
    (CSC of KKT and L, permutation, index maps: ~2 (nz+m)^2 numbers at most) and the
    solver struct ``<ws>linsys``; the dense solver needs none of them.
    """
    lines = ws_file.read_text().splitlines()
    out, skip, dropped = [], False, 0
    for line in lines:
        if skip:
            skip = line.strip() != "};"
            continue
        m = _LINSYS_DEF.match(line)
        if m and m.group(1).startswith(f"{ws}linsys"):
            dropped += 1
            skip = not line.rstrip().endswith(";")
            continue
        out.append(line)
    text = "\n".join(out) + "\n"
    ref = f"(LinSysSolver *)&{ws}linsys,"
    if dropped == 0 or text.count(ref) != 1:
        raise RuntimeError(f"unexpected OSQP workspace layout in {ws_file} (linsys='dense' needs "
                           f"the '{ws}linsys' definitions of OSQP 1.x codegen)")
    text = text.replace(ref, f"(LinSysSolver *)&{ws}dense,")
    if f"{ws}linsys" in text:
        raise RuntimeError(f"{ws_file}: '{ws}linsys' still referenced after removing its definitions")
    inc = include("qdldl_interface.h") + "\n"
    if inc not in text:
        raise RuntimeError(f"unexpected OSQP workspace layout in {ws_file}: no {inc.strip()}")
    text = text.replace(inc, inc + include("rtm_linsys.h") + "\n\n"
                        f"extern rtm_dense_linsys {ws}dense;   /* runtime/rtm_linsys.c */\n", 1)
    ws_file.write_text(text)


def _write_model(mdl, out, prefix, precision):
    # the known parameters p are the last input of both (empty when n_p = 0: the runtime
    # passes NULL, which CasADi's code reads as zeros)
    x, u, p = mdl.x_sym, mdl.u_sym, mdl.p_sym
    F = mdl.F_expr
    stage = ca.Function(f"{prefix}stage", [x, u, p],
                        [ca.densify(F), ca.densify(ca.jacobian(F, x)), ca.densify(ca.jacobian(F, u))])
    hx = mdl.h_expr
    # the input held when y was sampled (u_{j-1}) is the output's second argument (it matters
    # with feed-through only; data, so no dh/du is needed)
    output = ca.Function(f"{prefix}output", [x, u, p],
                         [ca.densify(hx), ca.densify(ca.jacobian(hx, x))])
    cg = ca.CodeGenerator(f"{prefix}model.c", {
        "with_header": True, "casadi_real": precision, "casadi_int": "int",
        "with_mem": False, "verbose": False, "prefix": f"{prefix}cg_"})
    cg.add(stage)
    cg.add(output)
    cg.generate(str(out) + "/")
    return stage, output


def _row_profile(cond):
    """A by rows as contiguous column ranges (runtime/rtm_linsys.c): row r holds columns
    ``[c0[r], c1[r])`` at ``off[r]``; CSC entry p goes to ``pos[p]``; ``total`` entries."""
    rows, cols = np.asarray(cond.A_rows), np.asarray(cond.A_cols)
    c0, c1 = np.zeros(cond.m_rows, int), np.zeros(cond.m_rows, int)
    for r in np.unique(rows):
        c0[r], c1[r] = cols[rows == r].min(), cols[rows == r].max() + 1
    off = np.concatenate([[0], np.cumsum(c1 - c0)])
    return c0, c1, off[:-1], off[rows] + cols - c0[rows], int(off[-1])


def _daqp_layout(cond, qp=None):
    """DAQP's constraint order of the condensed QP (as ``qp.DAQPBackend._layout``):
    ``brow[i]`` = the bound row of z_i (-1: none), ``grow`` = the general rows, ``gidx[r]`` =
    the general index of row r (-1: a bound row), ``bpos[i]`` = the CSC entry of z_i in its
    bound row (-1: none)."""
    n, m = cond.nz, cond.m_rows
    br, bc = cond.bound_rows(n, m)
    brow = np.full(n, -1, int)
    brow[bc] = br
    gen = np.ones(m, bool)
    gen[br] = False
    grow = np.flatnonzero(gen)
    gidx = np.full(m, -1, int)
    gidx[grow] = np.arange(len(grow))
    rows, cols = np.asarray(cond.A_rows), np.asarray(cond.A_cols)
    bpos = np.full(n, -1, int)
    for r, c in zip(br, bc):
        hit = np.flatnonzero((rows == r) & (cols == c))
        if len(hit) != 1:
            raise RuntimeError(f"bound row {r} has no pattern entry in column {c}")
        bpos[c] = hit[0]
    if qp is not None:   # a bound row is a z_c with a > 0 alone (its other pattern entries are 0)
        E = np.zeros((len(br), n))
        E[np.arange(len(br)), bc] = qp.A[br, bc]
        if not (np.array_equal(qp.A[br], E) and np.all(qp.A[br, bc] > 0)):
            raise RuntimeError("a bound row of the condensed QP is not a positive multiple of "
                               "its variable")
    return brow, grow, gidx, bpos


def _huber_parts(problem, cond):
    """Outlier parts of the Huber QP (``RTM_NTH``; rtmhempc.huber): (Ne + 1) ny when the
    problem has ``v_huber`` and the role measures (phi > 0), else 0."""
    if problem.v_huber is None or cond.role == "control" or cond.phi <= 0:
        return 0
    return (cond.Ne + 1) * cond.ny


def _idx_max(cond):
    """Largest value of the rtm_idx tables (A's row indices, dual maps, DAQP layout)."""
    return max(cond.m_rows, cond.nz + 1)


def _daqp_tail(nz, nt, nsoft, mg):
    """Entries of DAQP's per-solve vectors behind the packed factor in the H buffer
    (``RTM_DAQP_TAIL``, read by rtm_daqp.c): five of the largest working set,
    nz + nt + nsoft + 1, two of the largest QP's nz + nt variables and one per general row."""
    n = nz + nt
    return 5 * (n + nsoft + 1) + 2 * n + max(mg, 1)


def _hbuf(nz, nt, nsoft, mg):
    """Entries of the condensed QP's H buffer with DAQP: H (nz x nz), or the packed factor of
    the largest QP (nz + nt variables) followed by :func:`_daqp_tail`, whichever is larger."""
    n = nz + nt
    return max(nz * nz, n * (n + 1) // 2 + _daqp_tail(nz, nt, nsoft, mg), 1)


def _daqp_m_shared(cond):
    """Whether DAQP's M = A R^-1 can live in the state map's storage during a solve: every row of
    the state map but x_{k-ne}'s (an identity block) is a general row of A (all states boxed),
    so ``rtm_daqp.c`` restores the map from its rows of A_gen D after the solve."""
    nxi, nodes = len(cond.xi), cond.Ne + cond.Nc
    if nxi != cond.nx or nodes == 0:
        return False
    br = cond.bound_rows(cond.nz, cond.m_rows)[0]
    est, ctl = cond.blocks["x_est"], cond.blocks["x_ctl"]
    state = np.r_[est.start + nxi:est.stop, ctl.start:ctl.stop]   # nodes 1..Ne, then 1..Nc
    return len(state) == nodes * nxi and not np.isin(state, br).any()


def _mstore(cond, dims, mg, shared):
    """Entries of the condensed QP's state map buffer (``RTM_MSTORE``)."""
    m = (cond.Ne + cond.Nc + 1) * dims["nx"] * dims["nz"]
    n = dims["nz"] + dims.get("nt", 0) + dims.get("nth", 0)    # the largest QP's variables
    return max(m, max(mg, 1) * n) if shared else m


def _daqp_settings_init(opts):
    items = []
    for k in sorted(opts):
        if k == "unconstrained_first":
            continue
        v = opts[k]
        items.append(f".{k} = {int(v)}" if k in _DAQP_INT_SETTINGS else
                     f".{k} = (c_float){repr_float(v, 17)}")
    return "{" + ", ".join(items) + "}"


def _plain(cond):
    """The plain condenser of ``cond`` (z's layout; ``cond`` may wrap it for the worst case)."""
    return getattr(cond, "base", cond)


def _write_config(out, problem, cond, prefix, precision, dims, opts, linsys, qp_solver="osqp",
                  soften=False, role="simultaneous", soft_opts=None):
    P = prefix.upper()
    daqp = qp_solver == "daqp"
    riccati = qp_solver == "riccati"
    mg = len(_daqp_layout(cond)[1]) if daqp else 0
    nt, nth = dims.get("nt", 0), dims.get("nth", 0)
    nsoftc = dims["ns"] if daqp and soften else 0   # soft constraints: rows, slack bounds
    m_shared = daqp and _daqp_m_shared(cond)
    guard = f"{P}CONFIG_H"
    has = lambda b: 1 if b is not None else 0  # noqa: E731
    items = [
        include(f"{prefix}controller.h"), include(f"{prefix}model.h"), "",
        ("PREFIX", prefix),
        f"typedef {prefix}real real;",
        include("stdint.h", system=True),
        f"typedef {'int16_t' if _idx_max(cond) < 32767 else 'int32_t'} rtm_idx;   "
        "/* index tables (flash): 16 bits when every index fits */",
        ("USE_FLOAT", 1 if precision == 'float' else 0),
        ("NX", dims['nx']), ("NU", dims['nu']), ("NY", dims['ny']),
        ("NE", dims['Ne']), ("NC", dims['Nc']), ("NZ", dims['nz']),
        ("IW0", cond.iw0), ("IU0", cond.iu0),
        ("NWS", _plain(cond).nw), ("HAS_G", 0 if cond.G is None else 1),
        ("NB", cond.nb), ("BLOCKED", 1 if cond.blocked else 0),
        ("M", dims['m']), ("MBUF", max(dims['m'], 1)),
        ("NNZA", dims['nnz_A']), ("NNZA_BUF", max(dims['nnz_A'], 1)),
        ("AXBUF", 1 if daqp or riccati else max(dims['nnz_A'], 1)),   # A's values (OSQP)
        ("NNZP", dims['nnz_P']),
        ("UBUF", max(dims['Ne'] * dims['nu'], 1)),
        ("WBUF", max(dims['Ne'] * _plain(cond).nw, 1)),
        ("PHI", repr_float(cond.phi, 17)),
        ("ROLE", f"{ROLES.index(role)}   /* {role} */"),
        ("NCUBUF", max(dims['Nc'] * dims['nu'], 1)),
        ("INF", repr_float(INF, 17)),
        ("RHO0", repr_float(opts.get('rho', 0.1), 17)),
        ("LINSYS_DENSE", 1 if linsys == 'dense' else 0),
        ("PROF", 1 if riccati else max(_row_profile(cond)[4], 1)),
        ("UNCONSTRAINED_FIRST", 1 if opts.get('unconstrained_first', True) else 0),
        ("HAS_U", has(problem.u_bounds)), ("HAS_DU", has(problem.du_bounds)),
        ("HAS_RD", 0 if problem.Rd is None or not cond.Nc else 1),
        ("NP", problem.model.n_p),
        ("NXP", dims['nxp']), ("NTHETA", dims['n_theta']),
        ("ND", dims['n_d']),
        ("STAGE", f"{prefix}stage"),
        ("STAGE_SZ_ARG", f"{prefix}stage_SZ_ARG"), ("STAGE_SZ_RES", f"{prefix}stage_SZ_RES"),
        ("STAGE_SZ_IW", f"{prefix}stage_SZ_IW"), ("STAGE_SZ_W", f"{prefix}stage_SZ_W"),
        ("OUTPUT", f"{prefix}output"),
        ("OUTPUT_SZ_ARG", f"{prefix}output_SZ_ARG"),
        ("OUTPUT_SZ_RES", f"{prefix}output_SZ_RES"),
        ("OUTPUT_SZ_IW", f"{prefix}output_SZ_IW"), ("OUTPUT_SZ_W", f"{prefix}output_SZ_W"),
        *runtime_contract(prefix),
        ("REANCHOR_AFTER", REANCHOR_AFTER),
        ("SOFTEN", 1 if dims['ns'] else 0),
        ("NS", dims['ns']), ("NSBUF", max(dims['ns'], 1)),
        ("NSV", len(cond.vi) * (cond.Ne + 1) if dims['ns'] else 0),
        ("NSOFT", dims['nz'] + 2 * dims['ns']),
        ("MSOFT", dims['m'] + 2 * dims['ns']),
        ("NNZPS", max(dims['nnz_P_soft'], 1)),
        ("NNZAS", max(dims['nnz_A_soft'], 1)),
        ("QP_DAQP", 1 if daqp else 0),
        ("USES_OSQP", 1 if qp_solver == 'osqp' else 0),
        ("NNZP_BUF", 1 if daqp or riccati else dims['nz'] * (dims['nz'] + 1) // 2),
        ("NT", nt), ("NSOFTC", nsoftc),
        ("V0", cond.blocks['v'].start if 'v' in cond.blocks else 0),
        ("NTH", f"{nth}   /* outlier parts of the Huber QP (rtm_huber.c) */"),
        ("HUBER_RIDGE", repr_float(HUBER_RIDGE, 17)),
        ("HBUF", _hbuf(dims['nz'], nt + nth, nsoftc + nth, mg) if daqp
         else (1 if riccati else dims['nz'] ** 2)),
        ("DAQP_TAIL", _daqp_tail(dims['nz'], nt + nth, nsoftc + nth, mg) if daqp else 1),
        ("DAQP_REG", repr_float(DAQP_REGULARISATION, 17)),
        ("DAQP_SOFT_SETTINGS", _daqp_settings_init(soft_opts) if daqp and soft_opts else ZERO_INIT),
        ("DAQP_MG", mg), ("DAQP_MGBUF", max(mg, 1)),
        ("DAQP_M_SHARED", 1 if m_shared else 0),
        ("MSTORE", 1 if riccati else _mstore(cond, dims, mg, m_shared)),
        ("DAQP_EF_MIN", min(_DAQP_STATUS)), ("DAQP_EF_MAX", max(_DAQP_STATUS)),
        ("DAQP_SETTINGS", _daqp_settings_init(opts) if daqp else ZERO_INIT),
        *_riccati_config(cond, opts, soft_opts, riccati)]
    (out / f"{prefix}config.h").write_text(
        c_header(guard, "Generated by rtmhempc.codegen: dimensions and types of this controller.",
                 items))
    (out / "rtm_config.h").write_text("\n".join(
        ["/* Generated: the runtime includes this; it selects this controller's config. */",
         include(f"{prefix}config.h"), include(f"{prefix}modes.h"), ""]))


def _role_prototypes(p, role):
    """The entry points of an estimator tree (role "estimation") or an MPC tree ("control")."""
    if role == "estimation":
        return render("role_estimation.h.in", p=p)
    if role == "control":
        return render("role_control.h.in", p=p)
    return ""


def _write_public_header(out, prefix, precision, dims, scheme="simultaneous", role="simultaneous"):
    p, P = prefix, prefix.upper()
    ctype = "double" if precision == "double" else "float"
    what = {"simultaneous": "simultaneous MHE-MPC controller",
            "independent": "independent MHE + MPC controller (MHE QP, then MPC QP)",
            "estimator": "moving-horizon estimator", "mpc": "state-feedback MPC controller"}[scheme]
    contract_text = public_contract(prefix)
    text = render("controller.h.in", p=p, P=P, what=what, ctype=ctype, contract_text=contract_text,
                  role_prototypes=_role_prototypes(p, role),
                  **{f"dims_{k}": dims[k] for k in ("nx", "nxp", "n_theta", "n_d", "nu", "ny", "Ne", "Nc")})
    (out / f"{prefix}controller.h").write_text(text)


def _write_data(out, problem, cond, prefix, precision, sc=None, linsys="dense", qp_solver="osqp"):
    fr = _fmt(precision)
    fi = lambda v: str(int(v))  # noqa: E731
    nx, nu = cond.nx, cond.nu
    real = "real"
    parts = ["/* Generated by rtmhempc.codegen: constant data (flash) of this controller. */",
             include("rtm_internal.h"), ""]

    def arr(name, values, kind="r", const=True):
        cname = f"{prefix}d_{name}" if const else f"{prefix}{name}"
        ctype = {"r": real, "i": "int32_t", "x": "rtm_idx"}[kind]
        parts.append(_carray(ctype, cname, values, fr if kind == "r" else fi, const=const))

    def box(b, n):
        if b is None:
            return np.full(n, -INF), np.full(n, INF)
        return (np.where(np.isfinite(b.lower), b.lower, -INF),
                np.where(np.isfinite(b.upper), b.upper, INF))

    arr("LP", psd_sqrt(problem.P0_inv).ravel())
    # states whose x_ref is NaN are not weighted: their columns of LQc and LS are zero
    x_w = np.isfinite(problem.x_ref)
    for nm, M in (("LQe", cond.LQe), ("LRe", cond.LRe), ("LQc", cond.LQc * x_w[None, :]),
                  ("LRc", cond.LRc), ("LS", cond.LS * x_w[None, :])):
        arr(nm, np.asarray(M).ravel())
    Rd = np.zeros((nu, nu)) if problem.Rd is None else problem.Rd
    arr("Rd", Rd.ravel())
    if cond.G is not None:
        arr("G", cond.G.ravel())
    if cond.blocked:
        arr("u_block", cond.u_block, "i")
        arr("u_start", cond.u_start, "i")
    arr("LRd", psd_sqrt(Rd).ravel())
    arr("x_ref", problem.x_ref_point)
    arr("u_ref", problem.u_ref)
    arr("x_w", x_w.astype(int), "i")
    xlo, xup = box(problem.x_bounds, nx)
    arr("x_lo", xlo); arr("x_up", xup)
    parts.append("/* references of the control window: RAM, set at run time (rtm_reference.c) */")
    arr("ref_x", np.tile(problem.x_ref_point, cond.Nc + 1), const=False)
    arr("ref_u", np.tile(problem.u_ref, cond.Nc), const=False)
    aug = problem.augmentation
    if aug is not None and aug.n_d:
        parts.append("/* offset-free: the user's references (RAM) and the target maps */")
        arr("ref_xu", np.tile(problem.x_ref_point, cond.Nc + 1), const=False)
        arr("ref_uu", np.tile(problem.u_ref, cond.Nc), const=False)
        arr("Tx", aug.Tx.ravel())
        arr("Tu", aug.Tu.ravel())
    arr("box_lo", cond.box_lo)
    arr("box_hi", cond.box_hi)
    ulo, uup = box(problem.u_bounds, nu)
    dlo, dup = box(problem.du_bounds, nu)
    arr("u_lo", ulo); arr("u_up", uup); arr("du_lo", dlo); arr("du_up", dup)

    kinds, nodes, comps, cols, lo, up = [], [], [], [], [], []

    def rows(kind, node_range, idx, blo, bup, col_of=None):
        for n in node_range:
            for c, lv, uv in zip(idx, blo, bup):
                kinds.append(ROW_KINDS[kind]); nodes.append(n); comps.append(int(c))
                cols.append(col_of(n, c) if col_of else -1)
                lo.append(lv); up.append(uv)

    Ne, Nc = cond.Ne, cond.Nc
    rows("x_est", range(Ne + 1), cond.xi, cond.xlo, cond.xup)
    rows("x_ctl", range(1, Nc + 1), cond.xi, cond.xlo, cond.xup)
    rows("x_term", [Nc], cond.ti, cond.tlo, cond.tup)
    rows("v", range(Ne + 1), cond.vi, cond.vlo, cond.vup)
    rows("w", range(Ne), cond.wi, cond.wlo, cond.wup, lambda n, c: cond.iw0 + n * _plain(cond).nw + c)
    rows("u", range(cond.nb), cond.ui, cond.ulo, cond.uup, lambda n, c: cond.iu0 + n * nu + c)
    rows("du", range(cond.nb), cond.di, cond.dlo, cond.dup, lambda n, c: cond.iu0 + n * nu + c)
    pin = range(nx) if getattr(cond, "pin", False) else []     # the independent MPC's x_k
    rows("pin", [0], pin, np.zeros(nx), np.zeros(nx), lambda n, c: c)
    mb = len(kinds)                               # the base QP's rows; then the modes' rows
    for k, n, c, col, lv, uv in extra_rows(cond):
        kinds.append(k); nodes.append(n); comps.append(c); cols.append(col)
        lo.append(lv); up.append(uv)
    if len(kinds) != cond.m_rows:
        raise RuntimeError(f"row descriptors ({len(kinds)}) disagree with the condenser "
                           f"({cond.m_rows} rows)")
    # static rows must match the condenser's A_static
    s = cond.static_start
    for r in range(s, mb):
        ref = cond.A_static[r - s]
        nzc = np.flatnonzero(ref)
        if cols[r] not in nzc or not np.all(ref[nzc] == np.where(nzc == cols[r], 1.0, -1.0)):
            raise RuntimeError(f"static row {r} does not match the condenser")
    arr("row_kind", kinds, "i"); arr("row_node", nodes, "i"); arr("row_comp", comps, "i")
    arr("row_col", cols, "i"); arr("row_lo", lo); arr("row_up", up)
    riccati = qp_solver == "riccati"
    # the structured path reads the rows, not the dense pattern (nor the dual map)
    arr("A_p", np.zeros(cond.nz + 1) if riccati else cond.A_indptr, "i")
    arr("A_i", [0] if riccati else cond.A_rows, "x")
    if linsys == "dense":
        c0, c1, off, pos, _ = _row_profile(cond)
        arr("A_c0", c0, "i"); arr("A_c1", c1, "i"); arr("A_off", off, "i"); arr("A_pos", pos, "i")
    if qp_solver == "daqp":
        brow, grow, gidx, bpos = _daqp_layout(cond)
        arr("daqp_brow", brow, "x"); arr("daqp_grow", grow, "x"); arr("daqp_gidx", gidx, "x")
        arr("daqp_bpos", bpos, "i")
        lo_ef, hi_ef = min(_DAQP_STATUS), max(_DAQP_STATUS)
        arr("daqp_status", [QP_STATUS_CODES[_DAQP_STATUS.get(ef, "failed")]
                            for ef in range(lo_ef, hi_ef + 1)], "i")
    maps = [cond.dual_shift(t, t + 1) for t in range(Ne)] + [cond.dual_shift(Ne, Ne)]
    # no rows (the MHE of a problem with input bounds only): RTM_MBUF = 1 padding row per map
    if not riccati:
        arr("dual_map", np.concatenate(maps) if cond.m_rows else np.full(Ne + 1, -1), "x")
    if _huber_parts(problem, cond):
        arr("hub_rate", cond.phi * huber_rates(problem))   # the QP's L1 rate per output
        arr("hub_cost", huber_rates(problem))              # Psi_E's
    if sc is not None and qp_solver == "daqp":
        if sc.ns:
            w = np.zeros(cond.m_rows)             # L1 rate of each softened row (0: hard)
            w[sc.rows] = sc.rates[:sc.ns]
            arr("soft_w", w)
    elif sc is not None:
        arr("s_rate", sc.rates[:sc.ns])          # L1 rate of slack pair k (row k)
    parts += data_parts(problem, prefix, fr, _carray)
    (out / f"{prefix}data.c").write_text("\n".join(parts))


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
