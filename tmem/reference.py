"""Single-instance reference integrator in NumPy/SciPy.

The same discretised equations as the Taichi batch (``tmem.instance`` builds both), but a
different integrator: *all* DOFs (rail, sleepers, ballast masses, vehicle) are advanced together
by implicit Newmark (average acceleration by default) on the assembled sparse system, with
Newton iterations on the nonlinear contact and tensionless supports, and the pad coupling
re-assembled at the sleeper positions of every step. Slow, simple and independent of the
explicit-implicit splitting: tests cross-check the batch against it, the benchmark uses it as
the baseline.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import rail as rl
from .instance import Instance, build_instance, newmark_constants, rail_damping_stiffness
from .model import GRAVITY, Scenario
from .results import RunResult
from . import laws
from .engine.layout import decode, encode, n_channels
from .laws import slot_of
from .track import sleepers_in_segment


def run_reference(scenario: Scenario, gamma: float = 0.5, beta: float = 0.25,
                  newton_tol: float = 1e-10, max_newton: int = 30,
                  max_steps: int | None = None) -> RunResult:
    """Simulate one instance with all-implicit Newmark + Newton (see module docstring).

    ``max_steps`` stops early (benchmarking); results then cover the steps done.
    """
    inst = build_instance(scenario)
    return _Reference(inst, gamma, beta, newton_tol, max_newton).run(max_steps)


class _Reference:
    def __init__(self, inst: Instance, gamma, beta, tol, max_newton):
        self.inst = inst
        sc, tr = inst.scenario, inst.scenario.track
        self.tr = tr
        self.gamma, self.beta = gamma, beta
        self.tol, self.max_newton = tol, max_newton
        n, ns, veh = inst.mesh.n_dof, inst.n_slots, inst.vehicle
        self.n, self.ns, self.nq, self.nw = n, ns, veh.n_upper, veh.n_wheels
        self.iS, self.iB, self.iV = n, n + ns, n + 2 * ns
        N = self.N = n + 2 * ns + veh.n_dof
        Cr, Kr = rail_damping_stiffness(inst)
        # constant linear parts: rail and vehicle
        M = sp.lil_matrix((N, N))
        C = sp.lil_matrix((N, N))
        K = sp.lil_matrix((N, N))
        M[:n, :n] = rl.band_to_sparse(inst.bands.M)
        C[:n, :n] = rl.band_to_sparse(Cr)
        K[:n, :n] = rl.band_to_sparse(Kr)
        v0 = self.iV
        M[v0:, v0:] = np.diag(veh.mass) if not veh.prescribed else np.eye(veh.n_dof)
        C[v0:, v0:] = veh.C
        K[v0:, v0:] = veh.K
        self.M0, self.C0, self.K0 = M.tocsr(), C.tocsr(), K.tocsr()
        self.set_step(sc.run_in_dt)  # the run-in's first step; run() changes to dt
        self.sw = tr.self_weight
        self.f0 = np.zeros(N)
        if tr.kind != "winkler" and tr.self_weight:
            self.f0[:n] += GRAVITY * inst.bands.gravity
        if not veh.prescribed:
            self.f0[v0:] += veh.gravity
        self.wdofs = inst.wheel_dofs
        self.ballasted = tr.kind == "ballasted"
        # the pads' in-element fields moving through the elements (tmem.rail, "Pads moving
        # through the elements"): their momentum on the rail's DOFs at the last step, and
        # 1 / dt (0 on the first step, which starts from its own)
        self.li = 1.0 if sc.numerics.in_element_inertia else 0.0
        self.pt_old = np.zeros(N)
        self.pt_new = np.zeros(N)
        self.idt = 0.0

    def set_step(self, dt: float) -> None:
        """Newmark constants and the Jacobian's constant part at time step dt."""
        self.dt = dt
        self.c = newmark_constants(dt, self.gamma, self.beta)
        self.J0 = (self.c["a0"] * self.M0 + self.c["a1"] * self.C0 + self.K0).tocsr()
        j0 = self.J0.tocoo()
        self.j0 = (j0.row, j0.col, j0.data)  # as triplets

    def _slot(self, i) -> int:
        return int(slot_of(i, self.ns))

    def run(self, max_steps):
        inst, tr = self.inst, self.tr
        n, ns, nw, nq, N = self.n, self.ns, self.nw, self.nq, self.N
        iS, iB, iV = self.iS, self.iB, self.iV
        x = np.zeros(N)
        v = np.zeros(N)
        a = np.zeros(N)
        x[:n], a[:n] = inst.u0, inst.a0_rail
        x[iS:iS + ns], x[iB:iB + ns], a[iS:iS + ns] = inst.ys0, inst.yb0, inst.as0
        x[iV:], v[iV:], a[iV:] = inst.x0, inst.xd0, inst.xdd0
        yr_far, ys_far, yb_far = inst.y_far
        hi_prev = inst.sleeper_hi
        nv = len(inst.scenario.voids)
        n_total = inst.n_total if max_steps is None else min(inst.n_total, max_steps)
        every = inst.scenario.numerics.record_every
        nrec = max((n_total - inst.rec_start) // every + 1, 0)
        hist = np.full((nrec, n_channels(nw, nv, nq)), np.nan)
        fmax, fmin = np.full(nw, -np.inf), np.full(nw, np.inf)
        dmax, vmax = -np.inf, -np.inf
        diverged = False
        F = inst.F0.copy()
        t0 = time.perf_counter()
        for step in range(n_total):
            if step == inst.scenario.coarse_steps and self.dt != inst.dt:  # a coarse part's end
                self.set_step(inst.dt)
            c, dt = self.c, self.dt
            if step > 0:  # the momentum's rate over this step (0 on the first)
                self.idt = 1.0 / dt
            s1 = inst.position(step + 1)
            if tr.has_sleepers:
                lo, hi = sleepers_in_segment(s1, tr.sleeper_spacing, inst.mesh.r_rear,
                                             inst.mesh.r_front)
                for i in range(hi_prev + 1, hi + 1):
                    s = self._slot(i)
                    x[iS + s], v[iS + s], a[iS + s] = ys_far, 0.0, 0.0
                    x[iB + s], v[iB + s], a[iB + s] = yb_far, 0.0, 0.0
                hi_prev = hi
            else:
                lo, hi = 0, -1
            xn, vn, an = x.copy(), v.copy(), a.copy()
            xp = xn + dt * vn + dt ** 2 * (0.5 - 1.0 / (c["a0"] * dt ** 2)) * an
            xk = xp.copy()
            ok = False
            for _it in range(self.max_newton):
                ak = c["a0"] * (xk - xn) - c["a2"] * vn - c["a3"] * an
                vk = vn + c["a6"] * an + c["a7"] * ak
                res, jac, F = self.residual(xk, vk, ak, s1, lo, hi)
                dx = spla.spsolve(jac.tocsc(), -res)
                xk = xk + dx
                if not np.all(np.isfinite(dx)):
                    break
                if np.max(np.abs(dx)) <= self.tol * (1e-3 + np.max(np.abs(xk))):
                    ok = True
                    break
            ak = c["a0"] * (xk - xn) - c["a2"] * vn - c["a3"] * an
            vk = vn + c["a6"] * an + c["a7"] * ak
            F, _ = self.contact(xk, s1)
            # the momentum at the last Newton iterate (within the tolerance of the converged)
            self.pt_old = self.pt_new.copy()
            x, v, a = xk, vk, ak
            if not ok and not np.all(np.isfinite(x)):
                diverged = True
                break
            if step + 1 >= inst.rec_start:
                defl = x[self.wdofs] + yr_far
                fmax, fmin = np.maximum(fmax, F), np.minimum(fmin, F)
                dmax = max(dmax, float(np.max(defl)))
                ysv, ybv = np.full(nv, np.nan), np.full(nv, np.nan)
                for k, vd in enumerate(inst.scenario.voids):
                    if lo <= vd.sleeper <= hi:
                        ysv[k] = x[iS + self._slot(vd.sleeper)]
                        if self.ballasted:
                            ybv[k] = x[iB + self._slot(vd.sleeper)]
                        vmax = max(vmax, ysv[k])
                m = step + 1 - inst.rec_start
                if m % every == 0:
                    wdisp = defl if inst.vehicle.prescribed else x[iV + nq:]
                    hist[m // every] = encode(dict(
                        contact_force=F, rail_deflection=defl, wheel_displacement=wdisp,
                        void_sleeper_displacement=ysv, void_ballast_displacement=ybv,
                        irregularity=(inst.roughness(s1 - inst.vehicle.wheel_offsets)
                                      if not inst.vehicle.prescribed else np.zeros(nw)),
                        vehicle_upper=x[iV:iV + nq]))
        wall = time.perf_counter() - t0
        rows = inst.rec_start + np.arange(nrec) * every
        return RunResult(
            scenario=inst.scenario, t=inst.time(rows), position=inst.position(rows),
            **decode(hist, nw, nv, nq, nv),
            static_wheel_load=inst.vehicle.static_loads.copy(), max_contact_force=fmax,
            min_contact_force=fmin, max_rail_deflection=dmax,
            max_void_sleeper_displacement=vmax if nv else float("nan"), diverged=diverged,
            dt=inst.dt, n_steps=n_total, wall_time_s=wall,
        )

    def contact(self, x, s1):
        """Contact forces F_j and their tangents dF/d(delta) at the state x."""
        inst = self.inst
        if inst.vehicle.prescribed:
            return inst.vehicle.static_loads.copy(), np.zeros(self.nw)
        c = inst.scenario.contact
        xw = s1 - inst.vehicle.wheel_offsets
        delta = (x[self.iV + self.nq:] - (x[self.wdofs] + inst.y_far[0]) - inst.roughness(xw))
        return laws.contact_force(delta, c.kind, c.G, c.k_H)

    def residual(self, x, v, a, s1, lo, hi):
        """Residual M a + f_int(x, v) - f_ext and its Newton Jacobian d/dx (vectorised over
        the sleepers in the segment)."""
        inst, tr, c = self.inst, self.tr, self.c
        ns, nq, N = self.ns, self.nq, self.N
        iS, iB, iV = self.iS, self.iB, self.iV
        yr_far, _, yb_far = inst.y_far
        V, a0, a1 = inst.speed, c["a0"], c["a1"]
        sw = GRAVITY if tr.self_weight else 0.0
        res = self.M0 @ a + self.C0 @ v + self.K0 @ x - self.f0
        rows, cols, vals = [], [], []  # Jacobian entries beyond a0 M + a1 C + K
        active = np.zeros(ns, dtype=bool)
        idx = np.arange(lo, hi + 1)
        if idx.size:
            sl = slot_of(idx, ns)
            active[sl] = True
            js, jb = iS + sl, iB + sl
            e, xi = laws.element_of((idx * tr.sleeper_spacing - s1 - inst.mesh.r_rear)
                                    / inst.mesh.h, inst.mesh.n_elem)
            ny, dny, _, _ = rl.shape_functions(xi, inst.mesh.h, inst.bands.phi)
            g, dg = rl.in_element_compliance_and_slope(xi, inst.mesh.h, tr.rail.EI,
                                                       tr.rail.kappa_GA)
            soft = laws.pad_softening(tr.k1, tr.c1, V, g, dg)
            d = 2 * e[:, None] + np.arange(4)
            # pad (Eq. 1a/1c, tmem.laws.pad_force) at the rail point w = N u - g P
            P = laws.pad_force((ny * x[d]).sum(1) + yr_far, (ny * v[d]).sum(1),
                               (dny * x[d]).sum(1), x[js], v[js], tr.k1, tr.c1, V, g, dg)
            # the inertia of each pad's in-element field (tmem.rail, "Pads moving through the
            # elements"): momentum -q m1 on the element's DOFs, load -q (m1 / dt + V n1) with
            # q = w (V / h) P; the step's load is the change of the momentum over the step
            mn = rl.local_inertia(xi, inst.bands.local_inertia)  # m1_0, m1_2, n1_0, n1_2
            m1, n1 = np.zeros((len(idx), 4)), np.zeros((len(idx), 4))
            m1[:, 0], m1[:, 2], n1[:, 0], n1[:, 2] = mn.T
            wq = (self.li * V / inst.mesh.h) * inst.mesh.local_inertia_weight(
                idx * tr.sleeper_spacing - s1)
            kap = ny + wq[:, None] * (self.idt * m1 + V * n1)  # d(load on d) / dP, negated
            self.pt_new = np.zeros(N)
            np.add.at(self.pt_new, d, -(wq * P)[:, None] * m1)
            res += self.idt * self.pt_old
            np.add.at(res, d, kap * P[:, None])
            res[js] -= P
            dP_du = soft[:, None] * (tr.k1 * ny + tr.c1 * (a1 * ny - V * dny))
            dP_ds = -soft * (tr.k1 + tr.c1 * a1)
            rows += [np.broadcast_to(d[:, :, None], (len(idx), 4, 4)), d, np.broadcast_to(
                js[:, None], d.shape), js]
            cols += [np.broadcast_to(d[:, None, :], (len(idx), 4, 4)), np.broadcast_to(
                js[:, None], d.shape), d, js]
            vals += [kap[:, :, None] * dP_du[:, None, :], kap * dP_ds[:, None], -dP_du, -dP_ds]
            # support under each sleeper
            phi, gap, tl = inst.supports(idx)
            f, engaged = laws.support_force(x[js] - x[jb], v[js] - v[jb], tr.k2, tr.c2, phi,
                                            gap, tl)
            kt = np.where(engaged, phi * (tr.k2 + a1 * tr.c2), 0.0)
            # absorbing layers: sleeper and ballast mass damped at the rail's rate alpha
            alpha = inst.mesh.damping_rate(idx * tr.sleeper_spacing - s1)
            res[js] += f - sw * tr.m_s + tr.m_s * (a[js] + alpha * v[js])
            rows += [js, js]
            cols += [js, jb]
            vals += [kt + (a0 + a1 * alpha) * tr.m_s, -kt]
            if self.ballasted:
                left, right = idx > lo, idx < hi
                jl = iB + slot_of(idx - 1, ns)
                jr = iB + slot_of(idx + 1, ns)
                ybl, vbl = np.where(left, x[jl], yb_far), np.where(left, v[jl], 0.0)
                ybr, vbr = np.where(right, x[jr], yb_far), np.where(right, v[jr], 0.0)
                yb, vb = x[jb], v[jb]
                # Eq. 1d
                res[jb] += (-f + tr.k3 * yb + tr.c3 * vb + tr.k_bs * (2 * yb - ybl - ybr)
                            + tr.c_bs * (2 * vb - vbl - vbr) - sw * tr.m_b
                            + tr.m_b * (a[jb] + alpha * vb))
                ks = tr.k_bs + a1 * tr.c_bs
                rows += [jb, jb, jb[left], jb[right]]
                cols += [jb, js, jl[left], jr[right]]
                vals += [kt + tr.k3 + a1 * tr.c3 + (a0 + a1 * alpha) * tr.m_b + 2 * ks, -kt,
                         np.full(left.sum(), -ks), np.full(right.sum(), -ks)]
        F, kc = self.contact(x, s1)
        dj = self.wdofs
        res[dj] -= F
        if not inst.vehicle.prescribed:
            jw = iV + nq + np.arange(self.nw)
            res[jw] += F
            rows += [dj, dj, jw, jw]
            cols += [jw, dj, jw, dj]
            vals += [-kc, kc, kc, -kc]
        # frozen DOFs (identity rows): inactive slots, the two-layer track's ballast, the
        # vehicle of a prescribed load, the fixed rail ends
        frozen = np.zeros(N, dtype=bool)
        frozen[iS:iS + ns] = ~active
        frozen[iB:iB + ns] = ~(active & self.ballasted)
        if inst.vehicle.prescribed:
            frozen[iV:] = True
        frozen[list(inst.mesh.fixed_dofs)] = True
        res[frozen] = 0.0
        # a0 M + a1 C + K plus the entries above, frozen rows replaced by identity rows: one
        # sparse assembly from triplets (duplicates add up)
        r = np.concatenate([self.j0[0]] + [np.ravel(t) for t in rows])
        c = np.concatenate([self.j0[1]] + [np.ravel(t) for t in cols])
        v = np.concatenate([self.j0[2]] + [np.ravel(t) for t in vals])
        keep = ~frozen[r]
        fr = np.flatnonzero(frozen)
        jac = sp.csc_matrix((np.concatenate([v[keep], np.ones(len(fr))]),
                             (np.concatenate([r[keep], fr]), np.concatenate([c[keep], fr]))),
                            shape=(N, N))
        return res, jac, F
