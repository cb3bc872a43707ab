"""``twostage solve`` for ``problem: denied_area`` (Chapter 5): the embedded thesis-ch5 example on 2
trials per run, result.json layout, an independent recheck of the recorded trials, the figures, the
worker-count independence, the command-line overrides and every kind of bad configuration.

Kept cheap (every Monte Carlo has 2 trials): the whole module runs in well under 90 s.
"""
from __future__ import annotations

import contextlib
import copy
import io
import json

import numpy as np
import pytest
import scipy.linalg as sla
import yaml

from twostage import ConfigError
from twostage.cli.app import main
from twostage.config.loader import load_config
from twostage.config.registry import build
from twostage.examples import example_path

PNG = b"\x89PNG\r\n\x1a\n"
FIGS = ("fig5_5_trial.png", "fig5_6_plans.png", "fig5_7_ns_cost.png", "fig5_8_all_trials.png",
        "fig5_1_nominal.png", "fig5_9_rule_comparison.png")


def run(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def strict_json(path):
    def reject(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(path.read_text(encoding="utf-8"), parse_constant=reject)


def ch5_cfg() -> dict:
    return copy.deepcopy(load_config(example_path("thesis-ch5")))


def small_cfg(**sim) -> dict:
    """thesis-ch5 reduced to one controller and one sampler."""
    cfg = ch5_cfg()
    cfg["simulation"] = dict({"trials": 2, "seed": 3, "sampler": "uniform"}, **sim)
    return cfg


def write(tmp_path, cfg, name="cfg.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(cfg, sort_keys=False), encoding="utf-8")
    return path


# ----------------------------------------------------------------------------- the example
@pytest.fixture(scope="module")
def ch5(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("ch5")
    code, out, err = run(["solve", "--example", "thesis-ch5", "--trials", "2", "--workers", "1", "--out", str(out_dir)])
    return code, out, err, out_dir


def test_example_exit_summary_and_no_progress_off_tty(ch5):
    code, out, err, out_dir = ch5
    assert code == 0, err
    assert err == ""                      # the progress line only appears on a terminal
    for fragment in ("Denied area", "robust_mpc (planned) / uniform", "robust_mpc (planned) / vertex",
                     "robust_mpc (definition-5.2) / uniform", "nominal (Ns=19) / vertex", "success", "near boundary",
                     "target", "switching step", "cost", "step time", "false infeasible", "switch reasons",
                     "(EP5) plan", "Recheck", "every w_k in W: yes", "Wall time", str(out_dir / "result.json")):
        assert fragment in out, fragment


def test_example_figures(ch5):
    *_, out_dir = ch5
    for name in FIGS:
        path = out_dir / name
        assert path.is_file() and path.stat().st_size > 10_000, name
        assert path.read_bytes()[:8] == PNG


def test_example_result_json_layout(ch5):
    *_, out_dir = ch5
    res = strict_json(out_dir / "result.json")
    assert {"problem", "controller", "summary", "timing", "trials", "runs", "recheck", "problem_data",
            "featured_trial", "config", "version"} <= set(res)
    assert res["problem"] == "denied_area"
    assert res["controller"]["type"] == "robust_mpc" and res["controller"]["switch_rule"] == "planned"
    assert res["sampler"] == "uniform"
    s = res["summary"]
    assert s["trials"] == 2
    for k in ("success_rate", "proper_switch_rate", "target_rate"):
        assert isinstance(s[k], float) and 0.0 <= s[k] <= 1.0
    assert s["success_rate"] == 1.0                      # the safeguarded robust MPC
    for k in ("step_ms_median", "step_ms_max"):
        assert isinstance(res["timing"][k], float) and res["timing"][k] > 0
    assert res["timing"]["step_ms_max"] >= res["timing"]["step_ms_median"]
    assert len(res["trials"]) == 2
    for tr in res["trials"]:
        assert {"success", "switch_step", "switch_reason", "states", "controls", "perturbations"} <= set(tr)
        assert isinstance(tr["success"], bool) and isinstance(tr["switch_step"], int)
        assert isinstance(tr["switch_reason"], str) and tr["switch_reason"]
        X, U, W = (np.array(tr[k]) for k in ("states", "controls", "perturbations"))
        assert X.shape == (tr["N"] + 1, 4) and U.shape == (tr["N"], 2) and W.shape == (tr["N"], 4)
    pairs = [(r["controller"]["label"], r["sampler"]) for r in res["runs"]]
    assert pairs == [(c, smp) for c in ("robust_mpc (planned)", "robust_mpc (definition-5.2)", "nominal (Ns=19)")
                     for smp in ("uniform", "vertex")]
    assert res["runs"][0]["trials"] == res["trials"] and res["runs"][0]["summary"] == res["summary"]
    for r in res["runs"]:
        assert {"controller", "sampler", "summary", "timing", "trials"} <= set(r)
        assert r["summary"]["trials"] == len(r["trials"]) == 2
    nominal = [r for r in res["runs"] if r["controller"]["type"] == "nominal"]
    for r in nominal:
        pl = r["plan"]
        assert pl["Ns"] == 19 and len(pl["switching_state"]) == 4 and len(pl["terminal_state"]) == 4
        assert np.linalg.norm(pl["switching_state"][:2]) == pytest.approx(4.0, abs=1e-6)     # (EP5): on the boundary
        assert np.linalg.norm(pl["terminal_state"][:2]) <= 2.0 + 1e-6
        assert isinstance(pl["cost"], float)
    rc = res["recheck"]
    assert rc["trials_checked"] == 12 and rc["all_w_in_W"] is True and rc["max_dynamics_residual"] <= 1e-9
    ft = res["featured_trial"]
    assert ft["run"] == 0 and res["trials"][ft["index"]]["success"]
    plans = [p for p in ft["plans"] if p["Ns_star"] is not None]
    assert len(plans) == res["trials"][ft["index"]]["switch_step"]        # one plan per outer step
    assert all(len(p["psss"]) >= 3 and len(p["psts"]) >= 3 for p in plans)
    assert res["rule_comparison"] is None or set(res["rule_comparison"]["rules"]) == {"definition-5.2", "planned"}


def test_recorded_trials_recheck_independently(ch5):
    """x_{k+1} = A^D x_k + B^D u_k + w_k to 1e-9 with w_k in W, from the JSON and our own ZOH (5.2)."""
    *_, out_dir = ch5
    res = strict_json(out_dir / "result.json")
    cfg = ch5_cfg()
    A, B = np.array(cfg["dynamics"]["A"], float), np.array(cfg["dynamics"]["B"], float)
    E = sla.expm(np.block([[A, B], [np.zeros((2, 6))]]) * cfg["dynamics"]["Ts"])
    Ad, Bd = E[:4, :4], E[:4, 4:]
    np.testing.assert_allclose(res["problem_data"]["Ad"], Ad, atol=1e-14)
    half = cfg["perturbation"]["box"]
    n_checked = 0
    for r in res["runs"]:
        for tr in r["trials"]:
            X, U, W = (np.array(tr[k], float) for k in ("states", "controls", "perturbations"))
            np.testing.assert_allclose(X[0], cfg["x0"])
            resid = X[1:] - X[:-1] @ Ad.T - U @ Bd.T - W
            assert np.max(np.abs(resid)) <= 1e-9
            assert np.max(np.abs(W)) <= half + 1e-12                   # W = [-0.1, 0.1]^4
            if r["sampler"] == "vertex":
                np.testing.assert_allclose(np.abs(W), half)            # vertices of the box
            s = tr["switch_step"]
            dist = np.linalg.norm(X[s, :2]) - 4.0
            assert tr["switched_outside"] == (dist >= 0) and tr["switch_distance"] == pytest.approx(dist, abs=1e-12)
            assert tr["target_reached"] == (np.linalg.norm(X[-1, :2]) <= 2.0)
            n_checked += 1
    assert n_checked == 12


def test_examples_lists_ch5():
    code, out, _ = run(["examples"])
    assert code == 0 and any(ln.startswith("thesis-ch5") and "5.5" in ln for ln in out.splitlines())


# ----------------------------------------------------------------------------- workers, nominal, overrides
def _without_timing(res: dict) -> list:
    drop = {"step_ms", "wall_s"}
    return [{k: v for k, v in tr.items() if k not in drop} for tr in res["trials"]]


def test_workers_do_not_change_the_records(tmp_path):
    path = write(tmp_path, small_cfg())
    results = []
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        code, _, err = run(["solve", str(path), "--workers", str(w), "--out", str(out), "--no-plots"])
        assert code == 0, err
        res = strict_json(out / "result.json")
        assert res["runs"][0]["timing"]["workers"] == w and res["simulation"]["workers"] == w
        results.append(res)
    assert _without_timing(results[0]) == _without_timing(results[1])
    assert not list((tmp_path / "w1").glob("*.png"))


def test_nominal_controller_config_has_plan(tmp_path):
    cfg = small_cfg(trials=4, sampler="vertex")
    cfg["controller"] = {"type": "nominal", "Ns_max": 30, "inner_steps": 5}
    code, out, err = run(["solve", str(write(tmp_path, cfg)), "--seed", "11", "--out", str(tmp_path / "o")])
    assert code == 0, err
    res = strict_json(tmp_path / "o" / "result.json")
    assert res["controller"]["type"] == "nominal" and res["controller"]["Ns"] == 19
    assert {"switching_state", "terminal_state", "cost"} <= set(res["plan"])
    assert res["simulation"]["seed"] == 11 and res["summary"]["trials"] == 4
    assert all(tr["switch_step"] == 19 for tr in res["trials"])
    assert len(res["runs"]) == 1
    for name in ("fig5_5_trial.png", "fig5_8_all_trials.png", "fig5_1_nominal.png"):
        assert (tmp_path / "o" / name).stat().st_size > 10_000
    assert not (tmp_path / "o" / "fig5_9_rule_comparison.png").exists()


@pytest.mark.parametrize("argv, fragment", [
    (["--trials", "0"], "--trials: must be at least 1, got 0"),
    (["--workers", "0"], "--workers: must be at least 1, got 0"),
    (["--seed", "-1"], "--seed: must be at least 0, got -1"),
    (["--trials", "x"], "argument --trials: invalid int value: 'x'"),
])
def test_bad_overrides(tmp_path, argv, fragment):
    code, _, err = run(["solve", "--example", "thesis-ch5", "--out", str(tmp_path)] + argv)
    assert code == 2 and len(err.splitlines()) == 1 and fragment in err, err
    assert not (tmp_path / "result.json").exists()


def test_overrides_are_only_for_denied_area(tmp_path):
    code, _, err = run(["solve", "--example", "thesis-ch4", "--trials", "3", "--out", str(tmp_path)])
    assert code == 2
    assert err.strip() == "twostage: error: --trials: only for denied_area configurations (this one is time_costly)"


# ----------------------------------------------------------------------------- bad configurations
def _set(path, value):
    def mutate(cfg):
        *heads, last = path.split(".")
        node = cfg
        for h in heads:
            node = node.setdefault(h, {})
        node[last] = value
    return mutate


def _del(path):
    def mutate(cfg):
        *heads, last = path.split(".")
        node = cfg
        for h in heads:
            node = node[h]
        del node[last]
    return mutate


_BOX_G = [[1, 0, 0, 0], [-1, 0, 0, 0], [0, 1, 0, 0], [0, -1, 0, 0], [0, 0, 1, 0], [0, 0, -1, 0], [0, 0, 0, 1],
          [0, 0, 0, -1]]

BAD = [
    ("unknown-top", _set("horizon", 3), "horizon: unknown key"),
    ("sweep-section", _set("sweep", {"replicates": 2}), "sweep: this is a campaign"),
    ("unknown-controller", _set("controller.Nsmax", 3), "controller.Nsmax: unknown key"),
    ("unknown-simulation", _set("simulation.trails", 3), "simulation.trails: unknown key"),
    ("unknown-perturbation", _set("perturbation.radius", 3), "perturbation.radius: unknown key"),
    ("unknown-dynamics", _set("dynamics.mass", 1), "dynamics.mass: unknown key (allowed: Ts, A, B)"),
    ("missing-perturbation", _del("perturbation"), "perturbation: missing required key"),
    ("missing-Ts", _del("dynamics.Ts"), "dynamics.Ts: missing required key"),
    ("missing-type", _del("controller.type"), "controller.type: missing required key"),
    ("Ts-negative", _set("dynamics.Ts", -0.1), "dynamics.Ts: must be positive"),
    ("shape-x0", _set("x0", [10, 0, 2]), "x0: expected 4 entries"),
    ("shape-Q", _set("weights.Q", [1, 1, 1]), "weights.Q: diagonal has 3 entries, expected 4"),
    ("shape-A", _set("dynamics.A", [[0, 1], [0, 0]]), "dynamics.A: expected shape (4, 4)"),
    ("n-2", _set("dynamics", {"A": [[0, 1], [0, 0]], "B": [[0], [1]], "Ts": 0.1}),
     "dynamics.A: the state dimension must be 2p with p = 2 or 3"),
    ("unreachable", _set("dynamics.B", [[0, 0], [0, 0], [1, 0], [0, 0]]), "dynamics: the pair must be reachable"),
    ("R-not-PD", _set("weights.R", [1, -1]), "weights.R: must be positive definite"),
    ("d2-above-d1", _set("areas.d2", 5), "areas.d2: must be smaller than d1"),
    ("x0-inside", _set("x0", [1, 0, 2, -5]), "x0: must lie outside the denied area"),
    ("box-length", _set("perturbation.box", [0.1, 0.1]), "perturbation.box: expected 4 entries"),
    ("box-negative", _set("perturbation.box", -0.1), "perturbation.box: half-widths must be positive"),
    ("box-and-G", _set("perturbation.G", _BOX_G), "perturbation: give exactly one of box, G and g, or vertices"),
    ("G-without-g", _set("perturbation", {"G": _BOX_G}), "perturbation.g: missing required key"),
    ("G-columns", _set("perturbation", {"G": [[1, 0], [-1, 0]], "g": [1, 1]}),
     "perturbation.G: rows must have n = 4 entries, got 2"),
    ("g-length", _set("perturbation", {"G": _BOX_G, "g": [0.1] * 7}), "perturbation.g: expected 8 entries"),
    ("G-unbounded", _set("perturbation", {"G": _BOX_G[:6], "g": [0.1] * 6}), "perturbation: the polyhedron is unbounded"),
    ("W-no-origin", _set("perturbation", {"G": _BOX_G, "g": [0.2, -0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]}),
     "perturbation: must contain the origin"),
    ("W-no-origin-vertices", _set("perturbation", {"vertices": [[0.1, 0.1, 0.1, 0.1], [0.2, 0.1, 0.1, 0.1],
                                                                [0.1, 0.2, 0.1, 0.1], [0.1, 0.1, 0.2, 0.1],
                                                                [0.1, 0.1, 0.1, 0.2]]}),
     "perturbation: must contain the origin"),
    ("W-too-big", _set("perturbation.box", 0.5), "perturbation: the predicted set of terminal states (5.14) does not fit"),
    ("W-flat-uniform", _set("perturbation", {"vertices": [[0.1, 0, 0, 0], [-0.1, 0, 0, 0], [0, 0.1, 0, 0],
                                                          [0, -0.1, 0, 0]]}),
     "perturbation: W has no interior"),
    ("type-unknown", _set("controller.type", "robust-mpc"), "controller.type: must be one of robust_mpc, robust_plan, "
                                                            "nominal, got 'robust-mpc'; did you mean 'robust_mpc'?"),
    ("rule-unknown", _set("controller.switch_rule", "definition 5.2"), "controller.switch_rule: must be one of"),
    ("rule-for-nominal", _set("controller", {"type": "nominal", "switch_rule": "planned"}),
     "controller.switch_rule: only for type robust_mpc"),
    ("Ns-for-mpc", _set("controller.Ns", 10), "controller.Ns: only for type nominal or robust_plan"),
    ("Ns-too-small", lambda c: c.update(controller={"type": "nominal", "Ns": 1}, simulation={}),
     "controller.Ns: must be between 2"),
    ("Ns-too-large", lambda c: c.update(controller={"type": "robust_plan", "Ns": 31}, simulation={}),
     "controller.Ns: must be between 1 and controller.Ns_max = 30, got 31"),
    ("Ns-float", _set("controller", {"type": "nominal", "Ns": 10.5}), "controller.Ns: must be an integer"),
    ("Ns_max-small", _set("controller.Ns_max", 1), "controller.Ns_max: must be at least the controllability index"),
    ("inner-steps-small", _set("controller.inner_steps", 1), "controller.inner_steps: must be at least the "
                                                              "controllability index 2"),
    ("feedback-for-mpc", _set("controller.feedback", False), "controller.feedback: only for type nominal"),
    ("trials-zero", _set("simulation.trials", 0), "simulation.trials: must be at least 1"),
    ("seed-negative", _set("simulation.seed", -2), "simulation.seed: must be at least 0"),
    ("workers-string", _set("simulation.workers", "two"), "simulation.workers: must be a number"),
    ("sampler-unknown", _set("simulation.sampler", "gaussian"), "simulation.sampler: must be one of uniform, vertex, both"),
    ("margin-zero", _set("simulation.switch_margin", 0), "simulation.switch_margin: must be positive"),
    ("compare-not-bool", _set("simulation.compare_rules", "yes"), "simulation.compare_rules: must be true or false"),
    ("compare-rules-nominal", lambda c: c.update(controller={"type": "nominal"},
                                                 simulation={"compare_rules": True}),
     "simulation.compare_rules: only for controller type robust_mpc"),
    ("nominal-Ns-alone", _set("simulation", {"nominal_Ns": 19}), "simulation.nominal_Ns: only with compare_nominal"),
    ("nominal-Ns-range", _set("simulation.nominal_Ns", 40), "simulation.nominal_Ns: must be between 2"),
]


@pytest.mark.parametrize("mutate, expected", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_config(tmp_path, mutate, expected):
    cfg = ch5_cfg()
    mutate(cfg)
    code, out, err = run(["solve", str(write(tmp_path, cfg)), "--out", str(tmp_path / "out"), "--no-plots"])
    assert code == 2, (out, err)
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"twostage: error: {expected}"), lines[0]
    with pytest.raises(ConfigError) as info:       # the API gives the same one-line message
        build(cfg)
    assert lines[0] == f"twostage: error: {info.value}"
    assert not (tmp_path / "out" / "result.json").exists()
