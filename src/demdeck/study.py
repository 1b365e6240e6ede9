"""Studies: a base scene and sweep axes, expanded into cases that run in directories named by scene id.

Study file (TOML). A study file is not a scene: it has a top-level ``[sweep]`` table (possibly empty),
which is also how ``scripts/regen_golden.py`` tells the two apart::

    name = "proppant_sweep"                 # optional; default: the file's stem
    description = "..."                     # optional, one line
    base = "proppant_compression.toml"      # base scene file, relative to this file (or [scene] below)
    engine = "liggghts"                     # default engine of every case (liggghts | lammps)
    unset = ["particles.fractions"]         # dotted paths removed from the base before anything else

    [scene]                                 # with `base`: merged into the base scene, table by table
    outputs.mesh_vtk_every_steps = 2000     # (TOML dotted keys nest); without `base`: the whole scene

    [sweep]                                 # axes: dotted path -> list of values; cartesian product
    "material.proppant" = ["silica_sand", "resin_coated", "ceramic"]
    "particles.diameters_m" = [[0.0003], [0.0004], [0.0005]]
    "timestep.rayleigh_fraction" = [0.1, 0.2]   # the timestep-fraction axis is an ordinary path
    engine = ["liggghts", "lammps"]             # the engine axis (not a scene path)

    [[cases]]                               # optional explicit cases, added after the product
    "material.proppant" = "ceramic"         # dotted paths -> one value each, applied to the base
    "particles.diameters_m" = [0.0006]
    engine = "lammps"                       # optional; and `timeout_s`, this case's own time limit

    [run]
    timeout_s = 600                         # per case (the CLI's --timeout replaces it)

    [slurm]                                 # used by --executor slurm only
    partition = "demdeck"
    time_limit = "01:00:00"
    extra_args = ["--qos=normal"]           # passed to sbatch as they are

The base is changed in this order: ``unset``, the ``[scene]`` merge, the CLI's ``--set``, then each
case's axis values or case entries (these two with the scene module's ``--set`` machinery,
``apply_override``). Two rules make sweeping over one member of a one-of group work on any base: setting ``timestep.rayleigh_fraction``
drops an inherited ``timestep.dt_s`` (and the other way round), setting one of ``insertion.
volume_fraction | count | particles | positions_file`` drops the others; and setting
``particles.diameters_m`` to a single diameter drops inherited ``particles.fractions`` of another length
(a single diameter needs none). Relative paths inside the scene (mesh files, positions files) are read
from the base scene's folder (the study file's folder without ``base``).

Every case is validated (the scene model and the backend's checks) when the study is loaded, and every
case about to run is compiled before the first one starts: a study with an invalid case is refused as a
whole, naming the case. A case's identity is ``<scene id>-<engine>``; the
number of MPI ranks and the time limit are not part of it.

Study directory (``--out DIR``)::

    DIR/study.json                 the expanded study: cases, their parameters, the study file's text
    DIR/specs/<case>.json          what a worker needs to run the case (scene, engine, base folder)
    DIR/cases/<case>/              the run directory (runner.write_run_dir): in.deck, scene.json,
                                   outputs.json, result.json, post/, stress.csv/.parquet ...
    DIR/cases/<case>/case.json     the outcome, written last: state done | failed, reason, cost
    DIR/.running/<case>.json       who runs the case now (pid and host, or Slurm job), and its engine pids
    DIR/.sweep.lock                held (flock) by the one driver working on DIR
    DIR/collected.parquet|csv      `demdeck collect`: all done cases' stress tables, parameters as columns
    DIR/report/                    `demdeck report`

A case is **done** or **failed** when its ``case.json`` says so, **running** while its ``.running``
record names a live process (or a Slurm task still in the queue), and **pending** otherwise - which
includes a case whose driver or worker was killed mid-run: its half-written directory is replaced when
it runs again. Re-running a finished sweep runs nothing; failed cases rerun only with ``retry_failed``.
Because cases are keyed by content, editing the study (another diameter) and re-running runs only the
new cases.
"""

from __future__ import annotations

import copy
import fcntl
import itertools
import json
import math
import os
import signal
import socket
import sys
import time
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import __version__
from .errors import DemError, SceneError

STUDY_KEYS = ("name", "description", "base", "engine", "unset", "scene", "sweep", "cases", "run", "slurm")
CASE_OPTION_KEYS = ("engine", "timeout_s")
RUN_KEYS = ("timeout_s",)
SLURM_KEYS = ("partition", "time_limit", "account", "extra_args")
MAX_CASES = 10000

STUDY_JSON = "study.json"
CASE_JSON = "case.json"
CASES_DIR = "cases"
SPECS_DIR = "specs"
RUNNING_DIR = ".running"
LOCK_FILE = ".sweep.lock"

STATES = ("done", "failed", "running", "pending")

#: one-of groups in the scene: setting one member drops the others inherited from the base
EXCLUSIVE = {
    ("timestep",): {"rayleigh_fraction", "dt_s"},
    ("insertion",): {"volume_fraction", "count", "particles", "positions_file"},
}


class StudyError(DemError):
    """A study file or study directory is malformed, or a case in it is invalid."""

    exit_code = 2


# ---------------------------------------------------------------- model
@dataclass(frozen=True)
class Case:
    case_id: str                  # "<scene_id>-<engine>": the directory name under DIR/cases
    scene_id: str
    engine: str
    params: dict[str, Any]        # this case's own settings: dotted path (or "engine") -> value
    scene: dict                   # the validated scene (JSON form)
    base_dir: str                 # folder that relative paths in the scene are read from
    timeout_s: float | None
    particles: int                # estimate
    steps: int                    # estimate
    particle_steps: float
    predicted_wall_s: float       # with the engine's calibrated cost, one core

    def spec(self) -> dict:
        return {"case_id": self.case_id, "scene_id": self.scene_id, "engine": self.engine,
                "scene": self.scene, "base_dir": self.base_dir, "demdeck": __version__}

    def label(self) -> str:
        return ", ".join(f"{k}={_short(v)}" for k, v in self.params.items()) or self.scene["name"]


@dataclass(frozen=True)
class Study:
    name: str
    description: str
    path: Path
    text: str
    axes: dict[str, list]
    cases: tuple[Case, ...]
    timeout_s: float | None = None
    slurm: dict = field(default_factory=dict)

    def as_json(self) -> dict:
        return {
            "name": self.name, "description": self.description, "source": str(self.path),
            "study_toml": self.text, "axes": self.axes, "demdeck": __version__,
            "cases": [{"case_id": c.case_id, "scene_id": c.scene_id, "engine": c.engine, "params": c.params,
                       "scene_name": c.scene["name"], "timeout_s": c.timeout_s, "particles": c.particles,
                       "steps": c.steps, "predicted_wall_s": c.predicted_wall_s} for c in self.cases],
        }


def _short(v) -> str:
    if isinstance(v, list) and len(v) == 1:
        v = v[0]
    return json.dumps(v, separators=(",", ":")) if isinstance(v, (list, dict)) else f"{v}"


# ---------------------------------------------------------------- loading and expansion
def is_study_file(path: str | Path) -> bool:
    try:
        return "sweep" in tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def _read_toml(path: Path, what: str) -> tuple[dict, str]:
    from .scene import read_toml

    return read_toml(path, what, StudyError)


def _split_path(key: str, where: str) -> list[str]:
    from .scene import NAME_RE

    parts = key.strip().split(".")
    if not all(NAME_RE.match(p) for p in parts):
        raise StudyError(f"{where}: '{key}' must be a dotted path of scene field names, e.g. material.proppant")
    return parts


def _flatten(table: dict, prefix: str = "") -> dict[str, Any]:
    """Nested TOML tables (`outputs.every_steps = 1` nests) back to dotted keys; other values are leaves."""
    out = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _merge(base: dict, over: dict) -> dict:
    """Tables merge key by key (recursively); any other value - lists, arrays of tables - replaces."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _unset(data: dict, path: list[str]) -> None:
    node = data
    for part in path[:-1]:
        node = node.get(part)
        if not isinstance(node, dict):
            return
    node.pop(path[-1], None)


def _get(data: dict, path: list[str]):
    node = data
    for part in path:
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def apply_setting(data: dict, path: list[str], value: Any, explicit: set[tuple[str, ...]] = frozenset()) -> None:
    """`apply_override` plus the one-of rules of the module docstring. `explicit`: the paths the same
    case sets itself (an inherited member of a group is dropped, one the case sets is kept)."""
    from .scene import apply_override

    parent, leaf = tuple(path[:-1]), path[-1]
    group = EXCLUSIVE.get(parent)
    if group and leaf in group:
        node = _get(data, list(parent))
        if isinstance(node, dict):
            for other in group - {leaf}:
                if (*parent, other) not in explicit:
                    node.pop(other, None)
    if tuple(path) == ("particles", "diameters_m") and isinstance(value, list) and len(value) == 1:
        node = _get(data, ["particles"])
        if (isinstance(node, dict) and ("particles", "fractions") not in explicit
                and isinstance(node.get("fractions"), list) and len(node["fractions"]) != 1):
            node.pop("fractions")
    apply_override(data, list(path), copy.deepcopy(value))


def load_study(path: str | Path, overrides: list[str] = (), engine: str | None = None) -> Study:
    """Read, expand and validate a study file: every case's scene is validated and checked by its backend
    here (`compile_cases` renders the decks of the cases a sweep is about to run)."""
    from .backends import ENGINES
    from .scene import LoadedScene, _expand_positions_file, parse_override, scene_from_dict

    path = Path(path)
    data, text = _read_toml(path, "study file")
    if "sweep" not in data:
        raise StudyError(f"{path} has no [sweep] table, so it is a scene, not a study: run it with "
                         f"`demdeck run`, or add a [sweep] table (it may be empty when [[cases]] lists the cases)")
    unknown = [k for k in data if k not in STUDY_KEYS]
    if unknown:
        raise StudyError(f"study field '{unknown[0]}' is not a known field (known: {', '.join(STUDY_KEYS)})")
    name = data.get("name", path.stem)
    from .scene import NAME_RE
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise StudyError("study field 'name' must be a name of 1-32 letters, digits or underscores")
    description = data.get("description", "")
    if not isinstance(description, str) or "\n" in description:
        raise StudyError("study field 'description' must be one line of text")
    default_engine = engine or data.get("engine", "liggghts")
    if default_engine not in ENGINES:
        raise StudyError(f"study field 'engine' must be one of {', '.join(ENGINES)} (got {default_engine!r})")

    # base scene
    study_dir = path.resolve().parent
    scene_table = data.get("scene", {})
    if not isinstance(scene_table, dict):
        raise StudyError("study field 'scene' must be a table")
    if "base" in data:
        if not isinstance(data["base"], str):
            raise StudyError("study field 'base' must be a path to a scene file")
        base_path = (study_dir / data["base"]).resolve()
        base, _ = _read_toml(base_path, "base scene")
        if "sweep" in base:
            raise StudyError(f"base scene {base_path} is itself a study (it has a [sweep] table)")
        base_dir = base_path.parent
    else:
        if not scene_table:
            raise StudyError("a study needs a base scene: `base = \"scene.toml\"` or a [scene] table")
        base, base_dir, scene_table = copy.deepcopy(scene_table), study_dir, {}
    unset = data.get("unset", [])
    if not isinstance(unset, list) or not all(isinstance(u, str) for u in unset):
        raise StudyError("study field 'unset' must be a list of dotted paths")
    for u in unset:
        _unset(base, _split_path(u, "unset"))
    base = _merge(base, scene_table)
    for ov in overrides:
        apply_setting(base, *parse_override(ov))

    # run options
    run = data.get("run", {})
    if not isinstance(run, dict) or any(k not in RUN_KEYS for k in run):
        raise StudyError(f"study table [run] takes only {', '.join(RUN_KEYS)}")
    timeout = _timeout(run.get("timeout_s"), "[run] timeout_s")
    slurm = data.get("slurm", {})
    if not isinstance(slurm, dict) or any(k not in SLURM_KEYS for k in slurm):
        raise StudyError(f"study table [slurm] takes only {', '.join(SLURM_KEYS)}")
    if "extra_args" in slurm and not (isinstance(slurm["extra_args"], list)
                                      and all(isinstance(a, str) for a in slurm["extra_args"])):
        raise StudyError("study field 'slurm.extra_args' must be a list of strings")

    # axes and cases -> list of settings dicts
    sweep = data["sweep"]
    if not isinstance(sweep, dict):
        raise StudyError("study field 'sweep' must be a table of axes")
    axes: dict[str, list] = {}
    for key, values in sweep.items():
        if isinstance(values, dict):
            raise StudyError(f"[sweep] '{key}': quote dotted axis names (\"{key}.{next(iter(values), '')}\" = "
                             f"[...]) so TOML does not read them as a table")
        if not isinstance(values, list) or not values:
            raise StudyError(f"[sweep] '{key}' must be a non-empty list of values (one per case)")
        if key != "engine":
            _split_path(key, f"[sweep] '{key}'")
        axes[key] = values
    settings: list[dict[str, Any]] = []
    if axes:
        n = math.prod(len(v) for v in axes.values())
        if n > MAX_CASES:
            raise StudyError(f"[sweep] expands to {n} cases; at most {MAX_CASES} are allowed")
        for combo in itertools.product(*axes.values()):
            settings.append(dict(zip(axes, combo)))
    cases_in = data.get("cases", [])
    if not isinstance(cases_in, list) or not all(isinstance(c, dict) for c in cases_in):
        raise StudyError("study field 'cases' must be an array of tables ([[cases]])")
    for i, c in enumerate(cases_in):
        entry = {}
        for k, v in c.items():
            if k in CASE_OPTION_KEYS:
                entry[k] = v
            else:
                for kk, vv in (_flatten({k: v}).items() if isinstance(v, dict) else [(k, v)]):
                    _split_path(kk, f"cases[{i}] '{kk}'")
                    entry[kk] = vv
        settings.append(entry)
    if not settings:
        settings = [{}]  # an empty sweep: the base scene alone
    if len(settings) > MAX_CASES:
        raise StudyError(f"the study has {len(settings)} cases; at most {MAX_CASES} are allowed")

    cases: list[Case] = []
    seen: dict[str, int] = {}
    for i, s in enumerate(settings):
        where = f"case {i + 1} ({', '.join(f'{k}={_short(v)}' for k, v in s.items()) or 'base'})"
        scene_data = copy.deepcopy(base)
        paths = {tuple(k.split(".")) for k in s if k not in CASE_OPTION_KEYS}
        for k, v in s.items():
            if k in CASE_OPTION_KEYS:
                continue
            try:
                apply_setting(scene_data, k.split("."), v, paths)
            except SceneError as exc:
                raise StudyError(f"{where}: {exc}") from None
        eng = s.get("engine", default_engine)
        if eng not in ENGINES:
            raise StudyError(f"{where}: engine must be one of {', '.join(ENGINES)} (got {eng!r})")
        case_timeout = _timeout(s.get("timeout_s"), f"{where}: timeout_s") if "timeout_s" in s else timeout
        try:
            _expand_positions_file(scene_data, base_dir)
            scene = scene_from_dict(scene_data)
            scene_id, est = _check(LoadedScene(scene=scene, base_dir=base_dir), eng)
        except DemError as exc:
            raise StudyError(f"{where}: {exc}") from None
        cid = f"{scene_id}-{eng}"
        if cid in seen:
            continue  # two settings that give the same scene: one case
        seen[cid] = i
        params = {k: v for k, v in s.items() if k != "timeout_s"}
        cases.append(Case(case_id=cid, scene_id=scene_id, engine=eng, params=params,
                          scene=scene.model_dump(mode="json"), base_dir=str(base_dir), timeout_s=case_timeout,
                          particles=est.particles, steps=est.steps, particle_steps=est.particle_steps,
                          predicted_wall_s=est.predicted_wall_s))
    return Study(name=name, description=description, path=path.resolve(), text=text, axes=axes,
                 cases=tuple(cases), timeout_s=timeout, slurm=dict(slurm))


def _check(loaded, engine: str):
    """The scene id and estimate of a case, with every check `prepare` makes, compiling nothing."""
    from .backends import check

    _, scene_id, _, est = check(loaded, engine)
    return scene_id, est


def compile_cases(cases) -> None:
    """Render every case's deck now (pure, milliseconds each): a case that cannot be rendered stops the
    sweep before any engine starts, naming the case."""
    from .backends import prepare
    from .scene import LoadedScene, scene_from_dict

    for c in cases:
        try:
            prepared = prepare(LoadedScene(scene=scene_from_dict(c.scene), base_dir=Path(c.base_dir)), c.engine)
        except DemError as exc:
            raise StudyError(f"case {c.case_id} ({c.label()}): {exc}") from None
        if prepared.scene_id != c.scene_id:
            raise StudyError(f"case {c.case_id}: backends.prepare gives scene id {prepared.scene_id}, the "
                             f"study expansion {c.scene_id}; study.py's _check no longer matches prepare()")


def _timeout(v, where: str) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= 1e7:
        raise StudyError(f"{where} must be a number of seconds above 0 (got {v!r})")
    return float(v)


# ---------------------------------------------------------------- study directory
def read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def read_study_dir(study_dir: str | Path) -> dict:
    study_dir = Path(study_dir)
    data = read_json(study_dir / STUDY_JSON)
    if not isinstance(data, dict) or not isinstance(data.get("cases"), list):
        if not study_dir.is_dir():
            raise StudyError(f"{study_dir} does not exist")
        raise StudyError(f"{study_dir} is not a study directory (no readable {STUDY_JSON}; "
                         f"`demdeck sweep STUDY --out {study_dir}` makes one)")
    return data


def write_study_dir(study: Study, study_dir: Path) -> None:
    from .fsutil import write_json_atomic

    study_dir.mkdir(parents=True, exist_ok=True)
    for sub in (CASES_DIR, SPECS_DIR, RUNNING_DIR):
        (study_dir / sub).mkdir(exist_ok=True)
    for c in study.cases:
        spec = study_dir / SPECS_DIR / f"{c.case_id}.json"
        if read_json(spec) != c.spec():
            write_json_atomic(spec, c.spec())
    write_json_atomic(study_dir / STUDY_JSON, study.as_json())


class DriverLock:
    """The one driver (sweep) working on a study directory: an flock on DIR/.sweep.lock, which the
    kernel releases when the driver dies, however it dies."""

    def __init__(self, study_dir: Path):
        self.path = Path(study_dir) / LOCK_FILE
        self.fd = None

    def acquire(self, info: dict) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        deadline = time.monotonic() + 2.0
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    os.close(fd)
                    who = read_json(self.path) or {}
                    raise StudyError(f"another sweep is working on {self.path.parent} (pid {who.get('pid', '?')} "
                                     f"on {who.get('host', '?')}); wait for it or stop it first")
                time.sleep(0.05)
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps(info).encode())
        self.fd = fd

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    @staticmethod
    def holder(study_dir: Path) -> dict | None:
        """Who holds the lock now (None: nobody)."""
        path = Path(study_dir) / LOCK_FILE
        try:
            fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
        except OSError:
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            return None
        except BlockingIOError:
            return read_json(path) or {}
        finally:
            os.close(fd)


# ---------------------------------------------------------------- process records
def proc_start_time(pid: int) -> int | None:
    """Start time of a live process in clock ticks since boot (None if it does not exist or is a
    zombie): with the pid it names one process, so a recycled pid is not mistaken for the one recorded."""
    try:
        text = Path(f"/proc/{int(pid)}/stat").read_text()
    except (OSError, ValueError, TypeError):
        return None
    try:
        f = text[text.rindex(")") + 2:].split()
        return None if f[0] in ("Z", "X") else int(f[19])
    except (ValueError, IndexError):
        return None


def children_of(pid: int) -> list[tuple[int, int, int]]:
    """(pid, pgid, start time) of the direct children of `pid`, from /proc."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            text = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        f = text[text.rindex(")") + 2:].split()
        try:
            if int(f[1]) == pid:
                out.append((int(d), int(f[2]), int(f[19])))
        except (ValueError, IndexError):
            continue
    return out


def alive(pid: int, start: int | None) -> bool:
    st = proc_start_time(pid)
    return st is not None and (start is None or st == start)


def kill_recorded(record: dict) -> None:
    """Kill what a stale .running record names and is still alive: its engine process groups (an
    engine runs in its own session, so it outlives a killed worker) and the worker itself."""
    host = record.get("host")
    if host not in (None, socket.gethostname()):
        return
    for pid, pgid, start in record.get("children", []):
        if alive(pid, start) and pgid not in (os.getpgrp(), 0, 1):
            try:
                os.killpg(pgid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
    pid, start = record.get("pid"), record.get("pid_start")
    if pid and pid != os.getpid() and alive(pid, start):
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


class RunningRecord:
    """DIR/.running/<case>.json while a process runs the case; a thread keeps its engine pids in it."""

    def __init__(self, study_dir: Path, case_id: str, executor: str, job: str | None):
        self.path = Path(study_dir) / RUNNING_DIR / f"{case_id}.json"
        pid = os.getpid()
        self.data = {"case_id": case_id, "pid": pid, "pid_start": proc_start_time(pid),
                     "host": socket.gethostname(), "executor": executor, "job": job,
                     "started": time.time(), "children": []}
        self._stop = None

    def write(self) -> None:
        from .fsutil import write_json_atomic

        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(self.path, self.data)

    def __enter__(self):
        import threading

        self.write()
        self._stop = threading.Event()

        def watch():
            me = os.getpid()
            while not self._stop.wait(0.25):
                kids = sorted(children_of(me))
                known = {tuple(c) for c in self.data["children"]}
                if kids and not set(kids) <= known:
                    self.data["children"] = [list(k) for k in sorted(known | set(kids))]
                    try:
                        self.write()
                    except OSError:
                        pass

        self._thread = threading.Thread(target=watch, daemon=True, name="demdeck-running-record")
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=2)
        self.path.unlink(missing_ok=True)
        return False


# ---------------------------------------------------------------- running one case
def run_case(study_dir: str | Path, case_id: str, *, np: int = 1, timeout_s: float | None = None,
             executor: str = "local", job: str | None = None) -> dict:
    """Run one case of a study directory in this process, start to finish, and record its outcome.

    Lays the run directory out afresh (a half-written one from a killed run is replaced), runs the
    engine, writes the stress tables and finally ``case.json``. Any failure of the case - an engine
    error, a timeout, unreadable outputs - is recorded there with its reason and returned; only an
    interruption (KeyboardInterrupt, SystemExit) leaves the case pending.
    """
    from .fsutil import write_json_atomic

    study_dir = Path(study_dir)
    spec = read_json(study_dir / SPECS_DIR / f"{case_id}.json")
    if not isinstance(spec, dict) or spec.get("case_id") != case_id:
        raise StudyError(f"{study_dir} has no readable spec for case {case_id}")
    case_dir = study_dir / CASES_DIR / case_id
    t0 = time.time()
    outcome: dict[str, Any] = {"case_id": case_id, "engine": spec["engine"], "np": np, "executor": executor,
                               "job": job, "host": socket.gethostname(), "started": t0}
    with RunningRecord(study_dir, case_id, executor, job):
        (case_dir / CASE_JSON).unlink(missing_ok=True)
        try:
            outcome.update(_run_case(study_dir, spec, case_dir, np, timeout_s))
        except DemError as exc:
            outcome.update(state="failed", reason=str(exc).splitlines()[0])
        except Exception as exc:  # a bug must not take the sweep down; record it with the case
            traceback.print_exc(file=sys.stderr)
            outcome.update(state="failed", reason=f"internal error: {exc.__class__.__name__}: {exc}")
        outcome["finished"] = time.time()
        outcome["elapsed_s"] = round(outcome["finished"] - t0, 3)
        case_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(case_dir / CASE_JSON, outcome)
    return outcome


def _run_case(study_dir: Path, spec: dict, case_dir: Path, np: int, timeout_s: float | None) -> dict:
    from .backends import prepare
    from .runner import record_tables, runner_for, write_run_dir
    from .scene import LoadedScene, scene_from_dict
    from .tables import stress_table, write_tables

    loaded = LoadedScene(scene=scene_from_dict(spec["scene"]), base_dir=Path(spec["base_dir"]))
    prepared = prepare(loaded, spec["engine"])
    if prepared.scene_id != spec["scene_id"]:
        raise StudyError(f"case {spec['case_id']}: the scene now hashes to {prepared.scene_id} (a mesh file or "
                         f"demdeck changed since the sweep was expanded); re-run the sweep")
    write_run_dir(prepared, case_dir, overwrite=True)
    result = runner_for(spec["engine"]).run(case_dir, prepared, np=np, timeout_s=timeout_s, progress=False)
    out = {"status": result.status, "wall_s": result.wall_s, "steps_completed": result.steps_completed,
           "total_steps": result.total_steps, "particles": result.particles,
           "engine_version": result.engine_version, "tables": False}
    try:
        table = stress_table(case_dir)
        write_tables(case_dir, table)
        out["tables"] = True
        out["table_rows"] = int(len(table))
        note = record_tables(case_dir, table)  # result.json "tables": complete or not
    except (DemError, OSError) as exc:  # OSError: a full disk while writing the tables
        record_tables(case_dir, None, str(exc))
        if result.status == "completed":
            return out | {"state": "failed", "reason": f"the run completed but its tables failed: {exc}"}
        note = {}
    if result.status != "completed":
        return out | {"state": "failed", "reason": f"{result.status}: {result.reason}"}
    if note and note.get("complete") is False:
        return out | {"state": "failed", "reason": f"the run completed but its table stops at step "
                                                    f"{note.get('last_step')} of {note.get('expected_last_step')}"}
    return out | {"state": "done", "reason": None}


# ---------------------------------------------------------------- states
@dataclass
class CaseState:
    case_id: str
    state: str                 # done | failed | running | pending
    detail: str = ""           # reason of a failure, who runs it, "interrupted", "queued in Slurm ..."
    outcome: dict | None = None
    record: dict | None = None
    slurm_task: str | None = None  # the Slurm array task that holds the case, while it is in the queue


def case_states(study_dir: str | Path, case_ids: list[str] | None = None, *,
                slurm_queue: dict[str, str] | None = None) -> dict[str, CaseState]:
    """The state of each case from the files alone (plus the Slurm queue for Slurm-run cases).

    ``slurm_queue``: job-task id -> Slurm state, if the caller already has it; otherwise squeue is asked
    when some record names a Slurm job (and skipped when squeue is not installed).
    """
    study_dir = Path(study_dir)
    if case_ids is None:
        case_ids = [c["case_id"] for c in read_study_dir(study_dir)["cases"]]
    out: dict[str, CaseState] = {}
    records = {}
    for cid in case_ids:
        outcome = read_json(study_dir / CASES_DIR / cid / CASE_JSON)
        if isinstance(outcome, dict) and outcome.get("state") in ("done", "failed"):
            out[cid] = CaseState(cid, outcome["state"], outcome.get("reason") or "", outcome)
            continue
        rec = read_json(study_dir / RUNNING_DIR / f"{cid}.json")
        if isinstance(rec, dict):
            records[cid] = rec
        out[cid] = CaseState(cid, "pending", "interrupted" if (study_dir / CASES_DIR / cid).exists() else "",
                             record=rec if isinstance(rec, dict) else None)
    queued = {}
    if any(r.get("executor") == "slurm" for r in records.values()) or _has_submissions(study_dir):
        from .executors import slurm_active_cases

        queued = slurm_active_cases(study_dir, queue=slurm_queue)
    for cid, st in out.items():
        if st.state != "pending":
            continue
        rec = st.record
        if rec is not None and rec.get("executor") == "slurm":
            task = rec.get("job")
            if queued is None:
                st.state, st.detail = "running", f"Slurm task {task} (not checked: squeue does not answer here)"
                continue
            qtask, qstate = queued.get(cid, (None, None))
            if qstate is not None:
                st.state, st.detail, st.slurm_task = "running", f"Slurm task {task} on {rec.get('host')}", qtask
                continue
        elif rec is not None:
            if rec.get("host") == socket.gethostname() and alive(rec.get("pid", 0), rec.get("pid_start")):
                st.state, st.detail = "running", f"pid {rec['pid']} on {rec['host']}"
                continue
            if rec.get("host") != socket.gethostname():
                st.state, st.detail = "running", f"pid {rec.get('pid')} on {rec.get('host')} (not checked)"
                continue
        if queued and cid in queued:
            task, qstate = queued[cid]
            st.state = "running" if qstate == "RUNNING" else "pending"
            st.detail, st.slurm_task = f"Slurm task {task} {qstate.lower()}", task
    return out


def _wait_gone(record: dict, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    procs = [(p, st) for p, _, st in record.get("children", [])] + [(record.get("pid"), record.get("pid_start"))]
    while time.monotonic() < deadline and any(p and alive(p, st) for p, st in procs):
        time.sleep(0.05)


def record_failure(study_dir: str | Path, case_id: str, reason: str, **extra) -> None:
    """A case.json for a case whose own process could not write one (its worker died twice)."""
    from .fsutil import write_json_atomic

    case_dir = Path(study_dir) / CASES_DIR / case_id
    case_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(case_dir / CASE_JSON, {"case_id": case_id, "state": "failed", "reason": reason,
                                             "finished": time.time(), **extra})


def _has_submissions(study_dir: Path) -> bool:
    d = study_dir / ".slurm"
    return d.is_dir() and any(d.iterdir())


def clean_stale(study_dir: Path, states: dict[str, CaseState]) -> None:
    """Before a driver (holding the lock) runs cases: kill what stale records still name, drop the
    records, and remove half-built run directories (write_run_dir's temporary siblings)."""
    import shutil

    for st in states.values():
        if st.state != "pending" or st.slurm_task is not None:
            continue  # a case queued in Slurm is not stale: its task will lay it out
        if st.record is not None:
            if st.record.get("executor") != "slurm":
                kill_recorded(st.record)
                _wait_gone(st.record)
            (study_dir / RUNNING_DIR / f"{st.case_id}.json").unlink(missing_ok=True)
        for p in (study_dir / CASES_DIR).glob(f".{st.case_id}.tmp-*"):
            shutil.rmtree(p, ignore_errors=True)


# ---------------------------------------------------------------- the sweep
@dataclass
class SweepSummary:
    total: int
    ran: list[str]
    skipped_done: int
    states: dict[str, CaseState]
    wall_s: float

    def count(self, state: str) -> int:
        return sum(1 for s in self.states.values() if s.state == state)


def sweep(study: Study, study_dir: str | Path, executor, *, retry_failed: bool = False,
          timeout_s: float | None = None, log=None) -> SweepSummary:
    """Run the cases of `study` that are not done yet in `study_dir` with `executor`.

    Writes study.json and the specs, takes the directory's driver lock, leaves done cases alone (and
    failed ones, unless `retry_failed`), and hands the rest to the executor, costliest first.
    """
    study_dir = Path(study_dir)
    t0 = time.monotonic()
    lock = DriverLock(study_dir)
    lock.acquire({"pid": os.getpid(), "host": socket.gethostname(), "executor": executor.name,
                  "started": time.time(), "study": study.name})
    try:
        write_study_dir(study, study_dir)
        ids = [c.case_id for c in study.cases]
        states = case_states(study_dir, ids)
        if executor.name == "local":
            # with the lock held, no other driver lives: a case a local process still runs is an orphan
            # of a killed driver (its worker should be dying from the parent-death signal): stop it
            for st in states.values():
                if (st.state == "running" and st.record is not None and st.record.get("executor") != "slurm"
                        and st.record.get("host") == socket.gethostname()):
                    st.state = "pending"
        clean_stale(study_dir, {k: v for k, v in states.items() if v.state == "pending"})
        todo = [c for c in study.cases if states[c.case_id].state == "pending"
                or (states[c.case_id].state == "running" and executor.name == "slurm")
                or (retry_failed and states[c.case_id].state == "failed")]
        done = sum(1 for s in states.values() if s.state == "done")
        compile_cases(todo)
        todo.sort(key=lambda c: -c.predicted_wall_s)
        timeouts = {c.case_id: timeout_s if timeout_s is not None else c.timeout_s for c in study.cases}
        if log is not None:
            log(f"sweep {study.name}: {len(study.cases)} cases, {done} done, {len(todo)} to run "
                f"({executor.describe()})")
        ran = []
        if todo:
            ran = executor.run(study_dir, todo, timeouts, done_before=len(study.cases) - len(todo))
        states = case_states(study_dir, ids)
        return SweepSummary(len(ids), ran, done, states, time.monotonic() - t0)
    finally:
        lock.release()
