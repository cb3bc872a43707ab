"""Issue 17: the QC2QP verdict is the same in every frame and at every scale, and the verifier cannot be fooled.

The transformed instances are built *exactly*: the base data are rounded to multiples of 2^-8, the changes of
variable are signed permutations times powers of two, the translations integer vectors and the objective
scalings powers of two, and the transformed data are computed in rational arithmetic (``fractions``).  So every
transformed instance is the same problem as its base, not an approximation of it, and any difference in the
verdict or the answer is the solver's.  The base instances are those of ``test_qc2qp.py`` (checked there
against brute force; the 2-D ones are brute-forced here again).
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from test_qc2qp import GAP_INSTANCE, INSTANCES, brute_force_2d, random_instance
from twostage import ConfigError
from twostage.qc2qp import solve_qc2qp
from twostage.qc2qp.frame import normal_frame
from twostage.qc2qp.verify import psd_with_margin, verify_certificate


def dyadic(data, bits=8):
    r = lambda x: np.round(np.asarray(x, dtype=float) * 2 ** bits) / 2 ** bits  # noqa: E731
    Q0, b0, Q1, b1, c1, Q2, b2, c2 = data
    sym = lambda Q: r(0.5 * (Q + Q.T))  # noqa: E731
    return (sym(Q0), r(b0), sym(Q1), r(b1), float(r(c1)), sym(Q2), r(b2), float(r(c2)))


def transform(data, perm, signs, log2_scales, shift, log2_k):
    """The instance in z with w = A (z - t), A = diag(2^s) P diag(signs), the objective times 2^k (exact).

    Returns the data and the objective's constant k0 that (QP0) drops: k q0(w) = q0'(z) + k0."""
    n = len(perm)
    F = Fraction
    A = [[F(0)] * n for _ in range(n)]
    for i in range(n):
        A[i][int(perm[i])] = F(int(signs[i])) * F(2) ** int(log2_scales[i])
    t = [F(int(v)) for v in shift]
    k = F(2) ** int(log2_k)
    out, k0 = [], F(0)
    for idx, (Q, b, c) in enumerate([(data[0], data[1], 0.0), (data[2], data[3], data[4]),
                                     (data[5], data[6], data[7])]):
        Qf = [[F(float(Q[i][j])) for j in range(n)] for i in range(n)]
        bf = [F(float(v)) for v in b]
        QA = [[sum(Qf[i][m] * A[m][j] for m in range(n)) for j in range(n)] for i in range(n)]
        Qp = [[sum(A[m][i] * QA[m][j] for m in range(n)) for j in range(n)] for i in range(n)]
        Atb = [sum(A[m][i] * bf[m] for m in range(n)) for i in range(n)]
        Qt = [sum(Qp[i][j] * t[j] for j in range(n)) for i in range(n)]
        bp = [Atb[i] - Qt[i] for i in range(n)]
        cp = sum(t[i] * Qt[i] for i in range(n)) - 2 * sum(Atb[i] * t[i] for i in range(n)) + F(float(c))
        w = k if idx == 0 else F(1)
        if idx == 0:
            k0 = w * cp
        out.append((np.array([[float(w * v) for v in row] for row in Qp]), np.array([float(w * v) for v in bp]),
                    float(w * cp)))
    (Q0, b0, _), (Q1, b1, c1), (Q2, b2, c2) = out
    return (Q0, b0, Q1, b1, c1, Q2, b2, c2), A, t, k, k0


def back(z, A, t):
    """w = A (z - t) in rational arithmetic (z's float entries are exact rationals)."""
    n = len(t)
    d = [Fraction(float(z[j])) - t[j] for j in range(n)]
    return [sum(A[i][j] * d[j] for j in range(n)) for i in range(n)]


def exact_q(Q, b, c, w):
    n = len(w)
    return sum(Fraction(float(Q[i][j])) * w[i] * w[j] for i in range(n) for j in range(n)) + \
        2 * sum(Fraction(float(b[i])) * w[i] for i in range(n)) + Fraction(float(c))


BASES = [dyadic(random_instance(n, kind, seed)[0]) for n, kind, seed in INSTANCES] + [GAP_INSTANCE]


_BASE_CACHE: dict[int, object] = {}


def base_result(i):
    """The base instance's answer (solved once per test process)."""
    if i not in _BASE_CACHE:
        _BASE_CACHE[i] = solve_qc2qp(*BASES[i])
    return _BASE_CACHE[i]


def check_transformed(i, perm, signs, scales, shift, log2_k):
    data = BASES[i]
    base = base_result(i)
    tdata, A, t, k, k0 = transform(data, perm, signs, scales, shift, log2_k)
    res = solve_qc2qp(*tdata)
    assert res.strong_duality == base.strong_duality, (i, perm, signs, scales, shift, log2_k, res.message)
    w = back(res.x, A, t)
    # every returned point is feasible for the exact data (relative to the size of the constraint's terms)
    for Q, b, c in ((data[2], data[3], data[4]), (data[5], data[6], data[7])):
        size = float(np.abs(np.asarray(w, dtype=float)) @ np.abs(Q) @ np.abs(np.asarray(w, dtype=float))
                     + 2 * np.abs(b) @ np.abs(np.asarray(w, dtype=float)) + abs(c))
        assert float(exact_q(Q, b, c, w)) <= 1e-8 * size + 1e-15 * (np.linalg.norm(Q) + np.linalg.norm(b) + abs(c))
    value = float(exact_q(data[0], data[1], 0.0, w))  # the base problem's value of the returned point
    # the reported value is the same up to the rounding of a float of its own size (offsets of ~1e12 at 1e6)
    reported = float((Fraction(res.value) + k0) / k)
    assert reported == pytest.approx(value, rel=1e-6, abs=1e-6 + 1e-15 * abs(res.value) / float(k))
    if base.strong_duality:
        assert value == pytest.approx(base.value, rel=1e-6, abs=1e-7)
        wn = np.asarray(w, dtype=float)
        assert np.linalg.norm(wn - base.x) <= 1e-6 * (1 + np.linalg.norm(base.x))
        assert 0.0 <= res.gap <= 1e-6 * float(k) * (1.0 + abs(base.value))
    return res.strong_duality, base.strong_duality, value


@pytest.mark.parametrize("i", range(len(BASES)))
def test_transformed_instances(i):
    """Each base instance under five changes of frame: a translation by 300, a translation by 10^6 with a
    signed permutation, variable scalings 1/8..8, objective x 2^-33 (~1e-10) and x 2^33 (~1e10)."""
    n = BASES[i][1].size
    rng = np.random.default_rng(i)
    ident = list(range(n))
    for perm, signs, scales, shift, log2_k in [
        (ident, [1] * n, [0] * n, [300] * n, 0),
        (list(rng.permutation(n)), list(rng.choice([-1, 1], n)), [0] * n, list(rng.integers(-10 ** 6, 10 ** 6, n)), 0),
        (list(rng.permutation(n)), list(rng.choice([-1, 1], n)), list(rng.integers(-3, 4, n)), [0] * n, 0),
        (ident, [1] * n, [0] * n, [0] * n, -33),
        (ident, [1] * n, [0] * n, [0] * n, 33),
    ]:
        got, want, value = check_transformed(i, perm, signs, scales, shift, log2_k)
        assert got == want and math.isfinite(value)


@pytest.mark.parametrize("i", [k for k, b in enumerate(BASES) if b[1].size == 2])
def test_base_certificates_are_true(i):
    """No false certificate and no certified value off the optimum: the 2-D bases against brute force."""
    data = BASES[i]
    res = base_result(i)
    ybound = random_instance(*INSTANCES[i])[2] if i < len(INSTANCES) else (1.0, 1.0)
    best, _ = brute_force_2d(data, ybound)
    scale = max(1.0, abs(best))
    assert res.value >= best - 1e-7 * scale  # the point is feasible: never below the optimum
    if res.strong_duality:
        assert res.value <= best + 1e-6 * scale
        assert 0.0 <= res.gap <= 1e-6 * scale


@settings(max_examples=25, deadline=None, derandomize=True, database=None)
@given(i=st.integers(0, len(BASES) - 1), shift_exp=st.integers(0, 6), log2_k=st.integers(-33, 33),
       scale_seed=st.integers(0, 10 ** 6))
def test_property_same_verdict_in_any_frame(i, shift_exp, log2_k, scale_seed):
    """Hypothesis: random translations (to 1e6), signed permutations, variable scalings and objective
    scalings (1e-10 .. 1e10) give the base verdict and, when certified, the base point and value."""
    n = BASES[i][1].size
    rng = np.random.default_rng(scale_seed)
    got, want, value = check_transformed(i, list(rng.permutation(n)), list(rng.choice([-1, 1], n)),
                                         list(rng.integers(-3, 4, n)),
                                         list(rng.integers(-10 ** shift_exp, 10 ** shift_exp + 1, n)), log2_k)
    assert got == want and value >= base_result(i).value - 1e-6 * (1 + abs(base_result(i).value))


def lens(c):
    """{|z - c| <= 1} and {|z - c - (0.5, 0)| <= 1}, objective w1^2 - w2^2 + 0.6 (w1 - w2) in w = z - c (the issue's
    instance; exact in floating point for the integer centres used)."""
    c = np.asarray(c, dtype=float)
    Q0 = np.diag([1.0, -1.0])
    g = np.array([0.3, -0.3])
    e = np.array([0.5, 0.0])
    data = (Q0, g - Q0 @ c, np.eye(2), -c, float(c @ c) - 1.0, np.eye(2), -(c + e), float((c + e) @ (c + e)) - 1.0)
    return data, float(c @ Q0 @ c - 2 * g @ c)


@pytest.mark.parametrize("c", [0.0, 300.0, 1e4, 1e6])
def test_lens_certified_in_every_frame(c):
    data, k0 = lens((c, c))
    best, zbest = brute_force_2d(lens((0.0, 0.0))[0], (1.0, 0.0))
    assert best == pytest.approx(-1.327112, abs=1e-6)
    res = solve_qc2qp(*data)
    assert res.strong_duality and res.value + k0 == pytest.approx(best, abs=1e-7)
    assert np.allclose(res.x - c, zbest, atol=1e-6)
    assert 0.0 <= res.gap <= 1e-7 * (1 + abs(best))


TINY = (np.array([[-0.46316986495236695, 0.5798640258083654], [0.5798640258083654, 0.6894039005707556]]),
        np.array([-0.32721342022219785, -0.3685758940999591]),
        np.array([[0.43771356487092955, -0.0571206498048803], [-0.0571206498048803, 0.3694522753877369]]),
        np.zeros(2), -1.0, np.eye(2))
TINY_C = np.array([-0.21229783719349074, 1.292757564479551])


@pytest.mark.parametrize("k", [1.0, 1e-12, 1e12])
def test_gap_instance_stays_uncertified_at_any_objective_scale(k):
    Q0, b0, Q1, b1, c1, Q2 = TINY
    res = solve_qc2qp(k * Q0, k * b0, Q1, b1, c1, Q2, -TINY_C, float(TINY_C @ TINY_C) - 1.0)
    assert not res.strong_duality and res.gap / k > 1e-3  # a real gap (0.006 at scale 1), never negative


def test_no_minimiser_is_never_certified():
    """min z1^2 s.t. z1 z2 >= 1: the infimum 0 is not attained; a far point must not be certified."""
    res = solve_qc2qp(np.diag([1.0, 0.0]), np.zeros(2), np.array([[0.0, -0.5], [-0.5, 0.0]]), np.zeros(2), 1.0,
                      np.zeros((2, 2)), np.zeros(2), -1.0)
    assert not res.strong_duality and "not be attained" in res.message


@pytest.mark.parametrize("bad, key", [
    (dict(Q0=np.eye(2) * (1 + 1j)), "Q0: must be real"),
    (dict(b1=[0.0, 1j]), "b1: must be real"),
    (dict(Q0=np.zeros((0, 0)), b0=np.zeros(0)), "Q0: must be at least 1x1"),
])
def test_bad_data_is_refused(bad, key):
    args = dict(Q0=np.eye(2), b0=np.zeros(2), Q1=np.eye(2), b1=np.zeros(2), c1=-1.0, Q2=np.eye(2), b2=np.zeros(2),
                c2=-1.0)
    args.update(bad)
    with pytest.raises(ConfigError, match=key):
        solve_qc2qp(**args)


def test_verifier_rejects_what_it_cannot_prove():
    """The verifier alone: the true optimum with its multipliers passes; a feasible non-optimal point, a slightly
    infeasible point, negative multipliers and a lower bound above the optimum do not."""
    data, _ = lens((0.0, 0.0))
    good = solve_qc2qp(*data)
    f = normal_frame([data[0], data[2], data[5]], [data[1], data[3], data[6]], [0.0, data[4], data[7]])
    y = [(good.multipliers[0] * f.con_scales[0] / f.scale, good.multipliers[1] * f.con_scales[1] / f.scale)]
    w = f.to_normal(good.x)
    assert verify_certificate(f.Q, f.b, f.c, w, y).certified
    assert not verify_certificate(f.Q, f.b, f.c, 0.5 * w, y).certified  # interior, worse value
    assert not verify_certificate(f.Q, f.b, f.c, w * (1 + 1e-6), y).certified  # outside the unit ball by 1e-6
    assert not verify_certificate(f.Q, f.b, f.c, w, [(-y[0][0], y[0][1])]).certified
    assert not verify_certificate(f.Q, f.b, f.c, w, [(0.0, 0.0)]).certified


def test_psd_margin_is_rigorous_at_rounding_level():
    """Rump's test: a PSD matrix with a zero eigenvalue fails (no margin); a margin above the rounding bound passes;
    an indefinite matrix whose smallest eigenvalue is -1e-12 relative fails."""
    rng = np.random.default_rng(3)
    U, _ = np.linalg.qr(rng.standard_normal((30, 30)))
    w = np.linspace(0, 1, 30)
    assert not psd_with_margin([(1.0, (U * w) @ U.T)])
    assert psd_with_margin([(1.0, (U * (w + 1e-9)) @ U.T)])
    w[0] = -1e-12
    assert not psd_with_margin([(1.0, (U * w) @ U.T)])


def test_large_n_against_clarabel():
    """n = 30 (the dual-Newton path, n > 12) against (SD) solved by Clarabel through cvxpy: the same bound."""
    import cvxpy as cp

    from twostage.qc2qp import homogenize

    n = 30
    rng = np.random.default_rng(0)
    A = rng.normal(size=(n, n))
    Q0, b0, I = (A + A.T) / 2, rng.normal(size=n), np.eye(n)
    b2 = -0.3 * np.ones(n) / math.sqrt(n)
    res = solve_qc2qp(Q0, b0, I, np.zeros(n), -1.0, I, b2, -0.5)
    assert res.strong_duality and res.property_details["sdp_solver"] == "dual_newton"
    M = [homogenize(Q0, b0, 0.0), homogenize(I, np.zeros(n), -1.0), homogenize(I, b2, -0.5)]
    E = np.zeros((n + 1, n + 1))
    E[0, 0] = 1.0
    y = cp.Variable(3)
    Z = M[0] - y[0] * E + y[1] * M[1] + y[2] * M[2]
    cp.Problem(cp.Maximize(y[0]), [0.5 * (Z + Z.T) >> 0, y[1:] >= 0]).solve(solver="CLARABEL")
    assert res.value == pytest.approx(float(y.value[0]), rel=1e-6)
    assert abs(res.x @ res.x - 1.0) <= 1e-9 or res.x @ res.x < 1.0


def test_barrier_path_against_clarabel():
    """The barrier method of (SD) alone (the large-n fallback for the hard case) on an n = 8 instance."""
    from twostage.qc2qp.problem import QC2QPData
    from twostage.qc2qp.relaxation import _solve_sp
    from twostage.qc2qp.sd_barrier import solve_sd_barrier

    data = dyadic(random_instance(3, "both", 1)[0])
    f = normal_frame([data[0], data[2], data[5]], [data[1], data[3], data[6]], [0.0, data[4], data[7]])
    d = QC2QPData(f.Q[0], f.b[0], f.Q[1], f.b[1], f.c[1], f.Q[2], f.b[2], f.c[2])
    X, y, _, val, _ = solve_sd_barrier(*d.Mn)
    Xc, yc, _, valc, _ = _solve_sp(*d.Mn, "CLARABEL")
    assert y[0] == pytest.approx(yc[0], abs=1e-7)
    assert X[0, 0] == pytest.approx(1.0, abs=1e-6) and val == pytest.approx(valc, abs=1e-6)
