"""Convergence study of the peak contact force over one hanging sleeper (SPEC section 4, rung 5).

The case of ``tests/test_convergence.py`` (section 4.2 case 1: 10-DOF vehicle, Table 2 as-is,
ballasted track, one fully hanging sleeper at x = 0, 320 km/h), shortened to what the void
needs, with longer and finer sequences than a test can afford:

* time step: peak per dt, its change, the observed order (np.polyfit on log-log) of the peak
  error and of the RMS error of the contact-force series against the finest run;
* element size: peak per h at a fixed dt, change per halving, local rates;
* truncated length: peak per length_ahead = length_behind.

Each table is printed as it is done. Run from the repository root::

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
    p = np.array([peak(r) for r in res])
    rms = np.array([series_rms_error(r, ref, max(dts)) for r in res[:-1]])
    print(f"\n## time step (h = {h} m, reference dt = {dts[-1]:g} s, {wall:.1f} s)")
    print(f"{'dt [s]':>10} {'peak [N]':>14} {'peak - ref [N]':>15} {'rel':>10} {'series RMS err [N]':>19}")
    for k, dt in enumerate(dts):
        e = f"{rms[k]:19.3f}" if k < len(rms) else f"{'(ref)':>19}"
        print(f"{dt:10.3g} {p[k]:14.3f} {p[k] - p[-1]:15.3f} {(p[k] - p[-1]) / p[-1]:10.2e} {e}")
    err = np.abs(p[:-1] - p[-1])
    ok = err > 0
    print(f"observed order: peak error {rate(np.array(dts[:-1])[ok], err[ok]):.2f}, "
          f"series RMS error {rate(dts[:-1], rms):.2f}")
    for k in range(len(dts) - 2):
        print(f"  local series rate {dts[k]:g} -> {dts[k + 1]:g}: {np.log2(rms[k] / rms[k + 1]):.2f}")


def study_h(hs, dt, stiff_shear):
    print(f"\n## element size (dt = {dt:g} s)")
    print(f"{'h [m]':>8} {'peak [N]':>14} {'change [N]':>12} {'rel change':>11} {'ratio':>7} {'wall [s]':>9}")
    peaks = []
    for h in hs:
        t0 = time.perf_counter()
        r = run_batch([scenario(stiff_shear, dt_s=dt, element_length_m=h)])[0]
        peaks.append(peak(r))
        ch = peaks[-1] - peaks[-2] if len(peaks) > 1 else float("nan")
        prev = peaks[-2] - peaks[-3] if len(peaks) > 2 else float("nan")
        print(f"{h:8.4g} {peaks[-1]:14.3f} {ch:12.3f} {ch / peaks[-1]:11.2e} "
              f"{abs(prev / ch) if ch else float('inf'):7.2f} {time.perf_counter() - t0:9.1f}", flush=True)
    ch = np.abs(np.diff(peaks))
    if len(ch) >= 2 and np.all(ch > 0):
        print(f"observed order of the change: {rate(np.asarray(hs[1:]), ch):.2f}")


def study_length(lengths, dt, h, stiff_shear):
    print(f"\n## truncated length (length_ahead = length_behind, dt = {dt:g} s, h = {h} m)")
    print(f"{'L [m]':>7} {'run_in [m]':>10} {'peak [N]':>14} {'rel to longest':>15}")
    rows = []
    for L in lengths:
        run_in = max(SHORT["run_in_m"], L - SHORT["start_m"] + 1.0)  # void ahead of the segment
        r = run_batch([scenario(stiff_shear, dt_s=dt, element_length_m=h, length_ahead_m=L,
                                length_behind_m=L, run_in_m=run_in)])[0]
        rows.append((L, run_in, peak(r)))
    for L, run_in, pk in rows:
        print(f"{L:7.3g} {run_in:10.3g} {pk:14.3f} {(pk - rows[-1][2]) / rows[-1][2]:15.2e}")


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
