"""Ellipsoids ``{y : (y - c)^T S (y - c) <= r^2}``: the time-costly area, the target and the denied area.

The thesis's areas (4.4)-(4.7) are ellipsoids of the position coordinates ``y = C x`` centred at the
origin with one shape ``D_p``; :class:`Ellipsoid` carries its own shape ``S``, radius ``r`` and centre
``c``.  Besides membership, it answers exactly whether one ellipsoid lies inside another
(:meth:`Ellipsoid.containment_margin`): the largest value of the outer quadratic over the inner
ellipsoid is the trust-region subproblem ``max_{|u| <= 1} |A u + b|^2``, whose S-lemma multiplier
``lambda >= lambda_max(A^T A)`` solves the secular equation ``|(lambda I - A^T A)^-1 A^T b| = 1`` (or is
``lambda_max`` itself in the "hard case").  That one-dimensional equation is solved to rounding, so the
answer is exact up to floating point, with the farthest point as the witness.  No I/O, no plotting.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from twostage import values as v
from twostage.errors import ConfigError
from twostage.values import as_list, check_keys, kind_of, parse_matrix, parse_number, parse_vector

__all__ = ["Ellipsoid"]


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _natural_size(value: Any) -> int | None:
    """The size a matrix value states by itself (rows or a flat diagonal), None for a plain number."""
    value = value.tolist() if isinstance(value, np.ndarray) else value
    if isinstance(value, (list, tuple)):
        return len(value)
    return None


class Ellipsoid:
    """The ellipsoid ``{y : (y - c)^T S (y - c) <= r^2}`` of ``R^p``.

    Parameters
    ----------
    shape : (p, p) symmetric positive definite ``S``; a number ``s`` means ``s I`` and a flat list a
        diagonal (:func:`twostage.values.parse_matrix`), which needs ``dim`` or ``center`` to know ``p``.
    radius : float > 0, ``r``.
    center : (p,) ``c`` (default: the origin).
    dim : int, the dimension ``p`` when ``shape`` and ``center`` do not state it.
    name : the key used in error messages (``"area"`` gives ``area.shape: ...``).

    Attributes
    ----------
    shape, radius, center : the checked values (read-only arrays, a float).
    dim : ``p``.

    Raises
    ------
    ConfigError
        One line starting with ``<name>.shape``, ``<name>.radius`` or ``<name>.center``.
    """

    __slots__ = ("shape", "radius", "center", "name")

    def __init__(self, shape: Any, radius: Any, center: Any = None, *, dim: int | None = None,
                 name: str = "ellipsoid"):
        if dim is None and center is not None:
            dim = _natural_size(center)
        if isinstance(shape, np.ndarray) and shape.ndim == 2:
            S = v.matrix(shape, f"{name}.shape", None if dim is None else (dim, dim))
        else:
            S = parse_matrix(shape, f"{name}.shape", None if dim is None else (dim, dim))
        if S.shape[0] != S.shape[1]:
            raise ConfigError(f"{name}.shape: must be square, got shape {S.shape}")
        S = v.positive_definite(S, f"{name}.shape")
        p = S.shape[0]
        r = parse_number(radius, f"{name}.radius")
        if not r > 0:
            raise ConfigError(f"{name}.radius: must be positive, got {r:g}")
        if not math.isfinite(r * r):
            raise ConfigError(f"{name}.radius: too large (radius^2 overflows), got {r:g}")
        c = np.zeros(p) if center is None else parse_vector(center, f"{name}.center", p,
                                                            what=f" (one per position coordinate, p = {p})")
        object.__setattr__(self, "shape", _frozen(0.5 * (S + S.T)))
        object.__setattr__(self, "radius", float(r))
        object.__setattr__(self, "center", _frozen(c))
        object.__setattr__(self, "name", str(name))

    def __setattr__(self, key: str, value: Any) -> None:
        raise AttributeError("Ellipsoid is immutable")

    def __reduce__(self):
        """Pickled through the constructor (immutable slots; e.g. a problem sent to worker processes)."""
        return (_rebuild, (np.array(self.shape), self.radius, np.array(self.center), self.name))

    @classmethod
    def from_value(cls, value: Any, name: str, dim: int | None = None) -> "Ellipsoid":
        """An :class:`Ellipsoid` or a mapping ``{shape, radius, center}`` (``shape`` optional: the identity;
        ``center`` optional: the origin).

        Parameters
        ----------
        value : Ellipsoid or mapping.
        name : the key used in error messages.
        dim : the required dimension ``p`` (None: any).

        Returns
        -------
        Ellipsoid

        Raises
        ------
        ConfigError
            Unknown or missing keys, bad values, or a dimension other than ``dim``.
        """
        if isinstance(value, Ellipsoid):
            if dim is not None and value.dim != dim:
                raise ConfigError(f"{name}: expected an ellipsoid of dimension {dim}, got {value.dim}")
            return value if value.name == name else cls(value.shape, value.radius, value.center, name=name)
        if not isinstance(value, Mapping):
            raise ConfigError(f"{name}: must be a mapping {{shape, radius, center}} or an Ellipsoid, got "
                              f"{kind_of(value)}")
        check_keys(value, name, ["radius"], ["shape", "center"])
        shape = value.get("shape")
        if shape is None:          # the identity, as the configuration schema's default
            center = value.get("center")
            size = dim if dim is not None else (len(as_list(center)) if isinstance(as_list(center), (list, tuple))
                                                else None)
            if size is None:
                raise ConfigError(f"{name}.shape: missing (give shape or center: the dimension is unknown)")
            shape = np.eye(size)
        return cls(shape, value["radius"], value.get("center"), dim=dim, name=name)

    # -- basic geometry
    @property
    def dim(self) -> int:
        """The dimension ``p``."""
        return int(self.shape.shape[0])

    @property
    def is_centered(self) -> bool:
        """Whether the centre is the origin."""
        return not np.any(self.center)

    def value(self, y: Any) -> np.ndarray | float:
        """``(y - c)^T S (y - c)`` for one point ``(p,)`` (a float) or for rows ``(k, p)`` (an array)."""
        y = np.asarray(y, dtype=float)
        d = y - self.center
        if d.ndim == 1:
            return float(d @ self.shape @ d)
        return np.einsum("ki,ij,kj->k", d, self.shape, d)

    def level(self, y: Any) -> np.ndarray | float:
        """``sqrt((y - c)^T S (y - c)) / r``: below 1 inside, 1 on the boundary."""
        return np.sqrt(self.value(y)) / self.radius

    def contains(self, y: Any, *, tol: float = 0.0) -> bool | np.ndarray:
        """``(y - c)^T S (y - c) <= r^2 (1 + tol)`` for one point (a bool) or for rows (a bool array)."""
        out = self.value(y) <= self.radius ** 2 * (1.0 + tol)
        return bool(out) if np.ndim(out) == 0 else out

    def quadratic(self, E: Any | None = None) -> tuple[np.ndarray, np.ndarray, float]:
        """The constraint as a quadratic ``z^T Q z + 2 b^T z + c <= 0`` of ``z`` with ``y = E z``.

        Parameters
        ----------
        E : (p, N) array (default: the identity, ``z = y``).

        Returns
        -------
        (Q, b, c) : ``E^T S E`` (N, N), ``-E^T S c`` (N,), ``c^T S c - r^2``.
        """
        E = np.eye(self.dim) if E is None else np.asarray(E, dtype=float)
        S, c = self.shape, self.center
        return E.T @ S @ E, -E.T @ (S @ c), float(c @ S @ c) - self.radius ** 2

    def projection(self, axes: Any) -> "Ellipsoid":
        """The shadow of the ellipsoid on the coordinates ``axes`` (e.g. ``[0, 1]`` for the x-y plane).

        The shadow of ``{y : (y - c)^T S (y - c) <= r^2}`` has the shape ``((S^-1)[axes, axes])^-1``.

        Returns
        -------
        Ellipsoid
        """
        ax = [int(a) for a in axes]
        Si = np.linalg.inv(self.shape)[np.ix_(ax, ax)]
        return Ellipsoid(np.linalg.inv(Si), self.radius, self.center[ax], name=self.name)

    def boundary_points(self, num: int = 400) -> np.ndarray:
        """Points of the boundary ``(y - c)^T S (y - c) = r^2`` for plotting.

        Parameters
        ----------
        num : number of points per angle.

        Returns
        -------
        array
            p = 1: the two end points ``(2, 1)``; p = 2: a closed counter-clockwise curve ``(num, 2)`` (first
            and last points coincide); p = 3: a surface grid ``(num, num // 2 + 1, 3)`` (for ``plot_surface``).
        """
        w, V = np.linalg.eigh(self.shape)
        L = V / np.sqrt(w)  # y = c + r L u with |u| = 1
        if self.dim == 1:
            u = np.array([[-1.0], [1.0]])
        elif self.dim == 2:
            th = np.linspace(0.0, 2 * np.pi, num)
            u = np.column_stack([np.cos(th), np.sin(th)])
            if np.linalg.det(V) < 0:  # keep the orientation counter-clockwise
                u = u[:, ::-1]
        elif self.dim == 3:
            th = np.linspace(0.0, 2 * np.pi, num)
            ph = np.linspace(0.0, np.pi, num // 2 + 1)
            u = np.stack([np.outer(np.cos(th), np.sin(ph)), np.outer(np.sin(th), np.sin(ph)),
                          np.outer(np.ones_like(th), np.cos(ph))], axis=-1)
            return self.center + self.radius * u @ L.T
        else:
            raise ValueError(f"boundary_points: drawn for p <= 3, got p = {self.dim}")
        return self.center + self.radius * u @ L.T

    # -- containment (S-lemma)
    def containment(self, outer: "Ellipsoid") -> tuple[float, np.ndarray]:
        """How far this ellipsoid reaches in the metric of ``outer``: ``max`` of ``outer.level`` over it.

        Solves ``max (y - c_o)^T S_o (y - c_o)`` over this ellipsoid exactly: with ``y = c + r L^-T u``
        (``S = L L^T``, ``|u| <= 1``) it is ``max |A u + b|^2``, a trust-region subproblem whose maximiser
        is ``u = (lambda I - A^T A)^-1 A^T b`` with the S-lemma multiplier ``lambda >= lambda_max(A^T A)``
        fixed by ``|u| = 1`` (a monotone secular equation, solved by bisection to rounding), or the hard
        case ``lambda = lambda_max`` completed along the top eigenvector.

        Parameters
        ----------
        outer : Ellipsoid of the same dimension.

        Returns
        -------
        (ratio, point) : ``max outer.level(y)`` over this ellipsoid (at most 1 iff it lies inside
            ``outer``) and the point ``y`` where it is attained.
        """
        if not isinstance(outer, Ellipsoid):
            raise TypeError(f"outer: must be an Ellipsoid, got {type(outer).__name__}")
        if outer.dim != self.dim:
            raise ConfigError(f"{self.name}: dimension {self.dim} differs from {outer.name}'s {outer.dim}")
        Li = np.linalg.cholesky(self.shape)
        Fo = np.linalg.cholesky(outer.shape).T  # S_o = Fo^T Fo
        A = self.radius * Fo @ np.linalg.inv(Li).T
        b = Fo @ (self.center - outer.center)
        H = A.T @ A
        g = A.T @ b
        h, V = np.linalg.eigh(0.5 * (H + H.T))
        h, V = h[::-1], V[:, ::-1]  # descending
        gt = V.T @ g
        scale = max(float(h[0]), float(np.linalg.norm(g)), 1e-300)
        top = h >= h[0] - 1e-13 * scale  # the top eigenspace (ties of lambda_max)
        gnorm = float(np.linalg.norm(g))

        def u_norm2(lam: float) -> float:
            return float(np.sum(gt ** 2 / (lam - h) ** 2))

        candidates = []
        rest = ~top
        # hard case: with lambda = lambda_max the rest of u is fixed; complete it along the top eigenspace
        with np.errstate(divide="ignore", invalid="ignore"):
            ur = np.where(rest, gt / np.where(rest, h[0] - h, 1.0), 0.0)
        if np.all(np.abs(gt[top]) <= 1e-13 * max(gnorm, 1e-300)) and float(ur @ ur) <= 1.0:
            u = ur.copy()
            k = int(np.flatnonzero(top)[0])
            u[k] = math.sqrt(max(0.0, 1.0 - float(ur @ ur)))
            candidates.append(V @ u)
        if gnorm > 0:
            lo, hi = float(h[0]), float(h[0]) + gnorm  # |u(lo+)| >= 1 >= |u(hi)|
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if mid <= lo or mid >= hi:
                    break
                if u_norm2(mid) > 1.0:
                    lo = mid
                else:
                    hi = mid
            lam = hi
            if lam > h[0]:
                u = gt / (lam - h)
                u = u / max(float(np.linalg.norm(u)), 1e-300)
                candidates.append(V @ u)
        if not candidates:  # g = 0 and no hard-case point (cannot happen): any top eigenvector
            candidates.append(V[:, 0])
        best_u = max(candidates, key=lambda uu: float(np.sum((A @ uu + b) ** 2)))
        val = float(np.sum((A @ best_u + b) ** 2))
        point = self.center + self.radius * np.linalg.solve(Li.T, best_u)
        return math.sqrt(max(val, 0.0)) / outer.radius, point

    def containment_margin(self, outer: "Ellipsoid") -> float:
        """``1 - max outer.level(y)`` over this ellipsoid (:meth:`containment`).

        Positive: strictly inside ``outer`` (the farthest point has the outer level ``1 - margin``);
        zero: touching from inside; negative: this ellipsoid reaches ``-margin`` times ``outer.radius``
        beyond ``outer``'s boundary (in ``outer``'s metric).

        Returns
        -------
        float
        """
        return 1.0 - self.containment(outer)[0]

    def inside(self, other: "Ellipsoid", *, tol: float = 1e-12) -> bool:
        """Whether this ellipsoid lies inside ``other`` (``containment_margin(other) >= -tol``)."""
        return self.containment_margin(other) >= -tol

    # -- export
    def to_dict(self) -> dict:
        """``{"shape": rows, "radius": r, "center": list}`` (the YAML mapping of the ellipsoid)."""
        return {"shape": self.shape.tolist(), "radius": self.radius, "center": self.center.tolist()}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Ellipsoid):
            return NotImplemented
        return (self.radius == other.radius and np.array_equal(self.shape, other.shape)
                and np.array_equal(self.center, other.center))

    def __hash__(self) -> int:
        return hash((self.radius, self.shape.tobytes(), self.center.tobytes()))

    def __repr__(self) -> str:
        c = ", ".join(f"{x:g}" for x in self.center)
        return f"Ellipsoid(p={self.dim}, radius={self.radius:g}, center=[{c}])"


def _rebuild(shape, radius, center, name) -> Ellipsoid:
    return Ellipsoid(shape, radius, center, name=name)
