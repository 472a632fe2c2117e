"""The C side of :mod:`rtmhempc.contract`: the enums and defines of the generated headers.

:func:`public_contract` is the part of ``<prefix>controller.h`` that a user's code reads (the
step status, the QP status and the fault bits); :func:`runtime_contract` the ``RTM_*`` aliases
of ``<prefix>config.h`` that the hand-written runtime uses (statuses, faults, row kinds).
"""
from ..contract import FAULTS, QP_STATUSES, ROW_KINDS, STEP_STATUSES

__all__ = ["public_contract", "runtime_contract", "enum_lines"]


def enum_lines(P, table):
    """The constants of one enum body (``<P><macro> = <code>,  /* meaning */``)."""
    return [f"    {P}{e.macro} = {e.code},   /* {e.name}: {e.meaning} */" for e in table]


def public_contract(prefix):
    """The status enums and fault bits of the public header, as lines."""
    p, P = prefix, prefix.upper()
    faults = [f for f in FAULTS if f.bit is not None]
    return ["/* step status (message table: {}status_message) */".format(p),
            "typedef enum {", *enum_lines(P, STEP_STATUSES), f"}} {p}status;", "",
            "/* QP status of the last step (message table: {}qp_status_message) */".format(p),
            "enum {", *enum_lines(P, QP_STATUSES), "};", "",
            "/* fault bits of the last step ({}last_faults): StepInfo.faults names */".format(p),
            *(f"#define {P}FAULT_{f.macro} {f.bit}   /* \"{f.name}\": {f.meaning} */"
              for f in faults)]


def runtime_contract(prefix):
    """The runtime's ``RTM_*`` names of the statuses and faults, and the row kinds, as lines."""
    P = prefix.upper()
    names = [(e.macro, f"{P}{e.macro}") for e in STEP_STATUSES + QP_STATUSES]
    names += [(f"FAULT_{f.runtime_macro}", f"{P}FAULT_{f.macro}") for f in FAULTS if f.bit]
    names += [(f"ROW_{k.macro}", str(k.code)) for k in ROW_KINDS]
    return [f"#define RTM_{a} {b}" for a, b in names]
