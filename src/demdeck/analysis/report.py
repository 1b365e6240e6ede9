"""``write_report(DIR)`` -> ``DIR/report/``: ``report.md`` and ``report.html`` (the same tables), the
figures in ``figures/``, and the numbers behind the tables in SI units in ``plateaus.csv`` (per case,
stage and wall), ``compaction.csv`` (per case and stage) and ``cost.csv`` (per case). All numbers come
from ``collected.parquet`` (written afresh first) through :func:`demdeck.tables.plateaus`:

- plateau stresses: ``tables.plateaus`` windows (the last half of each stage's rows once the servo
  has settled); normal = the every-step averaged wall force over the wall area, shear = the mean of
  the VTK shear stress over the dumps in the same window (NaN without VTK dumps, e.g. on LAMMPS);
- wall gap = |servo wall position (mean over the window) - the opposite wall's|, the opposite wall
  being the wall on the servo's axis that it moves toward (a mesh, a plane, else the domain bound);
  wall strain = 1 - gap / gap0 with gap0 the gap at step 0 (the positions in the scene);
  packing fraction = particle volume / (servo wall area x gap), particle volume from the last particle
  dump when there is one, else particles (the engine's count) x the mean grain volume of the mix;
- cost: the engine's wall time, steps, particles, ranks, and particle-steps per second per core.

``write_pvd(case_dir)`` converts each dump series of a case (mesh VTK, particle VTK or LAMMPS text
dumps, STL wall snapshots) to XML PolyData (ParaView's PVD collections read only XML VTK files) in
``case_dir/paraview/`` and writes one ``<series>.pvd`` per series with the physical time
(step x dt) of each file.
"""

from __future__ import annotations

import html
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from demdeck.errors import DemError
from demdeck.parsers.dump import read_lammps_dump
from demdeck.sweep.collect import CASE_COLUMNS, Collected, collect
from demdeck.sweep.state import CASE_JSON, CASES_DIR, SPECS_DIR, read_json, read_study_dir

REPORT_DIR = "report"


# ---------------------------------------------------------------- summaries
def _pick(df: pd.DataFrame, *names: str) -> str:
    for n in names:
        if n in df.columns:
            return n
    raise KeyError(names[0])


def _geometry(spec: dict, manifest: dict) -> dict | None:
    """Servo wall name, its initial position, the opposite wall's position and the servo wall area."""
    scene = spec.get("scene") or {}
    walls = scene.get("walls") or {}
    servo = walls.get("servo")
    if not servo:
        return None
    meshes = {m["name"]: m for m in walls.get("meshes", [])}
    sm = meshes.get(servo["mesh"])
    if sm is None or sm.get("position_m") is None:
        return None
    axis, pos0, direction = sm.get("axis", "z"), float(sm["position_m"]), int(servo.get("direction", -1))
    cands = [float(m["position_m"]) for n, m in meshes.items()
             if n != sm["name"] and m.get("axis", "z") == axis and m.get("position_m") is not None]
    cands += [float(p["position_m"]) for p in walls.get("planes", []) if p["axis"] == axis]
    ahead = [p for p in cands if (p - pos0) * direction > 0]
    i = "xyz".index(axis)
    bound = scene["domain"]["lo_m" if direction < 0 else "hi_m"][i]
    opposite = min(ahead, key=lambda p: abs(p - pos0)) if ahead else float(bound)
    area = next((w["area_m2"] for w in manifest.get("walls", []) if w.get("name") == sm["name"]), None)
    return {"servo": sm["name"], "pos0": pos0, "opposite": opposite, "area_m2": area}


def _particle_volume(case_dir: Path, spec: dict, manifest: dict, particles) -> tuple[float, str]:
    from demdeck.parsers import group_series

    dumps = group_series(case_dir / "post", "vtk").get("particles")
    if dumps:
        try:
            from demdeck.parsers.vtk import read_particles_vtk

            p = read_particles_vtk(dumps[-1][1])
            if len(p) and "radius" in p.columns:
                return float((4.0 / 3.0 * math.pi * p["radius"] ** 3).sum()), "particle dump"
        except DemError:
            pass
    txt = (manifest.get("particle_dumps") or {}).get("pattern")
    if txt:
        from demdeck.parsers import series

        items = series(txt, case_dir)
        if items:
            p = read_lammps_dump(items[-1][1])
            if p is not None and len(p) and "radius" in p.columns:
                return float((4.0 / 3.0 * math.pi * p["radius"] ** 3).sum()), "particle dump"
    if not particles:
        return math.nan, ""
    from demdeck.physics import mean_particle_volume
    from demdeck.scene.load import scene_from_dict

    return float(particles) * mean_particle_volume(scene_from_dict(spec["scene"])), "count x mean volume"


@dataclass
class Summary:
    plateaus: pd.DataFrame       # case, stage, wall
    compaction: pd.DataFrame     # case, stage
    cost: pd.DataFrame           # case


def summarize(study_dir: str | Path, collected: Collected, fraction: float = 0.5) -> Summary:
    from demdeck.tables import plateaus

    study_dir = Path(study_dir)
    t = collected.table
    lead = list(CASE_COLUMNS) + collected.param_columns
    plat_rows, comp_rows = [], []
    for cid, sub in t.groupby("case_id", sort=False):
        meta = {k: sub[k].iloc[0] for k in lead}
        stress = sub.drop(columns=lead)
        pl = plateaus(stress, fraction=fraction)
        if pl.empty:
            continue
        c_mean = _pick(pl, "mean_normal_stress_pa", "mean_normal_stress_pa_mean")
        c_std = _pick(pl, "mean_normal_stress_std_pa", "mean_normal_stress_pa_std")
        c_vtk = _pick(pl, "normal_stress_pa", "normal_stress_pa_mean")
        case_dir = study_dir / CASES_DIR / cid
        spec = read_json(study_dir / SPECS_DIR / f"{cid}.json") or {}
        manifest = read_json(case_dir / "outputs.json") or {}
        outcome = read_json(case_dir / CASE_JSON) or {}
        geo = _geometry(spec, manifest)
        vol, vol_source = _particle_volume(case_dir, spec, manifest, outcome.get("particles")) if geo else (math.nan, "")
        for r in pl.itertuples(index=False):
            w = stress[(stress["stage"] == r.stage) & (stress["wall"] == r.wall)
                       & (stress["step"] >= r.first_step) & (stress["step"] <= r.last_step)]
            shear = w["shear_stress_pa"].astype(float)
            plat_rows.append(meta | {
                "stage": r.stage, "wall": r.wall, "first_step": int(r.first_step), "last_step": int(r.last_step),
                "n_rows": int(r.n_rows), "normal_stress_pa": getattr(r, c_mean),
                "normal_stress_std_pa": getattr(r, c_std), "vtk_normal_stress_pa": getattr(r, c_vtk),
                "shear_stress_pa": float(shear.mean()) if shear.notna().any() else math.nan,
                "n_vtk_dumps": int(shear.notna().sum()), "target_stress_pa": r.target_stress_pa,
                "relative_error": r.relative_error})
            if geo is not None and r.wall == geo["servo"]:
                pos = w["wall_position_m"].astype(float)
                gap0 = abs(geo["pos0"] - geo["opposite"])
                gap = abs(float(pos.mean()) - geo["opposite"]) if pos.notna().any() else math.nan
                area = geo["area_m2"] or math.nan
                comp_rows.append(meta | {
                    "stage": r.stage, "target_stress_pa": r.target_stress_pa,
                    "normal_stress_pa": getattr(r, c_mean), "wall_gap_m": gap, "initial_gap_m": gap0,
                    "wall_strain": 1.0 - gap / gap0 if gap0 > 0 else math.nan,
                    "packing_fraction": vol / (area * gap) if gap and area and np.isfinite(gap) else math.nan,
                    "particle_volume_m3": vol, "particle_volume_source": vol_source})
    cost = collected.cases.copy()
    per = []
    for r in cost.itertuples(index=False):
        ok = r.wall_s and r.steps and r.particles and r.np
        per.append(float(r.particles) * float(r.steps) / (float(r.wall_s) * float(r.np)) if ok else math.nan)
    cost["particle_steps_per_core_s"] = per
    return Summary(pd.DataFrame(plat_rows), pd.DataFrame(comp_rows), cost)


# ---------------------------------------------------------------- ParaView
def write_pvd(case_dir: str | Path) -> list[Path]:
    """One `.pvd` per dump series of a case, over XML PolyData copies of its files (see module doc)."""
    import pyvista as pv

    from demdeck.parsers import group_series, series

    case_dir = Path(case_dir)
    manifest = read_json(case_dir / "outputs.json") or {}
    dt = manifest.get("dt_s")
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
    pattern = (manifest.get("particle_dumps") or {}).get("pattern")
    if pattern and pattern.endswith(".txt"):
        groups["particles"] = [(s, p, "lammps") for s, p in series(pattern, case_dir)]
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
    if kind == "lammps":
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
def _groups(cases: pd.DataFrame, params: list[str]) -> tuple[str | None, list[str]]:
    """Panel column (the diameter, when it varies) and the columns that tell a figure's lines apart."""
    varying = [k for k in ["engine", "proppant", *params] if k in cases and cases[k].astype(str).nunique() > 1]
    panel = "diameter_m" if cases["diameter_m"].nunique() > 1 else None
    line = [k for k in varying if k not in ("particles.diameters_m", "material.proppant")]
    return panel, line


def _label(row, cols: list[str]) -> str:
    if not cols:
        return str(row["case_id"])[:8]
    return ", ".join(str(row[c]) if c in ("proppant", "engine") else f"{c.split('.')[-1]}={row[c]}" for c in cols)


def _figures(study_dir: Path, collected: Collected, summary: Summary, fig_dir: Path) -> list[tuple[str, Path]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    t, cases = collected.table, collected.cases[collected.cases["state"] == "done"]
    if cases.empty:
        return []
    panel, line_cols = _groups(cases, collected.param_columns)
    panels = sorted(cases[panel].unique()) if panel else [None]
    lines = list(dict.fromkeys(_label(r, line_cols) for _, r in cases.iterrows()))
    colors = {k: plt.cm.tab10(i % 10) for i, k in enumerate(lines)}
    servo_wall = {}
    for cid, sub in t.groupby("case_id", sort=False):
        s = sub[sub["target_stress_pa"].notna()]["wall"]
        servo_wall[cid] = s.iloc[0] if len(s) else None
    out = []

    # stress versus step: a line per proppant (and other varying settings), a panel per diameter
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.8), sharey=True, squeeze=False)
    for ax, pv_ in zip(axes[0], panels):
        sel = cases if pv_ is None else cases[cases[panel] == pv_]
        for _, r in sel.iterrows():
            sub = t[t["case_id"] == r["case_id"]]
            lab = _label(r, line_cols)
            for wall, g in sub.groupby("wall", sort=False):
                g = g[g["mean_normal_stress_pa"].notna()].sort_values("step")
                is_servo = wall == servo_wall.get(r["case_id"])
                ax.plot(g["step"], g["mean_normal_stress_pa"] / 1e6, color=colors[lab],
                        ls="-" if is_servo else "--", lw=1.4 if is_servo else 1.0,
                        label=f"{lab} ({wall})")
            tgt = sub[sub["target_stress_pa"].notna()].sort_values("step")
            if len(tgt):
                ax.step(tgt["step"], tgt["target_stress_pa"] / 1e6, where="post", color="k", ls=":", lw=0.8)
        ax.set_title(f"d = {pv_ * 1e3:.3g} mm" if pv_ is not None else "all cases")
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("wall normal stress (MPa)")
    handles, labels = axes[0][-1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, max(1, len(labels))), fontsize=7, frameon=False)
    fig.suptitle("Wall normal stress (every-step average) versus step; dotted: servo target", fontsize=10)
    fig.tight_layout(rect=(0, 0.08 + 0.03 * math.ceil(len(labels) / 4), 1, 1))
    p = fig_dir / "stress_vs_step.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    out.append(("Wall normal stress versus step (a line per proppant, a panel per diameter; solid: "
                "servo wall, dashed: the other walls)", p))

    # final stress versus diameter (last stage of each case)
    pl = summary.plateaus
    if not pl.empty:
        last = pl.groupby("case_id", sort=False)["stage"].transform("last")
        fin = pl[pl["stage"] == last]
        fig, ax = plt.subplots(figsize=(7.6, 4.0))
        for lab in lines:
            ids = [r["case_id"] for _, r in cases.iterrows() if _label(r, line_cols) == lab]
            f = fin[fin["case_id"].isin(ids)]
            for k, (wall, g) in enumerate(f.groupby("wall", sort=False)):
                g = g.sort_values("diameter_m")
                is_servo = any(servo_wall.get(c) == wall for c in g["case_id"])
                ax.errorbar(g["diameter_m"] * 1e3, g["normal_stress_pa"] / 1e6,
                            yerr=g["normal_stress_std_pa"].fillna(0) / 1e6, color=colors[lab],
                            ls="-" if is_servo else "--", marker="o" if is_servo else "s", ms=4, capsize=2,
                            label=f"{lab} ({wall})")
        tg = fin["target_stress_pa"].dropna()
        if len(tg):
            ax.axhline(tg.iloc[0] / 1e6, color="k", ls=":", lw=0.8, label="target")
        p = _finish_figure(fig, ax, fig_dir / "final_stress_vs_diameter.png", "grain diameter (mm)",
                           "plateau normal stress (MPa)", "Final-stage plateau wall stress versus diameter")
        out.append(("Final-stage plateau normal stress versus diameter (each wall; bars: std over the window)", p))

    comp = _loading(summary.compaction)
    if not comp.empty and comp["packing_fraction"].notna().any():
        fig, ax = plt.subplots(figsize=(7.6, 4.0))
        styles = ["-", "--", ":", "-."]
        dias = sorted(comp["diameter_m"].unique())
        for lab in lines:
            ids = [r["case_id"] for _, r in cases.iterrows() if _label(r, line_cols) == lab]
            c = comp[comp["case_id"].isin(ids)]
            for dia, g in c.groupby("diameter_m", sort=True):
                x = g["target_stress_pa"].where(g["target_stress_pa"].notna(), g["normal_stress_pa"])
                ax.plot(x / 1e6, g["packing_fraction"], color=colors[lab], marker="o", ms=3, lw=1.0,
                        ls=styles[dias.index(dia) % len(styles)], label=f"{lab}, d = {dia * 1e3:.3g} mm")
        p = _finish_figure(fig, ax, fig_dir / "packing_fraction.png", "closure stress of the stage (MPa)",
                           "packing fraction", "Packing fraction at each loading stage's plateau")
        out.append(("Packing fraction versus closure stress (a line per proppant and diameter)", p))
    return out


def _loading(df: pd.DataFrame) -> pd.DataFrame:
    """The rows of loading stages (a servo target), or all rows when no stage has one."""
    if df.empty or "target_stress_pa" not in df or df["target_stress_pa"].isna().all():
        return df
    stages = set(df.loc[df["target_stress_pa"].notna(), "stage"])
    return df[df["stage"].isin(stages)]


# ---------------------------------------------------------------- tables as text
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


def _text_table(df: pd.DataFrame, cols: list[tuple[str, str, float]]) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of formatted cells: cols = (column, header, scale); numbers scaled then 4 digits."""
    header = [h for _, h, _ in cols]
    rows = []
    for _, r in df.iterrows():
        cells = []
        for c, _, scale in cols:
            v = r.get(c)
            if scale != 1 and isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
                v = float(v) * scale
            cells.append(_fmt(v))
        rows.append(cells)
    return header, rows


def _md(header, rows) -> str:
    esc = lambda s: s.replace("|", "\\|")  # noqa: E731
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(esc(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _html_table(header, rows) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "\n".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>\n"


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


def write_report(study_dir: str | Path, *, paraview: bool = True, fraction: float = 0.5) -> Report:
    from demdeck.fsutil import atomic_write

    study_dir = Path(study_dir)
    data = read_study_dir(study_dir)
    collected = collect(study_dir)
    summary = summarize(study_dir, collected, fraction)
    rdir = study_dir / REPORT_DIR
    rdir.mkdir(exist_ok=True)
    tables = {}
    for name, df in (("plateaus", summary.plateaus), ("compaction", summary.compaction), ("cost", summary.cost)):
        p = rdir / f"{name}.csv"
        atomic_write(p, lambda tmp, df=df: df.to_csv(tmp, index=False))
        tables[name] = p
    figs = _figures(study_dir, collected, summary, rdir / "figures")
    pvds: list[Path] = []
    if paraview:
        for cid in collected.cases.loc[collected.cases["state"] == "done", "case_id"]:
            pvds += write_pvd(study_dir / CASES_DIR / cid)

    params = collected.param_columns
    pcols = [(k, k, 1) for k in params]
    cases = collected.cases
    counts = cases["state"].value_counts().to_dict()
    sections: list[tuple[str, str, object]] = []  # (kind, title/text, payload)
    intro = (f"Study **{data.get('name')}**" + (f": {data.get('description')}" if data.get("description") else "")
             + f". {len(cases)} cases: " + ", ".join(f"{counts.get(s, 0)} {s}" for s in
                                                       ("done", "failed", "running", "pending")) + ".")
    axes = data.get("axes") or {}
    if axes:
        intro += " Axes: " + "; ".join(f"`{k}` = {json.dumps(v)}" for k, v in axes.items()) + "."
    sections.append(("p", intro, None))
    sections.append(("p", f"Plateaus: the last {fraction:g} of each stage's rows, from the step the servo "
                          f"settled within tolerance of its target (tables.plateaus). Normal stress: the "
                          f"every-step averaged wall force over the wall area; shear: the mean of the VTK "
                          f"shear stress over the dumps in the window. Stresses in MPa; the CSV files next to "
                          f"this report hold the same numbers in Pa.", None))

    cost_cols = [("case_id", "case", 1)] + pcols + [
        ("engine", "engine", 1), ("state", "state", 1), ("wall_s", "wall s", 1), ("steps", "steps", 1),
        ("particles", "particles", 1), ("np", "ranks", 1),
        ("particle_steps_per_core_s", "particle-steps/core-s", 1), ("predicted_wall_s", "predicted s", 1)]
    sections.append(("h2", "Cases and cost", _text_table(summary.cost, cost_cols)))
    if not summary.plateaus.empty:
        pl_cols = [("case_id", "case", 1)] + pcols + [
            ("stage", "stage", 1), ("wall", "wall", 1), ("normal_stress_pa", "normal MPa", 1e-6),
            ("normal_stress_std_pa", "± std MPa", 1e-6), ("shear_stress_pa", "shear MPa", 1e-6),
            ("vtk_normal_stress_pa", "normal (VTK) MPa", 1e-6), ("target_stress_pa", "target MPa", 1e-6),
            ("relative_error", "error", 1), ("first_step", "from step", 1), ("last_step", "to step", 1)]
        sections.append(("h2", "Plateau wall stresses per case, loading stage and wall",
                         _text_table(_loading(summary.plateaus), pl_cols)))
    if not summary.compaction.empty:
        cp_cols = [("case_id", "case", 1)] + pcols + [
            ("stage", "stage", 1), ("target_stress_pa", "target MPa", 1e-6),
            ("normal_stress_pa", "servo wall MPa", 1e-6), ("wall_gap_m", "wall gap mm", 1e3),
            ("wall_strain", "wall strain", 1), ("packing_fraction", "packing fraction", 1),
            ("particle_volume_source", "particle volume from", 1)]
        sections.append(("h2", "Wall gap, wall strain and packing fraction per case and loading stage",
                         _text_table(_loading(summary.compaction), cp_cols)))
    failed = cases[cases["state"] == "failed"]
    if len(failed):
        sections.append(("h2", "Failed cases", _text_table(failed, [("case_id", "case", 1)] + pcols
                                                            + [("reason", "reason", 1)])))
    for title, p in figs:
        sections.append(("fig", title, p.relative_to(rdir)))
    if pvds:
        rel = [os.path.relpath(p, rdir) for p in pvds]
        sections.append(("h2", "ParaView", None))
        sections.append(("p", "Time series with physical time (step x dt), one collection per dump series "
                              "of each case: " + ", ".join(f"`{r}`" for r in rel), None))

    md = [f"# {data.get('name')} report\n"]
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
            md.append(f"![{text}]({payload.as_posix()})\n\n*{text}*\n")
            body.append(f'<figure><img src="{html.escape(payload.as_posix())}" alt="{html.escape(text)}">'
                        f"<figcaption>{html.escape(text)}</figcaption></figure>")
    md_path, html_path = rdir / "report.md", rdir / "report.html"
    atomic_write(md_path, lambda tmp: Path(tmp).write_text("\n".join(md)))
    page = ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(str(data.get('name')))} report</title><style>"
            "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em}"
            "table{border-collapse:collapse;font-size:13px;margin:1em 0}"
            "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#eee}"
            "img{max-width:100%}code{background:#f4f4f4}</style></head><body>\n"
            f"<h1>{html.escape(str(data.get('name')))} report</h1>\n" + "\n".join(body) + "\n</body></html>\n")
    atomic_write(html_path, lambda tmp: Path(tmp).write_text(page))
    return Report(md_path, html_path, [p for _, p in figs], tables, pvds, collected.n_done)


def _inline_html(text: str) -> str:
    """Markdown's **bold** and `code` in a paragraph, as HTML."""
    import re

    s = html.escape(text)
    s = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", s)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", s)


def _finish_figure(fig, ax, path: Path, xlabel: str, ylabel: str, title: str) -> Path:
    """Labels, grid and an outside legend on a one-panel figure, saved as PNG and closed."""
    import matplotlib.pyplot as plt

    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
