"""Issue 20, honest records and loud builds of the fast (P-MPC) path.

* the C kernel builds wherever a compiler exists (a build failure fails here, it does not skip), its source
  compiles with ``-Wall -Wextra -Werror``, a compile error is a warning with the compiler's first error line;
* every array handed to the kernel is shape-checked; a state dimension above the old limit (n = 16) runs in C
  and agrees with the numpy backend (no ``MemoryError``);
* ``result.json`` records the backend of each run and the sub-problems that fell back to IPOPT (counted
  independently here from the per-sub-problem outcomes), with a warning above 5 %;
* ``n_starts``, ``early_stop``, ``seed_starts`` act on the fast path as on the IPOPT one.
"""
from __future__ import annotations

import subprocess
import warnings

import numpy as np
import pytest

from twostage import codegen, denied
from twostage.denied import fast_ipm, fast_kernel
from twostage.denied.fast_pmpc import FastPMPCSolver
from twostage.denied.study import FallbackWarning, run_study
from twostage.errors import ConfigError

A_DI = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
B_DI = np.vstack([np.zeros((2, 2)), np.eye(2)])
X0 = np.array([10.0, 0.0, 2.0, -5.0])


# ---------------------------------------------------------------- loud builds
def test_kernel_builds_where_a_compiler_exists():
    cc = codegen.find_compiler()
    status = fast_ipm.kernel_status()
    if cc is None:
        assert status == "no C compiler" and not fast_ipm.compiled_available()
    else:
        assert status == "c", f"a C compiler exists ({cc}) but the fast (P-MPC) kernel did not build: {status}"
        assert fast_ipm.compiled_available()


def test_kernel_source_compiles_with_all_warnings_as_errors(tmp_path):
    cc = codegen.find_compiler()
    if cc is None:
        pytest.skip("no C compiler")
    src = tmp_path / "kernel.c"
    src.write_text(fast_kernel.KERNEL_SOURCE)
    proc = subprocess.run([cc, *fast_kernel.KERNEL_FLAGS, "-Wall", "-Wextra", "-Werror", str(src), "-o",
                           str(tmp_path / "kernel.so"), "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_compile_error_is_a_warning_with_the_first_error_line(monkeypatch):
    if codegen.find_compiler() is None:
        pytest.skip("no C compiler")
    broken = fast_kernel.KERNEL_SOURCE.replace("static double merit(", "static double merit(int oops oops,", 1)
    monkeypatch.setattr(fast_kernel, "KERNEL_SOURCE", broken)
    monkeypatch.setattr(fast_kernel, "_KERNEL", {})
    with pytest.warns(fast_kernel.KernelWarning, match=r"compile error: .*error.*; using the numpy backend"):
        assert fast_kernel._kernel() is None
    status = fast_kernel.kernel_status()
    assert status.startswith("compile error: ") and "error" in status[len("compile error: "):]
    assert "\n" not in status


def _random_batch(n, p, B=3, seed=0):
    """A random batch of the module's problem form (convex cost, reachable feasible points)."""
    rng = np.random.default_rng(seed)
    q, mo, mi = 1, 6, 5
    nz = 2 * n + p + q * n
    M = rng.standard_normal((B, nz, nz))
    Hf = M @ np.transpose(M, (0, 2, 1)) / nz + np.eye(nz)
    Hf[:, n:n + p, :] = 0.0                                   # the cost does not see the direction v
    Hf[:, :, n:n + p] = 0.0
    gf = rng.standard_normal((B, nz))
    gf[:, n:n + p] = 0.0
    Dp = np.eye(p)
    ang = np.linspace(0, 2 * np.pi, mo, endpoint=False)
    Vo = np.zeros((B, mo, p))
    Vo[:, :, 0], Vo[:, :, 1] = 0.2 * np.cos(ang), 0.2 * np.sin(ang)
    Vi = np.zeros((mi, p))
    Vi[:, 0] = 0.1 * np.cos(np.linspace(0, 2 * np.pi, mi, endpoint=False))
    Gw = np.vstack([np.eye(n), -np.eye(n)])
    data = fast_ipm.IPMBatch(n, p, q, np.linalg.cholesky(Dp), Dp, Vi, Gw, np.full(2 * n, 0.1), 2.0, 10.0,
                             4.0 * (1 + 1e-7), 1e-7 * 16, 4.0 * (1 - 1e-7), Hf, gf,
                             np.zeros(B), 0.3 * rng.standard_normal((B, p, n)),
                             np.tile(np.r_[6.0, np.zeros(p - 1)], (B, 1)), Vo)
    z = np.zeros((B, nz))
    z[:, n] = 1.0
    return data, z, np.full((B, data.m), np.nan), np.full((B, data.m), np.nan)


@pytest.mark.parametrize("n,p", [(4, 2), (18, 3), (24, 9)])
def test_kernel_has_no_size_limit_and_agrees_with_numpy(n, p):
    """n = 18, 24 and p = 9 were refused by the old kernel (MemoryError); C and numpy run the same method."""
    if not fast_ipm.compiled_available():
        pytest.skip("no C compiler (test_kernel_builds_where_a_compiler_exists fails if one exists)")
    data, z, lam, t = _random_batch(n, p)
    opts = fast_ipm.options(None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rc = fast_ipm.solve_batch(data, z, lam, t, opts, backend="c")
    rn = fast_ipm.solve_batch(data, z, lam, t, opts, backend="numpy")
    assert rc.backend == "c" and rn.backend == "numpy"
    assert rc.converged.all() and rn.converged.all()
    np.testing.assert_allclose(rc.z, rn.z, atol=1e-6)
    np.testing.assert_array_equal(rc.iterations, rn.iterations)


def test_every_array_handed_to_the_kernel_is_shape_checked():
    if not fast_ipm.compiled_available():
        pytest.skip("no C compiler")
    data, z, lam, t = _random_batch(4, 2)
    opt = [float(fast_ipm.IPM_DEFAULTS[k]) for k in fast_ipm._OPTION_ORDER]
    with pytest.raises(ValueError, match=r"^fast \(P-MPC\) kernel: z has shape \(3, 13\), expected \(3, 14\)$"):
        fast_kernel.solve_c(data, z[:, :-1], lam, t, opt)
    with pytest.raises(ValueError, match="kernel: lam has shape"):
        fast_kernel.solve_c(data, z, lam[:2], t, opt)
    bad = fast_ipm.IPMBatch(**{**data.__dict__, "Vo": data.Vo[:2]})
    with pytest.raises(ValueError, match="kernel: Vo has shape"):
        fast_kernel.solve_c(bad, z, lam, t, opt)
    bad = fast_ipm.IPMBatch(**{**data.__dict__, "Gw": data.Gw[:, :3]})
    with pytest.raises(ValueError, match="kernel: Gw has shape"):
        fast_kernel.solve_c(bad, z, lam, t, opt)


# ---------------------------------------------------------------- honest records
def _independent_fallbacks(run: dict) -> int:
    """Sub-problems not answered by the batch, from the per-trial outcomes, minus the first step's (its
    horizons, answered by the cached IPOPT multistart: the step-0 entries of a trial)."""
    total = sum(sum(t["solve_outcomes"].values()) for t in run["trials"])
    fast = sum(t["solve_outcomes"].get("fast", 0) for t in run["trials"])
    return total - fast


def test_records_say_which_path_answered_and_warn_on_fallbacks():
    # positions-first: the fast path, backend recorded, the fallbacks counted
    pr = denied.DeniedAreaProblem(A_DI, B_DI, 0.1, 1, 1, 1, 4.0, 2.0, X0, 0.1, Ns_max=10)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FallbackWarning)
        res = run_study(pr, controller={"type": "robust_mpc", "solver": "fast"}, simulation={"trials": 1}).to_dict()
    run = res["runs"][0]
    assert run["controller"]["backend"] == ("c" if fast_ipm.compiled_available() else "numpy")
    first = len(res["featured_trial"]["plans"][0]["values"])           # the first step's horizons
    assert run["summary"]["fallbacks"] == _independent_fallbacks(run) - first
    assert run["summary"]["solve_outcomes"]["fast"] > 0
    # the velocity-first order: a layout the batch does not cover -> IPOPT for everything, recorded and warned
    P = np.eye(4)[[2, 3, 0, 1]]
    vf = denied.DeniedAreaProblem(P @ A_DI @ P.T, P @ B_DI, 0.1, 1, 1, 1, 4.0, 2.0, P @ X0, 0.1, position=[2, 3],
                                  Ns_max=10)
    if FastPMPCSolver(vf).supported:
        pytest.skip("the velocity-first layout is on the fast path")
    with pytest.warns(FallbackWarning, match=r"fell back from the fast path to IPOPT"):
        res = run_study(vf, controller={"type": "robust_mpc", "solver": "fast"}, simulation={"trials": 1}).to_dict()
    run = res["runs"][0]
    assert run["controller"]["backend"] == "ipopt"
    assert run["summary"]["fallbacks"] == _independent_fallbacks(run) > 0
    assert "fast" not in run["summary"]["solve_outcomes"]
    from io import StringIO

    from twostage.denied.result import summarize_denied_area
    buf = StringIO()
    summarize_denied_area(res, buf)
    fb = run["summary"]["fallbacks"]
    assert f"fast path         backend ipopt; {fb} of {fb} sub-problems fell back to IPOPT (100.0 %)" in buf.getvalue()


# ---------------------------------------------------------------- options act on both paths
def _first_step(pr, solver, **kw):
    ctrl = denied.RobustMPCController(pr, switch_rule="definition-5.2", solver=solver, **kw)
    ctrl.reset()
    ctrl.control(0, pr.x0)
    return ctrl


def test_controller_options_act_on_the_fast_path():
    # near the area: the first step has a confirmed infeasible horizon, so early_stop matters
    pr = denied.DeniedAreaProblem(A_DI, B_DI, 0.1, 1, 1, 1, 4.0, 2.0, [4.3, 0.0, -1.0, 1.0], 0.1, Ns_max=8)
    for kw in ({"early_stop": False, "n_starts": 2}, {"early_stop": True, "n_starts": 2},
               {"seed_starts": False, "n_starts": 2}):
        ref, fast = _first_step(pr, "ipopt", **kw), _first_step(pr, "fast", **kw)
        assert fast.solver.n_starts == 2
        a, b = ref.solves[0], fast.solves[0]
        assert [e["Ns"] for e in a] == [e["Ns"] for e in b]
        assert [e["feasible"] for e in a] == [e["feasible"] for e in b]
        assert [e["first_kind"] for e in a] == [e["first_kind"] for e in b]
        for ea, eb in zip(a, b):
            if ea["feasible"]:
                assert eb["value"] == pytest.approx(ea["value"], rel=1e-6)
        assert len(b) == (2 if kw.get("early_stop", True) else 8)    # infeasible from Ns = 2 on
    with pytest.raises(ConfigError, match="^solver: the FastPMPCSolver object was built with n_starts=6"):
        denied.RobustMPCController(pr, solver=FastPMPCSolver(pr), n_starts=3, build=False)


def test_docstring_names_the_default_solver():
    from twostage.defaults import PMPC_SOLVER
    doc = denied.RobustMPCController.__doc__
    assert f'``solver="{PMPC_SOLVER}"`` (the default' in doc


# ---------------------------------------------------------------- long horizons
def test_horizons_of_the_same_structure_share_one_ipopt_instance():
    """Blocks of vanishing maps are fixed at w = 0 (one definition, pmpc.kept_blocks, for both paths), so
    every h >= c of the dead-beat loop is the same CasADi instance; the own check uses the full lifted map."""
    from twostage.denied.pmpc import PMPCSolver, kept_blocks
    pr = denied.thesis_example(Ns_max=60)
    S = PMPCSolver(pr)
    S.build_all()
    assert len(S._nlps) == 2 * len(pr.horizons)
    assert len(S._solvers) <= 2 * 2                     # cold + warm, for h < c and for h >= c
    assert all(kept_blocks(pr.sets.lifted(h), pr.n) == [0, 1] for h in pr.horizons[1:])
    F = FastPMPCSolver(pr)
    assert all(F._kept_blocks(h) == kept_blocks(pr.sets.lifted(h), pr.n) for h in pr.horizons)
    r = S.solve_multistart(45, pr.x0, Ns=45)
    assert r.feasible and r.w.shape == (45, pr.n) and np.all(r.w[2:] == 0.0)
    assert S.violation(45, pr.x0, {"r": r.r_Ns, "s": r.r_s, "r0": r.r0i, "rN": r.r_N, "w": r.w}) <= pr.feas_tol
    # the membership with the full lifted map (every block), recomputed here
    np.testing.assert_allclose(r.r0i, r.r_Ns + pr.sets.lifted(45) @ r.w.ravel(), atol=1e-9)
