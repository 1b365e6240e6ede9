"""Positions taken from a finished run, as the CSV `insertion.positions_file` reads.

- `run_particles(run_dir)` / `write_positions(run_dir, csv)`: the particles of a finished run's last (or a
  given) particle dump, as the positions CSV that `insertion.positions_file` reads (diameter_m, x_m, y_m,
  z_m, vx_m_s, vy_m_s, vz_m_s), so both engines can start from the same state. LIGGGHTS runs dump
  `post/particles_*.vtk` (custom/vtk, read by `demdeck.parsers.vtk`), LAMMPS runs `post/particles_*.txt`
  (text `dump custom`); both need `outputs.particles_vtk_every_steps > 0`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd

from demdeck.errors import DemError, ParseError
from demdeck.parsers.dump import read_lammps_dump
from demdeck.scene.model import POSITION_COLUMNS

VELOCITY_COLUMNS = ("vx_m_s", "vy_m_s", "vz_m_s")


# ---------------------------------------------------------------- positions from a finished run
def _manifest(run_dir: Path) -> dict:
    try:
        return json.loads((run_dir / "outputs.json").read_text())
    except FileNotFoundError:
        return {}
    except ValueError as exc:
        raise ParseError(run_dir / "outputs.json", f"is not JSON ({exc})") from None


def _dump_files(run_dir: Path) -> list[tuple[int, Path, str]]:
    from demdeck.parsers import series

    man = _manifest(run_dir)
    found = []
    pd_ = man.get("particle_dumps") or {}
    if pd_.get("pattern"):
        found += [(s, p, "lammps") for s, p in series(pd_["pattern"], run_dir)]
    if not found:
        found += [(s, p, "lammps") for s, p in series("post/particles_*.txt", run_dir)]
        found += [(s, p, "vtk") for s, p in series("post/particles_*.vtk", run_dir)]
    return sorted(found)


def run_particles(run_dir: str | os.PathLike, step: int | None = None) -> pd.DataFrame:
    """The particles of a run's particle dump at `step` (default: the last one) as the positions table:
    diameter_m, x_m, y_m, z_m, vx_m_s, vy_m_s, vz_m_s (sorted by particle id where the dump has ids)."""
    run_dir = Path(run_dir)
    dumps = _dump_files(run_dir)
    if not dumps:
        raise DemError(f"{run_dir} holds no particle dump (post/particles_*.vtk or .txt): run the scene "
                       f"with outputs.particles_vtk_every_steps > 0")
    if step is None:
        s, path, kind = dumps[-1]
    else:
        match = [d for d in dumps if d[0] == step]
        if not match:
            raise DemError(f"{run_dir} has no particle dump at step {step} "
                           f"(there are: {', '.join(str(d[0]) for d in dumps)})")
        s, path, kind = match[0]
    if kind == "vtk":
        from demdeck.parsers.vtk import read_particles_vtk

        df = read_particles_vtk(path)
    else:
        df = read_lammps_dump(path)
    if "radius" not in df.columns:
        raise ParseError(path, "has no radius column: the positions need each grain's size")
    if "id" in df.columns:
        df = df.sort_values("id", kind="stable")
    out = pd.DataFrame({"diameter_m": 2.0 * df["radius"].to_numpy(float), "x_m": df["x"].to_numpy(float),
                        "y_m": df["y"].to_numpy(float), "z_m": df["z"].to_numpy(float)})
    if all(c in df.columns for c in ("vx", "vy", "vz")):
        for c, v in zip(VELOCITY_COLUMNS, ("vx", "vy", "vz")):
            out[c] = df[v].to_numpy(float)
    out.attrs["step"] = s
    out.attrs["source"] = str(path)
    return out.reset_index(drop=True)


def write_positions(run_dir: str | os.PathLike, csv_path: str | os.PathLike, *, step: int | None = None,
                    velocities: bool = True) -> Path:
    """Write the particles of a finished run as a positions CSV (see `run_particles`); returns the path.

    Use it as `insertion.positions_file` of a scene to start either engine from that state. With
    `velocities=False` the grains start at rest.
    """
    from demdeck.fsutil import write_bytes_atomic

    table = run_particles(run_dir, step)
    if not velocities:
        table = table[list(POSITION_COLUMNS)]
    csv_path = Path(csv_path)
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    text = table.to_csv(index=False, float_format="%.17g")
    write_bytes_atomic(csv_path, text.encode())
    return csv_path
