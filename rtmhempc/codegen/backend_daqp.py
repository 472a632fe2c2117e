"""The DAQP back end of generated code: its settings, the softened QP in the hard QP's
workspace, its constraint layout and the sizes of its buffers (``RTM_HBUF``, ``RTM_DAQP_TAIL``,
``RTM_MSTORE``).
"""
from __future__ import annotations

import numpy as np

from .ctext import repr_float
from ..qp import DAQP_DEFAULTS, _pop_unconstrained_first


#: DAQPSettings fields that are ints (the rest are c_float)
_DAQP_INT_SETTINGS = ("cycle_tol", "iter_limit", "eq_reduction", "presolve")



def daqp_codegen_settings(solver_options=None):
    """DAQP settings of the generated workspace: DAQP's own defaults, then
    ``qp.DAQP_DEFAULTS`` (what ``DAQPBackend`` uses in Python), then ``solver_options``.

    Also returns ``unconstrained_first`` (the shortcut before DAQP). The equality
    elimination and the mixed-integer presolve are not vendored: ``eq_reduction``
    must be off (-1) and ``presolve`` 0 (no binary constraints: nothing to presolve).
    """
    import daqp

    opts = dict(daqp.Model().settings)
    opts.update(DAQP_DEFAULTS)
    if solver_options:
        if not isinstance(solver_options, dict):
            raise TypeError("solver_options must be a dict of DAQP settings")
        opts.update(solver_options)
    uf = _pop_unconstrained_first(opts, True)
    known = set(daqp.Model().settings)
    bad = sorted(set(opts) - known)
    if bad:
        raise ValueError(f"solver_options: unknown DAQP setting(s) {bad}; DAQP has {sorted(known)}")
    if opts.get("eq_reduction", -1) != -1:
        raise ValueError("solver_options: eq_reduction must be -1 (off) in generated code "
                         "(DAQP's equality elimination is not vendored)")
    opts["eq_reduction"], opts["presolve"] = -1, 0
    if opts.get("time_limit", 0):
        raise ValueError("solver_options: time_limit needs DAQP's profiling timer; "
                         "bound the work with iter_limit")
    opts["unconstrained_first"] = uf
    return opts



def _soft_daqp(cond, solver_options, extra=None):
    """The softened QP through DAQP (:class:`rtmhempc.soft.DAQPSoftCondenser`) and its settings
    (as ``_LTVSolver._soft_solver``: the controller's, then ``SOFT_SETTINGS["daqp"]``, then
    ``extra``). Checks the layout the C runtime assumes: the slack variables belong to the V
    rows, a contiguous block, in order."""
    from ..soft import SOFT_SETTINGS, DAQPSoftCondenser

    sc = DAQPSoftCondenser(cond)
    vb = cond.blocks.get("v", slice(0, 0))
    if sc.nt and not np.array_equal(sc.t_rows, np.arange(vb.start, vb.stop)):
        raise RuntimeError("the slack variables of the softened QP are not the V rows")
    sopts = daqp_codegen_settings(dict(solver_options or {}, **SOFT_SETTINGS["daqp"],
                                       **(extra or {})))
    return sc, sopts



def _daqp_layout(cond, qp=None):
    """DAQP's constraint order of the condensed QP (as ``qp.DAQPBackend._layout``):
    ``brow[i]`` = the bound row of z_i (-1: none), ``grow`` = the general rows, ``gidx[r]`` =
    the general index of row r (-1: a bound row), ``bpos[i]`` = the CSC entry of z_i in its
    bound row (-1: none)."""
    n, m = cond.nz, cond.m_rows
    br, bc = cond.bound_rows(n, m)
    brow = np.full(n, -1, int)
    brow[bc] = br
    gen = np.ones(m, bool)
    gen[br] = False
    grow = np.flatnonzero(gen)
    gidx = np.full(m, -1, int)
    gidx[grow] = np.arange(len(grow))
    rows, cols = np.asarray(cond.A_rows), np.asarray(cond.A_cols)
    bpos = np.full(n, -1, int)
    for r, c in zip(br, bc):
        hit = np.flatnonzero((rows == r) & (cols == c))
        if len(hit) != 1:
            raise RuntimeError(f"bound row {r} has no pattern entry in column {c}")
        bpos[c] = hit[0]
    if qp is not None:   # a bound row is a z_c with a > 0 alone (its other pattern entries are 0)
        E = np.zeros((len(br), n))
        E[np.arange(len(br)), bc] = qp.A[br, bc]
        if not (np.array_equal(qp.A[br], E) and np.all(qp.A[br, bc] > 0)):
            raise RuntimeError("a bound row of the condensed QP is not a positive multiple of "
                               "its variable")
    return brow, grow, gidx, bpos



def _daqp_tail(nz, nt, nsoft, mg):
    """Entries of DAQP's per-solve vectors behind the packed factor in the H buffer
    (``RTM_DAQP_TAIL``, read by rtm_daqp.c): five of the largest working set,
    nz + nt + nsoft + 1, two of the largest QP's nz + nt variables and one per general row."""
    n = nz + nt
    return 5 * (n + nsoft + 1) + 2 * n + max(mg, 1)



def _hbuf(nz, nt, nsoft, mg):
    """Entries of the condensed QP's H buffer with DAQP: H (nz x nz), or the packed factor of
    the largest QP (nz + nt variables) followed by :func:`_daqp_tail`, whichever is larger."""
    n = nz + nt
    return max(nz * nz, n * (n + 1) // 2 + _daqp_tail(nz, nt, nsoft, mg), 1)



def _whole_maps(cond, problem):
    """Whether whole state maps are kept and H's state terms formed from them (``RTM_M_WHOLE``): a
    V box or the Huber cost's outlier rows (their rows C_j M_j) or the worst case (its
    coupling) reads them; noise channels (``Problem(G=...)``) and input blocks are not in the
    runtime's backward condensing."""
    return (problem.disturbance == "worst_case" or len(cond.vi) > 0 or problem.G is not None
            or problem.u_blocks is not None or problem.v_huber is not None)


def state_map_comps(cond, problem):
    """Components of x_n whose rows of the state map M_n the generated condensed QP keeps
    (``RTM_NK``, ``d_mslot``): every one when a V box (its rows C_j M_j) or the worst case (its
    coupling) reads whole maps, else the boxed ones (the state and terminal rows of A): the
    state map's storage is then (Ne + Nc + 1) nk nz, not (Ne + Nc + 1) nx nz."""
    if _whole_maps(cond, problem):
        return np.arange(cond.nx)
    return np.union1d(cond.xi, cond.ti).astype(int)


def _daqp_m_shared(cond, nk):
    """Whether DAQP's M = A R^-1 can live in the state map's storage during a solve
    (``rtm_daqp.c`` then restores the kept rows from A_gen D): with only the boxed rows kept
    (``nk < nx``) every kept row that is read is a general state row of A or x_{k-ne}'s identity
    row; with whole maps, when every row of the state map but x_{k-ne}'s is a general row (all
    states boxed)."""
    nxi, nodes = len(cond.xi), cond.Ne + cond.Nc
    if nodes == 0:
        return False
    if nk < cond.nx:
        return True
    if nxi != cond.nx:
        return False
    br = cond.bound_rows(cond.nz, cond.m_rows)[0]
    est, ctl = cond.blocks["x_est"], cond.blocks["x_ctl"]
    state = np.r_[est.start + nxi:est.stop, ctl.start:ctl.stop]   # nodes 1..Ne, then 1..Nc
    return len(state) == nodes * nxi and not np.isin(state, br).any()


def _mstore(cond, dims, mg, shared, nk):
    """Entries of the condensed QP's state map buffer (``RTM_MSTORE``): (Ne + Nc + 1) nk nz, or
    DAQP's M (mg (nz + nt + nth), the largest QP's variables) when it shares the storage and is
    larger."""
    m = (cond.Ne + cond.Nc + 1) * nk * dims["nz"]
    n = dims["nz"] + dims.get("nt", 0) + dims.get("nth", 0)
    m = max(m, max(mg, 1) * n) if shared else m
    return max(m, 1)


def _daqp_settings_init(opts):
    items = []
    for k in sorted(opts):
        if k == "unconstrained_first":
            continue
        v = opts[k]
        items.append(f".{k} = {int(v)}" if k in _DAQP_INT_SETTINGS else
                     f".{k} = (c_float){repr_float(v, 17)}")
    return "{" + ", ".join(items) + "}"
