"""Adversarial use, round 3 (issue 19): the Python side of each item; every test here failed on
the code before its fix (see the docstrings). The generated C is in test_adversarial3_c.py."""
import itertools

import numpy as np
import pytest

import rtmhempc as rm

OUTLIER_AT, STEPS, BOX = 60, 100, 5.0


def vdp_theta_model():
    """van der Pol with eps estimated (theta)."""
    def f(x, u, p, th):
        return [th[0] * (1 - x[1] ** 2) * x[0] - 2 * x[1] + u[0], 2 * x[0]]

    return rm.Model(f, lambda x, u, p, th: 0.5 * (x[0] + x[1]), 2, 1, 1, Ts=0.1, n_theta=1,
                    name="vdpth")


def sine_reference(k, Nc=10, amp=0.8, period=20, Ts=0.1):
    """x2 follows 0.8 sin(pi t) over k..k+Nc (x1 = x2' / 2), u_ref = 2 x2_ref."""
    w = 2 * np.pi / (period * Ts)
    t = (k + np.arange(Nc + 1)) * Ts
    x_ref = np.c_[amp * w * np.cos(w * t) / 2, amp * np.sin(w * t)]
    return x_ref, 2 * x_ref[:Nc, 1:2]


def estimation_problem(kind, arrival, Ne=10, Nc=10):
    """van der Pol (the example's weights and boxes, V box +-0.5) with eps estimated in [0, 3]
    (prior 0.5) or an input disturbance (offset_free="input")."""
    b = rm.examples.van_der_pol_problem(Ne=Ne, Nc=Nc)
    args = dict(P0=b.P0, Qe=b.Qe, Re=b.Re, Qc=b.Qc, Rc=b.Rc, S=b.S, x_bounds=b.x_bounds,
                u_bounds=b.u_bounds, du_bounds=b.du_bounds, arrival=arrival,
                v_bounds=(-0.5, 0.5))
    if kind == "theta":
        return rm.Problem(vdp_theta_model(), Ne, Nc, b.phi, theta_prior=[0.5], P0_theta=1.0,
                          theta_bounds=(0.0, 3.0), **args)
    return rm.Problem(rm.examples.van_der_pol_model(), Ne, Nc, b.phi, offset_free="input", **args)


def replay_outlier(ctrl, steps=STEPS, k_out=OUTLIER_AT, outlier=20.0):
    """Closed loop on the true van der Pol (eps = 1) following the sine, one measurement
    offset by ``outlier`` at ``k_out``. Returns (statuses, |x_hat - x|_inf, |x_hat|_inf)."""
    plant = rm.examples.van_der_pol_model(1.0)
    x = np.zeros(2)
    st, err, size = [], [], []
    for k in range(steps):
        y = float(plant.h(x)) + (outlier if k == k_out else 0.0)
        x_ref, u_ref = sine_reference(k)
        u = ctrl.step([y], x_ref=x_ref, u_ref=u_ref)
        st.append(ctrl.last.status)
        err.append(np.abs(ctrl.x_hat - x).max())
        size.append(np.abs(ctrl.x_hat).max())
        x = np.asarray(plant.F(x, u)).reshape(-1)
    return st, np.array(err), np.array(size)


def assert_recovers(st, err, size, Ne=10, within=5):
    """The estimate never leaves the state box; no fallback once the outlier has left the
    window plus ``within`` samples; the estimate tracks the plant at the end."""
    assert size.max() <= BOX + 1e-6, size.max()
    late = st[OUTLIER_AT + Ne + within:]
    assert "fallback" not in late, [OUTLIER_AT + Ne + within + i for i, s in enumerate(late)
                                    if s == "fallback"]
    assert err[-10:].max() < 1.5, err[-10:].max()


@pytest.mark.parametrize("kind, arrival, cls", list(itertools.product(
    ["theta", "offset"], ["fixed", "ekf", "adaptive"],
    [rm.IndependentController, rm.SimultaneousController])))
def test_outlier_recovery_every_estimation_mode(kind, arrival, cls):
    """Item 1: IndependentController estimating eps (arrival="fixed", V box +-0.5) fed one
    outlier of 20 at k = 60: the softened MHE pushed theta to its bound 3, where the RK4 rollout
    of the window diverges (H ~ 1e20, DAQP failed); the fallback took that rollout as the
    estimate (x_hat 1.6e13 against the box +-5) and the next nominal, so 23 of the 40 later
    steps fell back and x_hat never came back. Now a fallback's states are clipped into the
    box and from the second consecutive estimator fallback the arrival is re-anchored (theta
    and d back to their priors, P0): 3 fallbacks, then solved (measured)."""
    st, err, size = replay_outlier(cls(estimation_problem(kind, arrival), [0.0, 0.0]))
    assert_recovers(st, err, size)


def test_reanchor_reported_and_fallback_estimate_in_box():
    """Item 1: the re-anchoring step says so ("mhe_reanchored"), and every fallback estimate is
    inside the state box (it was the diverging rollout)."""
    c = rm.IndependentController(estimation_problem("theta", "fixed"), [0.0, 0.0])
    plant = rm.examples.van_der_pol_model(1.0)
    x, seen = np.zeros(2), []
    for k in range(80):
        y = float(plant.h(x)) + (20.0 if k == OUTLIER_AT else 0.0)
        u = c.step([y], x_ref=sine_reference(k)[0], u_ref=sine_reference(k)[1])
        if c.last.status == "fallback":
            assert np.abs(c.x_hat).max() <= BOX
        seen += list(c.last.faults)
        x = np.asarray(plant.F(x, u)).reshape(-1)
    assert "mhe_reanchored" in seen
    assert c.window.fails == 0
