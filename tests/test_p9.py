"""(P9) of Section 6.4.3: collapsed constraints, backends, codegen cache/fallback, (6.38) controls."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest

from twostage import codegen
from twostage.errors import ConfigError, SolverError
from twostage.linear import DiscreteLQ
from twostage.quadrotor import p9 as P
from twostage.quadrotor import p9_timing as T
from twostage.sets import Polytope, propagated_inner_set

TOL = 1e-6
REFERENCES = ("interpreted", "osqp", "clarabel", "cvxpy")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("p9cache")


@pytest.fixture(autouse=True)
def _compiler_env(monkeypatch):
    monkeypatch.delenv(codegen.ENV_CC, raising=False)
    codegen.reset_warnings()


def have_cc() -> bool:
    return codegen.find_compiler() is not None


needs_cc = pytest.mark.skipif(not have_cc(), reason="no C compiler")


# ---------------------------------------------------------------------------- random instances
def _model(rng):
    ax, ay = rng.uniform(-0.6, -0.1, 2)
    bx, by = rng.choice([-1, 1], 2) * rng.uniform(3.0, 6.0, 2)
    return P.quadrotor_model(ax, ay, bx, by, 0.02)


def _random_polygon(rng, k):
    pts = rng.normal(size=(k, 2)) * rng.uniform(0.3, 1.0, 2)
    return Polytope(pts).vertices


def _random_target(rng):
    a, b = rng.uniform(0.5, 1.2, 2)
    th = rng.uniform(0, np.pi)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    Dp = R @ np.diag([1 / a**2, 1 / b**2]) @ R.T
    d2 = rng.uniform(0.8, 1.2)
    return Dp, d2, rng.normal(scale=0.2, size=2)


def random_problem(rng, cache, *, kind=None, n_facets=None, n_steps=None, backend="compiled", fit=None):
    """A random (P9) whose propagated set occupies a fraction ``fit`` of the target polygon's inradius."""
    _, _, Ad, Bd = _model(rng)
    n_steps = int(n_steps or rng.choice([20, 50]))
    nf = int(n_facets or rng.choice([5, 8, 12, 16, 24]))
    Dp, d2, c = _random_target(rng)
    tgt = P.inscribed_polygon(Dp, d2, nf, c)
    inrad = float(np.min(tgt.g - tgt.G @ c))
    kind = kind or rng.choice(["vertices", "polytope", "sum_of_maps", "callable", "vertices4"])
    fit = rng.uniform(0.1, 0.7) if fit is None else fit
    if kind == "sum_of_maps":
        W = Polytope.box(rng.uniform(0.2, 1.0, 4) * np.array([1e-3, 1e-3, 1e-2, 1e-2]))
        S = propagated_inner_set(Ad, W, int(rng.integers(3, 15)))
        V2 = S.polygon_vertices((0, 1))
    else:
        V2 = _random_polygon(rng, int(rng.integers(3, 12)))
    scale = fit * inrad / np.max(np.linalg.norm(V2, axis=1))
    V2 = V2 * scale
    if kind == "sum_of_maps":
        S = S.linear_map(scale * np.eye(4))
        prop = S
    elif kind == "polytope":
        prop = Polytope(V2)
    elif kind == "callable":
        prop = lambda D, _V=V2: np.max(np.atleast_2d(D) @ _V.T, axis=1)  # noqa: E731
    elif kind == "vertices4":
        prop = np.hstack([V2, rng.normal(size=(len(V2), 2))])          # velocity part ignored
    else:
        prop = V2
    p9 = P.P9Problem(Ad, Bd, 0.02 * np.eye(2), n_steps, prop, Dp, d2, nf, center=c, backend=backend,
                     cache_dir=cache)
    return p9, V2


def random_state(rng, p9):
    """Switching state whose nominal terminal position is mostly outside the target (active rows)."""
    e_target = rng.normal(size=2) * rng.uniform(0.5, 3.0)
    v = rng.normal(size=2)
    # choose position so that Phi s lands near e_target (Phi is invertible here)
    s = np.linalg.solve(p9.Phi, np.r_[e_target, v])
    return s


# ---------------------------------------------------------------------------- target polygon
def test_inscribed_polygon_inside_ellipse():
    rng = np.random.default_rng(1)
    for nf in (3, 4, 7, 16, 33):
        Dp, d2, c = _random_target(rng)
        t = P.inscribed_polygon(Dp, d2, nf, c)
        q = lambda r: np.einsum("ki,ij,kj->k", r - c, Dp, r - c)  # noqa: E731
        assert t.G.shape == (nf, 2) and t.vertices.shape == (nf, 2)
        np.testing.assert_allclose(np.linalg.norm(t.G, axis=1), 1.0)
        np.testing.assert_allclose(q(t.vertices), d2**2, rtol=1e-12)            # vertices on the ellipse
        assert np.all(t.vertices @ t.G.T <= t.g + 1e-12)                         # and in the polygon
        # every facet touches two vertices
        assert np.all(np.sum(np.abs(t.vertices @ t.G.T - t.g) < 1e-10, axis=0) == 2)
        # random points of the polygon are inside the ellipse (the safe side)
        w = rng.dirichlet(np.ones(nf), size=2000)
        assert np.all(q(w @ t.vertices) <= d2**2 * (1 + 1e-12))
        # area ratio
        x, y = t.vertices.T
        area = 0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1))
        assert area > 0                                                          # CCW
        np.testing.assert_allclose(area / (np.pi * d2**2 / np.sqrt(np.linalg.det(Dp))), t.area_ratio, rtol=1e-10)
    with pytest.raises(ConfigError, match="n_facets"):
        P.inscribed_polygon(np.eye(2), 1.0, 2)
    with pytest.raises(ConfigError, match="Dp"):
        P.inscribed_polygon(-np.eye(2), 1.0, 8)


# ---------------------------------------------------------------------------- collapse
def test_collapsed_rows_equal_vertex_constraints():
    rng = np.random.default_rng(2)
    n_in = n_out = 0
    for _ in range(20):
        nf = int(rng.integers(3, 30))
        Dp, d2, c = _random_target(rng)
        t = P.inscribed_polygon(Dp, d2, nf, c)
        V = _random_polygon(rng, int(rng.integers(3, 15))) * rng.uniform(0.05, 0.8)
        b = P.collapse_constraints(t.G, t.g, V)
        # the same b from every representation of the set
        np.testing.assert_allclose(P.collapse_constraints(t.G, t.g, Polytope(V)), b, atol=1e-14)
        np.testing.assert_allclose(P.collapse_constraints(t.G, t.g, lambda d: float(np.max(V @ d))), b, atol=1e-14)
        np.testing.assert_allclose(P.collapse_constraints(t.G, t.g, np.hstack([V, np.ones((len(V), 2))])), b,
                                   atol=1e-14)
        # random points: one row per facet  <=>  all vertices, all facets
        pts = c + rng.normal(size=(4000, 2)) * 0.7
        per_facet = pts @ t.G.T - b                                            # (k, nf)
        all_vertex = (pts[:, None, :] + V[None]) @ t.G.T - t.g                # (k, m, nf)
        np.testing.assert_allclose(per_facet, all_vertex.max(axis=1), atol=1e-13)
        clear = np.min(np.abs(per_facet), axis=1) > 1e-9
        assert np.array_equal(np.all(per_facet <= 0, axis=1)[clear], np.all(all_vertex <= 0, axis=(1, 2))[clear])
        n_in += int(np.sum(np.all(per_facet <= 0, axis=1)))
        n_out += int(np.sum(~np.all(per_facet <= 0, axis=1)))
    assert n_in > 1000 and n_out > 1000                                        # both outcomes exercised


def test_collapse_with_state_space_set_matches_exact_polygon():
    # the 4-D propagated set (5.15) through its support function == its exact 2-D polygon's vertices
    rng = np.random.default_rng(3)
    _, _, Ad, _ = _model(rng)
    W = Polytope.box([1e-3, 2e-3, 1e-2, 3e-2])
    S = propagated_inner_set(Ad, W, 12)
    t = P.inscribed_polygon(np.eye(2), 0.6, 24)
    np.testing.assert_allclose(P.collapse_constraints(t.G, t.g, S),
                               P.collapse_constraints(t.G, t.g, S.polygon_vertices((0, 1))), atol=1e-14)


@needs_cc
def test_collapsed_solution_equals_vertex_form(cache):
    # cvxpy imposes all m * n_f vertex constraints; compiled uses one row per facet
    rng = np.random.default_rng(4)
    for _ in range(5):
        p9, V = random_problem(rng, cache, kind="vertices")
        for _ in range(3):
            s = random_state(rng, p9)
            a, b = p9.solve(s, "compiled"), p9.solve(s, "cvxpy")
            np.testing.assert_allclose(a.s_N, b.s_N, atol=TOL)
            assert np.all(p9.vertex_constraint_residuals(a.s_N) <= 1e-9)


# ---------------------------------------------------------------------------- backends agree
@needs_cc
def test_backends_agree_on_random_instances(cache):
    rng = np.random.default_rng(5)
    n_inst, n_active, worst = 0, 0, 0.0
    for i in range(50):
        p9, _ = random_problem(rng, cache)
        assert p9.backend == "compiled" and p9.feasible
        for _ in range(2):
            s = random_state(rng, p9)
            ref = p9.solve(s, "compiled")
            assert ref.status == "optimal"
            x = ref.s_N
            # optimality of the compiled solution on its own: feasibility, KKT, closed-form velocity part
            assert np.all(p9.constraint_residuals(x) <= 1e-9)
            assert np.all(ref.lam >= -1e-9)
            e = p9.nominal_terminal(s)
            np.testing.assert_allclose(p9.H @ (x - e) + p9.A.T @ ref.lam, 0, atol=1e-8 * (1 + np.abs(p9.H).max()))
            assert np.all(np.abs(ref.lam * p9.constraint_residuals(x)) <= 1e-8)
            D = p9.Delta
            np.testing.assert_allclose(x[2:], e[2:] - D[2:, :2] @ np.linalg.solve(D[:2, :2], e[:2] - x[:2]),
                                       atol=1e-9)
            n_active += bool(np.any(ref.lam > 1e-8))
            for b in REFERENCES:
                sol = p9.solve(s, b)
                assert sol.status == "optimal" and sol.backend == b
                err = np.max(np.abs(sol.s_N - x))
                worst = max(worst, err)
                assert err <= TOL, (i, b, err)
                assert abs(sol.cost - ref.cost) <= TOL * (1 + abs(ref.cost))
                np.testing.assert_allclose(sol.u, ref.u, atol=TOL * (1 + np.abs(ref.u).max()))
            n_inst += 1
    assert n_inst >= 100 and n_active >= 50          # most instances have active facets
    print(f"max |s_N - s_N(compiled)| over {n_inst} instances and {len(REFERENCES)} references: {worst:.2e}")


@needs_cc
def test_compiled_osqp_plugin_agrees(cache):
    rng = np.random.default_rng(6)
    p9, _ = random_problem(rng, cache, n_facets=8, n_steps=20)
    q9 = P.P9Problem(p9.Ad, p9.Bd, p9.RD, p9.n_steps, p9.position_vertices if p9.position_vertices is not None
                     else p9._support, target=(p9.G_t, p9.g_t), plugin="osqp", cache_dir=cache)
    assert q9.backend == "compiled"
    for _ in range(5):
        s = random_state(rng, p9)
        np.testing.assert_allclose(q9.solve(s).s_N, p9.solve(s).s_N, atol=TOL)


@needs_cc
def test_infeasible_reported_by_every_backend(cache):
    rng = np.random.default_rng(7)
    for kind in ("vertices", "sum_of_maps"):
        p9, _ = random_problem(rng, cache, kind=kind, n_facets=12, fit=3.0)   # set larger than the polygon
        assert not p9.feasible and p9.margin < 0
        s = random_state(rng, p9)
        for b in ("compiled",) + REFERENCES:
            sol = p9.solve(s, b)
            assert sol.status == "infeasible", (b, sol)
            assert sol.s_N is None and sol.u is None and not sol.optimal
        assert p9.solve(s, "interpreted").info["return_status"] == -1          # DAQP EXIT_INFEASIBLE
        assert p9.solve(s, "compiled").info["ret"] != 0


# ---------------------------------------------------------------------------- fallback
@pytest.mark.parametrize("how", ["env", "path", "broken"])
def test_fallback_without_compiler(how, cache, monkeypatch, tmp_path):
    rng = np.random.default_rng(8)
    ref, _ = random_problem(np.random.default_rng(8), cache, backend="interpreted", n_facets=10, n_steps=20,
                            kind="vertices")
    data = (ref.Ad, ref.Bd, ref.RD, ref.n_steps, ref.position_vertices)
    twin = P.P9Problem(*data, target=(ref.G_t, ref.g_t), cache_dir=cache) if have_cc() else None
    if how == "env":
        monkeypatch.setenv(codegen.ENV_CC, "none")
    elif how == "path":
        monkeypatch.setenv("PATH", str(tmp_path))                     # no cc, gcc, clang on PATH
    else:
        bad = tmp_path / "badcc"                                     # a "compiler" that always fails
        bad.write_text("#!/bin/sh\necho 'badcc: cannot compile' >&2\nexit 1\n")
        bad.chmod(0o755)
        monkeypatch.setenv(codegen.ENV_CC, str(bad))
        assert codegen.find_compiler() == str(bad)
    empty = tmp_path / "empty-cache"
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        p1 = P.P9Problem(*data, target=(ref.G_t, ref.g_t), cache_dir=empty)
        p2 = P.P9Problem(*data, target=(ref.G_t, ref.g_t), cache_dir=empty)
    cw = [w for w in rec if issubclass(w.category, codegen.CodegenWarning)]
    assert len(cw) == 1, [str(w.message) for w in rec]
    assert p1.backend == p2.backend == "interpreted" and p1.build_info is None
    assert "compiled" not in p1.available_backends
    assert p1.realtime().path == "python" and p1.realtime().backend == "interpreted"
    assert not list(empty.glob("*.so")) and not list(empty.glob(".build-*"))
    for _ in range(5):
        s = random_state(rng, ref)
        a = p1.solve(s)                                           # default backend
        c = p1.solve(s, "compiled")                               # asks for compiled, gets interpreted
        assert a.backend == c.backend == "interpreted"
        np.testing.assert_allclose(a.s_N, ref.solve(s).s_N, atol=1e-12)
        np.testing.assert_allclose(a.s_N, ref.solve(s, "osqp").s_N, atol=TOL)
        assert p1.realtime().call(s) == 0 and np.array_equal(p1.realtime().s_N, a.s_N)
        if twin is not None:
            t = twin.solve(s)
            assert t.backend == "compiled"
            np.testing.assert_allclose(a.s_N, t.s_N, atol=1e-12)
            np.testing.assert_allclose(a.u, t.u, atol=1e-12)


# ---------------------------------------------------------------------------- cache
@needs_cc
def test_cache_reuses_library(tmp_path):
    rng = np.random.default_rng(9)
    before = dict(codegen.stats)
    p1, _ = random_problem(rng, tmp_path, n_facets=7, n_steps=20)
    assert p1.build_info is not None and not p1.build_info.cached
    assert codegen.stats["compiled"] == before["compiled"] + 1
    lib = p1.build_info.path
    mtime = lib.stat().st_mtime_ns
    assert lib.parent == tmp_path and lib.with_suffix(".c").is_file()
    # same structure (n, m, n_f, N - Ns), different numbers: loaded from the cache, no compiler run
    p2, _ = random_problem(rng, tmp_path, n_facets=7, n_steps=20)
    assert p2.build_info.cached and p2.build_info.path == lib
    assert codegen.stats["compiled"] == before["compiled"] + 1
    assert codegen.stats["cache_hits"] >= before["cache_hits"] + 1
    assert lib.stat().st_mtime_ns == mtime
    s = random_state(rng, p2)
    np.testing.assert_allclose(p2.solve(s).s_N, p2.solve(s, "clarabel").s_N, atol=TOL)
    # a different structure is a different library
    p3, _ = random_problem(rng, tmp_path, n_facets=9, n_steps=20)
    assert not p3.build_info.cached and p3.build_info.path != lib
    assert len(list(tmp_path.glob("*.so"))) == 2
    # $TWOSTAGE_CACHE is honoured
    assert codegen.resolve_cache_dir(tmp_path / "x") == tmp_path / "x"


@needs_cc
def test_cache_concurrent_processes(tmp_path):
    script = textwrap.dedent(f"""
        import numpy as np, sys
        sys.path.insert(0, {os.getcwd()!r})
        from twostage import codegen
        from twostage.quadrotor import p9 as P
        p = P.thesis_example(11, n_steps=30, cache_dir={str(tmp_path)!r})
        s = np.array([1.7, -0.2, -0.9, 0.1])
        x = p.solve(s).s_N
        print(p.backend, codegen.stats["compiled"], " ".join(repr(float(v)) for v in x))
    """)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.getcwd() + os.pathsep + env.get("PYTHONPATH", "")
    procs = [subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    lines = [o[0].split() for o in outs]
    assert all(ln[0] == "compiled" for ln in lines)
    assert sum(int(ln[1]) for ln in lines) == 1                      # compiled once (flock), loaded twice
    assert lines[0][2:] == lines[1][2:]
    assert len(list(tmp_path.glob("*.so"))) == 1 and not list(tmp_path.glob(".build-*"))


# ---------------------------------------------------------------------------- memory handles
@needs_cc
def test_memory_handle_is_checked(tmp_path):
    # a conic at the top level keeps its memory in CASADI_MAX_NUM_THREADS static slots
    import casadi as ca

    qp = ca.conic("p9raw", "daqp", {"h": ca.Sparsity.dense(2, 2), "a": ca.Sparsity.dense(1, 2)},
                  {"error_on_fail": False})
    _, info1 = codegen.compile_function(qp, libraries=["daqp"], max_threads=1, cache_dir=tmp_path)
    r1 = codegen.RawFunction(info1.path, "p9raw")
    with pytest.raises(RuntimeError, match="checkout"):
        codegen.RawFunction(info1.path, "p9raw")                       # second slot does not exist
    r1.close()
    _, info2 = codegen.compile_function(qp, libraries=["daqp"], max_threads=2, cache_dir=tmp_path)
    assert info2.path != info1.path                                   # the define is part of the key
    with codegen.RawFunction(info2.path, "p9raw") as a, codegen.RawFunction(info2.path, "p9raw") as b:
        assert a._mem != b._mem
        bufs = {0: np.array([2.0, 0.0, 0.0, 2.0]), 1: np.array([-2.0, -2.0]), 2: np.array([1.0, 1.0]),
                3: np.array([-np.inf]), 4: np.array([1.0]), 5: np.full(2, -np.inf), 6: np.full(2, np.inf)}
        for i in range(a.n_in):
            arr = bufs.get(i, np.zeros(max(a.nnz_in[i], 1)))
            a.bind_arg(i, arr)
        x = np.zeros(2)
        a.bind_res(0, x)
        assert a() == 0
        np.testing.assert_allclose(x, [0.5, 0.5], atol=1e-12)        # min |x|^2 - 2 1^T x  s.t. x1 + x2 <= 1


@needs_cc
def test_ctypes_matches_buffer(cache):
    p9 = P.thesis_example(16, cache_dir=cache)
    raw = p9.raw_ctypes()
    s = np.array([1.8, 0.4, -1.0, -0.3])
    raw._keep[("in", 0)][:] = s
    assert raw() == 0
    sol = p9.solve(s)
    np.testing.assert_allclose(raw._keep[("out", 0)], sol.s_N, atol=0)
    np.testing.assert_allclose(raw._keep[("out", 3)].reshape(p9.n_steps, p9.m), sol.u, atol=0)
    raw.close()


# ---------------------------------------------------------------------------- (6.38) controls
@needs_cc
def test_controls_reach_optimal_terminal_state(cache):
    rng = np.random.default_rng(10)
    for k in range(6):
        p9, _ = random_problem(rng, cache)
        s = random_state(rng, p9)
        for b in ("compiled", "interpreted", "osqp"):
            sol = p9.solve(s, b)
            X = p9.simulate(s, sol.u)
            np.testing.assert_allclose(X[0], s)
            np.testing.assert_allclose(X[-1], sol.s_N, atol=1e-8)
            np.testing.assert_allclose(sol.u, p9.controls(s, sol.s_N), atol=1e-10)
        # (6.38) is (5.5b) of DiscreteLQ with the same (A^D, B^D, R^D)
        lq = DiscreteLQ(p9.Ad, p9.Bd, np.zeros((4, 4)), p9.RD, p9.n_steps + 2)
        np.testing.assert_allclose(p9.Delta, lq.delta(p9.n_steps), rtol=1e-12)
        u_lq, x_lq = lq.inner_controls(p9.n_steps, s, sol.s_N)
        np.testing.assert_allclose(sol.u, u_lq, atol=1e-9)
        np.testing.assert_allclose(x_lq[-1], sol.s_N, atol=1e-8)
    # the thesis example: target circle 0.6 m, the whole predicted set of terminal states inside it
    p9 = P.thesis_example(16, cache_dir=cache)
    s = np.array([1.6, 0.3, -0.8, -0.1])
    sol = p9.solve(s)
    X = p9.simulate(s, sol.u)
    np.testing.assert_allclose(X[-1], sol.s_N, atol=1e-8)
    pts = sol.s_N[:2] + p9.position_vertices
    assert np.all(np.linalg.norm(pts, axis=1) <= 0.6 + 1e-9)


# ---------------------------------------------------------------------------- timing, API checks
@needs_cc
def test_time_solves_reports_every_backend(cache):
    p9 = P.thesis_example(12, cache_dir=cache)
    res = T.time_solves(p9, 200, n_slow=5)
    assert set(res) == {"compiled", "compiled_ctypes", "compiled_solve", "realtime", "interpreted_buffer",
                        "interpreted", "osqp", "clarabel", "cvxpy"} == set(T.TIMING_KEYS)
    cold = T.time_solves(p9, 20, backends=T.COLD_TIMING_KEYS, n_slow=5)
    assert set(cold) == {"compiled_cold", "compiled_solve_cold", "realtime_cold"} and cold["realtime_cold"]["n"] == 5
    for r in list(res.values()) + list(cold.values()):
        assert 0 < r["min_us"] <= r["median_us"] <= r["max_us"]
    print({k: round(r["median_us"], 2) for k, r in {**res, **cold}.items()})


def test_config_errors(cache):
    rng = np.random.default_rng(11)
    _, _, Ad, Bd = _model(rng)
    V = _random_polygon(rng, 5) * 0.05
    kw = dict(backend="interpreted", cache_dir=cache)
    with pytest.raises(ConfigError, match="n_steps"):
        P.P9Problem(Ad, Bd, 0.02 * np.eye(2), 0, V, np.eye(2), 0.6, **kw)
    with pytest.raises(ConfigError, match="n_steps"):
        P.P9Problem(Ad, Bd, 0.02 * np.eye(2), 1, V, np.eye(2), 0.6, **kw)     # Delta singular after 1 step
    with pytest.raises(ConfigError, match="RD"):
        P.P9Problem(Ad, Bd, -np.eye(2), 10, V, np.eye(2), 0.6, **kw)
    with pytest.raises(ConfigError, match="propagated"):
        P.P9Problem(Ad, Bd, 0.02 * np.eye(2), 10, np.zeros((3, 3)), np.eye(2), 0.6, **kw)
    with pytest.raises(ConfigError, match="Dp"):
        P.P9Problem(Ad, Bd, 0.02 * np.eye(2), 10, V, **kw)
    with pytest.raises(ConfigError, match="backend"):
        P.P9Problem(Ad, Bd, 0.02 * np.eye(2), 10, V, np.eye(2), 0.6, backend="cvxgen")
    p9 = P.P9Problem(Ad, Bd, 0.02 * np.eye(2), 10, V, np.eye(2), 0.6, 8, **kw)
    with pytest.raises(ConfigError, match="s_Ns"):
        p9.solve(np.zeros(3))
    q = p9.qp(np.ones(4))
    assert q["A"].shape == (8, 4) and np.all(q["A"][:, 2:] == 0) and np.all(np.isinf(q["lba"]))


# ---------------------------------------------------------------------------- the in-loop call (p9_realtime)
def _outputs(sol):
    return [sol.s_N, np.array([sol.cost]), sol.lam, sol.u]


def _rt_outputs(rt):
    return [rt.s_N, rt.cost, rt.lam, rt.u]


def _delay_augmented_problem(cache, rng, d=4):
    from twostage.quadrotor.problem import delay_augmented

    _, _, Ad, Bd = _model(rng)
    Aa, Ba = delay_augmented(Ad, Bd, d)
    V = _random_polygon(rng, 6) * 0.1
    return P.P9Problem(Aa, Ba, 0.02 * np.eye(2), 50, V, np.eye(2), 0.6, 16, cache_dir=cache)


@needs_cc
def test_realtime_is_the_generated_function_bit_for_bit(cache):
    # the driver (DAQP set up once) against the generated function: every output with ==, on both
    # driver paths; and against two independent QP solvers (OSQP, Clarabel)
    from twostage.quadrotor.p9_realtime import RealtimeP9

    rng = np.random.default_rng(12)
    problems = [random_problem(rng, cache)[0] for _ in range(25)] + [_delay_augmented_problem(cache, rng)]
    n_states = n_active = 0
    for p9 in problems:
        rts = [p9.realtime(), RealtimeP9(p9, "ctypes")]
        assert rts[0].path == "extension" or codegen.extension_include_dirs() is None
        assert rts[1].path == "ctypes" and rts[0].fallback_reason is None
        for _ in range(8):
            s = random_state(rng, p9) if p9.n == 4 else rng.normal(size=p9.n) * rng.uniform(0.3, 3.0)
            ref = p9.solve(s, "compiled")
            assert ref.optimal
            for rt in rts:
                assert rt.call(s) == 0
                for a, b in zip(_rt_outputs(rt), _outputs(ref)):
                    assert np.array_equal(a, b), (rt.path, a, b)
                sol = rt.solution()
                assert sol.optimal and sol.backend == "compiled" and sol.info["exitflag"] == 1
                assert np.array_equal(sol.u, ref.u) and sol.u is not rt.u            # a copy
            for b in ("osqp", "clarabel"):
                other = p9.solve(s, b)
                np.testing.assert_allclose(rts[0].s_N, other.s_N, atol=TOL)
                np.testing.assert_allclose(rts[0].u, other.u, atol=TOL * (1 + np.abs(other.u).max()))
            n_states += 1
            n_active += bool(np.any(rts[0].lam > 1e-8))
        rts[1].close()
    assert n_states == 8 * len(problems) and n_active >= n_states // 2


@needs_cc
def test_realtime_infeasible(cache):
    from twostage.quadrotor.p9_realtime import RealtimeP9

    rng = np.random.default_rng(13)
    p9, _ = random_problem(rng, cache, kind="vertices", n_facets=12, fit=3.0)
    assert not p9.feasible
    s = random_state(rng, p9)
    for rt in (p9.realtime(), RealtimeP9(p9, "ctypes"), RealtimeP9(p9, "buffer")):
        assert rt.call(s) != 0
        sol = rt.solution()
        assert sol.status == "infeasible" and sol.backend == "compiled" and sol.s_N is None
        if rt.path != "buffer":
            assert rt.exitflag == -1 and sol.info["exitflag"] == -1           # DAQP EXIT_INFEASIBLE
        else:
            assert sol.info["classified_by"] == "interpreted"


@needs_cc
def test_realtime_paths(cache):
    from twostage.quadrotor.p9_realtime import RealtimeP9

    rng = np.random.default_rng(14)
    p9, _ = random_problem(rng, cache, n_facets=8, n_steps=20, kind="vertices")
    s = random_state(rng, p9)
    ref = p9.solve(s)
    # the generated function through its own Function.buffer(): bit for bit as well
    buf = RealtimeP9(p9, "buffer")
    assert buf.path == "buffer" and buf.call(s) == 0 and buf.exitflag is None
    assert all(np.array_equal(a, b) for a, b in zip(_rt_outputs(buf), _outputs(ref)))
    # the plugin is not daqp, or the options are unknown to the driver: the generated function
    data = (p9.Ad, p9.Bd, p9.RD, p9.n_steps, p9.position_vertices)
    q9 = P.P9Problem(*data, target=(p9.G_t, p9.g_t), plugin="osqp", cache_dir=cache)
    assert q9.realtime().path == "buffer" and "osqp" in q9.realtime().fallback_reason
    assert q9.realtime().call(s) == 0
    np.testing.assert_allclose(q9.realtime().s_N, q9.solve(s).s_N, atol=0)
    o9 = P.P9Problem(*data, target=(p9.G_t, p9.g_t), cache_dir=cache)
    o9._plugin_opts = {**o9._plugin_opts, "daqp": {**o9._plugin_opts["daqp"], "a_future_option": 1}}
    assert o9.realtime().path == "buffer" and "unknown" in o9.realtime().fallback_reason
    # tightened DAQP options reach the driver: still the generated function's results
    t9 = P.P9Problem(*data, target=(p9.G_t, p9.g_t), plugin_options={"daqp": {"primal_tol": 1e-12}},
                     cache_dir=cache)
    assert t9.realtime().path in ("extension", "ctypes") and t9.realtime().call(s) == 0
    assert all(np.array_equal(a, b) for a, b in zip(_rt_outputs(t9.realtime()), _outputs(t9.solve(s))))
    # no compiled backend: P9Problem.solve with the problem's backend, outputs copied in place
    i9 = P.P9Problem(*data, target=(p9.G_t, p9.g_t), backend="interpreted", cache_dir=cache)
    rt = i9.realtime()
    assert rt.path == "python" and rt.backend == "interpreted" and rt.call(s) == 0
    assert all(np.array_equal(a, b) for a, b in zip(_rt_outputs(rt), _outputs(i9.solve(s))))
    assert rt.solution().backend == "interpreted"
    with pytest.raises(ConfigError, match="path"):
        RealtimeP9(i9, "extension")
    with pytest.raises(ConfigError, match="path"):
        RealtimeP9(p9, "fast")


@needs_cc
def test_realtime_self_check_failure_uses_the_generated_function(cache, monkeypatch):
    from twostage.quadrotor import p9_realtime

    rng = np.random.default_rng(15)
    p9, _ = random_problem(rng, cache, n_facets=8, n_steps=20)
    monkeypatch.setattr(p9_realtime.RealtimeP9, "_self_check", lambda self: "state 0: outputs differ")
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        rt = p9_realtime.RealtimeP9(p9)
    assert rt.path == "buffer" and "self-check" in rt.fallback_reason
    assert sum(issubclass(w.category, codegen.CodegenWarning) for w in rec) == 1
    s = random_state(rng, p9)
    assert rt.call(s) == 0
    assert all(np.array_equal(a, b) for a, b in zip(_rt_outputs(rt), _outputs(p9.solve(s))))
    with pytest.raises(SolverError, match="disagrees"):
        p9_realtime.RealtimeP9(p9, "ctypes")                 # asked for explicitly: an error


@needs_cc
def test_realtime_call_input_and_lifetime(cache):
    import gc

    p9 = P.thesis_example(10, n_steps=30, cache_dir=cache)
    rt = p9.realtime()
    s = np.array([1.7, -0.3, -0.9, 0.2])
    assert rt(list(s)) == 0                                   # __call__ validates and converts
    x = rt.s_N.copy()
    if rt.path == "extension":
        for bad in (list(s), s.astype(np.float32), s[:3], np.tile(s, (2, 1))[:, 0], np.r_[s, 0.0]):
            with pytest.raises(TypeError, match="s_Ns"):
                rt.call(bad)
    with pytest.raises(ConfigError, match="s_Ns"):
        rt([1.0, 2.0])
    # the call keeps the driver and its arrays alive on its own
    call, out = rt.call, rt.s_N
    p9._realtime = None
    del rt
    gc.collect()
    out[:] = 0.0
    assert call(s) == 0 and np.array_equal(out, x)
