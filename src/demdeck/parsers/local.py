"""`dump local` text files of LIGGGHTS and LAMMPS (per-contact data: pair ids and forces).

The engines' format: repeated blocks of ``ITEM: TIMESTEP``, the step, ``ITEM: NUMBER OF ENTRIES``, the
count, ``ITEM: BOX BOUNDS ...`` with three lines, ``ITEM: ENTRIES <columns>`` (LIGGGHTS ends it with a
space) and one row per entry. :func:`read_local_dump` returns the rows of one snapshot (the last, or the
one at ``step``) with a ``step`` column first and the columns as the header names them (``c_pairs[1]``).
A malformed or cut file raises :class:`demdeck.errors.ParseError` naming the file and line.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ParseError
from .common import text_dump_lines

__all__ = ["read_local_dump", "local_snapshots"]


def local_snapshots(path: str | os.PathLike) -> list[tuple[int, int, list[str], int]]:
    """(step, entry count, columns, 0-based line of the first row) of every snapshot in the file."""
    path = Path(path)
    lines = text_dump_lines(path)
    return _index(path, lines)


def _index(path: Path, lines: list[str]) -> list[tuple[int, int, list[str], int]]:
    out, i, n_lines = [], 0, len(lines)
    while i < n_lines:
        if not lines[i].strip():
            i += 1
            continue
        if lines[i].strip() != "ITEM: TIMESTEP":
            raise ParseError(path, f"expected 'ITEM: TIMESTEP', got {lines[i][:60]!r}", i + 1)
        if i + 8 >= n_lines:
            raise ParseError(path, "ends inside a snapshot header (a cut file)", n_lines)
        step = _int(path, lines[i + 1], i + 2, "step")
        if lines[i + 2].strip() != "ITEM: NUMBER OF ENTRIES":
            raise ParseError(path, f"expected 'ITEM: NUMBER OF ENTRIES', got {lines[i + 2][:60]!r}", i + 3)
        n = _int(path, lines[i + 3], i + 4, "entry count")
        if n < 0:
            raise ParseError(path, f"negative entry count {n}", i + 4)
        if not lines[i + 4].startswith("ITEM: BOX BOUNDS"):
            raise ParseError(path, f"expected 'ITEM: BOX BOUNDS', got {lines[i + 4][:60]!r}", i + 5)
        head = lines[i + 8].split()
        if head[:2] != ["ITEM:", "ENTRIES"] or len(head) < 3:
            raise ParseError(path, f"expected 'ITEM: ENTRIES <columns>', got {lines[i + 8][:60]!r}", i + 9)
        if i + 9 + n > n_lines:
            raise ParseError(path, f"declares {n} entries at step {step} but holds {n_lines - i - 9} "
                                   f"(a cut file)", n_lines)
        out.append((step, n, head[2:], i + 9))
        i += 9 + n
    if not out:
        raise ParseError(path, "holds no snapshot")
    return out


def read_local_dump(path: str | os.PathLike, step: int | None = None) -> pd.DataFrame:
    """One snapshot of a `dump local` file: the last one, or the one at `step` (ParseError if absent)."""
    path = Path(path)
    lines = text_dump_lines(path)
    snaps = _index(path, lines)
    if step is None:
        snap = snaps[-1]
    else:
        snap = next((s for s in snaps if s[0] == step), None)
        if snap is None:
            raise ParseError(path, f"holds no snapshot at step {step} (steps {[s[0] for s in snaps]})")
    s, n, cols, first = snap
    body = lines[first:first + n]
    if n:
        try:
            data = np.loadtxt(io.StringIO("\n".join(body)), ndmin=2, dtype=float)
        except ValueError as exc:
            raise ParseError(path, f"entry rows are not numbers ({exc})", first + 1) from None
        if data.shape[1] != len(cols):
            raise ParseError(path, f"rows have {data.shape[1]} values for {len(cols)} columns", first + 1)
        if not np.isfinite(data).all():
            bad = int(np.flatnonzero(~np.isfinite(data).all(axis=1))[0])
            raise ParseError(path, "an entry is NaN or infinite", first + bad + 1)
    else:
        data = np.zeros((0, len(cols)))
    df = pd.DataFrame(data, columns=cols)
    df.insert(0, "step", np.full(len(df), s, dtype=np.int64))
    return df


def _int(path, text: str, line: int, what: str) -> int:
    try:
        return int(text.strip())
    except ValueError:
        raise ParseError(path, f"{what} {text.strip()[:30]!r} is not an integer", line) from None
