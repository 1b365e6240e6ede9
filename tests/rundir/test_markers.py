"""The stage markers a deck prints, read back from a run directory's log, screen and a resumed run's
earlier parts (rundir/markers.py): a typed value, the marks before a checkpoint, the real stage windows."""

from __future__ import annotations

import json

from demdeck.rundir.markers import StageMarks, final_step, real_stages, stage_ends
from demdeck.rundir.names import MANIFEST, RESUME, SCREEN, log_name


def _run_dir(tmp_path):
    # part 1 stopped at step 2500 (its log set aside by a resume), part 2 went on from a checkpoint at 2000
    (tmp_path / "log.part1").write_text("demdeck growth ends at step 500\n"
                                        "demdeck stage fill ends at step 1000\n"
                                        "demdeck stage load plateau from step 2400\n")
    (tmp_path / RESUME).write_text(json.dumps({"parts": [{"part": 1, "until_step": 2000, "log": "log.part1"}]}))
    (tmp_path / MANIFEST).write_text(json.dumps({"engine": "liggghts"}))   # whose log the markers read
    (tmp_path / log_name("liggghts")).write_text("Step Atoms\ndemdeck stage load plateau from step 2600\n")
    (tmp_path / SCREEN).write_text("demdeck stage load ends at step 3000\n"
                                   "demdeck stage hold hit its cap at step 4000\n"
                                   "demdeck stage hold plateau from step 3500\n")
    return tmp_path


def test_markers_come_from_every_part_up_to_the_checkpoint_it_was_resumed_from(tmp_path):
    marks = stage_ends(_run_dir(tmp_path))
    assert marks == StageMarks(ends={"fill": 1000, "load": 3000}, plateau_from={"load": 2600, "hold": 3500},
                               capped={"hold": 4000}, growth_end=500)
    assert marks.settled_plateaus == {"load": 2600}  # a capped stage's plateau is not a settled one
    assert marks.before(2000) == StageMarks(ends={"fill": 1000}, growth_end=500)


def test_stage_windows_run_to_the_real_ends(tmp_path):
    marks = stage_ends(_run_dir(tmp_path))
    planned = [{"name": "fill", "first_step": 500, "last_step": 1500},
               {"name": "load", "first_step": 1500, "last_step": 5500},
               {"name": "hold", "first_step": 5500, "last_step": 6500}]
    fill, load, hold = real_stages(planned, marks)
    assert (fill["first_step"], fill["last_step"]) == (500, 1000)
    assert (load["first_step"], load["last_step"], load["planned_last_step"]) == (1000, 3000, 5500)
    assert (hold["first_step"], hold["last_step"], hold["capped"]) == (3000, 4000, True)  # its planned length
    assert final_step(tmp_path, 6500, "load") == 3000 and final_step(tmp_path, 6500, "none") == 6500


def test_a_directory_without_markers_says_nothing(tmp_path):
    assert stage_ends(tmp_path) == StageMarks()


def test_time_step_markers_take_numbers_only(tmp_path):
    # the deck's own form (timestep_switch.j2 prints the step as Python writes it), and a hand-written deck's
    # lines that look like one but carry no number: ignored, not a ValueError
    (tmp_path / SCREEN).write_text("demdeck timestep 4.4e-08 from step 0\n"
                                   "demdeck timestep 2.5e-08 from step 1200\n"
                                   "demdeck timestep ${dt} from step 1300\n"
                                   "demdeck timestep 1.2.3 from step 1400\n")
    assert stage_ends(tmp_path).timesteps == ((0, 4.4e-08), (1200, 2.5e-08))
