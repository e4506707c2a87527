"""wcmps: Weakly-Compressible MPS for water–sediment flows with the μ(I) rheology."""

from . import compile_cache

compile_cache.configure()  # before the kernel modules below are imported

from .case.loader import load_case
from .case.schema import Case
from .model import Model
from .simulation import Simulation

__all__ = ["Case", "Model", "Simulation", "load_case"]
__version__ = "0.1.0"
