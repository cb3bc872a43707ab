"""Nested quadrotor controllers of Sections 6.2.3 and 6.3.2 and the multi-rate closed-loop flight simulator.

Controllers (all CasADi Functions)
----------------------------------
* :func:`attitude_controller` - Hummingbird onboard attitude PD at 1 kHz, (6.11)-(6.12):
  ``(x_meas (12), c = [theta_des, phi_des, psi_des, dw_F]) -> w (4)`` rotor speeds (rpm), saturated to
  ``[rotor_min, rotor_max]``.
* :func:`position_controller` - Hummingbird position PD at 50 Hz, (6.13)-(6.15):
  ``(r, v, psi, psi_dot, r_T, v_T, a_T, psi_T, psi_dot_T) -> c`` (the attitude command above).
* :func:`ardrone_onboard_controller` - model of the Ar.Drone's onboard loop (6.3.2): attitude PD,
  vertical-speed loop and yaw-rate loop, ``(x_meas, c = [theta_des, phi_des, -z'_des, psi'_des]) -> w``.
* :func:`ardrone_position_controller` - (6.14a-b), (6.15), (6.27), (6.28) with the inputs above and
  output ``c = [theta_des, phi_des, -z'_des, psi'_des]``.

Corrections of the printed equations (deliberate, each checked by simulation in the tests)
-------------------------------------------------------------------------------------------
* Mixer (6.11) vs. torques (6.4): (6.11) sends ``dw_theta`` (roll) to rotors 1, 2 and ``dw_phi``
  (pitch) to rotors 3, 4, and (6.12) damps the roll with ``w_y`` ("theta' ~ w_y") - but by (6.4)/(6.6)
  rotors 3, 4 make the roll torque and ``theta' ~ w_x``.  Implemented: the roll PD
  ``dw_theta = k_p (theta_des - theta) - k_d w_x`` drives rotors 3 (+) and 4 (-), the pitch PD
  ``dw_phi = k_p (phi_des - phi) - k_d w_y`` drives rotors 1 (+) and 2 (-), i.e. (6.11) with its second
  and third columns exchanged (:func:`mixer_matrix`); thrust and yaw columns as printed.  For the
  ``'x'`` frame the columns are ``roll [-1 1 1 -1]``, ``pitch [1 -1 1 -1]``.
* (6.27): with positive gains the printed ``-z'_des = k_p (z_T - z) + ...`` is unstable (``z`` points
  down).  Implemented ``z'_des = k_p,z (z_T - z) + k_d,z (z'_T - z')``; the command sent is the ascent
  rate ``-z'_des`` as in the text.  6.3.2 lists ``psi_des`` among the commands; it is ``psi'_des``
  (6.28).

Gains (chosen; :meth:`AttitudeGains.from_bandwidth` puts the poles of the linearized loops)
-------------------------------------------------------------------------------------------
Hummingbird: per unit ``dw`` (rpm) the hover model gives ``theta'' = b dw`` with
``b_roll = b_pitch = 4 l k_F w_h / J = 0.0568`` and ``b_yaw = 8 k_M w_h / J_z = 0.0127``; natural
frequencies 25, 25, 8 rad/s, damping 0.9 -> ``k_p = (11006, 11006, 5047) rpm/rad``,
``k_d = (792, 792, 1136) rpm s/rad``.  Position PD (6.15): ``k_p = (4, 4, 9) 1/s^2``,
``k_d = (3.6, 3.6, 5.4) 1/s`` (2, 2, 3 rad/s, damping 0.9); tilt commands limited to 0.35 rad.
Ar.Drone (modelled onboard loop): roll/pitch 20 rad/s, damping 0.9 (``k_p = (2794, 3683) rpm/rad``,
``k_d = (251, 331) rpm s/rad``; the yaw entries of ``OnboardGains.attitude`` are unused); the loop acts like a dead time of ``2 zeta / w_n = 0.09 s``, which the
identification of :mod:`~twostage.quadrotor.sysid` finds as an input delay of 4 samples);
vertical-speed loop pole 5 1/s; yaw-rate loop pole 10 1/s; command limits 0.35 rad, 1 m/s, 1.75 rad/s.
Position: ``k_p = 4 1/s^2``, ``k_d = 3.2 1/s`` in x, y (2 rad/s, damping 0.8), ``k_p,z = 2 1/s``,
``k_d,z = 0.2``, ``k_p,psi = 2 1/s``, ``k_d,psi = 0``.  The Ar.Drone truth has rotor drag (0.35 1/s);
``PositionGains.drag_feedforward`` can compensate it along the reference velocity (default 0, i.e.
(6.15) as printed).

Flight simulator
----------------
:func:`simulate_flight` runs a :class:`Vehicle` (:func:`hummingbird` or :func:`ardrone`) along a
:class:`Reference`: the position loop at ``Ts = 0.02 s`` (50 Hz) in Python and, per outer sample, **one**
call of a CasADi Function that runs the 20 inner 1 kHz steps (inner law + RK4, ``mapaccum``, see
:func:`~twostage.quadrotor.integrate.closed_loop_block`).  Per outer sample ``k`` (time ``t_k = k Ts``):

1. sensors: Optitrack position (and yaw) with noise; telemetry (Euler angles, rotor speeds) with noise;
   each link may lose the packet (:class:`~twostage.quadrotor.observer.PacketLoss`), then the last
   received value is held;
2. velocity estimates from the received positions: finite differences, FIR (6.32) and - for vehicles
   with rotor telemetry - the Luenberger observer (6.25); ``velocity_estimator`` selects the one the
   position controller uses (all are logged, see :func:`velocity_estimate_traces`);
3. the position controller, or - for rows with ``Reference.attitude`` set - the open-loop horizontal
   commands ``(phi_des, theta_des)`` with altitude and yaw still under feedback (the inner stage of
   6.4.3);
4. the command packet may be lost (then the vehicle keeps the previous command); the 20 ms block runs
   with IMU noise at 1 kHz and the optional disturbance force.

Denied-area flights (Section 6.4): build the reference with :func:`two_stage_reference` from the outer
plan's desired states ``(x, y, x', y')`` (positions and velocities at 50 Hz) and the inner open-loop
controls ``(phi_des, theta_des)`` ((6.30) order), then call ``simulate_flight(ardrone(), ref, x0)``.
After the inner stage the position controller holds the position measured when it takes over::

    veh = ardrone()
    ref = two_stage_reference(s_outer, u_inner, altitude=-1.0, hold_steps=50)   # (Ns, 4), (Ni, 2)
    log = simulate_flight(veh, ref, hover_state((x0, y0, -1.0)), packet_loss=PacketLoss(0.05),
                          deny_horizontal_in_open_loop=True, seed=1)
    log.horizontal_state[Ns], log.horizontal_state[Ns + Ni]   # true (x, y, x', y') at switch / at N
    log.tilt_commands                                          # applied (phi_des, theta_des) (6.30)

The identified model and ``W`` for the planner: :func:`twostage.quadrotor.sysid.planner_model_from_truth`.

Typical cost: a 5 s Hummingbird flight (250 outer samples, 5000 RK4 steps, noise and packet loss) takes
about 0.1 s once the vehicle's Functions are built (about 0.05 s, cached per :class:`Vehicle`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

import casadi as ca
import numpy as np

from twostage import _validate as v
from twostage.errors import ConfigError
from twostage.quadrotor.integrate import closed_loop_block
from twostage.quadrotor.models import (NX, QuadrotorParams, allocation_matrix, ardrone_params, dynamics, hover_rotor_speed,
                     hover_state, hummingbird_params)
from twostage.quadrotor.observer import THESIS_FIR_TAPS, LuenbergerObserver, PacketLoss

__all__ = [
    "mixer_matrix",
    "control_effectiveness",
    "AttitudeGains",
    "PositionGains",
    "OnboardGains",
    "attitude_controller",
    "position_controller",
    "ardrone_onboard_controller",
    "ardrone_position_controller",
    "SensorNoise",
    "Vehicle",
    "hummingbird",
    "ardrone",
    "Reference",
    "hover_reference",
    "trajectory_reference",
    "ardrone_trajectory_reference",
    "two_stage_reference",
    "FlightLog",
    "simulate_flight",
    "velocity_estimate_traces",
    "attitude_traces",
    "packet_loss_traces",
    "tracking_errors",
]

_MIXERS = {
    # columns: thrust, roll (theta), pitch (phi), yaw (psi); rows: rotors 1..4
    "+": np.array([[1.0, 0.0, 1.0, -1.0],
                   [1.0, 0.0, -1.0, -1.0],
                   [1.0, 1.0, 0.0, 1.0],
                   [1.0, -1.0, 0.0, 1.0]]),
    "x": np.array([[1.0, -1.0, 1.0, -1.0],
                   [1.0, 1.0, -1.0, -1.0],
                   [1.0, 1.0, 1.0, 1.0],
                   [1.0, -1.0, -1.0, 1.0]]),
}


# ============================================================================ mixer and gains
def mixer_matrix(configuration: str) -> np.ndarray:
    """(4, 4) map ``[dw_F, dw_theta, dw_phi, dw_psi] -> w - w_h`` ((6.11), roll/pitch columns fixed)."""
    if configuration not in _MIXERS:
        raise ConfigError(f"configuration: must be '+' or 'x', got {configuration!r}")
    return _MIXERS[configuration].copy()


def control_effectiveness(params: QuadrotorParams) -> np.ndarray:
    """(4,) hover sensitivities ``(z'', theta'', phi'', psi'')`` per rpm of ``(dw_F, dw_theta, dw_phi, dw_psi)``.

    ``z''`` entry: ``-8 k_F w_h / m`` (6.13c); the others from ``d(Gamma w^2)/dw = 2 Gamma diag(w_h)``.
    """
    wh = hover_rotor_speed(params)
    E = 2.0 * wh * allocation_matrix(params) @ mixer_matrix(params.configuration)
    scale = np.concatenate([[-1.0 / params.mass], 1.0 / params.inertia])
    return np.diag(E) * scale


def _triple(x, name: str) -> np.ndarray:
    arr = np.broadcast_to(v.finite_array(x, name), (3,)).astype(float)
    if np.any(arr < 0):
        raise ConfigError(f"{name}: gains must be non-negative")
    return arr.copy()


@dataclass(frozen=True)
class AttitudeGains:
    """PD gains of (6.12) for (roll theta, pitch phi, yaw psi): ``kp`` (3,) rpm/rad, ``kd`` (3,) rpm s/rad."""

    kp: np.ndarray
    kd: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", _triple(self.kp, "kp"))
        object.__setattr__(self, "kd", _triple(self.kd, "kd"))

    @classmethod
    def from_bandwidth(cls, params: QuadrotorParams, wn=(25.0, 25.0, 8.0), zeta=0.9) -> "AttitudeGains":
        """Gains placing ``s^2 + 2 zeta wn s + wn^2`` for each linearized axis ``eta'' = b dw``."""
        b = control_effectiveness(params)[1:]
        wn, zeta = _triple(wn, "wn"), _triple(zeta, "zeta")
        return cls(wn ** 2 / b, 2.0 * zeta * wn / b)


@dataclass(frozen=True)
class PositionGains:
    """PD gains of (6.15): ``kp`` (3,) 1/s^2 and ``kd`` (3,) 1/s for (x, y, z); ``max_tilt`` (rad)
    limits ``theta_des``, ``phi_des``; ``drag_feedforward`` (1/s) adds ``c r'_T`` to the horizontal
    desired acceleration (0 = (6.15) as printed).

    Ar.Drone only: the z entries are ``k_p,z`` (1/s) and ``k_d,z`` (-) of (6.27); ``kp_yaw`` (1/s),
    ``kd_yaw`` (-) of (6.28).
    """

    kp: np.ndarray
    kd: np.ndarray
    max_tilt: float = 0.35
    drag_feedforward: float = 0.0
    kp_yaw: float = 2.0
    kd_yaw: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", _triple(self.kp, "kp"))
        object.__setattr__(self, "kd", _triple(self.kd, "kd"))
        object.__setattr__(self, "max_tilt", v.positive_scalar(self.max_tilt, "max_tilt"))
        for key in ("drag_feedforward", "kp_yaw", "kd_yaw"):
            val = float(getattr(self, key))
            if not np.isfinite(val) or val < 0:
                raise ConfigError(f"{key}: must be a non-negative number")
            object.__setattr__(self, key, val)


@dataclass(frozen=True)
class OnboardGains:
    """Modelled Ar.Drone onboard loop: attitude PD, vertical-speed pole ``k_vz`` (1/s), yaw-rate pole
    ``k_r`` (1/s) and the command limits (tilt rad, vertical speed m/s, yaw rate rad/s)."""

    attitude: AttitudeGains
    k_vz: float = 5.0
    k_r: float = 10.0
    max_tilt: float = 0.35
    max_vertical_speed: float = 1.0
    max_yaw_rate: float = 1.75

    def __post_init__(self) -> None:
        for key in ("k_vz", "k_r", "max_tilt", "max_vertical_speed", "max_yaw_rate"):
            object.__setattr__(self, key, v.positive_scalar(getattr(self, key), key))


# ============================================================================ CasADi control laws
def _wrap(a):
    return ca.atan2(ca.sin(a), ca.cos(a))


def _clip(x, lo, hi):
    return ca.fmin(ca.fmax(x, lo), hi)


def _rotor_speeds(params: QuadrotorParams, dw):
    wh = hover_rotor_speed(params)
    w = wh + ca.mtimes(ca.DM(mixer_matrix(params.configuration)), dw)
    hi = params.rotor_max if np.isfinite(params.rotor_max) else 1e9
    return _clip(w, params.rotor_min, hi)


def _roll_pitch(gains: AttitudeGains, xm, theta_des, phi_des):
    d_roll = gains.kp[0] * (theta_des - xm[6]) - gains.kd[0] * xm[9]       # (6.12a), damping w_x
    d_pitch = gains.kp[1] * (phi_des - xm[7]) - gains.kd[1] * xm[10]       # (6.12b), damping w_y
    return d_roll, d_pitch


def attitude_controller(params: QuadrotorParams, gains: AttitudeGains) -> ca.Function:
    """Attitude PD (6.11)-(6.12): ``(x_meas (12), c = [theta_des, phi_des, psi_des, dw_F]) -> w (4)``."""
    xm = ca.SX.sym("x_meas", NX)
    c = ca.SX.sym("c", 4)
    d_roll, d_pitch = _roll_pitch(gains, xm, c[0], c[1])
    d_yaw = gains.kp[2] * _wrap(c[2] - xm[8]) - gains.kd[2] * xm[11]        # (6.12c)
    w = _rotor_speeds(params, ca.vertcat(c[3], d_roll, d_pitch, d_yaw))     # (6.11)
    return ca.Function("attitude_pd", [xm, c], [w], ["x_meas", "c"], ["w"])


def ardrone_onboard_controller(params: QuadrotorParams, gains: OnboardGains) -> ca.Function:
    """Modelled Ar.Drone onboard loop: ``(x_meas, c = [theta_des, phi_des, -z'_des, psi'_des]) -> w``.

    Attitude PD as (6.12) on the clipped angle commands; vertical speed
    ``z''_des = k_vz (z'_des - z')`` turned into ``dw_F`` by (6.14c); yaw rate
    ``dw_psi = (k_r / b_psi)(psi'_des - w_z)``.
    """
    xm = ca.SX.sym("x_meas", NX)
    c = ca.SX.sym("c", 4)
    tilt = gains.max_tilt
    d_roll, d_pitch = _roll_pitch(gains.attitude, xm, _clip(c[0], -tilt, tilt), _clip(c[1], -tilt, tilt))
    zdot_des = -_clip(c[2], -gains.max_vertical_speed, gains.max_vertical_speed)
    b = control_effectiveness(params)
    dw_F = gains.k_vz * (zdot_des - xm[5]) / b[0]                           # (6.14c)
    d_yaw = gains.k_r * (_clip(c[3], -gains.max_yaw_rate, gains.max_yaw_rate) - xm[11]) / b[3]
    w = _rotor_speeds(params, ca.vertcat(dw_F, d_roll, d_pitch, d_yaw))
    return ca.Function("ardrone_onboard", [xm, c], [w], ["x_meas", "c"], ["w"])


def _position_symbols():
    names = ("r", "v", "psi", "psi_dot", "r_T", "v_T", "a_T", "psi_T", "psi_dot_T")
    sizes = (3, 3, 1, 1, 3, 3, 3, 1, 1)
    return [ca.SX.sym(n, s) for n, s in zip(names, sizes)], list(names)


def _desired_tilt(params: QuadrotorParams, gains: PositionGains, r, vel, rT, vT, aT, psiT):
    kp, kd = ca.DM(gains.kp), ca.DM(gains.kd)
    ff = ca.DM([gains.drag_feedforward, gains.drag_feedforward, 0.0])
    a_des = aT + kd * (vT - vel) + kp * (rT - r) + ff * vT                  # (6.15) (+ drag feed-forward)
    g = params.gravity
    s, c = ca.sin(psiT), ca.cos(psiT)
    theta_des = -(a_des[0] * s - a_des[1] * c) / g                          # (6.14a)
    phi_des = -(a_des[1] * s + a_des[0] * c) / g                            # (6.14b)
    tilt = gains.max_tilt
    return _clip(theta_des, -tilt, tilt), _clip(phi_des, -tilt, tilt), a_des


def position_controller(params: QuadrotorParams, gains: PositionGains) -> ca.Function:
    """Hummingbird position PD (6.13)-(6.15) -> ``c = [theta_des, phi_des, psi_des, dw_F]``.

    Inputs ``(r (3), v (3), psi, psi_dot, r_T (3), v_T (3), a_T (3), psi_T, psi_dot_T)``; ``psi`` and
    ``psi_dot`` are unused (yaw is held by the onboard loop with ``psi_des = psi_T``).
    """
    syms, names = _position_symbols()
    r, vel, psi, psid, rT, vT, aT, psiT, psidT = syms
    theta_des, phi_des, a_des = _desired_tilt(params, gains, r, vel, rT, vT, aT, psiT)
    wh = hover_rotor_speed(params)
    dw_F = -params.mass / (8.0 * params.k_F * wh) * a_des[2]                # (6.14c)
    c = ca.vertcat(theta_des, phi_des, psiT, dw_F)
    return ca.Function("position_pd", syms, [c], names, ["c"])


def ardrone_position_controller(params: QuadrotorParams, gains: PositionGains) -> ca.Function:
    """Ar.Drone position controller (6.14a-b), (6.15), (6.27) (sign fixed), (6.28).

    Same inputs as :func:`position_controller`; output ``c = [theta_des, phi_des, -z'_des, psi'_des]``.
    """
    syms, names = _position_symbols()
    r, vel, psi, psid, rT, vT, aT, psiT, psidT = syms
    theta_des, phi_des, _ = _desired_tilt(params, gains, r, vel, rT, vT, aT, psiT)
    zdot_des = gains.kp[2] * (rT[2] - r[2]) + gains.kd[2] * (vT[2] - vel[2])     # (6.27), corrected sign
    psidot_des = gains.kp_yaw * _wrap(psiT - psi) + gains.kd_yaw * (psidT - psid)  # (6.28)
    c = ca.vertcat(theta_des, phi_des, -zdot_des, psidot_des)
    return ca.Function("ardrone_position_pd", syms, [c], names, ["c"])


# ============================================================================ vehicles
@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the measurement noise (white, Gaussian).

    position : Optitrack position (m), per outer sample (default 0.3 mm: sub-millimetre jitter).      attitude : Euler angles sent to the PC
    (telemetry; for the Ar.Drone the Optitrack yaw) (rad).     rotor : rotor-speed telemetry (rpm).
    imu_angle, imu_rate : onboard attitude estimate (rad) and gyro (rad/s) at every inner step.
    vertical_speed : onboard vertical-speed estimate of the Ar.Drone (m/s) at every inner step.
    """

    position: float = 3e-4
    attitude: float = 2e-3
    rotor: float = 10.0
    imu_angle: float = 2e-3
    imu_rate: float = 1e-2
    vertical_speed: float = 2e-2

    def __post_init__(self) -> None:
        for key in ("position", "attitude", "rotor", "imu_angle", "imu_rate", "vertical_speed"):
            val = float(getattr(self, key))
            if not np.isfinite(val) or val < 0:
                raise ConfigError(f"{key}: noise level must be a non-negative number")

    @classmethod
    def none(cls) -> "SensorNoise":
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass
class Vehicle:
    """A quadrotor with its control stack.

    kind : ``'hummingbird'`` (PC-side position PD -> onboard attitude PD, rotor telemetry, Luenberger
    observer available) or ``'ardrone'`` (PC-side (6.27)-(6.28) -> modelled onboard loop).
    Ts : outer sample time (s); inner_dt : inner step (s), ``Ts / inner_dt`` must be an integer.
    velocity_estimator : default estimator for :func:`simulate_flight` (``'observer'``, ``'fir'``,
    ``'difference'`` or ``'truth'``).  CasADi Functions are built once per vehicle and cached.
    """

    kind: str
    params: QuadrotorParams
    position_gains: PositionGains
    attitude_gains: AttitudeGains | None = None
    onboard_gains: OnboardGains | None = None
    Ts: float = 0.02
    inner_dt: float = 1e-3
    velocity_estimator: str = "observer"
    observer_poles: np.ndarray | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kind not in ("hummingbird", "ardrone"):
            raise ConfigError(f"kind: must be 'hummingbird' or 'ardrone', got {self.kind!r}")
        if self.kind == "hummingbird" and self.attitude_gains is None:
            raise ConfigError("attitude_gains: required for a Hummingbird-type vehicle")
        if self.kind == "ardrone" and self.onboard_gains is None:
            raise ConfigError("onboard_gains: required for an Ar.Drone-type vehicle")
        self.Ts = v.positive_scalar(self.Ts, "Ts")
        self.inner_dt = v.positive_scalar(self.inner_dt, "inner_dt")
        ratio = self.Ts / self.inner_dt
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ConfigError(f"Ts, inner_dt: Ts/inner_dt must be an integer, got {ratio}")
        _check_estimator(self.velocity_estimator, self)

    @property
    def n_sub(self) -> int:
        """Inner steps per outer sample (20 for 50 Hz / 1 kHz)."""
        return int(round(self.Ts / self.inner_dt))

    @property
    def has_rotor_telemetry(self) -> bool:
        return self.kind == "hummingbird"

    def inner_law(self) -> ca.Function:
        if "inner" not in self._cache:
            if self.kind == "hummingbird":
                self._cache["inner"] = attitude_controller(self.params, self.attitude_gains)
            else:
                self._cache["inner"] = ardrone_onboard_controller(self.params, self.onboard_gains)
        return self._cache["inner"]

    def position_law(self) -> ca.Function:
        if "outer" not in self._cache:
            build = position_controller if self.kind == "hummingbird" else ardrone_position_controller
            self._cache["outer"] = build(self.params, self.position_gains)
        return self._cache["outer"]

    def block(self) -> ca.Function:
        """The 20 ms block ``(x0, c, noise (12, n_sub), d (3)) -> (X, W)`` (see closed_loop_block)."""
        if "block" not in self._cache:
            f = dynamics(self.params, disturbance=True)
            blk = closed_loop_block(f, self.inner_law(), self.n_sub, self.inner_dt)
            self._cache["block"] = blk.expand()          # SX: about 30 % faster per call
        return self._cache["block"]

    def position_law_stacked(self) -> ca.Function:
        """:meth:`position_law` with its nine inputs stacked into one (19,) vector (fewer conversions)."""
        if "outer_stacked" not in self._cache:
            law = self.position_law()
            z = ca.SX.sym("z", 19)
            parts = ca.vertsplit(z, [0, 3, 6, 7, 8, 11, 14, 17, 18, 19])
            self._cache["outer_stacked"] = ca.Function("position_law_stacked", [z], [law(*parts)])
        return self._cache["outer_stacked"]

    def observer(self) -> LuenbergerObserver:
        if "observer" not in self._cache:
            kw = {} if self.observer_poles is None else {"poles": self.observer_poles}
            self._cache["observer"] = LuenbergerObserver.design(self.params, self.Ts, **kw)
        return self._cache["observer"]

    def hover_command(self) -> np.ndarray:
        """(4,) command that keeps a level hover at yaw 0."""
        return np.zeros(4)


def _check_estimator(name: str, vehicle: Vehicle) -> str:
    if name not in ("observer", "fir", "difference", "truth"):
        raise ConfigError(f"velocity_estimator: must be 'observer', 'fir', 'difference' or 'truth', got {name!r}")
    if name == "observer" and not vehicle.has_rotor_telemetry:
        raise ConfigError("velocity_estimator: 'observer' needs rotor-speed telemetry (Hummingbird-type vehicle)")
    return name


def hummingbird(params: QuadrotorParams | None = None, *, attitude_gains: AttitudeGains | None = None,
                position_gains: PositionGains | None = None, Ts: float = 0.02, inner_dt: float = 1e-3,
                velocity_estimator: str = "observer") -> Vehicle:
    """AscTec Hummingbird with the gains of the module docstring (observer velocity by default)."""
    params = hummingbird_params() if params is None else params
    att = AttitudeGains.from_bandwidth(params) if attitude_gains is None else attitude_gains
    pos = PositionGains(kp=(4.0, 4.0, 9.0), kd=(3.6, 3.6, 5.4)) if position_gains is None else position_gains
    return Vehicle("hummingbird", params, pos, attitude_gains=att, Ts=Ts, inner_dt=inner_dt,
                   velocity_estimator=velocity_estimator)


def ardrone(params: QuadrotorParams | None = None, *, onboard_gains: OnboardGains | None = None,
            position_gains: PositionGains | None = None, Ts: float = 0.02, inner_dt: float = 1e-3,
            velocity_estimator: str = "fir") -> Vehicle:
    """Parrot Ar.Drone with the modelled onboard loop and (6.27)-(6.28) (FIR (6.32) velocity by default)."""
    params = ardrone_params() if params is None else params
    onb = OnboardGains(AttitudeGains.from_bandwidth(params, wn=(20.0, 20.0, 8.0))) if onboard_gains is None \
        else onboard_gains
    pos = PositionGains(kp=(4.0, 4.0, 2.0), kd=(3.2, 3.2, 0.2), max_tilt=onb.max_tilt) \
        if position_gains is None else position_gains
    return Vehicle("ardrone", params, pos, onboard_gains=onb, Ts=Ts, inner_dt=inner_dt,
                   velocity_estimator=velocity_estimator)


# ============================================================================ references
def _rows(value, K: int, width: int, name: str, default: float = 0.0) -> np.ndarray:
    if value is None:
        return np.full((K, width), default)
    arr = np.asarray(value, dtype=float)
    if width == 1 and arr.ndim == 1:
        arr = arr[:, None]
    if arr.shape != (K, width):
        raise ConfigError(f"{name}: expected shape ({K}, {width}), got {arr.shape}")
    return arr.copy()


@dataclass(frozen=True)
class Reference:
    """Outer-loop set-points, one row per outer sample ``k`` (time ``k Ts``).

    position (K, 3) : ``r_T``.  NaN in x and y of a closed-loop row = hold the horizontal position
        measured when such a run of rows starts (e.g. after the inner stage).
    velocity, acceleration (K, 3) : ``r'_T``, ``r''_T`` of (6.15) (NaN -> 0).
    yaw, yaw_rate (K,) : ``psi_T``, ``psi'_T``.
    attitude (K, 2) : open-loop horizontal commands ``(phi_des, theta_des)`` (the ``u`` of (6.30)); a
        row with finite values replaces the position controller's tilt commands (altitude and yaw stay
        under feedback); NaN rows are closed loop.
    attitude_offset (K, 2) : added to the tilt commands of every row (excitation for identification).
    """

    Ts: float
    position: np.ndarray
    velocity: np.ndarray | None = None
    acceleration: np.ndarray | None = None
    yaw: np.ndarray | None = None
    yaw_rate: np.ndarray | None = None
    attitude: np.ndarray | None = None
    attitude_offset: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "Ts", v.positive_scalar(self.Ts, "Ts"))
        P = np.asarray(self.position, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] == 0:
            raise ConfigError(f"position: expected shape (K, 3) with K >= 1, got {P.shape}")
        K = P.shape[0]
        if np.any(np.isnan(P[:, 2])) or np.any(np.isinf(P)):
            raise ConfigError("position: z must be finite (NaN is allowed in x, y only)")
        object.__setattr__(self, "position", P.copy())
        for key, width, default in (("velocity", 3, 0.0), ("acceleration", 3, 0.0), ("yaw", 1, 0.0),
                                    ("yaw_rate", 1, 0.0), ("attitude", 2, np.nan),
                                    ("attitude_offset", 2, 0.0)):
            arr = _rows(getattr(self, key), K, width, key, default)
            if key != "attitude":
                if np.any(np.isinf(arr)):
                    raise ConfigError(f"{key}: contains inf")
                arr = np.nan_to_num(arr)
            elif np.any(np.isinf(arr)) or np.any(np.isnan(arr).any(axis=1) & ~np.isnan(arr).all(axis=1)):
                raise ConfigError("attitude: rows must be all finite or all NaN")
            object.__setattr__(self, key, arr[:, 0] if width == 1 else arr)

    @property
    def n_steps(self) -> int:
        return int(self.position.shape[0])

    @property
    def t(self) -> np.ndarray:
        """(K,) sample times."""
        return np.arange(self.n_steps) * self.Ts

    @property
    def open_loop(self) -> np.ndarray:
        """(K,) bool: rows with open-loop horizontal commands."""
        return ~np.isnan(self.attitude[:, 0])


def hover_reference(position, duration: float, Ts: float = 0.02, yaw: float = 0.0) -> Reference:
    """Constant set-point ``position`` (3,) for ``duration`` seconds (``round(duration/Ts)`` samples)."""
    K = int(round(v.positive_scalar(duration, "duration") / v.positive_scalar(Ts, "Ts")))
    p = v.vector(position, "position", 3)
    return Reference(Ts, np.tile(p, (max(K, 1), 1)), yaw=np.full(max(K, 1), float(yaw)))


def trajectory_reference(position: Callable, duration: float, Ts: float = 0.02, *,
                         velocity: Callable | None = None, acceleration: Callable | None = None,
                         yaw: Callable | float = 0.0) -> Reference:
    """Reference from functions of time ``t`` (K,) -> (K, 3); missing derivatives by ``np.gradient``."""
    K = int(round(v.positive_scalar(duration, "duration") / v.positive_scalar(Ts, "Ts")))
    t = np.arange(K) * Ts
    P = np.asarray(position(t), dtype=float)
    V = np.asarray(velocity(t), dtype=float) if velocity else np.gradient(P, Ts, axis=0)
    A = np.asarray(acceleration(t), dtype=float) if acceleration else np.gradient(V, Ts, axis=0)
    Y = np.asarray(yaw(t), dtype=float) if callable(yaw) else np.full(K, float(yaw))
    return Reference(Ts, P, V, A, Y)


def ardrone_trajectory_reference(duration: float = 50.0, Ts: float = 0.02) -> Reference:
    """The trajectory of 6.3.4: ``x = 0.5 cos(2 pi t/5)``, ``y = sin(2 pi t/5)``, ``psi = 0`` and ``z`` a
    triangular wave of peak-to-peak 1.25 m, bias -1.375 m, period 50 s.

    The thesis gives no phase for ``z``; here ``z(0) = -1.375`` and the drone first climbs (z to -2.0 at
    12.5 s, -0.75 at 37.5 s), ``|z'| = 0.05 m/s``.
    """
    om = 2.0 * np.pi / 5.0

    def pos(t):
        ph = (t / 50.0) % 1.0
        tri = np.where(ph < 0.25, 4 * ph, np.where(ph < 0.75, 2 - 4 * ph, 4 * ph - 4))
        return np.column_stack([0.5 * np.cos(om * t), np.sin(om * t), -1.375 - 0.625 * tri])

    def vel(t):
        ph = (t / 50.0) % 1.0
        dz = np.where((ph >= 0.25) & (ph < 0.75), 1.0, -1.0) * 0.625 * 4 / 50.0
        return np.column_stack([-0.5 * om * np.sin(om * t), om * np.cos(om * t), dz])

    def acc(t):
        return np.column_stack([-0.5 * om ** 2 * np.cos(om * t), -om ** 2 * np.sin(om * t), 0 * t])

    return trajectory_reference(pos, duration, Ts, velocity=vel, acceleration=acc)


def two_stage_reference(outer_states, inner_controls, altitude: float, *, Ts: float = 0.02,
                        yaw: float = 0.0, hold_steps: int = 50, outer_accelerations=None) -> Reference:
    """Reference for a denied-area flight (6.4.2-6.4.3, 6.4.7).

    Parameters
    ----------
    outer_states : (Ns, 4) desired ``(x, y, x', y')`` at the outer samples ``0 .. Ns-1`` (the planner's
        ``s_bar_k``), tracked by the position controller.
    inner_controls : (Ni, 2) open-loop ``(phi_des, theta_des)`` for samples ``Ns .. Ns+Ni-1`` (6.38).
    altitude : ``z`` (m, down positive) held during the whole flight; yaw : held yaw.
    hold_steps : closed-loop samples after the inner stage, holding the position measured at take-over.
    outer_accelerations : optional (Ns, 2) feed-forward ``(x'', y'')`` of the plan.
    """
    S = v.finite_array(outer_states, "outer_states", ndim=2)
    U = v.finite_array(inner_controls, "inner_controls", ndim=2)
    if S.shape[1] != 4 or U.shape[1] != 2:
        raise ConfigError(f"outer_states, inner_controls: expected (Ns, 4) and (Ni, 2), got {S.shape}, {U.shape}")
    hold_steps = int(hold_steps)
    if hold_steps < 0:
        raise ConfigError("hold_steps: must be >= 0")
    Ns, Ni = S.shape[0], U.shape[0]
    K = Ns + Ni + hold_steps
    if K == 0:
        raise ConfigError("outer_states, inner_controls: the flight has no samples")
    P = np.full((K, 3), np.nan)
    P[:, 2] = float(altitude)
    P[:Ns, 0:2] = S[:, 0:2]
    V = np.zeros((K, 3))
    V[:Ns, 0:2] = S[:, 2:4]
    A = np.zeros((K, 3))
    if outer_accelerations is not None:
        A[:Ns, 0:2] = v.matrix(outer_accelerations, "outer_accelerations", (Ns, 2))
    att = np.full((K, 2), np.nan)
    att[Ns:Ns + Ni] = U
    return Reference(Ts, P, V, A, np.full(K, float(yaw)), attitude=att)


# ============================================================================ simulation
@dataclass(frozen=True)
class FlightLog:
    """Result of :func:`simulate_flight` (``K`` outer samples, ``n`` inner steps per sample).

    t (K+1,), x (K+1, 12) : true state at the outer samples (``x[k]`` at ``t_k``; ``x[K]`` final).
    t_inner (K n + 1,), x_inner (K n + 1, 12), rotor (K n, 4) : 1 kHz trajectory and rotor speeds (rpm).
    position_reference (K, 3) : set-points actually used (holds resolved).
    measured_position (K, 3), measured_attitude (K, 3), received_rotor (K, 4) : as received at the PC
        (noise, held on loss; rotor speeds in rpm, sampled at ``t_k``).
    velocity : dict of (K, 3) estimates at ``t_k`` - ``'difference'``, ``'fir'``, ``'observer'`` (if
        available) and ``'used'`` (the one fed to the controller); ``true_velocity`` (K, 3).
    commands, applied_commands (K, 4) : sent by the PC / in force on the vehicle (after command loss).
    lost : dict channel -> (K,) bool (``'optitrack'``, ``'telemetry'``, ``'command'``).
    open_loop (K,) bool; wall_time : seconds spent in :func:`simulate_flight`.
    """

    vehicle: str
    Ts: float
    t: np.ndarray
    x: np.ndarray
    t_inner: np.ndarray
    x_inner: np.ndarray
    rotor: np.ndarray
    position_reference: np.ndarray
    measured_position: np.ndarray
    measured_attitude: np.ndarray
    received_rotor: np.ndarray
    velocity: Mapping[str, np.ndarray]
    true_velocity: np.ndarray
    commands: np.ndarray
    applied_commands: np.ndarray
    lost: Mapping[str, np.ndarray]
    open_loop: np.ndarray
    reference: Reference
    wall_time: float

    @property
    def position_error(self) -> np.ndarray:
        """(K, 3) ``r_T - r`` at the outer samples."""
        return self.position_reference - self.x[:-1, 0:3]

    @property
    def horizontal_state(self) -> np.ndarray:
        """(K+1, 4) true ``(x, y, x', y')`` - the state (6.29)."""
        return self.x[:, [0, 1, 3, 4]]

    @property
    def tilt_commands(self) -> np.ndarray:
        """(K, 2) applied ``(phi_des, theta_des)`` - the input (6.30)."""
        return self.applied_commands[:, [1, 0]]


def _loss_models(packet_loss) -> dict:
    channels = ("optitrack", "telemetry", "command")
    if packet_loss is None:
        return {c: None for c in channels}
    if isinstance(packet_loss, PacketLoss):
        return {c: packet_loss for c in channels}
    if isinstance(packet_loss, Mapping):
        bad = set(packet_loss) - set(channels)
        if bad:
            raise ConfigError(f"packet_loss: unknown channels {sorted(bad)} (use {list(channels)})")
        out = {c: packet_loss.get(c) for c in channels}
        for c, m in out.items():
            if m is not None and not isinstance(m, PacketLoss):
                raise ConfigError(f"packet_loss.{c}: must be a PacketLoss or None")
        return out
    raise ConfigError("packet_loss: must be None, a PacketLoss or a dict channel -> PacketLoss")


def simulate_flight(vehicle: Vehicle, reference: Reference, x0=None, *, noise: SensorNoise | None = None,
                    packet_loss=None, disturbance=None, velocity_estimator: str | None = None,
                    seed: int | None = 0, deny_horizontal_in_open_loop: bool = False,
                    observer_on_loss: str = "predict") -> FlightLog:
    """Multi-rate closed-loop flight of ``vehicle`` along ``reference`` (see the module docstring).

    Parameters
    ----------
    x0 : (12,) initial true state (default: hover at the first reference position, or at
        ``(0, 0, z_0)`` if it is NaN).
    noise : :class:`SensorNoise` (default levels; ``SensorNoise.none()`` for a noiseless run).
    packet_loss : None, one :class:`PacketLoss` for all links, or a dict over ``'optitrack'``,
        ``'telemetry'``, ``'command'``.
    disturbance : None, (3,) constant or (K, 3) per-sample world-frame force (N) on the vehicle.
    velocity_estimator : overrides ``vehicle.velocity_estimator``.
    seed : seed of :func:`numpy.random.default_rng` (noise and losses).
    deny_horizontal_in_open_loop : treat horizontal Optitrack positions as lost during open-loop rows
        (the denied area of 6.4.1); the estimators then hold the last value, and at the first fix after
        the denied run the difference/FIR filters restart from the mean velocity over the gap (one
        difference across a 1 s gap would otherwise kick the position controller).
    observer_on_loss : ``'predict'`` (default) - the Luenberger observer skips the correction of
        outputs whose packet was lost; ``'hold'`` - it is fed the held values, as (6.25) literally.
    """
    t_start = time.perf_counter()
    if not isinstance(vehicle, Vehicle):
        raise ConfigError("vehicle: must be a Vehicle (see hummingbird(), ardrone())")
    if not isinstance(reference, Reference):
        raise ConfigError("reference: must be a Reference")
    if abs(reference.Ts - vehicle.Ts) > 1e-12:
        raise ConfigError(f"reference.Ts: {reference.Ts} differs from the vehicle's outer sample time {vehicle.Ts}")
    est = _check_estimator(vehicle.velocity_estimator if velocity_estimator is None else velocity_estimator,
                           vehicle)
    if observer_on_loss not in ("predict", "hold"):
        raise ConfigError(f"observer_on_loss: must be 'predict' or 'hold', got {observer_on_loss!r}")
    noise = SensorNoise() if noise is None else noise
    losses = _loss_models(packet_loss)
    K, n, Ts = reference.n_steps, vehicle.n_sub, vehicle.Ts
    rng = np.random.default_rng(seed)
    if x0 is None:
        p0 = reference.position[0].copy()
        p0[np.isnan(p0)] = 0.0
        x = hover_state(p0, reference.yaw[0])
    else:
        x = v.vector(x0, "x0", NX).copy()
    if disturbance is None:
        D = np.zeros((K, 3))
    else:
        D = np.asarray(disturbance, dtype=float)
        D = np.tile(D, (K, 1)) if D.shape == (3,) else D
        if D.shape != (K, 3) or not np.all(np.isfinite(D)):
            raise ConfigError(f"disturbance: expected a finite (3,) or ({K}, 3) array, got shape {np.shape(disturbance)}")

    # ---- random draws (all up front)
    lost = {c: (m.flags(K, rng) if m is not None else np.zeros(K, dtype=bool)) for c, m in losses.items()}
    open_loop = reference.open_loop
    opt_lost_h = lost["optitrack"] | (open_loop if deny_horizontal_in_open_loop else False)
    inner_sigma = np.zeros(NX)
    inner_sigma[5] = noise.vertical_speed
    inner_sigma[6:9] = noise.imu_angle
    inner_sigma[9:12] = noise.imu_rate
    inner_noise = rng.standard_normal((K, NX, n)) * inner_sigma[None, :, None]
    pos_noise = rng.standard_normal((K, 3)) * noise.position
    att_noise = rng.standard_normal((K, 3)) * noise.attitude
    rot_noise = rng.standard_normal((K, 4)) * noise.rotor

    block, law = vehicle.block(), vehicle.position_law_stacked()
    obs = vehicle.observer() if vehicle.has_rotor_telemetry else None
    wh = hover_rotor_speed(vehicle.params)

    X = np.empty((K + 1, NX))
    Xi = np.empty((K * n + 1, NX))
    Wr = np.empty((K * n, 4))
    X[0] = Xi[0] = x
    meas_p = np.empty((K, 3))
    meas_a = np.empty((K, 3))
    vel = {"difference": np.zeros((K, 3)), "fir": np.zeros((K, 3)), "used": np.zeros((K, 3))}
    if obs is not None:
        vel["observer"] = np.zeros((K, 3))
    yaw_rate_est = np.zeros(K)
    cmds = np.empty((K, 4))
    applied = np.empty((K, 4))
    pref = np.empty((K, 3))
    rotor_rx = np.empty((K, 4))
    taps = THESIS_FIR_TAPS
    dpos = np.zeros((len(taps), 3))          # last differences, newest first
    dyaw = np.zeros(len(taps))
    s_hat = None
    w_tel = np.full(4, wh)
    c_applied = vehicle.hover_command()
    latch = None
    denied_run = 0                           # consecutive denied samples (deny_horizontal_in_open_loop)

    for k in range(K):
        # 1. sensors (received values, held on loss)
        p_new = x[0:3] + pos_noise[k]
        a_new = x[6:9] + att_noise[k]
        if k == 0:
            p_rx, a_rx = p_new.copy(), a_new.copy()
        else:
            p_rx = meas_p[k - 1].copy()
            if not opt_lost_h[k]:
                p_rx[0:2] = p_new[0:2]
            if not lost["optitrack"][k]:
                p_rx[2] = p_new[2]
            a_rx = meas_a[k - 1].copy()
            if vehicle.kind == "ardrone":      # yaw from Optitrack, roll/pitch not used
                if not lost["optitrack"][k]:
                    a_rx = a_new
            elif not lost["telemetry"][k]:
                a_rx = a_new
        meas_p[k], meas_a[k] = p_rx, a_rx
        # 2. velocity estimates
        if k > 0:
            dpos = np.roll(dpos, 1, axis=0)
            dpos[0] = (p_rx - meas_p[k - 1]) / Ts
            if deny_horizontal_in_open_loop and denied_run and not opt_lost_h[k]:
                # first fix after the denied area: restart the difference filters with the mean
                # velocity over the gap instead of one huge difference
                dpos[:, 0:2] = (p_rx[0:2] - meas_p[k - 1][0:2]) / (Ts * (denied_run + 1))
            denied_run = denied_run + 1 if (deny_horizontal_in_open_loop and open_loop[k]) else 0
            dyaw = np.roll(dyaw, 1)
            dyaw[0] = np.arctan2(np.sin(a_rx[2] - meas_a[k - 1][2]), np.cos(a_rx[2] - meas_a[k - 1][2])) / Ts
        vel["difference"][k] = dpos[0]
        vel["fir"][k] = taps @ dpos
        yaw_rate_est[k] = taps @ dyaw
        if obs is not None:
            q = np.concatenate([p_rx, a_rx])
            if s_hat is None:
                s_hat = obs.initial_state(q)
            vel["observer"][k] = s_hat[3:6]
        v_used = x[3:6] if est == "truth" else vel[est][k]
        vel["used"][k] = v_used
        # 3. commands
        rT = reference.position[k].copy()
        if np.isnan(rT[0]) or np.isnan(rT[1]):
            if open_loop[k]:
                rT[0:2] = p_rx[0:2]
            else:
                if latch is None:
                    latch = p_rx[0:2].copy()
                rT[0:2] = latch
        else:
            latch = None
        pref[k] = rT
        vT, aT = reference.velocity[k], reference.acceleration[k]
        z_in = np.concatenate([p_rx, v_used, [a_rx[2], yaw_rate_est[k]], rT, vT, aT,
                               [reference.yaw[k], reference.yaw_rate[k]]])
        c = np.array(law(z_in)).ravel()
        if open_loop[k]:
            c[0], c[1] = reference.attitude[k, 1], reference.attitude[k, 0]
        c[0] += reference.attitude_offset[k, 1]
        c[1] += reference.attitude_offset[k, 0]
        cmds[k] = c
        if k == 0 or not lost["command"][k]:
            c_applied = c
        applied[k] = c_applied
        # 4. the 20 ms block
        Xb, Wb = block(x, c_applied, inner_noise[k], D[k])
        Xb, Wb = np.array(Xb), np.array(Wb)
        Xi[k * n + 1:(k + 1) * n + 1] = Xb.T
        Wr[k * n:(k + 1) * n] = Wb.T
        if k == 0 or not lost["telemetry"][k]:
            w_tel = Wb[:, 0] + rot_noise[k]
        rotor_rx[k] = w_tel
        if obs is not None:
            rec = None
            if observer_on_loss == "predict" and k > 0:
                rec = np.repeat([not opt_lost_h[k], not opt_lost_h[k], not lost["optitrack"][k],
                                 not lost["telemetry"][k]], [1, 1, 1, 3])
            s_hat = obs.step(s_hat, q, w_tel ** 2, rec)
        x = Xb[:, -1].copy()
        X[k + 1] = x
    t = np.arange(K + 1) * Ts
    return FlightLog(vehicle.kind, Ts, t, X, np.arange(K * n + 1) * vehicle.inner_dt, Xi, Wr, pref, meas_p,
                     meas_a, rotor_rx, vel, X[:-1, 3:6].copy(), cmds, applied, lost, open_loop, reference,
                     time.perf_counter() - t_start)


# ============================================================================ figure data
def velocity_estimate_traces(log: FlightLog) -> dict:
    """Data of Fig. 6.6: ``t`` (K,), ``true``, ``difference``, ``fir``, ``observer`` (if logged) (K, 3),
    the Optitrack loss flags (K,) and the max-abs error of each estimate per axis (3,)."""
    out = {"t": log.t[:-1], "true": log.true_velocity, "lost": log.lost["optitrack"]}
    for key in ("difference", "fir", "observer"):
        if key in log.velocity:
            out[key] = log.velocity[key]
            out[f"max_error_{key}"] = np.max(np.abs(log.velocity[key] - log.true_velocity), axis=0)
    return out


def attitude_traces(log: FlightLog) -> dict:
    """Data of Fig. 6.5 (B)(C) at the inner rate: ``t`` (K n,), ``theta``, ``theta_des``, ``phi``,
    ``phi_des`` (K n,) - measured (true) angles at the end of each inner step and the commands in force."""
    n = log.rotor.shape[0] // log.applied_commands.shape[0]
    return {"t": log.t_inner[1:], "theta": log.x_inner[1:, 6], "phi": log.x_inner[1:, 7],
            "theta_des": np.repeat(log.applied_commands[:, 0], n),
            "phi_des": np.repeat(log.applied_commands[:, 1], n)}


def packet_loss_traces(log: FlightLog, rotor: int = 0) -> dict:
    """Data of Fig. 6.4: ``t`` (K,), the received (held) speed of rotor ``rotor`` (rpm), the true one at
    ``t_k`` and the loss flags of every link (1 = lost)."""
    n = log.rotor.shape[0] // log.applied_commands.shape[0]
    return {"t": log.t[:-1], "received": log.received_rotor[:, rotor], "true": log.rotor[::n, rotor],
            **{f"lost_{c}": f.astype(int) for c, f in log.lost.items()}}


def tracking_errors(log: FlightLog, t_from: float = 0.0) -> dict:
    """Position errors ``r_T - r`` from ``t_from`` on: ``max_abs`` (3,), ``rms`` (3,), ``error`` (K', 3),
    and yaw error ``max_abs_yaw`` (rad)."""
    sel = log.t[:-1] >= t_from - 1e-12
    E = log.position_error[sel]
    yaw_err = np.arctan2(np.sin(log.reference.yaw[sel] - log.x[:-1, 8][sel]),
                         np.cos(log.reference.yaw[sel] - log.x[:-1, 8][sel]))
    return {"max_abs": np.max(np.abs(E), axis=0), "rms": np.sqrt(np.mean(E ** 2, axis=0)), "error": E,
            "max_abs_yaw": float(np.max(np.abs(yaw_err)))}
