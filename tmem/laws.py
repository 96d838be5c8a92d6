"""The constitutive laws of the model, each written once, as plain NumPy functions.

Downward displacement, compression and force positive; SI units. The static start
(``tmem.instance``) and the single-instance reference (``tmem.reference``) call these; the
Taichi kernels (``tmem.engine.kernels``) keep ``ti.func`` twins of them, which
``tests/test_laws.py`` drives over a grid of inputs, edges included, and requires equal to
round-off.

* **Wheel-rail contact**: F = H(delta), delta = y_wheel - y_rail - z_irregularity [m]:
  Hertz F = (delta / G)^(3/2) or linear F = k_H delta, zero when delta <= 0 (tensionless).
* **Support under a sleeper** (sleeper to ballast, or to ground on the two-layer track), with
  compression d = y_s - y_b and its rate dd:
  bilateral f = phi (k2 d + c2 dd); tensionless with gap g:
  f = phi max(0, k2 (d - g) + c2 dd) if d > g, else 0; phi = 1 - loss. A void is always
  tensionless; ``tensionless_ballast`` makes every sleeper so.
* **Rail pad** (Eq. 1a/1c of the source paper) between the rail point w = N u - g P and the
  sleeper, in series with the rail's in-element compliance g (``tmem.rail``): the pad stays
  at fixed x while the mesh moves at -V, so its damper sees dw/dt = N u_t - V N_r u + V g_r P,
  and P = (k1 (y_r - y_s) + c1 (v_r - V s_r - v_s)) / (1 + k1 g - c1 V g_r).
* **Irregularity**: the rail's vertical profile z(x) under a wheel at track position x: a
  sine, or a profile on a uniform grid (x0 + n dx) read as its interpolating cubic spline,
  whose value, slope and curvature are continuous: the contact force follows z'', and a
  piecewise-linear profile would put an impulse of z'' under the wheel at every grid point,
  a Catmull-Rom one a jump of z'' (measured: the peak force of a 4 m wave on 16 points per
  wavelength then 5 % off the sine's).
* **Sleeper slots**: sleeper i (x_i = i L_s) lives in slot i mod n_slots of the moving
  segment; a point within ``NODE_SNAP`` element lengths of a node is on it.
"""

from __future__ import annotations

import math

import numpy as np

SLOT_OFFSET = 1 << 20  # keeps sleeper indices positive before taking ``mod n_slots``
NODE_SNAP = 1e-7  # [element lengths] a point this close to a node is on it
CONTACT_NEWTON_TOL = 1e-10  # relative change that ends the contact Newton iteration


def contact_force(delta, kind: str, G: float, k_H: float):
    """Contact force F [N] and its tangent dF/d(delta) [N/m] at compression ``delta`` [m]
    (array-valued); ``kind`` "hertz" (G [m/N^(2/3)]) or "linear" (k_H [N/m])."""
    delta = np.asarray(delta, dtype=float)
    on = delta > 0.0
    d = np.where(on, delta, 0.0)
    if kind == "hertz":
        q = np.sqrt(d / G)
        return np.where(on, q * q * q, 0.0), np.where(on, 1.5 * q / G, 0.0)
    return np.where(on, k_H * d, 0.0), np.where(on, k_H, 0.0)


def contact_compression(force, kind: str, G: float, k_H: float):
    """The inverse of :func:`contact_force` for F >= 0: delta [m] that carries ``force`` [N]."""
    force = np.asarray(force, dtype=float)
    if kind == "hertz":
        return G * np.power(force, 2.0 / 3.0)
    return force / k_H


def contact_solve(c: float, s: float, kind: str, G: float, k_H: float, F0: float = 0.0) -> float:
    """The force F [N] that solves F = H(c - s F): a wheel with free compression ``c`` [m]
    (the compression if the force were zero) on a contact of compliance ``s`` [m/N] (rail
    and wheel). For Hertz, F - H(c - s F) is concave and increasing in F, so Newton from
    min(max(F0, 0), c / s) never overshoots."""
    if c <= 0.0:
        return 0.0
    if kind == "linear":
        return k_H * c / (1.0 + k_H * s)
    F = min(max(F0, 0.0), c / s)
    iG = 1.0 / G
    for _ in range(50):
        q = math.sqrt(max(c - s * F, 0.0) * iG)
        g = F - q * q * q
        Fn = max(F - g / (1.0 + 1.5 * s * q * iG), 0.0)
        done = abs(Fn - F) <= CONTACT_NEWTON_TOL * (1.0 + F)
        F = Fn
        if done:
            break
    return F


def support_force(d, dd, k2: float, c2: float, phi, gap, tensionless):
    """Force f [N] of the support under a sleeper (compression positive), and whether the
    support is engaged (carries load: its tangent is phi (k2 + c2 d/dt), else zero), for
    compression ``d`` [m] and rate ``dd`` [m/s]; ``phi`` = 1 - loss, ``gap`` [m],
    ``tensionless`` bool. Array-valued."""
    d, dd, phi, gap = (np.asarray(a, dtype=float) for a in (d, dd, phi, gap))
    tl = np.asarray(tensionless, dtype=bool)
    bilateral = phi * (k2 * d + c2 * dd)
    trial = phi * (k2 * (d - gap) + c2 * dd)
    on = (d > gap) & (trial > 0.0)
    f = np.where(tl, np.where(on, trial, 0.0), bilateral)
    return f, ~tl | on


def pad_force(yr, vr, sr, ys, vs, k1, c1, V, g, dg):  # no annotations: ti.func compiles it
    """Pad force P [N] (compression positive) between the rail and the sleeper: ``yr``,
    ``vr``, ``sr`` = N u, N u_t, N_r u of the rail at the pad (absolute deflection [m],
    [m/s], slope [-]), ``ys``, ``vs`` the sleeper's displacement and velocity, k1 [N/m],
    c1 [N s/m], V [m/s], g [m/N] and dg = dg/dr [1/N] the in-element compliance there."""
    return (k1 * (yr - ys) + c1 * (vr - V * sr - vs)) / (1.0 + k1 * g - c1 * V * dg)


def pad_softening(k1: float, c1: float, V: float, g, dg):
    """1 / (1 + k1 g - c1 V dg): the factor by which the in-element compliance softens the
    pad (the denominator of :func:`pad_force`); at rest (V = 0) 1 / (1 + k1 g)."""
    return 1.0 / (1.0 + k1 * np.asarray(g) - c1 * V * np.asarray(dg))


def sine_irregularity(x, amplitude: float, wavelength: float):
    """Vertical rail profile z(x) = A sin(2 pi x / lambda) [m] at track positions x [m]."""
    return amplitude * np.sin(2.0 * np.pi * np.asarray(x, dtype=float) / wavelength)


def cubic_bspline(c0, c1, c2, c3, f):  # no annotations: ti.func compiles it
    """Uniform cubic B-spline at position f in [0, 1] of the cell between the knots of
    coefficients c1 and c2."""
    g = 1.0 - f
    f2 = f * f
    return (g * g * g * c0 + (3.0 * f2 * f - 6.0 * f2 + 4.0) * c1
            + (-3.0 * f2 * f + 3.0 * f2 + 3.0 * f + 1.0) * c2 + f2 * f * c3) / 6.0


def spline_coefficients(z):
    """B-spline coefficients whose cubic spline passes through the grid values z [m]
    (interpolating, mirror ends; tmem.laws.profile_value evaluates it)."""
    from scipy.ndimage import spline_filter1d

    return spline_filter1d(np.asarray(z, dtype=float), order=3, mode="mirror")


def profile_cell(x, x0: float, inv_dx: float, n: int):
    """Cell i (knots i .. i+1 hold x; 1 <= i <= n - 3, so that the stencil i-1 .. i+2 is
    inside the grid) and position f in [0, 1] of track position x [m] on the grid
    x0 + k / inv_dx, k = 0..n-1; beyond the grid, f clamps to the end of the end cell."""
    t = (np.asarray(x, dtype=float) - x0) * inv_dx
    # np.minimum / np.maximum: np.clip's values at a third of its cost on a few points
    i = np.minimum(np.maximum(np.floor(t).astype(np.int64), 1), n - 3)
    return i, np.minimum(np.maximum(t - i, 0.0), 1.0)


def profile_value(x, x0: float, inv_dx: float, c: np.ndarray):
    """Rail profile [m] at track positions x [m]: the cubic spline of coefficients c
    (:func:`spline_coefficients` of the values on the grid x0 + k dx; at least 4 points)."""
    c = np.asarray(c, dtype=float)
    i, f = profile_cell(x, x0, inv_dx, len(c))
    return cubic_bspline(c[i - 1], c[i], c[i + 1], c[i + 2], f)


def slot_of(i, slots: int):
    """Slot of sleeper ``i`` in a segment with ``slots`` sleeper slots."""
    return (np.asarray(i) + SLOT_OFFSET * slots) % slots


def snap_to_nodes(z):
    """z (position in element lengths from the rear end) rounded onto the node when within
    NODE_SNAP of it. A sleeper lands on a node at many steps (s = s_init + n V dt); round-off
    in s would put it in the element behind or ahead at random, and the pad's rate
    dN/dr u - dg/dr P is not continuous at a node once the rail moves (only in statics), so
    the choice must not depend on the last bit: on a node, always the element ahead."""
    zr = np.round(z)
    return np.where(np.abs(z - zr) < NODE_SNAP, zr, z)


def element_of(z, n_elem: int):
    """Element index and local coordinate xi in [0, 1] of a point ``z`` element lengths from
    the rear end (snapped onto nodes, clamped to the mesh)."""
    z = snap_to_nodes(np.asarray(z, dtype=float))
    e = np.clip(np.floor(z).astype(np.int64), 0, n_elem - 1)
    return e, z - e
