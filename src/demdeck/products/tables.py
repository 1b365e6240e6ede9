"""Stress-versus-step tables from a run directory, their plateaus, and their files.

``stress_table(run_dir)`` reads what a run wrote (never the scene): with demdeck's manifest
``outputs.json`` it follows the manifest; without one (a folder of a hand-written deck, or its
``post/`` folder) it finds the mesh VTK and STL dump series by file-name prefix.  The columns are
documented in :data:`SCHEMA` (units in the names); the plateau columns in :data:`PLATEAU_SCHEMA`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..engines import ENGINES
from ..rundir.handle import RunDir, run_dir_of
from ..errors import ParseError
from ..fsutil import atomic_write
from ..parsers import group_series, series
from ..parsers.log import Log, read_log
from ..parsers.stl import read_stl, unit_axis, wall_position_series
from ..parsers.vtk import mesh_stress_series, vtk_kind
from demdeck.rundir.averages import joined_averages, project
from demdeck.rundir.markers import find_log, real_stages
from demdeck.rundir.names import MANIFEST, STRESS_CSV, STRESS_PARQUET

__all__ = ["SCHEMA", "PLATEAU_SCHEMA", "PARTICLE_SCHEMA", "COLUMNS", "stress_table", "plateaus", "write_tables",
           "read_stress_table", "render_markdown", "particle_table", "NoWallOutputs", "empty_table_note"]

SCHEMA: dict[str, str] = {
    "step": "Engine timestep number (integer). Source: the step in the dump file names and the rows of "
            "the averages file.",
    "time_s": "Simulated time at `step`, s: step x dt, with dt from outputs.json `dt_s` (piecewise by the "
              "deck's `demdeck timestep DT from step N` markers with timestep.per_phase), else from the "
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


# ---------------------------------------------------------------- manifest
def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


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
def stress_table(run_dir: str | os.PathLike | RunDir, *, dt_s: float | None = None) -> pd.DataFrame:
    """Tidy stress table of a run directory: one row per (step, wall), columns as in :data:`SCHEMA`.

    With ``run_dir/outputs.json`` (written by demdeck's backends) the walls, patterns, averages file,
    stages, areas and normals come from it; every output it promises must exist (ParseError if not).
    Without it, ``run_dir`` (or its ``post/`` folder) is searched for mesh VTK series (``*.vtk`` whose
    files hold triangles; particle and bounding-box dumps are skipped) and STL series, grouped by file
    name prefix; dt comes from ``dt_s`` or from ``log.liggghts``/``log.lammps`` in the folder or its
    parent (ParseError asking for ``--dt`` if neither gives one). A `RunDir` handle (a pipeline's) is read
    through: its manifest and markers are read once for all the steps that need them.
    """
    rd = run_dir_of(run_dir)
    run_dir = rd.path
    if dt_s is not None and not (_number(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s must be a positive number (got {dt_s!r})")
    if not run_dir.is_dir():
        raise ParseError(run_dir, "not a directory")
    manifest = run_dir / MANIFEST
    if manifest.is_file():
        return _table_from_manifest(rd, manifest, dt_s)
    return _table_from_folder(run_dir, dt_s)


def _table_from_manifest(rd: RunDir, mpath: Path, dt_arg: float | None) -> pd.DataFrame:
    run_dir = rd.path
    m = rd.manifest
    if not m.walls:
        raise ParseError(mpath, "manifest needs a non-empty 'walls' list: the deck writes no wall output to table")
    dt = dt_arg if dt_arg is not None else m.dt_s
    if dt is None:
        raise ParseError(mpath, "manifest has no dt_s; pass --dt")
    marks = rd.marks
    stages = real_stages([s.model_dump() for s in m.stages], marks)
    # a time step per phase: the deck's own markers of each change (before the first, the loose phases')
    schedule = ([(0, float(dt))] if dt_arg is not None or not m.phase_dt_s
                else [(0, m.phase_dt_s["loose"]), *marks.timesteps])

    avg = None
    if m.averages is not None:
        avg = joined_averages(run_dir, m, rd.resume_parts)

    frames = []
    for w in m.walls:
        name = w.name
        n_in = np.asarray(w.inward_normal, dtype=np.float64)
        n_in = n_in / np.linalg.norm(n_in)
        axis = unit_axis(n_in)
        parts = []
        if w.vtk_pattern:
            items = series(w.vtk_pattern, run_dir)
            if not items:
                raise ParseError(run_dir / w.vtk_pattern, "no files match this VTK pattern from outputs.json")
            v = mesh_stress_series(items)
            parts.append(v[["step", "normal_stress_pa", "shear_stress_pa"]])
        if avg is not None:
            f = project(avg, name, (".fx", ".fy", ".fz"), n_in)
            p = project(avg, name, (".x", ".y", ".z"), axis)
            if f is not None or p is not None:
                a = pd.DataFrame({"step": avg["step"].to_numpy()})
                if f is not None:
                    a["mean_force_n"] = 0.0 - f  # 0.0 - 0.0 is +0.0, not -0.0
                if p is not None:
                    a["_pos_avg"] = p
                parts.append(a)
        if w.stl_pattern:
            items = series(w.stl_pattern, run_dir)
            if not items:
                raise ParseError(run_dir / w.stl_pattern, "no files match this STL pattern from outputs.json")
            s = wall_position_series(items, axis=axis)
            parts.append(s[["step", "position_m"]].rename(columns={"position_m": "_pos_stl"}))
        if not parts:
            continue
        df = _assemble(parts)
        df = _position_columns(df, "_pos_avg", "_pos_stl")
        steps = df["step"].to_numpy(dtype=np.int64)
        df["wall"] = name
        df["time_s"] = _times(steps, schedule)
        df["stage"] = _stage_names(steps, stages)
        df["area_m2"] = float(w.area_m2)
        if "mean_force_n" in df.columns:
            df["mean_normal_stress_pa"] = df["mean_force_n"] / float(w.area_m2)
        df["target_stress_pa"] = _targets(steps, stages) if w.kind == "servo" else np.nan
        frames.append(df)
    table = _finish(frames, [w.name for w in m.walls])
    # the deck's own settling: plateaus() holds each settled stage's plateau window from here
    table.attrs["plateau_from"] = marks.settled_plateaus
    table.attrs["capped"] = sorted(marks.capped)
    return table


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
        raise NoWallOutputs(run_dir, no_wall_outputs_message(run_dir))

    log: Log | None = None
    lpath = find_log(run_dir, ENGINES)   # a hand-written deck's folder: any engine's log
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
    split: dict[str, pd.DataFrame] = {}  # one STL series holding several meshes: one wall per mesh
    for prefix in list(stl):
        walls = _split_stl_series(run_dir, prefix, stl[prefix])
        if walls:
            del stl[prefix]
            for wname, df in walls.items():
                stl[wname], split[wname] = [], df
    names = sorted(set(vtk) | set(stl))
    for name in names:
        parts = []
        if name in vtk:
            v = mesh_stress_series(vtk[name])
            parts.append(v[["step", "normal_stress_pa", "shear_stress_pa", "area_m2"]])
        if name in stl and name in split:
            parts.append(split[name][["step", "_pos_stl", "area_m2"]] if name not in vtk
                         else split[name][["step", "_pos_stl"]])
        elif name in stl:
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
def plateaus(table: pd.DataFrame, fraction: float = 0.5, tolerance: float = 0.05,
             plateau_from: dict[str, int] | None = None) -> pd.DataFrame:
    """Per stage and wall: mean and std of ``mean_normal_stress_pa`` and ``normal_stress_pa`` over the
    last ``fraction`` of the stage's rows (by step) once the servo has settled, the servo target and the
    relative error.

    A loading stage starts with the platen's approach; averaging it in would mix the approach with the
    held load. So in a stage with a servo target the window never starts before the first step at which
    the servo wall's averaged stress is within ``tolerance`` of its target (``settled_step``).

    A stage that ended when the deck found its servo settled (until = "settled") has a plateau window
    of its own: the rows after ``plateau_from[stage]`` (the log's `plateau from` marker; by default the
    table's ``attrs["plateau_from"]``, which stress_table sets), and that step is its ``settled_step``.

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
    held = dict(table.attrs.get("plateau_from") or {}) if plateau_from is None else dict(plateau_from)
    for stage in stage_order:
        own = held.get(stage)
        settled = int(own) if own is not None else _settled_step(t[t["stage"] == stage], tolerance)
        for wall in wall_order:
            g = t[(t["stage"] == stage) & (t["wall"] == wall)].sort_values("step", kind="stable")
            if g.empty:
                continue
            if own is not None and (g["step"] > own).any():
                win = g[g["step"] > own]
            else:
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
    csv, parquet = run_dir / STRESS_CSV, run_dir / STRESS_PARQUET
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


# ---------------------------------------------------------------- folders without wall outputs
class NoWallOutputs(ParseError):
    """A folder without outputs.json and without mesh VTK or STL dumps: there is no wall stress to table
    (`particle_table` may still table its particle dumps)."""


def _deck_text(folder: Path) -> str:
    """The text of the hand-written deck(s) next to a folder's outputs (``in.*`` here or in the parent)."""
    texts = []
    for d in (folder, folder.parent):
        for p in sorted(d.glob("in.*")):
            if p.is_file() and p.stat().st_size < 1 << 20:
                texts.append(p.read_bytes().decode("utf-8", errors="replace"))
        if texts:
            break
    return "\n".join(texts)


def no_wall_outputs_message(folder: Path) -> str:
    """Why a hand-written deck's folder has no stress to table, and what to add to the deck."""
    import re

    deck = _deck_text(Path(folder))
    primitive = re.findall(r"^\s*fix\s+(\S+)\s+\S+\s+wall/gran\b[^\n]*\bprimitive\b", deck, re.MULTILINE)
    why = (f"its walls are primitive wall/gran walls ({', '.join(primitive[:6])}"
           + (", ..." if len(primitive) > 6 else "") + "), and primitive walls dump no forces"
           if primitive else "the deck dumps no wall forces")
    return (f"no outputs.json and no mesh VTK or STL dump series (name_<step>.vtk/.stl) here or in post/: "
            f"{why}; to table wall stress, make the wall a mesh (`fix plate all mesh/surface file plate.stl "
            f"type 1` used by `fix w all wall/gran ... mesh n_meshes 1 meshes plate`) and dump it with "
            f"`dump d all mesh/gran/VTK 1000 post/mesh_*.vtk stress plate`, or average a wall force into a "
            f"file (`fix f all ave/time 1 1000 1000 f_plate[1] f_plate[2] f_plate[3] file post/wall_forces.txt`)")


PARTICLE_SCHEMA: dict[str, str] = {
    "step": "Step of the particle dump (from its file name).",
    "time_s": "step x dt (dt from the log's `timestep` commands, piecewise if it changes them, or --dt); NaN "
              "when unknown.",
    "particles": "Number of particles in the dump.",
    "kinetic_energy_j": "Translational kinetic energy sum_i m_i |v_i|^2 / 2, J: from the dump's `mass` (or "
                        "`density` and `radius`) and velocities where it has them, else the log's thermo "
                        "`ke` at this step; NaN where neither is there.",
    "kinetic_energy_source": "`dump` or `log` (or empty): where `kinetic_energy_j` comes from.",
    "solid_volume_m3": "Sum of the spheres' volumes 4/3 pi r^3, m3.",
    "bbox_volume_m3": "Volume of the particles' bounding box (each centre +- its radius), m3.",
    "packing_fraction_bbox": "`solid_volume_m3` / `bbox_volume_m3`: a packing estimate (biased low by the "
                             "loose layer at the free surface and the gaps at the box's walls).",
    "mean_coordination": "Mean number of touching neighbours per particle (pairs closer than the sum of "
                         "their radii, x 2 / particles; particle-wall contacts not counted); NaN above "
                         "20000 particles.",
}


def _coordination(xyz: np.ndarray, r: np.ndarray) -> float:
    n = len(r)
    if n == 0 or n > 20000:
        return float("nan")
    contacts = 0
    for i0 in range(0, n, 1000):  # chunked all-pairs: fine for the few thousand grains of a tutorial
        d = np.linalg.norm(xyz[i0:i0 + 1000, None, :] - xyz[None, :, :], axis=2)
        touch = d < (r[i0:i0 + 1000, None] + r[None, :])
        idx = np.arange(i0, min(i0 + 1000, n))
        touch[np.arange(len(idx)), idx] = False
        contacts += int(touch.sum())
    return contacts / n  # each pair counted from both sides: 2 x pairs / n


def particle_table(folder: str | os.PathLike, *, dt_s: float | None = None,
                   pattern: str | None = None) -> pd.DataFrame:
    """Per particle-dump step of a folder (or its post/): particle count, kinetic energy, a bounding-box
    packing estimate and the mean coordination; columns as in :data:`PARTICLE_SCHEMA`. The dumps are
    recognised by their content (VTK POLYDATA with vertices), whatever their names, or given by
    ``pattern`` (one ``*``, relative to ``folder``). ParseError if there are none."""
    from ..parsers.vtk import read_particles_vtk

    folder = Path(folder)
    items = particle_series(folder, pattern)
    log = None
    lpath = find_log(folder, ENGINES)
    if lpath is not None:
        try:
            log = read_log(lpath, allow_truncated=True)
        except ParseError:
            log = None
    schedule = ([(0, float(dt_s))] if dt_s is not None else
                [(t.step, t.dt_s) for t in log.timesteps] if log is not None and log.timesteps else None)
    ke_log = {}
    if log is not None and "ke" in log.thermo.columns:
        ke_log = dict(zip(log.thermo["step"].astype(int), log.thermo["ke"].astype(float)))
    rows = []
    for step, path in items:
        d = read_particles_vtk(path)
        r = d["radius"].to_numpy(float) if "radius" in d.columns else None
        v2 = (d["vx"] ** 2 + d["vy"] ** 2 + d["vz"] ** 2).to_numpy(float) if {"vx", "vy", "vz"} <= set(d.columns) else None
        ke, src = float("nan"), ""
        if v2 is not None and "mass" in d.columns:
            ke, src = float(0.5 * (d["mass"].to_numpy(float) * v2).sum()), "dump"
        elif v2 is not None and r is not None and "density" in d.columns:
            ke, src = float(0.5 * (d["density"].to_numpy(float) * 4 / 3 * np.pi * r ** 3 * v2).sum()), "dump"
        elif step in ke_log:
            ke, src = ke_log[step], "log"
        solid = bbox = coord = float("nan")
        if r is not None and len(d):
            xyz = d[["x", "y", "z"]].to_numpy(float)
            solid = float((4 / 3 * np.pi * r ** 3).sum())
            bbox = float(np.prod((xyz + r[:, None]).max(axis=0) - (xyz - r[:, None]).min(axis=0)))
            coord = _coordination(xyz, r)
        rows.append(dict(step=step, particles=len(d),
                         kinetic_energy_j=ke, kinetic_energy_source=src, solid_volume_m3=solid,
                         bbox_volume_m3=bbox,
                         packing_fraction_bbox=solid / bbox if bbox and bbox > 0 else float("nan"),
                         mean_coordination=coord))
    df = pd.DataFrame(rows, columns=list(PARTICLE_SCHEMA)).astype({"step": np.int64, "particles": np.int64})
    df["time_s"] = _times(df["step"].to_numpy(), schedule) if schedule else np.nan   # the dumps' steps at once
    return df


def particle_series(folder: Path, pattern: str | None = None) -> list[tuple[int, Path]]:
    """The particle dump series of a folder (or its post/), by content: the one VTK series whose files
    are particle dumps (bounding-box files are not); ParseError if there is none or more than one."""
    folder = Path(folder)
    if pattern is not None:
        items = series(pattern, folder)
        if not items:
            raise ParseError(folder / pattern, "no files match this pattern")
        return items
    found: dict[str, list] = {}
    for d in [folder] + ([folder / "post"] if (folder / "post").is_dir() else []):
        for prefix, items in group_series(d, "vtk").items():
            if vtk_kind(items[-1][1]) == "particles":
                found[str((d / prefix).relative_to(folder))] = items
    if not found:
        raise ParseError(folder, "no particle dump series here or in post/ (VTK files of `dump custom/vtk`)")
    if len(found) > 1:
        raise ParseError(folder, f"several particle dump series ({', '.join(sorted(found))}); choose one with "
                                 f"--pattern, e.g. --pattern '{sorted(found)[0]}_*.vtk'")
    return next(iter(found.values()))


def empty_table_note(table: pd.DataFrame) -> str | None:
    """What a stress table lacks, in one sentence: no rows, no stress column with a value, no position."""
    if table.empty:
        return "the table is empty: no dump step was found"
    stress = [c for c in ("normal_stress_pa", "shear_stress_pa", "mean_normal_stress_pa") if table[c].notna().any()]
    if stress:
        return None
    note = ("the table holds no stress: every stress column is empty, because STL dumps carry no forces "
            "(only the walls' positions); add `dump d all mesh/gran/VTK N post/mesh_*.vtk stress MESHFIX` "
            "to the deck for wall stresses")
    if not table["wall_position_m"].notna().any():
        note += ", and no wall position either (a wall position needs a flat wall)"
    return note


# ---------------------------------------------------------------- STL dumps of several meshes
def _components(tris: np.ndarray) -> list[np.ndarray]:
    """Triangle indices of each connected piece (triangles sharing a vertex), by first triangle."""
    n = len(tris)
    _, inv = np.unique(np.round(tris.reshape(-1, 3), 12), axis=0, return_inverse=True)
    inv = inv.reshape(n, 3)
    parent = list(range(n))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    owner: dict[int, int] = {}
    for t in range(n):
        for v in inv[t]:
            v = int(v)
            if v in owner:
                ra, rb = find(owner[v]), find(t)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
            else:
                owner[v] = t
    roots = np.array([find(t) for t in range(n)])
    return [np.flatnonzero(roots == r) for r in sorted(set(roots.tolist()))]


def _deck_meshes(folder: Path) -> list[tuple[str, int]]:
    """(fix id, triangle count) of each `fix ... mesh/surface file F` of the deck, in deck order; empty
    when a mesh file cannot be found or counted."""
    import re

    from ..parsers.stl import validate_stl

    out = []
    text = _deck_text(folder)
    for m in re.finditer(r"^\s*fix\s+(\S+)\s+\S+\s+mesh/surface\S*\s+file\s+(\S+)", text, re.MULTILINE):
        f = next((b / m.group(2) for b in (folder, folder.parent) if (b / m.group(2)).is_file()), None)
        if f is None:
            return []
        try:
            out.append((m.group(1), len(validate_stl(f))))
        except ParseError:  # e.g. a hand-made ASCII STL without its last newline: count its facets
            n = f.read_bytes().lower().count(b"facet normal")
            if not n:
                return []
            out.append((m.group(1), n))
    return out


def _split_stl_series(folder: Path, prefix: str, items: list) -> dict[str, pd.DataFrame] | None:
    """A `dump mesh/stl` series that holds several meshes in one solid (LIGGGHTS writes every mesh into
    each file): one position/area frame per mesh, named by the deck's mesh fix ids where their triangle
    counts match the pieces in order, else `<prefix>_1`, `<prefix>_2`, ...; None for a single mesh."""
    from ..parsers.stl import validate_stl

    last = validate_stl(items[-1][1])
    comps = _components(last)
    if len(comps) < 2:
        return None
    deck = _deck_meshes(folder)
    names = ([d[0] for d in deck] if [len(c) for c in comps] == [d[1] for d in deck]
             else [f"{prefix}_{k + 1}" for k in range(len(comps))])
    rows: dict[str, list] = {n: [] for n in names}
    for step, path in items:
        tris = validate_stl(path)
        if len(tris) != len(last):
            raise ParseError(path, f"has {len(tris)} facets, the series' last file {len(last)}")
        for name, idx in zip(names, comps):
            t = tris[idx]
            cross = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
            area = 0.5 * float(np.linalg.norm(cross, axis=1).sum())
            nsum = 0.5 * cross.sum(axis=0)
            coherent = area > 0 and float(np.linalg.norm(nsum)) / area > 0.99
            centroid = np.unique(t.reshape(-1, 3), axis=0).mean(axis=0)
            pos = float(np.dot(centroid, unit_axis(nsum))) if coherent else np.nan
            rows[name].append(dict(step=step, _pos_stl=pos, area_m2=area))
    return {n: pd.DataFrame(r).astype({"step": np.int64}) for n, r in rows.items()}
