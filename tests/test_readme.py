"""README.md's Usage snippet, extracted and run as written (every line of it)."""
import pathlib
import re

import numpy as np

import rtmhempc as rm

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def usage_snippet():
    """The ```python block under '## Usage' of README.md."""
    text = README.read_text()
    usage = text[text.index("## Usage"):]
    blocks = re.findall(r"```python\n(.*?)```", usage, re.S)
    assert blocks, "README.md: no ```python block under ## Usage"
    return blocks[0]


def test_readme_usage_snippet_runs_and_regulates(capsys):
    code = usage_snippet()
    assert "rm.SimultaneousController(problem" in code and "ctrl.step(y)" in code
    np.random.seed(0)
    ns = {"__name__": "readme_usage"}
    exec(compile(code, str(README), "exec"), ns)
    ctrl, x = ns["ctrl"], ns["x"]
    assert isinstance(ns["ref"], rm.NLPController) and isinstance(ns["ind"], rm.IndependentController)
    assert isinstance(ctrl, rm.SimultaneousController) and ctrl.last.status == "ok"
    assert ctrl.last.k == 100                                    # 100 loop steps, then one more
    assert np.abs(x).max() < 0.05, x                             # regulated from (1.5, -1)
    np.testing.assert_array_equal(ctrl.x_ref[0], [0.0, 0.5])     # the new set point is held
    np.testing.assert_array_equal(ctrl.u_ref[0], [1.0])
    assert "StepInfo(" in capsys.readouterr().out                # print(ctrl.last)
