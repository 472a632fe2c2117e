"""Conditioning of the condensed QP over closed loops, and pre-stabilised condensing.

    python benchmarks/conditioning.py [--steps N] [--seeds N] [--md docs/conditioning.md]

1. For each case (the paper's examples, the cart-pole, the rotating masses)
   one closed loop of SimultaneousController and one of IndependentController
   (default solver) record every condensed Hessian ``H``; the table gives the
   median and max over the loop of ``cond(H)`` (2-norm) and of ``cond(D H D)``
   with the symmetric Jacobi scaling ``D = diag(H)^-1/2`` (what the DAQP back
   end hands to the solver).
2. Pre-stabilised condensing, prototyped here on the recorded QPs: the inputs
   of the control window are written ``u_i = K x_{k+i} + v_i`` with ``K`` the
   LQR gain of the model linearised at the origin (``control.dlqr`` with
   ``Qc, Rc``), so that the QP variables are ``(x_{k-ne}, w, v)``; the
   condensed matrices become ``T'HT``, ``A T`` (``z = T z' + t``). Its cond,
   raw and Jacobi-scaled, on the unstable long-horizon cases.
3. The closed-loop effect of 2 on those cases: the same loops (same seeds)
   with the transformed QP solved by DAQP (the U box becomes general rows),
   against the default controller and against ``solver="osqp"``. "non-ok
   steps" counts steps whose status is not "ok" (fallback or softened).

Prints the tables and, with ``--md``, writes them into the page between the
``<!-- conditioning:begin -->`` / ``<!-- conditioning:end -->`` markers.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")   # single-threaded BLAS on a shared machine (see run.py)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rtmhempc as rm  # noqa: E402
from rtmhempc.condenser_protocol import CondenserBase  # noqa: E402
from rtmhempc.qp import DAQPBackend, QPResult  # noqa: E402
from rtmhempc.sim import uniform_noise  # noqa: E402
from rtmhempc.sims import example1 as ex1  # noqa: E402
from rtmhempc.sims.loop import run_loop  # noqa: E402


def _cubic_noise(sets):
    wmax, vsd = ex1.NOISE[sets]
    return (lambda rng, n: rng.uniform(0.0, wmax, n)), (lambda rng, n: rng.normal(0.0, vsd, n))


VDP_NOISE = (uniform_noise(0.0, 0.25), uniform_noise(0.0, 0.025))


def cases():
    """name -> (problem, x0, x_prior, w, v): the settings of the paper reproduction and benchmarks."""
    box = dict(x_bounds=ex1.S02_X_BOX)
    cp, cp_x0, cp_prior = rm.examples.cart_pole_case()
    rmp, rm_x0, rm_prior = rm.examples.rotating_masses_case()
    zero = None
    return {
        "cubic S01, Ne 30, Nc 10": (rm.examples.cubic_problem("S01", Ne=30, Nc=10), [0.766],
                                    [ex1.PRIOR], *_cubic_noise("S01")),
        "cubic S02, Ne 30, Nc 20": (rm.examples.cubic_problem("S02", Ne=30, Nc=20, **box), [0.766],
                                    [ex1.S02_PRIOR], *_cubic_noise("S02")),
        "cubic S02, Ne 30, Nc 70": (rm.examples.cubic_problem("S02", Ne=30, Nc=70, **box), [0.766],
                                    [ex1.S02_PRIOR], *_cubic_noise("S02")),
        "vdp eps 1, Ne 10, Nc 10": (rm.examples.van_der_pol_problem(1.0, Ne=10, Nc=10), [1.5, -1.0],
                                    [0.0, 0.0], *VDP_NOISE),
        "vdp eps 3, Ne 20, Nc 35": (rm.examples.van_der_pol_problem(3.0, Ne=20, Nc=35), [1.5, -1.0],
                                    [0.0, 0.0], *VDP_NOISE),
        "cart-pole, Ne 10, Nc 15": (cp, cp_x0, cp_prior, zero, uniform_noise(-0.005, 0.005)),
        "rotating masses, Ne 10, Nc 20": (rmp, rm_x0, rm_prior, zero, uniform_noise(-0.01, 0.01)),
    }


#: the unstable long-horizon cases where pre-stabilisation is tried
LONG = ("cubic S02, Ne 30, Nc 70", "vdp eps 3, Ne 20, Nc 35")


def _zero(rng, n):
    return np.zeros(n)


def jacobi(H):
    """``D H D`` with ``D = diag(H)^-1/2``."""
    d = 1.0 / np.sqrt(np.diag(H))
    return H * d[:, None] * d[None, :]


def record(ctrl):
    """Wrap every condenser of ``ctrl`` so that its QPs are kept; returns the list they go to."""
    qps = []
    solvers = [ctrl.solver] if hasattr(ctrl, "solver") else [ctrl.mhe, ctrl.mpc]
    for s in solvers:
        cond, inner = s.cond, s.cond.build

        def build(*a, _inner=inner, _cond=cond, **k):
            qp = _inner(*a, **k)
            qps.append((_cond, qp))
            return qp

        cond.build = build
    return qps


def lqr_gain(problem):
    """``K`` of ``u = K x`` (LQR of the model linearised at (x_ref, u_ref) with Qc, Rc)."""
    import control

    m = problem.model
    A = np.asarray(m.F_x(problem.x_ref, problem.u_ref))
    B = np.asarray(m.F_u(problem.x_ref, problem.u_ref))
    K, _, _ = control.dlqr(A, B, problem.Qc, problem.Rc)
    return -np.asarray(K)


def riccati_gains(qp, cond):
    """Time-varying LQR gains ``K_i`` along the QP's own linearisation (A_n, B_n of the
    control window, Qc, Rc, terminal S): the backward Riccati recursion."""
    p, nu, iu0, ne = cond.problem, cond.nu, cond.iu0, qp.ne
    P, Ks = p.S, [None] * cond.Nc
    for i in reversed(range(cond.Nc)):
        A = qp.Aj[ne + i]
        B = qp.M[ne + i + 1][:, iu0 + i * nu:iu0 + (i + 1) * nu]
        K = -np.linalg.solve(p.Rc + B.T @ P @ B, B.T @ P @ A)
        P = p.Qc + A.T @ P @ (A + B @ K)
        P = 0.5 * (P + P.T)
        Ks[i] = K
    return Ks


def prestabilise(qp, cond, K):
    """The QP condensed in ``z' = (x_{k-ne}, w, v)`` with ``u_i = K_i (x_{k+i} - xbar_{k+i}) + v_i``.

    ``K`` is one gain (nu x nx) or ``"riccati"`` (:func:`riccati_gains` of this QP).
    The state sensitivities are recomputed along the closed-loop recursion
    ``M'_{n+1} = A_n M'_n + B_n T_i``, ``T_i = K_i M'_n + [I at v_i]`` (bounded when
    ``A_n + B_n K_i`` is stable), not by transforming the condensed ``H``: ``T'HT`` of a
    Hessian with cond 1e18 inherits its rounding errors. The estimation rows do not
    depend on the inputs and stay as they are. Returns ``(qp', T, t)``, ``z = T z' + t``.
    """
    nx, nu, nz, iu0, Nc, ne, phi = cond.nx, cond.nu, cond.nz, cond.iu0, cond.Nc, qp.ne, cond.phi
    Ks = riccati_gains(qp, cond) if isinstance(K, str) else [K] * Nc
    zbar = qp.zbar
    Xbar = qp.states(zbar)                                   # the nominal the LTV model is taken at
    Mp = qp.M.copy()
    T, t = np.eye(nz), np.zeros(nz)
    for i in range(Nc):
        n, r = ne + i, slice(iu0 + i * nu, iu0 + (i + 1) * nu)
        B = qp.M[n + 1][:, r]
        Ti = Ks[i] @ Mp[n]
        Ti[:, r] += np.eye(nu)
        T[r] = Ti
        t[r] = -Ti @ zbar + zbar[r]
        Mp[n + 1] = qp.Aj[n] @ Mp[n] + B @ Ti
    mp = Xbar - Mp @ zbar                                    # x_n = M'_n z' + m'_n (z'bar = zbar)
    # control residuals: states through M', inputs through T
    p = cond.problem
    ex = p.x_ref - mp[ne:]
    Ju = np.zeros((Nc * nu, nz)); ru = np.zeros(Nc * nu)
    for i in range(Nc):
        r = slice(iu0 + i * nu, iu0 + (i + 1) * nu)
        Ju[i * nu:(i + 1) * nu] = cond.LRc @ T[r]
        ru[i * nu:(i + 1) * nu] = cond.LRc @ (p.u_ref - t[r])
    JC = np.vstack([(cond.LQc @ Mp[ne:ne + Nc]).reshape(-1, nz), cond.LS @ Mp[ne + Nc], Ju])
    rC = np.concatenate([(ex[:Nc] @ cond.LQc.T).reshape(-1), cond.LS @ ex[Nc], ru])
    H = np.zeros((nz, nz)); g = np.zeros(nz)
    if phi > 0:
        H += 2 * phi * qp.JE.T @ qp.JE
        g -= 2 * phi * qp.JE.T @ qp.rE
    if phi < 1:
        H += 2 * (1 - phi) * JC.T @ JC
        g -= 2 * (1 - phi) * JC.T @ rC
    pad = np.arange(cond.iw0 + ne * nx, iu0)
    H[pad, pad] += 1.0
    # constraints: control-window state rows from M', input rows through T, the rest unchanged
    A, lo, up = qp.A.copy(), qp.l.copy(), qp.u.copy()
    xi, b = cond.xi, cond.blocks
    if len(xi):
        A[b["x_ctl"]] = Mp[ne + 1:][:, xi, :].reshape(-1, nz)
        lo[b["x_ctl"]] = (cond.xlo - mp[ne + 1:][:, xi]).reshape(-1)
        up[b["x_ctl"]] = (cond.xup - mp[ne + 1:][:, xi]).reshape(-1)
    if len(cond.ti):
        A[b["x_term"]] = Mp[ne + Nc][cond.ti]
        lo[b["x_term"]] = cond.tlo - mp[ne + Nc][cond.ti]
        up[b["x_term"]] = cond.tup - mp[ne + Nc][cond.ti]
    for name in ("u", "du"):
        rows = b[name]
        At = qp.A[rows] @ t
        A[rows] = qp.A[rows] @ T
        lo[rows] = np.where(qp.l[rows] > -1e29, qp.l[rows] - At, qp.l[rows])
        up[rows] = np.where(qp.u[rows] < 1e29, qp.u[rows] - At, qp.u[rows])
    return SimpleNamespace(H=H, g=g, A=A, l=lo, u=up), T, t


class _GeneralU(CondenserBase):
    """A condenser's ``bound_rows`` without the U rows: after ``u = K x + v`` they are general
    (the rest of the condenser interface: its defaults)."""

    def __init__(self, cond):
        self.cond = cond

    def bound_rows(self, n, m):
        rows, cols = self.cond.bound_rows(n, m)
        keep = cols < self.cond.iu0
        return rows[keep], cols[keep]


class PrestabilisedBackend:
    """DAQP on the pre-stabilised QP, mapped back to ``z`` (the row duals are unchanged)."""

    name = "daqp-prestabilised"

    def __init__(self, cond, K):
        self.cond, self.K = cond, K
        self.inner = DAQPBackend(_GeneralU(cond))
        self.conds = []

    def reset(self):
        self.inner.reset()

    def solve(self, qp, x0=None, y0=None):
        tq, T, t = prestabilise(qp, self.cond, self.K)
        self.conds.append((np.linalg.cond(tq.H), np.linalg.cond(jacobi(tq.H))))
        res = self.inner.solve(tq, None, y0)
        return QPResult(T @ res.x + t, res.y, res.status, res.iterations, res.solve_time)


def cond_table(steps):
    rows = []
    for name, (p, x0, xp, w, v) in cases().items():
        row = dict(case=name, nz=None)
        for kind, cls in (("sim", rm.SimultaneousController), ("ind", rm.IndependentController)):
            ctrl = cls(p, xp, solver="daqp")      # the dense condensed H is what is measured
            qps = record(ctrl)
            r = run_loop(ctrl, x0, steps, w or _zero, v, np.random.default_rng(0),
                         diverge_at=2.0 if name.startswith("cubic S02") else np.inf)
            c = np.array([np.linalg.cond(q.H) for _, q in qps])
            cj = np.array([np.linalg.cond(jacobi(q.H)) for _, q in qps])
            row[kind] = (np.median(c), c.max(), np.median(cj), cj.max(), r["fallback"], r["steps_run"])
            if kind == "sim":
                row["nz"] = qps[0][0].nz
                if name in LONG:
                    for key, K in (("pre_origin", lqr_gain(p)), ("pre_riccati", "riccati")):
                        ps = [prestabilise(q, cnd, K)[0].H for cnd, q in qps]
                        pc = np.array([np.linalg.cond(H) for H in ps])
                        pj = np.array([np.linalg.cond(jacobi(H)) for H in ps])
                        row[key] = (np.median(pc), pc.max(), np.median(pj), pj.max())
        rows.append(row)
    return rows


def regulated(r, steps):
    """The paper reproduction's S02 criterion: never beyond |x| <= 2, tail RMS <= 0.3."""
    x = r["x"][:, 0]
    tail = x[-(steps // 4):]
    return bool(not r["diverged"] and np.all(np.isfinite(tail)) and np.sqrt(np.mean(tail ** 2)) <= ex1.REG_RMS)


#: the SQP variant of the structured path: at most 3 QPs per step, each re-linearised at the
#: previous one's solution, until a solution moves the nominal by at most 1e-3
SQP = (3, 1e-3)


def VARIANTS(problem):  # noqa: N802 (a table, computed per problem)
    """(label, K, solver, sqp) of the closed-loop comparison: K None is the plain condensing,
    solver "riccati" the structured path in generated C (host, double; equal to the Python
    ``solver="riccati"`` to 1e-6: tests/test_sqp_c.py), ``sqp`` its
    ``(sqp_iterations, sqp_tol)``."""
    return (("dense DAQP (solver='daqp')", None, "daqp", (1, 0.0)),
            ("solver='osqp'", None, "osqp", (1, 0.0)),
            ("pre-stabilised, K = LQR at the origin (DAQP)", lqr_gain(problem), "daqp", (1, 0.0)),
            ("pre-stabilised, K_i = TV-LQR along the nominal (DAQP)", "riccati", "daqp", (1, 0.0)),
            ("structured path, one QP per step (solver='riccati', the default for Ne + Nc >= 60)",
             None, "riccati", (1, 0.0)),
            (f"structured path, sqp_iterations={SQP[0]}, sqp_tol={SQP[1]:g}", None, "riccati", SQP))


def generated_controller(problem, x_prior, sqp, out):
    """The structured path's generated C (host, double) with ``sqp = (sqp_iterations,
    sqp_tol)``, built in ``out``: the same step as ``SimultaneousController(solver="riccati")``
    at a fraction of the Python reference's time."""
    g = rm.codegen.generate(problem, out, prefix="cnd_", x_prior=x_prior, qp_solver="riccati",
                            sqp_iterations=sqp[0], sqp_tol=sqp[1], verbose=False)
    return g.build()


def closed_loop_effect(seeds, steps_s02, steps_vdp):
    rows = []
    for name in LONG:
        p, x0, xp, w, v = cases()[name]
        steps = steps_s02 if name.startswith("cubic") else steps_vdp
        for variant, K, solver, sqp in VARIANTS(p):
            res = []
            t0 = time.perf_counter()
            gen = None
            if solver == "riccati":
                tmp = tempfile.TemporaryDirectory()
                gen = generated_controller(p, xp, sqp, Path(tmp.name) / "g")
            for seed in range(seeds):
                if gen is not None:
                    gen.reset(xp, None)
                    ctrl = gen
                else:
                    ctrl = rm.SimultaneousController(p, xp, solver=solver)
                if K is not None:   # after construction: reset() would build a new back end
                    ctrl.solver.backend = PrestabilisedBackend(ctrl.solver.cond, K)
                r = run_loop(ctrl, x0, steps, w, v, np.random.default_rng(seed),
                             diverge_at=2.0 if name.startswith("cubic") else 1e3)
                if K is not None and not (isinstance(ctrl.solver.backend, PrestabilisedBackend)
                                          and ctrl.solver.backend.conds):
                    raise RuntimeError("the pre-stabilised back end was not used")
                X = r["x"][1:]
                X = X[np.all(np.isfinite(X), axis=1)]
                res.append(dict(reg=regulated(r, steps) if name.startswith("cubic") else None,
                                mse=float(np.mean(X ** 2)), fb=r["fallback"],
                                div=r["diverged"], it=r["iterations"] / r["steps_run"],
                                qps=r["qps"] / r["steps_run"]))
            rows.append(dict(case=name, variant=variant, runs=seeds, steps=steps,
                             regulated=None if res[0]["reg"] is None else sum(x["reg"] for x in res),
                             diverged=sum(x["div"] for x in res),
                             mse=float(np.median([x["mse"] for x in res])),
                             fallback=sum(x["fb"] for x in res),
                             iters=float(np.mean([x["it"] for x in res])),
                             qps=float(np.mean([x["qps"] for x in res])),
                             wall=time.perf_counter() - t0))
    return rows


def _e(x):
    return f"{x:.1e}"


def format_cond(rows):
    lines = ["| case | nz | simultaneous cond(H) median / max | Jacobi D H D median / max | "
             "independent (both QPs) cond(H) median / max | Jacobi median / max |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        s, i = r["sim"], r["ind"]
        lines.append(f"| {r['case']} | {r['nz']} | {_e(s[0])} / {_e(s[1])} | {_e(s[2])} / {_e(s[3])} | "
                     f"{_e(i[0])} / {_e(i[1])} | {_e(i[2])} / {_e(i[3])} |")
    lines += ["", "Pre-stabilised condensing (`u_i = K_i (x_{k+i} - xbar_{k+i}) + v_i`) on the same QPs "
              "of the simultaneous loop:", "",
              "| case | gain | raw cond(H) median / max | pre-stabilised median / max | "
              "pre-stabilised + Jacobi median / max |", "|---|---|---|---|---|"]
    for r in rows:
        for key, lab in (("pre_origin", "LQR at the origin"), ("pre_riccati", "TV-LQR along the nominal")):
            if key in r:
                s, q = r["sim"], r[key]
                lines.append(f"| {r['case']} | {lab} | {_e(s[0])} / {_e(s[1])} | {_e(q[0])} / {_e(q[1])} | "
                             f"{_e(q[2])} / {_e(q[3])} |")
    return "\n".join(lines)


def format_effect(rows):
    lines = ["| case | variant | runs x steps | regulated (S02 criterion) | diverged | median MSE | "
             "non-ok steps | QPs / step | QP iterations / step |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        reg = "" if r["regulated"] is None else f"{r['regulated']}/{r['runs']}"
        lines.append(f"| {r['case']} | {r['variant']} | {r['runs']} x {r['steps']} | {reg} | "
                     f"{r['diverged']} | {r['mse']:.4f} | {r['fallback']} | {r['qps']:.2f} | "
                     f"{r['iters']:.2f} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100, help="closed-loop steps of the cond table")
    ap.add_argument("--seeds", type=int, default=12, help="runs per variant of the closed-loop effect")
    ap.add_argument("--md", default=None, help="page to write the tables into (between markers)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    text = (f"cond(H) over one closed loop of {args.steps} steps per case (seed 0):\n\n"
            + format_cond(cond_table(args.steps))
            + f"\n\nClosed-loop effect, {args.seeds} seeds per variant (run i: seed i, same for both):\n\n"
            + format_effect(closed_loop_effect(args.seeds, 200, 100))
            + f"\n\n({time.perf_counter() - t0:.0f} s, `python benchmarks/conditioning.py"
            + (f" --steps {args.steps}" if args.steps != 100 else "")
            + (f" --seeds {args.seeds}" if args.seeds != 12 else "") + "`)")
    print(text)
    if args.md:
        page = Path(args.md).read_text()
        a, b = "<!-- conditioning:begin -->", "<!-- conditioning:end -->"
        if a not in page or b not in page:
            raise SystemExit(f"{args.md} has no {a} ... {b} markers")
        head, rest = page.split(a, 1)
        Path(args.md).write_text(head + a + "\n" + text + "\n" + b + rest.split(b, 1)[1])


if __name__ == "__main__":
    main()
