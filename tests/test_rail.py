"""The moving-frame Timoshenko element and the global rail matrices."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from tmem import rail as rl
from tmem.model import Rail

RAIL = Rail(rho_A=60.64, EI=6.7557e6, kappa_GA=0.4 * 2.1e11 / 2.6 * 60.64 / 7850,
            rho_I=7850 * 6.7557e6 / 2.1e11)


@pytest.mark.parametrize("h", [0.1, 0.25, 0.6])
def test_element_exact_for_static_tip_load(h):
    """The interdependent element is exact in statics: a cantilever of one element deflects
    P h^3 / 3EI + P h / kappa_GA and rotates P h^2 / 2EI under a tip load (no locking even
    where shear dominates, Phi = 12 EI / (kappa GA h^2) up to ~27)."""
    em = rl.element_matrices(RAIL, h)
    y, psi = np.linalg.solve(em.K[2:, 2:], [1e5, 0.0])
    assert y == pytest.approx(1e5 * h**3 / (3 * RAIL.EI) + 1e5 * h / RAIL.kappa_GA, rel=1e-12)
    assert psi == pytest.approx(1e5 * h**2 / (2 * RAIL.EI), rel=1e-12)


def test_mass_matrix_carries_the_rail_mass():
    """Consistent mass: a rigid translation of an element has kinetic mass rho_A h."""
    em = rl.element_matrices(RAIL, 0.25)
    t = np.array([1.0, 0.0, 1.0, 0.0])
    assert t @ em.M @ t == pytest.approx(RAIL.rho_A * 0.25, rel=1e-12)


def test_convective_damping_is_skew_on_the_clamped_mesh():
    """The convective (gyroscopic) damping -2 V G and the Winkler damper's convective part
    are skew on the free DOFs once both ends are clamped: they neither feed nor drain energy.
    (With the end rotations free, G + G^T = rho_I at the front rotation: a negative damper.)"""
    mesh = rl.make_mesh(0.2, np.zeros(1), 10, 10)
    b = rl.rail_bands(RAIL, mesh)
    free = [i for i in range(mesh.n_dof) if i not in mesh.fixed_dofs]
    for band in (b.G, b.Wd):
        a = rl.band_to_dense(band)[np.ix_(free, free)]
        assert np.abs(a + a.T).max() < 1e-12 * np.abs(a).max()


@pytest.mark.parametrize("speed", [89.0, 630.0, 945.0])
def test_moving_frame_rail_has_no_growing_mode(speed):
    """Undamped moving-frame rail on a Winkler foundation below its critical speed
    (~1050 m/s): every eigenvalue of M u'' + C(V) u' + K(V) u = 0 has Re <= 0 (up to
    round-off), so nothing in the discretisation grows by itself."""
    mesh = rl.make_mesh(0.2, np.zeros(1), 10, 10)
    b = rl.rail_bands(RAIL, mesh)
    free = [i for i in range(mesh.n_dof) if i not in mesh.fixed_dofs]
    sub = np.ix_(free, free)
    M = rl.band_to_dense(b.M)[sub]
    C = rl.band_to_dense(b.damping(speed))[sub]
    K = rl.band_to_dense(b.stiffness(speed, k_f=2e8))[sub]
    n = len(free)
    A = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
    lam = sla.eigvals(A)
    assert lam.real.max() < 1e-6 * np.abs(lam).max()


def test_band_lu_solves_the_newmark_matrix():
    """The pivot-free banded LU of the (nonsymmetric) effective matrix solves it to
    round-off, against a dense solve."""
    mesh = rl.make_mesh(0.25, np.array([0.0, 2.5, 18.0, 20.5]), 15, 15)
    b = rl.rail_bands(RAIL, mesh)
    dt = 2e-5
    A = rl.apply_fixed(b.stiffness(88.9) + b.M / (0.25 * dt**2) + 2 / dt * b.damping(88.9),
                       mesh.fixed_dofs)
    x = np.random.default_rng(1).standard_normal(mesh.n_dof)
    sol = rl.band_solve(rl.band_lu(A), x)
    np.testing.assert_allclose(sol, np.linalg.solve(rl.band_to_dense(A), x), rtol=1e-9,
                               atol=1e-9 * np.abs(sol).max())


def test_effective_matrix_is_stiffness_plus_mass_and_damping():
    """RailBands.effective (the batch's stack, in powers of the speed) is K(V) + a0 M +
    a1 C(V) to round-off: scalars, a stack of speeds with shared constants, and per-instance
    Winkler coefficients and constants, on a mesh with absorbing layers."""
    mesh = rl.make_mesh(0.25, np.array([0.0, 2.5, 18.0, 20.5]), 3, 3, 6.0, 15000.0)
    b = rl.rail_bands(RAIL, mesh)
    assert np.abs(b.A).max() > 0 and np.abs(b.Ad).max() > 0
    a0, a1 = 1.0 / (0.25 * 4e-5**2), 2.0 / 4e-5
    col = lambda xs: np.array(xs, dtype=float)[:, None, None]  # noqa: E731
    V = col([60.0, 80.0, 97.0])
    cases = [(88.9, a0, a1, 0.0, 0.0), (V, a0, a1, 0.0, 0.0),
             (V, col([a0, 2 * a0, 3 * a0]), col([a1, 2 * a1, 3 * a1]),
              col([1e7, 2e7, 0.0]), col([1e4, 0.0, 3e4]))]
    for speed, c0, c1, kf, cf in cases:
        ref = b.stiffness(speed, kf, cf) + c0 * b.M + c1 * b.damping(speed, cf)
        np.testing.assert_allclose(b.effective(speed, c0, c1, kf, cf), ref, rtol=0,
                                   atol=1e-14 * np.abs(ref).max())


@pytest.mark.parametrize("h", [0.05, 0.25, 0.6])
def test_in_element_compliance_slope_is_the_derivative_of_the_compliance(h):
    """The analytic dg/dr equals central differences of g(xi); at the nodes it tends to
    +-1 / kappa_GA plus the bending part (the shear kink of a point force next to a clamp)."""
    xi = np.linspace(0.05, 0.95, 19)
    d = 1e-6
    g = lambda x: rl.in_element_compliance(x, h, RAIL.EI, RAIL.kappa_GA)  # noqa: E731
    fd = (g(xi + d) - g(xi - d)) / (2 * d * h)
    slope = rl.in_element_compliance_slope(xi, h, RAIL.EI, RAIL.kappa_GA)
    assert np.allclose(slope, fd, rtol=1e-6, atol=1e-8 / RAIL.kappa_GA)
    assert rl.in_element_compliance_slope(0.0, h, RAIL.EI, RAIL.kappa_GA) == pytest.approx(
        1.0 / RAIL.kappa_GA, rel=1e-9)
    assert rl.in_element_compliance_slope(1.0, h, RAIL.EI, RAIL.kappa_GA) == pytest.approx(
        -1.0 / RAIL.kappa_GA, rel=1e-9)


@pytest.mark.parametrize("h", [0.1, 0.25])
def test_pad_point_rate_is_continuous_as_a_pad_crosses_a_node(h):
    """A pad fixed to the track slides through the moving mesh; the rail point it meets is
    w = N(r) u + g(r) F (F: the point force there, g the in-element compliance). Along the
    pad's path the point moves at dw/dr = N du/dr + dN/dr u + dg/dr F, which is what the pad
    damper must see. Quasi-statically (u(r) the static rail under the force at r) w(r) is
    the exact deflection under a point force (the elements are exact in statics), smooth
    where the force crosses a node: the
    one-sided slopes of w agree and equal that formula on either side; the element part
    N u alone has a kink there (its slopes differ by the order of F / kappa_GA), which the
    dg/dr F term removes."""
    mesh = rl.make_mesh(h, np.zeros(1), 6, 6)
    b = rl.rail_bands(RAIL, mesh)
    K = rl.band_to_dense(b.stiffness(0.0))  # bare rail clamped at both ends: exact statics
    free = [i for i in range(mesh.n_dof) if i not in mesh.fixed_dofs]
    Kinv = np.linalg.inv(K[np.ix_(free, free)])
    F = 5e4
    node = mesh.n_dof // 4  # a node between the rear end and the wheel
    args = (h, RAIL.EI, RAIL.kappa_GA)

    def state(e, xi):
        """u under the force at (element e, xi); N u and w there; formula for dw/dr."""
        ny, dny = rl.deflection_shape(xi, h, b.phi)
        dofs = slice(2 * e, 2 * e + 4)
        f = np.zeros(mesh.n_dof)
        f[dofs] = ny * F
        u = np.zeros(mesh.n_dof)
        u[free] = Kinv @ f[free]
        du = np.zeros(mesh.n_dof)  # d u / dr
        fr = np.zeros(mesh.n_dof)
        fr[dofs] = dny * F
        du[free] = Kinv @ fr[free]
        nu = ny @ u[dofs]
        rate = ny @ du[dofs] + dny @ u[dofs] + rl.in_element_compliance_slope(xi, *args) * F
        return nu, nu + rl.in_element_compliance(xi, *args) * F, rate

    d = 1e-6
    nu0, w0, rate_behind = state(node - 1, 1.0)
    _, _, rate_ahead = state(node, 0.0)
    nu_b, w_b, _ = state(node - 1, 1.0 - d)
    nu_a, w_a, _ = state(node, d)
    slope_w_behind, slope_w_ahead = (w0 - w_b) / (d * h), (w_a - w0) / (d * h)
    kink = (nu_a - nu0) / (d * h) - (nu0 - nu_b) / (d * h)
    scale = F / RAIL.kappa_GA
    assert 0.3 < abs(kink) / scale < 3.0
    assert abs(slope_w_ahead - slope_w_behind) < 1e-4 * scale
    assert abs(rate_ahead - rate_behind) < 1e-9 * scale
    assert abs(rate_ahead - slope_w_ahead) < 1e-4 * scale


def test_absorbing_layers_are_graded_mass_proportional_damping():
    """The layers' damping matrix is alpha(r) times the rail's mass density, nowhere else: a
    uniform translation y = 1 (exactly representable: Ny sums to 1, Npsi to 0) dissipates like
    a mass rho_A over the layers, int alpha rho_A dr = rho_A alpha_max L / 4 per layer (cubic
    grading); the convective part Ad vanishes on it (no gradient); both are zero in the
    rows between the layers; alpha rises from 0 at the layers' inner edges to alpha_max at
    the clamped ends."""
    mesh = rl.make_mesh(0.2, np.array([0.0, 2.4]), 5.0, 5.0, 6.0, 15000.0)
    assert mesh.n_layer == 30 and mesh.layer_length == pytest.approx(6.0)
    b = rl.rail_bands(RAIL, mesh)
    A, Ad = rl.band_to_dense(b.A), rl.band_to_dense(b.Ad)
    y = np.zeros(mesh.n_dof)
    y[0::2] = 1.0
    assert y @ A @ y == pytest.approx(2 * RAIL.rho_A * 15000.0 * 6.0 / 4, rel=1e-12)
    assert np.abs(Ad @ y).max() < 1e-9 * np.abs(A @ y).max()
    inner = slice(2 * mesh.n_layer + 2, mesh.n_dof - 2 * mesh.n_layer - 2)
    assert not A[inner].any() and not Ad[inner].any()
    r = mesh.node_r()
    alpha = mesh.damping_rate(r)
    assert alpha[0] == alpha[-1] == 15000.0
    assert alpha[mesh.n_layer] == alpha[-1 - mesh.n_layer] == 0.0
    assert np.all(np.diff(alpha[: mesh.n_layer + 1]) < 0)
    assert rl.make_mesh(0.2, np.zeros(1), 5.0, 5.0).n_layer == 0  # no layer unless asked


def test_compiled_band_factors_are_the_numpy_ones():
    """The batch's compiled factorisation (tmem.engine.kernels.band_lu_stack) gives the
    factors of rail.band_lu bitwise, and its solve (band_solve_stack) rail.band_solve's
    solution to an ulp, on a stack of Newmark matrices at different speeds."""
    from tmem.engine.kernels import band_lu_stack, band_solve_stack

    mesh = rl.make_mesh(0.25, np.array([0.0, 2.5, 18.0, 20.5]), 3, 3)
    b = rl.rail_bands(RAIL, mesh)
    dt = 4e-5
    V = np.array([60.0, 80.0, 97.0])[:, None, None]
    keff = rl.apply_fixed(b.stiffness(V) + b.M / (0.25 * dt**2) + 2 / dt * b.damping(V),
                          mesh.fixed_dofs)
    lu = band_lu_stack(keff)
    np.testing.assert_array_equal(lu, rl.band_lu(keff))
    rhs = np.random.default_rng(3).normal(size=(3, 2, mesh.n_dof))
    np.testing.assert_allclose(band_solve_stack(lu, rhs), rl.band_solve(lu[:, None], rhs),
                               rtol=1e-13, atol=0.0)


@pytest.mark.parametrize("h", [0.25, 0.6])
def test_in_element_inertia_is_the_local_fields_rate_along_the_track(h):
    """The moving-field inertia of a pad's in-element deflection (tmem.rail, "Pads moving
    through the elements"): m1 and n1, which local_inertia_polynomials computes by parts
    as polynomials, equal the integrals of the local field's rate along the track taken
    directly, by central differences of the split-element solution shifted with the pad
    (Delta = d/ds + d/dxi), at points inside the element; the local field is the in-element
    compliance at the pad; the deflection DOFs' rows are cubics."""
    coef = rl.local_inertia_polynomials(RAIL, h)
    phi = 12.0 * RAIL.EI / (RAIL.kappa_GA * h * h)
    gx, gw = np.polynomial.legendre.leggauss(16)
    eps = 1e-6
    for xi in (0.13, 0.5, 0.77):
        y, _ = rl.local_field(RAIL, h, xi, np.array([xi]))
        assert y[0] == pytest.approx(rl.in_element_compliance(xi, h, RAIL.EI, RAIL.kappa_GA),
                                     rel=1e-12)
        s = np.concatenate([0.5 * xi * (gx + 1.0), xi + 0.5 * (1.0 - xi) * (gx + 1.0)])
        w = np.concatenate([0.5 * xi * gw, 0.5 * (1.0 - xi) * gw])
        yp, pp = rl.local_field(RAIL, h, xi + eps, s + eps)
        ym, pm = rl.local_field(RAIL, h, xi - eps, s - eps)
        dy, dp = (yp - ym) / (2 * eps), (pp - pm) / (2 * eps)
        ny, dny, npsi, dnpsi = rl.shape_functions(s, h, phi)
        m1 = h * (RAIL.rho_A * (w * dy) @ ny + RAIL.rho_I * (w * dp) @ npsi)
        n1 = h * (RAIL.rho_A * (w * dy) @ dny + RAIL.rho_I * (w * dp) @ dnpsi)
        got = rl.local_inertia(np.array([xi]), coef)[0]
        np.testing.assert_allclose(got[:4], m1, rtol=0, atol=1e-6 * np.abs(m1).max())
        np.testing.assert_allclose(got[4:], n1, rtol=0, atol=1e-6 * np.abs(n1).max())
        cub = rl.local_inertia(np.array([xi]), rl.local_inertia_deflection(RAIL, h))[0]
        np.testing.assert_allclose(cub, got[[0, 2, 4, 6]], rtol=0,
                                   atol=1e-10 * np.abs(got).max())
