"""
A Monte Carlo campaign and its heat map
=======================================

A *campaign* expands a ``denied_area`` configuration over a grid (and/or random samples) of its
parameters into independent trials, appends one row per finished trial to ``trials.jsonl`` as it
goes (so ``resume=True`` continues a stopped campaign), and summarises the success rate per grid
cell. See :doc:`/campaigns` for the ``sweep`` section and the executors.

Here: the thesis's Section 5.5 problem over 2 perturbation sizes x 2 target radii, 2 trials per
cell, run in-process (``workers=1``; ``workers=N`` uses a process pool and ``scheduler="local"`` a
Dask cluster, with identical per-trial results). ``twostage sweep --example sweep-ch5`` runs the
full 30-trial example.
"""

# %%
import tempfile

import twostage as ts

config = ts.example("sweep-ch5")
config["x0"] = [8, 0, 0, -4]                 # start closer than the thesis's [10, 0, 2, -5] ...
config["controller"]["Ns_max"] = 15          # ... so a shorter horizon suffices
config["sweep"] = {
    "grid": {"box": [0.05, 0.15],            # perturbation.box: W = [-b, b]^4
             "d2": [2.0, 2.5]},              # areas.d2: the target radius
    "replicates": 2,
    "seed": 0,
}
out_dir = tempfile.mkdtemp(prefix="sweep-")
campaign = ts.sweep(config, out_dir, workers=1)
print(campaign)

# %%
# The table that ``twostage sweep-summary DIR`` prints: one row per grid cell.
print(campaign.summary())

# %%
# Running it again with ``resume=True`` skips every finished trial:
again = ts.sweep(config, out_dir, workers=1, resume=True)
print(again)

# %%
# The heat map of the success rate over the two grid axes:
heatmap = campaign.plot()["heatmap-success.png"]
