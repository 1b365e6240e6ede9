"""Checkpoints and `demdeck run --resume` (issue 15, item 2): a real LIGGGHTS run killed with SIGKILL
half-way, and a real LAMMPS run killed once its pack has jammed, resumed from the last complete
checkpoint, agree with the uninterrupted run; their tables hold every output step once; a checkpoint
cut mid-write is never the one resumed from.

Where the kill falls matters: a resumed run recomputes its forces at its start (every engine run does;
most likely the damping, from full-step velocities where a step uses half-step ones), a small kick that
the loose approach of the platen amplifies like a new insertion seed would, while a jammed pack keeps it
small (README, "Checkpoints and resume", gives the measured differences)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import struct
import subprocess

import pandas as pd
import pytest

from demdeck.engines.prepare import prepare
from demdeck.run.resume import checkpoint_step, latest_checkpoint
from demdeck.scene.load import load_scene
from demdeck.scene.model import DEFAULT_RESTART_EVERY_STEPS

from conftest import DATA, DEMDECK, requires_liggghts, run_cli, wait_for

PACK = DATA / "response_pack.toml"
SETTLING = DATA / "settle_pack.toml"   # stages that end when settled, checkpoints every 1000 steps


def _header(step: int) -> bytes:
    """The start of a LIGGGHTS 3.8 restart file: VERSION, the three int sizes, UNITS, NTIMESTEP."""
    v = b"LIGGGHTS-PUBLIC 3.8.0\0"
    return (struct.pack("<ii", 0, len(v)) + v + struct.pack("<iiiiii", 1, 4, 2, 4, 3, 8)
            + struct.pack("<ii", 4, 3) + b"si\0" + struct.pack("<iq", 5, step))


def _lammps_header(step: int) -> bytes:
    """The start of a LAMMPS (2025) restart file: the magic string, endian and format revision, then
    VERSION, SMALLINT, IMAGEINT (flag 48), TAGINT, BIGINT, UNITS, NTIMESTEP, as the wheel writes them."""
    v = b"22 Jul 2025\0"
    return (b"LammpS RestartT\0" + struct.pack("<ii", 1, 3) + struct.pack("<ii", 0, len(v)) + v
            + struct.pack("<iiiiiiii", 1, 4, 48, 4, 2, 4, 3, 8) + struct.pack("<ii", 4, 3) + b"si\0"
            + struct.pack("<iq", 5, step))


def test_checkpoint_step_reads_the_header_and_refuses_a_cut_one(tmp_path):
    f = tmp_path / "c"
    f.write_bytes(_header(123456) + b"\0" * 64)
    assert checkpoint_step(f) == 123456
    f.write_bytes(_lammps_header(987654321012) + b"\0" * 64)
    assert checkpoint_step(f) == 987654321012
    f.write_bytes(_lammps_header(5000)[:-3])
    assert checkpoint_step(f) is None
    f.write_bytes(_header(123456)[:-5])  # cut inside the step
    assert checkpoint_step(f) is None
    f.write_bytes(b"")
    assert checkpoint_step(f) is None
    assert checkpoint_step(tmp_path / "absent") is None


def test_lammps_checkpoints_keep_the_servo_state_a_restart_file_lacks():
    deck = prepare(load_scene(PACK, []), "lammps").deck
    ck = deck.manifest.checkpoints
    assert ck.every == DEFAULT_RESTART_EVERY_STEPS and ck.resume_deck == "in.resume"
    assert ck.state_file == "post/checkpoint_state.txt" and ck.state_vars == ["servo_upper_disp", "servo_raw"]
    main, resume = deck.files["in.deck"], deck.files["in.resume"]
    # the state row comes after the servo's controllers (end-of-step fixes run in the order defined)
    assert main.index("fix servo_move") < main.index("fix checkpoint_state") < main.index("# stage fill")
    assert f"restart {DEFAULT_RESTART_EVERY_STEPS} post/checkpoint.a post/checkpoint.b" in main
    assert "file post/checkpoint_state.txt" in main and "append post/checkpoint_state.txt" in resume
    # resumed: no insertion, the servo's variables from the checkpoint's row, before their controllers
    assert "read_data" not in resume and "read_restart ${checkpoint}" in resume
    assert "variable servo_upper_disp internal ${servo_upper_disp_at}" in resume
    assert resume.index("variable servo_raw internal ${servo_raw_at}") < resume.index("fix servo_law")
    pi = prepare(load_scene(PACK, ["walls.servo.ki=0.5", "walls.servo.kd=0.01"]), "lammps").deck
    assert pi.manifest.checkpoints.state_vars == ["servo_upper_disp", "servo_raw", "servo_sum", "servo_Fold"]
    # a stage resumed part-way keeps its integral; a later stage starts its own from zero
    tail = pi.files["in.resume"].split("label resume_load_2000psi", 1)[1]
    assert tail.index("variable servo_sum internal ${servo_sum_at}") < tail.index("label full_load_2000psi")
    assert "variable servo_sum internal 0.0" in tail.split("label full_load_4000psi", 1)[1]


def test_checkpoints_are_default_and_not_in_the_scene_id():
    plain = prepare(load_scene(PACK, []), "liggghts")
    assert plain.scene.outputs.restart_every_steps == DEFAULT_RESTART_EVERY_STEPS
    deck = plain.deck.files["in.deck"]
    assert f"restart {DEFAULT_RESTART_EVERY_STEPS} post/checkpoint.a post/checkpoint.b" in deck
    assert "in.resume" in plain.deck.files and plain.deck.manifest.checkpoints.every == DEFAULT_RESTART_EVERY_STEPS
    other = prepare(load_scene(PACK, ["outputs.restart_every_steps=700"]), "liggghts")
    # rounded up to the thermo interval (every_steps 500): a thermo row proves a checkpoint whole
    assert "restart 1000 post/checkpoint.a" in other.deck.files["in.deck"]
    assert other.scene_id == plain.scene_id  # checkpoints change no physics
    off = prepare(load_scene(PACK, ["outputs.restart_every_steps=0"]), "liggghts")
    assert "restart" not in off.deck.files["in.deck"] and "in.resume" not in off.deck.files
    assert off.deck.manifest.checkpoints is None


def _kill_half_way(out, at_step: int, engine: str = "liggghts", scene=PACK):
    """`demdeck run` of the scene, its engine killed with SIGKILL (a preemption) once the averages file
    has a row at `at_step` (past a checkpoint)."""
    proc = subprocess.Popen([*DEMDECK, "run", str(scene), "--engine", engine, "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)

    def far_enough():
        try:
            rows = (out / "post/wall_forces.txt").read_text().split("\n")[:-1]
            return int(rows[-1].split()[0]) >= at_step and json.loads((out / ".running.json").read_text())["pid"]
        except (OSError, ValueError, IndexError, KeyError):
            return None

    pid = wait_for(far_enough, 300, f"the averages file to reach step {at_step}")
    os.kill(pid, signal.SIGKILL)
    proc.communicate(timeout=120)
    return proc.returncode


@pytest.mark.engine
@pytest.mark.parametrize("engine, at_step", [
    pytest.param("liggghts", 36000, marks=requires_liggghts),   # half-way, the platen still approaching
    ("lammps", 56000),   # the pack jammed at 2000 psi (killed in the approach: see the module's docstring)
])
def test_killed_run_resumes_and_agrees_with_an_uninterrupted_one(tmp_path, engine, at_step):
    full = tmp_path / "full"
    run_cli("run", PACK, "--engine", engine, "--out", full, "--quiet", check=True)
    killed = tmp_path / "killed"
    assert _kill_half_way(killed, at_step, engine) != 0
    last = int((killed / "post/wall_forces.txt").read_text().split("\n")[-2].split()[0])

    status = run_cli("status", killed).stdout
    ck = latest_checkpoint(killed)
    assert ck is not None and ck.step % DEFAULT_RESTART_EVERY_STEPS == 0 and ck.step < last
    assert f"interrupted at step {last} of" in status
    assert f"resumable from the checkpoint at step {ck.step}" in status

    # a checkpoint cut while it was written is never the one resumed from: a copy of the killed run
    # whose newer checkpoint is cut falls back to the older, whole one
    probe = tmp_path / "probe"
    shutil.copytree(killed, probe)
    (probe / ck.file).write_bytes((probe / ck.file).read_bytes()[:20])
    older = latest_checkpoint(probe)
    assert older is not None and older.file == ck.other and older.step == ck.step - DEFAULT_RESTART_EVERY_STEPS
    header = _header if engine == "liggghts" else _lammps_header
    (probe / ck.other).write_bytes(header(ck.step + DEFAULT_RESTART_EVERY_STEPS))  # being written at the kill
    assert latest_checkpoint(probe) is None

    with open(killed / "post/wall_forces.txt", "ab") as fh:  # a row cut mid-write (demdeck killed too)
        fh.write(f"{last + 500} 1.5 2".encode())
    proc = run_cli("run", "--resume", killed, "--quiet")
    assert proc.returncode == 0, proc.stderr
    result = json.loads((killed / "result.json").read_text())
    assert result["status"] == "completed" and result["tables"]["complete"]
    assert json.loads((killed / "resume.json").read_text())["parts"][0]["until_step"] == ck.step
    assert run_cli("status", killed).stdout.split(": ", 1)[1].startswith("completed")

    a, b = pd.read_csv(full / "stress.csv"), pd.read_csv(killed / "stress.csv")
    assert not b.duplicated(["step", "wall"]).any()
    assert list(a["step"]) == list(b["step"]) and list(a["wall"]) == list(b["wall"])  # no step missing
    before = a["step"] <= ck.step  # the part before the checkpoint is the killed run's own rows
    pd.testing.assert_series_equal(a.loc[before, "mean_normal_stress_pa"], b.loc[before, "mean_normal_stress_pa"])
    ra, rb = pd.read_csv(full / "response.csv"), pd.read_csv(killed / "response.csv")
    assert list(ra["stage"]) == list(rb["stage"]) and list(ra["step"]) == list(rb["step"])
    # the pack (5 grains high) has no core box: the whole cell's porosity, which follows the gap of a trajectory
    # that parts from the uninterrupted one at round-off after the kill (LIGGGHTS: 0.0070 at 2000 psi)
    assert (ra["porosity"] - rb["porosity"]).abs().max() < 0.01
    # each trajectory holds its stress to about the servo's settle tolerance (0.5 %) of the target, so the two
    # can differ by twice that (LIGGGHTS with the sourced quartz: 0.0050 at 4000 psi)
    assert ((ra["held_stress_pa"] - rb["held_stress_pa"]) / ra["held_stress_pa"]).abs().max() < 0.01


def _counts(rows: pd.DataFrame, stage: dict) -> list[tuple[int, int]]:
    """(step, count) after each check of a settling stage's loop, from the averages alone: the deck's
    rule (|force / target - 1| <= tolerance after every chunk, counted in a row), written again here."""
    loop, ok, out = stage["settle_loop"], 0, []
    column = rows.columns[loop["column"]]   # rows: step, then the averaged values in the deck's order
    for step, value in zip(rows["step"], rows[column]):
        if step > stage["first_step"] and step % loop["every"] == 0:
            ok = ok + 1 if abs(value / loop["force"] - 1) <= stage["settle_tolerance"] else 0
            out.append((int(step), ok))
    return out


@pytest.mark.engine
@pytest.mark.parametrize("engine, where", [   # killed in load_2000psi's settle loop, or in its plateau
    pytest.param("liggghts", "settling", marks=requires_liggghts),
    pytest.param("liggghts", "plateau", marks=requires_liggghts),
    ("lammps", "settling"),
])
def test_a_settling_stage_resumes_with_its_loop_cap_and_count(tmp_path, engine, where):
    """A kill inside a settling stage: the resume goes on with the loop's own cap and its count of settled
    checks in a row (a settled stage: the rest of its plateau), not a fresh loop from the checkpoint."""
    from demdeck.rundir.manifest import load_manifest
    from demdeck.run.resume import prepare_resume
    from demdeck.rundir.averages import joined_averages
    from demdeck.rundir.markers import real_stages, stage_ends

    full = tmp_path / "full"
    run_cli("run", SETTLING, "--engine", engine, "--out", full, "--quiet", check=True)
    m = load_manifest(full)
    planned = {s.name: s.model_dump() for s in m.stages}
    marks = stage_ends(full)
    start, plateau = marks.ends["fill"], marks.plateau_from["load_2000psi"]
    # the kill half-way through the loop or the plateau, read off the uninterrupted run: the killed run is the
    # same trajectory up to its kill (a fixed step would move with every change of the time step)
    at_step = (start + plateau) // 2 if where == "settling" else (plateau + marks.ends["load_2000psi"]) // 2
    assert start < at_step - 2000 and (plateau < at_step) == (where == "plateau"), (start, plateau, at_step)

    killed = tmp_path / "killed"
    assert _kill_half_way(killed, at_step, engine, scene=SETTLING) != 0
    ck = latest_checkpoint(killed)
    point = prepare_resume(killed)
    stage = {**planned["load_2000psi"], "first_step": start}
    if ck.step < plateau:   # still settling: the uninterrupted run's count at the checkpoint, and its cap
        count = dict(_counts(joined_averages(full, m), stage))[ck.step]
        assert point["vars"]["settling"] == "1" and point["stage"] == "load_2000psi"
        assert int(point["vars"]["stage_cap"]) == start + stage["settle_loop"]["loop_steps"]
        assert int(point["vars"]["stage_ok"]) == count
    else:                   # settled: the rest of the plateau
        assert point["vars"]["settling"] == "0" and point["stage_end"] == plateau + stage["plateau_steps"]

    proc = run_cli("run", "--resume", killed, "--quiet")
    assert proc.returncode == 0, proc.stderr
    resumed = real_stages(list(planned.values()), stage_ends(killed))
    s2000 = next(s for s in resumed if s["name"] == "load_2000psi")
    again = stage_ends(killed).plateau_from["load_2000psi"]
    # the plateau starts where the deck's rule, run over the joined averages, first reaches its count
    chunks = stage["settle_loop"]["chunks"]
    assert again == next(step for step, ok in _counts(joined_averages(killed, m), stage) if ok >= chunks)
    assert s2000["last_step"] == again + stage["plateau_steps"]
    if ck.step >= plateau:
        assert again == plateau and s2000["last_step"] == marks.ends["load_2000psi"]


@requires_liggghts
@pytest.mark.engine
def test_a_sweep_case_killed_with_its_worker_resumes_from_its_checkpoint(tmp_path):
    from demdeck.sweep.state import case_states

    from conftest import sweep_proc, write_study

    study = write_study(tmp_path, f'name = "resume"\nbase = "{PACK}"\n[sweep]\n"insertion.seed" = [29]\n')
    out = tmp_path / "sweep"
    proc = sweep_proc(study, out, "--jobs", "1")

    def past_a_checkpoint():
        for rec_path in (out / ".running").glob("*.json") if (out / ".running").is_dir() else []:
            try:
                rec = json.loads(rec_path.read_text())
                rows = (out / "cases" / rec_path.stem / "post/wall_forces.txt").read_text().split("\n")[:-1]
                if int(rows[-1].split()[0]) >= 2 * DEFAULT_RESTART_EVERY_STEPS + 1000:
                    return rec
            except (OSError, ValueError, IndexError):
                continue
        return None

    rec = wait_for(past_a_checkpoint, 300, "the case to pass a checkpoint")
    os.kill(rec["pid"], signal.SIGKILL)  # the worker; the pool kills its engine and runs the case again
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    (state,) = case_states(out).values()
    assert state.outcome["resumed_from_step"] >= DEFAULT_RESTART_EVERY_STEPS, state.outcome
    assert state.state in ("done", "unsettled") and state.outcome["status"] == "completed"
    case = out / "cases" / rec["case_id"]
    table = pd.read_csv(case / "stress.csv")
    assert not table.duplicated(["step", "wall"]).any()
    assert json.loads((case / "result.json").read_text())["tables"]["complete"]


def test_what_stopped_a_run_from_outside_is_resumed_and_its_own_failure_is_not():
    from demdeck.run.status import stopped_from_outside

    # the reasons the runners write (run/salvage.py, engines/lammps/runner.py, run/process.py)
    assert stopped_from_outside("failed", "LIGGGHTS was killed by SIGKILL at step 36500 of 77471")
    assert stopped_from_outside("failed", "LIGGGHTS caught SIGTERM/SIGINT and stopped early at step 9000 of "
                                          "77471 (it then writes a forced restart file and exits with code 0)")
    assert stopped_from_outside("failed", "the LAMMPS child process was killed by SIGTERM (an engine crash)")
    assert stopped_from_outside("timeout", "stopped after the timeout of 60 s")
    assert stopped_from_outside("interrupted", "interrupted by the user (Ctrl-C)")
    assert not stopped_from_outside("failed", "ERROR: Lost atoms: original 272 current 270 (in.deck line 80)")
    assert not stopped_from_outside("completed", None)


@requires_liggghts
@pytest.mark.engine
def test_a_run_stopped_by_sigterm_as_slurm_preempts_is_resumable(tmp_path):
    """Slurm preempts and requeues with SIGTERM, which LIGGGHTS catches: it stops early and exits 0. The
    requeued sweep task must resume that case from its checkpoint, not run it again from step 0."""
    from demdeck.engines.prepare import prepare as prepare_scene
    from demdeck.run.status import resumable_case

    out = tmp_path / "run"
    proc = subprocess.Popen([*DEMDECK, "run", str(PACK), "--out", str(out), "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)

    def past_a_checkpoint():
        try:
            rows = (out / "post/wall_forces.txt").read_text().split("\n")[:-1]
            return int(rows[-1].split()[0]) >= 12000 and json.loads((out / ".running.json").read_text())["pid"]
        except (OSError, ValueError, IndexError, KeyError):
            return None

    os.kill(wait_for(past_a_checkpoint, 300, "the averages file to pass a checkpoint"), signal.SIGTERM)
    proc.communicate(timeout=120)
    result = json.loads((out / "result.json").read_text())
    assert result["status"] == "failed" and "SIGTERM" in result["reason"], result
    assert resumable_case(out, prepare_scene(load_scene(PACK, []), "liggghts").scene_id)
    assert "resumable from the checkpoint" in run_cli("status", out).stdout


@requires_liggghts
@pytest.mark.engine
def test_a_run_with_a_time_step_per_phase_resumes_on_its_stages_step(tmp_path):
    """timestep.per_phase: a run killed in its first loading stage's settle loop (after the approach, on the
    stage's step) resumes on that stage's step, says so in its own marker, and its time_s goes on from the
    killed part's, as the uninterrupted run's does."""
    from demdeck.rundir.markers import stage_ends
    from demdeck.rundir.manifest import load_manifest

    scene = tmp_path / "per_phase.toml"
    scene.write_text(SETTLING.read_text().replace("rayleigh_fraction = 0.2\n",
                                                  "rayleigh_fraction = 0.2\nper_phase = true\n"))
    full = tmp_path / "full"
    run_cli("run", scene, "--out", full, "--quiet", check=True)
    phases = load_manifest(full).phase_dt_s
    marks = stage_ends(full)
    approach = marks.timesteps[1][0]
    assert marks.timesteps[0] == (0, pytest.approx(phases["loose"])) and approach > marks.ends["fill"]
    at_step = (approach + marks.plateau_from["load_2000psi"]) // 2
    assert at_step - approach > 1000   # a checkpoint after the approach and before the kill

    killed = tmp_path / "killed"
    assert _kill_half_way(killed, at_step, scene=scene) != 0
    ck = latest_checkpoint(killed)
    assert ck.step > approach
    proc = run_cli("run", "--resume", killed, "--quiet")
    assert proc.returncode == 0, proc.stderr
    again = stage_ends(killed).timesteps
    assert again[:2] == marks.timesteps[:2]                                    # the killed part's own
    assert (ck.step, pytest.approx(phases["load_2000psi"])) in again           # the resume's, at its checkpoint
    assert again[-1] == (pytest.approx(marks.timesteps[-1][0], abs=4000), pytest.approx(phases["load_4000psi"]))
    a, b = pd.read_csv(full / "stress.csv"), pd.read_csv(killed / "stress.csv")
    before = a["step"] <= ck.step
    pd.testing.assert_series_equal(a.loc[before, "time_s"], b.loc[before, "time_s"])
    upper = b[b["wall"] == "upper"]
    steps, times = upper["step"].to_numpy(), upper["time_s"].to_numpy()
    rate = (times[1:] - times[:-1]) / (steps[1:] - steps[:-1])
    assert rate.min() > 0 and rate.max() == pytest.approx(phases["loose"], rel=1e-6)
    assert rate[steps[1:] > again[-1][0]] == pytest.approx(phases["load_4000psi"], rel=1e-6)
