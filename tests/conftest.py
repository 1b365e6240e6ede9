"""Shared fixtures. Engine tests run the real LIGGGHTS binary / LAMMPS module on tiny decks."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ROOT / "studies"
DEMDECK = [sys.executable, "-m", "demdeck.cli"]


@pytest.fixture(autouse=True)
def _isolated_home(tmp_path_factory, monkeypatch):
    """Keep the cost calibration store of tests away from the user's."""
    monkeypatch.setenv("DEMDECK_HOME", str(tmp_path_factory.mktemp("demdeck_home")))


def run_cli(*args, cwd=None, check=False, timeout=600):
    env = dict(os.environ)
    proc = subprocess.run([*DEMDECK, *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env,
                          timeout=timeout, stdin=subprocess.DEVNULL)
    if check and proc.returncode != 0:
        raise AssertionError(f"demdeck {' '.join(map(str, args))} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


requires_liggghts = pytest.mark.skipif(shutil.which("liggghts") is None,
                                       reason="LIGGGHTS is not installed (make setup installs it)")
