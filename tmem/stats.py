"""Statistics of an ensemble's dynamic amplification factor (DAF).

The Monte Carlo front end runs ``n`` samples (random hanging-sleeper patterns and speeds);
each gives one DAF = max wheel-rail contact force / static wheel load [-], one speed
``speed_kmh`` [km/h] and a flag ``contact_lost``. This module turns those arrays into
estimates with confidence intervals. Everything is a plain function on 1-D arrays of shape
``(n,)``; :func:`summarize` gathers them into the JSON-ready dict written as
``summary.json`` and :func:`format_summary` renders that dict for stdout.

Intervals (two-sided, level ``confidence = 1 - alpha``), each computed by scipy:

Mean
    Student t, ``scipy.stats.ttest_1samp(x, mean).confidence_interval(confidence)``:
    ``mean +- t_{1-alpha/2, n-1} s / sqrt(n)`` with ``s`` the sample standard deviation
    (``ddof=1``).
Proportions (exceedance probability, share of contact loss)
    Wilson score interval without continuity correction [1]_,
    ``scipy.stats.binomtest(k, n).proportion_ci(confidence, method="wilson")``:
    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)``, ``p = k/n``,
    ``z = Phi^{-1}(1 - alpha/2)``. Arrays of counts (the pointwise band of the exceedance
    curve, one interval per sample) use the same formula vectorised: scipy's binomtest
    takes one count at a time, about 1.3 ms each, so the band of 2000 samples would take
    3.2 s against 0.6 ms vectorised (measured with scipy 1.17, one core).
Quantiles
    Distribution-free interval from order statistics [2]_,
    ``scipy.stats.quantile_test(x, p=q).confidence_interval(confidence)``. With
    ``x_(1) <= ... <= x_(n)`` the sorted sample and ``B ~ Binomial(n, q)`` the number of
    samples below the true quantile ``xi_q`` (continuous distribution),
    ``P(x_(l) <= xi_q < x_(u)) = P(l <= B < u)``. The bounds are equal-tailed: ``l`` is the
    largest rank with ``P(B < l) < alpha/2`` and ``u`` the smallest rank with
    ``P(B >= u) <= alpha/2``, so the coverage is ``P(l <= B < u) >= 1 - alpha`` whatever
    the distribution (conservative, because ``B`` is discrete). When even ``l = 1`` has
    ``P(B < 1) = (1-q)^n >= alpha/2`` the lower bound does not exist (NaN); when ``u = n``
    has ``P(B >= n) = q^n > alpha/2`` the upper bound does not exist (NaN):
    :func:`quantile_ci_min_samples` gives the smallest ``n`` with both (72 for P95 at 95 %,
    368 for P99). The point estimate is ``np.quantile(x, q)`` (linear interpolation).

    Why order statistics and not a bootstrap: the DAF's upper tail is what matters, and
    its distribution is unknown (skewed, with a contact-loss cluster). The order-statistic
    interval holds its coverage exactly for every continuous distribution and every ``n``,
    needs no resampling (reproducible, no seed), and says plainly when ``n`` is too small
    (an undefined bound). A percentile bootstrap of P95 cannot reach above the sample
    maximum and under-covers in the tail at the sample sizes of one speed band: for the
    P95 of normal and lognormal (sigma 0.5) samples, 1000 repetitions with 1000 resamples
    each, its nominal 95 % interval covered 78-80 % at n = 30 and 89-90 % at n = 100,
    while printing a finite, too narrow interval; the order-statistic one covered
    97-98 % (open above, ``hi`` undefined, at n = 30).

    Before scipy, tmem computed the ranks itself and admitted a lower rank with
    ``P(B < l) <= alpha/2`` (a tie with ``alpha/2`` included); scipy requires ``<``. The two
    differ only where a binomial tail equals ``alpha/2`` exactly (e.g. ``n = 2``, P50, 50 %
    level); at the levels tmem reports (P50, P90, P95, P99 at 90, 95, 99 %) they agree for
    every ``n`` up to 5000 (checked rank by rank) except ``n = 1`` for P95 at 90 %, where
    ``(1-q)^1 = alpha/2 = 0.05``: the old rule took ``x_(1)`` as the lower bound, scipy
    leaves it undefined.

References
----------
.. [1] E. B. Wilson, "Probable inference, the law of succession, and statistical
   inference", J. Am. Stat. Assoc. 22 (1927) 209-212.
.. [2] H. A. David, H. N. Nagaraja, "Order Statistics", 3rd ed., Wiley 2003, sec. 7.1.
"""

from __future__ import annotations

import math
import warnings
from functools import lru_cache
from typing import Sequence

import numpy as np
from scipy import stats as sps

from .io.files import json_ready

__all__ = [
    "wilson_interval",
    "quantile_ci",
    "quantile_ci_min_samples",
    "mean_ci",
    "exceedance",
    "speed_bands",
    "default_band_edges",
    "summarize",
    "running_quantile",
    "format_summary",
    "undefined_note",
    "PERCENTILES",
    "BAND_PERCENTILES",
    "DEFAULT_THRESHOLDS",
    "BAND_WIDTH_KMH",
]

#: Percentiles of the whole ensemble reported in the summary: label -> q.
PERCENTILES = {"P50": 0.50, "P90": 0.90, "P95": 0.95, "P99": 0.99}
#: Percentiles reported per speed band (fewer samples per band, so fewer tail estimates).
BAND_PERCENTILES = {"P50": 0.50, "P95": 0.95}
#: DAF thresholds [-] whose exceedance probability is reported by default.
DEFAULT_THRESHOLDS = (1.2, 1.3, 1.5)
#: Width [km/h] of the default speed bands.
BAND_WIDTH_KMH = 25.0


def _z(confidence: float) -> float:
    """Two-sided standard-normal quantile for ``confidence`` in (0, 1)."""
    _check_confidence(confidence)
    return float(sps.norm.ppf(0.5 + 0.5 * confidence))


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")


def _as_sample(x, name: str = "x") -> np.ndarray:
    """``x`` as a finite 1-D float array; NaN (e.g. a diverged sample) is an error."""
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    if np.isnan(a).any():
        raise ValueError(
            f"{name} contains {int(np.isnan(a).sum())} NaN value(s); drop diverged samples "
            "before computing statistics"
        )
    return a


def wilson_interval(k, n, confidence: float = 0.95):
    """Wilson score interval of a binomial proportion ``k / n``.

    Parameters
    ----------
    k : int or array_like of int
        Number of successes, ``0 <= k <= n``. Broadcasts against ``n``.
    n : int or array_like of int
        Number of trials.
    confidence : float
        Two-sided confidence level in (0, 1).

    Returns
    -------
    lo, hi : float or ndarray
        Interval bounds in [0, 1], same shape as ``broadcast(k, n)``; NaN where ``n == 0``.
        A scalar ``(k, n)`` is scipy's ``binomtest(k, n).proportion_ci(method="wilson")``;
        arrays take the same formula vectorised (module docstring: 5000 times faster for
        the band of the exceedance curve).
    """
    _check_confidence(confidence)
    k_arr = np.asarray(k, dtype=float)
    n_arr = np.asarray(n, dtype=float)
    if np.any(k_arr < 0) or np.any(k_arr > n_arr):
        raise ValueError("wilson_interval needs 0 <= k <= n")
    if k_arr.ndim == 0 and n_arr.ndim == 0:
        if n_arr == 0:
            return math.nan, math.nan
        ci = sps.binomtest(int(k_arr), int(n_arr)).proportion_ci(
            confidence_level=confidence, method="wilson")
        return float(ci.low), float(ci.high)
    return _wilson_vectorised(k_arr, n_arr, confidence)


def _wilson_vectorised(k: np.ndarray, n: np.ndarray, confidence: float):
    """The Wilson bounds (module docstring formula) for arrays of counts at once."""
    z = _z(confidence)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = k / n
        z2n = z * z / n
        centre = (p + 0.5 * z2n) / (1.0 + z2n)
        half = z * np.sqrt(p * (1.0 - p) / n + 0.25 * z2n / n) / (1.0 + z2n)
        lo = np.clip(centre - half, 0.0, 1.0)
        hi = np.clip(centre + half, 0.0, 1.0)
    # The bounds are exactly 0 at k = 0 and 1 at k = n (as scipy's); avoid round-off.
    lo = np.where(k == 0, 0.0, lo)
    hi = np.where(k == n, 1.0, hi)
    lo = np.where(n == 0, np.nan, lo)
    hi = np.where(n == 0, np.nan, hi)
    return lo, hi


def _check_level(q: float) -> None:
    if not 0.0 < q < 1.0:
        raise ValueError(f"q must lie strictly in (0, 1), got {q!r}")


@lru_cache(maxsize=256)
def quantile_ci_min_samples(q: float, confidence: float = 0.95) -> int:
    """Smallest sample size at which both bounds of :func:`quantile_ci` exist.

    The upper bound needs ``P(B >= n) = q^n <= alpha/2`` and the lower one
    ``P(B < 1) = (1-q)^n < alpha/2`` (module docstring), so ``n`` is about
    ``log(alpha/2) / log(max(q, 1-q))``; the exact value is found by asking scipy's rule
    itself at and around that estimate, so that it always agrees with :func:`quantile_ci`.

    Returns
    -------
    int
        At 95 %: 72 for P95, 368 for P99, 36 for P90, 6 for P50.
    """
    _check_confidence(confidence)
    _check_level(q)
    half_alpha = 0.5 * (1.0 - confidence)
    n = max(1, math.floor(math.log(half_alpha) / math.log(max(q, 1.0 - q))) - 1)

    def defined(m: int) -> bool:
        ci = sps.quantile_test(np.arange(m, dtype=float), q=0.0, p=q).confidence_interval(
            confidence)
        return bool(np.isfinite(ci.low) and np.isfinite(ci.high))

    while defined(n) and n > 1:
        n -= 1
    while not defined(n):
        n += 1
    return n


def quantile_ci(x, q: float, confidence: float = 0.95) -> tuple[float, float, float]:
    """Quantile estimate and its distribution-free confidence interval.

    Parameters
    ----------
    x : array_like, shape (n,)
        Sample, no NaN.
    q : float
        Probability level in (0, 1) (e.g. 0.95 for P95).
    confidence : float
        Two-sided confidence level in (0, 1).

    Returns
    -------
    estimate : float
        ``np.quantile(x, q)`` (linear interpolation between order statistics).
    lo, hi : float
        Order statistics ``x_(l)``, ``x_(u)`` with ``P(l <= B < u) >= confidence``,
        ``B ~ Binomial(n, q)`` (equal tails, see the module docstring), as
        ``scipy.stats.quantile_test(x, p=q).confidence_interval(confidence)``. NaN for a
        bound that does not exist at this sample size (:func:`quantile_ci_min_samples`);
        all three NaN for an empty sample.
    """
    _check_confidence(confidence)
    _check_level(q)
    a = _as_sample(x)
    if a.size == 0:
        return math.nan, math.nan, math.nan
    estimate = float(np.quantile(a, q))
    # The hypothesised value only sets the test's p-value, which is not used here.
    ci = sps.quantile_test(a, q=estimate, p=q).confidence_interval(confidence)
    return estimate, float(ci.low), float(ci.high)


def mean_ci(x, confidence: float = 0.95) -> tuple[float, float, float]:
    """Sample mean and its Student-t confidence interval.

    Parameters
    ----------
    x : array_like, shape (n,)
        Sample, no NaN.
    confidence : float
        Two-sided confidence level in (0, 1).

    Returns
    -------
    mean, lo, hi : float
        ``mean -+ t_{(1+confidence)/2, n-1} s / sqrt(n)``, ``s`` with ``ddof=1``, as
        ``scipy.stats.ttest_1samp(x, mean).confidence_interval(confidence)``. The bounds
        are NaN for ``n < 2``; all three are NaN for an empty sample.
    """
    _check_confidence(confidence)
    a = _as_sample(x)
    n = a.size
    if n == 0:
        return math.nan, math.nan, math.nan
    mean = float(np.mean(a))
    if n < 2:
        return mean, math.nan, math.nan
    with warnings.catch_warnings():
        # Identical values (s = 0) give scipy's "precision loss" warning and the exact
        # zero-width interval (mean, mean), which is what is wanted.
        warnings.simplefilter("ignore", RuntimeWarning)
        ci = sps.ttest_1samp(a, mean).confidence_interval(confidence_level=confidence)
    return mean, float(ci.low), float(ci.high)


def exceedance(x, thresholds: Sequence[float], confidence: float = 0.95) -> list[dict]:
    """Exceedance probabilities ``P(X > t)`` with Wilson intervals.

    Parameters
    ----------
    x : array_like, shape (n,)
        Sample (e.g. DAF [-]), no NaN.
    thresholds : sequence of float
        Thresholds ``t``, same unit as ``x``. Exceedance is strict: ``x > t``.
    confidence : float
        Two-sided confidence level in (0, 1).

    Returns
    -------
    list of dict
        One per threshold, in the given order:
        ``{"threshold", "count", "n", "probability", "lo", "hi"}`` (probability NaN when
        ``n == 0``).
    """
    a = _as_sample(x)
    n = int(a.size)
    out = []
    for t in thresholds:
        k = int(np.count_nonzero(a > t))
        lo, hi = wilson_interval(k, n, confidence)
        out.append({
            "threshold": float(t),
            "count": k,
            "n": n,
            "probability": k / n if n else math.nan,
            "lo": lo,
            "hi": hi,
        })
    return out


def default_band_edges(speed_kmh, width_kmh: float = BAND_WIDTH_KMH) -> np.ndarray:
    """Band edges [km/h] on multiples of ``width_kmh`` that cover ``speed_kmh``.

    Returns
    -------
    ndarray, shape (n_bands + 1,)
        From ``floor(min / width) * width`` to ``ceil(max / width) * width`` (one band of
        ``width`` when all speeds sit on the same multiple).
    """
    v = _as_sample(speed_kmh, "speed_kmh")
    if v.size == 0:
        raise ValueError("speed_kmh is empty")
    lo = math.floor(float(v.min()) / width_kmh)
    hi = math.ceil(float(v.max()) / width_kmh)
    if hi == lo:
        hi = lo + 1
    return np.arange(lo, hi + 1) * float(width_kmh)


def _band_label(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g}"


def _band_index(speed_kmh: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Band index of each speed: band ``i`` is ``[edges[i], edges[i+1])``, the last band is
    closed on the right. Speeds outside ``[edges[0], edges[-1]]`` are an error."""
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError("band edges must be a strictly increasing 1-D array of >= 2 values")
    outside = (speed_kmh < edges[0]) | (speed_kmh > edges[-1])
    if outside.any():
        raise ValueError(
            f"{int(outside.sum())} speed(s) outside the band edges "
            f"[{edges[0]:g}, {edges[-1]:g}] km/h"
        )
    idx = np.searchsorted(edges, speed_kmh, side="right") - 1
    return np.minimum(idx, edges.size - 2)


def speed_bands(speed_kmh, edges) -> np.ndarray:
    """Speed-band label of each sample.

    Parameters
    ----------
    speed_kmh : array_like, shape (n,)
        Speeds [km/h].
    edges : array_like, shape (n_bands + 1,)
        Strictly increasing band edges [km/h]. Band ``i`` is ``[edges[i], edges[i+1])``;
        the last band also holds ``edges[-1]``. A speed outside the edges is an error.

    Returns
    -------
    ndarray of str, shape (n,)
        Labels ``"lo-hi"`` (e.g. ``"250-275"``).
    """
    v = _as_sample(speed_kmh, "speed_kmh")
    e = np.asarray(edges, dtype=float)
    idx = _band_index(v, e)
    labels = np.array([_band_label(e[i], e[i + 1]) for i in range(e.size - 1)])
    return labels[idx]


def _percentiles(x: np.ndarray, levels: dict[str, float], confidence: float) -> dict:
    out = {}
    for label, q in levels.items():
        est, lo, hi = quantile_ci(x, q, confidence) if x.size else (math.nan,) * 3
        out[label] = {"estimate": est, "lo": lo, "hi": hi}
    return out


def summarize(
    daf,
    speed_kmh,
    contact_lost,
    *,
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
    band_edges_kmh=None,
    confidence: float = 0.95,
    n_worst: int = 10,
    sample_id=None,
) -> dict:
    """Summary statistics of an ensemble's DAF as a JSON-ready dict.

    Parameters
    ----------
    daf : array_like, shape (n,)
        Dynamic amplification factor of each sample [-]. Diverged samples (NaN) must be
        dropped by the caller: NaN raises ``ValueError``.
    speed_kmh : array_like, shape (n,)
        Speed of each sample [km/h].
    contact_lost : array_like of bool, shape (n,)
        Whether the sample lost wheel-rail contact.
    thresholds : sequence of float
        DAF thresholds [-] for the exceedance probabilities ``P(DAF > t)``.
    band_edges_kmh : array_like, shape (n_bands + 1,), optional
        Speed-band edges [km/h] (see :func:`speed_bands`); default
        :func:`default_band_edges` (25 km/h bands on multiples of 25 covering the data).
    confidence : float
        Two-sided confidence level of every interval.
    n_worst : int
        Number of most severe samples (largest DAF) listed under ``"worst"``.
    sample_id : array_like, shape (n,), optional
        Identifier of each sample (default ``0 .. n-1``).

    Returns
    -------
    dict
        ``n``, ``confidence``, ``thresholds``, ``mean``, ``std`` (``ddof=1``),
        ``mean_ci`` (``{"estimate", "lo", "hi"}``), ``percentiles`` (``{"P50": {"estimate",
        "lo", "hi"}, "P90", "P95", "P99"}``), ``exceedance`` (see :func:`exceedance`),
        ``contact_loss`` (``{"count", "n", "share", "lo", "hi"}``, Wilson), ``by_speed_band``
        (list, in speed order, of ``{"band", "lo_kmh", "hi_kmh", "n", "mean",
        "percentiles": {"P50", "P95"}, "exceedance"}``; empty bands have ``n = 0`` and null
        statistics), ``worst`` (list of ``{"sample_id", "daf", "speed_kmh"}``, largest DAF
        first, ties in input order). NaN bounds (not defined at this sample size) are None.
    """
    _check_confidence(confidence)
    x = _as_sample(daf, "daf")
    v = _as_sample(speed_kmh, "speed_kmh")
    lost = np.asarray(contact_lost)
    n = int(x.size)
    if n == 0:
        raise ValueError("no samples to summarize")
    if v.shape != x.shape or lost.shape != x.shape:
        raise ValueError(
            f"daf, speed_kmh and contact_lost must have the same shape, got "
            f"{x.shape}, {v.shape}, {lost.shape}"
        )
    lost = lost.astype(bool)
    ids = np.arange(n) if sample_id is None else np.asarray(sample_id)
    if ids.shape != x.shape:
        raise ValueError(f"sample_id must have shape {x.shape}, got {ids.shape}")
    edges = default_band_edges(v) if band_edges_kmh is None else np.asarray(
        band_edges_kmh, dtype=float)
    band = _band_index(v, edges)
    thresholds = [float(t) for t in thresholds]

    mean, lo, hi = mean_ci(x, confidence)
    k_lost = int(lost.sum())
    lost_lo, lost_hi = wilson_interval(k_lost, n, confidence)

    by_band = []
    for i in range(edges.size - 1):
        xb = x[band == i]
        by_band.append({
            "band": _band_label(edges[i], edges[i + 1]),
            "lo_kmh": float(edges[i]),
            "hi_kmh": float(edges[i + 1]),
            "n": int(xb.size),
            "mean": float(np.mean(xb)) if xb.size else math.nan,
            "percentiles": _percentiles(xb, BAND_PERCENTILES, confidence),
            "exceedance": exceedance(xb, thresholds, confidence),
        })

    # Stable sort on -daf: largest first, ties keep the input (sample) order.
    order = np.argsort(-x, kind="stable")[: max(int(n_worst), 0)]
    worst = [{"sample_id": ids[i], "daf": x[i], "speed_kmh": v[i]} for i in order]

    summary = {
        "n": n,
        "confidence": float(confidence),
        "thresholds": thresholds,
        "mean": mean,
        "std": float(np.std(x, ddof=1)) if n > 1 else math.nan,
        "mean_ci": {"estimate": mean, "lo": lo, "hi": hi},
        "percentiles": _percentiles(x, PERCENTILES, confidence),
        "exceedance": exceedance(x, thresholds, confidence),
        "contact_loss": {"count": k_lost, "n": n, "share": k_lost / n,
                         "lo": lost_lo, "hi": lost_hi},
        "by_speed_band": by_band,
        "worst": worst,
    }
    return json_ready(summary)


def running_quantile(x, q: float = 0.95, confidence: float = 0.95,
                     n_points: int = 50) -> dict[str, np.ndarray]:
    """Quantile estimate and CI as samples accumulate (convergence of the Monte Carlo).

    Parameters
    ----------
    x : array_like, shape (n,)
        Sample in accumulation order (sample-id order), no NaN.
    q : float
        Probability level (0.95 for P95).
    confidence : float
        Two-sided confidence level.
    n_points : int
        Number of points of the log-spaced grid of sample counts (fewer after rounding
        duplicates away).

    Returns
    -------
    dict of ndarray, each shape (n_points',)
        ``n`` (int, sample counts ``m`` from ``min(20, len(x))`` to ``len(x)``, log-spaced,
        always ending at ``len(x)``), ``estimate``, ``lo``, ``hi``: :func:`quantile_ci` of
        the first ``m`` samples (NaN bounds where not defined at that ``m``).
    """
    a = _as_sample(x)
    n = int(a.size)
    if n == 0:
        raise ValueError("x is empty")
    m0 = min(20, n)
    grid = np.unique(np.rint(np.geomspace(m0, n, max(int(n_points), 2))).astype(int))
    grid[-1] = n
    est = np.empty(grid.size)
    lo = np.empty(grid.size)
    hi = np.empty(grid.size)
    for j, m in enumerate(grid):
        est[j], lo[j], hi[j] = quantile_ci(a[:m], q, confidence)
    return {"n": grid, "estimate": est, "lo": lo, "hi": hi}


def _f(value, fmt: str = ".4f") -> str:
    """A number for the report; None/NaN (undefined) shows as ``n/a``."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return format(value, fmt)


def _ci(lo, hi, fmt: str = ".4f") -> str:
    return f"[{_f(lo, fmt)}, {_f(hi, fmt)}]"


def format_summary(summary: dict) -> str:
    """Plain-text report of a :func:`summarize` dict, for stdout.

    Order: headline (n, P95, exceedances), the other statistics, the per-speed-band table,
    contact loss, the most severe samples. Undefined values print as ``n/a``, and a
    footnote (:func:`undefined_note`) then says why.
    """
    conf = summary.get("confidence", 0.95)
    pct = f"{100 * conf:g} %"
    lines: list[str] = []
    p = summary["percentiles"]
    lines.append(f"DAF over {summary['n']} samples ({pct} confidence intervals)")
    if "P95" in p:
        lines.append(f"  {'P95':<16} {_f(p['P95']['estimate'])}  "
                     f"{_ci(p['P95']['lo'], p['P95']['hi'])}")
    for e in summary["exceedance"]:
        label = f"P(DAF > {e['threshold']:g})"
        lines.append(f"  {label:<16} {_f(e['probability'])}  "
                     f"{_ci(e['lo'], e['hi'])}  ({e['count']}/{e['n']})")
    lines.append("")
    lines.append(f"  mean             {_f(summary['mean'])}  "
                 f"{_ci(summary['mean_ci']['lo'], summary['mean_ci']['hi'])}")
    lines.append(f"  std              {_f(summary['std'])}")
    for label, v in p.items():
        lines.append(f"  {label:<16} {_f(v['estimate'])}  {_ci(v['lo'], v['hi'])}")

    bands = summary.get("by_speed_band", [])
    if bands:
        thr = [e["threshold"] for e in bands[0]["exceedance"]]
        lines.append("")
        lines.append("By speed band [km/h]")
        head = (f"  {'band':<11} {'n':>6} {'mean':>7} {'P50':>7} {'P95':>7} "
                f"{'P95 CI':>17}")
        head += "".join(f" {'P(>' + format(t, 'g') + ')':>9}" for t in thr)
        lines.append(head)
        for b in bands:
            bp = b["percentiles"]
            row = (f"  {b['band']:<11} {b['n']:>6} {_f(b['mean']):>7} "
                   f"{_f(bp['P50']['estimate']):>7} {_f(bp['P95']['estimate']):>7} "
                   f"{_ci(bp['P95']['lo'], bp['P95']['hi']):>17}")
            row += "".join(f" {_f(e['probability']):>9}" for e in b["exceedance"])
            lines.append(row)

    c = summary["contact_loss"]
    lines.append("")
    lines.append(f"Contact loss      {_f(c['share'])}  {_ci(c['lo'], c['hi'])}  "
                 f"({c['count']}/{c['n']} samples)")

    worst = summary.get("worst", [])
    if worst:
        lines.append("")
        lines.append("Most severe samples")
        lines.append(f"  {'sample':>8} {'DAF':>8} {'speed [km/h]':>13}")
        for w in worst:
            lines.append(f"  {str(w['sample_id']):>8} {_f(w['daf']):>8} "
                         f"{_f(w['speed_kmh'], '.1f'):>13}")
    if any("n/a" in line for line in lines):
        lines.append("")
        lines.append(undefined_note(summary))
    return "\n".join(lines) + "\n"


def _level(label: str) -> float:
    """``"P95"`` -> 0.95."""
    return float(label[1:]) / 100.0


def undefined_note(summary: dict) -> str:
    """The footnote that explains the ``n/a`` (JSON null) bounds of a :func:`summarize` dict.

    Names, for each percentile with an undefined bound (whole ensemble or a speed band),
    the sample size its two-sided interval needs (:func:`quantile_ci_min_samples`), e.g.
    ``"n/a: too few samples for a two-sided 95 % interval: P95 needs >= 72 samples, P99
    >= 368 (the order-statistic rule, module tmem.stats); an empty band has none."``
    """
    conf = float(summary.get("confidence", 0.95))
    labels = []
    tables = [summary.get("percentiles", {})]
    tables += [b["percentiles"] for b in summary.get("by_speed_band", []) if b["n"] > 0]
    for table in tables:
        for label, v in table.items():
            if (v["lo"] is None or v["hi"] is None) and label not in labels:
                labels.append(label)
    labels.sort(key=_level)
    parts = [f"{label} needs >= {quantile_ci_min_samples(_level(label), conf)}"
             for label in labels]
    if summary.get("n", 0) < 2:
        parts.append("the mean needs >= 2")
    note = f"n/a: too few samples for a two-sided {100 * conf:g} % interval"
    if parts:
        note += ": " + ", ".join(parts) + " samples (order statistics, see tmem.stats)"
    if any(b["n"] == 0 for b in summary.get("by_speed_band", [])):
        note += "; an empty speed band has no statistics"
    return note + "."
