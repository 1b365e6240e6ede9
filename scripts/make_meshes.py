#!/usr/bin/env python
"""Regenerate the shipped STL plates in meshes/ and their manifest (units, bounds, checksum)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import trimesh

MESHES = Path(__file__).resolve().parents[1] / "meshes"

PLATES = [
    # file, side length in the file's units, units, cells per side, description
    ("square_plate_2mm.stl", 2.0, "mm", 4, "2 x 2 mm square plate at z = 0, normal +z (in millimetres)"),
    ("square_plate_4mm.stl", 4.0, "mm", 4, "4 x 4 mm square plate at z = 0, normal +z (in millimetres)"),
]


def square(side: float, cells: int) -> trimesh.Trimesh:
    xs = np.linspace(-side / 2, side / 2, cells + 1)
    verts = np.array([[x, y, 0.0] for x in xs for y in xs])
    faces = []
    n = cells + 1
    for i in range(cells):
        for j in range(cells):
            a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
            faces += [[a, b, c], [a, c, d]]
    mesh = trimesh.Trimesh(verts, np.array(faces), process=False)
    if mesh.face_normals[0][2] < 0:
        mesh.invert()
    return mesh


def main() -> None:
    manifest = []
    for name, side, units, cells, text in PLATES:
        data = square(side, cells).export(file_type="stl_ascii")
        data = data.encode() if isinstance(data, str) else data
        (MESHES / name).write_bytes(data)
        manifest.append({"file": name, "units": units, "description": text, "triangles": 2 * cells * cells,
                         "bounds": [[-side / 2, -side / 2, 0.0], [side / 2, side / 2, 0.0]],
                         "sha256": hashlib.sha256(data).hexdigest()})
    (MESHES / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")


if __name__ == "__main__":
    main()
