"""A time step per phase (issue 25 item 3), measured on edited decks before it was built (`timestep.per_phase`
since: runplan.phase_timesteps, measured in `python -m bench time_to_answer`). The decks here are rendered
with one step (`timestep.per_phase=false`, the shipped file has it on now) and edited as before.

demdeck runs a whole deck at one time step: the scene's fraction of the Rayleigh time, which
`runplan.loaded_step_limit` checks against the loaded pack's stable step at the top closure stress. That step
grows as the stress falls (omega_c T_R ~ (sigma / E)^(1/6), docs/timestep.md), so the loose phases (the growth,
its relaxation and the platen's approach) and the lower loading stages could run longer steps at the same
margin below their own limit. This bench measures what that would buy before the run plan, the manifest's
single `dt_s` and the tables' `time_s` are changed for it.

The variant of bench_time_to_answer (resin-coated sand, monodisperse 0.4 mm, no dumps) is rendered by
demdeck at seed k (the shipped file's seed, then the sweep's replicate stride) and its deck edited (`phase_deck`):

- the growth, relaxation and fill, and the first loading stage while its 500-step average of the platen force
  is below SEAT of its target (the approach), at dt (sigma_top / (SEAT sigma_1))^(1/6);
- each loading stage after that at dt (sigma_top / sigma_stage)^(1/6), the top stage at the scene's dt;
- the growth over the same simulated time: fewer adapt intervals of a larger factor, to the same size.

Each seed's shipped deck (one step) and edited deck run side by side (two LIGGGHTS processes at once), so that
their ratio holds on a loaded machine; each process's CPU seconds (user + system, os.wait4) and wall seconds are
recorded, and demdeck's own response (products.response.write_response) of both, per loading stage. The edited
run's `time_s` columns are not right (its outputs.json keeps the one dt), which no response quantity here reads.

`BENCH_REPEATS=N` seeds (default 6), `BENCH_SET="KEY=VALUE ..."` overrides on both decks (a section of its own).
`python -m bench phase_timestep`.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import statistics
import subprocess
import tempfile
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from bench.bench_time_to_answer import NO_DUMPS, SHIPPED, VARIANT
from bench.common import demdeck, markdown_table, write_section
from demdeck.sweep.studyfile import replicate_seed

#: the approach runs at the long step while the platen's force is below this fraction of the first target
SEAT = 0.1
EXTRA = os.environ.get("BENCH_SET", "").split()


def _one(pattern: str, text: str) -> re.Match:
    found = list(re.finditer(pattern, text, re.M))
    if len(found) != 1:
        raise SystemExit(f"phase_timestep: the rendered deck has {len(found)} lines matching {pattern!r}, "
                         "not 1: the deck's layout changed, so this bench's edit needs updating")
    return found[0]


def _sub(pattern: str, new: str, text: str) -> str:
    m = _one(pattern, text)
    return text[:m.start()] + new + text[m.end():]


def phase_deck(text: str) -> tuple[str, dict[str, float]]:
    """The edited deck and its time steps per phase (module docstring)."""
    dt = float(_one(r"^timestep (\S+)$", text).group(1))
    stages = [(m.group(1), float(m.group(2))) for m in re.finditer(r"^# stage (load_(\d+)psi):", text, re.M)]
    top = max(psi for _, psi in stages)
    loose = dt * (top / (SEAT * stages[0][1])) ** (1 / 6)
    steps = {"loose": loose} | {name: dt * (top / psi) ** (1 / 6) for name, psi in stages}
    factor = float(_one(r"^variable grow_d atom (\S+)\*2\.\*c_grow_rad$", text).group(1))
    every = int(_one(r"^fix grow all adapt (\d+) ", text).group(1))
    grow = _one(r"^run (\d+)\nunfix grow\nrun (\d+)$", text)
    n_grow, n_relax = int(grow.group(1)), int(grow.group(2))
    n_new = every * max(1, round(n_grow * dt / loose / every))
    text = _sub(r"^timestep \S+$", f"timestep {loose:.12g}", text)
    text = _sub(r"^variable grow_d atom \S+\*2\.\*c_grow_rad$",
                f"variable grow_d atom {factor ** (n_grow / n_new):.12g}*2.*c_grow_rad", text)
    text = _sub(r"^run \d+\nunfix grow\nrun \d+$", f"run {n_new}\nunfix grow\nrun {round(n_relax * dt / loose)}", text)
    first = stages[0][0]
    err = _one(rf"^variable {first}_err equal .*$", text)
    text = (text[:err.end()] + f'\nif "${{{first}_err}} > {1 - SEAT:g}" then "timestep {loose:.12g}" '
            f'else "timestep {steps[first]:.12g}"' + text[err.end():])
    for name, _ in stages[1:]:
        head = _one(rf"^# stage {name}:", text)
        target = re.compile(r"^fix_modify \S+ servo/target_val ", re.M).search(text, head.end())
        text = text[:target.start()] + f"timestep {steps[name]:.12g}\n" + text[target.start():]
    return text, steps


def _render(out: Path, seed: int) -> None:
    sets = [*VARIANT, *NO_DUMPS, f"insertion.seed={seed}", "timestep.per_phase=false", *EXTRA]
    demdeck("render", str(SHIPPED), "--out", str(out), *[a for s in sets for a in ("--set", s)])


def _run(run_dir: Path) -> dict:
    """Run the deck in `run_dir` with LIGGGHTS; its CPU and wall seconds, steps and response per stage."""
    from demdeck.products.response import write_response

    start = time.perf_counter()
    with open(run_dir / "screen.txt", "w") as screen:
        proc = subprocess.Popen([shutil.which("liggghts"), "-in", "in.deck"], cwd=run_dir, stdout=screen,
                                stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)   # reaped here, for its rusage: Popen must know
    if proc.returncode:
        raise SystemExit(f"phase_timestep: LIGGGHTS failed in {run_dir} (exit {proc.returncode}; screen.txt)")
    ends = re.findall(r"ends at step (\d+)", (run_dir / "screen.txt").read_text())
    return {"cpu_s": usage.ru_utime + usage.ru_stime, "wall_s": wall, "steps": int(ends[-1]),
            "response": write_response(run_dir).set_index("stage")}


def main() -> None:
    if shutil.which("liggghts") is None:
        raise SystemExit("phase_timestep needs the liggghts binary on PATH")
    repeats = int(os.environ.get("BENCH_REPEATS", "6"))
    seed0 = tomllib.loads(SHIPPED.read_text())["insertion"]["seed"]
    rows, pairs, steps = [], [], {}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d, ThreadPoolExecutor(2) as pool:
        for k in range(repeats):
            base, phase = Path(d) / f"s{k}_base", Path(d) / f"s{k}_phase"
            for out in (base, phase):
                _render(out, replicate_seed(seed0, k))
            text, steps = phase_deck((phase / "in.deck").read_text())
            (phase / "in.deck").write_text(text)
            a, b = pool.map(_run, (base, phase))
            pairs.append((a, b))
    load1 = os.getloadavg()[0]
    stages = list(pairs[0][0]["response"].index)
    for k, (a, b) in enumerate(pairs):
        dp = [b["response"].loc[s, "porosity_core"] - a["response"].loc[s, "porosity_core"] for s in stages]
        dc = [b["response"].loc[s, "conductivity_md_ft"] / a["response"].loc[s, "conductivity_md_ft"] - 1 for s in stages]
        rows.append([k, f"{a['steps']:,} / {b['steps']:,}", f"{a['cpu_s'] / b['cpu_s']:.2f}",
                     f"{a['wall_s'] / b['wall_s']:.2f}",
                     " / ".join(f"{a['response'].loc[s, 'porosity_core']:.4f}" for s in stages),
                     " / ".join(f"{x:+.4f}" for x in dp), " / ".join(f"{100 * x:+.1f}" for x in dc)])
    cpu = [a["cpu_s"] / b["cpu_s"] for a, b in pairs]
    dp0 = [b["response"].loc[stages[0], "porosity_core"] - a["response"].loc[stages[0], "porosity_core"]
           for a, b in pairs]
    sd = statistics.stdev(dp0) if len(dp0) > 1 else math.nan
    body = [
        "## Time to answer: a time step per phase (measured on edited decks, not built)"
        + (f", with {' '.join(EXTRA)}" if EXTRA else ""),
        "",
        "The variant (resin-coated sand, monodisperse 0.4 mm, no dumps) as the shipped file renders it (one step, "
        "0.18 T_R) against the same deck edited to a time step per phase (bench/phase_timestep.py: each phase at "
        "the margin below its own stress's stable step that the top stage has, the stable step growing as "
        f"sigma^(-1/6); the loose phases to {SEAT:g} of the first target at "
        + ", ".join(f"{name} {dt / steps[stages[-1]]:.2f}x" for name, dt in steps.items())
        + " the scene's step). Each pair side by side; the ratios are shipped over edited. Load average "
        f"(1 min) before and after: {load0:.2f}, {load1:.2f} on {os.cpu_count()} cores"
        + (f"; both decks with {' '.join(EXTRA)}" if EXTRA else "") + ".",
        "",
        markdown_table(["seed k", "steps shipped / edited", "CPU s ratio", "wall s ratio",
                        "porosity_core shipped (" + " / ".join(stages) + ")", "porosity_core edited - shipped",
                        "conductivity edited / shipped - 1, %"], rows),
        "",
        f"Median CPU ratio {statistics.median(cpu):.2f}x over {repeats} seeds (range {min(cpu):.2f}-{max(cpu):.2f}); "
        f"porosity_core at {stages[0]} edited - shipped: mean {statistics.mean(dp0):+.4f}, seed sd {sd:.4f} "
        f"(standard error {sd / math.sqrt(len(dp0)):.4f}).",
    ]
    extra = f'BENCH_SET="{" ".join(EXTRA)}" ' if EXTRA else ""
    write_section("phase_timestep" + ("_set" if EXTRA else ""), "\n".join(body),
                  f"{extra}BENCH_REPEATS={repeats} python -m bench phase_timestep")


if __name__ == "__main__":
    main()
