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

Reading: each dump is read once, into memory (one ``read_bytes``), and everything comes from those
bytes: the walk of the file's own structure (declared sizes, byte lengths, token counts) and the numbers
of record.  The walk is the check, because VTK's legacy reader silently returns short or cut values from
a truncated file; a damaged file raises ParseError naming it (and the line, for ASCII).  The numbers:

- BINARY: each block is one ``np.frombuffer`` of the bytes the walk has just measured (big-endian, the
  declared type), so checking and decoding are the same pass.  VTK is not needed to read them: the
  second read by VTK (the vtkDataSetReader ``pyvista.read`` sets up) that this module used to make took
  over twice the walk's time per platen dump, and importing pyvista 0.8 s per process (in each worker of
  a pool too): ``demdeck table`` took twice as long as a bare pyvista loop (BENCHMARKS.md, "Parsing").
- ASCII: the walk parses each numeric block in one pyarrow call (C++, correctly rounded, the C syntax
  only), after checking the block's characters.

VTK stays the reader of record in the tests: on every dump in tests/data, ASCII and binary, the walk's
points, cells and arrays equal VTK's value for value, and the tables (:func:`mesh_stress`,
:func:`read_particles_vtk`) equal the ones computed from what VTK reads (tests/parsers/test_vtk_speed.py,
tests/parsers/test_vtk_one_pass.py).  :func:`check_against_vtk` runs that check on any file;
:func:`read_mesh_vtk` returns what VTK reads (pyvista's PolyData), checked against the walk.  Neither is
on the path of the tables: this module imports no pyvista and no VTK (and pyarrow for ASCII dumps only).

Numbers are held as their declared type holds them: ``float`` (POINTS) in single precision; integers
exact, in the range of their type and within 2**53 (exact in the tables' float64) and, in ASCII,
written as integers (C's printf never writes ``5.0`` or ``+5`` for one).  ``nan`` and ``inf`` (a
blown-up run) are read as such in both formats.

Series (:func:`mesh_stress_series`, :func:`read_particles_series`) large enough to pay for it are read
by a pool of workers, one per core: threads for particle dumps (their time is pyarrow's, which runs
without the GIL, and a process would have to send the large arrays back through a pipe), processes
for mesh dumps (small files: their time is the walk's Python, their results a few numbers), and only
for series expected to take :data:`PROCESS_FACTOR` times longer than a pool of threads needs.

Strictness the fuzz tests (tests/test_fuzz_parsers.py) showed is needed: the version line must read
``# vtk DataFile Version M.m`` (on one it cannot parse, VTK 9 falls back to the old cell layout and
crashed the process on binary cells); every binary blob ends with its newline (else a wrong declared
size shifts the arrays after it); ASCII numbers use C syntax only (numpy, like Python, takes ``1_0``);
and a mesh dump holds only triangles and only the arrays LIGGGHTS writes (:data:`MESH_ARRAYS`): a
damaged name would drop an array silently (areas then come from the points, force components vanish).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import re
import sys
import threading
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParseError
from .common import bad_char, is_float, series, step_from_name

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["MeshStress", "read_mesh_vtk", "mesh_stress", "mesh_stress_series", "read_particles_vtk",
           "read_particles_series", "vtk_kind", "validate_legacy_vtk", "check_against_vtk", "LegacyVtk"]

_TYPES = {
    "float": "f4", "double": "f8", "int": "i4", "unsigned_int": "u4", "long": "i8",
    "unsigned_long": "u8", "short": "i2", "unsigned_short": "u2", "char": "i1", "unsigned_char": "u1",
    "bit": None, "vtktypeint64": "i8", "vtktypeuint64": "u8", "vtktypeint32": "i4",
    "vtktypeuint32": "u4", "vtkidtype": "i8",
}
_CELL_KINDS = ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS")
#: held while VTK reads (series may be read by threads)
_VTK_LOCK = threading.Lock()
#: the vtkPolyData method that returns each kind of cells
_CELL_GETTERS = {"VERTICES": "GetVerts", "LINES": "GetLines", "POLYGONS": "GetPolys", "TRIANGLE_STRIPS": "GetStrips"}
#: per integer type, the integers it holds that float64 (the tables' type) holds exactly too
_INT_RANGES = {dt: (max(int(np.iinfo(dt).min), -2**53), min(int(np.iinfo(dt).max), 2**53))
               for dt in set(_TYPES.values()) if dt is not None and dt[0] in "iu"}
#: the characters of C numbers (and nan/inf): a numeric block's tokens hold no other
_NUMBER_CHARS = b"0123456789eE+-.naifNAIF"
#: the bytes of an ASCII VTK file that no character of :data:`demdeck.parsers.BAD_TEXT_CHAR` decodes from
_PLAIN_ASCII = bytes(range(0x20, 0x7f)) + b"\t\n\r"
#: an integer as C's printf writes it (the syntax pyarrow's integer parser takes)
_C_INT = re.compile(r"-?[0-9]+", re.ASCII)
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
    points: np.ndarray                     # (n, 3) float64: the values as the declared type holds them
    points_dtype: str                      # numpy code of the declared type ("f4" for LIGGGHTS)
    cells: dict[str, tuple[np.ndarray, np.ndarray]]   # kind -> (offsets, connectivity)
    cell_data: dict[str, np.ndarray]       # name -> (n_cells,) or (n_cells, ncomp), float64 likewise
    point_data: dict[str, np.ndarray]

    @property
    def n_points(self) -> int:
        return len(self.points)


class _Ascii:
    """Token stream over the ASCII body of a legacy file, with line numbers for errors.

    pyarrow splits the body into tokens and parses each numeric block in C++ (correctly rounded;
    on the C-number alphabet it takes exactly what Python's float() takes), so no number passes
    through Python one by one.  The body holds no whitespace but space, tab, CR and LF here
    (:func:`bad_char` ran first), where pyarrow and ``bytes.split`` cut the same tokens.
    """

    def __init__(self, path: Path, data: bytes, start: int, first_line: int):
        import pyarrow as pa  # here, not at the top: binary dumps (demdeck's) never need it
        import pyarrow.compute as pc

        self.path = path
        self.body = memoryview(data)[start:]  # UTF-8; first_line is its first line
        self.first_line = first_line
        # data[start:] as one string, without copying it; the split gives an empty token before leading
        # and after trailing whitespace (str.split gives none)
        body = pa.LargeStringArray.from_buffers(1, pa.py_buffer(np.array([start, len(data)], np.int64)),
                                                pa.py_buffer(data))
        toks = pc.ascii_split_whitespace(body).flatten()
        lo, hi = 0, len(toks)
        if hi and toks[0].as_py() == "":
            lo = 1
        if hi > lo and toks[hi - 1].as_py() == "":
            hi -= 1
        self.toks = toks.slice(lo, hi - lo)
        self.n = len(self.toks)
        self.i = 0

    def line(self) -> int | None:
        """Line of the current token (computed only when an error is reported)."""
        if not self.n:
            return self.first_line
        target = min(self.i, self.n - 1)
        seen = 0
        body = self.body.tobytes()
        for k, line in enumerate(body.split(b"\n")):
            seen += len(line.split())
            if seen > target:
                return self.first_line + k
        return self.first_line + body.count(b"\n")

    def fail(self, msg: str):
        raise ParseError(self.path, msg, self.line())

    def at_end(self) -> bool:
        return self.i >= self.n

    def word(self, what: str) -> str:
        if self.at_end():
            self.fail(f"file ends where {what} was expected (truncated)")
        w = self.toks[self.i].as_py()
        self.i += 1
        return w

    def peek(self) -> str | None:
        return None if self.at_end() else self.toks[self.i].as_py()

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
        """The next `n` tokens as numbers of the declared type (as float64): floats in C syntax, rounded
        to single precision for "f4"; integers in C integer syntax, in the range of their type."""
        left = self.n - self.i
        if left < n:
            self.i = self.n
            self.fail(f"{what}: {n} values declared, the file ends after {left} (truncated)")
        import pyarrow as pa
        import pyarrow.compute as pc

        chunk = self.toks.slice(self.i, n)
        offsets = np.frombuffer(chunk.buffers()[1], dtype=np.int64)
        chars = chunk.buffers()[2][offsets[chunk.offset]:offsets[chunk.offset + n]].to_pybytes() if n else b""
        arr = None
        # numpy and Python would take '1_0' as 10, and Unicode digits: only the C-number alphabet passes
        if not chars.translate(None, _NUMBER_CHARS):
            try:
                if dtype[0] in "iu":
                    ints = pc.cast(chunk, pa.int64()).to_numpy(zero_copy_only=False)
                    lo, hi = _INT_RANGES[dtype]
                    if not n or (ints.min() >= lo and ints.max() <= hi):
                        arr = ints.astype(np.float64)
                else:
                    arr = pc.cast(chunk, pa.float64()).to_numpy(zero_copy_only=False, writable=True)
                    if dtype == "f4":
                        with np.errstate(over="ignore"):  # beyond single precision: inf, as the type holds it
                            arr = arr.astype(np.float32).astype(np.float64)
            except pa.ArrowInvalid:
                pass
        if arr is None:
            self._diagnose(chunk, dtype, what)
        self.i += n
        return arr

    def _diagnose(self, chunk, dtype: str, what: str):
        """Fail at the first token of `chunk` that is not a number of type `dtype`."""
        lo, hi = _INT_RANGES.get(dtype, (None, None))
        for k, t in enumerate(chunk.to_pylist()):
            if not is_float(t):
                msg = f"{what}: {t!r} is not a number"
            elif lo is not None and _C_INT.fullmatch(t) is None:
                msg = f"{what}: {t!r} is not an integer (as C writes one), in an integer array"
            elif lo is not None and not lo <= int(t) <= hi:
                msg = f"{what}: {t} is out of range for its type (or beyond 2**53)"
            else:
                continue
            self.i += k
            self.fail(msg)
        self.fail(f"{what}: values that are not numbers of type {dtype}")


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


def _indices(stream, arr: np.ndarray, dtype: str, what: str) -> np.ndarray:
    """Cell offsets or point indices as int64: finite whole numbers in range (a damaged type may have made
    them floats; an integer type holds only whole numbers, so only its range is checked)."""
    if len(arr):
        lo, hi = float(arr.min()), float(arr.max())  # NaN if any is NaN
        if not (-2**62 <= lo and hi <= 2**62) or (dtype[0] not in "iu" and np.any(arr != np.round(arr))):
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
        body, start = data, head_end
        if data.translate(None, _PLAIN_ASCII):  # a byte other than printable ASCII, tab, CR, LF: look closer
            text = data[head_end:].decode("ascii", errors="replace")
            bad = bad_char(text)
            if bad is not None:  # VTK (C isspace) and Python would read "0.52" damaged to "0.5\x0c" as 0.5
                raise ParseError(path, f"the character {bad[1]!r} in an ASCII VTK file", bad[0] + 4)
            body, start = text.encode(), 0  # other non-ASCII bytes as U+FFFD: never part of a number or keyword
        s = _Ascii(path, body, start, 5)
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
                dt = _dtype(s, s.word("offsets type"))
                offsets = _indices(s, s.values(a, dt, f"{kw} OFFSETS"), dt, "OFFSETS")
                if s.word("CONNECTIVITY").upper() != "CONNECTIVITY":
                    s.fail(f"{kw}: expected CONNECTIVITY")
                dt = _dtype(s, s.word("connectivity type"))
                conn = _indices(s, s.values(b, dt, f"{kw} CONNECTIVITY"), dt, "CONNECTIVITY")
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


def _vtk_read(path: Path):
    """The file as VTK's legacy reader reads it: the vtkDataSetReader that ``pyvista.read`` sets up,
    without pyvista's wrapping (a third of the time); VTK's errors become the ParseError."""
    import pyvista as pv
    from vtkmodules.vtkCommonDataModel import vtkPolyData
    from vtkmodules.vtkIOLegacy import vtkDataSetReader

    with _VTK_LOCK:  # the error catcher, VTK's verbosity and logging.disable are global
        muted = logging.root.manager.disable
        logging.disable(logging.CRITICAL)  # pyvista logs VTK's pipeline errors too; they become the ParseError
        try:
            with pv.vtk_verbosity("off"), pv.VtkErrorCatcher(send_to_logging=False) as catcher:
                try:
                    reader = vtkDataSetReader()
                    reader.SetFileName(str(path))
                    for what in ("Scalars", "ColorScalars", "Normals", "TCoords", "Vectors", "Fields", "Tensors"):
                        getattr(reader, f"ReadAll{what}On")()
                    reader.Update()
                    data = reader.GetOutput()
                except Exception as e:  # VTK raises various types on bad files
                    raise ParseError(path, f"VTK could not read the file: {e}") from None
        finally:
            logging.disable(muted)
    if catcher.error_events:
        ev = catcher.error_events[0]
        text = str(getattr(ev, "alert", None) or getattr(ev, "message", None) or ev).strip()
        raise ParseError(path, f"VTK reader error: {text}")
    if not isinstance(data, vtkPolyData):
        raise ParseError(path, "VTK read no POLYDATA from the file")
    return data


def _check_same(path: Path, ref: LegacyVtk, data) -> None:
    """What VTK read must be the walk's, value for value: points, cells and every array."""
    from vtkmodules.util.numpy_support import vtk_to_numpy

    if data.GetNumberOfPoints() != ref.n_points:
        raise ParseError(path, f"VTK read {data.GetNumberOfPoints()} points, the file declares {ref.n_points}")
    if ref.n_points and not np.array_equal(vtk_to_numpy(data.GetPoints().GetData()), ref.points, equal_nan=True):
        raise ParseError(path, "VTK's points differ from the file's values")
    for kw, (offsets, conn) in ref.cells.items():
        cells = getattr(data, _CELL_GETTERS[kw])()
        if not (np.array_equal(vtk_to_numpy(cells.GetOffsetsArray()), offsets)
                and np.array_equal(vtk_to_numpy(cells.GetConnectivityArray()), conn)):
            raise ParseError(path, f"VTK's {kw} cells differ from the file's")
    for where, ours, theirs in (("cell", ref.cell_data, data.GetCellData()),
                                ("point", ref.point_data, data.GetPointData())):
        for name, vals in ours.items():
            arr = theirs.GetArray(name)
            if arr is None:
                raise ParseError(path, f"VTK did not read {where} array {name!r}")
            if not np.array_equal(vtk_to_numpy(arr), vals, equal_nan=True):
                raise ParseError(path, f"VTK's {where} array {name!r} differs from the file's values")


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


def _mesh_dump(ref: LegacyVtk) -> LegacyVtk:
    """The walk of a mesh dump, refused unless it holds triangles only, only the arrays LIGGGHTS writes,
    and both stress arrays."""
    path = ref.path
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
    return ref


def check_against_vtk(path: str | os.PathLike) -> LegacyVtk:
    """The walk of a file, checked against VTK's legacy reader value for value (points, cells, every
    array); raises ParseError where they differ.  Reads the file twice (the walk, then VTK): the readers
    of this module never call it; the tests run it on every dump in tests/data."""
    path = Path(path)
    ref = validate_legacy_vtk(path)
    _check_same(path, ref, _vtk_read(path))
    return ref


def read_mesh_vtk(path: str | os.PathLike):
    """Read a mesh dump (``dump mesh/gran/VTK ... stress``) with VTK, validated; returns pyvista's PolyData.

    Raises ParseError if the file is damaged, holds no triangles, or lacks ``normal_stress_average``
    / ``shear_stress_average``.
    """
    import pyvista as pv

    path = Path(path)
    ref = _mesh_dump(validate_legacy_vtk(path))
    data = _vtk_read(path)
    _check_same(path, ref, data)
    return pv.wrap(data)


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
    ref = _mesh_dump(validate_legacy_vtk(path))
    points, cd, conn = ref.points, ref.cell_data, ref.cells["POLYGONS"][1]
    if "area" in cd:
        area = np.asarray(cd["area"], dtype=np.float64)
        from_file = True
    else:
        area = triangle_areas(points, conn)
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
    return MeshStress(path=path, step=step_from_name(path), n_cells=len(conn) // 3, area_m2=total,
                      normal_stress_pa=normal, shear_stress_pa=shear, area_from_file=from_file, force_n=force)


#: what reading a dump costs, roughly, per file and per byte (ASCII; binary costs about half per byte),
#: and the least work, in seconds, worth a pool of threads: on a series expected to take less, starting
#: the pool and sharing out the files cost about what it saves (see BENCHMARKS.md, "Parsing").  A pool
#: of processes needs PROCESS_FACTOR times that: forking two workers and collecting their results costs
#: about 70 ms here, about what 200 platen dumps take to read now that each is read once, and on a busy
#: machine (a sweep beside it) the workers only wait for cores: a 606-dump series took 0.55 s serially
#: and 0.70 s on two processes at a load of 4 on 2 cores
READ_COST_S = (0.5e-3, 10e-9)
PARALLEL_MIN_S = 0.1
PROCESS_FACTOR = 5


def _items(files: str | list[tuple[int, Path]], base: str | os.PathLike) -> list[tuple[int, Path]]:
    return series(files, base) if isinstance(files, str) else sorted(files)


def _expected_s(paths: list[Path]) -> float:
    """What reading `paths` in this process would take, roughly (:data:`READ_COST_S`)."""
    size = 0
    for p in paths:
        try:
            size += os.stat(p).st_size
        except OSError:
            pass  # reading it raises the ParseError that names it
    return READ_COST_S[0] * len(paths) + READ_COST_S[1] * size


def _read_chunk(fn, paths: list[Path]) -> list:
    """`fn` of each path, in a worker process (a ParseError comes back whole: it pickles)."""
    return [fn(p) for p in paths]


def _map_files(fn, paths: list[Path], workers: int | None, *, threads: bool = False):
    """`fn` of every file, in order, by a pool of ``workers`` (default: one per core) where the files are
    large enough together to pay for it; a damaged file raises the ParseError naming it, the first in
    series order, as a serial read does.

    Threads where `fn` spends its time in pyarrow (which runs without the GIL) and returns large arrays:
    a process would send them back through a pipe, at about 2 ms per MB here, more than it saves.
    Processes where `fn` is Python and returns little (Linux only: the fork start, where the workers
    inherit what this process has loaded and the caller's script is not imported again).
    """
    workers = (os.cpu_count() or 1) if workers is None else workers
    least = PARALLEL_MIN_S * (1 if threads else PROCESS_FACTOR)
    if workers < 2 or len(paths) < 2 or _expected_s(paths) < least:
        return [fn(p) for p in paths]
    if threads:
        with ThreadPoolExecutor(min(workers, len(paths))) as pool:
            return list(pool.map(fn, paths))
    if not sys.platform.startswith("linux"):
        return [fn(p) for p in paths]
    size = -(-len(paths) // (4 * workers))  # about 4 chunks per worker: balanced, and few round trips
    chunks = [paths[k:k + size] for k in range(0, len(paths), size)]
    out = []
    with ProcessPoolExecutor(min(workers, len(chunks)), mp_context=mp.get_context("fork")) as pool:
        try:
            for done in pool.map(partial(_read_chunk, fn), chunks):  # in order: the first bad file raises
                out += done
        except ParseError:
            pool.shutdown(cancel_futures=True)
            raise
    return out


def mesh_stress_series(files: str | list[tuple[int, Path]], base: str | os.PathLike = ".", *,
                       workers: int | None = None) -> pd.DataFrame:
    """:func:`mesh_stress` of every file of a series, one row per step, sorted numerically by step.

    ``files`` is a dump pattern (``"post/mesh_lower_*.vtk"``, relative to ``base``) or the
    ``(step, path)`` list of :func:`demdeck.parsers.series`.  Columns: step, normal_stress_pa,
    shear_stress_pa, area_m2, n_cells.  A large series is read by ``workers`` processes (default: one
    per core; 1 reads it here); a damaged file raises the ParseError naming it, as a serial read does.
    """
    import pandas as pd

    items = _items(files, base)
    stresses = _map_files(mesh_stress, [p for _, p in items], workers)
    rows = [(step, ms.normal_stress_pa, ms.shear_stress_pa, ms.area_m2, ms.n_cells)
            for (step, _), ms in zip(items, stresses)]
    df = pd.DataFrame(rows, columns=["step", "normal_stress_pa", "shear_stress_pa", "area_m2", "n_cells"])
    return df.astype({"step": np.int64, "n_cells": np.int64})


_VECTOR_SUFFIX = ("x", "y", "z")


def _columns(step, points: np.ndarray, point_data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The table's columns; `step` is one step or one per point."""
    cols: dict[str, np.ndarray] = {"step": np.broadcast_to(np.asarray(step, dtype=np.int64), len(points)).copy(),
                                   "x": points[:, 0], "y": points[:, 1], "z": points[:, 2]}
    for name, arr in point_data.items():
        if arr.ndim == 1:
            cols[name] = arr.astype(np.int64) if name in ("id", "type") else arr
        else:
            suffixes = _VECTOR_SUFFIX if arr.shape[1] == 3 else [f"_{k}" for k in range(arr.shape[1])]
            for k, suf in enumerate(suffixes):
                cols[f"{name}{suf}"] = arr[:, k]
    return cols


def _particles(path: str | os.PathLike, require_attributes: bool = True) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The points (n, 3) and point arrays of a particle dump, validated."""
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
    return ref.points.reshape(n, 3), ref.point_data


def read_particles_vtk(path: str | os.PathLike, *, require_attributes: bool = True) -> pd.DataFrame:
    """A particle dump (``dump custom/vtk``) as a DataFrame, one row per particle.

    Columns: ``step`` (from the file name), ``x``, ``y``, ``z`` (from POINTS, single precision), then
    each point array: scalars by name (``id``, ``type``, ``radius``), 3-vectors split with x/y/z
    suffixes (``v`` -> ``vx vy vz``, ``f`` -> ``fx fy fz``, ``omega`` -> ``omegax ...``).  ``id`` and
    ``type`` are integers.  A dump written before any particle exists gives an empty table.

    A file with points but no attribute arrays is refused (``require_attributes``): a file cut right
    after its cell section is otherwise indistinguishable from a dump of positions only.
    """
    import pandas as pd

    return pd.DataFrame(_columns(step_from_name(path), *_particles(path, require_attributes)), copy=False)


def read_particles_series(files: str | list[tuple[int, Path]], base: str | os.PathLike = ".", *,
                          workers: int | None = None) -> pd.DataFrame:
    """:func:`read_particles_vtk` of every file of a series, as one table sorted by step (dumps written
    before any particle exists add no rows).  ``files`` and ``workers`` as for
    :func:`mesh_stress_series`.  Raises ParseError naming a file whose arrays differ from the others'.
    """
    import pandas as pd

    items = _items(files, base)
    read = _map_files(_particles, [p for _, p in items], workers, threads=True)
    full = [(step, p, pts, data) for (step, p), (pts, data) in zip(items, read) if len(pts)]
    if not full:
        return pd.DataFrame(_columns(0, np.zeros((0, 3)), {}))
    layout = [(k, v.shape[1:]) for k, v in full[0][3].items()]
    for _, p, _, data in full:
        if [(k, v.shape[1:]) for k, v in data.items()] != layout:
            raise ParseError(p, f"its arrays ({', '.join(data)}) differ from those of {Path(full[0][1]).name}")
    step = np.repeat([step for step, *_ in full], [len(pts) for _, _, pts, _ in full])
    points = np.concatenate([pts for _, _, pts, _ in full])
    data = {k: np.concatenate([d[k] for *_, d in full]) for k, _ in layout}
    return pd.DataFrame(_columns(step, points, data), copy=False)
