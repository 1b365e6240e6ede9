"""Engines: one folder per engine behind the protocol of `base.py`.

`get(engine)` is the engine's backend (capabilities, checks, the pure `compile`); `runner_for(engine)`
its runner (the only code that starts the engine). Both import the engine's modules on first use, so
`import demdeck.engines` costs nothing.
"""

from __future__ import annotations

from importlib import import_module

ENGINES = ("liggghts", "lammps")


def _check_name(engine: str) -> None:
    if engine not in ENGINES:
        from demdeck.errors import SceneError

        raise SceneError(f"--engine must be one of {', '.join(ENGINES)} (got '{engine}')")


def get(engine: str):
    """The backend module of `engine` (demdeck.engines.<engine>.backend)."""
    _check_name(engine)
    return import_module(f"demdeck.engines.{engine}.backend")


def runner_for(engine: str):
    """A runner of `engine` (imported lazily: the LAMMPS runner loads nothing until it runs)."""
    _check_name(engine)
    return import_module(f"demdeck.engines.{engine}.runner").Runner()
