"""The pure-Python parts of the benchmarks' acados peer: model tapes, noise, rows, 'unavailable'.

The acados run itself needs its own venv and is a benchmark (``python benchmarks/run.py``),
not a test.
"""
import importlib.util
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.sim import uniform_noise

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


peer = _load("acados_peer")
ocp = _load("acados_ocp")
NOISE = (uniform_noise(0.0, 0.25), uniform_noise(0.0, 0.025))


def test_model_tape_rebuilds_the_same_function():
    m = rm.examples.cart_pole_model()
    F = ocp.function_from_tape(peer.function_tape(m.F), ca)
    h = ocp.function_from_tape(peer.function_tape(m.h), ca)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x, u = rng.uniform(-1, 1, 4), rng.uniform(-5, 5, 1)
        np.testing.assert_allclose(np.asarray(F(x, u)).ravel(), np.asarray(m.F(x, u)).ravel(),
                                   rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(np.asarray(h(x)).ravel(), np.asarray(m.h(x)).ravel(), rtol=1e-14)


def test_tape_keeps_structural_zeros_and_expands_mx_calls():
    x = ca.SX.sym("x", 3)
    f = ca.Function("f", [x], [ca.vertcat(x[2] ** 2, 0, ca.sin(x[0]) / x[1])])
    g = ocp.function_from_tape(peer.function_tape(f), ca)
    v = np.array([0.3, 2.0, -1.5])
    np.testing.assert_allclose(np.asarray(g(v)).ravel(), [2.25, 0.0, np.sin(0.3) / 2.0], rtol=1e-15)
    inner = ca.Function("inner", [x], [ca.sin(x)])
    y = ca.MX.sym("y", 3)
    outer = ca.Function("outer", [y], [inner(y)])
    outer_sx = peer.function_tape(outer)          # an MX function is expanded, not refused
    assert outer_sx["n_in"] == [3]


def test_spec_noise_is_the_closed_loops():
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10)

    class Zero:     # a controller that applies 0: the loop's noise is what remains
        model, x_hat, last = p.model, np.zeros(2), None

        def step(self, y):
            return np.zeros(1)

    spec = peer.problem_spec(p, [1.5, -1.0], [0.0, 0.0], 6, NOISE)
    cl = rm.closed_loop(Zero(), [1.5, -1.0], 6, w=NOISE[0], v=NOISE[1], seed=0)
    hx = np.array([np.asarray(p.model.h(x)).ravel() for x in cl.x[:-1]])
    Fx = np.array([np.asarray(p.model.F(x, [0.0])).ravel() for x in cl.x[:-1]])
    np.testing.assert_allclose(spec["v"], cl.y - hx, atol=1e-15)
    np.testing.assert_allclose(np.array(spec["w"]) * p.model.Ts, cl.x[1:] - Fx, atol=1e-15)
    assert spec["x_bounds"] == [[-5.0, -5.0], [5.0, 5.0]]
    assert spec["du_bounds"] == [[-2.0], [2.0]] and spec["terminal_bounds"] is None


def test_problem_the_ocps_cannot_state_is_refused_with_the_reason():
    p = rm.examples.van_der_pol_problem(arrival="ekf", v_bounds=(-1.0, 1.0))
    assert peer.unsupported(p) == "arrival='ekf', v_bounds not stated in the acados OCPs"
    with pytest.raises(ValueError, match="arrival='ekf'"):
        peer.problem_spec(p, [1.5, -1.0], [0.0, 0.0], 3, NOISE)


def test_missing_venv_gives_unavailable_rows_not_an_error(tmp_path):
    p = rm.examples.van_der_pol_problem()
    spec = peer.problem_spec(p, [1.5, -1.0], [0.0, 0.0], 3, NOISE)
    res = peer.run(spec, venv=tmp_path / "none", install=False)
    assert set(res) == {"mpc", "mhe_mpc"}
    for r in res.values():
        assert r["available"] is False and "no acados venv at" in r["reason"]
    rows = peer.rows_markdown(res, {"our C": (1e-4, 1e-3)})
    assert len(rows) == 2 and all("| unavailable: no acados venv at" in r for r in rows)
    # as many cells as the header
    head = peer.header_markdown({"our C": (1e-4, 1e-3)})[0]
    assert all(r.count("|") == head.count("|") for r in rows)
    assert peer.main(["--check", "--venv", str(tmp_path / "none")]) == 1


def test_row_figures_and_ratios():
    res = dict(solve_time=[1e-4, 2e-4, 4e-4], wall_time=[1e-3, 1e-3, 2e-3], qp_iter=[3, 5, 13],
               status=[0, 0, 4], mse=0.03467, available=True)
    s = peer.row_stats(res)
    assert (s["med"], s["max"], s["it_med"], s["it_max"], s["bad"]) == (2e-4, 4e-4, 5, 13, 1)
    row = peer.rows_markdown({"mhe_mpc": res}, {"our C": (1e-4, 8e-4)})[0]
    assert row == ("| acados MHE + MPC | 0.200 | 0.400 | 1.000 | 5 | 13 | 1 | 0.0347 |"
                   " 2.00x | 0.50x |")


def test_solver_rows_follow_the_default():
    run = _load("run")
    assert run.solver_list("default,osqp", "daqp") == ["daqp", "osqp"]
    assert run.solver_list("default,osqp", "osqp") == ["osqp"]
    v = run.c_variants(["daqp", "osqp"], "daqp")
    assert v["generated C (double), daqp (default)"] == dict(precision="double", qp_solver=None)
    assert v["generated C (double), osqp"]["qp_solver"] == "osqp"
    assert "generated C (double), osqp every step, QDLDL" in v
    with pytest.raises(TypeError, match="no argument nonsense"):
        run.supported_kwargs(rm.codegen.generate, nonsense=1, precision="double")
    assert run.supported_kwargs(rm.codegen.generate, linsys=None, precision="float") == \
        {"precision": "float"}


def test_spec_states_the_noise_channels_and_refuses_input_blocks():
    """The peer's MHE takes w of size nw through G (x+ = F + G w); blocks are not stated."""
    G = [[0.3], [1.0]]
    p = rm.examples.van_der_pol_problem(G=G, Qe=50.0)
    spec = peer.problem_spec(p, [1.5, -1.0], [0.0, 0.0], 3, NOISE)
    assert spec["nw"] == 1 and spec["G"] == G and np.shape(spec["Qe"]) == (1, 1)
    plain = peer.problem_spec(rm.examples.van_der_pol_problem(), [1.5, -1.0], [0.0, 0.0], 3, NOISE)
    assert plain["nw"] == 2 and plain["G"] is None
    with pytest.raises(ValueError, match="u_blocks not stated"):
        peer.problem_spec(p.replace(u_blocks=[5, 5]), [1.5, -1.0], [0.0, 0.0], 3, NOISE)
