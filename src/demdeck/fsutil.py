"""Atomic file writes: write to a temporary file in the same directory, fsync, then rename.

A reader (or a sweep resumed after a kill) sees either the old file or the whole new one, never half.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Callable


def atomic_write(path: Path, write: Callable[[str], None]) -> None:
    """`write(tmp_path)` fills a temporary sibling of `path`, which then replaces `path`."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: Path, data: bytes) -> None:
    atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))


def write_json_atomic(path: Path, data) -> None:
    write_bytes_atomic(path, (json.dumps(data, indent=2, sort_keys=True) + "\n").encode())


def data_dir(name: str) -> Path:
    """A data folder that ships inside the package: `templates` or `meshes`. The build maps the
    project's top-level folders of these names to the packages `demdeck.templates` and `demdeck.meshes`
    (pyproject.toml), so a wheel carries them and an editable install finds them in the checkout."""
    import importlib.util

    spec = importlib.util.find_spec(f"demdeck.{name}")
    if spec is not None and spec.submodule_search_locations:
        for loc in spec.submodule_search_locations:
            if Path(loc).is_dir():
                return Path(loc)
    here = Path(__file__).resolve().parents[2] / name  # a source tree on sys.path without an install
    if here.is_dir():
        return here
    raise FileNotFoundError(f"demdeck's {name}/ folder is not installed with the package: reinstall demdeck")
