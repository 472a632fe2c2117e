"""A user's 5-state, 1-input plant with a stiff mode: a fast actuator (time constant 5 ms) driving
a chain of three slow lags and a mildly nonlinear integrator, sampled at Ts = 0.1 s. RK4 with one
step is unstable on the fast mode (Ts/tau = 20); ``substeps=25`` makes the discretisation stable.
y = (x3, x4): 2 outputs. Input and state bounds. ``make()`` returns ``(problem, x0, x_prior)``.
"""
import casadi as ca
import numpy as np

import rtmhempc as rm

TAU = 0.005


def model(substeps=25):
    def f(x, u):
        return [(u[0] - x[0]) / TAU,
                -x[1] + x[0],
                -0.8 * x[2] + x[1],
                -0.5 * x[3] + x[2] - 0.1 * x[3] ** 3,
                x[3] - 0.05 * ca.sin(x[4])]

    return rm.Model(f, lambda x: [x[3], x[4]], nx=5, nu=1, ny=2, Ts=0.1, substeps=substeps,
                    name="stiffchain")


def make_problem(substeps=25, **kw):
    args = dict(Ne=6, Nc=15, phi=0.8, P0=10.0, Qe=1e4, Re=[1e3, 1e3],
                Qc=[0.0, 0.1, 0.1, 1.0, 5.0], Rc=0.1, S="dare",
                x_bounds=([-np.inf, -np.inf, -np.inf, -3.0, -np.inf], [np.inf, np.inf, np.inf, 3.0, np.inf]),
                u_bounds=(-2.0, 2.0))
    args.update(kw)
    return rm.Problem(model(substeps), **args)


def make():
    return make_problem(), np.array([0.0, 0.0, 0.0, 0.5, 1.0]), np.zeros(5)
