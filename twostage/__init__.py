"""Two-stage optimal control toward a target inside a time-costly or denied area.

Implements S. Cheng, "Reaching a target within a GPS-denied or costly area: a two-stage
optimal control approach", M.S. thesis, University of Maryland, 2018. Equation numbers in
docstrings refer to it.

The front door::

    import twostage as ts

    result = ts.solve("thesis-ch4")          # an example name, a YAML path or a mapping
    print(result.summary())                  # what `twostage solve` prints
    data = result.to_dict()                  # what it writes to result.json
    figures = result.plot()                  # {file name: matplotlib Figure}
    result.save("out/")                      # result.json and the PNG figures

Everything below is importable from ``twostage`` (loaded on first use, so ``import twostage``
stays light).
"""
from __future__ import annotations

import importlib
from typing import Any

from twostage.errors import ConfigError, SolverError

__version__ = "0.1.0"

#: public name -> "module:attribute" (resolved lazily by __getattr__)
_EXPORTS = {
    # the front door
    "solve": "twostage.api:solve",
    "sweep": "twostage.api:sweep",
    "analyze_bat": "twostage.api:analyze_bat",
    "example": "twostage.api:example",
    "list_examples": "twostage.api:list_examples",
    "load_config": "twostage.api:load_config",
    "Result": "twostage.results:Result",
    "PartialResult": "twostage.results:PartialResult",
    "strip_volatile": "twostage.jsonio:strip_volatile",
    "VOLATILE_KEYS": "twostage.jsonio:VOLATILE_KEYS",
    "defaults": "twostage.defaults",
    # linear systems
    "LTISystem": "twostage.linear.lti:LTISystem",
    "double_integrator": "twostage.linear.lti:double_integrator",
    "discretize_zoh": "twostage.linear.lti:discretize_zoh",
    # Chapter 3: QC2QP
    "solve_qc2qp": "twostage.qc2qp:solve_qc2qp",
    "solve_p4": "twostage.qc2qp:solve_p4",
    # sets
    "Polytope": "twostage.sets:Polytope",
    "Zonotope": "twostage.sets:Zonotope",
    "PropagatedSets": "twostage.sets:PropagatedSets",
    # Chapter 4: time-costly area
    "TimeCost": "twostage.timecostly:TimeCost",
    "TimeCostlyProblem": "twostage.timecostly:TimeCostlyProblem",
    "TimeCostlyResult": "twostage.timecostly:TimeCostlyResult",
    "solve_time_costly": "twostage.timecostly:solve_time_costly",
    # Chapter 5: denied area
    "DeniedAreaProblem": "twostage.denied:DeniedAreaProblem",
    "Controller": "twostage.denied:Controller",
    "NominalController": "twostage.denied:NominalController",
    "RobustPlanController": "twostage.denied:RobustPlanController",
    "RobustMPCController": "twostage.denied:RobustMPCController",
    "UniformSampler": "twostage.denied:UniformSampler",
    "VertexSampler": "twostage.denied:VertexSampler",
    "SequenceSampler": "twostage.denied:SequenceSampler",
    "simulate_trial": "twostage.denied:simulate_trial",
    "run_monte_carlo": "twostage.denied:run_monte_carlo",
    "run_denied_area_study": "twostage.denied.study:run_study",
    "DeniedAreaResult": "twostage.denied.result:DeniedAreaResult",
    "make_controller_factory": "twostage.denied.study:make_controller_factory",
    "make_sampler": "twostage.denied.study:make_sampler",
    "thesis_example": "twostage.denied.examples:thesis_example",
    # Chapter 6: quadrotor
    "ExperimentSettings": "twostage.quadrotor:ExperimentSettings",
    "QuadrotorDeniedAreaProblem": "twostage.quadrotor:QuadrotorDeniedAreaProblem",
    "QuadrotorDeniedAreaResult": "twostage.quadrotor:QuadrotorDeniedAreaResult",
    "solve_quadrotor_denied_area": "twostage.quadrotor:solve_quadrotor_denied_area",
    # Chapter 2: bats
    "BatResult": "twostage.bat.study:BatResult",
    # campaigns
    "load_campaign": "twostage.campaign:load_campaign",
    "run_campaign": "twostage.campaign:run_campaign",
    "run_sweep": "twostage.campaign:run_sweep",
    "summarize_campaign": "twostage.campaign:summarize_campaign",
    "CampaignResult": "twostage.campaign:CampaignResult",
    # parallel execution
    "make_executor": "twostage.parallel:make_executor",
    "run_tasks": "twostage.parallel:run_tasks",
}

__all__ = ["ConfigError", "SolverError", "__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    target = _EXPORTS.get(name)
    if target is None:
        raise AttributeError(f"module 'twostage' has no attribute {name!r}")
    module, _, attr = target.partition(":")
    value = importlib.import_module(module)
    if attr:
        value = getattr(value, attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
