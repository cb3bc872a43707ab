"""The former single module of :mod:`twostage.qc2qp`, kept only while other parts of the package still
import from it: import from :mod:`twostage.qc2qp` instead (the code is in ``problem``, ``relaxation``,
``rank_one``, ``fallback`` and ``p4``)."""
from twostage.qc2qp import *  # noqa: F401,F403
from twostage.qc2qp import __all__  # noqa: F401
