"""acados as the peer of the benchmarks: its venv, the problem handed to it, its rows.

    python benchmarks/acados_peer.py --setup      # create the venv and install acados (once)
    python benchmarks/acados_peer.py --check      # say whether the peer can run, and why not

acados comes from the PyPI wheel ``comma-deps-acados`` (its shared libraries,
headers, Python interface and template renderer) installed in a venv of its
own, by default ``~/.cache/rtmhempc/acados-venv`` (``RTMHEMPC_ACADOS_VENV``
overrides it): the wheel vendors a CasADi that must not replace ours. The
acados side (``benchmarks/acados_ocp.py``, our OCP definitions) runs as a
subprocess in that venv and writes JSON; this module builds its input from a
``Problem`` (the model's discrete map and output as CasADi instruction tapes,
the noise sequences of the closed loop) and turns the JSON into rows. When
acados cannot be installed or run, :func:`run` returns the reason instead of
raising, and the rows say so.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
WORKER = HERE / "acados_ocp.py"
PACKAGE = "comma-deps-acados"
DEFAULT_VENV = Path.home() / ".cache" / "rtmhempc" / "acados-venv"

#: closed-loop modes the worker knows, and their row labels
MODES = {"mpc": "acados MPC alone (true state)", "mhe_mpc": "acados MHE + MPC"}


def venv_dir():
    """The acados venv: ``RTMHEMPC_ACADOS_VENV`` or ``~/.cache/rtmhempc/acados-venv``."""
    return Path(os.environ.get("RTMHEMPC_ACADOS_VENV", DEFAULT_VENV))


def _venv_python(venv):
    return Path(venv) / "bin" / "python"


def _site_packages(py):
    """The venv's site-packages (asked from its interpreter)."""
    out = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                         capture_output=True, text=True, timeout=60)
    if out.returncode:
        raise RuntimeError(out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "no site")
    return Path(out.stdout.strip())


def acados_env(site):
    """Environment the wheel's interface needs (its libraries have no rpath to each other)."""
    inst = Path(site) / "acados" / "install"
    env = dict(os.environ)
    env.update(ACADOS_SOURCE_DIR=str(inst),
               ACADOS_PYTHON_INTERFACE_PATH=str(Path(site) / "acados" / "acados_template"),
               TERA_PATH=str(inst / "bin" / "t_renderer"),
               LD_LIBRARY_PATH=os.pathsep.join(filter(None, [str(inst / "lib"),
                                                            env.get("LD_LIBRARY_PATH")])),
               OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    return env


def _tail(text, n=3):
    lines = [ln for ln in (text or "").strip().splitlines() if ln.strip()]
    return " | ".join(lines[-n:]) if lines else "no output"


def setup(venv=None, timeout=900):
    """Create the venv and ``pip install comma-deps-acados`` into it (idempotent).

    Returns
    -------
    (ok, reason) : (bool, str)
        ``reason`` says what failed when ``ok`` is False.
    """
    venv = Path(venv or venv_dir())
    py = _venv_python(venv)
    try:
        if not py.exists():
            venv.parent.mkdir(parents=True, exist_ok=True)
            r = subprocess.run([sys.executable, "-m", "venv", str(venv)], capture_output=True,
                               text=True, timeout=timeout)
            if r.returncode:
                return False, f"python -m venv {venv} failed: {_tail(r.stderr)}"
        r = subprocess.run([str(py), "-m", "pip", "install", "-q", PACKAGE], capture_output=True,
                           text=True, timeout=timeout)
        if r.returncode:
            return False, f"pip install {PACKAGE} failed: {_tail(r.stderr)}"
    except (OSError, subprocess.SubprocessError) as exc:
        return False, f"{type(exc).__name__}: {exc}"
    return check(venv)


def check(venv=None):
    """``(ok, reason)``: can the venv import acados' interface and find its libraries?"""
    venv = Path(venv or venv_dir())
    py = _venv_python(venv)
    if not py.exists():
        return False, (f"no acados venv at {venv} (create it with "
                       f"`python benchmarks/acados_peer.py --setup`)")
    try:
        site = _site_packages(py)
        r = subprocess.run([str(py), "-c", "import acados; acados.smoketest(); "
                            "from acados.acados_template import AcadosOcpSolver"],
                           capture_output=True, text=True, timeout=120, env=acados_env(site))
    except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
        return False, f"{type(exc).__name__}: {exc}"
    if r.returncode:
        return False, f"acados does not import in {venv}: {_tail(r.stderr)}"
    return True, f"{PACKAGE} in {venv}"


# -- the problem, as the worker reads it ------------------------------------------------
def function_tape(fn, ca=None):
    """A CasADi Function as a JSON-able instruction tape (``acados_ocp.function_from_tape``).

    The two venvs hold different CasADi versions whose serialisation formats
    differ; a tape of named operations is read by both.
    """
    if ca is None:
        import casadi as ca
    if not fn.is_a("SXFunction"):
        fn = fn.expand()
    names = {}
    for n in dir(ca):
        if n.startswith("OP_"):
            names.setdefault(getattr(ca, n), n)
    code = []
    for k in range(fn.n_instructions()):
        op = names.get(fn.instruction_id(k))
        if op is None or op in ("OP_CALL", "OP_PARAMETER"):
            raise ValueError(f"{fn.name()}: operation {op or fn.instruction_id(k)} cannot be taped")
        const = float(fn.instruction_constant(k)) if op == "OP_CONST" else 0.0
        code.append([op, list(fn.instruction_input(k)), list(fn.instruction_output(k)), const])
    for j in range(fn.n_in()):
        if not fn.sparsity_in(j).is_dense() or fn.size2_in(j) != 1:
            raise ValueError(f"{fn.name()}: input {j} must be a dense column")
    outs = []
    for j in range(fn.n_out()):
        s = fn.sparsity_out(j)
        outs.append([s.size1(), s.size2(), list(s.colind()), list(s.row())])
    return dict(name=fn.name(), n_in=[fn.size1_in(j) for j in range(fn.n_in())], out=outs,
                sz_w=int(fn.sz_w()), code=code)


def _pair(b):
    """A Bounds as a JSON pair (None for an infinite side), or None."""
    if b is None:
        return None
    side = lambda a: [None if not np.isfinite(v) else float(v) for v in a]  # noqa: E731
    return [side(b.lower), side(b.upper)]


def unsupported(problem):
    """Why the peer's OCPs cannot state ``problem`` (empty string when they can)."""
    m = problem.model
    why = []
    if problem.disturbance != "none":
        why.append(f"disturbance={problem.disturbance!r}")
    if problem.arrival != "fixed":
        why.append(f"arrival={problem.arrival!r}")
    if problem.v_bounds is not None:
        why.append("v_bounds")
    for attr in ("n_p", "n_theta"):
        if getattr(m, attr, 0):
            why.append(attr)
    if not np.all(np.isfinite(problem.x_ref)):
        why.append("a non-finite x_ref")
    if getattr(problem, "u_blocks", None) is not None:
        why.append("u_blocks")
    return ", ".join(why) + (" not stated in the acados OCPs" if why else "")


def problem_spec(problem, x0, x_prior, steps, noise, seed=0, u_prev=None,
                 modes=("mpc", "mhe_mpc"), acados_options=None, repeats=1):
    """The worker's input: problem data, model tapes and the closed loop's noise.

    The noise is drawn as ``rtmhempc.closed_loop`` draws it (``v`` then ``w``
    each step from ``default_rng(seed)``), so the acados loop sees the same.

    Parameters
    ----------
    problem : rtmhempc.Problem
    x0, x_prior : array_like (nx,)
    steps : int
    noise : (w, v)
        The ``(rng, n) -> ndarray`` generators given to ``closed_loop`` (None: none).
    repeats : int
        Timed runs of the (deterministic) loop; each step keeps its shortest time.
    """
    why = unsupported(problem)
    if why:
        raise ValueError(why)
    m = problem.model
    nx, nu, ny = m.nx, m.nu, m.ny
    rng = np.random.default_rng(seed)
    W, V = np.zeros((steps, nx)), np.zeros((steps, ny))
    wgen, vgen = noise
    for k in range(steps):
        V[k] = vgen(rng, ny) if vgen is not None else 0.0
        W[k] = wgen(rng, nx) if wgen is not None else 0.0
    mat = lambda M: np.asarray(M, float).tolist()  # noqa: E731
    return dict(
        nx=nx, nu=nu, ny=ny, Ts=float(m.Ts), continuous=bool(m.continuous),
        Ne=int(problem.Ne), Nc=int(problem.Nc), nw=int(getattr(problem, "nw", nx)),
        G=None if getattr(problem, "G", None) is None else mat(problem.G),   # x+ = F + G w
        F=function_tape(m.F), h=function_tape(m.h),
        P0_inv=mat(problem.P0_inv), Qe=mat(problem.Qe), Re=mat(problem.Re), Qc=mat(problem.Qc),
        Rc=mat(problem.Rc), S=mat(problem.S), x_ref=mat(problem.x_ref), u_ref=mat(problem.u_ref),
        x_bounds=_pair(problem.x_bounds), u_bounds=_pair(problem.u_bounds),
        du_bounds=_pair(problem.du_bounds), w_bounds=_pair(problem.w_bounds),
        terminal_bounds=_pair(problem.terminal_bounds),
        Rd=None if getattr(problem, "Rd", None) is None else mat(problem.Rd),
        x0=mat(x0), x_prior=mat(x_prior), u_prev=mat(np.zeros(nu) if u_prev is None else u_prev),
        steps=int(steps), w=W.tolist(), v=V.tolist(), modes=list(modes), repeats=int(repeats),
        acados_options=dict(acados_options or {}))


def unavailable(reason, modes=("mpc", "mhe_mpc")):
    """The result of a run that could not happen: every mode says why."""
    return {mode: {"available": False, "reason": reason} for mode in modes}


def run(spec, venv=None, install=True, timeout=900):
    """Run the acados side on ``spec``; per mode its per-step arrays, or why not.

    Parameters
    ----------
    spec : dict
        From :func:`problem_spec`.
    venv : path, optional
        Default :func:`venv_dir`.
    install : bool
        Create the venv and install acados when it is missing (:func:`setup`).

    Returns
    -------
    dict
        ``{mode: {"available": True, "solve_time": [...], "wall_time": [...],
        "qp_iter": [...], "status": [...], "mse": float, ...}}`` or, per mode,
        ``{"available": False, "reason": str}``; plus ``"build_s"`` and
        ``"options"`` when it ran.
    """
    modes = spec["modes"]
    venv = Path(venv or venv_dir())
    ok, reason = check(venv)
    if not ok and install and not _venv_python(venv).exists():
        ok, reason = setup(venv)
    if not ok:
        return unavailable(reason, modes)
    py = _venv_python(venv)
    with tempfile.TemporaryDirectory(prefix="rtm_acados_") as d:
        spec = dict(spec, workdir=d)
        sp, op = Path(d) / "spec.json", Path(d) / "out.json"
        sp.write_text(json.dumps(spec))
        try:
            r = subprocess.run([str(py), str(WORKER), str(sp), str(op)], capture_output=True,
                               text=True, timeout=timeout, cwd=d, env=acados_env(_site_packages(py)))
        except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
            return unavailable(f"{type(exc).__name__}: {exc}", modes)
        if r.returncode or not op.exists():
            return unavailable(f"acados run failed (exit {r.returncode}): "
                               f"{_tail(r.stderr or r.stdout)}", modes)
        out = json.loads(op.read_text())
    for mode in modes:
        out[mode]["available"] = True
    return out


# -- rows ---------------------------------------------------------------------------------
def row_stats(res):
    """Median / max step time [s], median / max QP iterations, non-zero statuses, MSE."""
    t = np.asarray(res["solve_time"], float)
    it = np.asarray(res["qp_iter"])
    return dict(med=float(np.median(t)), max=float(t.max()), wall_med=float(np.median(res["wall_time"])),
                it_med=float(np.median(it)), it_max=int(it.max()),
                bad=int(np.count_nonzero(res["status"])), mse=float(res["mse"]))


def format_row(label, s, ours):
    """One markdown row of the peer table from :func:`row_stats`-like figures ``s``, with the
    ratios of its median and max to each ``(median_s, max_s)`` of ``ours``."""
    ratios = "".join(f" {s['med'] / m:.2f}x | {s['max'] / x:.2f}x |" for m, x in ours.values())
    return (f"| {label} | {s['med'] * 1e3:.3f} | {s['max'] * 1e3:.3f} | {s['wall_med'] * 1e3:.3f} | "
            f"{s['it_med']:.0f} | {s['it_max']} | {s['bad']} | {s['mse']:.4f} |{ratios}")


def rows_markdown(results, ours):
    """Markdown rows of the acados modes.

    Parameters
    ----------
    results : dict
        :func:`run`'s result.
    ours : dict
        ``{label: (median_s, max_s)}`` of our C steps the ratios are taken against.

    Returns
    -------
    list of str
        One row per mode; an unavailable mode's row says why.
    """
    lines = []
    for mode, label in MODES.items():
        res = results.get(mode)
        if res is None:
            continue
        if not res.get("available"):
            lines.append(f"| {label} | unavailable: {res['reason']} |" + " |" * (6 + 2 * len(ours)))
            continue
        lines.append(format_row(label, row_stats(res), ours))
    return lines


def header_markdown(ours):
    """Header of the peer table, one ratio column pair per entry of ``ours``."""
    r = "".join(f" / {n}, median | / {n}, max |" for n in ours)
    return ["| controller | median [ms] | max [ms] | median wall incl. Python calls [ms] | "
            "median QP iters | max QP iters | steps not ok | closed-loop MSE |" + r,
            "|---|---:|---:|---:|---:|---:|---:|---:|" + "---:|" * (2 * len(ours))]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--setup", action="store_true", help=f"create the venv, pip install {PACKAGE}")
    g.add_argument("--check", action="store_true", help="say whether acados can run")
    ap.add_argument("--venv", default=None, help=f"venv directory (default {venv_dir()})")
    a = ap.parse_args(argv)
    ok, reason = setup(a.venv) if a.setup else check(a.venv)
    print(("ok: " if ok else "unavailable: ") + reason)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
