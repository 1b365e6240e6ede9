"""Output budget: how many bytes a scene's dumps will write, estimated before it runs.

Output volume, not compute, is what kills sweeps (two short LIGGGHTS tutorials wrote 130+ MB each).
`output_bytes(scene, meshes, engine)` counts the dumps the backends write for the scene (what, how
many files, how many bytes) from its steps and intervals, its particle count and its mesh triangles;
`check(...)` refuses a scene above `outputs.max_output_bytes` (default 2 GB; 0 = no limit; `demdeck
run --max-output 20G` raises it), naming the estimate. `backends.prepare` calls it next to the
stability checks.

Bytes per item are calibrated on files the engines wrote (tests/data and a `demdeck run` of
studies/smoke.toml; tests/test_faults.py re-checks them against the real files), per dump:

| output (LIGGGHTS backend)                      | bytes                                          |
|------------------------------------------------|------------------------------------------------|
| mesh VTK, binary, `stress area`                | 280 + 92 per triangle (36 points, 8 offset, 24 connectivity, 3 x 8 cell data) |
| particle VTK, binary, 15 fields, + bounding box| 301 + 116 per particle, + 218                   |
| wall STL, ASCII (`%g` coordinates)             | 47 + 170 per triangle                           |
| averages file (`fix ave/time`), per row        | 8 + 7 per value (header 60 + 17 per value)      |
| log + screen, per thermo row                   | 2 x 55 (fixed 9 KB)                             |

LAMMPS backend: no VTK or STL dump (not written); particles as text (`dump custom`, `%.15g`): 200 +
290 per particle, every number at full length: an upper bound (the smoke run writes 0.55-0.65 of it,
zeros and round values print short; tests/test_faults.py). The rest are estimates, not bounds: `%g`
numbers vary in length by a few bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import SceneError

#: calibrated bytes (see the module docstring)
MESH_VTK_HEADER, MESH_VTK_PER_TRIANGLE = 280, 92
PARTICLE_VTK_HEADER, PARTICLE_VTK_PER_PARTICLE, BOUNDING_BOX_VTK = 301, 116, 218
STL_HEADER, STL_PER_TRIANGLE = 47, 170
AVERAGES_HEADER, AVERAGES_HEADER_PER_VALUE, AVERAGES_ROW, AVERAGES_PER_VALUE = 60, 17, 8, 7
LOG_FIXED, LOG_PER_ROW = 9000, 110
LAMMPS_DUMP_HEADER, LAMMPS_DUMP_PER_PARTICLE = 200, 290


@dataclass(frozen=True)
class OutputBudget:
    """The estimate: (what, files, bytes) per output, and the total."""

    items: tuple[tuple[str, int, int], ...]
    total_bytes: int

    def as_dict(self) -> dict:
        return {"total_bytes": self.total_bytes,
                "items": [{"output": w, "files": f, "bytes": b} for w, f, b in self.items]}

    def describe(self) -> str:
        parts = ", ".join(f"{w} {_size(b)} ({f} file{'s' if f != 1 else ''})" for w, f, b in self.items if b)
        return f"{_size(self.total_bytes)}: {parts}"


def _size(n: float) -> str:
    for unit, k in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= k:
            return f"{n / k:.3g} {unit}"
    return f"{int(n)} B"


def _dumps(total_steps: int, every: int) -> int:
    """Files of a dump every `every` steps over a run of `total_steps`: steps 0, every, 2 every, ..."""
    return 0 if not every else total_steps // every + 1


def _triangles(scene, meshes) -> dict[str, int]:
    """Triangles per mesh wall: counted in the STL demdeck writes, else 2 per cell of a generated plate."""
    out = {}
    by_name = {m.name: m for m in (meshes or [])}
    for spec in scene.walls.meshes:
        m = by_name.get(spec.name)
        if m is not None and m.stl:
            out[spec.name] = max(1, bytes(m.stl).count(b"facet normal"))
        else:
            out[spec.name] = 2 * spec.cells_per_side ** 2
    return out


def output_bytes(scene, meshes=None, engine: str = "liggghts") -> OutputBudget:
    """Estimated bytes of every output file the scene's run will write (see the module docstring)."""
    from . import physics

    dt, _ = physics.timestep(scene)
    total = sum(n for _, n in physics.stage_steps(scene, dt))
    out = scene.outputs
    n_particles = physics.particle_count(scene)
    tris = _triangles(scene, meshes)
    servo = scene.walls.servo.mesh if scene.walls.servo is not None else None
    items: list[tuple[str, int, int]] = []
    if engine == "liggghts":
        n = _dumps(total, out.mesh_vtk_every_steps)
        if n and tris:
            items.append(("mesh VTK", n * len(tris),
                          n * sum(MESH_VTK_HEADER + MESH_VTK_PER_TRIANGLE * t for t in tris.values())))
        n = _dumps(total, out.wall_stl_every_steps)
        if n and servo in tris:
            items.append(("wall STL", n, n * (STL_HEADER + STL_PER_TRIANGLE * tris[servo])))
        n = _dumps(total, out.particles_vtk_every_steps)
        if n:
            items.append(("particle VTK", 2 * n, n * (PARTICLE_VTK_HEADER + PARTICLE_VTK_PER_PARTICLE * n_particles
                                                      + BOUNDING_BOX_VTK)))
    else:
        n = _dumps(total, out.particles_vtk_every_steps)
        if n:
            items.append(("particle dumps", n, n * (LAMMPS_DUMP_HEADER + LAMMPS_DUMP_PER_PARTICLE * n_particles)))
    n = _dumps(total, out.particles_text_every_steps)
    if n:  # post/trajectory.txt: one file, %.15g text rows like the LAMMPS particle dumps (both engines)
        items.append(("trajectory", 1, n * (LAMMPS_DUMP_HEADER + LAMMPS_DUMP_PER_PARTICLE * n_particles)))
    values = 3 * len(tris) + (3 if servo is not None else 0)
    rows = total // out.every_steps
    if values:
        items.append(("averages", 1, AVERAGES_HEADER + AVERAGES_HEADER_PER_VALUE * values
                      + rows * (AVERAGES_ROW + AVERAGES_PER_VALUE * values)))
    items.append(("log and screen", 2, LOG_FIXED + LOG_PER_ROW * (rows + 2 * len(scene.stages))))
    return OutputBudget(tuple(items), int(sum(b for _, _, b in items)))


def check(scene, meshes=None, engine: str = "liggghts") -> OutputBudget:
    """The estimate; SceneError naming it if it exceeds `outputs.max_output_bytes` (0 = no limit)."""
    budget = output_bytes(scene, meshes, engine)
    limit = scene.outputs.max_output_bytes
    if limit and budget.total_bytes > limit:
        raise SceneError(f"the run would write about {budget.describe()}, above outputs.max_output_bytes = "
                         f"{_size(limit)}: dump less often (outputs.*_every_steps), or raise the budget "
                         f"(--max-output, or outputs.max_output_bytes)")
    return budget
