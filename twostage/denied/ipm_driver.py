"""The generic interior point's method, written once, in C (:data:`DRIVER_SOURCE`): compiled together with the
CasADi-generated functions of one problem structure by :class:`twostage.denied.ipm.GeneratedIPM`, which
documents the method (its numpy reference ``GeneratedIPM._one`` mirrors this code line by line)."""

__all__ = ["DRIVER_SOURCE"]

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
  double *S, *dg, *idg, *C, *FR, *FD, *FDi, *M, *tk, *tk2;
  const double *d;                      /* the Jacobi scaling */
  int k;
} ipm_fac_t;

static int ipm_factor(ipm_fac_t *S, const double *K, const double *F, int nz, double shift) {
  int a, b, r, c, k = S->k, nr = IPM_NR, nd = IPM_ND;
  const double *d = S->d;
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
  double *tk = Mk + (size_t)P->k * nz;
  double *rps = tk + 2 * (size_t)P->k, *bs = rps + m, *dzs = bs + nz, *dts = dzs + nz, *dls = dts + m;
  double *jt = dls + m, *sjt = jt + mz;
  ipm_fac_t S = {Ks, dg, idg, Ck, FR, FD, FDi, Mk, tk, tk + P->k, d, P->k};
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
    /* + J^T Sig J, by groups of consecutive rows with the same columns (ipm_grp_ptr): each group's block
       from column-major copies of its J and Sig J, added once */
    for (int gq = 0; gq < IPM_NGRP; ++gq) {
      int j0 = ipm_grp_ptr[gq], j1 = ipm_grp_ptr[gq + 1], ng = j1 - j0, c0 = P->rp[j0];
      int nc = P->rp[j0 + 1] - c0, b, q;
      const int *cols = P->ci + c0;
      for (j = j0; j < j1; ++j)
        for (a = 0; a < nc; ++a) {
          double v = J[P->rp[j] + a];
          jt[a * ng + (j - j0)] = v;
          sjt[a * ng + (j - j0)] = Sig[j] * v;
        }
      for (a = 0; a < nc; ++a)
        for (b = 0; b <= a; ++b) {
          const double *x1 = sjt + (size_t)a * ng, *x2 = jt + (size_t)b * ng;
          double v = 0.0;
          for (q = 0; q < ng; ++q) v += x1[q] * x2[q];
          K[cols[a] * nz + cols[b]] += v;
          if (a != b) K[cols[b] * nz + cols[a]] += v;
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
  double *wk = (double *)malloc(sizeof(double) * (4 * mz + 2 * zz + 20 * (size_t)nz + 15 * (size_t)m + 4 * kz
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
