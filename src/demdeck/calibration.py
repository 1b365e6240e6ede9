"""The cost model's one constant, calibrated from measured runs and stored, not hard-coded.

Each completed run records its wall time per particle-step; `demdeck estimate` uses the median of the
last 20 records for the engine (and the built-in default until a run has been measured). Records live
in $DEMDECK_HOME/costs.json (default ~/.local/share/demdeck).
"""

from __future__ import annotations

import json
import os
import statistics
from pathlib import Path

from .physics import DEFAULT_COST_PER_PARTICLE_STEP_S

KEEP = 20


def store_path() -> Path:
    home = os.environ.get("DEMDECK_HOME") or Path.home() / ".local" / "share" / "demdeck"
    return Path(home) / "costs.json"


def _records() -> dict[str, list[float]]:
    try:
        data = json.loads(store_path().read_text())
    except (OSError, ValueError):
        return {}
    return {k: [float(x) for x in v if isinstance(x, (int, float)) and x > 0]
            for k, v in data.items() if isinstance(v, list)} if isinstance(data, dict) else {}


def load_cost(engine: str) -> float:
    recs = _records().get(engine)
    return statistics.median(recs) if recs else DEFAULT_COST_PER_PARTICLE_STEP_S


def record_cost(engine: str, wall_s: float, particle_steps: float, np: int = 1) -> None:
    """Store the per-core cost of one measured run (wall time x ranks / particle-steps)."""
    if particle_steps <= 0 or wall_s <= 0:
        return
    from .fsutil import write_json_atomic

    recs = _records()
    recs.setdefault(engine, []).append(wall_s * np / particle_steps)
    recs[engine] = recs[engine][-KEEP:]
    path = store_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, recs)
