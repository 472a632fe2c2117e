"""The OSQP back end of generated code: its settings, the workspaces of the hard and the softened
QP from OSQP's code generator, and the dense linear-system solver plugged into them.
"""
from __future__ import annotations

from pathlib import Path
import re
import shutil

import numpy as np

from .contract_c import include
from .vendor_osqp import prefix_osqp
from ..condense import INF
from ..qp import OSQP_DEFAULTS


def codegen_defaults(precision):
    """OSQP settings used by ``generate(qp_solver="osqp")`` unless ``solver_options`` overrides them.

    ``qp.OSQP_DEFAULTS`` as they are, for both precisions: the Python
    ``OSQPBackend`` and the generated C run the same settings, the same cap
    (``max_iter`` 4000) included, so the two agree step by step (with 500 in C and
    4000 in Python a capped step made them differ by 3e-3 in u). The cap is the
    one that keeps Python's OSQP robust on the ill-conditioned long horizons; the
    time it costs a generated step at the cap is what ``rtmhempc budget --qp-solver
    osqp`` reports (with the largest cap that fits a budget, to pass as
    ``solver_options={"max_iter": ...}``). (Loosening eps for float, e.g. 1e-4,
    stops the badly scaled van der Pol QPs after ~10 iterations with inputs 0.4 off;
    at 1e-6 the float solve still converges there and stays within 2e-2 of the
    double path.)
    """
    if precision not in ("double", "float"):
        raise ValueError(f"precision must be 'double' or 'float', got {precision!r}")
    opts = dict(OSQP_DEFAULTS)
    opts["unconstrained_first"] = True    # see qp.unconstrained_minimiser (not an OSQP setting)
    return opts



def _write_soft_osqp(cond, qp0, opts, out, prefix, precision, extra=None):
    """Second workspace ``<prefix>sqp_``: the softened QP of the representative QP.

    Settings as ``_LTVSolver._solve_soft``: the controller's, then ``SOFT_OSQP``.
    Only the workspace files are kept; the OSQP library is the one of ``osqp/``.
    Also checks that the slack structure is the one the C runtime assumes.
    """
    import tempfile

    from ..soft import SOFT_OSQP, SoftCondenser

    sc = SoftCondenser(cond)
    sq0 = sc.soften(qp0)
    n, m, ns = cond.nz, cond.m_rows, sc.ns
    if not np.array_equal(sc.rows, np.arange(ns)):
        raise RuntimeError("softened rows are not the leading block of the hard rows")
    # C fills A_soft as [hard columns; per slack column (row k, row m+k)] and triu(H_soft) as
    # the hard triu followed, per coupled slack column, by all z rows and the coupled slack rows
    exp_r, cpl = [], np.flatnonzero(sc.coupled())
    for j in range(2 * ns):
        if j in set(cpl):
            exp_r += list(range(n)) + [n + i for i in cpl if i <= j]
    if not (np.array_equal(sc.A_rows[len(cond.A_rows):],
                           np.ravel([[j % ns, m + j] for j in range(2 * ns)]).astype(int))
            and np.array_equal(sc.A_rows[:len(cond.A_rows)], cond.A_rows)
            and np.array_equal(sc.P_rows[:len(cond.P_rows)], cond.P_rows)
            and np.array_equal(sc.P_rows[len(cond.P_rows):], np.array(exp_r, int))):
        raise RuntimeError("softened QP pattern differs from the one the C runtime fills")
    sopts = dict(opts, **SOFT_OSQP)
    sopts.update(extra or {})
    with tempfile.TemporaryDirectory() as tmp:
        _write_osqp(sc, sq0, sopts, Path(tmp) / "osqp", f"{prefix}s", precision)
        for e in ("c", "h"):
            shutil.copyfile(Path(tmp) / "osqp" / f"{prefix}sqp_workspace.{e}",
                            out / "osqp" / f"{prefix}sqp_workspace.{e}")
    return sc, sopts



def _representative_qp(cond, problem, x_prior):
    """The QP of step 0 from ``x_prior`` (what SimultaneousController sets up first)."""
    mdl = problem.model
    y0 = mdl.output(x_prior).reshape(1, mdl.ny)
    u_prev = np.zeros(mdl.nu)
    ubar = np.zeros((cond.Nc, mdl.nu))
    return cond.build(0, x_prior, np.zeros((0, mdl.nx)), ubar, y0, np.zeros((0, mdl.nu)),
                      x_prior, problem.P0_inv, u_prev, x_prior if cond.pin else None,
                      np.ones((1, mdl.ny), bool))



def _write_osqp(cond, qp0, opts, dest, prefix, precision):
    import osqp

    P, A = cond.csc(qp0)
    solver = osqp.OSQP()
    settings = {k: v for k, v in opts.items() if k != "unconstrained_first"}
    settings["verbose"] = False
    try:
        solver.setup(P, qp0.g, A, np.maximum(qp0.l, -INF), np.minimum(qp0.u, INF), **settings)
    except TypeError as exc:
        raise ValueError(f"solver_options: {exc}") from exc
    if dest.exists():
        shutil.rmtree(dest)
    solver.codegen(str(dest), prefix=f"{prefix}qp_", parameters="matrices",
                   use_float=(precision == "float"), force_rewrite=True)
    for extra in ("emosqp.c", "setup.py", "bindings.cpp", "Makefile", "CMakeLists.txt"):
        p = dest / extra
        if p.exists():
            p.unlink()
    for f in [*dest.glob("*.c"), *dest.glob("*.h")]:   # no date stamp: regenerating is no diff
        f.write_text(_OSQP_STAMP.sub("autogenerated by OSQP", f.read_text()))
    prefix_osqp(dest, prefix)     # <prefix>osqp__<name>: no clash with user code or other controllers


_OSQP_STAMP = re.compile(r"autogenerated by OSQP on [^\n]*")


_LINSYS_DEF = re.compile(r"^(?:OSQPInt|OSQPFloat|OSQPCscMatrix|QDLDL_int|QDLDL_bool|QDLDL_float"
                        r"|qdldl_solver)\s+(\w+)")



def _use_dense_linsys(ws_file, ws):
    """Point OSQP's workspace ``ws`` at ``<ws>dense`` (runtime/rtm_linsys.c) and drop QDLDL's data.

    OSQP's codegen writes the factorised KKT system as ``<ws>linsys*`` definitions
    (CSC of KKT and L, permutation, index maps: ~2 (nz+m)^2 numbers at most) and the
    solver struct ``<ws>linsys``; the dense solver needs none of them.
    """
    lines = ws_file.read_text().splitlines()
    out, skip, dropped = [], False, 0
    for line in lines:
        if skip:
            skip = line.strip() != "};"
            continue
        m = _LINSYS_DEF.match(line)
        if m and m.group(1).startswith(f"{ws}linsys"):
            dropped += 1
            skip = not line.rstrip().endswith(";")
            continue
        out.append(line)
    text = "\n".join(out) + "\n"
    ref = f"(LinSysSolver *)&{ws}linsys,"
    if dropped == 0 or text.count(ref) != 1:
        raise RuntimeError(f"unexpected OSQP workspace layout in {ws_file} (linsys='dense' needs "
                           f"the '{ws}linsys' definitions of OSQP 1.x codegen)")
    text = text.replace(ref, f"(LinSysSolver *)&{ws}dense,")
    if f"{ws}linsys" in text:
        raise RuntimeError(f"{ws_file}: '{ws}linsys' still referenced after removing its definitions")
    inc = include("qdldl_interface.h") + "\n"
    if inc not in text:
        raise RuntimeError(f"unexpected OSQP workspace layout in {ws_file}: no {inc.strip()}")
    text = text.replace(inc, inc + include("rtm_linsys.h") + "\n\n"
                        f"extern rtm_dense_linsys {ws}dense;   /* runtime/rtm_linsys.c */\n", 1)
    ws_file.write_text(text)



def _row_profile(cond):
    """A by rows as contiguous column ranges (runtime/rtm_linsys.c): row r holds columns
    ``[c0[r], c1[r])`` at ``off[r]``; CSC entry p goes to ``pos[p]``; ``total`` entries."""
    rows, cols = np.asarray(cond.A_rows), np.asarray(cond.A_cols)
    c0, c1 = np.zeros(cond.m_rows, int), np.zeros(cond.m_rows, int)
    for r in np.unique(rows):
        c0[r], c1[r] = cols[rows == r].min(), cols[rows == r].max() + 1
    off = np.concatenate([[0], np.cumsum(c1 - c0)])
    return c0, c1, off[:-1], off[rows] + cols - c0[rows], int(off[-1])
