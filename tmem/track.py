"""Discrete supports of the rail: sleepers, ballast masses, voids (Eq. 1a, 1c, 1d).

Sleeper ``i`` stays at ``x_i = i L_s`` on the fixed track, so in the moving frame it slides
backwards, ``r_i(t) = x_i - s(t)``. It takes part in the truncated model while
``r_rear < r_i < r_front``: it enters at the front at rest (in the far-field state of the
unloaded track) and leaves at the rear. A sleeper's state lives in slot ``i mod n_slots``.

The support law under a sleeper is ``tmem.laws.support_force``; a sleeper's slot is
``tmem.laws.slot_of``.
"""

from __future__ import annotations

import math

from .laws import element_of
from .model import GRAVITY, Track


def far_field(track: Track) -> tuple[float, float, float]:
    """Static (rail, sleeper, ballast) displacement [m] of the unloaded track far from the
    train: zero without self-weight; with it, the weight of one bay of rail goes through the
    pad, plus the sleeper's through the ballast, plus the ballast mass's through the subgrade."""
    if not track.self_weight:
        return 0.0, 0.0, 0.0
    rho_a = track.rail.rho_A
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


def element_position(r: float, r_rear: float, h: float, n_elem: int) -> tuple[int, float]:
    """Element index and local coordinate xi in [0, 1] of the point r."""
    e, xi = element_of((r - r_rear) / h, n_elem)
    return int(e), float(xi)
