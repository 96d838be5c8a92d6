"""Rung 1 of the verification ladder (docs/model.md, "Verification ladder"): the
moving-element solver against the closed-form steady state of a constant load on a damped
Winkler foundation.

A constant 100 kN load (vehicle kind ``"load"``) moves along the Table 3 rail (Timoshenko,
rho_A 60.64 kg/m, EI 6.7557e6 N m^2, kappa 0.4, G A and rho I from E 2.1e11 Pa, nu 0.3,
rho 7850 kg/m^3) on a continuous foundation k_f = 2e8 N/m^2 with 5 % of critical damping,
c_f = 0.05 * 2 sqrt(k_f rho_A) = 1.10e4 N s/m^2. The moving-frame run starts from the static
state and settles to the steady state, which is compared with
``tmem.analytic.winkler.steady_state_deflection`` (Fourier integral, itself verified in
``test_winkler_analytic.py``) at 0.3, 0.6 and 0.9 times the critical speed
``critical_speed(rail, k_f)`` = 1049.5 m/s.

Numerical choices (and why):

* Settling: the foundation damper is mass-proportional on the deflection (c_f / rho_A =
  2 zeta omega_0), so the free deflection waves decay like exp(-zeta omega_0 t), omega_0 = sqrt(k_f / rho_A) = 1816 rad/s,
  zeta omega_0 = 91 /s. ``SETTLE_S`` = 0.15 s of run-in leaves exp(-13.6) = 1e-6 of the start
  transient; at high speed that is a long run in metres (142 m at 0.9 v_cr), so run-in and
  passage are given as times and converted with the speed.
* dt = 2e-5 s: omega_0 dt = 0.036. In the steady state (u constant in the moving frame) the
  Newmark step reduces to K(V) u = f, so dt does not enter the compared solution at all; it only
  has to integrate the transient faithfully.
* Mesh: elements 0.25, 0.2 and 0.1 m (11-27 per 2.7 m wavelength of the critical wave
  number (k_f / EI)^(1/4) = 2.33 /m). The acceptance checks use 0.2 m; the three together give
  the convergence rate. All three meshes have 520 elements with the default 6 m absorbing
  layers at both ends (half-lengths 59, 46, 20 m), so the batch shape, and hence the compiled
  Taichi kernel, is the same for all of them.
* Truncation: at 0.9 v_cr the closed-form steady state has decayed to 2e-4 of its peak 10 m from
  the load and to 4e-8 at 20 m (the shortest half-length used); ``test_truncated_ends`` checks
  both the closed form at the segment ends and the computed profile near them.
"""

from __future__ import annotations

import numpy as np
import pytest

import tmem.simulate as simulate
from tmem.instance import build_instance
from tmem.scenario import scenario_from_dict
from tmem.verify import TABLE3_RAIL
from tmem.analytic.winkler import critical_speed, steady_state_deflection

RAIL = TABLE3_RAIL
K_F = 2.0e8  # [N/m^2]
ZETA = 0.05  # fraction of the critical foundation damping 2 sqrt(k_f rho_A)
C_F = ZETA * 2.0 * np.sqrt(K_F * RAIL["mass_per_length_kg_m"])  # [N s/m^2]
LOAD = 1.0e5  # [N]
DT = 2.0e-5  # [s]
SETTLE_S = 0.15  # [s] run-in (not recorded)
RECORD_S = 0.02  # [s] recorded passage
RECORD_EVERY = 10
FRACTIONS = (0.3, 0.6, 0.9)  # speed / critical speed
HALF_LENGTH = {0.25: 59.0, 0.2: 46.0, 0.1: 20.0}  # element length [m] -> length ahead/behind [m]
H_CHECK = 0.2  # the mesh of the acceptance checks [m]
WINDOW = 5.0  # [m], |r| <= WINDOW: where the steady state has any size (below 1.2 % beyond)


def _scenario(speed: float, h: float):
    data = {
        "name": f"winkler_{speed:.0f}_{h:g}",
        "speed_mps": speed,
        "track": {
            "kind": "winkler",
            "winkler_stiffness_N_m2": K_F,
            "winkler_damping_Ns_m2": C_F,
            "self_weight": False,
            "rail": RAIL,
        },
        "vehicle": {"kind": "load", "static_load_N": LOAD},
        "numerics": {
            "dt_s": DT,
            "element_length_m": h,
            "length_ahead_m": HALF_LENGTH[h],
            "length_behind_m": HALF_LENGTH[h],
            "run_in_m": speed * SETTLE_S,
            "start_m": 0.0,
            "passage_m": speed * RECORD_S,
            "record_every": RECORD_EVERY,
        },
    }
    return scenario_from_dict(data)[0]


@pytest.fixture(scope="module")
def rail():
    return _scenario(100.0, H_CHECK).track.rail


@pytest.fixture(scope="module")
def v_cr(rail):
    return critical_speed(rail, K_F)


@pytest.fixture(scope="module")
def runs(v_cr):
    """For each element length: one batch of the three speeds. Returns
    ``{h: [(scenario, RunResult, r [m] (n_nodes,), y [m] (n_nodes,)), ...]}`` where ``y`` is
    the rail deflection at the nodes ``r`` at the end of the run (engine state)."""
    out = {}
    for h in HALF_LENGTH:
        scs = [_scenario(f * v_cr, h) for f in FRACTIONS]
        res = simulate.run_batch(scs, final_state=True)
        rows = []
        for sc, rr in zip(scs, res):
            r = build_instance(sc).mesh.node_r()
            rows.append((sc, rr, r, rr.final_rail_deflection[0::2].copy()))
        out[h] = rows
    return out


def _case(runs, fraction, h=H_CHECK):
    sc, rr, r, y = runs[h][FRACTIONS.index(fraction)]
    assert not rr.diverged and np.all(np.isfinite(rr.rail_deflection)), (
        f"run diverged at V = {sc.speed:.1f} m/s ({fraction} v_cr): the truncated moving-frame "
        "model of a damped, stable track must stay bounded below the critical speed"
    )
    return sc, rr, r, y


def _under_load_error(sc, rr, rail):
    """Relative error of the settled deflection under the load (last recorded sample)."""
    y0 = steady_state_deflection(rail, K_F, C_F, sc.speed, LOAD, np.array([0.0]))[0]
    return (rr.rail_deflection[-1, 0] - y0) / y0


@pytest.mark.parametrize("fraction", FRACTIONS)
def test_deflection_under_load_matches_closed_form(runs, rail, fraction):
    """The settled rail deflection under a constant moving load equals the closed-form steady
    state of the Timoshenko rail on the damped Winkler foundation within 1 % (the issue's
    requirement; measured about 0.2 % on 0.2 m elements, the O(h^2) mesh error of
    ``test_mesh_convergence_rate``)."""
    sc, rr, _, _ = _case(runs, fraction)
    err = _under_load_error(sc, rr, rail)
    assert abs(err) < 0.01, f"V = {sc.speed:.1f} m/s: deflection under the load off by {err:.3%}"


@pytest.mark.parametrize("fraction", FRACTIONS)
def test_profile_along_beam_matches_closed_form(runs, rail, fraction):
    """The whole settled deflection profile, including the damped wake trailing behind the load
    at high speed, matches the closed form over |r| <= 5 m (where the steady state lives: beyond
    it stays below 1.2 % of the peak at 0.9 v_cr): the largest nodal difference is within 2 % of
    the peak (the issue's requirement) and so is the L2 difference relative to the profile's L2
    norm (measured about 0.2 %)."""
    sc, _, r, y = _case(runs, fraction)
    m = np.abs(r) <= WINDOW + 1e-9
    y_ref = steady_state_deflection(rail, K_F, C_F, sc.speed, LOAD, r[m])
    peak = np.abs(y_ref).max()
    max_err = np.abs(y[m] - y_ref).max() / peak
    l2_err = np.linalg.norm(y[m] - y_ref) / np.linalg.norm(y_ref)
    assert max_err < 0.02, f"V = {sc.speed:.1f} m/s: max profile error {max_err:.3%} of the peak"
    assert l2_err < 0.02, f"V = {sc.speed:.1f} m/s: L2 profile error {l2_err:.3%}"


@pytest.mark.parametrize("fraction", FRACTIONS)
def test_transient_has_died(runs, fraction):
    """After the run-in the moving-frame solution is steady: over the last half of the recorded
    passage the deflection under the load varies by less than 1e-4 of its value (the start
    transient decays like exp(-zeta omega_0 t), 1e-6 after the 0.15 s run-in)."""
    sc, rr, _, _ = _case(runs, fraction)
    d = rr.rail_deflection[:, 0]
    tail = d[len(d) // 2 :]
    spread = np.ptp(tail) / abs(np.mean(tail))
    assert spread < 1e-4, f"V = {sc.speed:.1f} m/s: still varying by {spread:.2e}"


@pytest.mark.parametrize("fraction", FRACTIONS)
def test_truncated_ends(runs, rail, fraction):
    """The truncated segment is long enough: the closed-form steady state is below 1e-9 of its
    peak at both ends of the moving mesh (so clamping the deflection there removes nothing), and
    the computed deflection over the last 2 m at each end is below 1e-4 of the peak (no
    reflected or trapped waves left; 1e-4 is the steadiness level of ``test_transient_has_died``)."""
    sc, _, r, y = _case(runs, fraction)
    ends = np.array([r[0], r[-1]])
    y_ends = steady_state_deflection(rail, K_F, C_F, sc.speed, LOAD, ends, method="residues")
    peak = abs(steady_state_deflection(rail, K_F, C_F, sc.speed, LOAD, np.array([0.0]))[0])
    assert np.abs(y_ends).max() < 1e-9 * peak
    near = (r < r[0] + 2.0) | (r > r[-1] - 2.0)
    worst = np.abs(y[near]).max() / peak
    assert worst < 1e-4, f"V = {sc.speed:.1f} m/s: {worst:.2e} of the peak near the ends"


@pytest.mark.parametrize("fraction", FRACTIONS)
def test_mesh_convergence_rate(runs, rail, fraction):
    """The error of the deflection under the load shrinks like h^2 (element length h = 0.25,
    0.2, 0.1 m): the elements are shear-flexible here (Phi = 12 EI / (kappa G A h^2) = 5-32), so
    the deflection interpolation is close to linear and the consistent foundation and inertia
    terms are second-order accurate. Fitted slope of log|error| against log h within 2 +- 0.2
    (measured 2.0), and the error decreases monotonically."""
    hs = sorted(HALF_LENGTH)
    errs = []
    for h in hs:
        sc, rr, _, _ = _case(runs, fraction, h)
        errs.append(abs(_under_load_error(sc, rr, rail)))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert errs[0] < errs[1] < errs[2], f"errors {errs} do not shrink with the element"
    assert 1.8 < slope < 2.2, f"convergence rate {slope:.2f}, errors {errs} for h = {hs}"
