"""Outputs that depend on the input (direct feed-through, issue 13): ``h(x, u)``.

The sensor sampled at t_k sees the input held at that instant, u_{k-1} (zero-order hold; u_prev
at k = 0), so every estimation node's input is data: the linearisation point of h (and its
Jacobian) moves, dh/du multiplies no decision variable. Checked: the iterated LTV QP = the NLP,
the model y = x1 + 0.5 u gives the inputs of y = x1 (the estimator removes the known 0.5 u), a
controller that ignores the feed-through estimates worse, and the generated double C = Python
over 100 closed-loop steps.
"""
import numpy as np
import pytest

import rtmhempc as rm

from conftest import TIGHT_OSQP

WEIGHTS = dict(P0=1e5, Qe=50.0, Re=150.0, Qc=200.0, Rc=1e-2, S=200.0, x_bounds=(-5.0, 5.0),
               u_bounds=(-5.0, 5.0), du_bounds=(-2.0, 2.0))


def _f(x, u):
    return [(1 - x[1] ** 2) * x[0] - 2 * x[1] + u[0], 2 * x[0]]


OUTPUTS = {
    "linear": lambda x, u: x[0] + 0.5 * u[0],                        # y = x1 + 0.5 u
    "bilinear": lambda x, u: x[0] + 0.5 * u[0] + 0.2 * x[1] * u[0],  # dh/dx depends on u
    "none": lambda x: x[0],                                           # the same without u
}


def problem(output="linear", Ne=6, Nc=8, **kw):
    m = rm.Model(_f, OUTPUTS[output], 2, 1, 1, Ts=0.1, name=f"vdp_{output}")
    return rm.Problem(m, Ne, Nc, 0.85, **{**WEIGHTS, **kw})


def _loop(plant, ctrls, steps, seed=0, x0=(1.5, -1.0), noise=(0.01, 0.02)):
    """``ctrls[0]`` drives ``plant`` (y_k = h(x_k, u_{k-1}) + v); every controller gets the same
    y and is told the input really applied. Returns the inputs and estimates of each."""
    rng = np.random.default_rng(seed)
    x, held = np.asarray(x0, float), np.zeros(plant.nu)
    U = [[] for _ in ctrls]
    XH = [[] for _ in ctrls]
    for k in range(steps):
        y = plant.output(x, held) + noise[1] * rng.standard_normal(plant.ny)
        for j, c in enumerate(ctrls):
            U[j].append(np.asarray(c.step(y, u_applied=held if k else None), float))
            XH[j].append(np.asarray(c.x_hat, float))
        held = U[0][-1]
        x = np.asarray(plant.F(x, held)).ravel() + noise[0] * rng.standard_normal(plant.nx)
    return np.array(U), np.array(XH)


def test_model_with_feedthrough():
    m = problem().model
    assert m.feedthrough and not problem("none").model.feedthrough
    assert float(m.h([1.0, 2.0], [2.0])) == pytest.approx(2.0)              # h(x, u)
    assert float(m.h_u([1.0, 2.0], [2.0])) == pytest.approx(0.5)
    np.testing.assert_allclose(m.output([1.0, 2.0], [2.0]), [2.0])
    np.testing.assert_allclose(np.asarray(m.hpu_x([1.0, 2.0], [2.0], [])), [[1.0, 0.0]])
    with pytest.raises(TypeError, match="feed-through"):
        m.hp([1.0, 2.0], [])
    b = problem("bilinear").model                                           # C = dh/dx at (x, u)
    np.testing.assert_allclose(np.asarray(b.h_x([1.0, 2.0], [3.0])), [[1.0, 0.6]])
    # h(x, scale=...) with a default is still h(x)
    assert not rm.Model(_f, lambda x, scale=2.0: scale * x[0], 2, 1, 1, Ts=0.1).feedthrough


@pytest.mark.parametrize("output", ["linear", "bilinear"])
def test_iterated_ltv_equals_nlp(output):
    p = problem(output, Ne=4, Nc=6)
    sqp = rm.SimultaneousController(p, [0, 0], sqp_iterations=40, sqp_tol=1e-11, solver="osqp",
                                    solver_options=TIGHT_OSQP)
    nlp = rm.NLPController(p, [0, 0], ipopt_options=dict(tol=1e-12))
    U, XH = _loop(p.model, [sqp, nlp], 40)
    np.testing.assert_allclose(U[0], U[1], atol=1e-5)
    np.testing.assert_allclose(XH[0], XH[1], atol=1e-5)
    assert np.abs(U[0]).max() > 1.0                     # the inputs move: u reaches the outputs


def test_known_feedthrough_is_removed_exactly_and_ignoring_it_costs():
    """y = x1 + 0.5 u with u known gives what y = x1 gives (same noise): inputs to 1e-9; a
    controller of the y = x1 model on the y = x1 + 0.5 u plant estimates worse."""
    pf, pn = problem("linear"), problem("none")
    cf = rm.SimultaneousController(pf, [0, 0])
    cn = rm.SimultaneousController(pn, [0, 0])
    Uf, XHf = _loop(pf.model, [cf], 100)
    Un, XHn = _loop(pn.model, [cn], 100)
    np.testing.assert_allclose(Uf[0], Un[0], atol=1e-9)
    np.testing.assert_allclose(XHf[0], XHn[0], atol=1e-9)
    # the plant y = x1 + 0.5 u without noise: mean |x_hat - x| over the last 50 samples
    cl_f = rm.closed_loop(rm.SimultaneousController(pf, [0, 0]), [1.5, -1.0], 100)
    cl_x = rm.closed_loop(rm.SimultaneousController(pn, [0, 0]), [1.5, -1.0], 100, plant=pf.model)
    err = lambda cl: float(np.abs(cl.x_hat - cl.x[:-1])[50:].mean())  # noqa: E731
    assert err(cl_f) < 0.005 and err(cl_x) > 30 * err(cl_f), (err(cl_f), err(cl_x))  # 7e-4, 0.21


@pytest.mark.parametrize("output,arrival,scheme", [("linear", "fixed", "simultaneous"),
                                                   ("bilinear", "ekf", "simultaneous"),
                                                   ("linear", "fixed", "independent")])
def test_c_double_equals_python(tmp_path, output, arrival, scheme):
    p = problem(output, arrival=arrival)
    g = rm.codegen.generate(p, tmp_path / "gen", precision="double", prefix="ft_", verbose=False,
                            scheme=scheme)
    c = g.build()
    py = rm.nlp.make_controller(scheme, p, [0, 0], solver=g.qp_solver,
                                solver_options=g.solver_options)
    U, XH = _loop(p.model, [py, c], 100)
    np.testing.assert_allclose(U[1], U[0], atol=1e-6)
    np.testing.assert_allclose(XH[1], XH[0], atol=1e-6)
    assert np.abs(XH[0][-20:]).max() < 0.2                 # regulated


@pytest.mark.parametrize("method", ["independent", "nlp"])
def test_other_controllers_remove_known_feedthrough(method):
    pf, pn = problem("linear", Ne=4, Nc=6), problem("none", Ne=4, Nc=6)
    Uf, XHf = _loop(pf.model, [rm.nlp.make_controller(method, pf, [0, 0])], 30)
    Un, XHn = _loop(pn.model, [rm.nlp.make_controller(method, pn, [0, 0])], 30)
    tol = 1e-9 if method == "independent" else 1e-6        # IPOPT: its own iterates
    np.testing.assert_allclose(Uf[0], Un[0], atol=tol)
    np.testing.assert_allclose(XHf[0], XHn[0], atol=tol)


def test_m4_float_replay(tmp_path):
    """The Cortex-M4F float build under QEMU on a Python closed loop of the feed-through model:
    told the inputs the plant got (the replay does so for feed-through models), it gives the
    Python inputs to float accuracy (measured 3.5e-5 over 60 steps)."""
    from rtmhempc.codegen import target as ct

    p = problem("linear", Ne=6, Nc=8)
    g = rm.codegen.generate(p, tmp_path / "gen", precision="float", prefix="ftm_",
                            target="cortex-m4", verbose=False)
    rp = ct.record_closed_loop(p, [1.5, -1.0], [0.0, 0.0], 60, solver_options=g.solver_options,
                               solver=g.qp_solver)
    res = ct.replay_cortex_m4(g, rp, tmp_path / "m4")
    rep = res.report(rp.u)
    assert rep["steps"] == 60 and rep["fallback_steps"] == 0
    assert rep["max_abs_u_diff"] < 2e-3, rep
