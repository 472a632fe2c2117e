"""Validation harness: the LTV-QP against the full NLP (docs/ltv-qp.md).

Two parts. *Per step*: the simultaneous LTV controller drives the plant and an
NLPController shadows it on the same measurements and the same applied
inputs, so both solve the same problem at every sample; it records ``|du|``,
``|dx_hat|``, the relative gap of the true (nonlinear) objective of the LTV
solution against the NLP's, and the constraint violation of the LTV
solution's nonlinear rollout. *Closed loop*: simultaneous, independent and
NLP controllers each run the same noise realisation; trajectories, MSE and
per-step times.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from .controllers import IndependentController, SimultaneousController
from .estimator import Estimator
from .nlp import NLPController, NLPEstimator
from .sim import check_references, closed_loop, reference_at

__all__ = ["validate", "ValidationReport"]


@dataclass
class ValidationReport:
    """Result of :func:`validate`; ``table()``, ``to_dict()``, ``plot(path)``."""

    du: np.ndarray
    dx_hat: np.ndarray
    cost_gap: np.ndarray
    violation: np.ndarray
    closed: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)

    def summary(self):
        def stats(a):
            a = np.asarray(a, float)
            return {"max": float(np.nanmax(a)), "median": float(np.nanmedian(a))}
        out = {"per_step": {"abs_du": stats(self.du), "abs_dx_hat": stats(self.dx_hat),
                            "rel_cost_gap": stats(self.cost_gap), "violation": stats(self.violation)},
               "closed_loop": {}}
        for name, r in self.closed.items():
            t = r.step_times
            out["closed_loop"][name] = {
                "mse": r.mse, "tracking_mse": r.tracking_mse, "estimation_mse": r.estimation_mse,
                "step_time_median_s": float(np.median(t)), "step_time_max_s": float(np.max(t)),
                "fallbacks": int(sum(i.status != "ok" for i in r.info)),
                "max_state_violation": float(self.settings["x_violation"](r.x)),
            }
        return out

    def to_dict(self):
        d = self.summary()
        d["settings"] = {k: v for k, v in self.settings.items() if not callable(v)}
        d["series"] = {"abs_du": self.du.tolist(), "abs_dx_hat": self.dx_hat.tolist(),
                       "rel_cost_gap": self.cost_gap.tolist(), "violation": self.violation.tolist()}
        d["closed_loop_series"] = {n: {"x": r.x.tolist(), "u": r.u.tolist(), "x_hat": r.x_hat.tolist(),
                                       "step_time": r.step_times.tolist()}
                                   for n, r in self.closed.items()}
        return d

    def table(self):
        s = self.summary()
        lines = ["per step (LTV-QP vs NLP on the same data)", f"{'metric':<16}{'median':>12}{'max':>12}"]
        for k, v in s["per_step"].items():
            lines.append(f"{k:<16}{v['median']:>12.3g}{v['max']:>12.3g}")
        lines += ["", "closed loop (same noise realisation)",
                  f"{'method':<14}{'MSE':>10}{'ref. MSE':>10}{'est. MSE':>10}{'median ms':>11}"
                  f"{'max ms':>9}{'fallb.':>7}{'x viol.':>9}"]
        for n, v in s["closed_loop"].items():
            lines.append(f"{n:<14}{v['mse']:>10.4g}{v['tracking_mse']:>10.4g}{v['estimation_mse']:>10.3g}"
                         f"{1e3 * v['step_time_median_s']:>11.3f}{1e3 * v['step_time_max_s']:>9.2f}"
                         f"{v['fallbacks']:>7d}{v['max_state_violation']:>9.2g}")
        return "\n".join(lines)

    def plot(self, path):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        nx = next(iter(self.closed.values())).x.shape[1] if self.closed else 0
        fig, ax = plt.subplots(nx + 3, 1, figsize=(9, 2.2 * (nx + 3)), sharex=False)
        for n, r in self.closed.items():
            for i in range(nx):
                ax[i].plot(r.t, r.x[:, i], label=f"{n}")
                ax[i].set_ylabel(f"x{i + 1}")
            if r.u.shape[1]:                 # an estimator's plant may have no input
                ax[nx].step(r.t[:-1], r.u[:, 0], where="post", label=n)
            ax[nx + 1].semilogy(1e3 * r.step_times, label=n)
        r = next(iter(self.closed.values()), None)
        if r is not None and r.x_ref is not None and np.any(np.nan_to_num(r.x_ref) != 0):
            for i in range(nx):      # the reference in force at each sample (NaN: not drawn)
                ax[i].step(r.t[:-1], r.x_ref[:, i], "k--", where="post", lw=0.8, label="x_ref")
        ax[nx].set_ylabel("u")
        ax[nx + 1].set_ylabel("step time [ms]")
        ax[nx + 2].semilogy(np.maximum(self.du, 1e-16), label="|u_LTV - u_NLP|")
        ax[nx + 2].semilogy(np.maximum(self.dx_hat, 1e-16), label="|x̂_LTV - x̂_NLP|")
        ax[nx + 2].semilogy(np.maximum(np.abs(self.cost_gap), 1e-16), label="|rel. cost gap|")
        ax[nx + 2].set_xlabel("sample")
        for a in ax:
            a.grid(True, alpha=0.3)
            if a.get_legend_handles_labels()[0]:
                a.legend(fontsize=7, loc="upper right")
        ax[0].set_title("rtmhempc validation: LTV-QP vs full NLP")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


def _violation_fn(problem):
    def viol(X):
        b = problem.x_bounds
        return 0.0 if b is None else max(b.violation(x) for x in np.atleast_2d(X))
    return viol


def validate(problem, x0, x_prior, steps=60, seed=0, w=None, v=None, sqp_iterations=1,
             solver_options=None, ipopt_options=None, progress=False, solver="auto",
             references=None, parameters=None, plant=None):
    """Run the LTV-QP against the NLP, per step and in closed loop.

    Parameters
    ----------
    problem : Problem
    x0, x_prior : array_like (nx,)
        True initial state and the controllers' prior.
    steps : int
    seed : int
        Noise seed (the same realisation for every controller).
    w, v : callable, optional
        Noise generators, see :func:`rtmhempc.sim.closed_loop`.
    sqp_iterations : int
        For the LTV controller.
    solver, solver_options : str, dict, optional
        QP solver of the LTV controller and its settings (see
        :class:`~rtmhempc.SimultaneousController`).
    references : dict or callable, optional
        Reference schedule given to every controller (see
        :func:`rtmhempc.sim.reference_at`).
    parameters : array_like (steps, n_p), optional
        Known parameters (models with ``n_p > 0``): the plant runs with them and
        every controller is given ``p_k``.
    plant : Model, optional
        The true system (default: the problem's model). Required for a problem with
        estimated parameters or ``offset_free`` (its model is not a plant).

    Returns
    -------
    ValidationReport
        For an estimation problem (``Nc = 0``): :class:`~rtmhempc.Estimator` against
        :class:`~rtmhempc.nlp.NLPEstimator` (``du`` zero, the cost gap of ``Psi_E``), closed
        loops ``"estimator"`` and ``"nlp"`` with the plant's input at zero.
    """
    if problem.Nc == 0:
        return _validate_estimation(problem, x0, x_prior, steps, seed, w, v, sqp_iterations,
                                    solver_options, ipopt_options, solver, parameters, plant)
    if plant is None and problem.augmentation is not None:
        raise ValueError("plant: a problem with estimated parameters (n_theta > 0) or offset_free "
                         "has no default plant; pass plant=Model(...), the system it controls")
    mdl = problem.model if plant is None else plant
    ltv = SimultaneousController(problem, x_prior, sqp_iterations=sqp_iterations,
                                 solver=solver, solver_options=solver_options)
    nlp = NLPController(problem, x_prior, ipopt_options=ipopt_options)
    rng = np.random.default_rng(seed)
    x = np.asarray(x0, float)
    scale = mdl.Ts if mdl.continuous else 1.0
    du, dx, gap, viol = [], [], [], []
    xviol = _violation_fn(problem.core)
    cm = ltv.model               # the model of the QP (the augmented one with theta / d)
    u_prev = None
    it = range(steps)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc="validate (per step)", leave=False)
    Pa = None if parameters is None else np.asarray(parameters, float).reshape(steps, mdl.n_p)
    check_references(references)
    for k in it:
        pk = mdl.p_zero() if Pa is None else Pa[k]
        # the input held at the sample (feed-through): the last applied, u_prev = 0 at k = 0
        y = mdl.output(x, u_prev, pk) + (v(rng, mdl.ny) if v else 0.0)
        kw = reference_at(references, k)
        if Pa is not None:
            kw["p"] = pk
        u = ltv.step(y, **kw)
        un = nlp.step(y, u_applied=u_prev, **kw)
        du.append(float(np.max(np.abs(u - un))))
        dx.append(float(np.max(np.abs(ltv.x_hat - nlp.x_hat))))
        ne, x0h, W, U = ltv.solution
        wnlp, par = nlp._last_data
        Ua = np.array(ltv.window.U).reshape(ne, cm.nu)
        Ps = None if Pa is None else np.vstack([Pa[k - ne:k], np.tile(pk, (len(U), 1))])
        Gc = problem.core.G                  # the noise channels: the states see G w
        Wx = W if Gc is None else W @ Gc.T
        Xr = cm.simulate(x0h, np.vstack([Ua, U]), np.vstack([Wx, np.zeros((len(U), cm.nx))]), P=Ps)
        f_ltv = wnlp.objective(Xr, W, U, par)[0]
        f_nlp = nlp.last.cost_estimation * problem.phi + nlp.last.cost_control * (1 - problem.phi)
        gap.append((f_ltv - f_nlp) / max(abs(f_nlp), 1e-12))
        vv = xviol(Xr)
        if problem.u_bounds is not None:
            vv = max(vv, max(problem.u_bounds.violation(ui) for ui in U))
        viol.append(vv)
        u_prev = u
        x = np.asarray(mdl.Fp(x, u, pk)).reshape(-1) + scale * (w(rng, mdl.nx) if w else 0.0)
    closed = {}
    for name, C, kw in (("simultaneous", SimultaneousController, dict(sqp_iterations=sqp_iterations,
                                                                      solver_options=solver_options)),
                        ("independent", IndependentController, dict(sqp_iterations=sqp_iterations,
                                                                    solver_options=solver_options)),
                        ("nlp", NLPController, dict(ipopt_options=ipopt_options))):
        closed[name] = closed_loop(C(problem, x_prior, **kw), x0, steps, w=w, v=v, seed=seed,
                                   progress=progress, references=references, parameters=Pa,
                                   plant=plant)
    settings = dict(model=mdl.name, Ne=problem.Ne, Nc=problem.Nc, phi=problem.phi, steps=steps,
                    seed=seed, sqp_iterations=sqp_iterations, x0=list(map(float, x0)),
                    x_prior=list(map(float, x_prior)), x_violation=_violation_fn(problem))
    return ValidationReport(np.array(du), np.array(dx), np.array(gap), np.array(viol), closed, settings)


def save_json(report, path):
    with open(path, "w") as fh:
        json.dump(report.to_dict(), fh, indent=1, sort_keys=True)


def _validate_estimation(problem, x0, x_prior, steps, seed, w, v, sqp_iterations, solver_options,
                         ipopt_options, solver, parameters, plant):
    """:func:`validate` of an estimation problem: the LTV estimator against the NLP one."""
    mdl = problem.model if plant is None else plant
    kw = dict(sqp_iterations=sqp_iterations, solver=solver, solver_options=solver_options)
    ltv, nlp = Estimator(problem, x_prior, **kw), NLPEstimator(problem, x_prior, ipopt_options)
    rng = np.random.default_rng(seed)
    x, scale = np.asarray(x0, float), (mdl.Ts if mdl.continuous else 1.0)
    Pa = None if parameters is None else np.asarray(parameters, float).reshape(steps, mdl.n_p)
    dx, gap, viol = [], [], []
    xviol = _violation_fn(problem.core)
    for k in range(steps):
        pk = mdl.p_zero() if Pa is None else Pa[k]
        u0 = np.zeros(mdl.nu)
        y = mdl.output(x, u0, pk) + (v(rng, mdl.ny) if v else 0.0)
        kp = {} if Pa is None else {"p": pk}
        dx.append(float(np.max(np.abs(ltv.step(y, **kp) - nlp.step(y, **kp)))))
        f_ltv, f_nlp = ltv.last.cost_estimation, nlp.last.cost_estimation
        gap.append((f_ltv - f_nlp) / max(abs(f_nlp), 1e-12))
        viol.append(xviol(ltv.x_hat))
        x = np.asarray(mdl.Fp(x, u0, pk)).reshape(-1) + scale * (w(rng, mdl.nx) if w else 0.0)
    closed = {name: closed_loop(E(problem, x_prior, **ekw), x0, steps, w=w, v=v, seed=seed,
                                parameters=Pa, plant=plant)
              for name, E, ekw in (("estimator", Estimator, kw),
                                   ("nlp", NLPEstimator, dict(ipopt_options=ipopt_options)))}
    settings = dict(model=mdl.name, Ne=problem.Ne, Nc=0, phi=1.0, steps=steps, seed=seed,
                    sqp_iterations=sqp_iterations, x0=list(map(float, x0)),
                    x_prior=list(map(float, x_prior)), x_violation=_violation_fn(problem))
    return ValidationReport(np.zeros(steps), np.array(dx), np.array(gap), np.array(viol), closed,
                            settings)
