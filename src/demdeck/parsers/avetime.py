"""``fix ave/time`` output files (scalar mode), as written by LIGGGHTS 3.8 and LAMMPS.

Format: comment lines starting with ``#`` (``# Time-averaged data for fix wf``, then ``# TimeStep
f_mesh_lower[1] ...``), then one row per output step: ``step v1 v2 ...``.  With ``fix ave/time 1 N N``
each row is the mean over the N steps ending at (and including) the row's step.  Values are printed
with 6 significant digits (``%g``).  Vector mode (``mode vector``: ``# TimeStep Number-of-rows``
blocks) is not supported and raises ParseError.

Checks (ParseError names file and line): every row has the same number of fields as the header (or the
requested column names), every field is a number in C syntax (ASCII digits: Python's ``float`` would
take ``1_0``), steps are int64 and strictly increase, comment lines come only before the rows (or
repeat the header exactly: a row damaged into a comment would vanish), no NUL bytes (a crash's
zero-filled tail), and the file ends with a newline (a cut last row could still parse: ``3.99`` of
``3.99891``).  A file cut exactly after a row is a well-formed shorter file: the run level (expected
last step, result.json) tells it apart.  The engines flush this file after
every row, so a run that was killed mid-way still leaves a well-formed file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ParseError
from .common import bad_char, read_text, strict_float, strict_int

__all__ = ["read_avetime"]


def read_avetime(path: str | os.PathLike, columns: list[str] | None = None) -> pd.DataFrame:
    """Read a ``fix ave/time`` file into a DataFrame with a ``step`` column and one column per value.

    ``columns``: names for the values (e.g. the manifest's ``["lower.fx", ..., "upper.z"]``); their
    number must equal the file's.  Without it the names come from the ``# TimeStep ...`` header line.
    """
    path = Path(path)
    text = read_text(path)
    if not text:
        raise ParseError(path, "empty file (the run wrote no average yet)")
    bad = bad_char(text)
    if bad is not None:
        what = "NUL bytes (damaged by a crash or a full disk?)" if bad[1] == "\0" else f"the character {bad[1]!r}"
        raise ParseError(path, f"{what} in the file, which the engines never write", bad[0])
    if not text.endswith("\n"):
        raise ParseError(path, "file does not end with a newline (truncated last row)", text.count("\n") + 1)
    header: list[str] | None = None
    steps: list[int] = []
    rows: list[list[float]] = []
    lines: list[int] = []
    nvals = len(columns) if columns is not None else None
    comments: set[str] = set()
    for i, raw in enumerate(text.split("\n")[:-1], start=1):
        s = raw.strip()
        if not s:
            continue
        if s.startswith("#"):
            if steps and s not in comments:
                # the engines write comments only as the header, before the rows (and again, the same
                # lines, when a file is appended to); a row turned into a comment would vanish silently
                raise ParseError(path, "comment line among the data rows (a damaged row?)", i)
            comments.add(s)
            toks = s[1:].split()
            if toks and toks[0] == "TimeStep":
                if len(toks) >= 2 and toks[1] == "Number-of-rows":
                    raise ParseError(path, "fix ave/time in vector mode is not supported", i)
                header = toks[1:]
                if nvals is None:
                    nvals = len(header)
                elif len(header) != nvals:
                    raise ParseError(path, f"header names {len(header)} values, {nvals} column names given", i)
            continue
        toks = s.split()
        if nvals is None:
            raise ParseError(path, "data row before the '# TimeStep ...' header line", i)
        if len(toks) != nvals + 1:
            raise ParseError(path, f"row has {len(toks) - 1} values, expected {nvals}", i)
        try:
            step = strict_int(toks[0])
        except ValueError:
            raise ParseError(path, f"step {toks[0]!r} is not an integer (int64)", i) from None
        try:
            vals = [strict_float(t) for t in toks[1:]]
        except ValueError:
            bad = next(t for t in toks[1:] if not _is_float(t))
            raise ParseError(path, f"value {bad!r} is not a number", i) from None
        if steps and step <= steps[-1]:
            raise ParseError(path, f"step {step} does not follow step {steps[-1]} (steps must increase)", i)
        steps.append(step)
        rows.append(vals)
        lines.append(i)
    if nvals is None:
        raise ParseError(path, "no '# TimeStep ...' header line and no column names given")
    names = list(columns) if columns is not None else list(header or [])
    if len(set(names)) != len(names) or "step" in names:
        raise ParseError(path, f"column names must be unique and not 'step': {names}")
    arr = np.array(rows, dtype=np.float64).reshape(len(rows), nvals)
    df = pd.DataFrame(arr, columns=names)
    df.insert(0, "step", np.array(steps, dtype=np.int64))
    return df


def _is_float(t: str) -> bool:
    try:
        strict_float(t)
        return True
    except ValueError:
        return False
