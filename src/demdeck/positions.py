"""Particle start positions: seeded random insertion, and positions taken from a finished run.

- `random_positions(scene)`: grains at random, non-overlapping positions in the insertion box, the rule
  of LIGGGHTS' `insert/pack ... overlapcheck yes all_in yes`: the number of grains from the volume
  fraction (or count), sizes split by the mass fractions (largest first), each grain wholly inside the
  box, and, as insert/pack, a budget of `max_attempts` x (grains asked for) random tries per size class
  (random sequential addition with a cell list: fast for 10^5 grains, where LAMMPS' own
  `create_atoms random ... overlap` is quadratic in the count). Same seed, same grains.
- `run_particles(run_dir)` / `write_positions(run_dir, csv)`: the particles of a finished run's last (or a
  given) particle dump, as the positions CSV that `insertion.positions_file` reads (diameter_m, x_m, y_m,
  z_m, vx_m_s, vy_m_s, vz_m_s), so both engines can start from the same state. LIGGGHTS runs dump
  `post/particles_*.vtk` (custom/vtk, read by `demdeck.parsers.vtk`), LAMMPS runs `post/particles_*.txt`
  (text `dump custom`); both need `outputs.particles_vtk_every_steps > 0`.
"""

from __future__ import annotations

import io
import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import DemError, ParseError
from .scene import POSITION_COLUMNS, Scene

VELOCITY_COLUMNS = ("vx_m_s", "vy_m_s", "vz_m_s")
MAX_ATTEMPTS = 200


# ---------------------------------------------------------------- seeded random insertion
def size_counts(scene: Scene) -> list[tuple[float, int]]:
    """(diameter, number) per size class, largest first: the total from the volume fraction or count,
    split in proportion to mass fraction / d^3 (largest remainder)."""
    from . import physics

    total = physics.particle_count(scene)
    p = scene.particles
    fr = dict(zip(p.diameters_m, p.mass_fractions))
    sizes = sorted(fr, reverse=True)
    w = [fr[d] / d ** 3 for d in sizes]
    raw = [total * x / sum(w) for x in w]
    n = [int(math.floor(r)) for r in raw]
    for k in sorted(range(len(raw)), key=lambda k: raw[k] - n[k], reverse=True)[:total - sum(n)]:
        n[k] += 1
    return list(zip(sizes, n))


def random_positions(scene: Scene, max_attempts: int = MAX_ATTEMPTS) -> tuple[np.ndarray, int]:
    """((n, 4) array of diameter, x, y, z; number requested). Deterministic for the scene's seed.

    Candidates are drawn in batches; each is first tested (vectorised) against the grains placed before
    its batch through a cell grid, and the survivors, in order, against the grains placed earlier in the
    same batch, so the result is exactly that of testing one candidate after another.
    """
    from . import physics

    lo, hi = (np.array(v, dtype=float) for v in physics.insertion_box(scene))
    classes = size_counts(scene)
    cell = classes[0][0]          # the largest diameter: any overlapping pair is in neighbouring cells
    dims = np.maximum(np.ceil((hi - lo) / cell).astype(int), 1) + 2   # one padding cell on each side
    slots = 4
    # per cell: up to `slots` grains as (x, y, z, r); NaN marks an empty slot (NaN compares False)
    occ = np.full((*dims, slots, 4), np.nan)
    fill = np.zeros(tuple(dims), dtype=np.int64)
    requested = sum(n for _, n in classes)
    offsets = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])
    rng = np.random.default_rng(scene.insertion.seed)
    out: list[tuple[float, float, float, float]] = []
    for d, n in classes:
        r = d / 2
        a, span = lo + r, (hi - r) - (lo + r)
        if span.min() < 0:
            raise DemError(f"insertion box {tuple(lo)} to {tuple(hi)} m is narrower than a grain of {d:g} m")
        placed, budget = 0, max_attempts * n
        while placed < n and budget > 0:
            cand = a + rng.random((min(budget, 2048), 3)) * span
            cells = np.floor((cand - lo) / cell).astype(np.int64) + 1
            nb = cells[:, None, :] + offsets[None, :, :]
            other = occ[nb[..., 0], nb[..., 1], nb[..., 2]]                   # (B, 27, slots, 4)
            d2 = ((other[..., :3] - cand[:, None, None, :]) ** 2).sum(axis=-1)
            hit = (d2 < (other[..., 3] + r) ** 2).any(axis=(1, 2))
            survivors = np.flatnonzero(~hit)
            batch = np.empty((len(survivors), 4))   # grains placed from this batch: (x, y, z, r)
            nbatch = 0
            used = len(cand)
            for s_ in survivors:
                x = cand[s_]
                if nbatch:
                    new = batch[:nbatch]
                    if (((new[:, :3] - x) ** 2).sum(axis=1) < (new[:, 3] + r) ** 2).any():
                        continue
                c = tuple(cells[s_])
                if fill[c] == slots:
                    occ = np.concatenate([occ, np.full((*dims, slots, 4), np.nan)], axis=3)
                    slots *= 2
                occ[c + (fill[c],)] = (*x, r)
                fill[c] += 1
                batch[nbatch] = (*x, r)
                nbatch += 1
                out.append((d, *x))
                placed += 1
                if placed == n:
                    used = s_ + 1
                    break
            budget -= used
    return np.array(out, dtype=float).reshape(-1, 4), requested


# ---------------------------------------------------------------- positions from a finished run
def _manifest(run_dir: Path) -> dict:
    try:
        return json.loads((run_dir / "outputs.json").read_text())
    except FileNotFoundError:
        return {}
    except ValueError as exc:
        raise ParseError(run_dir / "outputs.json", f"is not JSON ({exc})") from None


def read_lammps_dump(path: str | os.PathLike) -> pd.DataFrame:
    """One snapshot of a LAMMPS text `dump custom` file as a table (`step` plus the ITEM: ATOMS columns)."""
    path = Path(path)
    lines = path.read_text(errors="replace").splitlines()
    try:
        i_step = lines.index("ITEM: TIMESTEP")
        step = int(lines[i_step + 1])
        i_n = lines.index("ITEM: NUMBER OF ATOMS")
        n = int(lines[i_n + 1])
        i_atoms = next(k for k, ln in enumerate(lines) if ln.startswith("ITEM: ATOMS"))
    except (ValueError, IndexError, StopIteration):
        raise ParseError(path, "is not a LAMMPS text dump (ITEM: TIMESTEP / NUMBER OF ATOMS / ATOMS missing)") \
            from None
    cols = lines[i_atoms].split()[2:]
    body = lines[i_atoms + 1:i_atoms + 1 + n]
    if len(body) != n:
        raise ParseError(path, f"declares {n} atoms but holds {len(body)} rows (truncated)", i_atoms + 1 + len(body))
    try:
        data = np.loadtxt(io.StringIO("\n".join(body)), ndmin=2) if n else np.zeros((0, len(cols)))
    except ValueError as exc:
        raise ParseError(path, f"atom rows are not numbers ({exc})", i_atoms + 2) from None
    if data.shape[1] != len(cols):
        raise ParseError(path, f"rows have {data.shape[1]} values for {len(cols)} columns", i_atoms + 2)
    df = pd.DataFrame(data, columns=cols)
    for c in ("id", "type"):
        if c in df:
            df[c] = df[c].astype(np.int64)
    df.insert(0, "step", step)
    return df


def _dump_files(run_dir: Path) -> list[tuple[int, Path, str]]:
    from .parsers import series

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
        from .parsers.vtk import read_particles_vtk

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
    from .fsutil import write_bytes_atomic

    table = run_particles(run_dir, step)
    if not velocities:
        table = table[list(POSITION_COLUMNS)]
    csv_path = Path(csv_path)
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    text = table.to_csv(index=False, float_format="%.17g")
    write_bytes_atomic(csv_path, text.encode())
    return csv_path
