"""The contract between the Python controllers and the generated C, spelled once.

Four tables: the fault bits of a step (``StepInfo.faults`` names, the C's ``<prefix>last_faults()``
bits), the step statuses (``StepInfo.status``, the C's ``<prefix>status``), the QP statuses
(``StepInfo.qp_status``, the C's ``<prefix>last_qp_status()``) and the row kinds of the fixed
constraint pattern (the C runtime's ``RTM_ROW_*``). The controllers, the ctypes binding and the
code generator read them from here; the generated headers' enums and defines are written from
them (:mod:`rtmhempc.codegen.contract_c`), and ``tests/test_contract.py`` compiles C against those
headers and compares every value. docs/architecture.md has the recipe for adding a fault.
"""
from dataclasses import dataclass

__all__ = ["Fault", "Code", "FAULTS", "STEP_STATUSES", "QP_STATUSES", "ROW_KINDS", "fault_names",
           "qp_fault", "by_name", "MEASUREMENT_NONFINITE", "QP_INFEASIBLE", "QP_FAILED",
           "QP_MAX_ITER_REACHED", "QP_NONFINITE", "SOFTENED", "NOMINAL_NONFINITE",
           "QP_INACCURATE", "WORST_CASE_NONCONCAVE", "ARRIVAL_NONFINITE", "REANCHORED",
           "RELINEARISED", "QP_FAULT_PREFIX", "STATUS_OK", "STATUS_FALLBACK", "STATUS_BAD_ARGUMENT",
           "STATUS_SOFTENED"]


@dataclass(frozen=True)
class Fault:
    """One fault of a step.

    Attributes
    ----------
    name : str
        The name in ``StepInfo.faults``.
    bit : int or None
        Its bit in the generated C's ``<prefix>last_faults()``; None for a fault only the
        Python controllers report.
    meaning : str
        One line, written next to the bit in the public header.
    alias : str
        The runtime's macro ``RTM_FAULT_<alias>`` (the public one is ``<PREFIX>FAULT_<NAME>``).
    """

    name: str
    bit: "int | None"
    meaning: str
    alias: str = ""

    @property
    def macro(self):
        """The suffix of the public ``<PREFIX>FAULT_*`` define."""
        return self.name.upper()

    @property
    def runtime_macro(self):
        """The suffix of the runtime's ``RTM_FAULT_*`` alias."""
        return self.alias or self.macro

    def tagged(self, tag=None):
        """The name, or ``<tag>_<name>`` for one part of a step (the independent scheme's
        ``"mhe"`` / ``"mpc"``)."""
        return f"{tag}_{self.name}" if tag else self.name


@dataclass(frozen=True)
class Code:
    """One value of a C enum: ``name`` (the Python string), ``code`` (its value), ``macro`` (the
    enum constant's suffix) and ``meaning`` (its message or comment)."""

    name: str
    code: int
    macro: str
    meaning: str


#: the prefix of a QP status's fault name (``qp_infeasible`` ...; a tagged part uses its tag)
QP_FAULT_PREFIX = "qp"

MEASUREMENT_NONFINITE = Fault("measurement_nonfinite", 1, "a measurement entry was NaN/Inf: missing")
QP_INFEASIBLE = Fault("qp_infeasible", 2, "the hard QP was infeasible")
QP_FAILED = Fault("qp_failed", 4, "the QP solver failed")
QP_MAX_ITER_REACHED = Fault("qp_max_iter_reached", 8, "the QP solver stopped at its iteration cap",
                            alias="QP_MAX_ITER")
QP_NONFINITE = Fault("qp_nonfinite", 16, "the QP data were not finite: not solved")
SOFTENED = Fault("softened", 32, "the softened QP was solved")
NOMINAL_NONFINITE = Fault("nominal_nonfinite", 64, "the nominal was not finite: repaired")
QP_INACCURATE = Fault("qp_inaccurate", 128, "the QP solved inaccurately")
WORST_CASE_NONCONCAVE = Fault("worst_case_nonconcave", 256, "H_w not > 0: w = 0")
ARRIVAL_NONFINITE = Fault("arrival_nonfinite", 512, "the arrival weight was not finite: kept")
REANCHORED = Fault("reanchored", 1024, "repeated fallbacks: the arrival was reset")
RELINEARISED = Fault("relinearised", None, "re-linearised at the last good nominal")

#: every fault, in ``StepInfo.faults`` order of the generated C's bits
FAULTS = (MEASUREMENT_NONFINITE, QP_INFEASIBLE, QP_FAILED, QP_MAX_ITER_REACHED, QP_NONFINITE,
          SOFTENED, NOMINAL_NONFINITE, QP_INACCURATE, WORST_CASE_NONCONCAVE, ARRIVAL_NONFINITE,
          REANCHORED, RELINEARISED)

#: step statuses (``StepInfo.status``; the C's ``<prefix>status`` and its message table)
STEP_STATUSES = (
    Code("ok", 0, "OK", "QP solved (or solved inaccurate), u = first planned input"),
    Code("fallback", 1, "FALLBACK", "QP failed: shifted previous plan clipped to U and dU applied"),
    Code("bad_argument", 2, "BAD_ARGUMENT", "NULL y or u, non-finite u_applied/x_prior/u_prev, "
         "u_prev outside U: nothing done, state unchanged"),
    Code("softened", 3, "SOFTENED", "hard QP infeasible/failed, softened QP solved (last_violation)"),
)

STATUS_OK, STATUS_FALLBACK, STATUS_BAD_ARGUMENT, STATUS_SOFTENED = STEP_STATUSES

#: QP statuses (``StepInfo.qp_status``; the C's ``<prefix>last_qp_status()``)
QP_STATUSES = (
    Code("solved", 0, "QP_SOLVED", "solved"),
    Code("solved_inaccurate", 1, "QP_SOLVED_INACCURATE", "solved to a looser tolerance"),
    Code("max_iter_reached", 2, "QP_MAX_ITER", "stopped at the iteration cap"),
    Code("infeasible", 3, "QP_INFEASIBLE", "infeasible"),
    Code("failed", 4, "QP_FAILED", "failed"),
    Code("none", 5, "QP_NONE", "no QP solved yet"),
    Code("nonfinite", 6, "QP_NONFINITE", "QP data non-finite: not handed to the solver"),
)

#: row kinds of the fixed constraint pattern (condense.py block order; 7..9 the dualised
#: worst-case QP's stationarity, multiplier signs and W box; 10 the pin x_k = x_pin of the
#: independent scheme's MPC)
ROW_KINDS = (
    Code("x_est", 0, "XE", "estimation window states"), Code("x_ctl", 1, "XC", "control window states"),
    Code("x_term", 2, "XT", "terminal state"), Code("v", 3, "V", "measurement noise"),
    Code("w", 4, "W", "process noise"), Code("u", 5, "U", "inputs"), Code("du", 6, "DU", "input rates"),
    Code("wc_eq", 7, "WC_EQ", "worst case: stationarity"),
    Code("wc_lam", 8, "WC_LAM", "worst case: multiplier signs"),
    Code("wc_box", 9, "WC_BOX", "worst case: the W box"),
    Code("pin", 10, "PIN", "the pin x_k = x_pin"),
)


def by_name(table):
    """``{name: code}`` of a table of :class:`Code` (or ``{name: bit}`` of :data:`FAULTS`)."""
    return {e.name: (e.bit if isinstance(e, Fault) else e.code) for e in table}


def fault_names():
    """``((bit, name), ...)`` of the faults the generated C reports, in bit order."""
    return tuple((f.bit, f.name) for f in sorted(FAULTS, key=lambda f: f.bit or 0) if f.bit)


def qp_fault(status, tag=None):
    """The fault of a QP status: ``qp_<status>``, or ``<tag>_<status>`` for one part of a step."""
    return f"{tag or QP_FAULT_PREFIX}_{status}"
