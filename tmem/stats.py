"""Statistics of an ensemble's dynamic amplification factor (DAF).

The Monte Carlo front end runs ``n`` samples (random hanging-sleeper patterns and speeds);
each gives one DAF = max wheel-rail contact force / static wheel load [-], one speed
``speed_kmh`` [km/h] and a flag ``contact_lost``. This module turns those arrays into
estimates with confidence intervals. Everything is a plain function on 1-D arrays of shape
``(n,)``; :func:`summarize` gathers them into the JSON-ready dict written as
``summary.json`` and :func:`format_summary` renders that dict for stdout.

Intervals (two-sided, level ``confidence = 1 - alpha``):

Mean
    Student t: ``mean +- t_{1-alpha/2, n-1} s / sqrt(n)`` with ``s`` the sample standard
    deviation (``ddof=1``).
Proportions (exceedance probability, share of contact loss)
    Wilson score interval without continuity correction [1]_:
    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)``, ``p = k/n``,
    ``z = Phi^{-1}(1 - alpha/2)``.
Quantiles
    Distribution-free interval from order statistics [2]_. With ``x_(1) <= ... <= x_(n)``
    the sorted sample and ``B ~ Binomial(n, q)`` the number of samples below the true
    quantile ``xi_q`` (continuous distribution), ``P(x_(l) <= xi_q < x_(u)) = P(l <= B < u)``.
    The bounds are equal-tailed: ``l`` is the largest rank with ``P(B < l) <= alpha/2`` and
    ``u`` the smallest rank with ``P(B >= u) <= alpha/2``, so the coverage is
    ``P(l <= B < u) >= 1 - alpha`` whatever the distribution (conservative, because ``B``
    is discrete). When even ``l = 1`` has ``P(B < 1) = (1-q)^n > alpha/2`` the lower bound
    does not exist (NaN); when ``u = n`` has ``P(B >= n) = q^n > alpha/2`` the upper bound
    does not exist (NaN). The point estimate is ``np.quantile(x, q)`` (linear interpolation).

References
----------
.. [1] E. B. Wilson, "Probable inference, the law of succession, and statistical
   inference", J. Am. Stat. Assoc. 22 (1927) 209-212.
.. [2] H. A. David, H. N. Nagaraja, "Order Statistics", 3rd ed., Wiley 2003, sec. 7.1.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Sequence

import numpy as np
from scipy import stats as sps

from .outputs import json_ready

__all__ = [
    "wilson_interval",
    "quantile_ci",
    "mean_ci",
    "exceedance",
    "speed_bands",
    "default_band_edges",
    "summarize",
    "running_quantile",
    "format_summary",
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
    """
    z = _z(confidence)
    k_arr = np.asarray(k, dtype=float)
    n_arr = np.asarray(n, dtype=float)
    if np.any(k_arr < 0) or np.any(k_arr > n_arr):
        raise ValueError("wilson_interval needs 0 <= k <= n")
    with np.errstate(divide="ignore", invalid="ignore"):
        p = k_arr / n_arr
        z2n = z * z / n_arr
        centre = (p + 0.5 * z2n) / (1.0 + z2n)
        half = z * np.sqrt(p * (1.0 - p) / n_arr + 0.25 * z2n / n_arr) / (1.0 + z2n)
        lo = np.clip(centre - half, 0.0, 1.0)
        hi = np.clip(centre + half, 0.0, 1.0)
    # The bounds are exactly 0 at k = 0 and 1 at k = n; avoid round-off just inside.
    lo = np.where(k_arr == 0, 0.0, lo)
    hi = np.where(k_arr == n_arr, 1.0, hi)
    lo = np.where(n_arr == 0, np.nan, lo)
    hi = np.where(n_arr == 0, np.nan, hi)
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi


@lru_cache(maxsize=4096)
def _order_statistic_ranks(n: int, q: float, confidence: float) -> tuple[int | None, int | None]:
    """0-based indices into the sorted sample of the quantile CI bounds (module docstring).

    Returns ``(i_lo, i_hi)`` with ``x_sorted[i_lo] = x_(l)`` and ``x_sorted[i_hi] = x_(u)``;
    ``None`` for a bound that does not exist at this ``n``.
    """
    _check_confidence(confidence)
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"q must lie in [0, 1], got {q!r}")
    if n <= 0:
        return None, None
    half_alpha = 0.5 * (1.0 - confidence)
    ks = np.arange(n + 1)
    cdf = sps.binom.cdf(ks, n, q)  # cdf[k] = P(B <= k) = P(B < k + 1)
    sf = sps.binom.sf(ks, n, q)  # sf[k] = P(B > k) = P(B >= k + 1)
    # Relative slack so that an exact tie with alpha/2 is not lost to round-off.
    tol = half_alpha * (1.0 + 1e-10)
    # Rank l = k + 1 (1-based) is admissible when P(B < l) = cdf[k] <= alpha/2; take the
    # largest. Its 0-based index is k.
    ok_lo = np.nonzero(cdf[:n] <= tol)[0]
    i_lo = int(ok_lo[-1]) if ok_lo.size else None
    # Rank u = k + 1 is admissible when P(B >= u) = sf[k] <= alpha/2; take the smallest
    # with u <= n. Its 0-based index is k.
    ok_hi = np.nonzero(sf[:n] <= tol)[0]
    i_hi = int(ok_hi[0]) if ok_hi.size else None
    return i_lo, i_hi


def quantile_ci(x, q: float, confidence: float = 0.95) -> tuple[float, float, float]:
    """Quantile estimate and its distribution-free confidence interval.

    Parameters
    ----------
    x : array_like, shape (n,)
        Sample, no NaN.
    q : float
        Probability level in [0, 1] (e.g. 0.95 for P95).
    confidence : float
        Two-sided confidence level in (0, 1).

    Returns
    -------
    estimate : float
        ``np.quantile(x, q)`` (linear interpolation between order statistics).
    lo, hi : float
        Order statistics ``x_(l)``, ``x_(u)`` with ``P(l <= B < u) >= confidence``,
        ``B ~ Binomial(n, q)`` (equal tails, see the module docstring). NaN for a bound
        that does not exist at this sample size; both NaN for an empty sample.
    """
    a = _as_sample(x)
    if a.size == 0:
        return math.nan, math.nan, math.nan
    xs = np.sort(a)
    i_lo, i_hi = _order_statistic_ranks(int(xs.size), float(q), float(confidence))
    estimate = float(np.quantile(xs, q))
    lo = float(xs[i_lo]) if i_lo is not None else math.nan
    hi = float(xs[i_hi]) if i_hi is not None else math.nan
    return estimate, lo, hi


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
        ``mean -+ t_{(1+confidence)/2, n-1} s / sqrt(n)``, ``s`` with ``ddof=1``. The bounds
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
    half = float(sps.t.ppf(0.5 + 0.5 * confidence, n - 1) * np.std(a, ddof=1) / math.sqrt(n))
    return mean, mean - half, mean + half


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
    contact loss, the most severe samples. Undefined values print as ``n/a``.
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
    return "\n".join(lines) + "\n"
