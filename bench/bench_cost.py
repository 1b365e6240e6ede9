"""Cost model check (issue 7, item 5): `demdeck estimate` against measured wall time, 10^3 to 10^5 grains.

The model is calibrated from measured runs only (calibration.py): first the smoke and the proppant
scene are run and recorded into a scratch store; then proppant-like packs 10^3, 10^4 and 10^5 grains
across (the proppant scene widened, same height, a shortened loading stage) are predicted *before*
they run, and each measured run is added to the store only after its prediction was taken.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
from pathlib import Path

from demdeck import calibration
from demdeck.backends import prepare
from demdeck.physics import estimate
from demdeck.runner import runner_for, write_run_dir
from demdeck.scene import load_scene

from .common import ROOT, markdown_table, write_section

PROPPANT = ROOT / "studies/proppant_compression.toml"
SIZES = [(1_000, 20000), (10_000, 8000), (100_000, 1500)]  # (grains, steps of the loading stage)


def widened(grains: int, steps: int) -> list[str]:
    base = load_scene(PROPPANT).scene
    n0 = estimate(base).particles
    half = 0.002 * math.sqrt(grains / n0)
    return [f"domain.lo_m=[{-half - 1e-4}, {-half - 1e-4}, -0.0001]",
            f"domain.hi_m=[{half + 1e-4}, {half + 1e-4}, 0.0061]",
            f'walls.planes=[{{name="x_lo", axis="x", position_m={-half}}}, {{name="x_hi", axis="x", position_m={half}}}, '
            f'{{name="y_lo", axis="y", position_m={-half}}}, {{name="y_hi", axis="y", position_m={half}}}]',
            f'stages=[{{name="fill", steps=100}}, {{name="load", steps={steps}, closure_stress_psi=2000}}]',
            "outputs.mesh_vtk_every_steps=0", "outputs.wall_stl_every_steps=0"]


def run(loaded, scratch: Path, name: str):
    prepared = prepare(loaded, "liggghts")
    out = write_run_dir(prepared, scratch / name, overwrite=True)
    res = runner_for("liggghts").run(out, prepared, progress=False)
    if res.status != "completed":
        raise RuntimeError(f"{name}: {res.reason}")
    return prepared, res


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp)
        os.environ["DEMDECK_HOME"] = str(scratch / "home")  # a store of this benchmark's own runs
        for study in ("smoke", "proppant_compression"):
            run(load_scene(ROOT / f"studies/{study}.toml"), scratch, study)
        rows = []
        for grains, steps in SIZES:
            loaded = load_scene(PROPPANT, widened(grains, steps))
            model = calibration.load_model("liggghts")
            est = estimate(loaded.scene, model.per_particle_step_s, model.per_step_s)
            prepared, res = run(loaded, scratch, f"n{grains}")  # the runner records it after
            err = est.predicted_wall_s / res.wall_s - 1
            rows.append([f"{res.particles:,}", f"{res.total_steps:,}", f"{est.predicted_wall_s:.1f}",
                         f"{res.wall_s:.1f}", f"{100 * err:+.0f} %", "within 30 %",
                         "met" if abs(err) <= 0.30 else "missed", model.records])
    body = ("## Cost model\n\n`demdeck estimate` before each run (model fitted to the runs measured "
            "before it) against the measured wall time, one core:\n\n"
            + markdown_table(["grains", "steps", "predicted s", "measured s", "error", "aim", "", "runs fitted"],
                             rows))
    body += ("\n\nWhy it misses: the cost of a particle-step depends on the phase. Grains falling or "
             "pushed loose by the approaching platen have few contacts and cost about 0.1 µs per "
             "particle-step; the jammed, loaded pack costs about 0.25 µs. The model has no phase term, so "
             "it is right only for runs with the phase mix of the runs it was fitted to (here the smoke "
             "and proppant runs, which end jammed and loaded). What would close it: split each "
             "loading stage in the estimate into the approach (gap to jamming / vel_max) and the held load, "
             "record both step counts with each run, and fit a loose and a dense cost per particle-step.")
    write_section("cost", body, "python -m bench cost")
    print(body)


if __name__ == "__main__":
    sys.exit(main())
