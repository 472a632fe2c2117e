"""The Huber measurement cost in the generated C (codegen/runtime/rtm_huber.c) against Python.

``Problem(v_huber=...)`` with ``qp_solver="daqp"``: the C solves the Huber QP of
:class:`rtmhempc.huber.DAQPHuberCondenser` (outlier parts as DAQP soft constraints, the same
shortcut test and warm start). Double equals Python to rounding (measured below, same DAQP
iterations and statuses); float per case, the measured figure in a comment.
"""
from pathlib import Path

import numpy as np
import pytest

import rtmhempc as rm
import rtmhempc.codegen.target as ct

SCHEMES = {"simultaneous": rm.SimultaneousController, "independent": rm.IndependentController}


def side_by_side(problem, gen, scheme, x0, x_prior, steps, outliers, seed=2, sigma=0.005):
    """Python and C on the Python closed loop with gross outliers at the given samples;
    (Python infos, C infos, |du|, |dx_hat|)."""
    py = SCHEMES[scheme](problem, x_prior, solver=gen.qp_solver, solver_options=gen.solver_options)
    c = gen.build()
    c.reset(x_prior, np.zeros(problem.model.nu))
    rng = np.random.default_rng(seed)
    x = np.asarray(x0, float)
    ip, ic, du, dx = [], [], [], []
    for k in range(steps):
        y = np.asarray(problem.model.h(x), float).reshape(-1) + rng.normal(0, sigma, problem.model.ny)
        if k in outliers:
            y = y + outliers[k]
        up, uc = py.step(y), c.step(y)
        ip.append(py.last)
        ic.append(c.last)
        du.append(np.max(np.abs(up - uc)))
        dx.append(np.max(np.abs(py.x_hat - c.x_hat)))
        x = np.asarray(problem.model.F(x, up), float).reshape(-1)
    return ip, ic, np.array(du), np.array(dx)


CART_OUTLIERS = {12: [0.9, -0.7], 26: [-1.2, 0.8], 27: [0.6, 0.5], 40: [0.0, 1.1]}
VDP_OUTLIERS = {10: 3.0, 11: 3.0, 25: -2.0, 40: 3.0}
#: (case, scheme, precision) -> (max |du|, max |dx_hat|) allowed; measured in the comments
TOL = {("cart", "simultaneous", "double"): (1e-8, 1e-9),     # measured 4.7e-10, 1.9e-11
       ("cart", "independent", "double"): (1e-8, 1e-9),      # measured 6.7e-11, 6.9e-12
       # float: the Huber QP of the cart-pole (P0 = 1 against Re = 1e5) has cond(D H D) 2.6e7
       # (least squares 9e4); while the outlier of sample 40 is in the window the float
       # step's input differs by up to 0.23 N (least squares on the same loop: 2.1e-2)
       ("cart", "simultaneous", "float"): (0.3, 3e-2),       # measured 2.3e-1, 1.5e-2
       # independent: 1.7e-2, 1.8e-3 with the dense kernels (backward condensing, panel
       # Cholesky: another summation order; 4.5e-3, 4.2e-4 without them, commit bcf9cb1)
       ("cart", "independent", "float"): (3e-2, 3e-3),
       ("vdp", "simultaneous", "double"): (1e-9, 1e-9),      # measured 1.8e-13, 9.6e-15
       ("vdp", "independent", "double"): (1e-8, 1e-9),       # measured 4.4e-13, 1.2e-11
       ("vdp", "simultaneous", "float"): (1e-2, 1e-3),       # measured 1.1e-4, 4.7e-6
       # the MHE's first step: one sample against P0 = 1e5, x_hat's rate to 8.1e-2 in float
       ("vdp", "independent", "float"): (5e-2, 0.15)}        # measured 2.8e-3, 8.1e-2


def _case(case):
    if case == "cart":
        p, x0, xp = rm.examples.cart_pole_case()
        return p.replace(v_huber=0.02), x0, xp, CART_OUTLIERS, 50, 0.005
    p = rm.examples.van_der_pol_problem(Ne=6, Nc=8)
    return p.replace(v_huber=0.05), np.array([1.0, -0.5]), np.zeros(2), \
        {k: [v] for k, v in VDP_OUTLIERS.items()}, 50, 0.01


@pytest.mark.parametrize("case", ["cart", "vdp"])
@pytest.mark.parametrize("scheme", ["simultaneous", "independent"])
@pytest.mark.parametrize("prec", ["double", "float"])
def test_c_huber_equals_python(tmp_path, case, scheme, prec):
    p, x0, xp, outliers, steps, sigma = _case(case)
    g = rm.codegen.generate(p, tmp_path / "gen", precision=prec, prefix="hb_", scheme=scheme,
                            verbose=False)
    assert g.qp_solver == "daqp"
    ip, ic, du, dx = side_by_side(p, g, scheme, x0, xp, steps, outliers, sigma=sigma)
    tu, tx = TOL[case, scheme, prec]
    assert np.max(du) <= tu and np.max(dx) <= tx, (np.max(du), np.max(dx))
    assert [a.status for a in ip] == [b.status for b in ic]
    # no fallback; van der Pol's independent scheme softens one MPC step (14): the second 3.0
    # outlier in a row (samples 10, 11, P0^-1 = 0) takes its MHE's estimate to the state box
    assert all(a.status in ("ok", "softened") for a in ip)
    assert sum(a.status == "softened" for a in ip) <= (1 if (case, scheme) == ("vdp", "independent")
                                                       else 0)
    # the outliers reach the DAQP path (the shortcut refuses them) in both
    assert max(a.iterations for a in ip) > 5
    if prec == "double":
        assert [a.iterations for a in ip] == [b.iterations for b in ic]
        for a, b in zip(ip, ic):         # Psi_E with the outlier parts' share
            assert abs(a.cost_estimation - b.cost_estimation) <= 1e-6 * max(1.0, a.cost_estimation)


def test_c_huber_softened_with_a_v_box_equals_python(tmp_path):
    """A Huber QP made infeasible by a V box: the softened QP (outlier parts and V slacks,
    [z; t_huber; t_v]) in C = Python, double."""
    p, _, _ = rm.examples.cart_pole_case(Ne=5, Nc=6)
    q = p.replace(v_huber=0.02, v_bounds=(-0.02, 0.02))
    g = rm.codegen.generate(q, tmp_path / "gen", prefix="hs_", verbose=False)
    assert g.soften
    py = rm.SimultaneousController(q, np.zeros(4), solver_options=g.solver_options)
    c = g.build()
    c.reset(np.zeros(4), [0.0])
    st = []
    for k in range(10):
        y = [0.0, 0.7] if k == 6 else [0.0, 0.0]       # |theta| <= 0.6: V cannot hold
        up, uc = py.step(y), c.step(y)
        st.append((py.last.status, c.last.status))
        assert np.max(np.abs(up - uc)) <= 1e-8 and np.max(np.abs(py.x_hat - c.x_hat)) <= 1e-8
        assert abs(py.last.violation - c.last.violation) <= 1e-8 * max(1.0, py.last.violation)
    assert st[6] == ("softened", "softened") and all(a == b for a, b in st)


def test_m4_float_cart_pole_huber(tmp_path):
    """Cortex-M4F (QEMU), float: the cart-pole with v_huber = 4 sigma on a recorded loop with
    gross outliers; no fallback, Python's inputs to the float tolerance; memory and
    instructions reported (measured: see docs/robust-estimation.md)."""
    ct.require_arm_toolchain()
    p, x0, xp = rm.examples.cart_pole_case()
    q = p.replace(v_huber=0.02)
    g = rm.codegen.generate(q, tmp_path / "gen", precision="float", prefix="cph_", x_prior=xp,
                            target="cortex-m4", soften=False, verbose=False)
    cl = ct.record_closed_loop(q, x0, xp, 60, solver_options=g.solver_options,
                               noise=(None, rm.sim.uniform_noise(-0.005, 0.005)))
    Y = cl.y.copy()
    for k, v in CART_OUTLIERS.items():
        Y[k] += v
    ref = ct.reference_on_measurements(q, Y, xp, solver_options=g.solver_options)
    res = ct.build_cortex_m4(g, tmp_path / "m4", Y, xp)
    ct.run_cortex_m4(res, 1, "float")
    rep = res.report(ref.u)
    assert rep["steps"] == 60 and rep["fallback_steps"] == 0, rep
    # float against the double Python path: measured 0.084 (least squares float 1.4e-2, the
    # Huber QP's cond(D H D) 2.6e7 against 9e4; see test_c_huber_equals_python)
    assert rep["max_abs_u_diff"] <= 0.3, rep
    # measured 72 036 B flash, 132 540 B RAM (least squares, soften=False: 91 732 B RAM): the
    # 22 outlier parts grow DAQP's packed factor from 59 to 81 variables
    assert res.flash_bytes <= 80 * 1024 and res.ram_bytes <= 136 * 1024, rep
    print("M4F cart-pole Huber:", rep)


def test_c_huber_estimator_equals_python(tmp_path):
    """The estimator tree (Problem with Nc = 0, rm.Estimator) with v_huber: C = Python, double
    (measured 3.1e-12 in x_hat over 30 samples with two gross outliers)."""
    p = rm.examples.van_der_pol_problem(Ne=6, Nc=8).replace(v_huber=0.05, Nc=0)
    est = rm.Estimator(p, [0.0, 0.0])
    c = rm.codegen.generate(p, tmp_path / "gen", prefix="he_", verbose=False).build()
    rng = np.random.default_rng(0)
    x, d, its = np.array([1.0, -0.5]), [], []
    for k in range(30):
        y = np.asarray(p.model.h(x), float).reshape(-1) + rng.normal(0, 0.01, 1) \
            + (3.0 if k in (10, 20) else 0.0)
        d.append(np.max(np.abs(np.asarray(est.step(y)) - np.asarray(c.step(y)))))
        its.append(est.last.iterations)
        x = np.asarray(p.model.F(x, [0.0]), float).reshape(-1)
    assert max(d) <= 1e-9, max(d)
    assert max(its) > 0                  # the outliers took the DAQP path



def test_huber_c_equals_python_with_only_some_states_boxed(tmp_path):
    """A plant none of the examples (tests/data/stiff_chain.py: 5 states, a box on x4 only):
    the Huber outlier rows read whole state maps, so the tree keeps them although the boxes
    alone would keep one row (the lean maps gave u 0.5 apart at the first step, 7785908)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        "stiff_chain", Path(__file__).resolve().parent / "data" / "stiff_chain.py")
    chain = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(chain)
    p, x0, xp = chain.make()
    q = p.replace(v_huber=0.04)
    g = rm.codegen.generate(q, tmp_path / "g", x_prior=xp, verbose=False)
    c = g.build()
    py = rm.SimultaneousController(q, xp, solver=g.qp_solver, solver_options=g.solver_options)
    rng = np.random.default_rng(5)
    x = x0.copy()
    for k in range(6):
        y = np.asarray(p.model.h(x)).ravel() + rng.normal(0, 0.01, 2) + (0.8 if k == 2 else 0.0)
        uc, up = c.step(y), py.step(y)
        assert np.abs(uc - up).max() < 1e-8 and np.abs(c.x_hat - py.x_hat).max() < 1e-8
        assert c.last.iterations == py.last.iterations
        x = np.asarray(p.model.F(x, up)).ravel()
