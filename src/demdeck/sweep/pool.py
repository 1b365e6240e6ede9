"""Where a study's cases run: a local pool of worker processes (default) or a Slurm job array.

Both run each case with :func:`demdeck.sweep.cases.run_case` in a process of its own, so the state of a
study lives in its directory alone and any driver can pick up where another stopped.

**Local** (``LocalExecutor``): ``jobs`` worker processes (default: cores // ranks per case), each a
``python -m demdeck.sweep.worker worker DIR`` that takes cases one at a time over a pipe, costliest case
first (the estimate's particle-steps), so the last cases to finish are short. A worker runs in its own
session and dies with the driver (``PR_SET_PDEATHSIG``), killing its engine first: a driver killed by
SIGKILL leaves nothing running. A worker killed while running a case is replaced and the case run once
more; the next driver also kills any engine a dead worker left (the pids are in the case's
``.running`` record). Ctrl-C stops the workers and their engines; what is done stays done. Progress: on
a terminal one line - cases done of total, failed, and each running case's step of its total (read from
the engine's averages file); otherwise one line per finished case and a status line every 30 s.
"""

from __future__ import annotations

import json
import os
import queue as queue_mod
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path

from demdeck.errors import DemError, ExecutorError
from demdeck.sweep.progress import Progress
from demdeck.sweep.state import RUNNING_DIR, kill_recorded, read_json, record_failure
from demdeck.sweep.studyfile import Case

LOST_GRACE_S = 20.0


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
        cmd = [sys.executable, "-m", "demdeck.sweep.worker", "worker", str(study_dir), "--np", str(np),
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
