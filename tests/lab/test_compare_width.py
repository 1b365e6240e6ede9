"""The width a sheet's conductivity and permeability imply, against demdeck's pack width: a real (small)
ISO 13503-5 lab run of a product whose sheet gives both (CARBOHSP 30/50) gains one pack_width_mm row per
stress with both, its lab value the quotient of the two rows, its demdeck value response.csv's pack_width_m
in mm; a product with conductivity rows only gains none."""

from __future__ import annotations

import pandas as pd
import pytest

from conftest import requires_liggghts, run_cli
from demdeck.lab.compare import WIDTH_QUANTITY, compare, lab_widths_mm
from demdeck.rundir.names import RESPONSE_CSV

BAUXITE = "CARBOHSP 30/50 (bauxite)"


def test_lab_widths_are_conductivity_over_permeability_where_the_sheet_has_both():
    rows = pd.DataFrame({"quantity": ["conductivity_md_ft", "permeability_darcy", "conductivity_md_ft",
                                      "conductivity_md_ft", "permeability_darcy"],
                         "closure_stress_psi": [2000.0, 2000.0, 4000.0, 6000.0, 6000.0],
                         "value": [3720.0, 255.0, 3235.0, 2790.0, 195.0]})
    widths = lab_widths_mm(rows)
    assert list(widths) == [2000.0, 6000.0]                    # 4000 psi has no permeability row
    # 1 md.ft per darcy is 1e-3 ft: 3720 / 255 * 0.3048 mm
    assert widths[2000.0] == pytest.approx(4.4465, abs=1e-4)
    assert widths[6000.0] == pytest.approx(2790 / 195 * 0.3048, rel=1e-12)
    assert lab_widths_mm(rows[rows["quantity"] == "conductivity_md_ft"]) == {}


@requires_liggghts
@pytest.mark.engine
def test_a_bauxite_lab_run_holds_its_pack_width_against_the_sheets(tmp_path):
    out = tmp_path / "bauxite"
    run_cli("lab", "run", "conductivity", "--product", BAUXITE, "--lateral-grains", "3", "--out", out,
            "--no-progress", check=True)
    df = pd.read_csv(out / "lab_comparison.csv")
    width = df[df["quantity"] == WIDTH_QUANTITY].set_index("closure_stress_psi")
    cond = df[df["quantity"] == "conductivity_md_ft"].set_index("closure_stress_psi")
    perm = df[df["quantity"] == "permeability_darcy"].set_index("closure_stress_psi")
    # one row per stress the sheet gives both at (2000-14,000 psi), answered up to the staircase's 10,000
    assert list(width.index) == list(cond.index) == list(perm.index)
    assert width["lab_value"].to_numpy() == pytest.approx((cond["lab_value"] / perm["lab_value"] * 0.3048).to_numpy())
    answered = width[width["n_replicates"] > 0]
    assert list(answered.index) == [2000, 4000, 6000, 8000, 10000]
    resp = pd.concat(pd.read_csv(p) for p in (out / "study" / "cases").glob("*/" + RESPONSE_CSV))
    for psi, row in answered.iterrows():
        at = resp[resp["settled"] & ((resp["closure_stress_psi"] - psi).abs() < 0.5)]
        assert row.demdeck_value == pytest.approx(at["pack_width_m"].mean() * 1e3, rel=1e-12)
        assert row.ratio == pytest.approx(row.demdeck_value / row.lab_value, rel=1e-12)
        # conductivity = permeability x width on both sides, in md.ft, darcy and mm
        assert cond.loc[psi, "demdeck_value"] == pytest.approx(
            perm.loc[psi, "demdeck_value"] * row.demdeck_value / 0.3048, rel=1e-9)
    # the kept fraction split into its two factors, each the ratio of the means at 6000 and 2000 psi
    text = compare(out).kept_text()
    (w, wl), (k, kl) = [[t.loc[6000, c] / t.loc[2000, c] for c in ("demdeck_value", "lab_value")]
                        for t in (width, perm)]
    assert (f"; of it, the width kept {w:.3f} (the lab's {wl:.3f}) and the permeability {k:.3f} (the lab's "
            f"{kl:.3f}), ratios of the means") in text
    assert run_cli("report", out).returncode == 0
    assert "of it, the width kept" in (out / "report" / "report.md").read_text()
    assert (out / "report" / "figures" / f"lab_{WIDTH_QUANTITY}.png").stat().st_size > 10_000
