"""Fuzzing every entry point (issue "Reliability", part 1) with hypothesis.

* ``twostage solve`` with random *malformed* ``time_costly`` / ``denied_area`` configurations (one
  mutation of a valid file: a wrong type, shape, NaN/inf, huge or tiny magnitude, empty list, deleted
  or unknown key, or a file that is not a mapping / not YAML): exit 2 and exactly one stderr line that
  names a key, never a traceback.  These runs stop after the configuration is built (the solve is
  stubbed); a mutation that happens to be valid reaches the stub.
* ``twostage solve`` with random *valid* configurations (solved for real, on cheap instances): exit 0
  with a strict-JSON result.json whose claims are rechecked, or exit 2/3 with one clear line.
* The ``sweep`` spec (expansion and validation only), the bat data loader and ``twostage bat`` on
  random/broken CSV and trials files, and the API constructors and solvers.

Counts per entry point are in ``reliability_cases.COUNTS`` (``scripts/fuzz_counts.py`` prints them;
``TWOSTAGE_FUZZ_SCALE`` multiplies the number of examples).  Examples are derandomized: the same
cases every run.
"""
from __future__ import annotations

import copy
import json
import shutil

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import reliability_cases as rc
from twostage import ConfigError, SolverError
from twostage.campaign.spec import load_campaign


@pytest.fixture(scope="module", autouse=True)
def _counts():
    yield
    rc.dump_counts()
    for entry, c in sorted(rc.COUNTS.items()):
        print(f"fuzz {entry}: {dict(c)}")


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


def strict_json(path):
    def reject(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(path.read_text(encoding="utf-8"), parse_constant=reject)


# ----------------------------------------------------------------------------- malformed configurations
def _malformed(entry: str, base: dict, top: set, work, mut) -> str:
    text, cfg = rc.apply_mutation(base, mut)
    path = work / f"{entry}.yaml"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    with rc.build_only():
        code, _, err = rc.run_cli(["solve", str(path), "--out", str(work / "out"), "--no-plots"])
    if code == 3 and "stub: built" in err:       # this mutation is a valid configuration
        assert not (mut[0] == "set" and rc.must_reject(mut[1], mut[2])), (mut, "accepted")
        rc.record(entry, "valid after mutation")
        return "valid"
    assert code == 2, (mut, code, err)
    line = rc.one_line(err)
    assert line.startswith("twostage: error: "), line
    msg = line[len("twostage: error: "):]
    assert rc.names_a_key(msg, top, str(path)) or "unknown key" in msg, (mut, msg)
    rc.record(entry, "exit 2, one line naming the key")
    return "rejected"


@rc.fuzz_settings(600)
@given(rc.mutations(rc.TC_BASE))
def test_time_costly_malformed_configs(work, mut):
    assert _malformed("time_costly malformed", rc.TC_BASE, rc.TC_TOP, work, mut) in ("valid", "rejected")


@rc.fuzz_settings(300)
@given(rc.mutations(rc.DA_DISCRETE))
def test_denied_area_malformed_discrete_model(work, mut):
    """The issue-12 keys dynamics: {Ad, Bd, Ts} and weights: {Qd, Rd} mutated like the others."""
    assert _malformed("denied_area malformed (discrete)", rc.DA_DISCRETE, rc.DA_DISCRETE_TOP, work, mut) in (
        "valid", "rejected")


@rc.fuzz_settings(400)
@given(rc.mutations(rc.TC_ELLIPSOIDS))
def test_time_costly_malformed_ellipsoids_and_position(work, mut):
    """The issue-12 keys (position, areas.area/target with shape, radius, center) mutated like the others."""
    assert _malformed("time_costly malformed (ellipsoids)", rc.TC_ELLIPSOIDS, rc.TC_ELLIPSOIDS_TOP, work, mut) in (
        "valid", "rejected")


@rc.fuzz_settings(200)
@given(rc.mutations(rc.DA_ELLIPSOIDS))
def test_denied_area_malformed_ellipsoids_and_position(work, mut):
    """denied_area's issue-12 keys (position, areas.area/target with shape, radius, center) mutated likewise."""
    assert _malformed("denied_area malformed (ellipsoids)", rc.DA_ELLIPSOIDS, rc.DA_ELLIPSOIDS_TOP, work, mut) in (
        "valid", "rejected")


@rc.fuzz_settings(300)
@given(rc.POSITION_VALUES, st.sampled_from(["ellipsoids", "shorthand"]),
       st.sampled_from([rc.TC_ELLIPSOIDS, rc.DA_ELLIPSOIDS]))
def test_bad_position_is_one_line_naming_position(position, areas, base):
    """Duplicates, out of range, another length than the areas' shape, not integers: ``position: ...``; a valid
    position builds (or fails on another key: x0 inside the area when the 'positions' are velocities), for
    time_costly and denied_area."""
    from twostage.config.registry import build

    cfg = copy.deepcopy(base)
    if areas == "shorthand":
        cfg["areas"] = {"D_p": [[1, 0.2], [0.2, 2]], "d1": 4, "d2": 1}
    cfg["position"] = position
    try:
        build(cfg)
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg
        if rc.position_is_valid(position):
            assert not msg.startswith("position"), (position, msg)
            rc.record("position", "valid, another key rejected")
        else:
            assert msg.startswith("position"), (position, msg)
            rc.record("position", "ConfigError naming position")
        return
    assert rc.position_is_valid(position), (position, "accepted")
    rc.record("position", "valid, built")


@rc.fuzz_settings(600)
@given(rc.mutations(rc.DA_BASE))
def test_denied_area_malformed_configs(work, mut):
    assert _malformed("denied_area malformed", rc.DA_BASE, rc.DA_TOP, work, mut) in ("valid", "rejected")


# ----------------------------------------------------------------------------- valid configurations
def _solve_valid(entry: str, cfg: dict, work) -> dict | None:
    path = work / f"{entry}.yaml"
    path.write_text(rc.dump_yaml(cfg), encoding="utf-8")
    out = work / f"{entry}-out"
    shutil.rmtree(out, ignore_errors=True)
    code, stdout, err = rc.run_cli(["solve", str(path), "--out", str(out), "--no-plots"])
    assert "Traceback" not in err
    if code in (2, 3):
        line = rc.one_line(err)
        assert line.startswith("twostage: error: " if code == 2 else "twostage: solver error: "), line
        rc.record(entry, f"exit {code}, one line")
        return None
    assert code == 0 and err == "", (code, err)
    rc.record(entry, "exit 0, solved")
    return {"result": strict_json(out / "result.json"), "summary": stdout}


#: The branch and bound over tf of each valid configuration is capped (solver.tf_budget) below its default: at
#: the default it spent 46-1055 (EP2) solves per case (most of the test's time) on the proof over tf, which
#: tests/test_timecostly_tf_bound.py checks against a reference.  With 120 it still runs (and proves, or reports
#: the budget spent), or is not started when hopeless, and its bracket is checked below.
TC_VALID_TF_BUDGET = 120


@rc.fuzz_settings(16)
@given(rc.tc_valid())
def test_time_costly_valid_configs(work, cfg):
    cfg = dict(cfg, solver=dict(cfg["solver"], tf_budget=TC_VALID_TF_BUDGET))
    got = _solve_valid("time_costly valid", cfg, work)
    if got is None:
        return
    rc.record("time_costly valid models", "ellipsoids" if "area" in cfg["areas"] else
              "velocity first" if "A" in cfg["dynamics"] else "thesis")
    res, summary = got["result"], got["summary"]
    cert = res["certificate"]
    ver = cert["details"]["verification"]
    # a reported certificate is the re-verified one
    assert cert["strong_duality"] == bool(ver.get("certified")) or not cert["strong_duality"]
    if cert["strong_duality"]:
        tol = ver["tolerances"]
        assert ver["primal_feasible"] and ver["dual_feasible"] and ver["complementary"] and ver["gap_ok"]
        assert ver["gap"] <= tol["gap"] * max(1.0, abs(ver["value"]))
    else:
        assert "WARNING: strong duality was not certified" in summary
    t0, T = cfg["t0"], cfg["T"]
    assert t0 < res["tf"] <= t0 + T * (1 + 1e-12)
    # the bracket of the proof over tf holds the answer (a lower bound of -inf is written as null)
    tc, cost = res["tf_certificate"], res["cost_total"]
    assert cost <= tc["upper_bound"] * (1 + 1e-12) + 1e-12
    assert tc["lower_bound"] is None or tc["lower_bound"] <= cost + 1e-12 * abs(cost)
    if tc["proven"]:
        assert tc["upper_bound"] - tc["lower_bound"] <= tc["rtol"] * abs(tc["upper_bound"]) * (1 + 1e-9)
    else:
        assert tc["reason"]
    # the switching state on the area's boundary, the terminal state in the target, from result.json alone
    pd = res["problem_data"]
    idx = pd["position"]
    assert idx == cfg.get("position", list(range(len(cfg["x0"]) // 2)))

    def level(x, e):
        y = np.array(x)[idx] - np.array(e["center"])
        return float(np.sqrt(y @ np.array(e["shape"]) @ y)) / e["radius"]
    assert level(res["switching_state"], pd["area"]) == pytest.approx(1.0, abs=1e-6)
    assert level(res["terminal_state"], pd["target"]) <= 1 + 1e-6
    if "area" in cfg["areas"]:
        assert pd["area"]["center"] == pytest.approx(cfg["areas"]["area"]["center"], abs=0)
        assert res["certificate"]["path"] in ("p4", "qc2qp", "fallback")
    if not res["checks"]["ok"]:
        assert "WARNING: simulation disagrees" in summary


@rc.fuzz_settings(8)
@given(rc.da_valid())
def test_denied_area_valid_configs(work, cfg):
    got = _solve_valid("denied_area valid", cfg, work)
    if got is None:
        return
    res = got["result"]
    assert res["partial"] is False
    pd = res["problem_data"]
    Dp, d1, d2 = np.array(pd["D_p"]), pd["d1"], pd["d2"]
    margin = res["simulation"]["switch_margin"]
    assert margin == cfg["simulation"].get("switch_margin", 0.375 * cfg["areas"]["d1"])
    Ts = cfg["dynamics"]["Ts"]
    assert (pd["A"] is None) == ("Ad" in cfg["dynamics"]) and (pd["Q"] is None) == ("Qd" in cfg["weights"])
    np.testing.assert_allclose(pd["Ad"], rc.zoh_double_integrator(Ts)[0], rtol=0, atol=1e-14)
    for tr in res["trials"]:
        X = np.array(tr["states"])
        assert np.all(np.isfinite(X))
        norm = lambda x: float(np.sqrt(x[:2] @ Dp @ x[:2]))  # noqa: E731
        dist, term = norm(X[tr["switch_step"]]) - d1, norm(X[-1])
        # the claims are recomputed from the recorded states, never taken from a solver: success = switched
        # outside + target; near_boundary = the thesis's criterion (within the margin of the boundary)
        ok = not tr["error"] and term <= d2
        assert tr["success"] == (dist >= 0 and ok)
        assert tr["near_boundary"] == (0 <= dist <= margin and ok)
    assert res["summary"]["solver_failures"] == sum(bool(t["error"]) for t in res["trials"])
    assert res["recheck"]["dynamics_ok"] and res["recheck"]["all_w_in_W"]


# ----------------------------------------------------------------------------- sweep specs
@rc.fuzz_settings(600)
@given(rc.sweep_specs())
def test_sweep_spec_expansion(sec):
    cfg = dict(copy.deepcopy(rc.DA_BASE), sweep=sec)
    try:
        camp = load_campaign(cfg)
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg
        assert rc.names_a_key(msg, rc.DA_TOP | {"sweep"}, "") or "unknown key" in msg, msg
        rc.record("sweep spec", "ConfigError naming the key")
        return
    assert camp.n_trials == len(camp.cells) * camp.replicates
    seeds = [t.seed for t in camp.trials()]
    assert camp.common_random_numbers or len(set(seeds)) == len(seeds)
    assert load_campaign(copy.deepcopy(cfg)).manifest() == camp.manifest()   # deterministic expansion
    json.dumps(camp.manifest(), allow_nan=False)
    rc.record("sweep spec", "expanded")


# ----------------------------------------------------------------------------- bat data
def _write_dataset(root, files):
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir()
    for name, data in files.items():
        (root / name).write_bytes(data)


@rc.fuzz_settings(300)
@given(rc.bat_datasets())
def test_bat_loader(work, files):
    from twostage.bat.dataset import load_dataset

    root = work / "bat"
    _write_dataset(root, files)
    try:
        ds = load_dataset(root)
    except ConfigError as exc:      # only the directory or the trials file can stop the loader
        assert "\n" not in str(exc)
        assert str(exc).startswith(("trials file", "DATA_DIR")), str(exc)
        rc.record("bat loader", "ConfigError (trials file)")
        return
    accounted = {r.path.name for r in ds.recordings} | {s.file for s in ds.skipped}
    assert all(s.file in accounted for s in ds.specs)      # every listed trial: analysed or skipped
    for s in ds.skipped:
        assert s.reason and "\n" not in s.reason
    for r in ds.recordings:
        assert len(r.t) >= 20 and np.all(np.diff(r.t) > 0) and np.all(np.isfinite(r.xyz))
    rc.record("bat loader", f"loaded, {len(ds.skipped)} skipped" if ds.skipped else "loaded")


@rc.fuzz_settings(100)
@given(rc.bat_datasets())
def test_bat_command(work, files):
    root = work / "batcli"
    _write_dataset(root, files)
    out = work / "batcli-out"
    shutil.rmtree(out, ignore_errors=True)
    code, _, err = rc.run_cli(["bat", str(root), "--out", str(out), "--no-plots"])
    assert "Traceback" not in err
    assert code in (0, 2), (code, err)
    lines = err.splitlines()
    assert all(ln.startswith("twostage bat: ") for ln in lines), err
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("twostage bat: error: ")
        rc.record("twostage bat", "exit 2, one line")
    else:
        res = strict_json(out / "result.json")
        assert len(res["skipped"]) == sum(ln.startswith("twostage bat: skipped") for ln in lines)
        rc.record("twostage bat", "exit 0" + (" with skipped files" if res["skipped"] else ""))


# ----------------------------------------------------------------------------- the API
def _api(entry, fn):
    try:
        out = fn()
    except ConfigError as exc:
        assert "\n" not in str(exc)
        rc.record(entry, "ConfigError")
        return None
    except SolverError:
        rc.record(entry, "SolverError")
        return None
    rc.record(entry, "ok")
    return out


def _tc_good():
    from twostage.linear.lti import double_integrator
    from twostage.timecostly import TimeCost

    return dict(system=double_integrator(2), Q=np.eye(4), R=np.eye(2), D_p=np.eye(2), d1=4.0, d2=1.0,
                x0=np.array([8.0, -3.0, 0.0, 2.0]), t0=3.0, T=2.0, time_cost=TimeCost.polynomial([0, 200]))


_TC_SHAPES = dict(Q=(4, 4), R=(2, 2), D_p=(2, 2), x0=(4,))


@rc.fuzz_settings(400)
@given(st.fixed_dictionaries({k: rc.api_values(v, _TC_SHAPES.get(k)) for k, v in _tc_good().items()}))
def test_api_time_costly_problem(kw):
    from twostage.timecostly import TimeCostlyProblem

    out = _api("API TimeCostlyProblem", lambda: TimeCostlyProblem(**kw))
    assert out is None or isinstance(out, TimeCostlyProblem)


def _tc_ellipsoids_good():
    from twostage.sets import Ellipsoid

    kw = _tc_good()
    del kw["D_p"], kw["d1"], kw["d2"]
    return dict(kw, position=(0, 1), area=Ellipsoid(np.array([[1, 0.2], [0.2, 0.8]]), 4.0, np.array([0.5, 0.2])),
                target={"shape": np.array([[2, 0.3], [0.3, 1]]), "radius": 1.0, "center": np.array([0.9, -0.4])})


@rc.fuzz_settings(300)
@given(st.fixed_dictionaries({k: rc.api_values(v, {"position": (2,)}.get(k)) for k, v in
                              _tc_ellipsoids_good().items() if k in ("position", "area", "target", "x0")}),
       st.sampled_from(["position", "area", "target", "x0"]), rc.POSITION_VALUES, st.data())
def test_api_time_costly_ellipsoids(kw, which, position, data):
    """TimeCostlyProblem(position=, area=, target=) with bad values (and area/target mappings with a bad
    shape, radius or centre): a one-line ConfigError, never another exception."""
    from twostage.timecostly import TimeCostlyProblem

    args = dict(_tc_ellipsoids_good(), **kw)
    if which == "position":
        args["position"] = position
    elif which in ("area", "target"):
        part = data.draw(st.sampled_from(["shape", "radius", "center"]))
        good = {"shape": np.eye(2), "radius": 1.0, "center": np.zeros(2)}[part]
        base = _tc_ellipsoids_good()[which]
        base = base.to_dict() if hasattr(base, "to_dict") else dict(base)
        args[which] = dict(base, **{part: data.draw(rc.api_values(good, np.shape(good) or None))})
    out = _api("API TimeCostlyProblem (ellipsoids)", lambda: TimeCostlyProblem(**args))
    assert out is None or isinstance(out, TimeCostlyProblem)


def _da_good():
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    return dict(A=A, B=B, Ts=0.1, Q=np.eye(4), R=np.eye(2), D_p=np.eye(2), d1=4.0, d2=2.0,
                x0=np.array([6.0, 0, -1, 0]), W=(np.vstack([np.eye(4), -np.eye(4)]), np.full(8, 0.05)),
                Ns_max=6, inner_steps=5)


_DA_SHAPES = dict(A=(4, 4), B=(4, 2), Q=(4, 4), R=(2, 2), D_p=(2, 2), x0=(4,), W=(3, 4))


@rc.fuzz_settings(300)
@given(st.fixed_dictionaries({k: rc.api_values(v, _DA_SHAPES.get(k)) for k, v in _da_good().items()}))
def test_api_denied_area_problem(kw):
    from twostage.denied import DeniedAreaProblem

    out = _api("API DeniedAreaProblem", lambda: DeniedAreaProblem(**kw))
    assert out is None or isinstance(out, DeniedAreaProblem)


@rc.fuzz_settings(250)
@given(st.integers(0, 10 ** 6), st.floats(0.05, 5), st.floats(0.3, 3), st.floats(0.3, 3),
       st.sampled_from(["none", "none", "M", "q", "Gamma1", "Gamma2", "d1", "d2"]), st.data())
def test_api_solve_p4(seed, qscale, d1, d2, which, data):
    """Random (P4) instances (p = 1, exact brute force) and bad arguments: a certified answer is the
    global minimum."""
    from test_qc2qp import brute_p4_p1, p4_matrices, random_p4
    from twostage.qc2qp import solve_p4

    G1, G2 = p4_matrices(1)
    M, q = random_p4(1, seed, qscale)
    args = dict(M=M, q=q, Gamma1=G1, Gamma2=G2, d1=d1, d2=d2)
    if which != "none":
        args[which] = data.draw(rc.api_values(args[which], np.shape(args[which]) or None))
    res = _api("API solve_p4", lambda: solve_p4(**args))
    if res is not None and which == "none" and res.strong_duality:
        best = brute_p4_p1(M, q, d1, d2)
        assert res.value == pytest.approx(best, rel=1e-6, abs=1e-6)
        assert res.verification["certified"]


@rc.fuzz_settings(250)
@given(st.integers(0, 10 ** 6), st.sampled_from(["none", "none", 0, 1, 2, 3, 4, 5, 6, 7]), st.data())
def test_api_solve_qc2qp(seed, which, data):
    """Random 2-D QC2QPs (an ellipsoid and a nonconvex constraint) and bad arguments: a certified
    answer is feasible and no feasible grid point is better."""
    from twostage.qc2qp import solve_qc2qp

    rng = np.random.default_rng(seed)
    A0, Bm, A2 = (rng.standard_normal((2, 2)) for _ in range(3))
    args = [A0 + A0.T, rng.standard_normal(2), Bm @ Bm.T + 0.3 * np.eye(2), 0.1 * rng.standard_normal(2), -1.0,
            A2 + A2.T, 0.1 * rng.standard_normal(2), -float(rng.random())]
    if which != "none":
        args[which] = data.draw(rc.api_values(args[which], np.shape(args[which]) or None))
    res = _api("API solve_qc2qp", lambda: solve_qc2qp(*args))
    if res is None or not res.strong_duality:
        return
    assert max(res.residuals) <= 1e-6
    if which == "none":
        g = np.linspace(-3, 3, 241)
        Z = np.stack([a.ravel() for a in np.meshgrid(g, g)], 1)
        quad = lambda Q, b, c: np.einsum("ki,ij,kj->k", Z, Q, Z) + 2 * Z @ b + c  # noqa: E731
        feas = (quad(*args[2:5]) <= 0) & (quad(*args[5:8]) <= 0)
        if feas.any():
            assert quad(args[0], args[1], 0.0)[feas].min() >= res.value - 1e-6 * max(1.0, abs(res.value))

