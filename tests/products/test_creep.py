"""Drift detection (products.response.stage_creep) on the platen gaps of two recorded LIGGGHTS runs of the
issue-28 pack (tests/data/README.md "creep/"), and on a recorded run whose grains crush (tests/data/breakage_run/)."""

from __future__ import annotations

import shutil

import pandas as pd

from demdeck.products.response import CREEP_STRAIN_LIMIT, stage_creep, unstable_stages

from conftest import DATA


def _creep(name: str) -> dict:
    return stage_creep(pd.read_csv(DATA / "creep" / name))


def test_a_settled_run_has_no_unstable_stage():
    creep = _creep("resin_2040_0.1TR.csv")
    assert list(creep) == ["load_2000psi", "load_4000psi", "load_6000psi", "load_8000psi"]
    assert unstable_stages(creep) == []
    assert max(v["held_strain"] for v in creep.values()) < 0.25 * CREEP_STRAIN_LIMIT


def test_the_run_past_the_stable_step_drifts_at_held_stress():
    creep = _creep("resin_2040_0.3TR.csv")
    # 2000 psi still settled at 0.3 T_R (its pack's critical step is 0.33 T_R); 4000-8000 psi crept on
    assert unstable_stages(creep) == ["load_4000psi", "load_6000psi", "load_8000psi"]
    assert not creep["load_2000psi"]["unstable"]
    for stage in ("load_4000psi", "load_6000psi"):
        assert creep[stage]["held_strain"] > 5 * CREEP_STRAIN_LIMIT and creep[stage]["rate_per_s"] > 3.0


def test_a_creep_that_stopped_is_not_unstable():
    """A rearrangement at held stress that then stops: the strain passes the limit, the last half is still."""
    rows = pd.DataFrame({"step": range(8), "stage": "load", "time_s": [i * 1e-5 for i in range(8)],
                         "target_stress_pa": 1e7, "platen_stress_pa": 1e7,
                         "gap_m": [3.0e-3, 2.990e-3, 2.985e-3, 2.985e-3, 2.985e-3, 2.985e-3, 2.985e-3, 2.985e-3]})
    (c,) = stage_creep(rows).values()
    assert c["held_strain"] > CREEP_STRAIN_LIMIT and not c["unstable"]
    rows["gap_m"] = [3.0e-3 - i * 1e-6 for i in range(8)]   # 2.3e-3 strain, on and on
    (c,) = stage_creep(rows).values()
    assert c["unstable"] and c["rate_per_s"] > 0


def test_a_crushing_stage_is_judged_after_its_last_crush_round(tmp_path):
    """The real LIGGGHTS run of tests/data/breakage_run (its README): both loading stages crush grains, round
    after round (breakage.csv), and the pack compacts as they do: over the whole stage 0.054 and 0.085 strain at
    held stress, which read as a drift. After each stage's last round that crushed (the fragments grown in, the
    pack settled again), the platen holds still: that is the window the run's creep is judged on."""
    from demdeck.products.response import cell_geometry, last_crush_steps, platen_gaps, run_creep
    from demdeck.products.tables import read_stress_table
    from demdeck.rundir.handle import run_dir_of

    run = tmp_path / "run"
    shutil.copytree(DATA / "breakage_run", run, ignore=shutil.ignore_patterns("study"))
    after = last_crush_steps(run)
    rounds = pd.read_csv(run / "breakage.csv")
    for stage, step in after.items():
        crushed = rounds[(rounds["stage"] == stage) & (rounds["crushed"] > 0)]
        assert step == crushed["step"].max()
    assert set(after) == {"load_4000psi", "load_8000psi"}
    rd = run_dir_of(run)
    gaps = platen_gaps(read_stress_table(run / "stress.parquet"), cell_geometry(rd.scene, rd.manifest, rd.path))
    whole = stage_creep(gaps)
    assert unstable_stages(whole) == ["load_4000psi", "load_8000psi"]
    assert all(c["held_strain"] > 50 * CREEP_STRAIN_LIMIT for c in whole.values())
    judged = stage_creep(gaps, after)
    assert unstable_stages(judged) == [] and all(abs(c["held_strain"]) < CREEP_STRAIN_LIMIT for c in judged.values())
    assert run_creep(rd, read_stress_table(run / "stress.parquet")) == judged   # what write_response records


def test_a_drifting_stage_is_no_answer_to_the_k_value(tmp_path, monkeypatch):
    """result.json's K-value reads the stages that are answers (ResponseNote.answers, the sweep's and the
    lab's rule), not the servo's flag alone: a stage that drifted at held stress gives it no fines. The drift is
    the real creep check with its limit below zero; the response table is the run's recorded one (the folder
    keeps no dumps to make it again)."""
    import json

    from demdeck.products import response
    from demdeck.products.tables import read_stress_table

    run = tmp_path / "run"
    shutil.copytree(DATA / "breakage_run", run, ignore=shutil.ignore_patterns("study"))
    table = read_stress_table(run / "stress.parquet")
    recorded = pd.read_csv(run / "response.csv")
    monkeypatch.setattr(response, "response_table", lambda rd, t: recorded.copy())
    response.write_response(run, table)
    held = json.loads((run / "result.json").read_text())
    assert held["unstable_stages"] == [] and held["k_value"]["k_value_psi"] is not None
    monkeypatch.setattr(response, "CREEP_STRAIN_LIMIT", -1.0)
    response.write_response(run, table)
    drifted = json.loads((run / "result.json").read_text())
    assert drifted["unstable_stages"] == ["load_4000psi", "load_8000psi"]
    assert drifted["k_value"]["k_value_psi"] is None and drifted["k_value"] != held["k_value"]
