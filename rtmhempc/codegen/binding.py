"""Host build of generated code and its ctypes binding.

``build_shared(gen)`` compiles every source of a :class:`GeneratedCode`
into its own object (so tests can inspect each with ``nm -u``) and links a
shared library; :class:`CController` loads it and offers the Python
controllers' API (``step``, ``x_hat``, ``plan``, ``last``, ``reset``,
``model``, ``problem``) so :func:`rtmhempc.closed_loop` runs it unchanged.
"""
from __future__ import annotations

import ctypes
import itertools
import os
import shutil
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ..contract import QP_STATUSES, STATUS_SOFTENED, STEP_STATUSES, fault_names
from ..controllers import StepInfo, check_measurement, check_parameters, _vector_arg
from ..online import RUNTIME_BOUNDS, RuntimeBounds, check_late
from ..reference import Reference

__all__ = ["compile_objects", "build_shared", "CController", "CEstimator", "CMPCController",
           "binding_class", "BuildError", "FAULT_BITS"]

_QP_STATUS = tuple(s.name for s in QP_STATUSES)
_STATUS = tuple(s.name for s in STEP_STATUSES)
#: fault bits of <prefix>last_faults() -> StepInfo.faults names (Python's, in its order)
FAULT_BITS = fault_names()


class BuildError(RuntimeError):
    """A compiler or linker call failed (message holds its output)."""


def run(cmd, cwd=None):
    """Run a command; raise BuildError with its output when it fails."""
    p = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True)
    if p.returncode != 0:
        raise BuildError(f"command failed ({p.returncode}): {' '.join(map(str, cmd))}\n"
                         f"{p.stdout}{p.stderr}")
    return p.stdout + p.stderr


def compile_objects(gen, build_dir, cc="gcc", arch=(), opt="-O2", extra=(), jobs=2,
                    with_osqp_library=True):
    """Compile the sources of ``gen`` to objects in ``build_dir``; returns their paths.

    Project C gets ``-std=c99 -Wall -Wextra -Werror``; vendored OSQP/CasADi
    their relaxed flags. Float builds add ``-fsingle-precision-constant``.
    """
    build_dir = Path(build_dir)
    (build_dir / "obj").mkdir(parents=True, exist_ok=True)
    srcs = gen.project_sources + gen.model_sources + gen.workspace_sources
    if with_osqp_library:
        srcs += gen.osqp_library_sources
    fl = ["-fsingle-precision-constant"] if gen.precision == "float" else []
    jobs_list = []
    for s in srcs:
        rel = Path(s).relative_to(gen.out_dir)
        obj = build_dir / "obj" / (str(rel.with_suffix("")).replace("/", "_") + ".o")
        inc = [f"-I{d}" for d in gen.include_dirs_for(s)]
        cmd = [cc, *arch, opt, *gen.flags_for(s), *fl, *extra, *inc, "-c", str(s), "-o", str(obj)]
        jobs_list.append((cmd, obj))
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as ex:
        list(ex.map(lambda c: run(c[0]), jobs_list))
    return [o for _, o in jobs_list]


def build_shared(gen, build_dir=None, cc="gcc", opt="-O2", jobs=2):
    """Compile ``gen`` and link ``lib<prefix>ctrl.so``; returns its path."""
    build_dir = Path(build_dir) if build_dir is not None else gen.out_dir / "build"
    objs = compile_objects(gen, build_dir, cc=cc, opt=opt, extra=["-fPIC"], jobs=jobs)
    lib = build_dir / f"lib{gen.prefix}ctrl.so"
    run([cc, "-shared", "-o", lib, *objs, "-lm"])
    return lib


_LOADS = itertools.count()


def load_private(lib_path):
    """Load a private copy of the shared library ``lib_path``: its own static instance.

    The generated C keeps the controller's state in static storage, and the dynamic loader
    hands out one instance per file: a library loaded twice by path is the same object (two
    controllers would share one state, and a library rebuilt at the same path would never be
    loaded again: the process would keep running the old one). Each call copies the file to
    a unique name beside it, loads the copy and removes it (the loaded mapping stays valid),
    so every controller runs the library as it is on disk now, with its own state.
    """
    lib_path = Path(lib_path)
    if not lib_path.is_file():
        raise FileNotFoundError(f"lib_path: no shared library at {lib_path}")
    copy = lib_path.with_name(f".{lib_path.stem}.{os.getpid()}.{next(_LOADS)}{lib_path.suffix}")
    shutil.copyfile(lib_path, copy)
    try:
        return ctypes.CDLL(str(copy))
    finally:
        copy.unlink()


class CController:
    """A generated controller loaded from its shared library.

    Same API as :class:`rtmhempc.SimultaneousController` (``step(y)``,
    ``x_hat``, ``plan``, ``last``, ``reset()``, ``model``, ``problem``).
    Every controller loads a private copy of the library (:func:`load_private`):
    two controllers of one tree have separate states, and a tree rebuilt in the
    same process runs its new library.
    ``last.solve_time`` is the time of the whole C step (the C code has no
    clock); ``last.step_time`` includes the ctypes call.

    Parameters
    ----------
    gen : GeneratedCode
    lib_path : str or Path
    x_prior, u_prev : array_like, optional
        Initial prior (default: the one of the representative QP) and u_{-1}.
    """

    def __init__(self, gen, lib_path, x_prior=None, u_prev=None):
        self.generated, self.lib_path = gen, Path(lib_path)
        self.problem, self.model = gen.problem, gen.problem.model
        self._lib = load_private(self.lib_path)   # its own instance, the file as it is now
        self._real = ctypes.c_double if gen.precision == "double" else ctypes.c_float
        self._dtype = np.float64 if gen.precision == "double" else np.float32
        p, L, R = gen.prefix, self._lib, ctypes.POINTER(self._real)
        self._f = {}
        sigs = {"init": (ctypes.c_int, [R, R]), "step": (ctypes.c_int, [R, R]),
                "step_applied": (ctypes.c_int, [R, R, R]), "last_violation": (self._real, []),
                "x_hat": (R, []),
                "plan": (R, []), "prior": (R, []), "u_last": (R, []),
                "last_iterations": (ctypes.c_int, []), "last_status": (ctypes.c_int, []),
                "last_qp_status": (ctypes.c_int, []), "last_faults": (ctypes.c_int, []),
                "last_costs": (None, [R]), "sample": (ctypes.c_int, []),
                "set_reference": (ctypes.c_int, [R, R]), "x_ref": (R, []), "u_ref": (R, []),
                "set_parameter": (ctypes.c_int, [R]), "set_parameter_preview": (ctypes.c_int, [R]),
                "status_message": (ctypes.c_char_p, [ctypes.c_int]),
                "arrival_weight": (None, [R]), "worst_case_w": (R, []),
                "theta_hat": (R, []), "d_hat": (R, []),
                "set_bounds": (ctypes.c_int, [R] * 6),
                "add_late_measurement": (ctypes.c_int, [ctypes.c_int, R])}
        sigs.update(self._role_sigs(R))
        if hasattr(L, p + "last_sqp_iterations"):      # one tree's step (not the independent top)
            sigs["last_sqp_iterations"] = (ctypes.c_int, [])
        for name, (res, args) in sigs.items():
            fn = getattr(L, p + name)
            fn.restype, fn.argtypes = res, args
            self._f[name] = fn
        m = self.model
        self._y = np.zeros(m.ny, self._dtype)
        self._u = np.zeros(m.nu, self._dtype)
        self._ua = np.zeros(m.nu, self._dtype)
        self._psi = np.zeros(2, self._dtype)
        self._x_w = np.isfinite(self.problem.x_ref)
        self.augmentation = aug = self.problem.augmentation
        self._n_phys = m.nx if aug is None else aug.nx
        if aug is not None and x_prior is not None:
            x_prior = aug.prior(x_prior)
        self.x_prior0 = _vector_arg("x_prior", gen.x_prior if x_prior is None else x_prior, m.nx)
        self.u_prev0 = np.zeros(m.nu) if u_prev is None else _vector_arg("u_prev", u_prev, m.nu)
        self.bounds = RuntimeBounds(self.problem, self._n_phys)
        self.reset()

    def _role_sigs(self, R):
        """Entry points of this kind of tree besides the common ones (none here)."""
        return {}

    def _ptr(self, a):
        return a.ctypes.data_as(ctypes.POINTER(self._real))

    def _read(self, name, n):
        ptr = self._f[name]()
        return np.ctypeslib.as_array(ptr, shape=(n,)).astype(float)

    def status_message(self, status):
        """The C status message table entry for ``status``."""
        return self._f["status_message"](int(status)).decode()

    def reset(self, x_prior=None, u_prev=None):
        """Start again from sample 0, with a new prior and ``u_{-1}`` (default: the initial ones)."""
        m = self.model
        if x_prior is not None and self.augmentation is not None:
            x_prior = self.augmentation.prior(x_prior)
        x_prior = self.x_prior0 if x_prior is None else _vector_arg("x_prior", x_prior, m.nx)
        if not np.all(np.isfinite(x_prior)):
            raise ValueError("x_prior must be finite")
        u_prev = self.u_prev0 if u_prev is None else _vector_arg("u_prev", u_prev, m.nu)
        if not np.all(np.isfinite(u_prev)):
            raise ValueError("u_prev must be finite")
        with np.errstate(over="ignore"):
            xp = np.asarray(x_prior, self._dtype).copy()
            up = np.asarray(u_prev, self._dtype).copy()
        if self._f["init"](self._ptr(xp), self._ptr(up)) != 0:
            raise ValueError(f"{self.generated.prefix}init refused x_prior={x_prior}, u_prev={u_prev}: "
                             f"non-finite in {self.generated.precision} or u_prev outside u_bounds")
        self.x_prior0, self.u_prev0 = np.array(x_prior, float), np.array(u_prev, float)
        self.last = None

    @property
    def x_hat(self):
        """Current estimate ``x_{k|k}`` (the physical states)."""
        return self._read("x_hat", self.model.nx)[:self._n_phys]

    @property
    def theta_hat(self):
        """Estimated parameters (``<prefix>theta_hat``); empty without them."""
        a = self.augmentation
        return np.zeros(0) if a is None else self._read("theta_hat", a.n_theta)

    @property
    def d_hat(self):
        """Offset-free disturbance estimate (``<prefix>d_hat``); empty without one."""
        a = self.augmentation
        return np.zeros(0) if a is None else self._read("d_hat", a.n_d)

    @property
    def worst_case_w(self):
        """Maximising future disturbances of the last step (Nc x nw), as the Python controllers."""
        nw = self.problem.core.nw
        return self._read("worst_case_w", self.problem.Nc * nw).reshape(-1, nw)

    @property
    def arrival_weight(self):
        """Arrival weight ``P^-1`` the next step uses (nx x nx); Python's ``window.P_inv``."""
        nx = self.model.nx
        out = np.zeros(nx * nx, self._dtype)
        self._f["arrival_weight"](self._ptr(out))
        return out.astype(float).reshape(nx, nx)

    @property
    def plan(self):
        """Planned inputs ``u_{k..k+Nc-1|k}`` (Nc x nu)."""
        nu = self.model.nu
        return self._read("plan", self.problem.Nc * nu).reshape(-1, nu)

    @property
    def x_ref(self):
        """Current state reference ``(Nc + 1, nx)`` (NaN on the states the code does not weight)."""
        nx = self.model.nx
        x = self._read("x_ref", (self.problem.Nc + 1) * nx).reshape(-1, nx)
        return np.where(self._x_w, x, np.nan)[:, :self._n_phys]

    @property
    def u_ref(self):
        """Current input reference ``(Nc, nu)``."""
        nu = self.model.nu
        return self._read("u_ref", self.problem.Nc * nu).reshape(-1, nu)

    def _in_precision(self, name, a):
        """``a`` in the code's precision (contiguous); ValueError naming ``name`` when a value
        overflows it (1e39 in float): checked before anything is applied."""
        with np.errstate(over="ignore"):
            r = np.ascontiguousarray(a, self._dtype)
        bad = np.isfinite(np.asarray(a, float)) & ~np.isfinite(r)
        if bad.any():
            raise ValueError(f"{name}: {np.asarray(a, float)[bad][0]:g} overflows the generated "
                             f"code's {self.generated.precision}; nothing was changed")
        return r

    def _reference_arrays(self, x_ref, u_ref):
        """Validate as the Python controllers: the full trajectories for
        ``<prefix>set_reference`` (None: kept)."""
        if x_ref is None and u_ref is None:
            return None, None
        a, Nc = self.augmentation, self.problem.Nc
        if a is not None and x_ref is not None:
            x_ref = a.pad_x_ref(x_ref, Nc + 1)
        x_now = self.x_ref if a is None else a.pad_x_ref(self.x_ref, Nc + 1)
        ref = Reference(self.problem, x_now, self.u_ref).updated(x_ref, u_ref)
        xr = None
        if x_ref is not None:
            w = ref.weighted
            if not np.array_equal(w, np.broadcast_to(self._x_w, w.shape)):
                raise ValueError("x_ref: the generated code weights the states whose x_ref was not "
                                 f"NaN at generation ({self._x_w.tolist()}); NaN elsewhere, or a "
                                 "value there, needs a regenerated controller")
            xr = self._in_precision("x_ref", ref.x_filled)
        ur = None if u_ref is None else self._in_precision("u_ref", ref.u)
        return xr, ur

    def _setters(self, x_ref, u_ref, p, p_preview):
        """Every check of a step's references and parameters, in the code's precision, before
        any is applied: the C calls of the accepted ones (a refused call changes nothing)."""
        xr, ur = self._reference_arrays(x_ref, u_ref)
        p, p_preview = check_parameters(self.problem, p, p_preview)
        pa = None if p is None else self._in_precision("p", p)
        pp = None if p_preview is None else self._in_precision("p_preview", p_preview)
        calls = []
        if xr is not None or ur is not None:
            calls.append(("set_reference", (None if xr is None else self._ptr(xr),
                                            None if ur is None else self._ptr(ur)), (xr, ur)))
        if pa is not None:
            calls.append(("set_parameter", (self._ptr(pa),), pa))
        if pp is not None:
            calls.append(("set_parameter_preview", (self._ptr(pp),), pp))
        return calls

    def _apply(self, calls):
        for name, args, _keep in calls:   # _keep: the arrays stay alive during the call
            st = self._f[name](*args)
            if st != 0:   # every refusal of the C is checked above: a bug if it happens
                raise RuntimeError(f"{self.generated.prefix}{name} refused validated data: "
                                   f"{self.status_message(st)}")

    def _set_bounds(self, changed):
        """``<prefix>set_bounds`` with boxes validated by :class:`rtmhempc.online.RuntimeBounds`."""
        if not changed:
            return
        sides = []
        for name in RUNTIME_BOUNDS:
            if name not in changed:
                sides += [None, None]
                continue
            b, n = changed[name], self.bounds.n[name]
            lo = np.full(n, -np.inf) if b is None else b.lower
            up = np.full(n, np.inf) if b is None else b.upper
            sides += [np.ascontiguousarray(lo, self._dtype), np.ascontiguousarray(up, self._dtype)]
        st = self._f["set_bounds"](*[None if a is None else self._ptr(a) for a in sides])
        if st != 0:
            raise ValueError(f"bounds refused by the generated code: {self.status_message(st)}")
        self.bounds.current = {**self.bounds.current, **changed}

    def _add_late(self, late):
        """``<prefix>add_late_measurement`` for each validated ``(d, y)``."""
        for d, y in late:
            a = np.ascontiguousarray(y, self._dtype)
            if self._f["add_late_measurement"](int(d), self._ptr(a)) != 0:
                raise ValueError(f"y_late[{d}] refused by the generated code")

    def _run(self, call, y, ua, late, changed):
        """Write ``y``, hand the late values and bounds to the C, run ``call`` (the step);
        ``(status, C time)``."""
        self._set_bounds(changed)
        self._add_late(late)
        self._y[:] = y
        t1 = time.perf_counter()
        st = call()
        return st, time.perf_counter() - t1

    def _record(self, k, t0, st, dt, u):
        """``last`` after a step (statuses, faults, costs read from the C)."""
        self._f["last_costs"](self._ptr(self._psi))
        qp = _QP_STATUS[self._f["last_qp_status"]()]
        bits = self._f["last_faults"]()
        faults = tuple(name for b, name in FAULT_BITS if bits & b)
        status = _STATUS[st]
        violation = float(self._f["last_violation"]()) if status == STATUS_SOFTENED.name else 0.0
        nqp = 2 if self.generated.scheme == "independent" else \
            self._f["last_sqp_iterations"]() if "last_sqp_iterations" in self._f else 1
        self.last = StepInfo(k, u.copy(), self.x_hat, status, qp, self._f["last_iterations"](), nqp,
                             dt, time.perf_counter() - t0, float(self._psi[0]),
                             float(self._psi[1]), faults, violation)

    def _applied(self, u_applied):
        """``u_applied`` validated and written to the C buffer (None kept)."""
        if u_applied is None:
            return None
        ua = _vector_arg("u_applied", u_applied, self.model.nu)
        if not np.all(np.isfinite(ua)):
            raise ValueError("u_applied must be finite")
        self._ua[:] = ua
        return ua

    def step(self, y, u_applied=None, *, x_ref=None, u_ref=None, p=None, p_preview=None,
             x_bounds=None, u_bounds=None, du_bounds=None, y_late=None):
        """Push ``y_k`` and return ``u_k`` (nu,); non-finite entries are missing.

        ``u_applied``, when given, is the input really applied at k-1 (the
        estimation window uses it), as in the Python controllers. ``x_ref``,
        ``u_ref``: new references (as :meth:`SimultaneousController.step`),
        through ``<prefix>set_reference``; NaN in ``x_ref`` only on the states
        whose generation-time ``x_ref`` was NaN. ``p``, ``p_preview``: known parameters
        (``set_parameter``, ``set_parameter_preview``), as the Python controllers.
        ``x_bounds``, ``u_bounds``, ``du_bounds`` (``<prefix>set_bounds``) and ``y_late``
        (``<prefix>add_late_measurement``) as :meth:`SimultaneousController.step`.
        """
        t0 = time.perf_counter()
        y, mask = check_measurement(y, self.model.ny)
        ua = self._applied(u_applied)
        calls = self._setters(x_ref, u_ref, p, p_preview)   # every check before the C changes
        k = self._f["sample"]()
        late = check_late(y_late, self.model.ny, self.problem.Ne, k)
        changed = self.bounds.updated(x=x_bounds, u=u_bounds, du=du_bounds)
        self._apply(calls)
        st, dt = self._run(lambda: self._f["step_applied"](
            self._ptr(self._y), None if ua is None else self._ptr(self._ua), self._ptr(self._u)),
            y, ua, late, changed)
        u = self._u.astype(float)
        self._record(k, t0, st, dt, u)
        return u


class CEstimator(CController):
    """A generated estimator (``generate()`` of a problem with ``Nc = 0``): the API of
    :class:`rtmhempc.Estimator` over ``<prefix>estimate``; ``step(y)`` returns ``x_hat``."""

    #: ``step`` returns the estimate (rtmhempc.sim.closed_loop)
    estimates_only = True

    def _role_sigs(self, R):
        return {"estimate": (ctypes.c_int, [R, R, R])}

    def step(self, y, u_applied=None, *, p=None, y_late=None, x_bounds=None):
        """Push ``y_k`` and return ``x_{k|k}``; see :meth:`rtmhempc.Estimator.step`."""
        t0 = time.perf_counter()
        y, _ = check_measurement(y, self.model.ny)
        ua = self._applied(u_applied)
        calls = self._setters(None, None, p, None)
        k = self._f["sample"]()
        late = check_late(y_late, self.model.ny, self.problem.Ne, k)
        changed = self.bounds.updated(x=x_bounds)
        self._apply(calls)
        xh = np.zeros(self.model.nx, self._dtype)
        st, dt = self._run(lambda: self._f["estimate"](
            self._ptr(self._y), None if ua is None else self._ptr(self._ua), self._ptr(xh)),
            y, ua, late, changed)
        self._record(k, t0, st, dt, self._read("u_last", self.model.nu))
        return self.x_hat


class CMPCController(CController):
    """A generated state-feedback MPC (``generate(..., scheme="mpc")``): the API of
    :class:`rtmhempc.MPCController` over ``<prefix>step_state``."""

    def _role_sigs(self, R):
        return {"step_state": (ctypes.c_int, [R, R])}

    def step(self, x, *, x_ref=None, u_ref=None, p=None, p_preview=None, x_bounds=None,
             u_bounds=None, du_bounds=None):
        """Return ``u_k`` for the measured state ``x_k``; see :meth:`rtmhempc.MPCController.step`."""
        t0 = time.perf_counter()
        x = _vector_arg("x", x, self.model.nx)
        if not np.all(np.isfinite(x)):
            raise ValueError("x must be finite (a state-feedback controller needs the whole state)")
        calls = self._setters(x_ref, u_ref, p, p_preview)   # every check before the C changes
        changed = self.bounds.updated(x=x_bounds, u=u_bounds, du=du_bounds)
        xs = self._in_precision("x", x)
        self._apply(calls)
        k = self._f["sample"]()
        st, dt = self._run(lambda: self._f["step_state"](self._ptr(xs), self._ptr(self._u)),
                           np.zeros(self.model.ny), None, [], changed)
        u = self._u.astype(float)
        self._record(k, t0, st, dt, u)
        return u


def binding_class(scheme):
    """The binding of a generated tree of ``generate(..., scheme=scheme)``."""
    return {"estimator": CEstimator, "mpc": CMPCController}.get(scheme, CController)
