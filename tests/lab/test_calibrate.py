"""`demdeck lab calibrate`: CMA-ES over at most three parameters on a calibration product's rows, every
evaluation a sweep case; a fit never reads a validation row."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

from conftest import requires_liggghts, run_cli
from demdeck.errors import DemError
from demdeck.lab import calibrate, data

CAL = "CARBO lightweight ceramic 40/70 (lightweight)"
LIGHT_20_40 = "CARBO lightweight ceramic 20/40 (lightweight)"
LIGHT_30_50 = "CARBO lightweight ceramic 30/50 (lightweight)"


def test_a_fit_reads_only_its_calibration_products_calibration_rows(monkeypatch):
    seen = []
    real = data.rows

    def spy(role=None, product=None, quantity=None):
        out = real(role=role, product=product, quantity=quantity)
        seen.append(out)
        return out

    monkeypatch.setattr(data, "rows", spy)
    rows = calibrate.calibration_rows(CAL, "conductivity")
    assert set(rows["role"]) == {"calibration"} and set(rows["product"]) == {CAL}
    assert set(rows["quantity"]) <= {"conductivity_md_ft", "permeability_darcy"}
    assert all(set(df["product"]) == {CAL} for df in seen)         # nothing but this product was loaded
    # CARBOHSP's sheet goes to 14,000 psi, the protocol's staircase to 10,000: the fit reads what it can score
    hsp = calibrate.calibration_rows("CARBOHSP 40/70 (bauxite)", "conductivity")
    assert hsp["closure_stress_psi"].max() == 10000 and len(hsp) == 10
    for validation in data.products().query("role == 'validation'")["product"]:
        with pytest.raises(DemError, match="never reads validation rows"):
            calibrate.calibration_rows(validation, "conductivity")


def test_parameters_and_the_objective():
    assert calibrate.parse_params("friction, youngs_modulus_pa") == ["friction", "youngs_modulus_pa"]
    for bad in ("friction,friction", "gravity", "friction,restitution,youngs_modulus_pa,weibull_modulus"):
        with pytest.raises(DemError, match="--params"):
            calibrate.parse_params(bad)
    e = calibrate.PARAMETERS["youngs_modulus_pa"]
    assert e.value(0.0) == pytest.approx(1e9) and e.value(1.0) == pytest.approx(4e11)
    assert e.value(0.5) == pytest.approx((1e9 * 4e11) ** 0.5)            # searched on a log scale
    rows = calibrate.calibration_rows(CAL, "conductivity")
    cond = rows[rows["quantity"] == "conductivity_md_ft"]
    exact = {float(s): float(v) for s, v in zip(cond["closure_stress_psi"], cond["value"])}
    assert calibrate.objective({CAL: exact}, rows, "conductivity_md_ft") == 0.0
    double = {s: 2 * v for s, v in exact.items()}
    assert calibrate.objective({CAL: double}, rows, "conductivity_md_ft") == pytest.approx(0.6931472 ** 2)
    assert calibrate.objective({}, rows, "conductivity_md_ft") == calibrate.FAILED_OBJECTIVE
    assert calibrate.unscored_stresses(exact, rows, "conductivity_md_ft") == []
    missing = dict(exact) | {min(exact): math.nan}
    assert calibrate.unscored_stresses(missing, rows, "conductivity_md_ft") == [min(exact)]
    assert calibrate.objective({CAL: missing}, rows, "conductivity_md_ft") == calibrate.FAILED_OBJECTIVE


def test_a_breakage_parameter_needs_crushing_and_every_candidate_gets_its_step(tmp_path):
    with pytest.raises(DemError, match="characteristic_strength_pa act only where grains crush: add --crushing"):
        calibrate.calibrate([CAL], "conductivity", ["characteristic_strength_pa"], tmp_path / "c", None, budget=2,
                            lateral_grains=4, engine="liggghts")
    assert not (tmp_path / "c").exists()
    from demdeck.lab.compare import product, protocol_text

    text = protocol_text("conductivity", product(CAL), 4)
    # a grain ten times softer than mullite moves the loaded pack's stable step below the protocol's 0.2 T_R
    soft = calibrate._with_step({"material.youngs_modulus_pa": 2e10}, text)
    assert soft["material.youngs_modulus_pa"] == 2e10 and soft["timestep.rayleigh_fraction"] < 0.2
    assert calibrate._with_step({"material.friction": 0.3}, text)["timestep.rayleigh_fraction"] == 0.2


def test_a_stress_corrosion_fit_keeps_its_base_set_and_its_set_brings_the_base_along(tmp_path, monkeypatch):
    """`lab calibrate --calibration`: every candidate's scene keeps the base set's values (here the crush
    fit's strength), calibration.json records the base, and a set shipped from it brings the base's values
    (scene/materials.py calibrated_values): n was fitted on that strength, never on the sourced one."""
    from demdeck.scene import materials

    with pytest.raises(DemError, match="stress_corrosion_index act only where grains crush: add --crushing"):
        calibrate.calibrate([CAL], "conductivity", ["stress_corrosion_index"], tmp_path / "c", None, budget=2,
                            lateral_grains=4, engine="liggghts")
    n = calibrate.PARAMETERS["stress_corrosion_index"]
    assert (n.path, n.lo, n.hi, n.log) == ("breakage.stress_corrosion_index", 11.0, 100.0, True)
    studies = []

    def run_generation(study, out):       # no engine: a study of no cases, every candidate unscored
        studies.append(study.read_text())
        out.mkdir(exist_ok=True)
        (out / "study.json").write_text(json.dumps({"cases": []}))

    result = calibrate.calibrate([CAL], "conductivity", ["stress_corrosion_index"], tmp_path / "fit", run_generation,
                                 budget=2, lateral_grains=4, engine="liggghts", crushing=True,
                                 calibration=("carbo_lightweight_crush",), log=lambda m: None)
    assert result["base_calibration"] == ["carbo_lightweight_crush"] and result["crushing"] is True
    base = (tmp_path / "fit" / "scene.toml").read_text()
    assert 'calibration = "carbo_lightweight_crush"' in base and "hold_s = 180000" in base
    assert len(studies) == 1 and studies[0].count("breakage.stress_corrosion_index") == 2
    # a base set fitted crushing crushes the scene without --crushing too, and the fit says so (one rule:
    # lab.protocols.set_crushes)
    bare = calibrate.calibrate([CAL], "conductivity", ["stress_corrosion_index"], tmp_path / "bare", run_generation,
                               budget=2, lateral_grains=4, engine="liggghts",
                               calibration=("carbo_lightweight_crush",), log=lambda m: None)
    assert bare["crushing"] is True and "hold_s = 180000" in (tmp_path / "bare" / "scene.toml").read_text()
    # shipped, the set sets n and the base's strength; alone, n would have acted on the sourced strength
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    for name in ("carbo_lightweight_crush",):
        (shipped / f"{name}.json").write_text((materials.CALIBRATIONS_DIR / f"{name}.json").read_text())
    fitted = result | {"best": result["best"] | {"params": {"stress_corrosion_index": 20.0}}}
    (shipped / "lw_fatigue.json").write_text(json.dumps(fitted))
    monkeypatch.setattr(materials, "CALIBRATIONS_DIR", shipped)
    materials.calibration.cache_clear()
    try:
        proppant, values = materials.calibrated_values("lw_fatigue")
        _, crush = materials.calibrated_values("carbo_lightweight_crush")
        assert proppant == "ceramic_lightweight" and values == crush | {"breakage.stress_corrosion_index": 20.0}
    finally:
        materials.calibration.cache_clear()


def test_a_conductivity_fit_over_two_grades_runs_each_grade_in_its_folder_and_scores_every_row(tmp_path):
    """`lab calibrate --product A --product B` (conductivity): two grades of one class fitted at once, the way
    a crush fit reads the size effect; each grade's staircase is a case per candidate in its own folder, at its
    own grade, and calibration.json lists both products and both grades' rows."""
    studies = []

    def run_generation(study, out):       # no engine: a study of no cases, every candidate unscored
        studies.append(study)
        out.mkdir(exist_ok=True)
        (out / "study.json").write_text(json.dumps({"cases": []}))

    result = calibrate.calibrate([LIGHT_20_40, CAL], "conductivity", ["stress_corrosion_index"], tmp_path / "two",
                                 run_generation, budget=2, lateral_grains=4, engine="liggghts",
                                 calibration=("carbo_lightweight_crush",), log=lambda m: None)
    assert result["products"] == [LIGHT_20_40, CAL] and "product" not in result
    assert calibrate.fit_products(result) == [LIGHT_20_40, CAL]
    used = pd.DataFrame(result["rows_used"])
    assert set(used["product"]) == {LIGHT_20_40, CAL} and set(used["role"]) == {"calibration"}
    assert set(used["quantity"]) >= {"conductivity_md_ft"}
    assert [s.parent.name for s in studies] == ["product_1", "product_2"]
    scenes = [(tmp_path / "two" / f"product_{k}" / "scene.toml").read_text() for k in (1, 2)]
    assert "20/40" in scenes[0] and "40/70" in scenes[1]
    # the objective is the mean over both grades' rows; a grade without its answer fails the candidate
    lab = {p: {float(r["closure_stress_psi"]): float(r["value"]) for r in rows}
           for p, rows in used[used["quantity"] == "conductivity_md_ft"].groupby("product").apply(
               lambda g: g.to_dict("records")).items()}
    off = {LIGHT_20_40: {s: 2 * v for s, v in lab[LIGHT_20_40].items()}, CAL: lab[CAL]}
    share = len(lab[LIGHT_20_40]) / (len(lab[LIGHT_20_40]) + len(lab[CAL]))
    assert calibrate.objective(off, used, "conductivity_md_ft") == pytest.approx(math.log(2) ** 2 * share)
    assert calibrate.objective({CAL: lab[CAL]}, used, "conductivity_md_ft") == calibrate.FAILED_OBJECTIVE
    assert all(e["objective"] == calibrate.FAILED_OBJECTIVE for g in result["history"] for e in g["evaluations"])


def test_refit_base_fits_a_base_sets_value_anew_and_the_set_shipped_from_it_keeps_the_new_value(tmp_path, monkeypatch):
    """`lab calibrate --calibration SET --refit-base`: a parameter SET fits is fitted anew (refused without the
    switch), every candidate's scene sets its own value over the set's, calibration.json names what it replaced
    (`refitted_base`), and a set shipped from the fit gives its own value with the base's others."""
    from demdeck.scene import materials
    from demdeck.scene.load import scene_from_dict
    import tomllib

    names = ["size_exponent", "stress_corrosion_index"]
    with pytest.raises(DemError, match="or fit it anew on that set with --refit-base"):
        calibrate.calibrate([LIGHT_20_40, CAL], "conductivity", names, tmp_path / "no", None, budget=2,
                            lateral_grains=4, engine="liggghts", calibration=("carbo_lightweight_crush",))
    assert not (tmp_path / "no").exists()
    studies = []

    def run_generation(study, out):       # no engine: a study of no cases, every candidate unscored
        studies.append(study)
        out.mkdir(exist_ok=True)
        (out / "study.json").write_text(json.dumps({"cases": []}))

    logged = []
    result = calibrate.calibrate([LIGHT_20_40, CAL], "conductivity", names, tmp_path / "refit", run_generation,
                                 budget=2, lateral_grains=4, engine="liggghts", crushing=True,
                                 calibration=("carbo_lightweight_crush",), refit_base=True, log=logged.append)
    assert result["refitted_base"] == {"size_exponent": "carbo_lightweight_crush"}
    assert any("size_exponent is fitted anew" in m for m in logged)
    drawn = [e["params"]["size_exponent"] for e in result["history"][0]["evaluations"]]
    study = tomllib.loads(studies[0].read_text())
    assert [c["breakage.size_exponent"] for c in study["cases"]] == drawn
    # a candidate's scene: its own exponent, the crush set's sigma0 and m
    base = tomllib.loads((tmp_path / "refit" / "product_1" / "scene.toml").read_text())
    base["breakage"]["size_exponent"] = drawn[0]
    scene = scene_from_dict(base)
    crush = materials.calibration("carbo_lightweight_crush")["best"]["params"]
    assert scene.breakage.size_exponent == drawn[0] != crush["size_exponent"]
    assert scene.breakage.weibull_modulus == crush["weibull_modulus"]
    # shipped, its own exponent wins over the base's, and it is named as the set that fitted it
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    (shipped / "carbo_lightweight_crush.json").write_text(
        (materials.CALIBRATIONS_DIR / "carbo_lightweight_crush.json").read_text())
    fitted = result | {"best": result["best"] | {"params": {"size_exponent": 1.1, "stress_corrosion_index": 20.0}}}
    (shipped / "lw_grades.json").write_text(json.dumps(fitted))
    monkeypatch.setattr(materials, "CALIBRATIONS_DIR", shipped)
    materials.calibration.cache_clear()
    try:
        values = materials.calibrated_values("lw_grades")[1]
        assert values["breakage.size_exponent"] == 1.1
        assert values["breakage.weibull_modulus"] == crush["weibull_modulus"]
        assert materials.fitted_by("lw_grades", "breakage.size_exponent") == "lw_grades"
        assert materials.fitted_by("lw_grades", "breakage.weibull_modulus") == "carbo_lightweight_crush"
    finally:
        materials.calibration.cache_clear()


@requires_liggghts
@pytest.mark.engine
def test_calibrate_runs_its_evaluations_as_sweep_cases_and_records_the_fit(tmp_path):
    out = tmp_path / "cal"
    # two parameters named out of PARAMETERS' order: each candidate still finds its own case (a fit once scored
    # every candidate FAILED_OBJECTIVE, its key tuple in the other order)
    # every candidate at two insertion seeds, scored on their mean
    proc = run_cli("lab", "calibrate", "--product", LIGHT_20_40, "--params", "youngs_modulus_pa,friction", "--budget", "2",
                   "--lateral-grains", "3", "--replicates", "2", "--out", out, "--no-progress")
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "calibration.json").read_text())
    evals = [e for g in result["history"] for e in g["evaluations"]]
    assert len(evals) == 2 and result["best"] in evals and result["replicates"] == 2
    assert {r["role"] for r in result["rows_used"]} == {"calibration"}
    assert all(0.1 <= e["params"]["friction"] <= 1.0 for e in evals)
    # a candidate scores unless a stage did not settle (on this 2-grain-wide cell, friction near 1 can leave
    # stages unsettled at their caps): then it scores FAILED_OBJECTIVE and names the stresses it missed
    assert min(e["objective"] for e in evals) < calibrate.FAILED_OBJECTIVE
    assert all((e["objective"] < calibrate.FAILED_OBJECTIVE) == (e["unscored_stresses_psi"] == []) for e in evals)
    assert all(e["floored_stresses_psi"] == [] for e in evals)          # a conductivity is never floored
    assert result["complete"] is True and result["budget"] == 2
    assert (out / "calibration.png").stat().st_size > 5_000
    cases = sorted((out / "study" / "cases").iterdir())
    assert len(cases) == 4                                              # a sweep case per evaluation and seed
    params = {c["case_id"]: c["params"] for c in json.loads((out / "study" / "study.json").read_text())["cases"]}
    packs = [(params[c.name], pd.read_csv(c / "response.csv")) for c in cases]
    assert {p["replicate"] for p, _ in packs} == {0, 1}
    for e in evals:     # an answered candidate's value at a stress is the mean of its two seeds' packs
        mine = [r for p, r in packs if math.isclose(p["material.friction"], e["params"]["friction"])]
        assert len(mine) == 2
        for v in (v for v in e["values"] if v["demdeck"] is not None):
            at = [float(r.loc[r["closure_stress_psi"] == v["closure_stress_psi"], "conductivity_md_ft"].iloc[0])
                  for r in mine]
            assert v["demdeck"] == pytest.approx(sum(at) / 2) and at[0] != at[1]
    proc = run_cli("lab", "calibrate", "--product", "CARBOBOND RCS 30/50", "--params", "friction", "--out",
                   tmp_path / "v")
    assert proc.returncode != 0 and "validation" in proc.stderr


# ---------------------------------------------------------------- the crush test's fit over grades


def test_a_crush_fit_reads_the_fines_rows_of_every_grade_and_scores_them_together():
    rows = calibrate.fit_rows([LIGHT_20_40, CAL], "crush")
    assert list(rows["product"].unique()) == [LIGHT_20_40, CAL] and set(rows["role"]) == {"calibration"}
    assert set(rows["quantity"]) == {"fines_fraction"} and len(rows) == 4          # 7500 and 10000 psi each
    lab = {p: {float(s): float(v) for s, v in zip(g["closure_stress_psi"], g["value"])} for p, g in rows.groupby("product")}
    assert calibrate.objective(lab, rows, "fines_fraction") == 0.0
    # one grade twice the lab's, the other right: half of the rows off by ln 2
    off = {LIGHT_20_40: {s: 2 * v for s, v in lab[LIGHT_20_40].items()}, CAL: lab[CAL]}
    assert calibrate.objective(off, rows, "fines_fraction") == pytest.approx(0.6931472 ** 2 / 2)
    # a grade without a value (no fines at all, a failed case) fails the candidate, whatever the other scores
    assert calibrate.objective({CAL: lab[CAL]}, rows, "fines_fraction") == calibrate.FAILED_OBJECTIVE
    zero = {LIGHT_20_40: lab[LIGHT_20_40], CAL: {7500.0: 0.0, 10000.0: 0.044}}
    assert calibrate.objective(zero, rows, "fines_fraction") == calibrate.FAILED_OBJECTIVE
    assert calibrate._unscored(zero, rows, "fines_fraction", [LIGHT_20_40, CAL]) == {CAL: [7500.0]}
    # ... unless the pack reports its resolution: no fines then scores as the most it can have made, "too
    # strong", worse the further the lab's fines are above it, never as a pack that failed
    strong = calibrate.CaseValues({7500.0: 0.0, 10000.0: 0.044}, [], {7500.0: 2e-4, 10000.0: 2e-4})
    assert strong.scored() == {7500.0: 2e-4, 10000.0: 0.044} and strong.floored() == [7500.0]
    floored = calibrate.objective({LIGHT_20_40: lab[LIGHT_20_40], CAL: strong.scored()}, rows, "fines_fraction")
    assert floored == pytest.approx(math.log(2e-4 / 0.02) ** 2 / 4)
    weaker = calibrate.CaseValues({7500.0: 0.0, 10000.0: 0.044}, [], {7500.0: 2e-3})
    assert calibrate.objective({LIGHT_20_40: lab[LIGHT_20_40], CAL: weaker.scored()}, rows, "fines_fraction") < floored
    assert calibrate._per_product({CAL: [7500.0], LIGHT_20_40: []}, [LIGHT_20_40, CAL]) == {CAL: [7500.0]}
    recorded = calibrate._values({CAL: {7500.0: 0.01}}, rows, "fines_fraction")      # calibration.json's rows
    assert [(v["product"], v["closure_stress_psi"], v["lab"], v["demdeck"]) for v in recorded] == [
        (LIGHT_20_40, 7500.0, 0.052, None), (LIGHT_20_40, 10000.0, 0.083, None), (CAL, 7500.0, 0.02, 0.01),
        (CAL, 10000.0, 0.044, None)]
    # each candidate runs a fresh pack at each of its product's lab stresses, with the candidate's values
    text = calibrate._study_text([{"breakage.weibull_modulus": 3.0}], "liggghts", [7500.0, 10000.0])
    assert text.count("[[cases]]") == 2 and '"stages[crush].closure_stress_psi" = 7500.0' in text
    # the search starts at the sourced strength (not mid-range: 32 MPa would crush every grain)
    names = ["characteristic_strength_pa", "weibull_modulus", "size_exponent"]
    params = [calibrate.PARAMETERS[n] for n in names]
    start = [p.value(u) for p, u in zip(params, calibrate._start(names, "ceramic_lightweight"))]
    assert start[:2] == pytest.approx([200e6, 5.0]) and 2.5 < start[2] < 3.0
    # so does a conductivity fit's strength (mid-range is 32 MPa: 44 MPa crushed a 4-across bauxite 20/40 pack of
    # 160 grains to 695 bodies at 2000 psi); a parameter with no sourced value (a contact's, the stress
    # corrosion index) starts mid-range
    names = ["characteristic_strength_pa", "stress_corrosion_index", "friction"]
    start = [calibrate.PARAMETERS[n].value(u) for n, u in zip(names, calibrate._start(names, "ceramic_bauxite"))]
    assert start == pytest.approx([300e6, math.sqrt(11.0 * 100.0), 0.55])


def test_a_refit_starts_at_a_shipped_sets_values_and_records_where_and_how_far_it_stepped(tmp_path):
    """`lab calibrate --start SET --step S`: the search's start is the set's fitted values (the crush fit's
    strength here, m at the bottom of its range, not clamped as the sourced start is), its first step S, and
    calibration.json records both."""
    from demdeck.scene.materials import calibration

    names = ["characteristic_strength_pa", "weibull_modulus", "size_exponent"]
    best = calibration("carbo_lightweight_crush")["best"]["params"]
    at = calibrate._start_at("carbo_lightweight_crush", names, "ceramic_lightweight")
    assert [calibrate.PARAMETERS[n].value(u) for n, u in zip(names, at)] == pytest.approx([best[n] for n in names])
    assert at[1] < 0.1                                   # m 1.95 of 1.5-12, where the sourced start stops at 0.1
    # a set's values brought from its base sets count: the two-grade set's own k with the crush set's sigma0 and m
    # (through the fatigue set it was fitted on), as `lab run --calibration` sets them
    grades = calibrate._start_at("carbo_lightweight_grades", names, "ceramic_lightweight")
    own = calibration("carbo_lightweight_grades")["best"]["params"]["size_exponent"]
    assert [calibrate.PARAMETERS[n].value(u) for n, u in zip(names, grades)] == \
        pytest.approx([best["characteristic_strength_pa"], best["weibull_modulus"], own])
    assert own != pytest.approx(best["size_exponent"])
    studies = []

    def run_generation(study, out):       # no engine: a study of no cases, every candidate unscored
        studies.append(study.read_text())
        out.mkdir(exist_ok=True)
        (out / "study.json").write_text(json.dumps({"cases": []}))

    result = calibrate.calibrate([LIGHT_20_40, CAL], "crush", names, tmp_path / "refit", run_generation, budget=2,
                                 lateral_grains=3, engine="liggghts", start="carbo_lightweight_crush", step=0.05,
                                 log=lambda m: None)
    assert result["start_calibration"] == "carbo_lightweight_crush" and result["step"] == 0.05
    drawn = [e["params"] for e in result["history"][0]["evaluations"]]
    # a twentieth of each range: every candidate within a few steps of the start (sigma0 on a log scale)
    assert all(abs(math.log(d["characteristic_strength_pa"] / best["characteristic_strength_pa"])) < 4 * 0.05 * math.log(1e3)
               and abs(d["size_exponent"] - best["size_exponent"]) < 4 * 0.05 * 3.0 for d in drawn)
    assert calibrate.calibrate([CAL], "crush", ["weibull_modulus"], tmp_path / "plain", run_generation, budget=2,
                               lateral_grains=3, engine="liggghts", log=lambda m: None)["step"] == calibrate.STEP


@pytest.mark.parametrize("argv,message", [
    (["--product", LIGHT_20_40, "--product", LIGHT_30_50], f"{LIGHT_30_50} is a validation product: a fit never "
                                                          "reads validation rows"),
    (["--product", LIGHT_20_40, "--product", "CARBOHSP 40/70 (bauxite)"], "CARBOHSP 40/70 (bauxite) has no crush rows"),
    (["--product", LIGHT_20_40, "--product", LIGHT_20_40], "--product must name each calibration product once"),
    (["--product", LIGHT_20_40, "--params", "friction"], "friction does not act in the crush test: its fit varies "
                                                         "only characteristic_strength_pa, weibull_modulus, "
                                                         "size_exponent, coat_retained_fraction"),
    # static fatigue acts over the conductivity test's 50-hour holds; the crush test holds the strength's own
    (["--product", LIGHT_20_40, "--params", "stress_corrosion_index"], "stress_corrosion_index does not act in "
                                                                       "the crush test"),
    # a base set that fits a parameter of the fit would hide it
    (["--product", LIGHT_20_40, "--calibration", "carbo_lightweight_crush"],
     "--params characteristic_strength_pa, weibull_modulus is fitted by --calibration carbo_lightweight_crush"),
    (["--product", LIGHT_20_40, "--calibration", "no_such_set"], "--calibration must be one of"),
    (["--product", LIGHT_20_40, "--crushing"], "--crushing is a switch of the conductivity test"),
    # a refit starts from a set of the products' class that gives every parameter of the fit
    (["--product", LIGHT_20_40, "--start", "carbo_lightweight_40_70"],
     "--start carbo_lightweight_40_70 does not give characteristic_strength_pa, weibull_modulus: a fit starts "
     "from a set that gives each of --params (it gives friction, youngs_modulus_pa)"),
    (["--product", LIGHT_20_40, "--start", "carbohsp_40_70"],
     "--start carbohsp_40_70 was fitted on ceramic_bauxite, not the products' ceramic_lightweight"),
    (["--product", LIGHT_20_40, "--start", "no_such_set"], "--start must be one of"),
    (["--product", LIGHT_20_40, "--step", "0.9"], "--step must be from 0.01 to 0.5 of each parameter's range"),
    (["--test", "conductivity", "--product", LIGHT_20_40, "--product", "CARBOHSP 40/70 (bauxite)", "--params",
      "friction"], "--product must name products of one proppant class"),
    # measured: a 2-across cell jams as its grains grow, its grains crush before any load
    (["--product", LIGHT_20_40, "--lateral-grains", "2"], "--lateral-grains must be at least 3 for the crush test"),
])
def test_bad_crush_fit_arguments_are_one_sentence_and_write_nothing(tmp_path, argv, message):
    argv = (["--test", "crush"] if "--test" not in argv else []) + argv
    if "--params" not in argv:
        argv += ["--params", "characteristic_strength_pa,weibull_modulus"]
    proc = run_cli("lab", "calibrate", *argv, "--out", tmp_path / "c")
    assert proc.returncode == 1, proc.stderr                                # a DemError
    assert message in proc.stderr and "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists()


def test_a_crush_case_too_weak_already_scores_on_its_fines_so_far_and_is_never_the_best(tmp_path):
    """The mirror of the zero fines: a crush case with no answer (here one that failed, as a --timeout stops
    it) whose fines so far already pass the lab's is scored on them, a lower bound that tells CMA-ES "too
    weak"; below the lab's they say nothing, and the candidate fails as before. The fines so far are the last
    crush round's of breakage.csv (a real run's, its loading stage named as a crush case's)."""
    from demdeck.products.response import fines_so_far
    from conftest import DATA

    case = tmp_path / "study" / "cases" / "c1-liggghts"
    case.mkdir(parents=True)
    recorded = (DATA / "breakage_run" / "breakage.csv").read_text()
    (case / "breakage.csv").write_text(recorded.replace("load_8000psi,", f"{calibrate.CRUSH_STAGE},"))
    so_far = fines_so_far(case)[calibrate.CRUSH_STAGE]
    assert so_far == pytest.approx(0.1859375)                      # its last round's
    params = {"breakage.weibull_modulus": 3.0, calibrate.CRUSH_STRESS_KEY: 7500.0}
    (tmp_path / "study" / "study.json").write_text(json.dumps(
        {"cases": [{"case_id": "c1-liggghts", "scene_id": "c1", "engine": "liggghts", "params": params}]}))
    got = calibrate._case_values(tmp_path / "study", "fines_fraction", ["breakage.weibull_modulus"])[(3.0,)]
    assert got.values == {} and got.bounds == {7500.0: so_far}
    # at two seeds a candidate's bound is their mean, and there is none while one seed has neither an answer
    # nor fines so far
    key = ["breakage.weibull_modulus"]
    assert calibrate._case_values(tmp_path / "study", "fines_fraction", key, replicates=2) == {}   # one seed run
    (tmp_path / "study" / "cases" / "c2-liggghts").mkdir()
    (tmp_path / "study" / "study.json").write_text(json.dumps({"cases": [
        {"case_id": f"c{k}-liggghts", "scene_id": f"c{k}", "engine": "liggghts", "params": params | {"replicate": k - 1}}
        for k in (1, 2)]}))
    assert calibrate._case_values(tmp_path / "study", "fines_fraction", key, replicates=2) == {}
    (tmp_path / "study" / "cases" / "c2-liggghts" / "breakage.csv").write_text(
        recorded.replace("load_8000psi,", f"{calibrate.CRUSH_STAGE},"))
    two = calibrate._case_values(tmp_path / "study", "fines_fraction", key, replicates=2)[(3.0,)]
    assert two.bounds == {7500.0: pytest.approx(so_far)}
    assert got.too_weak({7500.0: 0.02, 10000.0: 0.044}) == {7500.0: so_far}
    assert got.too_weak({7500.0: 0.5}) == {}                       # below the lab's: no side is known
    rows = calibrate.fit_rows([CAL], "crush")
    answered = calibrate.CaseValues({10000.0: 0.044}, [], {}, {7500.0: so_far})
    weak = answered.too_weak({7500.0: 0.02, 10000.0: 0.044})
    f = calibrate.objective({CAL: answered.scored() | weak}, rows, "fines_fraction")
    assert f == pytest.approx(math.log(so_far / 0.02) ** 2 / 2) and f < calibrate.FAILED_OBJECTIVE
    assert calibrate.objective({CAL: answered.scored()}, rows, "fines_fraction") == calibrate.FAILED_OBJECTIVE
    history = [{"generation": 0, "evaluations": [{"objective": 0.1, "bounded_stresses_psi": [7500.0]},
                                                 {"objective": 0.5, "bounded_stresses_psi": []}]}]
    assert calibrate.best_evaluation(history)["objective"] == 0.5
