"""Temporary: the names of the former ``twostage/denied/core.py``, now split into
:mod:`~twostage.denied.problem`, :mod:`~twostage.denied.oracle`, :mod:`~twostage.denied.pmpc`,
:mod:`~twostage.denied.controllers` and :mod:`~twostage.denied.examples`.

Kept only while the configuration, campaign and bench modules (and their tests) still import
``twostage.denied.core``; import from :mod:`twostage.denied` instead.  Delete this file then.
"""
from twostage.denied.controllers import Controller, NominalController, RobustMPCController, RobustPlanController, StepPlan
from twostage.denied.examples import example_3d, thesis_example
from twostage.denied.oracle import FeasibilityResult, feasibility_oracle
from twostage.denied.pmpc import PMPCSolver, SubproblemResult
from twostage.denied.problem import (BACKOFF, IPOPT_DEFAULTS, IPOPT_WARM, SQP_DEFAULTS, DeniedAreaProblem, NominalPlan,
                                     OuterTerms, P7Result)

__all__ = ["DeniedAreaProblem", "OuterTerms", "BACKOFF", "thesis_example", "example_3d", "NominalPlan", "P7Result",
           "SubproblemResult", "FeasibilityResult", "feasibility_oracle", "PMPCSolver", "StepPlan", "Controller",
           "NominalController", "RobustPlanController", "RobustMPCController", "IPOPT_DEFAULTS", "IPOPT_WARM",
           "SQP_DEFAULTS"]
