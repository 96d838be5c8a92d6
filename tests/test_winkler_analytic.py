"""Rung 1 of the verification ladder: Timoshenko rail on a damped Winkler foundation.

Checks tmem.analytic.winkler against closed forms (Euler-Bernoulli static and moving-load
solutions), an independent finite-difference solution of the static Timoshenko equations,
the residue-theorem evaluation of the same Fourier integral, and physical facts (equilibrium,
resonance at the critical speed, trailing wake with damping).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from tmem.model import Rail
from tmem.analytic.winkler import (
    critical_speed,
    euler_critical_speed,
    receptance,
    steady_state_deflection,
)

E_STEEL, RHO_STEEL = 2.1e11, 7850.0
RHO_A, EI = 60.64, 6.7557e6
# Table 3 rail: kappa G A from nu = 0.3, kappa = 0.4; rho I = rho * EI / E.
TABLE3_RAIL = Rail(
    rho_A=RHO_A,
    EI=EI,
    kappa_GA=0.4 * (E_STEEL / 2.6) * (RHO_A / RHO_STEEL),
    rho_I=RHO_STEEL * EI / E_STEEL,
)
EULER_RAIL = Rail(rho_A=RHO_A, EI=EI, kappa_GA=1e15, rho_I=0.0)
K_F = 2.0e8  # [N/m^2]
P = 1.0e5  # [N]


def euler_static(x, k_f=K_F, EI=EI, load=P):
    """Closed-form static deflection of an infinite Euler beam on a Winkler foundation."""
    beta = (k_f / (4.0 * EI)) ** 0.25
    ax = beta * np.abs(x)
    return load * beta / (2.0 * k_f) * np.exp(-ax) * (np.cos(ax) + np.sin(ax))


def fd_static_timoshenko(rail, k_f, load, length=200.0, h=0.005):
    """Static Timoshenko beam on a Winkler foundation by central finite differences.

    Unknowns y_i, psi_i at x_i = -length/2 + i h, clamped far ends. Equations (static W1, W2):
      -kGA (y'' - psi') + k_f y = P delta(x),   -EI psi'' - kGA (y' - psi) = 0,
    with the point load as P / h at the node x = 0. Returns (x, y, psi).
    """
    n = int(round(length / h)) + 1
    x = -length / 2 + h * np.arange(n)
    gk, ei = rail.kappa_GA, rail.EI
    i = np.arange(1, n - 1)
    Y = lambda j: j  # noqa: E731  (index of y_j)
    S = lambda j: n + j  # noqa: E731  (index of psi_j)
    rows, cols, vals = [], [], []

    def add(r, c, v):
        rows.append(r)
        cols.append(c)
        vals.append(np.broadcast_to(v, r.shape))

    # W1 at interior nodes
    add(Y(i), Y(i - 1), -gk / h**2)
    add(Y(i), Y(i), 2 * gk / h**2 + k_f)
    add(Y(i), Y(i + 1), -gk / h**2)
    add(Y(i), S(i + 1), gk / (2 * h))
    add(Y(i), S(i - 1), -gk / (2 * h))
    # W2 at interior nodes
    add(S(i), S(i - 1), -ei / h**2)
    add(S(i), S(i), 2 * ei / h**2 + gk)
    add(S(i), S(i + 1), -ei / h**2)
    add(S(i), Y(i + 1), -gk / (2 * h))
    add(S(i), Y(i - 1), gk / (2 * h))
    ends = np.array([0, n - 1])
    add(Y(ends), Y(ends), 1.0)
    add(S(ends), S(ends), 1.0)
    A = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(2 * n, 2 * n)
    )
    b = np.zeros(2 * n)
    i0 = int(np.argmin(np.abs(x)))
    b[Y(i0)] = load / h
    u = spla.spsolve(A.tocsc(), b)
    return x, u[:n], u[n:]


# --- (a) static Euler-Bernoulli limit -------------------------------------------------------


@pytest.mark.parametrize("method", ["quad", "residues"])
def test_static_euler_limit_matches_closed_form(method):
    """V = 0, kappa_GA -> inf, rho_I = 0: the Fourier integral reproduces
    w = P beta / (2k) exp(-beta|x|)(cos beta|x| + sin beta|x|) to 1e-5 of the peak."""
    x = np.linspace(-6.0, 6.0, 241)
    y = steady_state_deflection(EULER_RAIL, K_F, 0.0, 0.0, P, x, method=method)
    w = euler_static(x)
    assert np.max(np.abs(y - w)) < 1e-5 * w.max()


def test_static_euler_limit_far_field_and_sign():
    """The uplift ahead of/behind the load (first zero at beta|x| = 3 pi / 4) is reproduced."""
    beta = (K_F / (4.0 * EI)) ** 0.25
    x = np.array([3 * np.pi / 4 / beta, -3 * np.pi / 4 / beta, np.pi / beta])
    y = steady_state_deflection(EULER_RAIL, K_F, 0.0, 0.0, P, x)
    w0 = euler_static(0.0)
    assert abs(y[0]) < 1e-6 * w0 and abs(y[1]) < 1e-6 * w0
    assert y[2] < 0.0  # rail lifts up between 3 pi/4 and 7 pi/4


# --- (b) static Timoshenko: shear compliance, independent FD solution -----------------------


def test_static_timoshenko_exceeds_euler():
    """Shear adds compliance: with finite kappa_GA the deflection under the load is larger."""
    y_t = steady_state_deflection(TABLE3_RAIL, K_F, 0.0, 0.0, P, 0.0)
    y_e = steady_state_deflection(EULER_RAIL, K_F, 0.0, 0.0, P, 0.0)
    assert y_t > y_e * 1.01


def test_static_timoshenko_matches_finite_differences():
    """Static Timoshenko-on-Winkler: the Fourier integral against a central-difference
    solution (200 m beam, h = 0.005 m and 0.01 m). The FD error is O(h^2); Richardson
    extrapolation of the two grids agrees with the integral to 1e-5 of the peak, and the
    fine grid alone to 1e-4."""
    x1, y1, _ = fd_static_timoshenko(TABLE3_RAIL, K_F, P, h=0.01)
    x2, y2, psi2 = fd_static_timoshenko(TABLE3_RAIL, K_F, P, h=0.005)
    probe = np.array([-3.0, -1.5, -0.5, -0.1, 0.0, 0.1, 0.5, 1.0, 2.0])
    yi = steady_state_deflection(TABLE3_RAIL, K_F, 0.0, 0.0, P, probe)
    f1 = np.interp(probe, x1, y1)
    f2 = np.interp(probe, x2, y2)  # probes lie on both grids: no interpolation error
    peak = yi.max()
    err1 = np.max(np.abs(f1 - yi))
    err2 = np.max(np.abs(f2 - yi))
    assert err2 < 1e-4 * peak
    assert 3.0 < err1 / err2 < 5.0  # second order
    assert np.max(np.abs((4 * f2 - f1) / 3 - yi)) < 1e-5 * peak
    # the rotation is odd and the slope kinks: psi(0) = 0 by symmetry
    assert abs(np.interp(0.0, x2, psi2)) < 1e-9 * np.max(np.abs(psi2))


def test_static_equilibrium():
    """Foundation reaction balances the load: k_f int y dx = P (H(0) = 1/k_f)."""
    assert receptance(TABLE3_RAIL, K_F, 0.0, 0.0, 0.0) == pytest.approx(1.0 / K_F, rel=1e-12)
    x = np.linspace(-15.0, 15.0, 6001)
    y = steady_state_deflection(TABLE3_RAIL, K_F, 0.0, 0.0, P, x, method="residues")
    assert K_F * np.trapezoid(y, x) == pytest.approx(P, rel=1e-5)


# --- (c) resonance as V -> v_cr --------------------------------------------------------------


def test_undamped_euler_amplification_closed_form():
    """Euler beam, undamped: y(0) / y_static = 1 / sqrt(1 - (V / v_cr)^2)."""
    v_cr = euler_critical_speed(EI, RHO_A, K_F)
    y_st = euler_static(0.0)
    for alpha in (0.3, 0.6, 0.9):
        y0 = steady_state_deflection(EULER_RAIL, K_F, 0.0, alpha * v_cr, P, 0.0)
        assert y0 / y_st == pytest.approx(1.0 / np.sqrt(1.0 - alpha**2), rel=1e-5)


def test_undamped_response_grows_towards_critical_speed():
    """Timoshenko rail, undamped: the amplification under the load grows monotonically at
    0.3, 0.6, 0.9 v_cr, and the response stays symmetric (no damping, no wake)."""
    v_cr = critical_speed(TABLE3_RAIL, K_F)
    r = np.array([0.0, -0.7, 0.7])
    y_st = steady_state_deflection(TABLE3_RAIL, K_F, 0.0, 0.0, P, 0.0)
    ratios = []
    for alpha in (0.3, 0.6, 0.9):
        y = steady_state_deflection(TABLE3_RAIL, K_F, 0.0, alpha * v_cr, P, r)
        assert y[1] == pytest.approx(y[2], rel=1e-6)
        ratios.append(y[0] / y_st)
    assert 1.0 < ratios[0] < ratios[1] < ratios[2]
    assert ratios[2] > 1.5


def test_quad_agrees_with_residues_near_critical_damped():
    """Lightly damped load at 0.97 v_cr (sharp peak of H near k_0): the numerical Fourier
    integral and the residue closed form agree to 1e-6 of the peak."""
    v_cr = critical_speed(TABLE3_RAIL, K_F)
    r = np.linspace(-20.0, 10.0, 151)
    yq = steady_state_deflection(TABLE3_RAIL, K_F, 2.0e4, 0.97 * v_cr, P, r)
    yr = steady_state_deflection(TABLE3_RAIL, K_F, 2.0e4, 0.97 * v_cr, P, r, method="residues")
    assert np.max(np.abs(yq - yr)) < 1e-6 * np.max(np.abs(yr))


def test_undamped_supercritical_is_rejected():
    v_cr = critical_speed(TABLE3_RAIL, K_F)
    with pytest.raises(ValueError):
        steady_state_deflection(TABLE3_RAIL, K_F, 0.0, 1.01 * v_cr, P, 0.0)


# --- (d) damping gives a trailing wake -------------------------------------------------------


@pytest.mark.parametrize("rail", [EULER_RAIL, TABLE3_RAIL], ids=["euler", "timoshenko"])
@pytest.mark.parametrize("alpha", [0.5, 0.9, 1.2])
def test_damped_peak_lies_behind_the_load(rail, alpha):
    """With c_f > 0 and V > 0 the wake trails: the rail is more deflected behind the load than
    at the mirror point ahead, the maximum deflection lies behind the load (r < 0; for the
    Timoshenko rail the shear cusp under the load can pin it at r = 0 at moderate speed), and
    the foundation still balances the load (k_f int y dr = P), also above the critical speed."""
    v_cr = critical_speed(rail, K_F)
    c_f = 2.0 * 0.1 * np.sqrt(K_F * RHO_A)  # 10 % of critical foundation damping
    r = np.linspace(-3.0, 3.0, 1201)
    y = steady_state_deflection(rail, K_F, c_f, alpha * v_cr, P, r)
    r_peak = r[np.argmax(y)]
    if rail is EULER_RAIL or alpha > 0.8:
        assert r_peak < -0.01
    else:
        assert r_peak <= 0.0
    ahead = (r > 0.05) & (r < 1.0)
    assert np.all(y[ahead] < y[::-1][ahead])  # y(r) < y(-r) for 0.05 < r < 1
    x = np.linspace(-80.0, 40.0, 24001)
    yw = steady_state_deflection(rail, K_F, c_f, alpha * v_cr, P, x, method="residues")
    assert K_F * np.trapezoid(yw, x) == pytest.approx(P, rel=1e-4)


def test_speed_zero_is_static_with_damping():
    """Speed 0: damping has no effect; the result is the static solution."""
    r = np.linspace(-2.0, 2.0, 41)
    y0 = steady_state_deflection(TABLE3_RAIL, K_F, 0.0, 0.0, P, r)
    yc = steady_state_deflection(TABLE3_RAIL, K_F, 1e6, 0.0, P, r)
    assert np.array_equal(y0, yc)
    assert np.allclose(y0, y0[::-1], rtol=0, atol=1e-12 * y0.max())


# --- (e) critical speed -----------------------------------------------------------------------


def test_critical_speed_euler_limit():
    """kappa_GA -> inf, rho_I -> 0: v_cr -> (4 k_f EI / rho_A^2)^(1/4)."""
    v_e = euler_critical_speed(EI, RHO_A, K_F)
    assert critical_speed(EULER_RAIL, K_F) == pytest.approx(v_e, rel=1e-7)
    # convergence as the shear stiffness grows: the gap shrinks like 1 / kappa_GA
    gaps = [
        v_e - critical_speed(Rail(RHO_A, EI, gk, 0.0), K_F) for gk in (1e9, 1e10, 1e11)
    ]
    assert all(g > 0 for g in gaps)
    assert gaps[0] / gaps[1] == pytest.approx(10.0, rel=0.05)
    assert gaps[1] / gaps[2] == pytest.approx(10.0, rel=0.05)


def test_critical_speed_is_resonance_threshold():
    """At v_cr the undamped determinant D(k; V) gets a real root: none just below, one just
    above, located near the Euler critical wavenumber (k_f / EI)^(1/4)."""
    v_cr = critical_speed(TABLE3_RAIL, K_F)
    k = np.linspace(0.01, 50.0, 200_001)
    inv_h = lambda v: np.real(1.0 / receptance(TABLE3_RAIL, K_F, 0.0, v, k))  # noqa: E731
    assert np.all(inv_h(0.999 * v_cr) > 0.0)
    below = inv_h(1.001 * v_cr) < 0.0
    assert below.any()
    k_res = k[below].mean()
    assert 0.5 < k_res / (K_F / EI) ** 0.25 < 2.0


def test_critical_speed_table3_rail():
    """Table 3 rail on k_f = 2e8 N/m^2: Timoshenko v_cr lies below Euler's and below the
    shear wave speed sqrt(kappa_GA / rho_A) (golden numbers, computed by this module)."""
    v_e = euler_critical_speed(EI, RHO_A, K_F)
    v_t = critical_speed(TABLE3_RAIL, K_F)
    assert v_e == pytest.approx(1101.0587, rel=1e-7)
    assert v_t == pytest.approx(1049.5269, rel=1e-7)
    assert v_t < v_e < np.sqrt(TABLE3_RAIL.kappa_GA / RHO_A)
