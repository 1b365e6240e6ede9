"""`--set KEY=VALUE`: a dotted path into the scene's data and a TOML value.
"""

from __future__ import annotations

import re
from typing import Any

import tomllib

from demdeck.errors import SceneError
from demdeck.scene.model import NAME_RE


def parse_override(text: str) -> tuple[list[str], Any]:
    """`KEY=VALUE` with VALUE read as TOML; a bare word is taken as a string."""
    if "=" not in text:
        raise SceneError(f"--set '{text}' must be KEY=VALUE with a dotted KEY, e.g. material.proppant=ceramic")
    key, raw = text.split("=", 1)
    path = key.strip().split(".")
    if not all(NAME_RE.match(p) for p in path):
        raise SceneError(f"--set key '{key}' must be a dotted path of field names, e.g. particles.diameters_m")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", raw.strip()):
            value = raw.strip()
        else:
            raise SceneError(f"--set {key}: value {raw!r} is not a TOML value (quote strings, "
                             f"e.g. '\"ceramic\"', or write lists as [0.0004])") from None
    return path, value


def apply_override(data: dict, path: list[str], value: Any) -> None:
    node = data
    for i, part in enumerate(path[:-1]):
        nxt = node.get(part)
        if isinstance(nxt, list) and path[i + 1].isdigit():
            raise SceneError(f"--set {'.'.join(path)}: index lists by giving the whole list")
        if nxt is None:
            nxt = node[part] = {}
        if not isinstance(nxt, dict):
            raise SceneError(f"--set {'.'.join(path)}: '{part}' is not a table of fields")
        node = nxt
    node[path[-1]] = value
