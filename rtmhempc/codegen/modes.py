"""Generated-C data of the problem modes: arrival cost and worst-case disturbances.

:func:`rtmhempc.codegen.generate` writes, besides the controller's own
configuration, ``<prefix>modes.h`` (included through ``rtm_config.h``) with
the mode switches and constants, and appends the mode's constant arrays to
``<prefix>data.c``. The C is in ``runtime/rtm_arrival.c`` (the recursion of
:mod:`rtmhempc.arrival`) and ``runtime/rtm_worstcase.c`` (the maximiser of
:class:`rtmhempc.worstcase.WorstCaseCondenser`: closed form without a W box,
the dualised QP in ``(z, w, lam+, lam-)`` with one, laid out by
:func:`condenser`).

Fault bits that the modes add to ``<prefix>last_faults()`` (names as in
``StepInfo.faults``) are :data:`FAULT_BITS`.
"""
from __future__ import annotations

import numpy as np

from .contract_c import c_header
from ..condense import INF
from ..condenser_protocol import forward
from ..contract import ARRIVAL_NONFINITE, ROW_KINDS, WORST_CASE_NONCONCAVE, by_name
from ..problem import CONCAVITY_TOL

__all__ = ["ARRIVAL_CODES", "FAULT_BITS", "check_modes", "write_modes_header", "data_parts",
           "RUNTIME_FILES", "with_modes", "QWC_MARGIN", "has_w_box", "condenser", "extra_rows",
           "CondenserView", "BOX_ROW_KINDS"]

#: ``with_modes`` default Qwc: this factor times the smallest Qwc (a multiple of the identity)
#: that keeps the inner max concave at the reference linearisation
QWC_MARGIN = 2.0

#: RTM_ARRIVAL of each ``Problem.arrival``
ARRIVAL_CODES = {"fixed": 0, "ekf": 1, "adaptive": 2}
#: (bit, name) of the faults of the modes (the table of every fault: rtmhempc.contract.FAULTS)
FAULT_BITS = tuple((f.bit, f.name) for f in (WORST_CASE_NONCONCAVE, ARRIVAL_NONFINITE))
#: runtime sources of the modes (copied into every generated tree)
RUNTIME_FILES = ("rtm_arrival.c", "rtm_worstcase.c")


#: row kinds of the dualised worst-case QP (rtmhempc.contract.ROW_KINDS): stationarity, the
#: multipliers' signs, the W box on the maximiser
BOX_ROW_KINDS = {k: v for k, v in by_name(ROW_KINDS).items() if k.startswith("wc_")}


def has_w_box(problem):
    """The worst case with a W box: the dualised QP in (z, w, lam+, lam-)."""
    return problem.disturbance == "worst_case" and problem.w_bounds is not None


def check_modes(problem, disturbance, arrival):
    """Validate the ``disturbance`` / ``arrival`` arguments of ``generate``.

    They default to the problem's and must equal them when given (the Python
    reference controllers read them from the problem).
    """
    for name, given, own in (("disturbance", disturbance, problem.disturbance),
                             ("arrival", arrival, problem.arrival)):
        if given is not None and given != own:
            raise ValueError(f"{name}={given!r} differs from the problem's {name}={own!r}: "
                             f"set it on the Problem (generate follows the problem)")


@forward("wc", "problem", "role", "nx", "nu", "ny", "Ne", "Nc", "phi", "pin", "iw0", "iu0", "nw",
         "LQc", "LS", "box_lo", "box_hi", "nz", "m_rows", "A_rows", "A_cols", "A_indptr", "P_rows",
         "nzb", "iw", "ilp", "ilm", "ip", "im", "ib", "blo", "bup", "r_eq", "r_lam")
@forward("wc.base", "G", "LQe", "LRc", "LRe", "A_static", "static_start", "blocks", "blocked",
         "nb", "u_block", "u_start", "xi", "xlo", "xup", "ti", "tlo", "tup", "vi", "vlo", "vup",
         "wi", "wlo", "wup", "ui", "ulo", "uup", "di", "dlo", "dup")
class CondenserView:
    """The dualised worst-case condenser as ``generate`` reads a condenser.

    Pattern, sizes, dual maps and the maximiser's layout are the extended QP's
    (``wc``, a ``WorstCaseCondenser``); the weights and the row blocks of the base QP
    the base condenser's (``wc.base``).
    """

    def __init__(self, wcc):
        self.wc = wcc

    def build(self, *args, **kwargs):
        return self.wc.build(*args, **kwargs)

    def csc(self, qp):
        return self.wc.csc(qp)

    def bound_rows(self, n, m):
        return self.wc.bound_rows(n, m)

    def dual_shift(self, ne_prev, ne):
        return self.wc.dual_shift(ne_prev, ne)

    @property
    def osqp_defaults(self):
        return self.wc.osqp_defaults

    @property
    def base(self):
        """The plain condenser (``z``'s layout)."""
        return self.wc.base


def condenser(problem, role="simultaneous"):
    """The condenser ``generate`` lays the QP out with (a :class:`CondenserView` for a W box);
    ``role`` as :class:`rtmhempc.condense.Condenser` (the independent scheme's two QPs)."""
    from ..condense import Condenser

    if has_w_box(problem):
        from ..worstcase import WorstCaseCondenser

        return CondenserView(WorstCaseCondenser(problem, role))
    return Condenser(problem, role)


def extra_rows(cond):
    """Row descriptors ``(kind, node, comp, col, lo, up)`` after the base rows (W box only)."""
    if not isinstance(cond, CondenserView):
        return []
    out = [(BOX_ROW_KINDS["wc_eq"], -1, p, -1, 0.0, 0.0) for p in range(cond.nw)]
    nl = len(cond.ip) + len(cond.im)
    out += [(BOX_ROW_KINDS["wc_lam"], -1, j, cond.ilp + j, 0.0, INF) for j in range(nl)]
    out += [(BOX_ROW_KINDS["wc_box"], -1, int(c), cond.iw + int(c), lo, up)
            for c, lo, up in zip(cond.ib, cond.blo, cond.bup)]
    return out


def write_modes_header(out, problem, prefix, fr, cond=None):
    """``<prefix>modes.h``: RTM_ARRIVAL / RTM_WORST_CASE and their constants.

    ``fr`` formats a real constant as a C literal of the controller's precision; ``cond``
    the condenser of :func:`condenser` (the W box's layout).
    """
    P = prefix.upper()
    opt = problem.arrival_options or {}
    wc = problem.disturbance == "worst_case"
    lines = [("ARRIVAL", f"{ARRIVAL_CODES[problem.arrival]}   /* {problem.arrival} */"),
             ("WORST_CASE", f"{1 if wc else 0}   /* {problem.disturbance} */")]
    if problem.arrival != "fixed":
        lines += [("ARR_P_MIN", fr(opt['p_min'])),
                  ("ARR_P_MAX", fr(min(opt['p_max'], INF)))]
        if problem.arrival == "adaptive":
            lines += [("ARR_LAMBDA_MIN", fr(opt['lambda_min'])),
                      ("ARR_DEAD_ZONE", fr(opt['dead_zone']))]
    if wc:
        scale = max(1.0, float(np.abs(np.linalg.eigvalsh(problem.Qwc)).max()))
        nw = problem.Nc * problem.nw                 # Problem(G=...): nw per stage
        lines += [("NW", nw), ("NWBUF", max(nw, 1)),
                  ("WC_TAU", f"{fr(CONCAVITY_TOL * scale)}   /* H_w > tau I: concave */"),
                  ("WC_BOX", 1 if has_w_box(problem) else 0)]
        if cond is not None and isinstance(cond, CondenserView):
            lines += [("NZB", f"{cond.nzb}   /* z of the base QP; then w, lam+, lam- */"),
                      ("WC_IW", cond.iw), ("WC_ILP", cond.ilp),
                      ("WC_ILM", cond.ilm), ("WC_NPL", len(cond.ip)),
                      ("WC_NMI", len(cond.im)), ("WC_REQ", cond.r_eq),
                      ("WC_RLAM", cond.r_lam)]
    else:
        lines += [("NWBUF", "1")]
    (out / f"{prefix}modes.h").write_text(
        c_header(f"{P}MODES_H", "Generated by rtmhempc.codegen: problem modes of this controller.",
                 lines))


def data_parts(problem, prefix, fr, carray):
    """C definitions of the modes' constant arrays (appended to ``<prefix>data.c``).

    ``carray(ctype, name, values, fmt)`` writes one constant array, ``fr`` a real literal.
    """
    parts = []

    def arr(name, M):
        parts.append(carray("real", f"{prefix}d_{name}", np.asarray(M, float).ravel(), fr))

    if problem.arrival != "fixed":
        sym = lambda M: 0.5 * (M + M.T)  # noqa: E731
        arr("P0", sym(np.linalg.inv(problem.P0_inv)))
        Qinv = np.linalg.inv(problem.Qe)            # as arrival.update: inv(Qe), inv(Re)
        arr("Qinv", Qinv if problem.G is None else problem.G @ Qinv @ problem.G.T)
        arr("Rinv", np.linalg.inv(problem.Re))
    if problem.disturbance == "worst_case":
        arr("Qwc", problem.Qwc)
    if has_w_box(problem):
        wb, Nc = problem.w_bounds, problem.Nc
        lo = np.where(np.isfinite(wb.lower), wb.lower, -INF)
        up = np.where(np.isfinite(wb.upper), wb.upper, INF)
        arr("wc_lo", np.tile(lo, Nc))              # the maximiser's box (clip, g of lam)
        arr("wc_up", np.tile(up, Nc))
        ip = np.flatnonzero(np.isfinite(np.tile(wb.upper, Nc)))
        im = np.flatnonzero(np.isfinite(np.tile(wb.lower, Nc)))
        parts.append(carray("int32_t", f"{prefix}d_wc_ip", ip, lambda v: str(int(v))))
        parts.append(carray("int32_t", f"{prefix}d_wc_im", im, lambda v: str(int(v))))
    return parts


def with_modes(problem, arrival=None, disturbance=None, Qwc=None):
    """``problem`` with other modes (the ``rtmhempc codegen`` flags); None keeps the problem's.

    ``disturbance="worst_case"`` without ``Qwc`` (and without one on the problem) takes
    ``QWC_MARGIN`` times the smallest ``c I`` that keeps the maximisation concave at the
    reference linearisation. ``Qwc`` alone applies to a worst-case problem.
    """
    from ..problem import concavity

    kw = {}
    if arrival is not None and arrival != problem.arrival:
        kw["arrival"] = arrival
    d = problem.disturbance if disturbance is None else disturbance
    if d == "none":
        if Qwc is not None:
            raise ValueError("Qwc is only used with disturbance='worst_case'")
        if problem.disturbance != "none":
            kw.update(disturbance="none", Qwc=None)
    else:
        if Qwc is None and problem.Qwc is None:
            _, G, _ = concavity(problem.replace(disturbance="worst_case", Qwc=1e12))
            Qwc = QWC_MARGIN * max(float(np.linalg.eigvalsh(G.T @ G).max()), 1e-12)
        kw.update(disturbance="worst_case", Qwc=problem.Qwc if Qwc is None else Qwc)
    return problem.replace(**kw) if kw else problem
