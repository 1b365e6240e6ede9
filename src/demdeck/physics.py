"""Closed forms only: Rayleigh and Hertz times, overlaps, particle counts, cost and stability limits.

Sources: Rayleigh time as in the seed lecture (and EDEM's manual); Hertz impact from Johnson (1985),
"Contact Mechanics", sec. 11.4, with the 2.8683 constant of the exact integral; the spring-dashpot
oscillator from the seed's hand calculation; LIGGGHTS' effective moduli from its hertz/history source
(ENGINES.md).
"""

from __future__ import annotations

import math

from demdeck.scene.materials import PLATEN_STEEL, Material, proppant
from demdeck.scene.model import AXES, Scene


def rayleigh_time(radius_m: float, density: float, youngs: float, poisson: float) -> float:
    """T_R = pi R sqrt(rho/G) / (0.1631 nu + 0.8766), G = E / (2 (1 + nu))."""
    g = youngs / (2.0 * (1.0 + poisson))
    return math.pi * radius_m * math.sqrt(density / g) / (0.1631 * poisson + 0.8766)


def effective_modulus(e1: float, nu1: float, e2: float | None = None, nu2: float | None = None) -> float:
    """Y* = 1/((1-nu1^2)/E1 + (1-nu2^2)/E2); e2=None means a rigid partner."""
    inv = (1.0 - nu1 ** 2) / e1
    if e2 is not None:
        inv += (1.0 - nu2 ** 2) / e2
    return 1.0 / inv


def hertz_impact(m_eff: float, r_eff: float, y_eff: float, v: float) -> dict[str, float]:
    """Elastic Hertz impact at relative normal speed v: max overlap, max force, contact duration."""
    delta = (15.0 * m_eff * v ** 2 / (16.0 * y_eff * math.sqrt(r_eff))) ** 0.4
    fmax = 4.0 / 3.0 * y_eff * math.sqrt(r_eff) * delta ** 1.5
    tc = 2.8683 * (m_eff ** 2 / (r_eff * y_eff ** 2 * v)) ** 0.2
    return {"max_overlap_m": delta, "max_force_n": fmax, "contact_time_s": tc}


def spring_dashpot(k: float, gamma: float, m_eff: float) -> dict[str, float]:
    """Linear spring-dashpot: zeta = gamma/(2 sqrt(k m)), e = exp(-pi zeta/sqrt(1-zeta^2)), t_c."""
    w0 = math.sqrt(k / m_eff)
    zeta = gamma / (2.0 * math.sqrt(k * m_eff))
    if zeta >= 1.0:
        return {"zeta": zeta, "restitution": 0.0, "contact_time_s": math.inf}
    root = math.sqrt(1.0 - zeta ** 2)
    return {"zeta": zeta, "restitution": math.exp(-math.pi * zeta / root), "contact_time_s": math.pi / (w0 * root)}


def sphere_mass(diameter: float, density: float) -> float:
    return density * math.pi / 6.0 * diameter ** 3


#: Packing fraction at which grains pushed by a servo platen jam and the load builds: on the proppant
#: scene (inserted at 0.35) the platen stress passed 5 % of its 2000 psi target at 0.53 (0.554 once held).
JAMMING_FRACTION = 0.53


def particle_material(scene: Scene) -> Material:
    base = proppant(scene.material.proppant)
    m = scene.material
    return Material(
        base.name, (m.youngs_modulus_pa or base.youngs_modulus_pa) / m.softening,
        base.poissons_ratio if m.poissons_ratio is None else m.poissons_ratio,
        m.density_kg_m3 or base.density_kg_m3,
        m.restitution if m.restitution is not None else base.restitution,
        m.friction if m.friction is not None else base.friction, base.source,
    )


def wall_material(scene: Scene) -> Material:
    """The platen steel, softened by the same factor so the stiffness ratio to the grains is kept."""
    p = particle_material(scene)
    s = scene.material.softening
    e = scene.material.wall_youngs_modulus_pa or PLATEN_STEEL.youngs_modulus_pa
    return Material(PLATEN_STEEL.name, e / s, PLATEN_STEEL.poissons_ratio,
                    PLATEN_STEEL.density_kg_m3, p.restitution, p.friction, PLATEN_STEEL.source)


def insertion_box(scene: Scene) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The insertion box: given, or the domain shrunk to the walls that bound it on each axis."""
    ins = scene.insertion
    if ins.lo_m is not None:
        return tuple(ins.lo_m), tuple(ins.hi_m)
    lo, hi = list(scene.domain.lo_m), list(scene.domain.hi_m)
    bounds = [(p.axis, p.position_m) for p in scene.walls.planes]
    bounds += [(m.axis, m.position_m) for m in scene.walls.meshes if m.position_m is not None]
    centre = [(a + b) / 2 for a, b in zip(lo, hi)]
    for axis, pos in bounds:
        i = AXES.index(axis)
        if pos <= centre[i]:
            lo[i] = max(lo[i], pos)
        else:
            hi[i] = min(hi[i], pos)
    return tuple(lo), tuple(hi)


def mean_particle_volume(scene: Scene) -> float:
    """Mean sphere volume of the mass-fraction distribution (number-weighted)."""
    p = scene.particles
    vols = [math.pi / 6 * d ** 3 for d in p.diameters_m]
    # mass fraction f_i -> number fraction proportional to f_i / V_i (equal densities)
    n = [f / v for f, v in zip(p.mass_fractions, vols)]
    return sum(n_i * v for n_i, v in zip(n, vols)) / sum(n)


def smallest_diameter(scene: Scene) -> float:
    placed = scene.insertion.particles or []
    return min([*scene.particles.diameters_m, *(p.diameter_m for p in placed)])


def particle_count(scene: Scene) -> int:
    ins = scene.insertion
    if ins.particles is not None:
        return len(ins.particles)
    if ins.count is not None:
        return ins.count
    lo, hi = insertion_box(scene)
    vol = math.prod(h - l for l, h in zip(lo, hi))
    return int(ins.volume_fraction * vol / mean_particle_volume(scene))


def characteristic_speed(scene: Scene) -> float:
    """Impact speed that sets the Hertz contact time: the servo's top speed, or a fall over the box."""
    speeds = [scene.contact.characteristic_velocity_m_s]
    for p in scene.insertion.particles or []:
        speeds.append(math.sqrt(sum(v * v for v in p.velocity_m_s)))
    if scene.walls.servo is not None:
        speeds.append(scene.walls.servo.vel_max_m_s)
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
    d = smallest_diameter(scene)
    m = sphere_mass(d, mat.density_kg_m3)
    y = effective_modulus(mat.youngs_modulus_pa, mat.poissons_ratio, mat.youngs_modulus_pa, mat.poissons_ratio)
    v = characteristic_speed(scene)
    return hertz_impact(m / 2, d / 4, y, v)["contact_time_s"], v


def servo_force(scene: Scene, area_m2: float, stress_pa: float | None) -> float | None:
    """The servo's target force (LIGGGHTS' target_val): direction x closure stress x plate area;
    negative moves the plate toward -axis. None for a stage without a closure stress."""
    if stress_pa is None:
        return None
    return scene.walls.servo.direction * stress_pa * area_m2


def stage_windows(scene: Scene, dt: float) -> list[dict]:
    """Each stage's steps and its step window (first_step, last_step] as both decks run them."""
    out, step = [], 0
    for st, (name, n) in zip(scene.stages, stage_steps(scene, dt)):
        out.append(dict(name=name, steps=n, first_step=step, last_step=step + n,
                        target_stress_pa=st.target_stress_pa))
        step += n
    return out


def stage_steps(scene: Scene, dt: float) -> list[tuple[str, int]]:
    return [(s.name, s.steps if s.steps is not None else max(1, round(s.duration_s / dt)))
            for s in scene.stages]


def approach_steps(scene: Scene, dt: float) -> int:
    """Steps the servo platen takes to compact the inserted grains until the pack jams and the load
    builds: it closes the gap at its top speed until the packing fraction between the walls reaches
    :data:`JAMMING_FRACTION`. 0 without a servo platen."""
    servo = scene.walls.servo
    if servo is None:
        return 0
    axis = AXES.index(next(m.axis for m in scene.walls.meshes if m.name == servo.mesh))
    lo, hi = insertion_box(scene)
    gap = hi[axis] - lo[axis]
    solid = particle_count(scene) * mean_particle_volume(scene) / math.prod(h - l for l, h in zip(lo, hi))
    travel = gap * max(0.0, 1.0 - solid / JAMMING_FRACTION)
    return math.ceil(travel / (servo.vel_max_m_s * dt))


def phase_steps(scene: Scene, dt: float) -> tuple[int, int]:
    """(loose, loaded) steps: the stages before the first one with a closure stress and that stage's
    approach (:func:`approach_steps`) are loose; the rest of the run holds a jammed, loaded pack, which
    costs several times more per particle-step (more contacts, measured by the cost model, cost.py)."""
    left = approach_steps(scene, dt)
    loose = loaded = 0
    started = False
    for stage, (_, n) in zip(scene.stages, stage_steps(scene, dt)):
        started = started or (scene.walls.servo is not None and stage.target_stress_pa is not None)
        take = n if not started else min(n, left)
        if started:
            left -= take
        loose += take
        loaded += n - take
    return loose, loaded


def neighbor_skin(scene: Scene) -> float:
    """Neighbour-list skin: half the smallest radius (short lists, rebuilds every few hundred steps)."""
    return 0.25 * smallest_diameter(scene)


#: Fewest time steps per Hertz contact that still integrate a collision (ENGINES.md: 6-10 is the
#: accepted floor; below about 3 the velocity-Verlet scheme blows up).
MIN_STEPS_PER_CONTACT = 6.0
#: Longest stable step for packs with many lasting contacts (coordination >= 4): EDEM's guidance is
#: 0.2-0.4 T_R; demdeck's proppant scene blew up at 0.8 T_R (docs/tradeoff.md).
DENSE_PACK_MAX_FRACTION = 0.5


def _loads_a_pack(scene: Scene) -> bool:
    """A servo compresses many grains: contacts last and coordination reaches 4 and more."""
    loaded = any(s.target_stress_pa is not None for s in scene.stages)
    return loaded and particle_count(scene) > 8


def stability_problems(scene: Scene) -> list[str]:
    """Reasons a scene cannot run stably, found from closed forms before any engine starts."""
    problems = []
    dt, tr = timestep(scene)
    if dt > tr:
        problems.append(f"timestep.dt_s ({dt:.3g} s) must be at most the Rayleigh time T_R = {tr:.3g} s "
                        f"of the smallest grain (rayleigh_fraction at most 1); beyond it no run is stable")
    if dt > DENSE_PACK_MAX_FRACTION * tr and _loads_a_pack(scene):
        problems.append(f"timestep: dt = {dt / tr:.3g} T_R is too long for a loaded, dense pack: allowed at "
                        f"most {DENSE_PACK_MAX_FRACTION:g} T_R (rayleigh_fraction; the proppant scene blew up "
                        f"at 0.8 T_R and was 5 % off at 0.4 T_R, docs/tradeoff.md)")
    th, v = hertz_time(scene)
    if th / dt < MIN_STEPS_PER_CONTACT:
        problems.append(f"timestep: dt = {dt:.3g} s resolves a Hertz contact at {v:.3g} m/s "
                        f"({th:.3g} s) in only {th / dt:.1f} steps; allowed: at least "
                        f"{MIN_STEPS_PER_CONTACT:g} (lower rayleigh_fraction to at most "
                        f"{th / MIN_STEPS_PER_CONTACT / tr:.3g})")
    servo = scene.walls.servo
    if servo is not None:
        limit = neighbor_skin(scene) / (2 * dt)
        if servo.vel_max_m_s >= limit:
            problems.append(f"walls.servo.vel_max_m_s ({servo.vel_max_m_s:g}) must be below "
                            f"skin/(2 dt) = {limit:.3g} m/s for this time step")
    return problems
