"""Issue 14, grains that crush, on real engines: the crush loop on both engines (LIGGGHTS through its C
library, LAMMPS through its module), fines and crushed grains per stage, the K-value, mass and volume
kept to rounding, the grain stress from the Hertz wall overlaps against the engine's own platen force,
the three proppants ranked by strength, and a scene without breakage rendered as before."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from demdeck.breakage.stress import _wall_contacts
from demdeck.scene.walls import Wall
from demdeck.rundir.manifest import load_manifest
from demdeck.parsers.dump import read_dump
from demdeck.products.tables import stress_table

from conftest import DATA, requires_liggghts, run_cli
from test_time_to_answer import requires_lammps

PACK = DATA / "crush_pack.toml"
pytestmark = [pytest.mark.engine]


def _json(path):
    return json.loads(path.read_text())


@pytest.fixture(scope="module", params=[pytest.param("liggghts", marks=requires_liggghts),
                                        pytest.param("lammps", marks=requires_lammps)])
def crushed(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("crush") / request.param
    proc = run_cli("run", PACK, "--out", out, "--engine", request.param, "--set", "breakage.max_rounds=4", check=True)
    (out.parent / f"{request.param}.stdout").write_text(proc.stdout)
    (out.parent / f"{request.param}.stderr").write_text(proc.stderr)
    return request.param, out


def test_a_crushing_run_prints_fines_and_k_value_and_counts_only_inserted_grains(crushed):
    """Issue 27.5: `demdeck run` of a crushing scene prints the fines per stage and the K-value (it printed
    only a warning), and result.json's insertion counts the grains the insertion made, not the fragments
    of later crush rounds (it read "shortfall": -2.06)."""
    engine, out = crushed
    stdout = (out.parent / f"{engine}.stdout").read_text()
    resp = pd.read_csv(out / "response.csv")
    res = _json(out / "result.json")
    assert "fines %" in stdout
    for _, r in resp.iterrows():
        row = next(line for line in stdout.splitlines() if line.startswith(f"| {r['stage']} ") and "True" in line)
        assert f"| {100 * r['fines_fraction']:.3g} " in row, (row, r["fines_fraction"])
    k = res["k_value"]
    k_line = next(line for line in stdout.splitlines() if line.startswith("K-value"))
    assert (f"{k['k_value_psi']:.0f} psi" in k_line) if k["k_value_psi"] is not None else "below" in k_line
    for stage in res["crush_unfinished_stages"]:
        assert stage in k_line or stage in stdout.split("K-value", 1)[1]
    first = pd.read_csv(out / "breakage.csv").iloc[0]     # the first crush check: before any crushing
    ins = res["insertion"]
    assert ins["inserted"] == int(first["grains"]) and ins["inserted"] <= ins["requested"], ins
    assert ins["shortfall"] >= 0.0


def test_a_crushing_pack_answers_fines_and_k_value(crushed):
    engine, out = crushed
    res = _json(out / "result.json")
    assert res["status"] == "completed" and res["answer"] == "settled"
    resp = pd.read_csv(out / "response.csv")
    assert list(resp["stage"]) == ["load_2000psi", "load_4000psi", "load_6000psi"]
    fines = resp["fines_fraction"].to_numpy()
    assert np.all(np.diff(fines) >= 0), fines            # fines never fall as the stress rises
    assert resp["crushed_grains_total"].iloc[-1] > 0 and (np.diff(resp["crushed_grains_total"]) >= 0).all()
    assert (resp["crushed_grains"].cumsum() == resp["crushed_grains_total"]).all()
    k = res["k_value"]
    assert res["k_value_psi"] == k["k_value_psi"] and k["limit"] == 0.10
    assert k["bound"] in ("exact", "at_least", "below")
    if k["k_value_psi"] is not None:
        assert fines[resp["closure_stress_psi"].round() <= k["k_value_psi"]].max() <= 0.10
    # every crush round of the log; a stage that finished ended on a round that crushed nothing
    log = pd.read_csv(out / "breakage.csv")
    summary = _json(out / "breakage.json")
    for stage, info in summary["stages"].items():
        rounds = log[log["stage"] == stage]
        assert len(rounds) == info["rounds"] and int(rounds["crushed"].sum()) == info["crushed"]
        if info["finished"]:
            assert rounds["crushed"].iloc[-1] == 0
    assert int(log["crushed"].sum()) == resp["crushed_grains_total"].iloc[-1]
    # the fragments grow into place damped: once grown the fastest of a round moves at a few times the servo's
    # top speed (1 m/s here). Two equal fragments, undamped, left at a median 5 m/s, up to 30, damped at a
    # median of at most 3; the eight of an Apollonian crush, light hexlet spheres among them, at a median of
    # 1.6 (LIGGGHTS) and 5.6 m/s (LAMMPS), at most 6.7 m/s (docs/breakage.md). On a 2-core AMD EPYC (2026-12-24)
    # the same LIGGGHTS run gave other packs (the last bits of a library's arithmetic differ by CPU, and a
    # crushing pack is chaotic): a median 4.5 m/s, and 22.7 m/s in one round crushing six grains among earlier
    # fragments at 6000 psi. So the bound on the fastest is the undamped run's top, 30 m/s: it catches a
    # fragment blown out of an overlap (hundreds of m/s), not the damping's tail
    speeds = log.loc[log["crushed"] > 0, "fragment_speed_max_m_s"]
    assert len(speeds) and speeds.median() <= 8.0 and speeds.max() <= 30.0, speeds.tolist()
    # each crushed grain became its fragments (the default: the 8 of an Apollonian generation 1)
    assert summary["fragment_model"] == "apollonian"
    assert summary["grains_last"] - summary["grains_first"] == int(log["fragments"].sum() - log["crushed"].sum())
    assert int(log["fragments"].sum()) == 8 * int(log["crushed"].sum())
    # mass and volume in the engine's own first and last particle dumps: the same to rounding
    assert abs(summary["mass_relative_change"]) <= 1e-12
    assert abs(summary["volume_relative_change"]) <= 1e-12
    final = read_dump(out / "post/breakage/final_particles.txt")
    assert len(final) == summary["grains_last"]
    assert final["mass"].sum() == pytest.approx(summary["mass_first_kg"], rel=1e-12)
    _wall_forces_add_up(out)
    # no resume: each grain's highest stress lived in the child process (one sentence, no traceback)
    proc = run_cli("run", "--resume", out)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "breakage" in proc.stderr or "nothing to resume" in proc.stderr or "LAMMPS" in proc.stderr


def _wall_forces_add_up(out):
    """sigma = F_max / d^2 takes a grain's wall contact from its Hertz overlap: over the grains touching the
    fixed platen those forces add up to the engine's own averaged platen force."""
    b = load_manifest(out).breakage
    table = stress_table(out)
    for tag in ("load_2000psi_r0", "load_4000psi_r0"):
        p = read_dump(out / f"post/breakage/{tag}_particles.txt")
        step = int(p["step"].iloc[0])
        lower = table[(table["wall"] == "lower") & (table["step"] <= step)].iloc[-1]
        wall = next(w for w in b.walls if w.axis == 2)
        _, force, _ = _wall_contacts(p, [Wall(2, wall.position_m)], b.e_star_wall_pa)
        assert force.sum() == pytest.approx(abs(lower["mean_force_n"]), rel=0.01), tag


@requires_liggghts
def test_sand_crushes_more_than_resin_coated_more_than_ceramic(tmp_path):
    """At 6000 psi, on a pack of about 380 grains: fines of sand > resin-coated > ceramic, and the sand
    loses more of its conductivity than the ceramic (one crush round a stage: the order before the cascade
    of docs/breakage.md; on a 2-core AMD EPYC, 2026-12-25, fines 3.9 / 0.72 / 0 % and kept 0.66 / 0.77 /
    0.95; with 3 rounds 6.1 / 1.5 / 0 % and 0.54 / 0.67 / 0.95 at 1.4x the CPU time; with 10 the order
    holds as well, at twice the cost of 3). Measured with the seed's elastic set,
    which it keeps (docs/materials.md): with the sourced classes the resin-coated grain is no longer 2.3x
    stiffer than the sand, and at 3 rounds it crushed nothing (sand 0.99 %, resin-coated and ceramic 0 %). At
    0.18 T_R: the seed's sand at 6000 psi allows 0.189 T_R (docs/timestep.md)."""
    wide = ["--set", "domain.lo_m=[-0.0017,-0.0017,-0.0001]", "--set", "domain.hi_m=[0.0017,0.0017,0.003]",
            "--set", "walls.planes[0].position_m=-0.0015", "--set", "walls.planes[1].position_m=0.0015",
            "--set", "walls.planes[2].position_m=-0.0015", "--set", "walls.planes[3].position_m=0.0015"]
    resp = {}
    for proppant in ("silica_sand", "resin_coated", "ceramic"):
        out = tmp_path / proppant
        run_cli("run", PACK, "--out", out, "--set", f"material.proppant={proppant}", "--set", "breakage.max_rounds=1",
                "--set", "material.elastic_set=seed", "--set", "timestep.rayleigh_fraction=0.18", *wide, check=True)
        resp[proppant] = pd.read_csv(out / "response.csv").set_index("stage")
        assert _json(out / "result.json")["k_value"]["bound"] in ("exact", "at_least", "below")
    last = {k: float(v.loc["load_6000psi", "fines_fraction"]) for k, v in resp.items()}
    assert last["silica_sand"] > last["resin_coated"] > last["ceramic"] >= 0.0, last
    kept = {k: v.loc["load_6000psi", "conductivity_md_ft"] / v.loc["load_2000psi", "conductivity_md_ft"]
            for k, v in resp.items()}
    assert kept["silica_sand"] < kept["ceramic"], kept


@requires_liggghts
def test_a_resin_coat_that_holds_fragments_makes_fewer_fines(tmp_path):
    """Encapsulation (issue 23.3): the same pack, strength and seed, with a coat that holds half the
    sub-sieve fragments of a crushed grain and without one: the same crushing (the coat's draws are a stream
    of their own, and held fragments stay in the run), fewer fines, and breakage.json says what was held."""
    fines, held, crushed = {}, {}, {}
    for coat in ("0", "0.5"):
        out = tmp_path / f"coat{coat}"
        run_cli("run", PACK, "--out", out, "--set", "breakage.max_rounds=1",
                "--set", f"breakage.coat_retained_fraction={coat}", check=True)
        resp = pd.read_csv(out / "response.csv").set_index("stage")
        fines[coat] = float(resp.loc["load_6000psi", "fines_fraction"])
        crushed[coat] = int(resp.loc["load_6000psi", "crushed_grains_total"])
        summary = _json(out / "breakage.json")
        held[coat] = summary["mass_retained_kg"]
        assert abs(summary["mass_relative_change"]) <= 1e-12
    assert crushed["0"] == crushed["0.5"] > 0
    assert fines["0"] > 0.0 and fines["0.5"] < fines["0"], fines
    # the response's fines come from the stage-end dumps, whose radii carry about 7 digits
    assert held["0"] == 0.0 and fines["0.5"] == pytest.approx(fines["0"] - held["0.5"] / summary["mass_first_kg"],
                                                            abs=1e-6)


@requires_liggghts
def test_lumped_fines_leave_the_run_but_count_as_fines(tmp_path):
    """breakage.fines = "lumped": no grain below the sieve is left in the run, the mass left out is in
    breakage.csv and breakage.json (grains + lumped = the first mass, to rounding), and the response's fines
    are that mass over the whole."""
    out = tmp_path / "lumped"
    run_cli("run", PACK, "--out", out, "--set", "breakage.max_rounds=2", "--set", "breakage.fines=lumped", check=True)
    summary = _json(out / "breakage.json")
    log = pd.read_csv(out / "breakage.csv")
    final = read_dump(out / "post/breakage/final_particles.txt")
    sieve = summary["fines_below_m"]
    assert (2.0 * final["radius"] >= sieve).all()
    assert summary["mass_lumped_kg"] > 0
    assert summary["mass_lumped_kg"] == pytest.approx(float(log["lumped_kg"].sum()), rel=1e-12)
    assert final["mass"].sum() + summary["mass_lumped_kg"] == pytest.approx(summary["mass_first_kg"], rel=1e-12)
    assert abs(summary["mass_relative_change"]) <= 1e-12
    resp = pd.read_csv(out / "response.csv").set_index("stage")
    assert resp.loc["load_6000psi", "fines_fraction"] == pytest.approx(   # stage-end radii: about 7 digits
        summary["mass_lumped_kg"] / summary["mass_first_kg"], rel=1e-5)


def test_a_scene_without_breakage_renders_as_before(tmp_path):
    on = tmp_path / "on"
    off = tmp_path / "off"
    run_cli("render", PACK, "--out", on, check=True)
    run_cli("render", PACK, "--out", off, "--set", "breakage.enabled=false", check=True)
    text_on, text_off = (on / "in.deck").read_text(), (off / "in.deck").read_text()
    assert "# demdeck:crush load_6000psi" in text_on and (on / "breakage/check.in").is_file()
    assert "demdeck:crush" not in text_off and not (off / "breakage").exists()
    assert "breakage" not in _json(off / "outputs.json")
    # without breakage the deck is the deck of the same scene file with no [breakage] section at all
    plain = tmp_path / "plain.toml"
    plain.write_text(PACK.read_text().replace("[breakage]\nenabled = true\n", ""))
    run_cli("render", plain, "--out", tmp_path / "plain", check=True)
    assert (tmp_path / "plain" / "in.deck").read_text().split("\n", 1)[1] == text_off.split("\n", 1)[1]


@requires_liggghts
def test_liggghts_crushes_on_two_ranks(tmp_path):
    """The crush loop on 2 ranks of the LIGGGHTS library under OpenMPI: rank 0 decides, every rank reads the
    round's commands through the engine; the child finalises MPI, so mpirun calls the run a success. One
    round a stage: four crush checks on 2 ranks, the last among the fragments of those before."""
    out = tmp_path / "np2"
    run_cli("run", PACK, "--out", out, "--np", "2", "--set", "breakage.max_rounds=1", check=True)
    res = _json(out / "result.json")
    assert res["status"] == "completed" and res["np"] == 2
    summary = _json(out / "breakage.json")
    assert abs(summary["mass_relative_change"]) <= 1e-12
    log = pd.read_csv(out / "breakage.csv")
    assert int(log["crushed"].sum()) > 0
    assert sum(s["crushed"] for s in summary["stages"].values()) == int(log["crushed"].sum())
    assert summary["grains_last"] - summary["grains_first"] == int(log["fragments"].sum() - log["crushed"].sum())
