"""Every engine folder provides the Engine protocol of engines/base.py: a backend and a runner."""

from __future__ import annotations

import pytest

from demdeck.engines import ENGINES, get, runner_for
from demdeck.engines.base import Backend, Profile, Runner


@pytest.mark.parametrize("engine", ENGINES)
def test_each_engine_is_a_backend_and_a_runner(engine):
    backend = get(engine)
    assert isinstance(backend, Backend) and backend.ENGINE == engine
    runner = runner_for(engine)
    assert isinstance(runner, Runner) and runner.engine == engine


@pytest.mark.parametrize("engine", ENGINES)
def test_launch_profile_names_launcher_executable_and_environment(engine, tmp_path):
    one = runner_for(engine).profile(tmp_path, 1, (1, 1, 1))
    two = runner_for(engine).profile(tmp_path, 2, (2, 1, 1))
    assert isinstance(one, Profile) and one.env
    assert not any("mpi" in w for w in one.launcher)
    assert any("mpi" in w for w in two.launcher) and "2" in two.launcher
    assert one.executable == [w for w in one.command() if w not in one.launcher]


def test_an_unknown_engine_is_one_sentence():
    from demdeck.errors import SceneError

    with pytest.raises(SceneError, match="--engine must be one of liggghts, lammps"):
        get("gromacs")
