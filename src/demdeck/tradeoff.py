"""`demdeck tradeoff STUDY --knob rayleigh_fraction|softening`: speed versus accuracy, measured.

Runs one scene at several settings of a cost knob (the time step as a fraction of T_R, or the Young's
modulus softening factor) and reports, per setting: wall time, steps, and the relative error of what
users report at the end of the run - the servo platen's averaged normal stress, the wall strain (platen
travel over the starting gap) and the packing fraction between the platens - against the most accurate
setting (the smallest fraction, or softening 1). Writes a table (CSV + Markdown) and a figure (error
versus wall time) and names the cheapest setting within the tolerance.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pandas is imported where it is used: `demdeck --help` stays fast
    import pandas as pd

KNOBS = {"rayleigh_fraction": ("timestep.rayleigh_fraction", [0.05, 0.1, 0.2, 0.4, 0.8, 1.0]),
         "softening": ("material.softening", [1.0, 10.0, 100.0, 1000.0])}
QUANTITIES = ("stress_pa", "strain", "packing_fraction")


def _measure(run_dir: Path, prepared) -> dict:
    from .tables import stress_table

    scene = prepared.scene
    servo = scene.walls.servo
    if servo is None:
        raise ValueError("tradeoff needs a scene with a servo platen (walls.servo)")
    table = stress_table(run_dir)
    last = table[table["step"] == table["step"].max()].set_index("wall")
    upper = last.loc[servo.mesh]
    mesh = next(m for m in prepared.meshes if m.name == servo.mesh)
    others = [m for m in prepared.meshes if m.name != servo.mesh and m.axis == mesh.axis]
    i = "xyz".index(mesh.axis)
    z0 = mesh.centre[i]
    base = others[0].centre[i] if others else scene.domain.lo_m[i]
    z = float(upper["wall_position_m"])
    height = abs(z - base)
    from . import physics

    solid = physics.particle_count(scene) * physics.mean_particle_volume(scene)
    return {"stress_pa": float(upper["mean_normal_stress_pa"]), "strain": (z0 - z) / abs(z0 - base),
            "packing_fraction": solid / (mesh.area_m2 * height)}


def run_setting(scene_path: Path, knob: str, value: float, engine: str, overrides: list[str], out: Path) -> dict:
    from .backends import prepare
    from .runner import runner_for, write_run_dir
    from .scene import load_scene

    key = KNOBS[knob][0]
    prepared = prepare(load_scene(scene_path, [*overrides, f"{key}={value!r}"]), engine)
    run_dir = write_run_dir(prepared, out / f"{knob}_{value:g}", overwrite=True)
    res = runner_for(engine).run(run_dir, prepared, progress=False)
    row = {"knob": knob, "value": value, "status": res.status, "wall_s": res.wall_s,
           "steps": res.total_steps, "dt_s": prepared.deck.manifest["dt_s"],
           "particles": res.particles}
    if res.status == "completed":
        row |= _measure(run_dir, prepared)
    return row


def run(scene_path: Path, knob: str, values: list[float] | None, engine: str, out: Path,
        overrides: list[str] = (), jobs: int = 1, tol: float = 0.01) -> tuple[pd.DataFrame, dict | None]:
    values = sorted(values or KNOBS[knob][1])
    out = Path(out)
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        rows = list(pool.map(lambda v: run_setting(Path(scene_path), knob, v, engine, list(overrides), out),
                             values))
    import pandas as pd

    df = pd.DataFrame(rows).sort_values("value").reset_index(drop=True)
    ok = df[df["status"] == "completed"]
    if ok.empty:
        return df, None
    ref = ok.iloc[0]                                   # the most accurate: smallest fraction / softening
    for q in QUANTITIES:
        df[f"err_{q}"] = (df[q] - ref[q]).abs() / abs(ref[q]) if q in df else math.nan
    df["max_err"] = df[[f"err_{q}" for q in QUANTITIES]].max(axis=1)
    within = df[(df["status"] == "completed") & (df["max_err"] <= tol)]
    best = within.sort_values("wall_s").iloc[0].to_dict() if not within.empty else None
    return df, best


def figure(df: pd.DataFrame, knob: str, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ok = df[df["status"] == "completed"].iloc[1:]      # the reference has no error
    for q in QUANTITIES:
        ax.loglog(ok["wall_s"], ok[f"err_{q}"].clip(lower=1e-6), "o-", label=q)
        for _, r in ok.iterrows():
            ax.annotate(f"{r['value']:g}", (r["wall_s"], max(r[f"err_{q}"], 1e-6)), fontsize=7)
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("relative error vs the most accurate setting")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def markdown(df: pd.DataFrame) -> str:
    cols = ["value", "status", "wall_s", "steps", "stress_pa", "strain", "packing_fraction",
            "err_stress_pa", "err_strain", "err_packing_fraction"]
    cols = [c for c in cols if c in df]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            cells.append(f"{v:.4g}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def cmd_tradeoff(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    df, best = run(args.study, args.knob, args.values, args.engine, out, args.overrides, args.jobs, args.tol)
    df.to_csv(out / f"tradeoff_{args.knob}.csv", index=False)
    fig = figure(df, args.knob, out / f"tradeoff_{args.knob}.png", f"{Path(args.study).stem}: {args.knob}")
    print(markdown(df))
    print(f"\nfigure: {fig}")
    if best is None:
        print(f"no setting is within {args.tol:g} of the most accurate one")
        return 1
    print(f"cheapest within {args.tol:g}: {args.knob} = {best['value']:g} ({best['wall_s']:.3g} s, "
          f"{int(best['steps'])} steps, max error {best['max_err']:.3g})")
    return 0


def add_command(sub) -> None:
    p = sub.add_parser("tradeoff", help="run a scene at several settings of a cost knob: wall time vs the "
                                        "error of stress, strain and packing fraction")
    p.add_argument("study", type=Path, help="scene file (TOML)")
    p.add_argument("--knob", choices=tuple(KNOBS), required=True)
    p.add_argument("--values", type=float, nargs="+", default=None)
    p.add_argument("--tol", type=float, default=0.01, help="relative error allowed (default 0.01)")
    p.add_argument("--engine", default="liggghts")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--jobs", type=int, default=1, help="settings run at once (wall times compete if > 1)")
    p.add_argument("--out", type=Path, default=Path("runs/tradeoff"))
    p.set_defaults(func=cmd_tradeoff)
