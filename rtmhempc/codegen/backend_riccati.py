"""The structured (Riccati) back end of generated code: its settings and ``RTM_RC_*`` sizes.
"""
from __future__ import annotations

import numpy as np

from .ctext import repr_float


#: stopping rule of the structured path in float (the double one, 1e-10 / 1e-16, is below the
#: round-off of float: every constrained step would end at the cap)
RICCATI_FLOAT = dict(tol=1e-5, mu_tol=1e-9)



def riccati_codegen_settings(solver_options=None, precision="double"):
    """Settings of the generated structured path: ``riccati.RICCATI_DEFAULTS`` (what
    ``RiccatiBackend`` uses in Python; in float :data:`RICCATI_FLOAT` over them), then
    ``solver_options`` (validated as the back end)."""
    from ..qp import RiccatiBackend

    if solver_options is not None and not isinstance(solver_options, dict):
        raise TypeError("solver_options must be a dict of riccati settings")
    base = dict(RICCATI_FLOAT) if precision == "float" else {}
    be = RiccatiBackend(None, dict(base, **(solver_options or {})))
    return dict(be.options, unconstrained_first=be.unconstrained_first)



def _riccati_config(cond, opts, soft_opts, riccati):
    """``RTM_RC_*`` of the structured path (rtm_riccati.c): the stage sizes it is compiled
    for, the sides' buffer, the soft rates, the iteration caps and tolerances."""
    if not riccati:
        return [("QP_RICCATI", "0")]
    from ..riccati import SOFT_REGULARISATION
    from ..soft import soft_rates

    nx, nu, Ne, Nc = cond.nx, cond.nu, cond.Ne, cond.Nc
    rate = bool(Nc) and (cond.problem.Rd is not None or len(cond.di) > 0)
    carry = rate or cond.blocked          # control nodes carrying u_{i-1} (stages.node_dim)
    nv = len(cond.vi)
    nw = cond.base.nw                     # noise components per stage (Problem(G=...))
    nqm = max(nw if Ne else 0, nu if Nc else 0) + nv
    nnz_G = nx if cond.G is None else int(np.count_nonzero(cond.G))
    x_rate, v_rate = soft_rates(cond.problem, cond.phi, cond.vlo, cond.vup)
    fr = lambda v: repr_float(v, 17)  # noqa: E731
    so = soft_opts or opts
    return [("QP_RICCATI", "1"),
            ("RC_RATE", 1 if rate else 0),
            ("RC_NXM", nx + (nu if carry else 0)),
            ("RC_NQM", max(nqm, 1)),
            ("RC_NV", nv),
            # nonzeros of a stage's [B A] (rtm_riccati.c): A and G (estimation), A and B
            # plus the carried inputs' identity (control), and the Gram matrices' side
            ("RC_NNZ", nx * nx + max(nnz_G if Ne else 0, nx * nu + nu if Nc else 0)),
            ("RC_GRM", max(nx, nu, 1)),
            ("RC_SBUF", max(2 * cond.m_rows + 2 * nv * (Ne + 1), 1)),
            ("RC_XRATE", fr(x_rate)), ("RC_VRATE", fr(v_rate)),
            ("RC_REG", fr(SOFT_REGULARISATION)),
            ("RC_ITER", int(opts['iter_limit'])),
            ("RC_SOFT_ITER", int(so['iter_limit'])),
            ("RC_TOL", fr(opts['tol'])), ("RC_MU_TOL", fr(opts['mu_tol']))]
