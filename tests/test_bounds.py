"""Run-time bounds (issue 20 item 5): step(..., x_bounds=, u_bounds=, du_bounds=) holds from the
step it is given until changed, is validated within the constraint pattern fixed by the problem,
is transactional, and the softened QP softens the new bounds; C set_bounds = Python."""
import ctypes

import numpy as np
import pytest

import rtmhempc as rm

INF = np.inf


def _vdp(**kw):
    return rm.examples.van_der_pol_problem(Ne=6, Nc=8, **kw)


def _schedule(k):
    """Bounds changed at run time: u tightened at k = 2, the rate at k = 6, a state box at 10
    that the state violates (softened), everything back at 14."""
    return {2: dict(u_bounds=(-0.5, 0.5)), 6: dict(du_bounds=(-0.1, 0.1)),
            10: dict(x_bounds=(-0.05, 0.05)),
            14: dict(x_bounds=(-5, 5), u_bounds=(-5, 5), du_bounds=(-2, 2))}.get(k, {})


def _run(c, p, steps=24, x0=(1.5, -1.0)):
    x, U, S = np.array(x0, float), [], []
    for k in range(steps):
        y = np.asarray(p.model.h(x)).ravel()
        U.append(c.step(y, **_schedule(k)))
        S.append(c.last.status)
        x = np.asarray(p.model.F(x, U[-1])).ravel()
    return np.array(U)[:, 0], S


@pytest.mark.parametrize("Ctrl", [rm.SimultaneousController, rm.IndependentController])
def test_runtime_bounds_hold_from_their_step(Ctrl):
    """|u| <= 0.5 from k = 2 (larger before), |du| <= 0.1 from k = 6, a state box the state
    violates at k = 10 is softened (status 'softened'), the problem's bounds back at 14."""
    p = _vdp()
    u, S = _run(Ctrl(p, [0.0, 0.0]), p)
    assert np.abs(u[:2]).max() > 0.5
    assert np.abs(u[2:14]).max() <= 0.5 + 1e-9
    assert np.abs(np.diff(u[5:14])).max() <= 0.1 + 1e-9
    assert "softened" in S[10:14] and S[:10].count("softened") == 0
    assert np.abs(np.diff(u[14:17])).max() > 0.1 or np.abs(u[14:]).max() > 0.5


def test_runtime_state_bound_in_the_estimator():
    """Batch reactor, x >= 0 in the problem (upper sides infinite, so they have rows): x <= 0.4 on
    cA from k = 30 holds from that step; it holds until changed (reset keeps it)."""
    X, Y = rm.examples.batch_reactor_data(60, seed=0)
    p, _, xp = rm.examples.batch_reactor_case()
    est = rm.Estimator(p, xp)
    XH = []
    for k, y in enumerate(Y):
        kw = dict(x_bounds=([0, 0, 0], [0.004, INF, INF])) if k == 30 else {}
        XH.append(est.step(y, **kw))
    XH = np.array(XH)
    assert XH[:30, 0].max() > 0.004 and XH[30:, 0].max() <= 0.004 + 1e-9
    est.reset()
    assert est.step(Y[0])[0] <= 0.004 + 1e-9


def test_runtime_bounds_are_validated_and_transactional():
    p = _vdp(x_bounds=([-5, -INF], [5, INF]))
    c = rm.SimultaneousController(p, [0.0, 0.0])
    c.step([0.1])
    before = (c.window.k, c.bounds.current)
    for kw, match in [(dict(u_bounds=(1, -1)), "lower bound 1.0 > upper bound -1.0"),
                      (dict(x_bounds=([-1, -1], [1, 1])), "component 1 has no bound"),
                      (dict(du_bounds=(0.1, 0.2)), "must contain 0"),
                      (dict(u_bounds=([0, 1],)), "must be a .lower, upper. pair")]:
        with pytest.raises((ValueError, TypeError), match=match):
            c.step([0.1], **kw)
        assert (c.window.k, c.bounds.current) == before
    c.step([0.1], x_bounds=([-1, -INF], [1, INF]))
    assert c.bounds.current["x"].upper[0] == 1.0 and c.solver.cond.xup[0] == 1.0
    e = rm.Estimator(rm.examples.batch_reactor_problem(constrained=False), [1, 0, 4])
    with pytest.raises(ValueError, match="component 0 has no bound"):
        e.step([30.0], x_bounds=(0, None))


@pytest.mark.parametrize("scheme", ["simultaneous", "independent"])
def test_runtime_bounds_c_equals_python(tmp_path, scheme):
    """The schedule above through <prefix>set_bounds: C = Python to 1e-9 in u (double), the
    softened steps alike; the C refuses a finite bound where the generated pattern has none."""
    p = _vdp(x_bounds=([-5, -5], [5, 5]))
    g = rm.codegen.generate(p, tmp_path / "gen", prefix=f"vb{scheme[0]}_", verbose=False,
                            scheme=scheme)
    c = g.build(build_dir=tmp_path / "build")
    Py = rm.SimultaneousController if scheme == "simultaneous" else rm.IndependentController
    py = Py(p, [0.0, 0.0], solver_options=g.solver_options)
    uc, Sc = _run(c, p)
    up, Sp = _run(py, p)
    np.testing.assert_allclose(uc, up, atol=1e-9, rtol=0)
    assert Sc == Sp and "softened" in Sc
    if scheme == "independent":
        return
    p2 = _vdp(x_bounds=([-5, -INF], [5, INF]))
    g2 = rm.codegen.generate(p2, tmp_path / "gen2", prefix="vbe_", verbose=False)
    c2 = g2.build(build_dir=tmp_path / "build2")
    lo, up2 = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    R = ctypes.POINTER(ctypes.c_double)
    assert c2._f["set_bounds"](lo.ctypes.data_as(R), up2.ctypes.data_as(R), None, None, None,
                               None) == 2
    lo[1], up2[1] = -INF, INF
    assert c2._f["set_bounds"](lo.ctypes.data_as(R), up2.ctypes.data_as(R), None, None, None,
                               None) == 0
