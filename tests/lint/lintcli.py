"""How the lint tests run the commands. Once `demdeck.lint.add_commands` is wired into the main CLI,
switch COMMAND to `[sys.executable, "-m", "demdeck.cli"]` (one line) and every test runs `demdeck lint`."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

COMMAND = [sys.executable, "-m", "demdeck.cli"]
DATA = Path(__file__).resolve().parents[1] / "data" / "lint"
GOLDEN = Path(__file__).resolve().parents[1] / "golden"
#: the platens of the golden decks: (lower z, upper z, half width) in metres
PLATENS = {"smoke": (0.0, 0.004, 0.001), "proppant_compression": (0.0, 0.004111, 0.002)}


def demdeck(*args, cwd=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([*COMMAND, *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          env=dict(os.environ), timeout=timeout, stdin=subprocess.DEVNULL)


def lint_json(deck, *extra, cwd=None) -> tuple[int, dict, str]:
    proc = demdeck("lint", deck, "--json", *extra, cwd=cwd)
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    return proc.returncode, json.loads(proc.stdout), proc.stderr


def findings_at(report: dict, line: int, severity: str | None = None) -> list[dict]:
    return [f for f in report["findings"] if f["line"] == line and (severity is None or f["severity"] == severity)]


def _plate(path: Path, z: float, h: float) -> None:
    v = [(-h, -h, z), (h, -h, z), (h, h, z), (-h, h, z)]
    facets = "".join("facet normal 0 0 1\nouter loop\n" + "".join(f"vertex {v[i][0]} {v[i][1]} {v[i][2]}\n" for i in t)
                     + "endloop\nendfacet\n" for t in ((0, 1, 2), (0, 2, 3)))
    path.write_text(f"solid plate\n{facets}endsolid plate\n")


def liggghts_run_dir(tmp_path, name) -> Path:
    """A golden LIGGGHTS deck of demdeck's with the run folder it expects (its two platen meshes, post/)."""
    lower, upper, half = PLATENS[name]
    shutil.copy(GOLDEN / "liggghts" / f"{name}.deck", tmp_path / "in.deck")
    (tmp_path / "meshes").mkdir()
    (tmp_path / "post").mkdir()
    _plate(tmp_path / "meshes" / "lower.stl", lower, half)
    _plate(tmp_path / "meshes" / "upper.stl", upper, half)
    return tmp_path / "in.deck"


def lammps_run_dir(tmp_path, name) -> Path:
    shutil.copy(GOLDEN / "lammps" / f"{name}.deck", tmp_path / "in.deck")
    shutil.copy(GOLDEN / "lammps" / f"{name}.particles.data", tmp_path / "particles.data")
    (tmp_path / "post").mkdir()
    return tmp_path / "in.deck"
