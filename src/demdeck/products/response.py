"""The pack's response per loading stage: `response.csv` / `response.parquet` in every run directory.

One row per loading stage (a stage with a closure stress), measured at the stage's last step from the
particle and contact dumps the deck writes there (outputs.json `stage_dumps`) and from the stress table
(tables.py). Columns, SI units in the names, in :data:`RESPONSE_SCHEMA`. Closed forms (Kozeny-Carman,
darcy, pack width, conductivity, Walton's effective medium, the sphere-in-box volume) live in
physics.py; this module assembles them. It is also the one implementation of the cell's geometry,
its jammed gap, the platen strain and the packing fraction that the report and the trade-off study use:

- :func:`cell_geometry` - loading axis, servo and fixed platen, platen area, lateral bounds;
- :func:`platen_gaps` - the platen gap (and averaged platen stress) at every output step of a run;
- :func:`jammed_gap_m` - the gap where the averaged platen stress first reaches the scene's seating stress
  (response.seating_stress_pa, an absolute stress: scene/model.py DEFAULT_SEATING_STRESS_PA; interpolated
  between output steps);
- :func:`platen_strain` - (jammed gap - gap) / jammed gap;
- :func:`core_box` - the box the core quantities are measured in, at least :data:`CORE_MIN_DIAMETERS`
  largest grain diameters across on every axis, or none (the response then falls back on the whole cell);
- :func:`stage_creep` - how far the platen went on compacting the pack at held stress (a stage drifting on
  is ``unstable``);
- :func:`grain_volume_m3` and :func:`pack_solid_fraction` - grain volume over platen area x gap;
- :func:`platen_embedment` - how deep the grains touching a platen sink into it (its share of the Hertz
  overlap), subtracted from the pack width.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd

from demdeck import physics, runplan
from demdeck.breakage.iso import with_lumped
from demdeck.rundir.handle import RunDir, run_dir_of
from demdeck.rundir.manifest import Manifest
from demdeck.errors import ParseError
from demdeck.fsutil import atomic_write
from demdeck.scene.model import AXES, PSI_PA, Scene
from demdeck.scene.walls import Wall, scene_walls
from demdeck.units import psi_text
from demdeck.scene.sieves import mass_median_diameter_m, sauter_diameter_m
from demdeck.rundir.names import BREAKAGE_CSV, BREAKAGE_JSON, RESPONSE_CSV
from demdeck.rundir.result import InsertionNote, ResponseNote, write_insertion, write_response_note

__all__ = ["RESPONSE_SCHEMA", "CORE_MARGIN_DIAMETERS", "CORE_MIN_DIAMETERS", "RATTLER_CONTACTS",
           "CellGeometry", "cell_geometry", "platen_gaps", "jammed_gap_m", "platen_strain", "grain_volume_m3",
           "pack_solid_fraction", "pack_areal_concentration_kg_m2", "platen_embedment", "core_box", "core_sides_diameters",
           "core_too_small_sentence", "stage_pack", "pore_scale",
           "PORE_SCALE_RESOLUTION", "predicted_pore_seconds", "response_table", "write_response", "unsettled_stages",
           "stage_creep", "unstable_stages", "run_creep", "last_crush_steps", "crush_unfinished", "fines_resolution",
           "fines_so_far"]

#: the core box stays this many largest grain diameters away from every wall and platen
CORE_MARGIN_DIAMETERS = 2.0
#: ...and must be at least this many largest grain diameters across on every axis (along a periodic axis:
#: the simulation box), or the stage has no core box: a box one or two grains across holds a handful of
#: grains and its porosity is noise (the issue-14 crush test pack's was one grain across); below it the
#: core columns are blank and permeability and conductivity use the whole cell (flow_basis "pack")
CORE_MIN_DIAMETERS = 4.0
#: grains with fewer contacts than this are rattlers (carry no load), left out of the coordination number
RATTLER_CONTACTS = 2
#: voxels per Sauter diameter of the response's pore-scale solve (response.permeability = "pore_scale"):
#: docs/permeability.md's convergence table on a dense random pack puts 10 within 5 % of the 16-voxel value
#: (12: 3.6 %, 8: 10 %) at a third of 12's CPU seconds
PORE_SCALE_RESOLUTION = 10.0

RESPONSE_SCHEMA: dict[str, str] = {
    "stage": "Loading stage name (a stage with a closure stress), in run order.",
    "step": "The stage's last step, where the pack was dumped.",
    "closure_stress_pa": "The stage's servo target, Pa.",
    "closure_stress_psi": "The same in psi.",
    "held_stress_pa": "Plateau mean of the servo platen's every-step averaged normal stress, Pa "
                      "(tables.plateaus).",
    "settled": "True when the servo came within tolerance of the target before the stage ended "
               "(tables.plateaus settled_step >= 0) and, for a settling stage (until = \"settled\"), the "
               "deck found it settled before the stage's cap; a row with settled false is not an answer.",
    "particles": "Grains in the pack (the particle dump at the stage's last step).",
    "gap_m": "Distance between the two platens along the loading axis at the stage's last step, m (servo "
             "position from the averages file, interval mean at the last output step <= the stage's end).",
    "solid_fraction": "Grain volume over the cell between the platens (platen area x gap).",
    "porosity": "1 - solid_fraction.",
    "solid_fraction_core": "Grain volume inside the core box (CORE_MARGIN_DIAMETERS largest diameters from "
                           "every wall and platen; the whole box along periodic axes), spheres clipped "
                           "exactly at its faces, over the box volume; blank (NaN) where the core box would "
                           "be less than CORE_MIN_DIAMETERS largest diameters across on some axis "
                           "(core_size_diameters).",
    "porosity_core": "1 - solid_fraction_core (blank as it).",
    "void_ratio": "porosity_core / (1 - porosity_core) (blank as it).",
    "core_size_diameters": "The core box's narrowest side (along a periodic axis: the simulation box) in "
                           "largest grain diameters of the stage's grains, measured before the minimum is "
                           "applied (negative where the margins overlap); below CORE_MIN_DIAMETERS (4) there "
                           "is no core box: the core columns are blank and flow_basis is \"pack\".",
    "flow_basis": "What permeability_m2, pack_width_m and conductivity_md_ft (and the EMT columns) are "
                  "computed from: \"core\" (porosity_core, the core box's Sauter diameter, "
                  "solid_fraction_core) or \"pack\" (the whole cell's porosity and solid_fraction, the "
                  "Sauter diameter of every grain in the cell): where the core box is too small, or where "
                  "the scene asks for it ([response] flow_basis = \"pack\", as the lab's conductivity "
                  "protocol does: the lab's flow passes every layer between the faces). A pack value "
                  "includes the looser layers along the platens and walls. One basis for every stage "
                  "of a run: \"pack\" throughout when the core box is too small at any stage (the most "
                  "compacted one), so that the stages compare.",
    "seating_stress_pa": "The scene's response.seating_stress_pa (default 200 psi = 1.379 MPa, demdeck's "
                         "choice: scene/model.py DEFAULT_SEATING_STRESS_PA): the absolute averaged platen "
                         "stress at which the pack counts as seated, the origin of strain and of the EMT "
                         "strains, the same whatever stress the staircase starts at, Pa.",
    "strain": "Platen strain since the pack was seated: (jammed gap - gap) / jammed gap (seating_stress_pa); "
              "NaN where the platen never reached the seating stress.",
    "strain_increment": "strain minus the previous loading stage's strain (the first: strain itself).",
    "jammed_gap_m": "The gap where the averaged platen stress first reached seating_stress_pa "
                    "after radius growth (insertion method \"grow\"), m: "
                    "linear in the stress between the two output steps around it. Taken while the platen "
                    "still crosses loose grains at its top speed (not quasi-static), so it moves with the "
                    "approach: vel_max and density scaling (docs/tradeoff.md \"Density scaling\").",
    "coordination_number": "Mean contacts per grain over grains with at least RATTLER_CONTACTS contacts; "
                           "grain-grain contacts (centre distance < r_i + r_j) and grain-wall contacts "
                           "(distance to a platen or side plane < r) both count.",
    "rattler_fraction": "Fraction of grains with fewer than RATTLER_CONTACTS contacts.",
    "d50_m": "Mass median diameter of the grains, m (the smallest diameter at which the cumulative mass "
             "fraction, smallest first, reaches 0.5).",
    "sauter_diameter_m": "Sauter mean diameter of the grains in the core box, fines included: sum f d^3 / "
                         "sum f d^2 with f each grain's volume fraction inside the box (spheres clipped at its "
                         "faces, as solid_fraction_core), m; where flow_basis is \"pack\": of every grain in "
                         "the cell (f = 1).",
    "permeability_m2": "Kozeny-Carman k = d_s^2 n^3 / (180 (1 - n)^2), d_s = sauter_diameter_m, "
                       "n = porosity_core (flow_basis \"core\") or porosity (\"pack\"), m^2 (Carman, P.C. "
                       "(1937) \"Fluid flow through granular beds\", "
                       "Trans. Inst. Chem. Eng. 15:150-166). Its derivation (a hydraulic-radius model of pore "
                       "channels, one specific surface 6/d_s) assumes unconsolidated, roughly isometric grains "
                       "of a narrow size range, the beds Carman fitted its constant on; demdeck checks it on a "
                       "random pack of equal spheres at porosity 0.40 (docs/permeability.md: the pore-scale "
                       "solve within 1.0-1.2 of it). Not valid for a very wide size distribution with fines "
                       "filling the pores between larger grains (a crushed pack): d_s then weighs the fines' "
                       "surface, but where they sit (in throats or in pore bodies) sets the flow, which one "
                       "mean diameter cannot see; permeability_pore_m2 can (docs/permeability.md, "
                       "\"Kozeny-Carman's range\").",
    "permeability_darcy": "permeability_m2 / 9.869233e-13.",
    "permeability_pore_m2": "With response.permeability = \"pore_scale\": the core box's own permeability (the "
                            "whole cell's where flow_basis is \"pack\") from a "
                            "lattice-Boltzmann Stokes solve on its voxel image (products/permeability.py, "
                            "PORE_SCALE_RESOLUTION voxels per Sauter diameter, every grain in the box, fines "
                            "included), flow along the first axis across the loading axis (along the fracture; "
                            "x for a pack loaded along z), closed faces free-slip, periodic axes periodic, m^2; "
                            "blank (NaN) with the default \"kozeny_carman\" or when the solve did not converge.",
    "conductivity_pore_md_ft": "permeability_pore_m2 [mD] x pack_width_m [ft] (the width of conductivity_md_ft); "
                               "blank as permeability_pore_m2.",
    "beta_1_per_m": "Forchheimer coefficient from permeability_pore_m2 and the image's porosity, Geertsma (1974) "
                    "beta = 0.005 / (k^0.5 n^5.5), 1/m (products/permeability.forchheimer_beta_1_per_m; a "
                    "correlation for reservoir rock, not fitted on proppant packs: docs/permeability.md); "
                    "blank as permeability_pore_m2.",
    "pore_solve_s": "Wall seconds of this stage's pore-scale solve (voxelising and solving); blank without one.",
    "areal_concentration_kg_m2": "Proppant mass per fracture face area the width is reported at (scene "
                                 "response.areal_concentration_kg_m2; default 2 lb/ft^2).",
    "pack_areal_concentration_kg_m2": "The pack's own areal concentration: grain mass (the dumped grains at "
                                      "the stage's end, the real grain density rho_s) over the servo "
                                      "platen's area, kg/m^2; a lab protocol's pack must match its test "
                                      "(2 lb/ft^2 = 9.765 kg/m^2 for ISO 13503-5 conductivity).",
    "embedment_lower_m": "Mean depth the grains touching the lower platen sink into it, m: each such grain's "
                         "Hertz overlap delta = r - |distance to the platen| (both bodies' approach, as the "
                         "engine applies it) times the platen's share of it, k_p / (k_g + k_p), "
                         "k = (1 - nu^2) / E (physics.platen_share; products/response.platen_embedment has the "
                         "derivation); 0 when no grain touches it. Elastic only: the softened moduli's "
                         "overlaps (material.softening), no crushing of the platen's rock.",
    "embedment_upper_m": "The same for the upper platen.",
    "pack_width_m": "The width between the platens' faces: the pack's thickness C / (rho_s (1 - n)), "
                    "n = porosity_core (flow_basis \"core\") or porosity (\"pack\"), less embedment_lower_m "
                    "and embedment_upper_m, the depth its outer grains sink into the faces (ISO 13503-5 "
                    "measures the width as the distance between the faces, from the pistons' travel, so embedment narrows it), m.",
    "conductivity_md_ft": "k [mD] x w [ft] (ISO 13503-5 / API RP 19D).",
    "mean_contact_force_n": "Mean normal force over grain-grain contacts, N.",
    "max_contact_force_n": "Largest grain-grain normal force, N.",
    "inertial_number": "I = strain rate x d50 x sqrt(rho / P) (GDR MiDi 2004), rho the grains' density as "
                       "the engine saw it (scaled by material.density_scaling), P the closure stress, the strain "
                       "rate strain_increment over the stage's duration (its real first to last step); "
                       "quasi-static below 1e-3.",
    "emt_strain_increment": "Walton (1987) effective-medium strain increment (smooth spheres) from the "
                            "previous stage's closure stress (the first: from seating_stress_pa, as "
                            "strain_increment) to this one's, both as emt_strain_smooth with this stage's medium: "
                            "a fidelity figure beside strain_increment, not asserted.",
    "emt_strain_smooth": "Walton (1987) effective-medium strain of smooth (frictionless) Hertz spheres from the "
                         "DEM strain's origin (seating_stress_pa) to this stage's closure stress, relative to "
                         "the length at the seating stress as strain is to the jammed gap (physics."
                         "walton_strain_from_seating: (e(P) - e(P_s)) / (1 - e(P_s)), e Walton's strain from "
                         "zero stress), with this stage's solid_fraction_core (solid_fraction where flow_basis "
                         "is \"pack\"), coordination_number and E~ = E/(1 - nu^2) of the grains: beside "
                         "strain, the softer EMT bound.",
    "emt_strain_rough": "The same for rough (no-slip) spheres, which carry (3 - 2 nu)/(2 - nu) times the "
                        "stress at a strain (1.45 at nu = 0.17): the stiffer EMT bound. A frictional DEM pack "
                        "strains more than both (non-affine contacts, Makse et al. 1999).",
    "fines_fraction": "With breakage: mass fraction of grains below breakage fines_below_m (default the lower "
                      "sieve of the pack's ISO 13503-2 size designation) at the stage's end, the fines lumped out of "
                      "the simulation included (breakage.fines \"lumped\": they also count as solid in the pores in "
                      "the solid fractions and the Sauter diameter, breakage.iso.with_lumped); NaN without.",
    "crushed_grains": "With breakage: grains crushed during this stage (breakage.csv); 0 without.",
    "crushed_grains_total": "With breakage: grains crushed from the start to this stage's end; 0 without.",
}
COLUMNS = list(RESPONSE_SCHEMA)


# ---------------------------------------------------------------- cell geometry
@dataclass(frozen=True)
class CellGeometry:
    axis: int                         # loading axis index (0, 1, 2)
    servo: str                        # servo platen (wall name)
    fixed: str | None                 # the opposite platen's wall name (None: a plane or the domain)
    fixed_position_m: float           # its position along the axis
    servo_start_m: float              # the servo platen's position in the scene
    area_m2: float                    # servo platen area
    lateral_lo: tuple[float, float, float]   # side bounds (-inf / inf along periodic axes and the axis)
    lateral_hi: tuple[float, float, float]
    side_planes: tuple[tuple[int, float], ...]   # (axis, position) of every side plane
    periodic: tuple[str, ...]
    box_lo: tuple[float, float, float]           # the simulation box
    box_hi: tuple[float, float, float]


def cell_geometry(scene: Scene, manifest: Manifest, run_dir: str | os.PathLike | None = None) -> CellGeometry:
    """The loading cell of a servo scene (ValueError without a servo platen). The fixed platen's position
    comes from the scene, or for a user STL from the run's meshes/<name>.stl vertex centroid."""
    servo = scene.walls.servo
    if servo is None:
        raise ValueError("the scene has no servo platen, so no loading cell")
    walls = scene_walls(scene)
    i = walls.loading_axis
    user = [p.name for p in walls.platens if p.axis == i and not p.generated]
    if user and run_dir is None:
        raise ValueError(f"mesh {user[0]} has no position in the scene; pass the run directory")
    if user:   # a user STL's place is its vertex centroid in the run's meshes/NAME.stl
        from demdeck.parsers.stl import mesh_centroid
        walls = scene_walls(scene, positions={n: mesh_centroid(Path(run_dir) / "meshes" / f"{n}.stl")[i] for n in user})
    sm = walls.servo
    pos0 = float(sm.position_m)
    against = walls.opposite(pos0, servo.direction)
    if against is not None:   # a plane has no row in the stress table: no name
        fixed, fpos = (None if against.kind == "plane" else against.name), float(against.position_m)
    else:
        fixed, fpos = None, float(scene.domain.lo_m[i] if servo.direction < 0 else scene.domain.hi_m[i])
    wall = manifest.wall(sm.name)
    lo, hi = [-math.inf] * 3, [math.inf] * 3
    sides = [(p.axis, float(p.position_m)) for p in walls.planes if p.axis != i]
    for j in range(3):   # bounded axes: the side planes, else the box (the plate spans 98 % of it)
        if j != i and AXES[j] not in scene.domain.periodic:
            lo[j], hi[j] = walls.bounds_along(j, scene.domain.lo_m[j], scene.domain.hi_m[j])
    return CellGeometry(axis=i, servo=sm.name, fixed=fixed, fixed_position_m=fpos, servo_start_m=pos0,
                        area_m2=float(wall.area_m2) if wall is not None else math.nan,
                        lateral_lo=tuple(lo), lateral_hi=tuple(hi), side_planes=tuple(sides),
                        periodic=tuple(scene.domain.periodic), box_lo=tuple(scene.domain.lo_m),
                        box_hi=tuple(scene.domain.hi_m))


def platen_gaps(table: pd.DataFrame, geo: CellGeometry) -> pd.DataFrame:
    """Per output step: `step`, `stage`, `time_s`, `target_stress_pa`, `gap_m` (servo platen position from
    the stress table to the fixed platen) and `platen_stress_pa` (mean of both platens' every-step averaged normal stress where the fixed
    platen has one, else the servo's)."""
    s = table[table["wall"] == geo.servo].sort_values("step")
    out = pd.DataFrame({"step": s["step"].to_numpy(), "stage": s["stage"].to_numpy(),
                        "time_s": s["time_s"].to_numpy(dtype=float),
                        "target_stress_pa": s["target_stress_pa"].to_numpy(dtype=float),
                        "gap_m": np.abs(s["wall_position_m"].to_numpy(dtype=float) - geo.fixed_position_m)})
    stress = s["mean_normal_stress_pa"].to_numpy(dtype=float)
    if geo.fixed is not None:
        f = table[table["wall"] == geo.fixed].set_index("step")["mean_normal_stress_pa"]
        other = f.reindex(out["step"]).to_numpy(dtype=float)
        stress = np.where(np.isfinite(other), 0.5 * (stress + other), stress)
    out["platen_stress_pa"] = stress
    return out


def jammed_gap_m(gaps: pd.DataFrame, seating_stress_pa: float) -> float:
    """The gap where the averaged platen stress first reaches the seating stress (absolute, Pa): linear in
    the stress between the last output step below it and the first at or above it (both are interval means
    of stress and position), the first step's gap if the stress starts above it, NaN if it never gets
    there.

    Interpolated, not the first output step's gap: near the jam the stress triples from one output
    interval to the next while the platen runs at vel_max, so the step's gap lies up to one interval's
    travel past the threshold (31 um, 0.9 % strain, on the proppant scene), and how far depends on the time
    step and the output interval (measured on the reference settings, seed 0, from 1 % of the target: 0.0317
    at 2000 psi from the step, 0.0393 interpolated)."""
    stress = gaps["platen_stress_pa"].to_numpy(dtype=float)
    gap = gaps["gap_m"].to_numpy(dtype=float)
    threshold = seating_stress_pa
    hit = np.flatnonzero(stress >= threshold)
    if not len(hit):
        return math.nan
    i = int(hit[0])
    if i == 0 or not np.isfinite(stress[i - 1]) or stress[i] <= stress[i - 1]:
        return float(gap[i])
    w = (threshold - stress[i - 1]) / (stress[i] - stress[i - 1])
    return float(gap[i - 1] + w * (gap[i] - gap[i - 1]))


def platen_strain(gap_m, jammed_gap: float):
    """Compressive platen strain since jamming: (jammed gap - gap) / jammed gap."""
    return (jammed_gap - np.asarray(gap_m, dtype=float)) / jammed_gap if jammed_gap > 0 else np.nan * gap_m


def grain_volume_m3(radii) -> float:
    """Total volume of spheres of these radii."""
    r = np.asarray(radii, dtype=float)
    return float((4.0 / 3.0 * math.pi * r ** 3).sum())


def pack_areal_concentration_kg_m2(radii, grain_density_kg_m3: float, area_m2: float) -> float:
    """Grain mass over the loaded (platen) area, kg/m^2 (NaN without an area)."""
    return grain_volume_m3(radii) * grain_density_kg_m3 / area_m2 if area_m2 > 0 else math.nan


def pack_solid_fraction(grain_volume: float, area_m2: float, gap_m: float) -> float:
    """Whole-pack solid fraction: grain volume over the cell between the platens (area x gap)."""
    return grain_volume / (area_m2 * gap_m) if area_m2 > 0 and gap_m > 0 else math.nan


# ---------------------------------------------------------------- one stage's pack
def platen_embedment(particles: pd.DataFrame, platen: Wall, share: float) -> float:
    """Mean depth the grains touching `platen` sink into it, m; 0 when none touches it. `share` is the
    platen's share of the grain-platen approach (physics.platen_share).

    Both engines treat a platen as the undeformed face of a half-space and apply the Hertz force of the
    overlap delta = r - |x - platen| of a grain of radius r centred at x (Wall.overlap, whose Hertz force
    the crush check reads too): delta is the approach of the grain's centre and the platen's distant
    points, the sum of the grain's flattening and the platen's indentation. Hertz's pressure deforms the two
    surfaces in the ratio of their compliances k = (1 - nu^2) / E, so the grain sinks delta k_p / (k_g + k_p)
    into the platen (physics.platen_share): on Ohio sandstone (16 GPa) 0.85 of the overlap of a quartz grain
    (94.5 GPa), on 316 steel 0.31."""
    delta = platen.overlap(particles[["x", "y", "z"]].to_numpy(dtype=float), particles["radius"].to_numpy(dtype=float))
    touch = delta > 0
    return float(delta[touch].mean() * share) if touch.any() else 0.0


def _min_image(dx: np.ndarray, geo: CellGeometry) -> np.ndarray:
    for j, a in enumerate(AXES):
        if a in geo.periodic:
            span = geo.box_hi[j] - geo.box_lo[j]
            dx[:, j] -= span * np.round(dx[:, j] / span)
    return dx


def _core_region(geo: CellGeometry, lower_m: float, upper_m: float, largest_diameter_m: float,
                 ) -> tuple[list[float], list[float]]:
    """(lo, hi) CORE_MARGIN_DIAMETERS largest diameters from every wall and platen, unbounded along periodic
    axes; lo may exceed hi where the margins overlap."""
    m = CORE_MARGIN_DIAMETERS * largest_diameter_m
    lo = [geo.lateral_lo[j] + m if math.isfinite(geo.lateral_lo[j]) else -math.inf for j in range(3)]
    hi = [geo.lateral_hi[j] - m if math.isfinite(geo.lateral_hi[j]) else math.inf for j in range(3)]
    lo[geo.axis], hi[geo.axis] = lower_m + m, upper_m - m
    return lo, hi


def core_sides_diameters(geo: CellGeometry, lower_m: float, upper_m: float, largest_diameter_m: float,
                         ) -> list[float]:
    """The core region's side along each axis in largest diameters (along a periodic axis the simulation
    box's; negative where the margins overlap)."""
    lo, hi = _core_region(geo, lower_m, upper_m, largest_diameter_m)
    return [((h - l) if math.isfinite(h - l) else geo.box_hi[j] - geo.box_lo[j]) / largest_diameter_m
            for j, (l, h) in enumerate(zip(lo, hi))]


def core_box(geo: CellGeometry, lower_m: float, upper_m: float, largest_diameter_m: float,
             ) -> tuple[list[float], list[float]] | None:
    """The core box (lo, hi) of a pack between platens at `lower_m` and `upper_m` along the loading axis:
    CORE_MARGIN_DIAMETERS largest diameters from every wall and platen, unbounded (-inf, inf) along
    periodic axes (the whole simulation box, every grain once); None when it would be less than
    CORE_MIN_DIAMETERS largest diameters across on some axis (the pack is too small for a core)."""
    if min(core_sides_diameters(geo, lower_m, upper_m, largest_diameter_m)) < CORE_MIN_DIAMETERS:
        return None
    return _core_region(geo, lower_m, upper_m, largest_diameter_m)


def stage_pack(particles: pd.DataFrame, contacts: pd.DataFrame, geo: CellGeometry, servo_position_m: float,
               with_core: bool = True, flow: str = "core") -> dict:
    """Pack quantities of one snapshot: `particles` with id x y z radius, `contacts` with id1 id2 fn (the
    normal force magnitude). Returns particles, gap, solid fractions, coordination, rattlers, forces,
    d50, the core box, its narrowest side in largest diameters (`core_size_diameters`), the Sauter
    diameter (of the core box's grains; without a core box, of every grain: `flow_basis` "pack") and
    `flow_box`, the box the flow quantities come from (the core box, or else the whole cell). `with_core` False:
    no core box even where this snapshot has room for one (the run's other stages have none). `flow` "pack"
    (`[response] flow_basis`): the flow quantities come from the whole cell even where there is a core box,
    whose columns are still measured."""
    i = geo.axis
    ids = particles["id"].to_numpy(dtype=np.int64)
    xyz = particles[["x", "y", "z"]].to_numpy(dtype=float)
    r = particles["radius"].to_numpy(dtype=float)
    n = len(r)
    index = {int(k): m for m, k in enumerate(ids)}
    # grain-grain contacts: each pair once, touching (centre distance < r_i + r_j)
    a = contacts["id1"].to_numpy(dtype=np.int64)
    b = contacts["id2"].to_numpy(dtype=np.int64)
    fn = contacts["fn"].to_numpy(dtype=float)
    keep = np.array([int(x) in index and int(y) in index for x, y in zip(a, b)], dtype=bool)
    a, b, fn = a[keep], b[keep], fn[keep]
    lo_id, hi_id = np.minimum(a, b), np.maximum(a, b)
    _, first = np.unique(np.stack([lo_id, hi_id], axis=1), axis=0, return_index=True)
    a, b, fn = lo_id[first], hi_id[first], fn[first]
    ia = np.array([index[int(x)] for x in a], dtype=np.int64)
    ib = np.array([index[int(x)] for x in b], dtype=np.int64)
    if len(ia):
        d = np.linalg.norm(_min_image(xyz[ia] - xyz[ib], geo), axis=1)
        touch = d < r[ia] + r[ib]
    else:
        touch = np.zeros(0, dtype=bool)
    ia, ib, fn = ia[touch], ib[touch], fn[touch]
    count = np.bincount(ia, minlength=n) + np.bincount(ib, minlength=n)
    # grain-wall contacts: the two platens and the side planes
    lower, upper = sorted((geo.fixed_position_m, servo_position_m))
    for w in (Wall(i, lower), Wall(i, upper), *(Wall(j, p) for j, p in geo.side_planes)):
        count = count + (w.overlap(xyz, r) > 0)
    loaded = count >= RATTLER_CONTACTS
    z = float(count[loaded].mean()) if loaded.any() else math.nan
    gap = upper - lower
    vol = grain_volume_m3(r)
    core, sauter = math.nan, math.nan
    box = core_box(geo, lower, upper, 2.0 * float(r.max())) if n and with_core else None
    size = min(core_sides_diameters(geo, lower, upper, 2.0 * float(r.max()))) if n else math.nan
    if box is not None:
        lo, hi = box
        # each grain's volume inside the box (spheres clipped at its faces); the core's Sauter diameter
        # weighs every grain by the fraction of it inside, fines included
        inside = np.array([physics.sphere_box_volume(c, rr, lo, hi)
                           if all(c[j] + rr > lo[j] and c[j] - rr < hi[j] for j in range(3)) else 0.0
                           for c, rr in zip(xyz, r)])
        core = float(inside.sum()) / math.prod(h - l if math.isfinite(h - l) else geo.box_hi[j] - geo.box_lo[j]
                                               for j, (l, h) in enumerate(zip(lo, hi)))
    on_core = box is not None and flow == "core"
    if on_core and inside.sum() > 0:
        sauter = sauter_diameter_m(2.0 * r, inside)
    elif not on_core and n:
        sauter = sauter_diameter_m(2.0 * r, r ** 3)   # every grain by its volume
    dia = 2.0 * r
    d50 = mass_median_diameter_m(dia, dia ** 3)
    # the box the flow quantities come from: the core box, or the whole cell between the platens and walls
    flow_box = box if on_core or not n else _core_region(geo, lower, upper, 0.0)
    return dict(particles=n, gap_m=gap, core_box=box, flow_box=flow_box, core_size_diameters=size,
                flow_basis="core" if on_core else "pack",
                solid_fraction=pack_solid_fraction(vol, geo.area_m2, gap),
                solid_fraction_core=core, coordination_number=z,
                rattler_fraction=float((~loaded).mean()) if n else math.nan,
                mean_contact_force_n=float(fn.mean()) if len(fn) else math.nan,
                max_contact_force_n=float(fn.max()) if len(fn) else math.nan,
                d50_m=d50, sauter_diameter_m=sauter)


def pore_scale(particles: pd.DataFrame, box: tuple[list[float], list[float]], geo: CellGeometry,
               whole_cell: bool = False):
    """The pore-scale permeability (products.permeability.Permeability) of the box `box` (the core box, or
    the whole cell: `whole_cell`) of one stage's particles (id x y z radius), every grain reaching into it,
    fines included, at PORE_SCALE_RESOLUTION voxels per Sauter diameter, flow along the first axis across
    the loading axis; along periodic axes the box is the simulation box, its faces periodic. The whole
    cell's closed faces across the flow are its platens and side walls, no slip; a core box's are cuts
    through the pack, free slip."""
    from demdeck.products.permeability import permeability

    lo = [l if math.isfinite(l) else geo.box_lo[j] for j, l in enumerate(box[0])]
    hi = [h if math.isfinite(h) else geo.box_hi[j] for j, h in enumerate(box[1])]
    periodic = tuple(a in geo.periodic for a in AXES)
    xyz = particles[["x", "y", "z"]].to_numpy(dtype=float)
    r = particles["radius"].to_numpy(dtype=float)
    near = np.all([(xyz[:, j] + r > lo[j]) & (xyz[:, j] - r < hi[j]) | periodic[j] for j in range(3)], axis=0)
    flow = next(a for j, a in enumerate(AXES) if j != geo.axis)
    walls = tuple(whole_cell and not periodic[j] and a != flow for j, a in enumerate(AXES))
    return permeability(2.0 * r[near], xyz[near], lo, hi, axis=flow, periodic=periodic,
                        resolution=PORE_SCALE_RESOLUTION, walls=walls)


#: the estimate's model of one pore-scale solve (predicted_pore_seconds): CPU seconds per fluid voxel and
#: lattice step (docs/permeability.md: 157-202 ns on random packs of up to 125 grains, 296 ns on the shipped
#: proppant scene's 6000 psi core box, numpy on one core of a shared machine)
PORE_SCALE_S_PER_VOXEL_STEP = 300e-9
#: lattice steps to the steady state (docs/permeability.md: 300-600 on random packs of up to 125 grains,
#: 1200 on the shipped proppant scene's core box of 359 grains, mirrored along the flow)
PORE_SCALE_STEPS = 1200
#: the solid fraction the estimate assumes of the loaded pack (the shipped proppant scene's solid_fraction_core
#: was 0.60-0.61 at 2000-6000 psi, docs/permeability.md)
PORE_SCALE_SOLID_FRACTION = 0.6


def predicted_pore_seconds(scene: Scene) -> float | None:
    """Predicted CPU seconds of one stage's pore-scale solve (response.permeability = "pore_scale"), None
    without one: the core box of the scene's grains packed at PORE_SCALE_SOLID_FRACTION between the platens
    (lateral bounds: the insertion box; the whole cell where the core box would be too small or the scene
    reads the whole gap, `[response] flow_basis = "pack"`), voxels of a PORE_SCALE_RESOLUTION-th of the Sauter
    diameter, twice the fluid voxels for the mirrored closed flow axis, PORE_SCALE_STEPS steps at
    PORE_SCALE_S_PER_VOXEL_STEP. A simple model of the measured costs."""
    if scene.response.permeability != "pore_scale" or scene.walls.servo is None:
        return None
    lo, hi = runplan.insertion_box(scene)
    i = scene_walls(scene).loading_axis
    area = math.prod(hi[j] - lo[j] for j in range(3) if j != i)
    height = runplan.particle_count(scene) * runplan.mean_particle_volume(scene) / (area * PORE_SCALE_SOLID_FRACTION)
    m = CORE_MARGIN_DIAMETERS * max(scene.particles.diameters_m)
    sides = [(height if j == i else hi[j] - lo[j]) - (0.0 if AXES[j] in scene.domain.periodic and j != i else 2 * m)
             for j in range(3)]
    if min(sides) < CORE_MIN_DIAMETERS * max(scene.particles.diameters_m) or scene.response.flow_basis == "pack":
        sides = [height if j == i else hi[j] - lo[j] for j in range(3)]   # the whole cell
    flow = next(a for j, a in enumerate(AXES) if j != i)
    h = scene.particles.sauter_diameter_m / PORE_SCALE_RESOLUTION
    fluid = math.prod(s / h for s in sides) * (1.0 - PORE_SCALE_SOLID_FRACTION) * (1 if flow in scene.domain.periodic else 2)
    return fluid * PORE_SCALE_STEPS * PORE_SCALE_S_PER_VOXEL_STEP


def _pore_columns(particles: pd.DataFrame, box, geo: CellGeometry, width_m: float, whole_cell: bool) -> dict:
    """response.csv's pore-scale columns of one stage, solved in `box` (stage_pack's flow_box: the core box, or
    the whole cell, `whole_cell`); NaN without grains or where the solve did not converge."""
    if box is None:
        return dict(permeability_pore_m2=math.nan, conductivity_pore_md_ft=math.nan, beta_1_per_m=math.nan,
                    pore_solve_s=math.nan)
    p = pore_scale(particles, box, geo, whole_cell)
    k = p.permeability_m2 if p.converged else math.nan
    return dict(permeability_pore_m2=k, conductivity_pore_md_ft=physics.conductivity_md_ft(k, width_m),
                beta_1_per_m=p.beta_1_per_m if p.converged else math.nan, pore_solve_s=p.seconds)


def _read_stage(run_dir: Path, sd, step: int | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The stage's particle and contact snapshot at `step` (its real end, from the log; default the
    manifest's planned end)."""
    from demdeck.parsers.dump import read_dump
    from demdeck.parsers.local import read_local_dump

    step = sd.step if step is None else step
    p = read_dump(run_dir / sd.particles, allow_partial_tail=False)
    p = p[p["step"] == step]
    if p.empty:
        raise ParseError(run_dir / sd.particles, f"holds no snapshot at step {step}")
    p = p.rename(columns={"c_contacts": "contacts"})
    c = read_local_dump(run_dir / sd.contacts, step=step)
    cols = list(sd.contact_columns)
    if len(c.columns) - 1 != len(cols):
        raise ParseError(run_dir / sd.contacts, f"has {len(c.columns) - 1} columns, outputs.json says {cols}")
    c.columns = ["step", *cols]
    if "fn" not in c.columns:
        c["fn"] = np.sqrt(c["fnx"] ** 2 + c["fny"] ** 2 + c["fnz"] ** 2)
    return p, c


# ---------------------------------------------------------------- the table
def response_table(run_dir: str | os.PathLike | RunDir, table: pd.DataFrame | None = None) -> pd.DataFrame:
    """The response table of a run directory (or of its handle): one row per loading stage whose dumps
    exist, columns as :data:`RESPONSE_SCHEMA`. `table` is the run's stress table (read if not given).
    Empty (with the columns) when the deck dumps no stage (an older run directory, or no loading stage)."""
    from demdeck.products.tables import plateaus, stress_table

    rd = run_dir_of(run_dir)
    run_dir = rd.path
    manifest = rd.manifest
    if not manifest.stage_dumps:
        return pd.DataFrame(columns=COLUMNS)
    scene = rd.scene
    geo = cell_geometry(scene, manifest, run_dir)
    if table is None:
        table = stress_table(rd)
    gaps = platen_gaps(table, geo)
    targets = [s.target_stress_pa for s in manifest.stages if s.target_stress_pa is not None]
    from demdeck.rundir.markers import real_stages

    marks = rd.marks
    # radius growth (insertion method "grow") pushes the platen while the grains grow: the pack jams after it
    grown = marks.growth_end or manifest.growth_end_step or 0
    seat = scene.response.seating_stress_pa   # the strain's origin, in stress
    jammed = jammed_gap_m(gaps[gaps["step"] > grown], seat) if targets else math.nan
    real = {w["name"]: w for w in real_stages([s.model_dump() for s in manifest.stages], marks)}
    plat = plateaus(table, plateau_from=marks.settled_plateaus)
    plat = plat[plat["wall"] == geo.servo].set_index("stage")
    mat = runplan.particle_material(scene)
    share = physics.platen_share(mat, runplan.wall_material(scene))
    rho_s = runplan.true_density(scene)   # the pack width uses the real grains, not the scaled ones
    conc = scene.response.areal_concentration_kg_m2
    windows = {s.name: s for s in manifest.stages}
    crushed = _crushed_per_stage(run_dir) if manifest.breakage is not None else {}
    lumped = _lumped_to_stage(run_dir) if manifest.breakage is not None else {}
    order = [w.name for w in manifest.stages]
    pore = scene.response.permeability == "pore_scale"
    rows, prev_strain, prev_stress = [], 0.0, seat
    stages = []   # (stage dump, its end step, grains, contacts, servo platen's position): every finished stage
    for sd in manifest.stage_dumps:
        if not (run_dir / sd.particles).is_file() or not (run_dir / sd.contacts).is_file():
            continue   # the run stopped before this stage ended
        end = marks.ends.get(sd.stage, sd.step)
        parts, cons = _read_stage(run_dir, sd, end)
        upto = gaps[gaps["step"] <= end]
        if upto.empty:
            continue
        servo_pos = float(table[(table["wall"] == geo.servo) & (table["step"] == int(upto["step"].iloc[-1]))]
                          ["wall_position_m"].iloc[0])
        stages.append((sd, end, parts, cons, servo_pos))
    # one flow basis for the run: a core box only if every stage has room for one
    core = all(core_box(geo, *sorted((geo.fixed_position_m, pos)), 2.0 * float(parts["radius"].max())) is not None
               for _, _, parts, _, pos in stages if len(parts))
    for sd, end, parts, cons, servo_pos in stages:
        pack = stage_pack(parts, cons, geo, servo_pos, with_core=core, flow=scene.response.flow_basis)
        fines = math.nan
        if manifest.breakage is not None:   # the fines lumped out of the simulation are in the pack still
            pack, fines = with_lumped(pack, 2.0 * parts["radius"], manifest.breakage.fines_below_m,
                                      *lumped.get(sd.stage, (0.0, 0.0, 0.0)))
        target = windows[sd.stage].target_stress_pa
        n_core = 1.0 - pack["solid_fraction_core"]
        # the core box's porosity and solid fraction, or the whole cell's where the core box is too small
        phi = pack["solid_fraction_core"] if pack["flow_basis"] == "core" else pack["solid_fraction"]
        k = physics.kozeny_carman_m2(pack["sauter_diameter_m"], 1.0 - phi)
        lower, upper = sorted((geo.fixed_position_m, servo_pos))
        embed = {f"embedment_{side}_m": platen_embedment(parts, Wall(geo.axis, p), share)
                 for side, p in (("lower", lower), ("upper", upper))}
        width = physics.pack_width_m(conc, rho_s, 1.0 - phi) - sum(embed.values())
        strain = float(platen_strain(pack["gap_m"], jammed))
        z = pack["coordination_number"]
        emt = {rough: partial(physics.walton_strain_from_seating, seating_stress_pa=seat, solid_fraction=phi,
                              coordination=z, youngs_pa=mat.youngs_modulus_pa, poisson=mat.poissons_ratio,
                              rough=rough)
               for rough in (False, True)}
        held = float(plat.loc[sd.stage, "mean_normal_stress_pa"]) if sd.stage in plat.index else math.nan
        settled = bool(sd.stage in plat.index and int(plat.loc[sd.stage, "settled_step"]) >= 0
                       and sd.stage not in marks.capped)
        w = real.get(sd.stage)
        duration = (w["last_step"] - w["first_step"]) * manifest.dt_s if w is not None and manifest.dt_s else math.nan
        rate = (strain - prev_strain) / duration if duration and duration > 0 else math.nan
        inum = physics.inertial_number(rate, pack["d50_m"], mat.density_kg_m3, target)
        rows.append(dict(
            stage=sd.stage, step=end, closure_stress_pa=target, closure_stress_psi=target / PSI_PA,
            held_stress_pa=held, settled=settled, particles=pack["particles"], gap_m=pack["gap_m"],
            solid_fraction=pack["solid_fraction"], porosity=1.0 - pack["solid_fraction"],
            solid_fraction_core=pack["solid_fraction_core"], porosity_core=n_core, void_ratio=n_core / (1.0 - n_core),
            core_size_diameters=pack["core_size_diameters"], flow_basis=pack["flow_basis"], seating_stress_pa=seat,
            strain=strain, strain_increment=strain - prev_strain, jammed_gap_m=jammed,
            coordination_number=z, rattler_fraction=pack["rattler_fraction"], d50_m=pack["d50_m"],
            sauter_diameter_m=pack["sauter_diameter_m"], permeability_m2=k,
            permeability_darcy=physics.darcy(k), areal_concentration_kg_m2=conc,
            pack_areal_concentration_kg_m2=pack_areal_concentration_kg_m2(parts["radius"], rho_s, geo.area_m2),
            **embed, pack_width_m=width,
            conductivity_md_ft=physics.conductivity_md_ft(k, width),
            **(_pore_columns(parts, pack["flow_box"], geo, width, pack["flow_basis"] == "pack") if pore else {}),
            mean_contact_force_n=pack["mean_contact_force_n"], max_contact_force_n=pack["max_contact_force_n"],
            inertial_number=inum, emt_strain_increment=emt[False](target) - emt[False](prev_stress),
            emt_strain_smooth=emt[False](target), emt_strain_rough=emt[True](target),
            fines_fraction=fines,
            crushed_grains=crushed.get(sd.stage, 0),
            crushed_grains_total=sum(crushed.get(n, 0) for n in order[:order.index(sd.stage) + 1])))
        prev_strain, prev_stress = strain, target
    out = pd.DataFrame(rows, columns=COLUMNS)
    out["settled"] = out["settled"].astype(bool)
    return out


def _rounds(run_dir: Path) -> pd.DataFrame | None:
    """The crush loop's rounds, breakage.csv (breakage/driver.py); None when the run wrote none."""
    try:
        return pd.read_csv(run_dir / BREAKAGE_CSV)
    except (OSError, ValueError):
        return None


def _crushed_per_stage(run_dir: Path) -> dict[str, int]:
    """Grains crushed per stage, from breakage.csv (empty when the run wrote none)."""
    log = _rounds(run_dir)
    if log is None:
        return {}
    return {str(k): int(v) for k, v in log.groupby("stage", sort=False)["crushed"].sum().items()}


def _lumped_to_stage(run_dir: Path) -> dict[str, tuple[float, float, float]]:
    """Per stage, the fines lumped out of the simulation up to its end (breakage.csv): (volume, sum of
    volume over diameter), and the volume of fines coats hold; empty when the run wrote none (or before
    the columns existed)."""
    log = _rounds(run_dir)
    columns = ["lumped_m3", "lumped_m3_per_m", "retained_m3"]
    if log is None or not set(columns) <= set(log.columns):
        return {}
    per = log.groupby("stage", sort=False)[columns].sum().cumsum()
    return {str(k): tuple(float(v[c]) for c in columns) for k, v in per.iterrows()}


def _first_crush_step(run_dir: Path) -> int | None:
    """The step of a run's first crush check (breakage.csv), before any grain was crushed; None without."""
    try:
        return int(pd.read_csv(run_dir / BREAKAGE_CSV, nrows=1)["step"].iloc[0])
    except (OSError, ValueError, KeyError, IndexError):
        return None


def _summary(run_dir: str | os.PathLike) -> dict | None:
    """The crush loop's totals, breakage.json (breakage/driver.py); None when the run wrote none."""
    try:
        info = json.loads((Path(run_dir) / BREAKAGE_JSON).read_text())
    except (OSError, ValueError):
        return None
    return info if isinstance(info, dict) else None


def crush_unfinished(run_dir: str | os.PathLike) -> list[str]:
    """Stages whose crush loop reached breakage.max_rounds while its last round still crushed grains
    (breakage.json); empty without breakage."""
    stages = (_summary(run_dir) or {}).get("stages")
    if not isinstance(stages, dict):
        return []
    return [name for name, info in stages.items() if not info.get("finished", True)]


def fines_so_far(run_dir: str | os.PathLike) -> dict[str, float]:
    """Per stage, the fines fraction of the last crush round the run recorded (breakage.csv's fines_fraction,
    which the driver counts before that round's own crushing): of a stage that is no answer (a run stopped
    part-way, a loop that still crushed at max_rounds, a drift) a lower bound of what it would have reached,
    fines only growing; empty without breakage.csv."""
    rounds = _rounds(Path(run_dir))
    if rounds is None or not {"stage", "fines_fraction"} <= set(rounds.columns) or not len(rounds):
        return {}
    return {str(k): float(v) for k, v in rounds.groupby("stage", sort=False)["fines_fraction"].last().items()}


def fines_resolution(run_dir: str | os.PathLike) -> float:
    """The least fines fraction a crush of this pack can report (breakage.json): the lightest fragment of its
    fragment layout (breakage/fragments.py) of a grain of the pack's mean mass, over the pack's mass. A stage
    that reports no fines made fewer than that; NaN without breakage."""
    from demdeck.breakage.fragments import layout

    info = _summary(run_dir)
    try:   # breakage.json of runs before the Apollonian layout holds no fragment_model: they split in two
        frag = layout(info.get("fragment_model", "equal"), info.get("fragments", 2), info.get("generations", 1))
        grains = int(info["grains_first"])
    except (AttributeError, ValueError, KeyError, TypeError):
        return math.nan
    return float((frag.final ** 3).min()) / grains if grains > 0 else math.nan


def core_too_small_sentence(response: pd.DataFrame, label: str) -> str | None:
    """One sentence on the settled rows of a response table (a run's, or a study's collected one) whose core
    box is too small (flow_basis "pack"), naming them by their `label` column ("stage", "case_id"); None
    when every settled row has a core box (or the table predates flow_basis)."""
    if not len(response) or "flow_basis" not in response.columns:
        return None
    # a pack basis by choice ([response] flow_basis = "pack") has its core columns
    small = response[response["settled"].astype(bool) & (response["flow_basis"] == "pack")
                     & response["porosity_core"].isna()]
    if not len(small):
        return None
    names = ", ".join(str(v) for v in dict.fromkeys(small[label]))
    porosity = small["porosity"].astype(float)
    return (f"the core box is too small at {label.replace('_id', '')}(s) {names}: "
            f"{float(small['core_size_diameters'].min()):.2g} largest grain diameters across at its narrowest "
            f"(at least {CORE_MIN_DIAMETERS:g} needed, {CORE_MARGIN_DIAMETERS:g} more from every wall and "
            f"platen), so porosity_core is blank and permeability and conductivity use the whole cell's porosity "
            f"({porosity.min():.3f}-{porosity.max():.3f}) and every grain's Sauter diameter (flow_basis \"pack\"); "
            f"a wider domain or a larger areal concentration (more grains between the platens) would make it "
            f"big enough")


def unsettled_stages(response: pd.DataFrame) -> list[str]:
    """Loading stages of a response table whose servo never settled before the stage ended."""
    return [str(s) for s, ok in zip(response["stage"], response["settled"]) if not ok]


# ---------------------------------------------------------------- drift: creep at constant stress
#: rows whose averaged platen stress is within this fraction of the stage's target count as held stress
CREEP_HELD_TOLERANCE = 0.02
#: a stage is unstable when the platen compacted the pack by more than this strain at held stress...
CREEP_STRAIN_LIMIT = 1e-3
#: ...and was still compacting over the last half of those rows at least at this fraction of their mean
#: rate (a creep that goes on, not one rearrangement that stopped)
CREEP_PERSISTENCE = 0.25
# Measured (docs/timestep.md, the issue-28 resin-coated pack, 2000-8000 psi): every stage of the runs at 0.1
# and 0.2 T_R compacted at most 2.5e-4 at held stress, with last-half rates 0-1.5 /s; at 0.3 T_R (past the
# loaded pack's stable step) the 4000-8000 psi stages compacted 2.9e-3 to 8.1e-3 at 2.8-4.5 /s, on and on.


def stage_creep(gaps: pd.DataFrame, after_step: dict[str, int] | None = None) -> dict[str, dict]:
    """Per loading stage of platen_gaps' rows: the strain the platen added while its stress was held within
    CREEP_HELD_TOLERANCE of the target (`held_strain`, from the first held row's gap), over `held_s`
    seconds, the compaction rate over the last half of those rows (`rate_per_s`, least squares) against their
    mean (`mean_rate_per_s`), and `unstable`: held_strain above CREEP_STRAIN_LIMIT and the last-half rate at
    least CREEP_PERSISTENCE of the mean. Stages with fewer than 3 held rows are left out.

    `after_step` {stage: step}: only that stage's rows after the step count (a crushing stage: after its
    last crush round that crushed grains, last_crush_steps; the compaction of the rounds themselves is the
    crushing, not a drift)."""
    out = {}
    rows = gaps.dropna(subset=["gap_m", "platen_stress_pa", "target_stress_pa", "time_s"])
    for stage, g in rows.groupby("stage", sort=False):
        if after_step and str(stage) in after_step:
            g = g[g["step"] > after_step[str(stage)]]
        held = g[(g["platen_stress_pa"] / g["target_stress_pa"] - 1.0).abs() <= CREEP_HELD_TOLERANCE]
        if len(held) < 3:
            continue
        gap, t = held["gap_m"].to_numpy(), held["time_s"].to_numpy()
        strain, span = (gap[0] - gap[-1]) / gap[-1], float(t[-1] - t[0])
        half = len(gap) // 2
        rate = float(-np.polyfit(t[half:], gap[half:], 1)[0] / gap[-1]) if len(gap) - half >= 2 else math.nan
        mean = strain / span if span > 0 else math.nan
        out[str(stage)] = {"held_strain": float(strain), "held_s": span, "rate_per_s": rate,
                           "mean_rate_per_s": mean,
                           "unstable": bool(strain > CREEP_STRAIN_LIMIT and rate >= CREEP_PERSISTENCE * mean)}
    return out


def unstable_stages(creep: dict[str, dict]) -> list[str]:
    """The stages stage_creep flags as drifting at constant stress."""
    return [k for k, v in creep.items() if v["unstable"]]


def _timestep_cause(rd: RunDir) -> str | None:
    """The time step named as the likely cause of a drifting stage (and of the caps it hit): the run's dt
    above runplan.TIMESTEP_SUSPECT_FRACTION of its loaded pack's stable step (runplan.loaded_step_limit)."""
    try:
        scene = rd.scene
    except (ParseError, KeyError, ValueError):
        return None
    limit = runplan.loaded_step_limit(scene)
    dt, tr = runplan.timestep(scene)
    if limit is None or dt <= runplan.TIMESTEP_SUSPECT_FRACTION * limit["dt_s"]:
        return None
    return (f"time step: dt = {dt:.3g} s ({dt / tr:.3g} T_R) is {dt / limit['dt_s']:.2f} of the loaded pack's "
            f"stable step {limit['dt_s']:.3g} s ({limit['dt_s'] / tr:.3g} T_R at "
            f"{psi_text(limit['stress_pa'] / PSI_PA)}), the likely cause: lower timestep.rayleigh_fraction "
            f"(docs/timestep.md)")


def run_creep(run_dir: str | os.PathLike | RunDir, table: pd.DataFrame | None = None) -> dict[str, dict] | None:
    """stage_creep of a run directory (or of its handle); None where its scene, manifest or cell cannot be
    read."""
    from demdeck.products.tables import stress_table

    rd = run_dir_of(run_dir)
    try:
        geo = cell_geometry(rd.scene, rd.manifest, rd.path)
        if table is None:
            table = stress_table(rd)
        return stage_creep(platen_gaps(table, geo), last_crush_steps(rd.path))
    except (ParseError, OSError, ValueError, KeyError):
        return None


def last_crush_steps(run_dir: Path) -> dict[str, int]:
    """Per stage, the step of its last crush check that crushed grains (breakage.csv; the fragments grew
    in and the pack settled again after it); empty when the run wrote none or crushed nothing.

    Measured why stage_creep starts there (CARBO lightweight 20/40 at 3 Sauter diameters across, 10,000
    psi, sourced strength): over its 11 crush rounds the pack compacted 0.086 at held stress, and after the
    last round that crushed, 3.6e-4, which is below CREEP_STRAIN_LIMIT: the rounds' compaction is the
    crushing, and judged over them every crushing stage read as a drift."""
    log = _rounds(run_dir)
    if log is None:
        return {}
    crushed = log[log["crushed"] > 0]
    return {str(k): int(v) for k, v in crushed.groupby("stage", sort=False)["step"].max().items()}


#: the platen stress left by radius growth (insertion method "grow") must stay below this fraction of
#: the first loading stage's target, or the start is pre-stressed
GROWTH_RESIDUAL_LIMIT = 0.10


def growth_residual(run_dir: str | os.PathLike | RunDir, table: pd.DataFrame | None = None) -> dict | None:
    """Method "grow": the platen stress at the end of growth and relaxation (the averaged platen stress of
    the last output interval at or before the log's `demdeck growth ends at step N`), against the first
    loading stage's target: {end_step, residual_stress_pa, first_target_pa, fraction, ok}. None without
    growth (or without a servo cell)."""
    from demdeck.products.tables import stress_table

    rd = run_dir_of(run_dir)
    manifest = rd.manifest
    end = rd.marks.growth_end or manifest.growth_end_step
    if end is None or manifest.growth_end_step is None:
        return None
    try:
        geo = cell_geometry(rd.scene, manifest, rd.path)
    except ValueError:
        return None
    if table is None:
        table = stress_table(rd)
    gaps = platen_gaps(table, geo)
    upto = gaps[gaps["step"] <= end]
    targets = [s.target_stress_pa for s in manifest.stages if s.target_stress_pa is not None]
    if upto.empty or not targets:
        return None
    stress = float(upto["platen_stress_pa"].iloc[-1])
    frac = abs(stress) / targets[0]
    return {"end_step": int(end), "residual_stress_pa": stress, "first_target_pa": targets[0],
            "fraction": frac, "ok": bool(frac < GROWTH_RESIDUAL_LIMIT)}


def write_response(run_dir: str | os.PathLike | RunDir, table: pd.DataFrame | None = None) -> pd.DataFrame:
    """Write response.csv and response.parquet into the run directory (atomically) and record result.json's
    response section (rundir/result.py ResponseNote: `answer`, "settled" | "unsettled" | "none" when no
    stage was dumped, the unsettled, capped and drifting stages, the growth residual, the K-value); this
    is that section's one writer. Returns the table."""
    return _write_response(run_dir_of(run_dir), table)[0]


def _write_response(rd: RunDir, table: pd.DataFrame | None) -> tuple[pd.DataFrame, ResponseNote]:
    """write_response's work; also returns the note (written into result.json when the run has one), so
    finish_run words its warnings from it instead of working creep, growth and the crush rounds out again."""
    run_dir = rd.path
    resp = response_table(rd, table)
    atomic_write(run_dir / RESPONSE_CSV, lambda p: resp.to_csv(p, index=False))
    atomic_write(run_dir / "response.parquet", lambda p: resp.to_parquet(p, index=False))
    bad = unsettled_stages(resp)
    try:
        growth = growth_residual(rd, table)
    except (ParseError, OSError, ValueError, KeyError):
        growth = None
    creep = run_creep(rd, table)
    note = ResponseNote(
        answer="none" if resp.empty else ("unsettled" if bad else "settled"), unsettled_stages=bad,
        capped_stages=sorted(rd.marks.capped), stage_ends=rd.marks.ends, growth=growth, creep=creep,
        unstable_stages=unstable_stages(creep) if creep is not None else None)
    if rd.manifest.breakage is not None and not resp.empty:
        from demdeck.breakage.iso import k_value

        ok = note.answers(resp)   # a stage that drifted at held stress is no answer to the K-value either
        note = replace(note, k_value=k_value(resp["closure_stress_psi"][ok], resp["fines_fraction"][ok]),
                       crush_unfinished_stages=crush_unfinished(run_dir))
    if rd.result is not None:
        write_response_note(rd, note)
    return resp, note


# ---------------------------------------------------------------- what the run says at its end
#: an insertion short of its request by more than this is reported
INSERTION_SHORTFALL = 0.01


def record_insertion(run_dir: str | os.PathLike | RunDir) -> InsertionNote | None:
    """Requested grains (runplan.particle_count of the run's scene) and inserted grains (the largest
    thermo `atoms` value of the log: the count after insertion, before any loss; with breakage up to the
    first crush check, before fragments add grains), recorded in result.json
    `insertion` (its one writer) and, for random insertion by volume fraction of a completed run, in the
    cost store (cost.record_insertion). None when the log, the scene or result.json cannot be read."""
    from demdeck import cost

    rd = run_dir_of(run_dir)
    run_dir = rd.path
    try:
        scene = rd.scene
        result = rd.result
        thermo = rd.thermo
    except (ParseError, OSError, ValueError):
        return None
    if result is None or thermo is None or "atoms" not in thermo.columns or thermo.empty:
        return None
    requested = runplan.particle_count(scene)
    first_crush = _first_crush_step(run_dir)   # fragments of crush rounds are no inserted grains
    if first_crush is not None:
        thermo = thermo[thermo["step"] <= first_crush]
    inserted = int(thermo["atoms"].max()) if len(thermo) else 0
    note = InsertionNote(requested=requested, inserted=inserted,
                         shortfall=(requested - inserted) / requested if requested else 0.0)
    write_insertion(rd, note)
    vf = scene.insertion.volume_fraction
    if result.run.status == "completed" and vf is not None:
        cost.record_insertion(result.run.engine or "liggghts", vf, requested, inserted)
    return note


def finish_run(run_dir: str | os.PathLike | RunDir, table: pd.DataFrame | None, status: str) -> list[str]:
    """What `demdeck run` and each sweep case do after the stress tables: record the insertion, write the
    response table and the run's `answer`; returns the one-line warnings to print at the end (an
    insertion short by more than INSERTION_SHORTFALL, unsettled loading stages). For a run that did not
    complete, a response that cannot be read is skipped silently."""
    rd = run_dir_of(run_dir)
    warnings = []
    ins = record_insertion(rd)
    if ins is not None and ins.shortfall > INSERTION_SHORTFALL:
        warnings.append(f"insertion placed {ins.inserted} of {ins.requested} grains asked for "
                        f"({100 * ins.shortfall:.1f} % short; `demdeck estimate` predicts the count from "
                        f"measured insertions)")
    try:
        resp, note = _write_response(rd, table)
    except (ParseError, OSError, ValueError, KeyError) as exc:
        if status == "completed":
            warnings.append(f"no response table: {exc}")
        return warnings
    bad = note.unsettled_stages
    capped = rd.marks.capped
    creep = note.creep or {}
    drifting = unstable_stages(creep)
    cause = _timestep_cause(rd) if drifting else None   # a cap without a drift: a short stage
    if capped:
        warnings.append("unsettled: " + "; ".join(f"stage {k} hit its cap at step {v} before the servo settled"
                                               for k, v in capped.items())
                        + (" - not an answer (see the time step below: a higher cap would not help)" if cause else
                           " - not an answer (raise the cap: the stage's steps, duration_s or max_duration_s)"))
    bad = [b for b in bad if b not in capped]
    if bad and status == "completed":
        warnings.append(f"unsettled: loading stage(s) {', '.join(bad)} ended before the servo held its target; "
                        f"their rows in response.csv are not an answer (lengthen the stage)")
    small = core_too_small_sentence(resp, "stage")
    if small:
        warnings.append(small)
    if drifting:
        warnings.append("unstable: " + "; ".join(
            f"stage {k} went on compacting at held stress ({creep[k]['held_strain']:.2g} strain in "
            f"{creep[k]['held_s']:.2g} s, still {creep[k]['rate_per_s']:.2g} /s)" for k in drifting)
            + f" - a drift, not a settled answer (more than {CREEP_STRAIN_LIMIT:g} strain at constant stress)")
    if cause:
        warnings.append(cause)
    unfinished = note.crush_unfinished_stages
    if unfinished:
        warnings.append(f"breakage: stage(s) {', '.join(unfinished)} still crushed grains in their last crush "
                        f"round (breakage.max_rounds): their fines are a lower bound")
    growth = note.growth
    if growth is not None and not growth["ok"]:
        warnings.append(f"growth left a platen stress of {growth['residual_stress_pa']:.3g} Pa, "
                        f"{100 * growth['fraction']:.1f} % of the first target (allowed below "
                        f"{100 * GROWTH_RESIDUAL_LIMIT:g} %): lower insertion.grow_to_fraction")
    return warnings
