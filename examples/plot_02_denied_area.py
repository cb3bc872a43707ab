"""
Your own denied area: a robust-MPC Monte Carlo (Chapter 5)
==========================================================

Inside a *denied* area there is no position feedback: once the vehicle switches to the inner
stage it flies open loop, while every step is perturbed, ``x_{k+1} = A^D x_k + B^D u_k + w_k`` with
``w_k`` anywhere in a polytope ``W`` (5.6)-(5.7). The robust variable-horizon MPC of Section 5.4
plans, at every step, a switching time ``Ns`` and states such that the whole *predicted set of
switching states* (PSSS, ``r_Ns + W^o``) lies outside the denied area and the *predicted set of
terminal states* (PSTS, ``r_N + W^i``) inside the target (P-MPC). The nominal controller (5.5)
plans once with the unperturbed model (EP5) and often switches inside or misses.

Here: a damped double integrator, an elliptic denied area, a box ``W`` - given as a mapping in the
format of a ``denied_area`` YAML file (see the configuration reference) - simulated for a few trials
with both controllers on the same perturbation sequences. ``twostage solve --example thesis-ch5
--trials 100`` runs the thesis's Section 5.5 study.

Chapter 5 is nondimensional except for the sampling time ``Ts`` (seconds); positions are in
whatever unit ``A``, ``B`` and the areas share.
"""

# %%
# The configuration
# -----------------
import twostage as ts

config = {
    "problem": "denied_area",
    # x' = A x + B u, state [x_p; x_v], with linear drag 0.5; zero-order hold with Ts = 0.1 s (5.2)
    "dynamics": {"A": [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -0.5, 0], [0, 0, 0, -0.5]],
                 "B": [[0, 0], [0, 0], [1, 0], [0, 1]], "Ts": 0.1},
    "weights": {"Q": 0.5, "R": 1},
    # denied area |x_p|_{D_p} <= 3 and target |x_p|_{D_p} <= 1.5 with D_p = diag(1, 2): ellipses
    "areas": {"D_p": [1, 2], "d1": 3, "d2": 1.5},
    "x0": [7, -2, 0, 3],
    # W = [-0.05, 0.05]^2 x [-0.1, 0.1]^2: position and velocity perturbations per step
    "perturbation": {"box": [0.05, 0.05, 0.1, 0.1]},
    "controller": {"type": "robust_mpc", "Ns_max": 15, "inner_steps": 5},
    # 3 trials (the thesis ran 100), perturbations uniform in W, and the nominal controller (5.5)
    # on the same seeds for comparison
    "simulation": {"trials": 3, "seed": 1, "sampler": "uniform", "compare_nominal": True},
}
study = ts.solve(config)
print(study)

# %%
# The summary
# -----------
# Success means: switched outside the denied area *and* reached the target. ``false infeasible``
# counts sub-problems that the NLP solver called infeasible although the exact feasibility test of
# (5.41)-(5.44) found a witness (never trusted: they are re-solved). The last lines recheck every
# recorded step against the dynamics and ``W``.
print(study.summary())

# %%
# One trial, step by step
# -----------------------
# Every trial's states, controls and perturbations are kept (``study.runs[i].mc.records``, a
# :class:`twostage.denied.simulation.TrialRecord` each), so anything can be recomputed:
rec = study.runs[0].mc.records[0]
print(rec.controller, "- switched at step", rec.switch_step, "because:", rec.switch_reason)
print("switch distance |x_s,p|_D_p - d1 =", round(rec.switch_distance, 4),
      "; terminal |x_N,p|_D_p =", round(rec.terminal_norm, 4), "(d2 = 1.5)")

# %%
# Figures
# -------
# The featured robust-MPC trial with its PSSS and PSTS (as thesis Fig. 5.5), every plan it made
# (Fig. 5.6), all trials of both controllers (Fig. 5.8 and Fig. 5.1), and the states and controls
# over time.
_figures = study.plot()
trial = _figures["fig5_5_trial.png"]

# %%
plans = _figures["fig5_6_plans.png"]

# %%
all_trials = _figures["fig5_8_all_trials.png"]

# %%
nominal = _figures["fig5_1_nominal.png"]

# %%
series = _figures["time_series.png"]
