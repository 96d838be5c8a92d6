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


@pytest.mark.parametrize("confidence", [0.90, 0.95, 0.99])
def test_wilson_vectorised_band_matches_scipy(confidence):
    """The vectorised Wilson bounds (the exceedance curve's band, one count per sample)
    equal scipy's binomtest(k, n).proportion_ci('wilson') for every k of n = 120 to
    round-off, and each bound solves the score equation that defines it,
    (k/n - p)^2 = z^2 p (1 - p) / n (a check of the formula independent of scipy)."""
    n = 120
    k = np.arange(n + 1)
    lo, hi = st.wilson_interval(k, n, confidence)
    for ki in k:
        ref = sps.binomtest(int(ki), n).proportion_ci(confidence_level=confidence,
                                                       method="wilson")
        assert lo[ki] == pytest.approx(ref.low, abs=1e-14)
        assert hi[ki] == pytest.approx(ref.high, abs=1e-14)
    z = sps.norm.ppf(0.5 + 0.5 * confidence)
    for bound in (lo, hi):
        np.testing.assert_allclose((k / n - bound) ** 2, z * z * bound * (1 - bound) / n,
                                   rtol=1e-9, atol=1e-15)


def test_wilson_interval_vectorised_and_empty():
    """Array k gives the element-wise intervals (to round-off: scalars go through scipy);
    n = 0 (no trials) gives NaN bounds."""
    k = np.array([0, 2, 7, 20])
    lo, hi = st.wilson_interval(k, 20)
    for i, ki in enumerate(k):
        assert (lo[i], hi[i]) == pytest.approx(st.wilson_interval(int(ki), 20), abs=1e-15)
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


def _ranks_by_definition(n, q, confidence):
    """0-based indices of the order-statistic bounds straight from the definition in
    tmem.stats' docstring, written out independently of scipy's quantile_test: the largest
    rank l with P(B < l) < alpha/2 and the smallest rank u <= n with P(B >= u) <= alpha/2,
    B ~ Binomial(n, q); None where no rank qualifies."""
    b = sps.binom(n, q)
    half_alpha = 0.5 * (1 - confidence)
    ranks = np.arange(1, n + 1)
    lows = ranks[b.cdf(ranks - 1) < half_alpha]
    highs = ranks[b.sf(ranks - 1) <= half_alpha]
    return (int(lows[-1]) - 1 if lows.size else None), (int(highs[0]) - 1 if highs.size else None)


@pytest.mark.parametrize("q", [0.5, 0.9, 0.95, 0.99])
def test_quantile_ci_equals_scipy_and_the_definition(q):
    """On samples of n = 1..80 and a few larger n (around where the P99 upper bound first
    exists), quantile_ci's bounds equal scipy.stats.quantile_test(x, p=q)
    .confidence_interval(0.95) and are the order statistics the binomial-tail definition
    picks (NaN exactly where that definition finds no rank)."""
    rng = np.random.default_rng(int(100 * q))
    for n in [*range(1, 81), 150, 367, 368, 500]:
        x = rng.lognormal(0.0, 0.5, n)
        xs = np.sort(x)
        est, lo, hi = st.quantile_ci(x, q)
        ref = sps.quantile_test(x, q=0.0, p=q).confidence_interval(0.95)
        np.testing.assert_array_equal([lo, hi], [ref.low, ref.high])
        i_lo, i_hi = _ranks_by_definition(n, q, 0.95)
        expect = [np.nan if i is None else xs[i] for i in (i_lo, i_hi)]
        np.testing.assert_array_equal([lo, hi], expect)
        assert est == np.quantile(x, q)


def test_quantile_ci_tie_with_half_alpha_follows_scipy():
    """Where a binomial tail equals alpha/2 exactly (n = 2, P50, 50 % level: P(B < 1) =
    0.25) scipy leaves the lower bound undefined, where tmem's former hand-written rule
    (P(B < l) <= alpha/2) took x_(1). tmem now follows scipy; at the levels it reports the
    tie arises only for n = 1 (tmem.stats docstring)."""
    _, lo, hi = st.quantile_ci([1.0, 2.0], 0.5, confidence=0.5)
    assert np.isnan(lo) and hi == 2.0


def test_quantile_ci_coverage_simulation():
    """Over 1500 samples of n = 150 from a lognormal (sigma 0.5) the 95 % CI of P95
    covers the true F^-1(0.95) about as often as the exact coverage P(l <= B < u)
    (binomial, from the ranks), which is >= 95 % (conservative, 96.3 % here). Margin: 4
    Monte Carlo standard errors 4 sqrt(c (1 - c) / 1500) ~ 0.02 (a correct interval fails
    with probability ~ 1e-4; one that loses 2.5 % of coverage is caught)."""
    q, n, dist = 0.95, 150, sps.lognorm(s=0.5)
    reps = 1500
    rng = np.random.default_rng(2024)
    truth = dist.ppf(q)
    hits = 0
    for _ in range(reps):
        _, lo, hi = st.quantile_ci(dist.rvs(size=n, random_state=rng), q)
        hits += lo <= truth <= hi
    coverage = hits / reps
    i_lo, i_hi = _ranks_by_definition(n, q, 0.95)
    b = sps.binom(n, q)
    exact = b.cdf(i_hi) - b.cdf(i_lo)  # P(l <= B < u), l = i_lo + 1, u = i_hi + 1
    assert exact >= 0.95
    assert abs(coverage - exact) <= 4 * np.sqrt(exact * (1 - exact) / reps)
    assert coverage >= 0.95 - 4 * np.sqrt(0.95 * 0.05 / reps)


def test_quantile_ci_bounds_undefined_for_small_n():
    """With n = 20 an upper bound for P95 needs P(B >= 20) = 0.95^20 = 0.36 <= 0.025,
    which fails: the upper bound is NaN while the lower bound exists; for P50 both exist,
    and each bound is one of the sample values (an order statistic)."""
    x = np.random.default_rng(0).normal(size=20)
    _, lo, hi = st.quantile_ci(x, 0.95)
    assert np.isfinite(lo) and np.isnan(hi)
    _, lo, hi = st.quantile_ci(x, 0.5)
    assert lo in x and hi in x and lo < hi



def test_quantile_ci_min_samples_from_the_order_statistic_rule():
    """The smallest n with a two-sided 95 % interval is where q^n <= alpha/2 first holds
    (72 for P95: 0.95^72 = 0.0249; 368 for P99): quantile_ci has both bounds at that n and
    no upper bound one sample earlier."""
    for q, expect in [(0.95, 72), (0.99, 368), (0.9, 36), (0.5, 6)]:
        n = st.quantile_ci_min_samples(q)
        assert n == expect == int(np.ceil(np.log(0.025) / np.log(max(q, 1 - q))))
        x = np.arange(float(n))
        assert np.all(np.isfinite(st.quantile_ci(x, q)))
        assert np.isnan(st.quantile_ci(x[:-1], q)[2])


def test_quantile_ci_ranks_meet_the_coverage_definition():
    """The chosen ranks satisfy P(B < l) < alpha/2 and P(B >= u) <= alpha/2 and are the
    tightest such ranks (l + 1 or u - 1 would break a tail bound), so P(l <= B < u) >=
    95 %."""
    n, q, conf = 300, 0.95, 0.95
    xs = np.arange(float(n))  # sorted, so a bound's value is its 0-based rank
    _, lo, hi = st.quantile_ci(xs, q, conf)
    l, u = int(lo) + 1, int(hi) + 1  # 1-based ranks
    b = sps.binom(n, q)
    assert b.cdf(l - 1) <= 0.025 < b.cdf(l)
    assert b.sf(u - 1) <= 0.025 < b.sf(u - 2)
    assert b.cdf(u - 1) - b.cdf(l - 1) >= conf


def test_mean_ci_matches_student_t():
    """The mean CI is mean -+ t_{0.975, n-1} s / sqrt(n), as scipy.stats.t.interval, and
    is scipy's ttest_1samp(...).confidence_interval() itself."""
    x = np.random.default_rng(7).lognormal(size=57)
    mean, lo, hi = st.mean_ci(x)
    ref = sps.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=sps.sem(x))
    assert mean == pytest.approx(x.mean(), rel=1e-14)
    assert (lo, hi) == pytest.approx(ref, rel=1e-12)
    res = sps.ttest_1samp(x, x.mean()).confidence_interval(confidence_level=0.95)
    assert (lo, hi) == (res.low, res.high)
    m1, lo1, hi1 = st.mean_ci([1.3])
    assert m1 == 1.3 and np.isnan(lo1) and np.isnan(hi1)
    assert st.mean_ci([1.3, 1.3, 1.3]) == (1.3, 1.3, 1.3)  # s = 0: zero width


def test_mean_ci_coverage_simulation():
    """For normal samples of n = 8 the Student-t 95 % interval is exact: over 1500
    repetitions it covers the true mean in 95 % of them to within 4 Monte Carlo standard
    errors (4 sqrt(0.95 * 0.05 / 1500) = 0.023)."""
    reps = 1500
    x = np.random.default_rng(99).normal(loc=1.2, scale=0.1, size=(reps, 8))
    hits = sum(lo <= 1.2 <= hi for _, lo, hi in map(st.mean_ci, x))
    assert abs(hits / reps - 0.95) <= 4 * np.sqrt(0.95 * 0.05 / reps)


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


def test_summarize_unchanged_by_scipy_intervals():
    """The synthetic fixture's intervals as the former hand-written code gave them (before
    the intervals were delegated to scipy): the order-statistic bounds and the t interval
    are bit-identical; Wilson bounds agree to round-off (1e-15 relative)."""
    daf, speed, lost = _synthetic()
    s = st.summarize(daf, speed, lost)
    p = s["percentiles"]
    assert (p["P95"]["lo"], p["P95"]["hi"]) == (1.1858446929023099, 1.2170146362765126)
    assert (p["P99"]["lo"], p["P99"]["hi"]) == (1.2643730199813215, 1.3977612302571865)
    assert (p["P50"]["lo"], p["P50"]["hi"]) == (1.0734665853179757, 1.0814584120490638)
    assert (s["mean_ci"]["lo"], s["mean_ci"]["hi"]) == (1.0875022397776664,
                                                        1.0949243165413494)
    band = s["by_speed_band"][4]["percentiles"]["P95"]
    assert (band["lo"], band["hi"]) == (1.1917816104072687, 1.3633361915421185)
    e = s["exceedance"][0]
    assert (e["lo"], e["hi"]) == pytest.approx((0.03900094277526684, 0.06643548634476165),
                                               rel=1e-14)
    c = s["contact_loss"]
    assert (c["lo"], c["hi"]) == pytest.approx((0.0021375355273244596,
                                                0.011650955373375113), rel=1e-14)


def test_format_summary_explains_na():
    """Where a bound is undefined the report prints n/a and a footnote naming the sample
    size the interval needs (72 for P95, 368 for P99 at 95 %); with every bound defined
    there is no n/a and no footnote."""
    daf, speed, lost = _synthetic(n=60)
    text = st.format_summary(st.summarize(daf, speed, lost))
    assert "n/a" in text
    note = text.strip().splitlines()[-1]
    assert note.startswith("n/a: too few samples for a two-sided 95 % interval")
    assert "P95 needs >= 72" in note and "P99 needs >= 368" in note
    daf, speed, lost = _synthetic(n=2000)
    s = st.summarize(daf, speed, lost, band_edges_kmh=[225.0, 300.0, 350.0])
    assert "n/a" not in st.format_summary(s)
