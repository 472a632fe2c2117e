"""Process-noise channels Problem(G=...) and input blocking Problem(u_blocks=...) (issue 18
items 3 and 4): validation, the condensed QP's layout, the iterated LTV QP against the NLP, and
the generated C against Python (double, 1e-9)."""
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.condense import Condenser

from test_codegen import three_state_problem

#: noise on the first state (and, weaker, the second) and on the third: nw = 2 of nx = 3
G_TRI = np.array([[1.0, 0.0], [0.3, 0.0], [0.0, 1.0]])
#: noise on the velocity of van der Pol only
G_VDP = np.array([[0.3], [1.0]])


def _vdp(**kw):
    return rm.examples.van_der_pol_problem(eps=1.0, Ne=6, Nc=8).replace(**kw)


# -- validation ------------------------------------------------------------------------------
@pytest.mark.parametrize("G,match", [
    (np.ones((3, 1)), r"G has shape \(3, 1\), expected \(2, nw\)"),
    (np.ones((2, 0)), r"G has shape \(2, 0\)"),
    (np.ones(2), r"G has shape \(2,\)"),
    ([[1.0, 2.0], [2.0, 4.0]], "G .* has dependent columns"),
    ([[np.nan], [1.0]], "G must be finite"),
])
def test_G_validated(G, match):
    with pytest.raises(ValueError, match=match):
        _vdp(G=G, Qe=1.0)


def test_G_type_and_sizes_follow_nw():
    with pytest.raises(TypeError, match="G must be"):
        _vdp(G=[["a"], ["b"]])
    with pytest.raises(ValueError, match="Qe has 2 diagonal entries, expected 1"):
        _vdp(G=G_VDP, Qe=[1.0, 2.0])
    with pytest.raises(ValueError, match="w_bounds lower bound has 2 entries, expected 1"):
        _vdp(G=G_VDP, Qe=1.0, w_bounds=([-1, -1], [1, 1]))
    p = _vdp(G=G_VDP, Qe=3.0, w_bounds=(-1, 1))
    assert p.nw == 1 and p.Qe.shape == (1, 1) and p.replace(Nc=4).G.shape == (2, 1)
    assert _vdp().nw == 2 and _vdp().G is None


@pytest.mark.parametrize("blocks,exc,match", [
    ([1, 2, 2], ValueError, r"u_blocks \[1, 2, 2\] sum to 5, expected Nc = 8"),
    ([4, 0, 4], ValueError, "u_blocks must be positive"),
    ([4, -1, 5], ValueError, "u_blocks must be positive"),
    ([], ValueError, "u_blocks must be positive"),
    ([4.5, 3.5], TypeError, "u_blocks must be a sequence of positive ints"),
    (8, TypeError, "u_blocks must be a sequence of positive ints"),
    (["a"], TypeError, "u_blocks must be a sequence of positive ints"),
])
def test_u_blocks_validated(blocks, exc, match):
    with pytest.raises(exc, match=match):
        _vdp(u_blocks=blocks)


# -- the condensed QP ------------------------------------------------------------------------
def _qp(p, ne=4):
    c = Condenser(p)
    nx, nu = p.model.nx, p.model.nu
    rng = np.random.default_rng(3)
    args = (ne, rng.normal(0, 0.3, nx), rng.normal(0, 0.01, (ne, p.nw)),
            np.full((p.Nc, nu), 0.2), rng.normal(0, 0.3, (ne + 1, p.model.ny)),
            np.full((ne, nu), 0.1), np.zeros(nx), p.P0_inv, np.array([0.4]))
    return c, c.build(*args)


def test_identity_channels_and_unit_blocks_give_the_same_qp():
    """G = I is the default noise model, blocks of one sample the default plan."""
    p = _vdp(Rd=2.0, w_bounds=(-1, 1))
    _, q0 = _qp(p)
    _, q1 = _qp(p.replace(G=np.eye(2), u_blocks=[1] * 8))
    for f in ("H", "g", "A", "l", "u", "M", "m"):
        np.testing.assert_allclose(getattr(q1, f), getattr(q0, f), rtol=1e-13, atol=1e-13,
                                   err_msg=f)


def test_blocked_qp_is_the_unblocked_one_restricted_to_held_inputs():
    """z of u_blocks has one input per block: H_b = T'H T, g_b = T'g with T the expansion
    (each block's input repeated over its stages), the state maps M T; U rows once per block."""
    p = _vdp(Rd=2.0)
    blocks = [1, 2, 2, 3]
    cb, qb = _qp(p.replace(u_blocks=blocks))
    c0, q0 = _qp(p)
    T = np.zeros((c0.nz, cb.nz))
    T[:c0.iu0, :cb.iu0] = np.eye(c0.iu0)
    for i, b in enumerate(np.repeat(np.arange(len(blocks)), blocks)):
        T[c0.iu0 + i, cb.iu0 + b] = 1.0
    assert cb.nz == c0.nz - 8 + 4
    np.testing.assert_allclose(qb.H, T.T @ q0.H @ T, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(qb.g, T.T @ q0.g, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(qb.M, q0.M @ T, atol=1e-12)
    assert qb.A.shape[0] == q0.A.shape[0] - 2 * (8 - 4)      # U and dU rows per block


def test_channels_enter_the_state_maps_through_G():
    p = _vdp(G=G_VDP, Qe=50.0)
    c, q = _qp(p)
    assert c.nz == 2 + 6 * 1 + 8 and c.iu0 == 8
    np.testing.assert_allclose(q.M[1][:, c.iw0], G_VDP[:, 0], atol=1e-14)   # x_1 = ... + G w_0


# -- the LTV QP against the NLP --------------------------------------------------------------
@pytest.mark.parametrize("kw", [dict(G=G_VDP, Qe=50.0, w_bounds=(-0.3, 0.3)),
                                dict(u_blocks=[1, 2, 2, 3], du_bounds=(-1.0, 1.0)),
                                dict(G=G_VDP, Qe=50.0, u_blocks=[1, 1, 3, 3], Rd=2.0)],
                         ids=["G", "u_blocks", "both"])
def test_iterated_ltv_equals_nlp(kw):
    p = _vdp(**kw)
    sqp = rm.SimultaneousController(p, [0, 0], sqp_iterations=40, sqp_tol=1e-11)
    nlp = rm.NLPController(p, [0, 0], ipopt_options=dict(tol=1e-12))
    rng = np.random.default_rng(1)
    x, u_prev = np.array([1.5, -1.0]), None
    for k in range(20):
        y = np.asarray(p.model.h(x)).ravel() + rng.uniform(0, 0.025, 1)
        u = sqp.step(y)
        un = nlp.step(y, u_applied=u_prev)
        assert sqp.last.status == "ok" and nlp.last.status == "ok"
        np.testing.assert_allclose(u, un, atol=1e-6, err_msg=f"u at step {k}")
        np.testing.assert_allclose(sqp.x_hat, nlp.x_hat, atol=1e-6, err_msg=f"x_hat at step {k}")
        np.testing.assert_allclose(sqp.plan, nlp.plan, atol=1e-6, err_msg=f"plan at step {k}")
        assert sqp.plan.shape == (8, 1)
        if "u_blocks" in kw:                    # the plan is held within each block
            starts = np.cumsum([0] + kw["u_blocks"][:-1])
            for s, n in zip(starts, kw["u_blocks"]):
                assert np.all(sqp.plan[s:s + n] == sqp.plan[s])
        u_prev = u
        x = np.asarray(p.model.F(x, u)).ravel() + 0.1 * rng.uniform(0, 0.25, 2)


def test_worst_case_with_channels_matches_nlp():
    """The maximised future w of size nw enters through G (Python LTV and NLP alike)."""
    p = rm.examples.van_der_pol_problem(Ne=3, Nc=4, disturbance="worst_case", Qwc=2e4,
                                        G=G_VDP, Qe=50.0)
    ltv = rm.SimultaneousController(p, [0, 0], sqp_iterations=30, sqp_tol=1e-11)
    nlp = rm.NLPController(p, [0, 0])
    x = np.array([1.5, -1.0])
    for _ in range(4):
        y = np.asarray(p.model.h(x)).ravel()
        u, un = ltv.step(y), nlp.step(y)
        assert nlp.last.status == "ok" and ltv.worst_case_w.shape == (4, 1)
        assert np.max(np.abs(u - un)) < 1e-4
        assert np.max(np.abs(ltv.worst_case_w - nlp.worst_case_w)) < 1e-5
        x = np.asarray(p.model.F(x, u)).ravel()


def test_independent_scheme_with_channels_and_blocks_regulates():
    p = _vdp(G=G_VDP, Qe=50.0, u_blocks=[2, 2, 4])
    ind = rm.IndependentController(p, [0.0, 0.0])
    x = np.array([1.5, -1.0])
    for _ in range(60):
        u = ind.step(np.asarray(p.model.h(x)).ravel())
        assert ind.last.status == "ok"
        assert np.all(ind.plan[:2] == ind.plan[0]) and np.all(ind.plan[4:] == ind.plan[4])
        x = np.asarray(p.model.F(x, u)).ravel()
    assert np.abs(x).max() < 0.05


# -- the generated C -------------------------------------------------------------------------
C_CASES = {
    "g": dict(G=G_TRI, Qe=[20.0, 30.0], w_bounds=(-0.5, 0.5), arrival="ekf"),
    "blocks": dict(u_blocks=[1, 2, 2, 3], Rd=[0.5, 2.0]),
}


@pytest.mark.parametrize("name", sorted(C_CASES))
def test_c_equals_python_1e9(tmp_path, name):
    """Double C (DAQP, the default) = Python to 1e-9 in u, x_hat and the plan over a closed loop
    with a reference change."""
    p = three_state_problem().replace(**C_CASES[name])
    x0 = np.array([0.5, -0.3, 0.2])
    g = rm.codegen.generate(p, tmp_path / "gen", precision="double", prefix=f"{name}_",
                            x_prior=x0, verbose=False)
    c = g.build(x_prior=x0)
    py = rm.SimultaneousController(p, x0, solver=g.qp_solver, solver_options=g.solver_options)
    x = x0.copy()
    for k in range(40):
        y = np.asarray(p.model.h(x)).ravel()
        ref = dict(x_ref=[0.3, 0.0, 0.0]) if k == 20 else {}
        up, uc = py.step(y, **ref), c.step(y, **ref)
        assert py.last.status == "ok" and c.last.status == "ok", k
        np.testing.assert_allclose(uc, up, atol=1e-9, err_msg=f"u at step {k}")
        np.testing.assert_allclose(c.x_hat, py.x_hat, atol=1e-9, err_msg=f"x_hat at step {k}")
        np.testing.assert_allclose(c.plan, py.plan, atol=1e-9, err_msg=f"plan at step {k}")
        x = np.asarray(p.model.F(x, up)).ravel()


@pytest.mark.parametrize("scheme,kw", [
    ("simultaneous", dict(disturbance="worst_case", Qwc=2e4, u_blocks=[2, 3, 5])),
    ("independent", dict(G=G_VDP, Qe=50.0, u_blocks=[2, 3, 5]))], ids=["worst_case", "independent"])
def test_c_blocks_worst_case_and_independent_equal_python(tmp_path, scheme, kw):
    """Blocks under the C maximiser; G and blocks in the independent scheme's two QPs."""
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10, **kw)
    g = rm.codegen.generate(p, tmp_path / "gen", precision="double", prefix="vb_",
                            x_prior=[0, 0], verbose=False, scheme=scheme)
    c = g.build(x_prior=[0, 0])
    Py = rm.IndependentController if scheme == "independent" else rm.SimultaneousController
    py = Py(p, [0, 0], solver=g.qp_solver, solver_options=g.solver_options)
    x = np.array([1.5, -1.0])
    for k in range(30):
        y = np.asarray(p.model.h(x)).ravel()
        up, uc = py.step(y), c.step(y)
        assert py.last.status == "ok" and c.last.status == "ok", k
        np.testing.assert_allclose(uc, up, atol=1e-9, err_msg=f"u at step {k}")
        np.testing.assert_allclose(c.plan, py.plan, atol=1e-9, err_msg=f"plan at step {k}")
        x = np.asarray(p.model.F(x, up)).ravel()


@pytest.mark.parametrize("box", [None, (-0.008, 0.008)], ids=["closed_form", "w_box"])
def test_c_worst_case_with_channels_equals_python(tmp_path, box):
    """The C maximiser with w of nw through G (Gamma_w = A Gamma_w + G): u and w* as Python
    (1e-9 in closed form with DAQP; 1e-6 with a binding W box through OSQP, whose dualised QP
    reaches the cap on a few steps here: the C falls back on the same steps as Python)."""
    from rtmhempc.worstcase import concavity

    make = lambda **kw: rm.examples.van_der_pol_problem(G=G_VDP, Qe=50.0, **kw)  # noqa: E731
    _, Gw, _ = concavity(make(disturbance="worst_case", Qwc=1e9))
    p = make(disturbance="worst_case", Qwc=2.0 * np.linalg.eigvalsh(Gw.T @ Gw).max(),
             w_bounds=box)
    g = rm.codegen.generate(p, tmp_path / "gen", precision="double", prefix="wg_",
                            x_prior=[0, 0], verbose=False,
                            solver_options=None)
    c = g.build(x_prior=[0, 0])
    py = rm.SimultaneousController(p, [0, 0], solver=g.qp_solver, solver_options=g.solver_options)
    x = np.array([1.5, -1.0])
    tol = 1e-9 if box is None else 1e-6
    ok, wmax = 0, 0.0
    for k in range(30):
        y = np.asarray(p.model.h(x)).ravel()
        up, uc = py.step(y), c.step(y)
        assert py.last.status == c.last.status, (k, py.last.faults, c.last.faults)
        np.testing.assert_allclose(uc, up, atol=tol, err_msg=f"u at step {k}")
        assert c.worst_case_w.shape == (10, 1)
        if py.last.status == "ok":
            ok += 1
            np.testing.assert_allclose(c.worst_case_w, py.worst_case_w, atol=tol, err_msg=f"w {k}")
            wmax = max(wmax, float(np.abs(c.worst_case_w).max()))
        x = np.asarray(p.model.F(x, up)).ravel()
    assert ok >= (30 if box is None else 25), ok
    if box is not None:
        assert np.isclose(wmax, box[1], rtol=1e-6)            # the box binds


def test_validate_with_channels_and_blocks():
    """validate() rolls the LTV solution out through G (its cost gap is the NLP's, not garbage)."""
    p = _vdp(G=G_VDP, Qe=50.0, u_blocks=[1, 1, 3, 3])
    r = rm.validate(p, [1.5, -1.0], [0.0, 0.0], steps=10, sqp_iterations=1).summary()["per_step"]
    assert r["abs_du"]["max"] < 1e-2 and r["rel_cost_gap"]["max"] < 5e-2
    assert r["violation"]["max"] <= 1e-9


def test_m4_float_quadrotor_channels_and_blocks_under_qemu(tmp_path):
    """The quadrotor with noise on its 6 velocity/rate states and u_blocks = [1, 1, 2, 3, 4, 4],
    float on the Cortex-M4F under QEMU, on the dense path (``qp_solver="daqp"``; the default,
    the structured path, is tests/test_riccati_c.py's): no fallback, the inputs of the double
    Python twin to 5e-2; flash and RAM as measured (softened QP on: RAM 527 608 B, flash
    126 436 B on 100 steps; the bounds here guard against growth)."""
    import shutil
    from rtmhempc.codegen import target as ct

    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None:
        pytest.fail("arm-none-eabi-gcc and qemu-system-arm are required for the Cortex-M4 "
                    "tests (apt: gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    p, x0, xp = rm.examples.quadrotor_case(noise="velocities", u_blocks=[1, 1, 2, 3, 4, 4])
    assert p.nw == 6 and len(p.u_blocks) == 6
    g = rm.codegen.generate(p, tmp_path / "gen", precision="float", prefix="quad_",
                            target="cortex-m4", x_prior=xp, verbose=False, qp_solver="daqp")
    assert g.dims["nz"] == 12 + 10 * 6 + 6 * 4
    cl = ct.record_closed_loop(p, x0, xp, 40, solver_options=g.solver_options, solver=g.qp_solver)
    res = ct.build_cortex_m4(g, tmp_path / "m4", cl.y, x_prior=xp)
    ct.run_cortex_m4(res, p.model.nu, "float", timeout=1200)
    rep = res.report(cl.u)
    assert rep["steps"] == 40 and rep["fallback_steps"] == 0, rep
    assert rep["max_abs_u_diff"] <= 5e-2, rep
    assert rep["flash_bytes"] <= 512 * 1024, rep
    assert rep["ram_bytes"] <= 560_000, rep
