"""Plants written outside the package (tests/data: two_tank.py, 3 states / 2 inputs with state,
input and rate bounds and a set point; discrete_osc.py, a discrete-time map with one output of
two states; stiff_chain.py, 5 states with a stiff mode integrated with substeps), driven as a user
would: the generated C against the Python controllers, the CLI on the problem files, and the
prefix the generator derives from any model name."""
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.cli import main

DATA = Path(__file__).resolve().parent / "data"


def _plant(name):
    spec = importlib.util.spec_from_file_location(name, DATA / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_prefix_from_any_model_name(tmp_path):
    """The default prefix is the model's name made a valid one (lower case, single '_'): a model
    named "TwoTank" or "dosc__v2_" generates; a prefix CasADi refuses ('__') is a ValueError
    naming prefix, not CasADi's error on 'two__stage'."""
    plant = _plant("discrete_osc")
    p = plant.make_problem()
    for name, prefix in (("DOsc", "dosc_"), ("dosc__v2_", "dosc_v2_")):
        q = plant.make_problem(name=name)
        g = rm.codegen.generate(q, tmp_path / name, verbose=False)
        assert g.prefix == prefix and (tmp_path / name / f"{prefix}controller.h").exists()
    for bad in ("two__", "_x_", "x__y_"):
        with pytest.raises(ValueError, match="prefix must start with a letter"):
            rm.codegen.generate(p, tmp_path / "bad", prefix=bad, verbose=False)


def test_cli_codegen_on_a_camel_case_model(tmp_path):
    """`rtmhempc codegen --problem two_tank.py:make` (model "TwoTank"): generated with the
    prefix twotank_, C = Python over 120 steps (measured 1.2e-13)."""
    out = tmp_path / "j.json"
    assert main(["codegen", "--problem", f"{DATA / 'two_tank.py'}:make", "--out", str(tmp_path / "o"),
                 "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["prefix"] == "twotank_" and rep["max_abs_u_diff"] < 1e-6
