"""Rung 5 of the verification ladder: convergence in time step, element size and truncated
length, for the quantity the project is about -- the peak wheel-rail contact force over a
hanging sleeper (docs/model.md, "The explicit-implicit step"; docs/model.md, "Verification
ladder").

Case: section 4.2 case 1 (scenarios/paper_4_2_case1.toml): the 10-DOF vehicle (Table 2 as-is,
82.45 kN static wheel load) on the ballasted track (Table 3), one fully hanging sleeper at
x = 0, 320 km/h, smooth rail. The run is shortened to what the void needs (the cross-checks of
tmem.scenario: the void ahead of the segment at the start, crossed by all four wheels while
recording): 10 m run-in from static equilibrium, recording from x = -3 m over 24 m, 8 m of rail
ahead of the front and behind the last wheel. Peak = max over wheels of
``RunResult.max_contact_force`` (every step of the passage).

What is measured (full tables: ``python tools/convergence_study.py``):

* dt: the scheme (Newmark average acceleration for rail and wheels, velocity Verlet for
  sleepers, ballast and car body) is formally second order, and is second order when the rail
  is made shear-stiff. With the Timoshenko rail (kappa = 0.4) it is first order: the pad damper
  sees the rate of the rail point under the pad (Eq. 1c, dw/dt = y_t - V w_r at fixed x), and
  w_r jumps when the pad crosses a node (the element's shear strain is constant per element;
  the in-element compliance term cancels that jump only in statics) and when it passes under
  a wheel (the slope kinks under the wheel's point force), each time in the middle of a step.
  The errors are small: the default dt = 2e-5 s is within 0.01 % of the finest run, the
  Monte Carlo default 4e-5 s within 0.06 %.
* h: the peak is settled to about 0.1 % from 0.5 m down (0.25 m, the default, within 0.04 %
  of 0.05 m); the whole history converges at rate ~0.6 because of the steps above.
* length: 1.5 times the truncated rail changes the peak by < 0.01 %.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper_4_2_case1.toml"
SHORT = dict(run_in_m=10.0, start_m=-3.0, passage_m=24.0, length_ahead_m=8.0,
             length_behind_m=8.0, element_length_m=0.25, dt_s=2e-5)

DTS = (8e-5, 4e-5, 2e-5, 1e-5)  # [s]
DT_REF = 5e-6  # [s], the finest run: reference for the errors
DT_DEFAULT = 2e-5  # [s]
# Element sizes divide the 2.5 m wheelbase and the 18 m bogie spacing (wheels on nodes).
HS = (0.5, 0.25, 0.125, 0.1, 0.05)  # [m]; 0.025 m needs dt <= 1e-5 s (diverges at 2e-5 s)
STIFF_SHEAR = 1e14  # [N], kappa G A -> infinity: the element's slope is continuous


def simulate(stiff_shear: bool = False, **numerics):
    """One run of the shortened case 1 with these numerics overrides (cached: tests share
    runs)."""
    return _simulate(stiff_shear, tuple(sorted({**SHORT, **numerics}.items())))


@cache
def _simulate(stiff_shear: bool, numerics: tuple):
    from tmem.scenario import load_scenario
    from tmem.simulate import run

    overrides = [f"numerics.{k}={v!r}" for k, v in numerics]
    if stiff_shear:
        overrides.append(f"track.rail.shear_rigidity_N={STIFF_SHEAR!r}")
    result = run(load_scenario(SCENARIO, overrides)[0])
    assert not result.diverged, f"diverged: {overrides}"
    return result


def peak(result) -> float:
    """Peak contact force [N] over the passage, max over the wheels."""
    return float(np.max(result.max_contact_force))


def series_difference_rms(fine, coarse) -> float:
    """RMS [N] over the passage of the contact-force difference at the coarse run's steps
    (all of which are steps of the fine run: t = n dt on both)."""
    n_f = np.rint(fine.t / fine.dt).astype(np.int64)
    n_c = np.rint(coarse.t / coarse.dt).astype(np.int64) * int(round(coarse.dt / fine.dt))
    common, i_f, i_c = np.intersect1d(n_f, n_c, return_indices=True)
    assert len(common) > 0.9 * len(n_c)
    e = fine.contact_force[i_f] - coarse.contact_force[i_c]
    return float(np.sqrt(np.mean(e * e)))


def observed_order(x, err) -> float:
    """Slope of log(err) against log(x): the observed convergence rate."""
    return float(np.polyfit(np.log(x), np.log(err), 1)[0])


# ------------------------------------------------------------------------------------ dt


def test_dt_contact_force_series_converges_first_order():
    """Halving dt shrinks the contact-force error over the whole passage (RMS against the
    finest run) at an observed rate of at least 0.6: measured 0.71 (100, 63, 34, 24 N), first
    order, not the scheme's formal second order. Without the pads' in-element inertia it is
    1.0 (98, 57, 23, 13 N), because the pad damper sees the Timoshenko rail's slope jumps at
    nodes and under the wheels in mid-step (module docstring; the shear-stiff test below
    shows rate 2). The inertia adds a first-order part of about 20 N at 1e-5 s (0.025 % of
    the wheel load); its load is the change of the pads' momentum over a step. Not its cause:
    the timing of the momentum's jumps at node crossings (with steps on which every crossing
    falls, the errors are 151, 93, 46 and 26 N), nor the explicit pad force (the all-implicit
    reference has the same part: 81, 37, 25 N at 4e-5 ... 1e-5 s against 70, 24, 13 N
    without). The peak comes closer with it (0.001 % at 4e-5 s against 0.063 % without; the
    test below)."""
    ref = simulate(dt_s=DT_REF)
    err = np.array([series_difference_rms(ref, simulate(dt_s=dt)) for dt in DTS])
    rate = observed_order(DTS, err)
    print("\ndt [s] / contact-force RMS error [N]:", dict(zip(DTS, err.round(3))),
          f"observed order {rate:.2f}")
    assert rate > 0.6, (err, rate)
    assert np.all(np.diff(err) < 0), err  # every halving helps
    assert err[-1] < 1e-3 * 82.45e3  # at 1e-5 s, below 0.1 % of the static wheel load


def test_dt_peak_converges_and_default_is_within_half_percent():
    """The peak contact force at dt = 8e-5 ... 1e-5 s is within 0.2 % of the finest run
    (5e-6 s), and from 4e-5 s (the Monte Carlo default) down within 0.1 % (measured errors
    63, 2, 10, 5 N: 0.057 %, 0.001 %, 0.009 %, 0.004 %; without the pads' in-element inertia
    0.125 %, 0.063 %, 0.016 %, 0.006 %); the finest step is closer to it than
    the coarsest; and the default dt = 2e-5 s is within 0.5 % of the Richardson extrapolation
    from 1e-5 and 5e-6 s with the measured (first) order. The peak error is not monotone in
    dt at the 0.02 % level, so its own log-log slope is reported but not asserted; the series
    test above carries the rate."""
    p_ref = peak(simulate(dt_s=DT_REF))
    peaks = np.array([peak(simulate(dt_s=dt)) for dt in DTS])
    err = np.abs(peaks - p_ref)
    rate = observed_order(DTS, err)
    p_fine = peak(simulate(dt_s=1e-5))
    extrapolated = p_ref + (p_ref - p_fine) / (2.0 ** 1 - 1.0)  # order 1
    default = peak(simulate(dt_s=DT_DEFAULT))
    print("\ndt [s] / peak [N]:", dict(zip(DTS + (DT_REF,), np.append(peaks, p_ref).round(3))),
          f"peak-error slope {rate:.2f}, extrapolated {extrapolated:.3f} N")
    assert np.all(err < 2e-3 * p_ref), err
    assert np.all(err[1:] < 1e-3 * p_ref), err
    assert err[-1] < err[0], err
    assert abs(default - extrapolated) < 5e-3 * extrapolated, (default, extrapolated)


def test_dt_second_order_when_the_rail_slope_is_continuous():
    """With kappa G A -> infinity (the element becomes the Hermite cubic, slope continuous
    across nodes and under the wheels) the same case converges at second order in dt: the
    successive differences of the contact-force series shrink at an observed rate > 1.5
    (measured 2.2). So the integrator has its formal order, and the first order above comes
    from the slope jumps of the Timoshenko rail, not from the explicit-implicit split. The
    peak's successive differences (2.5, 0.9, 0.3 N on 104.8 kN) shrink at rate > 1.2
    (measured 1.5: at the 1e-6 level the peak also feels in which step a sleeper lands on
    the wheel's node)."""
    runs = [simulate(stiff_shear=True, dt_s=dt) for dt in DTS]
    peaks = np.array([peak(r) for r in runs])
    d_peak = np.abs(np.diff(peaks))
    d_series = np.array([series_difference_rms(runs[k + 1], runs[k]) for k in range(len(DTS) - 1)])
    rate_peak = observed_order(DTS[:-1], d_peak)
    rate_series = observed_order(DTS[:-1], d_series)
    print("\nshear-stiff dt [s] / peak [N]:", dict(zip(DTS, peaks.round(3))),
          f"observed order: peak {rate_peak:.2f}, series {rate_series:.2f}")
    assert rate_peak > 1.2, (d_peak, rate_peak)
    assert rate_series > 1.5, (d_series, rate_series)


# ------------------------------------------------------------------------------------ h


def test_element_size_peak_settles_within_a_fraction_of_a_percent():
    """The peak contact force is mesh-converged at the default h = 0.25 m: from 0.5 m down to
    0.05 m every mesh gives it within 0.2 % of the finest (measured: 111.37, 111.29, 111.35,
    111.25, 111.24 kN at 0.5, 0.25, 0.125, 0.1, 0.05 m, at most 0.11 % apart), and the
    default within 0.1 % (measured 0.04 %). The peak sits where a sleeper passes under the
    front wheel (x = 0.6 m), at the top of the step described below, so its residual mesh
    error is not monotone in h; the fitted order of |peak - finest| is printed (1.2), not
    asserted.
    (Before the pad damper saw the rate of the in-element compliance term the default mesh
    was 1.1 % low and h <= 0.125 m scattered by +-0.4 %.)"""
    peaks = np.array([peak(simulate(element_length_m=h)) for h in HS])
    p_fine = peaks[-1]
    dev = np.abs(peaks[:-1] - p_fine)
    print("\nh [m] / peak [N]:", dict(zip(HS, peaks.round(3))),
          f"order of |peak - finest| {observed_order(HS[:-1], dev):.2f}")
    assert np.all(dev < 2e-3 * p_fine), dev / p_fine
    assert abs(peaks[HS.index(0.25)] - p_fine) < 1e-3 * p_fine


def test_element_size_series_error_shrinks():
    """The contact-force history converges in h: its RMS difference from the finest mesh
    (0.05 m) shrinks with every refinement 0.5 -> 0.25 -> 0.125 -> 0.1 m, at an observed rate
    above 0.3 (measured 270, 191, 152, 97 N: rate 0.56). Not the element's second order: the
    force has a step each time a sleeper passes under a wheel (the Timoshenko rail's slope
    kinks under the wheel's point force, and the pad damper sees the slope, Eq. 1c), and a
    step resolved on a grid converges like h^(1/2) in RMS."""
    ref = simulate(element_length_m=HS[-1])
    err = np.array([series_difference_rms(ref, simulate(element_length_m=h)) for h in HS[:-1]])
    rate = observed_order(HS[:-1], err)
    print("\nh [m] / contact-force RMS difference from h = 0.05 m [N]:",
          dict(zip(HS, err.round(2))), f"observed order {rate:.2f}")
    assert np.all(np.diff(err) < 0), err
    assert rate > 0.3, (err, rate)


# ------------------------------------------------------------------------------------ length


def test_truncated_length_does_not_change_the_peak():
    """Making the truncated rail 1.5 times longer ahead of the front wheel and behind the
    last (8 m -> 12 m each) changes the peak contact force by less than 0.5 % (measured
    < 0.01 %): the segment ends are far enough from the wheels to act as the infinite rail."""
    base = peak(simulate())
    longer = peak(simulate(length_ahead_m=12.0, length_behind_m=12.0))
    print(f"\nlength 8 m: {base:.3f} N, 12 m: {longer:.3f} N")
    assert abs(longer - base) < 5e-3 * base, (base, longer)
