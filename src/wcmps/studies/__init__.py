"""Studies at scale: sweeps, convergence and calibration of a case on a Dask cluster
(``wcmps sweep | converge | calibrate``). Each function returns the study's table, one
dict per run, and writes it as ``DIR/results.csv``."""

from .calibrate import calibrate
from .converge import converge
from .sweep import sweep

__all__ = ["calibrate", "converge", "sweep"]
