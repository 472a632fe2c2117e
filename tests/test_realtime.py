"""Real-time loop: tick counts, exact schedule, overrun policies (counts and logic, not speed)."""
import time
import warnings

import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc import realtime


class FakeClock:
    """Deterministic time: sleep() and the controller advance it, nothing else does."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        self.t += 1e-7          # every reading costs a little, so busy waits terminate
        return self.t

    def sleep(self, dt):
        self.t += max(dt, 0.0)


class SlowEvery:
    """Wraps a controller; every ``n``-th step takes ``extra`` seconds more (on ``clock``)."""

    def __init__(self, inner, n, extra, clock=None):
        self.inner, self.n, self.extra, self.clock = inner, n, extra, clock
        self.model, self.problem = inner.model, inner.problem
        self.calls, self.u_applied = 0, []

    def step(self, y, u_applied=None):
        self.calls += 1
        self.u_applied.append(u_applied)
        u = self.inner.step(y, u_applied=u_applied)
        if self.calls % self.n == 0:
            if self.clock is None:
                time.sleep(self.extra)
            else:
                self.clock.t += self.extra
        return u

    def reset(self):
        self.calls = 0
        self.u_applied = []
        self.inner.reset()

    def __getattr__(self, name):
        return getattr(self.inner, name)


@pytest.fixture
def vdp50():
    return rm.examples.van_der_pol_problem(Ne=4, Nc=5, Ts=0.02)


def test_ticks_and_exact_schedule_real_clock(vdp50):
    ctrl = rm.SimultaneousController(vdp50, [0.0, 0.0])
    res = realtime.run(ctrl, x0=[1.0, -0.5], rate=50, duration=1.0)
    assert res.ticks == 50
    assert res.schedule_exact()
    np.testing.assert_array_equal(res.t_sched, np.arange(50) * 0.02)
    # starts are never before their scheduled time; the inputs come from the controller
    # (a tick skipped after an overrun has no start: NaN, when the machine is loaded)
    ran = ~np.isnan(res.t_start)
    assert np.all(res.t_start[ran] >= res.t_sched[ran])
    assert np.all(res.t_done[ran] >= res.t_call[ran])
    assert res.overruns["hold"] == res.misses
    assert res.stats()["ticks"] == 50
    n = int(ran.sum())                                      # 50 unless the machine is loaded
    assert len(res.info) == n and res.info[-1].k == n - 1   # warm-up was reset away


def test_overrun_hold_counted_real_clock(vdp50):
    inner = rm.SimultaneousController(vdp50, [0.0, 0.0])
    slow = SlowEvery(inner, n=5, extra=0.03)      # 1.5 periods on every 5th step
    res = realtime.run(slow, x0=[1.0, -0.5], rate=50, duration=1.0, overrun="hold")
    assert res.ticks == 50
    slow_ticks = np.flatnonzero(~res.skipped)[4::5]   # ticks of every 5th step call
    assert np.all(res.miss[slow_ticks])            # every artificially slow tick misses
    assert res.overruns["hold"] == res.misses >= len(slow_ticks)
    for k in np.flatnonzero(res.miss):
        if k > 0:   # hold: the input applied is the one applied before
            np.testing.assert_array_equal(res.u[k], res.u[k - 1])
    assert res.schedule_exact()


def test_fake_clock_exact_counts_plan_policy(vdp50):
    clk = FakeClock()
    inner = rm.SimultaneousController(vdp50, [0.0, 0.0])
    slow = SlowEvery(inner, n=4, extra=0.025, clock=clk)
    res = realtime.run(slow, x0=[1.0, -0.5], rate=50, duration=2.0, overrun="plan",
                       clock=clk, sleep=clk.sleep, warmup=False)
    assert res.ticks == 100
    expected = np.zeros(100, bool)
    expected[3::4] = True
    np.testing.assert_array_equal(res.miss, expected)
    assert res.overruns == {"hold": 0, "plan": 25}
    assert res.schedule_exact()
    # a tick that overran past the next tick's time starts late, but none is skipped
    assert res.stats()["late_starts"] == 0
    assert np.all(res.jitter[4::4] > 0)
    # the plan policy applies element 1 of the previous tick's plan, and the controller is told
    for k in np.flatnonzero(res.miss[:-1]):   # the controller is told what was applied instead
        assert slow.u_applied[k + 1] is not None
        np.testing.assert_array_equal(slow.u_applied[k + 1], res.u[k])
    assert slow.u_applied[1] is None


def test_plan_policy_uses_next_plan_element(vdp50):
    clk = FakeClock()
    inner = rm.SimultaneousController(vdp50, [0.0, 0.0])

    class Recorder(SlowEvery):
        plans = []

        def step(self, y, u_applied=None):
            u = super().step(y, u_applied)
            self.plans.append(self.inner.plan.copy())
            return u

    slow = Recorder(inner, n=3, extra=0.03, clock=clk)
    res = realtime.run(slow, x0=[1.0, -0.5], rate=50, duration=0.6, overrun="plan",
                       clock=clk, sleep=clk.sleep, warmup=False)
    np.testing.assert_array_equal(np.flatnonzero(res.miss), np.arange(2, 30, 3))
    for k in np.flatnonzero(res.miss):
        np.testing.assert_array_equal(res.u[k], slow.plans[k - 1][1])


def test_plan_policy_element_j_after_j_ticks_without_a_result(vdp50):
    """Steps of 2.5 periods on every 4th call: a late step and the tick it overruns (skipped) get
    elements 1 and 2 of the last on-time plan, the next late tick element j = ticks since it."""
    clk = FakeClock()
    plans = {}

    class Recorder(SlowEvery):
        def step(self, y, u_applied=None):
            u = super().step(y, u_applied)
            plans[len(self.u_applied) - 1] = self.inner.plan.copy()
            return u

    slow = Recorder(rm.SimultaneousController(vdp50, [0.0, 0.0]), n=4, extra=0.05, clock=clk)
    res = realtime.run(slow, x0=[1.0, -0.5], rate=50, duration=1.0, overrun="plan",
                       clock=clk, sleep=clk.sleep, warmup=False)
    calls = np.flatnonzero(~res.skipped)              # tick of each step() call
    fresh = [calls[c] for c in plans if not res.miss[calls[c]]]
    ages = []
    for k in np.flatnonzero(res.miss):
        last = max(t for t in fresh if t < k)        # the last on-time tick before k
        j = k - last
        plan = plans[int(np.flatnonzero(calls == last)[0])]
        np.testing.assert_array_equal(res.u[k], plan[min(j, len(plan) - 1)])
        ages.append(j)
    assert res.skipped.sum() > 0 and max(ages) >= 2, ages    # elements beyond 1 were applied


def test_latency_applies_at_fixed_time(vdp50):
    clk = FakeClock()
    ctrl = rm.SimultaneousController(vdp50, [0.0, 0.0])
    res = realtime.run(ctrl, x0=[1.0, -0.5], rate=50, duration=0.5, latency=0.005,
                       clock=clk, sleep=clk.sleep)
    assert res.misses == 0
    np.testing.assert_allclose(res.t_apply, res.t_sched + 0.005)


def test_discrete_plant_and_validation(vdp50):
    ctrl = rm.SimultaneousController(vdp50, [0.0, 0.0])
    clk = FakeClock()
    with pytest.raises(ValueError, match="overrun"):
        realtime.run(ctrl, x0=[1, 0], rate=50, overrun="skip")
    with pytest.raises(ValueError, match="latency"):
        realtime.run(ctrl, x0=[1, 0], rate=50, latency=0.5)
    with pytest.raises(ValueError, match="x0"):
        realtime.run(ctrl, rate=50)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        realtime.run(ctrl, x0=[1.0, -0.5], rate=25, duration=0.2, clock=clk, sleep=clk.sleep)
    assert any("differs" in str(r.message) for r in rec)
    # the plant integrated in wall time matches the discrete model between ticks: with
    # latency = period, u_{k-1} acts on [t_k, t_{k+1}) and one RK4 step of Ts is F
    clk = FakeClock()
    ctrl.reset()
    res = realtime.run(ctrl, x0=[1.0, -0.5], rate=50, duration=0.4, clock=clk, sleep=clk.sleep,
                       latency=0.02, dt_max=0.02)
    assert res.ticks == 20
    F = vdp50.model.F
    for k in range(1, res.ticks - 1):
        u_prev = res.u[k - 1]
        np.testing.assert_allclose(res.x[k + 1], np.asarray(F(res.x[k], u_prev)).ravel(), atol=1e-4)


def test_discrete_plant_model():
    """A discrete plant that is unstable (x+ = 1.1 x + 0.1 u: 1.1^14 = 3.8 without control)
    changes exactly by F at the multiples of Ts, and the controller regulates it."""
    mdl = rm.Model(lambda x, u: 1.1 * x + 0.1 * u, lambda x: x, 1, 1, 1, Ts=0.02, continuous=False)
    p = rm.Problem(mdl, 3, 5, 0.5, P0=1.0, Qe=1.0, Re=100.0, Qc=100.0, Rc=0.01, S=100.0)
    ctrl = rm.SimultaneousController(p, [0.0])
    clk = FakeClock()
    res = realtime.run(ctrl, x0=[1.0], rate=50, duration=0.3, clock=clk, sleep=clk.sleep)
    assert res.ticks == 15 and res.misses == 0
    np.testing.assert_array_equal(res.x[1:, 0], 1.1 * res.x[:-1, 0] + 0.1 * res.u[:-1, 0])
    assert abs(res.x[-1, 0]) < 1e-2 * abs(res.x[0, 0])     # measured 2.7e-4


def test_cli_realtime(tmp_path):
    from rtmhempc.cli import main
    js = tmp_path / "rt.json"
    rc = main(["realtime", "--example", "cubic", "--rate", "50", "--duration", "0.4",
               "--out", str(tmp_path), "--json", str(js)])
    assert rc == 0
    import json
    d = json.loads(js.read_text())
    assert d["ticks"] == 20 and d["schedule_exact"]
    assert (tmp_path / "realtime_cubic_simultaneous.png").exists()


def test_sustained_overrun_skips_ticks(vdp50):
    clk = FakeClock()
    inner = rm.SimultaneousController(vdp50, [0.0, 0.0])
    slow = SlowEvery(inner, n=1, extra=0.05, clock=clk)      # every step 2.5 periods
    res = realtime.run(slow, x0=[1.0, -0.5], rate=50, duration=1.0, overrun="hold",
                       clock=clk, sleep=clk.sleep, warmup=False)
    assert res.ticks == 50 and res.schedule_exact()
    assert res.misses == 50                       # every tick misses (ran late or skipped)
    ran = ~res.skipped
    assert slow.calls == int(ran.sum())
    # a step of 2.5 periods started on time ends mid-slot of tick k+2 (k+1 skipped, k+2 runs
    # late); one started half a period late ends past k+2's slot: run, skip, run, skip, skip, ...
    expected = np.sort(np.concatenate([np.arange(0, 50, 5), np.arange(2, 50, 5)]))
    np.testing.assert_array_equal(np.flatnonzero(ran), expected)
    assert res.stats()["skipped_ticks"] == 50 - len(expected)
    assert res.overruns["hold"] == 50
    assert np.nanmax(res.jitter) < res.period               # lateness does not accumulate


@pytest.mark.parametrize("pause", [True, False])
def test_garbage_collector_paused_during_the_loop_only(vdp50, pause):
    import gc

    clk = FakeClock()
    seen = []
    res = realtime.run(rm.SimultaneousController(vdp50, [0.0, 0.0]), x0=[1.0, -0.5], rate=50,
                       duration=0.2, clock=clk, sleep=clk.sleep, warmup=False, pause_gc=pause,
                       progress=lambda k, _: seen.append(gc.isenabled()))
    assert res.ticks == 10 and len(seen) == 10
    assert all(s is (not pause) for s in seen)
    assert gc.isenabled()                 # restored after the run


class KwargRecorder(SlowEvery):
    """Records the reference keywords each step receives (and is slow on every n-th call)."""

    def step(self, y, u_applied=None, **refs):
        self.calls += 1
        self.refs = getattr(self, "refs", []) + [refs]
        u = self.inner.step(y, u_applied=u_applied, **refs)
        if self.calls % self.n == 0:
            self.clock.t += self.extra
        return u


def test_reference_schedule_tracks_and_survives_skipped_ticks():
    p = rm.examples.van_der_pol_problem(Ne=4, Nc=5)          # Ts = 0.1 s
    clk = FakeClock()
    ctrl = rm.SimultaneousController(p, [1.0, -0.5])
    sched = {0: dict(x_ref=[0.0, 0.0], u_ref=[0.0]), 40: dict(x_ref=[0.0, 0.5], u_ref=[1.0])}
    res = realtime.run(ctrl, x0=[1.0, -0.5], duration=8.0, clock=clk, sleep=clk.sleep,
                       warmup=False, references=sched)
    assert res.ticks == 80
    np.testing.assert_array_equal(res.x_ref[:40], np.zeros((40, 2)))
    np.testing.assert_array_equal(res.x_ref[40:], np.tile([0.0, 0.5], (40, 1)))
    np.testing.assert_allclose(ctrl.x_ref, np.tile([0.0, 0.5], (p.Nc + 1, 1)))
    err = np.abs(res.reference_error[-15:]).mean(axis=0)
    assert err.max() < 0.05, err
    assert res.stats()["tracking_mse"] == pytest.approx(res.tracking_mse)
    assert "tracking MSE" in res.table()
    # a schedule entry at a skipped tick reaches the controller at the next step that runs
    clk = FakeClock()
    slow = KwargRecorder(rm.SimultaneousController(p, [1.0, -0.5]), n=1, extra=0.25, clock=clk)
    res = realtime.run(slow, x0=[1.0, -0.5], duration=1.0, clock=clk, sleep=clk.sleep,
                       warmup=False, references={3: dict(x_ref=[0.0, 0.2], u_ref=[0.4])})
    assert res.skipped[3]
    got = [r for r in slow.refs if r]
    assert len(got) == 1 and got[0]["x_ref"] == [0.0, 0.2]
    np.testing.assert_allclose(slow.inner.x_ref[0], [0.0, 0.2])


def test_cli_realtime_reference_file(tmp_path):
    import json
    from rtmhempc.cli import main
    sched = tmp_path / "ref.json"
    sched.write_text(json.dumps({"0": {"x_ref": [0, 0], "u_ref": [0]},
                                 "5": {"x_ref": [None, 0.3], "u_ref": [0.6]}}))
    js = tmp_path / "rt.json"
    rc = main(["realtime", "--example", "vdp", "--rate", "10", "--steps", "10", "--reference",
               str(sched), "--out", str(tmp_path), "--json", str(js)])
    assert rc == 0
    d = json.loads(js.read_text())
    assert d["series"]["x_ref"][4] == [0.0, 0.0] and d["series"]["x_ref"][9] == [None, 0.3]
    assert np.isfinite(d["tracking_mse"])


class NoUApplied:
    """A controller whose step() takes no ``u_applied`` (slow on every n-th call)."""

    def __init__(self, inner, n, extra, clock):
        self.inner, self.n, self.extra, self.clock, self.calls = inner, n, extra, clock, 0
        self.model, self.problem = inner.model, inner.problem

    def step(self, y):
        self.calls += 1
        u = self.inner.step(y)
        if self.calls % self.n == 0:
            self.clock.t += self.extra
        return u

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_generated_c_told_the_applied_input_others_counted_uninformed(vdp50, tmp_path):
    """The generated C (its step takes u_applied) is told the overrun policy's input like the
    Python controllers: no uninformed overrun; a controller without the argument: every miss
    counted in uninformed (the JSON's uninformed_overruns)."""
    c = rm.codegen.generate(vdp50, tmp_path / "gen", precision="double", prefix="rt_",
                            verbose=False).build()
    clk = FakeClock()
    slow = SlowEvery(c, n=4, extra=0.025, clock=clk)
    res = realtime.run(slow, x0=[1.0, -0.5], rate=50, duration=1.0, overrun="plan", clock=clk,
                       sleep=clk.sleep, warmup=False)
    assert res.misses == 12 and res.uninformed == 0 and res.controller == "SlowEvery"
    for k in np.flatnonzero(res.miss[:-1]):
        np.testing.assert_array_equal(slow.u_applied[k + 1], res.u[k])
    clk = FakeClock()
    res = realtime.run(NoUApplied(rm.SimultaneousController(vdp50, [0.0, 0.0]), 4, 0.025, clk),
                       x0=[1.0, -0.5], rate=50, duration=1.0, overrun="plan", clock=clk,
                       sleep=clk.sleep, warmup=False)
    assert res.misses == 12 and res.uninformed == 12
    assert res.stats()["uninformed_overruns"] == 12


def test_cli_realtime_generated_c(tmp_path):
    import json
    from rtmhempc.cli import main
    js = tmp_path / "rt.json"
    rc = main(["realtime", "--example", "vdp", "--controller", "c", "--rate", "20", "--steps", "10",
               "--Ne", "4", "--Nc", "5", "--out", str(tmp_path), "--json", str(js)])
    assert rc == 0
    d = json.loads(js.read_text())
    assert d["controller"] == "CController" and d["ticks"] == 10
    assert d["uninformed_overruns"] == 0 and np.isfinite(d["final_state"]).all()
    assert (tmp_path / "realtime_vdp_c.png").exists()
