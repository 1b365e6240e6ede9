"""Generated plates (the same bytes trimesh writes), shipped meshes, and checks of user STL files."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import trimesh

from demdeck.engines.prepare import prepare
from demdeck.errors import SceneError
from demdeck.scene.meshes import wall_meshes
from demdeck.scene.load import load_scene

from conftest import ROOT, STUDIES

MESHES = ROOT / "meshes"


def test_generated_plates_fit_between_the_side_walls():
    walls = {m.name: m for m in wall_meshes(load_scene(STUDIES / "smoke.toml"))}
    assert walls["lower"].area_m2 == pytest.approx(4e-6)
    assert walls["lower"].inward_normal == (0.0, 0.0, 1.0)
    assert walls["upper"].inward_normal == (0.0, 0.0, -1.0)
    assert walls["upper"].centre == pytest.approx((0.0, 0.0, 0.004))
    import io

    mesh = trimesh.load(io.BytesIO(walls["upper"].stl), file_type="stl", process=False)
    assert np.allclose(mesh.face_normals, [0, 0, -1])
    assert np.allclose(mesh.bounds, [[-0.001, -0.001, 0.004], [0.001, 0.001, 0.004]])


@pytest.mark.parametrize("study, overrides", [
    ("smoke.toml", []), ("proppant_compression.toml", []),
    ("smoke.toml", ['walls.meshes=[{name="lower", axis="z", position_m=0.0001, cells_per_side=7}, '
                    '{name="upper", axis="z", position_m=0.0019}]'])])
def test_generated_plates_are_what_trimesh_writes(study, overrides):
    """meshes.Triangles repeats trimesh's arithmetic (normals, areas) and export_stl_ascii byte for byte, so
    that render need not import trimesh; every facet's normal points into the pack."""
    from demdeck.scene.meshes import plate

    loaded = load_scene(STUDIES / study, overrides)
    for spec, wall in zip(loaded.scene.walls.meshes, wall_meshes(loaded)):
        ours = plate(loaded.scene, spec)
        tm = trimesh.Trimesh(ours.vertices, ours.faces, process=False)
        assert trimesh.exchange.stl.export_stl_ascii(tm).encode() == wall.stl
        assert wall.area_m2 == pytest.approx(float(np.abs(tm.face_normals[:, "xyz".index(spec.axis)]) @ tm.area_faces),
                                             rel=1e-15)
        assert np.allclose(tm.face_normals @ np.array(wall.inward_normal), 1.0, rtol=0, atol=1e-12)


def test_shipped_meshes_match_their_manifest():
    manifest = json.loads((MESHES / "manifest.json").read_text())
    assert manifest
    for entry in manifest:
        data = (MESHES / entry["file"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == entry["sha256"], entry["file"]
        mesh = trimesh.load(MESHES / entry["file"], file_type="stl", process=False)
        assert np.allclose(mesh.bounds, entry["bounds"])
        assert len(mesh.faces) == entry["triangles"]


def _scene_with_user_lower(tmp_path, units="mm", name="square_plate_2mm.stl"):
    text = (STUDIES / "smoke.toml").read_text().replace(
        'name = "lower"\naxis = "z"\nposition_m = 0.0',
        f'name = "lower"\naxis = "z"\nfile = "{MESHES / name}"\nfile_units = "{units}"')
    path = tmp_path / "user_mesh.toml"
    path.write_text(text)
    return path


def test_user_stl_in_millimetres_is_converted(tmp_path):
    loaded = load_scene(_scene_with_user_lower(tmp_path))
    lower = {m.name: m for m in wall_meshes(loaded)}["lower"]
    assert lower.area_m2 == pytest.approx(4e-6)
    prepared = prepare(loaded, "liggghts")
    assert "meshes/lower.stl" in prepared.deck.files
    assert str(MESHES) not in prepared.deck.files["in.deck"]  # the deck names only the run-local copy


def test_user_stl_in_wrong_units_is_refused_with_a_hint(tmp_path):
    with pytest.raises(SceneError, match="strictly inside the domain.*check file_units"):
        wall_meshes(load_scene(_scene_with_user_lower(tmp_path, units="m")))


def test_degenerate_and_garbage_stl_refused(tmp_path):
    bad = tmp_path / "bad.stl"
    bad.write_text("solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0 0 0\nvertex 0 0 0\n"
                   "endloop\nendfacet\nendsolid x\n")
    text = _scene_with_user_lower(tmp_path).read_text().replace(str(MESHES / "square_plate_2mm.stl"), str(bad))
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(SceneError, match="lower"):
        wall_meshes(load_scene(tmp_path / "s.toml"))
    bad.write_bytes(b"\x00\x01garbage")
    with pytest.raises(SceneError, match="lower"):
        wall_meshes(load_scene(tmp_path / "s.toml"))
