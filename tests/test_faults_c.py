"""Fault injection on the generated C controller (issue #7: "the Python controllers AND the generated C").

Each scenario mirrors one of tests/test_faults.py and runs the Python
SimultaneousController and the C controller (through the ctypes binding) side
by side on the Python closed loop, both with tight hard-QP tolerances (the
softened workspace runs with ``soft.SOFT_OSQP``, eps 1e-5, on both sides).
Tolerances, each a small multiple of the measured difference: hard steps 1e-11 (measured
5.2e-13, OSQP at eps 1e-9), softened steps 1e-7 (measured 4.0e-9 on the state-outside-X run,
3.6e-9 on the outlier run, OSQP's softened workspace at eps 1e-5 on both sides, same iteration
counts); statuses and fault names equal step by step.
"""
import subprocess

import numpy as np
import pytest

import rtmhempc as rm

TIGHT = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=4000)
# hard: measured 5.2e-13 (u_applied run), 1.1e-13 (NaN bursts); x_hat 2.8e-14. Softened (OSQP
# eps 1e-5 both sides): 4.0e-9 (state outside X), 3.6e-9 (outlier), 4.9e-12 (mismatch)
TOL_HARD, TOL_SOFT = 1e-11, 1e-7
# qp_solver="daqp": C and Python solve the same softened QP with DAQP (soft.DAQPSoftCondenser);
# measured 1.3e-13 on the state-outside-X run
TOL_DAQP_SOFT = 1e-11
# capped steps: the same shifted plan, clipped; measured 9.9e-14 (DAQP cap 3), 0 (OSQP cap 1)
TOL_CAP = 1e-12


def vdp(**kw):
    return rm.examples.van_der_pol_problem(Ne=6, Nc=8, **kw)


@pytest.fixture(scope="module")
def vbox(tmp_path_factory):
    """vdp with a V box (outliers are softened)."""
    p = vdp(v_bounds=(-0.5, 0.5))
    g = rm.codegen.generate(p, tmp_path_factory.mktemp("fc_v") / "gen", prefix="fcv_",
                            solver_options=TIGHT, qp_solver="osqp")
    return p, g.build()


@pytest.fixture(scope="module")
def xbox(tmp_path_factory):
    """vdp with a tight X box and a V box (a true state outside X is softened)."""
    p = vdp(v_bounds=(-0.5, 0.5), x_bounds=(-1.0, 1.0))
    g = rm.codegen.generate(p, tmp_path_factory.mktemp("fc_x") / "gen", prefix="fcx_",
                            solver_options=TIGHT, qp_solver="osqp")
    assert g.soften and g.dims["ns"] > 0
    return p, g.build()


def in_bounds(problem, u, u_prev, tol=1e-9):
    ub, db = problem.u_bounds, problem.du_bounds
    return bool(np.all(np.isfinite(u)) and np.all(u >= ub.lower - tol) and np.all(u <= ub.upper + tol)
                and np.all(u - u_prev >= db.lower - tol) and np.all(u - u_prev <= db.upper + tol))


def pair(problem, c, x0, steps, y_fault=None, u_plant=None, plant=None, solver="osqp", opts=TIGHT):
    """Python and C on the Python loop; u_applied passed to both when u_plant is given."""
    py = rm.SimultaneousController(problem, [0.0, 0.0], solver=solver, solver_options=opts)
    c.reset([0.0, 0.0], [0.0])
    plant = plant or problem.model
    x = np.asarray(x0, float)
    applied, u_prev = None, np.zeros(1)
    X, infos, diffs = [x.copy()], [], []
    for k in range(steps):
        y = np.asarray(plant.h(x), float).reshape(-1)
        if y_fault is not None:
            y = y_fault(k, y)
        up = py.step(y, u_applied=applied)
        uc = c.step(y, u_applied=applied)
        assert in_bounds(problem, uc, u_prev), (k, uc, u_prev, c.last)
        assert np.all(np.isfinite(c.x_hat)), (k, c.last)
        u_prev = uc
        infos.append((py.last, c.last))
        diffs.append(np.max(np.abs(up - uc)))
        if u_plant is not None:
            applied = u_plant(k, up)
            x = np.asarray(plant.F(x, applied), float).reshape(-1)
        else:
            x = np.asarray(plant.F(x, up), float).reshape(-1)
        X.append(x.copy())
    return np.array(X), infos, np.array(diffs)


def same_reports(infos):
    for a, b in infos:
        assert (a.status, a.faults, a.qp_status) == (b.status, b.faults, b.qp_status), (a, b)


def test_c_u_applied_matches_python(vbox):
    """Actuator gain 0.8 and offset 0.1: both told the applied input; C == Python to 1e-11."""
    p, c = vbox
    act = lambda k, u: 0.8 * u + 0.1 if 10 <= k < 40 else u  # noqa: E731
    X, infos, d = pair(p, c, [1.5, -1.0], 60, u_plant=act)
    assert np.max(d) <= TOL_HARD
    assert max(np.max(np.abs(a.x_hat - b.x_hat)) for a, b in infos) <= TOL_HARD
    same_reports(infos)
    # and it did make a difference: without u_applied the C estimate differs
    c.reset([0.0, 0.0], [0.0])
    x = np.array([1.5, -1.0])
    for k in range(20):
        c.step(np.asarray(p.model.h(x)).reshape(-1))
        x = np.asarray(p.model.F(x, act(k, c.last.u))).reshape(-1)
    assert np.max(np.abs(c.x_hat - infos[19][1].x_hat)) > 1e-4
    with pytest.raises(ValueError, match="u_applied"):
        c.step([0.1], u_applied=[np.nan])


def test_c_true_state_outside_X_softened(xbox):
    p, c = xbox
    X, infos, d = pair(p, c, [1.8, 1.8], 60)
    same_reports(infos)
    soft = [k for k, (a, b) in enumerate(infos) if b.status == "softened"]
    assert soft and soft[0] == 0
    for k in soft:
        a, b = infos[k]
        assert b.violation > 0 and b.faults == ("qp_infeasible", "softened")
        assert abs(a.violation - b.violation) <= 1e-7 * max(1.0, a.violation)   # 6.8e-9
        assert d[k] <= TOL_SOFT, (k, d[k])
    assert np.max(d) <= TOL_SOFT
    assert all(b.violation == 0.0 for a, b in infos if b.status == "ok")
    assert all(b.status == "ok" for a, b in infos[-10:])
    assert np.max(np.abs(X[-10:])) < 0.05


def test_c_measurement_far_outside_V_softened(vbox):
    """1e3 outlier: softened (Huber-rate V slack) while it is in the window, then recovers."""
    p, c = vbox
    X, infos, d = pair(p, c, [1.0, -0.5], 60, y_fault=lambda k, y: y + 1e3 if k == 30 else y)
    same_reports(infos)
    soft = [k for k, (a, b) in enumerate(infos) if b.status == "softened"]
    assert soft == list(range(30, 30 + p.Ne + 1))
    assert all(infos[k][1].violation > 900 for k in soft)
    assert np.max(d) <= TOL_SOFT
    assert np.max(np.abs(X[-10:])) < 0.05


def test_c_nan_bursts_and_huge_values(vbox):
    """NaN burst (40 samples), isolated Inf, 1e308 (non-finite QP data: qp_nonfinite fallback)."""
    p, c = vbox

    def fault(k, y):
        if 5 <= k < 45 or k == 50:
            return np.full_like(y, np.nan if k != 50 else np.inf)
        if k == 60:
            return np.full_like(y, 1e308)
        return y

    X, infos, d = pair(p, c, [1.5, -1.0], 100, y_fault=fault)
    same_reports(infos)
    assert sum("measurement_nonfinite" in b.faults for a, b in infos) == 41
    nf = [k for k, (a, b) in enumerate(infos) if "qp_nonfinite" in b.faults]
    assert nf and nf[0] == 60 and all(infos[k][1].status == "fallback" for k in nf)
    assert np.max(d) <= TOL_HARD
    assert np.max(np.abs(X[-10:])) < 0.05


@pytest.mark.parametrize("factor", [0.8, 1.2])
def test_c_model_mismatch(vbox, factor):
    """Plant eps and input gain off by +-20 %: C bounded and regulated (and equal to Python)."""
    p, c = vbox

    def f(x, u):
        return [factor * (1 - x[1] ** 2) * x[0] - 2 * x[1] + factor * u[0], 2 * x[0]]

    plant = rm.Model(f, lambda x: 0.5 * (x[0] + x[1]), 2, 1, 1, Ts=0.1)
    X, infos, d = pair(p, c, [1.5, -1.0], 80, plant=plant)
    same_reports(infos)
    assert np.max(d) <= TOL_SOFT
    assert np.max(np.abs(X)) < 5.0 and np.max(np.abs(X[-10:])) < 0.1


def test_c_soften_off_falls_back(tmp_path):
    """soften=False (the Cortex-M4 default): the same infeasible steps fall back, in bounds."""
    p = vdp(v_bounds=(-0.5, 0.5), x_bounds=(-1.0, 1.0))
    g = rm.codegen.generate(p, tmp_path / "gen", prefix="fco_", solver_options=TIGHT, soften=False, qp_solver="osqp")
    assert not (g.out_dir / "osqp" / "fco_sqp_workspace.c").exists()
    c = g.build()
    c.reset([0.0, 0.0], [0.0])
    x, u_prev = np.array([1.8, 1.8]), np.zeros(1)
    st = []
    for k in range(30):
        u = c.step(np.asarray(p.model.h(x)).reshape(-1))
        assert in_bounds(p, u, u_prev)
        st.append((c.last.status, c.last.faults))
        u_prev = u
        x = np.asarray(p.model.F(x, u)).reshape(-1)
    assert st[0] == ("fallback", ("qp_infeasible",))
    assert all(s != "softened" for s, _ in st)


def test_c_float_softened_bounded(tmp_path):
    """Float build with the softened QP: finite, in-bound inputs; softened steps occur.

    Not compared with Python: the soft rates (1e2 x the largest weight, here ~1e7) make the
    float softened QP badly conditioned; OSQP then sometimes reports it infeasible (fallback)
    and softened inputs differ from double Python by up to ~0.8 (measured).
    """
    p = vdp(v_bounds=(-0.5, 0.5), x_bounds=(-1.0, 1.0))
    g = rm.codegen.generate(p, tmp_path / "gen", precision="float", prefix="fcf_", qp_solver="osqp")
    c = g.build()
    c.reset([0.0, 0.0], [0.0])
    x, u_prev, st = np.array([1.8, 1.8]), np.zeros(1), []
    for k in range(60):
        u = c.step(np.asarray(p.model.h(x)).reshape(-1))
        assert in_bounds(p, u, u_prev, tol=1e-5) and np.all(np.isfinite(c.x_hat))
        st.append(c.last.status)
        u_prev = u
        x = np.asarray(p.model.F(x, u)).reshape(-1)
    assert "softened" in st and set(st) <= {"ok", "softened", "fallback"}
    assert np.max(np.abs(x)) < 0.1


def test_c_daqp_proven_infeasible_goes_to_the_softened_qp(tmp_path):
    """qp_solver='daqp' (the default): a hard QP that DAQP proves infeasible (true state outside
    X) is followed in the same step by the softened QP, as Python's solver='daqp', through the
    same DAQP workspace: inputs agree to 1e-11 (measured 1.3e-13)."""
    p = vdp(v_bounds=(-0.5, 0.5), x_bounds=(-1.0, 1.0))
    g = rm.codegen.generate(p, tmp_path / "gen", prefix="fcd_")
    assert g.qp_solver == "daqp" and g.soften
    X, infos, d = pair(p, g.build(), [1.8, 1.8], 40, solver="daqp", opts=g.solver_options)
    soft = [k for k, (a, b) in enumerate(infos) if b.status == "softened"]
    assert soft and soft[0] == 0
    for k in soft:
        a, b = infos[k]
        assert a.status == "softened" and b.faults == ("qp_infeasible", "softened"), (a, b)
        assert b.qp_status in ("solved", "solved_inaccurate") and b.violation > 0
    assert [a.status for a, _ in infos] == [b.status for _, b in infos]
    assert np.max(d) <= TOL_DAQP_SOFT, np.max(d)
    assert np.max(d[-10:]) <= TOL_HARD, d[-10:]
    assert np.max(np.abs(X[-10:])) < 0.1


@pytest.mark.parametrize("qp_solver, cap", [("daqp", dict(iter_limit=3)), ("osqp", dict(max_iter=1))])
def test_c_iteration_cap_fallback_equals_python(tmp_path, qp_solver, cap):
    """docs/reliability.md, "Iteration cap reached": with the shortcut off and a small cap, a
    capped step is FALLBACK / QP_MAX_ITER / FAULT_QP_MAX_ITER_REACHED (not softened), as
    Python's step for step, the next step solves again (DAQP's cap of 3 mixes both)."""
    opts = dict(TIGHT if qp_solver == "osqp" else {}, unconstrained_first=False, **cap)
    p = vdp()
    g = rm.codegen.generate(p, tmp_path / "gen", prefix="fcc_", qp_solver=qp_solver,
                            solver_options=opts, verbose=False)
    X, infos, d = pair(p, g.build(), [1.5, -1.0], 40, solver=qp_solver, opts=g.solver_options)
    same_reports(infos)
    capped = [k for k, (_, b) in enumerate(infos) if b.status == "fallback"]
    assert len(capped) >= 20, capped
    for k in capped:
        assert infos[k][1].qp_status == "max_iter_reached", infos[k][1]
        f = infos[k][1].faults     # from the second fallback in a row on: "reanchored" too
        assert f[:2] == ("qp_max_iter_reached", "qp_inaccurate") and set(f[2:]) <= {"reanchored"}
    if qp_solver == "daqp":          # solved again after a capped step: 7 of 40 (measured)
        assert any(b.status == "ok" for _, b in infos[capped[0]:]), [b.status for _, b in infos]
    assert np.max(d) <= TOL_CAP, np.max(d)


@pytest.mark.parametrize("soften", [True, False])
def test_c_qp_failed_softened_or_fallback(tmp_path, soften):
    """docs/reliability.md, "QP numerically failed": the hard QP of step 5 fails (C: the test
    hook RTM_TEST_QP_FAIL_AT; Python: its back end returns "failed" at that step). With the
    softened QP: SOFTENED with FAULT_QP_FAILED + FAULT_SOFTENED, equal to Python's; without:
    FALLBACK with FAULT_QP_FAILED, the shifted plan clipped to U/dU; the next step solves."""
    from rtmhempc.codegen.binding import CController, compile_objects
    from rtmhempc.qp import QPResult

    p = vdp(x_bounds=(-3.0, 3.0))
    g = rm.codegen.generate(p, tmp_path / "gen", prefix="fqf_", soften=soften, verbose=False)
    objs = compile_objects(g, tmp_path / "b", extra=["-fPIC", "-DRTM_TEST_QP_FAIL_AT=5"])
    lib = tmp_path / "b" / "libfqf.so"
    subprocess.run(["gcc", "-shared", "-o", str(lib), *map(str, objs), "-lm"], check=True)
    c = CController(g, lib)
    py = rm.SimultaneousController(p, [0.0, 0.0], solver_options=g.solver_options)
    solve = py.solver.backend.solve

    def fails_at_5(qp, *a, **k):
        res = solve(qp, *a, **k)
        if py.window.k == 5:
            return QPResult(np.full(len(qp.g), np.nan), np.zeros(len(qp.l)), "failed", 3, 0.0)
        return res

    py.solver.backend.solve = fails_at_5
    x = np.array([1.5, -1.0])
    for k in range(10):
        y = np.asarray(p.model.h(x), float).reshape(-1)
        plan_prev, u_prev = c.plan.copy(), c.last.u if k else np.zeros(1)
        up, uc = py.step(y), c.step(y)
        if k != 5:
            assert c.last.status == "ok" and c.last.faults == (), (k, c.last)
        elif soften:
            assert c.last.status == "softened" and c.last.faults == ("qp_failed", "softened")
            assert (py.last.status, py.last.faults) == (c.last.status, c.last.faults)
        else:
            assert (c.last.status, c.last.qp_status, c.last.faults) == \
                ("fallback", "failed", ("qp_failed",)), c.last
            np.testing.assert_array_equal(uc, py._clip_input(plan_prev[1], u_prev))
        if soften or k < 5:
            assert np.max(np.abs(uc - up)) <= TOL_DAQP_SOFT, (k, uc, up)
        x = np.asarray(p.model.F(x, up if soften else uc), float).reshape(-1)
