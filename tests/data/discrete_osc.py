"""A user's discrete-time plant (continuous=False): 2 states, 1 input, one output measuring a mix
of both states. A lightly damped oscillator written directly as its map x+ = F(x, u) with a mild
nonlinearity (a saturating spring); y = x0 + 0.5 x1. Input bounds only. ``make()`` returns
``(problem, x0, x_prior)``.
"""
import casadi as ca
import numpy as np

import rtmhempc as rm


def model(name="dosc"):
    def F(x, u):
        return [x[0] + 0.1 * x[1],
                x[1] - 0.1 * ca.tanh(x[0]) - 0.02 * x[1] + 0.1 * u[0]]

    return rm.Model(F, lambda x: x[0] + 0.5 * x[1], nx=2, nu=1, ny=1, Ts=0.1, continuous=False,
                    name=name)


def make_problem(name="dosc", **kw):
    args = dict(Ne=10, Nc=12, phi=0.5, P0=100.0, Qe=[200.0, 200.0], Re=500.0, Qc=[10.0, 1.0],
                Rc=0.5, S="dare", u_bounds=(-1.0, 1.0))
    args.update(kw)
    return rm.Problem(model(name), **args)


def make():
    return make_problem(), np.array([1.0, -0.5]), np.zeros(2)


def make_feedthrough(**kw):
    """The same map with an output that sees the held input: y = x0 + 0.5 x1 + 0.2 u."""
    base = model()
    m = rm.Model(lambda x, u: base.F(x, u), lambda x, u: x[0] + 0.5 * x[1] + 0.2 * u[0],
                 nx=2, nu=1, ny=1, Ts=0.1, continuous=False, name="doscft")
    args = dict(Ne=10, Nc=12, phi=0.5, P0=100.0, Qe=[200.0, 200.0], Re=500.0, Qc=[10.0, 1.0],
                Rc=0.5, S="dare", u_bounds=(-1.0, 1.0))
    args.update(kw)
    return rm.Problem(m, **args), np.array([1.0, -0.5]), np.zeros(2)
