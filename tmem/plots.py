"""PNG plots of an ensemble's DAF distribution (written next to ``summary.json``).

``daf_histogram.png``
    Histogram of DAF [-] with the thresholds and the P95 estimate (and its CI) marked.
``daf_vs_speed.png``
    DAF of each sample against its speed [km/h], with the per-band P95 and its CI.
``exceedance.png``
    Empirical exceedance curve ``P(DAF > d) = 1 - ECDF(d)`` on a log axis, with the
    pointwise Wilson band and the threshold estimates from the summary.
``p95_convergence.png``
    Running P95 and its distribution-free CI against the number of samples (log axis):
    has the Monte Carlo estimate settled?

and of a pattern x speed sweep (``tmem sweep``, :func:`write_sweep_plots`):

``fig6_contact_force.png``
    Contact force of the front wheel against its position near the hanging sleepers, one
    panel per case, at one speed (the source paper's Fig. 6).
``fig7_daf.png``
    DAF per case, one line per speed, and DAF against speed, one line per case (Fig. 7).

Each file is drawn to ``name.tmp.png`` in ``out_dir`` and moved into place with
``os.replace``, so a reader never sees a half-written image.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Sequence

import matplotlib

matplotlib.use("Agg")  # files only: no display needed on a compute node

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .stats import running_quantile, wilson_interval  # noqa: E402

__all__ = ["write_plots", "write_sweep_plots", "PLOT_FILES", "SWEEP_PLOT_FILES", "DPI"]

PLOT_FILES = ("daf_histogram.png", "daf_vs_speed.png", "exceedance.png",
              "p95_convergence.png")
SWEEP_PLOT_FILES = ("fig6_contact_force.png", "fig7_daf.png")
DPI = 120


def _nan(value) -> float:
    """JSON null (undefined bound) -> NaN."""
    return np.nan if value is None else float(value)


def _save(fig, out_dir: Path, name: str) -> Path:
    final = out_dir / name
    tmp = out_dir / (Path(name).stem + ".tmp.png")
    try:
        fig.tight_layout()
        fig.savefig(tmp, dpi=DPI, format="png")
        os.replace(tmp, final)
    finally:
        plt.close(fig)
        if tmp.exists():
            tmp.unlink()
    return final


def _mark_thresholds(ax, thresholds: Sequence[float]) -> None:
    for i, t in enumerate(thresholds):
        ax.axvline(t, color="tab:red", ls="--", lw=1.0,
                   label="thresholds" if i == 0 else None)


def _histogram(daf, summary, thresholds):
    fig, ax = plt.subplots(figsize=(7, 4.5))
    bins = min(60, max(10, int(np.sqrt(daf.size))))
    ax.hist(daf, bins=bins, color="tab:blue", alpha=0.8)
    p95 = summary["percentiles"].get("P95")
    if p95 is not None:
        lo, hi = _nan(p95["lo"]), _nan(p95["hi"])
        if np.isfinite(lo) and np.isfinite(hi):
            ax.axvspan(lo, hi, color="k", alpha=0.12, label="P95 CI")
        ax.axvline(_nan(p95["estimate"]), color="k", lw=1.5,
                   label=f"P95 = {_nan(p95['estimate']):.3f}")
    _mark_thresholds(ax, thresholds)
    ax.set_xlabel("DAF = max contact force / static wheel load [-]")
    ax.set_ylabel("number of samples [-]")
    ax.set_title(f"DAF distribution ({daf.size} samples)")
    ax.legend()
    return fig


def _vs_speed(daf, speed_kmh, summary, thresholds):
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.scatter(speed_kmh, daf, s=8, alpha=0.5, color="tab:blue", label="samples")
    bands = [b for b in summary.get("by_speed_band", []) if b["n"] > 0]
    if bands:
        mid = np.array([0.5 * (b["lo_kmh"] + b["hi_kmh"]) for b in bands])
        est = np.array([_nan(b["percentiles"]["P95"]["estimate"]) for b in bands])
        lo = np.array([_nan(b["percentiles"]["P95"]["lo"]) for b in bands])
        hi = np.array([_nan(b["percentiles"]["P95"]["hi"]) for b in bands])
        # An undefined bound (too few samples in the band) is drawn as no bar.
        err = np.vstack([np.nan_to_num(est - lo, nan=0.0), np.nan_to_num(hi - est, nan=0.0)])
        half_width = np.array([0.5 * (b["hi_kmh"] - b["lo_kmh"]) for b in bands])
        ax.errorbar(mid, est, xerr=half_width, yerr=err, fmt="s", color="k", capsize=3,
                    label="P95 per speed band (CI)")
        for b in bands:
            ax.axvline(b["lo_kmh"], color="0.85", lw=0.8, zorder=0)
    for i, t in enumerate(thresholds):
        ax.axhline(t, color="tab:red", ls="--", lw=1.0, label="thresholds" if i == 0 else None)
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("DAF [-]")
    ax.set_title("DAF against speed")
    ax.legend()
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
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.fill_between(run["n"], run["lo"], run["hi"], color="tab:blue", alpha=0.2,
                    label=f"{100 * conf:g} % CI (order statistics)")
    ax.plot(run["n"], run["estimate"], "o-", ms=3, color="tab:blue", label="P95 estimate")
    # Below n = log(alpha/2) / log(0.95) (72 at 95 %) no order statistic can serve as the
    # upper bound; the bounds are also drawn as lines so the lower one shows there alone.
    ax.plot(run["n"], run["lo"], lw=0.8, color="tab:blue", alpha=0.6)
    ax.plot(run["n"], run["hi"], lw=0.8, color="tab:blue", alpha=0.6)
    final, lo, hi = run["estimate"][-1], run["lo"][-1], run["hi"][-1]
    ax.axhline(final, color="k", lw=0.8, ls=":", label=f"final P95 = {final:.3f}")
    ax.set_xscale("log")
    ax.set_xlabel("number of samples [-]")
    ax.set_ylabel("P95 of DAF [-]")
    if np.isfinite(lo) and np.isfinite(hi):
        ax.set_title(f"Running P95: final CI [{lo:.3f}, {hi:.3f}] "
                     f"(half-width {0.5 * (hi - lo):.3f})")
    else:
        ax.set_title("Running P95: too few samples for a two-sided CI")
    ax.legend()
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


# ---------------------------------------------------------------------------------------
# Pattern x speed sweeps


def _case_label(case: int) -> str:
    return "case 1: one void" if case == 1 else f"case {case}: {case - 1} supported between"


def _fig6(series, speed_kmh: float, static_load: float):
    cases = sorted(series)
    ncol = 2 if len(cases) > 1 else 1
    nrow = (len(cases) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(11, 2.4 * nrow + 0.8), sharex=True,
                             sharey=True, squeeze=False)
    for ax, case in zip(axes.flat, cases):
        x, f, voids = series[case]
        ax.plot(x, f / 1e3, color="tab:blue", lw=1.0)
        k = int(np.argmax(f))
        ax.plot(x[k], f[k] / 1e3, "v", color="tab:red", ms=5)
        ax.annotate(f"{f[k] / 1e3:.1f} kN", (x[k], f[k] / 1e3), textcoords="offset points",
                    xytext=(6, -2), fontsize=8, color="tab:red")
        for i, xv in enumerate(voids):
            ax.axvline(xv, color="0.4", ls=":", lw=1.0, label="hanging sleeper" if i == 0 else None)
        ax.axhline(static_load / 1e3, color="0.7", lw=0.8, label="static wheel load")
        ax.set_title(_case_label(case), fontsize=10)
        ax.grid(alpha=0.3)
    far = max(max(v) for _, _, v in series.values())
    axes.flat[0].set_xlim(-3.0, far + 8.0)  # near the voids: the front wheel's response
    for ax in axes.flat[len(cases):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("front-wheel position x [m]")
    for ax in axes[:, 0]:
        ax.set_ylabel("contact force [kN]")
    axes.flat[0].legend(fontsize=8, loc="lower left")
    fig.suptitle(f"Front-wheel contact force near the hanging sleepers at {speed_kmh:g} km/h")
    return fig


def _fig7(cases, speeds_kmh, daf):
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8))
    cmap = plt.get_cmap("viridis")
    for i, v in enumerate(speeds_kmh):
        a.plot(cases, daf[i], "o-", ms=3, lw=1.0,
               color=cmap(i / max(1, len(speeds_kmh) - 1)), label=f"{v:g} km/h")
    a.set_xticks(cases)
    a.set_xlabel("case (case k >= 2: k - 1 supported sleepers between two voids)")
    a.set_ylabel("DAF = max contact force / static wheel load [-]")
    a.set_title("DAF per case, one line per speed")
    a.legend(fontsize=7, ncol=2)
    a.grid(alpha=0.3)
    cmap = plt.get_cmap("tab10")
    for j, c in enumerate(cases):
        b.plot(speeds_kmh, daf[:, j], "o-", ms=3, lw=1.4 if c in (1, 2) else 1.0,
               color=cmap(j % 10), label=f"case {c}")
    b.set_xlabel("speed [km/h]")
    b.set_ylabel("DAF [-]")
    b.set_title("DAF against speed, one line per case")
    b.legend(fontsize=7, ncol=2)
    b.grid(alpha=0.3)
    return fig


def write_sweep_plots(out_dir, cases, speeds_kmh, daf, series=None, figure_speed_kmh=None,
                      static_load=None) -> list[Path]:
    """Draw the sweep figures into ``out_dir`` (created if missing).

    Parameters
    ----------
    cases : sequence of int, shape (n_cases,); speeds_kmh : sequence, shape (n_speeds,) [km/h]
    daf : array_like, shape (n_speeds, n_cases) [-], NaN where an instance diverged
    series : dict case -> (x [m] (n,), contact force [N] (n,), void positions [m]), the
        front wheel at ``figure_speed_kmh``; Fig. 6 is drawn only when given and non-empty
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
