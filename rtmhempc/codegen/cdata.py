"""The data of a generated tree: ``<prefix>model.c`` (CasADi), ``<prefix>config.h``, the public
header and ``<prefix>data.c``.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .backend_daqp import (_daqp_layout, _daqp_m_shared, _daqp_settings_init, _daqp_tail, _hbuf,
                           _mstore, _whole_maps, state_map_comps)
from .backend_osqp import _row_profile
from .backend_riccati import _riccati_config
from .contract_c import ZERO_INIT, c_header, include, public_contract, runtime_contract
from .ctext import _carray, _fmt, repr_float
from .modes import data_parts, extra_rows
from .options import QP_STATUS_CODES, ROLES, ROW_KINDS
from .templates import render
from ..condense import INF
from ..controllers import REANCHOR_AFTER
from ..huber import HUBER_RIDGE, LEVERAGE_FLOOR, huber_rates
from ..problem import psd_sqrt
from ..qp import DAQP_REGULARISATION, _DAQP_STATUS


def _write_model(mdl, out, prefix, precision):
    # the known parameters p are the last input of both (empty when n_p = 0: the runtime
    # passes NULL, which CasADi's code reads as zeros)
    x, u, p = mdl.x_sym, mdl.u_sym, mdl.p_sym
    F = mdl.F_expr
    stage = ca.Function(f"{prefix}stage", [x, u, p],
                        [ca.densify(F), ca.densify(ca.jacobian(F, x)), ca.densify(ca.jacobian(F, u))])
    hx = mdl.h_expr
    # the input held when y was sampled (u_{j-1}) is the output's second argument (it matters
    # with feed-through only; data, so no dh/du is needed)
    output = ca.Function(f"{prefix}output", [x, u, p],
                         [ca.densify(hx), ca.densify(ca.jacobian(hx, x))])
    cg = ca.CodeGenerator(f"{prefix}model.c", {
        "with_header": True, "casadi_real": precision, "casadi_int": "int",
        "with_mem": False, "verbose": False, "prefix": f"{prefix}cg_"})
    cg.add(stage)
    cg.add(output)
    cg.generate(str(out) + "/")
    return stage, output



def _huber_parts(problem, cond):
    """Outlier parts of the Huber QP (``RTM_NTH``; rtmhempc.huber): (Ne + 1) ny when the
    problem has ``v_huber`` and the role measures (phi > 0), else 0."""
    if problem.v_huber is None or cond.role == "control" or cond.phi <= 0:
        return 0
    return (cond.Ne + 1) * cond.ny



def _idx_max(cond):
    """Largest value of the rtm_idx tables (A's row indices, dual maps, DAQP layout)."""
    return max(cond.m_rows, cond.nz + 1)



def _plain(cond):
    """The plain condenser of ``cond`` (z's layout; ``cond`` may wrap it for the worst case)."""
    return cond.base



def _write_config(out, problem, cond, prefix, precision, dims, opts, linsys, qp_solver="osqp",
                  soften=False, role="simultaneous", soft_opts=None, sqp=(1, 0.0)):
    P = prefix.upper()
    daqp = qp_solver == "daqp"
    riccati = qp_solver == "riccati"
    mg = len(_daqp_layout(cond)[1]) if daqp else 0
    nt, nth = dims.get("nt", 0), dims.get("nth", 0)
    nsoftc = dims["ns"] if daqp and soften else 0   # soft constraints: rows, slack bounds
    # the structured path keeps no condensed QP: no rolling maps, one stage of Jacobians
    nk = cond.nx if riccati else len(state_map_comps(cond, problem))
    m_shared = daqp and _daqp_m_shared(cond, nk)
    guard = f"{P}CONFIG_H"
    has = lambda b: 1 if b is not None else 0  # noqa: E731
    items = [
        include(f"{prefix}controller.h"), include(f"{prefix}model.h"), "",
        ("PREFIX", prefix),
        f"typedef {prefix}real real;",
        include("stdint.h", system=True),
        f"typedef {'int16_t' if _idx_max(cond) < 32767 else 'int32_t'} rtm_idx;   "
        "/* index tables (flash): 16 bits when every index fits */",
        ("USE_FLOAT", 1 if precision == 'float' else 0),
        ("NX", dims['nx']), ("NU", dims['nu']), ("NY", dims['ny']),
        ("NE", dims['Ne']), ("NC", dims['Nc']), ("NZ", dims['nz']),
        ("IW0", cond.iw0), ("IU0", cond.iu0),
        ("NWS", _plain(cond).nw), ("HAS_G", 0 if cond.G is None else 1),
        ("NB", cond.nb), ("BLOCKED", 1 if cond.blocked else 0),
        ("M", dims['m']), ("MBUF", max(dims['m'], 1)),
        ("NNZA", dims['nnz_A']), ("NNZA_BUF", max(dims['nnz_A'], 1)),
        ("AXBUF", 1 if daqp or riccati else max(dims['nnz_A'], 1)),   # A's values (OSQP)
        ("NNZP", dims['nnz_P']),
        ("UBUF", max(dims['Ne'] * dims['nu'], 1)),
        ("WBUF", max(dims['Ne'] * _plain(cond).nw, 1)),
        ("PHI", repr_float(cond.phi, 17)),
        ("ROLE", f"{ROLES.index(role)}   /* {role} */"),
        ("NCUBUF", max(dims['Nc'] * dims['nu'], 1)),
        ("INF", repr_float(INF, 17)),
        ("RHO0", repr_float(opts.get('rho', 0.1), 17)),
        ("LINSYS_DENSE", 1 if linsys == 'dense' else 0),
        ("PROF", 1 if riccati else max(_row_profile(cond)[4], 1)),
        ("UNCONSTRAINED_FIRST", 1 if opts.get('unconstrained_first', True) else 0),
        ("HAS_U", has(problem.u_bounds)), ("HAS_DU", has(problem.du_bounds)),
        ("HAS_RD", 0 if problem.Rd is None or not cond.Nc else 1),
        ("NP", problem.model.n_p),
        ("NXP", dims['nxp']), ("NTHETA", dims['n_theta']),
        ("ND", dims['n_d']),
        ("STAGE", f"{prefix}stage"),
        ("STAGE_SZ_ARG", f"{prefix}stage_SZ_ARG"), ("STAGE_SZ_RES", f"{prefix}stage_SZ_RES"),
        ("STAGE_SZ_IW", f"{prefix}stage_SZ_IW"), ("STAGE_SZ_W", f"{prefix}stage_SZ_W"),
        ("OUTPUT", f"{prefix}output"),
        ("OUTPUT_SZ_ARG", f"{prefix}output_SZ_ARG"),
        ("OUTPUT_SZ_RES", f"{prefix}output_SZ_RES"),
        ("OUTPUT_SZ_IW", f"{prefix}output_SZ_IW"), ("OUTPUT_SZ_W", f"{prefix}output_SZ_W"),
        *runtime_contract(prefix),
        ("REANCHOR_AFTER", REANCHOR_AFTER),
        ("SOFTEN", 1 if dims['ns'] else 0),
        ("NS", dims['ns']), ("NSBUF", max(dims['ns'], 1)),
        ("NSV", len(cond.vi) * (cond.Ne + 1) if dims['ns'] else 0),
        ("NSOFT", dims['nz'] + 2 * dims['ns']),
        ("MSOFT", dims['m'] + 2 * dims['ns']),
        ("NNZPS", max(dims['nnz_P_soft'], 1)),
        ("NNZAS", max(dims['nnz_A_soft'], 1)),
        ("QP_DAQP", 1 if daqp else 0),
        ("USES_OSQP", 1 if qp_solver == 'osqp' else 0),
        ("NNZP_BUF", 1 if daqp or riccati else dims['nz'] * (dims['nz'] + 1) // 2),
        ("NT", nt), ("NSOFTC", nsoftc),
        ("V0", cond.blocks['v'].start if 'v' in cond.blocks else 0),
        ("NTH", f"{nth}   /* outlier parts of the Huber QP (rtm_huber.c) */"),
        ("HUBER_RIDGE", repr_float(HUBER_RIDGE, 17)),
        ("LEVERAGE_FLOOR", repr_float(LEVERAGE_FLOOR, 17)),
        ("HBUF", _hbuf(dims['nz'], nt + nth, nsoftc + nth, mg) if daqp
         else (1 if riccati else dims['nz'] ** 2)),
        ("DAQP_TAIL", _daqp_tail(dims['nz'], nt + nth, nsoftc + nth, mg) if daqp else 1),
        ("DAQP_REG", repr_float(DAQP_REGULARISATION, 17)),
        ("DAQP_SOFT_SETTINGS", _daqp_settings_init(soft_opts) if daqp and soft_opts else ZERO_INIT),
        ("DAQP_MG", mg), ("DAQP_MGBUF", max(mg, 1)),
        ("DAQP_M_SHARED", 1 if m_shared else 0),
        ("NK", f"{nk}   /* kept rows of a node's state map (of nx) */"),
        ("M_WHOLE", f"{1 if _whole_maps(cond, problem) else 0}   /* V box / worst case */"),
        ("NSTAGE_BUF", f"{1 if riccati else max(dims['Ne'] + dims['Nc'], 1)}   /* stages "
                       "(Jacobians kept) */"),
        ("MSTORE", 1 if riccati else _mstore(cond, dims, mg, m_shared, nk)),
        ("DAQP_EF_MIN", min(_DAQP_STATUS)), ("DAQP_EF_MAX", max(_DAQP_STATUS)),
        ("DAQP_SETTINGS", _daqp_settings_init(opts) if daqp else ZERO_INIT),
        *_riccati_config(cond, opts, soft_opts, riccati),
        ("SQP_ITERATIONS", int(sqp[0])), ("SQP_TOL", repr_float(float(sqp[1]), 17))]
    (out / f"{prefix}config.h").write_text(
        c_header(guard, "Generated by rtmhempc.codegen: dimensions and types of this controller.",
                 items))
    (out / "rtm_config.h").write_text("\n".join(
        ["/* Generated: the runtime includes this; it selects this controller's config. */",
         include(f"{prefix}config.h"), include(f"{prefix}modes.h"), ""]))



def _role_prototypes(p, role):
    """The entry points of an estimator tree (role "estimation") or an MPC tree ("control")."""
    if role == "estimation":
        return render("role_estimation.h.in", p=p)
    if role == "control":
        return render("role_control.h.in", p=p)
    return ""



def _write_public_header(out, prefix, precision, dims, scheme="simultaneous", role="simultaneous"):
    p, P = prefix, prefix.upper()
    ctype = "double" if precision == "double" else "float"
    what = {"simultaneous": "simultaneous MHE-MPC controller",
            "independent": "independent MHE + MPC controller (MHE QP, then MPC QP)",
            "estimator": "moving-horizon estimator", "mpc": "state-feedback MPC controller"}[scheme]
    contract_text = public_contract(prefix)
    text = render("controller.h.in", p=p, P=P, what=what, ctype=ctype, contract_text=contract_text,
                  role_prototypes=_role_prototypes(p, role),
                  **{f"dims_{k}": dims[k] for k in ("nx", "nxp", "n_theta", "n_d", "nu", "ny", "Ne", "Nc")})
    (out / f"{prefix}controller.h").write_text(text)



def _write_data(out, problem, cond, prefix, precision, sc=None, linsys="dense", qp_solver="osqp"):
    fr = _fmt(precision)
    fi = lambda v: str(int(v))  # noqa: E731
    nx, nu = cond.nx, cond.nu
    real = "real"
    parts = ["/* Generated by rtmhempc.codegen: constant data (flash) of this controller. */",
             include("rtm_internal.h"), ""]

    def arr(name, values, kind="r", const=True):
        cname = f"{prefix}d_{name}" if const else f"{prefix}{name}"
        ctype = {"r": real, "i": "int32_t", "x": "rtm_idx"}[kind]
        parts.append(_carray(ctype, cname, values, fr if kind == "r" else fi, const=const))

    def box(b, n):
        if b is None:
            return np.full(n, -INF), np.full(n, INF)
        return (np.where(np.isfinite(b.lower), b.lower, -INF),
                np.where(np.isfinite(b.upper), b.upper, INF))

    arr("LP", psd_sqrt(problem.P0_inv).ravel())
    # states whose x_ref is NaN are not weighted: their columns of LQc and LS are zero
    x_w = np.isfinite(problem.x_ref)
    for nm, M in (("LQe", cond.LQe), ("LRe", cond.LRe), ("LQc", cond.LQc * x_w[None, :]),
                  ("LRc", cond.LRc), ("LS", cond.LS * x_w[None, :])):
        arr(nm, np.asarray(M).ravel())
    Rd = np.zeros((nu, nu)) if problem.Rd is None else problem.Rd
    arr("Rd", Rd.ravel())
    if cond.G is not None:
        arr("G", cond.G.ravel())
    if cond.blocked:
        arr("u_block", cond.u_block, "i")
        arr("u_start", cond.u_start, "i")
    arr("LRd", psd_sqrt(Rd).ravel())
    arr("x_ref", problem.x_ref_point)
    arr("u_ref", problem.u_ref)
    arr("x_w", x_w.astype(int), "i")
    slot = np.full(nx, -1, int)            # kept rows of the state map (state_map_comps)
    comps = state_map_comps(cond, problem)
    slot[comps] = np.arange(len(comps))
    arr("mslot", slot, "i")
    xlo, xup = box(problem.x_bounds, nx)
    arr("x_lo", xlo); arr("x_up", xup)
    parts.append("/* references of the control window: RAM, set at run time (rtm_reference.c) */")
    arr("ref_x", np.tile(problem.x_ref_point, cond.Nc + 1), const=False)
    arr("ref_u", np.tile(problem.u_ref, cond.Nc), const=False)
    aug = problem.augmentation
    if aug is not None and aug.n_d:
        parts.append("/* offset-free: the user's references (RAM) and the target maps */")
        arr("ref_xu", np.tile(problem.x_ref_point, cond.Nc + 1), const=False)
        arr("ref_uu", np.tile(problem.u_ref, cond.Nc), const=False)
        arr("Tx", aug.Tx.ravel())
        arr("Tu", aug.Tu.ravel())
    arr("box_lo", cond.box_lo)
    arr("box_hi", cond.box_hi)
    ulo, uup = box(problem.u_bounds, nu)
    dlo, dup = box(problem.du_bounds, nu)
    arr("u_lo", ulo); arr("u_up", uup); arr("du_lo", dlo); arr("du_up", dup)

    kinds, nodes, comps, cols, lo, up = [], [], [], [], [], []

    def rows(kind, node_range, idx, blo, bup, col_of=None):
        for n in node_range:
            for c, lv, uv in zip(idx, blo, bup):
                kinds.append(ROW_KINDS[kind]); nodes.append(n); comps.append(int(c))
                cols.append(col_of(n, c) if col_of else -1)
                lo.append(lv); up.append(uv)

    Ne, Nc = cond.Ne, cond.Nc
    rows("x_est", range(Ne + 1), cond.xi, cond.xlo, cond.xup)
    rows("x_ctl", range(1, Nc + 1), cond.xi, cond.xlo, cond.xup)
    rows("x_term", [Nc], cond.ti, cond.tlo, cond.tup)
    rows("v", range(Ne + 1), cond.vi, cond.vlo, cond.vup)
    rows("w", range(Ne), cond.wi, cond.wlo, cond.wup, lambda n, c: cond.iw0 + n * _plain(cond).nw + c)
    rows("u", range(cond.nb), cond.ui, cond.ulo, cond.uup, lambda n, c: cond.iu0 + n * nu + c)
    rows("du", range(cond.nb), cond.di, cond.dlo, cond.dup, lambda n, c: cond.iu0 + n * nu + c)
    pin = range(nx) if cond.pin else []     # the independent MPC's x_k
    rows("pin", [0], pin, np.zeros(nx), np.zeros(nx), lambda n, c: c)
    mb = len(kinds)                               # the base QP's rows; then the modes' rows
    for k, n, c, col, lv, uv in extra_rows(cond):
        kinds.append(k); nodes.append(n); comps.append(c); cols.append(col)
        lo.append(lv); up.append(uv)
    if len(kinds) != cond.m_rows:
        raise RuntimeError(f"row descriptors ({len(kinds)}) disagree with the condenser "
                           f"({cond.m_rows} rows)")
    # static rows must match the condenser's A_static
    s = cond.static_start
    for r in range(s, mb):
        ref = cond.A_static[r - s]
        nzc = np.flatnonzero(ref)
        if cols[r] not in nzc or not np.all(ref[nzc] == np.where(nzc == cols[r], 1.0, -1.0)):
            raise RuntimeError(f"static row {r} does not match the condenser")
    arr("row_kind", kinds, "i"); arr("row_node", nodes, "i"); arr("row_comp", comps, "i")
    arr("row_col", cols, "i"); arr("row_lo", lo); arr("row_up", up)
    riccati = qp_solver == "riccati"
    # the structured path reads the rows, not the dense pattern (nor the dual map)
    arr("A_p", np.zeros(cond.nz + 1) if riccati else cond.A_indptr, "i")
    arr("A_i", [0] if riccati else cond.A_rows, "x")
    if linsys == "dense":
        c0, c1, off, pos, _ = _row_profile(cond)
        arr("A_c0", c0, "i"); arr("A_c1", c1, "i"); arr("A_off", off, "i"); arr("A_pos", pos, "i")
    if qp_solver == "daqp":
        brow, grow, gidx, bpos = _daqp_layout(cond)
        arr("daqp_brow", brow, "x"); arr("daqp_grow", grow, "x"); arr("daqp_gidx", gidx, "x")
        arr("daqp_bpos", bpos, "i")
        lo_ef, hi_ef = min(_DAQP_STATUS), max(_DAQP_STATUS)
        arr("daqp_status", [QP_STATUS_CODES[_DAQP_STATUS.get(ef, "failed")]
                            for ef in range(lo_ef, hi_ef + 1)], "i")
    maps = [cond.dual_shift(t, t + 1) for t in range(Ne)] + [cond.dual_shift(Ne, Ne)]
    # no rows (the MHE of a problem with input bounds only): RTM_MBUF = 1 padding row per map
    if not riccati:
        arr("dual_map", np.concatenate(maps) if cond.m_rows else np.full(Ne + 1, -1), "x")
    if _huber_parts(problem, cond):
        arr("hub_rate", cond.phi * huber_rates(problem))   # the QP's L1 rate per output
        arr("hub_cost", huber_rates(problem))              # Psi_E's
    if sc is not None and qp_solver == "daqp":
        if sc.ns:
            w = np.zeros(cond.m_rows)             # L1 rate of each softened row (0: hard)
            w[sc.rows] = sc.rates[:sc.ns]
            arr("soft_w", w)
    elif sc is not None:
        arr("s_rate", sc.rates[:sc.ns])          # L1 rate of slack pair k (row k)
    parts += data_parts(problem, prefix, fr, _carray)
    (out / f"{prefix}data.c").write_text("\n".join(parts))
