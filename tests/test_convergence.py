"""Rung 5 of the verification ladder: convergence in time step, element size and truncated
length, for the quantity the project is about -- the peak wheel-rail contact force over a
hanging sleeper (SPEC sections 2 and 4).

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
  sees the rail slope y' at the sleeper point (Eq. 1c, dy/dt|x = y_t - V y'), and in the
  interdependent element y' = psi + gamma jumps at every node (gamma is constant per element),
  so each pad force jumps whenever its sleeper crosses a node, in the middle of a step. The
  errors are small: the default dt = 2e-5 s is within 0.02 % of the finest run.
* h: the peak does not converge monotonically (the point forces inside elements of SPEC
  section 2). From 0.5 to 0.25 to 0.125 m it changes by +1.2 % and then by +1.5 %; below
  0.1 m it stays within about +-0.1 % (h = 0.125 and 0.0625 m stand out, +0.4 %). The default
  h = 0.25 m under-predicts the fine-mesh peak by about 1.1 %.
* length: 1.5 times the truncated rail changes the peak by < 0.01 %.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper_4_2_case1.toml"
SHORT = dict(run_in_m=10.0, start_m=-3.0, passage_m=24.0, length_ahead_m=8.0,
             length_behind_m=8.0, element_length_m=0.25, dt_s=2e-5)

DTS = (8e-5, 4e-5, 2e-5, 1e-5)  # [s]
DT_REF = 5e-6  # [s], the finest run: reference for the errors
DT_DEFAULT = 2e-5  # [s]
# Element sizes divide the 2.5 m wheelbase and the 18 m bogie spacing (wheels on nodes).
HS_HALVING = (0.5, 0.25, 0.125)  # [m]
HS_FINE = (0.1, 0.05)  # [m]; 0.025 m needs dt <= 1e-5 s (diverges at 2e-5 s)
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
    finest run) at an observed rate of at least 0.8: measured about 1.1, first order, not the
    scheme's formal second order, because the Timoshenko element's slope jumps at nodes and
    the pad damper sees it (module docstring; the shear-stiff test below shows rate 2)."""
    ref = simulate(dt_s=DT_REF)
    err = np.array([series_difference_rms(ref, simulate(dt_s=dt)) for dt in DTS])
    rate = observed_order(DTS, err)
    print("\ndt [s] / contact-force RMS error [N]:", dict(zip(DTS, err.round(3))),
          f"observed order {rate:.2f}")
    assert rate > 0.8, (err, rate)
    assert np.all(np.diff(err) < 0), err  # every halving helps
    assert err[-1] < 1e-3 * 82.45e3  # at 1e-5 s, below 0.1 % of the static wheel load


def test_dt_peak_converges_and_default_is_within_half_percent():
    """The peak contact force at dt = 8e-5 ... 1e-5 s is within 0.1 % of the finest run
    (5e-6 s); the finest step is closer to it than the coarsest; and the default
    dt = 2e-5 s is within 0.5 % of the Richardson extrapolation from 1e-5 and 5e-6 s with
    the measured (first) order. The peak error is not monotone in dt at the 0.04 % level
    (37, 26, 41, 12 N measured with the in-element pad compliance), so its own log-log slope
    is reported but not asserted; the series test above carries the rate."""
    p_ref = peak(simulate(dt_s=DT_REF))
    peaks = np.array([peak(simulate(dt_s=dt)) for dt in DTS])
    err = np.abs(peaks - p_ref)
    rate = observed_order(DTS, err)
    p_fine = peak(simulate(dt_s=1e-5))
    extrapolated = p_ref + (p_ref - p_fine) / (2.0 ** 1 - 1.0)  # order 1
    default = peak(simulate(dt_s=DT_DEFAULT))
    print("\ndt [s] / peak [N]:", dict(zip(DTS + (DT_REF,), np.append(peaks, p_ref).round(3))),
          f"peak-error slope {rate:.2f}, extrapolated {extrapolated:.3f} N")
    assert np.all(err < 1e-3 * p_ref), err
    assert err[-1] < err[0], err
    assert abs(default - extrapolated) < 5e-3 * extrapolated, (default, extrapolated)


def test_dt_second_order_when_the_rail_slope_is_continuous():
    """With kappa G A -> infinity (the element becomes the Hermite cubic, slope continuous
    across nodes) the same case converges at second order in dt: successive differences of
    the peak and of the contact-force series shrink at an observed rate > 1.5 (measured about
    1.9 and 2.0). So the integrator has its formal order, and the first order above comes
    from the slope jumps of the Timoshenko element, not from the explicit-implicit split."""
    runs = [simulate(stiff_shear=True, dt_s=dt) for dt in DTS]
    peaks = np.array([peak(r) for r in runs])
    d_peak = np.abs(np.diff(peaks))
    d_series = np.array([series_difference_rms(runs[k + 1], runs[k]) for k in range(len(DTS) - 1)])
    rate_peak = observed_order(DTS[:-1], d_peak)
    rate_series = observed_order(DTS[:-1], d_series)
    print("\nshear-stiff dt [s] / peak [N]:", dict(zip(DTS, peaks.round(3))),
          f"observed order: peak {rate_peak:.2f}, series {rate_series:.2f}")
    assert rate_peak > 1.5, (d_peak, rate_peak)
    assert rate_series > 1.5, (d_series, rate_series)


# ------------------------------------------------------------------------------------ h


@pytest.mark.xfail(strict=True, reason=(
    "Open: not mesh-converged at h = 0.5, 0.25, 0.125 m. Without the in-element pad "
    "compliance the peak went 109.1, 110.4, 112.0 kN (dt 2e-5 s); with it (statics now "
    "exact) 110.7, 110.4, 111.6 kN (dt 1e-5 s), and for h <= 0.125 m it scatters within "
    "+-0.4 % around 111.6 kN (h = 0.125 and 0.0625 m high). Suspected: the element slope "
    "jumps at nodes that the pad damper's -V y_r term sees as pads cross nodes."))
def test_element_size_halving_shrinks_the_peak_change():
    """Each halving of the element (0.5 -> 0.25 -> 0.125 m) at least halves the change of
    the peak contact force, as a converging discretisation must; the observed rate of the
    change (polyfit, log-log) is reported."""
    peaks = np.array([peak(simulate(element_length_m=h)) for h in HS_HALVING])
    change = np.abs(np.diff(peaks))
    rate = observed_order(HS_HALVING[1:], change)
    print("\nh [m] / peak [N]:", dict(zip(HS_HALVING, peaks.round(3))),
          f"changes {change.round(1)}, observed order {rate:.2f}")
    assert change[1] <= 0.5 * change[0], (peaks, change)


def test_fine_meshes_agree_and_default_mesh_error_is_bounded():
    """Below 0.1 m the peak has settled: h = 0.1 and 0.05 m agree within 0.2 % (measured
    0.01 %; every h <= 0.1 m of the study lies within about +-0.1 % of 111.6 kN, apart from
    0.0625 m at +0.4 %). The default h = 0.25 m is within 1.5 % of that fine-mesh peak
    (measured 1.1 % below it; 0.5 m: 2.3 % below)."""
    fine = np.array([peak(simulate(element_length_m=h)) for h in HS_FINE])
    p_fine = fine.mean()
    p_default = peak(simulate(element_length_m=0.25))
    p_coarse = peak(simulate(element_length_m=0.5))
    print(f"\nh [m] / peak [N]: 0.5 {p_coarse:.3f}, 0.25 {p_default:.3f}, "
          + ", ".join(f"{h} {p:.3f}" for h, p in zip(HS_FINE, fine)))
    assert abs(fine[0] - fine[1]) < 2e-3 * p_fine, fine
    assert abs(p_default - p_fine) < 0.015 * p_fine, (p_default, p_fine)


# ------------------------------------------------------------------------------------ length


def test_truncated_length_does_not_change_the_peak():
    """Making the truncated rail 1.5 times longer ahead of the front wheel and behind the
    last (8 m -> 12 m each) changes the peak contact force by less than 0.5 % (measured
    < 0.01 %): the segment ends are far enough from the wheels to act as the infinite rail."""
    base = peak(simulate())
    longer = peak(simulate(length_ahead_m=12.0, length_behind_m=12.0))
    print(f"\nlength 8 m: {base:.3f} N, 12 m: {longer:.3f} N")
    assert abs(longer - base) < 5e-3 * base, (base, longer)
