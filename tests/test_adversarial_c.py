"""Adversarial inputs on the generated C (issue 12, items 1-5), each found by trying to break it.

Every test here failed on the code before the fix (see the docstrings); the C is driven
through the ctypes binding or, where the binding would refuse first, through the raw
entry points.
"""
import ctypes
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.codegen import CODEGEN_DIR
from rtmhempc.codegen.binding import CController, build_shared, compile_objects

HARNESS = CODEGEN_DIR / "fuzz" / "fuzz_step.c"   # shipped with the package (also when installed)
INT_MAX = 2**31 - 1


def input_bounded_problem():
    """3 states, 2 inputs, 2 outputs, only U bounds: no softenable row (NS = 0)."""
    def f(x, u):
        return ca.vertcat(-x[0] + u[0], -2 * x[1] + u[1], -x[2] + x[0] * u[1])

    def h(x):
        return ca.vertcat(x[0], x[1] + x[2])

    m = rm.Model(f, h, 3, 2, 2, 0.1)
    return rm.Problem(m, Ne=3, Nc=4, phi=0.5, P0=1.0, Qe=1.0, Re=1.0, Qc=1.0, Rc=1.0, S=1.0,
                      u_bounds=([-1, -1], [1, 1]))


@pytest.fixture(scope="module")
def vbox(tmp_path_factory):
    """vdp with a V box (softened QP on), small horizons; the library and a copy of it (a second,
    independent static instance)."""
    p = rm.examples.van_der_pol_problem(Ne=4, Nc=5, v_bounds=(-0.5, 0.5))
    out = tmp_path_factory.mktemp("adv_c")
    gen = rm.codegen.generate(p, out / "gen", prefix="adv_")
    lib = build_shared(gen)
    twin = out / "twin.so"
    shutil.copy(lib, twin)
    return p, gen, lib, twin, out


def test_input_bounds_only_compiles_and_matches_python(tmp_path):
    """Item 1: NS = 0 made soft_build's `q[NZ+k] = q[NZ+NS+k] = ...` one element twice
    (-Werror=sequence-point): the build failed."""
    p = input_bounded_problem()
    gen = rm.codegen.generate(p, tmp_path / "gen", prefix="ib_")
    assert gen.soften and gen.dims["ns"] == 0
    c = gen.build()
    py = rm.SimultaneousController(p, np.zeros(3), solver=gen.qp_solver,
                                   solver_options=gen.solver_options)
    c.reset(np.zeros(3))
    x = np.array([0.5, -0.3, 0.2])
    for k in range(15):
        y = np.asarray(p.model.h(x), float).reshape(-1)
        up, uc = py.step(y), c.step(y)
        assert c.last.status == "ok"
        np.testing.assert_allclose(uc, up, atol=1e-6)
        x = np.asarray(p.model.F(x, up), float).reshape(-1)


def test_init_refuses_bad_arguments(vbox):
    """Item 3: init(x_prior, u_prev) with a NaN u_prev gave u = NaN on the next step; every entry
    point refuses non-finite values and NULL with BAD_ARGUMENT, state unchanged."""
    p, gen, lib, twin, out = vbox
    c = CController(gen, lib)
    for k in range(3):
        c.step([0.2])
    L, pre = c._lib, gen.prefix
    R = ctypes.POINTER(ctypes.c_double)
    init, step = getattr(L, pre + "init"), getattr(L, pre + "step_applied")
    init.restype, init.argtypes = ctypes.c_int, [R, R]
    step.restype, step.argtypes = ctypes.c_int, [R, R, R]
    arr = lambda *v: (ctypes.c_double * len(v))(*v)  # noqa: E731
    before = (c._f["sample"](), c.x_hat.tobytes(), c.plan.tobytes(),
              c._read("u_last", 1).tobytes(), c._read("prior", 2).tobytes())
    BAD = 2
    for xp, up in (([0.0, 0.0], [np.nan]), ([0.0, 0.0], [np.inf]), ([np.nan, 0.0], [0.0]),
                   ([0.0, -np.inf], None), ([0.0, 0.0], [9.0])):   # 9 is outside U = [-5, 5]
        rc = init(ctypes.cast(arr(*xp), R), None if up is None else ctypes.cast(arr(*up), R))
        assert rc == BAD, (xp, up)
        assert (c._f["sample"](), c.x_hat.tobytes(), c.plan.tobytes(),
                c._read("u_last", 1).tobytes(), c._read("prior", 2).tobytes()) == before
    u = arr(0.0)
    assert step(None, None, ctypes.cast(u, R)) == BAD
    assert step(ctypes.cast(arr(0.1), R), None, None) == BAD
    assert step(ctypes.cast(arr(0.1), R), ctypes.cast(arr(np.nan), R), ctypes.cast(u, R)) == BAD
    assert c._f["sample"]() == before[0]
    # the binding reports a refused init as a ValueError, nothing changed
    with pytest.raises(ValueError, match="u_prev"):
        c.reset([0.0, 0.0], [9.0])
    assert c._f["sample"]() == before[0]
    # a valid init still works and the next step's u is finite
    assert init(ctypes.cast(arr(0.0, 0.0), R), ctypes.cast(arr(1.0), R)) == 0
    assert step(ctypes.cast(arr(0.1), R), None, ctypes.cast(u, R)) in (0, 3)
    assert np.isfinite(u[0])


def _run(c, p, n, faults):
    x = np.array([1.5, -1.0])
    out = []
    for k in range(n):
        y = np.asarray(p.model.h(x), float).reshape(-1)
        if faults and k % 7 == 3:
            y = y + 50.0                       # outlier outside V: softened
        if faults and k % 11 == 5:
            y = np.full(1, 1e300)              # overflowed linearisation: fallback
        if faults and k % 13 == 8:
            y = np.full(1, np.nan)
        u = c.step(y)
        out.append(np.r_[u, c.x_hat, c.plan.ravel(), c.last.iterations, c.last.violation,
                         c.last.cost_estimation])
        x = np.asarray(p.model.F(x, u), float).reshape(-1)
    return np.array(out)


def test_bitwise_reproducible_after_init(vbox):
    """Item 4: after init() a run differed from a fresh instance's by 4e-11 (1e-7 with faults):
    OSQP rescaled its data with the previous steps' scaling."""
    p, gen, lib, twin, out = vbox
    a = CController(gen, lib)
    _run(a, p, 40, True)
    a.reset([0.0, 0.0], [0.0])
    ra = _run(a, p, 60, True)
    fresh = CController(gen, twin)             # a second copy of the library: a fresh instance
    rb = _run(fresh, p, 60, True)
    assert ra.tobytes() == rb.tobytes(), np.max(np.abs(ra - rb))
    a.reset([0.0, 0.0], [0.0])
    rc = _run(a, p, 60, False)
    fresh.reset([0.0, 0.0], [0.0])
    rd = _run(fresh, p, 60, False)
    assert rc.tobytes() == rd.tobytes(), np.max(np.abs(rc - rd))


def test_fault_names_match_python(vbox):
    """Item 5: y = 1e300 with a V box: Python `qp_nonfinite`, C `qp_failed` (C clamped a lower
    bound above INF into an equality row at INF and handed it to OSQP)."""
    p, gen, lib, twin, out = vbox
    c = CController(gen, lib)
    py = rm.SimultaneousController(p, [0.0, 0.0], solver=gen.qp_solver,
                                   solver_options=gen.solver_options)   # the C's solver
    names, status = set(), []
    for k in range(10):
        y = [1e300] if k in (0, 3) else [0.1]
        up, uc = py.step(y), c.step(y)
        names.update(c.last.faults)
        status.append(c.last.status)
        assert (c.last.status, c.last.qp_status, c.last.faults) == \
            (py.last.status, py.last.qp_status, py.last.faults), k
        np.testing.assert_allclose(uc, up, atol=1e-12, rtol=0)   # measured 9.9e-15
    # from the second fallback in a row the estimator re-anchors (REANCHOR_AFTER), in C as in
    # Python
    assert names == {"qp_nonfinite", "reanchored"}, names
    # the outliers stay in the window (Ne = 4) up to k = 7: fallbacks, then solved again
    assert status == ["fallback"] * 8 + ["ok"] * 2, status


def _long_run_exe(gen, out, extra):
    gcc = shutil.which("gcc")
    assert gcc, "gcc is required"
    objs = [str(o) for o in compile_objects(gen, out, cc=gcc, opt="-O2",
                                            extra=["-g", *extra])]
    exe = out / "long_run"
    inc = [f"-I{d}" for d in gen.include_dirs]
    subprocess.run([gcc, "-g", "-O2", "-std=c99", "-DFUZZ_LONG_RUN", "-DULO=-5.0", "-DUHI=5.0",
                    "-DDULO=-2.0", "-DDUHI=2.0", *inc, str(HARNESS), *objs, "-lm", "-o", str(exe)],
                   check=True)
    return exe


@pytest.fixture(scope="module")
def near_limit(tmp_path_factory):
    """vdp (Ne = 2, Nc = 3, no softened QP) built with the counter jumped near INT_MAX."""
    p = rm.examples.van_der_pol_problem(Ne=2, Nc=3)
    out = tmp_path_factory.mktemp("adv_k")
    gen = rm.codegen.generate(p, out / "gen", prefix="fz_", soften=False)
    jump = INT_MAX - 20_000
    return _long_run_exe(gen, out / "b", [f"-DRTM_TEST_K_JUMP={jump}"]), jump


def test_counter_saturates_million_steps(near_limit):
    """Item 2: the int sample index wrapped after 2^31 steps (ne < 0, then a segfault). 10^6 steps
    with the counter jumped to INT_MAX - 2e4 once the window is full: it saturates."""
    exe, jump = near_limit
    n = 1_000_000
    r = subprocess.run([str(exe), str(n)], capture_output=True, text=True, timeout=600)
    print(r.stdout, r.stderr[-2000:])
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    steps_at_max = n - (INT_MAX - jump) - 3     # 3 steps to fill the window, then the jump
    assert f"last sample {INT_MAX}," in r.stdout
    assert f"steps at INT_MAX {steps_at_max}," in r.stdout


def test_counter_saturates_valgrind(near_limit):
    """Item 2 under valgrind memcheck: 2.2e4 steps across the limit, no error."""
    exe, jump = near_limit
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.fail("valgrind is required (apt-get install valgrind)")
    n = (INT_MAX - jump) + 2000
    r = subprocess.run([valgrind, "--error-exitcode=1", "--leak-check=full", str(exe), str(n)],
                       capture_output=True, text=True, timeout=900)
    print(r.stdout, r.stderr[-600:])
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    assert "ERROR SUMMARY: 0 errors" in r.stderr
    assert f"last sample {INT_MAX}," in r.stdout
