"""Arrival-cost updates (docs/arrival-cost.md): ``arrival="fixed" | "ekf" | "adaptive"``.

The arrival cost is ``||x_{k-Ne} - xbar_{k-Ne}||^2_{P^-1}``. When the window
start moves (k >= Ne), the controllers set the next prior
``xbar_{k-Ne+1} = x_{k-Ne+1|k}`` and, for the non-fixed modes, the next
``P`` by one extended-Kalman-filter step taken at the smoothed first node
``x_s = x_{k-Ne|k}`` of the current window, with ``Qe^-1`` and ``Re^-1`` as the
process and measurement covariances:

    C = dh/dx(x_s),  A = dF/dx(x_s, u_{k-Ne})
    S = C P C' + Re^-1,   K = P C' S^-1
    P+ = (I - K C) P (I - K C)' + K Re^-1 K'              (Joseph form; skipped if y is missing)
    P- = A P+ A' / lambda + Qe^-1                         (lambda = 1 for "ekf")
    P_next = V clip(eig(P-), p_min, p_max) V'

``"adaptive"`` (after Sanchez, Murillo and Giovanini 2017, variable forgetting
factor with a dead zone; their exact constants are not available, this is
our law): the normalised innovation of the *prior*

    rho = eps' S^-1 eps / ny,   eps = y_{k-Ne} - h(xbar_{k-Ne})

measures how far the measurement disagrees with the arrival prior given
its covariance (``rho ~ 1`` when the prior is consistent). Inside the dead
zone ``rho <= dead_zone`` nothing is forgotten (``lambda = 1``); outside,
``lambda = max(lambda_min, dead_zone / rho)`` (continuous at the edge), so a
prior that the data contradict has its covariance inflated by up to
``1 / lambda_min`` per step and the window can move away from it. The
eigenvalue clip keeps ``p_min I <= P <= p_max I``.

Options (``Problem(..., arrival_options={...})``) and defaults:

=============  =======  ==========  ===============================================
option         ekf      adaptive    meaning
=============  =======  ==========  ===============================================
p_min          1e-12    1e-6        lower eigenvalue bound of P
p_max          1e12     1e6         upper eigenvalue bound of P
lambda_min     --       0.5         smallest forgetting factor, in (0, 1]
dead_zone      --       3.0         NIS threshold (per output) below which lambda = 1
=============  =======  ==========  ===============================================
"""
from __future__ import annotations

import numpy as np

__all__ = ["arrival_options", "update", "DEFAULTS"]

DEFAULTS = {
    "ekf": {"p_min": 1e-12, "p_max": 1e12},
    "adaptive": {"p_min": 1e-6, "p_max": 1e6, "lambda_min": 0.5, "dead_zone": 3.0},
}


def arrival_options(problem, mode, options):
    """Validated options for ``mode`` (defaults filled in); ``ValueError`` names the culprit."""
    if options is None:
        options = {}
    if not isinstance(options, dict):
        raise TypeError(f"arrival_options must be a dict, got {type(options).__name__}")
    out = dict(DEFAULTS[mode])
    for k, v in options.items():
        if k not in out:
            raise ValueError(f"arrival_options: unknown option {k!r} for arrival={mode!r} "
                             f"(known: {sorted(out)})")
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise TypeError(f"arrival_options[{k!r}] must be a number") from None
        if not np.isfinite(v) and k != "p_max":
            raise ValueError(f"arrival_options[{k!r}] must be finite")
        out[k] = v
    if not 0 <= out["p_min"] < out["p_max"]:
        raise ValueError(f"arrival_options: need 0 <= p_min < p_max, got {out['p_min']}, {out['p_max']}")
    if mode == "adaptive":
        if not 0 < out["lambda_min"] <= 1:
            raise ValueError(f"arrival_options['lambda_min'] must be in (0, 1], got {out['lambda_min']}")
        if out["dead_zone"] < 0:
            raise ValueError(f"arrival_options['dead_zone'] must be >= 0, got {out['dead_zone']}")
    from .sanity import check_definite_blocks as _check_definite

    for name, M in (("Qe", problem.Qe), ("Re", problem.Re)):
        _check_definite(name, M, f"arrival={mode!r} uses {name}^-1 as a covariance")
    return out


def _clip_eig(P, lo, hi):
    P = 0.5 * (P + P.T)
    w, V = np.linalg.eigh(P)
    return (V * np.clip(w, lo, hi)) @ V.T


def update(problem, P_inv, x_first, prior, y, mask, u_first, u_held=None):
    """One arrival-cost step. Returns ``(P_inv_next, info)``.

    Parameters
    ----------
    problem : Problem
    P_inv : (nx, nx) current arrival weight (of ``x_{k-Ne}``)
    x_first : (nx,) smoothed first node ``x_{k-Ne|k}``
    prior : (nx,) current prior ``xbar_{k-Ne}``
    y, mask : (ny,) the measurement ``y_{k-Ne}`` and its finite mask
    u_first : (nu,) the input applied at ``k-Ne``
    u_held : (nu,), optional
        The input held when ``y_{k-Ne}`` was sampled (``u_{k-Ne-1}``; default zero): the
        output map's ``u`` for a model with feed-through.

    ``info`` holds ``lambda``, ``rho`` and ``P`` (the new covariance).
    """
    mode, opt = problem.arrival, problem.arrival_options
    mdl = problem.model
    nx = mdl.nx
    P = np.linalg.inv(P_inv)
    P = 0.5 * (P + P.T)
    R = np.linalg.inv(problem.Re)
    Q = np.linalg.inv(problem.Qe)
    if problem.G is not None:             # the noise enters through G: covariance G Qe^-1 G'
        Q = problem.G @ Q @ problem.G.T
    u_held = np.zeros(mdl.nu) if u_held is None else np.asarray(u_held, float)
    p0 = mdl.p_zero()
    C = np.asarray(mdl.hpu_x(x_first, u_held, p0)).reshape(mdl.ny, nx)
    A = np.asarray(mdl.F_x(x_first, u_first)).reshape(nx, nx)
    lam, rho = 1.0, np.nan
    m = np.asarray(mask, bool)
    if m.any():
        Cm, Rm = C[m], R[np.ix_(m, m)]
        S = Cm @ P @ Cm.T + Rm
        if mode == "adaptive":
            eps = (np.asarray(y, float) - mdl.output(prior, u_held, p0))[m]
            rho = float(eps @ np.linalg.solve(S, eps)) / int(m.sum())
            dz = opt["dead_zone"]
            if rho > dz:
                lam = max(opt["lambda_min"], dz / rho)
        K = np.linalg.solve(S, Cm @ P).T
        IKC = np.eye(nx) - K @ Cm
        P = IKC @ P @ IKC.T + K @ Rm @ K.T
    P = A @ P @ A.T / lam + Q
    P = _clip_eig(P, opt["p_min"], opt["p_max"])
    P_inv_next = np.linalg.inv(P)
    return 0.5 * (P_inv_next + P_inv_next.T), {"lambda": lam, "rho": rho, "P": P}
