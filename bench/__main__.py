"""`python -m bench [NAME ...]`: run the benchmarks (all by default); each writes its BENCHMARKS.md section."""

from __future__ import annotations

import importlib
import sys

BENCHES = {
    "overhead": "bench.bench_overhead",
    "cost": "bench.bench_cost",
    "outputs": "bench.bench_outputs",
    "parsing": "bench.bench_parsing",
    "engines": "bench.bench_engines",
    "sweep": "bench.bench_sweep",
    "reliability": "bench.reliability",
    "scale": "bench.bench_scale",
    "time_to_answer": "bench.bench_time_to_answer",
    "slow_machine": "bench.bench_slow_machine",
    "lab": "bench.bench_lab",
    "permeability": "bench.bench_permeability",
    "pore_response": "bench.bench_pore_response",
    "precision": "bench.bench_precision",
    "timestep_extremes": "bench.timestep.extremes",
    "phase_timestep": "bench.phase_timestep",
}


def main(argv: list[str]) -> int:
    names = argv or list(BENCHES)
    unknown = [n for n in names if n not in BENCHES]
    if unknown:
        print(f"unknown benchmark(s) {unknown}; choose from {list(BENCHES)}", file=sys.stderr)
        return 2
    for name in names:
        print(f"== {name}", flush=True)
        importlib.import_module(BENCHES[name]).main()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
