"""The C backend of :mod:`twostage.denied.fast_ipm`: the interior-point kernel, its build and its call.

:data:`KERNEL_SOURCE` is compiled once per machine with the system C compiler
(:func:`twostage.codegen.build_shared_library`, cached by a hash of the source, compiler and flags) and
called through ``ctypes`` (:func:`solve_c`); every problem of a batch runs its own loop in C.  The work
arrays are variable-length (C99), so no state or position dimension is too large for it.

Loud builds: a compiler that exists but fails on the kernel gives a :class:`KernelWarning` with the
compiler's first error line (:func:`kernel_status` keeps it); every array handed to the kernel is
shape-checked against the batch's dimensions (a ``ValueError`` naming the array), and a non-zero return
of the kernel is a :class:`KernelWarning` and the numpy backend, never a ``MemoryError``.
"""
from __future__ import annotations

import ctypes
import threading
import warnings

import numpy as np

from twostage import codegen

__all__ = ["KERNEL_SOURCE", "KERNEL_FLAGS", "KernelWarning", "compiled_available", "kernel_status", "solve_c"]

#: The C kernel: the method of :mod:`twostage.denied.fast_ipm`, one problem after another (dense row-major data).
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
  double Lu[p], LuCY[n];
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
    double Pk[p], g1 = 0.0, pp = 0.0;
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
    double Qk[p], ql = 0.0;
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
  double Pv[p * p], LPv[p * p], ybar[p], yu = 0.0;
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
  if (P.p < 1 || P.n < 1 || P.q < 0 || P.mo < 1 || P.mi < 1 || P.mw < 0 || B < 0) return -2;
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
#: Flags of the kernel's build (``-std=c99``: the work arrays are variable-length, no size limit on n or p).
KERNEL_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared")


class KernelWarning(codegen.CodegenWarning):
    """The compiled kernel is unavailable (compile error) or refused a batch: the numpy backend answers."""


def _first_error_line(cc: str) -> str:
    """The compiler's first error line for :data:`KERNEL_SOURCE` (compiled again, in a scratch directory)."""
    import subprocess
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "twostage_fast_pmpc.c"
        src.write_text(KERNEL_SOURCE)
        try:
            proc = subprocess.run([cc, *KERNEL_FLAGS, str(src), "-o", str(Path(tmp) / "k.so"), "-lm"],
                                  capture_output=True, text=True, timeout=300)
        except (OSError, subprocess.SubprocessError) as exc:
            return str(exc)
    lines = [ln.strip() for ln in (proc.stderr or "").splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error" in ln.lower()]
    line = (errors or lines or [f"exit status {proc.returncode}"])[0]
    return line.replace(tmp, "")


def _kernel():
    """The compiled kernel (``ctypes``), built once per machine; None without a working compiler.

    A compiler that exists but fails on the kernel is loud: a :class:`KernelWarning` with the
    compiler's first error line (once per process); :func:`kernel_status` says what happened.
    """
    with _KERNEL_LOCK:
        if "lib" in _KERNEL:
            return _KERNEL["lib"]
        lib, status = None, "c"
        cc = codegen.find_compiler()
        info = codegen.build_shared_library(KERNEL_SOURCE, "twostage_fast_pmpc", flags=KERNEL_FLAGS, warn=False,
                                            libraries=())
        if info is None:
            if cc is None:
                status = "no C compiler"
            else:
                status = f"compile error: {_first_error_line(cc)}"
                warnings.warn(f"fast (P-MPC) kernel: {status}; using the numpy backend (slower)", KernelWarning,
                              stacklevel=3)
        else:
            try:
                lib = ctypes.CDLL(str(info.path))
                P = ctypes.c_void_p
                lib.fpm_solve.restype = ctypes.c_int
                lib.fpm_solve.argtypes = [P] * 19
            except (OSError, AttributeError) as exc:
                lib = None
                status = f"load error: {exc}"
                warnings.warn(f"fast (P-MPC) kernel: {status}; using the numpy backend (slower)", KernelWarning,
                              stacklevel=3)
        _KERNEL["lib"] = lib
        _KERNEL["status"] = status
        return lib


def compiled_available() -> bool:
    """Whether the C kernel builds and loads on this machine (building it on the first call).

    Returns
    -------
    bool
    """
    return _kernel() is not None


def kernel_status() -> str:
    """``"c"`` (the kernel is loaded), ``"no C compiler"``, ``"compile error: <first line>"`` or
    ``"load error: .."`` (building it on the first call).

    Returns
    -------
    str
    """
    _kernel()
    return _KERNEL["status"]


def _c(a, shape, name, dtype=np.float64):
    """``a`` as a C-contiguous array of exactly ``shape`` (else a ValueError naming ``name``)."""
    out = np.ascontiguousarray(a, dtype=dtype)
    if out.shape != tuple(shape):
        raise ValueError(f"fast (P-MPC) kernel: {name} has shape {out.shape}, expected {tuple(shape)}")
    return out


def solve_c(data, z, lam, t, opt) -> tuple | None:
    """The C kernel on the batch ``data`` (:class:`twostage.denied.fast_ipm.IPMBatch`) with the option
    vector ``opt`` (the order of ``fast_ipm``); every array is shape-checked against the batch's dimensions.

    Returns
    -------
    tuple or None
        ``(z, lam, t, iterations, error)``; None without a kernel or when it refuses the batch (non-zero
        return, a :class:`KernelWarning`; the caller uses numpy).
    """
    lib = _kernel()
    if lib is None:
        return None
    B, n, p, q, nz, m = data.B, data.n, data.p, data.q, data.nz, data.m
    mo, mi, mw = data.mo, len(data.Vi), len(data.gw)
    dims = _c([n, p, q, mo, mi, mw, B], (7,), "dims", np.intc)
    opt = _c(opt, (10,), "opts")
    glob = _c([data.d2, data.rho, data.c1, data.c2, data.c3], (5,), "glob")
    z = np.array(_c(z, (B, nz), "z"), copy=True)
    lam = np.array(_c(lam, (B, m), "lam"), copy=True)
    t = np.array(_c(t, (B, m), "t"), copy=True)
    iters = np.zeros(B, np.intc)
    err = np.zeros(B)
    arrays = [dims, opt, glob, _c(data.L, (p, p), "L"), _c(data.D_p, (p, p), "D_p"), _c(data.Vi, (mi, p), "Vi"),
              _c(data.Gw, (mw, n), "Gw"), _c(data.gw, (mw,), "gw"), _c(data.Hf, (B, nz, nz), "Hf"),
              _c(data.gf, (B, nz), "gf"), _c(data.f0, (B,), "f0"), _c(data.CY, (B, p, n), "CY"),
              _c(data.Ca, (B, p), "Ca"), _c(data.Vo, (B, mo, p), "Vo"), z, lam, t, iters, err]
    code = lib.fpm_solve(*[a.ctypes.data for a in arrays])
    if code != 0:
        warnings.warn(f"fast (P-MPC) kernel returned {code} (n = {n}, p = {p}, B = {B}); using the numpy backend",
                      KernelWarning, stacklevel=3)
        return None
    return z, lam, t, iters.astype(int), err
