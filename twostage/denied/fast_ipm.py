"""The batched interior-point method behind :class:`~twostage.denied.fast_pmpc.FastPMPCSolver`.

One problem of the batch is the reduced (P-MPC(Ns)) of :mod:`twostage.denied.fast_pmpc` in
``z = [u (n), v (p), w (q n), r_N (n)]``::

    min  f0 + gf^T z + 1/2 z^T Hf z
    s.t. G(z) >= 0:   (5.41)  (c + V_k)^T L v / |v| - c1                      k < mo
                      (5.44)  (rho^2 - c2 - |c + V_k|^2) / (2 rho)              k < mo
                      (5.24)  (c3 - |L^T (r_N,p + Vi_k)|^2) / (2 d2)            k < mi
                      (W)     g_w - G_w w_b                                     b < q
    with c = Ca + CY u  (the position of the switching state).

Per problem: ``Hf, gf, f0, CY, Ca, Vo`` (the horizon and the state); shared by the batch: ``L``
(``D_p = L L^T``), ``D_p``, the PSTS vertices ``Vi``, ``(G_w, g_w)``, ``d2``, ``rho`` and the
back-off constants ``c1, c2, c3``.

The method (identical in both backends): slacks ``t`` and multipliers ``lam``; Newton on the
perturbed KKT conditions condensed to ``(W + J^T diag(lam/t) J) dz = rhs`` with ``W`` the Hessian of
the Lagrangian (plus a radial term and a small proximal term for ``v``, which enters through its
direction only and is normalised after every step); the condensed matrix is Jacobi-scaled and
factorised by Cholesky, shifted when the factorisation fails; Mehrotra predictor-corrector with the
complementarity target falling at most superlinearly (``mu^1.5``) and not below ``tol / 10``;
fraction to the boundary ``tau``; backtracking on the exact-penalty barrier merit
``f - mu sum log t + nu |G - t|_1``, a step also being taken when it reduces the KKT error by 10 %
(near the solution the merit alone rejects Newton steps, the Maratos effect).  Converged: the dual
residual relative to ``1 + |grad f|`` below ``dual_tol``, the primal residual and the mean
complementarity below ``tol``; after ``max_iter`` a point within ``acceptable`` times these is taken.

Backends: ``"c"`` - :data:`KERNEL_SOURCE`, compiled once per machine with the system C compiler
(:func:`twostage.codegen.build_shared_library`, cached) and called through ``ctypes``; every problem
runs its own loop in C.  ``"numpy"`` - the same method on the whole batch with numpy's batched
linear algebra (the reference, and the fallback when there is no compiler).  ``"auto"``: C when it
builds.
"""
from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass

import numpy as np

from twostage import codegen
from twostage.errors import ConfigError

__all__ = ["IPM_DEFAULTS", "IPMBatch", "IPMResult", "options", "solve_batch", "compiled_available", "KERNEL_SOURCE"]

#: Options of the interior-point method.
IPM_DEFAULTS = {
    "max_iter": 30,          # iterations before a problem is given up (handed to IPOPT by the caller)
    "tol": 1e-9,             # primal residual (distance units) and mean complementarity
    "dual_tol": 1e-8,        # dual residual relative to 1 + |grad f| (its floor is the conditioning)
    "acceptable": 100.0,     # after max_iter a point within this factor of every tolerance is taken
    "tau": 0.995,            # fraction to the boundary
    "warm_push": 1e-6,       # slack and multiplier push of a warm start
    "primal_push": 1e-6,     # slack push of a start with a primal point only ...
    "primal_lam": 1.0,       # ... and its multipliers
    "backtracks": 8,         # halvings of the step on the merit function
    "v_prox": 1e-3,          # proximal term of the direction v (it is free when no (5.41) row is active)
}
_OPTION_ORDER = ("tol", "dual_tol", "acceptable", "tau", "warm_push", "primal_push", "primal_lam", "backtracks",
                 "v_prox", "max_iter")


@dataclass
class IPMBatch:
    """The data of ``B`` problems (see the module docstring); per-problem arrays lead with ``B``."""

    n: int
    p: int
    q: int
    L: np.ndarray
    D_p: np.ndarray
    Vi: np.ndarray
    Gw: np.ndarray
    gw: np.ndarray
    d2: float
    rho: float
    c1: float
    c2: float
    c3: float
    Hf: np.ndarray
    gf: np.ndarray
    f0: np.ndarray
    CY: np.ndarray
    Ca: np.ndarray
    Vo: np.ndarray

    @property
    def nz(self) -> int:
        return 2 * self.n + self.p + self.q * self.n

    @property
    def mo(self) -> int:
        return self.Vo.shape[1]

    @property
    def m(self) -> int:
        return 2 * self.mo + len(self.Vi) + self.q * len(self.gw)

    @property
    def B(self) -> int:
        return self.Hf.shape[0]

    def subset(self, idx) -> "IPMBatch":
        return IPMBatch(self.n, self.p, self.q, self.L, self.D_p, self.Vi, self.Gw, self.gw, self.d2, self.rho,
                        self.c1, self.c2, self.c3, self.Hf[idx], self.gf[idx], self.f0[idx], self.CY[idx],
                        self.Ca[idx], self.Vo[idx])


@dataclass
class IPMResult:
    """``z, lam, t`` (B, ..) after the run, the normalised KKT ``error`` (<= 1: converged) and the
    ``iterations`` per problem; ``converged`` = ``error <= acceptable`` and finite."""

    z: np.ndarray
    lam: np.ndarray
    t: np.ndarray
    error: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    backend: str


def options(overrides: dict | None) -> dict:
    """:data:`IPM_DEFAULTS` with ``overrides``.

    Parameters
    ----------
    overrides : dict or None

    Returns
    -------
    dict

    Raises
    ------
    twostage.ConfigError
        An unknown option (one line naming ``ipm_options``).
    """
    unknown = set(overrides or {}) - set(IPM_DEFAULTS)
    if unknown:
        raise ConfigError(f"ipm_options: unknown option(s) {', '.join(sorted(unknown))}")
    return dict(IPM_DEFAULTS, **(overrides or {}))


def solve_batch(data: IPMBatch, z: np.ndarray, lam: np.ndarray, t: np.ndarray, opts: dict, *,
                backend: str = "auto", trace: list | None = None) -> IPMResult:
    """Run the interior-point method on every problem of ``data``.

    Parameters
    ----------
    data : IPMBatch
        The problems.
    z : (B, nz) array
        Primal starts (``v`` need not be normalised).
    lam, t : (B, m) arrays
        Multipliers and slacks of a warm start; a row with a non-finite entry starts from ``z`` alone.
    opts : dict
        :func:`options`.
    backend : {"auto", "c", "numpy"}
        See the module docstring (``"c"`` without a compiler falls back to numpy).
    trace : list, optional
        (numpy backend) receives the error of every iteration.

    Returns
    -------
    IPMResult
    """
    if backend not in ("auto", "c", "numpy"):
        raise ConfigError(f"backend: must be 'auto', 'c' or 'numpy', got {backend!r}")
    if backend != "numpy" and trace is None:
        lib = _kernel()
        if lib is not None:
            return _solve_c(lib, data, z, lam, t, opts)
    return _solve_numpy(data, z, lam, t, opts, trace)


# ============================================================================ numpy backend
def _views(data: IPMBatch):
    n, p, q = data.n, data.p, data.q
    iu, iv = slice(0, n), slice(n, n + p)
    iw, ir = slice(n + p, n + p + q * n), slice(n + p + q * n, 2 * n + p + q * n)
    return iu, iv, iw, ir


def _constraints(data: IPMBatch, z: np.ndarray):
    """``G (B, m)``, ``J (B, m, nz)`` and the pieces of the Hessian."""
    n, p, q = data.n, data.p, data.q
    iu, iv, iw, ir = _views(data)
    mo, mi, mw = data.mo, len(data.Vi), len(data.gw)
    B, nz, m = z.shape[0], data.nz, data.m
    u, v = z[:, iu], z[:, iv]
    c = data.Ca + (data.CY @ u[:, :, None])[:, :, 0]
    nv = np.sqrt((v * v).sum(axis=1))
    us = v / nv[:, None]
    P = c[:, None, :] + data.Vo                               # (B, mo, p) PSSS vertex positions
    Y1 = P @ data.L                                           # rows (c + V_k)^T L
    g1 = (Y1 @ us[:, :, None])[:, :, 0]
    Lu = us @ data.L.T                                        # (L us)^T
    J = np.zeros((B, m, nz))
    J[:, :mo, iu] = Lu[:, None, :] @ data.CY
    J[:, :mo, iv] = (Y1 - g1[:, :, None] * us[:, None, :]) / nv[:, None, None]
    rho = data.rho
    G2 = (rho * rho - data.c2 - (P * P).sum(axis=2)) / (2 * rho)
    J[:, mo:2 * mo, iu] = -(P @ data.CY) / rho
    Q = z[:, None, ir][:, :, :p] + data.Vi                    # (B, mi, p) PSTS vertex positions
    QL = Q @ data.L
    G3 = (data.c3 - (QL * QL).sum(axis=2)) / (2 * data.d2)
    i3, r0 = 2 * mo, ir.start
    J[:, i3:i3 + mi, r0:r0 + p] = -(Q @ data.D_p) / data.d2
    G4 = np.tile(data.gw, q) - (z[:, iw].reshape(B, q, n) @ data.Gw.T).reshape(B, -1)
    for b in range(q):
        J[:, i3 + mi + b * mw:i3 + mi + (b + 1) * mw, n + p + b * n:n + p + (b + 1) * n] = -data.Gw
    return np.concatenate([g1 - data.c1, G2, G3, G4], axis=1), J, (Y1, us, nv)


def _hessian(data: IPMBatch, lam: np.ndarray, parts, v_prox: float) -> np.ndarray:
    """``Hf - sum_i lam_i hess G_i`` plus the radial and proximal terms of ``v``."""
    Y1, us, nv = parts
    p, mo, mi = data.p, data.mo, len(data.Vi)
    iu, iv, iw, ir = _views(data)
    W = data.Hf.copy()
    l1 = lam[:, :mo]
    l2 = lam[:, mo:2 * mo].sum(axis=1)
    l3 = lam[:, 2 * mo:2 * mo + mi].sum(axis=1)
    CYT = np.transpose(data.CY, (0, 2, 1))
    W[:, iu, iu] += (l2 / data.rho)[:, None, None] * (CYT @ data.CY)              # (5.44)
    r0 = ir.start
    W[:, r0:r0 + p, r0:r0 + p] += (l3 / data.d2)[:, None, None] * data.D_p       # (5.24)
    s1 = l1.sum(axis=1)                                                          # (5.41)
    uu = us[:, :, None] * us[:, None, :]
    Pv = np.eye(p) - uu
    cross = (CYT @ (data.L @ Pv)) * (-s1 / nv)[:, None, None]
    W[:, iu, iv] += cross
    W[:, iv, iu] += np.transpose(cross, (0, 2, 1))
    ybar = (l1[:, None, :] @ Y1)[:, 0, :]
    yu = (ybar * us).sum(axis=1)
    yuT = ybar[:, :, None] * us[:, None, :]
    hvv = -(yuT + np.transpose(yuT, (0, 2, 1))) + yu[:, None, None] * (3 * uu - np.eye(p))
    W[:, iv, iv] -= hvv / (nv * nv)[:, None, None]
    W[:, iv, iv] += (1.0 + np.abs(s1))[:, None, None] * uu + v_prox * Pv
    return W


def _error(data: IPMBatch, opts: dict, grad, rd, rp, t, lam) -> np.ndarray:
    err_d = np.abs(rd).max(axis=1) / (1.0 + np.abs(grad).max(axis=1))
    err_pc = np.maximum(np.abs(rp).max(axis=1), (t * lam).sum(axis=1) / data.m)
    return np.maximum(err_d / opts["dual_tol"], err_pc / opts["tol"])


def _gradient(data: IPMBatch, z):
    return data.gf + (data.Hf @ z[:, :, None])[:, :, 0]


def _merit(data: IPMBatch, z, t, G, mu, nu):
    f = data.f0 + (data.gf * z).sum(axis=1) + 0.5 * (z * (data.Hf @ z[:, :, None])[:, :, 0]).sum(axis=1)
    return f - mu * np.log(t).sum(axis=1) + nu * np.abs(G - t).sum(axis=1)


def _normalise_v(z, iv):
    v = z[:, iv]
    z[:, iv] = v / np.sqrt((v * v).sum(axis=1))[:, None]


def _solve_numpy(data: IPMBatch, z, lam, t, opts: dict, trace: list | None) -> IPMResult:
    tol, tau = opts["tol"], opts["tau"]
    B, m, nz = z.shape[0], data.m, data.nz
    iu, iv, iw, ir = _views(data)
    z = np.array(z, float)
    _normalise_v(z, iv)
    G, J, parts = _constraints(data, z)
    cold = ~np.all(np.isfinite(lam), axis=1) | ~np.all(np.isfinite(t), axis=1)
    t = np.where(cold[:, None], np.maximum(G, opts["primal_push"]), np.maximum(G, opts["warm_push"]))
    lam = np.where(cold[:, None], opts["primal_lam"], np.maximum(lam, opts["warm_push"]))
    done = np.zeros(B, bool)
    iters = np.zeros(B, int)
    eye = np.eye(nz)
    max_iter, backtracks = int(opts["max_iter"]), int(opts["backtracks"])
    for it in range(max_iter + 1):
        grad = _gradient(data, z)
        JT = np.transpose(J, (0, 2, 1))
        rd = grad - (JT @ lam[:, :, None])[:, :, 0]
        rp = G - t
        err = _error(data, opts, grad, rd, rp, t, lam)
        err[~(np.all(np.isfinite(z), axis=1) & np.all(np.isfinite(lam), axis=1))] = np.inf
        done |= (err <= 1.0) | ~np.isfinite(err)
        if trace is not None:
            trace.append(err.copy())
        if done.all() or it == max_iter:
            break
        act = np.flatnonzero(~done)
        iters[act] += 1
        sb = data.subset(act) if len(act) < B else data
        za, ta, la, Ga, Ja, JTa = z[act], t[act], lam[act], G[act], J[act], JT[act]
        rda, rpa = rd[act], rp[act]
        mua = (ta * la).sum(axis=1) / m
        Sig = la / ta
        K = _hessian(sb, la, tuple(a[act] for a in parts), opts["v_prox"]) + JTa @ (Sig[:, :, None] * Ja)
        Kinv = _inverse_pd(K, eye)
        base = -rda - (JTa @ (Sig * rpa)[:, :, None])[:, :, 0]

        def direction(rc):
            dz = (Kinv @ (base - (JTa @ (rc / ta)[:, :, None])[:, :, 0])[:, :, None])[:, :, 0]
            dt = (Ja @ dz[:, :, None])[:, :, 0] + rpa
            return dz, dt, -rc / ta - Sig * dt

        dz, dt, dl = direction(ta * la)                                   # predictor
        ap = _step_to_boundary(ta, dt, 1.0)
        ad = _step_to_boundary(la, dl, 1.0)
        mu_aff = ((ta + ap[:, None] * dt) * (la + ad[:, None] * dl)).sum(axis=1) / m
        sigma = np.clip((mu_aff / np.maximum(mua, 1e-300)) ** 3, 0.0, 1.0)
        mu_t = np.maximum(np.maximum(sigma * mua, np.minimum(0.2 * mua, mua ** 1.5)), 0.1 * tol)
        dz, dt, dl = direction(ta * la + dt * dl - mu_t[:, None])         # corrector
        ap = _step_to_boundary(ta, dt, tau)
        ad = _step_to_boundary(la, dl, tau)
        nu = 2.0 * np.maximum(1.0, np.abs(la + ad[:, None] * dl).max(axis=1))
        phi0 = _merit(sb, za, ta, Ga, mu_t, nu)
        dphi = (grad[act] * dz).sum(axis=1) - mu_t * (dt / ta).sum(axis=1) - nu * np.abs(rpa).sum(axis=1)
        err_a = err[act]
        alpha = ap.copy()
        for k in range(backtracks + 1):
            zn = za + alpha[:, None] * dz
            _normalise_v(zn, iv)
            tn = ta + alpha[:, None] * dt
            ln = la + (ad * alpha / np.maximum(ap, 1e-300))[:, None] * dl
            Gn, Jn, partsn = _constraints(sb, zn)
            phin = _merit(sb, zn, tn, Gn, mu_t, nu)
            ok = (phin <= phi0 + 1e-4 * alpha * np.minimum(dphi, 0.0) + 1e-13 * (1.0 + np.abs(phi0)))
            ok |= ~np.isfinite(phi0)
            grad_n = _gradient(sb, zn)
            rd_n = grad_n - (np.transpose(Jn, (0, 2, 1)) @ ln[:, :, None])[:, :, 0]
            ok |= _error(sb, opts, grad_n, rd_n, Gn - tn, tn, ln) <= 0.9 * err_a
            ok &= np.all(np.isfinite(zn), axis=1)
            if ok.all() or k == backtracks:
                break
            alpha = np.where(ok, alpha, 0.5 * alpha)
        z[act], t[act], lam[act] = zn, tn, ln
        G[act], J[act] = Gn, Jn
        for a, b in zip(parts, partsn):
            a[act] = b
    conv = (err <= opts["acceptable"]) & np.all(np.isfinite(z), axis=1)
    return IPMResult(z, lam, t, err, iters, conv, "numpy")


def _inverse_pd(K: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """Inverses of the symmetric ``K`` (B, n, n) through their Jacobi-scaled matrices; a scaled matrix
    whose Cholesky factorisation fails is shifted (``1e-10``, ``1e-9``, ...) until it succeeds."""
    d = 1.0 / np.sqrt(np.maximum(np.abs(np.einsum("bii->bi", K)), 1e-300))
    Ks = K * d[:, :, None] * d[:, None, :]
    try:
        np.linalg.cholesky(Ks)
    except np.linalg.LinAlgError:
        for b in range(Ks.shape[0]):
            shift = 0.0
            for _ in range(40):
                try:
                    np.linalg.cholesky(Ks[b] + shift * eye)
                    break
                except np.linalg.LinAlgError:
                    shift = 1e-10 if shift == 0.0 else 10.0 * shift
            Ks[b] += shift * eye
    return np.linalg.inv(Ks) * d[:, :, None] * d[:, None, :]


def _step_to_boundary(x: np.ndarray, dx: np.ndarray, tau: float) -> np.ndarray:
    """Largest ``a <= 1`` per row with ``x + a dx >= (1 - tau) x``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(dx < 0, -tau * x / dx, np.inf)
    return np.minimum(1.0, ratio.min(axis=1))


# ============================================================================ C backend
#: The C kernel: the method of the module docstring, one problem after another (dense row-major data).
KERNEL_SOURCE = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
  int n, p, q, mo, mi, mw, nz, m;
  const double *L, *Dp, *Vi, *Gw, *gw;
  double d2, rho, c1, c2, c3;
  const double *Hf, *gf, *CY, *Ca, *Vo;   /* this problem's */
  double f0;
  int *lo, *hi;                           /* the nonzero columns of row j of J: [lo[j], hi[j]) */
} prob_t;

typedef struct {
  double tol, dual_tol, acceptable, tau, warm_push, primal_push, primal_lam, v_prox;
  int backtracks, max_iter;
} opts_t;

/* G (m), J (m x nz, row-major), parts: Y1 (mo x p), us (p), nv */
static void constraints(const prob_t *P, const double *z, double *G, double *J, double *Y1, double *us,
                        double *nv, double *c) {
  int n = P->n, p = P->p, mo = P->mo, mi = P->mi, mw = P->mw, nz = P->nz, q = P->q;
  const double *u = z, *v = z + n, *w = z + n + p, *rN = z + n + p + q * n;
  int i, j, k, b, r0 = n + p + q * n;
  double s = 0.0, rho = P->rho;
  memset(J, 0, sizeof(double) * (size_t)P->m * nz);
  for (i = 0; i < p; ++i) {
    double a = P->Ca[i];
    for (j = 0; j < n; ++j) a += P->CY[i * n + j] * u[j];
    c[i] = a;
  }
  for (i = 0; i < p; ++i) s += v[i] * v[i];
  *nv = sqrt(s);
  for (i = 0; i < p; ++i) us[i] = v[i] / *nv;
  double Lu[8], LuCY[16];
  for (i = 0; i < p; ++i) {
    double a = 0.0;
    for (j = 0; j < p; ++j) a += us[j] * P->L[i * p + j];
    Lu[i] = a;
  }
  for (j = 0; j < n; ++j) {
    double a = 0.0;
    for (i = 0; i < p; ++i) a += Lu[i] * P->CY[i * n + j];
    LuCY[j] = a;
  }
  for (k = 0; k < mo; ++k) {
    double Pk[8], g1 = 0.0, pp = 0.0;
    for (i = 0; i < p; ++i) { Pk[i] = c[i] + P->Vo[k * p + i]; pp += Pk[i] * Pk[i]; }
    for (j = 0; j < p; ++j) {
      double a = 0.0;
      for (i = 0; i < p; ++i) a += Pk[i] * P->L[i * p + j];
      Y1[k * p + j] = a;
      g1 += a * us[j];
    }
    G[k] = g1 - P->c1;
    for (j = 0; j < n; ++j) J[k * nz + j] = LuCY[j];
    for (j = 0; j < p; ++j) J[k * nz + n + j] = (Y1[k * p + j] - g1 * us[j]) / *nv;
    G[mo + k] = (rho * rho - P->c2 - pp) / (2.0 * rho);
    for (j = 0; j < n; ++j) {
      double a = 0.0;
      for (i = 0; i < p; ++i) a += Pk[i] * P->CY[i * n + j];
      J[(mo + k) * nz + j] = -a / rho;
    }
  }
  for (k = 0; k < mi; ++k) {
    double Qk[8], ql = 0.0;
    for (i = 0; i < p; ++i) Qk[i] = rN[i] + P->Vi[k * p + i];
    for (j = 0; j < p; ++j) {
      double a = 0.0, d = 0.0;
      for (i = 0; i < p; ++i) { a += Qk[i] * P->L[i * p + j]; d += Qk[i] * P->Dp[i * p + j]; }
      ql += a * a;
      J[(2 * mo + k) * nz + r0 + j] = -d / P->d2;
    }
    G[2 * mo + k] = (P->c3 - ql) / (2.0 * P->d2);
  }
  for (b = 0; b < q; ++b)
    for (k = 0; k < mw; ++k) {
      int row = 2 * mo + mi + b * mw + k;
      double a = P->gw[k];
      for (j = 0; j < n; ++j) {
        a -= P->Gw[k * n + j] * w[b * n + j];
        J[row * nz + n + p + b * n + j] = -P->Gw[k * n + j];
      }
      G[row] = a;
    }
}

static void hessian(const prob_t *P, const double *lam, const double *Y1, const double *us, double nv,
                    double v_prox, double *W) {
  int n = P->n, p = P->p, mo = P->mo, mi = P->mi, nz = P->nz, q = P->q;
  int i, j, k, a, r0 = n + p + q * n;
  double l2 = 0.0, l3 = 0.0, s1 = 0.0;
  memcpy(W, P->Hf, sizeof(double) * (size_t)nz * nz);
  for (k = 0; k < mo; ++k) { s1 += lam[k]; l2 += lam[mo + k]; }
  for (k = 0; k < mi; ++k) l3 += lam[2 * mo + k];
  for (a = 0; a < n; ++a)
    for (j = 0; j < n; ++j) {
      double s = 0.0;
      for (i = 0; i < p; ++i) s += P->CY[i * n + a] * P->CY[i * n + j];
      W[a * nz + j] += (l2 / P->rho) * s;
    }
  for (i = 0; i < p; ++i)
    for (j = 0; j < p; ++j) W[(r0 + i) * nz + r0 + j] += (l3 / P->d2) * P->Dp[i * p + j];
  double Pv[64], LPv[64], ybar[8], yu = 0.0;
  for (i = 0; i < p; ++i)
    for (j = 0; j < p; ++j) Pv[i * p + j] = (i == j ? 1.0 : 0.0) - us[i] * us[j];
  for (i = 0; i < p; ++i)
    for (j = 0; j < p; ++j) {
      double s = 0.0;
      for (k = 0; k < p; ++k) s += P->L[i * p + k] * Pv[k * p + j];
      LPv[i * p + j] = s;
    }
  for (a = 0; a < n; ++a)
    for (j = 0; j < p; ++j) {
      double s = 0.0;
      for (i = 0; i < p; ++i) s += P->CY[i * n + a] * LPv[i * p + j];
      s *= -s1 / nv;
      W[a * nz + n + j] += s;
      W[(n + j) * nz + a] += s;
    }
  for (j = 0; j < p; ++j) {
    double s = 0.0;
    for (k = 0; k < mo; ++k) s += lam[k] * Y1[k * p + j];
    ybar[j] = s;
    yu += s * us[j];
  }
  for (i = 0; i < p; ++i)
    for (j = 0; j < p; ++j) {
      double uu = us[i] * us[j];
      double h = -(ybar[i] * us[j] + us[i] * ybar[j]) + yu * (3.0 * uu - (i == j ? 1.0 : 0.0));
      W[(n + i) * nz + n + j] += -h / (nv * nv) + (1.0 + fabs(s1)) * uu + v_prox * Pv[i * p + j];
    }
}

static double kkt_error(const prob_t *P, const opts_t *o, const double *z, const double *G, const double *J,
                        const double *t, const double *lam, double *grad, double *rd) {
  int nz = P->nz, m = P->m, i, j;
  double ed = 0.0, eg = 0.0, ep = 0.0, mu = 0.0;
  for (i = 0; i < nz; ++i) {
    double s = P->gf[i];
    for (j = 0; j < nz; ++j) s += P->Hf[i * nz + j] * z[j];
    grad[i] = s;
  }
  for (i = 0; i < nz; ++i) rd[i] = grad[i];
  for (j = 0; j < m; ++j)
    for (i = P->lo[j]; i < P->hi[j]; ++i) rd[i] -= J[j * nz + i] * lam[j];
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

static double merit(const prob_t *P, const double *z, const double *t, const double *G, double mu, double nu) {
  int nz = P->nz, m = P->m, i, j;
  double f = P->f0, bar = 0.0, pen = 0.0;
  for (i = 0; i < nz; ++i) {
    double s = 0.0;
    for (j = 0; j < nz; ++j) s += P->Hf[i * nz + j] * z[j];
    f += P->gf[i] * z[i] + 0.5 * z[i] * s;
  }
  for (j = 0; j < m; ++j) { bar += log(t[j]); pen += fabs(G[j] - t[j]); }
  return f - mu * bar + nu * pen;
}

static double step_to_boundary(const double *x, const double *dx, int m, double tau) {
  double a = 1.0;
  for (int j = 0; j < m; ++j)
    if (dx[j] < 0) { double r = -tau * x[j] / dx[j]; if (r < a) a = r; }
  return a;
}

/* Cholesky of the Jacobi-scaled K in place (lower triangle in R); returns 0, or -1 if it failed */
static int cholesky(double *R, int nz) {
  for (int j = 0; j < nz; ++j) {
    double s = R[j * nz + j];
    for (int k = 0; k < j; ++k) s -= R[j * nz + k] * R[j * nz + k];
    if (!(s > 0.0)) return -1;
    s = sqrt(s);
    R[j * nz + j] = s;
    for (int i = j + 1; i < nz; ++i) {
      double a = R[i * nz + j];
      for (int k = 0; k < j; ++k) a -= R[i * nz + k] * R[j * nz + k];
      R[i * nz + j] = a / s;
    }
  }
  return 0;
}

static void chol_solve(const double *R, const double *d, int nz, const double *rhs, double *x, double *y) {
  for (int i = 0; i < nz; ++i) {
    double s = rhs[i] * d[i];
    for (int k = 0; k < i; ++k) s -= R[i * nz + k] * y[k];
    y[i] = s / R[i * nz + i];
  }
  for (int i = nz - 1; i >= 0; --i) {
    double s = y[i];
    for (int k = i + 1; k < nz; ++k) s -= R[k * nz + i] * x[k];
    x[i] = s / R[i * nz + i];
  }
  for (int i = 0; i < nz; ++i) x[i] *= d[i];
}

static void normalise_v(double *z, int n, int p) {
  double s = 0.0;
  for (int i = 0; i < p; ++i) s += z[n + i] * z[n + i];
  s = sqrt(s);
  for (int i = 0; i < p; ++i) z[n + i] /= s;
}

static int finite_all(const double *x, int k) {
  for (int i = 0; i < k; ++i) if (!isfinite(x[i])) return 0;
  return 1;
}

static void direction(const prob_t *P, const double *J, const double *K, const double *d, const double *base,
                      const double *t, const double *Sig, const double *rp, const double *rc,
                      double *rhs, double *y, double *dz, double *dt, double *dl) {
  int nz = P->nz, m = P->m, i, j;
  for (i = 0; i < nz; ++i) rhs[i] = base[i];
  for (j = 0; j < m; ++j) {
    double a = rc[j] / t[j];
    for (i = P->lo[j]; i < P->hi[j]; ++i) rhs[i] -= J[j * nz + i] * a;
  }
  chol_solve(K, d, nz, rhs, dz, y);
  for (j = 0; j < m; ++j) {
    double s = rp[j];
    for (i = P->lo[j]; i < P->hi[j]; ++i) s += J[j * nz + i] * dz[i];
    dt[j] = s;
    dl[j] = -rc[j] / t[j] - Sig[j] * s;
  }
}

/* one problem: z (nz), lam, t (m) in/out; returns the iterations, *err_out the final normalised error */
static int solve_one(const prob_t *P, const opts_t *o, double *z, double *lam, double *t, double *err_out,
                     double *wk) {
  int nz = P->nz, m = P->m, n = P->n, p = P->p, mo = P->mo;
  size_t mz = (size_t)m * nz, zz = (size_t)nz * nz;
  double *G = wk, *J = G + m, *Y1 = J + mz, *us = Y1 + mo * p, *c = us + p;
  double *Gn = c + p, *Jn = Gn + m, *Y1n = Jn + mz, *usn = Y1n + mo * p, *cn = usn + p;
  double *grad = cn + p, *rd = grad + nz, *rp = rd + nz, *K = rp + m, *Ks = K + zz, *d = Ks + zz;
  double *base = d + nz, *rhs = base + nz, *dz = rhs + nz, *dt = dz + nz, *dl = dt + m, *y = dl + m;
  double *zn = y + nz, *tn = zn + nz, *ln = tn + m, *gradn = ln + m, *rdn = gradn + nz, *Sig = rdn + nz;
  double *rc = Sig + m;
  double nv, nvn, err = INFINITY;
  int i, j, k, it, iters = 0, cold = !(finite_all(lam, m) && finite_all(t, m));
  normalise_v(z, n, p);
  constraints(P, z, G, J, Y1, us, &nv, c);
  for (j = 0; j < m; ++j) {
    if (cold) { t[j] = G[j] > o->primal_push ? G[j] : o->primal_push; lam[j] = o->primal_lam; }
    else { t[j] = G[j] > o->warm_push ? G[j] : o->warm_push; if (lam[j] < o->warm_push) lam[j] = o->warm_push; }
  }
  for (it = 0; it <= o->max_iter; ++it) {
    err = (finite_all(z, nz) && finite_all(lam, m)) ? kkt_error(P, o, z, G, J, t, lam, grad, rd) : INFINITY;
    if (err <= 1.0 || !isfinite(err) || it == o->max_iter) break;
    ++iters;
    double mu = 0.0;
    for (j = 0; j < m; ++j) { rp[j] = G[j] - t[j]; Sig[j] = lam[j] / t[j]; mu += t[j] * lam[j]; }
    mu /= m;
    /* condensed matrix, Jacobi scaling, Cholesky (shifted on failure) */
    hessian(P, lam, Y1, us, nv, o->v_prox, K);
    for (j = 0; j < m; ++j) {
      const double *Jj = J + (size_t)j * nz;
      int a0 = P->lo[j], a1 = P->hi[j];
      for (i = a0; i < a1; ++i) {
        double a = Sig[j] * Jj[i];
        if (a == 0.0) continue;
        for (k = a0; k < a1; ++k) K[i * nz + k] += a * Jj[k];
      }
    }
    for (i = 0; i < nz; ++i) { double a = fabs(K[i * nz + i]); d[i] = 1.0 / sqrt(a > 1e-300 ? a : 1e-300); }
    for (i = 0; i < nz; ++i)
      for (k = 0; k < nz; ++k) K[i * nz + k] *= d[i] * d[k];
    {
      double shift = 0.0;
      for (int tries = 0; tries < 40; ++tries) {
        memcpy(Ks, K, sizeof(double) * zz);
        for (i = 0; i < nz; ++i) Ks[i * nz + i] += shift;
        if (cholesky(Ks, nz) == 0) break;
        shift = shift == 0.0 ? 1e-10 : 10.0 * shift;
      }
    }
    for (i = 0; i < nz; ++i) base[i] = -rd[i];
    for (j = 0; j < m; ++j) {
      double a = Sig[j] * rp[j];
      for (i = P->lo[j]; i < P->hi[j]; ++i) base[i] -= J[j * nz + i] * a;
    }
    /* predictor */
    for (j = 0; j < m; ++j) rc[j] = t[j] * lam[j];
    direction(P, J, Ks, d, base, t, Sig, rp, rc, rhs, y, dz, dt, dl);
    double ap = step_to_boundary(t, dt, m, 1.0), ad = step_to_boundary(lam, dl, m, 1.0), mu_aff = 0.0;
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
    direction(P, J, Ks, d, base, t, Sig, rp, rc, rhs, y, dz, dt, dl);
    ap = step_to_boundary(t, dt, m, o->tau);
    ad = step_to_boundary(lam, dl, m, o->tau);
    double nu = 1.0;
    for (j = 0; j < m; ++j) { double a = fabs(lam[j] + ad * dl[j]); if (a > nu) nu = a; }
    nu *= 2.0;
    double phi0 = merit(P, z, t, G, mu_t, nu), dphi = 0.0;
    for (i = 0; i < nz; ++i) dphi += grad[i] * dz[i];
    for (j = 0; j < m; ++j) dphi -= mu_t * dt[j] / t[j] + nu * fabs(rp[j]);
    double alpha = ap;
    for (k = 0; k <= o->backtracks; ++k) {
      double scale = ad * alpha / (ap > 1e-300 ? ap : 1e-300);
      for (i = 0; i < nz; ++i) zn[i] = z[i] + alpha * dz[i];
      normalise_v(zn, n, p);
      for (j = 0; j < m; ++j) { tn[j] = t[j] + alpha * dt[j]; ln[j] = lam[j] + scale * dl[j]; }
      constraints(P, zn, Gn, Jn, Y1n, usn, &nvn, cn);
      double phin = merit(P, zn, tn, Gn, mu_t, nu);
      int ok = phin <= phi0 + 1e-4 * alpha * (dphi < 0.0 ? dphi : 0.0) + 1e-13 * (1.0 + fabs(phi0));
      ok = ok || !isfinite(phi0);
      ok = ok || kkt_error(P, o, zn, Gn, Jn, tn, ln, gradn, rdn) <= 0.9 * err;
      ok = ok && finite_all(zn, nz);
      if (ok || k == o->backtracks) break;
      alpha *= 0.5;
    }
    /* take the step (swap the evaluation buffers) */
    memcpy(z, zn, sizeof(double) * nz);
    memcpy(t, tn, sizeof(double) * m);
    memcpy(lam, ln, sizeof(double) * m);
    memcpy(G, Gn, sizeof(double) * m);
    memcpy(J, Jn, sizeof(double) * mz);
    memcpy(Y1, Y1n, sizeof(double) * mo * p);
    memcpy(us, usn, sizeof(double) * p);
    nv = nvn;
  }
  *err_out = err;
  return iters;
}

static size_t work_size(int nz, int m, int mo, int p) {
  size_t mz = (size_t)m * nz, zz = (size_t)nz * nz;
  return 2 * (m + mz + (size_t)mo * p + 2 * (size_t)p) + 2 * zz + 12 * (size_t)nz + 10 * (size_t)m + mz + 16;
}

/* the batch: dims = n, p, q, mo, mi, mw, B; opts as _OPTION_ORDER; glob = d2, rho, c1, c2, c3 */
int fpm_solve(const int *dims, const double *opt, const double *glob, const double *L, const double *Dp,
              const double *Vi, const double *Gw, const double *gw, const double *Hf, const double *gf,
              const double *f0, const double *CY, const double *Ca, const double *Vo,
              double *z, double *lam, double *t, int *iters, double *err) {
  prob_t P;
  opts_t o;
  int B = dims[6], b;
  P.n = dims[0]; P.p = dims[1]; P.q = dims[2]; P.mo = dims[3]; P.mi = dims[4]; P.mw = dims[5];
  if (P.p > 8 || P.n > 16) return -2;
  P.nz = 2 * P.n + P.p + P.q * P.n;
  P.m = 2 * P.mo + P.mi + P.q * P.mw;
  P.L = L; P.Dp = Dp; P.Vi = Vi; P.Gw = Gw; P.gw = gw;
  P.d2 = glob[0]; P.rho = glob[1]; P.c1 = glob[2]; P.c2 = glob[3]; P.c3 = glob[4];
  o.tol = opt[0]; o.dual_tol = opt[1]; o.acceptable = opt[2]; o.tau = opt[3]; o.warm_push = opt[4];
  o.primal_push = opt[5]; o.primal_lam = opt[6]; o.backtracks = (int)opt[7]; o.v_prox = opt[8];
  o.max_iter = (int)opt[9];
  double *wk = (double *)malloc(sizeof(double) * work_size(P.nz, P.m, P.mo, P.p));
  int *ranges = (int *)malloc(sizeof(int) * 2 * (size_t)P.m);
  if (!wk || !ranges) { free(wk); free(ranges); return -1; }
  P.lo = ranges;
  P.hi = ranges + P.m;
  {
    int j, r0 = P.n + P.p + P.q * P.n;
    for (j = 0; j < P.mo; ++j) { P.lo[j] = 0; P.hi[j] = P.n + P.p; }                 /* (5.41): u, v */
    for (j = P.mo; j < 2 * P.mo; ++j) { P.lo[j] = 0; P.hi[j] = P.n; }                /* (5.44): u */
    for (j = 2 * P.mo; j < 2 * P.mo + P.mi; ++j) { P.lo[j] = r0; P.hi[j] = r0 + P.p; } /* (5.24): r_N,p */
    for (j = 0; j < P.q * P.mw; ++j) {                                                 /* W: its block */
      int b = j / P.mw;
      P.lo[2 * P.mo + P.mi + j] = P.n + P.p + b * P.n;
      P.hi[2 * P.mo + P.mi + j] = P.n + P.p + (b + 1) * P.n;
    }
  }
  for (b = 0; b < B; ++b) {
    P.Hf = Hf + (size_t)b * P.nz * P.nz;
    P.gf = gf + (size_t)b * P.nz;
    P.f0 = f0[b];
    P.CY = CY + (size_t)b * P.p * P.n;
    P.Ca = Ca + (size_t)b * P.p;
    P.Vo = Vo + (size_t)b * P.mo * P.p;
    iters[b] = solve_one(&P, &o, z + (size_t)b * P.nz, lam + (size_t)b * P.m, t + (size_t)b * P.m,
                         err + b, wk);
  }
  free(wk);
  free(ranges);
  return 0;
}
"""


_KERNEL_LOCK = threading.Lock()
_KERNEL: dict = {}


def _kernel():
    """The compiled kernel (``ctypes``), built once per machine; None without a working compiler."""
    with _KERNEL_LOCK:
        if "lib" in _KERNEL:
            return _KERNEL["lib"]
        lib = None
        info = codegen.build_shared_library(KERNEL_SOURCE, "twostage_fast_pmpc", flags=("-O2", "-fPIC", "-shared"),
                                            warn=False)
        if info is not None:
            try:
                lib = ctypes.CDLL(str(info.path))
                P = ctypes.c_void_p
                lib.fpm_solve.restype = ctypes.c_int
                lib.fpm_solve.argtypes = [P] * 19
            except OSError:
                lib = None
        _KERNEL["lib"] = lib
        return lib


def compiled_available() -> bool:
    """Whether the C kernel builds and loads on this machine (building it on the first call).

    Returns
    -------
    bool
    """
    return _kernel() is not None


def _c(a, dtype=np.float64):
    return np.ascontiguousarray(a, dtype=dtype)


def _solve_c(lib, data: IPMBatch, z, lam, t, opts: dict) -> IPMResult:
    B = data.B
    dims = _c([data.n, data.p, data.q, data.mo, len(data.Vi), len(data.gw), B], np.intc)
    opt = _c([float(opts[k]) for k in _OPTION_ORDER])
    glob = _c([data.d2, data.rho, data.c1, data.c2, data.c3])
    z = np.array(z, dtype=np.float64, order="C", copy=True)
    lam = np.array(lam, dtype=np.float64, order="C", copy=True)
    t = np.array(t, dtype=np.float64, order="C", copy=True)
    iters = np.zeros(B, np.intc)
    err = np.zeros(B)
    arrays = [dims, opt, glob, _c(data.L), _c(data.D_p), _c(data.Vi), _c(data.Gw), _c(data.gw), _c(data.Hf),
              _c(data.gf), _c(data.f0), _c(data.CY), _c(data.Ca), _c(data.Vo), z, lam, t, iters, err]
    code = lib.fpm_solve(*[a.ctypes.data for a in arrays])
    if code != 0:
        raise MemoryError(f"fast (P-MPC) kernel returned {code}")
    conv = (err <= opts["acceptable"]) & np.all(np.isfinite(z), axis=1)
    return IPMResult(z, lam, t, err, iters.astype(int), conv, "c")
