"""Random and measured vertical rail profiles: spectra, realisations, files.

Units: wavenumber Omega [rad/m] (Omega = 2 pi / wavelength) and one-sided power spectral
density S(Omega) [m^2/(rad/m)], so that the profile's variance is the integral of S over
Omega > 0. A PSD given per cycle/m (wavenumber f = Omega / (2 pi) [1/m], S_f [m^2/(1/m)])
converts as S(Omega) = S_f(Omega / (2 pi)) / (2 pi): :func:`psd_per_rad` (the classic slip is
to forget the 2 pi).

Built-in spectra (vertical profile of one rail):

* ``german_low``, ``german_high``: the German high-speed track spectra for low and high
  disturbance, S(Omega) = A_v Omega_c^2 / ((Omega^2 + Omega_r^2) (Omega^2 + Omega_c^2)),
  Omega_c = 0.8246 rad/m, Omega_r = 0.0206 rad/m, A_v = 4.032e-7 m rad (low) and
  1.080e-6 m rad (high), as tabulated in W. Zhai, "Vehicle-Track Coupled Dynamics: Theory
  and Applications" (Springer, 2020), chapter on track irregularities. Over 1-50 m the low
  spectrum gives 1.58 mm RMS, the high one 2.58 mm.
* ``fra_class_1`` .. ``fra_class_6``: the US FRA track classes, S(Omega) = k A_v Omega_c^2 /
  (Omega^2 (Omega^2 + Omega_c^2)) [cm^2/(rad/m)] with k = 0.25, Omega_c = 0.8245 rad/m and
  A_v = 1.2107, 1.0181, 0.6816, 0.5376, 0.2095, 0.0339 cm^2 rad/m for classes 1-6, from
  A. Hamid, K. Rasmussen, M. Baluja, T.-L. Yang, "Analytical Descriptions of Track Geometry
  Variations" (FRA report, 1983); converted here to m^2/(rad/m) (x 1e-4).
* ``table``: a user table of (wavenumber, PSD) pairs (:func:`read_psd_table`), interpolated
  log-log; a one-third-octave roughness level table (:func:`read_octave_table`) becomes such
  a table.

Realisations (:func:`generate`): a stationary Gaussian profile by FFT-filtered white noise,
fixed to the track. Each component lives on its own periodic grid x = n dx (anchored at
x = 0, dx = lambda_min / POINTS_PER_WAVELENGTH, N a power of two with N dx >= 512 m and
>= 8 lambda_max); the lines Omega_k = 2 pi k / (N dx) inside the band carry independent
normal cosine and sine amplitudes of variance P_k = integral of S over the line's cell
(Omega_k +- dOmega / 2, clipped to the band; 4-point Gauss-Legendre): the expected variance
is exactly the band integral of S, every realisation is Gaussian, and a seed gives the same
numbers on any machine (NumPy's PCG64 from ``SeedSequence(seed, spawn_key=(component,))``).
A run takes the grid points over the stretch its wheels cover, so its profile does not
depend on where the run starts or on the segment.
"""

from __future__ import annotations

import csv
import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import ScenarioError

POINTS_PER_WAVELENGTH = 32  # grid points per shortest wavelength: the spline's curvature
# error, ~ (2 pi / 32)^2 / 12 = 0.3 % at the shortest wave, is what the contact force sees
MARGIN_M = 1.0  # [m] the profile extends this far beyond the wheels' first and last x

GERMAN = {"german_low": 4.032e-7, "german_high": 1.080e-6}  # A_v [m rad]
GERMAN_OMEGA_C, GERMAN_OMEGA_R = 0.8246, 0.0206  # [rad/m]
FRA_AV_CM2 = {1: 1.2107, 2: 1.0181, 3: 0.6816, 4: 0.5376, 5: 0.2095, 6: 0.0339}  # [cm^2 rad/m]
FRA_OMEGA_C, FRA_K = 0.8245, 0.25  # [rad/m], [-]
SPECTRA = tuple(GERMAN) + tuple(f"fra_class_{c}" for c in FRA_AV_CM2) + ("table",)


@dataclass(frozen=True)
class Component:
    """One stationary Gaussian component of a profile: ``spectrum`` (one of SPECTRA), for
    ``"table"`` the (Omega [rad/m], S [m^2/(rad/m)]) pairs, the band of wavelengths
    [``wavelength_min``, ``wavelength_max``] [m] and ``scale`` (profile amplitude factor:
    the PSD is scaled by scale^2)."""

    spectrum: str
    wavelength_min: float
    wavelength_max: float
    scale: float = 1.0
    table: tuple[tuple[float, float], ...] = ()

    @property
    def band(self) -> tuple[float, float]:
        """[rad/m] the band's wavenumbers."""
        return 2.0 * math.pi / self.wavelength_max, 2.0 * math.pi / self.wavelength_min

    def psd(self, omega) -> np.ndarray:
        """S(Omega) [m^2/(rad/m)] of the component (scale included; zero outside the band)."""
        om = np.asarray(omega, dtype=float)
        lo, hi = self.band
        s = spectrum_psd(self.spectrum, om, self.table) * self.scale ** 2
        return np.where((om >= lo) & (om <= hi), s, 0.0)

    def variance(self) -> float:
        """[m^2] the integral of S over the band."""
        lo, hi = self.band
        edges = np.geomspace(lo, hi, 257)
        return float(np.sum(_cell_integral(self, edges[:-1], edges[1:])))


def spectrum_psd(name: str, omega, table=()) -> np.ndarray:
    """One-sided PSD [m^2/(rad/m)] of a named spectrum at wavenumbers ``omega`` [rad/m]
    (unscaled, unbanded)."""
    om = np.asarray(omega, dtype=float)
    if name in GERMAN:
        oc, orr = GERMAN_OMEGA_C, GERMAN_OMEGA_R
        return GERMAN[name] * oc ** 2 / ((om ** 2 + orr ** 2) * (om ** 2 + oc ** 2))
    if name.startswith("fra_class_"):
        av = FRA_AV_CM2[int(name.rsplit("_", 1)[1])] * 1e-4  # [cm^2 rad/m] -> [m^2 rad/m]
        oc = FRA_OMEGA_C
        with np.errstate(divide="ignore"):  # infinite at Omega = 0, as the formula is
            return FRA_K * av * oc ** 2 / (om ** 2 * (om ** 2 + oc ** 2))
    if name == "table":
        w, s = (np.array(c, dtype=float) for c in zip(*table))
        # log-log interpolation: power laws stay power laws between the points
        out = np.exp(np.interp(np.log(np.maximum(om, 1e-300)), np.log(w), np.log(s)))
        return np.where((om >= w[0]) & (om <= w[-1]), out, 0.0)
    raise ValueError(f"unknown spectrum {name!r}")


def psd_per_rad(psd_per_cycle, wavenumber_cycle):
    """(Omega [rad/m], S [m^2/(rad/m)]) from a PSD per cycle/m: Omega = 2 pi f and
    S(Omega) = S_f(f) / (2 pi), so that both integrate to the same variance."""
    return (2.0 * math.pi * np.asarray(wavenumber_cycle, dtype=float),
            np.asarray(psd_per_cycle, dtype=float) / (2.0 * math.pi))


_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)


def _cell_integral(c: Component, a, b) -> np.ndarray:
    """Integrals of c's PSD over the cells [a, b] (arrays) clipped to the band (4-point
    Gauss-Legendre per cell)."""
    lo, hi = c.band
    a, b = np.maximum(np.asarray(a, dtype=float), lo), np.minimum(np.asarray(b, dtype=float), hi)
    w = np.maximum(b - a, 0.0)
    x = 0.5 * (a + b)[..., None] + 0.5 * w[..., None] * _GL_X
    s = spectrum_psd(c.spectrum, np.where(w[..., None] > 0, x, lo), c.table)
    return 0.5 * w * (s @ _GL_W) * c.scale ** 2


def grid_step(components) -> float:
    """[m] grid spacing of a profile made of ``components``."""
    return min(c.wavelength_min for c in components) / POINTS_PER_WAVELENGTH


PERIOD_M = 512.0  # [m] shortest period of a realisation (also >= 8 wavelength_max)


@functools.lru_cache(maxsize=16)
def _lines(c: Component, n: int, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """The spectral lines k (Omega_k = k d_Omega, d_Omega = 2 pi / (n dx)) of a realisation of
    c on n points dx apart, and the variance each carries (c's PSD integrated over its
    cell): the same for every seed."""
    d_om = 2.0 * math.pi / (n * dx)
    k = np.arange(1, n // 2)  # no mean, and the Nyquist line has no sine part
    lo, hi = c.band
    ks = k[(k * d_om >= lo - 0.5 * d_om) & (k * d_om <= hi + 0.5 * d_om)]
    var = _cell_integral(c, (ks - 0.5) * d_om, (ks + 0.5) * d_om)
    ks.flags.writeable = False
    var.flags.writeable = False
    return ks, var


@functools.lru_cache(maxsize=16)
def periodic_realisation(c: Component, seed: int, index: int, min_length: float
                         ) -> tuple[float, np.ndarray]:
    """Component ``index`` of the realisation of ``seed``: (dx [m], z [m] on x = n dx,
    periodic with N dx, anchored at x = 0); N a power of two with N dx >= max(PERIOD_M,
    8 wavelength_max, min_length); random numbers from SeedSequence(seed, spawn_key=(index,))."""
    dx = c.wavelength_min / POINTS_PER_WAVELENGTH
    n = 1 << max(4, int(math.ceil(math.log2(max(PERIOD_M, 8.0 * c.wavelength_max,
                                                  min_length) / dx))))
    ks, var = _lines(c, n, dx)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))
    ab = rng.standard_normal((2, len(ks))) * np.sqrt(var)
    spec = np.zeros(n // 2 + 1, dtype=complex)
    # irfft: z_m = (1/n) sum_k C_k e^{2 pi i k m / n} (+ conjugates), so C_k = n/2 (a - i b)
    # gives a cos(Omega_k x) + b sin(Omega_k x)
    spec[ks] = 0.5 * n * (ab[0] - 1j * ab[1])
    from scipy import fft  # SciPy's pocketfft: the same transform, 10-15 % faster here

    z = fft.irfft(spec, n)
    z.flags.writeable = False
    return dx, z


def generate(components: tuple[Component, ...], seed: int, first: float, last: float
             ) -> tuple[float, np.ndarray]:
    """A realisation over [first, last] [m]: (x0 [m], z [m] on x0 + n dx, dx =
    :func:`grid_step`), x0 a whole number of dx. The profile is fixed to the track: it
    depends on the spectrum, band, scale and seed, not on where the run starts or ends (as
    long as the stretch is shorter than PERIOD_M; beyond, the period doubles to hold it)."""
    dx = grid_step(components)
    k0, k1 = int(math.floor(first / dx)), int(math.ceil(last / dx))
    need = PERIOD_M * 2.0 ** max(0, math.ceil(math.log2(max((k1 - k0) * dx, 1.0) / PERIOD_M)))
    n = np.arange(k0, k1 + 1)
    z = np.zeros(len(n))
    for index, c in enumerate(components):
        dxc, zc = periodic_realisation(c, seed, index, need)
        if dxc == dx:
            m = len(zc)
            a = k0 % m
            if a + len(n) <= m:  # one stretch of the period: a slice, not a gather
                z += zc[a : a + len(n)]
            else:
                z += zc[n % m]
        else:  # a coarser component: its periodic cubic spline at the grid points
            from scipy.ndimage import spline_filter1d

            from .laws import cubic_bspline

            coef = spline_filter1d(zc, order=3, mode="grid-wrap")
            t = n * dx / dxc
            i = np.floor(t).astype(np.int64)
            m = len(zc)
            z += cubic_bspline(coef[(i - 1) % m], coef[i % m], coef[(i + 1) % m],
                               coef[(i + 2) % m], t - i)
    z.flags.writeable = False
    return k0 * dx, z


def band_rms(components: tuple[Component, ...]) -> float:
    """[m] RMS that the components' band integral gives (the expectation of a realisation)."""
    return math.sqrt(sum(c.variance() for c in components))


# ----------------------------------------------------------------------------- files
def _rows(path: Path, key: str, what: str, columns: dict[tuple[str, ...], str]):
    """Numeric rows of a two-column CSV whose header (first non-comment line) is one of
    ``columns`` (header -> unit tag); returns (unit tag, array (n, 2), line numbers). Bad
    files raise ScenarioError naming the file and line."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(key, f"cannot read the {what} {path}: {exc}", str(path)) from None
    header, unit, rows, lines = None, None, [], []
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        cells = [c.strip() for c in row]
        if not cells or all(c == "" for c in cells) or cells[0].startswith("#"):
            continue
        if header is None:
            header = tuple(c.lower() for c in cells)
            if header not in columns:
                want = " or ".join(",".join(h) for h in columns)
                raise ScenarioError(key, f"header {','.join(cells)!r}: expected {want} "
                                         "(the header states the units)", str(path), lineno)
            unit = columns[header]
            continue
        if len(cells) != 2:
            raise ScenarioError(key, f"expected 2 values, got {len(cells)}", str(path), lineno)
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            raise ScenarioError(key, f"not a number in {','.join(cells)!r}", str(path),
                                lineno) from None
        if not all(math.isfinite(v) for v in vals):
            raise ScenarioError(key, f"not finite: {','.join(cells)!r}", str(path), lineno)
        rows.append(vals)
        lines.append(lineno)
    if header is None or len(rows) < 2:
        raise ScenarioError(key, f"the {what} needs a header and at least 2 rows", str(path),
                            None)
    return unit, np.array(rows), lines


def _increasing(arr: np.ndarray, lines: list[int], path: Path, key: str, name: str) -> None:
    bad = np.flatnonzero(np.diff(arr) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ScenarioError(key, f"{name} must increase from row to row ({arr[i]:g} after "
                                 f"{arr[i - 1]:g})", str(path), lines[i])


def read_psd_table(path: Path, key: str) -> tuple[tuple[float, float], ...]:
    """A PSD table: header ``wavenumber_rad_m,psd_m2_per_rad_m`` or
    ``wavenumber_cycle_m,psd_m2_per_cycle_m``, rows with increasing wavenumber > 0 and PSD
    > 0. Returns (Omega [rad/m], S [m^2/(rad/m)]) pairs."""
    unit, a, lines = _rows(path, key, "PSD table", {
        ("wavenumber_rad_m", "psd_m2_per_rad_m"): "rad",
        ("wavenumber_cycle_m", "psd_m2_per_cycle_m"): "cycle"})
    for i, (w, s) in enumerate(a):
        if w <= 0 or s <= 0:
            raise ScenarioError(key, f"wavenumber and PSD must be > 0, got {w:g}, {s:g}",
                                str(path), lines[i])
    _increasing(a[:, 0], lines, path, key, "the wavenumber")
    om, s = (a[:, 0], a[:, 1]) if unit == "rad" else psd_per_rad(a[:, 1], a[:, 0])
    return tuple(zip(om.tolist(), s.tolist()))


def octave_levels_to_psd(wavelength_m, level_db) -> tuple[np.ndarray, np.ndarray]:
    """One-third-octave roughness levels L [dB re 1 um] at band-centre wavelengths [m] ->
    (Omega [rad/m], S [m^2/(rad/m)]) at the band centres: the band's mean square
    (1e-6 10^(L/20))^2 spread over its wavenumber width Omega_c (2^(1/6) - 2^(-1/6))."""
    lam = np.asarray(wavelength_m, dtype=float)
    om = 2.0 * math.pi / lam
    ms = (1e-6 * 10.0 ** (np.asarray(level_db, dtype=float) / 20.0)) ** 2
    width = om * (2.0 ** (1.0 / 6.0) - 2.0 ** (-1.0 / 6.0))
    order = np.argsort(om)
    return om[order], (ms / width)[order]


def read_octave_table(path: Path, key: str) -> tuple[tuple[float, float], ...]:
    """A one-third-octave roughness table: header ``wavelength_m,level_dB_re_1um``, rows
    of band-centre wavelength (decreasing) and level; returns PSD pairs (rad/m)."""
    _, a, lines = _rows(path, key, "roughness level table",
                        {("wavelength_m", "level_db_re_1um"): "db"})
    for i, w in enumerate(a[:, 0]):
        if w <= 0:
            raise ScenarioError(key, f"wavelength must be > 0, got {w:g}", str(path), lines[i])
    _increasing(-a[:, 0], lines, path, key, "1 / wavelength (list long waves first)")
    om, s = octave_levels_to_psd(a[:, 0], a[:, 1])
    return tuple(zip(om.tolist(), s.tolist()))


def read_profile(path: Path, key: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """A measured profile: header ``x_m,z_m`` (z downward positive [m]), x increasing."""
    _, a, lines = _rows(path, key, "profile", {("x_m", "z_m"): "m"})
    _increasing(a[:, 0], lines, path, key, "x_m")
    big = np.flatnonzero(np.abs(a[:, 1]) > 0.05)
    if big.size:
        i = int(big[0])
        raise ScenarioError(key, f"|z_m| = {abs(a[i, 1]):g} m is beyond 0.05 m (a unit slip? "
                                 "z is in metres)", str(path), lines[i])
    return tuple(a[:, 0].tolist()), tuple(a[:, 1].tolist())


def resample(x: tuple[float, ...], z: tuple[float, ...], x0: float, length: float,
             dx: float) -> np.ndarray:
    """A measured profile linearly interpolated onto the grid x0 + n dx (n = 0..ceil(length
    / dx)); exact at the measured points when the grid is theirs."""
    n = int(math.ceil(length / dx)) + 1
    return np.interp(x0 + dx * np.arange(n), np.asarray(x), np.asarray(z))


# ------------------------------------------------------------------- a run's stretch
def grid_spacing(irr) -> float:
    """[m] the spacing of the grid on which a gridded profile (tmem.model.Irregularity of
    kind "psd" or "profile") is uploaded: lambda_min / POINTS_PER_WAVELENGTH, or a measured
    profile's smallest point spacing (its own points when they are evenly spaced)."""
    if irr.kind == "psd":
        return grid_step(irr.components)
    return float(np.min(np.diff(np.asarray(irr.profile_x))))


def profile_grid(irr, first: float, last: float) -> tuple[float, float, np.ndarray]:
    """(x0 [m], dx [m], z [m] on x0 + n dx) of a gridded profile over [first, last]."""
    dx = grid_spacing(irr)
    if irr.kind == "psd":
        x0, z = generate(irr.components, irr.seed, first, last)
        return x0, dx, z
    return first, dx, irr.scale * resample(irr.profile_x, irr.profile_z, first, last - first, dx)


def run_stretch(s_init: float, travel: float, wheelbase: float) -> tuple[float, float]:
    """[m] the x range [first, last] the wheels of a run cover, MARGIN_M beyond both ends:
    from the last wheel at the start to the front wheel at the end."""
    return s_init - wheelbase - MARGIN_M, s_init + travel + MARGIN_M


def welch_psd(z: np.ndarray, dx: float, segment_m: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided PSD estimate of a profile (Welch, Hann window, half overlap):
    (Omega [rad/m], S [m^2/(rad/m)])."""
    from scipy.signal import welch

    f, p = welch(np.asarray(z), fs=1.0 / dx, nperseg=int(round(segment_m / dx)),
                 detrend="constant")
    return psd_per_rad(p, f)
