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


# -- item 6 ---------------------------------------------------------------------------------
def test_float_refused_step_changes_nothing(tmp_path):
    """Item 6: a float C step(y, x_ref=..., u_ref=..., p=[1e39]) was refused (1e39 overflows
    float) after x_ref/u_ref had been applied; with only p_preview refused, p had changed.
    Every value is checked in the code's precision before any setter runs."""
    from test_adversarial3 import PARAM_PLANT
    import importlib.util

    spec = importlib.util.spec_from_file_location("param_plant", PARAM_PLANT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    p, x0, xp = mod.make()
    g = rm.codegen.generate(p, tmp_path / "gen", precision="float", prefix="fl_", verbose=False)
    c = g.build(x_prior=xp)
    c.step([0.5], p=[0.2])

    def state():
        return (c._f["sample"](), c.x_ref.tobytes(), c.u_ref.tobytes(), c.x_hat.tobytes(),
                c._read("prior", 2).tobytes())
    before = state()
    with pytest.raises(ValueError, match=r"^p: 1e\+39 overflows the generated code's float"):
        c.step([0.5], x_ref=[0.3, 0.0], u_ref=[0.1], p=[1e39])
    assert state() == before
    with pytest.raises(ValueError, match=r"^p_preview: 1e\+39 overflows"):
        c.step([0.5], p=[0.7], p_preview=np.full((p.Nc, 1), 1e39))
    with pytest.raises(ValueError, match=r"^x_ref: entry \(0, 0\) is 1e\+39"):   # beyond 1e30
        c.step([0.5], x_ref=[1e39, 0.0], p=[0.7])
    assert state() == before
    # the parameter held by the C is still the accepted one: a twin that saw only the
    # accepted calls gives the same next step bit for bit
    twin = g.build(x_prior=xp)
    twin.step([0.5], p=[0.2])
    assert c.step([0.4]).tobytes() == twin.step([0.4]).tobytes()


# -- item 9 ---------------------------------------------------------------------------------
def test_c_huge_reference_message_names_x_ref(tmp_path):
    """Item 9: without x_bounds the C refused x_ref = 1e35 with a message blaming a NULL
    pointer or u_prev; the binding now refuses it first, naming x_ref and the limit."""
    p = rm.examples.van_der_pol_problem(Ne=3, Nc=4, x_bounds=None)
    c = rm.codegen.generate(p, tmp_path / "gen", prefix="xr_", verbose=False,
                            soften=False).build()
    with pytest.raises(ValueError, match=r"x_ref: entry \(0, 0\) is 1e\+35, beyond 1e\+30") as e:
        c.step([0.1], x_ref=[1e35, 0.0])
    assert "NULL" not in str(e.value) and "u_prev" not in str(e.value)
    assert c._f["sample"]() == 0


# -- property: refused calls leave no trace, Python and double C ----------------------------
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

# problem shapes drawn as tests/test_properties.py draws them (van der Pol with or without the
# state box, window length, arrival cost); one C build per shape, shared by the examples
SHAPES = {"box_fixed": dict(Ne=3, Nc=3, arrival="fixed"),
          "nobox_ekf": dict(Ne=1, Nc=3, arrival="ekf", x_bounds=None)}
_TREES = {}


def _tree(shape, tmp_path_factory):
    if shape not in _TREES:
        p = rm.examples.van_der_pol_problem(**SHAPES[shape])
        g = rm.codegen.generate(p, tmp_path_factory.mktemp(shape) / "gen", prefix=f"pr{shape[:2]}_",
                                verbose=False, soften=False)
        _TREES[shape] = (p, g, g.build())
    return _TREES[shape]


def _refused(kind, y):
    """(method, args, kwargs) of a call every controller must refuse (and so change nothing)."""
    return {
        "u_applied_nan": ("step", ([y],), dict(u_applied=[np.nan])),
        "y_shape": ("step", ([y, y],), {}),
        "x_ref_huge": ("step", ([y],), dict(x_ref=[1e35, 0.0])),
        "u_ref_outside": ("step", ([y],), dict(u_ref=[99.0])),
        "x_ref_ragged": ("step", ([y],), dict(x_ref=[[0.0, 1.0], [2.0]])),
        "p_unknown": ("step", ([y],), dict(p=[1.0])),
        "reset_u_prev": ("reset", (), dict(u_prev=[99.0])),
        "good_x_bad_u": ("step", ([y],), dict(x_ref=[0.1, -0.2], u_ref=[99.0])),
    }[kind]


calls = st.lists(st.one_of(
    st.tuples(st.just("ok"), st.floats(-2, 2), st.one_of(st.none(), st.floats(-1, 1))),
    st.tuples(st.sampled_from(["u_applied_nan", "y_shape", "x_ref_huge", "u_ref_outside",
                               "x_ref_ragged", "p_unknown", "reset_u_prev", "good_x_bad_u"]),
              st.floats(-2, 2), st.none())), min_size=2, max_size=8)


@pytest.fixture(scope="module")
def trees(tmp_path_factory):
    return {s: _tree(s, tmp_path_factory) for s in SHAPES}


@settings(max_examples=10, deadline=None, suppress_health_check=list(HealthCheck))
@given(shape=st.sampled_from(sorted(SHAPES)), seq=calls)
def test_refused_calls_leave_no_trace(trees, shape, seq):
    """Random sequences of refused and accepted calls: the Python controller and the double C
    equal twins that saw only the accepted calls (bit for bit), and each other to 1e-6."""
    p, g, _ = trees[shape]
    py, py_twin = (python_twin(p, g) for _ in range(2))
    lib = trees[shape][2].lib_path
    c, c_twin = CController(g, lib), CController(g, lib)   # each its own instance
    for kind, y, xr in seq:
        if kind == "ok":
            kw = {} if xr is None else dict(x_ref=[xr, -xr], u_ref=[0.5 * xr])
            outs = [ctrl.step([y], **kw) for ctrl in (py, py_twin, c, c_twin)]
            assert outs[0].tobytes() == outs[1].tobytes()
            assert outs[2].tobytes() == outs[3].tobytes()
            np.testing.assert_allclose(outs[2], outs[0], atol=1e-6)
            continue
        name, args, kw = _refused(kind, y)
        for ctrl in (py, c):
            with pytest.raises((ValueError, TypeError)):
                getattr(ctrl, name)(*args, **kw)
    for a, b in ((py, py_twin), (c, c_twin)):
        assert a.x_hat.tobytes() == b.x_hat.tobytes() and a.plan.tobytes() == b.plan.tobytes()
        assert a.x_ref.tobytes() == b.x_ref.tobytes() and a.u_ref.tobytes() == b.u_ref.tobytes()
    np.testing.assert_allclose(c.x_hat, py.x_hat, atol=1e-6)
