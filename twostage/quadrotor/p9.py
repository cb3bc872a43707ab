"""Inner-stage QP (P9) of Section 6.4.3, built in CasADi and code-generated to C.

Problem (P9) (thesis (P9), with (5.3d) and (5.24))::

    minimise_{s_N in R^n}  1/2 | (A^D)^{N-Ns} s_Ns - s_N |^2_{Delta^D(Ns,N)^-1}
    subject to             G_t (s_{N,p} + v_k) <= g_t,   k = 1..m,

where ``s_{N,p} = C s_N`` is the position part of ``s_N`` (``C = [I_2, 0]``, state (6.29)
``s = [x, y, xdot, ydot]``), ``v_1..v_m`` are the vertices of the (approximate) propagated position
set ``pW_N`` (6.37) and ``{r : G_t r <= g_t}`` is a polygonal approximation of the elliptic target
``{r : (r - c)^T D_p (r - c) <= d_2^2}`` of (5.24)/(P7).

Collapsed constraints.  Row ``i`` of the vertex constraints holds for all ``k`` iff
``G_t,i s_{N,p} <= g_t,i - max_k G_t,i v_k = g_t,i - h_{pW}(G_t,i)`` with ``h`` the support function
of the propagated set (the max of a linear function over a polytope is attained at a vertex), so the
``m * n_f`` rows collapse to one row per facet::

    A s_N <= b,   A = G_t C  (n_f x n),   b = g_t - h_{pW}(G_t)   (n_f,)

This is also exact for any convex propagated set given only through its support function
(``G_t (p + v) <= g_t for all v in pW  <=>  G_t,i p + h(G_t,i) <= g_t,i``).  ``A, b`` do not depend
on the run-time parameter ``s_Ns``: feasibility of (P9) is decided once at build time
(:attr:`P9Problem.feasible`, :attr:`P9Problem.margin` = Chebyshev radius of ``{p : G_t p <= b}``,
negative when the propagated set does not fit in the target polygon).

Target polygon (safe side).  The polygon is *inscribed* in the ellipse: the image of a regular
``n_f``-gon inscribed in the unit circle under the map taking the circle onto the ellipse (vertices
on the ellipse, at its principal axes for ``j = 0``).  So ``polygon subset ellipse`` and a predicted
set of terminal states inside the polygon is inside the true target; a circumscribed polygon would
not guarantee (5.24) and is not offered.  The price is the area ratio
``n_f sin(2 pi / n_f) / (2 pi)`` (0.90 for 8 facets, 0.974 for 16, 0.994 for 32).

QP in standard form (variables ``x = s_N``, all ``n`` states; the velocity part enters only the
objective - it could be eliminated in closed form, ``s_{N,v} = e_v - Delta_vp Delta_pp^-1 (e_p - s_{N,p})``
with ``e = (A^D)^{N-Ns} s_Ns``, but the general ``n``-variable QP is kept so that OSQP, Clarabel and
cvxpy see the same problem)::

    minimise 1/2 x^T H x + q^T x + const,  H = Delta^-1,  q = -H e,  const = 1/2 e^T H e
    subject to  -inf <= A x <= b

Open-loop control (6.38), ``k = Ns..N-1`` (the same form as (5.26)/(5.5b))::

    u_k = -(R^D)^-1 (B^D)^T ((A^D)^T)^{N-k-1} Delta^-1 (e - s_N*)

Applied to the noiseless model from ``s_Ns`` they reach ``s_N*`` exactly:
``(A^D)^{N-Ns} s_Ns + sum_k (A^D)^{N-1-k} B^D u_k = e - Delta Delta^-1 (e - s_N*) = s_N*``.

Backends (:data:`BACKENDS`)
---------------------------
* ``"compiled"`` - the CasADi Function ``(s_Ns, H, Phi, A, b, K) -> (s_N, cost, lam, u)`` (conic
  plugin ``daqp`` by default, plus the (6.38) controls) generated to C, compiled with the system C
  compiler at first use, cached by a hash of the generated source (which depends on the problem
  *structure* ``n, m, n_f, N - Ns`` and the solver options only; the numbers are run-time inputs)
  and loaded back with ``casadi.external``; evaluated through ``Function.buffer()`` on numpy
  buffers bound once (about a microsecond per solve).  See :mod:`twostage.codegen`.
* ``"interpreted"`` - the same CasADi Function evaluated by CasADi's VM (normal call).  Used
  automatically, after one :class:`twostage.codegen.CodegenWarning`, when there is no C compiler.
* In a control loop, :meth:`P9Problem.realtime` instead of :meth:`P9Problem.solve`: the same results
  (bit for bit for ``"compiled"``) from a driver that sets DAQP up once and is called as a CPython
  builtin, outputs written in place (:mod:`twostage.quadrotor.p9_realtime`).
* ``"osqp"``, ``"clarabel"`` - native APIs (set up once, ``update(q=...)`` per solve), tightened
  tolerances (OSQP: ``eps_abs = eps_rel = 1e-10`` with polishing).  References for the tests.
* ``"cvxpy"`` - the thesis form, written directly: with vertices available the ``m * n_f`` vertex
  constraints are imposed as such (an independent check of the collapse).

Generated conic plugins, measured here (casadi 3.8.2 wheel, gcc 12, ``-O2``; thesis example with
16 facets and ``N - Ns = 50``, QP plus the 100 control values): ``daqp`` works (static
``libdaqpstat.a``; median about 1.7 us per solve, no failure in thousands of instances), ``osqp`` works
(static ``libosqpstatic.a``; about 60 us with the tight tolerances), ``qrqp`` generates
self-contained C but fails on some well-conditioned instances ("Failed to calculate search
direction", casadi#3141; 3 of 1000 here), so ``daqp`` is the default.  The thesis needed 7.1 ms with
CVXGEN for a 20 ms control period.  Reproduce with ``python -m twostage.quadrotor.p9_timing``.

Infeasibility: every backend reports ``status == "infeasible"`` (and no ``s_N``) from its own
solver status (DAQP exit flag ``-1``, OSQP/Clarabel/cvxpy primal-infeasible statuses).  The C code
of the compiled backend only returns a non-zero code; on such a return the same QP is re-evaluated
by the interpreted twin to read DAQP's exit flag (this only happens on the failure path).  Other
failures raise :class:`twostage.errors.SolverError`.

Typing the propagated set: (m, 2) position vertices, (m, n) state-space vertices (positions used),
an object with ``.support(directions)`` (a 2-D or n-D :class:`twostage.sets.Polytope` /
:class:`twostage.sets.MinkowskiSumOfMaps`; n-D directions are padded with zero velocity), or a
callable ``h(D) -> (k,)`` for directions ``D`` (k, 2).  The exact position polygon ``C W^i_N`` of
(5.15) is ``sets.propagated_inner_set(Ad, W, h).polygon_vertices()``; the thesis's cheaper outer
approximation (6.35) can be passed the same way.  (In (6.35) the ``B^D u_k`` terms cannot belong to a
*perturbation* set - the deterministic inputs move the nominal state, which (P9) accounts for through
``s_N`` - so that recursion is not reproduced here.)
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.optimize import linprog

from twostage import values as v
from twostage import codegen
from twostage.errors import ConfigError, SolverError
from twostage.linear import discretize_zoh
from twostage.quadrotor.p9_realtime import RealtimeP9
from twostage.quadrotor.p9_solution import DAQP_INFEASIBLE as _DAQP_INFEASIBLE
from twostage.quadrotor.p9_solution import P9Solution
from twostage.sets import Polytope, propagated_inner_set

__all__ = [
    "BACKENDS",
    "TargetPolygon",
    "inscribed_polygon",
    "support_values",
    "collapse_constraints",
    "P9Solution",
    "P9Problem",
    "thesis_example",
    "quadrotor_model",
]

BACKENDS = ("compiled", "interpreted", "osqp", "clarabel", "cvxpy")


# ============================================================================ target polygon
@dataclass(frozen=True)
class TargetPolygon:
    """``{r : G r <= g}`` inscribed in ``{r : (r - c)^T D_p (r - c) <= d2^2}``.

    G : (n_f, 2) unit-norm outward normals; g : (n_f,); vertices : (n_f, 2) CCW, on the ellipse;
    area_ratio : polygon area / ellipse area = ``n_f sin(2 pi / n_f) / (2 pi)``.
    """

    G: np.ndarray
    g: np.ndarray
    vertices: np.ndarray
    area_ratio: float

    def contains(self, r, tol: float = 1e-9):
        R = np.atleast_2d(np.asarray(r, dtype=float))
        ok = np.all(R @ self.G.T <= self.g + tol, axis=1)
        return bool(ok[0]) if np.ndim(r) == 1 else ok


def inscribed_polygon(Dp, d2: float, n_facets: int, center=None) -> TargetPolygon:
    """Polygon with ``n_facets`` facets inscribed in the ellipse ``(r - c)^T D_p (r - c) <= d2^2``.

    With ``D_p = U diag(lam) U^T`` the ellipse is ``c + d2 M B`` (``B`` the unit disc,
    ``M = U diag(lam^-1/2)``); the polygon is ``c + d2 M P`` with ``P`` the regular polygon inscribed in
    ``B`` with vertices at angles ``2 pi j / n_f``.  Facet ``j`` of ``P`` is ``n_j^T u <= cos(pi / n_f)``,
    ``n_j`` at angle ``(2 j + 1) pi / n_f``; mapped: ``n_j^T M^-1 (r - c) <= d2 cos(pi / n_f)``.

    Parameters
    ----------
    Dp : array_like
        (2, 2) symmetric positive definite shape of the target ellipse.
    d2 : float
        Its radius.
    n_facets : int
        Facets of the polygon (``>= 3``).
    center : array_like, optional
        (2,) centre ``c`` (default the origin).

    Returns
    -------
    TargetPolygon
    """
    Dp = v.positive_definite(v.matrix(Dp, "Dp", (2, 2)), "Dp")
    d2 = v.positive_scalar(d2, "d2")
    if isinstance(n_facets, bool) or not isinstance(n_facets, (int, np.integer)) or n_facets < 3:
        raise ConfigError(f"n_facets: must be an integer >= 3, got {n_facets!r}")
    nf = int(n_facets)
    c = np.zeros(2) if center is None else v.vector(center, "center", 2)
    lam, U = np.linalg.eigh(Dp)
    M = U / np.sqrt(lam)                        # U diag(lam^-1/2)
    Minv = np.sqrt(lam)[:, None] * U.T          # diag(lam^1/2) U^T
    th = 2 * np.pi * np.arange(nf) / nf
    verts = c + d2 * (np.column_stack([np.cos(th), np.sin(th)]) @ M.T)
    phi = th + np.pi / nf
    a = np.column_stack([np.cos(phi), np.sin(phi)]) @ Minv       # rows n_j^T M^-1
    nrm = np.linalg.norm(a, axis=1)
    G = a / nrm[:, None]
    g = (d2 * np.cos(np.pi / nf) + a @ c) / nrm
    if np.linalg.det(M) < 0:                    # keep vertices counter-clockwise
        verts = verts[::-1].copy()
    return TargetPolygon(G, g, verts, float(nf * np.sin(2 * np.pi / nf) / (2 * np.pi)))


# ============================================================================ support functions
def _as_support(propagated, n: int) -> tuple[Callable[[np.ndarray], np.ndarray], np.ndarray | None]:
    """``(h, vertices)``: vectorised support function of the position set and its vertices if known."""
    if isinstance(propagated, (np.ndarray, list, tuple)):
        P = v.finite_array(propagated, "propagated", ndim=2)
        if P.shape[0] == 0 or P.shape[1] not in (2, n):
            raise ConfigError(f"propagated: expected (m, 2) or (m, {n}) vertices, got shape {P.shape}")
        P = np.ascontiguousarray(P[:, :2])
        return (lambda D: np.max(D @ P.T, axis=1)), P
    if hasattr(propagated, "support"):
        dim = int(getattr(propagated, "dim", 2))
        if dim not in (2, n):
            raise ConfigError(f"propagated: set of dimension {dim}, expected 2 or {n}")

        def h(D, _s=propagated.support, _dim=dim):
            D = np.atleast_2d(D)
            if _dim != 2:
                D = np.hstack([D, np.zeros((D.shape[0], _dim - 2))])
            return np.asarray(_s(D), dtype=float).reshape(-1)
        return h, None
    if callable(propagated):
        def h(D, _f=propagated):
            D = np.atleast_2d(D)
            try:
                out = np.asarray(_f(D), dtype=float)
                if out.shape == (D.shape[0],):
                    return out
            except Exception:
                pass
            return np.array([float(_f(d)) for d in D])
        return h, None
    raise ConfigError("propagated: expected vertices, a set with .support(), or a support-function callable")


def support_values(propagated, directions, n: int = 4) -> np.ndarray:
    """Support function ``h_{pW}(d_i)`` of the propagated set for the rows ``d_i`` of ``directions``.

    Parameters
    ----------
    propagated : Polytope, MinkowskiSumOfMaps or array_like
        The set (see the module docstring for the accepted types).
    directions : array_like
        (k, 2) directions in the position plane.
    n : int
        State dimension of an n-D set (the directions are padded with zero velocity).

    Returns
    -------
    ndarray
        (k,) support values.
    """
    h, _ = _as_support(propagated, n)
    D = v.finite_array(directions, "directions", ndim=2)
    out = h(D)
    if out.shape != (D.shape[0],) or not np.all(np.isfinite(out)):
        raise ConfigError("propagated: support function must return one finite value per direction")
    return out


def collapse_constraints(G, g, propagated, n: int = 4) -> np.ndarray:
    """The per-facet rows ``G p <= b`` of (P9)'s target constraint with the set folded in.

    Parameters
    ----------
    G, g : array_like
        Target polygon ``G p <= g`` ((k, 2), (k,)).
    propagated : Polytope, MinkowskiSumOfMaps or array_like
        The propagated set ``pW`` (see :func:`support_values`).
    n : int
        State dimension of an n-D set.

    Returns
    -------
    ndarray
        (k,) right-hand side ``b = g - h_{pW}(G)``.
    """
    G = v.matrix(G, "G")
    if G.shape[1] != 2:
        raise ConfigError(f"G: expected 2 columns, got {G.shape[1]}")
    g = v.vector(g, "g", G.shape[0])
    return g - support_values(propagated, G, n)


# ============================================================================ the problem
class P9Problem:
    """(P9) for fixed ``(A^D, B^D, R^D)``, inner horizon ``N - Ns``, propagated set and target.

    Parameters
    ----------
    Ad, Bd : (n, n), (n, m) discrete system (5.1)/(5.2); positions are the first two states.
    RD : (m, m) positive definite ``R^D``.
    n_steps : inner horizon ``N - Ns`` (>= 1; ``Delta^D`` must be invertible).
    propagated : propagated position set ``pW_N`` (vertices, a set with ``.support`` or a callable;
        see the module docstring).
    Dp, d2, n_facets, center : the elliptic target and the facet count of the inscribed polygon.
    target : alternatively ``(G_t, g_t)`` of any polygon (rows need not be normalised).
    backend : default backend, ``"compiled"`` (falls back to ``"interpreted"`` without a compiler).
    plugin : CasADi conic plugin of the compiled/interpreted backends (``"daqp"``, ``"osqp"``, ``"qrqp"``).
    plugin_options : extra plugin options (merged into the defaults of :meth:`default_plugin_options`).
    cache_dir, max_threads : see :func:`twostage.codegen.build_shared_library`.

    Attributes
    ----------
    H (= Delta^-1), Delta, Phi (= (A^D)^{N-Ns}), A (n_f, n), b (n_f,), h (n_f,) support values,
    G_t, g_t, target (:class:`TargetPolygon` or ``None``), K (N-Ns, m, n) with ``u_j = K_j (e - s_N)``,
    feasible, margin, backend (actual default), build_info (:class:`twostage.codegen.BuildInfo` or None),
    position_vertices ((m, 2) or ``None``).
    """

    def __init__(self, Ad, Bd, RD, n_steps: int, propagated, Dp=None, d2: float | None = None,
                 n_facets: int = 16, *, center=None, target=None, backend: str = "compiled",
                 plugin: str = "daqp", plugin_options: Mapping | None = None, cache_dir=None,
                 max_threads: int = codegen.DEFAULT_MAX_THREADS) -> None:
        Ad = v.matrix(Ad, "Ad")
        n = Ad.shape[0]
        if Ad.shape != (n, n) or n < 2:
            raise ConfigError(f"Ad: must be square with at least 2 states, got shape {Ad.shape}")
        Bd = v.matrix(Bd, "Bd")
        if Bd.shape[0] != n:
            raise ConfigError(f"Bd: expected {n} rows to match Ad, got {Bd.shape[0]}")
        m = Bd.shape[1]
        RD = v.positive_definite(v.matrix(RD, "RD", (m, m)), "RD")
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
            raise ConfigError(f"n_steps: must be a positive integer, got {n_steps!r}")
        ns = int(n_steps)
        if backend not in BACKENDS:
            raise ConfigError(f"backend: must be one of {BACKENDS}, got {backend!r}")
        self.Ad, self.Bd, self.RD, self.n_steps, self.n, self.m = Ad, Bd, RD, ns, n, m
        self.plugin = str(plugin)

        # ---- Delta^D(Ns, N), its inverse, (A^D)^{N-Ns}, the (6.38) gains
        RiBt = sla.cho_solve(sla.cho_factor(RD), Bd.T)
        Gc = Bd @ RiBt
        Gc = 0.5 * (Gc + Gc.T)
        Delta = np.zeros((n, n))
        Apow = [np.eye(n)]
        for _ in range(ns):
            Delta = Ad @ Delta @ Ad.T + Gc
            Apow.append(Ad @ Apow[-1])
        Delta = 0.5 * (Delta + Delta.T)
        try:
            cf = sla.cho_factor(Delta)
        except np.linalg.LinAlgError:
            raise ConfigError(f"n_steps: Delta^D is singular for {ns} inner steps (not reachable)") from None
        H = sla.cho_solve(cf, np.eye(n))
        self.Delta, self.H, self.Phi = Delta, 0.5 * (H + H.T), Apow[ns]
        # u_j = -R^-1 B^T (A^T)^{ns-1-j} Delta^-1 (e - s_N)  (6.38), j = k - Ns
        self.K = np.stack([-RiBt @ Apow[ns - 1 - j].T @ self.H for j in range(ns)])      # (ns, m, n)

        # ---- target polygon and collapsed rows
        if target is not None:
            Gt, gt = target
            Gt = v.matrix(Gt, "target.G")
            if Gt.shape[1] != 2 or Gt.shape[0] < 3:
                raise ConfigError(f"target.G: expected (n_f >= 3, 2), got {Gt.shape}")
            gt = v.vector(gt, "target.g", Gt.shape[0])
            nrm = np.linalg.norm(Gt, axis=1)
            if np.any(nrm == 0):
                raise ConfigError("target.G: zero row")
            Gt, gt = Gt / nrm[:, None], gt / nrm
            self.target = None
        else:
            if Dp is None or d2 is None:
                raise ConfigError("Dp, d2: the elliptic target (or target=(G, g)) is required")
            self.target = inscribed_polygon(Dp, d2, n_facets, center)
            Gt, gt = self.target.G, self.target.g
        self.G_t, self.g_t, self.n_facets = Gt, gt, Gt.shape[0]
        self._support, self.position_vertices = _as_support(propagated, n)
        self.h = support_values(propagated, Gt, n)
        self.b = gt - self.h
        self.C = np.eye(2, n)
        self.A = Gt @ self.C

        # ---- build-time feasibility: Chebyshev radius of {p : G_t p <= b}
        nf = self.n_facets
        lp = linprog(np.r_[0.0, 0.0, -1.0], A_ub=np.hstack([Gt, np.ones((nf, 1))]), b_ub=self.b,
                     bounds=[(None, None), (None, None), (None, 1e9)], method="highs")
        if lp.status != 0:
            raise SolverError(f"feasibility LP failed: {lp.message}")
        self.margin = float(-lp.fun)
        self.feasible = self.margin >= -1e-12 * max(1.0, float(np.max(np.abs(self.b))))

        # ---- CasADi function, compiled twin, buffers
        self._lock = threading.Lock()
        self._build_casadi(plugin_options)
        self.build_info = None
        self._ext = None
        self.backend = backend
        if backend == "compiled":
            self._ext, self.build_info = codegen.compile_function(
                self.function, libraries=codegen.CONIC_LIBRARIES.get(self.plugin, ()),
                max_threads=max_threads, cache_dir=cache_dir)
            if self._ext is None:
                self.backend = "interpreted"
        self._bufs: dict[str, tuple] = {}
        self._osqp = self._clarabel = self._cvxpy = None
        self._cache_dir = cache_dir
        self._realtime = None

    # ------------------------------------------------------------------ CasADi
    @staticmethod
    def default_plugin_options(plugin: str) -> dict:
        """Solver options used for the CasADi conic (tolerances tightened; no printing)."""
        if plugin == "daqp":
            return {"daqp": {"primal_tol": 1e-10, "iter_limit": 1000}}
        if plugin == "qrqp":
            return {"print_iter": False, "print_header": False, "print_info": False}
        if plugin == "osqp":
            return {"osqp": {"verbose": False, "eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True,
                             "max_iter": 200000}}
        return {}

    def _build_casadi(self, plugin_options) -> None:
        import casadi as ca

        n, m, ns, nf = self.n, self.m, self.n_steps, self.n_facets
        self._A_sp = ca.horzcat(ca.Sparsity.dense(nf, 2), ca.Sparsity(nf, n - 2))
        s0 = ca.MX.sym("s_Ns", n)
        H = ca.MX.sym("H", n, n)
        Phi = ca.MX.sym("Phi", n, n)
        A = ca.MX.sym("A", self._A_sp)
        b = ca.MX.sym("b", nf)
        K = ca.MX.sym("K", m * ns, n)
        opts = {"error_on_fail": False}
        opts.update(self.default_plugin_options(self.plugin))
        for k, val in (plugin_options or {}).items():
            if isinstance(val, Mapping) and isinstance(opts.get(k), Mapping):
                opts[k] = {**opts[k], **val}
            else:
                opts[k] = val
        self._plugin_opts = opts
        self.name = f"p9_{self.plugin}_n{n}_m{m}_f{nf}_h{ns}"
        qp = ca.conic(f"{self.name}_qp", self.plugin, {"h": ca.Sparsity.dense(n, n), "a": self._A_sp}, opts)
        e = Phi @ s0
        r = qp(h=H, g=-(H @ e), a=A, lba=-ca.inf, uba=b)
        x = r["x"]
        z = e - x
        cost = 0.5 * ca.dot(z, H @ z)
        u = ca.reshape(K @ z, m, ns)
        self.function = ca.Function(self.name, [s0, H, Phi, A, b, K], [x, cost, r["lam_a"], u],
                                    ["s_Ns", "H", "Phi", "A", "b", "K"], ["s_N", "cost", "lam", "u"])
        self._conic = qp
        self._A_dm = ca.DM(self._A_sp, self.A[:, :2].ravel(order="F"))
        self._Kst = self.K.reshape(ns * m, n)

    def _data_arrays(self) -> list[np.ndarray]:
        """Fresh nonzero buffers (column-major) of the constant inputs H, Phi, A, b, K."""
        return [np.ascontiguousarray(self.H.ravel(order="F")), np.ascontiguousarray(self.Phi.ravel(order="F")),
                np.ascontiguousarray(self.A[:, :2].ravel(order="F")), self.b.copy(),
                np.ascontiguousarray(self._Kst.ravel(order="F"))]

    def _buffer(self, which: str):
        """``(fb, evaluate, s_in, outs)`` for the compiled or interpreted Function, bound once."""
        if which not in self._bufs:
            f = self._ext if which == "compiled" else self.function
            fb, ev = f.buffer()
            ins = [np.zeros(self.n)] + self._data_arrays()
            outs = [np.zeros(self.n), np.zeros(1), np.zeros(self.n_facets), np.zeros(self.m * self.n_steps)]
            for i, a in enumerate(ins):
                fb.set_arg(i, memoryview(a))
            for i, a in enumerate(outs):
                fb.set_res(i, memoryview(a))
            self._bufs[which] = (fb, ev, ins, outs)
        return self._bufs[which]

    def raw_ctypes(self) -> codegen.RawFunction:
        """A :class:`twostage.codegen.RawFunction` on the compiled library with the data bound.

        Input 0 (``s_Ns``) is ``raw._keep[("in", 0)]``; outputs as in :meth:`solve`.  Raises
        :class:`ConfigError` if there is no compiled library.
        """
        if self.build_info is None:
            raise ConfigError("backend: no compiled library (no C compiler?)")
        raw = codegen.RawFunction(self.build_info.path, self.name)
        for i, a in enumerate([np.zeros(self.n)] + self._data_arrays()):
            raw.bind_arg(i, a)
        for i, a in enumerate([np.zeros(self.n), np.zeros(1), np.zeros(self.n_facets),
                               np.zeros(self.m * self.n_steps)]):
            raw.bind_res(i, a)
        return raw

    def realtime(self) -> RealtimeP9:
        """The (P9) call of a control loop (built on first use; one per problem, for one thread).

        Same results as :meth:`solve` with the default backend (bit for bit for ``"compiled"``),
        without its per-call overhead: see :mod:`twostage.quadrotor.p9_realtime`.

        Returns
        -------
        RealtimeP9
            ``rt.call(s_Ns) -> 0`` when optimal; outputs in ``rt.s_N``, ``rt.cost``, ``rt.lam``, ``rt.u``;
            ``rt.solution()`` copies them into a :class:`P9Solution`.
        """
        if self._realtime is None:
            rt = RealtimeP9(self)                # its self-check takes self._lock
            with self._lock:
                if self._realtime is None:
                    self._realtime = rt
        return self._realtime

    # ------------------------------------------------------------------ helpers
    @property
    def available_backends(self) -> tuple[str, ...]:
        return tuple(b for b in BACKENDS if b != "compiled" or self._ext is not None)

    def nominal_terminal(self, s_Ns) -> np.ndarray:
        """``e = (A^D)^{N-Ns} s_Ns`` (the unconstrained minimiser)."""
        return self.Phi @ v.vector(s_Ns, "s_Ns", self.n)

    def qp(self, s_Ns) -> dict:
        """Standard-form data ``H, q, A, lba, uba, const`` of (P9) at ``s_Ns``."""
        e = self.nominal_terminal(s_Ns)
        q = -self.H @ e
        return {"H": self.H, "q": q, "A": self.A, "lba": np.full(self.n_facets, -np.inf), "uba": self.b,
                "const": 0.5 * float(e @ self.H @ e)}

    def cost(self, s_Ns, s_N) -> float:
        """(P9) objective ``1/2 |e - s_N|^2_{Delta^-1}``."""
        z = self.nominal_terminal(s_Ns) - v.vector(s_N, "s_N", self.n)
        return 0.5 * float(z @ self.H @ z)

    def constraint_residuals(self, s_N) -> np.ndarray:
        """``A s_N - b`` (feasible iff all <= 0), one per facet."""
        return self.A @ v.vector(s_N, "s_N", self.n) - self.b

    def vertex_constraint_residuals(self, s_N) -> np.ndarray:
        """``G_t (s_{N,p} + v_k) - g_t`` for every vertex ``v_k`` and facet, shape (m, n_f) (needs vertices)."""
        if self.position_vertices is None:
            raise ConfigError("propagated: vertices unknown (given as a support function)")
        p = self.C @ v.vector(s_N, "s_N", self.n)
        return (p + self.position_vertices) @ self.G_t.T - self.g_t

    def controls(self, s_Ns, s_N) -> np.ndarray:
        """(6.38) controls ``u_k``, ``k = Ns..N-1``, as (N - Ns, m)."""
        z = self.nominal_terminal(s_Ns) - v.vector(s_N, "s_N", self.n)
        return self.K @ z

    def simulate(self, s_Ns, u, w=None) -> np.ndarray:
        """States ``s_{Ns..N}`` (N-Ns+1, n) of ``s_{k+1} = A^D s_k + B^D u_k (+ w_k)``."""
        s = v.vector(s_Ns, "s_Ns", self.n)
        u = v.matrix(u, "u", (self.n_steps, self.m))
        W = np.zeros((self.n_steps, self.n)) if w is None else v.matrix(w, "w", (self.n_steps, self.n))
        X = np.empty((self.n_steps + 1, self.n))
        X[0] = s
        for k in range(self.n_steps):
            X[k + 1] = self.Ad @ X[k] + self.Bd @ u[k] + W[k]
        return X

    # ------------------------------------------------------------------ solve
    def solve(self, s_Ns, backend: str | None = None) -> P9Solution:
        """Solve (P9) at switching state ``s_Ns`` (n,) with ``backend`` (default :attr:`backend`).

        ``"compiled"`` without a compiled library uses ``"interpreted"`` (``solution.backend`` says
        which).  Returns a :class:`P9Solution`; raises :class:`SolverError` on solver failures other
        than infeasibility.
        """
        s = v.vector(s_Ns, "s_Ns", self.n)
        be = self.backend if backend is None else backend
        if be not in BACKENDS:
            raise ConfigError(f"backend: must be one of {BACKENDS}, got {be!r}")
        if be == "compiled" and self._ext is None:
            be = "interpreted"
        return getattr(self, f"_solve_{be}")(s)

    def _solve_compiled(self, s: np.ndarray) -> P9Solution:
        with self._lock:
            fb, ev, ins, outs = self._buffer("compiled")
            ins[0][:] = s
            ev()
            ret = fb.ret()
            if ret == 0:
                x, c, lam, u = (o.copy() for o in outs)
        if ret == 0:
            return P9Solution("optimal", "compiled", x, float(c[0]), lam, u.reshape(self.n_steps, self.m),
                              {"ret": 0})
        # failure path: the C code only says "failed"; ask the same QP in the VM for the exit flag
        sol = self._solve_interpreted(s)
        info = dict(sol.info, ret=int(ret), classified_by="interpreted")
        if sol.status == "infeasible":
            return P9Solution("infeasible", "compiled", info=info)
        raise SolverError(f"compiled {self.plugin} failed (return code {ret}) but the interpreted solver "
                          f"succeeded; inconsistent results")

    def _solve_interpreted(self, s: np.ndarray) -> P9Solution:
        with self._lock:
            x, c, lam, u = self.function(s, self.H, self.Phi, self._A_dm, self.b, self._Kst)
            st = self.function.stats()
        info = {"return_status": st.get("return_status"), "success": bool(st.get("success")),
                "iter_count": st.get("iter_count")}
        if st.get("success"):
            return P9Solution("optimal", "interpreted", np.array(x).ravel(), float(c),
                              np.array(lam).ravel(), np.array(u).T.reshape(self.n_steps, self.m).copy(), info)
        rs = st.get("return_status")
        infeasible = ((self.plugin == "daqp" and rs == _DAQP_INFEASIBLE)
                      or (isinstance(rs, str) and "infeasible" in rs.lower() and "dual" not in rs.lower()))
        if infeasible:
            return P9Solution("infeasible", "interpreted", info=info)
        if not self.feasible:   # e.g. qrqp: no infeasibility status; the build-time certificate decides
            return P9Solution("infeasible", "interpreted", info=dict(info, classified_by="build-time LP"))
        raise SolverError(f"{self.plugin} failed: {rs!r}")

    def _finish(self, backend: str, s: np.ndarray, x: np.ndarray, lam: np.ndarray, info: dict) -> P9Solution:
        x = np.asarray(x, dtype=float).copy()
        return P9Solution("optimal", backend, x, self.cost(s, x), np.asarray(lam, dtype=float).copy(),
                          self.controls(s, x), info)

    def _solve_osqp(self, s: np.ndarray) -> P9Solution:
        import osqp

        q = -self.H @ (self.Phi @ s)
        if self._osqp is None:
            solver = osqp.OSQP()
            solver.setup(sp.csc_matrix(np.triu(self.H)), q, sp.csc_matrix(self.A),
                         np.full(self.n_facets, -np.inf), self.b, verbose=False, eps_abs=1e-10,
                         eps_rel=1e-10, eps_prim_inf=1e-9, eps_dual_inf=1e-9, polishing=True,
                         polish_refine_iter=10, max_iter=200000)
            self._osqp = solver
        else:
            self._osqp.update(q=q)
        res = self._osqp.solve(raise_error=False)
        St = osqp.SolverStatus
        status = St(res.info.status_val)
        info = {"status": res.info.status, "iter": int(res.info.iter), "status_polish": int(res.info.status_polish)}
        if status == St.OSQP_SOLVED:
            return self._finish("osqp", s, res.x, res.y, info)
        if status in (St.OSQP_PRIMAL_INFEASIBLE, St.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            return P9Solution("infeasible", "osqp", info=info)
        raise SolverError(f"osqp: {res.info.status}")

    def _solve_clarabel(self, s: np.ndarray) -> P9Solution:
        import clarabel

        q = -self.H @ (self.Phi @ s)
        if self._clarabel is None or not self._clarabel.is_data_update_allowed():
            st = clarabel.DefaultSettings()
            st.verbose = False
            st.presolve_enable = False
            st.tol_gap_abs = st.tol_gap_rel = 1e-12
            st.tol_feas = 1e-12
            st.tol_ktratio = 1e-10
            self._clarabel = clarabel.DefaultSolver(sp.csc_matrix(np.triu(self.H)), q, sp.csc_matrix(self.A),
                                                    self.b, [clarabel.NonnegativeConeT(self.n_facets)], st)
        else:
            self._clarabel.update(q=q)
        sol = self._clarabel.solve()
        S = clarabel.SolverStatus
        info = {"status": str(sol.status), "iterations": int(sol.iterations)}
        if sol.status in (S.Solved, S.AlmostSolved):
            return self._finish("clarabel", s, np.array(sol.x), np.array(sol.z), info)
        if sol.status in (S.PrimalInfeasible, S.AlmostPrimalInfeasible):
            return P9Solution("infeasible", "clarabel", info=info)
        raise SolverError(f"clarabel: {sol.status}")

    def _solve_cvxpy(self, s: np.ndarray) -> P9Solution:
        import cvxpy as cp

        if self._cvxpy is None:
            e = cp.Parameter(self.n)
            x = cp.Variable(self.n)
            p = self.C @ x
            if self.position_vertices is not None:   # the thesis form: every vertex, every facet
                cons = [self.G_t @ (p + vk) <= self.g_t for vk in self.position_vertices]
            else:
                cons = [self.G_t @ p <= self.b]
            Lt = np.linalg.cholesky(self.H).T            # |z|^2_H = |L^T z|^2 (DPP in e)
            prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(Lt @ (e - x))), cons)
            self._cvxpy = (prob, e, x, cons)
        prob, e, x, cons = self._cvxpy
        e.value = self.Phi @ s
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12,
                   tol_ktratio=1e-10)
        info = {"status": prob.status}
        if prob.status == cp.OPTIMAL:
            duals = np.array([c.dual_value for c in cons]).reshape(len(cons), -1)
            lam = duals.sum(axis=0) if self.position_vertices is not None else duals.ravel()
            return self._finish("cvxpy", s, x.value, lam, info)
        if prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return P9Solution("infeasible", "cvxpy", info=info)
        raise SolverError(f"cvxpy: {prob.status}")


# ============================================================================ thesis example
def quadrotor_model(ax: float = -0.35, ay: float = -0.34, bx: float = -4.87, by: float = 5.01,
                    Ts: float = 0.02) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The planner model (6.31) with the coefficients (6.39)-(6.42).

    Parameters
    ----------
    ax, ay, bx, by : float
        Drag and input coefficients (default: the thesis's (6.42)).
    Ts : float
        Sample time of the ZOH discretization (s).

    Returns
    -------
    (A, B, Ad, Bd) : tuple of ndarray
        Continuous and discrete matrices; state (6.29) ``(x, y, x', y')``, input ``[phi_des, theta_des]``.
    """
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    A[2, 2], A[3, 3] = ax, ay
    B = np.zeros((4, 2))
    B[2, 0], B[3, 1] = bx, by
    Ad, Bd = discretize_zoh(A, B, Ts)
    return A, B, Ad, Bd


def thesis_example(n_facets: int = 16, *, n_steps: int = 50, set_horizon: int = 25,
                   w_half_widths=(0.002, 0.002, 0.02, 0.02), radius: float = 0.6, Ts: float = 0.02,
                   **kwargs) -> P9Problem:
    """(P9) of Section 6.4.7: ``Ts = 0.02`` s, inner stage 1 s (``N - Ns = 50``), ``R = I``
    (``R^D = Ts I``), target circle of radius 0.6 m at the origin, propagated set ``pW_25``.

    The experimental perturbation set ``W`` (6.34) is not tabulated in the thesis; a box with
    half-widths ``w_half_widths`` stands in, and ``pW_25`` is the exact position polygon of
    ``W^i`` (5.15) with 25 terms (:func:`twostage.sets.propagated_inner_set`).

    Parameters
    ----------
    n_facets : int
        Facets of the target polygon.
    n_steps, set_horizon : int
        Inner steps ``N - Ns`` and the horizon of the propagated set.
    w_half_widths : sequence of float
        Half-widths of the stand-in ``W`` (m, m, m/s, m/s).
    radius, Ts : float
        Target radius (m) and sample time (s).
    **kwargs
        Passed to :class:`P9Problem` (``backend``, ``plugin``, ...).

    Returns
    -------
    P9Problem
    """
    _, _, Ad, Bd = quadrotor_model(Ts=Ts)
    W = Polytope.box(list(w_half_widths))
    V = propagated_inner_set(Ad, W, set_horizon).polygon_vertices((0, 1))
    return P9Problem(Ad, Bd, Ts * np.eye(2), n_steps, V, np.eye(2), radius, n_facets, **kwargs)
