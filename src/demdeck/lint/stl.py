"""Bounds and flatness of an STL file (ASCII or binary), without loading a mesh library."""

from __future__ import annotations

import struct
from pathlib import Path


class StlError(Exception):
    pass


def stl_vertices(path: Path) -> list[tuple[float, float, float]]:
    data = Path(path).read_bytes()
    if len(data) >= 84:
        (n,) = struct.unpack_from("<I", data, 80)
        if 84 + 50 * n == len(data):
            out = []
            for i in range(n):
                vals = struct.unpack_from("<12f", data, 84 + 50 * i)
                out += [vals[3:6], vals[6:9], vals[9:12]]
            return out
    text = data.decode("ascii", errors="replace")
    out = []
    for line in text.splitlines():
        t = line.split()
        if len(t) == 4 and t[0] == "vertex":
            try:
                out.append(tuple(float(v) for v in t[1:]))
            except ValueError:
                raise StlError(f"bad vertex line '{line.strip()}'") from None
    if not out:
        raise StlError("no triangles found")
    return out


def stl_bounds(path: Path) -> tuple[list[float], list[float]]:
    v = stl_vertices(path)
    return [min(p[k] for p in v) for k in range(3)], [max(p[k] for p in v) for k in range(3)]


def stl_area(path: Path) -> float:
    v = stl_vertices(path)
    total = 0.0
    for i in range(0, len(v) - 2, 3):
        a, b, c = v[i], v[i + 1], v[i + 2]
        u = [b[k] - a[k] for k in range(3)]
        w = [c[k] - a[k] for k in range(3)]
        cx = (u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0])
        total += 0.5 * sum(x * x for x in cx) ** 0.5
    return total
