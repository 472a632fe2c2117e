"""The pre-stabilised condensing prototype of benchmarks/conditioning.py is the same QP.

docs/conditioning.md rests on it: ``u_i = K_i (x_{k+i} - xbar_{k+i}) + v_i`` changes the
variables, not the problem. The conditioning run itself is a benchmark, not a test.
"""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.qp import DAQPBackend

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
spec = importlib.util.spec_from_file_location("bench_conditioning", BENCH / "conditioning.py")
cond_mod = importlib.util.module_from_spec(spec)
spec.loader.exec_module(cond_mod)


def _qps(problem, x_prior, x0, steps=12):
    ctrl = rm.SimultaneousController(problem, x_prior, solver="osqp")
    qps = cond_mod.record(ctrl)
    rm.closed_loop(ctrl, x0, steps, v=rm.sim.uniform_noise(-0.01, 0.01), seed=0)
    return qps


@pytest.mark.parametrize("gain", ["origin", "riccati"])
def test_prestabilised_qp_has_the_same_solution(gain):
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=6, Nc=8, u_bounds=(-0.5, 0.5))
    qps = _qps(p, [0.0, 0.0], [1.5, -1.0])
    K = cond_mod.lqr_gain(p) if gain == "origin" else "riccati"
    active = 0
    for cond, qp in qps[2:]:
        tq, T, t = cond_mod.prestabilise(qp, cond, K)
        np.testing.assert_allclose(tq.H, T.T @ qp.H @ T, rtol=1e-8, atol=1e-8 * np.abs(qp.H).max())
        ref = DAQPBackend(cond).solve(qp)
        pre = cond_mod.PrestabilisedBackend(cond, K).solve(qp)
        assert ref.status == pre.status == "solved"
        np.testing.assert_allclose(pre.x, ref.x, atol=1e-6)
        np.testing.assert_allclose(pre.y, ref.y, atol=1e-5 * max(1.0, np.abs(ref.y).max()))
        active += int(np.any(ref.y != 0))
    assert active >= 3          # the input bound was active on several of the compared QPs


def test_riccati_prestabilisation_bounds_the_cubic_long_horizon():
    p = rm.examples.cubic_problem("S02", Ne=30, Nc=70, x_bounds=(-1.0, 1.0))
    qps = _qps(p, [0.0], [0.766], steps=4)
    raw = max(np.linalg.cond(qp.H) for _, qp in qps)
    pre = max(np.linalg.cond(cond_mod.prestabilise(qp, c, "riccati")[0].H) for c, qp in qps)
    assert raw > 1e10 and pre < 1e5
