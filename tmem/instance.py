"""One instance discretised: mesh, matrices, supports, vehicle, initial state, run length.

Both integrators (the Taichi batch in ``tmem.engine`` and the single-instance reference in
``tmem.reference``) start from this data, so they solve the same discretised equations.

Rail unknowns are the deflection *relative to the far-field state* ``y_far`` (nonzero only
with self-weight): ``y_rail = u + y_far`` on y-DOFs; sleepers and ballast masses are absolute.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import rail as rl
from .model import GRAVITY, Scenario
from .track import (element_position, far_field, n_slots, sleepers_in_segment, slot_of,
                    support_force)
from .vehicle import VehicleSystem, vehicle_system


@dataclass
class Instance:
    scenario: Scenario
    mesh: rl.RailMesh
    bands: rl.RailBands
    vehicle: VehicleSystem
    speed: float  # [m/s]
    s_init: float  # [m], front-wheel x at t = 0
    n_total: int  # steps of the run
    rec_start: int  # first step of the passage (statistics and recording from here on)
    n_slots: int
    y_far: tuple[float, float, float]  # far-field rail, sleeper, ballast displacement [m]
    wheel_dofs: np.ndarray  # rail y-DOF under each wheel, shape (n_wheels,)
    # initial state at t = 0
    u0: np.ndarray  # rail, shape (n_dof,)
    a0_rail: np.ndarray
    sleeper_lo: int
    sleeper_hi: int
    ys0: np.ndarray  # sleeper slots, shape (n_slots,)
    yb0: np.ndarray
    as0: np.ndarray
    x0: np.ndarray  # vehicle DOFs, shape (nd,)
    F0: np.ndarray  # contact forces, shape (n_wheels,)

    @property
    def track(self):
        return self.scenario.track

    @property
    def dt(self) -> float:
        return self.scenario.numerics.dt

    def position(self, step: np.ndarray | int) -> np.ndarray | float:
        """Front-wheel x [m] after ``step`` steps."""
        return self.s_init + self.speed * (np.asarray(step) * self.dt)

    def roughness(self, x: np.ndarray) -> np.ndarray:
        irr = self.scenario.irregularity
        if irr.kind == "none":
            return np.zeros_like(np.asarray(x, dtype=float))
        return irr.amplitude * np.sin(2.0 * np.pi * np.asarray(x) / irr.wavelength)

    def support_params(self, i: int) -> tuple[float, float, bool]:
        """(phi, gap, tensionless) of the support under sleeper i."""
        for v in self.scenario.voids:
            if v.sleeper == i:
                return 1.0 - v.loss, v.gap, True
        return 1.0, 0.0, self.track.tensionless_ballast

    def contact_compression(self, force: np.ndarray) -> np.ndarray:
        c = self.scenario.contact
        if self.vehicle.prescribed:
            return np.zeros_like(force)
        if c.kind == "hertz":
            return c.G * np.power(force, 2.0 / 3.0)
        return force / c.k_H


def pad_shape(inst: Instance, r: float) -> tuple[int, np.ndarray, np.ndarray]:
    """First DOF of the element holding point r, and Ny, dNy/dr there (shape (4,))."""
    e, xi = element_position(r, inst.mesh.r_rear, inst.mesh.h, inst.mesh.n_elem)
    ny, dny = rl.deflection_shape(xi, inst.mesh.h, inst.bands.phi)
    return 2 * e, ny, dny


def build_instance(sc: Scenario) -> Instance:
    num = sc.numerics
    veh = vehicle_system(sc.vehicle)
    mesh = rl.make_mesh(num.element_length, veh.wheel_offsets, num.length_ahead, num.length_behind)
    bands = rl.rail_bands(sc.track.rail, mesh)
    speed = sc.speed
    s_init = num.start - num.run_in
    step_len = speed * num.dt
    n_total = int(round((num.run_in + num.passage) / step_len))
    rec_start = int(round(num.run_in / step_len))
    slots = n_slots(sc.track, mesh.r_front - mesh.r_rear)
    inst = Instance(
        scenario=sc, mesh=mesh, bands=bands, vehicle=veh, speed=speed, s_init=s_init,
        n_total=n_total, rec_start=rec_start, n_slots=slots, y_far=far_field(sc.track),
        wheel_dofs=np.array([2 * k for k in mesh.wheel_nodes], dtype=np.int64),
        u0=np.zeros(mesh.n_dof), a0_rail=np.zeros(mesh.n_dof), sleeper_lo=0, sleeper_hi=-1,
        ys0=np.zeros(slots), yb0=np.zeros(slots), as0=np.zeros(slots),
        x0=np.zeros(veh.n_dof), F0=veh.static_loads.copy(),
    )
    _static_start(inst)
    return inst


def _static_start(inst: Instance) -> None:
    """Static equilibrium of track and vehicle under gravity at t = 0 (speed zero), then the
    accelerations that the moving-frame equations give in that state (speed V)."""
    sc, mesh, bands, tr = inst.scenario, inst.mesh, inst.bands, inst.scenario.track
    n = mesh.n_dof
    yr_far, ys_far, yb_far = inst.y_far
    sw = 1.0 if tr.self_weight else 0.0
    P = inst.vehicle.static_loads
    kf = tr.winkler_k if tr.kind == "winkler" else 0.0
    lo, hi = sleepers_in_segment(inst.s_init, tr.sleeper_spacing, mesh.r_rear, mesh.r_front)
    if not tr.has_sleepers:
        lo, hi = 0, -1
    ns = hi - lo + 1
    nb = ns if tr.has_ballast_mass else 0
    N = n + ns + nb
    f = np.zeros(N)
    f[inst.wheel_dofs] += P
    if tr.kind != "winkler":  # on Winkler the rail weight and the far-field offset cancel
        f[:n] += sw * GRAVITY * bands.gravity
    pads = [pad_shape(inst, i * tr.sleeper_spacing - inst.s_init) for i in range(lo, hi + 1)]
    active = np.ones(ns, dtype=bool)
    for _ in range(20):
        A = np.zeros((N, N))
        A[:n, :n] = rl.band_to_dense(bands.stiffness(0.0, kf))
        rhs = f.copy()
        for k, (d, ny, _) in enumerate(pads):
            i = lo + k
            js, sl = n + k, slice(d, d + 4)
            A[sl, sl] += tr.k1 * np.outer(ny, ny)
            A[sl, js] -= tr.k1 * ny
            A[js, sl] -= tr.k1 * ny
            A[js, js] += tr.k1
            rhs[sl] -= tr.k1 * ny * yr_far
            rhs[js] += tr.k1 * yr_far + sw * tr.m_s * GRAVITY
            phi, gap, _tl = inst.support_params(i)
            k2 = tr.k2 * phi * active[k]
            A[js, js] += k2
            rhs[js] += k2 * gap
            if nb:
                jb = n + ns + k
                A[js, jb] -= k2
                A[jb, js] -= k2
                A[jb, jb] += k2 + tr.k3 + 2 * tr.k_bs
                rhs[js] -= 0.0
                rhs[jb] += sw * tr.m_b * GRAVITY - k2 * gap
                for nbr in (k - 1, k + 1):
                    if 0 <= nbr < ns:
                        A[jb, n + ns + nbr] -= tr.k_bs
                    else:
                        rhs[jb] += tr.k_bs * yb_far
        for p in mesh.fixed_dofs:
            A[p, :] = 0.0
            A[:, p] = 0.0
            A[p, p] = 1.0
            rhs[p] = 0.0
        sol = np.linalg.solve(A, rhs)
        ys = sol[n : n + ns]
        yb = sol[n + ns :] if nb else np.zeros(ns)
        new_active = active.copy()
        for k in range(ns):
            phi, gap, tl = inst.support_params(lo + k)
            if tl:
                new_active[k] = (ys[k] - yb[k]) > gap
        if np.array_equal(new_active, active):
            break
        active = new_active
    u = sol[:n]
    inst.u0 = u
    inst.sleeper_lo, inst.sleeper_hi = lo, hi
    for k in range(ns):
        s = slot_of(lo + k, inst.n_slots)
        inst.ys0[s], inst.yb0[s] = ys[k], yb[k]
    # vehicle on the statically deflected rail
    yw = u[inst.wheel_dofs] + yr_far + inst.contact_compression(P) + inst.roughness(
        inst.s_init - inst.vehicle.wheel_offsets)
    nq = inst.vehicle.n_upper
    inst.x0 = np.concatenate([inst.vehicle.static_upper(yw), yw]) if not inst.vehicle.prescribed \
        else np.zeros(inst.vehicle.n_dof)
    inst.F0 = P.copy()
    # accelerations at t = 0 from the moving-frame equations (v = 0 everywhere)
    V = inst.speed
    R = np.zeros(n)
    R[inst.wheel_dofs] += P
    if tr.kind != "winkler":
        R += sw * GRAVITY * bands.gravity
    for k, (d, ny, dny) in enumerate(pads):
        s = slot_of(lo + k, inst.n_slots)
        yr = ny @ u[d : d + 4] + yr_far
        pad = tr.k1 * (yr - ys[k]) + tr.c1 * (-V * (dny @ u[d : d + 4]))
        R[d : d + 4] -= ny * pad
        phi, gap, tl = inst.support_params(lo + k)
        sup = support_force(ys[k] - yb[k], 0.0, tr.k2, tr.c2, phi, gap, tl)
        inst.as0[s] = (pad - sup + sw * tr.m_s * GRAVITY) / tr.m_s
    R -= rl.band_matvec(bands.stiffness(V, kf, tr.winkler_c if tr.kind == "winkler" else 0.0), u)
    Mf = rl.apply_fixed(bands.M, mesh.fixed_dofs)
    R[list(mesh.fixed_dofs)] = 0.0
    inst.a0_rail = rl.band_solve(rl.band_lu(Mf), R)


def newmark_constants(dt: float, gamma: float, beta: float) -> dict[str, float]:
    """Coefficients of Newmark's method in displacement form (Bathe's notation)."""
    return dict(
        a0=1.0 / (beta * dt * dt), a1=gamma / (beta * dt), a2=1.0 / (beta * dt),
        a3=1.0 / (2.0 * beta) - 1.0, a4=gamma / beta - 1.0, a5=0.5 * dt * (gamma / beta - 2.0),
        a6=dt * (1.0 - gamma), a7=gamma * dt,
    )


def rail_damping_stiffness(inst: Instance) -> tuple[np.ndarray, np.ndarray]:
    tr = inst.track
    kf = tr.winkler_k if tr.kind == "winkler" else 0.0
    cf = tr.winkler_c if tr.kind == "winkler" else 0.0
    return inst.bands.damping(inst.speed, cf), inst.bands.stiffness(inst.speed, kf, cf)


def effective_factor(inst: Instance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LU of the Newmark effective rail matrix (fixed DOFs constrained), the unit-contact-force
    responses Z (shape (n_wheels, n_dof)) and the contact compliance S (n_wheels, n_wheels):
    the compression change of wheel j per unit force at wheel k, rail plus wheel inertia."""
    num = inst.scenario.numerics
    c = newmark_constants(num.dt, num.newmark_gamma, num.newmark_beta)
    C, K = rail_damping_stiffness(inst)
    keff = rl.apply_fixed(K + c["a0"] * inst.bands.M + c["a1"] * C, inst.mesh.fixed_dofs)
    lu = rl.band_lu(keff)
    nw = inst.vehicle.n_wheels
    e = np.zeros((nw, inst.mesh.n_dof))
    e[np.arange(nw), inst.wheel_dofs] = 1.0
    Z = rl.band_solve(lu, e)
    S = Z[:, inst.wheel_dofs].T.copy()
    if not inst.vehicle.prescribed:
        mw = inst.vehicle.mass[inst.vehicle.n_upper :]
        S += np.diag(1.0 / (c["a0"] * mw))
    return lu, Z, S
