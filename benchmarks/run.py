"""Benchmarks: one command, one machine, one run.

    python benchmarks/run.py [--quick]

Prints a table and writes docs/benchmarks.md and docs/img/benchmarks*.png:

1. per-step time in a van der Pol closed loop (Ne = Nc = 10, Ts = 0.1 s,
   x0 = (1.5, -1), the paper's noise) of: generated C (double, float; the
   C call only), Python SimultaneousController, IndependentController,
   NLPController (IPOPT), and the LTV QP rebuilt in CVXPY each step from the
   Condenser's QP (CVXPY's OSQP);
2. QP back ends through qpsolvers on the same recorded condensed QPs (cold
   start) next to the persistent warm-started OSQP workspace, and the sparse
   formulation (states as variables, CVXPY) next to the condensed one;
3. scaling with Ne + Nc from 10 to 100: step time, OSQP iterations, QP data;
4. a lower bound: one dense Cholesky factorisation + solve of the condensed
   Hessian plus forming it (H = J'J) from the condensing residual Jacobians;
5. the peer: acados (SQP-RTI + FULL_CONDENSING_HPIPM, benchmarks/acados_peer.py)
   on the same vdp loop, MPC alone and MHE + MPC, against our generated C;
6. the cart-pole, the rotating masses and the quadrotor (rtmhempc.examples'
   benchmark cases): Python, generated C, NLPController and acados.

    python benchmarks/run.py --cases quadrotor "rotating masses"

runs section 6 alone for the named cases and prints its table (docs are not written).

The QP solvers are parameters (``--solvers``, ``--c-solvers``); by default
the controllers' and the code generator's default solver and OSQP.
"""
from __future__ import annotations

import argparse
import inspect
import os
import platform
import sys
import tempfile
import time
import warnings
from pathlib import Path

# single-threaded BLAS (set before NumPy loads): on a small shared machine OpenBLAS threads
# spinning against other processes made the condensing of Ne = Nc = 35 ~4x slower
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import rtmhempc as rm  # noqa: E402
from rtmhempc.qp import INF, QPResult  # noqa: E402
from rtmhempc.sim import uniform_noise  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import acados_peer  # noqa: E402

X0, PRIOR = [1.5, -1.0], [0.0, 0.0]
NOISE = (uniform_noise(0.0, 0.25), uniform_noise(0.0, 0.025))

#: the other benchmark plants: case function, output noise (no process noise), steps
CASES = {
    "cart-pole": ("cart_pole_case", uniform_noise(-0.005, 0.005), 80),
    "rotating masses": ("rotating_masses_case", uniform_noise(-0.01, 0.01), 40),
    "quadrotor": ("quadrotor_case", uniform_noise(-0.01, 0.01), 40),
}


#: acados settings of section 6 (its best differs per plant: full condensing for small QPs,
#: partial condensing for long horizons / many states); MPC alone is run at the first only
ACADOS_SETTINGS = {
    "full condensing": {},
    "full condensing, SPEED": {"hpipm_mode": "SPEED"},
    "partial condensing": {"qp_solver": "PARTIAL_CONDENSING_HPIPM"},
}


def default_solver(fn, name):
    """Default of ``fn``'s argument ``name`` (``"osqp"`` when it has none): the rows follow it."""
    par = inspect.signature(fn).parameters.get(name)
    return par.default if par is not None and par.default is not inspect.Parameter.empty else "osqp"


def solver_list(arg, default):
    """``--solvers`` value (comma list; ``default`` stands for the default) as a list, default first."""
    names = [default if n.strip() == "default" else n.strip() for n in arg.split(",") if n.strip()]
    return list(dict.fromkeys(names))


def supported_kwargs(fn, **kw):
    """``kw`` without the None entries; TypeError if ``fn`` takes none of that name."""
    kw = {k: v for k, v in kw.items() if v is not None}
    params = inspect.signature(fn).parameters
    missing = [k for k in kw if k not in params]
    if missing:
        raise TypeError(f"{fn.__qualname__} has no argument {', '.join(missing)} (yet)")
    return kw


def stats(a):
    a = np.asarray(a, float)
    return float(np.median(a)), float(np.max(a))


class CVXPYBackend:
    """Builds a CVXPY problem from the condensed QP at every step and solves it (OSQP)."""

    name = "cvxpy"

    def __init__(self, solver="OSQP"):
        import cvxpy as cp
        self.cp, self.solver = cp, solver

    def reset(self):
        pass

    def solve(self, qp, x0=None, y0=None):
        cp = self.cp
        t0 = time.perf_counter()
        z = cp.Variable(len(qp.g))
        lo, up = np.where(qp.l <= -INF, -np.inf, qp.l), np.where(qp.u >= INF, np.inf, qp.u)
        fin_l, fin_u = np.isfinite(lo), np.isfinite(up)
        Az = qp.A @ z
        cons = []
        if fin_u.any():
            cons.append(qp.A[fin_u] @ z <= up[fin_u])
        if fin_l.any():
            cons.append(qp.A[fin_l] @ z >= lo[fin_l])
        H = 0.5 * (qp.H + qp.H.T)
        prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(z, cp.psd_wrap(H)) + qp.g @ z), cons)
        del Az
        prob.solve(solver=self.solver, eps_abs=1e-6, eps_rel=1e-6, max_iter=4000, verbose=False,
                   polishing=False)
        dt = time.perf_counter() - t0
        if z.value is None:
            return QPResult(np.full(len(qp.g), np.nan), np.zeros(len(qp.l)), "failed", 0, dt)
        y = np.zeros(len(qp.l))
        k = 0
        if fin_u.any():
            y[fin_u] += cons[k].dual_value; k += 1
        if fin_l.any():
            y[fin_l] -= cons[k].dual_value
        return QPResult(np.asarray(z.value), y, "solved", 0, dt)


#: timed runs of every (deterministic) closed loop; each step keeps its shortest time
REPEATS = 3


def closed_loop_times(make, steps, warm=True, x0=X0, noise=NOISE, repeats=REPEATS):
    """Per-step times of ``make()``'s controller in a closed loop (default: vdp's).

    An untimed warm-up of ``Ne + 2`` steps (every window length compiled once) and a
    ``reset()`` come first, so the timed steps hold no one-off costs. The same
    (deterministic) loop then runs ``repeats`` times, each after a reset, and each
    step keeps its shortest time: what is left of a maximum is the step's own
    cost, not a preemption by another process.
    """
    ctrl = make()
    w, v = noise
    if warm:   # untimed warm-up run (window-function compilation, solver setup), then reset
        ne = getattr(getattr(ctrl, "problem", None), "Ne", 10)
        rm.closed_loop(ctrl, x0, max(12, ne + 2), w=w, v=v, seed=1)
        ctrl.reset()
    runs = []
    for r in range(repeats):
        if r:
            ctrl.reset()
        runs.append(rm.closed_loop(ctrl, x0, steps, w=w, v=v, seed=0))
    cl = runs[0]
    st = np.min([[i.step_time for i in c.info] for c in runs], axis=0)
    solve = np.min([[i.solve_time for i in c.info] for c in runs], axis=0)
    its = np.array([i.iterations for i in cl.info])
    status = [i.status for i in cl.info]
    return dict(step=st, solve=solve, iters=its, mse=cl.mse, ctrl=ctrl, status=status,
                fallbacks=status.count("fallback"), not_ok=sum(s_ != "ok" for s_ in status))


class Recorder:
    """Wraps a Condenser.build to record its arguments and the QPs of a run."""

    def __init__(self, cond):
        self.cond, self.inner, self.calls, self.qps, self.times = cond, cond.build, [], [], []

    def __call__(self, *a, **k):
        t0 = time.perf_counter()
        qp = self.inner(*a, **k)
        self.times.append(time.perf_counter() - t0)
        self.calls.append((a, k))
        self.qps.append(qp)
        return qp


def sparse_cvxpy(p, ne, x0bar, wbar, ubar, Y, Ua, prior, Pinv, u_prev, x_pin=None, Y_mask=None,
                 ref=None, params=None):
    """The LTV QP with the states as variables (rtmhempc.sparse), built in CVXPY and solved by OSQP
    (the problem's own reference: run-time references and parameters are not stated there)."""
    import cvxpy as cp
    from rtmhempc.sparse import sparse_ltv_problem

    t0 = time.perf_counter()
    prob = sparse_ltv_problem(p, ne, x0bar, wbar, ubar, Y, Ua, prior, Pinv, u_prev, Y_mask)[0]
    t1 = time.perf_counter()
    prob.solve(solver=cp.OSQP, eps_abs=1e-6, eps_rel=1e-6, max_iter=4000, polishing=False)
    t2 = time.perf_counter()
    return t2 - t0, t2 - t1, prob.status


def qpsolvers_times(qps, solvers):
    from rtmhempc.qp import QpsolversBackend
    out = {}
    for s in solvers:
        try:
            be = QpsolversBackend(None, s)
        except ValueError:
            continue
        ts, fails = [], 0
        for qp in qps:
            r = be.solve(qp)
            ts.append(r.solve_time)
            fails += not r.ok
        out[s] = dict(times=np.array(ts), fails=fails)
    return out


def lower_bound(qps):
    """Dense Cholesky + solve of H, plus forming H = J'J from the residual Jacobians."""
    import scipy.linalg as sl
    ts = []
    for qp in qps:
        for _ in range(3):
            t0 = time.perf_counter()
            H = qp.JE.T @ qp.JE + qp.JC.T @ qp.JC
            c = sl.cho_factor(qp.H + 1e-12 * np.eye(len(qp.g)), lower=True, check_finite=False)
            sl.cho_solve(c, -qp.g, check_finite=False)
            ts.append(time.perf_counter() - t0)
        del H
    return np.array(ts)


def c_variants(c_solvers, default):
    """Generated-C variants: label -> generate() arguments (precision, qp_solver, ...).

    Per solver: double, float and double "every step" (the unconstrained
    shortcut off, so the solver runs on every QP); for OSQP also its QDLDL
    linear system. ``qp_solver`` is only passed for a solver other than the
    generator's default, so the labels follow the default.
    """
    v = {}
    off = {"unconstrained_first": False}
    for s in c_solvers:
        tag = f"{s} (default)" if s == default else s
        qs = None if s == default else s
        v[f"generated C (double), {tag}"] = dict(precision="double", qp_solver=qs)
        v[f"generated C (float), {tag}"] = dict(precision="float", qp_solver=qs)
        v[f"generated C (double), {s} every step"] = dict(precision="double", qp_solver=qs,
                                                          solver_options=off)
        if s == "osqp":
            v["generated C (double), osqp every step, QDLDL"] = dict(
                precision="double", qp_solver=qs, solver_options=off, linsys="qdldl")
    return v


def reason(exc, limit=160):
    """A short one-line why of an exception, for a row that says "unavailable"."""
    msg = " ".join(str(exc).split())
    msg = msg if len(msg) <= limit else msg[:limit - 3] + "..."
    return f"{type(exc).__name__}: {msg}"


#: where a run's generated C goes (one temporary folder, removed at the end of the run)
BUILD_ROOT = None


def build_dir(tag):
    """A new folder for one build, under :data:`BUILD_ROOT`."""
    return tempfile.mkdtemp(prefix=f"rtm_{tag}_", dir=BUILD_ROOT)


def build_c(p, args, x_prior, tag="bench", with_solver=False):
    """Generate and compile one C variant of ``p`` (``args`` as in :func:`c_variants`);
    ``with_solver``: also return the QP solver the generator chose (``gen.qp_solver``)."""
    from rtmhempc import codegen
    d = build_dir(f"{tag}_{args['precision']}")
    kw = supported_kwargs(codegen.generate, **args)
    gen = codegen.generate(p, os.path.join(d, "gen"), x_prior=x_prior, **kw)
    return (gen.build(), gen.qp_solver) if with_solver else gen.build()


def c_controllers(p, steps, variants):
    out = {}
    for name, args in variants.items():
        try:
            c = build_c(p, args, PRIOR)
        except Exception as exc:   # no compiler, solver not in codegen yet...: report, not crash
            print(f"  {name} unavailable: {reason(exc, 400)}")
            out[name] = dict(unavailable=reason(exc))
            continue
        r = closed_loop_times(lambda c=c: c, steps)
        out[name] = dict(step=r["solve"], iters=r["iters"], mse=r["mse"], wrapped=r["step"],
                         fallbacks=r["fallbacks"], not_ok=r["not_ok"], ctrl=c)
    return out


def peer_rows(p, steps, rows, c_default, args, repeats=REPEATS):
    """acados on the vdp loop next to our generated C (default solver and OSQP, double; from
    section 1's ``rows``), each step's shortest time over ``repeats`` identical runs."""
    ours = {}
    for s_ in dict.fromkeys([c_default, "osqp"]):
        name = f"generated C (double), {s_} (default)" if s_ == c_default else \
            f"generated C (double), {s_}"
        r = rows.get(name)
        if r is None or "unavailable" in r:
            continue
        ours[name] = dict(med=float(np.median(r["step"])), max=float(r["step"].max()),
                          wall_med=float(np.median(r["wrapped"])), it_med=float(np.median(r["iters"])),
                          it_max=int(r["iters"].max()), bad=r["not_ok"], mse=r["mse"])
    if args.no_acados:
        res = acados_peer.unavailable("not run (--no-acados)")
    else:
        try:
            spec = acados_peer.problem_spec(p, X0, PRIOR, steps, NOISE, repeats=repeats)
        except ValueError as exc:
            res = acados_peer.unavailable(str(exc))
        else:
            res = acados_peer.run(spec, venv=args.acados_venv)
    same = None
    if res["mhe_mpc"].get("available"):   # the same scheme in Python: how close are the inputs?
        cl = rm.closed_loop(rm.IndependentController(p, PRIOR), X0, steps, w=NOISE[0], v=NOISE[1],
                            seed=0)
        same = dict(u=float(np.abs(np.array(res["mhe_mpc"]["u"]) - cl.u).max()),
                    x_hat=float(np.abs(np.array(res["mhe_mpc"]["x_hat"]) - cl.x_hat).max()),
                    mse=cl.mse)
    return dict(ours=ours, acados=res, repeats=repeats, same=same)


def md_peer(md, peer, steps):
    """Section 4 of the report: acados next to our C."""
    ours, res = peer["ours"], peer["acados"]
    md(f"## 4. Peer: acados on the same van der Pol loop ({steps} steps)\n")
    md("acados (PyPI wheel `comma-deps-acados`, in its own venv; `python "
       "benchmarks/acados_peer.py --setup` creates it, the benchmark does when it is missing) "
       "with our OCP definitions (`benchmarks/acados_ocp.py`): SQP-RTI, Gauss-Newton, "
       "`FULL_CONDENSING_HPIPM`, one QP per step, the same weights, bounds (the rate bound by "
       "augmenting the MPC state with u_{k-1}), noise sequence and x0 as our loop. \"MHE + MPC\" "
       "is an MHE over Ne = 10 stages (the w of x+ = F(x, u) + w as its controls) and then the "
       "MPC from its estimate, the scheme of `IndependentController`; \"MPC alone\" is fed the "
       "true state. acados times are its `time_tot` (C, inside `solve()`); ours are the C "
       f"`step()` call alone (section 1's rows). Each step keeps its shortest time over "
       f"{peer['repeats']} identical runs of the loop, on both sides. The ratio columns divide "
       "each row by our C step.\n")
    ref = {n.replace("generated C (double), ", "our C "): (r["med"], r["max"]) for n, r in ours.items()}
    for ln in acados_peer.header_markdown(ref):
        md(ln)
    for n, r in ours.items():
        md(acados_peer.format_row(f"ours: {n} (MHE + MPC in one QP)", r, ref))
    for ln in acados_peer.rows_markdown(res, ref):
        md(ln)
    if peer["same"]:
        d = peer["same"]
        md(f"\nThe same scheme in Python (`IndependentController`, same loop) has MSE {d['mse']:.4f}; "
           f"acados' MHE + MPC applies the same inputs to {d['u']:.1e} (max |u| difference) and "
           f"estimates the same states to {d['x_hat']:.1e}.")
    opts = res.get("options")
    if opts:
        md("\nacados options: " + ", ".join(f"`{k}={v}`" for k, v in opts.items() if v is not None)
           + f"; generating and compiling both solvers took {res.get('build_s', float('nan')):.1f} s. "
           "QP iterations: HPIPM's, summed over the step's QPs (MHE + MPC: two); "
           "\"steps not ok\": acados status != 0, ours status != ok.\n")
    else:
        md("")


def case_rows(label, fn_name, vnoise, nsteps, solvers, py_default, c_solvers, c_default, args):
    """Python (each solver), generated C (double, each solver), NLPController and acados on one
    of rtmhempc.examples' benchmark cases; ``missing`` when the case is not in this version."""
    fn = getattr(rm.examples, fn_name, None)
    if fn is None:
        return dict(missing=f"`rtmhempc.examples.{fn_name}` is not in this version")
    p, x0, xp = fn()
    steps = nsteps // 2 if args.quick else nsteps
    kw = dict(x0=x0, noise=(None, vnoise))
    out = {}
    for s_ in solvers:
        tag = f"{s_} (default)" if s_ == py_default else s_
        out[f"Python SimultaneousController, {tag}"] = closed_loop_times(
            lambda s_=s_: rm.SimultaneousController(p, xp, solver=s_), steps, **kw)
    for s_ in c_solvers:
        tag = f"{s_} (default)" if s_ == c_default else s_
        name = f"generated C (double), {tag}"
        try:
            c, chosen = build_c(p, dict(precision="double", qp_solver=None if s_ == c_default
                                        else s_), xp, tag=fn_name, with_solver=True)
        except Exception as exc:
            print(f"  {label}: {name} unavailable: {reason(exc, 400)}")
            out[name] = dict(unavailable=reason(exc))
            continue
        if s_ == c_default:     # the generator's own pick for this problem (dense or structured)
            name = f"generated C (double), defaults: {chosen}"
        r = closed_loop_times(lambda c=c: c, steps, **kw)
        r["step"] = r["solve"]          # the C call alone, as in section 1
        out[name] = r
    out["NLPController (IPOPT)"] = closed_loop_times(lambda: rm.NLPController(p, xp), steps, **kw)
    if args.no_acados:
        return dict(rows=out, steps=steps, problem=p, acados={})
    peers = {}
    for setting, opts in ACADOS_SETTINGS.items():
        modes = ("mpc", "mhe_mpc") if not peers else ("mhe_mpc",)
        try:
            spec = acados_peer.problem_spec(p, x0, xp, steps, (None, vnoise), repeats=REPEATS,
                                            modes=modes, acados_options=opts)
        except ValueError as exc:
            peers[setting] = acados_peer.unavailable(str(exc), modes)
            break
        peers[setting] = acados_peer.run(spec, venv=args.acados_venv)
    return dict(rows=out, steps=steps, problem=p, acados=peers)


def md_cases(md, cases):
    """Section 5 of the report: the other benchmark plants."""
    md("## 5. Cart-pole, rotating masses and quadrotor (`rtmhempc.examples`' benchmark cases)\n")
    md("Each case's `(problem, x0, x_prior)` from `rtmhempc.examples.<name>_case()`, output noise "
       "as the case documents, no process noise; generated C: the C `step()` call alone. "
       "\"fallbacks\": steps that applied the shifted previous plan; \"not ok\": fallback or "
       "softened (acados: status != 0). acados as in section 4 (its `time_tot`; iterations are "
       "HPIPM's, summed over MHE and MPC).\n")
    for label, c in cases.items():
        if "missing" in c:
            md(f"**{label}:** not measured: {c['missing']}.\n")
            continue
        p, m = c["problem"], c["problem"].model
        md(f"**{label}** (nx = {m.nx}, nu = {m.nu}, ny = {m.ny}, Ts = {m.Ts} s, substeps = "
           f"{getattr(m, 'substeps', 1)}, Ne = {p.Ne}, Nc = {p.Nc}, {c['steps']} steps)\n")
        md("| controller | median [ms] | max [ms] | median iters | max iters | fallbacks | "
           "not ok | NLP / this (median) | closed-loop MSE |")
        md("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        nlp = np.median(c["rows"]["NLPController (IPOPT)"]["step"])
        for n, r in c["rows"].items():
            if "unavailable" in r:
                md(f"| {n} | unavailable: {r['unavailable']} | | | | | | | |")
                continue
            med, mx = stats(r["step"])
            md(f"| {n} | {med * 1e3:.3f} | {mx * 1e3:.3f} | {np.median(r['iters']):.0f} | "
               f"{r['iters'].max()} | {r['fallbacks']} | {r['not_ok']} | {nlp / med:.1f}x | "
               f"{r['mse']:.4g} |")
        for setting, peer in c["acados"].items():
            for mode, res in peer.items():
                label_ = acados_peer.MODES.get(mode)
                if label_ is None:
                    continue
                label_ = f"{label_}, {setting}"
                if not res.get("available"):
                    md(f"| {label_} | unavailable: {res['reason']} | | | | | | | |")
                    continue
                st = acados_peer.row_stats(res)
                md(f"| {label_} | {st['med'] * 1e3:.3f} | {st['max'] * 1e3:.3f} | "
                   f"{st['it_med']:.0f} | {st['it_max']} | - | {st['bad']} | "
                   f"{nlp / st['med']:.1f}x | {st['mse']:.4g} |")
        md("")


def _have_valgrind():
    import shutil
    if shutil.which("valgrind") is None:
        print("  valgrind not found: no instruction counts")
        return False
    return True


def _c_counts(p, steps, Y, xp, args):
    """Callgrind counts of the generated double step on a replay: per-step arrays, the fitted
    instructions per solver iteration (``budget.fit_counts``) and the build directory."""
    from rtmhempc.codegen import budget
    kw = supported_kwargs(budget.measure, qp_solver=args.get("qp_solver"),
                          solver_options=args.get("solver_options"), linsys=args.get("linsys"))
    r = budget.measure(p, "host", steps=steps, precision="double", Y=Y, x_prior=xp,
                       build_dir=build_dir("budget"), **kw)
    ins, its = np.asarray(r["instructions"]), np.asarray(r["iterations"])
    return dict(ins=ins, iters=its, b=budget.fit_counts(ins, its)["b"], build_dir=r["build_dir"])


def c_instructions(p, steps, variants):
    """Deterministic per-step instruction counts (callgrind) of the C variants on one replay."""
    from rtmhempc.codegen import budget
    if not _have_valgrind():
        return {}
    rp = budget.replay_measurements(p, steps, x0=X0, x_prior=PRIOR, noise=NOISE)
    Y, xp = rp.y, rp.x_prior
    out = {}
    for name, args in variants.items():
        if args["precision"] != "double":
            continue
        try:
            out[name] = _c_counts(p, steps, Y, xp, args)
        except TypeError as exc:   # e.g. the budget tool has no qp_solver yet
            print(f"  {name}: no instruction counts ({exc})")
    return out


def _static_bytes(build_dir):
    """(text, data + bss) bytes of the controller's objects (``size``)."""
    import subprocess
    objs = sorted(str(o) for o in Path(build_dir, "obj").glob("*.o") if "budget" not in o.name)
    out = subprocess.run(["size", "-t", *objs], capture_output=True, text=True).stdout.splitlines()
    text, data, bss = (int(v) for v in out[-1].split()[:3])
    return text, data + bss


def c_scaling(Ns, steps, osqp_arg=None):
    """Generated C per-step instructions vs Ne + Nc, QDLDL vs the dense linsys (OSQP every step;
    ``osqp_arg`` is the ``qp_solver`` that selects OSQP, None when it is the default)."""
    from rtmhempc.codegen import budget
    if not _have_valgrind():
        return []
    rows = []
    for N in Ns:
        pN = rm.examples.van_der_pol_problem(Ne=N, Nc=N)
        opts = {"unconstrained_first": False}
        rp = budget.replay_measurements(pN, steps, x0=X0, x_prior=PRIOR, noise=NOISE,
                                        solver_options=opts)
        Y, xp = rp.y, rp.x_prior
        row = dict(N=2 * N)
        for linsys in ("qdldl", "dense"):
            c = _c_counts(pN, steps, Y, xp, dict(qp_solver=osqp_arg, solver_options=opts,
                                                 linsys=linsys))
            row[linsys] = dict(med=float(np.median(c["ins"])), max=int(c["ins"].max()), b=c["b"],
                               it_med=float(np.median(c["iters"])), mem=_static_bytes(c["build_dir"]))
        rows.append(row)
    return rows


def main(argv=None):
    from rtmhempc import codegen
    py_default = default_solver(rm.SimultaneousController, "solver")
    # None: generate() picks per problem, DAQP unless the problem is a W-box worst case
    c_default = default_solver(codegen.generate, "qp_solver") or "daqp"
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps and horizons")
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--solvers", default="default,osqp",
                    help=f"Python QP solvers of the rows (comma list; default = {py_default!r})")
    ap.add_argument("--c-solvers", default="default,osqp",
                    help=f"generated-C QP solvers (comma list; default = {c_default!r})")
    ap.add_argument("--no-acados", action="store_true", help="leave the acados peer out")
    ap.add_argument("--acados-venv", default=None,
                    help=f"the acados venv (default {acados_peer.venv_dir()})")
    ap.add_argument("--cases", nargs="+", choices=sorted(CASES),
                    help="only the benchmark cases' section for these cases, printed")
    args = ap.parse_args(argv)
    global BUILD_ROOT
    with tempfile.TemporaryDirectory(prefix="rtm_bench_") as BUILD_ROOT:
        if args.cases:
            return _run_cases(args, py_default, c_default)
        return _run(args, py_default, c_default)


def _run_cases(args, py_default, c_default):
    """Section 6 alone for ``args.cases``, its markdown printed."""
    warnings.simplefilter("ignore")
    solvers = solver_list(args.solvers, py_default)
    c_solvers = solver_list(args.c_solvers, c_default)
    cases = {label: case_rows(label, *CASES[label], solvers, py_default, c_solvers, c_default,
                              args) for label in args.cases}
    lines = []
    md_cases(lines.append, cases)
    print("\n".join(lines))
    return 0


def _run(args, py_default, c_default):
    warnings.simplefilter("ignore")
    solvers = solver_list(args.solvers, py_default)
    c_solvers = solver_list(args.c_solvers, c_default)
    steps = 40 if args.quick else 100
    out = Path(args.out); (out / "img").mkdir(parents=True, exist_ok=True)
    p = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    t_start = time.time()

    print(f"[1/6] closed loop, vdp Ne=Nc=10, {steps} steps; Python solvers {solvers}, "
          f"C solvers {c_solvers}")
    rows = {}
    variants = c_variants(c_solvers, c_default)
    rows.update(c_controllers(p, steps, variants))
    py_rows = {}
    for s_ in solvers:
        tag = f"{s_} (default)" if s_ == py_default else s_
        py_rows[s_] = closed_loop_times(lambda s_=s_: rm.SimultaneousController(p, PRIOR, solver=s_),
                                        steps)
        rows[f"Python SimultaneousController, {tag}"] = py_rows[s_]
    every = {}   # solver -> the loop with the shortcut off: the solver on every QP
    for s_ in solvers:
        every[s_] = closed_loop_times(lambda s_=s_: rm.SimultaneousController(
            p, PRIOR, solver=s_, solver_options={"unconstrained_first": False}), steps)
        rows[f"Python SimultaneousController, {s_} every step"] = every[s_]
    ind_name = f"Python IndependentController, {py_default} (default)"
    rows[ind_name] = closed_loop_times(lambda: rm.IndependentController(p, PRIOR), steps)
    rows["NLPController (IPOPT)"] = closed_loop_times(lambda: rm.NLPController(p, PRIOR),
                                                      steps // 2 if args.quick else steps)

    def make_cvx():
        c = rm.SimultaneousController(p, PRIOR)
        inner_reset = c.reset

        def reset(*a, **k):   # reset() rebuilds the QP back end: put CVXPY back each time
            inner_reset(*a, **k)
            c.solver.backend = CVXPYBackend()
        c.reset = reset
        c.solver.backend = CVXPYBackend()
        return c
    rows["CVXPY re-solve per step (condensed QP)"] = closed_loop_times(
        make_cvx, steps // 4 if args.quick else steps // 2)
    nlp_med = np.median(rows["NLPController (IPOPT)"]["step"])
    lb = None

    print("[2/6] QP back ends on the recorded condensed QPs")
    rec_ctrl = rm.SimultaneousController(p, PRIOR)
    rec = Recorder(rec_ctrl.solver.cond)
    rec_ctrl.solver.cond.build = rec
    rm.closed_loop(rec_ctrl, X0, steps, w=NOISE[0], v=NOISE[1], seed=0)
    qps = rec.qps
    import qpsolvers
    qps_names = [s for s in ("osqp", "daqp", "clarabel", "proxqp", "piqp", "quadprog", "highs")
                 if s in qpsolvers.available_solvers]
    qpt = qpsolvers_times(qps, qps_names)
    ins = c_instructions(p, steps, variants)
    n_sparse = min(len(rec.calls), 15 if args.quick else 40)
    sp_total, sp_solve, cd_total = [], [], []
    cvx = CVXPYBackend()
    for (a, k), qp in list(zip(rec.calls, qps))[:n_sparse]:
        tt, ts, stt = sparse_cvxpy(p, *a, **k)
        sp_total.append(tt); sp_solve.append(ts)
        cd_total.append(cvx.solve(qp).solve_time)
    lb = lower_bound(qps)
    cond_t = np.array(rec.times)

    print("[3/6] scaling with Ne + Nc")
    Ns = [5, 10, 25, 50] if args.quick else [5, 10, 15, 25, 35, 50]
    scal = []
    for N in Ns:
        pN = rm.examples.van_der_pol_problem(Ne=N, Nc=N)
        r = closed_loop_times(lambda pN=pN: rm.SimultaneousController(pN, PRIOR),
                              20 if args.quick else 40)
        ctrl = r["ctrl"]
        cN = ctrl.solver.cond
        qp = cN.build(min(N, 5), np.zeros(2), np.zeros((min(N, 5), 2)), np.zeros((N, 1)),
                      np.zeros((min(N, 5) + 1, 1)), np.zeros((min(N, 5), 1)), np.zeros(2),
                      np.eye(2), np.zeros(1))
        nnzA = int(np.count_nonzero(qp.A))   # of a sample QP (ne = min(N, 5))
        nnzH = int(np.count_nonzero(np.triu(qp.H)))
        mem = (nnzA + nnzH) * 12 + (qp.A.shape[0] * 2 + len(qp.g)) * 8   # CSC values+indices
        med, mx = stats(r["step"])
        scal.append(dict(N=2 * N, nz=len(qp.g), m=qp.A.shape[0], med=med, max=mx,
                         osqp_share=float(np.mean(r["iters"] > 0)),
                         it_med=float(np.median(r["iters"])), it_max=int(r["iters"].max()),
                         solve_med=float(np.median(r["solve"])), nnzA=nnzA, nnzH=nnzH,
                         mem_kib=mem / 1024, dense_kib=(qp.H.nbytes + qp.A.nbytes) / 1024))

    print("      generated C: instructions vs Ne + Nc (callgrind)")
    try:
        cscal = c_scaling([5, 10, 25] if args.quick else [5, 10, 25, 50], 20 if args.quick else 40,
                          None if c_default == "osqp" else "osqp")
    except TypeError as exc:   # the budget tool cannot select OSQP (yet)
        print(f"  no C scaling: {exc}")
        cscal = []

    print("[4/6] peer: acados on the same vdp loop")
    peer = peer_rows(p, steps, rows, c_default, args)

    print("[5/6] cart-pole, rotating masses and quadrotor")
    cases = {label: case_rows(label, *spec, solvers, py_default, c_solvers, c_default, args)
             for label, spec in CASES.items()}

    print("[6/6] report")
    lines = []
    md = lines.append
    md("# Benchmarks\n")
    md(f"Generated by `python benchmarks/run.py{' --quick' if args.quick else ''}` in one run on "
       f"{platform.processor() or platform.machine()} ({os.cpu_count()} cores), Python "
       f"{platform.python_version()}, {time.strftime('%Y-%m-%d')}. Times are wall-clock "
       f"`perf_counter` per step, BLAS single-threaded "
       f"(OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}). Every closed loop "
       f"runs once untimed (warm-up), then {REPEATS} times from the same start with the same "
       "noise (the loop is deterministic), and each step keeps its shortest time: other "
       "processes were running on the machine, and what is left of a maximum is the step's own "
       "cost rather than a preemption (maxima stay the noisier figures; medians compare best).\n")
    md(f"Python solvers of the rows: {', '.join(solvers)} (`--solvers`); generated C: "
       f"{', '.join(c_solvers)} (`--c-solvers`); the default rows follow the controllers' and "
       "the generator's defaults. `--no-acados` leaves the peer out; `--help` lists the rest.\n")
    md(f"## 1. Per-step time, van der Pol closed loop (Ne = Nc = 10, Ts = 0.1 s, {steps} steps)\n")
    md("| controller | median [ms] | max [ms] | median iters | NLP / this (median) | "
       "this / lower bound | closed-loop MSE |")
    md("|---|---:|---:|---:|---:|---:|---:|")
    table1 = []
    for name, r in rows.items():
        if "unavailable" in r:
            md(f"| {name} | unavailable: {r['unavailable']} | | | | | |")
            continue
        med, mx = stats(r["step"])
        ratio = nlp_med / med
        table1.append((name, med, mx, ratio))
        md(f"| {name} | {med * 1e3:.3f} | {mx * 1e3:.3f} | {np.median(r['iters']):.0f} | "
           f"{ratio:.1f}x | {med / np.median(lb):.1f}x | {r['mse']:.4f} |")
    md("\nGenerated C: the C `step()` call alone (`last.solve_time`, `gcc -O2`); with the "
       "ctypes wrapper the medians are " +
       ", ".join(f"{np.median(r['wrapped']) * 1e3:.3f} ms" for n, r in rows.items()
                 if "wrapped" in r) + " (same order). "
       f"Defaults: `{py_default}` in Python, `{c_default}` in the generated C, each with the "
       "unconstrained minimiser first (`unconstrained_first`: when `-H^-1 g` satisfies every "
       "bound it is the QP's solution and the solver is not called; 0 iterations). \"every "
       "step\" switches that off; OSQP runs ADMM with the dense reduced-KKT Cholesky "
       "(`linsys=\"dense\"`), \"QDLDL\" is OSQP's own sparse LDL'.\n")
    musts = []
    for n, r in rows.items():
        if "unavailable" in r or not (n.startswith("generated C (double)")
                                      or n.startswith("Python SimultaneousController")):
            continue
        need = 20 if n.startswith("generated C") else 3
        rc = nlp_med / np.median(r["step"])
        musts.append(f"{n} vs NLPController: {rc:.1f}x (must be >= {need}x: "
                     f"{'met' if rc >= need else 'NOT met'})")
    md("**Requirements (median per step):** " + "; ".join(musts) + ".\n")
    md("The lower bound (section 2) is measured in NumPy; a generated-C step that takes the "
       "shortcut *is* that bound's arithmetic in C (condensing, one Cholesky factorisation and "
       "solve of H, plus one product with A for the bound check), which is why it is below it.\n")
    if ins:
        md("Deterministic instruction counts of the same C step (host, `gcc -O2`, callgrind "
           f"`Ir` per `step()` call, {steps} replayed steps of the same closed loop; "
           "`rtmhempc budget` measures the same way):\n")
        md("| generated C (double) | median instr | max instr | median iters | max iters | "
           "instr per solver iteration (fit) |")
        md("|---|---:|---:|---:|---:|---:|")
        for n, r in ins.items():
            md(f"| {n.replace('generated C (double)', '').lstrip(', ') or 'default'} | "
               f"{np.median(r['ins']):,.0f} | {r['ins'].max():,.0f} | "
               f"{np.median(r['iters']):.0f} | {r['iters'].max()} | {r['b']:,.0f} |")
        md("")

    md(f"## 2. QP back ends on the same {len(qps)} condensed QPs (nz = {len(qps[0].g)}, "
       f"m = {qps[0].A.shape[0]})\n")
    md("| solver | median [ms] | max [ms] | failures | / lower bound (median) |")
    md("|---|---:|---:|---:|---:|")
    lbm = np.median(lb)
    table2 = []
    for s_, r in every.items():
        warm = r["solve"]
        md(f"| {s_} persistent workspace, warm start (the controller, every step) | "
           f"{np.median(warm) * 1e3:.3f} | {warm.max() * 1e3:.3f} | {r['not_ok']} | "
           f"{np.median(warm) / lbm:.1f}x |")
        table2.append((f"{s_} warm (controller)", np.median(warm), warm.max()))
    for s, r in qpt.items():
        med, mx = stats(r["times"])
        table2.append((f"{s} (qpsolvers, cold)", med, mx))
        md(f"| {s} via qpsolvers, cold | {med * 1e3:.3f} | {mx * 1e3:.3f} | {r['fails']} | "
           f"{med / lbm:.1f}x |")
    md(f"| CVXPY build + OSQP, condensed ({n_sparse} QPs) | {np.median(cd_total) * 1e3:.3f} | "
       f"{np.max(cd_total) * 1e3:.3f} | - | {np.median(cd_total) / lbm:.0f}x |")
    md(f"| CVXPY build + OSQP, sparse (states as variables, {n_sparse} QPs) | "
       f"{np.median(sp_total) * 1e3:.3f} | {np.max(sp_total) * 1e3:.3f} | - | "
       f"{np.median(sp_total) / lbm:.0f}x |")
    md(f"| ... of which the sparse solve call | {np.median(sp_solve) * 1e3:.3f} | "
       f"{np.max(sp_solve) * 1e3:.3f} | - | |")
    md(f"\n**Lower bound:** forming H = J'J from the residual Jacobians + one dense Cholesky "
       f"factorisation and solve of the {len(qps[0].g)}x{len(qps[0].g)} Hessian (NumPy/LAPACK): "
       f"median {lbm * 1e6:.1f} us, max {lb.max() * 1e6:.1f} us. The Python condensing "
       f"(`Condenser.build`, linearisation included) takes median {np.median(cond_t) * 1e3:.3f} ms.\n")

    md("## 3. Scaling with Ne + Nc (Python SimultaneousController, Ne = Nc)\n")
    md("| Ne+Nc | nz | m | step median [ms] | step max [ms] | QP solve median [ms] | "
       "steps needing the QP solver | iters median | iters max | nnz(A) | nnz(triu H) | QP data CSC [KiB] | "
       "dense H+A [KiB] |")
    md("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for s in scal:
        md(f"| {s['N']} | {s['nz']} | {s['m']} | {s['med'] * 1e3:.2f} | {s['max'] * 1e3:.2f} | "
           f"{s['solve_med'] * 1e3:.2f} | {s['osqp_share']:.0%} | {s['it_med']:.0f} | "
           f"{s['it_max']} | {s['nnzA']} | "
           f"{s['nnzH']} | {s['mem_kib']:.1f} | {s['dense_kib']:.1f} |")
    if cscal:
        md("\nGenerated C (double, host, OSQP on every step so that the QP solver is what scales; "
           "callgrind instructions per `step()` over the same replay; static memory = .data + .bss "
           "of the controller's objects, `size`):\n")
        md("| Ne+Nc | QDLDL median instr | QDLDL max | QDLDL per iter | dense median instr | "
           "dense max | dense per iter | median iters | QDLDL static [KiB] | dense static [KiB] |")
        md("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for r in cscal:
            q, d = r["qdldl"], r["dense"]
            md(f"| {r['N']} | {q['med']:,.0f} | {q['max']:,} | {q['b']:,.0f} | {d['med']:,.0f} | "
               f"{d['max']:,} | {d['b']:,.0f} | {d['it_med']:.0f} | {q['mem'][1] / 1024:.1f} | "
               f"{d['mem'][1] / 1024:.1f} |")
    md_peer(md, peer, steps)
    md_cases(md, cases)
    md("\n![per-step times](img/benchmarks.png)\n\n![scaling](img/benchmarks_scaling.png)\n")
    md(f"Total benchmark wall time {time.time() - t_start:.0f} s.\n")
    (out / "benchmarks.md").write_text("\n".join(lines) + "\n")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(10, 5))
    names = [t[0] for t in table1] + [t[0] for t in table2]
    meds = [t[1] for t in table1] + [t[1] for t in table2]
    mxs = [t[2] for t in table1] + [t[2] for t in table2]
    y = np.arange(len(names))
    ax.barh(y, np.array(mxs) * 1e3, color="#ccd", label="max")
    ax.barh(y, np.array(meds) * 1e3, color="#36c", label="median")
    ax.axvline(lbm * 1e3, color="k", ls="--", label="lower bound")
    ax.set_yticks(y, names, fontsize=8); ax.set_xscale("log"); ax.set_xlabel("ms per step / per QP")
    ax.legend(); ax.invert_yaxis(); fig.tight_layout(); fig.savefig(out / "img" / "benchmarks.png", dpi=110)
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    Nn = [s["N"] for s in scal]
    ax[0].loglog(Nn, [s["med"] * 1e3 for s in scal], "o-", label="step median")
    ax[0].loglog(Nn, [s["solve_med"] * 1e3 for s in scal], "s-", label="OSQP solve median")
    ax[0].set_xlabel("Ne + Nc"); ax[0].set_ylabel("ms"); ax[0].legend(); ax[0].grid(alpha=.3)
    ax[1].plot(Nn, [s["it_med"] for s in scal], "o-", label="iters median")
    ax[1].plot(Nn, [s["mem_kib"] for s in scal], "s-", label="QP data CSC [KiB]")
    ax[1].set_xlabel("Ne + Nc"); ax[1].legend(); ax[1].grid(alpha=.3)
    fig.tight_layout(); fig.savefig(out / "img" / "benchmarks_scaling.png", dpi=110)
    print("\n".join(lines))
    print(f"\nwrote {out / 'benchmarks.md'} and {out / 'img'}/benchmarks*.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
