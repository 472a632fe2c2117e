"""The Python and C sides of rtmhempc.contract agree: a program compiled against a generated
tree's headers prints every status, fault bit and row kind, and the runtime's message tables and
fault uses match the Python tables."""
import re
import subprocess

import pytest

import rtmhempc as rm
from rtmhempc import contract
from rtmhempc.codegen import binding
from rtmhempc.codegen.generator import RUNTIME_DIR

PROBE = r"""
#include <stdio.h>
#include "rtm_config.h"
int main(void)
{
%s
    return 0;
}
"""


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    out = tmp_path_factory.mktemp("contract") / "gen"
    rm.codegen.generate(rm.examples.van_der_pol_problem(Ne=4, Nc=4), out, prefix="ct_")
    return out


def _printed(tree, names):
    """``{C expression: value}`` of ``names`` printed by a program built against ``tree``."""
    body = "\n".join(f'    printf("%s %%ld\\n", (long)({n}));' % n for n in names)
    src = tree / "probe.c"
    src.write_text(PROBE % body)
    exe = tree / "probe"
    binding.run(["cc", "-std=c99", "-Wall", "-Werror", f"-I{tree}", str(src), "-o", str(exe)])
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    return {line.rsplit(" ", 1)[0]: int(line.rsplit(" ", 1)[1]) for line in out.splitlines()}


def test_generated_headers_hold_the_python_values(tree):
    want = {f"CT_{s.macro}": s.code for s in contract.STEP_STATUSES + contract.QP_STATUSES}
    want.update({f"RTM_{s.macro}": s.code for s in contract.STEP_STATUSES + contract.QP_STATUSES})
    want.update({f"CT_FAULT_{f.macro}": f.bit for f in contract.FAULTS if f.bit})
    want.update({f"RTM_FAULT_{f.runtime_macro}": f.bit for f in contract.FAULTS if f.bit})
    want.update({f"RTM_ROW_{k.macro}": k.code for k in contract.ROW_KINDS})
    assert _printed(tree, list(want)) == want


def test_fault_bits_are_distinct_powers_of_two():
    bits = [f.bit for f in contract.FAULTS if f.bit is not None]
    assert len(set(bits)) == len(bits)
    assert all(b > 0 and b & (b - 1) == 0 for b in bits)
    assert len({f.name for f in contract.FAULTS}) == len(contract.FAULTS)
    assert binding.FAULT_BITS == tuple(sorted(binding.FAULT_BITS))


def _c_strings(text, array):
    body = re.search(array + r"\[\]\s*=\s*\{(.*?)\};", text, re.S).group(1)
    return re.findall(r'"((?:[^"\\]|\\.)*)"', body)


def test_runtime_message_tables_follow_the_status_tables():
    step = (RUNTIME_DIR / "rtm_step.c").read_text()
    assert _c_strings(step, "qp_status_msg") == [s.name for s in contract.QP_STATUSES]
    msgs = _c_strings(step, "status_msg")
    assert len(msgs) == len(contract.STEP_STATUSES)
    for s, m in zip(contract.STEP_STATUSES, msgs):
        assert m.split(":")[0].replace(" ", "_").startswith(s.name), (s.name, m)


def test_runtime_uses_only_contract_names():
    """Every RTM_FAULT_* / RTM_ROW_* the runtime uses is generated from the tables."""
    known = {f"RTM_FAULT_{f.runtime_macro}" for f in contract.FAULTS if f.bit}
    known |= {f"RTM_ROW_{k.macro}" for k in contract.ROW_KINDS}
    used = set()
    for path in RUNTIME_DIR.glob("*.[ch]"):
        used |= set(re.findall(r"\bRTM_(?:FAULT|ROW)_[A-Z_]+\b", path.read_text()))
    assert used <= known, sorted(used - known)
    assert {"RTM_FAULT_QP_MAX_ITER", "RTM_ROW_PIN", "RTM_ROW_WC_EQ"} <= used


def test_python_fault_names_come_from_the_table():
    assert contract.qp_fault("infeasible") == contract.QP_INFEASIBLE.name
    assert contract.qp_fault("failed", "mhe") == "mhe_failed"
    assert contract.REANCHORED.tagged("mpc") == "mpc_reanchored"
    names = {f.name for f in contract.FAULTS}
    assert {contract.qp_fault(s.name) for s in contract.QP_STATUSES
            if s.name in ("infeasible", "failed", "max_iter_reached", "nonfinite")} <= names
