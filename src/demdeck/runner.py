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
from .calibration import record_cost
from .errors import DemError, EngineFailed, EngineNotFound
from .fsutil import write_bytes_atomic, write_json_atomic  # noqa: F401 (positions.py imports it from here)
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

    def write(self, run_dir: Path) -> None:
        write_json_atomic(run_dir / RESULT, asdict(self))


_THERMO = re.compile(rb"^\s*(\d+)\s+(\d+)\s")  # thermo rows: step atoms ...
_BANNER = re.compile(r"LIGGGHTS \(Version ([^,)]+)")


def _tail(path: Path, n: int = 20) -> list[str]:
    if not path.exists():
        return []
    lines = path.read_bytes().decode("utf-8", errors="replace").splitlines()
    return lines[-n:]


def diagnose(text: str) -> str | None:
    """The first reason in engine output that a run did not finish cleanly."""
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


def liggghts_version() -> str | None:
    try:
        with tempfile.TemporaryDirectory() as scratch:  # `liggghts -h` still writes a log.liggghts
            out = subprocess.run([liggghts_binary(), "-h"], capture_output=True, timeout=30,
                                 stdin=subprocess.DEVNULL, cwd=scratch)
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
        manifest = json.loads((run_dir / "outputs.json").read_text())
        total = int(manifest.get("total_steps", 0))
        grid = processor_grid(np, prepared.scene.domain.size_m, loading_axis(prepared))
        cmd = self.command(run_dir, np, grid)
        version = liggghts_version()
        prog = _Progress(total, sys.stderr.isatty() if progress is None else progress)
        t0 = time.monotonic()
        status, reason, atoms = "completed", None, 0
        screen = open(run_dir / SCREEN, "wb")
        try:
            proc = subprocess.Popen(cmd, cwd=run_dir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
        except OSError as exc:
            screen.close()
            raise EngineNotFound(f"cannot start LIGGGHTS ({exc})") from None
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
                screen.write(line)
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
            screen.close()
            prog.close()
        wall = time.monotonic() - t0
        text = (run_dir / SCREEN).read_bytes().decode("utf-8", errors="replace")
        if timed_out.is_set():
            status, reason = "timeout", f"stopped after the timeout of {timeout_s:g} s"
        elif status == "completed":
            found = diagnose(text)
            if rc != 0 or found:
                status = "failed"
                reason = found or f"LIGGGHTS exited with code {rc}"
        res = RunResult(status=status, engine=self.engine, engine_version=version, scene_id=prepared.scene_id,
                        wall_s=round(wall, 3), steps_completed=prog.step, total_steps=total, np=np,
                        particles=atoms, command=cmd, reason=reason, log_tail=_tail(run_dir / SCREEN) if status != "completed" else [])
        res.write(run_dir)
        if status == "completed":
            record_cost(self.engine, wall, total, atoms, np)
        if status == "interrupted":
            raise KeyboardInterrupt
        return res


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
