"""The generic interior-point method (twostage.denied.ipm) on its own, against independent solvers.

Convex QCQPs against Clarabel (cvxpy), nonconvex instances against IPOPT from the same start, the C
build of generated code against the numpy reference (same iterations), the generated source compiled
with -Wall -Werror, shape checks.
"""
from __future__ import annotations

import subprocess

import casadi as ca
import numpy as np
import pytest

from twostage import codegen
from twostage.denied.ipm import GeneratedIPM, NLPModel, ipm_options
from twostage.errors import ConfigError

NZ, MQ, ML = 5, 3, 4


def _qcqp_model(quad: bool = False):
    z = ca.SX.sym("z", NZ)
    p = ca.SX.sym("p", NZ * NZ + NZ + MQ * (NZ * NZ + NZ) + MQ + ML * NZ + ML)
    i = 0

    def take(k):
        nonlocal i
        out = p[i:i + k]
        i += k
        return out

    Q = ca.reshape(take(NZ * NZ), NZ, NZ)
    c = take(NZ)
    quads = [(ca.reshape(take(NZ * NZ), NZ, NZ), take(NZ)) for _ in range(MQ)]
    r = take(MQ)
    L = ca.reshape(take(ML * NZ), ML, NZ)
    l_ = take(ML)
    f = ca.dot(c, z) if quad else 0.5 * ca.mtimes([z.T, Q, z]) + ca.dot(c, z)
    rows = [r[k] - ca.mtimes([z.T, A, z]) - ca.dot(b, z) for k, (A, b) in enumerate(quads)]
    rows += list(ca.vertsplit(l_ - ca.mtimes(L, z)))
    # quad: the cost's z^T Q z / 2 evaluated by the method from p[0 : NZ^2] (Q is symmetric)
    return NLPModel(z, p, f, ca.vertcat(*rows), quad=0 if quad else None,
                    name="test_ipm_qcqp_quad" if quad else "test_ipm_qcqp")


def _qcqp_instances(B, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(B):
        M = rng.standard_normal((NZ, NZ))
        Q = M @ M.T + 0.1 * np.eye(NZ)
        c = rng.standard_normal(NZ)
        quads = []
        for _ in range(MQ):
            M = rng.standard_normal((NZ, NZ))
            quads.append((M @ M.T / NZ, rng.standard_normal(NZ)))
        r = rng.uniform(0.5, 2.0, MQ)
        L = rng.standard_normal((ML, NZ))
        l_ = rng.uniform(0.1, 1.0, ML)
        vec = np.concatenate([Q.T.ravel(), c] + [a for A, b in quads for a in (A.T.ravel(), b)]
                             + [r, L.T.ravel(), l_])
        out.append((vec, Q, c, quads, r, L, l_))
    return out


def _clarabel(Q, c, quads, r, L, l_):
    import cvxpy as cp
    x = cp.Variable(NZ)
    cons = [cp.quad_form(x, A) + b @ x <= rk for (A, b), rk in zip(quads, r)] + [L @ x <= l_]
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, Q) + c @ x), cons)
    prob.solve(solver="CLARABEL")
    return prob.value


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_convex_qcqps_match_clarabel(backend):
    mdl = _qcqp_model()
    inst = _qcqp_instances(12)
    P = np.array([i[0] for i in inst])
    out = GeneratedIPM(mdl, backend=backend).solve(P, np.zeros((len(P), NZ)), opts={"max_iter": 60})
    assert out.converged.all()
    for b, (vec, Q, c, quads, r, L, l_) in enumerate(inst):
        zb = out.z[b]
        value = 0.5 * zb @ Q @ zb + c @ zb
        ref = _clarabel(Q, c, quads, r, L, l_)
        assert value == pytest.approx(ref, rel=1e-6, abs=1e-7)
        g = np.array(mdl.f_eval(zb, vec)[2]).ravel()
        assert g.min() >= -1e-8                                   # feasible


def test_c_build_equals_numpy_reference():
    solver = GeneratedIPM(_qcqp_model(), backend="auto")
    if codegen.find_compiler() is None:
        pytest.skip("no C compiler")
    assert solver.backend_name == "c", solver.status              # a compiler exists: the build must work
    P = np.array([i[0] for i in _qcqp_instances(6, seed=3)])
    a = solver.solve(P, np.zeros((6, NZ)), opts={"max_iter": 60})
    b = GeneratedIPM(solver.model, backend="numpy").solve(P, np.zeros((6, NZ)), opts={"max_iter": 60})
    assert np.array_equal(a.iterations, b.iterations)
    assert np.allclose(a.z, b.z, atol=1e-9)


def _nonconvex_model():
    """min |z - a|^2 + 0.1 z_0  s.t.  |z - c|^2 >= rad^2 (outside a ball), -2 <= z <= 2."""
    z = ca.SX.sym("z", 3)
    p = ca.SX.sym("p", 7)
    a, c, rad = p[:3], p[3:6], p[6]
    f = ca.sumsqr(z - a) + 0.1 * z[0]
    g = ca.vertcat(ca.sumsqr(z - c) - rad ** 2, 2 - z, z + 2)
    return z, p, f, g


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nonconvex_matches_ipopt_from_the_same_start(seed):
    z, p, f, g = _nonconvex_model()
    mdl = NLPModel(z, p, f, g, name="test_ipm_nonconvex")
    ip = ca.nlpsol("ip", "ipopt", {"x": z, "p": p, "f": f, "g": g},
                   {"ipopt": {"print_level": 0, "tol": 1e-12, "sb": "yes"}, "print_time": False})
    rng = np.random.default_rng(seed)
    B = 8
    P = np.column_stack([rng.uniform(-0.5, 0.5, (B, 3)), rng.uniform(-0.3, 0.3, (B, 3)), rng.uniform(0.8, 1.2, B)])
    Z0 = P[:, 3:6] + rng.standard_normal((B, 3)) * 0.2 + 1.5 * np.sign(P[:, :3] - P[:, 3:6])
    Z0 = np.clip(Z0, -1.9, 1.9)
    out = GeneratedIPM(mdl).solve(P, Z0, opts={"max_iter": 60})
    for b in range(B):
        sol = ip(x0=Z0[b], p=P[b], lbg=0, ubg=np.inf)
        assert ip.stats()["success"]
        assert out.converged[b]
        zi = np.array(sol["x"]).ravel()
        if np.linalg.norm(out.z[b] - zi) > 1e-5:                  # another local solution: never a worse KKT point
            pytest.fail(f"instance {b}: {out.z[b]} vs IPOPT {zi}")
        assert float(mdl.f_eval(out.z[b], P[b])[0]) == pytest.approx(float(sol["f"]), abs=1e-8)


def test_projection_keeps_a_unit_direction():
    """A direction v (the problem sees v / |v|; |v| = 1 by the retraction): max a^T v / |v|, closed form."""
    v = ca.SX.sym("v", 2)
    p = ca.SX.sym("p", 2)
    mdl = NLPModel(v, p, -ca.dot(p, v) / ca.norm_2(v), ca.vertcat(2.0 - v[0], 2.0 - v[1]), proj=v / ca.norm_2(v),
                   prox=[1e-3, 1e-3], hess_extra=lambda z, p_, lam: ca.mtimes(z, z.T), name="test_ipm_direction")
    P = np.array([[1.0, 2.0], [-3.0, 0.5], [0.2, -0.1]])
    out = GeneratedIPM(mdl).solve(P, np.tile([1.0, 1.0], (3, 1)), opts={"max_iter": 60})
    assert out.converged.all()
    assert np.allclose(out.z, P / np.linalg.norm(P, axis=1)[:, None], atol=1e-6)


def test_generated_source_compiles_with_warnings_as_errors(tmp_path):
    cc = codegen.find_compiler()
    if cc is None:
        pytest.skip("no C compiler")
    src = tmp_path / "gen.c"
    src.write_text(_qcqp_model().source())
    for extra in (["-Wall", "-Werror"], ["-Wall", "-Wextra", "-Wno-unused-parameter", "-Werror"]):
        proc = subprocess.run([cc, "-std=c99", "-O2", "-fPIC", "-shared", *extra, f"-I{codegen.casadi_include_dir()}",
                               str(src), "-o", str(tmp_path / "gen.so"), "-lm"], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[:2000]


def test_shapes_and_options_are_checked():
    solver = GeneratedIPM(_qcqp_model())
    P = np.array([i[0] for i in _qcqp_instances(2)])
    with pytest.raises(ValueError, match="par"):
        solver.solve(P[:, :-1], np.zeros((2, NZ)))
    with pytest.raises(ValueError, match="lam"):
        solver.solve(P, np.zeros((2, NZ)), lam=np.zeros((2, 3)))
    with pytest.raises(ConfigError, match="ipm_options"):
        ipm_options({"nope": 1})
    with pytest.raises(ConfigError, match="backend"):
        GeneratedIPM(solver.model, backend="fortran")


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_quadratic_cost_term_equals_the_expanded_cost(backend):
    """NLPModel(quad=...): the same iterates as the cost written out in the generated code."""
    P = np.array([i[0] for i in _qcqp_instances(5, seed=7)])
    a = GeneratedIPM(_qcqp_model(), backend=backend).solve(P, np.zeros((5, NZ)), opts={"max_iter": 60})
    b = GeneratedIPM(_qcqp_model(quad=True), backend=backend).solve(P, np.zeros((5, NZ)), opts={"max_iter": 60})
    assert a.converged.all() and b.converged.all()
    np.testing.assert_array_equal(a.iterations, b.iterations)
    np.testing.assert_allclose(a.z, b.z, atol=1e-9)


def _jam_model():
    """min a^T z + eps |z|^2  s.t.  outside a ball, inside a larger one, z_0 z_1 >= -b (a saddle row).

    With a tiny eps the condensed matrix is nearly singular along directions the rows' curvature does
    not see: the Newton step is huge and the merit cuts it to a sliver, iteration after iteration."""
    z = ca.SX.sym("z", 3)
    p = ca.SX.sym("p", 10)
    a, c, rad, eps, R = p[:3], p[3:6], p[6], p[7], p[8]
    f = ca.dot(a, z) + eps * ca.sumsqr(z)
    g = ca.vertcat(ca.sumsqr(z - c) - rad ** 2, R ** 2 - ca.sumsqr(z), z[0] * z[1] + p[9])
    return NLPModel(z, p, f, g, name="test_ipm_jam")


#: rows of _jam_instances() whose line search jams without the regularisation (found by a search)
JAM_ROWS = [6, 14, 23, 36, 39, 51, 52, 55, 63]


def _jam_instances():
    rng = np.random.default_rng(5)
    B = 64
    P = np.column_stack([rng.standard_normal((B, 3)), rng.uniform(-1, 1, (B, 3)), rng.uniform(0.3, 1.5, B),
                         10 ** rng.uniform(-6, -1, B), rng.uniform(2, 4, B), rng.uniform(0.0, 2.0, B)])
    Z0 = rng.uniform(-2, 2, (B, 3))
    return P[JAM_ROWS], Z0[JAM_ROWS]


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_a_jammed_line_search_is_regularised(backend):
    """Without ``jam_shift`` (and no rescue iterations) none of these rows converges in 30 iterations
    (the step is cut to 1/16 or less, iteration after iteration; 33-49 iterations with 100 allowed);
    with it all do, each to a KKT
    point checked independently: feasible, and the gradient a nonnegative combination (NNLS) of the
    active rows' gradients."""
    from scipy.optimize import nnls
    mdl = _jam_model()
    P, Z0 = _jam_instances()
    solver = GeneratedIPM(mdl, backend=backend)
    jam = solver.solve(P, Z0, opts={"jam_shift": 0.0, "rescue_iter": 0})
    assert not jam.converged.any(), jam.iterations
    out = solver.solve(P, Z0, opts={"rescue_iter": 0})
    assert out.converged.all(), out.error
    assert out.iterations.max() <= 30
    slow = solver.solve(P, Z0, opts={"jam_shift": 0.0, "max_iter": 100, "rescue_iter": 0})
    assert out.iterations.sum() < slow.iterations.sum()
    for b in range(len(P)):
        f, grad, G, JT = (np.array(v) for v in mdl.f_eval(out.z[b], P[b]))
        G, grad, J = G.ravel(), grad.ravel(), JT.T
        assert G.min() >= -1e-8
        act = G < 1e-6
        assert act.any()
        lam, res = nnls(J[act].T, grad)
        assert res <= 1e-7 * (1.0 + np.abs(grad).max())


def test_jam_regularisation_c_equals_numpy():
    solver = GeneratedIPM(_jam_model(), backend="auto")
    if codegen.find_compiler() is None:
        pytest.skip("no C compiler")
    assert solver.backend_name == "c", solver.status
    P, Z0 = _jam_instances()
    a = solver.solve(P, Z0)
    b = GeneratedIPM(solver.model, backend="numpy").solve(P, Z0)
    np.testing.assert_array_equal(a.iterations, b.iterations)
    np.testing.assert_allclose(a.z, b.z, atol=1e-8)


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_a_problem_not_acceptable_after_max_iter_goes_on_to_rescue_iter(backend):
    """rescue_iter: a row not acceptable after max_iter continues until it is (on the path of the run
    with a large max_iter, which goes on to the tolerances); an acceptable one stops at max_iter."""
    mdl = _jam_model()
    P, Z0 = _jam_instances()
    solver = GeneratedIPM(mdl, backend=backend)
    cut = solver.solve(P, Z0, opts={"max_iter": 5, "rescue_iter": 0})
    assert not cut.converged.any() and (cut.iterations == 5).all()
    out = solver.solve(P, Z0, opts={"max_iter": 5, "rescue_iter": 60})
    ref = solver.solve(P, Z0, opts={"max_iter": 60, "rescue_iter": 0})
    assert out.converged.all() and ref.converged.all()
    assert (out.error <= 100.0).all() and (out.iterations > 5).all() and (out.iterations <= ref.iterations).all()
    assert (ref.error <= 1.0).all()
    np.testing.assert_allclose(out.z, ref.z, atol=1e-4)
    # acceptable (error <= 1e12 here) after 5 iterations: stops there, rescue or not
    loose = solver.solve(P, Z0, opts={"max_iter": 5, "rescue_iter": 60, "acceptable": 1e30})
    assert (loose.iterations == 5).all() and loose.converged.all()


def _lsq_model(lsq: bool):
    """min c^T z + |F z|^2 / 2 + 0.05 |z|^2  s.t.  r - |z_{0:3} - a|^2 >= 0 (couples the first three variables),
    -1 <= z_k <= 1 for k = 3..5 (those three are seen by their bound rows only: a diagonal block) - the least-
    squares term either as NLPModel(lsq=...) (block elimination + Woodbury) or expanded into a dense quad H."""
    nz, k = 6, 3
    z = ca.SX.sym("z", nz)
    p = ca.SX.sym("p", nz * nz + nz + 3 + 1)
    H = ca.reshape(p[:nz * nz], nz, nz)                  # lsq: F (k x nz, column-major) in its first k nz entries
    c, a, r = p[nz * nz:nz * nz + nz], p[nz * nz + nz:nz * nz + nz + 3], p[-1]
    f = ca.dot(c, z) + 0.05 * ca.sumsqr(z)
    g = ca.vertcat(r - ca.sumsqr(z[:3] - a), 1 - z[3:], z[3:] + 1)
    if lsq:
        return NLPModel(z, p, f, g, lsq=(0, k), name="test_ipm_lsq")
    return NLPModel(z, p, f, g, quad=0, name="test_ipm_lsq_dense")


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_least_squares_term_equals_the_dense_quadratic(backend):
    """NLPModel(lsq=...): the variables with diagonal rows are eliminated first and F^T F enters by Woodbury;
    the same iterates and solutions as the same cost given as a dense H = F^T F (the dense Cholesky), and the
    solutions are KKT points of the problem written out (Clarabel, convex)."""
    import cvxpy as cp

    nz, k = 6, 3
    rng = np.random.default_rng(11)
    B = 6
    Fs = rng.standard_normal((B, k, nz))
    cs, As = rng.standard_normal((B, nz)), rng.uniform(-0.3, 0.3, (B, 3))
    rs = rng.uniform(0.5, 1.5, B)
    P_lsq, P_dense = np.zeros((B, nz * nz + nz + 4)), np.zeros((B, nz * nz + nz + 4))
    for b in range(B):
        P_lsq[b, :k * nz] = Fs[b].T.ravel()                     # column-major (k x nz)
        P_dense[b, :nz * nz] = (Fs[b].T @ Fs[b]).ravel()
        for P in (P_lsq, P_dense):
            P[b, nz * nz:] = np.concatenate([cs[b], As[b], [rs[b]]])
    m_lsq = _lsq_model(True)
    assert sorted(m_lsq.diag_vars.tolist()) == [3, 4, 5] and sorted(m_lsq.rest_vars.tolist()) == [0, 1, 2]
    a = GeneratedIPM(m_lsq, backend=backend).solve(P_lsq, np.zeros((B, nz)), opts={"max_iter": 60})
    d = GeneratedIPM(_lsq_model(False), backend=backend).solve(P_dense, np.zeros((B, nz)), opts={"max_iter": 60})
    assert a.converged.all() and d.converged.all()
    np.testing.assert_array_equal(a.iterations, d.iterations)
    np.testing.assert_allclose(a.z, d.z, atol=1e-9)
    for b in range(B):
        x = cp.Variable(nz)
        prob = cp.Problem(cp.Minimize(cs[b] @ x + 0.5 * cp.sum_squares(Fs[b] @ x) + 0.05 * cp.sum_squares(x)),
                          [cp.sum_squares(x[:3] - As[b]) <= rs[b], cp.abs(x[3:]) <= 1])
        prob.solve(solver="CLARABEL")
        zb = a.z[b]
        value = cs[b] @ zb + 0.5 * np.sum((Fs[b] @ zb) ** 2) + 0.05 * zb @ zb
        assert value == pytest.approx(prob.value, rel=1e-6, abs=1e-7)
