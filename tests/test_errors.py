"""Every validation path of Model, Problem and the controllers names its argument."""
import numpy as np
import pytest

import rtmhempc as rm


def vdp_model():
    return rm.examples.van_der_pol_model(1.0)


def problem(**kw):
    args = dict(model=vdp_model(), Ne=3, Nc=4, phi=0.5, P0=1.0, Qe=1.0, Re=1.0, Qc=1.0, Rc=1.0, S=1.0)
    args.update(kw)
    return rm.Problem(**args)


@pytest.mark.parametrize("kw,exc,match", [
    (dict(f=1), TypeError, "f must be callable"),
    (dict(h="x"), TypeError, "h must be callable"),
    (dict(nx=0), ValueError, "nx must be >= 1"),
    (dict(nx=2.5), TypeError, "nx must be an integer"),
    (dict(nu=True), TypeError, "nu must be an integer"),
    (dict(ny=3), ValueError, "h returns shape"),
    (dict(nx=3), ValueError, "could not be evaluated|f returns shape"),
    (dict(Ts=0.0), ValueError, "Ts must be"),
    (dict(Ts=float("nan")), ValueError, "Ts must be"),
    (dict(continuous="yes"), TypeError, "continuous"),
    (dict(substeps=0), ValueError, "substeps"),
    (dict(name="has space"), ValueError, "name must be a C identifier"),
])
def test_model_errors(kw, exc, match):
    args = dict(f=lambda x, u: [x[1], -x[0] + u[0]], h=lambda x: x[0], nx=2, nu=1, ny=1, Ts=0.1)
    args.update(kw)
    with pytest.raises(exc, match=match):
        rm.Model(**args)


def test_model_h_must_not_depend_on_u():
    # h only receives x; a wrongly sized f is caught
    with pytest.raises(ValueError, match="f returns shape"):
        rm.Model(lambda x, u: [x[0]], lambda x: x[0], 2, 1, 1, Ts=0.1)


def test_model_user_function_error_is_wrapped():
    def bad(x, u):
        raise RuntimeError("boom")
    with pytest.raises(ValueError, match="f could not be evaluated.*boom"):
        rm.Model(bad, lambda x: x[0], 2, 1, 1, Ts=0.1)


def test_model_discrete_and_substeps():
    m = rm.Model(lambda x, u: 0.5 * x + u, lambda x: x, 1, 1, 1, Ts=1.0, continuous=False)
    assert float(m.F([2.0], [1.0])) == pytest.approx(2.0)
    m1 = rm.Model(lambda x, u: -x, lambda x: x, 1, 1, 1, Ts=0.5)
    m4 = rm.Model(lambda x, u: -x, lambda x: x, 1, 1, 1, Ts=0.5, substeps=4)
    exact = np.exp(-0.5)
    assert abs(float(m4.F([1.0], [0.0])) - exact) < abs(float(m1.F([1.0], [0.0])) - exact)
    A = np.asarray(m4.F_x([1.0], [0.0]))
    assert A.shape == (1, 1) and abs(A[0, 0] - exact) < 1e-4


@pytest.mark.parametrize("kw,exc,match", [
    (dict(model="m"), TypeError, "model must be"),
    (dict(Ne=-1), ValueError, "Ne must be >= 0"),
    (dict(Nc=-1), ValueError, "Nc must be >= 0"),
    (dict(Nc=2.0), TypeError, "Nc must be an integer"),
    (dict(phi=1.5), ValueError, "phi must be in"),
    (dict(phi="a"), TypeError, "phi must be"),
    (dict(P0=0.0), ValueError, "P0 must be positive definite"),
    (dict(P0=[[1, 2], [0, 1]]), ValueError, "P0 must be symmetric"),
    (dict(Qe=-1.0), ValueError, "Qe must be positive semidefinite"),
    (dict(Re=np.eye(2)), ValueError, "Re has shape"),
    (dict(Qc=[1, 2, 3]), ValueError, "Qc has 3 diagonal entries"),
    (dict(Rc=np.nan), ValueError, "Rc must be finite"),
    (dict(Rc="x"), TypeError, "Rc must be a number"),
    (dict(S="riccati"), ValueError, "S must be a weight or 'dare'"),
    (dict(x_bounds=(1, 0)), ValueError, "x_bounds: lower bound 1.0 > upper bound 0.0"),
    (dict(x_bounds=5), TypeError, "x_bounds must be a \\(lower, upper\\) pair"),
    (dict(u_bounds=([0, 1], 2)), ValueError, "u_bounds lower bound has 2 entries"),
    (dict(du_bounds=(np.nan, 1)), ValueError, "du_bounds lower bound contains NaN"),
    (dict(w_bounds=(np.inf, np.inf)), ValueError, "w_bounds"),
    (dict(v_bounds=("a", 1)), TypeError, "v_bounds lower bound must be numeric"),
    (dict(terminal_bounds=(1, -1)), ValueError, "terminal_bounds"),
    (dict(x_ref=[1, 2, 3]), ValueError, "x_ref has 3 entries"),
    (dict(u_ref=[np.inf]), ValueError, "u_ref must be finite"),
    (dict(x_ref=[9, 0], x_bounds=(-5, 5)), ValueError, "x_ref lies outside"),
    (dict(disturbance="max"), ValueError, "disturbance must be one of"),
    (dict(arrival="kalman"), ValueError, "arrival must be one of"),
])
def test_problem_errors(kw, exc, match):
    with pytest.raises(exc, match=match):
        problem(**kw)


def test_problem_accepts_scalars_vectors_matrices_and_dare():
    p = problem(Qe=[1.0, 2.0], Qc=np.diag([3.0, 4.0]), S="dare", x_bounds=([-5, None], [5, np.inf]))
    assert np.allclose(p.Qe, np.diag([1.0, 2.0])) and p.S_source == "dare"
    # S from DARE solves the Riccati equation of the model at the reference
    A = np.asarray(p.model.F_x(p.x_ref, p.u_ref)); B = np.asarray(p.model.F_u(p.x_ref, p.u_ref))
    S, Q, R = p.S, p.Qc, p.Rc
    res = A.T @ S @ A - S - A.T @ S @ B @ np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A) + Q
    assert np.abs(res).max() < 1e-8
    assert p.x_bounds.finite.tolist() == [True, False]
    assert problem(x_bounds=(-np.inf, np.inf)).x_bounds is None


def test_controller_argument_errors():
    p = problem()
    with pytest.raises(TypeError, match="problem must be"):
        rm.SimultaneousController("p", [0, 0])
    with pytest.raises(ValueError, match="x_prior has 3 entries"):
        rm.SimultaneousController(p, [0, 0, 0])
    with pytest.raises(ValueError, match="x_prior must be finite"):
        rm.IndependentController(p, [np.nan, 0])
    with pytest.raises(ValueError, match="sqp_iterations"):
        rm.SimultaneousController(p, [0, 0], sqp_iterations=0)
    with pytest.raises(ValueError, match="u_prev has 2 entries"):
        rm.SimultaneousController(p, [0, 0], u_prev=[0, 0])
    with pytest.raises(ValueError, match="solver 'nosuch' is not installed"):
        rm.SimultaneousController(p, [0, 0], solver="nosuch")
    with pytest.raises(ValueError, match="solver_options: .*nosuch"):
        rm.SimultaneousController(p, [0, 0], solver_options=dict(nosuch=1))


@pytest.mark.parametrize("C", [rm.SimultaneousController, rm.IndependentController, rm.NLPController])
def test_step_with_wrong_measurement_shape(C):
    c = C(problem(), [0.0, 0.0])
    with pytest.raises(ValueError, match=r"y has shape \(2,\), expected \(1,\)"):
        c.step([0.0, 1.0])
    with pytest.raises(TypeError, match="y must be a numeric array"):
        c.step("abc")
    with pytest.raises(TypeError, match="y must be real"):
        c.step([1j])
    with pytest.raises(ValueError, match="u_applied has 2 entries"):
        c.step([0.0], u_applied=[1.0, 2.0])
    u = c.step(np.array([[0.1]]))        # (1, 1) is accepted as (1,)
    assert u.shape == (1,)


def test_cli_reports_errors(capsys):
    from rtmhempc.cli import main
    assert main(["demo", "--Ne", "-1", "--steps", "2", "--out", "/tmp"]) == 2
    assert "Ne must be >= 0" in capsys.readouterr().err


def test_nominal_bounds_hold_the_linearisation_point_only():
    p = problem(nominal_bounds=(-2, 2))
    lo, hi = p.state_box()
    assert lo.tolist() == [-2, -2] and hi.tolist() == [2, 2] and p.x_bounds is None
    assert problem(x_bounds=(-5, 5)).state_box()[1].tolist() == [5, 5]
    assert problem().state_box()[1].tolist() == [1e6, 1e6]
    with pytest.raises(ValueError, match="nominal_bounds: lower bound"):
        problem(nominal_bounds=(1, -1))
