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
"""

from __future__ import annotations

import copy
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomllib

from demdeck import __version__
from demdeck.errors import DemError, SceneError, StudyError

STUDY_KEYS = ("name", "description", "base", "engine", "unset", "scene", "sweep", "cases", "run", "slurm")
CASE_OPTION_KEYS = ("engine", "timeout_s")
RUN_KEYS = ("timeout_s",)
SLURM_KEYS = ("partition", "time_limit", "account", "extra_args")
MAX_CASES = 10000
#: one-of groups in the scene: setting one member drops the others inherited from the base
EXCLUSIVE = {
    ("timestep",): {"rayleigh_fraction", "dt_s"},
    ("insertion",): {"volume_fraction", "count", "particles", "positions_file"},
}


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
    from demdeck.scene.load import read_toml

    return read_toml(path, what, StudyError)


def _split_path(key: str, where: str) -> list[str]:
    from demdeck.scene.model import NAME_RE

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
    from demdeck.scene.overrides import apply_override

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
    from demdeck.engines import ENGINES
    from demdeck.scene.load import LoadedScene, _expand_positions_file, scene_from_dict
    from demdeck.scene.overrides import parse_override

    path = Path(path)
    data, text = _read_toml(path, "study file")
    if "sweep" not in data:
        raise StudyError(f"{path} has no [sweep] table, so it is a scene, not a study: run it with "
                         f"`demdeck run`, or add a [sweep] table (it may be empty when [[cases]] lists the cases)")
    unknown = [k for k in data if k not in STUDY_KEYS]
    if unknown:
        raise StudyError(f"study field '{unknown[0]}' is not a known field (known: {', '.join(STUDY_KEYS)})")
    name = data.get("name", path.stem)
    from demdeck.scene.model import NAME_RE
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
    from demdeck.engines.prepare import check

    _, scene_id, _, est = check(loaded, engine)
    return scene_id, est


def compile_cases(cases) -> None:
    """Render every case's deck now (pure, milliseconds each): a case that cannot be rendered stops the
    sweep before any engine starts, naming the case."""
    from demdeck.engines.prepare import prepare
    from demdeck.scene.load import LoadedScene, scene_from_dict

    for c in cases:
        try:
            prepared = prepare(LoadedScene(scene=scene_from_dict(c.scene), base_dir=Path(c.base_dir)), c.engine)
        except DemError as exc:
            raise StudyError(f"case {c.case_id} ({c.label()}): {exc}") from None
        if prepared.scene_id != c.scene_id:
            raise StudyError(f"case {c.case_id}: engines.prepare gives scene id {prepared.scene_id}, the "
                             f"study expansion {c.scene_id}; studyfile._check no longer matches prepare()")


def _timeout(v, where: str) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= 1e7:
        raise StudyError(f"{where} must be a number of seconds above 0 (got {v!r})")
    return float(v)
