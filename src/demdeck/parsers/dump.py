"""Text `dump custom` files of LIGGGHTS and LAMMPS (e.g. `post/trajectory.txt`), all snapshots of one file.

The format is the engines' own: repeated blocks of ``ITEM: TIMESTEP``, the step, ``ITEM: NUMBER OF
ATOMS``, the count, ``ITEM: BOX BOUNDS ...`` with three lines, ``ITEM: ATOMS <columns>`` and one row per
atom. Returns one long table with a ``step`` column first. A malformed file raises
:class:`demdeck.errors.ParseError` naming the file and line. A last block cut short by a killed run is
dropped only with ``allow_partial_tail=True`` (default), so what a stopped run wrote can still be read.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ParseError
from .common import text_dump_lines


def read_dump(path: str | Path, allow_partial_tail: bool = True) -> pd.DataFrame:
    path = Path(path)
    lines = text_dump_lines(path)
    if not lines:
        raise ParseError(path, "is empty")
    blocks, columns, i, n_lines = [], None, 0, len(lines)

    def need(k: int, what: str) -> None:
        if k >= n_lines:
            raise _Cut(k, what)

    while i < n_lines:
        if not lines[i].strip():
            i += 1
            continue
        try:
            if lines[i].strip() != "ITEM: TIMESTEP":
                raise ParseError(path, f"expected 'ITEM: TIMESTEP', got {lines[i][:60]!r}", i + 1)
            need(i + 1, "step")
            step = _int(path, lines[i + 1], i + 2, "step")
            need(i + 2, "ITEM: NUMBER OF ATOMS")
            if lines[i + 2].strip() != "ITEM: NUMBER OF ATOMS":
                raise ParseError(path, f"expected 'ITEM: NUMBER OF ATOMS', got {lines[i + 2][:60]!r}", i + 3)
            need(i + 3, "atom count")
            n = _int(path, lines[i + 3], i + 4, "atom count")
            if n < 0:
                raise ParseError(path, f"negative atom count {n}", i + 4)
            need(i + 4, "ITEM: BOX BOUNDS")
            if not lines[i + 4].startswith("ITEM: BOX BOUNDS"):
                raise ParseError(path, f"expected 'ITEM: BOX BOUNDS', got {lines[i + 4][:60]!r}", i + 5)
            need(i + 8, "ITEM: ATOMS")
            head = lines[i + 8].split()
            if head[:2] != ["ITEM:", "ATOMS"] or len(head) < 3:
                raise ParseError(path, f"expected 'ITEM: ATOMS <columns>', got {lines[i + 8][:60]!r}", i + 9)
            cols = head[2:]
            if columns is None:
                columns = cols
            elif cols != columns:
                raise ParseError(path, f"columns change from {columns} to {cols}", i + 9)
            need(i + 8 + n, f"{n} atom rows")
            rows = np.empty((n, len(cols)))
            for k in range(n):
                ln = i + 9 + k
                parts = lines[ln].split()
                if len(parts) != len(cols):
                    if ln == n_lines - 1:
                        raise _Cut(ln, "a whole atom row")
                    raise ParseError(path, f"expected {len(cols)} values, got {len(parts)}", ln + 1)
                try:
                    rows[k] = [float(v) for v in parts]
                except ValueError:
                    raise ParseError(path, f"non-numeric value in {lines[ln][:60]!r}", ln + 1) from None
            blocks.append((step, rows))
            i += 9 + n
        except _Cut as cut:
            if allow_partial_tail and blocks:
                break
            raise ParseError(path, f"ends early: missing {cut.what}", cut.line + 1) from None
    if columns is None:
        raise ParseError(path, "holds no snapshot")
    steps = np.concatenate([np.full(len(r), s, dtype=np.int64) for s, r in blocks])
    data = np.concatenate([r for _, r in blocks]) if blocks else np.empty((0, len(columns)))
    df = pd.DataFrame(data, columns=columns)
    if "id" in df:
        df["id"] = df["id"].astype(np.int64)
    df.insert(0, "step", steps)
    return df


class _Cut(Exception):
    def __init__(self, line: int, what: str):
        self.line, self.what = line, what


def _int(path, text: str, line: int, what: str) -> int:
    try:
        v = int(text.strip())
    except ValueError:
        raise ParseError(path, f"{what} {text.strip()[:30]!r} is not an integer", line) from None
    return v


def all_finite(df: pd.DataFrame) -> bool:
    """True if every value of every snapshot is a finite number (no NaN or inf)."""
    return bool(np.isfinite(df.drop(columns=["step"]).to_numpy()).all())


def read_lammps_dump(path: str | os.PathLike) -> pd.DataFrame:
    """One snapshot of a LAMMPS text `dump custom` file as a table (`step` plus the ITEM: ATOMS columns)."""
    path = Path(path)
    lines = path.read_text(errors="replace").splitlines()
    try:
        i_step = lines.index("ITEM: TIMESTEP")
        step = int(lines[i_step + 1])
        i_n = lines.index("ITEM: NUMBER OF ATOMS")
        n = int(lines[i_n + 1])
        i_atoms = next(k for k, ln in enumerate(lines) if ln.startswith("ITEM: ATOMS"))
    except (ValueError, IndexError, StopIteration):
        raise ParseError(path, "is not a LAMMPS text dump (ITEM: TIMESTEP / NUMBER OF ATOMS / ATOMS missing)") \
            from None
    cols = lines[i_atoms].split()[2:]
    body = lines[i_atoms + 1:i_atoms + 1 + n]
    if len(body) != n:
        raise ParseError(path, f"declares {n} atoms but holds {len(body)} rows (truncated)", i_atoms + 1 + len(body))
    try:
        data = np.loadtxt(io.StringIO("\n".join(body)), ndmin=2) if n else np.zeros((0, len(cols)))
    except ValueError as exc:
        raise ParseError(path, f"atom rows are not numbers ({exc})", i_atoms + 2) from None
    if data.shape[1] != len(cols):
        raise ParseError(path, f"rows have {data.shape[1]} values for {len(cols)} columns", i_atoms + 2)
    df = pd.DataFrame(data, columns=cols)
    for c in ("id", "type"):
        if c in df:
            df[c] = df[c].astype(np.int64)
    df.insert(0, "step", step)
    return df
