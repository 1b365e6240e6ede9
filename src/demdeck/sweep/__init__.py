"""Studies: a study file expanded into cases, their state on disk, and where they run (local pool, Slurm).
"""
