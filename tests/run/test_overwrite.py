"""--overwrite replaces only what demdeck wrote; a bad --out is one sentence, never a traceback.

Every writer is tried against a planted user file and a planted git checkout, which must survive; real
run directories of both engines (with their tables, crushing records and report) must be replaceable,
so the list of what a run directory holds (run/rundir.RUN_ENTRIES) is checked against what the engines
really leave there."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from conftest import DEMDECK, SMOKE, TINY, requires_liggghts, run_cli, write_study
from demdeck.outdir import MARKER, OutDirError, check_replaceable, claim_dir, read_marker
from demdeck.rundir.result import run_dir_entries


def _one_sentence(proc):
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("demdeck: error:")]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def _render(out, *extra, cwd=None):
    return run_cli("render", SMOKE, "--out", out, *extra, cwd=cwd)


def test_overwrite_of_the_current_directory_is_refused_and_keeps_its_files(tmp_path):
    (tmp_path / "notes.md").write_text("keep")
    (tmp_path / "smoke.toml").write_text(SMOKE.read_text())
    proc = run_cli("render", "smoke.toml", "--out", ".", "--overwrite", cwd=tmp_path)
    assert proc.returncode == 2
    assert "current directory" in _one_sentence(proc)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.md", "smoke.toml"]


def test_overwrite_of_a_folder_above_the_current_one_is_refused(tmp_path):
    assert _render(tmp_path / "run").returncode == 0
    inside = tmp_path / "run" / "post"
    proc = run_cli("render", SMOKE, "--out", "..", "--overwrite", cwd=inside)
    assert proc.returncode == 2 and "holds the current directory" in _one_sentence(proc)
    assert (tmp_path / "run" / "in.deck").is_file()


def test_overwrite_keeps_a_folder_with_a_file_demdeck_did_not_write(tmp_path):
    out = tmp_path / "run"
    assert _render(out).returncode == 0
    (out / "notes.md").write_text("mine")
    proc = _render(out, "--overwrite")
    assert proc.returncode == 2 and "notes.md" in _one_sentence(proc)
    assert (out / "notes.md").read_text() == "mine" and (out / "in.deck").is_file()


def test_overwrite_keeps_a_folder_demdeck_never_marked(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "data.csv").write_text("1,2\n")
    proc = _render(out, "--overwrite")
    assert proc.returncode == 2 and MARKER in _one_sentence(proc)
    assert (out / "data.csv").is_file()


def test_overwrite_never_removes_a_git_checkout(tmp_path):
    out = tmp_path / "run"
    assert _render(out).returncode == 0
    subprocess.run(["git", "init", "-q", str(out / "post")], check=True)
    proc = _render(out, "--overwrite")
    assert proc.returncode == 2 and "git checkout" in _one_sentence(proc)
    assert (out / "post" / ".git").is_dir()


def test_overwrite_never_replaces_the_home_directory(tmp_path):
    home = tmp_path / "home"
    assert _render(home).returncode == 0                      # even one demdeck wrote
    env = dict(os.environ, HOME=str(home))
    proc = subprocess.run([*DEMDECK, "render", str(SMOKE), "--out", str(home), "--overwrite"],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 2 and "home directory" in _one_sentence(proc)


def test_overwrite_replaces_a_run_directory_demdeck_wrote(tmp_path):
    out = tmp_path / "run"
    assert _render(out).returncode == 0
    first = read_marker(out)
    assert first["kind"] == "run" and first["scene_id"] and "in.deck" in first["deck_entries"]
    (out / "in.deck").write_text("stale")
    assert _render(out, "--overwrite").returncode == 0
    assert (out / "in.deck").read_text() != "stale"
    assert not list(tmp_path.glob(".run.*")), "no temporary sibling is left behind"


def test_a_crash_while_laying_out_the_replacement_leaves_the_old_run_whole(tmp_path, monkeypatch):
    from demdeck.rundir.deck import Deck
    from demdeck.engines.prepare import prepare
    from demdeck.rundir.result import write_run_dir
    from demdeck.scene.load import load_scene

    out = tmp_path / "run"
    prepared = prepare(load_scene(SMOKE), "liggghts")
    write_run_dir(prepared, out)
    before = sorted(p.relative_to(out) for p in out.rglob("*"))

    def crash(self, run_dir):
        (run_dir / "in.deck").write_text("half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Deck, "write", crash)
    with pytest.raises(OSError):
        write_run_dir(prepared, out, overwrite=True)
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    assert "half" not in (out / "in.deck").read_text()
    assert not list(tmp_path.glob(".run.*"))


@pytest.mark.parametrize("command", ["render", "run"])
def test_out_naming_a_file_is_one_sentence(tmp_path, command):
    f = tmp_path / "notes.md"
    f.write_text("keep")
    for out in (f, f / "below"):
        proc = run_cli(command, SMOKE, "--out", out)
        assert proc.returncode == 2 and "is a file" in _one_sentence(proc)
    assert f.read_text() == "keep"


def test_sweep_out_refuses_a_file_and_a_folder_of_the_users(tmp_path):
    study = write_study(tmp_path, TINY + '[sweep]\n"material.proppant" = ["silica_sand"]\n')
    f = tmp_path / "file.txt"
    f.write_text("keep")
    proc = run_cli("sweep", study, "--out", f)
    assert proc.returncode == 2 and "is a file" in _one_sentence(proc)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("keep")
    proc = run_cli("sweep", study, "--out", mine)
    assert proc.returncode == 2 and "did not write" in _one_sentence(proc)
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]


def test_tradeoff_out_refuses_a_folder_of_the_users_before_running(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.md").write_text("keep")
    proc = run_cli("tradeoff", SMOKE, "--knob", "rayleigh_fraction", "--values", "0.2", "--out", mine)
    assert proc.returncode == 2 and "did not write" in _one_sentence(proc)
    assert sorted(p.name for p in mine.iterdir()) == ["notes.md"]


def test_verify_keep_refuses_a_folder_of_the_users(tmp_path):
    (tmp_path / "notes.md").write_text("keep")
    proc = run_cli("verify", "--engine", "liggghts", "--keep", tmp_path)
    assert proc.returncode == 2 and "did not write" in _one_sentence(proc)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.md"]


def test_report_keeps_a_report_folder_of_the_users(tmp_path):
    out = tmp_path / "run"
    assert _render(out).returncode == 0
    (out / "report").mkdir()
    (out / "report" / "figure.png").write_bytes(b"mine")
    proc = run_cli("report", out)
    assert proc.returncode == 2 and "did not write" in _one_sentence(proc)
    assert (out / "report" / "figure.png").read_bytes() == b"mine"


def test_check_replaceable_names_the_kind(tmp_path):
    out = tmp_path / "study"
    out.mkdir()
    (out / MARKER).write_text('{"kind": "study"}')
    with pytest.raises(OutDirError, match="study folder, not a run folder"):
        check_replaceable(out, "run", run_dir_entries(out))


@requires_liggghts
@pytest.mark.engine
@pytest.mark.parametrize("engine", ["liggghts", "lammps"])
def test_a_finished_run_with_its_report_is_replaceable_and_only_it(tmp_path, engine):
    """What both engines really leave in a run directory (tables, response, report, ParaView) is all
    demdeck's: --overwrite replaces it, and the same run with one planted file is kept."""
    out = tmp_path / "run"
    run_cli("run", SMOKE, "--engine", engine, "--out", out, "--quiet", check=True)
    run_cli("report", out, check=True)
    assert (out / "report" / MARKER).is_file()
    check_replaceable(out, "run", run_dir_entries(out))        # nothing in it is foreign
    (out / "post" / "x").mkdir()
    subprocess.run(["git", "init", "-q", str(out / "post" / "x")], check=True)
    proc = run_cli("run", SMOKE, "--engine", engine, "--out", out, "--overwrite", "--quiet")
    assert proc.returncode == 2 and (out / "post" / "x" / ".git").is_dir()
    subprocess.run(["rm", "-rf", str(out / "post" / "x")], check=True)
    run_cli("run", SMOKE, "--engine", engine, "--out", out, "--overwrite", "--quiet", check=True)
    assert not (out / "report").exists() and (out / "result.json").is_file()


@requires_liggghts
@pytest.mark.engine
def test_a_crushing_run_is_replaceable(tmp_path):
    from conftest import DATA

    out = tmp_path / "run"
    # one crush round a stage writes every kind of file the crush loop writes (its ten rounds cost 3x the time)
    run_cli("run", DATA / "crush_pack.toml", "--out", out, "--quiet", "--set", "breakage.max_rounds=1", check=True)
    assert (out / "breakage.csv").is_file() and list((out / "post" / "breakage").glob("load_6000psi_r0*"))
    check_replaceable(out, "run", run_dir_entries(out))


def test_a_write_cut_by_a_kill_leaves_a_temporary_sibling_that_is_demdeck_s(tmp_path):
    """A worker killed inside an atomic write (a sweep stopped with Ctrl-C) leaves `.NAME.XXXX.tmp` beside
    one of the run's files: that is demdeck's, so the case's folder stays replaceable; any other file is not."""
    out = tmp_path / "run"
    out.mkdir()
    (out / MARKER).write_text('{"kind": "run"}')
    (out / "..running.json.fyi3rvmr.tmp").write_text("{")     # the name the CI's Ctrl-C test saw
    (out / ".result.json.k2j4.tmp").write_text("{")
    check_replaceable(out, "run", run_dir_entries(out))
    (out / ".notes.txt.k2j4.tmp").write_text("mine")
    with pytest.raises(OutDirError, match=r"holds \.notes\.txt\.k2j4\.tmp, which demdeck did not write"):
        check_replaceable(out, "run", run_dir_entries(out))


def _claim_after(barrier, out: str, kind: str) -> str:
    barrier.wait()
    try:
        claim_dir(Path(out), kind)
    except OutDirError as e:
        return str(e)
    return "claimed"


@pytest.mark.parametrize("existing", [False, True], ids=["new folder", "empty folder"])
def test_processes_claiming_one_folder_together_all_find_it_theirs(tmp_path, existing):
    """Claimed at the same moment (two sweeps started together), the folder is never seen holding a
    marker still being written: every claimant of the same kind gets it, one of another kind is told the
    kind, and the marker is whole."""
    import multiprocessing

    out = tmp_path / "study"
    if existing:
        out.mkdir()
    ctx = multiprocessing.get_context("fork")
    kinds = ["study"] * 7 + ["report"]
    with ctx.Manager() as manager:
        barrier = manager.Barrier(len(kinds))
        with ctx.Pool(len(kinds)) as pool:
            said = pool.starmap(_claim_after, [(barrier, str(out), k) for k in kinds])
    marked = read_marker(out)["kind"]
    expected = ["claimed" if k == marked else f"--out {out} is a demdeck {marked} folder, not a {k} folder; "
                "choose a new folder" for k in kinds]
    assert said == expected
    assert sorted(p.name for p in out.iterdir()) == [MARKER]
    assert not [p for p in tmp_path.iterdir() if p.name != "study"]  # no temporary marker left beside it


@pytest.mark.parametrize("fails", ["mkstemp", "link"])
def test_a_folder_claimed_where_no_marker_can_be_linked_in_still_gets_one(tmp_path, monkeypatch, fails):
    """An empty folder the user may write in, below one they may not (no file can be made beside it), or a
    filesystem without hard links: the marker comes by a rename inside the folder, and nothing is left."""
    import tempfile

    out = tmp_path / "study"
    real = getattr(tempfile if fails == "mkstemp" else os, fails)

    def refused(*args, **kwargs):   # only beside the folder: inside it, files can be made
        if fails == "link" or Path(kwargs.get("dir", "")) == tmp_path:
            raise PermissionError(13, "Permission denied")
        return real(*args, **kwargs)

    monkeypatch.setattr(tempfile if fails == "mkstemp" else os, fails, refused)
    out.mkdir()
    assert claim_dir(out, "study") == out
    assert read_marker(out)["kind"] == "study"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study"]
    assert sorted(p.name for p in out.iterdir()) == [MARKER]
