"""LIGGGHTS legacy VTK dumps: mesh walls (``dump mesh/gran/VTK``) and particles (``dump custom/vtk``).

LIGGGHTS 3.8 (Debian, VTK 9.1 inside) writes legacy ``# vtk DataFile Version 5.1`` POLYDATA, ASCII or,
with ``dump_modify ID binary yes``, BINARY (big-endian): ``POINTS n float`` (single precision: about 7
significant digits), ``POLYGONS``/``VERTICES`` with ``OFFSETS``/``CONNECTIVITY vtktypeint64``, and the
attributes as ``FIELD FieldData`` arrays.  meshio cannot read this; pyvista (VTK) can.

What ``normal_stress_average`` means (LIGGGHTS 3.8 source, ``mesh_module_stress.cpp`` /
``fix_mesh_surface_stress.cpp``, ``calc_total_force``; and checked on the fixtures): despite its name it
is **not** a time average.  Every step, each triangle i accumulates the force the particles exert on it,
f_i (reset each step); at the end of the step LIGGGHTS sets ``sigma_n(i) = |f_i . n_i| / A_i`` and
``sigma_t(i) = |f_i - (f_i . n_i) n_i| / A_i``, and the dump writes those values of the dump step as
``normal_stress_average`` and ``shear_stress_average`` (the "average" is over the element's area).  So:
per element, instantaneous (the dump step only), unsigned (``abs``: the code does not know which side
the particles are on), in Pa.  In ``tests/data/liggghts_run`` the sum of sigma_n*A over the upper plate
equals the thermo value of ``f_mesh_upper[3]`` printed at the same step to 7 digits.  Consequences:
the area-weighted mean sum(sigma_n*A)/sum(A) is the total normal-force magnitude over the total area
at the dump step; it equals |net normal force|/area only while no element is pulled or pushed from the
other side, and a chattering servo wall makes single dump steps noisy (use the every-step averages of
``fix ave/time`` for plateaus).  The ``area`` array is written only when the dump lists ``area``; the
``stress`` vector array (f_i/A_i, signed) only with ``stresscomponents``.  Without ``area`` the cell
areas are computed here from the points (single-precision points: relative error about 1e-7).

Binary dumps hold the same numbers: doubles exactly (ASCII prints 11 significant digits), points in the
same single precision.

Reading: pyvista reads the file; before that, this module walks the file's own structure (declared
sizes, byte lengths, token counts) and afterwards checks that what pyvista returned matches it, because
VTK's legacy reader silently returns short or cut values from a truncated file.  A damaged file raises
ParseError naming it (and the line, for ASCII).

Strictness the fuzz tests (tests/test_fuzz_parsers.py) showed is needed: the version line must read
``# vtk DataFile Version M.m`` (on one it cannot parse, VTK 9 falls back to the old cell layout and
crashed the process on binary cells); every binary blob ends with its newline (else a wrong declared
size shifts the arrays after it); ASCII numbers use C syntax only (numpy, like Python, takes ``1_0``);
and a mesh dump holds only triangles and only the arrays LIGGGHTS writes (:data:`MESH_ARRAYS`): a
damaged name would drop an array silently (areas then come from the points, force components vanish).
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ParseError
from . import bad_char, series, step_from_name

__all__ = ["MeshStress", "read_mesh_vtk", "mesh_stress", "mesh_stress_series", "read_particles_vtk",
           "vtk_kind", "validate_legacy_vtk", "LegacyVtk"]

_TYPES = {
    "float": "f4", "double": "f8", "int": "i4", "unsigned_int": "u4", "long": "i8",
    "unsigned_long": "u8", "short": "i2", "unsigned_short": "u2", "char": "i1", "unsigned_char": "u1",
    "bit": None, "vtktypeint64": "i8", "vtktypeuint64": "u8", "vtktypeint32": "i4",
    "vtktypeuint32": "u4", "vtkidtype": "i8",
}
_CELL_KINDS = ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS")
#: anything but the characters of C numbers (and nan/inf), in a run of ASCII tokens
_NOT_NUMBER_CHAR = re.compile(r"[^0-9eE+\-. naifNAIF]")
#: the cell (or, with `output interpolate`, point) arrays `dump mesh/gran/VTK` writes in LIGGGHTS 3.8,
#: for `stress id wear vel stresscomponents owner area aedges acorners nneighs` (checked by a run)
MESH_ARRAYS = frozenset({"normal_stress_average", "shear_stress_average", "stress", "meshid", "wear", "owner",
                         "area", "active_edges", "active_corners", "nneighs", "v"})
_VERSION = re.compile(r"# vtk DataFile Version ([0-9]{1,2})\.([0-9]{1,2})", re.ASCII)


@dataclass
class LegacyVtk:
    """The structure of a legacy VTK POLYDATA file, as declared and checked, with its values."""

    path: Path
    version: str
    binary: bool
    dataset: str
    points: np.ndarray                     # (n, 3), float64 copy of the stored values
    points_dtype: str                      # numpy code of the declared type ("f4" for LIGGGHTS)
    cells: dict[str, tuple[np.ndarray, np.ndarray]]   # kind -> (offsets, connectivity)
    cell_data: dict[str, np.ndarray]       # name -> (n_cells,) or (n_cells, ncomp)
    point_data: dict[str, np.ndarray]

    @property
    def n_points(self) -> int:
        return len(self.points)


class _Ascii:
    """Token stream over the ASCII body of a legacy file, with line numbers for errors."""

    def __init__(self, path: Path, text: str, first_line: int):
        self.path = path
        self.text = text
        self.first_line = first_line
        self.toks = text.split()
        self.i = 0

    def line(self) -> int | None:
        """Line of the current token (computed only when an error is reported)."""
        if not self.toks:
            return self.first_line
        target = min(self.i, len(self.toks) - 1)
        seen = 0
        for k, line in enumerate(self.text.split("\n")):
            seen += len(line.split())
            if seen > target:
                return self.first_line + k
        return self.first_line + self.text.count("\n")

    def fail(self, msg: str):
        raise ParseError(self.path, msg, self.line())

    def at_end(self) -> bool:
        return self.i >= len(self.toks)

    def word(self, what: str) -> str:
        if self.at_end():
            self.fail(f"file ends where {what} was expected (truncated)")
        w = self.toks[self.i]
        self.i += 1
        return w

    def peek(self) -> str | None:
        return None if self.at_end() else self.toks[self.i]

    def integer(self, what: str) -> int:
        w = self.word(what)
        try:
            v = int(w)
        except ValueError:
            self.i -= 1
            self.fail(f"expected an integer ({what}), found {w!r}")
        if v < 0:
            self.i -= 1
            self.fail(f"negative count {v} ({what})")
        return v

    def values(self, n: int, dtype: str, what: str) -> np.ndarray:
        left = len(self.toks) - self.i
        if left < n:
            self.i = len(self.toks)
            self.fail(f"{what}: {n} values declared, the file ends after {left} (truncated)")
        chunk = self.toks[self.i:self.i + n]
        bad = _NOT_NUMBER_CHAR.search(" ".join(chunk))
        try:
            if bad is not None:  # numpy (like Python) would take '1_0' as 10, and Unicode digits
                raise ValueError(bad.group())
            arr = np.array(chunk, dtype=np.float64)
        except ValueError:
            for k, t in enumerate(chunk):
                if _NOT_NUMBER_CHAR.search(t) or not _is_number(t):
                    self.i += k
                    self.fail(f"{what}: {t!r} is not a number")
            raise
        if dtype[0] in "iu":
            if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
                self.fail(f"{what}: non-integer value in an integer array")
        self.i += n
        return arr


class _Binary:
    """Byte walker over a BINARY legacy file (big-endian blobs between ASCII keyword lines)."""

    def __init__(self, path: Path, data: bytes, pos: int):
        self.path = path
        self.data = data
        self.pos = pos
        self._words: list[str] = []

    def fail(self, msg: str):
        raise ParseError(self.path, f"{msg} (at byte {self.pos})")

    def _fill(self) -> bool:
        while not self._words:
            if self.pos >= len(self.data):
                return False
            end = self.data.find(b"\n", self.pos)
            if end < 0:
                end = len(self.data)
            line = self.data[self.pos:end]
            self.pos = end + 1
            self._words = line.decode("ascii", errors="replace").split()
        return True

    def at_end(self) -> bool:
        return not self._fill()

    def word(self, what: str) -> str:
        if not self._fill():
            self.fail(f"file ends where {what} was expected (truncated)")
        return self._words.pop(0)

    def peek(self) -> str | None:
        return self._words[0] if self._fill() else None

    def integer(self, what: str) -> int:
        w = self.word(what)
        try:
            v = int(w)
        except ValueError:
            self.fail(f"expected an integer ({what}), found {w!r}")
        if v < 0:
            self.fail(f"negative count {v} ({what})")
        return v

    def values(self, n: int, dtype: str, what: str) -> np.ndarray:
        if self._words:
            self.fail(f"{what}: binary data expected after the keyword line, found {self._words[0]!r}")
        size = np.dtype(dtype).itemsize * n
        if self.pos + size > len(self.data):
            self.fail(f"{what}: {n} values ({size} bytes) declared, only {len(self.data) - self.pos} bytes "
                      f"left (truncated)")
        with np.errstate(invalid="ignore"):  # a signalling NaN in the bytes is still just a NaN
            arr = np.frombuffer(self.data, dtype=">" + dtype, count=n, offset=self.pos).astype(np.float64)
        self.pos += size
        if self.pos < len(self.data) and self.data[self.pos:self.pos + 1] == b"\n":
            self.pos += 1
        elif n and self.pos >= len(self.data):
            self.fail(f"{what}: file ends right after the data, without its newline (truncated)")
        elif n:
            # VTK ends every blob with a newline: without it the declared size does not match the bytes
            self.fail(f"{what}: no newline after the {size} bytes of data (wrong size or damaged file)")
        return arr


def _is_number(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def _indices(stream, arr: np.ndarray, what: str) -> np.ndarray:
    """Cell offsets or point indices as int64: finite whole numbers in range (a damaged type may have made
    them floats)."""
    if len(arr) and (not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > 2**62) or np.any(arr != np.round(arr))):
        stream.fail(f"{what}: values that are not cell or point indices")
    return arr.astype(np.int64)


def _dtype(stream, name: str) -> str:
    dt = _TYPES.get(name.lower())
    if dt is None:
        stream.fail(f"unsupported VTK data type {name!r}")
    return dt


def validate_legacy_vtk(path: str | os.PathLike) -> LegacyVtk:
    """Walk a legacy VTK POLYDATA file and check every declared size; return its values.

    Supports what LIGGGHTS writes (version 5.1 OFFSETS/CONNECTIVITY cells, FIELD arrays) and the older
    layout (version 3.0/4.x: one cell per line, SCALARS/VECTORS/NORMALS attributes).  Raises
    ParseError for anything truncated, miscounted or not POLYDATA.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ParseError(path, f"cannot read file: {e.strerror or e}") from None
    head_end = 0
    head: list[str] = []
    for _ in range(4):
        nl = data.find(b"\n", head_end)
        if nl < 0:
            raise ParseError(path, "file ends inside the 4-line legacy VTK header (truncated or not VTK)",
                             len(head) + 1)
        head.append(data[head_end:nl].decode("ascii", errors="replace").strip())
        head_end = nl + 1
        bad = bad_char(head[-1])
        if bad is not None:
            raise ParseError(path, f"the character {bad[1]!r} in the header", len(head))
    if not head[0].startswith("# vtk DataFile Version"):
        raise ParseError(path, "not a legacy VTK file (first line is not '# vtk DataFile Version ...')", 1)
    m = _VERSION.fullmatch(head[0])
    if m is None:
        # VTK's reader falls back to the pre-5 cell layout on a version it cannot parse, and then reads
        # binary cells as garbage (a damaged version line crashed VTK 9 in the fuzz tests): refuse it
        raise ParseError(path, f"unreadable version line {head[0]!r} (expected e.g. "
                               f"'# vtk DataFile Version 5.1')", 1)
    version = f"{m.group(1)}.{m.group(2)}"
    fmt = head[2].upper()
    if fmt not in ("ASCII", "BINARY"):
        raise ParseError(path, f"third line must be ASCII or BINARY, found {head[2]!r}", 3)
    ds = head[3].split()
    if len(ds) != 2 or ds[0].upper() != "DATASET":
        raise ParseError(path, f"fourth line must be 'DATASET <type>', found {head[3]!r}", 4)
    dataset = ds[1].upper()
    if dataset != "POLYDATA":
        raise ParseError(path, f"dataset is {dataset}, not POLYDATA (not a mesh or particle dump)", 4)

    binary = fmt == "BINARY"
    if not data.endswith(b"\n"):  # VTK ends every keyword line and every binary blob with a newline
        raise ParseError(path, "file does not end with a newline (truncated)",
                         None if binary else data.count(b"\n") + 1)
    if binary:
        s = _Binary(path, data, head_end)
    else:
        body = data[head_end:].decode("ascii", errors="replace")
        bad = bad_char(body)
        if bad is not None:  # VTK (C isspace) and Python would read "0.52" damaged to "0.5\x0c" as 0.5
            raise ParseError(path, f"the character {bad[1]!r} in an ASCII VTK file", bad[0] + 4)
        s = _Ascii(path, body, 5)
    new_cells = not version.startswith(("1.", "2.", "3.", "4."))

    points = None
    points_dtype = "f8"
    cells: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    cell_data: dict[str, np.ndarray] = {}
    point_data: dict[str, np.ndarray] = {}
    target: dict[str, np.ndarray] | None = None
    target_n = 0
    n_cells_total = 0
    seen_data: set[str] = set()

    def skip_metadata():
        # VTK >= 8 may write "METADATA" blocks; LIGGGHTS 3.8 does not.  Refuse them rather than guess.
        s.fail("METADATA blocks are not supported")

    while not s.at_end():
        kw = s.word("a section keyword").upper()
        if kw == "POINTS":
            if points is not None:
                s.fail("second POINTS section")
            n = s.integer("number of points")
            points_dtype = _dtype(s, s.word("points data type"))
            points = s.values(3 * n, points_dtype, "POINTS").reshape(n, 3)
        elif kw in _CELL_KINDS:
            if points is None:
                s.fail(f"{kw} before POINTS")
            a = s.integer(f"{kw} first count")
            b = s.integer(f"{kw} second count")
            if new_cells:
                if s.word("OFFSETS").upper() != "OFFSETS":
                    s.fail(f"{kw}: expected OFFSETS")
                offsets = _indices(s, s.values(a, _dtype(s, s.word("offsets type")), f"{kw} OFFSETS"), "OFFSETS")
                if s.word("CONNECTIVITY").upper() != "CONNECTIVITY":
                    s.fail(f"{kw}: expected CONNECTIVITY")
                conn = _indices(s, s.values(b, _dtype(s, s.word("connectivity type")), f"{kw} CONNECTIVITY"),
                                "CONNECTIVITY")
                if a == 0 or offsets[0] != 0 or np.any(np.diff(offsets) < 0) or offsets[-1] != b:
                    s.fail(f"{kw}: OFFSETS do not describe the {b} CONNECTIVITY entries")
            else:
                raw = s.values(b, "i8", kw).astype(np.int64)
                offsets_l, conn_l, k = [0], [], 0
                for _ in range(a):
                    if k >= len(raw):
                        s.fail(f"{kw}: fewer cells than the {a} declared")
                    m = int(raw[k])
                    conn_l.extend(raw[k + 1:k + 1 + m])
                    k += 1 + m
                    offsets_l.append(len(conn_l))
                if k != b or len(conn_l) != offsets_l[-1]:
                    s.fail(f"{kw}: cell list does not add up to the declared size {b}")
                offsets, conn = np.array(offsets_l, np.int64), np.array(conn_l, np.int64)
            if len(conn) and (conn.min() < 0 or conn.max() >= len(points)):
                s.fail(f"{kw}: CONNECTIVITY refers to a point that does not exist")
            cells[kw] = (offsets, conn)
            n_cells_total += len(offsets) - 1
        elif kw in ("CELL_DATA", "POINT_DATA"):
            if kw in seen_data:
                s.fail(f"second {kw} section")
            seen_data.add(kw)
            n = s.integer(f"{kw} count")
            if kw == "CELL_DATA":
                if n != n_cells_total:
                    s.fail(f"CELL_DATA {n} but the file has {n_cells_total} cells")
                target = cell_data
            else:
                if points is None or n != len(points):
                    s.fail(f"POINT_DATA {n} but the file has {0 if points is None else len(points)} points")
                target = point_data
            target_n = n
        elif kw == "FIELD":
            if target is None:
                s.fail("FIELD outside CELL_DATA/POINT_DATA")
            s.word("field name")
            k = s.integer("number of FIELD arrays")
            for _ in range(k):
                name = s.word("array name")
                ncomp = s.integer(f"components of {name}")
                ntup = s.integer(f"tuples of {name}")
                dt = _dtype(s, s.word(f"type of {name}"))
                if ntup != target_n:
                    s.fail(f"array {name!r} has {ntup} tuples, expected {target_n}")
                if ncomp < 1:
                    s.fail(f"array {name!r} has {ncomp} components")
                vals = s.values(ncomp * ntup, dt, f"array {name!r}")
                if name in target:
                    s.fail(f"array {name!r} appears twice")
                target[name] = vals if ncomp == 1 else vals.reshape(ntup, ncomp)
                if s.peek() is not None and s.peek().upper() == "METADATA":
                    skip_metadata()
        elif kw in ("SCALARS", "VECTORS", "NORMALS"):
            if target is None:
                s.fail(f"{kw} outside CELL_DATA/POINT_DATA")
            name = s.word(f"{kw} name")
            dt = _dtype(s, s.word(f"{kw} type"))
            ncomp = 3
            if kw == "SCALARS":
                ncomp = 1
                if s.peek() is not None and s.peek().isdigit():
                    ncomp = s.integer("SCALARS components")
                if s.word("LOOKUP_TABLE").upper() != "LOOKUP_TABLE":
                    s.fail("SCALARS without LOOKUP_TABLE")
                s.word("lookup table name")
            vals = s.values(ncomp * target_n, dt, f"{kw} {name!r}")
            target[name] = vals if ncomp == 1 else vals.reshape(target_n, ncomp)
        elif kw == "METADATA":
            skip_metadata()
        else:
            s.fail(f"unexpected keyword {kw!r}")

    if points is None:
        raise ParseError(path, "no POINTS section (truncated)")
    return LegacyVtk(path, version, binary, dataset, points, points_dtype, cells, cell_data, point_data)


def _pyvista_read(path: Path):
    import pyvista as pv

    muted = logging.root.manager.disable
    logging.disable(logging.CRITICAL)  # pyvista logs VTK's pipeline errors too; they become the ParseError
    try:
        with pv.vtk_verbosity("off"), pv.VtkErrorCatcher(send_to_logging=False) as catcher:
            try:
                mesh = pv.read(path)
            except Exception as e:  # VTK/pyvista raise various types on bad files
                raise ParseError(path, f"pyvista could not read the file: {e}") from None
    finally:
        logging.disable(muted)
    if catcher.error_events:
        ev = catcher.error_events[0]
        text = str(getattr(ev, "alert", None) or getattr(ev, "message", None) or ev).strip()
        raise ParseError(path, f"VTK reader error: {text}")
    return mesh


def _check_same(path: Path, ref: LegacyVtk, mesh) -> None:
    """pyvista's result must match the file's own structure, value for value."""
    if mesh.n_points != ref.n_points:
        raise ParseError(path, f"pyvista read {mesh.n_points} points, the file declares {ref.n_points}")
    expected = ref.points.astype(ref.points_dtype).astype(np.float64)
    if ref.n_points and not np.array_equal(np.asarray(mesh.points, dtype=np.float64), expected):
        raise ParseError(path, "pyvista's points differ from the file's values")
    for where, ours, theirs in (("cell", ref.cell_data, mesh.cell_data), ("point", ref.point_data, mesh.point_data)):
        for name, vals in ours.items():
            if name not in theirs:
                raise ParseError(path, f"pyvista did not read {where} array {name!r}")
            got = np.asarray(theirs[name], dtype=np.float64)
            if got.shape != vals.shape or not np.allclose(got, vals, rtol=1e-12, atol=0.0, equal_nan=True):
                raise ParseError(path, f"pyvista's {where} array {name!r} differs from the file's values")


def vtk_kind(path: str | os.PathLike) -> str:
    """Sniff a legacy VTK file: ``"mesh"`` (POLYDATA with POLYGONS), ``"particles"`` (POLYDATA with
    VERTICES, or no points at all: LIGGGHTS' dump before any particle exists), or ``"other"``
    (e.g. the RECTILINEAR_GRID bounding-box files ``custom/vtk`` writes next to the particles).

    Reads only until the first cell section, so it is cheap on large particle dumps.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            head = fh.read(4096)
            lines = head.split(b"\n")
            if len(lines) < 5 or not lines[0].startswith(b"# vtk DataFile"):
                return "other"
            if lines[3].split()[-1:] != [b"POLYDATA"]:
                return "other"
            pts = lines[4].split()
            if len(pts) >= 2 and pts[0] == b"POINTS" and pts[1] == b"0":
                return "particles"
            buf = head
            while True:
                for kw, kind in ((b"\nPOLYGONS ", "mesh"), (b"\nVERTICES ", "particles")):
                    if kw in buf:
                        return kind
                chunk = fh.read(1 << 20)
                if not chunk:
                    return "other"
                buf = buf[-16:] + chunk
    except OSError as e:
        raise ParseError(path, f"cannot read file: {e.strerror or e}") from None


def read_mesh_vtk(path: str | os.PathLike):
    """Read a mesh dump (``dump mesh/gran/VTK ... stress``) with pyvista, validated; returns PolyData.

    Raises ParseError if the file is damaged, holds no triangles, or lacks ``normal_stress_average``
    / ``shear_stress_average``.
    """
    path = Path(path)
    ref = validate_legacy_vtk(path)
    if "POLYGONS" not in ref.cells or len(ref.cells["POLYGONS"][0]) < 2:
        raise ParseError(path, "no POLYGONS: not a mesh dump (a particle dump?)")
    offsets = ref.cells["POLYGONS"][0]
    if np.any(np.diff(offsets) != 3):
        raise ParseError(path, "mesh dump holds a polygon that is not a triangle")
    others = sorted(set(ref.cells) - {"POLYGONS"})
    if others:
        raise ParseError(path, f"mesh dump holds {others[0]} cells besides its triangles")
    unknown = sorted((set(ref.cell_data) | set(ref.point_data)) - MESH_ARRAYS)
    if unknown:
        # a damaged name ('areU') would otherwise drop the array silently (areas then come from the
        # points, stress components go missing)
        raise ParseError(path, f"array {unknown[0]!r} is not one that LIGGGHTS mesh dumps write "
                               f"({', '.join(sorted(MESH_ARRAYS))})")
    for name in ("normal_stress_average", "shear_stress_average"):
        if name not in ref.cell_data:
            raise ParseError(path, f"no cell array {name!r}: dump the mesh with the 'stress' keyword")
    mesh = _pyvista_read(path)
    _check_same(path, ref, mesh)
    return mesh


@dataclass(frozen=True)
class MeshStress:
    """Area-weighted stresses of one mesh dump (see the module docstring for their meaning).

    ``normal_stress_pa`` = sum(sigma_n,i * A_i) / sum(A_i), ``shear_stress_pa`` likewise with sigma_t:
    unsigned, the dump step only.  ``force_n``: sum of the signed ``stress`` vectors times area (the net
    force on the mesh, N) when the dump has ``stresscomponents``, else None.
    """

    path: Path
    step: int
    n_cells: int
    area_m2: float
    normal_stress_pa: float
    shear_stress_pa: float
    area_from_file: bool
    force_n: tuple[float, float, float] | None


def triangle_areas(points: np.ndarray, conn: np.ndarray) -> np.ndarray:
    """Areas of triangles given as a flat connectivity list (3 indices per triangle), in float64."""
    p = np.asarray(points, dtype=np.float64)[np.asarray(conn).reshape(-1, 3)]
    with np.errstate(invalid="ignore", over="ignore"):  # non-finite points: a non-finite area, refused after
        return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def mesh_stress(path: str | os.PathLike) -> MeshStress:
    """Area-weighted normal and shear stress, total area and cell count of one mesh dump."""
    path = Path(path)
    mesh = read_mesh_vtk(path)
    cd = mesh.cell_data
    if "area" in cd:
        area = np.asarray(cd["area"], dtype=np.float64)
        from_file = True
    else:
        conn = np.asarray(mesh.faces).reshape(-1, 4)[:, 1:]
        area = triangle_areas(mesh.points, conn)
        from_file = False
    total = float(area.sum())
    if not np.isfinite(total) or total <= 0:
        raise ParseError(path, f"mesh area is {total:g} m2")
    sn = np.asarray(cd["normal_stress_average"], dtype=np.float64)
    st = np.asarray(cd["shear_stress_average"], dtype=np.float64)
    force = None
    with np.errstate(over="ignore", invalid="ignore"):  # what the file holds, even 1e308 x an area
        if "stress" in cd:
            vec = np.asarray(cd["stress"], dtype=np.float64).reshape(-1, 3)
            force = tuple(float(v) for v in (vec * area[:, None]).sum(axis=0))
        normal, shear = float((sn * area).sum() / total), float((st * area).sum() / total)
    return MeshStress(path=path, step=step_from_name(path), n_cells=int(mesh.n_cells), area_m2=total,
                      normal_stress_pa=normal, shear_stress_pa=shear, area_from_file=from_file, force_n=force)


def mesh_stress_series(files: str | list[tuple[int, Path]], base: str | os.PathLike = ".") -> pd.DataFrame:
    """:func:`mesh_stress` of every file of a series, one row per step, sorted numerically by step.

    ``files`` is a dump pattern (``"post/mesh_lower_*.vtk"``, relative to ``base``) or the
    ``(step, path)`` list of :func:`demdeck.parsers.series`.  Columns: step, normal_stress_pa,
    shear_stress_pa, area_m2, n_cells.
    """
    items = series(files, base) if isinstance(files, str) else sorted(files)
    rows = []
    for step, p in items:
        ms = mesh_stress(p)
        rows.append((step, ms.normal_stress_pa, ms.shear_stress_pa, ms.area_m2, ms.n_cells))
    df = pd.DataFrame(rows, columns=["step", "normal_stress_pa", "shear_stress_pa", "area_m2", "n_cells"])
    return df.astype({"step": np.int64, "n_cells": np.int64})


_VECTOR_SUFFIX = ("x", "y", "z")


def read_particles_vtk(path: str | os.PathLike, *, require_attributes: bool = True) -> pd.DataFrame:
    """A particle dump (``dump custom/vtk``) as a DataFrame, one row per particle.

    Columns: ``step`` (from the file name), ``x``, ``y``, ``z`` (from POINTS, single precision), then
    each point array: scalars by name (``id``, ``type``, ``radius``), 3-vectors split with x/y/z
    suffixes (``v`` -> ``vx vy vz``, ``f`` -> ``fx fy fz``, ``omega`` -> ``omegax ...``).  ``id`` and
    ``type`` are integers.  A dump written before any particle exists gives an empty table.

    A file with points but no attribute arrays is refused (``require_attributes``): a file cut right
    after its cell section is otherwise indistinguishable from a dump of positions only.
    """
    path = Path(path)
    ref = validate_legacy_vtk(path)
    if "POLYGONS" in ref.cells:
        raise ParseError(path, "has POLYGONS: a mesh dump, not a particle dump")
    n = ref.n_points
    if n:
        if "VERTICES" not in ref.cells or len(ref.cells["VERTICES"][0]) - 1 != n:
            raise ParseError(path, "particle dump must have one VERTICES cell per point")
        if require_attributes and not ref.point_data:
            raise ParseError(path, "particle dump has no attribute arrays (truncated after its cells?)")
        mesh = _pyvista_read(path)
        _check_same(path, ref, mesh)
        pts = np.asarray(mesh.points, dtype=np.float64)
        data = {k: np.asarray(mesh.point_data[k]) for k in ref.point_data}
    else:
        pts = np.zeros((0, 3))
        data = {}
    cols: dict[str, np.ndarray] = {"step": np.full(n, step_from_name(path), dtype=np.int64),
                                   "x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    for name, arr in data.items():
        if arr.ndim == 1:
            cols[name] = arr.astype(np.int64) if name in ("id", "type") else arr.astype(np.float64)
        else:
            suffixes = _VECTOR_SUFFIX if arr.shape[1] == 3 else [f"_{k}" for k in range(arr.shape[1])]
            for k, suf in enumerate(suffixes):
                cols[f"{name}{suf}"] = arr[:, k].astype(np.float64)
    return pd.DataFrame(cols)
