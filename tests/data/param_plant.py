"""A plant with a known parameter (n_p = 1): a damped oscillator whose stiffness is p[0] + 1.

``make()`` returns ``(problem, x0, x_prior)`` as ``--problem FILE:make`` expects (p = 0 unless
given at run time: the stiffness is 1); ``make_theta()`` the same plant with the damping
estimated (n_theta = 1), which the commands that simulate the model refuse.
"""
import numpy as np

import rtmhempc as rm


def model():
    return rm.Model(lambda x, u, p, th: [x[1], -(1.0 + p[0]) * x[0] - 0.5 * x[1] + u[0]],
                    lambda x, u, p, th: x[0], 2, 1, 1, Ts=0.1, n_p=1, name="paramosc")


def make():
    p = rm.Problem(model(), Ne=4, Nc=6, phi=0.7, P0=10.0, Qe=10.0, Re=100.0, Qc=[10.0, 1.0],
                   Rc=0.1, S=[10.0, 1.0], u_bounds=(-2.0, 2.0))
    return p, np.array([0.8, 0.0]), np.zeros(2)


def make_theta():
    m = rm.Model(lambda x, u, p, th: [x[1], -x[0] - th[0] * x[1] + u[0]],
                 lambda x, u, p, th: x[0], 2, 1, 1, Ts=0.1, n_theta=1, name="thetaosc")
    p = rm.Problem(m, Ne=4, Nc=6, phi=0.7, P0=10.0, Qe=10.0, Re=100.0, Qc=[10.0, 1.0],
                   Rc=0.1, S=[10.0, 1.0], u_bounds=(-2.0, 2.0), theta_prior=[0.5], P0_theta=1.0,
                   theta_bounds=(0.0, 2.0))
    return p, np.array([0.8, 0.0]), np.zeros(2)
