"""A generic batched primal-dual interior-point method for NLPs described symbolically in CasADi.

The problem (one per row of a batch, all with the same structure, each with its own parameters ``p``)::

    min_z  f(z, p)   s.t.  g(z, p) >= 0          (z in R^nz, g in R^m, p in R^np)

is given as CasADi ``SX`` expressions (:class:`NLPModel`); everything the method needs is generated
from them by CasADi (automatic differentiation and code generation, the acados pattern): the cost, its
gradient, the rows and their Jacobian (``eval``), the Hessian of the Lagrangian ``f - lam^T g``
(``hess``) and an optional retraction ``z -> proj(z, p)`` applied after every step (e.g. a direction
variable normalised to unit length).  No derivative is written by hand, and the method below knows
nothing about any particular problem.

The method: slacks ``t`` and multipliers ``lam``; Newton on the perturbed KKT conditions condensed to
``(W + diag(prox) + J^T diag(lam/t) J + F^T F) dz = rhs`` (``W`` the Hessian of the Lagrangian, ``prox``
per-variable proximal weights of the model, ``F`` an optional least-squares factor of the cost); the
condensed matrix is Jacobi-scaled and factorised by Cholesky in two blocks found once from the
structure CasADi reports (the Hessian's, the Jacobian's and the cost's): the variables whose rows are
diagonal are eliminated first (with ``F^T F`` a rank-``k`` update of that diagonal block, Woodbury) and
the Schur complement on the rest is factorised densely; the matrix is shifted when the factorisation
fails; Mehrotra predictor-corrector with the complementarity
target falling at most superlinearly (``mu^1.5``) and not below ``tol / 10``, the corrector's
second-order term dropped when it makes the direction an ascent direction of the merit (on a
nonconvex problem far from the central path: the plain centred direction is a descent direction
whenever the condensed matrix is positive definite); fraction to the boundary
``tau``; backtracking on the exact-penalty barrier merit ``f - mu sum log t + nu |g - t|_1``, a step
also being taken when it reduces the KKT error by 10 % (the Maratos effect); after a jammed line search
(the step halved ``jam_halvings`` times or more: a nearly singular condensed matrix whose Newton step
the curved rows cut to a sliver) the factorisations start from a shift ``jam_shift`` of the scaled
matrix (Levenberg-Marquardt), ten times larger after every further jam and ten times smaller after
every full step.  Converged: the dual
residual relative to ``1 + |grad f|`` below ``dual_tol``, the primal residual and the mean
complementarity below ``tol``; after ``max_iter`` a point within ``acceptable`` times these is taken,
and a problem not even acceptable then goes on up to ``rescue_iter`` iterations (a hard start far from
its solution: tens of jammed iterations before the fast local phase) before it is given up.

Backends: ``"c"`` - the generated functions and the method (:data:`DRIVER_SOURCE`, written once, in C)
compiled together with the system compiler once per problem structure
(:func:`twostage.codegen.build_shared_library`: cached by a hash of the generated source), called
through ``ctypes`` with every array shape-checked; ``"numpy"`` - the same method in Python on the
interpreted CasADi functions (the reference, and the fallback without a compiler).
"""
from __future__ import annotations

import ctypes
import hashlib
import math
import threading
import warnings
from dataclasses import dataclass

import numpy as np

from twostage import codegen
from twostage.denied.ipm_driver import DRIVER_SOURCE
from twostage.errors import ConfigError

__all__ = ["NLPModel", "GeneratedIPM", "IPMResult", "IPM_OPTIONS", "ipm_options", "DRIVER_SOURCE",
           "DRIVER_FLAGS", "IPMBuildWarning"]

#: Options of the method (and their defaults).
IPM_OPTIONS = {
    "max_iter": 30,          # iterations before a problem is given up (when acceptable) ...
    "rescue_iter": 200,      # ... or, when not even acceptable then, after this many (max_iter at least)
    "tol": 1e-9,             # primal residual and mean complementarity
    "dual_tol": 1e-8,        # dual residual relative to 1 + |grad f|
    "acceptable": 100.0,     # after max_iter a point within this factor of every tolerance is taken
    "tau": 0.995,            # fraction to the boundary
    "warm_push": 1e-6,       # slack and multiplier push of a warm start
    "primal_push": 1e-6,     # slack push of a start with a primal point only ...
    "primal_lam": 1.0,       # ... and its multipliers
    "backtracks": 8,         # halvings of the step on the merit function
    "jam_shift": 1e-2,       # a regularisation (scaled units) after a jammed line search; 0: none ...
    "jam_halvings": 4,       # ... jammed: the step was halved at least this often
}
_ORDER = ("tol", "dual_tol", "acceptable", "tau", "warm_push", "primal_push", "primal_lam", "backtracks",
          "max_iter", "jam_shift", "jam_halvings", "rescue_iter")
#: Flags of the C build.
DRIVER_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared")


class IPMBuildWarning(codegen.CodegenWarning):
    """The generated solver did not build or refused a batch: the numpy backend answers."""


def ipm_options(overrides: dict | None) -> dict:
    """:data:`IPM_OPTIONS` with ``overrides`` (a ConfigError naming ``ipm_options`` for an unknown key).

    Parameters
    ----------
    overrides : dict or None

    Returns
    -------
    dict
    """
    unknown = set(overrides or {}) - set(IPM_OPTIONS)
    if unknown:
        raise ConfigError(f"ipm_options: unknown option(s) {', '.join(sorted(unknown))}")
    return dict(IPM_OPTIONS, **(overrides or {}))


@dataclass
class IPMResult:
    """``z, lam, t`` (B, ..) after the run, the normalised KKT ``error`` (<= 1: converged), the
    ``iterations`` per problem, ``converged`` (``error <= acceptable`` and finite) and the backend."""

    z: np.ndarray
    lam: np.ndarray
    t: np.ndarray
    error: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    backend: str


class NLPModel:
    """``min f(z, p) s.t. g(z, p) >= 0`` as CasADi SX expressions.

    Parameters
    ----------
    z, p : casadi.SX
        Column vectors of the variables and parameters.
    f : casadi.SX
        The cost (scalar).
    g : casadi.SX
        The rows (``g >= 0``), at least one.
    proj : casadi.SX, optional
        A retraction (an expression in ``z, p`` of the size of ``z``), applied after every step.
    prox : array_like, optional
        Proximal weights added to the Hessian's diagonal (per variable; default 0).
    quad : int, optional
        The offset in ``p`` of a symmetric (nz, nz) matrix ``H``: the cost is ``f + z^T H z / 2``, the
        quadratic part evaluated by the method itself (``H`` added to the Hessian, ``H z`` to the
        gradient) instead of being expanded into the generated code.
    quad_sparsity : (nz, nz) bool array or casadi.Sparsity, optional
        The structural nonzeros of ``H`` (default: dense).  ``H`` must vanish outside them.
    lsq : (int, int), optional
        ``(offset, k)``: a (k, nz) matrix ``F`` in ``p`` at ``offset`` (column-major, as CasADi stores it):
        the cost gets ``|F z|^2 / 2``, evaluated by the method, whose Newton systems treat ``F^T F`` as a
        rank-``k`` update (Woodbury) - a least-squares term that couples many variables (e.g. a terminal
        error through every perturbation block) keeps the variables with diagonal rows out of the dense
        factorisation.
    hess_extra : callable, optional
        ``hess_extra(z, p, lam) -> SX (nz, nz)`` added to the Hessian of the Lagrangian (e.g. curvature
        along a direction the problem does not see).
    name : str
        A C identifier (the stem of the generated functions).
    """

    def __init__(self, z, p, f, g, *, proj=None, prox=None, hess_extra=None, quad: int | None = None,
                 quad_sparsity=None, lsq: tuple[int, int] | None = None, name: str = "ipm_nlp"):
        import casadi as ca
        if not name.isidentifier():
            raise ValueError(f"name: must be a C identifier, got {name!r}")
        self.nz, self.np_, self.m = int(z.numel()), int(p.numel()), int(g.numel())
        if self.m < 1:
            raise ValueError("g: at least one row is needed")
        self.name = name
        lam = ca.SX.sym("lam", self.m)
        J = ca.jacobian(g, z)
        Wl = ca.hessian(f - ca.dot(lam, g), z)[0]
        if hess_extra is not None:
            Wl = Wl + hess_extra(z, p, lam)
        pz = z if proj is None else proj
        # Sparse outputs (only the structural nonzeros are computed and written: dense outputs made most
        # of a large problem's generated code explicit zeros): J as J^T (nz x m, compressed columns), i.e.
        # J row by row; the Hessian's lower triangle (compressed columns).
        JT = J.T
        Wlow = ca.tril(Wl)
        self.f_eval = ca.Function(f"{name}_eval", [z, p], [f, ca.densify(ca.gradient(f, z)), ca.densify(g), JT])
        self.f_hess = ca.Function(f"{name}_hess", [z, p, lam], [Wlow])
        self.f_proj = ca.Function(f"{name}_proj", [z, p], [ca.densify(pz)])
        spj = self.f_eval.sparsity_out(3)                     # column j of J^T = row j of J
        self.jac_rowptr = np.asarray(spj.colind(), dtype=np.intc)
        self.jac_cols = np.asarray(spj.row(), dtype=np.intc)
        sph = self.f_hess.sparsity_out(0)
        hc = np.repeat(np.arange(self.nz), np.diff(np.asarray(sph.colind())))
        #: the Hessian's lower-triangle nonzeros: rows and columns (the generated output's order)
        self.hess_rows = np.asarray(sph.row(), dtype=np.intc)
        self.hess_cols = hc.astype(np.intc)
        self.prox = np.zeros(self.nz) if prox is None else np.asarray(prox, float).reshape(self.nz)
        self.quad = -1 if quad is None else int(quad)
        if self.quad >= 0 and self.quad + self.nz * self.nz > self.np_:
            raise ValueError("quad: H (nz x nz) does not fit in p at that offset")
        self.lsq_offset, self.lsq_k = (-1, 0) if lsq is None else (int(lsq[0]), int(lsq[1]))
        if self.lsq_k < 0 or (self.lsq_k and (self.lsq_offset < 0 or self.lsq_offset + self.lsq_k * self.nz > self.np_)):
            raise ValueError("lsq: F (k x nz) does not fit in p at that offset")
        # the structure of the condensed matrix without F^T F: the Hessian's, J^T J's, H's and the diagonal
        pat = np.eye(self.nz, dtype=bool)
        pat[self.hess_rows, self.hess_cols] = True
        for j in range(self.m):
            cols = self.jac_cols[self.jac_rowptr[j]:self.jac_rowptr[j + 1]]
            pat[np.ix_(cols, cols)] = True
        qs = np.zeros((self.nz, self.nz), dtype=bool)
        if self.quad >= 0:
            qs = (np.ones_like(qs) if quad_sparsity is None else np.array(quad_sparsity, dtype=bool)
                  if not hasattr(quad_sparsity, "row") else _sparsity_mask(quad_sparsity)).reshape(self.nz, self.nz)
            pat |= qs
        #: the rows in groups of consecutive rows with the same columns (the condensed matrix's J^T Sig J)
        cols_of = [tuple(self.jac_cols[self.jac_rowptr[j]:self.jac_rowptr[j + 1]]) for j in range(self.m)]
        self.row_groups = np.asarray([0] + [j for j in range(1, self.m) if cols_of[j] != cols_of[j - 1]] + [self.m],
                                     dtype=np.intc)
        #: the structural nonzeros of the cost's H (its lower triangle, row by row)
        self.quad_rows, self.quad_cols = (a.astype(np.intc) for a in np.nonzero(np.tril(qs | qs.T)))
        pat = pat | pat.T
        # a structurally nonzero diagonal entry (a row, the Hessian, H or prox touches the variable)
        own = np.zeros(self.nz, dtype=bool)
        own[self.hess_rows[self.hess_rows == self.hess_cols]] = True
        own[self.jac_cols] = True
        own |= np.diag(qs) | (self.prox != 0)
        #: the variables whose rows of the condensed matrix are diagonal and structurally nonzero (eliminated
        #: first; a variable seen by the least-squares term alone stays with the rest) and the rest
        diag = (pat.sum(axis=1) == 1) & own
        self.diag_vars = np.flatnonzero(diag).astype(np.intc)
        self.rest_vars = np.flatnonzero(~diag).astype(np.intc)

    def hessian(self, z, p, lam) -> np.ndarray:
        """The generated Hessian of the Lagrangian (with ``hess_extra``, without ``prox`` and ``quad``) as a
        dense symmetric (nz, nz) array (the generated function returns its lower triangle)."""
        lo = np.array(self.f_hess(z, p, lam), float)
        return lo + lo.T - np.diag(np.diag(lo))

    def source(self) -> str:
        """The generated C source: the three functions and the driver."""
        import casadi as ca
        cg = ca.CodeGenerator(f"{self.name}.c", {"with_header": False})
        for f in (self.f_eval, self.f_hess, self.f_proj):
            cg.add(f)
        macros = "".join(f"#define IPM_{k.upper()} {self.name}_{k}\n#define IPM_{k.upper()}_WORK {self.name}_{k}_work\n"
                         for k in ("eval", "hess", "proj"))
        hnz = len(self.hess_rows)
        pattern = (f"#define IPM_HESS_NNZ {hnz}\n"
                   f"static const int ipm_hess_row[{max(hnz, 1)}] = {{{', '.join(map(str, self.hess_rows)) or '0'}}};\n"
                   f"static const int ipm_hess_col[{max(hnz, 1)}] = {{{', '.join(map(str, self.hess_cols)) or '0'}}};\n")
        qr, qc = self.quad_rows, self.quad_cols
        pattern += (f"#define IPM_QUAD_NNZ {len(qr)}\n"
                    f"static const int ipm_quad_row[{max(len(qr), 1)}] = {{{', '.join(map(str, qr)) or '0'}}};\n"
                    f"static const int ipm_quad_col[{max(len(qc), 1)}] = {{{', '.join(map(str, qc)) or '0'}}};\n")
        gp = self.row_groups
        pattern += (f"#define IPM_NGRP {len(gp) - 1}\n"
                    f"static const int ipm_grp_ptr[{len(gp)}] = {{{', '.join(map(str, gp))}}};\n")
        pattern += f"#define IPM_NR {len(self.rest_vars)}\n#define IPM_ND {len(self.diag_vars)}\n" + "".join(
            f"static const int {name}[{max(len(a), 1)}] = {{{', '.join(map(str, a)) or '0'}}};\n"
            for name, a in (("ipm_ridx", self.rest_vars), ("ipm_didx", self.diag_vars)))
        return cg.dump() + "\n" + macros + pattern + DRIVER_SOURCE


#: The method, once, in C (:mod:`twostage.denied.ipm_driver`).

_LOCK = threading.Lock()
_LIBS: dict[str, tuple] = {}


class GeneratedIPM:
    """The interior-point method on the functions generated from one :class:`NLPModel`.

    Parameters
    ----------
    model : NLPModel
    backend : {"auto", "c", "numpy"}
        ``"auto"``/``"c"``: the compiled solver when it builds (else numpy, after an
        :class:`IPMBuildWarning` for a compile error); ``"numpy"``: always the Python reference.

    Attributes
    ----------
    status : str
        ``"c"``, ``"numpy"`` (requested), ``"no C compiler"`` or ``"compile error: <first line>"``.
    """

    def __init__(self, model: NLPModel, *, backend: str = "auto"):
        if backend not in ("auto", "c", "numpy"):
            raise ConfigError(f"backend: must be 'auto', 'c' or 'numpy', got {backend!r}")
        self.model = model
        self.backend = backend
        self._lib = None
        self.status = "numpy"
        if backend != "numpy":
            self._lib, self.status = _load(model)

    @property
    def backend_name(self) -> str:
        """``"c"`` or ``"numpy"``: what answers :meth:`solve`."""
        return "c" if self._lib is not None else "numpy"

    def solve(self, par, z, lam=None, t=None, opts: dict | None = None) -> IPMResult:
        """Run the method on every row.

        Parameters
        ----------
        par : (B, np) array
            Parameters.
        z : (B, nz) array
            Primal starts.
        lam, t : (B, m) arrays, optional
            Multipliers and slacks of a warm start; a row with a non-finite entry (or None) starts cold.
        opts : dict, optional
            Overrides of :data:`IPM_OPTIONS`.

        Returns
        -------
        IPMResult
        """
        mdl = self.model
        o = ipm_options(opts)
        z = _c(z, (-1, mdl.nz), "z")
        B = z.shape[0]
        par = _c(par, (B, mdl.np_), "par")
        lam = np.full((B, mdl.m), np.nan) if lam is None else _c(lam, (B, mdl.m), "lam")
        t = np.full((B, mdl.m), np.nan) if t is None else _c(t, (B, mdl.m), "t")
        if self._lib is not None:
            out = self._solve_c(par, z, lam, t, o)
            if out is not None:
                return out
        return self._solve_numpy(par, z, lam, t, o)

    # ------------------------------------------------------------------ C
    def _solve_c(self, par, z, lam, t, o) -> IPMResult | None:
        mdl = self.model
        B = z.shape[0]
        z, lam, t = z.copy(), lam.copy(), t.copy()
        iters = np.zeros(B, np.intc)
        err = np.zeros(B)
        dims = np.array([mdl.nz, mdl.m, mdl.np_, B, mdl.quad, mdl.lsq_offset, mdl.lsq_k], np.intc)
        opt = np.array([float(o[k]) for k in _ORDER])
        arrays = [dims, opt, _c(mdl.prox, (mdl.nz,), "prox"), _c(mdl.jac_rowptr, (mdl.m + 1,), "rowptr", np.intc),
                  _c(mdl.jac_cols, (len(mdl.jac_cols),), "cols", np.intc), par, z, lam, t, iters, err]
        code = self._lib.ipm_solve(*[a.ctypes.data for a in arrays])
        if code != 0:
            warnings.warn(f"generated interior point {mdl.name}: returned {code}; using the numpy backend",
                          IPMBuildWarning, stacklevel=3)
            return None
        conv = (err <= o["acceptable"]) & np.all(np.isfinite(z), axis=1)
        return IPMResult(z, lam, t, err, iters.astype(int), conv, "c")

    # ------------------------------------------------------------------ numpy (the reference)
    def _solve_numpy(self, par, z, lam, t, o) -> IPMResult:
        B = z.shape[0]
        z, lam, t = z.copy(), lam.copy(), t.copy()
        err = np.zeros(B)
        iters = np.zeros(B, int)
        for b in range(B):
            z[b], lam[b], t[b], iters[b], err[b] = self._one(par[b], z[b], lam[b], t[b], o)
        conv = (err <= o["acceptable"]) & np.all(np.isfinite(z), axis=1)
        return IPMResult(z, lam, t, err, iters, conv, "numpy")

    def _H(self, p):
        q, nz = self.model.quad, self.model.nz
        return None if q < 0 else np.asarray(p[q:q + nz * nz]).reshape(nz, nz)

    def _F(self, p):
        """The least-squares factor F (k, nz) (column-major in ``p``; (0, nz) without one)."""
        o, k, nz = self.model.lsq_offset, self.model.lsq_k, self.model.nz
        return np.asarray(p[o:o + k * nz]).reshape(nz, k).T if k else np.zeros((0, nz))

    def _ev(self, z, p):
        f, g, G, JT = self.model.f_eval(z, p)
        f, g = float(f), np.array(g).ravel()
        H = self._H(p)
        if H is not None:
            Hz = H @ z
            f, g = f + 0.5 * float(z @ Hz), g + Hz
        F = self._F(p)
        if F.shape[0]:
            Fz = F @ z
            f, g = f + 0.5 * float(Fz @ Fz), g + F.T @ Fz
        return f, g, np.array(G).ravel(), np.array(JT).T

    def _one(self, p, z, lam, t, o):
        mdl = self.model
        nz, m, tol, tau = mdl.nz, mdl.m, o["tol"], o["tau"]
        proj = lambda v: np.array(mdl.f_proj(v, p)).ravel()       # noqa: E731
        z = proj(z)
        f, grad, G, J = self._ev(z, p)
        if not (np.all(np.isfinite(lam)) and np.all(np.isfinite(t))):
            t, lam = np.maximum(G, o["primal_push"]), np.full(m, float(o["primal_lam"]))
        else:
            t, lam = np.maximum(G, o["warm_push"]), np.maximum(lam, o["warm_push"])

        def error(grad, G, J, t, lam):
            rd = grad - J.T @ lam
            ed = np.max(np.abs(rd)) / (1.0 + np.max(np.abs(grad))) / o["dual_tol"]
            ep = max(np.max(np.abs(G - t)), float(t @ lam) / m) / tol
            return (math.inf if not (np.isfinite(ed) and np.isfinite(ep)) else max(ed, ep)), rd

        err, iters, reg = math.inf, 0, 0.0
        max_iter = int(o["max_iter"])
        rescue = max(max_iter, int(o["rescue_iter"]))
        for it in range(rescue + 1):
            err, rd = error(grad, G, J, t, lam) if (np.all(np.isfinite(z)) and np.all(np.isfinite(lam))) \
                else (math.inf, None)
            if err <= 1.0 or not np.isfinite(err) or (it >= max_iter and err <= o["acceptable"]) or it == rescue:
                break
            iters += 1
            rp, Sig, mu = G - t, lam / t, float(t @ lam) / m
            K = mdl.hessian(z, p, lam) + np.diag(mdl.prox) + J.T @ (Sig[:, None] * J)
            if self._H(p) is not None:
                K = K + self._H(p)
            F = self._F(p)
            d = 1.0 / np.sqrt(np.maximum(np.abs(np.diag(K) + (F * F).sum(axis=0)), 1e-300))
            Ks = K * (d[:, None] * d[None, :])
            Gs = F * d[None, :]
            Ks = Ks + Gs.T @ Gs
            dv = np.diag(Ks)[mdl.diag_vars] - np.sum(Gs[:, mdl.diag_vars] ** 2, axis=0)
            shift = reg
            for _ in range(40):         # as the C driver: the diagonal block's entries positive, the whole PD
                try:
                    if np.any(~(dv + shift > 0)):
                        raise np.linalg.LinAlgError
                    R = np.linalg.cholesky(Ks + shift * np.eye(nz))
                    break
                except np.linalg.LinAlgError:
                    shift = 1e-10 if shift == 0.0 else 10.0 * shift
            base = -rd - J.T @ (Sig * rp)

            def direction(rc, base=base, rp=rp):
                y = np.linalg.solve(R, (base - J.T @ (rc / t)) * d)
                dz = np.linalg.solve(R.T, y) * d
                dt = J @ dz + rp
                return dz, dt, -rc / t - Sig * dt

            dz, dt, dl = direction(t * lam)
            ap, ad = _to_boundary(t, dt, 1.0), _to_boundary(lam, dl, 1.0)
            mu_aff = float((t + ap * dt) @ (lam + ad * dl)) / m
            sigma = min(max((mu_aff / max(mu, 1e-300)) ** 3, 0.0), 1.0)
            mu_t = max(sigma * mu, min(0.2 * mu, mu ** 1.5), 0.1 * tol)
            rc_used = t * lam + dt * dl - mu_t
            dz, dt, dl = direction(rc_used)
            for corrected in (True, False):
                ap, ad = _to_boundary(t, dt, tau), _to_boundary(lam, dl, tau)
                nu = 2.0 * max(1.0, float(np.max(np.abs(lam + ad * dl))))
                phi0 = f - mu_t * np.log(t).sum() + nu * np.abs(G - t).sum()
                dphi = float(grad @ dz) - mu_t * float((dt / t).sum()) - nu * float(np.abs(rp).sum())
                if not corrected or dphi < 0.0:
                    break
                rc_used = t * lam - mu_t
                dz, dt, dl = direction(rc_used)     # an ascent direction: the plain centred one
            alpha = ap

            def accept(zn, tn, ln, alpha):
                fn, gradn, Gn, Jn = self._ev(zn, p)
                with np.errstate(invalid="ignore", divide="ignore"):
                    phin = fn - mu_t * np.log(tn).sum() + nu * np.abs(Gn - tn).sum()
                ok = phin <= phi0 + 1e-4 * alpha * min(dphi, 0.0) + 1e-13 * (1.0 + abs(phi0))
                ok = ok or not np.isfinite(phi0) or error(gradn, Gn, Jn, tn, ln)[0] <= 0.9 * err
                return ok and bool(np.all(np.isfinite(zn))), (fn, gradn, Gn, Jn)

            for k in range(int(o["backtracks"]) + 1):
                scale = ad * alpha / max(ap, 1e-300)
                zn = proj(z + alpha * dz)
                tn, ln = t + alpha * dt, lam + scale * dl
                ok, (fn, gradn, Gn, Jn) = accept(zn, tn, ln, alpha)
                if ok or k == o["backtracks"]:
                    break
                if k == 0:       # a second-order correction of the rejected full step (as the C driver)
                    rps = alpha * rp + (Gn - tn)
                    dzs, dts, dls = direction(rc_used, -rd - J.T @ (Sig * rps), rps)
                    aps, ads = _to_boundary(t, dts, tau), _to_boundary(lam, dls, tau)
                    zs = proj(z + aps * dzs)
                    ts, ls = t + aps * dts, lam + ads * dls
                    oks, evs = accept(zs, ts, ls, alpha)
                    if oks and np.all(np.isfinite(zs)):
                        zn, tn, ln, (fn, gradn, Gn, Jn) = zs, ts, ls, evs
                        break
                alpha *= 0.5
            if k >= o["jam_halvings"] and o["jam_shift"] > 0:      # a jammed line search (as the C driver)
                reg = o["jam_shift"] if reg == 0 else min(10.0 * reg, 1e6)
            elif k == 0:
                reg = 0.0 if 0.1 * reg < o["jam_shift"] else 0.1 * reg
            z, t, lam, f, grad, G, J = zn, tn, ln, fn, gradn, Gn, Jn
        return z, lam, t, iters, err



def _sparsity_mask(sp) -> np.ndarray:
    """A CasADi sparsity as a dense boolean array."""
    mask = np.zeros((sp.size1(), sp.size2()), dtype=bool)
    mask[np.asarray(sp.row(), int), np.asarray(sp.get_col(), int)] = True
    return mask


def _to_boundary(x, dx, tau) -> float:
    neg = dx < 0
    return float(min(1.0, np.min(-tau * x[neg] / dx[neg]))) if np.any(neg) else 1.0


def _c(a, shape, name, dtype=np.float64):
    """``a`` as a C-contiguous array of exactly ``shape`` (-1: any; else a ValueError naming ``name``)."""
    out = np.ascontiguousarray(a, dtype=dtype)
    if out.ndim == 1 and len(shape) == 2:
        out = out.reshape(1, -1) if shape[0] in (-1, 1) else out
    if out.ndim != len(shape) or any(s != -1 and s != o for s, o in zip(shape, out.shape)):
        raise ValueError(f"generated interior point: {name} has shape {out.shape}, expected "
                         f"{tuple('any' if s == -1 else s for s in shape)}")
    return out


def _load(model: NLPModel):
    """The compiled library of ``model`` (built once per generated source: the cache key hashes it)."""
    src = model.source()
    key = hashlib.sha256(src.encode()).hexdigest()
    with _LOCK:
        if key in _LIBS:
            return _LIBS[key]
        lib, status = None, "c"
        cc = codegen.find_compiler()
        info = codegen.build_shared_library(src, model.name, flags=DRIVER_FLAGS, warn=False)
        if info is None:
            if cc is None:
                status = "no C compiler"
            else:
                status = f"compile error: {codegen.build_errors.get(model.name) or _first_error_line(cc, src)}"
                warnings.warn(f"generated interior point {model.name}: {status}; using the numpy backend (slower)",
                              IPMBuildWarning, stacklevel=4)
        else:
            try:
                lib = ctypes.CDLL(str(info.path))
                lib.ipm_solve.restype = ctypes.c_int
                lib.ipm_solve.argtypes = [ctypes.c_void_p] * 11
            except (OSError, AttributeError) as exc:          # pragma: no cover
                lib, status = None, f"load error: {exc}"
                warnings.warn(f"generated interior point {model.name}: {status}; using the numpy backend",
                              IPMBuildWarning, stacklevel=4)
        _LIBS[key] = (lib, status)
        return lib, status


def _first_error_line(cc: str, src: str) -> str:
    import subprocess
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "gen.c"
        path.write_text(src)
        try:
            proc = codegen.run_compiler([cc, *DRIVER_FLAGS, f"-I{codegen.casadi_include_dir()}", str(path), "-o",
                                         str(Path(tmp) / "g.so"), "-lm"], timeout=codegen.COMPILE_TIMEOUT_S)
        except (OSError, subprocess.SubprocessError) as exc:
            return str(exc)
    return codegen.compile_error_line(proc.stderr or f"exit status {proc.returncode}").replace(tmp, "")
