"""Settings of the Section 6.4.7 experiment: the defaults table of ``problem: quadrotor_denied_area``.

:class:`ExperimentSettings` holds everything a configuration sets, with the thesis's values as
defaults; :data:`SIMULATION` the defaults of the Monte Carlo options (``simulation.trials/seed/workers``)
and :data:`CONFIG_KEYS` the configuration's sections and keys.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from twostage.jsonio import to_jsonable
from twostage.quadrotor.flight import SensorNoise
from twostage.quadrotor.observer import PacketLoss

__all__ = ["PROBLEM", "CONFIG_KEYS", "NOISE_FIELDS", "SIMULATION", "ExperimentSettings"]

#: The ``problem:`` type name.
PROBLEM = "quadrotor_denied_area"

#: section -> (required keys, optional keys); top level under ``""``.
CONFIG_KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "": (("problem", "timing", "areas", "weights"),
         ("model", "perturbation", "planner", "inner", "outer", "simulation")),
    "timing": (("Ts", "switch_time", "terminal_time"), ("hold_time",)),
    "areas": (("denied_radius", "target_radius"), ("altitude", "yaw")),
    "weights": (("Q", "R"), ()),
    "model": ((), ("source", "delay", "delay_compensation", "identification")),
    "model.identification": ((), ("duration", "seed", "excitation")),
    "perturbation": ((), ("set", "set_horizon", "velocity")),
    "planner": ((), ("solver", "switch_margin", "qc2qp")),
    "inner": ((), ("facets", "backend", "plugin")),
    "outer": ((), ("acceleration_feedforward", "drag_feedforward")),
    "simulation": ((), ("trials", "seed", "workers", "start_radius", "noise", "disturbance", "packet_loss")),
}

#: Keys of ``simulation.noise`` (the fields of :class:`~twostage.quadrotor.flight.SensorNoise`).
NOISE_FIELDS = ("position", "attitude", "rotor", "imu_angle", "imu_rate", "vertical_speed")

#: Defaults of the Monte Carlo options: ``simulation.trials``, ``simulation.seed``, ``simulation.workers``.
SIMULATION = MappingProxyType({"trials": 50, "seed": 0, "workers": 1})


@dataclass(frozen=True)
class ExperimentSettings:
    """Everything a configuration sets (units: s, m, rad, N); defaults are the thesis's values.

    Attributes
    ----------
    Ts, switch_time, terminal_time, hold_time : float
        ``timing``: sample time, switching time ``Ns Ts``, terminal time ``N Ts``, closed-loop hold after ``N``.
    denied_radius, target_radius, altitude, yaw : float
        ``areas``: radii ``d1``, ``d2`` of the denied and target circles at the origin; flight altitude
        (m, up) and yaw (rad).
    Q, R : tuple
        ``weights`` (6.43): ``Q`` diagonal (4,) or full 4x4 (nested tuples), ``R`` 2x2.
    model_source, delay, delay_compensation : str, str or int, str
        ``model``: planner model ``identified`` (from the nonlinear truth) or ``thesis`` (6.42); input
        delay ``"auto"`` (searched) or samples; ``augment`` (delay-augmented (P9)) or ``none``.
    ident_duration, ident_seed, excitation : float, int, float
        ``model.identification``: flight length (s), seed, tilt-step amplitude (rad).
    set_kind, set_horizon, residual_velocity : str, int, str
        ``perturbation``: PSTS ``approximate`` (6.35) or ``exact`` (5.15), its horizon (steps), and the
        velocity of the residuals (``fir`` measured, ``truth``).
    planner_solver, switch_margin, qc2qp : str, float, str
        ``planner``: ``algorithm1`` or ``dual_newton``, planned switching radius ``d1 + switch_margin``,
        conic solver of (P4-1).
    facets, backend, plugin : int, str, str
        ``inner``: target polygon facets of (P9), its backend and QP plugin.
    acceleration_feedforward, drag_feedforward : bool, str or float
        ``outer``: the plan's accelerations as feed-forward; drag feed-forward (``"identified"`` or 1/s).
    start_radius, noise, disturbance, packet_loss : tuple, str or tuple, float, float
        ``simulation``: start radius range (m), sensor noise (``"default"``, ``"none"`` or
        ``((field, std), ...)``), max horizontal disturbance force per axis (N), packet-loss probability.
    """

    Ts: float = 0.02
    switch_time: float = 1.5
    terminal_time: float = 2.5
    hold_time: float = 0.5
    denied_radius: float = 1.5
    target_radius: float = 0.6
    altitude: float = 1.0
    yaw: float = 0.0
    Q: tuple = (1.0, 1.0, 10.0, 10.0)            # diagonal or full 4x4 (as nested tuples)
    R: tuple = ((1.0, 0.0), (0.0, 1.0))
    model_source: str = "identified"              # identified | thesis
    delay: Any = "auto"                           # "auto" | int
    delay_compensation: str = "augment"           # augment | none
    ident_duration: float = 60.0
    ident_seed: int = 0
    excitation: float = 0.05
    set_kind: str = "approximate"                 # approximate (6.35) | exact (5.15)
    set_horizon: int = 25
    residual_velocity: str = "fir"                # fir | truth
    planner_solver: str = "algorithm1"            # algorithm1 | dual_newton
    switch_margin: float = 0.1
    qc2qp: str = "CLARABEL"
    facets: int = 16
    backend: str = "compiled"
    plugin: str = "daqp"
    acceleration_feedforward: bool = True
    drag_feedforward: Any = "identified"          # "identified" | number (1/s)
    start_radius: tuple = (2.5, 3.5)
    noise: Any = "default"                        # "default" | "none" | {field: std}
    disturbance: float = 0.05                     # max |F| per horizontal axis (N)
    packet_loss: float = 0.0

    @property
    def Ns(self) -> int:
        """Switching sample ``Ns``."""
        return int(round(self.switch_time / self.Ts))

    @property
    def N(self) -> int:
        """Terminal sample ``N``."""
        return int(round(self.terminal_time / self.Ts))

    @property
    def inner_steps(self) -> int:
        """``N - Ns``."""
        return self.N - self.Ns

    @property
    def hold_steps(self) -> int:
        """Closed-loop samples after ``N``."""
        return int(round(self.hold_time / self.Ts))

    def Q_matrix(self) -> np.ndarray:
        """``Q`` as a (4, 4) array."""
        Q = np.asarray(self.Q, dtype=float)
        return np.diag(Q) if Q.ndim == 1 else Q

    def R_matrix(self) -> np.ndarray:
        """``R`` as a (2, 2) array."""
        return np.asarray(self.R, dtype=float)

    def sensor_noise(self) -> SensorNoise:
        """The :class:`~twostage.quadrotor.flight.SensorNoise` of ``noise``."""
        if self.noise == "default":
            return SensorNoise()
        if self.noise == "none":
            return SensorNoise.none()
        return replace(SensorNoise(), **dict(self.noise))

    def loss(self) -> PacketLoss | None:
        """The :class:`~twostage.quadrotor.observer.PacketLoss` of every link, or None without loss."""
        return PacketLoss(self.packet_loss) if self.packet_loss > 0 else None

    def to_dict(self) -> dict:
        """Every field plus ``Ns``, ``N``, ``inner_steps``, ``hold_steps`` (strict JSON; the ``settings``
        of ``result.json``)."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["noise"] = self.noise if isinstance(self.noise, str) else dict(self.noise)
        d.update(Ns=self.Ns, N=self.N, inner_steps=self.inner_steps, hold_steps=self.hold_steps)
        return to_jsonable(d)
