"""Late and multi-rate measurements (issue 20 items 3-4): step(..., y_late={d: y_(k-d)}) puts a
measurement that arrives d samples after its sample time into the window at its own time, in the
Estimator and both output-feedback controllers; per-output sampling is a NaN pattern."""
import numpy as np
import pytest

import rtmhempc as rm


def _linear_problem(Ne=10, Nc=0):
    A, B = np.array([[1.0, 0.1], [-0.2, 0.95]]), np.array([[0.0], [0.1]])
    m = rm.Model(lambda x, u: A @ x + B @ u, lambda x: x[0], 2, 1, 1, Ts=0.1, continuous=False,
                 name="lin")
    kw = dict(Qc=1.0, Rc=0.1, S=1.0) if Nc else {}
    return rm.Problem(m, Ne, Nc, 1.0 if Nc == 0 else 0.5, P0=1.0, Qe=100.0, Re=400.0, **kw)


def _linear_data(p, steps, seed=0):
    rng = np.random.default_rng(seed)
    U = np.sin(0.3 * np.arange(steps))[:, None]
    X = np.zeros((steps, 2))
    X[0] = [1.0, -0.5]
    for k in range(1, steps):
        X[k] = np.asarray(p.model.F(X[k - 1], U[k - 1])).ravel() + 0.01 * rng.standard_normal(2)
    Y = X[:, :1] + 0.05 * rng.standard_normal((steps, 1))
    return X, Y, U


@pytest.mark.parametrize("kind", ["estimator", "independent"])
def test_late_measurement_gives_the_on_time_estimate_once_in_the_window(kind):
    """Linear plant, window from sample 0 (k <= Ne): y_3 given at k = 5 (d = 2) instead of k = 3.
    From k = 5 on the window holds the same data, so the estimate equals the on-time one (to
    1e-10, the QP is strictly convex); over 20 noise realisations, dropping y_3 gives a larger
    mean error at k = 5..10 than receiving it late."""
    p = _linear_problem(Ne=10, Nc=5 if kind == "independent" else 0)
    make = (lambda: rm.Estimator(p, [0.0, 0.0])) if kind == "estimator" else \
        (lambda: rm.IndependentController(p, [0.0, 0.0]))

    def run(mode, Y, U):
        c, out = make(), []
        for k in range(11):
            y = Y[k] if (k != 3 or mode == "on") else [np.nan]
            late = {2: Y[3]} if (k == 5 and mode == "late") else None
            c.step(y, None if k == 0 else U[k - 1], y_late=late)
            out.append(c.x_hat)
        return np.array(out)

    err = {"late": 0.0, "drop": 0.0}
    for seed in range(20 if kind == "estimator" else 1):
        X, Y, U = _linear_data(p, 11, seed)
        on, late = run("on", Y, U), run("late", Y, U)
        np.testing.assert_allclose(late[5:], on[5:], atol=1e-10, rtol=0)
        assert np.abs(late[3:5] - on[3:5]).max() > 1e-6      # before it arrives: not known
        err["late"] += np.abs(late[5:] - X[5:]).sum()
        err["drop"] += np.abs(run("drop", Y, U)[5:] - X[5:]).sum()
    if kind == "estimator":
        assert err["late"] < err["drop"]


def _vdp_run(mode, steps=150, d=2):
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=0, phi=1.0)
    m, rng = p.model, np.random.default_rng(0)
    X = np.zeros((steps, 2))
    X[0] = [1.5, -1.0]
    for k in range(1, steps):
        X[k] = np.asarray(m.F(X[k - 1], [0.0])).ravel() + 0.005 * rng.uniform(-1, 1, 2)
    Y = np.array([np.asarray(m.h(x)).ravel() for x in X]) + 0.02 * rng.uniform(-1, 1, (steps, 1))
    est, XH = rm.Estimator(p, [0.0, 0.0]), []
    for k in range(steps):
        if mode == "on":
            XH.append(est.step(Y[k]))
        else:
            late = {d: Y[k - d]} if (mode == "late" and k >= d) else None
            XH.append(est.step([np.nan], y_late=late))
    return float(np.mean((np.array(XH)[20:] - X[20:]) ** 2))


def test_vdp_every_measurement_two_samples_late():
    """van der Pol, every measurement 2 samples late: estimation MSE (k >= 20) <= 2x the on-time
    one and >= 5x better than dropping them. Measured: on time 2.1e-4, late 3.6e-4 (1.7x),
    dropped 2.0 (5600x worse)."""
    on, late, drop = _vdp_run("on"), _vdp_run("late"), _vdp_run("drop")
    assert late <= 2 * on
    assert drop >= 5 * late


def test_simultaneous_controller_takes_late_measurements():
    """The simultaneous controller with every measurement 1 sample late (vdp, noise-free,
    from (1.5, -1)): regulated (|x| < 0.01 after 80 steps), x_hat MSE (k >= 10) >= 10x better
    than dropping them (measured: on time 1.9e-3, late 0.11, dropped 4.0: the control cost pulls
    the estimate while y_k is missing, phi = 0.85)."""
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10)

    def run(mode):
        c, x, Y, err = rm.SimultaneousController(p, [0.0, 0.0]), np.array([1.5, -1.0]), [], []
        for k in range(80):
            Y.append(np.asarray(p.model.h(x)).ravel())
            late = {1: Y[k - 1]} if mode == "late" and k else None
            u = c.step(Y[k] if mode == "on" else [np.nan], y_late=late)
            err.append(np.sum((c.x_hat - x) ** 2))
            x = np.asarray(p.model.F(x, u)).ravel()
        return np.mean(err[10:]), x

    (e_late, x_late), (e_drop, _) = run("late"), run("drop")
    assert 10 * e_late <= e_drop and np.abs(x_late).max() < 0.01


def test_late_measurement_fills_missing_entries_only():
    """Two outputs: a late value fills the entries of its sample that were missing; entries that
    were measured are kept; NaN entries of the late value stay missing: from its arrival the
    estimate equals the run where that sample had exactly the resulting entries (SQP iterated to
    convergence: the nonlinear plant's QPs are linearised at different nominals before)."""
    X, Y = rm.examples.batch_reactor_data(12, seed=2, analyser=True)
    p, _, xp = rm.examples.batch_reactor_case(analyser=True)
    kw = dict(sqp_iterations=30, sqp_tol=1e-13)
    ref, late = rm.Estimator(p, xp, **kw), rm.Estimator(p, xp, **kw)
    for k, y in enumerate(Y):
        y_on, y_now, y_late = y.copy(), y.copy(), None
        if k == 4:
            y_on[1] = np.nan                           # the analyser's value never comes
            y_now[:] = np.nan                          # nothing on time ...
        if k == 6:                                     # ... the pressure of k = 4 comes late,
            y_late = {2: [Y[4, 0], np.nan]}            # the analyser's stays missing
        if k == 7:
            y_late = {3: [Y[4, 0] + 100.0, np.nan]}    # measured by now: kept
        a, b = late.step(y_now, y_late=y_late), ref.step(y_on)
        if k >= 6:
            np.testing.assert_allclose(a, b, atol=1e-7, err_msg=f"step {k}")
        elif k in (4, 5):
            assert np.abs(a - b).max() > 1e-6


def test_late_measurement_errors_change_nothing():
    p, _, xp = rm.examples.batch_reactor_case()
    est = rm.Estimator(p, xp)
    est.step([30.0])
    before = (est.x_hat, list(est.window.Y), est.window.k)
    for bad, exc, match in [({0: [1.0]}, ValueError, "must be >= 1"),
                            ({11: [1.0]}, ValueError, "older than the estimation window"),
                            ({3: [1.0]}, ValueError, "before sample 0"),
                            ({1: [1.0, 2.0]}, ValueError, r"y_late\[1\] has 2 entries"),
                            ({1.5: [1.0]}, TypeError, "must be an integer"),
                            ([(1, [1.0])], TypeError, "must be a dict")]:
        with pytest.raises(exc, match=match):
            est.step([31.0], y_late=bad)
        assert (est.x_hat.tolist(), est.window.k) == (before[0].tolist(), before[2])
        assert [y.tolist() for y in est.window.Y] == [y.tolist() for y in before[1]]
    c = rm.SimultaneousController(rm.examples.van_der_pol_problem(Ne=4, Nc=4), [0.0, 0.0])
    c.step([0.1])
    with pytest.raises(ValueError, match="older than the estimation window"):
        c.step([0.1], y_late={5: [0.1]})
    assert c.window.k == 1


def test_multi_rate_fast_and_slow_sensor():
    """A fast pressure sensor every sample and a slow analyser every 4th (NaN in between): the
    analyser improves the estimate (mean |e|, k >= 20: 0.0057 -> 0.0049), and the analyser 2
    samples late (y_late) is as good as on time to 10 %."""
    X, Y = rm.examples.batch_reactor_data(80, seed=0, analyser=True)
    p, _, xp = rm.examples.batch_reactor_case(analyser=True)

    def run(slow, delay=0):
        est, XH = rm.Estimator(p, xp), []
        for k, y in enumerate(Y):
            sampled = slow and k % 4 == 0
            y_now = np.array([y[0], y[1] if sampled and not delay else np.nan])
            j = k - delay
            late = {delay: [np.nan, Y[j, 1]]} if (delay and slow and j >= 0 and j % 4 == 0) else None
            XH.append(est.step(y_now, y_late=late))
        return np.abs(np.array(XH) - X)[20:].mean()

    fast, both, both_late = run(False), run(True), run(True, delay=2)
    assert both < 0.9 * fast
    assert both_late <= 1.1 * both
