"""A fast solver of the robust MPC sub-problem (P-MPC(Ns)): every candidate horizon of a step in one
batched interior-point run, with :class:`~twostage.denied.pmpc.PMPCSolver`'s checks and fallback.

:class:`FastPMPCSolver` has the interface of :class:`~twostage.denied.pmpc.PMPCSolver` (``solve``,
``solve_multistart``, ``convert_start``, ``violation``, the counters and ``log``; results are
:class:`~twostage.denied.pmpc.SubproblemResult`) and replaces it in
:class:`~twostage.denied.controllers.RobustMPCController` with ``solver="fast"`` (``controller.solver: fast``).

The sub-problem
---------------
The one definition of :func:`twostage.denied.pmpc_model.definition` (the same rows as the IPOPT NLP,
the same back-off :data:`~twostage.denied.problem.BACKOFF`, the same padded vertex lists), in the
variables of :class:`~twostage.denied.pmpc_model.ReducedModel` - any selector ``C``, the area's and the
target's centres and shapes, any polytope ``W``, discrete or sampled models:

* ``r_0^i = r + sum_m M_m w_m`` is substituted, and the blocks ``w_m`` whose map ``M_m`` vanishes
  (entries below :data:`DROP_TOL` of the largest block: the dead-beat blocks ``m >= c`` of the thesis's
  controller, round-off of exact zeros) are dropped, i.e. fixed at ``w_m = 0 in W``; every other block
  is kept, so controllers whose sets grow with the horizon keep the general form;
* the short-horizon reachability equalities ``N^T (r - V^T x_j) = 0`` are eliminated by
  ``r = V^T x_j + Y u`` (``Y`` a basis of the reachable directions,
  :class:`~twostage.denied.problem.OuterTerms`);
* the boundary point is ``r_s = c_1 + d1 L^-T v / |v|`` (``S_1 = L L^T``), so (5.42) holds by
  construction; ``v`` is normalised after every step.

The only nonconvexity is the direction ``v`` (for a fixed ``r_s`` the sub-problem is convex).  Horizons
with fewer variables are padded (inert variables) so that all candidate horizons of a step form one batch
of one generated solver (the horizon data are its parameters).

The method
----------
The generic primal-dual interior point of :mod:`twostage.denied.ipm` (written once, apart from any
problem's formulas) on the functions CasADi generates from the definition (rows, Jacobians, Hessian of
the Lagrangian, compiled once per problem structure and cached by the hash of the generated code; the
numpy reference without a compiler) solves the batch, warm-started from the previous step's solution for
the same switching time (primal, slacks and multipliers, pushed off the boundary).  The first step has no
previous step: every candidate horizon is started cold from the boundary angles of
:meth:`PMPCSolver.solve_multistart` in one batch and the best checked answer per horizon is kept (a horizon
without one goes to :meth:`PMPCSolver.solve_multistart`); it depends only on ``x_0``, so it is computed once per
initial state and reused by every run from that state (:meth:`FastPMPCSolver.prepare`).

Checks and fallback
-------------------
Every returned point goes through the own check of :class:`~twostage.denied.pmpc_model.CheckModel`: the
definition's rows in the IPOPT layout (exact vertex lists, the membership with the dropped blocks at zero,
the reachability rows, ``W``, (5.42)), batched; its value is the definition's cost.  A horizon whose run
does not converge or whose point fails the check is handed to :meth:`PMPCSolver.solve` (IPOPT, with the
confirmation of every claimed infeasibility through the exact oracle), lazily, when the controller asks
for it: this solver never reports an infeasibility itself.  The robust plan (P8) (``ball=False``) is
delegated to :class:`PMPCSolver`.
"""
from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from twostage.denied import ipm, pmpc_model
from twostage.denied.oracle import FeasibilityResult, problem_oracle
from twostage.denied.pmpc import DROP_TOL, PMPCSolver, SubproblemResult, kept_blocks, resize_blocks  # noqa: F401
from twostage.denied.problem import DeniedAreaProblem
from twostage.errors import ConfigError

__all__ = ["FastPMPCSolver", "DROP_TOL"]

#: First steps kept per solver (one per initial state, oldest dropped first).
_FIRST_STEPS_KEPT = 16


# ============================================================================ static data per horizon
@dataclass
class _Horizon:
    """The data of (P-MPC(Ns)) for one horizon ``h`` that do not depend on ``x_j`` (padded layout)."""

    h: int
    nu: int                  # true dimension of u (r = Ax x + Y u); u is padded to n
    blocks: list             # kept w blocks (padded to the solver's q blocks)
    Y: np.ndarray            # (n, n) padded basis
    Ax: np.ndarray           # (n, n): a = Ax x (zero for h >= c)
    Mq: np.ndarray           # (n, q n) kept lifted columns, padded with zeros
    Vo: np.ndarray           # (mo, p) padded outer vertices (as in the IPOPT problem)
    umask: np.ndarray        # (n,) 1 on the padding of u
    wmask: np.ndarray        # (q,) 1 on the padding blocks of w
    NT: np.ndarray           # (n, n) reachability rows N^T padded with zero rows (zero for h >= c)
    Hf: np.ndarray           # (nz, nz) the cost's Hessian in z without the terminal error (ReducedModel.cost_coefficients)
    Lf: np.ndarray           # (n, nz) the terminal error's factor: the cost's Hessian in z is Hf + Lf^T Lf
    Gzx: np.ndarray          # (nz, n): the cost's gradient at z = 0 is Gzx @ x
    Fxx: np.ndarray          # (n, n): the cost at z = 0 is x^T Fxx x / 2 (+ lx^T x + c0)
    g0: np.ndarray           # (nz,), (n,), scalar: the affine part of a reference state (zero without one)
    lx: np.ndarray
    c0: float
    X1: np.ndarray           # the outer cost terms (OuterTerms.Xi1..3), for the value
    X2: np.ndarray
    X3: np.ndarray
    Vex: np.ndarray          # (mex, p) exact outer vertices (padded with a repeated vertex), for the check
    N: np.ndarray | None     # reachability rows N (h < c), for the check
    wpos: np.ndarray         # positions in w (h, n).ravel() of the kept blocks' entries of w_kept


class _Start(Mapping):
    """``{"z": .., "kind": ..}``: a batch result's primal point resized to ``h_new`` blocks of ``w`` (the
    blocks past ``res.h`` zero), made when ``"z"`` is first read: only a fallback to IPOPT reads it."""

    __slots__ = ("_res", "_h", "_n", "_z", "kind")

    def __init__(self, res: SubproblemResult, h_new: int, n: int, kind: str):
        self._res, self._h, self._n, self._z, self.kind = res, int(h_new), n, None, kind

    def __getitem__(self, key: str):
        if key == "kind":
            return self.kind
        if key != "z":
            raise KeyError(key)
        if self._z is None:
            self._z = resize_blocks(self._res.z, self._res.h, self._h, self._n)
        return self._z

    def __iter__(self):
        return iter(("z", "kind"))

    def __len__(self) -> int:
        return 2


# ============================================================================ the solver
class FastPMPCSolver:
    """(P-MPC(Ns)) for every candidate horizon of a step at once, checked like :class:`PMPCSolver`.

    A solver strategy for :class:`~twostage.denied.controllers.RobustMPCController` with the interface of
    :class:`PMPCSolver`, by composition: it holds an IPOPT strategy (:attr:`ipopt`, a :class:`PMPCSolver`:
    the fallback, (P8), the counters and the log) and a second one for the first steps (their own
    counters, added when a cached first step is used); the batch itself is the generic interior point
    (:attr:`ipm_solver`) on the functions generated from :attr:`model`.

    Parameters
    ----------
    problem : DeniedAreaProblem
        The problem.
    ipm_options : dict, optional
        Overrides of :data:`twostage.denied.ipm.IPM_OPTIONS` (and ``v_prox``, the proximal weight of the direction).
    backend : {"auto", "c", "numpy"}
        The interior-point backend (:class:`twostage.denied.ipm.GeneratedIPM`).
    n_starts, early_stop, seed_starts
        As for :class:`~twostage.denied.controllers.RobustMPCController` (they act on this path too: the
        first step's multistart, its scan past a confirmed infeasible horizon, cold batches).
    **kwargs
        Keywords of :class:`PMPCSolver` (the first step and the fallback).

    Attributes
    ----------
    n_fast, n_fallback : int
        Sub-problems answered by the interior-point batch / handed to :meth:`PMPCSolver.solve` (since
        the last :meth:`reset_counters`).
    n_cold_retries : int
        Warm-started rows that did not converge and were run again with cold multipliers (in the batch).
    batch_times, batch_iterations : list
        Seconds and interior-point iterations of every batch (one per step after the first).
    first_batch_times : list
        Seconds of the first steps' batches (one per initial state, in :meth:`prepare`).
    prepare_time : float
        Seconds spent computing first steps (:meth:`prepare`).
    backends_used : set of str
        The backends of the batches since :meth:`reset_counters` (``"c"``, ``"numpy"``).
    """

    def __init__(self, problem: DeniedAreaProblem, *, ipm_options: dict | None = None, backend: str = "auto",
                 n_starts: int = 6, early_stop: bool = True, seed_starts: bool = True, **kwargs):
        #: the IPOPT strategy: the fallback, (P8), and the counters and log of the whole solver
        self.ipopt = PMPCSolver(problem, **kwargs)
        #: the first steps' IPOPT fallbacks (their own counters and log; the CasADi instances are shared)
        self._first = PMPCSolver(problem, **kwargs)
        self._first._nlps, self._first._solvers, self._first._params = \
            self.ipopt._nlps, self.ipopt._solvers, self.ipopt._params
        self.pr = problem
        #: the controller's options, acting on this path as on the IPOPT one (cold starts of the first
        #: step; scan the first step's horizons past a confirmed infeasible one; start every batch cold)
        self.n_starts, self.early_stop, self.seed_starts = int(n_starts), bool(early_stop), bool(seed_starts)
        ipm_opts = dict(ipm_options or {})
        v_prox = float(ipm_opts.pop("v_prox", 1e-3))
        self.ipm = ipm.ipm_options(ipm_opts)
        if backend not in ("auto", "c", "numpy"):
            raise ConfigError(f"backend: must be 'auto', 'c' or 'numpy', got {backend!r}")
        self.backend = backend
        pr = problem
        n, p = pr.n, pr.p
        self.L = np.linalg.cholesky(pr.D_p)
        self.LT = np.ascontiguousarray(self.L.T)
        self.LinvT = np.linalg.inv(self.L).T
        self._blocks = {h: self._kept_blocks(h) for h in pr.horizons}
        self.q = max(len(b) for b in self._blocks.values())
        self.mo = pr.sets.m_outer
        self.mex = max(len(pr.outer_vertices(k)) for k in pr.horizons)
        #: (P-MPC) of :mod:`twostage.denied.pmpc_model` in the batch's variables, its generated solver and check
        self.model = pmpc_model.ReducedModel(pr, q=self.q, mo=self.mo, v_prox=v_prox)
        self.nz, self.m = self.model.nz, self.model.m
        self.iu, self.iv, self.iw, self.ir = self.model.iu, self.model.iv, self.model.iw, self.model.ir
        self.mi, self.mw = self.model.mi, self.model.mw
        self._ipm: ipm.GeneratedIPM | None = None
        self._checker: pmpc_model.CheckModel | None = None
        #: every layout the problem accepts (selector, centres, shapes, W, discrete models) is covered
        self.supported = True
        self._h: dict[int, _Horizon] = {}
        self._stacks: dict[tuple, dict] = {}
        self._packed: dict[tuple, np.ndarray] = {}    # horizon list -> the parameters' x-independent blocks
        self._step: tuple | None = None           # (x bytes, j) of the cached step
        self._cache: dict[int, tuple] = {}        # h -> (result or None, state, kind)
        self._memory: dict[int, tuple] = {}       # Ns -> (h, z, lam, t) of the last step
        self._step0: dict[bytes, dict] = {}       # x0 bytes -> first step (kept across runs)
        self._oracle: dict[bytes, FeasibilityResult] = {}   # this step's oracle verdicts per vertex set
        self.n_fast = self.n_fallback = 0
        self.n_cold_retries = 0
        self.batch_times: list[float] = []
        self.batch_iterations: list[int] = []
        self.first_batch_times: list[float] = []
        self.prepare_time = 0.0
        self.backends_used: set[str] = set()

    # ------------------------------------------------------------------ bookkeeping
    def reset_counters(self) -> None:
        """Reset the counters and the per-run warm-start memory (the first steps are kept)."""
        self.ipopt.reset_counters()
        self._step = None
        self._cache = {}
        self._memory = {}
        self._oracle = {}
        self.n_fast = self.n_fallback = 0
        self.n_cold_retries = 0
        self.batch_times = []
        self.batch_iterations = []
        self.backends_used = set()

    # ------------------------------------------------------------------ the IPOPT strategy's interface
    @property
    def log(self) -> list:
        """One :meth:`SubproblemResult.summary` per call (the IPOPT strategy's list, shared)."""
        return self.ipopt.log

    @property
    def n_false_infeasible(self) -> int:
        return self.ipopt.n_false_infeasible

    @property
    def n_confirmed_infeasible(self) -> int:
        return self.ipopt.n_confirmed_infeasible

    @property
    def n_warm_retries(self) -> int:
        return self.ipopt.n_warm_retries

    @property
    def warm_start(self) -> bool:
        return self.ipopt.warm_start

    @property
    def confirm(self) -> bool:
        return self.ipopt.confirm

    def nlp(self, h: int, **kw):
        """The IPOPT instance of horizon ``h`` (:meth:`PMPCSolver.nlp`)."""
        return self.ipopt.nlp(h, **kw)

    def unpack(self, h: int, z, **kw) -> dict:
        return self.ipopt.unpack(h, z, **kw)

    def pack(self, r, s, r0, rN, w) -> np.ndarray:
        return self.ipopt.pack(r, s, r0, rN, w)

    def objective(self, h: int, x_j, sol: dict) -> float:
        return self.ipopt.objective(h, x_j, sol)

    def violation(self, h: int, x_j, sol: dict, *, ball: bool = True) -> float:
        return self.ipopt.violation(h, x_j, sol, ball=ball)

    def heuristic_start(self, h: int, x_j, *, angle_offset: float = 0.0) -> np.ndarray:
        return self.ipopt.heuristic_start(h, x_j, angle_offset=angle_offset)

    def seed_from_witness(self, h: int, x_j, c, s) -> np.ndarray:
        return self.ipopt.seed_from_witness(h, x_j, c, s)

    def params(self, h: int, x_j) -> np.ndarray:
        return self.ipopt.params(h, x_j)

    @property
    def backend_name(self) -> str:
        """What answers this solver's batches: ``"c"`` or ``"numpy"`` (the backends used since
        :meth:`reset_counters`, else the one that would be used), ``"ipopt"`` for a layout the batch does
        not cover (``supported`` False)."""
        if not self.supported:
            return "ipopt"
        if self.backends_used:
            return "+".join(sorted(self.backends_used))
        return self.ipm_solver.backend_name

    @property
    def ipm_solver(self) -> ipm.GeneratedIPM:
        """The generic interior point on the functions generated from :attr:`model` (built on first use:
        compiled once per problem structure, cached by the hash of the generated source)."""
        if self._ipm is None:
            self._ipm = ipm.GeneratedIPM(self.model.model, backend=self.backend)
        return self._ipm

    @property
    def checker(self) -> pmpc_model.CheckModel:
        """The batched own check (the rows of :func:`twostage.denied.pmpc_model.definition`)."""
        if self._checker is None:
            self._checker = pmpc_model.CheckModel(self.pr, q=self.q, mex=self.mex)
        return self._checker

    def build_all(self, ball: bool = True) -> None:
        """Precompute the horizon data, build the C kernel (once per machine, cached) and, for (P-MPC),
        the first step from the problem's ``x0``."""
        if not self.supported:                   # PMPCSolver alone (see ``supported``)
            return self.ipopt.build_all(ball)
        for h in self.pr.horizons:
            self._horizon(h)
        self.ipm_solver                          # the generated solver and check: compiled now, not in a step
        self.checker.prepare(len(self.pr.horizons))
        if ball:
            self.prepare(self.pr.x0)

    def prepare(self, x0, *, n_starts: int | None = None) -> None:
        """Compute the first step from ``x0`` now; every run from ``x0`` reuses it.

        The first step: every candidate horizon from the cold starts of the multistart in one batch (see
        :meth:`_first_step`), up to the first confirmed infeasible horizon with ``early_stop``.

        Parameters
        ----------
        x0 : array_like
            The initial state.
        n_starts : int, optional
            Cold starts of the multistart (default :attr:`n_starts`).
        """
        if self.supported:                       # else every call goes to PMPCSolver (nothing to cache)
            self._first_step(np.asarray(x0, float), self.n_starts if n_starts is None else int(n_starts))

    def _kept_blocks(self, h: int) -> list[int]:
        return kept_blocks(self.pr.sets.lifted(h), self.pr.n)

    def _horizon(self, h: int) -> _Horizon:
        if h in self._h:
            return self._h[h]
        pr = self.pr
        n, p, q = pr.n, pr.p, self.q
        t = pr.outer_terms(h)
        Yt = t.Y if t.N.size else np.eye(n)
        nu = Yt.shape[1]
        Y = np.zeros((n, n))
        Y[:, :nu] = Yt
        Ax = t.Vt if t.N.size else np.zeros((n, n))
        blocks = self._blocks[h]
        M = pr.sets.lifted(h)
        Mq = np.zeros((n, q * n))
        for i, b in enumerate(blocks):
            Mq[:, i * n:(i + 1) * n] = M[:, b * n:(b + 1) * n]
        umask = np.zeros(n)
        umask[nu:] = 1.0
        wmask = np.zeros(max(q, 1))
        wmask[len(blocks):] = 1.0
        NT = np.zeros((n, n))
        if t.N.size:
            NT[:t.N.shape[1]] = t.N.T
        Vex = np.asarray(pr.outer_vertices(h), float)
        Vex = np.vstack([Vex, np.repeat(Vex[:1], self.mex - len(Vex), axis=0)])
        Mq = Mq if q else np.zeros((n, 1))
        Hf, Lf, Gzx, Fxx, g0, lx, c0 = self.model.cost_coefficients(Ax=Ax, Y=Y, M=Mq, Xi1=t.Xi1, Xi2=t.Xi2, Xi3=t.Xi3, umask=umask,
                                                    wmask=wmask)
        H = _Horizon(h, nu, blocks, Y, Ax, Mq, pr.sets.padded_outer(h), umask, wmask, NT, Hf, Lf, Gzx, Fxx, g0, lx, c0,
                     t.Xi1, t.Xi2, t.Xi3, Vex, t.N if t.N.size else None,
                     np.array([b * n + i for b in blocks for i in range(n)], dtype=np.intp))
        self._h[h] = H
        return H

    # ------------------------------------------------------------------ layouts
    def _reduce(self, H: _Horizon, x, z_full) -> np.ndarray:
        """The reduced point ``[u, v, w_kept, r_N]`` of a full-layout point ``[r, s, r0, rN, w]``."""
        n, p = self.pr.n, self.pr.p
        zf = np.asarray(z_full, float)
        r, s = zf[:n], zf[n:n + p]
        rN = zf[n + p + n:n + p + 2 * n]
        w = zf[n + p + 2 * n:].reshape(-1, n)
        u = H.Y.T @ (r - H.Ax @ x)
        c1 = self.pr.area.center
        v = self.LT @ (s - c1)
        if not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-12:
            v = self.LT @ (self.pr.positions(x) - c1)
        wq = np.zeros(self.q * n)
        for i, b in enumerate(H.blocks):
            if b < len(w):
                wq[i * n:(i + 1) * n] = w[b]
        return np.concatenate([u, v / np.linalg.norm(v), wq, rN])

    def convert_start(self, res: SubproblemResult, h_new: int, *, ball: bool = True, kind: str) -> Mapping:
        """Seed horizon ``h_new`` from ``res``: the primal point resized as :meth:`PMPCSolver.convert_start`
        does (the duals only when ``res`` came from IPOPT; the batch keeps its own).

        Returns
        -------
        Mapping
            ``{"z": .., "kind": kind}`` (and ``lam_x``, ``lam_g`` for an IPOPT result); for a batch result a
            mapping whose ``"z"`` is made when first read (by a fallback only).
        """
        if res.lam_x is not None and res.lam_g is not None:
            return self.ipopt.convert_start(res, h_new, ball=ball, kind=kind)
        return _Start(res, h_new, self.pr.n, kind)

    # ------------------------------------------------------------------ steps
    def _first_step(self, x: np.ndarray, n_starts: int) -> dict:
        """The first step from ``x`` (cached per ``x``): every candidate horizon from ``n_starts`` cold starts
        (the boundary angles of :meth:`PMPCSolver.solve_multistart`; one start with ``seed_starts=False``)
        in one batch, the best checked answer per horizon; a horizon without one goes to
        :meth:`PMPCSolver.solve_multistart` (IPOPT, confirming a claimed infeasibility), and with
        ``early_stop`` the horizons after a confirmed infeasible one are left out, as on the IPOPT path."""
        key = x.tobytes()
        if key in self._step0:
            return self._step0[key]
        t0 = time.perf_counter()
        pr = self.pr
        F = self._first                  # the IPOPT fallback of this step (its own counters and log)
        F.reset_counters()
        hs = [self._horizon(h) for h in pr.horizons]
        offsets = np.linspace(-np.pi, np.pi, n_starts, endpoint=False) if n_starts > 1 and self.seed_starts else [0.0]
        rows = [(i, float(a)) for i in range(len(hs)) for a in offsets]
        Hb = [hs[i] for i, _a in rows]
        z0 = np.array([self._reduce(hs[i], x, self.heuristic_start(hs[i].h, x, angle_offset=a)) for i, a in rows])
        tic = time.perf_counter()
        out = self.ipm_solver.solve(self._batch_params(Hb, x, cache=False), z0, None, None, self.ipm)
        dt = time.perf_counter() - tic
        self.backends_used.add(out.backend)
        self.first_batch_times.append(dt)
        sols, viol, values = self._check(Hb, x, out.z, cache=False)
        Z = self._full_points(Hb, sols, cache=False)
        best: dict[int, int] = {}
        for k, (i, _a) in enumerate(rows):
            if out.converged[k] and viol[k] <= pr.feas_tol and (i not in best or values[k] < values[best[i]]):
                best[i] = k
        results: dict[int, SubproblemResult] = {}
        states: dict[int, tuple | None] = {}
        for i, H in enumerate(hs):
            if i in best:
                k = best[i]
                results[H.h] = self._result(H, 0, Z, k, float(values[k]), float(viol[k]), float(out.error[k]),
                                            int(out.iterations[k]), "cold", dt / len(rows))
                states[H.h] = (out.z[k], out.lam[k], out.t[k])
                continue
            if self.seed_starts:
                r = F.solve_multistart(H.h, x, n_starts=n_starts, Ns=H.h)
            else:
                r = F.solve(H.h, x, start={"z": F.heuristic_start(H.h, x), "kind": "cold"}, Ns=H.h)
            results[H.h], states[H.h] = r, None
            if not r.feasible and self.early_stop:
                break
        entry = {"results": results, "states": {h: st if st is not None else
                                                (self._state_of(h, x, results[h]) if results[h].feasible and
                                                 results[h].z is not None else None) for h, st in states.items()},
                 "counters": (F.n_false_infeasible, F.n_confirmed_infeasible, F.n_warm_retries),
                 "log": list(F.log)}
        F.reset_counters()
        while len(self._step0) >= _FIRST_STEPS_KEPT:      # bounded: runs from many initial states
            del self._step0[next(iter(self._step0))]
        self._step0[key] = entry
        self.prepare_time += time.perf_counter() - t0
        return entry

    def _full_points(self, hs: list[_Horizon], sols: dict, cache: bool = True) -> np.ndarray:
        """The checked points of a batch in the IPOPT layout ``[r, s, r0, rN, w]``, one row per horizon
        (row ``i`` padded past its ``h``): the kept blocks of ``w`` in place, the dropped ones zero."""
        n, B = self.pr.n, len(hs)
        key = ("wpos",) + tuple(H.h for H in hs)
        idx = self._packed.get(key)
        if idx is None:                       # (rows, columns in w, columns in w_kept) of the kept entries
            rows = np.concatenate([np.full(H.wpos.size, i, dtype=np.intp) for i, H in enumerate(hs)])
            cols = np.concatenate([H.wpos for H in hs])
            src = np.concatenate([np.arange(H.wpos.size, dtype=np.intp) for H in hs])
            idx = (rows, cols, src, max(H.h for H in hs))
            if cache:
                self._packed[key] = idx
        rows, cols, src, hmax = idx
        W = np.zeros((B, hmax * n))
        W[rows, cols] = sols["wq"][rows, src]
        return np.hstack([sols["r"], sols["s"], sols["r0"], sols["rN"], W])

    def _result(self, H: _Horizon, j: int, Z: np.ndarray, i: int, value: float, viol: float, err: float, iters: int,
                kind: str, dt: float) -> SubproblemResult:
        """The :class:`SubproblemResult` of row ``i`` of a checked batch (``Z`` of :meth:`_full_points`)."""
        n, p = self.pr.n, self.pr.p
        z = Z[i, :3 * n + p + H.h * n]
        r, s, r0, rN = z[:n], z[n:n + p], z[n + p:2 * n + p], z[2 * n + p:3 * n + p]
        return SubproblemResult(H.h, j + H.h, True, value + self._constant(H.h), r, s, rN,
                                z[3 * n + p:].reshape(H.h, n), r0, viol, "fast", kind,
                                "converged" if err <= 1.0 else "acceptable", iters, iters, 1, dt, None,
                                "batched interior point", z, None, None)

    def _solve_step(self, x: np.ndarray, j: int) -> None:
        """Solve every candidate horizon of step ``j >= 1`` from ``x``, warm from the previous step."""
        pr = self.pr
        hs = [self._horizon(h) for h in pr.horizons if j + h <= pr.Ns_max]
        B = len(hs)
        z0 = np.empty((B, self.nz))
        lam0 = np.full((B, self.m), np.nan)
        t0 = np.full((B, self.m), np.nan)
        kinds = []
        mem = self._memory
        for i, H in enumerate(hs):
            Ns = j + H.h
            src, kind = mem.get(Ns), "warm-shift"
            if src is None and mem:
                src, kind = mem[min(mem, key=lambda q: abs(q - Ns))], "warm-Ns"
            if src is None or not self.seed_starts:   # seed_starts False: every start heuristic (as IPOPT's)
                z0[i] = self._reduce(H, x, self.heuristic_start(H.h, x))
                kinds.append("cold")
                continue
            h_old, z_old, lam_old, t_old = src
            Ho = self._horizon(h_old)
            z0[i] = self._shift(Ho, H, z_old, x)
            if not self.warm_start:                    # the primal seed only (cold multipliers), as IPOPT's
                kinds.append("cold")
                continue
            if lam_old is not None:                    # the constraint layout is the same for every horizon
                lam0[i], t0[i] = lam_old, t_old
                nb = len(H.blocks)
                if nb < len(Ho.blocks):                # rows of blocks that became padding: not active
                    lam0[i, 2 * self.mo + self.mi + nb * self.mw:] = 0.0
            kinds.append(kind)
        tic = time.perf_counter()
        par = self._batch_params(hs, x)
        out = self.ipm_solver.solve(par, z0, lam0, t0, self.ipm)
        z, lam, t, conv, iters, err = out.z, out.lam, out.t, out.converged, out.iterations, out.error
        # a warm start whose multipliers belong to another active set can stall the method (near the
        # switch the separating direction moves: the old multipliers at mu ~ 1e-6 leave only tiny steps);
        # those rows are run again from the same primal point with cold multipliers before any fallback
        redo = np.flatnonzero(~conv & np.all(np.isfinite(lam0), axis=1))
        if redo.size:
            again = self.ipm_solver.solve(par[redo], z0[redo], None, None, self.ipm)
            ok = again.converged
            for k, i in enumerate(redo):
                if ok[k]:
                    z[i], lam[i], t[i], err[i] = again.z[k], again.lam[k], again.t[k], again.error[k]
                    conv[i] = True
                    kinds[i] = "cold-retry"
                iters[i] += again.iterations[k]
            self.n_cold_retries += int(redo.size)
        dt = time.perf_counter() - tic
        self.backends_used.add(out.backend)
        self.batch_times.append(dt)
        self.batch_iterations.append(int(iters.max(initial=0)))
        sols, viol, values = self._check(hs, x, z)
        Z = self._full_points(hs, sols)
        self._cache = {}
        for i, H in enumerate(hs):
            res = None
            if conv[i] and viol[i] <= pr.feas_tol:
                res = self._result(H, j, Z, i, float(values[i]), float(viol[i]), float(err[i]), int(iters[i]),
                                   kinds[i], dt / B)
            self._cache[H.h] = (res, (z[i], lam[i], t[i]), kinds[i])

    def _check(self, hs: list[_Horizon], x: np.ndarray, z: np.ndarray, cache: bool = True):
        """The solutions of the reduced points ``z`` (B, nz), their own check and their values, batched.

        The check evaluates the rows of :func:`twostage.denied.pmpc_model.definition` at the points in the
        IPOPT layout (:class:`~twostage.denied.pmpc_model.CheckModel`: the exact vertex lists, the
        membership with the kept maps - the dropped blocks are at zero -, the reachability rows, ``W``,
        (5.42)) and takes the largest violation in distance units; the value is the definition's cost.
        """
        pr = self.pr
        st = self._stacked(hs, cache)
        Y, a, Mq = st["Y"], st["Ax"] @ x, st["Mq"]
        u, v, wq, rN = z[:, self.iu], z[:, self.iv], z[:, self.iw], z[:, self.ir].copy()
        r = a + (Y @ u[:, :, None])[:, :, 0]
        us = v / np.sqrt((v * v).sum(axis=1))[:, None]
        s = pr.area.center + pr.d1 * (us @ self.LinvT.T)
        r0 = r + (Mq[:, :, :wq.shape[1]] @ wq[:, :, None])[:, :, 0] if wq.shape[1] else r.copy()
        B = z.shape[0]
        chk = self.checker
        key = ("check",) + tuple(H.h for H in hs)
        params = self._packed.get(key)           # the blocks other than x packed once per horizon list
        if params is None:
            params = chk.par.pack(B, {"x": np.zeros((B, pr.n)), "M": Mq, "Xi1": st["X1"], "Xi2": st["X2"],
                                      "Xi3": st["X3"], "Vo": st["Vex"], "NT": st["NT"], "Vt": st["Ax"]})
            if cache:
                self._packed[key] = params
        params = params.copy()
        params[:, chk.par.slices["x"]] = x
        pts, size = np.hstack([r, s, r0, rN, wq]), len(self.pr.horizons)   # the check is compiled for `size` rows
        parts = [chk.evaluate(pts[a:a + size], params[a:a + size], size=size) for a in range(0, B, size)]
        viol, values = np.concatenate([v for v, _ in parts]), np.concatenate([f for _, f in parts])
        return dict(r=r, s=s, r0=r0, rN=rN, wq=wq), viol, values

    def _constant(self, h: int) -> float:
        """The part of the value that the definition's cost leaves out: ``h c_s`` with a reference state
        (:meth:`DeniedAreaProblem.outer_cost_value`), else 0."""
        steady = getattr(self.pr, "steady", None)
        return 0.0 if steady is None else h * float(steady.cost_rate)

    def _state_of(self, h: int, x: np.ndarray, res: SubproblemResult) -> tuple:
        """``(z, lam, t)`` of an IPOPT result in the batch's layout: the reduced point and, when IPOPT's
        multipliers are there, the multipliers of the same constraints rescaled to the batch's rows
        (:class:`~twostage.denied.pmpc_model.ReducedModel`'s scales; ``t`` is recomputed from the point;
        ``lam = None`` without multipliers)."""
        H = self._horizon(h)
        z = self._reduce(H, x, res.z)
        if res.lam_g is None or res.lam_x is None:
            return z, None, None
        pr = self.pr
        n, mo, mi, mw = pr.n, self.mo, self.mi, self.mw
        lg, lx = -np.asarray(res.lam_g, float), np.asarray(res.lam_x, float)
        rho = float(np.linalg.norm(pr.positions(x) - pr.area.center))
        Gw = pr.W.H[0]
        lam = np.zeros(self.m)
        lam[:mo] = pr.d1 * lg[:mo]                                   # (5.41): g = d1 G1
        lam[mo:2 * mo] = 2 * rho * lg[mo + 1:2 * mo + 1]             # (5.44): g = 2 rho G2
        lam[2 * mo:2 * mo + mi] = 2 * pr.d2 * lg[2 * mo + 1:2 * mo + 1 + mi]   # (5.24): g = 2 d2 G3
        box = pr.W.box_bounds
        nf = 2 * mo + 1 + mi + n
        w0 = len(res.z) - res.h * n
        for k, b in enumerate(H.blocks):
            rows = slice(2 * mo + mi + k * mw, 2 * mo + mi + (k + 1) * mw)
            if box is not None:                                      # W rows are +-e_i: the bound multipliers
                lxb = lx[w0 + b * n:w0 + (b + 1) * n]
                i = np.argmax(np.abs(Gw), axis=1)
                sign = np.sign(Gw[np.arange(mw), i])
                lam[rows] = np.maximum(sign * lxb[i], 0.0)
            else:
                lam[rows] = np.maximum(-lg[nf + b * mw:nf + (b + 1) * mw], 0.0)
        return z, np.maximum(lam, 0.0), np.zeros(self.m)

    def _stacked(self, hs: list[_Horizon], cache: bool = True) -> dict:
        """The static per-horizon arrays of ``hs`` stacked along a batch axis (cached per horizon list unless
        ``cache`` is False: the first step's rows, used once per initial state)."""
        key = tuple(H.h for H in hs)
        hor = tuple(self.pr.horizons)
        st = self._stacks.get(key)
        if st is None and key != hor and key == hor[:len(key)]:   # the candidates of a step: a prefix (views)
            full = self._stacked([self._horizon(h) for h in hor])
            st = {k: a[:len(key)] for k, a in full.items()}
            if cache:
                self._stacks[key] = st
        if st is None:
            names = ("Ax", "Vo", "Y", "Mq", "umask", "wmask", "NT", "Hf", "Lf", "Gzx", "Fxx", "g0", "lx", "c0", "X1", "X2", "X3", "Vex")
            st = {k: np.ascontiguousarray(np.stack([getattr(H, k) for H in hs])) for k in names}
            if cache:
                self._stacks[key] = st
        return st

    def _batch_params(self, hs: list[_Horizon], x: np.ndarray, cache: bool = True) -> np.ndarray:
        """The parameters of :attr:`model` for the horizons ``hs`` at the state ``x`` (B, np).

        The blocks that do not depend on ``x`` (``Y``, ``Vo``, ``Hf``, ``Lf``: most of the vector) are packed
        once per horizon list; a call fills the state's blocks (``x``, ``a``, ``gf``, ``f0``) of a fresh copy."""
        st = self._stacked(hs, cache)
        B = len(hs)
        key = tuple(H.h for H in hs)
        static = self._packed.get(key)
        if static is None:
            zero = np.zeros(self.pr.n)
            static = self.model.par.pack(B, {"x": np.zeros((B, self.pr.n)), "a": st["Ax"] @ zero, "Y": st["Y"],
                                             "Vo": st["Vo"], "Hf": st["Hf"], "Lf": st["Lf"], "gf": st["g0"],
                                             "f0": np.zeros((B, 1))})
            if cache:
                self._packed[key] = static
        par = static.copy() if cache else static
        sl = self.model.par.slices
        par[:, sl["x"]] = x
        par[:, sl["a"]] = st["Ax"] @ x
        par[:, sl["gf"]] = st["Gzx"] @ x + st["g0"]
        par[:, sl["f0"]] = (0.5 * ((st["Fxx"] @ x) @ x) + st["lx"] @ x + st["c0"])[:, None]
        return par

    def _shift(self, Ho: _Horizon, Hn: _Horizon, z: np.ndarray, x) -> np.ndarray:
        """A reduced point of ``Ho`` (previous step) as a start for ``Hn`` at ``x``."""
        out = z.copy()
        if Ho is not Hn and (Ho.nu != Hn.nu or Ho.blocks != Hn.blocks):
            n = self.pr.n
            r = Ho.Y @ z[self.iu]                 # the reachable-set offset changes with x anyway
            out[self.iu] = Hn.Y.T @ r
            wo = {b: z[self.iw][i * n:(i + 1) * n] for i, b in enumerate(Ho.blocks)}
            wq = np.zeros(self.q * n)
            for i, b in enumerate(Hn.blocks):
                if b in wo:
                    wq[i * n:(i + 1) * n] = wo[b]
            out[self.iw] = wq
        return out

    # ------------------------------------------------------------------ the public interface
    def solve(self, h: int, x_j, *, start: dict | None = None, ball: bool = True, Ns: int | None = None,
              witness_hint: FeasibilityResult | None = None) -> SubproblemResult:
        """(P-MPC(Ns)) with ``h = Ns - j`` from ``x_j``, as :meth:`PMPCSolver.solve`.

        The first call at a new step ``j = Ns - h`` solves every candidate horizon of that step in one
        batch (``j = 0``: the cached first step, see :meth:`prepare`); the step's other calls return
        the batch's results.  A horizon whose batch point is not accepted by the own check goes to
        :meth:`PMPCSolver.solve` with ``start``.

        Parameters
        ----------
        h, x_j, start, ball, Ns, witness_hint
            As for :meth:`PMPCSolver.solve` (``start`` and ``witness_hint`` are used by the fallback).

        Returns
        -------
        SubproblemResult
            ``outcome`` ``"fast"`` for a batch answer (``first_iterations`` = interior-point iterations,
            ``time`` = the batch time divided by its size), else the fallback's result.
        """
        x = np.asarray(x_j, float)
        h = int(h)
        if not ball or h not in self.pr.horizons or not self.supported:
            return self.ipopt.solve(h, x, start=start, ball=ball, Ns=Ns, witness_hint=witness_hint)
        Ns = h if Ns is None else int(Ns)
        j = Ns - h
        key = (x.tobytes(), j)
        if self._step != key:
            if j == 0:
                self._use_first_step(x)
            else:
                self._solve_step(x, j)
            self._memory = {}
            self._oracle = {}
            self._step = key
        res, state, kind = self._cache.get(h, (None, None, "cold"))
        if res is not None:
            if res.Ns != Ns:
                res = SubproblemResult(**{**res.__dict__, "Ns": Ns})
            if res.outcome == "fast":
                self.n_fast += 1
            else:                                  # a first step's horizon that the batch did not answer
                self.n_fallback += 1
            self.log.append(res.summary())
            if res.feasible and res.z is not None:
                self._memory[Ns] = (h,) + (state if state is not None else self._state_of(h, x, res))
            return res
        self.n_fallback += 1
        if witness_hint is None and state is not None:
            witness_hint = self._sibling_witness(h, x)
        if witness_hint is None and self.pr.p == 2 and state is not None and self.confirm:
            # no sibling: the exact 2-D oracle (once per vertex set and step): a confirmed infeasibility
            # needs no IPOPT run; a feasible verdict goes to IPOPT with its witness
            tic = time.perf_counter()
            key = self._horizon(h).Vex.tobytes()
            cert = self._oracle.get(key)
            if cert is None:
                cert = problem_oracle(self.pr, h, x)
                self._oracle[key] = cert
            if not cert.feasible:
                self.ipopt.n_confirmed_infeasible += 1
                res = SubproblemResult(h, Ns, False, math.inf, None, None, None, None, None, math.inf, "infeasible",
                                       kind, "not converged", 0, 0, 0, time.perf_counter() - tic, cert.margin,
                                       f"interior point not converged; {cert.method} margin {cert.margin:.3g}")
                self.log.append(res.summary())
                return res
            witness_hint = cert
        res = self.ipopt.solve(h, x, start=start, ball=ball, Ns=Ns, witness_hint=witness_hint)
        if res.feasible and res.z is not None:
            self._memory[Ns] = (h,) + self._state_of(h, x, res)
        return res

    def _sibling_witness(self, h: int, x: np.ndarray) -> FeasibilityResult | None:
        """A witness of (5.41)-(5.44) for horizon ``h`` at this step from another horizon of the batch.

        (5.41)-(5.44) see a horizon only through the position vertices of its ``W^o`` and ``|x_j|_p``; a
        horizon of the same step with the same vertices (every ``h >= c`` for the thesis's controller)
        and no reachability rows whose point passed the own check proves ``h`` feasible, and its
        ``(r_Ns,p, r_s)`` is a witness (PMPCSolver.solve re-solves from it if IPOPT fails).
        """
        H = self._horizon(h)
        if H.N is not None:
            return None
        for hh, (res, _state, _kind) in self._cache.items():
            Hh = self._horizon(hh)
            if hh == h or res is None or not res.feasible or res.outcome != "fast" or Hh.N is not None:
                continue
            if Hh.Vex.shape != H.Vex.shape or not np.allclose(Hh.Vex, H.Vex, rtol=0.0, atol=1e-12):
                continue
            res_p = self.pr.psss_residuals(h, x, res.r_Ns, res.r_s)
            margin = float(min(np.min(res_p["sep"]), np.min(res_p["ball"])))
            return FeasibilityResult(True, margin, self.pr.positions(res.r_Ns).copy(), res.r_s.copy(),
                                     f"horizon {hh} of the same step")
        return None

    def _use_first_step(self, x: np.ndarray) -> None:
        entry = self._first_step(x, self.n_starts)
        dfi, dci, dwr = entry["counters"]
        self.ipopt.n_false_infeasible += dfi
        self.ipopt.n_confirmed_infeasible += dci
        self.ipopt.n_warm_retries += dwr
        self._cache = {h: (r, entry["states"][h], r.first_kind) for h, r in entry["results"].items()}

    def solve_multistart(self, h: int, x_j, *, ball: bool = True, n_starts: int = 6, Ns: int | None = None,
                         extra_starts: Sequence[np.ndarray] = ()) -> SubproblemResult:
        """Best of several cold starts, as :meth:`PMPCSolver.solve_multistart`.

        At a first step (``Ns = h``) of (P-MPC) this is the cached first step (:meth:`prepare`, computed
        now if needed); ``extra_starts``, (P8) and other steps go to :meth:`PMPCSolver.solve_multistart`.

        Returns
        -------
        SubproblemResult
        """
        x = np.asarray(x_j, float)
        Ns = h if Ns is None else int(Ns)
        if not ball or len(extra_starts) or Ns != h or h not in self.pr.horizons or not self.supported:
            return self.ipopt.solve_multistart(h, x, ball=ball, n_starts=n_starts, Ns=Ns, extra_starts=extra_starts)
        self._first_step(x, n_starts)
        self._step = None
        return self.solve(h, x, Ns=Ns)
