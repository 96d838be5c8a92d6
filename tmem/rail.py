"""Moving-frame finite elements for the Timoshenko rail.

With r = x - V t, the rail equations (Eq. 1a-1b without supports) become

    rho_A (y_tt - 2 V y_rt + V^2 y_rr) - kappa_GA (y_rr - psi_r) = q
    rho_I (psi_tt - 2 V psi_rt + V^2 psi_rr) - EI psi_rr - kappa_GA (y_r - psi) = 0

Galerkin with the *interdependent interpolation* element (cubic deflection, quadratic
rotation, both depending on Phi = 12 EI / (kappa_GA h^2)) gives constant matrices: it is free
of shear locking and exact for static nodal loads (Friedman & Kosmatka 1993).

    M  = int rho_A Ny Ny^T + rho_I Npsi Npsi^T                      mass
    K  = int EI Npsi' Npsi'^T + kappa_GA (Ny' - Npsi)(Ny' - Npsi)^T   stiffness
    G  = int rho_A Ny Ny'^T + rho_I Npsi Npsi'^T                     -> damping  -2 V G
    Kc = int rho_A Ny' Ny'^T + rho_I Npsi' Npsi'^T                   -> stiffness -V^2 Kc

(the convective terms integrated by parts; boundary terms cancel between elements and vanish at
the clamped ends, which keeps -2 V G skew: the convective terms neither feed nor drain energy). A continuous Winkler foundation k_f, c_f adds k_f W + c_f W to K, C and the
convective part of its damper, -c_f V Wd, to K, with W = int Ny Ny^T, Wd = int Ny Ny'^T.

Global DOFs are node-ordered [y_0, psi_0, y_1, psi_1, ...]; every global matrix is banded with
half-bandwidth 3 and stored as ``band[p, 3 + q - p] = A[p, q]``, shape (n_dof, 7).

Absorbing layers. The truncated segment stands for an infinite track, but its clamped ends
reflect every wave that reaches them; where the track is lightly damped the reflections build
standing waves and the contact force becomes a property of the cut. So the outermost
``absorbing_length`` of the mesh at each end is an absorbing layer: a damper fixed to the track
(like the Winkler damper above, it sees the rail's velocity relative to the track,
dy/dt|x = y_t - V y_r), mass-proportional,

    f = -alpha(r) (rho_A dy/dt|x, rho_I dpsi/dt|x),   alpha = alpha_max (depth / L)^3,

rising from zero at the layer's inner edge to alpha_max at the clamped end, and the same rate
damps the sleepers and ballast masses inside the layer (their velocities are already those
relative to the track). It adds A = int alpha (rho_A Ny Ny^T + rho_I Npsi Npsi^T) to C and its
convective part -V Ad (Ad = int alpha (rho_A Ny Ny'^T + rho_I Npsi Npsi'^T)) to K; the moving
frame's own convective terms (-2 V G, -V^2 Kc) are unchanged. Why this and not the others:

* a damper fixed to the track dissipates energy of every wave (any frequency seen from the
  track) and none of the steady state in statics, so the static equilibrium (at V = 0) is
  exact and the layer's force in the steady moving state, alpha rho_A V y_r, acts only where
  the deflection basin has decayed to nothing;
* mass-proportional damping slows all wave components at the same rate alpha / 2 in time, so
  with group velocities of 10^2-10^3 m/s a few metres of layer take out the bending waves of
  the roughness band (0.1-5 kHz) on the way in and out; the cubic grading keeps the impedance
  change per wavelength small, which is what reflects at the layer's edge;
* dashpot boundaries are exact for one wave type and frequency only (Timoshenko rails on
  discrete supports are dispersive, with two branches), and a perfectly matched layer in the
  moving coordinate would need complex coordinate stretching of the convective terms and
  auxiliary fields for the sleepers: more state per instance for no measured gain.

Pads moving through the elements. A pad inside an element meets the rail at
w = N u - g P (``in_element_compliance``): the nodal field plus the field of the element
clamped at both ends under the pad force, l(r) = -P gamma(s; xi) (``local_field``). That
makes the statics exact, not the dynamics: the kink of l stays with the pad in the track,
but the element's ends move past it, so l changes at every point of the element as the pad
slides through, and its material rate, with Delta = d/ds + d/dxi (both s and xi move at
-V/h), is Dl/Dt = -P' gamma + (V / h) P Delta gamma. The nodal field alone misses that
motion's inertia, which the Galerkin equations of the element's DOFs take as the load
-(dp_a/dt + V q_a) with the momentum p_a = (V / h) P m1_a(xi) and q_a = (V / h) P n1_a(xi)
(``local_inertia_polynomials``: m1 against N, n1 against dN/dr). The engine and the
reference path apply (a) the change of p over each step, whose jump when a pad crosses a
node (its momentum passes to the next element's DOFs) is an impulse, plus V q; (b) only the
deflection DOFs' rows, cubics in xi (``local_inertia_deflection``: the rotation DOFs'
moments, of degree 8, take the moving-load error below from 0.60 % to 0.57 % only, at four
times the cost); (c) not the P' gamma part of the rate, smaller by about h over the length
on which P changes (its explicit difference made the step unstable); and (d) a weight
1 - x^3 across the absorbing layers (x the depth into the layer, 0 to 1, reached one
element before the clamped end), so that the sleepers enter and leave the segment without
momentum. Under a moving load at 320 km/h this takes the error of the rail's deflection
between the sleepers on 0.25 m elements from 2.3 % to 0.6 %, and on the default Monte
Carlo's samples the mesh error of the peak from 0.38 % to 0.08 % at most (docs/model.md,
"Pads moving through the elements").

The rail part is implicit (in the Newmark effective matrix), the sleepers' and ballast masses'
part trapezoidal in their new velocity, so no alpha makes the step unstable. Default 6 m and
15000 /s: the receptance at the wheel of a lightly damped track is within 2 % of the infinite
track's from 100 Hz to 5 kHz, and a pulse loses more than 99 % of its energy to the layers
(docs/absorbing_ends.md, tests/test_absorbing_ends.py).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .model import Numerics, Rail

HALF_BAND = 3
BAND = 2 * HALF_BAND + 1


def shape_functions(xi: np.ndarray, h: float, phi: float):
    """Deflection and rotation shape functions of the interdependent interpolation element.

    xi : ndarray, shape (m,), local coordinate in [0, 1]; h [m] element length; phi = 12 EI /
    (kappa_GA h^2). Returns Ny, dNy/dr, Npsi, dNpsi/dr, each shape (m, 4), for the element
    DOFs [y1, psi1, y2, psi2].
    """
    xi = np.asarray(xi, dtype=float)
    c = 1.0 / (1.0 + phi)
    x2, x3 = xi * xi, xi * xi * xi
    ny = c * np.stack(
        [
            2 * x3 - 3 * x2 - phi * xi + 1 + phi,
            h * (x3 - (2 + phi / 2) * x2 + (1 + phi / 2) * xi),
            -2 * x3 + 3 * x2 + phi * xi,
            h * (x3 - (1 - phi / 2) * x2 - (phi / 2) * xi),
        ],
        axis=-1,
    )
    dny = (c / h) * np.stack(
        [
            6 * x2 - 6 * xi - phi,
            h * (3 * x2 - (4 + phi) * xi + (1 + phi / 2)),
            -6 * x2 + 6 * xi + phi,
            h * (3 * x2 - (2 - phi) * xi - phi / 2),
        ],
        axis=-1,
    )
    npsi = c * np.stack(
        [
            (6 / h) * (x2 - xi),
            3 * x2 - (4 + phi) * xi + 1 + phi,
            -(6 / h) * (x2 - xi),
            3 * x2 - (2 - phi) * xi,
        ],
        axis=-1,
    )
    dnpsi = (c / h) * np.stack(
        [
            (6 / h) * (2 * xi - 1),
            6 * xi - (4 + phi),
            -(6 / h) * (2 * xi - 1),
            6 * xi - (2 - phi),
        ],
        axis=-1,
    )
    return ny, dny, npsi, dnpsi


def in_element_compliance_and_slope(xi, h: float, EI: float, kappa_GA: float):
    """g(xi) and dg/dr (``in_element_compliance`` and ``_slope``), as one rational function (the engine compiles the same function, :func:`compliance_terms`).

    The element split at a = xi h, b = h - a into two interdependent elements, clamped at
    the outer ends: with c = 12 EI / kappa_GA, A = a (a^2 + c), B = b (b^2 + c), the load
    point's stiffness matrix is EI / (A B) [[12 (A + B), 6 (b A - a B)],
    [6 (b A - a B), (4a^2 + c) B + (4b^2 + c) A]] (deflection, rotation) and
    g = (K^-1)_11 = A B S / (EI Q) with S = (4a^2 + c) B + (4b^2 + c) A and
    Q = 12 (A + B) S - 36 (b A - a B)^2. No singularity at the nodes (g = 0 there)."""
    return compliance_terms(np.asarray(xi, dtype=float), h, EI, kappa_GA)


def compliance_terms(xi, h, EI, kGA):
    """The arithmetic of :func:`in_element_compliance_and_slope` (no NumPy calls): the
    Taichi kernels compile this very function (``ti.func(compliance_terms)``)."""
    c = 12.0 * EI / kGA
    a = xi * h
    b = h - a
    A = a * (a * a + c)
    B = b * (b * b + c)
    Ad = 3.0 * a * a + c  # d/dr with da/dr = 1, db/dr = -1
    Bd = -(3.0 * b * b + c)
    ta = 4.0 * a * a + c
    tb = 4.0 * b * b + c
    S = ta * B + tb * A
    Sd = 8.0 * a * B + ta * Bd - 8.0 * b * A + tb * Ad
    m = b * A - a * B
    md = b * Ad - a * Bd - A - B
    Q = 12.0 * (A + B) * S - 36.0 * m * m
    Qd = 12.0 * ((Ad + Bd) * S + (A + B) * Sd) - 72.0 * m * md
    iq = 1.0 / (Q * EI)
    g = A * B * S * iq
    return g, ((Ad * B + A * Bd) * S + A * B * Sd - g * EI * Qd) * iq


def in_element_compliance(xi, h: float, EI: float, kappa_GA: float):
    """Local compliance g(xi) [m/N] of a point force inside an element.

    The cubic deflection of the element cannot represent the kink of the exact Timoshenko
    deflection under a point force inside it. The missing part is the deflection at the
    force of the element *clamped at both ends*: g = 1 / (stiffness of the load point), found
    exactly by splitting the element at xi into two interdependent elements (exact in statics)
    and condensing their clamped ends. Zero at the nodes. A pad force P applied at xi then
    meets the rail at N(xi)^T u - g(xi) P (docs/model.md, "Point forces inside elements").
    """
    return in_element_compliance_and_slope(xi, h, EI, kappa_GA)[0]


def in_element_compliance_slope(xi, h: float, EI: float, kappa_GA: float):
    """dg/dr [1/N] of ``in_element_compliance`` along the element (r = xi h), analytic.

    A pad that stays at a fixed place of the track moves through the moving mesh at dr/dt = -V,
    so the rail point it meets, w = N(xi)^T u - g(xi) P, moves at
    dw/dt = N^T du/dt - V (dN/dr)^T u + V (dg/dr) P: the pad damper must see this rate of the
    same w its spring sees. In statics (u following the load) w is the exact deflection under
    the pad and smooth as the pad crosses a node, where dN/dr u jumps (the element's shear
    strain is constant per element) and dg/dr = +-1/(kappa G A) jumps with it.
    """
    return in_element_compliance_and_slope(xi, h, EI, kappa_GA)[1]


def local_field(rail: Rail, h: float, xi: float, s: np.ndarray):
    """The rail's deflection and rotation at element coordinates ``s`` (array in [0, 1]) of
    an element of length ``h`` clamped at both ends, under a unit downward force at
    ``xi`` (0 < xi < 1): the part of the exact static deflection under a pad that the
    element's nodal shapes miss (its value at the force is ``in_element_compliance``).
    Exact, by the split at the force into two elements (as there), whose shape functions
    are exact static solutions."""
    a, b = xi * h, (1.0 - xi) * h
    Ka, Kb = element_matrices(rail, a).K, element_matrices(rail, b).K
    d, th = np.linalg.solve(Ka[2:, 2:] + Kb[:2, :2], [1.0, 0.0])
    s = np.asarray(s, dtype=float)
    y, psi = np.zeros_like(s), np.zeros_like(s)
    c = 12.0 * rail.EI / rail.kappa_GA
    for part, length, loc, dofs in ((s <= xi, a, s * h / a, (0.0, 0.0, d, th)),
                                    (s > xi, b, (s * h - a) / b, (d, th, 0.0, 0.0))):
        if part.any():
            ny, _, npsi, _ = shape_functions(loc[part], length, c / length ** 2)
            y[part], psi[part] = ny @ np.array(dofs), npsi @ np.array(dofs)
    return y, psi


LOCAL_INERTIA_DEGREE = 8  # the tables below are polynomials in xi of this degree (exactly)


def local_inertia_polynomials(rail: Rail, h: float) -> np.ndarray:
    """Coefficients (8, LOCAL_INERTIA_DEGREE + 1), power basis in xi (lowest first), of
    m1_a(xi) (rows 0-3) and n1_a(xi) (rows 4-7), a the element DOF [y1, psi1, y2, psi2]:
    the moving-field inertia of a pad's in-element deflection (module docstring, "Pads
    moving through the elements").

    With gamma(s, xi) and psi_gamma the element's clamped field under a unit force at xi
    (``local_field``) and Delta = d/ds + d/dxi (the derivative along the track, which the
    kink at s = xi moves with), m1_a = h int (rho_A Ny_a Delta gamma + rho_I Npsi_a Delta
    psi_gamma) ds and n1_a the same with dNy_a/dr, dNpsi_a/dr. Computed exactly by parts:
    m1 = A' - h B, n1 = B' - h C with A, B, C the integrals of gamma against N, dN/dr and
    d2N/dr2 (gamma and psi_gamma vanish at the clamped ends), which are polynomials in xi
    of degree 8: fitted on 24 Chebyshev points, they are exact to round-off."""
    phi = 12.0 * rail.EI / (rail.kappa_GA * h * h)
    deg = LOCAL_INERTIA_DEGREE
    npts = 2 * deg + 8
    xis = 0.5 * (1.0 - np.cos((np.arange(npts) + 0.5) * np.pi / npts))
    gx, gw = np.polynomial.legendre.leggauss(12)
    c = 1.0 / (1.0 + phi)
    abc = np.zeros((npts, 3, 4))
    for k, xi in enumerate(xis):
        s = np.concatenate([0.5 * xi * (gx + 1.0), xi + 0.5 * (1.0 - xi) * (gx + 1.0)])
        w = np.concatenate([0.5 * xi * gw, 0.5 * (1.0 - xi) * gw])
        y, psi = local_field(rail, h, xi, s)
        ny, dny, npsi, dnpsi = shape_functions(s, h, phi)
        one = np.ones_like(s)
        d2ny = (c / h ** 2) * np.stack([12 * s - 6, h * (6 * s - (4 + phi)), 6 - 12 * s,
                                        h * (6 * s - (2 - phi))], axis=-1)
        d2npsi = (c / h ** 2) * np.stack([12 / h * one, 6 * one, -12 / h * one, 6 * one], axis=-1)
        for j, (Ny, Npsi) in enumerate(((ny, npsi), (dny, dnpsi), (d2ny, d2npsi))):
            abc[k, j] = h * (rail.rho_A * (w * y) @ Ny + rail.rho_I * (w * psi) @ Npsi)
    P = np.polynomial.Polynomial
    out = np.zeros((8, deg + 1))
    for a in range(4):
        A, B, C = (P.fit(xis, abc[:, j, a], deg, domain=[0, 1], window=[0, 1]) for j in range(3))
        for row, poly in ((a, A.deriv() - h * B), (4 + a, B.deriv() - h * C)):
            out[row, : len(poly.coef)] = poly.coef
    return out


def local_inertia_deflection(rail: Rail, h: float) -> np.ndarray:
    """Coefficients (4, 4), power basis in xi (lowest first), of m1_0, m1_2, n1_0, n1_2: the
    rows of ``local_inertia_polynomials`` on the element's deflection DOFs, the part the
    engine and the reference path apply. They are cubics (the higher coefficients vanish
    to round-off, which this checks); the rotation DOFs' rows are of degree 8 and are left
    out (module docstring, "Pads moving through the elements")."""
    full = local_inertia_polynomials(rail, h)[[0, 2, 4, 6]]
    if np.abs(full[:, 4:]).max() > 1e-9 * np.abs(full).max():
        raise AssertionError("the deflection rows of the in-element inertia are not cubics")
    return np.ascontiguousarray(full[:, :4])


def local_inertia(xi, coef: np.ndarray) -> np.ndarray:
    """The polynomials of the rows of ``coef`` (power basis in xi, lowest first) at ``xi``
    (array): shape (..., rows), by Horner as in the engine."""
    xi = np.asarray(xi, dtype=float)[..., None]
    val = np.zeros(xi.shape[:-1] + (coef.shape[0],))
    for c in coef.T[::-1]:
        val = val * xi + c
    return val


def deflection_shape(xi: float, h: float, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """Ny and dNy/dr at one point, each shape (4,): how a point force enters the element."""
    ny, dny, _, _ = shape_functions(np.array([xi]), h, phi)
    return ny[0], dny[0]


@dataclass(frozen=True)
class ElementMatrices:
    """4x4 element matrices (see module docstring); all for one element of length ``h``."""

    h: float
    phi: float
    M: np.ndarray
    K: np.ndarray
    G: np.ndarray
    Kc: np.ndarray
    W: np.ndarray
    Wd: np.ndarray
    load: np.ndarray  # int Ny, shape (4,): consistent nodal load of a unit distributed load


def element_matrices(rail: Rail, h: float) -> ElementMatrices:
    """Element matrices by 8-point Gauss quadrature (exact: integrands are polynomials of
    degree <= 6)."""
    phi = 12.0 * rail.EI / (rail.kappa_GA * h * h)
    gx, gw = np.polynomial.legendre.leggauss(8)
    xi = 0.5 * (gx + 1.0)
    w = 0.5 * h * gw
    ny, dny, npsi, dnpsi = shape_functions(xi, h, phi)

    def integ(a, b, coef=1.0):
        return coef * np.einsum("q,qi,qj->ij", w, a, b)

    gam = dny - npsi
    return ElementMatrices(
        h=h,
        phi=phi,
        M=integ(ny, ny, rail.rho_A) + integ(npsi, npsi, rail.rho_I),
        K=integ(dnpsi, dnpsi, rail.EI) + integ(gam, gam, rail.kappa_GA),
        G=integ(ny, dny, rail.rho_A) + integ(npsi, dnpsi, rail.rho_I),
        Kc=integ(dny, dny, rail.rho_A) + integ(dnpsi, dnpsi, rail.rho_I),
        W=integ(ny, ny),
        Wd=integ(ny, dny),
        load=np.einsum("q,qi->i", w, ny),
    )


@functools.lru_cache(maxsize=64)
def apparent_mass(rail: Rail, h: float, n_elem: int = 24, points: int = 11) -> float:
    """[kg] the smallest mass that a point force on the rail meets at once: min over the
    points of an element of 1 / (Ny^T M^-1 Ny), M the consistent mass of a uniform mesh of
    elements of length h (``n_elem`` elements, the element in the middle: far enough from
    the ends to stand for an unbounded rail). It is what an explicit pad spring and damper
    act on (tmem.stability.explicit_dt_limit): about 0.53 rho_A h, at a node."""
    em = element_matrices(rail, h)
    Mi = np.linalg.inv(band_to_dense(assemble_band(em.M, n_elem)))
    d = 2 * (n_elem // 2)
    block = Mi[d : d + 4, d : d + 4]
    ny, _, _, _ = shape_functions(np.linspace(0.0, 1.0, points), h, em.phi)
    return float(1.0 / np.max(np.einsum("qi,ij,qj->q", ny, block, ny)))


def assemble_band(elem: np.ndarray, n_elem: int) -> np.ndarray:
    """Assemble identical 4x4 element matrices on a uniform mesh into band storage (n_dof, 7)."""
    n_dof = 2 * (n_elem + 1)
    band = np.zeros((n_dof, BAND))
    for e in range(n_elem):
        d = 2 * e
        for a in range(4):
            for b in range(4):
                band[d + a, HALF_BAND + b - a] += elem[a, b]
    return band


def band_to_dense(band: np.ndarray) -> np.ndarray:
    n = band.shape[0]
    a = np.zeros((n, n))
    for p in range(n):
        for j in range(BAND):
            q = p + j - HALF_BAND
            if 0 <= q < n:
                a[p, q] = band[p, j]
    return a


def band_to_sparse(band: np.ndarray):
    """Band storage (n, 7) -> scipy CSR matrix (n, n)."""
    import scipy.sparse as sp

    n = band.shape[0]
    rows, cols, vals = [], [], []
    for j in range(BAND):
        off = j - HALF_BAND
        p = np.arange(max(0, -off), min(n, n - off))
        rows.append(p)
        cols.append(p + off)
        vals.append(band[p, j])
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(n, n))


def band_matvec(band: np.ndarray, x: np.ndarray) -> np.ndarray:
    """y = A x for band storage; ``x`` shape (..., n)."""
    n = band.shape[0]
    y = np.zeros_like(x)
    for j in range(BAND):
        off = j - HALF_BAND
        lo, hi = max(0, -off), min(n, n - off)
        y[..., lo:hi] += band[lo:hi, j] * x[..., lo + off : hi + off]
    return y


@dataclass(frozen=True)
class RailMesh:
    """Uniform moving mesh of the truncated rail.

    Node k sits at r_k = r_rear + k h. The wheels sit on nodes (``wheel_nodes``). Both ends of
    the truncated rail are clamped (deflection and rotation). Clamping the rotation matters:
    the convective damping -2 V G is skew only up to the boundary terms [w rho_I psi_t] at
    the ends; with the rotation left free they act as a negative damper of V rho_I on the
    front rotation, a spurious mode that grows with speed.

    The outermost ``n_layer`` elements at each end form the absorbing layers (``damping_rate``;
    the module docstring says why): the segment stands for an infinite track, so the waves
    that leave the loaded zone must die there instead of coming back from the clamped ends.
    """

    h: float
    n_elem: int
    r_rear: float  # [m], r of node 0 (negative: behind the front wheel)
    wheel_nodes: tuple[int, ...]
    n_layer: int = 0  # elements in each absorbing layer
    layer_rate: float = 0.0  # [1/s], damping rate alpha at the clamped ends
    layer_power: float = 3.0  # alpha grows as (depth into the layer / layer length)^power

    @property
    def n_nodes(self) -> int:
        return self.n_elem + 1

    @property
    def n_dof(self) -> int:
        return 2 * self.n_nodes

    @property
    def r_front(self) -> float:
        return self.r_rear + self.n_elem * self.h

    @property
    def layer_length(self) -> float:
        return self.n_layer * self.h

    @property
    def fixed_dofs(self) -> tuple[int, int, int, int]:
        return (0, 1, self.n_dof - 2, self.n_dof - 1)

    def node_r(self) -> np.ndarray:
        return self.r_rear + self.h * np.arange(self.n_nodes)

    def damping_rate(self, r):
        """Absorbing-layer damping rate alpha(r) [1/s] at moving coordinates ``r`` [m]
        (``absorbing_rate``)."""
        return absorbing_rate(r, self.r_rear, self.r_front, self.layer_length,
                              self.layer_rate, self.layer_power)

    @property
    def taper_length(self) -> float:
        """[m] over which ``local_inertia_weight`` falls from 1 to 0 towards each clamped end,
        ending one element before it: the absorbing layer less that element, or one element
        without layers."""
        return (self.n_layer - 1) * self.h if self.n_layer else self.h

    def local_inertia_weight(self, r):
        """Weight 1 - x^3 of a pad's in-element field inertia at moving coordinates ``r``
        [m], x the depth (0 to 1) into the taper (``taper_length``): 1 away from the ends, 0
        in the element at each clamped end, so that a sleeper enters and leaves the segment
        without momentum (module docstring, "Pads moving through the elements"). The engine
        evaluates the same formula."""
        L = self.taper_length
        edge = L + self.h  # the taper's inner edge, from each end
        r = np.asarray(r, dtype=float)
        depth = np.maximum(np.maximum(self.r_rear + edge - r, r - (self.r_front - edge)), 0.0)
        x = np.minimum(depth / L, 1.0)
        return 1.0 - x * x * x


def absorbing_rate(r, r_rear: float, r_front: float, length: float, rate: float,
                   power: float):
    """alpha(r) [1/s] of the absorbing layers: zero between them, alpha_max (depth / L)^p
    inside, depth [m] measured from the layer's inner edge towards the clamped end, L the
    layer length. ``r`` [m] scalar or array; the engine evaluates the same formula."""
    r = np.asarray(r, dtype=float)
    if length <= 0.0 or rate == 0.0:
        return np.zeros_like(r)
    depth = np.maximum(np.maximum(r_rear + length - r, r - (r_front - length)), 0.0)
    return rate * layer_profile(np.minimum(depth / length, 1.0), power)


def layer_profile(x, power: float):
    """x^p for the layers' rate: the cube (the default power) by multiplications, which the
    engine twins bit for bit at the cost of two products (pow costs some 40 times that),
    any other power by pow."""
    if power == 3.0:
        return x * x * x
    return np.asarray(x, dtype=float) ** power


def make_mesh(h: float, wheel_offsets: np.ndarray, length_ahead: float, length_behind: float,
              layer_length: float = 0.0, layer_rate: float = 0.0,
              layer_power: float = 3.0) -> RailMesh:
    """Mesh from the front wheel (r = 0) ``length_ahead`` forward and from the last wheel
    ``length_behind`` backward, rounded up to whole elements, plus an absorbing layer of
    ``layer_length`` [m] (rounded up to whole elements) beyond each, whose damping rate rises
    to ``layer_rate`` [1/s] at the clamped ends; wheels on nodes."""
    n_layer = int(np.ceil(layer_length / h - 1e-9)) if layer_length > 0 and layer_rate > 0 else 0
    n_ahead = int(np.ceil(length_ahead / h - 1e-9)) + n_layer
    span = float(np.max(wheel_offsets)) if len(wheel_offsets) else 0.0
    n_span = int(round(span / h))
    n_behind = int(np.ceil(length_behind / h - 1e-9)) + n_layer
    n_elem = n_behind + n_span + n_ahead
    r_rear = -(n_behind + n_span) * h
    nodes = tuple(int(round((-off - r_rear) / h)) for off in wheel_offsets)
    for off, k in zip(wheel_offsets, nodes):
        if abs(r_rear + k * h + off) > 1e-9 * max(1.0, abs(off)):
            raise ValueError(f"wheel offset {off:g} m is not a whole number of {h:g} m "
                             "elements: every wheel must sit on a node")
    return RailMesh(h=h, n_elem=n_elem, r_rear=r_rear, wheel_nodes=nodes, n_layer=n_layer,
                    layer_rate=float(layer_rate) if n_layer else 0.0,
                    layer_power=float(layer_power) if n_layer else 3.0)


def mesh_for(numerics: Numerics, wheel_offsets: np.ndarray) -> RailMesh:
    """The moving mesh that ``numerics`` asks for (element length, segment, absorbing layers)."""
    key = (numerics.element_length, tuple(np.asarray(wheel_offsets, dtype=float).tolist()),
           numerics.length_ahead, numerics.length_behind, numerics.absorbing_length,
           numerics.absorbing_rate)
    hit = _MESHES.get(key)
    if hit is None:
        hit = make_mesh(numerics.element_length, wheel_offsets, numerics.length_ahead,
                        numerics.length_behind, numerics.absorbing_length,
                        numerics.absorbing_rate)
        if len(_MESHES) >= 256:
            _MESHES.clear()
        _MESHES[key] = hit
    return hit


_MESHES: dict = {}  # RailMesh is frozen: runs of one numerics share it


@dataclass(frozen=True)
class RailBands:
    """Global band matrices of the moving rail, speed-independent parts (shape (n_dof, 7)).

    For speed V and Winkler coefficients k_f, c_f:
        C(V) = -2 V G + c_f W + A,      K(V) = K - V^2 Kc + k_f W - c_f V Wd - V Ad
    A and Ad are the absorbing layers' damping (``layer_bands``): like the Winkler damper,
    a damper fixed to the track sees dy/dt|x = y_t - V y_r, whose convective part is a
    stiffness. ``gravity`` [N per (m/s^2)] is the consistent nodal load of the rail weight
    per unit g.
    """

    M: np.ndarray
    K: np.ndarray
    G: np.ndarray
    Kc: np.ndarray
    W: np.ndarray
    Wd: np.ndarray
    gravity: np.ndarray  # shape (n_dof,)
    phi: float
    A: np.ndarray  # absorbing-layer damping int alpha (rho_A Ny Ny^T + rho_I Npsi Npsi^T)
    Ad: np.ndarray  # its convective part int alpha (rho_A Ny Ny'^T + rho_I Npsi Npsi'^T)
    # the pads' in-element fields moving through the elements: (4, 4), local_inertia_deflection
    local_inertia: np.ndarray

    def damping(self, speed, c_f=0.0) -> np.ndarray:
        """C(V); speed and c_f scalars, or arrays (B, 1, 1) for a stack (B, n, 7)."""
        return -2.0 * speed * self.G + c_f * self.W + self.A

    def stiffness(self, speed, k_f=0.0, c_f=0.0) -> np.ndarray:
        """K(V); speed, k_f and c_f scalars, or arrays (B, 1, 1) for a stack (B, n, 7)."""
        return (self.K - speed * speed * self.Kc + k_f * self.W - c_f * speed * self.Wd
                - speed * self.Ad)

    def effective(self, speed, a0, a1, k_f=0.0, c_f=0.0) -> np.ndarray:
        """K(V) + a0 M + a1 C(V), the Newmark effective matrix (before the fixed DOFs), in
        powers of the speed: (K + a0 M + a1 A + (k_f + a1 c_f) W) - V (V Kc + Ad + c_f Wd +
        2 a1 G). Arguments as for :meth:`stiffness`; with scalar a0, a1, k_f, c_f and speeds
        (B, 1, 1) a stack takes four passes over (B, n, 7), not the sixteen of the terms one
        by one."""
        const = self.K + a0 * self.M + a1 * self.A + (k_f + a1 * c_f) * self.W
        return const - speed * (speed * self.Kc + (self.Ad + c_f * self.Wd + 2.0 * a1 * self.G))


def rail_bands(rail: Rail, mesh: RailMesh) -> RailBands:
    em = element_matrices(rail, mesh.h)
    ne = mesh.n_elem
    grav = np.zeros(mesh.n_dof)
    for e in range(ne):
        grav[2 * e : 2 * e + 4] += rail.rho_A * em.load
    A, Ad = layer_bands(rail, mesh)
    return RailBands(
        M=assemble_band(em.M, ne),
        K=assemble_band(em.K, ne),
        G=assemble_band(em.G, ne),
        Kc=assemble_band(em.Kc, ne),
        W=assemble_band(em.W, ne),
        Wd=assemble_band(em.Wd, ne),
        gravity=grav,
        phi=em.phi,
        A=A,
        Ad=Ad,
        local_inertia=local_inertia_deflection(rail, mesh.h),
    )


def layer_bands(rail: Rail, mesh: RailMesh) -> tuple[np.ndarray, np.ndarray]:
    """Band matrices (n_dof, 7) of the absorbing layers' mass-proportional damping, alpha(r)
    times the rail's mass density, acting on the rail's velocity relative to the track:
    A = int alpha (rho_A Ny Ny^T + rho_I Npsi Npsi^T) and
    Ad = int alpha (rho_A Ny Ny'^T + rho_I Npsi Npsi'^T), per element by 8-point Gauss
    (exact: alpha is a polynomial of degree <= 9 inside each layer element, the layers
    ending on nodes). Zero outside the layers."""
    A = np.zeros((mesh.n_dof, BAND))
    Ad = np.zeros((mesh.n_dof, BAND))
    if mesh.n_layer == 0:
        return A, Ad
    phi = 12.0 * rail.EI / (rail.kappa_GA * mesh.h * mesh.h)
    gx, gw = np.polynomial.legendre.leggauss(8)
    xi = 0.5 * (gx + 1.0)
    ny, dny, npsi, dnpsi = shape_functions(xi, mesh.h, phi)
    layer = list(range(mesh.n_layer)) + list(range(mesh.n_elem - mesh.n_layer, mesh.n_elem))
    for e in layer:
        r = mesh.r_rear + (e + xi) * mesh.h
        w = 0.5 * mesh.h * gw * mesh.damping_rate(r)
        ae = (rail.rho_A * np.einsum("q,qi,qj->ij", w, ny, ny)
              + rail.rho_I * np.einsum("q,qi,qj->ij", w, npsi, npsi))
        ade = (rail.rho_A * np.einsum("q,qi,qj->ij", w, ny, dny)
               + rail.rho_I * np.einsum("q,qi,qj->ij", w, npsi, dnpsi))
        d = 2 * e
        for a in range(4):
            for b in range(4):
                A[d + a, HALF_BAND + b - a] += ae[a, b]
                Ad[d + a, HALF_BAND + b - a] += ade[a, b]
    return A, Ad


def apply_fixed(band: np.ndarray, fixed: tuple[int, ...], diag: float = 1.0) -> np.ndarray:
    """Constrain DOFs: zero their rows and columns, put ``diag`` on the diagonal (band
    (..., n, 7): one matrix or a stack)."""
    b = band.copy()
    n = b.shape[-2]
    for p in fixed:
        b[..., p, :] = 0.0
        for j in range(BAND):
            q = p - (j - HALF_BAND)  # row q has column p at index 3 + p - q
            if 0 <= q < n:
                b[..., q, HALF_BAND + p - q] = 0.0
        b[..., p, HALF_BAND] = diag
    return b


def band_lu(band: np.ndarray) -> np.ndarray:
    """LU factorisation without pivoting of band matrices, batched.

    band : ndarray, shape (..., n, 7). Returns ``lu`` of the same shape: ``lu[p, 0:3]`` are the
    multipliers L[p, p-3..p-1], ``lu[p, 3]`` is 1 / U[p, p], ``lu[p, 4:7]`` are U[p, p+1..p+3].
    Without pivoting is safe here: the Newmark effective matrix is a positive definite symmetric
    part (K + a0 M, dominated by a0 M) plus a skew gyroscopic part.
    """
    a = np.array(band, dtype=float, copy=True)
    n = a.shape[-2]
    hb = HALF_BAND
    for k in range(n):
        piv = a[..., k, hb]
        inv = 1.0 / piv
        for i in range(1, hb + 1):
            p = k + i
            if p >= n:
                break
            # element A[p, k] is at band index hb + k - p = hb - i
            lik = a[..., p, hb - i] * inv
            a[..., p, hb - i] = lik
            for j in range(1, hb + 1):
                q = k + j
                if q >= n:
                    break
                # A[p, q] -= l_pk * U[k, q]; U[k, q] at a[k, hb + j]; A[p, q] at a[p, hb + q - p]
                a[..., p, hb + q - p] -= lik * a[..., k, hb + j]
        a[..., k, hb] = inv
    return a


def band_solve(lu: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve with the factors of ``band_lu``; lu (..., n, 7), rhs (..., n)."""
    n = lu.shape[-2]
    hb = HALF_BAND
    y = np.array(rhs, dtype=float, copy=True)
    for p in range(n):
        for i in range(1, hb + 1):
            if p - i >= 0:
                y[..., p] -= lu[..., p, hb - i] * y[..., p - i]
    for p in range(n - 1, -1, -1):
        for j in range(1, hb + 1):
            if p + j < n:
                y[..., p] -= lu[..., p, hb + j] * y[..., p + j]
        y[..., p] *= lu[..., p, hb]
    return y
