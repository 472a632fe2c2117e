"""Real-time desktop simulation: a controller at a fixed rate against a plant in wall-clock time.

The loop is single-threaded and event driven. The plant is integrated
*lazily* in wall-clock time: its state is carried to any wall time ``t`` by
RK4 sub-steps of the continuous model ``dx/dt = f(x, u) + w`` (or, for a
discrete plant, by ``F`` at the multiples of its ``Ts``), with the input
schedule that the loop has decided up to ``t``. Between ticks the loop
catches the plant up to "now" and then sleeps.

Schedule (absolute, no drift): tick ``k`` is due at ``t_sched[k] = k / rate``
after the start (computed as ``k * period``, never by accumulating sleeps).
The loop sleeps until ``t_sched[k]`` (``time.sleep`` to within ``spin``
seconds, then a short busy wait), samples ``y = h(x(t_start)) + v`` at the
actual start ``t_start``, calls ``controller.step(y)`` and records

* ``compute = t_done - t_call`` (``t_call`` is after sampling the plant), ``jitter = t_start - t_sched``;
* the deadline ``t_sched + latency`` when ``latency > 0`` (the input is
  applied exactly then, a fixed actuation latency), else ``t_sched + period``
  (the input is applied as soon as it is computed, at ``t_done``);
* a **deadline miss** when ``t_done`` is past the deadline. The late result
  is discarded and, at the deadline, the overrun policy applies
  ``"hold"`` (keep the input being applied) or ``"plan"`` (the next element
  of the last on-time plan: element ``j`` after ``j`` ticks without a fresh
  result, clamped to the plan's end). The controller is told what was
  really applied through ``step(y, u_applied=...)`` at the next tick when
  it supports it (the Python controllers and the generated C one do; a
  controller whose ``step`` has no such argument is counted in ``uninformed``).

A tick that starts late (an earlier step overran) is run late; a tick whose
whole slot has already passed is skipped (``skip_late``): the overrun policy
supplies its input and it counts as a miss, so lateness cannot accumulate.

Use :func:`run`; the CLI ``rtmhempc realtime`` wraps it for the examples.
"""
from __future__ import annotations

import contextlib
import gc
import json
import os
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .sim import check_references, optional, reference_at

__all__ = ["RealtimeResult", "run", "has_display"]

_POLICIES = ("hold", "plan")


def has_display():
    """True when an interactive matplotlib window can be opened."""
    if os.name == "nt" or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return True
    import sys
    return sys.platform == "darwin"


class _Plant:
    """Lazily integrated plant: state at wall time ``t`` under a piecewise-constant input."""

    def __init__(self, model, x0, u0, dt_max):
        self.model = model
        self.x = np.asarray(x0, float).reshape(-1).copy()
        if self.x.shape != (model.nx,):
            raise ValueError(f"x0 has {self.x.size} entries, expected {model.nx}")
        self.u = np.asarray(u0, float).reshape(-1).copy()
        self.w = np.zeros(model.nx)
        self.t = 0.0
        self.events = []          # pending (t, u) input changes, sorted by time
        self.log_t, self.log_x, self.log_u = [0.0], [self.x.copy()], [self.u.copy()]
        if model.n_theta:
            raise ValueError("plant_model: a model with estimated parameters (n_theta > 0) is "
                             "not a plant; give the plant with its parameters fixed")
        self.p = model.p_zero()   # known parameters: zero, as the controller's default p
        if model.continuous:
            x, u, w, h = model.x_sym, model.u_sym, ca.SX.sym("w", model.nx), ca.SX.sym("h")
            f = ca.Function("f", [x, u, w], [ca.substitute(model.f_expr, model.p_sym,
                                                           ca.DM(self.p)) + w])
            k1 = f(x, u, w)
            k2 = f(x + h / 2 * k1, u, w)
            k3 = f(x + h / 2 * k2, u, w)
            k4 = f(x + h * k3, u, w)
            self._rk4 = ca.Function("rk4", [x, u, w, h], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
            self.dt_max = float(dt_max)
        else:
            self._F = model.Fp
            self._next_sample = model.Ts

    def schedule(self, t, u):
        """Apply ``u`` from wall time ``t`` on (clamped to the integration front)."""
        t = max(float(t), self.t)
        self.events.append((t, np.asarray(u, float).reshape(-1).copy()))
        self.events.sort(key=lambda e: e[0])
        return t

    def _advance(self, t1):
        if t1 <= self.t:
            return
        if self.model.continuous:
            span = t1 - self.t
            n = max(1, int(np.ceil(span / self.dt_max - 1e-9)))
            h = span / n
            x = self.x
            for _ in range(n):
                x = np.asarray(self._rk4(x, self.u, self.w, h)).reshape(-1)
            self.x = x
        else:  # discrete plant: x changes at multiples of Ts
            Ts = self.model.Ts
            while self._next_sample <= t1 + 1e-12:
                self.x = np.asarray(self._F(self.x, self.u, self.p)).reshape(-1) + self.w
                self._next_sample += Ts
        self.t = t1

    def advance_to(self, t):
        """Integrate to wall time ``t`` applying due input changes; return ``x(t)``."""
        while self.events and self.events[0][0] <= t:
            te, ue = self.events.pop(0)
            self._advance(te)
            self.u = ue
            self.log_t.append(self.t); self.log_x.append(self.x.copy()); self.log_u.append(ue.copy())
        self._advance(t)
        if t > self.log_t[-1]:
            self.log_t.append(self.t); self.log_x.append(self.x.copy()); self.log_u.append(self.u.copy())
        return self.x.copy()


@dataclass
class RealtimeResult:
    """One real-time run (arrays indexed by tick; times in seconds from the start).

    Attributes
    ----------
    rate, period, latency, duration : float
    overrun : str
        Overrun policy, ``"hold"`` or ``"plan"``.
    t_sched, t_start, t_call, t_done, t_apply : ndarray (ticks,)
        Scheduled time ``k * period``, actual start (wake-up), call of
        ``step()`` (after sampling the plant), its return, and the time the
        tick's input (or its fallback) reached the plant.
    compute, jitter : ndarray (ticks,)
        ``t_done - t_call`` and ``t_start - t_sched``.
    deadline : ndarray (ticks,)
    miss : ndarray of bool (ticks,)
        ``t_done > deadline``.
    policy : list of str
        ``"fresh"``, or the overrun policy used at that tick.
    x, y, x_hat, u : ndarray
        True state at ``t_start``, measurement, estimate, input applied for
        the tick (the fresh one or the fallback).
    iterations : ndarray (ticks,)
        QP iterations reported by ``controller.last`` (-1 when absent).
    plant_t, plant_x, plant_u : ndarray
        The plant's integration log (every input change and tick).
    uninformed : int
        Overruns the controller could not be told about (no ``u_applied``).
    x_ref : ndarray (ticks, nx)
        The state reference in force at each tick (node 0; NaN = not weighted).
    """

    rate: float
    period: float
    latency: float
    duration: float
    overrun: str
    t_sched: np.ndarray
    t_start: np.ndarray
    t_call: np.ndarray
    t_done: np.ndarray
    t_apply: np.ndarray
    deadline: np.ndarray
    miss: np.ndarray
    policy: list
    x: np.ndarray
    y: np.ndarray
    x_hat: np.ndarray
    u: np.ndarray
    iterations: np.ndarray
    plant_t: np.ndarray
    plant_x: np.ndarray
    plant_u: np.ndarray
    uninformed: int = 0
    controller: str = ""
    wall_time: float = 0.0
    info: list = field(default_factory=list, repr=False)
    skipped: np.ndarray = None
    x_ref: np.ndarray = None

    @property
    def reference_error(self):
        """``x - x_ref`` per tick (ticks, nx); NaN where a state is not weighted or a tick skipped."""
        return self.x - (np.zeros_like(self.x) if self.x_ref is None else self.x_ref)

    @property
    def tracking_mse(self):
        """Mean of ``|x - x_ref|^2`` over the ticks that ran and the weighted states."""
        e = self.reference_error
        return float(np.nanmean(e ** 2)) if np.isfinite(e).any() else float("nan")

    @property
    def ticks(self):
        return len(self.t_sched)

    @property
    def compute(self):
        return self.t_done - self.t_call

    @property
    def jitter(self):
        return self.t_start - self.t_sched

    @property
    def misses(self):
        return int(np.sum(self.miss))

    @property
    def overruns(self):
        """Ticks where each overrun policy supplied the input."""
        return {p: sum(1 for q in self.policy if q == p) for p in _POLICIES}

    def schedule_exact(self):
        """True when every scheduled time is exactly ``k * period`` (no drift)."""
        k = np.arange(self.ticks)
        return bool(np.array_equal(self.t_sched, k * self.period))

    def stats(self):
        """Summary dictionary (times in milliseconds)."""
        def q(a):
            a = np.asarray(a, float) * 1e3
            a = a[np.isfinite(a)]
            if not len(a):
                return dict(median=None, p99=None, max=None)
            return dict(median=float(np.median(a)), p99=float(np.percentile(a, 99)),
                        max=float(np.max(a)))
        budget = (self.latency if self.latency > 0 else self.period) * 1e3
        return dict(controller=self.controller, rate_hz=self.rate, period_ms=self.period * 1e3,
                    latency_ms=self.latency * 1e3, deadline_ms=budget, duration_s=self.duration,
                    ticks=self.ticks, deadline_misses=self.misses,
                    miss_rate=self.misses / max(self.ticks, 1),
                    overrun_policy=self.overrun, overruns=self.overruns,
                    uninformed_overruns=self.uninformed,
                    late_starts=int(np.nansum(self.jitter > self.period)),
                    skipped_ticks=int(np.sum(self.skipped)) if self.skipped is not None else 0,
                    compute_ms=q(self.compute), jitter_ms=q(self.jitter),
                    iterations_max=int(self.iterations.max()) if self.ticks else 0,
                    schedule_exact=self.schedule_exact(), wall_time_s=self.wall_time,
                    final_state=self.plant_x[-1].tolist() if len(self.plant_x) else None,
                    tracking_mse=self.tracking_mse)

    def table(self):
        """Plain-text report."""
        s = self.stats()
        c, j = s["compute_ms"], s["jitter_ms"]
        lines = [f"real-time run: {s['controller']} at {s['rate_hz']:g} Hz for {s['duration_s']:g} s "
                 f"(period {s['period_ms']:.3g} ms, deadline {s['deadline_ms']:.3g} ms, "
                 f"latency {s['latency_ms']:.3g} ms, overrun policy {s['overrun_policy']})",
                 f"{'':18s}{'median':>10s}{'p99':>10s}{'max':>10s}",
                 f"{'compute [ms]':18s}{c['median']:10.3f}{c['p99']:10.3f}{c['max']:10.3f}",
                 f"{'jitter [ms]':18s}{j['median']:10.3f}{j['p99']:10.3f}{j['max']:10.3f}",
                 f"ticks {s['ticks']}, deadline misses {s['deadline_misses']} "
                 f"({100 * s['miss_rate']:.1f} %), overruns handled {s['overruns']}, "
                 f"skipped {s['skipped_ticks']}, late starts {s['late_starts']}, "
                 f"schedule exact: {s['schedule_exact']}",
                 f"final state {np.round(self.plant_x[-1], 4).tolist() if len(self.plant_x) else None}, "
                 f"tracking MSE {s['tracking_mse']:.4g} (|x - x_ref|^2, weighted states)"]
        return "\n".join(lines)

    def to_dict(self, series=True):
        d = self.stats()
        if series:
            d["series"] = dict(t_sched=self.t_sched.tolist(), t_start=self.t_start.tolist(),
                               compute=self.compute.tolist(), miss=self.miss.tolist(),
                               policy=list(self.policy), u=self.u.tolist(), x=self.x.tolist(),
                               x_hat=self.x_hat.tolist(), y=self.y.tolist(),
                               x_ref=None if self.x_ref is None else
                               np.where(np.isnan(self.x_ref), None, self.x_ref).tolist())
        return d

    def save_json(self, path, series=True):
        with open(path, "w") as fh:
            json.dump(self.to_dict(series), fh, indent=1)
        return path

    def plot(self, path=None, fig=None):
        """States (true, continuous), estimates, inputs and compute time against the deadline."""
        import matplotlib
        if path is not None and fig is None:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig = fig or plt.figure(figsize=(10, 8))
        fig.clf()
        ax = fig.subplots(3, 1, sharex=True)
        nx = self.plant_x.shape[1] if self.plant_x.size else 0
        for i in range(nx):
            line, = ax[0].plot(self.plant_t, self.plant_x[:, i], lw=1.2, label=f"x{i + 1}")
            if len(self.x_hat):
                ax[0].plot(self.t_start, self.x_hat[:, i], ".", ms=3, color=line.get_color(),
                           label=f"x̂{i + 1}")
        ax[0].set_ylabel("state"); ax[0].legend(ncol=4, fontsize=8); ax[0].grid(alpha=.3)
        for i in range(self.plant_u.shape[1] if self.plant_u.size else 0):
            ax[1].step(self.plant_t, self.plant_u[:, i], where="post", lw=1, label=f"u{i + 1} applied")
        mk = self.miss
        if mk.any():
            ax[1].plot(self.t_apply[mk], self.u[mk, 0], "rx", label="overrun fallback")
        ax[1].set_ylabel("input"); ax[1].legend(fontsize=8); ax[1].grid(alpha=.3)
        ax[2].plot(self.t_sched, self.compute * 1e3, ".", ms=3, label="compute")
        ax[2].plot(self.t_sched, self.jitter * 1e3, ".", ms=2, alpha=.5, label="jitter")
        ax[2].axhline((self.latency if self.latency > 0 else self.period) * 1e3, color="r",
                      lw=1, label="deadline")
        if mk.any():
            ax[2].plot(self.t_sched[mk], self.compute[mk] * 1e3, "rx", label="miss")
        ax[2].set_yscale("log"); ax[2].set_ylabel("ms"); ax[2].set_xlabel("t [s]")
        ax[2].legend(fontsize=8); ax[2].grid(alpha=.3)
        s = self.stats()
        fig.suptitle(f"{self.controller} at {self.rate:g} Hz: {s['deadline_misses']} misses / "
                     f"{s['ticks']} ticks, compute median {s['compute_ms']['median']:.2f} ms")
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=110)
            plt.close(fig)
        return path


def _accepts_u_applied(controller):
    import inspect
    try:
        return "u_applied" in inspect.signature(controller.step).parameters
    except (TypeError, ValueError):
        return False


@contextlib.contextmanager
def _gc_paused(on):
    was = gc.isenabled()
    if on:
        gc.collect()
        gc.disable()
    try:
        yield
    finally:
        if on and was:
            gc.enable()


def _policy_input(overrun, plan, plan_age, u_cur):
    """The input an overrun policy applies: the plan's element ``plan_age`` or the last one held."""
    if overrun == "plan" and plan is not None and len(plan):
        return plan[min(plan_age, len(plan) - 1)].copy()
    return u_cur.copy()


def _reference_now(controller, nx):
    """Node 0 of the controller's state reference (NaN when it has none)."""
    ref = optional(controller, "x_ref")
    if ref is None:
        ref = optional(controller, "problem.x_ref")
    if ref is None:
        return np.full(nx, np.nan)
    return np.atleast_2d(np.asarray(ref, float))[0].copy()


def run(controller, plant_model=None, x0=None, rate=None, duration=1.0, latency=0.0,
        overrun="hold", w=None, v=None, seed=0, dt_max=None, spin=5e-4, live=False,
        live_every=0.25, warmup=True, skip_late=True, clock=time.perf_counter, sleep=time.sleep, progress=None,
        pause_gc=True, references=None):
    """Run ``controller`` at ``rate`` Hz against ``plant_model`` in wall-clock time.

    Parameters
    ----------
    controller : object with ``step(y)``, ``x_hat``, ``plan`` and ``last``
        Any rtmhempc controller (Python, NLP or generated C).
    plant_model : Model, optional
        The plant (default: the controller's model). Continuous models are
        integrated with RK4 sub-steps of at most ``dt_max``.
    x0 : array_like (nx,)
        True initial state.
    rate : float, optional
        Ticks per second (default ``1 / Ts`` of the controller's model). A
        rate that differs from the controller's ``1/Ts`` is allowed (the
        controller then predicts with a wrong sample time) and warned about.
    duration : float
        Seconds of wall-clock time; ``round(duration * rate)`` ticks.
    latency : float
        Fixed actuation latency in seconds (``0 <= latency <= period``);
        0 applies each input as soon as it is computed.
    overrun : {"hold", "plan"}
        What reaches the plant at a missed deadline.
    w, v : callable ``(rng, n) -> ndarray``, optional
        Process noise (a rate added to ``dx/dt``, held over each period) and
        measurement noise.
    seed : int
    dt_max : float, optional
        Largest RK4 sub-step (default ``period / 10``).
    spin : float
        Busy-wait this long before each tick for a precise start.
    warmup : bool
        Before the clock starts, run ``Ne + 1`` untimed steps on the
        measurement of ``x0`` and ``reset()`` the controller, so one-off
        costs (compiling the window functions of each window length, the
        solver setup) do not land in the first ticks. Needs ``reset()``.
    skip_late : bool
        Skip a tick whose whole slot (``t_sched + period``) passed before it
        could start (an earlier step overran by more than a period): no
        measurement and no step, the overrun policy supplies its input, it
        counts as a miss and in ``skipped``. False runs every tick, late.
    pause_gc : bool
        Collect garbage before the run and pause Python's cyclic garbage
        collector during it (re-enabled after): a full collection with CasADi,
        NumPy and Matplotlib loaded stalls the loop ~9 ms, a missed 100 Hz
        deadline in every 10 s run. Reference counting still frees memory.
    live : bool
        Update a matplotlib window in the slack time when a display exists.
    clock, sleep : callables
        Time source and sleep (injectable for tests).
    progress : callable, optional
        ``progress(k, result_so_far)`` called after each tick (e.g. for logging).
    references : dict or callable, optional
        Reference schedule, as for :func:`rtmhempc.closed_loop`: a mapping
        ``{tick: {"x_ref": ..., "u_ref": ...}}`` (each entry holds until the
        next) or a callable ``tick -> dict``, passed to ``step()``. An entry
        whose tick is skipped (overrun) reaches the controller at the next
        step that runs. ``RealtimeResult.x_ref`` records the set point in
        force at each tick, ``tracking_mse`` the error from it.

    Returns
    -------
    RealtimeResult
    """
    if overrun not in _POLICIES:
        raise ValueError(f"overrun must be one of {_POLICIES}, got {overrun!r}")
    check_references(references)
    model = _plant_of(controller, plant_model)
    if x0 is None:
        raise ValueError("x0 (the true initial state) is required")
    rate, period, latency, n = _timing(controller.model, rate, duration, latency)
    loop = _Loop(controller, model, x0, period, latency, n, overrun, dt_max, seed, references)
    if warmup and optional(controller, "reset") is not None:
        _warm_up(controller, model, x0)
    fig = _live_figure() if live else None
    with _gc_paused(pause_gc):
        loop.start(clock)
        for k in range(n):
            ts = loop.begin_tick(k)
            if skip_late and loop.now() > ts + period:
                loop.skip(k)    # the whole slot of tick k passed while an earlier step overran
                continue
            loop.wait_until(ts, spin, sleep)
            loop.tick(k, w, v)
            if progress is not None:
                progress(k, None)
            if (fig is not None and loop.T["done"][k] - loop.last_draw >= live_every
                    and (k + 1) * period - loop.now() > 0.5 * period):
                _live_update(fig, loop.plant, loop.T, loop.XH, k, period, latency)
                loop.last_draw = loop.now()
    res = loop.result(rate, duration)
    if fig is not None:
        import matplotlib.pyplot as plt
        res.plot(fig=fig)
        plt.ioff()
    return res


def _plant_of(controller, plant_model):
    """The plant model of a run (the controller's by default), its dimensions checked."""
    aug = optional(controller, "augmentation")
    if plant_model is None and aug is not None:
        raise ValueError("plant_model: a controller that estimates parameters or a disturbance "
                         "(n_theta > 0 or offset_free) has no default plant; pass plant_model=")
    model = plant_model if plant_model is not None else controller.model
    cm = controller.model
    cnx = cm.nx if aug is None else aug.nx          # the physical states of x_hat
    if (model.nx, model.nu, model.ny) != (cnx, cm.nu, cm.ny):
        raise ValueError(f"plant_model dimensions (nx, nu, ny) = {(model.nx, model.nu, model.ny)} "
                         f"differ from the controller's {(cnx, cm.nu, cm.ny)}")
    return model


def _timing(cm, rate, duration, latency):
    """``(rate, period, latency, ticks)`` of a run, validated against the controller's model ``cm``."""
    import warnings

    rate = 1.0 / cm.Ts if rate is None else float(rate)
    if not np.isfinite(rate) or rate <= 0:
        raise ValueError(f"rate must be a positive number of Hz, got {rate!r}")
    period = 1.0 / rate
    if abs(period - cm.Ts) > 1e-9 * cm.Ts:
        warnings.warn(f"rate {rate:g} Hz differs from the controller's 1/Ts = {1 / cm.Ts:g} Hz",
                      stacklevel=3)
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration must be > 0 seconds, got {duration!r}")
    latency = float(latency)
    if not 0.0 <= latency <= period:
        raise ValueError(f"latency must be in [0, period = {period:g}] s, got {latency!r}")
    return rate, period, latency, int(round(duration * rate))


def _warm_up(controller, model, x0):
    """``Ne + 2`` untimed steps on the measurement of ``x0``, then ``reset()``."""
    y0 = model.output(np.asarray(x0, float))
    for _ in range(optional(controller, "problem.Ne", 0) + 2):
        controller.step(y0)
    controller.reset()


def _live_figure():
    """An interactive matplotlib figure, or None (with a message) without a display."""
    if has_display():
        import matplotlib.pyplot as plt
        plt.ion()
        return plt.figure(figsize=(10, 8))
    print("realtime: --live needs a display (no DISPLAY/WAYLAND_DISPLAY); "
          "running without the live plot, the PNG report is written at the end")
    return None


class _Loop:
    """The state of one :func:`run`: the plant, the records per tick and the overrun policy."""

    def __init__(self, controller, model, x0, period, latency, n, overrun, dt_max, seed,
                 references):
        self.controller, self.model, self.period, self.latency = controller, model, period, latency
        self.n, self.overrun, self.references = n, overrun, references
        self.rng = np.random.default_rng(seed)
        nx, nu, ny = model.nx, model.nu, model.ny
        u_prev0 = optional(controller, "window.u_last")
        self.u_cur = np.zeros(nu) if u_prev0 is None else np.asarray(u_prev0, float).copy()
        self.plant = _Plant(model, x0, self.u_cur, dt_max if dt_max is not None else period / 10)
        self.informs = _accepts_u_applied(controller)
        self.T = {k: np.zeros(n) for k in ("sched", "start", "call", "done", "apply", "deadline")}
        self.miss, self.skipped = np.zeros(n, bool), np.zeros(n, bool)
        self.X, self.Y = np.zeros((n, nx)), np.zeros((n, ny))
        self.XH, self.U = np.zeros((n, nx)), np.zeros((n, nu))
        self.iters = np.full(n, -1)
        self.XR = np.full((n, nx), np.nan)
        self.x_ref_now = _reference_now(controller, nx)
        self.ref_pending = {}             # schedule entries not yet passed to step()
        self.policy, self.info = [], []
        self.plan, self.plan_age = None, 0   # last on-time plan and ticks since it was computed
        self.pending_applied = None       # u_applied to tell the controller at its next step
        self.uninformed = 0
        self.last_draw = -np.inf
        self.deadline = 0.0

    def start(self, clock):
        t0 = clock()
        self.now = lambda: clock() - t0  # noqa: E731

    def begin_tick(self, k):
        """Tick ``k``'s schedule, its reference and deadline; its start time."""
        ts = k * self.period
        self.T["sched"][k] = ts
        self.ref_pending.update(reference_at(self.references, k))
        if "x_ref" in self.ref_pending and self.ref_pending["x_ref"] is not None:
            self.x_ref_now = np.atleast_2d(np.asarray(self.ref_pending["x_ref"], float))[0]
        self.XR[k] = self.x_ref_now
        self.deadline = ts + (self.latency if self.latency > 0 else self.period)
        return ts

    def _overrun_input(self, k):
        """A missed deadline: the policy's input is scheduled at the deadline."""
        self.miss[k] = True
        self.plan_age += 1
        u_applied = _policy_input(self.overrun, self.plan, self.plan_age, self.u_cur)
        return u_applied, self.plant.schedule(self.deadline, u_applied)

    def skip(self, k):
        """No measurement and no step at tick ``k``; the overrun policy supplies its input."""
        self.skipped[k] = True
        u_applied, t_apply = self._overrun_input(k)
        self.u_cur = u_applied
        self.T["start"][k] = self.T["call"][k] = self.T["done"][k] = np.nan
        self.T["apply"][k], self.T["deadline"][k] = t_apply, self.deadline
        self.X[k], self.Y[k], self.XH[k], self.U[k] = np.nan, np.nan, np.nan, u_applied
        self.info.append(None)
        self.policy.append(self.overrun)

    def wait_until(self, ts, spin, sleep):
        """Catch the plant up while waiting, sleep, then spin until ``ts``."""
        self.plant.advance_to(min(self.now(), ts))
        rem = ts - self.now()
        if rem > spin:
            sleep(rem - spin)
        while self.now() < ts:
            pass

    def _step(self, y):
        """The controller's step on ``y`` (telling it the input applied after an overrun)."""
        c, refs = self.controller, self.ref_pending
        if self.pending_applied is not None and self.informs:
            try:
                return c.step(y, u_applied=self.pending_applied, **refs)
            except ValueError:      # e.g. generated C: no u_applied; stop trying
                self.informs = False
                self.uninformed += 1
        return c.step(y, **refs)

    def tick(self, k, w, v):
        """Measure, step, apply (or apply the overrun policy) and record tick ``k``."""
        model, now, ts = self.model, self.now, self.T["sched"][k]
        t_start = now()
        x = self.plant.advance_to(t_start)
        if w is not None:
            self.plant.w = np.asarray(w(self.rng, model.nx), float).reshape(model.nx)
        vk = np.asarray(v(self.rng, model.ny), float).reshape(model.ny) if v is not None \
            else np.zeros(model.ny)
        y = model.output(x, self.plant.u) + vk          # plant.u: the input held at t_start
        t_call = now()
        u = self._step(y)
        self.ref_pending = {}
        t_done = now()
        self.pending_applied = None
        u = np.asarray(u, float).reshape(-1)
        if t_done <= self.deadline:
            t_apply = self.plant.schedule(ts + self.latency if self.latency > 0 else t_done, u)
            u_applied, pol = u, "fresh"
            self.plan, self.plan_age = np.atleast_2d(np.asarray(self.controller.plan, float)), 0
        else:
            u_applied, t_apply = self._overrun_input(k)
            pol = self.overrun
            if self.informs:
                self.pending_applied = u_applied
            else:
                self.uninformed += 1
        self.u_cur = u_applied
        self._record(k, (t_start, t_call, t_done, t_apply), x, y, u_applied, pol)

    def _record(self, k, times, x, y, u_applied, pol):
        T = self.T
        T["start"][k], T["call"][k], T["done"][k], T["apply"][k] = times
        T["deadline"][k] = self.deadline
        self.X[k], self.Y[k], self.U[k] = x, y, u_applied
        self.XH[k] = np.asarray(self.controller.x_hat, float).reshape(-1)
        last = optional(self.controller, "last")
        self.info.append(last)
        self.iters[k] = optional(last, "iterations", -1) if last is not None else -1
        self.policy.append(pol)

    def result(self, rate, duration):
        """The :class:`RealtimeResult` (the plant advanced to the end of the last period)."""
        plant, T = self.plant, self.T
        plant.advance_to(max(self.n * self.period, plant.t))
        wall = self.now()
        return RealtimeResult(rate, self.period, self.latency, duration, self.overrun, T["sched"],
                              T["start"], T["call"], T["done"], T["apply"], T["deadline"],
                              self.miss, self.policy, self.X, self.Y, self.XH, self.U, self.iters,
                              np.array(plant.log_t), np.array(plant.log_x), np.array(plant.log_u),
                              self.uninformed, type(self.controller).__name__, wall, self.info,
                              self.skipped, self.XR)


def _live_update(fig, plant, T, XH, k, period, latency):
    import matplotlib.pyplot as plt

    fig.clf()
    ax = fig.subplots(2, 1, sharex=True)
    px = np.array(plant.log_x)
    ax[0].plot(plant.log_t, px)
    ax[0].plot(T["start"][:k + 1], XH[:k + 1], ".", ms=2)
    ax[0].set_ylabel("state")
    ax[1].plot(T["sched"][:k + 1], (T["done"][:k + 1] - T["start"][:k + 1]) * 1e3, ".", ms=2)
    ax[1].axhline((latency if latency > 0 else period) * 1e3, color="r")
    ax[1].set_ylabel("compute [ms]")
    fig.canvas.draw_idle()
    plt.pause(0.001)
