"""Arrival-cost updates: EKF recursion, adaptive forgetting with a dead zone, closed loop."""
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.arrival import update
from rtmhempc.sim import uniform_noise


def _linear(mode, **opt):
    m = rm.Model(lambda x, u: 1.1 * x + 0.5 * u, lambda x: 2.0 * x, 1, 1, 1, Ts=1.0,
                 continuous=False)
    return rm.Problem(m, 3, 3, 0.5, P0=2.0, Qe=4.0, Re=10.0, Qc=1.0, Rc=1.0, S=1.0,
                      arrival=mode, arrival_options=opt or None)


def test_ekf_step_is_the_kalman_recursion_on_a_linear_model():
    p = _linear("ekf")
    P, Q, R = 2.0, 0.25, 0.1
    Pi, info = update(p, np.array([[1 / P]]), np.array([0.3]), np.array([0.0]), np.array([0.7]),
                      np.array([True]), np.array([0.2]))
    Pp = P - P * 2 * (2 * P * 2 + R) ** -1 * 2 * P
    assert np.isclose(info["P"][0, 0], 1.1 ** 2 * Pp + Q)
    assert np.isclose(Pi[0, 0], 1 / (1.1 ** 2 * Pp + Q))
    # a missing measurement skips the measurement update
    _, info = update(p, np.array([[1 / P]]), np.array([0.3]), np.array([0.0]), np.array([np.nan]),
                     np.array([False]), np.array([0.2]))
    assert np.isclose(info["P"][0, 0], 1.1 ** 2 * P + Q)


def test_adaptive_dead_zone_forgetting_and_clipping():
    p = _linear("adaptive", lambda_min=0.25, dead_zone=2.0, p_min=0.3, p_max=5.0)
    args = (np.array([[0.5]]), np.array([0.3]), np.array([0.0]))
    _, quiet = update(p, *args, np.array([0.5]), np.array([True]), np.array([0.0]))
    assert quiet["lambda"] == 1.0 and quiet["rho"] <= 2.0
    _, loud = update(p, *args, np.array([40.0]), np.array([True]), np.array([0.0]))
    assert loud["lambda"] == 0.25 and loud["rho"] > 2.0
    assert loud["P"][0, 0] > quiet["P"][0, 0]
    assert 0.3 - 1e-12 <= loud["P"][0, 0] <= 5.0 + 1e-12
    _, mid = update(p, *args, np.array([6.0]), np.array([True]), np.array([0.0]))
    assert 0.25 < mid["lambda"] < 1 and np.isclose(mid["lambda"], 2.0 / mid["rho"])


def test_options_are_validated():
    with pytest.raises(ValueError, match="unknown option 'lam'"):
        _linear("adaptive", lam=0.3)
    with pytest.raises(ValueError, match="lambda_min"):
        _linear("adaptive", lambda_min=0.0)
    with pytest.raises(ValueError, match="only used with"):
        rm.examples.van_der_pol_problem(arrival="fixed", arrival_options={"p_min": 1.0})
    with pytest.raises(ValueError, match="Qe must be positive definite"):
        rm.examples.van_der_pol_problem(arrival="ekf", Qe=[1.0, 0.0])
    p = rm.examples.van_der_pol_problem(arrival="adaptive")
    assert p.arrival_options["lambda_min"] == 0.5 and p.replace(Nc=5).arrival == "adaptive"


def _run(C, mode, steps=60, **kw):
    # short window, confident and wrong prior: the fixed arrival cost keeps trusting it
    p = rm.examples.van_der_pol_problem(Ne=2, Nc=10, P0=1e-2, arrival=mode)
    ctrl = C(p, [0.0, 0.0], **kw)
    r = rm.closed_loop(ctrl, [1.5, -1.0], steps, w=uniform_noise(0, 0.25),
                       v=uniform_noise(0, 0.025), seed=0)
    return r, ctrl


@pytest.mark.parametrize("C", [rm.SimultaneousController, rm.IndependentController])
def test_adaptive_beats_fixed_with_short_window_and_wrong_prior(C):
    fixed, _ = _run(C, "fixed")
    ekf, _ = _run(C, "ekf")
    adap, ctrl = _run(C, "adaptive")
    assert adap.estimation_mse < 0.95 * fixed.estimation_mse
    assert ekf.estimation_mse < fixed.estimation_mse
    assert all(i.status == "ok" for i in adap.info)
    P = np.linalg.inv(ctrl.window.P_inv)
    assert np.all(np.linalg.eigvalsh(P) >= 1e-6 * (1 - 1e-9))
    assert not np.allclose(ctrl.window.P_inv, ctrl.problem.P0_inv)


def test_nlp_controller_updates_the_arrival_cost():
    fixed, _ = _run(rm.NLPController, "fixed", steps=25)
    adap, ctrl = _run(rm.NLPController, "adaptive", steps=25)
    assert adap.estimation_mse < fixed.estimation_mse
    assert not np.allclose(ctrl.window.P_inv, ctrl.problem.P0_inv)


def test_ltv_and_nlp_reach_the_same_arrival_weight():
    p = rm.examples.van_der_pol_problem(Ne=2, Nc=4, arrival="ekf")
    ltv = rm.SimultaneousController(p, [0.5, -0.5], sqp_iterations=30, sqp_tol=1e-11)
    nlp = rm.NLPController(p, [0.5, -0.5])
    x = np.array([1.0, -1.0])
    for _ in range(6):
        y = np.asarray(p.model.h(x)).ravel()
        u = ltv.step(y)
        nlp.step(y, u_applied=None)
        x = np.asarray(p.model.F(x, u)).ravel()
    assert np.allclose(ltv.window.P_inv, nlp.window.P_inv, rtol=1e-4)
    # and both moved: the EKF recursion ran (P0^-1 = 1e-5 I)
    assert np.abs(ltv.window.P_inv - p.P0_inv).max() > 1e3 * np.abs(p.P0_inv).max()
