"""Estimated parameters: van der Pol's eps as theta (true 1.0, prior 0.5), Python, NLP and C."""
import numpy as np
import pytest

import rtmhempc as rm

EPS_TRUE, EPS_PRIOR = 1.0, 0.5


def vdp_theta_model():
    def f(x, u, p, th):
        return [th[0] * (1 - x[1] ** 2) * x[0] - 2 * x[1] + u[0], 2 * x[0]]

    def h(x, u, p, th):
        return 0.5 * (x[0] + x[1])

    return rm.Model(f, h, 2, 1, 1, Ts=0.1, n_theta=1, name="vdpth")


def vdp_theta_problem(phi=None, arrival="ekf", **kw):
    """rm.examples' van der Pol weights (phi = 0.85 by default); theta = eps with prior 0.5,
    P0_theta = 1, in [0, 3]."""
    b = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    phi = b.phi if phi is None else phi
    args = dict(P0=b.P0, Qe=b.Qe, Re=b.Re, Qc=b.Qc, Rc=b.Rc, S=b.S, x_bounds=b.x_bounds,
                u_bounds=b.u_bounds, du_bounds=b.du_bounds, theta_prior=[EPS_PRIOR], P0_theta=1.0,
                theta_bounds=(0.0, 3.0), arrival=arrival)
    args.update(kw)
    return rm.Problem(vdp_theta_model(), 10, 10, phi, **args)


def sine_reference(k, Nc=10, amp=0.8, period=20, Ts=0.1):
    """x2 follows amp sin(w t) (x1 = x2' / 2 at rest of the model: dx2 = 2 x1), over k..k+Nc,
    u_ref = 2 x2_ref: a smooth, persistently exciting trajectory given at every sample."""
    w = 2 * np.pi / (period * Ts)
    t = (k + np.arange(Nc + 1)) * Ts
    x_ref = np.c_[amp * w * np.cos(w * t) / 2, amp * np.sin(w * t)]
    return x_ref, 2 * x_ref[:Nc, 1:2]


def run(ctrl, steps=100, seed=0, reference=sine_reference):
    """Closed loop on the true plant (eps = 1) following ``reference(k) -> (x_ref, u_ref)``,
    measurement noise U(-0.0125, 0.0125). Returns theta_hat (steps,) and the inputs (steps, 1)."""
    plant = rm.examples.van_der_pol_model(EPS_TRUE)
    rng = np.random.default_rng(seed)
    x = np.zeros(2)
    TH, U = [], []
    for k in range(steps):
        y = float(plant.h(x)) + rng.uniform(-0.0125, 0.0125)
        x_ref, u_ref = reference(k)
        u = ctrl.step([y], x_ref=x_ref, u_ref=u_ref)
        TH.append(ctrl.theta_hat.copy())
        U.append(u)
        x = np.asarray(plant.F(x, u)).reshape(-1)
    return np.array(TH)[:, 0], np.array(U)


@pytest.mark.parametrize("cls", [rm.SimultaneousController, rm.IndependentController])
@pytest.mark.parametrize("arrival", ["fixed", "ekf", "adaptive"])
def test_eps_estimated(cls, arrival):
    ctrl = cls(vdp_theta_problem(arrival=arrival), [0.0, 0.0])
    assert ctrl.theta_hat.tolist() == [EPS_PRIOR]
    th, _ = run(ctrl)
    assert abs(th[-1] - EPS_TRUE) < 0.05, th[-1]
    assert np.abs(th[50:] - EPS_TRUE).max() < 0.1         # converged, not passing through
    assert ctrl.x_hat.shape == (2,) and ctrl.last.x_hat.shape == (2,)
    assert ctrl.x_ref.shape == (11, 2)


def test_eps_nlp():
    ctrl = rm.NLPController(vdp_theta_problem(), [0.0, 0.0])
    th, _ = run(ctrl)
    assert abs(th[-1] - EPS_TRUE) < 0.05, th[-1]


def test_validation_names_the_argument():
    m = vdp_theta_model()
    b = dict(P0=1.0, Qe=1.0, Re=1.0, Qc=1.0, Rc=1.0, S=1.0)
    with pytest.raises(ValueError, match="theta_prior is required"):
        rm.Problem(m, 5, 5, 0.5, P0_theta=1.0, **b)
    with pytest.raises(ValueError, match="P0_theta is required"):
        rm.Problem(m, 5, 5, 0.5, theta_prior=[0.5], **b)
    with pytest.raises(ValueError, match="theta_prior has 2 entries"):
        rm.Problem(m, 5, 5, 0.5, theta_prior=[0.5, 1], P0_theta=1.0, **b)
    with pytest.raises(ValueError, match="P0_theta must be positive definite"):
        rm.Problem(m, 5, 5, 0.5, theta_prior=[0.5], P0_theta=0.0, **b)
    with pytest.raises(ValueError, match="Q_theta must be positive definite"):
        rm.Problem(m, 5, 5, 0.5, theta_prior=[0.5], P0_theta=1.0, Q_theta=-1.0, **b)
    with pytest.raises(ValueError, match="theta_prior .* outside theta_bounds"):
        rm.Problem(m, 5, 5, 0.5, theta_prior=[0.5], P0_theta=1.0, theta_bounds=(1.0, 2.0), **b)
    plain = rm.examples.van_der_pol_model()
    with pytest.raises(ValueError, match="theta_prior is only used"):
        rm.Problem(plain, 5, 5, 0.5, theta_prior=[0.5], **b)
    with pytest.raises(ValueError, match="worst_case"):
        rm.Problem(m, 5, 5, 0.5, theta_prior=[0.5], P0_theta=1.0, disturbance="worst_case",
                   Qwc=1e3, **b)


def test_constant_theta_and_random_walk():
    """Q_theta=None holds theta constant over the window (its w rows boxed at zero); a
    random-walk Q_theta lets it move inside the window."""
    p = vdp_theta_problem(arrival="fixed")
    assert p.core.model.nx == 3 and p.core.w_bounds.upper[2] == 0 == p.core.w_bounds.lower[2]
    ctrl = rm.SimultaneousController(p, [0.0, 0.0])
    run(ctrl, steps=15)
    ne, x0, W, _ = ctrl.solution
    assert np.abs(W[:, 2]).max() < 1e-15
    q = vdp_theta_problem(arrival="fixed", Q_theta=1e3)
    assert q.core.w_bounds is None
    ctrl = rm.SimultaneousController(q, [0.0, 0.0])
    run(ctrl, steps=15)
    assert np.abs(ctrl.solution[2][:, 2]).max() > 0


@pytest.mark.parametrize("precision, arrival", [("double", "ekf"), ("double", "fixed"),
                                                ("float", "ekf")])
def test_c_theta_equals_python(tmp_path, precision, arrival):
    """Generated C of the augmented problem: <prefix>theta_hat and the binding's theta_hat
    equal Python's (DAQP both) to 1e-11 in double over the 100-sample run (measured 6.1e-13 in
    u, 3.3e-13 in theta_hat with the EKF arrival), float within 5e-3 / 2e-3 (measured 4.2e-4 /
    1.4e-4); |theta_hat - 1| < 0.05."""
    p = vdp_theta_problem(arrival=arrival)
    g = rm.codegen.generate(p, tmp_path / "gen", precision=precision, prefix="vdpth_",
                            verbose=False)
    c = g.build()
    py = rm.SimultaneousController(p, [0.0, 0.0], solver_options=g.solver_options)
    assert c.theta_hat.tolist() == [EPS_PRIOR] and c.x_hat.shape == (2,)
    th_c, u_c = run(c)
    th_p, u_p = run(py)
    tol_u, tol_th = (1e-11, 1e-11) if precision == "double" else (5e-3, 2e-3)
    np.testing.assert_allclose(u_c, u_p, atol=tol_u, rtol=0)
    np.testing.assert_allclose(th_c, th_p, atol=tol_th, rtol=0)
    assert abs(th_c[-1] - EPS_TRUE) < 0.05
    assert c.x_ref.shape == (11, 2)
    hdr = (tmp_path / "gen" / "vdpth_controller.h").read_text()
    assert "vdpth_theta_hat(void)" in hdr and "#define VDPTH_NTHETA 1" in hdr


def test_validate_and_closed_loop_take_the_plant():
    """validate: the LTV QP against the NLP on the augmented problem (with the true plant);
    closed_loop / validate refuse to guess a plant for it."""
    p = vdp_theta_problem()
    plant = rm.examples.van_der_pol_model(EPS_TRUE)
    refs = lambda k: dict(zip(("x_ref", "u_ref"), sine_reference(k)))  # noqa: E731
    rep = rm.validate(p, [0.0, 0.0], [0.0, 0.0], steps=30, references=refs, plant=plant)
    s = rep.summary()
    assert s["per_step"]["abs_du"]["median"] < 1e-2
    assert abs(s["per_step"]["rel_cost_gap"]["median"]) < 1e-3
    assert all(v["fallbacks"] == 0 for v in s["closed_loop"].values())
    with pytest.raises(ValueError, match="plant"):
        rm.validate(p, [0.0, 0.0], [0.0, 0.0], steps=2)
    with pytest.raises(ValueError, match="plant"):
        rm.closed_loop(rm.SimultaneousController(p, [0.0, 0.0]), [0.0, 0.0], 2)


def test_theta_with_known_parameters_and_offset_free():
    """x_a = [x; theta; d] with n_p > 0: a load p on the input, eps estimated, an input
    disturbance estimated; both estimates converge (independent scheme, sine reference)."""
    def f(x, u, p, th):
        return [th[0] * (1 - x[1] ** 2) * x[0] - 2 * x[1] + u[0] + p[0], 2 * x[0]]

    m = rm.Model(f, lambda x, u, p, th: 0.5 * (x[0] + x[1]), 2, 1, 1, Ts=0.1, n_p=1, n_theta=1)
    b = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    p = rm.Problem(m, 10, 10, b.phi, P0=b.P0, Qe=b.Qe, Re=b.Re, Qc=b.Qc, Rc=b.Rc, S=b.S,
                   u_bounds=b.u_bounds, theta_prior=[0.5], P0_theta=1.0, theta_bounds=(0.0, 3.0),
                   offset_free="input")
    assert p.core.model.nx == 4 and p.core.model.n_p == 1
    ctrl = rm.IndependentController(p, [0.0, 0.0])
    plant = rm.examples.van_der_pol_model(EPS_TRUE)
    x = np.zeros(2)
    for k in range(150):
        x_ref, u_ref = sine_reference(k)
        load = 0.5 if k >= 20 else 0.0          # measured, given as p
        u = ctrl.step([float(plant.h(x))], x_ref=x_ref, u_ref=u_ref, p=[load])
        x = np.asarray(plant.F(x, np.asarray(u) + load + 0.2)).reshape(-1)   # 0.2: unmodelled
    assert abs(ctrl.theta_hat[0] - EPS_TRUE) < 0.05, ctrl.theta_hat
    assert abs(ctrl.d_hat[0] - 0.2) < 0.05, ctrl.d_hat


def test_prior_and_dare_of_the_augmented_problem():
    """x_prior: nx values (theta_prior appended) or nx + n_theta; S = "dare" at theta_prior
    equals that of the model with eps = theta_prior, zero on theta."""
    p = vdp_theta_problem(S="dare")
    ref = rm.examples.van_der_pol_problem(eps=EPS_PRIOR, Ne=10, Nc=10, S="dare")
    np.testing.assert_allclose(p.S, ref.S, rtol=1e-9)
    np.testing.assert_array_equal(p.core.S[2], 0.0)
    c = rm.SimultaneousController(p, [0.1, 0.2, 0.9])
    assert c.theta_hat.tolist() == [0.9] and c.x_hat.tolist() == [0.1, 0.2]
    c.reset([0.1, 0.2])
    assert c.theta_hat.tolist() == [EPS_PRIOR]
    with pytest.raises(ValueError, match=r"x_prior has 4 entries, expected 2 \(the states; or 3"):
        c.reset([0.0] * 4)
