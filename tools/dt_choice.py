"""The largest time step whose peak stays within a tolerance of the dt -> 0 limit, measured on
a Monte Carlo scenario's own samples (or on a plain scenario).

For ``--samples`` samples of the scenario (drawn as ``tmem montecarlo`` draws them: speed,
voids, rail profile), the passage statistics (largest contact force over the passage, and
near the voids) are computed at every ``--dt`` and at two fine steps dt_f and dt_f / 2. The
scheme converges at first order in dt (tests/test_convergence.py), so the dt -> 0 limit of a
statistic P is estimated as 2 P(dt_f / 2) - P(dt_f) (Richardson). Printed per dt: the largest
and the mean relative error over the samples, and whether the largest is within ``--tol``;
then the largest dt that is. The run-in can be checked the same way (``--run-in``: the error
of the peak against twice the longest run-in given, at the bundled dt; ``--run-in-factor``:
the step of the run-in's coarse part against all of it at dt), and so can the element length
(``--element``: the error against the smallest element given, at dt_f). ``--converged DT H``
compares the bundled numerics with a fine step DT and element H on the samples: each
sample's error and that of the ensemble's quantiles (what a Monte Carlo reports).

    python tools/dt_choice.py                                   # default Monte Carlo
    python tools/dt_choice.py scenarios/montecarlo_default.toml --samples 32 \\
        --dt 8e-5 6.67e-5 5e-5 4e-5 --fine 1e-5
    python tools/dt_choice.py scenarios/montecarlo_default.toml --run-in 6 9 12 15
    python tools/dt_choice.py --samples 64 --run-in-factor 2
    python tools/dt_choice.py --samples 16 --element 0.05 0.1 0.125 0.25 0.5 --fine 5e-6
    python tools/dt_choice.py --samples 128 --converged 1e-5 0.05
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tmem.ensemble import draw_sample, load_montecarlo, sample_scenario  # noqa: E402
from tmem.simulate import run_batch  # noqa: E402


def samples(path: str, n: int, overrides=()) -> list:
    base, spec, _ = load_montecarlo(path, overrides)
    return [sample_scenario(base, draw_sample(spec, i)) for i in range(n)]


def with_numerics(scs: list, **changes) -> list:
    """The scenarios with numerics changed. A change of dt or of the element runs all of the
    run-in at dt too (no coarse part): a reference, or a scan of the passage's numerics, is
    then not limited by the run-in's coarse step (nor by its stability on small elements)."""
    if "dt" in changes or "element_length" in changes:
        changes["run_in_coarse"] = 0.0
    return [dataclasses.replace(s, numerics=dataclasses.replace(s.numerics, **changes))
            for s in scs]


def peaks(scs: list) -> np.ndarray:
    """(n, 2): largest contact force over the passage and near the voids [N]."""
    res = run_batch(scs, record=False)
    return np.array([[r.max_contact_force.max(), r.max_contact_force_near_voids] for r in res])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "montecarlo_default.toml"))
    ap.add_argument("--samples", type=int, default=24)
    ap.add_argument("--dt", type=float, nargs="+", default=[1e-4, 8e-5, 6.67e-5, 5e-5, 4e-5])
    ap.add_argument("--fine", type=float, default=1e-5, help="dt_f (dt_f / 2 is run too)")
    ap.add_argument("--tol", type=float, default=1e-3)
    ap.add_argument("--run-in", type=float, nargs="*", default=None, metavar="M",
                    help="instead: the peak's change with the run-in [m] at the bundled dt "
                         "(all of it at dt)")
    ap.add_argument("--run-in-factor", type=int, nargs="*", default=None, metavar="K",
                    help="instead: the peak's change with the step (K dt) of the run-in's "
                         "coarse part (numerics.run_in_coarse_s), against all of it at dt")
    ap.add_argument("--element", type=float, nargs="*", default=None, metavar="M",
                    help="instead: the peak's change with the element length [m] at dt_f, "
                         "against the smallest given")
    ap.add_argument("--converged", type=float, nargs=2, default=None, metavar=("DT", "H"),
                    help="instead: the bundled numerics against step DT [s] and element H [m]")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    scs = samples(args.scenario, args.samples, args.set)
    t0 = time.perf_counter()
    if args.run_in_factor is not None:
        num = scs[0].numerics
        if num.run_in_coarse <= 0:
            raise SystemExit("--run-in-factor needs a scenario with numerics.run_in_coarse_s")
        ref = peaks(with_numerics(scs, run_in_coarse=0.0))
        print(f"{args.samples} samples of {args.scenario}, dt {num.dt:g} s, run-in "
              f"{num.run_in:g} m, its first {num.run_in_coarse:g} s coarse; reference: all "
              "of it at dt")
        print(f"{'coarse step':>13} {'max err':>9} {'mean err':>9} {'near voids max':>15}")
        for k in sorted(args.run_in_factor):
            p = peaks(with_numerics(scs, run_in_factor=k))
            err = np.abs(p / ref - 1)
            print(f"{f'{k} dt':>13} {100 * np.nanmax(err[:, 0]):>8.4f}% {100 * np.nanmean(err[:, 0]):>8.4f}% "
                  f"{100 * np.nanmax(err[:, 1]):>14.4f}%")
        print(f"({time.perf_counter() - t0:.0f} s)")
        return
    if args.run_in is not None:
        ref_in = max(args.run_in) * 2
        # the passage starts at the same place whatever the run-in: only the start moves back
        ref = peaks(with_numerics(scs, run_in=ref_in, run_in_coarse=0.0))
        print(f"{args.samples} samples of {args.scenario}, dt {scs[0].numerics.dt:g} s; "
              f"reference run-in {ref_in:g} m")
        print(f"{'run-in [m]':>10} {'max err':>9} {'mean err':>9} {'near voids max':>15}")
        for L in sorted(args.run_in):
            p = peaks(with_numerics(scs, run_in=L, run_in_coarse=0.0))
            err = np.abs(p / ref - 1)
            print(f"{L:>10g} {100 * np.nanmax(err[:, 0]):>8.4f}% {100 * np.nanmean(err[:, 0]):>8.4f}% "
                  f"{100 * np.nanmax(err[:, 1]):>14.4f}%")
        print(f"({time.perf_counter() - t0:.0f} s)")
        return
    if args.converged is not None:
        dt, h = args.converged
        bundled, ref = peaks(scs), peaks(with_numerics(scs, dt=dt, element_length=h))
        num = scs[0].numerics
        print(f"{args.samples} samples of {args.scenario}: bundled numerics (dt {num.dt:g} s, "
              f"element {num.element_length:g} m) against dt {dt:g} s, element {h:g} m")
        for c, name in ((0, "largest force"), (1, "near the voids")):
            ok = np.isfinite(bundled[:, c]) & np.isfinite(ref[:, c])
            a, b = bundled[ok, c], ref[ok, c]
            err = a / b - 1
            print(f"{name}: per sample mean {100 * err.mean():+.3f}%, largest "
                  f"{100 * np.abs(err).max():.3f}%, P5 / P95 {100 * np.percentile(err, 5):+.3f}% / "
                  f"{100 * np.percentile(err, 95):+.3f}%")
            for q in (50, 95, 99):
                pa, pb = np.percentile(a, q), np.percentile(b, q)
                print(f"   P{q}: {pa / 1e3:.3f} kN against {pb / 1e3:.3f} kN, {100 * (pa / pb - 1):+.3f}%")
        print(f"({time.perf_counter() - t0:.0f} s)")
        return
    if args.element is not None:
        hs = sorted(args.element)
        ref = peaks(with_numerics(scs, dt=args.fine, element_length=hs[0]))
        print(f"{args.samples} samples of {args.scenario}, dt {args.fine:g} s; reference "
              f"element {hs[0]:g} m")
        print(f"{'element [m]':>11} {'max err':>9} {'mean err':>9} {'signed mean':>12} "
              f"{'near voids max':>15}")
        for h in hs[1:]:
            p = peaks(with_numerics(scs, dt=args.fine, element_length=h))
            err = p / ref - 1
            print(f"{h:>11g} {100 * np.nanmax(np.abs(err[:, 0])):>8.4f}% "
                  f"{100 * np.nanmean(np.abs(err[:, 0])):>8.4f}% {100 * np.nanmean(err[:, 0]):>+11.4f}% "
                  f"{100 * np.nanmax(np.abs(err[:, 1])):>14.4f}%")
        print(f"({time.perf_counter() - t0:.0f} s)")
        return
    fine = peaks(with_numerics(scs, dt=args.fine))
    finer = peaks(with_numerics(scs, dt=args.fine / 2))
    limit = 2 * finer - fine
    print(f"{args.samples} samples of {args.scenario}; dt -> 0 limit by Richardson from "
          f"{args.fine:g} and {args.fine / 2:g} s (their own error: max "
          f"{100 * np.nanmax(np.abs(finer / limit - 1)[:, 0]):.4f}% at {args.fine / 2:g} s)")
    print(f"{'dt [s]':>9} {'max err':>9} {'mean err':>9} {'near voids max':>15}  within tol")
    best = None
    for dt in sorted(args.dt):
        p = peaks(with_numerics(scs, dt=dt))
        err = np.abs(p / limit - 1)
        ok = bool(np.nanmax(err) <= args.tol)
        if ok:
            best = dt
        print(f"{dt:>9.3g} {100 * np.nanmax(err[:, 0]):>8.4f}% {100 * np.nanmean(err[:, 0]):>8.4f}% "
              f"{100 * np.nanmax(err[:, 1]):>14.4f}%  {'yes' if ok else 'no'}")
    print(f"largest dt within {100 * args.tol:g} %: {best if best else 'none of those'} "
          f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
