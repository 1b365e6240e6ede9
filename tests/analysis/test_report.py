"""collect and report on a real sweep (the shipped smoke_sweep study plus one failing case): the tidy
table's columns, the report's tables and figures, its numbers against the collected table, the packing
fraction against a hand calculation, and the ParaView collections."""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pytest

from demdeck.sweep.collect import CASE_COLUMNS
from demdeck.tables import COLUMNS, plateaus

from conftest import STUDIES, requires_liggghts, run_cli

pytestmark = [requires_liggghts, pytest.mark.engine]
PARAMS = ["material.proppant", "particles.diameters_m"]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """One real sweep for all tests of this module, shared by the pytest-xdist workers (the first to
    take the lock runs it; the others reuse its directory)."""
    import fcntl

    shared = tmp_path_factory.getbasetemp().parent / "demdeck_report_sweep"
    shared.mkdir(exist_ok=True)
    with open(shared / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (shared / "ready").exists():
            _sweep_and_report(shared)
            (shared / "ready").write_text("")
    return shared / "sweep"


def _sweep_and_report(tmp):
    text = (STUDIES / "smoke_sweep.toml").read_text()
    text = text.replace('base = "smoke.toml"', f'base = "{STUDIES / "smoke.toml"}"')
    text += '\n[[cases]]\n"material.proppant" = "silica_sand"\n"particles.diameters_m" = [0.00045]\ntimeout_s = 0.3\n'
    study = tmp / "study.toml"
    study.write_text(text)
    out = tmp / "sweep"
    proc = run_cli("sweep", study, "--out", out, "--no-progress")
    assert proc.returncode == 6, proc.stderr          # the one failing case, and only it
    assert "1 of 7 cases failed" in proc.stderr
    run_cli("collect", out, check=True)
    rep = run_cli("report", out, check=True)
    assert "report:" in rep.stdout and "3 figures" in rep.stdout
    return out


def _md_tables(md: str) -> dict[str, pd.DataFrame]:
    """Markdown pipe tables by the heading above them, cells as text."""
    out, title, rows = {}, None, []
    for line in md.splitlines() + [""]:
        if line.startswith("## "):
            title = line[3:].strip()
        elif line.startswith("|"):
            rows.append([c.strip() for c in line.strip().strip("|").split(" | ")])
        elif rows:
            out[title] = pd.DataFrame(rows[2:], columns=rows[0])
            rows = []
    return out


def test_collected_table_columns_and_rows(swept):
    t = pd.read_parquet(swept / "collected.parquet")
    csv = pd.read_csv(swept / "collected.csv")
    assert list(t.columns) == list(CASE_COLUMNS) + PARAMS + COLUMNS
    assert list(csv.columns) == list(t.columns) and len(csv) == len(t)
    cases = pd.read_csv(swept / "cases.csv")
    assert len(cases) == 7 and (cases["state"] == "done").sum() == 6 and (cases["state"] == "failed").sum() == 1
    assert "timeout" in cases.loc[cases["state"] == "failed", "reason"].iloc[0]
    assert t["case_id"].nunique() == 6
    for cid, sub in t.groupby("case_id"):
        own = pd.read_parquet(swept / "cases" / cid / "stress.parquet")
        assert len(sub) == len(own)
        np.testing.assert_allclose(sub["mean_normal_stress_pa"].to_numpy(), own["mean_normal_stress_pa"].to_numpy())
        assert sub["engine"].iloc[0] == "liggghts" and cid.endswith("-liggghts")
        assert sub["proppant"].iloc[0] == sub["material.proppant"].iloc[0]
        assert sub["diameter_m"].iloc[0] == sub["particles.diameters_m"].iloc[0]   # one size: a scalar column
    assert set(t["material.proppant"]) == {"silica_sand", "resin_coated", "ceramic"}
    assert set(t["particles.diameters_m"]) == {0.0004, 0.0005}


def test_report_files_sections_and_figures(swept):
    rdir = swept / "report"
    md = (rdir / "report.md").read_text()
    page = (rdir / "report.html").read_text()
    for heading in ("Cases and cost", "Plateau wall stresses per case, loading stage and wall",
                    "Wall gap, wall strain and packing fraction per case and loading stage", "Failed cases",
                    "ParaView"):
        assert f"## {heading}" in md and f"<h2>{heading}</h2>" in page
    figs = sorted((rdir / "figures").glob("*.png"))
    assert [f.name for f in figs] == ["final_stress_vs_diameter.png", "packing_fraction.png", "stress_vs_step.png"]
    for f in figs:
        data = f.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
        assert f"](figures/{f.name})" in md and f'src="figures/{f.name}"' in page
    tables = _md_tables(md)
    assert len(tables["Cases and cost"]) == 7
    assert len(tables["Failed cases"]) == 1 and "timeout" in tables["Failed cases"]["reason"].iloc[0]
    # the HTML holds the same cells as the Markdown
    cells = re.findall(r"<td>(.*?)</td>", page)
    for v in tables["Plateau wall stresses per case, loading stage and wall"]["normal MPa"]:
        assert v in cells


def test_report_numbers_match_the_collected_table(swept):
    t = pd.read_parquet(swept / "collected.parquet")
    rep = pd.read_csv(swept / "report" / "plateaus.csv")
    md = _md_tables((swept / "report" / "report.md").read_text())["Plateau wall stresses per case, loading stage and wall"]
    lead = list(CASE_COLUMNS) + PARAMS
    checked = 0
    for cid, sub in t.groupby("case_id"):
        stress = sub.drop(columns=lead)
        pl = plateaus(stress)
        for r in pl.itertuples(index=False):
            row = rep[(rep["case_id"] == cid) & (rep["stage"] == r.stage) & (rep["wall"] == r.wall)]
            assert len(row) == 1
            row = row.iloc[0]
            assert row["normal_stress_pa"] == pytest.approx(r.mean_normal_stress_pa, rel=1e-12, nan_ok=True)
            win = stress[(stress["stage"] == r.stage) & (stress["wall"] == r.wall)
                         & stress["step"].between(r.first_step, r.last_step)]
            assert row["shear_stress_pa"] == pytest.approx(win["shear_stress_pa"].mean(), rel=1e-12, nan_ok=True)
            if math.isnan(r.target_stress_pa):
                if stress["target_stress_pa"].notna().any() and r.stage not in set(md["stage"]):
                    continue      # not a loading stage: in the CSV, not in the Markdown table
            m = md[(md["case"] == cid) & (md["stage"] == r.stage) & (md["wall"] == r.wall)]
            assert len(m) == 1
            assert float(m["normal MPa"].iloc[0]) * 1e6 == pytest.approx(r.mean_normal_stress_pa, rel=6e-4)
            if not math.isnan(row["shear_stress_pa"]):
                assert float(m["shear MPa"].iloc[0]) * 1e6 == pytest.approx(row["shear_stress_pa"], rel=6e-4)
            checked += 1
    assert checked >= 12   # 6 cases x 2 walls in the loading stage


def test_packing_fraction_and_strain_by_hand(swept):
    t = pd.read_parquet(swept / "collected.parquet")
    comp = pd.read_csv(swept / "report" / "compaction.csv")
    for cid, sub in t.groupby("case_id"):
        outcome = json.loads((swept / "cases" / cid / "case.json").read_text())
        d = sub["diameter_m"].iloc[0]
        pl = plateaus(sub.drop(columns=list(CASE_COLUMNS) + PARAMS))
        last = pl[(pl["stage"] == "load") & (pl["wall"] == "upper")].iloc[0]
        servo = sub[(sub["wall"] == "upper") & (sub["stage"] == "load")
                    & sub["step"].between(last.first_step, last.last_step)]
        gap = servo["wall_position_m"].mean() - 0.0          # lower platen at z = 0 in smoke.toml
        phi = outcome["particles"] * math.pi / 6 * d ** 3 / (0.002 * 0.002 * gap)
        row = comp[(comp["case_id"] == cid) & (comp["stage"] == "load")].iloc[0]
        assert row["packing_fraction"] == pytest.approx(phi, rel=1e-9)
        assert row["wall_strain"] == pytest.approx(1 - gap / 0.004, rel=1e-9)   # upper platen starts at 4 mm
        assert 0.3 < phi < 0.64                                              # a random pack, not nonsense


def test_paraview_collections_carry_physical_time(swept):
    import pyvista as pv

    for case_dir in (swept / "cases").iterdir():
        outcome = json.loads((case_dir / "case.json").read_text())
        if outcome["state"] != "done":
            assert not (case_dir / "paraview").exists()
            continue
        dt = json.loads((case_dir / "outputs.json").read_text())["dt_s"]
        for wall in ("lower", "upper"):
            pvd = case_dir / "paraview" / f"mesh_{wall}.pvd"
            sets = ET.parse(pvd).getroot().find("Collection").findall("DataSet")
            dumps = sorted(int(p.stem.rsplit("_", 1)[1]) for p in (case_dir / "post").glob(f"mesh_{wall}_*.vtk"))
            assert len(sets) == len(dumps) >= 2
            times = [float(s.get("timestep")) for s in sets]
            assert times == sorted(times)
            assert times == pytest.approx([s * dt for s in dumps], rel=1e-8)
            first = case_dir / "paraview" / sets[-1].get("file")
            mesh = pv.read(first)
            assert mesh.n_cells > 0 and "normal_stress_average" in mesh.cell_data
