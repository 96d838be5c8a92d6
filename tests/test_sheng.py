"""Rung 3 of the verification ladder (docs/model.md, "Verification ladder"): the source
paper's section 4.1 case (after Sheng et al.), scenarios/sheng_4_1.toml: one 1350 kg wheel at 80 m/s on a Timoshenko
rail (Table 1) over pads, sleepers and springs to ground, linear contact k_H = 1.4e9 N/m,
sine roughness 10 um / 0.04 m (2000 Hz), 100 kN static load, damping 5e4 N s/m in pad and
support (our choices, stated in the scenario file).

The paper compares its MEM result with Sheng et al.'s curve without giving numbers. Here it is
checked (a) for a steady state that repeats from bay to bay and (b) against an *independent*
computation of the same physics by a different method: tests/fixed_frame_track.py, a fixed
mesh of a long finite rail with the wheel running through its elements (shape-function
interpolation of the contact point plus the exact in-element static compliance), all DOFs by
implicit Newmark with the contact closed exactly each step. That model is first checked on
its own: exact in statics, converging under mesh and time-step refinement.

"Dynamic amplitude" A: half the peak-to-peak contact force over a bay (18.5 kN here).
Differences are the largest pointwise difference over the bay, sample by sample (both models
step the same positions, 1000 steps per bay).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fixed_frame_track import (build_track, clamped_compliance, element_shape, run_fixed_frame,
                               static_deflection)
from tmem.analytic.exact_static import static_solution, timoshenko_beam_stiffness
from tmem.scenario import load_scenario
from tmem.verify import bay_to_bay

SHENG = Path(__file__).resolve().parent.parent / "scenarios" / "sheng_4_1.toml"
BAY = 0.6  # [m]
LAST_BAY = (5.4, 6.0)  # [m], the last recorded bay (between sleepers 9 and 10)
FF_RUN_IN = 18.0  # [m] before the compared bay: the fixed-frame start transient is then < 0.2 % A


@pytest.fixture(scope="module")
def sheng():
    sc, _ = load_scenario(SHENG)
    return sc


@pytest.fixture(scope="module")
def tmem_run(sheng):
    """tmem on the scenario file's own numerics (0.015 m elements, 18 m run-in, ten bays)."""
    from tmem.simulate import run_batch

    (r,) = run_batch([sheng])
    assert not r.diverged
    return r.position, r.contact_force[:, 0]


def _last_bay(x, f):
    m = (x >= LAST_BAY[0] - 1e-9) & (x <= LAST_BAY[1] + 1e-9)
    return x[m], f[m]


@pytest.fixture(scope="module")
def fixed_frame(sheng):
    """The fixed-frame reference over the last bay: {(elements per bay, dt): force (1001,)}
    on the 7.5e-6 s grid. 8, 16 and 32 elements per bay at the scenario's dt, 16 at dt/2."""
    dt = sheng.numerics.dt
    out = {}
    for npb, step in ((8, dt), (16, dt), (32, dt), (16, dt / 2)):
        r = run_fixed_frame(sheng, npb, step, start=LAST_BAY[0], run_in=FF_RUN_IN, passage=BAY)
        assert r.min_force > 0.0  # the wheel keeps contact: the linear law holds throughout
        out[(npb, step)] = r.contact_force[:: int(round(dt / step))]
        x = r.position[:: int(round(dt / step))]
    return x, out


# --- the independent model on its own --------------------------------------------------------


def test_fixed_frame_element_is_the_exact_static_element(sheng):
    """The shape functions built in fixed_frame_track reproduce the exact static (Przemieniecki)
    stiffness by Galerkin integration, int EI Npsi' Npsi'^T + kappa_GA (Ny' - Npsi)(..)^T
    (derivatives by central differences: 1e-8 relative), and interpolate their own nodal values."""
    rail, h = sheng.track.rail, 0.15
    gx, gw = np.polynomial.legendre.leggauss(8)
    xi, w = 0.5 * (gx + 1.0), 0.5 * h * gw
    d = 1e-6
    ny, npsi = element_shape(xi, h, rail.EI, rail.kappa_GA)
    (ny_p, np_p), (ny_m, np_m) = (element_shape(xi + s, h, rail.EI, rail.kappa_GA) for s in (d, -d))
    dny, dnp = (ny_p - ny_m) / (2 * d * h), (np_p - np_m) / (2 * d * h)
    K = (rail.EI * np.einsum("q,qi,qj->ij", w, dnp, dnp)
         + rail.kappa_GA * np.einsum("q,qi,qj->ij", w, dny - npsi, dny - npsi))
    K_exact = timoshenko_beam_stiffness(rail.EI, rail.kappa_GA, h)
    assert np.abs(K - K_exact).max() < 1e-8 * np.abs(K_exact).max()
    ends_y, ends_psi = element_shape(np.array([0.0, 1.0]), h, rail.EI, rail.kappa_GA)
    assert np.allclose(ends_y, [[1, 0, 0, 0], [0, 0, 1, 0]], atol=1e-12)
    assert np.allclose(ends_psi, [[0, 1, 0, 0], [0, 0, 0, 1]], atol=1e-12)


@pytest.mark.parametrize("n_per_bay", [2, 4, 8])
def test_fixed_frame_statics_are_exact_with_the_in_element_compliance(sheng, n_per_bay):
    """A static load anywhere inside an element: interpolated deflection plus the clamped
    element's local compliance g(xi) equals the exact discretely supported solution
    (tmem.analytic.exact_static, a node at the load) to 1e-12; without g the rail is too stiff by
    more than 0.5 % (0.6-3 %: the shear kink the cubic shape functions miss; docs/model.md,
    "Point forces inside elements"). Nodes (0, 0.3 m on the coarser meshes) are exact either way."""
    trk = build_track(sheng, n_per_bay, -36.0, 36.0)
    exact = {x: static_solution(sheng.track, 1e5, x)["y_load"] for x in (0.0, 0.17, 0.3, 0.41)}
    for x, y in exact.items():
        assert static_deflection(trk, 1e5, x) == pytest.approx(y, rel=1e-12)
    assert static_deflection(trk, 1e5, 0.17, correction=False) < (1 - 5e-3) * exact[0.17]
    rail = sheng.track.rail
    ends = clamped_compliance(np.array([0.0, 1.0]), trk.h, rail.EI, rail.kappa_GA)
    assert ends.tolist() == [0.0, 0.0]


def test_fixed_frame_converges_in_mesh_and_time_step(fixed_frame):
    """Halving the element (8 -> 16 -> 32 per bay) more than halves the change of the bay's
    contact force (measured 931 N then 274 N: order 1.8), the last change is below 2 % of the
    dynamic amplitude (measured 1.5 %), and halving dt at 16 per bay changes it by less than
    1 % (measured 0.45 %). So 32 per bay is a reference good to about 1 % of A."""
    _, f = fixed_frame
    dt = min(k[1] for k in f) * 2
    ref = f[(32, dt)]
    amp = 0.5 * (ref.max() - ref.min())
    d_coarse = np.abs(f[(8, dt)] - f[(16, dt)]).max()
    d_fine = np.abs(f[(16, dt)] - f[(32, dt)]).max()
    d_dt = np.abs(f[(16, dt)] - f[(16, dt / 2)]).max()
    assert d_fine < 0.5 * d_coarse, (d_coarse, d_fine)
    assert d_fine < 0.02 * amp, d_fine / amp
    assert d_dt < 0.01 * amp, d_dt / amp
    assert 15e3 < amp < 22e3  # the 2000 Hz roughness response, well above the differences


# --- tmem ---------------------------------------------------------------------------------


def test_steady_state_repeats_bay_to_bay(tmem_run):
    """After the 18 m run-in the contact force repeats from bay to bay (the track and the
    roughness, 15 wavelengths per bay, are both periodic with the bay): consecutive bays
    differ by less than 0.5 % of the dynamic amplitude anywhere (measured 0.16-0.39 %), over ten
    bays, and the force stays well in contact (above 75 kN)."""
    x, f = tmem_run
    bays, diffs, amp = bay_to_bay(x, f, BAY)
    assert len(bays) == 10
    assert diffs.max() < 0.005 * amp, diffs / amp
    assert f.min() > 75e3
    assert 15e3 < amp < 22e3


def test_bay_agrees_with_fixed_frame_reference(tmem_run, fixed_frame):
    """tmem's contact force over the last bay equals the fixed-frame reference (32 elements
    per bay) within 2 % of the dynamic amplitude at every sample (measured 1.5 %, about the
    reference's own remaining mesh error); its peak and trough agree within 0.5 % of A
    (measured 23 N and 29 N, 0.1-0.2 %)."""
    x, f = _last_bay(*tmem_run)
    xr, fr = fixed_frame
    ref = fr[(32, min(k[1] for k in fr) * 2)]
    assert np.allclose(x, xr, rtol=0.0, atol=1e-9)
    amp = 0.5 * (ref.max() - ref.min())
    err = np.abs(f - ref).max()
    assert err < 0.02 * amp, f"{err:.0f} N = {err / amp:.2%} of the amplitude {amp:.0f} N"
    assert abs(f.max() - ref.max()) < 0.005 * amp
    assert abs(f.min() - ref.min()) < 0.005 * amp
