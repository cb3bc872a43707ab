"""Solver faults injected with monkeypatch (issue "Reliability", part 3): IPOPT failing, returning NaN or
hitting its iteration limit in (P7), (P-MPC) and the QC2QP fallback; cvxpy raising SolverError or
returning "infeasible_inaccurate"; the CVODES simulations failing or returning NaN; a controller
returning a non-finite control; no C compiler for (P9).  Each is caught and reported (result.json
field and summary line, or exit 3 with one line) and never marked as a success or a certificate.
"""
from __future__ import annotations

import copy
import json

import numpy as np
import pytest

import reliability_cases as rc
import twostage.qc2qp.fallback as nlpmod   # the IPOPT multi-start looks _nlp_solver up there
import twostage.qc2qp.p4 as qmod           # solve_p4 (and the solve_qc2qp it calls), _fast_p4
from twostage import SolverError
from twostage import denied as dmod
from twostage.timecostly import simulation as tmod   # simulate looks _arc_integrator up there


def strict_json(path):
    def reject(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(path.read_text(encoding="utf-8"), parse_constant=reject)


def solve(tmp_path, cfg, *extra):
    path = tmp_path / "cfg.yaml"
    path.write_text(rc.dump_yaml(cfg), encoding="utf-8")
    out = tmp_path / "out"
    code, stdout, err = rc.run_cli(["solve", str(path), "--out", str(out), "--no-plots", *extra])
    assert "Traceback" not in err
    res = strict_json(out / "result.json") if (out / "result.json").exists() else None
    return code, stdout, err, res


#: TC_BASE without the branch and bound over tf (tf_budget: 0): the tests below are about a fault in a scan
#: point's (EP2) or in the check of the answer, not about the proof over tf (tests/test_timecostly_tf_bound.py)
TC_NO_BB = dict(rc.TC_BASE, solver=dict(rc.TC_BASE["solver"], tf_budget=0))


@pytest.fixture(scope="module")
def tc_ref(tmp_path_factory):
    """The undisturbed CLI solve of TC_NO_BB (result.json), the reference of the fault tests below."""
    code, _, err, ref = solve(tmp_path_factory.mktemp("tc_ref"), TC_NO_BB)
    assert code == 0 and err == "", err
    return ref


def da_cfg(**controller):
    cfg = copy.deepcopy(rc.DA_BASE)
    cfg["controller"].update(controller)
    return cfg


def check_trials_honest(res):
    """Every trial's success is what its recorded states say (never a solver's claim)."""
    pd = res["problem_data"]
    Dp = np.array(pd["D_p"])
    for tr in res["trials"]:
        X = np.array(tr["states"])
        assert np.all(np.isfinite(X))
        norm = lambda x: float(np.sqrt(x[:2] @ Dp @ x[:2]))  # noqa: E731
        dist, term = norm(X[tr["switch_step"]]) - pd["d1"], norm(X[-1])
        ok = 0 <= dist <= res["simulation"]["switch_margin"] and term <= pd["d2"] and not tr["error"]
        assert tr["success"] == ok


# ----------------------------------------------------------------------------- (P7)
class _FaultyNLP:
    """Wraps a CasADi nlpsol: the output and the reported status are corrupted."""

    def __init__(self, S, mode):
        self.S, self.mode = S, mode

    def __call__(self, **kw):
        out = dict(self.S(**kw))
        x = np.array(out["x"], dtype=float)
        if self.mode == "nan":
            out["x"] = np.full_like(x, np.nan)
        else:                                   # max-iter / failure: a far-off, infeasible point
            out["x"] = x + 10.0
        return out

    def stats(self):
        st = dict(self.S.stats())
        st["return_status"] = {"nan": "Solve_Succeeded", "maxiter": "Maximum_Iterations_Exceeded",
                               "failed": "Infeasible_Problem_Detected"}[self.mode]
        return st


@pytest.mark.parametrize("mode", ["nan", "maxiter", "failed"])
def test_p7_ipopt_fault_is_a_failed_trial(tmp_path, monkeypatch, mode):
    orig = dmod.DeniedAreaProblem._p7_solver

    def faulty(self):
        S, ng = orig(self)
        return _FaultyNLP(S, mode), ng

    monkeypatch.setattr(dmod.DeniedAreaProblem, "_p7_solver", faulty)
    code, out, err, res = solve(tmp_path, da_cfg())
    assert code == 0 and err == ""
    tr = res["trials"][0]
    assert "(P7): IPOPT returned" in tr["error"] and not tr["success"] and not tr["target_reached"]
    assert res["summary"]["solver_failures"] == 1 and res["summary"]["success_rate"] == 0.0
    assert "SOLVER FAILURES   1 trial(s) stopped by a solver error" in out
    check_trials_honest(res)


# ----------------------------------------------------------------------------- (P-MPC)
def test_pmpc_ipopt_faults_are_detected_and_corrected(tmp_path, monkeypatch):
    """Every first IPOPT call of every (P-MPC) sub-problem is corrupted (NaN with 'Solve_Succeeded', an
    infeasible point with 'Maximum_Iterations_Exceeded' or 'Infeasible_Problem_Detected', in turn): the
    confirmation re-solves them; nothing NaN is applied; the outcomes are counted in result.json and
    the summary."""
    orig = dmod.PMPCSolver._call
    calls = {"n": 0}

    def faulty(self, h, x_j, z0, **kw):
        sol, info, z, lx, lg, st = orig(self, h, x_j, z0, **kw)
        if not kw.get("primary", True):
            return sol, info, z, lx, lg, st
        calls["n"] += 1
        k = calls["n"] % 3
        if k == 0:
            sol = {key: np.full_like(v, np.nan) for key, v in sol.items()}
            z = np.full_like(z, np.nan)
            info = dict(info, status="Solve_Succeeded")
        else:
            sol = dict(sol, r=sol["r"] * 0.5)
            z = z.copy()
            z[: len(sol["r"])] *= 0.5
            info = dict(info, status="Maximum_Iterations_Exceeded" if k == 1 else "Infeasible_Problem_Detected")
        return sol, info, z, lx, lg, st

    monkeypatch.setattr(dmod.PMPCSolver, "_call", faulty)
    # the IPOPT path (the fast path answers every sub-problem of this layout by its batch, first step included)
    code, out, err, res = solve(tmp_path, da_cfg(Ns_max=6, solver="ipopt"))
    assert code == 0 and err == "" and calls["n"] > 10
    outcomes = res["summary"]["solve_outcomes"]
    assert outcomes.get("ipopt", 0) == 0 and outcomes.get("corrected", 0) > 0      # no first solve trusted
    assert f"corrected {outcomes['corrected']}" in out
    check_trials_honest(res)
    assert res["recheck"]["dynamics_ok"] and res["recheck"]["all_w_in_W"]


def test_non_finite_control_is_a_failed_trial(tmp_path, monkeypatch):
    monkeypatch.setattr(dmod.DeniedAreaProblem, "outer_control", lambda self, x, k, r: np.full(self.m, np.nan))
    cfg = copy.deepcopy(rc.DA_BASE)
    cfg["controller"] = {"type": "nominal", "Ns_max": 8, "inner_steps": 5, "Ns": 7}
    code, out, err, res = solve(tmp_path, cfg)
    assert code == 0 and err == ""
    tr = res["trials"][0]
    assert "non-finite control at step 0" in tr["error"] and not tr["success"]
    assert tr["switch_reason"].startswith("solver failure:")
    assert "SOLVER FAILURES" in out
    check_trials_honest(res)


# ----------------------------------------------------------------------------- QC2QP NLP fallback
def _positive_gap_p4():
    from test_qc2qp import p4_matrices, random_p4

    G1, G2 = p4_matrices(1)
    M, q = random_p4(1, 116, 0.963811135261588)
    return M, q, G1, G2, 2.0394687748050404, 0.4334163837581057   # Property I+: Algorithm 1's fallback


class _FaultyIpopt:
    def __init__(self, S, mode):
        self.S, self.mode = S, mode

    def __call__(self, **kw):
        if self.mode == "raise":
            raise RuntimeError("Error in Function::call for 'qc2qp_nlp' [IpoptInterface]: failed")
        out = self.S(**kw)
        x = np.array(out["x"])
        if self.mode == "nan":
            return {"x": x * np.nan}
        return {"x": np.asarray(kw["x0"], float).reshape(x.shape)}   # max-iter at once: stuck at the start


@pytest.mark.parametrize("mode", ["raise", "nan", "maxiter"])
def test_qc2qp_nlp_fallback_faults(monkeypatch, mode):
    data = _positive_gap_p4()
    ref = qmod.solve_p4(*data, fast=False)
    assert ref.method == "nlp_fallback" and not ref.strong_duality
    orig = nlpmod._nlp_solver
    monkeypatch.setattr(nlpmod, "_nlp_solver", lambda n: _FaultyIpopt(orig(n), mode))
    if mode in ("raise", "nan"):
        with pytest.raises(SolverError, match="IPOPT found no feasible point from any start"):
            qmod.solve_p4(*data, fast=False)
        return
    res = qmod.solve_p4(*data, fast=False)            # a feasible start, not optimal: reported as such
    assert not res.strong_duality and "not certified" in res.message
    assert res.value >= ref.value - 1e-9


# ----------------------------------------------------------------------------- cvxpy
def _cvxpy_fault(monkeypatch, mode, *, first: int | None = None):
    import cvxpy as cp

    orig = cp.Problem.solve
    state = {"n": 0}

    def faulty(self, *a, **k):
        state["n"] += 1
        if first is not None and state["n"] > first:
            return orig(self, *a, **k)
        if mode == "error":
            raise cp.error.SolverError("Solver 'CLARABEL' failed. Try another solver.")
        value = orig(self, *a, **k)
        self._status = "infeasible_inaccurate"
        return value

    monkeypatch.setattr(cp.Problem, "solve", faulty)
    return state


@pytest.mark.parametrize("mode, message", [("error", r"\(P4-1\): CLARABEL failed"),
                                           ("inaccurate", r"\(P4-1\) is infeasible_inaccurate")])
def test_cvxpy_faults_in_algorithm_1(monkeypatch, mode, message):
    from test_qc2qp import p4_matrices, random_p4

    G1, G2 = p4_matrices(1)
    M, q = random_p4(1, 0, 3.0)
    _cvxpy_fault(monkeypatch, mode)
    with pytest.raises(SolverError, match=message):
        qmod.solve_p4(M, q, G1, G2, 1.0, 1.5, fast=False)


@pytest.mark.parametrize("mode, message", [("error", "SDP relaxation (SP): CLARABEL failed"),
                                           ("inaccurate", "SDP relaxation (SP) is infeasible_inaccurate")])
def test_cvxpy_faults_in_the_sdp(monkeypatch, mode, message):
    from test_qc2qp import random_instance

    inst, _, _ = random_instance(2, "ellipsoid", 0)
    _cvxpy_fault(monkeypatch, mode)
    with pytest.raises(SolverError, match=message.replace("(", r"\(").replace(")", r"\)")):
        qmod.solve_qc2qp(*inst)


def _no_fast_path(monkeypatch):
    monkeypatch.setattr(qmod, "_fast_p4", lambda *a, **k: None)   # every (EP2) through cvxpy


def _no_reduced_retry(monkeypatch):
    """No retry of a failed full (EP2) in the reduced form (which does not go through cvxpy)."""
    from twostage.timecostly.solver import TimeCostlySolver

    monkeypatch.setattr(TimeCostlySolver, "_retry_reduced", lambda self, tf: None)


def test_cvxpy_fault_at_some_scan_points_is_reported(tmp_path, monkeypatch):
    _no_fast_path(monkeypatch)
    _no_reduced_retry(monkeypatch)
    _cvxpy_fault(monkeypatch, "error", first=2)        # the first two (EP2) solves fail
    code, out, err, res = solve(tmp_path, TC_NO_BB)
    assert code == 0 and err == ""
    failed = res["scan_certificates"]["failed"]
    assert len(failed) == 2 and all("CLARABEL failed" in f["error"] for f in failed)
    assert "FAILED (EP2) solves     2 scan point(s) dropped" in out
    assert res["certificate"]["strong_duality"] == res["certificate"]["details"]["verification"]["certified"]


def test_cvxpy_fault_at_some_scan_points_is_answered_by_the_reduced_form(tmp_path, monkeypatch, tc_ref):
    """The same faults with the retry: those two points are answered by the reduced (EP2), certified, and no
    point is dropped; the answer is the one of the undisturbed solve (both without the branch and bound)."""
    ref = tc_ref
    _no_fast_path(monkeypatch)
    _cvxpy_fault(monkeypatch, "error", first=2)
    code, out, err, res = solve(tmp_path, TC_NO_BB)
    assert code == 0 and err == "" and res["scan_certificates"]["failed"] == []
    assert res["cost_total"] == pytest.approx(ref["cost_total"], rel=1e-9)
    assert res["tf"] == pytest.approx(ref["tf"], rel=1e-6)


def test_cvxpy_fault_everywhere_is_exit_3(tmp_path, monkeypatch):
    _no_fast_path(monkeypatch)
    _no_reduced_retry(monkeypatch)
    _cvxpy_fault(monkeypatch, "inaccurate")
    code, out, err, res = solve(tmp_path, rc.TC_BASE)
    assert code == 3 and res is None
    line = rc.one_line(err)
    assert line.startswith("twostage: solver error: (EP2) failed at every scan point; first: (EP2) at tf =")
    assert "infeasible_inaccurate" in line


# ----------------------------------------------------------------------------- time-costly simulation
def _faulty_integrator(monkeypatch, mode):
    orig = tmod._arc_integrator

    def faulty(*a, **k):
        F = orig(*a, **k)
        if mode == "nan" and k.get("hamiltonian"):
            return F                         # NaN from the inner arc only (its output is the trajectory)

        def call(**kw):
            if mode == "raise":
                raise RuntimeError('cvodes_interface.cpp:403: CVode returned "CV_TOO_MUCH_WORK".')
            out = F(**kw)
            return {"xf": np.array(out["xf"]) * np.nan, "qf": np.array(out["qf"])}
        return call

    monkeypatch.setattr(tmod, "_arc_integrator", faulty)


@pytest.mark.parametrize("mode", ["raise", "nan"])
def test_time_costly_simulation_fault_is_checked_by_the_exact_propagation(tmp_path, monkeypatch, mode, tc_ref):
    """A CVODES failure (an exception or NaN) does not turn the answer into an error: the optimal controls
    are checked by the exact matrix-exponential propagation instead, and result.json and the summary say so."""
    ref = tc_ref
    _faulty_integrator(monkeypatch, mode)
    code, out, err, res = solve(tmp_path, TC_NO_BB)
    assert code == 0 and err == "", err
    assert res["checks"]["simulation"] == "expm" and res["checks"]["ok"]
    assert "exact matrix-exponential propagation" in out
    assert res["cost_total"] == ref["cost_total"] and res["checks"]["cost_rel_error"] <= 1e-9


@pytest.mark.parametrize("mode", ["raise", "nan"])
def test_time_costly_check_faults_everywhere_are_exit_3(tmp_path, monkeypatch, mode):
    """Neither check applies (CVODES fails and so does the propagation): exit 3, one line naming the check."""
    _faulty_integrator(monkeypatch, mode)

    def no_propagation(*a, **k):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr("twostage.timecostly.solver.propagate", no_propagation)
    code, out, err, res = solve(tmp_path, TC_NO_BB)
    assert code == 3 and res is None
    assert rc.one_line(err).startswith("twostage: solver error: check of the optimal controls at tf =")


# ----------------------------------------------------------------------------- (P9) without a compiler
def test_p9_without_a_compiler_falls_back_and_says_so(tmp_path, monkeypatch):
    """TWOSTAGE_CC=none: the quadrotor experiment runs (P9) interpreted; result.json and the summary
    say so, and the warning is recorded."""
    from twostage import codegen

    from twostage.config import load_config
    from twostage.examples import example_path

    monkeypatch.setenv(codegen.ENV_CC, "none")
    codegen.reset_warnings()
    cfg = load_config(example_path("thesis-ch6"))
    cfg["model"]["identification"]["duration"] = 15           # a shorter identification: half the run time
    path = tmp_path / "ch6.yaml"
    path.write_text(rc.dump_yaml(cfg), encoding="utf-8")
    out_dir = tmp_path / "q"
    code, out, err = rc.run_cli(["solve", str(path), "--trials", "1", "--no-plots", "--out", str(out_dir)])
    assert code == 0 and "Traceback" not in err
    res = strict_json(out_dir / "result.json")
    text = json.dumps(res)
    assert '"backend": "interpreted"' in text.replace("'", '"')
    assert any(w["category"] == "CodegenWarning" and "no C compiler" in w["message"] for w in res["warnings"])
    assert "(P9) interpreted" in out and "CodegenWarning" in out
