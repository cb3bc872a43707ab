"""Horizontal model, system identification and perturbation sets of Sections 6.4.1, 6.4.4 and 6.4.5.

Horizontal model (6.29)-(6.31), (6.39)-(6.41)
---------------------------------------------
State ``s = (x, y, x', y')`` (6.29), input ``u = (phi_des, theta_des)`` (6.30) - desired **pitch first**,
then roll.  With yaw held near 0 the axes decouple (6.39): ``x'' = a_x x' + b_x phi_des``,
``y'' = a_y y' + b_y theta_des`` (structure (6.40)), i.e. ``x'(s)/phi_des(s) = b_x/(s - a_x)`` (6.41).
Continuous time, position block first (the convention of :mod:`twostage.linear.lti`)::

    A = [[0, 0, 1,   0  ],      B = [[0,   0  ],
         [0, 0, 0,   1  ],           [0,   0  ],
         [0, 0, a_x, 0  ],           [b_x, 0  ],
         [0, 0, 0,   a_y]]           [0,   b_y]]

Signs: ``x'' = -g phi`` and ``y'' = +g theta`` in the models of :mod:`twostage.quadrotor.models` (z down,
theta = roll, phi = pitch), so ``b_x < 0 < b_y`` - as in the thesis's values (6.42)
``a_x = -0.35, a_y = -0.34, b_x = -4.87, b_y = 5.01`` (the default preset,
:meth:`HorizontalModel.thesis`; (6.42) prints "a_y - 0.34" for ``a_y = -0.34``).

Identification (6.39)-(6.42)
----------------------------
:func:`identify_horizontal_model` fits ``(a_x, b_x)`` and ``(a_y, b_y)`` by least squares on logged
samples ``s_k`` (K+1, 4), ``u_k`` (K, 2) with the exact zero-order-hold discretization of (6.40):

* ``method="one_step"`` - minimises the one-step residuals (6.33) ``w_k = s_{k+1} - A^D s_k - B^D u_k``
  (velocity rows, and position rows scaled by ``1/Ts``); started from the linear LS fit of
  ``v_{k+1} = alpha v_k + beta u_k`` (``alpha = e^{a Ts}``, ``beta = b (alpha - 1)/a``).  Consistent when
  the states are measured exactly and the perturbation is additive (5.6) - the thesis's model.
* ``method="output_error"`` - minimises the error of ``horizon``-step open-loop predictions of the
  measured **positions** from the inputs, the initial position and velocity of each segment being fitted
  as well (variable projection).  It needs no velocity measurement, so it is insensitive to position
  noise and to the delay of the FIR velocity (6.32): this is the default for flight data, and it fits
  what the inner stage needs (open-loop prediction over ``N - Ns`` steps).

:func:`identification_flight` produces such data from the nonlinear truth model (Ar.Drone with its
onboard loop, hover plus random tilt-command steps), :func:`flight_data_from_log` turns any
:class:`~twostage.quadrotor.flight.FlightLog` into :class:`FlightData` (measured positions, FIR
velocities, applied tilt commands), and :func:`planner_model_from_truth` chains flight, identification
and the perturbation set: it returns the model ``(A, B)`` (continuous time) and ``W`` the planner uses.

Perturbation sets (6.33)-(6.37), Fig. 6.10
------------------------------------------
* :func:`one_step_residuals` - (6.33).
* :func:`perturbation_set` - ``W = convh{w_1, ..., w_Nc}`` (6.34), a 4-D :class:`~twostage.sets.Polytope`.
  Chapter 5 assumes ``0 in W`` (after (5.7)).  The hull of least-squares residuals almost always
  contains the origin; ``origin="include"`` (default) takes ``convh{0, w_1, ..., w_Nc}`` (identical when
  0 is already inside, the smallest convex superset otherwise), ``"require"`` raises
  :class:`~twostage.ConfigError` if 0 is outside, ``"ignore"`` returns the plain hull.  The result says
  whether the origin was inside.  :func:`perturbation_box` gives the bounding box (a superset with 16
  vertices, handy for the lifted constraints of :mod:`twostage.denied`).
* :func:`approximate_position_set` - the iteration (6.35) as it must read to bound the exact set
  ``W^i = (+)_{h=0}^{H-1} (A^D)^h W`` of (5.15) (``H = N - Ns`` steps): with ``P_1 = pW``, ``V_1 = vW``
  (the position and velocity projections of ``W``) and
  ``P_{h+1} = A_1 P_h (+) A_2 V_h (+) pW``, ``V_{h+1} = A_3 P_h (+) A_4 V_h (+) vW`` (partition (6.36)),
  the product ``P_h x V_h`` contains ``W^i`` with ``h`` terms, so ``P_H`` contains its position
  projection (induction: ``A (P x V) (+) W`` lies in the product of the right-hand sides).  The printed
  (6.35) adds ``B^D_1 u_k`` / ``B^D_2 u_k`` instead of ``pW``/``vW`` and never adds a new perturbation;
  a set of perturbations cannot depend on the nominal input (that part is ``s_N`` in (P9)), so
  ``B^D u_k`` is read as the per-step perturbation.  The thesis's ``pW_bar_N`` with ``Ns = 0``
  (Fig. 6.10, 6.4.7) corresponds to ``horizon = N`` here.
* :func:`propagated_position_sets` - the data of Fig. 6.10: approximate and exact (by
  :func:`twostage.sets.propagated_inner_set`) position sets and their areas for several horizons.

For the denied-area planner
---------------------------
::

    from twostage.quadrotor import sysid
    preset = sysid.HorizontalModel.thesis()            # (6.42); preset.A, preset.B (continuous)
    pm = sysid.planner_model_from_truth(seed=0)         # 60 s flight of the nonlinear Ar.Drone, ~1 s
    pm.model.A, pm.model.B, pm.model.delay_steps        # identified (6.31), input delay (samples)
    pm.Ad, pm.Bd, pm.Ts                                 # ZOH at 50 Hz
    pm.W.W                                              # W (6.34), 4-D Polytope containing 0
    sysid.perturbation_box(pm.W.residuals)              # its bounding box (16 vertices)
    sysid.approximate_position_set(pm.Ad, pm.W, 25)     # pW_bar for N - Ns = 25, (6.35)

The velocities in the logged states are the FIR estimates (6.32) of the measured positions, as in
6.4.1, so the velocity part of ``W`` mostly reflects the estimation noise (about 0.013 m/s RMS per
step with 0.3 mm position noise); pass ``velocity="truth"`` for the process perturbation alone.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from twostage import values as v
from twostage.errors import ConfigError
from twostage.linear import LTISystem, discretize_zoh
from twostage.sets import Polytope, polygon_minkowski_sum, propagated_inner_set
from twostage.quadrotor.controllers import ardrone
from twostage.quadrotor.flight import Reference, hover_reference, simulate_flight
from twostage.quadrotor.observer import THESIS_FIR_TAPS, fir_velocity          # (6.32), re-exported for 6.4.1

__all__ = [
    "THESIS_PARAMETERS",
    "THESIS_FIR_TAPS",
    "fir_velocity",
    "HorizontalModel",
    "FlightData",
    "Identification",
    "PerturbationSet",
    "PlannerModel",
    "axis_discretization",
    "one_step_residuals",
    "identify_horizontal_model",
    "synthetic_flight_data",
    "flight_data_from_log",
    "identification_reference",
    "identification_flight",
    "perturbation_set",
    "perturbation_box",
    "approximate_position_set",
    "propagated_position_sets",
    "planner_model_from_truth",
]

THESIS_PARAMETERS = {"a_x": -0.35, "a_y": -0.34, "b_x": -4.87, "b_y": 5.01}
"""The identified values (6.42)."""

_AXES = ((0, 2, 0), (1, 3, 1))       # (position index, velocity index, input index) for x and y


@dataclass(frozen=True)
class HorizontalModel:
    """The decoupled horizontal model (6.39)-(6.40); see the module docstring for ``A``, ``B``.

    The defaults are the thesis's values (6.42) (``HorizontalModel() == HorizontalModel.thesis()``).
    ``delay_steps`` (not in (6.40)): input delay in samples, ``s_{k+1} = A^D s_k + B^D u_{k-d}``; it is
    only used by :func:`one_step_residuals` / the identification; ``A``, ``B`` never contain it.
    """

    a_x: float = THESIS_PARAMETERS["a_x"]
    a_y: float = THESIS_PARAMETERS["a_y"]
    b_x: float = THESIS_PARAMETERS["b_x"]
    b_y: float = THESIS_PARAMETERS["b_y"]
    delay_steps: int = 0

    def __post_init__(self) -> None:
        for key in ("a_x", "a_y", "b_x", "b_y"):
            val = float(getattr(self, key))
            if not np.isfinite(val):
                raise ConfigError(f"{key}: must be finite")
            object.__setattr__(self, key, val)
        if self.b_x == 0 or self.b_y == 0:
            raise ConfigError("b_x, b_y: must be non-zero (the model must be reachable)")
        d = self.delay_steps
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 0:
            raise ConfigError(f"delay_steps: must be a non-negative integer, got {d!r}")
        object.__setattr__(self, "delay_steps", int(d))

    def with_delay(self, delay_steps: int) -> "HorizontalModel":
        """The same ``(a, b)`` with another input delay."""
        return HorizontalModel(self.a_x, self.a_y, self.b_x, self.b_y, delay_steps)

    @classmethod
    def thesis(cls) -> "HorizontalModel":
        """The preset (6.42): ``a_x = -0.35, a_y = -0.34, b_x = -4.87, b_y = 5.01``."""
        return cls(**THESIS_PARAMETERS)

    @property
    def A(self) -> np.ndarray:
        """(4, 4) continuous-time ``A`` of (6.31)."""
        A = np.zeros((4, 4))
        A[0, 2] = A[1, 3] = 1.0
        A[2, 2], A[3, 3] = self.a_x, self.a_y
        return A

    @property
    def B(self) -> np.ndarray:
        """(4, 2) continuous-time ``B`` of (6.31); columns ``(phi_des, theta_des)``."""
        B = np.zeros((4, 2))
        B[2, 0], B[3, 1] = self.b_x, self.b_y
        return B

    @property
    def parameters(self) -> dict:
        return {"a_x": self.a_x, "a_y": self.a_y, "b_x": self.b_x, "b_y": self.b_y}

    def lti(self) -> LTISystem:
        """As a :class:`twostage.linear.lti.LTISystem` (state ``(x, y, x', y')``, position block first)."""
        return LTISystem(self.A, self.B)

    def discretize(self, Ts: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
        """ZOH ``(A^D, B^D)`` (5.2), shapes (4, 4), (4, 2)."""
        return discretize_zoh(self.A, self.B, v.positive_scalar(Ts, "Ts"))

    def relative_errors(self, other: "HorizontalModel") -> dict:
        """``|p_self - p_other| / |p_other|`` for each parameter."""
        a, b = self.parameters, other.parameters
        return {k: abs(a[k] - b[k]) / abs(b[k]) for k in a}


@dataclass(frozen=True)
class FlightData:
    """Logged horizontal samples: ``states`` (K+1, 4) ``(x, y, x', y')``, ``inputs`` (K, 2)
    ``(phi_des, theta_des)`` applied over ``[k Ts, (k+1) Ts)``, sample time ``Ts``."""

    Ts: float
    states: np.ndarray
    inputs: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "Ts", v.positive_scalar(self.Ts, "Ts"))
        S = v.finite_array(self.states, "states", ndim=2)
        U = v.finite_array(self.inputs, "inputs", ndim=2)
        if S.shape[1] != 4 or U.shape[1] != 2 or S.shape[0] != U.shape[0] + 1:
            raise ConfigError(f"states, inputs: expected (K+1, 4) and (K, 2), got {S.shape}, {U.shape}")
        if U.shape[0] < 4:
            raise ConfigError("inputs: need at least 4 samples")
        object.__setattr__(self, "states", S)
        object.__setattr__(self, "inputs", U)

    @property
    def n_steps(self) -> int:
        return int(self.inputs.shape[0])


@dataclass(frozen=True)
class Identification:
    """Result of :func:`identify_horizontal_model`: the model, the residuals (6.33) under it (K, 4),
    their RMS per component (4,), the method and the optimiser's final cost per axis."""

    model: HorizontalModel
    residuals: np.ndarray
    residual_rms: np.ndarray
    method: str
    cost: tuple[float, float]


@dataclass(frozen=True)
class PerturbationSet:
    """``W`` of (6.34) (4-D :class:`Polytope`), the residuals it was built from (Nc, 4), whether the
    origin was inside their hull, and the ``origin`` option used."""

    W: Polytope
    residuals: np.ndarray
    origin_inside: bool
    origin: str


@dataclass(frozen=True)
class PlannerModel:
    """What the denied-area planner needs: the identified ``model`` (``model.A``, ``model.B`` continuous
    time), ``Ts``, the discrete ``Ad``, ``Bd``, the perturbation set ``W`` (with residuals), and the
    identification data and result it came from."""

    model: HorizontalModel
    Ts: float
    Ad: np.ndarray
    Bd: np.ndarray
    W: PerturbationSet
    identification: Identification
    data: FlightData


# ============================================================================ discretization / residuals
def axis_discretization(a: float, b: float, Ts: float) -> tuple[float, float, float, float]:
    """Exact ZOH of one axis ``p' = v``, ``v' = a v + b u``: ``p+ = p + c1 v + c2 u``, ``v+ = alpha v + beta u``.

    Series expansions are used for ``|a Ts| < 1e-6``.

    Parameters
    ----------
    a, b : float
        Drag (1/s) and input gain of the axis.
    Ts : float
        Sample time (s).

    Returns
    -------
    (alpha, beta, c1, c2) : tuple of float
    """
    x = a * Ts
    if abs(x) < 1e-6:
        e1 = Ts * (1 + x / 2 + x * x / 6)                    # (e^{aT} - 1)/a
        e2 = Ts * Ts * (0.5 + x / 6 + x * x / 24)            # ((e^{aT} - 1)/a - T)/a
    else:
        e1 = np.expm1(x) / a
        e2 = (e1 - Ts) / a
    alpha = float(np.exp(x))
    return alpha, b * e1, e1, b * e2


def _aligned(S: np.ndarray, U: np.ndarray, d: int, d_max: int) -> tuple[np.ndarray, np.ndarray]:
    """States from sample ``d_max`` on and the inputs delayed by ``d`` (``u_{k-d}`` paired with ``s_k``)."""
    K = U.shape[0]
    return S[d_max:], U[d_max - d: K - d]


def one_step_residuals(model: HorizontalModel, data: FlightData) -> np.ndarray:
    """The residuals (6.33) ``w_k = s_{k+1} - (A^D s_k + B^D u_{k-d})`` for ``k = d..K-1``.

    ``d = model.delay_steps`` (0 for the thesis's structure, then exactly (6.33) for ``k = 0..K-1``).

    Parameters
    ----------
    model : HorizontalModel
    data : FlightData

    Returns
    -------
    ndarray
        (K - d, 4).
    """
    Ad, Bd = model.discretize(data.Ts)
    d = model.delay_steps
    if d >= data.n_steps:
        raise ConfigError(f"model.delay_steps: {d} is not shorter than the data ({data.n_steps} steps)")
    S, U = _aligned(data.states, data.inputs, d, d)
    return S[1:] - S[:-1] @ Ad.T - U @ Bd.T


def _ab_from_arx(alpha: float, beta: float, Ts: float) -> tuple[float, float]:
    if not np.isfinite(alpha) or alpha <= 0:
        raise ConfigError(f"data: the velocity fit gives a pole alpha = {alpha:.4g} that is not a ZOH pole "
                          "(data not informative enough?)")
    a = float(np.log(alpha) / Ts)
    _, _, e1, _ = axis_discretization(a, 1.0, Ts)
    return a, float(beta / e1)


def _fit_axis_one_step(p, vel, u, Ts, x0):
    def res(th):
        al, be, c1, c2 = axis_discretization(th[0], th[1], Ts)
        rp = (p[1:] - p[:-1] - c1 * vel[:-1] - c2 * u) / Ts
        rv = vel[1:] - al * vel[:-1] - be * u
        return np.concatenate([rp, rv])
    sol = least_squares(res, x0, method="lm", xtol=1e-12, ftol=1e-12)
    return sol.x, float(sol.cost)


def _fit_axis_output_error(p, u, Ts, horizon, x0):
    K = u.shape[0]
    H = int(horizon)
    nseg = K // H
    if nseg < 2:
        raise ConfigError(f"horizon: need at least two segments of {H} steps, got {K} steps")
    P = p[: nseg * H + 1]
    segs_u = u[: nseg * H].reshape(nseg, H)
    # measured positions at steps 1..H of each segment, relative to the measured start
    idx = np.arange(nseg)[:, None] * H + np.arange(H + 1)[None, :]
    Pm = P[idx]                                              # (nseg, H+1)

    def res(th):
        al, be, c1, c2 = axis_discretization(th[0], th[1], Ts)
        # forced response (zero initial state) and the two free responses, all (nseg, H+1)
        pf = np.zeros((nseg, H + 1))
        vf = np.zeros(nseg)
        for j in range(H):
            pf[:, j + 1] = pf[:, j] + c1 * vf + c2 * segs_u[:, j]
            vf = al * vf + be * segs_u[:, j]
        j = np.arange(H + 1)
        free_v = (np.power(al, j) - 1.0) / (al - 1.0) * c1 if abs(al - 1.0) > 1e-14 else j * Ts
        # least squares for (p0, v0) per segment: Pm - pf = p0 * 1 + v0 * free_v
        G = np.column_stack([np.ones(H + 1), free_v])
        coef, *_ = np.linalg.lstsq(G, (Pm - pf).T, rcond=None)
        r = Pm - pf - (G @ coef).T
        return r.ravel() / Ts
    sol = least_squares(res, x0, method="lm", xtol=1e-12, ftol=1e-12)
    return sol.x, float(sol.cost)


def _fit(S, U, Ts, method, horizon):
    params, costs = [], []
    for ip, iv, iu in _AXES:
        p, vel, u = S[:, ip], S[:, iv], U[:, iu]
        if np.std(u) == 0:
            raise ConfigError(f"inputs: column {iu} is constant, the axis is not identifiable")
        Phi = np.column_stack([vel[:-1], u])
        (alpha, beta), *_ = np.linalg.lstsq(Phi, vel[1:], rcond=None)
        try:
            x0 = np.array(_ab_from_arx(alpha, beta, Ts))
        except ConfigError:
            x0 = np.array([-0.5, beta / Ts])
        if method == "one_step":
            th, cost = _fit_axis_one_step(p, vel, u, Ts, x0)
        else:
            th, cost = _fit_axis_output_error(p, u, Ts, horizon, x0)
        params.append(th)
        costs.append(cost)
    return params, costs


def identify_horizontal_model(data: FlightData, method: str = "output_error", *, horizon: int = 50,
                              delay: int | str = 0, max_delay: int = 10) -> Identification:
    """Least-squares identification of ``(a_x, b_x, a_y, b_y)`` (6.39)-(6.41) from ``data``.

    Both methods start from the linear fit of the velocity recursion (see the module docstring).  A
    closed attitude loop acts like a dead time of ``2 zeta / w_n`` (about 0.09 s for the modelled
    Ar.Drone loop); without the delay the first-order structure compensates with a too small, even
    positive, ``a``.

    Parameters
    ----------
    data : FlightData
    method : {'output_error', 'one_step'}
        Output error over segments of ``horizon`` steps (default), or one-step prediction error.
    horizon : int
        Steps per output-error segment.
    delay : int or 'auto'
        Input delay in samples (``u_{k-d}`` drives ``s_{k+1}``; not part of (6.40)): an integer (default
        0, the thesis's structure) or ``"auto"``: the ``d`` in ``0..max_delay`` with the least cost (all
        candidates fitted on the same samples).
    max_delay : int

    Returns
    -------
    Identification
    """
    if not isinstance(data, FlightData):
        raise ConfigError("data: must be a FlightData")
    if method not in ("one_step", "output_error"):
        raise ConfigError(f"method: must be 'one_step' or 'output_error', got {method!r}")
    Ts = data.Ts
    if delay == "auto":
        max_delay = int(max_delay)
        if not 0 <= max_delay < data.n_steps // 2:
            raise ConfigError(f"max_delay: must be in [0, {data.n_steps // 2}), got {max_delay}")
        candidates = range(max_delay + 1)
        d_max = max_delay
    else:
        if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or not 0 <= delay < data.n_steps // 2:
            raise ConfigError(f"delay: must be 'auto' or an integer in [0, {data.n_steps // 2}), got {delay!r}")
        candidates = [int(delay)]
        d_max = int(delay)
    best = None
    for d in candidates:
        S, U = _aligned(data.states, data.inputs, d, d_max)
        params, costs = _fit(S, U, Ts, method, horizon)
        if best is None or sum(costs) < sum(best[2]):
            best = (d, params, costs)
    d, params, costs = best
    model = HorizontalModel(a_x=params[0][0], b_x=params[0][1], a_y=params[1][0], b_y=params[1][1],
                            delay_steps=d)
    W = one_step_residuals(model, data)
    return Identification(model, W, np.sqrt(np.mean(W ** 2, axis=0)), method, (costs[0], costs[1]))


# ============================================================================ data
def synthetic_flight_data(model: HorizontalModel, n_steps: int, Ts: float = 0.02, *, seed: int = 0,
                          process_noise=(2e-5, 2e-5, 2e-3, 2e-3), measurement_noise: float = 0.0,
                          excitation: float = 0.05, hold: int = 10,
                          feedback=(0.4, 0.4)) -> FlightData:
    """Data from the *known* discrete model (5.6) ``s+ = A^D s + B^D u + w``, for identification tests
    (with ``u_{k-d}`` in place of ``u_k`` if ``model.delay_steps = d > 0``).

    Parameters
    ----------
    model : HorizontalModel
    n_steps : int
    Ts : float
    seed : int
    process_noise : sequence of float
        Standard deviations of the Gaussian ``w`` (4,).
    measurement_noise : float
        White noise on the logged states (m, m/s).
    excitation : float
        Random input steps (rad), held for ``hold`` samples ...
    hold : int
    feedback : sequence of float
        ... added to the stabilising PD feedback ``-(k_p x + k_d x')/b`` scaled by ``feedback`` (so the
        vehicle stays near the origin, like the closed-loop flights).

    Returns
    -------
    FlightData
    """
    n_steps = int(n_steps)
    if n_steps < 4:
        raise ConfigError("n_steps: need at least 4")
    rng = np.random.default_rng(seed)
    Ad, Bd = model.discretize(Ts)
    sig = v.vector(process_noise, "process_noise", 4)
    fb = v.vector(feedback, "feedback", 2)
    b = np.array([model.b_x, model.b_y])
    steps = rng.uniform(-excitation, excitation, size=(n_steps // max(int(hold), 1) + 1, 2))
    exc = np.repeat(steps, max(int(hold), 1), axis=0)[:n_steps]
    S = np.zeros((n_steps + 1, 4))
    U = np.zeros((n_steps, 2))
    for k in range(n_steps):
        s = S[k]
        U[k] = -fb * (1.0 * s[0:2] + 1.5 * s[2:4]) / b + exc[k]
        u_in = U[k - model.delay_steps] if k >= model.delay_steps else np.zeros(2)
        S[k + 1] = Ad @ s + Bd @ u_in + sig * rng.standard_normal(4)
    S_meas = S + measurement_noise * rng.standard_normal(S.shape) if measurement_noise > 0 else S
    return FlightData(Ts, S_meas, U)


def flight_data_from_log(log, *, velocity: str = "fir", position: str = "measured",
                         t_from: float = 0.0) -> FlightData:
    """:class:`FlightData` from a :class:`~twostage.quadrotor.flight.FlightLog`; the inputs are the applied
    tilt commands ``(phi_des, theta_des)``.

    Parameters
    ----------
    log : FlightLog
    velocity : {'fir', 'difference', 'observer', 'truth'}
        The velocity of the states (default FIR (6.32)).
    position : {'measured', 'truth'}
        Positions as received (default) or true.
    t_from : float
        Samples before this time (s) are dropped.

    Returns
    -------
    FlightData
    """
    if position not in ("measured", "truth"):
        raise ConfigError(f"position: must be 'measured' or 'truth', got {position!r}")
    K = log.commands.shape[0]
    P = log.measured_position[:, 0:2] if position == "measured" else log.x[:K, 0:2]
    if velocity == "truth":
        V = log.true_velocity[:, 0:2]
    elif velocity in log.velocity:
        V = log.velocity[velocity][:, 0:2]
    else:
        raise ConfigError(f"velocity: {velocity!r} not in the log (have {sorted(log.velocity)} and 'truth')")
    k0 = int(np.ceil(t_from / log.Ts - 1e-9))
    S = np.column_stack([P, V])[k0:]
    U = log.tilt_commands[k0:K - 1]
    return FlightData(log.Ts, S, U)


def identification_reference(duration: float = 60.0, Ts: float = 0.02, *, seed: int = 0,
                             position=(0.0, 0.0, -1.0), excitation: float = 0.05,
                             hold_range=(0.2, 1.0)):
    """Hover with random tilt-command steps added to both axes: the excitation of :func:`identification_flight`.

    Parameters
    ----------
    duration, Ts : float
    seed : int
    position : sequence of float
        (3,) hover set-point.
    excitation : float
        ``|step| <= excitation`` (rad).
    hold_range : (float, float)
        Each step is held a uniform time in this range (s).

    Returns
    -------
    Reference
    """
    ref = hover_reference(position, duration, Ts)
    rng = np.random.default_rng(seed)
    K = ref.n_steps
    off = np.zeros((K, 2))
    for j in range(2):
        k = 0
        while k < K:
            n = int(round(rng.uniform(*hold_range) / Ts))
            off[k:k + max(n, 1), j] = rng.uniform(-excitation, excitation)
            k += max(n, 1)
    return Reference(Ts, ref.position, yaw=ref.yaw, attitude_offset=off)


def identification_flight(vehicle=None, duration: float = 60.0, *, seed: int = 0, excitation: float = 0.05,
                          **simulate_kwargs):
    """Fly the nonlinear truth model in hover with random tilt-command steps.

    Parameters
    ----------
    vehicle : Vehicle, optional
        Default :func:`~twostage.quadrotor.controllers.ardrone`.
    duration : float
    seed : int
        Seed of the excitation and of the flight.
    excitation : float
        Tilt steps (rad), see :func:`identification_reference`.
    **simulate_kwargs
        Passed to :func:`~twostage.quadrotor.flight.simulate_flight` (noise, packet loss, disturbance).

    Returns
    -------
    FlightLog
    """
    vehicle = ardrone() if vehicle is None else vehicle
    ref = identification_reference(duration, vehicle.Ts, seed=seed, excitation=excitation)
    return simulate_flight(vehicle, ref, seed=seed, **simulate_kwargs)


# ============================================================================ perturbation sets
def perturbation_set(residuals, origin: str = "include") -> PerturbationSet:
    """``W = convh{w_k}`` (6.34) from the residuals.

    Parameters
    ----------
    residuals : array_like
        (Nc, 4).
    origin : str
        How the origin is treated (see the module docstring; ``"include"`` adds it to the hull).

    Returns
    -------
    PerturbationSet
    """
    Wr = v.finite_array(residuals, "residuals", ndim=2)
    if Wr.shape[0] < 1:
        raise ConfigError("residuals: need at least one residual")
    if origin not in ("include", "require", "ignore"):
        raise ConfigError(f"origin: must be 'include', 'require' or 'ignore', got {origin!r}")
    P = Polytope(Wr)
    inside = P.contains_origin(tol=1e-12 * max(1.0, float(np.max(np.abs(Wr)))))
    if not inside:
        if origin == "require":
            raise ConfigError("residuals: the origin is not in their convex hull (Chapter 5 needs 0 in W)")
        if origin == "include":
            P = Polytope(np.vstack([np.zeros((1, Wr.shape[1])), Wr]))
    return PerturbationSet(P, Wr, bool(inside), origin)


def perturbation_box(residuals) -> Polytope:
    """Axis-aligned bounding box of the residuals and the origin (a superset of :func:`perturbation_set`).

    Parameters
    ----------
    residuals : array_like
        (Nc, 4).

    Returns
    -------
    Polytope
        A 4-D box (16 vertices).
    """
    Wr = v.finite_array(residuals, "residuals", ndim=2)
    lo = np.minimum(Wr.min(axis=0), 0.0)
    hi = np.maximum(Wr.max(axis=0), 0.0)
    return Polytope.box(0.5 * (hi - lo), 0.5 * (hi + lo))


def _polygon(points: np.ndarray) -> np.ndarray:
    """Convex hull vertices (CCW; 1 or 2 rows when degenerate) of 2-D points."""
    return Polytope(np.asarray(points, dtype=float).reshape(-1, 2)).vertices


def _map_polygon(P: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Image ``M P`` of a convex polygon with CCW vertices ``P`` (m, 2); CCW vertices of the image."""
    det = float(np.linalg.det(M))
    if P.shape[0] >= 3 and abs(det) > 1e-12 * max(1.0, float(np.max(np.abs(M)))) ** 2:
        Q = P @ M.T                       # a non-singular map keeps the vertices, flips the orientation if det < 0
        return Q if det > 0 else Q[::-1]
    return _polygon(P @ M.T)              # singular map or degenerate polygon: re-hull (few points)


def approximate_position_set(Ad, W, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """(6.35) (as corrected in the module docstring): ``P_H`` contains the position projection of ``W^i``
    (5.15) with ``H`` terms.

    Parameters
    ----------
    Ad : array_like
        (4, 4) discrete model, position block first.
    W : Polytope or PerturbationSet
        The 4-D perturbation set.
    horizon : int
        ``H >= 1`` perturbation steps (``N - Ns``).

    Returns
    -------
    (P, V) : tuple of ndarray
        Vertices (m, 2) of ``P_H`` (positions) and ``V_H`` (velocities).
    """
    Ad = v.matrix(Ad, "Ad", (4, 4))
    W = W.W if isinstance(W, PerturbationSet) else W
    if not isinstance(W, Polytope) or W.dim != 4:
        raise ConfigError("W: must be a 4-D Polytope")
    H = int(horizon)
    if H < 1:
        raise ConfigError(f"horizon: must be >= 1, got {horizon!r}")
    A1, A2, A3, A4 = Ad[:2, :2], Ad[:2, 2:], Ad[2:, :2], Ad[2:, 2:]
    pW = _polygon(W.vertices[:, :2])
    vW = _polygon(W.vertices[:, 2:])
    P, V = pW, vW
    for _ in range(H - 1):
        P, V = (polygon_minkowski_sum([_map_polygon(P, A1), _map_polygon(V, A2), pW]),
                polygon_minkowski_sum([_map_polygon(P, A3), _map_polygon(V, A4), vW]))
    return P, V


def _area(P: np.ndarray) -> float:
    if P.shape[0] < 3:
        return 0.0
    return 0.5 * abs(float(np.dot(P[:, 0], np.roll(P[:, 1], -1)) - np.dot(P[:, 1], np.roll(P[:, 0], -1))))


def propagated_position_sets(Ad, W, horizons) -> list[dict]:
    """Data of Fig. 6.10: the approximate (6.35) and exact (5.15) position sets for several horizons.

    Parameters
    ----------
    Ad : array_like
        (4, 4) discrete model, position block first.
    W : Polytope or PerturbationSet
    horizons : iterable of int

    Returns
    -------
    list of dict
        Per horizon: ``horizon``, ``approximate`` (m, 2) and ``exact`` (m', 2) vertices,
        ``approximate_area``, ``exact_area`` (m^2) and ``approximate_halfwidth`` (2,).
    """
    W = W.W if isinstance(W, PerturbationSet) else W
    Ad = v.matrix(Ad, "Ad", (4, 4))
    out = []
    for H in horizons:
        P, _ = approximate_position_set(Ad, W, int(H))
        E = propagated_inner_set(Ad, W, int(H)).polygon_vertices((0, 1))
        out.append({"horizon": int(H), "approximate": P, "exact": E, "approximate_area": _area(P),
                    "exact_area": _area(E),
                    "approximate_halfwidth": 0.5 * (P.max(axis=0) - P.min(axis=0))})
    return out


# ============================================================================ all together
def planner_model_from_truth(vehicle=None, duration: float = 60.0, *, seed: int = 0,
                             method: str = "output_error", delay: int | str = "auto", velocity: str = "fir",
                             t_from: float = 2.0, origin: str = "include", **flight_kwargs) -> PlannerModel:
    """Identification flight on the nonlinear truth -> (6.39)-(6.41) -> residuals (6.33) -> ``W`` (6.34).

    With ``delay="auto"`` (default) ``model.delay_steps`` is the identified input delay: the onboard
    attitude loop makes the tilt commands act about ``delay_steps`` samples late; a planner that uses
    (6.31) as is should send its open-loop commands that many samples early, or ask for ``delay=0``
    (the best delay-free fit; its residual set ``W`` then absorbs the lag).

    Parameters
    ----------
    vehicle : Vehicle, optional
        Default :func:`~twostage.quadrotor.controllers.ardrone`.
    duration : float
        Length of the identification flight (s).
    seed : int
    method, delay : str, int or 'auto'
        As for :func:`identify_horizontal_model`.
    velocity : str
        Velocity of the data (see :func:`flight_data_from_log`).
    t_from : float
        Settling time dropped from the data (s).
    origin : str
        As for :func:`perturbation_set`.
    **flight_kwargs
        Passed to :func:`~twostage.quadrotor.flight.simulate_flight` (noise, packet loss, ...).

    Returns
    -------
    PlannerModel
        ``model`` (``model.A``, ``model.B``: the continuous-time (6.31) matrices), ``Ad``, ``Bd``, ``Ts``,
        ``W``, ``data``.
    """
    log = identification_flight(vehicle, duration, seed=seed, **flight_kwargs)
    data = flight_data_from_log(log, velocity=velocity, t_from=t_from)
    ident = identify_horizontal_model(data, method, delay=delay)
    Ad, Bd = ident.model.discretize(data.Ts)
    return PlannerModel(ident.model, data.Ts, Ad, Bd, perturbation_set(ident.residuals, origin), ident, data)
