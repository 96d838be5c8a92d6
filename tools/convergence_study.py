"""Convergence study of the peak contact force over one hanging sleeper (docs/model.md,
"Verification ladder", rung 5).

The case of ``tests/test_convergence.py`` (section 4.2 case 1: 10-DOF vehicle, Table 2 as-is,
ballasted track, one fully hanging sleeper at x = 0, 320 km/h), shortened to what the void
needs, with longer and finer sequences than a test can afford:

* time step: peak per dt, its change, the observed order (np.polyfit on log-log) of the peak
  error and of the RMS error of the contact-force series against the finest run;
* element size: peak per h at a fixed dt, change per halving, local rates;
* truncated length: peak per length_ahead = length_behind.

The explicit part (sleepers, ballast, pads) limits dt in proportion to h: a run that
diverges (h = 0.125 m at dt = 8e-5 s, h = 0.025 m at 2e-5 s) is marked and left out of the
fits. Each table is printed as it is done. Run from the repository root::

    python tools/convergence_study.py                 # all three studies (several minutes)
    python tools/convergence_study.py --study h --h 0.5 0.25 0.125 0.0625 0.03125 --h-dt 1e-5
    python tools/convergence_study.py --study dt --dt 8e-5 4e-5 2e-5 1e-5 5e-6 2.5e-6
    python tools/convergence_study.py --stiff-shear   # the same with kappa G A -> infinity
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tmem.scenario import load_scenario  # noqa: E402
from tmem.simulate import run_batch  # noqa: E402

SCENARIO = ROOT / "scenarios" / "paper_4_2_case1.toml"
WHEEL_OFFSETS = (0.0, 2.5, 18.0, 20.5)  # [m] behind the front wheel: 2 l2, 2 l1, 2 l1 + 2 l2
# Void at sleeper 0: the segment front at the start, start - run_in + length_ahead, must stay
# below 0, and the last wheel (20.5 m behind the front one) must pass x = 0 before the end.
SHORT = dict(run_in_m=10.0, start_m=-3.0, passage_m=24.0, length_ahead_m=8.0, length_behind_m=8.0)


def scenario(stiff_shear: bool = False, **numerics):
    values = {**SHORT, **numerics}
    overrides = [f"numerics.{k}={v!r}" for k, v in values.items()]
    if stiff_shear:
        overrides.append("track.rail.shear_rigidity_N=1e14")
    return load_scenario(SCENARIO, overrides)[0]


def peak(result) -> float:
    """Peak contact force [N] over the passage, max over the wheels."""
    return float(np.max(result.max_contact_force))


def series_on_grid(result, grid_dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Contact-force rows at the steps that fall on multiples of grid_dt: (step ids, rows)."""
    steps = np.rint(result.t / result.dt).astype(np.int64)
    every = int(round(grid_dt / result.dt))
    keep = steps % every == 0
    return steps[keep] // every, result.contact_force[keep]


def series_rms_error(result, reference, grid_dt: float) -> float:
    a_id, a = series_on_grid(result, grid_dt)
    b_id, b = series_on_grid(reference, grid_dt)
    common, ia, ib = np.intersect1d(a_id, b_id, return_indices=True)
    e = a[ia] - b[ib]
    return float(np.sqrt(np.mean(e * e)))


def rate(x, y) -> float:
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def study_dt(dts, h, stiff_shear):
    t0 = time.perf_counter()
    res = run_batch([scenario(stiff_shear, dt_s=dt, element_length_m=h) for dt in dts])
    wall = time.perf_counter() - t0
    ref = res[-1]
    print(f"\n## time step (h = {h} m, reference dt = {dts[-1]:g} s, {wall:.1f} s)")
    print(f"{'dt [s]':>10} {'peak [N]':>14} {'peak - ref [N]':>15} {'rel':>10} {'series RMS err [N]':>19}")
    fit = []  # (dt, |peak error|, series RMS error) of the runs that did not diverge
    for k, (dt, r) in enumerate(zip(dts, res)):
        if r.diverged:
            print(f"{dt:10.3g} {'diverged':>14}")
            continue
        pk = peak(r)
        if k == len(dts) - 1:
            print(f"{dt:10.3g} {pk:14.3f} {'(ref)':>15}")
            continue
        rms = series_rms_error(r, ref, max(dts))
        fit.append((dt, abs(pk - peak(ref)), rms))
        print(f"{dt:10.3g} {pk:14.3f} {pk - peak(ref):15.3f} {(pk - peak(ref)) / peak(ref):10.2e} {rms:19.3f}")
    if len(fit) >= 2:
        d, ep, er = map(np.asarray, zip(*fit))
        ok = ep > 0
        print(f"observed order (polyfit log-log): peak error {rate(d[ok], ep[ok]):.2f}, "
              f"series RMS error {rate(d, er):.2f}")
        for k in range(len(d) - 1):
            print(f"  local series rate {d[k]:g} -> {d[k + 1]:g}: {np.log(er[k] / er[k + 1]) / np.log(d[k] / d[k + 1]):.2f}")


def study_h(hs, dt, stiff_shear):
    print(f"\n## element size (dt = {dt:g} s)")
    print(f"{'h [m]':>8} {'peak [N]':>14} {'change [N]':>12} {'rel change':>11} {'ratio':>7} "
          f"{'wheel':>5} {'x [m]':>7} {'wall [s]':>9}")
    hs_ok, peaks, results = [], [], []
    for h in hs:
        t0 = time.perf_counter()
        r = run_batch([scenario(stiff_shear, dt_s=dt, element_length_m=h)])[0]
        if r.diverged:
            print(f"{h:8.4g} {'diverged':>14}", flush=True)
            continue
        hs_ok.append(h)
        peaks.append(peak(r))
        results.append(r)
        w = int(np.argmax(r.max_contact_force))
        x = r.position[int(np.argmax(r.contact_force[:, w]))] - WHEEL_OFFSETS[w]
        ch = peaks[-1] - peaks[-2] if len(peaks) > 1 else float("nan")
        prev = peaks[-2] - peaks[-3] if len(peaks) > 2 else float("nan")
        print(f"{h:8.4g} {peaks[-1]:14.3f} {ch:12.3f} {ch / peaks[-1]:11.2e} "
              f"{abs(prev / ch) if ch else float('inf'):7.2f} {w:5d} {x:7.3f} "
              f"{time.perf_counter() - t0:9.1f}", flush=True)
    ch = np.abs(np.diff(peaks))
    if len(ch) >= 2 and np.all(ch > 0):
        print(f"observed order of the change (polyfit log-log): {rate(np.asarray(hs_ok[1:]), ch):.2f}")
    if len(results) >= 3:
        err = np.array([series_rms_error(r, results[-1], dt) for r in results[:-1]])
        print(f"contact-force series RMS error against h = {hs_ok[-1]:g} m [N]: "
              + ", ".join(f"{h:g}: {e:.2f}" for h, e in zip(hs_ok, err))
              + f"; observed order (polyfit log-log) {rate(np.asarray(hs_ok[:-1]), err):.2f}")


def study_length(lengths, dt, h, stiff_shear):
    # one run-in for all lengths, long enough that the void is ahead of the longest segment
    run_in = max(SHORT["run_in_m"], max(lengths) - SHORT["start_m"] + 1.0)
    print(f"\n## truncated length (length_ahead = length_behind, dt = {dt:g} s, h = {h} m, "
          f"run_in = {run_in:g} m)")
    print(f"{'L [m]':>7} {'peak [N]':>14} {'rel to longest':>15}")
    rows = []
    for L in lengths:
        r = run_batch([scenario(stiff_shear, dt_s=dt, element_length_m=h, length_ahead_m=L,
                                length_behind_m=L, run_in_m=run_in)])[0]
        rows.append((L, peak(r)))
    for L, pk in rows:
        print(f"{L:7.3g} {pk:14.3f} {(pk - rows[-1][1]) / rows[-1][1]:15.2e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--study", choices=("dt", "h", "length", "all"), default="all")
    ap.add_argument("--dt", type=float, nargs="+", default=[8e-5, 4e-5, 2e-5, 1e-5, 5e-6, 2.5e-6],
                    help="time steps, coarse to fine; the last is the reference")
    ap.add_argument("--dt-h", type=float, default=0.25, help="element size of the dt study [m]")
    ap.add_argument("--h", type=float, nargs="+", default=[0.5, 0.25, 0.125, 0.0625, 0.03125],
                    help="element sizes, coarse to fine (must divide 2.5 m and 18 m)")
    ap.add_argument("--h-dt", type=float, default=1e-5, help="time step of the h study [s]")
    ap.add_argument("--lengths", type=float, nargs="+", default=[6.0, 8.0, 12.0, 18.0])
    ap.add_argument("--stiff-shear", action="store_true",
                    help="kappa G A -> infinity (Euler-Bernoulli-like rail): no slope jumps at nodes")
    a = ap.parse_args()
    print(f"case: {SCENARIO.name}, one hanging sleeper at x = 0, 320 km/h; numerics {SHORT}"
          + ("; stiff shear" if a.stiff_shear else ""))
    if a.study in ("dt", "all"):
        study_dt(a.dt, a.dt_h, a.stiff_shear)
    if a.study in ("h", "all"):
        study_h(a.h, a.h_dt, a.stiff_shear)
    if a.study in ("length", "all"):
        study_length(a.lengths, 2e-5, 0.25, a.stiff_shear)


if __name__ == "__main__":
    main()
