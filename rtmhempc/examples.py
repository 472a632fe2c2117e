"""The paper's two examples, with its weights and bounds, and test plants.

The test plants are not from the paper: a cart-pole (unstable, 4 states) and
the rotating oscillating masses of do-mpc's examples (stiff, 8 states). They
exercise what the paper's scalar and 2-state examples do not: several
outputs, bounds on every state, and a fast actuator lag integrated with
RK4 substeps.

Sample time (the paper does not state one): ``Ts = 0.1 s`` for both. The van
der Pol oscillator linearised at the origin has a pair of poles at about
2 rad/s (period ~3.1 s), so 0.1 s gives ~30 samples per period; the scalar
cubic system is slow near the origin and 0.1 s keeps one RK4 step accurate
on ``|x| <= 0.8``. Both are continuous models discretised by one RK4 step.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .model import Model
from .problem import Problem

__all__ = ["cubic_model", "cubic_problem", "van_der_pol_model", "van_der_pol_problem",
           "PAPER_PHI", "CUBIC_SETS", "cart_pole_model", "cart_pole_problem", "cart_pole_case",
           "rotating_masses_model", "rotating_masses_problem", "rotating_masses_case",
           "CART_POLE_X0", "ROTATING_MASSES_X0", "cstr_model", "cstr_problem", "CSTR_X0", "CSTR_U0",
           "batch_reactor_model", "batch_reactor_problem", "batch_reactor_case",
           "batch_reactor_data", "BATCH_REACTOR_X0", "BATCH_REACTOR_PRIOR",
           "quadrotor_model", "quadrotor_problem", "quadrotor_case", "QUADROTOR_X0"]

#: phi used by the paper for Ne = 2, 5, 10, 20 in example 2.
PAPER_PHI = {2: 0.95, 5: 0.95, 10: 0.85, 20: 0.65}

#: Constraint sets of example 1: S01 (``|x| <= 0.8``, ``|u| <= 2.5``) and S02
#: (``|u| <= 0.6``, ``|w_hat| <= 0.4``, ``|v_hat| <= 0.8``).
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
    ``|x_i| <= 5``, ``|u| <= 5``, ``|du| <= 2``; ``phi`` defaults to the paper's value for ``Ne``
    (0.85 when Ne is not one of 2, 5, 10, 20)."""
    if phi is None:
        phi = PAPER_PHI.get(Ne, 0.85)
    args = dict(P0=1e5, Qe=50.0, Re=150.0, Qc=200.0, Rc=1e-2, S=200.0,
                x_bounds=(-5.0, 5.0), u_bounds=(-5.0, 5.0), du_bounds=(-2.0, 2.0))
    args.update(overrides)
    return Problem(van_der_pol_model(eps, Ts), Ne, Nc, phi, **args)


def cart_pole_model(Ts=0.05, substeps=1, m_cart=1.0, m_pole=0.1, half_length=0.5, g=9.81):
    """A cart with a pole hinged on it (the classic cart-pole, pole angle from upright).

    States ``x = (p, theta, dp, dtheta)``: cart position [m], pole angle from
    the upright [rad], and their rates; input the force on the cart [N];
    outputs ``y = (p, theta)``. The pole is a uniform rod of half length
    ``half_length`` (inertia ``m_pole l^2 / 3`` about its centre), no friction:

        a      = (F + m_p l dtheta^2 sin(theta)) / (m_c + m_p)
        ddtheta = (g sin(theta) - cos(theta) a) / (l (4/3 - m_p cos(theta)^2 / (m_c + m_p)))
        ddp    = a - m_p l ddtheta cos(theta) / (m_c + m_p)

    Linearised at the upright it has a real unstable pole at about
    3.8 rad/s with the default parameters.

    Parameters
    ----------
    Ts : float
        Sample time [s].
    substeps : int
        RK4 substeps per sample.
    m_cart, m_pole, half_length, g : float
        Cart mass [kg], pole mass [kg], pole half length [m], gravity [m/s^2].
    """
    for name, v in (("m_cart", m_cart), ("m_pole", m_pole), ("half_length", half_length), ("g", g)):
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{name} must be a finite positive number, got {v!r}")
    mt = m_cart + m_pole

    def f(x, u):
        th, dth = x[1], x[3]
        s, c = ca.sin(th), ca.cos(th)
        a = (u[0] + m_pole * half_length * dth ** 2 * s) / mt
        ddth = (g * s - c * a) / (half_length * (4.0 / 3.0 - m_pole * c ** 2 / mt))
        ddp = a - m_pole * half_length * ddth * c / mt
        return [x[2], dth, ddp, ddth]

    return Model(f, lambda x: [x[0], x[1]], 4, 1, 2, Ts=Ts, substeps=substeps, name="cart_pole")


#: True initial state of the cart-pole's benchmark loop: a 0.2 rad tilt (the ``|dF|`` bound
#: is active in the first steps).
CART_POLE_X0 = (0.0, 0.2, 0.0, 0.0)


def cart_pole_problem(Ne=10, Nc=15, phi=0.5, Ts=0.05, **overrides):
    """The cart-pole regulated to the upright at the origin.

    Bounds on every state (``|p| <= 1.5 m``, ``|theta| <= 0.6 rad``,
    ``|dp| <= 3 m/s``, ``|dtheta| <= 6 rad/s``), ``|F| <= 10 N``,
    ``|dF| <= 4 N`` per sample. Control weights ``Qc = diag(10, 40, 0.5, 0.5)``,
    ``Rc = 0.05``, ``S = "dare"``. Estimation weights ``Qe = Re = 1e5`` (with
    ``P0 = 1``): in the simultaneous problem the control cost also pulls on the
    estimate, and estimation weights four orders of magnitude above the
    control ones keep that bias far below the measurement noise. The price
    is a badly conditioned condensed Hessian (see docs/conditioning.md).

    Parameters
    ----------
    Ne, Nc : int
        Estimation and control windows.
    phi : float
        Estimation/control trade-off.
    Ts : float
        Sample time [s].
    **overrides
        Any other :class:`Problem` argument, replacing the defaults above.

    Returns
    -------
    Problem
    """
    args = dict(P0=1.0, Qe=1e5, Re=1e5, Qc=np.diag([10.0, 40.0, 0.5, 0.5]), Rc=0.05, S="dare",
                x_bounds=([-1.5, -0.6, -3.0, -6.0], [1.5, 0.6, 3.0, 6.0]),
                u_bounds=(-10.0, 10.0), du_bounds=(-4.0, 4.0))
    args.update(overrides)
    return Problem(cart_pole_model(Ts), Ne, Nc, phi, **args)


def cart_pole_case(**overrides):
    """``(problem, x0, x_prior)`` of the cart-pole's benchmark loop.

    The true state starts at :data:`CART_POLE_X0` (0.2 rad tilt), the
    estimator at rest on the upright; the loop adds output noise of
    ``U(-0.005, 0.005)`` (m, rad) and no process noise. The tuple is what
    ``--problem FILE:FUNC`` accepts on the command line.

    Parameters
    ----------
    **overrides
        Passed to :func:`cart_pole_problem`.

    Returns
    -------
    problem : Problem
    x0 : ndarray (4,)
        True initial state.
    x_prior : ndarray (4,)
        Prior of the estimator.
    """
    return cart_pole_problem(**overrides), np.array(CART_POLE_X0), np.zeros(4)


def rotating_masses_model(Ts=0.1, substeps=10, inertia=2.25e-4, tau=1e-2):
    """Three discs on a shaft between two stepper motors (do-mpc's rotating oscillating masses).

    States ``x = (phi_1, phi_2, phi_3, dphi_1, dphi_2, dphi_3, phi_m1, phi_m2)``:
    disc angles [rad], disc speeds [rad/s], and the two motor angles, which
    follow their set points ``u = (phi_m1_set, phi_m2_set)`` [rad] with a
    first-order lag ``tau``; outputs the disc angles ``y = phi``. Springs
    ``c = (2.697, 2.66, 3.05, 2.86) 1e-3`` N m/rad (motor 1 - disc 1 - disc 2 -
    disc 3 - motor 2), dampers ``d = (6.78, 8.01, 8.82) 1e-5`` N m s/rad, every
    disc of inertia ``Theta = 2.25e-4`` kg m^2:

        Theta ddphi_1 = -c_1 (phi_1 - phi_m1) - c_2 (phi_1 - phi_2) - d_1 dphi_1
        Theta ddphi_2 = -c_2 (phi_2 - phi_1) - c_3 (phi_2 - phi_3) - d_2 dphi_2
        Theta ddphi_3 = -c_3 (phi_3 - phi_2) - c_4 (phi_3 - phi_m2) - d_3 dphi_3
        tau dphi_mi   = phi_mi_set - phi_mi

    Source: the do-mpc repository, ``examples/rotating_oscillating_masses_mhe``
    and the getting-started notebook (``template_model.py``; same equations
    and constants). do-mpc's MHE example also estimates the inertia as a
    parameter; here it is the nominal value, so the model has 8 states. The
    motor lag (10 ms) against the 0.1 s sample makes it stiff: RK4 needs
    ``substeps = 10`` (``h / tau = 1``) to stay stable and accurate.

    Parameters
    ----------
    Ts : float
        Sample time [s].
    substeps : int
        RK4 substeps per sample.
    inertia, tau : float
        Disc inertia [kg m^2] and motor time constant [s].
    """
    if not np.isfinite(inertia) or inertia <= 0:
        raise ValueError(f"inertia must be a finite positive number, got {inertia!r}")
    if not np.isfinite(tau) or tau <= 0:
        raise ValueError(f"tau must be a finite positive number, got {tau!r}")
    c = np.array([2.697, 2.66, 3.05, 2.86]) * 1e-3
    d = np.array([6.78, 8.01, 8.82]) * 1e-5

    def f(x, u):
        p1, p2, p3, m1, m2 = x[0], x[1], x[2], x[6], x[7]
        return [x[3], x[4], x[5],
                (-c[0] * (p1 - m1) - c[1] * (p1 - p2) - d[0] * x[3]) / inertia,
                (-c[1] * (p2 - p1) - c[2] * (p2 - p3) - d[1] * x[4]) / inertia,
                (-c[2] * (p3 - p2) - c[3] * (p3 - m2) - d[2] * x[5]) / inertia,
                (u[0] - m1) / tau, (u[1] - m2) / tau]

    return Model(f, lambda x: [x[0], x[1], x[2]], 8, 2, 3, Ts=Ts, substeps=substeps,
                 name="rotating_masses")


#: do-mpc's initial state of the example: pi (1, 1, -1.5, 1, -1, 1, 0, 0).
ROTATING_MASSES_X0 = tuple(np.pi * np.array([1.0, 1.0, -1.5, 1.0, -1.0, 1.0, 0.0, 0.0]))


def rotating_masses_problem(Ne=10, Nc=20, phi=0.5, Ts=0.1, substeps=10, **overrides):
    """The rotating masses regulated to rest at zero, with do-mpc's bounds.

    do-mpc's example bounds the disc angles and the motor set points,
    ``|phi_i| <= 2 pi`` and ``|u_i| <= 2 pi``; its cost is
    ``phi_1^2 + phi_2^2 + phi_3^2`` per stage and at the end (here
    ``Qc = S = diag(1, 1, 1, 0, ...)``) plus ``1e-2`` on input moves (its
    ``rterm``: ``Rd = 1e-2``, ``Rc = 0``). The estimator measures the disc
    angles: ``Re = 1e4``, ``Qe = 1e4``, ``P0 = 10``.

    Parameters
    ----------
    Ne, Nc : int
        Estimation and control windows.
    phi : float
        Estimation/control trade-off.
    Ts : float
        Sample time [s].
    substeps : int
        RK4 substeps per sample.
    **overrides
        Any other :class:`Problem` argument, replacing the defaults above.

    Returns
    -------
    Problem
    """
    two_pi = 2 * np.pi
    inf = np.inf
    args = dict(P0=10.0, Qe=1e4, Re=1e4, Qc=np.diag([1.0] * 3 + [0.0] * 5), Rc=0.0, Rd=1e-2,
                S=np.diag([1.0] * 3 + [0.0] * 5),
                x_bounds=([-two_pi] * 3 + [-inf] * 5, [two_pi] * 3 + [inf] * 5),
                u_bounds=(-two_pi, two_pi))
    args.update(overrides)
    return Problem(rotating_masses_model(Ts, substeps), Ne, Nc, phi, **args)


def rotating_masses_case(**overrides):
    """``(problem, x0, x_prior)`` of the rotating masses' benchmark loop.

    The true state starts at do-mpc's :data:`ROTATING_MASSES_X0`, the
    estimator at rest at zero; the loop adds output noise of
    ``U(-0.01, 0.01)`` rad and no process noise. Keyword ``overrides`` go to
    :func:`rotating_masses_problem`; the tuple is laid out as
    :func:`cart_pole_case`'s, with 8-vectors.
    """
    return rotating_masses_problem(**overrides), np.array(ROTATING_MASSES_X0), np.zeros(8)


#: CSTR start (scaled: C_a, C_b mol/l, T_R / 100 degC, T_K / 100 degC) and u_{-1} (F / 100 h^-1,
#: Q_dot / 1e4 kJ/h): do-mpc's initial state and input
CSTR_X0 = np.array([0.8, 0.5, 1.3414, 1.30])
CSTR_U0 = np.array([0.3, -0.6])


def cstr_model(Ts=0.005, substeps=2):
    """do-mpc's CSTR (examples/CSTR), scaled: two inputs, four states, three outputs.

    States ``(C_a, C_b, T_R / 100, T_K / 100)`` (mol/l, mol/l, degC / 100), inputs
    ``(F / 100, Q_dot / 1e4)`` (feed rate in h^-1, jacket heat in kJ/h), outputs
    ``(C_b, T_R / 100, T_K / 100)``; the uncertain parameters alpha = beta = 1
    (nominal). ``Ts = 0.005 h`` as do-mpc; two RK4 substeps (the jacket's time
    constant is ~0.012 h). The scaling keeps every variable O(1) for the QP.
    """
    k0_ab, k0_bc, k0_ad = 1.287e12, 1.287e12, 9.043e9
    e_ab, e_bc, e_ad = 9758.3, 9758.3, 8560.0
    h_ab, h_bc, h_ad = 4.2, -11.0, -41.85
    rho, cp, cp_k, a_r, v_r, m_k, t_in, k_w = 0.9342, 3.01, 2.0, 0.215, 10.01, 5.0, 130.0, 4032.0
    c_a0 = (5.7 + 4.5) / 2.0

    def f(x, u):
        ca_, cb, tr, tk = x[0], x[1], 100 * x[2], 100 * x[3]
        F, Q = 100 * u[0], 1e4 * u[1]
        k1 = k0_ab * ca.exp(-e_ab / (tr + 273.15))
        k2 = k0_bc * ca.exp(-e_bc / (tr + 273.15))
        k3 = k0_ad * ca.exp(-e_ad / (tr + 273.15))
        dca = F * (c_a0 - ca_) - k1 * ca_ - k3 * ca_ ** 2
        dcb = -F * cb + k1 * ca_ - k2 * cb
        dtr = ((k1 * ca_ * h_ab + k2 * cb * h_bc + k3 * ca_ ** 2 * h_ad) / (-rho * cp)
               + F * (t_in - tr) + k_w * a_r * (tk - tr) / (rho * cp * v_r))
        dtk = (Q + k_w * a_r * (tr - tk)) / (m_k * cp_k)
        return [dca, dcb, dtr / 100, dtk / 100]

    return Model(f, lambda x: [x[1], x[2], x[3]], 4, 2, 3, Ts=Ts, substeps=substeps, name="cstr")


def cstr_problem(Ne=10, Nc=20, phi=0.5, **overrides):
    """The scaled CSTR regulating ``C_b`` to 0.6 mol/l (do-mpc's set point).

    Only ``C_b`` is weighted: ``x_ref = (NaN, 0.6, NaN, NaN)`` (the other states
    need no reference); ``Qc = S = 100`` on it, ``Rc = 1e-3`` towards
    ``u_ref = (0.3, -0.6)``; do-mpc's state and input boxes; ``Rd`` none
    (pass ``Rd=...`` for the input-rate weight).
    """
    args = dict(P0=1.0, Qe=1e3, Re=1e4, Qc=[0.0, 100.0, 0.0, 0.0], Rc=1e-3, S=[0.0, 100.0, 0.0, 0.0],
                x_bounds=([0.1, 0.1, 0.5, 0.5], [2.0, 2.0, 1.8, 1.8]),
                u_bounds=([0.05, -0.85], [1.0, 0.0]), x_ref=[np.nan, 0.6, np.nan, np.nan],
                u_ref=CSTR_U0)
    args.update(overrides)
    return Problem(cstr_model(), Ne, Nc, phi, **args)


#: the batch reactor's rate constants (Haseltine & Rawlings 2005; Rawlings & Mayne Ex. 4.27)
BATCH_REACTOR_K = (0.5, 0.05, 0.2, 0.01)
#: RT of its pressure sensor, true initial state, the estimator's (poor) prior, noise levels
BATCH_REACTOR_RT = 32.84
BATCH_REACTOR_X0 = (0.5, 0.05, 0.0)
BATCH_REACTOR_PRIOR = (1.0, 0.0, 4.0)
BATCH_REACTOR_SIGMA = dict(w=0.001, v=0.25, p=0.5, analyser=0.01)


def batch_reactor_model(Ts=0.25, substeps=1, analyser=False):
    """The classic MHE test case: a batch reactor ``A <-> B + C``, ``2B <-> C``.

    States ``(cA, cB, cC)``; ``r1 = k1 cA - k2 cB cC``, ``r2 = k3 cB^2 - k4 cC``,
    ``dcA = -r1``, ``dcB = r1 - 2 r2``, ``dcC = r1 + r2``; no input (``nu = 0``); one
    pressure sensor ``y = RT (cA + cB + cC)``, RT = 32.84 (Haseltine & Rawlings 2005;
    Rawlings & Mayne 2009, Example 4.27). ``analyser``: a second output ``cA`` (a composition
    analyser; not in the published case, for the multi-rate and late-measurement examples).
    """
    k1, k2, k3, k4 = BATCH_REACTOR_K

    def f(x, u):
        r1 = k1 * x[0] - k2 * x[1] * x[2]
        r2 = k3 * x[1] ** 2 - k4 * x[2]
        return [-r1, r1 - 2 * r2, r1 + r2]

    def h(x):
        y = [BATCH_REACTOR_RT * (x[0] + x[1] + x[2])]
        return y + [x[0]] if analyser else y

    return Model(f, h, 3, 0, 2 if analyser else 1, Ts=Ts, substeps=substeps, name="batch_reactor")


def batch_reactor_problem(Ne=10, arrival="ekf", constrained=True, analyser=False, **overrides):
    """The estimation problem of the batch reactor (``Nc = 0``): ``P0 = sigma_p^2 I``,
    ``Qe = sigma_w^-2 I``, ``Re = sigma_v^-2`` (sigma 0.5, 0.001, 0.25; the analyser's 0.01);
    ``x >= 0`` when ``constrained``. ``Ne = 0`` with ``arrival="ekf"`` and no bounds is the EKF."""
    s = BATCH_REACTOR_SIGMA
    Re = [s["v"] ** -2, s["analyser"] ** -2] if analyser else s["v"] ** -2
    args = dict(P0=s["p"] ** 2, Qe=s["w"] ** -2, Re=Re, arrival=arrival)
    if constrained:
        args["x_bounds"] = (0.0, None)
    args.update(overrides)
    return Problem(batch_reactor_model(analyser=analyser), Ne, 0, 1.0, **args)


def batch_reactor_case(**overrides):
    """``(problem, x0, x_prior)`` of the batch reactor (see :func:`batch_reactor_problem`)."""
    return (batch_reactor_problem(**overrides), np.array(BATCH_REACTOR_X0),
            np.array(BATCH_REACTOR_PRIOR))


def batch_reactor_data(steps=80, seed=0, analyser=False):
    """A run of the batch reactor: ``(X (steps, 3), Y (steps, ny))`` from ``x0``, with
    ``x_{k+1} = F(x_k) + w_k``, ``y_k = h(x_k) + v_k``, Gaussian ``w`` and ``v`` of the
    case's standard deviations (``numpy.random.default_rng(seed)``); ``analyser``: the second
    output (``cA``) too, drawn after the first run's noise (the pressures are the same)."""
    m = batch_reactor_model()
    rng = np.random.default_rng(seed)
    s = BATCH_REACTOR_SIGMA
    X = np.zeros((steps, 3))
    X[0] = BATCH_REACTOR_X0
    for k in range(1, steps):
        X[k] = np.asarray(m.F(X[k - 1], np.zeros(0)), float).ravel() + s["w"] * rng.standard_normal(3)
    Y = BATCH_REACTOR_RT * X.sum(axis=1, keepdims=True) + s["v"] * rng.standard_normal((steps, 1))
    if analyser:
        Y = np.hstack([Y, X[:, :1] + s["analyser"] * rng.standard_normal((steps, 1))])
    return X, Y


#: quadrotor constants: mass [kg], inertia diagonal [kg m^2], gravity [m/s^2]
QUADROTOR_MASS, QUADROTOR_INERTIA, GRAVITY = 0.5, (4.856e-3, 4.856e-3, 8.801e-3), 9.81
#: the quadrotor's start: 1 m off in x and y, 0.5 m low, yawed 0.3 rad, at rest
QUADROTOR_X0 = (1.0, -1.0, -0.5, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def quadrotor_model(Ts=0.05, substeps=2):
    """A 12-state rigid-body quadrotor: position, Euler angles, velocities, body rates.

    States ``(x, y, z, roll, pitch, yaw, vx, vy, vz, p, q, r)`` (m, rad, m/s in the
    world frame, rad/s in the body frame); inputs ``(T - m g, tau_x, tau_y, tau_z)``
    (thrust above hover in N, body torques in N m), so hover at rest is
    ``x = 0, u = 0``; outputs the position and the Euler angles (ny = 6). Z-Y-X
    Euler angles, ``m = 0.5 kg``, ``J = diag(4.856e-3, 4.856e-3, 8.801e-3)``;
    ``Ts = 0.05 s`` with two RK4 substeps.
    """
    m, (jx, jy, jz), g = QUADROTOR_MASS, QUADROTOR_INERTIA, GRAVITY

    def f(x, u):
        ph, th, ps = x[3], x[4], x[5]
        p, q, r = x[9], x[10], x[11]
        cph, sph, cth, sth, cps, sps = ca.cos(ph), ca.sin(ph), ca.cos(th), ca.sin(th), \
            ca.cos(ps), ca.sin(ps)
        a = (m * g + u[0]) / m                  # specific thrust along the body z axis
        return [x[6], x[7], x[8],
                p + (sph * q + cph * r) * sth / cth, cph * q - sph * r, (sph * q + cph * r) / cth,
                a * (cph * sth * cps + sph * sps), a * (cph * sth * sps - sph * cps),
                a * cph * cth - g,
                (u[1] + (jy - jz) * q * r) / jx, (u[2] + (jz - jx) * p * r) / jy,
                (u[3] + (jx - jy) * p * q) / jz]

    return Model(f, lambda x: [x[0], x[1], x[2], x[3], x[4], x[5]], 12, 4, 6, Ts=Ts,
                 substeps=substeps, name="quadrotor")


def quadrotor_problem(Ne=10, Nc=15, phi=0.5, Ts=0.05, noise="all", u_blocks=None, **overrides):
    """The quadrotor brought to hover at the origin, with bounds on 8 states and the inputs.

    Costs ``Qc = diag(10 I3, 2 I3, I3, 0.1 I3)`` (position, angles, velocities,
    rates), ``Rc = diag(0.1, 100, 100, 100)``, ``S = "dare"``; estimation
    ``P0 = 1``, ``Re = 1e4`` (position and angles measured), ``Qe = 1e3``.
    Bounds: roll and pitch within 0.5 rad, speeds within 3 m/s, rates within
    3 rad/s; thrust within 4 N of hover, torques within (0.1, 0.1, 0.05) N m.

    Parameters
    ----------
    Ne, Nc : int
        Estimation and control windows, in samples of ``Ts``.
    phi : float
        Estimation/control trade-off (``Problem``'s ``phi``).
    Ts : float
        Sample time [s] (two RK4 substeps each).
    noise : {"all", "velocities"}
        Where the estimated process noise enters: every state (``G`` = I,
        nw = 12) or the 6 velocity and rate states (``G = [0; I6]``, nw = 6).
    u_blocks : sequence of int, optional
        Input blocking (``Problem(u_blocks=...)``), e.g. ``[1, 1, 2, 3, 4, 4]``.
    **overrides
        Any other :class:`Problem` argument, replacing the defaults above.

    Returns
    -------
    Problem
    """
    if noise not in ("all", "velocities"):
        raise ValueError(f"noise must be 'all' or 'velocities', got {noise!r}")
    inf = np.inf
    G = None if noise == "all" else np.vstack([np.zeros((6, 6)), np.eye(6)])
    args = dict(P0=1.0, Qe=1e3, Re=1e4, Qc=np.diag([10.0] * 3 + [2.0] * 3 + [1.0] * 3 + [0.1] * 3),
                Rc=np.diag([0.1, 100.0, 100.0, 100.0]), S="dare",
                x_bounds=([-inf] * 3 + [-0.5, -0.5, -inf] + [-3.0] * 6,
                          [inf] * 3 + [0.5, 0.5, inf] + [3.0] * 6),
                u_bounds=([-4.0, -0.1, -0.1, -0.05], [4.0, 0.1, 0.1, 0.05]), G=G, u_blocks=u_blocks)
    args.update(overrides)
    return Problem(quadrotor_model(Ts), Ne, Nc, phi, **args)


def quadrotor_case(**overrides):
    """``(problem, x0, x_prior)`` of the quadrotor's benchmark loop.

    The true state starts at :data:`QUADROTOR_X0`, the estimator at hover at
    the origin; keyword ``overrides`` go to :func:`quadrotor_problem` (e.g.
    ``noise="velocities", u_blocks=[1, 1, 2, 3, 4, 4]``).
    """
    return quadrotor_problem(**overrides), np.array(QUADROTOR_X0), np.zeros(12)
