"""How well the elements carry pads moving through them: a constant load on the track of
section 4.2's case 1 (no voids, no vehicle, smooth rail), the variation of the rail's
deflection under the load between the sleepers, at several element lengths against the
finest.

The deflection under a moving load varies with the sleeper passing; tmem's elements get it
exactly in statics (the in-element compliance of each pad, docs/model.md, "Point forces
inside elements") and at speed with the inertia of each pad's in-element field ("Pads moving
through the elements"). Printed per speed: the RMS of that variation on the finest mesh and,
per element length, the RMS of the difference from it relative to that variation (and the
mean difference). ``--set`` changes the track or the numerics (e.g.
``numerics.in_element_inertia=false``: without that inertia; ``track.rail.shear_rigidity_N=
1e14``: a shear-stiff rail; ``track.pad_damping_Ns_m=0``).

    python tools/moving_load_mesh.py [--speeds 20,320] [--elements 0.025,0.05,0.125,0.25,0.5]
                                     [--dt 5e-6] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # the scenario is the test's (test_in_element_inertia)

import numpy as np  # noqa: E402

from tmem.scenario import load_scenario  # noqa: E402
from tmem.simulate import run_batch  # noqa: E402
from test_in_element_inertia import NUMERICS, moving_load_text  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", default="20,320", help="km/h, comma separated")
    ap.add_argument("--elements", default="0.025,0.05,0.125,0.25,0.5",
                    help="element lengths [m], comma separated; the smallest is the reference")
    ap.add_argument("--dt", type=float, default=5e-6)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    hs = sorted(float(h) for h in args.elements.split(","))
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "moving_load.toml"
        path.write_text(moving_load_text())
        for v in (float(s) for s in args.speeds.split(",")):
            sc = load_scenario(path, [f"speed_kmh={v:g}", f"numerics.dt_s={args.dt!r}",
                                      *NUMERICS, *args.set])[0]
            res = run_batch([dataclasses.replace(sc, numerics=dataclasses.replace(
                sc.numerics, element_length=h)) for h in hs])
            ref = res[0].rail_deflection[:, 0]
            var = float(np.std(ref))
            print(f"{v:g} km/h: deflection under the load {1e3 * ref.mean():.4f} mm, varying "
                  f"{1e6 * var:.3f} um RMS between the sleepers ({hs[0]:g} m elements)")
            for r, h in zip(res[1:], hs[1:]):
                d = r.rail_deflection[:, 0] - ref
                print(f"   {h:g} m: difference {100 * np.std(d) / var:.2f} % of that variation "
                      f"(mean {1e6 * d.mean():+.3f} um)")
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
