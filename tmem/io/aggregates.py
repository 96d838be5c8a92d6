"""Rerun drawings of aggregates: the DAF of every Monte Carlo sample and of every grid point
of a sweep, logged beside the re-run cases by ``tmem.io.recording.write_recording``.

``/ensemble/daf`` and ``/ensemble/speed_kmh`` on a ``sample`` sequence timeline (one row per
sample id), with the summary's thresholds; ``/sweep/daf/case_k`` on a ``speed_kmh``
timeline (km/h, rounded), ``/sweep/daf_by_case`` bars at the speed nearest 320 km/h and
``/sweep/about`` the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["EnsembleDAF", "log_ensemble", "ensemble_blueprint", "log_sweep", "sweep_blueprint"]


@dataclass(frozen=True)
class EnsembleDAF:
    """DAF of every sample of an ensemble, logged on a ``sample`` sequence timeline.

    sample_id : ndarray, shape (n,) int; daf : ndarray, shape (n,) [-];
    speed_kmh : ndarray, shape (n,) [km/h]; thresholds : DAF thresholds of the summary.
    """

    sample_id: np.ndarray
    daf: np.ndarray
    speed_kmh: np.ndarray
    thresholds: tuple[float, ...] = ()


def _markdown(rec, entity: str, text: str) -> None:
    import rerun as rr

    rec.log(entity, rr.TextDocument(text, media_type="text/markdown"), static=True)


def log_ensemble(rec, ens: EnsembleDAF) -> None:
    import rerun as rr

    ids = np.asarray(ens.sample_id, dtype=np.int64)
    daf = np.asarray(ens.daf, dtype=float)
    ok = np.isfinite(daf)
    ids, daf, speed = ids[ok], daf[ok], np.asarray(ens.speed_kmh, dtype=float)[ok]
    if not len(daf):
        return
    o = np.argsort(ids, kind="stable")
    rec.log("/ensemble/daf", rr.SeriesPoints(names=["DAF"], marker_sizes=[2.0]), static=True)
    rec.send_columns("/ensemble/daf", indexes=[rr.TimeColumn("sample", sequence=ids[o])],
                     columns=rr.Scalars.columns(scalars=daf[o]))
    rec.log("/ensemble/speed_kmh", rr.SeriesPoints(names=["speed [km/h]"], marker_sizes=[2.0]),
            static=True)
    rec.send_columns("/ensemble/speed_kmh", indexes=[rr.TimeColumn("sample", sequence=ids[o])],
                     columns=rr.Scalars.columns(scalars=speed[o]))
    lo, hi = float(daf.min()), float(daf.max())
    n_bins = int(min(50, max(5, math.ceil(math.sqrt(len(daf))))))
    counts, edges = np.histogram(daf, bins=n_bins, range=(lo, hi if hi > lo else lo + 1e-3))
    rec.log("/ensemble/daf_histogram", rr.BarChart(counts.astype(np.float64),
                                                   abscissa=0.5 * (edges[1:] + edges[:-1])),
            static=True)
    thr = ", ".join(f"P(DAF > {t:g}) = {np.mean(daf > t):.3f}" for t in ens.thresholds)
    _markdown(rec, "/ensemble/about",
              f"# DAF over {len(daf)} samples\n\nmin {lo:.3f}, median {np.median(daf):.3f}, "
              f"max {hi:.3f}. {thr}\n\n`/ensemble/daf` on the `sample` timeline (sample id); "
              "`/ensemble/daf_histogram`: counts per DAF bin (x axis: bin centre DAF). The "
              "other tabs are the most severe samples, re-run with recording on.")


def ensemble_blueprint():
    import rerun.blueprint as rrb

    return rrb.Horizontal(
        rrb.Vertical(rrb.BarChartView(origin="/ensemble/daf_histogram",
                                      name="DAF distribution (counts)"),
                     rrb.TextDocumentView(origin="/ensemble/about", name="Summary")),
        rrb.Vertical(rrb.TimeSeriesView(origin="/ensemble/daf",
                                        name="DAF per sample (timeline sample)"),
                     rrb.TimeSeriesView(origin="/ensemble/speed_kmh",
                                        name="Speed per sample (timeline sample)")),
        name="ensemble")




# ------------------------------------------------------------------------------ sweeps
def log_sweep(rec, rows) -> None:
    import rerun as rr

    cases = sorted({r.case for r in rows})
    speeds = sorted({r.speed_kmh for r in rows})
    daf = {(r.case, r.speed_kmh): r.daf for r in rows}
    for case in cases:
        pts = [(v, daf[(case, v)]) for v in speeds
               if (case, v) in daf and np.isfinite(daf[(case, v)])]
        if not pts:
            continue
        v, d = (np.array(a) for a in zip(*pts))
        rec.log(f"/sweep/daf/case_{case}", rr.SeriesLines(names=[f"case {case}"]), static=True)
        rec.send_columns(f"/sweep/daf/case_{case}",
                         indexes=[rr.TimeColumn("speed_kmh", sequence=np.rint(v).astype(np.int64))],
                         columns=rr.Scalars.columns(scalars=d))
    # bars per case at the speed nearest 320 km/h (the paper's Fig. 6): seen on any timeline
    v0 = min(speeds, key=lambda v: (abs(v - 320.0), v))
    bars = np.array([daf.get((c, v0), np.nan) for c in cases], dtype=float)
    rec.log("/sweep/daf_by_case", rr.BarChart(np.nan_to_num(bars), abscissa=np.array(cases, float)),
            static=True)
    head = "| km/h | " + " | ".join(f"case {c}" for c in cases) + " |"
    table = [head, "|" + "---|" * (len(cases) + 1)] + [
        f"| {v:g} | " + " | ".join(f"{daf.get((c, v), np.nan):.3f}" for c in cases) + " |"
        for v in speeds]
    _markdown(rec, "/sweep/about",
        f"# Sweep: {len(cases)} void patterns x {len(speeds)} speeds\n\n"
        "DAF = max contact force / static wheel load. Case 1: one hanging sleeper; case "
        "k >= 2: two, with k - 1 supported sleepers between.\n\n" + "\n".join(table) + "\n\n"
        f"Bars: the DAF of each case at {v0:g} km/h. The DAF-against-speed plot uses the "
        "`speed_kmh` timeline (km/h, rounded): pick it in the time panel (the other tabs, the "
        "cases re-run with recording on, use `position_mm` or `time`).")


def sweep_blueprint():
    import rerun.blueprint as rrb

    return rrb.Horizontal(
        rrb.Vertical(rrb.BarChartView(origin="/sweep/daf_by_case", name="DAF per case"),
                     rrb.TimeSeriesView(origin="/sweep/daf",
                                        name="DAF against speed (timeline speed_kmh)")),
        rrb.TextDocumentView(origin="/sweep/about", name="DAF table"), name="sweep")
