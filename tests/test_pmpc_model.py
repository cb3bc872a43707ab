"""The one definition of (P-MPC(Ns)) (twostage.denied.pmpc_model): generated derivatives against finite
differences, the reduced rows against the definition in the IPOPT layout, and the batched check."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from twostage.config.denied_area import build_denied_area
from twostage.denied.examples import thesis_example
from twostage.denied.fast_pmpc import FastPMPCSolver
from twostage.denied.pmpc_model import bounds, definition

_OFFCENTRE = {
    "problem": "denied_area",
    "dynamics": {"A": [[-0.2, 0, 0, 0], [0, -0.2, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0]],
                 "B": [[1, 0], [0, 1], [0, 0], [0, 0]], "Ts": 0.1},
    "position": [2, 3],
    "weights": {"Q": 1, "R": 1},
    "areas": {"area": {"radius": 4, "center": [1.0, -0.5], "shape": [[1.2, 0.1], [0.1, 0.9]]},
              "target": {"radius": 1.2, "center": [1.5, -0.5], "shape": [[1.5, 0], [0, 1]]}},
    "x0": [2, -5, 11, -0.5],
    "perturbation": {"G": [[1, 0, 0, 0], [-1, 0, 0, 0], [0, 1, 0, 0], [0, -1, 0, 0], [0, 0, 1, 0], [0, 0, -1, 0],
                           [0, 0, 0, 1], [0, 0, 0, -1], [1, 1, 1, 1]],
                     "g": [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.2]},
    "controller": {"type": "robust_mpc", "Ns_max": 8, "inner_steps": 3},
}


@pytest.fixture(scope="module", params=["thesis", "offcentre"])
def solver(request):
    if request.param == "thesis":
        pr = thesis_example(Ns_max=8, inner_steps=3)
    else:
        pr, _ = build_denied_area(_OFFCENTRE)
    return FastPMPCSolver(pr)


def _point(S, rng, h):
    """A batch parameter vector of horizon h at a state near x0 and a random reduced point."""
    x = np.asarray(S.pr.x0, float) + 0.1 * rng.standard_normal(S.pr.n)
    H = S._horizon(h)
    par = S._batch_params([H], x)[0]
    z = rng.standard_normal(S.nz)
    z[S.iv] /= np.linalg.norm(z[S.iv])
    return x, H, par, z


def test_generated_derivatives_match_finite_differences(solver):
    S = solver
    mdl = S.model.model
    rng = np.random.default_rng(0)
    for h in (S.pr.horizons[0], S.pr.horizons[-1]):
        _, _, par, z = _point(S, rng, h)
        f, grad, g, JT = (np.array(a, float).squeeze() for a in mdl.f_eval(z, par))
        J = np.array(JT).T.reshape(mdl.m, mdl.nz)
        eps = 1e-6
        Jfd = np.zeros_like(J)
        gfd = np.zeros(mdl.nz)
        lam = rng.uniform(0.1, 1.0, mdl.m)
        Wfd = np.zeros((mdl.nz, mdl.nz))

        def lag_grad(zz):
            _, gr, _, jt = mdl.f_eval(zz, par)
            return np.array(gr).ravel() - np.array(jt) @ lam

        for i in range(mdl.nz):
            e = np.zeros(mdl.nz)
            e[i] = eps
            fp, _, gp, _ = mdl.f_eval(z + e, par)
            fm, _, gm, _ = mdl.f_eval(z - e, par)
            gfd[i] = (float(fp) - float(fm)) / (2 * eps)
            Jfd[:, i] = (np.array(gp).ravel() - np.array(gm).ravel()) / (2 * eps)
            Wfd[:, i] = (lag_grad(z + e) - lag_grad(z - e)) / (2 * eps)
        assert np.allclose(grad, gfd, rtol=1e-6, atol=1e-6 * (1 + np.abs(grad).max()))
        assert np.allclose(J, Jfd, rtol=1e-6, atol=1e-6 * (1 + np.abs(J).max()))
        W = mdl.hessian(z, par, lam)
        v = z[S.iv] / np.linalg.norm(z[S.iv])                     # minus the curvature term along v
        W[S.iv, S.iv] -= (1 + abs(lam[:S.mo].sum())) * np.outer(v, v)
        assert np.allclose(W, Wfd, rtol=1e-5, atol=1e-5 * (1 + np.abs(W).max()))


def test_reduced_rows_are_the_definition_in_the_ipopt_layout(solver):
    """Every reduced row is (definition row - lower bound) / scale at the point r = a + Y u, r_s = c1 + d1 L^-T v/|v|,
    r0 = r + M w, evaluated numerically through the same definition."""
    S = solver
    pr = S.pr
    rng = np.random.default_rng(1)
    for h in pr.horizons[:3]:
        x, H, par, z = _point(S, rng, h)
        out = S.model.model.f_eval(z, par)
        f, g = float(out[0]), np.array(out[2]).ravel()
        Hq = par[S.model.par.slices["Hf"]].reshape(S.nz, S.nz)          # the quad term of NLPModel
        Lq = par[S.model.par.slices["Lf"]].reshape(S.nz, pr.n).T          # the lsq term (column-major)
        f += 0.5 * z @ Hq @ z + 0.5 * np.sum((Lq @ z) ** 2)
        sols, viol, value = S._check([H], x, z[None, :])
        r, s, r0, rN, wq = (sols[k][0] for k in ("r", "s", "r0", "rN", "wq"))
        q = S.q
        rows = definition(pr, r=ca.DM(r), s=ca.DM(s), r0=ca.DM(r0), rN=ca.DM(rN), w=ca.DM(wq), x=ca.DM(x),
                          Xi1=ca.DM(H.X1), Xi2=ca.DM(H.X2), Xi3=ca.DM(H.X3), Vo=ca.DM(H.Vo),
                          Vi=ca.DM(np.asarray(pr.inner_vertices, float)), M=ca.DM(H.Mq) if q else None, q=q,
                          W=pr.W.H)
        G = {k: np.array([float(e) for e in v]) for k, v in rows.groups.items()}
        lo = bounds(pr)
        rho = np.linalg.norm(pr.positions(x) - pr.area.center)
        want = np.concatenate([(G["sep"] - lo["sep"][0]) / pr.d1, (G["ball"] - lo["ball"][0]) / (2 * rho),
                               (G["psts"] - lo["psts"][0]) / (2 * pr.d2), -G["W"]])
        assert np.allclose(g, want, rtol=1e-12, atol=1e-10)
        assert abs(G["sphere"][0]) < 1e-10 and np.abs(G["memb"]).max() < 1e-10     # by construction
        pad = 0.5 * (H.umask @ (z[S.iu] ** 2)) + 0.5 * sum(
            H.wmask[b] * np.sum(wq[b * pr.n:(b + 1) * pr.n] ** 2) for b in range(q))
        assert f == pytest.approx(float(rows.f) + pad, rel=1e-12)
        assert value[0] == pytest.approx(S.objective(h, x, dict(r=r, s=s, r0=r0, rN=rN)), rel=1e-12)


def test_batched_check_agrees_with_the_solver_violation(solver):
    """The check from the definition and PMPCSolver.violation (the problem's residuals in distance units) agree
    on accepting points: both zero at a fast answer, both positive at a perturbed one."""
    S = solver
    pr = S.pr
    x = np.asarray(pr.x0, float)
    res = S.solve(pr.horizons[0], x, Ns=pr.horizons[0])
    assert res.feasible
    H = S._horizon(res.h)
    z = S._reduce(H, x, res.z)
    _, viol, _ = S._check([H], x, z[None, :])
    assert viol[0] <= pr.feas_tol
    sol = S.unpack(res.h, res.z)
    assert S.violation(res.h, x, sol) <= pr.feas_tol
    bad = z.copy()
    bad[S.ir] += 5.0                                         # r_N far out of the target: (5.24) violated
    _, viol_bad, _ = S._check([H], x, bad[None, :])
    assert viol_bad[0] > 0.5
