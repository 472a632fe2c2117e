"""Adversarial use of the Python controllers (issue 12, items 6-14), each found by trying to break
them; every test here failed on the code before its fix (see the docstrings)."""
import copy
import pickle
import threading

import casadi as ca
import numpy as np
import pytest

import rtmhempc as rm


def tank_model(Ts=0.1):
    """dx/dt = -sqrt(x) + u: not differentiable at the bound x = 0."""
    return rm.Model(lambda x, u: -ca.sqrt(x) + u, lambda x: x, 1, 1, 1, Ts=Ts, name="tank")


def tank(**kw):
    args = dict(P0=1.0, Qe=1.0, Re=1.0, Qc=1.0, Rc=1.0, S=1.0, x_bounds=(0.0, 10.0),
                u_bounds=(0.0, 5.0), x_ref=1.0, u_ref=1.0)
    args.update(kw)
    return rm.Problem(tank_model(), 5, 5, 0.5, **args)


def vdp(**kw):
    return rm.examples.van_der_pol_problem(**{"Ne": 4, "Nc": 5, **kw})


def run(ctrl, model, steps, x0, y_of=None, plant_box=None):
    """Closed loop; returns (inputs, estimates, statuses)."""
    x = np.asarray(x0, float)
    U, Xh, st = [], [], []
    for k in range(steps):
        y = np.asarray(model.h(x), float).reshape(-1)
        if y_of is not None:
            y = y_of(k, y)
        u = ctrl.step(y)
        U.append(u)
        Xh.append(ctrl.x_hat)
        st.append(ctrl.last.status)
        x = np.asarray(model.F(x, u), float).reshape(-1)
        if plant_box is not None:
            x = np.clip(x, *plant_box)
    return np.array(U), np.array(Xh), st


# -- item 6 ---------------------------------------------------------------------------------
@pytest.mark.parametrize("arrival", ["fixed", "ekf"])
def test_independent_ne0_runs_and_equals_simultaneous_estimate(arrival):
    """Item 6: IndependentController with Ne = 0 raised IndexError (X[shift]) on every step. With
    Ne = 0 its MHE is a filter whose next prior is F(x_hat, u_k): the closed loop regulates."""
    p = vdp(Ne=0, arrival=arrival)
    c = rm.IndependentController(p, [0.0, 0.0])
    U, Xh, st = run(c, p.model, 60, [1.0, -0.5])
    assert set(st) == {"ok"}
    assert np.all(np.isfinite(Xh)) and np.all(np.abs(U) <= 5 + 1e-9)
    if arrival == "ekf":   # a one-sample MHE is a filter: with the EKF weight it regulates
        assert np.abs(Xh[-1]).max() < 1e-3
    # the prior of the next step is the model's prediction from the estimate with u_k
    np.testing.assert_allclose(c.window.prior, np.asarray(p.model.F(Xh[-1], U[-1])).ravel(),
                               atol=1e-12)


# -- item 7 ---------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", [rm.SimultaneousController, rm.IndependentController])
def test_worst_case_nonfinite_nominal_is_a_fault_not_a_crash(cls):
    """Item 7: worst_case with a nominal at sqrt(0): AttributeError 'box_lo' (Simultaneous),
    LinAlgError from the concavity check (Independent), on every step."""
    p = tank(disturbance="worst_case", Qwc=1e3)
    c = cls(p, [2.0])
    for k in range(8):
        u = c.step([-1.0])
        assert np.all(np.isfinite(u)) and 0 <= u[0] <= 5
        assert c.last.status in ("ok", "softened", "fallback")
    _, _, st = run(c, p.model, 60, [1.0], plant_box=(0, 10))
    assert st[-20:].count("ok") == 20


def test_worst_case_reference_not_differentiable_refused():
    """Item 7 (its reference): Qwc checked at x_ref = 0 of the tank raised LinAlgError."""
    with pytest.raises(ValueError, match="x_ref.*not finite|not finite.*x_ref"):
        tank(disturbance="worst_case", Qwc=1e3, x_ref=0.0, u_ref=0.0)


# -- item 8 ---------------------------------------------------------------------------------
class Boom(KeyboardInterrupt):
    pass


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_step_is_transactional(solver):
    """Item 8: an exception inside step() left y pushed and k not advanced; the retry pushed it
    again and the inputs then differed from a clean controller's by up to 0.13."""
    p = vdp()
    clean = rm.SimultaneousController(p, [0.0, 0.0], solver=solver)
    hit = rm.SimultaneousController(p, [0.0, 0.0], solver=solver)
    Y = [0.2, 0.1, 0.05, 0.0, -0.02, 0.03, 0.1, 0.0, 0.0, 0.01]
    real = hit.solver.cond.build
    calls = {"n": 0}

    def interrupted(*a, **k):
        calls["n"] += 1
        qp = real(*a, **k)
        if calls["n"] in (4, 7):               # after the work, before the step ends
            raise Boom()
        return qp

    hit.solver.cond.build = interrupted
    for k, y in enumerate(Y):
        uc = clean.step([y])
        try:
            uh = hit.step([y])
        except Boom:
            assert hit.window.k == k and len(hit.window.Y) == min(k, p.Ne + 1)
            uh = hit.step([y])                # the retry sees the controller as before
        if solver == "daqp":                  # DAQP keeps no state between solves: bit for bit
            assert uh.tobytes() == uc.tobytes(), k
        else:                                 # OSQP's step size adapted during the lost solve
            np.testing.assert_allclose(uh, uc, atol=1e-7)
        np.testing.assert_array_equal(np.array(hit.window.Y), np.array(clean.window.Y))
    assert hit.last.k == clean.last.k == len(Y) - 1


def test_refused_argument_changes_nothing():
    """Item 8: a refused call (bad u_applied, bad reset argument) leaves the state as it was."""
    p = vdp()
    c = rm.SimultaneousController(p, [0.0, 0.0])
    c.step([0.1])
    before = (c.window.k, c.x_hat.tobytes(), len(c.window.Y))
    with pytest.raises(ValueError):
        c.step([0.1], u_applied=[np.nan])
    with pytest.raises(ValueError):
        c.reset([0.0, 0.0], u_prev=[99.0])
    assert (c.window.k, c.x_hat.tobytes(), len(c.window.Y)) == before


# -- item 9 ---------------------------------------------------------------------------------
@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_recovers_when_repaired_nominal_is_not_differentiable(solver):
    """Item 9: five y = -1 clip the estimate onto x = 0 (dF/dx = -inf); then 188 of 200 steps fell
    back and x_hat stayed 0 while x = 1.13. The step re-linearises at the last nominal that gave a
    finite QP."""
    p = tank()
    c = rm.SimultaneousController(p, [2.0], solver=solver)
    U, Xh, st = run(c, p.model, 200, [2.0], y_of=lambda k, y: np.array([-1.0]) if k < 5 else y,
                    plant_box=(0, 10))
    assert st.count("fallback") <= 2, st.count("fallback")
    assert abs(Xh[-1, 0] - 1.0) < 0.05


# -- item 10 --------------------------------------------------------------------------------
@pytest.mark.parametrize("arrival", ["fixed", "ekf"])
@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_reset_after_softened_steps_is_fresh(arrival, solver):
    """Item 10: reset() after a softened step was not a fresh controller (max |du| 0.77; 5e-5 with
    arrival='ekf'): the softened workspace kept its state."""
    p = vdp(v_bounds=(-0.5, 0.5), arrival=arrival)
    outlier = lambda k, y: y + 50.0 if k % 6 == 2 else y  # noqa: E731
    used = rm.SimultaneousController(p, [0.0, 0.0], solver=solver)
    _, _, st = run(used, p.model, 25, [1.5, -1.0], y_of=outlier)
    assert "softened" in st
    used.reset()
    fresh = rm.SimultaneousController(p, [0.0, 0.0], solver=solver)
    Ua, Xa, sa = run(used, p.model, 40, [1.5, -1.0], y_of=outlier)
    Ub, Xb, sb = run(fresh, p.model, 40, [1.5, -1.0], y_of=outlier)
    assert "softened" in sa and sa == sb
    assert Ua.tobytes() == Ub.tobytes() and Xa.tobytes() == Xb.tobytes()


# -- item 11 --------------------------------------------------------------------------------
def stiff_model(substeps=1):
    """First-order lag tau = 0.01 s on an integrator, Ts = 0.1 s: one RK4 step amplifies 291x."""
    return rm.Model(lambda x, u: [x[1], (u[0] - x[1]) / 0.01], lambda x: x[0], 2, 1, 1, Ts=0.1,
                    substeps=substeps)


def stiff_problem(substeps=1):
    return rm.Problem(stiff_model(substeps), 3, 5, 0.5, P0=1.0, Qe=1.0, Re=1.0, Qc=1.0, Rc=1.0,
                      S=1.0, u_bounds=(-1, 1))


@pytest.mark.parametrize("make", [
    lambda: (tank(), [0.0], "not finite"),
    lambda: (rm.Problem(rm.Model(lambda x, u: [-x[0] + u[0], -x[1]],
                                 lambda x: ca.sqrt(x[0] ** 2 + x[1] ** 2), 2, 1, 1, Ts=0.1),
                        2, 3, 0.5, P0=1.0, Qe=1.0, Re=1.0, Qc=1.0, Rc=1.0, S=1.0),
             [0.0, 0.0], "dh/dx is not finite"),
    lambda: (rm.Problem(rm.Model(lambda x, u: -x + u, lambda x: x, 1, 1, 1, Ts=1e300), 2, 3, 0.5,
                        P0=1.0, Qe=1.0, Re=1.0, Qc=1.0, Rc=1.0, S=1.0), [0.0], "Ts=1e\\+300"),
])
@pytest.mark.parametrize("cls", [rm.SimultaneousController, rm.IndependentController,
                                 rm.NLPController])
def test_nonfinite_first_qp_refused(make, cls):
    """Item 11: a non-finite first QP gave a bare OSQPException: 4 (and "non-convex" on stderr):
    tank with prior 0, h = sqrt(x0^2 + x1^2) at (0, 0), Ts = 1e300."""
    p, x0, msg = make()
    with pytest.raises(ValueError, match=msg):
        cls(p, x0)


@pytest.mark.parametrize("cls", [rm.SimultaneousController, rm.IndependentController,
                                 rm.NLPController])
def test_unstable_rk4_refused_with_substeps(cls):
    """Item 11: the stiff lag with substeps=1 built silently and diverged (NLPController too); the
    error names the RK4 gain and the substeps that make the step stable."""
    with pytest.raises(ValueError, match=r"RK4 .*unstable.*substeps=4\b"):
        cls(stiff_problem(1), [0.0, 0.0])
    c = cls(stiff_problem(4), [0.0, 0.0])
    u = c.step([0.5])
    assert np.all(np.isfinite(u))


# -- item 12 --------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, exc, msg", [
    (dict(du_bounds=(0.5, 1.0)), ValueError, "du_bounds.*0"),
    (dict(du_bounds=(-1.0, -0.2)), ValueError, "du_bounds.*0"),
    (dict(Qc=1e300), ValueError, "Qc"),
    (dict(Re=1e300), ValueError, "Re"),
])
def test_problem_refuses_unusable_input(kw, exc, msg):
    """Item 12: du_bounds excluding 0 (27/30 fallback, dU violated by 0.5) and weights of 1e300
    (9/10 fallback) were accepted."""
    with pytest.raises(exc, match=msg):
        vdp(**kw)


@pytest.mark.parametrize("kw, exc, msg", [
    (dict(u_prev=[9.0]), ValueError, "u_prev.*outside u_bounds"),
    (dict(solver="osqp", solver_options=dict(eps_abs=-1)), ValueError, "solver_options.*eps_abs"),
    (dict(solver="osqp", solver_options=dict(rho=0)), ValueError, "solver_options.*rho"),
    (dict(sqp_tol="a"), TypeError, "sqp_tol"),
])
def test_controller_refuses_unusable_input(kw, exc, msg):
    """Item 12: u_prev outside U (dU violated by 3.0), OSQP settings it rejects (bare
    OSQPException: 2), sqp_tol='a' (a TypeError not naming it)."""
    p = vdp()
    with pytest.raises(exc, match=msg):
        rm.SimultaneousController(p, [0.0, 0.0], **kw)


def test_singular_condensed_hessian_refused():
    """Item 12: Rc = 0 with nothing else weighting the inputs (Qc = S = 0 on the input path):
    the condensed Hessian is singular."""
    p = vdp(Rc=0.0, Qc=0.0, S=0.0)
    for cls in (rm.SimultaneousController, rm.IndependentController):
        with pytest.raises(ValueError, match="Hessian .*singular"):
            cls(p, [0.0, 0.0])


# -- item 13 --------------------------------------------------------------------------------
@pytest.mark.parametrize("solver, options", [("daqp", None), ("osqp", dict(scaling=10))])
def test_measurement_outside_state_box_no_repeated_fallback(solver, options):
    """Item 13: cart-pole with |theta| <= 1 fed y = (0, 1.5): repeated fallback (OSQP at its cap:
    the QP is feasible but cond(H) ~ 6e9) rather than a solved QP. DAQP (the default) solves every
    step; OSQP needs its full equilibration on this problem (with the project's 2 Ruiz passes
    8 of 40 steps still reach the cap, docs/reliability.md)."""
    p = rm.examples.cart_pole_problem(x_bounds=([-1.5, -1.0, -3.0, -6.0], [1.5, 1.0, 3.0, 6.0]))
    c = rm.SimultaneousController(p, np.zeros(4), solver=solver, solver_options=options)
    st = []
    for k in range(40):
        u = c.step([0.0, 1.5])
        assert np.all(np.isfinite(u)) and abs(u[0]) <= 10 + 1e-9
        st.append(c.last.status)
    assert st.count("fallback") == 0, st
    assert abs(c.x_hat[1]) <= 1.0 + 1e-4       # the box, to the solvers' tolerance


# -- item 14 --------------------------------------------------------------------------------
def test_concurrent_steps_refused_not_corrupting():
    """Item 14: two threads on one controller corrupted it (198 reshape errors, then k = 202).
    A step entered while another runs raises RuntimeError; the controller stays consistent."""
    p = vdp()
    c = rm.SimultaneousController(p, [0.0, 0.0])
    errors, done = [], []
    barrier = threading.Barrier(2)

    def worker():
        barrier.wait()
        for _ in range(100):
            try:
                c.step([0.1])
                done.append(1)
            except Exception as exc:  # noqa: BLE001 - checked in the main thread below
                errors.append(exc)

    ts = [threading.Thread(target=worker) for _ in range(2)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    # every error a refusal naming the cause (asserted here: an assert in a worker only warns)
    assert all(isinstance(e, RuntimeError) and "another thread" in str(e) for e in errors), errors
    assert len(done) + len(errors) == 200
    assert c.window.k == len(done) and c.last.k == len(done) - 1
    assert len(c.window.Y) == min(len(done), p.Ne + 1)
    # a step entered while one is surely running (held inside it) is refused, deterministically
    inside, release, out = threading.Event(), threading.Event(), []
    save = c._save

    def held_save():
        inside.set()
        release.wait(10)
        return save()

    c._save = held_save
    t = threading.Thread(target=lambda: out.append(c.step([0.1])))
    t.start()
    assert inside.wait(10)
    with pytest.raises(RuntimeError, match="another thread"):
        c.step([0.1])
    release.set()
    t.join()
    assert len(out) == 1 and c.window.k == len(done) + 1


@pytest.mark.parametrize("cls", [rm.SimultaneousController, rm.IndependentController])
def test_pickle_and_deepcopy(cls):
    """Item 14: pickle/deepcopy failed with CasADi's message. A controller before its first step is
    rebuilt from its constructor arguments (same outputs); a running one refuses with a TypeError
    that says to build it inside the worker."""
    p = vdp()
    c = cls(p, [0.3, 0.0])
    c2 = pickle.loads(pickle.dumps(c))
    c3 = copy.deepcopy(c)
    Y = [0.2, 0.1, 0.0, -0.1, 0.05]
    outs = [[ctrl.step([y]).tobytes() for y in Y] for ctrl in (c, c2, c3)]
    assert outs[0] == outs[1] == outs[2]
    with pytest.raises(TypeError, match="inside the worker"):
        pickle.dumps(c)
    with pytest.raises(TypeError, match="inside the worker"):
        copy.deepcopy(c)
    p2 = pickle.loads(pickle.dumps(p))           # the Problem (and its Model) pickle
    np.testing.assert_allclose(np.asarray(p2.model.F([1.0, 2.0], [0.5])),
                               np.asarray(p.model.F([1.0, 2.0], [0.5])), rtol=0, atol=0)


def test_independent_mhe_without_rows_daqp():
    """Found by the drawn property tests: an MHE QP without constraint rows (no state, W or V
    bounds) made DAQP's dual warm start index an empty dual vector (IndexError at step 1)."""
    p = vdp(Ne=1, Nc=3, x_bounds=None)
    c = rm.IndependentController(p, [0.0, 0.0])
    for y in (18.0, 0.0, 0.1):
        u = c.step([y])
        assert np.all(np.isfinite(u)) and c.last.status in ("ok", "softened", "fallback")
