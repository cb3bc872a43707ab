"""The Chapter 5 study from Python (:func:`twostage.denied.study.run_study`), checked independently.

The study runs on the thesis model (5.61)-(5.63) (double integrator, Ts = 0.1, Q = R = I, d1 = 4,
d2 = 2, W = [-0.1, 0.1]^4) started closer to the denied area with ``Ns_max = 10`` (fast), the robust
MPC under uniform perturbations and the nominal controller on the same seeds, 3 trials each:

* every recorded trial satisfies ``x_{k+1} = A^D x_k + B^D u_k + w_k`` with ``w_k`` in ``W``, where
  ``A^D, B^D`` are recomputed here from ``A, B, Ts`` (matrix exponential of the augmented matrix) and
  ``W`` is the configured box; the success flags, distances, terminal norms and costs are recomputed
  from the recorded states and controls (never taken from the controller);
* ``to_dict()`` is strict JSON and equals the ``result.json`` that ``twostage solve`` writes for the
  same configuration, after ``strip_volatile`` (and the summary is what the command line prints);
* 1 and 2 worker processes give the same ``to_dict()`` after ``strip_volatile``;
* Ctrl-C after 2 trials raises :class:`twostage.results.PartialResult` whose result holds exactly
  those 2 trials, equal to the first 2 of the full run.
"""
from __future__ import annotations

import contextlib
import copy
import io
import json
import pickle
import re

import numpy as np
import pytest
import scipy.linalg as sla
import yaml

from twostage import ConfigError
from twostage.cli.app import main as cli_main
from twostage.config.denied_area import build_denied_area
from twostage.config.loader import load_config
from twostage.defaults import DENIED_CONTROLLER
from twostage.denied import (DeniedAreaProblem, DeniedAreaResult, NominalController, RobustMPCController,
                             RobustPlanController, UniformSampler, VertexSampler, make_controller_factory, make_sampler,
                             run_study, thesis_example)
from twostage.examples import example_path
from twostage.jsonio import dumps, strip_volatile
from twostage.results import PartialResult

TRIALS = 3


def study_cfg() -> dict:
    cfg = copy.deepcopy(load_config(example_path("thesis-ch5")))
    cfg["x0"] = [6, 0, -1, 0]
    cfg["controller"]["Ns_max"] = 10
    cfg["simulation"].update(trials=TRIALS, seed=4, sampler="uniform", compare_rules=False, compare_nominal=True,
                             workers=1)
    return cfg


def build(workers: int = 1):
    problem, settings = build_denied_area(study_cfg())
    settings["simulation"]["workers"] = workers
    return problem, settings


@pytest.fixture(scope="module")
def study():
    problem, settings = build()
    return run_study(problem, **settings)


@pytest.fixture(scope="module")
def data(study):
    return study.to_dict()


# ----------------------------------------------------------------------------- independent recomputation
def zoh(A, B, Ts):
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = sla.expm(M * Ts)
    return E[:n, :n], E[:n, n:]


def test_recorded_trials_satisfy_the_dynamics_and_flags(data):
    cfg = study_cfg()
    A, B = np.array(cfg["dynamics"]["A"], float), np.array(cfg["dynamics"]["B"], float)
    Ts = cfg["dynamics"]["Ts"]
    Ad, Bd = zoh(A, B, Ts)
    half = cfg["perturbation"]["box"]
    d1, d2 = cfg["areas"]["d1"], cfg["areas"]["d2"]
    margin = cfg["simulation"]["switch_margin"]
    inner = cfg["controller"]["inner_steps"]
    assert len(data["runs"]) == 2
    assert [r["controller"]["type"] for r in data["runs"]] == ["robust_mpc", "nominal"]
    seen = {True: 0, False: 0}
    for run in data["runs"]:
        assert [t["index"] for t in run["trials"]] == list(range(TRIALS))
        for tr in run["trials"]:
            X, U, Wk = (np.array(tr[k], float) for k in ("states", "controls", "perturbations"))
            s, N = tr["switch_step"], tr["N"]
            assert X.shape == (N + 1, 4) and U.shape == (N, 2) and Wk.shape == (N, 4)
            assert N == s + inner and tr["error"] is None
            np.testing.assert_array_equal(X[0], cfg["x0"])
            res = X[1:] - X[:-1] @ Ad.T - U @ Bd.T - Wk
            assert np.max(np.abs(res)) <= 1e-9
            assert np.max(np.abs(Wk)) <= half * (1 + 1e-12)
            dist = float(np.linalg.norm(X[s, :2])) - d1          # D_p = I
            term = float(np.linalg.norm(X[N, :2]))
            assert tr["switch_distance"] == pytest.approx(dist, abs=1e-12)
            assert tr["terminal_norm"] == pytest.approx(term, abs=1e-12)
            proper, target = 0 <= dist <= margin, term <= d2
            assert tr["proper_switch"] == proper and tr["target_reached"] == target
            assert tr["switched_outside"] == (dist >= 0)
            assert tr["success"] == (dist >= 0 and target)              # outside + target
            assert tr["near_boundary"] == (proper and target)           # the thesis's criterion
            cost = 0.5 * Ts * (sum(U[k] @ U[k] + X[k] @ X[k] for k in range(s)) + sum(U[k] @ U[k] for k in range(s, N)))
            assert tr["cost"] == pytest.approx(cost, rel=1e-12)
            seen[tr["success"]] += 1
        rate = sum(t["success"] for t in run["trials"]) / TRIALS
        assert run["summary"]["success_rate"] == pytest.approx(rate) and run["summary"]["trials"] == TRIALS
        near = sum(t["near_boundary"] for t in run["trials"]) / TRIALS
        assert run["summary"]["near_boundary_rate"] == pytest.approx(near)
    assert seen[True] > 0 and seen[False] > 0                 # both outcomes are exercised
    assert data["recheck"]["trials_checked"] == 2 * TRIALS and data["recheck"]["dynamics_ok"]
    assert data["trials"] == data["runs"][0]["trials"] and data["partial"] is False


def test_result_attributes_and_repr(study, data):
    assert isinstance(study, DeniedAreaResult) and study.kind == "denied_area"
    assert study.n_trials == 2 * TRIALS and len(study.runs) == 2 and study.records == study.runs[0].mc.records
    assert study.featured["index"] == data["featured_trial"]["index"]
    assert study.recheck == data["recheck"] and not study.partial
    text = repr(study)
    assert "\n" not in text and len(text) < 300 and "[" not in text.split(":", 1)[1].replace("robust_mpc", "")
    assert "trials=6" in text and "robust_mpc (planned) / uniform=" in text


def test_to_dict_is_strict_json(data):
    text = dumps(data)
    assert json.loads(text) == data
    json.dumps(data, allow_nan=False)


def _untimed(text: str) -> list[str]:
    timing = re.compile(r"(ms|µs|us| s\b|Wall time|Wrote |elapsed|wall|took)", re.IGNORECASE)
    return [" ".join(line.split()[:-1]) if "%" in line else line for line in text.splitlines() if not timing.search(line)]


def test_same_as_the_command_line(tmp_path, study, data):
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(study_cfg(), sort_keys=False), encoding="utf-8")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli_main(["solve", str(path), "--out", str(tmp_path / "out"), "--no-plots"])
    assert code == 0, err.getvalue()
    cli = json.loads((tmp_path / "out" / "result.json").read_text(encoding="utf-8"))
    provenance = {"warnings", "version", "config", "config_source", "environment"}
    assert set(cli) - set(data) == provenance
    assert strip_volatile({k: v for k, v in cli.items() if k not in provenance}) == strip_volatile(data)
    printed = _untimed(out.getvalue())
    ours = _untimed(study.summary())
    start = printed.index(ours[0])
    assert printed[start:start + len(ours)] == ours


def test_worker_count_does_not_change_the_result(data):
    problem, settings = build(workers=2)
    two = run_study(problem, **settings).to_dict()
    assert two["runs"][0]["timing"]["workers"] == 2
    assert strip_volatile(two) == strip_volatile(data)


class _StopAfter:
    def __init__(self, k: int):
        self.k, self.labels, self.finished = k, [], 0

    def start(self, label):
        self.labels.append(label)

    def __call__(self, done, total, record=None):
        if done == self.k:
            raise KeyboardInterrupt

    def finish(self):
        self.finished += 1


def test_ctrl_c_gives_exactly_the_finished_trials(data):
    problem, settings = build()
    progress = _StopAfter(2)
    with pytest.raises(PartialResult) as info:
        run_study(problem, **settings, progress=progress)
    assert info.value.what == "2 finished trial(s)" and isinstance(info.value, KeyboardInterrupt)
    part = info.value.result
    assert isinstance(part, DeniedAreaResult) and part.partial and progress.labels == ["robust_mpc (planned) / uniform"]
    assert progress.finished >= 1
    d = part.to_dict()
    assert d["partial"] is True and d["runs"][0]["partial"] is True and len(d["runs"]) == 1
    assert [t["index"] for t in d["trials"]] == [0, 1]
    assert d["summary"]["trials"] == 2 and d["recheck"]["trials_checked"] == 2
    assert "after 2 of 3 trials" in d["notes"][0]
    assert strip_volatile(d["trials"]) == strip_volatile(data["trials"][:2])
    json.dumps(d, allow_nan=False)


# ----------------------------------------------------------------------------- construction helpers
def test_controller_factory_and_sampler():
    pr = thesis_example(Ns_max=10)
    f = make_controller_factory({"type": "robust_mpc"})
    assert f.func is RobustMPCController and f.keywords["switch_rule"] == DENIED_CONTROLLER["switch_rule"] == "planned"
    assert make_controller_factory({"type": "robust_mpc", "switch_rule": "definition-5.2"}).keywords["switch_rule"] \
        == "definition-5.2"
    nom = make_controller_factory({"type": "nominal", "Ns": 8})(pr)
    assert isinstance(nom, NominalController) and nom.plan.Ns == 8 and nom.feedback is True
    rp = make_controller_factory({"type": "robust_plan", "Ns": 8})
    assert rp.func is RobustPlanController and rp.keywords["Ns"] == 8
    pickle.loads(pickle.dumps(f))                                   # worker processes need it
    assert isinstance(make_sampler("uniform", pr.W), UniformSampler)
    assert isinstance(make_sampler("vertex", pr.W), VertexSampler)
    with pytest.raises(ConfigError, match="^type: must be one of robust_mpc, robust_plan, nominal"):
        make_controller_factory({"type": "mpc"})
    with pytest.raises(ConfigError, match="^sampler: must be one of uniform, vertex"):
        make_sampler("both", pr.W)


def test_run_study_checks_its_settings():
    pr = thesis_example(Ns_max=10)
    with pytest.raises(ConfigError, match="^controller.type"):
        run_study(pr, controller={"type": "pid"}, simulation={})
    with pytest.raises(ConfigError, match="^controller.Ns_max: 30 differs from the problem's Ns_max = 10"):
        run_study(pr, controller={"type": "robust_mpc", "Ns_max": 30}, simulation={})
    with pytest.raises(ConfigError, match="^simulation.sampler"):
        run_study(pr, controller={"type": "nominal"}, simulation={"sampler": "gauss"})
    with pytest.raises(ConfigError, match="^simulation.compare_rules"):
        run_study(pr, controller={"type": "nominal"}, simulation={"compare_rules": True})


def test_problem_to_dict_is_the_problem_data(study, data):
    assert study.problem.to_dict() == data["problem_data"]
    assert isinstance(study.problem, DeniedAreaProblem)
    pd = data["problem_data"]
    Ad, Bd = zoh(np.array(pd["A"]), np.array(pd["B"]), pd["Ts"])
    np.testing.assert_allclose(pd["Ad"], Ad, atol=1e-14)
    np.testing.assert_allclose(pd["Bd"], Bd, atol=1e-14)
    assert pd["W"]["box"] == {"lower": [-0.1] * 4, "upper": [0.1] * 4} and len(pd["W"]["vertices"]) == 16


def test_plot_returns_the_figures(study, tmp_path):
    from matplotlib.figure import Figure

    from twostage.plotting.denied import figures_denied_area

    figs = study.plot()
    assert list(figs) == list(figures_denied_area(study.to_dict()))        # the plotting module's figures
    for name in ("fig5_5_trial.png", "fig5_6_plans.png", "fig5_7_ns_cost.png", "fig5_8_all_trials.png",
                 "fig5_1_nominal.png"):                                       # what this study supports
        assert name in figs
    assert "fig5_9_rule_comparison.png" not in figs                           # no compare_rules here
    assert all(isinstance(f, Figure) for f in figs.values())
    written = study.save(tmp_path / "saved")
    assert [p.name for p in written] == ["result.json", *figs]
    saved = json.loads((tmp_path / "saved" / "result.json").read_text(encoding="utf-8"))
    assert saved == study.to_dict()
