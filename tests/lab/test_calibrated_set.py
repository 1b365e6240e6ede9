"""A calibrated material set (`material.calibration`): the shipped calibration.json of a `demdeck lab calibrate`
run, its provenance (calibration rows only, objective, date, version), and a scene that selects it."""

from __future__ import annotations

import tomllib

import pytest

from demdeck.errors import SceneError
from demdeck.lab import calibrate, data
from demdeck.lab.compare import product, protocol_text
from demdeck.scene import materials
from demdeck.scene.load import scene_from_dict

NAME = "carbo_lightweight_40_70"


@pytest.mark.parametrize("name", materials.calibration_names())
def test_every_shipped_calibration_records_where_it_came_from(name):
    assert NAME in materials.calibration_names()
    c = materials.calibration(name)
    for fitted in calibrate.fit_products(c):                  # one product, or several grades (a crush fit)
        info = product(fitted)
        assert info["role"] == "calibration" and c["proppant"] == info["material"]
    assert materials.calibrated_values(name)[0] == c["proppant"]
    used = calibrate.fit_rows(calibrate.fit_products(c), c["test"])
    assert [(r["product"], r["closure_stress_psi"], r["value"], r["role"]) for r in c["rows_used"]] == \
        [(r.product, r.closure_stress_psi, r.value, r.role) for r in used.itertuples(index=False)]
    validation = set(data.products().query("role == 'validation'")["product"])
    assert not validation & {r["product"] for r in c["rows_used"]}
    assert c["objective"] == "mean((ln(demdeck/lab))^2)" and c["demdeck_version"] and c["date"].endswith("Z")
    evals = [e for g in c["history"] for e in g["evaluations"]]
    assert c["best"] in evals and c["best"]["objective"] == min(e["objective"] for e in evals)
    assert set(c["best"]["params"]) == set(c["parameters"]) and len(c["parameters"]) <= calibrate.MAX_PARAMETERS


def _scene_data(**material) -> dict:
    d = tomllib.loads(protocol_text("conductivity", product("CARBO lightweight ceramic 30/50 (lightweight)"), 3))
    d["material"].update(material)
    return d


def test_a_scene_takes_the_calibrated_values_where_it_sets_none():
    proppant, values = materials.calibrated_values(NAME)
    assert proppant == "ceramic_lightweight" and values
    plain = scene_from_dict(_scene_data())
    cal = scene_from_dict(_scene_data(calibration=NAME))
    for path, value in values.items():
        table, field = path.split(".")
        assert getattr(getattr(cal, table), field) == value
    assert cal.material.calibration == NAME and cal.scene_id() != plain.scene_id()
    own = scene_from_dict(_scene_data(calibration=NAME, friction=0.42))            # the scene's own value wins
    assert own.material.friction == 0.42
    assert scene_from_dict(cal.model_dump(mode="json")) == cal                    # reads back as written


@pytest.mark.parametrize("material,message", [
    ({"calibration": "no_such_fit"}, "material.calibration must be one of .*carbo_lightweight_40_70"),
    ({"calibration": 3}, "material.calibration must be the name of a shipped calibration"),
    ({"calibration": NAME, "proppant": "ceramic_bauxite"},
     "was fitted on material.proppant 'ceramic_lightweight'; the scene's is 'ceramic_bauxite'"),
])
def test_a_wrong_calibration_is_one_sentence(material, message):
    with pytest.raises(SceneError, match=message):
        scene_from_dict(_scene_data(**material))


def test_a_fit_stopped_part_way_is_no_calibrated_set(tmp_path, monkeypatch):
    """calibrate writes calibration.json after every generation, `complete` false until its budget is spent:
    copied into the shipped sets, such a file is refused in one sentence."""
    import json

    c = materials.calibration(NAME)
    (tmp_path / "stopped.json").write_text(json.dumps({**c, "complete": False}))
    (tmp_path / "finished.json").write_text(json.dumps({**c, "complete": True}))
    monkeypatch.setattr(materials, "CALIBRATIONS_DIR", tmp_path)
    materials.calibration.cache_clear()
    try:
        assert materials.calibration("finished")["complete"] is True
        with pytest.raises(SceneError, match="material.calibration 'stopped' is a fit stopped before its budget"):
            scene_from_dict(_scene_data(calibration="stopped"))
    finally:
        materials.calibration.cache_clear()


def test_lab_scene_selects_the_calibrated_set_and_its_time_step(tmp_path):
    from conftest import run_cli
    from demdeck.scene.load import load_scene

    proc = run_cli("lab", "scene", "conductivity", "--product", "CARBO lightweight ceramic 30/50 (lightweight)",
                   "--lateral-grains", "3", "--calibration", NAME)
    assert proc.returncode == 0, proc.stderr
    (tmp_path / "s.toml").write_text(proc.stdout)
    scene = load_scene(tmp_path / "s.toml").scene
    assert scene.material.calibration == NAME
    assert scene.material.youngs_modulus_pa == materials.calibrated_values(NAME)[1]["material.youngs_modulus_pa"]
    from demdeck.lab.protocols import step_fraction
    assert scene.timestep.rayleigh_fraction == step_fraction(scene)          # the calibrated grain's step
    for test in ("conductivity", "crush"):
        proc = run_cli("lab", "scene", test, "--product", "CARBO lightweight ceramic 30/50 (lightweight)",
                       "--calibration", "nope")
        assert proc.returncode != 0 and "calibration must be one of" in proc.stderr and "Traceback" not in proc.stderr
    # the crush study takes a set too (a crush fit's strength): in its base scene, with the set's values
    study = tomllib.loads(protocol_text("crush", product("CARBO lightweight ceramic 30/50 (lightweight)"), 3,
                                        [7500, 10000], calibration=NAME))
    assert study["scene"]["material"]["calibration"] == NAME
    crush = scene_from_dict(study["scene"])
    for path, value in materials.calibrated_values(NAME)[1].items():
        table, field = path.split(".")
        assert getattr(getattr(crush, table), field) == value
