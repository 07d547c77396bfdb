"""
A Monte Carlo study and its Sobol' indices
==========================================

One run answers for one target. A non-cooperative target's mass, inertia and spin are
known only roughly, so the questions are statistical: over what we do not know, how
much energy does the capture dissipate, how hard are the hands hit, and which unknown
matters most?

A **study** spec names the scenario, the inputs that vary and how, and the sampling.
:func:`dualarm.sweep` runs every sample on a Dask cluster and keeps the metrics of each
in a Zarr store (:func:`dualarm.open_sweep` reads it back); :func:`dualarm.sensitivity`
gives the Sobol' indices of a metric over the inputs of a ``method = "sobol"`` study.

This study is kept tiny so that the page builds quickly: three inputs, Saltelli's scheme
with a base count of ``N = 8`` (``N (D + 2) = 40`` samples), runs of 2.5 s. Its
indices are rough (see their confidence intervals); a real study takes ``N`` in the
hundreds or thousands.
"""

# %%
# The study spec
# --------------
# The spec is TOML, the same text as a ``study.toml`` file for ``dualarm sweep``. Keys
# are the scenario file's own (``params.mm``: the target's mass [kg], ``params.Im``: its
# inertia [kg m^2], ``dq_target[2]``: its spin before the capture [rad/s]); ``[fixed]``
# shortens every run: the controller starts at 1 s and the run ends at 2.5 s.
import logging
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from distributed import LocalCluster

import dualarm

SPEC = """
scenario = "paper"
method = "sobol"
samples = 8           # Saltelli's base count N (a power of 2)
seed = 7
[fixed]
t_control = 1.0
t_end = 2.5
[vary]
"params.mm" = { uniform = [25.0, 100.0] }
"params.Im" = { loguniform = [4.0, 25.0] }
"dq_target[2]" = { uniform = [0.1, 0.6] }
"""
spec = dualarm.StudySpec.from_text(SPEC)
print(f"{spec.method} study of {len(spec.vary)} inputs: {spec.n_samples} samples")
for key, dist in spec.vary.items():
    print(f"  {key}: {dist}")

# %%
# Run the sweep
# -------------
# ``dualarm.sweep(spec, store)`` with no ``scheduler`` starts a ``LocalCluster`` of one
# worker process per core and closes it at the end: the way to run a real study. (Those
# processes import the calling script again, so a script calls it under
# ``if __name__ == "__main__":``.) Starting worker processes takes longer than these 40
# short runs, so here the sweep is given a running cluster instead, by its address, as
# it would be given one on other machines (``scheduler="tcp://node1:8786"``): a cluster
# of one worker thread inside this process. (Its scheduler and worker log into this
# process's logging; the first line keeps their errors only.)
logging.getLogger("distributed").setLevel(logging.ERROR)
tmp = tempfile.TemporaryDirectory()
store = Path(tmp.name, "study.zarr")
with LocalCluster(
    n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
) as cluster:
    ds = dualarm.sweep(spec, store, scheduler=cluster.scheduler_address, report=False)
ds[[*spec.vary, "energy_loss", "impulse_norm_left", "status"]].to_dataframe().head()

# %%
# Every sample ran (``status == "ok"``); a failed one would hold its error class and
# message, and the sweep would have gone on. The store is complete and checked: opening
# it again verifies every chunk against the store's own record.
status, count = np.unique(ds["status"].values.astype(str), return_counts=True)
print("status:", {str(s): int(c) for s, c in zip(status, count, strict=True)})
again = dualarm.open_sweep(store)
print("read back equal:", bool((again["energy_loss"] == ds["energy_loss"]).all()))

# %%
# The metrics against the inputs
# ------------------------------
# Each metric of a sample is one number: here the kinetic energy the impact dissipates
# [J] and the linear impulse on the left hand [N s]. Before the capture only the target
# moves, spinning in place, so the energy available is ``Im w^2 / 2``: the spin and the
# inertia should set the loss, the mass hardly.
inputs = list(spec.vary)
metrics = [("energy_loss", "energy lost [J]"), ("impulse_norm_left", "|P_L| [N s]")]
fig, axes = plt.subplots(
    len(metrics), len(inputs), figsize=(10, 6), sharey="row", layout="constrained"
)
for row, (metric, label) in zip(axes, metrics, strict=True):
    for ax, key in zip(row, inputs, strict=True):
        ax.plot(ds[key], ds[metric], ".", ms=5)
        ax.set_xlabel(f"{key} [{ds[key].attrs['units']}]")
        ax.grid(True, alpha=0.3)
    row[0].set_ylabel(label)
fig.suptitle(f"{spec.n_samples} samples of the paper's capture")

# %%
# Sobol' indices
# --------------
# The first-order index ``S1`` of an input is the share of the metric's variance it
# explains alone; the total-order index ``ST`` adds its interactions with the others.
# :func:`dualarm.sensitivity` returns both with the half-widths of their 95 % bootstrap
# confidence intervals.
indices = {metric: dualarm.sensitivity(ds, metric) for metric, _ in metrics}
pd.concat({metric: si.to_dataframe() for metric, si in indices.items()}).round(3)

# %%
# As bars with their confidence intervals: the spin and the inertia share the variance
# of both metrics, the mass explains next to none of it. With ``N = 8`` the estimates
# are rough (their intervals are wide, and an ``ST`` below its ``S1``, impossible for the
# exact indices, is within them); the ranking is what such a small study can tell.
fig, axes = plt.subplots(1, len(metrics), figsize=(10, 3.8), sharey=True, layout="constrained")
x = np.arange(len(inputs))
for ax, (metric, label) in zip(axes, metrics, strict=True):
    si = indices[metric]
    ax.bar(x - 0.2, si["S1"], 0.4, yerr=si["S1_conf"], capsize=3, label="first order S1")
    ax.bar(x + 0.2, si["ST"], 0.4, yerr=si["ST_conf"], capsize=3, label="total order ST")
    ax.set_xticks(x, inputs)
    ax.set_title(label)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.grid(True, axis="y", alpha=0.3)
axes[0].set_ylabel("Sobol' index [1]")
axes[0].legend()
fig.suptitle(f"Sobol' indices (N = {spec.samples}; bars: 95 % confidence)")

# %%
# The store is a directory of Zarr chunks; this one lived in a temporary folder.
tmp.cleanup()
plt.show()
