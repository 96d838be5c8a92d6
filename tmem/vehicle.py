"""Vehicle models as linear mass-spring-damper systems over their wheels (Eq. 2a).

DOF vector ``x = [q; w]``: the upper DOFs ``q`` (car body, bogies, or a sprung mass) followed by
the wheel DOFs ``w``. Downward positive; pitch angles positive nose-down, so a point at
longitudinal offset ``a`` (positive forward) of a body with bounce ``y`` and pitch ``theta``
moves by ``y + a theta``.

ten_dof: q = [y_car, theta_car, y_bogie_front, theta_bogie_front, y_bogie_rear,
theta_bogie_rear], w = [wheelset 1 (front) .. 4 (rear)]; wheel offsets behind the front wheel
0, 2 l2, 2 l1, 2 l1 + 2 l2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import GRAVITY, Vehicle

# Output column of each upper DOF q, by vehicle kind (tmem.io.outputs, tmem.io.recording)
UPPER_COLUMNS = {
    "ten_dof": ("car_body_displacement_m", "car_body_pitch_rad", "front_bogie_displacement_m",
                "front_bogie_pitch_rad", "rear_bogie_displacement_m", "rear_bogie_pitch_rad"),
    "wheel": ("sprung_mass_displacement_m",),
    "load": (),
}


@dataclass(frozen=True)
class VehicleSystem:
    """Linear vehicle: ``M xdd + C xd + K x = f_gravity - B F`` (F: contact forces, up on the
    wheels).

    mass : ndarray, shape (nd,) [kg or kg m^2] (diagonal mass matrix)
    K, C : ndarray, shape (nd, nd) [N/m, N s/m]
    gravity : ndarray, shape (nd,) [N], constant forces (weights and static load)
    n_upper : number of upper DOFs ``q``; the remaining ``n_wheels`` DOFs are the wheels
    wheel_offsets : ndarray, shape (n_wheels,) [m], distance of each wheel behind the front one
    prescribed : True for kind "load": no DOFs, the contact force is the constant static load
    """

    mass: np.ndarray
    K: np.ndarray
    C: np.ndarray
    gravity: np.ndarray
    n_upper: int
    wheel_offsets: np.ndarray
    static_loads: np.ndarray
    prescribed: bool = False

    @property
    def n_wheels(self) -> int:
        return len(self.wheel_offsets)

    @property
    def n_dof(self) -> int:
        return len(self.mass)

    def static_upper(self, wheel_disp: np.ndarray) -> np.ndarray:
        """Upper DOFs in static equilibrium on wheels displaced by ``wheel_disp`` [m]."""
        nq = self.n_upper
        if nq == 0:
            return np.zeros(0)
        rhs = self.gravity[:nq] - self.K[:nq, nq:] @ wheel_disp
        return np.linalg.solve(self.K[:nq, :nq], rhs)

    def upper_decay_rate(self) -> float:
        """[1/s] the decay rate of the slowest mode of the upper DOFs on fixed wheels."""
        return float(-np.max(np.linalg.eigvals(_upper_state_matrix(self)).real))

    def run_up_duration(self) -> float:
        """[s] how long :meth:`running_upper` lets the vehicle run before the start."""
        G, _, _, _ = _run_up_operator(self)
        return (G.shape[1] // self.n_wheels - 1) * RUN_UP_STEP_S

    def run_up_times(self) -> np.ndarray:
        """[s] the times -N h .. 0 of the rows of :meth:`running_upper`'s wheel path
        (read-only)."""
        return _run_up_operator(self)[3]

    def running_upper(self, wheel_path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Upper DOFs q and their rates [m, rad, m/s, rad/s] of a vehicle that has run on
        wheels following ``wheel_path`` (shape (N + 1, n_wheels) [m]: the wheels'
        displacements from their static ones at the times -N h .. 0, h = RUN_UP_STEP_S,
        N h = :meth:`run_up_duration`), starting from static equilibrium on its first row:
        the state that the vehicle's slow, heavily damped modes reach on a rail profile, so
        that a run starting there needs no long run-in. Deviations from ``static_upper``,
        exact for wheels moving linearly between the rows."""
        nq = self.n_upper
        G, P, R, _ = _run_up_operator(self)
        w = np.asarray(wheel_path, dtype=float)
        rows = G.shape[1] // self.n_wheels
        if w.shape != (rows, self.n_wheels):
            raise ValueError(f"wheel_path must have shape {(rows, self.n_wheels)}, got {w.shape}")
        s0 = np.zeros(2 * nq)
        s0[:nq] = R @ w[0]
        s = P @ s0 + G @ w.ravel()
        return s[:nq], s[nq:]


# The run-up on the rail profile before a run (VehicleSystem.running_upper): its time step
# [s] (the wheels' path is linear in between: 10 points per period of a 1 m wave at
# 350 km/h, far above the car body's and bogies' modes) and its length, in time constants of the slowest upper mode
RUN_UP_STEP_S = 1e-3
RUN_UP_DECAYS = 10.0
RUN_UP_MAX_S = 5.0  # a suspension without damping forgets nothing: the run-up stops there


def _upper_state_matrix(veh: "VehicleSystem") -> np.ndarray:
    """A of the upper DOFs on fixed wheels, state s = [q; qd]: sd = A s."""
    nq = veh.n_upper
    minv = 1.0 / veh.mass[:nq]
    A = np.zeros((2 * nq, 2 * nq))
    A[:nq, nq:] = np.eye(nq)
    A[nq:, :nq] = -minv[:, None] * veh.K[:nq, :nq]
    A[nq:, nq:] = -minv[:, None] * veh.C[:nq, :nq]
    return A


def _run_up_operator(veh: "VehicleSystem"
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(G, Phi_N, R, t) of VehicleSystem.running_upper: the upper state after N steps of h =
    RUN_UP_STEP_S is Phi_N s_0 + sum_k G_k w_k over the wheel displacements w_k at the
    steps k = 0..N (oldest first), exact for wheels moving linearly within each step; G
    holds the G_k side by side, shape (2 n_upper, (N + 1) n_wheels), so that the sum is one
    product with the raveled path; R = -K_qq^-1 K_qw, the static upper DOFs per unit wheel
    displacement; t the times of the path's rows."""
    key = (veh.mass.tobytes(), veh.K.tobytes(), veh.C.tobytes(), veh.n_upper)
    hit = _RUN_UP_CACHE.get(key)
    if hit is not None:
        return hit
    from scipy.linalg import expm

    nq, nw = veh.n_upper, veh.n_wheels
    h = RUN_UP_STEP_S
    minv = 1.0 / veh.mass[:nq]
    # state s = [q; qd]: sd = A s + Bw w + Bv wd, w the wheels' displacements
    A = _upper_state_matrix(veh)
    Bw = np.zeros((2 * nq, nw))
    Bv = np.zeros((2 * nq, nw))
    Bw[nq:] = -minv[:, None] * veh.K[:nq, nq:]
    Bv[nq:] = -minv[:, None] * veh.C[:nq, nq:]
    # within a step w = w_k + t r, r = (w_{k+1} - w_k) / h: augmented state [s; w; r]
    m = 2 * nq
    aug = np.zeros((m + 2 * nw, m + 2 * nw))
    aug[:m, :m], aug[:m, m : m + nw], aug[:m, m + nw :] = A, Bw, Bv
    aug[m : m + nw, m + nw :] = np.eye(nw)
    E = expm(aug * h)
    Phi, E_w, E_r = E[:m, :m], E[:m, m : m + nw], E[:m, m + nw :] / h
    rate = veh.upper_decay_rate()
    T = RUN_UP_MAX_S if rate * RUN_UP_MAX_S <= RUN_UP_DECAYS else RUN_UP_DECAYS / rate
    n = int(np.ceil(T / h))
    G = np.zeros((n + 1, m, nw))
    P = np.eye(m)  # Phi^(n - 1 - k) for k = n - 1 down to 0
    for k in range(n - 1, -1, -1):
        G[k] += P @ (E_w - E_r)
        G[k + 1] += P @ E_r
        P = Phi @ P
    G = np.ascontiguousarray(G.transpose(1, 0, 2).reshape(m, -1))
    R = -np.linalg.solve(veh.K[:nq, :nq], veh.K[:nq, nq:])
    t = np.linspace(-n * h, 0.0, n + 1)
    for arr in (G, P, R, t):
        arr.flags.writeable = False
    _RUN_UP_CACHE[key] = (G, P, R, t)
    return G, P, R, t


_RUN_UP_CACHE: dict = {}


def _spring_matrix(n: int, links: list[tuple[float, dict[int, float]]]) -> np.ndarray:
    """Sum of k b b^T over springs with connection vectors b (dict DOF -> coefficient)."""
    k = np.zeros((n, n))
    for stiff, conn in links:
        b = np.zeros(n)
        for dof, coef in conn.items():
            b[dof] += coef
        k += stiff * np.outer(b, b)
    return k


def vehicle_system(v: Vehicle) -> VehicleSystem:
    """The DOFs, matrices and wheel layout of the vehicle model ``v``: one object per model
    (cached; its arrays are read-only, the instances of a run share it)."""
    hit = _SYSTEMS.get(v)
    if hit is None:
        hit = _vehicle_system(v)
        for arr in (hit.mass, hit.K, hit.C, hit.gravity, hit.wheel_offsets, hit.static_loads):
            arr.flags.writeable = False
        if len(_SYSTEMS) >= 64:
            _SYSTEMS.clear()
        _SYSTEMS[v] = hit
    return hit


_SYSTEMS: dict = {}


def _vehicle_system(v: Vehicle) -> VehicleSystem:
    g = GRAVITY
    if v.kind == "ten_dof":
        f = 0.5 if v.mass_reading == "half" else 1.0
        mc, ic, mb, ib, mw = f * v.m_c, f * v.I_c, f * v.m_bogie, f * v.I_bogie, f * v.m_w
        kp, cp, ks, cs = f * v.k_p, f * v.c_p, f * v.k_s, f * v.c_s
        l1, l2 = v.l1, v.l2
        # DOFs: 0 y_c, 1 th_c, 2 y_bf, 3 th_bf, 4 y_br, 5 th_br, 6..9 wheels front to rear
        sec = [({2: 1.0, 0: -1.0, 1: -l1}), ({4: 1.0, 0: -1.0, 1: +l1})]
        prim = [
            {6: 1.0, 2: -1.0, 3: -l2},
            {7: 1.0, 2: -1.0, 3: +l2},
            {8: 1.0, 4: -1.0, 5: -l2},
            {9: 1.0, 4: -1.0, 5: +l2},
        ]
        K = _spring_matrix(10, [(ks, c) for c in sec] + [(kp, c) for c in prim])
        C = _spring_matrix(10, [(cs, c) for c in sec] + [(cp, c) for c in prim])
        mass = np.array([mc, ic, mb, ib, mb, ib, mw, mw, mw, mw])
        grav = g * np.array([mc, 0.0, mb, 0.0, mb, 0.0, mw, mw, mw, mw])
        offs = np.array([0.0, 2 * l2, 2 * l1, 2 * l1 + 2 * l2])
        static = np.full(4, (mc / 4 + mb / 2 + mw) * g)
        return VehicleSystem(mass, K, C, grav, 6, offs, static)
    if v.kind == "wheel":
        if v.sprung_mass > 0:
            K = _spring_matrix(2, [(v.k_p, {1: 1.0, 0: -1.0})])
            C = _spring_matrix(2, [(v.c_p, {1: 1.0, 0: -1.0})])
            mass = np.array([v.sprung_mass, v.m_w])
            grav = np.array([v.static_load - v.m_w * g, v.m_w * g])
            return VehicleSystem(mass, K, C, grav, 1, np.zeros(1), np.array([v.static_load]))
        return VehicleSystem(
            np.array([v.m_w]), np.zeros((1, 1)), np.zeros((1, 1)), np.array([v.static_load]), 0,
            np.zeros(1), np.array([v.static_load]),
        )
    if v.kind == "load":
        return VehicleSystem(
            np.array([1.0]), np.zeros((1, 1)), np.zeros((1, 1)), np.array([v.static_load]), 0,
            np.zeros(1), np.array([v.static_load]), prescribed=True,
        )
    raise ValueError(f"unknown vehicle kind {v.kind!r}")


def coupled(cars: "list[VehicleSystem]", front_wheel_gaps: "list[float]") -> VehicleSystem:
    """Several vehicles running one behind the other, coupled only through the track.

    ``front_wheel_gaps[k]`` [m] is the distance from the front wheel of car k to the front
    wheel of car k + 1. DOFs: every car's upper DOFs (car order), then every car's wheels,
    front to rear; wheel offsets behind the first car's front wheel.
    """
    if len(front_wheel_gaps) != len(cars) - 1:
        raise ValueError("one gap between each pair of consecutive cars")
    if any(c.prescribed for c in cars):
        raise ValueError("prescribed loads have no DOFs to couple")
    order_q = []  # (car, local DOF) of the combined DOF vector
    order_w = []
    for k, c in enumerate(cars):
        order_q += [(k, i) for i in range(c.n_upper)]
        order_w += [(k, i) for i in range(c.n_upper, c.n_dof)]
    order = order_q + order_w
    nd = len(order)
    K, C = np.zeros((nd, nd)), np.zeros((nd, nd))
    pos = {dof: p for p, dof in enumerate(order)}
    for k, c in enumerate(cars):
        idx = [pos[(k, i)] for i in range(c.n_dof)]
        K[np.ix_(idx, idx)] = c.K
        C[np.ix_(idx, idx)] = c.C
    starts = np.concatenate([[0.0], np.cumsum(front_wheel_gaps)])
    return VehicleSystem(
        mass=np.array([cars[k].mass[i] for k, i in order]), K=K, C=C,
        gravity=np.array([cars[k].gravity[i] for k, i in order]),
        n_upper=len(order_q),
        wheel_offsets=np.concatenate([c.wheel_offsets + s for c, s in zip(cars, starts)]),
        static_loads=np.concatenate([c.static_loads for c in cars]),
    )

