"""`demdeck tradeoff`: errors against the most accurate setting and the cheapest one within tolerance, the
optional features' paired costs (engine runs replaced by tables where only the arithmetic is tested), the
feature variants' decks, and a real quick pass of scripts/make_tradeoff_docs.py on the smoke scene."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pandas as pd
import pytest

from conftest import ROOT, STUDIES, requires_liggghts
from demdeck.analysis import tradeoff
from demdeck.engines.prepare import prepare
from demdeck.cli import main
from demdeck.scene.load import load_scene

#: the smoke scene cut to a few hundred steps, without platen dumps (the features' baseline has none)
TINY = ['stages=[{name="fill", steps=100}, {name="load", steps=400, closure_stress_psi=2000}]',
        "outputs.mesh_vtk_every_steps=0", "outputs.wall_stl_every_steps=0"]


def test_errors_against_the_most_accurate_and_the_cheapest_within_tol(monkeypatch, tmp_path):
    fake = {0.05: (40.0, 100.0), 0.1: (20.0, 100.5), 0.2: (10.0, 101.5), 0.4: (5.0, 110.0)}

    def run_setting(scene, knob, value, engine, overrides, out):
        wall, stress = fake[value]
        return {"knob": knob, "value": value, "status": "completed", "wall_s": wall, "steps": int(wall * 100),
                "dt_s": 1e-8, "particles": 10, "stress_pa": stress, "strain": 0.3, "packing_fraction": 0.6}

    monkeypatch.setattr(tradeoff, "run_setting", run_setting)
    df, best = tradeoff.run(tmp_path / "s.toml", "rayleigh_fraction", [0.4, 0.1, 0.2, 0.05], "liggghts", tmp_path,
                            tol=0.01)
    assert list(df["value"]) == [0.05, 0.1, 0.2, 0.4]
    assert df["err_stress_pa"].tolist() == pytest.approx([0.0, 0.005, 0.015, 0.10])
    assert best["value"] == 0.1                        # 0.2 is cheaper but 1.5 % off
    assert "| value |" in tradeoff.markdown(df)
    path = tradeoff.figure(df, "rayleigh_fraction", tmp_path / "f.png", "t")
    assert path.stat().st_size > 1000



def test_seeds_compare_means_and_a_setting_is_within_tol_only_with_its_bound(monkeypatch, tmp_path):
    """--seeds 3: each setting at the scene's seed and the replicate stride above it, in a folder per seed;
    errors of the means, with 2 SE of the difference (sqrt((sd^2 + sd_ref^2) / 3)) added before the tol."""
    from demdeck.sweep.studyfile import REPLICATE_SEED_STRIDE

    seed0 = load_scene(STUDIES / "smoke.toml").scene.insertion.seed
    stress = {0.05: [100.0, 101.0, 99.0], 0.1: [100.2, 100.3, 100.1], 0.2: [101.0, 99.0, 100.0]}
    calls = []

    def run_setting(scene, knob, value, engine, overrides, out):
        k = next(int(o.split("=")[1]) - seed0 for o in overrides if o.startswith("insertion.seed="))
        calls.append((value, k, out.name))
        k //= REPLICATE_SEED_STRIDE
        return {"knob": knob, "value": value, "status": "completed", "wall_s": 40.0 * 0.05 / value + k,
                "steps": 100, "steps_completed": 50 + 10 * k, "dt_s": 1e-8, "particles": 10,
                "stress_pa": stress[value][k], "strain": 0.3,
                "packing_fraction": 0.6}

    monkeypatch.setattr(tradeoff, "run_setting", run_setting)
    df, best = tradeoff.run(STUDIES / "smoke.toml", "rayleigh_fraction", [0.2, 0.05, 0.1], "liggghts", tmp_path,
                            tol=0.02, seeds=3)
    assert sorted(calls) == sorted((v, REPLICATE_SEED_STRIDE * k, f"seed_{k}") for v in stress for k in range(3))
    assert list(df["value"]) == [0.05, 0.1, 0.2] and (df["seeds"] == 3).all()
    rows = df.set_index("value")
    assert rows.loc[0.1, "stress_pa"] == pytest.approx(100.2) and rows.loc[0.1, "sd_stress_pa"] == pytest.approx(0.1)
    assert rows.loc[0.1, "err_stress_pa"] == pytest.approx(0.002)
    assert rows.loc[0.1, "se2_stress_pa"] == pytest.approx(2 * math.sqrt((0.01 + 1.0) / 3) / 100)
    assert rows.loc[0.2, "wall_s"] == pytest.approx(11.0)                  # the median over the seeds
    assert rows.loc[0.2, "steps_completed"] == 60
    # 0.2 has the mean of 0.05 and its spread: its bound, 0 + 2 SE = 0.0163, is within 0.02
    assert rows.loc[0.2, "max_err"] == pytest.approx(2 * math.sqrt((1.0 + 1.0) / 3) / 100)
    assert best["value"] == 0.2
    assert tradeoff.run(STUDIES / "smoke.toml", "rayleigh_fraction", [0.05, 0.1, 0.2], "liggghts", tmp_path,
                        tol=0.01, seeds=3)[1] is None              # no bound resolves 1 %: the seeds' scatter
    assert "| seeds | steps_completed | se2_stress_pa |" in tradeoff.markdown(df, tradeoff.KNOB_COLUMNS
                                                                              + tradeoff.SEED_COLUMNS)
    assert tradeoff.figure(df, "rayleigh_fraction", tmp_path / "f.png", "t").stat().st_size > 1000


def test_seeds_need_a_seed_to_vary(tmp_path):
    from demdeck.errors import SceneError

    with pytest.raises(SceneError, match="--seeds must be a whole number from 1 to 1000"):
        tradeoff.replicate_seeds(STUDIES / "smoke.toml", [], 0)
    placed = ['insertion={particles=[{position_m=[0.0, 0.0, 0.001], diameter_m=0.0005}]}']
    with pytest.raises(SceneError, match="places its grains explicitly"):
        tradeoff.replicate_seeds(STUDIES / "smoke.toml", placed, 2)
    assert tradeoff.replicate_seeds(STUDIES / "smoke.toml", placed, 1) == [[]]


@pytest.mark.engine
@requires_liggghts
def test_seeds_run_real_replicates(tmp_path, capsys):
    """Two settings at two seeds on the tiny smoke scene: four real runs, each seed's pack its own."""
    code = main(["tradeoff", str(STUDIES / "smoke.toml"), "--knob", "rayleigh_fraction", "--values", "0.1", "0.2",
                 "--seeds", "2", "--tol", "5", "--out", str(tmp_path), *(a for o in TINY for a in ("--set", o))])
    out = capsys.readouterr().out
    assert code == 0, out
    table = pd.read_csv(tmp_path / "tradeoff_rayleigh_fraction.csv")
    assert list(table["seeds"]) == [2, 2] and (table["status"] == "completed").all()
    assert {"sd_strain", "se2_strain"} <= set(table.columns) and "error + 2 SE over 2 seeds" in out
    assert (table["sd_stress_pa"] > 0).all()          # two packs, two platen stresses (the tiny stage's
    # fixed steps make the travel, so the strain, follow the time step: hence the wide --tol)
    packs = [(tmp_path / f"seed_{k}" / "rayleigh_fraction_0.2" / "post").glob("*") for k in (0, 1)]
    assert all(any(p) for p in packs)
    seeds = {json.loads((tmp_path / f"seed_{k}" / "rayleigh_fraction_0.2" / "scene.json").read_text())
             ["scene"]["insertion"]["seed"] for k in (0, 1)}
    seed0 = load_scene(STUDIES / "smoke.toml").scene.insertion.seed
    assert seeds == {seed0, seed0 + 1000}


def test_a_refused_setting_is_a_row_with_its_reason(tmp_path):
    """0.8 T_R is refused up front for a loaded pack (physics.DENSE_PACK_MAX_FRACTION): no engine starts."""
    row = tradeoff.run_setting(STUDIES / "smoke.toml", "rayleigh_fraction", 0.8, "liggghts", TINY, tmp_path)
    assert row["status"] == "refused" and "too long for a loaded, dense pack" in row["reason"]
    df = pd.DataFrame([row])
    assert tradeoff.notes(df, "value") == [f"0.8: refused: {row['reason']}"]
    assert tradeoff.cheapest(df, 0.01) is None


def test_features_pair_each_variant_with_the_baseline_of_its_round(monkeypatch, tmp_path):
    walls = iter([10.0, 12.0, 11.0,  20.0, 22.0, 30.0,  10.0, 13.0, 10.0])   # rounds: baseline, a, b
    calls = []

    def run_case(scene, overrides, engine, run_dir):
        calls.append(run_dir.name)
        extra = [o for o in overrides if o.startswith("x=")]
        return {"status": "completed", "wall_s": next(walls), "dump_bytes": 100 * len(extra),
                "stress_pa": 100.0 + len(extra), "strain": 0.3, "packing_fraction": 0.6}

    monkeypatch.setattr(tradeoff, "run_case", run_case)
    df = tradeoff.run_features(tmp_path / "s.toml", {"a": ["x=1"], "baseline": [], "b": ["y=2"]}, "liggghts",
                               tmp_path, repeat=3)
    assert calls == ["features_baseline", "features_a", "features_b"] * 3    # one at a time, baseline first
    rows = df.set_index("variant")
    assert rows.loc["a", "cost_ratio"] == pytest.approx(1.2)                 # median of 1.2, 1.1, 1.3
    assert (rows.loc["a", "ratio_min"], rows.loc["a", "ratio_max"]) == pytest.approx((1.1, 1.3))
    assert rows.loc["b", "cost_ratio"] == pytest.approx(1.1)                 # median of 1.1, 1.5, 1.0
    assert rows.loc["baseline", "cost_ratio"] == 1.0 and (rows["pairs"] == 3).all()
    assert rows.loc["a", "change_stress_pa"] == pytest.approx(0.01) and rows.loc["b", "change_stress_pa"] == 0
    assert set(tradeoff.FEATURE_COLUMNS) <= set(df.columns)
    assert tradeoff.features_figure(df, tmp_path / "f.png", "t").stat().st_size > 1000


def test_each_feature_variant_switches_on_its_feature_and_the_baseline_none():
    variants = tradeoff.feature_variants(dump_every=(1000, 100))
    decks = {n: prepare(load_scene(STUDIES / "smoke.toml", [*TINY, *ov]), "liggghts").deck
             for n, ov in variants.items()}
    text = {n: d.files[d.main] for n, d in decks.items()}
    feature = {"rolling_friction": ["rolling_friction cdt", "coefficientRollingFriction"],
               "cohesion": ["cohesion sjkr", "cohesionEnergyDensity"],
               "particles_vtk_1000": ["dump particles all custom/vtk 1000 "],
               "particles_vtk_100": ["dump particles all custom/vtk 100 "]}
    assert set(variants) == {"baseline", *feature}
    for name, needles in feature.items():
        for needle in needles:
            assert needle in text[name], (name, needle)
            assert [n for n in text if needle in text[n]] == [name], needle
    assert "custom/vtk" not in text["baseline"]


def test_tradeoff_is_a_cli_command():
    from demdeck.cli import build_parser

    args = build_parser().parse_args(["tradeoff", "x.toml", "--knob", "softening", "--values", "1", "10"])
    assert args.knob == "softening" and args.values == [1.0, 10.0] and args.tol == 0.01 and not args.features
    assert isinstance(tradeoff.KNOBS["softening"][1], list)
    args = build_parser().parse_args(["tradeoff", "x.toml", "--features", "--dump-every", "500", "--repeat", "2"])
    assert args.features and args.knob is None and args.dump_every == [500] and args.repeat == 2
    assert (args.rolling_friction, args.cohesion) == (tradeoff.ROLLING_FRICTION, tradeoff.COHESION_J_M3)
    for bad in (["--knob", "nope"], ["--knob", "softening", "--features"], []):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["tradeoff", "x.toml", *bad])


def test_features_refuse_concurrent_runs(tmp_path, capsys):
    assert main(["tradeoff", str(STUDIES / "smoke.toml"), "--features", "--jobs", "2", "--out", str(tmp_path)]) == 1
    assert "one setting at a time" in capsys.readouterr().err


@pytest.mark.engine
@requires_liggghts
def test_quick_pass_of_the_docs_script_writes_the_doc_tables_and_figures(tmp_path):
    """scripts/make_tradeoff_docs.py --quick: real runs of both knobs and the features on the smoke scene."""
    proc = subprocess.run([sys.executable, str(ROOT / "scripts/make_tradeoff_docs.py"), "--quick", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc = (tmp_path / "tradeoff.md").read_text()
    for name in ("rayleigh_fraction", "softening", "features"):
        assert (tmp_path / f"tradeoff_{name}.png").stat().st_size > 1000
        assert f"](tradeoff_{name}.png)" in doc
    assert doc.count("| value | status | wall_s |") == 2 and "| variant | setting | status |" in doc
    assert "0.8 T_R was refused before it started" in doc and "Load average (1, 5, 15 min)" in doc
    assert "demdeck tradeoff studies/smoke.toml --features" in doc
    # a section measured by another command (marked) comes through the regeneration as it was
    for kept in ("## Density scaling", "## Breakage: what crushing costs per stage"):
        assert doc.count(kept) == 1 and doc.index(kept) < doc.index("## Caveats")

    df = pd.read_csv(tmp_path / "tradeoff_features.csv").set_index("variant")
    assert set(tradeoff.FEATURE_COLUMNS) - {"variant"} <= set(df.columns)
    assert list(df.index) == ["baseline", "rolling_friction", "cohesion", "particles_vtk_100"]
    assert (df["status"] == "completed").all()
    assert all(math.isfinite(x) and x > 0 for x in df[["cost_ratio", "ratio_min", "ratio_max"]].to_numpy().ravel())
    assert df.loc["particles_vtk_100", "dump_bytes"] > df.loc["baseline", "dump_bytes"] + 10_000
    changes = [f"change_{q}" for q in tradeoff.QUANTITIES]
    assert (df.loc["particles_vtk_100", changes] == 0).all()                  # dumps change no physics
    rf = pd.read_csv(tmp_path / "tradeoff_rayleigh_fraction.csv")
    assert list(rf["status"]) == ["completed", "refused"]
    assert (pd.read_csv(tmp_path / "tradeoff_softening.csv")["status"] == "completed").all()


def test_bad_seeds_is_one_sentence_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["tradeoff", str(STUDIES / "smoke.toml"), "--knob", "softening", "--seeds", "0", "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip() == "demdeck: error: --seeds must be a whole number from 1 to 1000 (got 0)"
    assert main(["tradeoff", str(STUDIES / "smoke.toml"), "--features", "--seeds", "2", "--out", str(out)]) == 1
    assert not out.exists()
