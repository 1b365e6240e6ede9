"""Stress-versus-step tables from a run directory, their plateaus, and their files.

``stress_table(run_dir)`` reads what a run wrote (never the scene): with demdeck's manifest
``outputs.json`` it follows the manifest; without one (a folder of a hand-written deck, or its
``post/`` folder) it finds the mesh VTK and STL dump series by file-name prefix.  The columns are
documented in :data:`SCHEMA` (units in the names); the plateau columns in :data:`PLATEAU_SCHEMA`.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import ParseError
from .fsutil import atomic_write
from .parsers import group_series, series
from .parsers.avetime import read_avetime
from .parsers.log import Log, read_log
from .parsers.stl import read_stl, unit_axis, wall_position_series
from .parsers.vtk import mesh_stress_series, vtk_kind

__all__ = ["SCHEMA", "PLATEAU_SCHEMA", "COLUMNS", "stress_table", "plateaus", "write_tables",
           "read_stress_table", "render_markdown"]

SCHEMA: dict[str, str] = {
    "step": "Engine timestep number (integer). Source: the step in the dump file names and the rows of "
            "the averages file.",
    "time_s": "Simulated time at `step`, s: step x dt, with dt from outputs.json `dt_s`, else from the "
              "log's `timestep` commands (piecewise if the log changes it), else the `dt_s` argument "
              "(`--dt`); an explicit `dt_s` argument overrides both.",
    "stage": "Name of the stage whose interval (first_step, last_step] holds `step` (the first stage also "
             "holds its first_step). Source: outputs.json `stages`; without a manifest `run1`, `run2`, ... "
             "from the runs in the log; empty when unknown.",
    "wall": "Wall name: outputs.json `walls[].name`; without a manifest, the dump file-name prefix "
            "(`post/mesh_400.vtk` -> `mesh`, `post/upper_400.stl` -> `upper`).",
    "normal_stress_pa": "Area-weighted mean over the wall's triangles of LIGGGHTS' per-triangle "
                        "`normal_stress_average` at this dump step, Pa: sum_i |f_i . n_i| / sum_i A_i. "
                        "Instantaneous (the dump step only; despite its name LIGGGHTS does not average it "
                        "in time), unsigned, so compressive positive for non-cohesive particles. Source: "
                        "mesh VTK dump. NaN where the wall has no VTK dump at this step.",
    "shear_stress_pa": "Area-weighted mean of the per-triangle `shear_stress_average`, Pa: "
                       "sum_i |tangential part of f_i| / sum_i A_i; instantaneous, unsigned. Source: mesh "
                       "VTK dump. NaN where there is none.",
    "mean_force_n": "Force the particles exert on the wall, component along the wall's outward direction "
                    "(minus `inward_normal`), N, averaged over every step of the output interval ending at "
                    "`step` (`fix ave/time 1 N N`). Positive = compressive (particles push the wall "
                    "outward). Source: averages file columns `<wall>.fx`, `.fy`, `.fz`. NaN where absent.",
    "mean_normal_stress_pa": "`mean_force_n` / `area_m2`, Pa: the every-step mean normal stress (the "
                             "quantity the servo controls; use it for plateaus). NaN where absent.",
    "area_m2": "Wall area used for `mean_normal_stress_pa`, m2: outputs.json `walls[].area_m2`; without a "
               "manifest the area of the VTK mesh (else of the STL mesh) at this step.",
    "wall_position_m": "Wall position along the axis of its normal, m (the unit normal signed so that its "
                       "largest component is positive: the z coordinate for a horizontal plate). From the "
                       "averages file `<wall>.x`, `.y`, `.z` (mean over the interval) where present, else "
                       "the vertex centroid of the STL dump of this step (instantaneous), else NaN.",
    "wall_position_source": "Where `wall_position_m` comes from: `averages`, `stl`, or empty.",
    "target_stress_pa": "The stage's servo target stress, Pa (outputs.json `stages[].target_stress_pa`), "
                        "on walls of kind `servo`; NaN on other walls, in stages without a target, and "
                        "without a manifest.",
}
COLUMNS = list(SCHEMA)

PLATEAU_SCHEMA: dict[str, str] = {
    "stage": "Stage name (as in the stress table).",
    "wall": "Wall name (as in the stress table).",
    "n_rows": "Rows of the stress table in the plateau window: the last ceil(fraction x n) of the "
              "stage's n rows for this wall, by step, and none before `settled_step`.",
    "settled_step": "Loading stages: the first step at which the servo wall's averaged stress came within "
                    "`tolerance` of the target (the window starts there at the earliest, for every wall of "
                    "the stage); -1 if it never did (the window is then the plain last fraction and the "
                    "plateau is not a held load). Stages without a target: -1.",
    "first_step": "First step of the window.",
    "last_step": "Last step of the window.",
    "mean_normal_stress_pa": "Mean of the table's `mean_normal_stress_pa` over the window, Pa (NaN "
                             "ignored): the plateau stress.",
    "mean_normal_stress_std_pa": "Sample standard deviation (ddof=1) of `mean_normal_stress_pa` over the "
                                 "window, Pa; NaN with fewer than 2 values.",
    "normal_stress_pa": "Mean of the table's `normal_stress_pa` (VTK, instantaneous) over the window, Pa.",
    "normal_stress_std_pa": "Sample standard deviation of `normal_stress_pa` over the window, Pa.",
    "target_stress_pa": "The servo target of the stage, Pa (NaN if none).",
    "relative_error": "(`mean_normal_stress_pa` - `target_stress_pa`) / `target_stress_pa`; NaN "
                      "without a target.",
}

_FLOAT_COLUMNS = ["time_s", "normal_stress_pa", "shear_stress_pa", "mean_force_n", "mean_normal_stress_pa",
                  "area_m2", "wall_position_m", "target_stress_pa"]
_LOG_NAMES = ("log.liggghts", "log.lammps")


# ---------------------------------------------------------------- manifest
def _need(cond: bool, path: Path, msg: str) -> None:
    if not cond:
        raise ParseError(path, msg)


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _load_manifest(path: Path) -> dict:
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ParseError(path, f"cannot read file: {e.strerror or e}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ParseError(path, f"not valid JSON: {e}", getattr(e, "lineno", None)) from None
    _need(isinstance(m, dict), path, "manifest must be a JSON object")
    dt = m.get("dt_s")
    _need(dt is None or (_number(dt) and dt > 0), path, f"dt_s must be a positive number (got {dt!r})")
    walls = m.get("walls")
    _need(isinstance(walls, list) and walls, path, "manifest needs a non-empty 'walls' list")
    names = set()
    for k, w in enumerate(walls):
        where = f"walls[{k}]"
        _need(isinstance(w, dict), path, f"{where} must be an object")
        _need(isinstance(w.get("name"), str) and w["name"], path, f"{where}.name must be a non-empty string")
        _need(w["name"] not in names, path, f"wall name {w['name']!r} appears twice")
        names.add(w["name"])
        a = w.get("area_m2")
        _need(_number(a) and a > 0, path, f"{where}.area_m2 must be a positive number (got {a!r})")
        n = w.get("inward_normal")
        _need(isinstance(n, list) and len(n) == 3 and all(_number(x) for x in n) and any(n), path,
              f"{where}.inward_normal must be 3 numbers, not all zero (got {n!r})")
        for key in ("vtk_pattern", "stl_pattern"):
            p = w.get(key)
            _need(p is None or (isinstance(p, str) and p.count("*") == 1), path,
                  f"{where}.{key} must be null or a pattern with one '*' (got {p!r})")
    av = m.get("averages")
    if av is not None:
        _need(isinstance(av, dict) and isinstance(av.get("file"), str), path, "averages.file must be a string")
        cols = av.get("columns")
        _need(isinstance(cols, list) and cols and all(isinstance(c, str) for c in cols), path,
              "averages.columns must be a non-empty list of strings")
    stages = m.get("stages") or []
    _need(isinstance(stages, list), path, "stages must be a list")
    for k, s in enumerate(stages):
        where = f"stages[{k}]"
        _need(isinstance(s, dict) and isinstance(s.get("name"), str), path, f"{where}.name must be a string")
        f, l = s.get("first_step"), s.get("last_step")
        _need(isinstance(f, int) and isinstance(l, int) and 0 <= f <= l, path,
              f"{where} needs integer first_step <= last_step")
        t = s.get("target_stress_pa")
        _need(t is None or _number(t), path, f"{where}.target_stress_pa must be a number or null")
    return m


# ---------------------------------------------------------------- helpers
def _stage_names(steps: np.ndarray, stages: list[dict]) -> np.ndarray:
    """Stage of each step: first_step < step <= last_step; the first stage also holds its first_step."""
    out = np.full(len(steps), None, dtype=object)
    for k, s in enumerate(stages):
        lo, hi = s["first_step"], s["last_step"]
        sel = (steps > lo) & (steps <= hi)
        if k == 0:
            sel |= steps == lo
        out[sel & (out == None)] = s["name"]  # noqa: E711 - elementwise on an object array
    return out


def _targets(steps: np.ndarray, stages: list[dict]) -> np.ndarray:
    names = _stage_names(steps, stages)
    by_name = {s["name"]: s.get("target_stress_pa") for s in stages}
    return np.array([np.nan if n is None or by_name.get(n) is None else float(by_name[n]) for n in names])


def _times(steps: np.ndarray, schedule: list[tuple[int, float]]) -> np.ndarray:
    """Time of each step for a timestep schedule [(from_step, dt), ...]: each dt holds from its step
    until the next entry's; time 0 is step 0 (the first dt also covers the steps before its entry)."""
    sched = sorted(schedule)
    s = steps.astype(np.float64)
    t = np.zeros(len(s), dtype=np.float64)
    for k, (start, dt) in enumerate(sched):
        a = 0.0 if k == 0 else float(start)
        b = float(sched[k + 1][0]) if k + 1 < len(sched) else np.inf
        t += dt * np.clip(s - a, 0.0, b - a)
    return t


def _project(df: pd.DataFrame, name: str, suffixes: tuple[str, str, str], vec: np.ndarray) -> np.ndarray | None:
    """sum_k df[name + suffix_k] * vec_k, skipping components where vec_k == 0; None if a needed column
    is missing."""
    total = np.zeros(len(df), dtype=np.float64)
    for suf, c in zip(suffixes, vec):
        col = f"{name}{suf}"
        if c == 0:
            continue
        if col not in df.columns:
            return None
        total += c * df[col].to_numpy(dtype=np.float64)
    return total


def find_log(folder: Path) -> Path | None:
    for d in (folder, folder.parent):
        for n in _LOG_NAMES:
            if (d / n).is_file():
                return d / n
    return None


def _empty_wall_frame() -> pd.DataFrame:
    return pd.DataFrame({"step": pd.Series(dtype=np.int64)})


def _assemble(parts: list[pd.DataFrame]) -> pd.DataFrame:
    out = _empty_wall_frame()
    for p in parts:
        out = out.merge(p, on="step", how="outer")
    return out.sort_values("step", kind="stable").reset_index(drop=True)


def _finish(frames: list[pd.DataFrame], wall_order: list[str]) -> pd.DataFrame:
    if frames:
        t = pd.concat(frames, ignore_index=True, sort=False)
    else:
        t = pd.DataFrame(columns=COLUMNS)
    for c in COLUMNS:
        if c not in t.columns:
            t[c] = np.nan
    t = t[COLUMNS]
    order = {w: k for k, w in enumerate(wall_order)}
    t = t.assign(_w=t["wall"].map(order)).sort_values(["step", "_w"], kind="stable").drop(columns="_w")
    t = t.reset_index(drop=True)
    t["step"] = t["step"].astype(np.int64)
    for c in _FLOAT_COLUMNS:
        t[c] = t[c].astype(np.float64)
    t["stage"] = t["stage"].astype(object).where(t["stage"].notna(), None)
    t["wall"] = t["wall"].astype(str)
    t["wall_position_source"] = t["wall_position_source"].fillna("").astype(str)
    return t


def _position_columns(df: pd.DataFrame, pos_avg: str, pos_stl: str) -> pd.DataFrame:
    a = df[pos_avg] if pos_avg in df.columns else pd.Series(np.nan, index=df.index)
    s = df[pos_stl] if pos_stl in df.columns else pd.Series(np.nan, index=df.index)
    df["wall_position_m"] = a.where(a.notna(), s)
    df["wall_position_source"] = np.where(a.notna(), "averages", np.where(s.notna(), "stl", ""))
    return df.drop(columns=[c for c in (pos_avg, pos_stl) if c in df.columns])


# ---------------------------------------------------------------- the table
def stress_table(run_dir: str | os.PathLike, *, dt_s: float | None = None) -> pd.DataFrame:
    """Tidy stress table of a run directory: one row per (step, wall), columns as in :data:`SCHEMA`.

    With ``run_dir/outputs.json`` (written by demdeck's backends) the walls, patterns, averages file,
    stages, areas and normals come from it; every output it promises must exist (ParseError if not).
    Without it, ``run_dir`` (or its ``post/`` folder) is searched for mesh VTK series (``*.vtk`` whose
    files hold triangles; particle and bounding-box dumps are skipped) and STL series, grouped by file
    name prefix; dt comes from ``dt_s`` or from ``log.liggghts``/``log.lammps`` in the folder or its
    parent (ParseError asking for ``--dt`` if neither gives one).
    """
    run_dir = Path(run_dir)
    if dt_s is not None and not (_number(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s must be a positive number (got {dt_s!r})")
    if not run_dir.is_dir():
        raise ParseError(run_dir, "not a directory")
    manifest = run_dir / "outputs.json"
    if manifest.is_file():
        return _table_from_manifest(run_dir, manifest, dt_s)
    return _table_from_folder(run_dir, dt_s)


def _table_from_manifest(run_dir: Path, mpath: Path, dt_arg: float | None) -> pd.DataFrame:
    m = _load_manifest(mpath)
    dt = dt_arg if dt_arg is not None else m.get("dt_s")
    if dt is None:
        raise ParseError(mpath, "manifest has no dt_s; pass --dt")
    stages = m.get("stages") or []

    avg = None
    av = m.get("averages")
    if av is not None:
        apath = run_dir / av["file"]
        if not apath.is_file():
            raise ParseError(apath, "averages file listed in outputs.json is missing")
        avg = read_avetime(apath, av["columns"])

    frames = []
    for w in m["walls"]:
        name = w["name"]
        n_in = np.asarray(w["inward_normal"], dtype=np.float64)
        n_in = n_in / np.linalg.norm(n_in)
        axis = unit_axis(n_in)
        parts = []
        if w.get("vtk_pattern"):
            items = series(w["vtk_pattern"], run_dir)
            if not items:
                raise ParseError(run_dir / w["vtk_pattern"], "no files match this VTK pattern from outputs.json")
            v = mesh_stress_series(items)
            parts.append(v[["step", "normal_stress_pa", "shear_stress_pa"]])
        if avg is not None:
            f = _project(avg, name, (".fx", ".fy", ".fz"), n_in)
            p = _project(avg, name, (".x", ".y", ".z"), axis)
            if f is not None or p is not None:
                a = pd.DataFrame({"step": avg["step"].to_numpy()})
                if f is not None:
                    a["mean_force_n"] = 0.0 - f  # 0.0 - 0.0 is +0.0, not -0.0
                if p is not None:
                    a["_pos_avg"] = p
                parts.append(a)
        if w.get("stl_pattern"):
            items = series(w["stl_pattern"], run_dir)
            if not items:
                raise ParseError(run_dir / w["stl_pattern"], "no files match this STL pattern from outputs.json")
            s = wall_position_series(items, axis=axis)
            parts.append(s[["step", "position_m"]].rename(columns={"position_m": "_pos_stl"}))
        if not parts:
            continue
        df = _assemble(parts)
        df = _position_columns(df, "_pos_avg", "_pos_stl")
        steps = df["step"].to_numpy(dtype=np.int64)
        df["wall"] = name
        df["time_s"] = steps * float(dt)
        df["stage"] = _stage_names(steps, stages)
        df["area_m2"] = float(w["area_m2"])
        if "mean_force_n" in df.columns:
            df["mean_normal_stress_pa"] = df["mean_force_n"] / float(w["area_m2"])
        df["target_stress_pa"] = _targets(steps, stages) if w.get("kind") == "servo" else np.nan
        frames.append(df)
    return _finish(frames, [w["name"] for w in m["walls"]])


def servo_stress(run_dir: str | os.PathLike) -> dict[int, float]:
    """The servo wall's averaged normal stress (Pa) at each output step, from the averages file alone
    (what the cost model needs at the end of a run: no dumps read). Empty without a servo wall."""
    run_dir = Path(run_dir)
    m = _load_manifest(run_dir / "outputs.json")
    av = m.get("averages")
    servo = [w for w in m["walls"] if w.get("kind") == "servo"]
    if av is None or not servo:
        return {}
    avg = read_avetime(run_dir / av["file"], av["columns"])
    n_in = np.asarray(servo[0]["inward_normal"], dtype=np.float64)
    f = _project(avg, servo[0]["name"], (".fx", ".fy", ".fz"), n_in / np.linalg.norm(n_in))
    if f is None:
        return {}
    return dict(zip(avg["step"].tolist(), (-f / float(servo[0]["area_m2"])).tolist()))


def _table_from_folder(run_dir: Path, dt_arg: float | None) -> pd.DataFrame:
    folders = [run_dir] + ([run_dir / "post"] if (run_dir / "post").is_dir() else [])
    vtk: dict[str, list] = {}
    stl: dict[str, list] = {}
    for folder in folders:
        for prefix, items in group_series(folder, "vtk").items():
            if vtk_kind(items[-1][1]) != "mesh":
                continue  # particle dumps, bounding boxes, foreign VTK files
            if prefix in vtk:
                raise ParseError(folder, f"VTK series {prefix!r} found in two folders; point at one of them")
            vtk[prefix] = items
        for prefix, items in group_series(folder, "stl").items():
            if prefix in stl:
                raise ParseError(folder, f"STL series {prefix!r} found in two folders; point at one of them")
            stl[prefix] = items
    if not vtk and not stl:
        raise ParseError(run_dir, "no outputs.json and no mesh VTK or STL dump series (name_<step>.vtk/.stl) "
                                  "here or in post/")

    log: Log | None = None
    lpath = find_log(run_dir)
    if lpath is not None:
        log = read_log(lpath, allow_truncated=True)
    if dt_arg is not None:
        schedule = [(0, float(dt_arg))]
    elif log is not None and log.timesteps:
        schedule = [(t.step, t.dt_s) for t in log.timesteps]
    else:
        where = f"{lpath.name} has no 'timestep' command" if lpath else "no log.liggghts or log.lammps found"
        raise ParseError(run_dir, f"cannot tell the timestep ({where}); pass --dt")
    stages = []
    if log is not None:
        for r in log.runs:
            if r.first_step is not None:
                stages.append(dict(name=f"run{r.index + 1}", first_step=r.first_step, last_step=r.last_step,
                                   target_stress_pa=None))

    frames = []
    names = sorted(set(vtk) | set(stl))
    for name in names:
        parts = []
        if name in vtk:
            v = mesh_stress_series(vtk[name])
            parts.append(v[["step", "normal_stress_pa", "shear_stress_pa", "area_m2"]])
        if name in stl:
            first = read_stl(stl[name][-1][1])
            if first.normal_coherence > 0.99:
                s = wall_position_series(stl[name], axis=first.normal)
                s = s.rename(columns={"position_m": "_pos_stl"})
            else:  # not a flat wall: no meaningful axis
                s = wall_position_series(stl[name])
                s["_pos_stl"] = np.nan
            cols = ["step", "_pos_stl"] + ([] if name in vtk else ["area_m2"])
            parts.append(s[cols])
        df = _assemble(parts)
        df = _position_columns(df, "_pos_avg", "_pos_stl")
        steps = df["step"].to_numpy(dtype=np.int64)
        df["wall"] = name
        df["time_s"] = _times(steps, schedule)
        df["stage"] = _stage_names(steps, stages) if stages else None
        df["target_stress_pa"] = np.nan
        frames.append(df)
    return _finish(frames, names)


# ---------------------------------------------------------------- plateaus
def plateaus(table: pd.DataFrame, fraction: float = 0.5, tolerance: float = 0.05) -> pd.DataFrame:
    """Per stage and wall: mean and std of ``mean_normal_stress_pa`` and ``normal_stress_pa`` over the
    last ``fraction`` of the stage's rows (by step) once the servo has settled, the servo target and the
    relative error.

    A loading stage starts with the platen's approach; averaging it in would mix the approach with the
    held load. So in a stage with a servo target the window never starts before the first step at which
    the servo wall's averaged stress is within ``tolerance`` of its target (``settled_step``).

    Columns as in :data:`PLATEAU_SCHEMA`; stages ordered by their first step, walls in the order they
    first appear in ``table``.  Rows without a stage are left out.
    """
    if not (_number(fraction) and 0 < fraction <= 1):
        raise ValueError(f"fraction must be in (0, 1] (got {fraction!r})")
    missing = {"step", "stage", "wall", "mean_normal_stress_pa", "normal_stress_pa",
               "target_stress_pa"} - set(table.columns)
    if missing:
        raise ValueError(f"table lacks columns {sorted(missing)}")
    rows = []
    t = table[table["stage"].notna()]
    stage_order = list(t.groupby("stage", sort=False)["step"].min().sort_values(kind="stable").index)
    wall_order = list(dict.fromkeys(t["wall"]))
    for stage in stage_order:
        settled = _settled_step(t[t["stage"] == stage], tolerance)
        for wall in wall_order:
            g = t[(t["stage"] == stage) & (t["wall"] == wall)].sort_values("step", kind="stable")
            if g.empty:
                continue
            k = max(1, math.ceil(fraction * len(g)))
            win = g.iloc[len(g) - k:]
            if settled >= 0:
                win = win[win["step"] >= settled]
            mns = win["mean_normal_stress_pa"].astype(float)
            ns = win["normal_stress_pa"].astype(float)
            targets = win["target_stress_pa"].astype(float).dropna()
            target = float(targets.iloc[-1]) if len(targets) else np.nan
            mean = float(mns.mean()) if mns.notna().any() else np.nan
            rows.append(dict(
                stage=stage, wall=wall, n_rows=len(win), settled_step=settled,
                first_step=int(win["step"].iloc[0]), last_step=int(win["step"].iloc[-1]),
                mean_normal_stress_pa=mean,
                mean_normal_stress_std_pa=float(mns.std(ddof=1)) if mns.notna().sum() > 1 else np.nan,
                normal_stress_pa=float(ns.mean()) if ns.notna().any() else np.nan,
                normal_stress_std_pa=float(ns.std(ddof=1)) if ns.notna().sum() > 1 else np.nan,
                target_stress_pa=target,
                relative_error=(mean - target) / target if np.isfinite(target) and target != 0 else np.nan,
            ))
    out = pd.DataFrame(rows, columns=list(PLATEAU_SCHEMA))
    return out.astype({"n_rows": np.int64, "settled_step": np.int64, "first_step": np.int64,
                       "last_step": np.int64})


def _settled_step(stage_rows: pd.DataFrame, tolerance: float) -> int:
    """First step where a servo wall's averaged stress is within `tolerance` of its target; -1 if none."""
    servo = stage_rows[stage_rows["target_stress_pa"].notna()].sort_values("step", kind="stable")
    if servo.empty:
        return -1
    err = (servo["mean_normal_stress_pa"] - servo["target_stress_pa"]).abs() / servo["target_stress_pa"].abs()
    hit = servo["step"][err <= tolerance]
    return int(hit.iloc[0]) if len(hit) else -1


# ---------------------------------------------------------------- files
def write_tables(run_dir: str | os.PathLike, table: pd.DataFrame) -> tuple[Path, Path]:
    """Write ``stress.csv`` and ``stress.parquet`` into ``run_dir`` atomically (a temporary file in the
    same folder, then ``os.replace``): a reader never sees a half-written table.  Returns both paths."""
    run_dir = Path(run_dir)
    csv, parquet = run_dir / "stress.csv", run_dir / "stress.parquet"
    atomic_write(csv, lambda p: table.to_csv(p, index=False))
    atomic_write(parquet, lambda p: table.to_parquet(p, index=False))
    return csv, parquet


def read_stress_table(path: str | os.PathLike) -> pd.DataFrame:
    """Read a table written by :func:`write_tables` (``.csv`` or ``.parquet``) with its dtypes."""
    path = Path(path)
    try:
        if path.suffix == ".parquet":
            t = pd.read_parquet(path)
        else:
            t = pd.read_csv(path, dtype={"stage": object, "wall": str, "wall_position_source": str},
                            keep_default_na=False, na_values={c: [""] for c in _FLOAT_COLUMNS})
    except (OSError, ValueError) as e:
        raise ParseError(path, f"cannot read stress table: {e}") from None
    missing = [c for c in COLUMNS if c not in t.columns]
    if missing:
        raise ParseError(path, f"not a stress table: missing columns {missing}")
    t["stage"] = t["stage"].astype(object).where(t["stage"].notna() & (t["stage"] != ""), None)
    return _finish([t], list(dict.fromkeys(t["wall"])))


# ---------------------------------------------------------------- markdown
def _fmt(v, digits: int) -> str:
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return "" if np.isnan(v) else str(v)
        return f"{v:.{digits}g}"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return str(v).replace("|", "\\|")


def render_markdown(table: pd.DataFrame, columns: list[str] | None = None, digits: int = 6) -> str:
    """A Markdown pipe table of ``table`` (for ``demdeck table --format markdown``).

    Numbers with ``digits`` significant digits, NaN and None as empty cells; numeric columns are
    right-aligned.
    """
    cols = list(columns) if columns is not None else list(table.columns)
    missing = [c for c in cols if c not in table.columns]
    if missing:
        raise ValueError(f"table lacks columns {missing}")
    numeric = [pd.api.types.is_numeric_dtype(table[c]) for c in cols]
    lines = ["| " + " | ".join(_fmt(c, digits) for c in cols) + " |",
             "|" + "|".join("---:" if n else ":---" for n in numeric) + "|"]
    for row in table[cols].itertuples(index=False, name=None):
        lines.append("| " + " | ".join(_fmt(v, digits) for v in row) + " |")
    return "\n".join(lines) + "\n"
