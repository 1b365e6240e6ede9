"""``write_report(DIR)`` -> ``DIR/report/``: the report of a study directory, or of one run directory.

``report.html`` is one self-contained file (figures embedded as base64 data URIs: it can be mailed);
``report.md`` holds the same tables and links the PNG figures in ``figures/``. It leads with the answer:

1. the summary table: a row per proppant x diameter (x any other swept setting), porosity in the core
   and conductivity (md.ft) at each closure stress (psi), mean +/- standard deviation over the group's
   replicates where it has several, and the servo check held/target (the worst stage);
2. the loading stages whose servo never settled, in their own table: they are not an answer and are in
   no figure;
3. figures of porosity (core), strain and conductivity (log scale) versus closure stress (psi, MPa on
   the top axis), a line per proppant and a panel per diameter (bars: the 95 % confidence interval of
   the mean over replicates, Student t), and the platen stress versus time (psi, MPa on the right axis);
   where the groups have replicates, one paragraph ranks them at each closure stress by their means and
   their 95 % intervals (the numbers of ``response_summary.csv``: sweep.precision.summary), and says of
   every two whose intervals overlap, or that have no interval (one replicate), that they are not resolved;
4. the spread over replicates, every case's response per stage, cases and cost, failed cases, ParaView
   collections, and last the long per-wall plateau table.

With crushing (some answered case's scene has ``[breakage] enabled = true`` and fines in its response
table) the answer also gives the fines (mass %, below the fines sieve) at each closure stress and the
ISO 13503-2 K-value (``≥`` where no stress 1000 psi higher was loaded, ``< X`` where the first stress X
already made more than 10 %), a fines cell whose stage's crush loop stopped at ``breakage.max_rounds``
still crushing (``breakage.json``) is marked as a lower bound; the figures add the fines versus closure
stress (the 10 % limit dashed) and, for a study's cases that differ only in ``breakage.enabled``, the
conductivity with crushing (solid) and without (dashed); where a crushing case has no such twin, one
sentence says what it needs. A report without crushing is the report it was before breakage.

Every response number is the run's own response table (products/response.py: one implementation per
quantity), gathered by ``sweep.collect`` (``response.parquet``, ``response_stats.parquet``); the report
adds no physics. Beside the report: ``summary.csv`` (the summary table in SI and psi), ``plateaus.csv``
(per case, stage and wall: ``tables.plateaus`` windows, normal stress = the every-step averaged wall force
over the wall area, shear = the mean VTK shear stress over the same window) and ``cost.csv`` (per case:
wall time, steps, particles, ranks, particle-steps per second per core).

``write_pvd(case_dir)`` converts each dump series of a case (mesh VTK, particle VTK or LAMMPS text
dumps, STL wall snapshots) to XML PolyData (ParaView's PVD collections read only XML VTK files) in
``case_dir/paraview/`` and writes one ``<series>.pvd`` per series with the physical time
(step x dt) of each file.

``first_screen(table, response)`` is what ``demdeck run`` prints: the plateaus and the response per stage.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from demdeck.figures import pyplot
from demdeck.breakage.iso import K_FINES_LIMIT, k_value
from demdeck.rundir.handle import RunDir
from demdeck.rundir.result import RESULT_VERSION, ResultFile
from demdeck.rundir.manifest import Manifest
from demdeck.errors import DemError, ParseError
from demdeck.analysis.labreport import lab_sections
from demdeck.outdir import claim_dir, read_marker, write_marker
from demdeck.parsers.dump import read_lammps_dump
from demdeck.products.response import core_too_small_sentence
from demdeck.scene.model import PSI_PA
from demdeck.units import psi_text
from demdeck.sweep.precision import QUANTITIES as CI_QUANTITIES, summary as ci_summary, t95
from demdeck.sweep.collect import (ANSWERED, CASE_COLUMNS, answers, collect, group_columns, k_value_columns,
                                   mean_diameter, response_stats, with_answer)
from demdeck.sweep.state import CASES_DIR, SPECS_DIR, STUDY_JSON, read_json, read_study_dir
from demdeck.rundir.names import BREAKAGE_JSON, MANIFEST, STRESS_PARQUET

REPORT_DIR = "report"
#: table cells longer than this are cut (with an ellipsis; the CSV files hold every value)
CELL_WIDTH = 48
#: a summary cell whose stage settled but whose quantity is not defined (NaN in every replicate)
UNDEFINED = "—"
#: the quantities of the spread-over-replicates table (every quantity is in response_stats.csv)
SPREAD_QUANTITIES = ("porosity_core", "strain", "coordination_number", "conductivity_md_ft")
#: the sweep parameter that turns crushing on and off (a study's pairs with and without crushing)
BREAKAGE_PARAM = "breakage.enabled"
#: the mark of a fines cell whose stage's crush loop stopped at breakage.max_rounds, still crushing
LOWER_BOUND = "†"
LOWER_BOUND_NOTE = "fines are a lower bound (breakage.max_rounds reached)"


def _manifest(case_dir: Path) -> Manifest | None:
    """The case's manifest; None where it has none (a case that never started)."""
    return RunDir(case_dir).manifest if (case_dir / MANIFEST).is_file() else None


def _mpa_to_psi(v):
    return np.asarray(v, dtype=float) * 1e6 / PSI_PA


def _psi_to_mpa(v):
    return np.asarray(v, dtype=float) * PSI_PA / 1e6


# ---------------------------------------------------------------- what a report is made of
@dataclass
class Inputs:
    title: str
    intro: list[str]             # paragraphs
    cases: pd.DataFrame          # one row per case (case columns, parameters, state, cost)
    stress: pd.DataFrame         # every answered case's stress rows, led by the case columns
    response: pd.DataFrame       # every answered case x loading stage, led by the case columns
    stats: pd.DataFrame          # group x stage x quantity: n, mean, std, min, max
    params: list[str]
    case_dirs: dict[str, Path]   # answered cases
    out_dir: Path
    crushes: dict[str, bool] = field(default_factory=dict)   # case id -> its scene crushes grains

    @property
    def lead(self) -> list[str]:
        return list(CASE_COLUMNS) + self.params


def _study_inputs(study_dir: Path) -> Inputs:
    data = read_study_dir(study_dir)
    col = collect(study_dir)
    cases = col.cases
    counts = cases["state"].value_counts().to_dict()
    intro = (f"Study **{data.get('name')}**" + (f": {data.get('description')}" if data.get("description") else "")
             + f". {len(cases)} cases: " + ", ".join(f"{counts.get(s, 0)} {s}" for s in
                                                       ("done", "unsettled", "failed", "running", "pending")) + ".")
    axes = data.get("axes") or {}
    if axes:
        intro += " Axes: " + "; ".join(f"`{k}` = {json.dumps(v)}" for k, v in axes.items()) + "."
    if "replicate" in col.param_columns:
        n = int(cases["replicate"].max()) + 1
        intro += (f" Each case is repeated over {n} insertion seeds (`replicates = {n}`): numbers are "
                  f"the mean ± the sample standard deviation over the replicates.")
    answered = cases.loc[cases["state"].isin(ANSWERED), "case_id"]
    crushes = {c: _crushes((read_json(study_dir / SPECS_DIR / f"{c}.json") or {}).get("scene"))
               for c in cases["case_id"]}
    return Inputs(title=f"{data.get('name')} report", intro=[intro], cases=cases, stress=col.table,
                  response=col.response, stats=col.response_stats, params=col.param_columns,
                  case_dirs={c: study_dir / CASES_DIR / c for c in answered}, out_dir=study_dir / REPORT_DIR,
                  crushes=crushes)


def _crushes(scene) -> bool:
    """Whether a scene (JSON form) crushes its grains ([breakage] enabled = true)."""
    b = (scene or {}).get("breakage") if isinstance(scene, dict) else None
    return bool(isinstance(b, dict) and b.get("enabled") is True)


def _run_inputs(run_dir: Path) -> Inputs:
    from demdeck.products.response import response_table
    from demdeck.products.tables import read_stress_table, stress_table

    rd = RunDir(run_dir)
    try:
        meta = rd.scene_record
    except ParseError:
        meta = {}
    scene = meta.get("scene") or {}
    result = rd.result or ResultFile(RESULT_VERSION, {})   # none: a run that has not ended, no section yet
    run, response = result.run, result.response
    status = run.status
    state = ("unsettled" if response is not None and (response.answer == "unsettled" or response.unstable_stages)
             else "done") if status == "completed" else ("failed" if status else "pending")
    engine = run.engine or meta.get("engine") or ""
    case_id = run_dir.resolve().name
    row = {"case_id": case_id, "scene_id": meta.get("scene_id"), "engine": engine,
           "proppant": (scene.get("material") or {}).get("proppant"),
           "diameter_m": mean_diameter(scene) if scene.get("particles") else math.nan,
           "state": state, "reason": run.reason or "", "wall_s": run.wall_s,
           "steps": run.steps_completed, "total_steps": run.total_steps,
           "particles": run.particles, "np": run.np, "predicted_wall_s":
               (meta.get("estimate") or {}).get("predicted_wall_s"), "engine_version": run.engine_version}
    row |= k_value_columns(result if state in ANSWERED else None)
    cases = pd.DataFrame([row])
    lead = list(CASE_COLUMNS)
    try:
        stress = (read_stress_table(run_dir / STRESS_PARQUET) if (run_dir / STRESS_PARQUET).is_file()
                  else stress_table(rd))
    except DemError:
        stress = pd.DataFrame()
    try:
        response = (pd.read_parquet(run_dir / "response.parquet") if (run_dir / "response.parquet").is_file()
                    else response_table(rd, stress if len(stress) else None))
    except (DemError, OSError, ValueError, KeyError):
        response = pd.DataFrame()
    for df in (stress, response):
        if len(df):
            for k in reversed(lead):
                df.insert(0, k, row[k])
    if len(response):   # the one answer rule of a study (sweep.collect): a drifting stage is no answer
        response["settled"] = response["settled"].astype(bool)
        with_answer(response, result.response)
    stats = response_stats(response, []) if len(response) else pd.DataFrame()
    intro = (f"Run **{run_dir}**: scene **{scene.get('name')}** ({meta.get('scene_id')}) on {engine}"
             + (f" ({run.engine_version})" if run.engine_version else "")
             + f", {row['particles']} grains, {row['steps']} steps"
             + (f" in {row['wall_s']:.1f} s" if row["wall_s"] else "") + f"; state: {state}"
             + (f" ({row['reason']})" if row["reason"] else "") + ".")
    return Inputs(title=f"{scene.get('name') or case_id} run report", intro=[intro], cases=cases,
                  stress=stress, response=response, stats=stats, params=[],
                  case_dirs={case_id: run_dir} if state in ANSWERED or len(stress) else {},
                  out_dir=run_dir / REPORT_DIR, crushes={case_id: _crushes(scene)})


# ---------------------------------------------------------------- crushing (breakage)
@dataclass
class Crushing:
    """What a report shows of grain crushing, where some answered case crushes its grains and has fines in
    its response table: those cases, the (case, stage) pairs whose crush loop stopped at breakage.max_rounds
    with its last round still crushing (breakage.json stages[stage].finished false), each case's ISO 13503-2
    K-value (breakage.iso.k_value over its stages that are answers, as result.json records it) and the fines sieves."""
    cases: set[str]
    unfinished: set[tuple[str, str]]
    k: dict[str, dict]
    fines_below_m: list[float]

    def k_text(self, case_ids) -> str:
        """The K-value cell of some cases: each distinct text once, in case order."""
        return " / ".join(dict.fromkeys(t for c in case_ids if c in self.k and (t := _k_text(self.k[c]))))

    def fines_cell(self, rows: pd.DataFrame) -> str:
        """Fines (%) of settled rows: mean ± std over replicates; LOWER_BOUND where a row's crush loop
        did not finish."""
        text = _mean_pm(rows["fines_fraction"].astype(float) * 100.0, 3)
        if text and any((c, st) in self.unfinished for c, st in zip(rows["case_id"], rows["stage"])):
            text += " " + LOWER_BOUND
        return text


def _crushing_off_note(inp: Inputs, resp: pd.DataFrame) -> str | None:
    """One sentence where some answered case does not crush its grains: its conductivity is then an upper
    bound (no grain breaks, no fines fill the pores); None where every answered case crushes."""
    answered = list(dict.fromkeys(resp["case_id"])) if len(resp) else []
    off = [c for c in answered if not inp.crushes.get(c)]
    if not off:
        return None
    which = ("this run" if len(answered) == 1 else "every case" if len(off) == len(answered)
             else f"{len(off)} of the {len(answered)} answered cases")
    return (f"Crushing was off in {which} (`{BREAKAGE_PARAM} = false`, the default): no grain breaks and no "
            f"fines fill the pores, so {'its' if len(off) == 1 else 'their'} conductivity is an upper bound on "
            f"what a pack that crushes keeps at these stresses (`[breakage] enabled = true` models it: "
            f"docs/breakage.md).")


def _crushing(inp: Inputs) -> Crushing | None:
    """The report's crushing (Crushing), or None where no answered case crushes: a report without
    breakage is the report it was before breakage."""

    resp = inp.response
    on = {c for c, v in inp.crushes.items() if v}
    if not on or resp.empty or "fines_fraction" not in resp:
        return None
    mine = resp[resp["case_id"].isin(on)]
    mine = mine[mine["fines_fraction"].astype(float).notna()]
    if mine.empty:
        return None
    unfinished, sieves, k = set(), set(), {}
    for cid, g in mine.groupby("case_id", sort=False):
        ok = g[answers(g)]
        k[cid] = k_value(ok["closure_stress_psi"], ok["fines_fraction"])
        d = inp.case_dirs.get(cid)
        summary = read_json(d / BREAKAGE_JSON) if d is not None else None
        if not isinstance(summary, dict):
            continue
        for stage, st in (summary.get("stages") or {}).items():
            if isinstance(st, dict) and st.get("finished") is False:
                unfinished.add((cid, str(stage)))
        if isinstance(summary.get("fines_below_m"), (int, float)):
            sieves.add(float(summary["fines_below_m"]))
    return Crushing(set(k), unfinished, k, sorted(sieves))


def _k_text(k: dict) -> str:
    """A K-value as the table shows it: 4000, ≥ 4000 (no stress 1000 psi higher was tested), < 4000
    (the first stress already made more fines than the limit), empty where untested."""
    if k.get("bound") == "below":
        return f"< {_fmt(float(k['first_stress_psi']))}" if k.get("first_stress_psi") is not None else ""
    if k.get("k_value_psi") is None:
        return ""
    return ("≥ " if k.get("bound") == "at_least" else "") + _fmt(float(k["k_value_psi"]))


def _crushing_pairs(response: pd.DataFrame, params: list[str], crush: Crushing) -> tuple[pd.DataFrame, list[str]]:
    """The settled rows, with `crushing` (bool), of the groups that have cases both with and without
    crushing that differ in nothing else (BREAKAGE_PARAM; the group columns but it), and those columns."""
    ok, keys, both = _crushing_groups(response, params, crush)
    return (ok[both], keys) if not ok.empty else (ok, keys)


def _crushing_groups(response: pd.DataFrame, params: list[str], crush: Crushing):
    """(settled rows with `crushing`, the group columns but BREAKAGE_PARAM, whether each row's group has
    cases both with and without crushing)."""
    keys = [k for k in group_columns(params) if k != BREAKAGE_PARAM]
    ok = response[answers(response)].copy()
    ok["crushing"] = ok["case_id"].isin(crush.cases)
    if ok.empty:
        return ok, keys, pd.Series(dtype=bool)
    return ok, keys, ok.groupby(keys, sort=False, dropna=False)["crushing"].transform("nunique") == 2


def _unpaired(response: pd.DataFrame, params: list[str], crush: Crushing) -> list[str] | None:
    """None where every crushing group (settled rows) has its case without crushing; else the names of
    those without one, or [] where no group has one (a run; a study without BREAKAGE_PARAM)."""
    ok, _, both = _crushing_groups(response, params, crush)
    if ok.empty:
        return None
    alone = ok[ok["crushing"] & ~both]
    if alone.empty:
        return None
    if not both.any():
        return []
    _, shown = _display_columns(response, params)
    cols = [c for c in shown if c not in (BREAKAGE_PARAM, "diameter_m")]
    return list(dict.fromkeys(_line_label(r, cols) + (f" {r['diameter_m'] * 1e3:.3g} mm" if "diameter_m" in shown
                                                      else "") for _, r in alone.iterrows()))


# ---------------------------------------------------------------- tables
def plateau_rows(stress: pd.DataFrame, lead: list[str], fraction: float = 0.5) -> pd.DataFrame:
    """Per case, stage and wall: the tables.plateaus window's normal stress (every-step averaged force
    over the area, its std, the VTK mean), the mean VTK shear stress over the window, the target and
    held/target."""
    from demdeck.products.tables import plateaus

    rows = []
    if stress.empty:
        return pd.DataFrame()
    groups = stress.groupby("case_id", sort=False) if "case_id" in stress else [(None, stress)]
    for _, sub in groups:
        meta = {k: sub[k].iloc[0] for k in lead if k in sub}
        own = sub.drop(columns=[k for k in lead if k in sub])
        pl = plateaus(own, fraction=fraction)
        # the stage's target on every wall (the stress table carries it on the servo wall only)
        stage_target = pl.groupby("stage")["target_stress_pa"].max()
        pl["target_stress_pa"] = pl["stage"].map(stage_target)
        pl["relative_error"] = (pl["mean_normal_stress_pa"] - pl["target_stress_pa"]) / pl["target_stress_pa"]
        for r in pl.itertuples(index=False):
            w = own[(own["stage"] == r.stage) & (own["wall"] == r.wall)
                    & (own["step"] >= r.first_step) & (own["step"] <= r.last_step)]
            shear = w["shear_stress_pa"].astype(float)
            rows.append(meta | {
                "stage": r.stage, "wall": r.wall, "first_step": int(r.first_step), "last_step": int(r.last_step),
                "settled_step": int(r.settled_step), "n_rows": int(r.n_rows),
                "normal_stress_pa": r.mean_normal_stress_pa, "normal_stress_psi": r.mean_normal_stress_pa / PSI_PA,
                "normal_stress_std_pa": r.mean_normal_stress_std_pa, "vtk_normal_stress_pa": r.normal_stress_pa,
                "shear_stress_pa": float(shear.mean()) if shear.notna().any() else math.nan,
                "n_vtk_dumps": int(shear.notna().sum()), "target_stress_pa": r.target_stress_pa,
                "target_stress_psi": r.target_stress_pa / PSI_PA,
                "held_over_target": r.mean_normal_stress_pa / r.target_stress_pa, "relative_error": r.relative_error})
    return pd.DataFrame(rows)


def _loading(df: pd.DataFrame) -> pd.DataFrame:
    """The rows of loading stages (a servo target), or all rows when no stage has one."""
    if df.empty or "target_stress_pa" not in df or df["target_stress_pa"].isna().all():
        return df
    stages = set(df.loc[df["target_stress_pa"].notna(), "stage"])
    return df[df["stage"].isin(stages)]


def _fmt(v, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return f"{v:.{digits}g}"
    return str(v)


def _text_table(df: pd.DataFrame, cols: list[tuple]) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of formatted cells: cols = (column, header, scale[, digits]); numbers scaled, then
    `digits` (default 4) significant digits."""
    header = [c[1] for c in cols]
    rows = []
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            name, _, scale = c[:3]
            digits = c[3] if len(c) > 3 else 4
            v = r.get(name)
            if scale != 1 and isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
                v = float(v) * scale
            text = _fmt(v, digits)
            cells.append(text if len(text) <= CELL_WIDTH else text[:CELL_WIDTH - 1] + "…")
        rows.append(cells)
    return header, rows


def _md(header, rows) -> str:
    esc = lambda s: s.replace("|", "\\|")  # noqa: E731
    cells = [[esc(h) for h in header]] + [[esc(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    return "\n".join([line(cells[0]), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
                     + [line(r) for r in cells[1:]]) + "\n"


def _html_table(header, rows) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "\n".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>\n"


def _psi_key(psi: float) -> float:
    return round(float(psi), 3)


def _display_columns(response: pd.DataFrame, params: list[str]) -> tuple[list[str], list[str]]:
    """(group columns, the ones a reader is shown): proppant and diameter always, the others (engine, a
    swept value) only where they vary."""
    keys = group_columns(params)
    shown = ["proppant", "diameter_m"] + [k for k in keys if k not in ("proppant", "diameter_m")
                                          and k not in ("material.proppant", "particles.diameters_m")
                                          and k in response and response[k].astype(str).nunique(dropna=False) > 1]
    return keys, shown


def _fmt_spread(v: float) -> str:
    """A standard deviation to 2 significant digits, without an exponent (130, not 1.3e+02)."""
    if not np.isfinite(v) or v == 0:
        return _fmt(v)
    text = f"{v:.2g}"
    if "e" in text:
        text = f"{float(text):.0f}" if abs(v) >= 1 else f"{v:.{1 - math.floor(math.log10(abs(v)))}f}"
    return text


def _mean_pm(values: pd.Series, digits: int) -> str:
    v = values.astype(float).dropna()
    if v.empty:
        return ""
    if len(v) == 1:
        return _fmt(float(v.iloc[0]), digits)
    return f"{_fmt(float(v.mean()), digits)} ± {_fmt_spread(float(v.std(ddof=1)))}"


def summary_table(response: pd.DataFrame, params: list[str], crush: Crushing | None = None
                  ) -> tuple[tuple[list[str], list[list[str]]], pd.DataFrame]:
    """The answer: a row per group (proppant x diameter x ...), porosity (core) and conductivity at
    each closure stress (settled rows only: mean ± std over replicates; 'unsettled' where no replicate
    settled), with crushing (`crush`) the fines (%) at each closure stress and the K-value, the number of
    replicates and held/target of the worst settled stage. Returns the formatted (header, rows) and the
    numbers (SI and psi) as a frame."""
    keys, shown = _display_columns(response, params)
    stresses = sorted({_psi_key(p) for p in response["closure_stress_psi"].dropna()})
    header = [("diameter mm" if k == "diameter_m" else k) for k in shown] + ["replicates"]
    header += [f"porosity (core) at {psi_text(p)}" for p in stresses]
    header += [f"conductivity md·ft at {psi_text(p)}" for p in stresses]
    if crush is not None:
        header += [f"fines % at {psi_text(p)}" for p in stresses] + ["K-value psi"]
    header += ["servo held/target (worst stage)"]
    rows, frame = [], []
    for key, g in response.groupby(keys, sort=False, dropna=False):
        meta = dict(zip(keys, key if isinstance(key, tuple) else (key,)))
        cells = [_fmt(meta[k] * 1e3) if k == "diameter_m" else _fmt(meta[k]) for k in shown]
        cells.append(str(g["case_id"].nunique()))
        rec = meta | {"replicates": int(g["case_id"].nunique())}
        psi = g["closure_stress_psi"].map(_psi_key)
        for q, digits in (("porosity_core", 3), ("conductivity_md_ft", 4)):
            for p in stresses:
                at = g[psi == p]
                ok = at[answers(at)]
                cells.append((_mean_pm(ok[q], digits) or UNDEFINED) if len(ok) else ("unsettled" if len(at) else ""))
                v = ok[q].astype(float)
                rec[f"{q}_{p:g}psi_mean"] = float(v.mean()) if len(v) else math.nan
                rec[f"{q}_{p:g}psi_std"] = float(v.std(ddof=1)) if len(v) > 1 else math.nan
        if crush is not None:
            cells += _summary_fines(g, psi, stresses, crush, rec)
        ok = g[answers(g)]
        ratio = (ok["held_stress_pa"] / ok["closure_stress_pa"]).astype(float).dropna()
        worst = float(ratio.iloc[int(np.argmax(np.abs(ratio.to_numpy() - 1.0)))]) if len(ratio) else math.nan
        cells.append(_fmt(worst, 4))
        rec["held_over_target_worst"] = worst
        rows.append(cells)
        frame.append(rec)
    return (header, rows), pd.DataFrame(frame)


def _summary_fines(g: pd.DataFrame, psi: pd.Series, stresses: list[float], crush: Crushing, rec: dict) -> list[str]:
    """A summary row's fines cells (one per closure stress) and K-value cell; their numbers into rec
    (fines as a mass fraction). A group without crushing has empty cells."""
    ids = [c for c in g["case_id"].unique() if c in crush.cases]
    cells = []
    for p in stresses:
        at = g[(psi == p) & g["case_id"].isin(ids)]
        ok = at[answers(at)]
        cells.append((crush.fines_cell(ok) or UNDEFINED) if len(ok) else ("unsettled" if len(at) else ""))
        v = ok["fines_fraction"].astype(float)
        rec[f"fines_fraction_{p:g}psi_mean"] = float(v.mean()) if len(v) else math.nan
        rec[f"fines_fraction_{p:g}psi_std"] = float(v.std(ddof=1)) if len(v) > 1 else math.nan
    cells.append(crush.k_text(ids))
    ks = {(crush.k[c]["k_value_psi"], crush.k[c]["bound"]) for c in ids}
    one = next(iter(ks)) if len(ks) == 1 else (None, None)
    rec["k_value_psi"] = math.nan if one[0] is None else float(one[0])
    rec["k_value_bound"] = one[1]
    return cells


def spread_table(stats: pd.DataFrame, response: pd.DataFrame, params: list[str],
                 quantities: tuple[str, ...] = SPREAD_QUANTITIES):
    """Per group x stage x quantity of `quantities` with more than one settled replicate: n, mean,
    std, range, the relative std and the replicates a 1 % answer needs, n_1% = (2 s / (0.01 mean))^2 (a 95 %
    confidence half-width of 1 % of the mean)."""
    _, shown = _display_columns(response, params)
    s = stats[stats["quantity"].isin(quantities) & (stats["n"] > 1)].copy()
    if s.empty:
        return None
    s["rel_std"] = s["std"] / s["mean"].abs()
    s["n_for_1pct"] = [f"{int(v)}" if np.isfinite(v) else "" for v in
                       np.ceil((2.0 * s["std"] / (0.01 * s["mean"].abs())) ** 2)]
    s["range"] = [f"{_fmt(a)} – {_fmt(b)}" for a, b in zip(s["min"], s["max"])]
    s["std_text"] = [_fmt_spread(v) for v in s["std"]]
    cols = [(k, "diameter mm" if k == "diameter_m" else k, 1e3 if k == "diameter_m" else 1) for k in shown]
    cols += [("stage", "stage", 1), ("closure_stress_psi", "closure psi", 1), ("quantity", "quantity", 1),
             ("n", "replicates", 1), ("mean", "mean", 1), ("std_text", "std", 1), ("range", "range (min – max)", 1),
             ("rel_std", "std / mean", 1, 2), ("n_for_1pct", "replicates for ±1 %", 1)]
    return _text_table(s, cols)


#: the quantities the ranking names, as a sentence starts
RANKED = {"conductivity_md_ft": ("Conductivity (md·ft)", 4), "porosity_core": ("Porosity (core)", 3)}


def ranking(stats: pd.DataFrame, response: pd.DataFrame, params: list[str]) -> list[str]:
    """Where some group has replicates: one paragraph per quantity of CI_QUANTITIES, closure stress and
    diameter (a figure's panel) with two groups or more, ranking them by their means (highest first), each
    with its 95 % confidence half-width (Student t: the numbers of response_summary.csv, from
    sweep.precision.summary), then of every two whose intervals overlap, or of which one has no interval
    (one replicate), one sentence: "A and B are not resolved: ..."; where none, that the order is resolved."""
    keys, shown = _display_columns(response, params)
    summ = ci_summary(stats, [k for k in keys if k in stats]) if len(stats) else pd.DataFrame()
    if summ.empty or summ["n"].max() < 2:
        return []
    summ = summ[summ["mean"].notna()].copy()          # no settled replicate: not an answer, not ranked
    summ["psi"] = summ["closure_stress_psi"].map(_psi_key)
    line_cols = [k for k in shown if k != "diameter_m"]
    several_d = response["diameter_m"].nunique() > 1
    out = []
    for q in CI_QUANTITIES:
        for (d, psi), g in summ[summ["quantity"] == q].groupby(["diameter_m", "psi"], sort=True, dropna=False):
            if len(g) < 2:
                continue
            g = g.sort_values("mean", ascending=False)
            names = [_line_label({k: r[k] for k in line_cols}, line_cols) or f"group {i + 1}"
                     for i, (_, r) in enumerate(g.iterrows())]
            title, digits = RANKED[q]
            items = [f"{name} {_fmt(r.mean, digits)} ± {_fmt_spread(r.ci95_half_width)} (n = {r.n})" if r.n > 1
                     else f"{name} {_fmt(r.mean, digits)} (one replicate)" for name, r in zip(names, g.itertuples())]
            where = f"at {psi_text(psi)}" + (f", d = {_fmt(d * 1e3)} mm" if several_d else "")
            text = [f"{title} {where}, ranked by the mean ± its 95 % confidence half-width: "
                    + " > ".join(items) + "."]
            rows = list(g.itertuples())
            for i in range(len(rows)):
                for j in range(i + 1, len(rows)):
                    a, b = rows[i], rows[j]
                    if not (a.n > 1 and b.n > 1):
                        text.append(f"{names[i]} and {names[j]} are not resolved: one replicate gives no interval.")
                    elif abs(a.mean - b.mean) <= a.ci95_half_width + b.ci95_half_width:
                        text.append(f"{names[i]} and {names[j]} are not resolved: their intervals overlap.")
            if len(text) == 1:
                text.append("No two intervals overlap: the order is resolved.")
            out.append(" ".join(text))
    return out


# ---------------------------------------------------------------- the first screen of `demdeck run`
def first_screen(table: pd.DataFrame | None, response: pd.DataFrame | None, result: ResultFile | None = None) -> str:
    """What `demdeck run` prints: the plateau of each loading stage per wall (held stress in psi and
    MPa against the target) and the response per stage; unsettled stages in a table of their own. A run
    that crushes (fines in its response) also gets the fines per stage and, from its result.json
    (`result`), the K-value and the stages whose fines are a lower bound."""
    out = []
    if table is not None and len(table):
        pl = _loading(plateau_rows(table, []))
        if len(pl):
            pl = pl.astype({"settled_step": object})
            pl.loc[pl["settled_step"] == -1, "settled_step"] = "never"
            out.append("Plateaus (each loading stage's held load per wall, averaged over every step once the "
                       "servo settled):\n\n")
            out.append(_md(*_text_table(pl, [
                ("stage", "stage", 1), ("wall", "wall", 1), ("normal_stress_psi", "held psi", 1),
                ("normal_stress_pa", "held MPa", 1e-6), ("normal_stress_std_pa", "± std MPa", 1e-6, 2),
                ("target_stress_psi", "target psi", 1), ("held_over_target", "held/target", 1),
                ("settled_step", "settled at step", 1)])))
    if response is not None and len(response):
        cols = [("stage", "stage", 1), ("closure_stress_psi", "closure psi", 1),
                ("closure_stress_pa", "closure MPa", 1e-6), ("porosity_core", "porosity (core)", 1, 3),
                ("strain", "strain", 1, 3), ("coordination_number", "coordination", 1, 3),
                ("conductivity_md_ft", "conductivity md·ft", 1), ("settled", "settled", 1)]
        crushing = bool(response["fines_fraction"].astype(float).notna().any())
        if crushing:
            cols.insert(-1, ("fines_fraction", "fines %", 100, 3))
        ok = response[answers(response)]
        bad = response[~answers(response)]
        if len(ok):
            out.append("\nResponse per loading stage (response.csv; formulas in the README):\n\n")
            out.append(_md(*_text_table(ok, cols)))
            small = core_too_small_sentence(ok, "stage")
            if small:
                out.append("\n" + _as_sentence(small) + "\n")
        if len(bad):
            out.append("\nUnsettled stages: the servo had not reached its target when the stage ended, so "
                       "these rows are not an answer (lengthen the stage):\n\n")
            out.append(_md(*_text_table(bad, cols[:3] + [("held_stress_pa", "held MPa", 1e-6)] + cols[3:])))
        note = result.response if result is not None else None
        if crushing and note is not None and note.k_value:
            out.append(_k_line(note.k_value, note.crush_unfinished_stages or []))
    return "".join(out)


def _as_sentence(text: str) -> str:
    """A clause as a sentence of its own: capitalised, a full stop."""
    return text[0].upper() + text[1:] + "."


def _k_line(k: dict, lower: list[str]) -> str:
    """The K-value of a run as a sentence, and the stages whose fines are a lower bound."""
    limit = f"the highest closure stress with at most {100 * K_FINES_LIMIT:g} % fines, ISO 13503-2"
    if k.get("bound") == "below":
        first = k.get("first_stress_psi")
        text = f"below {psi_text(first)} (already the lowest stress tested made more fines)" if first else "untested"
    elif k.get("k_value_psi") is None:
        text = "untested (no loading stage is an answer)"
    else:
        text = psi_text(k["k_value_psi"]) + (" or more (no stress 1000 psi higher was tested)"
                                             if k.get("bound") == "at_least" else "")
    line = f"\nK-value ({limit}, over the stages that are answers): {text}\n"
    if lower:
        line += (f"Fines of stage(s) {', '.join(lower)} are a lower bound: the crush loop reached "
                 f"breakage.max_rounds while its last round still crushed grains (more rounds only add fines, "
                 f"so the K-value can only be lower)\n")
    return line

# ---------------------------------------------------------------- ParaView
def write_pvd(case_dir: str | Path) -> list[Path]:
    """One `.pvd` per dump series of a case, over XML PolyData copies of its files (see module doc)."""
    import pyvista as pv

    from demdeck.parsers import group_series, series

    case_dir = Path(case_dir)
    manifest = _manifest(case_dir)
    dt = manifest.dt_s if manifest is not None else None
    if not dt:
        return []
    out_dir = case_dir / "paraview"
    post = case_dir / "post"
    groups: dict[str, list[tuple[int, Path, str]]] = {}
    from demdeck.parsers.vtk import vtk_kind

    for prefix, items in group_series(post, "vtk").items():
        if items and vtk_kind(items[-1][1]) in ("mesh", "particles"):  # not LIGGGHTS' bounding boxes
            groups[prefix] = [(s, p, "vtk") for s, p in items]
    for prefix, items in group_series(post, "stl").items():
        groups.setdefault(prefix, []).extend((s, p, "stl") for s, p in items)
    pattern = manifest.particle_dumps.pattern if manifest.particle_dumps else None
    if pattern and pattern.endswith(".txt"):
        groups["particles"] = [(s, p, "text") for s, p in series(pattern, case_dir)]
    written = []
    for prefix, items in groups.items():
        if not items:
            continue
        sub = out_dir / prefix
        sub.mkdir(parents=True, exist_ok=True)
        entries = []
        for step, path, kind in sorted(items):
            target = sub / f"{prefix}_{step}.vtp"
            if not target.exists() or target.stat().st_mtime < path.stat().st_mtime:
                mesh = _as_polydata(path, kind, pv)
                if mesh is None:
                    continue
                mesh.save(str(target), binary=True)
            entries.append((step * float(dt), target.relative_to(out_dir)))
        if not entries:
            continue
        body = "\n".join(f'    <DataSet timestep="{t:.9g}" group="" part="0" file="{f.as_posix()}"/>'
                         for t, f in entries)
        text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
                f"  <Collection>\n{body}\n  </Collection>\n</VTKFile>\n")
        pvd = out_dir / f"{prefix}.pvd"
        pvd.write_text(text)
        written.append(pvd)
    return written


def _as_polydata(path: Path, kind: str, pv):
    if kind == "text":
        df = read_lammps_dump(path)
        if df is None or not {"x", "y", "z"} <= set(df.columns):
            return None
        mesh = pv.PolyData(df[["x", "y", "z"]].to_numpy(dtype=float)) if len(df) else pv.PolyData()
        for c in df.columns:
            if c not in ("x", "y", "z") and len(df):
                mesh.point_data[c] = df[c].to_numpy()
        return mesh
    try:
        with pv.vtk_verbosity("off"):
            mesh = pv.read(str(path))
    except Exception:  # a damaged dump is skipped, not fatal to the report
        return None
    return mesh if isinstance(mesh, pv.PolyData) else None


# ---------------------------------------------------------------- figures


def _missing(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def _line_label(meta: dict, cols: list[str], width: int = 36) -> str:
    """A figure line's name: the proppant (engine) and any other varying setting the line has (a setting
    the case does not have is left out; breakage.enabled reads "crushing" / "no crushing"), each at most
    `width` characters."""
    def short(text: str) -> str:
        return text if len(text) <= width else text[:width - 1] + "…"

    def name(c: str) -> str:
        if c in ("proppant", "engine"):
            return str(meta[c])
        if c == BREAKAGE_PARAM:
            return "crushing" if str(meta[c]).lower() == "true" else "no crushing"
        return f"{c.split('.')[-1]}={meta[c]}"

    return ", ".join(short(name(c)) for c in cols if not _missing(meta[c]))


def _panels(df: pd.DataFrame) -> list:
    return sorted(df["diameter_m"].dropna().unique()) if "diameter_m" in df and df["diameter_m"].nunique() > 1 \
        else [None]


def _panel_title(d) -> str:
    return f"d = {d * 1e3:.3g} mm" if d is not None and np.isfinite(d) else ""


def _sel(df: pd.DataFrame, d) -> pd.DataFrame:
    return df if d is None else df[df["diameter_m"] == d]


def _legend_below(fig, handles, labels, extra_rows: int = 0) -> None:
    width = max((len(lab) for lab in labels), default=1)
    ncol = max(1, min(len(labels), 4 if width < 22 else 3 if width < 30 else 2))
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.04 + 0.045 * (math.ceil(len(labels) / ncol) + extra_rows), 1, 1))


#: what the bars of a figure with replicates are (its title, its caption)
BARS_TITLE = "; bars: 95 % confidence interval of the mean"
BARS_CAPTION = "; bars: 95 % confidence interval of the mean over replicates (Student t, t sd / √n)"

RESPONSE_FIGURES = (
    ("porosity_core", "porosity (core)", False, "Porosity in the core versus closure stress"),
    ("strain", "platen strain since the seating stress", False, "Strain versus closure stress"),
    ("conductivity_md_ft", "conductivity (md·ft)", True, "Conductivity (log scale) versus closure stress"),
)


def _key_meta(keys: list[str], key) -> dict:
    return dict(zip(keys, key if isinstance(key, tuple) else (key,)))


def _stress_panels(plt, panels: list):
    """A figure of a panel per diameter side by side, sharing the y axis."""
    return plt.subplots(1, len(panels), figsize=(max(6.0, 4.4 * len(panels)), 3.9), sharey=True, squeeze=False)


def _stress_line(ax, g: pd.DataFrame, q: str, *, color, label: str, dodge: float = 0.0, replicated: bool = False,
                 scale: float = 1.0, **style):
    """One line versus closure stress: the mean of q (x scale) over g's rows at each stress; bars: the 95 %
    confidence interval of the mean over the replicates (Student t; none at a stress of one replicate).
    Returns the mean per stress (psi)."""
    by = g.groupby(g["closure_stress_psi"].map(_psi_key))[q]
    m, n = by.mean() * scale, by.count()
    half = by.std(ddof=1) * scale * np.array([t95(k) / math.sqrt(k) if k > 1 else 0.0 for k in n])
    ax.errorbar(m.index.to_numpy(dtype=float) + dodge, m.to_numpy(), yerr=half.fillna(0).to_numpy() if replicated else None,
                color=color, label=label, **({"marker": "o", "ms": 4, "lw": 1.3, "capsize": 3} | style))
    return m


def _stress_axis(ax, ok: pd.DataFrame, d) -> None:
    """A panel's x axis: closure stress (psi) ticked at the stresses of ok, MPa on the top axis."""
    ticks = sorted({_psi_key(v) for v in ok["closure_stress_psi"]})
    ax.set_xticks(ticks)
    ax.set_xlim(0, 1.12 * max(ticks))
    ax.set_title(_panel_title(d), fontsize=10)
    ax.set_xlabel("closure stress (psi)")
    ax.grid(alpha=0.3, which="both")
    sec = ax.secondary_xaxis("top", functions=(_psi_to_mpa, _mpa_to_psi))
    sec.set_xlabel("MPa", fontsize=8)
    sec.tick_params(labelsize=8)


def _save_figure(plt, fig, axes, ylabel: str, title: str, path: Path, handles=None, labels=None) -> None:
    axes[0][0].set_ylabel(ylabel)
    if handles is None:
        handles, labels = _unique_legend(axes[0])
    fig.suptitle(title, fontsize=10)
    _legend_below(fig, handles, labels)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _line_names(ok: pd.DataFrame, keys: list[str], line_cols: list[str]) -> list[str]:
    """The lines' names, in the order their groups first appear."""
    return list(dict.fromkeys(_line_label(_key_meta(keys, k), line_cols)
                              for k, _ in ok.groupby(keys, sort=False, dropna=False)))


def _colour_cols(cols: list[str]) -> list[str]:
    return [c for c in cols if c not in ("diameter_m", BREAKAGE_PARAM)]


def _palette(frame: pd.DataFrame, params: list[str]) -> dict[str, tuple]:
    """One colour per proppant (and per other varying setting but the diameter and BREAKAGE_PARAM) for
    every figure of a report, in the order the cases first appear: crushing or not is a line style."""
    plt = pyplot()
    _, shown = _display_columns(frame, params)
    cols = [c for c in _colour_cols(shown) if c in frame]
    names = dict.fromkeys(_line_label({k: r[k] for k in cols}, cols) or "run"
                          for _, r in frame.drop_duplicates("case_id").iterrows())
    return {k: plt.cm.tab10(i % 10) for i, k in enumerate(names)}


def _colour(palette: dict, meta: dict, line_cols: list[str]):
    return palette.get(_line_label(meta, _colour_cols(line_cols)) or "run", "C0")


def _crushing_off(meta: dict, line_cols: list[str]) -> bool:
    """A line of a case without crushing where the figure's lines differ in it (drawn dashed)."""
    return BREAKAGE_PARAM in line_cols and str(meta.get(BREAKAGE_PARAM)).lower() != "true"


#: tick mantissas of a log axis, coarsest first: the first set that puts LOG_TICKS_MIN ticks on the axis
LOG_TICK_SUBS = ((1.0,), (1.0, 2.0, 5.0), (1.0, 2.0, 3.0, 5.0, 7.0), tuple(range(1, 10)),
                 tuple(m / 10 for m in range(10, 100, 2)), tuple(m / 10 for m in range(10, 100)))
LOG_TICKS_MIN = 3


def _log_axis(axes) -> None:
    """Log-scale y axes (shared) ticked in plain numbers: 1000, 2000, 5000 md·ft, finer (1200, 1400, ...)
    where the data span less than a decade; no unlabelled minor ticks. Called once the lines are drawn."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    for ax in axes:
        ax.set_yscale("log")
    lo, hi = axes[0].get_ylim()
    decades = range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1)
    for subs in LOG_TICK_SUBS:
        ticks = [m * 10.0 ** k for k in decades for m in subs if lo <= m * 10.0 ** k <= hi]
        if len(ticks) >= LOG_TICKS_MIN:
            break
    for ax in axes:
        ax.yaxis.set_major_locator(FixedLocator(ticks))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.10g}"))
        ax.yaxis.set_minor_locator(NullLocator())
    axes[0].set_ylim(lo, hi)


def _replicated(ok: pd.DataFrame, keys: list[str]) -> bool:
    """Whether some line of a figure (a group of keys) has several replicates at a stage."""
    return bool(ok.groupby(keys + ["stage"], dropna=False)["case_id"].nunique().max() > 1)


def _dodge(lines: list[str], lab: str, ok: pd.DataFrame, replicated: bool) -> float:
    """Lines side by side at each stress (a small dodge, psi) where they have bars, so that their bars do
    not overlap."""
    if not replicated or lab not in lines:
        return 0.0
    return (lines.index(lab) - (len(lines) - 1) / 2) * 0.012 * float(ok["closure_stress_psi"].max())


def _response_figures(response: pd.DataFrame, params: list[str], fig_dir: Path, palette: dict
                      ) -> list[tuple[str, Path]]:
    """One figure per quantity of RESPONSE_FIGURES versus closure stress: settled rows only, mean and
    95 % confidence interval over replicates, a line per proppant (and per other varying setting), a panel
    per diameter; psi below, MPa on the top axis."""
    plt = pyplot()
    ok = response[answers(response)]
    if ok.empty:
        return []
    keys, shown = _display_columns(response, params)
    line_cols = [k for k in shown if k != "diameter_m"]
    lines = _line_names(ok, keys, line_cols)
    panels = _panels(ok)
    replicated = _replicated(ok, keys)
    # response.permeability = "pore_scale": its conductivity beside Kozeny-Carman's, dotted, in the same colour
    pore = {"conductivity_md_ft": "conductivity_pore_md_ft"}
    pore = {q: c for q, c in pore.items() if c in ok.columns and ok[c].notna().any()}
    out = []
    for q, ylabel, log, title in RESPONSE_FIGURES:
        if q in pore:
            title += "; dotted with triangles: pore-scale (lattice Boltzmann on the core box), beside Kozeny-Carman"
        fig, axes = _stress_panels(plt, panels)
        for ax, d in zip(axes[0], panels):
            for key, g in _sel(ok, d).groupby(keys, sort=False, dropna=False):
                meta = _key_meta(keys, key)
                lab = _line_label(meta, line_cols)
                colour = _colour(palette, meta, line_cols)
                dodge = _dodge(lines, lab, ok, replicated)
                _stress_line(ax, g, q, color=colour, label=lab, dodge=dodge, replicated=replicated,
                             **({"ls": "--", "marker": "s", "mfc": "none"} if _crushing_off(meta, line_cols) else {}))
                if q in pore and g[pore[q]].notna().any():   # the pore-scale solve beside Kozeny-Carman
                    _stress_line(ax, g[g[pore[q]].notna()], pore[q], color=colour, label=f"{lab} (pore-scale)",
                                 dodge=dodge, replicated=replicated, ls=":", marker="^")
            _stress_axis(ax, ok, d)
        if log:
            _log_axis(axes[0])
        p = fig_dir / f"{q}_vs_stress.png"
        _save_figure(plt, fig, axes, ylabel, title + (BARS_TITLE if replicated else ""), p)
        out.append((title + ": a line per proppant, a panel per diameter"
                    + (BARS_CAPTION if replicated else "") + "; unsettled "
                    "stages left out", p))
    return out


def _crushing_figures(response: pd.DataFrame, params: list[str], crush: Crushing,
                      fig_dir: Path, palette: dict) -> list[tuple[str, Path]]:
    """With crushing: the fines (%) versus closure stress of the crushing cases, with the K-value limit;
    and where the study has cases without crushing that differ in nothing else, the conductivity of both
    (solid: with crushing, dashed: without). Settled rows only; a line per proppant (and per other varying
    setting but BREAKAGE_PARAM), one colour per line in both figures, a panel per diameter."""
    from matplotlib.lines import Line2D

    plt = pyplot()
    ok = response[answers(response)]
    if ok.empty:
        return []
    keys, shown = _display_columns(response, params)
    keys = [k for k in keys if k != BREAKAGE_PARAM]
    line_cols = [k for k in shown if k not in ("diameter_m", BREAKAGE_PARAM)]
    lines = _line_names(ok, keys, line_cols)
    out = []

    fines = ok[ok["case_id"].isin(crush.cases) & ok["fines_fraction"].astype(float).notna()]
    if len(fines):
        replicated = _replicated(fines, keys)
        panels = _panels(fines)
        fig, axes = _stress_panels(plt, panels)
        top = 100.0 * K_FINES_LIMIT
        bound = False
        for ax, d in zip(axes[0], panels):
            for key, g in _sel(fines, d).groupby(keys, sort=False, dropna=False):
                lab = _line_label(_key_meta(keys, key), line_cols) or "run"
                m = _stress_line(ax, g, "fines_fraction", color=_colour(palette, _key_meta(keys, key), line_cols),
                                 label=lab,
                                 replicated=replicated, scale=100.0, dodge=_dodge(lines, lab, fines, replicated))
                top = max(top, float(np.nanmax(m.to_numpy())))
                low = sorted({_psi_key(r.closure_stress_psi) for r in g.itertuples(index=False)
                              if (r.case_id, r.stage) in crush.unfinished})
                if low:
                    bound = True
                    ax.plot(low, m.loc[low].to_numpy(), ls="none", marker="^", ms=10, mfc="none",
                            mec=_colour(palette, _key_meta(keys, key), line_cols), mew=1.2)
            ax.axhline(100.0 * K_FINES_LIMIT, color="k", ls="--", lw=1.0)
            ax.set_ylim(-0.03 * top, 1.12 * top)   # a point at no fines stays whole
            _stress_axis(ax, fines, d)
        handles, labels = _unique_legend(axes[0])
        handles.append(Line2D([], [], color="k", ls="--", lw=1.0))
        labels.append(f"K-value limit: {100 * K_FINES_LIMIT:g} % fines (ISO 13503-2)")
        if bound:
            handles.append(Line2D([], [], ls="none", marker="^", ms=8, mfc="none", mec="0.3"))
            labels.append("lower bound: breakage.max_rounds reached")
        p = fig_dir / "fines_fraction_vs_stress.png"
        _save_figure(plt, fig, axes, "fines (% of the mass)", "Fines versus closure stress"
                     + (BARS_TITLE if replicated else ""), p, handles, labels)
        out.append(("Fines (mass % of grains below the fines sieve) versus closure stress: a line per proppant, "
                    "a panel per diameter; dashed: the 10 % limit of the K-value"
                    + ("; triangles: a lower bound (the crush loop reached breakage.max_rounds)" if bound else "")
                    + (BARS_CAPTION if replicated else "")
                    + "; unsettled stages left out", p))

    pairs, pkeys = _crushing_pairs(response, params, crush)
    if len(pairs):
        replicated = _replicated(pairs, pkeys + ["crushing"])
        panels = _panels(pairs)
        fig, axes = _stress_panels(plt, panels)
        for ax, d in zip(axes[0], panels):
            for key, g in _sel(pairs, d).groupby(pkeys + ["crushing"], sort=False, dropna=False):
                meta = _key_meta(pkeys + ["crushing"], key)
                lab = _line_label(meta, line_cols) or "run"
                _stress_line(ax, g, "conductivity_md_ft", color=_colour(palette, meta, line_cols), label=lab,
                             replicated=replicated, ls="-" if meta["crushing"] else "--",
                             dodge=_dodge(lines, lab, pairs, replicated) * (1 if meta["crushing"] else -1),
                             marker="o" if meta["crushing"] else "s", mfc=None if meta["crushing"] else "none")
            _stress_axis(ax, pairs, d)
        _log_axis(axes[0])
        names = [k for k in lines if k in {_line_label(_key_meta(pkeys, k2), line_cols) or "run"
                                           for k2, _ in pairs.groupby(pkeys, sort=False, dropna=False)}]
        handles = [Line2D([], [], color=palette.get(k, "C0"), lw=1.5) for k in names]
        handles += [Line2D([], [], color="0.3", ls="-", marker="o", ms=4),
                    Line2D([], [], color="0.3", ls="--", marker="s", ms=4, mfc="none")]
        p = fig_dir / "conductivity_md_ft_crushing_vs_stress.png"
        _save_figure(plt, fig, axes, "conductivity (md·ft)", "Conductivity (log scale) with and without crushing "
                     "versus closure stress" + (BARS_TITLE if replicated else ""), p,
                     handles, names + ["with crushing", f"without crushing ({BREAKAGE_PARAM} = false)"])
        out.append(("Conductivity with and without crushing versus closure stress: a colour per proppant, a panel "
                    "per diameter; solid: with crushing, dashed: the same case without"
                    + (BARS_CAPTION if replicated else "")
                    + "; unsettled stages left out", p))
    return out


def _unique_legend(axes):
    handles, labels, seen = [], [], set()
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in seen and not lab.startswith("_"):
                seen.add(lab)
                handles.append(h)
                labels.append(lab)
    return handles, labels


def _stress_time_figure(inp: Inputs, fig_dir: Path, palette: dict) -> tuple[str, Path] | None:
    """The platens' every-step averaged normal stress versus time (psi; MPa on the right axis), a line
    per proppant, a panel per diameter; solid: the servo platen, dashed: the other walls; dotted: the
    target."""
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    plt = pyplot()
    t = inp.stress
    if t.empty or "time_s" not in t or t["time_s"].isna().all():
        return None
    keys, shown = _display_columns(inp.response if len(inp.response) else inp.cases, inp.params)
    keys = [k for k in keys if k in t]
    line_cols = [k for k in shown if k != "diameter_m" and k in t]
    panels = _panels(t)
    cols = _colour_cols(line_cols)
    labels = list(dict.fromkeys(_line_label({k: r[k] for k in cols}, cols) or "run"
                                for _, r in t.drop_duplicates("case_id").iterrows()))
    fig, axes = plt.subplots(1, len(panels), figsize=(max(6.5, 4.6 * len(panels)), 3.9), sharey=True,
                             squeeze=False)
    for ax, d in zip(axes[0], panels):
        for cid, sub in _sel(t, d).groupby("case_id", sort=False):
            colour = _colour(palette, {k: sub[k].iloc[0] for k in line_cols}, line_cols)
            servo = sub.loc[sub["target_stress_pa"].notna(), "wall"]
            servo = servo.iloc[0] if len(servo) else None
            for wall, g in sub.groupby("wall", sort=False):
                g = g[g["mean_normal_stress_pa"].notna()].sort_values("time_s")
                main = wall == servo
                ax.plot(g["time_s"] * 1e3, g["mean_normal_stress_pa"] / PSI_PA, color=colour,
                        ls="-" if main else "--", lw=1.2 if main else 0.8, alpha=0.85)
            tgt = sub[sub["target_stress_pa"].notna()].sort_values("time_s")
            if len(tgt):
                ax.step(tgt["time_s"] * 1e3, tgt["target_stress_pa"] / PSI_PA, where="post", color="k",
                        ls=":", lw=0.8)
        ax.set_title(_panel_title(d), fontsize=10)
        ax.set_xlabel("time (ms)")
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("platen normal stress (psi)")
    sec = axes[0][-1].secondary_yaxis("right", functions=(_psi_to_mpa, _mpa_to_psi))
    sec.set_ylabel("MPa")
    handles = [Line2D([], [], color=palette.get(k, "C0"), lw=1.5) for k in labels]
    handles += [Line2D([], [], color="0.3", ls="-"), Line2D([], [], color="0.3", ls="--"),
                Line2D([], [], color="k", ls=":")]
    names = labels + ["servo platen", "other walls", "servo target"]
    fig.suptitle("Platen stress (every-step average over each output interval) versus time", fontsize=10)
    _legend_below(fig, handles, names)
    p = fig_dir / "stress_vs_time.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return ("Platen normal stress versus time: a line per case, colour per proppant, a panel per diameter; "
            "solid: servo platen, dashed: the other walls, dotted: the servo target", p)


# ---------------------------------------------------------------- the report
@dataclass
class Report:
    markdown: Path
    html: Path
    figures: list[Path]
    tables: dict[str, Path]
    pvd: list[Path] = field(default_factory=list)
    n_done: int = 0

    @property
    def n_pvd(self) -> int:
        return len(self.pvd)


def write_report(target: str | Path, *, paraview: bool = True, fraction: float = 0.5) -> Report:
    """The report of a study directory (collected afresh first) or of one run directory, in
    TARGET/report/ (module docstring)."""
    from demdeck.fsutil import atomic_write
    from demdeck.run.status import is_run_dir

    from demdeck.lab.compare import STUDY_DIR, is_lab_dir

    target = Path(target)
    lab_dir = None
    if is_lab_dir(target):             # a lab directory: its study's report, led by the lab comparison
        lab_dir, target = target, target / STUDY_DIR
    if (target / STUDY_JSON).is_file():
        inp = _study_inputs(target)
    elif is_run_dir(target):
        inp = _run_inputs(target)
    else:
        raise DemError(f"{target} is neither a study directory (no {STUDY_JSON}) nor a run directory "
                       f"(no outputs.json and in.deck)")
    if lab_dir is not None:
        inp = replace(inp, out_dir=lab_dir / REPORT_DIR, title=f"{inp.title} against the lab")
    rdir = claim_dir(inp.out_dir, "report", flag="the report folder",
                     resumable=lambda d: (d / "report.md").is_file())
    earlier = (read_marker(rdir) or {}).get("figures") or []
    fig_dir = rdir / "figures"
    fig_dir.mkdir(exist_ok=True)
    resp, params = inp.response, inp.params
    plat = plateau_rows(inp.stress, inp.lead, fraction)
    cost = inp.cases.copy()
    cost["particle_steps_per_core_s"] = [
        float(r.particles) * float(r.steps) / (float(r.wall_s) * float(r.np))
        if r.wall_s and r.steps and r.particles and r.np else math.nan for r in cost.itertuples(index=False)]
    crush = _crushing(inp)
    summary_cells, summary = summary_table(resp, params, crush) if len(resp) else (None, pd.DataFrame())
    tables = {}
    for name, df in (("summary", summary), ("plateaus", plat), ("cost", cost)):
        p = rdir / f"{name}.csv"
        atomic_write(p, lambda tmp, df=df: df.to_csv(tmp, index=False))
        tables[name] = p
    palette = _palette(resp if len(resp) else inp.cases, params)   # one colour per proppant in every figure
    figs = (_response_figures(resp, params, fig_dir, palette) if len(resp) else [])
    if crush is not None:
        figs += _crushing_figures(resp, params, crush, fig_dir, palette)
    st = _stress_time_figure(inp, fig_dir, palette)
    if st:
        figs.append(st)
    pvds: list[Path] = []
    if paraview:
        for d in inp.case_dirs.values():
            pvds += write_pvd(d)

    _, shown = _display_columns(resp if len(resp) else inp.cases, params)
    scols = [(k, "diameter mm" if k == "diameter_m" else k, 1e3 if k == "diameter_m" else 1) for k in shown]
    pcols = scols + [(k, k, 1) for k in params if k not in ("material.proppant", "particles.diameters_m")
                     and k not in shown and not (k == "insertion.seed" and "replicate" in params)]
    sections: list[tuple[str, str, object]] = lab_sections(lab_dir, fig_dir) if lab_dir is not None else []
    sections += [("p", p, None) for p in inp.intro]
    if summary_cells is not None:
        replicated = len(summary) and summary["replicates"].max() > 1
        small = core_too_small_sentence(resp, "case_id") if len(resp) else None
        sections.append(("h2", "The answer: porosity and conductivity at each closure stress" if crush is None
                         else "The answer: porosity, conductivity and fines at each closure stress, and the K-value",
                         summary_cells))
        sections.append(("p", "Porosity in the core box (two grain diameters from every wall and platen) at "
                              "the end of each loading stage; conductivity = Kozeny–Carman permeability "
                              "(Sauter mean diameter, core porosity; the whole cell's where the core box is too "
                              "small or the scene reads the whole gap, flow_basis \"pack\" in response.csv, as "
                              "the lab's conductivity protocol does) × pack width at 2 lb/ft² of proppant, in "
                              "md·ft (formulas and sources: the README). "
                         + ("Cells: mean ± sample standard deviation over the replicates whose stage "
                            "settled. " if replicated else "")
                         + (f"{UNDEFINED}: not defined for this pack (NaN in response.csv), e.g. no core "
                            "box where it would be less than 4 largest grain diameters across inside margins "
                            "of 2 from each wall and platen. "
                            if (summary_cells[1] and any(UNDEFINED in c for r in summary_cells[1] for c in r))
                            else "")
                         + (_as_sentence(small) + " " if small else "")
                         + "The last column checks the servo: the held plateau stress over its target, for "
                           "the stage furthest from 1 (a check, not a result). Every case's numbers: "
                           "the response table below and `response.csv`.", None))
        sections += [("p", text, None) for text in ranking(inp.stats, resp, params)]
        if crush is not None:
            sections += _crushing_paragraphs(crush, summary_cells)
        off = _crushing_off_note(inp, resp)
        if off:
            sections.append(("p", off, None))
        missing = inp.cases[~inp.cases["state"].isin(ANSWERED)]
        if len(missing):
            sections.append(("p", f"Not in this table: {len(missing)} case(s) without an answer ("
                             + "; ".join(f"{r.proppant}, {_fmt(r.diameter_m * 1e3)} mm: {r.state}"
                                         for r in missing.itertuples(index=False))
                             + "; the failed ones, with the reason, under Failed cases below).", None))
    elif inp.stress is not None:
        sections.append(("p", "No response table: the runs dumped no loading stage (a deck of an older "
                              "demdeck, or a scene without a closure stress).", None))
    if len(resp):
        bad = resp[~answers(resp)]
        if len(bad):
            bad = bad.assign(why=["servo unsettled" if not ok else "still compacting" for ok in bad["settled"]])
            sections.append(("h2", "Unsettled loading stages (not an answer)", _text_table(bad, [
                ("case_id", "case", 1)] + pcols + [
                ("stage", "stage", 1), ("closure_stress_psi", "target psi", 1),
                ("closure_stress_pa", "target MPa", 1e-6),
                ("held_stress_pa", "held psi", 1 / PSI_PA), ("held_stress_pa", "held MPa", 1e-6),
                ("why", "why", 1)])))
            sections.append(("p", "When these stages ended, the servo had not brought the platen stress within "
                                  "tolerance of its target (servo unsettled), or it had but the pack went on "
                                  "compacting at the held stress (still compacting: result.json "
                                  "unstable_stages): they are in no figure and no summary cell (lengthen the "
                                  "stage; a pack that drifts at every length points at the time step, "
                                  "docs/timestep.md).", None))
    for title, p in figs:
        sections.append(("fig", title, p))
    unpaired = _unpaired(resp, params, crush) if crush is not None and len(resp) else None
    if unpaired is not None:
        sections.append(("p", "Conductivity without crushing is in no figure"
                         + (f" for {', '.join(unpaired)}" if unpaired else "") + ": it needs a case with "
                         f"`{BREAKAGE_PARAM} = false` beside each crushing one (a sweep axis "
                         f"`\"{BREAKAGE_PARAM}\" = [true, false]`, docs/studies.md).", None))
    if len(resp):
        spread = (spread_table(inp.stats, resp, params, SPREAD_QUANTITIES + (("fines_fraction",) if crush else ()))
                  if len(inp.stats) else None)
        if spread is not None:
            sections.append(("h2", "Spread over replicates", spread))
            sections.append(("p", "Over the settled replicates of each group and stage: sample standard "
                                  "deviation s (ddof 1) and the range. Replicates for ±1 %: "
                                  "N = (2 s / (0.01 mean))², the count whose 95 % confidence half-width "
                                  "(≈ 2 s / √N) is 1 % of the mean. Every quantity: `response_stats.csv`.",
                             None))
        cols = [("case_id", "case", 1)] + pcols + [
            ("stage", "stage", 1), ("closure_stress_psi", "closure psi", 1),
            ("closure_stress_pa", "closure MPa", 1e-6), ("porosity_core", "porosity (core)", 1, 3),
            ("porosity", "porosity (cell)", 1, 3), ("strain", "strain", 1, 3),
            ("coordination_number", "coordination", 1, 3), ("rattler_fraction", "rattlers", 1, 2),
            ("permeability_darcy", "k darcy", 1), ("pack_width_m", "width mm", 1e3),
            ("conductivity_md_ft", "conductivity md·ft", 1), ("max_contact_force_n", "max contact N", 1, 3),
            ("settled", "settled", 1)]
        settled = resp[answers(resp)]
        if crush is not None:
            settled = settled.assign(fines_text=[crush.fines_cell(r.to_frame().T) if r["case_id"] in crush.cases
                                                 else "" for _, r in settled.iterrows()])
            at = [c[0] for c in cols].index("max_contact_force_n")
            cols[at:at] = [("fines_text", "fines %", 1), ("crushed_grains", "crushed", 1),
                           ("crushed_grains_total", "crushed total", 1)]
        if len(settled):
            sections.append(("h2", "Response per case and loading stage", _text_table(settled, cols)))
            sections.append(("p", "Settled stages only" + (" (the unsettled ones are in their own table above)"
                                                           if len(settled) < len(resp) else "")
                             + "; every column of every row: `response.csv`.", None))
    cost_cols = [("case_id", "case", 1)] + pcols + [
        ("engine", "engine", 1), ("state", "state", 1), ("wall_s", "wall s", 1), ("steps", "steps", 1),
        ("particles", "particles", 1), ("np", "ranks", 1),
        ("particle_steps_per_core_s", "particle-steps/core-s", 1), ("predicted_wall_s", "predicted s", 1)]
    sections.append(("h2", "Cases and cost", _text_table(cost, cost_cols)))
    failed = inp.cases[inp.cases["state"] == "failed"]
    if len(failed):
        sections.append(("h2", "Failed cases", _text_table(failed, [("case_id", "case", 1)] + pcols
                                                            + [("reason", "reason", 1)])))
    if pvds:
        rel = [os.path.relpath(p, rdir) for p in pvds]
        sections.append(("h2", "ParaView", None))
        sections.append(("p", "Time series with physical time (step x dt), one collection per dump series "
                              "of each case: " + ", ".join(f"`{r}`" for r in rel), None))
    if not plat.empty:
        pl_cols = [("case_id", "case", 1)] + pcols + [
            ("stage", "stage", 1), ("wall", "wall", 1), ("normal_stress_psi", "normal psi", 1),
            ("normal_stress_pa", "normal MPa", 1e-6), ("normal_stress_std_pa", "± std MPa", 1e-6),
            ("shear_stress_pa", "shear MPa", 1e-6), ("vtk_normal_stress_pa", "normal (VTK) MPa", 1e-6),
            ("target_stress_psi", "target psi", 1), ("held_over_target", "held/target", 1),
            ("first_step", "from step", 1), ("last_step", "to step", 1)]
        sections.append(("h2", "Plateau wall stresses per case, loading stage and wall", _text_table(
            _loading(plat), pl_cols)))
        sections.append(("p", f"The servo check in full: the last {fraction:g} of each stage's rows from the "
                              f"step the servo settled (tables.plateaus); normal = the every-step averaged wall "
                              f"force over the wall area; shear = the mean VTK shear stress over the window. "
                              f"`plateaus.csv` holds every stage in Pa.", None))

    md = [f"# {inp.title}\n"]
    body = []
    for kind, text, payload in sections:
        if kind == "p":
            md.append(text + "\n")
            body.append(f"<p>{_inline_html(text)}</p>")
        elif kind == "h2":
            md.append(f"## {text}\n")
            body.append(f"<h2>{html.escape(text)}</h2>")
            if payload is not None:
                md.append(_md(*payload))
                body.append(_html_table(*payload))
        elif kind == "fig":
            rel = payload.relative_to(rdir).as_posix()
            md.append(f"![{text}]({rel})\n\n*{text}*\n")
            data = base64.b64encode(payload.read_bytes()).decode("ascii")
            body.append(f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(text)}">'
                        f"<figcaption>{html.escape(text)}</figcaption></figure>")
    md_path, html_path = rdir / "report.md", rdir / "report.html"
    atomic_write(md_path, lambda tmp: Path(tmp).write_text("\n".join(md)))
    page = ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(inp.title)}</title><style>"
            "body{font-family:sans-serif;max-width:1250px;margin:2em auto;padding:0 1em;color:#222}"
            "table{border-collapse:collapse;font-size:13px;margin:1em 0}"
            "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#eee}"
            "table{display:block;overflow-x:auto;max-width:100%}td:first-child{text-align:left;white-space:nowrap}"
            "figure{margin:1.5em 0}figcaption{font-size:13px;color:#555}"
            "img{max-width:100%}code{background:#f4f4f4}</style></head><body>\n"
            f"<h1>{html.escape(inp.title)}</h1>\n" + "\n".join(body) + "\n</body></html>\n")
    atomic_write(html_path, lambda tmp: Path(tmp).write_text(page, encoding="utf-8"))
    written = sorted({p.name for _, p in figs} | {p.name for kind, _, p in sections if kind == "fig"})
    for name in set(map(str, earlier)) - set(written):  # figures of an earlier report of this folder
        (fig_dir / Path(name).name).unlink(missing_ok=True)
    write_marker(rdir, "report", figures=written)
    n_done = int(inp.cases["state"].isin(ANSWERED).sum())
    return Report(md_path, html_path, [p for _, p in figs], tables, pvds, n_done)


def _crushing_paragraphs(crush: Crushing, summary_cells) -> list[tuple[str, str, None]]:
    """What the answer's fines and K-value columns are, and the footnote of a lower bound."""
    sieve = (", ".join(f"{_fmt(d * 1e3)} mm" for d in crush.fines_below_m) + " here; "
             if crush.fines_below_m else "")
    out = [("p", "Fines: the mass percentage of grains smaller than the fines sieve, `breakage.fines_below_m` "
                 f"({sieve}by default the lower sieve of the pack's ISO 13503-2 size designation), at the end of each loading stage, after its crush rounds (a crushed grain "
                 "becomes fragments of its volume, `breakage.fragment_model`, and the stage settles again, until a "
                 "round crushes nothing). K-value (ISO 13503-2): the highest closure stress, in 1000 psi "
                 f"steps, at which the pack makes at most {100 * K_FINES_LIMIT:g} % fines; ≥: no stress "
                 "1000 psi above it was loaded; < X: the first stress, X psi, already made more. ISO crushes "
                 "a fresh sample at each stress; here one pack climbs the stresses in turn (breakage/iso.py).",
            None)]
    if any(c.endswith(" " + LOWER_BOUND) for r in summary_cells[1] for c in r):
        out.append(("p", f"{LOWER_BOUND} {LOWER_BOUND_NOTE}: the stage's last crush round still crushed "
                         "grains (breakage.json), so more rounds would have crushed more.", None))
    return out


def _inline_html(text: str) -> str:
    """Markdown's **bold** and `code` in a paragraph, as HTML."""
    s = html.escape(text)
    s = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", s)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", s)
