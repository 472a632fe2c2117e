"""The paper's two examples, with its weights and bounds.

Sample time (the paper does not state one): ``Ts = 0.1 s`` for both. The van
der Pol oscillator linearised at the origin has a pair of poles at about
2 rad/s (period ~3.1 s), so 0.1 s gives ~30 samples per period; the scalar
cubic system is slow near the origin and 0.1 s keeps one RK4 step accurate
on |x| <= 0.8. Both are continuous models discretised by one RK4 step.
"""
from __future__ import annotations

import numpy as np

from .model import Model
from .problem import Problem

__all__ = ["cubic_model", "cubic_problem", "van_der_pol_model", "van_der_pol_problem",
           "PAPER_PHI", "CUBIC_SETS"]

#: phi used by the paper for Ne = 2, 5, 10, 20 in example 2.
PAPER_PHI = {2: 0.95, 5: 0.95, 10: 0.85, 20: 0.65}

#: Constraint sets of example 1: S01 (|x| <= 0.8, |u| <= 2.5) and S02
#: (|u| <= 0.6, |w_hat| <= 0.4, |v_hat| <= 0.8).
CUBIC_SETS = {
    "S01": dict(x_bounds=(-0.8, 0.8), u_bounds=(-2.5, 2.5)),
    "S02": dict(u_bounds=(-0.6, 0.6), w_bounds=(-0.4, 0.4), v_bounds=(-0.8, 0.8)),
}


def cubic_model(a=1.0, Ts=0.1):
    """Example 1: ``dx/dt = a x^3 + u`` (+ w), ``y = x`` (+ v)."""
    return Model(lambda x, u: a * x ** 3 + u, lambda x: x, 1, 1, 1, Ts=Ts, name="cubic")


def cubic_problem(constraints="S01", Ne=10, Nc=20, phi=0.5, a=1.0, Ts=0.1, **overrides):
    """Example 1's problem: P0 = 1e5, Qe = 15, Re = 1e3, Qc = Rc = 5, S = Qc, phi = 0.5."""
    if constraints not in CUBIC_SETS:
        raise ValueError(f"constraints must be one of {sorted(CUBIC_SETS)}, got {constraints!r}")
    args = dict(P0=1e5, Qe=15.0, Re=1e3, Qc=5.0, Rc=5.0, S=5.0)
    args.update(CUBIC_SETS[constraints])
    args.update(overrides)
    return Problem(cubic_model(a, Ts), Ne, Nc, phi, **args)


def van_der_pol_model(eps=1.0, Ts=0.1):
    """Example 2: ``dx1 = eps (1 - x2^2) x1 - 2 x2 + u``, ``dx2 = 2 x1``, ``y = (x1 + x2) / 2``."""
    if not np.isfinite(eps) or eps < 0:
        raise ValueError(f"eps must be a finite number >= 0, got {eps!r}")

    def f(x, u):
        return [eps * (1 - x[1] ** 2) * x[0] - 2 * x[1] + u[0], 2 * x[0]]

    return Model(f, lambda x: 0.5 * (x[0] + x[1]), 2, 1, 1, Ts=Ts, name="vdp")


def van_der_pol_problem(eps=1.0, Ne=10, Nc=10, phi=None, Ts=0.1, **overrides):
    """Example 2's problem: P0 = 1e5, Qe = 50 I, Re = 150, Qc = 200 I, S = Qc, Rc = 1e-2,
    |x_i| <= 5, |u| <= 5, |du| <= 2; ``phi`` defaults to the paper's value for ``Ne``
    (0.85 when Ne is not one of 2, 5, 10, 20)."""
    if phi is None:
        phi = PAPER_PHI.get(Ne, 0.85)
    args = dict(P0=1e5, Qe=50.0, Re=150.0, Qc=200.0, Rc=1e-2, S=200.0,
                x_bounds=(-5.0, 5.0), u_bounds=(-5.0, 5.0), du_bounds=(-2.0, 2.0))
    args.update(overrides)
    return Problem(van_der_pol_model(eps, Ts), Ne, Nc, phi, **args)
