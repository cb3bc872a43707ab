"""Section 6.4.7: the denied-area experiment on the simulated Ar.Drone, as a Monte Carlo study.

The experiment (thesis 6.4.2-6.4.7)
-----------------------------------
``Ts = 0.02 s``; switching at ``1.5 s`` (``Ns = 75``), terminal time ``2.5 s`` (``N = 125``, ``N - Ns = 50``
inner steps); denied circle of radius ``1.5 m`` and target circle of radius ``0.6 m`` at the origin;
``Q = diag(1, 1, 10, 10)``, ``R = I`` (6.43); altitude 1 m (``z = -1``, z points down), yaw 0.  Per flight:

1. **Planner (6.4.2).**  The measured state at ``t = 0`` (hover at rest at the start position) goes into
   (EP5), cast into (P4) exactly as :meth:`twostage.denied.DeniedAreaProblem.ep5_data` does and solved
   by Algorithm 1 (:func:`twostage.qc2qp.solve_p4` with ``fast=False``: the convex relaxation (P4-1)
   / the rank-one QC2QP path, with a strong-duality certificate).  Only ``r_Ns`` is kept: (5.5a)
   applied to the planner model gives the desired states ``s_bar_0..s_bar_{Ns-1}`` (positions,
   velocities and - as feed-forward - the plan's mean accelerations), tracked by the Ar.Drone's
   position controller (6.14a-b), (6.15), (6.27), (6.28) on the nonlinear truth
   (:func:`~twostage.quadrotor.flight.simulate_flight`, 1 kHz rigid body + modelled onboard loop,
   Optitrack noise, FIR velocity (6.32)).
2. **Inner stage (6.4.3).**  At ``Ns`` the position controller is switched off for x-y; (P9) is solved
   once (:class:`~twostage.quadrotor.p9.P9Problem`, generated C + DAQP) and its open-loop commands
   (6.38) ``(phi_des, theta_des)`` go to the attitude loop for ``k = Ns..N-1``; altitude and yaw stay
   under feedback; no horizontal position measurement is used (``deny_horizontal_in_open_loop``).
3. **Hold.**  After ``N`` the position controller takes over again and holds the position measured at
   take-over (6.4.7: "holds the quadrotor at its current location"), for ``timing.hold_time`` s.

Success: the true horizontal position at ``t = 2.5 s`` is inside the target circle.  Switch outside: the
true horizontal position at ``t = 1.5 s`` is outside the denied circle.

Choices (deliberate; each measured, see "Numbers" below)
--------------------------------------------------------
* **Planner model: identified from the nonlinear truth, not the preset (6.42).**
  :func:`~twostage.quadrotor.sysid.planner_model_from_truth` (60 s hover flight with random tilt steps,
  output-error fit, input delay searched) gives ``a_x = -0.271, b_x = -9.53, a_y = -0.274, b_y = 9.54``
  with a **4-sample input delay** (the onboard attitude loop, 20 rad/s, damping 0.9).  The preset
  (6.42) has ``|b| ~ 4.9``, half the ``g`` of the simulated vehicle: with it, (6.38) commands twice the
  needed tilt and the drone overshoots (open-loop errors 0.55 m median against a PSTS of half-width
  0.33-0.37 m: the set guarantee is lost; ``model.source: thesis`` reproduces this, numbers below).
* **Delay: a delay-augmented (P9).**  The state ``z = (s, u_{k-1}, ..., u_{k-d})`` (``4 + 2 d = 12``
  states) with ``s_{k+1} = A^D s_k + B^D u_{k-d}`` is exact for the identified structure; (P9) and
  (6.38) are posed on it (:class:`P9Problem` takes any ``(A^D, B^D)`` with the positions first).  The
  buffer part of ``z_Ns`` is the last ``d`` commands the position controller sent (known exactly), the
  terminal velocity and buffer are free, so the optimum sends zero in the last ``d`` inner samples and
  the position at ``N`` is steered by ``u_Ns..u_{N-d-1}``.  (EP5), a planning problem for the
  outer trajectory that the position loop tracks, uses the delay-free ``(A, B)`` of the same fit.
  ``model.delay_compensation: none`` ignores the delay.
* **Switching state.**  The simulated Optitrack denial starts at the inner-stage row ``Ns`` itself, so
  the last horizontal fix is at ``t_{Ns-1}``; (P9) gets the one-step model prediction
  ``s_Ns = A^D s_{Ns-1} + B^D u_{Ns-1-d}`` from that fix (position + FIR velocity) and the command in
  force.  (The P9 solve, microseconds, fits in that sample.)  :func:`simulate_flight` takes the whole
  reference up front, so each flight is simulated twice with the same seed and length: pass 1 (inner
  rows zero) yields the measurements up to ``Ns - 1``; pass 2 flies the (6.38) commands.  Both passes
  are identical up to ``t_Ns`` (asserted per flight).
* **W (6.33)-(6.34).**  Residuals of the identified model on the identification flight *and* on four
  more hover flights with a constant disturbance force at the corners ``(+-F, +-F, 0)`` of the box the
  Monte Carlo draws from (``simulation.disturbance = F``), with the same sensor noise and measured
  (FIR) velocities, ``W = convh{0, w_k}``.  About 14 000 residuals; ``|w_p| <= 2.2 mm``,
  ``|w_v| <= 0.057 m/s`` (dominated by the FIR noise, as in the experiment).
* **PSTS: the thesis's ``pW_bar_25``.**  6.4.7 places the approximate propagated set (6.35) of 25 steps
  (0.5 s) in the target although the inner stage has 50 steps, because ``pW_bar_50`` is too large.
  Reproduced (``perturbation.set: approximate``, ``set_horizon: 25``): ``pW_bar_25`` has half-widths
  ``(0.33, 0.37) m`` (the exact 25-step projection of (5.15) is nearly the same); ``pW_bar_50``
  ``(1.20, 1.35) m`` cannot fit in a 0.6 m target.  (6.35) is read as in
  :func:`~twostage.quadrotor.sysid.approximate_position_set` (the per-step perturbation in place of the
  printed ``B^D u_k``).  The target polygon is the inscribed 16-gon.
* **Switching margin (not in the thesis).**  (EP5) puts ``r_Ns`` exactly on the denied boundary, so
  any tracking error towards the centre means switching inside.  ``planner.switch_margin = 0.1 m``
  plans ``|r_Ns| = d1 + 0.1``.  (Without it every measured flight still switched outside, because the
  drone lags its plan, but the closest one by 16 mm.)  The target constraint of (EP5) keeps ``d2``.
* **Outer tracking.**  Acceleration feed-forward from the plan and the drag feed-forward of
  :class:`~twostage.quadrotor.controllers.PositionGains` set to the identified drag ``-(a_x + a_y)/2``
  (``outer.drag_feedforward: identified``; ``0`` is (6.15) as printed).
* **Randomness.**  Trial ``i`` uses ``default_rng(SeedSequence(seed).spawn(trials)[i])`` for the start
  position (uniform angle, radius uniform in ``simulation.start_radius``), the constant horizontal
  disturbance force (uniform in ``[-F, F]^2``), the planner's initial position noise and the seed of
  the flight (sensor noise, packet loss); results do not depend on ``workers``.
* **Timing.**  ``planner_ms``: the :func:`solve_p4` call of one flight; ``p9_us``: the in-loop (P9)
  call ``P9Problem.realtime().call(z)`` (:mod:`~twostage.quadrotor.p9_realtime`: the state in, ``s_N``
  and the (6.38) commands written in place; the :class:`P9Solution` is copied out after the clock
  stops), with the caches as the simulated flight left them;
  ``p9_raw_us``: the generated C alone (:func:`~twostage.quadrotor.p9_timing.time_solves`, 2000 solves on the
  flights' switching states).  Each process warms both solvers up once before its first flight.

Numbers (``twostage solve --example thesis-ch6``: 50 flights, seed 0, 1 worker; 2-CPU machine, casadi 3.8 wheel, gcc)
--------------------------------------------------------------------------------------------------------------------
* Model and sets: ``a_x = -0.271, b_x = -9.527, a_y = -0.274, b_y = 9.543``, delay 4 samples; ``W`` from
  14 475 residuals of 5 flights, ``|w| <= (2.1 mm, 2.2 mm, 0.050 m/s, 0.057 m/s)``, 144 vertices;
  ``pW_bar_25`` half-widths ``(0.333, 0.372) m`` (the exact 25-step set agrees to 3 digits),
  ``pW_bar_50`` ``(1.20, 1.35) m``; (P9) margin (Chebyshev radius of the feasible ``s_N,p``) 0.217 m.
* Outcome: target reached **50/50**, switched outside **50/50**, terminal position inside the PSTS
  ``s_N,p + pW_bar_25`` 50/50; distance to the centre at 2.5 s median 0.295 m, max 0.355 m; open-loop
  error ``|p_N - s_N,p|`` median 0.061 m, max 0.111 m (``pW_bar_25`` is about 3x too large: the FIR
  noise dominates ``W``); switching radius 1.61-1.74 m (the drone lags the plan by 0.07 m median).
* Solve times: planner (Algorithm 1; every flight on the convex branch (P4-1), CLARABEL) median
  2.9 ms, max 3.7 ms; (P9) compiled (DAQP, 12 states, 16 facets) median 114 us, max 245 us per
  :meth:`P9Problem.solve` - one call right after 1.5 s of simulated flight, i.e. with cold caches (the
  same call in a loop: about 12 us) - and 4.1 us median for the generated C alone.  The in-loop call
  that replaced it (bit-identical results), 50 flights on the same machine under load (where the generated
  C alone took 17-19 us): median 190 -> 30 us, p99 1900 -> 68 us (``twostage bench p9`` side by side).  The thesis:
  SeDuMi 65 ms, CVXGEN 7.1 ms.  Maxima depend on the machine's load (with 2 workers on 2 busy CPUs
  single solves took up to 60 ms / 12 ms).
* Wall time about 11 s: build 4.4 s (identification flights 4.0 s), 50 flights 3.5 s.
* 500 flights (seed 0, ``--trials 500 --workers 2``, 59 s): 500/500 reached, 500/500 outside, max
  distance to the centre 0.379 m, closest switch 1.607 m from the centre.
* Alternatives, 50 flights each (seed 0): ``model.source: thesis`` (6.42), delay 0: 50/50 reached,
  but only 2/50 inside the PSTS - the open-loop error is 0.55 m median (0.74 max): the drone overshoots
  through the centre and lands on the far side of the target (max 0.51 m from the centre), geometric
  luck rather than the set guarantee (with a 4-sample delay: 4/50 inside the PSTS).
  ``delay_compensation: none``: 50/50; over 100 flights (seed 1) the open-loop error along the path is
  ``+2.6 +- 4.4 cm`` (overshoot) and the switching-state estimate is off by 5.1 cm median, against
  ``-3.9 +- 2.9 cm`` and 2.1 cm with the augmented model (kept: the smaller spread and the exact
  state).  ``switch_margin: 0``: 50/50 outside, but the closest switch is 16 mm outside the boundary.
  ``drag_feedforward: 0``: 50/50 (the drone lags more; closest switch 1.652 m).
* Implementation note: :class:`twostage.sets.Polytope` built from ~14 000 raw residuals takes about
  30 s (a full SVD with an ``(Nc, Nc)`` factor), so ``W`` is built from the Qhull vertices of the
  residuals (the same hull).

API
---
:class:`QuadrotorDeniedAreaProblem` (``ExperimentSettings`` -> identified model, ``W``, PSTS, (P9));
:meth:`QuadrotorDeniedAreaProblem.fly` one flight -> :class:`TrialRecord`.  The Monte Carlo is
:func:`twostage.quadrotor.experiment.solve_quadrotor_denied_area`, its result
:class:`twostage.quadrotor.result.QuadrotorDeniedAreaResult`.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull

from twostage.errors import ConfigError, SolverError
from twostage.jsonio import to_jsonable
from twostage.linear import DiscreteLQ
from twostage.qc2qp import solve_p4
from twostage.workload import check_quadrotor
from twostage.quadrotor import sysid
from twostage.quadrotor.controllers import PositionGains, Vehicle, ardrone
from twostage.quadrotor.flight import FlightLog, simulate_flight, two_stage_reference
from twostage.quadrotor.models import hover_state
from twostage.quadrotor.p9 import P9Problem
from twostage.quadrotor.settings import ExperimentSettings
from twostage.sets import propagated_inner_set

__all__ = ["Plan", "TrialRecord", "QuadrotorDeniedAreaProblem", "delay_augmented"]

_IDENT_T_FROM = 2.0          # s of each identification flight dropped (settling), as planner_model_from_truth


# ============================================================================ helpers
def delay_augmented(Ad: np.ndarray, Bd: np.ndarray, d: int) -> tuple[np.ndarray, np.ndarray]:
    """Discrete model of ``s_{k+1} = A^D s_k + B^D u_{k-d}`` with state ``z = (s, u_{k-1}, .., u_{k-d})``.

    Parameters
    ----------
    Ad, Bd : array_like
        ``(n, n)`` and ``(n, m)`` discrete model of the undelayed state ``s``.
    d : int
        Input delay in samples (``>= 0``).

    Returns
    -------
    (Aa, Ba) : tuple of ndarray
        ``(n + m d, n + m d)`` and ``(n + m d, m)`` with ``z_{k+1} = A_a z_k + B_a u_k``; the positions
        stay the first two states.  ``d = 0``: copies of ``(Ad, Bd)``.
    """
    Ad, Bd = np.asarray(Ad, float), np.asarray(Bd, float)
    d = int(d)
    if d == 0:
        return Ad.copy(), Bd.copy()
    n, m = Bd.shape
    na = n + m * d
    Aa = np.zeros((na, na))
    Ba = np.zeros((na, m))
    Aa[:n, :n] = Ad
    Aa[:n, n + m * (d - 1):] = Bd                       # the oldest buffered input drives s
    Ba[n:n + m] = np.eye(m)                             # u_k enters the newest slot
    for i in range(1, d):                               # slot i+1 <- slot i
        Aa[n + m * i:n + m * (i + 1), n + m * (i - 1):n + m * i] = np.eye(m)
    return Aa, Ba


def _in_polygon(point: np.ndarray, V: np.ndarray, tol: float = 1e-12) -> bool:
    """``point`` in the convex polygon with counter-clockwise vertices ``V`` (m >= 3)."""
    e = np.roll(V, -1, axis=0) - V
    r = point[None, :] - V
    return bool(np.all(e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0] >= -tol))


def _ccw(V: np.ndarray) -> np.ndarray:
    V = np.asarray(V, float)
    area2 = float(np.dot(V[:, 0], np.roll(V[:, 1], -1)) - np.dot(V[:, 1], np.roll(V[:, 0], -1)))
    return V if area2 >= 0 else V[::-1].copy()


def _halfwidths(V: np.ndarray) -> list[float]:
    return (0.5 * (V.max(axis=0) - V.min(axis=0))).tolist()


def _poly_area(V: np.ndarray) -> float:
    if V.shape[0] < 3:
        return 0.0
    return 0.5 * abs(float(np.dot(V[:, 0], np.roll(V[:, 1], -1)) - np.dot(V[:, 1], np.roll(V[:, 0], -1))))


# ============================================================================ plan and records
@dataclass
class Plan:
    """(EP5) solution for one initial state and the (5.5) controls on the planner's linear model.

    ``outer_states`` (Ns+1, 4) with ``outer_states[Ns] = r_Ns``; ``outer_accelerations`` (Ns, 2) the mean
    acceleration of each sample (feed-forward); ``inner_controls`` (N-Ns, 2) and ``inner_states``
    (N-Ns+1, 4) of (5.5b) (ending at ``r_N``; not flown - the inner stage uses (P9)); ``p4`` the
    :class:`~twostage.qc2qp.P4Result` (certificate); ``seconds`` the solve_p4 time.
    """

    s0: np.ndarray
    r_Ns: np.ndarray
    r_N: np.ndarray
    value: float
    outer_controls: np.ndarray
    outer_states: np.ndarray
    outer_accelerations: np.ndarray
    inner_controls: np.ndarray
    inner_states: np.ndarray
    p4: Any
    seconds: float


@dataclass
class TrialRecord:
    """One simulated flight (:meth:`to_dict` is its entry of ``result.json``'s ``trials``).

    Attributes
    ----------
    index, flight_seed : int
        Trial index; seed of the flight's sensor noise and packet loss.
    start, disturbance : ndarray
        True start position (2,) (m); constant horizontal disturbance force (2,) (N).
    s0, r_Ns, r_N, planned_positions : ndarray
        Measured initial state (4,); the (EP5) switching and terminal states (4,); the planned outer
        positions (Ns+1, 2).
    p4_certified, p4_gap, p4_method, planner_ms : bool, float, str, float
        The planner's strong-duality certificate, duality gap, (P4) branch and solve time (ms).
    switch_step, switch_time : int, float
        ``Ns`` and ``Ns Ts`` (s).
    switch_state_true, switch_state_used : ndarray
        True ``(x, y, x', y')`` at ``Ns``; (P9)'s initial state (predicted, with the command buffer).
    p9_status, p9_backend, p9_us, s_N : str, str, float, ndarray or None
        (P9) status, backend, solve time (us) and nominal terminal state (None if not optimal).
    inner_commands, attitude_commands, predicted_inner : ndarray
        (6.38) commands (N-Ns, 2); applied ``(phi_des, theta_des)`` of the flight (K, 2); the model's
        inner-stage positions (N-Ns+1, 2).
    t, positions, attitude, terminal_position : ndarray
        Sample times (K+1,), true positions (K+1, 2), true ``(phi, theta)`` (K+1, 2), position at ``N`` (2,).
    switch_outside, success, inside_psts, entered_denied_early : bool
        Switched outside the denied circle; terminal position in the target; ``p_N - s_N,p`` in the
        PSTS polygon; entered the denied circle before ``Ns``.
    min_outer_radius, flight_s : float
        Smallest distance to the centre before ``Ns`` (m); wall time of the flight (s).
    p9_call : str
        Path of the in-loop (P9) call (:attr:`~twostage.quadrotor.p9_realtime.RealtimeP9.path`; in the
        ``timing`` of ``result.json``, not per flight).
    """

    index: int
    start: np.ndarray
    disturbance: np.ndarray
    flight_seed: int
    s0: np.ndarray
    r_Ns: np.ndarray
    r_N: np.ndarray
    planned_positions: np.ndarray
    p4_certified: bool
    p4_gap: float
    p4_method: str
    planner_ms: float
    switch_step: int
    switch_time: float
    switch_state_true: np.ndarray
    switch_state_used: np.ndarray
    p9_status: str
    p9_backend: str
    p9_us: float
    s_N: np.ndarray | None
    inner_commands: np.ndarray
    attitude_commands: np.ndarray
    predicted_inner: np.ndarray
    t: np.ndarray
    positions: np.ndarray
    attitude: np.ndarray
    terminal_position: np.ndarray
    switch_outside: bool
    success: bool
    inside_psts: bool
    entered_denied_early: bool
    min_outer_radius: float
    flight_s: float
    p9_call: str = ""

    @property
    def terminal_distance(self) -> float:
        """``|p_N|``: distance from the centre at ``N``."""
        return float(np.linalg.norm(self.terminal_position))

    @property
    def switch_radius(self) -> float:
        """``|p_Ns|``: true distance from the centre at the switch."""
        return float(np.linalg.norm(self.switch_state_true[:2]))

    @property
    def terminal_error(self) -> float | None:
        """``|p_N - s_N,p|``: distance from the (P9) nominal terminal position."""
        return None if self.s_N is None else float(np.linalg.norm(self.terminal_position - self.s_N[:2]))

    @property
    def switch_tracking_error(self) -> float:
        """``|p_Ns - r_Ns,p|``: realised minus planned switching position."""
        return float(np.linalg.norm(self.switch_state_true[:2] - self.r_Ns[:2]))

    def to_dict(self) -> dict:
        """The flight's entry of ``result.json`` (strict JSON)."""
        return to_jsonable({
            "index": self.index, "success": self.success, "switch_outside": self.switch_outside,
            "inside_psts": self.inside_psts, "entered_denied_early": self.entered_denied_early,
            "switch_time": self.switch_time, "switch_step": self.switch_step,
            "terminal_position": self.terminal_position, "terminal_distance": self.terminal_distance,
            "terminal_error": self.terminal_error, "switch_radius": self.switch_radius,
            "switch_tracking_error": self.switch_tracking_error, "min_outer_radius": self.min_outer_radius,
            "start_position": self.start, "disturbance_force": self.disturbance, "flight_seed": self.flight_seed,
            "planner": {"s0": self.s0, "r_Ns": self.r_Ns, "r_N": self.r_N, "certified": self.p4_certified,
                        "gap": self.p4_gap, "method": self.p4_method, "ms": self.planner_ms,
                        "planned_positions": self.planned_positions},
            "p9": {"status": self.p9_status, "backend": self.p9_backend, "us": self.p9_us, "s_N": self.s_N,
                   "switch_state": self.switch_state_used},
            "switch_state_true": self.switch_state_true,
            "inner_commands": self.inner_commands, "predicted_inner_positions": self.predicted_inner,
            "t": self.t, "positions": self.positions, "attitude": self.attitude,
            "attitude_commands": self.attitude_commands, "flight_s": self.flight_s,
        })


# ============================================================================ the problem
class QuadrotorDeniedAreaProblem:
    """The experiment: identified planner model and ``W``, (EP5) data, (P9), vehicle; :meth:`fly` one trial.

    Construction runs the identification flights (a few seconds) and builds (P9) (compiling it at
    first use; the library is cached).  Pickles without its CasADi objects (rebuilt lazily), so it can
    go to worker processes.

    Parameters
    ----------
    settings : ExperimentSettings, optional
        The experiment (default: the thesis's, ``ExperimentSettings()``).

    Raises
    ------
    ConfigError
        When the settings give no feasible experiment (e.g. the PSTS does not fit in the target).

    Attributes
    ----------
    settings : ExperimentSettings
    model, identification : sysid.HorizontalModel, dict
        The planner model and the record of its identification (coefficients, residuals, ``W`` size).
    W : sysid.PerturbationSet
        The perturbation set (6.34).
    A, B, Ad, Bd, RD : ndarray
        Continuous and ZOH-discretized planner model, discretized input weight.
    d_model, d : int
        Identified input delay and the delay (P9) is posed with (0 without compensation).
    Aa, Ba : ndarray
        The (delay-augmented) model of (P9).
    d1_plan : float
        Planned switching radius ``d1 + switch_margin``.
    psts, set_sizes : ndarray, list of dict
        PSTS polygon (counter-clockwise vertices) and the sizes of the other propagated sets.
    p9_margin, p9_build, build_seconds : float, dict or None, float
        (P9)'s feasibility margin, its compiled library (``library``: the file, ``cached``, ``compile_s``; machine-dependent, volatile), build wall time.
    """

    def __init__(self, settings: ExperimentSettings | None = None) -> None:
        if settings is None:
            settings = ExperimentSettings()
        if not isinstance(settings, ExperimentSettings):
            raise ConfigError(f"settings: must be an ExperimentSettings, got {type(settings).__name__}")
        self.settings = st = settings
        check_quadrotor(dataclasses.asdict(st))       # the memory estimates before anything is built
        t0 = time.perf_counter()
        self.noise = st.sensor_noise()
        self._identify()
        m = self.model
        self.d_model = int(m.delay_steps)
        self.d = self.d_model if st.delay_compensation == "augment" else 0
        if st.Ns <= self.d:
            raise ConfigError(f"timing.switch_time: needs more than the {self.d} delay samples")
        A, B = m.A, m.B
        self.A, self.B = A, B
        Q, R = st.Q_matrix(), st.R_matrix()
        self.lq = DiscreteLQ.from_continuous(A, B, Q, R, st.Ts, st.Ns)
        self.Ad, self.Bd = self.lq.Ad, self.lq.Bd
        self.RD = self.lq.RD
        # ---- (EP5) in the form (P4), as DeniedAreaProblem.ep5_data (only q depends on x0)
        n, ni = 4, st.inner_steps
        oc = self.lq.outer_cost(st.Ns)
        Ap = np.linalg.matrix_power(self.Ad, ni)
        Dinv = np.linalg.inv(self.lq.delta(ni))
        Dinv = 0.5 * (Dinv + Dinv.T)
        M1 = oc.Xi3 + 0.5 * Ap.T @ Dinv @ Ap
        M2 = -0.5 * Ap.T @ Dinv
        M = np.block([[M1, M2], [M2.T, 0.5 * Dinv]])
        self.ep5_M = 0.5 * (M + M.T)
        self.ep5_Xi1, self.ep5_Xi2 = oc.Xi1, oc.Xi2
        D = np.zeros((n, n))
        D[:2, :2] = np.eye(2)
        Z = np.zeros((n, n))
        self.ep5_G1 = np.block([[D, Z], [Z, Z]])
        self.ep5_G2 = np.block([[Z, Z], [Z, D]])
        self.d1_plan = st.denied_radius + st.switch_margin
        # ---- propagated position sets: the PSTS and, for the record, the other choices
        self.psts = _ccw(self._position_set(st.set_kind, st.set_horizon))
        self.set_sizes = []
        for kind in ("approximate", "exact"):
            for h in sorted({st.set_horizon, ni}):
                V = self.psts if (kind == st.set_kind and h == st.set_horizon) else self._position_set(kind, h)
                self.set_sizes.append({"set": kind, "horizon": int(h), "halfwidths": _halfwidths(V),
                                       "area": _poly_area(V), "vertices": int(V.shape[0])})
        # ---- (P9) on the (delay-augmented) model
        self.Aa, self.Ba = delay_augmented(self.Ad, self.Bd, self.d)
        self._p9 = None
        self._vehicle = None
        self._warm = False
        p9 = self.p9()
        if not p9.feasible:
            raise ConfigError(f"perturbation.set_horizon: the propagated set ({st.set_kind}, {st.set_horizon} "
                              f"steps, half-widths {np.round(_halfwidths(self.psts), 3).tolist()} m) does not fit "
                              f"in the target polygon (margin {p9.margin:.3g} m); (P9) is infeasible")
        self.p9_margin = float(p9.margin)
        self.p9_build = None if p9.build_info is None else {
            "library": str(p9.build_info.path), "cached": bool(p9.build_info.cached),
            "compile_s": float(p9.build_info.seconds)}
        self.build_seconds = time.perf_counter() - t0

    # ------------------------------------------------------------------ identification and W
    def __repr__(self) -> str:
        from twostage.reprs import problem_repr
        st = self.settings
        return problem_repr("QuadrotorDeniedAreaProblem", n=self.Ad.shape[0], m=self.Bd.shape[1], Ts=st.Ts, Ns=st.Ns,
                            N=st.N, area=f"r={st.denied_radius:g} at [0, 0]", target=f"r={st.target_radius:g} at [0, 0]",
                            altitude=st.altitude, model=st.model_source, delay=self.d_model, sets=st.set_kind,
                            facets=st.facets)

    def _flight_kwargs(self) -> dict:
        return {"noise": self.noise, "packet_loss": self.settings.loss()}

    def _identify(self) -> None:
        st = self.settings
        t0 = time.perf_counter()
        veh = ardrone()
        kw = self._flight_kwargs()
        if st.model_source == "identified":
            pm = sysid.planner_model_from_truth(veh, st.ident_duration, seed=st.ident_seed, delay=st.delay,
                                                velocity=st.residual_velocity, t_from=_IDENT_T_FROM, **kw)
            model, data0 = pm.model, pm.data
        else:
            model = sysid.HorizontalModel.thesis().with_delay(int(st.delay))
            log = sysid.identification_flight(veh, st.ident_duration, seed=st.ident_seed,
                                              excitation=st.excitation, **kw)
            data0 = sysid.flight_data_from_log(log, velocity=st.residual_velocity, t_from=_IDENT_T_FROM)
        residuals = [sysid.one_step_residuals(model, data0)]
        F = st.disturbance
        corners = [(sx * F, sy * F) for sx in (1, -1) for sy in (1, -1)] if F > 0 else []
        for i, (fx, fy) in enumerate(corners):
            log = sysid.identification_flight(veh, st.ident_duration, seed=st.ident_seed + 1 + i,
                                              excitation=st.excitation, disturbance=np.array([fx, fy, 0.0]), **kw)
            data = sysid.flight_data_from_log(log, velocity=st.residual_velocity, t_from=_IDENT_T_FROM)
            residuals.append(sysid.one_step_residuals(model, data))
        Wr = np.vstack(residuals)
        self.model = model
        # the hull's vertices first (scipy Qhull, milliseconds): Polytope(points) takes a full SVD of
        # the (Nc, 4) point matrix, whose (Nc, Nc) factor is far too large for ~14 000 residuals
        self.W = sysid.perturbation_set(Wr[np.sort(ConvexHull(Wr).vertices)], "include")
        self.identification = {
            "source": st.model_source, "a_x": model.a_x, "a_y": model.a_y, "b_x": model.b_x, "b_y": model.b_y,
            "delay_steps": int(model.delay_steps), "flights": 1 + len(corners),
            "flight_duration_s": st.ident_duration, "disturbance_corners": corners,
            "residuals": int(Wr.shape[0]), "residual_min": Wr.min(axis=0), "residual_max": Wr.max(axis=0),
            "residual_rms": np.sqrt(np.mean(Wr ** 2, axis=0)), "origin_inside": bool(self.W.origin_inside),
            "W_vertices": int(self.W.W.vertices.shape[0]), "seconds": time.perf_counter() - t0,
        }

    def _position_set(self, kind: str, horizon: int) -> np.ndarray:
        if kind == "approximate":
            P, _ = sysid.approximate_position_set(self.Ad, self.W, int(horizon))
            return P
        return propagated_inner_set(self.Ad, self.W.W, int(horizon)).polygon_vertices((0, 1))

    # ------------------------------------------------------------------ lazy CasADi objects
    def __getstate__(self):
        d = dict(self.__dict__)
        d["_p9"] = None
        d["_vehicle"] = None
        d["_warm"] = False
        return d

    def p9(self) -> P9Problem:
        """The (P9) problem (built on first use in each process).

        Returns
        -------
        P9Problem
        """
        if self._p9 is None:
            st = self.settings
            self._p9 = P9Problem(self.Aa, self.Ba, self.RD, st.inner_steps, self.psts, np.eye(2),
                                 st.target_radius, st.facets, backend=st.backend, plugin=st.plugin)
        return self._p9

    @property
    def drag_feedforward(self) -> float:
        """Drag feed-forward of the position controller (1/s): the identified ``-(a_x + a_y)/2`` or the setting."""
        c = self.settings.drag_feedforward
        if c == "identified":
            return max(0.0, -0.5 * (self.model.a_x + self.model.a_y))
        return float(c)

    def vehicle(self) -> Vehicle:
        """The simulated Ar.Drone with the position gains of the experiment.

        Returns
        -------
        Vehicle
            Built on first use in each process.
        """
        if self._vehicle is None:
            base = ardrone()
            g = base.position_gains
            self._vehicle = ardrone(position_gains=PositionGains(g.kp, g.kd, max_tilt=g.max_tilt,
                                                                 drag_feedforward=self.drag_feedforward,
                                                                 kp_yaw=g.kp_yaw, kd_yaw=g.kd_yaw))
        return self._vehicle

    def warm_up(self) -> None:
        """One untimed planner and (P9) solve in this process (imports, solver set-up, buffers)."""
        if not self._warm:
            r = 0.5 * sum(self.settings.start_radius)
            self.plan(np.array([r, 0.0, 0.0, 0.0]))
            self.p9().realtime().call(np.r_[self.d1_plan, 0.0, np.zeros(self.Aa.shape[0] - 2)])
            self.vehicle().block()
            self.vehicle().position_law_stacked()
            self._warm = True

    # ------------------------------------------------------------------ planner
    def plan(self, s0) -> Plan:
        """(EP5) from the measured initial state by Algorithm 1 and the (5.5) controls.

        Parameters
        ----------
        s0 : array_like
            Measured initial state ``(x, y, x', y')``.

        Returns
        -------
        Plan
        """
        st = self.settings
        s0 = np.asarray(s0, dtype=float).reshape(4)
        q = np.concatenate([self.ep5_Xi2.T @ s0, np.zeros(4)])
        t0 = time.perf_counter()
        res = solve_p4(self.ep5_M, q, self.ep5_G1, self.ep5_G2, self.d1_plan, st.target_radius,
                       solver=st.qc2qp, fast=(st.planner_solver == "dual_newton"))
        seconds = time.perf_counter() - t0
        r_Ns, r_N = res.y[:4].copy(), res.y[4:].copy()
        uo, xo = self.lq.outer_controls(s0, st.Ns, r_Ns)
        ui, xi = self.lq.inner_controls(st.inner_steps, xo[-1], r_N)
        acc = (xo[1:, 2:] - xo[:-1, 2:]) / st.Ts
        value = float(s0 @ self.ep5_Xi1 @ s0 + res.value)
        return Plan(s0, r_Ns, r_N, value, uo, xo, acc, ui, xi, res, seconds)

    # ------------------------------------------------------------------ switching state
    def switching_state(self, log: FlightLog) -> np.ndarray:
        """(P9)'s initial state from the flight log.

        Parameters
        ----------
        log : FlightLog
            A flight of at least ``Ns`` samples.

        Returns
        -------
        ndarray
            ``(4 + 2 d,)``: the one-step prediction from the last fix at ``Ns - 1`` (measured position,
            FIR velocity) with the command in force, plus the buffer of the last ``d`` commands sent
            (delay-augmented model).
        """
        Ns, d = self.settings.Ns, self.d
        k = Ns - 1
        s_m = np.r_[log.measured_position[k, :2], log.velocity["used"][k, :2]]
        U = log.commands[:, [1, 0]]                      # sent (phi_des, theta_des), (6.30) order
        s_pred = self.Ad @ s_m + self.Bd @ U[k - d]
        return np.concatenate([s_pred] + [U[Ns - 1 - i] for i in range(d)])

    # ------------------------------------------------------------------ one flight
    def fly(self, index: int, seedseq: np.random.SeedSequence) -> TrialRecord:
        """One flight (see the module docstring).

        Parameters
        ----------
        index : int
            The trial's index (recorded).
        seedseq : numpy.random.SeedSequence
            Its own generator ``default_rng(seedseq)``: start, disturbance, noise seeds.

        Returns
        -------
        TrialRecord
        """
        self.warm_up()
        st = self.settings
        t_start = time.perf_counter()
        rng = np.random.default_rng(seedseq)
        ang = rng.uniform(0.0, 2.0 * np.pi)
        rad = rng.uniform(*st.start_radius)
        p0 = rad * np.array([np.cos(ang), np.sin(ang)])
        F = rng.uniform(-st.disturbance, st.disturbance, 2) if st.disturbance > 0 else np.zeros(2)
        flight_seed = int(rng.integers(0, 2 ** 31 - 1))
        s0 = np.r_[p0 + self.noise.position * rng.standard_normal(2), 0.0, 0.0]   # hover at rest, measured
        plan = self.plan(s0)
        Ns, N, ni = st.Ns, st.N, st.inner_steps
        veh = self.vehicle()
        acc = plan.outer_accelerations if st.acceleration_feedforward else None
        x0 = hover_state((p0[0], p0[1], -st.altitude), st.yaw)
        kw = dict(noise=self.noise, packet_loss=st.loss(), disturbance=np.array([F[0], F[1], 0.0]),
                  deny_horizontal_in_open_loop=True, seed=flight_seed)

        def reference(u_inner):
            return two_stage_reference(plan.outer_states[:Ns], u_inner, -st.altitude, Ts=st.Ts, yaw=st.yaw,
                                       hold_steps=st.hold_steps, outer_accelerations=acc)

        log1 = simulate_flight(veh, reference(np.zeros((ni, 2))), x0, **kw)
        z = self.switching_state(log1)
        p9 = self.p9()
        rt = p9.realtime()
        c0 = time.perf_counter_ns()
        rt.call(z)                                       # the in-loop call: s_N, u written in place
        p9_ns = time.perf_counter_ns() - c0
        sol = rt.solution()
        if sol.optimal:
            u_inner, s_N = sol.u, sol.s_N
            predicted = p9.simulate(z, u_inner)[:, :2]
        else:                                            # cannot happen when the build-time check passed
            u_inner, s_N = np.zeros((ni, 2)), None
            predicted = p9.simulate(z, u_inner)[:, :2]
        log = simulate_flight(veh, reference(u_inner), x0, **kw)
        if not np.allclose(log.x[:Ns + 1], log1.x[:Ns + 1], rtol=0.0, atol=1e-12):
            raise SolverError("flight replay: the two passes differ before the switching time")
        hs = log.horizontal_state
        P = log.x[:, :2]
        radii = np.linalg.norm(P[:Ns], axis=1)
        pN = hs[N, :2].copy()
        inside_psts = bool(s_N is not None and _in_polygon(pN - s_N[:2], self.psts))
        return TrialRecord(
            index=int(index), start=p0, disturbance=F, flight_seed=flight_seed, s0=s0, r_Ns=plan.r_Ns,
            r_N=plan.r_N, planned_positions=plan.outer_states[:, :2].copy(), p4_certified=bool(plan.p4.strong_duality), p4_gap=float(plan.p4.gap),
            p4_method=str(plan.p4.method), planner_ms=plan.seconds * 1e3, switch_step=Ns,
            switch_time=Ns * st.Ts, switch_state_true=hs[Ns].copy(), switch_state_used=z,
            p9_status=sol.status, p9_backend=sol.backend, p9_us=p9_ns / 1e3, s_N=s_N,
            inner_commands=u_inner, attitude_commands=log.tilt_commands.copy(), predicted_inner=predicted, t=log.t.copy(), positions=P.copy(),
            attitude=log.x[:, [7, 6]].copy(), terminal_position=pN,
            switch_outside=bool(np.linalg.norm(hs[Ns, :2]) > st.denied_radius),
            success=bool(np.linalg.norm(pN) <= st.target_radius), inside_psts=inside_psts,
            entered_denied_early=bool(np.any(radii <= st.denied_radius)), min_outer_radius=float(radii.min()),
            flight_s=time.perf_counter() - t_start, p9_call=rt.path)

    # ------------------------------------------------------------------ export
    def to_dict(self) -> dict:
        """The ``problem_data`` of ``result.json``: timing, areas, weights, models, sets, (P9), identification."""
        st = self.settings
        p9 = self.p9()
        return to_jsonable({
            "Ts": st.Ts, "Ns": st.Ns, "N": st.N, "inner_steps": st.inner_steps, "hold_steps": st.hold_steps,
            "switch_time": st.switch_time, "terminal_time": st.terminal_time,
            "d1": st.denied_radius, "d2": st.target_radius, "d1_plan": self.d1_plan,
            "switch_margin": st.switch_margin, "altitude": st.altitude, "yaw": st.yaw,
            "Q": st.Q_matrix(), "R": st.R_matrix(), "A": self.A, "B": self.B, "Ad": self.Ad, "Bd": self.Bd,
            "delay_steps_model": self.d_model, "delay_steps_p9": self.d, "p9_states": int(self.Aa.shape[0]),
            "psts_set": st.set_kind, "psts_horizon": st.set_horizon, "psts_vertices": self.psts,
            "psts_halfwidths": _halfwidths(self.psts), "set_sizes": self.set_sizes,
            "target_polygon": None if p9.target is None else p9.target.vertices,
            "p9_margin": self.p9_margin, "p9_build": self.p9_build, "model": self.identification,
            "drag_feedforward": self.drag_feedforward, "start_radius": st.start_radius,
            "disturbance_max": st.disturbance, "build_s": self.build_seconds,
        })
