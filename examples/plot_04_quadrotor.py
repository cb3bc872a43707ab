"""
The quadrotor flight (Chapter 6)
================================

The thesis's Section 6.4 experiment, simulated: a nonlinear Ar.Drone model (Newton-Euler
(6.1)-(6.7), noise, a random disturbance force, optionally packet loss) flies from a random start
toward a target inside a denied circle. The outer stage follows the (EP5) plan with the position
controller; at the switching time the inner stage takes over *without position measurements* and
sends the open-loop attitude commands of the QP (P9), which is generated as C code and compiled at
first use. The planner's model is identified from flights of the nonlinear truth (6.39)-(6.42), and
the perturbation set ``W`` from the residuals (6.33)-(6.35).

Chapter 6 is in SI units: positions in m, time in s, forces in N, rotor speeds in rpm, angles in rad.

``twostage solve --example thesis-ch6`` flies 50 flights with 60 s identification flights; here 2
flights with 20 s identification flights keep the example short.
"""

# %%
import twostage as ts

config = ts.example("thesis-ch6")                      # the embedded example, as a dict
config["model"]["identification"]["duration"] = 20    # s per identification flight (thesis example: 60)
flights = ts.solve(config, trials=2)
print(flights)

# %%
# The summary: targets reached, switches outside the denied area, the planner's and the (P9)
# solver's times, and the identified model.
print(flights.summary())

# %%
# Figures
# -------
# One flight in the horizontal plane (as thesis Fig. 6.11), all flights, the terminal errors, the
# attitude commands of the inner stage (Fig. 6.12) and the states over time.
_figures = flights.plot()
trajectory = _figures["fig6_11_trajectory.png"]

# %%
all_flights = _figures["fig6_11_all_trials.png"]

# %%
attitude = _figures["fig6_12_attitude.png"]

# %%
series = _figures["time_series.png"]
