"""`demdeck lint` and `demdeck import`: a doctor for hand-written LIGGGHTS and LAMMPS decks.

The deck is read as the engine reads it (reader.py), checked against the engine's own vocabulary
(vocab.py: LIGGGHTS' `liggghts -h` and manual, generated into liggghts_styles.json by gen_styles.py;
the LAMMPS module's own style lists) and against demdeck's stability rules computed from the deck's own
numbers (rules.py, which calls demdeck.physics' closed forms). importer.py turns a deck within
demdeck's vocabulary into a scene TOML.
"""

from __future__ import annotations


def add_commands(sub) -> None:
    """Register `lint` and `import` on argparse subparsers (the CLI's `add_command` pattern)."""
    from .cli import add_commands as _add

    _add(sub)


__all__ = ["add_commands"]
