"""ISO 13503-2's crush-test answers (breakage/iso.py): the fines fraction and the K-value."""

from __future__ import annotations

import math

import pytest

from demdeck.breakage import iso
from demdeck.breakage.iso import fines_fraction, k_value


def test_fines_fraction_by_mass():
    d = [0.1e-3, 0.2e-3, 0.212e-3, 0.3e-3, 0.4e-3]
    m = [1.0, 2.0, 4.0, 8.0, 16.0]
    assert fines_fraction(d, m, 0.212e-3) == pytest.approx(3.0 / 31.0, rel=1e-15)   # strictly below the sieve
    assert fines_fraction(d, m, 0.213e-3) == pytest.approx(7.0 / 31.0, rel=1e-15)
    assert fines_fraction(d, m, 0.05e-3) == 0.0
    assert fines_fraction(d, m, 1.0) == 1.0
    assert math.isnan(fines_fraction([], [], 0.212e-3))


def test_limit_is_ten_percent():
    assert iso.K_FINES_LIMIT == 0.10


@pytest.mark.parametrize("stress, fines, k, bound", [
    ([2000, 4000, 6000], [0.02, 0.05, 0.12], 4000, "at_least"),   # 5000 was not tested
    ([4000, 5000], [0.08, 0.11], 4000, "exact"),
    ([5000, 4000], [0.11, 0.08], 4000, "exact"),                 # any order
    ([2000, 4000, 6000], [0.01, 0.03, 0.07], 6000, "at_least"),   # all under: the highest stress
    ([2000, 4000, 6000], [0.11, 0.15, 0.3], None, "below"),       # the first already over
    ([2000, 3000, 4000], [0.02, 0.10, 0.2], 3000, "exact"),       # exactly 10 % passes
    ([4500, 5000], [0.05, 0.2], 4000, "exact"),                   # 4500 psi rounds down to 4000
    ([4500, 6000], [0.05, 0.2], 4000, "at_least"),
    ([4500], [0.05], 4000, "at_least"),
    ([2000, 3000, 4000, 5000], [0.02, 0.12, 0.05, 0.2], 2000, "exact"),   # the first failure ends it
])
def test_k_value(stress, fines, k, bound):
    out = k_value(stress, fines)
    assert out["k_value_psi"] == k
    assert out["bound"] == bound
    assert out["limit"] == 0.10


def test_k_value_ignores_nan_fines():
    out = k_value([2000, 3000, 4000, 5000], [0.02, math.nan, 0.05, 0.2])
    assert (out["k_value_psi"], out["bound"]) == (4000, "exact")
    out = k_value([2000, 3000, 4000], [0.02, 0.05, math.nan])
    assert (out["k_value_psi"], out["bound"]) == (3000, "at_least")
    # a NaN in place of a failure does not hide the next failure
    out = k_value([2000, 3000, 4000], [0.02, math.nan, 0.5])
    assert (out["k_value_psi"], out["bound"]) == (2000, "at_least")


def test_k_value_below_and_untested():
    out = k_value([3000, 5000], [0.4, 0.5])
    assert out["k_value_psi"] is None and out["bound"] == "below" and out["first_stress_psi"] == 3000
    out = k_value([], [])
    assert out["k_value_psi"] is None and out["bound"] == "untested"
    out = k_value([2000], [math.nan])
    assert out["k_value_psi"] is None and out["bound"] == "untested"


def test_a_crush_packs_fines_resolution_is_one_fragment_of_a_mean_grain(tmp_path):
    """The least fines a crush pack can report, what a crush fit scores a pack with no fines at
    (lab.calibrate.CaseValues): the recorded run's 160 grains split into two equal halves; an Apollonian
    split's lightest piece is one of Soddy's hexlet."""
    import json

    from conftest import DATA
    from demdeck.products.response import fines_resolution

    assert fines_resolution(DATA / "breakage_run") == pytest.approx(0.5 / 160)
    info = json.loads((DATA / "breakage_run" / "breakage.json").read_text())
    (tmp_path / "breakage.json").write_text(json.dumps({**info, "fragment_model": "apollonian", "generations": 1}))
    hexlet = (1 / 3) ** 3 / (2 * 0.5 ** 3 + 6 * (1 / 3) ** 3)
    assert fines_resolution(tmp_path) == pytest.approx(hexlet / 160) and hexlet == pytest.approx(0.0784, abs=1e-4)
    assert math.isnan(fines_resolution(tmp_path / "nothing"))
