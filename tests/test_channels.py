"""The recorded channels beyond the contact force: the vehicle's upper DOFs, the ballast mass
under each void, and frames of the whole segment (what the Rerun recordings draw)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tmem.scenario import load_scenario
from tmem.simulate import run
from tmem.vehicle import vehicle_system

CASE1 = Path(__file__).resolve().parent.parent / "scenarios" / "paper_4_2_case1.toml"
SHORT = ["numerics.run_in_m=8", "numerics.start_m=-3", "numerics.passage_m=24",
         "numerics.length_ahead_m=10", "numerics.length_behind_m=10",
         "numerics.element_length_m=0.5", "numerics.dt_s=4e-5"]
FRAME_EVERY = 25


@pytest.fixture(scope="module")
def case1():
    sc, _ = load_scenario(CASE1, SHORT)
    return sc, run(sc, frame_every=FRAME_EVERY)


def test_vehicle_channels_obey_newtons_second_law(case1):
    """The whole vehicle's vertical momentum changes only by the weights minus the contact
    forces (the suspension forces are internal): sum of m_i y_i'' over car body, bogies and
    wheelsets, from second differences of the recorded displacements, equals W - sum F_j
    within 1 % of the RMS dynamic load (measured 0.2 %: the second difference's O(dt^2))."""
    sc, r = case1
    veh = vehicle_system(sc.vehicle)
    x = np.concatenate([r.vehicle_upper, r.wheel_displacement], axis=1)
    bounce = [0, 2, 4, 6, 7, 8, 9]  # y_car, y_bogie_front, y_bogie_rear, the four wheelsets
    dt = r.t[1] - r.t[0]
    acc = (x[2:] - 2 * x[1:-1] + x[:-2]) / dt**2
    momentum_rate = acc[:, bounce] @ veh.mass[bounce]
    load = veh.gravity[bounce].sum() - r.contact_force[1:-1].sum(axis=1)
    rms = lambda a: float(np.sqrt(np.mean(a * a)))  # noqa: E731
    assert rms(load) > 5e3  # the void really shakes the vehicle
    assert rms(momentum_rate - load) < 0.01 * rms(load), (rms(momentum_rate - load), rms(load))


def test_car_body_starts_from_static_equilibrium(case1):
    """At the first recorded row (after the run-in over supported track) the car body and
    bogies sit where the static suspension puts them on the recorded wheel displacements
    (within 0.1 mm; pitch within 1e-5 rad)."""
    sc, r = case1
    veh = vehicle_system(sc.vehicle)
    q0 = veh.static_upper(r.wheel_displacement[0])
    assert np.all(np.abs(r.vehicle_upper[0, 0::2] - q0[0::2]) < 1e-4)
    assert np.all(np.abs(r.vehicle_upper[0, 1::2] - q0[1::2]) < 1e-5)


def test_void_ballast_mass_moves_less_than_its_hanging_sleeper(case1):
    """Under the fully hanging sleeper the ballast mass has no support coupling to the
    sleeper (k2 = c2 = 0), so the sleeper swings on the rail far more than the ballast below
    it, which only feels its neighbours through the shear coupling."""
    _, r = case1
    ys = np.nanmax(r.void_sleeper_displacement)
    yb = np.nanmax(np.abs(r.void_ballast_displacement))
    assert np.isfinite(yb) and 0.0 < yb < 0.5 * ys, (ys, yb)


def test_frames_hold_the_same_numbers_as_the_series(case1):
    """A frame is a snapshot of the same state: its rail deflection at the wheel nodes, its
    void sleeper and the ballast mass under it equal the recorded series bitwise at that
    row; the sleepers listed are those inside the segment, in order."""
    sc, r = case1
    f = r.frames
    assert np.array_equal(f.rows, np.arange(0, len(r.t), FRAME_EVERY))
    offsets = np.concatenate([[0.0], np.cumsum([2.5, 15.5, 2.5])])  # wheels behind the front
    wn = np.searchsorted(f.node_r, -offsets)
    assert np.allclose(f.node_r[wn], -offsets, atol=1e-9)
    assert np.array_equal(f.rail_deflection[:, wn], r.rail_deflection[f.rows])
    fr, col = np.nonzero(f.sleeper_used & (f.sleeper_index == 0))
    assert len(fr) > 10
    assert np.array_equal(f.sleeper_displacement[fr, col], r.void_sleeper_displacement[f.rows[fr], 0])
    assert np.array_equal(f.ballast_displacement[fr, col], r.void_ballast_displacement[f.rows[fr], 0])
    used = f.sleeper_used
    assert np.all(np.isnan(f.sleeper_displacement[~used]))
    assert np.any(used & (f.sleeper_index < 0))  # sleepers behind the reference one count too
    x_rel = f.sleeper_index * sc.track.sleeper_spacing - r.position[f.rows][:, None]
    assert np.all((x_rel[used] > f.node_r[0]) & (x_rel[used] < f.node_r[-1]))
    for row_index, row_used in zip(f.sleeper_index, used):
        assert np.all(np.diff(row_index[row_used]) == 1)


def _window_maxima(result, offsets, lo, hi):
    """(largest force at a step inside [lo, hi], largest force of the piecewise-linear force
    histories over [lo, hi]) over the wheels [N]."""
    inside = edges = -np.inf
    for j, off in enumerate(offsets):
        x, F = result.position - off, result.contact_force[:, j]
        m = (x >= lo) & (x <= hi)
        inside = max(inside, F[m].max(initial=-np.inf))
        for e in (lo, hi):
            k = int(np.searchsorted(x, e))  # x[k - 1] < e <= x[k]
            if 0 < k < len(x):
                edges = max(edges, F[k - 1] + (F[k] - F[k - 1]) * (e - x[k - 1]) / (x[k] - x[k - 1]))
    return inside, max(inside, edges)


def test_largest_force_near_the_voids_includes_the_window_edges(case1, monkeypatch):
    """The largest contact force near the voids is that of the wheels' force histories,
    linear between the steps, over the window (tmem.instance.void_window) edges included.
    A window that ends while the force still rises: the force at its edge, not at the last
    step before it (low by up to a step's rise of the force, a first-order error in dt)."""
    import tmem.instance as instance

    sc, res = case1
    offsets = vehicle_system(sc.vehicle).wheel_offsets
    lo, hi = bundled = instance.void_window(sc)
    # where a wheel's largest force in the window is (the largest first): end the window a
    # third of a step before it, where that wheel's force at the edge is above every force
    # left inside the window
    inside_window = [(res.position - o >= lo) & (res.position - o <= hi) for o in offsets]
    peaks = sorted(((j, int(np.argmax(np.where(m, res.contact_force[:, j], -np.inf))))
                    for j, m in enumerate(inside_window)),
                   key=lambda jk: -res.contact_force[jk[1], jk[0]])
    for j, k in peaks:
        x_end = res.position[k] - offsets[j] - (res.position[k] - res.position[k - 1]) / 3.0
        inside, expected = _window_maxima(res, offsets, lo, x_end)
        if expected > inside:
            break
    F = res.contact_force[:, j]
    assert F[k - 1] < F[k]  # rising into it
    last_void = max(v.sleeper for v in sc.voids) * sc.track.sleeper_spacing
    monkeypatch.setattr(instance, "WINDOW_AFTER", (x_end - last_void) / sc.track.sleeper_spacing)
    lo, hi = instance.void_window(sc)
    assert hi == pytest.approx(x_end)
    again = run(sc)
    np.testing.assert_array_equal(again.contact_force, res.contact_force)
    inside, expected = _window_maxima(again, offsets, lo, hi)
    assert expected > inside  # the edge sets it
    assert again.max_contact_force_near_voids == pytest.approx(expected, rel=1e-12)
    # and the bundled window: the same definition
    _, expected = _window_maxima(res, offsets, *bundled)
    assert res.max_contact_force_near_voids == pytest.approx(expected, rel=1e-12)
