"""Sweep benchmark (issue 4): parallel efficiency of the local pool on 2 cores, and the cost of a fully
cached re-run.

1. Single runs: the study swept with one worker (`demdeck sweep --jobs 1`), so every case runs alone;
   each case's time is its whole run as the worker saw it (case.json `elapsed_s`: lay out the run
   directory, run the engine, write the tables), and the engine's own wall time is kept beside it.
2. The sweep: the same study into a fresh directory with `demdeck sweep --jobs 2`, timed from the
   command's start to its exit (Python start, expansion, workers, all cases, tables).
   Efficiency = sum of single-run times / (2 x sweep wall time); the best a 2-worker schedule of these
   cases can reach is sum / (2 x max(sum / 2, longest case)).
3. Cached re-run: `demdeck sweep` again on the finished directory (9 done cases: runs nothing), five
   times; the median wall time of the whole command.

Steps 1 and 2 alternate `--repeats` times (default 2: the proppant sweep takes ~10 minutes a pair); medians over the pairs are quoted. The load average before each phase is recorded: other work on
the machine shows up as lost efficiency. Cost records go to a scratch DEMDECK_HOME, so the case order
(costliest first) follows the built-in cost model, not whatever this machine measured before.

`python -m bench sweep` (defaults), or `python -m bench.bench_sweep [--study FILE] [--repeats N]`
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from bench.common import ROOT, markdown_table, write_section  # noqa: E402
else:
    from .common import ROOT, markdown_table, write_section

STUDY = ROOT / "studies" / "proppant_sweep.toml"
AIM_EFFICIENCY = 0.95
AIM_CACHED_S = 2.0


def sweep(study: Path, out: Path, jobs: int | None, env: dict) -> float:
    cmd = [sys.executable, "-m", "demdeck.cli", "sweep", str(study), "--out", str(out), "--no-progress"]
    if jobs:
        cmd += ["--jobs", str(jobs)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, stdin=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}")
    return wall


def outcomes(out: Path) -> dict[str, dict]:
    return {p.parent.name: json.loads(p.read_text()) for p in (out / "cases").glob("*/case.json")}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", type=Path, default=STUDY)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv if argv is not None else [])
    study = args.study.resolve()
    rows, pairs, loads = {}, [], []
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        tmp = Path(tmp)
        env = dict(os.environ, DEMDECK_HOME=str(tmp / "home"))
        last_par = None
        for k in range(args.repeats):
            loads.append(os.getloadavg()[0])
            serial_dir = tmp / f"serial{k}"
            serial_wall = sweep(study, serial_dir, 1, env)
            single = outcomes(serial_dir)
            loads.append(os.getloadavg()[0])
            par_dir = tmp / f"parallel{k}"
            par_wall = sweep(study, par_dir, 2, env)
            par = outcomes(par_dir)
            assert set(par) == set(single) and all(v["state"] == "done" for v in {**single, **par}.values())
            total = sum(v["elapsed_s"] for v in single.values())
            longest = max(v["elapsed_s"] for v in single.values())
            pairs.append({"sum_single": total, "engine_sum": sum(v["wall_s"] for v in single.values()),
                          "serial_wall": serial_wall, "par_wall": par_wall,
                          "efficiency": total / (2 * par_wall),
                          "best": total / (2 * max(total / 2, longest)),
                          "engine_in_parallel": sum(v["wall_s"] for v in par.values())})
            for cid, v in single.items():
                rows.setdefault(cid, []).append((v["elapsed_s"], v["wall_s"], par[cid]["wall_s"]))
            last_par = par_dir
            print(f"pair {k + 1}: single runs {total:.1f} s, sweep on 2 workers {par_wall:.1f} s, "
                  f"efficiency {pairs[-1]['efficiency']:.1%}", flush=True)
        n_cases = len(rows)
        cached = []
        for _ in range(5):
            cached.append(sweep(study, last_par, 2, env))
        with open(last_par / "study.json") as fh:
            names = {c["case_id"]: c for c in json.load(fh)["cases"]}

    med = lambda key: statistics.median(p[key] for p in pairs)  # noqa: E731
    eff, best, cached_med = med("efficiency"), med("best"), statistics.median(cached)
    rel = study.relative_to(ROOT) if study.is_relative_to(ROOT) else study
    slowdown = med("engine_in_parallel") / med("engine_sum")
    ceiling = min(best, best / slowdown)  # what the schedule allows once two engines slow each other
    body = (f"## Sweep: parallel efficiency and cached re-run\n\n"
            f"`{rel}` ({n_cases} cases, LIGGGHTS, one rank each) on the local pool; medians of "
            f"{len(pairs)} pair(s) of runs (single runs, then the sweep).\n\n"
            + markdown_table(
                ["measure", "value", "aim", ""],
                [["sum of single-run times (each case alone, `--jobs 1`)", f"{med('sum_single'):.1f} s", "", ""],
                 ["of which engine wall time", f"{med('engine_sum'):.1f} s", "", ""],
                 ["sweep wall time, `--jobs 2` (whole command)", f"{med('par_wall'):.1f} s", "", ""],
                 ["parallel efficiency = sum / (2 x sweep wall)", f"{100 * eff:.1f} %", "≥ 95 %",
                  "met" if eff >= AIM_EFFICIENCY else "missed"],
                 ["best a 2-worker schedule of these cases allows", f"{100 * best:.1f} %", "", ""],
                 ["engine time of the cases when run two at a time / alone", f"{slowdown:.3f}", "", ""],
                 ["ceiling on this machine = best schedule / that slowdown", f"{100 * ceiling:.1f} %", "", ""],
                 [f"fully cached re-run of the {n_cases} done cases (median of 5)", f"{cached_med:.2f} s",
                  "< 2 s", "met" if cached_med < AIM_CACHED_S else "missed"]])
            + "\n\nPer case (seconds; medians over the pairs):\n\n"
            + markdown_table(["case", "parameters", "single run", "engine alone", "engine beside another"],
                             [[cid, ", ".join(f"{k}={v}" for k, v in names[cid]["params"].items()),
                               f"{statistics.median(r[0] for r in rs):.1f}", f"{statistics.median(r[1] for r in rs):.1f}",
                               f"{statistics.median(r[2] for r in rs):.1f}"] for cid, rs in rows.items()])
            + f"\n\nLoad average (1 min) before each phase: {', '.join(f'{x:.2f}' for x in loads)}. "
              f"The engine-time ratio shows what running two engines at once costs each of them on this "
              f"machine (shared caches and memory bandwidth, or other work): no pool can beat the ceiling it "
              f"sets, and {'the aim of 95 % lies above it here' if ceiling < AIM_EFFICIENCY else 'it leaves room for the aim'}. "
              f"The gap between the efficiency and the ceiling, {100 * (ceiling - eff):.1f} points, is the "
              f"pool's own overhead and the order of the cases.")
    command = ("python -m bench sweep" if study == STUDY and args.repeats == 2
               else f"python -m bench.bench_sweep --study {rel} --repeats {args.repeats}")
    write_section("sweep", body, command)
    print(body)


if __name__ == "__main__":
    main(sys.argv[1:])
