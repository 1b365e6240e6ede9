"""`demdeck tradeoff` logic: errors against the most accurate setting and the cheapest one within tolerance
(the engine runs are replaced by a table here; the published curves are in docs/tradeoff.md)."""

from __future__ import annotations

import pytest

from demdeck import tradeoff


def test_errors_against_the_most_accurate_and_the_cheapest_within_tol(monkeypatch, tmp_path):
    fake = {0.05: (40.0, 100.0), 0.1: (20.0, 100.5), 0.2: (10.0, 101.5), 0.4: (5.0, 110.0)}

    def run_setting(scene, knob, value, engine, overrides, out):
        wall, stress = fake[value]
        return {"knob": knob, "value": value, "status": "completed", "wall_s": wall, "steps": int(wall * 100),
                "dt_s": 1e-8, "particles": 10, "stress_pa": stress, "strain": 0.3, "packing_fraction": 0.6}

    monkeypatch.setattr(tradeoff, "run_setting", run_setting)
    df, best = tradeoff.run(tmp_path / "s.toml", "rayleigh_fraction", [0.4, 0.1, 0.2, 0.05], "liggghts", tmp_path,
                            tol=0.01)
    assert list(df["value"]) == [0.05, 0.1, 0.2, 0.4]
    assert df["err_stress_pa"].tolist() == pytest.approx([0.0, 0.005, 0.015, 0.10])
    assert best["value"] == 0.1                        # 0.2 is cheaper but 1.5 % off
    assert "| value |" in tradeoff.markdown(df)
    path = tradeoff.figure(df, "rayleigh_fraction", tmp_path / "f.png", "t")
    assert path.stat().st_size > 1000


def test_tradeoff_is_a_cli_command():
    from demdeck.cli import build_parser

    args = build_parser().parse_args(["tradeoff", "x.toml", "--knob", "softening", "--values", "1", "10"])
    assert args.knob == "softening" and args.values == [1.0, 10.0] and args.tol == 0.01
    assert isinstance(tradeoff.KNOBS["softening"][1], list)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["tradeoff", "x.toml", "--knob", "nope"])
