"""Huber measurement cost in the estimation window: ``Problem(v_huber=delta)``.

A least-squares output residual gives one gross outlier an unbounded pull on
the estimate. With ``v_huber`` the residual ``v_j = y_j - h(x_j)`` of every
output node is split into an inlier part ``s_j`` and an outlier part ``t_j``,
``v_j = s_j + t_j``, and Psi_E's output term becomes
``||s_j||^2_Re + sum_i c_i abs(t_ji)`` with ``c_i = 2 Re_ii delta_i``.
Minimised over ``t`` this is, for a diagonal ``Re``, ``sum_i Re_ii
huber_delta_i(v_ji)`` with ``huber_d(v) = v^2`` for ``|v| <= d`` and ``2 d |v|
- d^2`` beyond: quadratic near zero, linear (a bounded pull, ``2 Re_ii
delta_i`` per unit) beyond ``delta`` in the units of y. A non-diagonal ``Re``
gets the same split (the infimal convolution of the quadratic and the
weighted L1 norm). The QP stays convex: ``t`` are extra columns of ``z``
(``z_h = [z; t]``) that enter Psi_E's residual rows like the V slacks of the
softened QP (:mod:`rtmhempc.soft`), with their L1 rate ``phi c_i``:

* :class:`DAQPHuberCondenser` (``solver="daqp"``): one column per output and
  node, the rate a DAQP soft constraint ``0 <= t <= 0`` (DAQP's own soft
  constraints, as the softened QP's slack variables; it adds the small
  quadratic ``qp.DAQP_REGULARISATION`` weight to the violation);
* :class:`HuberCondenser` (OSQP, qpsolvers): the pair ``t = t+ - t-``,
  ``t+, t- >= 0``, with the rate as a linear cost; exact.

Each part's rate carries its Schweppe factor ``sqrt(1 - h_q)`` (:func:`leverage_scale`;
``h_q`` the part's leverage in the least-squares QP of the step, held over its SQP
iterations): a residual that the fit absorbs (the newest sample of a window, every sample while
a window with a weak prior fills) has the standard deviation ``sigma sqrt(1 - h_q)``, so its
threshold is ``delta sqrt(1 - h_q)``, the same number of sigma (a bounded-influence, GM,
estimator). Without it the convex optimum of a filling window keeps a gross outlier of its
first sample (leverage 1 - 1e-5 on the cart-pole, P0 = 1 against Re = 1e5) and labels the
good samples that follow as outliers.

The row and column layout is fixed (``(Ne + 1) ny`` outlier parts, the
nodes not yet in the window and the missing measurements with no coupling,
so their part stays 0), the state box, V box (on the whole residual ``v``, as
without Huber) and every other row are the hard QP's. The unconstrained
shortcut still applies: when the least-squares QP's unconstrained minimiser is
feasible and every residual's pull is within its rate (``|dPsi/dt| <= phi
c_i`` at ``t = 0``, i.e. ``|v_i| <= delta_i`` for a diagonal ``Re``), it is
the Huber QP's solution with ``t = 0`` (:meth:`HuberCondenser.unconstrained`).

The softened QP of a step whose Huber QP is infeasible softens it like any
hard QP (:func:`rtmhempc.soft.soft_condenser` of the Huber condenser).
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from .condense import INF, CondensedQP, FixedPattern
from .condenser_protocol import CondenserBase, from_base
from .soft import with_slacks

__all__ = ["HuberCondenser", "DAQPHuberCondenser", "HuberQP", "huber_condenser", "huber",
           "huber_rates", "huber_split", "leverage_scale", "window_scales", "residual_map",
           "HUBER_RIDGE", "LEVERAGE_FLOOR"]


def huber(v, delta):
    """``huber_delta(v)``: ``v^2`` for ``|v| <= delta``, ``2 delta |v| - delta^2`` beyond."""
    a = np.abs(v)
    return np.where(a <= delta, a * a, 2 * delta * a - delta * delta)


def huber_rates(problem):
    """``c = 2 diag(Re) delta`` (ny,): the L1 rate of an outlier part in Psi_E's units."""
    return 2.0 * np.diag(problem.Re) * problem.v_huber


def huber_split(v, Re, c, iterations=500):
    """The outlier part ``t`` minimising ``(v - t)' Re (v - t) + c'|t|`` of one residual ``v``.

    For a diagonal ``Re`` the soft threshold ``sign(v) max(|v| - c / (2 Re_ii), 0)`` (with
    ``c = 2 Re_ii delta``: ``max(|v| - delta, 0)``); else proximal-gradient iterations.
    """
    v = np.asarray(v, float)
    if np.count_nonzero(Re - np.diag(np.diag(Re))) == 0:
        return np.sign(v) * np.maximum(np.abs(v) - c / (2 * np.diag(Re)), 0.0)
    L = 2 * float(np.linalg.eigvalsh(Re).max())
    t = np.zeros_like(v)
    for _ in range(iterations):
        q = t - 2 * Re @ (t - v) / L
        t = np.sign(q) * np.maximum(np.abs(q) - c / L, 0.0)
    return t


def residual_map(base, JE, ne, Y, Y_mask):
    """``E`` (rows of ``JE`` x (Ne + 1) ny): outlier part ``(j, i)`` enters the residual rows
    of node j as column i of LRe; zero for nodes past ``ne`` and missing measurements.
    ``base`` is the plain condenser (its arrival and process-noise rows come first)."""
    nx, ny = base.nx, base.ny
    E = np.zeros((JE.shape[0], (base.Ne + 1) * ny))
    on = np.isfinite(np.asarray(Y, float).reshape(ne + 1, ny))
    if Y_mask is not None:
        on &= np.asarray(Y_mask, bool).reshape(ne + 1, ny)
    r0 = nx + ne * base.nw
    for j in range(ne + 1):
        for i in np.flatnonzero(on[j]):
            E[r0 + j * ny:r0 + (j + 1) * ny, j * ny + i] = base.LRe[:, i]
    return E


def window_scales(base, phi, qp, ne, Y, Y_mask=None):
    """``(scale, E, Jz)`` of a least-squares window QP ``qp`` (built by ``base``): the
    Schweppe factors (:func:`leverage_scale`), the outlier parts' residual map
    (:func:`residual_map`) and Psi_E's residual Jacobian padded to every variable of z."""
    E = residual_map(base, qp.JE, ne, Y, Y_mask)
    n = len(qp.g)
    Jz = qp.JE if qp.JE.shape[1] == n else \
        np.hstack([qp.JE, np.zeros((qp.JE.shape[0], n - qp.JE.shape[1]))])
    return leverage_scale(qp.H, Jz.T @ E, np.einsum("iq,iq->q", E, E), phi), E, Jz


def leverage_scale(H, V, norm2, phi):
    """``sqrt(1 - h_q)`` per outlier part: the Schweppe factor of its L1 rate.

    ``h_q = 2 phi V_q' H^-1 V_q / |E_q|^2`` is the leverage of part ``q`` (``E_q`` its column
    in Psi_E's residual, ``V_q = JE' E_q``, ``norm2 = |E_q|^2``) in the least-squares QP of
    Hessian ``H``: the share of that residual the fit absorbs. Clipped to ``[LEVERAGE_FLOOR,
    1]``; 1 for every part when ``H`` has no Cholesky factor (the QP fails anyway). A fitted residual has the standard deviation ``sigma sqrt(1 -
    h_q)``, so the threshold ``delta sqrt(1 - h_q)`` on it is the same number of sigma as
    ``delta`` on the raw one (for a lone sample against the prior, an innovation test).
    """
    try:
        c = cho_factor(H, lower=False, check_finite=True)
    except (np.linalg.LinAlgError, ValueError):
        return np.ones(V.shape[1])
    h = 2 * phi * np.einsum("iq,iq->q", V, cho_solve(c, V)) / np.where(norm2 > 0, norm2, 1.0)
    return np.sqrt(np.clip(1.0 - h, LEVERAGE_FLOOR, 1.0))


#: the smallest ``1 - h`` of :func:`leverage_scale` (keeps every rate positive)
LEVERAGE_FLOOR = 1e-12


class HuberQP(CondensedQP):
    """A condensed QP in ``[z_hard; t]`` whose ``costs`` include the outlier parts.

    Besides the fields of :class:`CondensedQP` it carries ``hub_hard`` (the least-squares QP),
    ``hub_B``, ``hub_gt`` (the outlier parts' gradient at ``t = 0`` is ``hub_B z + hub_gt``),
    ``hub_JE``, ``hub_E`` (Psi_E's residual ``hub_JE z + hub_E t - rE``), ``hub_rate`` (Psi_E's
    L1 rates) and, after :meth:`HuberCondenser.primal`, ``hub_t``.
    """

    hub_t = None             # the outlier parts of the last solve (HuberCondenser.primal)
    hub_dual_guess = None    # the outlier rows' dual guess (HuberCondenser.unconstrained)

    def costs(self, z):
        """``(Psi_E, Psi_C)`` at ``z`` (the hard QP's variables) and the solve's ``t``."""
        t = np.zeros(self.hub_E.shape[1]) if self.hub_t is None else self.hub_t
        eE = self.hub_JE @ z + self.hub_E @ t - self.rE
        eC = self.JC @ z - self.rC
        return float(eE @ eE + self.hub_rate @ np.abs(t)), float(eC @ eC)

    def scaled(self, d):
        """The same QP in ``z / d`` (see :meth:`CondensedQP.scaled`), Huber data included."""
        n = len(self.g)
        d = np.concatenate([d, np.ones(n - len(d))])
        nh = len(self.hub_hard.g)
        s = _as_huber(super().scaled(d), self.hub_hard.scaled(d[:nh]), self.hub_B * d[None, :nh],
                      self.hub_gt, self.hub_JE * d[None, :self.hub_JE.shape[1]], self.hub_E,
                      self.hub_rate)
        s.hub_scale, s.hub_qrate = self.hub_scale, self.hub_qrate
        return s


def _as_huber(qp, hard, B, gt, JE, E, rate):
    out = HuberQP(**{f: vars(qp)[f] for f in qp.__dataclass_fields__})
    out.zbar = hard.zbar                     # the nominal of the hard QP's variables
    out.hub_hard, out.hub_B, out.hub_gt = hard, B, gt
    out.hub_JE, out.hub_E, out.hub_rate = JE, E, rate
    return out


@from_base("nx", "nu", "ny", "Ne", "Nc", "phi", "pin", "iw0", "iu0", "box_lo", "box_hi")
class HuberCondenser(CondenserBase, FixedPattern):
    """The Huber QP of a condenser with the outlier parts as pairs ``t+, t- >= 0``.

    Parameters
    ----------
    cond : Condenser
        The least-squares condenser (role "simultaneous" or "estimation").
    """

    #: outlier-part columns per output and node (2: the pair t+, t-)
    columns_per_part = 2
    #: OSQP settings of this QP family (qp.OSQPBackend): ADMM converges slowly on the pairs
    #: (cart-pole, an outlier in the window: 8 000-16 000 iterations to eps 1e-6; DAQP takes
    #: 5-40 working-set changes), so the cap of the least-squares QP (4 000) would stop it short
    osqp_defaults = {"max_iter": 40000}

    def __init__(self, cond):
        self.cond = cond
        self.base = cond.base
        self.problem, self.role = cond.problem, cond.role
        self.nzb, self.mb = cond.nz, cond.m_rows
        self.nt = (self.Ne + 1) * self.ny
        self.ncol = self.columns_per_part * self.nt
        self.nz, self.m_rows = self.nzb + self.ncol, self.mb + self.ncol
        self.cost_rate = np.tile(huber_rates(self.problem), self.Ne + 1)   # Psi_E's units
        self.rate = self.phi * self.cost_rate                               # the QP's
        self.scale = np.ones(self.nt)          # leverage_scale of the last QP built
        S = np.zeros((self.m_rows, self.nz), bool)
        S[cond.A_rows, cond.A_cols] = True
        S[self.mb + np.arange(self.ncol), self.nzb + np.arange(self.ncol)] = True
        self._set_pattern(S)                                                 # H: dense triu

    @property
    def step_faults(self):
        return self.cond.step_faults

    def hard_size(self, qp):
        """``(nzb, mb)``: the base QP's variables and rows come first."""
        return self.nzb, self.mb

    def reset_state(self):
        """Forget the wrapped condenser's state (a restarted run is a fresh one)."""
        self.cond.reset_state()

    # -- per step --------------------------------------------------------------
    def _parts(self, E):
        """The slack columns of the outlier parts: ``(E_cols, lo, up, linear)``."""
        return (np.hstack([E, -E]), np.zeros(self.ncol), np.full(self.ncol, INF),
                np.tile(self.rate * self.scale, 2))

    def build(self, ne, x0bar, wbar, ubar, Y, U_applied, prior, P_inv, u_prev, x_pin=None,
              Y_mask=None, hub_scale=None, **kwargs):
        """The wrapped condenser's QP with the outlier parts appended (a :class:`HuberQP`);
        arguments as ``Condenser.build``. ``hub_scale``: the parts' Schweppe factors to use
        (a later SQP iteration holds those of the step's first QP); None: this QP's own."""
        qp = self.cond.build(ne, x0bar, wbar, ubar, Y, U_applied, prior, P_inv, u_prev, x_pin,
                             Y_mask, **kwargs)
        scale, E, Jz = window_scales(self.base, self.phi, qp, ne, Y, Y_mask)
        self.scale = scale if hub_scale is None else np.asarray(hub_scale, float)
        Ec, lo, up, lin = self._parts(E)
        hq = with_slacks(qp, self.ncol, lo, up, self.phi, (Jz, Ec), linear=lin, residual=True)
        nh = self.nzb
        B = hq.H[nh:nh + self.nt, :nh]
        gt = hq.g[nh:nh + self.nt] - (0.0 if lin is None else lin[:self.nt])
        out = _as_huber(hq, qp, B, gt, qp.JE, E, self.cost_rate * self.scale)
        out.hub_scale = self.scale.copy()
        out.hub_qrate = self.rate * self.scale
        return out

    def unconstrained(self, qp, minimiser):
        """The unconstrained shortcut of the Huber QP, or None.

        ``minimiser`` (``qp.unconstrained_minimiser``) on the least-squares QP; its ``z`` with
        ``t = 0`` solves the Huber QP when every outlier part's gradient at ``t = 0`` lies
        within its rate (the optimality condition of the L1 term).
        """
        hard = qp.hub_hard
        z = minimiser(hard, feasible=False)
        if z is None:
            return None
        grad = qp.hub_B @ z + qp.hub_gt
        if not (np.abs(grad) <= qp.hub_qrate).all():
            return None                          # an outlier: the solver decides
        Az = hard.A @ z
        if not ((Az >= hard.l).all() and (Az <= hard.u).all()):
            # no outlier at the unconstrained minimiser, a hard row is active: its duals of the
            # outlier rows (every part an inlier, the residuals' signs) start the solver
            qp.hub_dual_guess = -grad
            return None
        return np.concatenate([z, np.zeros(self.ncol)])

    def dual_guess(self, qp):
        """The outlier rows' duals at the least-squares QP's unconstrained minimiser when every
        part is an inlier there but a hard row is violated (:meth:`unconstrained`), else None."""
        return qp.hub_dual_guess

    def outlier_parts(self, x):
        """``t`` (nt,) of a Huber QP's solution ``x``."""
        nh, nt = self.nzb, self.nt
        return np.asarray(x[nh:nh + nt] - x[nh + nt:nh + 2 * nt])

    def primal(self, x, qp):
        """The wrapped condenser's ``z`` of a solution (``qp.hub_t`` is set to its ``t``)."""
        qp.hub_t = self.outlier_parts(x)
        return self.cond.primal(np.asarray(x[:self.nzb]), qp.hub_hard)

    def warm_primal(self, qp):
        return np.concatenate([self.cond.warm_primal(qp.hub_hard), np.zeros(self.ncol)])

    def bound_rows(self, n, m):
        """The wrapped QP's simple-bound rows and the rows of the outlier columns."""
        r, c = self.cond.bound_rows(self.nzb, self.mb)
        return (np.concatenate([r, self.mb + np.arange(self.ncol)]),
                np.concatenate([c, self.nzb + np.arange(self.ncol)]))

    def slack_columns(self, n):
        """Columns of the outlier parts (DAQP gives the ones without a cost a small weight)."""
        return self.nzb + np.arange(self.ncol)

    def dual_shift(self, ne_prev, ne):
        """The wrapped QP's dual map and, per outlier row, the row of the same sample and
        output at the previous step (-1: none)."""
        idx = self.cond.dual_shift(ne_prev, ne)
        ny = self.ny
        part = np.full(self.nt, -1, int)
        for j in range(ne + 1):
            jp = j - ne + 1 + ne_prev
            if 0 <= jp <= ne_prev:
                part[j * ny:(j + 1) * ny] = self.mb + jp * ny + np.arange(ny)
        parts = [part] + [np.where(part >= 0, part + q * self.nt, -1)
                          for q in range(1, self.columns_per_part)]
        return np.concatenate([idx] + parts)


#: ridge of the DAQP form's outlier parts, relative to their own weight: ``+ HUBER_RIDGE *
#: 2 phi Re_ii t^2``. With a weak arrival weight, moving the window's first state and
#: absorbing the change in every part costs almost nothing quadratically (the L1 rate holds
#: it), so the Hessian is near singular: van der Pol's MHE (P0 = 1e5) has cond(D H D) 1.2e9,
#: which a float Cholesky fails on; with the ridge 1.6e5. Beyond delta the pull then grows by
#: HUBER_RIDGE abs(t) / delta of the rate (0.5 % for an outlier of 50 delta).
HUBER_RIDGE = 1e-4


class DAQPHuberCondenser(HuberCondenser):
    """The Huber QP in DAQP's form: one column ``t`` per output and node, ``0 <= t <= 0`` a
    DAQP soft constraint with the L1 rate (``soft_rows``), and the ridge ``HUBER_RIDGE`` on
    the parts' own weight (keeps the Hessian well conditioned for a float Cholesky)."""

    columns_per_part = 1

    def build(self, *args, **kwargs):
        qp = super().build(*args, **kwargs)
        t = np.arange(self.nzb, self.nzb + self.nt)
        qp.H[t, t] *= 1.0 + HUBER_RIDGE
        return qp

    def _parts(self, E):
        z = np.zeros(self.nt)
        return E, z, z, None

    def outlier_parts(self, x):
        return np.asarray(x[self.nzb:self.nzb + self.nt])

    def soft_rows(self, n, m):
        """``(rows, rates)``: the outlier rows are DAQP soft constraints with their L1 rates."""
        return self.mb + np.arange(self.nt), self.rate * self.scale

    def soft_fixed_start(self, n, m):
        """Rows that DAQP starts active with the slack fixed (``t = 0``: an inlier) unless the
        warm dual reached the rate (an outlier): every outlier row."""
        return self.mb + np.arange(self.nt)


def huber_condenser(cond, solver):
    """``cond`` with the Huber cost when its problem has ``v_huber`` and the role measures
    (phi > 0): :class:`DAQPHuberCondenser` for ``"daqp"``, else :class:`HuberCondenser`."""
    if cond.problem.v_huber is None or cond.role == "control" or \
            cond.phi <= 0:
        return cond
    return DAQPHuberCondenser(cond) if solver == "daqp" else HuberCondenser(cond)
