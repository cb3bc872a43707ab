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

The vehicles fly in :mod:`twostage.quadrotor.flight` (references, sensors, packet loss and the
multi-rate closed-loop simulator :func:`~twostage.quadrotor.flight.simulate_flight`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from twostage import values as v
from twostage.errors import ConfigError
from twostage.quadrotor.integrate import closed_loop_block
from twostage.quadrotor.models import (NX, QuadrotorParams, allocation_matrix, ardrone_params, dynamics,
                                       hover_rotor_speed, hummingbird_params)
from twostage.quadrotor.observer import LuenbergerObserver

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
    "Vehicle",
    "check_velocity_estimator",
    "hummingbird",
    "ardrone",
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
    """(6.11) with its roll/pitch columns fixed (see the module docstring).

    Parameters
    ----------
    configuration : {'+', 'x'}
        The frame.

    Returns
    -------
    ndarray
        (4, 4) map ``[dw_F, dw_theta, dw_phi, dw_psi] -> w - w_h`` (rows: rotors 1..4).
    """
    if configuration not in _MIXERS:
        raise ConfigError(f"configuration: must be '+' or 'x', got {configuration!r}")
    return _MIXERS[configuration].copy()


def control_effectiveness(params: QuadrotorParams) -> np.ndarray:
    """Hover sensitivities ``(z'', theta'', phi'', psi'')`` per rpm of ``(dw_F, dw_theta, dw_phi, dw_psi)``.

    ``z''`` entry: ``-8 k_F w_h / m`` (6.13c); the others from ``d(Gamma w^2)/dw = 2 Gamma diag(w_h)``.

    Parameters
    ----------
    params : QuadrotorParams

    Returns
    -------
    ndarray
        (4,) the diagonal of the linearized input map at hover.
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
    """Hummingbird onboard attitude PD (6.11)-(6.12), saturated to the rotor limits.

    Parameters
    ----------
    params : QuadrotorParams
    gains : AttitudeGains

    Returns
    -------
    casadi.Function
        ``(x_meas (12), c = [theta_des, phi_des, psi_des, dw_F]) -> w (4)`` rotor speeds (rpm).
    """
    xm = ca.SX.sym("x_meas", NX)
    c = ca.SX.sym("c", 4)
    d_roll, d_pitch = _roll_pitch(gains, xm, c[0], c[1])
    d_yaw = gains.kp[2] * _wrap(c[2] - xm[8]) - gains.kd[2] * xm[11]        # (6.12c)
    w = _rotor_speeds(params, ca.vertcat(c[3], d_roll, d_pitch, d_yaw))     # (6.11)
    return ca.Function("attitude_pd", [xm, c], [w], ["x_meas", "c"], ["w"])


def ardrone_onboard_controller(params: QuadrotorParams, gains: OnboardGains) -> ca.Function:
    """Modelled Ar.Drone onboard loop (6.3.2).

    Attitude PD as (6.12) on the clipped angle commands; vertical speed
    ``z''_des = k_vz (z'_des - z')`` turned into ``dw_F`` by (6.14c); yaw rate
    ``dw_psi = (k_r / b_psi)(psi'_des - w_z)``.

    Parameters
    ----------
    params : QuadrotorParams
    gains : OnboardGains

    Returns
    -------
    casadi.Function
        ``(x_meas (12), c = [theta_des, phi_des, -z'_des, psi'_des]) -> w (4)`` rotor speeds (rpm).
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
    """Hummingbird position PD (6.13)-(6.15).

    Parameters
    ----------
    params : QuadrotorParams
    gains : PositionGains

    Returns
    -------
    casadi.Function
        ``(r (3), v (3), psi, psi_dot, r_T (3), v_T (3), a_T (3), psi_T, psi_dot_T) -> c = [theta_des,
        phi_des, psi_des, dw_F]``; ``psi`` and ``psi_dot`` are unused (yaw is held by the onboard loop with
        ``psi_des = psi_T``).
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

    Parameters
    ----------
    params : QuadrotorParams
    gains : PositionGains

    Returns
    -------
    casadi.Function
        The inputs of :func:`position_controller` -> ``c = [theta_des, phi_des, -z'_des, psi'_des]``.
    """
    syms, names = _position_symbols()
    r, vel, psi, psid, rT, vT, aT, psiT, psidT = syms
    theta_des, phi_des, _ = _desired_tilt(params, gains, r, vel, rT, vT, aT, psiT)
    zdot_des = gains.kp[2] * (rT[2] - r[2]) + gains.kd[2] * (vT[2] - vel[2])     # (6.27), corrected sign
    psidot_des = gains.kp_yaw * _wrap(psiT - psi) + gains.kd_yaw * (psidT - psid)  # (6.28)
    c = ca.vertcat(theta_des, phi_des, -zdot_des, psidot_des)
    return ca.Function("ardrone_position_pd", syms, [c], names, ["c"])


# ============================================================================ vehicles

@dataclass
class Vehicle:
    """A quadrotor with its control stack.

    kind : ``'hummingbird'`` (PC-side position PD -> onboard attitude PD, rotor telemetry, Luenberger
    observer available) or ``'ardrone'`` (PC-side (6.27)-(6.28) -> modelled onboard loop).
    Ts : outer sample time (s); inner_dt : inner step (s), ``Ts / inner_dt`` must be an integer.
    velocity_estimator : default estimator for :func:`~twostage.quadrotor.flight.simulate_flight` (``'observer'``, ``'fir'``,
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
        check_velocity_estimator(self.velocity_estimator, self)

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


def check_velocity_estimator(name: str, vehicle: Vehicle) -> str:
    """``name`` if it is a velocity estimator ``vehicle`` can use, else a :class:`~twostage.ConfigError`.

    Parameters
    ----------
    name : str
        ``'observer'`` (needs rotor-speed telemetry), ``'fir'``, ``'difference'`` or ``'truth'``.
    vehicle : Vehicle

    Returns
    -------
    str
        ``name``.
    """
    if name not in ("observer", "fir", "difference", "truth"):
        raise ConfigError(f"velocity_estimator: must be 'observer', 'fir', 'difference' or 'truth', got {name!r}")
    if name == "observer" and not vehicle.has_rotor_telemetry:
        raise ConfigError("velocity_estimator: 'observer' needs rotor-speed telemetry (Hummingbird-type vehicle)")
    return name


def hummingbird(params: QuadrotorParams | None = None, *, attitude_gains: AttitudeGains | None = None,
                position_gains: PositionGains | None = None, Ts: float = 0.02, inner_dt: float = 1e-3,
                velocity_estimator: str = "observer") -> Vehicle:
    """AscTec Hummingbird with the gains of the module docstring.

    Parameters
    ----------
    params : QuadrotorParams, optional
        Default :func:`~twostage.quadrotor.models.hummingbird_params`.
    attitude_gains, position_gains : optional
        Default: attitude poles at 25, 25, 8 rad/s (damping 0.9); position ``k_p = (4, 4, 9)``,
        ``k_d = (3.6, 3.6, 5.4)``.
    Ts, inner_dt : float
        Outer sample time and inner step (s).
    velocity_estimator : str
        Default estimator of the flights (``'observer'``).

    Returns
    -------
    Vehicle
    """
    params = hummingbird_params() if params is None else params
    att = AttitudeGains.from_bandwidth(params) if attitude_gains is None else attitude_gains
    pos = PositionGains(kp=(4.0, 4.0, 9.0), kd=(3.6, 3.6, 5.4)) if position_gains is None else position_gains
    return Vehicle("hummingbird", params, pos, attitude_gains=att, Ts=Ts, inner_dt=inner_dt,
                   velocity_estimator=velocity_estimator)


def ardrone(params: QuadrotorParams | None = None, *, onboard_gains: OnboardGains | None = None,
            position_gains: PositionGains | None = None, Ts: float = 0.02, inner_dt: float = 1e-3,
            velocity_estimator: str = "fir") -> Vehicle:
    """Parrot Ar.Drone with the modelled onboard loop and (6.27)-(6.28).

    Parameters
    ----------
    params : QuadrotorParams, optional
        Default :func:`~twostage.quadrotor.models.ardrone_params`.
    onboard_gains, position_gains : optional
        Default: onboard attitude poles at 20 rad/s (damping 0.9); position ``k_p = (4, 4, 2)``,
        ``k_d = (3.2, 3.2, 0.2)``.
    Ts, inner_dt : float
        Outer sample time and inner step (s).
    velocity_estimator : str
        Default estimator of the flights (``'fir'``, (6.32)).

    Returns
    -------
    Vehicle
    """
    params = ardrone_params() if params is None else params
    onb = OnboardGains(AttitudeGains.from_bandwidth(params, wn=(20.0, 20.0, 8.0))) if onboard_gains is None \
        else onboard_gains
    pos = PositionGains(kp=(4.0, 4.0, 2.0), kd=(3.2, 3.2, 0.2), max_tilt=onb.max_tilt) \
        if position_gains is None else position_gains
    return Vehicle("ardrone", params, pos, onboard_gains=onb, Ts=Ts, inner_dt=inner_dt,
                   velocity_estimator=velocity_estimator)
