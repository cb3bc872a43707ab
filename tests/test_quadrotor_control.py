"""Chapter 6 controllers and estimation: (6.11)-(6.15), observer (6.21)-(6.26), packet loss, Ar.Drone (6.27)-(6.28)."""
import time

import numpy as np
import pytest
import scipy.linalg as sla

from twostage import ConfigError
from twostage.quadrotor import controllers as C
from twostage.quadrotor import flight as FL
from twostage.quadrotor import models as M
from twostage.quadrotor import observer as O

LOSS = O.PacketLoss(probability=0.1, mean_burst=2.0)


@pytest.fixture(scope="module")
def bird():
    return C.hummingbird()


@pytest.fixture(scope="module")
def drone():
    return C.ardrone()


@pytest.fixture(scope="module")
def hover_log(bird):
    """Fig. 6.5 / 6.6 scenario: take-off from the origin to hover at (0.1, 0, -0.3) m, noise and loss."""
    ref = FL.hover_reference((0.1, 0.0, -0.3), 10.0)
    return FL.simulate_flight(bird, ref, M.hover_state((0, 0, 0)), packet_loss=LOSS, seed=0)


def _circle(duration=12.0):
    om = 2 * np.pi / 4
    return FL.trajectory_reference(
        lambda t: np.c_[0.3 * np.cos(om * t), 0.3 * np.sin(om * t), -0.3 + 0.1 * np.sin(om * t)], duration,
        velocity=lambda t: np.c_[-0.3 * om * np.sin(om * t), 0.3 * om * np.cos(om * t), 0.1 * om * np.cos(om * t)],
        acceleration=lambda t: -om ** 2 * np.c_[0.3 * np.cos(om * t), 0.3 * np.sin(om * t), 0.1 * np.sin(om * t)])


# ---------------------------------------------------------------- mixer and gains
@pytest.mark.parametrize("params", [M.hummingbird_params(), M.ardrone_params()], ids=["plus", "x"])
def test_mixer_decouples_thrust_and_torques(params):
    """d(Gamma w^2)/dw * mixer is diagonal: each deviation of (6.11) acts on one axis only (with the
    roll/pitch columns of (6.11) exchanged, see controllers docstring)."""
    wh = M.hover_rotor_speed(params)
    E = 2 * wh * M.allocation_matrix(params) @ C.mixer_matrix(params.configuration)
    np.testing.assert_allclose(E - np.diag(np.diag(E)), 0, atol=1e-12 * np.abs(E).max())
    b = C.control_effectiveness(params)
    assert b[0] < 0 and np.all(b[1:] > 0)      # more thrust -> z'' < 0 (up); torques stabilisable by PD
    assert b[0] == pytest.approx(-8 * params.k_F * wh / params.mass)           # (6.13c)


def test_mixer_plus_is_611_with_roll_pitch_columns_exchanged():
    printed = np.array([[1, 1, 0, -1], [1, -1, 0, -1], [1, 0, 1, 1], [1, 0, -1, 1]], dtype=float)
    np.testing.assert_array_equal(C.mixer_matrix("+"), printed[:, [0, 2, 1, 3]])


def test_attitude_gains_from_bandwidth():
    p = M.hummingbird_params()
    g = C.AttitudeGains.from_bandwidth(p)
    np.testing.assert_allclose(g.kp, [11006.1, 11006.1, 5046.9], rtol=1e-4)
    np.testing.assert_allclose(g.kd, [792.44, 792.44, 1135.55], rtol=1e-4)
    b = C.control_effectiveness(p)[1:]
    # closed loop eta'' + b kd eta' + b kp eta = 0 has the requested poles
    np.testing.assert_allclose(b * g.kp, [625, 625, 64], rtol=1e-12)
    np.testing.assert_allclose(b * g.kd, [45, 45, 14.4], rtol=1e-12)


def test_attitude_step_roll_only_moves_roll(bird):
    """1 kHz attitude PD: a 0.1 rad roll command is reached (2 %) within 0.3 s; pitch and yaw stay put."""
    K = 30
    ref = FL.Reference(0.02, np.tile([0, 0, -1.0], (K, 1)), attitude=np.tile([0.0, 0.1], (K, 1)))
    log = FL.simulate_flight(bird, ref, M.hover_state((0, 0, -1)), noise=FL.SensorNoise.none())
    roll, pitch = log.x_inner[:, 6], log.x_inner[:, 7]
    assert np.all(np.abs(roll[300:] - 0.1) < 0.002)
    assert np.max(np.abs(pitch)) < 1e-4 and np.max(np.abs(log.x_inner[:, 8])) < 1e-3
    assert log.x[-1, 4] > 0                    # positive roll accelerates towards +y


def test_attitude_controller_is_saturated():
    p = M.hummingbird_params()
    law = C.attitude_controller(p, C.AttitudeGains.from_bandwidth(p))
    w = np.array(law(M.hover_state(), [1.0, 0.0, 0.0, 5000.0])).ravel()
    assert np.all(w <= p.rotor_max) and np.all(w >= p.rotor_min)


def test_position_controller_inverts_613():
    """(6.14) inverts (6.13): the commanded tilts reproduce the desired acceleration of (6.15)."""
    p = M.hummingbird_params()
    gains = C.PositionGains(kp=(4, 4, 9), kd=(3.6, 3.6, 5.4))
    law = C.position_controller(p, gains)
    r, vel = np.array([0.05, -0.02, -0.25]), np.array([0.01, 0.03, -0.02])
    rT, vT, aT, psiT = np.array([0.1, 0.0, -0.3]), np.zeros(3), np.array([0.1, -0.05, 0.0]), 0.6
    th, ph, psi_des, dwF = np.array(law(r, vel, 0.0, 0.0, rT, vT, aT, psiT, 0.0)).ravel()
    a_des = aT + gains.kd * (vT - vel) + gains.kp * (rT - r)
    g = M.GRAVITY
    np.testing.assert_allclose([-g * (np.cos(psiT) * ph + np.sin(psiT) * th),        # (6.13a)
                                -g * (np.sin(psiT) * ph - np.cos(psiT) * th)],       # (6.13b)
                               a_des[:2], rtol=1e-12)
    wh = M.hover_rotor_speed(p)
    assert -8 * p.k_F * wh / p.mass * dwF == pytest.approx(a_des[2])                # (6.13c)
    assert psi_des == psiT


def test_ardrone_vertical_sign_is_fixed():
    """Below the target (z > z_T, z down) the ascent-rate command -z'_des must be positive."""
    p = M.ardrone_params()
    law = C.ardrone_position_controller(p, C.PositionGains(kp=(4, 4, 2), kd=(3.2, 3.2, 0.2)))
    c = np.array(law([0, 0, -0.8], np.zeros(3), 0.0, 0.0, [0, 0, -1.0], np.zeros(3), np.zeros(3), 0.3, 0.0)).ravel()
    assert c[2] == pytest.approx(2 * 0.2)            # ascent 0.4 m/s
    assert c[3] == pytest.approx(2 * 0.3)            # (6.28)


# ---------------------------------------------------------------- Hummingbird hover (Fig. 6.5)
def test_hover_error_within_5cm_with_noise_and_loss(hover_log):
    err = FL.tracking_errors(hover_log, t_from=3.0)
    assert np.all(err["max_abs"] < 0.05)             # the thesis's +-0.05 m
    assert np.all(err["max_abs"] < 0.01)             # and in fact ~1-3 mm here
    assert hover_log.lost["optitrack"].mean() == pytest.approx(0.1, abs=0.05)


def test_attitude_follows_commands_in_hover(hover_log):
    """Fig. 6.5 (B)(C): the measured roll and pitch follow the desired values closely."""
    n = 20
    th_des = np.repeat(hover_log.applied_commands[:, 0], n)
    ph_des = np.repeat(hover_log.applied_commands[:, 1], n)
    sel = hover_log.t_inner[1:] >= 1.0
    assert np.sqrt(np.mean((hover_log.x_inner[1:, 6] - th_des)[sel] ** 2)) < 5e-3
    assert np.sqrt(np.mean((hover_log.x_inner[1:, 7] - ph_des)[sel] ** 2)) < 5e-3


def test_figure_data_helpers(hover_log):
    att = FL.attitude_traces(hover_log)
    assert att["t"].shape == att["theta_des"].shape == (10000,)
    loss = FL.packet_loss_traces(hover_log)
    held = loss["lost_telemetry"].astype(bool)
    assert loss["received"].shape == (500,) and held.any()
    k = np.flatnonzero(held[1:])[0] + 1
    assert loss["received"][k] == loss["received"][k - 1]        # Fig. 6.4 (A): value held
    assert np.all(np.abs(loss["received"][~held] - loss["true"][~held]) < 60)   # 10 rpm noise
    vt = FL.velocity_estimate_traces(hover_log)
    assert set(vt) >= {"t", "true", "difference", "fir", "observer", "max_error_observer"}


def test_disturbance_force_gives_pd_offset(bird):
    """Constant force F: steady offset F / (m k_p) with exact velocity; the observer (no disturbance
    model) adds a velocity bias and a larger offset."""
    ref = FL.hover_reference((0.1, 0.0, -0.3), 8.0)
    x0 = M.hover_state((0.1, 0.0, -0.3))
    log = FL.simulate_flight(bird, ref, x0, noise=FL.SensorNoise.none(), disturbance=(0.05, 0, 0),
                            velocity_estimator="truth")
    assert -log.position_error[-1, 0] == pytest.approx(0.05 / (0.668 * 4.0), rel=1e-3)
    log_obs = FL.simulate_flight(bird, ref, x0, noise=FL.SensorNoise.none(), disturbance=(0.05, 0, 0))
    assert -log_obs.position_error[-1, 0] > 0.0187 * 1.1
    assert log_obs.velocity["observer"][-1, 0] < -1e-3


def test_five_second_flight_well_under_a_second(bird):
    ref = FL.hover_reference((0.1, 0.0, -0.3), 5.0)
    FL.simulate_flight(bird, ref, seed=1)                                     # warm (Functions built)
    t0 = time.perf_counter()
    log = FL.simulate_flight(bird, ref, M.hover_state((0, 0, 0)), packet_loss=LOSS, seed=2)
    elapsed = time.perf_counter() - t0
    assert log.x_inner.shape == (5001, 12) and log.x.shape == (251, 12)
    assert elapsed < 1.0, elapsed


# ---------------------------------------------------------------- observer (6.21)-(6.26)
def test_observer_discretization_623_and_poles_626():
    p = M.hummingbird_params()
    obs = O.LuenbergerObserver.design(p, 0.02)
    A, B, gbar = M.hover_linearization(p)
    E = sla.expm(np.block([[A, B], [np.zeros((4, 16))]]) * 0.02)
    np.testing.assert_allclose(obs.Ad, E[:12, :12], atol=1e-14)
    np.testing.assert_allclose(obs.Bd, E[:12, 12:], atol=1e-20, rtol=1e-12)
    Eg = sla.expm(np.block([[A, gbar[:, None]], [np.zeros((1, 13))]]) * 0.02)
    np.testing.assert_allclose(obs.gd, Eg[:12, 12], atol=1e-15)
    np.testing.assert_array_equal(obs.C, O.OUTPUT_MATRIX)
    assert O.OUTPUT_MATRIX[[0, 1, 2, 3, 4, 5], [0, 1, 2, 6, 7, 8]].tolist() == [1.0] * 6      # (6.22)
    eig = np.sort(np.linalg.eigvals(obs.error_matrix).real)
    np.testing.assert_allclose(eig, np.sort(O.THESIS_OBSERVER_POLES), atol=1e-9)
    assert np.max(np.abs(np.linalg.eigvals(obs.error_matrix).imag)) < 1e-9


def test_observer_converges_on_its_linear_model():
    p = M.hummingbird_params()
    obs = O.LuenbergerObserver.design(p)
    rng = np.random.default_rng(0)
    s = rng.normal(size=12) * 0.1
    uh = M.hover_rotor_speed(p) ** 2
    U = uh * (1 + 0.01 * rng.normal(size=(60, 4)))
    Q = np.empty((60, 6))
    S_true = [s]
    for k in range(60):
        Q[k] = obs.C @ s
        s = obs.Ad @ s + obs.Bd @ U[k] + obs.gd
        S_true.append(s)
    S_hat = obs.run(Q, U, s0=np.zeros(12))
    assert np.max(np.abs(S_hat[-1] - S_true[-1])) < 1e-6 * np.max(np.abs(S_true[0]))


def test_velocity_spikes_and_lag_fig_66(bird, hover_log):
    """Fig. 6.6: under packet loss the observer's velocity has far smaller spikes than differences.

    Hover flight (take-off transient included) and a moving flight (circle, 0.47 m/s); ratio
    max|v_fd - v| / max|v_obs - v| per axis, and cross-correlation lag of the observer <= 1 sample.
    """
    tr = FL.velocity_estimate_traces(hover_log)
    ratio_hover = tr["max_error_difference"] / tr["max_error_observer"]
    assert np.all(ratio_hover > 3.0), ratio_hover
    log = FL.simulate_flight(bird, _circle(), M.hover_state((0.3, 0, -0.3)), packet_loss=LOSS, seed=0)
    v, fd, ob = log.true_velocity, log.velocity["difference"], log.velocity["observer"]
    assert O.spike_ratio(v, fd, ob) > 10.0
    for i in range(3):
        assert abs(O.estimation_lag(v[100:, i], ob[100:, i])) <= 1
    # thesis-literal variant: held values fed to (6.25): still clearly better in x, y
    log_h = FL.simulate_flight(bird, _circle(), M.hover_state((0.3, 0, -0.3)), packet_loss=LOSS, seed=0,
                              observer_on_loss="hold")
    e_fd = np.max(np.abs(log_h.velocity["difference"] - log_h.true_velocity), axis=0)
    e_ob = np.max(np.abs(log_h.velocity["observer"] - log_h.true_velocity), axis=0)
    assert np.all((e_fd / e_ob)[:2] > 3.0)


def test_packet_loss_statistics_and_hold():
    rng = np.random.default_rng(0)
    f = O.PacketLoss(0.2, 3.0).flags(200_000, rng)
    assert f.mean() == pytest.approx(0.2, abs=0.01)
    starts = np.flatnonzero(np.diff(f.astype(int)) == 1)
    ends = np.flatnonzero(np.diff(f.astype(int)) == -1)
    n = min(len(starts), len(ends) - 1)
    lengths = ends[1:n + 1] - starts[:n] if ends[0] < starts[0] else ends[:n] - starts[:n]
    assert lengths.mean() == pytest.approx(3.0, rel=0.05)
    iid = O.PacketLoss(0.3).flags(100_000, rng)
    assert iid.mean() == pytest.approx(0.3, abs=0.01)
    vals = np.arange(6.0)
    np.testing.assert_array_equal(O.hold_last(vals, np.array([0, 1, 1, 0, 1, 0], bool)), [0, 0, 0, 3, 3, 5])
    with pytest.raises(ConfigError):
        O.PacketLoss(1.0)


def test_differences_and_fir_632():
    Ts = 0.02
    t = np.arange(200) * Ts
    P = np.c_[0.7 * t, t ** 2]
    fd = O.finite_difference_velocity(P, Ts)
    np.testing.assert_allclose(fd[1:, 0], 0.7, rtol=1e-12)
    fir = O.fir_velocity(P, Ts)
    assert O.THESIS_FIR_TAPS.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(fir[5:, 0], 0.7, rtol=1e-12)              # unit DC gain
    # group delay 1.25 samples on a ramp velocity
    np.testing.assert_allclose(fir[10:, 1], 2 * (t[10:] - 1.25 * Ts), rtol=1e-10)


def test_estimation_lag_sign():
    t = np.arange(500) * 0.02
    r = np.sin(2 * np.pi * t / 4)
    assert O.estimation_lag(r, np.sin(2 * np.pi * (t - 0.06) / 4)) == 3
    assert O.estimation_lag(r, np.sin(2 * np.pi * (t + 0.04) / 4)) == -2


# ---------------------------------------------------------------- Ar.Drone (6.27)-(6.28), Figs. 6.8-6.9
def test_ardrone_hover_fig_68(drone):
    ref = FL.hover_reference((0.0, 0.0, -1.0), 12.0)
    log = FL.simulate_flight(drone, ref, M.hover_state((0.3, -0.2, -0.7), 0.2), packet_loss=LOSS, seed=0)
    err = FL.tracking_errors(log, t_from=6.0)
    assert np.all(err["max_abs"][:2] < 0.1)          # thesis: +-0.1 m in x, y
    assert err["max_abs"][2] < 0.01                  # +-0.01 m in z
    assert err["max_abs_yaw"] < np.radians(5)        # +-5 deg in yaw


def test_ardrone_trajectory_fig_69(drone):
    ref = FL.ardrone_trajectory_reference(30.0)
    assert ref.position[0].tolist() == [0.5, 0.0, -1.375]
    np.testing.assert_allclose(ref.position[625], [-0.5, 0.0, -2.0], atol=1e-12)    # t = 12.5 s: z peak
    log = FL.simulate_flight(drone, ref, packet_loss=LOSS, seed=0)
    err = FL.tracking_errors(log, t_from=5.0)
    assert np.all(err["rms"] < 0.05), err["rms"]
    assert np.all(err["max_abs"] < 0.15), err["max_abs"]
    assert err["max_abs_yaw"] < np.radians(5)


def test_two_stage_flight_open_loop_inner_stage(drone):
    """Denied-area style flight: track (x, y, x', y') for Ns samples, then open-loop (phi, theta)."""
    Ns, Ni = 75, 50
    t = np.arange(Ns) * 0.02
    outer = np.c_[-3 + 0.9 * t, 0 * t, 0.9 + 0 * t, 0 * t]
    inner = np.tile([0.05, -0.02], (Ni, 1))                   # (phi_des, theta_des)
    ref = FL.two_stage_reference(outer, inner, -1.0, hold_steps=50)
    assert ref.open_loop.sum() == Ni and np.all(ref.open_loop[Ns:Ns + Ni])
    log = FL.simulate_flight(drone, ref, M.hover_state((-3, 0, -1)), seed=0, deny_horizontal_in_open_loop=True)
    np.testing.assert_allclose(log.tilt_commands[Ns:Ns + Ni], inner, atol=0)
    assert np.max(np.abs(log.x[:, 2] + 1.0)) < 0.03           # altitude held
    assert abs(log.x[Ns, 3] - 0.9) < 0.1                      # outer stage tracked the velocity
    assert log.x[Ns + Ni, 3] < log.x[Ns, 3] - 0.3             # phi_des > 0 decelerates along x
    assert log.x[Ns + Ni, 4] < 0                              # theta_des < 0 pushes towards -y
    hold = log.position_reference[Ns + Ni:]
    np.testing.assert_allclose(hold[:, :2], np.tile(hold[0, :2], (len(hold), 1)))      # position held after the inner stage
    np.testing.assert_allclose(hold[0, :2], log.x[Ns + Ni, :2], atol=0.005)
    assert np.max(np.abs(log.commands[Ns + Ni:, :2])) < 0.35  # no kick from the denied gap


def test_simulate_flight_input_errors(bird, drone):
    ref = FL.hover_reference((0, 0, -1), 1.0)
    with pytest.raises(ConfigError, match="velocity_estimator"):
        FL.simulate_flight(drone, ref, velocity_estimator="observer")
    with pytest.raises(ConfigError, match="Ts"):
        FL.simulate_flight(bird, FL.hover_reference((0, 0, -1), 1.0, Ts=0.01))
    with pytest.raises(ConfigError, match="disturbance"):
        FL.simulate_flight(bird, ref, disturbance=np.ones((3, 3)))
    with pytest.raises(ConfigError, match="packet_loss"):
        FL.simulate_flight(bird, ref, packet_loss={"radio": LOSS})
    with pytest.raises(ConfigError, match="attitude"):
        FL.Reference(0.02, np.zeros((3, 3)), attitude=np.array([[0.1, np.nan]] * 3))
