"""A 12-state quadrotor (position, Euler angles, world-frame velocities, body rates; collective
thrust about hover and three torques; measures position and angles), process noise on every
state, bounds on 8 states (roll, pitch, velocities, body rates). A test plant of the structured
path until the examples carry one. ``make(Ne, Nc)`` returns ``(problem, x0, x_prior)``.
"""
import casadi as ca
import numpy as np

import rtmhempc as rm

MASS, G = 0.5, 9.81
J = np.array([5e-3, 5e-3, 9e-3])


def model(Ts=0.05):
    def f(x, u):
        phi, th, psi = x[3], x[4], x[5]
        v, w = x[6:9], x[9:12]
        T = MASS * G + u[0]
        cph, sph, cth, sth = ca.cos(phi), ca.sin(phi), ca.cos(th), ca.sin(th)
        cps, sps = ca.cos(psi), ca.sin(psi)
        # z axis of the body in the world frame (ZYX Euler angles)
        bz = ca.vertcat(cps * sth * cph + sps * sph, sps * sth * cph - cps * sph, cth * cph)
        acc = T / MASS * bz - ca.vertcat(0, 0, G)
        eul = ca.vertcat(w[0] + sph * sth / cth * w[1] + cph * sth / cth * w[2],
                         cph * w[1] - sph * w[2],
                         sph / cth * w[1] + cph / cth * w[2])
        Jw = ca.vertcat(J[0] * w[0], J[1] * w[1], J[2] * w[2])
        wdot = (ca.vertcat(u[1], u[2], u[3]) - ca.cross(w, Jw)) / ca.DM(J)
        return ca.vertcat(v, eul, acc, wdot)

    return rm.Model(f, lambda x: [x[0], x[1], x[2], x[3], x[4], x[5]], nx=12, nu=4, ny=6,
                    Ts=Ts, name="quad12")


def make(Ne=10, Nc=15, **kw):
    inf = np.inf
    lo = [-inf, -inf, -inf, -0.5, -0.5, -inf, -2.0, -2.0, -2.0, -3.0, -3.0, -3.0]
    args = dict(Ne=Ne, Nc=Nc, phi=0.5, P0=1.0, Qe=1e2, Re=1e3,
                Qc=[10, 10, 10, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1], Rc=[0.1, 1.0, 1.0, 1.0],
                S="dare", x_bounds=(lo, [-v for v in lo]),
                u_bounds=([-3.0, -0.1, -0.1, -0.1], [3.0, 0.1, 0.1, 0.1]))
    args.update(kw)
    x0 = np.zeros(12)
    x0[:3] = [1.0, -1.0, 0.5]
    return rm.Problem(model(), **args), x0, np.zeros(12)
