"""Velocity estimation of Section 6.2.3.3 and 6.4.1: Luenberger observer, differences, FIR filter, packet loss.

Luenberger observer (6.21)-(6.26)
---------------------------------
Linear hover model (6.18) ``s' = A s + B u + gbar`` (from :func:`~twostage.quadrotor.models.hover_linearization`,
state ``s = [r, r', eta, eta']`` - the ordering of (6.19)-(6.22)), ``u = w**2`` (rpm^2), output
``q = C s`` (6.21)-(6.22): positions and Euler angles.  Zero-order hold with sample time ``Ts`` (6.23) gives
``A^D, B^D, gbar^D`` and the observer (6.25)

    s^_{k+1} = A^D s^_k + B^D u_k + L (q_k - C s^_k) + gbar^D,

with ``L`` placing ``eig(A^D - L C)`` at (6.26) ``[0.7 0.7 0.2 0.05 0.05 0.05 0.5 0.5 0.5 0.4 0.4 0.4]``.
The list is read in the state order of (6.19): position poles ``(0.7, 0.7, 0.2)`` for ``x, y, z``, angle
poles ``0.05``, velocity poles ``0.5``, angle-rate poles ``0.4``.  ``L`` is designed channel by channel:
each measured coordinate corrects itself and its derivative only (``x -> (x, x')``, ..., ``psi ->
(psi, psi')``), the gains of each 2x2 pair by :func:`scipy.signal.place_poles` on the dual of its block of
``A^D``.  ``A^D`` is block triangular in these pairs (angles drive velocities through ``x'' = -g phi``,
``y'' = g theta``, never the reverse), so ``eig(A^D - L C)`` is exactly the union of the pair poles -
the list (6.26).  (A full 12x6 robust placement, e.g. ``place_poles(..., method="YT")``, reaches the
same spectrum but couples the axes and does not converge to its robustness criterion here.)  The velocity estimate at sample ``k`` is the
block ``s^_k[3:6]`` (computed from data up to ``k - 1``, i.e. the one-step prediction of (6.25)).

With the sample time ``Ts = 0.02 s`` the gains are ``(1.25, 14.25 1/s)`` for ``x`` and ``y``
(poles 0.7, 0.5), ``(1.75, 38 1/s)`` for ``z`` (0.2, 0.5) and ``(1.1, 15 1/s)`` for the angles
(0.05, 0.4).  The ``z`` channel is therefore nearly as sensitive to position noise as a difference
(``1/Ts = 50 1/s``).  The model (6.18) has no external force: a constant disturbance force biases the
velocity estimate (and, through the position PD, the hover offset).

Packet loss (6.2.5, Fig. 6.4)
-----------------------------
:class:`PacketLoss` draws loss flags per channel (i.i.d. or bursty, a two-state Markov chain); a lost
packet is replaced by the last received one (:func:`hold_last`), as Simulink does.  Finite differences of
held positions give zero and then a doubled (tripled, ...) difference - the spikes of Fig. 6.6.  The
observer can either be fed the held values as (6.25) literally does (a stale measurement is then an
innovation error, filtered by ``L``), or - knowing that the packet was lost - skip the correction of the
lost outputs for that step (``received`` argument of :meth:`LuenbergerObserver.step`), which removes
the spike altogether.

Finite differences and the FIR filter (6.32)
--------------------------------------------
:func:`finite_difference_velocity` and :func:`fir_velocity` (taps ``0.5, 0.3, 0.15, 0.05`` of (6.32),
applied to the differences; group delay ``0.5 + 0.75 = 1.25`` samples).  :func:`spike_ratio` and
:func:`estimation_lag` are the two figures of merit of Fig. 6.6 (spikes and lag).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import place_poles

from twostage import values as v
from twostage.errors import ConfigError
from twostage.linear import discretize_zoh
from twostage.quadrotor.models import NX, QuadrotorParams, hover_linearization

__all__ = [
    "THESIS_OBSERVER_POLES",
    "THESIS_FIR_TAPS",
    "OUTPUT_MATRIX",
    "LuenbergerObserver",
    "PacketLoss",
    "hold_last",
    "finite_difference_velocity",
    "fir_velocity",
    "spike_ratio",
    "estimation_lag",
]

THESIS_OBSERVER_POLES = np.array([0.7, 0.7, 0.2, 0.05, 0.05, 0.05, 0.5, 0.5, 0.5, 0.4, 0.4, 0.4])
"""Eigenvalues of ``A^D - L C`` (6.26)."""

THESIS_FIR_TAPS = np.array([0.5, 0.3, 0.15, 0.05])
"""FIR ``0.5 + 0.3 z^-1 + 0.15 z^-2 + 0.05 z^-3`` (6.32) applied to position differences."""

_CHANNELS = ((0, 3), (1, 4), (2, 5), (6, 9), (7, 10), (8, 11))
"""(measured coordinate, its derivative) pairs: x, y, z, theta, phi, psi."""

OUTPUT_MATRIX = np.zeros((6, NX))
OUTPUT_MATRIX[[0, 1, 2, 3, 4, 5], [0, 1, 2, 6, 7, 8]] = 1.0
"""``C`` of (6.22): positions and Euler angles, (6, 12)."""


@dataclass(frozen=True)
class LuenbergerObserver:
    """Discrete Luenberger observer (6.25).

    Attributes (shapes)
    -------------------
    Ad (12, 12), Bd (12, 4), gd (12,) : ZOH discretization (6.23) of (6.18) with sample time ``Ts``.
    C (6, 12) : (6.22).  L (12, 6) : observer gain.  Ts : sample time (s).
    """

    Ad: np.ndarray
    Bd: np.ndarray
    gd: np.ndarray
    C: np.ndarray
    L: np.ndarray
    Ts: float

    @classmethod
    def design(cls, params: QuadrotorParams, Ts: float = 0.02,
               poles=THESIS_OBSERVER_POLES) -> "LuenbergerObserver":
        """Discretize (6.18) by (6.23) and place ``eig(A^D - L C)`` at ``poles`` (default (6.26))."""
        Ts = v.positive_scalar(Ts, "Ts")
        poles = v.vector(poles, "poles", NX)
        if np.any(np.abs(poles) >= 1.0):
            raise ConfigError("poles: observer poles must lie inside the unit circle")
        A, B, gbar = hover_linearization(params)
        Ad, Bd = discretize_zoh(A, B, Ts)
        _, gd = discretize_zoh(A, gbar[:, None], Ts)
        C = OUTPUT_MATRIX.copy()
        L = np.zeros((NX, 6))
        for j, (i_out, i_der) in enumerate(_CHANNELS):
            idx = [i_out, i_der]
            A2 = Ad[np.ix_(idx, idx)]
            C2 = np.array([[1.0, 0.0]])
            pair = poles[[i_out, i_der]]
            if np.isclose(pair[0], pair[1]):
                raise ConfigError(f"poles: the pair {pair} of channel {j} must be distinct")
            L2 = np.asarray(place_poles(A2.T, C2.T, pair).gain_matrix).T     # (2, 1)
            L[idx, j] = L2[:, 0]
        return cls(Ad, Bd, gd[:, 0], C, L, Ts)

    @property
    def error_matrix(self) -> np.ndarray:
        """``A^D - L C`` (12, 12); its eigenvalues are the placed poles."""
        return self.Ad - self.L @ self.C

    def step(self, s_hat: np.ndarray, q: np.ndarray, u: np.ndarray,
             received: np.ndarray | None = None) -> np.ndarray:
        """One step of (6.25): ``s_hat`` (12,), measurement ``q`` (6,), ``u = w**2`` (4,) -> (12,).

        ``received`` (6,) bool, optional: outputs whose packet was lost get no correction (their
        innovation is set to zero, i.e. a pure model prediction for that step).  Without it every
        entry of ``q`` is used as given (e.g. a held value), as in (6.25).
        """
        innov = q - self.C @ s_hat
        if received is not None:
            innov = np.where(received, innov, 0.0)
        return self.Ad @ s_hat + self.Bd @ u + self.L @ innov + self.gd

    def run(self, Q: np.ndarray, U: np.ndarray, s0: np.ndarray | None = None) -> np.ndarray:
        """Run (6.25) over measurements ``Q`` (K, 6) and inputs ``U`` (K, 4) (``u = w**2``).

        Returns the estimates ``S`` (K + 1, 12) with ``S[k]`` based on data up to ``k - 1``
        (``S[0] = s0``, default: the first measurement with zero rates).
        """
        Q = v.finite_array(Q, "Q", ndim=2)
        U = v.finite_array(U, "U", ndim=2)
        if Q.shape[1] != 6 or U.shape != (Q.shape[0], 4):
            raise ConfigError(f"Q, U: expected shapes (K, 6) and (K, 4), got {Q.shape}, {U.shape}")
        s = self.initial_state(Q[0]) if s0 is None else v.vector(s0, "s0", NX)
        S = np.empty((Q.shape[0] + 1, NX))
        S[0] = s
        F, G = self.error_matrix, self.L
        for k in range(Q.shape[0]):
            s = F @ s + self.Bd @ U[k] + G @ Q[k] + self.gd
            S[k + 1] = s
        return S

    def initial_state(self, q0) -> np.ndarray:
        """(12,) estimate from one measurement ``q0`` (6,): measured positions/angles, zero rates."""
        s = np.zeros(NX)
        s[[0, 1, 2, 6, 7, 8]] = v.vector(q0, "q0", 6)
        return s


@dataclass(frozen=True)
class PacketLoss:
    """Random packet loss on a link (Fig. 6.4): stationary loss ``probability``, bursts of mean length
    ``mean_burst`` samples (two-state Markov chain; ``mean_burst = 1`` is i.i.d. Bernoulli loss)."""

    probability: float = 0.1
    mean_burst: float = 1.0

    def __post_init__(self) -> None:
        p = float(self.probability)
        if not 0.0 <= p < 1.0:
            raise ConfigError(f"probability: must be in [0, 1), got {self.probability!r}")
        if float(self.mean_burst) < 1.0:
            raise ConfigError(f"mean_burst: must be >= 1, got {self.mean_burst!r}")
        if p > 0 and p / (self.mean_burst * (1.0 - p)) > 1.0:
            raise ConfigError("probability, mean_burst: inconsistent (loss onset probability > 1)")

    def flags(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n,) bool, ``True`` = packet lost."""
        p = float(self.probability)
        if p == 0.0 or n == 0:
            return np.zeros(n, dtype=bool)
        if self.mean_burst == 1.0:
            return rng.random(n) < p
        p_end = 1.0 / self.mean_burst                 # P(lost -> received)
        p_start = p * p_end / (1.0 - p)               # P(received -> lost), stationary loss p
        r = rng.random(n)
        out = np.empty(n, dtype=bool)
        lost = bool(rng.random() < p)
        for k in range(n):
            lost = (r[k] >= p_end) if lost else (r[k] < p_start)
            out[k] = lost
        return out


def hold_last(values: np.ndarray, lost: np.ndarray) -> np.ndarray:
    """Replace lost samples by the last received one (Simulink's hold, Fig. 6.4(A)).

    Parameters
    ----------
    values : ndarray
        (K, ...) samples; the first one is always taken as received.
    lost : ndarray
        (K,) bool, True where the packet was lost.

    Returns
    -------
    ndarray
        (K, ...) the held values.
    """
    values = np.asarray(values, dtype=float)
    lost = np.asarray(lost, dtype=bool).copy()
    if lost.shape != values.shape[:1]:
        raise ConfigError(f"lost: expected shape {values.shape[:1]}, got {lost.shape}")
    if lost.size:
        lost[0] = False
    idx = np.where(~lost, np.arange(lost.size), 0)
    idx = np.maximum.accumulate(idx)
    return values[idx]


def finite_difference_velocity(P: np.ndarray, Ts: float) -> np.ndarray:
    """Backward differences ``v_k = (p_k - p_{k-1}) / Ts``, ``v_0 = 0``.

    Parameters
    ----------
    P : ndarray
        (K, d) positions.
    Ts : float
        Sample time (s).

    Returns
    -------
    ndarray
        (K, d) velocities.
    """
    P = v.finite_array(P, "P")
    Ts = v.positive_scalar(Ts, "Ts")
    V = np.zeros_like(P)
    V[1:] = np.diff(P, axis=0) / Ts
    return V


def fir_velocity(P: np.ndarray, Ts: float, taps=THESIS_FIR_TAPS) -> np.ndarray:
    """FIR-filtered differences (6.32): ``v_k = sum_j taps_j (p_{k-j} - p_{k-j-1}) / Ts``.

    Differences before the first sample are taken as zero.

    Parameters
    ----------
    P : ndarray
        (K, d) positions.
    Ts : float
        Sample time (s).
    taps : array_like
        Filter taps, newest difference first (default the thesis's).

    Returns
    -------
    ndarray
        (K, d) velocities.
    """
    D = finite_difference_velocity(P, Ts)
    taps = v.vector(taps, "taps")
    out = np.zeros_like(D)
    for j, c in enumerate(taps):
        out[j:] += c * D[: D.shape[0] - j]
    return out


def spike_ratio(v_true: np.ndarray, v_a: np.ndarray, v_b: np.ndarray) -> float:
    """Size of the spikes of one estimate relative to another (Fig. 6.6).

    Parameters
    ----------
    v_true, v_a, v_b : ndarray
        True velocity and two estimates, same shape.

    Returns
    -------
    float
        ``max |v_a - v_true| / max |v_b - v_true|`` over all samples and axes.
    """
    ea = np.max(np.abs(np.asarray(v_a) - np.asarray(v_true)))
    eb = np.max(np.abs(np.asarray(v_b) - np.asarray(v_true)))
    return float(ea / eb) if eb > 0 else np.inf


def estimation_lag(reference: np.ndarray, estimate: np.ndarray, max_lag: int = 20) -> int:
    """Lag (samples) maximising the cross-correlation of ``estimate`` against ``reference``.

    For each lag in ``[-max_lag, max_lag]`` the Pearson correlation of the overlapping parts is used (so
    the varying overlap length does not bias the peak).

    Parameters
    ----------
    reference, estimate : ndarray
        1-D signals of the same length.
    max_lag : int

    Returns
    -------
    int
        The lag; positive: the estimate is delayed.
    """
    r = np.asarray(reference, dtype=float).ravel()
    e = np.asarray(estimate, dtype=float).ravel()
    if r.shape != e.shape or r.size <= 2 * max_lag:
        raise ConfigError("reference, estimate: need equal lengths longer than 2 * max_lag")
    n = r.size
    best, best_lag = -np.inf, 0
    for lag in range(-max_lag, max_lag + 1):
        a, b = (r[: n - lag], e[lag:]) if lag >= 0 else (r[-lag:], e[: n + lag])
        a, b = a - a.mean(), b - b.mean()
        den = np.linalg.norm(a) * np.linalg.norm(b)
        c = np.dot(a, b) / den if den > 0 else -np.inf
        if c > best:
            best, best_lag = c, lag
    return int(best_lag)
