"""A stage that is no answer (its servo did not settle, or its pack kept compacting at held stress: the case is
"unsettled", sweep/cases.py) is left out of the lab comparison, and a calibration candidate with one scores
FAILED_OBJECTIVE like a failed case, named in calibration.json's history and in the log; the sweep's
response_stats counts it as unsettled (sweep.collect's `answer` column, the one rule of all three). The drift is the real creep test of products/response.py run on real
runs' tables with its limits lowered to zero, so that every held stage of the chosen case drifts."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from conftest import requires_liggghts, run_cli
from demdeck.lab import calibrate
from demdeck.lab.compare import compare
from demdeck.products import response
from demdeck.rundir.names import RESPONSE_CSV, SCENE
from demdeck.rundir.result import read_result

CERAMIC = "CARBO lightweight ceramic 30/50 (lightweight)"
#: a calibration product with conductivity rows; its 20/40 grains take half the steps and grains of its 40/70
CAL = "CARBO lightweight ceramic 20/40 (lightweight)"
pytestmark = [requires_liggghts, pytest.mark.engine]


def _drift(case_dir, monkeypatch, held_tolerance: float = response.CREEP_HELD_TOLERANCE) -> list[str]:
    """Rewrite a real case's response with stage_creep's limits at zero: each stage held (within
    `held_tolerance` of its target) for 3 rows or more now drifts, as one past its stable time step does
    (docs/timestep.md). Returns those stages."""
    with monkeypatch.context() as m:
        m.setattr(response, "CREEP_STRAIN_LIMIT", -1.0)
        m.setattr(response, "CREEP_HELD_TOLERANCE", held_tolerance)
        m.setattr(response, "CREEP_PERSISTENCE", -float("inf"))
        response.write_response(case_dir)
    stages = read_result(case_dir).response.unstable_stages
    assert stages
    return stages


def test_a_drifting_replicate_is_left_out_of_the_comparison(tmp_path, monkeypatch):
    out = tmp_path / "ceramic"
    run_cli("lab", "run", "conductivity", "--product", CERAMIC, "--lateral-grains", "3", "--replicates", "2",
            "--out", out, "--no-progress", check=True)
    before = compare(out).table
    assert (before["n_replicates"] == 2).all() and not compare(out).left_out
    drifted, kept = sorted((out / "study" / "cases").iterdir())
    stages = _drift(drifted, monkeypatch)
    comp = compare(out)
    other = pd.read_csv(kept / RESPONSE_CSV)
    for r in comp.table.itertuples(index=False):
        row = other[(other["closure_stress_psi"] - r.closure_stress_psi).abs() < 0.5]
        stage = str(row["stage"].iloc[0])
        assert r.n_replicates == (1 if stage in stages else 2)
        if stage in stages:   # the kept replicate's value alone
            assert r.demdeck_value == pytest.approx(float(row["conductivity_md_ft"].iloc[0]), rel=1e-12)
    assert len(comp.left_out) == 1 and drifted.name in comp.left_out[0]
    assert "kept compacting at held stress" in comp.left_out[0]
    proc = run_cli("lab", "compare", out)
    assert proc.returncode == 0 and f"not an answer: case {drifted.name}" in proc.stderr
    assert run_cli("report", out).returncode == 0   # the report says so too, under its table
    md = (out / "report" / "report.md").read_text()
    assert f"Left out of the comparison as no answer (lab.compare.stage_answers): case {drifted.name}" in md
    # the sweep's own statistics follow the same rule: the drifting stages count as unsettled there too
    stats = pd.read_csv(out / "study" / "response_stats.csv")
    cond = stats[stats["quantity"] == "conductivity_md_ft"]
    for r in cond.itertuples(index=False):
        assert (r.n, r.n_unsettled) == ((1, 1) if str(r.stage) in stages else (2, 0))
    resp = pd.read_csv(out / "study" / "response.csv")
    assert set(resp[~resp["answer"]]["stage"].astype(str)) == set(stages)
    assert set(resp[~resp["answer"]]["case_id"]) == {drifted.name}
    # and so does the report of the drifted case's folder alone, a single run: its first screen, the answer
    # table, calls those stages unsettled instead of giving their values (it read only the servo's flag)
    assert run_cli("report", drifted).returncode == 0
    lines = (drifted / "report" / "report.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("## The answer"))
    head, _, first = (line.strip().strip("|").split(" | ") for line in
                      [x for x in lines[start + 1:] if x.startswith("|")][:3])
    psi = {f"{float(p):.0f}" for p in other.loc[other["stage"].astype(str).isin(stages), "closure_stress_psi"]}
    cells = {h: c.strip() for h, c in zip(head, first) if h.startswith("conductivity md·ft at ")}
    assert cells and all((c == "unsettled") == (h.split(" at ")[1].split()[0] in psi) for h, c in cells.items()), cells


def test_an_unsettled_candidate_scores_like_a_failed_one(tmp_path, monkeypatch):
    out = tmp_path / "cal"
    # the staircase's first two stresses only (2000 and 4000 psi, two rows): the rule is the same on four
    # stages, at half the cost of the suite's slowest test
    from demdeck.lab import compare as lab_compare
    monkeypatch.setattr(lab_compare, "MAX_CONDUCTIVITY_PSI", 4000.0)

    def run_generation(study, study_dir):
        run_cli("sweep", study, "--out", study_dir, "--no-progress", check=True)
        # every row counted as held: a 53-grain pack's platen stress is rarely within 2 % of its target
        _drift(sorted((study_dir / "cases").iterdir())[0], monkeypatch, held_tolerance=float("inf"))

    said = []
    result = calibrate.calibrate([CAL], "conductivity", ["friction"], out, run_generation, budget=2, lateral_grains=2,
                                 engine="liggghts", log=said.append)
    evals = result["history"][0]["evaluations"]
    drifted = sorted((out / "study" / "cases").iterdir())[0]
    friction = json.loads((drifted / SCENE).read_text())["scene"]["material"]["friction"]
    (bad,) = [e for e in evals if e["params"]["friction"] == pytest.approx(friction, rel=1e-12)]
    assert bad["objective"] == calibrate.FAILED_OBJECTIVE
    # its drifting stages (and any whose servo did not settle on this 2-grain-wide cell)
    assert set(read_result(drifted).response.unstable_stages) <= set(bad["unsettled_stages"])
    assert "unsettled" in said[-1] and f"scored {calibrate.FAILED_OBJECTIVE:g} like a failed case" in said[-1]
    assert json.loads((out / "calibration.json").read_text())["history"][0]["evaluations"] == evals
    (other,) = [e for e in evals if e is not bad]
    assert (other["objective"] < calibrate.FAILED_OBJECTIVE) == (not other["unsettled_stages"])
