"""Issue 27.5: crushing runs. Their crush rounds (a dump, the Weibull draw, the fragments' growth in short
runs) cost far more per step than a plain run's steps, so the cost store keeps them apart and the estimate
of a crushing scene learns from them (a crushing case took 2.6x its prediction); and `demdeck run`'s
progress line counts the crush rounds (it sat at 80 % for 70 s). A real crushing run on LIGGGHTS."""

from __future__ import annotations

import json

import pytest

from demdeck import cost
from demdeck.engines import runner_for
from demdeck.engines.prepare import prepare
from demdeck.rundir.result import write_run_dir
from demdeck.scene.load import load_scene

from conftest import DATA, requires_liggghts

pytestmark = [requires_liggghts, pytest.mark.engine]


def test_crushing_runs_teach_the_estimate_of_crushing_scenes_and_show_their_rounds(tmp_path, capfd):
    loaded = load_scene(DATA / "crush_pack.toml", ["breakage.max_rounds=2"])
    before = prepare(loaded, "liggghts")
    out = write_run_dir(before, tmp_path / "run")
    res = runner_for("liggghts").run(out, before, progress=True)
    assert res.status == "completed"
    err = capfd.readouterr().err
    rounds = json.loads((out / "breakage.json").read_text())["stages"]
    assert "crush round" in err and any(f"of {stage}" in err for stage in rounds), err[-2000:]
    # recorded apart from the plain runs of the engine ...
    store = json.loads(cost.store_path().read_text())
    assert list(store) == ["liggghts+breakage"] and len(store["liggghts+breakage"]) == 1
    assert cost.load_model("liggghts").records == 0 == cost.load_model("liggghts", crushing=False).records
    assert cost.load_model("liggghts", crushing=True).records == 1
    # ... and the estimate of the crushing scene learns from it: the crushing model gives back the recorded
    # run's core-seconds at its measured steps (exact: one record, one size), and the scene's estimate moves
    # off the default to within half of the run. Whether it lands nearer than the default did is timing noise
    # (the default once sat 1.98 s from a run of 8.05 s under CI's parallel tests, the learned 2.58 s).
    (rec,) = store["liggghts+breakage"]
    learned = cost.load_model("liggghts", crushing=True)
    assert learned.predict(rec["particles"], rec["loose_steps"], rec["loaded_steps"]) == pytest.approx(rec["core_s"])
    after = prepare(loaded, "liggghts").estimate.predicted_wall_s
    assert after != before.estimate.predicted_wall_s
    assert after == pytest.approx(res.wall_s, rel=0.5), (after, res.wall_s)
