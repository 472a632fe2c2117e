"""Property tests (issue #7): validation never raises anything but ValueError/TypeError,
and step() on arbitrary measurement arrays returns a finite input inside U/dU or refuses."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from hypothesis.extra import numpy as hnp

import rtmhempc as rm

MODEL = rm.examples.van_der_pol_model()
specials = st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308, 5e-324, -5e-324, 0.0, 1e-310])
floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), specials)
weights = st.one_of(floats, st.lists(floats, min_size=0, max_size=3),
                    st.lists(st.lists(floats, min_size=1, max_size=3), min_size=1, max_size=3),
                    st.text(max_size=3), st.none())
bounds = st.one_of(st.none(), st.tuples(floats, floats),
                   st.tuples(st.lists(floats, max_size=3), st.lists(floats, max_size=3)),
                   st.just("bad"), floats)
cfg = settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))


@cfg
@given(Ne=st.one_of(st.integers(-2, 4), floats, st.none()), Nc=st.integers(-1, 4),
       phi=st.one_of(floats, st.text(max_size=2)), P0=weights, Qe=weights, Re=weights,
       Qc=weights, xb=bounds, ub=bounds, dub=bounds, vb=bounds)
def test_problem_validation(Ne, Nc, phi, P0, Qe, Re, Qc, xb, ub, dub, vb):
    try:
        p = rm.Problem(MODEL, Ne, Nc, phi, P0, Qe, Re, Qc, 1e-2, 200.0, x_bounds=xb, u_bounds=ub,
                       du_bounds=dub, v_bounds=vb)
    except (ValueError, TypeError):
        return
    assert p.Ne >= 0 and 0 <= p.phi <= 1


@cfg
@given(nx=st.one_of(st.integers(-1, 3), floats, st.text(max_size=2)),
       Ts=st.one_of(floats, st.text(max_size=2)))
def test_model_validation(nx, Ts):
    try:
        m = rm.Model(lambda x, u: [x[0] + u[0]], lambda x: x[0], nx, 1, 1, Ts=Ts)
    except (ValueError, TypeError):
        return
    assert m.Ts > 0


PROBLEM = rm.examples.van_der_pol_problem(Ne=4, Nc=5)
CTRLS = {"sim": rm.SimultaneousController(PROBLEM, [0.0, 0.0]),
         "ind": rm.IndependentController(PROBLEM, [0.0, 0.0])}
measurements = st.one_of(
    hnp.arrays(st.sampled_from([np.float64, np.float32, np.int64, np.float16, np.complex128,
                                np.bool_, object]),
               hnp.array_shapes(min_dims=0, max_dims=3, max_side=3)),
    st.lists(floats, max_size=3), floats, st.text(max_size=3), st.none(), st.just([["a"]]),
    st.just({"y": 1.0}))


@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(seq=st.lists(measurements, min_size=1, max_size=6), which=st.sampled_from(sorted(CTRLS)))
def test_step_arbitrary_measurements(seq, which):
    CTRL = CTRLS[which]
    CTRL.reset()
    u_prev = np.zeros(1)
    for y in seq:
        try:
            u = CTRL.step(y)
        except (ValueError, TypeError):
            continue
        assert u.shape == (1,) and np.all(np.isfinite(u))
        assert -5 - 1e-9 <= u[0] <= 5 + 1e-9 and abs(u[0] - u_prev[0]) <= 2 + 1e-9
        assert CTRL.last.status in ("ok", "softened", "fallback")
        u_prev = u


# Problems drawn too (issue 12): with and without state bounds, Ne = 0, worst_case / ekf /
# adaptive, both controllers; each drawn problem runs a short arbitrary measurement sequence,
# and a refused call or a reset must leave no trace (reset == fresh, bit for bit).
_BUILT = {}


def _controller(cls, x_box, Ne, disturbance, arrival, w_box):
    key = (cls.__name__, x_box, Ne, disturbance, arrival, w_box)
    if key not in _BUILT:
        kw = dict(Ne=Ne, Nc=3, arrival=arrival)
        if not x_box:
            kw["x_bounds"] = None
        if disturbance == "worst_case":
            kw.update(disturbance="worst_case", Qwc=3e4)
            if w_box:
                kw["w_bounds"] = (-0.05, 0.05)
        p = rm.examples.van_der_pol_problem(**kw)
        _BUILT[key] = (p, cls(p, [0.0, 0.0]))
    return _BUILT[key]


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(cls=st.sampled_from([rm.SimultaneousController, rm.IndependentController]),
       x_box=st.booleans(), Ne=st.sampled_from([0, 1, 3]),
       disturbance=st.sampled_from(["none", "worst_case"]),
       arrival=st.sampled_from(["fixed", "ekf", "adaptive"]), w_box=st.booleans(),
       seq=st.lists(st.one_of(floats, st.floats(-3, 3)), min_size=1, max_size=6))
def test_drawn_problems_step_and_reset(cls, x_box, Ne, disturbance, arrival, w_box, seq):
    p, c = _controller(cls, x_box, Ne, disturbance, arrival, w_box)

    def run():
        out, u_prev = [], np.zeros(1)
        for y in seq:
            k = c.window.k
            with pytest.raises(ValueError):
                c.step([y], u_applied=[np.nan])    # refused: nothing changes
            assert c.window.k == k
            u = c.step([y])
            assert u.shape == (1,) and np.all(np.isfinite(u)) and np.all(np.isfinite(c.x_hat))
            assert -5 - 1e-9 <= u[0] <= 5 + 1e-9 and abs(u[0] - u_prev[0]) <= 2 + 1e-9
            assert c.last.status in ("ok", "softened", "fallback")
            out.append(np.r_[u, c.x_hat])
            u_prev = u
        return np.array(out)

    c.reset()
    first = run()
    c.reset()
    assert run().tobytes() == first.tobytes()
