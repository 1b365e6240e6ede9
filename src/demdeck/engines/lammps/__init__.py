"""LAMMPS (the PyPI `lammps` module): backend, runner, the child process that runs the deck, and the module loader.
"""
