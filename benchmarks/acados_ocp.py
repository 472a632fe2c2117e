"""acados side of the peer benchmark: the OCPs and their closed loop (runs in the acados venv).

    <acados venv>/bin/python benchmarks/acados_ocp.py SPEC.json OUT.json

Started by ``benchmarks/acados_peer.py`` as a subprocess in its own venv (the
``comma-deps-acados`` wheel vendors a CasADi that must not replace ours), so
this file imports neither rtmhempc nor SciPy: only NumPy, the wheel's CasADi
and ``acados.acados_template``. ``SPEC.json`` (written by
``acados_peer.problem_spec``) holds the problem, the model's discrete map
``F(x, u)`` and output ``h(x)`` as CasADi instruction tapes, and the noise
sequences of the closed loop, so both sides see the same plant and noise.

Modes (each one acados OCP per horizon, SQP-RTI, Gauss-Newton, full
condensing + HPIPM, one QP per step):

``mpc``
    MPC alone on the true state (state feedback): Nc stages, state augmented
    with ``u_{k-1}`` so that the rate bound ``du`` is a linear constraint.
``mhe_mpc``
    An MHE over ``Ne`` stages (the ``w`` of ``x+ = F(x, u) + w`` are its
    controls, the applied inputs its parameters), then the MPC above from
    its estimate: the scheme of rtmhempc's ``IndependentController``.

The costs are the same as rtmhempc's (DESIGN section 2): acados' LS cost is
``1/2 |r|^2_W`` scaled by the interval length on stages 0..N-1, so stage
weights are ``2 W / Ts`` and terminal weights ``2 W``.
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

#: what acados reads as "no bound" (ACADOS_POS_INFTY)
BIG = 1e9


# -- the model, rebuilt from its instruction tape -----------------------------------------
def function_from_tape(tape, ca):
    """A CasADi SX Function rebuilt from ``acados_peer.function_tape``'s JSON tape.

    Parameters
    ----------
    tape : dict
        ``name``, ``n_in`` (sizes of the dense column inputs), ``out`` (one
        ``[nrow, ncol, colind, row]`` sparsity per output), ``sz_w`` and
        ``code`` (``[op name, inputs, outputs, constant]`` per instruction).
    ca : module
        The ``casadi`` module to build with (the venv's or ours).
    """
    ins = [ca.SX.sym(f"i{j}", n) for j, n in enumerate(tape["n_in"])]
    outs = [[None] * len(sp[3]) for sp in tape["out"]]
    w = [None] * tape["sz_w"]
    for op, i, o, c in tape["code"]:
        if op == "OP_INPUT":
            w[o[0]] = ins[i[0]][i[1]]
        elif op == "OP_OUTPUT":
            outs[o[0]][o[1]] = w[i[0]]
        elif op == "OP_CONST":
            w[o[0]] = ca.SX(c)
        else:
            code = getattr(ca, op, None)
            if code is None:
                raise ValueError(f"this CasADi ({ca.__version__}) has no {op}")
            args = [w[j] for j in i]
            w[o[0]] = ca.SX.binary(code, *args) if len(args) == 2 else ca.SX.unary(code, args[0])
    res = []
    for (nrow, ncol, colind, row), nz in zip(tape["out"], outs):
        out = ca.SX(ca.Sparsity(nrow, ncol, colind, row))
        for k, e in enumerate(nz):
            out.nz[k] = e if e is not None else 0
        res.append(ca.densify(out))
    return ca.Function(tape["name"], ins, res)


def _bound(pair, n):
    """(lower, upper) arrays from a JSON pair (None = no bound), or None."""
    if pair is None:
        return None
    lo = np.array([-np.inf if v is None else v for v in pair[0]], float)
    up = np.array([np.inf if v is None else v for v in pair[1]], float)
    return lo, up


def _finite(b):
    """Indices and clipped sides of a bound's components with a finite side."""
    if b is None:
        return np.zeros(0, int), np.zeros(0), np.zeros(0)
    idx = np.flatnonzero(np.isfinite(b[0]) | np.isfinite(b[1]))
    return idx, np.clip(b[0][idx], -BIG, BIG), np.clip(b[1][idx], -BIG, BIG)


def _blkdiag(*Ms):
    n = sum(M.shape[0] for M in Ms)
    out, r = np.zeros((n, n)), 0
    for M in Ms:
        k = M.shape[0]
        out[r:r + k, r:r + k] = M
        r += k
    return out


# -- OCP definitions ----------------------------------------------------------------------
def _options(ocp, N, Ts, spec):
    ocp.dims.N = N
    o = ocp.solver_options
    o.tf = N * Ts
    o.integrator_type = "DISCRETE"
    o.nlp_solver_type = "SQP_RTI"
    o.hessian_approx = "GAUSS_NEWTON"
    o.qp_solver = "FULL_CONDENSING_HPIPM"
    o.print_level = 0
    for k, v in spec.get("acados_options", {}).items():
        setattr(o, k, v)


def mpc_ocp(spec, F, tpl, ca):
    """The MPC: state ``[x; u_{k-1}]``, input ``u``, cost ``|x - x_ref|^2_Qc + |u - u_ref|^2_Rc``
    (``+ |u - u_{k-1}|^2_Rd`` when given) over Nc stages plus ``|x_Nc - x_ref|^2_S``, boxes on x
    (stages 1..Nc), u and ``u - u_{k-1}``."""
    nx, nu, Ts, Nc = spec["nx"], spec["nu"], spec["Ts"], spec["Nc"]
    x, up, u = ca.SX.sym("x", nx), ca.SX.sym("up", nu), ca.SX.sym("u", nu)
    m = tpl.AcadosModel()
    m.name = "rtm_peer_mpc"
    m.x, m.u = ca.vertcat(x, up), u
    m.disc_dyn_expr = ca.vertcat(F(x, u), u)
    ocp = tpl.AcadosOcp()
    ocp.model = m
    _options(ocp, Nc, Ts, spec)
    nxa = nx + nu
    c = ocp.cost
    c.cost_type = c.cost_type_e = "LINEAR_LS"
    Rd = spec.get("Rd")
    ny = nx + nu + (nu if Rd is not None else 0)   # residuals x, u [, u - u_{k-1}]
    Vx = np.zeros((ny, nxa)); Vx[:nx, :nx] = np.eye(nx)
    Vu = np.zeros((ny, nu)); Vu[nx:nx + nu, :] = np.eye(nu)
    W = [np.array(spec["Qc"]), np.array(spec["Rc"])]
    if Rd is not None:
        Vx[nx + nu:, nx:] = -np.eye(nu); Vu[nx + nu:, :] = np.eye(nu)
        W.append(np.array(Rd))
    c.Vx, c.Vu = Vx, Vu
    c.W = 2.0 / Ts * _blkdiag(*W)
    c.yref = np.concatenate([spec["x_ref"], spec["u_ref"], np.zeros(ny - nx - nu)])
    c.Vx_e = np.hstack([np.eye(nx), np.zeros((nx, nu))])
    c.W_e = 2.0 * np.array(spec["S"])
    c.yref_e = np.array(spec["x_ref"], float)
    k = ocp.constraints
    k.x0 = np.zeros(nxa)
    xi, xlo, xup = _finite(_bound(spec["x_bounds"], nx))
    if len(xi):
        k.idxbx, k.lbx, k.ubx = xi, xlo, xup
    term = _bound(spec["terminal_bounds"], nx)
    xb = _bound(spec["x_bounds"], nx)
    if term is not None or xb is not None:
        lo = np.full(nx, -np.inf); up = np.full(nx, np.inf)
        for b in (xb, term):
            if b is not None:
                lo, up = np.maximum(lo, b[0]), np.minimum(up, b[1])
        ti, tlo, tup = _finite((lo, up))
        if len(ti):
            k.idxbx_e, k.lbx_e, k.ubx_e = ti, tlo, tup
    ui, ulo, uup = _finite(_bound(spec["u_bounds"], nu))
    if len(ui):
        k.idxbu, k.lbu, k.ubu = ui, ulo, uup
    di, dlo, dup = _finite(_bound(spec["du_bounds"], nu))
    if len(di):   # u - u_{k-1} in [dlo, dup]: C [x; up] + D u
        C = np.zeros((len(di), nxa)); D = np.zeros((len(di), nu))
        for r, j in enumerate(di):
            C[r, nx + j], D[r, j] = -1.0, 1.0
        k.C, k.D, k.lg, k.ug = C, D, dlo, dup
    return ocp


def mhe_ocp(spec, F, h, tpl, ca):
    """The MHE: state x, "input" w (nw values), parameters the applied u and a stage flag s;
    dynamics ``x+ = s F(x, u) + (1 - s) x + G w`` (s = 0 on padding stages, see :class:`MHE`;
    ``G`` the spec's noise channels, the identity when absent); stage
    residual ``[h(x) - y_j; w; x - prior]``, terminal ``[h(x) - y_k; x - prior]``, whose weights
    the loop sets per step (``Re``, ``Qe``, ``P0^-1`` on the window's first node only)."""
    nx, nu, Ts, Ne = spec["nx"], spec["nu"], spec["Ts"], spec["Ne"]
    nw = spec.get("nw", nx)
    x, w, u, s = ca.SX.sym("x", nx), ca.SX.sym("w", nw), ca.SX.sym("u", nu), ca.SX.sym("s")
    Gw = w if spec.get("G") is None else ca.mtimes(ca.DM(np.array(spec["G"], float)), w)
    m = tpl.AcadosModel()
    m.name = "rtm_peer_mhe"
    m.x, m.u, m.p = x, w, ca.vertcat(u, s)
    m.disc_dyn_expr = s * F(x, u) + (1 - s) * x + Gw
    m.cost_y_expr = ca.vertcat(h(x), w, x)
    m.cost_y_expr_e = ca.vertcat(h(x), x)
    ocp = tpl.AcadosOcp()
    ocp.model = m
    ocp.parameter_values = np.concatenate([np.zeros(nu), [1.0]])
    _options(ocp, Ne, Ts, spec)
    ny = spec["ny"]
    c = ocp.cost
    c.cost_type = c.cost_type_e = "NONLINEAR_LS"
    c.W = np.eye(ny + nw + nx)
    c.yref = np.zeros(ny + nw + nx)
    c.W_e = np.eye(ny + nx)
    c.yref_e = np.zeros(ny + nx)
    k = ocp.constraints
    xi, xlo, xup = _finite(_bound(spec["x_bounds"], nx))
    if len(xi):
        k.idxbx_0, k.lbx_0, k.ubx_0 = xi, xlo, xup
        k.idxbx, k.lbx, k.ubx = xi, xlo, xup
        k.idxbx_e, k.lbx_e, k.ubx_e = xi, xlo, xup
    wi, wlo, wup = _finite(_bound(spec["w_bounds"], nw))
    if len(wi):
        k.idxbu, k.lbu, k.ubu = wi, wlo, wup
    return ocp


def make_solver(ocp, tpl, workdir, tag):
    """Generate, compile and load one OCP's solver in ``workdir/tag``."""
    ocp.code_export_directory = os.path.join(workdir, tag)
    json_file = os.path.join(workdir, f"{tag}.json")
    return tpl.AcadosOcpSolver(ocp, json_file=json_file, verbose=False)


# -- the closed loop ----------------------------------------------------------------------
class MPC:
    """The MPC solver with the shift of its iterate (the RTI nominal)."""

    def __init__(self, solver, spec):
        self.s, self.nx, self.nu, self.N = solver, spec["nx"], spec["nu"], spec["Nc"]
        self.u_b = _bound(spec["u_bounds"], self.nu)
        self.du_b = _bound(spec["du_bounds"], self.nu)

    def reset(self, x, u_prev):
        self.s.reset()
        xa = np.concatenate([x, u_prev])
        for i in range(self.N + 1):
            self.s.set(i, "x", xa)
        for i in range(self.N):
            self.s.set(i, "u", np.array(u_prev, float))

    def clip(self, u, u_prev):
        """Project onto the rate box around ``u_prev`` and the input box (as rtmhempc does)."""
        if self.du_b is not None:
            u = np.clip(u, u_prev + self.du_b[0], u_prev + self.du_b[1])
        if self.u_b is not None:
            u = np.clip(u, self.u_b[0], self.u_b[1])
        return u

    def step(self, x_hat, u_prev):
        s, N = self.s, self.N
        xa = np.concatenate([x_hat, u_prev])
        s.set(0, "lbx", xa)
        s.set(0, "ubx", xa)
        s.set(0, "x", xa)
        status = s.solve()
        u = self.clip(s.get(0, "u"), u_prev)
        X = [s.get(i, "x") for i in range(N + 1)]
        U = [s.get(i, "u") for i in range(N)]
        for i in range(N):   # shift: the next linearisation point
            s.set(i, "x", X[min(i + 1, N)])
            s.set(i, "u", U[min(i + 1, N - 1)])
        s.set(N, "x", X[N])
        return u, status


class MHE:
    """The MHE solver: a window of Ne stages filled from its end while k < Ne.

    Stages before the window's first node (k < Ne) are padding: their
    dynamics are ``x+ = x + w`` and only their ``|w|^2_Qe`` is on, so the
    optimum has ``w = 0`` and every padding node equal to the first node (its
    state bounds are the first node's), and the solution on the window's nodes
    is that of the shorter window. (Padding without state bounds instead costs
    HPIPM its iteration cap: this acados has no bound masks, +-1e9 stay rows.)
    """

    def __init__(self, solver, spec, F):
        self.s, self.F = solver, F
        self.nx, self.nu, self.ny, self.N, self.Ts = (spec[k] for k in ("nx", "nu", "ny", "Ne", "Ts"))
        self.nw = spec.get("nw", self.nx)
        self.Re, self.Qe = np.array(spec["Re"]), np.array(spec["Qe"])
        self.Pinv = np.array(spec["P0_inv"])

    def reset(self, prior):
        self.s.reset()
        self.prior = np.array(prior, float)
        self.Y, self.U, self.k, self.ne_set = [], [], 0, None
        for i in range(self.N + 1):
            self.s.set(i, "x", self.prior)
        for i in range(self.N):
            self.s.set(i, "u", np.zeros(self.nw))

    def _weights(self, ne):
        """Stage weights, parameters' defaults and bounds for a window of ``ne`` stages."""
        s, N, nx, ny, Ts = self.s, self.N, self.nx, self.ny, self.Ts
        first = N - ne
        Z = lambda n: np.zeros((n, n))  # noqa: E731
        for i in range(N):
            if i < first:
                W = _blkdiag(Z(ny), self.Qe, Z(nx))
            else:
                W = _blkdiag(self.Re, self.Qe, self.Pinv if i == first else Z(nx))
            s.cost_set(i, "W", 2.0 / Ts * W)
        s.cost_set(N, "W", 2.0 * _blkdiag(self.Re, self.Pinv if ne == 0 else Z(nx)))

    def step(self, y, u_applied):
        """Push ``y_k`` (and ``u_{k-1}``), solve, return ``x_hat_{k|k}`` and the status."""
        s, N, nx, nw = self.s, self.N, self.nx, self.nw
        if self.k > 0:
            self.U.append(np.array(u_applied, float))
        self.Y.append(np.array(y, float))
        ne = min(self.k, N)
        self.Y, self.U = self.Y[-(ne + 1):], (self.U[-ne:] if ne else [])
        if ne != self.ne_set:
            self._weights(ne)
            self.ne_set = ne
        first = N - ne
        zero_w, zero_x = np.zeros(nw), np.zeros(nx)
        for i in range(N):
            j = i - first
            if j < 0:
                s.set(i, "yref", np.zeros(self.ny + nw + nx))
                s.set(i, "p", np.zeros(self.nu + 1))
            else:
                s.set(i, "yref", np.concatenate([self.Y[j], zero_w,
                                                 self.prior if j == 0 else zero_x]))
                s.set(i, "p", np.append(self.U[j], 1.0))
        s.set(N, "yref", np.concatenate([self.Y[ne], self.prior if ne == 0 else zero_x]))
        status = s.solve()
        X = [s.get(i, "x") for i in range(N + 1)]
        self.W = [s.get(i, "u") for i in range(N)]
        self.X = X
        if ne == N:                      # the window start moves: next prior x_{k-Ne+1|k}
            self.prior = X[1].copy()
        self.k += 1
        return X[N].copy(), status

    def shift(self, u_k):
        """Shift the iterate by one stage; the new last node is predicted with ``u_k``."""
        s, N = self.s, self.N
        for i in range(N):
            s.set(i, "x", self.X[i + 1])
            s.set(i, "u", self.W[i + 1] if i + 1 < N else np.zeros(self.nw))
        s.set(N, "x", np.asarray(self.F(self.X[N], u_k)).reshape(-1))


def _stats(s):
    it = np.asarray(s.get_stats("qp_iter")).reshape(-1)
    return float(s.get_stats("time_tot")[0]), int(it.sum())


def closed_loop(spec, F, h, mpc, mhe=None):
    """One closed-loop run (rtmhempc's ``closed_loop``: y = h(x) + v, x+ = F(x, u) + Ts w)."""
    nx, nu, steps = spec["nx"], spec["nu"], spec["steps"]
    Wn, Vn = np.array(spec["w"]), np.array(spec["v"])
    scale = spec["Ts"] if spec["continuous"] else 1.0
    x = np.array(spec["x0"], float)
    u_prev = np.array(spec["u_prev"], float)
    X, U, XH = [x.copy()], [], []
    t_solve, t_wall, iters, bad = [], [], [], []
    mpc.reset(x if mhe is None else np.array(spec["x_prior"], float), u_prev)
    if mhe is not None:
        mhe.reset(spec["x_prior"])
    for k in range(steps):
        y = np.asarray(h(x)).reshape(-1) + Vn[k]
        t0 = time.perf_counter()
        ts, it, st = 0.0, 0, 0
        if mhe is not None:
            x_hat, st1 = mhe.step(y, u_prev)
            ts1, it1 = _stats(mhe.s)
            ts, it, st = ts + ts1, it + it1, st1
        else:
            x_hat = x.copy()
        u, st2 = mpc.step(x_hat, u_prev)
        ts2, it2 = _stats(mpc.s)
        ts, it, st = ts + ts2, it + it2, st or st2
        if mhe is not None:
            mhe.shift(u)
        t_wall.append(time.perf_counter() - t0)
        t_solve.append(ts); iters.append(it); bad.append(int(st))
        U.append(u); XH.append(x_hat)
        x = np.asarray(F(x, u)).reshape(-1) + scale * Wn[k]
        u_prev = u
        X.append(x.copy())
    X = np.array(X)
    return dict(solve_time=t_solve, wall_time=t_wall, qp_iter=iters, status=bad,
                mse=float(np.mean(X[1:] ** 2)), x=X.tolist(), u=np.array(U).tolist(),
                x_hat=np.array(XH).tolist())


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(__doc__.split("\n\n")[0], file=sys.stderr)
        return 2
    spec = json.loads(open(argv[0]).read())
    import casadi as ca
    from acados import acados_template as tpl   # noqa: F401  (needs the env acados_peer sets)
    from acados.acados_template import AcadosModel, AcadosOcp, AcadosOcpSolver  # noqa: F401

    F = function_from_tape(spec["F"], ca)
    h = function_from_tape(spec["h"], ca)
    workdir = spec["workdir"]
    out = {"acados": {"casadi": ca.__version__}}
    t0 = time.perf_counter()
    mpc = MPC(make_solver(mpc_ocp(spec, F, tpl, ca), tpl, workdir, "mpc"), spec)
    mhe = None
    if "mhe_mpc" in spec["modes"]:
        mhe = MHE(make_solver(mhe_ocp(spec, F, h, tpl, ca), tpl, workdir, "mhe"), spec, F)
    out["build_s"] = time.perf_counter() - t0
    for mode in spec["modes"]:
        est = mhe if mode == "mhe_mpc" else None
        closed_loop(spec, F, h, mpc, est)           # untimed warm-up run (first-touch costs)
        # the loop is deterministic: each step keeps its shortest time over the repeats
        runs = [closed_loop(spec, F, h, mpc, est) for _ in range(max(1, spec.get("repeats", 1)))]
        out[mode] = runs[0]
        for key in ("solve_time", "wall_time"):
            out[mode][key] = np.min([r[key] for r in runs], axis=0).tolist()
        out[mode]["repeats"] = len(runs)
    out["options"] = {k: getattr(mpc.s, "solver_options", {}).get(k) for k in
                      ("nlp_solver_type", "qp_solver", "hessian_approx", "integrator_type",
                       "qp_solver_iter_max", "qp_solver_warm_start", "hpipm_mode", "qp_solver_tol_stat")}
    with open(argv[1], "w") as f:
        json.dump(out, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
