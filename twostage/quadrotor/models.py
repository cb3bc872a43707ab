"""Quadrotor rigid-body models of Chapter 6: Newton-Euler equations (6.1)-(6.7), rotors (6.5).

Frames, angles and signs (as in Section 6.2.1)
-----------------------------------------------
* World frame ``W``: ``z`` points **down** (NED-like); body frame ``B``: ``x_B`` forward, ``z_B`` down.
* Euler angles (thesis names): ``theta`` = **roll** (about ``x_B``), ``phi`` = **pitch** (about
  ``y_B``), ``psi`` = yaw, with ``W R_B = R_z(psi) R_y(phi) R_x(theta)`` (6.2).
* Each rotor pushes along ``-z_B`` with ``F_i = k_F w_i^2`` and produces the reaction torque
  ``M_i = k_M w_i^2`` (6.5); ``w_i`` in **rpm** (the units of ``k_F``, ``k_M`` in 6.2.2).
* Consequences at yaw 0 and small angles (used everywhere downstream): ``x'' = -g phi`` and
  ``y'' = +g theta`` (6.16a-b): a positive pitch (nose up) accelerates towards ``-x``, a positive roll
  (right side down) towards ``+y``.  Hence ``b_x < 0`` and ``b_y > 0`` in (6.40)/(6.42).

State and input layout
----------------------
``x = [r (3), r' (3), eta (3), omega (3)]`` (12,) with ``r = (x, y, z)`` in ``W``, ``eta = (theta, phi,
psi)`` and the body rates ``omega = (w_x, w_y, w_z)`` of (6.3).  This is the ordering that the matrices
(6.19)-(6.22) actually use (positions, velocities, angles, angle rates); the list (6.17) prints the
blocks in another order that is inconsistent with (6.19)-(6.22).  At hover ``eta' = omega`` to first
order, so the Jacobian of this model at hover *is* the linear model (6.18).

Input: the four rotor speeds ``w`` (4,) in rpm (the Simulink model of 6.2.2); :func:`dynamics_squared`
takes ``u = w**2`` (rpm^2), the input of (6.18).  Optionally a world-frame disturbance force ``d`` (3,)
in N is appended to the input (``disturbance=True``).

Rotor geometry (unit arm vectors ``e_i`` in the ``x_B``-``y_B`` plane, arm length ``l``)
* ``'+'`` (Hummingbird, (6.4)): rotor 1 front ``(1, 0)``, 2 rear ``(-1, 0)``, 3 left ``(0, -1)``,
  4 right ``(0, 1)``.  Then ``M = [l(F3 - F4), l(F1 - F2), -M1 - M2 + M3 + M4]`` exactly as (6.4).
* ``'x'`` (Ar.Drone, 6.3.1): the arms turned by 45 deg, rotor 1 front-right ``(1, 1)/sqrt2``, 2
  rear-left, 3 front-left ``(1, -1)/sqrt2``, 4 rear-right; diagonal pairs (1, 2) and (3, 4) spin the
  same way, as in the ``'+'`` frame, so the yaw torque keeps the signs of (6.4).
  A thrust ``F`` at ``l e_i`` gives the body torque ``l F (-e_i,y, e_i,x, 0)``.

The yaw sign: (6.7f) and (6.16f) give ``w_z' = k_M(-w1^2 - w2^2 + w3^2 + w4^2)/J_z``; (6.10c) and the last
row of ``B`` in (6.19) print the opposite sign.  The model follows (6.4)/(6.7f) (the yaw column of the
mixer (6.11) is only stabilising with this sign).

Parameters (see :func:`hummingbird_params`, :func:`ardrone_params`)
-------------------------------------------------------------------
Hummingbird, 6.2.2: ``m = 0.668 kg``, ``J = diag(0.0039, 0.0039, 0.0049) kg m^2``,
``k_F = 6.11e-8 N/rpm^2``.  The thesis prints ``k_M = 1.5 x N m/rpm^2`` (exponent lost) and never gives
``l``.  Chosen: ``k_M = 1.5e-9 N m/rpm^2`` and ``l = 0.175 m``, the values that go with
``k_F = 6.11e-8 N/rpm^2`` in the GRASP model of the AscTec Hummingbird (N. Michael, D. Mellinger,
Q. Lindsey, V. Kumar, "The GRASP multiple micro-UAV testbed", IEEE Robotics & Automation Magazine
17(3), 2010, and the public course/simulator models derived from it, which list ``k_F = 6.11e-8``,
``k_M = 1.5e-9``, ``L = 0.175 m`` together).  Plausibility: ``k_M/k_F = 0.0245 m`` is typical of
8-inch propellers, and ``l`` plus a propeller radius (~0.1 m) gives the Hummingbird's roughly 0.55 m
span.  Hover speed (6.9): ``w_h = sqrt(m g / (4 k_F)) = 5178 rpm``.  Rotor speed limits
1075..8600 rpm (approximately the AscTec motor range), used by the attitude controller's saturation.

The thesis's model has no aerodynamic drag; :class:`QuadrotorParams` has an optional linear
rotor-drag term ``-m R diag(c) R^T r'`` (``c`` in 1/s, body frame), zero for the Hummingbird and
``(0.35, 0.35, 0)`` for the Ar.Drone (see :func:`ardrone_params`).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from twostage import values as v
from twostage.errors import ConfigError

__all__ = [
    "GRAVITY",
    "NX",
    "POS",
    "VEL",
    "ATT",
    "RATE",
    "QuadrotorParams",
    "hummingbird_params",
    "ardrone_params",
    "rotor_arms",
    "allocation_matrix",
    "rotation_matrix",
    "euler_rate_matrix",
    "dynamics",
    "dynamics_squared",
    "hover_rotor_speed",
    "hover_state",
    "hover_linearization",
]

GRAVITY = 9.81
"""Gravitational acceleration (m/s^2)."""

NX = 12
"""State dimension."""
POS, VEL, ATT, RATE = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
"""Index blocks of the state: position, velocity (world frame), Euler angles (theta, phi, psi), body rates."""

_S2 = 1.0 / np.sqrt(2.0)
_ARMS = {
    "+": np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, -1.0], [0.0, 1.0]]),
    "x": np.array([[_S2, _S2], [-_S2, -_S2], [_S2, -_S2], [-_S2, _S2]]),
}
_YAW_SIGNS = np.array([-1.0, -1.0, 1.0, 1.0])        # M_z = sum_i s_i k_M w_i^2, (6.4)


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters of a quadrotor (SI units, rotor speeds in rpm).

    Attributes
    ----------
    mass : kg.
    inertia : (3,) principal moments ``(J_x, J_y, J_z)`` in kg m^2 (6.4).
    k_F : thrust coefficient, N/rpm^2 (6.5).
    k_M : torque coefficient, N m/rpm^2 (6.5).
    arm_length : ``l`` in m (6.4).
    configuration : ``'+'`` or ``'x'`` (see the module docstring).
    rotor_min, rotor_max : rotor speed limits in rpm (used by the controllers' saturation).
    drag : (3,) linear rotor-drag coefficients (1/s) along ``x_B, y_B, z_B``; not in (6.7) (default 0).
    gravity : m/s^2.
    name : label.
    """

    mass: float
    inertia: np.ndarray
    k_F: float
    k_M: float
    arm_length: float
    configuration: str = "+"
    rotor_min: float = 0.0
    rotor_max: float = np.inf
    drag: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gravity: float = GRAVITY
    name: str = "quadrotor"

    def __post_init__(self) -> None:
        for key in ("mass", "k_F", "k_M", "arm_length", "gravity"):
            object.__setattr__(self, key, v.positive_scalar(getattr(self, key), key))
        J = v.vector(self.inertia, "inertia", 3)
        if np.any(J <= 0):
            raise ConfigError("inertia: moments of inertia must be positive")
        drag = v.vector(self.drag, "drag", 3)
        if np.any(drag < 0):
            raise ConfigError("drag: coefficients must be non-negative")
        if self.configuration not in _ARMS:
            raise ConfigError(f"configuration: must be '+' or 'x', got {self.configuration!r}")
        lo, hi = float(self.rotor_min), float(self.rotor_max)
        if not (0.0 <= lo < hi):
            raise ConfigError(f"rotor_min, rotor_max: need 0 <= rotor_min < rotor_max, got {lo}, {hi}")
        object.__setattr__(self, "inertia", J)
        object.__setattr__(self, "drag", drag)
        object.__setattr__(self, "rotor_min", lo)
        object.__setattr__(self, "rotor_max", hi)

    def with_(self, **changes) -> "QuadrotorParams":
        """A copy with some fields changed (e.g. ``params.with_(mass=0.7)``)."""
        return replace(self, **changes)

    @property
    def hover_speed(self) -> float:
        """``w_h`` of (6.9) in rpm."""
        return hover_rotor_speed(self)


def hummingbird_params() -> QuadrotorParams:
    """AscTec Hummingbird, '+' configuration (6.2.2; ``k_M`` and ``l`` chosen, see the module docstring)."""
    return QuadrotorParams(mass=0.668, inertia=np.array([0.0039, 0.0039, 0.0049]), k_F=6.11e-8,
                           k_M=1.5e-9, arm_length=0.175, configuration="+", rotor_min=1075.0,
                           rotor_max=8600.0, name="AscTec Hummingbird")


def ardrone_params() -> QuadrotorParams:
    """Parrot Ar.Drone 2.0, 'x' configuration (6.3.1).  The thesis gives no numbers; assumed values:

    * ``m = 0.42 kg`` (Ar.Drone 2.0 with the indoor hull, manufacturer's figure);
    * ``J = diag(2.2e-3, 2.9e-3, 4.8e-3) kg m^2`` and ``l = 0.178 m`` (order of magnitude of published
      Ar.Drone models; only the *closed* onboard attitude loop matters downstream);
    * ``k_F = 9.5e-8 N/rpm^2`` (hover at about 3290 rpm), ``k_M = 2.3e-9 N m/rpm^2`` (the Hummingbird's
      ``k_M/k_F`` ratio), rotor limits 1000..5500 rpm (thrust/weight about 2.8);
    * rotor drag ``c = (0.35, 0.35, 0) 1/s`` in the body frame, chosen so that the velocity pole of the
      horizontal dynamics is the ``a_x = -0.35``, ``a_y = -0.34`` the thesis identified (6.42).
    """
    return QuadrotorParams(mass=0.42, inertia=np.array([2.2e-3, 2.9e-3, 4.8e-3]), k_F=9.5e-8,
                           k_M=2.3e-9, arm_length=0.178, configuration="x", rotor_min=1000.0,
                           rotor_max=5500.0, drag=np.array([0.35, 0.35, 0.0]), name="Parrot Ar.Drone 2.0")


# ---------------------------------------------------------------------------- geometry
def rotor_arms(configuration: str) -> np.ndarray:
    """Unit arm directions ``e_i`` in the ``x_B``-``y_B`` plane.

    Parameters
    ----------
    configuration : {'+', 'x'}

    Returns
    -------
    ndarray
        (4, 2), one row per rotor.
    """
    if configuration not in _ARMS:
        raise ConfigError(f"configuration: must be '+' or 'x', got {configuration!r}")
    return _ARMS[configuration].copy()


def allocation_matrix(params: QuadrotorParams) -> np.ndarray:
    """``Gamma`` with ``[sum F_i, M_x, M_y, M_z] = Gamma u``, ``u = w**2`` ((6.4)-(6.5)).

    For ``'+'``: rows ``k_F [1 1 1 1]``, ``l k_F [0 0 1 -1]``, ``l k_F [1 -1 0 0]``, ``k_M [-1 -1 1 1]``.

    Parameters
    ----------
    params : QuadrotorParams

    Returns
    -------
    ndarray
        (4, 4).
    """
    E = rotor_arms(params.configuration)
    l, kF = params.arm_length, params.k_F
    return np.vstack([kF * np.ones(4), -l * kF * E[:, 1], l * kF * E[:, 0], params.k_M * _YAW_SIGNS])


def rotation_matrix(eta):
    """``W R_B = R_z(psi) R_y(phi) R_x(theta)`` (6.2).

    Parameters
    ----------
    eta : array_like or casadi.SX/MX
        ``(theta, phi, psi)`` (roll, pitch, yaw).

    Returns
    -------
    ndarray or casadi expression
        (3, 3), of the type of ``eta``.
    """
    th, ph, ps = eta[0], eta[1], eta[2]
    ct, st, cp, sp, cs, ss = ca.cos(th), ca.sin(th), ca.cos(ph), ca.sin(ph), ca.cos(ps), ca.sin(ps)
    R = ca.vertcat(
        ca.horzcat(cs * cp, cs * sp * st - ss * ct, cs * sp * ct + ss * st),
        ca.horzcat(ss * cp, ss * sp * st + cs * ct, ss * sp * ct - cs * st),
        ca.horzcat(-sp, cp * st, cp * ct),
    )
    return np.array(ca.DM(R)) if isinstance(eta, np.ndarray) else R


def euler_rate_matrix(eta):
    """``W(eta)`` of (6.6): ``(theta', phi', psi') = W(eta) omega`` (singular at ``phi = +-pi/2``).

    Parameters
    ----------
    eta : array_like or casadi.SX/MX
        ``(theta, phi, psi)``.

    Returns
    -------
    ndarray or casadi expression
        (3, 3), of the type of ``eta``.
    """
    th, ph = eta[0], eta[1]
    ct, st, cp, tp = ca.cos(th), ca.sin(th), ca.cos(ph), ca.tan(ph)
    Wm = ca.vertcat(
        ca.horzcat(1, st * tp, ct * tp),
        ca.horzcat(0, ct, -st),
        ca.horzcat(0, st / cp, ct / cp),
    )
    return np.array(ca.DM(Wm)) if isinstance(eta, np.ndarray) else Wm


def _rhs(params: QuadrotorParams, x, u_sq, d):
    """``x'`` of (6.7) (full Euler equation (6.3), optional drag and disturbance force ``d``)."""
    m, g = params.mass, params.gravity
    J = params.inertia
    Gam = ca.DM(allocation_matrix(params))
    wrench = ca.mtimes(Gam, u_sq)                   # [T, Mx, My, Mz]
    T, M = wrench[0], wrench[1:4]
    vel, eta, om = x[3:6], x[6:9], x[9:12]
    R = rotation_matrix(eta)
    acc = ca.vertcat(0, 0, g) - ca.mtimes(R, ca.vertcat(0, 0, T)) / m                     # (6.1)
    if np.any(params.drag > 0):
        acc = acc - ca.mtimes(R, ca.mtimes(ca.diag(ca.DM(params.drag)), ca.mtimes(R.T, vel)))
    if d is not None:
        acc = acc + d / m
    Jom = ca.vertcat(J[0] * om[0], J[1] * om[1], J[2] * om[2])
    om_dot = (M - ca.cross(om, Jom)) / ca.DM(J)                                            # (6.3)
    eta_dot = ca.mtimes(euler_rate_matrix(eta), om)                                        # (6.6)
    return ca.vertcat(vel, acc, eta_dot, om_dot)


def dynamics(params: QuadrotorParams, *, disturbance: bool = False) -> ca.Function:
    """The rigid-body dynamics (6.7).

    Parameters
    ----------
    params : QuadrotorParams
    disturbance : bool
        Add a world-frame force input ``d`` (3,) in N.

    Returns
    -------
    casadi.Function
        ``f(x (12,), w) -> x'`` with rotor speeds ``w`` (4,) in rpm, or ``[w (4), d (3)]`` (7,) with
        ``disturbance=True``.
    """
    x = ca.SX.sym("x", NX)
    nu = 7 if disturbance else 4
    u = ca.SX.sym("u", nu)
    w = u[0:4]
    rhs = _rhs(params, x, w ** 2, u[4:7] if disturbance else None)
    return ca.Function("quad_ode", [x, u], [rhs], ["x", "u"], ["xdot"])


def dynamics_squared(params: QuadrotorParams) -> ca.Function:
    """The dynamics (6.7) with the squared rotor speeds as input (the input of (6.18)).

    Parameters
    ----------
    params : QuadrotorParams

    Returns
    -------
    casadi.Function
        ``f(x (12,), u (4,)) -> x'``, ``u = w**2`` in rpm^2.
    """
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", 4)
    return ca.Function("quad_ode_sq", [x, u], [_rhs(params, x, u, None)], ["x", "u"], ["xdot"])


# ---------------------------------------------------------------------------- hover
def hover_rotor_speed(params: QuadrotorParams) -> float:
    """``w_h = sqrt(m g / (4 k_F))`` (6.9), from the hover thrust ``F_h = m g / 4`` (6.8).

    Parameters
    ----------
    params : QuadrotorParams

    Returns
    -------
    float
        rpm.
    """
    return float(np.sqrt(params.mass * params.gravity / (4.0 * params.k_F)))


def hover_state(position=(0.0, 0.0, 0.0), yaw: float = 0.0) -> np.ndarray:
    """Hover state: zero velocity, level, no rotation.

    Parameters
    ----------
    position : sequence of float
        (3,) position (m; z down).
    yaw : float
        (rad).

    Returns
    -------
    ndarray
        (12,).
    """
    x = np.zeros(NX)
    x[POS] = v.vector(position, "position", 3)
    x[8] = float(yaw)
    return x


def hover_linearization(params: QuadrotorParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, gbar)`` of ``s' = A s + B u + gbar`` (6.18)-(6.20) at hover, yaw 0, ``u = w**2``.

    State ordering as in the module docstring (= that of (6.19)-(6.22)).  Closed form of (6.16):
    ``x'' = -g phi``, ``y'' = g theta``, ``z'' = -(k_F/m) sum u_i + g``, ``theta'' = (M_x)/J_x``,
    ``phi'' = M_y/J_y``, ``psi'' = M_z/J_z`` with ``M = Gamma u``.  Differences with the printed (6.19):
    the ``-g``/``g`` entries sit in the columns of ``phi``/``theta`` (printed one column to the right)
    and the yaw row has the sign of (6.16f).  Rotor drag, if any, adds ``-c`` on the horizontal
    velocity diagonal.

    Parameters
    ----------
    params : QuadrotorParams

    Returns
    -------
    (A, B, gbar) : tuple of ndarray
        (12, 12), (12, 4), (12,).
    """
    g, m = params.gravity, params.mass
    A = np.zeros((NX, NX))
    A[0:3, 3:6] = np.eye(3)
    A[6:9, 9:12] = np.eye(3)
    A[3, 7] = -g                      # x'' = -g phi
    A[4, 6] = g                       # y'' = g theta
    A[3:6, 3:6] -= np.diag(params.drag)
    Gam = allocation_matrix(params)
    B = np.zeros((NX, 4))
    B[5] = -Gam[0] / m
    B[9:12] = Gam[1:4] / params.inertia[:, None]
    gbar = np.zeros(NX)
    gbar[5] = g
    return A, B, gbar
