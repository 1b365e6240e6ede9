"""`replicates = N` in a study file (no engine): N cases per case over insertion seeds derived
deterministically, recorded as the parameters `replicate` and `insertion.seed`; and the mean and spread
per group x stage that `demdeck collect` writes (sweep.collect.response_stats) on a hand-made table."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from demdeck.errors import StudyError
from demdeck.sweep.collect import group_columns, response_stats
from demdeck.sweep.studyfile import REPLICATE_SEED_STRIDE, load_study

from conftest import TINY, write_study


def test_replicates_expand_every_case_over_seeds(tmp_path):
    plain = load_study(write_study(tmp_path, TINY + '[sweep]\n"material.proppant" = ["silica_sand", "ceramic"]\n',
                                   "plain.toml"))
    rep = load_study(write_study(tmp_path, "replicates = 3\n" + TINY
                                 + '[sweep]\n"material.proppant" = ["silica_sand", "ceramic"]\n'))
    assert len(rep.cases) == 6
    seed0 = plain.cases[0].scene["insertion"]["seed"]
    for i, c in enumerate(rep.cases):
        k = i % 3
        assert c.params["replicate"] == k
        assert c.params["insertion.seed"] == seed0 + REPLICATE_SEED_STRIDE * k
        assert c.scene["insertion"]["seed"] == seed0 + REPLICATE_SEED_STRIDE * k
        assert "replicate" not in c.scene            # a parameter, not a scene value
    # replicate 0 is the unreplicated case: the same scene, so the same case id (a finished case is reused)
    assert [c.case_id for c in rep.cases if c.params["replicate"] == 0] == [c.case_id for c in plain.cases]
    assert len({c.case_id for c in rep.cases}) == 6
    # deterministic: the same file expands to the same cases
    again = load_study(write_study(tmp_path, "replicates = 3\n" + TINY
                                   + '[sweep]\n"material.proppant" = ["silica_sand", "ceramic"]\n', "again.toml"))
    assert [c.case_id for c in again.cases] == [c.case_id for c in rep.cases]


def test_replicates_start_from_the_case_own_seed(tmp_path):
    study = load_study(write_study(tmp_path, "replicates = 2\n" + TINY + '[sweep]\n"insertion.seed" = [20011, 50021]\n'))
    assert [c.scene["insertion"]["seed"] for c in study.cases] == [
        20011, 20011 + REPLICATE_SEED_STRIDE, 50021, 50021 + REPLICATE_SEED_STRIDE]


def test_one_replicate_changes_nothing(tmp_path):
    a = load_study(write_study(tmp_path, TINY + "[sweep]\n", "a.toml"))
    b = load_study(write_study(tmp_path, "replicates = 1\n" + TINY + "[sweep]\n", "b.toml"))
    assert [c.case_id for c in a.cases] == [c.case_id for c in b.cases]
    assert "replicate" not in b.cases[0].params


@pytest.mark.parametrize("value, match", [
    ("0", "replicates"), ("2.5", "replicates"), ('"3"', "replicates"), ("true", "replicates"),
    ("100000", "replicates")])
def test_bad_replicates_are_refused(tmp_path, value, match):
    with pytest.raises(StudyError, match=match):
        load_study(write_study(tmp_path, f"replicates = {value}\n" + TINY + "[sweep]\n"))


def test_replicates_of_placed_grains_are_refused(tmp_path):
    body = ("replicates = 2\n" + TINY + "[scene.insertion]\n"
            "particles = [{diameter_m = 0.0005, position_m = [0.0, 0.0, 0.001]}]\n[sweep]\n")
    with pytest.raises(StudyError, match="no seed to vary"):
        load_study(write_study(tmp_path, body))


def _fake_response() -> pd.DataFrame:
    rows = []
    rng = np.random.default_rng(1)
    for prop in ("silica_sand", "ceramic"):
        for k in range(3):
            for stage, psi, settled in (("a", 2000.0, True), ("b", 4000.0, k != 2)):
                rows.append({"case_id": f"{prop}{k}", "scene_id": "x", "engine": "liggghts", "proppant": prop,
                             "diameter_m": 0.0004, "material.proppant": prop, "replicate": k,
                             "insertion.seed": 100 + k, "stage": stage, "step": 10,
                             "closure_stress_pa": psi * 6894.757, "closure_stress_psi": psi,
                             "settled": settled, "porosity_core": 0.4 + 0.01 * rng.standard_normal(),
                             "conductivity_md_ft": 5000 + 100 * rng.standard_normal()})
    return pd.DataFrame(rows)


def test_response_stats_mean_std_range_over_settled_replicates():
    resp = _fake_response()
    params = ["material.proppant", "replicate", "insertion.seed"]
    assert group_columns(params) == ["engine", "proppant", "diameter_m", "material.proppant"]
    st = response_stats(resp, params)
    assert set(st["quantity"]) == {"porosity_core", "conductivity_md_ft"}   # ids, seeds, steps are not quantities
    assert len(st) == 2 * 2 * 2                                             # groups x stages x quantities
    for r in st.itertuples(index=False):
        sel = resp[(resp["proppant"] == r.proppant) & (resp["stage"] == r.stage)]
        ok = sel[sel["settled"]][r.quantity]
        assert r.n == len(ok) and r.n_unsettled == int((~sel["settled"]).sum())
        assert r.mean == pytest.approx(ok.mean(), rel=1e-12)
        assert r.std == pytest.approx(ok.std(ddof=1), rel=1e-12)
        assert (r.min, r.max) == (ok.min(), ok.max())
    b = st[(st["stage"] == "b")]
    assert set(b["n"]) == {2} and set(b["n_unsettled"]) == {1}
    one = response_stats(resp[resp["replicate"] == 0], params)
    assert one["std"].isna().all() and (one["n"] <= 1).all()
    assert response_stats(resp.iloc[:0], params).empty


def test_replicates_and_the_scatter_are_documented():
    from conftest import ROOT

    doc = (ROOT / "docs" / "studies.md").read_text()
    assert "replicates = " in doc and "response_stats" in doc and "(2 s / (0.01 mean))²" in doc
    readme = (ROOT / "README.md").read_text()
    assert "n = (2 s / (0.01 mean))²" in readme and "studies/proppant_replicates.toml" in readme
    for formula in ("k = d_s² n³ / (180 (1 − n)²)", "9.869233 × 10⁻¹³ m²", "w = C / (ρ_s (1 − n))",
                    "9.765 kg/m²", "ISO 13503-5 / API RP 19D", "σ_zz = φ Z Ẽ ε^(3/2) / (6π)", "Ẽ = E / (1 − ν²)"):
        assert formula in readme, formula
    study = load_study(ROOT / "studies" / "proppant_replicates.toml")
    assert len(study.cases) == 8 and sorted(c.params["replicate"] for c in study.cases) == list(range(8))
