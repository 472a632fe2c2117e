"""Horizon design: the formulas, a short simulated design, the CLI."""
import json
import math

import numpy as np
import pytest

from rtmhempc import design
from rtmhempc.cli import main


def test_nc_formula():
    L, d, dw = 3.0, 1.0, 0.1
    expect = math.ceil(1 + math.log(d * (L - 1) / (1 - dw)) / math.log(L / (L - 1)))
    assert design.nc_formula(L, d, dw) == expect == 3
    assert design.nc_formula(1.0) == 1
    # the bound it guarantees: delta (L-1) ((L-1)/L)^Nc + Dw < 1
    for L in (1.5, 5.0, 40.0):
        N = design.nc_formula(L, 1.0, 0.1)
        assert (L - 1) * ((L - 1) / L) ** N + 0.1 < 1
        assert (L - 1) * ((L - 1) / L) ** (N - 2) + 0.1 >= 1 or N <= 2
    with pytest.raises(ValueError, match="Delta"):
        design.nc_formula(2.0, 1.0, 1.0)


def test_ne_formula_paper_parameters():
    # P = P0 = 1e5, Qe = 15, Re = 1e3, a = 1, g = 3 * 0.8^3, K = 0.7326 (the paper's K)
    assert design.ne_formula(1e-5, 15.0, 1e3, 1.0, 3 * 0.8 ** 3, 0.7326) == 17
    # the N_e grows with the arrival weight P^-1 (what the arrival cost reaches)
    assert design.ne_formula(14.78, 15.0, 1e3, 1.0, 3 * 0.8 ** 3, 0.7346) == 52
    with pytest.raises(ValueError):
        design.ne_formula(1.0, 1.0, 1.0, 1.0, 1.0, 0.0)


def test_short_design_cubic_and_cli(tmp_path):
    res = design.design_example("cubic", "S01", N_max=4, steps=6, est_steps=20, Ne=5,
                                out=str(tmp_path))
    for name in ("simultaneous", "independent"):
        c = res["control"][name]
        assert len(c["omega"]) == 5 and c["L"] >= 1 and c["Nc"] >= 1
        assert c["L_i"][0] == pytest.approx(1.0)          # S = Qc
        e = res["estimation"][name]
        assert e["K_min"] > 0
        assert {r["source"].split()[0] for r in e["rows"]} == {"fixed", "ekf", "adaptive"}
        assert all(r["Ne"] >= 16 for r in e["rows"])
    assert all((tmp_path / p.split("/")[-1]).exists() for p in res["plots"])
    js = tmp_path / "d.json"
    rc = main(["design", "--example", "vdp", "--N-max", "2", "--steps", "4", "--json", str(js),
               "--out", str(tmp_path)])
    assert rc == 0
    d = json.loads(js.read_text())
    assert set(d["control"]) == {"simultaneous", "independent"} and d["estimation"] == {}
    assert (tmp_path / "omega_vdp.png").exists()
