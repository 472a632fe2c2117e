"""Generate a self-contained C99 controller for a Problem (docs/codegen.md).

``generate(problem, out_dir)`` writes a C tree that performs the whole
:class:`~rtmhempc.SimultaneousController` step (``sqp_iterations=1``, and more on the
structured path; every arrival and disturbance mode, see :mod:`rtmhempc.codegen.modes`):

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
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from .backend_daqp import _daqp_layout, _soft_daqp, daqp_codegen_settings
from .backend_osqp import (_representative_qp, _use_dense_linsys, _write_osqp, _write_soft_osqp,
                           codegen_defaults)
from .backend_riccati import RICCATI_FLOAT, riccati_codegen_settings   # noqa: F401 (rm.codegen.*)
from .buildfiles import _CORE_RUNTIME_SRC, _write_build_files, _write_independent_build_files
from .cdata import _huber_parts, _write_config, _write_data, _write_model, _write_public_header
from .contract_c import c_header, include
from .ctext import _carray, _fmt, repr_float   # noqa: F401 (target.py, the data's literals)
from .modes import RUNTIME_FILES as MODE_FILES, check_modes, condenser, has_w_box, write_modes_header
from .options import (CASADI_CFLAGS, DAQP_CFLAGS, LINSYS, M4_ARCH, M4_COMMON,  # noqa: F401
                      OSQP_CFLAGS, PROJECT_CFLAGS, QP_SOLVERS, RUNTIME_DIR, RUNTIME_FILES, SCHEMES,
                      SOFTEN_DEFAULT, TreeOptions)
from .size import MemoryBudgetWarning, check_budget, report_sizes
from .templates import CODEGEN_DIR
from ..controllers import check_output_disturbance
from ..problem import Problem
from ..step import with_unconstrained_first
from ..qp import _pop_unconstrained_first

__all__ = ["generate", "GeneratedCode", "IndependentCode", "SCHEMES", "MemoryBudgetWarning", "CODEGEN_DIR", "RUNTIME_DIR",
           "codegen_defaults", "daqp_codegen_settings", "PROJECT_CFLAGS", "OSQP_CFLAGS",
           "DAQP_CFLAGS", "CASADI_CFLAGS", "SOFTEN_DEFAULT", "QP_SOLVERS"]


def default_qp_solver(problem):
    """``generate(qp_solver=None)``: :func:`rtmhempc.stages.default_solver` for generated code,
    but OSQP for the worst case with a W box."""
    from ..stages import default_solver

    return "osqp" if has_w_box(problem) else default_solver(problem, generated=True)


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
    #: the sub-controllers' trees (:class:`IndependentCode`; none for one controller)
    parts = ()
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
    if isinstance(sqp_iterations, bool) or not isinstance(sqp_iterations, (int, np.integer)) \
            or sqp_iterations < 1:
        raise ValueError(f"sqp_iterations must be an integer >= 1, got {sqp_iterations!r}")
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
             verbose=True, qp_solver=None, daqp_source=None, scheme="simultaneous",
             unconstrained_first=None, sqp_tol=0.0):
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
        Settings of the QP back end (e.g. tighter eps), over its defaults.
    x_prior : array_like (nx,), optional
        Prior for the representative first QP (default zeros).
    sqp_iterations : int
        QPs per step at most (``SimultaneousController(sqp_iterations=...)``): 1, one QP at the
        shifted nominal (the default); more re-linearise at each QP's solution (the same SQP
        loop as Python), for ``qp_solver="riccati"`` and ``scheme="simultaneous"`` only.
    sqp_tol : float
        The SQP loop stops when a QP's solution moves the nominal by at most this (max norm),
        as ``SimultaneousController(sqp_tol=...)``.
    disturbance, arrival : str, optional
        Default: the problem's; when given they must equal it
        (:func:`rtmhempc.codegen.modes.check_modes`). ``"worst_case"`` with a W
        box generates the dualised QP with ``linsys="qdldl"`` and without the
        softened QP (``soften=True`` is refused).
    soften : bool, optional
        Also generate the softened QP (:mod:`rtmhempc.soft`): when the hard QP is infeasible
        or fails the C solves it like ``SimultaneousController`` (status ``SOFTENED``).
        ``False`` saves its flash/RAM; such steps then fall back. Default:
        ``SOFTEN_DEFAULT[target]`` (on for every target).
    target : {"host", "cortex-m4"}
        Only selects the default above.
    soft_solver_options : dict, optional
        Settings of the softened workspace over ``solver_options`` +
        ``soft.SOFT_OSQP`` (what ``SimultaneousController`` uses); e.g. a lower
        ``max_iter`` to bound a softened step's time (then it differs from Python).
    qp_solver : {"daqp", "osqp", "riccati"}, optional
        Solver of the hard QP (default None: the measured rule of
        :func:`rtmhempc.stages.default_solver` for generated code, the structured path for
        ``nx >= 8`` or ``Ne + Nc >= 60``, or (``solver_options`` not given) when the dense
        tree's static RAM estimate exceeds ``ram`` (default: ``size.TARGET_RAM[target]``,
        96 KiB for ``"cortex-m4"``, no limit on the host) and the structured tree's does not,
        else ``"daqp"``; ``"osqp"`` for the
        worst case with a W box, whose dualised QP is generated for OSQP only). ``"riccati"``: the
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
        :func:`codegen_defaults`; see ``linsys``). The softened QP (``soften``) is solved
        by the same back end: with DAQP in the hard QP's workspace (soft constraints,
        :class:`rtmhempc.soft.DAQPSoftCondenser`), with OSQP in a second workspace
        ``<prefix>sqp_``, on the structured path by the interior point's soft sides.
    daqp_source : str or Path, optional
        A local DAQP sdist or ``csrc`` folder (default ``$RTMHEMPC_DAQP_SOURCE``,
        else the pinned sdist downloaded once into ``~/.cache/rtmhempc``).
    linsys : {"dense", "qdldl"}
        Linear-system solver of the hard QP's OSQP workspace (``qp_solver="osqp"``). ``"dense"``
        (default): the KKT system reduced to the nz x nz matrix P + sigma I + A' diag(rho) A and
        a dense Cholesky (``runtime/rtm_linsys.c``; the sparse LDL' of the (nz + m) KKT matrix
        cost ~2.5 times as many instructions, van der Pol Ne = Nc = 10). ``"qdldl"``: OSQP's
        own sparse LDL'. Same iterates up to round-off; the softened QP keeps QDLDL.
    flash, ram : int, optional
        Budgets in bytes: a :class:`MemoryBudgetWarning` when the estimate of
        the generated arrays (``.text + .rodata + .data`` / ``.data + .bss``,
        :func:`rtmhempc.codegen.size.estimate`) exceeds them, before anything is compiled.
    verbose : bool
        Print the sizes (nz, m, estimated static bytes by section).
    unconstrained_first : bool, optional
        As :class:`~rtmhempc.SimultaneousController`'s (default None: on).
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
    scheme = _check_scheme(problem, scheme)
    check_budget("flash", flash), check_budget("ram", ram)
    if linsys not in LINSYS:
        raise ValueError(f"linsys must be one of {LINSYS}, got {linsys!r}")
    auto = qp_solver is None and solver_options is None
    qp_solver = _check_qp_solver(problem, qp_solver)
    if target not in SOFTEN_DEFAULT:
        raise ValueError(f"target must be one of {sorted(SOFTEN_DEFAULT)}, got {target!r}")
    solver_options = with_unconstrained_first(solver_options, unconstrained_first)
    _check_sqp(sqp_iterations, sqp_tol, qp_solver, scheme)
    o = TreeOptions(precision, prefix, solver_options, x_prior, soften, target, soft_solver_options,
                    linsys, qp_solver, daqp_source, (int(sqp_iterations), float(sqp_tol)))
    gen = _write_scheme(problem, Path(out_dir), o, scheme)
    if auto and qp_solver == "daqp" and _structured_fits_better(problem, gen, target, ram):
        # the structured tree where it fits the RAM the dense one exceeds; where neither fits,
        # the dense default and its budget warning
        structured = replace(o, qp_solver="riccati")
        with tempfile.TemporaryDirectory(prefix="rtm_ram_rule_") as trial:
            fits = _ram_fits(_write_scheme(problem, Path(trial), structured, scheme), target, ram)
        if fits:
            gen = _write_scheme(problem, Path(out_dir), structured, scheme)
    gen.scheme, gen.target, gen.sqp = scheme, target, o.sqp
    gen.sizes = report_sizes(gen, target, flash, ram, verbose)
    return gen


def _write_scheme(problem, out, o, scheme):
    """The tree of ``scheme`` with the options ``o`` (:class:`TreeOptions`)."""
    if scheme == "independent":
        return _write_independent(problem, out, o)
    # "estimator" / "mpc": the independent scheme's MHE / MPC, public
    part, role = _PARTS.get(scheme, (lambda p: p, "simultaneous"))
    return _write_tree(part(problem), out, o, role=role)


def _ram_limit(target, ram):
    """The RAM the default's rule sizes for: ``ram``, else ``size.TARGET_RAM[target]``."""
    from .size import TARGET_RAM

    return TARGET_RAM.get(target) if ram is None else ram


def _ram_fits(gen, target, ram):
    """Whether ``gen``'s static RAM estimate is within :func:`_ram_limit`."""
    from .size import estimate

    limit = _ram_limit(target, ram)
    return limit is None or estimate(gen, target).ram_bytes <= limit


def _structured_fits_better(problem, gen, target, ram):
    """The default's RAM rule (:func:`rtmhempc.stages.default_solver`): the dense tree ``gen``'s
    static RAM estimate exceeds ``ram`` (default ``size.TARGET_RAM[target]``, the part the
    target's defaults are sized for) and the structured path takes ``problem``."""
    from ..stages import default_solver
    from .size import estimate

    limit = _ram_limit(target, ram)
    if limit is None:
        return False
    try:
        dense = estimate(gen, target).ram_bytes
    except RuntimeError:            # no preprocessor: nothing to measure, the rule is moot
        return False
    return default_solver(problem, generated=True, dense_ram=dense, ram=limit) == "riccati"


def _check_sqp(sqp_iterations, sqp_tol, qp_solver, scheme):
    """``ValueError`` naming the argument: the SQP loop is generated for the structured
    simultaneous step only (the dense step's shortcut, dual warm starts and worst case are
    one QP's)."""
    if isinstance(sqp_tol, (bool, np.bool_)) or not isinstance(sqp_tol, (int, float, np.integer,
                                                                        np.floating)) \
            or not np.isfinite(sqp_tol) or sqp_tol < 0:
        raise ValueError(f"sqp_tol must be a finite number >= 0, got {sqp_tol!r}")
    if sqp_iterations > 1 and (qp_solver != "riccati" or scheme != "simultaneous"):
        raise ValueError(f"sqp_iterations={sqp_iterations!r}: generated code re-linearises "
                         "(sqp_iterations > 1) with qp_solver='riccati' and "
                         f"scheme='simultaneous' only, got qp_solver={qp_solver!r}, "
                         f"scheme={scheme!r}")


def _check_scheme(problem, scheme):
    """``generate``'s scheme, checked against the problem (``Nc = 0``: the estimator)."""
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
    return scheme


def _check_qp_solver(problem, qp_solver):
    """``generate``'s QP solver of the hard QP (None: the default rule), checked against what
    each back end generates."""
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
    return qp_solver


def _write_tree(problem, out, o, role="simultaneous"):
    """One controller's tree in ``out`` (``o``: ``generate``'s :class:`TreeOptions`, checked);
    ``role`` as :class:`rtmhempc.condense.Condenser`: the independent scheme's sub-controllers."""
    precision, prefix, solver_options, x_prior, soften, target = (
        o.precision, o.prefix, o.solver_options, o.x_prior, o.soften, o.target)
    soft_solver_options, linsys, qp_solver, daqp_source = (
        o.soft_solver_options, o.linsys, o.qp_solver, o.daqp_source)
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
        opts.update(cond.osqp_defaults)     # as qp.OSQPBackend: a QP family's needs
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
                  role, sopts, o.sqp)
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


#: the problem and role of the public estimator and MPC trees
_PARTS = {"estimator": (_estimation_part, "estimation"), "mpc": (_control_part, "control")}


def _write_independent(problem, out, o):
    """The tree of ``scheme="independent"``: the MHE and MPC sub-controllers (``mhe/``,
    ``mpc/``: each a whole tree of :func:`_write_tree`, role ``"estimation"`` / ``"control"``)
    and, at the top, the public header, ``rtm_config.h`` (for the wrapper and for programs
    around the controller), ``runtime/rtm_independent.c`` and the build files."""
    precision, prefix, qp_solver, target = o.precision, o.prefix, o.qp_solver, o.target
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("osqp", "daqp", "runtime"):          # a simultaneous tree generated here before
        if (out / stale).is_dir():
            shutil.rmtree(out / stale)
    for stale in (f"{prefix}data.c", f"{prefix}model.c", f"{prefix}model.h", f"{prefix}config.h",
                  f"{prefix}modes.h"):
        if (out / stale).exists():
            (out / stale).unlink()
    ctl, est = _control_part(problem), _estimation_part(problem)
    parts = (_write_tree(est, out / "mhe", replace(o, prefix=f"{prefix}mhe_"), role="estimation"),
             _write_tree(ctl, out / "mpc", replace(o, prefix=f"{prefix}mpc_"), role="control"))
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


