"""Target reaching inside a denied area (thesis Chapter 5): no measurement after the switch, perturbed
dynamics ``x_{k+1} = A^D x_k + B^D u_k + w_k`` with ``w_k`` in a polytope ``W``.

Modules, in the order data flows:

* :mod:`~twostage.denied.problem` - :class:`DeniedAreaProblem` (data, sets, the nominal plan (EP5),
  the inner-stage plan (P7));
* :mod:`~twostage.denied.oracle` - the solver-independent feasibility test of a switching time;
* :mod:`~twostage.denied.pmpc` - the robust MPC sub-problem (P-MPC(Ns)) / robust plan (P8) and its
  confirmed solver :class:`PMPCSolver`;
* :mod:`~twostage.denied.controllers` - :class:`Controller`, :class:`NominalController`,
  :class:`RobustPlanController`, :class:`RobustMPCController`;
* :mod:`~twostage.denied.simulation` - samplers, :func:`simulate_trial`, :func:`run_monte_carlo`;
* :mod:`~twostage.denied.study` / :mod:`~twostage.denied.result` - the Chapter 5 study
  (:func:`run_study`) and its :class:`DeniedAreaResult` (``result.json``, summary, figures);
* :mod:`~twostage.denied.examples` - :func:`thesis_example`, :func:`example_3d`.
"""
from twostage.denied.controllers import (Controller, NominalController, RobustMPCController, RobustPlanController,
                                         StepPlan)
from twostage.denied.examples import example_3d, thesis_example
from twostage.denied.oracle import (FeasibilityCertificate, FeasibilityResult, feasibility_oracle,
                                    switching_feasibility)
from twostage.denied.pmpc import PMPCSolver, SubproblemResult
from twostage.denied.problem import (BACKOFF, IPOPT_DEFAULTS, IPOPT_WARM, SQP_DEFAULTS, DeniedAreaProblem,
                                     NominalPlan, OuterTerms, P7Result)
from twostage.denied.result import DeniedAreaResult, DeniedRun, summarize_denied_area
from twostage.denied.simulation import (MonteCarloInterrupted, MonteCarloResult, SequenceSampler, TrialRecord,
                                        UniformSampler, VertexSampler, check_record, run_monte_carlo,
                                        simulate_trial, summarize, trial_rngs)
from twostage.denied.study import controller_label, make_controller_factory, make_sampler, run_study

__all__ = [
    "DeniedAreaProblem", "NominalPlan", "P7Result", "OuterTerms", "BACKOFF", "IPOPT_DEFAULTS", "IPOPT_WARM",
    "SQP_DEFAULTS",
    "FeasibilityResult", "FeasibilityCertificate", "feasibility_oracle", "switching_feasibility",
    "PMPCSolver", "SubproblemResult",
    "Controller", "NominalController", "RobustPlanController", "RobustMPCController", "StepPlan",
    "UniformSampler", "VertexSampler", "SequenceSampler", "TrialRecord", "MonteCarloResult",
    "MonteCarloInterrupted", "simulate_trial", "run_monte_carlo", "summarize", "trial_rngs", "check_record",
    "run_study", "make_controller_factory", "make_sampler", "controller_label", "DeniedAreaResult", "DeniedRun",
    "summarize_denied_area",
    "thesis_example", "example_3d",
]
