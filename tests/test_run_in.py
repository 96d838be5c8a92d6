"""The run-in's coarse part (numerics.run_in_coarse_s at steps of run_in_coarse_factor dt):
the batch changes its step after that many steps, the same step for every instance, and
the rest of the run-in and the passage take steps of dt from where the coarse part left the
state.

Checked here: the passage keeps the grid of steps of a run-in all at dt and continues at
dt; the change of step is one model in the batch and in the reference path (neither kicks);
what the coarse part leaves is small on the section 4.2 case; an instance's numbers do not
depend on its batch; and the keys are checked."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tmem.reference import run_reference
from tmem.scenario import ScenarioError, load_scenario
from tmem.simulate import run_batch

REPO_ROOT = Path(__file__).resolve().parent.parent
CASE1 = REPO_ROOT / "scenarios" / "paper_4_2_case1.toml"
LOAD = 82448.145  # [N] the static wheel load of case 1
# case 1 shortened (as tests/test_reference.py) with an 8 m run-in, 0.5 m elements: the
# coarse step of 8e-5 s is half the explicit part's limit there (1.8e-4 s)
SHORT = ["numerics.run_in_m=8", "numerics.start_m=-3", "numerics.passage_m=24",
         "numerics.length_ahead_m=4", "numerics.length_behind_m=4",
         "numerics.element_length_m=0.5", "numerics.dt_s=4e-5", "numerics.absorbing_length_m=2"]


def _numerics(sc, **changes):
    return dataclasses.replace(sc, numerics=dataclasses.replace(sc.numerics, **changes))


@pytest.fixture(scope="module")
def case1():
    return load_scenario(CASE1, SHORT)[0]


def test_the_passage_keeps_its_grid_and_continues_at_dt(case1):
    """A coarse part of 0.05 s at 2 dt (625 steps, 4.4 m at 320 km/h) and then steps of dt:
    the passage starts where a run-in all at dt starts it, at the same positions (to
    round-off), at t = 625 2 dt + (its steps of dt) dt, and steps by dt and V dt."""
    dt = case1.numerics.dt
    sc = _numerics(case1, run_in_coarse=0.05, run_in_factor=2)
    n_c = sc.coarse_steps
    assert sc.coarse_run_in and n_c == 625 and not case1.coarse_run_in
    assert sc.coarse_length == pytest.approx(sc.speed * 0.05)
    assert sc.first_recorded_step == n_c + case1.first_recorded_step - 2 * n_c
    assert sc.n_steps == case1.n_steps - n_c
    r, plain = run_batch([sc, case1])
    np.testing.assert_allclose(r.position, plain.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.t, plain.t, rtol=1e-12)  # 2 n_c steps of dt = n_c of 2 dt
    np.testing.assert_allclose(np.diff(r.t), dt, rtol=1e-9)
    assert r.n_steps == sc.n_steps


@pytest.mark.slow
def test_the_change_of_step_is_the_same_in_the_reference_path(case1):
    """The reference path (all-implicit Newmark + Newton) changes its step as the batch
    does: with the first 0.05 s (4.4 m) of a 5 m run-in at 8e-5 s, the two paths' contact
    forces over the first 2 m of the passage are as close as with all of it at dt (4e-5 s),
    within 10 % (measured: largest difference 75 N in both, the integrators' own). A kick
    at the change in either path would show here: a reference that divided the pads'
    in-element momentum change by the coarse step once had 580 N."""
    base = _numerics(case1, run_in=5.0, passage=2.0)
    coarse = _numerics(base, run_in_coarse=0.05, run_in_factor=2)
    fast_f, fast_c = run_batch([base, coarse])
    ref_f, ref_c = run_reference(base), run_reference(coarse)
    assert np.array_equal(fast_c.t, ref_c.t) and np.array_equal(fast_c.position, ref_c.position)
    fine = np.abs(fast_f.contact_force - ref_f.contact_force)
    both = np.abs(fast_c.contact_force - ref_c.contact_force)
    assert both.max() < 1.1 * fine.max(), (both.max(), fine.max())
    assert np.sqrt(np.mean(both ** 2)) < 1.1 * np.sqrt(np.mean(fine ** 2))
    # and the coarse run-in did leave something, in both paths (tens of N at the start)
    assert np.abs(fast_c.contact_force - fast_f.contact_force)[:50].max() > 5.0
    assert np.abs(ref_c.contact_force - ref_f.contact_force)[:50].max() > 5.0


def test_a_coarse_run_in_leaves_little_on_section_4_2(case1):
    """Case 1 (one hanging sleeper, 320 km/h, smooth rail): the first 0.09 s (8 m) of a
    8.2 m run-in at 8e-5 s against all of it at 4e-5 s moves each wheel's peak by less than
    1e-5 (measured 3e-6), and the contact force by less than 0.1 % of the static load once
    the front wheel is 2 m into the passage (measured 0.025 % at its start)."""
    fine = _numerics(case1, run_in=8.2)
    coarse = _numerics(fine, run_in_coarse=0.09, run_in_factor=2)
    a, b = run_batch([fine, coarse])
    np.testing.assert_allclose(a.position, b.position, rtol=0, atol=1e-12)  # the same grid
    assert np.abs(b.max_contact_force / a.max_contact_force - 1).max() < 1e-5
    late = a.position >= a.position[0] + 2.0
    assert np.abs(b.contact_force - a.contact_force)[late].max() < 1e-3 * LOAD


def test_an_instance_does_not_depend_on_its_batch(case1):
    """An instance with a coarse part alone, and in one call with instances of other speeds
    and other run-ins (a longer coarse part, none: other batches): the same numbers, bit
    for bit."""
    sc = _numerics(case1, run_in_coarse=0.05, run_in_factor=2)
    others = [_numerics(sc, run_in_coarse=0.06), case1,
              dataclasses.replace(sc, speed=sc.speed * 0.9)]
    (alone,) = run_batch([sc])
    mixed = run_batch([others[0], sc, others[1], others[2]])[1]
    assert np.array_equal(alone.contact_force, mixed.contact_force)
    assert np.array_equal(alone.max_contact_force, mixed.max_contact_force)


def test_the_keys_are_checked():
    """run_in_coarse_factor without run_in_coarse_s, a coarse part as long as the run-in, a
    coarse step beyond the explicit part's limit, a factor below 1, a negative duration:
    refused, naming the key. run_in_coarse_s = 0 leaves the factor unused."""
    sc, resolved = load_scenario(CASE1, ["numerics.run_in_coarse_s=0.2",
                                         "numerics.run_in_coarse_factor=2"])
    assert sc.coarse_run_in and sc.run_in_dt == 4e-5 and sc.coarse_steps == 5000
    assert sc.first_recorded_step == 5000 + 1250  # 17.8 m coarse, 2.2 m at dt of the 20 m
    assert resolved["numerics"]["run_in_coarse_s"] == 0.2
    for sets, key, words in (
            (["numerics.run_in_coarse_factor=2"], "numerics.run_in_coarse_factor",
             "run_in_coarse_s"),
            (["numerics.run_in_coarse_s=0.23", "numerics.run_in_coarse_factor=2"],
             "numerics.run_in_coarse_s", "not less than run_in_m"),
            (["numerics.run_in_coarse_s=0.2", "numerics.run_in_coarse_factor=5"],
             "numerics.run_in_coarse_factor", "stability limit"),
            (["numerics.run_in_coarse_s=0.2", "numerics.run_in_coarse_factor=0"],
             "numerics.run_in_coarse_factor", ">= 1"),
            (["numerics.run_in_coarse_s=-1"], "numerics.run_in_coarse_s", ">= 0")):
        with pytest.raises(ScenarioError) as err:
            load_scenario(CASE1, sets)
        assert err.value.key == key and words in err.value.message, err.value
    sc, _ = load_scenario(CASE1, ["numerics.run_in_coarse_s=0", "numerics.run_in_coarse_factor=4"])
    assert not sc.coarse_run_in and sc.n_steps == load_scenario(CASE1)[0].n_steps
