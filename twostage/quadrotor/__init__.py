"""Chapter 6: quadrotor models, controllers, flight simulator, observer, identification, (P9), the experiment.

Modules (in dependency order): :mod:`~twostage.quadrotor.models` (rigid body), :mod:`~.integrate`
(RK4 blocks), :mod:`~.observer` (FIR, Luenberger, packet loss), :mod:`~.controllers` (gains, control
laws, vehicles), :mod:`~.flight` (references, sensors, :func:`~.flight.simulate_flight`), :mod:`~.sysid`
(horizontal model, ``W``, propagated sets), :mod:`~.p9` (the inner-stage QP; its result type in
:mod:`~.p9_solution`, the in-loop call in :mod:`~.p9_realtime`, timings in :mod:`~.p9_timing`), and the Section 6.4.7
experiment: :mod:`~.settings` -> :mod:`~.problem` -> :mod:`~.experiment` (the Monte Carlo) ->
:mod:`~.result`.

The experiment's public names are importable from here (loaded on first use, so that importing one
submodule, e.g. :mod:`~.p9`, does not import the whole experiment)::

    from twostage.quadrotor import ExperimentSettings, QuadrotorDeniedAreaProblem, solve_quadrotor_denied_area
    result = solve_quadrotor_denied_area(QuadrotorDeniedAreaProblem(ExperimentSettings()), trials=5)
    print(result.summary())
"""
from __future__ import annotations

from twostage._lazy import lazy_exports

#: public name -> submodule that defines it
_EXPORTS = {
    "ExperimentSettings": "settings",
    "Plan": "problem",
    "TrialRecord": "problem",
    "QuadrotorDeniedAreaProblem": "problem",
    "delay_augmented": "problem",
    "QuadrotorDeniedAreaResult": "result",
    "summarize_quadrotor_denied_area": "result",
    "solve_quadrotor_denied_area": "experiment",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
