"""LIGGGHTS STL mesh dumps (``dump stl N post/wall_upper_*.stl <mesh fix id>``): wall positions.

LIGGGHTS writes ASCII STL (``solid LIGGGHTS_STL_EXPORT``), one file per dump step, vertices with 6
significant digits (``%g``), the mesh in its current (moved) position.  Each file is read once, into
memory, by the walk that checks its structure (facet count, ``endsolid`` present, every number a number;
binary STL: the byte count), because a cut file would otherwise give fewer facets silently; the walk's
triangles are the mesh (trimesh stays the reader of record in the tests: on every STL in tests/data the
walk gives trimesh's triangles, value for value, tests/parsers/test_stl_one_pass.py; reading each dump a
second time with trimesh cost the table its import, scipy included).  Damaged files raise ParseError
naming the file and line.

Wall position = centroid of the mesh's distinct vertices; along an axis, its projection on that axis.
"""

from __future__ import annotations

import logging
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParseError
from .common import bad_char, series, step_from_name, strict_float

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["StlWall", "read_stl", "mesh_centroid", "wall_position", "wall_position_series", "validate_stl",
           "unit_axis"]


def _check_ascii(path: Path, text: str) -> np.ndarray:
    """Triangles (n, 3, 3) of an ASCII STL, checking its structure line by line."""
    lines = text.split("\n")
    bad = bad_char(text)
    if bad is not None:
        what = "NUL bytes (damaged by a crash or a full disk?)" if bad[1] == "\0" else f"the character {bad[1]!r}"
        raise ParseError(path, f"{what} in an ASCII STL", bad[0])
    if not text.endswith("\n"):
        raise ParseError(path, "file does not end with a newline (truncated)", len(lines))
    tris: list[list[list[float]]] = []
    state = "solid"
    cur: list[list[float]] = []
    for i, raw in enumerate(lines, start=1):
        toks = raw.split()
        if not toks:
            continue
        kw = toks[0].lower()
        if state == "solid":
            if kw != "solid":
                raise ParseError(path, "ASCII STL must start with 'solid'", i)
            state = "body"
        elif state == "body":
            if kw == "facet":
                if len(toks) != 5 or toks[1].lower() != "normal":
                    raise ParseError(path, "expected 'facet normal nx ny nz'", i)
                _numbers(path, toks[2:], i)
                state, cur = "facet", []
            elif kw == "endsolid":
                state = "end"
            else:
                raise ParseError(path, f"expected 'facet' or 'endsolid', found {toks[0]!r}", i)
        elif state == "facet":
            if kw != "outer" or len(toks) != 2 or toks[1].lower() != "loop":
                raise ParseError(path, "expected 'outer loop'", i)
            state = "loop"
        elif state == "loop":
            if kw == "vertex":
                if len(toks) != 4:
                    raise ParseError(path, "expected 'vertex x y z'", i)
                cur.append(_numbers(path, toks[1:], i))
            elif kw == "endloop":
                if len(cur) != 3:
                    raise ParseError(path, f"facet has {len(cur)} vertices, expected 3", i)
                state = "endfacet"
            else:
                raise ParseError(path, f"expected 'vertex' or 'endloop', found {toks[0]!r}", i)
        elif state == "endfacet":
            if kw != "endfacet":
                raise ParseError(path, "expected 'endfacet'", i)
            tris.append(cur)
            state = "body"
        elif state == "end":
            raise ParseError(path, f"text after 'endsolid': {toks[0]!r}", i)
    if state != "end":
        raise ParseError(path, "file ends before 'endsolid' (truncated)", len(lines))
    if not tris:
        raise ParseError(path, "STL holds no facets")
    return np.array(tris, dtype=np.float64)


def _numbers(path: Path, toks: list[str], line: int) -> list[float]:
    try:
        vals = [strict_float(t) for t in toks]
    except ValueError:
        raise ParseError(path, f"not a number in {' '.join(toks)!r}", line) from None
    if not all(np.isfinite(vals)):
        raise ParseError(path, f"non-finite coordinate in {' '.join(toks)!r}", line)
    return vals


def _check_binary(path: Path, data: bytes) -> np.ndarray:
    if len(data) < 84:
        raise ParseError(path, f"binary STL shorter than its 84-byte header ({len(data)} bytes)")
    (n,) = struct.unpack("<I", data[80:84])
    if len(data) != 84 + 50 * n:
        raise ParseError(path, f"binary STL declares {n} facets ({84 + 50 * n} bytes) but has {len(data)} "
                               f"bytes (truncated or not STL)")
    if n == 0:
        raise ParseError(path, "STL holds no facets")
    rec = np.frombuffer(data, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                        count=n, offset=84)
    tris = rec["v"].astype(np.float64)
    if not np.all(np.isfinite(tris)):
        raise ParseError(path, "non-finite coordinate in binary STL")
    return tris


def validate_stl(path: str | os.PathLike) -> np.ndarray:
    """Check an STL file's structure and return its triangles, shape (n, 3, 3), float64."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ParseError(path, f"cannot read file: {e.strerror or e}") from None
    if not data:
        raise ParseError(path, "empty file")
    head = data[:512].lstrip()
    if head[:5].lower() == b"solid" and (b"facet" in data[:4096] or b"endsolid" in data[:4096]):
        return _check_ascii(path, data.decode("utf-8", errors="replace"))
    return _check_binary(path, data)


@dataclass(frozen=True)
class StlWall:
    """One STL dump: its step (from the name), facet count, vertex centroid (m), area (m2), and the
    area-weighted mean unit normal (orientation from the facet winding; ``normal_coherence`` is
    |sum of area-weighted normals| / area: 1 for a flat plate, near 0 for a closed or curved shape)."""

    path: Path
    step: int
    n_facets: int
    centroid_m: tuple[float, float, float]
    area_m2: float
    normal: tuple[float, float, float]
    normal_coherence: float


def _vertex_centroid(triangles: np.ndarray) -> np.ndarray:
    return np.unique(triangles.reshape(-1, 3), axis=0).mean(axis=0)


def mesh_centroid(path: str | os.PathLike) -> tuple[float, float, float]:
    """The vertex centroid (m) of an STL file of any name (a run's meshes/NAME.stl, no step in it)."""
    return tuple(float(v) for v in _vertex_centroid(validate_stl(path)))


def read_stl(path: str | os.PathLike) -> StlWall:
    """Read an STL dump (one read: the triangles of its structural check)."""
    path = Path(path)
    got = validate_stl(path)
    centroid = _vertex_centroid(got)
    cross = np.cross(got[:, 1] - got[:, 0], got[:, 2] - got[:, 0])
    areas = 0.5 * np.linalg.norm(cross, axis=1)
    area = float(areas.sum())
    nsum = 0.5 * cross.sum(axis=0)
    nmag = float(np.linalg.norm(nsum))
    normal = tuple(float(v) for v in (nsum / nmag if nmag > 0 else np.zeros(3)))
    return StlWall(path=path, step=step_from_name(path), n_facets=len(got),
                   centroid_m=tuple(float(v) for v in centroid), area_m2=area, normal=normal,
                   normal_coherence=nmag / area if area > 0 else 0.0)


def unit_axis(vector) -> np.ndarray:
    """The axis of a normal: the unit vector with the sign that makes its largest component positive
    (inward normals [0, 0, -1] and [0, 0, 1] both give the z axis)."""
    v = np.asarray(vector, dtype=np.float64)
    n = float(np.linalg.norm(v))
    if v.shape != (3,) or not np.isfinite(n) or n == 0:
        raise ValueError(f"not a usable normal vector: {vector!r}")
    v = v / n
    k = int(np.argmax(np.abs(v)))
    return -v if v[k] < 0 else v


def wall_position(path: str | os.PathLike, axis) -> float:
    """Position (m) of the wall in one STL dump along ``axis`` (sign-normalised, see :func:`unit_axis`)."""
    return float(np.dot(read_stl(path).centroid_m, unit_axis(axis)))


def wall_position_series(files: str | list[tuple[int, Path]], base: str | os.PathLike = ".",
                         axis=None) -> pd.DataFrame:
    """One row per STL dump, sorted numerically by step.

    Columns: step, x_m, y_m, z_m (vertex centroid), area_m2, n_facets, and position_m (centroid along
    ``axis``) when ``axis`` is given.
    """
    import pandas as pd   # here, not at the top: the deck linter reads meshes with this module, no tables

    items = series(files, base) if isinstance(files, str) else sorted(files)
    ax = unit_axis(axis) if axis is not None else None
    rows = []
    for step, p in items:
        w = read_stl(p)
        row = dict(step=step, x_m=w.centroid_m[0], y_m=w.centroid_m[1], z_m=w.centroid_m[2],
                   area_m2=w.area_m2, n_facets=w.n_facets)
        if ax is not None:
            row["position_m"] = float(np.dot(w.centroid_m, ax))
        rows.append(row)
    cols = ["step", "x_m", "y_m", "z_m", "area_m2", "n_facets"] + (["position_m"] if ax is not None else [])
    df = pd.DataFrame(rows, columns=cols)
    return df.astype({"step": np.int64, "n_facets": np.int64})


def _trimesh(path: Path):
    """The file as a trimesh mesh, unprocessed; ParseError if trimesh cannot read it."""
    import trimesh

    quiet = logging.getLogger("trimesh")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)  # trimesh logs a traceback before it raises on a damaged file
    try:
        return trimesh.load(path, file_type="stl", process=False, force="mesh")
    except Exception as e:  # trimesh raises various types on bad input
        raise ParseError(path, f"trimesh could not read the file: {e}") from None
    finally:
        quiet.setLevel(level)


def read_mesh_file(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, float]:
    """A user's mesh (an STL a deck reads, not a dump): (lower bounds, upper bounds, area), read with
    trimesh as the engine reads it (leniently: tutorials ship STLs without a final newline)."""
    path = Path(path)
    mesh = _trimesh(path)
    if len(mesh.faces) == 0:
        raise ParseError(path, "no triangles found")
    return np.asarray(mesh.bounds[0]), np.asarray(mesh.bounds[1]), float(mesh.area)
