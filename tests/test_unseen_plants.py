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
    prefix twotank_, C = Python over 120 steps (measured 1.2e-13), every C step ok."""
    out = tmp_path / "j.json"
    assert main(["codegen", "--problem", f"{DATA / 'two_tank.py'}:make", "--out", str(tmp_path / "o"),
                 "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["prefix"] == "twotank_" and rep["max_abs_u_diff"] < 1e-6
    assert rep["c_statuses"] == {"ok": 120}     # the C step's statuses (printed when not all ok)


def test_cli_codegen_known_and_estimated_parameters(tmp_path, capsys):
    """`rtmhempc codegen --problem` on a model with a known parameter (n_p = 1): its closed loop
    runs the model with p = 0, as the Python reference (measured 3.1e-13; it called F(x, u) of
    a model whose F takes p); with an estimated one (n_theta = 1) the model is not a plant:
    without --measurements a clear error naming the option, with them C = Python (2.7e-13)."""
    out = tmp_path / "p.json"
    assert main(["codegen", "--problem", f"{DATA / 'two_tank.py'}:make_known_p",
                 "--out", str(tmp_path / "p"), "--json", str(out), "--steps", "40"]) == 0
    assert json.loads(out.read_text())["max_abs_u_diff"] < 1e-6
    theta = f"{DATA / 'two_tank.py'}:make_theta"
    assert main(["codegen", "--problem", theta, "--out", str(tmp_path / "t")]) == 2
    assert "--measurements FILE" in capsys.readouterr().err
    tank = _plant("two_tank")
    p, x0, xp = tank.make_theta()
    y = rm.closed_loop(rm.SimultaneousController(p, xp), x0, 30, plant=tank.model()).y
    np.save(tmp_path / "y.npy", y)
    assert main(["codegen", "--problem", theta, "--out", str(tmp_path / "t"), "--json", str(out),
                 "--measurements", str(tmp_path / "y.npy")]) == 0
    assert json.loads(out.read_text())["max_abs_u_diff"] < 1e-6


@pytest.mark.parametrize("command", [["validate", "--steps", "5"], ["realtime", "--steps", "5"],
                                     ["budget", "--steps", "5"],
                                     ["codegen", "--target", "cortex-m4", "--out", "unused"]])
def test_cli_problem_without_a_plant(command, capsys):
    """A problem with estimated parameters or offset_free (its model is not the plant): every
    command that would run a closed loop on it refuses before any work, with the way out (the
    Python API's plant=; --measurements where the command takes them), not the library's
    "pass plant=Model(...)" the command line cannot do."""
    assert main(command + ["--problem", f"{DATA / 'two_tank.py'}:make_theta"]) == 2
    err = capsys.readouterr().err
    assert "has no plant on the command line" in err and "plant=Model(...)" in err
    assert ("--measurements FILE" in err) == (command[0] in ("codegen", "budget"))


def test_independent_offset_free_output_in_c(tmp_path):
    """scheme="independent" with offset_free="output": the output disturbance d does not move the
    states, so the MPC's pinned d had no cost and a singular H, which the C DAQP (no proximal
    regularisation) failed on at every step (status fallback, u = 0) while Python's regularised
    it. Now decoupled at its pin: C = Python over 60 steps on the two tanks with a 10 % weaker
    pump (measured 2.4e-12), every step ok, the levels brought to the set point."""
    tank = _plant("two_tank")
    p, x0, xp = tank.make()
    p = p.replace(offset_free="output")
    plant = tank.model()
    g = rm.codegen.generate(p, tmp_path, scheme="independent", prefix="tko_", verbose=False)
    c = g.build(build_dir=tmp_path / "b", x_prior=xp)
    py = rm.IndependentController(p, xp)
    x = np.array(x0, float)
    for k in range(60):
        y = np.asarray(plant.h(x)).ravel()
        up, uc = py.step(y), c.step(y)
        np.testing.assert_allclose(uc, up, atol=1e-6, rtol=0, err_msg=f"u, step {k}")
        np.testing.assert_allclose(c.d_hat, py.d_hat, atol=1e-6, rtol=0)
        assert c.last.status == py.last.status == "ok", k
        x = np.asarray(plant.F(x, [0.9 * up[0], up[1]])).ravel()
    np.testing.assert_allclose(x, tank.X_REF, atol=2e-2)


def test_design_needs_a_definite_qc(capsys):
    """stiff_chain weighs its actuator state with 0 (Qc PSD): Theorem 1's design divides by
    lambda_min(Qc); the error names Qc instead of asking for an x0 away from x_ref (x0 is)."""
    assert main(["design", "--problem", f"{DATA / 'stiff_chain.py'}:make", "--out", "unused"]) == 2
    err = capsys.readouterr().err
    assert "Qc must be positive definite" in err and "away from x_ref" not in err


@pytest.mark.parametrize("command", [["validate", "--steps", "5"], ["codegen", "--out", "unused"]])
def test_cli_u_bounds_excluding_zero(command, capsys):
    """A pump with a minimum flow (U excludes 0): the commands start every controller from
    u_prev = 0 and have no option for another; refused up front naming u_bounds and u_prev
    (codegen generated the tree, then failed in <prefix>init with "non-finite in double or
    u_prev outside u_bounds")."""
    assert main(command + ["--problem", f"{DATA / 'two_tank.py'}:make_min_flow"]) == 2
    err = capsys.readouterr().err
    assert "exclude u = 0" in err and "u_prev" in err


def test_problem_reference_trajectory_points_to_step():
    """A set-point trajectory given to the Problem (a set point there) names step(), not
    "x_ref has 33 entries, expected 3"."""
    p, _, _ = _plant("two_tank").make()
    with pytest.raises(ValueError, match=r"x_ref of a Problem is a set point \(3,\).*step\(x_ref"):
        p.replace(x_ref=np.tile(p.x_ref, (p.Nc + 1, 1)))
    with pytest.raises(ValueError, match=r"u_ref of a Problem is a set point \(2,\).*step\(u_ref"):
        p.replace(u_ref=np.tile(p.u_ref, (p.Nc, 1)))
