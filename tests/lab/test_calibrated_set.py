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
    for base in c.get("base_calibration", ()):                # a fit on top of shipped sets: of its class
        assert base in materials.calibration_names() and materials.calibration(base)["proppant"] == c["proppant"]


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


CRUSH = "carbo_lightweight_crush"


def test_a_scene_combines_sets_that_fit_different_values():
    """A conductivity fit's contact (E, friction) and a crush fit's strength (sigma0, m, k, crushing) in one
    scene: each set's values where the scene sets none, the list read back as written, and a scene id of
    its own."""
    both = scene_from_dict(_scene_data(calibration=[NAME, CRUSH]))
    for name in (NAME, CRUSH):
        for path, value in materials.calibrated_values(name)[1].items():
            table, field = path.split(".")
            assert getattr(getattr(both, table), field) == value
    assert both.breakage.enabled and both.material.calibration == (NAME, CRUSH)
    assert scene_from_dict(both.model_dump(mode="json")) == both
    assert both.scene_id() != scene_from_dict(_scene_data(calibration=NAME)).scene_id()


@pytest.mark.parametrize("given,message", [
    ([NAME, NAME], "a list of 1 to 3 different ones"),
    ([], "a list of 1 to 3 different ones"),
    ([NAME, 3], "a list of 1 to 3 different ones"),
    ([NAME, "carbohsp_40_70"], "'carbohsp_40_70' was fitted on material.proppant 'ceramic_bauxite'"),
])
def test_a_wrong_list_of_sets_is_one_sentence(given, message):
    with pytest.raises(SceneError, match=message):
        scene_from_dict(_scene_data(calibration=given))


def test_two_sets_that_fit_the_same_value_are_refused(tmp_path, monkeypatch):
    """Which of two fitted values would win is no choice to make silently: the scene names one set, or sets
    the value itself."""
    import json

    c = materials.calibration(NAME)
    for name in (NAME, "refit"):
        (tmp_path / f"{name}.json").write_text(json.dumps(c if name == NAME else {
            **c, "best": {**c["best"], "params": {k: 1.1 * v for k, v in c["best"]["params"].items()}}}))
    monkeypatch.setattr(materials, "CALIBRATIONS_DIR", tmp_path)
    materials.calibration.cache_clear()
    try:
        with pytest.raises(SceneError, match=f"'{NAME}' and 'refit' both set material.[a-z_]+; name one of them"):
            scene_from_dict(_scene_data(calibration=[NAME, "refit"]))
        own = {"friction": 0.4, "youngs_modulus_pa": 3e10}
        assert {p.split(".")[1] for p in materials.calibrated_values(NAME)[1]} == set(own)
        scene_from_dict(_scene_data(calibration=[NAME, "refit"], **own))   # the scene's own values: no choice
    finally:
        materials.calibration.cache_clear()


def test_lab_run_takes_several_sets_and_says_which(tmp_path):
    """`lab scene|run --calibration A --calibration B`: the scene lists both, lab.json keeps them and that the
    grains crush (the crush fit's set crushes them), and the comparison's note names them."""
    from conftest import run_cli
    from demdeck.lab import compare

    args = ["--product", "CARBO lightweight ceramic 30/50 (lightweight)", "--lateral-grains", "3",
            "--calibration", NAME, "--calibration", CRUSH]
    proc = run_cli("lab", "scene", "conductivity", *args)
    assert proc.returncode == 0, proc.stderr
    assert tomllib.loads(proc.stdout)["material"]["calibration"] == [NAME, CRUSH]
    out = tmp_path / "lab"
    compare.write_lab_dir("conductivity", "CARBO lightweight ceramic 30/50 (lightweight)", out, replicates=1,
                          lateral_grains=3, engine="liggghts", calibration=(NAME, CRUSH))
    meta = compare.read_meta(out)
    assert meta["calibration"] == [NAME, CRUSH] and meta["crushing"] is True
    with pytest.raises(Exception, match="with calibration"):   # the folder of these sets is theirs
        compare.write_lab_dir("conductivity", "CARBO lightweight ceramic 30/50 (lightweight)", out, replicates=1,
                              lateral_grains=3, engine="liggghts", calibration=NAME)
    note = compare.Comparison(compare.pd.DataFrame(), 1.0, 1.0, "conductivity", calibration=(NAME, CRUSH),
                              crushing=True).meaning
    assert f"calibrated sets {NAME}, {CRUSH}" in note and "The grains crush at every stress." in note
    assert "sourced one" in compare.Comparison(compare.pd.DataFrame(), 1.0, 1.0, "crush").meaning


def test_a_set_used_on_a_cell_of_another_width_is_said_so():
    """A fitted value is an effective one of the cell it was fitted in: `lab scene|run` warn where the run's
    width is another (one sentence per set, naming both widths), and say nothing at the fit's own."""
    from conftest import run_cli
    from demdeck.lab.compare import calibration_size_warnings

    fitted = materials.calibration(NAME)["lateral_grains"]
    other = fitted + 1
    (w,) = calibration_size_warnings(NAME, other)
    assert f"{NAME} was fitted on a cell {fitted} Sauter diameters across and this run's is {other}" in w
    assert calibration_size_warnings(NAME, fitted) == [] and calibration_size_warnings(None, other) == []
    proc = run_cli("lab", "scene", "conductivity", "--product", "CARBO lightweight ceramic 30/50 (lightweight)",
                   "--lateral-grains", str(other), "--calibration", NAME)
    assert proc.returncode == 0 and proc.stderr.count("demdeck: warning: the calibrated set") == 1, proc.stderr
    # a set's base is warned about too: the fatigue set was fitted at 4 across on the crush set's 3
    base_width = materials.calibration(CRUSH)["lateral_grains"]
    assert base_width != materials.calibration(FATIGUE)["lateral_grains"]
    (w,) = calibration_size_warnings(FATIGUE, materials.calibration(FATIGUE)["lateral_grains"])
    assert w.startswith(f"the calibrated set {CRUSH} (which {FATIGUE} was fitted on and brings) was fitted on a "
                        f"cell {base_width} Sauter diameters across")
    assert len(calibration_size_warnings((FATIGUE, NAME), 9)) == 3              # each set once
    assert calibration_size_warnings(FATIGUE, base_width)[0].startswith(f"the calibrated set {FATIGUE} was")


FATIGUE = "carbo_lightweight_fatigue"


def test_the_static_fatigue_set_brings_its_crush_strength_and_the_50_hour_hold():
    """carbo_lightweight_fatigue fitted a stress corrosion index (and E) on the crush fit's strength: naming it
    alone gives that strength, crushing on, and the protocol's 50-hour hold, so sigma0 is the crush fit's
    weakened by (50 h / 2 min)^(-1/n)."""
    from demdeck.breakage import weibull

    assert materials.calibration(FATIGUE)["base_calibration"] == [CRUSH]
    scene = scene_from_dict(tomllib.loads(protocol_text(
        "conductivity", product("CARBO lightweight ceramic 30/50 (lightweight)"), 4, calibration=FATIGUE)))
    fit = materials.calibration(FATIGUE)["best"]["params"]
    crush = materials.calibration(CRUSH)["best"]["params"]
    assert scene.breakage.enabled and scene.breakage.hold_s == 50 * 3600
    assert scene.breakage.stress_corrosion_index == fit["stress_corrosion_index"]
    assert scene.material.youngs_modulus_pa == fit["youngs_modulus_pa"]
    assert scene.breakage.characteristic_strength_pa == crush["characteristic_strength_pa"]
    st = weibull.strength(scene)
    assert st.characteristic_strength_pa == pytest.approx(
        crush["characteristic_strength_pa"] * 1500 ** (-1 / fit["stress_corrosion_index"]), rel=1e-12)
    # the strength is the crush fit's, named as such and no longer the class's estimate
    assert st.calibrated_by == (CRUSH,) and not st.estimate and materials.STRENGTHS["ceramic_lightweight"].estimate
    assert st.source.startswith(f"calibrated set {CRUSH} (characteristic_strength_pa, size_exponent, "
                                "weibull_modulus); the rest: ")
    # the crush set alone crushes in the conductivity scene too, under the protocol's crush rounds and hold
    crushing = scene_from_dict(tomllib.loads(protocol_text(
        "conductivity", product("CARBO lightweight ceramic 30/50 (lightweight)"), 4, calibration=CRUSH)))
    assert crushing.breakage.enabled and crushing.breakage.hold_s == 50 * 3600 and crushing.breakage.max_rounds == 40
    assert weibull.fatigue_factor(crushing) == 1.0               # no index: no fatigue
    from demdeck.lab import compare

    note = compare.Comparison(compare.pd.DataFrame(), 1.0, 1.0, "conductivity", calibration=(FATIGUE,)).meaning
    assert f"{FATIGUE} was fitted on {CRUSH}, whose values it brings." in note


def test_the_two_grade_set_refits_the_crush_sets_exponent_and_the_fatigue_sets_index_and_keeps_the_rest():
    """carbo_lightweight_grades was fitted on 20/40 and 40/70 at once on top of the fatigue set (`lab calibrate
    --refit-base`): its k and n replace the crush set's and the fatigue set's, whose other values (sigma0, m,
    E) come along, and the strength names the sets that fitted each of its values."""
    from demdeck.breakage import weibull

    grades = "carbo_lightweight_grades"
    c = materials.calibration(grades)
    assert c["base_calibration"] == [FATIGUE] and c["refitted_base"] == {"size_exponent": CRUSH,
                                                                         "stress_corrosion_index": FATIGUE}
    assert calibrate.fit_products(c) == ["CARBO lightweight ceramic 20/40 (lightweight)",
                                         "CARBO lightweight ceramic 40/70 (lightweight)"]
    fit, crush = c["best"]["params"], materials.calibration(CRUSH)["best"]["params"]
    scene = scene_from_dict(tomllib.loads(protocol_text(
        "conductivity", product("CARBO lightweight ceramic 30/50 (lightweight)"), 4, calibration=grades)))
    assert scene.breakage.size_exponent == fit["size_exponent"] != crush["size_exponent"]
    assert scene.breakage.stress_corrosion_index == fit["stress_corrosion_index"]
    assert scene.breakage.characteristic_strength_pa == crush["characteristic_strength_pa"]
    assert scene.material.youngs_modulus_pa == materials.calibration(FATIGUE)["best"]["params"]["youngs_modulus_pa"]
    st = weibull.strength(scene)
    assert set(st.calibrated_by) == {grades, CRUSH} and st.size_exponent == fit["size_exponent"]
    assert materials.fitted_by(grades, "breakage.size_exponent") == grades
    assert materials.fitted_by(grades, "material.youngs_modulus_pa") == FATIGUE
