"""
The bat analysis on the synthetic data set (Chapter 2)
======================================================

The thesis's Chapter 2 recorded bats flying to a target (a tethered insect) inside a "denied area"
created by a ring of speakers that jam echolocation. ``twostage`` reads one CSV per trial
(``t, x, y, z`` in m at 200 Hz) and a trials file, applies the processing of Section 2.3, prints
Table 2.1, draws Fig. 2.4 per radius and compares each successful flight with the optimal 3-D
inner stage. The format is in :doc:`/bat`.

The package ships a **synthetic** data set (generated, not recorded: the thesis's data are not
public) so that the whole pipeline can be run; ``twostage bat --example`` is the same analysis.
"""

# %%
import twostage as ts

bats = ts.analyze_bat(example=True)
print(bats)

# %%
# Table 2.1 and the per-trial metrics:
print(bats.summary())

# %%
# Figures
# -------
# All trajectories for one radius of the denied area (as Fig. 2.4), and one successful flight
# against the optimal inner stage of the same start and duration.
_figures = bats.plot()
print(sorted(_figures))
radius_05 = _figures["fig2_4_radius_0.5m.png"]

# %%
comparison = _figures[next(name for name in sorted(_figures) if name.startswith("comparison_"))]
