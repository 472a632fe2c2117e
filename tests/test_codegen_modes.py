"""Generated C of the problem modes vs the Python controllers (issue 14 items 1, 2).

arrival="ekf" / "adaptive" (runtime/rtm_arrival.c) and disturbance="worst_case" without and
with a W box (runtime/rtm_worstcase.c). The reference is the Python SimultaneousController with the
generated code's QP solver and settings (``gen.solver_options``; OSQP at eps 1e-9 when the C
solves with OSQP). Tolerances, each a small multiple of the measured difference (written next
to it): double C = Python to 1e-11 (DAQP) / 1e-9 (OSQP at eps 1e-9) in u, x_hat, the arrival
weight (relative), the worst-case w and the cost over 200 closed-loop steps; float C within a
per-case bound of the double Python inputs and regulating. The Cortex-M4F test FAILS (never skips) without the arm
toolchain and QEMU.
"""
import inspect
import shutil

import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.codegen import target as ct
from rtmhempc.codegen.binding import run
from rtmhempc.codegen.modes import has_w_box
from rtmhempc.worstcase import concavity

from test_codegen import ALLOCATORS, TIGHT, three_state_problem

CASES = {
    "vdp": (lambda **kw: rm.examples.van_der_pol_problem(Ne=10, Nc=10, **kw), [1.5, -1.0], 0.01),
    "tri": (lambda **kw: three_state_problem().replace(**kw), [1.0, -0.5, 0.3], 0.005),
}
#: a confident, wrong prior (x_prior = 0): the adaptive law forgets (lambda < 1) early on
ARRIVAL = {"vdp": dict(P0=1e-2), "tri": dict(P0=1e-2)}
#: double C vs Python over 200 steps, the largest of u, x_hat, P_inv (relative), w and the cost:
#: measured 2.8e-13 (DAQP, worst_case vdp u), 1.8e-11 (OSQP at eps 1e-9: ekf / adaptive vdp u
#: 1.4e-11, W box vdp 1.8e-11; the same iterations, round-off carried through them)
TOL_DOUBLE = {"daqp": 1e-11, "osqp": 1e-9}
#: float C vs double Python, u over 200 steps, measured per case (DAQP)
TOL_FLOAT = {("vdp", "adaptive"): 5e-4,          # 3.4e-5
             ("vdp", "worst_case"): 3e-3,        # 2.8e-4
             ("tri", "ekf"): 5e-5,               # 2.4e-6
             ("tri", "worst_case"): 3e-4}        # 2.0e-5


def _generate(p, out, **kw):
    """``generate`` with the given or the default QP solver (DAQP; OSQP for the worst case
    with a W box); tight settings when that solver is OSQP (double)."""
    solver = kw.get("qp_solver") or ("osqp" if has_w_box(p) else "daqp")
    if solver == "osqp" and kw.get("precision", "double") == "double":
        kw["solver_options"] = TIGHT
    return rm.codegen.generate(p, out, **kw)


def _solver(g):
    """The Python solver that matches the generated code's."""
    return getattr(g, "qp_solver", "osqp")


def _worst_case_kw(make):
    """Qwc at twice the concavity bound at the reference (a margin for the other linearisations)."""
    Hw, G, Qblk = concavity(make(disturbance="worst_case", Qwc=1e9))
    return dict(disturbance="worst_case", Qwc=2.0 * np.linalg.eigvalsh(G.T @ G).max())


def _pair(p, c, x0, steps, noise):
    """Python and C side by side on the Python trajectory: max differences and infos."""
    m, g = p.model, c.generated
    py = rm.SimultaneousController(p, np.zeros(m.nx), solver=_solver(g),
                                   solver_options=g.solver_options)
    c.reset(np.zeros(m.nx), np.zeros(m.nu))
    rng = np.random.default_rng(0)
    x = np.asarray(x0, float)
    d = dict(u=0.0, x_hat=0.0, P_inv=0.0, w=0.0, cost=0.0, P_moved=0.0)
    infos, lam, wmax, Uc = [], [], 0.0, []
    for _ in range(steps):
        y = np.asarray(m.h(x), float).reshape(-1) + noise * rng.standard_normal(m.ny)
        up, uc = py.step(y), c.step(y)
        Pp = py.window.P_inv
        d["u"] = max(d["u"], np.abs(up - uc).max())
        d["x_hat"] = max(d["x_hat"], np.abs(py.x_hat - c.x_hat).max())
        d["P_inv"] = max(d["P_inv"], np.abs(Pp - c.arrival_weight).max() / np.abs(Pp).max())
        d["P_moved"] = max(d["P_moved"], np.abs(c.arrival_weight - p.P0_inv).max())
        d["w"] = max(d["w"], np.abs(py.worst_case_w - c.worst_case_w).max())
        d["cost"] = max(d["cost"], abs(py.last.cost_control - c.last.cost_control)
                        / max(1.0, abs(py.last.cost_control)))
        wmax = max(wmax, np.abs(c.worst_case_w).max())
        lam.append(getattr(py, "arrival_info", {}).get("lambda", 1.0))
        infos.append((py.last, c.last))
        Uc.append(uc)
        x = np.asarray(m.F(x, up), float).reshape(-1)
    return d, infos, min(lam), wmax, np.array(Uc)


def _modes(name, mode):
    make = CASES[name][0]
    if mode == "worst_case":
        return _worst_case_kw(make)
    return dict(arrival=mode, **ARRIVAL[name])


@pytest.mark.parametrize("qp_solver", ["daqp", "osqp"])
@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("mode", ["ekf", "adaptive", "worst_case"])
def test_double_matches_python_1e6(tmp_path, name, mode, qp_solver):
    make, x0, noise = CASES[name]
    p = make(**_modes(name, mode))
    g = _generate(p, tmp_path / "gen", precision="double", prefix=f"{name}_", qp_solver=qp_solver)
    assert g.qp_solver == qp_solver
    d, infos, lam, wmax, _ = _pair(p, g.build(), x0, 200, noise)
    tol = TOL_DOUBLE[qp_solver]
    assert d["u"] <= tol and d["x_hat"] <= tol, d
    assert d["P_inv"] <= tol and d["w"] <= tol and d["cost"] <= tol, d
    assert all(a.status == b.status == "ok" for a, b in infos)
    assert all(set(b.faults) <= set(a.faults) for a, b in infos)
    if mode == "adaptive":
        assert lam < 1.0                       # the forgetting factor was exercised
    if mode == "worst_case":
        assert wmax > 1e-4                     # the maximiser is not trivially zero
    else:                                      # the weight moved away from P0^-1
        assert d["P_moved"] > 1e-2 * np.abs(p.P0_inv).max(), d


@pytest.mark.parametrize("name,mode", [("vdp", "adaptive"), ("vdp", "worst_case"),
                                       ("tri", "ekf"), ("tri", "worst_case")])
def test_float_tracks_python_and_regulates(tmp_path, name, mode):
    make, x0, noise = CASES[name]
    p = make(**_modes(name, mode))
    g = _generate(p, tmp_path / "gen", precision="float", prefix=f"{name}f_")
    c = g.build()
    d, infos, _, _, _ = _pair(p, c, x0, 200, noise)
    assert d["u"] <= TOL_FLOAT[name, mode], d
    assert all(b.status == "ok" for _, b in infos)
    c.reset(np.zeros(p.model.nx), np.zeros(p.model.nu))
    cl = rm.closed_loop(c, x0, 150)
    py = rm.SimultaneousController(p, np.zeros(p.model.nx), solver=_solver(g),
                                   solver_options=g.solver_options)
    ref = rm.closed_loop(py, x0, 150)
    # regulates as the double Python loop does (vdp to the origin; tri settles at 0.07 with
    # its weights, the float loop within 1e-2 of it)
    assert np.all(np.abs(cl.x[-20:] - ref.x[-20:]) < 1e-2)
    assert np.all(np.abs(cl.x[-20:]) < (0.05 if name == "vdp" else 0.1))


def test_lost_concavity_is_reported_like_python(tmp_path):
    # cubic: Qwc barely above the bound at the origin loses concavity away from it
    base = rm.examples.cubic_problem("S01", Ne=3, Nc=5)
    Hw, G, Qblk = concavity(base.replace(disturbance="worst_case", Qwc=1e6))
    p = base.replace(disturbance="worst_case", Qwc=1.01 * np.linalg.eigvalsh(G.T @ G).max())
    g = _generate(p, tmp_path / "gen", prefix="cub_")
    c = g.build()
    py = rm.SimultaneousController(p, [0.7], solver=_solver(g), solver_options=g.solver_options)
    c.reset([0.7], [0.0])
    lost = 0
    for y in (0.7, 0.6, 0.5, 0.3, 0.1, 0.05):
        up, uc = py.step([y]), c.step([y])
        assert np.abs(up - uc).max() <= 1e-13          # measured 1.8e-15
        a, b = "worst_case_nonconcave" in py.last.faults, "worst_case_nonconcave" in c.last.faults
        assert a == b
        lost += b
        if b:                                    # solved without the maximiser: w = 0
            assert np.all(c.worst_case_w == 0)
    assert lost >= 1


def test_mode_arguments_are_checked(tmp_path):
    p = rm.examples.van_der_pol_problem(Ne=3, Nc=3)
    with pytest.raises(ValueError, match="arrival='ekf' differs from the problem's"):
        rm.codegen.generate(p, tmp_path, arrival="ekf")
    with pytest.raises(ValueError, match="disturbance='worst_case' differs"):
        rm.codegen.generate(p, tmp_path, disturbance="worst_case")
    pa = rm.examples.van_der_pol_problem(Ne=3, Nc=3, arrival="ekf")
    g = rm.codegen.generate(pa, tmp_path / "a", arrival="ekf")     # same as the problem's: fine
    assert "#define RTM_ARRIVAL 1" in (g.out_dir / f"{g.prefix}modes.h").read_text()


def test_m4_float_worst_case_adaptive_under_qemu(tmp_path):
    """Both modes in one Cortex-M4F firmware: builds without soft double, runs as Python."""
    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None:
        pytest.fail("arm-none-eabi-gcc and qemu-system-arm are required for the Cortex-M4 "
                    "tests (apt: gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    make, x0, _ = CASES["vdp"]
    p = make(arrival="adaptive", **ARRIVAL["vdp"], **_worst_case_kw(make))
    g = _generate(p, tmp_path / "gen", precision="float", prefix="vdp_", target="cortex-m4")
    kw = {"solver": _solver(g)} if "solver" in inspect.signature(ct.record_closed_loop).parameters \
        else {}
    cl = ct.record_closed_loop(p, x0, [0.0, 0.0], 100, solver_options=g.solver_options, **kw)
    res = ct.build_cortex_m4(g, tmp_path / "m4", cl.y)
    ct.run_cortex_m4(res, 1, "float")
    rep = res.report(cl.u)
    assert rep["steps"] == 100 and rep["fallback_steps"] == 0, rep
    assert rep["max_abs_u_diff"] <= 2e-3, rep              # measured 1.4e-4
    # docs/codegen.md's "adaptive + worst_case" row: flash 56 912 B, RAM 48 148 B (measured with
    # arm-none-eabi-gcc 12.2 -O2; RAM = .data + .bss + stack), asserted within 2 %
    assert abs(res.flash_bytes - 56_912) <= 0.02 * 56_912, (res.flash_bytes, res.sections)
    assert abs(res.ram_bytes - 48_148) <= 0.02 * 48_148, (res.data_bytes, res.bss_bytes,
                                                          res.stack_bytes)
    objs = sorted((tmp_path / "m4" / "obj").glob("*.o"))
    assert len(objs) >= len(g.project_sources + g.model_sources + g.workspace_sources), objs
    for o in objs:
        und = set(run(["arm-none-eabi-nm", "-u", o]).split())
        assert not (und & ALLOCATORS), o.name
        assert not any(s.startswith("__aeabi_d") for s in und), f"soft double in {o.name}"


def test_masked_measurements_and_reference_change(tmp_path):
    """tri with both modes and Rd: channels missing at the window start (the EKF update on the
    finite rows only, or skipped) and a run-time reference step, C = Python."""
    make, x0, noise = CASES["tri"]
    p = make(arrival="adaptive", Rd=0.5, **ARRIVAL["tri"], **_worst_case_kw(make))
    g = _generate(p, tmp_path / "gen", prefix="trm_")
    c = g.build()
    m = p.model
    py = rm.SimultaneousController(p, np.zeros(m.nx), solver=_solver(g),
                                   solver_options=g.solver_options)
    c.reset(np.zeros(m.nx), np.zeros(m.nu))
    rng = np.random.default_rng(1)
    x = np.asarray(x0, float)
    du = dx = dP = dw = 0.0
    for k in range(80):
        y = np.asarray(m.h(x), float).reshape(-1) + noise * rng.standard_normal(m.ny)
        if k in (3, 4, 20):
            y[0] = np.nan                      # one channel missing
        if k == 9:
            y[:] = np.nan                      # all missing: no measurement update
        ref = dict(x_ref=[0.3, 0.0, 0.0]) if k == 40 else {}
        up, uc = py.step(y, **ref), c.step(y, **ref)
        du = max(du, np.abs(up - uc).max())
        dx = max(dx, np.abs(py.x_hat - c.x_hat).max())
        dP = max(dP, np.abs(py.window.P_inv - c.arrival_weight).max()
                 / np.abs(py.window.P_inv).max())
        dw = max(dw, np.abs(py.worst_case_w - c.worst_case_w).max())
        assert py.last.status == c.last.status == "ok"
        assert ("measurement_nonfinite" in c.last.faults) == (k in (3, 4, 9, 20))
        x = np.asarray(m.F(x, up), float).reshape(-1)
    assert max(du, dx, dP, dw) <= 1e-13, (du, dx, dP, dw)   # measured 4.1e-15 (DAQP)
    assert x[0] > 0.1                              # moved towards the new reference (0.3)


#: W boxes that bind on the closed loops of CASES (the maximiser reaches them)
W_BOX = {"vdp": (-0.004, 0.004), "tri": (-0.04, 0.04)}
#: OSQP settings of the W-box tests: the dualised QP is badly scaled for OSQP at eps 1e-9
#: (vdp: most solves at the cap), so vdp runs eps 1e-6 with a cap of 500 (the C's default before
#: Python's 4000 became both's; at 4000 the maximiser stops 4e-7 inside the box)
BOX_OPTS = {"vdp": dict(max_iter=500), "tri": TIGHT}


@pytest.mark.parametrize("name", sorted(CASES))
def test_w_box_double_matches_python_1e6(tmp_path, name):
    make, x0, noise = CASES[name]
    p = make(w_bounds=W_BOX[name], **_worst_case_kw(make))
    g = rm.codegen.generate(p, tmp_path / "gen", prefix=f"{name}_", solver_options=BOX_OPTS[name])
    assert g.linsys == "qdldl" and not g.soften            # forced for the dualised QP
    assert g.solver_options["scaling"] == 10               # WorstCaseCondenser.osqp_defaults
    d, infos, _, wmax, _ = _pair(p, g.build(), x0, 200, noise)
    tol = TOL_DOUBLE["osqp"]        # measured u 1.8e-11 (vdp) / 8.7e-12 (tri), x_hat 4.5e-13
    assert d["u"] <= tol and d["x_hat"] <= tol and d["w"] <= tol and d["cost"] <= tol, d
    assert np.isclose(wmax, W_BOX[name][1], rtol=1e-6)    # the box binds
    assert all(a.status == b.status == "ok" for a, b in infos)
    assert [a.iterations for a, _ in infos] == [b.iterations for _, b in infos]


def test_w_box_float_tracks_python_and_regulates(tmp_path):
    # float OSQP on the dualised QP: eps 1e-6 stops at the cap; 3e-5 gives 4.8e-2 (measured)
    make, x0, noise = CASES["vdp"]
    p = make(w_bounds=W_BOX["vdp"], **_worst_case_kw(make))
    opts = dict(eps_abs=3e-5, eps_rel=3e-5)
    g = rm.codegen.generate(p, tmp_path / "gen", precision="float", prefix="vbf_",
                            solver_options=opts)
    c = g.build()
    d, infos, _, _, _ = _pair(p, c, x0, 200, noise)
    assert d["u"] <= 5e-2, d                               # measured 4.75e-2
    assert all(b.status == "ok" for _, b in infos)
    c.reset([0.0, 0.0], [0.0])
    cl = rm.closed_loop(c, x0, 150)
    assert np.all(np.abs(cl.x[-20:]) < 0.05)


def test_w_box_refuses_soften(tmp_path):
    p = rm.examples.van_der_pol_problem(Ne=3, Nc=3, disturbance="worst_case", Qwc=3e4,
                                        w_bounds=(-0.05, 0.05))
    with pytest.raises(ValueError, match="soften=True"):
        rm.codegen.generate(p, tmp_path, soften=True)
