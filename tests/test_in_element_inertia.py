"""The inertia of the pads' in-element deflection as they move through the elements
(tmem.rail, "Pads moving through the elements"; docs/model.md): a constant load moving over
the track of section 4.2's case 1 (no voids, no vehicle), the rail's deflection under it
varying with the sleeper passing. The in-element compliance gets that variation right in
statics only; at speed, the elements miss the motion of each pad's local field unless its
inertia is applied."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tmem.scenario import load_scenario
from tmem.simulate import run_batch

CASE1 = Path(__file__).resolve().parent.parent / "scenarios" / "paper_4_2_case1.toml"
LOAD = '[vehicle]\nkind = "load"\nstatic_load_N = 82450.0\n\n'  # case 1's static wheel load
VOID = "[[voids]]\nsleeper = 0\nloss = 1.0\ngap_m = 0.0\n"
# 3 m (five sleeper bays: every position of the sleepers against a 0.25 m mesh) after a 3 m
# run-in, 6 m of rail ahead and behind
NUMERICS = ["numerics.run_in_m=3", "numerics.passage_m=3", "numerics.start_m=0",
            "numerics.length_ahead_m=6", "numerics.length_behind_m=6"]


def moving_load_text() -> str:
    """Case 1's file with its vehicle replaced by the constant load and its void removed
    (also used by tools/moving_load_mesh.py)."""
    text = CASE1.read_text()
    text = text[: text.index("[vehicle]")] + LOAD + text[text.index("[irregularity]"):]
    if VOID not in text:
        raise ValueError(f"{CASE1}: its void table changed; update {Path(__file__).name}")
    return text.replace(VOID, "")


@pytest.fixture(scope="module")
def moving_load(tmp_path_factory):
    """Deflection under the load at 320 km/h over the passage, per (element length,
    inertia on)."""
    path = tmp_path_factory.mktemp("load") / "moving_load.toml"
    path.write_text(moving_load_text())
    sc = load_scenario(path, ["speed_kmh=320", "numerics.dt_s=1e-5", *NUMERICS])[0]
    cases = [(h, on) for h in (0.05, 0.25) for on in (True, False)]
    runs = run_batch([dataclasses.replace(sc, numerics=dataclasses.replace(
        sc.numerics, element_length=h, in_element_inertia=on)) for h, on in cases])
    return {case: r.rail_deflection[:, 0] for case, r in zip(cases, runs)}


def test_the_in_element_inertia_carries_the_pads_moving_through_the_mesh(moving_load):
    """Against 0.05 m elements, 0.25 m elements get the variation of the deflection between
    the sleepers (10.7 um RMS) right to 0.6 % with the inertia and to 2.3 % without it
    (measured; tools/moving_load_mesh.py): required within 1 % with it and at least 2.5
    times better than without."""
    ref = moving_load[(0.05, True)]
    var = np.std(ref)
    assert 9e-6 < var < 12e-6, var
    err = {on: np.std(moving_load[(0.25, on)] - ref) / var for on in (True, False)}
    assert err[True] < 0.01, err
    assert err[True] < err[False] / 2.5, err


def test_the_in_element_inertia_vanishes_with_the_element_length(moving_load):
    """It corrects a discretisation error, so what it changes shrinks with the element
    length (about in proportion: 0.34 % of the variation on 0.05 m elements, 2.2 % on
    0.25 m): on 0.05 m under a third of what it is on 0.25 m; the mean deflection under the
    load moves by less than 1e-5 of itself."""
    change = {h: moving_load[(h, True)] - moving_load[(h, False)] for h in (0.05, 0.25)}
    rms = {h: np.std(c) for h, c in change.items()}
    assert rms[0.05] < rms[0.25] / 3.0, rms
    for h in (0.05, 0.25):
        assert abs(change[h].mean()) < 1e-5 * moving_load[(h, True)].mean()
