"""Random and measured rail profiles (tmem.irregularity) and their excitation in the engine.

The generator is checked statistically against its target spectrum, the spectra against
their published formulas, the engine against a sine, against the analytic limit of a wheel
on a rigid-like track, and for determinism; the file readers for their error messages.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tmem import irregularity as ir
from tmem import laws
from tmem.cli import app
from tmem.config import ScenarioError
from tmem.instance import build_instance
from tmem.scenario import load_scenario, scenario_from_dict
from tmem.simulate import run_batch

GERMAN_LOW = ir.Component("german_low", 1.0, 50.0)


def _octaves(lo: float, hi: float):
    e = lo
    while e < hi * (1 - 1e-9):
        yield e, min(2 * e, hi)
        e *= 2


@pytest.mark.parametrize("components", [
    (GERMAN_LOW,),
    (ir.Component("fra_class_4", 2.0, 30.0, scale=0.5), ir.Component("german_high", 0.3, 1.0)),
], ids=["german_low", "fra4+short_waves"])
def test_realisations_have_the_target_psd_and_variance(components):
    """Averaged over 30 realisations of 8 km, the Welch PSD (1.6 km Hann segments) is within
    10 % of the target in every octave of the band (the bins within two Welch bins of the
    band edges are left out: there the window's main lobe smears the sharp cut-off, an
    artefact of the estimate, not of the profile), and the mean variance is within 5 % of
    the integral of the PSD over the band."""
    dx = ir.grid_step(components)
    zs = [ir.generate(components, seed, 0.0, 8000.0)[1] for seed in range(30)]
    om, _ = ir.welch_psd(zs[0], dx, 1600.0)
    est = np.mean([ir.welch_psd(z, dx, 1600.0)[1] for z in zs], axis=0)
    target = sum(c.psd(om) for c in components)
    d = om[1] - om[0]
    for c in components:
        lo, hi = c.band
        for a, b in _octaves(lo, hi):
            m = (om >= a + 2 * d) & (om < b - 2 * d)
            ratio = est[m].mean() / target[m].mean()
            assert abs(ratio - 1) < 0.10, (c.spectrum, a, b, ratio)
    var = np.mean([z.var() for z in zs])
    assert var == pytest.approx(sum(c.variance() for c in components), rel=0.05)


def test_seeds_are_uncorrelated_and_a_seed_is_reproducible():
    """Realisations from different seeds are uncorrelated: as profiles (|correlation| below
    4 standard errors, sqrt(sum P_k^2) / sum P_k over the lines, large because a few long
    waves carry most of the variance) and line by line (the Fourier coefficients divided by
    their expected amplitude, ~4000 independent lines: |correlation| < 4 / sqrt(2 n)); a seed
    gives the same profile bit for bit however the call is repeated."""
    zs = np.array([ir.generate((GERMAN_LOW,), seed, 0.0, 8000.0)[1] for seed in range(10)])
    upper = np.triu_indices(10, 1)
    p = np.abs(np.fft.rfft(zs[0])) ** 2
    se = math.sqrt(np.sum(p ** 2)) / np.sum(p)
    assert np.max(np.abs(np.corrcoef(zs)[upper])) < 4 * se
    coef = np.fft.rfft(zs, axis=1)
    dx = ir.grid_step((GERMAN_LOW,))
    om = 2 * math.pi * np.fft.rfftfreq(zs.shape[1], dx)
    lines = GERMAN_LOW.psd(om) > 0
    white = coef[:, lines] / np.sqrt(GERMAN_LOW.psd(om[lines]))
    w = np.concatenate([white.real, white.imag], axis=1)
    assert np.max(np.abs(np.corrcoef(w)[upper])) < 4 / math.sqrt(w.shape[1])
    ir.periodic_realisation.cache_clear()
    again = ir.generate((GERMAN_LOW,), 3, 0.0, 8000.0)[1]
    assert again.tobytes() == zs[3].tobytes()
    # fixed to the track: a shorter stretch inside a run's (< 512 m) is the same profile at
    # the same x, bit for bit
    _, run = ir.generate((GERMAN_LOW,), 3, -100.0, 300.0)
    x0, part = ir.generate((GERMAN_LOW,), 3, 12.34, 80.0)
    k = int(round((x0 + 100.0) / ir.grid_step((GERMAN_LOW,))))
    assert part.tobytes() == run[k:k + len(part)].tobytes()


@pytest.mark.parametrize("name, values", [
    # S = A Oc^2 / ((O^2 + Or^2)(O^2 + Oc^2)), A = 4.032e-7 / 1.080e-6 m rad, Oc = 0.8246,
    # Or = 0.0206 rad/m, at O = 0.1, 1, 5 rad/m, e.g. 4.032e-7 * 0.67997 / (0.010424 * 0.69997)
    ("german_low", (3.8118045e-05, 1.6312580e-07, 4.2703687e-10)),
    ("german_high", (1.0210191e-04, 4.3694410e-07, 1.1438488e-09)),
    # S = 0.25 A Oc^2 / (O^2 (O^2 + Oc^2)) cm^2/(rad/m), Oc = 0.8245, x 1e-4 -> m^2/(rad/m)
    ("fra_class_1", (2.9828714e-03, 1.2248989e-05, 3.2049866e-08)),
    ("fra_class_4", (1.3245161e-03, 5.4390487e-06, 1.4231443e-08)),
    ("fra_class_6", (8.3521383e-05, 3.4297573e-07, 8.9740684e-10)),
])
def test_built_in_spectra_match_their_formulas(name, values):
    """Each built-in spectrum equals the cited formula evaluated by hand at 0.1, 1 and 5 rad/m
    (wavelengths 63, 6.3 and 1.3 m), in m^2/(rad/m)."""
    np.testing.assert_allclose(ir.spectrum_psd(name, [0.1, 1.0, 5.0]), values, rtol=1e-7)


def test_fra_classes_scale_with_their_roughness_parameter():
    """FRA classes 1-6 differ only by A_v (1.2107 .. 0.0339 cm^2 rad/m)."""
    s = [ir.spectrum_psd(f"fra_class_{c}", 1.0) / ir.FRA_AV_CM2[c] for c in range(1, 7)]
    np.testing.assert_allclose(s, s[0], rtol=1e-12)


def test_psd_units_per_cycle_and_per_radian(tmp_path):
    """A PSD table per cycle/m and the same table per rad/m (Omega = 2 pi f, S = S_f / 2 pi)
    give the same spectrum and the same variance; read as if it were per rad/m, the per
    cycle table would be off by 2 pi in wavenumber and PSD (the classic slip)."""
    f = np.geomspace(0.01, 2.0, 30)  # [1/m]
    s_f = 1e-6 * f ** -3  # [m^2/(1/m)]
    cyc, rad = tmp_path / "cycle.csv", tmp_path / "rad.csv"
    cyc.write_text("wavenumber_cycle_m,psd_m2_per_cycle_m\n"
                   + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(f, s_f)))
    om, s = ir.psd_per_rad(s_f, f)
    rad.write_text("wavenumber_rad_m,psd_m2_per_rad_m\n"
                   + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(om, s)))
    t1, t2 = ir.read_psd_table(cyc, "k"), ir.read_psd_table(rad, "k")
    np.testing.assert_allclose(np.array(t1), np.array(t2), rtol=1e-12)
    c = ir.Component("table", 2.0, 50.0, table=t1)
    v_cycle = np.trapezoid(1e-6 * np.geomspace(1 / 50, 1 / 2, 4001) ** -3,
                           np.geomspace(1 / 50, 1 / 2, 4001))
    assert c.variance() == pytest.approx(v_cycle, rel=1e-4)
    assert om[0] == pytest.approx(2 * math.pi * f[0]) and s[0] == pytest.approx(s_f[0] / (2 * math.pi))


def test_octave_levels_become_the_band_mean_square():
    """A one-third-octave level L [dB re 1 um] is the band's mean square: the PSD times the
    band's width returns (1e-6 10^(L/20))^2."""
    om, s = ir.octave_levels_to_psd([0.1], [10.0])
    width = om[0] * (2 ** (1 / 6) - 2 ** (-1 / 6))
    assert s[0] * width == pytest.approx((1e-6 * 10 ** 0.5) ** 2, rel=1e-12)


# --------------------------------------------------------------------------- the engine
RAIL = dict(mass_per_length_kg_m=60.64, EI_Nm2=6.7557e6, shear_coefficient=0.4)
M_W, LOAD = 750.0, 80e3  # [kg], [N]


def _wheel_on_winkler(irregularity: dict, k_f=1e10, c_f=1e5, k_h=1e11, **numerics) -> dict:
    return dict(
        name="wheel", speed_kmh=100.0,
        track=dict(kind="winkler", winkler_stiffness_N_m2=k_f, winkler_damping_Ns_m2=c_f,
                   rail=RAIL),
        vehicle=dict(kind="wheel", wheelset_mass_kg=M_W, static_load_N=LOAD),
        contact=dict(kind="linear", stiffness_N_m=k_h), irregularity=irregularity,
        numerics=dict(dict(dt_s=5e-5, element_length_m=0.25, length_ahead_m=5.0,
                           length_behind_m=5.0, run_in_m=10.0, passage_m=20.0), **numerics))


def test_wheel_on_a_rigid_like_track_follows_the_profile():
    """On a nearly rigid track (Winkler 1e10 N/m^2 under the rail, linear contact 1e11 N/m:
    wheel-on-track resonance ~ 320 Hz) a wheel of mass m at speed V follows the profile, so
    that its contact force is F = W - m V^2 z''(x) (downward positive). Below the resonance
    (zero-phase 60 Hz low pass of both sides; the profile's band, 2-20 m at 100 km/h, is
    1.4-14 Hz) the engine's force fluctuation equals -m V^2 z'' of the profile it recorded
    under the wheel to 1 % of its RMS; the neglected terms, m omega^2 / k_eff <= 0.2 % at the
    shortest wave and the track damping, are below that."""
    from scipy.signal import butter, sosfiltfilt

    sc, _ = scenario_from_dict(_wheel_on_winkler(dict(
        kind="psd", spectrum="german_low", wavelength_min_m=2.0, wavelength_max_m=20.0, seed=5)))
    r = run_batch([sc])[0]
    h = sc.speed * sc.numerics.dt
    z = r.irregularity[:, 0]
    fa = -M_W * sc.speed ** 2 * (z[2:] - 2 * z[1:-1] + z[:-2]) / h ** 2
    fd = r.contact_force[1:-1, 0] - LOAD
    sos = butter(4, 60.0, fs=1.0 / sc.numerics.dt, output="sos")
    a, b = (sosfiltfilt(sos, v)[len(v) // 10: -len(v) // 10] for v in (fd, fa))
    rms = np.sqrt(np.mean(b ** 2))
    assert rms > 100.0  # a real excitation: hundreds of newtons
    assert np.sqrt(np.mean((a - b) ** 2)) < 0.01 * rms
    # the profile under the wheel is the generated one at the wheel's track position
    inst = build_instance(sc)
    x0, dx, _ = inst.profile
    np.testing.assert_allclose(z, laws.profile_value(r.position, x0, 1 / dx, inst.profile_coef),
                               rtol=0, atol=1e-15)


def test_one_wavelength_psd_reproduces_the_sine(tmp_path):
    """A PSD concentrated on one wavelength (a table over a band narrower than one line of
    the realisation's grid) gives one cosine-sine pair; its amplitude A and wavelength
    lambda fitted from the generated profile, the sine irregularity A sin(2 pi x / lambda)
    gives the same passage extremes of the contact force (a wheel on a Winkler track, no
    sleepers, damped so that the start transient dies within the 20 m run-in: the steady
    state does not depend on the phase) to 0.1 % of the dynamic amplitude (what sampling
    the peak at 1.4 mm steps and the start transient leave)."""
    lam0 = 4.0
    om0 = 2 * math.pi / lam0
    table = tmp_path / "line.csv"
    table.write_text("wavenumber_rad_m,psd_m2_per_rad_m\n"
                     f"{om0 * 0.9},3e-3\n{om0 * 1.1},3e-3\n")
    band = dict(wavelength_min_m=lam0 * (1 - 1e-4), wavelength_max_m=lam0 * (1 + 1e-4))
    d = _wheel_on_winkler(dict(kind="psd", spectrum="table", file=str(table), seed=2, **band),
                          k_f=2e8, c_f=3e5, k_h=1.4e9, run_in_m=20.0)
    psd, _ = scenario_from_dict(d)
    x0, dx, z = build_instance(psd).profile
    x = x0 + dx * np.arange(len(z))
    # least squares a cos + b sin at the line the generator used: its wavelength is N dx / k
    n_fft = len(ir.periodic_realisation(psd.irregularity.components[0], 2, 0, ir.PERIOD_M)[1])
    k = round(n_fft * dx / lam0)
    lam = n_fft * dx / k
    basis = np.stack([np.cos(2 * math.pi * x / lam), np.sin(2 * math.pi * x / lam)], 1)
    (a, b), *_ = np.linalg.lstsq(basis, z, rcond=None)
    # one line: the fit leaves nothing (round-off)
    np.testing.assert_allclose(basis @ [a, b], z, atol=1e-12 * np.abs(z).max() + 1e-15)
    amp = math.hypot(a, b)
    d["irregularity"] = dict(kind="sine", amplitude_m=amp, wavelength_m=lam)
    sine, _ = scenario_from_dict(d)
    r_psd, r_sine = run_batch([psd, sine])
    dyn = r_sine.max_contact_force[0] - r_sine.min_contact_force[0]
    assert dyn > 0.02 * LOAD
    for f in ("max_contact_force", "min_contact_force"):
        assert abs(getattr(r_psd, f)[0] - getattr(r_sine, f)[0]) < 1e-3 * dyn, f


def test_profile_is_bitwise_the_same_in_any_batch_and_lane():
    """An instance's profile and response do not depend on its batch or lane: alone, and
    as the last of five instances with other seeds and speeds, the recorded profile and
    contact force agree bit for bit."""
    base = _wheel_on_winkler(dict(kind="psd", spectrum="german_low", wavelength_min_m=1.0,
                                  wavelength_max_m=20.0, seed=11), passage_m=5.0)
    sc, _ = scenario_from_dict(base)
    others = [dataclasses.replace(sc, speed=sc.speed * (1 + 0.05 * k),
                                  irregularity=dataclasses.replace(sc.irregularity, seed=k))
              for k in range(4)]
    alone = run_batch([sc])[0]
    mixed = run_batch(others + [sc])[-1]
    for ch in ("irregularity", "contact_force"):
        assert getattr(alone, ch).tobytes() == getattr(mixed, ch).tobytes(), ch


# --------------------------------------------------------------------------- files
@pytest.mark.parametrize("rows, line, message", [
    ("x_m,z_m\n-100,0\n-99,1e-4\n-99,2e-4\n", 4, "must increase"),
    ("x_m,z_m\n-100,0\n-99,abc\n", 3, "not a number"),
    ("x_m,z_m\n-100,0\n-99,nan\n", 3, "not finite"),
    ("x_m,z_m\n-100,0\n-99,0.2\n", 3, "beyond 0.05 m"),
    ("x,z\n-100,0\n", 1, "header"),
    ("x_m,z_m\n-100,0,1\n", 2, "expected 2 values"),
])
def test_bad_profile_file_exits_2_naming_file_and_line(tmp_path, scenarios_dir, rows, line,
                                                       message):
    """``tmem run`` of a scenario whose measured profile has a bad row exits with code 2 and
    names the CSV file, its line and the key, and writes nothing."""
    csv = tmp_path / "profile.csv"
    csv.write_text(rows)
    case = tmp_path / "case.toml"
    text = (scenarios_dir / "paper_4_2_case1.toml").read_text()
    case.write_text(text.replace('[irregularity]\n', '[irregularity]\nfile = "profile.csv"\n', 1)
                    .replace('kind = "none"', 'kind = "profile"', 1))
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["run", str(case), "--out", str(out)], prog_name="tmem")
    assert result.exit_code == 2, result.output
    assert f"{csv}:{line}: irregularity.file:" in result.output and message in result.output
    assert not out.exists()


def test_profile_must_cover_the_run_and_is_used_as_measured(tmp_path, scenarios_dir):
    """A measured profile shorter than the stretch the wheels cover is refused (naming the
    stretch); one that covers it is read at its own points (0.25 m spacing, scaled)."""
    text = (scenarios_dir / "paper_4_2_case1.toml").read_text()
    case = tmp_path / "case.toml"
    case.write_text(text.replace('[irregularity]\n', '[irregularity]\nfile = "p.csv"\nscale = 2.0\n', 1)
                    .replace('kind = "none"', 'kind = "profile"', 1))
    x = np.arange(-60.0, 60.0, 0.25)
    z = 1e-3 * np.sin(x / 3.0)
    (tmp_path / "p.csv").write_text("x_m,z_m\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(x, z)))
    sc, _ = load_scenario(case)
    x0, dx, zg = build_instance(sc).profile
    assert dx == 0.25
    xs = x0 + dx * np.arange(len(zg))
    np.testing.assert_allclose(zg, 2e-3 * np.sin(xs / 3.0), atol=1e-15)
    short = x[x < 20]
    (tmp_path / "p.csv").write_text("x_m,z_m\n" + "".join(f"{a},0\n" for a in short))
    with pytest.raises(ScenarioError, match="the wheels cover"):
        load_scenario(case)


# --------------------------------------------------------------------------- Monte Carlo
MC_FILE = Path(__file__).resolve().parent.parent / "scenarios" / "montecarlo_default.toml"
COARSE = ["numerics.dt_s=5e-5", "numerics.element_length_m=0.5", "numerics.run_in_m=12",
          "numerics.run_in_coarse_s=0.1",
          "numerics.passage_m=28", "montecarlo.voids.window=[0,2]", "montecarlo.paired=true",
          "montecarlo.tensionless_ballast_probability=0.0"]


def test_paired_amplification_is_1_when_the_voids_are_off():
    """--paired: a sample without voids (count 0) has the same run with and without them:
    the void-induced amplification is exactly 1 over the passage and there is no window
    near the voids (NaN). The samples have their own random profiles."""
    from tmem.ensemble import load_montecarlo, run_samples

    off = ["montecarlo.voids.count={distribution='fixed', value=0}", "montecarlo.samples=2"]
    base, spec, _ = load_montecarlo(MC_FILE, COARSE + off)
    rows = run_samples(base, spec, range(2))
    assert rows[0]["irregularity_seed"] != rows[1]["irregularity_seed"]
    for row in rows:
        assert row["status"] == "ok" and row["n_voids"] == 0
        assert row["void_amplification"] == 1.0 and row["daf_no_voids"] == row["daf"]
        assert math.isnan(row["void_amplification_local"])


@pytest.mark.parametrize("irr, key, message", [
    (dict(spectrum="german_low", wavelength_min_m=5.0, wavelength_max_m=2.0),
     "irregularity.wavelength_max_m", "must be > wavelength_min_m"),
    (dict(spectrum="german_middle", wavelength_min_m=1.0, wavelength_max_m=50.0),
     "irregularity.spectrum", "german_low"),
    (dict(spectrum="german_low", wavelength_min_m=0.01, wavelength_max_m=50.0),
     "irregularity.wavelength_min_m", "points per instance"),
    (dict(spectrum="table", file="short.csv", wavelength_min_m=1.0, wavelength_max_m=50.0),
     "irregularity.file", "not the band"),
    (dict(spectrum="german_low", wavelength_min_m=1.0, wavelength_max_m=50.0,
          roughness=dict(spectrum="fra_class_9", wavelength_min_m=0.1, wavelength_max_m=1.0)),
     "irregularity.roughness.spectrum", "fra_class_6"),
    (dict(spectrum="german_low", wavelength_min_m=1.0, wavelength_max_m=50.0, amplitude_m=1e-3),
     "irregularity.amplitude_m", "psd"),
])
def test_bad_psd_keys_name_the_key(tmp_path, irr, key, message):
    """A psd irregularity is validated when the scenario loads: a band upside down, an
    unknown spectrum (the choices listed), a grid too fine to hold, a table that does not
    span the band, a key the kind does not use: each names its key."""
    (tmp_path / "short.csv").write_text("wavenumber_rad_m,psd_m2_per_rad_m\n0.5,1e-6\n2.0,1e-7\n")
    d = _wheel_on_winkler(dict(kind="psd", **irr), passage_m=60.0)
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(d, str(tmp_path / "case.toml"))
    assert err.value.key == key and message in err.value.message, str(err.value)


def test_reference_integrator_sees_the_same_profile():
    """The single-instance reference (all-implicit Newmark + Newton) reads the same profile
    under the wheel (to round-off) and gives the same contact force on it: a wheel on a
    Winkler track over German low-disturbance irregularity (1-20 m) at 100 km/h, within
    1e-9 of the static load at every recorded step (measured 1e-13: without sleepers both
    integrate the same implicit Newmark system, so only round-off separates them)."""
    from tmem.reference import run_reference

    sc, _ = scenario_from_dict(_wheel_on_winkler(
        dict(kind="psd", spectrum="german_low", wavelength_min_m=1.0, wavelength_max_m=20.0,
             seed=4), k_f=2e8, c_f=2e4, k_h=1.4e9, run_in_m=1.0, passage_m=2.5, dt_s=1e-4))
    fast, ref = run_batch([sc])[0], run_reference(sc)
    np.testing.assert_allclose(fast.irregularity, ref.irregularity, rtol=0, atol=1e-15)
    assert np.ptp(fast.irregularity) > 1e-4  # a real profile: 0.1 mm and more
    assert np.abs(fast.contact_force - ref.contact_force).max() < 1e-9 * LOAD


# ------------------------------------------------------------------------ the running start
RUN_IN_SAMPLES = (2, 6, 7)  # default Monte Carlo samples whose peaks remembered a rest start


def test_running_start_removes_the_memory_of_the_start():
    """On a random profile a run starts with the car body and bogies as they are after a long
    run on it (tmem.instance._running_start), not at rest: the peak of a 15 m run-in is then
    within 0.1 % (the accuracy the bundled numerics are chosen for) of a 60 m run-in's. Three
    samples of the bundled Monte Carlo at dt = 1e-5 s, picked as those where the rest start
    had left the most: measured 0.017, 0.002, 0.079 % (rest start: 0.17, 0.10, 0.15 %, at
    least 1.5 times as far off: checked here too). Moving the start by a fraction of a step
    alone changes these peaks by up to 0.03 %. The suspension's slowest mode decays at 3.8 /s
    (22 m at 300 km/h), so a rest start needs some 30 m of run-in."""
    from tmem.ensemble import draw_sample, load_montecarlo, sample_scenario
    from tmem.simulate import run_instances

    root = Path(__file__).resolve().parent.parent
    base, spec, _ = load_montecarlo(root / "scenarios" / "montecarlo_default.toml",
                                    ["numerics.dt_s=1e-5", "numerics.run_in_coarse_s=0"])
    scs = [sample_scenario(base, draw_sample(spec, k)) for k in RUN_IN_SAMPLES]

    def with_run_in(run_in):
        return [dataclasses.replace(s, numerics=dataclasses.replace(s.numerics, run_in=run_in))
                for s in scs]

    def at_rest(inst):  # the vehicle's upper DOFs in static equilibrium, nothing moving
        veh = inst.vehicle
        yw = inst.x0[veh.n_upper:]
        inst.x0 = np.concatenate([veh.static_upper(yw), yw])
        inst.xd0 = np.zeros_like(inst.xd0)
        inst.xdd0 = np.zeros_like(inst.xdd0)
        return inst

    insts = ([build_instance(s) for s in with_run_in(60.0)]
             + [build_instance(s) for s in with_run_in(15.0)]
             + [at_rest(build_instance(s)) for s in with_run_in(15.0)])
    assert all(np.any(i.xd0[:i.vehicle.n_upper] != 0.0) for i in insts[:6])
    peaks = np.array([r.max_contact_force.max() for r in run_instances(insts, record=False)])
    ref, running, rest = peaks[:3], peaks[3:6], peaks[6:]
    e_running, e_rest = np.abs(running / ref - 1), np.abs(rest / ref - 1)
    print("\nrun-in 15 m vs 60 m, peak error [%]: running start", (100 * e_running).round(3),
          "rest start", (100 * e_rest).round(3))
    assert e_running.max() < 1e-3, e_running
    assert e_rest.max() > 1.5 * e_running.max(), (e_rest, e_running)


def test_running_upper_is_the_steady_state_on_a_harmonic_profile():
    """VehicleSystem.running_upper on wheels following a 20 m wave at 300 km/h (4.2 Hz, near
    the car body's modes) equals the steady harmonic response of the upper DOFs,
    q = Re[(K - w^2 M + i w C)_qq^-1 (-(K + i w C)_qw) w_hat e^(i w t)], to 1e-4 of its
    amplitude, and the rates to 1e-3 of theirs (measured 3e-5 and 6.5e-4): the start from
    static equilibrium has decayed (ten time constants of the slowest mode: e^-10 = 5e-5),
    the input, linear over 1 ms steps, is exact to (w h)^2 / 12 ~ 1e-5 in displacement, and
    the bogies' fast modes (515-790 /s) follow the wheels' rate, constant over each step."""
    from tmem.vehicle import RUN_UP_STEP_S, vehicle_system

    sc = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "paper_4_2_case1.toml")[0]
    veh = vehicle_system(sc.vehicle)
    nq, V, lam, amp = veh.n_upper, 300 / 3.6, 20.0, 1e-3
    T = veh.run_up_duration()
    assert 2.0 < T < 3.0  # 10 / 3.76 /s
    t = np.linspace(-T, 0.0, int(round(T / RUN_UP_STEP_S)) + 1)
    om = 2 * math.pi * V / lam
    phase = -2 * math.pi * veh.wheel_offsets / lam  # wheel j passes x a little later
    w = amp * np.sin(om * t[:, None] + phase[None, :])
    q, qd = veh.running_upper(w)
    M = np.diag(veh.mass)
    D = veh.K - om ** 2 * M + 1j * om * veh.C
    w_hat = amp * np.exp(1j * phase) / 1j  # sin(om t + p) = Im(e^(i (om t + p)))
    q_hat = np.linalg.solve(D[:nq, :nq], -(veh.K[:nq, nq:] + 1j * om * veh.C[:nq, nq:]) @ w_hat)
    q_ss, qd_ss = q_hat.real, (1j * om * q_hat).real  # at t = 0
    assert np.allclose(q, q_ss, rtol=0, atol=1e-4 * np.abs(q_hat).max()), (q, q_ss)
    assert np.allclose(qd, qd_ss, rtol=0, atol=1e-3 * om * np.abs(q_hat).max()), (qd, qd_ss)
