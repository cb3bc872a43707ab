"""Issue 20, honest records and loud builds of the fast (P-MPC) path.

* the generated (P-MPC) solver (:mod:`twostage.denied.ipm` on :mod:`twostage.denied.pmpc_model`) builds
  wherever a compiler exists (a build failure fails here, it does not skip), its source compiles with
  ``-Wall -Werror``, a compile error is a warning with the compiler's first error line (the shape checks and
  the C = numpy test of the method are in ``tests/test_generic_ipm.py``);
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
from twostage.denied import ipm
from twostage.denied.fast_pmpc import FastPMPCSolver
from twostage.denied.study import FallbackWarning, run_study
from twostage.errors import ConfigError

A_DI = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
B_DI = np.vstack([np.zeros((2, 2)), np.eye(2)])
X0 = np.array([10.0, 0.0, 2.0, -5.0])


# ---------------------------------------------------------------- loud builds
def test_generated_solver_builds_where_a_compiler_exists():
    """With a compiler the generated (P-MPC) solver must build: a failure fails here, it does not skip."""
    pr = denied.DeniedAreaProblem(A=A_DI, B=B_DI, Ts=0.1, Q=1, R=1, D_p=1, d1=4.0, d2=2.0, x0=X0, W=0.1, Ns_max=6)
    S = FastPMPCSolver(pr)
    if codegen.find_compiler() is None:
        assert S.ipm_solver.status == "no C compiler" and S.backend_name == "numpy"
    else:
        assert S.ipm_solver.status == "c" and S.backend_name == "c"


def test_generated_pmpc_source_compiles_with_warnings_as_errors(tmp_path):
    cc = codegen.find_compiler()
    if cc is None:
        pytest.skip("no C compiler")
    pr = denied.DeniedAreaProblem(A=A_DI, B=B_DI, Ts=0.1, Q=1, R=1, D_p=1, d1=4.0, d2=2.0, x0=X0, W=0.1, Ns_max=6)
    src = tmp_path / "pmpc.c"
    src.write_text(FastPMPCSolver(pr).model.model.source())
    # CasADi's generated functions leave parameters unused (-Wextra); the driver is clean under -Wextra too
    for extra in (["-Wall", "-Werror"], ["-Wall", "-Wextra", "-Wno-unused-parameter", "-Werror"]):
        proc = subprocess.run([cc, *ipm.DRIVER_FLAGS, *extra, f"-I{codegen.casadi_include_dir()}", str(src), "-o",
                               str(tmp_path / "pmpc.so"), "-lm"], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[:2000]


def test_compile_error_is_a_warning_with_the_first_error_line(monkeypatch):
    if codegen.find_compiler() is None:
        pytest.skip("no C compiler")
    broken = ipm.DRIVER_SOURCE.replace("static double ipm_merit(", "static double ipm_merit(int oops oops,", 1)
    monkeypatch.setattr(ipm, "DRIVER_SOURCE", broken)
    monkeypatch.setattr(ipm, "_LIBS", {})
    pr = denied.DeniedAreaProblem(A=A_DI, B=B_DI, Ts=0.1, Q=1, R=1, D_p=1, d1=4.0, d2=2.0, x0=X0, W=0.1, Ns_max=6)
    with pytest.warns(ipm.IPMBuildWarning, match=r"compile error: .*error.*; using the numpy backend"):
        S = FastPMPCSolver(pr)
        status = S.ipm_solver.status
    assert status.startswith("compile error: ") and "error" in status[len("compile error: "):]
    assert "\n" not in status
    assert S.backend_name == "numpy"


# ---------------------------------------------------------------- honest records
def _independent_fallbacks(run: dict) -> int:
    """Sub-problems not answered by the batch, from the per-trial outcomes (the first step's included: its
    multistart is a batch too)."""
    total = sum(sum(t["solve_outcomes"].values()) for t in run["trials"])
    fast = sum(t["solve_outcomes"].get("fast", 0) for t in run["trials"])
    return total - fast


def test_records_say_which_path_answered_and_warn_on_fallbacks():
    # positions-first: the fast path, backend recorded, the fallbacks counted
    pr = denied.DeniedAreaProblem(A=A_DI, B=B_DI, Ts=0.1, Q=1, R=1, D_p=1, d1=4.0, d2=2.0, x0=X0, W=0.1, Ns_max=10)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FallbackWarning)
        res = run_study(pr, controller={"type": "robust_mpc", "solver": "fast"}, simulation={"trials": 1}).to_dict()
    run = res["runs"][0]
    assert run["controller"]["backend"] == ("c" if codegen.find_compiler() else "numpy")
    assert run["summary"]["fallbacks"] == _independent_fallbacks(run)
    assert run["summary"]["solve_outcomes"]["fast"] > 0
    # the velocity-first order: on the fast path too (issue 20), recorded as such
    P = np.eye(4)[[2, 3, 0, 1]]
    vf = denied.DeniedAreaProblem(A=P @ A_DI @ P.T, B=P @ B_DI, Ts=0.1, Q=1, R=1, D_p=1, d1=4.0, d2=2.0, x0=P @ X0,
                                  W=0.1, position=[2, 3], Ns_max=10)
    assert FastPMPCSolver(vf).supported
    with warnings.catch_warnings():
        warnings.simplefilter("error", FallbackWarning)
        res = run_study(vf, controller={"type": "robust_mpc", "solver": "fast"}, simulation={"trials": 1}).to_dict()
    run = res["runs"][0]
    assert run["controller"]["backend"] == ("c" if codegen.find_compiler() else "numpy")
    assert run["summary"]["solve_outcomes"]["fast"] > 0


def test_fallbacks_are_counted_printed_and_warned(monkeypatch):
    """A batch that never converges (max_iter 0): every sub-problem goes to IPOPT, the first step's included."""
    monkeypatch.setitem(ipm.IPM_OPTIONS, "max_iter", 0)
    monkeypatch.setitem(ipm.IPM_OPTIONS, "rescue_iter", 0)       # no rescue iterations either
    pr = denied.DeniedAreaProblem(A=A_DI, B=B_DI, Ts=0.1, Q=1, R=1, D_p=1, d1=4.0, d2=2.0, x0=X0, W=0.1, Ns_max=10)
    with pytest.warns(FallbackWarning, match=r"fell back from the fast path to IPOPT"):
        res = run_study(pr, controller={"type": "robust_mpc", "solver": "fast"}, simulation={"trials": 1}).to_dict()
    run = res["runs"][0]
    assert run["summary"]["fallbacks"] == _independent_fallbacks(run) == sum(run["summary"]["solve_outcomes"].values())
    assert "fast" not in run["summary"]["solve_outcomes"]
    from io import StringIO

    from twostage.denied.result import summarize_denied_area
    buf = StringIO()
    summarize_denied_area(res, buf)
    fb = run["summary"]["fallbacks"]
    total = _independent_fallbacks(run)
    backend = run["controller"]["backend"]
    assert f"fast path         backend {backend}; {fb} of {total} sub-problems fell back to IPOPT" in buf.getvalue()


# ---------------------------------------------------------------- options act on both paths
def _first_step(pr, solver, **kw):
    ctrl = denied.RobustMPCController(pr, switch_rule="definition-5.2", solver=solver, **kw)
    ctrl.reset()
    ctrl.control(0, pr.x0)
    return ctrl


def test_controller_options_act_on_the_fast_path():
    # near the area: the first step has a confirmed infeasible horizon, so early_stop matters
    pr = denied.DeniedAreaProblem(A=A_DI, B=B_DI, Ts=0.1, Q=1, R=1, D_p=1, d1=4.0, d2=2.0, x0=[4.3, 0.0, -1.0, 1.0],
                                  W=0.1, Ns_max=8)
    for kw in ({"early_stop": False, "n_starts": 2}, {"early_stop": True, "n_starts": 2},
               {"seed_starts": False, "n_starts": 2}):
        ref, fast = _first_step(pr, "ipopt", **kw), _first_step(pr, "fast", **kw)
        assert fast.solver.n_starts == 2
        a, b = ref.solves[0], fast.solves[0]
        assert [e["Ns"] for e in a] == [e["Ns"] for e in b]
        assert [e["feasible"] for e in a] == [e["feasible"] for e in b]
        for ea, eb in zip(a, b):
            if ea["feasible"]:                # the batch's multistart: cold starts at every horizon
                assert eb["value"] == pytest.approx(ea["value"], rel=1e-6)
                assert (eb["outcome"], eb["first_kind"]) == ("fast", "cold")
            else:                             # no batch answer: IPOPT's multistart confirmed the infeasibility
                assert eb["outcome"] == ea["outcome"] == "infeasible"
        assert len(b) == (2 if kw.get("early_stop", True) else 8)    # infeasible from Ns = 2 on
    with pytest.raises(ConfigError, match="^solver: the FastPMPCSolver object was built with n_starts=6"):
        denied.RobustMPCController(pr, solver=FastPMPCSolver(pr), n_starts=3, build=False)


def test_compiled_check_equals_its_definition_on_reused_buffers():
    """The own check (compiled once per batch size, its arrays bound once): every row equals the CasADi
    definition's value, a smaller batch is padded, an earlier call's answer is not overwritten by a later
    one, and a point or parameter block of the wrong width is refused."""
    pr = denied.DeniedAreaProblem(A=A_DI, B=B_DI, Ts=0.1, Q=1, R=1, D_p=1, d1=4.0, d2=2.0, x0=X0, W=0.1, Ns_max=8)
    S = FastPMPCSolver(pr)
    S.build_all()
    hs = [S._horizon(h) for h in pr.horizons]
    B, chk = len(hs), S.checker
    rng = np.random.default_rng(3)
    S._check(hs, pr.x0, rng.normal(size=(B, S.nz)))             # packs the horizons' parameters
    params = S._packed[("check",) + tuple(H.h for H in hs)].copy()
    params[:, chk.par.slices["x"]] = pr.x0
    pts, other = rng.normal(size=(2, B, 3 * pr.n + pr.p + S.q * pr.n))
    small = chk.evaluate(other[:B - 2], params[:B - 2], size=B)
    full = chk.evaluate(pts, params, size=B)

    def ref(P, k):
        return np.array([[float(v) for v in chk.value_fn(P[i], params[i])] for i in range(k)])

    for (viol, value), r in ((full, ref(pts, B)), (small, ref(other, B - 2))):
        np.testing.assert_allclose(viol, r[:, 0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(value, r[:, 1], rtol=1e-12, atol=1e-12)
    if codegen.find_compiler() is not None:
        with pytest.raises(ValueError, match="pmpc check: points"):
            chk.evaluate(pts[:, :-1], params, size=B)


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
