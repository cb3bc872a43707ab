"""The one defaults table shared by the Python API, the configuration schema and the command line.

Every default that a user can see (a constructor keyword, a YAML key left out, a command-line option
not given) is read from here, so that ``twostage.solve(config)``, ``RobustMPCController(problem)`` and
``twostage solve config.yaml`` behave the same.
"""
from __future__ import annotations

from types import MappingProxyType

__all__ = ["LIMITS", "CHOICES", "TIME_COSTLY_SOLVER", "DENIED_CONTROLLER", "DENIED_SIMULATION", "SWITCH_RULES", "PMPC_SOLVERS",
           "PMPC_SOLVER",
           "SWITCH_MARGIN", "RELATIVE_SWITCH_MARGIN", "CONFIG_MAX_BYTES", "CONFIG_MAX_DEPTH", "MEMORY_LIMIT_GB"]

#: Upper limits of the counts (a larger value is an error naming the key, not a hang or a crash).
LIMITS = MappingProxyType({
    "scan_points": 100_000,
    "steps": 1000,          # controller.Ns_max, controller.inner_steps
    "trials": 1_000_000,
    "workers": 1024,
    "tf_budget": 10_000_000,  # solver.tf_budget of time_costly
    "n_starts": 1000,         # starts of the robust MPC's sub-problems
})

#: ``solver`` section of ``time_costly`` (keywords of ``solve_time_costly``).
TIME_COSTLY_SOLVER = MappingProxyType({"tolerance": 1e-4, "scan_points": 200, "qc2qp_solver": "CLARABEL"})

#: Switching rules of the robust MPC: ``planned`` (the default, a safeguard beyond the thesis) and the
#: thesis's ``definition-5.2``.
SWITCH_RULES = ("planned", "definition-5.2")

#: Solvers of the robust MPC sub-problems (P-MPC(Ns)): ``fast`` (the batched interior point,
#: :class:`twostage.denied.fast_pmpc.FastPMPCSolver`, with the IPOPT/oracle fallback) and ``ipopt``
#: (:class:`twostage.denied.pmpc.PMPCSolver`).
PMPC_SOLVERS = ("fast", "ipopt")

#: The default ``controller.solver`` of ``robust_mpc`` (``RobustMPCController(solver=...)``): ``fast``, because it
#: makes the same decisions as IPOPT (``twostage bench pmpc``, benchmarks/README.md: the same switch steps and
#: Ns* at every step; plan costs within 7e-7 relative on the embedded examples) at a fraction of the time.  The
#: boundary point r_s of a plan is not unique (the plan's cost does not depend on it), so the two solvers may
#: report different, equally valid, r_s; ``solver: ipopt`` gives the earlier path.
PMPC_SOLVER = "fast"

#: The allowed values of every option that names a solver, a sampler, a rule or a type (the one table; the YAML
#: schema and the Python functions check them with :func:`twostage.options.check_option`).
CHOICES = MappingProxyType({
    "qc2qp_solver": ("CLARABEL", "SCS"),             # solver.qc2qp; solve_time_costly(qc2qp_solver=)
    "switch_rule": SWITCH_RULES,                    # controller.switch_rule; RobustMPCController(switch_rule=)
    "pmpc_solver": PMPC_SOLVERS,                    # controller.solver; RobustMPCController(solver=)
    "nlp_solver": ("ipopt", "sqpmethod"),           # RobustMPCController(nlp_solver=)
    "controller_type": ("robust_mpc", "robust_plan", "nominal"),   # controller.type
    "sampler": ("uniform", "vertex", "both"),       # simulation.sampler ("both": one Monte Carlo per sampler)
    "preset": ("double_integrator",),               # dynamics.preset
})

#: ``controller`` section of ``denied_area`` (and the controllers' keywords).
DENIED_CONTROLLER = MappingProxyType({"Ns_max": 30, "inner_steps": 5, "switch_rule": "planned", "feedback": True})

#: The thesis's near-boundary switch: ``d1 <= |x_s,p|_{D_p} <= d1 + margin``, with the margin absolute when
#: given (``simulation.switch_margin``) and otherwise RELATIVE_SWITCH_MARGIN x the area radius (1.5 for the
#: thesis's d1 = 4). SWITCH_MARGIN is the thesis's absolute value.
SWITCH_MARGIN = 1.5
RELATIVE_SWITCH_MARGIN = 0.375

#: ``simulation`` section of ``denied_area``.
DENIED_SIMULATION = MappingProxyType({"trials": 100, "seed": 0, "sampler": "uniform", "workers": 1,
                                      "switch_margin": None, "compare_nominal": False,
                                      "compare_rules": False})

#: Configuration files larger than this are refused before parsing.
CONFIG_MAX_BYTES = 5 * 1024 * 1024
#: Deepest nesting of mappings and lists a configuration may have.
CONFIG_MAX_DEPTH = 12

#: Largest memory a run may be estimated to need before it starts (twostage.workload; $TWOSTAGE_MEMORY_LIMIT_GB).
MEMORY_LIMIT_GB = 4.0
