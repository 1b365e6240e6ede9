"""response.permeability = "pore_scale": the pore-scale columns of response.csv, blank by default; the
Kozeny-Carman estimate from the core box's own grains (Sauter diameter in the core, fines included); the
report draws the pore-scale conductivity beside Kozeny-Carman's against closure stress when response.csv
has it, and only then (on the same real smoke run)."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pandas as pd
import pytest

from demdeck import physics
from demdeck.errors import SceneError
from demdeck.products import response
from demdeck.products.permeability import forchheimer_beta_1_per_m, permeability
from demdeck.products.response import (CORE_MARGIN_DIAMETERS, CORE_MIN_DIAMETERS, PORE_SCALE_RESOLUTION, CellGeometry,
                                       core_box, predicted_pore_seconds, response_table, stage_pack)
from demdeck.rundir.names import RESPONSE_CSV, SCENE
from demdeck.scene.load import load_scene
from conftest import SMOKE, requires_liggghts, run_cli

PORE = ['response.permeability="pore_scale"']
PORE_COLUMNS = ["permeability_pore_m2", "conductivity_pore_md_ft", "beta_1_per_m", "pore_solve_s"]


# ---------------------------------------------------------------- the option
def test_the_option_is_validated_and_stays_out_of_the_scene_id_while_default():
    default = load_scene(SMOKE).scene
    assert default.response.permeability == "kozeny_carman"
    assert "permeability" not in json.dumps(default.model_dump(mode="json"))
    same = load_scene(SMOKE, ['response.permeability="kozeny_carman"']).scene
    assert same.scene_id() == default.scene_id()
    assert load_scene(SMOKE, PORE).scene.scene_id() != default.scene_id()
    with pytest.raises(SceneError) as exc:
        load_scene(SMOKE, ['response.permeability="darcy"'])
    msg = str(exc.value)
    assert "response.permeability" in msg and "pore_scale" in msg and "\n" not in msg.strip()
    proc = run_cli("estimate", SMOKE, "--set", 'response.permeability="lbm"')
    assert proc.returncode != 0 and "Traceback" not in proc.stderr and "response.permeability" in proc.stderr


def test_estimate_states_the_solve_seconds_only_with_pore_scale():
    proc = run_cli("estimate", SMOKE, "--set", PORE[0], check=True)
    assert "pore-scale solve" in proc.stdout and "s of CPU per loading stage predicted" in proc.stdout
    js = json.loads(run_cli("estimate", SMOKE, "--set", PORE[0], "--json", check=True).stdout)
    assert 0 < js["pore_solve_s_per_stage"] < 60
    assert "pore_solve_s_per_stage" not in json.loads(run_cli("estimate", SMOKE, "--json", check=True).stdout)
    assert "pore-scale" not in run_cli("estimate", SMOKE, check=True).stdout
    assert predicted_pore_seconds(load_scene(SMOKE).scene) is None


def test_the_estimate_solves_the_whole_gap_where_the_scene_reads_it():
    """`[response] flow_basis = "pack"` (the lab conductivity protocol's) solves the whole cell, not the core
    box: the predicted seconds grow by the cell's volume over the core's (periodic sides: the height only)."""
    from demdeck.lab.protocols import conductivity_scene

    scene = conductivity_scene("ceramic_bauxite", "30/50", [2000, 4000], lateral_grains=8).scene
    assert scene.response.flow_basis == "pack"
    pore = scene.response.model_copy(update={"permeability": "pore_scale"})
    gap = predicted_pore_seconds(scene.model_copy(update={"response": pore}))
    core = predicted_pore_seconds(scene.model_copy(update={"response": pore.model_copy(update={"flow_basis": "core"})}))
    # a pack of about 11 largest diameters, less 2 from each platen for the core box
    assert core > 0 and 1.4 < gap / core < 2.5


# ---------------------------------------------------------------- the core box's Sauter diameter
def _geometry() -> CellGeometry:
    """A 4 mm square cell loaded along z between platens at 0 and 4 mm, side planes at +-2 mm."""
    return CellGeometry(axis=2, servo="upper", fixed="lower", fixed_position_m=0.0, servo_start_m=0.004,
                        area_m2=0.004 ** 2, lateral_lo=(-0.002, -0.002, -math.inf),
                        lateral_hi=(0.002, 0.002, math.inf), side_planes=((0, -0.002), (0, 0.002), (1, -0.002),
                                                                          (1, 0.002)),
                        periodic=(), box_lo=(-0.002, -0.002, 0.0), box_hi=(0.002, 0.002, 0.004))


def test_sauter_diameter_is_over_the_core_box_grains_fines_included_clipped_at_its_faces():
    geo = _geometry()
    # the core box: 2 largest diameters (0.4 mm) = 0.8 mm from every wall: x, y in [-1.2, 1.2] mm, z in [0.8, 3.2]
    lo, hi = core_box(geo, 0.0, 0.004, 0.0004)
    assert lo == pytest.approx([-0.0012, -0.0012, 0.0008]) and hi == pytest.approx([0.0012, 0.0012, 0.0032])
    assert CORE_MARGIN_DIAMETERS == 2.0
    grains = [(0.0, 0.0, 0.002, 0.0002),         # a 0.4 mm grain inside the core
              (0.0004, 0.0, 0.002, 0.00005),     # a 0.1 mm fine inside the core
              (0.0012, 0.0008, 0.002, 0.0002),   # a 0.4 mm grain cut in half by the core's x face
              (-0.0018, 0.0, 0.002, 0.00005)]    # fines near the side wall, outside the core
    grains += [(-0.0018, -0.0015 + 0.0003 * k, 0.0004, 0.00005) for k in range(10)]
    parts = pd.DataFrame([(k + 1, *g) for k, g in enumerate(grains)], columns=["id", "x", "y", "z", "radius"])
    cons = pd.DataFrame({"id1": [1], "id2": [2], "fn": [1.0]})
    pack = stage_pack(parts, cons, geo, 0.004)
    # weights: each grain's volume inside the core (the cut grain counts half)
    d = np.array([0.0004, 0.0001, 0.0004])
    w = np.array([1.0, 1.0, 0.5]) * d ** 3
    assert pack["sauter_diameter_m"] == pytest.approx(w.sum() / (w / d).sum(), rel=1e-9)
    every = 2 * parts["radius"].to_numpy()
    assert pack["sauter_diameter_m"] > (every ** 3).sum() / (every ** 2).sum() * 1.1   # the outside fines left out
    core_vol = 0.0024 * 0.0024 * 0.0024
    assert pack["solid_fraction_core"] == pytest.approx(math.pi / 6 * (w.sum()) / core_vol, rel=1e-9)
    assert pack["core_box"] is not None and pack["flow_basis"] == "core"
    assert pack["core_size_diameters"] == pytest.approx(6.0)     # 2.4 mm on every axis
    # too small a pack for a core (the margins overlap): no core porosity; the Sauter diameter of every grain
    thin = stage_pack(parts, cons, geo, 0.0015)
    assert thin["core_box"] is None and thin["flow_basis"] == "pack"
    assert thin["sauter_diameter_m"] == pytest.approx((every ** 3).sum() / (every ** 2).sum(), rel=1e-12)
    assert math.isnan(thin["solid_fraction_core"]) and thin["core_size_diameters"] == pytest.approx(-0.25)
    # a core region under CORE_MIN_DIAMETERS across is no core box either: 3.5 diameters along z
    assert CORE_MIN_DIAMETERS == 4.0
    assert core_box(geo, 0.0, 0.0030, 0.0004) is None and core_box(geo, 0.0, 0.00321, 0.0004) is not None
    short = stage_pack(parts, cons, geo, 0.0030)
    assert short["flow_basis"] == "pack" and short["core_size_diameters"] == pytest.approx(3.5)


def test_the_whole_cell_is_solved_between_its_walls_a_core_box_between_cuts(monkeypatch):
    """pore_scale on the whole cell: its platens and side planes are no-slip walls (the closed faces across
    the flow, y and z here; the flow axis x is mirrored); on a core box, cut from inside the pack, every
    closed face is free slip. Eight grains of 1 mm in _geometry()'s 4 mm cell, at 4 voxels a diameter."""
    monkeypatch.setattr(response, "PORE_SCALE_RESOLUTION", 4.0)
    geo = _geometry()
    c = [-0.001, 0.001]
    parts = pd.DataFrame([(k + 1, x, y, z, 0.0005) for k, (x, y, z) in
                          enumerate((x, y, z) for x in c for y in c for z in (0.001, 0.003))],
                         columns=["id", "x", "y", "z", "radius"])
    box = ([-0.002, -0.002, 0.0], [0.002, 0.002, 0.004])
    walled = response.pore_scale(parts, box, geo, whole_cell=True)
    cut = response.pore_scale(parts, box, geo)
    xyz, d = parts[["x", "y", "z"]].to_numpy(), 2 * parts["radius"].to_numpy()
    for p, walls in ((walled, (False, True, True)), (cut, (False, False, False))):
        again = permeability(d, xyz, *box, axis="x", periodic=(False, False, False), resolution=4.0, walls=walls)
        assert p.converged and p.permeability_m2 == again.permeability_m2
    assert 0.0 < walled.permeability_m2 < 0.8 * cut.permeability_m2


# ---------------------------------------------------------------- a real run
@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    if shutil.which("liggghts") is None:
        pytest.skip("LIGGGHTS is not installed")
    out = tmp_path_factory.mktemp("pore") / "run"
    run_cli("run", SMOKE, "--set", PORE[0], "--out", out, "--quiet", check=True)
    return out


@requires_liggghts
def test_a_real_run_with_pore_scale_fills_the_columns(smoke_run):
    resp = pd.read_csv(smoke_run / RESPONSE_CSV)
    # the smoke cell (5 grains across inside side walls) has no core box: the solve is on the whole cell
    assert len(resp) == 1 and (resp["flow_basis"] == "pack").all() and resp["porosity_core"].isna().all()
    r = resp.iloc[0]
    kc = r["permeability_m2"]
    assert 0.5 * kc < r["permeability_pore_m2"] < 2.0 * kc, (r["permeability_pore_m2"], kc)
    assert r["conductivity_pore_md_ft"] == pytest.approx(
        physics.conductivity_md_ft(r["permeability_pore_m2"], r["pack_width_m"]), rel=1e-12)
    assert r["conductivity_pore_md_ft"] / r["conductivity_md_ft"] == pytest.approx(
        r["permeability_pore_m2"] / kc, rel=1e-9)            # the same pack width
    # beta from the image's porosity, which lies within a voxel's worth of the cell's porosity
    beta_cell = forchheimer_beta_1_per_m(r["permeability_pore_m2"], r["porosity"])
    assert r["beta_1_per_m"] == pytest.approx(beta_cell, rel=0.3)
    assert 0 < r["pore_solve_s"] < 600   # recorded; the whole smoke cell took 128 s on the shared 2-core machine
    assert PORE_SCALE_RESOLUTION == 10.0


@requires_liggghts
def test_the_default_leaves_the_pore_columns_blank_and_the_rest_unchanged(smoke_run, tmp_path):
    pore = pd.read_csv(smoke_run / RESPONSE_CSV)
    data = json.loads((smoke_run / SCENE).read_text())
    data["scene"]["response"].pop("permeability")
    (smoke_run / SCENE).write_text(json.dumps(data))
    try:
        default = response_table(smoke_run)
    finally:
        data["scene"]["response"]["permeability"] = "pore_scale"
        (smoke_run / SCENE).write_text(json.dumps(data))
    assert [c for c in PORE_COLUMNS if c not in default.columns] == []
    assert default[PORE_COLUMNS].isna().all().all()
    rest = [c for c in default.columns if c not in PORE_COLUMNS]
    pd.testing.assert_frame_equal(default[rest].reset_index(drop=True), pore[rest], check_dtype=False)


@requires_liggghts
def test_the_conductivity_figure_has_the_pore_scale_line_when_the_column_has_values(smoke_run, tmp_path):
    run, blank = tmp_path / "pore", tmp_path / "blank"
    shutil.copytree(smoke_run, run)
    assert pd.read_parquet(run / "response.parquet")["conductivity_pore_md_ft"].notna().all()
    shutil.copytree(smoke_run, blank)
    resp = pd.read_parquet(blank / "response.parquet")
    resp["conductivity_pore_md_ft"] = np.nan
    resp.to_parquet(blank / "response.parquet", index=False)
    for d in (run, blank):
        run_cli("report", d, "--no-paraview", check=True)
    with_pore = (run / "report" / "report.md").read_text()
    without = (blank / "report" / "report.md").read_text()
    assert "triangles: pore-scale" in with_pore and "triangles: pore-scale" not in without
    figure = "conductivity_md_ft_vs_stress.png"
    a = (run / "report" / "figures" / figure).read_bytes()
    b = (blank / "report" / "figures" / figure).read_bytes()
    assert a != b and len(a) > 10_000
