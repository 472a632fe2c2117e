"""A user's plant that is none of the package's examples: 3 states, 2 inputs, 2 outputs.

A damped pendulum-like axis (angle x0, rate x1) driven by u0, and a first-order thermal state x2
driven by u1 and heated by the axis' motion; y = (angle, temperature). Input bounds only (no state,
rate or output bounds). ``make()`` returns ``(problem, x0, x_prior)`` as ``--problem FILE:make``
expects; ``make_problem()`` returns the Problem alone.
"""
import casadi as ca
import numpy as np

import rtmhempc as rm


def model():
    def f(x, u):
        return [x[1],
                -2.0 * ca.sin(x[0]) - 0.4 * x[1] + u[0],
                -0.5 * x[2] + 0.8 * u[1] + 0.05 * x[1] ** 2]

    return rm.Model(f, lambda x: [x[0], x[2]], nx=3, nu=2, ny=2, Ts=0.1, name="myplant")


def make_problem():
    return rm.Problem(model(), Ne=8, Nc=8, phi=0.7, P0=1e3, Qe=[100.0, 100.0, 100.0],
                      Re=[1e3, 1e3], Qc=[20.0, 1.0, 10.0], Rc=[0.1, 0.1], S="dare",
                      u_bounds=([-1.5, -1.0], [1.5, 1.0]))


def make():
    return make_problem(), np.array([0.6, 0.0, 0.8]), np.zeros(3)
