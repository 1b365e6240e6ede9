#!/usr/bin/env python
"""Re-render the golden decks under tests/golden/<engine>/ from the shipped studies.

Review the diff (`git diff tests/golden`) before committing: a golden change is a deck change.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from demdeck.engines.prepare import prepare  # noqa: E402
from demdeck.errors import UnsupportedFeature  # noqa: E402
from demdeck.scene.load import load_scene  # noqa: E402

GOLDEN = ROOT / "tests" / "golden"


def golden_studies() -> list[Path]:
    return sorted((ROOT / "studies").glob("*.toml"))


def is_scene(path: Path) -> bool:
    """Study files with sweep axes are not single scenes; only scenes have golden decks."""
    import tomllib

    return "sweep" not in tomllib.loads(path.read_text())


def _decks(engine: str):
    """(study stem, Deck) of every shipped scene the engine can render."""
    for study in filter(is_scene, golden_studies()):
        try:
            yield study.stem, prepare(load_scene(study), engine).deck
        except UnsupportedFeature:
            continue


def render_all(engine: str) -> dict[str, str]:
    return {f"{stem}.deck": deck.files[deck.main] for stem, deck in _decks(engine)}


def render_data(engine: str) -> dict[str, str]:
    """Data files a deck reads (LAMMPS: particles.data, the seeded insertion), as `<study>.<file>`."""
    return {f"{stem}.{name}": text for stem, deck in _decks(engine) for name, text in deck.files.items()
            if name.endswith(".data") and isinstance(text, str)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--engine", action="append", choices=["liggghts", "lammps"])
    args = ap.parse_args()
    for engine in args.engine or ["liggghts", "lammps"]:
        target = GOLDEN / engine
        target.mkdir(parents=True, exist_ok=True)
        for name, text in {**render_all(engine), **render_data(engine)}.items():
            (target / name).write_text(text)
            print(f"wrote {target / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
