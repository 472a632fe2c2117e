"""Known parameters (issue 13 item 3): Model(..., n_p=K) with f(x, u, p, theta), h(x, u, p, theta);
step(..., p=, p_preview=) in the LTV controllers and the NLP; a measured load rejected."""
import numpy as np
import pytest

import rtmhempc as rm

from conftest import TIGHT_OSQP


def loaded_vdp_problem(Ne=6, Nc=8, **kw):
    """van der Pol with a measured load p on the input channel and a measurement offset p[1]."""
    def f(x, u, p, theta):
        return [(1 - x[1] ** 2) * x[0] - 2 * x[1] + u[0] + p[0], 2 * x[0]]

    def h(x, u, p, theta):
        return 0.5 * (x[0] + x[1]) + p[1]

    m = rm.Model(f, h, 2, 1, 1, Ts=0.1, name="vdpload", n_p=2)
    args = dict(P0=1e5, Qe=50.0, Re=150.0, Qc=200.0, Rc=1e-2, S=200.0, x_bounds=(-5.0, 5.0),
                u_bounds=(-5.0, 5.0), du_bounds=(-2.0, 2.0))
    args.update(kw)
    return rm.Problem(m, Ne, Nc, 0.85, **args)


def load_schedule(steps=120):
    P = np.zeros((steps, 2))
    P[40:, 0] = 1.5            # a load step on the input channel
    P[80:, 0] = -1.0
    P[:, 1] = 0.05             # a known sensor offset
    return P


def test_model_with_parameters_signature_and_refusals():
    p = loaded_vdp_problem()
    m = p.model
    assert m.n_p == 2
    np.testing.assert_allclose(np.asarray(m.F([0.0, 0.0], [0.0], [1.0, 0.0])).ravel(),
                               np.asarray(m.Fp([0.0, 0.0], [0.0], [1.0, 0.0])).ravel())
    assert float(m.h([1.0, 1.0], [0.0, 0.2])) == pytest.approx(1.2)
    ft = rm.Model(lambda x, u, p, t: -t * x, lambda x, u, p, t: x + u, 1, 1, 1, Ts=0.1, n_theta=1)
    assert ft.feedthrough and float(ft.h([1.0], [0.5], [], [2.0])) == pytest.approx(1.5)
    ft = rm.Model(lambda x, u, p, t: -x + p, lambda x, u, p, t: x + 2 * u, 1, 1, 1, Ts=0.1, n_p=1)
    assert ft.feedthrough and float(ft.h([1.0], [0.5], [0.0])) == pytest.approx(2.0)  # h(x, u, p)
    with pytest.raises(ValueError, match="n_p > 0"):
        loaded_vdp_problem(arrival="ekf")
    ctrl = rm.SimultaneousController(p, [0.0, 0.0])
    with pytest.raises(ValueError, match="p has 3 entries"):
        ctrl.step([0.0], p=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="p must be finite"):
        ctrl.step([0.0], p=[np.nan, 0.0])
    with pytest.raises(ValueError, match=r"p_preview has shape \(2, 2\), expected \(8, 2\)"):
        ctrl.step([0.0], p_preview=np.zeros((2, 2)))
    assert ctrl.window.k == 0
    plain = rm.SimultaneousController(rm.examples.van_der_pol_problem(Ne=3, Nc=4), [0.0, 0.0])
    with pytest.raises(ValueError, match="no known parameters"):
        plain.step([0.0], p=[1.0])


@pytest.mark.parametrize("method", ["simultaneous", "independent", "nlp"])
def test_measured_load_is_rejected(method):
    """The controller given p (the load steps to 1.5 then -1.0) regulates >= 3x better than the
    same controller that never sees it."""
    p = loaded_vdp_problem()
    P = load_schedule()
    errs = {}
    for measured in (True, False):
        ctrl = rm.nlp.make_controller(method, p, [0.0, 0.0])
        run = rm.closed_loop(ctrl, [0.0, 0.0], len(P), parameters=P, measured=measured)
        errs[measured] = float(np.abs(run.x[41:]).mean())
        assert all(i.status == "ok" for i in run.info)
    assert errs[False] >= 3 * errs[True], errs


def test_iterated_ltv_with_parameters_and_preview_equals_nlp():
    p = loaded_vdp_problem(Ne=4, Nc=6)
    sqp = rm.SimultaneousController(p, [0, 0], sqp_iterations=40, sqp_tol=1e-11, solver="osqp",
                                    solver_options=TIGHT_OSQP)
    nlp = rm.NLPController(p, [0, 0], ipopt_options=dict(tol=1e-12))
    P = load_schedule(40) + np.linspace(0, 0.3, 40)[:, None]
    x, u_prev = np.array([0.5, -0.3]), None
    for k in range(25):
        y = np.asarray(p.model.h(x, P[k])).ravel()
        kw = dict(p=P[k])
        if k % 2:
            kw["p_preview"] = P[k:k + p.Nc]
        u = sqp.step(y, **kw)
        un = nlp.step(y, u_applied=u_prev, **kw)
        # both converged (sqp_tol 1e-11, IPOPT tol 1e-12): measured 2.8e-12 in u, 6.2e-14 in x_hat
        np.testing.assert_allclose(u, un, atol=1e-10, rtol=0, err_msg=f"u at step {k}")
        np.testing.assert_allclose(sqp.x_hat, nlp.x_hat, atol=1e-12, rtol=0)
        u_prev = u
        x = np.asarray(p.model.F(x, u, P[k])).ravel()


def test_parameter_holds_until_given_again():
    p = loaded_vdp_problem(Ne=3, Nc=4)
    a = rm.SimultaneousController(p, [0.0, 0.0])
    b = rm.SimultaneousController(p, [0.0, 0.0])
    for k in range(8):
        ua = a.step([0.1], p=[0.7, 0.0] if k == 0 else None)
        ub = b.step([0.1], p=[0.7, 0.0])
        np.testing.assert_array_equal(ua, ub)


def test_validate_with_parameters():
    p = loaded_vdp_problem(Ne=4, Nc=6)
    rep = rm.validate(p, [0.0, 0.0], [0.0, 0.0], steps=60, parameters=load_schedule(60))
    s = rep.summary()
    assert s["per_step"]["abs_du"]["median"] < 1e-3
    assert abs(s["per_step"]["rel_cost_gap"]["median"]) < 1e-3
    assert all(v["fallbacks"] == 0 for v in s["closed_loop"].values())


@pytest.mark.parametrize("qp_solver", ["daqp", "osqp"])
def test_c_parameters_equal_python(tmp_path, qp_solver):
    """Generated C with n_p = 2: set_parameter / set_parameter_preview through the binding's
    step(y, p=, p_preview=) = Python (same QP solver) over a run with load steps: u to 1e-12,
    x_hat to 1e-13 (measured 8.2e-14 and 3.4e-15, DAQP and OSQP at eps 1e-9 alike)."""
    from test_codegen import TIGHT

    p = loaded_vdp_problem(Ne=6, Nc=8)
    g = rm.codegen.generate(p, tmp_path / "gen", precision="double", prefix="vdpl_",
                            solver_options=TIGHT if qp_solver == "osqp" else None,
                            qp_solver=qp_solver)
    c = g.build()
    py = rm.SimultaneousController(p, [0.0, 0.0], solver=qp_solver, solver_options=g.solver_options)
    P = load_schedule(100)
    x = np.zeros(2)
    for k in range(100):
        y = np.asarray(p.model.h(x, P[k])).ravel()
        kw = {} if k % 7 == 3 else dict(p=P[k])          # sometimes held
        if k % 5 == 0:
            kw["p_preview"] = P[np.minimum(np.arange(k, k + p.Nc), 99)]
        up, uc = py.step(y, **kw), c.step(y, **kw)
        np.testing.assert_allclose(uc, up, atol=1e-12, rtol=0, err_msg=f"step {k}")
        np.testing.assert_allclose(c.x_hat, py.x_hat, atol=1e-13, rtol=0)
        x = np.asarray(p.model.F(x, up, P[k])).ravel()
    with pytest.raises(ValueError, match="p must be finite"):
        c.step([0.0], p=[np.inf, 0.0])
    assert c._f["set_parameter"](None) == 2
    bad = np.array([np.nan, 0.0])
    assert c._f["set_parameter"](c._ptr(bad)) == 2
    # a restart forgets p, as Python's reset()
    c.reset([0.0, 0.0], [0.0])
    py.reset()
    for k in range(5):
        np.testing.assert_allclose(c.step([0.1]), py.step([0.1]), atol=1e-12, rtol=0)  # 3.4e-14
    # the C loop rejects the measured load like Python's (mean |x| after the first step)
    errs = {}
    for measured in (True, False):
        c.reset([0.0, 0.0], [0.0])
        run = rm.closed_loop(c, [0.0, 0.0], 120, parameters=load_schedule(), measured=measured)
        errs[measured] = float(np.abs(run.x[41:]).mean())
    assert errs[False] >= 3 * errs[True], errs
