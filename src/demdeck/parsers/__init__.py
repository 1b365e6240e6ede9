"""Parsers of engine outputs, one module per format; every table they return has a ``step`` column.

- ``log``: LIGGGHTS/LAMMPS logs (thermo blocks, banner, timesteps, ERROR lines, lost atoms, NaN).
- ``vtk``: LIGGGHTS legacy VTK dumps (mesh stress and particles), validated; series read on all cores.
- ``stl``: LIGGGHTS STL mesh dumps (wall position), read with trimesh and validated.
- ``avetime``: ``fix ave/time`` output files.

Malformed input raises :class:`demdeck.errors.ParseError` naming the file (and line where known).

The helpers the format modules share (series discovery by the step number in a file name, strict
number tokens) are in ``common``. ``read(path, kind)`` is the one entry point by format.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

from .common import (BAD_TEXT_CHAR, FLOAT_RE, INT_RE, bad_char, group_series, is_float, nul_line, read_text, series,
                     step_from_name, strict_float, strict_int)

#: where each format reader lives: imported on first use (PEP 562), so that a tool reading one format (the
#: deck linter reads STL meshes) does not import the others' libraries (pandas: about half a second)
_HOME = {"read_avetime": "avetime",
         **dict.fromkeys(("Log", "first_nan", "lost_atoms", "read_log", "read_thermo"), "log"),
         **dict.fromkeys(("StlWall", "read_stl", "wall_position", "wall_position_series"), "stl"),
         **dict.fromkeys(("MeshStress", "mesh_stress", "mesh_stress_series", "read_mesh_vtk", "read_particles_series",
                          "read_particles_vtk", "vtk_kind"), "vtk")}

__all__ = ["read", "step_from_name", "series", "group_series", "read_text", "strict_float", "strict_int", "is_float",
           "bad_char", "nul_line", "BAD_TEXT_CHAR", "FLOAT_RE", "INT_RE", *_HOME]


def __getattr__(name: str):
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
    globals()[name] = value
    return value


#: what `read` reads, by kind
KINDS = ("log", "avetime", "mesh_vtk", "particles_vtk", "stl", "lammps_dump", "dump")


def read(path: str | os.PathLike, kind: str, **options):
    """One reader per format behind one call: ``log`` (a Log), ``avetime`` (needs ``columns=``), ``mesh_vtk``
    (MeshStress), ``particles_vtk``, ``stl`` (StlWall), ``lammps_dump`` and ``dump`` (text dumps) as tables."""
    from . import avetime, dump, log, stl, vtk

    readers = {"log": log.read_log, "avetime": avetime.read_avetime, "mesh_vtk": vtk.mesh_stress,
               "particles_vtk": vtk.read_particles_vtk, "stl": stl.read_stl, "lammps_dump": dump.read_lammps_dump,
               "dump": dump.read_dump}
    if kind not in readers:
        raise ValueError(f"kind must be one of {', '.join(KINDS)} (got {kind!r})")
    return readers[kind](Path(path), **options)
