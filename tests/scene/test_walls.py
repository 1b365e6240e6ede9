"""A scene's walls as objects (scene/walls.py): the side each bounds, its inward normal, position, loaded area,
the servo platen, the wall it loads against, the platens' material, and a grain's overlap with a wall."""

from __future__ import annotations

import numpy as np
import pytest

from demdeck import runplan
from demdeck.scene.load import load_scene
from demdeck.scene.materials import PLATENS
from demdeck.scene.meshes import plate_extent, wall_meshes
from demdeck.scene.walls import Wall, scene_walls

from conftest import ROOT, STUDIES


def test_platens_know_their_side_normal_position_area_and_the_servo():
    loaded = load_scene(STUDIES / "smoke.toml")
    meshes = wall_meshes(loaded)
    walls = scene_walls(loaded.scene, meshes)
    lower, upper = walls.platens
    assert (lower.name, lower.side, lower.inward_normal) == ("lower", "lower", (0.0, 0.0, 1.0))
    assert (upper.name, upper.side, upper.inward_normal) == ("upper", "upper", (0.0, 0.0, -1.0))
    assert walls.servo is upper and upper.servo and not lower.servo
    assert (upper.kind, lower.kind) == ("servo", "mesh")
    assert walls.loading_axis == 2 and upper.axis_name == "z"
    for wall, mesh in zip(walls.platens, meshes):   # the mesh's own normal, centre and projected area
        assert wall.inward_normal == mesh.inward_normal
        assert wall.position_m == mesh.centre[2] and wall.area_m2 == mesh.area_m2
    # from the scene alone: the specs' positions, no areas
    alone = scene_walls(loaded.scene)
    assert [p.position_m for p in alone.platens] == [0.0, 0.004]
    assert [p.area_m2 for p in alone.platens] == [None, None]
    assert walls.static == (lower, *walls.planes)    # what the crush loop holds still


def test_side_planes_bound_the_plates_and_the_insertion_box():
    scene = load_scene(STUDIES / "proppant_compression.toml").scene
    walls = scene_walls(scene)
    assert [(p.name, p.side, p.inward_normal) for p in walls.planes] == [
        ("x_lo", "lower", (1.0, 0.0, 0.0)), ("x_hi", "upper", (-1.0, 0.0, 0.0)),
        ("y_lo", "lower", (0.0, 1.0, 0.0)), ("y_hi", "upper", (0.0, -1.0, 0.0))]
    assert walls.bounds_along(0, -1.0, 1.0) == (-0.002, 0.002)
    assert walls.bounds_along(2, -1.0, 1.0) == (-1.0, 1.0)      # no plane across z
    assert plate_extent(scene, "z") == ((-0.002, 0.002), (-0.002, 0.002))
    lo, hi = runplan.insertion_box(scene)
    assert (lo[0], hi[0], lo[2], hi[2]) == (-0.002, 0.002, 0.0, 0.004111)


def test_the_servo_loads_against_the_nearest_wall_ahead_of_it():
    walls = scene_walls(load_scene(STUDIES / "smoke.toml").scene)
    assert walls.opposite(0.004, -1).name == "lower"
    assert walls.opposite(0.004, 1) is None                    # nothing above it: the domain's face
    assert walls.opposite(-0.0001, -1) is None


def test_a_wall_at_the_middle_of_the_domain_bounds_its_lower_side():
    loaded = load_scene(STUDIES / "smoke.toml", ["walls.meshes[0].position_m=0.002"])
    walls = scene_walls(loaded.scene, wall_meshes(loaded))
    lower = walls.platens[0]
    assert lower.side == "lower" and lower.inward_normal == (0.0, 0.0, 1.0)
    assert runplan.insertion_box(loaded.scene)[0][2] == 0.002   # the box lies on the side its normal faces


def test_the_platens_material_is_the_scenes_walls_material():
    assert scene_walls(load_scene(STUDIES / "smoke.toml").scene).material == PLATENS["steel"]
    sandstone = load_scene(STUDIES / "smoke.toml", ["walls.material=sandstone"]).scene
    assert scene_walls(sandstone).material == PLATENS["sandstone"]


def test_a_grains_overlap_with_a_wall_from_either_side():
    xyz = np.array([[0.0, 0.0, 0.9e-4], [0.0, 0.0, -0.5e-4], [0.0, 0.0, 3e-4]])
    r = np.full(3, 1e-4)
    wall = Wall(2, 0.0)
    assert wall.overlap(xyz, r) == pytest.approx([0.1e-4, 0.5e-4, -2e-4])
    assert wall.towards(xyz).tolist() == [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]


def test_a_user_stl_platen_without_its_mesh_has_no_side(tmp_path):
    text = (STUDIES / "smoke.toml").read_text().replace(
        'name = "lower"\naxis = "z"\nposition_m = 0.0',
        f'name = "lower"\naxis = "z"\nfile = "{ROOT / "meshes" / "square_plate_2mm.stl"}"\nfile_units = "mm"')
    (tmp_path / "s.toml").write_text(text)
    loaded = load_scene(tmp_path / "s.toml")
    lower = scene_walls(loaded.scene).platens[0]
    assert (lower.position_m, lower.side, lower.generated) == (None, None, False)
    with pytest.raises(ValueError, match="walls.meshes 'lower' has no position in the scene"):
        lower.inward_normal
    placed = scene_walls(loaded.scene, wall_meshes(loaded)).platens[0]
    assert (placed.position_m, placed.side, placed.inward_normal) == (0.0, "lower", (0.0, 0.0, 1.0))


def test_the_walls_are_the_scenes_walls_section_now_not_a_copy_kept_from_before():
    """A Scene is frozen but holds lists (walls.meshes, stages): a platen replaced in place must move its wall
    (scene_walls once kept the last scene's walls by the scene's identity and answered the old position)."""
    scene = load_scene(STUDIES / "smoke.toml").scene
    assert [p.position_m for p in scene_walls(scene).platens] == [0.0, 0.004]
    upper = scene.walls.meshes[1]
    scene.walls.meshes[1] = upper.model_copy(update={"position_m": 0.003})
    assert [p.position_m for p in scene_walls(scene).platens] == [0.0, 0.003]
    assert scene_walls(scene).servo.position_m == 0.003
