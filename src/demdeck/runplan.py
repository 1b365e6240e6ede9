"""A scene's run plan, from physics.py's closed forms: its materials, grain count and insertion box, the time
step and its limits (the loaded contact's, the servo's), growth, approach, stage windows, settle windows and
plateaus, the steps each stage is predicted to take, the inertial numbers, and the stability problems and
warnings the validator reports before a run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from demdeck.physics import (DENSE_PACK_MAX_FRACTION, INERTIAL_NUMBER_LIMIT, MIN_STEPS_PER_CONTACT,
                             PACK_COORDINATION, PACK_SOLID_FRACTION, damping_ratio, effective_modulus,
                             hertz_loaded_contact, inertial_number, mean_contact_force, pair_contact_time,
                             rayleigh_time, servo_speed_limit, sphere_mass, timestep_violations,
                             verlet_damped_limit, walton_oedometric_strain)
from demdeck.scene.materials import Material, proppant
from demdeck.scene.model import PSI_PA, Scene
from demdeck.scene.walls import scene_walls
from demdeck.units import psi_text


#: Packing fraction at which grains pushed by a servo platen jam and the load builds: on the proppant
#: scene (inserted at 0.35) the platen stress passed 5 % of its 2000 psi target at 0.53 (0.554 once held).
JAMMING_FRACTION = 0.53
#: The first loading stage's platen runs at walls.servo.approach_vel_max_m_s until the force on it first
#: reaches this fraction of the stage's target (then at vel_max_m_s): half the 200 psi seating stress of a
#: 2000 psi first stage. Chosen on the resin-coated 0.4 mm sweep case's force trace (BENCHMARKS.md "Time to
#: answer"): the grown pack already pushes on the platen with 1-4 N (1-2 % of 220 N) as the approach
#: begins, and reaches 11 N about 1,000 steps at 1 m/s before the 22 N seating stress.
APPROACH_CONTACT_FRACTION = 0.05


def particle_material(scene: Scene) -> Material:
    m = scene.material
    base = proppant(m.proppant, m.elastic_set)
    return Material(
        base.name, (m.youngs_modulus_pa or base.youngs_modulus_pa) / m.softening,
        base.poissons_ratio if m.poissons_ratio is None else m.poissons_ratio,
        (m.density_kg_m3 or base.density_kg_m3) * m.density_scaling,
        m.restitution if m.restitution is not None else base.restitution,
        m.friction if m.friction is not None else base.friction, base.source,
    )


def wall_material(scene: Scene) -> Material:
    """The platens' material (`walls.material`: scene/materials.py PLATENS), softened by the same factor so
    the stiffness ratio to the grains is kept; restitution and friction are the grains'."""
    p = particle_material(scene)
    s = scene.material.softening
    w = scene_walls(scene).material
    e = scene.material.wall_youngs_modulus_pa or w.youngs_modulus_pa
    return Material(w.name, e / s, w.poissons_ratio, w.density_kg_m3, p.restitution, p.friction, w.source)


def insertion_box(scene: Scene) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The insertion box: given, or the domain shrunk to the walls that bound it on each axis."""
    ins = scene.insertion
    if ins.lo_m is not None:
        return tuple(ins.lo_m), tuple(ins.hi_m)
    lo, hi = list(scene.domain.lo_m), list(scene.domain.hi_m)
    walls = scene_walls(scene)
    for w in (*walls.planes, *walls.platens):
        if w.position_m is None:   # a user STL without a position in the scene
            continue
        if w.side == "lower":
            lo[w.axis] = max(lo[w.axis], w.position_m)
        else:
            hi[w.axis] = min(hi[w.axis], w.position_m)
    return tuple(lo), tuple(hi)


def mean_particle_volume(scene: Scene) -> float:
    """Mean sphere volume of the mass-fraction distribution (number-weighted)."""
    p = scene.particles
    vols = [math.pi / 6 * d ** 3 for d in p.diameters_m]
    # mass fraction f_i -> number fraction proportional to f_i / V_i (equal densities)
    n = [f / v for f, v in zip(p.mass_fractions, vols)]
    return sum(n_i * v for n_i, v in zip(n, vols)) / sum(n)


def smallest_diameter(scene: Scene) -> float:
    """The smallest grain the run can hold: inserted, placed, or (with breakage) the smallest fragment."""
    from demdeck.breakage.weibull import smallest_fragment_m

    placed = scene.insertion.particles or []
    fragment = smallest_fragment_m(scene)
    return min([*scene.particles.diameters_m, *(p.diameter_m for p in placed),
                *([fragment] if fragment is not None else [])])


def true_density(scene: Scene) -> float:
    """The grains' real density, kg/m^3 (particle_material's is scaled by material.density_scaling)."""
    m = scene.material
    return m.density_kg_m3 or proppant(m.proppant).density_kg_m3


def particle_count(scene: Scene) -> int:
    ins = scene.insertion
    if ins.particles is not None:
        return len(ins.particles)
    if ins.count is not None:
        return ins.count
    lo, hi = insertion_box(scene)
    vol = math.prod(h - l for l, h in zip(lo, hi))
    fraction = ins.grow_to_fraction if ins.method == "grow" else ins.volume_fraction
    return int(fraction * vol / mean_particle_volume(scene))


# ---------------------------------------------------------------- dense starts: radius growth
#: Growth must stop below the fraction at which the servo's pack jams (JAMMING_FRACTION, measured on the
#: proppant scene), or it pre-stresses the pack (docs/engines.md section 7: the tutorial's 0.67 does).
GROW_MAX_FRACTION = 0.53
#: the grains' radii grow at most at this fraction of the servo's top speed (1 m/s without a servo):
#: slow next to the platen, so growth adds little kinetic energy
GROW_SPEED_FRACTION = 0.25
#: relaxation after growth, as a fraction of the growth steps
RELAX_FRACTION = 0.25


def grow_factor(scene: Scene) -> float:
    """Diameter ratio after / before growth: (grow_to_fraction / volume_fraction)^(1/3); 1 without growth."""
    ins = scene.insertion
    if ins.method != "grow":
        return 1.0
    return (ins.grow_to_fraction / ins.volume_fraction) ** (1.0 / 3.0)


def grow_steps(scene: Scene, dt: float) -> tuple[int, int]:
    """(growth, relaxation) steps of method "grow" ((0, 0) otherwise), at the loose phases' step
    (phase_timesteps of the scene's `dt`): the largest radius grows by r (1 - 1/g) at GROW_SPEED_FRACTION
    of the servo's top speed, rounded up to 100 steps; relaxation RELAX_FRACTION of that (at least 100).
    The scene's grow_steps / relax_steps win."""
    ins = scene.insertion
    if ins.method != "grow":
        return 0, 0
    speed = GROW_SPEED_FRACTION * (scene.walls.servo.vel_max_m_s if scene.walls.servo is not None else 1.0)
    dr = max(scene.particles.diameters_m) / 2 * (1.0 - 1.0 / grow_factor(scene))
    loose = phase_timesteps(scene, dt).loose
    g = ins.grow_steps if ins.grow_steps is not None else max(100, 100 * math.ceil(dr / (speed * loose) / 100))
    r = ins.relax_steps if ins.relax_steps is not None else max(100, 100 * math.ceil(RELAX_FRACTION * g / 100))
    return g, r


def start_steps(scene: Scene, dt: float) -> int:
    """Steps before the first stage: the growth and relaxation of method "grow", else 0."""
    return sum(grow_steps(scene, dt))
#: default settle window: this many compression-wave transits of the pack (rounded up to whole output
#: intervals, at least SETTLE_MIN_INTERVALS)
SETTLE_TRANSITS = 10
SETTLE_MIN_INTERVALS = 2
#: default plateau after settling, in settle windows
PLATEAU_WINDOWS = 1


def servo_gap_m(scene: Scene) -> float:
    """The cell's height along the servo's axis (the insertion box; the whole domain without a servo)."""
    lo, hi = insertion_box(scene)
    i = scene_walls(scene).loading_axis
    if i is None:
        return max(h - l for l, h in zip(lo, hi))
    return hi[i] - lo[i]


def pack_modulus_pa(scene: Scene, stress_pa: float) -> float:
    """Constrained (oedometric) modulus M = d sigma / d eps of the loaded pack at `stress_pa`, from
    Walton's (1987) sigma ~ eps^(3/2): M = 1.5 sigma / eps, at PACK_SOLID_FRACTION and PACK_COORDINATION,
    smooth spheres (the softer of Walton's two bounds: a servo planned on it is not too fast)."""
    mat = particle_material(scene)
    eps = walton_oedometric_strain(stress_pa, PACK_SOLID_FRACTION, PACK_COORDINATION,
                                   mat.youngs_modulus_pa, mat.poissons_ratio, rough=False)
    return 1.5 * stress_pa / eps


def pack_transit_s(scene: Scene, stress_pa: float) -> float:
    """Time a compression wave takes to cross the pack: d_pack / c, c = sqrt(M / rho_pack),
    rho_pack = PACK_SOLID_FRACTION x grain density (scaled), d_pack the servo gap."""
    rho = PACK_SOLID_FRACTION * particle_material(scene).density_kg_m3
    return servo_gap_m(scene) / math.sqrt(pack_modulus_pa(scene, stress_pa) / rho)


def settle_window_steps(scene: Scene, stage, dt: float) -> int:
    """The settle window of a loading stage, whole output intervals: the stage's settle_window_steps
    rounded up, else SETTLE_TRANSITS transits of a compression wave across the pack at the scene's lowest
    closure stress (the slowest wave: c grows as sigma^(1/6)), at least SETTLE_MIN_INTERVALS intervals."""
    every = scene.outputs.every_steps
    if stage.settle_window_steps is not None:
        return every * max(1, math.ceil(stage.settle_window_steps / every))
    lowest = min(s.target_stress_pa for s in scene.stages if s.target_stress_pa is not None)
    steps = SETTLE_TRANSITS * pack_transit_s(scene, lowest) / dt
    return every * max(SETTLE_MIN_INTERVALS, math.ceil(steps / every))


def plateau_steps(scene: Scene, stage, dt: float) -> int:
    """The held plateau after settling: the stage's plateau_steps, else PLATEAU_WINDOWS settle windows."""
    if stage.plateau_steps is not None:
        return stage.plateau_steps
    return PLATEAU_WINDOWS * settle_window_steps(scene, stage, dt)


def characteristic_speed(scene: Scene) -> float:
    """Impact speed that sets the Hertz contact time: the servo's top speed (its approach's, where faster),
    or a fall over the box."""
    speeds = [scene.contact.characteristic_velocity_m_s]
    for p in scene.insertion.particles or []:
        speeds.append(math.sqrt(sum(v * v for v in p.velocity_m_s)))
    if scene.walls.servo is not None:
        speeds += [scene.walls.servo.vel_max_m_s, approach_speed(scene.walls.servo)]
    g = math.sqrt(sum(a * a for a in scene.gravity_m_s2))
    if g > 0:
        speeds.append(math.sqrt(2 * g * max(scene.domain.size_m)))
    return max(speeds)


def timestep(scene: Scene) -> tuple[float, float]:
    """(dt, T_R of the smallest particle)."""
    mat = particle_material(scene)
    r = smallest_diameter(scene) / 2
    tr = rayleigh_time(r, mat.density_kg_m3, mat.youngs_modulus_pa, mat.poissons_ratio)
    ts = scene.timestep
    dt = ts.dt_s if ts.dt_s is not None else ts.rayleigh_fraction * tr
    return dt, tr


def hertz_time(scene: Scene) -> tuple[float, float]:
    """Hertz contact duration of two of the smallest grains meeting at the characteristic speed."""
    mat = particle_material(scene)
    v = characteristic_speed(scene)
    return pair_contact_time(smallest_diameter(scene), mat.density_kg_m3, mat.youngs_modulus_pa,
                             mat.poissons_ratio, v), v


def servo_force(scene: Scene, area_m2: float, stress_pa: float | None) -> float | None:
    """The servo's target force (LIGGGHTS' target_val): direction x closure stress x plate area;
    negative moves the plate toward -axis. None for a stage without a closure stress."""
    if stress_pa is None:
        return None
    return scene.walls.servo.direction * stress_pa * area_m2


def stage_windows(scene: Scene, dt: float) -> list[dict]:
    """Each stage's planned steps and step window (first_step, last_step] as both decks would run them
    to the end: a settling stage's window is its cap (it ends earlier once settled; the log says where,
    rundir/markers.py stage_ends). The first stage starts after the growth of method "grow" (start_steps).
    A settling stage also has `settle` (window steps, output interval, tolerance, plateau steps); `dt_s`
    is the stage's time step (phase_timesteps: the first loading stage's after its approach)."""
    out, step = [], start_steps(scene, dt)
    phases = phase_timesteps(scene, dt)
    for st, (name, n), dt_k in zip(scene.stages, stage_steps(scene, dt), phases.stages):
        w = dict(name=name, steps=n, first_step=step, last_step=step + n,
                 target_stress_pa=st.target_stress_pa, settle=None, dt_s=dt_k)
        if st.settles:
            win, plat = settle_window_steps(scene, st, dt_k), plateau_steps(scene, st, dt_k)
            w["settle"] = dict(window_steps=win, every=scene.outputs.every_steps, chunks=win // scene.outputs.every_steps,
                               tolerance=st.settle_tolerance, plateau_steps=min(plat, n))
        out.append(w)
        step += n
    return out


def stage_steps(scene: Scene, dt: float) -> list[tuple[str, int]]:
    """(name, planned steps) per stage: fixed lengths, and the caps of settling stages (a length in seconds
    at the stage's own step, phase_timesteps)."""
    return [(s.name, s.steps if s.steps is not None else max(1, round(s.length_s / dt_k)))
            for s, dt_k in zip(scene.stages, phase_timesteps(scene, dt).stages)]


def predicted_stage_steps(scene: Scene, dt: float, capped: bool = True) -> list[tuple[str, int]]:
    """(name, steps) each stage is predicted to run: fixed stages their length; a settling stage the
    approach (the first loading stage: approach_steps), the platen's travel through the stage's strain
    increment at its top speed (Walton's strain at PACK_SOLID_FRACTION, PACK_COORDINATION), the servo's
    relaxation to the tolerance (time constant tau = h eps / (1.5 v_max kp): the load law's gain on the
    pack's modulus M = 1.5 sigma / eps), the settle window and the plateau; at most the cap."""
    out, prev, approach = [], 0.0, approach_steps(scene, dt)
    servo = scene.walls.servo
    mat = particle_material(scene)
    h = servo_gap_m(scene)
    for st, (name, n), dt_k in zip(scene.stages, stage_steps(scene, dt), phase_timesteps(scene, dt).stages):
        target = st.target_stress_pa
        if not st.settles:
            out.append((name, n))
        else:
            eps = lambda p: walton_oedometric_strain(p, PACK_SOLID_FRACTION, PACK_COORDINATION,
                                                     mat.youngs_modulus_pa, mat.poissons_ratio, rough=False)
            inc = max(0.0, eps(target) - eps(prev)) if target > prev else 0.0
            v = servo.vel_max_m_s
            tau = h * eps(target) / (1.5 * v * max(servo.kp, 1e-3))
            steps = (approach + (inc * h / v + tau * math.log(1.0 / st.settle_tolerance)) / dt_k
                     + settle_window_steps(scene, st, dt_k) + plateau_steps(scene, st, dt_k))
            out.append((name, min(n, math.ceil(steps)) if capped else math.ceil(steps)))
            approach = 0
        if target is not None:
            prev = target
    if scene.breakage.enabled:   # the crush rounds come on top of each stage (a cap does not bound them)
        out = [(name, n + crush_steps(scene, st, dt)) for st, (name, n) in zip(scene.stages, out)]   # one step: it crushes
    return out


#: crush rounds per loading stage, predicted for the estimate: the median of the 9 loading stages of
#: studies/proppant_crush.toml (1 to 10 rounds; docs/tradeoff.md "Breakage")
CRUSH_ROUNDS_PREDICTED = 6


def crush_rounds_predicted(scene: Scene) -> int:
    """Crush rounds predicted per loading stage: CRUSH_ROUNDS_PREDICTED, at most breakage.max_rounds."""
    return min(CRUSH_ROUNDS_PREDICTED, scene.breakage.max_rounds)


def crush_steps(scene: Scene, stage, dt: float, rounds: int | None = None) -> int:
    """Steps the crush loop adds to a stage (breakage): each round that crushes grows its fragments
    (breakage.fragments.growth_plan for the largest grain) and, in a settling stage, settles again (the
    settle window); `rounds` of them (default CRUSH_ROUNDS_PREDICTED for a stage with a closure stress,
    at most breakage.max_rounds; none without one)."""
    if not scene.breakage.enabled or stage.target_stress_pa is None:
        return 0
    from demdeck.breakage.fragments import growth_plan   # numpy: only for a scene that crushes
    from demdeck.breakage.weibull import layout

    rounds = crush_rounds_predicted(scene) if rounds is None else rounds
    servo = scene.walls.servo
    speed = servo.vel_max_m_s if servo is not None else characteristic_speed(scene)
    grow = growth_plan(max(scene.particles.diameters_m) * layout(scene).growth_ratio, neighbor_skin(scene), speed, dt)
    again = settle_window_steps(scene, stage, dt) if stage.settles else 0
    return rounds * (grow.steps + again)


def approach_steps(scene: Scene, dt: float) -> int:
    """Steps the servo platen takes to compact the inserted grains until the pack jams and the load
    builds: it closes the gap at its top speed until the packing fraction between the walls reaches
    :data:`JAMMING_FRACTION`, less what it travels while the grains grow under it
    (walls.servo.grow_hold_fraction), at the loose phases' step (phase_timesteps). 0 without a servo platen."""
    servo = scene.walls.servo
    if servo is None:
        return 0
    axis = scene_walls(scene).loading_axis
    lo, hi = insertion_box(scene)
    gap = hi[axis] - lo[axis]
    solid = particle_count(scene) * mean_particle_volume(scene) / math.prod(h - l for l, h in zip(lo, hi))
    travel = gap * max(0.0, 1.0 - solid / JAMMING_FRACTION)
    loose = phase_timesteps(scene, dt).loose
    if servo.grow_hold_fraction is not None:   # the scene model allows it with insertion.method "grow" only
        travel = max(0.0, travel - start_steps(scene, dt) * servo.vel_max_m_s * loose)   # travelled while growing
    return math.ceil(travel / (approach_speed(servo) * loose))


def grow_hold_force(scene: Scene, area_m2: float) -> float | None:
    """The servo's target force while the grains grow (walls.servo.grow_hold_fraction of the seating
    stress, as servo_force signs it); None where the platen holds still during the growth."""
    servo = scene.walls.servo
    if servo is None or servo.grow_hold_fraction is None:   # (allowed with insertion.method "grow" only)
        return None
    return servo_force(scene, area_m2, servo.grow_hold_fraction * scene.response.seating_stress_pa)


def approach_speed(servo) -> float:
    """The platen's speed on its approach (walls.servo.approach_vel_max_m_s, else vel_max_m_s)."""
    return servo.approach_vel_max_m_s or servo.vel_max_m_s


def phase_steps(scene: Scene, dt: float) -> tuple[int, int]:
    """(loose, loaded) steps, of the predicted stage lengths (predicted_stage_steps): the growth of
    method "grow", the stages before the first one with a closure stress and that stage's
    approach (:func:`approach_steps`) are loose; the rest of the run holds a jammed, loaded pack, which
    costs several times more per particle-step (more contacts, measured by the cost model, cost.py)."""
    left = approach_steps(scene, dt)
    loose, loaded = start_steps(scene, dt), 0
    started = False
    for stage, (_, n) in zip(scene.stages, predicted_stage_steps(scene, dt)):
        started = started or (scene.walls.servo is not None and stage.target_stress_pa is not None)
        take = n if not started else min(n, left)
        if started:
            left -= take
        loose += take
        loaded += n - take
    return loose, loaded


def predicted_inertial_numbers(scene: Scene, dt: float) -> list[tuple[str, float]]:
    """(stage, I) per loading stage while the pack deforms: the stage's strain increment (Walton's strain
    at PACK_SOLID_FRACTION, PACK_COORDINATION) over the time the platen takes for it (its travel at the top
    speed plus the servo's relaxation to the tolerance, as in predicted_stage_steps; not the held window),
    the largest grain diameter, the scaled density and the stage's closure stress. Density scaling leaves
    that time alone, so I grows as sqrt(density_scaling); a higher servo gain kp shortens the relaxation, so I
    grows with kp too (measured: docs/timestep.md "The servo's gain and the inertial number")."""
    servo = scene.walls.servo
    if servo is None:
        return []
    mat = particle_material(scene)
    d = max(scene.particles.diameters_m)
    h = servo_gap_m(scene)
    v = servo.vel_max_m_s
    eps = lambda p: walton_oedometric_strain(p, PACK_SOLID_FRACTION, PACK_COORDINATION,
                                             mat.youngs_modulus_pa, mat.poissons_ratio, rough=False)
    out, prev = [], 0.0
    for st in scene.stages:
        p = st.target_stress_pa
        if p is None:
            continue
        inc = abs(eps(p) - eps(prev))
        tau = h * eps(p) / (1.5 * v * max(servo.kp, 1e-3))
        moving = inc * h / v + tau * math.log(1.0 / st.settle_tolerance)
        out.append((st.name, inertial_number(inc / moving, d, mat.density_kg_m3, p)))
        prev = p
    return out


def neighbor_skin(scene: Scene) -> float:
    """Neighbour-list skin: half the smallest radius (short lists, rebuilds every few hundred steps)."""
    return 0.25 * smallest_diameter(scene)


def _loads_a_pack(scene: Scene) -> bool:
    """A servo compresses many grains: contacts last and coordination reaches 4 and more."""
    loaded = any(s.target_stress_pa is not None for s in scene.stages)
    return loaded and particle_count(scene) > 8


# ---------------------------------------------------------------- the loaded contact's stable step
#: The pack's fastest critical mode against the closed-form contact below, both measured on the linearised
#: contact network of 20/40 packs (285 grains, 2000-10,000 psi; docs/timestep.md, bench/timestep/measure.py):
#: the critical modes turn at 3.03-3.08 (resin-coated, silica) and 3.18-3.42 (ceramic) times the contact
#: frequency sqrt(k_n/m*) of the closed form, with 2.9-3.2 times the contact's damping ratio (a grain rattles in
#: the dashpots of all its contacts at once). The frequency factor is the largest measured, not a middle one: a
#: first fit of 3.2 left ceramic at 2000-4000 psi 2-6 % over its critical step, and the monodisperse 0.3 and 0.4
#: mm silica sand of the demo sweep (2094 and 884 grains) crept at 6000 psi at 0.2 T_R, 0.985 of that fit's
#: 0.203 T_R, and settled at 0.18 and 0.175 (docs/timestep.md "Monodisperse packs"): 3.45 puts them at 0.189.
PACK_FREQUENCY_FACTOR = 3.45
PACK_DAMPING_FACTOR = 3.1
#: A drifting stage (products.response.stage_creep) names the time step as its likely cause above this fraction of the
#: loaded pack's stable step (the limit errs short by 2 % on the pack it was measured on; packs vary)
TIMESTEP_SUSPECT_FRACTION = 0.8


def loaded_step_limit(scene: Scene) -> dict | None:
    """The largest stable step of the scene's loaded pack, or None without a closure stress.

    The stiffest contact the scene reaches: the top closure stress carried by the smallest grains
    (mean_contact_force at PACK_SOLID_FRACTION and PACK_COORDINATION), as a grain-grain pair (R* = d/4,
    m* = m/2, Y* of two grains) and against a platen (R* = d/2, m* = m, Y* with wall_material's moduli);
    the faster of the two sets omega_c, the restitution sets zeta_c (damping_ratio). The pack's critical
    mode runs PACK_FREQUENCY_FACTOR faster with PACK_DAMPING_FACTOR more damping, so the stable step is
    verlet_damped_limit(PACK_FREQUENCY_FACTOR omega_c, PACK_DAMPING_FACTOR zeta_c). omega_c T_R grows as
    (sigma / E)^(1/6) and does not depend on the grain size: coarse and fine grains get the same fraction
    of T_R; softer grains and higher stress a smaller one."""
    stresses = [s.target_stress_pa for s in scene.stages if s.target_stress_pa is not None]
    return stable_step_at(scene, max(stresses)) if stresses else None


def stable_step_at(scene: Scene, stress_pa: float) -> dict:
    """The loaded pack's stable step at `stress_pa` (loaded_step_limit's closed form at that stress)."""
    mat, wall = particle_material(scene), wall_material(scene)
    d = smallest_diameter(scene)
    m = sphere_mass(d, mat.density_kg_m3)
    force = mean_contact_force(stress_pa, d)
    e, nu = mat.youngs_modulus_pa, mat.poissons_ratio
    pair = hertz_loaded_contact(force, d / 4, m / 2, effective_modulus(e, nu, e, nu))
    platen = hertz_loaded_contact(force, d / 2, m, effective_modulus(e, nu, wall.youngs_modulus_pa,
                                                                      wall.poissons_ratio))
    omega = max(pair["omega_rad_s"], platen["omega_rad_s"])
    zeta = damping_ratio(mat.restitution)
    dt = verlet_damped_limit(PACK_FREQUENCY_FACTOR * omega, PACK_DAMPING_FACTOR * zeta)
    return {"stress_pa": stress_pa, "pair": pair, "platen": platen, "omega_rad_s": omega, "zeta": zeta,
            "dt_s": dt}


# ---------------------------------------------------------------- a time step per phase
#: a phase's step keeps the servo's fastest platen (walls.servo vel_max_m_s, approach_vel_max_m_s) at most at
#: this fraction of its limit skin / (2 dt) (physics.servo_speed_limit): demdeck's choice of margin
PHASE_SERVO_MARGIN = 0.9


@dataclass(frozen=True)
class PhaseTimesteps:
    """The time steps of a deck (timestep.per_phase; all the scene's one step without it). `loose`: the
    growth and relaxation, the stages before the first closure stress and the first loading stage's
    approach, until the force on the platen first reaches `seat_fraction` of that stage's target (None: no
    switch within the stage); `stages`: each stage's step after that (a stage without a closure stress
    after a loading one keeps the step of the last one before it)."""

    loose: float
    stages: tuple[float, ...]
    seat_fraction: float | None

    @property
    def varies(self) -> bool:
        return len({self.loose, *self.stages}) > 1

    def by_phase(self, names: list[str]) -> dict[str, float]:
        """{"loose": dt, stage name: dt, ...} where the steps vary (the manifest's phase_dt_s), else {}."""
        return {"loose": self.loose, **dict(zip(names, self.stages))} if self.varies else {}


def phase_timesteps(scene: Scene, dt: float) -> PhaseTimesteps:
    """The deck's time steps for the scene's step `dt` (that of its top closure stress).

    With timestep.per_phase, each phase runs at the same fraction of its own stable step as `dt` is of the
    top stage's: dt x stable_step_at(sigma) / stable_step_at(sigma_top), sigma a loading stage's closure
    stress, or the seating stress (response.seating_stress_pa, at most the first target) for the loose phases,
    whose pack carries at most that (the servo holds the growing grains below it, the approach ends there).
    The step grows about as sigma^(-1/6) (loaded_step_limit). A scene that crushes keeps one step
    (per_phase_warnings says why). Each is capped by the rules the scene's own
    step is checked against (stability_problems): DENSE_PACK_MAX_FRACTION of the Rayleigh time,
    MIN_STEPS_PER_CONTACT steps per Hertz contact, and PHASE_SERVO_MARGIN of the servo's speed limit; never
    below `dt`. Measured before it was built: bench/phase_timestep.py, BENCHMARKS "a time step per phase"."""
    n = len(scene.stages)
    stresses = [s.target_stress_pa for s in scene.stages]
    loaded = [p for p in stresses if p is not None]
    servo = scene.walls.servo
    if not scene.timestep.per_phase or scene.breakage.enabled or not loaded or servo is None:
        return PhaseTimesteps(dt, (dt,) * n, None)
    tr = timestep(scene)[1]
    th = hertz_time(scene)[0]
    fastest = max(v for v in (servo.vel_max_m_s, servo.approach_vel_max_m_s) if v is not None)
    cap = max(dt, min(DENSE_PACK_MAX_FRACTION * tr, th / MIN_STEPS_PER_CONTACT,
                      PHASE_SERVO_MARGIN * neighbor_skin(scene) / (2.0 * fastest)))
    top = stable_step_at(scene, max(loaded))["dt_s"]

    def at(stress_pa: float) -> float:
        return min(cap, max(dt, dt * stable_step_at(scene, stress_pa)["dt_s"] / top))

    seat = min(scene.response.seating_stress_pa, loaded[0])
    loose, out, current = at(seat), [], None
    for p in stresses:
        if p is not None:
            current = at(p)
        out.append(loose if current is None else current)
    return PhaseTimesteps(loose, tuple(out), seat / loaded[0] if seat < loaded[0] else None)


def stability_problems(scene: Scene) -> list[str]:
    """Reasons a scene cannot run stably, found from closed forms before any engine starts."""
    problems = []
    dt, tr = timestep(scene)
    th, v = hertz_time(scene)
    broken = timestep_violations(dt, tr, th, _loads_a_pack(scene))
    if "rayleigh" in broken:
        problems.append(f"timestep.dt_s ({dt:.3g} s) must be at most the Rayleigh time T_R = {tr:.3g} s "
                        f"of the smallest grain (rayleigh_fraction at most 1); beyond it no run is stable")
    if "dense_pack" in broken:
        problems.append(f"timestep: dt = {dt / tr:.3g} T_R is too long for a loaded, dense pack: allowed at "
                        f"most {DENSE_PACK_MAX_FRACTION:g} T_R (rayleigh_fraction; the proppant scene blew up "
                        f"at 0.8 T_R and was 5 % off at 0.4 T_R, docs/tradeoff.md)")
    if "contact" in broken:
        problems.append(f"timestep: dt = {dt:.3g} s resolves a Hertz contact at {v:.3g} m/s "
                        f"({th:.3g} s) in only {th / dt:.1f} steps; allowed: at least "
                        f"{MIN_STEPS_PER_CONTACT:g} (lower rayleigh_fraction to at most "
                        f"{th / MIN_STEPS_PER_CONTACT / tr:.3g})")
    ins = scene.insertion
    if ins.method == "grow" and not ins.grow_to_fraction < GROW_MAX_FRACTION:
        problems.append(f"insertion.grow_to_fraction {ins.grow_to_fraction:g} overshoots: growth must stop "
                        f"below jamming, so it is allowed above volume_fraction ({ins.volume_fraction:g}) "
                        f"and below {GROW_MAX_FRACTION:g} (the servo-loaded pack jams at 0.53; growing "
                        f"further pre-stresses it, docs/engines.md section 7)")
    # density scaling trades inertia for a longer step: refuse it where the pack would leave the
    # quasi-static regime (unscaled scenes keep their real inertia and are not refused on I)
    if (scene.material.density_scaling > 1.0 and scene.walls.servo is not None
            and any(s.target_stress_pa is not None for s in scene.stages)):
        for name, inum in predicted_inertial_numbers(scene, dt):
            if inum > INERTIAL_NUMBER_LIMIT:
                problems.append(f"stage '{name}': predicted inertial number I = {inum:.3g} is above the "
                                f"quasi-static limit {INERTIAL_NUMBER_LIMIT:g} (GDR MiDi 2004): lower "
                                f"material.density_scaling ({scene.material.density_scaling:g}), "
                                f"walls.servo.kp ({scene.walls.servo.kp:g}) or walls.servo.vel_max_m_s")
                break
    servo = scene.walls.servo
    if servo is not None:
        limit = servo_speed_limit(neighbor_skin(scene), dt)
        for key, v in (("vel_max_m_s", servo.vel_max_m_s), ("approach_vel_max_m_s", servo.approach_vel_max_m_s)):
            if v is not None and v >= limit:
                problems.append(f"walls.servo.{key} ({v:g}) must be below "
                                f"skin/(2 dt) = {limit:.3g} m/s for this time step")
    loaded = loaded_step_limit(scene) if _loads_a_pack(scene) else None
    if loaded is not None and "rayleigh" not in broken and dt > loaded["dt_s"]:
        key = ("timestep.dt_s" if scene.timestep.dt_s is not None
               else f"timestep.rayleigh_fraction ({scene.timestep.rayleigh_fraction:g})")
        pair = loaded["pair"]
        problems.append(f"{key} gives dt = {dt:.3g} s = {dt / tr:.3g} T_R, past the loaded pack's stable step "
                        f"{loaded['dt_s']:.3g} s = {loaded['dt_s'] / tr:.3g} T_R: at "
                        f"{psi_text(loaded['stress_pa'] / PSI_PA)} the smallest grains' contacts stiffen to "
                        f"k_n = {pair['stiffness_n_m']:.3g} N/m (omega = {loaded['omega_rad_s']:.3g} rad/s), and "
                        f"the pack's fastest modes ({PACK_FREQUENCY_FACTOR:g} omega, damping ratio "
                        f"{PACK_DAMPING_FACTOR * loaded['zeta']:.3g} from restitution "
                        f"{particle_material(scene).restitution:g}) grow under a longer step, so the pack creeps "
                        f"at constant stress instead of settling (docs/timestep.md); allowed: rayleigh_fraction "
                        f"at most {loaded['dt_s'] / tr:.3g}")
    return problems


_PSI_NAME = None


def stage_target_warnings(scene: Scene) -> list[str]:
    """Stages named for a pressure in psi ("psi2000", "load_2000psi") whose servo target is not that many
    psi - most often a psi number written into `closure_stress_pa`. Warnings only: the scene stays valid."""
    import re

    from demdeck.scene.model import PSI_PA

    global _PSI_NAME
    if _PSI_NAME is None:
        _PSI_NAME = re.compile(r"(?i)(?:^|[^a-z])psi_?(\d+(?:\.\d+)?)(?![\d.])|(?<![\d.])(\d+(?:\.\d+)?)_?psi(?![a-z])")
    out = []
    for st in scene.stages:
        m = _PSI_NAME.search(st.name)
        if m is None:
            continue
        named = float(m.group(1) or m.group(2))
        target = st.target_stress_pa
        if target is None:
            out.append(f"stage '{st.name}' is named for {named:g} psi but has no closure stress "
                       f"(closure_stress_psi = {named:g} would set one)")
        elif abs(target / PSI_PA - named) > 0.005 * max(named, 1e-300):
            key = "closure_stress_pa" if st.closure_stress_pa is not None else "closure_stress_psi"
            out.append(f"stage '{st.name}' is named for {named:g} psi but its target is {target:.4g} Pa "
                       f"= {psi_text(target / PSI_PA)} (from {key}; closure_stress_pa is in Pa, "
                       f"closure_stress_psi = {named:g} would give {named * PSI_PA:.4g} Pa)")
    return out


def density_scaling_warnings(scene: Scene) -> list[str]:
    """Density scaling on a servo-loaded scene: the response table's strain is measured from the jammed gap,
    taken while the platen still crosses loose grains at its top speed, so its origin moves with the grains'
    inertia (docs/tradeoff.md "Density scaling", three seeds of the proppant scene). A warning only."""
    ds = scene.material.density_scaling
    if ds == 1.0 or scene.walls.servo is None or not any(s.target_stress_pa is not None for s in scene.stages):
        return []
    return [f"material.density_scaling = {ds:g}: the strain since jamming is measured from a gap taken in the "
            f"platen's approach, which rises with the grains' inertia (the proppant scene at 2: +19 % strain at "
            f"2000 psi, while held stress, gaps and porosity stayed within their seed scatter; docs/tradeoff.md "
            f"\"Density scaling\"): compare strains only between runs at the same density scaling"]


def seating_stress_warnings(scene: Scene) -> list[str]:
    """A staircase whose first loading stage targets less than the seating stress (response.seating_stress_pa,
    the strain's origin): that stage never seats the pack. A warning only."""
    targets = [(s.name, s.target_stress_pa) for s in scene.stages if s.target_stress_pa is not None]
    seat = scene.response.seating_stress_pa
    if scene.walls.servo is None or not targets or targets[0][1] >= seat:
        return []
    name, first = targets[0]
    return [f"stage '{name}' targets {psi_text(first / PSI_PA)}, below the seating stress "
            f"{psi_text(seat / PSI_PA)} ({seat:.4g} Pa, response.seating_stress_pa) where strain starts: its "
            f"strain is measured from a later stage's seating (negative) or blank; set "
            f"response.seating_stress_pa at most {first:.4g} Pa to start the strain in it"]


def per_phase_warnings(scene: Scene) -> list[str]:
    """timestep.per_phase in a scene that crushes: it runs at one step (phase_timesteps)."""
    if not (scene.timestep.per_phase and scene.breakage.enabled):
        return []
    return ["timestep.per_phase is set, but a scene with breakage.enabled runs the whole deck at its one time step "
            "(dt): its crush rounds grow their fragments on it, and a crushing pack tried with a step per phase "
            "made 2.3x the fines at 6000 psi (tests/data/crush_pack.toml, one seed, not yet understood: "
            "docs/time_to_answer.md); set timestep.per_phase = false to silence this"]


def scene_warnings(scene: Scene) -> list[str]:
    """What a valid scene should hear before it runs: stage names that promise another psi target, density
    scaling that moves the strain's origin, a first target below the seating stress, a time step per phase
    that a crushing scene does not take."""
    return (stage_target_warnings(scene) + density_scaling_warnings(scene) + seating_stress_warnings(scene)
            + per_phase_warnings(scene))
