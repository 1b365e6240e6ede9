"""Faults, with the real LIGGGHTS on the smoke scene (2 s a run): the engine killed mid-run, stopped by
SIGTERM (it then exits 0), a full disk (a small tmpfs, when this user may mount one) and a file-size
limit (RLIMIT_FSIZE), dumps deleted or truncated while they are parsed, and writes interrupted.

Each ends with the run marked failed and why (result.json `status`, `reason`, `complete: false`),
partial tables kept and marked incomplete (result.json `tables.complete: false`), and every row they
hold equal to the same row of an undisturbed run: nothing finished lost, nothing wrong.
`bench/reliability.py` runs `FAULTS` and counts them.
"""

from __future__ import annotations

import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from demdeck import cost, engines
from demdeck.engines.prepare import prepare
from demdeck.rundir.manifest import load_manifest
from demdeck.errors import ParseError, SceneError
from demdeck.fsutil import write_json_atomic
from demdeck.engines.liggghts.runner import LiggghtsRunner
from demdeck.run.process import diagnose
from demdeck.rundir.handle import RunDir
from demdeck.rundir.result import record_tables, write_run_dir
from demdeck.run.salvage import salvage
from demdeck.scene.load import load_scene
from demdeck.products.tables import read_stress_table, stress_table, write_tables

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "studies" / "smoke.toml"
DATA = ROOT / "tests" / "data"
DEMDECK = [sys.executable, "-m", "demdeck.cli"]
HAVE_LIGGGHTS = shutil.which("liggghts") is not None or Path("/usr/bin/liggghts").exists()
engine = pytest.mark.skipif(not HAVE_LIGGGHTS, reason="LIGGGHTS is not installed")


# ---------------------------------------------------------------- helpers
def engine_pids(run_dir: Path) -> list[int]:
    """LIGGGHTS processes working in `run_dir` (from /proc: cwd and command line)."""
    out = []
    want = str(Path(run_dir).resolve())
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            if os.readlink(p / "cwd") == want and b"liggghts" in (p / "cmdline").read_bytes():
                out.append(int(p.name))
        except OSError:
            continue
    return out


def start_run(out: Path, *extra: str, env=None, preexec_fn=None) -> subprocess.Popen:
    return subprocess.Popen([*DEMDECK, "run", str(SMOKE), "--out", str(out), "--quiet", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                            env=env, preexec_fn=preexec_fn, text=True)


def wait_for(cond, timeout: float = 60.0, every: float = 0.02) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return True
        time.sleep(every)
    return False


def signal_mid_run(out: Path, sig: int, after: str = "post/mesh_lower_20000.vtk") -> subprocess.CompletedProcess:
    """`demdeck run` the smoke scene, send `sig` to the engine once `after` exists, wait for demdeck."""
    proc = start_run(out)
    assert wait_for(lambda: (out / after).exists()), "the run never got going"
    pids = engine_pids(out)
    assert pids, "no LIGGGHTS process found"
    for pid in pids:
        os.kill(pid, sig)
    stdout, stderr = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def result_of(out: Path) -> dict:
    return json.loads((out / "result.json").read_text())


def salvaged_steps(out: Path) -> set[int]:
    """Steps of the dumps the runner set aside after the run (cut by the kill)."""
    steps = set()
    for s in result_of(out).get("salvaged", []):
        stem = Path(s["file"]).stem
        if stem.rsplit("_", 1)[-1].isdigit():
            steps.add(int(stem.rsplit("_", 1)[-1]))
    return steps


def assert_rows_match_reference(partial: pd.DataFrame, reference: pd.DataFrame, missing_ok=False) -> None:
    """Every row of a partial table equals the same (step, wall) row of the undisturbed run. A value may
    also be missing (NaN), never different: with `missing_ok` True anywhere (dumps a full disk never let
    the engine write), or in the rows of the steps `missing_ok` lists (dumps the kill cut, set aside) and
    of the partial table's last step (a kill between two walls' dumps of one step leaves one written and
    the other never begun: nothing to set aside; seen once in CI, mesh_lower_20000.vtk without its upper)."""
    assert len(partial) > 0
    key = ["step", "wall"]
    ref = reference.set_index(key)
    got = partial.set_index(key)
    assert got.index.isin(ref.index).all(), "the partial table has rows the undisturbed run does not"
    ref = ref.loc[got.index]
    for col in got.columns:
        a, b = got[col], ref[col]
        if pd.api.types.is_float_dtype(a):
            x, y = a.to_numpy(), b.to_numpy()
            if isinstance(missing_ok, bool):
                may_miss = np.full(len(x), missing_ok)
            else:
                steps = got.index.get_level_values("step")
                may_miss = steps.isin([*missing_ok, steps.max()])
            same = (x == y) | (np.isnan(x) & np.isnan(y)) | (may_miss & np.isnan(x))
            assert same.all(), (col, got.index[~same][:5].tolist())
        else:
            assert (a.fillna("") == b.fillna("")).all(), col


def reference_run(out: Path) -> tuple[Path, pd.DataFrame]:
    """The undisturbed smoke run (serial LIGGGHTS is deterministic: every run gives the same rows)."""
    proc = subprocess.run([*DEMDECK, "run", str(SMOKE), "--out", str(out), "--quiet"], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    r = result_of(out)
    assert r["status"] == "completed" and r["complete"] and r["tables"]["complete"]
    return out, read_stress_table(out / "stress.parquet")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    if not HAVE_LIGGGHTS:
        pytest.skip("LIGGGHTS is not installed")
    return reference_run(tmp_path_factory.mktemp("faults") / "reference")


# ---------------------------------------------------------------- engine killed, stopped, starved
@engine
def test_engine_sigkilled_mid_run(tmp_path, reference):
    sigkill_case(tmp_path, reference)


def sigkill_case(tmp_path: Path, reference, after: str = "post/mesh_lower_20000.vtk") -> None:
    out = tmp_path / "run"
    proc = signal_mid_run(out, signal.SIGKILL, after)
    assert proc.returncode == 6, proc.stderr  # EngineFailed
    r = result_of(out)
    assert r["status"] == "failed" and r["complete"] is False
    # where it stopped, against the predicted steps with the caps beside them (issue 27.6)
    assert "SIGKILL" in r["reason"] and re.search(rf"of ~\d+ predicted \(caps {r['total_steps']}\)|of {r['total_steps']}",
                                                  r["reason"]), r["reason"]
    assert 0 < r["steps_completed"] < r["total_steps"]
    assert r["tables"]["written"] and r["tables"]["complete"] is False
    partial = read_stress_table(out / "stress.parquet")
    assert_rows_match_reference(partial, reference[1], salvaged_steps(out))
    assert engine_pids(out) == []


@engine
def test_engine_sigterm_exits_0_but_the_run_is_failed(tmp_path, reference):
    """LIGGGHTS catches SIGTERM (what Slurm sends), writes restart_forced_<pid>.data, prints the *requested*
    step count in 'Loop time of' and exits with status 0: only the steps tell."""
    sigterm_case(tmp_path, reference)


def sigterm_case(tmp_path: Path, reference, after: str = "post/mesh_lower_20000.vtk") -> None:
    out = tmp_path / "run"
    proc = signal_mid_run(out, signal.SIGTERM, after)
    assert proc.returncode == 6, (proc.returncode, proc.stderr)
    r = result_of(out)
    assert r["status"] == "failed" and not r["complete"]
    assert "stopped early" in r["reason"] and "SIGTERM" in r["reason"], r["reason"]
    assert not list(out.glob("restart_forced_*.data"))  # removed, and recorded
    # LIGGGHTS writes restart_forced_<pid>.data when the signal lands inside a `run`; a settling stage runs
    # in chunks, and a signal that lands between two of them can end the deck without the file: then the
    # screen's "SIGINT/SIGTERM caught" line is what tells (the reason names SIGTERM either way, above)
    if r["leftovers"]:
        assert r["leftovers"][0]["file"].startswith("restart_forced_liggghts_")
        assert r["leftovers"][0]["bytes"] > 0
    else:
        assert "SIGINT/SIGTERM caught" in (out / "screen.txt").read_text()
    from demdeck.parsers import read_log
    log = read_log(out / "log.liggghts", allow_truncated=True)
    # the log stops short of the deck's steps; its last block reads as cut only when the signal landed
    # inside a chunk's steps (one landing on a chunk's last step or between chunks leaves every block whole:
    # seen once in CI, and the reason why result.json, not the log, is what says "stopped early")
    assert max(run.last_step for run in log.runs) < r["total_steps"]
    assert_rows_match_reference(read_stress_table(out / "stress.parquet"), reference[1], salvaged_steps(out))
    assert r["tables"]["complete"] is False


def _can_mount_tmpfs(where: Path) -> bool:
    if not hasattr(os, "geteuid") or os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    where.mkdir(parents=True, exist_ok=True)
    ok = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(where)],
                        capture_output=True).returncode == 0
    if ok:
        subprocess.run(["umount", str(where)], capture_output=True)
    return ok


def full_disk_run(tmp_path: Path, *extra: str) -> tuple[Path, dict, pd.DataFrame | None]:
    """The smoke run (with `extra` arguments) on a 160 kB tmpfs: its run directory and result.json, after
    checking what every full-disk run must show (failed with the reason, not complete, reserve gone)."""
    mnt = tmp_path / "mnt"
    if not _can_mount_tmpfs(mnt):
        pytest.skip("cannot mount a tmpfs here (needs root); test_file_size_limit covers the limit")
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=160k", "tmpfs", str(mnt)], check=True)
    try:
        out = mnt / "run"
        proc = start_run(out, *extra)
        _, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 6, stderr
        r = result_of(out)
        assert r["status"] == "failed" and not r["complete"]
        assert "No space left" in r["reason"] or "disk" in r["reason"], r["reason"]
        assert not (out / ".demdeck-reserve").exists()
        tables = read_stress_table(out / "stress.parquet") if r["tables"]["written"] else None
        return out, r, tables
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


@engine
def test_disk_fills_up(tmp_path, reference):
    """A 160 kB tmpfs: the smoke run writes about 235 kB. LIGGGHTS itself runs on regardless (it leaves
    empty dumps behind): the runner sees the full disk, fails the run, sets the empty dumps aside and
    keeps the intact part of the table, marked incomplete."""
    _, r, table = full_disk_run(tmp_path)
    if table is not None:
        assert not r["tables"]["complete"]
        assert_rows_match_reference(table, reference[1], missing_ok=True)
    assert r["salvaged"]


@pytest.mark.engine
def test_disk_fills_up_under_lammps(tmp_path):
    """The same on the LAMMPS backend: its trajectory dumps fill the disk."""
    _, r, table = full_disk_run(tmp_path, "--engine", "lammps", "--set", "outputs.particles_text_every_steps=2000")
    assert table is None or not r["tables"]["complete"]


@engine
def test_file_size_limit(tmp_path, monkeypatch, reference):
    """RLIMIT_FSIZE on the engine only (its log reaches 6 kB mid-run): SIGXFSZ stops it, and says so."""
    file_size_limit_case(tmp_path, monkeypatch, reference)


def file_size_limit_case(tmp_path: Path, monkeypatch, reference, limit: int = 6000) -> None:
    prepared = prepare(load_scene(SMOKE), "liggghts")
    out = write_run_dir(prepared, tmp_path / "run")
    real_popen = subprocess.Popen

    def limited(cmd, *a, **kw):
        if any("liggghts" in str(c) for c in cmd) and "-h" not in cmd:
            kw["preexec_fn"] = lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        return real_popen(cmd, *a, **kw)

    monkeypatch.setattr(subprocess, "Popen", limited)
    # Open MPI's PMIx keeps its shared-memory store in files: under a small RLIMIT_FSIZE it cannot start
    # (exit 1, "PMIX ERROR ... gds_ds21_lock_pthread.c"); its hash store needs no files
    monkeypatch.setenv("PMIX_MCA_gds", "hash")
    res = LiggghtsRunner().run(out, prepared, progress=False)
    monkeypatch.undo()
    assert res.status == "failed" and "file-size limit" in res.reason and "SIGXFSZ" in res.reason, res.reason
    r = result_of(out)
    assert r["complete"] is False and r["reason"] == res.reason
    table = stress_table(out)  # what the salvage left is a consistent partial table
    assert_rows_match_reference(table, reference[1], salvaged_steps(out))


@engine
def test_timeout_kills_the_engine_and_marks_the_run(tmp_path, reference):
    out = tmp_path / "run"
    proc = subprocess.run([*DEMDECK, "run", str(SMOKE), "--out", str(out), "--quiet", "--timeout", "0.8"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 6
    r = result_of(out)
    assert r["status"] == "timeout" and not r["complete"] and "timeout" in r["reason"]
    if r["tables"]["written"]:
        assert_rows_match_reference(read_stress_table(out / "stress.parquet"), reference[1], salvaged_steps(out))
    assert engine_pids(out) == []


@engine
def test_signal_message_inside_a_screen_row(tmp_path, reference):
    """Without line buffering (a plain `liggghts > screen.txt`), LIGGGHTS' "SIGINT/SIGTERM caught" line
    can land inside a thermo row of the screen; read_log rejoins the row: the screen gives the log's rows."""
    from demdeck.parsers import read_log

    # a fixed-length stage: LIGGGHTS' handler stops the current `run`, and a settling stage's loop would
    # go on with its next chunk (demdeck's runner kills the process group instead of signalling it)
    fixed = load_scene(SMOKE, ['stages[load].until="duration"'])
    out = write_run_dir(prepare(fixed, "liggghts"), tmp_path / "run")
    with open(out / "screen.txt", "wb") as screen:
        proc = subprocess.Popen(["liggghts", "-in", "in.deck", "-log", "log.liggghts"], cwd=out, stdout=screen,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        assert wait_for(lambda: (out / "post/mesh_lower_25000.vtk").exists())
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 0  # LIGGGHTS exits 0 after a SIGTERM
    screen, log = read_log(out / "screen.txt"), read_log(out / "log.liggghts")
    assert "caught" in (out / "screen.txt").read_text()
    assert np.array_equal(screen.thermo.to_numpy(), log.thermo.to_numpy())
    assert not screen.finished and not log.finished and not log.runs[-1].complete


def test_diagnose_names_a_full_disk():
    for line in ("ERROR: Cannot open file post/x.vtk: No space left on device",
                 "vtkDataWriter: Ran out of disk space; deleting file(s) already written",
                 "File size limit exceeded (core dumped)", "write error: Disk quota exceeded"):
        assert diagnose(f"step 1\n{line}\n").startswith("the disk filled up"), line


# ---------------------------------------------------------------- dumps damaged while parsed
def _copy_run(tmp_path: Path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(DATA / "liggghts_run", run)
    return run


@pytest.mark.parametrize("how", ["deleted", "truncated", "replaced"])
def test_vtk_dump_changes_while_it_is_parsed(tmp_path, monkeypatch, how):
    """A sweep writing into the same folder changes a binary dump while the series is read: deleted or cut
    just before its one read -> ParseError naming it; replaced just after its read -> the table holds what
    was read (each dump is read once, into memory: there is no window between a check and a second read)."""
    from demdeck.parsers import series
    from demdeck.parsers import vtk as vtk_mod

    run = tmp_path / "bin"
    shutil.copytree(DATA / "vtk_binary", run)
    victim = run / "mesh_upper_bin_40000.vtk"
    other = (run / "mesh_upper_bin_80000.vtk").read_bytes()
    expected = vtk_mod.mesh_stress_series(series("mesh_upper_bin_*.vtk", run), workers=1)
    real = Path.read_bytes

    def racing(self):
        if self == victim and how == "deleted":
            victim.unlink()
        elif self == victim and how == "truncated":
            victim.write_bytes(real(victim)[:400])
        data = real(self)
        if self == victim and how == "replaced":
            victim.write_bytes(other)
        return data

    monkeypatch.setattr(Path, "read_bytes", racing)
    if how == "replaced":
        got = vtk_mod.mesh_stress_series(series("mesh_upper_bin_*.vtk", run), workers=1)
        pd.testing.assert_frame_equal(got, expected)
        return
    with pytest.raises(ParseError) as e:
        vtk_mod.mesh_stress_series(series("mesh_upper_bin_*.vtk", run), workers=1)
    assert e.value.path == str(victim)


@pytest.mark.parametrize("how", ["deleted", "truncated"])
def test_stl_dump_changes_while_it_is_parsed(tmp_path, monkeypatch, how):
    """Deleted or cut just before its one read -> ParseError naming it (an STL dump is read once, as a
    VTK dump is: no window between the check and a second read)."""
    run = _copy_run(tmp_path)
    victim = run / "post/wall_upper_40000.stl"
    real = Path.read_bytes

    def racing(self):
        if self == victim and how == "deleted":
            victim.unlink()
        elif self == victim and how == "truncated":
            victim.write_bytes(real(victim)[:600])
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", racing)
    with pytest.raises(ParseError) as e:
        stress_table(run)
    assert e.value.path == str(victim)


def test_dump_deleted_after_it_was_listed(tmp_path, monkeypatch):
    from demdeck.products import tables

    run = _copy_run(tmp_path)
    real = tables.series

    def listing_then_delete(pattern, base="."):
        items = real(pattern, base)
        if "mesh_lower" in pattern:
            items[5][1].unlink()
        return items

    monkeypatch.setattr(tables, "series", listing_then_delete)
    with pytest.raises(ParseError, match="cannot read") as e:
        stress_table(run)
    assert "mesh_lower_" in e.value.path


def test_salvage_sets_aside_what_a_kill_cut_and_keeps_the_rest(tmp_path):
    run = _copy_run(tmp_path)
    full = stress_table(run)
    manifest = load_manifest(run)
    av = run / "post/wall_forces.txt"
    av.write_bytes(av.read_bytes()[:-5])               # a cut last row
    last = run / "post/mesh_upper_80000.vtk"
    last.write_bytes(last.read_bytes()[:300])          # the dump being written when it stopped
    (run / "post/wall_upper_80000.stl").write_bytes(b"")  # a dump the full disk left empty
    with pytest.raises(ParseError):
        stress_table(run)
    moved = salvage(run, manifest)
    assert {m["file"] for m in moved} == {"post/wall_forces.txt", "post/mesh_upper_80000.vtk",
                                          "post/wall_upper_80000.stl"}
    assert (run / "post/damaged/mesh_upper_80000.vtk").stat().st_size == 300  # kept, not deleted
    partial = stress_table(run)
    assert_rows_match_reference(partial[partial["step"] < 80000], full)
    assert set(partial["step"]) == set(full["step"]) - {80000} or 80000 in set(partial["step"])
    # a damaged dump in the middle of a series is not what a stopped run leaves: it stays, the table refuses
    mid = run / "post/mesh_lower_40000.vtk"
    mid.write_bytes(mid.read_bytes()[:200])
    salvage(run, manifest)
    assert mid.exists()
    with pytest.raises(ParseError):
        stress_table(run)


# ---------------------------------------------------------------- atomic writes
def test_result_json_is_never_seen_half_written(tmp_path):
    path = tmp_path / "result.json"
    write_json_atomic(path, {"n": 0, "pad": "x" * 50000})
    stop = threading.Event()
    bad = []

    def reader():
        while not stop.is_set():
            try:
                json.loads(path.read_text())
            except (ValueError, FileNotFoundError) as e:
                bad.append(repr(e))

    t = threading.Thread(target=reader)
    t.start()
    for n in range(300):
        write_json_atomic(path, {"n": n, "pad": "x" * (50000 + n)})
    stop.set()
    t.join()
    assert bad == []
    assert not [p for p in tmp_path.iterdir() if p.name != "result.json"]  # no temporary files left


def test_tables_are_replaced_whole_or_not_at_all(tmp_path, monkeypatch):
    run = _copy_run(tmp_path)
    table = stress_table(run)
    write_tables(run, table)
    before = (run / "stress.csv").read_bytes()

    def crash(*a, **kw):
        raise OSError(28, "No space left on device")

    import demdeck.fsutil as fsutil
    monkeypatch.setattr(fsutil.os, "replace", crash)
    with pytest.raises(OSError):
        write_tables(run, table.iloc[:3])
    monkeypatch.undo()
    assert (run / "stress.csv").read_bytes() == before
    assert not list(run.glob(".stress.*.tmp"))


def test_record_tables_marks_a_short_table_of_a_completed_run_incomplete(tmp_path):
    """A cut averages file is well formed (the engine flushes it row by row): only the expected last step
    can tell, and result.json says so."""
    run = _copy_run(tmp_path)
    write_json_atomic(run / "result.json", {"status": "completed"})
    rd = RunDir(run)
    table = stress_table(rd)
    assert record_tables(rd, table).complete is True
    assert record_tables(rd, table[table["step"] <= 60000]).complete is False
    assert result_of(run)["tables"]["last_step"] == 60000
    assert record_tables(rd, None, "boom").complete is False


# ---------------------------------------------------------------- output budget
def test_budget_matches_what_the_engine_wrote(reference):
    """The estimate, per output, against the real run's files (calibration check, within 35 %)."""
    out, _ = reference
    prepared = prepare(load_scene(SMOKE), "liggghts")
    est = {w: b for w, _, b in cost.output_bytes(prepared.scene, prepared.meshes, engines.engine("liggghts")).items}
    post = out / "post"
    real = {"mesh VTK": sum(p.stat().st_size for p in post.glob("mesh_*.vtk")),
            "wall STL": sum(p.stat().st_size for p in post.glob("wall_*.stl")),
            "averages": (post / "wall_forces.txt").stat().st_size,
            "log and screen": (out / "log.liggghts").stat().st_size + (out / "screen.txt").stat().st_size,
            "checkpoints": sum(p.stat().st_size for p in post.glob("checkpoint.[ab]"))}
    for k, v in real.items():
        assert abs(est[k] - v) <= 0.35 * v, (k, est[k], v)


@pytest.mark.engine
def test_lammps_dump_budget_is_an_upper_bound_of_what_the_engine_wrote(tmp_path):
    """LAMMPS particle dumps and the trajectory are text rows of %.15g numbers: the estimate takes every
    number at full length (an upper bound: zeros and round values print short), so a run never writes
    more than estimated and not less than half of it."""
    sets = ["outputs.particles_vtk_every_steps=10000", "outputs.particles_text_every_steps=20000"]
    prepared = prepare(load_scene(SMOKE, sets), "lammps")
    est = {w: b for w, _, b in cost.output_bytes(prepared.scene, prepared.meshes, engines.engine("lammps")).items}
    out = tmp_path / "run"
    proc = subprocess.run([*DEMDECK, "run", str(SMOKE), "--engine", "lammps", "--out", str(out), "--quiet",
                           *(a for kv in sets for a in ("--set", kv))], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    real = {"particle dumps": sum(p.stat().st_size for p in (out / "post").glob("particles_*.txt")),
            "trajectory": (out / "post/trajectory.txt").stat().st_size,
            "averages": (out / "post/wall_forces.txt").stat().st_size,
            "checkpoints": sum(p.stat().st_size for p in (out / "post").glob("checkpoint.[ab]"))}
    for k, v in real.items():
        assert 0.5 * est[k] <= v <= est[k] * (1.35 if k == "averages" else 1.0), (k, est[k], v)


def test_budget_refuses_a_scene_that_would_fill_the_disk():
    """Particle dumps every 10 steps of the proppant scene: about 3.5 GB (0.18 T_R of the sourced quartz), above
    the 2 GB default."""
    heavy = ["outputs.particles_vtk_every_steps=10"]
    loaded = load_scene(ROOT / "studies/proppant_compression_reference.toml", heavy)  # fixed stages
    with pytest.raises(SceneError, match=r"would write about \d\.\d+ GB: .*particle VTK .*max_output_bytes = 2 GB") as e:
        prepare(loaded, "liggghts")
    assert "\n" not in str(e.value)
    # the budget can be raised, or switched off
    assert prepare(load_scene(ROOT / "studies/proppant_compression_reference.toml", heavy + ["outputs.max_output_bytes=0"]),
                   "liggghts")
    small = load_scene(SMOKE, ["outputs.max_output_bytes=100000"])
    with pytest.raises(SceneError, match="outputs.max_output_bytes"):
        prepare(small, "liggghts")


def test_max_output_flag(tmp_path):
    args = [*DEMDECK, "render", str(SMOKE), "--out", str(tmp_path / "a"), "--max-output", "100k"]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "would write about" in proc.stderr, proc.stderr
    args[-1] = "1G"
    assert subprocess.run(args, capture_output=True, text=True, timeout=120).returncode == 0


def test_budget_is_not_part_of_the_scene_id():
    a = load_scene(SMOKE).scene
    b = load_scene(SMOKE, ["outputs.max_output_bytes=5000000000"]).scene
    assert a.scene_id() == b.scene_id() and b.outputs.max_output_bytes == 5_000_000_000


# ---------------------------------------------------------------- for bench/reliability.py
def fault_cases(rng) -> list[tuple[str, object]]:
    """(fault, callable(tmp_path, reference, monkeypatch)) for the engine faults, with random moments."""
    dumps = [f"post/mesh_lower_{s}.vtk" for s in range(5000, 55001, 5000)]
    out = []
    for _ in range(5):
        a = rng.choice(dumps)
        out.append(("engine SIGKILLed mid-run", lambda t, r, m, a=a: sigkill_case(t, r, a)))
    for _ in range(3):
        a = rng.choice(dumps)
        out.append(("engine SIGTERMed mid-run (LIGGGHTS exits 0)", lambda t, r, m, a=a: sigterm_case(t, r, a)))
    for limit in (6000, 9000):
        out.append(("file-size limit (RLIMIT_FSIZE, SIGXFSZ)", lambda t, r, m, k=limit: file_size_limit_case(t, m, r, k)))
    out.append(("disk full (160 kB tmpfs)", lambda t, r, m: test_disk_fills_up(t, r)))
    out.append(("timeout", lambda t, r, m: test_timeout_kills_the_engine_and_marks_the_run(t, r)))
    for how in ("deleted", "truncated", "replaced"):
        out.append(("VTK dump changed while parsed", lambda t, r, m, h=how: test_vtk_dump_changes_while_it_is_parsed(t, m, h)))
    for how in ("deleted", "truncated"):
        out.append(("STL dump changed while parsed", lambda t, r, m, h=how: test_stl_dump_changes_while_it_is_parsed(t, m, h)))
    out.append(("dump deleted after it was listed", lambda t, r, m: test_dump_deleted_after_it_was_listed(t, m)))
    out.append(("cut averages row + cut and empty last dumps (salvage)",
                lambda t, r, m: test_salvage_sets_aside_what_a_kill_cut_and_keeps_the_rest(t)))
    out.append(("result.json read while rewritten (300 writes)", lambda t, r, m: test_result_json_is_never_seen_half_written(t)))
    out.append(("tables write fails at the rename (ENOSPC)", lambda t, r, m: test_tables_are_replaced_whole_or_not_at_all(t, m)))
    return out
