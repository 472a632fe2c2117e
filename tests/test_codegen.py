"""Generated C controller vs the Python SimultaneousController (issue #4).

Golden tests: the Python controller is the reference, the generated C must
reproduce it, for both QP solvers (qp_solver="daqp", the default, against
SimultaneousController(solver="daqp"); "osqp" against solver="osqp", both with
eps_abs = eps_rel = 1e-9 and the same max_iter). Tolerances, each a small multiple of the
measured difference (written next to it): double C inputs equal Python's to 1e-11 (DAQP) /
1e-10 (OSQP) over 200 closed-loop steps; float C inputs within 5e-4 (DAQP) / 1e-2 (OSQP) of
the double Python path. The Cortex-M4F tests
FAIL (never skip) when the arm toolchain or QEMU is missing.
"""
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.codegen import target as ct
from rtmhempc.codegen.binding import compile_objects, run

TIGHT = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=4000)
#: double C vs Python, u over 200 steps: measured max 2.6e-13 (DAQP, vdp), 2.2e-12 (OSQP at eps
#: 1e-9, vdp: the same iterations, round-off carried through them); the estimate 7.3e-17. A
#: double build with 7-digit constants differs by 4.2e-7 in u and 1.7e-9 in x_hat.
TOL_DOUBLE = {"daqp": 1e-11, "osqp": 1e-10}
TOL_X_HAT = 1e-14
ALLOCATORS = {"malloc", "calloc", "realloc", "free", "_malloc_r", "_free_r", "_calloc_r",
              "_realloc_r", "aligned_alloc", "posix_memalign"}


def three_state_problem(Ne=6, Nc=8):
    """A small nonlinear nx=3, nu=2, ny=2 model with state and input bounds."""
    def f(x, u):
        return [x[1] + 0.1 * ca.sin(x[0]) + u[0],
                -0.5 * x[0] - 0.2 * x[1] ** 3 + x[2],
                -0.3 * x[2] + 0.5 * u[1] + 0.1 * x[0] * x[1]]

    m = rm.Model(f, lambda x: [x[0], x[2] + 0.1 * x[1] ** 2], 3, 2, 2, Ts=0.1, name="tri")
    return rm.Problem(m, Ne, Nc, 0.7, P0=10.0, Qe=20.0, Re=100.0, Qc=[10.0, 5.0, 1.0],
                      Rc=[0.1, 0.2], S=10.0, x_bounds=([-2.0, -1.5, -np.inf], [2.0, 1.5, np.inf]),
                      u_bounds=(-1.0, 1.0), du_bounds=(-0.5, 0.5))


def _closed_loop_pair(problem, gen_ctrl, x0, x_prior, steps, opts, noise=0.0, nan_at=()):
    """Run Python and C side by side on the Python trajectory; returns (U_py, U_c, infos).
    Python uses the generated code's QP solver and ``opts``."""
    py = rm.SimultaneousController(problem, x_prior, solver=gen_ctrl.generated.qp_solver,
                                   solver_options=opts)
    gen_ctrl.reset(x_prior, np.zeros(problem.model.nu))
    m = problem.model
    rng = np.random.default_rng(0)
    x = np.asarray(x0, float)
    Up, Uc, info = [], [], []
    for k in range(steps):
        y = np.asarray(m.h(x), float).reshape(-1) + noise * rng.standard_normal(m.ny)
        if k in nan_at:
            y[0] = np.nan
        up, uc = py.step(y), gen_ctrl.step(y)
        Up.append(up); Uc.append(uc); info.append((py.last, gen_ctrl.last))
        x = np.asarray(m.F(x, up), float).reshape(-1)
    return np.array(Up), np.array(Uc), info


def _opts(qp_solver):
    """solver_options of a golden test: tight OSQP, DAQP's defaults (qp.DAQP_DEFAULTS)."""
    return dict(TIGHT) if qp_solver == "osqp" else None


@pytest.fixture(scope="module", params=["daqp", "osqp"])
def vdp_double(tmp_path_factory, request):
    d = tmp_path_factory.mktemp(f"vdp_double_{request.param}")
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    g = rm.codegen.generate(p, d / "gen", precision="double", prefix="vdp_",
                            solver_options=_opts(request.param), qp_solver=request.param)
    return p, g, g.build()


@pytest.fixture(scope="module", params=["daqp", "osqp"])
def tri_double(tmp_path_factory, request):
    d = tmp_path_factory.mktemp(f"tri_double_{request.param}")
    p = three_state_problem()
    g = rm.codegen.generate(p, d / "gen", precision="double", prefix="tri_",
                            solver_options=_opts(request.param), qp_solver=request.param)
    return p, g, g.build()


@pytest.fixture(scope="module", params=["daqp", "osqp"])
def vdp_float(tmp_path_factory, request):
    d = tmp_path_factory.mktemp(f"vdp_float_{request.param}")
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    g = rm.codegen.generate(p, d / "gen", precision="float", prefix="vdpf_",
                            qp_solver=request.param)
    return p, g, g.build()


def test_double_vdp_matches_python_1e6(vdp_double):
    p, g, c = vdp_double
    Up, Uc, info = _closed_loop_pair(p, c, [1.5, -1.0], [0.0, 0.0], 200, g.solver_options,
                                     noise=0.01, nan_at=(30,))
    assert np.max(np.abs(Up - Uc)) <= TOL_DOUBLE[g.qp_solver]
    assert np.max(np.abs(info[-1][0].x_hat - info[-1][1].x_hat)) <= TOL_X_HAT
    assert all(a.status == b.status for a, b in info)
    assert info[30][1].faults == ("measurement_nonfinite",)
    if g.qp_solver == "daqp":   # an active-set method: the same active sets, the same iterations
        assert [a.iterations for a, _ in info] == [b.iterations for _, b in info]
        assert max(b.iterations for _, b in info) > 0
    else:
        assert abs(info[50][0].iterations - info[50][1].iterations) <= 10


def test_double_three_state_matches_python_1e6(tri_double):
    p, g, c = tri_double
    Up, Uc, info = _closed_loop_pair(p, c, [1.0, -0.5, 0.3], [0.0, 0.0, 0.0], 200,
                                     g.solver_options, noise=0.005)
    assert np.max(np.abs(Up - Uc)) <= TOL_DOUBLE[g.qp_solver]    # measured 1.6e-14, 1.7e-14
    assert np.max(np.abs(info[-1][0].x_hat - info[-1][1].x_hat)) <= TOL_X_HAT   # 5.2e-17
    assert np.all(np.abs(Uc) <= 1.0 + 1e-9)           # U bound


def test_binding_api_closed_loop(vdp_double):
    p, g, c = vdp_double
    c.reset([0.0, 0.0], [0.0])
    cl = rm.closed_loop(c, [1.5, -1.0], 60)
    assert cl.mse < 0.2 and np.all(np.abs(cl.x[-1]) < 0.05)
    assert c.plan.shape == (p.Nc, 1) and c.x_hat.shape == (2,)
    assert isinstance(c.last, rm.StepInfo) and c.last.status == "ok"
    assert np.isfinite(c.last.cost_estimation) and c.last.sqp_iterations == 1
    c.reset([0.0, 0.0], [0.0])
    cl2 = rm.closed_loop(c, [1.5, -1.0], 60)
    assert np.allclose(cl.u, cl2.u, rtol=0, atol=1e-9)  # reset repeats the run (to round-off)
    c.reset()                                           # no arguments: back to the last given ones
    cl3 = rm.closed_loop(c, [1.5, -1.0], 60)
    assert np.allclose(cl.u, cl3.u, rtol=0, atol=1e-9)
    assert c.status_message(1).startswith("fallback")
    with pytest.raises(ValueError, match="y has shape"):
        c.step([1.0, 2.0])


def test_float_regulates_and_tracks_double_python(vdp_float):
    p, g, c = vdp_float
    Up, Uc, info = _closed_loop_pair(p, c, [1.5, -1.0], [0.0, 0.0], 200, g.solver_options)
    # DAQP: the same active sets, float round-off only (measured 5.4e-5); OSQP at eps 1e-6,
    # stopping at other iterations than double (measured 8.5e-4)
    assert np.max(np.abs(Up - Uc)) <= (5e-4 if g.qp_solver == "daqp" else 1e-2)
    assert all(b.status == "ok" for _, b in info)
    c.reset([0.0, 0.0], [0.0])
    cl = rm.closed_loop(c, [1.5, -1.0], 150)           # the float controller in the loop
    assert np.all(np.abs(cl.x[-20:]) < 0.05)


def test_refuses_unsupported_modes(tmp_path):
    p = rm.examples.van_der_pol_problem(Ne=3, Nc=3)
    with pytest.raises(ValueError, match="sqp_iterations"):
        rm.codegen.generate(p, tmp_path, sqp_iterations=2)
    with pytest.raises(ValueError, match="disturbance"):
        rm.codegen.generate(p, tmp_path, disturbance="worst_case")
    with pytest.raises(ValueError, match="arrival"):
        rm.codegen.generate(p, tmp_path, arrival="ekf")
    with pytest.raises(ValueError, match="precision"):
        rm.codegen.generate(p, tmp_path, precision="half")
    with pytest.raises(ValueError, match="prefix"):
        rm.codegen.generate(p, tmp_path, prefix="1bad")
    with pytest.raises(ValueError, match="qp_solver"):
        rm.codegen.generate(p, tmp_path, qp_solver="hpipm")
    with pytest.raises(ValueError, match="unknown DAQP setting"):
        rm.codegen.generate(p, tmp_path, solver_options={"max_iter": 10})
    with pytest.raises(ValueError, match="eq_reduction"):
        rm.codegen.generate(p, tmp_path, solver_options={"eq_reduction": 1})


def test_no_allocator_symbols_and_strict_warnings(vdp_double, vdp_float):
    # build() compiled the project's C with -std=c99 -Wall -Wextra -Werror (it would have raised)
    for _, g, _ in (vdp_double, vdp_float):
        objs = sorted((g.out_dir / "build" / "obj").glob("*.o"))
        assert len(objs) >= 15
        for o in objs:
            und = set(run(["nm", "-u", o]).split())
            assert not (und & ALLOCATORS), f"{o.name} references {und & ALLOCATORS}"
        assert "-Werror" in g.flags_for(g.project_sources[0])


#: problems and settings whose generated trees must repeat byte for byte
DETERMINISM = {
    "cubic-daqp": (lambda: rm.examples.cubic_problem(Ne=4, Nc=5), dict(qp_solver="daqp")),
    "cubic-osqp": (lambda: rm.examples.cubic_problem(Ne=4, Nc=5), dict(qp_solver="osqp")),
    "vdp-float-m4": (lambda: rm.examples.van_der_pol_problem(Ne=4, Nc=5, v_bounds=(-0.5, 0.5)),
                     dict(precision="float", target="cortex-m4", soften=True)),
    "tri-ekf-rd": (lambda: three_state_problem(Ne=3, Nc=4).replace(arrival="ekf", Rd=0.5),
                   dict(qp_solver="daqp")),
    "vdp-worst-case": (lambda: rm.examples.van_der_pol_problem(Ne=3, Nc=3, disturbance="worst_case",
                                                               Qwc=3e4), dict()),
    "vdp-independent": (lambda: rm.examples.van_der_pol_problem(Ne=3, Nc=4),
                        dict(scheme="independent")),
}


@pytest.mark.parametrize("case", sorted(DETERMINISM))
def test_deterministic_generation(tmp_path, case):
    """Two generations of one problem give the same tree: the same files, byte for byte."""
    make, kw = DETERMINISM[case]
    a = rm.codegen.generate(make(), tmp_path / "a", prefix="cu_", verbose=False, **kw)
    b = rm.codegen.generate(make(), tmp_path / "b", prefix="cu_", verbose=False, **kw)
    files = sorted(f.relative_to(a.out_dir) for f in a.out_dir.rglob("*") if f.is_file())
    assert files == sorted(f.relative_to(b.out_dir) for f in b.out_dir.rglob("*") if f.is_file())
    data = [f for f in files if f.name.endswith("data.c")]
    assert len(files) >= 15 and data, files
    for f in files:
        assert (a.out_dir / f).read_bytes() == (b.out_dir / f).read_bytes(), f
    assert not any("%" in (a.out_dir / f).read_text() for f in data)


def test_two_controllers_link_into_one_binary(tmp_path, vdp_double, tri_double):
    """Two prefixed double controllers, each with its own (prefixed) OSQP library, in one
    executable."""
    _, g1, _ = vdp_double
    _, g2, _ = tri_double
    o1 = compile_objects(g1, tmp_path / "b1", jobs=2)
    o2 = compile_objects(g2, tmp_path / "b2", jobs=2)
    main = tmp_path / "main.c"
    main.write_text("""#include <stdio.h>
#include "vdp_controller.h"
#include "tri_controller.h"
int main(void) {
    double y1[1] = {0.25}, u1[1], y2[2] = {0.5, 0.1}, u2[2];
    vdp_init(0, 0); tri_init(0, 0);
    for (int k = 0; k < 3; ++k) {
        if (vdp_step(y1, u1) != VDP_OK || tri_step(y2, u2) != TRI_OK) return 1;
    }
    printf("%.17g %.17g %.17g\\n", u1[0], u2[0], u2[1]);
    return 0;
}
""")
    exe = tmp_path / "two"
    run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{g1.out_dir}", f"-I{g2.out_dir}",
         main, *o1, *o2, "-lm", "-o", exe])
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    # same as each controller alone
    ref = []
    for g, ys in ((g1, [0.25]), (g2, [0.5, 0.1])):
        c = g.build(build_dir=tmp_path / f"alone_{g.prefix}")
        c.reset(np.zeros(g.dims["nx"]), np.zeros(g.dims["nu"]))
        for _ in range(3):
            u = c.step(ys)
        ref.extend(u)
    assert np.allclose([float(v) for v in out], ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("soften", [False, True])
def test_daqp_controllers_of_both_precisions_link_into_one_binary(tmp_path, soften):
    """A double and a float DAQP controller (with or without the softened QP, which goes
    through DAQP too: no OSQP library either way) and a user function named like an OSQP one
    (update_x) in one executable: every global symbol of either controller is prefixed (nm;
    DAQP's are renamed <prefix>daqp__*), and each gives the inputs it gives alone."""
    p = rm.examples.van_der_pol_problem(Ne=4, Nc=4)
    gens = [rm.codegen.generate(p, tmp_path / "d", precision="double", prefix="vd_", soften=soften),
            rm.codegen.generate(p, tmp_path / "f", precision="float", prefix="vf_", soften=soften)]
    objs = []
    for g in gens:
        assert g.daqp_sources and not g.osqp_library_sources and g.soften == soften
        o = compile_objects(g, tmp_path / f"b_{g.prefix}", jobs=2)
        for obj in o:
            defined = [ln.split()[-1] for ln in run(["nm", "-g", "--defined-only", obj]).splitlines()
                       if ln.strip()]
            assert all(d.startswith(g.prefix) for d in defined), (obj.name, defined)
            if "daqp_src" in obj.name:
                assert all(d.startswith(g.prefix + "daqp__") for d in defined), obj.name
            if "osqp_src" in obj.name:
                assert all(d.startswith(g.prefix + "osqp__") for d in defined), obj.name
            und = set(run(["nm", "-u", obj]).split())
            assert not (und & ALLOCATORS), f"{obj.name} references {und & ALLOCATORS}"
            assert not any("daqp" in u and not u.startswith(g.prefix) for u in und), obj.name
        objs += o
    main = tmp_path / "main.c"
    main.write_text("""#include <stdio.h>
#include "vd_controller.h"
#include "vf_controller.h"
int update_x(int k);
int update_x(int k) { return k + 1; }     /* a user's name that OSQP's library also defines */
int main(void) {
    double yd[1], ud[1];
    float yf[1], uf[1];
    vd_init(0, 0); vf_init(0, 0);
    for (int k = 0; k < 30; k = update_x(k)) {
        yd[0] = 1.5 - 0.05 * k; yf[0] = (float)yd[0];
        if (vd_step(yd, ud) != VD_OK || vf_step(yf, uf) != VF_OK) return 1;
        printf("%.17g %.9g\\n", ud[0], (double)uf[0]);
    }
    return 0;
}
""")
    exe = tmp_path / "two"
    run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", *[f"-I{g.out_dir}" for g in gens],
         main, *objs, "-lm", "-o", exe])
    out = np.array([[float(v) for v in ln.split()] for ln in
                    subprocess.run([str(exe)], capture_output=True, text=True,
                                   check=True).stdout.splitlines()])
    for j, g in enumerate(gens):
        c = g.build(build_dir=tmp_path / f"alone_{g.prefix}")
        c.reset(np.zeros(2), np.zeros(1))
        u = [c.step([np.float32(1.5 - 0.05 * k) if j else 1.5 - 0.05 * k])[0] for k in range(30)]
        assert np.array_equal(out[:, j], np.asarray(u, float)) if j == 0 else \
            np.allclose(out[:, j], u, rtol=0, atol=1e-6)    # float printed with %.9g
    assert np.max(np.abs(out[:, 0] - out[:, 1])) < 2e-4     # float vs double: measured 1.2e-5


@pytest.fixture(scope="module", params=["daqp", "daqp-nosoft", "osqp"])
def m4_vdp_float(tmp_path_factory, request):
    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None:
        pytest.fail("arm-none-eabi-gcc and qemu-system-arm are required for the Cortex-M4 "
                    "tests (apt: gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    d = tmp_path_factory.mktemp(f"m4_{request.param}")
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    solver = request.param.split("-")[0]
    # the softened QP is on by default (SOFTEN_DEFAULT); OSQP's is a second workspace that does
    # not fit the M4 (147 KB flash, 165 KB RAM): off there, as --no-soften
    soften = None if request.param == "daqp" else False
    g = rm.codegen.generate(p, d / "gen", precision="float", prefix="vdp_", target="cortex-m4",
                            qp_solver=solver, soften=soften)
    assert g.soften == (request.param == "daqp")
    cl = ct.record_closed_loop(p, [1.5, -1.0], [0.0, 0.0], 120, solver_options=g.solver_options,
                               solver=g.qp_solver)
    res = ct.build_cortex_m4(g, d / "m4", cl.y)
    ct.run_cortex_m4(res, 1, "float")
    return g, cl, res


def test_m4_float_fits_budget(m4_vdp_float):
    g, cl, res = m4_vdp_float
    # stated budget 128 KiB flash / 96 KiB RAM. DAQP with the softened QP (the default, issue
    # 14): measured 52 780 B / 38 724 B (arm-none-eabi-gcc 12.2, -O2; RAM with the stack),
    # 64 KiB / 48 KiB asserted; without it (issue 11): 50 724 B / 28 640 B, 52 KiB / 40 KiB
    # (49 308 B without the dense kernels of the backward condensing and the panel Cholesky,
    # commit 3c67e96: +1.4 KB of code for 30 % fewer instructions per step).
    # OSQP with the dense reduced-KKT solver: 58 384 B / 47 528 B, 72 KiB / 64 KiB asserted
    # (QDLDL: 85 048 / 75 096)
    flash, ram = ((64, 48) if g.soften else (52, 40)) if g.qp_solver == "daqp" else (72, 64)
    assert res.flash_bytes <= flash * 1024, res.sections
    assert res.ram_bytes <= ram * 1024, (res.data_bytes, res.bss_bytes, res.stack_bytes)
    assert 0 < res.stack_bytes < 8192
    # the size estimate printed before compiling, against arm-none-eabi-size of this firmware
    # (measured -0.7 % flash, +0.1 % RAM; docs/codegen.md)
    est = g.sizes
    assert abs(est.flash_bytes - res.flash_bytes) < 0.05 * res.flash_bytes, (est, res.sections)
    assert abs(est.ram_bytes - (res.data_bytes + res.bss_bytes)) < 0.02 * res.ram_bytes
    objs = sorted((g.out_dir.parent / "m4" / "obj").glob("*.o"))
    assert len(objs) >= len(g.project_sources + g.model_sources + g.workspace_sources), objs
    for o in objs:
        und = set(run(["arm-none-eabi-nm", "-u", o]).split())
        assert not (und & ALLOCATORS), o.name
        assert not any(s.startswith("__aeabi_d") for s in und), f"soft double in {o.name}"


def test_m4_runs_under_qemu_and_matches_python(m4_vdp_float):
    g, cl, res = m4_vdp_float
    rep = res.report(cl.u)
    assert rep["steps"] >= 100
    # measured 1.1e-4 (DAQP, with or without the softened QP), 2.4e-3 (OSQP)
    assert rep["max_abs_u_diff"] <= (5e-4 if g.qp_solver == "daqp" else 5e-3), rep
    assert rep["fallback_steps"] == 0
    if g.qp_solver == "daqp":   # bounded worst step (OSQP: 3.5 M, 13.9 M at its cap)
        # issue 18: <= 0.45 M; measured 156 746 median, 391 904 max (softened QP on)
        assert rep["instructions_per_step_max"] <= 450_000, rep
    assert rep["instructions_per_step_max"] > rep["instructions_per_step_median"] > 0
    # deterministic: a second run gives the same bits and instruction counts
    u1, i1 = res.u.copy(), res.instructions.copy()
    ct.run_cortex_m4(res, 1, "float")
    assert np.array_equal(u1, res.u) and np.array_equal(i1, res.instructions)


def test_m4_float_cart_pole_daqp(tmp_path):
    """The 4-state cart-pole (Ne 10, Nc 15, bounds on every state, |u|, |du|), float on the
    Cortex-M4F with DAQP: no fallback, worst step <= 5 M instructions, flash <= 128 KiB, RAM
    (data + bss + stack) <= 96 KiB: measured 70 404 B / 92 656 B (0.74 M / 1.99 M instructions
    median / max) with DAQP's M = A R^-1 in the state map's storage, no copy of C M and the stage
    Jacobians kept for the backward condensing (91 732 B and 1.45 M / 2.54 M before it, 96 556 B
    with C M, 121 084 B with DAQP's own M, 140 612 B with A's CSC copy). soften=False: the
    softened QP's 104 soft constraints add 48 KB (141 360 B: DAQP's working-set factor alone is
    54 KB), so the default takes the structured path there (the next test)."""
    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None:
        pytest.fail("arm-none-eabi-gcc and qemu-system-arm are required for the Cortex-M4 "
                    "tests (apt: gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    p, x0, xp = rm.examples.cart_pole_case()
    g = rm.codegen.generate(p, tmp_path / "gen", precision="float", prefix="cp_", x_prior=xp,
                            target="cortex-m4", soften=False)
    assert g.qp_solver == "daqp" and not g.soften
    cl = ct.record_closed_loop(p, x0, xp, 80, solver_options=g.solver_options, solver="daqp",
                               noise=(None, rm.sim.uniform_noise(-0.005, 0.005)))
    res = ct.build_cortex_m4(g, tmp_path / "m4", cl.y, xp)
    ct.run_cortex_m4(res, 1, "float")
    rep = res.report(cl.u)
    assert rep["steps"] == 80 and rep["fallback_steps"] == 0, rep
    assert rep["instructions_per_step_max"] <= 5_000_000, rep
    assert res.flash_bytes <= 128 * 1024, res.sections
    assert res.ram_bytes <= 96 * 1024, (res.data_bytes, res.bss_bytes, res.stack_bytes)
    # float against the double Python path on a plant with cond(H) ~1e9 unscaled: measured 4.0e-2
    # (1.4e-2 before the backward condensing: round-off that moves with the summation order)
    assert rep["max_abs_u_diff"] <= 5e-2, rep


def test_cart_pole_defaults_take_the_structured_path_on_the_m4(tmp_path):
    """Issue 18: the cart-pole with the softened QP on (the default), float on the Cortex-M4F,
    fits 128 KiB flash / 96 KiB RAM with the defaults: the dense tree's estimate (140 348 B
    static; 141 360 B measured with the stack) exceeds size.TARGET_RAM, so generate() writes the
    structured tree, the one tests/test_riccati_c.py replays under QEMU
    (test_m4_float_cart_pole_structured_fits_with_the_softened_qp; measured 44 620 B flash,
    60 204 B RAM, 1.44 M instructions worst, no fallback)."""
    from rtmhempc.codegen.size import TARGET_RAM

    p, _, xp = rm.examples.cart_pole_case()
    kw = dict(precision="float", prefix="cps_", x_prior=xp, target="cortex-m4", verbose=False)
    g = rm.codegen.generate(p, tmp_path / "auto", **kw)
    assert g.qp_solver == "riccati" and g.soften
    assert g.sizes.ram_bytes <= TARGET_RAM["cortex-m4"]
    assert "stage workspace" in g.sizes.table()   # the estimate states its formula
    gr = rm.codegen.generate(p, tmp_path / "riccati", qp_solver="riccati", **kw)
    for f in ("cps_config.h", "cps_data.c"):
        assert (g.out_dir / f).read_text() == (gr.out_dir / f).read_text(), f


def test_default_solver_ram_rule(tmp_path):
    """generate(qp_solver=None) keeps dense DAQP where the dense tree fits the target's RAM
    (host: no limit; a larger ram=; solver_options given: the rule is off) and takes the
    structured path where it does not (the cart-pole with the softened QP on the Cortex-M4F:
    140 348 B estimated against 96 KiB)."""
    from rtmhempc.stages import default_solver

    p, _, xp = rm.examples.cart_pole_case()
    assert default_solver(p, True, dense_ram=140_348, ram=96 * 1024) == "riccati"
    assert default_solver(p, True, dense_ram=90_000, ram=96 * 1024) == "daqp"
    assert default_solver(p, False, dense_ram=140_348, ram=96 * 1024) == "daqp"   # Python's
    pg = p.replace(v_huber=0.02)                   # the Huber cost: dense only
    assert default_solver(pg, True, dense_ram=140_348, ram=96 * 1024) == "daqp"
    kw = dict(precision="float", prefix="cp_", x_prior=xp, verbose=False)
    assert rm.codegen.generate(p, tmp_path / "h", **kw).qp_solver == "daqp"          # host
    assert rm.codegen.generate(p, tmp_path / "r", target="cortex-m4", ram=160_000,
                               **kw).qp_solver == "daqp"
    assert rm.codegen.generate(p, tmp_path / "o", target="cortex-m4", solver_options={},
                               **kw).qp_solver == "daqp"


def test_size_estimate_states_the_dense_arrays(tmp_path):
    """The estimate names the dense arrays with their formulas: the state map keeps the boxed
    rows only ((Ne + Nc + 1) nk nz, nk = 2 of the three states; DAQP's M = A R^-1 shares that
    storage), whole maps (nk = nx) with a V box; H nz^2; DAQP's A~ and L."""
    p = three_state_problem()
    g = rm.codegen.generate(p, tmp_path / "lean", precision="float", prefix="tl_",
                            target="cortex-m4", verbose=False)
    nz, nodes = g.dims["nz"], p.Ne + p.Nc + 1
    d = g.sizes.dense
    mg = int(d["DAQP A~"][1] // nz)
    assert d["state map"][1] == max(nodes * 2 * nz, mg * nz)
    assert "DAQP M" not in d                      # in the state map's storage
    assert d["H"] == (f"nz^2 = {nz}^2", nz * nz)
    w = nz + g.dims["ns"]                         # the softened QP's soft constraints
    assert d["DAQP L"][1] == (w + 1) * (w + 2) // 2
    assert "dense arrays" in g.sizes.table() and g.sizes.to_dict()["dense"]["H"]["entries"] == nz * nz
    pv = p.replace(v_bounds=([-5.0, -5.0], [5.0, 5.0]))
    gv = rm.codegen.generate(pv, tmp_path / "full", precision="float", prefix="tf_",
                             target="cortex-m4", verbose=False, soften=False)
    assert gv.sizes.dense["state map"][0].startswith(f"(Ne+Nc+1)*nk*nz = {nodes}*3*{nz}")
