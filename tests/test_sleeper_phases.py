"""The sleepers' phases on the mesh (tmem.engine.batch.sleeper_phases): with a sleeper
spacing of p / q elements, sleeper i = q m + r lies at the element coordinate of sleeper r,
so the kernel evaluates what a pad needs of its element (shape functions, in-element
compliance, the inertia's cubics) once per phase and step. A spacing that is no such fraction
takes each sleeper's own evaluation; both must give the same numbers."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tmem.engine.batch import sleeper_phases, structure_key
from tmem.instance import build_instance
from tmem.scenario import load_scenario
from tmem.simulate import run_batch

CASE1 = Path(__file__).resolve().parent.parent / "scenarios" / "paper_4_2_case1.toml"


@pytest.mark.parametrize("spacing, h, expected", [
    (0.6, 0.25, (12, 5)),  # the bundled scenarios
    (0.6, 0.3, (2, 1)),
    (0.6, 0.125, (24, 5)),
    (0.65, 0.25, (13, 5)),
    (0.6, 0.26, (0, 0)),  # 30 / 13: more phases than the kernel takes
    (0.6, 0.25 * (1 + 1e-9), (0, 0)),  # not a fraction to round-off
])
def test_sleeper_phases(spacing, h, expected):
    assert sleeper_phases(spacing, h) == expected


def test_phases_give_each_sleepers_own_numbers():
    """Case 1 at 320 km/h (its hanging sleeper, the whole passage): the spacing of 0.6 m
    (2.4 elements, five phases) and a spacing longer by 1e-11 m (no phases: each sleeper
    evaluated on its own) give the same contact forces to 1e-9 of the static load. The two
    run as separate batches, and 1e-11 m moves the sleepers of the segment by less than
    1e-9 m."""
    sc, _ = load_scenario(CASE1)
    other = dataclasses.replace(sc, track=dataclasses.replace(
        sc.track, sleeper_spacing=sc.track.sleeper_spacing + 1e-11))
    a, b = build_instance(sc), build_instance(other)
    assert sleeper_phases(a.scenario.track.sleeper_spacing, a.mesh.h) == (12, 5)
    assert sleeper_phases(b.scenario.track.sleeper_spacing, b.mesh.h) == (0, 0)
    assert structure_key(a) != structure_key(b)
    ra, rb = run_batch([sc, other])
    static = 82450.0
    diff = np.abs(ra.contact_force - rb.contact_force).max()
    assert diff < 1e-9 * static, diff
    # and the run is not trivially flat: the hanging sleeper raises the force by > 10 %
    assert ra.contact_force.max() > 1.1 * static
