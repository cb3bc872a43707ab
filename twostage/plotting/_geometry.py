"""Geometry the figure modules share: the areas of ``problem_data`` (each with its own shape, radius and
centre), the position coordinates of the state, ellipse and ellipsoid points, shadows, the faces of a 3-D
polytope, and drawing in 2-D or 3-D position axes.

An area is ``{y : (y - c)^T S (y - c) <= r^2}`` for the positions ``y = x[position]`` (issue 12); a
``result.json`` states it as ``problem_data.area`` / ``problem_data.target`` = ``{shape, radius, center}``
and the position indices as ``problem_data.position``.  Older results (and the thesis's concentric
shorthand) have ``D_p, d1, d2`` only: both areas are then centred at the origin with the shape ``D_p``,
and the positions are the first ``p`` states.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from twostage.sets import Polytope


@dataclass(frozen=True)
class Area:
    """The ellipsoid ``{y : (y - center)^T shape (y - center) <= radius^2}`` as drawn.

    Attributes
    ----------
    shape : (p, p) array
        Symmetric positive definite shape ``S``.
    radius : float
        The radius ``r`` (level in the ``S``-norm).
    center : (p,) array
        The centre ``c``.
    """

    shape: np.ndarray
    radius: float
    center: np.ndarray

    @property
    def dim(self) -> int:
        """The number of position coordinates ``p``."""
        return int(self.center.shape[0])

    def shadow(self, k: int = 2) -> "Area":
        """The projection onto the first ``k`` coordinates (the ellipse the ellipsoid casts).

        ``{y : (y - c)^T S (y - c) <= r^2}`` projects onto the ellipse with shape ``((S^-1)[:k, :k])^-1``,
        the same radius and the centre ``c[:k]``.
        """
        if k >= self.dim:
            return self
        return Area(np.linalg.inv(np.linalg.inv(self.shape)[:k, :k]), self.radius, self.center[:k])

    def level(self, y: np.ndarray) -> np.ndarray:
        """``sqrt((y - c)^T S (y - c))`` of each row of ``y`` (``radius`` on the boundary)."""
        z = np.atleast_2d(np.asarray(y, dtype=float)) - self.center
        return np.sqrt(np.einsum("ij,jk,ik->i", z, self.shape, z))

    def half_extent(self) -> np.ndarray:
        """``r sqrt(diag(S^-1))``: the half widths of the bounding box (centred at ``center``)."""
        return self.radius * np.sqrt(np.diag(np.linalg.inv(self.shape)))

    def boundary(self, num: int = 400) -> np.ndarray:
        """``(num, 2)`` points of the boundary of the 2-D shadow (:func:`ellipse_points`)."""
        a = self.shadow(2)
        return ellipse_points(a.shape, a.radius, num, center=a.center)

    def mesh(self, nu: int = 40, nv: int = 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``X, Y, Z`` grids ``(nv, nu)`` of the boundary of a 3-D area (:func:`ellipsoid_mesh`)."""
        return ellipsoid_mesh(self.shape, self.radius, nu, nv, center=self.center)


def _area(spec: Mapping, name: str) -> Area:
    S = np.atleast_2d(np.asarray(spec["shape"], dtype=float))
    c = np.asarray(spec.get("center") if spec.get("center") is not None else np.zeros(S.shape[0]), dtype=float)
    return Area(S, float(spec["radius"]), c.ravel())


def areas_of(pd: Mapping, *, p: int | None = None) -> tuple[Area, Area]:
    """The (time-costly or denied) area and the target of a ``problem_data`` mapping.

    Parameters
    ----------
    pd : mapping
        ``problem_data`` of a ``result.json``: ``area`` and ``target`` (``{shape, radius, center}``), else the
        concentric shorthand ``D_p, d1, d2`` (``D_p`` may be absent, then ``I_p``).
    p : int, optional
        The position dimension when ``D_p`` is absent (default 2).

    Returns
    -------
    (Area, Area)
        The area and the target.
    """
    if isinstance(pd.get("area"), Mapping) and isinstance(pd.get("target"), Mapping):
        return _area(pd["area"], "area"), _area(pd["target"], "target")
    if pd.get("d1") is None or pd.get("d2") is None:
        raise ValueError("result has no problem_data (area and target, or D_p, d1, d2): pass the result.json "
                         "written by 'twostage solve' (or the result of twostage.solve)")
    D = pd.get("D_p")
    D = np.eye(p or 2) if D is None else np.atleast_2d(np.asarray(D, dtype=float))
    zero = np.zeros(D.shape[0])
    return Area(D, float(pd["d1"]), zero), Area(D, float(pd["d2"]), zero)


def position_of(pd: Mapping, n: int, p: int | None = None) -> list[int]:
    """Indices of the position coordinates in the state.

    Parameters
    ----------
    pd : mapping
        ``problem_data``; its ``position`` when present.
    n : int
        The number of states.
    p : int, optional
        The position dimension when ``position`` is absent (default ``pd["p"]``, else the dimension of
        ``pd["area"]``, else ``n // 2``).

    Returns
    -------
    list of int
        ``pd["position"]``, else ``[0, ..., p - 1]`` (the thesis's ``x = [x_p; x_v]``).
    """
    if pd.get("position") is not None:
        return [int(i) for i in pd["position"]]
    if p is None:
        area = pd.get("area")
        if pd.get("p") is not None:
            p = int(pd["p"])
        elif isinstance(area, Mapping) and area.get("center") is not None:
            p = len(area["center"])
        else:
            p = n // 2
    return list(range(p))


def position_label(position: Sequence[int], k: int) -> str:
    """Axis label of the ``k``-th position coordinate: ``$x_i$ (position)`` with the state index ``i``."""
    return f"$x_{{{int(position[k]) + 1}}}$ (position)"


def ellipse_points(D: np.ndarray, d: float, num: int = 400, *, center: Any = None) -> np.ndarray:
    """Points of the ellipse ``{z : (z - c)^T D (z - c) = d^2}``.

    Parameters
    ----------
    D : (2, 2) array
        Symmetric positive definite shape matrix.
    d : float
        Level (the ellipse's "radius" in the ``D``-norm).
    num : int
        Number of points (the first and last coincide).
    center : (2,) array, optional
        The centre ``c`` (default the origin).

    Returns
    -------
    (num, 2) array
        The points, counter-clockwise.
    """
    D = np.asarray(D, dtype=float)
    w, V = np.linalg.eigh(0.5 * (D + D.T))
    theta = np.linspace(0.0, 2 * np.pi, num)
    circle = np.vstack([np.cos(theta), np.sin(theta)])
    if np.linalg.det(V) < 0:          # keep the orientation counter-clockwise
        circle = circle[::-1]
    pts = (d * V @ (circle / np.sqrt(w)[:, None])).T
    return pts if center is None else pts + np.asarray(center, dtype=float)[:2]


def projected_shape(D_p: np.ndarray) -> np.ndarray:
    """Shape matrix of the x-y projection (shadow) of ``{z : z^T D_p z <= d^2}``.

    The ellipsoid is ``{z : z^T E^-1 z <= d^2}`` with ``E = D_p^-1``; its projection onto
    the first two coordinates is the ellipse with shape ``(E[:2, :2])^-1``.

    Parameters
    ----------
    D_p : (2, 2) or (3, 3) array
        Symmetric positive definite shape matrix of the area.

    Returns
    -------
    (2, 2) array
        ``D_p`` itself for p = 2, the shadow's shape for p = 3.
    """
    D_p = np.asarray(D_p, dtype=float)
    if D_p.shape == (2, 2):
        return D_p
    return np.linalg.inv(np.linalg.inv(D_p)[:2, :2])


def ellipsoid_mesh(D: np.ndarray, d: float, nu: int = 40, nv: int = 20, *,
                   center: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``X, Y, Z`` grids of the ellipsoid ``{z : (z - c)^T D z = d^2}`` (3x3 PD ``D``).

    Parameters
    ----------
    D : (3, 3) array
        Symmetric positive definite shape.
    d : float
        The radius.
    nu, nv : int
        Points per longitude and latitude.
    center : (3,) array, optional
        The centre (default the origin).

    Returns
    -------
    X, Y, Z : (nv, nu) arrays
        The points, for ``plot_surface``; row ``i`` is a parallel, column ``j`` a meridian.
    """
    D = np.asarray(D, dtype=float)
    w, V = np.linalg.eigh(0.5 * (D + D.T))
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, nu), np.linspace(0, np.pi, nv))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)])  # (3, nv, nu)
    xyz = d * np.einsum("ij,jkl->ikl", V / np.sqrt(w)[None, :], sphere)
    if center is not None:
        xyz = xyz + np.asarray(center, dtype=float)[:3, None, None]
    return xyz[0], xyz[1], xyz[2]


def polytope_faces(V: Any) -> list[np.ndarray]:
    """The faces of the convex hull of 3-D points, each a ``(k, 3)`` polygon in cyclic order.

    Parameters
    ----------
    V : (k, 3) array
        The points (e.g. the vertices of a PSSS).

    Returns
    -------
    list of (k_i, 3) arrays
        One polygon per facet of :class:`twostage.sets.Polytope` (its H-representation); a set of lower
        dimension gives its hull as one polygon (flat) or a segment.
    """
    P = Polytope(np.asarray(V, dtype=float))
    X = np.asarray(P.vertices, dtype=float)
    if P.affine_dim < 2:
        return [X]
    G, g = P.H
    if P.affine_dim == 2:
        return [_cyclic(X)]
    scale = max(1.0, float(np.abs(X).max()))
    faces = []
    for a, b in zip(G, g):
        on = X[np.abs(X @ a - b) <= 1e-9 * scale]
        if len(on) >= 3:
            faces.append(_cyclic(on, a))
    return faces


def _cyclic(F: np.ndarray, normal: np.ndarray | None = None) -> np.ndarray:
    """The points of a planar convex polygon in cyclic order around their centroid."""
    c = F.mean(axis=0)
    Z = F - c
    if normal is None:
        normal = np.linalg.svd(Z)[2][-1]
    e1 = Z[np.argmax(np.linalg.norm(Z, axis=1))]
    e1 = e1 / np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    return F[np.argsort(np.arctan2(Z @ e2, Z @ e1))]


def box_edges(lo: Sequence[float], hi: Sequence[float]) -> np.ndarray:
    """The 12 edges of the box ``[lo, hi]`` in 3-D as one polyline with NaN breaks, ``(36, 3)``."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    corners = np.array([[lo[0] if i & 1 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1],
                         lo[2] if i & 4 == 0 else hi[2]] for i in range(8)])
    rows = []
    for i in range(8):
        for bit in (1, 2, 4):
            j = i | bit
            if j != i:
                rows += [corners[i], corners[j], np.full(3, np.nan)]
    return np.array(rows)


def equal_box_aspect(ax, lims: Sequence[tuple[float, float]], zoom: float = 0.9) -> None:
    """Set the limits of 3-D axes and make their box proportional to the data ranges (equal scales)."""
    (x0, x1), (y0, y1), (z0, z1) = lims
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_zlim(z0, z1)
    spans = np.array([x1 - x0, y1 - y0, z1 - z0], dtype=float)
    spans = np.maximum(spans, 1e-3 * spans.max())
    ax.set_box_aspect(tuple(spans), zoom=zoom)


def draw_ellipsoid(ax, area: Area, color: str, style: str, alpha: float, label: str | None, *,
                   clip: bool = False) -> list:
    """Draw a 3-D area: a light surface and a wire of parallels and meridians (``ax.plot`` curves).

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.axes3d.Axes3D
        The axes.
    area : Area
        A 3-D area.
    color, style : str
        Colour and line style of the wire.
    alpha : float
        Opacity of the surface.
    label : str or None
        Legend label, carried by the first wire curve; every wire curve has it as its ``gid``.
    clip : bool
        Clip to the axes' limits (``axlim_clip``; for enlarged views).

    Returns
    -------
    list of Line3D
        The wire curves; each lies on the boundary ``(y - c)^T S (y - c) = r^2``.
    """
    X, Y, Z = area.mesh(36, 18)
    kw = {"axlim_clip": True} if clip else {}
    ax.plot_surface(X, Y, Z, color=color, alpha=alpha, linewidth=0, shade=False, **kw)
    curves = [np.column_stack([X[i], Y[i], Z[i]]) for i in range(3, 18, 3)]
    curves += [np.column_stack([X[:, j], Y[:, j], Z[:, j]]) for j in range(0, 36, 6)]
    lines = []
    for k, c in enumerate(curves):
        ln, = ax.plot(c[:, 0], c[:, 1], c[:, 2], style, color=color, lw=0.6, alpha=0.6,
                      label=label if k == 0 else None, **kw)
        ln.set_gid(label or "area")
        lines.append(ln)
    return lines
