"""The cost model, calibrated from measured runs and stored, not hard-coded.

wall time = steps x (per_step + particles x per_particle_step) x (1 / ranks, ideally)

`per_step` is what a step costs whatever the particle count (mesh walls, the servo, fixes, output);
`per_particle_step` is the pair and integration work. Every completed run records (wall time x ranks,
steps, particles) per engine; `fit()` solves the two coefficients by non-negative least squares over the
last 50 records (relative errors, so small and large runs weigh alike). With records of one size only,
`per_step` cannot be told apart and the whole cost goes to `per_particle_step`. Before any run the
measured LIGGGHTS default of ENGINES.md is used. Records live in $DEMDECK_HOME/costs.json (default
~/.local/share/demdeck).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .fsutil import write_json_atomic
from .physics import DEFAULT_COST_PER_PARTICLE_STEP_S

KEEP = 50


@dataclass(frozen=True)
class CostModel:
    per_step_s: float
    per_particle_step_s: float
    records: int

    def predict(self, particles: int, steps: int, ranks: int = 1) -> float:
        return steps * (self.per_step_s + particles * self.per_particle_step_s) / max(ranks, 1)


DEFAULT = CostModel(0.0, DEFAULT_COST_PER_PARTICLE_STEP_S, 0)


def store_path() -> Path:
    home = os.environ.get("DEMDECK_HOME") or Path.home() / ".local" / "share" / "demdeck"
    return Path(home) / "costs.json"


def _records() -> dict[str, list[dict]]:
    try:
        data = json.loads(store_path().read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict):
        return {}
    good = {}
    for engine, recs in data.items():
        if isinstance(recs, list):
            good[engine] = [r for r in recs if isinstance(r, dict) and
                            all(isinstance(r.get(k), (int, float)) and r[k] > 0 for k in ("core_s", "steps", "particles"))]
    return good


def fit(records: list[dict]) -> CostModel:
    if not records:
        return DEFAULT
    wall = np.array([r["core_s"] for r in records], float)
    steps = np.array([r["steps"] for r in records], float)
    parts = np.array([r["particles"] for r in records], float)
    ps = steps * parts
    if len(set(parts)) < 2:
        return CostModel(0.0, float(np.median(wall / ps)), len(records))
    # minimise sum ((a steps + b particle_steps - wall) / wall)^2 with a, b >= 0
    a_mat = np.column_stack([steps / wall, ps / wall])
    (a, b), *_ = np.linalg.lstsq(a_mat, np.ones_like(wall), rcond=None)
    if a < 0 or b <= 0:
        return CostModel(0.0, float(np.median(wall / ps)), len(records))
    return CostModel(float(a), float(b), len(records))


def load_model(engine: str) -> CostModel:
    return fit(_records().get(engine, []))


def record_cost(engine: str, wall_s: float, steps: int, particles: int, np_ranks: int = 1) -> None:
    """Store one measured run (its core-seconds = wall time x ranks)."""
    if wall_s <= 0 or steps <= 0 or particles <= 0:
        return
    recs = _records()
    recs.setdefault(engine, []).append({"core_s": wall_s * np_ranks, "steps": steps, "particles": particles})
    recs[engine] = recs[engine][-KEEP:]
    path = store_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, recs)
