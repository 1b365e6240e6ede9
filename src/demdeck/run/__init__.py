"""Running a deck: the run directory, the one process loop, salvage of a run that did not finish.
"""
