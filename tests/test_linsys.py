"""The step's two speed-ups (issue #6): the dense reduced-KKT linear-system solver of
the generated OSQP workspace (``linsys="dense"``) and the unconstrained minimiser
tried before OSQP (``unconstrained_first``).

Tolerances (a small multiple of the measured difference, written next to each):
generated C with either linear-system solver equals the Python controller to 1e-11
in u over 100 closed-loop steps (OSQP eps 1e-9; measured 3.7e-13 dense, 5.9e-13
QDLDL); the unconstrained minimiser solves the KKT conditions to 1e-13 and equals
OSQP's solution (eps 1e-10) to 1e-10.
"""
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.condense import INF, CondensedQP
from rtmhempc.qp import OSQPBackend, QpsolversBackend, unconstrained_minimiser

TIGHT = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=4000)
EVERY = dict(TIGHT, unconstrained_first=False)


def _pair(p, c, steps, opts, x0=(1.5, -1.0), noise=0.01):
    py = rm.SimultaneousController(p, [0.0, 0.0], solver="osqp", solver_options=opts)
    c.reset([0.0, 0.0], [0.0])
    rng = np.random.default_rng(3)
    x = np.asarray(x0, float)
    out = []
    for _ in range(steps):
        y = np.asarray(p.model.h(x), float).reshape(-1) + noise * rng.standard_normal(1)
        up, uc = py.step(y), c.step(y)
        out.append((up, uc, py.last.iterations, c.last.iterations))
        x = np.asarray(p.model.F(x, up), float).reshape(-1)
    U_py, U_c, it_py, it_c = (np.array(v) for v in zip(*out))
    return U_py, U_c, it_py, it_c


@pytest.fixture(scope="module")
def vdp():
    return rm.examples.van_der_pol_problem(Ne=10, Nc=10)


@pytest.fixture(scope="module")
def builds(vdp, tmp_path_factory):
    d = tmp_path_factory.mktemp("linsys")
    out = {}
    for linsys in ("dense", "qdldl"):
        g = rm.codegen.generate(vdp, d / linsys, precision="double", prefix=f"{linsys}_",
                                solver_options=EVERY, linsys=linsys, qp_solver="osqp")
        out[linsys] = (g, g.build())
    return out


@pytest.mark.parametrize("linsys", ["dense", "qdldl"])
def test_both_linear_system_solvers_equal_python(vdp, builds, linsys):
    g, c = builds[linsys]
    U_py, U_c, it_py, it_c = _pair(vdp, c, 100, EVERY)
    assert np.max(np.abs(U_py - U_c)) <= 1e-11       # measured 3.7e-13 / 5.9e-13
    assert np.all(it_c > 0)                           # OSQP ran on every step
    # same ADMM iterates up to round-off: the termination checks agree almost everywhere
    assert np.mean(it_py == it_c) >= 0.95


def test_dense_workspace_drops_qdldl_data(builds):
    dense = (builds["dense"][0].out_dir / "osqp" / "dense_qp_workspace.c").read_text()
    qdldl = (builds["qdldl"][0].out_dir / "osqp" / "qdldl_qp_workspace.c").read_text()
    assert "dense_qp_linsys" not in dense and "(LinSysSolver *)&dense_qp_dense" in dense
    assert "qdldl_qp_linsys_KKT_x" in qdldl and "qdldl_qp_dense" not in qdldl
    assert "#define RTM_LINSYS_DENSE 1" in (builds["dense"][0].out_dir / "dense_config.h").read_text()
    assert len(dense) < 0.5 * len(qdldl)              # KKT/L/permutation arrays gone


def test_c_shortcut_steps_are_pythons(vdp, tmp_path):
    g = rm.codegen.generate(vdp, tmp_path / "g", precision="double", prefix="sc_",
                            solver_options=TIGHT, qp_solver="osqp")
    assert g.solver_options["unconstrained_first"] is True
    U_py, U_c, it_py, it_c = _pair(vdp, g.build(), 100, TIGHT)
    assert np.max(np.abs(U_py - U_c)) <= 1e-11       # measured 2.1e-13
    assert np.mean((it_py == 0) == (it_c == 0)) >= 0.98
    assert 0 < np.sum(it_c == 0) < 100               # both paths taken: transient and regulation


def _qp(H, g, A, l, u):
    n = len(g)
    return CondensedQP(H=H, g=g, A=A, l=l, u=u, M=np.zeros((1, 1, n)), m=np.zeros((1, 1)),
                       JE=np.zeros((0, n)), rE=np.zeros(0), JC=np.zeros((0, n)), rC=np.zeros(0),
                       ne=0, zbar=np.zeros(n))


def _random_qp(seed, n=6, m=5):
    rng = np.random.default_rng(seed)
    J = rng.standard_normal((n + 2, n))
    return J.T @ J + 0.1 * np.eye(n), rng.standard_normal(n), rng.standard_normal((m, n))


def test_unconstrained_minimiser_is_the_solution_when_feasible():
    H, g, A = _random_qp(0)
    z_star = np.linalg.solve(H, -g)
    Az = A @ z_star
    qp = _qp(np.triu(H), g, A, Az - 1.0, np.where(np.arange(len(Az)) % 2, INF, Az + 1.0))
    z = unconstrained_minimiser(qp)                   # upper triangle only, as the C
    assert z is not None
    np.testing.assert_allclose(H @ z + g, 0.0, atol=1e-13)     # measured 1.3e-15
    ref = OSQPBackend(None, dict(eps_abs=1e-10, eps_rel=1e-10, max_iter=100000,
                                 unconstrained_first=False))
    ref.condenser = type("C", (), {"csc": staticmethod(lambda q: _csc(H, A)),
                                   "values": staticmethod(lambda q: (None, None))})()
    res = ref.solve(_qp(H, g, A, qp.l, qp.u))
    assert res.ok and res.iterations > 0
    np.testing.assert_allclose(z, res.x, atol=1e-10, rtol=0)   # OSQP at eps 1e-10: 3.8e-12


def _csc(H, A):
    import scipy.sparse as sp
    return sp.csc_matrix(np.triu(H)), sp.csc_matrix(A)


def test_unconstrained_minimiser_refuses_active_bounds_and_bad_data():
    H, g, A = _random_qp(1)
    Az = A @ np.linalg.solve(H, -g)
    assert unconstrained_minimiser(_qp(H, g, A, Az + 1e-9, Az + 1.0)) is None   # violated
    assert unconstrained_minimiser(_qp(H, g, A, Az - 1.0, Az + 1e-9)) is not None  # just inside
    H_ind = H.copy()
    H_ind[0, 0] = -1.0
    assert unconstrained_minimiser(_qp(H_ind, g, A, Az - 1, Az + 1)) is None      # not PD
    g_nan = g.copy()
    g_nan[0] = np.nan
    assert unconstrained_minimiser(_qp(H, g_nan, A, Az - 1, Az + 1)) is None


def test_shortcut_option_validated_and_off_for_comparisons(tmp_path, vdp):
    with pytest.raises(TypeError, match="unconstrained_first"):
        rm.SimultaneousController(vdp, [0.0, 0.0], solver_options={"unconstrained_first": "yes"})
    with pytest.raises(TypeError, match="unconstrained_first"):
        rm.codegen.generate(vdp, tmp_path, solver_options={"unconstrained_first": 1})
    with pytest.raises(ValueError, match="linsys"):
        rm.codegen.generate(vdp, tmp_path, linsys="cholmod")
    assert not QpsolversBackend(None, "clarabel").unconstrained_first
    assert QpsolversBackend(None, "clarabel", {"unconstrained_first": True}).unconstrained_first


def test_python_shortcut_changes_nothing_but_the_work(vdp):
    on = rm.closed_loop(rm.SimultaneousController(vdp, [0.0, 0.0], solver="osqp", solver_options=TIGHT),
                        [1.5, -1.0], 80)
    off = rm.closed_loop(rm.SimultaneousController(vdp, [0.0, 0.0], solver="osqp", solver_options=EVERY),
                         [1.5, -1.0], 80)
    # the shortcut's exact minimiser against OSQP's at eps 1e-9: measured 3.8e-8
    np.testing.assert_allclose(on.u, off.u, atol=1e-6, rtol=0)
    its_on = np.array([i.iterations for i in on.info])
    assert np.sum(its_on == 0) > 40 and np.all([i.iterations > 0 for i in off.info])
    assert all(i.status == "ok" and i.qp_status == "solved" for i in on.info)


def test_unconstrained_minimiser_skips_equality_rows():
    H, g, A = _random_qp(2)
    Az = A @ np.linalg.solve(H, -g)
    lo, up = Az - 1.0, Az + 1.0
    lo[0] = up[0] = Az[0]                 # satisfied exactly, still an equality row: OSQP's job
    assert unconstrained_minimiser(_qp(H, g, A, lo, up)) is None
