"""The multi-rate closed-loop flight simulator of Chapter 6: sensors, references, :func:`simulate_flight`.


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
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from twostage import values as v
from twostage.errors import ConfigError
from twostage.quadrotor.controllers import Vehicle, check_velocity_estimator
from twostage.quadrotor.models import NX, hover_rotor_speed, hover_state
from twostage.quadrotor.observer import THESIS_FIR_TAPS, PacketLoss

__all__ = [
    "SensorNoise",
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


# ============================================================================ sensors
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
    """A constant set-point.

    Parameters
    ----------
    position : array_like
        (3,) set-point ``r_T`` (m; z down).
    duration, Ts : float
        Length and sample time (s): ``round(duration / Ts)`` samples (at least one).
    yaw : float
        Held yaw (rad).

    Returns
    -------
    Reference
    """
    K = int(round(v.positive_scalar(duration, "duration") / v.positive_scalar(Ts, "Ts")))
    p = v.vector(position, "position", 3)
    return Reference(Ts, np.tile(p, (max(K, 1), 1)), yaw=np.full(max(K, 1), float(yaw)))


def trajectory_reference(position: Callable, duration: float, Ts: float = 0.02, *,
                         velocity: Callable | None = None, acceleration: Callable | None = None,
                         yaw: Callable | float = 0.0) -> Reference:
    """A reference from functions of time.

    Parameters
    ----------
    position : callable
        ``t (K,) -> (K, 3)``.
    duration, Ts : float
        Length and sample time (s).
    velocity, acceleration : callable, optional
        ``t -> (K, 3)``; missing derivatives by ``np.gradient``.
    yaw : callable or float
        ``t -> (K,)`` or a constant.

    Returns
    -------
    Reference
    """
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

    Parameters
    ----------
    duration, Ts : float
        Length and sample time (s).

    Returns
    -------
    Reference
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
    est = check_velocity_estimator(vehicle.velocity_estimator if velocity_estimator is None else velocity_estimator,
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
    """Data of Fig. 6.6.

    Parameters
    ----------
    log : FlightLog

    Returns
    -------
    dict
        ``t`` (K,), ``true``, ``difference``, ``fir``, ``observer`` (if logged) (K, 3), ``lost`` the
        Optitrack loss flags (K,), and ``max_error_<estimate>`` the max-abs error per axis (3,).
    """
    out = {"t": log.t[:-1], "true": log.true_velocity, "lost": log.lost["optitrack"]}
    for key in ("difference", "fir", "observer"):
        if key in log.velocity:
            out[key] = log.velocity[key]
            out[f"max_error_{key}"] = np.max(np.abs(log.velocity[key] - log.true_velocity), axis=0)
    return out


def attitude_traces(log: FlightLog) -> dict:
    """Data of Fig. 6.5 (B)(C) at the inner rate.

    Parameters
    ----------
    log : FlightLog

    Returns
    -------
    dict
        ``t`` (K n,), ``theta``, ``phi`` (true angles at the end of each inner step), ``theta_des``,
        ``phi_des`` (the commands in force), each (K n,).
    """
    n = log.rotor.shape[0] // log.applied_commands.shape[0]
    return {"t": log.t_inner[1:], "theta": log.x_inner[1:, 6], "phi": log.x_inner[1:, 7],
            "theta_des": np.repeat(log.applied_commands[:, 0], n),
            "phi_des": np.repeat(log.applied_commands[:, 1], n)}


def packet_loss_traces(log: FlightLog, rotor: int = 0) -> dict:
    """Data of Fig. 6.4.

    Parameters
    ----------
    log : FlightLog
    rotor : int
        Rotor index (0..3).

    Returns
    -------
    dict
        ``t`` (K,), ``received`` the received (held) rotor speed (rpm), ``true`` the true one at ``t_k``,
        and ``lost_<link>`` the loss flags of every link (1 = lost).
    """
    n = log.rotor.shape[0] // log.applied_commands.shape[0]
    return {"t": log.t[:-1], "received": log.received_rotor[:, rotor], "true": log.rotor[::n, rotor],
            **{f"lost_{c}": f.astype(int) for c, f in log.lost.items()}}


def tracking_errors(log: FlightLog, t_from: float = 0.0) -> dict:
    """Position and yaw tracking errors.

    Parameters
    ----------
    log : FlightLog
    t_from : float
        Errors from this time on (s).

    Returns
    -------
    dict
        ``error`` (K', 3) ``r_T - r``, its ``max_abs`` (3,) and ``rms`` (3,), and ``max_abs_yaw`` (rad).
    """
    sel = log.t[:-1] >= t_from - 1e-12
    E = log.position_error[sel]
    yaw_err = np.arctan2(np.sin(log.reference.yaw[sel] - log.x[:-1, 8][sel]),
                         np.cos(log.reference.yaw[sel] - log.x[:-1, 8][sel]))
    return {"max_abs": np.max(np.abs(E), axis=0), "rms": np.sqrt(np.mean(E ** 2, axis=0)), "error": E,
            "max_abs_yaw": float(np.max(np.abs(yaw_err)))}
