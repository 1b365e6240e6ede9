"""Loading the `lammps` Python module of the PyPI wheel, and what `demdeck doctor` says about it.

The wheel `lammps[mpi]==2025.7.22.4.0` links `liblammps.so` against `libmpi.so.12`, which the `mpich`
wheel installs into the virtual environment's `lib/` folder. The wheel's `lmp` console script puts that
folder on `LD_LIBRARY_PATH` for its child process; `from lammps import lammps` in a running interpreter
gets no such help (the loader reads `LD_LIBRARY_PATH` only at process start), and fails with
"libmpi.so.12: cannot open shared object file". Loading `libmpi.so.12` by absolute path with
`RTLD_GLOBAL` first makes the loader find it when `liblammps.so` is opened: `load()` does that, once.

Importing this module loads nothing; `load()`, `new_lammps()` and `lammps_info()` do.
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

from demdeck.errors import EngineNotFound

WHEEL = "lammps[mpi]==2025.7.22.4.0"
_HOWTO = (f'install the LAMMPS wheel with MPI into this environment: `{Path(sys.prefix) / "bin" / "pip"} '
          f'install "{WHEEL}"` (the 2025.7.22.0.0 build is yanked and has no MPI), or run `make setup`')

_loaded = None


def libmpi_path() -> Path | None:
    """`libmpi.so.12` of the `mpich` wheel (the venv's lib/), or None when it is not installed."""
    import importlib.metadata as md  # here: `import demdeck` stays light

    try:
        files = md.files("mpich") or []
    except md.PackageNotFoundError:
        files = []
    for f in files:
        if f.name == "libmpi.so.12":
            p = Path(f.locate()).resolve()
            if p.is_file():
                return p
    for base in {Path(sys.prefix), Path(sys.base_prefix), Path(sys.executable).resolve().parents[1]}:
        p = base / "lib" / "libmpi.so.12"
        if p.is_file():
            return p
    return None


def ensure_loader_path() -> Path | None:
    """Make `libmpi.so.12` resolvable for `liblammps.so` in this process (idempotent, cheap)."""
    path = libmpi_path()
    if path is not None:
        try:
            ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
        except OSError as exc:
            raise EngineNotFound(f"the MPI library {path} of the mpich wheel cannot be loaded ({exc}); "
                                 f"reinstall it: {_HOWTO}") from None
    return path


def load():
    """The `lammps` package, imported with the MPI library found. Raises EngineNotFound with a fix."""
    global _loaded
    if _loaded is not None:
        return _loaded
    mpi = ensure_loader_path()
    try:
        import lammps  # noqa: PLC0415 - the package itself opens liblammps.so when an instance starts
    except ImportError:
        raise EngineNotFound(f"the LAMMPS Python module is not installed: {_HOWTO}") from None
    except OSError as exc:
        hint = ("libmpi.so.12 (the mpich wheel) was not found in this environment"
                if mpi is None and "libmpi" in str(exc) else str(exc))
        raise EngineNotFound(f"the LAMMPS Python module cannot load its library: {hint}; {_HOWTO}") from None
    _loaded = lammps
    return lammps


def new_lammps(cmdargs: list[str]):
    """A LAMMPS instance (MPI_COMM_WORLD) with the given command-line arguments."""
    lammps = load()
    try:
        return lammps.lammps(cmdargs=list(cmdargs))
    except OSError as exc:
        raise EngineNotFound(f"the LAMMPS Python module cannot load its library ({exc}); {_HOWTO}") from None


def wheel_version() -> str | None:
    import importlib.metadata as md  # here: `import demdeck` stays light

    try:
        return md.version("lammps")
    except md.PackageNotFoundError:
        return None


def lammps_info() -> dict:
    """{"version", "mpi", "granular", ...} of the installed module; EngineNotFound (with a fix) if absent.

    Starts one LAMMPS instance in this process (screen and log off) to ask it.
    """
    import importlib.metadata as md  # here: `import demdeck` stays light

    lmp = new_lammps(["-nocite", "-log", "none", "-screen", "none"])
    try:
        packages = list(lmp.installed_packages)
        styles = {"pair granular": lmp.has_style("pair", "granular"),
                  "fix wall/gran/region": lmp.has_style("fix", "wall/gran/region"),
                  "fix controller": lmp.has_style("fix", "controller")}
        has_mpi = bool(lmp.has_mpi_support)
        numeric = lmp.version()
    finally:
        lmp.close()
    try:
        mpich = md.version("mpich")
    except md.PackageNotFoundError:
        mpich = None
    mpi = (f"MPICH {mpich} ({libmpi_path()})" if has_mpi and mpich else
           "yes" if has_mpi else "no (serial build: --np > 1 is impossible)")
    wheel = wheel_version()
    return {"version": f"{numeric} (wheel {wheel})" if wheel else str(numeric), "mpi": mpi,
            "granular": "GRANULAR" in packages and all(styles.values()), "packages": packages,
            "styles": styles, "has_mpi": has_mpi}


class _LibmpiBeforeLammps:
    """`import lammps` (the PyPI wheel) needs the mpich wheel's libmpi.so.12 from this environment's
    lib/, which the loader does not search. This import hook loads it by absolute path the first time
    `lammps` is imported after `import demdeck` (so `import demdeck; import lammps` just works) and
    costs nothing to commands that never touch LAMMPS. `load()` does the same with
    more searching and clear errors."""

    def find_spec(self, name, path=None, target=None):
        if name == "lammps":
            sys.meta_path.remove(self)
            lib = Path(sys.prefix) / "lib" / "libmpi.so.12"
            if lib.is_file():
                try:
                    ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
                except OSError:  # a broken install: `demdeck doctor` and the LAMMPS runner say what is wrong
                    pass
        return None  # the normal finders import the module


def install_import_hook() -> None:
    """Put `_LibmpiBeforeLammps` first on sys.meta_path, once per process (`import demdeck` does it)."""
    if not any(isinstance(f, _LibmpiBeforeLammps) for f in sys.meta_path):
        sys.meta_path.insert(0, _LibmpiBeforeLammps())
