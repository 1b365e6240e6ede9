"""demdeck: typed granular scenes -> LIGGGHTS/LAMMPS decks -> runs -> stress tables."""

__version__ = "0.1.0"
