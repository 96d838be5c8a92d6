"""What accuracy costs on a Monte Carlo scenario: for candidate numerics (time step, element
length), the error of each sample's largest contact force against a fine reference, the
error of the ensemble's quantiles and exceedance counts (what ``tmem montecarlo`` reports),
and the kernel time of a passage, all on the scenario's own samples in one run.

Each candidate keeps the scenario's run-in with its coarse part (``run_in_coarse_factor``
times dt) where that coarse step is within the explicit part's limit on the candidate's
elements (tmem.stability.explicit_dt_limit), else runs all of the run-in at dt. The reference
runs all of it at its own dt. Kernel times come from one batch per candidate, run one after
the other: their ratios hold to the machine's noise (a few per cent, more on a busy machine).

    python tools/accuracy_cost.py                                 # default Monte Carlo
    python tools/accuracy_cost.py --samples 128 --reference 1e-5 0.05 \\
        --candidates 5e-5:0.25 4e-5:0.25 3e-5:0.25 2e-5:0.25 4e-5:0.125 2e-5:0.125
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
sys.path.insert(0, str(ROOT / "tools"))

from dt_choice import peaks, samples, with_numerics  # noqa: E402

from tmem import simulate  # noqa: E402
from tmem.instance import build_instance  # noqa: E402
from tmem.stability import explicit_dt_limit  # noqa: E402

QUANTILES = (50, 95, 99)


def candidate(scs: list, dt: float, h: float) -> tuple[list, bool]:
    """The samples with step dt and elements h, the run-in's coarse part kept where its step
    is stable on those elements; (scenarios, whether the coarse part is kept)."""
    num = scs[0].numerics
    changed = [dataclasses.replace(s, numerics=dataclasses.replace(s.numerics, dt=dt,
                                                                   element_length=h))
               for s in scs]
    coarse = num.run_in_coarse > 0 and num.run_in_factor > 1
    if coarse and num.run_in_factor * dt <= min(explicit_dt_limit(s)[0] for s in changed):
        return changed, True
    return with_numerics(scs, dt=dt, element_length=h), False


def run(scs: list, timed: bool = True) -> tuple[np.ndarray, float, int]:
    """(largest contact force of each sample [N], kernel seconds, instance-steps); timed:
    the batch runs twice and the second run is timed (the first compiles its shape or
    loads it from the cache)."""
    if timed:
        peaks(scs)
    p = peaks(scs)[:, 0]
    tm = simulate.timing
    return p, tm["kernel_s"], tm["instance_steps"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?",
                    default=str(ROOT / "scenarios" / "montecarlo_default.toml"))
    ap.add_argument("--samples", type=int, default=128)
    ap.add_argument("--reference", type=float, nargs=2, default=(1e-5, 0.05),
                    metavar=("DT", "H"))
    ap.add_argument("--candidates", nargs="+", metavar="DT:H",
                    default=["5e-5:0.25", "4e-5:0.25", "3e-5:0.25", "2e-5:0.25",
                             "4e-5:0.125", "2e-5:0.125"])
    ap.add_argument("--thresholds", type=float, nargs="*", default=(1.2, 1.3, 1.5),
                    help="DAF thresholds whose exceedance counts are compared")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    t0 = time.perf_counter()
    scs = samples(args.scenario, args.samples, args.set)
    cands = [tuple(float(v) for v in c.split(":")) for c in args.candidates]
    dt_r, h_r = args.reference
    ref, _, _ = run(with_numerics(scs, dt=dt_r, element_length=h_r), timed=False)
    static = float(np.max(build_instance(scs[0]).vehicle.static_loads))  # [N], every sample's
    daf_ref = ref / static
    num = scs[0].numerics
    print(f"{args.samples} samples of {args.scenario} (bundled: dt {num.dt:g} s, element "
          f"{num.element_length:g} m); reference dt {dt_r:g} s, element {h_r:g} m")
    qs = " ".join(f"{'P' + str(q):>7}" for q in QUANTILES)
    ts = " ".join(f"{'>' + format(t, 'g'):>5}" for t in args.thresholds)
    print(f"{'dt [s]':>7} {'h [m]':>6} {'coarse':>6} {'largest':>8} {'mean':>7} {'P95 |e|':>8} "
          f"{qs}  {ts}  {'steps':>6} {'ms/passage':>10} {'x bundled':>9}")
    print(f"{'reference':>{54 + 8 * len(QUANTILES)}}  " + " ".join(
        f"{int((daf_ref > t).sum()):>5}" for t in args.thresholds))
    rows = []
    for dt, h in cands:
        sc_c, coarse = candidate(scs, dt, h)
        p, kernel_s, steps = run(sc_c)
        err = p / ref - 1
        daf = p / static
        qerr = [np.percentile(daf, q) / np.percentile(daf_ref, q) - 1 for q in QUANTILES]
        counts = [int((daf > t).sum()) for t in args.thresholds]
        ms = 1e3 * kernel_s / len(scs)
        rows.append((dt, h, coarse, err, qerr, counts, steps / len(scs), ms))
    base = next((r[7] for r in rows if r[0] == num.dt and r[1] == num.element_length), None)
    for dt, h, coarse, err, qerr, counts, steps, ms in rows:
        q = " ".join(f"{100 * e:>+6.3f}%" for e in qerr)
        c = " ".join(f"{n:>5}" for n in counts)
        ratio = f"{ms / base:>9.2f}" if base else f"{'-':>9}"
        print(f"{dt:>7.3g} {h:>6g} {'yes' if coarse else 'no':>6} {100 * np.abs(err).max():>7.3f}% "
              f"{100 * np.abs(err).mean():>6.3f}% {100 * np.percentile(np.abs(err), 95):>7.3f}% "
              f"{q}  {c}  {steps:>6.0f} {ms:>10.1f} {ratio}")
    print(f"errors: each sample's largest contact force (largest, mean and P95 of |error| over "
          f"the samples), the ensemble's DAF quantiles; counts: samples above each DAF "
          f"threshold ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
