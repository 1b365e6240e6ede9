"""Time to answer (issues 13 and 25): engine seconds of the shipped proppant scene against
studies/proppant_compression_reference.toml (the settings before issue 13: random insertion at 0.35, fixed
stage durations, kp 1), on the shipped 30/70 blend and on a variant nobody tuned the shipped settings for
(VARIANT: resin-coated sand, monodisperse 0.4 mm, a case of studies/proppant_sweep.toml), with the answer's
differences per loading stage (porosity_core, conductivity, strain, held stress).

Pair k of a scene is A (the reference file) and B (the shipped file) at the k-th replicate seed (the file's
own insertion seed, then the sweep's replicate stride above it), run side by side (two processes at once):
on a machine other work loads, the two share its load and their ratio holds where their seconds do not.
A pack of ~1,250 grains answers each seed differently (its strain by several per cent), so differences are
quoted per seed and as means over the seeds.

`BENCH_CONVERGED=1` adds the converged references of the shipped scene, two at a time (several minutes a
run): C, the reference file at 0.05 T_R with the 4000 and 6000 psi stages twice as long, and D, the shipped
file converged the same way (its grown start, C's time step and fixed stage lengths), each difference with
twice its standard error (the seeds' sd over sqrt(n) of both sides) and a verdict against the issue's aim:
within it (the whole +-2 SE interval inside the aim), outside it, or not resolved by n seeds.
`BENCH_SWEEP=1` adds the two 3 x 3 sweeps (several minutes each), `BENCH_REPEATS=N` sets the seeds (default 3).
`BENCH_B_SET="KEY=VALUE ..."` runs B with these overrides too (a setting measured before it ships, e.g.
`walls.servo.approach_vel_max_m_s=2.0`); its section is `time_to_answer_b_set`, so that the shipped
settings' section stays. `BENCH_VARIANT_ONLY=1` leaves the blend out (the variant is the issue's aim).
`BENCH_VARIANT="KEY=VALUE ..."` takes another variant (on both files): once B's settings were measured on the
variant, it is no longer one nobody tuned for; its section is `time_to_answer_variant`.

`python -m bench time_to_answer`.
"""

from __future__ import annotations

import json
import os
import statistics
import tempfile
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pandas as pd

from bench.common import ROOT, demdeck, markdown_table, write_section
from demdeck.analysis.tradeoff import difference_bound, verdict
from demdeck.sweep.studyfile import replicate_seed

SHIPPED = ROOT / "studies" / "proppant_compression.toml"
REFERENCE = ROOT / "studies" / "proppant_compression_reference.toml"
#: the scene nobody tuned the shipped settings for: a sweep case (studies/proppant_sweep.toml) on both files
VARIANT = ('material.proppant="resin_coated"', "particles.diameters_m=[0.0004]", "particles.fractions=[1.0]")
#: another variant (BENCH_VARIANT, space-separated KEY=VALUE), in place of VARIANT
OTHER_VARIANT = os.environ.get("BENCH_VARIANT", "").split()
#: what the timed pairs leave out (no physics: the platen stress maps and meshes)
NO_DUMPS = ["outputs.mesh_vtk_every_steps=0", "outputs.wall_stl_every_steps=0"]
#: overrides of B only (BENCH_B_SET, space-separated KEY=VALUE): a setting measured before it ships
B_SET = os.environ.get("BENCH_B_SET", "").split()
#: the aim of issue 25 against the reference file, one seed each: engine seconds, porosity_core
AIM_SPEEDUP, AIM_POROSITY = 5.0, 0.015


#: the converged reference: a quarter of the time step, twice the 4000 and 6000 psi stages, no VTK/STL dumps
#: (they change no physics)
CONVERGED = ["timestep.rayleigh_fraction=0.05", "stages[load_4000psi].duration_s=0.0015",
             "stages[load_6000psi].duration_s=0.0015", "outputs.mesh_vtk_every_steps=0",
             "outputs.wall_stl_every_steps=0"]
#: D, the shipped file's own preparation (grown dense start) converged the same way: C's time step and C's
#: fixed stage lengths instead of settled stages, so that B - D is what B's cheaper settings cost and
#: D - C what the preparation changes
CONVERGED_SHIPPED = CONVERGED + [f'stages[{n}].until="duration"' for n in ("load_2000psi", "load_4000psi", "load_6000psi")] \
    + ["stages[load_2000psi].duration_s=0.0035"]


def _run(scene: Path, out: Path, overrides: list[str] = ()) -> tuple[float, pd.DataFrame, dict]:
    sets = [a for o in overrides for a in ("--set", o)]
    demdeck("run", str(scene), "--out", str(out), "--overwrite", "--quiet", *sets)
    result = json.loads((out / "result.json").read_text())
    return float(result["wall_s"]), pd.read_csv(out / "response.csv"), result


def _sweep(base: Path, out: Path, tmp: Path) -> float:
    study = tmp / f"sweep_{base.stem}.toml"
    text = (ROOT / "studies" / "proppant_sweep.toml").read_text()
    study.write_text(text.replace('base = "proppant_compression.toml"', f'base = "{base}"'))
    demdeck("sweep", str(study), "--out", str(out), "--no-progress")
    secs = 0.0
    for res in out.glob("cases/*/result.json"):
        secs += float(json.loads(res.read_text())["wall_s"])
    return secs


def _spread(frames: list[pd.DataFrame], col: str, scale: float = 1.0) -> tuple[pd.Series, pd.Series]:
    """Per stage, the mean and the sample standard deviation of `col` over replicate runs."""
    both = pd.concat([f.set_index("stage")[col] * scale for f in frames], axis=1)
    return both.mean(axis=1), (both.std(axis=1, ddof=1) if len(frames) > 1 else both.mean(axis=1) * 0)


#: the issue's aim for the shipped settings against the converged reference, per quantity: (column, scale
#: to the table's unit, format, relative or absolute difference, aim)
QUANTITIES = (("held_stress_pa", 1e-6, "{:.3f}", "rel", 0.01), ("porosity_core", 1.0, "{:.4f}", "abs", 0.005),
              ("strain", 1.0, "{:.4f}", "rel", 0.03))


def compare(x: tuple[pd.Series, pd.Series], y: tuple[pd.Series, pd.Series], n: int, stage: str, diff: str,
            aim: float | None = None) -> str:
    """Mean x minus mean y at `stage` (relative to y for diff "rel") with twice its standard error
    (sqrt(sd_x^2/n + sd_y^2/n)), and against `aim`: within (the whole interval), outside, or not resolved."""
    (mx, sx), (my, sy) = (x[0][stage], x[1][stage]), (y[0][stage], y[1][stage])
    d, se2 = mx - my, difference_bound(sx, sy, n)
    if diff == "rel":
        d, se2 = d / my, se2 / abs(my)
    text = f"{100 * d:+.2f} ± {100 * se2:.2f} %" if diff == "rel" else f"{d:+.4f} ± {se2:.4f}"
    return text if aim is None else f"{text} ({verdict(d, se2, aim)})"


def _pairs(tmp: Path, tag: str, seeds: list[list[str]], extra: list[str]) -> tuple[list, list]:
    """A and B at each seed, each pair side by side (two processes at once): ([A runs], [B runs])."""
    runs_a, runs_b = [], []
    with ThreadPoolExecutor(max_workers=2) as pool:
        for k, seed in enumerate(seeds):
            a = pool.submit(_run, REFERENCE, tmp / f"{tag}a{k}", NO_DUMPS + extra + seed)
            b = pool.submit(_run, SHIPPED, tmp / f"{tag}b{k}", NO_DUMPS + extra + seed + B_SET)
            runs_a.append(a.result())
            runs_b.append(b.result())
    return runs_a, runs_b


#: per loading stage, B against A: (column, label, relative or absolute, format)
AGAINST_A = (("porosity_core", "porosity_core B - A", "abs", "{:+.4f}"),
             ("conductivity_md_ft", "conductivity B / A - 1", "rel", "{:+.1%}"),
             ("strain", "strain B / A - 1", "rel", "{:+.1%}"),
             ("held_stress_pa", "held stress B / A - 1", "rel", "{:+.2%}"))


def scene_part(title: str, runs_a: list, runs_b: list) -> tuple[list[str], float, float]:
    """One scene's paragraph and table: engine seconds per pair and the answer's differences per seed;
    (lines, median ratio, largest |porosity_core B - A|)."""
    ratios = [a[0] / b[0] for a, b in zip(runs_a, runs_b)]
    rows, worst = [], 0.0
    for col, label, diff, fmt in AGAINST_A:
        for stage in runs_b[0][1]["stage"]:
            cells = []
            for a, b in zip(runs_a, runs_b):
                va = float(a[1].set_index("stage").loc[stage, col])
                vb = float(b[1].set_index("stage").loc[stage, col])
                d = vb - va if diff == "abs" else vb / va - 1
                if col == "porosity_core":
                    worst = max(worst, abs(d))
                cells.append(fmt.format(d))
            rows.append([label, stage, *cells])
    n = len(runs_a)
    lines = [
        f"**{title}**: engine seconds (result.json `wall_s`) A {', '.join(f'{a[0]:.1f}' for a in runs_a)}, B "
        f"{', '.join(f'{b[0]:.1f}' for b in runs_b)}; pair ratios A / B {', '.join(f'{r:.2f}' for r in ratios)}: "
        f"median **{statistics.median(ratios):.2f}x** fewer engine seconds. Steps: A "
        f"{', '.join(str(a[2]['steps_completed']) for a in runs_a)}, B "
        f"{', '.join(str(b[2]['steps_completed']) for b in runs_b)}; B's stages settled: "
        f"{'all' if all(b[1]['settled'].all() for b in runs_b) else 'not all'}.",
        "",
        markdown_table(["B against A", "stage", *(f"seed {k}" for k in range(n))], rows),
    ]
    return lines, statistics.median(ratios), worst


def converged_part(tmp: Path, seeds: list[list[str]], ra: list, rb: list, tb: list[float]) -> list[str]:
    """C and D (the converged references of the shipped scene), two at a time, against A and B."""
    repeats = len(seeds)
    jobs = [(REFERENCE, tmp / f"c{k}", CONVERGED + seed) for k, seed in enumerate(seeds)] \
        + [(SHIPPED, tmp / f"d{k}", CONVERGED_SHIPPED + seed) for k, seed in enumerate(seeds)]
    with ThreadPoolExecutor(max_workers=2) as pool:   # untimed comparisons: two at a time
        done = list(pool.map(lambda job: _run(*job), jobs))
    tc, rc = [x[0] for x in done[:repeats]], [x[1] for x in done[:repeats]]
    td, rd = [x[0] for x in done[repeats:]], [x[1] for x in done[repeats:]]
    rows = []
    for col, scale, fmt, diff, aim in QUANTITIES:
        a, b, c, dd = (_spread(r, col, scale) for r in (ra, rb, rc, rd))
        for stage in b[0].index:
            rows.append([col, stage, *(f"{fmt.format(m[stage])} ± {fmt.format(sd[stage])}" for m, sd in (a, b, c, dd)),
                         compare(b, c, repeats, stage, diff, aim), compare(b, dd, repeats, stage, diff, aim),
                         compare(a, c, repeats, stage, diff), compare(dd, c, repeats, stage, diff)])
    mb = statistics.median(tb)
    return [
        f"The converged references of the shipped scene, each at the same {repeats} seeds: C, the reference file "
        f"at 0.05 T_R with its 4000 and 6000 psi stages twice as long, and D, the shipped file converged the same "
        f"way (its grown start; C's time step and C's fixed stage lengths instead of settled stages); run two at "
        f"a time, C took a median {statistics.median(tc):.0f} s and D {statistics.median(td):.0f} s of engine "
        f"time, {statistics.median(tc) / mb:.0f}x and {statistics.median(td) / mb:.0f}x B. The issue's aim for B "
        f"against a converged reference: held stress within 1 %, porosity_core within 0.005, strain within 3 %.",
        "",
        markdown_table(["quantity", "stage", *(f"{x}: mean ± sd of {repeats}" for x in "ABCD"),
                        "B - C ± 2 SE (aim)", "B - D ± 2 SE (aim)", "A - C ± 2 SE", "D - C ± 2 SE"], rows),
        "",
        "Means over the seeds; each difference with twice its standard error (both sides' seed sd over "
        f"sqrt({repeats})), and the verdict against the aim: within (the whole interval inside the aim), "
        "outside, or not resolved by these seeds.",
    ]


def main() -> None:
    repeats = int(os.environ.get("BENCH_REPEATS", "3"))
    seed0 = tomllib.loads(SHIPPED.read_text())["insertion"]["seed"]
    seeds = [[f"insertion.seed={replicate_seed(seed0, k)}"] for k in range(repeats)]
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        only = bool(os.environ.get("BENCH_VARIANT_ONLY"))
        shipped = None if only else _pairs(tmp, "s", seeds, [])
        variant = _pairs(tmp, "v", seeds, OTHER_VARIANT or list(VARIANT))
        load1 = os.getloadavg()[0]
        body = [
            "## Time to answer" + (f", B with {' '.join(B_SET)}" if B_SET else "")
            + (", a variant the shipped settings were not measured on" if OTHER_VARIANT else ""),
            "",
            f"Reference (A: `{REFERENCE.relative_to(ROOT)}`, random insertion at 0.35, fixed stage durations, kp 1) "
            f"against shipped (B: `{SHIPPED.relative_to(ROOT)}`, grown dense start, a time step per phase, stages that end when the servo "
            f"has settled{''.join(f', --set {o}' for o in B_SET)}), {repeats} pairs per scene, pair k at the k-th replicate seed, A and B of a pair run side "
            "by side (two processes at once; without the platen stress maps and meshes, which change no physics). "
            f"The aim (issue 25): at least {AIM_SPEEDUP:g}x fewer engine seconds on a variant nobody tuned for, with "
            f"porosity_core within {AIM_POROSITY} (one seed each: about two standard deviations of the pack "
            f"scatter). Load average (1 min) before and after the pairs: {load0:.2f}, {load1:.2f} on "
            f"{os.cpu_count()} cores.",
            "",
        ]
        verdicts = []
        scenes = (("The shipped scene (30/70 blend of 0.3 / 0.4 mm silica sand)", shipped),
                  (f"The variant ({' '.join(OTHER_VARIANT)})" if OTHER_VARIANT else
                   "The variant (resin-coated sand, monodisperse 0.4 mm: a sweep case)", variant))
        for title, (ra, rb) in ((t, r) for t, r in scenes if r is not None):
            lines, speedup, worst = scene_part(title, ra, rb)
            body += lines + [""]
            verdicts.append(f"{title.split(' (')[0]}: {speedup:.2f}x, porosity_core within {worst:.4f} "
                            f"({'met' if speedup >= AIM_SPEEDUP and worst <= AIM_POROSITY else 'missed'})")
        body += ["Against the aim: " + "; ".join(verdicts) + "."]
        if os.environ.get("BENCH_CONVERGED") and shipped is not None:
            body += [""] + converged_part(tmp, seeds, [r[1] for r in shipped[0]], [r[1] for r in shipped[1]],
                                          [r[0] for r in shipped[1]])
        if os.environ.get("BENCH_SWEEP"):
            sweep = _sweep(REFERENCE, tmp / "sweep_a", tmp), _sweep(SHIPPED, tmp / "sweep_b", tmp)
            body += ["", f"The 3 x 3 sweep (studies/proppant_sweep.toml on each base, 2 workers, one after the other): "
                         f"engine seconds of all cases, reference {sweep[0]:.0f} s, shipped {sweep[1]:.0f} s: "
                         f"{sweep[0] / sweep[1]:.2f}x."]
    flags = " ".join(f"{k}=1" for k in ("BENCH_CONVERGED", "BENCH_SWEEP", "BENCH_VARIANT_ONLY") if os.environ.get(k))
    flags += f' BENCH_B_SET="{" ".join(B_SET)}"' if B_SET else ""
    flags += f" BENCH_VARIANT='{' '.join(OTHER_VARIANT)}'" if OTHER_VARIANT else ""
    flags += f" BENCH_REPEATS={repeats}" if repeats != 3 else ""
    write_section("time_to_answer" + ("_b_set" if B_SET else "") + ("_variant" if OTHER_VARIANT else ""),
                  "\n".join(body),
                  f"{flags} python -m bench time_to_answer".strip())


if __name__ == "__main__":
    main()
