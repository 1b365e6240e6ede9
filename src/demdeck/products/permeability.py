"""Permeability of a sphere pack from its own pores: a Stokes solve by lattice Boltzmann on the pack's image.

- `permeability(diameters_m, centres_m, lo_m, hi_m, axis, periodic, resolution)`: the pack is voxelised
  (a voxel is solid when its centre lies in a grain; grains crossing a periodic face wrap round, those
  crossing a closed face are cut by it), and a linear (Stokes) D3Q19 lattice-Boltzmann solve with two
  relaxation times (Ginzburg's TRT with the "magic" product Lambda = 3/16, for which halfway bounce-back
  puts the no-slip wall midway between a fluid and a solid voxel whatever the viscosity) drives the fluid
  with a uniform body force along `axis` until the mean flux is steady: k = nu <u> / g, <u> the
  superficial velocity (fluid flux over the whole box), g the force per fluid volume (the pressure
  gradient). A closed face across the flow is a free-slip mirror (no wall drag from where the sample was
  cut), or, along the axes `walls` names, a wall (halfway bounce-back: no slip, the wall on the face; the
  platens of a pack solved across its whole gap); a closed face along the flow axis is made periodic by
  solving the pack beside its mirror image (twice the voxels). Verified against Zick & Homsy (1982),
  Kozeny-Carman and plane Poiseuille flow in docs/permeability.md.
- `forchheimer_beta_1_per_m(permeability_m2, porosity)`: the non-Darcy (inertial) coefficient from
  Geertsma's (1974) correlation.
- `random_pack(diameters_m, solid_fraction, seed)`: a random dense periodic pack (overlaps pushed apart),
  the random-pack check's geometry.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from demdeck import physics
from demdeck.errors import SceneError

AXES = "xyz"
METHOD = "lattice_boltzmann_trt_d3q19"
#: voxels per Sauter mean diameter, allowed range (at 4 a grain is a few voxels across; at 6 a dense random
#: pack's k is still 23 % above its value at 16: docs/permeability.md, resolution table)
MIN_RESOLUTION = 4.0
MAX_RESOLUTION = 64.0
#: default voxels per Sauter mean diameter (docs/permeability.md: a dense random pack's k 3.6 % above its
#: value at 16; 4.5 s of CPU for 64 grains)
DEFAULT_RESOLUTION = 12.0
#: at most this many voxels in one solve (an estimate, not measured: the float32 populations, their post-
#: collision copy and about four temporaries of their size, and the int64 streaming table: about 600 bytes
#: a fluid voxel, under 5 GB at most)
MAX_VOXELS = 8_000_000
#: the solve stops when the superficial velocity changes by less than this (relative) over CHECK_STEPS
#: steps (docs/permeability.md: the permeability then within 1e-4 of a 1e-6 stop)
TOLERANCE = 1e-4
CHECK_STEPS = 50
MAX_STEPS = 50_000
#: a pore space whose permeability is below this (in voxel side squared) is taken as closed
CLOSED_K_VOXELS = 1e-9

# D3Q19 lattice: velocities, weights, the opposite of each
_C = np.array([[0, 0, 0],
               [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1],
               [1, 1, 0], [-1, -1, 0], [1, -1, 0], [-1, 1, 0],
               [1, 0, 1], [-1, 0, -1], [1, 0, -1], [-1, 0, 1],
               [0, 1, 1], [0, -1, -1], [0, 1, -1], [0, -1, 1]], dtype=np.int64)
_W = np.array([1 / 3] + [1 / 18] * 6 + [1 / 36] * 12)
_OPP = np.array([int(np.flatnonzero((_C == -c).all(axis=1))[0]) for c in _C])
_LOOKUP = {tuple(v): q for q, v in enumerate(_C)}
#: TRT: tau+ sets the viscosity, tau- follows from Lambda = (tau+ - 1/2)(tau- - 1/2) = 3/16. The steady
#: state depends on Lambda only; tau+ = 1 reached it in the fewest steps on a dense random pack (0.7: 250,
#: 1: 400, 2: 850, 4: 1550 steps; simple cubic arrays prefer larger tau+), docs/permeability.md
_TAU_PLUS = 1.0
_MAGIC = 3.0 / 16.0
_TAU_MINUS = 0.5 + _MAGIC / (_TAU_PLUS - 0.5)
_NU = (_TAU_PLUS - 0.5) / 3.0


@dataclass(frozen=True)
class Permeability:
    permeability_m2: float
    porosity: float              # of the voxel image: the pore space the solve sees
    sauter_diameter_m: float
    kozeny_carman_m2: float      # physics.kozeny_carman_m2 at the image's porosity and the Sauter diameter
    beta_1_per_m: float          # forchheimer_beta_1_per_m(permeability_m2, porosity)
    resolution: float            # voxels per Sauter mean diameter
    voxels_per_smallest_diameter: float
    voxel_m: float
    shape: tuple[int, int, int]
    grains: int                  # grains with a voxel in the box
    steps: int
    converged: bool
    seconds: float
    method: str = METHOD

    @property
    def permeability_darcy(self) -> float:
        return physics.darcy(self.permeability_m2)


def voxelise(diameters_m, centres_m, lo_m, hi_m, shape, periodic) -> tuple[np.ndarray, int]:
    """Solid mask (True in a grain) of the box lo..hi on a grid of `shape` voxels (voxel centres tested),
    and how many grains cover a voxel of it."""
    lo, hi, n = np.asarray(lo_m, float), np.asarray(hi_m, float), np.asarray(shape)
    h = (hi - lo) / n
    solid = np.zeros(shape, dtype=bool)
    grains = 0
    for d, c in zip(np.asarray(diameters_m, float), np.asarray(centres_m, float).reshape(-1, 3)):
        r = d / 2
        ranges = []
        for a in range(3):
            idx = np.arange(math.floor((c[a] - r - lo[a]) / h[a] - 0.5), math.ceil((c[a] + r - lo[a]) / h[a]))
            if not periodic[a]:
                idx = idx[(idx >= 0) & (idx < n[a])]
            ranges.append(idx)
        if any(len(ix) == 0 for ix in ranges):
            continue
        dx, dy, dz = (((ix + 0.5) * h[a] + lo[a] - c[a]) for a, ix in enumerate(ranges))
        inside = dx[:, None, None] ** 2 + dy[None, :, None] ** 2 + dz[None, None, :] ** 2 <= r * r
        if inside.any():
            grains += 1
            wrapped = np.ix_(*(ix % n[a] for a, ix in enumerate(ranges)))
            if any(len(ix) > n[a] for a, ix in enumerate(ranges)):   # wider than a periodic box: images overlap
                np.logical_or.at(solid, wrapped, inside)
            else:
                solid[wrapped] |= inside
    return solid, grains


def _stream_index(solid: np.ndarray, periodic, walls=(False, False, False)) -> np.ndarray:
    """For each direction q and fluid voxel x, where the population arriving at x along c_q comes from,
    as a flat index into the post-collision populations (q' * n_fluid + fluid voxel): the upstream voxel
    x - c_q (wrapped across a periodic face), the mirrored direction at x itself across a closed face
    (specular reflection: free slip), or x's own opposite population where the upstream voxel is solid or
    beyond a closed face of an axis `walls` names (halfway bounce-back: no slip)."""
    shape = np.array(solid.shape)
    fluid = np.flatnonzero(~solid.ravel())
    nf = len(fluid)
    number = np.full(solid.size, -1, dtype=np.int64)
    number[fluid] = np.arange(nf)
    pos = np.stack(np.unravel_index(fluid, solid.shape), axis=1)
    index = np.empty((len(_C), nf), dtype=np.int64)
    for q, c in enumerate(_C):
        src = pos - c
        qs = np.full(nf, q)
        cs = np.broadcast_to(c, (nf, 3)).copy()
        beyond_wall = np.zeros(nf, dtype=bool)
        for a in range(3):
            if periodic[a]:
                src[:, a] %= shape[a]
            else:
                out = (src[:, a] < 0) | (src[:, a] >= shape[a])
                src[out, a] = pos[out, a]
                cs[out, a] = -cs[out, a]
                if walls[a]:
                    beyond_wall |= out
        mirrored = (cs != c).any(axis=1)
        qs[mirrored] = [_LOOKUP[tuple(v)] for v in cs[mirrored]]
        upstream = number[np.ravel_multi_index(src.T, solid.shape)]
        wall = (upstream < 0) | beyond_wall
        upstream[wall] = np.flatnonzero(wall)
        qs[wall] = _OPP[q]
        index[q] = qs * nf + upstream
    return index


def lattice_permeability(solid: np.ndarray, axis: int, periodic, tolerance: float = TOLERANCE,
                         max_steps: int = MAX_STEPS, walls=(False, False, False)) -> tuple[float, int, bool]:
    """Permeability in voxel units (voxel side 1) of the image, flow along `axis`: (k, steps, converged).
    A closed flow axis is solved on the image beside its mirror image, which makes it periodic; the closed
    faces of the axes `walls` names are no-slip walls, the others free-slip."""
    periodic = list(periodic)
    if not periodic[axis]:
        solid = np.concatenate([solid, np.flip(solid, axis=axis)], axis=axis)
        periodic[axis] = True
    if solid.all():
        return 0.0, 0, True
    flat = _stream_index(solid, periodic, walls).ravel()
    nf = len(flat) // len(_C)
    g = np.float32(1e-3)                          # force per fluid voxel (the scheme is linear: any size)
    cf = _C.astype(np.float32)                    # (19, 3)
    w = _W.astype(np.float32)[:, None]
    source = ((1.0 - 0.5 / _TAU_MINUS) * 3.0 * g * _W * _C[:, axis]).astype(np.float32)[:, None]
    half_force = np.zeros((3, 1), dtype=np.float32)
    half_force[axis] = g / 2                      # the force's half-step share of the momentum
    wp, wm = np.float32(1 / _TAU_PLUS), np.float32(1 / _TAU_MINUS)
    f = np.zeros((len(_C), nf), dtype=np.float32)  # deviation from rest: the linear scheme needs no density
    u_floor = CLOSED_K_VOXELS * float(g) / _NU
    u_prev, steps, converged = math.nan, 0, False
    while steps < max_steps:
        for _ in range(CHECK_STEPS):
            rho = f.sum(axis=0)
            j = np.einsum("qa,qn->an", cf, f) + half_force     # einsum: no BLAS threads on a shared machine
            fo = f[_OPP]
            post = (f - wp * (0.5 * (f + fo) - w * rho)
                    - wm * (0.5 * (f - fo) - 3.0 * w * np.einsum("qa,an->qn", cf, j)) + source)
            f = post.ravel()[flat].reshape(f.shape)
        steps += CHECK_STEPS
        u = (float(np.einsum("q,qn->", cf[:, axis], f, dtype=np.float64)) + nf * float(g) / 2) / solid.size
        if abs(u - u_prev) <= tolerance * max(abs(u), u_floor):
            converged = True
            break
        u_prev = u
    k = _NU * u / float(g)
    return (k if k > CLOSED_K_VOXELS else 0.0), steps, converged


def permeability(diameters_m, centres_m, lo_m, hi_m, axis: str = "x", periodic=(False, False, False),
                 resolution: float = DEFAULT_RESOLUTION, walls=(False, False, False)) -> Permeability:
    """The permeability of the spheres (diameters, centres, m) inside the box lo..hi for flow along `axis`,
    with periodic faces where `periodic` says (x, y, z), on a grid of `resolution` voxels per Sauter mean
    diameter (the voxels fit the box: each side is the nearest whole number of them). The closed faces of
    the axes `walls` says (x, y, z) are the sample's own walls, no slip (a platen, a cell's side wall); the
    other closed faces are cuts through a larger pack, free slip."""
    t0 = time.perf_counter()
    d = np.asarray(diameters_m, dtype=float).ravel()
    xc = np.asarray(centres_m, dtype=float).reshape(-1, 3)
    lo, hi = np.asarray(lo_m, dtype=float), np.asarray(hi_m, dtype=float)
    if axis not in AXES:
        raise SceneError(f"axis must be one of x, y, z, not {axis!r}")
    if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (hi > lo).all()):
        raise SceneError(f"box: each of X1 Y1 Z1 must exceed X0 Y0 Z0 (got {lo.tolist()} to {hi.tolist()})")
    bad = [AXES[j] for j in range(3) if walls[j] and (periodic[j] or AXES[j] == axis)]
    if bad:
        raise SceneError(f"walls: {', '.join(bad)} cannot be a wall axis: a wall is a closed face across the flow "
                         f"(not periodic, not the flow axis {axis})")
    if not MIN_RESOLUTION <= resolution <= MAX_RESOLUTION:
        raise SceneError(f"resolution must be {MIN_RESOLUTION:g} to {MAX_RESOLUTION:g} voxels per Sauter "
                         f"mean diameter, not {resolution:g}")
    if len(d) == 0 or not (np.isfinite(d).all() and (d > 0).all() and np.isfinite(xc).all()):
        raise SceneError("positions: need at least one grain, every diameter_m above 0 and every x_m, y_m, "
                         "z_m a finite number")
    d32 = float((d ** 3).sum() / (d ** 2).sum())
    shape = tuple(max(1, round(float(L) * resolution / d32)) for L in hi - lo)
    a = AXES.index(axis)
    voxels = math.prod(shape) * (1 if periodic[a] else 2)
    if voxels > MAX_VOXELS:
        top = math.floor(10 * resolution * (MAX_VOXELS / voxels) ** (1 / 3)) / 10
        fix = f"use a resolution of at most {top:g} or a smaller box" if top >= MIN_RESOLUTION else \
            f"use a smaller box (even {MIN_RESOLUTION:g} voxels per diameter are too many)"
        raise SceneError(f"resolution {resolution:g} makes {voxels} voxels in this box, above the "
                         f"{MAX_VOXELS} allowed: {fix}")
    solid, grains = voxelise(d, xc, lo, hi, shape, periodic)
    if not solid.any():
        raise SceneError(f"positions: no grain lies in the box at {resolution:g} voxels per diameter: with "
                         f"nothing to hold it the flow is unbounded")
    k_voxels, steps, converged = lattice_permeability(solid, a, periodic, walls=walls)
    h = float(np.prod((hi - lo) / np.asarray(shape)) ** (1 / 3))
    k = k_voxels * h * h
    n = 1.0 - float(solid.mean())
    return Permeability(
        permeability_m2=k, porosity=n, sauter_diameter_m=d32, kozeny_carman_m2=physics.kozeny_carman_m2(d32, n),
        beta_1_per_m=forchheimer_beta_1_per_m(k, n), resolution=float(resolution),
        voxels_per_smallest_diameter=float(d.min() / h), voxel_m=h, shape=shape, grains=grains, steps=steps,
        converged=converged, seconds=time.perf_counter() - t0)


# ---------------------------------------------------------------- non-Darcy flow
#: Geertsma, J. (1974) "Estimating the coefficient of inertial resistance in fluid flow through porous
#: media", SPE Journal 14(5):445-450 (Society of Petroleum Engineers): beta = 0.005 / (k^0.5 n^5.5) in SI
#: (beta 1/m, k m^2); in field units 4.85e4 / (n^5.5 k_mD^0.5) ft^-1 (Tiab & Donaldson, "Petrophysics",
#: Gulf Professional Publishing, eq. 7.116b), the same to 0.3 %
GEERTSMA_CONSTANT = 0.005


def forchheimer_beta_1_per_m(permeability_m2: float, porosity: float) -> float:
    """Forchheimer coefficient beta (1/m) in -dp/dx = mu u / k + beta rho u^2, Geertsma (1974):
    beta = 0.005 / (k^0.5 n^5.5). Presented for sandstone and carbonate reservoirs; used for propped
    fractures in the fracturing literature, not fitted on proppant packs (docs/permeability.md). NaN
    outside k > 0, 0 < n < 1."""
    if not (permeability_m2 > 0 and 0.0 < porosity < 1.0):
        return math.nan
    return GEERTSMA_CONSTANT / (math.sqrt(permeability_m2) * porosity ** 5.5)


# ---------------------------------------------------------------- a random dense pack
def random_pack(diameters_m, solid_fraction: float, seed: int = 1, overlap_tolerance: float = 1e-3,
                max_iterations: int = 20_000) -> tuple[np.ndarray, float]:
    """Centres (m) of the spheres in a periodic cube of side L (returned) holding them at `solid_fraction`:
    placed at random, then every overlapping pair pushed apart by half its overlap until no overlap is above
    `overlap_tolerance` of the smallest diameter (reaches 0.60 with 64 equal spheres in about 1500 passes;
    0.62 does not finish: random close packing is 0.64)."""
    d = np.asarray(diameters_m, dtype=float)
    side = float((math.pi / 6 * (d ** 3).sum() / solid_fraction) ** (1 / 3))
    x = np.random.default_rng(seed).uniform(0.0, side, (len(d), 3))
    contact = (d[:, None] + d[None, :]) / 2
    for _ in range(max_iterations):
        dx = x[:, None, :] - x[None, :, :]
        dx -= side * np.round(dx / side)
        dist = np.sqrt((dx ** 2).sum(axis=-1))
        np.fill_diagonal(dist, np.inf)
        overlap = np.clip(contact - dist, 0.0, None)
        if overlap.max() <= overlap_tolerance * d.min():
            return x, side
        x = (x + (0.5 * (overlap / dist)[:, :, None] * dx).sum(axis=1)) % side
    raise SceneError(f"random_pack: {len(d)} spheres did not separate at solid fraction {solid_fraction:g} in "
                     f"{max_iterations} passes (random close packing is about 0.64)")
