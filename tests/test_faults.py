"""Fault injection (issue #7): every fault is handled, bounded and reported in ``ctrl.last``."""
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.controllers import SOFTEN_ON


def vdp(**kw):
    kw.setdefault("Ne", 6)
    kw.setdefault("Nc", 8)
    return rm.examples.van_der_pol_problem(**kw)


def vdp2_problem(Ne=6, Nc=8):
    """Van der Pol with both states measured (ny = 2), for per-channel dropouts."""
    def f(x, u):
        return [(1 - x[1] ** 2) * x[0] - 2 * x[1] + u[0], 2 * x[0]]

    m = rm.Model(f, lambda x: [x[0], x[1]], 2, 1, 2, Ts=0.1, name="vdp2")
    return rm.Problem(m, Ne, Nc, 0.85, P0=1e5, Qe=50.0, Re=150.0, Qc=200.0, Rc=1e-2, S=200.0,
                      x_bounds=(-5.0, 5.0), u_bounds=(-5.0, 5.0), du_bounds=(-2.0, 2.0))


def in_bounds(problem, u, u_prev, tol=1e-9):
    ub, db = problem.u_bounds, problem.du_bounds
    ok = np.all(np.isfinite(u))
    if ub is not None:
        ok &= np.all(u >= ub.lower - tol) and np.all(u <= ub.upper + tol)
    if db is not None:
        ok &= np.all(u - u_prev >= db.lower - tol) and np.all(u - u_prev <= db.upper + tol)
    return bool(ok)


def run(ctrl, plant, x0, steps, y_fault=None, u_plant=None, use_applied=False):
    """Closed loop with injected measurement faults / actuator faults; checks every input."""
    x = np.asarray(x0, float)
    u_prev = np.zeros(plant.nu)
    applied = None
    X, U, XH, infos = [x.copy()], [], [], []
    for k in range(steps):
        y = np.asarray(plant.h(x), float).reshape(-1)
        if y_fault is not None:
            y = y_fault(k, y)
        u = ctrl.step(y, u_applied=applied if use_applied else None)
        assert in_bounds(ctrl.problem, u, u_prev), (k, u, u_prev, ctrl.last)
        u_prev = u
        up = u if u_plant is None else u_plant(k, u)
        applied = up
        infos.append(ctrl.last)
        XH.append(ctrl.x_hat)
        U.append(u)
        x = np.asarray(plant.F(x, up), float).reshape(-1)
        X.append(x.copy())
    return np.array(X), np.array(U), np.array(XH), infos


def count(infos, fault):
    return sum(fault in i.faults for i in infos)


@pytest.mark.parametrize("cls", [rm.SimultaneousController, rm.IndependentController])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_measurement_dropped_and_counted(cls, bad):
    p = vdp()
    ctrl = cls(p, [0.0, 0.0])
    faulty = {5, 9, 10, 17}
    X, U, XH, infos = run(ctrl, p.model, [1.0, -0.5], 60,
                          y_fault=lambda k, y: np.full_like(y, bad) if k in faulty else y)
    assert count(infos, "measurement_nonfinite") == len(faulty)
    assert all(i.status == "ok" for i in infos)
    assert np.max(np.abs(X[-1])) < 0.05


def test_per_channel_dropout():
    p = vdp2_problem()
    ctrl = rm.SimultaneousController(p, [0.0, 0.0])

    def fault(k, y):
        y = y.copy()
        if k % 3 == 0:
            y[0] = np.nan          # channel 0 missing every third sample
        if 20 <= k < 30:
            y[1] = np.inf          # channel 1 out for 10 samples
        return y

    X, U, XH, infos = run(ctrl, p.model, [1.0, -0.5], 60, y_fault=fault)
    expected = sum(1 for k in range(60) if k % 3 == 0 or 20 <= k < 30)
    assert count(infos, "measurement_nonfinite") == expected
    assert np.max(np.abs(X[-1])) < 0.05
    assert np.max(np.abs(X[:-1] - XH)[5:]) < 0.5


@pytest.mark.parametrize("cls", [rm.SimultaneousController, rm.IndependentController])
def test_long_dropout_burst_then_recovery(cls):
    """50 consecutive NaN samples: open-loop prediction on the plan, then back to regulation."""
    p = vdp()
    ctrl = cls(p, [0.0, 0.0])
    burst = range(15, 65)
    X, U, XH, infos = run(ctrl, p.model, [1.5, -1.0], 120,
                          y_fault=lambda k, y: np.full_like(y, np.nan) if k in burst else y)
    assert count(infos, "measurement_nonfinite") == 50
    assert np.all(np.isfinite(XH))
    assert np.max(np.abs(X)) < 5.0                       # bounded through the burst
    assert np.max(np.abs(X[-20:])) < 0.05                # regulated after recovery
    assert np.max(np.abs(X[:-1][-20:] - XH[-20:])) < 0.1
    assert all(i.status == "ok" for i in infos[-20:])


@pytest.mark.parametrize("cls", [rm.SimultaneousController, rm.IndependentController])
def test_true_state_outside_X_softened(cls):
    """True state outside X with a V box: the hard QP is infeasible, the softened QP is used."""
    p = vdp(v_bounds=(-0.5, 0.5), x_bounds=(-1.0, 1.0))
    ctrl = cls(p, [0.0, 0.0])
    X, U, XH, infos = run(ctrl, p.model, [1.8, 1.8], 60)
    soft = [i for i in infos if i.status == "softened"]
    assert soft, [i.status for i in infos[:5]]
    assert all(i.violation > 0 and any(f.endswith("softened") for f in i.faults) for i in soft)
    assert all(any(f.endswith(("_infeasible", "_failed")) for f in i.faults) for i in soft)
    assert all(i.violation == 0.0 for i in infos if i.status == "ok")
    for i in infos:   # every non-ok step names its fault
        assert i.status == "ok" or any(f.startswith(("qp_", "mhe_", "mpc_")) for f in i.faults), i
    assert np.max(np.abs(X[-10:])) < 0.05
    assert all(i.status == "ok" for i in infos[-10:])


def test_soft_qp_not_used_when_feasible():
    """The feasible default path is untouched: the slack QP (set up at construction, so a
    softened step never pays for a set-up) is never solved."""
    p = vdp(v_bounds=(-0.5, 0.5))
    ctrl = rm.SimultaneousController(p, [0.0, 0.0])
    assert ctrl.solver.soft[1].solver is not None
    X, U, XH, infos = run(ctrl, p.model, [1.0, -0.5], 40)
    assert all(i.status == "ok" and i.violation == 0.0 and "softened" not in i.faults for i in infos)


def test_soft_qp_equals_hard_when_feasible():
    """The exact penalty: on a feasible QP the softened solution is the hard one."""
    from rtmhempc.worstcase import make_condenser
    from rtmhempc.qp import make_backend
    from rtmhempc.soft import SoftCondenser

    p = rm.examples.cubic_problem("S01", Ne=4, Nc=6)
    cond = make_condenser(p)
    ne = 3
    qp = cond.build(ne, np.array([0.3]), np.zeros((ne, 1)), np.zeros((6, 1)),
                    np.array([[0.3], [0.25], [0.2], [0.22]]), np.zeros((ne, 1)),
                    np.array([0.3]), p.P0_inv, np.zeros(1))
    tight = dict(eps_abs=1e-10, eps_rel=1e-10, max_iter=100000, polishing=True)
    hard = make_backend(cond, "osqp", tight).solve(qp)
    sc = SoftCondenser(cond)
    soft = make_backend(sc, "osqp", tight).solve(sc.soften(qp))
    z, viol = sc.split(soft.x)
    assert hard.status == soft.status == "solved"
    assert viol < 1e-6
    np.testing.assert_allclose(z, hard.x, atol=1e-5)


def test_outlier_bounded_effect():
    """A measurement far outside V: softened (Huber-rate V slack), bounded estimate, recovery."""
    p = vdp(v_bounds=(-0.5, 0.5))
    ctrl = rm.SimultaneousController(p, [0.0, 0.0])
    ref = rm.SimultaneousController(p, [0.0, 0.0])
    Xr, Ur, XHr, _ = run(ref, p.model, [1.0, -0.5], 80)
    X, U, XH, infos = run(ctrl, p.model, [1.0, -0.5], 80,
                          y_fault=lambda k, y: y + 1e3 if k == 30 else y)
    flagged = [i for i in infos if i.status != "ok"]
    assert flagged and all(i.k >= 30 for i in flagged)
    assert all(any(f.startswith("qp_") for f in i.faults) for i in flagged)
    assert np.max(np.abs(XH - XHr)) < 1.5                 # bounded by V/W/X, not by 1e3
    assert np.max(np.abs(X[-10:])) < 0.05


def test_huge_measurement_1e308_falls_back_bounded():
    p = vdp()
    ctrl = rm.SimultaneousController(p, [0.0, 0.0])
    X, U, XH, infos = run(ctrl, p.model, [1.0, -0.5], 60,
                          y_fault=lambda k, y: np.full_like(y, 1e308) if k == 10 else y)
    bad = [i for i in infos if i.status != "ok"]
    assert bad and all(any(f.startswith("qp_") for f in i.faults) for i in bad)
    assert np.all(np.isfinite(XH))
    assert np.max(np.abs(X[-10:])) < 0.05


def _set_cap(backend, n):
    if backend.name == "osqp":
        backend.solver.update_settings(max_iter=n)
    else:
        backend.solver.settings = {"iter_limit": n}


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_iteration_cap_fallback_and_recovery(solver):
    p = vdp()
    # the solver on every step (the unconstrained shortcut would skip the capped solves)
    ctrl = rm.SimultaneousController(p, [0.0, 0.0], solver=solver,
                                     solver_options={"unconstrained_first": False})
    plant = p.model
    x = np.array([1.0, -0.5])
    u_prev = np.zeros(1)
    statuses = []
    for k in range(50):
        if k in (10, 11, 12):
            _set_cap(ctrl.solver.backend, 1)
        elif k == 13:
            _set_cap(ctrl.solver.backend, 4000)
        u = ctrl.step(np.asarray(plant.h(x)).reshape(-1))
        assert in_bounds(p, u, u_prev)
        if k in (10, 11, 12):
            assert ctrl.last.status == "fallback"
            assert "qp_max_iter_reached" in ctrl.last.faults and "qp_inaccurate" in ctrl.last.faults
            np.testing.assert_allclose(u, ctrl._clip_input(u, u_prev))
        statuses.append(ctrl.last.status)
        u_prev = u
        x = np.asarray(plant.F(x, u)).reshape(-1)
    assert statuses[13] == "ok" and all(s == "ok" for s in statuses[13:])
    assert np.max(np.abs(x)) < 0.05


def test_numerical_failure_fallback(monkeypatch):
    """A solver that fails numerically (also on the softened QP): shifted plan, flagged."""
    from rtmhempc.qp import QPResult

    p = vdp()
    ctrl = rm.SimultaneousController(p, [0.0, 0.0])
    for _ in range(5):
        ctrl.step([0.3])
    plan = ctrl.plan
    u_prev = ctrl.last.u
    orig = type(ctrl.solver.backend).solve

    def broken(self, qp, x0=None, y0=None):
        return QPResult(np.full(len(qp.g), np.nan), np.zeros(len(qp.l)), "failed", 3, 0.0)

    monkeypatch.setattr(type(ctrl.solver.backend), "solve", broken)
    u = ctrl.step([0.3])
    assert "failed" in SOFTEN_ON
    assert ctrl.last.status == "fallback" and "qp_failed" in ctrl.last.faults
    np.testing.assert_allclose(u, ctrl._clip_input(plan[1], u_prev))
    assert np.all(np.isfinite(ctrl.x_hat))
    monkeypatch.setattr(type(ctrl.solver.backend), "solve", orig)
    ctrl.step([0.3])
    assert ctrl.last.status == "ok"


def test_actuator_not_following_u_applied():
    """The plant gets a different input (stuck gain and offset); with u_applied the (unbiased, phi = 1) MHE stays right."""
    p = vdp()
    sat = lambda k, u: 0.3 * u - 0.5 if 10 <= k < 40 else u  # noqa: E731  gain + offset fault
    errs = {}
    for use in (False, True):
        ctrl = rm.IndependentController(p, [0.0, 0.0])
        X, U, XH, infos = run(ctrl, p.model, [1.5, -1.0], 60, u_plant=sat, use_applied=use)
        errs[use] = np.max(np.abs(X[:-1] - XH)[10:45])
        assert np.max(np.abs(X[-5:])) < 0.1
    assert errs[True] < 0.02
    assert errs[True] < 0.5 * errs[False]


@pytest.mark.parametrize("factor", [0.8, 1.2])
def test_model_mismatch_vdp(factor):
    """Plant eps and input gain off by +-20 %: bounded, regulated near the origin."""
    p = vdp()
    eps = factor

    def f(x, u):
        return [eps * (1 - x[1] ** 2) * x[0] - 2 * x[1] + factor * u[0], 2 * x[0]]

    plant = rm.Model(f, lambda x: 0.5 * (x[0] + x[1]), 2, 1, 1, Ts=0.1)
    ctrl = rm.SimultaneousController(p, [0.0, 0.0])
    res = rm.sim.closed_loop(ctrl, [1.5, -1.0], 80, plant=plant)
    assert np.all(np.isfinite(res.u)) and np.max(np.abs(res.u)) <= 5.0 + 1e-9
    assert np.max(np.abs(res.x)) < 5.0
    assert np.max(np.abs(res.x[-10:])) < 0.1


@pytest.mark.parametrize("a", [0.8, 1.2])
def test_model_mismatch_cubic(a):
    p = rm.examples.cubic_problem("S01", Ne=5, Nc=10)
    ctrl = rm.SimultaneousController(p, [0.5])
    res = rm.sim.closed_loop(ctrl, [0.5], 60, plant=rm.examples.cubic_model(a=a))
    assert np.all(np.isfinite(res.u)) and np.max(np.abs(res.u)) <= 2.5 + 1e-9
    assert np.max(np.abs(res.x)) <= 0.8 + 1e-6
    assert np.max(np.abs(res.x[-10:])) < 0.05


def test_cubic_dropouts_and_outliers():
    p = rm.examples.cubic_problem("S01", Ne=5, Nc=10)
    ctrl = rm.SimultaneousController(p, [0.5])

    def fault(k, y):
        if 10 <= k < 20:
            return np.full_like(y, np.nan)
        if k == 25:
            return y + 100.0
        return y

    X, U, XH, infos = run(ctrl, p.model, [0.5], 60, y_fault=fault)
    assert count(infos, "measurement_nonfinite") == 10
    assert np.max(np.abs(X)) <= 0.8 + 1e-6
    assert np.max(np.abs(X[-10:])) < 0.05


@pytest.mark.parametrize("cls", [rm.SimultaneousController, rm.IndependentController])
def test_restart_mid_run(cls):
    """reset() with a new prior mid-run repeats a fresh controller exactly."""
    p = vdp()
    ctrl = cls(p, [0.0, 0.0])
    run(ctrl, p.model, [1.0, -0.5], 15, y_fault=lambda k, y: np.nan * y if k == 4 else y)
    ctrl.reset(x_prior=[0.4, 0.1], u_prev=[0.5])
    fresh = cls(p, [0.4, 0.1], u_prev=[0.5])
    for k in range(10):
        y = [0.3 * np.cos(0.2 * k)]
        np.testing.assert_allclose(ctrl.step(y), fresh.step(y), atol=1e-8)
        np.testing.assert_allclose(ctrl.x_hat, fresh.x_hat, atol=1e-8)
    assert ctrl.last.k == 9


def tank_problem():
    """dx/dt = -sqrt(x) + u in [0, 10]: not differentiable at the state bound x = 0."""
    import casadi as ca
    m = rm.Model(lambda x, u: -ca.sqrt(x) + u, lambda x: x, 1, 1, 1, Ts=0.1, name="tank")
    return rm.Problem(m, 5, 5, 0.5, P0=1.0, Qe=1.0, Re=1.0, Qc=1.0, Rc=1.0, S=1.0,
                      x_bounds=(0.0, 10.0), u_bounds=(0.0, 5.0), x_ref=1.0, u_ref=1.0)


@pytest.mark.parametrize("cls, name", [(rm.SimultaneousController, "relinearised"),
                                       (rm.IndependentController, "mhe_relinearised"),
                                       (rm.IndependentController, "mpc_relinearised")])
def test_relinearised_fault_names(cls, name):
    """docs/reliability.md: five y = -1 clip the estimate onto sqrt(0); the QP built there is not
    finite, the step re-linearises at the last good nominal and says so (measured: the
    simultaneous step at k = 6, the independent MPC at k = 2 and its MHE at k = 7)."""
    p = tank_problem()
    c = cls(p, [2.0])
    x, seen = np.array([2.0]), []
    for k in range(80):
        y = np.array([-1.0]) if k < 5 else np.asarray(p.model.h(x)).reshape(-1)
        u = c.step(y)
        seen.append(c.last.faults)
        assert c.last.status != "fallback" or name not in c.last.faults
        x = np.clip(np.asarray(p.model.F(x, u)).reshape(-1), 0.0, 10.0)
    hits = [k for k, f in enumerate(seen) if name in f]
    assert hits and hits[0] < 10, seen
    assert all(not f for f in seen[-10:]), seen[-10:]            # recovered: clean steps
    assert abs(c.x_hat[0] - 1.0) < 0.05


@pytest.mark.parametrize("bad", [np.inf, np.nan])
def test_nonfinite_solution_claimed_solved_is_a_failed_qp(bad):
    """docs/reliability.md: a solution with non-finite entries from a back end that claims
    success ("solved") is a failed QP (qp_failed: the softened QP, else the fallback), never an
    "ok" step; x_hat stays finite and the next steps are clean."""
    from rtmhempc.qp import QPResult

    p = vdp(Ne=4, Nc=5)
    c = rm.SimultaneousController(p, [0.0, 0.0])
    solve, calls = c.solver.backend.solve, []

    def bad_once(qp, *a, **k):
        res = solve(qp, *a, **k)
        calls.append(1)
        return QPResult(np.full(len(qp.g), bad), res.y, "solved", 1, 0.0) \
            if len(calls) == 4 else res

    c.solver.backend.solve = bad_once
    faults, status, u_prev = [], [], np.zeros(1)
    for k in range(10):
        u = c.step([0.1])
        faults.append(c.last.faults)
        status.append(c.last.status)
        assert in_bounds(p, u, u_prev) and np.all(np.isfinite(c.x_hat)), (k, u, c.x_hat)
        u_prev = u
    hit = [k for k, f in enumerate(faults) if "qp_failed" in f]
    assert len(calls) >= 4 and len(hit) == 1 and status[hit[0]] != "ok", (faults, status)
    assert not any("nominal_nonfinite" in f for f in faults), faults
    assert all(not f for f in faults[hit[0] + 1:]), faults


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_softened_workspace_set_up_at_construction(solver):
    """docs/reliability.md: the softened QP's workspace is set up with the hard one when the
    controller is constructed (and at reset()), not at the first softened step."""
    p = vdp(v_bounds=(-0.5, 0.5))
    c = rm.SimultaneousController(p, [0.0, 0.0], solver=solver)
    assert c.solver.soft is not None
    sc, backend = c.solver.soft
    assert backend.solver is not None                      # prepared before any step
    for k in range(6):
        c.step([50.0] if k == 3 else [0.1])                # an outlier: a softened step
        if k == 3:
            assert c.last.status == "softened", c.last
    assert c.solver.soft[1] is backend and backend.solver is not None   # the same workspace
    c.reset()
    assert c.solver.soft is not None and c.solver.soft[1].solver is not None
