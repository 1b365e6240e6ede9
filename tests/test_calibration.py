"""The cost model: fitted from stored measurements, used by `demdeck estimate`."""

from __future__ import annotations

import json

import pytest

from demdeck import calibration
from demdeck.physics import DEFAULT_COST_PER_PARTICLE_STEP_S

from conftest import STUDIES, run_cli


def test_fit_recovers_both_coefficients():
    a, b = 7e-6, 1.5e-7
    recs = [{"core_s": s * (a + n * b), "steps": s, "particles": n}
            for s, n in [(60000, 143), (160000, 1415), (5000, 20000), (20000, 3000)]]
    model = calibration.fit(recs)
    assert model.per_step_s == pytest.approx(a, rel=1e-6)
    assert model.per_particle_step_s == pytest.approx(b, rel=1e-6)
    assert model.predict(10000, 1000) == pytest.approx(1000 * (a + 10000 * b))
    assert model.predict(10000, 1000, ranks=2) == pytest.approx(500 * (a + 10000 * b))


def test_one_size_puts_everything_per_particle_step():
    model = calibration.fit([{"core_s": 2.0, "steps": 1000, "particles": 100},
                             {"core_s": 4.0, "steps": 2000, "particles": 100}])
    assert (model.per_step_s, model.per_particle_step_s) == (0.0, pytest.approx(2e-5))
    assert calibration.fit([]) == calibration.DEFAULT
    assert calibration.DEFAULT.per_particle_step_s == DEFAULT_COST_PER_PARTICLE_STEP_S


def test_records_are_stored_kept_bounded_and_ignore_garbage():
    calibration.record_cost("liggghts", 2.0, 1000, 100, 2)
    assert calibration.load_model("liggghts").per_particle_step_s == pytest.approx(4e-5)
    path = calibration.store_path()
    data = json.loads(path.read_text())
    data["liggghts"].append({"core_s": "x"})
    path.write_text(json.dumps(data))
    assert calibration.load_model("liggghts").records == 1
    for _ in range(calibration.KEEP + 5):
        calibration.record_cost("lammps", 1.0, 10, 10)
    assert len(json.loads(path.read_text())["lammps"]) == calibration.KEEP
    path.write_text("not json")
    assert calibration.load_model("liggghts") == calibration.DEFAULT


def test_estimate_uses_the_stored_model():
    calibration.record_cost("liggghts", 10.0, 1000, 1000)  # 1e-5 s per particle-step
    out = json.loads(run_cli("estimate", STUDIES / "smoke.toml", "--json", check=True).stdout)
    assert out["cost_per_particle_step_s"] == pytest.approx(1e-5)
    assert out["predicted_wall_s"] == pytest.approx(out["particle_steps"] * 1e-5)
    text = run_cli("estimate", STUDIES / "smoke.toml", check=True).stdout
    assert "fitted to 1 measured runs" in text
