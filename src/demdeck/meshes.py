"""Mesh walls: plates generated to fit a scene, and checks of user STL files.

A generated plate is a flat square grid of triangles perpendicular to its axis, spanning the space
between the scene's side planes (or the domain, inset by 1 %), with normals pointing into the pack.
User STLs are read with trimesh, converted to metres, and must be non-degenerate and lie inside the
domain; the file written into the run directory is always a fresh ASCII STL in metres.

A plate's grid, normals, areas and ASCII STL are computed here with numpy in exactly trimesh's
arithmetic and layout (``trimesh.triangles.normals``/``area``, ``export_stl_ascii``; tests/test_meshes.py
checks byte equality against trimesh), because importing trimesh costs ~0.1 s, a third of `demdeck
render`'s budget; trimesh is imported only to read a user STL. (Doing it here also mended a fault of
trimesh 4's ``Trimesh.invert`` on a mesh whose normals were cached: the winding flips but the cached
normals do not, so the plates written before pointed their facet normals out of the pack.)
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import SceneError
from .scene import AXES, LoadedScene, MeshSpec, Scene

UNIT_SCALE = {"m": 1.0, "mm": 1e-3, "um": 1e-6}
MESHES_DIR = Path(__file__).resolve().parents[2] / "meshes"


@dataclass(frozen=True)
class WallMesh:
    name: str
    axis: str
    stl: bytes              # ASCII STL in metres, as written to the run directory
    area_m2: float          # area projected on the plane normal to `axis`
    centre: tuple[float, float, float]
    inward_normal: tuple[float, float, float]
    sha256: str


def plate_extent(scene: Scene, axis: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """In-plane extent of a generated plate: between side planes where present, else the domain inset 1 %."""
    i = AXES.index(axis)
    others = [j for j in range(3) if j != i]
    lo, hi = scene.domain.lo_m, scene.domain.hi_m
    out = []
    for j in others:
        span = hi[j] - lo[j]
        a, b = lo[j] + 0.01 * span, hi[j] - 0.01 * span
        mid = 0.5 * (lo[j] + hi[j])
        for p in scene.walls.planes:
            if AXES.index(p.axis) == j:
                if p.position_m <= mid:
                    a = max(a, p.position_m)
                else:
                    b = min(b, p.position_m)
        out.append((a, b))
    return out[0], out[1]


def _inward(scene: Scene, axis: str, position: float) -> tuple[float, float, float]:
    i = AXES.index(axis)
    mid = 0.5 * (scene.domain.lo_m[i] + scene.domain.hi_m[i])
    n = [0.0, 0.0, 0.0]
    n[i] = 1.0 if position < mid else -1.0
    return tuple(n)


@dataclass(frozen=True)
class Triangles:
    """A triangle mesh as trimesh holds it: vertices (n, 3), faces (m, 3), unit face normals (m, 3)."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray

    @classmethod
    def of(cls, vertices: np.ndarray, faces: np.ndarray) -> Triangles:
        return cls(vertices, faces, _unit(_crosses(vertices[faces])))

    def inverted(self) -> Triangles:
        """Winding reversed, normals recomputed from it."""
        return Triangles.of(self.vertices, np.ascontiguousarray(np.fliplr(self.faces)))

    @property
    def areas(self) -> np.ndarray:
        return np.sqrt((_crosses(self.vertices[self.faces]) ** 2).sum(axis=1)) / 2.0

    def ascii_stl(self) -> bytes:
        """The ASCII STL trimesh's ``export_stl_ascii`` writes for this mesh (no solid name)."""
        blob = np.zeros((len(self.faces), 4, 3))
        blob[:, 0, :] = self.normals
        blob[:, 1:, :] = self.vertices[self.faces]
        facet = "facet normal {} {} {}\nouter loop\nvertex {} {} {}\nvertex {} {} {}\nvertex {} {} {}\nendloop\nendfacet\n"
        return "\n".join(["solid ", (facet * len(self.faces)).format(*blob.reshape(-1)), "endsolid\n"]).encode()


def _crosses(tri: np.ndarray) -> np.ndarray:
    vectors = tri[:, 1:, :] - tri[:, :2, :]
    return np.cross(vectors[:, 0], vectors[:, 1])


def _unit(vectors: np.ndarray) -> np.ndarray:
    norm = np.sqrt(np.dot(vectors * vectors, [1.0] * vectors.shape[1]))
    return vectors * (norm ** -1).reshape((-1, 1))


def plate_grid(scene: Scene, spec: MeshSpec) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a generated plate, before its normals are turned into the pack."""
    i = AXES.index(spec.axis)
    others = [j for j in range(3) if j != i]
    (a0, a1), (b0, b1) = plate_extent(scene, spec.axis)
    n = spec.cells_per_side
    us, vs = np.linspace(a0, a1, n + 1), np.linspace(b0, b1, n + 1)
    verts = np.zeros(((n + 1) ** 2, 3))
    for k, (u, v) in enumerate((u, v) for u in us for v in vs):
        verts[k, i], verts[k, others[0]], verts[k, others[1]] = spec.position_m, u, v
    faces = []
    for p in range(n):
        for q in range(n):
            a, b, c, d = p * (n + 1) + q, (p + 1) * (n + 1) + q, (p + 1) * (n + 1) + q + 1, p * (n + 1) + q + 1
            faces += [[a, b, c], [a, c, d]]
    return verts, np.array(faces, dtype=np.int64)


def plate(scene: Scene, spec: MeshSpec) -> Triangles:
    mesh = Triangles.of(*plate_grid(scene, spec))
    want = np.array(_inward(scene, spec.axis, spec.position_m))
    return mesh.inverted() if float(mesh.normals[0] @ want) < 0 else mesh


def load_user_stl(path: Path, spec: MeshSpec, scene: Scene) -> Triangles:
    import trimesh

    where = f"walls.meshes '{spec.name}'.file ({path})"
    try:
        mesh = trimesh.load(path, file_type="stl", force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on bad files
        raise SceneError(f"{where} is not a readable STL file ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise SceneError(f"{where} holds no triangles")
    mesh.apply_scale(UNIT_SCALE[spec.file_units])
    if not np.all(np.isfinite(mesh.vertices)):
        raise SceneError(f"{where} has non-finite vertex coordinates")
    if np.any(mesh.area_faces <= 1e-30):
        raise SceneError(f"{where} has degenerate (zero-area) triangles; normals are undefined")
    lo, hi = np.array(scene.domain.lo_m), np.array(scene.domain.hi_m)
    vmin, vmax = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    if np.any(vmin <= lo) or np.any(vmax >= hi):
        size = float(np.max(vmax - vmin))
        hint = (f"; its size is {size:g} {spec.file_units} after conversion: check file_units"
                if size > 10 * max(scene.domain.size_m) or size < 0.1 * min(scene.domain.size_m) else "")
        raise SceneError(f"{where} must lie strictly inside the domain {tuple(lo)} to {tuple(hi)} m "
                         f"(its bounds are {tuple(vmin.round(9))} to {tuple(vmax.round(9))} m){hint}")
    return Triangles(np.asarray(mesh.vertices), np.asarray(mesh.faces), np.asarray(mesh.face_normals))


def wall_meshes(loaded: LoadedScene) -> list[WallMesh]:
    scene = loaded.scene
    out = []
    for spec in scene.walls.meshes:
        path = loaded.mesh_path(spec)
        mesh = plate(scene, spec) if path is None else load_user_stl(path, spec, scene)
        i = AXES.index(spec.axis)
        axis_vec = np.zeros(3)
        axis_vec[i] = 1.0
        area = float(np.abs(mesh.normals @ axis_vec) @ mesh.areas)
        if area <= 0:
            raise SceneError(f"walls.meshes '{spec.name}' has no area facing its axis {spec.axis}")
        centre = tuple(round(float(c), 12) + 0.0 for c in mesh.vertices.mean(axis=0))
        stl = mesh.ascii_stl()
        out.append(WallMesh(spec.name, spec.axis, stl, area, centre,
                            _inward(scene, spec.axis, centre[i]), hashlib.sha256(stl).hexdigest()))
    return out
