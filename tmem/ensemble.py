"""Monte Carlo ensembles: random void patterns and speeds, run in Taichi batches.

A Monte Carlo scenario is an ordinary scenario file (track, vehicle, contact, numerics; its
own ``[[voids]]`` and speed are ignored) plus a ``[montecarlo]`` table of distributions:

.. code-block:: toml

    [montecarlo]
    samples = 1000                  # number of instances
    seed = 12345                    # root of every sample's random stream
    batch_size = 256                # instances per kernel batch = per checkpoint file
    thresholds = [1.2, 1.3, 1.5]    # DAF exceedance thresholds reported
    speed_band_width_kmh = 25.0     # width of the speed bands of the summary
    tensionless_ballast_probability = 0.0   # chance that a sample's ballast is tensionless
    [montecarlo.speed_kmh]          # train speed [km/h]
    distribution = "uniform"        # uniform(low, high) | table(values, weights) | fixed(value)
    low = 250.0
    high = 350.0
    [montecarlo.voids]
    layout = "clusters"             # "independent": each void a single sleeper; "clusters":
                                    # runs of consecutive hanging sleepers
    window = [0, 8]                 # sleeper indices (inclusive) where voids may lie
    count = {distribution = "poisson", mean = 1.5}  # number of voids (or of clusters)
    max_count = 6                   # cap on the drawn count
    cluster_size = {distribution = "table", values = [1, 2, 3], weights = [0.6, 0.3, 0.1]}
    gap_m = {distribution = "lognormal", median = 2e-4, sigma = 0.8}   # [m]
    loss = {distribution = "fixed", value = 1.0}     # support-loss factor in [0, 1]

Sample ``i`` draws from its own generator ``default_rng(SeedSequence(seed, spawn_key=(i,)))``
in a fixed order (speed, count, positions, sizes, gaps, losses, tensionless flag), so it is
the same whatever the batch size, the thread count or the worker that runs it. A batch (the
unit of work and of checkpointing) is the sample ids ``[k B, (k + 1) B)``.
"""

from __future__ import annotations

import bisect
import copy
import hashlib
import json
import math
import dataclasses
import functools
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .results import RunResult
from .config import ScenarioError, file_failer, read_toml
from .model import Scenario, Void
from .scenario import scenario_from_dict

__all__ = ["MonteCarloSpec", "load_montecarlo", "draw_sample", "run_samples", "SAMPLE_COLUMNS"]

_DISTRIBUTIONS = {
    "fixed": ("value",),
    "uniform": ("low", "high"),
    "lognormal": ("median", "sigma"),
    "table": ("values", "weights"),
    "poisson": ("mean",),
}


@dataclass(frozen=True)
class Distribution:
    """A scalar distribution; ``kind`` one of fixed, uniform, lognormal, table, poisson."""

    kind: str
    value: float = 0.0
    low: float = 0.0
    high: float = 0.0
    median: float = 0.0
    sigma: float = 0.0
    mean: float = 0.0
    values: tuple = ()
    weights: tuple = ()

    def draw(self, rng: np.random.Generator) -> float:
        if self.kind == "fixed":
            return self.value
        if self.kind == "uniform":
            return float(rng.uniform(self.low, self.high))
        if self.kind == "lognormal":
            return float(self.median * math.exp(self.sigma * rng.standard_normal()))
        if self.kind == "table":
            # what rng.choice(len(values), p=weights) does (the same draw and index), at a
            # tenth of its cost: one uniform number against the normalised cumulative weights
            return self.values[bisect.bisect_right(self._cdf, rng.random())]
        return float(rng.poisson(self.mean))

    @functools.cached_property
    def _cdf(self) -> list[float]:
        cdf = np.cumsum(np.asarray(self.weights, dtype=float))
        return list(cdf / cdf[-1])


@dataclass(frozen=True)
class MonteCarloSpec:
    samples: int
    seed: int
    batch_size: int
    thresholds: tuple[float, ...]
    speed_band_width_kmh: float
    tensionless_probability: float
    speed_kmh: Distribution
    layout: str
    window: tuple[int, int]
    count: Distribution
    max_count: int
    cluster_size: Distribution
    gap_m: Distribution
    loss: Distribution
    # [montecarlo.irregularity] (a base scenario with [irregularity] kind = "psd"): a new
    # realisation per sample ("per_sample") or the base's for all ("fixed"), and the level:
    # a factor on the main component's scale, drawn per sample
    irregularity_realisation: str = "none"
    irregularity_scale: Distribution = Distribution("fixed", value=1.0)
    # each sample also runs without its voids (same speed, same profile)
    paired: bool = False


# ------------------------------------------------------------------------------ parsing
def _dist(data: Any, key: str, fail, allowed: tuple[str, ...], integer: bool = False,
          bounds: tuple[float, float] | None = None) -> Distribution:
    if data is None:
        raise fail(key, f"required table is missing (a distribution: {' | '.join(allowed)})")
    if not isinstance(data, dict):
        raise fail(key, f"expected a table with 'distribution' ({' | '.join(allowed)})")
    kind = data.get("distribution")
    if kind not in allowed:
        raise fail(f"{key}.distribution",
                   f"unknown distribution {kind!r}; expected one of {', '.join(allowed)}")
    need = _DISTRIBUTIONS[kind]
    for k in data:
        if k != "distribution" and k not in need:
            raise fail(f"{key}.{k}", f"unknown key for a {kind} distribution (expects "
                                     f"{', '.join(need)})")
    for k in need:
        if k not in data:
            raise fail(f"{key}.{k}", f"missing (a {kind} distribution needs {', '.join(need)})")

    def num(k):
        v = data[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise fail(f"{key}.{k}", f"expected a finite number, got {v!r}")
        if integer and kind in ("fixed",) and int(v) != v:
            raise fail(f"{key}.{k}", f"expected an integer, got {v!r}")
        return float(v)

    def in_bounds(k, v):
        if bounds and not bounds[0] <= v <= bounds[1]:
            raise fail(f"{key}.{k}", f"must lie in [{bounds[0]:g}, {bounds[1]:g}], got {v:g}")

    if kind == "fixed":
        v = num("value")
        in_bounds("value", v)
        return Distribution("fixed", value=v)
    if kind == "uniform":
        lo, hi = num("low"), num("high")
        if hi < lo:
            raise fail(f"{key}.high", f"negative width: high ({hi:g}) < low ({lo:g})")
        in_bounds("low", lo)
        in_bounds("high", hi)
        return Distribution("uniform", low=lo, high=hi)
    if kind == "lognormal":
        med, sig = num("median"), num("sigma")
        if med <= 0:
            raise fail(f"{key}.median", f"must be > 0, got {med:g}")
        if not 0 <= sig <= 3:  # sigma of log(value): 3 spans a factor 400 either way
            raise fail(f"{key}.sigma", f"must be in [0, 3], got {sig:g}")
        in_bounds("median", med)
        return Distribution("lognormal", median=med, sigma=sig)
    if kind == "poisson":
        m = num("mean")
        if not 0 <= m <= 1000:
            raise fail(f"{key}.mean", f"must be in [0, 1000], got {m:g}")
        return Distribution("poisson", mean=m)
    vals, wts = data["values"], data["weights"]
    if not isinstance(vals, list) or not vals:
        raise fail(f"{key}.values", "expected a non-empty list")
    if not isinstance(wts, list) or len(wts) != len(vals):
        raise fail(f"{key}.weights", f"expected a list of {len(vals)} weights")
    for k, v in enumerate(vals):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or (integer and int(v) != v):
            raise fail(f"{key}.values", f"entry {k}: expected {'an integer' if integer else 'a finite number'}, got {v!r}")
        in_bounds("values", float(v))
    for k, w in enumerate(wts):
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) or w < 0:
            raise fail(f"{key}.weights", f"entry {k}: expected a finite number >= 0, got {w!r}")
    if abs(sum(wts) - 1.0) > 1e-9:
        raise fail(f"{key}.weights", f"probabilities must sum to 1, they sum to {sum(wts):g}")
    return Distribution("table", values=tuple(int(v) if integer else float(v) for v in vals),
                        weights=tuple(float(w) for w in wts))


# a distribution table ({distribution = "uniform", low = ..., high = ...}, ...) of any key
parse_distribution = _dist

_MC_KEYS = {"samples", "seed", "batch_size", "thresholds", "speed_band_width_kmh",
            "tensionless_ballast_probability", "speed_kmh", "voids", "irregularity", "paired"}
_IRR_KEYS = {"realisation", "scale"}
_VOID_KEYS = {"layout", "window", "count", "max_count", "cluster_size", "gap_m", "loss"}


def _int(mc: dict, name: str, key: str, default, fail, minimum: int,
         maximum: int = 2**63 - 1) -> int:
    v = mc.get(name, default)
    if isinstance(v, bool) or not isinstance(v, int):
        raise fail(key, f"expected an integer, got {v!r}")
    if not minimum <= v <= maximum:
        raise fail(key, f"must be in [{minimum}, {maximum}], got {v}")
    return v


def _number(mc: dict, name: str, key: str, default, fail, low: float, high: float) -> float:
    v = mc.get(name, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or not low <= v <= high:
        raise fail(key, f"must be a number in [{low:g}, {high:g}], got {v!r}")
    return float(v)


def parse_spec(mc: Any, fail) -> MonteCarloSpec:
    if not isinstance(mc, dict):
        raise fail("montecarlo", "missing [montecarlo] table")
    for k in mc:
        if k not in _MC_KEYS:
            raise fail(f"montecarlo.{k}", f"unknown key (expected one of {', '.join(sorted(_MC_KEYS))})")
    samples = _int(mc, "samples", "montecarlo.samples", 1000, fail, 1, 10**8)
    seed = _int(mc, "seed", "montecarlo.seed", 0, fail, 0)
    batch = _int(mc, "batch_size", "montecarlo.batch_size", 256, fail, 1, 65536)
    thr = mc.get("thresholds", [1.2, 1.3, 1.5])
    if not isinstance(thr, list) or not all(isinstance(t, (int, float)) and not isinstance(t, bool)
                                            and math.isfinite(t) and 0 < t <= 100 for t in thr):
        raise fail("montecarlo.thresholds", f"expected a list of DAF values in (0, 100], got {thr!r}")
    band = _number(mc, "speed_band_width_kmh", "montecarlo.speed_band_width_kmh", 25.0, fail,
                   0.1, 1000.0)
    ptl = _number(mc, "tensionless_ballast_probability", "montecarlo.tensionless_ballast_probability",
                  0.0, fail, 0.0, 1.0)
    speed = _dist(mc.get("speed_kmh"), "montecarlo.speed_kmh", fail, ("fixed", "uniform", "table"),
                  bounds=(1.0, 1000.0))
    vd = mc.get("voids", {})
    if not isinstance(vd, dict):
        raise fail("montecarlo.voids", "expected a table")
    for k in vd:
        if k not in _VOID_KEYS:
            raise fail(f"montecarlo.voids.{k}", f"unknown key (expected one of {', '.join(sorted(_VOID_KEYS))})")
    layout = vd.get("layout", "independent")
    if layout not in ("independent", "clusters"):
        raise fail("montecarlo.voids.layout", f"expected 'independent' or 'clusters', got {layout!r}")
    window = vd.get("window", [0, 0])
    if (not isinstance(window, list) or len(window) != 2
            or not all(isinstance(w, int) and not isinstance(w, bool) and abs(w) <= 100000
                       for w in window)
            or window[1] < window[0]):
        raise fail("montecarlo.voids.window", f"expected [first, last] sleeper indices with "
                                              f"first <= last, got {window!r}")
    count = _dist(vd.get("count", {"distribution": "fixed", "value": 1}), "montecarlo.voids.count",
                  fail, ("fixed", "poisson", "table"), integer=True, bounds=(0, 1000))
    max_count = _int(vd, "max_count", "montecarlo.voids.max_count", 8, fail, 0, 1000)
    size = _dist(vd.get("cluster_size", {"distribution": "fixed", "value": 1}),
                 "montecarlo.voids.cluster_size", fail, ("fixed", "table"), integer=True,
                 bounds=(1, 1000))
    gap = _dist(vd.get("gap_m", {"distribution": "fixed", "value": 0.0}), "montecarlo.voids.gap_m",
                fail, ("fixed", "uniform", "lognormal"), bounds=(0.0, 0.05))
    loss = _dist(vd.get("loss", {"distribution": "fixed", "value": 1.0}), "montecarlo.voids.loss",
                 fail, ("fixed", "uniform"), bounds=(0.0, 1.0))
    irr = mc.get("irregularity", {})
    if not isinstance(irr, dict):
        raise fail("montecarlo.irregularity", "expected a table")
    for k in irr:
        if k not in _IRR_KEYS:
            raise fail(f"montecarlo.irregularity.{k}",
                       f"unknown key (expected one of {', '.join(sorted(_IRR_KEYS))})")
    realisation = irr.get("realisation", "per_sample" if irr else "none")
    if realisation not in ("per_sample", "fixed", "none"):
        raise fail("montecarlo.irregularity.realisation",
                   f"expected 'per_sample' or 'fixed', got {realisation!r}")
    level = _dist(irr.get("scale", {"distribution": "fixed", "value": 1.0}),
                  "montecarlo.irregularity.scale", fail, ("fixed", "uniform", "lognormal", "table"),
                  bounds=(0.0, 100.0))
    paired = mc.get("paired", False)
    if not isinstance(paired, bool):
        raise fail("montecarlo.paired", f"expected true or false, got {paired!r}")
    return MonteCarloSpec(samples, seed, batch, tuple(float(t) for t in thr), float(band),
                          float(ptl), speed, layout, (window[0], window[1]), count, max_count,
                          size, gap, loss, realisation, level, paired)


def load_montecarlo(path: str | Path, overrides=()) -> tuple[Scenario, MonteCarloSpec, dict]:
    """Read a Monte Carlo scenario: returns the validated base scenario (the file's tables at
    the lowest speed the spec draws, without voids: :func:`sample_scenario` makes each sample
    from it), the spec, and the resolved description for outputs.

    Checks up front that every sample will be a valid scenario: the base with the extreme
    speeds and voids on the first and last sleeper a sample can reach. Raises ScenarioError.
    """
    path = Path(path)
    data, text = read_toml(path)
    return montecarlo_from_data(data, str(path), overrides, text)


def montecarlo_from_data(data: dict, source: str, overrides=(), text: str = "",
                         name: str | None = None) -> tuple[Scenario, MonteCarloSpec, dict]:
    """:func:`load_montecarlo` of a scenario already read (``text``: its file, for line
    numbers; ``name``: the default name, else the file's stem)."""
    path = Path(source)
    data = copy.deepcopy(data)
    fail, _ = file_failer(data, source, text, overrides)
    given = copy.deepcopy(data)  # the input as validated: what run.json keeps for --resume

    spec = parse_spec(data.pop("montecarlo", None), fail)
    data.pop("voids", None)
    data.pop("speed_mps", None)
    data.pop("speed_kmh", None)
    base = data
    track = base.get("track") if isinstance(base.get("track"), dict) else {}
    if spec.tensionless_probability > 0 and track.get("self_weight", False) is not True:
        raise fail("montecarlo.tensionless_ballast_probability",
                   "tensionless ballast needs the track's weight: set track.self_weight = true "
                   "(on a weightless track a lifted sleeper has nothing to bring it back and "
                   "drifts away)")
    irr_kind = (base.get("irregularity") or {}).get("kind", "none") \
        if isinstance(base.get("irregularity"), dict) else "none"
    if spec.irregularity_realisation != "none" and irr_kind != "psd":
        raise fail("montecarlo.irregularity",
                   'a realisation per sample needs a random profile: set [irregularity] kind = '
                   f'"psd" (the scenario has kind "{irr_kind}")')
    if irr_kind == "psd" and spec.irregularity_realisation == "none":
        # a random profile in a Monte Carlo is drawn anew per sample unless said otherwise
        spec = dataclasses.replace(spec, irregularity_realisation="per_sample")
    # the reach of the void patterns: window start to window end + largest cluster - 1
    biggest = 1
    if spec.layout == "clusters":
        sizes = spec.cluster_size.values or (spec.cluster_size.value,)
        biggest = int(max(sizes))
    first, last = spec.window[0], spec.window[1] + biggest - 1
    speeds = _speed_range(spec.speed_kmh)
    for v in speeds:
        for voids in ([{"sleeper": first}], [{"sleeper": last}]):
            trial = dict(copy.deepcopy(base), speed_kmh=v, voids=voids)
            try:
                scenario_from_dict(trial, source)
            except ScenarioError as exc:
                key = exc.key
                if key.startswith("voids"):
                    raise fail("montecarlo.voids.window", f"a void on sleeper {voids[0]['sleeper']} "
                               f"would be invalid: {exc.message}") from None
                if key.startswith("speed"):
                    raise fail("montecarlo.speed_kmh", f"speed {v:g} km/h: {exc.message}") from None
                raise fail(key, exc.message) from None
    scenario, resolved = scenario_from_dict(dict(copy.deepcopy(base), speed_kmh=speeds[0]),
                                            source)
    resolved.pop("speed_kmh", None)
    resolved.pop("speed_mps", None)
    resolved.pop("voids", None)
    resolved["name"] = base.get("name") or name or path.stem
    resolved["montecarlo"] = _spec_dict(spec)
    resolved["input"] = given
    return scenario, spec, resolved


def _speed_range(d: Distribution) -> list[float]:
    if d.kind == "fixed":
        return [d.value]
    if d.kind == "uniform":
        return [d.low, d.high]
    return [min(d.values), max(d.values)]


def _spec_dict(spec: MonteCarloSpec) -> dict:
    out = asdict(spec)
    for k, v in list(out.items()):
        if isinstance(v, dict) and "kind" in v:  # keep only the parameters of the kind
            kind = v["kind"]
            out[k] = {"distribution": kind, **{p: v[p] for p in _DISTRIBUTIONS[kind]}}
    return json.loads(json.dumps(out))


_VOID_FIELDS = ("layout", "window", "count", "max_count", "cluster_size", "gap_m", "loss")
_IRR_FIELDS = {"irregularity_realisation": "realisation", "irregularity_scale": "scale"}


def montecarlo_table(spec_dict: dict) -> dict:
    """The resolved ``[montecarlo]`` table with the keys of a scenario file, from the spec's
    dict (:func:`_spec_dict`, what run.json keeps): :func:`parse_spec` reads it back to the
    same spec."""
    out = {k: v for k, v in spec_dict.items()
           if k not in _VOID_FIELDS and k not in _IRR_FIELDS and k != "tensionless_probability"}
    out["tensionless_ballast_probability"] = spec_dict.get("tensionless_probability", 0.0)
    out["voids"] = {k: spec_dict[k] for k in _VOID_FIELDS if k in spec_dict}
    if spec_dict.get("irregularity_realisation", "none") != "none":
        out["irregularity"] = {new: spec_dict[old] for old, new in _IRR_FIELDS.items()}
    return out


# ------------------------------------------------------------------------------ sampling
def draw_sample(spec: MonteCarloSpec, i: int) -> dict:
    """The random inputs of sample ``i``: speed [km/h], voids (sleeper, loss, gap [m]) and
    the tensionless-ballast flag. Depends only on (spec, seed, i)."""
    rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(i,)))
    speed = spec.speed_kmh.draw(rng)
    count = min(int(spec.count.draw(rng)), spec.max_count)
    lo, hi = spec.window
    sleepers: list[int] = []
    if spec.layout == "independent":
        n = min(count, hi - lo + 1)
        sleepers = sorted(int(s) for s in rng.choice(np.arange(lo, hi + 1), size=n, replace=False))
    else:
        taken: set[int] = set()
        for _ in range(count):
            start = int(rng.integers(lo, hi + 1))
            size = int(spec.cluster_size.draw(rng))
            taken.update(range(start, start + size))
        sleepers = sorted(taken)
    gaps = [spec.gap_m.draw(rng) for _ in sleepers]
    losses = [spec.loss.draw(rng) for _ in sleepers]
    tensionless = bool(rng.random() < spec.tensionless_probability)
    out = dict(sample_id=i, speed_kmh=speed, void_sleepers=sleepers, void_gaps_m=gaps,
               void_losses=losses, tensionless_ballast=tensionless)
    if spec.irregularity_realisation != "none":  # drawn last: the draws above are unchanged
        out["irregularity_seed"] = int(rng.integers(0, 2**63 - 1))
        out["irregularity_scale"] = float(spec.irregularity_scale.draw(rng))
        if spec.irregularity_realisation == "fixed":
            out["irregularity_seed"] = None  # the base scenario's seed
    return out


def sample_scenario(base: Scenario, s: dict) -> Scenario:
    """The scenario of sample ``s`` (:func:`draw_sample`): the validated base with the
    sample's speed, voids and ballast law. Every sample is valid: :func:`load_montecarlo`
    checked the extremes of what the spec can draw."""
    irr = base.irregularity
    if "irregularity_scale" in s:
        main = dataclasses.replace(irr.components[0],
                                   scale=irr.components[0].scale * s["irregularity_scale"])
        seed = irr.seed if s["irregularity_seed"] is None else s["irregularity_seed"]
        irr = dataclasses.replace(irr, components=(main,) + irr.components[1:], seed=seed)
    return dataclasses.replace(
        base, name=f"sample_{s['sample_id']}", speed=s["speed_kmh"] / 3.6, irregularity=irr,
        voids=tuple(Void(sleeper=int(k), loss=float(loss), gap=float(g))
                    for k, loss, g in zip(s["void_sleepers"], s["void_losses"],
                                          s["void_gaps_m"])),
        track=dataclasses.replace(base.track, tensionless_ballast=bool(s["tensionless_ballast"])))


# The columns of samples.parquet (then max_contact_force_N_w<j>, wheel 1 = front).
# max_contact_force_wheel: which wheel (1-based, front first) had the largest contact force
# over the passage. Samples run without series, so where (x) and when (t) that maximum
# occurred is not known: re-run the sample with ``tmem run`` (or ``--rerun``) for it.
SAMPLE_COLUMNS = ["sample_id", "speed_kmh", "n_voids", "void_sleepers", "void_gaps_m",
                  "void_losses", "tensionless_ballast", "max_contact_force_N",
                  "max_contact_force_wheel", "static_wheel_load_N", "daf",
                  "min_contact_force_N", "contact_lost", "max_rail_deflection_m",
                  "max_void_sleeper_displacement_m", "status"]
# with a random profile: irregularity_seed, irregularity_scale and irregularity_rms_m (the
# RMS of the realisation over the stretch the wheels cover); with ``paired``: the sample's
# twin without voids (same speed and profile) gives max_contact_force_no_voids_N,
# daf_no_voids and void_amplification (global: the passage's largest force with voids over
# without), and void_amplification_local: the largest force while a wheel is near the voids
# (tmem.instance.void_window) with voids over without (NaN for a sample without voids).
PAIRED_COLUMNS = ["max_contact_force_no_voids_N", "daf_no_voids", "void_amplification",
                  "max_contact_force_near_voids_N", "max_contact_force_near_voids_no_voids_N",
                  "void_amplification_local"]


def _row(s: dict, r: RunResult, twin: RunResult | None = None,
         profile: np.ndarray | None = None) -> dict:
    ok = not r.diverged and bool(np.all(np.isfinite(r.max_contact_force)))
    nan = float("nan")
    row = dict(
        sample_id=s["sample_id"], speed_kmh=s["speed_kmh"], n_voids=len(s["void_sleepers"]),
        void_sleepers=s["void_sleepers"], void_gaps_m=s["void_gaps_m"],
        void_losses=s["void_losses"], tensionless_ballast=s["tensionless_ballast"],
        max_contact_force_N=float(r.max_contact_force.max()) if ok else nan,
        max_contact_force_wheel=int(np.argmax(r.max_contact_force)) + 1 if ok else None,
        static_wheel_load_N=float(r.static_wheel_load[0]),
        daf=float(r.daf.max()) if ok else nan,
        min_contact_force_N=float(r.min_contact_force.min()) if ok else nan,
        contact_lost=bool(ok and r.min_contact_force.min() <= 0.0),
        max_rail_deflection_m=r.max_rail_deflection if ok else nan,
        max_void_sleeper_displacement_m=r.max_void_sleeper_displacement if ok else nan,
        status="ok" if ok else "diverged",
    )
    for j, f in enumerate(r.max_contact_force, start=1):
        row[f"max_contact_force_N_w{j}"] = float(f) if ok else nan
    if "irregularity_scale" in s:
        row["irregularity_seed"] = r.scenario.irregularity.seed
        row["irregularity_scale"] = s["irregularity_scale"]
        row["irregularity_rms_m"] = float(np.sqrt(np.mean(profile ** 2)))
    if twin is not None:
        ok2 = ok and not twin.diverged and bool(np.all(np.isfinite(twin.max_contact_force)))
        f1, f0 = row["max_contact_force_N"], float(twin.max_contact_force.max()) if ok2 else nan
        n1, n0 = r.max_contact_force_near_voids, twin.max_contact_force_near_voids
        row.update(max_contact_force_no_voids_N=f0,
                   daf_no_voids=float(twin.daf.max()) if ok2 else nan,
                   void_amplification=f1 / f0 if ok2 else nan,
                   max_contact_force_near_voids_N=n1 if ok2 else nan,
                   max_contact_force_near_voids_no_voids_N=n0 if ok2 else nan,
                   void_amplification_local=n1 / n0 if ok2 and math.isfinite(n1 / n0) else nan)
        if not ok2:
            row["status"] = "diverged"
    return row


def run_samples(base: Scenario, spec: MonteCarloSpec, ids, progress=None) -> list[dict]:
    """Simulate the samples ``ids`` as one Taichi batch; one result row per sample.

    A pure function of (base, spec, ids): this is the unit of work an executor runs.
    ``progress(fraction)`` gets the fraction of the batch done.
    """
    from .instance import build_instance
    from .simulate import run_instances

    draws = [draw_sample(spec, int(i)) for i in ids]
    scs = [sample_scenario(base, s) for s in draws]
    insts = [build_instance(sc) for sc in scs]
    if spec.paired:  # the twins without voids look at their partners' windows
        insts += [build_instance(dataclasses.replace(sc, voids=()), window=inst.window)
                  for sc, inst in zip(scs, insts)]

    def cb(done, total):
        progress(done / max(total, 1))

    results = run_instances(insts, progress=cb if progress is not None else None, record=False)
    twins = results[len(scs):] if spec.paired else [None] * len(scs)
    return [_row(s, r, t, i.profile[2] if i.profile is not None else None)
            for s, r, t, i in zip(draws, results, twins, insts)]


def batch_ids(spec: MonteCarloSpec, k: int) -> range:
    return range(k * spec.batch_size, min((k + 1) * spec.batch_size, spec.samples))


def n_batches(spec: MonteCarloSpec) -> int:
    return (spec.samples + spec.batch_size - 1) // spec.batch_size


# the keys of run.json that identify a run (the input it came from is kept but not compared)
RUN_IDENTITY = ("tmem_version", "scenario", "samples", "seed", "batch_size")


def run_metadata(resolved: dict, spec: MonteCarloSpec) -> dict:
    """What run.json holds: the run's identity (RUN_IDENTITY) and ``input``, the scenario
    data as validated (file and overrides), from which ``--resume`` rebuilds the run."""
    resolved = dict(resolved)
    given = resolved.pop("input", None)
    meta = dict(tmem_version=__version__, scenario=resolved, samples=spec.samples,
                seed=spec.seed, batch_size=spec.batch_size)
    meta = json.loads(json.dumps(meta))
    meta["run_id"] = run_id(meta)
    meta["input"] = given
    return meta


def run_id(meta: dict) -> str:
    """A digest of the run's identity: batch files carry it."""
    ident = {k: meta.get(k) for k in RUN_IDENTITY}
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]
