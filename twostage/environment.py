"""The software environment of a run, recorded in ``result.json`` and ``bench.json``.

:func:`environment` names the versions of the packages that decide the numbers (twostage, NumPy,
SciPy, CasADi and the IPOPT it bundles, cvxpy, Clarabel, OSQP), the Python version and the platform.
It is machine-dependent, so :func:`twostage.jsonio.strip_volatile` removes it before results are
compared.
"""
from __future__ import annotations

import functools
import platform
import re
from importlib import metadata
from pathlib import Path

__all__ = ["environment", "ipopt_version"]

#: distributions whose versions are recorded, in this order
PACKAGES = ("twostage", "numpy", "scipy", "casadi", "cvxpy", "clarabel", "osqp", "scs")


def ipopt_version() -> str | None:
    """The version of the IPOPT library bundled with CasADi, or None when it cannot be found.

    Returns
    -------
    str or None
        ``"3.14.19"``-style, read from the versioned shared-library name next to the casadi module
        (``libipopt.so.3.14.19`` on Linux, ``libipopt.3.14.19.dylib`` on macOS); None if casadi is not
        importable or ships no versioned IPOPT library.
    """
    try:
        import casadi
    except ImportError:  # pragma: no cover - casadi is a dependency
        return None
    pattern = re.compile(r"^(?:lib)?ipopt[.-](?:so\.)?(\d+\.\d+\.\d+)(?:\.dylib|\.dll)?$")
    versions = sorted((tuple(int(p) for p in m.group(1).split(".")), m.group(1))
                      for f in Path(casadi.__file__).parent.iterdir() if (m := pattern.match(f.name)))
    return versions[-1][1] if versions else None


@functools.lru_cache(maxsize=1)
def _environment() -> tuple:
    versions = {}
    for pkg in PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    versions["ipopt"] = ipopt_version()
    return tuple(versions.items()), platform.python_version(), platform.platform()


def environment() -> dict:
    """The versions and platform of this run.

    Returns
    -------
    dict
        ``{"python": "3.11.2", "platform": "Linux-...", "packages": {"twostage": "0.1.0", "numpy": ...,
        "scipy": ..., "casadi": ..., "cvxpy": ..., "clarabel": ..., "osqp": ..., "scs": ..., "ipopt": ...}}``
        (None for a package that is not installed). Computed once per process.
    """
    packages, python, plat = _environment()
    return {"python": python, "platform": plat, "packages": dict(packages)}
