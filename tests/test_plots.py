"""DAF plots: the PNGs are written, complete and atomically, and each figure shows what it
claims (axis labels with units, legends, open-ended intervals where a bound is undefined,
the maximum over all wheels, categorical cases)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import LineCollection, PolyCollection

from tmem.io import plots
from tmem import stats as st

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
THRESHOLDS = (1.2, 1.3, 1.5)


def _ensemble(n, seed=11):
    rng = np.random.default_rng(seed)
    speed = rng.uniform(240.0, 330.0, n)
    daf = 1.0 + 0.1 * rng.lognormal(0.0, 0.5, n)
    return daf, speed, st.summarize(daf, speed, daf > 1.4, thresholds=THRESHOLDS)


@pytest.fixture
def close_figures():
    yield
    plt.close("all")


def _legend_texts(ax_or_fig):
    leg = ax_or_fig.get_legend() if hasattr(ax_or_fig, "get_legend") else None
    if leg is None and hasattr(ax_or_fig, "legends") and ax_or_fig.legends:
        leg = ax_or_fig.legends[0]
    assert leg is not None, "no legend"
    return [t.get_text() for t in leg.get_texts()]


def _assert_units(ax):
    for label in (ax.get_xlabel(), ax.get_ylabel()):
        assert "[" in label and "]" in label, f"axis label without a unit: {label!r}"


def test_write_plots_creates_four_pngs(tmp_path):
    """write_plots on a synthetic ensemble writes four non-empty PNG files (PNG signature
    bytes) into a fresh folder and leaves no .tmp files behind."""
    daf, speed, summary = _ensemble(400)
    out = tmp_path / "plots"
    paths = plots.write_plots(out, daf, speed, summary, THRESHOLDS)
    assert [p.name for p in paths] == list(plots.PLOT_FILES)
    for p in paths:
        data = p.read_bytes()
        assert len(data) > 1000
        assert data[:8] == PNG_SIGNATURE
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
    assert sorted(p.name for p in out.iterdir()) == sorted(plots.PLOT_FILES)


def test_vs_speed_draws_undefined_upper_bound_open_ended(close_figures):
    """With about 30 samples per speed band the P95's upper bound does not exist (n < 72):
    each such band gets a dashed bar from its estimate to the top of the axes, an arrow
    there and a hollow marker, and the legend says the interval is open-ended and why
    (n >= 72). A band with enough samples keeps a closed bar and a filled marker."""
    rng = np.random.default_rng(5)
    speed = np.concatenate([rng.uniform(250, 275, 30), rng.uniform(275, 300, 200)])
    daf = 1.0 + 0.1 * rng.lognormal(0.0, 0.5, speed.size)
    summary = st.summarize(daf, speed, daf > 1.4, thresholds=THRESHOLDS)
    bands = summary["by_speed_band"]
    assert bands[0]["percentiles"]["P95"]["hi"] is None
    assert bands[1]["percentiles"]["P95"]["hi"] is not None
    fig = plots._vs_speed(daf, speed, summary, THRESHOLDS)
    ax = fig.axes[0]
    _assert_units(ax)
    top = ax.get_ylim()[1]
    dashed = [c for c in ax.collections if isinstance(c, LineCollection)
              and any(ls[1] is not None for ls in c.get_linestyles())]
    segs = [s for c in dashed for s in c.get_segments()]
    assert len(segs) == 1
    (x0, y0), (x1, y1) = segs[0]
    assert x0 == x1 == 262.5 and y1 == pytest.approx(top)
    assert y0 == pytest.approx(bands[0]["percentiles"]["P95"]["estimate"])
    markers = {ln.get_marker(): ln for ln in ax.lines if ln.get_linestyle() == "None"}
    assert "^" in markers and markers["^"].get_xdata()[0] == 262.5
    hollow = [ln for ln in ax.lines if ln.get_marker() == "s" and ln.get_markerfacecolor()
              in ("white", (1.0, 1.0, 1.0, 1.0))]
    assert len(hollow) == 1 and list(hollow[0].get_xdata()) == [262.5]
    texts = _legend_texts(ax)
    assert any("open-ended" in t and "n >= 72" in t for t in texts)
    assert any("P95 per speed band" in t for t in texts)


def test_vs_speed_without_undefined_bounds_has_no_open_entry(close_figures):
    """With every band's CI defined there is nothing dashed and no open-ended legend entry."""
    rng = np.random.default_rng(6)
    speed = rng.uniform(250, 300, 400)
    daf = 1.0 + 0.1 * rng.lognormal(0.0, 0.5, 400)
    summary = st.summarize(daf, speed, daf > 1.4, thresholds=THRESHOLDS)
    ax = plots._vs_speed(daf, speed, summary, THRESHOLDS).axes[0]
    assert not any("open-ended" in t for t in _legend_texts(ax))


def test_histogram_open_ci_is_hatched_to_the_axes_edge(close_figures):
    """40 samples: the P95 CI is open above; its span is hatched from the lower bound to the
    right edge of the axes and the legend explains (P95 needs n >= 72)."""
    daf, speed, summary = _ensemble(40)
    p95 = summary["percentiles"]["P95"]
    assert p95["hi"] is None
    ax = plots._histogram(daf, summary, THRESHOLDS).axes[0]
    _assert_units(ax)
    spans = [p for p in ax.patches if p.get_hatch()]
    assert len(spans) == 1
    x0, x1 = spans[0].get_x(), spans[0].get_x() + spans[0].get_width()
    assert x0 == pytest.approx(p95["lo"]) and x1 == pytest.approx(ax.get_xlim()[1])
    assert any("open above" in t and "n >= 72" in t for t in _legend_texts(ax))


def test_convergence_linear_axis_legend_outside_band_visible(close_figures):
    """The running-P95 plot has a linear sample axis, its legend below the axes (not over
    the data), the CI band filled where both bounds exist and hatched (open above) for
    n < 72, with a marker line at n = 72; the y range holds every estimate and bound."""
    daf, _, summary = _ensemble(300)
    fig = plots._convergence(daf, summary)
    ax = fig.axes[0]
    _assert_units(ax)
    assert ax.get_xscale() == "linear"
    fig.canvas.draw()
    leg_box = ax.get_legend().get_window_extent()
    ax_box = ax.get_window_extent()
    assert leg_box.y1 <= ax_box.y0  # entirely below the plotting area
    polys = [c for c in ax.collections if isinstance(c, PolyCollection)]
    filled = [c for c in polys if not c.get_hatch()]
    hatched = [c for c in polys if c.get_hatch()]
    assert filled and hatched
    run = st.running_quantile(daf, 0.95)
    closed = np.isfinite(run["hi"])
    assert run["n"][closed].min() >= 72 > run["n"][~closed].max()
    # The filled band spans the defined bounds, inside the axes.
    verts = np.concatenate([p.vertices for p in filled[0].get_paths()])
    assert verts[:, 0].min() >= 72
    y0, y1 = ax.get_ylim()
    assert y0 <= np.nanmin(run["lo"]) and np.nanmax(run["hi"]) <= y1
    assert any(ln.get_xdata()[0] == 72 for ln in ax.lines if len(ln.get_xdata()) == 2)
    texts = _legend_texts(ax)
    assert any("open above" in t and "n >= 72" in t for t in texts)
    assert any("P95 estimate" in t for t in texts)


def _series(n_wheels=4):
    """Two cases; in case 2 the third wheel, not the front one, has the largest force."""
    x = np.linspace(-5.0, 30.0, 701)
    base = 80e3 + 0.0 * x
    out = {}
    for case, (j_peak, peak) in {1: (0, 110e3), 2: (2, 125e3)}.items():
        f = np.tile(base[:, None], (1, n_wheels))
        f[:, 0] += 25e3 * np.exp(-((x - 0.6) / 0.4) ** 2)  # front wheel: 105 kN
        f[:, j_peak] += (peak - 80e3) * np.exp(-((x - 20.0) / 0.4) ** 2)
        out[case] = (x, f, [0.0] if case == 1 else [0.0, 1.2])
    return out


def test_fig6_marks_maximum_over_all_wheels(close_figures):
    """Fig. 6 marks, in each panel, the largest contact force over all wheels (the DAF's
    maximum), names the wheel in the annotation (case 2: wheel 3 at 125 kN, not the front
    wheel's 105 kN) and widens the x range to show it; labels carry units; one legend."""
    series = _series()
    fig = plots._fig6(series, 320.0, 80e3)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 2
    for ax, case in zip(axes, (1, 2)):
        x, f, _ = series[case]
        k, j = np.unravel_index(np.argmax(f), f.shape)
        mark = [ln for ln in ax.lines if ln.get_marker() == "v"]
        assert len(mark) == 1
        assert mark[0].get_xdata()[0] == x[k]
        assert mark[0].get_ydata()[0] == pytest.approx(f[k, j] / 1e3)
        note = [t.get_text() for t in ax.texts]
        assert any(f"{f[k, j] / 1e3:.1f} kN" in t and f"wheel {j + 1}" in t for t in note)
        assert ax.get_xlim()[1] >= x[k]
        assert ax.get_ylabel() in ("contact force [kN]", "")
        assert "[m]" in ax.get_xlabel()
    assert "wheel 3" in axes[1].texts[0].get_text()
    texts = _legend_texts(fig)
    assert any("maximum over all wheels" in t for t in texts)
    assert "wheel 1 (front)" in texts and "static wheel load" in texts


def test_fig6_accepts_front_wheel_only(close_figures):
    """A (n,) force (the front wheel alone) still draws, and the legend says that only the
    front wheel was given."""
    x, f, v = _series()[1]
    fig = plots._fig6({1: (x, f[:, 0], v)}, 320.0, 80e3)
    assert any("front wheel only" in t for t in _legend_texts(fig))


def test_fig7_cases_are_categories_without_lines(close_figures):
    """Fig. 7's left panel puts one marker per case and speed on a categorical axis (ticks
    = case numbers, markers of a speed dodged within the case's slot), with no line
    joining cases; the right panel (speed is a continuous axis) keeps lines. Both have
    legends and labelled axes."""
    cases, speeds = [1, 2, 3, 5], [280.0, 300.0, 320.0]
    daf = 1.2 + 0.05 * np.arange(12, dtype=float).reshape(3, 4)
    fig = plots._fig7(cases, speeds, daf)
    left, right = fig.axes
    assert [t.get_text() for t in left.get_xticklabels()] == ["1", "2", "3", "5"]
    pts = [ln for ln in left.lines if ln.get_marker() == "o"]
    assert len(pts) == len(speeds)
    for i, ln in enumerate(pts):
        assert ln.get_linestyle() == "None"
        np.testing.assert_array_equal(ln.get_ydata(), daf[i])
        assert np.all(np.abs(ln.get_xdata() - np.arange(len(cases))) < 0.5)
    assert _legend_texts(left) == ["280 km/h", "300 km/h", "320 km/h"]
    assert all(ln.get_linestyle() == "-" for ln in right.lines if ln.get_marker() == "o")
    assert len(_legend_texts(right)) == len(cases)
    for ax in (left, right):
        assert "[-]" in ax.get_ylabel()
    assert "[km/h]" in right.get_xlabel()
