"""Independent fixed-frame model of the section 4.1 (Sheng et al.) case (test helper).

Same physics as tmem's ``sleeper_spring`` track under a ``wheel`` vehicle with linear contact,
different method. Nothing here comes from tmem's discretisation or integrators:

* **Fixed mesh.** A long, finite Timoshenko rail (free ends) in the track's own coordinate
  ``x``, with a node at every sleeper (``x_i = i L_s``) and ``n_per_bay`` elements per bay.
  Sleepers never move through the mesh; the *wheel* does: it runs at speed ``V`` through the
  elements, ``x_w(t) = x_start + V t``.
* **Element.** Stiffness: the exact static Timoshenko element (Przemieniecki;
  ``tmem.analytic.exact_static.timoshenko_beam_stiffness``). Shape functions: built here numerically
  from the exact homogeneous static solution (shear force ``kappa_GA (y' - psi)`` constant,
  ``EI psi'' + kappa_GA (y' - psi) = 0``: ``psi`` quadratic, ``y`` cubic), one unit nodal
  value at a time. Consistent mass ``int rho_A Ny Ny^T + rho_I Npsi Npsi^T`` by 8-point Gauss.
* **Moving contact point.** The contact force ``F`` loads the rail through the deflection
  shape functions of the element holding the wheel, ``N(xi)^T F``, and the rail deflection
  at the wheel is interpolated with them, ``N(xi) . u_e``. A point force inside an element
  also deflects the rail locally by ``g(xi) F`` (the element clamped at both nodes under the
  force: the shear kink that cubic shape functions cannot represent), added exactly from
  statics. Without it the contact stiffness would be modulated at ``V / h`` (a numerical
  artefact; ``correction=False`` shows it for the convergence study).
* **Contact.** Linear Hertz spring ``F = k_H (y_w - y_r(x_w) - roughness(x_w))``, compression
  only; roughness ``a sin(2 pi x / lambda)`` on the rail, fixed to the track.
* **Supports.** Pad ``k1, c1`` between the rail node at each sleeper and the sleeper mass
  ``m_s``; spring ``k2, c2`` from sleeper to rigid ground.
* **Time integration.** Newmark average acceleration on *all* DOFs (rail, sleepers, wheel)
  together, the contact implicit: with the effective rail matrix ``K_eff`` factorised once
  (banded Cholesky), each step solves ``K_eff u = b + N F`` by superposition ``u = u_b + z F``,
  ``z = K_eff^-1 N`` (the four columns of the element under the wheel are cached), and the
  scalar contact equation closes the step exactly (no splitting, no iteration).
* **Absorbing zones.** The rail is long (``margin`` beyond the run at both ends) and its
  last ``layer_length`` metres at each end are absorbing zones: a mass-proportional damper
  ``alpha(x) (rho_A y_t, rho_I psi_t)`` on the rail and ``alpha(x_i) m_s`` on each sleeper,
  with ``alpha`` rising as the cube of the depth into the zone to ``layer_rate`` at the free
  ends. In the fixed frame this is plain Rayleigh damping, part of ``C``; the waves that the
  wheel radiates die there instead of coming back, so a lightly damped or undamped track
  behaves as an infinite one.
* **Start.** Static equilibrium of track and wheel at ``x_start``, rail velocities
  ``-V dy/dx`` of that static shape (so the start transient is small); the wheel then runs
  ``run_in`` before recording starts, as in tmem. ``roughness_ramp`` [m] fades the
  roughness in over the first metres of the run (raised cosine), so that it does not
  start with a jump.

Downward displacement and compressive contact force positive, SI units (as tmem).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg import lapack

from tmem.analytic.exact_static import timoshenko_beam_stiffness
from tmem.model import Scenario

__all__ = ["FixedFrameResult", "FixedFrameTrack", "build_track", "clamped_compliance",
           "element_shape", "run_fixed_frame", "static_deflection"]


def element_shape(xi: np.ndarray, h: float, EI: float, kappa_GA: float):
    """Deflection and rotation shape functions Ny, Npsi, shape (m, 4), at local coordinates
    ``xi`` (m,) of an element of length ``h``, DOFs (y1, psi1, y2, psi2): the exact static
    solution for each unit nodal value. Unloaded, ``EI psi'' + kappa_GA (y' - psi) = 0`` and
    the shear force ``kappa_GA (y' - psi)`` is constant, so with ``psi = p0 + p1 s + p2 s^2``
    (s = xi h): ``y' = psi - 2 EI p2 / kappa_GA``,
    ``y = y1 + p0 s + p1 s^2 / 2 + p2 (s^3 / 3 - 2 EI s / kappa_GA)``."""
    xi = np.atleast_1d(np.asarray(xi, dtype=float))
    s = xi * h
    c = -2.0 * EI / kappa_GA
    ny = np.empty((xi.size, 4))
    npsi = np.empty((xi.size, 4))
    # end conditions psi(h) = psi2, y(h) = y2 give p1, p2 for (y1, psi1 = p0, y2, psi2)
    A = np.array([[h, h * h], [h * h / 2.0, h**3 / 3.0 + c * h]])
    for k, (y1, p0, y2, psi2) in enumerate(np.eye(4)):
        p1, p2 = np.linalg.solve(A, [psi2 - p0, y2 - y1 - p0 * h])
        npsi[:, k] = p0 + p1 * s + p2 * s * s
        ny[:, k] = y1 + p0 * s + p1 * s * s / 2.0 + p2 * (s**3 / 3.0 + c * s)
    return ny, npsi


def clamped_compliance(xi, h: float, EI: float, kappa_GA: float) -> np.ndarray:
    """Deflection [m/N] under a unit force at ``xi`` (array) of an element clamped at both
    nodes: the local compliance that interpolation with the homogeneous shape functions
    misses. The force point joins two exact elements of lengths ``a = xi h`` and
    ``b = (1 - xi) h``; its 2x2 (y, psi) stiffness is their end blocks added."""
    xi = np.asarray(xi, dtype=float)
    inside = (xi > 1e-12) & (xi < 1.0 - 1e-12)
    a = np.where(inside, xi, 0.5) * h
    b = h - a

    def block(l):
        phi = 12.0 * EI / (kappa_GA * l * l)
        f = EI / (l**3 * (1.0 + phi))
        return 12.0 * f, 6.0 * l * f, (4.0 + phi) * l * l * f  # k_yy, |k_ypsi|, k_psipsi

    yy_a, yp_a, pp_a = block(a)
    yy_b, yp_b, pp_b = block(b)
    kyy, kyp, kpp = yy_a + yy_b, -yp_a + yp_b, pp_a + pp_b  # end of a: -6l; start of b: +6l
    return np.where(inside, kpp / (kyy * kpp - kyp * kyp), 0.0)


@dataclass
class FixedFrameTrack:
    """The assembled fixed-frame track: rail nodes every ``h`` from ``x_a``, a sleeper at every
    ``n_per_bay``-th node. DOFs node by node, each sleeper's right after its rail node, so
    every matrix has half-bandwidth 4. K, M, C : sparse (N, N) [N/m, kg, N s/m]."""

    sc: Scenario
    h: float
    x_a: float
    n_el: int
    d_el: np.ndarray  # (n_el, 4): DOFs (y1, psi1, y2, psi2) of each element
    dof_y: np.ndarray  # (n_nodes,): rail deflection DOF of each node
    dof_s: np.ndarray  # (n_sleepers,)
    K: sp.csr_matrix
    M: sp.csr_matrix
    C: sp.csr_matrix

    @property
    def n_dof(self) -> int:
        return self.K.shape[0]

    def locate(self, x: np.ndarray, correction: bool = True):
        """For rail points ``x`` (n,) [m]: element (n,), shape functions Ny (n, 4) and local
        compliance g (n,) [m/N] (zero without ``correction``)."""
        rail = self.sc.track.rail
        z = (np.asarray(x, dtype=float) - self.x_a) / self.h
        e = np.clip(np.floor(z).astype(np.int64), 0, self.n_el - 1)
        ny, _ = element_shape(z - e, self.h, rail.EI, rail.kappa_GA)
        g = (clamped_compliance(z - e, self.h, rail.EI, rail.kappa_GA) if correction
             else np.zeros(e.shape))
        return e, ny, g


def zone_rate(x: np.ndarray, x_a: float, x_b: float, length: float, rate: float) -> np.ndarray:
    """Damping rate [1/s] of the absorbing zones at track points ``x`` (rail from ``x_a`` to
    ``x_b``): ``rate`` times the cube of the depth into the zone over ``length``."""
    if length <= 0.0:
        return np.zeros_like(np.asarray(x, dtype=float))
    depth = np.clip(np.maximum(x_a + length - x, x - (x_b - length)), 0.0, length)
    return rate * (depth / length) ** 3


def build_track(sc: Scenario, n_per_bay: int, x_lo: float, x_hi: float,
                layer_length: float = 0.0, layer_rate: float = 0.0) -> FixedFrameTrack:
    """The ``sleeper_spring`` track of ``sc`` with free rail ends at the sleepers just
    outside [x_lo - layer_length, x_hi + layer_length] [m], ``n_per_bay`` elements per
    sleeper bay, absorbing zones of ``layer_length`` [m] and end rate ``layer_rate`` [1/s]
    at both ends (none by default)."""
    x_lo, x_hi = x_lo - layer_length, x_hi + layer_length
    tr, rail = sc.track, sc.track.rail
    if tr.kind != "sleeper_spring":
        raise ValueError("the fixed-frame model covers the sleeper_spring track only")
    Ls = tr.sleeper_spacing
    i_lo, i_hi = int(np.floor(x_lo / Ls)), int(np.ceil(x_hi / Ls))
    n_sl = i_hi - i_lo + 1
    h = Ls / n_per_bay
    n_el = (n_sl - 1) * n_per_bay
    node = np.arange(n_el + 1)
    dof_y = 2 * node + (node + n_per_bay - 1) // n_per_bay
    dof_s = dof_y[::n_per_bay] + 2
    N = 2 * (n_el + 1) + n_sl
    d_el = np.stack([dof_y[:-1], dof_y[:-1] + 1, dof_y[1:], dof_y[1:] + 1], axis=1)

    # rail: exact static stiffness, consistent mass of the exact shape functions
    ke = timoshenko_beam_stiffness(rail.EI, rail.kappa_GA, h)
    gx, gw = np.polynomial.legendre.leggauss(8)
    ny_q, npsi_q = element_shape(0.5 * (gx + 1.0), h, rail.EI, rail.kappa_GA)
    wq = 0.5 * h * gw
    me = (rail.rho_A * np.einsum("q,qi,qj->ij", wq, ny_q, ny_q)
          + rail.rho_I * np.einsum("q,qi,qj->ij", wq, npsi_q, npsi_q))
    rows = np.repeat(d_el, 4, axis=1).ravel()
    cols = np.tile(d_el, (1, 4)).ravel()
    seat = dof_y[::n_per_bay]  # rail node of each sleeper

    def assemble(elem, pad, ground):
        """Rail elements, a pad ``pad`` between each rail seat and its sleeper, ``ground``
        from each sleeper to the ground (or the sleeper mass, for M)."""
        r = [rows, seat, dof_s, seat, dof_s, dof_s]
        c = [cols, seat, dof_s, dof_s, seat, dof_s]
        v = [np.tile(elem.ravel(), n_el)]
        v += [np.full(n_sl, x) for x in (pad, pad, -pad, -pad, ground)]
        return sp.coo_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))),
                             shape=(N, N)).tocsr()

    C = assemble(0.0 * ke, tr.c1, tr.c2)
    x_a, x_b = i_lo * Ls, i_hi * Ls
    if layer_length > 0.0 and layer_rate > 0.0:
        # absorbing zones: alpha(x) times the consistent mass, element by element (Gauss),
        # alpha(x_i) m_s on the sleepers
        xq = x_a + h * (np.arange(n_el)[:, None] + 0.5 * (gx + 1.0)[None, :])  # (n_el, 8)
        aq = zone_rate(xq, x_a, x_b, layer_length, layer_rate) * wq[None, :]
        ce = (rail.rho_A * np.einsum("eq,qi,qj->eij", aq, ny_q, ny_q)
              + rail.rho_I * np.einsum("eq,qi,qj->eij", aq, npsi_q, npsi_q))
        cs = zone_rate(x_a + Ls * np.arange(n_sl), x_a, x_b, layer_length, layer_rate) * tr.m_s
        C = C + sp.coo_matrix((np.concatenate([ce.ravel(), cs]),
                               (np.concatenate([rows, dof_s]), np.concatenate([cols, dof_s]))),
                              shape=(N, N)).tocsr()
    return FixedFrameTrack(
        sc=sc, h=h, x_a=x_a, n_el=n_el, d_el=d_el, dof_y=dof_y, dof_s=dof_s,
        K=assemble(ke, tr.k1, tr.k2), M=assemble(me, 0.0, tr.m_s), C=C)


def static_deflection(track: FixedFrameTrack, load: float, x: float,
                      correction: bool = True) -> float:
    """Rail deflection [m] under a static point load [N] at ``x`` [m]."""
    (e,), (ny,), (g,) = track.locate(np.array([x]), correction)
    f = np.zeros(track.n_dof)
    f[track.d_el[e]] = ny * load
    u = spla.spsolve(track.K.tocsc(), f)
    return float(ny @ u[track.d_el[e]] + g * load)


@dataclass
class FixedFrameResult:
    """position (n_rec,) [m]: wheel x; contact_force (n_rec,) [N]; static_load [N];
    n_dof: rail + sleeper DOFs of the model; min_force [N] over the whole run."""

    position: np.ndarray
    contact_force: np.ndarray
    static_load: float
    n_dof: int
    min_force: float


def run_fixed_frame(sc: Scenario, n_per_bay: int, dt: float, *, run_in: float, passage: float,
                    start: float = 0.0, margin: float = 9.0, correction: bool = True,
                    layer_length: float = 0.0, layer_rate: float = 0.0,
                    roughness_ramp: float = 0.0) -> FixedFrameResult:
    """The wheel of ``sc`` (kind "wheel" without a sprung mass, linear contact, sine or no
    roughness) runs at ``sc.speed`` from ``x = start - run_in`` to ``start + passage`` over
    the ``sleeper_spring`` track of ``sc``, whose rail extends ``margin`` [m] beyond both,
    plus absorbing zones of ``layer_length`` [m] (end rate ``layer_rate`` [1/s]) at its free
    ends. Every step from ``start`` on is recorded. ``n_per_bay`` elements per sleeper bay,
    time step ``dt`` [s]; ``correction`` adds the local in-element compliance at the wheel;
    ``roughness_ramp`` [m] fades the roughness in from the start of the run."""
    tr, veh, con, irr = sc.track, sc.vehicle, sc.contact, sc.irregularity
    if veh.kind != "wheel" or veh.sprung_mass > 0:
        raise ValueError("the fixed-frame model covers a single unsprung wheel only")
    if con.kind != "linear" or tr.self_weight:
        raise ValueError("linear contact on a weightless track only")
    V, P, m_w = sc.speed, veh.static_load, veh.m_w
    amp = irr.amplitude if irr.kind == "sine" else 0.0
    lam = irr.wavelength if irr.kind == "sine" else 1.0
    x0 = start - run_in
    trk = build_track(sc, n_per_bay, x0 - margin, start + passage + margin, layer_length,
                      layer_rate)
    N, d_el, M, C = trk.n_dof, trk.d_el, trk.M, trk.C

    # Newmark average acceleration (gamma 1/2, beta 1/4), displacement form. K_eff is
    # symmetric positive definite (fixed frame: no convective terms): banded Cholesky,
    # half-bandwidth 4, factorised once.
    a0, a1, a2 = 4.0 / dt**2, 2.0 / dt, 4.0 / dt
    kd = 4
    A = sp.triu(trk.K + a0 * M + a1 * C).tocoo()
    assert np.all(A.col - A.row <= kd)
    ab = np.zeros((kd + 1, N))
    ab[kd + A.row - A.col, A.col] = A.data
    chol, info = lapack.dpbtrf(ab, lower=0)
    assert info == 0
    chol = np.asfortranarray(chol)  # else every dpbtrs call copies the factor

    def solve(b):
        return lapack.dpbtrs(chol, b, lower=0)[0]

    MC = sp.hstack([M, C]).tocsr()  # b = M w1 + C w2 in one product

    # the wheel's path is known: element, shape functions, local compliance and roughness
    # at every step
    n_total = int(round((run_in + passage) / (V * dt)))
    rec_start = int(round(run_in / (V * dt)))
    xw_all = x0 + V * dt * np.arange(n_total + 1)
    e_all, ny_all, g_all = trk.locate(xw_all, correction)
    r_all = amp * np.sin(2.0 * np.pi * xw_all / lam)
    if roughness_ramp > 0.0:
        ramp = np.clip((xw_all - x0) / roughness_ramp, 0.0, 1.0)
        r_all *= 0.5 - 0.5 * np.cos(np.pi * ramp)

    # static start: K u = N^T P, the wheel on its contact spring
    e, ny = e_all[0], ny_all[0]
    f = np.zeros(N)
    f[d_el[e]] = ny * P
    u = spla.spsolve(trk.K.tocsc(), f)
    yw = ny @ u[d_el[e]] + g_all[0] * P + P / con.k_H + r_all[0]
    # rail velocity of the static shape carried along at V: dy/dt|x = -V dy/dx
    v = np.zeros(N)
    for comp in (0, 1):
        v[trk.dof_y + comp] = -V * np.gradient(u[trk.dof_y + comp], trk.h)
    acc = np.zeros(N)
    vw, aw, F = 0.0, 0.0, P

    out_F = np.empty(n_total + 1 - rec_start)
    if rec_start == 0:
        out_F[0] = F
    cache_e, Z = -1, None
    inv_mw = 1.0 / (a0 * m_w)
    f_min = F
    for n in range(1, n_total + 1):
        e, ny = e_all[n], ny_all[n]
        de = d_el[e]
        if e != cache_e:  # K_eff^-1 columns of the element's four DOFs
            E = np.zeros((N, 4))
            E[de, np.arange(4)] = 1.0
            Z, cache_e = solve(E), e
        ub = solve(MC @ np.concatenate([a0 * u + a2 * v + acc, a1 * u + v]))
        z_n = Z @ ny
        # wheel: m_w (a0 (yw' - yw) - a2 vw - aw) = P - F, i.e. yw' = g_w - F / (a0 m_w);
        # contact: F = k_H (yw' - ny.(ub + z F) - g F - r), closed for F
        g_w = yw + (a2 * vw + aw) / a0 + P * inv_mw
        F = (g_w - ny @ ub[de] - r_all[n]) / (1.0 / con.k_H + inv_mw + ny @ z_n[de] + g_all[n])
        F = max(F, 0.0)  # the wheel may lose contact
        u_new = ub + z_n * F
        yw_new = g_w - F * inv_mw
        acc_new = a0 * (u_new - u) - a2 * v - acc
        v += 0.5 * dt * (acc + acc_new)
        u, acc = u_new, acc_new
        aw_new = a0 * (yw_new - yw) - a2 * vw - aw
        vw += 0.5 * dt * (aw + aw_new)
        yw, aw = yw_new, aw_new
        f_min = min(f_min, F)
        if n >= rec_start:
            out_F[n - rec_start] = F
    return FixedFrameResult(position=xw_all[rec_start:], contact_force=out_F, static_load=P,
                            n_dof=N, min_force=f_min)
