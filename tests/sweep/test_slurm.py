"""The Slurm executor for real, against the single-node cluster that scripts/slurm_up.sh installs and
starts on this machine (munge, slurmctld, slurmd from Debian's packages; root). Skipped, with the
script's reason, only where Slurm cannot be installed or started."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import pytest

from demdeck.sweep.state import case_states

from conftest import ROOT, requires_liggghts, run_cli
from conftest import SHORT, TINY, wait_for, write_study

pytestmark = [requires_liggghts, pytest.mark.engine]
SLURM_UP = ROOT / "scripts" / "slurm_up.sh"

@pytest.fixture(scope="module")
def slurm():
    if os.geteuid() != 0:
        pytest.skip("Slurm tests need root: scripts/slurm_up.sh installs and starts munge, slurmctld and slurmd")
    if shutil.which("sbatch") is None and shutil.which("apt-get") is None:
        pytest.skip("Slurm is not installed and apt-get is not available to install it")
    proc = subprocess.run(["bash", str(SLURM_UP)], capture_output=True, text=True, timeout=900,
                          stdin=subprocess.DEVNULL)
    if proc.returncode == 3:
        reason = (proc.stderr.strip().splitlines() or ["no reason given"])[-1]
        pytest.skip(f"Slurm cannot be installed or started here: {reason}")
    assert proc.returncode == 0, proc.stderr
    return True


def _submissions(out):
    d = out / ".slurm"
    subs = [json.loads((p / "submission.json").read_text()) for p in d.iterdir()] if d.is_dir() else []
    return sorted(subs, key=lambda s: s["submitted"])


def test_sweep_on_slurm_end_to_end_and_resume(slurm, tmp_path):
    study = write_study(tmp_path, SHORT + '[sweep]\n"insertion.seed" = [11, 13, 17]\n')
    out = tmp_path / "sweep"
    # submit and return: the cases are queued or running in Slurm
    proc = run_cli("sweep", study, "--out", out, "--executor", "slurm", "--no-wait", "--no-progress", check=True)
    assert "submitted 3 case(s) as Slurm job array" in proc.stderr
    (sub,) = _submissions(out)
    assert len(sub["cases"]) == 3 and sub["job_id"].isdigit()
    status = json.loads(run_cli("status", out, "--json", check=True).stdout)
    for c in status["cases"]:
        assert c["state"] == "done" or "Slurm task" in c["detail"], c
    # a second sweep submits nothing again: it waits for the queued tasks and collects them
    proc = run_cli("sweep", study, "--out", out, "--executor", "slurm", "--no-progress", check=True)
    assert "already queued or running in Slurm" in proc.stderr or "ran 0" in proc.stderr
    assert len(_submissions(out)) == 1
    states = case_states(out)
    assert all(s.state == "done" for s in states.values())
    for cid, s in states.items():
        assert s.outcome["executor"] == "slurm"
        assert s.outcome["job"].split("_")[0] == sub["job_id"]
        assert sub["cases"][int(s.outcome["job"].split("_")[1])] == cid   # array index -> its case
        assert (out / "cases" / cid / "stress.parquet").is_file()
    logs = sorted((out / ".slurm").glob("*/task-*.out"))
    assert len(logs) == 3 and all("done" in p.read_text() for p in logs)
    # finished: nothing is submitted or run
    proc = run_cli("sweep", study, "--out", out, "--executor", "slurm", "--no-progress", check=True)
    assert "ran 0 " in proc.stderr and len(_submissions(out)) == 1
    collected = run_cli("collect", out, check=True)
    assert "collected 3 done case(s)" in collected.stdout


def test_cancelled_task_is_resubmitted_and_mpi_case_runs_in_its_allocation(slurm, tmp_path):
    study = write_study(tmp_path, TINY + '[sweep]\n"insertion.seed" = [29]\n')
    out = tmp_path / "sweep"
    run_cli("sweep", study, "--out", out, "--executor", "slurm", "--np", "2", "--no-wait", "--no-progress",
            check=True)
    (sub,) = _submissions(out)
    assert "--ntasks=2" in sub["command"]

    def running():
        (st,) = case_states(out).values()
        return st.state == "running" and st.record is not None   # the task itself has started

    wait_for(running, 60, "the Slurm task to start")
    subprocess.run(["scancel", sub["job_id"]], check=True, timeout=30)
    wait_for(lambda: [s.state for s in case_states(out).values()] == ["pending"], 60,
             "the cancelled task to leave the queue")
    status = json.loads(run_cli("status", out, "--json", check=True).stdout)
    assert status["counts"]["pending"] == 1
    # the next sweep submits the case again (a new array) and waits for it
    proc = run_cli("sweep", study, "--out", out, "--executor", "slurm", "--np", "2", "--no-progress", check=True)
    subs = _submissions(out)
    assert len(subs) == 2
    (cid, st), = case_states(out).items()
    # finished in the new array (TINY's 0.5 mm pack may hit its stage cap on 2 ranks: "unsettled" is a finish too)
    assert st.state in ("done", "unsettled") and st.outcome["np"] == 2
    assert st.outcome["job"].startswith(subs[1]["job_id"] + "_")
    result = json.loads((out / "cases" / cid / "result.json").read_text())
    assert result["status"] == "completed" and result["np"] == 2
    assert "ran 1 " in proc.stderr


def test_more_nodes_than_the_cluster_has_is_refused_in_one_sentence(slurm, tmp_path):
    """--nodes 2 on this one-node cluster: sbatch would accept the array and leave it pending for ever
    (Slurm's default EnforcePartLimits=NO), so demdeck asks sinfo first and refuses in one sentence,
    submitting nothing."""
    study = write_study(tmp_path, SHORT + '[sweep]\n"insertion.seed" = [11]\n')
    out = tmp_path / "sweep"
    proc = run_cli("sweep", study, "--out", out, "--executor", "slurm", "--nodes", "2", "--no-wait", "--no-progress")
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert "--nodes 2 asks for more nodes than partition" in proc.stderr or "the default partition" in proc.stderr
    assert "has (1)" in proc.stderr and not _submissions(out)
