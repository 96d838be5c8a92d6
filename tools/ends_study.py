"""Does the contact force depend on where the rail is cut? The section 4.1 (Sheng et al.) case
with the printed shear rigidity G A = 6.2289e9 N, three dampings of pads and supports (the
scenario's 5e4 N s/m; light: loss factors 0.15 and 1.0 turned into viscous damping at 2 kHz,
4178 and 3979 N s/m; none), segment half-lengths 4.5-36 m, with the absorbing layers off and
on (the defaults). Prints the steady 2 kHz contact-force amplitude over the last bay (half the
peak-to-peak over each 0.04 m roughness wavelength, averaged over the bay) after 36 m of
run-in, and its spread over the half-lengths.

    python tools/ends_study.py [--half-lengths 4.5,9,18,36] [--run-in 36] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tmem.scenario import load_scenario  # noqa: E402
from tmem.simulate import run_batch  # noqa: E402

PRINTED_GA = ["track.rail.shear_rigidity_N=6.2289e9"]
DAMPING = {
    "scenario (5e4 N s/m)": [],
    "light (4178, 3979 N s/m)": ["track.pad_damping_Ns_m=4178",
                                 "track.ballast_damping_Ns_m=3979"],
    "none": ["track.pad_damping_Ns_m=0", "track.ballast_damping_Ns_m=0"],
}
LAYERS = {"off": ["numerics.absorbing_length_m=0"], "on (defaults)": []}
BAY = 0.6  # [m]
WAVELENGTH = 0.04  # [m]


def amplitude_2khz(x: np.ndarray, f: np.ndarray) -> float:
    n = int(round(WAVELENGTH / (x[1] - x[0])))
    last = f[-int(round(BAY / (x[1] - x[0]))) - 1:]
    k = (len(last) - 1) // n
    return float(0.5 * np.ptp(last[: k * n].reshape(k, n), axis=1).mean())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--half-lengths", default="4.5,9,18,36")
    ap.add_argument("--run-in", type=float, default=36.0, help="[m]")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    halves = [float(v) for v in a.half_lengths.split(",")]
    keys, scs = [], []
    for dname, dset in DAMPING.items():
        for lname, lset in LAYERS.items():
            for H in halves:
                keys.append((dname, lname, H))
                scs.append(load_scenario(ROOT / "scenarios" / "sheng_4_1.toml", PRINTED_GA + dset + lset + [
                    f"numerics.run_in_m={a.run_in}", "numerics.start_m=5.4", "numerics.passage_m=0.6",
                    f"numerics.length_ahead_m={H}", f"numerics.length_behind_m={H}"])[0])
    t0 = time.perf_counter()
    res = run_batch(scs)
    wall = time.perf_counter() - t0
    amp = {k: amplitude_2khz(r.position, r.contact_force[:, 0]) for k, r in zip(keys, res)}
    if a.json:
        print(json.dumps(dict(rows=[dict(damping=d, layers=l, half_length_m=H, amplitude_N=v)
                                    for (d, l, H), v in amp.items()], wall_s=wall), indent=1))
        return 0
    print("2 kHz contact-force amplitude [kN] over the last bay, by segment half-length [m]\n")
    print(f"{'damping':26s} {'layers':14s} " + " ".join(f"{H:>8g}" for H in halves) + "   spread")
    for dname in DAMPING:
        for lname in LAYERS:
            v = [amp[(dname, lname, H)] for H in halves]
            spread = (max(v) - min(v)) / v[-1]
            print(f"{dname:26s} {lname:14s} " + " ".join(f"{x / 1e3:8.3f}" for x in v)
                  + f"   {spread:7.2%}")
    print(f"\n{len(scs)} runs in {wall:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
