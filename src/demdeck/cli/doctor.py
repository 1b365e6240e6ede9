"""`demdeck doctor`: which engines are here, their versions, and how to get what is missing."""

from __future__ import annotations

import importlib.metadata as md
import sys

from demdeck.errors import DemError


def report() -> tuple[list[str], bool]:
    from demdeck.engines.liggghts.runner import liggghts_binary, liggghts_version, openmpi_launcher

    lines, ok = [f"python {sys.version.split()[0]} at {sys.executable}"], True
    try:
        exe = liggghts_binary()
        lines.append(f"ok      LIGGGHTS {liggghts_version() or '(version not printed)'} at {exe}")
    except DemError as exc:
        ok = False
        lines.append(f"missing LIGGGHTS: {exc}")
    try:
        lines.append(f"ok      OpenMPI launcher for LIGGGHTS --np: {openmpi_launcher()}")
    except DemError as exc:
        lines.append(f"missing {exc} (needed only for --np > 1)")
    try:
        from demdeck.engines.lammps.loader import lammps_info

        info = lammps_info()
        lines.append(f"ok      LAMMPS {info['version']} (Python module, MPI: {info['mpi']}, "
                     f"GRANULAR: {'yes' if info['granular'] else 'NO'})")
        ok = ok and info["granular"]
    except DemError as exc:
        lines.append(f"missing LAMMPS: {exc}")
    except ImportError:
        lines.append("missing LAMMPS backend module (not installed in this demdeck)")
    for pkg in ("pyvista", "vtk", "trimesh", "pandas", "pyarrow", "jinja2", "pydantic", "matplotlib"):
        try:
            lines.append(f"ok      {pkg} {md.version(pkg)}")
        except md.PackageNotFoundError:
            ok = False
            lines.append(f"missing {pkg}: pip install {pkg} (or `make setup`)")
    return lines, ok
