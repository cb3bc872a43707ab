"""twostage.sets.Ellipsoid: membership, boundary points, shadows and the exact containment test.

References: the S-lemma as a semidefinite program solved by cvxpy (``E_in inside E_out`` iff
``M_out(s) <= tau M_in`` for some ``tau >= 0``, the least ``s`` being the largest outer value over
``E_in``), dense sampling of the inner boundary, and closed forms for concentric balls.
"""
from __future__ import annotations

import numpy as np
import pytest

from twostage.errors import ConfigError
from twostage.sets import Ellipsoid


def _random_spd(rng, p, floor=0.3):
    X = rng.standard_normal((p, p))
    return X @ X.T + floor * np.eye(p)


def _s_lemma_reach(inner: Ellipsoid, outer: Ellipsoid) -> float:
    """max over inner of outer.level, by the S-lemma SDP."""
    import cvxpy as cp

    def hom(e: Ellipsoid, const):
        S, c = e.shape, e.center
        return np.block([[S, -(S @ c)[:, None]], [-(S @ c)[None, :], np.array([[c @ S @ c + const]])]])

    p = inner.dim
    tau, s = cp.Variable(nonneg=True), cp.Variable()
    E = np.zeros((p + 1, p + 1))
    E[-1, -1] = 1.0
    prob = cp.Problem(cp.Minimize(s), [tau * hom(inner, -inner.radius ** 2) - hom(outer, 0.0) + s * E >> 0])
    prob.solve(solver="CLARABEL")
    return float(np.sqrt(s.value)) / outer.radius


def _sampled_reach(inner: Ellipsoid, outer: Ellipsoid, rng, k=200000) -> float:
    u = rng.standard_normal((k, inner.dim))
    u /= np.linalg.norm(u, axis=1)[:, None]
    L = np.linalg.cholesky(inner.shape)
    y = inner.center + inner.radius * np.linalg.solve(L.T, u.T).T
    return float(np.max(outer.level(y)))


@pytest.mark.parametrize("seed", range(8))
def test_containment_matches_the_s_lemma_sdp_and_sampling(seed):
    rng = np.random.default_rng(seed)
    p = [1, 2, 3][seed % 3]
    outer = Ellipsoid(_random_spd(rng, p), 3.0, rng.standard_normal(p))
    inner = Ellipsoid(_random_spd(rng, p), float(rng.uniform(0.3, 1.5)), rng.standard_normal(p))
    reach, point = inner.containment(outer)
    assert reach == pytest.approx(_s_lemma_reach(inner, outer), rel=1e-6)
    sampled = _sampled_reach(inner, outer, rng)
    assert sampled <= reach * (1 + 1e-12) and sampled == pytest.approx(reach, rel=1e-3)
    # the witness lies on the inner boundary and attains the reach
    assert inner.level(point) == pytest.approx(1.0, rel=1e-12)
    assert outer.level(point) == pytest.approx(reach, rel=1e-12)
    assert inner.containment_margin(outer) == pytest.approx(1 - reach, abs=1e-15)
    assert inner.inside(outer) == (reach <= 1)


def test_concentric_balls_and_the_hard_case():
    """Concentric: g = 0, the hard case of the trust-region subproblem (lambda = lambda_max)."""
    outer, inner = Ellipsoid(np.eye(2), 4.0), Ellipsoid(np.eye(2), 1.0)
    assert inner.containment(outer)[0] == pytest.approx(0.25, rel=1e-15)
    assert inner.containment_margin(outer) == pytest.approx(0.75)
    assert inner.inside(outer) and not outer.inside(inner)
    # same shape, same size: touching everywhere; the same ellipsoid is inside itself
    e = Ellipsoid([[2, 0.3], [0.3, 1]], 1.0, [0.9, -0.4])
    assert e.containment_margin(e) == pytest.approx(0.0, abs=1e-12) and e.inside(e)
    # concentric, different shapes: reach = r_in / r_out * sqrt(lambda_max(S_in^-1/2 S_out S_in^-1/2))
    Si, So = np.diag([1.0, 4.0]), np.diag([2.0, 1.0])
    inner, outer = Ellipsoid(Si, 1.0), Ellipsoid(So, 2.0)
    expected = 0.5 * np.sqrt(np.max(np.linalg.eigvalsh(np.diag(1 / np.sqrt(np.diag(Si))) @ So
                                                       @ np.diag(1 / np.sqrt(np.diag(Si))))))
    assert inner.containment(outer)[0] == pytest.approx(expected, rel=1e-14)


def test_hard_case_with_an_offset_along_the_short_axis():
    """g != 0 but orthogonal to the top eigenvector of A^T A, |u_rest| < 1: lambda = lambda_max."""
    outer, inner = Ellipsoid(1.0, 4.0, [0.0, 0.0]), Ellipsoid([1.0, 4.0], 1.0, [0.0, 0.1])
    reach, point = inner.containment(outer)
    u2 = 0.05 / 0.75
    expected = np.sqrt(1 - u2 ** 2 + (0.5 * u2 + 0.1) ** 2) / 4.0
    assert reach == pytest.approx(expected, rel=1e-14)
    assert reach == pytest.approx(_sampled_reach(inner, outer, np.random.default_rng(0)), rel=1e-6)
    assert reach == pytest.approx(_s_lemma_reach(inner, outer), rel=1e-6)


def test_a_shifted_ball_reaches_by_its_offset():
    outer, inner = Ellipsoid(1.0, 4.0, [0.0, 0.0]), Ellipsoid(1.0, 1.0, [3.5, 0.0])
    reach, point = inner.containment(outer)
    assert reach == pytest.approx(4.5 / 4.0, rel=1e-14)
    assert np.allclose(point, [4.5, 0.0], atol=1e-12)
    assert inner.containment_margin(outer) == pytest.approx(-0.125) and not inner.inside(outer)


def test_membership_value_and_boundary_points():
    e = Ellipsoid([[1, 0.2], [0.2, 0.8]], 4.0, [0.5, 0.2])
    assert e.contains([0.5, 0.2]) and not e.contains([10.0, 0.0])
    ys = np.array([[0.5, 0.2], [10.0, 0.0]])
    assert e.contains(ys).tolist() == [True, False]
    assert e.value([0.5, 0.2]) == 0.0 and e.value(ys).shape == (2,)
    b = e.boundary_points(100)
    assert b.shape == (100, 2) and np.allclose(e.level(b), 1.0, atol=1e-14) and np.allclose(b[0], b[-1])
    d = b - e.center
    assert np.sum(d[:-1, 0] * d[1:, 1] - d[1:, 0] * d[:-1, 1]) > 0  # counter-clockwise
    e3 = Ellipsoid(np.diag([1.0, 2.0, 3.0]), 2.0, [1, 2, 3])
    s = e3.boundary_points(12)
    assert s.shape == (12, 7, 3) and np.allclose(e3.level(s.reshape(-1, 3)), 1.0, atol=1e-14)
    e1 = Ellipsoid(4.0, 1.0, [2.0])
    assert np.allclose(e1.boundary_points().ravel(), [1.5, 2.5])


def test_projection_is_the_shadow():
    rng = np.random.default_rng(3)
    e = Ellipsoid(_random_spd(rng, 3), 2.0, [1.0, -1.0, 0.5])
    sh = e.projection([0, 1])
    u = rng.standard_normal((100000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    y = e.center + e.radius * np.linalg.solve(np.linalg.cholesky(e.shape).T, u.T).T
    lv = sh.level(y[:, :2])
    assert lv.max() <= 1 + 1e-12 and lv.max() > 1 - 1e-3  # the shadow's boundary is reached, never passed


def test_values_are_parsed_like_the_yaml_keys():
    assert np.array_equal(Ellipsoid(2, 1.0, dim=3).shape, 2 * np.eye(3))
    assert np.array_equal(Ellipsoid([1, 4], 1.0).shape, np.diag([1.0, 4.0]))
    assert np.array_equal(Ellipsoid(1, 1.0, [1, 2]).center, [1.0, 2.0])
    e = Ellipsoid.from_value({"shape": [[2, 0.3], [0.3, 1]], "radius": 1, "center": [0.9, -0.4]}, "target", 2)
    assert e.to_dict() == {"shape": [[2.0, 0.3], [0.3, 1.0]], "radius": 1.0, "center": [0.9, -0.4]}
    assert Ellipsoid.from_value(e.to_dict(), "target") == e
    assert Ellipsoid.from_value(e, "target") is e
    assert repr(e) == "Ellipsoid(p=2, radius=1, center=[0.9, -0.4])"
    with pytest.raises(AttributeError):
        e.radius = 2.0
    with pytest.raises(ValueError):
        e.shape[0, 0] = 5.0


@pytest.mark.parametrize("make, message", [
    (lambda: Ellipsoid(1, 1.0), r"^ellipsoid.shape: a single number needs a known size"),
    (lambda: Ellipsoid([[1, 2], [2, 1]], 1.0, name="area"), r"^area.shape: must be positive definite"),
    (lambda: Ellipsoid([[1, 0], [1, 1]], 1.0, name="area"), r"^area.shape: must be symmetric"),
    (lambda: Ellipsoid(1, 0.0, dim=2, name="area"), r"^area.radius: must be positive, got 0$"),
    (lambda: Ellipsoid(1, "a", dim=2, name="area"), r"^area.radius: must be a number"),
    (lambda: Ellipsoid(1, 1e200, dim=2, name="area"), r"^area.radius: too large"),
    (lambda: Ellipsoid([1, 1], 1.0, [0, 0, 0], name="area"), r"^area.shape: diagonal has 2 entries, expected 3"),
    (lambda: Ellipsoid(1, 1.0, [0, "x"], name="area"), r"^area.center\[1\]: must be a number"),
    (lambda: Ellipsoid.from_value({"shape": 1}, "area", 2), r"^area.radius: missing required key$"),
    (lambda: Ellipsoid.from_value({"shape": 1, "radius": 1, "centre": [0, 0]}, "area", 2),
     r"^area.centre: unknown key .* did you mean 'center'\?$"),
    (lambda: Ellipsoid.from_value([1, 2], "area", 2), r"^area: must be a mapping \{shape, radius, center\}"),
    (lambda: Ellipsoid.from_value(Ellipsoid(1, 1, dim=3), "area", 2), r"^area: expected an ellipsoid of "
                                                                        r"dimension 2, got 3$"),
])
def test_bad_values_are_one_line_errors(make, message):
    with pytest.raises(ConfigError, match=message) as err:
        make()
    assert "\n" not in str(err.value)
