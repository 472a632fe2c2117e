"""The command line as a user runs it: demo, validate and codegen write their reports."""
import json

from rtmhempc.cli import main


def test_demo_writes_table_plot_and_json(tmp_path, capsys):
    rep = tmp_path / "demo.json"
    assert main(["demo", "--steps", "15", "--out", str(tmp_path), "--json", str(rep)]) == 0
    out = capsys.readouterr().out
    assert "simultaneous" in out and "independent" in out and "nlp" in out
    assert (tmp_path / "demo.png").stat().st_size > 10_000
    d = json.loads(rep.read_text())
    assert set(d["closed_loop"]) == {"simultaneous", "independent", "nlp"}
    assert len(d["series"]["abs_du"]) == 15
    assert d["per_step"]["violation"]["max"] < 1e-4


def test_validate_cubic_with_sqp_iterations(tmp_path):
    rep = tmp_path / "v.json"
    assert main(["validate", "--example", "cubic", "--x0", "0.766", "--prior", "-2.5", "--steps", "20",
                 "--sqp-iterations", "20", "--out", str(tmp_path), "--json", str(rep)]) == 0
    d = json.loads(rep.read_text())
    # iterated LTV-QP and NLP solve the same problem: the per-step gaps are tiny
    assert d["per_step"]["abs_du"]["median"] < 1e-4
    assert (tmp_path / "validate.png").exists()


def test_codegen_host_report(tmp_path):
    rep = tmp_path / "c.json"
    assert main(["codegen", "--example", "cubic", "--precision", "double", "--target", "host",
                 "--steps", "30", "--json", str(rep), "--out", str(tmp_path / "gen")]) == 0
    d = json.loads(rep.read_text())
    assert d["max_abs_u_diff"] < 1e-6 and d["steps"] == 30


def test_codegen_modes_flags(tmp_path, capsys):
    rep = tmp_path / "m.json"
    assert main(["codegen", "--example", "vdp", "--Ne", "5", "--Nc", "5", "--arrival", "adaptive",
                 "--disturbance", "worst_case", "--steps", "40", "--json", str(rep),
                 "--out", str(tmp_path / "gen")]) == 0
    d = json.loads(rep.read_text())
    assert d["arrival"] == "adaptive" and d["disturbance"] == "worst_case"
    assert d["max_abs_u_diff"] < 1e-6 and d["steps"] == 40
    assert "disturbance=worst_case" in capsys.readouterr().out
    header = (tmp_path / "gen" / "gen" / "vdp_modes.h").read_text()
    assert "#define RTM_ARRIVAL 2" in header and "#define RTM_WORST_CASE 1" in header


def test_budget_modes_flags(tmp_path):
    """The budget tool measures the controller with the given modes (callgrind replay)."""
    assert main(["budget", "--example", "vdp", "--Ne", "5", "--Nc", "5", "--arrival", "ekf",
                 "--disturbance", "worst_case", "--steps", "10",
                 "--build-dir", str(tmp_path)]) == 0
    header = next(tmp_path.rglob("*modes.h")).read_text()
    assert "#define RTM_ARRIVAL 1" in header and "#define RTM_WORST_CASE 1" in header
