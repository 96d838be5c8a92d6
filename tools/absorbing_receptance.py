"""Frequency-domain check of the absorbing layers: how much of an infinite track does the
truncated rail give at the wheel?

The rail of the section 4.1 case (Table 1, printed G A = 6.2289e9 N) on its pads, sleepers and
springs to ground, lightly damped (4178 and 3979 N s/m) and smeared into a frequency-dependent
foundation (per metre: the pad in series with sleeper mass and spring, over the sleeper
spacing), at rest (V = 0). For each layer design, prints the largest relative error of the
point receptance at the load, |u - u_inf| / |u_inf|, per frequency band, against a rail of
60 m half-length with 30 m layers (itself within 0.2 % of 150 m with 60 m layers up to 4 kHz).
The bundled default (6 m, 15000 /s) comes from this table and tools/ends_study.py.

    python tools/absorbing_receptance.py [--half-length 4.5]
                                         [--designs 6:15000,8:15000,3:10000,0:0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import scipy.sparse.linalg as spla

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tmem import rail as rl  # noqa: E402
from tmem.model import Rail  # noqa: E402

E, RHO = 2.1e11, 7850.0
EI, RHO_A, GA = 6.4155e6, 60.3665, 6.2289e9
RAIL = Rail(rho_A=RHO_A, EI=EI, kappa_GA=0.4 * GA, rho_I=RHO * EI / E)
K1, C1, MS, K2, C2, LS = 3.5e8, 4178.0, 162.0, 50e6, 3979.0, 0.6
BANDS = ((100, 300), (300, 1000), (1000, 2500), (2500, 5000))  # [Hz]


def foundation(omega: float) -> complex:
    """Dynamic stiffness per metre [N/m^2] of the smeared pad-sleeper-spring support."""
    z2 = K2 + 1j * omega * C2 - omega * omega * MS
    zp = K1 + 1j * omega * C1
    return zp * z2 / (zp + z2) / LS


def receptance(half: float, layer: float, rate: float, freqs: np.ndarray,
               h: float = 0.03) -> np.ndarray:
    """Point receptance [m/N] at the load of the clamped segment with layers."""
    mesh = rl.make_mesh(h, np.zeros(1), half, half, layer, rate)
    b = rl.rail_bands(RAIL, mesh)
    M, K, W, A = (rl.band_to_sparse(x).tocsc() for x in (b.M, b.K, b.W, b.A))
    keep = np.setdiff1d(np.arange(mesh.n_dof), mesh.fixed_dofs)
    p = int(np.searchsorted(keep, 2 * mesh.wheel_nodes[0]))
    f = np.zeros(len(keep), dtype=complex)
    f[p] = 1.0
    out = []
    for fr in freqs:
        w = 2.0 * np.pi * fr
        D = (K + foundation(w) * W - w * w * M + 1j * w * A)[keep][:, keep]
        out.append(spla.spsolve(D.tocsc(), f)[p])
    return np.array(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--half-length", type=float, default=4.5, help="[m] of track beside the load")
    ap.add_argument("--designs", default="6:15000,8:15000,4:15000,6:5000,6:60000,3:10000,0:0",
                    help="layer length [m]:end rate [1/s] pairs")
    a = ap.parse_args()
    freqs = np.geomspace(100, 5000, 40)
    ref = receptance(60.0, 30.0, 2000.0, freqs)
    print(f"max |u - u_inf| / |u_inf| at the load, half-length {a.half_length:g} m")
    print(f"{'layer':>8s} {'rate':>8s} " + " ".join(f"{f'{lo}-{hi} Hz':>13s}" for lo, hi in BANDS))
    for d in a.designs.split(","):
        L, rate = (float(v) for v in d.split(":"))
        err = np.abs(receptance(a.half_length, L, rate, freqs) - ref) / np.abs(ref)
        cells = [err[(freqs >= lo) & (freqs < hi)].max() for lo, hi in BANDS]
        print(f"{L:6g} m {rate:8g} " + " ".join(f"{c:13.2%}" for c in cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
