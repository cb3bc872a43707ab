"""Issue 12 on the denied area (Chapter 5) for any linear vehicle: ``position`` and areas with their own shape
and centre.

Every check is independent of the library's own label and residual code:

* a model with the velocity first (``position: [2, 3]``) is the thesis's model with permuted states: its
  trials (same perturbations, permuted) have the permuted states of the positions-first trials;
* an off-centre, differently shaped area and target with a discrete model ``(Ad, Bd)`` and an interleaved
  state ``[px, vx, py, vy]`` (``position: [0, 2]``): a short Monte Carlo whose every trial is rechecked here
  with plain numpy from its recorded states (dynamics, ``w_k`` in the box ``W``, switching position outside
  the area, terminal position inside the target);
* (EP5) with off-centre areas (the general QC2QP path) against a direct IPOPT transcription with many starts;
* the exact 2-D switching oracle on an off-centre instance against a brute force (a fine grid of boundary
  points, the convex margin problem for each solved by cvxpy);
* ``FastPMPCSolver`` hands a layout it does not cover (off-centre areas, another selector) to ``PMPCSolver``;
* bad ``position`` values and a target not inside the area are one-line ConfigErrors naming the key.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

from twostage import ConfigError
from twostage.config.denied_area import build_denied_area
from twostage.denied import (DeniedAreaProblem, NominalController, PMPCSolver, RobustMPCController, run_monte_carlo,
                             simulate_trial, trial_rngs)
from twostage.denied.fast_pmpc import FastPMPCSolver
from twostage.denied.oracle import problem_oracle

TS = 0.1
A_DI = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
B_DI = np.vstack([np.zeros((2, 2)), np.eye(2)])
X0 = np.array([10.0, 0.0, 2.0, -5.0])
AREA = {"shape": [[1.0, 0.2], [0.2, 0.8]], "radius": 4.0, "center": [0.5, 0.2]}
TARGET = {"shape": [[2.0, 0.3], [0.3, 1.0]], "radius": 1.5, "center": [0.9, -0.4]}
W_HALF = 0.1


class BoxSampler:
    """Uniform in the box ``[-h, h]^n``, the draw mapped by ``P`` (a permutation of the states)."""

    def __init__(self, n: int, P: np.ndarray | None = None):
        self.n, self.P = n, P

    def __call__(self, rng, k):
        w = rng.uniform(-W_HALF, W_HALF, self.n)
        return w if self.P is None else self.P @ w


def _zoh(A, B, Ts):
    """Exact zero-order hold of the double integrator (closed form, no expm)."""
    n = A.shape[0]
    Ad = np.eye(n) + A * Ts                       # A^2 = 0
    Bd = B * Ts + A @ B * Ts ** 2 / 2
    return Ad, Bd


def _level(y, ell):
    d = np.asarray(y, float) - np.asarray(ell["center"], float)
    return float(d @ np.asarray(ell["shape"], float) @ d)


# ============================================================================ (a) velocity first
def test_velocity_first_model_gives_the_permuted_trials():
    base = DeniedAreaProblem(A=A_DI, B=B_DI, Ts=TS, Q=1, R=1, D_p=1, d1=4.0, d2=2.0, x0=X0, W=W_HALF)
    perm = [2, 3, 0, 1]                            # x' = [vx, vy, px, py] = P x
    P = np.eye(4)[perm]
    vf = DeniedAreaProblem(A=P @ A_DI @ P.T, B=P @ B_DI, Ts=TS, Q=1, R=1, D_p=1, d1=4.0, d2=2.0, x0=P @ X0, W=W_HALF,
                           position=[2, 3])
    assert vf.position == (2, 3) and np.array_equal(vf.C, np.eye(4)[[2, 3]]) and vf.concentric
    np.testing.assert_allclose(vf.Ad, P @ base.Ad @ P.T, atol=1e-15)
    # the position projections of W^o / W^i are the same sets
    for h in (1, 2, 10):
        np.testing.assert_allclose(np.sort(vf.outer_vertices(h), axis=0), np.sort(base.outer_vertices(h), axis=0),
                                   atol=1e-12)
    seeds = trial_rngs(3, 2)
    for factory in (NominalController, RobustMPCController):
        for ss in seeds:
            r0 = simulate_trial(base, factory, BoxSampler(4), np.random.default_rng(ss))
            r1 = simulate_trial(vf, factory, BoxSampler(4, P), np.random.default_rng(ss))
            assert (r0.switch_step, r0.N, r0.success) == (r1.switch_step, r1.N, r1.success)
            np.testing.assert_allclose(r1.states, r0.states @ P.T, atol=1e-6)
            np.testing.assert_allclose(r1.perturbations, r0.perturbations @ P.T, atol=1e-15)
            assert r1.switch_distance == pytest.approx(r0.switch_distance, abs=1e-6)


# ============================================================================ (b) off-centre, discrete, position
def _interleaved_problem(**kw):
    """Double integrator with the state [px, vx, py, vy] (positions 0, 2), as a discrete model."""
    perm = [0, 2, 1, 3]
    P = np.eye(4)[perm]
    Ad, Bd = _zoh(A_DI, B_DI, TS)
    return DeniedAreaProblem(A=None, B=None, Ts=TS, Q=None, R=None, D_p=None, d1=None, d2=None, x0=P @ X0, W=W_HALF,
                             Ad=P @ Ad @ P.T, Bd=P @ Bd, Qd=TS * np.eye(4), Rd=TS * np.eye(2), position=[0, 2],
                             area=AREA, target=TARGET, **kw), P @ Ad @ P.T, P @ Bd


def test_off_centre_discrete_monte_carlo_rechecked_from_the_states():
    pr, Ad, Bd = _interleaved_problem()
    assert not pr.concentric and not pr.p4_structure and pr.position == (0, 2)
    pd = pr.to_dict()
    assert pd["position"] == [0, 2] and pd["area"]["center"] == AREA["center"] and pd["D_p"] is None
    res = run_monte_carlo(pr, RobustMPCController, BoxSampler(4), 3, seed=11)
    assert len(res.records) == 3
    for rec in res.records:
        X, U, Wk = rec.states, rec.controls, rec.perturbations
        assert not rec.error
        np.testing.assert_allclose(X[1:], X[:-1] @ Ad.T + U @ Bd.T + Wk, atol=1e-12)
        assert np.all(np.abs(Wk) <= W_HALF + 1e-7)
        ys, yN = X[rec.switch_step][[0, 2]], X[-1][[0, 2]]
        assert _level(ys, AREA) >= AREA["radius"] ** 2           # switched outside the (off-centre) area
        assert _level(yN, TARGET) <= TARGET["radius"] ** 2       # ended inside the (off-centre) target
        assert rec.switched_outside and rec.target_reached and rec.success
        assert rec.switch_distance == pytest.approx(np.sqrt(_level(ys, AREA)) - AREA["radius"], abs=1e-12)
        assert rec.terminal_norm == pytest.approx(np.sqrt(_level(yN, TARGET)), abs=1e-12)


def test_off_centre_nominal_plan_against_a_direct_transcription():
    """(EP5) as the general QC2QP (path qc2qp) = the best of many IPOPT solves of the plan's own transcription."""
    import casadi as ca
    pr, Ad, Bd = _interleaved_problem()
    Ns = 19
    plan = pr.nominal_plan(Ns)
    assert plan.path in ("qc2qp", "fallback") and plan.p4.verification is not None
    S1, c1, r1 = np.array(AREA["shape"]), np.array(AREA["center"]), AREA["radius"]
    S2, c2, r2 = np.array(TARGET["shape"]), np.array(TARGET["center"]), TARGET["radius"]
    n, m, N = 4, 2, Ns + pr.inner_steps
    U = ca.SX.sym("u", m, N)
    x = ca.DM(pr.x0)
    J = 0
    xs = [x]
    for k in range(N):
        J += 0.5 * TS * ca.sumsqr(U[:, k]) + (0.5 * TS * ca.sumsqr(x) if k < Ns else 0)
        x = ca.mtimes(ca.DM(Ad), x) + ca.mtimes(ca.DM(Bd), U[:, k])
        xs.append(x)
    ys, yN = ca.vertcat(xs[Ns][0], xs[Ns][2]), ca.vertcat(xs[N][0], xs[N][2])
    g = ca.vertcat(ca.mtimes([(ys - c1).T, ca.DM(S1), ys - c1]) - r1 ** 2,
                   ca.mtimes([(yN - c2).T, ca.DM(S2), yN - c2]) - r2 ** 2)
    S = ca.nlpsol("ep5", "ipopt", {"x": ca.vec(U), "f": J, "g": g},
                  {"ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10}, "print_time": False})
    rng = np.random.default_rng(0)
    best = np.inf
    for _ in range(8):
        out = S(x0=rng.normal(0, 3, m * N), lbg=[0, -np.inf], ubg=[0, 0])
        if S.stats()["success"]:
            best = min(best, float(out["f"]))
    assert plan.value == pytest.approx(best, rel=1e-6)
    assert plan.value <= best + 1e-7
    xs_plan = plan.x
    assert np.sqrt(_level(xs_plan[Ns][[0, 2]], AREA)) == pytest.approx(r1, abs=1e-7)   # on the boundary
    assert _level(xs_plan[-1][[0, 2]], TARGET) <= r2 ** 2 * (1 + 1e-7)


# ============================================================================ (c) the exact 2-D oracle
def _brute_margin(V, rho, S, r, c1, n_angles=1440):
    """``max over boundary points s`` of ``max_c min_k (c + v_k - s) . nhat`` s.t. ``|c + v_k - c1| <= rho``."""
    import cvxpy as cp
    L = np.linalg.cholesky(S)
    LinvT = np.linalg.inv(L).T
    c = cp.Variable(2)
    t = cp.Variable()
    b_par = cp.Parameter()                       # s . nhat
    n_par = cp.Parameter(2)
    cons = [c @ n_par + v @ n_par - b_par >= t for v in V] + [cp.norm(c + v - c1) <= rho for v in V]
    prob = cp.Problem(cp.Maximize(t), cons)
    best = -np.inf
    for th in np.linspace(0, 2 * np.pi, n_angles, endpoint=False):
        s = c1 + r * LinvT @ np.array([np.cos(th), np.sin(th)])
        nv = S @ (s - c1)
        n_par.value = nv / np.linalg.norm(nv)
        b_par.value = float(s @ n_par.value)
        try:
            prob.solve(solver=cp.CLARABEL)
        except cp.SolverError:                   # pragma: no cover
            continue
        if prob.status == "optimal":
            best = max(best, float(t.value))
    return best


def test_oracle_on_an_off_centre_area_against_brute_force():
    pr, _, _ = _interleaved_problem()
    h = 10
    V = pr.outer_vertices(h)
    S, c1, r = np.array(AREA["shape"]), np.array(AREA["center"]), AREA["radius"]
    verdicts = set()
    for dist in (3.5, 4.2, 6.5):                 # |C x_j - c1|: the ball (5.44) from too tight to loose
        x = np.zeros(4)
        x[[0, 2]] = c1 + dist * np.array([0.8, 0.6])
        cert = problem_oracle(pr, h, x)
        brute = _brute_margin(V, dist, S, r, c1)
        assert cert.method == "exact-2d"
        assert cert.margin == pytest.approx(brute, abs=2e-3 * r)      # the grid's resolution
        if abs(brute) > 1e-2:
            assert cert.feasible == (brute >= 0)
        verdicts.add(cert.feasible)
        if cert.feasible:                        # the witness, in absolute positions, satisfies (5.41)-(5.44)
            rN = np.zeros(4)
            rN[[0, 2]] = cert.c
            res = pr.psss_residuals(h, x, rN, cert.r_s)
            assert min(res["sep"].min(), res["ball"].min()) >= -1e-9 and abs(res["sphere"][0]) <= 1e-9
            assert np.sqrt(_level(cert.r_s, AREA)) == pytest.approx(r, abs=1e-9)
    assert verdicts == {True, False}


# ============================================================================ (3) FastPMPCSolver falls back
def test_fast_pmpc_solves_other_layouts_like_pmpc_solver():
    """Issue 20: the interleaved, off-centre layout takes the fast path (a step after the first: the batch) and
    agrees with PMPCSolver; every PSSS vertex outside the off-centre area, every PSTS vertex inside the target."""
    pr, _, _ = _interleaved_problem()
    fast, ref = FastPMPCSolver(pr), PMPCSolver(pr)
    assert fast.supported
    fast.build_all()
    x1 = pr.x0 + np.array([0.05, -0.02, 0.03, 0.01])
    answered = 0
    for h in (pr.c, 12):
        if 1 + h > pr.Ns_max:
            continue
        a = fast.solve(h, x1, Ns=1 + h)
        b = ref.solve_multistart(h, x1, Ns=1 + h)
        assert a.feasible == b.feasible
        if b.feasible:
            answered += a.outcome == "fast"
            assert a.value == pytest.approx(b.value, rel=1e-6)
            psss = a.r_Ns[[0, 2]] + pr.outer_vertices(h)
            psts = a.r_N[[0, 2]] + pr.inner_vertices
            assert min(_level(y, AREA) for y in psss) >= AREA["radius"] ** 2 * (1 - 1e-9)
            assert max(_level(y, TARGET) for y in psts) <= TARGET["radius"] ** 2 * (1 + 1e-9)
    assert answered >= 1 and fast.n_fast >= 1


# ============================================================================ (d) bad input is one line
def _cfg(**over):
    cfg = {"problem": "denied_area", "dynamics": {"A": A_DI.tolist(), "B": B_DI.tolist(), "Ts": TS},
           "weights": {"Q": 1, "R": 1}, "areas": {"area": dict(AREA), "target": dict(TARGET)}, "x0": X0.tolist(),
           "perturbation": {"box": W_HALF}, "controller": {"type": "robust_mpc"}}
    cfg.update(copy.deepcopy(over))
    return cfg


@pytest.mark.parametrize("over, message", [
    ({"position": [0, 0]}, r"^position: index 0 appears more than once; each position coordinate is a different "
                           r"state$"),
    ({"position": [0, 4]}, r"^position: index 4 \(entry 1\) is out of range for n = 4 states \(indices 0\.\.3\)$"),
    ({"position": [0, 1, 2]}, r"^position: has 3 indices but areas\.area\.shape is 2x2; give one index per position "
                              r"coordinate \(or a 3x3 areas\.area\.shape\)$"),
    ({"position": [0, 1, 2], "areas": {"D_p": [[1, 0], [0, 1]], "d1": 4, "d2": 2}},
     r"^position: has 3 indices but areas\.D_p is 2x2; give one index per position coordinate"),
    ({"position": [0], "areas": {"D_p": 1, "d1": 4, "d2": 2}},
     r"^position: the denied area needs p = 2 or 3 position coordinates, got 1 indices$"),
    ({"areas": {"area": dict(AREA), "target": dict(TARGET, center=[4.5, 0.2])}},
     r"^areas\.target: must lie inside the area, but it reaches \|y - area\.center\|_S = 1\.\d+ area\.radius at y = "
     r"\[.*\] \([\d.]+ % of the area's radius beyond its boundary; containment margin -[\d.]+\)$"),
    ({"x0": [1.0, 0.0, 2.0, -5.0]}, r"^x0: must lie outside the denied area \(its position \[1, 0\] has "
                                    r"\|y - area\.center\|_S = [\d.]+ <= area\.radius = 4\)$"),
    ({"dynamics": {"A": [[0, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0]], "B": [[1, 0], [0, 1], [0, 0], [0, 0]],
                   "Ts": TS}},                   # velocity first, position not given
     r"^position: missing: the model \(n = 4 states\) is not in the kinematic form .* e\.g\. position: \[0, 1\]$"),
    ({"dynamics": {"Ad": (np.eye(4) + A_DI * 0.2).tolist(), "Bd": (B_DI * 0.1).tolist(), "Ts": TS}},
     r"^position: missing: the discrete model \(n = 4 states\) is not the zero-order hold of the kinematic form"),
    ({"position": [0, 0], "dynamics": {"Ad": (np.eye(4) + A_DI * 0.2).tolist(), "Bd": (B_DI * 0.1).tolist(),
                                       "Ts": TS}},                   # a discrete model: given indices checked too
     r"^position: index 0 appears more than once"),
    ({"position": [0], "dynamics": {"Ad": (np.eye(4) + A_DI * 0.2).tolist(), "Bd": (B_DI * 0.1).tolist(),
                                    "Ts": TS}},                      # and recorded for the sizes of the areas
     r"^position: has 1 index but areas\.area\.shape is 2x2"),
])
def test_bad_position_and_areas_are_one_line(over, message):
    with pytest.raises(ConfigError, match=message) as exc:
        build_denied_area(_cfg(**over))
    assert "\n" not in str(exc.value)


def test_yaml_position_and_ellipsoids_build_the_api_problem():
    perm = [0, 2, 1, 3]
    P = np.eye(4)[perm]
    Ad, Bd = _zoh(A_DI, B_DI, TS)
    cfg = _cfg(position=[0, 2], x0=(P @ X0).tolist(),
               dynamics={"Ad": (P @ Ad @ P.T).tolist(), "Bd": (P @ Bd).tolist(), "Ts": TS},
               weights={"Qd": TS, "Rd": TS})
    got, _ = build_denied_area(cfg)
    want, _, _ = _interleaved_problem()
    assert got.position == want.position == (0, 2) and got.area == want.area and got.target == want.target
    np.testing.assert_array_equal(got.C, want.C)
    assert got.to_dict() == want.to_dict()
    # the discrete ZOH of the kinematic form: position inferred (the thesis's layout)
    cfg2 = _cfg(dynamics={"Ad": Ad.tolist(), "Bd": Bd.tolist(), "Ts": TS}, weights={"Qd": TS, "Rd": TS})
    assert build_denied_area(cfg2)[0].position == (0, 1)


def test_off_centre_problem_pickles_for_worker_processes():
    """The problem goes to worker processes by pickle: the ellipsoids (immutable) survive the round trip."""
    import pickle
    pr, _, _ = _interleaved_problem()
    back = pickle.loads(pickle.dumps(pr))
    assert back.area == pr.area and back.target == pr.target and back.position == pr.position
    assert back.to_dict() == pr.to_dict()
    assert back.nominal_plan(19).value == pytest.approx(pr.nominal_plan(19).value, rel=1e-12)
