"""Backends: one module per engine, each with `check`, `ensure_supported` and a pure `compile`.

`prepare()` is the one path from a loaded scene to a deck: meshes are resolved (user STLs read and
checked), the backend's checks run, and the deck is compiled. Nothing here starts a process.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module

from ..deck import Deck
from ..errors import SceneError
from ..meshes import WallMesh, wall_meshes
from ..physics import Estimate, estimate
from ..scene import LoadedScene, Scene

ENGINES = ("liggghts", "lammps")


def get(engine: str):
    if engine not in ENGINES:
        raise SceneError(f"--engine must be one of {', '.join(ENGINES)} (got '{engine}')")
    return import_module(f".{engine}", __name__)


@dataclass(frozen=True)
class Prepared:
    scene: Scene
    scene_id: str
    engine: str
    meshes: tuple[WallMesh, ...]
    deck: Deck
    estimate: Estimate


def prepare(loaded: LoadedScene, engine: str) -> Prepared:
    backend = get(engine)
    scene = loaded.scene
    meshes = wall_meshes(loaded)
    backend.ensure_supported(scene, meshes)
    problems = backend.check(scene)
    if problems:
        raise SceneError(problems[0])
    scene_id = scene.scene_id({m.name: m.sha256 for m in meshes})
    deck = backend.compile(scene, meshes, scene_id)
    return Prepared(scene, scene_id, engine, tuple(meshes), deck, estimate(scene))
