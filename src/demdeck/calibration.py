"""The cost model, calibrated from measured runs and stored, not hard-coded.

wall time x ranks = startup + sum over the phases of steps x (per_step + particles x per_particle_step[phase])
startup = startup_s + particles x startup_per_particle_s

Two phases, because a particle-step does not cost the same all run long (measured on the proppant
scene: about 0.1 s per 1000 steps of 1400 grains while the platen compacts the loose grains, up to ten
times that once the pack has jammed and holds the load): *loose* (before the servo platen's load
builds) and *loaded*. `per_step` is what a step costs whatever the particle count (mesh walls, the
servo, fixes, output); `startup` is reading, insertion and set-up outside the engine's loops.

Every completed run records, per engine, the seconds and steps of each phase, read from the run's
thermo `cpu` column (the engines' elapsed loop time, at each output interval) and the servo wall's
averaged force (an interval is loaded once that stress passes :data:`LOADED_FRACTION` of the scene's
lowest closure stress), and the startup (wall time less the loop times). `fit()` solves the
coefficients by non-negative least squares on relative errors (small and large runs weigh alike) over
the last :data:`KEEP` records. Coefficients the records cannot tell apart fall back: with one particle
count only, `per_step` is 0 (all of it per particle-step); a phase never measured costs what the other
does. Before any run the measured LIGGGHTS default of ENGINES.md is used. Records live in
$DEMDECK_HOME/costs.json (default ~/.local/share/demdeck).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import statistics
from dataclasses import dataclass
from pathlib import Path

from .fsutil import write_json_atomic
from .physics import DEFAULT_COST_PER_PARTICLE_STEP_S

KEEP = 50
#: the servo wall's averaged stress above this fraction of the scene's lowest closure stress is "loaded"
LOADED_FRACTION = 0.05
PHASES = ("loose", "loaded")
_FIELDS = ("core_s", "particles", "loose_steps", "loose_s", "loaded_steps", "loaded_s")


@dataclass(frozen=True)
class CostModel:
    per_step_s: float
    per_particle_step_loose_s: float
    per_particle_step_loaded_s: float
    startup_s: float = 0.0
    startup_per_particle_s: float = 0.0
    records: int = 0

    def startup(self, particles: int) -> float:
        return self.startup_s + particles * self.startup_per_particle_s

    def predict(self, particles: int, loose_steps: int, loaded_steps: int, ranks: int = 1) -> float:
        loop = (loose_steps * (self.per_step_s + particles * self.per_particle_step_loose_s)
                + loaded_steps * (self.per_step_s + particles * self.per_particle_step_loaded_s))
        return (self.startup(particles) + loop) / max(ranks, 1)


DEFAULT = CostModel(0.0, DEFAULT_COST_PER_PARTICLE_STEP_S, DEFAULT_COST_PER_PARTICLE_STEP_S)


def store_path() -> Path:
    home = os.environ.get("DEMDECK_HOME") or Path.home() / ".local" / "share" / "demdeck"
    return Path(home) / "costs.json"


def _good(r) -> bool:
    return (isinstance(r, dict) and all(isinstance(r.get(k), (int, float)) and r[k] >= 0 for k in _FIELDS)
            and r["core_s"] > 0 and r["particles"] > 0 and r["loose_steps"] + r["loaded_steps"] > 0)


def _records() -> dict[str, list[dict]]:
    """The stored records, per engine; anything malformed (or from an older format) is left out."""
    try:
        data = json.loads(store_path().read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict):
        return {}
    return {engine: [r for r in recs if _good(r)] for engine, recs in data.items() if isinstance(recs, list)}


def _lstsq(cols: list[list[float]], y: list[float]) -> list[float] | None:
    """Least squares of `y` on a few columns, by modified Gram-Schmidt on unit-scaled columns (plain
    Python: `demdeck render` fits the model and should not import numpy); None if they are dependent."""
    scale = [math.sqrt(sum(v * v for v in c)) for c in cols]
    if min(scale) == 0.0:
        return None
    q = [[v / sc for v in c] for c, sc in zip(cols, scale)]
    k = len(q)
    r = [[0.0] * k for _ in range(k)]
    for j in range(k):
        for i in range(j):
            r[i][j] = sum(a * b for a, b in zip(q[i], q[j]))
            q[j] = [b - r[i][j] * a for a, b in zip(q[i], q[j])]
        r[j][j] = math.sqrt(sum(v * v for v in q[j]))
        if r[j][j] < 1e-12:
            return None
        q[j] = [v / r[j][j] for v in q[j]]
    qty = [sum(a * b for a, b in zip(qj, y)) for qj in q]
    x = [0.0] * k
    for i in reversed(range(k)):
        x[i] = (qty[i] - sum(r[i][m] * x[m] for m in range(i + 1, k))) / r[i][i]
    return [xi / sc for xi, sc in zip(x, scale)]


def _nnls(cols: list[list[float]], y: list[float]) -> list[float]:
    """Non-negative least squares of a few unknowns: the best of the unconstrained solutions on every
    subset of the columns that comes out non-negative (exact for a handful of columns)."""
    best, best_res = [0.0] * len(cols), sum(v * v for v in y)
    for keep in itertools.product((False, True), repeat=len(cols)):
        idx = [i for i, k in enumerate(keep) if k]
        sol = _lstsq([cols[i] for i in idx], y) if idx else None
        if sol is None or min(sol) < 0:
            continue
        res = sum((sum(x * cols[i][row] for x, i in zip(sol, idx)) - v) ** 2 for row, v in enumerate(y))
        if res < best_res - 1e-15 * best_res:
            best, best_res = [0.0] * len(cols), res
            for x, i in zip(sol, idx):
                best[i] = x
    return best


def fit(records: list[dict]) -> CostModel:
    if not records:
        return DEFAULT
    sizes = {r["particles"] for r in records}
    cols: list[list[float]] = [[], [], []]       # per step, per loose and per loaded particle-step
    for r in records:
        for k, phase in enumerate(PHASES):
            steps, secs = r[f"{phase}_steps"], r[f"{phase}_s"]
            if steps > 0 and secs > 0:           # relative errors: each row divided by its seconds
                cols[0].append(steps / secs if len(sizes) > 1 else 0.0)   # per_step needs two particle counts
                cols[1].append(steps * r["particles"] / secs if k == 0 else 0.0)
                cols[2].append(steps * r["particles"] / secs if k == 1 else 0.0)
    if not cols[0]:
        return DEFAULT
    a, b_loose, b_loaded = _nnls(cols, [1.0] * len(cols[0]))
    if b_loose <= 0 and b_loaded <= 0:
        return DEFAULT
    b_loose, b_loaded = b_loose or b_loaded, b_loaded or b_loose
    start = [max(0.0, r["core_s"] - r["loose_s"] - r["loaded_s"]) for r in records]
    if len(sizes) > 1:
        w = [1.0 / max(s, 0.05) for s in start]  # relative, but a start-up of ~0 s weighs as 50 ms
        c0, c1 = _nnls([w, [r["particles"] * wi for r, wi in zip(records, w)]], [s * wi for s, wi in zip(start, w)])
    else:
        c0, c1 = statistics.median(start), 0.0
    return CostModel(a, b_loose, b_loaded, c0, c1, len(records))


def load_model(engine: str) -> CostModel:
    return fit(_records().get(engine, []))


def measure_phases(thermo, forces: dict[int, float], threshold: float | None) -> dict[str, float]:
    """Loop seconds and steps of each phase of a run, from its thermo rows (``run``, ``step``, ``cpu``:
    elapsed loop seconds, restarting at each run) and the servo wall's averaged normal stress at each
    output step (``forces``: step -> Pa). ``threshold`` None: no servo load, all loose."""
    out = {f"{p}_{q}": 0.0 for p in PHASES for q in ("steps", "s")}
    loaded = False
    for _, block in thermo.groupby("run", sort=True):
        steps, cpu = block["step"].to_numpy(), block["cpu"].to_numpy(float)
        for i in range(1, len(steps)):
            if threshold is not None and not loaded:
                loaded = forces.get(int(steps[i]), 0.0) >= threshold
            phase = "loaded" if loaded else "loose"
            out[f"{phase}_steps"] += int(steps[i] - steps[i - 1])
            out[f"{phase}_s"] += max(0.0, float(cpu[i] - cpu[i - 1]))
    return out


def record_run(engine: str, wall_s: float, particles: int, phases: dict[str, float], np_ranks: int = 1) -> None:
    """Store one measured run: its core-seconds (wall time x ranks) and its phases (measure_phases)."""
    rec = {"core_s": wall_s * np_ranks, "particles": particles,
           **{k: (v * np_ranks if k.endswith("_s") else v) for k, v in phases.items()}}
    if not _good(rec):
        return
    recs = _records()
    recs.setdefault(engine, []).append(rec)
    recs[engine] = recs[engine][-KEEP:]
    path = store_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, recs)
