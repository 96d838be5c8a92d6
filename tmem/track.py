"""Discrete supports of the rail: sleepers, ballast masses, voids (Eq. 1a, 1c, 1d).

Sleeper ``i`` stays at ``x_i = i L_s`` on the fixed track, so in the moving frame it slides
backwards, ``r_i(t) = x_i - s(t)``. It takes part in the truncated model while
``r_rear < r_i < r_front``: it enters at the front at rest (in the far-field state of the
unloaded track) and leaves at the rear. A sleeper's state lives in slot ``i mod n_slots``.

Support law under sleeper i (sleeper-to-ballast, or sleeper-to-ground for the two-layer track),
with compression ``d = y_s - y_b`` and its rate ``dd``:

* bilateral (a supported sleeper):      f = k2 d + c2 dd
* tensionless with gap g, factor phi:   f = phi max(0, k2 (d - g) + c2 dd)  if d > g, else 0

``phi = 1 - loss``; a void is always tensionless; ``tensionless_ballast`` makes every sleeper so.
"""

from __future__ import annotations

import math

import numpy as np

from .model import GRAVITY, Track

SLOT_OFFSET = 1 << 20  # keeps sleeper indices positive before taking ``mod n_slots``
NODE_SNAP = 1e-7  # [element lengths] a point this close to a node is on it


def support_force(d: float, dd: float, k2: float, c2: float, phi: float, gap: float,
                  tensionless: bool) -> float:
    """Force [N] of the support under a sleeper (compression positive)."""
    if not tensionless:
        return phi * (k2 * d + c2 * dd)
    if d <= gap:
        return 0.0
    return phi * max(0.0, k2 * (d - gap) + c2 * dd)


def far_field(track: Track, rail_rho_A: float | None = None) -> tuple[float, float, float]:
    """Static (rail, sleeper, ballast) displacement [m] of the unloaded track far from the
    train: zero without self-weight; with it, the weight of one bay of rail goes through the
    pad, plus the sleeper's through the ballast, plus the ballast mass's through the subgrade."""
    if not track.self_weight:
        return 0.0, 0.0, 0.0
    rho_a = track.rail.rho_A if rail_rho_A is None else rail_rho_A
    if track.kind == "winkler":
        return rho_a * GRAVITY / track.winkler_k, 0.0, 0.0
    p1 = rho_a * GRAVITY * track.sleeper_spacing
    p2 = p1 + track.m_s * GRAVITY
    if track.kind == "sleeper_spring":
        ys = p2 / track.k2
        return ys + p1 / track.k1, ys, 0.0
    p3 = p2 + track.m_b * GRAVITY
    yb = p3 / track.k3
    ys = yb + p2 / track.k2
    return ys + p1 / track.k1, ys, yb


def sleepers_in_segment(s: float, spacing: float, r_rear: float, r_front: float) -> tuple[int, int]:
    """Indices (lo, hi) of the sleepers with r_rear < i L_s - s < r_front for train position s."""
    lo = math.floor((s + r_rear) / spacing) + 1
    hi = math.floor((s + r_front) / spacing)
    if hi * spacing - s >= r_front:
        hi -= 1
    return lo, hi


def n_slots(track: Track, segment_length: float) -> int:
    if not track.has_sleepers:
        return 1
    return int(math.ceil(segment_length / track.sleeper_spacing)) + 2


def slot_of(i: int, slots: int) -> int:
    return (i + SLOT_OFFSET * slots) % slots


def snap_to_nodes(z):
    """z (position in element lengths from the rear end) rounded onto the node when within
    NODE_SNAP of it. A sleeper lands on a node at many steps (s = s_init + n V dt); round-off
    in s would put it in the element behind or ahead at random, and the pad's rate
    dN/dr u - dg/dr P is not continuous at a node once the rail moves (only in statics), so
    the choice must not depend on the last bit: on a node, always the element ahead."""
    zr = np.round(z)
    return np.where(np.abs(z - zr) < NODE_SNAP, zr, z)


def element_position(r: float, r_rear: float, h: float, n_elem: int) -> tuple[int, float]:
    """Element index and local coordinate xi in [0, 1] of the point r."""
    z = float(snap_to_nodes((r - r_rear) / h))
    e = min(max(int(math.floor(z)), 0), n_elem - 1)
    return e, z - e
