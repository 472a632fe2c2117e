"""Late and multi-rate measurements in the generated C (issue 20 items 3-4):
<prefix>add_late_measurement(d, y) before the step is step(..., y_late={d: y}) of the Python twin;
a periodic per-output NaN pattern (a fast and a slow sensor) runs the same in C and Python."""
import ctypes

import numpy as np
import pytest

import rtmhempc as rm


def test_estimator_multi_rate_and_late_c_equals_python(tmp_path):
    """Batch reactor, pressure every sample, analyser every 4th sample and 2 samples late: C =
    Python to 1e-9 over 80 steps (double); the C refuses a delay outside 1..Ne (BAD_ARGUMENT)."""
    X, Y = rm.examples.batch_reactor_data(80, seed=0, analyser=True)
    p, _, xp = rm.examples.batch_reactor_case(analyser=True)
    g = rm.codegen.generate(p, tmp_path / "gen", prefix="brl_", x_prior=xp, verbose=False)
    c = g.build(build_dir=tmp_path / "build")
    py = rm.Estimator(p, xp, solver_options=g.solver_options)
    for k, y in enumerate(Y):
        y_now = np.array([y[0], np.nan])
        late = {2: [np.nan, Y[k - 2, 1]]} if k >= 2 and (k - 2) % 4 == 0 else None
        np.testing.assert_allclose(c.step(y_now, y_late=late), py.step(y_now, y_late=late),
                                   atol=1e-9, rtol=0, err_msg=f"step {k}")
        assert c.last.faults == py.last.faults == ("measurement_nonfinite",)
    assert np.abs(py.x_hat - X[-1]).max() < 0.02
    yv = np.zeros(2)
    ptr = yv.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    for d in (0, p.Ne + 1):
        assert c._f["add_late_measurement"](d, ptr) == 2
    with pytest.raises(ValueError, match="older than the estimation window"):
        c.step(Y[0], y_late={p.Ne + 1: Y[0]})


@pytest.mark.parametrize("scheme", ["simultaneous", "independent"])
def test_controllers_late_c_equals_python(tmp_path, scheme):
    """van der Pol closed loop, every measurement 1 sample late and every 5th one 3 samples late
    (on-time value NaN): C = Python to 1e-9 in u and x_hat over 80 steps."""
    p = rm.examples.van_der_pol_problem(Ne=6, Nc=8)
    g = rm.codegen.generate(p, tmp_path / "gen", prefix=f"vl{scheme[0]}_", scheme=scheme,
                            verbose=False)
    c = g.build(build_dir=tmp_path / "build")
    Py = rm.SimultaneousController if scheme == "simultaneous" else rm.IndependentController
    py = Py(p, np.zeros(2), solver_options=g.solver_options)
    x, Y = np.array([1.5, -1.0]), []
    for k in range(80):
        Y.append(np.asarray(p.model.h(x)).ravel())
        late = {}
        if k >= 1 and (k - 1) % 5:
            late[1] = Y[k - 1]
        if k >= 3 and (k - 3) % 5 == 0:
            late[3] = Y[k - 3]
        uc, up = c.step([np.nan], y_late=late), py.step([np.nan], y_late=late)
        np.testing.assert_allclose(uc, up, atol=1e-9, rtol=0, err_msg=f"u, step {k}")
        np.testing.assert_allclose(c.x_hat, py.x_hat, atol=1e-9, rtol=0, err_msg=f"x_hat {k}")
        x = np.asarray(p.model.F(x, up)).ravel()
    assert np.abs(x).max() < 0.05
