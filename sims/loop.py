"""One closed-loop run with failure bookkeeping (shared by both examples).

Same plant convention as :func:`rtmhempc.sim.closed_loop`: ``y_k = h(x_k) + v_k``,
``u_k = ctrl.step(y_k)``, ``x_{k+1} = F(x_k, u_k) + Ts w_k`` (``w`` is a rate
held over the sample), noise drawn in the order v_k, w_k from one generator.
Two additions the Monte Carlo needs:

* the run stops when the true state leaves ``|x|_inf <= diverge_at`` or
  becomes non-finite (the cubic plant of example 1 escapes in finite time);
  the remaining samples are NaN and the run is marked ``diverged``;
* once the controller returns a non-finite estimate it cannot recover (its
  nominal trajectory is NaN); from then on the plant runs open loop
  (``u = 0``) and the run is marked ``dead_at = k``; the same when
  ``step()`` raises (the message is kept in ``error``). That keeps the cost of
  the failure in the MSE without spending 4000 OSQP iterations per step.
"""
from __future__ import annotations

import time

import numpy as np

from rtmhempc.nlp import METHODS, make_controller   # noqa: F401  (re-exported for the examples)

__all__ = ["METHODS", "make_controller", "task_controller", "run_loop"]


def task_controller(task, problem, x_prior):
    """The task's controller; ``task["solver"]`` (if set) is the LTV controllers' QP solver."""
    opts = {}
    if task.get("solver") and task["method"] != "nlp":
        opts["solver"] = task["solver"]
    return make_controller(task["method"], problem, x_prior, **opts)


def run_loop(ctrl, x0, steps, w, v, rng, diverge_at=np.inf, plan_states=False):
    """Run ``steps`` samples; returns a dict of arrays and failure counters.

    ``w(rng, nx)`` and ``v(rng, ny)`` draw the noises. With ``plan_states`` the
    predicted terminal state ``x_{k+Nc|k}`` of each step is kept as well.
    """
    model = ctrl.model
    nx, ny, nu = model.nx, model.ny, model.nu
    scale = model.Ts if model.continuous else 1.0
    X = np.full((steps + 1, nx), np.nan); X[0] = np.asarray(x0, float)
    Y = np.full((steps, ny), np.nan); U = np.full((steps, nu), np.nan)
    XH = np.full((steps, nx), np.nan); T = np.full(steps, np.nan)
    XN = np.full((steps, nx), np.nan) if plan_states else None
    fallback, dead_at, diverged, iters, qps, error = 0, None, False, 0, 0, None
    for k in range(steps):
        vk = v(rng, ny)
        Y[k] = model.output(X[k], U[k - 1] if k else None) + vk   # held input (feed-through)
        if dead_at is None:
            t0 = time.perf_counter()
            try:
                U[k] = ctrl.step(Y[k])
            except Exception as exc:   # e.g. OSQP refusing non-finite data: the controller is dead
                T[k] = time.perf_counter() - t0
                error = f"k={k}: {type(exc).__name__}: {exc}"
                dead_at, U[k] = k, 0.0
                wk = w(rng, nx)
                X[k + 1] = np.asarray(model.F(X[k], U[k]), float).reshape(-1) + scale * wk
                if not np.all(np.isfinite(X[k + 1])) or np.max(np.abs(X[k + 1])) > diverge_at:
                    diverged = True
                    break
                continue
            T[k] = time.perf_counter() - t0
            XH[k] = ctrl.x_hat
            info = ctrl.last
            iters += int(info.iterations)
            qps += int(info.sqp_iterations)
            if info.status != "ok":
                fallback += 1
            if not np.all(np.isfinite(XH[k])) or not np.all(np.isfinite(U[k])):
                dead_at = k
                U[k] = 0.0
            elif plan_states:
                XN[k] = model.simulate(XH[k], ctrl.plan)[-1]
        else:
            U[k] = 0.0
        wk = w(rng, nx)
        X[k + 1] = np.asarray(model.F(X[k], U[k]), float).reshape(-1) + scale * wk
        if not np.all(np.isfinite(X[k + 1])) or np.max(np.abs(X[k + 1])) > diverge_at:
            diverged = True
            if not np.all(np.isfinite(X[k + 1])):
                X[k + 1] = np.nan
            break
    return dict(x=X, y=Y, u=U, x_hat=XH, step_time=T, x_terminal=XN, fallback=fallback,
                dead_at=dead_at, diverged=diverged, iterations=iters, qps=qps, steps_run=k + 1,
                error=error)


def timing_summary(step_time):
    st = step_time[np.isfinite(step_time)]
    if st.size == 0:
        return dict(mean_step_s=None, median_step_s=None, max_step_s=None, total_s=0.0)
    return dict(mean_step_s=float(st.mean()), median_step_s=float(np.median(st)),
                max_step_s=float(st.max()), total_s=float(st.sum()))
