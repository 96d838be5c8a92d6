# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # tmem from Python: a quick start
#
# The paper's case 4 (two hanging sleepers, 0 and 4, with three supported ones between them)
# at 320 km/h, then a small Monte Carlo ensemble over random void patterns and speeds.
#
# Both runs use coarse numerics (0.5 m elements, a short run-in and segment) so that this
# script runs in seconds; drop `COARSE` for the scenario's own, finer settings. Overrides
# are the scenario's keys, as `tmem run --set key=value` takes them; dotted keys go in a
# dict.

# %%
import pandas as pd

import tmem

COARSE = {
    "numerics.element_length_m": 0.5,  # [m]
    "numerics.dt_s": 4e-5,  # [s]
    "numerics.run_in_m": 8.0,  # [m], driven before recording starts
    "numerics.length_ahead_m": 3.0,  # [m], rail simulated ahead of the front wheel
    "numerics.length_behind_m": 3.0,  # [m], and behind the last one
}

# %% [markdown]
# ## One case
#
# `tmem.run` takes a file or a bundled scenario's name and returns a `Result`: the DAF
# (largest contact force of any wheel over the static wheel load), the peak (which wheel,
# where, when) and the recorded series as a pandas DataFrame.

# %%
result = tmem.run("paper_4_2_case4", **COARSE)
peak = result.peak
print(f"DAF {result.daf:.4f}: max contact force {result.max_contact_force / 1e3:.2f} kN, "
      f"static wheel load {result.static_wheel_load / 1e3:.2f} kN")
print(f"peak: wheel {peak.wheel} at x = {peak.position_m:.2f} m, t = {peak.time_s:.4f} s")

series = result.to_pandas()  # the columns of timeseries.parquet
print(series[["t_s", "position_m", "contact_force_N_w1", "contact_force_N_w4"]].describe()
      .loc[["min", "max"]])

# %% [markdown]
# `result.write("out/case4")` writes what `tmem run --out out/case4` writes
# (`timeseries.parquet`, `summary.json`); `result.summary()` is that summary as a dict.

# %% [markdown]
# ## A Monte Carlo ensemble
#
# The bundled `montecarlo_default` scenario draws void clusters on sleepers 0 to 8 (gaps,
# partial support loss, sometimes tensionless ballast) and a speed from 250 to 350 km/h.
# A sample depends only on the seed and its id: the same call gives the same samples.

# %%
mc = tmem.montecarlo(samples=16, seed=7, **{"numerics.element_length_m": 0.5})
samples = mc.samples  # one row per sample: the columns of samples.parquet
ok = samples[samples["status"] == "ok"]
print(f"{len(ok)} of {len(samples)} samples; mean DAF {mc.summary['mean']:.4f}")

# %% [markdown]
# DAF quantiles by speed band, from the samples with pandas.

# %%
bands = pd.cut(ok["speed_kmh"], bins=[250, 275, 300, 325, 350], right=False)
table = ok.groupby(bands, observed=True)["daf"].agg(
    n="size", P50=lambda d: d.quantile(0.5), P95=lambda d: d.quantile(0.95), max="max")
table.index.name = "speed_kmh"
print(table.round(4).to_string())
