"""PNG plots of an ensemble's DAF distribution (written next to ``summary.json``).

``daf_histogram.png``
    Histogram of DAF [-] with the thresholds and the P95 estimate (and its CI) marked.
``daf_vs_speed.png``
    DAF of each sample against its speed [km/h], with the per-band P95 and its CI.
``exceedance.png``
    Empirical exceedance curve ``P(DAF > d) = 1 - ECDF(d)`` on a log axis, with the
    pointwise Wilson band and the threshold estimates from the summary.
``p95_convergence.png``
    Running P95 and its distribution-free CI against the number of samples (linear
    axis): has the Monte Carlo estimate settled?

A percentile's order-statistic interval has no upper bound below a minimum sample size
(72 for P95 at 95 %, :func:`tmem.stats.quantile_ci_min_samples`). Such a bound is drawn
open-ended (a dashed bar with an arrow to the edge of the axes and a hollow marker, or a
hatched band to the edge) and the legend says why: an undefined bound is not a tight one.

and of a pattern x speed sweep (``tmem sweep``, :func:`write_sweep_plots`):

``fig6_contact_force.png``
    Contact force of every wheel against the front wheel's position near the hanging
    sleepers, one panel per case, at one speed (the source paper's Fig. 6), with the
    maximum over all wheels (the one the DAF takes) marked and its wheel named.
``fig7_daf.png``
    DAF per case (categories: markers side by side per speed, no lines across cases), and
    DAF against speed, one line per case (Fig. 7).

and of a sensitivity analysis (``tmem sensitivity``, :func:`write_sensitivity_plot`):

``sensitivity.png``
    One panel per output: the inputs ranked by the primary index (delta for given data, the
    total Sobol index ST for a design) as horizontal bars with their confidence intervals,
    the other indices as markers with theirs; given data: the noise input's upper bound as
    a dashed line (an input below it is not shown to matter).

and of the speed restrictions of ``tmem limits`` (:func:`write_limits_plots`,
:func:`write_limits_map`):

``limits_cluster_<k>.png``
    DAF against speed of cluster k: the sampled curve (grid and refined speeds), the
    criterion's DAF level, the failing speed bands shaded, the permissible speed marked.
``limits_map.png``
    DAF over gap x speed for a void shape, with the criterion's contour between the safe
    and the unsafe region.

Each file is drawn to ``name.tmp.png`` in ``out_dir`` and moved into place with
``os.replace``, so a reader never sees a half-written image.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import matplotlib

matplotlib.use("Agg")  # files only: no display needed on a compute node

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from ..stats import quantile_ci_min_samples, running_quantile, wilson_interval  # noqa: E402
from .files import replace_atomically  # noqa: E402

__all__ = ["write_plots", "write_sweep_plots", "write_limits_plots", "write_limits_map",
           "write_sensitivity_plot", "write_amplification_plot", "write_psd_plot", "PLOT_FILES",
           "SWEEP_PLOT_FILES", "LIMITS_MAP_FILE", "DPI", "AMPLIFICATION_PLOT", "PSD_PLOT"]

AMPLIFICATION_PLOT = "amplification.png"
PSD_PLOT = "irregularity_psd.png"

PLOT_FILES = ("daf_histogram.png", "daf_vs_speed.png", "exceedance.png",
              "p95_convergence.png")
SWEEP_PLOT_FILES = ("fig6_contact_force.png", "fig7_daf.png")
LIMITS_MAP_FILE = "limits_map.png"
DPI = 120


def _nan(value) -> float:
    """JSON null (undefined bound) -> NaN."""
    return np.nan if value is None else float(value)


def _save(fig, out_dir: Path, name: str) -> Path:
    try:
        if fig.get_layout_engine() is None:  # a figure may set its own (Fig. 6)
            fig.tight_layout()
            # tight_layout leaves a placeholder layout engine behind, and savefig draws a
            # figure that has one twice (once to lay it out): the layout is done, so drop
            # it. The same pixels, one draw fewer (the four DAF plots: 1.05 -> 0.93 s)
            fig.set_layout_engine(None)
        return replace_atomically(out_dir / name,
                                  lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    finally:
        plt.close(fig)


def _mark_thresholds(ax, thresholds: Sequence[float]) -> None:
    for i, t in enumerate(thresholds):
        ax.axvline(t, color="tab:red", ls="--", lw=1.0,
                   label="thresholds" if i == 0 else None)


def _open_note(q: float, conf: float) -> str:
    """Legend text for a percentile bound that is not defined at this sample size."""
    return (f"too few samples for a two-sided {100 * conf:g} % interval "
            f"(P{100 * q:g} needs n >= {quantile_ci_min_samples(q, conf)})")


def _histogram(daf, summary, thresholds):
    conf = float(summary.get("confidence", 0.95))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    bins = min(60, max(10, int(np.sqrt(daf.size))))
    ax.hist(daf, bins=bins, color="tab:blue", alpha=0.8)
    _mark_thresholds(ax, thresholds)
    p95 = summary["percentiles"].get("P95")
    if p95 is not None:
        lo, hi = _nan(p95["lo"]), _nan(p95["hi"])
        if np.isfinite(lo) and np.isfinite(hi):
            ax.axvspan(lo, hi, color="k", alpha=0.12, label=f"{100 * conf:g} % CI of P95")
        elif np.isfinite(lo):
            # Open above: shaded to the edge of the axes, hatched, and said in the legend.
            x_lim = ax.get_xlim()
            ax.axvspan(lo, x_lim[1], facecolor="k", alpha=0.12, hatch="//", edgecolor="0.3",
                       label="CI of P95 open above: " + _open_note(0.95, conf))
            ax.set_xlim(x_lim)
        ax.axvline(_nan(p95["estimate"]), color="k", lw=1.5,
                   label=f"P95 = {_nan(p95['estimate']):.3f}")
    ax.set_xlabel("DAF = max contact force / static wheel load [-]")
    ax.set_ylabel("number of samples [-]")
    ax.set_title(f"DAF distribution ({daf.size} samples)")
    long = any(len(t) > 40 for t in ax.get_legend_handles_labels()[1])
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14),
              ncol=1 if long else 3, frameon=False)
    return fig


def _vs_speed(daf, speed_kmh, summary, thresholds):
    conf = float(summary.get("confidence", 0.95))
    fig, ax = plt.subplots(figsize=(7, 4.8))
    ax.scatter(speed_kmh, daf, s=8, alpha=0.5, color="tab:blue", label="samples")
    for i, t in enumerate(thresholds):
        ax.axhline(t, color="tab:red", ls="--", lw=1.0, label="thresholds" if i == 0 else None)
    bands = [b for b in summary.get("by_speed_band", []) if b["n"] > 0]
    handles = []
    if bands:
        mid = np.array([0.5 * (b["lo_kmh"] + b["hi_kmh"]) for b in bands])
        est = np.array([_nan(b["percentiles"]["P95"]["estimate"]) for b in bands])
        lo = np.array([_nan(b["percentiles"]["P95"]["lo"]) for b in bands])
        hi = np.array([_nan(b["percentiles"]["P95"]["hi"]) for b in bands])
        half_width = np.array([0.5 * (b["hi_kmh"] - b["lo_kmh"]) for b in bands])
        for b in bands:
            ax.axvline(b["lo_kmh"], color="0.85", lw=0.8, zorder=0)
        finite = np.concatenate([daf, est, lo[np.isfinite(lo)], hi[np.isfinite(hi)]])
        y0, y1 = float(finite.min()), float(finite.max())
        pad = 0.08 * (y1 - y0 if y1 > y0 else 1.0)
        bottom, top = y0 - pad, y1 + pad
        ax.set_ylim(bottom, top)
        # A bound that does not exist (too few samples in the band) is not a tight one:
        # the bar runs dashed to the edge of the axes with an arrow, the marker is hollow.
        open_hi, open_lo = ~np.isfinite(hi), ~np.isfinite(lo)
        closed = ~(open_hi | open_lo)
        err = np.vstack([np.where(open_lo, 0.0, est - lo), np.where(open_hi, 0.0, hi - est)])
        ax.errorbar(mid, est, xerr=half_width, yerr=err, fmt="none", ecolor="k", capsize=3)
        ax.plot(mid[closed], est[closed], "s", color="k", ms=7)
        ax.plot(mid[~closed], est[~closed], "s", mfc="white", mec="k", mew=1.5, ms=7)
        if open_hi.any():
            ax.vlines(mid[open_hi], est[open_hi], top, colors="k", linestyles="--", lw=1.2)
            ax.plot(mid[open_hi], np.full(open_hi.sum(), top), "^", color="k", ms=7,
                    clip_on=False)
        if open_lo.any():
            ax.vlines(mid[open_lo], bottom, est[open_lo], colors="k", linestyles="--", lw=1.2)
            ax.plot(mid[open_lo], np.full(open_lo.sum(), bottom), "v", color="k", ms=7,
                    clip_on=False)
        handles.append(Line2D([], [], color="k", marker="s", ms=7,
                              label=f"P95 per speed band ({100 * conf:g} % CI)"))
        if (~closed).any():
            handles.append(Line2D([], [], color="k", ls="--", marker="^", mfc="white", ms=7,
                                  label="P95, CI open-ended: " + _open_note(0.95, conf)))
    h, _ = ax.get_legend_handles_labels()
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("DAF = max contact force / static wheel load [-]")
    ax.set_title("DAF against speed")
    ax.legend(handles=h + handles, fontsize=8, loc="upper center",
              bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
    return fig


def _exceedance(daf, summary, thresholds):
    conf = float(summary.get("confidence", 0.95))
    xs = np.sort(daf)
    n = xs.size
    # After the i-th smallest value (0-based) n - 1 - i samples remain above it (ties aside).
    k = n - 1 - np.arange(n)
    keep = k > 0  # P = 0 has no place on a log axis
    # Each step holds until the next order statistic; the last one (k = 1) ends at the
    # sample maximum, where the curve drops to 0 off the axis.
    x_step = np.append(xs[keep], xs[-1]) if keep.any() else xs[:0]
    k_step = np.append(k[keep], k[keep][-1:])
    lo, hi = wilson_interval(k_step, n, conf)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.fill_between(x_step, lo, hi, step="post", color="tab:blue", alpha=0.2,
                    label=f"Wilson {100 * conf:g} % band")
    ax.step(x_step, k_step / n, where="post", color="tab:blue", label="1 - ECDF")
    _mark_thresholds(ax, thresholds)
    ex = [e for e in summary.get("exceedance", []) if e["count"] > 0]
    if ex:
        t = np.array([e["threshold"] for e in ex])
        p = np.array([e["probability"] for e in ex])
        err = np.vstack([p - np.array([_nan(e["lo"]) for e in ex]),
                         np.array([_nan(e["hi"]) for e in ex]) - p])
        ax.errorbar(t, p, yerr=err, fmt="o", color="tab:red", capsize=3,
                    label="P(DAF > threshold)")
    ax.set_yscale("log")
    ax.set_ylim(bottom=0.5 * min(1.0 / n, float(np.min(lo)) if lo.size else 1.0 / n))
    ax.set_xlabel("DAF d [-]")
    ax.set_ylabel("exceedance probability P(DAF > d) [-]")
    ax.set_title("Exceedance curve")
    ax.legend()
    return fig


def _convergence(daf, summary):
    conf = float(summary.get("confidence", 0.95))
    run = running_quantile(daf, 0.95, conf)
    n_min = quantile_ci_min_samples(0.95, conf)
    n, est, lo, hi = run["n"], run["estimate"], run["lo"], run["hi"]
    fig, ax = plt.subplots(figsize=(7, 4.8))
    # Linear sample axis: the later samples, where the estimate settles, get the room.
    closed = np.isfinite(lo) & np.isfinite(hi)
    ax.fill_between(n, lo, hi, where=closed, color="tab:blue", alpha=0.25, lw=0,
                    label=f"{100 * conf:g} % CI (order statistics)")
    ax.plot(n, est, "o-", ms=3, color="tab:blue", label="P95 estimate")
    ax.plot(n, lo, lw=0.8, color="tab:blue")
    ax.plot(n, hi, lw=0.8, color="tab:blue")
    finite = np.concatenate([est, lo[np.isfinite(lo)], hi[np.isfinite(hi)]])
    y0, y1 = float(finite.min()), float(finite.max())
    pad = 0.08 * (y1 - y0 if y1 > y0 else 1.0)
    ax.set_ylim(y0 - pad, y1 + pad)
    if (~closed).any():
        # Below n_min no order statistic can be the upper bound: the band is open above,
        # drawn hatched from the lower bound to the top of the axes.
        top = np.full(n.shape, y1 + pad)
        base = np.where(np.isfinite(lo), lo, y0 - pad)
        ax.fill_between(n, base, top, where=~closed, facecolor="none", edgecolor="tab:blue",
                        hatch="//", lw=0, alpha=0.6,
                        label="CI open above: " + _open_note(0.95, conf))
        if n[-1] >= n_min:
            ax.axvline(n_min, color="0.5", lw=0.8, ls="--")
            ax.annotate(f"n = {n_min}", (n_min, y0 - pad), xytext=(3, 3),
                        textcoords="offset points", fontsize=8, color="0.4")
    final, f_lo, f_hi = est[-1], lo[-1], hi[-1]
    ax.axhline(final, color="k", lw=0.8, ls=":", label=f"final P95 = {final:.3f}")
    ax.set_xlim(0, n[-1] * 1.02)
    ax.set_xlabel("number of samples [-]")
    ax.set_ylabel("P95 of DAF [-]")
    if np.isfinite(f_lo) and np.isfinite(f_hi):
        ax.set_title(f"Running P95: final CI [{f_lo:.3f}, {f_hi:.3f}] "
                     f"(half-width {0.5 * (f_hi - f_lo):.3f})")
    else:
        ax.set_title("Running P95: too few samples for a two-sided CI")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2,
              frameon=False)
    return fig


def write_plots(out_dir, daf, speed_kmh, summary: dict,
                thresholds: Sequence[float]) -> list[Path]:
    """Draw the four DAF plots into ``out_dir`` (created if missing).

    Parameters
    ----------
    out_dir : path-like
        Destination folder.
    daf : array_like, shape (n,)
        DAF of each sample [-], in sample-id order (the convergence plot accumulates in this
        order), no NaN.
    speed_kmh : array_like, shape (n,)
        Speed of each sample [km/h].
    summary : dict
        The :func:`tmem.stats.summarize` dict of the same samples (percentiles, bands,
        exceedances and confidence level are taken from it).
    thresholds : sequence of float
        DAF thresholds [-] to mark.

    Returns
    -------
    list of Path
        The written files, in the order of :data:`PLOT_FILES`.
    """
    x = np.asarray(daf, dtype=float)
    v = np.asarray(speed_kmh, dtype=float)
    if x.ndim != 1 or x.size == 0 or v.shape != x.shape:
        raise ValueError("daf and speed_kmh must be non-empty 1-D arrays of the same shape")
    if np.isnan(x).any():
        raise ValueError("daf contains NaN; drop diverged samples before plotting")
    thresholds = [float(t) for t in thresholds]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    makers: list[Callable] = [
        lambda: _histogram(x, summary, thresholds),
        lambda: _vs_speed(x, v, summary, thresholds),
        lambda: _exceedance(x, summary, thresholds),
        lambda: _convergence(x, summary),
    ]
    return [_save(make(), out_dir, name) for name, make in zip(PLOT_FILES, makers)]


def write_amplification_plot(out_dir, local, global_) -> Path:
    """Histogram of the void-induced amplification of a paired ensemble (``--paired``): the
    largest contact force near the voids with voids over without (``local``), and the
    passage's largest force with over without (``global_``); NaN entries are left out."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for values, label in ((local, "near the voids (local)"), (global_, "whole passage (global)")):
        v = np.asarray(values, dtype=float)
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=min(60, max(10, int(np.sqrt(v.size)))), alpha=0.6,
                    label=f"{label}: median {np.median(v):.3f}, n = {v.size}")
    ax.axvline(1.0, color="k", lw=0.8)
    ax.set_xlabel("void-induced amplification: max force with voids / without [-]")
    ax.set_ylabel("samples")
    ax.legend()
    return _save(fig, Path(out_dir), AMPLIFICATION_PLOT)


def write_psd_plot(out_dir, omega, psd, target_omega, target, band) -> Path:
    """The PSD of a profile realisation (Welch) against its target spectrum, per rad/m."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.loglog(omega[1:], psd[1:], lw=0.8, label="realisation (Welch, over the run)")
    ax.loglog(target_omega, target, "k", lw=1.5, label="target")
    for b in band:
        ax.axvline(b, color="0.5", ls=":", lw=0.8)
    ax.set_xlabel("wavenumber [rad/m]")
    ax.set_ylabel("PSD [m$^2$/(rad/m)]")
    ax.legend()
    return _save(fig, Path(out_dir), PSD_PLOT)


# ---------------------------------------------------------------------------------------
# Pattern x speed sweeps


def _case_label(case: int) -> str:
    return "case 1: one void" if case == 1 else f"case {case}: {case - 1} supported between"


def _fig6(series, speed_kmh: float, static_load: float):
    cases = sorted(series)
    ncol = 2 if len(cases) > 1 else 1
    nrow = (len(cases) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(11, 2.6 * nrow + 1.0), sharex=True,
                             sharey=True, squeeze=False)
    far = max(max(v) for _, _, v in series.values())
    x_hi = far + 8.0  # near the voids: the front wheel's response
    wheel_colours = ["tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown"]
    n_wheels = 1
    peaks = []
    for ax, case in zip(axes.flat, cases):
        x, f, voids = series[case]
        f = np.asarray(f, dtype=float).reshape(len(x), -1)  # (n, n_wheels) [N]
        n_wheels = f.shape[1]
        for j in range(n_wheels - 1, -1, -1):  # front wheel drawn last, on top
            ax.plot(x, f[:, j] / 1e3, color=wheel_colours[j % len(wheel_colours)],
                    lw=1.2 if j == 0 else 0.8, alpha=1.0 if j == 0 else 0.8,
                    label=_wheel_label(j))
        # The DAF is the maximum over all wheels, so that is the peak marked.
        k, j = np.unravel_index(int(np.argmax(f)), f.shape)
        peak = f[k, j] / 1e3
        ax.plot(x[k], peak, "v", color="tab:red", ms=6)
        which = "" if n_wheels == 1 else f", {_wheel_label(j)}"
        peaks.append((ax, float(x[k]), peak, f"max {peak:.1f} kN{which}"))
        x_hi = max(x_hi, float(x[k]) + 3.0)
        for i, xv in enumerate(voids):
            ax.axvline(xv, color="0.4", ls=":", lw=1.0, label="hanging sleeper" if i == 0 else None)
        ax.axhline(static_load / 1e3, color="0.7", lw=0.8, label="static wheel load")
        ax.set_title(_case_label(case), fontsize=10)
        ax.grid(alpha=0.3)
    axes.flat[0].set_xlim(-3.0, x_hi)
    for ax, xk, peak, text in peaks:  # the note beside the peak, on the side with room
        right = xk > 0.5 * (x_hi - 3.0)
        ax.annotate(text, (xk, peak), textcoords="offset points",
                    xytext=(-6 if right else 6, -2), ha="right" if right else "left",
                    fontsize=8, color="tab:red")
    for ax in axes.flat[len(cases):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("front-wheel position x [m]")
    for ax in axes[:, 0]:
        ax.set_ylabel("contact force [kN]")
    h, lab = axes.flat[0].get_legend_handles_labels()
    order = sorted(range(len(h)), key=lambda i: (not lab[i].startswith("wheel"), lab[i]))
    h = [h[i] for i in order]
    h.append(Line2D([], [], color="tab:red", marker="v", ls="none",
                    label="maximum over all wheels (the DAF's)" if n_wheels > 1
                    else "maximum (front wheel only given)"))
    fig.legend(handles=h, fontsize=8, loc="lower center", ncol=min(len(h), 4), frameon=False)
    what = "Contact force of every wheel" if n_wheels > 1 else "Front-wheel contact force"
    fig.suptitle(f"{what} near the hanging sleepers at {speed_kmh:g} km/h")
    # Room below the panels for the figure's one legend.
    fig.set_layout_engine("tight", rect=(0, 0.07 if nrow > 1 else 0.12, 1, 1))
    return fig


def _wheel_label(j: int) -> str:
    return "wheel 1 (front)" if j == 0 else f"wheel {j + 1}"


def _fig7(cases, speeds_kmh, daf):
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5.4))
    cmap = plt.get_cmap("viridis")
    # The cases are categories (void patterns), not points on a scale: markers per case,
    # side by side for the speeds, and no line from one case to the next.
    pos = np.arange(len(cases))
    n_speeds = len(speeds_kmh)
    width = 0.7
    shift = (np.arange(n_speeds) - 0.5 * (n_speeds - 1)) * (width / max(n_speeds, 1))
    for i, v in enumerate(speeds_kmh):
        a.plot(pos + shift[i], daf[i], ls="none", marker="o", ms=5,
               color=cmap(i / max(1, n_speeds - 1)), label=f"{v:g} km/h")
    for p in pos[:-1]:
        a.axvline(p + 0.5, color="0.85", lw=0.8, zorder=0)
    a.set_xticks(pos, [str(c) for c in cases])
    a.set_xlim(-0.5, len(cases) - 0.5)
    a.set_xlabel("case (1: one void; k >= 2: k - 1 supported sleepers between two voids)")
    a.set_ylabel("DAF = max contact force / static wheel load [-]")
    a.set_title("DAF per case, one marker per speed")
    a.legend(fontsize=7, ncol=min(n_speeds, 6), loc="upper center",
             bbox_to_anchor=(0.5, -0.14), frameon=False)
    a.grid(alpha=0.3, axis="y")
    cmap = plt.get_cmap("tab10")
    for j, c in enumerate(cases):
        b.plot(speeds_kmh, daf[:, j], "o-", ms=3, lw=1.4 if c in (1, 2) else 1.0,
               color=cmap(j % 10), label=f"case {c}")
    b.set_xlabel("speed [km/h]")
    b.set_ylabel("DAF [-]")
    b.set_title("DAF against speed, one line per case")
    b.legend(fontsize=7, ncol=min(len(cases), 5), loc="upper center",
             bbox_to_anchor=(0.5, -0.14), frameon=False)
    b.grid(alpha=0.3)
    return fig


def write_sweep_plots(out_dir, cases, speeds_kmh, daf, series=None, figure_speed_kmh=None,
                      static_load=None) -> list[Path]:
    """Draw the sweep figures into ``out_dir`` (created if missing).

    Parameters
    ----------
    cases : sequence of int, shape (n_cases,); speeds_kmh : sequence, shape (n_speeds,) [km/h]
    daf : array_like, shape (n_speeds, n_cases) [-], NaN where an instance diverged
    series : dict case -> (front-wheel x [m] (n,), contact force [N] (n, n_wheels) or the
        front wheel's alone (n,), void positions [m]) at ``figure_speed_kmh``; Fig. 6 is
        drawn only when given and non-empty, and marks the maximum over the wheels given
    static_load : static wheel load [N], marked in Fig. 6

    Returns the written files (Fig. 6 first when drawn).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    daf = np.asarray(daf, dtype=float)
    if daf.shape != (len(speeds_kmh), len(cases)):
        raise ValueError(f"daf must have shape (n_speeds, n_cases), got {daf.shape}")
    written = []
    if series:
        written.append(_save(_fig6(series, float(figure_speed_kmh), float(static_load)),
                             out_dir, SWEEP_PLOT_FILES[0]))
    written.append(_save(_fig7(list(cases), list(speeds_kmh), daf), out_dir, SWEEP_PLOT_FILES[1]))
    return written


_INDEX_MARKERS = ("o", "s", "^", "D")


def sensitivity_figure(analysis):
    """The figure of ``sensitivity.png`` (see the module docstring) of a
    ``tmem.gsa.Analysis``."""
    from ..gsa import NOISE

    outputs = analysis.outputs
    primary = analysis.primary
    indices = list(dict.fromkeys(r["index"] for r in analysis.rows))
    others = [ix for ix in indices if ix != primary]
    n_inputs = len(analysis.inputs) + (1 if primary == "delta" else 0)
    fig, axes = plt.subplots(1, len(outputs), figsize=(5.2 * len(outputs), 1.2 + 0.42 * n_inputs),
                             squeeze=False, sharey=False)
    conf = analysis.meta.get("confidence", 0.95)
    for ax, out in zip(axes[0], outputs):
        ranked = analysis.ranking(out, primary)[::-1]  # largest at the top
        names = [r["input"] for r in ranked]
        y = np.arange(len(names))
        est = np.array([r["estimate"] for r in ranked])
        err = np.array([[r["estimate"] - r["lo"] for r in ranked],
                        [r["hi"] - r["estimate"] for r in ranked]])
        colors = ["0.75" if n == NOISE else "tab:blue" for n in names]
        ax.barh(y, est, xerr=err, color=colors, height=0.55, capsize=3,
                label=f"{primary} ({100 * conf:g} % CI)")
        by = {(r["input"], r["index"]): r for r in analysis.rows if r["output"] == out}
        for k, ix in enumerate(others):
            rows = [by.get((n, ix)) for n in names]
            yy = [yv + 0.22 * (k + 1) - 0.33 for yv, r in zip(y, rows) if r]
            xs = np.array([r["estimate"] for r in rows if r])
            lo = np.array([r["estimate"] - r["lo"] for r in rows if r])
            hi = np.array([r["hi"] - r["estimate"] for r in rows if r])
            ax.errorbar(xs, yy, xerr=[lo, hi], fmt=_INDEX_MARKERS[k % 4], ms=4, lw=1,
                        capsize=2, color=f"C{k + 1}", label=f"{ix} ({100 * conf:g} % CI)")
        noise = by.get((NOISE, primary))
        if noise is not None:
            ax.axvline(noise["hi"], color="0.4", ls="--", lw=1,
                       label=f"noise input's upper bound ({primary})")
        ax.set_yticks(y, names)
        ax.axvline(0.0, color="k", lw=0.6)
        ax.set_xlabel("sensitivity index [-]")
        ax.set_title(f"{out}: ranked by {primary}")
        ax.legend(fontsize=7, loc="lower right")
    return fig


def write_sensitivity_plot(out_dir, analysis) -> Path:
    """``sensitivity.png`` into ``out_dir``."""
    return _save(sensitivity_figure(analysis), Path(out_dir), "sensitivity.png")
def _limits_curve(label, samples, limit, criterion, quantile=None):
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    v = np.array([x.speed_kmh for x in samples])
    daf = np.array([x.daf for x in samples])
    static = next((x.static_wheel_load_N for x in samples if np.isfinite(x.static_wheel_load_N)),
                  np.nan)
    what = "DAF (max over the wheels)"
    if quantile is not None:
        q, n = quantile
        what = f"DAF, {q:g}-quantile over {n} rail profiles"
        ci = np.array([x.daf_ci for x in samples], dtype=float)
        both = np.isfinite(ci).all(axis=1)
        if both.any():
            ax.fill_between(v, ci[:, 0], ci[:, 1], where=both, color="tab:blue", alpha=0.15,
                            lw=0, label="its confidence interval")
        for j, side in enumerate(("lower", "upper")):
            if (np.isfinite(ci[:, j]) & ~both).any():
                ax.plot(v, np.where(both, np.nan, ci[:, j]), ":", color="tab:blue", lw=1.0,
                        label=f"its interval's {side} bound (the other undefined)")
    ax.plot(v, daf, "-", color="tab:blue", lw=1.2, label=what)
    grid = np.array([x.round == 0 for x in samples])
    ax.plot(v[grid], daf[grid], "o", ms=3, color="tab:blue", label="scanned speeds")
    if (~grid).any():
        ax.plot(v[~grid], daf[~grid], "s", ms=3, mfc="none", color="tab:orange",
                label="refined speeds")
    level = criterion.daf_level(static)
    ax.axhline(level, color="tab:red", ls="--", lw=1.0, label=criterion.describe(static))
    for k, (lo, hi) in enumerate(limit.unsafe_bands_kmh):
        ax.axvspan(lo, hi, color="tab:red", alpha=0.12, lw=0,
                   label="criterion fails (sampled speeds)" if k == 0 else None)
    if limit.permissible_speed_kmh is not None:
        ax.axvline(limit.permissible_speed_kmh, color="k", lw=1.2,
                   label=f"permissible speed {limit.permissible_speed_kmh:g} km/h"
                   + (" (top of the range)" if limit.status == "holds" else ""))
    bad = np.array([x.diverged for x in samples])
    if bad.any():
        ax.plot(v[bad], np.full(bad.sum(), level), "x", color="k", label="diverged")
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("DAF = max contact force / static wheel load [-]")
    ax.set_title(label)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2,
              frameon=False)
    return fig


def write_limits_plots(out_dir, clusters, criterion, quantile=None) -> list[Path]:
    """One ``limits_cluster_<k>.png`` per cluster; ``clusters``: (k, label, samples sorted
    by speed (tmem.speed_limits.Sample), tmem.speed_limits.SpeedLimit) each; ``criterion``:
    tmem.speed_limits.Criterion; ``quantile``: (level, realisations) when the curve is a
    quantile over rail profiles (its interval shaded). Returns the files."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [_save(_limits_curve(f"Cluster {k}: {label}", samples, limit, criterion, quantile),
                  out_dir, f"limits_cluster_{k}.png") for k, label, samples, limit in clusters]


def write_limits_map(out_dir, gaps_mm, speeds_kmh, daf, level, criterion_text, shape,
                     loss) -> Path:
    """``limits_map.png``: DAF [-] of shape (n_gaps, n_speeds) over gap [mm] x speed [km/h],
    the contour at the criterion's DAF ``level`` (labelled ``criterion_text``); ``shape``: the
    sleeper offsets of the void shape, ``loss`` its support loss."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    gaps, speeds = np.asarray(gaps_mm, float), np.asarray(speeds_kmh, float)
    daf = np.asarray(daf, dtype=float)
    fig, ax = plt.subplots(figsize=(8, 5))
    mesh = ax.pcolormesh(speeds, gaps, np.ma.masked_invalid(daf), shading="nearest",
                         cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="DAF = max contact force / static wheel load [-]")
    handles = []
    if len(gaps) > 1 and len(speeds) > 1 and np.nanmin(daf) < level < np.nanmax(daf):
        ax.contour(speeds, gaps, daf, levels=[level], colors="w", linewidths=2.0)
        handles.append(Line2D([], [], color="w", lw=2.0, label=criterion_text))
        ax.contourf(speeds, gaps, daf, levels=[level, np.inf], colors="none",
                    hatches=["//"])
        handles.append(plt.Rectangle((0, 0), 1, 1, facecolor="none", edgecolor="k",
                                     hatch="//", label="criterion fails"))
    bad = ~np.isfinite(daf)
    if bad.any():
        vv, gg = np.meshgrid(speeds, gaps)
        ax.plot(vv[bad], gg[bad], "x", color="r", ms=4)
        handles.append(Line2D([], [], ls="none", marker="x", color="r", label="diverged"))
    if len(shape) > 1 and list(shape) == list(range(len(shape))):
        what = f"{len(shape)} consecutive voided sleepers"
    else:
        what = "voided sleepers " + ", ".join(str(s) for s in shape)
    ax.set_title(f"{what}, support loss {loss:g} once the gap closes")
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("gap under each voided sleeper [mm]")
    if handles:
        ax.legend(handles=handles, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13),
                  ncol=len(handles), frameon=False)
    return _save(fig, out_dir, LIMITS_MAP_FILE)
