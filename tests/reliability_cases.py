"""Shared pieces of the reliability tests (``tests/test_reliability_*.py``) and ``scripts/fuzz_counts.py``.

Not a test module: hypothesis strategies that generate valid and malformed configurations for every
entry point, a runner for the CLI in-process, the checks every outcome must pass, and a counter of
the cases tried (written to ``$TWOSTAGE_FUZZ_COUNTS`` when that is set).
"""
from __future__ import annotations

import contextlib
import copy
import dataclasses
import io
import json
import math
import os
import re
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import yaml
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from twostage import SolverError
from twostage.cli import app as cli
from twostage.config import registry

#: Cases tried per entry point, and the outcomes (``COUNTS[entry][outcome]``).
COUNTS: dict[str, Counter] = defaultdict(Counter)


#: The test suite's share of the documented example counts (docs/reliability.md lists them at scale 1,
#: what ``scripts/fuzz_counts.py`` runs by default; ``--scale 10`` runs ten times as many).
SUITE_SCALE = 0.25


def examples(n: int) -> int:
    """``n`` scaled by ``$TWOSTAGE_FUZZ_SCALE`` (default :data:`SUITE_SCALE`; ``scripts/fuzz_counts.py``
    sets it)."""
    return max(1, int(round(n * float(os.environ.get("TWOSTAGE_FUZZ_SCALE", str(SUITE_SCALE))))))


def fuzz_settings(n: int, **kw) -> settings:
    """Deterministic (``derandomize``) hypothesis settings with ``examples(n)`` examples, no deadline."""
    return settings(max_examples=examples(n), deadline=None, derandomize=True, database=None,
                    suppress_health_check=list(HealthCheck), **kw)


def record(entry: str, outcome: str) -> None:
    COUNTS[entry]["cases"] += 1
    COUNTS[entry][outcome] += 1


def dump_counts() -> None:
    path = os.environ.get("TWOSTAGE_FUZZ_COUNTS")
    if not path:
        return
    old = json.loads(Path(path).read_text()) if Path(path).exists() else {}
    for entry, c in COUNTS.items():
        old[entry] = dict(c)
    Path(path).write_text(json.dumps(old, indent=1, sort_keys=True))


# ----------------------------------------------------------------------------- running the CLI
def run_cli(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(argv))
    return code, out.getvalue(), err.getvalue()


class _Stubbed(SolverError):
    pass


@contextlib.contextmanager
def build_only():
    """Stub every problem type's solve (raises a marked SolverError): the CLI then stops after the
    configuration is built, with exit 3 and the marker on stderr. The stub goes into the registry
    (:data:`twostage.config.registry.PROBLEMS`) and into any table the CLI keeps of its own."""
    tables = [registry.PROBLEMS] + ([cli.PROBLEM_KINDS] if hasattr(cli, "PROBLEM_KINDS") else [])
    saved = [dict(t) for t in tables]

    def stub(problem, **options):
        raise _Stubbed("stub: built, not solved in this test")

    try:
        for table, old in zip(tables, saved):
            for name, kind in old.items():
                table[name] = dataclasses.replace(kind, solve=stub)
        yield
    finally:
        for table, old in zip(tables, saved):
            table.clear()
            table.update(old)


def one_line(err: str) -> str:
    """The single stderr line (asserts: exactly one line, no traceback)."""
    assert "Traceback" not in err, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    return lines[0]


_INDEX = re.compile(r"\[[^\]]*\]")


def named_keys(message: str) -> list[str]:
    """Key paths an error message starts with (``"a.b[2], a.c: ..."`` -> ``["a.b", "a.c"]``)."""
    head = message.split(": ", 1)[0]
    return [_INDEX.sub("", part).strip() for part in head.split(", ")]


def names_a_key(message: str, top_level: set[str], file: str) -> bool:
    """The message (after ``twostage: error: ``) starts with a key path of the configuration, a
    command-line option or the configuration file's name."""
    if message.startswith(file) or message.startswith("--"):
        return True
    if re.search(r": (unknown keys?|missing required keys?)\b", message):  # names the keys it lists
        return True
    keys = named_keys(message)
    return bool(keys) and all(k.split(".")[0] in top_level for k in keys)


# ----------------------------------------------------------------------------- configurations
TC_BASE: dict = {
    "problem": "time_costly",
    "dynamics": {"preset": "double_integrator", "dim": 2},
    "weights": {"Q": 1, "R": 1},
    "areas": {"D_p": 1, "d1": 4, "d2": 1},
    "x0": [8, -3, 0, 2],
    "t0": 3,
    "T": 2,
    "time_cost": [0, 200],
    "solver": {"tolerance": 1.0e-3, "scan_points": 6, "qc2qp": "CLARABEL"},
}
TC_TOP = set(TC_BASE) | {"position"}   # a mutated model may leave the kinematic form: "position: missing"

#: time_costly with the issue-12 keys: position and two ellipsoids (every key of the new forms given)
TC_ELLIPSOIDS: dict = dict(TC_BASE, position=[0, 1], areas={
    "area": {"shape": [[1, 0.2], [0.2, 0.8]], "radius": 4, "center": [0.5, 0.2]},
    "target": {"shape": [[2, 0.3], [0.3, 1]], "radius": 1, "center": [0.9, -0.4]}})
TC_ELLIPSOIDS_TOP = set(TC_ELLIPSOIDS)

DA_BASE: dict = {
    "problem": "denied_area",
    "dynamics": {"A": [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]], "B": [[0, 0], [0, 0], [1, 0], [0, 1]],
                 "Ts": 0.1},
    "weights": {"Q": 1, "R": 1},
    "areas": {"D_p": 1, "d1": 4, "d2": 2},
    "x0": [6, 0, -1, 0],
    "perturbation": {"box": 0.05},
    "controller": {"type": "robust_mpc", "Ns_max": 8, "inner_steps": 5, "switch_rule": "planned"},
    "simulation": {"trials": 1, "seed": 0, "sampler": "uniform", "switch_margin": 1.5, "workers": 1},
}
DA_TOP = set(DA_BASE) | {"position"}


def zoh_double_integrator(Ts: float, dim: int = 2) -> tuple[list, list]:
    """The exact ZOH (5.2) of the double integrator: Ad = [[I, Ts I], [0, I]], Bd = [[Ts^2/2 I], [Ts I]]."""
    eye = [[float(i == j) for j in range(dim)] for i in range(dim)]
    zero = [[0.0] * dim for _ in range(dim)]
    Ad = [r + [Ts * x for x in r] for r in eye] + [z + r for z, r in zip(zero, eye)]
    Bd = [[0.5 * Ts * Ts * x for x in r] for r in eye] + [[Ts * x for x in r] for r in eye]
    return Ad, Bd


#: denied_area with the issue-12 keys: a discrete model {Ad, Bd, Ts} and the discrete weights {Qd, Rd}
DA_DISCRETE: dict = dict(DA_BASE, dynamics=dict(zip(("Ad", "Bd"), zoh_double_integrator(0.1)), Ts=0.1),
                         weights={"Qd": 0.1, "Rd": 0.1})
DA_DISCRETE_TOP = set(DA_DISCRETE) | {"position"}

#: denied_area with the issue-12 keys position and two off-centre ellipsoids (every key of the new forms given)
DA_ELLIPSOIDS: dict = dict(DA_BASE, position=[0, 1], areas={
    "area": {"shape": [[1, 0.2], [0.2, 0.8]], "radius": 4, "center": [0.5, 0.2]},
    "target": {"shape": [[2, 0.3], [0.3, 1]], "radius": 1, "center": [0.9, -0.4]}})
DA_ELLIPSOIDS_TOP = set(DA_ELLIPSOIDS)

#: Keys whose values are names (strings are legal there).
STRING_KEYS = {"problem", "dynamics.preset", "solver.qc2qp", "controller.type", "controller.switch_rule",
               "simulation.sampler"}

HUGE_INT = 10 ** 400
#: Values that are wrong for every key of the schemas (a type, NaN/inf, an integer beyond float).
ALWAYS_BAD = [None, True, False, float("nan"), float("inf"), float("-inf"), HUGE_INT, -HUGE_INT, {"a": 1}, [None],
              [float("nan")], [[]], [[1, 2], [3]], ["x"], [True]]
#: Values that may be wrong or right depending on the key (shapes, signs, magnitudes).
MAYBE_BAD = ["abc", "", [], -1, 0, -1e-9, 1e308, -1e308, 5e-324, 1e-300, 1e-12, 1e12, 2.5, 7, [1, 2, 3],
             [[1, 2, 3]], [1, 2, 3, 4, 5, 6], [[1, 0], [0, 1]], [1e308, 0, 0, 0], [0, 0, 0, 0]]


def leaf_paths(cfg: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path into ``cfg`` (sections, keys, list entries), as tuples of keys/indices."""
    out = [prefix] if prefix else []
    if isinstance(cfg, dict):
        for k, v in cfg.items():
            out += leaf_paths(v, prefix + (k,))
    elif isinstance(cfg, list):
        for i, v in enumerate(cfg):
            out += leaf_paths(v, prefix + (i,))
    return out


def dotted(path: tuple) -> str:
    s = ""
    for p in path:
        s += f"[{p}]" if isinstance(p, int) else (f".{p}" if s else str(p))
    return s


def set_path(cfg: dict, path: tuple, value: Any) -> dict:
    c = copy.deepcopy(cfg)
    node = c
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return c


def del_path(cfg: dict, path: tuple) -> dict:
    c = copy.deepcopy(cfg)
    node = c
    for p in path[:-1]:
        node = node[p]
    del node[path[-1]]
    return c


def must_reject(path: tuple, value: Any) -> bool:
    """Whether setting ``path`` to ``value`` can never be a valid configuration."""
    key = dotted(tuple(p for p in path if not isinstance(p, int)))
    if any(value is v for v in (None, True, False)) or isinstance(value, bool):
        return True
    if isinstance(value, float) and not math.isfinite(value):
        return True
    if isinstance(value, int) and abs(value) >= HUGE_INT:
        return True
    if isinstance(value, str):
        return key not in STRING_KEYS or isinstance(path[-1], int)
    if isinstance(value, dict):
        return True   # no key of the schemas takes an arbitrary mapping {"a": 1}
    if isinstance(value, list) and value and (value[0] is None or value[0] is True or value[0] == [] or
                                              value == [[1, 2], [3]] or value == ["x"] or
                                              (isinstance(value[0], float) and math.isnan(value[0]))):
        return True
    return False


def mutations(base: dict) -> st.SearchStrategy:
    """One mutation of ``base``: ``("set", path, value)``, ``("del", path)``, ``("add", section, key)``
    or ``("text", yaml_text)`` (a whole file that is not a valid configuration)."""
    paths = [p for p in leaf_paths(base) if p != ("problem",)]
    sections = [()] + [p for p in paths if isinstance(_get(base, p), dict)]
    setv = st.tuples(st.just("set"), st.sampled_from(paths),
                     st.one_of(st.sampled_from(ALWAYS_BAD), st.sampled_from(MAYBE_BAD),
                               st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10 ** 6),
                               st.lists(st.floats(-1e3, 1e3), max_size=7)))
    delete = st.tuples(st.just("del"), st.sampled_from([p for p in paths if not isinstance(p[-1], int)]))
    add = st.tuples(st.just("add"), st.sampled_from(sections), st.sampled_from(["foo", "Q ", "tolerence", "1", "d3"]))
    text = st.tuples(st.just("text"), st.sampled_from([
        "", "# only a comment\n", "- a\n- b\n", "42\n", "just a string\n", "a: [1, 2\n", "a: {b: 1\n",
        "problem: time_costly\nproblem: denied_area\n", "\t- tab\n", "x: !!python/object:os.system ls\n",
        "? [1, 2]\n: 3\n", "problem: [time_costly]\n", "problem: null\n", "problem: timecostly\n", "{}\n", "[]\n",
        "problem: time_costly\n", "problem: denied_area\n", "\x00\x01binary"]))
    probname = st.tuples(st.just("set"), st.just(("problem",)),
                         st.sampled_from([None, 3, "time costly", "denied", "TIME_COSTLY", ["time_costly"]]))
    return st.one_of(setv, setv, setv, delete, add, text, probname)


def _get(cfg: Any, path: tuple) -> Any:
    node = cfg
    for p in path:
        node = node[p]
    return node


def apply_mutation(base: dict, mut: tuple) -> tuple[str | None, dict | None]:
    """-> (yaml text, mutated mapping or None for a 'text' mutation)."""
    kind = mut[0]
    if kind == "text":
        return mut[1], None
    if kind == "set":
        cfg = set_path(base, mut[1], mut[2])
    elif kind == "del":
        cfg = del_path(base, mut[1])
    else:
        cfg = copy.deepcopy(base)
        node = _get(cfg, mut[1]) if mut[1] else cfg
        node[mut[2]] = 1
    return dump_yaml(cfg), cfg


class _Dumper(yaml.SafeDumper):
    pass


def _float_repr(dumper, value):
    if math.isnan(value):
        return dumper.represent_scalar("tag:yaml.org,2002:float", ".nan")
    if math.isinf(value):
        return dumper.represent_scalar("tag:yaml.org,2002:float", ".inf" if value > 0 else "-.inf")
    return dumper.represent_scalar("tag:yaml.org,2002:float", repr(value))


_Dumper.add_representer(float, _float_repr)


def dump_yaml(cfg: Any) -> str:
    return yaml.dump(cfg, Dumper=_Dumper, sort_keys=False, allow_unicode=True)


# ----------------------------------------------------------------------------- valid configurations
def _pos(lo: float, hi: float) -> st.SearchStrategy:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _quad(S: list, y: list) -> float:
    return sum(y[i] * S[i][j] * y[j] for i in range(len(y)) for j in range(len(y)))


@st.composite
def _ellipsoids(draw, dim: int, r1: float, r2: float) -> tuple[dict, dict]:
    """An area {shape S1 (SPD), radius r1, center c1} and a target inside it: shape S1 + E (E a PSD
    diagonal), radius r2 < r1, centre c1 + u with |u|_S1 <= 0.9 (r1 - r2)."""
    L = [[draw(_pos(0.5, 1.5)) if i == j else (draw(_pos(-0.3, 0.3)) if j < i else 0.0) for j in range(dim)]
         for i in range(dim)]
    S1 = [[sum(L[i][k] * L[j][k] for k in range(dim)) for j in range(dim)] for i in range(dim)]
    c1 = draw(st.lists(_pos(-1, 1), min_size=dim, max_size=dim))
    u = draw(st.lists(_pos(-1, 1), min_size=dim, max_size=dim).filter(lambda v: sum(x * x for x in v) > 0.01))
    scale = 0.9 * (r1 - r2) * draw(_pos(0, 1)) / math.sqrt(_quad(S1, u))
    c2 = [c + scale * x for c, x in zip(c1, u)]
    E = draw(st.lists(_pos(0, 1), min_size=dim, max_size=dim))
    S2 = [[S1[i][j] + (E[i] if i == j else 0.0) for j in range(dim)] for i in range(dim)]
    return {"shape": S1, "radius": r1, "center": c1}, {"shape": S2, "radius": r2, "center": c2}


#: time_costly models besides the thesis's preset: the area given as ellipsoids (with or without position), or
#: the double integrator with the velocity first (x = [x_v; x_p], position: [p, .., 2p - 1])
TC_VARIANTS = ("thesis", "thesis", "ellipsoids", "velocity_first")


@st.composite
def tc_valid(draw) -> dict:
    """A valid time_costly configuration (2-D or 3-D double integrator, random weights/areas/x0/times),
    cheap to solve (6 scan points); one in four with off-centre ellipsoids, one in four velocity-first."""
    variant = draw(st.sampled_from(TC_VARIANTS))
    dim = draw(st.sampled_from([2, 2, 3]))
    n = 2 * dim
    d1 = draw(_pos(1.0, 5.0))
    d2 = d1 * draw(_pos(0.1, 0.95))
    direction = draw(st.lists(_pos(-1, 1), min_size=dim, max_size=dim).filter(lambda v: sum(x * x for x in v) > 0.1))
    radius = d1 * draw(_pos(1.1, 4.0))
    areas: dict = {"D_p": 1, "d1": d1, "d2": d2}
    S, center = [[float(i == j) for j in range(dim)] for i in range(dim)], [0.0] * dim
    if variant == "ellipsoids":
        area, target = draw(_ellipsoids(dim, d1, d2))
        areas, S, center = {"area": area, "target": target}, area["shape"], area["center"]
    norm = math.sqrt(_quad(S, direction))
    pos = [c + radius * x / norm for c, x in zip(center, direction)]
    vel = draw(st.lists(_pos(-3, 3), min_size=dim, max_size=dim))
    Q = draw(st.one_of(_pos(0, 10), st.lists(_pos(0, 10), min_size=n, max_size=n), st.sampled_from([1e-3, 1e3])))
    R = draw(st.one_of(_pos(0.05, 10), st.lists(_pos(0.05, 10), min_size=dim, max_size=dim)))
    cfg = {
        "problem": "time_costly",
        "dynamics": {"preset": "double_integrator", "dim": dim},
        "weights": {"Q": Q, "R": R},
        "areas": areas,
        "x0": pos + vel,
        "t0": draw(_pos(0.5, 6.0)),
        "T": draw(_pos(0.3, 4.0)),
        "time_cost": [draw(_pos(0, 10)), draw(_pos(0.5, 300))] + draw(st.lists(_pos(0, 5), max_size=1)),
        "solver": {"tolerance": 1e-3, "scan_points": 6},
    }
    if variant == "ellipsoids" and draw(st.booleans()):
        cfg["position"] = list(range(dim))            # given, as it would be inferred
    if variant == "velocity_first":                   # x = [x_v; x_p]: x_p' = x_v, x_v' = u
        Z, I = [[0.0] * dim for _ in range(dim)], [[float(i == j) for j in range(dim)] for i in range(dim)]
        cfg["dynamics"] = {"A": [z + z for z in Z] + [i + z for i, z in zip(I, Z)], "B": I + Z}
        cfg["position"] = list(range(dim, n))
        cfg["x0"] = vel + pos
    return cfg


#: Position values for ``position`` against a 2 x 2 area shape (n = 4): valid ones and every way to be wrong
#: (duplicates, out of range, negative, another length than the shape, not integers, not a list).
POSITION_VALUES = st.one_of(
    st.lists(st.integers(-3, 7), min_size=0, max_size=5),
    st.permutations([0, 1, 2, 3]).map(lambda idx: list(idx[:2])),          # valid: two distinct states
    st.sampled_from([[0, 0], [1, 1, 0], [0, 4], [4, 5], [-1, 0], [0], [0, 1, 2], [0, 1, 2, 3], [0, 1.5], [0.0, 1.0],
                     [0, "1"], [[0], [1]], [None, 1], [True, 0], 0, 1.0, "0, 1", {"x": 0}, None, [HUGE_INT, 0]]))


def position_is_valid(value: Any, n: int = 4, p: int = 2) -> bool:
    """Distinct integers (integral floats allowed) in [0, n), exactly ``p`` of them."""
    if not isinstance(value, list) or len(value) != p:
        return False
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
        return False
    if any(isinstance(v, float) and not v.is_integer() for v in value):
        return False
    idx = [int(v) for v in value]
    return len(set(idx)) == p and all(0 <= k < n for k in idx)


@st.composite
def da_valid(draw) -> dict:
    """A valid, cheap denied_area configuration (2-D double integrator, Ns_max 6-9, one trial)."""
    d1 = draw(_pos(2.0, 4.0))
    d2 = d1 * draw(_pos(0.4, 0.7))
    ang = draw(_pos(0, 2 * math.pi))
    r = d1 + draw(_pos(0.8, 2.0))
    x0 = [r * math.cos(ang), r * math.sin(ang), draw(_pos(-1, 1)), draw(_pos(-1, 1))]
    box = draw(st.one_of(_pos(0.005, 0.05), st.lists(_pos(0.005, 0.05), min_size=4, max_size=4)))
    pert = draw(st.sampled_from(["box", "G"]))
    if pert == "box":
        perturbation = {"box": box}
    else:
        h = box if isinstance(box, list) else [box] * 4
        G = [[1 if j == i else 0 for j in range(4)] for i in range(4)] + \
            [[-1 if j == i else 0 for j in range(4)] for i in range(4)]
        perturbation = {"G": G, "g": h + h}
    ctype = draw(st.sampled_from(["robust_mpc", "robust_mpc", "nominal"]))
    controller = {"type": ctype, "Ns_max": draw(st.integers(6, 9)), "inner_steps": draw(st.integers(4, 6))}
    if ctype == "robust_mpc":
        controller["switch_rule"] = draw(st.sampled_from(["planned", "definition-5.2"]))
    Ts = draw(st.sampled_from([0.1, 0.15]))
    Q, R = draw(_pos(0.1, 3)), draw(_pos(0.1, 3))
    dynamics = {"preset": "double_integrator", "dim": 2, "Ts": Ts}
    if draw(st.booleans()):                      # the same model given discrete (its exact ZOH)
        dynamics = dict(zip(("Ad", "Bd"), zoh_double_integrator(Ts)), Ts=Ts)
    weights = {"Qd": Ts * Q, "Rd": Ts * R} if draw(st.booleans()) else {"Q": Q, "R": R}
    simulation = {"trials": 1, "seed": draw(st.integers(0, 2 ** 32)),
                  "sampler": draw(st.sampled_from(["uniform", "vertex"]))}
    if draw(st.booleans()):                      # else 0.375 d1
        simulation["switch_margin"] = draw(_pos(0.2, 2.0))
    return {
        "problem": "denied_area",
        "dynamics": dynamics,
        "weights": weights,
        "areas": {"D_p": 1, "d1": d1, "d2": d2},
        "x0": x0,
        "perturbation": perturbation,
        "controller": controller,
        "simulation": simulation,
    }


# ----------------------------------------------------------------------------- sweep specs
_SWEEP_VALUE = st.one_of(st.sampled_from(ALWAYS_BAD + MAYBE_BAD), st.floats(-10, 10), st.integers(-3, 40),
                         st.sampled_from(["planned", "definition-5.2", "uniform", "vertex", "robust_mpc", "nominal"]))
_SWEEP_PARAMS = ["x0", "box", "d1", "d2", "Ns_max", "inner_steps", "switch_rule", "controller", "sampler",
                 "switch_margin", "weights.R", "controller.Ns", "areas.D_p", "seed", "bogus", "areas", "nope.x",
                 "simulation.trials", 3, ""]


@st.composite
def sweep_specs(draw) -> dict:
    """A ``sweep`` section (valid or not): grid lists, random distributions, replicates, seed, flags."""
    sec: dict = {}
    if draw(st.booleans()):
        grid = {}
        for name in draw(st.lists(st.sampled_from(_SWEEP_PARAMS), max_size=3, unique=True)):
            grid[name] = draw(st.one_of(st.lists(_SWEEP_VALUE, max_size=4), _SWEEP_VALUE,
                                        st.sampled_from([[0.02, 0.05], [2, 2.5], [[6, 0, -1, 0], [7, 0, -1, 0]],
                                                         [6, 8], ["planned", "definition-5.2"]])))
        sec["grid"] = draw(st.one_of(st.just(grid), st.sampled_from([None, [], "grid", {}])))
    if draw(st.booleans()):
        rnd: dict = {"samples": draw(st.one_of(st.integers(-2, 6), st.sampled_from([None, "3", 2.5, HUGE_INT])))}
        for name in draw(st.lists(st.sampled_from(_SWEEP_PARAMS), max_size=2, unique=True)):
            dist = draw(st.sampled_from(["uniform", "loguniform", "integers", "choice", "normal"]))
            args = draw(st.one_of(st.sampled_from([[0.01, 0.1], [1, 3], [3, 1], [[5, 0, -1, 0], [7, 1, 0, 1]],
                                                   [0, 1], [-1, 1], ["a", "b"], [], [1], [1, 2, 3]]),
                                  st.lists(_SWEEP_VALUE, max_size=3), _SWEEP_VALUE))
            rnd[name] = draw(st.one_of(st.just({dist: args}), st.sampled_from([{"uniform": [0, 1], "choice": [1]},
                                                                               "uniform", None])))
        sec["random"] = rnd
    for key, strat in (("replicates", st.one_of(st.integers(-1, 4), st.sampled_from([None, "2", 1.5, HUGE_INT]))),
                       ("seed", st.one_of(st.integers(-1, 2 ** 70), st.sampled_from([None, "0", 0.5]))),
                       ("common_random_numbers", st.sampled_from([True, False, "yes", 1, None])),
                       ("workers", st.one_of(st.integers(-1, 8), st.sampled_from([None, "2"]))),
                       ("scheduler", st.sampled_from(["local", "tcp://127.0.0.1:8786", "", 3, None])),
                       ("bogus", st.just(1))):
        if draw(st.integers(0, 4)) == 0:
            sec[key] = draw(strat)
    return sec


# ----------------------------------------------------------------------------- bat data sets
def _good_recording(n: int, jitter: float, speed: float) -> list[list[float]]:
    rows = []
    for k in range(n):
        t = k / 200.0
        rows.append([t, 1.0 - speed * t + jitter * math.sin(7 * k), 0.5 - 0.5 * speed * t, 0.3 + jitter * math.cos(k)])
    return rows


@st.composite
def bat_recordings(draw) -> bytes:
    """One trial CSV: good, or broken in one of many ways (as raw bytes)."""
    n = draw(st.integers(0, 120))
    rows = _good_recording(n, draw(st.floats(0, 0.01)), draw(st.floats(0.1, 3.0)))
    header = "t,x,y,z"
    kind = draw(st.sampled_from(["good", "good", "nan", "text", "missing_col", "no_header", "nonmono", "dup_t",
                                 "extra_cols", "order", "binary", "random_text", "empty", "comments", "huge",
                                 "short_row", "quoted", "inf", "crlf", "bom", "constant"]))
    if kind == "binary":
        return draw(st.binary(max_size=200))
    if kind == "random_text":
        return draw(st.text(max_size=300)).encode("utf-8", "surrogatepass")
    if kind == "empty":
        return b""
    lines = [header] + [",".join(repr(v) for v in r) for r in rows]
    if rows:
        i = draw(st.integers(1, len(lines) - 1))
        if kind == "nan":
            lines[i] = lines[i].rsplit(",", 1)[0] + ",nan"
        elif kind == "inf":
            lines[i] = "inf," + lines[i].split(",", 1)[1]
        elif kind == "text":
            lines[i] = lines[i].replace(",", ",abc,", 1)
        elif kind == "short_row":
            lines[i] = lines[i].rsplit(",", 2)[0]
        elif kind == "nonmono" and i > 1:
            lines[i], lines[i - 1] = lines[i - 1], lines[i]
        elif kind == "dup_t" and i > 1:
            lines[i] = lines[i - 1]
        elif kind == "huge":
            lines[i] = lines[i].split(",", 1)[0] + ",1e308,-1e308,1e300"
        elif kind == "quoted":
            lines[i] = ",".join(f'"{v}"' for v in lines[i].split(","))
    if kind == "missing_col":
        lines[0] = "t,x,y"
    elif kind == "no_header":
        lines = lines[1:]
    elif kind == "extra_cols":
        lines = [ln + ",1" for ln in lines]
        lines[0] = header + ",speed"
    elif kind == "order":
        lines[0] = "Z, Y ,X,T"
    elif kind == "comments":
        lines.insert(0, "# recorded 2017")
        lines.insert(len(lines) // 2, "   # a comment in the middle")
    elif kind == "constant":
        lines = [header] + [f"{k / 200.0!r},0.0,0.0,0.0" for k in range(max(n, 1))]
    text = ("\r\n" if kind == "crlf" else "\n").join(lines) + "\n"
    data = text.encode()
    return b"\xef\xbb\xbf" + data if kind == "bom" else data


@st.composite
def bat_datasets(draw) -> dict[str, bytes]:
    """A data directory's files: a trials file (CSV or YAML, good or broken) and up to 3 recordings."""
    ids = ["a1", "b-2", "c.3"][: draw(st.integers(1, 3))]
    files = {f"{i}.csv": draw(bat_recordings()) for i in ids}
    if draw(st.integers(0, 4)) == 0:
        files["stray.csv"] = draw(bat_recordings())
    rows = []
    for i in ids:
        broken = draw(st.integers(0, 9)) == 0          # one entry in ten is broken somewhere
        radius = draw(st.sampled_from(["", "x", "nan", "-1", "0.05", "1e400", "inf"] if broken else
                                      ["0.5", "0.75", "1.0"]))
        speaker = draw(st.sampled_from(["maybe", ""] if broken else ["plays", "silent", "yes", "0"]))
        tgt = draw(st.sampled_from([["", "0", "0"], ["nan", "0", "0"]] if broken else
                                   [["0", "0", "0"], ["0.1", "-0.2", "0.3"]]))
        rows.append([i, str(radius), speaker, *tgt])
    kind = draw(st.sampled_from(["csv"] * 10 + ["yaml"] * 10 + ["both", "none", "bad_yaml", "yaml_list",
                                 "csv_missing_col", "csv_dup", "csv_ragged", "yaml_scalar", "csv_badid"]))
    head = "trial,radius,speaker,target_x,target_y,target_z"
    csv_text = "\n".join([head] + [",".join(r) for r in rows]) + "\n"
    yaml_doc = {"synthetic": draw(st.sampled_from([True, False, True, False, "yes", "perhaps"])),
                "trials": [{"id": r[0], "radius": _num_or_str(r[1]), "speaker": r[2],
                            "target": [_num_or_str(x) for x in r[3:]]} for r in rows]}
    if kind in ("csv", "both"):
        files["trials.csv"] = csv_text.encode()
    if kind in ("yaml", "both"):
        files["trials.yaml"] = dump_yaml(yaml_doc).encode()
    if kind == "bad_yaml":
        files["trials.yaml"] = b"trials: [\n  {id: a1, radius: 0.5\n"
    elif kind == "yaml_list":
        files["trials.yml"] = dump_yaml(yaml_doc["trials"]).encode()
    elif kind == "yaml_scalar":
        files["trials.yaml"] = b"42\n"
    elif kind == "csv_missing_col":
        files["trials.csv"] = csv_text.replace(",target_z", "", 1).encode()
    elif kind == "csv_dup":
        files["trials.csv"] = (csv_text + ",".join(rows[0]) + "\n").encode()
    elif kind == "csv_ragged":
        files["trials.csv"] = (csv_text + "zz,1\n").encode()
    elif kind == "csv_badid":
        files["trials.csv"] = (csv_text + "../x,0.5,plays,0,0,0\n").encode()
    return files


def _num_or_str(s: str):
    try:
        return float(s)
    except ValueError:
        return s


# ----------------------------------------------------------------------------- API arguments
def api_values(good: Any, shape: tuple | None) -> st.SearchStrategy:
    """The good value of an argument, or a bad one: wrong type/shape, NaN/inf, huge/tiny, empty."""
    import numpy as np

    bad = [None, "x", True, [], [[]], float("nan"), float("inf"), -1.0, 0.0, 1e308, 5e-324, {"a": 1}, object()]
    if shape is not None:
        bad += [np.full(shape, np.nan), np.full(shape, np.inf), np.zeros(shape), -np.ones(shape),
                np.ones(tuple(s + 1 for s in shape)), 1e200 * np.ones(shape), np.ones(shape)[..., :1]]
    return st.one_of(st.just(good), st.just(good), st.sampled_from(bad))
