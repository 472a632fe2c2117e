"""Run-time references (issue 13 item 1) in the Python controllers: set points changed during a
run, trajectories, unweighted (NaN) states, validation with the controller left unchanged."""
import numpy as np
import pytest

import rtmhempc as rm

from conftest import TIGHT_OSQP

SEGMENTS = (0.0, 0.5, -0.5)     # x2 set points; x_ref = (0, r), u_ref = 2 r
SEG_LEN = 100


def setpoint_schedule(seg_len=SEG_LEN, segments=SEGMENTS):
    """van der Pol: x2 -> r with x1 = 0 and u = 2 r at rest (dx1 = -2 x2 + u = 0)."""
    return {i * seg_len: dict(x_ref=[0.0, r], u_ref=[2.0 * r]) for i, r in enumerate(segments)}


def zero_mean_noise():
    """The paper's noise widths (w in [0, 0.25], v in [0, 0.025]) centred on zero: with the
    paper's non-zero mean, x2' = 2 x1 + w2 forces x1 = -mean(w2)/2 at rest."""
    return rm.sim.uniform_noise(-0.125, 0.125), rm.sim.uniform_noise(-0.0125, 0.0125)


def segment_errors(run, seg_len=SEG_LEN, n_segments=len(SEGMENTS), last=30):
    """mean |x_k - x_ref| over the last ``last`` samples of each segment (all states)."""
    e = np.abs(run.reference_error)
    return [float(e[(s + 1) * seg_len - last:(s + 1) * seg_len].mean()) for s in range(n_segments)]


@pytest.mark.parametrize("method", ["simultaneous", "independent", "nlp"])
def test_vdp_setpoint_changes_at_run_time(method):
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=10, Nc=10)
    ctrl = rm.nlp.make_controller(method, p, [0.0, 0.0])
    w, v = zero_mean_noise()
    run = rm.closed_loop(ctrl, [0.0, 0.0], SEG_LEN * len(SEGMENTS), w=w, v=v, seed=0,
                         references=setpoint_schedule())
    errs = segment_errors(run)
    assert max(errs) < 0.02, errs
    assert all(i.status == "ok" for i in run.info)
    np.testing.assert_allclose(run.x_ref[-1], [0.0, -0.5])
    np.testing.assert_allclose(ctrl.u_ref, np.full((p.Nc, 1), -1.0))   # held until changed


def test_u_ref_read_every_step_no_offset():
    """A u_ref changed at run time is the one the loop settles on (it was precomputed once)."""
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=5, Nc=8)
    ctrl = rm.SimultaneousController(p, [0.0, 0.0])
    run = rm.closed_loop(ctrl, [0.0, 0.0], 120, references={0: dict(x_ref=[0.0, 1.0], u_ref=[2.0])})
    np.testing.assert_allclose(run.u[-10:, 0], 2.0, atol=1e-4)
    np.testing.assert_allclose(run.x[-10:], np.tile([0.0, 1.0], (10, 1)), atol=1e-4)


def _state(ctrl):
    return (ctrl.window.k, ctrl.x_hat, ctrl.plan, ctrl.x_ref, ctrl.u_ref)


@pytest.mark.parametrize("kw,exc,match", [
    (dict(x_ref=[0.0, 0.0, 0.0]), ValueError, r"x_ref has shape \(3,\)"),
    (dict(x_ref=np.zeros((4, 2))), ValueError, r"x_ref has shape \(4, 2\), expected \(2,\) or \(9, 2\)"),
    (dict(x_ref=[0.0, np.inf]), ValueError, "x_ref must be finite or NaN"),
    (dict(x_ref=[0.0, 6.0]), ValueError, r"x_ref\[0, 1\] = 6.0 lies outside its bounds"),
    (dict(u_ref=[np.nan]), ValueError, "u_ref must be finite"),
    (dict(u_ref=np.zeros((7, 1))), ValueError, r"u_ref has shape \(7, 1\)"),
    (dict(u_ref=[5.5]), ValueError, r"u_ref\[0, 0\] = 5.5 lies outside"),
    (dict(u_ref="a"), TypeError, "u_ref must be a numeric array"),
    (dict(x_ref=[0.0, 1j]), TypeError, "x_ref must be real"),
])
@pytest.mark.parametrize("method", ["simultaneous", "independent", "nlp"])
def test_bad_reference_refused_state_unchanged(method, kw, exc, match):
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=4, Nc=8)
    ctrl = rm.nlp.make_controller(method, p, [0.0, 0.0])
    twin = rm.nlp.make_controller(method, p, [0.0, 0.0])
    for c in (ctrl, twin):
        c.step([0.1], x_ref=[0.0, 0.2], u_ref=[0.4])
    before = _state(ctrl)
    with pytest.raises(exc, match=match):
        ctrl.step([0.2], **kw)
    for a, b in zip(before, _state(ctrl)):
        np.testing.assert_array_equal(a, b)
    # and the next step is the one the twin (never refused) takes
    np.testing.assert_array_equal(ctrl.step([0.2]), twin.step([0.2]))
    np.testing.assert_array_equal(ctrl.x_hat, twin.x_hat)


def test_bad_measurement_keeps_the_old_reference():
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=4, Nc=6)
    ctrl = rm.SimultaneousController(p, [0.0, 0.0])
    with pytest.raises(ValueError, match="y has shape"):
        ctrl.step([0.1, 0.2], x_ref=[0.0, 0.5])
    np.testing.assert_array_equal(ctrl.x_ref, np.zeros((7, 2)))



@pytest.mark.parametrize("method", ["simultaneous", "independent", "nlp"])
def test_nan_reference_is_an_unweighted_state(method):
    """x_ref = (NaN, r) is the problem with Qc, S weighting x2 only (and needs no x1 value)."""
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=4, Nc=8, x_bounds=([-5, -5], [5, 5]))
    free = p.replace(x_ref=[np.nan, 0.0])
    zero_w = p.replace(Qc=np.diag([0.0, 200.0]), S=np.diag([0.0, 200.0]))
    a = rm.nlp.make_controller(method, free, [0.2, 0.1])
    b = rm.nlp.make_controller(method, zero_w, [0.2, 0.1])
    rng = np.random.default_rng(3)
    for k in range(25):
        y = rng.uniform(-0.3, 0.3, 1)
        kw_a = dict(x_ref=[np.nan, 0.3]) if k == 10 else {}
        kw_b = dict(x_ref=[0.0, 0.3]) if k == 10 else {}
        np.testing.assert_allclose(a.step(y, **kw_a), b.step(y, **kw_b), atol=1e-7,
                                   err_msg=f"step {k}")
    assert np.isnan(a.x_ref[:, 0]).all()


def test_problem_accepts_nan_x_ref_outside_a_box():
    """A NaN entry needs no value, so a box on that state does not refuse it."""
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=3, Nc=5, x_bounds=([0.5, -5], [1.0, 5]),
                                        x_ref=[np.nan, 0.0])
    assert np.isnan(p.x_ref[0])
    with pytest.raises(ValueError, match="x_ref must be finite or NaN"):
        rm.examples.van_der_pol_problem(x_ref=[np.inf, 0.0])


def test_trajectory_reference_iterated_ltv_equals_nlp():
    """A reference trajectory over k..k+Nc (changing every step): the SQP-iterated LTV QP
    reaches the NLP's solution step by step."""
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=4, Nc=8)
    sqp = rm.SimultaneousController(p, [0, 0], sqp_iterations=40, sqp_tol=1e-11, solver="osqp",
                                    solver_options=TIGHT_OSQP)
    nlp = rm.NLPController(p, [0, 0], ipopt_options=dict(tol=1e-12))
    rng = np.random.default_rng(2)
    x, u_prev = np.array([0.5, -0.3]), None
    for k in range(25):
        t = k + np.arange(p.Nc + 1)
        xr = np.column_stack([np.full(p.Nc + 1, np.nan) if k % 2 else 0.1 * np.cos(0.2 * t),
                              0.4 * np.sin(0.2 * t)])
        ur = 0.8 * np.sin(0.2 * t[:-1])[:, None]
        y = np.asarray(p.model.h(x)).ravel() + rng.uniform(-0.01, 0.01, 1)
        u = sqp.step(y, x_ref=xr, u_ref=ur)
        un = nlp.step(y, u_applied=u_prev, x_ref=xr, u_ref=ur)
        np.testing.assert_allclose(u, un, atol=1e-5, err_msg=f"u at step {k}")
        np.testing.assert_allclose(sqp.x_hat, nlp.x_hat, atol=1e-5)
        np.testing.assert_allclose(sqp.last.cost_control, nlp.last.cost_control, rtol=1e-5, atol=1e-8)
        u_prev = u
        x = np.asarray(p.model.F(x, u)).ravel()


def test_worst_case_with_references_follows_the_set_point():
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=4, Nc=6, disturbance="worst_case", Qwc=2e4)
    ctrl = rm.SimultaneousController(p, [0.0, 0.0])
    run = rm.closed_loop(ctrl, [0.0, 0.0], 80, references={0: dict(x_ref=[np.nan, 0.4], u_ref=[0.8])})
    assert "worst_case_nonconcave" not in {f for i in run.info for f in i.faults}
    assert abs(run.x[-10:, 1].mean() - 0.4) < 0.02
    assert np.isnan(run.reference_error[:, 0]).all()


def test_validate_with_a_reference_schedule():
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=4, Nc=6)
    rep = rm.validate(p, [0, 0], [0, 0], steps=40, references=setpoint_schedule(15, (0.0, 0.4, -0.4)))
    s = rep.summary()
    assert s["per_step"]["abs_du"]["median"] < 1e-3
    for name, r in rep.closed.items():
        np.testing.assert_array_equal(r.x_ref[[0, 15, 30], 1], [0.0, 0.4, -0.4])
        assert s["closed_loop"][name]["tracking_mse"] == np.mean((r.x[:-1] - r.x_ref) ** 2)


def test_cli_validate_with_a_reference_schedule(tmp_path):
    import json

    from rtmhempc.cli import main

    sched = tmp_path / "ref.json"
    sched.write_text(json.dumps({"0": {"x_ref": [None, 0.0]}, "10": {"x_ref": [0, 0.4], "u_ref": [0.8]}}))
    rep = tmp_path / "rep.json"
    assert main(["validate", "--Ne", "4", "--Nc", "6", "--steps", "20", "--reference", str(sched),
                 "--out", str(tmp_path), "--json", str(rep)]) == 0
    d = json.loads(rep.read_text())
    for name in ("simultaneous", "independent", "nlp"):
        assert np.isfinite(d["closed_loop"][name]["tracking_mse"])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"3": {"u_ref": [9.0]}}))
    assert main(["validate", "--steps", "5", "--reference", str(bad), "--out", str(tmp_path)]) == 2
    bad.write_text(json.dumps({"x": {"u_ref": [0.0]}}))
    with pytest.raises(ValueError, match="sample 'x' is not an integer"):
        rm.reference.load_schedule(bad, rm.examples.van_der_pol_problem())
    bad.write_text(json.dumps({"2": {"u_ref": [9.0]}}))
    with pytest.raises(ValueError, match=r"sample 2: u_ref\[0, 0\] = 9.0 lies outside"):
        rm.reference.load_schedule(bad, rm.examples.van_der_pol_problem())
