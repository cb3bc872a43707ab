"""FastPMPCSolver against PMPCSolver: the same decisions and plan costs on the same trials, the same own
check, both interior-point backends, and the IPOPT/oracle fallback (no timings are asserted)."""
import math

import numpy as np
import pytest

from twostage import denied
from twostage.denied.fast_pmpc import FastPMPCSolver
from twostage.denied.pmpc import PMPCSolver
from twostage.errors import ConfigError
from twostage.sets import Polytope

NS_MAX = 20


def _run(pr, controller, seed):
    rec = denied.simulate_trial(pr, None, denied.UniformSampler(pr.W), np.random.default_rng(seed),
                                controller=controller)
    return rec, [p.Ns_star for p in controller.plans], [dict(p.values) for p in controller.plans]


def _fast_controller(pr, rule="planned", **kw):
    """The fast path with FastPMPCSolver options ``kw`` (a solver object; build=True builds it)."""
    return denied.RobustMPCController(pr, switch_rule=rule, solver=FastPMPCSolver(pr, **kw))


def _assert_same_decisions(ref, fast):
    (r1, ns1, v1), (r2, ns2, v2) = ref, fast
    assert r2.switch_step == r1.switch_step
    assert ns2 == ns1                                 # Ns* at every step (None at the switch)
    assert r2.success == r1.success
    assert r2.cost == pytest.approx(r1.cost, rel=1e-6)
    for a, b in zip(v1, v2):                          # J_MPC(Ns) of every candidate, every step
        assert set(a) == set(b)
        for k in a:
            if math.isfinite(a[k]):
                assert b[k] == pytest.approx(a[k], rel=1e-6)
            else:
                assert not math.isfinite(b[k])


@pytest.fixture(scope="module")
def thesis():
    return denied.thesis_example(Ns_max=NS_MAX)


@pytest.fixture(scope="module")
def reference(thesis):
    return denied.RobustMPCController(thesis, switch_rule="planned", solver="ipopt")


@pytest.mark.parametrize("seed", [0, 1])
def test_same_decisions_as_ipopt(thesis, reference, seed):
    fast = _fast_controller(thesis)
    ref = _run(thesis, reference, seed)
    out = _run(thesis, fast, seed)
    _assert_same_decisions(ref, out)
    S = fast.solver
    assert S.n_fast > 0
    outcomes = {e["outcome"] for e in S.log}
    assert "fast" in outcomes


def test_check_and_value_are_pmpcsolvers(thesis):
    """Every batch answer: its violation and value are PMPCSolver.violation / objective of its point."""
    S = FastPMPCSolver(thesis)
    x0 = thesis.x0
    first = S.solve_multistart(1, x0, Ns=1)
    assert first.outcome == "fast"                    # the first step's multistart is a batch too
    for h in thesis.horizons[1:]:
        S.solve(h, x0, Ns=h)
    x1 = thesis.Ad @ x0 + thesis.Bd @ thesis.outer_control(x0, 16, S.solve(16, x0, Ns=16).r_Ns) + 0.05
    checked = 0
    for h in thesis.horizons:
        if 1 + h > thesis.Ns_max:
            continue
        r = S.solve(h, x1, Ns=1 + h)
        if r.outcome != "fast":
            continue
        sol = dict(r=r.r_Ns, s=r.r_s, r0=r.r0i, rN=r.r_N, w=r.w)
        assert r.w.shape == (h, thesis.n)
        assert r.violation == pytest.approx(PMPCSolver.violation(S, h, x1, sol), abs=1e-12)
        assert r.violation <= thesis.feas_tol
        assert r.value == pytest.approx(PMPCSolver.objective(S, h, x1, sol), rel=1e-12)
        assert np.allclose(r.z, S.pack(r.r_Ns, r.r_s, r.r0i, r.r_N, r.w))
        checked += 1
    assert checked >= len(thesis.horizons) - 2


def test_backends_agree(thesis):
    from twostage import codegen
    if codegen.find_compiler() is None:
        pytest.skip("no C compiler: only the numpy backend runs")
    st = FastPMPCSolver(thesis).ipm_solver.status
    assert st == "c", f"a compiler exists but the generated solver did not build: {st}"
    out = {}
    for backend in ("c", "numpy"):
        S = FastPMPCSolver(thesis, backend=backend)
        x0 = thesis.x0
        S.solve_multistart(1, x0, Ns=1)
        for h in thesis.horizons[1:]:
            S.solve(h, x0, Ns=h)
        x1 = x0 + np.array([0.2, -0.5, -0.3, 0.4])
        out[backend] = {h: S.solve(h, x1, Ns=1 + h) for h in thesis.horizons if 1 + h <= thesis.Ns_max}
    for h, rc in out["c"].items():
        rn = out["numpy"][h]
        assert rc.outcome == rn.outcome == "fast"
        assert rc.value == pytest.approx(rn.value, rel=1e-9)
        assert np.allclose(rc.r_Ns, rn.r_Ns, atol=1e-6)


def test_fallback_is_ipopt_with_the_same_decisions(thesis, reference):
    """An interior point that never converges: every horizon goes to PMPCSolver.solve."""
    fast = _fast_controller(thesis, ipm_options={"max_iter": 0, "acceptable": 0.0})
    ref = _run(thesis, reference, 2)
    out = _run(thesis, fast, 2)
    _assert_same_decisions(ref, out)
    assert fast.solver.n_fast == 0 and fast.solver.n_fallback > 0
    assert {e["outcome"] for e in fast.solver.log} <= {"ipopt", "warm-retry", "corrected"}


def test_infeasibility_is_confirmed_by_the_oracle(thesis):
    """Definition 5.2 ends the outer stage at a confirmed infeasible Ns (the exact oracle's margin)."""
    ref = denied.RobustMPCController(thesis, switch_rule="definition-5.2", solver="ipopt")
    fast = _fast_controller(thesis, rule="definition-5.2")
    a, b = _run(thesis, ref, 0), _run(thesis, fast, 0)
    _assert_same_decisions(a, b)
    assert fast.switch_reason == ref.switch_reason
    assert "confirmed infeasible" in fast.switch_reason
    assert fast.solver.n_confirmed_infeasible == ref.solver.n_confirmed_infeasible >= 1


def _other_problems():
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    Q, _ = np.linalg.qr(np.random.default_rng(0).standard_normal((4, 4)))
    V = np.array([[a, b, c, d] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1) for d in (-1, 1)]) * 0.07 @ Q.T
    return {
        "3-D": denied.example_3d(Ns_max=8),
        "polytope W": denied.DeniedAreaProblem(A=A, B=B, Ts=0.1, Q=np.eye(4), R=np.eye(2), D_p=np.eye(2), d1=4.0,
                                               d2=2.0, x0=[10.0, 0.0, 2.0, -5.0], W=Polytope(V), Ns_max=12),
        "ellipse D_p": denied.DeniedAreaProblem(A=A, B=B, Ts=0.1, Q=np.diag([1, 2, 0.5, 0.5]), R=np.eye(2),
                                                D_p=[[1.0, 0.3], [0.3, 0.6]], d1=4.0, d2=2.0, x0=[9.0, 3.0, 1.0, -4.0],
                                                W=0.08, Ns_max=12),
    }


@pytest.mark.parametrize("name", ["3-D", "polytope W", "ellipse D_p"])
def test_other_problems_same_decisions(name):
    pr = _other_problems()[name]
    ref = denied.RobustMPCController(pr, switch_rule="planned", solver="ipopt")
    fast = _fast_controller(pr)
    _assert_same_decisions(_run(pr, ref, 0), _run(pr, fast, 0))
    assert fast.solver.n_fast > 0


def test_structure_and_options(thesis):
    S = FastPMPCSolver(thesis)
    assert S._horizon(1).blocks == [0] and S._horizon(1).nu == 2          # h < c: reachable set, one block
    assert all(S._horizon(h).blocks == [0, 1] for h in thesis.horizons[1:])   # dead-beat blocks dropped
    assert S.nz == 4 + 2 + 2 * 4 + 4 and S.q == 2
    with pytest.raises(ConfigError, match="^ipm_options: unknown"):
        FastPMPCSolver(thesis, ipm_options={"nope": 1})
    with pytest.raises(ConfigError, match="^backend:"):
        FastPMPCSolver(thesis, backend="fortran")


# ---------------------------------------------------------------- RobustMPCController(solver=...)
@pytest.fixture(scope="module")
def thesis_ch5():
    """The thesis-ch5 example as configured (Ns_max = 30)."""
    return denied.thesis_example()


def test_solver_keyword_same_decisions_on_thesis_ch5(thesis_ch5):
    """solver="fast" and solver="ipopt": the same switch step, Ns* at every step, plan costs (1e-6 rel)."""
    pr = thesis_ch5
    ipopt = denied.RobustMPCController(pr, switch_rule="planned", solver="ipopt")
    fast = denied.RobustMPCController(pr, switch_rule="planned", solver="fast")
    assert type(ipopt.solver) is PMPCSolver and type(fast.solver) is FastPMPCSolver
    assert (ipopt.solver_name, fast.solver_name) == ("ipopt", "fast")
    assert fast.solver._step0                       # build=True: the first step from x0 is computed
    for seed in (0, 1, 2):
        ref, out = _run(pr, ipopt, seed), _run(pr, fast, seed)
        _assert_same_decisions(ref, out)
        costs_ref, costs = [p.cost for p in ipopt.plans], [p.cost for p in fast.plans]
        assert len(costs) == len(costs_ref)
        for a, b in zip(costs_ref, costs):
            assert (a is None) == (b is None)
            if a is not None:
                assert b == pytest.approx(a, rel=1e-6)
        assert fast.solver.n_fast > 0 and fast.false_infeasible == ipopt.false_infeasible == 0


def test_solver_keyword_errors_and_default(thesis):
    import inspect

    from twostage.defaults import PMPC_SOLVER, PMPC_SOLVERS
    from twostage.denied.study import make_controller_factory

    for bad, msg in (("fsat", "^solver: must be one of fast, ipopt, got 'fsat'; did you mean 'fast'\\?$"),
                     (3, "^solver: must be one of fast, ipopt or a PMPCSolver, got int$"),
                     (PMPCSolver(denied.thesis_example(Ns_max=8)), "^solver: the solver object is for another")):
        with pytest.raises(ConfigError, match=msg) as err:
            denied.RobustMPCController(thesis, solver=bad, build=False)
        assert "\n" not in str(err.value)
    assert PMPC_SOLVER in PMPC_SOLVERS
    sig = inspect.signature(denied.RobustMPCController)
    assert sig.parameters["solver"].default == PMPC_SOLVER
    ctrl = denied.RobustMPCController(thesis, build=False)
    assert ctrl.solver_name == PMPC_SOLVER
    assert type(ctrl.solver) is {"fast": FastPMPCSolver, "ipopt": PMPCSolver}[PMPC_SOLVER]
    assert make_controller_factory({"type": "robust_mpc"}).keywords["solver"] == PMPC_SOLVER
    own = PMPCSolver(thesis)
    assert denied.RobustMPCController(thesis, solver=own, build=False).solver is own
    assert denied.RobustMPCController(thesis, solver=own, build=False).solver_name == "PMPCSolver"


def test_config_solver_key_and_result_record():
    from twostage.config.denied_area import SCHEMA, build_denied_area
    from twostage.config.loader import load_config
    from twostage.defaults import PMPC_SOLVER
    from twostage.denied.study import run_study
    from twostage.examples import example_path

    cfg = load_config(example_path("thesis-ch5"))
    assert SCHEMA.lookup("controller.solver").default_text() == PMPC_SOLVER
    for value, msg in (("fsat", "^controller.solver: must be one of fast, ipopt, got 'fsat'"),
                       (["fast"], "^controller.solver: must be one of fast, ipopt")):
        with pytest.raises(ConfigError, match=msg) as err:
            build_denied_area(dict(cfg, controller=dict(cfg["controller"], solver=value)))
        assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="^controller.solver: only for type robust_mpc, not nominal$"):
        build_denied_area(dict(cfg, controller={"type": "nominal", "solver": "fast"}))
    problem, settings = build_denied_area(dict(cfg, controller=dict(cfg["controller"], Ns_max=8)))
    assert "solver" not in settings["controller"]            # not given: the study fills in the default
    assert run_study(problem, controller=settings["controller"],
                     simulation={"trials": 1}).to_dict()["runs"][0]["controller"]["solver"] == PMPC_SOLVER
    cfg["controller"] = dict(cfg["controller"], Ns_max=8, solver="fast")
    cfg["simulation"] = {"trials": 1, "compare_rules": True}
    problem, settings = build_denied_area(cfg)
    res = run_study(problem, **settings).to_dict()
    assert [r["controller"]["solver"] for r in res["runs"]] == ["fast", "fast"]
    assert res["controller"]["solver"] == "fast"


def test_first_step_batch_equals_ipopt_multistart(thesis):
    """The first step (every horizon from the boundary-angle cold starts in one batch, the best checked answer
    each) against PMPCSolver's first step (IPOPT: the multistart, then the warm-Ns chain): the same values at
    every candidate horizon, and each batch value is PMPCSolver.objective of its own point."""
    S = FastPMPCSolver(thesis)
    ref = PMPCSolver(thesis)
    x0 = np.asarray(thesis.x0, float)
    prev = None
    for h in thesis.horizons:
        r = S.solve(h, x0, Ns=h)
        assert r.outcome == "fast" and r.first_kind == "cold"
        if prev is None:
            q = ref.solve_multistart(h, x0, Ns=h)
        else:
            q = ref.solve(h, x0, start=ref.convert_start(prev, h, kind="warm-Ns"), Ns=h)
        prev = q
        assert q.feasible and r.feasible
        assert r.value == pytest.approx(q.value, rel=1e-6)
        sol = dict(r=r.r_Ns, s=r.r_s, r0=r.r0i, rN=r.r_N, w=r.w)
        assert r.value == pytest.approx(PMPCSolver.objective(S, h, x0, sol), rel=1e-12)
    assert S.first_batch_times and S.n_fallback == 0
