"""The lab protocols as scenes (lab/protocols.py): ISO 13503-5 conductivity and ISO 13503-2 crush, loaded
through the normal loader, rendered on both engines, and one tiny real LIGGGHTS run that measures the pack's
areal concentration."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from demdeck import runplan
from demdeck.engines.prepare import prepare
from demdeck.errors import SceneError
from demdeck.lab import protocols as P
from demdeck.engines.insertion import size_counts
from demdeck.scene.load import load_scene
from demdeck.scene.sieves import grade_classes
from demdeck.sweep.studyfile import load_study
from conftest import requires_liggghts, run_cli

TARGET = 9.765   # 2 lb/ft^2 in kg/m^2


def _write(tmp_path, protocol, name="scene.toml"):
    path = tmp_path / name
    path.write_text(protocol.toml)
    return path


@pytest.mark.parametrize("family,grade,lateral", [("silica_sand", "40/70", 3), ("ceramic", "40/70", 8),
                                                   ("resin_coated", "20/40", 4), ("ceramic", "30/50", 6)])
def test_conductivity_scene_holds_2_lb_ft2_on_the_platen_area(family, grade, lateral):
    p = P.conductivity_scene(family, grade, [2000, 4000, 6000, 8000, 10000], lateral_grains=lateral)
    assert P.CONDUCTIVITY_CONCENTRATION_KG_M2 == pytest.approx(TARGET, abs=1e-3)
    assert P.areal_concentration_kg_m2(p.scene) == pytest.approx(TARGET, rel=0.05)
    assert P.areal_concentration_kg_m2(p.scene) == pytest.approx(TARGET, rel=0.01)   # in fact within 1 %
    s = p.scene
    assert s.domain.periodic == ["x", "y"] and not s.walls.planes
    assert s.particles.grade == grade and s.particles.diameters_m == grade_classes(grade)[0]
    assert s.material.proppant == family
    assert s.domain.size_m[0] == pytest.approx(lateral * s.particles.sauter_diameter_m, rel=1e-3)
    assert [st.closure_stress_psi for st in s.stages if st.closure_stress_psi] == [2000, 4000, 6000, 8000, 10000]
    # the lab's flow passes every layer between the faces: Kozeny-Carman and the width of the whole gap
    assert s.response.flow_basis == "pack"


def test_conductivity_with_crushing_is_the_same_scene_with_its_grains_crushing():
    plain = P.conductivity_scene("ceramic_lightweight", "40/70", [2000, 4000], lateral_grains=3)
    crushing = P.conductivity_scene("ceramic_lightweight", "40/70", [2000, 4000], lateral_grains=3, crushing=True)
    assert not plain.scene.breakage.enabled and crushing.scene.breakage.enabled
    assert crushing.scene.breakage.fragment_model == "apollonian" and crushing.scene.breakage.fines == "kept"
    assert crushing.scene.model_copy(update={"breakage": plain.scene.breakage}) == plain.scene
    with pytest.raises(SceneError, match="crushing must be true or false"):
        P.conductivity_scene("ceramic_lightweight", "40/70", [2000], crushing="yes")


def test_the_toml_loads_through_the_loader_and_the_platen_spans_the_periodic_box(tmp_path):
    p = P.conductivity_scene("ceramic", "40/70", [2000, 4000], lateral_grains=3, seed=7)
    loaded = load_scene(_write(tmp_path, p))
    assert loaded.scene == p.scene and loaded.scene.insertion.seed == 7
    prepared = prepare(loaded, "liggghts")
    area = prepared.deck.manifest.wall("upper").area_m2
    lx, ly, _ = p.scene.domain.size_m
    assert area == pytest.approx(lx * ly, rel=1e-9)
    # the insertion's count is what the deck asks for, so the mass over the area is the scene's
    assert runplan.particle_count(p.scene) == sum(n for _, n in size_counts(p.scene))


@pytest.mark.parametrize("engine", ["liggghts", "lammps"])
@pytest.mark.parametrize("protocol", [
    lambda: P.conductivity_scene("silica_sand", "40/70", [2000, 4000], lateral_grains=3),
    lambda: P.crush_scene("ceramic", "20/40", 8000, lateral_grains=3)], ids=["conductivity", "crush"])
def test_protocol_scenes_render_on_both_engines(tmp_path, engine, protocol):
    p = protocol()
    proc = run_cli("render", _write(tmp_path, p), "--engine", engine, "--out", tmp_path / engine)
    assert proc.returncode == 0, proc.stderr
    assert "boundary p p m" in (tmp_path / engine / "in.deck").read_text()
    scene = json.loads((tmp_path / engine / "scene.json").read_text())["scene"]
    assert scene["particles"]["grade"] == p.scene.particles.grade
    assert scene.get("breakage", {}).get("enabled", False) == p.scene.breakage.enabled
    # ISO 13503-5's Ohio sandstone faces for conductivity, ISO 13503-2's steel cell for crush, in the deck
    platen = "sandstone" if p.scene.breakage.enabled is False else "steel"
    assert p.scene.walls.material == platen
    e = runplan.wall_material(p.scene).youngs_modulus_pa
    deck = (tmp_path / engine / "in.deck").read_text()
    assert (f"youngsModulus peratomtype {runplan.particle_material(p.scene).youngs_modulus_pa:.12g} {e:.12g}" in deck
            if engine == "liggghts" else f"walls platen_{platen} E {e:.12g} Pa" in deck)


def test_crush_study_is_one_fresh_pack_per_1000_psi_step_at_4_lb_ft2(tmp_path):
    p = P.crush_study("silica_sand", "20/40", top_psi=6000, lateral_grains=3)
    study = load_study(_write(tmp_path, p, "crush.toml"))
    assert P.CRUSH_CONCENTRATION_KG_M2 == pytest.approx(19.53, abs=0.01)
    assert study.axes == {"stages[crush].closure_stress_psi": [1000, 2000, 3000, 4000, 5000, 6000]}
    stresses = []
    for case in study.cases:
        loads = [s for s in case.scene["stages"] if s.get("closure_stress_psi")]
        assert len(loads) == 1                       # a fresh sample per stress, as the standard loads one
        stresses.append(loads[0]["closure_stress_psi"])
        assert case.scene["breakage"]["enabled"] and case.scene["domain"]["periodic"] == ["x", "y"]
        assert "flow_basis" not in case.scene.get("response", {})   # fines, not flow: the default core box
    assert stresses == [1000, 2000, 3000, 4000, 5000, 6000]
    assert P.areal_concentration_kg_m2(p.scene) == pytest.approx(P.CRUSH_CONCENTRATION_KG_M2, rel=0.05)
    one = P.crush_scene("ceramic", "40/70", 8000, lateral_grains=3)
    assert [s.closure_stress_psi for s in one.scene.stages if s.closure_stress_psi] == [8000]
    assert one.scene.breakage.enabled and P.crush_stresses_psi(4500, 2000) == [2000, 3000, 4000]


@pytest.mark.parametrize("call,needle", [
    (lambda: P.conductivity_scene("sand", "40/70", [2000]), "proppant must be one of silica_sand, resin_coated, ceramic_lightweight"),
    (lambda: P.conductivity_scene("ceramic", "40/75", [2000]), "particles.grade must be one of the ISO 13503-2"),
    (lambda: P.conductivity_scene("ceramic", "40/70", [4000, 2000]), "stresses_psi must list 1 to 63 rising"),
    (lambda: P.conductivity_scene("ceramic", "40/70", [2000], lateral_grains=1), "lateral_grains must be an integer"),
    (lambda: P.crush_study("ceramic", "40/70", top_psi=500), "0 < start_psi <= top_psi"),
])
def test_bad_protocol_arguments_are_one_sentence(call, needle):
    with pytest.raises(SceneError, match=needle.replace("(", r"\(")):
        call()


@requires_liggghts
@pytest.mark.engine
def test_a_real_conductivity_run_measures_2_lb_ft2(tmp_path):
    """A 40/70 silica sand pack three Sauter diameters across (about 240 grains, real moduli) at 2000 and 4000
    psi on LIGGGHTS: response.csv's own pack_areal_concentration_kg_m2 within 5 % of 9.765 kg/m^2."""
    path = _write(tmp_path, P.conductivity_scene("silica_sand", "40/70", [2000, 4000], lateral_grains=3))
    proc = run_cli("run", path, "--out", tmp_path / "run")
    assert proc.returncode == 0, proc.stderr[-2000:]
    resp = pd.read_csv(tmp_path / "run" / "response.csv")
    assert list(resp["stage"]) == ["load_2000psi", "load_4000psi"]
    assert resp["pack_areal_concentration_kg_m2"].between(TARGET * 0.95, TARGET * 1.05).all(), resp.to_string()
    assert "boundary p p m" in (tmp_path / "run" / "in.deck").read_text()
    # the grains the run dumped are the grade's classes
    assert resp["sauter_diameter_m"].iloc[0] == pytest.approx(load_scene(path).scene.particles.sauter_diameter_m,
                                                              rel=0.05)


def test_a_protocol_validates_each_distinct_scene_once(monkeypatch):
    """A scene whose step stays at RAYLEIGH_FRACTION is validated once (the probe that finds the step is the
    scene); one whose loaded pack asks for a shorter step twice (the probe, then the scene at its step); the
    text and scene are those of validating the text itself."""
    from demdeck.scene import load

    texts, real = [], load.scene_from_dict
    monkeypatch.setattr(load, "scene_from_dict", lambda data: texts.append(json.dumps(data, sort_keys=True)) or real(data))
    for build, calls in ((lambda: P.conductivity_scene("ceramic_lightweight", "30/50", [2000, 8000], lateral_grains=3), 1),
                         (lambda: P.crush_scene("ceramic", "40/70", 8000, lateral_grains=3), None),
                         (lambda: P.conductivity_scene("silica_sand", "40/70", [2000, 10000], lateral_grains=3), 2)):
        texts.clear()
        p = build()
        assert len(texts) == len(set(texts))                                   # no scene validated twice
        assert calls is None or len(texts) == calls
        assert p.scene == P._validated(p.toml)
    assert P.step_fraction(P.conductivity_scene("silica_sand", "40/70", [2000, 10000], lateral_grains=3).scene) < P.RAYLEIGH_FRACTION
