"""Run-time references in the generated C (issue 13 item 1): <prefix>set_reference, the
binding's step(y, x_ref=, u_ref=), C = Python (OSQP at eps 1e-9 both) over a run with set-point
changes, to a small multiple of the measured difference (written next to each tolerance)."""
import numpy as np
import pytest

import rtmhempc as rm

from test_tracking import SEG_LEN, SEGMENTS, segment_errors, setpoint_schedule, zero_mean_noise

TIGHT = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=4000)


@pytest.fixture(scope="module")
def vdp_c(tmp_path_factory):
    d = tmp_path_factory.mktemp("vdp_track")
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=10, Nc=10)
    g = rm.codegen.generate(p, d / "gen", precision="double", prefix="vdpt_", solver_options=TIGHT, qp_solver="osqp")
    return p, g, g.build()


def test_c_setpoint_changes_equal_python(vdp_c):
    """x2 set point 0 -> 0.5 -> -0.5 changed at run time (no regeneration): C = Python to
    1e-11 over the whole run, and the C loop tracks (mean |x - x_ref| < 0.02 per segment)."""
    p, g, c = vdp_c
    c.reset([0.0, 0.0], [0.0])
    c.step([0.0], x_ref=[0.0, 0.0], u_ref=[0.0])      # the set point of segment 0 is the default
    c.reset([0.0, 0.0], [0.0])
    py = rm.SimultaneousController(p, [0.0, 0.0], solver="osqp", solver_options=TIGHT)
    w, v = zero_mean_noise()
    sched = setpoint_schedule()
    run_c = rm.closed_loop(c, [0.0, 0.0], SEG_LEN * len(SEGMENTS), w=w, v=v, seed=0, references=sched)
    run_p = rm.closed_loop(py, [0.0, 0.0], SEG_LEN * len(SEGMENTS), w=w, v=v, seed=0, references=sched)
    np.testing.assert_allclose(run_c.u, run_p.u, atol=1e-11, rtol=0)          # measured 3.5e-13
    np.testing.assert_allclose(run_c.x_hat, run_p.x_hat, atol=1e-12, rtol=0)  # measured 3.0e-14
    assert max(segment_errors(run_c)) < 0.02
    np.testing.assert_array_equal(run_c.x_ref, run_p.x_ref)
    np.testing.assert_allclose([i.cost_control for i in run_c.info],
                               [i.cost_control for i in run_p.info], rtol=0, atol=1e-10)  # 3.9e-12


def test_c_trajectory_reference_equals_python(vdp_c):
    p, g, c = vdp_c
    c.reset([0.3, -0.2], [0.0])
    py = rm.SimultaneousController(p, [0.3, -0.2], solver="osqp", solver_options=TIGHT)
    x = np.array([0.5, -0.3])
    for k in range(40):
        t = k + np.arange(p.Nc + 1)
        xr = np.column_stack([0.1 * np.cos(0.2 * t), 0.4 * np.sin(0.2 * t)])
        ur = (0.8 * np.sin(0.2 * t[:-1]))[:, None]
        y = np.asarray(p.model.h(x)).ravel()
        kw = dict(x_ref=xr, u_ref=ur) if k % 3 == 0 else dict(u_ref=ur) if k % 3 == 1 else {}
        up, uc = py.step(y, **kw), c.step(y, **kw)
        np.testing.assert_allclose(uc, up, atol=1e-12, rtol=0, err_msg=f"step {k}")  # 8.5e-14
        np.testing.assert_array_equal(c.x_ref, py.x_ref)        # the references as given
        np.testing.assert_array_equal(c.u_ref, py.u_ref)
        x = np.asarray(p.model.F(x, up)).ravel()


def test_c_set_reference_refuses_bad_values(vdp_c):
    """BAD_ARGUMENT and nothing changed for a non-finite or out-of-bound value; NULL keeps."""
    p, g, c = vdp_c
    c.reset([0.0, 0.0], [0.0])
    c.step([0.0], x_ref=[0.0, 0.25], u_ref=[0.5])
    f = c._f["set_reference"]
    ptr = c._ptr
    before = (c.x_ref.copy(), c.u_ref.copy())
    nx, nu, Nc = 2, 1, p.Nc
    bad_x = [np.full((Nc + 1) * nx, 0.1) for _ in range(3)]
    bad_x[0][5] = np.nan
    bad_x[1][3] = np.inf
    bad_x[2][2 * nx + 1] = 5.5                         # x2 outside |x| <= 5 at node 2
    good_u = np.full(Nc * nu, 0.2)
    for xb in bad_x:
        assert f(ptr(xb), ptr(good_u)) == 2            # BAD_ARGUMENT: nothing changed, u_ref too
        np.testing.assert_array_equal(c.x_ref, before[0])
        np.testing.assert_array_equal(c.u_ref, before[1])
    bad_u = good_u.copy(); bad_u[-1] = -5.01           # outside U
    assert f(None, ptr(bad_u)) == 2
    bad_u[-1] = np.nan
    assert f(None, ptr(bad_u)) == 2
    np.testing.assert_array_equal(c.u_ref, before[1])
    assert f(None, None) == 0
    np.testing.assert_array_equal(c.x_ref, before[0])
    assert f(None, ptr(good_u)) == 0                   # NULL x_ref = unchanged
    np.testing.assert_array_equal(c.x_ref, before[0])
    np.testing.assert_array_equal(c.u_ref, np.full((Nc, 1), 0.2))
    # the binding names the argument like Python and leaves the C unchanged
    with pytest.raises(ValueError, match=r"x_ref\[0, 1\] = 6.0 lies outside"):
        c.step([0.0], x_ref=[0.0, 6.0])
    with pytest.raises(ValueError, match="u_ref must be finite"):
        c.step([0.0], u_ref=[np.inf])
    with pytest.raises(ValueError, match="y has shape"):
        c.step([0.0, 1.0], u_ref=[0.3])
    np.testing.assert_array_equal(c.u_ref, np.full((Nc, 1), 0.2))
    with pytest.raises(ValueError, match="x_ref: the generated code weights"):
        c.step([0.0], x_ref=[np.nan, 0.1])


def test_c_unweighted_state_equals_python(tmp_path):
    """Problem(x_ref=(NaN, 0)): the C drops x1 from Qc and S like Python; a value given for
    x1 at run time is ignored and outside the box is not refused."""
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=4, Nc=6, x_ref=[np.nan, 0.0],
                                        x_bounds=([-1.0, -5.0], [1.0, 5.0]))
    g = rm.codegen.generate(p, tmp_path / "gen", precision="double", prefix="vdpn_",
                            solver_options=TIGHT, qp_solver="osqp")
    c = g.build()
    py = rm.SimultaneousController(p, [0.2, 0.1], solver="osqp", solver_options=TIGHT)
    c.reset([0.2, 0.1], [0.0])
    assert np.isnan(c.x_ref[:, 0]).all()
    xr = np.full(((p.Nc + 1) * 2), 9.0)                 # x1 unweighted: any finite value
    xr[1::2] = 0.3
    assert c._f["set_reference"](c._ptr(xr), None) == 0
    rng = np.random.default_rng(1)
    for k in range(30):
        y = rng.uniform(-0.2, 0.2, 1)
        kw = dict(x_ref=[np.nan, 0.3]) if k == 0 else {}
        np.testing.assert_allclose(c.step(y), py.step(y, **kw), atol=1e-9, rtol=0,   # 2.1e-11
                                   err_msg=f"step {k}")
