"""The response table (products/response.py) and its closed forms (physics.py), on real runs of a tiny
periodic pack (tests/data/response_pack.toml, ~270 grains, a few seconds per run) on both engines."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from demdeck import physics, runplan
from demdeck.analysis.positions import write_positions
from demdeck.products.response import (COLUMNS, core_too_small_sentence, jammed_gap_m, pack_areal_concentration_kg_m2,
                                       response_table)
from demdeck.engines import runner_for
from demdeck.engines.prepare import prepare
from demdeck.parsers.dump import read_dump
from demdeck.parsers.local import read_local_dump
from demdeck.rundir.result import write_run_dir
from demdeck.scene.load import load_scene
from demdeck.scene.materials import proppant as proppant_class
from demdeck.sweep.state import STATES
from conftest import DATA, requires_liggghts, run_cli

PACK = DATA / "response_pack.toml"
LOCAL = DATA / "local_dumps"
REQUIRED = ["stage", "closure_stress_pa", "closure_stress_psi", "solid_fraction", "porosity",
            "solid_fraction_core", "porosity_core", "void_ratio", "strain", "coordination_number",
            "rattler_fraction", "d50_m", "sauter_diameter_m", "permeability_m2", "permeability_darcy",
            "areal_concentration_kg_m2", "pack_areal_concentration_kg_m2", "embedment_lower_m", "embedment_upper_m", "pack_width_m", "conductivity_md_ft", "mean_contact_force_n",
            "max_contact_force_n", "emt_strain_increment", "settled", "held_stress_pa", "gap_m", "particles"]


# ---------------------------------------------------------------- closed forms
@pytest.mark.parametrize("lo,hi,expected", [
    ((-2, -2, -2), (2, 2, 2), 4 / 3 * math.pi),          # whole
    ((0, -2, -2), (2, 2, 2), 2 / 3 * math.pi),           # half (one face through the centre)
    ((0, 0, -2), (2, 2, 2), math.pi / 3),                # quarter (an edge through the centre)
    ((0, 0, 0), (2, 2, 2), math.pi / 6),                 # octant (a corner at the centre)
    ((0.5, -2, -2), (2, 2, 2), math.pi * 0.5 ** 2 * (3 - 0.5) / 3),   # only the cap beyond x = 0.5
])
def test_sphere_in_box_volume_closed_cases(lo, hi, expected):
    got = physics.sphere_box_volume((0, 0, 0), 1.0, lo, hi)
    assert got == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("centre,lo,hi", [
    ((0.3, -0.2, 0.1), (0, -0.5, -0.4), (3, 3, 3)),       # three faces (a corner) cut
    ((0.1, 0.2, 0.3), (-0.7, -0.6, -0.5), (0.5, 0.4, 0.9)),  # six faces (box thinner than the sphere)
    ((0, 0, 0), (-0.3, -0.9, -2), (0.2, 0.8, 2)),         # four faces
])
def test_sphere_in_box_volume_against_monte_carlo(centre, lo, hi):
    rng = np.random.default_rng(7)
    p = rng.uniform(-1, 1, (3_000_000, 3))
    p = p[(p ** 2).sum(axis=1) < 1] + np.array(centre)
    mc = ((p >= lo) & (p <= hi)).all(axis=1).mean() * 4 / 3 * math.pi
    se = 4 / 3 * math.pi * math.sqrt(0.25 / len(p))
    assert abs(physics.sphere_box_volume(centre, 1.0, lo, hi) - mc) < 4 * se


def test_kozeny_carman_darcy_width_conductivity_closed_forms():
    k = physics.kozeny_carman_m2(3e-4, 0.4)
    assert k == pytest.approx(9e-8 * 0.064 / (180 * 0.36))
    assert physics.darcy(9.869233e-13) == pytest.approx(1.0)
    assert physics.pack_width_m(9.765, 2650.0, 0.4) == pytest.approx(9.765 / (2650 * 0.6))
    assert physics.conductivity_md_ft(9.869233e-13, 0.3048) == pytest.approx(1000.0)   # 1 D x 1 ft
    # 1000 grains of 0.3 mm quartz on 1 cm^2
    assert pack_areal_concentration_kg_m2(np.full(1000, 1.5e-4), 2650.0, 1e-4) == pytest.approx(
        1000 * 4 / 3 * math.pi * 1.5e-4 ** 3 * 2650 / 1e-4, rel=1e-12)
    assert math.isnan(pack_areal_concentration_kg_m2([1e-4], 2650.0, 0.0))
    # Walton (smooth spheres): inverting the stress law returns the strain
    eps = physics.walton_oedometric_strain(1e7, 0.6, 6.0, 70e9, 0.17, rough=False)
    assert 0.6 * 6.0 * 70e9 / (1 - 0.17 ** 2) * eps ** 1.5 / (6 * math.pi) == pytest.approx(1e7)


# ---------------------------------------------------------------- parsers on files the engines wrote
@pytest.mark.parametrize("engine,columns", [("liggghts", 5), ("lammps", 3)])
def test_local_dumps_the_engines_wrote(engine, columns):
    c = read_local_dump(LOCAL / f"{engine}_contacts.txt")
    p = read_dump(LOCAL / f"{engine}_particles.txt")
    assert len(c.columns) == columns + 1 and c["step"].iloc[0] == 24279 and len(c) in (15, 12)
    assert set(c.iloc[:, 1:3].to_numpy().ravel().astype(int)) <= set(p["id"])
    assert p["c_contacts"].sum() == 2 * len(c)    # contact/atom counts each grain-grain pair twice


# ---------------------------------------------------------------- real runs
#: the pack with smooth side walls instead of periodic sides
WALLED = ['domain={lo_m=[-0.0012, -0.0012, -0.0002], hi_m=[0.0012, 0.0012, 0.0032]}', "walls.plane_friction=0.0",
          'walls.planes=[{name="x_lo", axis="x", position_m=-0.00105}, {name="x_hi", axis="x", position_m=0.00105}, '
          '{name="y_lo", axis="y", position_m=-0.00105}, {name="y_hi", axis="y", position_m=0.00105}]']
#: the pack narrowed to 4.5 grains across (periodic) and about 9 high when loaded: the smallest that leaves
#: a core box (products/response.py CORE_MIN_DIAMETERS, 4 diameters across inside margins of 2 from each
#: platen; about 5 high here). The plain pack (7 across, 5 high) has none: its rows use the whole cell.
CORE = ['domain={lo_m=[-0.000675, -0.000675, -0.0002], hi_m=[0.000675, 0.000675, 0.0057], periodic=["x", "y"]}',
        'walls.meshes=[{name="lower", axis="z", position_m=0.0}, {name="upper", axis="z", position_m=0.0055}]',
        "stages[load_2000psi].duration_s=0.0036"]


def _run(scene, engine, out, overrides=()):
    prepared = prepare(load_scene(scene, list(overrides)), engine)
    run_dir = write_run_dir(prepared, out, overwrite=True)
    res = runner_for(engine).run(run_dir, prepared, progress=False)
    assert res.status == "completed", res.reason
    from demdeck.products.response import finish_run
    from demdeck.products.tables import stress_table

    finish_run(run_dir, stress_table(run_dir), res.status)
    return run_dir


@pytest.fixture(scope="module")
def packs(tmp_path_factory):
    """The pack on LIGGGHTS as silica sand and as ceramic: {proppant: (run dir, response table)}."""
    import shutil

    if shutil.which("liggghts") is None:
        pytest.skip("LIGGGHTS is not installed")
    tmp = tmp_path_factory.mktemp("packs")
    out = {}
    for proppant in ("silica_sand", "ceramic"):
        run_dir = _run(PACK, "liggghts", tmp / proppant, [*CORE, f"material.proppant={proppant}"])
        out[proppant] = (run_dir, pd.read_csv(run_dir / "response.csv"))
    return out


def test_jammed_gap_is_interpolated_at_the_threshold_not_the_first_output_step_past_it():
    # interval means of a platen closing 31 um per interval on a stress that triples per interval, as on
    # the proppant scene: the seating stress (0.1 MPa) lies a quarter of the way into the third interval
    gaps = pd.DataFrame({"gap_m": [3.50e-3, 3.469e-3, 3.438e-3, 3.407e-3],
                         "platen_stress_pa": [0.0, 0.05e6, 0.25e6, 0.75e6]})
    assert jammed_gap_m(gaps, 0.1e6) == pytest.approx(3.469e-3 - 0.25 * 31e-6, rel=1e-12)
    assert jammed_gap_m(gaps, 0.25e6) == pytest.approx(3.438e-3, rel=1e-12)  # exactly on a step
    assert jammed_gap_m(gaps, 0.01e6) == pytest.approx(3.50e-3 - 0.2 * 31e-6, rel=1e-12)
    assert jammed_gap_m(gaps.iloc[1:], 0.01e6) == 3.469e-3                 # above it from the first step on
    assert math.isnan(jammed_gap_m(gaps, 1e9))                            # never seated


@requires_liggghts
def test_response_csv_has_the_columns_one_row_per_loading_stage(packs):
    run_dir, resp = packs["silica_sand"]
    assert [c for c in REQUIRED if c not in resp.columns] == []
    assert list(resp["stage"]) == ["load_2000psi", "load_4000psi", "load_6000psi"]
    assert pd.read_parquet(run_dir / "response.parquet").shape == resp.shape
    assert resp["settled"].all()
    assert np.allclose(resp["solid_fraction"] + resp["porosity"], 1.0)
    assert np.allclose(resp["solid_fraction_core"] + resp["porosity_core"], 1.0)
    assert (resp["flow_basis"] == "core").all() and (resp["core_size_diameters"] >= 4).all()
    result = json.loads((run_dir / "result.json").read_text())
    assert result["answer"] == "settled" and result["unsettled_stages"] == []
    assert result["insertion"]["requested"] == runplan.particle_count(load_scene(PACK, CORE).scene)
    assert result["insertion"]["inserted"] == resp["particles"].iloc[0]


@requires_liggghts
def test_kozeny_carman_and_conductivity_hold_for_the_tables_own_numbers(packs):
    _, resp = packs["silica_sand"]
    for r in resp.itertuples():
        n, d = r.porosity_core, r.sauter_diameter_m
        assert r.permeability_m2 == pytest.approx(d ** 2 * n ** 3 / (180 * (1 - n) ** 2), rel=1e-12)
        assert r.permeability_darcy == pytest.approx(r.permeability_m2 / 9.869233e-13, rel=1e-12)
        # the pack's thickness less the depth its outer grains sink into the two (steel) platens
        assert 0 < r.embedment_lower_m < 1e-6 and 0 < r.embedment_upper_m < 1e-6
        assert r.pack_width_m == pytest.approx(r.areal_concentration_kg_m2 / (2650 * (1 - n))
                                               - r.embedment_lower_m - r.embedment_upper_m, rel=1e-12)
        assert r.conductivity_md_ft == pytest.approx(r.permeability_darcy * 1000 * r.pack_width_m / 0.3048,
                                                     rel=1e-12)
        assert r.areal_concentration_kg_m2 == pytest.approx(9.765, abs=1e-3)   # 2 lb/ft^2
        grains = r.particles * math.pi / 6 * 3e-4 ** 3 * 2650      # 0.3 mm grains over the 1.35 mm square box
        assert r.pack_areal_concentration_kg_m2 == pytest.approx(grains / 0.00135 ** 2, rel=1e-9)


@requires_liggghts
def test_the_pack_flow_basis_reads_the_whole_gap_of_the_same_dumps(packs, tmp_path):
    """`[response] flow_basis = "pack"` on the same LIGGGHTS run: Kozeny-Carman and the width of the whole
    cell (its porosity, every grain's Sauter diameter), the core box still measured; the looser layers along
    the platens make the gap's permeability the larger."""
    import shutil

    from demdeck.products.response import response_table

    run_dir, core = packs["silica_sand"]
    copy = shutil.copytree(run_dir, tmp_path / "run")
    record = json.loads((copy / "scene.json").read_text())
    record["scene"].setdefault("response", {})["flow_basis"] = "pack"
    (copy / "scene.json").write_text(json.dumps(record))
    pack = response_table(copy)
    assert (pack["flow_basis"] == "pack").all() and (core["flow_basis"] == "core").all()
    assert np.allclose(pack["porosity_core"], core["porosity_core"], rtol=1e-12)
    assert np.allclose(pack["porosity"], core["porosity"], rtol=1e-12)
    assert (pack["porosity"] > pack["porosity_core"]).all()
    for r in pack.itertuples():
        n, d = r.porosity, r.sauter_diameter_m
        assert d == pytest.approx(3e-4, rel=1e-9)                       # every grain: one size here
        assert r.permeability_m2 == pytest.approx(d ** 2 * n ** 3 / (180 * (1 - n) ** 2), rel=1e-12)
        assert r.pack_width_m == pytest.approx(r.areal_concentration_kg_m2 / (2650 * (1 - n))
                                               - r.embedment_lower_m - r.embedment_upper_m, rel=1e-12)
    assert (pack["permeability_m2"].to_numpy() > core["permeability_m2"].to_numpy()).all()
    assert core_too_small_sentence(pack, "stage") is None


@requires_liggghts
def test_the_emt_strains_start_at_the_seating_stress_as_the_dem_strain_does(packs):
    _, resp = packs["silica_sand"]
    seat = 200 * 6894.757293168
    quartz = proppant_class("silica_sand")
    for r in resp.itertuples():
        args = (r.solid_fraction_core, r.coordination_number, quartz.youngs_modulus_pa, quartz.poissons_ratio)
        for rough, got in ((False, r.emt_strain_smooth), (True, r.emt_strain_rough)):
            e = [physics.walton_oedometric_strain(p, *args, rough=rough) for p in (seat, r.closure_stress_pa)]
            assert got == pytest.approx((e[1] - e[0]) / (1 - e[0]), rel=1e-12)
    first = resp.iloc[0]
    assert first["emt_strain_increment"] == pytest.approx(first["emt_strain_smooth"], rel=1e-12)   # from the seat
    # the frictional DEM pack strains more than both affine bounds, and rough spheres less than smooth ones
    assert (resp["strain"] > resp["emt_strain_smooth"]).all() and (resp["emt_strain_smooth"] > resp["emt_strain_rough"]).all()


@requires_liggghts
def test_core_porosity_falls_strain_rises_coordination_plausible(packs):
    _, resp = packs["silica_sand"]
    assert (resp["flow_basis"] == "core").all()       # one basis for the whole run
    assert (np.diff(resp["porosity_core"]) < 0).all(), resp["porosity_core"].tolist()
    assert (np.diff(resp["strain"]) > 0).all() and (resp["strain"] > 0).all(), resp["strain"].tolist()
    assert resp["coordination_number"].between(3, 8).all(), resp["coordination_number"].tolist()
    assert resp["porosity_core"].between(0.3, 0.5).all()
    assert (resp["max_contact_force_n"] > resp["mean_contact_force_n"]).all()
    assert (resp["held_stress_pa"] / resp["closure_stress_pa"]).between(0.9, 1.1).all()
    assert resp["jammed_gap_m"].nunique() == 1 and (resp["seating_stress_pa"] == 200 * 6894.757293168).all()


@requires_liggghts
def test_softer_proppant_strains_more(packs):
    sand, ceramic = packs["silica_sand"][1], packs["ceramic"][1]
    # E 94.5 GPa against 224.9 GPa (docs/materials.md): the increments under load (after jamming) differ clearly
    assert (sand["strain_increment"].iloc[1:].to_numpy() > ceramic["strain_increment"].iloc[1:].to_numpy()).all()
    assert sand["strain"].iloc[-1] > ceramic["strain"].iloc[-1]


@requires_liggghts
def test_both_engines_same_contacts_and_porosity_from_the_same_start(packs, tmp_path):
    """LIGGGHTS' loaded silica pack (side walls: a positions-file start in a periodic LIGGGHTS box fails,
    see the module's note) as a shared start, the platen just above it, two short stages on both."""
    total = prepare(load_scene(PACK, WALLED), "liggghts").deck.manifest.total_steps
    pre = _run(PACK, "liggghts", tmp_path / "pre", [*WALLED, f"outputs.particles_vtk_every_steps={total}"])
    csv = write_positions(pre, tmp_path / "start.csv", velocities=False)
    grains = pd.read_csv(csv)
    top = float((grains["z_m"] + grains["diameter_m"] / 2).max())
    overrides = [*WALLED, f'insertion={{positions_file="{csv}"}}', "allow_external_files=true",
                 f'walls.meshes=[{{name="lower", axis="z", position_m=0.0}}, '
                 f'{{name="upper", axis="z", position_m={top + 1.5e-5:.9g}}}]',
                 'stages=[{name="fill", steps=100}, {name="load_2000psi", duration_s=0.0003, '
                 'closure_stress_psi=2000}, {name="load_4000psi", duration_s=0.0003, closure_stress_psi=4000}]']
    got = {e: response_table(_run(PACK, e, tmp_path / e, overrides)) for e in ("liggghts", "lammps")}
    lig, lmp = got["liggghts"], got["lammps"]
    assert len(lig) == len(lmp) == 2
    # 7 grains across inside side walls: no core box (3 diameters across inside the margins), the whole cell
    assert (lig["flow_basis"] == "pack").all() and (lmp["flow_basis"] == "pack").all()
    for col in ("coordination_number", "porosity", "solid_fraction", "sauter_diameter_m"):
        rel = np.abs(lmp[col].to_numpy() - lig[col].to_numpy()) / lig[col].to_numpy()
        assert (rel < 0.02).all(), (col, lig[col].tolist(), lmp[col].tolist())
    # a mean over the few dozen grains touching each platen, whose set differs between the engines' packs:
    # 8 % apart at 2000 psi on the lower platen, 0.4 % at 4000 psi (measured)
    for col in ("embedment_lower_m", "embedment_upper_m"):
        rel = np.abs(lmp[col].to_numpy() - lig[col].to_numpy()) / lig[col].to_numpy()
        assert (rel < 0.15).all(), (col, lig[col].tolist(), lmp[col].tolist())


@requires_liggghts
def test_a_stage_that_ends_before_the_servo_settles_is_unsettled_not_done(tmp_path):
    proc = run_cli("run", PACK, "--out", tmp_path / "r", "--quiet",
                   "--set", 'stages=[{name="fill", steps=100}, {name="load", steps=3000, closure_stress_psi=2000}]')
    assert proc.returncode == 0, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert "unsettled" in last and "load" in last
    result = json.loads((tmp_path / "r" / "result.json").read_text())
    assert result["answer"] == "unsettled" and result["unsettled_stages"] == ["load"]
    resp = pd.read_csv(tmp_path / "r" / "response.csv")
    assert list(resp["settled"]) == [False]
    status = run_cli("status", tmp_path / "r")
    assert "unsettled" in status.stdout
    assert "unsettled" in STATES


def test_response_columns_documented():
    assert [c for c in REQUIRED if c not in COLUMNS] == []


def test_estimate_predicts_the_inserted_count_and_refuses_unreachable_fractions():
    from demdeck import cost

    scene = load_scene(PACK).scene
    assert cost.insertion_forecast(scene).predicted == runplan.particle_count(scene)   # nothing measured
    cost.record_insertion("liggghts", 0.35, 327, 268)
    cost.record_insertion("liggghts", 0.36, 1000, 820)
    cost.record_insertion("liggghts", 0.20, 100, 100)     # another bucket: not used
    f = cost.insertion_forecast(scene)
    assert f.records == 2 and f.predicted == round(327 * 820 / 1000)
    proc = run_cli("estimate", PACK, "--set", "insertion.volume_fraction=0.45")
    assert proc.returncode == 2
    assert "0.3841" in proc.stderr and "reached in this machine's runs" in proc.stderr


def test_response_csv_on_lammps_with_periodic_sides(tmp_path):
    pytest.importorskip("lammps")
    # the pack's own 2000 psi length: at 0.0015 s whether the servo settles depends on the realization
    # (a checkpoint's step rebuilds the neighbour lists, which changes the trajectory at round-off level)
    run_dir = _run(PACK, "lammps", tmp_path / "lmp")
    resp = pd.read_csv(run_dir / "response.csv")
    assert [c for c in REQUIRED if c not in resp.columns] == [] and len(resp) == 3
    assert "boundary p p m" in (run_dir / "in.deck").read_text()
    assert resp["settled"].all() and (np.diff(resp["porosity"]) < 0).all()
    assert resp["coordination_number"].between(3, 8).all()
    # 5 grains high when loaded: no core box, so the whole cell: porosity and every grain's Sauter diameter
    assert (resp["flow_basis"] == "pack").all() and resp["porosity_core"].isna().all()
    assert (resp["core_size_diameters"] < 4).all()
    for r in resp.itertuples():
        n = r.porosity
        assert r.sauter_diameter_m == pytest.approx(3e-4, rel=1e-9)
        assert r.permeability_m2 == pytest.approx(r.sauter_diameter_m ** 2 * n ** 3 / (180 * (1 - n) ** 2), rel=1e-12)
        assert r.pack_width_m == pytest.approx(r.areal_concentration_kg_m2 / (2650 * (1 - n))
                                               - r.embedment_lower_m - r.embedment_upper_m, rel=1e-12)
    sentence = core_too_small_sentence(resp, "stage")
    assert sentence.startswith("the core box is too small at stage(s) load_2000psi, load_4000psi, load_6000psi: ")
    assert "a wider domain or a larger areal concentration" in sentence and "\n" not in sentence


def test_the_seating_stress_is_a_validated_scene_field_out_of_the_scene_id_while_default():
    from demdeck.errors import SceneError
    from demdeck.scene.model import DEFAULT_SEATING_STRESS_PA, PSI_PA

    default = load_scene(PACK).scene
    assert default.response.seating_stress_pa == DEFAULT_SEATING_STRESS_PA == pytest.approx(200 * PSI_PA)
    assert "seating" not in default.canonical_json()
    same = load_scene(PACK, [f"response.seating_stress_pa={DEFAULT_SEATING_STRESS_PA!r}"]).scene
    assert same.scene_id() == default.scene_id()
    assert load_scene(PACK, ["response.seating_stress_pa=1e6"]).scene.scene_id() != default.scene_id()
    for bad in ("0", "-1e6", "2e9", '"1 MPa"'):
        with pytest.raises(SceneError) as exc:
            load_scene(PACK, [f"response.seating_stress_pa={bad}"])
        assert "response.seating_stress_pa" in str(exc.value) and "\n" not in str(exc.value).strip()
    proc = run_cli("estimate", PACK, "--set", "response.seating_stress_pa=-5")
    assert proc.returncode != 0 and "Traceback" not in proc.stderr and "seating_stress_pa" in proc.stderr


def test_a_staircase_starting_below_the_seating_stress_gets_one_sentence():
    assert runplan.seating_stress_warnings(load_scene(PACK).scene) == []     # 2000 psi >= 200 psi
    low = load_scene(PACK, ["stages[load_2000psi].closure_stress_psi=100"]).scene
    (w,) = runplan.seating_stress_warnings(low)
    assert w.startswith("stage 'load_2000psi' targets 100 psi, below the seating stress 200 psi ")
    assert "response.seating_stress_pa at most 6.895e+05 Pa" in w and w in runplan.scene_warnings(low)
    proc = run_cli("estimate", PACK, "--set", "stages[load_2000psi].closure_stress_psi=100")
    assert proc.returncode == 0 and "below the seating stress" in proc.stderr


def test_stage_pack_without_a_core_box_where_there_is_room_for_one():
    """response_table passes with_core=False to every stage once one stage has no room for a core box (one
    flow basis per run): the snapshot then reports the whole cell even where a core box would fit."""
    from demdeck.products.response import CellGeometry, stage_pack

    inf = math.inf
    geo = CellGeometry(axis=2, servo="upper", fixed="lower", fixed_position_m=0.0, servo_start_m=0.01,
                       area_m2=1e-4, lateral_lo=(-inf, -inf, -inf), lateral_hi=(inf, inf, inf), side_planes=(),
                       periodic=("x", "y"), box_lo=(0.0, 0.0, -0.001), box_hi=(0.01, 0.01, 0.011))
    g = np.arange(0.0005, 0.01, 0.001)          # a simple cubic array of 1 mm grains, 10 x 10 x 10
    x, y, z = (a.ravel() for a in np.meshgrid(g, g, g))
    parts = pd.DataFrame(dict(id=np.arange(1, len(x) + 1), x=x, y=y, z=z, radius=np.full(len(x), 0.0005)))
    cons = pd.DataFrame(dict(id1=pd.Series(dtype="int64"), id2=pd.Series(dtype="int64"), fn=pd.Series(dtype=float)))
    with_box = stage_pack(parts, cons, geo, 0.01)
    without = stage_pack(parts, cons, geo, 0.01, with_core=False)
    assert with_box["flow_basis"] == "core" and with_box["core_box"] is not None
    assert without["flow_basis"] == "pack" and without["core_box"] is None
    assert math.isnan(without["solid_fraction_core"]) and without["sauter_diameter_m"] == pytest.approx(0.001)
    assert without["solid_fraction"] == pytest.approx(with_box["solid_fraction"])
    # [response] flow_basis = "pack": the whole cell for the flow, the core box still measured
    chosen = stage_pack(parts, cons, geo, 0.01, flow="pack")
    assert chosen["flow_basis"] == "pack" and chosen["core_box"] == with_box["core_box"]
    assert chosen["solid_fraction_core"] == pytest.approx(with_box["solid_fraction_core"])
    assert chosen["flow_box"] == without["flow_box"] != with_box["flow_box"]


def test_a_pack_basis_by_choice_is_not_a_core_box_too_small():
    """core_too_small_sentence speaks of rows whose core box is missing, not of a scene that chose the whole
    cell ([response] flow_basis = "pack") and has its core columns."""
    row = dict(stage="load_2000psi", settled=True, flow_basis="pack", porosity=0.42, core_size_diameters=6.0)
    assert core_too_small_sentence(pd.DataFrame([dict(row, porosity_core=0.40)]), "stage") is None
    small = core_too_small_sentence(pd.DataFrame([dict(row, porosity_core=math.nan, core_size_diameters=3.0)]),
                                    "stage")
    assert small.startswith("the core box is too small at stage(s) load_2000psi: 3 largest grain diameters")
