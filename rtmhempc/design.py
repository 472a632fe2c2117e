"""Horizon design after the paper's Theorem 1 and example 1.

Control horizon (Theorem 1)::

    N_c = ceil(1 + ln(delta (L - 1) / (1 - Dw)) / ln(L / (L - 1)))

with ``L = max_i L_i``, ``L_i = Psi_C,i / sigma(x)``, ``sigma(x) = lambda_min(Qc) |x|^2``
and ``Dw`` the disturbance/control ratio ``Delta^w_c``. As in example 1, ``L``
and ``omega`` are computed by simulation: from the initial condition that
maximises the control cost, a closed loop is run for every control horizon
``i = 1..N_max`` (with the chosen controller: simultaneous or independent,
so the estimation error is part of it) and, at every sample ``k`` whose
estimate is not yet near the set point (``sigma(x_k) >= rel_floor sigma(x_0)``),

    L_i   = max_k Psi_C,i(k) / sigma(x_k|k)          (L_0 = S / lambda_min(Qc))
    omega(i) = max_k Upsilon(Xi_k) / l_c(x_k|k, u_k|k) + Dw / delta,

``Xi_k`` the end of the planned trajectory (nonlinear rollout of the plan from
``x_k|k``). ``omega`` must satisfy ``delta * omega < 1``; the smallest such
``i`` is reported next to the formula's ``N_c``.

``Dw`` defaults to the paper's ``0.1`` (its figure uses ``delta = 1``,
``Delta^w_c = 0.1``). With ``Qwc`` and ``w_max`` it is computed instead as
``Qwc w_max^2 / l_c(x_0|0, u_0|0)`` at the design initial condition (the
paper's max-min ratio is unbounded near the origin, so we evaluate it where
the design starts).

Estimation horizon of example 1 (scalar ``dx/dt = a x^3 + u``, ``y = x``)::

    N_e = ceil(4 (2 + ((P^-1 Re)^1/2 + (P^-1 Qe)^1/2 a g) / ((Qe Re)^1/2 K))^2)

with ``g = 3 x0_max^3``, ``K`` the smallest equivalent controller gain
``-u_k / x_k|k`` along a closed-loop run, and ``P`` the arrival covariance:
the formula is evaluated with ``P0`` (what ``arrival="fixed"`` keeps) and with
the ``P`` that the ``"ekf"`` and ``"adaptive"`` arrival costs reach at the end
of the run (and the largest ``P^-1`` along it). Its estimation-error bound
(the paper's eq. for example 1, with ``theta`` and ``mu``) is returned as a
curve next to the realised error.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from . import examples
from .controllers import IndependentController, SimultaneousController
from .sim import closed_loop, uniform_noise

__all__ = ["nc_formula", "ne_formula", "ControlDesign", "EstimationDesign", "control_horizon",
           "estimation_horizon", "design_example", "paper_setup"]

CONTROLLERS = {"simultaneous": SimultaneousController, "independent": IndependentController}

#: the design solves each control problem to convergence (SQP on the LTV QP), not one QP per step
SQP = dict(sqp_iterations=15, sqp_tol=1e-8)


def _ctrl(controller, problem, x_prior):
    if problem.model.n_theta:
        raise ValueError("problem: the design runs the closed loop on the problem's own model as "
                         "the plant, which a model with estimated parameters (n_theta > 0) is "
                         "not; design the horizons on the model with theta fixed (n_theta = 0)")
    return CONTROLLERS[controller](problem, x_prior, **SQP)


def _plant_step(model, x, u):
    """The design's plant: the problem's model, known parameters zero (the controller's default)."""
    return np.asarray(model.Fp(x, u, model.p_zero()), float).reshape(-1)


def nc_formula(L, delta=1.0, delta_w=0.1):
    """Theorem 1's minimum control horizon (1 when ``L <= 1`` or the log is <= 0)."""
    if not 0 <= delta_w < 1:
        raise ValueError(f"Delta^w_c must be in [0, 1), got {delta_w}")
    if L <= 1 + 1e-12:
        return 1
    arg = delta * (L - 1) / (1 - delta_w)
    if arg <= 0:
        return 1
    return max(1, math.ceil(1 + math.log(arg) / math.log(L / (L - 1))))


def ne_formula(P_inv, Qe, Re, a, g, K):
    """Example 1's minimum estimation horizon (scalar quantities)."""
    if K <= 0:
        raise ValueError(f"the controller gain K must be positive, got {K}")
    t = (math.sqrt(P_inv * Re) + math.sqrt(P_inv * Qe) * a * g) / (math.sqrt(Qe * Re) * K)
    return math.ceil(4 * (2 + t) ** 2)


def error_bound(k, Ne, Ne_min, x0_err, P_inv, Qe, Re, a, g, K, w_norm, v_norm, theta=1.0, mu=0.05):
    """Example 1's estimation-error bound at samples ``k`` (``i = k // Ne`` windows elapsed)."""
    sq = math.sqrt
    i = np.asarray(k) // max(Ne, 1)
    T1 = 2 + (sq(P_inv * Re) + sq(P_inv * Qe) * a * g) / (sq(Qe * Re) * K)
    T2 = 2 / K + (sq(Qe * Re) * K + sq(P_inv * Qe) * a * g) / (sq(P_inv * Qe) * K)
    T3 = 2 * g / K + (sq(Re * Qe) * K + sq(P_inv * Re)) / (sq(P_inv * Qe) * K)
    r = theta * Ne_min / (2 * Ne)
    return x0_err * r ** i * T1 + 2 * (1 + mu) * (w_norm * T2 + v_norm * T3)


@dataclass
class ControlDesign:
    """Result of :func:`control_horizon`.

    Attributes
    ----------
    controller : str
        ``"simultaneous"`` or ``"independent"``.
    horizons : list of int
        ``0..N_max``; the index of ``L_i`` and ``omega``.
    L_i : list of float
        ``L_i`` per horizon (``L_0 = lambda_max(S) / lambda_min(Qc)``; nan when no sample of the
        run counted).
    omega : list of float
        ``omega(i)`` per horizon, including ``Dw / delta`` (index 0: nan).
    L : float
        ``max_i L_i``, what Theorem 1's formula uses.
    delta, delta_w : float
        ``delta`` and the ``Delta^w_c`` used.
    delta_w_source : str
        Where ``delta_w`` came from: ``"given"``, ``"paper (0.1)"`` or ``"Qwc w_max^2 / l_c(x0)"``.
    Nc : int
        Theorem 1's minimum control horizon from ``L`` (:func:`nc_formula`).
    Nc_simulated : int
        The smallest horizon ``i <= N_max`` with ``delta * omega(i) < 1``; ``-1`` when no horizon up
        to ``N_max`` meets it (raise ``N_max``, or the condition does not hold for this problem).
    x0 : list of float
        Initial state of the design runs.
    fallbacks : int
        Steps over all runs whose status was not ``"ok"`` (they do not enter ``L_i`` or ``omega``).
    diverged : list of int
        Horizons whose closed loop diverged (non-finite step or ``|x| > 1e3``); their run stops there.
    """

    controller: str
    horizons: list            # i = 0..N_max
    L_i: list
    omega: list               # omega(i), i = 1..N_max (index 0: nan)
    L: float
    delta: float
    delta_w: float
    delta_w_source: str
    Nc: int                   # Theorem 1's formula
    Nc_simulated: int         # smallest i with delta * omega(i) < 1 (-1: none)
    x0: list
    fallbacks: int = 0
    diverged: list = field(default_factory=list)   # horizons whose closed loop diverged


@dataclass
class EstimationDesign:
    """Result of :func:`estimation_horizon`.

    Attributes
    ----------
    controller : str
        ``"simultaneous"`` or ``"independent"``.
    K_min : float
        Smallest equivalent controller gain ``-u_k / x_k|k`` on the ``arrival="fixed"`` run (samples
        with ``|x_k|k| >= x_tol``).
    g, a : float
        The formula's ``g = 3 x0_max^3`` and the model's ``a``.
    rows : list of dict
        One per arrival weight: ``source`` (which arrival cost and where on the run), ``P``,
        ``P_inv`` and ``Ne``, the formula's minimum (``-1`` when ``K_min <= 0``).
    bound : dict
        For the fixed-P row: ``k`` (samples), ``bound`` (the error bound) and ``error`` (the
        realised ``|x - x_hat|``).
    """

    controller: str
    K_min: float
    g: float
    a: float
    rows: list = field(default_factory=list)    # dicts: source, P, P_inv, Ne
    bound: dict = field(default_factory=dict)   # k, bound, error (for the fixed-P row)


def _ref_error(problem, x):
    """``x - x_ref`` with the unweighted (NaN reference) states at zero."""
    return np.where(np.isnan(problem.x_ref), 0.0, np.asarray(x, float) - problem.x_ref)


def _qc_floor(problem):
    """``lambda_min(Qc)``, the stage cost's lower bound Theorem 1 divides by; ValueError naming Qc
    when it is not positive."""
    lam = float(np.linalg.eigvalsh(problem.Qc).min())
    if not lam > 0:
        raise ValueError(f"Qc must be positive definite for the horizon design (Theorem 1 bounds "
                         f"the stage cost below by lambda_min(Qc) |x - x_ref|^2); its smallest "
                         f"eigenvalue is {lam:.3g}")
    return lam


def _sigma(problem, x):
    lam = _qc_floor(problem)
    e = _ref_error(problem, x)
    return lam * float(e @ e)


def paper_setup(example, constraints="S01"):
    """The design set-up of the paper's examples.

    Parameters
    ----------
    example : {"cubic", "vdp"}
        Example 1 (scalar cubic) or example 2 (van der Pol).
    constraints : {"S01", "S02"}
        Constraint set of example 1 (ignored for ``"vdp"``).

    Returns
    -------
    make : callable
        ``make(Nc, Ne=..., **overrides) -> Problem``, the example's problem with control horizon
        ``Nc`` (and the other :class:`~rtmhempc.problem.Problem` arguments overridden).
    candidates : list of ndarray
        Initial states among which the design picks the one with the largest control cost.
    x_prior : ndarray
        Prior of the initial state.
    w, v : callable
        Process and output noise generators ``(rng, n) -> ndarray``.
    """
    if example == "cubic":
        lim = (0.0, 0.01) if constraints == "S01" else (0.0, 0.1)
        sd = 0.02 if constraints == "S01" else 0.2
        v = lambda rng, n: rng.normal(0.0, sd, n)  # noqa: E731

        def make(Nc, Ne=30, **kw):
            return examples.cubic_problem(constraints, Ne=Ne, Nc=Nc, phi=0.5, **kw)
        cands = [np.array([s]) for s in np.linspace(-0.8, 0.8, 9) if abs(s) > 1e-12]
        # the paper's prior -2.5 (its i-IOSS figure, S01); without a state box (S02) the nominal
        # rollout of x^3 from -2.5 diverges within the window, so S02 starts from prior 0
        prior = np.array([-2.5]) if constraints == "S01" else np.zeros(1)
        return make, cands, prior, uniform_noise(*lim), v
    if example == "vdp":
        def make(Nc, Ne=10, **kw):
            return examples.van_der_pol_problem(Ne=Ne, Nc=Nc, **kw)
        cands = [np.array([a, b]) for a in (-1.5, 1.5) for b in (-1.0, 1.0)]
        return make, cands, np.zeros(2), uniform_noise(0, 0.25), uniform_noise(0, 0.025)
    raise ValueError(f"example must be 'cubic' or 'vdp', got {example!r}")


def _worst_x0(make, cands, x_prior, controller, N_ref=10):
    """The candidate initial condition with the largest first-step control cost."""
    best, best_c = None, -np.inf
    for x0 in cands:
        p = make(N_ref)
        ctrl = _ctrl(controller, p, x_prior)
        ctrl.step(p.model.output(x0))
        c = ctrl.last.cost_control
        if np.isfinite(c) and c > best_c:
            best, best_c = x0, c
    return best


def control_horizon(make, x0, x_prior, controller="simultaneous", N_max=30, steps=20, w=None,
                    v=None, seed=0, delta=1.0, delta_w=None, Qwc=None, w_max=None, rel_floor=1e-2):
    """L_i, omega(i) and Theorem 1's N_c by simulation (see the module docstring).

    Parameters
    ----------
    make : callable
        ``make(Nc) -> Problem``: the problem with control horizon ``Nc`` and every other argument
        fixed (called for ``Nc = 1..N_max``).
    x0, x_prior : array_like (nx,)
        True initial state of every run and the controller's prior.
    controller : {"simultaneous", "independent"}
        Which controller runs the loops (each step's QP iterated to convergence, ``SQP``).
    N_max : int
        Largest control horizon tried.
    steps : int
        Samples per closed-loop run.
    w, v : callable, optional
        Process and output noise generators ``(rng, n) -> ndarray``; none by default.
    seed : int
        Seed of the noise (the same for every horizon).
    delta : float
        Theorem 1's ``delta``.
    delta_w : float, optional
        ``Delta^w_c`` in ``[0, 1)``; default 0.1 (the paper's), or computed from ``Qwc`` and
        ``w_max`` when both are given.
    Qwc, w_max : float or array_like, optional
        Disturbance weight and bound for computing ``delta_w``.
    rel_floor : float
        Samples whose ``sigma(x_k|k)`` is below ``rel_floor`` times its first value (estimate at the
        set point) do not enter ``L_i`` and ``omega``.

    Returns
    -------
    ControlDesign
        ``Nc_simulated`` is the smallest horizon with ``delta * omega < 1``, or ``-1`` when none up to
        ``N_max`` has it; ``Nc`` is the formula's horizon.

    Raises
    ------
    ValueError
        When ``Delta^w_c >= 1`` (Assumption 5 fails) or ``Qc`` is not positive definite.
    """
    p0 = make(1)
    lam = _qc_floor(p0)
    L_i = [float(np.linalg.eigvalsh(p0.S).max() / lam)]
    omega = [float("nan")]
    dw_src = "given" if delta_w is not None else "paper (0.1)"
    dw = 0.1 if delta_w is None else float(delta_w)
    fallbacks = 0
    diverged = []
    for N in range(1, N_max + 1):
        p = make(N)
        ctrl = _ctrl(controller, p, x_prior)
        rng = np.random.default_rng(seed)
        x = np.asarray(x0, float)
        scale = p.model.Ts if p.model.continuous else 1.0
        Ls, om, s0 = [], [], None
        u = None                       # the input held at the sample (feed-through): 0 at k = 0
        for k in range(steps):
            vk = v(rng, p.model.ny) if v is not None else 0.0
            try:
                u = ctrl.step(p.model.output(x, u) + vk)
            except Exception:          # a diverged plant makes the LTV data non-finite
                if k == 0:             # not a divergence: the problem itself does not run
                    raise
                diverged.append(N)
                break
            info = ctrl.last
            fallbacks += info.status != "ok"
            xh = ctrl.x_hat
            s = _sigma(p, xh)
            s0 = s if s0 is None else s0
            e = _ref_error(p, xh)
            lc = float(e @ p.Qc @ e + (u - p.u_ref) @ p.Rc @ (u - p.u_ref))
            if k == 0 and N == 1 and delta_w is None and Qwc is not None and w_max is not None:
                wm = np.broadcast_to(np.asarray(w_max, float), (p.model.nx,))
                Qw = np.asarray(Qwc, float) * np.eye(p.model.nx) if np.ndim(Qwc) == 0 else np.asarray(Qwc)
                dw, dw_src = float(wm @ Qw @ wm) / lc, "Qwc w_max^2 / l_c(x0)"
            if s >= rel_floor * s0 and lc > 0 and info.status == "ok":
                Ls.append(info.cost_control / s)
                Xi = _ref_error(p, p.model.simulate(xh, ctrl.plan)[-1])
                om.append(float(Xi @ p.S @ Xi) / lc)
            wk = w(rng, p.model.nx) if w is not None else 0.0
            x = _plant_step(p.model, x, u) + scale * wk
            if not np.all(np.isfinite(x)) or np.max(np.abs(x)) > 1e3:
                diverged.append(N)
                break
        L_i.append(max(Ls) if Ls else float("nan"))
        omega.append((max(om) if om else float("nan")))
    omega = [o + dw / delta if np.isfinite(o) else o for o in omega]
    L = float(np.nanmax(L_i))
    if not dw < 1:
        raise ValueError(f"Delta^w_c = {dw:.3g} >= 1: Assumption 5 fails (Qwc too large or w_max)")
    Nc = nc_formula(L, delta, dw)
    ok = [i for i in range(1, N_max + 1) if np.isfinite(omega[i]) and delta * omega[i] < 1]
    return ControlDesign(controller, list(range(N_max + 1)), [float(x) for x in L_i],
                         [float(x) for x in omega], L, float(delta), float(dw), dw_src, int(Nc),
                         int(ok[0]) if ok else -1, [float(a) for a in np.ravel(x0)], int(fallbacks),
                         sorted(set(diverged)))


def estimation_horizon(make, x0, x_prior, controller="simultaneous", Nc=10, Ne=30, steps=60,
                       w=None, v=None, seed=0, a=1.0, x0_max=0.8, x_tol=0.05, theta=1.0, mu=0.05):
    """Example 1's N_e with P0 and with the P the EKF / adaptive arrival costs reach.

    Parameters
    ----------
    make : callable
        ``make(Nc, Ne=Ne, arrival=source) -> Problem`` with ``source`` in ``"fixed"``, ``"ekf"``,
        ``"adaptive"``; the model must be scalar (the formula is example 1's).
    x0, x_prior : array_like (1,)
        True initial state and prior.
    controller : {"simultaneous", "independent"}
        Which controller runs the loops.
    Nc, Ne : int
        Horizons of the runs.
    steps : int
        Samples per run.
    w, v : callable, optional
        Process and output noise generators ``(rng, n) -> ndarray``.
    seed : int
        Noise seed.
    a : float
        The cubic's coefficient in ``dx/dt = a x^3 + u``.
    x0_max : float
        Largest initial state, for ``g = 3 x0_max^3``.
    x_tol : float
        Samples with ``|x_k|k| < x_tol`` do not enter ``K_min`` (0/0 near the origin).
    theta, mu : float
        Constants of the error bound.

    Returns
    -------
    EstimationDesign

    Raises
    ------
    ValueError
        When the model is not scalar.
    """
    g = 3 * x0_max ** 3
    rows, K_min, bound = [], np.inf, {}
    for source in ("fixed", "ekf", "adaptive"):
        p = make(Nc, Ne=Ne, arrival=source)
        if p.model.nx != 1:
            raise ValueError("the N_e formula is example 1's (scalar system)")
        ctrl = _ctrl(controller, p, x_prior)
        rng_run = closed_loop(ctrl, x0, steps, w=w, v=v, seed=seed)
        # the arrival weight along the run
        Pinv_hist = [float(p.P0_inv[0, 0])]
        ctrl = _ctrl(controller, p, x_prior)
        rng = np.random.default_rng(seed)
        x = np.asarray(x0, float)
        scale = p.model.Ts
        Ks = []
        u = None
        for k in range(steps):
            vk = v(rng, 1) if v is not None else 0.0
            u = ctrl.step(p.model.output(x, u) + vk)
            Pinv_hist.append(float(ctrl.window.P_inv[0, 0]))
            xh = float(ctrl.x_hat[0])
            if abs(xh) >= x_tol:
                Ks.append(-float(u[0]) / xh)
            wk = w(rng, 1) if w is not None else 0.0
            x = _plant_step(p.model, x, u) + scale * wk
        if source == "fixed":
            K_min = min(Ks) if Ks else float("nan")
        Pi_end, Pi_max = Pinv_hist[-1], max(Pinv_hist)
        Qe, Re = float(p.Qe[0, 0]), float(p.Re[0, 0])
        for label, Pi in ((f"{source} (end of run)", Pi_end), (f"{source} (max P^-1 on run)", Pi_max)):
            if source == "fixed" and "max" in label:
                continue
            Nmin = ne_formula(Pi, Qe, Re, a, g, K_min) if K_min > 0 else -1
            rows.append({"source": label, "P": 1.0 / Pi, "P_inv": Pi, "Ne": Nmin})
        if source == "fixed":
            r = rng_run
            err = np.abs(r.x[:-1, 0] - r.x_hat[:, 0])
            rng2 = np.random.default_rng(seed)
            ws, vs = [], []
            for _ in range(steps):
                vs.append(float(np.abs(v(rng2, 1)).max()) if v is not None else 0.0)
                ws.append(float(np.abs(w(rng2, 1)).max()) if w is not None else 0.0)
            kk = np.arange(steps)
            Nmin = rows[0]["Ne"]
            b = error_bound(kk, Ne, Nmin, abs(float(x0[0]) - float(x_prior[0])), rows[0]["P_inv"],
                            Qe, Re, a, g, K_min, max(ws), max(vs), theta, mu) if K_min > 0 else kk * np.nan
            bound = {"k": kk.tolist(), "bound": np.asarray(b, float).tolist(), "error": err.tolist()}
    return EstimationDesign(controller, float(K_min), g, a, rows, bound)


def design_example(example="cubic", constraints="S01", N_max=30, steps=20, est_steps=60, Ne=None,
                   Nc=10, seed=0, delta=1.0, delta_w=None, Qwc=None, w_max=None, out=None,
                   progress=False):
    """Both controllers' control design (and example 1's estimation design); plots to ``out``.

    Returns
    -------
    dict
        ``example``, ``constraints``, ``control`` (controller name -> :class:`ControlDesign` as a
        dict), ``estimation`` (the same with :class:`EstimationDesign`, cubic only) and, with
        ``out``, ``plots`` (PNG paths). :func:`table` prints it, :func:`save_json` saves it.
    """
    make, cands, prior, w, v = paper_setup(example, constraints)
    res = {"example": example, "constraints": constraints if example == "cubic" else None,
           "control": {}, "estimation": {}}
    for name in CONTROLLERS:
        x0 = _worst_x0(make, cands, prior, name)
        cd = control_horizon(make, x0, prior, name, N_max=N_max, steps=steps, w=w, v=v, seed=seed,
                             delta=delta, delta_w=delta_w, Qwc=Qwc, w_max=w_max)
        res["control"][name] = asdict(cd)
        if example == "cubic":
            ed = estimation_horizon(make, x0, prior, name, Nc=Nc, Ne=30 if Ne is None else Ne,
                                    steps=est_steps, w=w, v=v, seed=seed, x0_max=0.8)
            res["estimation"][name] = asdict(ed)
    if out is not None:
        res["plots"] = plot(res, out)
    return res


def table(res):
    """Plain-text summary of :func:`design_example`."""
    lines = [f"horizon design: example {res['example']}"
             + (f", constraints {res['constraints']}" if res["constraints"] else ""), "",
             f"{'controller':<14}{'L':>9}{'Dw':>7}{'delta':>7}{'N_c(formula)':>14}{'N_c(omega<1)':>14}"]
    for n, c in res["control"].items():
        lines.append(f"{n:<14}{c['L']:>9.4g}{c['delta_w']:>7.3g}{c['delta']:>7.3g}{c['Nc']:>14d}"
                     f"{c['Nc_simulated']:>14d}")
    if res["estimation"]:
        lines += ["", f"{'controller':<14}{'K_min':>8}{'P source':<30}{'P^-1':>11}{'N_e':>6}"]
        for n, e in res["estimation"].items():
            for r in e["rows"]:
                lines.append(f"{n:<14}{e['K_min']:>8.4g}  {r['source']:<28}{r['P_inv']:>11.4g}{r['Ne']:>6d}")
    return "\n".join(lines)


def plot(res, out):
    """omega(N_c) and L_i for both controllers (and the error bound); returns the PNG paths."""
    import os

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out, exist_ok=True)
    tag = res["example"] + (f"_{res['constraints']}" if res["constraints"] else "")
    paths = []
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    colors = {"simultaneous": "tab:blue", "independent": "tab:red"}
    for n, c in res["control"].items():
        h = np.array(c["horizons"])
        ax[0].plot(h[1:], c["omega"][1:], "o-", ms=3, color=colors[n], label=n)
        ax[1].plot(h, c["L_i"], "o-", ms=3, color=colors[n], label=n)
        ax[0].axvline(c["Nc"], color=colors[n], ls=":", lw=1)
    d = next(iter(res["control"].values()))["delta"]
    ax[0].axhline(1 / d, color="k", lw=0.8, ls="--", label="1/delta")
    ax[0].set_yscale("log")
    ax[0].set_xlabel("N_c"); ax[0].set_ylabel("omega(N_c)")
    ax[1].set_xlabel("i"); ax[1].set_ylabel("L_i")
    for a_ in ax:
        a_.grid(True, alpha=0.3); a_.legend(fontsize=8)
    ax[0].set_title(f"omega(N_c), {tag} (dotted: formula N_c)")
    fig.tight_layout()
    p = os.path.join(out, f"omega_{tag}.png"); fig.savefig(p, dpi=110); plt.close(fig)
    paths.append(p)
    if res["estimation"]:
        fig, ax = plt.subplots(figsize=(6, 3.6))
        for n, e in res["estimation"].items():
            b = e["bound"]
            ax.semilogy(b["k"], b["bound"], color=colors[n], label=f"bound, {n}")
            ax.semilogy(b["k"], np.maximum(b["error"], 1e-8), color=colors[n], ls=":",
                        label=f"|x - x_hat|, {n}")
        ax.set_xlabel("sample"); ax.grid(True, alpha=0.3); ax.legend(fontsize=8)
        ax.set_title(f"estimation-error bound (P = P0), {tag}")
        fig.tight_layout()
        p = os.path.join(out, f"error_bound_{tag}.png"); fig.savefig(p, dpi=110); plt.close(fig)
        paths.append(p)
    return paths


def save_json(res, path):
    """Write the result of :func:`design_example` as JSON."""
    with open(path, "w") as fh:
        json.dump(res, fh, indent=1, sort_keys=True, default=float)
