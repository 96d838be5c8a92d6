"""Cross-method agreement: the Taichi batch (explicit-implicit, banded, lanes) against the
single-instance reference path (all-implicit Newmark + Newton on the assembled sparse
system). Both discretise the same equations; only the time integration differs, so the
difference is the two integrators' time-discretisation error, which must be small at the
step used here."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tmem.reference import run_reference
from tmem.scenario import load_scenario
from tmem.simulate import run_batch

CASE1 = Path(__file__).resolve().parent.parent / "scenarios" / "paper_4_2_case1.toml"

# A shortened case 1: all four wheels cross the hanging sleeper at x = 0 while recording
# (the last ends 0.5 m past it). Both integrators start from the same static state, so a
# short run-in (2 m; the segment's front is then at -3 - 2 + 4 = -1 m < 0) is enough: the
# comparison is of the integrators, not of the steady state.
SHORT = ["numerics.run_in_m=2", "numerics.start_m=-3", "numerics.passage_m=24",
         "numerics.length_ahead_m=4", "numerics.length_behind_m=4",
         "numerics.element_length_m=0.5", "numerics.dt_s=4e-5",
         # 2 m absorbing layers (not 6 m): both integrators see the same segment, and the
         # reference path's cost grows with it
         "numerics.absorbing_length_m=2"]


def _pair(overrides, passage_m: float | None = None):
    """Both paths on the shortened case 1 with these overrides; ``passage_m`` cuts the
    recorded passage short (the same start: the first rows of the longer run's)."""
    sc, _ = load_scenario(CASE1, SHORT + overrides)
    if passage_m is not None:  # past the scenario's cross-checks, which want every wheel
        sc = dataclasses.replace(sc, numerics=dataclasses.replace(sc.numerics,
                                                                  passage=passage_m))
    (fast,) = run_batch([sc])
    ref = run_reference(sc)
    return fast, ref


@pytest.fixture(scope="module")
def case1_pair():
    # dt 2e-5 s: when a sleeper passes under a wheel, the pad damper's force steps (the rail
    # slope kinks under the wheel's point force, Timoshenko shear) and the contact force
    # falls by ~7 kN within 0.03 m; the two integrators place that step up to a step apart,
    # an O(dt) local difference: 881 N at 4e-5 s, 447 N at 2e-5 s (RMS over the passage
    # 21 N and 12 N)
    return _pair(["numerics.dt_s=2e-5"])


def test_peak_contact_force_matches_reference_at_320kmh(case1_pair):
    """10-DOF vehicle over one fully hanging sleeper at 320 km/h: the batch's peak contact
    force (each wheel) is within 0.5 % of the reference path's."""
    fast, ref = case1_pair
    assert not fast.diverged and not ref.diverged
    rel = np.abs(fast.max_contact_force / ref.max_contact_force - 1.0)
    assert rel.max() < 5e-3, rel
    # the void really raises the force: this is not a smooth-track comparison
    assert fast.daf.max() > 1.2


def test_both_paths_apply_the_same_in_element_inertia(case1_pair):
    """The inertia of the pads' in-element deflection (tmem.rail, "Pads moving through the
    elements") is one model in both paths, not two: what it changes in the contact-force
    series is the same in the batch and in the reference, to 3 % RMS of the change, over the
    first 8 m of the passage (the front wheel over the hanging sleeper). Measured at dt
    2e-5 s: 271 N RMS there, the two changes 3.9 N apart (1.4 %; over the whole passage
    264 N and 3.8 N, and 1.2 N at 1e-5 s: an integrator difference)."""
    fast, ref = case1_pair
    fast0, ref0 = _pair(["numerics.dt_s=2e-5", "numerics.in_element_inertia=false"], 8.0)
    rows = len(fast0.t)
    assert np.array_equal(fast.t[:rows], fast0.t) and np.array_equal(ref.t[:rows], ref0.t)
    d_fast = fast.contact_force[:rows] - fast0.contact_force
    d_ref = ref.contact_force[:rows] - ref0.contact_force
    rms = np.sqrt(np.mean(d_ref ** 2))
    assert rms > 150.0, rms
    assert np.sqrt(np.mean((d_fast - d_ref) ** 2)) < 0.03 * rms


def test_contact_force_series_match_reference(case1_pair):
    """The whole contact-force history agrees, not only the peak: within 1 % of the static
    wheel load at every recorded step, and the minimum force within 1 %."""
    fast, ref = case1_pair
    err = np.abs(fast.contact_force - ref.contact_force).max()
    assert err < 0.01 * fast.static_wheel_load[0], err
    np.testing.assert_allclose(fast.min_contact_force, ref.min_contact_force, rtol=1e-2)
    np.testing.assert_allclose(fast.max_void_sleeper_displacement,
                               ref.max_void_sleeper_displacement, rtol=1e-2)


def test_vehicle_and_void_ballast_channels_match_reference(case1_pair):
    """The other recorded channels agree too: the car body and bogie bounce within 1 % of
    their range over the passage at every step (pitch likewise), and the ballast mass under
    the hanging sleeper within 2 % of its largest excursion."""
    fast, ref = case1_pair
    for k in range(fast.vehicle_upper.shape[1]):
        a, b = fast.vehicle_upper[:, k], ref.vehicle_upper[:, k]
        assert np.abs(a - b).max() < 0.01 * np.ptp(b), k
    yb_f, yb_r = fast.void_ballast_displacement[:, 0], ref.void_ballast_displacement[:, 0]
    ok = np.isfinite(yb_r)
    assert np.array_equal(ok, np.isfinite(yb_f))
    assert np.abs(yb_f[ok] - yb_r[ok]).max() < 0.02 * np.abs(yb_r[ok]).max()


def test_gap_partial_loss_self_weight_match_reference():
    """The nonlinear supports agree too: a void with a 0.3 mm gap and a half-lost support
    next to a fully hanging sleeper, tensionless ballast everywhere, track self-weight on,
    250 km/h: peaks within 0.5 %, and the gap sleeper's largest displacement within 1 %."""
    fast, ref = _pair([
        "speed_kmh=250", "track.self_weight=true", "track.tensionless_ballast=true",
        "voids=[{sleeper=-1, loss=1.0}, {sleeper=0, loss=0.5, gap_m=3e-4}]",
    ])
    assert not fast.diverged and not ref.diverged
    rel = np.abs(fast.max_contact_force / ref.max_contact_force - 1.0)
    assert rel.max() < 5e-3, rel
    np.testing.assert_allclose(np.nanmax(fast.void_sleeper_displacement, axis=0),
                               np.nanmax(ref.void_sleeper_displacement, axis=0), rtol=1e-2)
