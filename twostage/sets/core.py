"""The former single module of :mod:`twostage.sets`, kept only while other parts of the package still
import from it: import from :mod:`twostage.sets` instead (the code is in ``polytope``, ``sums``,
``propagation`` and ``geometry``)."""
from twostage.sets import *  # noqa: F401,F403
from twostage.sets import __all__  # noqa: F401
