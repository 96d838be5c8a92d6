"""What the engine stores per instance, declared once: parameters, channels, codes.

Pure NumPy (no Taichi), so the reference integrator and the readers of results share it.

* ``PARAMS`` / ``IPARAMS``: the per-instance float and integer parameters of the kernel,
  packed as one structured row per instance (``PARAM_DTYPE``, ``IPARAM_DTYPE``) by
  ``tmem.engine.batch.pack``.
* ``CHANNELS``: the recorded series, in the order the engine writes them into a row of its
  history. Each channel has one column per wheel, per void or per upper vehicle DOF;
  :func:`channel_slices` places them and :func:`decode` turns history rows into the
  ``RunResult`` fields of the same names. Adding a channel = one line here plus its write in
  the kernel (``tmem.engine.kernels.BatchEngine.record``) and in the reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LANES = 4  # f64 lanes per group (AVX2: 4 x f64)
HB = 3  # half bandwidth of the rail matrices
NB = 2 * HB + 1
CONTACT_PRESCRIBED, CONTACT_HERTZ, CONTACT_LINEAR = 0, 1, 2
MAX_WHEELS = 64  # wheels per vehicle a batch accepts (the contact solve loops over them)
# a sleeper spacing of p / q elements with q <= MAX_PHASES puts the sleepers at q element
# coordinates only (tmem.engine.batch.sleeper_phases): the kernel evaluates what a pad needs
# of its element once per phase and step instead of once per sleeper
MAX_PHASES = 8

PARAMS = ("dt V h phi r_rear r_front Ls k1 c1 k2 c2 k3 c3 kbs cbs ms_inv mb_inv gs gb sw cf "
          "yr_far ys_far yb_far a0 a1 a2 a3 a4 a5 a6 a7 G kH amp lam s_init EI kGA inv_h cphi "
          "lay_len lay_rate lay_pow irr_x0 irr_inv_dx win_lo win_hi li li_len").split()
IPARAMS = ("contact nvoid n_elem sleepers tensionless rec_start rec_every hi_prev n_total "
           "diverged frame_every irr_n xi_p xi_q").split()
PIDX = {k: i for i, k in enumerate(PARAMS)}
IIDX = {k: i for i, k in enumerate(IPARAMS)}
PARAM_DTYPE = np.dtype([(k, np.float64) for k in PARAMS])
IPARAM_DTYPE = np.dtype([(k, np.int32) for k in IPARAMS])

# Divergence: the ``diverged`` slot of ``ipar`` holds 0 or the code of the first quantity
# that left its bound (tmem.stability.QUANTITIES); ``lim`` holds the bounds per instance.
DIV_FORCE, DIV_RAIL, DIV_SLEEPER, DIV_BALLAST, DIV_VEHICLE = 1, 2, 3, 4, 5
LIMITS = ("force", "track")  # [N] contact force, [m] |rail, sleeper, ballast displacement|
LIDX = {k: i for i, k in enumerate(LIMITS)}


def n_groups(B: int) -> int:
    """Lane groups that hold B instances."""
    return (B + LANES - 1) // LANES


@dataclass(frozen=True)
class Channel:
    """A recorded series: ``RunResult.<name>``, shape (n_rec, count) with one column per
    wheel (front to rear), per void (scenario order) or per upper vehicle DOF."""

    name: str
    unit: str
    per: str  # "wheel", "void" or "upper"
    doc: str


CHANNELS = (
    Channel("contact_force", "N", "wheel", "wheel-rail contact force"),
    Channel("rail_deflection", "m", "wheel", "rail deflection under the wheel"),
    Channel("wheel_displacement", "m", "wheel",
            "wheel displacement (the rail's under a prescribed load)"),
    Channel("void_sleeper_displacement", "m", "void",
            "displacement of the void's sleeper; NaN outside the segment"),
    Channel("void_ballast_displacement", "m", "void",
            "the ballast mass under the void's sleeper; NaN outside the segment or "
            "without ballast masses"),
    Channel("irregularity", "m", "wheel",
            "rail profile under the wheel (downward positive: a dip is positive)"),
    Channel("vehicle_upper", "m or rad", "upper",
            "upper vehicle DOFs (tmem.vehicle order; bounce m, pitch rad)"),
)


def channel_slices(n_wheels: int, n_voids: int, n_upper: int) -> dict[str, slice]:
    """Columns of each channel in a history row."""
    count = {"wheel": n_wheels, "void": n_voids, "upper": n_upper}
    out, start = {}, 0
    for ch in CHANNELS:
        out[ch.name] = slice(start, start + count[ch.per])
        start += count[ch.per]
    return out


def n_channels(n_wheels: int, n_voids: int, n_upper: int) -> int:
    return channel_slices(n_wheels, n_voids, n_upper)["vehicle_upper"].stop


def decode(hist: np.ndarray, n_wheels: int, void_slots: int, n_upper: int,
           n_voids: int) -> dict[str, np.ndarray]:
    """History rows (n_rec, n_channels) of an engine with ``void_slots`` void columns per
    void channel -> ``{channel name: array (n_rec, count)}`` with the first ``n_voids``
    void columns (copies)."""
    out = {}
    slices = channel_slices(n_wheels, void_slots, n_upper)
    for ch in CHANNELS:
        sl = slices[ch.name]
        if ch.per == "void":
            sl = slice(sl.start, sl.start + n_voids)
        out[ch.name] = hist[:, sl].copy()
    return out


def encode(values: dict[str, np.ndarray]) -> np.ndarray:
    """One history row from ``{channel name: values}`` (every channel given)."""
    return np.concatenate([np.asarray(values[ch.name], dtype=float) for ch in CHANNELS])
