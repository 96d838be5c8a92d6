"""When an integration has blown up, and which time steps it cannot survive.

Two guards against a diverged solution being reported as a result:

* :func:`divergence_bounds`: the bounds that the engine checks every state against at every
  step (tmem.engine). They are multiples of the case's own static response, far beyond any
  physical dynamic amplification and far below what a blow-up reaches within a few steps:

  - contact force: ``FORCE_MULTIPLE`` times the largest static wheel load (a DAF of 20;
    measured DAFs over hanging sleepers are below 2);
  - rail, sleeper and ballast-mass displacement (and the rail's rotation, in rad):
    ``DISPLACEMENT_MULTIPLE`` times the largest static displacement of the track, plus twice
    the largest void gap and the roughness amplitude (a hanging sleeper may fall through its
    gap; the wheel follows the roughness);
  - each vehicle DOF: the same multiple of its static displacement, or of the track's
    (rotations: divided by the half wheelbase).

* :func:`explicit_dt_limit`: the time step beyond which the explicit part of the scheme
  (sleepers, ballast masses, pads, upper vehicle DOFs; tmem.engine steps 2, 3 and 5) is
  unstable, from the stiffest explicit sub-system. Scenario validation refuses a larger
  ``numerics.dt_s``.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .model import Scenario

__all__ = ["FORCE_MULTIPLE", "DISPLACEMENT_MULTIPLE", "QUANTITIES", "divergence_bounds",
           "explicit_dt_limit", "describe"]

FORCE_MULTIPLE = 20.0  # contact-force bound / largest static wheel load
DISPLACEMENT_MULTIPLE = 50.0  # displacement bound / largest static displacement

# tmem.engine.layout.DIV_* codes -> the quantity that left its bound
QUANTITIES = {1: "contact force", 2: "rail displacement", 3: "sleeper displacement",
              4: "ballast-mass displacement", 5: "vehicle DOF"}
_UNITS = {1: "N", 2: "m", 3: "m", 4: "m", 5: ""}


def divergence_bounds(inst) -> tuple[float, float, np.ndarray]:
    """Bounds of one instance (tmem.instance.Instance) from its static state:
    (contact force [N], track displacement [m], per vehicle DOF [m or rad], shape (nd,))."""
    sc = inst.scenario
    y_rail = inst.u0[0::2] + inst.y_far[0]
    static = [float(np.abs(y_rail).max()), float(np.abs(inst.ys0).max(initial=0.0)),
              float(np.abs(inst.yb0).max(initial=0.0)), *(abs(float(y)) for y in inst.y_far)]
    d_track = max(static)
    gap = max((v.gap for v in sc.voids), default=0.0)
    amp = sc.irregularity.amplitude if sc.irregularity.kind == "sine" else 0.0
    slack = 2.0 * (gap + amp)
    track = DISPLACEMENT_MULTIPLE * d_track + slack
    force = FORCE_MULTIPLE * float(np.max(inst.vehicle.static_loads))
    x0 = np.abs(np.asarray(inst.x0, dtype=float))
    nd = len(x0)
    xlim = DISPLACEMENT_MULTIPLE * np.maximum(x0, d_track) + slack
    if sc.vehicle.kind == "ten_dof":  # upper DOFs: car (bounce, pitch), bogies (bounce, pitch)
        for car in range(inst.vehicle.n_upper // 6):  # one car, or several coupled
            pitch = [6 * car + 1, 6 * car + 3, 6 * car + 5]
            bounce = [6 * car, 6 * car + 2, 6 * car + 4]
            xlim[pitch] = DISPLACEMENT_MULTIPLE * max(float(np.max(x0[bounce])), d_track) \
                / sc.vehicle.l2
    if inst.vehicle.prescribed:
        xlim = np.full(nd, np.inf)
    return force, track, xlim


def describe(code: int, step: int, value: float, t: float) -> str:
    """The reason a diverged instance gives: what left its bound, when (step and time t [s]),
    with which value."""
    what = QUANTITIES.get(int(code), f"quantity {code}")
    shown = "non-finite" if not math.isfinite(value) else f"{value:.4g} {_UNITS.get(int(code), '')}".strip()
    return f"{what} out of bounds ({shown}) at step {step} (t = {t:.6g} s)"


def _explicit_limit(mass: float, stiffness: float, damping: float) -> float:
    """Largest stable step [s] of velocity Verlet (central differences) for a mass on a spring
    and a damper treated explicitly: dt < (2 / w) (sqrt(1 + z^2) - z), w^2 = k / m,
    z = c / (2 m w) (Belytschko and Hughes, Computational Methods for Transient Analysis,
    1983, ch. 2)."""
    if mass <= 0.0 or stiffness <= 0.0:
        return math.inf if damping <= 0.0 or mass <= 0.0 else 2.0 * mass / damping
    w = math.sqrt(stiffness / mass)
    z = damping / (2.0 * mass * w)
    return 2.0 / w * (math.sqrt(1.0 + z * z) - z)


@functools.lru_cache(maxsize=1024)
def _pad_on_rail_limit(mass: float, stiffness: float, damping: float, gamma: float,
                       beta: float) -> float:
    """Largest stable step [s] of the rail's implicit Newmark step (gamma, beta) under a pad
    whose spring and damper act explicitly, on the rail's Taylor predictor u + dt v +
    dt^2/2 a, v + dt a (tmem.engine step 3), for a rail point of ``mass`` on a held sleeper:
    the spectral radius of the one-DOF step's amplification matrix stays <= 1 below it.
    More restrictive than central differences' limit (_explicit_limit) for the same mass:
    the damper acts at the predicted velocity v + dt a."""
    def radius(dt: float) -> float:
        # state (u, v, a) -> the pad force on the predictor -> m a' = -P -> Newmark u', v'
        p = np.array([stiffness, stiffness * dt + damping,
                      0.5 * stiffness * dt * dt + damping * dt]) / mass
        a1 = -p
        u1 = np.array([1.0, dt, (0.5 - beta) * dt * dt]) + beta * dt * dt * a1
        v1 = np.array([0.0, 1.0, (1.0 - gamma) * dt]) + gamma * dt * a1
        return float(np.max(np.abs(np.linalg.eigvals(np.array([u1, v1, a1])))))

    if mass <= 0.0 or (stiffness <= 0.0 and damping <= 0.0):
        return math.inf
    # a bracket around central differences' limit (the scheme's is about half of it), then
    # bisection to 1e-6 relative
    guess = _explicit_limit(mass, stiffness, damping)
    lo, hi = 0.25 * guess, 2.0 * guess
    while radius(lo) > 1.0 + 1e-12:
        lo, hi = 0.25 * lo, lo
    while radius(hi) <= 1.0 + 1e-12:
        lo, hi = hi, 4.0 * hi
        if hi > 1.0:
            return math.inf
    while hi > lo * (1.0 + 1e-6):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if radius(mid) <= 1.0 + 1e-12 else (lo, mid)
    return lo


def explicit_dt_limit(sc: Scenario) -> tuple[float, str]:
    """Stability limit [s] of the explicit part and the sub-system that sets it.

    Each explicit mass is taken on all the springs and dampers that act on it with its
    neighbours held: a sleeper on pad and ballast (Eq. 1b), a ballast mass on ballast,
    subgrade and twice the shear coupling on each side (Eq. 1d: 2 y_b - y_l - y_r, the
    highest mode alternates), the upper vehicle DOFs on their suspensions, the wheel on its
    primary suspension and the Hertz spring linearised at the static load,
    dF/d delta = 3/2 F^(1/3) / G. And the rail under a pad: the pad acts on the rail
    explicitly, on the rail's apparent mass at a node (tmem.rail.apparent_mass, about half
    an element's mass: the limit shrinks with the element), by _pad_on_rail_limit. On the
    section 4.2 track with 0.25 m elements that is the tightest, 9.9e-5 s; measured: a run
    at 320 km/h diverged from 1.24e-4 s (a moving pad is at the worst point of an element
    for a few steps at a time), 1.17e-4 s at 50 km/h.
    """
    from .rail import apparent_mass
    from .vehicle import vehicle_system

    tr, num = sc.track, sc.numerics
    cases: list[tuple[float, str]] = []
    if tr.has_sleepers:
        cases.append((_explicit_limit(tr.m_s, tr.k1 + tr.k2, tr.c1 + tr.c2),
                      "sleeper on pad and ballast"))
        m_rail = apparent_mass(tr.rail, num.element_length)
        cases.append((_pad_on_rail_limit(m_rail, tr.k1, tr.c1, num.newmark_gamma,
                                         num.newmark_beta), "rail under a pad"))
    if tr.has_ballast_mass:
        cases.append((_explicit_limit(tr.m_b, tr.k2 + tr.k3 + 4.0 * tr.k_bs,
                                      tr.c2 + tr.c3 + 4.0 * tr.c_bs),
                      "ballast mass on ballast, subgrade and shear"))
    veh = vehicle_system(sc.vehicle)
    if not veh.prescribed:
        nq = veh.n_upper
        k_contact = 0.0
        if sc.contact.kind == "hertz":
            p = float(np.max(veh.static_loads))
            k_contact = 1.5 * p ** (1.0 / 3.0) / sc.contact.G
        else:
            k_contact = sc.contact.k_H
        for r in range(veh.n_dof):
            k = float(veh.K[r, r]) + (k_contact if r >= nq else 0.0)
            c = float(veh.C[r, r])
            label = "wheel on suspension and Hertz contact" if r >= nq else "vehicle body on its suspension"
            cases.append((_explicit_limit(float(veh.mass[r]), k, c), label))
    if not cases:
        return math.inf, "no explicit sub-system"
    return min(cases, key=lambda c: c[0])
