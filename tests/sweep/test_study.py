"""Studies: expansion of sweep axes and case lists into scenes; real sweeps that resume after SIGKILL of
the driver, isolate a failing case, run nothing when finished, and report their status."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from demdeck.sweep.state import CASE_JSON, case_states, read_study_dir
from demdeck.errors import StudyError
from demdeck.sweep.studyfile import apply_setting, is_study_file, load_study

from conftest import SHORT, SMOKE, STUDIES, TINY, engines_in, requires_liggghts, run_cli, sweep_proc, wait_for, write_study


# ---------------------------------------------------------------- expansion (no engine)
def test_shipped_sweeps_expand():
    smoke = load_study(STUDIES / "smoke_sweep.toml")
    assert len(smoke.cases) == 6
    prop = load_study(STUDIES / "proppant_sweep.toml")
    assert len(prop.cases) == 9
    assert {c.scene["material"]["proppant"] for c in prop.cases} == {"silica_sand", "resin_coated", "ceramic"}
    assert {c.scene["particles"]["diameters_m"][0] for c in prop.cases} == {0.0003, 0.0004, 0.0005}
    # the base's 30/70 blend fractions are dropped for single-diameter cases
    assert all(c.scene["particles"]["fractions"] is None for c in prop.cases)
    for p in (STUDIES / "smoke_sweep.toml", STUDIES / "proppant_sweep.toml"):
        assert is_study_file(p)
    assert not is_study_file(SMOKE)


def test_axes_select_list_elements_as_set_does(tmp_path):
    p = write_study(tmp_path, TINY + """
[sweep]
"stages[load].closure_stress_psi" = [1000, 3000]
""")
    cases = load_study(p).cases
    assert [[s.get("closure_stress_psi") for s in c.scene["stages"] if s["name"] == "load"] for c in cases] == \
        [[1000], [3000]]
    bad = write_study(tmp_path, TINY + """
[sweep]
"stages[nosuch].steps" = [10]
""", "bad.toml")
    with pytest.raises(StudyError, match="no element named 'nosuch'"):
        load_study(bad)


def test_product_ids_params_and_explicit_cases(tmp_path):
    p = write_study(tmp_path, TINY + """
[sweep]
"material.proppant" = ["silica_sand", "ceramic"]
"timestep.rayleigh_fraction" = [0.1, 0.2]
[[cases]]
"material.proppant" = "resin_coated"
timeout_s = 5
[[cases]]
"material.proppant" = "silica_sand"        # the same scene as a product case: one case
"timestep.rayleigh_fraction" = 0.1
""")
    study = load_study(p)
    assert len(study.cases) == 5
    ids = [c.case_id for c in study.cases]
    assert len(set(ids)) == 5 and all(i.endswith("-liggghts") for i in ids)
    first = study.cases[0]
    assert first.params == {"material.proppant": "silica_sand", "timestep.rayleigh_fraction": 0.1}
    assert first.scene["timestep"]["rayleigh_fraction"] == 0.1
    assert study.cases[-1].params == {"material.proppant": "resin_coated"}
    assert study.cases[-1].timeout_s == 5.0 and first.timeout_s is None
    # ids are the scene ids: independent of the study that produced them
    again = load_study(write_study(tmp_path, TINY + '[sweep]\n"material.proppant" = ["silica_sand"]\n'
                                   '"timestep.rayleigh_fraction" = [0.1]\n', "other.toml"))
    assert again.cases[0].case_id == first.case_id


def test_engine_axis_and_timestep_one_of(tmp_path):
    p = write_study(tmp_path, TINY + """
[scene.timestep]
dt_s = 1e-8
[sweep]
engine = ["liggghts", "lammps"]
"timestep.rayleigh_fraction" = [0.2]
""")
    study = load_study(p)
    assert [c.engine for c in study.cases] == ["liggghts", "lammps"]
    assert study.cases[0].scene_id == study.cases[1].scene_id
    assert study.cases[0].case_id != study.cases[1].case_id
    # setting rayleigh_fraction dropped the base's dt_s (a one-of group)
    assert study.cases[0].scene["timestep"] == {"rayleigh_fraction": 0.2, "dt_s": None}


def test_apply_setting_rules():
    data = {"particles": {"diameters_m": [1e-4, 2e-4], "fractions": [0.5, 0.5]},
            "insertion": {"volume_fraction": 0.3, "seed": 5}}
    apply_setting(data, ["particles", "diameters_m"], [3e-4])
    assert data["particles"] == {"diameters_m": [3e-4]}
    apply_setting(data, ["insertion", "count"], 10)
    assert data["insertion"] == {"count": 10, "seed": 5}
    # a member the same case sets explicitly is kept
    data = {"particles": {"diameters_m": [1e-4], "fractions": [1.0]}}
    apply_setting(data, ["particles", "diameters_m"], [2e-4], {("particles", "fractions")})
    assert data["particles"]["fractions"] == [1.0]


@pytest.mark.parametrize("body,match", [
    ('base = "{smoke}"\n', "no \\[sweep\\] table"),
    ('base = "{smoke}"\nsweeps = 1\n[sweep]\n', "'sweeps' is not a known field"),
    ('base = "{smoke}"\n[sweep]\n"material.proppant" = "ceramic"\n', "non-empty list"),
    ('base = "{smoke}"\n[sweep]\nmaterial.proppant = ["ceramic"]\n', "quote dotted axis names"),
    ('base = "{smoke}"\n[sweep]\n"material.proppant" = ["ceramic", "granite"]\n', "case 2 .*granite"),
    ('base = "{smoke}"\n[sweep]\n"timestep.rayleigh_fraction" = [0.2, 1.5]\n', "case 2 .*rayleigh_fraction"),
    ('base = "{smoke}"\n[sweep]\nengine = ["liggghts", "abaqus"]\n', "engine must be one of"),
    ('[sweep]\n"material.proppant" = ["ceramic"]\n', "needs a base scene"),
    ('base = "nowhere.toml"\n[sweep]\n', "does not exist"),
])
def test_bad_studies_are_refused_in_one_sentence(tmp_path, body, match):
    p = write_study(tmp_path, body.format(smoke=SMOKE))
    with pytest.raises(StudyError, match=match):
        load_study(p)


def test_cli_refuses_a_scene_as_study(tmp_path):
    proc = run_cli("sweep", SMOKE, "--out", tmp_path / "x")
    assert proc.returncode == 2
    assert "is a scene, not a study" in proc.stderr and "Traceback" not in proc.stderr


def test_dry_run_lists_cases(tmp_path):
    proc = run_cli("sweep", STUDIES / "smoke_sweep.toml", "--out", tmp_path / "x", "--dry-run", check=True)
    assert proc.stdout.count("-liggghts") == 6 and "predicted" in proc.stdout
    assert not (tmp_path / "x").exists()


def _outcomes(out: Path) -> dict[str, dict]:
    res = {}
    for p in (out / "cases").glob(f"*/{CASE_JSON}"):
        res[p.parent.name] = json.loads(p.read_text())
    return res


@requires_liggghts
@pytest.mark.engine
def test_resume_after_sigkill_of_the_driver(tmp_path):
    # the load runs its whole duration (until = "duration"), a few seconds a case: long enough that the cases
    # running when the driver is killed are still half-written on a fast machine (a settling stage ended in
    # about a second, and on an idle machine both running cases could finish between the look and the kill)
    study = write_study(tmp_path, TINY + '[sweep]\n"insertion.seed" = [11, 13, 17, 19]\n'
                                         '"stages[load].until" = ["duration"]\n"stages[load].duration_s" = [0.008]\n')
    def two_done_and_two_running(out):
        done = [k for k, v in _outcomes(out).items() if v["state"] == "done"]
        running = [p for p in (out / ".running").glob("*.json")] if (out / ".running").is_dir() else []
        started = [p for p in running if (out / "cases" / p.stem / "outputs.json").exists()
                   and json.loads(p.read_text()).get("children")]
        return len(done) >= 2 and started and (done, [p.stem for p in started])

    # the scenario needs a kill that lands while a case is half-written; on a loaded machine a running case can
    # be in its last milliseconds when seen (its tables being written) and finish before the kill lands, and
    # then the kill interrupted nothing: that attempt is not the scenario, so it is run again (at most 3 times)
    for attempt in range(3):
        out = tmp_path / f"sweep{attempt}"
        proc = sweep_proc(study, out, "--jobs", "2")
        done, half = wait_for(lambda: two_done_and_two_running(out), 90, "2 finished cases and a running one")
        before = {k: v for k, v in _outcomes(out).items() if k in done}
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        proc.stdout.close()
        proc.stderr.close()
        # workers die with the driver and take their engines with them
        wait_for(lambda: not engines_in(out) and all(s.state != "running" for s in case_states(out).values()),
                 15, "the workers and engines of the killed sweep to die")
        states = case_states(out)
        done_now = {k for k, s in states.items() if s.state == "done"}
        # nothing finished is lost; a case may also have finished between the snapshot and the kill
        assert set(done) <= done_now, {k: (s.state, s.detail) for k, s in states.items()}
        interrupted = [h for h in half if h not in done_now]
        if interrupted:
            break
    assert interrupted, "in 3 attempts every running case finished before the kill landed; nothing was half-written"
    for h in interrupted:
        assert states[h].state == "pending" and states[h].detail == "interrupted", (states[h].state, states[h].detail)
        assert not (out / "cases" / h / CASE_JSON).exists()

    proc = run_cli("sweep", study, "--out", out, "--no-progress", check=True)
    after = _outcomes(out)
    assert set(after) == set(states) and all(v["state"] == "done" for v in after.values())
    for k, v in before.items():  # no finished case was run again
        assert after[k] == v
    for h in interrupted:  # the half-written ones ran again (a case of `half` may have finished before the kill)
        assert after[h]["state"] == "done" and after[h]["started"] > max(v["finished"] for v in before.values())
        result = json.loads((out / "cases" / h / "result.json").read_text())
        assert result["status"] == "completed" and result["steps_completed"] == max(result["stage_ends"].values())
    assert f"ran {len(states) - len(done)} " in proc.stderr

    # a finished sweep runs nothing: no file of any case changes, and it takes well under 2 s
    stamps = {p: p.stat().st_mtime_ns for p in (out / "cases").rglob("*") if p.is_file()}
    t0 = time.monotonic()
    proc = run_cli("sweep", study, "--out", out, "--no-progress", check=True)
    assert time.monotonic() - t0 < 5
    assert "ran 0 " in proc.stderr and "4 done" in proc.stderr
    assert stamps == {p: p.stat().st_mtime_ns for p in (out / "cases").rglob("*") if p.is_file()}

    # status lists every case as done
    proc = run_cli("status", out, check=True)
    assert proc.stdout.count(" done ") == 4
    assert "4 done, 0 failed, 0 running, 0 pending" in proc.stdout


@requires_liggghts
@pytest.mark.engine
def test_failing_case_is_isolated_and_recorded(tmp_path):
    study = write_study(tmp_path, SHORT + """
[sweep]
"insertion.seed" = [11, 13]
[[cases]]
"insertion.seed" = 23
timeout_s = 0.3
""")
    out = tmp_path / "sweep"
    proc = run_cli("sweep", study, "--out", out, "--jobs", "2", "--no-progress")
    assert proc.returncode == 6, proc.stderr
    assert "1 of 3 cases failed" in proc.stderr and "Traceback" not in proc.stderr
    data = read_study_dir(out)
    failed_id = data["cases"][2]["case_id"]
    outcomes = _outcomes(out)
    assert outcomes[failed_id]["state"] == "failed"
    assert "timeout" in outcomes[failed_id]["reason"]
    assert json.loads((out / "cases" / failed_id / "result.json").read_text())["status"] == "timeout"
    others = [c["case_id"] for c in data["cases"][:2]]
    assert all(outcomes[c]["state"] == "done" for c in others)

    status = run_cli("status", out, "--json", check=True)
    st = json.loads(status.stdout)
    assert st["counts"] == {"done": 2, "failed": 1, "running": 0, "pending": 0}
    row = next(c for c in st["cases"] if c["case_id"] == failed_id)
    assert "timeout" in row["detail"] and row["params"] == {"insertion.seed": 23}
    text = run_cli("status", out, check=True).stdout
    assert failed_id in text and "failed" in text and "stopped after the timeout" in text

    # a plain re-run leaves the failure alone; --retry-failed (with a real time limit) runs only it
    proc = run_cli("sweep", study, "--out", out, "--no-progress")
    assert proc.returncode == 6 and "ran 0 " in proc.stderr
    done_before = {c: outcomes[c] for c in others}
    proc = run_cli("sweep", study, "--out", out, "--no-progress", "--retry-failed", "--timeout", "120", check=True)
    assert "ran 1 " in proc.stderr
    after = _outcomes(out)
    assert after[failed_id]["state"] == "done"
    assert {c: after[c] for c in others} == done_before


def test_status_of_a_non_study(tmp_path):
    proc = run_cli("status", tmp_path)
    assert proc.returncode == 2 and "not a study directory" in proc.stderr


def test_states_from_files(tmp_path):
    """States come from the files alone: case.json, and .running records naming live or dead pids."""
    from demdeck.run.liveness import proc_start_time
    from demdeck.sweep.state import RUNNING_DIR

    ids = ["a-liggghts", "b-liggghts", "c-liggghts", "d-liggghts", "e-liggghts"]
    (tmp_path / "study.json").write_text(json.dumps({"name": "t", "cases": [{"case_id": i} for i in ids]}))
    for i, state in (("a-liggghts", "done"), ("b-liggghts", "failed")):
        (tmp_path / "cases" / i).mkdir(parents=True)
        (tmp_path / "cases" / i / CASE_JSON).write_text(json.dumps({"state": state, "reason": "why"}))
    (tmp_path / RUNNING_DIR).mkdir()
    me = os.getpid()
    (tmp_path / RUNNING_DIR / "c-liggghts.json").write_text(json.dumps(
        {"pid": me, "pid_start": proc_start_time(me), "host": os.uname().nodename, "executor": "local"}))
    (tmp_path / RUNNING_DIR / "d-liggghts.json").write_text(json.dumps(
        {"pid": me, "pid_start": 1, "host": os.uname().nodename, "executor": "local"}))  # a recycled pid
    (tmp_path / "cases" / "d-liggghts").mkdir()
    st = case_states(tmp_path)
    assert [st[i].state for i in ids] == ["done", "failed", "running", "pending", "pending"]
    assert st["b-liggghts"].detail == "why" and st["d-liggghts"].detail == "interrupted"
