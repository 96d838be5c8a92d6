"""DAF statistics: intervals against scipy and known distributions, the summary dict."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.stats as sps

from tmem import stats as st


@pytest.mark.parametrize("confidence", [0.90, 0.95, 0.99])
@pytest.mark.parametrize("k, n", [(0, 1), (1, 1), (0, 10), (3, 10), (10, 10), (0, 500),
                                  (17, 500), (499, 500), (500, 500)])
def test_wilson_interval_matches_scipy(k, n, confidence):
    """The Wilson score interval equals scipy's binomtest(...).proportion_ci('wilson'),
    including the edge counts k = 0 and k = n (bounds exactly 0 and 1)."""
    ref = sps.binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    lo, hi = st.wilson_interval(k, n, confidence)
    assert lo == pytest.approx(ref.low, abs=1e-12)
    assert hi == pytest.approx(ref.high, abs=1e-12)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_interval_vectorised_and_empty():
    """Array k gives the element-wise intervals; n = 0 (no trials) gives NaN bounds."""
    k = np.array([0, 2, 7, 20])
    lo, hi = st.wilson_interval(k, 20)
    for i, ki in enumerate(k):
        assert (lo[i], hi[i]) == st.wilson_interval(int(ki), 20)
    assert all(np.isnan(st.wilson_interval(0, 0)))


@pytest.mark.parametrize("dist", [sps.norm(loc=1.1, scale=0.05), sps.lognorm(s=0.5)],
                         ids=["normal", "lognormal"])
@pytest.mark.parametrize("q", [0.5, 0.9, 0.95, 0.99])
def test_quantile_ci_brackets_true_quantile(dist, q):
    """For 20 000 samples the estimate equals np.quantile and lies in its 95 % CI, whose
    width matches the asymptotic 2 z sqrt(q(1-q)/n) / f(xi_q) to within 30 %; the 99.9 %
    CI brackets the true quantile F^-1(q). (The bracket is checked at 99.9 % so that a
    fixed seed is not a 1-in-20 miss per case; the 95 % coverage is tested below.)"""
    n = 20_000
    x = dist.rvs(size=n, random_state=np.random.default_rng(12345))
    truth = dist.ppf(q)
    est, lo, hi = st.quantile_ci(x, q)
    assert est == np.quantile(x, q)
    assert lo <= est <= hi
    width = 2 * sps.norm.ppf(0.975) * np.sqrt(q * (1 - q) / n) / dist.pdf(truth)
    assert hi - lo == pytest.approx(width, rel=0.3)
    _, lo999, hi999 = st.quantile_ci(x, q, confidence=0.999)
    assert lo999 <= truth <= hi999
    assert lo999 <= lo and hi <= hi999


def test_quantile_ci_coverage_is_conservative():
    """Over 2000 repetitions of n = 200 uniform samples the distribution-free 95 % CI for
    P90 covers the true 0.9 in at least 94 % (nominal level, less Monte Carlo noise) and at
    most 99 % of them (the discrete order-statistic interval is conservative, exact
    coverage P(l <= B < u) ~ 96.7 %, not wildly so)."""
    rng = np.random.default_rng(2024)
    samples = rng.uniform(size=(2000, 200))
    hits = 0
    for x in samples:
        _, lo, hi = st.quantile_ci(x, 0.9)
        hits += lo <= 0.9 <= hi
    coverage = hits / samples.shape[0]
    assert 0.94 <= coverage <= 0.99


def test_quantile_ci_bounds_undefined_for_small_n():
    """With n = 20 an upper bound for P95 needs P(B >= 20) = 0.95^20 = 0.36 <= 0.025,
    which fails: the upper bound is NaN while the lower bound exists; for P50 both exist,
    and each bound is one of the sample values (an order statistic)."""
    x = np.random.default_rng(0).normal(size=20)
    _, lo, hi = st.quantile_ci(x, 0.95)
    assert np.isfinite(lo) and np.isnan(hi)
    _, lo, hi = st.quantile_ci(x, 0.5)
    assert lo in x and hi in x and lo < hi


def test_quantile_ci_ranks_meet_the_coverage_definition():
    """The chosen ranks satisfy P(B < l) <= alpha/2 and P(B >= u) <= alpha/2 and are the
    tightest such ranks (l + 1 or u - 1 would break a tail bound)."""
    n, q, conf = 300, 0.95, 0.95
    i_lo, i_hi = st._order_statistic_ranks(n, q, conf)
    l, u = i_lo + 1, i_hi + 1  # 1-based ranks
    b = sps.binom(n, q)
    assert b.cdf(l - 1) <= 0.025 < b.cdf(l)
    assert b.sf(u - 1) <= 0.025 < b.sf(u - 2)
    assert b.cdf(u - 1) - b.cdf(l - 1) >= conf


def test_mean_ci_matches_student_t():
    """The mean CI is mean -+ t_{0.975, n-1} s / sqrt(n), as scipy.stats.t.interval."""
    x = np.random.default_rng(7).lognormal(size=57)
    mean, lo, hi = st.mean_ci(x)
    ref = sps.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=sps.sem(x))
    assert mean == pytest.approx(x.mean(), rel=1e-14)
    assert (lo, hi) == pytest.approx(ref, rel=1e-12)
    m1, lo1, hi1 = st.mean_ci([1.3])
    assert m1 == 1.3 and np.isnan(lo1) and np.isnan(hi1)


def test_exceedance_counts_are_exact():
    """P(X > t) is strict: a value equal to the threshold does not exceed it."""
    x = np.array([1.0, 1.1, 1.2, 1.2, 1.25, 1.3, 1.6, 0.9])
    rows = st.exceedance(x, [1.2, 1.3, 1.5, 2.0])
    assert [r["count"] for r in rows] == [3, 1, 1, 0]
    assert [r["n"] for r in rows] == [8] * 4
    assert [r["probability"] for r in rows] == [3 / 8, 1 / 8, 1 / 8, 0.0]
    assert (rows[0]["lo"], rows[0]["hi"]) == st.wilson_interval(3, 8)
    assert rows[3]["lo"] == 0.0


def test_speed_bands_labels_and_edges():
    """Bands are [lo, hi) with the last closed; default edges are multiples of 25 km/h
    covering the data; a speed outside explicit edges is an error."""
    v = np.array([250.0, 262.0, 275.0, 299.9, 300.0])
    edges = st.default_band_edges(v)
    np.testing.assert_array_equal(edges, [250, 275, 300])
    labels = st.speed_bands(v, edges)
    assert labels.tolist() == ["250-275", "250-275", "275-300", "275-300", "275-300"]
    np.testing.assert_array_equal(st.default_band_edges([200.0, 200.0]), [200, 225])
    with pytest.raises(ValueError):
        st.speed_bands([310.0], edges)


def _synthetic(n=1000, seed=3):
    rng = np.random.default_rng(seed)
    speed = rng.uniform(230.0, 340.0, n)
    daf = 1.0 + 0.08 * rng.lognormal(0.0, 0.6, n) * speed / 300.0
    lost = daf > 1.35
    return daf, speed, lost


def test_summarize_synthetic_ensemble():
    """The summary has every documented key, per-band counts sum to n, the worst samples
    are the largest DAF in descending order, and it survives strict JSON encoding."""
    daf, speed, lost = _synthetic()
    s = st.summarize(daf, speed, lost, n_worst=7)
    for key in ("n", "mean", "std", "mean_ci", "percentiles", "exceedance", "contact_loss",
                "by_speed_band", "worst"):
        assert key in s
    assert s["n"] == daf.size
    assert set(s["percentiles"]) == {"P50", "P90", "P95", "P99"}
    assert s["percentiles"]["P95"]["estimate"] == pytest.approx(np.quantile(daf, 0.95))
    assert [e["threshold"] for e in s["exceedance"]] == [1.2, 1.3, 1.5]
    assert sum(b["n"] for b in s["by_speed_band"]) == daf.size
    assert [b["band"] for b in s["by_speed_band"]][:2] == ["225-250", "250-275"]
    assert s["contact_loss"]["count"] == int(lost.sum())
    worst = [w["daf"] for w in s["worst"]]
    assert len(worst) == 7 and worst == sorted(worst, reverse=True)
    assert worst[0] == daf.max() and s["worst"][0]["sample_id"] == int(np.argmax(daf))
    json.dumps(s, allow_nan=False)
    text = st.format_summary(s)
    assert "P95" in text and "225-250" in text and "Contact loss" in text


def test_summarize_rejects_nan():
    """A NaN DAF (a diverged sample) must be dropped by the caller: summarize raises."""
    daf, speed, lost = _synthetic(n=50)
    daf[4] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        st.summarize(daf, speed, lost)


def test_running_quantile_ends_at_full_sample():
    """The running P95 grid is log-spaced from 20 to n, and its last point is the
    quantile_ci of all samples."""
    daf, _, _ = _synthetic(n=3000)
    run = st.running_quantile(daf, 0.95)
    assert run["n"][0] == 20 and run["n"][-1] == daf.size
    assert np.all(np.diff(run["n"]) > 0)
    final = (run["estimate"][-1], run["lo"][-1], run["hi"][-1])
    assert final == st.quantile_ci(daf, 0.95)
