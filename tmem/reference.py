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
from .track import SLOT_OFFSET, element_position, sleepers_in_segment


def _band_to_sparse(band: np.ndarray) -> sp.csr_matrix:
    n = band.shape[0]
    rows, cols, vals = [], [], []
    for j in range(rl.BAND):
        off = j - rl.HALF_BAND
        p = np.arange(max(0, -off), min(n, n - off))
        rows.append(p)
        cols.append(p + off)
        vals.append(band[p, j])
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(n, n))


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
        self.c = newmark_constants(sc.numerics.dt, gamma, beta)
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
        M[:n, :n] = _band_to_sparse(inst.bands.M)
        C[:n, :n] = _band_to_sparse(Cr)
        K[:n, :n] = _band_to_sparse(Kr)
        v0 = self.iV
        M[v0:, v0:] = np.diag(veh.mass) if not veh.prescribed else np.eye(veh.n_dof)
        C[v0:, v0:] = veh.C
        K[v0:, v0:] = veh.K
        self.M0, self.C0, self.K0 = M.tocsr(), C.tocsr(), K.tocsr()
        self.sw = tr.self_weight
        self.f0 = np.zeros(N)
        if tr.kind != "winkler" and tr.self_weight:
            self.f0[:n] += GRAVITY * inst.bands.gravity
        if not veh.prescribed:
            self.f0[v0:] += veh.gravity
        self.wdofs = inst.wheel_dofs
        self.ballasted = tr.kind == "ballasted"

    # -------------------------------------------------------------- state helpers
    def slot(self, i):
        return (i + SLOT_OFFSET * self.ns) % self.ns

    def run(self, max_steps):
        inst, c, tr = self.inst, self.c, self.tr
        n, ns, nw, nq, N = self.n, self.ns, self.nw, self.nq, self.N
        iS, iB, iV = self.iS, self.iB, self.iV
        x = np.zeros(N)
        v = np.zeros(N)
        a = np.zeros(N)
        x[:n], a[:n] = inst.u0, inst.a0_rail
        x[iS:iS + ns], x[iB:iB + ns], a[iS:iS + ns] = inst.ys0, inst.yb0, inst.as0
        x[iV:] = inst.x0
        yr_far, ys_far, yb_far = inst.y_far
        lo_prev, hi_prev = inst.sleeper_lo, inst.sleeper_hi
        nv = len(inst.scenario.voids)
        n_total = inst.n_total if max_steps is None else min(inst.n_total, max_steps)
        every = inst.scenario.numerics.record_every
        nrec = max((n_total - inst.rec_start) // every + 1, 0)
        hist = np.full((nrec, 3 * nw + nv), np.nan)
        fmax, fmin = np.full(nw, -np.inf), np.full(nw, np.inf)
        dmax, vmax = -np.inf, -np.inf
        diverged = False
        F = inst.F0.copy()
        t0 = time.perf_counter()
        for step in range(n_total):
            s1 = inst.position(step + 1)
            if tr.has_sleepers:
                lo, hi = sleepers_in_segment(s1, tr.sleeper_spacing, inst.mesh.r_rear,
                                             inst.mesh.r_front)
                for i in range(hi_prev + 1, hi + 1):
                    s = self.slot(i)
                    x[iS + s], v[iS + s], a[iS + s] = ys_far, 0.0, 0.0
                    x[iB + s], v[iB + s], a[iB + s] = yb_far, 0.0, 0.0
                hi_prev = hi
            else:
                lo, hi = 0, -1
            xn, vn, an = x.copy(), v.copy(), a.copy()
            xp = xn + inst.dt * vn + inst.dt ** 2 * (0.5 - 1.0 / (c["a0"] * inst.dt ** 2)) * an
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
            _, _, F = self.residual(xk, vk, ak, s1, lo, hi, need_jac=False)
            x, v, a = xk, vk, ak
            if not ok and not np.all(np.isfinite(x)):
                diverged = True
                break
            if step + 1 >= inst.rec_start:
                defl = x[self.wdofs] + yr_far
                fmax, fmin = np.maximum(fmax, F), np.minimum(fmin, F)
                dmax = max(dmax, float(np.max(defl)))
                ysv = np.full(nv, np.nan)
                for k, vd in enumerate(inst.scenario.voids):
                    if lo <= vd.sleeper <= hi:
                        ysv[k] = x[iS + self.slot(vd.sleeper)]
                        vmax = max(vmax, ysv[k])
                m = step + 1 - inst.rec_start
                if m % every == 0:
                    wdisp = defl if inst.vehicle.prescribed else x[iV + nq:]
                    hist[m // every] = np.concatenate([F, defl, wdisp, ysv])
        wall = time.perf_counter() - t0
        rows = inst.rec_start + np.arange(nrec) * every
        return RunResult(
            scenario=inst.scenario, t=rows * inst.dt, position=inst.position(rows),
            contact_force=hist[:, :nw], rail_deflection=hist[:, nw:2 * nw],
            wheel_displacement=hist[:, 2 * nw:3 * nw], void_sleeper_displacement=hist[:, 3 * nw:],
            static_wheel_load=inst.vehicle.static_loads.copy(), max_contact_force=fmax,
            min_contact_force=fmin, max_rail_deflection=dmax,
            max_void_sleeper_displacement=vmax if nv else float("nan"), diverged=diverged,
            dt=inst.dt, n_steps=n_total, wall_time_s=wall,
        )

    def residual(self, x, v, a, s1, lo, hi, need_jac=True):
        """Residual M a + f_int(x, v) - f_ext and its Newton Jacobian d/dx."""
        inst, tr, c = self.inst, self.tr, self.c
        n, ns, nw, nq, N = self.n, self.ns, self.nw, self.nq, self.N
        iS, iB, iV = self.iS, self.iB, self.iV
        yr_far, ys_far, yb_far = inst.y_far
        V = inst.speed
        res = self.M0 @ a + self.C0 @ v + self.K0 @ x - self.f0
        rows, cols, vals = [], [], []  # Jacobian entries beyond a0 M + a1 C + K

        def add(r, cc, val):
            rows.append(r)
            cols.append(cc)
            vals.append(val)

        a0, a1 = c["a0"], c["a1"]
        active = np.zeros(ns, dtype=bool)
        sw = GRAVITY if tr.self_weight else 0.0
        for i in range(lo, hi + 1):
            s = self.slot(i)
            active[s] = True
            js, jb = iS + s, iB + s
            e, xi = element_position(i * tr.sleeper_spacing - s1, inst.mesh.r_rear, inst.mesh.h,
                                     inst.mesh.n_elem)
            ny, dny = rl.deflection_shape(xi, inst.mesh.h, inst.bands.phi)
            d = np.arange(2 * e, 2 * e + 4)
            # pad (Eq. 1a/1c): P = k1 (y_r - y_s) + c1 (dy_r/dt|x - v_s), dy/dt|x = y_t - V y_r
            P = tr.k1 * (ny @ x[d] + yr_far - x[js]) + tr.c1 * (ny @ v[d] - V * (dny @ x[d]) - v[js])
            res[d] += ny * P
            res[js] -= P
            dP_du = tr.k1 * ny + tr.c1 * (a1 * ny - V * dny)
            dP_ds = -(tr.k1 + tr.c1 * a1)
            for q in range(4):
                for r in range(4):
                    add(d[q], d[r], ny[q] * dP_du[r])
                add(d[q], js, ny[q] * dP_ds)
                add(js, d[q], -dP_du[q])
            add(js, js, -dP_ds)
            # support under the sleeper
            phi, gap, tl = inst.support_params(i)
            dd = x[js] - x[jb]
            ddd = v[js] - v[jb]
            f = phi * (tr.k2 * dd + tr.c2 * ddd)
            kt = phi * (tr.k2 + a1 * tr.c2)
            if tl:
                f_try = phi * (tr.k2 * (dd - gap) + tr.c2 * ddd)
                if dd > gap and f_try > 0:
                    f = f_try
                else:
                    f, kt = 0.0, 0.0
            res[js] += f - sw * tr.m_s
            res[js] += tr.m_s * a[js]
            add(js, js, kt + a0 * tr.m_s)
            add(js, jb, -kt)
            if self.ballasted:
                yb, vb = x[jb], v[jb]
                fb = -f + tr.k3 * yb + tr.c3 * vb - sw * tr.m_b + tr.m_b * a[jb]
                add(jb, jb, kt + tr.k3 + a1 * tr.c3 + a0 * tr.m_b)
                add(jb, js, -kt)
                for nb in (i - 1, i + 1):
                    if lo <= nb <= hi:
                        jn = iB + self.slot(nb)
                        ybn, vbn = x[jn], v[jn]
                        add(jb, jn, -(tr.k_bs + a1 * tr.c_bs))
                    else:
                        ybn, vbn = yb_far, 0.0
                    fb += tr.k_bs * (yb - ybn) + tr.c_bs * (vb - vbn)
                    add(jb, jb, tr.k_bs + a1 * tr.c_bs)
                res[jb] += fb
        # inactive slots and the two-layer track's ballast: frozen (identity rows)
        frozen = [iS + s for s in range(ns) if not active[s]]
        frozen += [iB + s for s in range(ns) if not (active[s] and self.ballasted)]
        # contact
        F = np.zeros(nw)
        for j in range(nw):
            dj = self.wdofs[j]
            if inst.vehicle.prescribed:
                F[j] = inst.vehicle.static_loads[j]
                res[dj] -= F[j]
                continue
            jw = iV + nq + j
            xw = s1 - inst.vehicle.wheel_offsets[j]
            delta = x[jw] - (x[dj] + yr_far) - float(inst.roughness(xw))
            if delta > 0:
                if inst.scenario.contact.kind == "hertz":
                    G = inst.scenario.contact.G
                    F[j] = (delta / G) ** 1.5
                    kc = 1.5 * (delta / G) ** 0.5 / G
                else:
                    F[j] = inst.scenario.contact.k_H * delta
                    kc = inst.scenario.contact.k_H
            else:
                kc = 0.0
            res[dj] -= F[j]
            res[jw] += F[j]
            add(dj, jw, -kc)
            add(dj, dj, kc)
            add(jw, jw, kc)
            add(jw, dj, -kc)
        if inst.vehicle.prescribed:
            frozen += list(range(iV, N))
        frozen += list(inst.mesh.fixed_dofs)
        res[frozen] = 0.0
        if not need_jac:
            return res, None, F
        jac = (a0 * self.M0 + a1 * self.C0 + self.K0
               + sp.csr_matrix((vals, (rows, cols)), shape=(N, N))).tolil()
        # (sleeper and ballast inertia entered through ``add``); frozen rows -> identity
        for p in frozen:
            jac.rows[p] = [p]
            jac.data[p] = [1.0]
        return res, jac.tocsr(), F
