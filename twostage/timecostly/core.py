"""The former single module of :mod:`twostage.timecostly`, kept only while other parts of the package
still import from it: import from :mod:`twostage.timecostly` instead (the code is in ``problem``,
``solver``, ``simulation`` and ``result``)."""
from twostage.timecostly import *  # noqa: F401,F403
from twostage.timecostly import __all__  # noqa: F401
