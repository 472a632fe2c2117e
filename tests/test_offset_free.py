"""Offset-free tracking: a second-order plant with a 20 % input-gain error and a constant input
disturbance, set point x1 = 1; Python (both schemes) and the generated C."""
import numpy as np
import pytest

import rtmhempc as rm

GAIN, D_IN, R = 0.8, 0.3, 1.0      # plant gain (model: 1), input disturbance, set point of x1


def model(gain=1.0, name="osc"):
    """x1' = x2, x2' = -x1 - 0.6 x2 + gain u, y = (x1, x2 measured as x1 only)."""
    return rm.Model(lambda x, u: [x[1], -x[0] - 0.6 * x[1] + gain * u[0]], lambda x: x[0],
                    2, 1, 1, Ts=0.1, name=name)


def problem(offset_free="input", **kw):
    args = dict(P0=1.0, Qe=100.0, Re=1e3, Qc=[100.0, 1.0], Rc=1.0, S=[100.0, 1.0],
                u_bounds=(-5.0, 5.0), x_ref=[R, 0.0], u_ref=[R], offset_free=offset_free)
    args.update(kw)
    return rm.Problem(model(), 10, 10, 0.95, **args)


def run(ctrl, steps=200, seed=0, plant_gain=GAIN, d=D_IN):
    """Closed loop on the plant (gain error, input disturbance d),
    measurement noise U(-0.002, 0.002). Returns the plant's x1 (steps,) and the inputs."""
    plant = model(plant_gain, "plant")
    rng = np.random.default_rng(seed)
    x = np.zeros(2)
    X, U = [], []
    for k in range(steps):
        y = x[0] + rng.uniform(-0.002, 0.002)
        u = ctrl.step([y])
        X.append(x[0])
        U.append(u)
        x = np.asarray(plant.F(x, np.asarray(u) + d / plant_gain)).reshape(-1)
    return np.array(X), np.array(U)


def offset(X):
    return float(np.mean(X[-50:]) - R)


@pytest.mark.parametrize("cls", [rm.SimultaneousController, rm.IndependentController])
def test_input_disturbance_offset_free(cls):
    X, _ = run(cls(problem(), [0.0, 0.0]))
    assert abs(offset(X)) <= 0.01, offset(X)
    X0, _ = run(cls(problem(offset_free=None), [0.0, 0.0]))
    assert abs(offset(X0)) > 0.03, offset(X0)       # without it the loop settles off target


@pytest.mark.parametrize("mode", ["input", "output"])
def test_disturbance_models(mode):
    """offset_free="output" (y = h + d, target from the linearised steady state) removes the
    offset of the same plant too: the independent scheme with the default weights of d, the
    simultaneous one (the output model) with a slow d (P0_d = 0.01, Q_d = 1e4, docs/tracking.md)."""
    X, _ = run(rm.IndependentController(problem(offset_free=mode), [0.0, 0.0]))
    assert abs(offset(X)) <= 0.01, offset(X)
    slow = dict(P0_d=0.01, Q_d=1e4) if mode == "output" else {}
    p = problem(offset_free=mode, **slow)
    X, _ = run(rm.SimultaneousController(p, [0.0, 0.0]))
    assert abs(offset(X)) <= 0.01, offset(X)


def test_target_maps():
    a = problem().augmentation
    np.testing.assert_array_equal(a.Tu, [[-1.0]])
    np.testing.assert_array_equal(a.Tx, [[0.0], [0.0]])
    b = problem(offset_free="output").augmentation
    # h_x dx = -d on x1, and the model's steady state: dx2 = 0, du = dx1 (x1 = u at rest)
    np.testing.assert_allclose(b.Tx.ravel(), [-1.0, 0.0], atol=1e-13, rtol=0)   # 1.8e-15
    np.testing.assert_allclose(b.Tu.ravel(), [-1.0], atol=1e-13, rtol=0)        # 1.6e-15


def test_validation_names_the_argument():
    with pytest.raises(ValueError, match="offset_free must be one of"):
        problem(offset_free="state")
    with pytest.raises(ValueError, match="P0_d is only used"):
        problem(offset_free=None, P0_d=1.0)
    with pytest.raises(ValueError, match="Q_d must be positive definite"):
        problem(Q_d=0.0)
    with pytest.raises(ValueError, match="P0_d has 2 diagonal entries"):
        problem(P0_d=[1.0, 1.0])
    c = rm.SimultaneousController(problem(), [0.0, 0.0])
    with pytest.raises(ValueError, match="x_ref has shape"):
        c.step([0.0], x_ref=[1.0, 0.0, 0.0])
    assert c.x_ref.shape == (11, 2) and c.d_hat.tolist() == [0.0]


@pytest.mark.parametrize("precision", ["double", "float"])
def test_c_offset_free_equals_python(tmp_path, precision):
    """Generated C (the target moved in apply_target): double = Python (DAQP both) to 5e-11 in
    u and d_hat over the 200 samples (measured 1.5e-12, 9.9e-13), float within 5e-3 / 3e-3
    (measured 5.8e-4, 3.0e-4); both offset-free."""
    p = problem()
    g = rm.codegen.generate(p, tmp_path / "gen", precision=precision, prefix="osc_",
                            verbose=False)
    c = g.build()
    py = rm.SimultaneousController(p, [0.0, 0.0], solver_options=g.solver_options)
    Xc, Uc = run(c)
    Xp, Up = run(py)
    np.testing.assert_allclose(Uc, Up, atol=5e-11 if precision == "double" else 5e-3, rtol=0)
    assert abs(offset(Xc)) <= 0.01, offset(Xc)
    np.testing.assert_allclose(c.d_hat, py.d_hat, atol=5e-11 if precision == "double" else 3e-3,
                               rtol=0)
    # set_reference keeps the user's reference; the cost's is moved by -d_hat
    np.testing.assert_allclose(c.u_ref, np.full((p.Nc, 1), R))
    c.step([R], x_ref=[0.5, 0.0], u_ref=[0.5])
    np.testing.assert_allclose(c.x_ref[:, 0], 0.5)
