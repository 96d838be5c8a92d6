"""Timoshenko rail on a continuous damped Winkler foundation: the continuous-foundation rung
of the verification ladder (docs/model.md, "Verification ladder", rung 1).

Equations (downward positive, load ``q`` positive downward)::

    rho_A y_tt - kappa_GA (y_xx - psi_x) + k_f y + c_f y_t = q(x, t)          (W1)
    rho_I psi_tt - EI psi_xx - kappa_GA (y_x - psi)          = 0               (W2)

with foundation stiffness ``k_f`` [N/m^2] and damping ``c_f`` [N s/m^2] per unit length.

Steady state under a constant point load ``P`` moving at speed ``V``: in ``r = x - V t``
(``r > 0`` ahead of the load) put ``y, psi ~ exp(i k r)``, so that ``d/dx -> i k`` and
``d/dt -> -i k V``. (W2) gives ``psi = i k kappa_GA y / B`` and (W1) then ``y = P H(k)``::

    B(k) = (EI - rho_I V^2) k^2 + kappa_GA
    A(k) = (kappa_GA - rho_A V^2) k^2 + k_f - i c_f V k
    H(k) = B / (A B - (kappa_GA k)^2) = N(k) / D(k),   N = B,
    D(k) = C beta k^4 - i c_f V beta k^3 + (k_f beta - rho_A V^2 kappa_GA) k^2
           - i c_f V kappa_GA k + k_f kappa_GA,
    C = kappa_GA - rho_A V^2,  beta = EI - rho_I V^2,

    y(r) = (1 / 2 pi) int_{-inf}^{inf} P H(k) exp(i k r) dk
         = (P / pi) int_0^inf Re[H(k) exp(i k r)] dk            (H(-k) = conj H(k)).

``D`` is written out so that no ``kappa_GA^2`` terms cancel (they would for a stiff shear
``kappa_GA -> inf``, the Euler-Bernoulli limit, where ``D / kappa_GA -> EI k^4 - rho_A V^2 k^2
- i c_f V k + k_f``).

Free waves (``c_f = 0``, ``P = 0``, ``omega = V k``) obey the dispersion relation::

    (kappa_GA k^2 + k_f - rho_A omega^2)(EI k^2 + kappa_GA - rho_I omega^2) - (kappa_GA k)^2 = 0

and the critical speed is the minimum over ``k`` of the phase velocity ``omega / k`` of its
lower branch; for ``kappa_GA -> inf, rho_I -> 0`` it is Euler-Bernoulli's
``(4 k_f EI / rho_A^2)^(1/4)``.

The damping term ``c_f y_t = -c_f V y_r`` makes the wake trail: the deflection maximum lies
behind the load (``r < 0``) for ``V > 0``.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import quad, quad_vec
from scipy.optimize import minimize_scalar

from ..model import Rail

__all__ = [
    "critical_speed",
    "euler_critical_speed",
    "receptance",
    "steady_state_deflection",
]


def euler_critical_speed(EI: float, rho_A: float, k_f: float) -> float:
    """Critical speed [m/s] of an Euler-Bernoulli beam on a Winkler foundation:
    ``(4 k_f EI / rho_A^2)^(1/4)``."""
    return float((4.0 * k_f * EI / rho_A**2) ** 0.25)


def _lower_branch_speed_sq(rail: Rail, k_f: float, k: np.ndarray) -> np.ndarray:
    """Squared phase speed ``s = (omega / k)^2`` [m^2/s^2] of the lower dispersion branch.

    With ``omega = V k`` the dispersion relation is a quadratic ``a s^2 + b s + c = 0`` in
    ``s = V^2``; every coefficient is divided by ``kappa_GA`` so that nothing cancels in the
    stiff-shear limit. The lower root is taken in the cancellation-free form
    ``s = 2 c / (-b + sqrt(b^2 - 4 a c))`` (valid also for ``rho_I = 0``, ``a = 0``).
    """
    k2 = k * k
    gk = rail.kappa_GA
    a = rail.rho_A * rail.rho_I * k2 * k2 / gk
    b = -(rail.rho_A * k2 * (rail.EI * k2 / gk + 1.0) + rail.rho_I * k2 * (k2 + k_f / gk))
    c = rail.EI * k2 * k2 + k_f * rail.EI * k2 / gk + k_f
    disc = np.maximum(b * b - 4.0 * a * c, 0.0)
    return 2.0 * c / (-b + np.sqrt(disc))


def critical_speed(rail: Rail, k_f: float) -> float:
    """Critical speed [m/s] of a Timoshenko rail on a Winkler foundation ``k_f`` [N/m^2].

    The lowest speed at which an undamped moving constant load resonates: the minimum over
    the wavenumber ``k`` of the lower-branch phase velocity of free waves, from
    ``(kappa_GA k^2 + k_f - rho_A w^2)(EI k^2 + kappa_GA - rho_I w^2) - (kappa_GA k)^2 = 0``
    with ``w = V k``. Found by a log-spaced scan in ``k`` refined with a bounded scalar
    minimisation. If the phase speed keeps falling as ``k -> inf`` (very stiff foundation)
    the infimum is the lower of the shear and bending wave speeds
    ``sqrt(kappa_GA / rho_A)``, ``sqrt(EI / rho_I)``, which is then returned.
    """
    if k_f <= 0.0:
        raise ValueError(f"k_f must be positive, got {k_f}")
    k0 = (k_f / rail.EI) ** 0.25  # Euler-Bernoulli critical wavenumber [1/m]
    u = np.linspace(np.log(1e-4), np.log(1e7), 4001)  # ln(k / k0)
    s = _lower_branch_speed_sq(rail, k_f, k0 * np.exp(u))
    i = int(np.argmin(s))
    s_inf = rail.kappa_GA / rail.rho_A
    if rail.rho_I > 0.0:
        s_inf = min(s_inf, rail.EI / rail.rho_I)
    if i == len(u) - 1:
        return float(np.sqrt(s_inf))
    lo, hi = u[max(i - 1, 0)], u[min(i + 1, len(u) - 1)]
    res = minimize_scalar(
        lambda v: float(_lower_branch_speed_sq(rail, k_f, np.array(k0 * np.exp(v)))),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-12},
    )
    return float(np.sqrt(min(res.fun, s[i], s_inf)))


def _coefficients(rail: Rail, k_f: float, c_f: float, speed: float):
    """Polynomial coefficients (highest power first) of ``N / kappa_GA`` and
    ``D / kappa_GA`` (see the module docstring)."""
    gk = rail.kappa_GA
    v2 = speed * speed
    beta = rail.EI - rail.rho_I * v2
    C = gk - rail.rho_A * v2
    cv = c_f * speed
    num = np.array([beta / gk, 0.0, 1.0], dtype=complex)
    den = np.array(
        [
            C * beta / gk,
            -1j * cv * beta / gk,
            k_f * beta / gk - rail.rho_A * v2,
            -1j * cv,
            k_f,
        ],
        dtype=complex,
    )
    return num, den


def receptance(rail: Rail, k_f: float, c_f: float, speed: float, k) -> np.ndarray:
    """Moving-frame receptance ``H(k) = Y(k) / P`` [m^2/N] of the steady state (module
    docstring), for wavenumbers ``k`` [1/m] (array). ``H(-k) = conj(H(k))``."""
    num, den = _coefficients(rail, k_f, c_f, speed)
    k = np.asarray(k, dtype=float)
    return np.polyval(num, k) / np.polyval(den, k)


def _check(rail: Rail, k_f: float, c_f: float, speed: float) -> None:
    if k_f <= 0.0:
        raise ValueError(f"k_f must be positive, got {k_f}")
    if c_f < 0.0:
        raise ValueError(f"c_f must be >= 0, got {c_f}")
    if c_f == 0.0 and abs(speed) >= critical_speed(rail, k_f):
        raise ValueError(
            "undamped load at or above the critical speed: free waves are resonant "
            "and the steady state is not unique; give c_f > 0"
        )
    if rail.kappa_GA - rail.rho_A * speed**2 <= 0.0 or rail.EI - rail.rho_I * speed**2 <= 0.0:
        raise ValueError("speed at or above the rail's shear or bending wave speed")


def _deflection_residues(rail, k_f, c_f, speed, load, r):
    """Closed form of the Fourier integral by residues: ``H = N / D`` is rational with
    ``deg D - deg N = 2``, so for ``r > 0`` the contour closes in the upper half plane,
    ``y = i P sum_{Im k_j > 0} N(k_j) / D'(k_j) exp(i k_j r)``, and for ``r < 0`` in the
    lower one with the opposite sign."""
    num, den = _coefficients(rail, k_f, c_f, speed)
    roots = np.roots(den)
    scale = np.max(np.abs(roots))
    if np.any(np.abs(roots.imag) <= 1e-12 * scale):
        raise ValueError("pole on the real k-axis: no decaying steady state")
    res = np.polyval(num, roots) / np.polyval(np.polyder(den), roots)
    up = roots.imag > 0.0
    y = np.empty(r.shape)
    ahead = r >= 0.0
    ra, rb = r[ahead], r[~ahead]
    y[ahead] = np.real(
        1j * np.sum(res[up, None] * np.exp(1j * roots[up, None] * ra[None, :]), axis=0)
    )
    y[~ahead] = np.real(
        -1j * np.sum(res[~up, None] * np.exp(1j * roots[~up, None] * rb[None, :]), axis=0)
    )
    return load * y


def _deflection_quad(rail, k_f, c_f, speed, load, r, rtol):
    """Numerical Fourier integral ``y = (P / pi) int_0^inf Re[H exp(i k r)] dk``.

    The slowly decaying shear part of ``H`` (``~ 1 / (C k^2)``, the shear kink of the
    deflection under the load) is taken out analytically as
    ``H_s = 1 / (C (k^2 + a^2))`` whose transform is ``exp(-a |r|) / (2 a C)``; the
    remainder decays like ``k^-3`` (damped) or ``k^-4`` and is integrated adaptively
    (``scipy.integrate.quad_vec``, vectorised over ``r``) on ``[0, K]`` with the real
    parts of the poles of ``H`` as break points, ``K = 400 k_0``, ``k_0 = (k_f/EI)^(1/4)``.
    The neglected tail is below ``(k_0 / K)^3 ~ 2e-8`` of the peak.
    """
    num, den = _coefficients(rail, k_f, c_f, speed)
    C = rail.kappa_GA - rail.rho_A * speed**2
    k0 = (k_f / rail.EI) ** 0.25
    a = k0
    hs_coef = 1.0 / C
    y_shear = hs_coef * np.exp(-a * np.abs(r)) / (2.0 * a)

    def remainder(k):
        return np.polyval(num, k) / np.polyval(den, k) - hs_coef / (k * k + a * a)

    K = 400.0 * k0
    roots = np.roots(den)
    pts = np.abs(roots.real)
    pts = np.unique(np.concatenate([pts[(pts > 0.0) & (pts < K)], k0 * np.array([0.5, 2, 8, 32])]))
    # Absolute tolerance relative to the static deflection under the load (a lower bound
    # of the moving peak, and a smooth integral: no resonance to resolve).
    num0, den0 = _coefficients(rail, k_f, 0.0, 0.0)
    scale = quad(lambda k: (np.polyval(num0, k) / np.polyval(den0, k)).real, 0.0, np.inf)[0]
    scale /= np.pi
    # Narrow resonance peaks (light damping near the critical speed) need the break points;
    # the oscillation exp(i k r) needs about K |r| / pi intervals.
    limit = int(50_000 + 20 * K * (np.max(np.abs(r)) if r.size else 0.0))

    def integrand(k):
        return np.real(remainder(k) * np.exp(1j * k * r))

    val, _err = quad_vec(
        integrand,
        0.0,
        K,
        epsabs=rtol * scale * np.pi,
        epsrel=0.0,
        norm="max",
        points=pts,
        limit=limit,
    )
    return load * (y_shear + val / np.pi)


def steady_state_deflection(
    rail: Rail,
    k_f: float,
    c_f: float,
    speed: float,
    load: float,
    r,
    *,
    method: str = "quad",
    rtol: float = 1e-7,
) -> np.ndarray:
    """Steady-state rail deflection ``y(r)`` [m] under a constant point load.

    Parameters
    ----------
    rail : Timoshenko rail (``rho_A, EI, kappa_GA, rho_I``).
    k_f, c_f : foundation stiffness [N/m^2] (> 0) and damping [N s/m^2] (>= 0).
    speed : load speed V [m/s]; 0 gives the static solution.
    load : point load P [N], positive downward.
    r : array_like [m], ``r = x - V t``; ``r > 0`` is ahead of the load.
    method : ``"quad"`` (default) numerical Fourier integral, absolute accuracy about
        ``rtol`` times the static deflection under the load (cost grows with ``max |r|``:
        about 1 s for 1000 points within 5 m of the load, 5-10 s within 50 m);
        ``"residues"``: closed form by the residue theorem (milliseconds, exact up to the
        roots of a quartic); the two agree to about 1e-8 of the peak.

    Returns
    -------
    ndarray, shape of ``r`` [m], downward positive.

    Raises ``ValueError`` for an undamped load at or above ``critical_speed`` (no unique
    steady state) and at or above the rail's shear or bending wave speeds.
    """
    _check(rail, k_f, c_f, speed)
    r_arr = np.asarray(r, dtype=float)
    flat = r_arr.ravel()
    if method == "quad":
        y = _deflection_quad(rail, k_f, c_f, speed, load, flat, rtol)
    elif method == "residues":
        y = _deflection_residues(rail, k_f, c_f, speed, load, flat)
    else:
        raise ValueError(f"method must be 'quad' or 'residues', got {method!r}")
    return np.asarray(y, dtype=float).reshape(r_arr.shape)
