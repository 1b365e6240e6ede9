"""demdeck: typed granular scenes -> LIGGGHTS/LAMMPS decks -> runs -> stress tables and the pack's response."""

__version__ = "0.1.0"

from demdeck.engines.lammps.loader import install_import_hook  # noqa: E402

install_import_hook()  # `import demdeck; import lammps` loads the wheel's MPI library first (see there)
