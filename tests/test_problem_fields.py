"""Problem is immutable and replace() carries every constructor argument over."""
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.problem import PROBLEM_FIELDS


def _same(a, b):
    if isinstance(a, rm.Bounds):
        return isinstance(b, rm.Bounds) and _same(a.lower, b.lower) and _same(a.upper, b.upper)
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b, equal_nan=True)
    return a == b if not isinstance(a, dict) else a == b


def test_fields_are_the_constructor_arguments_and_replace_keeps_them():
    p = rm.examples.van_der_pol_problem(Ne=5, Nc=6).replace(
        u_bounds=(-1.0, 1.0), du_bounds=(-0.5, 0.5), Rd=0.3, arrival="ekf")
    assert PROBLEM_FIELDS[:4] == ("model", "Ne", "Nc", "phi") and "v_huber" in PROBLEM_FIELDS
    q = p.replace()
    for name, value in p.fields().items():
        assert _same(value, q.fields()[name]), name
    r = p.replace(Nc=3)
    assert r.Nc == 3 and r.Ne == 5 and _same(r.Rd, p.Rd) and r.arrival == "ekf"


def test_problem_is_immutable_and_replace_names_unknown_arguments():
    p = rm.examples.van_der_pol_problem(Ne=4, Nc=4)
    with pytest.raises(AttributeError, match="replace"):
        p.Ne = 3
    assert p.Ne == 4
    with pytest.raises(TypeError, match="Nx"):
        p.replace(Nx=3)


def test_unconstrained_first_is_a_controller_option_with_the_old_spelling_kept():
    p = rm.examples.van_der_pol_problem(Ne=4, Nc=4)
    y = [0.01]
    a = rm.SimultaneousController(p, [0.0, 0.0], solver="osqp", unconstrained_first=False)
    b = rm.SimultaneousController(p, [0.0, 0.0], solver="osqp",
                                  solver_options={"unconstrained_first": False})
    c = rm.SimultaneousController(p, [0.0, 0.0], solver="osqp")
    ua, ub, uc = a.step(y), b.step(y), c.step(y)
    assert np.array_equal(ua, ub)
    assert a.last.iterations == b.last.iterations > 0     # OSQP ran: the shortcut is off
    assert c.last.iterations == 0                          # the default: the shortcut solved it
    assert np.allclose(ua, uc, atol=1e-3)
    with pytest.raises(ValueError, match="unconstrained_first"):
        rm.SimultaneousController(p, [0.0, 0.0], unconstrained_first=True,
                                  solver_options={"unconstrained_first": False})
    with pytest.raises(TypeError, match="unconstrained_first"):
        rm.IndependentController(p, [0.0, 0.0], unconstrained_first="yes")
