"""`demdeck permeability`: registered on demdeck's parser by `add_commands(subparsers)` from
cli.build_parser."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from demdeck.errors import SceneError


def _axes(text: str) -> tuple[bool, bool, bool]:
    axes = [a.strip() for a in text.split(",") if a.strip()]
    if not axes or any(a not in ("x", "y", "z") for a in axes):
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of axes such as x,y or x,y,z")
    return tuple(a in axes for a in "xyz")


def cmd_permeability(args) -> int:
    import numpy as np

    from demdeck.products.permeability import DEFAULT_RESOLUTION, permeability
    from demdeck.scene.load import read_positions

    df = read_positions(args.positions, "positions")
    try:
        d = df["diameter_m"].to_numpy(dtype=float)
        xyz = df[["x_m", "y_m", "z_m"]].to_numpy(dtype=float)
    except ValueError:
        raise SceneError(f"positions: {args.positions} holds a value in diameter_m, x_m, y_m or z_m that is "
                         f"not a number") from None
    r = permeability(d, xyz, args.box[:3], args.box[3:], args.axis, args.periodic,
                     DEFAULT_RESOLUTION if args.resolution is None else args.resolution, walls=args.walls)
    out = {"permeability_m2": r.permeability_m2, "permeability_darcy": r.permeability_darcy,
           "porosity": r.porosity, "kozeny_carman_m2": r.kozeny_carman_m2,
           "pore_over_kozeny_carman": r.permeability_m2 / r.kozeny_carman_m2 if r.kozeny_carman_m2 > 0 else None,
           "beta_1_per_m": r.beta_1_per_m, "sauter_diameter_m": r.sauter_diameter_m, "method": r.method,
           "resolution": r.resolution, "resolution_means": "voxels per Sauter mean diameter",
           "voxels_per_smallest_diameter": r.voxels_per_smallest_diameter, "voxel_m": r.voxel_m,
           "shape": list(r.shape), "grains": r.grains, "axis": args.axis,
           "periodic": [a for a, p in zip("xyz", args.periodic) if p],
           "walls": [a for a, w in zip("xyz", args.walls) if w], "steps": r.steps,
           "converged": r.converged, "seconds": r.seconds}
    out = {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in out.items()}
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"permeability along {args.axis}: {r.permeability_m2:.4g} m^2 = {r.permeability_darcy:.4g} D "
              f"(Kozeny-Carman {r.kozeny_carman_m2:.4g} m^2 at porosity {r.porosity:.4f})")
        walls = ",".join(out["walls"])
        print(f"{r.grains} grains, {'x'.join(map(str, r.shape))} voxels of {r.voxel_m:.4g} m "
              f"({r.resolution:g} per Sauter diameter, {r.voxels_per_smallest_diameter:.3g} per smallest), "
              + (f"no-slip walls on {walls}, " if walls else "")
              + f"{r.steps} steps, {r.seconds:.3g} s; Forchheimer beta {r.beta_1_per_m:.4g} 1/m (Geertsma 1974)")
    if not r.converged:
        print("demdeck: warning: the flow did not reach a steady state in the steps allowed; the "
              "permeability is not final", file=sys.stderr)
        return 1
    return 0


#: the help text's numbers (products.permeability's MIN_RESOLUTION, MAX_RESOLUTION, DEFAULT_RESOLUTION; not
#: imported here: that module imports numpy and the scene models, seconds on every `demdeck --help`;
#: tests/products/test_permeability.py checks they agree)
RESOLUTION_HELP = "voxels per Sauter mean diameter, 4 to 64 (default 12)"


def add_commands(sub) -> None:
    p = sub.add_parser("permeability", help="permeability of the spheres of a positions CSV in a box, from a "
                                            "lattice-Boltzmann Stokes solve on their voxel image")
    p.add_argument("positions", type=Path, help="positions CSV (diameter_m, x_m, y_m, z_m; other columns "
                                                "ignored), as insertion.positions_file reads it")
    p.add_argument("--box", type=float, nargs=6, required=True, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                   help="the sample: lower and upper corners, m")
    p.add_argument("--periodic", type=_axes, default=(False, False, False), metavar="x,y,z",
                   help="the axes whose faces are periodic (default none: a closed face across the flow is a "
                        "free-slip mirror, a closed flow axis is solved beside its mirror image)")
    p.add_argument("--walls", type=_axes, default=(False, False, False), metavar="x,y",
                   help="the axes whose closed faces are the sample's own walls, no slip (a platen, a cell's "
                        "side wall; default none: every closed face across the flow is a cut, free slip)")
    p.add_argument("--axis", choices=("x", "y", "z"), default="x", help="flow direction (default x)")
    p.add_argument("--resolution", type=float, default=None, metavar="N", help=RESOLUTION_HELP)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_permeability)
