"""One contract, both backends: every shipped scene (and each feature switched on) either renders on a
backend or is refused with UnsupportedFeature naming exactly the capabilities it lacks; nothing else."""

from __future__ import annotations

import importlib

import pytest

from demdeck.engines import ENGINES
from demdeck.engines.prepare import prepare
from demdeck.errors import UnsupportedFeature
from demdeck.scene.meshes import wall_meshes
from demdeck.scene.load import load_scene

from conftest import STUDIES

SCENES = sorted(p for p in STUDIES.glob("*.toml") if "sweep" not in p.read_text())
VARIANTS = {
    "as shipped": [],
    "hooke": ['contact.model="hooke"'],
    "no_history": ['contact.tangential="no_history"'],
    "rolling friction": ["contact.rolling_friction=0.1"],
    "cohesion": ["contact.cohesion_energy_density_j_m3=1e5"],
    "particle dumps": ["outputs.particles_vtk_every_steps=1000"],
}


def _cases():
    for path in SCENES:
        for label, overrides in VARIANTS.items():
            for engine in ENGINES:
                yield pytest.param(path, overrides, engine, id=f"{path.stem}-{label}-{engine}")


@pytest.mark.parametrize("path, overrides, engine", list(_cases()))
def test_renders_or_refuses_by_declared_capabilities(path, overrides, engine):
    backend = importlib.import_module(f"demdeck.engines.{engine}.backend")
    loaded = load_scene(path, overrides)
    required = backend.required_capabilities(loaded.scene, wall_meshes(loaded))
    missing = required - backend.CAPABILITIES
    if missing:
        with pytest.raises(UnsupportedFeature) as exc:
            prepare(loaded, engine)
        for cap in missing:
            assert cap in str(exc.value)
    else:
        prepared = prepare(loaded, engine)
        deck = prepared.deck
        assert deck.engine == engine and deck.main in deck.files
        assert deck.files[deck.main].lstrip().startswith("# demdeck")
        man = deck.manifest.as_json()
        assert {"engine", "dt_s", "output_every", "total_steps", "walls", "averages", "stages"} <= set(man)
        assert man["total_steps"] == (man.get("growth_end_step") or 0) + sum(s["last_step"] - s["first_step"]
                                                                             for s in man["stages"])


@pytest.mark.parametrize("engine", ENGINES)
def test_every_backend_declares_its_contract(engine):
    backend = importlib.import_module(f"demdeck.engines.{engine}.backend")
    for name in ("CAPABILITIES", "check", "compile", "ensure_supported", "required_capabilities"):
        assert hasattr(backend, name), f"{engine} backend lacks {name}"
    assert {"hertz", "planes", "mesh_walls", "servo"} <= backend.CAPABILITIES


def test_the_same_scene_gives_the_same_table_schema_on_both_engines():
    manifests = {e: prepare(load_scene(STUDIES / "smoke.toml"), e).deck.manifest.as_json() for e in ENGINES}
    assert manifests["liggghts"]["averages"] == manifests["lammps"]["averages"]
    assert [w["name"] for w in manifests["liggghts"]["walls"]] == [w["name"] for w in manifests["lammps"]["walls"]]


@pytest.mark.parametrize("engine", ENGINES)
def test_a_non_planar_user_mesh_follows_the_contract(engine, tmp_path):
    import trimesh

    cone = trimesh.creation.cone(radius=0.0008, height=0.001, sections=16)
    cone.apply_translation([0, 0, 0.0015])
    cone.export(tmp_path / "funnel.stl")
    text = (STUDIES / "smoke.toml").read_text().replace(
        'name = "upper"\naxis = "z"\nposition_m = 0.004', 'name = "upper"\naxis = "z"\nfile = "funnel.stl"')
    (tmp_path / "funnel.toml").write_text(text)
    test_renders_or_refuses_by_declared_capabilities(tmp_path / "funnel.toml", [], engine)
    backend = importlib.import_module(f"demdeck.engines.{engine}.backend")
    loaded = load_scene(tmp_path / "funnel.toml")
    assert ("nonplanar_mesh" in backend.required_capabilities(loaded.scene, wall_meshes(loaded))) == \
        (engine == "lammps")
