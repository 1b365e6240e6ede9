"""demdeck: typed granular scenes -> LIGGGHTS/LAMMPS decks -> runs -> stress tables."""

import ctypes as _ctypes
import sys as _sys
from pathlib import Path as _Path

__version__ = "0.1.0"

# `import lammps` (the PyPI wheel) needs the mpich wheel's libmpi.so.12 from this environment's lib/,
# which the loader does not search: loading it here by absolute path makes `import demdeck; import
# lammps` just work (demdeck.lammps_module.load() does the same with more searching and clear errors).
_LIBMPI = _Path(_sys.prefix) / "lib" / "libmpi.so.12"
if _LIBMPI.is_file():
    try:
        _ctypes.CDLL(str(_LIBMPI), mode=_ctypes.RTLD_GLOBAL)
    except OSError:  # a broken install: `demdeck doctor` and the LAMMPS runner say what is wrong
        pass
