"""Collect a study directory into tables: one of stress rows, one of response rows, and the spread.

``collect(DIR)`` writes, atomically:

- ``DIR/collected.parquet`` and ``.csv``: the stress tables of every answered case (state done or
  unsettled; columns of :data:`demdeck.products.tables.SCHEMA`), each row led by the case's columns
  (:data:`CASE_COLUMNS`, then one column per swept parameter, named by its dotted path);
- ``DIR/response.parquet`` and ``.csv``: every answered case's response table
  (:data:`demdeck.products.response.RESPONSE_SCHEMA`), one row per case x loading stage, led the same way,
  and a last column ``answer``: whether the stage is an answer, the one rule of the sweep's statistics, the
  lab comparison and the calibration: the servo settled (``settled``) and the pack did not go on compacting
  at the held stress (the case's result.json ``unstable_stages``, products.response.stage_creep; either makes
  sweep/cases.py call the case "unsettled"; a drifting stage's values are those of a pack stopped at its
  cap, not of its parameters);
- ``DIR/response_stats.parquet`` and ``.csv``: per group (the case columns and parameters except the
  replicate and the insertion seed: proppant x diameter x ... ) x stage x response quantity, over the
  group's replicates whose stage is an answer: ``n``, ``mean``, ``std`` (sample, ddof 1; NaN for one),
  ``min``, ``max``, and ``n_unsettled`` (replicates left out because the stage is no answer);
- ``DIR/cases.csv``: one row per case of the study whatever its state, with its cost and, for an
  answered case whose scene crushes grains (``[breakage] enabled = true``), the ISO 13503-2 K-value from
  its result.json: ``k_value_psi`` (NaN without breakage, or where even the first stress made more than
  10 % fines) and ``k_value_bound`` (``exact`` | ``at_least`` | ``below``; empty without breakage).

A case's response table from before breakage lacks the breakage columns; it is collected with their
values for a run without breakage (:data:`BREAKAGE_DEFAULTS`) and any other column it predates blank (the
pore-scale ones, the EMT pair, the pack's areal concentration), so that every collected response table
carries every column of :data:`demdeck.products.response.RESPONSE_SCHEMA`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from demdeck.errors import DemError, StudyError
from demdeck.sweep.state import CASES_DIR, SPECS_DIR, case_states, read_json, read_study_dir
from demdeck.rundir.names import STRESS_PARQUET
from demdeck.rundir.result import ResponseNote, ResultFile, read_result

COLLECTED = "collected"
RESPONSE = "response"
RESPONSE_STATS = "response_stats"
CASES_CSV = "cases.csv"
#: case states whose tables are collected (an unsettled case ran to its end; its rows say which stage)
ANSWERED = ("done", "unsettled")
#: parameters that tell replicates of one case apart: left out of the groups of response_stats
REPLICATE_PARAMS = ("replicate", "insertion.seed")
#: response columns that are not quantities to average (the group keys and the row's identity)
_NOT_QUANTITIES = ("stage", "step", "settled", "answer", "closure_stress_pa", "closure_stress_psi")
#: leading columns of every collected row
CASE_COLUMNS = {
    "case_id": "`<scene id>-<engine>`: the case's directory under DIR/cases.",
    "scene_id": "Hash of the case's canonical scene (and mesh checksums).",
    "engine": "liggghts or lammps.",
    "proppant": "material.proppant of the case's scene.",
    "diameter_m": "Mass-fraction-weighted mean grain diameter, m (the diameter, for one size).",
}
#: the breakage columns of a response table, as a run without breakage writes them
BREAKAGE_DEFAULTS = {"fines_fraction": math.nan, "crushed_grains": 0, "crushed_grains_total": 0}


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
    response: pd.DataFrame = None          # every answered case x loading stage
    response_stats: pd.DataFrame = None    # group x stage x quantity: n, mean, std, min, max
    response_parquet: Path | None = None
    response_csv: Path | None = None
    stats_csv: Path | None = None

    @property
    def group_columns(self) -> list[str]:
        """The columns a replicate group shares: the case columns but the ids, and every parameter but
        the replicate and the seed."""
        return group_columns(self.param_columns)


def _scalar(v):
    if isinstance(v, list) and len(v) == 1 and not isinstance(v[0], (list, dict)):
        return v[0]
    if isinstance(v, (list, dict)):
        return json.dumps(v, separators=(",", ":"))
    return v


def _column_values(values: list) -> list:
    """One type per column: numbers stay numbers, anything mixed becomes text (Parquet needs one type)."""
    vals = [None if isinstance(v, float) and math.isnan(v) else _scalar(v) for v in values]  # NaN: unset
    kinds = {type(v) for v in vals if v is not None}
    if kinds <= {int, float} or kinds <= {str} or kinds <= {bool}:
        return vals
    return [None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in vals]


def mean_diameter(scene: dict) -> float:
    """Mass-fraction-weighted mean grain diameter of a scene (JSON form), m."""
    p = scene["particles"]
    d = p["diameters_m"]
    f = p.get("fractions") or [1.0 / len(d)] * len(d)
    return float(sum(a * b for a, b in zip(d, f)))


def k_value_columns(result: ResultFile | None) -> dict:
    """`k_value_psi` (float, NaN where none) and `k_value_bound` (text or None) of a run's result.json
    (products.response.write_response records them for a run with breakage)."""
    response = result.response if result is not None else None
    k = (response.k_value if response is not None else None) or {}
    psi = k.get("k_value_psi")
    return {"k_value_psi": float(psi) if isinstance(psi, (int, float)) and not isinstance(psi, bool) else math.nan,
            "k_value_bound": k.get("bound") if isinstance(k.get("bound"), str) else None}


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
               "diameter_m": mean_diameter(scene) if scene else math.nan}
        for k in params:
            row[k] = c["params"].get(k)
        row.update(state=st.state, reason=st.detail if st.state == "failed" else "",
                   wall_s=out.get("wall_s"), steps=out.get("steps_completed"),
                   total_steps=out.get("total_steps") or c.get("steps"), particles=out.get("particles"),
                   np=out.get("np"), predicted_wall_s=c.get("predicted_wall_s"),
                   engine_version=out.get("engine_version"))
        row.update(k_value_columns(read_result(study_dir / CASES_DIR / cid) if st.state in ANSWERED else None))
        rows.append(row)
    return rows, params, specs


def collect(study_dir: str | Path) -> Collected:
    from demdeck.fsutil import atomic_write
    from demdeck.products.tables import COLUMNS, read_stress_table

    study_dir = Path(study_dir)
    rows, params, _ = _case_rows(study_dir)
    cases = pd.DataFrame(rows)
    for k in params:
        cases[k] = _column_values(list(cases[k]))
    lead = list(CASE_COLUMNS) + params
    frames = []
    for r in cases.itertuples(index=False):
        if r.state not in ANSWERED:
            continue
        path = study_dir / CASES_DIR / r.case_id / STRESS_PARQUET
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
    response = _responses(study_dir, cases, lead)
    stats = response_stats(response, params)
    parquet, csv, cases_csv = (study_dir / f"{COLLECTED}.parquet", study_dir / f"{COLLECTED}.csv",
                               study_dir / CASES_CSV)
    atomic_write(parquet, lambda p: table.to_parquet(p, index=False))
    atomic_write(csv, lambda p: table.to_csv(p, index=False))
    atomic_write(cases_csv, lambda p: cases.to_csv(p, index=False))
    rparquet, rcsv = study_dir / f"{RESPONSE}.parquet", study_dir / f"{RESPONSE}.csv"
    sparquet, scsv = study_dir / f"{RESPONSE_STATS}.parquet", study_dir / f"{RESPONSE_STATS}.csv"
    atomic_write(rparquet, lambda p: response.to_parquet(p, index=False))
    atomic_write(rcsv, lambda p: response.to_csv(p, index=False))
    atomic_write(sparquet, lambda p: stats.to_parquet(p, index=False))
    atomic_write(scsv, lambda p: stats.to_csv(p, index=False))
    n_done = int(cases["state"].isin(ANSWERED).sum()) if len(cases) else 0
    return Collected(table, cases, parquet, csv, cases_csv, params, n_done, len(cases) - n_done,
                     response, stats, rparquet, rcsv, scsv)


def _responses(study_dir: Path, cases: pd.DataFrame, lead: list[str]) -> pd.DataFrame:
    """Every answered case's response.parquet (a case without one, e.g. from an older demdeck or a deck
    that dumps no stage, contributes no rows), led by the case columns."""
    from demdeck.products.response import COLUMNS as RESPONSE_COLUMNS

    frames = []
    for r in cases.itertuples(index=False):
        if r.state not in ANSWERED:
            continue
        path = study_dir / CASES_DIR / r.case_id / f"{RESPONSE}.parquet"
        if not path.is_file():
            continue
        try:
            t = pd.read_parquet(path)
        except Exception as exc:  # pyarrow raises its own errors on a damaged file
            raise StudyError(f"case {r.case_id} is done but its response table cannot be read: {exc}") from None
        if t.empty:
            continue
        for k in RESPONSE_COLUMNS:   # an older table: a run without breakage, blank where it predates a column
            if k not in t:
                t[k] = BREAKAGE_DEFAULTS.get(k, math.nan)
        row = cases[cases["case_id"] == r.case_id].iloc[0]
        for k in reversed(lead):
            t.insert(0, k, row[k])
        result = read_result(study_dir / CASES_DIR / r.case_id)
        frames.append(with_answer(t, result.response if result is not None else None))
    if not frames:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in lead + RESPONSE_COLUMNS + ["answer"]})
    out = pd.concat(frames, ignore_index=True)
    out["settled"] = out["settled"].astype(bool)
    out["answer"] = out["answer"].astype(bool)
    return out


def with_answer(table: pd.DataFrame, note) -> pd.DataFrame:
    """A case's response `table` with the column ``answer`` (module docstring): ResponseNote.answers of
    `note`, the case's result.json response section (None where it has none: the servo's flag)."""
    table["answer"] = (note if note is not None else ResponseNote(answer=None)).answers(table)
    return table


def answers(response: pd.DataFrame) -> pd.Series:
    """Which rows of a response table are answers: its ``answer`` column (a collected table, module
    docstring), else the servo's ``settled`` (one run's own table, which has no sweep case)."""
    return (response["answer"] if "answer" in response else response["settled"]).astype(bool)


def group_columns(params: list[str]) -> list[str]:
    """Columns that define a replicate group (see Collected.group_columns)."""
    return ["engine", "proppant", "diameter_m"] + [k for k in params if k not in REPLICATE_PARAMS]


def response_stats(response: pd.DataFrame, params: list[str]) -> pd.DataFrame:
    """Mean and spread of every response quantity across replicates: one row per group x stage x
    quantity (module docstring), over the rows that are answers; groups and stages in the order they first
    appear."""
    keys = group_columns(params)
    cols = keys + ["stage", "closure_stress_pa", "closure_stress_psi", "quantity", "n", "n_unsettled",
                   "mean", "std", "min", "max"]
    if response.empty:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in cols})
    quantities = [c for c in response.columns
                  if c not in _NOT_QUANTITIES and c not in keys and c not in CASE_COLUMNS and c not in params
                  and pd.api.types.is_numeric_dtype(response[c])]
    rows = []
    for key, g in response.groupby(keys + ["stage"], sort=False, dropna=False):
        answer = answers(g)
        ok = g[answer]
        meta = dict(zip(keys + ["stage"], key))
        meta |= {"closure_stress_pa": g["closure_stress_pa"].iloc[0],
                 "closure_stress_psi": g["closure_stress_psi"].iloc[0]}
        for q in quantities:
            v = ok[q].astype(float).dropna()
            rows.append(meta | {"quantity": q, "n": int(len(v)), "n_unsettled": int((~answer).sum()),
                                "mean": float(v.mean()) if len(v) else math.nan,
                                "std": float(v.std(ddof=1)) if len(v) > 1 else math.nan,
                                "min": float(v.min()) if len(v) else math.nan,
                                "max": float(v.max()) if len(v) else math.nan})
    return pd.DataFrame(rows, columns=cols)
