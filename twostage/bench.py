"""Benchmark runner: solver timings side by side, in one process, on the same instances.

Every suite times its contenders interleaved (the order rotates each round) after a warm-up
call per contender and instance, and reports the median, min and max seconds per call, the
ratio of each contender's median to the suite's reference contender, and whether the
contender agrees with the reference on every instance (a fast wrong answer is reported as
wrong). Benchmarks are not tests: the test suite only checks structure and agreement.

Suites are registered in :data:`SUITES` (name -> factory); a factory returns a :class:`Suite`.
"""
from __future__ import annotations

import importlib.util

import csv
import json
import os
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import casadi as ca
import numpy as np

from twostage import campaign, codegen, denied
from twostage.config.loader import load_config
from twostage.defaults import PMPC_SOLVER
from twostage.environment import environment
from twostage.errors import ConfigError
from twostage.examples import example_path
from twostage.linear import discretize_zoh, double_integrator
from twostage.parallel import make_executor
from twostage.qc2qp import solve_p4
from twostage.quadrotor.integrate import rk4_step
from twostage.quadrotor.models import dynamics, hover_rotor_speed, hover_state, hummingbird_params
from twostage.quadrotor.p9 import thesis_example as p9_thesis_example
from twostage.quadrotor.p9_timing import COLD_FLUSH_BYTES as P9_COLD_FLUSH_BYTES
from twostage.results import save_figures
from twostage.sets import MinkowskiSumOfMaps, Polytope, inner_transition_maps
from twostage.timecostly import TimeCost, TimeCostlyProblem, TimeCostlySolver


@dataclass
class Timed:
    """A contender's answer together with the times it measured itself (e.g. per MPC step)."""

    answer: Any
    times: list[float]


class Skip(Exception):
    """Raised by a contender that does not attempt an instance (e.g. too large for it)."""


@dataclass
class Contender:
    """One way to solve a suite's instances: ``run(instance) -> answer``."""

    name: str
    run: Callable[[Any], Any]
    reference: bool = False
    default: bool = False  # the library's default path for this task


@dataclass
class Suite:
    """Instances, contenders and the agreement test of one benchmark."""

    name: str
    description: str
    instances: list
    contenders: list[Contender]
    agree: Callable[[Any, Any], bool]
    rounds: int = 5
    instance_labels: list[str] | None = None
    instance_name: str = "benchmark instance"  # what an instance is (the x label of the suite's figure)
    describe: Callable[[Any], dict] | None = None  # per-instance facts of an answer (sizes, iterations)
    keep_samples: bool = False  # write every timed call (e.g. per MPC step) into the records


@dataclass
class Record:
    """One row of ``bench.json``: a suite x contender aggregate over all instances and rounds."""

    suite: str
    contender: str
    median_s: float
    min_s: float
    max_s: float
    calls: int
    ratio_to_reference: float
    agrees: bool
    reference: bool = False
    default: bool = False
    p99_s: float = float("nan")
    errors: list[str] = field(default_factory=list)
    per_instance_median_s: list[float] = field(default_factory=list)
    details: list[dict | None] = field(default_factory=list)
    samples_s: list[float] | None = None


def machine_info() -> dict:
    """CPU model, cores and library versions of this run."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    env = environment()
    return {"cpu": cpu, "cores": os.cpu_count(), "python": env["python"], "platform": env["platform"],
            "versions": dict(env["packages"])}


def run_suite(suite: Suite, *, rounds: int | None = None) -> list[Record]:
    """Time every contender on every instance, interleaved, after one warm-up call each."""
    rounds = suite.rounds if rounds is None else rounds
    k = len(suite.contenders)
    ref_idx = next((i for i, c in enumerate(suite.contenders) if c.reference), 0)
    answers: list[list[Any]] = [[None] * len(suite.instances) for _ in range(k)]
    errors: list[list[str]] = [[] for _ in range(k)]
    skipped = [[False] * len(suite.instances) for _ in range(k)]
    for j, inst in enumerate(suite.instances):  # warm-up, which also records the answers
        for i, c in enumerate(suite.contenders):
            try:
                answers[i][j] = c.run(inst)
            except Skip:
                skipped[i][j] = True
            except Exception as exc:  # a failing contender is reported, not fatal
                errors[i].append(f"instance {j}: {type(exc).__name__}: {exc}")
    times = [[[] for _ in suite.instances] for _ in range(k)]
    for r in range(rounds):
        order = [(r + i) % k for i in range(k)]
        for j, inst in enumerate(suite.instances):
            for i in order:
                if answers[i][j] is None:
                    continue
                t0 = time.perf_counter()
                try:
                    out = suite.contenders[i].run(inst)
                except Exception:
                    continue
                if isinstance(out, Timed):  # self-timed contender (its calls are the inner steps)
                    times[i][j] += list(out.times)
                else:
                    times[i][j].append(time.perf_counter() - t0)
    answers = [[a.answer if isinstance(a, Timed) else a for a in row] for row in answers]
    records = []
    ref_all = [t for tj in times[ref_idx] for t in tj]
    ref_med = float(np.median(ref_all)) if ref_all else float("nan")
    for i, c in enumerate(suite.contenders):
        flat = [t for tj in times[i] for t in tj]
        agrees = not errors[i] and all(
            skipped[i][j] or (answers[i][j] is not None and suite.agree(answers[i][j], answers[ref_idx][j]))
            for j in range(len(suite.instances)))
        med = float(np.median(flat)) if flat else float("nan")
        records.append(Record(
            suite=suite.name, contender=c.name, median_s=med,
            min_s=float(np.min(flat)) if flat else float("nan"),
            max_s=float(np.max(flat)) if flat else float("nan"), calls=len(flat),
            ratio_to_reference=med / ref_med if flat and ref_med > 0 else float("nan"), agrees=bool(agrees),
            reference=i == ref_idx, default=bool(c.default),
            p99_s=float(np.percentile(flat, 99)) if flat else float("nan"), errors=errors[i][:5],
            per_instance_median_s=[float(np.median(tj)) if tj else float("nan") for tj in times[i]],
            details=[None if (a is None or suite.describe is None) else suite.describe(a) for a in answers[i]],
            samples_s=[float(t) for t in flat] if suite.keep_samples else None))
    return records


# ----------------------------------------------------------------------------- suites
def _qc2qp_suite(quick: bool) -> Suite:
    """Algorithm 1 via cvxpy (Clarabel, SCS) against the certified dual-Newton path on (P4) instances."""
    thesis = TimeCostlyProblem(system=double_integrator(2), Q=np.eye(4), R=np.eye(2), D_p=np.eye(2), d1=4.0,
                               d2=1.0, x0=np.array([8.0, -3.0, 0.0, 2.0]), t0=3.0, T=2.0,
                               time_cost=TimeCost.polynomial([0, 200]))
    three = TimeCostlyProblem(system=double_integrator(3), Q=0.5 * np.eye(6), R=np.eye(3),
                              D_p=np.diag([1.0, 0.8, 1.5]), d1=3.0, d2=0.8,
                              x0=np.array([6.0, -2.0, 3.0, 0.0, 1.0, -0.5]), t0=2.5, T=2.0,
                              time_cost=TimeCost.polynomial([0, 40]))
    instances, labels = [], []
    for pr, name in ((thesis, "thesis-ch4"), (three, "3-D")):
        s = TimeCostlySolver(pr)
        for tau in ((0.1, 0.42, 1.0) if quick else (0.05, 0.1, 0.25, 0.42, 0.7, 1.0, 1.5, 2.0)):
            M, q, G1, G2, _, _ = s.p4_data_deviation(pr.t0 + tau)
            Mn, qn, _, G2n, _, _ = s.p4_data_deviation(pr.t0 + tau + 0.01)
            warm = solve_p4(Mn, qn, G1, G2n, pr.d1, pr.d2).dual_multipliers  # from a neighbouring tf
            instances.append((M, q, G1, G2, pr.d1, pr.d2, warm))
            labels.append(f"{name} tf-t0={tau}")

    def alg1(solver):
        return lambda i: solve_p4(*i[:6], solver=solver, fast=False)

    contenders = [
        Contender("Algorithm 1, cvxpy+Clarabel", alg1("CLARABEL"), reference=True),
        Contender("Algorithm 1, cvxpy+SCS", alg1("SCS")),
        Contender("dual Newton (cold), certified", lambda i: solve_p4(*i[:6])),
        Contender("dual Newton (warm), certified", lambda i: solve_p4(*i[:6], warm_start=i[6])),
    ]

    def agree(a, ref):
        return bool(a.strong_duality) and abs(a.value - ref.value) <= 1e-6 * max(1.0, abs(ref.value))

    return Suite("qc2qp", "(P4) by Algorithm 1 (SDP + Property I+) vs the certified dual-Newton path",
                 instances, contenders, agree, rounds=3 if quick else 10, instance_labels=labels,
                 instance_name="(P4) instance: system and inner-stage length tf - t0")


def _sets_suite(quick: bool) -> Suite:
    """Propagated perturbation sets: exact implicit form vs explicit 4-D hull (Qhull) by horizon."""
    sysm = double_integrator(2)
    Ad, _ = discretize_zoh(sysm.A, sysm.B, 0.1)
    # a rotated box: with an axis-aligned box the double integrator's axes decouple and the 4-D hull
    # stays small; a rotation couples all generators, the generic case (facets grow like h^3)
    Qr, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(4, 4)))
    W = Polytope(Polytope.box([0.1] * 4).vertices @ Qr.T)
    horizons = [2, 3, 30] if quick else [2, 3, 4, 5, 6, 8, 10, 15, 20, 30, 40, 50, 60]
    hull_limit = 3 if quick else 6  # the explicit hull grows like h^3 facets; beyond this it is skipped

    def implicit(h):
        S = MinkowskiSumOfMaps(inner_transition_maps(Ad, h), W)
        lifted = S.lifted()
        return {"polygon": S.polygon_vertices((0, 1)), "lifted_vars": lifted.num_variables}

    def explicit(h):
        if h > hull_limit:
            raise Skip
        P = Polytope(np.zeros((1, 4)))
        for Mk in inner_transition_maps(Ad, h):
            P = P.minkowski_sum(W.linear_map(Mk))
        return {"polygon": P.project((0, 1)).vertices, "facets": P.H[0].shape[0], "vertices": P.num_vertices}

    def agree(a, ref):
        A, B = a["polygon"], ref["polygon"]
        d = np.max(np.min(np.linalg.norm(A[:, None] - B[None], axis=2), axis=1))
        d2 = np.max(np.min(np.linalg.norm(B[:, None] - A[None], axis=2), axis=1))
        return bool(max(d, d2) <= 1e-9)

    contenders = [Contender("implicit sum + exact 2-D projection", implicit, reference=True),
                  Contender(f"explicit 4-D hull (Qhull, h <= {hull_limit})", explicit)]
    def describe(a):
        return {k: (int(len(v)) if k == "polygon" else v) for k, v in a.items()}

    return Suite("sets", "W^i propagated over h steps (W a rotated 0.1-box in R^4, Ts = 0.1)", horizons, contenders, agree,
                 rounds=2 if quick else 3, instance_labels=[f"h={h}" for h in horizons], describe=describe,
                 instance_name="horizon h (steps) of the propagated set")


def _p9_batched(p9, k: int):
    """All ``k`` switching states in one call of a generated, ``map``-ped (P9) (no Python per solve).

    The contender is self-timed: the call's time divided by ``k`` per solve, and it answers for the
    instance it is given from the batch.
    """
    if p9.backend != "compiled":
        def skip(s):
            raise Skip
        return skip
    f = p9.function
    S = ca.MX.sym("S", p9.n, k)
    data = [ca.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(1, f.n_in())]
    outs = f.map(k)(S, *data)
    F = ca.Function(f"{f.name()}_map{k}", [S, *data], [outs[0]])
    Fc, _ = codegen.compile_function(F, libraries=codegen.CONIC_LIBRARIES.get(p9.plugin, ()), warn=False)
    if Fc is None:
        def skip(s):
            raise Skip
        return skip
    fb, ev = Fc.buffer()
    Sin = np.zeros((k, p9.n))  # column-major (n, k) == row-major (k, n)
    ins = [Sin] + p9._data_arrays()
    Sout = np.zeros((k, p9.n))
    for i, a in enumerate(ins):
        fb.set_arg(i, memoryview(a))
    fb.set_res(0, memoryview(Sout))
    order: dict[int, int] = {}

    def run(s, _keep=(fb, ins)):
        key = id(s)
        if key not in order:  # first sight of this instance: give it a column of the batch
            order[key] = len(order) % k
            Sin[order[key]] = s
        t0 = time.perf_counter()
        ev()
        dt = time.perf_counter() - t0
        return Timed(Sout[order[key]].copy(), [dt / k])
    return run


def _p9_suite(quick: bool) -> Suite:
    """(P9) of Section 6.4.7: generated C (DAQP), the in-loop call (warm and after a cache flush), reference QPs."""
    p9 = p9_thesis_example(16)
    rng = np.random.default_rng(1)
    states = [np.array([1.6, 0.4, -1.2, -0.3]) + rng.normal(scale=[0.1, 0.1, 0.2, 0.2]) for _ in range(
        5 if quick else 40)]

    def buffer_call(which):
        if which == "compiled" and p9.backend != "compiled":
            raise Skip  # no C compiler: the compiled contender does not exist here
        fb, ev, ins, outs = p9._buffer(which)

        def run(s):
            ins[0][:] = s
            ev()
            return outs[0].copy()
        return run

    def via(backend):
        return lambda s: p9.solve(s, backend=backend).s_N

    try:
        compiled = buffer_call("compiled")
    except Skip:
        def compiled(s):
            raise Skip
    batched = _p9_batched(p9, len(states))
    rt = p9.realtime()
    flush = np.zeros(P9_COLD_FLUSH_BYTES // 8)

    def in_loop(s):  # what the flight loop times: state in, s_N and the (6.38) controls in place
        t0 = time.perf_counter()
        rt.call(s)
        return Timed(rt.s_N.copy(), [time.perf_counter() - t0])

    def cold(fn, answer, budget=400):
        """``fn`` after writing P9_COLD_FLUSH_BYTES (about what one simulated flight leaves behind)."""
        count = [0]

        def run(s):
            flush[:] += 1.0
            t0 = time.perf_counter()
            out = fn(s)
            dt = time.perf_counter() - t0
            count[0] += 1
            return Timed(answer(out), [dt] if count[0] <= budget else [])
        return run

    contenders = [
        Contender("cvxpy+Clarabel", via("cvxpy"), reference=True),
        Contender("Clarabel (native)", via("clarabel")),
        Contender("OSQP (native)", via("osqp")),
        Contender("CasADi conic, keyword call", via("interpreted")),
        Contender("CasADi conic, Function.buffer()", buffer_call("interpreted")),
        Contender("generated C (daqp), Function.buffer()", compiled),
        Contender(f"generated C (daqp), {len(states)} solves per call (map)", batched),
        Contender(f"P9Problem.solve ({p9.backend})", via(p9.backend)),
        Contender(f"in-loop call, P9Problem.realtime ({rt.path})", in_loop),
        Contender("P9Problem.solve, cold (4 MiB flush before)",
                  cold(lambda s: p9.solve(s), lambda sol: sol.s_N)),
        Contender(f"in-loop call ({rt.path}), cold (4 MiB flush before)",
                  cold(rt.call, lambda _ret: rt.s_N.copy())),
    ]

    def agree(a, ref):
        return bool(np.max(np.abs(a - ref)) <= 1e-6 * max(1.0, float(np.max(np.abs(ref)))))

    return Suite("p9", f"(P9) inner-stage QP, 16 facets, N - Ns = 50 (thesis: CVXGEN 7.1 ms); backend {p9.backend}",
                 states, contenders, agree, rounds=20 if quick else 200,
                 instance_labels=[f"({s[0]:.2f}, {s[1]:.2f})" for s in states],
                 instance_name="switching position (px, py) of the (P9) instance, velocity perturbed too")


def _pmpc_problem(config: str | Path | None):
    """``(problem, switch_rule, label)``: thesis-ch5, or the ``denied_area`` configuration ``config``."""
    if config is None:
        return denied.thesis_example(), "planned", "thesis-ch5, Ns_max = 30"
    from twostage.config.denied_area import build_denied_area

    cfg = load_config(config)
    if not isinstance(cfg, dict) or cfg.get("problem") != "denied_area":
        raise ConfigError(f"--config: {config} is not a denied_area configuration (problem: denied_area)")
    problem, settings = build_denied_area(cfg)
    ctrl = settings["controller"]
    if ctrl.get("type", "robust_mpc") != "robust_mpc":
        raise ConfigError(f"--config: controller.type must be robust_mpc for the pmpc suite, got {ctrl.get('type')!r}")
    rule = ctrl.get("switch_rule", "planned")
    return problem, rule, f"{Path(config).name}, n = {problem.n}, p = {problem.p}, Ns_max = {problem.Ns_max}"


def _pmpc_suite(quick: bool, config: str | Path | None = None) -> Suite:
    """Robust MPC trials of thesis-ch5 (or of the ``denied_area`` configuration ``config``): the library's
    default path (``solver="fast"``, the batched interior point
    :class:`twostage.denied.fast_pmpc.FastPMPCSolver`) vs the reference IPOPT warm vs IPOPT cold; times per
    outer step."""
    pr, rule, label = _pmpc_problem(config)
    seeds = [0] if quick else list(range(6))
    ctrls = {}

    def make(name, kw):
        if name == "fast":
            c = denied.RobustMPCController(pr, switch_rule=rule, solver="fast", build=False)
            t0 = time.perf_counter()
            c.solver.build_all()              # kernel, horizon data and the first step from x0
            c.prepare_s = time.perf_counter() - t0
            return c
        return denied.RobustMPCController(pr, switch_rule=rule, solver="ipopt", **kw)

    def contender(name, **kw):
        def run(seed):
            if name not in ctrls:
                ctrls[name] = make(name, kw)
            c = ctrls[name]
            rec = denied.simulate_trial(pr, lambda _p: c, denied.UniformSampler(pr.W), np.random.default_rng(seed))
            outer = [t for k, t in enumerate(c.step_times) if k < (rec.switch_step or len(c.step_times))]
            log = [e for step in c.solves for e in step]
            ans = {"success": bool(rec.success), "switch_step": rec.switch_step, "cost": float(rec.cost),
                   "Ns_star": [p.Ns_star for p in c.plans], "plan_costs": [p.cost for p in c.plans],
                   "iterations": int(np.sum(c.step_iterations)), "false_infeasible": int(c.false_infeasible),
                   "subproblems": len(log), "outcomes": dict(sorted(
                       {o: sum(e["outcome"] == o for e in log) for o in {e["outcome"] for e in log}}.items())),
                   "step0_s": float(c.step_times[0]), "max_step_s": float(max(outer)) if outer else None}
            if name == "fast":
                ans["prepare_s"] = float(c.prepare_s)
                ans["kernel"] = c.solver.ipm_solver.backend_name   # the generated solver: c, or numpy without a compiler
                ans["backend"] = c.solver_backend          # what answered: c / numpy, or ipopt (layout not covered)
                ans["fallbacks"] = int(c.fallbacks)
            return Timed(ans, outer)
        return run

    contenders = [Contender("IPOPT warm (primal+dual)", contender("warm"), reference=True,
                            default=PMPC_SOLVER == "ipopt"),
                  Contender("IPOPT cold", contender("cold", warm_start=False, seed_starts=False)),
                  Contender("batched interior point (FastPMPCSolver)", contender("fast"),
                            default=PMPC_SOLVER == "fast")]
    return Suite("pmpc", f"robust variable-horizon MPC step ({label}); times per outer step",
                 seeds, contenders, _same_decisions, rounds=1, instance_labels=[f"trial seed {s}" for s in seeds],
                 instance_name=f"Monte Carlo trial of {label.split(',')[0]} (median over its outer steps)",
                 describe=lambda a: a, keep_samples=True)


def _same_decisions(a: dict, ref: dict) -> bool:
    """The same switch step and ``Ns*`` at every step, or, at the first step where ``Ns*`` differs (same
    state up to there), a plan whose cost is within 1e-6 relative of the reference's (a tie)."""
    if a["success"] != ref["success"]:
        return False
    if a["switch_step"] == ref["switch_step"] and a["Ns_star"] == ref["Ns_star"]:
        return True
    for j, (x, y) in enumerate(zip(a["Ns_star"], ref["Ns_star"])):
        if x != y:
            ca, cr = a["plan_costs"][j], ref["plan_costs"][j]
            return ca is not None and cr is not None and abs(ca - cr) <= 1e-6 * max(1.0, abs(cr))
    return False


def thesis_campaign(replicates: int, *, Ns_max: int | None = None, seed: int = 0) -> campaign.Campaign:
    """The thesis-ch5 example (robust MPC, planned rule, uniform perturbations) as a one-cell campaign.

    Parameters
    ----------
    replicates : int
        Trials of the one cell.
    Ns_max : int, optional
        Override ``controller.Ns_max`` (smaller: faster trials).
    seed : int
        The campaign seed.

    Returns
    -------
    twostage.campaign.Campaign
    """
    cfg = load_config(example_path("thesis-ch5"))
    cfg["simulation"] = {"sampler": "uniform", "seed": seed}
    if Ns_max is not None:
        cfg["controller"]["Ns_max"] = int(Ns_max)
    cfg["sweep"] = {"replicates": int(replicates)}
    return campaign.load_campaign(cfg, label="example:thesis-ch5")


def bench_run(kind: str, workers: int | None, n_trials: int, *, seed: int = 0, Ns_max: int | None = None,
              scheduler: Any = None) -> dict:
    """``n_trials`` thesis-ch5 trials on a fresh executor, closed afterwards (the ``montecarlo`` suite).

    Parameters
    ----------
    kind : str
        ``inprocess``, ``pool`` or ``dask`` (:func:`twostage.parallel.make_executor`).
    workers : int, optional
        Worker processes.
    n_trials : int
        Trials (replicates of the one cell).
    seed, Ns_max : optional
        As for :func:`thesis_campaign`.
    scheduler : optional
        Dask only: ``"local"`` or an address.

    Returns
    -------
    dict
        ``executor`` (label), ``workers``, ``n_trials``, ``startup_s`` (executor start), ``run_s``
        (first submit to last row: includes the per-process solver builds), ``trials_per_s = n /
        run_s``, ``builds`` (solver builds), ``errors`` and ``results`` (the rows without timing
        fields, in trial order).
    """
    camp = thesis_campaign(n_trials, Ns_max=Ns_max, seed=seed)
    t0 = time.perf_counter()
    ex = make_executor(kind, workers=workers, scheduler=scheduler if kind == "dask" else None)
    try:
        if kind == "inprocess":
            campaign.clear_cache()                         # count the build like the other executors do
        t1 = time.perf_counter()
        rows = list(campaign.iter_rows(camp, ex))
        t2 = time.perf_counter()
        label, n_workers = ex.label, ex.workers
    finally:
        ex.close()
    rows.sort(key=lambda r: (r["cell"], r["replicate"]))
    return {"executor": label, "workers": n_workers, "n_trials": len(rows), "startup_s": t1 - t0,
            "run_s": t2 - t1, "trials_per_s": len(rows) / (t2 - t1), "builds": sum(bool(r["built"]) for r in rows),
            "errors": sum(r["error"] is not None for r in rows), "results": [campaign.comparable(r) for r in rows]}


def _montecarlo_suite(quick: bool) -> Suite:
    """thesis-ch5 Monte Carlo trials per second per executor and worker count (identical rows required).

    ``quick``: 2 trials with ``controller.Ns_max = 12`` (a trial in about a third of the time; the same
    executors, rows and agreement check), else 16 trials of the example as it is (``Ns_max = 30``)."""
    n = 2 if quick else 16
    ns_max = 12 if quick else None

    def on(kind, workers):
        def run(n_trials):
            if kind == "dask" and importlib.util.find_spec("distributed") is None:   # Dask not installed
                raise Skip
            res = bench_run(kind, workers, n_trials, seed=0, Ns_max=ns_max)
            # self-timed: first submit to last row (solver builds included, executor start-up not)
            return Timed(res, [res["run_s"] / n_trials])
        return run

    contenders = [Contender("in-process", on("inprocess", 1), reference=True),
                  Contender("process pool, workers=2", on("pool", 2)),
                  Contender("Dask LocalCluster, 2 workers", on("dask", 2))]

    def agree(a, ref):
        return a["results"] == ref["results"]

    def describe(a):
        return {k: a[k] for k in ("executor", "workers", "n_trials", "trials_per_s", "startup_s", "run_s", "builds",
                                  "errors")}

    horizon = f" (Ns_max = {ns_max})" if ns_max is not None else ""
    return Suite("montecarlo", f"thesis-ch5 robust MPC{horizon}, {n} trials per run; time per trial (run / trials) "
                               f"per executor",
                 [n], contenders, agree, rounds=1, instance_labels=[f"{n} trials"], describe=describe,
                 instance_name="Monte Carlo size")


def _simulate_suite(quick: bool) -> Suite:
    """12-state Hummingbird, RK4 at 1 kHz for 1000 steps: Python loop vs mapaccum vs generated C."""
    par = hummingbird_params()
    f = dynamics(par)
    step = rk4_step(f)
    N, h = 1000, 1e-3
    F = step.mapaccum("sim1000", N, [0], [0])
    x_sym, U_sym = ca.MX.sym("x", 12), ca.MX.sym("U", 4, N)
    Fh = ca.Function("sim1000_h", [x_sym, U_sym], [F(x_sym, U_sym, h * ca.DM.ones(1, N))])  # fixed step baked in
    Fc, _ = codegen.compile_function(Fh, warn=False)
    wh = hover_rotor_speed(par)
    rng = np.random.default_rng(0)
    inputs = [wh * (1 + 0.01 * rng.normal(size=(4, N))) for _ in range(2 if quick else 6)]
    x0 = hover_state((0.0, 0.0, -1.0))

    def loop(U):
        x = ca.DM(x0)
        out = np.empty((N, 12))
        for k in range(N):
            x = step(x, U[:, k], h)
            out[k] = np.array(x).ravel()
        return out

    def mapaccum(U):
        return np.array(Fh(x0, U)).T

    def buffered(fun):
        fb, ev = fun.buffer()
        xin, Uin, Xout = x0.copy(), np.zeros((N, 4)), np.zeros((N, 12))  # column-major (4, N) == row-major (N, 4)
        fb.set_arg(0, memoryview(xin))
        fb.set_arg(1, memoryview(Uin))
        fb.set_res(0, memoryview(Xout))

        def run(U, _keep=(fb, xin)):  # the buffer object must outlive the closure (else ev() segfaults)
            Uin[:] = U.T
            ev()
            return Xout.copy()
        return run

    def compiled(U):
        raise Skip
    contenders = [Contender("Python loop of Function calls", loop, reference=True),
                  Contender("mapaccum, keyword call", mapaccum),
                  Contender("mapaccum, Function.buffer()", buffered(Fh)),
                  Contender("generated C, Function.buffer()", buffered(Fc) if Fc is not None else compiled)]

    def agree(a, ref):
        return bool(np.max(np.abs(a - ref)) <= 1e-9 * max(1.0, float(np.max(np.abs(ref)))))

    return Suite("simulate", "Hummingbird (6.7), RK4, 1000 steps of 1 ms per call", inputs, contenders, agree,
                 rounds=3 if quick else 20, instance_labels=[f"#{i + 1}" for i in range(len(inputs))],
                 instance_name="rotor-speed sequence: hover speed x (1 + 1% white noise), draw")


SUITES: dict[str, Callable[[bool], Suite]] = {
    "simulate": _simulate_suite,
    "montecarlo": _montecarlo_suite,
    "pmpc": _pmpc_suite,
    "p9": _p9_suite,
    "qc2qp": _qc2qp_suite,
    "sets": _sets_suite,
}


# ----------------------------------------------------------------------------- reports
def format_table(records: Sequence[Record]) -> str:
    """A plain-text table of the records."""
    head = f"{'suite':10s} {'contender':44s} {'median':>11s} {'min':>11s} {'max':>11s} {'calls':>6s} {'ratio':>8s} agrees"
    lines = [head, "-" * len(head)]
    for r in records:
        lines.append(f"{r.suite:10s} {r.contender[:44]:44s} {_fmt_s(r.median_s):>11s} {_fmt_s(r.min_s):>11s} "
                     f"{_fmt_s(r.max_s):>11s} {r.calls:6d} {r.ratio_to_reference:8.3g} "
                     f"{'yes' if r.agrees else 'NO'}{' (ref)' if r.reference else ''}{' (default)' if r.default else ''}")
    return "\n".join(lines)


def format_markdown(report: dict) -> str:
    """The records of a :func:`run` report as a Markdown table, with the machine it ran on."""
    m = report["machine"]
    vers = ", ".join(f"{k} {v}" for k, v in m["versions"].items() if v)
    lines = [f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}; {vers}.", "",
             "| suite | contender | median | p99 | min | max | calls | ratio to reference | agrees |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in report["records"]:
        tags = [t for t, on in (("reference", r["reference"]), ("default", r.get("default"))) if on]
        lines.append(f"| {r['suite']} | {r['contender']}{' (' + ', '.join(tags) + ')' if tags else ''} | "
                     f"{_fmt_s(r['median_s'])} | {_fmt_s(r.get('p99_s', float('nan')))} | {_fmt_s(r['min_s'])} | "
                     f"{_fmt_s(r['max_s'])} | {r['calls']} | "
                     f"{r['ratio_to_reference']:.3g} | {'yes' if r['agrees'] else 'NO'} |")
    return "\n".join(lines)


def _fmt_s(s: float) -> str:
    if not np.isfinite(s):
        return "-"
    if s < 1e-3:
        return f"{s * 1e6:.1f} us"
    if s < 1:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.2f} s"


def _plot_suite(suite: Suite, records: list[Record], path: Path) -> Path:
    """Write the suite's figure (:func:`twostage.plotting.bench.figure_suite`) to ``path``."""
    from twostage.plotting import bench as plots  # matplotlib is heavy: loaded only when plotting

    labels = suite.instance_labels or [str(i) for i in range(len(suite.instances))]
    fig = plots.figure_suite(suite.name, records, description=suite.description, instance_labels=labels,
                             instance_name=suite.instance_name)
    written, = save_figures({path.name: fig}, path.parent, dpi=plots.DPI)
    return written


def latency(record: Record) -> dict | None:
    """The per-call latency distribution of a record that kept its samples (``Suite.keep_samples``).

    Parameters
    ----------
    record : Record

    Returns
    -------
    dict or None
        ``p50_s``, ``p99_s``, ``max_s`` and ``calls``, or None without samples (the histogram is
        :func:`latency_histograms`).
    """
    if not record.samples_s:
        return None
    x = np.asarray(record.samples_s, float)
    return {"p50_s": float(np.median(x)), "p99_s": float(np.percentile(x, 99)), "max_s": float(np.max(x)),
            "calls": int(x.size)}


def latency_histograms(records: Sequence[Record], bins: int = 40) -> dict:
    """Histogram data of the records' samples on common log-spaced bins (the data of the latency figure).

    Parameters
    ----------
    records : sequence of Record
        One suite's records (those without samples are skipped).
    bins : int

    Returns
    -------
    dict
        ``edges_s`` (bins + 1,) and ``counts`` {contender: list of counts}.
    """
    kept = [r for r in records if r.samples_s]
    if not kept:
        return {"edges_s": [], "counts": {}}
    allx = np.concatenate([np.asarray(r.samples_s, float) for r in kept])
    lo, hi = float(np.min(allx)), float(np.max(allx))
    edges = np.geomspace(max(lo, 1e-7) / 1.05, hi * 1.05, bins + 1)
    return {"edges_s": edges.tolist(),
            "counts": {r.contender: np.histogram(r.samples_s, bins=edges)[0].tolist() for r in kept}}


def format_latency(records: Sequence[Record]) -> list[str]:
    """One line per record with samples: p50, p99 and max per call."""
    out = []
    for r in records:
        d = latency(r)
        if d:
            out.append(f"{r.suite:10s} {r.contender[:44]:44s} latency p50 {_fmt_s(d['p50_s'])}, p99 "
                       f"{_fmt_s(d['p99_s'])}, max {_fmt_s(d['max_s'])} ({d['calls']} calls)")
    return out


def _plot_latency(suite: Suite, records: list[Record], path: Path) -> Path:
    """Write the per-call latency histogram of a suite that keeps its samples.

    Drawn here with matplotlib's object API (:class:`matplotlib.figure.Figure`, no pyplot) because
    :mod:`twostage.plotting.bench` has no latency figure yet; the data are :func:`latency_histograms`.
    """
    from matplotlib.figure import Figure  # heavy: loaded only when plotting

    data = latency_histograms(records)
    edges = np.asarray(data["edges_s"]) * 1e3
    fig = Figure(figsize=(8, 4.8), layout="constrained")
    ax = fig.add_subplot()
    for r in records:
        counts = data["counts"].get(r.contender)
        if counts is None:
            continue
        d = latency(r)
        label = (f"{r.contender}: p50 {_fmt_s(d['p50_s'])}, p99 {_fmt_s(d['p99_s'])}, max {_fmt_s(d['max_s'])}"
                 + ("" if r.agrees else " (DISAGREES)"))
        ax.stairs(counts, edges, label=label, linewidth=1.5)
    ax.set_xscale("log")
    ax.set_xlabel("time per call [ms]")
    ax.set_ylabel("calls")
    ax.set_title(f"{suite.name}: {suite.description}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=1, fontsize=8, frameon=False)
    written, = save_figures({path.name: fig}, path.parent, dpi=120)
    return written


def run(suites: Sequence[str] | None = None, *, quick: bool = False, out: str | Path | None = None,
        plots: bool = True, log: Callable[[str], Any] = print, config: str | Path | None = None) -> dict:
    """Run suites (all when ``None``), print the table, write ``bench.json``, ``bench.csv`` and PNGs.

    ``config``: a ``denied_area`` configuration file for the ``pmpc`` suite (default thesis-ch5); it needs
    ``suites == ["pmpc"]``.
    """
    names = list(SUITES) if not suites else list(suites)
    unknown = [n for n in names if n not in SUITES]
    if unknown:
        raise ConfigError(f"suite: unknown benchmark suite(s) {', '.join(unknown)}; available: {', '.join(SUITES)}")
    if config is not None and names != ["pmpc"]:
        raise ConfigError("--config: only for the pmpc suite (twostage bench pmpc --config FILE)")
    records: list[Record] = []
    figures = []
    outdir = Path(out) if out is not None else None
    if outdir is not None:
        outdir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    for name in names:
        t0 = time.perf_counter()
        suite = SUITES[name](quick, config) if config is not None else SUITES[name](quick)
        recs = run_suite(suite)
        records += recs
        log(f"[{name}] {suite.description} ({len(suite.instances)} instances, {time.perf_counter() - t0:.1f} s)")
        if outdir is not None and plots:
            figures.append(str(_plot_suite(suite, recs, outdir / f"bench_{name}.png")))
            if suite.keep_samples:
                figures.append(str(_plot_latency(suite, recs, outdir / f"bench_{name}_latency.png")))
    log(format_table(records))
    for line in format_latency(records):
        log(line)
    hist = {}
    for name in names:
        recs = [r for r in records if r.suite == name and r.samples_s]
        if recs:
            hist[name] = latency_histograms(recs)
    report = {"machine": machine_info(), "environment": environment(), "quick": bool(quick), "wall_s": time.perf_counter() - t_start,
              "records": [dict(asdict(r), latency=latency(r)) for r in records], "latency_histograms": hist,
              "figures": figures}
    if outdir is not None:
        (outdir / "bench.json").write_text(json.dumps(report, indent=2, default=float))
        (outdir / "bench.md").write_text(format_markdown(report) + "\n")
        keys = ["suite", "contender", "median_s", "min_s", "max_s", "calls", "ratio_to_reference", "agrees"]
        with open(outdir / "bench.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(keys)
            for r in records:
                w.writerow([getattr(r, k) for k in keys])
    return report
