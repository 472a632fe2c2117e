"""Input-rate weight Problem(Rd=...) (issue 13 item 2): sum_j |u_j - u_{j-1}|^2_Rd in Psi_C with
u_{-1} the last applied input, in the LTV QP (both schemes, worst case), the NLP and the C."""
import numpy as np
import pytest

import rtmhempc as rm

from conftest import TIGHT_OSQP


def test_rate_term_in_the_condensed_qp():
    """H and g gain exactly 2 (1 - phi) D'Rd D and -2 (1 - phi) D'Rd d0 (D the difference
    operator on the plan, d0 = (u_prev, 0, ...)), and Psi_C the rate cost."""
    p0 = rm.examples.van_der_pol_problem(eps=1.0, Ne=3, Nc=5)
    p1 = p0.replace(Rd=0.7)
    from rtmhempc.condense import Condenser
    c0, c1 = Condenser(p0), Condenser(p1)
    args = (3, np.array([0.2, -0.1]), np.full((3, 2), 0.01), np.full((5, 1), 0.3),
            np.array([[0.1], [0.12], [0.05], [0.0]]), np.full((3, 1), 0.2), np.zeros(2),
            p0.P0_inv, np.array([0.4]))
    q0, q1 = c0.build(*args), c1.build(*args)
    Nc, iu = 5, c0.iu0
    D = np.eye(Nc) - np.eye(Nc, k=-1)
    wt = 2 * (1 - p0.phi)
    dH = np.zeros_like(q0.H)
    dH[iu:, iu:] = wt * 0.7 * D.T @ D
    np.testing.assert_allclose(q1.H - q0.H, dH, atol=1e-13, rtol=0)     # measured 1.0e-15
    dg = np.zeros_like(q0.g)
    dg[iu] = -wt * 0.7 * 0.4
    np.testing.assert_allclose(q1.g - q0.g, dg, atol=1e-13, rtol=0)     # measured 3.9e-16
    z = np.random.default_rng(0).standard_normal(len(q0.g))
    du = np.diff(np.concatenate([[0.4], z[iu:]]))
    assert np.isclose(q1.costs(z)[1] - q0.costs(z)[1], 0.7 * du @ du)


def test_rate_weight_validated():
    with pytest.raises(ValueError, match="Rd has 2 diagonal entries, expected 1"):
        rm.examples.van_der_pol_problem(Rd=[1.0, 2.0])
    with pytest.raises(ValueError, match="Rd must be positive semidefinite"):
        rm.examples.van_der_pol_problem(Rd=-1.0)
    assert rm.examples.van_der_pol_problem(Rd=2.0).replace(Nc=4).Rd[0, 0] == 2.0


@pytest.mark.parametrize("disturbance", ["none", "worst_case"])
def test_iterated_ltv_with_rate_equals_nlp(disturbance):
    wc = dict(disturbance="worst_case", Qwc=2e4) if disturbance == "worst_case" else {}
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=4, Nc=6, Rd=5.0, **wc)
    sqp = rm.SimultaneousController(p, [0, 0], sqp_iterations=40, sqp_tol=1e-11, solver="osqp",
                                    solver_options=TIGHT_OSQP)
    nlp = rm.NLPController(p, [0, 0], ipopt_options=dict(tol=1e-12))
    x, u_prev = np.array([1.2, -0.8]), None
    # measured 1.1e-13 (both converged to tol 1e-11 / 1e-12) and, worst case, 8.7e-5: the LTV
    # linearises around w = 0 (O(|w*|^2))
    tol = 1e-4 if wc else 1e-11
    for k in range(15):
        y = np.asarray(p.model.h(x)).ravel()
        kw = dict(x_ref=[0.0, 0.3], u_ref=[0.6]) if k == 5 else {}
        u = sqp.step(y, **kw)
        un = nlp.step(y, u_applied=u_prev, **kw)
        assert nlp.last.status == "ok"
        np.testing.assert_allclose(u, un, atol=tol, rtol=0, err_msg=f"u at step {k}")
        if not wc:   # measured 2.4e-13 relative
            np.testing.assert_allclose(sqp.last.cost_control, nlp.last.cost_control, rtol=1e-11)
        u_prev = u
        x = np.asarray(p.model.F(x, u)).ravel()


def test_independent_mpc_uses_the_last_applied_input():
    """With a large Rd the MPC of the independent scheme barely moves from u_{k-1}."""
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=4, Nc=6, Rd=1e4, du_bounds=None)
    ind = rm.IndependentController(p, [0.0, 0.0], u_prev=[0.8])
    u = ind.step([0.3])
    assert abs(u[0] - 0.8) < 0.05
    free = rm.IndependentController(p.replace(Rd=None), [0.0, 0.0], u_prev=[0.8])
    assert abs(free.step([0.3])[0] - 0.8) > 0.5


# -- the two-input process: do-mpc's CSTR, scaled -------------------------------------------------
CB_REF = 0.6


def cstr_run(Rd, method="simultaneous", steps=100):
    p = rm.examples.cstr_problem(Rd=Rd)
    x0, u0 = rm.examples.CSTR_X0, rm.examples.CSTR_U0
    ctrl = rm.nlp.make_controller(method, p, x0, u_prev=u0)
    run = rm.closed_loop(ctrl, x0, steps, v=rm.sim.uniform_noise(-0.005, 0.005), seed=0)
    tv = float(np.abs(np.diff(run.u, axis=0)).sum())   # total variation of the applied inputs
    err = float(np.abs(run.x[1:, 1] - CB_REF).mean())
    return run, tv, err


@pytest.mark.parametrize("method", ["simultaneous", "independent"])
def test_cstr_rate_weight_cuts_input_variation_tenfold(method):
    r0, tv0, e0 = cstr_run(None, method)
    r1, tv1, e1 = cstr_run([10.0, 10.0], method)
    assert all(i.status == "ok" for i in r0.info + r1.info)
    assert tv0 >= 10 * tv1, (tv0, tv1)
    assert e1 <= e0, (e0, e1)
    assert abs(r1.x[-20:, 1].mean() - CB_REF) < 3e-3


@pytest.mark.parametrize("which", ["tri", "cstr"])
def test_c_rate_weight_equals_python(tmp_path, which):
    """The generated C with Rd (two inputs) = Python (OSQP at eps 1e-9) over a closed loop with
    a reference change: u to 1e-13 (tri, measured 1.6e-15) / 1e-8 (CSTR, measured 4.7e-10), the
    control cost to 1e-8 relative (measured 1.7e-14 / 4.6e-10)."""
    from test_codegen import TIGHT, three_state_problem

    if which == "tri":
        p = three_state_problem().replace(Rd=[0.5, 2.0])
        x0, u0, steps, kw = np.array([0.5, -0.3, 0.2]), np.zeros(2), 60, dict(x_ref=[0.3, 0.0, 0.0])
    else:
        p = rm.examples.cstr_problem(Rd=[10.0, 10.0], Nc=10)
        x0, u0, steps, kw = rm.examples.CSTR_X0, rm.examples.CSTR_U0, 40, \
            dict(x_ref=[np.nan, 0.65, np.nan, np.nan])
    g = rm.codegen.generate(p, tmp_path / "gen", precision="double", prefix=f"{which}r_",
                            solver_options=TIGHT, x_prior=x0, qp_solver="osqp")
    c = g.build(x_prior=x0, u_prev=u0)      # the CSTR's U excludes the default u_prev 0
    py = rm.SimultaneousController(p, x0, solver="osqp", solver_options=TIGHT, u_prev=u0)
    x = x0.copy()
    for k in range(steps):
        y = np.asarray(p.model.h(x)).ravel()
        ref = kw if k == steps // 2 else {}
        up, uc = py.step(y, **ref), c.step(y, **ref)
        np.testing.assert_allclose(uc, up, atol=1e-13 if which == "tri" else 1e-8, rtol=0,
                                   err_msg=f"step {k}")
        np.testing.assert_allclose(c.last.cost_control, py.last.cost_control, rtol=1e-8, atol=0)
        x = np.asarray(p.model.F(x, up)).ravel()
