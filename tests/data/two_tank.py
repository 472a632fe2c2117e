"""A user's two-tank-and-heater plant: 3 states, 2 inputs, 2 outputs, none of the package's examples.

Two coupled tanks (levels x0, x1, outflow through orifices: sqrt terms) fed by pump u0, and the
temperature x2 of the lower tank heated by u1 and cooled by the inflow; y = (x1, x2). State bounds
(levels in [0.05, 2]), input bounds, a rate bound on the pump; the reference is a set point away
from the origin (x_ref, u_ref). ``make()`` returns ``(problem, x0, x_prior)``.
"""
import casadi as ca
import numpy as np

import rtmhempc as rm

X_REF = np.array([(0.4 / 0.5) ** 2 * 0.61 - 0.01, 0.6, 0.5])   # an equilibrium: q1 = q2


def model():
    def f(x, u):
        q1 = 0.5 * ca.sqrt(x[0] + 0.01)
        q2 = 0.4 * ca.sqrt(x[1] + 0.01)
        return [u[0] - q1,
                q1 - q2,
                0.6 * u[1] - 0.3 * x[2] - 0.2 * q1 * x[2]]

    return rm.Model(f, lambda x: [x[1], x[2]], nx=3, nu=2, ny=2, Ts=0.2, name="TwoTank")


def u_ref():
    """The steady input of X_REF (q1 = q2 = u0; 0.6 u1 = 0.3 x2 + 0.2 q1 x2)."""
    q = 0.5 * np.sqrt(X_REF[0] + 0.01)
    return np.array([q, (0.3 * X_REF[2] + 0.2 * q * X_REF[2]) / 0.6])


def _args(**kw):
    args = dict(Ne=8, Nc=10, phi=0.6, P0=10.0, Qe=[50.0, 50.0, 50.0], Re=[400.0, 400.0],
                Qc=[5.0, 10.0, 10.0], Rc=[0.5, 0.5], S="dare",
                x_bounds=([0.05, 0.05, -1.0], [2.0, 2.0, 2.0]),
                u_bounds=([0.0, 0.0], [1.0, 1.5]), du_bounds=([-0.1, -np.inf], [0.1, np.inf]),
                x_ref=X_REF, u_ref=u_ref())
    args.update(kw)
    return args


def make_problem(**kw):
    return rm.Problem(model(), **_args(**kw))


def make():
    return make_problem(), np.array([0.3, 0.3, 0.1]), np.array([0.4, 0.35, 0.1])


def model_p_theta(n_p=1, n_theta=1):
    """The plant with a known inflow disturbance p0 into the upper tank (n_p=1) and the lower
    orifice's coefficient theta0 estimated (n_theta=1; true value 0.4)."""
    def f(x, u, p, theta):
        c2 = theta[0] if n_theta else 0.4
        q_in = u[0] + (p[0] if n_p else 0.0)
        q1 = 0.5 * ca.sqrt(x[0] + 0.01)
        q2 = c2 * ca.sqrt(x[1] + 0.01)
        return [q_in - q1, q1 - q2, 0.6 * u[1] - 0.3 * x[2] - 0.2 * q1 * x[2]]

    return rm.Model(f, lambda x, u, p, theta: [x[1], x[2]], nx=3, nu=2, ny=2, Ts=0.2,
                    n_p=n_p, n_theta=n_theta, name="tank_pt")


def make_p_theta(n_p=1, n_theta=1):
    """``(problem, x0, x_prior)`` of :func:`model_p_theta` (theta_prior 0.3, the truth 0.4)."""
    extra = dict(theta_prior=[0.3], P0_theta=1.0, theta_bounds=(0.1, 1.0)) if n_theta else {}
    p = rm.Problem(model_p_theta(n_p, n_theta), **_args(phi=0.9, **extra))
    return p, np.array([0.3, 0.3, 0.1]), np.array([0.4, 0.35, 0.1])


def make_known_p():
    """The plant with the known inflow p0 (n_p=1, no estimated parameter)."""
    return make_p_theta(1, 0)


def make_theta():
    """The plant with theta0 estimated (n_theta=1)."""
    return make_p_theta(0, 1)


def make_min_flow():
    """Pump and heater with a minimum (U excludes u = 0: a controller needs u_prev inside U)."""
    p, x0, x_prior = make()
    return p.replace(u_bounds=([0.05, 0.1], [1.0, 1.5])), x0, x_prior
