"""The full nonlinear problem (docs/formulation.md) with CasADi + IPOPT.

The reference for the LTV-QP and what a user would otherwise pick. One NLP
is built per backward-window length (``min(k, Ne)`` grows only during the
first Ne samples), all of them at construction; every step only sets the
parameters (data) and warm-starts from the shifted previous solution.
States are decision variables (multiple shooting), which IPOPT prefers.
"""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

from .controllers import _Base, _arguments, transactional
from .estimator import held_input

__all__ = ["NLPController", "NLPEstimator", "NLPMPCController", "IPOPT_DEFAULTS", "make_controller", "METHODS"]

IPOPT_DEFAULTS = {"print_level": 0, "sb": "yes", "tol": 1e-10, "acceptable_tol": 1e-8,
                  "max_iter": 500}


class _HuberSplit:
    """The outlier parts ``t = t+ - t-`` (``t+, t- >= 0``, ``ny x (ne + 1)`` each) of
    ``Problem(v_huber=...)``: Psi_E's output term is ``||v - t||^2_Re + sum_j (c s_j)'(t+ +
    t-)_j`` with ``c = 2 diag(Re) delta`` and ``s_j`` the parts' Schweppe factors, a parameter
    ``scale`` (:mod:`rtmhempc.huber`), the same split as the QP; none without ``v_huber`` or
    without an estimation cost (``phi = 0``, the MPC's NLP)."""

    def __init__(self, problem, ne, phi):
        ny = problem.model.ny
        self.n = 0 if problem.v_huber is None or phi <= 0 else 2 * ny * (ne + 1)
        if self.n:
            from .huber import huber_rates
            self.rate = huber_rates(problem)
            self.tp = ca.SX.sym("tp", ny, ne + 1)
            self.tm = ca.SX.sym("tm", ny, ne + 1)
            self.vars = ca.vertcat(ca.vec(self.tp), ca.vec(self.tm))
            self.scale = ca.SX.sym("hub_scale", ny, ne + 1)
        self.ny = ny

    @property
    def parameters(self):
        """The symbols appended to the NLP's parameters (the Schweppe factors, node-major)."""
        return ca.vec(self.scale) if self.n else ca.SX(0, 1)

    def rates(self, par):
        """``(ny, ne + 1)``: the L1 rate of every part given the NLP's parameter vector."""
        m = self.scale.numel()
        s = np.asarray(par, float)[len(par) - m:].reshape(-1, self.ny).T
        return self.rate[:, None] * s

    def t(self, j):
        return self.tp[:, j] - self.tm[:, j] if self.n else ca.SX.zeros(self.ny)

    def cost(self, absolute=False):
        """``sum c'(t+ + t-)`` (the smooth objective's) or ``sum c'|t+ - t-|`` (the cost)."""
        if not self.n:
            return 0
        t = ca.fabs(self.tp - self.tm) if absolute else self.tp + self.tm
        return ca.sum2(ca.mtimes(ca.DM(self.rate).T, self.scale * t))


class _WindowNLP:
    """The NLP for one backward-window length ``ne``."""

    def __init__(self, problem, ne, ipopt_options, estimation=False):
        """``estimation``: False the problem's NLP, True Psi_E alone (Nc = 0), None Psi_C alone
        (phi = 0; with ne = 0 the MPC's)."""
        p, mdl = problem, problem.model
        nx, nu, ny = mdl.nx, mdl.nu, mdl.ny
        Nc = 0 if estimation else p.Nc          # estimation: Psi_E alone, no control window
        nw = p.nw
        self.ne, self.nx, self.nu, self.nw, N = ne, nx, nu, nw, ne + Nc
        self.phi = 1.0 if estimation else (0.0 if estimation is None else p.phi)
        self.Re = p.Re
        X = ca.SX.sym("X", nx, N + 1)
        W = ca.SX.sym("W", nw, ne)
        Gw = W if p.G is None else ca.mtimes(ca.DM(p.G), W)   # x+ = F(x, u) + G w
        U = ca.SX.sym("U", nu, Nc)
        prior = ca.SX.sym("prior", nx)
        Pinv = ca.SX.sym("Pinv", nx, nx)
        Y = ca.SX.sym("Y", ny, ne + 1)
        mask = ca.SX.sym("mask", ny, ne + 1)
        Ua = ca.SX.sym("Ua", nu, ne)
        up = ca.SX.sym("up", nu)
        Xr = ca.SX.sym("Xr", nx, Nc + 1)      # state reference (NaN entries passed as 0 ...)
        Xw = ca.SX.sym("Xw", nx, Nc + 1)      # ... with weight mask 0)
        Ur = ca.SX.sym("Ur", nu, Nc)
        Ps = ca.SX.sym("Ps", mdl.n_p, N)       # known parameters of the stages ...
        Po = ca.SX.sym("Po", mdl.n_p, ne + 1)  # ... and of the output nodes
        Uo = ca.SX.sym("Uo", nu, ne + 1)       # inputs held at the output nodes (feed-through)
        e0 = X[:, 0] - prior
        psiE = ca.dot(e0, ca.mtimes(Pinv, e0))
        g, lbg, ubg = [], [], []
        for j in range(ne):
            psiE += ca.dot(W[:, j], ca.mtimes(p.Qe, W[:, j]))
            g.append(X[:, j + 1] - mdl.Fp(X[:, j], Ua[:, j], Ps[:, j]) - Gw[:, j])
        V = []
        T = _HuberSplit(p, ne, self.phi)          # v_huber: v = s + t+ - t- (none: t = 0)
        for j in range(ne + 1):
            r = mask[:, j] * (Y[:, j] - mdl.hpu(X[:, j], Uo[:, j], Po[:, j]))
            s = r - T.t(j)
            psiE += ca.dot(s, ca.mtimes(p.Re, s))
            V.append(r)
        psiC = 0
        for i in range(Nc):
            ex, eu = Xw[:, i] * (X[:, ne + i] - Xr[:, i]), U[:, i] - Ur[:, i]
            psiC += ca.dot(ex, ca.mtimes(p.Qc, ex)) + ca.dot(eu, ca.mtimes(p.Rc, eu))
            g.append(X[:, ne + i + 1] - mdl.Fp(X[:, ne + i], U[:, i], Ps[:, ne + i]))
        eN = Xw[:, Nc] * (X[:, N] - Xr[:, Nc])
        psiC += ca.dot(eN, ca.mtimes(p.S, eN))
        rate = 0
        if p.Rd is not None:                      # input-rate weight, u_{-1} = last applied input
            for i in range(Nc):
                d = U[:, i] - (U[:, i - 1] if i else up)
                rate += ca.dot(d, ca.mtimes(p.Rd, d))
        psiC += rate
        n_dyn = N * nx
        lbg, ubg = [np.zeros(n_dyn)], [np.zeros(n_dyn)]
        self.v_rows = None
        if p.v_bounds is not None:
            self.v_rows = (sum(x.shape[0] for x in g), ne + 1)
            g += V
            lbg.append(np.tile(p.v_bounds.lower, ne + 1))
            ubg.append(np.tile(p.v_bounds.upper, ne + 1))
        if p.du_bounds is not None and Nc:
            g.append(U[:, 0] - up)
            for i in range(1, Nc):
                g.append(U[:, i] - U[:, i - 1])
            lbg.append(np.tile(p.du_bounds.lower, Nc))
            ubg.append(np.tile(p.du_bounds.upper, Nc))
        if p.u_blocks is not None and Nc:         # the input held within a block
            starts = np.cumsum((0,) + p.u_blocks[:-1])
            held = [i for i in range(1, Nc) if i not in starts]
            for i in held:
                g.append(U[:, i] - U[:, i - 1])
            lbg.append(np.zeros(nu * len(held)))
            ubg.append(np.zeros(nu * len(held)))
        extra, self.n_extra, self.n_wc = ca.SX(0, 1), 0, 0
        if p.disturbance == "worst_case":         # inner max by its KKT conditions (worstcase.py)
            from .worstcase import nlp_worst_case
            wc = nlp_worst_case(p, X[:, ne], U, Xr, Xw, Ur)
            psiC, extra = wc["psiC"] + rate, wc["vars"]
            self.n_extra, self.n_wc = extra.numel(), nw * Nc
            g += wc["g"]
            lbg.append(wc["lbg"])
            ubg.append(wc["ubg"])
        if T.n:                                   # the outlier parts are the extra variables
            extra, self.n_extra = T.vars, T.n
            wc = {"lbx": np.zeros(T.n), "ubx": np.full(T.n, np.inf)}
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        dec = ca.vertcat(ca.vec(X), ca.vec(W), ca.vec(U), extra)
        par = ca.vertcat(prior, ca.vec(Pinv), ca.vec(Y), ca.vec(mask), ca.vec(Ua), up,
                         ca.vec(Xr), ca.vec(Xw), ca.vec(Ur), ca.vec(Ps), ca.vec(Po), ca.vec(Uo),
                         T.parameters)
        f = self.phi * (psiE + T.cost()) + (1 - self.phi) * psiC
        opts = {"ipopt": dict(ipopt_options), "print_time": False, "error_on_fail": False}
        self.solver = ca.nlpsol(f"mhempc_nlp{ne}", "ipopt",
                                {"x": dec, "p": par, "f": f, "g": ca.vertcat(*g)}, opts)
        # the reported Psi_E takes |t+ - t-|: IPOPT's relaxed bounds leave t+, t- a little below 0
        self.costs = ca.Function("costs", [dec, par], [psiE + T.cost(absolute=True), psiC])
        self.huber = T
        if T.n:
            self.residuals = ca.Function("residuals", [dec, par], [ca.horzcat(*V)])
        # variable bounds
        inf = np.inf
        lx = np.full((N + 1, nx), -inf); ux = np.full((N + 1, nx), inf)
        if p.x_bounds is not None:
            lx[:], ux[:] = p.x_bounds.lower, p.x_bounds.upper
        if p.terminal_bounds is not None:
            lx[N] = np.maximum(lx[N], p.terminal_bounds.lower)
            ux[N] = np.minimum(ux[N], p.terminal_bounds.upper)
        lw = np.full((ne, nw), -inf); uw = np.full((ne, nw), inf)
        if p.w_bounds is not None:
            lw[:], uw[:] = p.w_bounds.lower, p.w_bounds.upper
        lu = np.full((Nc, nu), -inf); uu = np.full((Nc, nu), inf)
        if p.u_bounds is not None:
            lu[:], uu[:] = p.u_bounds.lower, p.u_bounds.upper
        self.lbx = np.concatenate([lx.ravel(), lw.ravel(), lu.ravel()]
                                  + ([wc["lbx"]] if self.n_extra else []))
        self.ubx = np.concatenate([ux.ravel(), uw.ravel(), uu.ravel()]
                                  + ([wc["ubx"]] if self.n_extra else []))
        self.N = N

    def objective(self, X, W, U, par, extra=None):
        """``phi Psi_E + (1 - phi) Psi_C`` and its parts at a given trajectory.

        ``extra``: the worst-case variables (``disturbance="worst_case"``; zero by default);
        with ``v_huber`` the outlier parts, by default the best split of the trajectory's
        residuals (:func:`rtmhempc.huber.huber_split`), so Psi_E is its Huber cost.
        """
        if extra is None:
            extra = np.zeros(self.n_extra)
            if self.huber.n:
                extra = self._best_split(X, W, U, par)
        extra = np.concatenate([np.asarray(extra, float).ravel(),
                                np.zeros(self.n_extra - np.size(extra))])
        dec = np.concatenate([np.asarray(X).ravel(), np.asarray(W).ravel(), np.asarray(U).ravel(),
                              extra])
        pe, pc = (float(c) for c in self.costs(dec, par))
        return self.phi * pe + (1 - self.phi) * pc, pe, pc

    def _best_split(self, X, W, U, par):
        from .huber import huber_split

        dec = np.concatenate([np.asarray(X).ravel(), np.asarray(W).ravel(), np.asarray(U).ravel(),
                              np.zeros(self.n_extra)])
        V = np.asarray(self.residuals(dec, par))                        # (ny, ne + 1)
        rates = self.huber.rates(par)
        T = np.stack([huber_split(V[:, j], self.Re, rates[:, j]) for j in range(V.shape[1])],
                     axis=1)
        return np.concatenate([np.maximum(T, 0).ravel(order="F"), np.maximum(-T, 0).ravel(order="F")])

    def split(self, sol):
        nx, nu, nw, N, ne = self.nx, self.nu, self.nw, self.N, self.ne
        X = sol[:nx * (N + 1)].reshape(N + 1, nx)
        W = sol[nx * (N + 1):nx * (N + 1) + nw * ne].reshape(ne, nw)
        a = nx * (N + 1) + nw * ne
        U = sol[a:a + nu * (N - ne)].reshape(N - ne, nu)
        return X, W, U

    def extra(self, sol):
        """The worst-case variables ``[vec(Wc); lam+; lam-]`` of a solution vector."""
        return sol[len(sol) - self.n_extra:] if self.n_extra else sol[:0]


class NLPController(_Base):
    """Simultaneous MHE-MPC as a full NLP solved by IPOPT (the reference).

    Parameters
    ----------
    problem : Problem
    x_prior : array_like (nx,)
    ipopt_options : dict, optional
        Merged into ``IPOPT_DEFAULTS``.
    u_prev : array_like (nu,), optional
    """

    _estimation = False
    _hub_cond = None     # the least-squares condenser of the Huber scales (made on first use)

    def __init__(self, problem, x_prior, ipopt_options=None, u_prev=None):
        self._ctor = _arguments(locals())
        self._init_common(problem, x_prior, u_prev, 1, 0.0)
        self.ipopt_options = dict(IPOPT_DEFAULTS)
        self.ipopt_options.update(ipopt_options or {})
        # every window length's NLP is built here, so no step pays for a build
        self._nlps = {ne: _WindowNLP(self.problem, ne, self.ipopt_options, self._estimation)
                      for ne in range(problem.Ne + 1)}
        self.reset()

    def _nlp(self, ne):
        return self._nlps[ne]

    @transactional
    def reset(self, x_prior=None, u_prev=None):
        """Start again from sample 0, with a new prior and ``u_{-1}`` (default: the initial ones).

        The references (``x_ref``, ``u_ref``) are kept: they hold until changed.
        """
        w = self.window
        w.restart(x_prior, u_prev)
        Nc = 0 if self._estimation else self.problem.Nc
        self._guess = None
        self._extra = None
        self._x_hat = w.prior.copy()
        self._plan = np.tile(self._clip_input(w.u_last, w.u_last), (Nc, 1))
        self.last = None

    def _initial_guess(self, nlp, ne):
        """Shifted previous solution (or a rollout of the prior at k = 0)."""
        w = self.window
        if self._guess is None:
            Ua = np.zeros((0, self.model.nu))
            X = self.model.simulate(w.prior, np.vstack([Ua, self._plan]), box=self.problem.state_box(),
                                    P=self._P_ctrl)
            return np.concatenate([X.ravel(), np.zeros(0), self._plan.ravel(), np.zeros(nlp.n_extra)])
        X, W, U = self._guess
        s = 1 if ne == len(W) else 0          # window start moved
        Xn = X[s:]
        if len(U):
            un, pn = U[-1], self._P_ctrl[-1]
        else:                                  # estimation: the input held, p_k
            un, pn = self.window.data()[2][-1] if ne else self.window.u_last, self.window.p_last
        xn = np.clip(np.asarray(self.model.Fp(Xn[-1], un, pn)).reshape(1, -1),
                     *self.problem.state_box())
        Xn = np.vstack([Xn, xn])[:nlp.N + 1]
        Wn = np.vstack([W[s:], np.zeros((1, W.shape[1]))])[:ne]
        Un = np.vstack([U[1:], U[-1:]])
        En = np.zeros(nlp.n_extra)
        if nlp.n_wc and self._extra is not None and len(self._extra) == nlp.n_extra:
            nw = self.problem.nw
            wc = self._extra[:nlp.n_wc].reshape(-1, nw)
            En[:nlp.n_wc] = np.vstack([wc[1:], np.zeros((1, nw))]).ravel()
        return np.concatenate([Xn.ravel(), Wn.ravel(), Un.ravel(), En])

    @transactional
    def step(self, y, u_applied=None, *, x_ref=None, u_ref=None, p=None, p_preview=None):
        """Push ``y_k`` and return ``u_k`` (nu,); see :meth:`SimultaneousController.step`."""
        ref, p, p_preview, t0, ne, faults = self._start(y, u_applied, x_ref, u_ref, p, p_preview)
        ref = self._cost_reference(ref, self._x_hat)     # offset-free: d_hat of step k-1
        P_out, P_past, P_ctrl = self.window.push_parameters(p, p_preview, self.problem.Nc)
        X, U, u, ok, costs, stats, st = self._solve(ne, ref, P_out, P_past, P_ctrl, faults)
        if self.window.shift:
            self._arrival_step(X[0], self.window.data()[2][0] if ne else u)
            self.window.prior = X[1].copy()
        self._plan = U.copy()
        return self._finish(t0, u, X[ne].copy(), "ok" if ok else "fallback",
                            str(stats.get("return_status")), int(stats.get("iter_count", 0)), 1, st,
                            costs, faults)

    def _huber_scales(self, nlp, ne, x0, ref, P_out, P_past, P_ctrl):
        """The outlier parts' Schweppe factors of this step (``huber.window_scales``): those of
        the least-squares LTV QP linearised at the initial guess ``x0``, as the first QP of the
        SQP controllers' step (which holds them for its SQP iterations)."""
        from .huber import window_scales
        from .worstcase import make_condenser

        if self._hub_cond is None:
            self._hub_cond = make_condenser(self.problem,
                                            "estimation" if self._estimation else "simultaneous")
        c, w = self._hub_cond, self.window
        X, W, U = nlp.split(x0)
        Y, mask, Ua = w.data()
        kw = {} if self._estimation else {"ref": ref}
        qp = c.build(ne, X[0], W, U.reshape(-1, self.model.nu), Y, Ua, w.prior, w.P_inv,
                     w.u_last, None, mask, params=(np.vstack([P_past, P_ctrl]), P_out),
                     U_out=w.held(), **kw)
        return window_scales(c, c.phi, qp, ne, Y, mask)[0][:(ne + 1) * self.model.ny]

    def _solve(self, ne, ref, P_out, P_past, P_ctrl, faults):
        """One NLP on the current window: ``(X, U, u, ok, costs, stats, solve time)``; the
        next initial guess is kept (the solution, or the shifted guess after a failure)."""
        w = self.window
        nlp = self._nlp(ne)
        nc = nlp.N - ne                        # 0 for the estimation NLP
        self._P_ctrl = P_ctrl
        Y, mask, Ua = w.data()
        par = np.concatenate([w.prior, w.P_inv.ravel(order="F"),
                              np.where(mask, Y, 0.0).T.ravel(order="F"),
                              mask.astype(float).T.ravel(order="F"), Ua.T.ravel(order="F"), w.u_last,
                              ref.x_filled[:nc + 1].ravel(),
                              ref.weighted[:nc + 1].astype(float).ravel(), ref.u[:nc].ravel(),
                              np.vstack([P_past, P_ctrl[:nc]]).ravel(), P_out.ravel(),
                              w.held().ravel()])
        x0 = self._initial_guess(nlp, ne)
        if nlp.huber.n:
            par = np.concatenate([par, self._huber_scales(nlp, ne, x0, ref, P_out, P_past,
                                                          P_ctrl[:nc])])
        lbg, ubg = nlp.lbg.copy(), nlp.ubg.copy()
        if nlp.v_rows is not None and not mask.all():
            s = nlp.v_rows[0]
            off = ~mask.reshape(-1)
            lbg[s:s + off.size][off], ubg[s:s + off.size][off] = -np.inf, np.inf
        self._last_data = (nlp, par)
        ts = time.perf_counter()
        sol = nlp.solver(x0=x0, p=par, lbx=nlp.lbx, ubx=nlp.ubx, lbg=lbg, ubg=ubg)
        st = time.perf_counter() - ts
        stats = nlp.solver.stats()
        zsol = np.asarray(sol["x"]).reshape(-1)
        ok = bool(stats.get("success")) and np.all(np.isfinite(zsol))
        X, W, U = nlp.split(zsol)
        if ok:
            u = self._clip_input(U[0], w.u_last) if len(U) else w.u_last
            costs = tuple(float(c) for c in nlp.costs(zsol, par))
            self._guess = (X, W, U)
            self._extra = nlp.extra(zsol).copy()
            if nlp.n_wc:
                self._worst_case_w = self._extra[:nlp.n_wc].reshape(-1, self.problem.nw).copy()
        else:
            faults.append("nlp_" + str(stats.get("return_status")))
            g = self._initial_guess(nlp, ne)
            X, W, U = nlp.split(g)
            u = self._clip_input(U[0], w.u_last) if len(U) else w.u_last
            costs = (np.nan, np.nan)
            self._guess = (X, W, U)
            self._worst_case_w = None
        return X, U, u, ok, costs, stats, st


class NLPMPCController(_Base):
    """The control NLP (Psi_C alone, ``x_k`` fixed at the measured state) solved by IPOPT: the
    reference of :class:`~rtmhempc.MPCController`.

    Parameters
    ----------
    problem : Problem
    x0 : array_like (nx,), optional
        State of the first initial guess (default zero).
    ipopt_options : dict, optional
        Merged into ``IPOPT_DEFAULTS``.
    u_prev : array_like (nu,), optional
    """

    def __init__(self, problem, x0=None, ipopt_options=None, u_prev=None):
        self._ctor = _arguments(locals())
        nx = problem.model.nx
        self._init_common(problem, np.zeros(nx) if x0 is None else x0, u_prev, 1, 0.0)
        opts = dict(IPOPT_DEFAULTS, **(ipopt_options or {}))
        self._nlp = _WindowNLP(self.problem, 0, opts, estimation=None)   # phi = 0, ne = 0
        self.reset()

    @transactional
    def reset(self, x0=None, u_prev=None):
        """Start again from sample 0 (references are kept)."""
        w = self.window
        w.restart(x0, u_prev)
        self._plan = np.tile(self._clip_input(w.u_last, w.u_last), (self.problem.Nc, 1))
        self._x_hat = w.prior.copy()
        self.last = None

    @transactional
    def step(self, x, *, x_ref=None, u_ref=None, p=None, p_preview=None):
        """Return ``u_k`` for the measured state ``x_k``; see :meth:`rtmhempc.MPCController.step`."""
        t0 = time.perf_counter()
        w, nlp, Nc = self.window, self._nlp, self.problem.Nc
        x = np.asarray(x, float).reshape(self.model.nx)
        ref = self._updated_reference(x_ref, u_ref)
        p, p_preview = self._checked_parameters(p, p_preview)
        self.reference = ref
        if p is not None:
            w.p_last = p
        P = np.tile(w.p_last, (Nc, 1)) if p_preview is None else p_preview
        nx, nu = self.model.nx, self.model.nu
        par = np.concatenate([x, np.eye(nx).ravel(), np.zeros(self.model.ny), np.ones(self.model.ny),
                              np.zeros(0), w.u_last, ref.x_filled.ravel(),
                              ref.weighted.astype(float).ravel(), ref.u.ravel(), P.ravel(),
                              np.zeros(self.model.n_p), np.zeros(nu)])
        U0 = np.vstack([self._plan[1:], self._plan[-1:]]) if w.k else self._plan
        X0 = self.model.simulate(x, U0, box=self.problem.state_box(), P=P)
        lbx, ubx = nlp.lbx.copy(), nlp.ubx.copy()
        lbx[:nx] = ubx[:nx] = x                   # x_k is measured
        ts = time.perf_counter()
        sol = nlp.solver(x0=np.concatenate([X0.ravel(), U0.ravel(), np.zeros(nlp.n_extra)]),
                         p=par, lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=nlp.ubg)
        st = time.perf_counter() - ts
        stats = nlp.solver.stats()
        zsol = np.asarray(sol["x"]).reshape(-1)
        ok = bool(stats.get("success")) and np.all(np.isfinite(zsol))
        _, _, U = nlp.split(zsol if ok else np.concatenate([X0.ravel(), U0.ravel(),
                                                           np.zeros(nlp.n_extra)]))
        u = self._clip_input(U[0], w.u_last)
        costs = (0.0, float(nlp.costs(zsol, par)[1])) if ok else (np.nan, np.nan)
        self._plan = U.copy()
        faults = [] if ok else ["nlp_" + str(stats.get("return_status"))]
        return self._finish(t0, u, x.copy(), "ok" if ok else "fallback",
                            str(stats.get("return_status")), int(stats.get("iter_count", 0)), 1, st,
                            costs, faults)


class NLPEstimator(NLPController):
    """The estimation NLP (Psi_E alone) solved by IPOPT: the reference of :class:`~rtmhempc.Estimator`.

    Parameters
    ----------
    problem : Problem
        As for :class:`~rtmhempc.Estimator` (its control part is ignored).
    x_prior : array_like (nx,)
    ipopt_options : dict, optional
        Merged into ``IPOPT_DEFAULTS``.
    u_prev : array_like (nu,), optional
        The input held before sample 0.
    """

    _estimation = True
    #: ``step`` returns the estimate (rtmhempc.sim.closed_loop)
    estimates_only = True

    @transactional
    def step(self, y, u_applied=None, *, p=None, y_late=None):
        """Push ``y_k`` and return ``x_{k|k}`` (nx,); see :meth:`rtmhempc.Estimator.step`."""
        w = self.window
        held = held_input(w, u_applied, self.model.nu)
        if self.problem.Ne == 0 and w.k > 0:
            self._predict_prior(None, self._x_hat, held, w.p_last)
            self._guess = None
        _, p, _, t0, ne, faults = self._start(y, held, None, None, p, None, y_late)
        P_out, P_past, P_ctrl = w.push_parameters(p, None, 0)
        X, U, _, ok, costs, stats, st = self._solve(ne, self.reference, P_out, P_past, P_ctrl,
                                                    faults)
        if w.shift and self.problem.Ne:
            self._arrival_step(X[0], w.data()[2][0] if ne else held)
            w.prior = X[1].copy()
        self._finish(t0, held, X[ne].copy(), "ok" if ok else "fallback",
                     str(stats.get("return_status")), int(stats.get("iter_count", 0)), 1, st,
                     (costs[0], 0.0), faults)
        return self.x_hat


#: names accepted by :func:`make_controller`
METHODS = ("simultaneous", "independent", "nlp")


def make_controller(method, problem, x_prior, **options):
    """``SimultaneousController`` / ``IndependentController`` / ``NLPController`` by name."""
    from .controllers import IndependentController, SimultaneousController

    classes = dict(zip(METHODS, (SimultaneousController, IndependentController, NLPController)))
    if method not in classes:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    return classes[method](problem, x_prior, **options)
