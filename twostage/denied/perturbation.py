"""The perturbation set ``W`` of a denied-area problem and its propagated sets (Section 5.3).

* :func:`_as_polytope`: ``W`` from every form the library and the ``perturbation`` section accept (a box
  half-width or ``n`` of them, vertices, ``(G, g)``, a mapping), checked to contain the origin;
* :class:`_SetData`: the lifted maps of ``W^o`` (per horizon) and ``W^i`` and the exact vertices of their
  position projections (2-D: :class:`twostage.sets.PropagatedSets`; 3-D: zonotope shadows and hulls).

Used by :class:`twostage.denied.problem.DeniedAreaProblem`.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from twostage.errors import ConfigError
from twostage.linear import DiscreteLQ
from twostage.sets import (Polytope, PropagatedSets, closed_loop_steps_to_go, image_shadow, inner_transition_maps,
                           outer_transition_maps)
from twostage.values import as_list, is_number, kind_of, parse_number, parse_vector

__all__: list[str] = []


def _box(half, n: int) -> Polytope:
    """The box ``[-h, h]`` from one half-width (every coordinate) or ``n`` of them."""
    half = as_list(half)
    if is_number(half):
        h = np.full(n, parse_number(half, "W"))
    else:
        h = parse_vector(half, "W", n, what=f" (box half-widths, n = {n} states; or one number)")
    if np.any(h <= 0):
        raise ConfigError(f"W: box half-widths must be positive, got {h.tolist()}")
    return Polytope.box(h)


def _flat_numbers(value) -> bool:
    value = as_list(value)
    return is_number(value) or (isinstance(value, (list, tuple)) and len(value) > 0
                                and all(is_number(as_list(x)) for x in value))


def _as_polytope(W, n: int) -> Polytope:
    """``W`` from a Polytope, a box half-width (a number or ``n`` numbers), a (k, n) vertex array, a
    ``(G, g)`` pair or a mapping ``{"box": ..}`` / ``{"vertices": ..}`` / ``{"G": .., "g": ..}`` (the
    forms of the ``perturbation`` section of a configuration)."""
    try:
        if isinstance(W, Polytope):
            P = W
        elif isinstance(W, Mapping):
            keys = [k for k in ("box", "vertices", "G", "g") if k in W]
            if keys == ["box"]:
                P = _box(W["box"], n)
            elif keys == ["vertices"]:
                P = Polytope(W["vertices"])
            elif keys == ["G", "g"]:
                P = Polytope.from_halfspaces(W["G"], W["g"])
            else:
                raise ConfigError("W: a mapping needs exactly one of 'box', 'vertices', or 'G' and 'g'")
        elif _flat_numbers(W):
            P = _box(W, n)
        elif isinstance(W, tuple) and len(W) == 2:
            P = Polytope.from_halfspaces(W[0], W[1])
        elif isinstance(W, (bool, np.bool_, str)) or W is None:
            raise ConfigError(f"W: must be a Polytope, a box half-width (a number or {n} numbers), a vertex array "
                              f"or (G, g), got {kind_of(W)}")
        else:
            P = Polytope(W)
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith("W") else f"W: {msg}") from None
    if P.dim != n:
        raise ConfigError(f"W: dimension {P.dim} differs from the state dimension {n}")
    if not P.contains_origin():
        G, g = P.H                     # unit-norm rows: -g_i is the distance of 0 beyond facet i
        i = int(np.argmin(g))
        raise ConfigError(f"W: must contain the origin (assumption after (5.7)); the origin lies {-float(g[i]):.4g} "
                          f"outside W (beyond facet {i}: G[{i}] w <= {float(g[i]):.4g})")
    return P


def _describe_W(W: Polytope) -> str:
    box = W.box_bounds
    if box is not None:
        lo, hi = box
        if np.allclose(-lo, hi) and np.allclose(hi, hi[0]):
            return f"box {float(hi[0]):g}"
        return f"box {np.round(lo, 6).tolist()}..{np.round(hi, 6).tolist()}"
    return f"polytope with {len(W.vertices)} vertices"


#: ``to_dict()["W"]["vertices"]`` lists the vertices of ``W`` up to ``2^W_VERTICES_LISTED_DIM`` of them
#: (else ``None`` and ``num_vertices``).
W_VERTICES_LISTED_DIM = 10


# ============================================================================ set data
def _hull_vertices(points: np.ndarray, scale: float) -> np.ndarray:
    return np.asarray(Polytope(points, rtol=1e-10).vertices, dtype=float)     # p = 2 or 3, any rank


def _projected_sum(maps: np.ndarray, W: Polytope, C: np.ndarray) -> list[np.ndarray]:
    """Vertices of ``C (+)_{m<h} M_m W`` for h = 0..len(maps) (any position dimension).

    Terms whose projected image is below 1e-13 of the running size are skipped (the dead-beat
    terms of the outer loop, ~1e-15): their contribution is below round-off.
    """
    lo, hi = W.interval_hull()
    wmax = float(max(np.max(np.abs(lo)), np.max(np.abs(hi))))
    p = C.shape[0]
    out = [np.zeros((1, p))]
    cur = out[0]
    for Mk in maps:
        term = image_shadow(W, C @ Mk)          # a box / zonotope W: no 2^n vertex list
        size = float(np.max(np.abs(term))) if term.size else 0.0
        ref = max(float(np.max(np.abs(cur))), wmax, 1e-300)
        if size > 1e-13 * ref:
            pts = (cur[:, None, :] + term[None, :, :]).reshape(-1, p)
            cur = _hull_vertices(pts, ref)
        out.append(cur)
    return out


class _SetData:
    """Lifted maps and position-projection vertices of ``W^o`` (per horizon) and ``W^i``."""

    def __init__(self, lq: DiscreteLQ, W: Polytope, Ns_max: int, inner_steps: int, position: tuple[int, ...]):
        n, p = lq.n, len(position)
        self.C = np.zeros((p, n))
        self.C[np.arange(p), list(position)] = 1.0
        F = closed_loop_steps_to_go(lq.Ad, lq.Bd, lq.H)
        if p == 2:
            ps = PropagatedSets(W, Ns_max, closed_loop=F, Ad=lq.Ad, inner_max=inner_steps,
                                position_dims=tuple(position))
            self.outer_maps = np.array(ps.outer.maps)
            self.inner_maps = np.array(ps.inner.maps[:inner_steps])
            self.outer_vertices = [np.array(ps.outer.polygon_vertices(h)) for h in range(Ns_max + 1)]
            self.inner_vertices = np.array(ps.inner.polygon_vertices(inner_steps))
            self.propagated = ps
        else:
            self.outer_maps = outer_transition_maps(F, Ns_max)
            self.inner_maps = inner_transition_maps(lq.Ad, inner_steps)
            self.outer_vertices = _projected_sum(self.outer_maps, W, self.C)
            self.inner_vertices = _projected_sum(self.inner_maps, W, self.C)[-1]
            self.propagated = None
        self.m_outer = max(len(V) for V in self.outer_vertices[1:])
        self.m_inner = len(self.inner_vertices)

    def padded_outer(self, h: int) -> np.ndarray:
        V = self.outer_vertices[h]
        if len(V) == self.m_outer:
            return V
        return np.vstack([V, np.repeat(V.mean(axis=0, keepdims=True), self.m_outer - len(V), axis=0)])

    def lifted(self, h: int) -> np.ndarray:
        """``[M_0, .., M_{h-1}]`` (n, h n)."""
        maps = self.outer_maps[:h]
        n = maps.shape[1]
        return np.transpose(maps, (1, 0, 2)).reshape(n, h * maps.shape[2])
