"""One instance discretised: mesh, matrices, supports, vehicle, initial state, run length.

Both integrators (the Taichi batch in ``tmem.engine`` and the single-instance reference in
``tmem.reference``) start from this data, so they solve the same discretised equations.

Rail unknowns are the deflection *relative to the far-field state* ``y_far`` (nonzero only
with self-weight): ``y_rail = u + y_far`` on y-DOFs; sleepers and ballast masses are absolute.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import rail as rl
from .model import GRAVITY, Scenario
from . import laws
from .laws import slot_of
from .track import element_position, far_field, n_slots, sleepers_in_segment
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
    xd0: np.ndarray  # their rates
    xdd0: np.ndarray  # and accelerations
    F0: np.ndarray  # contact forces, shape (n_wheels,)
    # a gridded rail profile (tmem.irregularity.profile_grid): x0 [m], dx [m], values [m]
    profile: tuple[float, float, np.ndarray] | None = None
    profile_coef: np.ndarray | None = None  # its spline coefficients (tmem.laws)
    # [m] track positions where a wheel is "near the voids" (void_window); None: nowhere
    window: tuple[float, float] | None = None

    @property
    def track(self):
        return self.scenario.track

    @property
    def dt(self) -> float:
        return self.scenario.numerics.dt

    def time(self, step: np.ndarray | int) -> np.ndarray | float:
        """[s] after ``step`` steps: the steps of the run-in's coarse part (run_in_dt), then
        steps of dt."""
        sc = self.scenario
        step = np.asarray(step)
        if not sc.coarse_run_in:
            return step * self.dt
        n_c = sc.coarse_steps
        return np.where(step <= n_c, step * sc.run_in_dt, n_c * sc.run_in_dt + (step - n_c) * self.dt)

    def position(self, step: np.ndarray | int) -> np.ndarray | float:
        """Front-wheel x [m] after ``step`` steps."""
        return self.s_init + self.speed * self.time(step)

    def phase_origin(self, dt: float) -> float:
        """s_init of the steps of ``dt``: x = phase_origin(dt) + V n dt after step n (the
        kernel's positions). The run-in's coarse steps start from s_init; the steps of dt
        after them continue from x(n_c)."""
        sc = self.scenario
        if not sc.coarse_run_in or dt == sc.run_in_dt:
            return self.s_init
        return self.s_init + self.speed * (sc.coarse_steps * (sc.run_in_dt - dt))

    def roughness(self, x: np.ndarray) -> np.ndarray:
        """Rail profile z [m] at track positions x [m] (tmem.laws)."""
        irr = self.scenario.irregularity
        if irr.kind == "sine":
            return laws.sine_irregularity(x, irr.amplitude, irr.wavelength)
        if self.profile is not None:
            x0, dx, _ = self.profile
            return laws.profile_value(x, x0, 1.0 / dx, self.profile_coef)
        return np.zeros_like(np.asarray(x, dtype=float))

    def supports(self, idx) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(phi, gap, tensionless) of the supports under the sleepers ``idx`` (arrays of
        idx's shape): a void's support keeps 1 - loss of its stiffness and damping behind
        its gap, and is tensionless; the others are whole, and tensionless as the track."""
        idx = np.asarray(idx)
        phi = np.ones(idx.shape)
        gap = np.zeros(idx.shape)
        tl = np.full(idx.shape, bool(self.track.tensionless_ballast))
        for v in reversed(self.scenario.voids):  # the first void of a sleeper wins
            at = idx == v.sleeper
            phi[at], gap[at], tl[at] = 1.0 - v.loss, v.gap, True
        return phi, gap, tl

    def support_params(self, i: int) -> tuple[float, float, bool]:
        """(phi, gap, tensionless) of the support under sleeper i (:meth:`supports`)."""
        phi, gap, tl = self.supports(i)
        return float(phi), float(gap), bool(tl)

    def contact_compression(self, force: np.ndarray) -> np.ndarray:
        """Contact compression [m] that carries ``force`` [N] (zero for a prescribed load)."""
        c = self.scenario.contact
        if self.vehicle.prescribed:
            return np.zeros_like(force)
        return laws.contact_compression(force, c.kind, c.G, c.k_H)


def pad_shape(inst: Instance, r: float) -> tuple[int, np.ndarray, np.ndarray, float, float]:
    """First DOF of the element holding point r, Ny and dNy/dr there (shape (4,)), the
    factor 1 / (1 + k1 g) by which the rail's in-element compliance g softens the pad at
    rest, and dg/dr there."""
    e, xi = element_position(r, inst.mesh.r_rear, inst.mesh.h, inst.mesh.n_elem)
    ny, dny = rl.deflection_shape(xi, inst.mesh.h, inst.bands.phi)
    g, dg = rl.in_element_compliance_and_slope(xi, inst.mesh.h, inst.track.rail.EI,
                                               inst.track.rail.kappa_GA)
    return 2 * e, ny, dny, float(laws.pad_softening(inst.track.k1, 0.0, 0.0, g, dg)), float(dg)


# A wheel is near the voids from 3 sleeper spacings before the first void to 5 after the last:
# on the section 4.2 track at 320 km/h (one hanging sleeper, smooth rail) the largest contact
# force is 0.6 m past the void and the largest change of force 0.6-1.8 m past it, both inside;
# beyond, the wheels' decaying rebound and, on a random profile, the profile's own worst
# spots take over (tools/window_study.py, docs/irregularity.md).
WINDOW_BEFORE, WINDOW_AFTER = 3, 5  # [sleeper spacings]


def void_window(sc: Scenario) -> tuple[float, float] | None:
    """[m] the track positions where a wheel is near the voids of ``sc`` (None: no voids)."""
    if not sc.voids:
        return None
    ls = sc.track.sleeper_spacing
    xs = [v.sleeper * ls for v in sc.voids]
    return min(xs) - WINDOW_BEFORE * ls, max(xs) + WINDOW_AFTER * ls


def rail_profile(sc: Scenario, vehicle: VehicleSystem | None = None
                 ) -> tuple[float, float, np.ndarray] | None:
    """The gridded rail profile (x0 [m], dx [m], z [m]) of a run of ``sc`` over the stretch
    its wheels cover (tmem.irregularity.run_stretch), None unless the profile is gridded."""
    if not sc.irregularity.gridded:
        return None
    from .irregularity import profile_grid, run_stretch

    veh = vehicle_system(sc.vehicle) if vehicle is None else vehicle
    num = sc.numerics
    first, last = run_stretch(num.start - num.run_in, num.run_in + num.passage,
                              float(np.max(veh.wheel_offsets, initial=0.0)))
    return profile_grid(sc.irregularity, first, last)


def build_instance(sc: Scenario, vehicle: VehicleSystem | None = None,
                   window: tuple[float, float] | None = None) -> Instance:
    """Discretise ``sc``; ``vehicle`` replaces the scenario's vehicle model (e.g. several
    cars: ``tmem.vehicle.coupled``); ``window`` the track positions [m] where the largest
    contact force near the voids is taken (default :func:`void_window`; a twin without
    voids takes its partner's)."""
    num = sc.numerics
    veh = vehicle_system(sc.vehicle) if vehicle is None else vehicle
    mesh = rl.mesh_for(num, veh.wheel_offsets)
    bands = _rail_bands(sc.track.rail, mesh)
    speed = sc.speed
    s_init = num.start - num.run_in
    n_total = sc.n_steps
    rec_start = sc.first_recorded_step  # row 0 = state after this step
    slots = n_slots(sc.track, mesh.r_front - mesh.r_rear)
    inst = Instance(
        scenario=sc, mesh=mesh, bands=bands, vehicle=veh, speed=speed, s_init=s_init,
        n_total=n_total, rec_start=rec_start, n_slots=slots, y_far=far_field(sc.track),
        wheel_dofs=np.array([2 * k for k in mesh.wheel_nodes], dtype=np.int64),
        u0=np.zeros(mesh.n_dof), a0_rail=np.zeros(mesh.n_dof), sleeper_lo=0, sleeper_hi=-1,
        ys0=np.zeros(slots), yb0=np.zeros(slots), as0=np.zeros(slots),
        x0=np.zeros(veh.n_dof), xd0=np.zeros(veh.n_dof), xdd0=np.zeros(veh.n_dof),
        F0=veh.static_loads.copy(),
        window=window if window is not None else void_window(sc),
    )
    inst.profile = rail_profile(sc, veh)
    if inst.profile is not None:
        inst.profile_coef = laws.spline_coefficients(inst.profile[2])
    st = _static_start(inst)
    inst.u0, inst.sleeper_lo, inst.sleeper_hi = st.u, st.lo, st.hi
    inst.ys0, inst.yb0, inst.x0, inst.F0 = st.ys.copy(), st.yb.copy(), st.x.copy(), st.F.copy()
    if sc.irregularity.kind != "none" and not veh.prescribed:
        _running_start(inst, st.x)
    # accelerations that the moving-frame equations give in the static state at speed V
    inst.a0_rail = speed * st.acc_rail_v + speed * speed * st.acc_rail_v2
    inst.as0 = speed * st.acc_sleeper_v
    return inst


def _running_start(inst: Instance, static_x: np.ndarray) -> None:
    """The vehicle's state at the start of a run on a rail profile, from its static state
    ``static_x`` (upper DOFs, then wheels) on smooth rail: the wheels on the
    profile (at rest: a wheel on the track does not follow the short waves, and on a
    roughness of 2 kHz starting it at V dz/dx left a transient the lightly damped track
    kept), and the car body and bogies as they are after a long
    run on it (tmem.vehicle.VehicleSystem.running_upper: wheels following the profile on a
    rigid track, from static equilibrium some ten time constants of the slowest upper mode
    earlier). Starting the upper DOFs at rest instead leaves a memory of the start that the
    heavily damped suspension forgets slowly (a time constant of 0.27 s, 22 m at 300 km/h,
    for the paper's vehicle): a run-in would have to be long. The track's own start
    transient dies within a few metres."""
    veh, V, s0 = inst.vehicle, inst.speed, inst.s_init
    off = veh.wheel_offsets
    nq = veh.n_upper
    wheels_static = static_x[nq:]  # its upper part is static_upper of these
    z_at = inst.roughness
    if nq:
        t = veh.run_up_times()  # the wheels' track positions are s0 + V t - off, (N + 1, nw)
        if inst.profile is not None:  # the run's grid covers the run only: the run-up's own
            from .irregularity import profile_grid

            x0, dx, zg = profile_grid(inst.scenario.irregularity,
                                      s0 + V * t[0] - float(np.max(off)) - 1.0,
                                      s0 - float(np.min(off)) + 1.0)
            # the grid values linearly interpolated (1/32 of the shortest wavelength apart:
            # it moves the upper DOFs' rates by ~1e-3 of themselves, against the spline), at
            # the positions' grid coordinates (x - x0) / dx
            t_grid = (V / dx) * t[:, None] + ((s0 - x0) / dx - off / dx)[None, :]
            i = np.minimum(t_grid.astype(np.int64), len(zg) - 2)
            zi = zg[i]
            w = zi + (t_grid - i) * (zg[i + 1] - zi)
        else:
            w = z_at(s0 + V * t[:, None] - off[None, :])
        q, qd = veh.running_upper(w)
        q = static_x[:nq] + q
    else:
        q = qd = np.zeros(0)
    yw = wheels_static + inst.roughness(s0 - off)
    inst.x0 = np.concatenate([q, yw])
    inst.xd0 = np.concatenate([qd, np.zeros(len(off))])
    # accelerations from the forces of that state (the contact forces stay the static ones)
    f = veh.gravity - veh.K @ inst.x0 - veh.C @ inst.xd0
    f[nq:] -= inst.F0
    inst.xdd0 = f / veh.mass


_BANDS_CACHE: dict = {}


def _rail_bands(rail, mesh) -> rl.RailBands:
    key = (rail, mesh)
    if key not in _BANDS_CACHE:
        _BANDS_CACHE[key] = rl.rail_bands(rail, mesh)
    return _BANDS_CACHE[key]


@dataclass(frozen=True)
class _StaticState:
    u: np.ndarray
    lo: int
    hi: int
    ys: np.ndarray
    yb: np.ndarray
    x: np.ndarray
    F: np.ndarray
    acc_rail_v: np.ndarray  # rail acceleration per unit speed [1/s]
    acc_rail_v2: np.ndarray  # per unit speed squared [1/m]
    acc_sleeper_v: np.ndarray  # sleeper slots, per unit speed


_STATIC_CACHE: dict = {}


def _static_start(inst: Instance) -> _StaticState:
    """Static equilibrium of track and vehicle under gravity at t = 0 (speed zero) on smooth
    rail (the profile lifts the vehicle only: build_instance adds it), and the
    accelerations that the moving-frame equations then give, which are linear in V (pad
    damper and Winkler damper: dy/dt|x = -V y_r) plus quadratic (convective inertia V^2 y_rr).

    Independent of speed and of voids ahead of the segment, so cached: an ensemble pays once.
    """
    sc, mesh, tr = inst.scenario, inst.mesh, inst.scenario.track
    lo, hi = sleepers_in_segment(inst.s_init, tr.sleeper_spacing, mesh.r_rear, mesh.r_front)
    if not tr.has_sleepers:
        lo, hi = 0, -1
    near = tuple(v for v in sc.voids if lo <= v.sleeper <= hi)
    veh = inst.vehicle
    vehicle_key = tuple(a.tobytes() for a in (veh.mass, veh.K, veh.gravity, veh.static_loads,
                                              veh.wheel_offsets)) + (veh.n_upper, veh.prescribed)
    # the rail profile only lifts the vehicle (build_instance): not part of the key, so that
    # an ensemble with a realisation per sample still pays once
    key = (tr, vehicle_key, sc.contact, mesh, inst.s_init, near)
    if key not in _STATIC_CACHE:
        _STATIC_CACHE[key] = _solve_static(inst, lo, hi)
    return _STATIC_CACHE[key]


def _solve_static(inst: Instance, lo: int, hi: int) -> _StaticState:
    mesh, bands, tr = inst.mesh, inst.bands, inst.scenario.track
    n = mesh.n_dof
    yr_far, ys_far, yb_far = inst.y_far
    sw = 1.0 if tr.self_weight else 0.0
    P = inst.vehicle.static_loads
    kf = tr.winkler_k if tr.kind == "winkler" else 0.0
    cf = tr.winkler_c if tr.kind == "winkler" else 0.0
    ns = hi - lo + 1
    nb = ns if tr.has_ballast_mass else 0
    N = n + ns + nb
    f = np.zeros(N)
    f[inst.wheel_dofs] += P
    if tr.kind != "winkler":  # on Winkler the rail weight and the far-field offset cancel
        f[:n] += sw * GRAVITY * bands.gravity
    pads = [pad_shape(inst, i * tr.sleeper_spacing - inst.s_init) for i in range(lo, hi + 1)]
    K0 = rl.band_to_dense(bands.stiffness(0.0, kf))
    active = np.ones(ns, dtype=bool)
    for _ in range(20):
        A = np.zeros((N, N))
        A[:n, :n] = K0
        rhs = f.copy()
        for k, (d, ny, _, soft, _dg) in enumerate(pads):
            js, sl = n + k, slice(d, d + 4)
            k1 = tr.k1 * soft
            A[sl, sl] += k1 * np.outer(ny, ny)
            A[sl, js] -= k1 * ny
            A[js, sl] -= k1 * ny
            A[js, js] += k1
            rhs[sl] -= k1 * ny * yr_far
            rhs[js] += k1 * yr_far + sw * tr.m_s * GRAVITY
            phi, gap, _tl = inst.support_params(lo + k)
            k2 = tr.k2 * phi * active[k]
            A[js, js] += k2
            rhs[js] += k2 * gap
            if nb:
                jb = n + ns + k
                A[js, jb] -= k2
                A[jb, js] -= k2
                A[jb, jb] += k2 + tr.k3 + 2 * tr.k_bs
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
        # SuperLU, not LAPACK: the result must not depend on the BLAS thread count (an
        # instance's numbers are bitwise reproducible in any process)
        sol = spla.spsolve(sp.csc_matrix(A), rhs)
        ys = sol[n : n + ns]
        yb = sol[n + ns :] if nb else np.zeros(ns)
        phi, gap, tl = inst.supports(np.arange(lo, hi + 1))
        # engaged supports in statics (no rate): the law with dd = 0
        _, new_active = laws.support_force(ys - yb, 0.0, tr.k2, 0.0, phi, gap, tl.astype(bool))
        if np.array_equal(new_active, active):
            break
        active = new_active
    u = sol[:n]
    ys_slots, yb_slots, as_v = np.zeros(inst.n_slots), np.zeros(inst.n_slots), np.zeros(inst.n_slots)
    rv = np.zeros(n)  # rail load per unit V in the static state: pad dampers, Winkler damper
    for k, (d, ny, dny, soft, dg) in enumerate(pads):
        s = slot_of(lo + k, inst.n_slots)
        ys_slots[s], yb_slots[s] = ys[k], yb[k]
        sr = dny @ u[d : d + 4]
        p0 = tr.k1 * soft * (ny @ u[d : d + 4] + yr_far - ys[k])  # static pad force
        # in the static state at speed V the pad damper sees dw/dt = -V (dN/dr u - dg/dr P):
        # the pad force gains V pv (first order in V), on the sleeper and back on the rail
        pv = tr.c1 * soft * (dg * p0 - sr)
        rv[d : d + 4] -= ny * pv
        as_v[s] = pv / tr.m_s
    rv += cf * rl.band_matvec(bands.Wd, u) + rl.band_matvec(bands.Ad, u)  # dampers fixed to x
    rv2 = rl.band_matvec(bands.Kc, u)
    Mlu = _mass_factor(bands, mesh)
    rhs = np.stack([rv, rv2])
    rhs[:, list(mesh.fixed_dofs)] = 0.0
    acc = rl.band_solve(Mlu, rhs)
    yw = u[inst.wheel_dofs] + yr_far + inst.contact_compression(P)  # on smooth rail
    x = (np.concatenate([inst.vehicle.static_upper(yw), yw]) if not inst.vehicle.prescribed
         else np.zeros(inst.vehicle.n_dof))
    return _StaticState(u=u, lo=lo, hi=hi, ys=ys_slots, yb=yb_slots, x=x, F=P.copy(),
                        acc_rail_v=acc[0], acc_rail_v2=acc[1], acc_sleeper_v=as_v)


_MASS_LU: dict = {}


def _mass_factor(bands: rl.RailBands, mesh: rl.RailMesh) -> np.ndarray:
    key = id(bands)
    if key not in _MASS_LU:
        _MASS_LU[key] = rl.band_lu(rl.apply_fixed(bands.M, mesh.fixed_dofs))
    return _MASS_LU[key]


def newmark_constants(dt: float, gamma: float, beta: float) -> dict[str, float]:
    """Coefficients of Newmark's method in displacement form (Bathe's notation)."""
    return dict(
        a0=1.0 / (beta * dt * dt), a1=gamma / (beta * dt), a2=1.0 / (beta * dt),
        a3=1.0 / (2.0 * beta) - 1.0, a4=gamma / beta - 1.0, a5=0.5 * dt * (gamma / beta - 2.0),
        a6=dt * (1.0 - gamma), a7=gamma * dt,
    )


def _winkler(inst: Instance) -> tuple[float, float]:
    """(k_f, c_f) of the track's Winkler foundation (zero for a discretely supported one)."""
    tr = inst.track
    return (tr.winkler_k, tr.winkler_c) if tr.kind == "winkler" else (0.0, 0.0)


def rail_damping_stiffness(inst: Instance) -> tuple[np.ndarray, np.ndarray]:
    kf, cf = _winkler(inst)
    return inst.bands.damping(inst.speed, cf), inst.bands.stiffness(inst.speed, kf, cf)


def effective_factors(insts: list[Instance], dt: float | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For instances sharing mesh, rail and wheel layout: LU of each Newmark effective rail
    matrix (fixed DOFs constrained), shape (B, n, 7); the unit-contact-force responses Z,
    shape (B, n_wheels, n_dof); the contact compliance S, shape (B, n_wheels, n_wheels): the
    compression change of wheel j per unit force at wheel k, rail plus wheel inertia. At the
    time step ``dt`` (default: each instance's numerics.dt)."""
    first = insts[0]
    cs = [newmark_constants(i.scenario.numerics.dt if dt is None else dt,
                            i.scenario.numerics.newmark_gamma,
                            i.scenario.numerics.newmark_beta) for i in insts]
    if all(i.bands is first.bands for i in insts):  # one rail: the stack at once
        # per-instance coefficients as (B, 1, 1) columns, or scalars where the stack shares
        # them (the step's constants of a batch, a track without a Winkler foundation)
        col = lambda xs: (float(xs[0]) if len(set(xs)) == 1  # noqa: E731
                          else np.array(xs, dtype=float)[:, None, None])
        kf, cf = (col(v) for v in zip(*(_winkler(i) for i in insts)))
        V = np.array([i.speed for i in insts], dtype=float)[:, None, None]
        keff = first.bands.effective(V, col([c["a0"] for c in cs]), col([c["a1"] for c in cs]),
                                     kf, cf)
    else:
        keff = np.stack([inst.bands.effective(inst.speed, c["a0"], c["a1"], *_winkler(inst))
                         for inst, c in zip(insts, cs)])
    keff = rl.apply_fixed(keff, first.mesh.fixed_dofs)
    from .engine.kernels import band_lu_stack, band_solve_stack  # rl.band_lu, compiled

    lu = band_lu_stack(keff)
    nw = first.vehicle.n_wheels
    e = np.zeros((nw, first.mesh.n_dof))
    e[np.arange(nw), first.wheel_dofs] = 1.0
    Z = band_solve_stack(lu, np.broadcast_to(e, (len(insts),) + e.shape))
    S = np.swapaxes(Z[:, :, first.wheel_dofs], 1, 2).copy()
    for k, (inst, c) in enumerate(zip(insts, cs)):
        if not inst.vehicle.prescribed:
            S[k] += np.diag(1.0 / (c["a0"] * inst.vehicle.mass[inst.vehicle.n_upper:]))
    return lu, Z, S
