"""LAMMPS backend (the PyPI wheel's `lammps` module): `check(scene)` and a pure `compile(scene, meshes)`.

The same scenes as LIGGGHTS, the same force law, the same outputs (docs/engines.md):

- Contact: `pair_style granular` with `hertz/material E e nu tangential mindlin NULL x_t mu damping
  coeff_restitution` is LIGGGHTS' hertz/history; x_t = sqrt(2(1-nu)/(2-nu)) gives its tangential
  damping. `hooke` maps to LAMMPS `hooke k e ... linear_history k 1 mu` with LIGGGHTS' stiffness formula
  evaluated here (it depends on R* and m*, so only one grain size is allowed).
- Walls are fixes, not atom types. LAMMPS gives a wall the "same material as the grain" mixing
  (Y* = E/(2(1-nu^2)), G* = E/(4(2-nu)(1+nu))); `_wall_equivalent` picks (E', nu') that give LIGGGHTS'
  grain-steel Y* and G* exactly.
- Primitive planes: `fix wall/gran ... xplane`. Planar mesh platens: `fix wall/gran/region` on a plane
  region; the servo platen's region moves by an internal variable that `fix controller`s (used as exact
  accumulators) integrate with LIGGGHTS' PID law, its saturation, anti-windup and sign convention.
- Outputs: `post/wall_forces.txt` with the same columns and meaning as the LIGGGHTS file (force the grains
  exert on each platen, averaged over every step of each interval, then the servo platen position);
  particle dumps as text. This wheel has no VTK or STL dump, so those outputs are not written (the
  manifest says so and the deck says so in a comment).

Arithmetic lives here; templates/lammps/ only formats.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from demdeck import __version__, physics, runplan
from demdeck.engines.lammps import ENGINE as _ENGINE
from demdeck.engines.base import (CHECKPOINT_FILES, STATE_FILE, approach_context, breakage_files,
                                  chain_resume_stages, deck_manifest, frame_sections, resume_timestep,
                                  scene_capabilities, settle_context, stage_dumps, stage_manifest,
                                  stage_timestep_switches, wall_entry)
from demdeck.rundir.deck import Deck, Section, Word, Words, environment, num, render
from demdeck.rundir.manifest import Manifest
from demdeck.errors import UnsupportedFeature
from demdeck.engines.insertion import MAX_ATTEMPTS, random_positions
from demdeck.scene.materials import Material
from demdeck.scene.meshes import WallMesh, plate_extent
from demdeck.scene.model import AXES, Scene
from demdeck.scene.walls import scene_walls
from demdeck.rundir.names import DECK

ENGINE = _ENGINE.name

CAPABILITIES = _ENGINE.capabilities

#: Why each capability LIGGGHTS has is missing here (the message of UnsupportedFeature).
MISSING_WHY = {
    "rolling_friction": "LAMMPS' rolling models (sds) are not LIGGGHTS' constant directional torque (cdt)",
    "cohesion": "LAMMPS has JKR/DMT, not LIGGGHTS' simplified JKR (sjkr) cohesion",
    "nonplanar_mesh": "the lammps wheel has no STL mesh walls; a platen must be a flat plate "
                      "perpendicular to its axis (a fix wall/gran/region plane)",
    "partial_plate": "a plane region is unbounded, so a platen must span the whole cross-section "
                     "between the side walls",
    "size_dependent_hooke": "LAMMPS' hooke stiffness is one number per type pair, while LIGGGHTS' hooke "
                            "stiffness depends on each contact's R* and m*; use one grain size or hertz",
}

# ---------------------------------------------------------------- capabilities
def _is_flat_plate(mesh: WallMesh) -> bool:
    m = trimesh.load(trimesh.util.wrap_as_stream(mesh.stl), file_type="stl", force="mesh", process=False)
    i = AXES.index(mesh.axis)
    span = float(np.ptp(m.vertices, axis=0).max()) or 1.0
    return float(np.ptp(m.vertices[:, i])) <= 1e-9 * span


def _spans_cross_section(scene: Scene, mesh: WallMesh) -> bool:
    m = trimesh.load(trimesh.util.wrap_as_stream(mesh.stl), file_type="stl", force="mesh", process=False)
    i = AXES.index(mesh.axis)
    others = [j for j in range(3) if j != i]
    for j, (a, b) in zip(others, plate_extent(scene, mesh.axis)):
        tol = 1e-3 * (b - a)
        if m.vertices[:, j].min() > a + tol or m.vertices[:, j].max() < b - tol:
            return False
    return True


def required_capabilities(scene: Scene, meshes: list[WallMesh]) -> set[str]:
    c = scene.contact
    caps = scene_capabilities(scene, meshes)
    if scene.outputs.particles_vtk_every_steps:
        caps.add("text_dumps")
    for p in scene_walls(scene, meshes).platens:
        if not p.generated:
            if not _is_flat_plate(p.mesh):
                caps.add("nonplanar_mesh")
            elif not _spans_cross_section(scene, p.mesh):
                caps.add("partial_plate")
    if c.model == "hooke" and len(_diameters(scene)) > 1:
        caps.add("size_dependent_hooke")
    return caps


def ensure_supported(scene: Scene, meshes: list[WallMesh]) -> None:
    """UnsupportedFeature naming each missing capability and why, before any engine starts."""
    missing = sorted(required_capabilities(scene, meshes) - CAPABILITIES)
    if missing:
        why = "; ".join(f"{k}: {MISSING_WHY.get(k, 'not available')}" for k in missing)
        raise UnsupportedFeature(f"LAMMPS backend cannot do: {', '.join(missing)} ({why}); "
                                 f"run this scene with --engine liggghts")


def check(scene: Scene) -> list[str]:
    """Problems that stop a run before it starts (empty = fine): the same stability limits as LIGGGHTS,
    so both engines accept the same scenes."""
    return runplan.stability_problems(scene)


def not_written(scene: Scene) -> list[str]:
    """Requested outputs this build cannot write (no VTK or STL dump in the wheel)."""
    out = scene.outputs
    return [k for k in ("mesh_vtk_every_steps", "wall_stl_every_steps") if getattr(out, k)]


# ---------------------------------------------------------------- contact arithmetic
def tangential_damping_ratio(poisson: float) -> float:
    """x_t = sqrt(2(1-nu)/(2-nu)) = 2 sqrt(G*/Y*) for like materials: LIGGGHTS' gamma_t/gamma_n."""
    return math.sqrt(2.0 * (1.0 - poisson) / (2.0 - poisson))


def effective_shear_modulus(e1: float, nu1: float, e2: float, nu2: float) -> float:
    """G* = 1/(2(2-nu1)(1+nu1)/E1 + 2(2-nu2)(1+nu2)/E2), as LIGGGHTS (and LAMMPS) mix it."""
    return 1.0 / (2 * (2 - nu1) * (1 + nu1) / e1 + 2 * (2 - nu2) * (1 + nu2) / e2)


def _wall_equivalent(grain: Material, wall: Material) -> tuple[float, float]:
    """(E', nu') for a LAMMPS wall fix so that its mixing, Y* = E'/(2(1-nu'^2)) and
    G* = E'/(4(2-nu')(1+nu')), equals LIGGGHTS' grain-wall Y* and G*."""
    y = physics.effective_modulus(grain.youngs_modulus_pa, grain.poissons_ratio,
                                  wall.youngs_modulus_pa, wall.poissons_ratio)
    g = effective_shear_modulus(grain.youngs_modulus_pa, grain.poissons_ratio,
                                wall.youngs_modulus_pa, wall.poissons_ratio)
    r = y / g                      # = 2(2-nu')/(1-nu')
    nu = (r - 4.0) / (r - 2.0)
    return 2.0 * y * (1.0 - nu * nu), nu


def _diameters(scene: Scene) -> list[float]:
    if scene.insertion.particles is not None:
        return sorted({p.diameter_m for p in scene.insertion.particles})
    return sorted(set(scene.particles.diameters_m))


def _hooke_stiffness(scene: Scene, y_eff: float, r_eff: float, m_eff: float) -> float:
    """LIGGGHTS hooke: kn = 16/15 sqrt(R*) Y* (15 m* V^2 / (16 sqrt(R*) Y*))^(1/5); kt = kn."""
    v = scene.contact.characteristic_velocity_m_s
    s = math.sqrt(r_eff)
    return 16.0 / 15.0 * s * y_eff * (15.0 * m_eff * v * v / (16.0 * s * y_eff)) ** 0.2


def _model(scene: Scene, *, wall: bool, friction: float) -> Words:
    """The granular model words of pair_coeff or a wall fix, for grain-grain or grain-wall contacts."""
    grain = runplan.particle_material(scene)
    plate = runplan.wall_material(scene)
    c = scene.contact
    if wall:
        e_mod, nu = _wall_equivalent(grain, plate)
    else:
        e_mod, nu = grain.youngs_modulus_pa, grain.poissons_ratio
    e = grain.restitution
    if c.model == "hertz":
        x_t = tangential_damping_ratio(nu)
        parts = [Word("hertz/material"), e_mod, e, nu]
        if c.tangential == "history":
            parts += [Word("tangential"), Word("mindlin"), Word("NULL"), x_t, friction]
        else:
            parts += [Word("tangential"), Word("linear_nohistory"), x_t, friction]
    else:
        d = _diameters(scene)[0]
        m = physics.sphere_mass(d, grain.density_kg_m3)
        if wall:
            y = physics.effective_modulus(grain.youngs_modulus_pa, grain.poissons_ratio,
                                          plate.youngs_modulus_pa, plate.poissons_ratio)
            k = _hooke_stiffness(scene, y, d / 2, m)
        else:
            y = physics.effective_modulus(grain.youngs_modulus_pa, grain.poissons_ratio,
                                          grain.youngs_modulus_pa, grain.poissons_ratio)
            k = _hooke_stiffness(scene, y, d / 4, m / 2)
        parts = [Word("hooke"), k, e]
        if c.tangential == "history":
            parts += [Word("tangential"), Word("linear_history"), k, 1.0, friction]
        else:
            parts += [Word("tangential"), Word("linear_nohistory"), 1.0, friction]
    parts += [Word("damping"), Word("coeff_restitution")]
    return Words(parts)


# ---------------------------------------------------------------- compile

def _servo_stage(env, ctx: dict, target: float | None, resumed: bool = False) -> str:
    """The servo law of one stage: held still without a target (LIGGGHTS' `servo/integrate stop`), else
    LIGGGHTS' PID law for sp = -target_val, with the constants folded (fewer variable evaluations).
    `resumed`: the stage goes on from a checkpoint, its integral at the checkpoint's value, not reset."""
    if target is None:
        return render(env, "servo_stage.j2", sp=None, resumed=resumed, **ctx)
    sp = -target
    gain = -ctx["vel_max"] / abs(sp)
    return render(env, "servo_stage.j2", sp=sp, gain=gain, gain_p=gain * ctx["kp"], resumed=resumed, **ctx)


def compile(scene: Scene, meshes: list[WallMesh], scene_id: str) -> Deck:
    env = environment(ENGINE)
    grain = runplan.particle_material(scene)
    dt, tr = runplan.timestep(scene)
    servo = scene.walls.servo
    walls = scene_walls(scene, meshes)
    files: dict[str, str | bytes] = {}
    sections = []

    placed = scene.insertion.particles is not None

    pair = _model(scene, wall=False, friction=grain.friction)
    wall_model = _model(scene, wall=True, friction=grain.friction)
    plane_friction = scene.walls.plane_friction
    plane_model = wall_model if plane_friction is None else _model(scene, wall=True, friction=plane_friction)
    plate = runplan.wall_material(scene)
    e_eq, nu_eq = _wall_equivalent(grain, plate)
    sections.append(render(env, "contact.j2", particle=Word(grain.name), wall=Word(plate.name), pair=pair,
                           youngs=grain.youngs_modulus_pa, poisson=grain.poissons_ratio,
                           wall_youngs=plate.youngs_modulus_pa, wall_poisson=plate.poissons_ratio,
                           wall_equivalent=[e_eq, nu_eq]))
    phases = runplan.phase_timesteps(scene, dt)   # the deck's steps, one for every part that asks
    sections += frame_sections(env, scene, dt, tr, phases)

    if walls.planes:
        planes = []
        for p in walls.planes:
            bounds = [p.position_m, Word("NULL")] if p.side == "lower" else [Word("NULL"), p.position_m]
            planes.append(dict(id=Word(f"plane_{p.name}"), axis=Word(p.axis_name), bounds=bounds))
        sections.append(render(env, "planes.j2", planes=planes, model=plane_model))

    mesh_ctx, servo_mesh = [], walls.servo
    for m in walls.platens:
        i = m.axis
        point = [0.0, 0.0, 0.0]
        point[i] = m.position_m
        ctx = dict(name=Word(m.name), region=Word(f"plate_{m.name}"), fix=Word(f"mesh_{m.name}"),
                   point=point, normal=list(m.inward_normal), move=None, forces=Word(f"force_{m.name}"),
                   columns=[Word(f"{m.name}_f{a}") for a in AXES], position=None)
        if m.servo:
            disp = Word(f"servo_{m.name}_disp")
            ctx["move"] = [Word(f"v_{disp}") if k == i else Word("NULL") for k in range(3)]
            ctx["displacement"] = disp
            ctx["position"] = [dict(name=Word(f"{m.name}_{a}"), centre=m.mesh.centre[k],
                                    moving=k == i) for k, a in enumerate(AXES)]
        mesh_ctx.append(ctx)
    # the resume deck (outputs.restart_every_steps): the same sections, less the insertion and the growth,
    # with the servo's variables started at their checkpoint values
    resume_sections = list(sections)
    if meshes:
        sections.append(render(env, "meshes.j2", meshes=mesh_ctx, model=wall_model, resumed=False))
        resume_sections.append(render(env, "meshes.j2", meshes=mesh_ctx, model=wall_model, resumed=True))

    data = Word("particles.data")
    if placed:
        rows = [(p.diameter_m, p.position_m, p.velocity_m_s, p.angular_velocity_rad_s)
                for p in scene.insertion.particles]
        files[data] = _data_file(scene, rows, grain.density_kg_m3, velocities=True)
        sections.append(render(env, "placed.j2", count=len(rows), file=data))
    else:
        grains, requested = random_positions(_inserted_scene(scene))
        rows = [(g[0], g[1:], None, None) for g in grains]
        files[data] = _data_file(scene, rows, grain.density_kg_m3, velocities=False)
        sections.append(render(env, "insertion.j2", count=len(rows), requested=requested, file=data,
                               classes=len(scene.particles.diameters_m), seed=scene.insertion.seed,
                               attempts=MAX_ATTEMPTS))

    resume_sections.append("fix integrate all nve/sphere")   # the atoms come from the checkpoint

    out = scene.outputs
    columns, names = [], []
    for ctx in mesh_ctx:
        columns += [Word(f"v_{c}") for c in ctx["columns"]]
        names += [f"{ctx['name']}.f{a}" for a in AXES]
        if ctx["position"] is not None:
            columns += [Word(f"v_{p['name']}") for p in ctx["position"]]
            names += [f"{ctx['name']}.{a}" for a in AXES]
    dumps = []
    particle_dumps = None
    if out.particles_vtk_every_steps:
        pattern = "post/particles_*.txt"
        dumps.append(dict(id=Word("particles"), every=out.particles_vtk_every_steps, pattern=Word(pattern),
                          args=[Word(w) for w in ("id", "type", "x", "y", "z", "vx", "vy", "vz", "fx", "fy",
                                                  "fz", "omegax", "omegay", "omegaz", "radius")]))
        particle_dumps = dict(pattern=pattern, format="lammps/custom",
                              columns=["id", "type", "x", "y", "z", "vx", "vy", "vz", "fx", "fy", "fz",
                                       "omegax", "omegay", "omegaz", "radius"])
    skipped = not_written(scene)
    windows = runplan.stage_windows(scene, dt)
    stage_ctx, stage_dump_manifest = stage_dumps(windows, ["id1", "id2", "fn"])
    crush = scene.breakage.enabled
    shared = [render(env, "outputs.j2", every=out.every_steps, columns=columns, dumps=dumps,
                     skipped=[Word(s) for s in skipped], stage_dumps=bool(stage_ctx) or crush)]
    if out.particles_text_every_steps:
        shared.append(render(env, "trajectory.j2", every=out.particles_text_every_steps))
    sections += shared
    resume_sections += shared

    servo_ctx, state = None, []
    if servo_mesh is not None:
        servo_ctx = dict(forces=Word(f"force_{servo_mesh.name}"), component=1 + servo_mesh.axis,
                         vel_max=servo.vel_max_m_s, kp=servo.kp, ki=servo.ki, kd=servo.kd,
                         dt=phases.loose)   # each stage's law: at its own step
        for to, resumed in ((sections, False), (resume_sections, True)):
            to.append(render(env, "servo.j2", name=Word(servo_mesh.name),
                             displacement=Word(f"servo_{servo_mesh.name}_disp"), resumed=resumed,
                             stopped=Section(_servo_stage(env, servo_ctx, None)), **servo_ctx))
        state = [Word(f"servo_{servo_mesh.name}_disp"), Word("servo_raw")]
        state += [Word("servo_sum")] if servo.ki > 0 else []
        state += [Word("servo_Fold")] if servo.kd > 0 else []
    checkpoints = None
    if out.restart_every_steps:
        every = out.checkpoint_every_steps
        checkpoints = dict(every=every, files=list(CHECKPOINT_FILES), resume_deck="in.resume",
                           state_file=STATE_FILE if state else None, state_vars=[str(v) for v in state])
        for to, resumed in ((sections, False), (resume_sections, True)):
            to.append(render(env, "restart.j2", every=every, files=[Word(f) for f in CHECKPOINT_FILES],
                             state=state, state_file=Word(STATE_FILE), resumed=resumed))

    growth_end = None
    if scene.insertion.method == "grow":
        from demdeck.engines.liggghts.backend import growth_plan

        plan = growth_plan(scene, dt)
        hold = runplan.grow_hold_force(scene, servo_mesh.area_m2) if servo_mesh is not None else None
        sections.append(render(env, "grow.j2", factor=plan["factor"], chunks=plan["chunks"],
                               chunk_factor=plan["factor"] ** (1.0 / plan["chunks"]), every=plan["every"],
                               steps=plan["steps"], fraction=scene.insertion.grow_to_fraction, runs=plan["runs"],
                               relax=plan["relax"], hold=hold,
                               law=None if hold is None else Section(_servo_stage(env, servo_ctx, hold))))
        growth_end = runplan.start_steps(scene, dt)
    force_column = (names.index(f"{servo_mesh.name}.f{servo_mesh.axis_name}") + 1) if servo_mesh is not None else None
    settles, resume_stages = {}, []
    targets = [runplan.servo_force(scene, servo_mesh.area_m2, w["target_stress_pa"]) if servo_mesh is not None
               else None for w in windows]
    approach = None
    switches = stage_timestep_switches(env, windows, phases)
    if servo_ctx is not None:
        k = next((i for i, t in enumerate(targets) if t is not None), None)
        if k is not None:
            fast = _servo_stage(env, dict(servo_ctx, vel_max=runplan.approach_speed(servo)), targets[k])
            reading = Word(f"c_{servo_ctx['forces']}[{servo_ctx['component']}]")
            slow = _servo_stage(env, dict(servo_ctx, dt=windows[k]["dt_s"]), targets[k])
            approach = approach_context(env, scene, windows, targets, reading, fast, slow, phases)
    for w, target, switch in zip(windows, targets, switches):
        # the law at the stage's step, but a first loading stage with an approach starts on the loose step
        starts = servo_ctx if approach and approach["stage"] == w["name"] else dict(servo_ctx or {}, dt=w["dt_s"])
        law = None if servo_ctx is None else Section(_servo_stage(env, starts, target))
        settle = settle_context(w, force_column, target) if target is not None else None
        if settle is not None:
            settles[w["name"]] = settle
        sections.append(render(env, "stage.j2", name=Word(w["name"]), steps=w["steps"], target=target, servo=law,
                               dump=stage_ctx.get(w["name"]), settle=settle, crush=crush,
                               timestep=switch,
                               approach=approach if approach and approach["stage"] == w["name"] else None))
        resume_stages.append(dict(name=Word(w["name"]), fixed=settle is None, dump=stage_ctx.get(w["name"]),
                                  chunks=settle["chunks"] if settle is not None else 0,
                                  timestep=resume_timestep(env, w, phases),
                                  law=None if servo_ctx is None else
                                  Section(_servo_stage(env, dict(servo_ctx, dt=w["dt_s"]), target, resumed=True)),
                                  full=Section(sections[-1])))
    stages_out = stage_manifest(windows, settles)
    step = windows[-1]["last_step"]

    lo, hi = scene.domain.lo_m, scene.domain.hi_m
    text = render(env, "skeleton.j2", version=Word(__version__), scene_name=Word(scene.name),
                  scene_id=Word(scene_id), domain=[v for pair_ in zip(lo, hi) for v in pair_],
                  boundary=[Word("p" if a in scene.domain.periodic else "m") for a in AXES],
                  n_types=1, skin=runplan.neighbor_skin(scene), dynamic=scene.insertion.method == "grow",
                  sections=[Section(s) for s in sections])
    walls_manifest = [wall_entry(m) for m in walls.platens]
    manifest = deck_manifest(ENGINE, scene, dt, phases, step, walls_manifest, names, stages_out, stage_dump_manifest,
                             growth_end, particle_dumps=particle_dumps, not_written=skipped)
    servo_position = (Word(f"v_{servo_mesh.name}_{servo_mesh.axis_name}") if servo_mesh is not None else None)
    crush_files, manifest["breakage"] = breakage_files(env, scene, meshes, windows, settles, servo_position,
                                                       ["id1", "id2", "fn"], 1, dt)
    files = {DECK: text, **files, **crush_files}
    if checkpoints is not None:
        chain_resume_stages(resume_stages)
        files["in.resume"] = render(env, "resume.j2", version=Word(__version__), scene_name=Word(scene.name),
                                    scene_id=Word(scene_id), skin=runplan.neighbor_skin(scene),
                                    sections=[Section(s) for s in resume_sections], state=state,
                                    state_file=Word(STATE_FILE), stages=resume_stages)
        manifest["checkpoints"] = checkpoints
    return Deck(engine=ENGINE, main=DECK, files=files, manifest=Manifest.model_validate(manifest))


def _inserted_scene(scene: Scene) -> Scene:
    """The scene random insertion places: for method "grow" its grains shrunk by the growth factor at
    volume_fraction (the same count as grow_to_fraction at full size); otherwise the scene itself."""
    if scene.insertion.method != "grow":
        return scene
    g = runplan.grow_factor(scene)
    particles = scene.particles.model_copy(update={"diameters_m": [d / g for d in scene.particles.diameters_m]})
    insertion = scene.insertion.model_copy(update={"method": "random", "grow_to_fraction": None,
                                                   "grow_steps": None, "relax_steps": None})
    return scene.model_copy(update={"particles": particles, "insertion": insertion})


def _data_file(scene: Scene, rows: list[tuple], density: float, velocities: bool) -> str:
    """A LAMMPS data file (atom_style sphere) of (diameter, position, velocity, spin) rows, with the same
    12-digit numbers a LIGGGHTS deck gets, so both engines start from identical states."""
    lo, hi = scene.domain.lo_m, scene.domain.hi_m
    lines = [f"demdeck particles: scene {scene.name}", "", f"{len(rows)} atoms", "1 atom types", ""]
    for a, l, h in zip(AXES, lo, hi):
        lines.append(f"{num(l)} {num(h)} {a}lo {a}hi")
    lines += ["", "Atoms # sphere", ""]
    for k, (d, pos, _v, _w) in enumerate(rows, 1):
        lines.append(f"{k} 1 {num(d)} {num(density)} " + " ".join(num(float(v)) for v in pos))
    if velocities:
        lines += ["", "Velocities", ""]
        for k, (_d, _x, vel, spin) in enumerate(rows, 1):
            lines.append(f"{k} " + " ".join(num(float(v)) for v in (*vel, *spin)))
    return "\n".join(lines) + "\n"
