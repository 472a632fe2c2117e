"""The structured path (solver="riccati"): the multistage QP of a window solved by the Riccati
recursion and the interior point equals DAQP on the dense condensed QP, on the recorded QPs of the
example loops; softened, capped and refused cases; long horizons the dense path refuses."""
import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp

import rtmhempc as rm
from rtmhempc.condense import Condenser
from rtmhempc.qp import DAQPBackend, RiccatiBackend
from rtmhempc.riccati import MultistageQP, lq_solve, solve
from rtmhempc.stages import StageCondenser

from conftest import vdp_noise

#: noise on the velocity of van der Pol only (nw = 1)
G_VDP = np.array([[0.3], [1.0]])


def _cases():
    cp, cp_x0, cp_xp = rm.examples.cart_pole_case()
    rmp, rm_x0, rm_xp = rm.examples.rotating_masses_case()
    w, v = vdp_noise()
    # noise channels and input blocks: held inputs carried in the stage state, rates between
    # blocks (Rd, du_bounds), the noise entering through G, its box of size nw
    vgb = rm.examples.van_der_pol_problem(eps=1.0, Ne=6, Nc=8).replace(
        G=G_VDP, Qe=50.0, w_bounds=(-0.3, 0.3), u_blocks=[1, 1, 3, 3], Rd=2.0,
        du_bounds=(-0.5, 0.5))
    qd, qd_x0, qd_xp = rm.examples.quadrotor_case(noise="velocities", u_blocks=[1, 1, 2, 3, 4, 4])
    return {"vdp": (rm.examples.van_der_pol_problem(), [1.5, -1.0], [0.0, 0.0], w, v),
            "vdp G+blocks": (vgb, [1.5, -1.0], [0.0, 0.0], None,
                             rm.sim.uniform_noise(-0.01, 0.01)),
            "quadrotor G+blocks": (qd, qd_x0, qd_xp, None, rm.sim.uniform_noise(-0.01, 0.01)),
            "cart-pole": (cp, cp_x0, cp_xp, None, rm.sim.uniform_noise(-0.005, 0.005)),
            "rotating masses": (rmp, rm_x0, rm_xp, None, rm.sim.uniform_noise(-0.01, 0.01))}


def _recorded_builds(cls, problem, x0, xp, w, v, steps):
    """``(role, args, kwargs)`` of every QP build of a dense (DAQP) closed loop."""
    ctrl = cls(problem, x_prior=xp, solver="daqp")
    rec = []
    for sv in ([ctrl.solver] if hasattr(ctrl, "solver") else [ctrl.mhe, ctrl.mpc]):
        def wrap(*a, _orig=sv.cond.build, _sv=sv, **k):
            rec.append((_sv, a, k))
            return _orig(*a, **k)
        sv.cond.build = wrap
    rm.closed_loop(ctrl, x0, steps, w=w, v=v, seed=0)
    return rec


@pytest.mark.parametrize("name", ["vdp", "cart-pole", "rotating masses", "vdp G+blocks",
                                  "quadrotor G+blocks"])
@pytest.mark.parametrize("cls", [rm.SimultaneousController, rm.IndependentController])
def test_recorded_qps_equal_daqp_dense(name, cls):
    problem, x0, xp, w, v = _cases()[name]
    rec = _recorded_builds(cls, problem, x0, xp, w, v, steps=30)
    stage_conds, worst, ipm = {}, 0.0, 0
    for sv, a, k in rec:
        cond = sv.cond
        qp = Condenser.build(cond, *a, **k)
        qs, d = sv._scaled(qp)
        dense = DAQPBackend(cond).solve(qs)
        assert dense.status == "solved"
        zd = dense.x * d
        sc = stage_conds.setdefault(cond.role, StageCondenser(cond.problem, cond.role))
        res = RiccatiBackend(sc).solve(sc.build(*a, **k))
        assert res.status == "solved"
        worst = max(worst, np.abs(res.x - zd).max() / max(1.0, np.abs(zd).max()))
        ipm += res.iterations > 0
    assert worst <= 1e-8
    assert ipm > 0          # some steps have active bounds: the interior point ran


def _random_stage_qp(rng, dims, x0_fixed):
    """A random convex multistage QP of stage sizes ``dims = [(nx_n, nq_n), ...]``."""
    N = len(dims) - 1
    Q, S, R, q, r, G, h, rate = [], [], [], [], [], [], [], []
    for nx, nq in dims:
        M = rng.standard_normal((nx + nq + 2, nx + nq))
        H = M.T @ M + 0.1 * np.eye(nx + nq)
        Q.append(H[:nx, :nx]); S.append(H[nx:, :nx]); R.append(H[nx:, nx:])
        q.append(rng.standard_normal(nx)); r.append(rng.standard_normal(nq))
        m = 3
        G.append(rng.standard_normal((m, nx + nq)))
        h.append(-0.3 - rng.random(m))
        rate.append(np.full(m, np.nan))
    A = [rng.standard_normal((dims[n + 1][0], dims[n][0])) * 0.5 for n in range(N)]
    B = [rng.standard_normal((dims[n + 1][0], dims[n][1])) for n in range(N)]
    b = [rng.standard_normal(dims[n + 1][0]) for n in range(N)]
    x0 = rng.standard_normal(dims[0][0]) if x0_fixed else None
    return MultistageQP(Q, S, R, q, r, A, B, b, G, h, rate, x0)


def _dense(qp):
    """The same QP with all stage variables stacked: (P, c, A_eq, b_eq, G, h, slices)."""
    sl, off = [], 0
    for Qn, Rn in zip(qp.Q, qp.R):
        nx, nq = Qn.shape[0], Rn.shape[0]
        sl.append((slice(off, off + nx), slice(off + nx, off + nx + nq)))
        off += nx + nq
    P = np.zeros((off, off)); c = np.zeros(off)
    rows_eq, rhs_eq, rows_in, rhs_in = [], [], [], []
    for n, (sx, sq) in enumerate(sl):
        P[sx, sx] = qp.Q[n]; P[sq, sx] = qp.S[n]; P[sx, sq] = qp.S[n].T; P[sq, sq] = qp.R[n]
        c[sx] = qp.q[n]; c[sq] = qp.r[n]
        Gr = np.zeros((len(qp.h[n]), off))
        Gr[:, sx.start:sq.stop] = qp.G[n]
        rows_in.append(-Gr); rhs_in.append(-qp.h[n])
        if n < qp.N:
            E = np.zeros((qp.A[n].shape[0], off))
            E[:, sx] = qp.A[n]; E[:, sq] = qp.B[n]; E[:, sl[n + 1][0]] -= np.eye(qp.A[n].shape[0])
            rows_eq.append(E); rhs_eq.append(-qp.b[n])
    if qp.x0 is not None:
        E = np.zeros((len(qp.x0), off)); E[:, sl[0][0]] = np.eye(len(qp.x0))
        rows_eq.append(E); rhs_eq.append(qp.x0)
    return P, c, np.vstack(rows_eq), np.concatenate(rhs_eq), np.vstack(rows_in), \
        np.concatenate(rhs_in), sl


@pytest.mark.parametrize("x0_fixed", [False, True])
def test_interior_point_equals_a_dense_reference_with_stage_varying_sizes(x0_fixed):
    rng = np.random.default_rng(3)
    dims = [(3, 2), (3, 1), (4, 2), (4, 0), (2, 2)]   # a last stage with its own variables
    qp = _random_stage_qp(rng, dims, x0_fixed)
    P, c, Ae, be, Gi, hi, sl = _dense(qp)
    ref = qpsolvers.solve_qp(sp.csc_matrix(P), c, sp.csc_matrix(Gi), hi, sp.csc_matrix(Ae), be,
                             solver="clarabel", tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                             tol_feas=1e-12)
    sol = solve(qp)
    assert sol.status == "solved" and sol.iterations > 0
    z = np.concatenate([np.concatenate([x, u]) for x, u in zip(sol.xs, sol.qs)])
    assert np.abs(z - ref).max() < 1e-7
    # the equality-only pass alone: the KKT system of the stacked problem
    xs, qs, _ = lq_solve(qp.Q, qp.S, qp.R, qp.q, qp.r, qp.A, qp.B, qp.b, qp.x0)
    K = np.block([[P, Ae.T], [Ae, np.zeros((len(be), len(be)))]])
    exact = np.linalg.solve(K, np.concatenate([-c, be]))[:len(c)]
    z = np.concatenate([np.concatenate([x, u]) for x, u in zip(xs, qs)])
    assert np.abs(z - exact).max() < 1e-10


def test_soft_sides_are_an_exact_l1_penalty():
    """An infeasible hard QP: the soft sides' solution equals the dense QP with explicit
    slacks (rate rho, quadratic reg), and the hard solve reports infeasibility."""
    rng = np.random.default_rng(5)
    dims = [(2, 1)] * 4 + [(2, 0)]
    qp = _random_stage_qp(rng, dims, True)
    # x_1[0] >= 5 and x_1[0] <= 4: infeasible as hard rows
    qp.G[1] = np.vstack([qp.G[1], [[1.0, 0.0, 0.0]], [[-1.0, 0.0, 0.0]]])
    qp.h[1] = np.concatenate([qp.h[1], [5.0, -4.0]])
    qp.rate[1] = np.concatenate([qp.rate[1], [np.nan, np.nan]])
    hard = solve(qp, iter_limit=25)
    assert hard.status == "infeasible"
    qp.rate[1][-2:] = 10.0
    qp.reg = 1e-3
    sol = solve(qp, iter_limit=50)
    assert sol.status == "solved"
    P, c, Ae, be, Gi, hi, sl = _dense(qp)
    n, ns = len(c), 2
    Ps = np.zeros((n + ns, n + ns)); Ps[:n, :n] = P; Ps[n:, n:] = qp.reg * np.eye(ns)
    cs = np.concatenate([c, [10.0, 10.0]])
    Gs = np.hstack([Gi, np.zeros((len(hi), ns))])
    k = sum(len(h) for h in qp.h[:1]) + len(qp.h[1]) - 2
    Gs[k, n] = Gs[k + 1, n + 1] = -1.0          # -(G z - h) - sig <= 0
    Gs = np.vstack([Gs, np.hstack([np.zeros((ns, n)), -np.eye(ns)])])
    hs = np.concatenate([hi, np.zeros(ns)])
    ref = qpsolvers.solve_qp(sp.csc_matrix(Ps), cs, sp.csc_matrix(Gs), hs,
                             sp.csc_matrix(np.hstack([Ae, np.zeros((len(be), ns))])), be,
                             solver="clarabel", tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                             tol_feas=1e-12)
    z = np.concatenate([np.concatenate([x, u]) for x, u in zip(sol.xs, sol.qs)])
    assert np.abs(z - ref[:n]).max() < 1e-6
    assert np.abs(sol.sig - ref[n:]).max() < 1e-6 and sol.sig.sum() > 0.5


def test_long_cart_pole_constructs_and_regulates():
    """Nc = 60 (3 s): the dense condensed Hessian is singular to double precision and the dense
    path refuses it; the structured path builds and regulates the pole."""
    problem, x0, xp = rm.examples.cart_pole_case(Nc=60)
    with pytest.raises(ValueError, match="singular"):
        rm.SimultaneousController(problem, x_prior=xp, solver="daqp")
    ctrl = rm.SimultaneousController(problem, x_prior=xp, solver="riccati")
    cl = rm.closed_loop(ctrl, x0, 60, seed=0)
    assert all(i.status == "ok" for i in cl.info)
    assert np.abs(cl.x[-1]).max() < 0.05 < np.abs(cl.x[0]).max()


def test_independent_controller_on_the_structured_path():
    problem, x0, xp, w, v = _cases()["vdp"]
    a = rm.closed_loop(rm.IndependentController(problem, xp, solver="daqp"), x0, 25, w=w, v=v)
    b = rm.closed_loop(rm.IndependentController(problem, xp, solver="riccati"), x0, 25, w=w, v=v)
    assert np.abs(a.u - b.u).max() < 1e-6
    assert all(i.status == "ok" for i in b.info)


def test_infeasible_hard_qp_is_softened():
    """A state box the measured plant already violates: the hard QP cannot be met, the
    softened one (exact L1 penalty on the state rows) is solved and reported."""
    p = rm.examples.van_der_pol_problem(Ne=5, Nc=5, x_bounds=([-0.5, -0.5], [0.5, 0.5]),
                                        v_bounds=([-0.1], [0.1]))
    ctrl = rm.SimultaneousController(p, x_prior=[0.0, 0.0], solver="riccati")
    infos = []
    for y in (0.3, 0.9, 1.2):
        ctrl.step([y])
        infos.append(ctrl.last)
    assert any(i.status == "softened" for i in infos)
    soft = [i for i in infos if i.status == "softened"]
    assert all("qp_infeasible" in i.faults and i.violation > 0 for i in soft)
    # the same exact penalty as the dense path's softened QP
    dense = rm.SimultaneousController(p, x_prior=[0.0, 0.0], solver="daqp")
    for y, i in zip((0.3, 0.9, 1.2), infos):
        dense.step([y])
        assert dense.last.status == i.status
        assert np.abs(dense.last.u - i.u).max() < 1e-4
        assert abs(dense.last.violation - i.violation) < 1e-4


def test_iteration_cap_is_reported():
    problem, x0, xp, w, v = _cases()["vdp"]
    ctrl = rm.SimultaneousController(problem, xp, solver="riccati",
                                     solver_options=dict(iter_limit=1))
    cl = rm.closed_loop(ctrl, x0, 25, w=w, v=v)
    capped = [i for i in cl.info if i.iterations == 1]
    assert capped and all(i.status == "fallback" and i.qp_status == "max_iter_reached"
                          and "qp_max_iter_reached" in i.faults for i in capped)


def test_refusals_name_the_argument():
    p = rm.examples.van_der_pol_problem(Ne=3, Nc=4, disturbance="worst_case", Qwc=1e6)
    with pytest.raises(ValueError, match="riccati.*worst_case"):
        rm.SimultaneousController(p, x_prior=[0.0, 0.0], solver="riccati")
    p = rm.examples.van_der_pol_problem(Ne=5, Nc=5)
    with pytest.raises(ValueError, match="iter_limit"):
        rm.SimultaneousController(p, [0.0, 0.0], solver="riccati", solver_options=dict(iter_limit=0))
    with pytest.raises(ValueError, match="'eps'"):
        rm.SimultaneousController(p, [0.0, 0.0], solver="riccati", solver_options=dict(eps=1))
    with pytest.raises(ValueError, match="v_huber.*solver='riccati'"):
        rm.SimultaneousController(p.replace(v_huber=0.02), [0.0, 0.0], solver="riccati")
