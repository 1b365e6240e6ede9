"""Where a study's cases run: a local pool of worker processes (default) or a Slurm job array.

Both run each case with :func:`demdeck.study.run_case` in a process of its own, so the state of a
study lives in its directory alone and any driver can pick up where another stopped.

**Local** (``LocalExecutor``): ``jobs`` worker processes (default: cores // ranks per case), each a
``python -m demdeck.executors worker DIR`` that takes cases one at a time over a pipe, costliest case
first (the estimate's particle-steps), so the last cases to finish are short. A worker runs in its own
session and dies with the driver (``PR_SET_PDEATHSIG``), killing its engine first: a driver killed by
SIGKILL leaves nothing running. A worker killed while running a case is replaced and the case run once
more; the next driver also kills any engine a dead worker left (the pids are in the case's
``.running`` record). Ctrl-C stops the workers and their engines; what is done stays done. Progress: on
a terminal one line - cases done of total, failed, and each running case's step of its total (read from
the engine's averages file); otherwise one line per finished case and a status line every 30 s.

**Slurm** (``SlurmExecutor``): the cases to run become one job array (``sbatch --array``, at most
``jobs`` tasks at a time when given), each task a case run with ``--ntasks R`` so that a case with
``np`` = R > 1 is one MPI job of R ranks (mpirun inside the allocation). The submission (case list,
job script, task logs) lives in ``DIR/.slurm/<stamp>/``. The driver then polls ``squeue`` and the
case files until every case is done, failed, or gone from the queue without a result (cancelled,
out of time, node failure: left pending, resubmitted by the next ``sweep``). Re-running a sweep
while its tasks are queued or running submits nothing again and waits for them; killing the driver
leaves the jobs to Slurm. ``wait=False`` submits and returns. The study directory must be on a file
system the compute nodes share, and the Python that runs the driver must exist there too.
"""

from __future__ import annotations

import json
import os
import queue as queue_mod
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path

from .errors import DemError
from .study import (CASES_DIR, RUNNING_DIR, Case, StudyError, children_of, kill_recorded, read_json,
                    record_failure, run_case)

SLURM_DIR = ".slurm"
LOST_GRACE_S = 20.0


class ExecutorError(DemError):
    """The executor cannot run here (sbatch missing, a submission refused)."""

    exit_code = 5


# ---------------------------------------------------------------- progress
def current_step(case_dir: Path, _cache: dict = {}) -> tuple[int | None, int | None]:
    """(last step written, total steps) of a running case, from its manifest's averages file (both
    engines write one); None where not known yet."""
    manifest = _cache.get(case_dir)
    if manifest is None:
        manifest = read_json(case_dir / "outputs.json")
        if not isinstance(manifest, dict):
            return None, None
        _cache[case_dir] = manifest
    total = manifest.get("total_steps")
    av = (manifest.get("averages") or {}).get("file")
    if not av:
        return None, total
    try:
        with open(case_dir / av, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 1024))
            lines = fh.read().split(b"\n")
    except OSError:
        return None, total
    for line in reversed(lines[:-1] if len(lines) > 1 else lines):
        tok = line.split(None, 1)
        if tok and tok[0].isdigit():
            return int(tok[0]), total
    return None, total


class Progress:
    """Cases done of total and the running cases' steps: one refreshed line on a terminal, else a line
    per finished case and a status line every 30 s."""

    def __init__(self, study_dir: Path, total: int, done_before: int, enabled: bool | None = None,
                 stream=None):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if enabled is None else enabled
        self.study_dir, self.total = study_dir, total
        self.done, self.failed = done_before, 0
        self.running: dict[str, str] = {}       # case id -> label
        self.t0 = time.monotonic()
        self._last_line = 0.0
        self._width = 0

    def start(self, case: Case) -> None:
        self.running[case.case_id] = case.label()

    def finish(self, case: Case, outcome: dict) -> None:
        self.running.pop(case.case_id, None)
        ok = outcome.get("state") == "done"
        self.done += ok
        self.failed += not ok
        wall = outcome.get("elapsed_s")
        msg = (f"[{self.done + self.failed}/{self.total}] {'done  ' if ok else 'FAILED'} {case.case_id} "
               f"({case.label()})" + (f" in {wall:.1f} s" if isinstance(wall, (int, float)) else ""))
        if not ok:
            msg += f": {outcome.get('reason')}"
        self._print(msg)

    def note(self, msg: str) -> None:
        self._print(msg)

    def _print(self, msg: str) -> None:
        if self.tty:
            self.stream.write("\r" + " " * self._width + "\r")
        self.stream.write(msg + "\n")
        self.stream.flush()
        self._width = 0
        self.refresh(force=True)

    def line(self) -> str:
        el = time.monotonic() - self.t0
        parts = [f"{self.done}/{self.total} done" + (f", {self.failed} failed" if self.failed else "")
                 + f", {len(self.running)} running, {el:.0f} s"]
        for cid in self.running:
            step, total = current_step(self.study_dir / CASES_DIR / cid)
            short = f"{cid[:8]}-{cid.rsplit('-', 1)[-1][:3]}"
            if step is not None and total:
                parts.append(f"{short} {step}/{total} ({100 * step / total:.0f}%)")
            else:
                parts.append(f"{short} starting")
        return " | ".join(parts)

    def refresh(self, force: bool = False) -> None:
        now = time.monotonic()
        if self.tty:
            if not force and now - self._last_line < 0.5:
                return
            self._last_line = now
            cols = shutil.get_terminal_size((120, 20)).columns - 1
            text = self.line()[:cols]
            self.stream.write("\r" + text + " " * max(0, self._width - len(text)))
            self.stream.flush()
            self._width = len(text)
        elif self.running and now - self._last_line >= 30.0:
            self._last_line = now
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.tty and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()


# ---------------------------------------------------------------- local pool
def default_jobs(np: int = 1) -> int:
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    return max(1, cores // max(1, np))


class _Worker:
    def __init__(self, study_dir: Path, np: int, events: queue_mod.Queue, index: int, log_dir: Path):
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log = open(log_dir / f"worker-{index}.log", "ab")
        cmd = [sys.executable, "-m", "demdeck.executors", "worker", str(study_dir), "--np", str(np),
               "--parent", str(os.getpid())]
        # started from the driver's main thread (the parent-death signal follows the creating thread),
        # in a session of its own (Ctrl-C reaches the driver only; the driver stops the workers)
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.log,
                                     start_new_session=True, text=True, bufsize=1)
        self.index, self.case, self.started, self.ready = index, None, None, False
        self.thread = threading.Thread(target=self._read, args=(events,), daemon=True)
        self.thread.start()

    def _read(self, events: queue_mod.Queue) -> None:
        for line in self.proc.stdout:
            try:
                events.put((self, json.loads(line)))
            except ValueError:
                continue
        events.put((self, None))

    def send(self, case: Case, timeout_s: float | None) -> None:
        self.case, self.started = case, time.monotonic()
        self.proc.stdin.write(json.dumps({"case_id": case.case_id, "timeout_s": timeout_s}) + "\n")
        self.proc.stdin.flush()

    def close_input(self) -> None:
        try:
            self.proc.stdin.close()
        except OSError:
            pass

    def stop(self) -> None:
        """SIGTERM (the worker kills its engine and exits), then SIGKILL of its process group."""
        if self.proc.poll() is None:
            try:
                os.kill(self.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass

    def reap(self, timeout_s: float = 5.0) -> int:
        try:
            rc = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            rc = self.proc.wait()
        self.log.close()
        return rc


class LocalExecutor:
    name = "local"

    def __init__(self, *, jobs: int | None = None, np: int = 1, progress: bool | None = None, stream=None):
        if np < 1:
            raise DemError(f"--np must be at least 1 (got {np})")
        if jobs is not None and jobs < 1:
            raise DemError(f"--jobs must be at least 1 (got {jobs})")
        self.np = np
        self.jobs = jobs or default_jobs(np)
        self.progress, self.stream = progress, stream

    def describe(self) -> str:
        return f"local pool of {self.jobs} worker(s), {self.np} rank(s) per case"

    def run(self, study_dir: Path, todo: list[Case], timeouts: dict[str, float | None], *,
            done_before: int = 0) -> list[str]:
        study_dir = Path(study_dir)
        pending = deque(todo)
        attempts: dict[str, int] = {}
        events: queue_mod.Queue = queue_mod.Queue()
        prog = Progress(study_dir, done_before + len(todo), done_before, self.progress, self.stream)
        workers: list[_Worker] = []
        ran: list[str] = []
        n_started = 0
        start_failures = 0

        def start_worker():
            nonlocal n_started
            w = _Worker(study_dir, self.np, events, n_started, study_dir / ".logs")
            n_started += 1
            workers.append(w)

        def assign(w: _Worker):
            if pending:
                case = pending.popleft()
                attempts[case.case_id] = attempts.get(case.case_id, 0) + 1
                w.send(case, timeouts.get(case.case_id))
                prog.start(case)
            else:
                w.case = None
                w.close_input()

        try:
            for _ in range(min(self.jobs, len(pending))):
                start_worker()
            while workers:
                try:
                    w, ev = events.get(timeout=0.5)
                except queue_mod.Empty:
                    prog.refresh()
                    continue
                if ev is None:  # the worker's output ended: it exited
                    rc = w.reap()
                    workers.remove(w)
                    if not w.ready:
                        start_failures += 1
                        if start_failures >= 3:
                            log = study_dir / ".logs" / f"worker-{w.index}.log"
                            tail = log.read_text(errors="replace").strip().splitlines()[-1:] if log.exists() else []
                            raise ExecutorError(f"local workers exit before taking a case (exit code {rc}"
                                                + (f": {tail[0]}" if tail else "") + f"); see {log}")
                    if w.case is not None:
                        case = w.case
                        prog.running.pop(case.case_id, None)
                        rec = read_json(study_dir / RUNNING_DIR / f"{case.case_id}.json")
                        if isinstance(rec, dict):
                            kill_recorded(rec)   # the engine of a killed worker lives on in its own session
                            (study_dir / RUNNING_DIR / f"{case.case_id}.json").unlink(missing_ok=True)
                        how = f"signal {-rc}" if rc < 0 else f"exit code {rc}"
                        if attempts[case.case_id] < 2:
                            prog.note(f"worker {w.index} died ({how}) while running {case.case_id}; running it again")
                            pending.appendleft(case)
                        else:
                            reason = f"its worker died twice ({how}); see {study_dir / '.logs'}"
                            record_failure(study_dir, case.case_id, reason, engine=case.engine, np=self.np)
                            prog.finish(case, {"state": "failed", "reason": reason})
                            ran.append(case.case_id)
                    if pending and len(workers) < self.jobs:
                        start_worker()
                    continue
                kind = ev.get("event")
                if kind == "ready":
                    w.ready = True
                    assign(w)
                elif kind == "end":
                    case = w.case
                    ran.append(case.case_id)
                    prog.finish(case, ev.get("outcome") or {})
                    assign(w)
                elif kind == "error":  # the worker could not run the case at all (e.g. its spec is gone)
                    case = w.case
                    record_failure(study_dir, case.case_id, ev.get("reason", "worker error"))
                    prog.finish(case, {"state": "failed", "reason": ev.get("reason")})
                    ran.append(case.case_id)
                    assign(w)
        except BaseException:
            prog.close()
            for w in workers:
                w.stop()
            for w in workers:
                w.reap()
                if w.case is not None:
                    rec = read_json(study_dir / RUNNING_DIR / f"{w.case.case_id}.json")
                    if isinstance(rec, dict):
                        kill_recorded(rec)
            raise
        prog.close()
        return ran


# ---------------------------------------------------------------- worker process
def _set_parent_death_signal(sig: int) -> None:
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(sig), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _kill_my_engines(*_):
    me, my_group = os.getpid(), os.getpgrp()
    for pid, pgid, _start in children_of(me):
        try:
            if pgid != my_group:
                os.killpg(pgid, signal.SIGKILL)
            else:
                os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    os._exit(143)


def worker_main(study_dir: str, np: int, parent: int | None) -> int:
    """A local pool worker: a case id per line on stdin, a JSON event per line on its protocol pipe."""
    _set_parent_death_signal(signal.SIGTERM)
    signal.signal(signal.SIGTERM, _kill_my_engines)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent is not None and os.getppid() != parent:
        return 0  # the driver died before the signal was armed
    # the protocol gets the pipe; anything else that prints (engine wrappers, warnings) goes to the log
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = os.fdopen(1, "w", buffering=1)
    import demdeck.backends  # noqa: F401  - pay the imports before the first case, not during it
    import demdeck.runner  # noqa: F401
    import demdeck.tables  # noqa: F401

    proto.write(json.dumps({"event": "ready"}) + "\n")
    for line in sys.stdin:
        try:
            msg = json.loads(line)
            case_id = msg["case_id"]
        except (ValueError, KeyError):
            continue
        try:
            outcome = run_case(study_dir, case_id, np=np, timeout_s=msg.get("timeout_s"), executor="local")
            proto.write(json.dumps({"event": "end", "case_id": case_id, "outcome": _jsonable(outcome)}) + "\n")
        except DemError as exc:
            proto.write(json.dumps({"event": "error", "case_id": case_id, "reason": str(exc)}) + "\n")
    return 0


def _jsonable(d: dict) -> dict:
    return json.loads(json.dumps(d, default=str))


# ---------------------------------------------------------------- Slurm
def _which(name: str) -> str:
    exe = shutil.which(name)
    if exe is None:
        raise ExecutorError(f"{name} is not installed: --executor slurm needs a Slurm client "
                            f"(`apt-get install slurm-client`; scripts/slurm_up.sh starts a one-node cluster)")
    return exe


def squeue_tasks(job_ids: list[str]) -> dict[str, str] | None:
    """Slurm task id ("123_4") -> state ("PENDING", "RUNNING", ...) for the array jobs given; None if
    squeue is missing or does not answer."""
    exe = shutil.which("squeue")
    if exe is None:
        return None
    out: dict[str, str] = {}
    for jid in job_ids:
        try:
            proc = subprocess.run([exe, "-h", "-r", "-j", str(jid), "-o", "%i|%T"], capture_output=True,
                                  text=True, timeout=30, stdin=subprocess.DEVNULL)
        except (OSError, subprocess.TimeoutExpired):
            return None
        if proc.returncode != 0:
            if "Invalid job id" in proc.stderr:
                continue  # long gone from the controller
            return None
        for line in proc.stdout.splitlines():
            task, _, state = line.strip().partition("|")
            if task:
                out[task] = state
    return out


def _submissions(study_dir: Path) -> list[tuple[Path, dict]]:
    d = Path(study_dir) / SLURM_DIR
    subs = []
    if d.is_dir():
        for p in sorted(d.iterdir()):
            s = read_json(p / "submission.json")
            if isinstance(s, dict) and s.get("job_id"):
                subs.append((p, s))
    return subs


def slurm_active_cases(study_dir: str | Path, queue: dict[str, str] | None = None
                       ) -> dict[str, tuple[str, str]] | None:
    """Cases of the study's Slurm submissions still in the queue: case id -> (task id, state); None
    when squeue cannot tell (not installed here, or not answering). Submissions with no task left are
    marked finished and not asked about again."""
    from .fsutil import write_json_atomic

    subs = [(p, s) for p, s in _submissions(Path(study_dir)) if not s.get("finished")]
    if not subs:
        return {}
    if queue is None:
        queue = squeue_tasks([s["job_id"] for _, s in subs])
        if queue is None:
            return None
    out = {}
    for p, s in subs:
        jid = str(s["job_id"])
        left = {t: st for t, st in queue.items() if t.split("_")[0] == jid}
        if not left and time.time() - s.get("submitted", 0) > 10:
            s["finished"] = True
            write_json_atomic(p / "submission.json", s)
            continue
        for task, state in left.items():
            _, _, idx = task.partition("_")
            if idx.isdigit() and int(idx) < len(s["cases"]):
                out[s["cases"][int(idx)]] = (task, state)
    return out


class SlurmExecutor:
    name = "slurm"

    def __init__(self, *, np: int = 1, jobs: int | None = None, partition: str | None = None,
                 time_limit: str | None = None, account: str | None = None, extra_args: list[str] = (),
                 wait: bool = True, poll_s: float = 2.0, progress: bool | None = None, stream=None):
        if np < 1:
            raise DemError(f"--np must be at least 1 (got {np})")
        if jobs is not None and jobs < 1:
            raise DemError(f"--jobs must be at least 1 (got {jobs})")
        self.np, self.jobs, self.partition, self.time_limit, self.account = np, jobs, partition, time_limit, account
        self.extra_args = list(extra_args)
        self.wait, self.poll_s, self.progress, self.stream = wait, poll_s, progress, stream
        self.job_ids: list[str] = []

    def describe(self) -> str:
        where = f"partition {self.partition}" if self.partition else "default partition"
        return f"Slurm job array on the {where}, {self.np} rank(s) per case"

    def sbatch_command(self, sub_dir: Path, n: int, study_name: str) -> list[str]:
        array = f"0-{n - 1}" + (f"%{self.jobs}" if self.jobs else "")
        cmd = [_which("sbatch"), "--parsable", f"--job-name=demdeck-{study_name}", f"--array={array}",
               f"--ntasks={self.np}", "--cpus-per-task=1", "--nodes=1", f"--output={sub_dir}/task-%a.out",
               f"--chdir={sub_dir.parent.parent}"]
        if self.partition:
            cmd.append(f"--partition={self.partition}")
        if self.time_limit:
            cmd.append(f"--time={self.time_limit}")
        if self.account:
            cmd.append(f"--account={self.account}")
        return cmd + self.extra_args + [str(sub_dir / "job.sh")]

    def submit(self, study_dir: Path, cases: list[Case], timeouts: dict[str, float | None]) -> str:
        from .fsutil import write_bytes_atomic, write_json_atomic

        stamp = time.strftime("%Y%m%d-%H%M%S") + f"-{os.getpid()}"
        sub_dir = study_dir / SLURM_DIR / stamp
        sub_dir.mkdir(parents=True, exist_ok=False)
        lines = [f"{c.case_id} {timeouts.get(c.case_id) or ''}".rstrip() for c in cases]
        write_bytes_atomic(sub_dir / "cases.txt", ("\n".join(lines) + "\n").encode())
        study = read_json(study_dir / "study.json") or {}
        script = (f"#!/bin/bash\n# demdeck study {study.get('name', '')}: one case per array task\n"
                  f"exec {shlex.quote(sys.executable)} -m demdeck.executors slurm-task "
                  f"{shlex.quote(str(study_dir))} {shlex.quote(str(sub_dir / 'cases.txt'))} --np {self.np}\n")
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
            "job_id": job_id, "cases": [c.case_id for c in cases], "np": self.np, "submitted": time.time(),
            "command": cmd})
        return job_id

    def run(self, study_dir: Path, todo: list[Case], timeouts: dict[str, float | None], *,
            done_before: int = 0) -> list[str]:
        from .study import case_states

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
                    if st.state in ("done", "failed"):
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


def slurm_task_main(study_dir: str, list_file: str, np: int) -> int:
    """One Slurm array task: the case on line $SLURM_ARRAY_TASK_ID of the submission's list."""
    idx = os.environ.get("SLURM_ARRAY_TASK_ID")
    if idx is None or not idx.isdigit():
        print("demdeck slurm-task: SLURM_ARRAY_TASK_ID is not set (run it through sbatch --array)", file=sys.stderr)
        return 2
    lines = Path(list_file).read_text().splitlines()
    if int(idx) >= len(lines):
        print(f"demdeck slurm-task: no case {idx} in {list_file}", file=sys.stderr)
        return 2
    fields = lines[int(idx)].split()
    case_id = fields[0]
    timeout = float(fields[1]) if len(fields) > 1 else None
    job = f"{os.environ.get('SLURM_ARRAY_JOB_ID', '?')}_{idx}"
    print(f"demdeck: case {case_id} (task {job}) on {os.uname().nodename}, {np} rank(s)", file=sys.stderr)
    outcome = run_case(study_dir, case_id, np=np, timeout_s=timeout, executor="slurm", job=job)
    print(f"demdeck: case {case_id} {outcome['state']}" + (f": {outcome.get('reason')}" if outcome.get("reason")
                                                           else ""), file=sys.stderr)
    return 0


# ---------------------------------------------------------------- entry point of worker processes
def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m demdeck.executors",
                                 description="worker processes of demdeck sweeps (started by the executors)")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("worker", help="local pool worker: case ids on stdin")
    p.add_argument("study_dir")
    p.add_argument("--np", type=int, default=1)
    p.add_argument("--parent", type=int, default=None)
    p = sub.add_parser("slurm-task", help="one Slurm array task")
    p.add_argument("study_dir")
    p.add_argument("list_file")
    p.add_argument("--np", type=int, default=1)
    args = ap.parse_args(argv)
    try:
        if args.command == "worker":
            return worker_main(args.study_dir, args.np, args.parent)
        return slurm_task_main(args.study_dir, args.list_file, args.np)
    except StudyError as exc:
        print(f"demdeck: error: {exc}", file=sys.stderr)
        return exc.exit_code


if __name__ == "__main__":
    sys.exit(main())
