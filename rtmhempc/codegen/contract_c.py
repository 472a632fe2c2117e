"""The C side of :mod:`rtmhempc.contract`: the enums and defines of the generated headers.

:func:`public_contract` is the part of ``<prefix>controller.h`` that a user's code reads (the
step status, the QP status and the fault bits); :func:`runtime_contract` the ``RTM_*`` aliases
of ``<prefix>config.h`` that the hand-written runtime uses (statuses, faults, row kinds).
"""
from .templates import render
from ..contract import FAULTS, QP_STATUSES, ROW_KINDS, STEP_STATUSES

#: the initialiser of a settings struct that is not used (C99 needs one)
ZERO_INIT = "{0}"

__all__ = ["ZERO_INIT", "public_contract", "runtime_contract", "enum_lines", "c_lines", "c_header", "include"]


def enum_lines(P, table):
    """The constants of one enum body (``<P><macro> = <code>,  /* meaning */``)."""
    return [f"    {P}{e.macro} = {e.code},   /* {e.name}: {e.meaning} */" for e in table]


def public_contract(prefix):
    """The status enums and fault bits of the public header (templates/contract.h.in)."""
    P = prefix.upper()
    faults = [(f"FAULT_{f.macro}", f"{f.bit}   /* \"{f.name}\": {f.meaning} */")
              for f in FAULTS if f.bit is not None]
    return render("contract.h.in", p=prefix, step="\n".join(enum_lines(P, STEP_STATUSES)),
                  qp="\n".join(enum_lines(P, QP_STATUSES)), faults="\n".join(c_lines(faults, P)))


def runtime_contract(prefix):
    """The runtime's ``RTM_*`` names of the statuses and faults, and the row kinds, as
    ``(name, value)`` items of :func:`c_lines`."""
    P = prefix.upper()
    names = [(e.macro, f"{P}{e.macro}") for e in STEP_STATUSES + QP_STATUSES]
    names += [(f"FAULT_{f.runtime_macro}", f"{P}FAULT_{f.macro}") for f in FAULTS if f.bit]
    return names + [(f"ROW_{k.macro}", str(k.code)) for k in ROW_KINDS]


def c_lines(items, prefix="RTM_"):
    """Header lines of ``items``: a ``(name, value)`` pair is ``#define <prefix><name> <value>``,
    a string is kept as it is."""
    return [f"#define {prefix}{it[0]} {it[1]}" if isinstance(it, tuple) else it for it in items]


def include(name, system=False):
    """An include line (``<name>`` when ``system``)."""
    return f"#include <{name}>" if system else f'#include "{name}"'


def c_header(guard, comment, items):
    """A whole header: the comment, the include guard around :func:`c_lines` of ``items``."""
    return "\n".join([f"/* {comment} */", f"#ifndef {guard}", f"#define {guard}", "",
                      *c_lines(items), "", f"#endif /* {guard} */", ""])
