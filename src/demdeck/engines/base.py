"""The Engine protocol: what every engine folder provides, and what the rest of demdeck may ask of it.

An engine `<name>` is one folder, `engines/<name>/`, and one line in the registry (`engines/__init__.py`
`ENGINES`). Nothing outside those two names it: every other module asks the engine's object. The folder
provides exactly:

- `__init__.py`: `ENGINE`, its `Engine` object (below): its `name` (the `--engine` value, the manifest's
  `engine`, its templates' folder `templates/<name>/`), its `label` in sentences, its `capabilities`, its
  `memory_model` and `halo_alpha` (measured, for cost.py's scale on paper), its MPI launcher's `np_flag`
  and `host_flag`. Its log (`log.<name>`) and its child's status file follow from the name
  (rundir/names.py). Kept light: it imports this module only, so `import demdeck` stays fast.
- `backend.py` (the `Backend` protocol): `ENGINE` (the name) and `CAPABILITIES` (the object's),
  `required_capabilities` and `ensure_supported` (a scene it cannot express is refused with
  `UnsupportedFeature` naming what it lacks), `check` (engine-specific stability limits, one sentence each)
  and the pure `compile` (scene in, `Deck` with its `Manifest` out: no disk, no process), built on the
  shared skeleton below (`frame_sections`, `stage_dumps`, `settle_context`, `stage_manifest`,
  `chain_resume_stages`, `deck_manifest`, `breakage_files`).
- `runner.py` (the `Runner` protocol): `Runner`, whose `profile` is the launch `Profile` (executable,
  launcher from `mpi_launcher`: the user's `DEMDECK_<NAME>_MPIRUN` and `DEMDECK_<NAME>_MPI_FLAGS` over the
  engine's defaults, and environment) for a number of ranks and whose `run` is the only code that starts
  the engine (through run/process.py); and `doctor()`, the lines `demdeck doctor` prints for it.
- `templates/<name>/*.j2` (package data) and `tests/golden/<name>/` (scripts/regen_golden.py).

Also here: the capability names both backends share (each backend declares its own `CAPABILITIES` and
may add engine-specific requirements on top of these).
"""

from __future__ import annotations

import math
import os
import shlex
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import import_module
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from demdeck.errors import DemError
from demdeck.rundir.names import child_status_name, log_name

if TYPE_CHECKING:
    from demdeck.runplan import PhaseTimesteps
    from demdeck.scene.meshes import WallMesh
    from demdeck.scene.model import Scene
    from demdeck.scene.walls import Platen
    from demdeck.rundir.deck import Deck
    from demdeck.rundir.prepared import Prepared
    from demdeck.rundir.result import RunResult


#: checkpoints (outputs.restart_every_steps): `restart N a b` writes the two files in turn (run/resume.py)
CHECKPOINT_FILES = ("post/checkpoint.a", "post/checkpoint.b")
#: what a checkpoint's restart file cannot hold, one row per checkpoint (LAMMPS: the servo's variables)
STATE_FILE = "post/checkpoint_state.txt"


@dataclass(frozen=True)
class Engine:
    """One engine: what demdeck outside its folder knows of it (see the module docstring)."""

    name: str                           # --engine, the manifest's `engine`, templates/<name>/, the registry key
    label: str                          # how sentences name it ("LIGGGHTS")
    capabilities: frozenset[str]        # what its backend can express (scene_capabilities' names and its own;
    #                                     "vtk_dumps" or "text_dumps": the dumps it writes, cost.output_bytes)
    memory_model: tuple[float, float]   # peak resident memory of one process: fixed bytes, bytes per grain
    halo_alpha: float                   # strong scaling: E(N) = 1 / (1 + alpha (n/N)^(-1/3)) (cost.efficiency)
    np_flag: str                        # its MPI launcher's rank count flag ("-np", "-n")
    host_flag: str                      # and its host list flag (run/allocation.host_arguments)

    @property
    def log(self) -> str:
        """Its log file in a run directory."""
        return log_name(self.name)

    @property
    def child_status(self) -> str:
        """The status file its child process writes when the deck has run."""
        return child_status_name(self.name)

    @property
    def templates(self) -> str:
        """Its templates' folder under templates/ (rundir/deck.py `environment`)."""
        return self.name

    def _module(self, part: str):
        return import_module(f"demdeck.engines.{self.name}.{part}")

    def backend(self) -> Backend:
        """Its backend module (imported on first use)."""
        return self._module("backend")

    def runner(self) -> Runner:
        """A runner of it (imported on first use: the LAMMPS runner loads nothing until it runs)."""
        return self._module("runner").Runner()

    def doctor(self) -> tuple[list[str], bool]:
        """`demdeck doctor`'s lines for it (each "ok ..." or "missing ...") and whether it can run."""
        return self._module("runner").doctor()


def mpi_launcher(engine: Engine, np: int, find: Callable[[], str], default_flags: list[str]) -> list[str]:
    """The MPI launcher of `engine` for `np` ranks: `LAUNCHER FLAGS... NP_FLAG np [HOST_FLAG hosts]`. The
    launcher is `$DEMDECK_<NAME>_MPIRUN` when set, else `find()` (the engine's own search); the flags are
    `$DEMDECK_<NAME>_MPI_FLAGS` (split as a shell would; set and empty: none) when set, else
    `default_flags` (README "The MPI launcher")."""
    key = engine.name.upper()
    exe = os.environ.get(f"DEMDECK_{key}_MPIRUN") or find()
    flags = default_flags
    raw = os.environ.get(f"DEMDECK_{key}_MPI_FLAGS")
    if raw is not None:
        try:
            flags = shlex.split(raw)
        except ValueError as exc:
            raise DemError(f"DEMDECK_{key}_MPI_FLAGS must be flags as a shell would split them "
                           f"({exc}; got {raw!r})") from None
    from demdeck.run.allocation import host_arguments   # (it loads the scene model: not at `import demdeck`)

    return [exe, *flags, engine.np_flag, str(np), *host_arguments(engine.host_flag, np)]


@runtime_checkable
class Backend(Protocol):
    ENGINE: str
    CAPABILITIES: frozenset[str]

    def required_capabilities(self, scene: Scene, meshes: list[WallMesh]) -> set[str]: ...

    def ensure_supported(self, scene: Scene, meshes: list[WallMesh]) -> None: ...

    def check(self, scene: Scene) -> list[str]: ...

    def compile(self, scene: Scene, meshes: list[WallMesh], scene_id: str) -> Deck: ...


@dataclass(frozen=True)
class Profile:
    """How an engine is started: the launcher (empty for one rank: `mpirun -np R ...`), the engine's own
    command line, and the environment it runs in."""

    executable: list[str]
    launcher: list[str] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)

    def command(self) -> list[str]:
        return [*self.launcher, *self.executable]


@runtime_checkable
class Runner(Protocol):
    engine: str

    def profile(self, run_dir: Path, np: int, grid: tuple[int, int, int]) -> Profile: ...

    def run(self, run_dir: Path, prepared: Prepared, *, np: int = 1, timeout_s: float | None = None,
            progress: bool | None = None) -> RunResult: ...


def scene_capabilities(scene: Scene, meshes: list[WallMesh]) -> set[str]:
    c = scene.contact
    caps = {c.model, c.tangential}
    if c.rolling_friction is not None:
        caps.add("rolling_friction")
    if c.cohesion_energy_density_j_m3 is not None:
        caps.add("cohesion")
    if scene.walls.planes:
        caps.add("planes")
    if meshes:
        caps.add("mesh_walls")
    if scene.walls.servo is not None:
        caps.add("servo")
    return caps


def stage_dumps(windows: list[dict], contact_columns: list[str]) -> tuple[dict[str, dict], list[dict]]:
    """What both decks dump at the end of each loading stage (a stage with a closure stress):
    ({stage name: template context}, manifest `stage_dumps` entries). The decks write them with
    `write_dump` where the stage really ends (a settling stage ends before its cap); the manifest's `step`
    is the planned end (the cap), the log's `demdeck stage NAME ends at step N` the real one
    (rundir/markers.py stage_ends)."""
    from demdeck.rundir.deck import Word

    ctx, manifest = {}, []
    for w in windows:
        if w["target_stress_pa"] is None:
            continue
        name = w["name"]
        particles, contacts = f"post/stage_{name}_particles.txt", f"post/stage_{name}_contacts.txt"
        ctx[name] = dict(step=w["last_step"], particles=Word(particles), contacts=Word(contacts))
        manifest.append(dict(stage=name, step=w["last_step"], particles=particles, contacts=contacts,
                             contact_columns=contact_columns))
    return ctx, manifest


def settle_context(w: dict, column: int, target_force: float) -> dict | None:
    """The settle loop of a stage window (runplan.stage_windows `settle`) for the stage templates: the
    averages file's column (1-based, `f_wf[column]`) of the servo force along its axis, and the value it
    reads at the target (the grains push back: minus the servo's signed target force)."""
    st = w.get("settle")
    if st is None:
        return None
    return dict(every=st["every"], chunks=st["chunks"], tolerance=st["tolerance"],
                plateau_steps=st["plateau_steps"], loop_steps=w["steps"] - st["plateau_steps"],
                column=column, force=-target_force)


def approach_context(env, scene: Scene, windows: list[dict], target_forces: list[float | None], reading: str,
                     fast: str, slow: str, phases: PhaseTimesteps) -> dict | None:
    """The approach of the first loading stage for settle.j2, where it has one: a fast approach
    (walls.servo.approach_vel_max_m_s, until the force on the platen first reaches
    runplan.APPROACH_CONTACT_FRACTION of the target), or the loose phases' time step (timestep.per_phase, until
    it reaches the seating stress: `phases`, the deck's runplan.PhaseTimesteps, its `seat_fraction`), or both
    (until the first of the two). It holds that stage's window name, the servo law at the approach speed
    (`fast`) and after it (`slow`), the engine's reading of the force on the platen along its axis, the force
    that ends the approach, and `switch`, the deck's change to the stage's own step (None without a time step
    per phase). None without an approach."""
    from demdeck import runplan
    from demdeck.rundir.deck import Section

    servo = scene.walls.servo
    k = next((i for i, f in enumerate(target_forces) if f is not None), None)
    if servo is None or k is None or windows[k].get("settle") is None:
        return None
    loose = seated_stage(windows, phases) == k
    fractions = ([runplan.APPROACH_CONTACT_FRACTION] if servo.approach_vel_max_m_s is not None else []) + (
        [phases.seat_fraction] if loose else [])
    if not fractions:
        return None
    return dict(stage=windows[k]["name"], speed=runplan.approach_speed(servo), reading=reading,
                force=min(fractions) * abs(target_forces[k]), every=APPROACH_CHECK_STEPS, loose=loose,
                fast=Section(fast), slow=Section(slow),
                switch=timestep_switch(env, phases.stages[k]) if loose else None)


def seated_stage(windows: list[dict], phases: PhaseTimesteps) -> int | None:
    """The stage window whose approach ends the loose phases' time step (`phases`: runplan.PhaseTimesteps):
    the first loading stage, where it settles and its step changes within it (seat_fraction); else None."""
    if not phases.varies or phases.seat_fraction is None:
        return None
    first = next((k for k, w in enumerate(windows) if w["target_stress_pa"] is not None), None)
    return first if first is not None and windows[first].get("settle") is not None else None


def stage_timestep_switches(env, windows: list[dict], phases: PhaseTimesteps) -> list:
    """Per stage window, the deck's change of time step at its start (timestep.per_phase; `phases`: the
    deck's runplan.PhaseTimesteps), None where the step stays: the step before the stage's, the loose phases'
    before the first (the seated stage changes it at its approach's end instead: approach_context)."""
    if not phases.varies:
        return [None] * len(windows)
    seated = seated_stage(windows, phases)
    out, current = [], phases.loose
    for k, step in enumerate(phases.stages):
        out.append(None if step == current or k == seated else timestep_switch(env, step))
        current = step
    return out


def resume_timestep(env, window: dict, phases: PhaseTimesteps):
    """The resume deck's time step for a stage window it goes on with (its own: a resumed first loading stage
    goes on after its approach), None without a time step per phase (`phases`: runplan.PhaseTimesteps)."""
    return timestep_switch(env, window["dt_s"]) if phases.varies else None


def timestep_switch(env, dt: float):
    """The deck's change of time step to `dt`, with the marker the tables read it by (rundir/markers.py): a
    rendered Section."""
    from demdeck.rundir.deck import Section, render

    return Section(render(env, "timestep_switch.j2", dt=dt))


#: steps between the approach's force checks (the platen moves 2.5 um in them at 1 m/s on the proppant
#: scene's 2.5e-8 s step)
APPROACH_CHECK_STEPS = 100


def stage_manifest(windows: list[dict], settles: dict[str, dict]) -> list[dict]:
    """The manifest's stages: planned windows (caps for settling stages) and how each one ends; for a
    settling stage also its settle loop as the deck runs it (`settles`: stage -> settle_context), so that
    a resume goes on with the loop's cap and count (run/resume.py)."""
    out = []
    for w in windows:
        d = {k: w[k] for k in ("name", "first_step", "last_step", "target_stress_pa")}
        if w.get("settle") is not None:
            d["until"] = "settled"
            d["plateau_steps"] = w["settle"]["plateau_steps"]
            d["settle_window_steps"] = w["settle"]["window_steps"]
            d["settle_tolerance"] = w["settle"]["tolerance"]
        if w["name"] in settles:
            # the check after each `every`-step chunk: |averages value `column` / force - 1| <= tolerance,
            # `chunks` times in a row; the loop's cap is `loop_steps` after the stage's real start
            d["settle_loop"] = {k: settles[w["name"]][k] for k in ("every", "chunks", "column", "force",
                                                                   "loop_steps")}
        out.append(d)
    return out


def frame_sections(env, scene: Scene, dt: float, rayleigh: float, phases: PhaseTimesteps) -> list[str]:
    """The sections every deck has after its contact law, in each engine's syntax: the timestep (with its
    Rayleigh fraction; the loose phases' with timestep.per_phase, `phases`: runplan.PhaseTimesteps) and, when
    the scene has any, gravity."""
    from demdeck.rundir.deck import render

    out = [render(env, "timestep.j2", dt=phases.loose, top=dt, phases=phases.varies, rayleigh=rayleigh,
                  fraction=dt / rayleigh)]
    g = math.sqrt(sum(a * a for a in scene.gravity_m_s2))
    if g > 0:
        out.append(render(env, "gravity.j2", magnitude=g, direction=[a / g for a in scene.gravity_m_s2]))
    return out


def chain_resume_stages(stages: list[dict]) -> None:
    """The resume deck's stages (resume.j2), each told the label of the one after it (the last: the end)."""
    from demdeck.rundir.deck import Word

    for k, st in enumerate(stages):
        st["next"] = Word(f"full_{stages[k + 1]['name']}" if k + 1 < len(stages) else "resume_end")


def wall_entry(platen: Platen, vtk_pattern: str | None = None, stl_pattern: str | None = None) -> dict:
    """A platen's manifest entry (rundir/manifest.py): its kind, loaded area and inward normal, what the
    stress table reads its forces by, and the patterns of its dumps."""
    return dict(name=platen.name, kind=platen.kind, area_m2=platen.area_m2, inward_normal=list(platen.inward_normal),
                vtk_pattern=vtk_pattern, stl_pattern=stl_pattern)


def deck_manifest(engine: str, scene: Scene, dt: float, phases: PhaseTimesteps, total_steps: int, walls: list[dict],
                  columns: list[str], stages: list[dict], stage_dumps: list[dict], growth_end: int | None,
                  **extra) -> dict:
    """What both backends' manifests hold (outputs.json; `extra`: the engine's own entries): the time steps
    (`dt`, the scene's; `phases`, runplan.PhaseTimesteps), the averages file and its columns (none without
    walls), the stages, the stage dumps, the trajectory."""
    from demdeck.rundir.manifest import VERSION

    out = scene.outputs
    manifest = dict(version=VERSION, engine=engine, dt_s=dt,
                    phase_dt_s=phases.by_phase([s.name for s in scene.stages]), output_every=out.every_steps,
                    total_steps=total_steps,
                    walls=walls, averages=dict(file="post/wall_forces.txt", columns=columns) if columns else None,
                    stages=stages, stage_dumps=stage_dumps, periodic=list(scene.domain.periodic),
                    growth_end_step=growth_end, **extra)
    if out.particles_text_every_steps:
        manifest["trajectory"] = dict(file="post/trajectory.txt", every=out.particles_text_every_steps)
    return manifest


def breakage_files(env, scene: Scene, meshes: list[WallMesh], windows: list[dict], settles: dict[str, dict],
                   servo_position, contact_columns: list[str], grain_type: int, dt: float,
                   ) -> tuple[dict[str, str], dict | None]:
    """The crush loop's deck files and manifest `breakage` entry (None, {} without breakage): the check
    deck (engine syntax: `crush_check.j2`, `servo_position` the engine's expression of the servo platen's
    position along its axis) and, per settling stage (`settles`: stage -> settle_context), the settle loop
    it runs again after a round that crushed."""
    from demdeck import physics, runplan
    from demdeck.breakage import weibull
    from demdeck.rundir.deck import Word, render
    from demdeck.scene.model import AXES
    from demdeck.scene.walls import scene_walls

    if not scene.breakage.enabled:
        return {}, None
    files = {"breakage/check.in": render(env, "crush_check.j2", servo_position=servo_position)}
    settle_decks = {}
    for w in windows:
        if w["name"] in settles:
            path = f"breakage/{w['name']}.settle"
            files[path] = render(env, "settle_again.j2", name=Word(w["name"]), settle=settles[w["name"]])
            settle_decks[w["name"]] = path
    servo = scene.walls.servo
    geometry = scene_walls(scene, meshes)
    walls = [dict(axis=w.axis, position_m=w.position_m) for w in geometry.static]
    part, wall = runplan.particle_material(scene), runplan.wall_material(scene)
    st = weibull.strength(scene)
    b = scene.breakage
    manifest = dict(
        check_deck="breakage/check.in", settle_decks=settle_decks, contact_columns=contact_columns,
        grain_type=grain_type, walls=walls,
        servo_axis=geometry.loading_axis,
        e_star_wall_pa=physics.effective_modulus(part.youngs_modulus_pa, part.poissons_ratio,
                                                 wall.youngs_modulus_pa, wall.poissons_ratio),
        periodic_spans={str(AXES.index(a)): scene.domain.size_m[AXES.index(a)] for a in scene.domain.periodic},
        skin_m=runplan.neighbor_skin(scene), dt_s=dt,
        growth_speed_m_s=servo.vel_max_m_s if servo is not None else runplan.characteristic_speed(scene),
        characteristic_strength_pa=st.characteristic_strength_pa, reference_diameter_m=st.reference_diameter_m,
        weibull_modulus=st.weibull_modulus, size_exponent=st.size_exponent, fragments=b.fragments, fragment_model=b.fragment_model,
        generations=b.generations, fines=b.fines, coat_retained_fraction=weibull.coat_retained_fraction(scene),
        fines_below_m=weibull.fines_below_m(scene),
        min_break_diameter_m=weibull.min_break_diameter_m(scene), max_rounds=b.max_rounds, seed=b.seed)
    return files, manifest
