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
        pattern += f"#define IPM_NR {len(self.rest_vars)}\n#define IPM_ND {len(self.diag_vars)}\n" + "".join(
            f"static const int {name}[{max(len(a), 1)}] = {{{', '.join(map(str, a)) or '0'}}};\n"
            for name, a in (("ipm_ridx", self.rest_vars), ("ipm_didx", self.diag_vars)))
        return cg.dump() + "\n" + macros + pattern + DRIVER_SOURCE


#: The method, once, in C: consumes ``IPM_EVAL`` (z, p -> f, grad, g, the nonzeros of J row by row),
#: ``IPM_HESS`` (z, p, lam -> the nonzeros of W's lower triangle at ``ipm_hess_row/col``) and
#: ``IPM_PROJ`` (z, p -> z), the CasADi-generated functions of one problem structure.
DRIVER_SOURCE = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
  double tol, dual_tol, acceptable, tau, warm_push, primal_push, primal_lam, jam_shift;
  int backtracks, max_iter, jam_halvings, rescue_iter;
} ipm_opts_t;

typedef struct {
  int nz, m, quad;                      /* quad: offset in p of the cost's H (nz x nz), or -1 */
  int lsq, k;                           /* lsq: offset in p of the cost's F (k x nz, column-major), k >= 0 */
  const double *p, *prox;
  const int *rp, *ci;                   /* structure of J: row j has the columns ci[rp[j] .. rp[j+1]) */
  double *hv;                           /* the Hessian's nonzeros (IPM_HESS_NNZ) */
  const casadi_real **arg;
  casadi_real **res;
  casadi_int *iw;
  casadi_real *w;
} ipm_prob_t;

static int ipm_eval(ipm_prob_t *P, const double *z, double *f, double *grad, double *G, double *J) {
  P->arg[0] = z; P->arg[1] = P->p;
  P->res[0] = f; P->res[1] = grad; P->res[2] = G; P->res[3] = J;
  if (IPM_EVAL(P->arg, P->res, P->iw, P->w, 0)) return 1;
  if (P->quad >= 0) {                   /* f += z^T H z / 2, grad += H z (H's structural nonzeros) */
    const double *H = P->p + P->quad;
    int i, nz = P->nz;
    double q = 0.0;
    for (i = 0; i < IPM_QUAD_NNZ; ++i) {
      int r = ipm_quad_row[i], c = ipm_quad_col[i];
      double h = H[r * nz + c];
      grad[r] += h * z[c];
      if (r != c) { grad[c] += h * z[r]; q += 2.0 * h * z[r] * z[c]; }
      else q += h * z[r] * z[r];
    }
    *f += 0.5 * q;
  }
  if (P->k > 0) {                       /* f += |F z|^2 / 2, grad += F^T F z */
    const double *F = P->p + P->lsq;
    int r, c, k = P->k, nz = P->nz;
    double q = 0.0;
    for (r = 0; r < k; ++r) {
      double s = 0.0;
      for (c = 0; c < nz; ++c) s += F[r + c * k] * z[c];
      q += s * s;
      for (c = 0; c < nz; ++c) grad[c] += F[r + c * k] * s;
    }
    *f += 0.5 * q;
  }
  return 0;
}

static int ipm_hess(ipm_prob_t *P, const double *z, const double *lam, double *W) {
  int i, nz = P->nz;
  P->arg[0] = z; P->arg[1] = P->p; P->arg[2] = lam;
  P->res[0] = P->hv;
  if (IPM_HESS(P->arg, P->res, P->iw, P->w, 0)) return 1;
  memset(W, 0, sizeof(double) * (size_t)nz * (size_t)nz);
  for (i = 0; i < IPM_HESS_NNZ; ++i) {
    int r = ipm_hess_row[i], c = ipm_hess_col[i];
    W[r * nz + c] += P->hv[i];
    if (r != c) W[c * nz + r] += P->hv[i];
  }
  for (i = 0; i < nz; ++i) W[i * nz + i] += P->prox[i];
  if (P->quad >= 0) {
    const double *H = P->p + P->quad;
    for (i = 0; i < IPM_QUAD_NNZ; ++i) {
      int r = ipm_quad_row[i], c = ipm_quad_col[i];
      W[r * nz + c] += H[r * nz + c];
      if (r != c) W[c * nz + r] += H[r * nz + c];
    }
  }
  return 0;
}

static int ipm_proj(ipm_prob_t *P, double *z, double *tmp) {
  P->arg[0] = z; P->arg[1] = P->p;
  P->res[0] = tmp;
  if (IPM_PROJ(P->arg, P->res, P->iw, P->w, 0)) return 1;
  memcpy(z, tmp, sizeof(double) * (size_t)P->nz);
  return 0;
}

static int ipm_finite(const double *x, int k) {
  for (int i = 0; i < k; ++i) if (!isfinite(x[i])) return 0;
  return 1;
}

static double ipm_error(const ipm_prob_t *P, const ipm_opts_t *o, const double *grad, const double *G,
                        const double *J, const double *t, const double *lam, double *rd) {
  int nz = P->nz, m = P->m, i, j, k;
  double ed = 0.0, eg = 0.0, ep = 0.0, mu = 0.0;
  for (i = 0; i < nz; ++i) rd[i] = grad[i];
  for (j = 0; j < m; ++j)
    for (k = P->rp[j]; k < P->rp[j + 1]; ++k) rd[P->ci[k]] -= J[k] * lam[j];
  for (i = 0; i < nz; ++i) {
    if (fabs(rd[i]) > ed) ed = fabs(rd[i]);
    if (fabs(grad[i]) > eg) eg = fabs(grad[i]);
  }
  for (j = 0; j < m; ++j) {
    double r = fabs(G[j] - t[j]);
    if (r > ep) ep = r;
    mu += t[j] * lam[j];
  }
  mu /= m;
  ed = ed / (1.0 + eg) / o->dual_tol;
  ep = (ep > mu ? ep : mu) / o->tol;
  if (!(ed == ed) || !(ep == ep)) return INFINITY;
  return ed > ep ? ed : ep;
}

static double ipm_merit(int m, double f, const double *t, const double *G, double mu, double nu) {
  double bar = 0.0, pen = 0.0;
  for (int j = 0; j < m; ++j) { bar += log(t[j]); pen += fabs(G[j] - t[j]); }
  return f - mu * bar + nu * pen;
}

static double ipm_to_boundary(const double *x, const double *dx, int m, double tau) {
  double a = 1.0;
  for (int j = 0; j < m; ++j)
    if (dx[j] < 0) { double r = -tau * x[j] / dx[j]; if (r < a) a = r; }
  return a;
}

/* dense Cholesky R R^T of the (n x n) lower triangle of R, in place (the Woodbury capacitance matrix) */
static int ipm_cholesky(double *R, int n) {
  for (int j = 0; j < n; ++j) {
    double s = R[j * n + j];
    for (int k = 0; k < j; ++k) s -= R[j * n + k] * R[j * n + k];
    if (!(s > 0.0)) return -1;
    s = sqrt(s);
    R[j * n + j] = s;
    for (int i = j + 1; i < n; ++i) {
      double a = R[i * n + j];
      for (int k = 0; k < j; ++k) a -= R[i * n + k] * R[j * n + k];
      R[i * n + j] = a / s;
    }
  }
  return 0;
}

static void ipm_dense_solve(const double *R, int n, double *y) {      /* y <- (R R^T)^-1 y */
  for (int i = 0; i < n; ++i) {
    double s = y[i];
    for (int k = 0; k < i; ++k) s -= R[i * n + k] * y[k];
    y[i] = s / R[i * n + i];
  }
  for (int i = n - 1; i >= 0; --i) {
    double s = y[i];
    for (int k = i + 1; k < n; ++k) s -= R[k * n + i] * y[k];
    y[i] = s / R[i * n + i];
  }
}

/* The condensed matrix K + F^T F (Jacobi-scaled, shifted) in two blocks: the variables whose rows of K
   are diagonal (ipm_didx: e.g. perturbation variables seen by bound rows only; the cost couples them
   through F alone) and the rest (ipm_ridx).  With Dg the diagonal block and C = I + F_D Dg^-1 F_D^T
   (k x k), the Schur complement of the diagonal block is S = K_RR + F_R^T C^-1 F_R (push-through
   identity): the rest's block, dense.  K + F^T F is positive definite iff Dg > 0 and S is. */
typedef struct {
  double *S, *dg, *idg, *C, *FR, *FD, *FDi, *M, *tk, *tk2, *res, *corr;
  const double *d, *K, *F;              /* the scaling, the unscaled matrix without F^T F, F */
  double shift;
  int k;
} ipm_fac_t;

static int ipm_factor(ipm_fac_t *S, const double *K, const double *F, int nz, double shift) {
  int a, b, r, c, k = S->k, nr = IPM_NR, nd = IPM_ND;
  const double *d = S->d;
  S->K = K; S->F = F; S->shift = shift;
  for (a = 0; a < nd; ++a) {
    int i = ipm_didx[a];
    double v = K[i * nz + i] * (d[i] * d[i]) + shift;
    if (!(v > 0.0)) return -1;
    S->dg[a] = v;
    S->idg[a] = 1.0 / v;
  }
  if (k > 0) {
    for (r = 0; r < k; ++r) {
      for (a = 0; a < nr; ++a) S->FR[r * nr + a] = F[r + ipm_ridx[a] * k] * d[ipm_ridx[a]];
      for (a = 0; a < nd; ++a) S->FD[r * nd + a] = F[r + ipm_didx[a] * k] * d[ipm_didx[a]];
    }
    for (r = 0; r < k; ++r)                             /* FDi = F_D Dg^-1 */
      for (a = 0; a < nd; ++a) S->FDi[r * nd + a] = S->FD[r * nd + a] * S->idg[a];
    for (r = 0; r < k; ++r)
      for (c = 0; c <= r; ++c) {
        double v = r == c ? 1.0 : 0.0;
        const double *fr = S->FDi + (size_t)r * nd, *fc = S->FD + (size_t)c * nd;
        for (a = 0; a < nd; ++a) v += fr[a] * fc[a];
        S->C[r * k + c] = v;
      }
    if (ipm_cholesky(S->C, k)) return -1;
    for (a = 0; a < nr; ++a) {                          /* M = C^-1 F_R, column by column */
      for (r = 0; r < k; ++r) S->tk[r] = S->FR[r * nr + a];
      ipm_dense_solve(S->C, k, S->tk);
      for (r = 0; r < k; ++r) S->M[r * nr + a] = S->tk[r];
    }
  }
  for (a = 0; a < nr; ++a)
    for (b = 0; b <= a; ++b) {
      double v = K[ipm_ridx[a] * nz + ipm_ridx[b]] * (d[ipm_ridx[a]] * d[ipm_ridx[b]]);
      if (a == b) v += shift;
      for (r = 0; r < k; ++r) v += S->FR[r * nr + a] * S->M[r * nr + b];
      S->S[a * nr + b] = v;
    }
  return ipm_cholesky(S->S, nr);
}

/* x = (K + F^T F)^-1 rhs (the factorised, scaled, shifted matrix); y (nz) is workspace */
static void ipm_ksolve(const ipm_fac_t *S, int nz, const double *rhs, double *x, double *y) {
  int a, r, k = S->k, nr = IPM_NR, nd = IPM_ND;
  const double *d = S->d;
  double *yR = y, *yD = y + nr;
  (void)nz;
  for (a = 0; a < nd; ++a) yD[a] = rhs[ipm_didx[a]] * d[ipm_didx[a]] * S->idg[a];
  for (a = 0; a < nr; ++a) yR[a] = rhs[ipm_ridx[a]] * d[ipm_ridx[a]];
  if (k > 0) {                                          /* s = C^-1 F_D Dg^-1 b_D; b_R -= F_R^T s */
    for (r = 0; r < k; ++r) {
      double v = 0.0;
      for (a = 0; a < nd; ++a) v += S->FD[r * nd + a] * yD[a];
      S->tk[r] = v;
    }
    ipm_dense_solve(S->C, k, S->tk);
    for (a = 0; a < nr; ++a)
      for (r = 0; r < k; ++r) yR[a] -= S->FR[r * nr + a] * S->tk[r];
  }
  ipm_dense_solve(S->S, nr, yR);                        /* x_R = S^-1 (b_R - F_R^T s) */
  if (k > 0) {                                          /* x_D = Dg^-1 (b_D - F_D^T (s + C^-1 F_R x_R)) */
    for (r = 0; r < k; ++r) {
      double v = 0.0;
      for (a = 0; a < nr; ++a) v += S->FR[r * nr + a] * yR[a];
      S->tk2[r] = v;
    }
    ipm_dense_solve(S->C, k, S->tk2);
    for (r = 0; r < k; ++r) S->tk[r] += S->tk2[r];
    for (a = 0; a < nd; ++a) {
      double v = 0.0;
      for (r = 0; r < k; ++r) v += S->FDi[r * nd + a] * S->tk[r];
      yD[a] -= v;
    }
  }
  for (a = 0; a < nr; ++a) x[ipm_ridx[a]] = yR[a] * d[ipm_ridx[a]];
  for (a = 0; a < nd; ++a) x[ipm_didx[a]] = yD[a] * d[ipm_didx[a]];
}

/* one step of iterative refinement of x = M^-1 rhs against the factorised matrix M = K + shift D^-2 + F^T F
   (K's structural blocks only: the rest's dense block and the diagonal of the others) */
static void ipm_refine(const ipm_fac_t *S, int nz, const double *rhs, double *x, double *y) {
  int a, b, r, k = S->k, nr = IPM_NR, nd = IPM_ND;
  const double *K = S->K, *F = S->F, *d = S->d;
  double *res = S->res;
  for (a = 0; a < nz; ++a) res[a] = rhs[a] - S->shift * x[a] / (d[a] * d[a]);
  for (a = 0; a < nr; ++a) {
    int i = ipm_ridx[a];
    double v = 0.0;
    for (b = 0; b < nr; ++b) v += K[i * nz + ipm_ridx[b]] * x[ipm_ridx[b]];
    res[i] -= v;
  }
  for (a = 0; a < nd; ++a) { int i = ipm_didx[a]; res[i] -= K[i * nz + i] * x[i]; }
  for (r = 0; r < k; ++r) {
    double v = 0.0;
    for (a = 0; a < nz; ++a) v += F[r + a * k] * x[a];
    for (a = 0; a < nz; ++a) res[a] -= F[r + a * k] * v;
  }
  ipm_ksolve(S, nz, res, S->corr, y);
  for (a = 0; a < nz; ++a) x[a] += S->corr[a];
}

static void ipm_direction(const ipm_prob_t *P, const double *J, const ipm_fac_t *S,
                          const double *base, const double *t, const double *Sig, const double *rp,
                          const double *rc, double *rhs, double *y, double *dz, double *dt, double *dl) {
  int nz = P->nz, m = P->m, i, j, k;
  for (i = 0; i < nz; ++i) rhs[i] = base[i];
  for (j = 0; j < m; ++j) {
    double a = rc[j] / t[j];
    for (k = P->rp[j]; k < P->rp[j + 1]; ++k) rhs[P->ci[k]] -= J[k] * a;
  }
  ipm_ksolve(S, nz, rhs, dz, y);
  ipm_refine(S, nz, rhs, dz, y);
  for (j = 0; j < m; ++j) {
    double s = rp[j];
    for (k = P->rp[j]; k < P->rp[j + 1]; ++k) s += J[k] * dz[P->ci[k]];
    dt[j] = s;
    dl[j] = -rc[j] / t[j] - Sig[j] * s;
  }
}

/* one problem: z (nz), lam, t (m) in/out; returns the iterations (< 0: a generated function failed) */
static int ipm_one(ipm_prob_t *P, const ipm_opts_t *o, double *z, double *lam, double *t, double *err_out,
                   double *wk) {
  int nz = P->nz, m = P->m;
  size_t mz = (size_t)P->rp[m], zz = (size_t)nz * nz;     /* mz: the nonzeros of J */
  double *G = wk, *J = G + m, *grad = J + mz, *Gn = grad + nz, *Jn = Gn + m, *gradn = Jn + mz;
  double *rd = gradn + nz, *rp = rd + nz, *K = rp + m, *Ks = K + zz, *d = Ks + zz;
  double *base = d + nz, *rhs = base + nz, *dz = rhs + nz, *dt = dz + nz, *dl = dt + m, *y = dl + m;
  double *zn = y + nz, *tn = zn + nz, *ln = tn + m, *rdn = ln + m, *Sig = rdn + nz, *rc = Sig + m;
  double *tmp = rc + m, *dg = tmp + nz, *idg = dg + nz, *Ck = idg + nz, *FR = Ck + (size_t)P->k * P->k;
  double *FD = FR + (size_t)P->k * nz, *FDi = FD + (size_t)P->k * nz, *Mk = FDi + (size_t)P->k * nz;
  double *tk = Mk + (size_t)P->k * nz, *res = tk + 2 * (size_t)P->k, *corr = res + nz;
  double *rps = corr + nz, *bs = rps + m, *dzs = bs + nz, *dts = dzs + nz, *dls = dts + m;
  ipm_fac_t S = {Ks, dg, idg, Ck, FR, FD, FDi, Mk, tk, tk + P->k, res, corr, d, K, NULL, 0.0, P->k};
  double f, fn, err = INFINITY, reg = 0.0;
  int i, j, k, a, it, iters = 0, cold = !(ipm_finite(lam, m) && ipm_finite(t, m));
  if (ipm_proj(P, z, tmp) || ipm_eval(P, z, &f, grad, G, J)) return -1;
  for (j = 0; j < m; ++j) {
    if (cold) { t[j] = G[j] > o->primal_push ? G[j] : o->primal_push; lam[j] = o->primal_lam; }
    else { t[j] = G[j] > o->warm_push ? G[j] : o->warm_push; if (lam[j] < o->warm_push) lam[j] = o->warm_push; }
  }
  for (it = 0; it <= o->rescue_iter; ++it) {
    err = (ipm_finite(z, nz) && ipm_finite(lam, m)) ? ipm_error(P, o, grad, G, J, t, lam, rd) : INFINITY;
    if (err <= 1.0 || !isfinite(err) || (it >= o->max_iter && err <= o->acceptable) || it == o->rescue_iter) break;
    ++iters;
    double mu = 0.0;
    for (j = 0; j < m; ++j) { rp[j] = G[j] - t[j]; Sig[j] = lam[j] / t[j]; mu += t[j] * lam[j]; }
    mu /= m;
    /* condensed matrix, Jacobi scaling, block Cholesky of K + F^T F (shifted on failure) */
    if (ipm_hess(P, z, lam, K)) return -1;
    for (j = 0; j < m; ++j) {
      for (a = P->rp[j]; a < P->rp[j + 1]; ++a) {
        int ia = P->ci[a];
        double s = Sig[j] * J[a];
        if (s == 0.0) continue;
        for (k = P->rp[j]; k < P->rp[j + 1]; ++k) K[ia * nz + P->ci[k]] += s * J[k];
      }
    }
    {
      const double *F = P->p + P->lsq;
      int r, kk = P->k;
      for (i = 0; i < nz; ++i) {
        double s = K[i * nz + i];
        for (r = 0; r < kk; ++r) s += F[r + i * kk] * F[r + i * kk];
        s = fabs(s);
        d[i] = 1.0 / sqrt(s > 1e-300 ? s : 1e-300);
      }
      double shift = reg;
      for (int tries = 0; tries < 40; ++tries) {
        if (ipm_factor(&S, K, F, nz, shift) == 0) break;
        shift = shift == 0.0 ? 1e-10 : 10.0 * shift;
      }
    }
    for (i = 0; i < nz; ++i) base[i] = -rd[i];
    for (j = 0; j < m; ++j) {
      double s = Sig[j] * rp[j];
      for (k = P->rp[j]; k < P->rp[j + 1]; ++k) base[P->ci[k]] -= J[k] * s;
    }
    /* predictor */
    for (j = 0; j < m; ++j) rc[j] = t[j] * lam[j];
    ipm_direction(P, J, &S, base, t, Sig, rp, rc, rhs, y, dz, dt, dl);
    double ap = ipm_to_boundary(t, dt, m, 1.0), ad = ipm_to_boundary(lam, dl, m, 1.0), mu_aff = 0.0;
    for (j = 0; j < m; ++j) mu_aff += (t[j] + ap * dt[j]) * (lam[j] + ad * dl[j]);
    mu_aff /= m;
    double ratio = mu_aff / (mu > 1e-300 ? mu : 1e-300);
    double sigma = ratio * ratio * ratio;
    if (sigma > 1.0) sigma = 1.0;
    if (!(sigma >= 0.0)) sigma = 0.0;
    double lo = 0.2 * mu < pow(mu, 1.5) ? 0.2 * mu : pow(mu, 1.5);
    double mu_t = sigma * mu > lo ? sigma * mu : lo;
    if (mu_t < 0.1 * o->tol) mu_t = 0.1 * o->tol;
    /* corrector */
    for (j = 0; j < m; ++j) rc[j] = t[j] * lam[j] + dt[j] * dl[j] - mu_t;
    ipm_direction(P, J, &S, base, t, Sig, rp, rc, rhs, y, dz, dt, dl);
    ap = ipm_to_boundary(t, dt, m, o->tau);
    ad = ipm_to_boundary(lam, dl, m, o->tau);
    double nu = 1.0, phi0 = 0.0, dphi = 0.0;
    for (int pass = 0; pass < 2; ++pass) {
      nu = 1.0;
      for (j = 0; j < m; ++j) { double s = fabs(lam[j] + ad * dl[j]); if (s > nu) nu = s; }
      nu *= 2.0;
      phi0 = ipm_merit(m, f, t, G, mu_t, nu);
      dphi = 0.0;
      for (i = 0; i < nz; ++i) dphi += grad[i] * dz[i];
      for (j = 0; j < m; ++j) dphi -= mu_t * dt[j] / t[j] + nu * fabs(rp[j]);
      if (pass == 1 || dphi < 0.0) break;
      /* the corrector's second-order term made it an ascent direction of the merit (a nonconvex
         problem far from the central path, e.g. a warm start from another active set): the plain
         centred direction, a descent direction whenever the condensed matrix is positive definite */
      for (j = 0; j < m; ++j) rc[j] = t[j] * lam[j] - mu_t;
      ipm_direction(P, J, &S, base, t, Sig, rp, rc, rhs, y, dz, dt, dl);
      ap = ipm_to_boundary(t, dt, m, o->tau);
      ad = ipm_to_boundary(lam, dl, m, o->tau);
    }
    double alpha = ap;
    for (k = 0; k <= o->backtracks; ++k) {
      double scale = ad * alpha / (ap > 1e-300 ? ap : 1e-300);
      for (i = 0; i < nz; ++i) zn[i] = z[i] + alpha * dz[i];
      if (ipm_proj(P, zn, tmp)) return -1;
      for (j = 0; j < m; ++j) { tn[j] = t[j] + alpha * dt[j]; ln[j] = lam[j] + scale * dl[j]; }
      if (ipm_eval(P, zn, &fn, gradn, Gn, Jn)) return -1;
      double phin = ipm_merit(m, fn, tn, Gn, mu_t, nu);
      int ok = phin <= phi0 + 1e-4 * alpha * (dphi < 0.0 ? dphi : 0.0) + 1e-13 * (1.0 + fabs(phi0));
      ok = ok || !isfinite(phi0);
      ok = ok || ipm_error(P, o, gradn, Gn, Jn, tn, ln, rdn) <= 0.9 * err;
      ok = ok && ipm_finite(zn, nz);
      if (ok || k == o->backtracks) break;
      if (k == 0) {
        /* the full step was rejected: a second-order correction (the Maratos effect of curved rows near
           a solution: the same factorisation, the rows' residual at the trial point added to theirs) */
        for (j = 0; j < m; ++j) rps[j] = alpha * rp[j] + (Gn[j] - tn[j]);
        for (i = 0; i < nz; ++i) bs[i] = -rd[i];
        for (j = 0; j < m; ++j) {
          double v = Sig[j] * rps[j];
          for (a = P->rp[j]; a < P->rp[j + 1]; ++a) bs[P->ci[a]] -= J[a] * v;
        }
        ipm_direction(P, J, &S, bs, t, Sig, rps, rc, rhs, y, dzs, dts, dls);
        double aps = ipm_to_boundary(t, dts, m, o->tau), ads = ipm_to_boundary(lam, dls, m, o->tau);
        for (i = 0; i < nz; ++i) zn[i] = z[i] + aps * dzs[i];
        if (ipm_proj(P, zn, tmp)) return -1;
        for (j = 0; j < m; ++j) { tn[j] = t[j] + aps * dts[j]; ln[j] = lam[j] + ads * dls[j]; }
        if (ipm_eval(P, zn, &fn, gradn, Gn, Jn)) return -1;
        phin = ipm_merit(m, fn, tn, Gn, mu_t, nu);
        ok = phin <= phi0 + 1e-4 * alpha * (dphi < 0.0 ? dphi : 0.0) + 1e-13 * (1.0 + fabs(phi0));
        ok = ok || ipm_error(P, o, gradn, Gn, Jn, tn, ln, rdn) <= 0.9 * err;
        if (ok && ipm_finite(zn, nz)) break;
      }
      alpha *= 0.5;
    }
    /* a jammed line search (a nearly singular condensed matrix: a huge Newton step along a direction the
       rows' curvature does not see, cut to a sliver by the merit): the next factorisations start from a
       shift (Levenberg-Marquardt on the Jacobi-scaled matrix), ten times larger after every further jam,
       ten times smaller after every full step */
    if (k >= o->jam_halvings && o->jam_shift > 0.0)
      reg = reg == 0.0 ? o->jam_shift : (10.0 * reg < 1e6 ? 10.0 * reg : 1e6);
    else if (k == 0) reg = 0.1 * reg < o->jam_shift ? 0.0 : 0.1 * reg;
    memcpy(z, zn, sizeof(double) * nz);
    memcpy(t, tn, sizeof(double) * m);
    memcpy(lam, ln, sizeof(double) * m);
    memcpy(G, Gn, sizeof(double) * m);
    memcpy(J, Jn, sizeof(double) * mz);
    memcpy(grad, gradn, sizeof(double) * nz);
    f = fn;
  }
  *err_out = err;
  return iters;
}

static void ipm_work_max(casadi_int *sz, casadi_int a, casadi_int r, casadi_int i, casadi_int w) {
  if (a > sz[0]) sz[0] = a;
  if (r > sz[1]) sz[1] = r;
  if (i > sz[2]) sz[2] = i;
  if (w > sz[3]) sz[3] = w;
}

/* dims = nz, m, np, B, quad, lsq, k; opt in the order of ipm._ORDER; par (B x np); z (B x nz); lam, t (B x m) */
int ipm_solve(const int *dims, const double *opt, const double *prox, const int *rp, const int *ci,
              const double *par, double *z, double *lam, double *t, int *iters, double *err) {
  ipm_prob_t P;
  ipm_opts_t o;
  int nz = dims[0], m = dims[1], np = dims[2], B = dims[3], b, code = 0;
  P.quad = dims[4]; P.lsq = dims[5]; P.k = dims[6];
  casadi_int sz[4] = {0, 0, 0, 0}, a, r, i, w;
  if (nz < 1 || m < 1 || np < 0 || B < 0 || P.k < 0) return -2;
  IPM_EVAL_WORK(&a, &r, &i, &w); ipm_work_max(sz, a, r, i, w);
  IPM_HESS_WORK(&a, &r, &i, &w); ipm_work_max(sz, a, r, i, w);
  IPM_PROJ_WORK(&a, &r, &i, &w); ipm_work_max(sz, a, r, i, w);
  o.tol = opt[0]; o.dual_tol = opt[1]; o.acceptable = opt[2]; o.tau = opt[3]; o.warm_push = opt[4];
  o.primal_push = opt[5]; o.primal_lam = opt[6]; o.backtracks = (int)opt[7]; o.max_iter = (int)opt[8];
  o.jam_shift = opt[9]; o.jam_halvings = (int)opt[10];
  o.rescue_iter = (int)opt[11] > o.max_iter ? (int)opt[11] : o.max_iter;
  size_t mz = (size_t)rp[m], zz = (size_t)nz * nz;       /* mz: the nonzeros of J */
  size_t kz = (size_t)P.k * nz;
  double *wk = (double *)malloc(sizeof(double) * (2 * mz + 2 * zz + 20 * (size_t)nz + 15 * (size_t)m + 4 * kz
                                                  + (size_t)P.k * P.k + 2 * (size_t)P.k + 16));
  double *hv = (double *)malloc(sizeof(double) * (IPM_HESS_NNZ + 1));
  const casadi_real **arg = (const casadi_real **)malloc(sizeof(casadi_real *) * (size_t)(sz[0] + 1));
  casadi_real **res = (casadi_real **)malloc(sizeof(casadi_real *) * (size_t)(sz[1] + 1));
  casadi_int *iw = (casadi_int *)malloc(sizeof(casadi_int) * (size_t)(sz[2] + 1));
  casadi_real *cw = (casadi_real *)malloc(sizeof(casadi_real) * (size_t)(sz[3] + 1));
  if (!wk || !hv || !arg || !res || !iw || !cw) code = -1;
  P.nz = nz; P.m = m; P.prox = prox; P.rp = rp; P.ci = ci; P.hv = hv;
  P.arg = arg; P.res = res; P.iw = iw; P.w = cw;
  for (b = 0; b < B && code == 0; ++b) {
    P.p = par + (size_t)b * np;
    iters[b] = ipm_one(&P, &o, z + (size_t)b * nz, lam + (size_t)b * m, t + (size_t)b * m, err + b, wk);
    if (iters[b] < 0) code = -3;
  }
  free(wk); free(hv); free(arg); free(res); free(iw); free(cw);
  return code;
}
"""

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
