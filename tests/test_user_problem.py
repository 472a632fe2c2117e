"""Every command on a user's own problem file (tests/data/my_plant.py: 3 states, 2 inputs,
2 outputs, input bounds only; none of the package's examples), the replay's bound/divergence
checks and the budget's refusal, and the M4 build/replay public API under QEMU."""
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.codegen import budget
from rtmhempc.codegen import target as ct
from rtmhempc.cli import main
from rtmhempc.problem_file import load_problem

PLANT = Path(__file__).resolve().parent / "data" / "my_plant.py"
MAKE = f"{PLANT}:make"

UNSTABLE = '''
import numpy as np
import rtmhempc as rm

def make(bounded=False):
    m = rm.Model(lambda x, u: [x[0] + u[0]], lambda x: x[0], 1, 1, 1, Ts=0.1, name="unst")
    extra = dict(x_bounds=(-1.0, 1.0)) if bounded else {}
    p = rm.Problem(m, 5, 5, 0.5, P0=1e3, Qe=10.0, Re=100.0, Qc=1.0, Rc=1.0, S=1.0,
                   u_bounds=(-0.1, 0.1), **extra)
    return p, np.array([0.9 if bounded else 5.0]), np.zeros(1)

def make_bounded():
    return make(True)

def not_a_problem():
    return 42
'''


@pytest.fixture(scope="module")
def unstable(tmp_path_factory):
    f = tmp_path_factory.mktemp("user") / "unstable.py"
    f.write_text(UNSTABLE)
    return f


@pytest.fixture(scope="module")
def plant():
    return load_problem(MAKE)


def test_load_problem_file(plant, unstable):
    assert plant.problem.model.nx == 3 and plant.problem.model.nu == 2
    np.testing.assert_array_equal(plant.x0, [0.6, 0.0, 0.8])
    only = load_problem(f"{PLANT}:make_problem")
    assert only.x0 is None and only.x_prior is None
    with pytest.raises(ValueError, match="FILE.py:FUNC"):
        load_problem(str(PLANT))
    with pytest.raises(ValueError, match="does not exist"):
        load_problem("nowhere.py:make")
    with pytest.raises(ValueError, match="no function 'nope'"):
        load_problem(f"{PLANT}:nope")
    with pytest.raises(TypeError, match="must return an rtmhempc.Problem"):
        load_problem(f"{unstable}:not_a_problem")
    # a bad --x0 length is a clear CLI error (exit 2), not a traceback
    assert main(["validate", "--problem", MAKE, "--x0", "1", "2", "--steps", "2"]) == 2


def test_replay_object_and_measurement_files(plant, tmp_path):
    p = plant.problem
    rp = budget.replay_measurements(p, steps=30, x0=plant.x0, x_prior=plant.x_prior)
    assert isinstance(rp, ct.Replay) and rp.ok and rp.y.shape == (30, 2)
    assert rp.x.shape == (31, 3) and np.abs(rp.u).max() <= 1.5 + 1e-9
    np.save(tmp_path / "y.npy", rp.y)
    np.savetxt(tmp_path / "y.csv", rp.y, delimiter=",", header="angle,temperature", comments="")
    for f in ("y.npy", "y.csv"):
        np.testing.assert_allclose(ct.load_measurements(tmp_path / f, 2), rp.y, rtol=1e-15)
    with pytest.raises(ValueError, match="ny=3"):
        ct.load_measurements(tmp_path / "y.npy", 3)
    with pytest.raises(ValueError, match=".npy or .csv"):
        ct.load_measurements(PLANT, 2)
    # the Python reference on the recorded measurements reproduces the closed loop's inputs
    ref = ct.reference_on_measurements(p, tmp_path / "y.csv", plant.x_prior)
    assert ref.x is None and ref.ok
    np.testing.assert_allclose(ref.u, rp.u, atol=1e-9)


def test_replay_warns_and_budget_refuses_when_the_loop_diverges(unstable, tmp_path):
    spec = load_problem(f"{unstable}:make")
    with pytest.warns(RuntimeWarning, match="diverges"):
        rp = ct.record_closed_loop(spec.problem, spec.x0, spec.x_prior, 60)
    assert rp.diverged and not rp.ok
    with pytest.warns(RuntimeWarning):
        rep = budget.check(spec.problem, "host", budget=1.0, steps=60, x0=spec.x0,
                           x_prior=spec.x_prior, build_dir=tmp_path / "b")
    # the counts alone fit one second easily: the refusal comes from the replay
    assert rep.time_bound < 1.0 and not rep.passed and "diverges" in rep.refused
    assert "REFUSED" in rep.table()
    bounded = load_problem(f"{unstable}:make_bounded")
    with pytest.warns(RuntimeWarning, match="leaves the state bounds"):
        rb = ct.record_closed_loop(bounded.problem, bounded.x0, bounded.x_prior, 12)
    assert rb.left_bounds and not rb.diverged


def test_cli_budget_on_user_problem(tmp_path):
    js = tmp_path / "b.json"
    assert main(["budget", "--problem", MAKE, "--target", "host", "--steps", "20",
                 "--build-dir", str(tmp_path / "b"), "--json", str(js)]) == 0
    d = json.loads(js.read_text())
    assert d["problem"]["model"] == "myplant" and d["steps"] == 20 and d["passed"]
    assert d["refused"] == "" and d["iterations_max"] > 0      # the input bound is active


def test_cli_codegen_host_with_measurements(plant, tmp_path):
    rp = ct.record_closed_loop(plant.problem, plant.x0, plant.x_prior, 25)
    np.savetxt(tmp_path / "y.csv", rp.y, delimiter=",")
    js = tmp_path / "c.json"
    assert main(["codegen", "--problem", MAKE, "--target", "host", "--measurements",
                 str(tmp_path / "y.csv"), "--out", str(tmp_path / "g"), "--json", str(js)]) == 0
    d = json.loads(js.read_text())
    assert d["steps"] == 25 and d["max_abs_u_diff"] < 1e-6 and d["replay_ok"]
    assert d["dims"]["nx"] == 3 and d["prefix"] == "myplant_"


def test_cli_codegen_cortex_m4_qemu_on_user_problem(tmp_path, capsys):
    js = tmp_path / "m4.json"
    assert main(["codegen", "--problem", MAKE, "--precision", "float", "--target", "cortex-m4",
                 "--qemu", "--steps", "40", "--flash", "20000", "--out", str(tmp_path / "g"),
                 "--json", str(js)]) == 0
    out = capsys.readouterr().out
    d = json.loads(js.read_text())
    assert d["steps"] == 40 and d["replay_ok"] and d["fallback_steps"] == 0
    # float on the M4F against the double Python reference (stated tolerance 0.05 on |u| <= 1.5)
    assert d["max_abs_u_diff"] < 0.05
    # the size report came before the build and warned about the 20 kB flash budget
    assert out.index("estimated static bytes") < out.index("firmware")
    assert len(d["over_budget"]) == 1 and "flash" in d["over_budget"][0]
    est = d["size_estimate"]
    # estimate against arm-none-eabi-size (this plant is not one the code model was fitted on):
    # measured -9 % flash, +0.1 % RAM
    assert abs(est["flash_bytes"] - d["flash_bytes"]) < 0.15 * d["flash_bytes"]
    ram = d["data_bytes"] + d["bss_bytes"]
    assert abs(est["ram_bytes"] - ram) < 0.03 * ram


def test_m4_public_api_replay(plant, tmp_path):
    p = plant.problem
    gen = rm.codegen.generate(p, tmp_path / "gen", precision="float", target="cortex-m4",
                              verbose=False)
    rp = ct.record_closed_loop(p, plant.x0, plant.x_prior, 15, solver_options=gen.solver_options)
    res = ct.replay_cortex_m4(gen, rp, tmp_path / "m4")
    rep = res.report(rp.u)
    assert rep["steps"] == 15 and rep["max_abs_u_diff"] < 0.05 and res.stack_bytes > 0
    with pytest.raises(ValueError, match="ny=2"):
        ct.build_cortex_m4(gen, tmp_path / "bad", np.zeros((3, 3)))


def test_cli_validate_realtime_design_demo_on_user_problem(tmp_path):
    v = tmp_path / "v.json"
    assert main(["validate", "--problem", MAKE, "--steps", "12", "--out", str(tmp_path),
                 "--json", str(v)]) == 0
    d = json.loads(v.read_text())
    # one LTV-QP per step against the NLP: off by 0.08 at the first sample (the nominal is
    # the prior), 7e-5 median
    assert len(d["series"]["abs_du"]) == 12 and d["per_step"]["abs_du"]["median"] < 1e-3
    assert d["per_step"]["abs_du"]["max"] < 0.2 and d["per_step"]["violation"]["max"] < 1e-6
    r = tmp_path / "r.json"
    assert main(["realtime", "--problem", MAKE, "--steps", "20", "--out", str(tmp_path),
                 "--json", str(r)]) == 0
    d = json.loads(r.read_text())
    assert d["ticks"] == 20 and d["rate_hz"] == pytest.approx(10.0)
    g = tmp_path / "d.json"
    assert main(["design", "--problem", MAKE, "--N-max", "3", "--steps", "6", "--out",
                 str(tmp_path), "--json", str(g)]) == 0
    d = json.loads(g.read_text())
    assert set(d["control"]) == {"simultaneous", "independent"}
    assert d["control"]["simultaneous"]["x0"] == [0.6, 0.0, 0.8]
    assert main(["demo", "--problem", MAKE, "--steps", "6", "--out", str(tmp_path)]) == 0


def test_generate_warns_over_budget_before_compiling(plant, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)                  # a relative output directory, as on the CLI
    with pytest.warns(rm.codegen.MemoryBudgetWarning, match="RAM"):
        gen = rm.codegen.generate(plant.problem, "g", target="cortex-m4", precision="float",
                                  ram=1000)
    assert "nz=43, m=16" in capsys.readouterr().out
    # the generated arrays are counted (DAQP's static workspace and the condensed data: .bss;
    # with qp_solver="osqp" its workspace alone holds > 10 kB of .data; 18 452 B of .bss with
    # the lean dense kernels of 7785908, more before them). With ram=1000 the structured
    # tree does not fit either, so the default stays dense and warns.
    assert gen.qp_solver == "daqp" and gen.sizes.sections[".bss"] > 15_000
    assert gen.sizes.over_budget(flash=10 ** 7) == []
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rm.codegen.generate(plant.problem, tmp_path / "g2", ram=10 ** 7, verbose=False)
    with pytest.raises(ValueError, match="flash"):
        rm.codegen.generate(plant.problem, tmp_path / "g3", flash=-1)
