"""Parsing (issue 7, item 2): demdeck's VTK series readers against a plain pyvista read loop.

The dumps come from one real LIGGGHTS run: the proppant scene with ~5,000 grains of 0.226 mm, 1000
steps, particle VTK and the upper platen's mesh VTK every 10 steps, each written twice by the same run:
binary (demdeck's deck) and ASCII (a twin of each dump without `dump_modify binary yes`). Steps 10 to
1000: 100 files per series. For each series, in one process, side by side (A, B, C, A, B, C, ...):
A = `pyvista.read` of each file and its points and arrays into numpy; B = demdeck's series reader
(`read_particles_series` / `mesh_stress_series`: validated, a table, a pool of workers where the series
is large enough); C = the same with `workers=1`. Medians of REPEATS triples; speed-ups are medians of
the per-triple ratios to A. The pool B used is observed, not assumed, and so are the cores it kept
busy (CPU time of this process and its children over wall time).
"""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np
import pyvista as pv

from demdeck.engines.prepare import prepare
from demdeck.parsers import mesh_stress_series, read_particles_series, series
from demdeck.parsers import vtk as vtk_mod
from demdeck.engines.liggghts.runner import liggghts_binary
from demdeck.run.rundir import write_run_dir
from demdeck.scene.load import load_scene

from .common import ROOT, markdown_table, median, timed, write_section

SCENE = ROOT / "studies/proppant_compression.toml"
SETS = ["particles.diameters_m=[0.000226]", "particles.fractions=[1.0]",
        'stages=[{name="fill", steps=100}, {name="load", steps=900, closure_stress_psi=2000}]',
        "outputs.every_steps=100", "outputs.mesh_vtk_every_steps=10", "outputs.particles_vtk_every_steps=10",
        "outputs.wall_stl_every_steps=0"]
REPEATS = 5
AIM = 3.0
_DUMP = re.compile(r"dump (\S+) all (\S+) (\d+) post/(\S+) (.*)")


def make_dumps(tmp: Path) -> Path:
    """Run the scene once with LIGGGHTS; every dump of the deck gets an ASCII twin in ascii/."""
    prepared = prepare(load_scene(SCENE, SETS), "liggghts")
    run = write_run_dir(prepared, tmp / "run")
    lines = (run / "in.deck").read_text().splitlines()
    twins = [f"dump asc_{m[1]} all {m[2]} {m[3]} ascii/{m[4]} {m[5]}" for m in map(_DUMP.fullmatch, lines) if m]
    last = max(k for k, line in enumerate(lines) if line.startswith("dump"))
    (run / "in.deck").write_text("\n".join(lines[:last + 1] + twins + lines[last + 1:]) + "\n")
    (run / "ascii").mkdir()
    subprocess.run([liggghts_binary(), "-in", "in.deck", "-log", "log.liggghts"], cwd=run, check=True,
                   stdout=subprocess.DEVNULL)
    return run


def pyvista_loop(paths: list[Path]) -> None:
    for p in paths:
        mesh = pv.read(p)
        np.asarray(mesh.points)
        for data in (mesh.point_data, mesh.cell_data):
            for name in data.keys():
                np.asarray(data[name])


def cpu_s() -> float:
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def pools(read, items) -> str:
    """The worker pool `read(items)` starts, as observed."""
    spies = {name: mock.patch.object(vtk_mod, name, wraps=getattr(vtk_mod, name))
             for name in ("ThreadPoolExecutor", "ProcessPoolExecutor")}
    started = {name: spy.start() for name, spy in spies.items()}
    try:
        read(items)
    finally:
        for spy in spies.values():
            spy.stop()
    used = [f"{call.args[0]} {name[:-len('PoolExecutor')].lower()}s"
            for name, m in started.items() for call in m.call_args_list]
    return ", ".join(used) or "none (series too small)"


def measure(items: list[tuple[int, Path]], read) -> dict:
    paths = [p for _, p in items]
    times = {"pyvista": [], "demdeck": [], "serial": []}
    busy = []
    for _ in range(REPEATS):
        times["pyvista"].append(timed(lambda: pyvista_loop(paths)))
        cpu0 = cpu_s()
        times["demdeck"].append(timed(lambda: read(items)))
        busy.append((cpu_s() - cpu0) / times["demdeck"][-1])
        times["serial"].append(timed(lambda: read(items, workers=1)))
    ratio = {k: median([a / b for a, b in zip(times["pyvista"], times[k])]) for k in ("demdeck", "serial")}
    return dict(n=len(paths), mb=sum(p.stat().st_size for p in paths) / 1e6, ratio=ratio, busy=median(busy),
                pool=pools(read, items), **{k: median(v) for k, v in times.items()})


def compare_pools(fn, paths: list[Path]) -> dict[str, float]:
    """Wall time of reading the files (no table) serially, by 2 threads and by 2 processes, interleaved."""
    ways = {"serial": dict(workers=1), "2 threads": dict(workers=2, threads=True),
            "2 processes": dict(workers=2, threads=False)}
    times: dict[str, list[float]] = {k: [] for k in ways}
    with mock.patch.object(vtk_mod, "PARALLEL_MIN_S", 0.0):
        for _ in range(REPEATS):
            for way, kw in ways.items():
                times[way].append(timed(lambda: vtk_mod._map_files(fn, paths, **kw)))
    return {k: median(v) for k, v in times.items()}


def max_rel_diff(a, b) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)))


def main() -> None:
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        run = make_dumps(Path(tmp))
        sets = {}
        for fmt, folder in (("ASCII", "ascii"), ("binary", "post")):
            for kind, pattern, read in (("particles", "particles_*.vtk", read_particles_series),
                                        ("mesh", "mesh_upper_*.vtk", mesh_stress_series)):
                sets[kind, fmt] = ([(s, p) for s, p in series(f"{folder}/{pattern}", run) if s > 0], read)
        # the tables the two formats give (binary is what demdeck's decks write)
        pa_, pb = (read_particles_series(sets["particles", f][0]) for f in ("ASCII", "binary"))
        ma, mb = (mesh_stress_series(sets["mesh", f][0]) for f in ("ASCII", "binary"))
        assert pa_.shape == pb.shape and (pa_["id"].to_numpy() == pb["id"].to_numpy()).all()
        grains, triangles = len(pb[pb["step"] == pb["step"].max()]), int(mb["n_cells"].iloc[-1])
        pos_diff = float(np.max(np.abs(pa_[["x", "y", "z"]].to_numpy() - pb[["x", "y", "z"]].to_numpy())))
        stress_diff = max_rel_diff(ma["normal_stress_pa"], mb["normal_stress_pa"])
        results = {key: measure(items, read) for key, (items, read) in sets.items()}
        readers = {"particles": vtk_mod._particles, "mesh": vtk_mod.mesh_stress}
        pools_s = {key: compare_pools(readers[key[0]], [p for _, p in items]) for key, (items, _) in sets.items()}

    rows, missed = [], []
    for (kind, fmt), m in results.items():
        aim = f"≥ {AIM:g}x" if fmt == "ASCII" else ""
        verdict = ("met" if m["ratio"]["demdeck"] >= AIM else "missed") if aim else ""
        if verdict == "missed":
            missed.append(kind)
        rows.append([f"{kind}, {fmt}", f"{m['n']} ({m['mb']:.1f} MB)",
                     f"{m['pyvista']:.3f} ({1e3 * m['pyvista'] / m['n']:.2f})",
                     f"{m['demdeck']:.3f} ({1e3 * m['demdeck'] / m['n']:.2f})", m["pool"], f"{m['busy']:.2f}",
                     f"{m['ratio']['demdeck']:.2f}x", f"{m['serial']:.3f} ({m['ratio']['serial']:.2f}x)",
                     aim, verdict])
    part, mesh = results["particles", "ASCII"], results["mesh", "ASCII"]
    body = (
        "## Parsing\n\n"
        f"One LIGGGHTS run of the proppant scene ({grains:,} grains of 0.226 mm, 1000 steps) dumped the particles "
        f"(15 fields) and the upper platen ({triangles} triangles) every 10 steps, binary (demdeck's deck) and, "
        "from the same run, ASCII (each dump twinned without `dump_modify binary yes`): 100 files per series "
        "(steps 10-1000). Side by side in one process: a plain pyvista loop (`pyvista.read` of each file, points "
        "and arrays into numpy) against demdeck's series readers (`read_particles_series`, `mesh_stress_series`: "
        "the structure walk, validation, the table; a pool of workers where the series is large enough), and the "
        f"same readers with `workers=1`; medians of {REPEATS} interleaved triples, speed-ups the median of the "
        "per-triple ratios to the pyvista loop. *Cores busy*: CPU time (this process and its children) over wall "
        "time, during demdeck's read.\n\n"
        + markdown_table(["series", "files", "pyvista loop s (ms/file)", "demdeck s (ms/file)", "demdeck's pool",
                          "cores busy", "speed-up", "demdeck, workers=1: s (speed-up)", "aim", ""], rows)
        + f"\n\nLoad average (1 min) before the run: {load:.2f} on {os.cpu_count()} cores.\n\n"
        "Which pool: the same 100 files read (no table) serially, by 2 threads and by 2 worker processes, "
        f"interleaved, medians of {REPEATS} (s):\n\n"
        + markdown_table(["series", "serial", "2 threads", "2 processes"],
                         [[f"{kind}, {fmt}"] + [f"{t:.3f}" for t in pools_s[kind, fmt].values()]
                          for kind, fmt in pools_s])
        + "\n\nASCII dumps are parsed once, by demdeck's own walk: pyarrow splits the file and parses each "
        "numeric block in C++, without the GIL, so threads share the work of a particle series; processes "
        "also have to send each file's arrays back through a pipe. A mesh dump's walk is Python: only "
        "processes could share it, and their start-up costs about what 100 small files take. On every "
        "ASCII dump in tests/data the walk gives pyvista's numbers, value for value (tests/test_vtk_speed.py). "
        "Binary dumps are read by VTK (the reader `pyvista.read` uses) and checked against the walk, so "
        "demdeck does both reads: "
        f"{results['particles', 'binary']['ratio']['serial']:.2f}x the pyvista loop's speed with one worker.\n\n"
        "Aim: binary VTK the default wherever the table stays the same - met: binary is demdeck's default for "
        "both dump kinds (src/demdeck/backends/liggghts.py), and the tables of the binary and the ASCII dumps "
        "of this run agree but for the digits ASCII does not print (binary holds them): positions differ by at "
        f"most {pos_diff:.1e} m (ASCII prints 6 significant digits of single precision), the mean normal "
        f"stress by at most {stress_diff:.1e} relative (11 digits of double).\n")
    if "mesh" in missed:
        body += (f"\nMissed on the mesh dumps: a platen dump is {1e3 * mesh['mb'] / mesh['n']:.0f} kB ({triangles} "
                 f"triangles), so reading one is fixed cost: {1e3 * mesh['serial'] / mesh['n']:.2f} ms of Python "
                 "for demdeck's walk (about 25 keywords, 6 pyarrow calls, the checks and the stress sums) against "
                 f"{1e3 * mesh['pyvista'] / mesh['n']:.2f} ms for VTK's C++ and pyvista; and the series is "
                 f"expected to take less than {vtk_mod.PARALLEL_MIN_S:g} s, so it is read serially (see the pools "
                 "above). What would close it: all of a file's numeric blocks parsed in one pyarrow call (the "
                 "walk's checks on cell values deferred to its end), or one walk over a whole series.\n")
    if "particles" in missed:
        body += (f"\nMissed on the particle dumps: {part['ratio']['serial']:.2f}x with one worker, "
                 f"{part['ratio']['demdeck']:.2f}x with the pool at {part['busy']:.2f} cores busy: the walk's "
                 "Python (keywords, character checks) holds the GIL. What would close it: a tokeniser that does "
                 "not build a string per number.\n")
    write_section("parsing", body, "python -m bench parsing")
    print(body)


if __name__ == "__main__":
    sys.exit(main())
