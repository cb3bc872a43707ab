"""The propagated perturbation sets of Chapter 5 (Sections 5.3-5.4): transition maps, ``W^o`` (5.30),
``W^i`` (5.15), the PSSS/PSTS and their constraint data, all horizons precomputed by
:class:`PropagatedSets`.

Perturbed dynamics (5.6): ``x_{k+1} = A^D x_k + B^D u_k + w_k`` with ``w_k`` in a convex polytope
``W`` (5.7) that contains the origin.

Propagated sets (what the thesis says, and what is implemented)
---------------------------------------------------------------
Outer stage, (5.27)-(5.31).  Under the closed-loop control (5.27) the deviation of the perturbed
state from the deterministic one obeys ``e_{k+1} = (A^D - B^D H^D_{k[Ns]}) e_k + w_k``,
``e_j = 0``, hence

    W^o_{Ns|j} = (+)_{i=j}^{Ns-1} Phibar_[Ns](Ns, i+1) W                          (5.30)

with ``Phibar_[Ns](n2, n1) = (A^D - B^D H^D_{n2-1[Ns]}) ... (A^D - B^D H^D_{n1[Ns]})`` (5.31) (the
product is a state-transition matrix: later factors on the left).  The perturbation of the *last*
step enters with ``Phibar(Ns, Ns) = I``.  So W^o involves the **closed-loop** matrices, not only
``A^D``.  With the lookup (5.28), ``H^D_{k[Ns]} = H^D_{N_o-(Ns-k)}`` depends on the number of steps
to go ``m = Ns - k`` only; writing ``F_m = A^D - B^D H^D_{N_o-m}`` (``m = 1, 2, ...``) and

    Phi_0 = I,   Phi_h = F_1 F_2 ... F_h = Phi_{h-1} F_h,

(5.30) becomes ``W^o_{Ns|j} = (+)_{h=0}^{n-1} Phi_h W`` with ``n = Ns - j``: it depends on
``Ns - j`` only (Lemma 5.1, item 2), and horizon ``n + 1`` adds the single term ``Phi_n W`` to
horizon ``n`` (Lemma 5.1, items 1 and 3, since ``0 in W``).  Note that (5.9)/(5.11) write
``Phibar(Ns, k)`` for the perturbation ``w_k``; that is off by one (``w_k`` first enters
``x_{k+1}``), and (5.30) (``Phibar(Ns, i+1)``) is the correct form - it is what is implemented and
what the tests check against simulation of (5.6) under (5.27).

Inner stage, (5.12)-(5.15).  The inner control (5.8b) is open loop (it depends on ``x_0^i`` and
``r_N`` only), so the perturbations propagate through ``A^D`` alone:

    W^i_N = (+)_{k=Ns}^{N-1} (A^D)^{N-1-k} W = (+)_{h=0}^{N-Ns-1} (A^D)^h W         (5.15)

(powers ``0 .. N-Ns-1``; it depends on ``N - Ns`` only).

Dead-beat saturation.  The gains (5.4f) solve a *fixed-endpoint* problem: from any state at least
``c`` steps before ``Ns`` (``c`` = controllability index, 2 for the double integrator) the control
(5.27) reaches ``r_Ns`` exactly, so ``Phi_h = 0`` for ``h >= c`` (numerically ~1e-15) and
``W^o_{Ns|j} = W (+) F_1 W`` for every ``Ns - j >= 2``.  Lemma 5.1 holds (with equality), but the
PSSS does not keep growing with ``Ns`` as the text after Lemma 5.1 suggests.  Nothing here relies
on this: the code handles any closed loop (the tests also use generic, non-nilpotent ones).

PSSS / PSTS.  ``X^o_{Ns|j} = r_{Ns|j} (+) W^o_{Ns|j}`` (5.10)/(5.29) and
``X^i_N = r_N (+) W^i_N`` (5.14); see :func:`psss`, :func:`psts`.

How the optimisation uses them (exactly, with sets of the size of the problem)
------------------------------------------------------------------------------
* ``G^o (r_0^i - r_Ns) <= g^o`` of (P8)/(P-MPC) is ``r_0^i - r_Ns in W^o``: impose it in lifted form
  ``r_0^i - r_Ns = sum_h Phi_h w_h``, ``G_W w_h <= g_W`` (:meth:`MinkowskiSumOfMaps.lifted`).
* The vertex constraints (5.41), (5.44) and (5.24) see a vertex ``v`` only through its position
  ``C v`` (``D = C^T D_p C`` in (5.61a), ``|.|_p`` in (5.43)): (5.41) is affine in ``v`` and (5.44),
  (5.24) are convex in ``v``, so each holds for all of ``W^o`` (resp. ``W^i``) iff it holds at the
  vertices of the 2-D polygon ``C W^o`` (resp. ``C W^i``).  These polygons have few vertices
  (at most ``2 * 4 * n`` for a box ``W``) and are computed exactly
  (:class:`PSSSConstraints`, :class:`PSTSConstraints`).  A box (or zonotope) ``W`` stays a zonotope
  through the propagation (:func:`twostage.sets.sums.image_shadow`): its vertices are never listed, so
  the cost is polynomial in ``n``; a general polytope maps its vertices.

Everything for ``N_s^max`` horizons is precomputed by :class:`PropagatedSets`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twostage import values as v
from twostage.errors import ConfigError
from twostage.sets.geometry import _int, _projector, _ro, polygon_minkowski_sum
from twostage.sets.polytope import Polytope
from twostage.sets.sums import LiftedMembership, MinkowskiSumOfMaps, Zonotope, image_shadow

__all__ = [
    "PropagationTable",
    "PropagatedSets",
    "PSSSConstraints",
    "PSTSConstraints",
    "closed_loop_steps_to_go",
    "outer_transition_maps",
    "inner_transition_maps",
    "propagated_outer_set",
    "propagated_inner_set",
    "psss",
    "psts",
]


def closed_loop_steps_to_go(Ad, Bd, H) -> np.ndarray:
    """Closed-loop factors by steps to go, ``F_m = A^D - B^D H^D_{N_o-m}``, m = 1..N_o; (N_o, n, n).

    ``H`` is the (N_o, m_u, n) gain sequence ``H^D_0 .. H^D_{N_o-1}`` of (5.4f) computed with boundary
    time ``N_o`` (e.g. ``twostage.linear.discrete.DiscreteLQ(...).H``).  By (5.28) the outer-stage factor
    applied at time ``k`` for switching time ``Ns`` is ``F_{Ns-k}``.

    Parameters
    ----------
    Ad : (n, n) ``A^D``; Bd : (n, m_u) ``B^D``.
    H : (N_o, m_u, n) gains ``H^D_0 .. H^D_{N_o-1}``.

    Returns
    -------
    (N_o, n, n) array, ``F_1 .. F_{N_o}``.
    """
    Ad = v.matrix(Ad, "Ad")
    n = Ad.shape[0]
    Bd = v.matrix(Bd, "Bd")
    if Bd.shape[0] != n:
        raise ConfigError(f"Bd: expected {n} rows, got {Bd.shape[0]}")
    H = v.finite_array(H, "H")
    if H.ndim != 3 or H.shape[1:] != (Bd.shape[1], n):
        raise ConfigError(f"H: expected shape (N_o, {Bd.shape[1]}, {n}), got {H.shape}")
    return Ad[None] - np.einsum("ij,kjl->kil", Bd, H[::-1])


def _factors(closed_loop, count: int, name: str) -> np.ndarray:
    """(count, n, n) factors F_1..F_count from a single matrix or a steps-to-go sequence."""
    arr = v.finite_array(closed_loop, name)
    if arr.ndim == 2:
        if arr.shape[0] != arr.shape[1]:
            raise ConfigError(f"{name}: must be square, got shape {arr.shape}")
        return np.broadcast_to(arr, (count,) + arr.shape)
    if arr.ndim != 3 or arr.shape[1] != arr.shape[2]:
        raise ConfigError(f"{name}: expected an (n, n) matrix or an (M, n, n) steps-to-go sequence, got {arr.shape}")
    if arr.shape[0] < count:
        raise ConfigError(f"{name}: need at least {count} steps-to-go factors, got {arr.shape[0]}")
    return arr[:count]


def outer_transition_maps(closed_loop, horizon: int) -> np.ndarray:
    """``Phi_0 = I, Phi_h = F_1 ... F_h`` for ``h = 0..horizon-1``; (horizon, n, n).

    ``Phi_h = Phibar_[Ns](Ns, Ns-h)`` of (5.31): the map of the perturbation applied ``h + 1`` steps
    before switching.  ``closed_loop`` is either the steps-to-go sequence ``F_m`` (M >= horizon-1,
    n, n) from :func:`closed_loop_steps_to_go` or one (n, n) matrix used for every step (e.g. ``A^D``
    for the open-loop variant, which is *not* (5.30) unless ``H = 0``).

    Parameters
    ----------
    closed_loop : (M, n, n) steps-to-go factors or one (n, n) matrix.
    horizon : int >= 0.

    Returns
    -------
    (horizon, n, n) array, ``Phi_0 .. Phi_{horizon-1}``.
    """
    horizon = _int(horizon, "horizon")
    arr = np.asarray(closed_loop, dtype=float)
    n = arr.shape[-1]
    F = _factors(closed_loop, max(horizon - 1, 0), "closed_loop")
    out = np.empty((horizon, n, n))
    if horizon:
        out[0] = np.eye(n)
    for h in range(1, horizon):
        out[h] = out[h - 1] @ F[h - 1]
    return out


def inner_transition_maps(Ad, horizon: int) -> np.ndarray:
    """``(A^D)^h`` for ``h = 0..horizon-1``; (horizon, n, n) - the maps of (5.15).

    Parameters
    ----------
    Ad : (n, n) ``A^D``.
    horizon : int >= 0, ``N - Ns``.

    Returns
    -------
    (horizon, n, n) array
    """
    Ad = v.matrix(Ad, "Ad")
    if Ad.shape[0] != Ad.shape[1]:
        raise ConfigError(f"Ad: must be square, got shape {Ad.shape}")
    return outer_transition_maps(Ad, horizon)


def _check_W(W, n: int) -> Polytope:
    if isinstance(W, Zonotope):
        raise ConfigError("W: give a Polytope (e.g. Polytope.box(half_widths))")
    if not isinstance(W, Polytope):
        raise ConfigError("W: must be a Polytope")
    if W.dim != n:
        raise ConfigError(f"W: dimension {W.dim} differs from the state dimension {n}")
    if not W.contains_origin():
        raise ConfigError("W: must contain the origin (assumption after (5.7))")
    return W


def propagated_outer_set(closed_loop, W: Polytope, horizon: int) -> MinkowskiSumOfMaps:
    """``W^o_{Ns|j} = (+)_{i=j}^{Ns-1} Phibar_[Ns](Ns, i+1) W`` (5.30) with ``horizon = Ns - j``.

    By Lemma 5.1 the set depends on ``Ns - j`` only; it is ``(+)_{h=0}^{horizon-1} Phi_h W`` with
    ``Phi_h`` from :func:`outer_transition_maps`.  ``closed_loop``: see there.

    Parameters
    ----------
    closed_loop : see :func:`outer_transition_maps`.
    W : Polytope in ``R^n`` containing the origin.
    horizon : int >= 0, ``Ns - j``.

    Returns
    -------
    MinkowskiSumOfMaps
    """
    maps = outer_transition_maps(closed_loop, horizon)
    n = np.asarray(closed_loop).shape[-1]
    return MinkowskiSumOfMaps(list(maps), _check_W(W, n), dim=n)


def propagated_inner_set(Ad, W: Polytope, horizon: int) -> MinkowskiSumOfMaps:
    """``W^i_N = (+)_{k=Ns}^{N-1} (A^D)^{N-1-k} W`` (5.15) with ``horizon = N - Ns``.

    Parameters
    ----------
    Ad : (n, n) ``A^D``.
    W : Polytope in ``R^n`` containing the origin.
    horizon : int >= 0, ``N - Ns``.

    Returns
    -------
    MinkowskiSumOfMaps
    """
    maps = inner_transition_maps(Ad, horizon)
    n = np.asarray(Ad).shape[-1]
    return MinkowskiSumOfMaps(list(maps), _check_W(W, n), dim=n)


def psss(r_Ns, W_o: MinkowskiSumOfMaps) -> MinkowskiSumOfMaps:
    """Predicted set of switching states ``X^o_{Ns|j} = r_{Ns|j} (+) W^o_{Ns|j}`` (5.10)/(5.29).

    Parameters
    ----------
    r_Ns : (n,) the planned switching state.
    W_o : MinkowskiSumOfMaps, ``W^o_{Ns|j}``.

    Returns
    -------
    MinkowskiSumOfMaps
    """
    return W_o.translate(r_Ns)


def psts(r_N, W_i: MinkowskiSumOfMaps) -> MinkowskiSumOfMaps:
    """Predicted set of terminal states ``X^i_N = r_N (+) W^i_N`` (5.14).

    Parameters
    ----------
    r_N : (n,) the planned terminal state.
    W_i : MinkowskiSumOfMaps, ``W^i_N``.

    Returns
    -------
    MinkowskiSumOfMaps
    """
    return W_i.translate(r_N)


def _position_weight(D, C: np.ndarray, name: str = "D") -> np.ndarray:
    """``D_p`` with ``D = C^T D_p C`` (D only weighs the projected coordinates), else ConfigError."""
    n = C.shape[1]
    D = v.matrix(D, name, (n, n))
    Dp = C @ D @ C.T
    if np.max(np.abs(C.T @ Dp @ C - D)) > 1e-12 * max(1.0, float(np.max(np.abs(D)))):
        raise ConfigError(f"{name}: must only weigh the position coordinates (D = C^T D_p C), "
                          "otherwise the 2-D position polygon is not enough")
    return Dp


@dataclass(frozen=True, eq=False)
class PSSSConstraints:
    """What (P8)/(P-MPC(Ns)) need from the PSSS ``X^o_{Ns|j} = r_{Ns|j} (+) W^o_{Ns|j}`` (5.29).

    * ``lifted`` - :class:`LiftedMembership` of ``W^o_{Ns|j}`` for ``G^o (r_0^i - r_Ns) <= g^o``:
      ``r_0^i - r_Ns = lifted.M @ w`` with ``w_h in W``.  Block ``h`` is the perturbation
      ``w_{Ns-1-h}`` (applied ``h + 1`` steps before switching).
    * ``position_vertices`` (m, 2) - CCW vertices of the position polygon ``C W^o_{Ns|j}``.  The
      vertex constraints (5.41) ``(r_Ns + v_k - r_s)^T D r_s >= 0`` and (5.44)
      ``|x_j|_p^2 >= |r_Ns + v_k|_p^2`` over the 4-D vertices ``v_k`` are equivalent to the same
      constraints over these m points (``D`` and ``|.|_p`` see positions only).
    * ``vertices_full`` (m, n) - the same points padded with zero velocity, usable verbatim in the
      thesis's 4-D formulas (they are *not* vertices of ``W^o``; see above).
    * ``position_polygon`` - the polygon as a 2-D :class:`Polytope` (H-rep via ``.H``).
    """

    horizon: int
    lifted: LiftedMembership
    position_vertices: np.ndarray
    vertices_full: np.ndarray
    position_polygon: Polytope
    position_projector: np.ndarray

    def separation_residuals(self, r_Ns, r_s, D) -> np.ndarray:
        """(5.41) left-hand sides ``(r_Ns + v_k - r_s)^T D r_s`` (feasible iff all >= 0); (m,)."""
        C = self.position_projector
        Dp = _position_weight(D, C)
        r_Ns = v.vector(r_Ns, "r_Ns", C.shape[1])
        r_s = v.vector(r_s, "r_s", C.shape[1])
        n_s = Dp @ (C @ r_s)
        return (C @ (r_Ns - r_s)) @ n_s + self.position_vertices @ n_s

    def ball_residuals(self, r_Ns, x_j) -> np.ndarray:
        """(5.44) ``|x_j|_p^2 - |r_Ns + v_k|_p^2`` (feasible iff all >= 0); (m,)."""
        C = self.position_projector
        r_Ns = v.vector(r_Ns, "r_Ns", C.shape[1])
        x_j = v.vector(x_j, "x_j", C.shape[1])
        P = C @ r_Ns + self.position_vertices
        return float(np.sum((C @ x_j) ** 2)) - np.sum(P ** 2, axis=1)


@dataclass(frozen=True, eq=False)
class PSTSConstraints:
    """What (P7)/(P8) need from the PSTS ``X^i_N = r_N (+) W^i_N`` (5.14).

    ``position_vertices`` (m, 2): CCW vertices of ``C W^i_N``; (5.24) ``|r_N + v_k|_D^2 <= d_2^2`` over
    the 4-D vertices is equivalent to the same constraint over these points.  ``vertices_full``: the
    same padded with zero velocity.  ``lifted``: membership of ``W^i_N`` (block ``h`` is ``w_{N-1-h}``).
    """

    horizon: int
    lifted: LiftedMembership
    position_vertices: np.ndarray
    vertices_full: np.ndarray
    position_polygon: Polytope
    position_projector: np.ndarray

    def target_residuals(self, r_N, D, d2: float) -> np.ndarray:
        """(5.24) ``d_2^2 - |r_N + v_k|_D^2`` (feasible iff all >= 0); (m,)."""
        C = self.position_projector
        Dp = _position_weight(D, C)
        r_N = v.vector(r_N, "r_N", C.shape[1])
        P = C @ r_N + self.position_vertices
        return float(d2) ** 2 - np.einsum("ki,ij,kj->k", P, Dp, P)


class PropagationTable:
    """The sums ``S_h = (+)_{i=0}^{h-1} Phi_i W`` for every horizon ``h = 0..N_max``, built incrementally.

    ``Phi_0 = I`` and ``Phi_i = Phi_{i-1} F_i``; horizon ``h + 1`` adds the single term ``Phi_h W`` to
    horizon ``h``.  Stored per horizon: the lifted map stack (a view of one (n, N_max dw) array), the
    exact position polygon (CCW vertices, ``polygon_{h+1} = polygon_h (+) C Phi_h W`` by edge
    merging) and the interval hull (support values in ``+-e_i``).  No 4-D facet is ever enumerated.

    Parameters
    ----------
    closed_loop : (n, n) matrix or (M, n, n) steps-to-go sequence ``F_1, F_2, ...`` (M >= N_max-1).
    W : :class:`Polytope` in ``R^n`` containing the origin.
    N_max : largest horizon.
    position_dims : coordinates of the position (default ``(0, 1)``) or a (2, n) matrix ``C``.
    """

    def __init__(self, closed_loop, W: Polytope, N_max: int, *, position_dims=(0, 1)) -> None:
        N_max = _int(N_max, "N_max", 0)
        arr = np.asarray(closed_loop, dtype=float)
        if arr.ndim not in (2, 3):
            raise ConfigError(f"closed_loop: expected (n, n) or (M, n, n), got shape {arr.shape}")
        n = arr.shape[-1]
        self.W = _check_W(W, n)
        self.N_max, self.n, self.dw = N_max, n, W.dim
        self.C = _ro(_projector(position_dims, n, "position_dims"))
        if self.C.shape[0] != 2:
            raise ConfigError(f"position_dims: need 2 position coordinates, got {self.C.shape[0]}")
        maps = outer_transition_maps(closed_loop, N_max)                # (N_max, n, n)
        self.maps = _ro(maps)
        self._M_all = _ro(np.transpose(maps, (1, 0, 2)).reshape(n, N_max * self.dw))
        polys = [np.zeros((1, 2))]
        lo = [np.zeros(n)]
        hi = [np.zeros(n)]
        E = np.eye(n)
        for h in range(N_max):
            # a box / zonotope W stays a zonotope (O(n) shadow vertices, no 2^n vertex list)
            term = image_shadow(W, self.C @ maps[h])
            polys.append(_ro(polygon_minkowski_sum([polys[-1], term])))
            lo.append(lo[-1] - W.support(-E @ maps[h]))
            hi.append(hi[-1] + W.support(E @ maps[h]))
        self._polys = polys
        self._lo, self._hi = _ro(lo), _ro(hi)

    def _h(self, horizon) -> int:
        return _int(horizon, "horizon", 0, self.N_max)

    def set(self, horizon: int) -> MinkowskiSumOfMaps:
        """``S_h`` as a :class:`MinkowskiSumOfMaps` (``h = horizon``)."""
        h = self._h(horizon)
        return MinkowskiSumOfMaps(list(self.maps[:h]), self.W, dim=self.n)

    def lifted(self, horizon: int) -> LiftedMembership:
        """The lifted membership data of ``S_h`` (a view of the stored maps)."""
        h = self._h(horizon)
        G, g = self.W.H
        return LiftedMembership(self._M_all[:, : h * self.dw], _ro(np.zeros(self.n)), G, g, h, self.dw,
                                self.W.box_bounds)

    def polygon_vertices(self, horizon: int) -> np.ndarray:
        """(m, 2) CCW vertices of ``C S_h``."""
        return self._polys[self._h(horizon)]

    def polygon(self, horizon: int) -> Polytope:
        """The position polygon ``C S_h`` as a 2-D :class:`Polytope`."""
        return Polytope(self.polygon_vertices(horizon))

    def interval_hull(self, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)``, each (n,), of ``S_h``."""
        h = self._h(horizon)
        return self._lo[h], self._hi[h]

    def support(self, horizon: int, direction):
        """The support function of ``S_h``; (n,) -> float, (N, n) -> (N,)."""
        return self.set(horizon).support(direction)

    def _vertices_full(self, P2: np.ndarray) -> np.ndarray:
        # points x with C x = p and zero components orthogonal to the position coordinates
        return P2 @ np.linalg.pinv(self.C).T


class PropagatedSets:
    """Precomputed propagated sets for the robust denied-area controller (Sections 5.3-5.4).

    * outer: ``W^o`` (5.30) for every horizon ``n = Ns - j`` in ``0..N_max`` (Lemma 5.1: it depends on
      ``Ns - j`` only), built from the closed-loop factors ``F_m = A^D - B^D H^D_{N_o-m}``;
    * inner: ``W^i`` (5.15) for every inner horizon ``N - Ns`` in ``0..inner_max`` (powers of ``A^D``).

    Parameters
    ----------
    W : :class:`Polytope` in ``R^n`` containing the origin (e.g. ``Polytope.box([0.1] * 4)``, (5.62)).
    N_max : largest outer horizon (``N_s^max`` for ``j = 0``).
    closed_loop : steps-to-go factors (M >= N_max-1, n, n) (:func:`closed_loop_steps_to_go`), or one (n, n)
        matrix for a time-invariant loop.  Use :meth:`from_lq` to take them from a
        :class:`twostage.linear.discrete.DiscreteLQ`.
    Ad : (n, n) ``A^D`` for the inner stage.
    inner_max : largest inner horizon (default ``N_max``).
    position_dims : position coordinates (default ``(0, 1)``) or a (2, n) matrix.
    """

    def __init__(self, W: Polytope, N_max: int, *, closed_loop, Ad, inner_max: int | None = None,
                 position_dims=(0, 1)) -> None:
        N_max = _int(N_max, "N_max", 0)
        Ad = v.matrix(Ad, "Ad")
        inner_max = N_max if inner_max is None else _int(inner_max, "inner_max", 0)
        self.outer = PropagationTable(closed_loop, W, N_max, position_dims=position_dims)
        if self.outer.n != Ad.shape[0]:
            raise ConfigError(f"Ad: expected shape ({self.outer.n}, {self.outer.n}), got {Ad.shape}")
        self.inner = PropagationTable(Ad, W, inner_max, position_dims=position_dims)
        self.W, self.N_max, self.inner_max, self.Ad = W, N_max, inner_max, _ro(Ad)

    @classmethod
    def from_lq(cls, lq, W: Polytope, N_max: int, *, inner_max: int | None = None,
                position_dims=(0, 1)) -> "PropagatedSets":
        """Take ``A^D, B^D, H^D`` from a ``DiscreteLQ`` (needs ``lq.N_o >= N_max``).

        Parameters
        ----------
        lq : :class:`twostage.linear.discrete.DiscreteLQ` with ``N_o >= N_max``.
        W, N_max, inner_max, position_dims : as for :class:`PropagatedSets`.

        Returns
        -------
        PropagatedSets
        """
        if lq.N_o < N_max:
            raise ConfigError(f"N_max: {N_max} exceeds the LQ boundary time N_o = {lq.N_o}")
        F = closed_loop_steps_to_go(lq.Ad, lq.Bd, lq.H)
        return cls(W, N_max, closed_loop=F, Ad=lq.Ad, inner_max=inner_max, position_dims=position_dims)

    # ------------------------------------------------------------------ sets
    def outer_set(self, horizon: int) -> MinkowskiSumOfMaps:
        """``W^o_{Ns|j}`` with ``horizon = Ns - j`` (5.30).

        Parameters
        ----------
        horizon : int in ``[0, N_max]``, ``Ns - j``.

        Returns
        -------
        MinkowskiSumOfMaps
        """
        return self.outer.set(horizon)

    def outer_set_at(self, Ns: int, j: int) -> MinkowskiSumOfMaps:
        """``W^o_{Ns|j}`` by (Ns, j); equals :meth:`outer_set` ``(Ns - j)`` (Lemma 5.1, item 2)."""
        Ns, j = _int(Ns, "Ns", 0), _int(j, "j", 0)
        if j > Ns:
            raise ConfigError(f"j: must be <= Ns = {Ns}, got {j}")
        return self.outer_set(Ns - j)

    def inner_set(self, horizon: int) -> MinkowskiSumOfMaps:
        """``W^i_N`` with ``horizon = N - Ns`` (5.15).

        Parameters
        ----------
        horizon : int in ``[0, inner_max]``, ``N - Ns``.

        Returns
        -------
        MinkowskiSumOfMaps
        """
        return self.inner.set(horizon)

    def psss_constraints(self, horizon: int) -> PSSSConstraints:
        """Constraint data of the PSSS for ``horizon = Ns - j`` ((P8), (P-MPC(Ns))).

        Parameters
        ----------
        horizon : int in ``[0, N_max]``, ``Ns - j``.

        Returns
        -------
        PSSSConstraints
        """
        t = self.outer
        P2 = t.polygon_vertices(horizon)
        return PSSSConstraints(int(horizon), t.lifted(horizon), P2, _ro(t._vertices_full(P2)),
                               Polytope(P2), t.C)

    def psts_constraints(self, horizon: int) -> PSTSConstraints:
        """Constraint data of the PSTS for ``horizon = N - Ns`` ((P7), (P8)).

        Parameters
        ----------
        horizon : int in ``[0, inner_max]``, ``N - Ns``.

        Returns
        -------
        PSTSConstraints
        """
        t = self.inner
        P2 = t.polygon_vertices(horizon)
        return PSTSConstraints(int(horizon), t.lifted(horizon), P2, _ro(t._vertices_full(P2)),
                               Polytope(P2), t.C)

    def psss(self, r_Ns, horizon: int) -> MinkowskiSumOfMaps:
        """``X^o_{Ns|j} = r_{Ns|j} (+) W^o_{Ns|j}`` (5.29), ``horizon = Ns - j``."""
        return psss(r_Ns, self.outer_set(horizon))

    def psts(self, r_N, horizon: int) -> MinkowskiSumOfMaps:
        """``X^i_N = r_N (+) W^i_N`` (5.14), ``horizon = N - Ns``."""
        return psts(r_N, self.inner_set(horizon))
