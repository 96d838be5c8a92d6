"""The absorbing ends of the moving segment: the answer must not depend on where the rail is cut.

The truncated segment stands for an infinite track. Beyond ``length_ahead_m`` and
``length_behind_m`` it carries absorbing layers (``numerics.absorbing_length_m``, default 6 m,
damping rate rising as the cube of the depth to ``numerics.absorbing_rate_per_s``, default
15000 /s, at the clamped ends; tmem.rail). Each test states the physical fact it checks:

* the lightly damped and the undamped section 4.1 track (Sheng et al.'s case with the printed
  G A = 6.2289e9 N): the steady 2 kHz contact-force amplitude over a bay does not depend on the
  segment half-length (4.5, 9, 18 m), and agrees pointwise with an independent fixed-frame
  model of a long rail with absorbing zones (tests/fixed_frame_track.py);
* a constant load on the undamped and on the lightly damped Winkler beam: the deflection along
  the whole segment between the layers is the closed-form steady state, for two segment
  lengths;
* a wave packet leaving the segment: what comes back into the loaded zone is below 1 % of the
  energy that left;
* the heavily damped section 4.2 cases do not depend on the half-length (7.5 m vs 15 m).

"2 kHz amplitude": half the peak-to-peak contact force over each roughness wavelength (0.04 m),
averaged over the bay. "2 kHz part": the force minus its running mean over one roughness
wavelength. The lightly damped and undamped tracks keep the start's low-frequency bounce of
the wheel on the track (about 40 Hz, below the track's cut-on frequency, so it cannot radiate
and dies only by the track's own damping, or never): it depends on how each model starts, not
on the ends, so the pointwise comparison is of the 2 kHz part (the raw forces are printed).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import solve_banded

from fixed_frame_track import run_fixed_frame
from tmem import rail as rl
from tmem.model import Rail
from tmem.scenario import load_scenario, scenario_from_dict
from tmem.simulate import run, run_batch
from tmem.verify import TABLE3_RAIL
from tmem.analytic.winkler import critical_speed, steady_state_deflection

ROOT = Path(__file__).resolve().parent.parent
SHENG = ROOT / "scenarios" / "sheng_4_1.toml"
# pad and support loss factors 0.15 and 1.0 turned into viscous damping at 2 kHz (a realistic
# rail pad at the roughness frequency), on the printed shear rigidity
LIGHT = ["track.rail.shear_rigidity_N=6.2289e9", "track.pad_damping_Ns_m=4178",
         "track.ballast_damping_Ns_m=3979"]
UNDAMPED = ["track.rail.shear_rigidity_N=6.2289e9", "track.pad_damping_Ns_m=0",
            "track.ballast_damping_Ns_m=0"]
DAMPING = {"light": LIGHT, "undamped": UNDAMPED}
HALF_LENGTHS = (4.5, 9.0, 18.0)  # [m], ahead = behind
BAY = (5.4, 6.0)  # [m], the compared bay (sleepers 9-10), after 18 m of run-in
WAVELENGTH = 0.04  # [m], roughness


def amplitude_2khz(force: np.ndarray, n_per_wavelength: int) -> float:
    """Half the peak-to-peak over each whole roughness wavelength, averaged [N]."""
    k = (len(force) - 1) // n_per_wavelength
    w = force[: k * n_per_wavelength].reshape(k, n_per_wavelength)
    return float(0.5 * np.ptp(w, axis=1).mean())


def part_2khz(force: np.ndarray, n_per_wavelength: int) -> np.ndarray:
    """The force minus its running mean over one wavelength (trapezoidal window), valid
    samples only (half a wavelength cut at each end)."""
    n = n_per_wavelength
    kern = np.ones(n + 1)
    kern[[0, -1]] = 0.5
    mean = np.convolve(force, kern / n, mode="same")
    return (force - mean)[n // 2 : -(n // 2)]


@cache
def sheng_runs() -> dict:
    """{(damping, half-length): (x [m], contact force [N]) over BAY}: one batch."""
    keys, scs = [], []
    for name, over in DAMPING.items():
        for H in HALF_LENGTHS:
            keys.append((name, H))
            scs.append(load_scenario(SHENG, over + [
                f"numerics.length_ahead_m={H}", f"numerics.length_behind_m={H}",
                f"numerics.start_m={BAY[0]}", f"numerics.passage_m={BAY[1] - BAY[0]}"])[0])
    out = {}
    for k, r in zip(keys, run_batch(scs)):
        assert not r.diverged
        out[k] = (r.position, r.contact_force[:, 0])
    return out


@cache
def fixed_frame(name: str):
    """The independent fixed-frame model: 16 elements per bay (within 0.1 % of the amplitude
    of 32 per bay), rail 4 m beyond the run plus 8 m absorbing zones at both ends, roughness
    faded in over the first 4 m of the 18 m run-in."""
    sc, _ = load_scenario(SHENG, DAMPING[name])
    r = run_fixed_frame(sc, 16, sc.numerics.dt, start=BAY[0], run_in=18.0,
                        passage=BAY[1] - BAY[0], margin=4.0, layer_length=8.0,
                        layer_rate=15000.0, roughness_ramp=4.0)
    return r.position, r.contact_force


@pytest.mark.slow
@pytest.mark.parametrize("name", list(DAMPING))
def test_sheng_2khz_amplitude_does_not_depend_on_the_segment_length(name):
    """Lightly damped and undamped track: the steady 2 kHz amplitude over the bay changes by
    less than 1 % between half-lengths 4.5, 9 and 18 m (measured 0.07 % light, 0.10 %
    undamped; without the layers it was 17.5 / 11.9 / 19.5 kN light), and pointwise the 2 kHz
    part differs by less than 1 % of the amplitude (the raw force, after 36 m of run-in: 0.4 %
    light, 1.4 % undamped)."""
    runs = sheng_runs()
    x = runs[(name, 18.0)][0]
    n = int(round(WAVELENGTH / (x[1] - x[0])))
    amps = {H: amplitude_2khz(runs[(name, H)][1], n) for H in HALF_LENGTHS}
    print(f"\n{name}: 2 kHz amplitude " + ", ".join(f"{H:g} m: {a / 1e3:.3f} kN"
                                                   for H, a in amps.items()))
    ref = amps[18.0]
    assert 12e3 < ref < 25e3  # the roughness response, far above every difference
    assert (max(amps.values()) - min(amps.values())) < 0.01 * ref, amps
    p18 = part_2khz(runs[(name, 18.0)][1], n)
    for H in HALF_LENGTHS[:-1]:
        d = np.abs(part_2khz(runs[(name, H)][1], n) - p18).max()
        assert d < 0.01 * ref, f"{H} m: 2 kHz part off by {d / ref:.2%} of the amplitude"


@pytest.mark.slow
@pytest.mark.parametrize("name", list(DAMPING))
def test_sheng_agrees_with_the_fixed_frame_infinite_track(name):
    """The same bay against the fixed-frame model of a long rail with absorbing zones: the 2 kHz
    amplitudes agree within 1 % (measured 0.06 %) and the 2 kHz parts within 2 % of the
    amplitude at every sample, for every half-length (measured 0.2-0.6 %)."""
    xf, ff = fixed_frame(name)
    n = int(round(WAVELENGTH / (xf[1] - xf[0])))
    amp = amplitude_2khz(ff, n)
    pf = part_2khz(ff, n)
    for H in HALF_LENGTHS:
        x, f = sheng_runs()[(name, H)]
        assert np.allclose(x, xf, rtol=0.0, atol=1e-9)
        worst = np.abs(part_2khz(f, n) - pf).max()
        raw = np.abs(f - ff).max()
        print(f"\n{name} {H:g} m: amplitude {amplitude_2khz(f, n) / 1e3:.3f} kN (fixed frame "
              f"{amp / 1e3:.3f} kN); worst 2 kHz point {worst / amp:.2%}, raw {raw / amp:.2%} "
              "of the amplitude")
        assert abs(amplitude_2khz(f, n) - amp) < 0.01 * amp
        assert worst < 0.02 * amp, f"{H} m: {worst / amp:.2%} of the amplitude"


# --- a constant load on a Winkler beam ------------------------------------------------------

K_F = 2.0e8  # [N/m^2]
LOAD = 1.0e5  # [N]
H_W = 0.2  # [m]


def _winkler(speed: float, c_f: float, half: float):
    data = {
        "name": "winkler_ends", "speed_mps": speed,
        "track": {"kind": "winkler", "winkler_stiffness_N_m2": K_F,
                  "winkler_damping_Ns_m2": c_f, "self_weight": False, "rail": TABLE3_RAIL},
        "vehicle": {"kind": "load", "static_load_N": LOAD},
        "numerics": {"dt_s": 2e-5, "element_length_m": H_W, "length_ahead_m": half,
                     "length_behind_m": half, "run_in_m": 0.15 * speed, "start_m": 0.0,
                     "passage_m": 0.01 * speed, "record_every": 25},
    }
    return scenario_from_dict(data)[0]


@pytest.mark.parametrize("zeta, fractions", [(0.0, (0.3,)), (0.01, (0.3, 0.6))])
def test_winkler_profile_is_the_infinite_beam_steady_state(zeta, fractions):
    """A constant load on the undamped (zeta = 0) and on the lightly damped (1 % of critical
    foundation damping) Winkler beam, half-lengths 8 and 16 m: after 0.15 s of run-in the
    deflection at every node between the layers equals the closed-form steady state within 1 %
    of the peak (measured 0.5-0.6 % undamped at 0.3 v_cr, 0.2-0.3 % damped at 0.3 and 0.6 v_cr).

    Not at 0.6 v_cr undamped: there the abrupt start (static shape, then speed) sends out wave
    groups whose speed along the track is close to the load's, so in the moving frame they
    drift away from it at a few tens of m/s and disperse only slowly; 0.15-0.3 s after the
    start they still sit 10 m either side of the load at 3 % of the peak, with the same shape
    for 6 m and 12 m layers and for half-lengths 8, 16 and 40 m: a transient of the undamped
    infinite beam, not a reflection."""
    sc0 = _winkler(100.0, 0.0, 8.0)
    rail = sc0.track.rail
    c_f = zeta * 2.0 * np.sqrt(K_F * rail.rho_A)
    v_cr = critical_speed(rail, K_F)
    for frac in fractions:
        for half in (8.0, 16.0):
            sc = _winkler(frac * v_cr, c_f, half)
            r = run(sc, frame_every=1)
            assert not r.diverged
            fr = r.frames
            y, node_r = fr.rail_deflection[-1], fr.node_r
            m = np.abs(node_r) <= half + 1e-9
            ref = steady_state_deflection(rail, K_F, c_f, sc.speed, LOAD, node_r[m],
                                          method="residues")
            err = np.abs(y[m] - ref).max() / np.abs(ref).max()
            print(f"\nzeta {zeta}, {frac} v_cr, half-length {half} m: {err:.3%} of the peak")
            assert err < 0.01, (zeta, frac, half, err)


def _newmark_packet(rail: Rail, half: float, layer: float, speed: float, dt: float,
                    n_steps: int, h: float = 0.1):
    """The bare moving-frame rail on an undamped Winkler foundation, released from rest with a
    Gaussian velocity pulse (sigma 0.1 m) at r = 0: rail DOFs (n_steps + 1, n_dof), velocities,
    and the mesh. Newmark average acceleration on tmem's band matrices (tmem.rail), dense
    banded solves (scipy)."""
    mesh = rl.make_mesh(h, np.zeros(1), half, half, layer, 15000.0 if layer else 0.0)
    b = rl.rail_bands(rail, mesh)
    C, K, M = b.damping(speed), b.stiffness(speed, K_F), b.M
    a0, a1 = 4.0 / dt**2, 2.0 / dt
    fixed = list(mesh.fixed_dofs)
    keff = rl.apply_fixed(K + a0 * M + a1 * C, mesh.fixed_dofs)
    ab = np.zeros((7, mesh.n_dof))  # scipy's (l + u + 1, n) banded layout
    for j in range(7):
        off = j - 3
        p = np.arange(max(0, -off), min(mesh.n_dof, mesh.n_dof - off))
        ab[3 - off, p + off] = keff[p, j]
    u = np.zeros(mesh.n_dof)
    v = np.zeros(mesh.n_dof)
    v[0::2] = np.exp(-0.5 * (mesh.node_r() / 0.1) ** 2)
    v[fixed] = 0.0
    f = -rl.band_matvec(C, v)  # M a = -C v - K u, u = 0
    f[fixed] = 0.0
    a = rl.band_solve(rl.band_lu(rl.apply_fixed(M, mesh.fixed_dofs)), f)
    us, vs = [u.copy()], [v.copy()]
    for _ in range(n_steps):
        rhs = rl.band_matvec(M, a0 * u + 4.0 / dt * v + a) + rl.band_matvec(C, a1 * u + v)
        rhs[fixed] = 0.0
        un = solve_banded((3, 3), ab, rhs)
        an = a0 * (un - u) - 4.0 / dt * v - a
        v = v + 0.5 * dt * (a + an)
        u, a = un, an
        us.append(u.copy())
        vs.append(v.copy())
    return np.array(us), np.array(vs), mesh, b


def test_wave_packet_leaves_without_coming_back():
    """A broadband pulse on the rail (moving frame at 320 km/h, undamped Winkler foundation,
    no other damping) radiates out of a 6 m loaded zone into the absorbing layers. The field that
    comes back is the difference to the same pulse on a rail so long (60 m) that nothing can
    return within the 30 ms compared: its energy in the loaded zone (the moving-frame energy
    1/2 v^T M v + 1/2 u^T (K - V^2 Kc + k_f W) u, conserved without damping) stays below 1 % of
    the pulse's energy at every step (measured 0.37 %; 87 % with clamped ends), while without the layers the clamped
    ends send back most of it."""
    rail = _winkler(100.0, 0.0, 8.0).track.rail
    speed, dt, n = 88.9, 2e-5, 1500
    half = 6.0
    runs = {k: _newmark_packet(rail, *k, speed, dt, n) for k in ((half, 6.0), (60.0, 6.0),
                                                                   (half, 0.0))}

    def zone(key):
        us, vs, mesh, _ = runs[key]
        node = np.repeat(np.abs(mesh.node_r()) <= half + 1e-9, 2)
        return us[:, node], vs[:, node], node

    def energy(b, node, u, v):
        M = rl.band_to_dense(b.M)[np.ix_(node, node)]
        K = rl.band_to_dense(b.K - speed**2 * b.Kc + K_F * b.W)[np.ix_(node, node)]
        return 0.5 * np.einsum("ti,ij,tj->t", v, M, v) + 0.5 * np.einsum("ti,ij,tj->t", u, K, u)

    us_s, vs_s, node_s = zone((half, 6.0))
    us_l, vs_l, node_l = zone((60.0, 6.0))
    us_0, vs_0, node_0 = zone((half, 0.0))
    b_s = runs[(half, 6.0)][3]
    e0 = energy(b_s, node_s, us_s[:1], vs_s[:1])[0]
    back = energy(b_s, node_s, us_s - us_l, vs_s - vs_l).max() / e0
    back_clamped = energy(runs[(half, 0.0)][3], node_0, us_0 - us_l, vs_0 - vs_l).max() / e0
    left = 1.0 - energy(b_s, node_s, us_l[-1:], vs_l[-1:])[0] / e0
    print(f"\nenergy that left the zone: {left:.1%}; came back: {back:.3%} with layers, "
          f"{back_clamped:.1%} with clamped ends only")
    assert left > 0.5  # most of the pulse has radiated away on the long rail
    assert back < 0.01, back
    assert back_clamped > 0.1  # the test can tell reflecting ends from absorbing ones


# --- the heavily damped paper cases ----------------------------------------------------------


@pytest.mark.slow
def test_paper_cases_do_not_depend_on_the_half_length():
    """Section 4.2 cases 1 and 4 at 320 km/h (heavily damped Table 3 track) on the scenario's
    numerics: the peak contact force changes by less than 0.2 % between half-lengths 7.5 and
    15 m (measured below 0.002 %)."""
    peaks = {}
    for case in ("paper_4_2_case1", "paper_4_2_case4"):
        scs = [load_scenario(ROOT / "scenarios" / f"{case}.toml", [
            "speed_kmh=320", f"numerics.length_ahead_m={H}", f"numerics.length_behind_m={H}"])[0]
            for H in (7.5, 15.0)]
        peaks[case] = [float(r.max_contact_force.max()) for r in run_batch(scs)]
    print(f"\n{peaks}")
    for case, (p_short, p_long) in peaks.items():
        assert abs(p_short - p_long) < 2e-3 * p_long, (case, p_short, p_long)
