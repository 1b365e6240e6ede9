"""LIGGGHTS 3.8 backend: `check(scene)` and a pure `compile(scene, meshes) -> Deck`.

Arithmetic (type matrices, seeds, servo force, steps) lives here; the templates in templates/liggghts/
only format. A deck holds only what its scene asks for: no cohesion fix without cohesion, no mesh fixes
without meshes, no dump that no reader needs.
"""

from __future__ import annotations

import math

from demdeck import __version__, runplan
from demdeck.engines.liggghts import ENGINE as _ENGINE
from demdeck.engines.base import (CHECKPOINT_FILES, approach_context, breakage_files, chain_resume_stages,
                                  deck_manifest, frame_sections, resume_timestep, scene_capabilities,
                                  settle_context, stage_dumps, stage_manifest, stage_timestep_switches, wall_entry)
from demdeck.rundir.deck import Deck, Section, Word, Words, environment, render
from demdeck.rundir.manifest import Manifest
from demdeck.errors import UnsupportedFeature
from demdeck.scene.materials import proppant
from demdeck.scene.meshes import WallMesh
from demdeck.scene.model import AXES, Scene
from demdeck.scene.walls import scene_walls
from demdeck.rundir.names import DECK

ENGINE = _ENGINE.name
PARTICLE_TYPE, WALL_TYPE, PLANE_TYPE = 1, 2, 3

CAPABILITIES = _ENGINE.capabilities

#: LIGGGHTS 3.8 sanity limits (docs/engines.md): E >= 5e6 Pa; above 1e9 Pa needs `hard_particles yes`.
MIN_YOUNGS_PA = 5e6
HARD_PARTICLES_ABOVE_PA = 1e9


def check(scene: Scene) -> list[str]:
    """Raise UnsupportedFeature/SceneError-worthy problems as one list of sentences (empty = fine)."""
    problems = runplan.stability_problems(scene)
    e = runplan.particle_material(scene).youngs_modulus_pa
    if e < MIN_YOUNGS_PA:
        base = scene.material.youngs_modulus_pa or proppant(scene.material.proppant,
                                                             scene.material.elastic_set).youngs_modulus_pa
        problems.append(f"material.softening leaves Young's modulus at {e:.3g} Pa; LIGGGHTS allows at least "
                        f"{MIN_YOUNGS_PA:g} Pa (softening at most {base / MIN_YOUNGS_PA:.4g}"
                        f"{'' if base >= MIN_YOUNGS_PA else '; material.youngs_modulus_pa is below it'})")
    return problems


def _primes_from(seed: int, count: int) -> list[int]:
    """LIGGGHTS wants distinct prime seeds above 10000; derive them from the scene's one seed."""
    out, n = [], max(seed, 10007)
    while len(out) < count:
        n += 1
        if n > 2 and n % 2 and all(n % k for k in range(3, int(math.isqrt(n)) + 1, 2)):
            out.append(n)
    return out


def _n_types(scene: Scene) -> int:
    """Grains, platens, and (only when their friction differs) the primitive planes."""
    return 3 if scene.walls.planes and scene.walls.plane_friction is not None else 2


def _pair_matrix(n_types: int, grain: float, plane: float | None = None) -> list[float]:
    """Symmetric type-pair matrix; pairs with the plane type take `plane`, every other pair `grain`."""
    plane = grain if plane is None else plane
    return [plane if PLANE_TYPE in (i, j) else grain
            for i in range(1, n_types + 1) for j in range(1, n_types + 1)]


def _model_words(scene: Scene) -> Words:
    c = scene.contact
    parts = ["model", c.model, "tangential", c.tangential]
    if c.cohesion_energy_density_j_m3 is not None:
        parts += ["cohesion", "sjkr"]
    if c.rolling_friction is not None:
        parts += ["rolling_friction", "cdt"]
    return Words([Word(p) for p in parts])


def compile(scene: Scene, meshes: list[WallMesh], scene_id: str) -> Deck:
    env = environment(ENGINE)
    part = runplan.particle_material(scene)
    wall = runplan.wall_material(scene)
    dt, tr = runplan.timestep(scene)
    model = _model_words(scene)
    servo = scene.walls.servo
    walls = scene_walls(scene, meshes)
    sections = []

    nt = _n_types(scene)
    sections.append(render(
        env, "materials.j2", particle=Word(part.name), wall=Word(wall.name), n_types=nt,
        youngs=[part.youngs_modulus_pa] + [wall.youngs_modulus_pa] * (nt - 1),
        poisson=[part.poissons_ratio] + [wall.poissons_ratio] * (nt - 1),
        restitution=_pair_matrix(nt, part.restitution),
        friction=_pair_matrix(nt, part.friction, scene.walls.plane_friction)))
    c = scene.contact
    sections.append(render(
        env, "contact.j2", model=model, n_types=nt,
        rolling_friction=None if c.rolling_friction is None else _pair_matrix(nt, c.rolling_friction),
        cohesion=(None if c.cohesion_energy_density_j_m3 is None
                  else _pair_matrix(nt, c.cohesion_energy_density_j_m3)),
        characteristic_velocity=c.characteristic_velocity_m_s if c.model == "hooke" else None))
    phases = runplan.phase_timesteps(scene, dt)   # the deck's steps, one for every part that asks
    sections += frame_sections(env, scene, dt, tr, phases)
    if walls.planes:
        planes = [dict(id=Word(f"plane_{p.name}"), axis=Word(p.axis_name), position=p.position_m)
                  for p in walls.planes]
        sections.append(render(env, "planes.j2", planes=planes, model=model,
                               wall_type=PLANE_TYPE if nt == 3 else WALL_TYPE))
    stages = scene.stages
    first_target = next((s.target_stress_pa for s in stages if s.target_stress_pa is not None), None)
    mesh_ctx = []
    for m in walls.platens:
        ctx = dict(id=Word(f"mesh_{m.name}"), file=Word(f"meshes/{m.name}.stl"), servo=False)
        if m.servo:
            axis = [0.0, 0.0, 0.0]
            axis[m.axis] = 1.0
            ctx.update(servo=True, com=list(m.mesh.centre), axis=axis, vel_max=servo.vel_max_m_s,
                       kp=servo.kp, ki=servo.ki, kd=servo.kd,
                       target=runplan.servo_force(scene, m.area_m2, first_target) or servo.direction * 1.0)
        mesh_ctx.append(ctx)
    if meshes:
        sections.append(render(env, "meshes.j2", meshes=mesh_ctx, model=model, wall_type=WALL_TYPE))

    sections.append(_insertion(env, scene, part.density_kg_m3))
    insertion_at = len(sections) - 1  # the resume deck has the grains already: only their integration

    out = scene.outputs
    columns, names = [], []
    for m in walls.platens:
        fid = f"mesh_{m.name}"
        columns += [Word(f"f_{fid}[{k}]") for k in (1, 2, 3)]
        names += [f"{m.name}.f{a}" for a in AXES]
        if m.servo:
            columns += [Word(f"f_{fid}[{k}]") for k in (10, 11, 12)]
            names += [f"{m.name}.{a}" for a in AXES]
    dumps, walls_manifest = [], []
    for m in walls.platens:
        vtk = stl = None
        if out.mesh_vtk_every_steps:
            vtk = f"post/mesh_{m.name}_*.vtk"
            dumps.append(dict(id=Word(f"vtk_{m.name}"), style=Word("mesh/gran/VTK"),
                              every=out.mesh_vtk_every_steps, pattern=Word(vtk),
                              args=[Word("stress"), Word("area"), Word(f"mesh_{m.name}")], binary=True))
        if out.wall_stl_every_steps and m.servo:
            stl = f"post/wall_{m.name}_*.stl"
            dumps.append(dict(id=Word(f"stl_{m.name}"), style=Word("stl"), every=out.wall_stl_every_steps,
                              pattern=Word(stl), args=[Word(f"mesh_{m.name}")], binary=False))
        walls_manifest.append(wall_entry(m, vtk, stl))
    if out.particles_vtk_every_steps:
        dumps.append(dict(id=Word("particles"), style=Word("custom/vtk"), every=out.particles_vtk_every_steps,
                          pattern=Word("post/particles_*.vtk"),
                          args=[Word(w) for w in ("id", "type", "x", "y", "z", "vx", "vy", "vz",
                                                  "fx", "fy", "fz", "omegax", "omegay", "omegaz", "radius")],
                          binary=True))
    windows = runplan.stage_windows(scene, dt)
    stage_ctx, stage_dump_manifest = stage_dumps(windows, ["id1", "id2", "fnx", "fny", "fnz"])
    crush = scene.breakage.enabled
    sections.append(render(env, "outputs.j2", every=out.every_steps, columns=columns, dumps=dumps,
                           stage_dumps=bool(stage_ctx) or crush))
    if out.particles_text_every_steps:
        sections.append(render(env, "trajectory.j2", every=out.particles_text_every_steps))
    resume_setup = [Section("fix integrate all nve/sphere") if k == insertion_at else Section(t)
                    for k, t in enumerate(sections)]
    checkpoints = None
    if out.restart_every_steps:
        every = out.checkpoint_every_steps
        checkpoints = dict(every=every, files=list(CHECKPOINT_FILES), resume_deck="in.resume")
        sections.append(render(env, "restart.j2", every=every, files=[Word(f) for f in CHECKPOINT_FILES]))

    servo_id = Word(f"mesh_{servo.mesh}") if servo is not None else None
    servo_mesh = walls.servo
    growth_end = None
    if scene.insertion.method == "grow":
        sections.append(_growth(env, scene, dt, servo_id, servo_mesh))
        growth_end = runplan.start_steps(scene, dt)
    force_column = (names.index(f"{servo_mesh.name}.f{servo_mesh.axis_name}") + 1) if servo_mesh else None
    resume_stages, settles = [], {}
    targets = [runplan.servo_force(scene, servo_mesh.area_m2, w["target_stress_pa"]) if servo_mesh else None
               for w in windows]
    switches = stage_timestep_switches(env, windows, phases)
    approach = None if servo_mesh is None else approach_context(
        env, scene, windows, targets, Word(f"f_{servo_id}[{1 + servo_mesh.axis}]"),
        *(f"fix_modify {servo_id} servo/vel_max {v!r}" for v in (runplan.approach_speed(servo), servo.vel_max_m_s)),
        phases)
    for w, target, switch in zip(windows, targets, switches):
        settle = settle_context(w, force_column, target) if target is not None else None
        if settle is not None:
            settles[w["name"]] = settle
        law = Section(render(env, "servo_law.j2", servo=servo_id, target=target)) if servo_id else None
        sections.append(render(env, "stage.j2", name=Word(w["name"]), steps=w["steps"], target=target,
                               servo=law, dump=stage_ctx.get(w["name"]), settle=settle, crush=crush,
                               timestep=switch,
                               approach=approach if approach and approach["stage"] == w["name"] else None))
        resume_stages.append(dict(name=Word(w["name"]), fixed=settle is None, law=law,
                                  timestep=resume_timestep(env, w, phases),
                                  chunks=settle["chunks"] if settle is not None else 0,
                                  dump=stage_ctx.get(w["name"]), full=Section(sections[-1])))
    stages_out = stage_manifest(windows, settles)
    step = windows[-1]["last_step"]

    lo, hi = scene.domain.lo_m, scene.domain.hi_m
    text = render(env, "skeleton.j2", version=Word(__version__), scene_name=Word(scene.name),
                  scene_id=Word(scene_id), hard_particles=max(part.youngs_modulus_pa, wall.youngs_modulus_pa)
                  > HARD_PARTICLES_ABOVE_PA, domain=[v for pair in zip(lo, hi) for v in pair],
                  boundary=[Word("p" if a in scene.domain.periodic else "m") for a in AXES],
                  n_types=nt, skin=runplan.neighbor_skin(scene), sections=[Section(s) for s in sections])
    manifest = deck_manifest(ENGINE, scene, dt, phases, step, walls_manifest, names, stages_out, stage_dump_manifest,
                             growth_end)
    files = {DECK: text}
    servo_position = (Word(f"f_{servo_id}[{10 + servo_mesh.axis}]") if servo_mesh is not None
                      else None)
    crush_files, crush_manifest = breakage_files(env, scene, meshes, windows, settles, servo_position,
                                                 ["id1", "id2", "fnx", "fny", "fnz"], PARTICLE_TYPE, dt)
    files.update(crush_files)
    manifest["breakage"] = crush_manifest
    if checkpoints is not None:
        chain_resume_stages(resume_stages)
        files["in.resume"] = render(
            env, "resume.j2", version=Word(__version__), scene_name=Word(scene.name), scene_id=Word(scene_id),
            hard_particles=max(part.youngs_modulus_pa, wall.youngs_modulus_pa) > HARD_PARTICLES_ABOVE_PA,
            boundary=[Word("p" if a in scene.domain.periodic else "m") for a in AXES],
            skin=runplan.neighbor_skin(scene), sections=resume_setup, every=checkpoints["every"],
            stages=resume_stages)
        manifest["checkpoints"] = checkpoints
    files.update({f"meshes/{m.name}.stl": m.stl for m in meshes})
    return Deck(engine=ENGINE, main=DECK, files=files, manifest=Manifest.model_validate(manifest))


def _insertion(env, scene: Scene, density: float) -> str:
    ins = scene.insertion
    if ins.particles is not None:
        placed = [dict(position=list(p.position_m), diameter=p.diameter_m, velocity=list(p.velocity_m_s),
                       spin=list(p.angular_velocity_rad_s)) for p in ins.particles]
        return render(env, "placed.j2", particles=placed, density=density)
    seeds = _primes_from(ins.seed, len(scene.particles.diameters_m) + 2)
    shrink = runplan.grow_factor(scene)   # method "grow": inserted this many times smaller, grown in-deck
    templates = [dict(id=Word(f"pts{k + 1}"), seed=seeds[k + 2], radius=d / 2 / shrink)
                 for k, d in enumerate(scene.particles.diameters_m)]
    weights = []
    for t, f in zip(templates, scene.particles.mass_fractions):
        weights += [t["id"], f]
    box_lo, box_hi = runplan.insertion_box(scene)
    box = [v for pair in zip(box_lo, box_hi) for v in pair]
    amount_key, amount = (("volumefraction_region", ins.volume_fraction) if ins.volume_fraction is not None
                          else ("particles_in_region", ins.count))
    return render(env, "insertion.j2", templates=templates, density=density, dist_seed=seeds[0],
                  ins_seed=seeds[1], weights=weights, box=box, amount_key=Word(amount_key), amount=amount)



def growth_plan(scene: Scene, dt: float) -> dict:
    """The growth of method "grow" as both decks run it: factor g, growth and relaxation steps, and the
    runs it is split into so that no grain outgrows the neighbour skin within one run (each run grows the
    largest diameter by at most half the skin)."""
    g = runplan.grow_factor(scene)
    steps, relax = runplan.grow_steps(scene, dt)
    growth = max(scene.particles.diameters_m) * (1.0 - 1.0 / g)
    chunks = max(1, math.ceil(growth / (0.5 * runplan.neighbor_skin(scene))))
    every = max(1, min(100, steps // (chunks * 10)))
    per = max(every, (steps // chunks) // every * every)
    runs = [per] * chunks
    runs[-1] += steps - per * chunks
    return dict(factor=g, steps=steps, relax=relax, chunks=chunks, every=every, runs=runs)


def _growth(env, scene: Scene, dt: float, servo_id, servo_mesh) -> str:
    plan = growth_plan(scene, dt)
    hold = runplan.grow_hold_force(scene, servo_mesh.area_m2) if servo_mesh is not None else None
    # one run: LIGGGHTS' fix adapt also applies at each run's set-up (to no grains yet in the first run:
    # they are inserted at its first step), so radius x rate every `every` steps ends at g exactly only
    # in a single run (LIGGGHTS' packing tutorial grows 1.39x in one run; its neighbour lists follow)
    plan.update(chunks=1, runs=[plan["steps"] // plan["every"] * plan["every"]])
    rate = plan["factor"] ** (plan["every"] / plan["runs"][0])
    return render(env, "grow.j2", factor=plan["factor"], rate=rate, every=plan["every"], steps=plan["steps"],
                  fraction=scene.insertion.grow_to_fraction, chunks=plan["chunks"], runs=plan["runs"],
                  relax=plan["relax"], hold=hold,
                  law=None if servo_id is None else Section(render(env, "servo_law.j2", servo=servo_id, target=hold)))


def required_capabilities(scene: Scene, meshes: list[WallMesh]) -> set[str]:
    return scene_capabilities(scene, meshes)


def ensure_supported(scene: Scene, meshes: list[WallMesh]) -> None:
    missing = required_capabilities(scene, meshes) - CAPABILITIES
    if missing:
        raise UnsupportedFeature(f"{_ENGINE.label} backend cannot do: {', '.join(sorted(missing))}")
