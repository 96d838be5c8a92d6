"""How short may the moving segment be, now that its ends absorb?

For the section 4.2 cases (one hanging sleeper; two with three supported between) at several
speeds, with and without a gap and tensionless ballast, prints the peak contact force for
each (half-length, absorbing length) pair against a long reference segment (15 m of track
ahead and behind plus 6 m layers), and the relative difference. The bundled scenarios' segment
lengths are chosen from this table (every case within 0.2 % of the reference).

    python tools/segment_study.py [--speeds 200,320,400] [--pairs 15:6,3:6,2:4]
                                  [--dt 2e-5] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tmem.scenario import load_scenario  # noqa: E402
from tmem.simulate import run_batch  # noqa: E402

CASES = {
    "case 1": ["voids=[{sleeper=0}]"],
    "case 4": ["voids=[{sleeper=0},{sleeper=4}]"],
    # tensionless ballast needs the track's weight (a weightless lifted track floats away)
    "case 1, gap 1 mm, tensionless": ["voids=[{sleeper=0,gap_m=1e-3}]",
                                      "track.tensionless_ballast=true", "track.self_weight=true"],
    "case 4, 3 voids, 50 % loss": ["voids=[{sleeper=0},{sleeper=1,loss=0.5},{sleeper=4}]"],
}
REFERENCE = (15.0, 6.0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", default="200,320,400", help="km/h, comma separated")
    ap.add_argument("--pairs", default="6:6,3:6,3:4,2:4,1.5:3",
                    help="half-length:absorbing length [m] pairs, comma separated")
    ap.add_argument("--dt", type=float, default=2e-5, help="time step [s]")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    speeds = [float(v) for v in a.speeds.split(",")]
    pairs = [REFERENCE] + [tuple(float(x) for x in p.split(":")) for p in a.pairs.split(",")]
    keys, scs = [], []
    for case, over in CASES.items():
        for v in speeds:
            for H, L in pairs:
                keys.append((case, v, H, L))
                scs.append(load_scenario(ROOT / "scenarios" / "paper_4_2_case1.toml", over + [
                    f"speed_kmh={v}", f"numerics.dt_s={a.dt}", f"numerics.length_ahead_m={H}",
                    f"numerics.length_behind_m={H}", f"numerics.absorbing_length_m={L}"])[0])
    t0 = time.perf_counter()
    res = run_batch(scs, record=False)
    wall = time.perf_counter() - t0
    peak = {k: float(r.max_contact_force.max()) for k, r in zip(keys, res)}
    rows = []
    for case, v, H, L in keys:
        ref = peak[(case, v) + REFERENCE]
        rows.append(dict(case=case, speed_kmh=v, half_length_m=H, absorbing_length_m=L,
                         peak_N=peak[(case, v, H, L)],
                         rel_diff=peak[(case, v, H, L)] / ref - 1.0))
    if a.json:
        print(json.dumps(dict(rows=rows, wall_s=wall, dt_s=a.dt), indent=1))
        return 0
    print(f"{'case':34s} {'km/h':>5s} {'H [m]':>6s} {'L [m]':>6s} {'peak [kN]':>10s} {'vs ref':>9s}")
    for r in rows:
        print(f"{r['case']:34s} {r['speed_kmh']:5.0f} {r['half_length_m']:6g} "
              f"{r['absorbing_length_m']:6g} {r['peak_N'] / 1e3:10.3f} {r['rel_diff']:+9.4%}")
    worst = {}
    for r in rows:
        k = (r["half_length_m"], r["absorbing_length_m"])
        worst[k] = max(worst.get(k, 0.0), abs(r["rel_diff"]))
    print("\nworst |difference| per (H, L):")
    for (H, L), w in worst.items():
        print(f"  H {H:g} m, L {L:g} m: {w:.4%}")
    print(f"\n{len(scs)} instances in {wall:.0f} s (dt {a.dt:g} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
