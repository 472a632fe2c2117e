"""Adversarial use, round 3 (issue 19): the Python side of each item; every test here failed on
the code before its fix (see the docstrings). The generated C is in test_adversarial3_c.py."""
import itertools

import numpy as np
import pytest

import rtmhempc as rm

OUTLIER_AT, STEPS, BOX = 60, 100, 5.0


def vdp(**kw):
    return rm.examples.van_der_pol_problem(**{"Ne": 4, "Nc": 5, **kw})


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


# -- items 4 and 5 --------------------------------------------------------------------------
PARAM_PLANT = __import__("pathlib").Path(__file__).parent / "data" / "param_plant.py"


def test_design_and_realtime_with_known_parameters(tmp_path, capsys):
    """Item 4: `rtmhempc design --problem` and `realtime --problem` (and rm.realtime.run) on a
    model with known parameters (n_p > 0) died with a CasADi traceback (design called F(x, u)
    without p; the real-time plant left p free)."""
    from rtmhempc.cli import main

    assert main(["design", "--problem", f"{PARAM_PLANT}:make", "--N-max", "3", "--steps", "5",
                 "--out", str(tmp_path)]) == 0
    assert "N_c(omega<1)" in capsys.readouterr().out
    assert main(["realtime", "--problem", f"{PARAM_PLANT}:make", "--steps", "8",
                 "--out", str(tmp_path)]) == 0
    import importlib.util

    spec = importlib.util.spec_from_file_location("param_plant", PARAM_PLANT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    p, x0, xp = mod.make()
    res = rm.realtime.run(rm.SimultaneousController(p, xp), x0=x0, rate=1 / p.model.Ts,
                          duration=0.5)
    assert np.all(np.isfinite(res.x)) and len(res.u) >= 4


def test_design_refuses_estimated_parameters(tmp_path, capsys):
    """Item 5: `rtmhempc design` on a problem with estimated parameters swallowed every step's
    error as "diverged" and printed a table of NaNs with exit status 0."""
    from rtmhempc.cli import main

    assert main(["design", "--problem", f"{PARAM_PLANT}:make_theta", "--N-max", "3",
                 "--steps", "5", "--out", str(tmp_path)]) == 2
    assert "estimated parameters (n_theta > 0)" in capsys.readouterr().err


def test_model_output_on_theta_model():
    """Item 5: Model.output (documented for any model) raised AttributeError on a theta model."""
    m = vdp_theta_model()
    np.testing.assert_allclose(m.output([1.0, 3.0]), [2.0])
    np.testing.assert_allclose(m.output([1.0, 3.0], theta=[2.0]), [2.0])
    with pytest.raises(ValueError, match="theta"):
        rm.examples.van_der_pol_model().output([1.0, 0.0], theta=[1.0])


# -- item 7 ---------------------------------------------------------------------------------
def test_budget_refuses_a_replay_that_never_ran_the_solver():
    """Item 7: a replay whose QP never iterated (x0 = prior = 0, no noise) priced the solver's
    iterations at 0 and printed PASS with "largest iter_limit that fits: 60"."""
    from rtmhempc.codegen import budget

    ins = [12_000, 12_500, 11_900]
    rep = budget.verdict(ins, [0, 0, 0], clock=80e6, budget=0.1, max_iter=60,
                         qp_solver="daqp", solver_instructions=[0, 0, 0])
    assert not rep.passed and rep.refused == budget.NO_ITERATIONS
    text = rep.table()
    assert "REFUSED" in text and "unknown (no iteration measured)" in text
    ran = budget.verdict(ins, [0, 3, 0], clock=80e6, budget=0.1, max_iter=60,
                         qp_solver="daqp", solver_instructions=[0, 900, 0])
    assert ran.passed and not ran.refused


# -- item 8 ---------------------------------------------------------------------------------
def vdp_output_disturbance(Ne, **kw):
    b = rm.examples.van_der_pol_problem(Ne=Ne, Nc=10)
    return b.replace(offset_free="output", x_ref=[np.nan, 0.5], u_ref=[1.0], **kw)


def test_output_disturbance_runaway_refused_simultaneous():
    """Item 8: offset_free="output" with the documented remedy (P0_d = 0.01, Q_d = 1e4) in the
    simultaneous scheme settled far off at Ne = 4 (x2 -0.08 against 0.5, d_hat 1.09 for an
    offset of 0.05); it works at Ne = 10. The configurations whose d_hat runs away from an
    output offset on their own model are refused, naming the remedies."""
    slow = dict(P0_d=0.01, Q_d=1e4)
    with pytest.raises(ValueError, match="offset_free='output'.*IndependentController"):
        rm.SimultaneousController(vdp_output_disturbance(4, **slow), [0.0, 0.0])
    ok = rm.SimultaneousController(vdp_output_disturbance(10, **slow), [0.0, 0.0])
    plant = rm.examples.van_der_pol_model()
    x, X2 = np.zeros(2), []
    for k in range(150):
        u = ok.step([float(plant.h(x)) + 0.05])        # a constant output offset of 0.05
        X2.append(x[1])
        x = np.asarray(plant.F(x, u)).reshape(-1)
    assert abs(np.mean(X2[-30:]) - 0.4) < 0.01         # y reaches its reference
    assert abs(ok.d_hat[0] - 0.05) < 0.005
    rm.IndependentController(vdp_output_disturbance(4, **slow), [0.0, 0.0])   # not refused


def test_output_disturbance_runaway_refused_generate(tmp_path):
    """Item 8 in the generated C: generate() refuses the same configuration."""
    with pytest.raises(ValueError, match="offset_free='output'"):
        rm.codegen.generate(vdp_output_disturbance(4, P0_d=0.01, Q_d=1e4), tmp_path / "g",
                            verbose=False)


# -- item 9 ---------------------------------------------------------------------------------
def test_huge_reference_refused_naming_x_ref():
    """Item 9: without x_bounds Python accepted x_ref = 1e35 (the C refused it, blaming a NULL
    pointer or u_prev): beyond the QP's infinity 1e30 both refuse, naming x_ref."""
    c = rm.SimultaneousController(vdp(x_bounds=None), [0.0, 0.0])
    with pytest.raises(ValueError, match=r"x_ref: entry \(0, 0\) is 1e\+35, beyond 1e\+30"):
        c.step([0.1], x_ref=[1e35, 0.0])
    assert c.window.k == 0
    c.step([0.1], x_ref=[1e3, 0.0])


# -- item 10 --------------------------------------------------------------------------------
def test_small_definite_weights_accepted_and_messages_honest():
    """Item 10: P0_theta = 1e-8 (positive definite, small next to P0 = 1e5) was refused naming
    P0; a weight with every eigenvalue <= 1e-12 was called "not positive definite" while the
    message printed a positive eigenvalue (P0_d too)."""
    p = estimation_problem("theta", "fixed").replace(P0_theta=1e-8)
    c = rm.SimultaneousController(p, [0.0, 0.0])
    assert c.step([0.1]).shape == (1,)
    vdp(P0=1e-13)                                        # 1e-13 I is definite
    estimation_problem("offset", "fixed").replace(P0_d=1e-13)
    with pytest.raises(ValueError, match=r"P0 must be positive definite: it is numerically "
                                         r"singular, smallest eigenvalue 1e-13 against its "
                                         r"largest 2"):
        vdp(P0=[[1.0, 1 - 1e-13], [1 - 1e-13, 1.0]])
    with pytest.raises(ValueError, match=r"P0_d must be positive definite: smallest eigenvalue 0"):
        estimation_problem("offset", "fixed").replace(P0_d=0.0)


# -- item 11 --------------------------------------------------------------------------------
@pytest.mark.parametrize("content, msg", [
    ({"0": {"x_ref": [[0, 1], [2]]}}, r"sample 0, x_ref: expected numbers"),
    ({"0": {"x_ref": ["a", 1]}}, r"sample 0, x_ref: expected numbers"),
    ({"0": {"u_ref": {"a": 1}}}, r"sample 0, u_ref: expected numbers"),
    ({"-1": {"x_ref": [0, 0.1]}}, r"sample '-1' is not an integer sample index"),
    ({"2.5": {"x_ref": [0, 0.1]}}, r"sample '2.5' is not an integer sample index"),
    ({"0": {"x_ref": [0, 0.1]}, "-0": {"x_ref": [0, 0.2]}}, r"sample '-0' is not an integer sample"),
    ({"3": [0, 1]}, r"sample 3: expected an object with x_ref and/or u_ref"),
])
def test_schedule_messages_name_file_sample_argument(tmp_path, content, msg):
    """Item 11: malformed schedules gave numpy's message (no file, sample or argument); keys
    -1 and 2.5 were silently ignored and "-0" silently replaced sample 0."""
    import json

    f = tmp_path / "ref.json"
    f.write_text(json.dumps(content))
    with pytest.raises(ValueError, match=msg) as exc:
        rm.reference.load_schedule(f, vdp())
    assert str(f) in str(exc.value)


def test_ragged_reference_and_bad_schedule_argument():
    """Item 11: a ragged x_ref gave numpy's message without the argument; closed_loop(
    references=[...]) raised AttributeError; keys -1 and 2.5 were silently never applied."""
    p = vdp()
    c = rm.SimultaneousController(p, [0.0, 0.0])
    with pytest.raises(ValueError, match=r"x_ref is ragged.*\(2,\) or \(6, 2\)"):
        c.step([0.1], x_ref=[[0, 1], [2]])
    with pytest.raises(TypeError, match="y must be a numeric array"):
        c.step([[0.1], [0.2, 0.3]])
    with pytest.raises(TypeError, match="references must be a mapping.*dict\\(enumerate"):
        rm.closed_loop(c, [0.5, 0.0], 3, references=[{"x_ref": [0, 0.1]}])
    for bad in ({-1: {"x_ref": [0, 0.1]}}, {2.5: {"x_ref": [0, 0.1]}}, {True: {"u_ref": [0]}}):
        with pytest.raises(ValueError, match="references: key .* is not a sample index"):
            rm.closed_loop(c, [0.5, 0.0], 3, references=bad)
    with pytest.raises(ValueError, match=r"references\[0\]: expected a dict"):
        rm.closed_loop(c, [0.5, 0.0], 3, references={0: {"xref": [0, 0.1]}})
    assert c.window.k == 0
    r = rm.closed_loop(c, [0.5, 0.0], 3, references={1: {"x_ref": [0.0, 0.2]}})
    assert r.u.shape == (3, 1) and c.x_ref[0, 1] == 0.2


# -- item 12 --------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["codegen", "budget"])
def test_measurements_checked_before_generating(tmp_path, capsys, command):
    """Item 12: --measurements was read only after the C had been generated; a text file named
    .npy gave numpy's "pickled data" message."""
    from rtmhempc.cli import main

    bad = tmp_path / "y.npy"
    bad.write_text("0.1\n0.2\n")
    out = tmp_path / "out"
    args = [command, "--example", "vdp", "--Ne", "3", "--Nc", "3", "--measurements", str(bad),
            "--out", str(out)] if command == "codegen" else \
        [command, "--example", "vdp", "--Ne", "3", "--Nc", "3", "--measurements", str(bad),
         "--build-dir", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "is not a NumPy .npy array" in err and "numpy.save" in err and str(bad) in err
    assert not (out / "gen").exists() and not any(out.glob("**/*.c"))
