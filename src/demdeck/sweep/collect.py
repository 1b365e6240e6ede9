"""Collect a study directory into one table, and report it: Markdown, HTML, figures, ParaView files.

``collect(DIR)`` -> ``DIR/collected.parquet`` and ``.csv``: the stress tables of every done case
(columns of :data:`demdeck.tables.SCHEMA`), each row led by the case's columns (:data:`CASE_COLUMNS`,
then one column per swept parameter, named by its dotted path); and ``DIR/cases.csv``, one row per
case of the study whatever its state, with its cost.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from demdeck.errors import DemError, StudyError
from demdeck.sweep.state import CASES_DIR, SPECS_DIR, case_states, read_json, read_study_dir

COLLECTED = "collected"
CASES_CSV = "cases.csv"
#: leading columns of every collected row
CASE_COLUMNS = {
    "case_id": "`<scene id>-<engine>`: the case's directory under DIR/cases.",
    "scene_id": "Hash of the case's canonical scene (and mesh checksums).",
    "engine": "liggghts or lammps.",
    "proppant": "material.proppant of the case's scene.",
    "diameter_m": "Mass-fraction-weighted mean grain diameter, m (the diameter, for one size).",
}


# ---------------------------------------------------------------- collect
@dataclass
class Collected:
    table: pd.DataFrame          # all done cases' rows
    cases: pd.DataFrame          # one row per case of the study
    parquet: Path
    csv: Path
    cases_csv: Path
    param_columns: list[str]
    n_done: int
    n_missing: int


def _scalar(v):
    if isinstance(v, list) and len(v) == 1 and not isinstance(v[0], (list, dict)):
        return v[0]
    if isinstance(v, (list, dict)):
        return json.dumps(v, separators=(",", ":"))
    return v


def _column_values(values: list) -> list:
    """One type per column: numbers stay numbers, anything mixed becomes text (Parquet needs one type)."""
    vals = [_scalar(v) for v in values]
    kinds = {type(v) for v in vals if v is not None}
    if kinds <= {int, float} or kinds <= {str} or kinds <= {bool}:
        return vals
    return [None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in vals]


def _mean_diameter(scene: dict) -> float:
    p = scene["particles"]
    d = p["diameters_m"]
    f = p.get("fractions") or [1.0 / len(d)] * len(d)
    return float(sum(a * b for a, b in zip(d, f)))


def _case_rows(study_dir: Path) -> tuple[list[dict], list[str], dict]:
    data = read_study_dir(study_dir)
    states = case_states(study_dir)
    params: list[str] = []
    for c in data["cases"]:
        for k in c["params"]:
            if k != "engine" and k not in params:
                params.append(k)
    rows, specs = [], {}
    for c in data["cases"]:
        cid = c["case_id"]
        spec = read_json(study_dir / SPECS_DIR / f"{cid}.json") or {}
        specs[cid] = spec
        scene = spec.get("scene") or {}
        st = states[cid]
        out = st.outcome or {}
        row = {"case_id": cid, "scene_id": c["scene_id"], "engine": c["engine"],
               "proppant": (scene.get("material") or {}).get("proppant"),
               "diameter_m": _mean_diameter(scene) if scene else math.nan}
        for k in params:
            row[k] = c["params"].get(k)
        row.update(state=st.state, reason=st.detail if st.state == "failed" else "",
                   wall_s=out.get("wall_s"), steps=out.get("steps_completed"),
                   total_steps=out.get("total_steps") or c.get("steps"), particles=out.get("particles"),
                   np=out.get("np"), predicted_wall_s=c.get("predicted_wall_s"),
                   engine_version=out.get("engine_version"))
        rows.append(row)
    return rows, params, specs


def collect(study_dir: str | Path) -> Collected:
    from demdeck.fsutil import atomic_write
    from demdeck.tables import COLUMNS, read_stress_table

    study_dir = Path(study_dir)
    rows, params, _ = _case_rows(study_dir)
    cases = pd.DataFrame(rows)
    for k in params:
        cases[k] = _column_values(list(cases[k]))
    lead = list(CASE_COLUMNS) + params
    frames = []
    for r in cases.itertuples(index=False):
        if r.state != "done":
            continue
        path = study_dir / CASES_DIR / r.case_id / "stress.parquet"
        try:
            t = read_stress_table(path)
        except DemError as exc:
            raise StudyError(f"case {r.case_id} is done but its table cannot be read: {exc}") from None
        row = cases[cases["case_id"] == r.case_id].iloc[0]
        for k in reversed(lead):
            t.insert(0, k, row[k])
        frames.append(t)
    if frames:
        table = pd.concat(frames, ignore_index=True)
    else:
        table = pd.DataFrame({c: pd.Series(dtype=object) for c in lead + COLUMNS})
    for k in params:  # one type per column across cases
        table[k] = _column_values(list(table[k])) if len(table) else table[k]
    parquet, csv, cases_csv = (study_dir / f"{COLLECTED}.parquet", study_dir / f"{COLLECTED}.csv",
                               study_dir / CASES_CSV)
    atomic_write(parquet, lambda p: table.to_parquet(p, index=False))
    atomic_write(csv, lambda p: table.to_csv(p, index=False))
    atomic_write(cases_csv, lambda p: cases.to_csv(p, index=False))
    n_done = int((cases["state"] == "done").sum()) if len(cases) else 0
    return Collected(table, cases, parquet, csv, cases_csv, params, n_done, len(cases) - n_done)
