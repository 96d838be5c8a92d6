"""Rung 4 of the verification ladder (docs/model.md, "Verification ladder"): the source
paper's section 4.2 statements, reproduced with scenarios/paper_4_2_case1.toml as it stands (Table 2 read as-is
on one rail, weightless track, 0.25 m elements, dt 2e-5 s) and the case numbering of
tmem.paper_cases.case_voids (case 1: one hanging sleeper at sleeper 0; case k >= 2: hanging
sleepers 0 and k, k - 1 supported between them).

The maximum contact force of a case is the largest over the four wheels and every step of
the passage. All cases at 240, 320 and 360 km/h run as one batched ensemble
(tmem.verify.paper_forces, which ``tmem verify`` rung 4 uses too).

Also here: a sweep is one batched ensemble whose every instance is bitwise what it is alone.
"""

from __future__ import annotations

import numpy as np
import pytest

from tmem.scenario import bundled_path
from tmem.paper_cases import build_grid, run_sweep
from tmem.verify import PAPER_CASE4_PEAK_N, paper_forces

SPEEDS = (240.0, 320.0, 360.0)  # [km/h]


@pytest.fixture(scope="module")
def forces() -> dict[float, dict[int, float]]:
    """{speed_kmh: {case: max contact force [N]}} for cases 1-9."""
    out = paper_forces(SPEEDS, tuple(range(1, 10)))
    assert all(np.isfinite(v) for f in out.values() for v in f.values()), "an instance diverged"
    return out


def test_case2_is_lowest_and_about_9_percent_below_case1(forces):
    """320 km/h (Fig. 6): case 2's maximum is the lowest of cases 1-9 although it has two
    hanging sleepers, and 5-13 % below case 1's (paper: "about 9 %"; measured -8.7 % without
    and -9.0 % with the pads' in-element compliance: docs/model.md, "Point forces inside
    elements")."""
    f = forces[320.0]
    assert min(f, key=f.get) == 2
    drop = f[2] / f[1] - 1.0
    assert -0.13 < drop < -0.05, f"case 2 vs case 1: {drop:+.2%}"


def test_cases_3_to_5_peak_near_122_9_kN_in_case_4(forces):
    """320 km/h: the largest maximum of cases 3-5 is within 3 % of the paper's 122.9 kN and
    occurs, as in the paper, in case 4 (3 supported sleepers between the voids); measured
    119.8-119.9 kN, -2.5 %."""
    f = forces[320.0]
    peak_case = max((3, 4, 5), key=f.get)
    assert peak_case == 4
    assert f[peak_case] == pytest.approx(PAPER_CASE4_PEAK_N, rel=0.03)
    assert f[4] > f[3] and f[4] > f[5] and f[4] > f[6]  # "increases to a peak ... before decreases"


# Peaks of the bundled scenarios' numerics before the segment had absorbing ends (15 m ahead
# and behind, clamped): the heavy damping of the paper's track hid the ends.
PEAK_320_CLAMPED_15M_N = {1: 111279.67, 4: 121303.92}


def test_absorbing_ends_leave_the_heavily_damped_cases_unchanged(forces):
    """320 km/h, cases 1 and 4: the peaks on today's segment (3 m beyond the wheels plus 6 m
    absorbing layers) are within 0.2 % of those on the earlier 15 m clamped segment (measured
    0.001 %): on the paper's heavily damped track no wave reached the ends, and the layers do
    not touch the loaded zone."""
    for case, before in PEAK_320_CLAMPED_15M_N.items():
        assert forces[320.0][case] == pytest.approx(before, rel=2e-3), case


def test_far_apart_voids_act_independently_at_320(forces):
    """320 km/h: from 5 supported sleepers between the voids on (cases 6-9) the maximum is that
    of one void (case 1) within 1 % (measured within 0.03 %): the first void's effect has died
    out before the wheels reach the second."""
    f = forces[320.0]
    for k in (6, 7, 8, 9):
        assert f[k] == pytest.approx(f[1], rel=0.01), f"case {k}"


def test_fig7_trends_over_speed(forces):
    """Fig. 7 at 240, 320 and 360 km/h: case 2 is the lowest at every speed; the highest is in
    cases 3-5 and moves to wider spacing as the speed rises (measured cases 3, 4, 5). (At 380
    and 400 km/h our case 2 is no longer the lowest and at 400 km/h case 6 is the highest:
    docs/reproduction.md.)"""
    top = []
    for v in SPEEDS:
        f = forces[v]
        assert min(f, key=f.get) == 2, f"{v} km/h"
        top.append(max(f, key=f.get))
    assert all(3 <= k <= 5 for k in top), top
    assert top == sorted(top) and top[-1] > top[0], top


# --- the sweep is one batch, bitwise equal to its instances run alone ---------------------

# Coarse and short (about determinism, not accuracy): the voids of cases 1, 2 and 4 lie in
# [start, start + passage - wheelbase] = [-5, 2.5] m, ahead of the segment front at the start.
COARSE = ["numerics.dt_s=5e-5", "numerics.element_length_m=0.5", "numerics.run_in_m=11",
          "numerics.passage_m=28"]


def test_sweep_is_bitwise_equal_to_single_runs():
    """A 3-case x 2-speed sweep (one run_batch call, one kernel batch) gives bitwise the same
    maximum and minimum contact forces as each grid point simulated alone, and the recorded
    Fig. 6 series (cases 1, 2, 4 at 320 km/h, thinned to about 1 cm) are bitwise equal too."""
    from tmem.simulate import run_batch

    points = build_grid(bundled_path("paper_4_2_case1.toml"), [1, 2, 4], [300.0, 320.0], COARSE)
    assert sum(p.recorded for p in points) == 3
    swept = run_sweep(points)
    for p, a in zip(points, swept):
        (b,) = run_batch([p.scenario])
        tag = f"case {p.case} at {p.speed_kmh:g} km/h"
        assert a.max_contact_force.tobytes() == b.max_contact_force.tobytes(), tag
        assert a.min_contact_force.tobytes() == b.min_contact_force.tobytes(), tag
        if p.recorded:
            assert a.contact_force.shape[0] > 2000
            assert a.contact_force.tobytes() == b.contact_force.tobytes(), tag
            assert a.position.tobytes() == b.position.tobytes(), tag
