"""What a scene asks of an engine, as capability names both backends share (each backend declares its
own `CAPABILITIES` and may add engine-specific requirements on top of these)."""

from __future__ import annotations

from demdeck.scene.meshes import WallMesh
from demdeck.scene.model import Scene


def scene_capabilities(scene: Scene, meshes: list[WallMesh]) -> set[str]:
    c = scene.contact
    caps = {c.model, c.tangential}
    if c.rolling_friction is not None:
        caps.add("rolling_friction")
    if c.cohesion_energy_density_j_m3 is not None:
        caps.add("cohesion")
    if scene.walls.planes:
        caps.add("planes")
    if meshes:
        caps.add("mesh_walls")
    if scene.walls.servo is not None:
        caps.add("servo")
    return caps
