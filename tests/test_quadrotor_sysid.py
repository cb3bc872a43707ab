"""Chapter 6.4: horizontal model (6.29)-(6.41), identification, perturbation sets (6.33)-(6.37)."""
import numpy as np
import pytest
import scipy.linalg as sla

from twostage import ConfigError
from twostage.linear import discretize_zoh, is_reachable
from twostage.quadrotor import controllers as C
from twostage.quadrotor import flight as FL
from twostage.quadrotor import sysid as S
from twostage.sets import Polytope, propagated_inner_set

G = 9.81
NOISE = dict(process_noise=(1e-5, 1e-5, 5e-4, 5e-4), excitation=0.1)


@pytest.fixture(scope="module")
def planner():
    """Identification flight on the nonlinear Ar.Drone truth (60 s, noise) -> model and W."""
    return S.planner_model_from_truth(duration=60.0, seed=0)


def test_thesis_preset_and_structure_640():
    m = S.HorizontalModel.thesis()
    assert m.parameters == {"a_x": -0.35, "a_y": -0.34, "b_x": -4.87, "b_y": 5.01}
    assert m.delay_steps == 0 and S.HorizontalModel() == m        # the default preset
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -0.35, 0], [0, 0, 0, -0.34]])
    B = np.array([[0, 0], [0, 0], [-4.87, 0], [0, 5.01]])
    np.testing.assert_array_equal(m.A, A)
    np.testing.assert_array_equal(m.B, B)
    assert m.B[2, 0] < 0 < m.B[3, 1]                     # b_x < 0 (pitch), b_y > 0 (roll)
    assert is_reachable(m.A, m.B) and m.lti().p == 2
    Ad, Bd = m.discretize(0.02)
    E = sla.expm(np.block([[m.A, m.B], [np.zeros((2, 6))]]) * 0.02)
    np.testing.assert_allclose(Ad, E[:4, :4], atol=1e-15)
    np.testing.assert_allclose(Bd, E[:4, 4:], atol=1e-15)


@pytest.mark.parametrize("a", [-0.35, 0.2, 1e-9, 0.0])
def test_axis_discretization_is_exact_zoh(a):
    b, Ts = 5.0, 0.02
    alpha, beta, c1, c2 = S.axis_discretization(a, b, Ts)
    Ad, Bd = discretize_zoh(np.array([[0, 1], [0, a]]), np.array([[0], [b]]), Ts)
    np.testing.assert_allclose([[1, c1], [0, alpha]], Ad, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose([c2, beta], Bd[:, 0], rtol=1e-10)


def test_residuals_633_are_the_process_noise():
    m = S.HorizontalModel.thesis()
    d = S.synthetic_flight_data(m, 500, seed=3, process_noise=(0, 0, 0, 0))
    np.testing.assert_allclose(S.one_step_residuals(m, d), 0, atol=1e-14)
    d = S.synthetic_flight_data(m, 2000, seed=3, process_noise=(1e-4, 1e-4, 1e-3, 1e-3))
    w = S.one_step_residuals(m, d)
    np.testing.assert_allclose(w.std(axis=0), [1e-4, 1e-4, 1e-3, 1e-3], rtol=0.06)


@pytest.mark.parametrize("method, meas", [("one_step", 0.0), ("output_error", 3e-4)])
def test_identification_recovers_known_model_within_5_percent(method, meas):
    """Known model (6.42) + process noise (+ position noise for the output-error fit), closed loop."""
    m = S.HorizontalModel.thesis()
    d = S.synthetic_flight_data(m, 5000, seed=0, measurement_noise=meas, **NOISE)
    r = S.identify_horizontal_model(d, method)
    err = r.model.relative_errors(m)
    assert max(err.values()) < 0.05, err
    assert r.residuals.shape == (5000, 4)


def test_identification_finds_input_delay():
    m = S.HorizontalModel(-0.35, -0.34, -4.87, 5.01, delay_steps=3)
    d = S.synthetic_flight_data(m, 5000, seed=1, measurement_noise=3e-4, **NOISE)
    r = S.identify_horizontal_model(d, delay="auto")
    assert r.model.delay_steps == 3
    assert max(r.model.relative_errors(m).values()) < 0.05
    assert S.one_step_residuals(r.model, d).shape == (4997, 4)


def test_identification_on_nonlinear_truth(planner):
    """On data from the nonlinear Ar.Drone (onboard loop, noise), the fit is physical and predicts well."""
    m = planner.model
    assert m.b_x < 0 < m.b_y                                    # sign conventions (6.40)
    assert m.b_x == pytest.approx(-G, rel=0.1) and m.b_y == pytest.approx(G, rel=0.1)
    assert -0.5 < m.a_x < -0.1 and -0.5 < m.a_y < -0.1          # truth: rotor drag 0.35 1/s
    assert 3 <= m.delay_steps <= 6                              # attitude loop ~ 2 zeta / w_n = 0.09 s
    data = planner.data
    rms = planner.identification.residual_rms
    v_rms = np.sqrt(np.mean(data.states[:, 2:] ** 2, axis=0))
    assert np.all(rms[:2] < 1e-3)                               # position rows: < 1 mm per 20 ms step
    assert np.all(rms[2:] < 0.25 * v_rms)                       # velocity rows: noise-level
    # 0.5 s open-loop predictions (the inner stage of 6.4.7) from logged states
    Ad, Bd, d = planner.Ad, planner.Bd, m.delay_steps
    errs = []
    for k0 in range(20, data.states.shape[0] - 30, 25):
        s = data.states[k0].copy()
        for j in range(25):
            s = Ad @ s + Bd @ data.inputs[k0 + j - d]
        errs.append(np.max(np.abs(s[:2] - data.states[k0 + 25, :2])))
    assert max(errs) < 0.03 and np.mean(errs) < 0.01


def test_flight_data_from_log_shapes(planner):
    log = FL.simulate_flight(C.ardrone(), FL.hover_reference((0, 0, -1), 1.0), seed=0)
    d = S.flight_data_from_log(log, velocity="truth", position="truth", t_from=0.2)
    assert d.states.shape == (40, 4) and d.inputs.shape == (39, 2)
    np.testing.assert_array_equal(d.inputs, log.tilt_commands[10:49])
    with pytest.raises(ConfigError, match="velocity"):
        S.flight_data_from_log(log, velocity="observer")


def test_W_634_contains_every_residual_and_the_origin(planner):
    W = planner.W
    assert W.W.dim == 4 and W.origin_inside and W.W.contains_origin()
    scale = np.max(np.abs(W.residuals))
    assert np.all(W.W.contains(W.residuals, tol=1e-9 * scale))
    np.testing.assert_array_equal(W.residuals, planner.identification.residuals)
    box = S.perturbation_box(W.residuals)
    assert np.all(box.contains(W.W.vertices, tol=1e-12))


def test_W_origin_handling():
    rng = np.random.default_rng(0)
    R = rng.normal(size=(200, 4)) * 0.01 + 0.05                 # all residuals away from the origin
    inc = S.perturbation_set(R)                                  # default: convh{0, w_k}
    assert not inc.origin_inside and inc.W.contains_origin()
    assert np.all(inc.W.contains(R, tol=1e-12))
    ign = S.perturbation_set(R, origin="ignore")
    assert not ign.W.contains_origin()
    with pytest.raises(ConfigError, match="origin"):
        S.perturbation_set(R, origin="require")
    centred = S.perturbation_set(R - R.mean(axis=0), origin="require")
    assert centred.origin_inside


@pytest.fixture(scope="module")
def synthetic_W():
    m = S.HorizontalModel.thesis()
    d = S.synthetic_flight_data(m, 1500, seed=2, measurement_noise=3e-4, **NOISE)
    r = S.identify_horizontal_model(d)
    Ad, _ = r.model.discretize(0.02)
    return Ad, S.perturbation_set(r.residuals)


@pytest.mark.parametrize("H", [1, 3, 10, 25])
def test_approximation_635_contains_exact_projection(synthetic_W, H):
    Ad, W = synthetic_W
    P, V = S.approximate_position_set(Ad, W, H)
    approx = Polytope(P)
    exact = propagated_inner_set(Ad, W.W, H)                    # W^i of (5.15), H terms
    scale = np.max(np.abs(P))
    assert np.all(approx.contains(exact.polygon_vertices((0, 1)), tol=1e-9 * scale))
    # sampled points of W^i: sums of (A^D)^h w_h with w_h random convex combinations of W's vertices
    rng = np.random.default_rng(H)
    Vw = W.W.vertices
    maps = exact.maps
    pts = np.zeros((500, 4))
    for Mh in maps:
        lam = rng.dirichlet(np.full(len(Vw), 0.05), size=500)
        pts += (lam @ Vw) @ Mh.T
    assert np.all(approx.contains(pts[:, :2], tol=1e-9 * scale))
    Pv = Polytope(V)
    assert np.all(Pv.contains(pts[:, 2:], tol=1e-9 * np.max(np.abs(V))))
    if H == 1:                                                 # P_1 = pW, the projection of W
        assert approx.equals(W.W.project((0, 1)), tol=1e-12)


def test_fig_610_data(synthetic_W):
    Ad, W = synthetic_W
    res = S.propagated_position_sets(Ad, W, [1, 5, 10, 25])
    areas = [r["approximate_area"] for r in res]
    assert all(a < b for a, b in zip(areas, areas[1:]))
    for r in res:
        assert r["approximate_area"] >= r["exact_area"] * (1 - 1e-9)
        assert r["approximate_halfwidth"].shape == (2,)
    with pytest.raises(ConfigError, match="horizon"):
        S.approximate_position_set(Ad, W, 0)


def test_bad_inputs():
    with pytest.raises(ConfigError, match="b_x"):
        S.HorizontalModel(-0.3, -0.3, 0.0, 5.0)
    with pytest.raises(ConfigError, match="delay_steps"):
        S.HorizontalModel(-0.3, -0.3, -5.0, 5.0, delay_steps=-1)
    with pytest.raises(ConfigError, match="states"):
        S.FlightData(0.02, np.zeros((10, 4)), np.zeros((10, 2)))
    d = S.synthetic_flight_data(S.HorizontalModel.thesis(), 100)
    with pytest.raises(ConfigError, match="method"):
        S.identify_horizontal_model(d, "tfest")
    with pytest.raises(ConfigError, match="constant"):
        S.identify_horizontal_model(S.FlightData(0.02, d.states, np.zeros_like(d.inputs)))
