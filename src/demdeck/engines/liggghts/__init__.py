"""LIGGGHTS 3.8 (Debian's binary): the backend that compiles decks and the runner that executes them.
"""
