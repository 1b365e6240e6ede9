"""Backends: one module per engine, each with `check`, `ensure_supported` and a pure `compile`.

`prepare()` is the one path from a loaded scene to a deck: meshes are resolved (user STLs read and
checked), the backend's checks run, and the deck is compiled. Nothing here starts a process.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module

from .. import budget
from ..calibration import load_model
from ..deck import Deck
from ..errors import SceneError
from ..meshes import WallMesh, wall_meshes
from ..physics import Estimate, estimate
from ..scene import LoadedScene, Scene

ENGINES = ("liggghts", "lammps")

#: cost guard: prepare() refuses a scene predicted (physics.estimate) to run longer than this on 1 core
LONG_RUN_S = 86400.0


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


def check(loaded: LoadedScene, engine: str) -> tuple[Scene, str, tuple[WallMesh, ...], Estimate]:
    """Everything `prepare` does before it compiles: meshes read and checked, the backend's capability
    and stability checks, the cost guard, the output budget; returns (scene, scene id, meshes, estimate).
    A sweep calls this for every case and compiles only the cases it is about to run."""
    backend = get(engine)
    scene = loaded.scene
    meshes = wall_meshes(loaded)
    backend.ensure_supported(scene, meshes)
    problems = backend.check(scene)
    if problems:
        raise SceneError(problems[0])
    est = estimate(scene, load_model(engine))  # this machine's measured costs (calibration.py)
    if est.predicted_wall_s > LONG_RUN_S and not scene.allow_long_run:
        raise SceneError(f"scene '{scene.name}' is estimated to run {est.predicted_wall_s / 86400:.3g} days "
                         f"on 1 core ({est.particles} particles x {est.steps} steps = {est.particle_steps:.3g} "
                         f"particle-steps); refused before it starts: set allow_long_run = true in the scene "
                         f"(or pass --allow-long) to run it on purpose")
    budget.check(scene, meshes, engine)  # refuses dumps above outputs.max_output_bytes, naming the estimate
    return scene, scene.scene_id({m.name: m.sha256 for m in meshes}), tuple(meshes), est


def prepare(loaded: LoadedScene, engine: str) -> Prepared:
    scene, scene_id, meshes, est = check(loaded, engine)
    deck = get(engine).compile(scene, list(meshes), scene_id)
    return Prepared(scene, scene_id, engine, meshes, deck, est)
