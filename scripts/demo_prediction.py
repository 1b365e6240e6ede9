#!/usr/bin/env python
"""The first line of `make demo`: its predicted engine time, before anything runs.

The main run (studies/proppant_compression.toml, one core) plus the sweep's cases
(studies/proppant_sweep.toml, on the machine's cores), from `demdeck estimate`'s cost model
(cost.estimate, fitted to this machine's measured runs; its built-in default without any).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from demdeck import cost  # noqa: E402
from demdeck.scene.load import load_scene  # noqa: E402
from demdeck.sweep.studyfile import load_study  # noqa: E402


def main() -> int:
    cores = max(1, min(os.cpu_count() or 1, int(os.environ.get("JOBS", "0") or 0) or (os.cpu_count() or 1)))
    main_s = cost.estimate(load_scene(ROOT / "studies/proppant_compression.toml").scene,
                           cost.load_model("liggghts")).predicted_wall_s
    study = load_study(ROOT / "studies/proppant_sweep.toml")
    sweep_s = sum(c.predicted_wall_s for c in study.cases)
    total = main_s + sweep_s / cores
    print(f"make demo: predicted {total / 60:.1f} min of engine time on {cores} core(s) "
          f"(main run {main_s:.0f} s, {len(study.cases)}-case sweep {sweep_s:.0f} core-s; install and "
          f"reports extra; the cost model's default until this machine has measured runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
