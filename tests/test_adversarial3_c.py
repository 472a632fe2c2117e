"""Adversarial use of the generated C, round 3 (issue 19): the C side of each item; every test
here failed on the code before its fix (see the docstrings)."""
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.codegen.binding import CController

from test_adversarial3 import assert_recovers, estimation_problem, replay_outlier

# one build per configuration; every estimation mode, both schemes and both augmentations
# occur at least once
C_CASES = [("theta", "fixed", "independent"), ("theta", "ekf", "simultaneous"),
           ("offset", "adaptive", "independent"), ("offset", "fixed", "simultaneous")]


@pytest.mark.parametrize("kind, arrival, scheme", C_CASES)
def test_c_outlier_recovery(tmp_path, kind, arrival, scheme):
    """Item 1 in the C: scheme="independent" estimating eps fed one outlier of 20 fell back on
    every later step (qp_failed) with x_hat 1.7e23; now the fallback estimate is clipped into
    the box and the MHE re-anchors (FAULT_REANCHORED) as Python's."""
    p = estimation_problem(kind, arrival)
    g = rm.codegen.generate(p, tmp_path / "gen", prefix="rec_", scheme=scheme, verbose=False)
    c = g.build(x_prior=[0.0, 0.0])
    assert_recovers(*replay_outlier(c))


def small_vdp(Nc, Qc):
    return rm.examples.van_der_pol_problem(Ne=3, Nc=Nc, Qc=Qc, S=Qc)


def python_twin(p, g):
    return rm.SimultaneousController(p, [0.0, 0.0], solver=g.qp_solver,
                                     solver_options=g.solver_options)


def steps(ctrl, Y):
    return np.array([ctrl.step([y]) for y in Y])


Y = [0.4, 0.3, 0.1, -0.05, -0.1, 0.0, 0.02]


def test_regenerated_tree_runs_its_new_library(tmp_path):
    """Item 2: generate(B, d).build() after generate(A, d).build() in one process computed A's
    inputs (|u_C(B) - u_Python(B)| = 2): the loader returned the library already loaded from
    that path; with a larger Nc the binding read past A's arrays (a plan of 566.4)."""
    d = tmp_path / "gen"
    a, b = small_vdp(4, 200.0), small_vdp(7, 5.0)
    ga = rm.codegen.generate(a, d, prefix="re_", verbose=False, soften=False)
    ca_ = ga.build()
    ua = steps(ca_, Y)
    np.testing.assert_allclose(ua, steps(python_twin(a, ga), Y), atol=1e-6)
    gb = rm.codegen.generate(b, d, prefix="re_", verbose=False, soften=False)
    cb = gb.build()
    ub = steps(cb, Y)
    np.testing.assert_allclose(ub, steps(python_twin(b, gb), Y), atol=1e-6)
    assert cb.plan.shape == (7, 1) and np.abs(cb.plan).max() <= 5.0
    assert np.abs(ua - ub).max() > 1e-3            # the two problems differ
    np.testing.assert_allclose(steps(ca_, Y[:2]), steps(python_twin(a, ga), Y + Y[:2])[-2:],
                               atol=1e-6)          # A's controller still runs A


def test_two_controllers_of_one_tree_are_independent(tmp_path):
    """Item 3: two controllers of one tree shared one static C instance: stepping one moved
    the other (the second's first step differed from a fresh controller's by 1.4). Each
    controller loads its own copy of the library: its own state."""
    p = small_vdp(5, 200.0)
    g = rm.codegen.generate(p, tmp_path / "gen", prefix="two_", verbose=False, soften=False)
    c1 = g.build()
    c2 = g.build()
    c3 = CController(g, c1.lib_path)               # the same file, loaded again
    steps(c1, Y)
    fresh = steps(python_twin(p, g), Y)
    np.testing.assert_allclose(steps(c2, Y), fresh, atol=1e-6)
    np.testing.assert_allclose(steps(c3, Y), fresh, atol=1e-6)
    assert c1._f["sample"]() == len(Y) and c3._f["sample"]() == len(Y)
    assert not list(c1.lib_path.parent.glob(".*.so"))   # the private copies are not left behind
