"""twostage: two-stage optimal control for reaching a target inside a time-costly or denied area.

Implements S. Cheng, "Reaching a target within a GPS-denied or costly area: a two-stage
optimal control approach", M.S. thesis, University of Maryland, 2018. Equation numbers in
docstrings refer to it.
"""
from twostage.errors import ConfigError, SolverError

__version__ = "0.1.0"

__all__ = ["ConfigError", "SolverError", "__version__"]
