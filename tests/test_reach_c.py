"""A QP solution the solver calls usable but whose states lie more than the state box's width
outside the box is a failed QP (controllers.out_of_reach, rtm_step.c in_reach): the softened
QP, else the fallback, and the fault ``qp_failed``, in Python and in the generated C alike, on
every solver path (a "solved" solution with non-finite entries: tests/test_faults.py)."""
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.controllers import out_of_reach

#: the nominal is held in +-0.05 (nominal_bounds; no state bounds, so nothing in the QP holds
#: the states): the measurements 0.5 and 1.0 at k = 3, 4 pull the estimate past 0.15, more than
#: the box's width outside it; once they have left the window (Ne = 4) the steps solve again
Y = [0.0, 0.0, 0.01, 0.5, 1.0, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0]


def reach_problem(boxed=False):
    """``boxed``: the example's state bounds +-5 in the QP too; the hard QP's solution is out
    of reach, so is the softened QP's that follows it (qp_failed, then the fallback)."""
    b = rm.examples.van_der_pol_problem(Ne=4, Nc=5)
    return b.replace(x_bounds=b.x_bounds if boxed else None, nominal_bounds=(-0.05, 0.05))


def untagged(faults):
    """A fault without its part's tag (the C binding of the independent scheme reports the
    MHE's ``qp_failed`` where Python names it ``mhe_failed``)."""
    return tuple(sorted(f.replace("mhe_", "qp_").replace("mpc_", "qp_").replace("qp_reanchored",
                                                                            "reanchored")
                        for f in faults))


def run(ctrl):
    out = []
    for y in Y:
        u = ctrl.step([y])
        out.append((ctrl.last.status, ctrl.last.qp_status, untagged(ctrl.last.faults), u.copy(),
                    ctrl.x_hat.copy()))
    return out


def assert_fault_then_recovery(out):
    st = [o[0] for o in out]
    assert st[3] == "fallback" and "qp_failed" in out[3][2] and out[3][1] == "failed", out[3]
    assert st[:3] == ["ok"] * 3 and st[-3:] == ["ok"] * 3, st
    for o in out:                              # the applied inputs and estimates stay sane
        assert np.abs(o[3]).max() <= 5.0 and np.abs(o[4]).max() <= 0.15, o


def test_out_of_reach_rule():
    lo, hi = np.array([-5.0, 0.0, 2.0]), np.array([5.0, 1.0, 2.0])
    assert not out_of_reach(np.array([[14.9, -0.99, 2.9]]), lo, hi)
    assert out_of_reach(np.array([[-15.1, 0.5, 2.0]]), lo, hi)      # width 10 below -5
    assert out_of_reach(np.array([[0.0, 2.01, 2.0]]), lo, hi)       # width 1 above 1
    assert out_of_reach(np.array([[0.0, 0.5, 4.1]]), lo, hi)        # zero width: max(1, |2|)
    assert out_of_reach(np.array([[np.nan, 0.5, 2.0]]), lo, hi)


@pytest.mark.parametrize("solver", ["daqp", "osqp", "riccati"])
@pytest.mark.parametrize("boxed", [False, True])
def test_python_solution_out_of_reach_is_a_failed_qp(solver, boxed):
    c = rm.SimultaneousController(reach_problem(boxed), [0.0, 0.0], solver=solver)
    calls = []
    if boxed:                                  # the softened QP is tried, and refused too
        solve_soft = c.solver._solve_soft
        c.solver._solve_soft = lambda *a: calls.append(1) or solve_soft(*a)
    assert_fault_then_recovery(run(c))
    assert len(calls) >= (1 if boxed else 0)


@pytest.mark.parametrize("solver, scheme, boxed", [
    ("daqp", "simultaneous", False), ("osqp", "simultaneous", True),
    ("riccati", "simultaneous", True), ("daqp", "simultaneous", True),
    ("daqp", "independent", False)])
def test_c_agrees_on_the_out_of_reach_fault(tmp_path, solver, scheme, boxed):
    """boxed: the softened QP (generated with soften=True) is tried and refused too."""
    p = reach_problem(boxed)
    g = rm.codegen.generate(p, tmp_path / "gen", prefix="rch_", qp_solver=solver, scheme=scheme,
                            verbose=False, soften=True if boxed else None)
    c = run(g.build(x_prior=[0.0, 0.0]))
    cls = rm.IndependentController if scheme == "independent" else rm.SimultaneousController
    py = run(cls(p, [0.0, 0.0], solver=g.qp_solver, solver_options=g.solver_options))
    if scheme == "simultaneous":
        assert_fault_then_recovery(py)
    for k, (a, b) in enumerate(zip(c, py)):
        assert a[:3] == b[:3], (k, a, b)
        np.testing.assert_allclose(a[3], b[3], atol=1e-6, err_msg=str(k))
        np.testing.assert_allclose(a[4], b[4], atol=1e-6, err_msg=str(k))
