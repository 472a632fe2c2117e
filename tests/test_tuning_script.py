"""Smoke test of benchmarks/tuning.py, the script behind docs/tuning.md (short runs)."""
import importlib.util
import json
import pathlib

import numpy as np

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "tuning.py"


def _load():
    spec = importlib.util.spec_from_file_location("tuning_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_quick_run_writes_every_part(tmp_path, capsys):
    out = tmp_path / "tuning.json"
    res = _load().main(["--quick", "--json", str(out)])
    saved = json.loads(out.read_text())
    assert set(saved) == {"solver", "weights", "windows", "substeps", "horizons"}
    assert "1. weights" in capsys.readouterr().out
    # the same cases as the page: both controllers at both weight levels, phi and Qe sweeps, Ne sweep
    cases = {(r["case"], r["controller"], r["phi"]) for r in res["weights"]}
    assert ("Qe = Re = 1e3", "independent", 0.85) in cases
    assert ("Qe = Re = 1e5 (x100)", "simultaneous", 0.85) in cases
    assert [r["Ne"] for r in res["windows"]] == [2, 5, 10, 20]
    for r in res["weights"] + res["windows"]:
        assert r["steps"] == 20 and r["cond_H_median"] > 1
    # r = phi min(Qe, Re) / ((1 - phi) max Qc) with max Qc = 40
    r0 = next(r for r in res["weights"] if r["case"] == "Qe = Re = 1e3" and r["phi"] == 0.85)
    assert np.isclose(r0["ratio"], 0.85 * 1e3 / (0.15 * 40))
    assert len(res["horizons"]["omega"]) == 4      # N_max = 3 in the quick run, index 0 unused


def test_rk4_substeps_table_against_the_exact_lag():
    rows = {r["substeps"]: r for r in _load().substeps()}
    assert not rows[1]["stable"] and not rows[3]["stable"] and rows[4]["stable"]
    # RK4 stability polynomial at z = -h/tau, and 10 substeps within 25 % of exp(-10)
    z = -rows[2]["h_over_tau"]
    assert np.isclose(rows[2]["F(1, 0)"], (1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) ** 2)
    assert abs(rows[10]["F(1, 0)"] / rows[10]["exact"] - 1) < 0.25
