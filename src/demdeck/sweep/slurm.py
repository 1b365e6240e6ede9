"""**Slurm** (``SlurmExecutor``): the cases to run become one job array (``sbatch --array``, at most
``jobs`` tasks at a time when given), each task a case run with ``--ntasks R`` so that a case with
``np`` = R > 1 is one MPI job of R ranks (mpirun inside the allocation); with ``nodes`` = N > 1 a case
is N x R ranks on N nodes (``--nodes N --ntasks-per-node R``), the launcher told the allocation's hosts
(run/allocation.py). The submission (case list,
job script, task logs) lives in ``DIR/.slurm/<stamp>/``. The driver then polls ``squeue`` and the
case files until every case is done, failed, or gone from the queue without a result (cancelled,
out of time, node failure: left pending, resubmitted by the next ``sweep``). Re-running a sweep
while its tasks are queued or running submits nothing again and waits for them; killing the driver
leaves the jobs to Slurm. ``wait=False`` submits and returns. The study directory must be on a file
system the compute nodes share, and the Python that runs the driver must exist there too.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

from demdeck.errors import DemError, ExecutorError
from demdeck.sweep.pool import LOST_GRACE_S
from demdeck.sweep.progress import Progress
from demdeck.sweep.state import SLURM_DIR, _submissions, read_json, slurm_active_cases, squeue_tasks
from demdeck.sweep.studyfile import Case


# ---------------------------------------------------------------- Slurm
def _which(name: str) -> str:
    exe = shutil.which(name)
    if exe is None:
        raise ExecutorError(f"{name} is not installed: --executor slurm needs a Slurm client "
                            f"(`apt-get install slurm-client`; scripts/slurm_up.sh starts a one-node cluster)")
    return exe


class SlurmExecutor:
    name = "slurm"

    def __init__(self, *, np: int = 1, nodes: int = 1, jobs: int | None = None, partition: str | None = None,
                 time_limit: str | None = None, account: str | None = None, extra_args: list[str] = (),
                 wait: bool = True, poll_s: float = 2.0, progress: bool | None = None, stream=None):
        if np < 1:
            raise DemError(f"--np must be at least 1 (got {np})")
        if jobs is not None and jobs < 1:
            raise DemError(f"--jobs must be at least 1 (got {jobs})")
        if nodes < 1:
            raise DemError(f"--nodes must be at least 1 (got {nodes})")
        self.nodes = nodes
        self.np, self.jobs, self.partition, self.time_limit, self.account = np, jobs, partition, time_limit, account
        self.extra_args = list(extra_args)
        self.wait, self.poll_s, self.progress, self.stream = wait, poll_s, progress, stream
        self.job_ids: list[str] = []

    def describe(self) -> str:
        where = f"partition {self.partition}" if self.partition else "default partition"
        if self.nodes > 1:
            return (f"Slurm job array on the {where}, {self.ranks} ranks per case ({self.np} on each of "
                    f"{self.nodes} nodes)")
        return f"Slurm job array on the {where}, {self.np} rank(s) per case"

    @property
    def ranks(self) -> int:
        """Ranks of one case: --np on each of --nodes nodes."""
        return self.np * self.nodes

    def sbatch_command(self, sub_dir: Path, n: int, study_name: str) -> list[str]:
        array = f"0-{n - 1}" + (f"%{self.jobs}" if self.jobs else "")
        cmd = [_which("sbatch"), "--parsable", f"--job-name=demdeck-{study_name}", f"--array={array}",
               f"--nodes={self.nodes}", f"--ntasks-per-node={self.np}", f"--ntasks={self.ranks}",
               "--cpus-per-task=1", f"--output={sub_dir}/task-%a.out", "--open-mode=append",
               # a preempted or failed-node task is requeued; its case then resumes from its checkpoint
               # (sweep/cases.py), and its output file keeps the first attempt's lines
               "--requeue",
               f"--chdir={sub_dir.parent.parent}"]
        if self.partition:
            cmd.append(f"--partition={self.partition}")
        if self.time_limit:
            cmd.append(f"--time={self.time_limit}")
        if self.account:
            cmd.append(f"--account={self.account}")
        return cmd + self.extra_args + [str(sub_dir / "job.sh")]

    def partition_nodes(self) -> int | None:
        """Nodes of the partition the cases go to (sinfo), None where sinfo cannot tell."""
        exe = shutil.which("sinfo")
        if exe is None:
            return None
        cmd = [exe, "-h", "-o", "%D %P"] + ([f"--partition={self.partition}"] if self.partition else [])
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL)
        except (OSError, subprocess.TimeoutExpired):
            return None
        rows = [line.split() for line in proc.stdout.splitlines() if line.strip()]
        if proc.returncode != 0 or not rows:
            return None
        if not self.partition:  # the default partition is marked with a '*'
            rows = [r for r in rows if r[-1].endswith("*")] or rows[:1]
        return sum(int(r[0]) for r in rows if r[0].isdigit()) or None

    def submit(self, study_dir: Path, cases: list[Case], timeouts: dict[str, float | None]) -> str:
        from demdeck.fsutil import write_bytes_atomic, write_json_atomic

        if self.nodes > 1:  # Slurm would accept the array and leave it pending for ever
            have = self.partition_nodes()
            if have is not None and self.nodes > have:
                where = f"partition {self.partition}" if self.partition else "the default partition"
                raise ExecutorError(f"--nodes {self.nodes} asks for more nodes than {where} has ({have}): the "
                                    f"job array would wait for ever; ask for at most {have}")

        stamp = time.strftime("%Y%m%d-%H%M%S") + f"-{os.getpid()}"
        sub_dir = study_dir / SLURM_DIR / stamp
        sub_dir.mkdir(parents=True, exist_ok=False)
        lines = [f"{c.case_id} {timeouts.get(c.case_id) or ''}".rstrip() for c in cases]
        write_bytes_atomic(sub_dir / "cases.txt", ("\n".join(lines) + "\n").encode())
        study = read_json(study_dir / "study.json") or {}
        script = (f"#!/bin/bash\n# demdeck study {study.get('name', '')}: one case per array task\n"
                  f"exec {shlex.quote(sys.executable)} -m demdeck.sweep.worker slurm-task "
                  f"{shlex.quote(str(study_dir))} {shlex.quote(str(sub_dir / 'cases.txt'))} --np {self.ranks}\n")
        (sub_dir / "job.sh").write_text(script)
        (sub_dir / "job.sh").chmod(0o755)
        cmd = self.sbatch_command(sub_dir, len(cases), study.get("name", "study"))
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
        except (OSError, subprocess.TimeoutExpired) as exc:
            shutil.rmtree(sub_dir, ignore_errors=True)
            raise ExecutorError(f"sbatch did not answer ({exc})") from None
        if proc.returncode != 0:
            shutil.rmtree(sub_dir, ignore_errors=True)
            msg = (proc.stderr.strip().splitlines() or ["no message"])[-1]
            raise ExecutorError(f"sbatch refused the job array: {msg}")
        job_id = proc.stdout.strip().split(";")[0]
        write_json_atomic(sub_dir / "submission.json", {
            "job_id": job_id, "cases": [c.case_id for c in cases], "np": self.ranks, "nodes": self.nodes,
            "submitted": time.time(),
            "command": cmd})
        return job_id

    def run(self, study_dir: Path, todo: list[Case], timeouts: dict[str, float | None], *,
            done_before: int = 0) -> list[str]:
        from demdeck.sweep.state import case_states

        study_dir = Path(study_dir)
        _which("sbatch")
        prog = Progress(study_dir, done_before + len(todo), done_before, self.progress, self.stream)
        active = slurm_active_cases(study_dir)
        if active is None:
            raise ExecutorError("squeue does not answer, so demdeck cannot tell which cases Slurm still runs; "
                                "nothing was submitted (submitting again could run a case twice)")
        submit = [c for c in todo if c.case_id not in active]
        if active:
            jobs = sorted({t.split("_")[0] for t, _ in active.values()})
            prog.note(f"{len(active)} case(s) already queued or running in Slurm job(s) {', '.join(jobs)}; "
                      f"waiting for them")
        if submit:
            jid = self.submit(study_dir, submit, timeouts)
            self.job_ids.append(jid)
            prog.note(f"submitted {len(submit)} case(s) as Slurm job array {jid}")
        if not self.wait:
            prog.note("not waiting (--no-wait): `demdeck status DIR` follows them")
            return []
        ids = [c.case_id for c in todo]
        by_id = {c.case_id: c for c in todo}
        finished: set[str] = set()
        ran: list[str] = []
        quiet_polls = 0
        try:
            while True:
                subs = [s for _, s in _submissions(study_dir) if not s.get("finished")]
                queue = squeue_tasks([s["job_id"] for s in subs]) if subs else {}
                if queue is None:
                    raise ExecutorError("squeue does not answer; the jobs go on in Slurm: re-run the sweep "
                                        "or `demdeck status DIR` later")
                states = case_states(study_dir, ids, slurm_queue=queue)
                for cid, st in states.items():
                    if cid in finished:
                        continue
                    if st.state in ("done", "unsettled", "failed"):
                        finished.add(cid)
                        ran.append(cid)
                        prog.running.pop(cid, None)
                        prog.finish(by_id[cid], st.outcome or {"state": st.state, "reason": st.detail})
                    elif st.state == "running" and cid not in prog.running:
                        prog.start(by_id[cid])
                left = [cid for cid in ids if cid not in finished]
                in_queue = slurm_active_cases(study_dir, queue=queue) or {}
                if not left:
                    break
                if not any(cid in in_queue for cid in left):
                    # a task that just left the queue may need a moment until its case.json shows
                    # (shared file systems cache attributes): wait LOST_GRACE_S before calling it lost
                    quiet_polls += 1
                    if quiet_polls * self.poll_s >= LOST_GRACE_S:
                        prog.note(f"{len(left)} case(s) left Slurm without a result (cancelled, out of time "
                                  f"or node failure; see {study_dir / SLURM_DIR}/*/task-*.out); they stay "
                                  f"pending: re-run the sweep to submit them again")
                        break
                else:
                    quiet_polls = 0
                prog.refresh()
                time.sleep(self.poll_s)
        except KeyboardInterrupt:
            prog.close()
            jobs = ", ".join(s["job_id"] for _, s in _submissions(study_dir) if not s.get("finished"))
            if jobs:
                prog.note(f"the Slurm job(s) {jobs} go on: re-run the sweep to wait for them again, or "
                          f"`scancel {jobs.replace(',', '')}` to stop them")
            raise
        finally:
            prog.close()
        return ran
