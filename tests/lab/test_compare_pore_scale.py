"""The lab comparison with pore-scale values: a real (small) ISO 13503-5 lab run of a ceramic product whose
cases' responses are rebuilt with response.permeability = "pore_scale" gains, for each lab conductivity and
permeability row, a row of the pore-scale quantity against the same lab value; lab_comparison.csv keeps its
columns; without pore-scale values it has no such rows."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from conftest import requires_liggghts, run_cli
from demdeck.lab.compare import COMPARISON_COLUMNS, PORE_QUANTITIES, compare
from demdeck.physics import DARCY_M2
from demdeck.products import response
from demdeck.products.response import write_response
from demdeck.rundir.names import RESPONSE_CSV, SCENE

CERAMIC = "CARBO lightweight ceramic 30/50 (lightweight)"
pytestmark = [requires_liggghts, pytest.mark.engine]


def test_pore_scale_rows_beside_the_kozeny_carman_rows(tmp_path, monkeypatch):
    # the rows, not the solve's accuracy, are under test: 6 voxels a diameter, a fifth of the default's voxels
    # (the solve on the whole gap took 29 s of this test's 57 on a 2-core AMD EPYC)
    monkeypatch.setattr(response, "PORE_SCALE_RESOLUTION", 6.0)
    out = tmp_path / "ceramic"
    run_cli("lab", "run", "conductivity", "--product", CERAMIC, "--lateral-grains", "3", "--out", out,
            "--no-progress", check=True)
    before = pd.read_csv(out / "lab_comparison.csv")
    assert not before["quantity"].isin(PORE_QUANTITIES.values()).any()
    cases = sorted((out / "study" / "cases").glob("*/" + RESPONSE_CSV))
    assert cases
    for csv in cases:
        data = json.loads((csv.parent / SCENE).read_text())
        data["scene"].setdefault("response", {})["permeability"] = "pore_scale"
        (csv.parent / SCENE).write_text(json.dumps(data))
        write_response(csv.parent)
    df = compare(out).table
    assert list(pd.read_csv(out / "lab_comparison.csv").columns) == COMPARISON_COLUMNS
    plain = df[~df["quantity"].isin(PORE_QUANTITIES.values())].reset_index(drop=True)
    pd.testing.assert_frame_equal(plain, before, check_dtype=False)
    resp = pd.concat(pd.read_csv(p) for p in cases)
    resp = resp[resp["settled"]]
    for lab_q, pore_q in PORE_QUANTITIES.items():
        a = df[df["quantity"] == lab_q].reset_index(drop=True)
        b = df[df["quantity"] == pore_q].reset_index(drop=True)
        assert len(b) == len(a)
        assert (b["lab_value"] == a["lab_value"]).all() and (b["closure_stress_psi"] == a["closure_stress_psi"]).all()
        assert len(a) == 0 or b["demdeck_value"].gt(0).any()
    assert (df["quantity"] == "conductivity_pore_md_ft").sum() == (df["quantity"] == "conductivity_md_ft").sum() > 0
    # the pore-scale values are response.csv's own, in the lab's units
    row = df[(df["quantity"] == "conductivity_pore_md_ft") & df["demdeck_value"].notna()].iloc[0]
    at = resp[(resp["closure_stress_psi"] - row.closure_stress_psi).abs() < 0.5]
    assert row.demdeck_value == pytest.approx(at["conductivity_pore_md_ft"].mean(), rel=1e-12)
    perm = df[(df["quantity"] == "permeability_pore_darcy") & df["demdeck_value"].notna()]
    if len(perm):
        r = perm.iloc[0]
        at = resp[(resp["closure_stress_psi"] - r.closure_stress_psi).abs() < 0.5]
        assert r.demdeck_value == pytest.approx(at["permeability_pore_m2"].mean() / DARCY_M2, rel=1e-12)
