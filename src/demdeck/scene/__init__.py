"""The scene: typed, frozen models in physics names and SI units (model.py), read from TOML with `--set`
overrides (load.py, overrides.py); materials with their sources, wall meshes, seeded insertion."""

from demdeck.scene.load import LoadedScene, load_scene, scene_from_dict
from demdeck.scene.model import PSI_PA, Scene

__all__ = ["LoadedScene", "PSI_PA", "Scene", "load_scene", "scene_from_dict"]
