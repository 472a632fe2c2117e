"""rtm.Estimator and rtm.MPCController (issue 20 items 1-2): estimation alone on a plant without
input (Model(nu=0), Problem(Nc=0)) and state feedback alone, the two QPs of the independent scheme
made public; their NLP counterparts; the batch reactor of Haseltine & Rawlings (2005)."""
import pickle

import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.nlp import NLPEstimator, NLPMPCController


@pytest.fixture(scope="module")
def reactor_data():
    return rm.examples.batch_reactor_data(80, seed=0)


def _run(est, Y):
    return np.array([est.step(y) for y in Y])


def test_batch_reactor_constrained_mhe_converges_ekf_stays_off(reactor_data):
    """The published contrast (Ts 0.25, 80 samples, sigma_v 0.25, sigma_w 0.001, prior (1, 0, 4),
    P0 = 0.5^2 I). Measured (seed 0): MHE x >= 0, EKF arrival, Ne = 10: mean |x_hat - x| over
    k >= 20 = 0.0057, max over k >= 40 = 0.011; the unconstrained EKF (Ne = 0): mean 0.51, with
    negative concentrations."""
    X, Y = reactor_data
    p, _, xp = rm.examples.batch_reactor_case()
    XH = _run(rm.Estimator(p, xp), Y)
    err = np.abs(XH - X)
    assert err[20:].mean() <= 0.01
    assert err[40:].max() <= 0.03
    assert XH.min() >= -1e-9                       # the constraint holds
    pe, _, _ = rm.examples.batch_reactor_case(Ne=0, constrained=False)
    XE = _run(rm.Estimator(pe, xp), Y)
    assert np.abs(XE - X)[20:].mean() >= 0.2
    assert XE.min() < -0.1                         # the EKF's negative concentrations


def test_estimator_converges_to_the_nlp(reactor_data):
    """Iterated to convergence (sqp_iterations 30) the LTV estimator reaches the estimation NLP's
    solution (IPOPT) at every step, with the x >= 0 bound active early on."""
    _, Y = reactor_data
    p, _, xp = rm.examples.batch_reactor_case()
    est = rm.Estimator(p, xp, sqp_iterations=30, sqp_tol=1e-13)
    nlp = NLPEstimator(p, xp)
    for k, y in enumerate(Y[:16]):
        np.testing.assert_allclose(est.step(y), nlp.step(y), atol=1e-6, err_msg=f"step {k}")
    assert nlp.last.status == est.last.status == "ok"


def test_estimator_is_the_independent_mhe():
    """With the inputs the independent controller applies, the Estimator's estimate is its MHE's
    (same QP, same machinery): equal to 1e-12 over 40 closed-loop steps of van der Pol."""
    p = rm.examples.van_der_pol_problem(Ne=6, Nc=8)
    ind = rm.IndependentController(p, [0.0, 0.0])
    est = rm.Estimator(p, [0.0, 0.0])
    x, u_prev = np.array([1.0, 0.5]), None
    for k in range(40):
        y = np.asarray(p.model.h(x)).ravel()
        u = ind.step(y)
        xh = est.step(y, u_applied=u_prev)
        np.testing.assert_allclose(xh, ind.x_hat, atol=1e-12, rtol=0, err_msg=f"step {k}")
        applied, u_prev = u_prev, u
        x = np.asarray(p.model.F(x, u)).ravel()
    assert est.last.u.tolist() == applied.tolist() and est.last.cost_control == 0.0


def test_estimation_problem_arguments():
    """Problem(Nc=0) needs no control weights; a control window needs them and an input."""
    m = rm.examples.batch_reactor_model()
    p = rm.Problem(m, 5, 0, 1.0, P0=1.0, Qe=1.0, Re=1.0)
    assert p.Nc == 0 and p.Rc.shape == (0, 0) and np.all(p.Qc == 0)
    with pytest.raises(ValueError, match="needs an input"):
        rm.Problem(m, 5, 3, 1.0, P0=1.0, Qe=1.0, Re=1.0, Qc=1.0, Rc=1.0, S=1.0)
    vm = rm.examples.van_der_pol_model()
    with pytest.raises(ValueError, match="Qc is required"):
        rm.Problem(vm, 5, 3, 0.5, P0=1.0, Qe=1.0, Re=1.0)
    with pytest.raises(ValueError, match="nu must be >= 0"):
        rm.Model(lambda x, u: -x, lambda x: x, 1, -1, 1, Ts=0.1)
    with pytest.raises(ValueError, match="Nc = 0"):
        rm.MPCController(p)


def test_singular_hessian_message_points_to_the_estimator():
    """phi = 1 in a simultaneous problem plans inputs at no cost: the refusal names rm.Estimator."""
    p = rm.examples.van_der_pol_problem(Ne=4, Nc=4, phi=1.0)
    with pytest.raises(ValueError, match="rtmhempc.Estimator"):
        rm.SimultaneousController(p, [0.0, 0.0])


def test_estimator_transactions_reset_and_pickling(reactor_data):
    """A refused argument changes nothing; reset() repeats a fresh run; pickles before its first
    step, refuses when running (as the controllers)."""
    _, Y = reactor_data
    p, _, xp = rm.examples.batch_reactor_case()
    est = rm.Estimator(p, xp)
    clone = pickle.loads(pickle.dumps(est))
    a = _run(est, Y[:12])
    with pytest.raises(ValueError, match="y_late"):
        est.step(Y[12], y_late={11: Y[1]})            # older than the window (Ne = 10)
    with pytest.raises(ValueError, match="u_applied has 1 entries"):
        est.step(Y[12], u_applied=[0.0])
    with pytest.raises(TypeError, match="running"):
        pickle.dumps(est)
    b = _run(clone, Y[:13])
    np.testing.assert_array_equal(a, b[:12])
    np.testing.assert_array_equal(est.step(Y[12]), b[12])      # the refusals left no trace
    est.reset()
    np.testing.assert_array_equal(_run(est, Y[:12]), a)
    assert est.theta_hat.size == 0 and est.last.k == 11


def test_estimator_in_closed_loop_and_validate():
    """sims and validate take an estimation problem (the plant's input at zero)."""
    p, x0, xp = rm.examples.batch_reactor_case()
    r = rm.closed_loop(rm.Estimator(p, xp), x0, 20)
    assert r.u.shape == (20, 0) and r.estimation_mse < 0.05
    rep = rm.validate(p, x0, xp, steps=8)
    assert set(rep.closed) == {"estimator", "nlp"} and np.all(rep.du == 0)
    assert rep.dx_hat.max() < 5e-3


def test_mpc_controller_regulates_van_der_pol_and_matches_the_nlp():
    """State feedback from (1.5, -1): regulated (|x| < 1e-3 after 60 steps); iterated to
    convergence it is the control NLP's input to 1e-6 (measured 1.4e-8)."""
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    m = p.model
    mpc = rm.MPCController(p)
    x = np.array([1.5, -1.0])
    for _ in range(60):
        x = np.asarray(m.F(x, mpc.step(x))).ravel()
    assert np.abs(x).max() < 1e-3 and mpc.last.status == "ok"
    conv = rm.MPCController(p, sqp_iterations=30, sqp_tol=1e-12)
    nlp = NLPMPCController(p)
    x = np.array([1.5, -1.0])
    for k in range(25):
        u = conv.step(x)
        np.testing.assert_allclose(u, nlp.step(x), atol=1e-6, err_msg=f"step {k}")
        x = np.asarray(m.F(x, u)).ravel()
    with pytest.raises(ValueError, match="x must be finite"):
        mpc.step([np.nan, 0.0])
    with pytest.raises(ValueError, match="offset_free"):
        rm.MPCController(p.replace(offset_free="input"))


def test_cli_problem_file_with_an_estimation_problem(tmp_path, capsys):
    """A --problem file returning an estimation problem (Nc = 0, nu = 0): validate compares the
    Estimator with the NLP; codegen (whose loop needs an input) refuses naming the way."""
    import json

    from rtmhempc.cli import main

    f = tmp_path / "reactor.py"
    f.write_text("import rtmhempc as rm\n\ndef make():\n    return rm.examples.batch_reactor_case()\n")
    rep = tmp_path / "v.json"
    assert main(["validate", "--problem", f"{f}:make", "--steps", "8", "--out", str(tmp_path),
                 "--json", str(rep)]) == 0
    d = json.loads(rep.read_text())
    assert set(d["closed_loop"]) == {"estimator", "nlp"}
    assert d["per_step"]["abs_dx_hat"]["max"] < 5e-3
    assert main(["codegen", "--problem", f"{f}:make", "--out", str(tmp_path / "cg")]) != 0
    assert "rtmhempc.codegen.generate(problem" in capsys.readouterr().err
