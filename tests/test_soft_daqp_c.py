"""The softened QP of the generated C through DAQP (issue 14 item 4), against Python's.

With ``qp_solver="daqp"`` the C solves the softened QP in the hard QP's DAQP workspace, in the
form of :class:`rtmhempc.soft.DAQPSoftCondenser` (DAQP soft constraints; one slack variable per
V row whose slack enters Psi_E), as Python's ``solver="daqp"`` does. Double: softened steps
equal Python's to 1e-10 (measured 1.3e-13 and 3.7e-12, same iteration counts); float: within
3e-4 of double Python for a start outside X (measured 2.6e-5), 1e-2 around a 1e3 outlier
(measured 3.2e-3). The Cortex-M4F replay (QEMU) shows SOFTENED steps with Python's inputs
(within 2e-3: measured 1.3e-4).
"""
import numpy as np
import pytest

import rtmhempc as rm
import rtmhempc.codegen.target as ct
from rtmhempc.soft import DAQPSoftCondenser, SoftCondenser

#: measured: double 1.3e-13 (start outside X) / 3.7e-12 (outlier); float per case below
TOL_DOUBLE = 1e-10
TOL_FLOAT = {"x": 3e-4, "v": 1e-2, "m4": 2e-3}       # measured 2.6e-5, 3.2e-3, 1.3e-4


def vdp(**kw):
    return rm.examples.van_der_pol_problem(Ne=6, Nc=8, v_bounds=(-0.5, 0.5), **kw)


def side_by_side(problem, c, x0, steps, outlier=None):
    """Python (solver="daqp") and C on the Python closed loop; (infos, |du|, |dx_hat|)."""
    py = rm.SimultaneousController(problem, [0.0, 0.0])
    c.reset([0.0, 0.0], [0.0])
    x = np.asarray(x0, float)
    infos, du, dx = [], [], []
    for k in range(steps):
        y = np.asarray(problem.model.h(x), float).reshape(-1)
        if outlier is not None and k == outlier[0]:
            y = y + outlier[1]
        up, uc = py.step(y), c.step(y)
        infos.append((py.last, c.last))
        du.append(np.max(np.abs(up - uc)))
        dx.append(np.max(np.abs(py.x_hat - c.x_hat)))
        x = np.asarray(problem.model.F(x, up), float).reshape(-1)
    return infos, np.array(du), np.array(dx)


@pytest.fixture(scope="module")
def gens(tmp_path_factory):
    """(problem, C controller) per (case, precision): "x" a start outside X, "v" an outlier."""
    out = {}
    for case, kw in (("x", dict(x_bounds=(-1.0, 1.0))), ("v", {})):
        p = vdp(**kw)
        for prec in ("double", "float"):
            g = rm.codegen.generate(p, tmp_path_factory.mktemp(f"sd_{case}_{prec}") / "gen",
                                    precision=prec, prefix=f"sd{case}{prec[0]}_", verbose=False)
            assert g.qp_solver == "daqp" and g.soften and not (g.out_dir / "osqp").exists()
            out[case, prec] = p, g.build()
    return out


@pytest.mark.parametrize("prec", ["double", "float"])
def test_c_softened_steps_equal_python(gens, prec):
    """True state outside X (x0 = (1.8, 1.8), |x| <= 1): the first steps are softened in both,
    with the same statuses, faults and violations; the state slack is a DAQP soft constraint."""
    p, c = gens["x", prec]
    infos, du, dx = side_by_side(p, c, [1.8, 1.8], 40)
    soft = [k for k, (a, b) in enumerate(infos) if b.status == "softened"]
    assert soft and soft[0] == 0 and len(soft) >= 5
    tol = TOL_DOUBLE if prec == "double" else TOL_FLOAT["x"]
    for a, b in infos:
        assert (a.status, a.faults) == (b.status, b.faults), (a, b)
        assert abs(a.violation - b.violation) <= tol * max(1.0, a.violation)
    assert np.max(du[soft]) <= tol and np.max(du) <= tol and np.max(dx) <= tol, (du, dx)
    if prec == "double":    # same DAQP iterations
        assert all(a.iterations == b.iterations for a, b in infos)
    assert all(b.status == "ok" for _, b in infos[-10:])


@pytest.mark.parametrize("prec", ["double", "float"])
def test_c_outlier_softened_with_v_slacks_equal_python(gens, prec):
    """A 1e3 outlier beyond V: softened while it is in the window (the V slack variables of the
    softened QP, coupled to Psi_E), then ok again; C = Python."""
    p, c = gens["v", prec]
    infos, du, dx = side_by_side(p, c, [1.0, -0.5], 45, outlier=(30, 1e3))
    soft = [k for k, (a, b) in enumerate(infos) if b.status == "softened"]
    assert soft == list(range(30, 30 + p.Ne + 1))
    assert [a.status for a, _ in infos] == [b.status for _, b in infos]
    assert all(b.violation > 900 for _, b in (infos[k] for k in soft))
    assert np.max(du) <= (TOL_DOUBLE if prec == "double" else TOL_FLOAT["v"]), du


def test_daqp_softened_qp_is_the_slack_pair_qp():
    """DAQPSoftCondenser's QP (soft constraints, one slack per coupled V row) solves
    SoftCondenser's slack-pair QP: its solution, written as slack pairs, has the pair QP's
    optimal objective (they differ only by the small slack weight DAQP_REGULARISATION, which
    the pair form leaves off the coupled V slacks)."""
    from rtmhempc.qp import make_backend

    for kw, y, nt in ((dict(x_bounds=(-1.0, 1.0)), 0.9, 7), ({}, 40.0, 7)):
        p = vdp(**kw)
        ctrl = rm.SimultaneousController(p, [1.8, 1.8] if kw else [0.0, 0.0])
        for _ in range(3):
            ctrl.step([y])
        sv = ctrl.solver
        qp = sv.cond.build(3, sv.x0bar, sv.wbar, sv.ubar, np.full((4, 1), y), np.zeros((3, 1)),
                           sv.x0bar, p.P0_inv, np.zeros(1), None, np.ones((4, 1), bool))
        opts = dict(unconstrained_first=False, iter_limit=1000)
        sn, sp = DAQPSoftCondenser(sv.cond), SoftCondenser(sv.cond)
        assert sn.nt == nt and sn.ns == sp.ns
        qn, qs = sn.soften(qp), sp.soften(qp)
        rn = make_backend(sn, "daqp", opts).solve(qn, None, None)
        rp = make_backend(sp, "daqp", opts).solve(qs, None, None)
        assert rn.status == rp.status == "solved"
        n = len(qp.g)
        z, az = rn.x[:n], qp.A @ rn.x[:n]
        s = np.where(np.isin(sp.rows, sn.t_rows), 0.0,
                     np.maximum(qp.l[sp.rows] - az[sp.rows], 0)
                     - np.maximum(az[sp.rows] - qp.u[sp.rows], 0))   # l <= a z + s <= u
        s[np.searchsorted(sp.rows, sn.t_rows)] = rn.x[n:]
        x = np.concatenate([z, np.maximum(s, 0), np.maximum(-s, 0)])
        f = lambda v: 0.5 * v @ qs.H @ v + qs.g @ v  # noqa: E731
        assert np.all(qs.A @ x >= qs.l - 1e-5) and np.all(qs.A @ x <= qs.u + 1e-5)
        assert f(x) - f(rp.x) <= 1e-6 * abs(f(rp.x)), (f(x), f(rp.x))
        np.testing.assert_allclose(z, rp.x[:n], atol=1e-2)
        assert abs(sn.split(rn.x)[1] - sp.split(rp.x)[1]) <= 1e-3 * sp.split(rp.x)[1]


def test_m4_qemu_replay_softened_steps_match_python(tmp_path):
    """Cortex-M4F (QEMU), float van der Pol Ne = Nc = 10 with a V box: a start outside X and a
    measurement outside V. The firmware reports SOFTENED on the steps Python softens, with
    Python's inputs to the float tolerance."""
    ct.require_arm_toolchain()
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10, v_bounds=(-0.5, 0.5), x_bounds=(-1.0, 1.0))
    g = rm.codegen.generate(p, tmp_path / "gen", precision="float", prefix="vdp_",
                            target="cortex-m4", verbose=False)
    assert g.soften
    rec = ct.record_closed_loop(p, [1.8, 1.8], [0.0, 0.0], 50, solver_options=g.solver_options,
                                warn=False)
    Y = rec.y.copy()
    Y[35] += 25.0                                         # outside V
    ref = ct.reference_on_measurements(p, Y, [0.0, 0.0], solver_options=g.solver_options,
                                       warn=False)
    py = rm.SimultaneousController(p, [0.0, 0.0], solver_options=g.solver_options)
    st_py = []
    for y in Y:
        py.step(y)
        st_py.append(py.last.status)
    res = ct.build_cortex_m4(g, tmp_path / "m4", Y, [0.0, 0.0])
    ct.run_cortex_m4(res, 1, "float")
    names = {0: "ok", 1: "fallback", 3: "softened"}
    st_c = [names[int(s)] for s in res.status]
    assert st_c == st_py
    soft = [k for k, s in enumerate(st_c) if s == "softened"]
    assert soft and soft[0] == 0 and 35 in soft, st_c
    rep = res.report(ref.u)
    assert rep["fallback_steps"] == 0 and rep["softened_steps"] == len(soft), rep
    assert rep["max_abs_u_diff"] <= TOL_FLOAT["m4"], rep
    # with the V box the softened QP has 11 slack variables and 53 soft constraints: measured
    # 51 604 B flash, 68 100 B RAM (without a V box, the budget test in test_codegen.py: 64 / 48 KiB)
    assert res.flash_bytes <= 64 * 1024 and res.ram_bytes <= 72 * 1024, rep
