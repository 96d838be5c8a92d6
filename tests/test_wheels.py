"""Any number of wheels: the kernels take the wheel count as a compile-time shape, with no
cap of four. Two 10-DOF cars coupled only through the track (8 wheels) run as one vehicle:
every wheel starts from its car's static load, and every wheel crosses the hanging sleeper
with the same peak contact force as the single car's corresponding wheel, which it can only
do if the contact solve covers it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tmem.instance import build_instance
from tmem.scenario import load_scenario
from tmem.simulate import run_instances
from tmem.vehicle import coupled

CASE1 = Path(__file__).resolve().parent.parent / "scenarios" / "paper_4_2_case1.toml"
# 70 sleeper bays (84 elements: every wheel on a node) between the cars' front wheels: the
# second car meets the track exactly as the first one did, 0.47 s later, when the first
# car's disturbance has died out.
GAP = 70 * 0.6
COARSE = ["numerics.element_length_m=0.5", "numerics.dt_s=4e-5", "numerics.run_in_m=6",
          "numerics.start_m=-3", "numerics.length_ahead_m=3", "numerics.length_behind_m=3"]


@pytest.fixture(scope="module")
def runs():
    one, _ = load_scenario(CASE1, COARSE + ["numerics.passage_m=28"])
    # the second car's last wheel crosses sleeper 0 too
    two, _ = load_scenario(CASE1, COARSE + [f"numerics.passage_m={28 + GAP}"])
    car = build_instance(one).vehicle
    train = coupled([car, car], [GAP])
    single, double = run_instances([build_instance(one), build_instance(two, vehicle=train)])
    return car, train, single, double


def test_eight_wheels_static_loads(runs):
    """Each wheel's static load is its car's, and the static start (at rest, t = 0) carries
    it: the rail under each wheel of the second car deflects as under the first car's
    corresponding wheel (within 0.1 %: the cars are 42 m apart on one rail)."""
    car, train, _, double = runs
    assert train.n_wheels == 8 and train.n_upper == 12
    np.testing.assert_array_equal(double.static_wheel_load, np.tile(car.static_loads, 2))
    assert double.contact_force.shape[1] == 8
    two, _ = load_scenario(CASE1, COARSE + [f"numerics.passage_m={28 + GAP}"])
    inst = build_instance(two, vehicle=train)
    np.testing.assert_array_equal(inst.F0, double.static_wheel_load)
    y = inst.u0[inst.wheel_dofs]
    assert y.min() > 0.0
    np.testing.assert_allclose(y[4:], y[:4], rtol=1e-3)


def test_every_wheel_meets_the_hanging_sleeper(runs):
    """The peak contact force of each of the 8 wheels equals the single car's wheel's within
    0.3 % (the cars interact only through 42 m of damped track), and the void raises it:
    a wheel left out of the contact solve would keep its static load."""
    _, _, single, double = runs
    assert not single.diverged and not double.diverged
    assert single.daf.min() > 1.2
    for half in (slice(0, 4), slice(4, 8)):
        np.testing.assert_allclose(double.max_contact_force[half], single.max_contact_force,
                                   rtol=3e-3)
