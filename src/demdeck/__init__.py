"""demdeck: typed granular scenes -> LIGGGHTS/LAMMPS decks -> runs -> stress tables."""

import sys as _sys

__version__ = "0.1.0"


class _LibmpiBeforeLammps:
    """`import lammps` (the PyPI wheel) needs the mpich wheel's libmpi.so.12 from this environment's
    lib/, which the loader does not search. This import hook loads it by absolute path the first time
    `lammps` is imported after `import demdeck` (so `import demdeck; import lammps` just works) and
    costs nothing to commands that never touch LAMMPS. demdeck.lammps_module.load() does the same with
    more searching and clear errors."""

    def find_spec(self, name, path=None, target=None):
        if name == "lammps":
            _sys.meta_path.remove(self)
            import ctypes
            from pathlib import Path

            lib = Path(_sys.prefix) / "lib" / "libmpi.so.12"
            if lib.is_file():
                try:
                    ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
                except OSError:  # a broken install: `demdeck doctor` and the LAMMPS runner say what is wrong
                    pass
        return None  # the normal finders import the module


if not any(isinstance(f, _LibmpiBeforeLammps) for f in _sys.meta_path):
    _sys.meta_path.insert(0, _LibmpiBeforeLammps())
