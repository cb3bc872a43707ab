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
from typing import TYPE_CHECKING, Any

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
    "ExecutorError": "twostage.parallel:ExecutorError",
    "PositionWarning": "twostage.config.positions:PositionWarning",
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

if TYPE_CHECKING:  # what IDEs and type checkers see (the same names as _EXPORTS: tests/test_api_names.py)
    from twostage.api import solve as solve
    from twostage.api import sweep as sweep
    from twostage.api import analyze_bat as analyze_bat
    from twostage.api import example as example
    from twostage.api import list_examples as list_examples
    from twostage.api import load_config as load_config
    from twostage.results import Result as Result
    from twostage.results import PartialResult as PartialResult
    from twostage.parallel import ExecutorError as ExecutorError
    from twostage.config.positions import PositionWarning as PositionWarning
    from twostage.jsonio import strip_volatile as strip_volatile
    from twostage.jsonio import VOLATILE_KEYS as VOLATILE_KEYS
    from twostage import defaults as defaults
    from twostage.linear.lti import LTISystem as LTISystem
    from twostage.linear.lti import double_integrator as double_integrator
    from twostage.linear.lti import discretize_zoh as discretize_zoh
    from twostage.qc2qp import solve_qc2qp as solve_qc2qp
    from twostage.qc2qp import solve_p4 as solve_p4
    from twostage.sets import Polytope as Polytope
    from twostage.sets import Zonotope as Zonotope
    from twostage.sets import PropagatedSets as PropagatedSets
    from twostage.timecostly import TimeCost as TimeCost
    from twostage.timecostly import TimeCostlyProblem as TimeCostlyProblem
    from twostage.timecostly import TimeCostlyResult as TimeCostlyResult
    from twostage.timecostly import solve_time_costly as solve_time_costly
    from twostage.denied import DeniedAreaProblem as DeniedAreaProblem
    from twostage.denied import Controller as Controller
    from twostage.denied import NominalController as NominalController
    from twostage.denied import RobustPlanController as RobustPlanController
    from twostage.denied import RobustMPCController as RobustMPCController
    from twostage.denied import UniformSampler as UniformSampler
    from twostage.denied import VertexSampler as VertexSampler
    from twostage.denied import SequenceSampler as SequenceSampler
    from twostage.denied import simulate_trial as simulate_trial
    from twostage.denied import run_monte_carlo as run_monte_carlo
    from twostage.denied.study import run_study as run_denied_area_study
    from twostage.denied.result import DeniedAreaResult as DeniedAreaResult
    from twostage.denied.study import make_controller_factory as make_controller_factory
    from twostage.denied.study import make_sampler as make_sampler
    from twostage.denied.examples import thesis_example as thesis_example
    from twostage.quadrotor import ExperimentSettings as ExperimentSettings
    from twostage.quadrotor import QuadrotorDeniedAreaProblem as QuadrotorDeniedAreaProblem
    from twostage.quadrotor import QuadrotorDeniedAreaResult as QuadrotorDeniedAreaResult
    from twostage.quadrotor import solve_quadrotor_denied_area as solve_quadrotor_denied_area
    from twostage.bat.study import BatResult as BatResult
    from twostage.campaign import load_campaign as load_campaign
    from twostage.campaign import run_campaign as run_campaign
    from twostage.campaign import run_sweep as run_sweep
    from twostage.campaign import summarize_campaign as summarize_campaign
    from twostage.campaign import CampaignResult as CampaignResult
    from twostage.parallel import make_executor as make_executor
    from twostage.parallel import run_tasks as run_tasks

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
    return sorted(__all__)
