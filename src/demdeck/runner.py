"""The only module that starts engine processes.

`write_run_dir` lays a prepared deck out atomically (built in a temporary sibling, then renamed);
`LiggghtsRunner.run` executes it in place (cwd = run dir), shows live progress on a terminal, enforces
a timeout, diagnoses failures from the log, and always leaves `result.json` saying what happened.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from . import __version__
from .backends import Prepared
from . import calibration
from .errors import DemError, EngineFailed, EngineNotFound
from .fsutil import write_bytes_atomic, write_json_atomic
from .scene import AXES

RESULT = "result.json"
SCREEN = "screen.txt"
LOG = "log.liggghts"


def write_run_dir(prepared: Prepared, out: Path, *, overwrite: bool = False) -> Path:
    """Deck, meshes, scene.json and outputs.json into `out`, all or nothing."""
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise DemError(f"--out {out} already holds files; choose a new directory or pass --overwrite")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp-"))
    try:
        prepared.deck.write(tmp)
        (tmp / "post").mkdir(exist_ok=True)
        scene = prepared.scene.model_dump(mode="json")
        write_json_atomic(tmp / "scene.json", {"scene_id": prepared.scene_id, "engine": prepared.engine,
                                               "demdeck": __version__, "scene": scene,
                                               "estimate": prepared.estimate.as_dict()})
        write_json_atomic(tmp / "outputs.json", prepared.deck.manifest)
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


# ---------------------------------------------------------------- processor grid
def processor_grid(ranks: int, size_m: tuple[float, float, float], keep_whole: str | None) -> tuple[int, int, int]:
    """Split `ranks` across the axes that stay filled: never along `keep_whole` (the loading axis,
    along which the pack compacts and leaves ranks empty), and along the longest remaining axes."""
    best = None
    for px in range(1, ranks + 1):
        for py in range(1, ranks + 1):
            if ranks % (px * py):
                continue
            pz = ranks // (px * py)
            grid = (px, py, pz)
            if keep_whole is not None and grid[AXES.index(keep_whole)] != 1 and ranks > 1:
                continue
            sub = [s / n for s, n in zip(size_m, grid)]
            surface = sub[0] * sub[1] + sub[1] * sub[2] + sub[0] * sub[2]
            if best is None or surface < best[0] - 1e-30:
                best = (surface, grid)
    if best is None:  # only a 1-D split along keep_whole is possible (ranks prime > axes): allow it
        return processor_grid(ranks, size_m, None)
    return best[1]


def loading_axis(prepared: Prepared) -> str | None:
    scene = prepared.scene
    if scene.walls.servo is not None:
        return next(m.axis for m in scene.walls.meshes if m.name == scene.walls.servo.mesh)
    g = scene.gravity_m_s2
    return AXES[max(range(3), key=lambda i: abs(g[i]))] if any(g) else None


# ---------------------------------------------------------------- result
@dataclass
class RunResult:
    status: str                       # "completed" | "failed" | "timeout" | "interrupted"
    engine: str
    engine_version: str | None
    scene_id: str
    wall_s: float
    steps_completed: int
    total_steps: int
    np: int
    particles: int
    command: list[str]
    reason: str | None = None
    log_tail: list[str] = field(default_factory=list)
    demdeck: str = __version__
    #: engine leftovers handled after the run (LIGGGHTS' restart_forced_*.data: removed, listed here)
    leftovers: list[dict] = field(default_factory=list)
    #: damaged last dumps of a run that did not complete, set aside so the tables keep what is intact
    salvaged: list[dict] = field(default_factory=list)

    def write(self, run_dir: Path) -> None:
        # "complete": the one flag a reader needs (partial tables of a failed run say complete: false)
        write_json_atomic(run_dir / RESULT, asdict(self) | {"complete": self.status == "completed"})


_THERMO = re.compile(rb"^\s*(\d+)\s+(\d+)\s")  # thermo rows: step atoms ...
_BANNER = re.compile(r"LIGGGHTS \(Version ([^,)]+)")


def _tail(path: Path, n: int = 20) -> list[str]:
    if not path.exists():
        return []
    lines = path.read_bytes().decode("utf-8", errors="replace").splitlines()
    return lines[-n:]


#: what a full disk or a file-size limit prints (libc, VTK's writers, LIGGGHTS/LAMMPS, the shell)
_DISK_FULL = re.compile(r"No space left on device|ENOSPC|Disk quota exceeded|EDQUOT|File size limit exceeded|"
                        r"EFBIG|File too large|Ran out of disk space", re.IGNORECASE)


def diagnose(text: str) -> str | None:
    """The first reason in engine output that a run did not finish cleanly."""
    for line in text.splitlines():
        if _DISK_FULL.search(line):
            return f"the disk filled up or a file reached its size limit: {line.strip()}"
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("ERROR"):
            return s
        if "Lost atoms" in s:
            return f"atoms were lost: {s}"
        if "Segmentation fault" in s or "signal 11" in s:
            return f"the engine crashed: {s}"
    for line in text.splitlines():
        if _THERMO.match(line.encode()) and re.search(r"\b(nan|inf)\b", line, re.IGNORECASE):
            return f"a thermo value became NaN or infinite (numerical blow-up): {line.strip()}"
    for line in text.splitlines():
        if "PMIX ERROR" in line or "ORTE_ERROR" in line:  # e.g. under a small `ulimit -f`
            return f"the MPI runtime failed to start: {line.strip()}"
    return None


# ---------------------------------------------------------------- LIGGGHTS
def liggghts_binary() -> str:
    exe = shutil.which("liggghts") or ("/usr/bin/liggghts" if Path("/usr/bin/liggghts").exists() else None)
    if exe is None:
        raise EngineNotFound("LIGGGHTS is not installed: run `apt-get install liggghts` (Debian), "
                             "or `make setup`, which does it for you")
    return exe


def openmpi_launcher() -> str:
    """The OpenMPI mpirun that Debian's liggghts is linked against (not the venv's mpich one)."""
    for cand in ("/usr/bin/mpirun.openmpi", "/usr/bin/orterun", "/usr/bin/mpirun"):
        if Path(cand).exists():
            return cand
    raise EngineNotFound("mpirun (OpenMPI) is not installed: run `apt-get install openmpi-bin`")


def liggghts_env() -> dict[str, str]:
    """The environment LIGGGHTS runs in. Debian's LIGGGHTS is an OpenMPI program: at start-up PMIx
    tries munge authentication first when a munge socket exists, and a stale socket (munged stopped,
    as Slurm set-ups leave it) costs 2.2 s of retries per start (measured with strace: `liggghts -h`
    2.6 s, 0.4 s with native authentication). One machine, one user: native is what is needed.
    A value the user set is kept."""
    env = dict(os.environ)
    env.setdefault("PMIX_MCA_psec", "native")
    return env


def liggghts_version() -> str | None:
    try:
        with tempfile.TemporaryDirectory() as scratch:  # `liggghts -h` still writes a log.liggghts
            out = subprocess.run([liggghts_binary(), "-h"], capture_output=True, timeout=30,
                                 stdin=subprocess.DEVNULL, cwd=scratch, env=liggghts_env())
    except (EngineNotFound, OSError, subprocess.TimeoutExpired):
        return None
    m = _BANNER.search(out.stdout.decode("utf-8", errors="replace"))
    return m.group(1).strip() if m else None


class _Progress:
    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled, self.step, self.t0 = max(total, 1), enabled, 0, time.monotonic()
        self._last = 0.0

    def update(self, step: int) -> None:
        self.step = max(self.step, step)
        now = time.monotonic()
        if self.enabled and now - self._last > 0.2:
            self._last = now
            frac = min(self.step / self.total, 1.0)
            el = now - self.t0
            eta = f", {el / frac - el:.0f} s left" if frac > 0.02 else ""
            sys.stderr.write(f"\r  step {self.step:>{len(str(self.total))}}/{self.total} "
                             f"({100 * frac:5.1f} %) {el:.0f} s{eta}   ")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


class LiggghtsRunner:
    engine = "liggghts"

    def command(self, run_dir: Path, np: int, grid: tuple[int, int, int]) -> list[str]:
        exe = liggghts_binary()
        cmd = [exe, "-in", "in.deck", "-log", LOG]
        for name, n in zip(("px", "py", "pz"), grid):
            cmd += ["-var", name, str(n)]
        if np > 1:
            launcher = [openmpi_launcher(), "-np", str(np)]
            if hasattr(os, "geteuid") and os.geteuid() == 0:
                launcher.insert(1, "--allow-run-as-root")
            if np > (os.cpu_count() or 1):
                launcher.insert(1, "--oversubscribe")
            cmd = launcher + cmd
        # line-buffered stdout: live progress, and the last lines survive an MPI abort
        stdbuf = shutil.which("stdbuf")
        return ([stdbuf, "-oL"] if stdbuf else []) + cmd

    def run(self, run_dir: Path, prepared: Prepared, *, np: int = 1, timeout_s: float | None = None,
            progress: bool | None = None) -> RunResult:
        run_dir = Path(run_dir)
        manifest, total, cmd, prog = begin(self, run_dir, prepared, np, progress)
        forced_before = set(run_dir.glob(FORCED_RESTART))
        run = stream(cmd, run_dir, prog, timeout_s, what="LIGGGHTS", env=liggghts_env())
        rc, status, reason, atoms, write_error, wall = (run.rc, run.status, run.reason, run.atoms,
                                                        run.write_error, run.wall_s)
        text = (run_dir / SCREEN).read_bytes().decode("utf-8", errors="replace")
        version = m.group(1).strip() if (m := _BANNER.search(text)) else None  # the run's own banner
        if status == "completed":
            found = diagnose(text)
            if rc != 0 or found:
                status = "failed"
                reason = found or f"LIGGGHTS exited with code {rc}"
        status, reason, leftovers = _after_run(run_dir, status, reason, rc, prog.step, total, forced_before)
        status, reason = disk_verdict(run_dir, status, reason, write_error, run.low_space)
        res = RunResult(status=status, engine=self.engine, engine_version=version, scene_id=prepared.scene_id,
                        wall_s=round(wall, 3), steps_completed=prog.step, total_steps=total, np=np,
                        particles=atoms, command=cmd, reason=reason, log_tail=_tail(run_dir / SCREEN) if status != "completed" else [])
        res.leftovers = leftovers
        return finish(res, run_dir, manifest, wall)


def begin(runner, run_dir: Path, prepared: Prepared, np: int, progress: bool | None):
    """What both runners do first: the manifest, the step total, the command with its processor grid,
    and the progress line (on when stderr is a terminal, unless told)."""
    manifest = json.loads((run_dir / "outputs.json").read_text())
    total = int(manifest.get("total_steps", 0))
    grid = processor_grid(np, prepared.scene.domain.size_m, loading_axis(prepared))
    prog = _Progress(total, sys.stderr.isatty() if progress is None else progress)
    return manifest, total, runner.command(run_dir, np, grid), prog


def finish(res: RunResult, run_dir: Path, manifest: dict, wall: float) -> RunResult:
    """What both runners do last: set aside cut outputs of an unfinished run, write result.json, record
    the cost of a completed one, and pass a Ctrl-C on."""
    if res.status != "completed":
        res.salvaged = salvage(run_dir, manifest)  # a cut last row or dump is set aside, the rest is kept
    res.write(run_dir)
    if res.status == "completed":
        record_cost(res, run_dir, manifest, wall)
    if res.status == "interrupted":
        raise KeyboardInterrupt
    return res


def record_cost(res: RunResult, run_dir: Path, manifest: dict, wall: float) -> None:
    """Store what a completed run cost, phase by phase (calibration.py), from its thermo `cpu` column and
    the servo wall's averaged stress; a run whose log or averages cannot be read is not recorded."""
    from .parsers.log import read_thermo
    from .tables import find_log, servo_stress

    log = find_log(run_dir)
    try:
        thermo = read_thermo(log) if log is not None else None
        stress = servo_stress(run_dir)
    except (DemError, OSError, ValueError, KeyError):
        return
    if thermo is None or "cpu" not in thermo.columns:
        return
    targets = [s["target_stress_pa"] for s in manifest.get("stages", []) if s.get("target_stress_pa")]
    threshold = calibration.LOADED_FRACTION * min(targets) if targets and stress else None
    calibration.record_run(res.engine, wall, res.particles, calibration.measure_phases(thermo, stress, threshold),
                           res.np)


# ---------------------------------------------------------------- faults: signals, full disks, partial outputs
FORCED_RESTART = "restart_forced_*.data"
RESERVE = ".demdeck-reserve"
#: held in the run directory while the engine runs and freed before result.json and the tables are
#: written, so that a disk the engine filled still has room for them
RESERVE_BYTES = 1 << 20
LOW_SPACE_BYTES = 64 << 10


def _free_bytes(path: Path) -> int:
    try:
        return shutil.disk_usage(path).free
    except OSError:
        return 1 << 62


def _reserve_space(run_dir: Path) -> Path | None:
    path = run_dir / RESERVE
    size = min(RESERVE_BYTES, _free_bytes(run_dir) // 4)
    try:
        with open(path, "wb") as fh:
            try:
                os.posix_fallocate(fh.fileno(), 0, size)
            except (AttributeError, OSError):
                fh.write(b"\0" * size)
        return path
    except OSError:
        path.unlink(missing_ok=True)
        return None


def _release(reserve: Path | None) -> None:
    if reserve is not None:
        reserve.unlink(missing_ok=True)


def _signal_name(rc: int) -> str | None:
    n = -rc if rc < 0 else rc - 128 if 128 < rc < 160 else None
    try:
        return signal.Signals(n).name if n else None
    except ValueError:
        return None


def _after_run(run_dir: Path, status: str, reason: str | None, rc: int, step: int, total: int,
               forced_before: set[Path]):
    """What a plain exit code hides: signals, a run stopped early with exit code 0.
    Returns (status, reason, leftovers)."""
    where = f" at step {step} of {total}" if total else ""
    forced = sorted(set(run_dir.glob(FORCED_RESTART)) - forced_before)
    sig = _signal_name(rc)
    if status == "failed" and reason == f"LIGGGHTS exited with code {rc}" and sig:
        if sig == "SIGXFSZ":
            reason = f"a file reached the file-size limit (RLIMIT_FSIZE, ulimit -f): LIGGGHTS was stopped by SIGXFSZ{where}"
        else:
            reason = f"LIGGGHTS was killed by {sig}{where}"
    if status == "completed" and forced:
        status, reason = "failed", (f"LIGGGHTS caught SIGTERM/SIGINT and stopped early{where} (it then writes "
                                    f"{forced[0].name} and exits with code 0)")
    elif status == "completed" and total and step < total:
        status, reason = "failed", f"LIGGGHTS exited with code {rc} but stopped early{where}"
    leftovers = []
    for f in forced:
        try:
            size = f.stat().st_size
            f.unlink()
            leftovers.append({"file": f.name, "bytes": size, "action": "removed (demdeck does not restart runs)"})
        except OSError as exc:
            leftovers.append({"file": f.name, "action": f"could not remove: {exc.strerror or exc}"})
    return status, reason, leftovers


def disk_verdict(run_dir: Path, status: str, reason: str | None, write_error: OSError | None,
                 low_space: bool) -> tuple[str, str | None]:
    """A full disk fails the run (both engines run on when their writes fail, leaving cut outputs)."""
    if write_error is not None:
        return "failed", f"cannot write {SCREEN}: {write_error.strerror or write_error} (disk full?)"
    if low_space and status in ("completed", "failed"):
        return "failed", (f"the disk of the run directory is full ({_free_bytes(run_dir)} bytes free after the "
                          f"run): outputs may be cut short" + (f"; {reason}" if reason else ""))
    return status, reason


def salvage(run_dir: Path, manifest: dict) -> list[dict]:
    """After a run that did not complete: set aside what the kill (or a full disk) cut mid-write, so the
    tables are built from every intact output (and say, through result.json, that they are incomplete).
    Nothing is deleted: a cut last row of the averages file goes to post/damaged/<file>.tail, damaged
    dumps at the end of a series (empty or cut files) are moved to post/damaged/. A damaged dump
    before an intact one is left in place: that is not what a stopped run leaves, and the table refuses
    it."""
    from .errors import ParseError
    from .parsers import series
    from .parsers.stl import read_stl
    from .parsers.vtk import mesh_stress

    run_dir = Path(run_dir)
    damaged = run_dir / "post" / "damaged"
    out: list[dict] = []
    av = manifest.get("averages") or {}
    apath = run_dir / av["file"] if av.get("file") else None
    if apath is not None and apath.is_file():
        data = apath.read_bytes()
        keep = data.rstrip(b"\0")
        keep = keep[:keep.rfind(b"\n") + 1]
        if keep != data:
            damaged.mkdir(parents=True, exist_ok=True)
            tail = damaged / f"{apath.name}.tail"
            write_bytes_atomic(tail, data[len(keep):])
            write_bytes_atomic(apath, keep)
            out.append({"file": str(apath.relative_to(run_dir)), "moved_to": str(tail.relative_to(run_dir)),
                        "reason": "last row cut off (the run was stopped while writing it)"})
    for w in manifest.get("walls") or []:
        for key, check in (("vtk_pattern", mesh_stress), ("stl_pattern", read_stl)):
            if not w.get(key):
                continue
            try:
                items = series(w[key], run_dir)
            except ParseError:
                continue
            for _, last in reversed(items):  # the trailing damaged ones (a full disk leaves many)
                try:
                    check(last)
                    break
                except ParseError as exc:
                    damaged.mkdir(parents=True, exist_ok=True)
                    os.replace(last, damaged / last.name)
                    out.append({"file": str(last.relative_to(run_dir)),
                                "moved_to": str((damaged / last.name).relative_to(run_dir)), "reason": str(exc)})
    return out


def record_tables(run_dir: Path, table=None, error: str | None = None) -> dict:
    """Note in result.json what the stress tables hold: `tables.complete` is true only for a completed
    run whose table reaches the last output step the deck asks for (a well-formed but cut averages file
    cannot say so itself). Returns the note."""
    run_dir = Path(run_dir)
    try:
        result = json.loads((run_dir / RESULT).read_text())
        manifest = json.loads((run_dir / "outputs.json").read_text())
    except (OSError, ValueError):
        return {}
    every = int(manifest.get("output_every") or 0)
    total = int(manifest.get("total_steps") or 0)
    expected = total // every * every if every else total
    rows = 0 if table is None else len(table)
    last = None if table is None or not rows else int(table["step"].max())
    note = {"written": table is not None, "rows": rows, "last_step": last, "expected_last_step": expected,
            "complete": bool(result.get("status") == "completed" and table is not None and last is not None
                             and last >= expected),
            "error": error}
    result["tables"] = note
    try:
        write_json_atomic(run_dir / RESULT, result)
    except OSError:  # a full disk: result.json keeps what the runner wrote
        pass
    return note


@dataclass
class Streamed:
    """How an engine process ended, as `stream` saw it."""

    rc: int
    status: str                 # "completed" (the process ended by itself) | "timeout" | "interrupted"
    reason: str | None
    atoms: int                  # from the last thermo row
    write_error: OSError | None  # the screen file could not be written (a full disk)
    wall_s: float
    low_space: bool             # the disk was (nearly) full when the engine ended


def stream(cmd: list[str], run_dir: Path, prog: _Progress, timeout_s: float | None, *, what: str,
           env: dict | None = None) -> Streamed:
    """Run `cmd` in `run_dir` in its own session, copy its output to screen.txt while following the
    thermo rows for progress, kill its process group at the timeout or on Ctrl-C. A reserve file holds
    some disk space while the engine runs, freed after it, so that a disk the engine filled still has
    room for result.json and the tables."""
    t0 = time.monotonic()
    status, reason, atoms, write_error = "completed", None, 0, None
    reserve = _reserve_space(run_dir)
    screen = open(run_dir / SCREEN, "wb")
    try:
        proc = subprocess.Popen(cmd, cwd=run_dir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True, env=env)
    except OSError as exc:
        screen.close()
        _release(reserve)
        raise EngineNotFound(f"cannot start {what} ({exc})") from None
    timer = None
    timed_out = threading.Event()
    if timeout_s:
        def _kill():
            timed_out.set()
            _killpg(proc)
        timer = threading.Timer(timeout_s, _kill)
        timer.start()
    try:
        for line in proc.stdout:
            if write_error is None:
                try:
                    screen.write(line)
                except OSError as exc:  # disk full: keep draining the engine, say why at the end
                    write_error = exc
            m = _THERMO.match(line)
            if m:
                prog.update(int(m.group(1)))
                atoms = int(m.group(2))
        rc = proc.wait()
    except KeyboardInterrupt:
        _killpg(proc)
        proc.wait()
        rc, status, reason = -signal.SIGINT, "interrupted", "interrupted by the user (Ctrl-C)"
    finally:
        if timer:
            timer.cancel()
        try:
            screen.close()
        except OSError as exc:
            write_error = write_error or exc
        prog.close()
        low_space = _free_bytes(run_dir) < LOW_SPACE_BYTES  # measured with the reserve still held
        _release(reserve)
    if timed_out.is_set():
        status, reason = "timeout", f"stopped after the timeout of {timeout_s:g} s"
    return Streamed(rc, status, reason, atoms, write_error, time.monotonic() - t0, low_space)


def _killpg(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def runner_for(engine: str):
    if engine == "liggghts":
        return LiggghtsRunner()
    from .lammps_runner import LammpsRunner  # imported lazily: it loads the lammps module
    return LammpsRunner()


def raise_for(result: RunResult) -> None:
    if result.status != "completed":
        tail = "\n".join(result.log_tail[-8:])
        raise EngineFailed(f"{result.engine} run {result.status}: {result.reason}" + (f"\n{tail}" if tail else ""))
