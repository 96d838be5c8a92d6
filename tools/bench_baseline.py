"""What a careful NumPy user would get, what the machine can do, and what the kernel does.

Imported by tools/bench.py; ``python tools/bench_baseline.py [--steps N]`` prints the figures
for the benchmark case (tools/bench.py::bench_scenario).

* :func:`numpy_baseline` -- the "write it yourself" baseline: ONE instance of the engine's
  explicit-implicit step (tmem/engine/kernels.py, module docstring and ``BatchEngine.step``)
  as a NumPy/SciPy time loop written for speed: the engine's own no-pivot banded LU of the
  constant effective rail matrix (``tmem.instance.effective_factors``), applied by two BLAS
  banded triangular solves (``dtbsv``; measured faster than LAPACK ``dgbtrf``/``dgbtrs``, see
  :func:`solver_timings`); the right-hand side as one ``einsum`` over the (n, 7) bands and
  sliding windows of the Newmark history vectors; sleepers and ballast masses as whole-segment
  array operations with fancy-index gather/scatter through the element shape functions; the
  10-DOF vehicle with its dense K, C; the Hertz contact by the kernel's Gauss-Seidel-Newton,
  one Python loop over the wheels (the only per-item loops of the step: over the wheels,
  and over the voids to apply their tensionless law). The sleeper
  geometry (element, shape functions, in-element compliance, layer damping rate of every
  sleeper in the segment) does not depend on the state: it is computed for blocks of
  ``GEOMETRY_BLOCK`` steps at once inside the timed loop. Sleepers live in one array over the
  stretch the run covers (the kernel's slot ring unrolled): a sleeper is in the far-field rest
  state until it enters at the front (as the kernel sets it on entry) and is put back into it
  when it leaves at the rear, so the neighbours of the segment's end sleepers read the
  far-field state, as in the kernel. :func:`check_baseline` runs the engine on the same
  instance and returns the largest relative difference of the per-wheel peak contact force.
* :func:`machine_peak` -- f64 DGEMM GFLOP/s and STREAM-like bandwidth, in this process.
* :func:`op_count` / :func:`op_count_for` -- flops and bytes of one instance-step of
  ``BatchEngine.step`` as written (the count is in :func:`op_count`'s docstring).

No per-step divergence test in the baseline (the engine tests every state against its bound
every step): the baseline checks that its final state is finite.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.linalg.blas import dtbsv
from scipy.linalg.lapack import dgbtrf, dgbtrs

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tmem import rail as rl  # noqa: E402
# no Taichi: the kernels are imported lazily
from tmem.engine.batch import pack, sleeper_phases  # noqa: E402
from tmem.engine.layout import HB, IPARAMS, LANES, NB, PARAMS  # noqa: E402
from tmem.instance import (Instance, build_instance, effective_factors,  # noqa: E402
                           newmark_constants, rail_damping_stiffness)
from tmem.laws import CONTACT_NEWTON_TOL, NODE_SNAP  # noqa: E402
from tmem.track import sleepers_in_segment  # noqa: E402

GEOMETRY_BLOCK = 64  # steps of sleeper geometry computed at once (arrays stay in cache)
GS_TOL, GS_SWEEPS, NEWTON_MAX = 1e-7, 30, 50  # the kernel's contact iteration limits


# ------------------------------------------------------------------ the kernel's formulas
def shape_y(xi, h, inv_h, phi, c):
    """``BatchEngine.shape_y`` transcribed operation for operation: Ny and dNy/dr at xi
    (arrays or scalars), each a list of the 4 element-DOF components."""
    x2 = xi * xi
    x3 = x2 * xi
    n = [
        c * (2 * x3 - 3 * x2 - phi * xi + 1 + phi),
        c * h * (x3 - (2 + phi / 2) * x2 + (1 + phi / 2) * xi),
        c * (-2 * x3 + 3 * x2 + phi * xi),
        c * h * (x3 - (1 - phi / 2) * x2 - (phi / 2) * xi),
    ]
    dn = [
        c * inv_h * (6 * x2 - 6 * xi - phi),
        c * (3 * x2 - (4 + phi) * xi + (1 + phi / 2)),
        c * inv_h * (-6 * x2 + 6 * xi + phi),
        c * (3 * x2 - (2 - phi) * xi - phi / 2),
    ]
    return n, dn


def _layer_rate(r, r_rear, r_front, L, rate, power):
    """``BatchEngine.layer_rate`` over arrays of r."""
    depth = np.maximum(np.maximum(r_rear + L - r, r - (r_front - L)), 0.0)
    return np.where(depth > 0.0, rate * rl.layer_profile(np.minimum(depth / L, 1.0), power), 0.0)


def _require(inst: Instance) -> None:
    """NotImplementedError for what the baseline does not do."""
    sc, tr = inst.scenario, inst.scenario.track
    missing = []
    if tr.kind != "ballasted":
        missing.append(f"track kind {tr.kind!r} (only 'ballasted')")
    if inst.vehicle.prescribed:
        missing.append("a prescribed load (only vehicles with wheel DOFs)")
    if sc.contact.kind not in ("hertz", "linear"):
        missing.append(f"contact {sc.contact.kind!r}")
    if sc.irregularity.kind not in ("none", "sine"):
        missing.append(f"irregularity {sc.irregularity.kind!r} (only 'none' and 'sine')")
    if inst.speed <= 0.0:
        missing.append("a non-positive speed")
    if tuple(inst.mesh.fixed_dofs) != (0, 1, inst.mesh.n_dof - 2, inst.mesh.n_dof - 1):
        missing.append("fixed DOFs other than both clamped ends")
    if missing:
        raise NotImplementedError("tools/bench_baseline.py does not support "
                                  + "; ".join(missing))


# ------------------------------------------------------------------ the baseline
class _Baseline:
    """One instance, set up outside the timed loop (factors, Z, S, bands, vehicle)."""

    def __init__(self, inst: Instance, solver: str = "tbsv"):
        _require(inst)
        self.inst = inst
        sc, num, veh, mesh = inst.scenario, inst.scenario.numerics, inst.vehicle, inst.mesh
        par, ipar = pack(inst)
        self.p = {k: float(par[k]) for k in par.dtype.names}
        self.rec_start = int(ipar["rec_start"])
        self.c = newmark_constants(num.dt, num.newmark_gamma, num.newmark_beta)
        n = self.n = mesh.n_dof
        self.nq, self.nw, self.nd = veh.n_upper, veh.n_wheels, veh.n_dof
        self.n_el = mesh.n_elem
        self.layer = mesh.n_layer > 0
        self.linear = sc.contact.kind == "linear"
        self.solver = solver
        # rail: the engine's factors (no pivoting), unit responses and contact compliance
        LU, Z, S = effective_factors([inst])
        LU = LU[0]
        self.Z, self.S = np.ascontiguousarray(Z[0]), S[0].tolist()
        p_ = np.arange(n)
        Lb = np.zeros((HB + 1, n))  # BLAS lower band storage: Lb[r - c, c] = L[r, c]
        Ub = np.zeros((HB + 1, n))  # upper: Ub[HB + r - c, c] = U[r, c]
        Lb[0] = 1.0
        Ub[HB] = 1.0 / LU[:, HB]
        for i in range(1, HB + 1):
            Lb[i, : n - i] = LU[p_[i:], HB - i]
            Ub[HB - i, i:] = LU[: n - i, HB + i]
        self.Lb, self.Ub = np.asfortranarray(Lb), np.asfortranarray(Ub)
        if solver == "gbtrs":  # LAPACK with partial pivoting, factorised once
            keff = _keff(inst)
            ab = np.zeros((3 * HB + 1, n))
            for j in range(NB):
                q = p_ + j - HB
                ok = (q >= 0) & (q < n)
                ab[3 * HB - j, q[ok]] = keff[p_[ok], j]
            self.gb_lu, self.gb_piv, info = dgbtrf(ab, HB, HB)
            if info:
                raise RuntimeError(f"dgbtrf: info {info}")
        elif solver != "tbsv":
            raise ValueError(f"solver {solver!r}: 'tbsv' or 'gbtrs'")
        # right-hand side bands: M w1 + (-2 V G + A) w2 (the kernel adds A on the layer
        # rows, where alone it is nonzero)
        b = inst.bands
        self.MC = np.ascontiguousarray(np.stack([b.M, b.G * (-2.0 * self.p["V"]) + b.A]))
        self.Rg = self.p["sw"] * b.gravity
        self.wdof = inst.wheel_dofs.astype(np.int64)
        self.woff = [float(o) for o in veh.wheel_offsets]
        nq = self.nq
        self.Kw, self.Cw = veh.K[nq:].copy(), veh.C[nq:].copy()
        self.Ku, self.Cu = veh.K[:nq].copy(), veh.C[:nq].copy()
        minv = 1.0 / veh.mass
        self.fgw, self.fgu = veh.gravity[nq:].copy(), veh.gravity[:nq].copy()
        self.minvw, self.minvu = minv[nq:].tolist(), minv[:nq].copy()

    # -------------------------------------------------------------- sleeper geometry
    def geometry(self, n0: int, n1: int) -> dict:
        """State-independent sleeper data of steps n0..n1-1 (train position s(n + 1)), per
        step and sleeper of the segment: element DOFs, the pad force's weights on the
        gathered rail state, the pad denominator, the scatter weights, layer damping."""
        p = self.p
        dt, V, Ls, r_rear, r_front = p["dt"], p["V"], p["Ls"], p["r_rear"], p["r_front"]
        s1 = p["s_init"] + V * (np.arange(n0 + 1, n1 + 1).astype(float) * dt)
        lo = np.floor((s1 + r_rear) / Ls).astype(np.int64) + 1
        hi = np.floor((s1 + r_front) / Ls).astype(np.int64)
        hi -= (hi * Ls - s1 >= r_front)
        m = hi - lo + 1
        K = len(s1)
        i = lo[:, None] + np.arange(int(m.max()))
        iLs = i * Ls
        z = (iLs - s1[:, None] - r_rear) * p["inv_h"]
        zr = np.round(z)
        z = np.where(np.abs(z - zr) < NODE_SNAP, zr, z)
        e = np.clip(np.floor(z).astype(np.int64), 0, self.n_el - 1)
        xi = z - e
        N, dN = (np.stack(t, axis=-1) for t in shape_y(xi, p["h"], p["inv_h"], p["phi"],
                                                         p["cphi"]))
        g, dg = rl.compliance_terms(xi, p["h"], p["EI"], p["kGA"])
        k1, c1 = p["k1"], p["c1"]
        half = 0.5 * dt * dt
        # numerator of tmem.laws.pad_force, k1 (yr - ys) + c1 (vr - V sr - vs), is linear in
        # the rail's (u, v, a) at the element's 4 DOFs: yr = yr_far + N.(u + dt v + dt^2/2 a),
        # sr = dN.(u + dt v + dt^2/2 a), vr = N.(v + dt a)
        A = k1 * N - c1 * V * dN
        wrow = np.concatenate([A, dt * A + c1 * N, half * A + c1 * dt * N], axis=-1)
        dof = 2 * e[..., None] + np.arange(4)  # (K, m, 4)
        n = self.n
        idx12 = np.concatenate([dof, dof + n, dof + 2 * n], axis=-1)  # into [u; v; a]
        fixed = (dof < 2) | (dof >= n - 2)  # clamped DOFs: no load
        # the pads' in-element field inertia (tmem.rail, "Pads moving through the elements"):
        # momentum mu P on the deflection DOFs, load kap P = (N - mu / dt + w (V / h) V n1) P
        # (1 / dt = 0 on the first step) less the last step's momentum / dt
        wq = p["li"] * self.inst.mesh.local_inertia_weight(iLs - s1[:, None]) * V * p["inv_h"]
        mn = rl.local_inertia(xi, self.inst.bands.local_inertia)  # m1_0, m1_2, n1_0, n1_2
        idt = np.where(np.arange(n0, n1) > 0, 1.0 / dt, 0.0)[:, None]
        mu = np.zeros_like(N)
        mu[..., 0], mu[..., 2] = -wq * mn[..., 0], -wq * mn[..., 1]
        kap = N.copy()
        kap[..., 0] += wq * (idt * mn[..., 0] + V * mn[..., 2])
        kap[..., 2] += wq * (idt * mn[..., 1] + V * mn[..., 3])
        out = dict(s1=s1.tolist(), lo=lo.tolist(), m=m.tolist(),
                   wrow=np.ascontiguousarray(wrow), idx12=idx12.reshape(K, -1),
                   idx4=dof.reshape(K, -1), nsc=np.where(fixed, 0.0, kap),
                   mom=np.where(fixed, 0.0, mu), idt=idt[:, 0].tolist(),
                   den=1.0 + k1 * g - c1 * V * dg)
        if self.layer:
            alpha = _layer_rate(iLs - s1[:, None], r_rear, r_front, p["lay_len"],
                                p["lay_rate"], p["lay_pow"])
            out["alpha"] = alpha
            out["q"] = 1.0 / (1.0 + 0.5 * dt * alpha)
        return out

    # -------------------------------------------------------------- the time loop
    def run(self, steps: int) -> dict:
        """Advance ``steps`` steps from the instance's initial state; returns the per-wheel
        peak and least contact force over the passage (steps n + 1 >= rec_start), the final
        rail DOFs, and the contact iteration counts."""
        inst, p, c = self.inst, self.p, self.c
        n, nq, nw, nd = self.n, self.nq, self.nw, self.nd
        dt = p["dt"]
        half = 0.5 * dt * dt
        hdt = 0.5 * dt
        k1, c1, k2, c2 = p["k1"], p["c1"], p["k2"], p["c2"]
        k3, c3, kbs, cbs = p["k3"], p["c3"], p["kbs"], p["cbs"]
        kk, cc = k3 + 2.0 * kbs, c3 + 2.0 * cbs
        ms_inv, mb_inv, gs, gb = p["ms_inv"], p["mb_inv"], p["gs"], p["gb"]
        yr_far, ys_far, yb_far = p["yr_far"], p["ys_far"], p["yb_far"]
        pad0 = k1 * yr_far
        a0, a1, a2, a3, a4, a5, a6, a7 = (c[f"a{k}"] for k in range(8))
        G, kH, linear = p["G"], p["kH"], self.linear
        amp, lam = p["amp"], p["lam"]
        S, Z, Lb, Ub = self.S, self.Z, self.Lb, self.Ub
        MC = self.MC.copy()
        MC[:, [0, 1, n - 2, n - 1]] = 0.0  # clamped DOFs: right-hand side zero
        Rg = self.Rg.copy()
        Rg[[0, 1, n - 2, n - 1]] = 0.0
        self_weight = bool(np.any(Rg))
        wdof, woff, minvw = self.wdof, self.woff, self.minvw
        KCw = np.hstack([self.Kw, self.Cw])  # wheel rows of [K | C] on [x; xdp]
        KCu = np.hstack([self.Ku, self.Cu])
        fgw, fgu, minvu = self.fgw, self.fgu, self.minvu
        Tp = np.array([[1.0, dt, half], [0.0, 1.0, dt]])  # [x, xd, xdd] -> [x*, xd*]
        CW = np.array([[a0, a2, a3], [a1, a4, a5]])  # [u, v, a] -> [w1, w2]
        tbsv = self.solver == "tbsv"
        if not tbsv:
            gb_lu, gb_piv = self.gb_lu, self.gb_piv
        layer, rec_start = self.layer, self.rec_start
        tol = CONTACT_NEWTON_TOL
        offdiag = [[(kw, S[j][kw]) for kw in range(nw) if kw != j] for j in range(nw)]

        # rail: U = [u; v; a], the padded Newmark history vectors W = [w1; w2]
        U = np.zeros((3, n))
        U[0], U[2] = inst.u0, inst.a0_rail
        Uf = U.reshape(-1)
        W = np.zeros((2, n + 2 * HB))
        Wi = W[:, HB:-HB]
        np.matmul(CW, U, out=Wi)
        w1 = W[0, HB:-HB]
        win = sliding_window_view(W, NB, axis=1)  # (2, n, 7): row p sees w[p-3 .. p+3]
        rhs = np.empty(n)
        # sleepers (row 0) and ballast masses (row 1) over the stretch the run covers, one
        # far-field sleeper beyond each end; column k is sleeper ibase + k
        s_end = p["s_init"] + p["V"] * (float(steps) * dt)
        hi_end = sleepers_in_segment(s_end, p["Ls"], p["r_rear"], p["r_front"])[1]
        ibase = inst.sleeper_lo - 1
        nsl = hi_end + 2 - ibase + 1
        Y = np.empty((2, nsl))
        Y[0], Y[1] = ys_far, yb_far
        Vs = np.zeros((2, nsl))
        As = np.zeros((2, nsl))
        sl = [(inst.sleeper_lo + k) % inst.n_slots
              for k in range(inst.sleeper_hi - inst.sleeper_lo + 1)]
        k0 = inst.sleeper_lo - ibase
        Y[0, k0 : k0 + len(sl)] = inst.ys0[sl]
        Y[1, k0 : k0 + len(sl)] = inst.yb0[sl]
        As[0, k0 : k0 + len(sl)] = inst.as0[sl]
        sup = [inst.support_params(ibase + k) for k in range(nsl)]
        # supports other than the bilateral phi = 1 (voids): fixed up one by one
        odd = [(k, s[0], s[1], s[2]) for k, s in enumerate(sup) if s[2] or s[0] != 1.0]
        all_tl = all(s[2] for s in sup)
        phi_arr = np.array([s[0] for s in sup])
        gap_arr = np.array([s[1] for s in sup])
        An = np.empty((2, nsl))
        lo_prev = inst.sleeper_lo
        # vehicle: Xs = [x; xd; xdd], Xp = [x*; xd*] (predicted; the wheels' rows updated)
        Xs = np.zeros((3, nd))
        Xs[0], Xs[1], Xs[2] = inst.x0, inst.xd0, inst.xdd0
        Xp = np.zeros((2, nd))
        Xpf = Xp.reshape(-1)
        F = inst.F0.astype(float).tolist()
        dstar = [0.0] * nw
        ustar = [0.0] * nw
        fmax = [-math.inf] * nw
        fmin = [math.inf] * nw
        newton = sweeps = solves = 0
        kb = GEOMETRY_BLOCK
        mom = np.zeros(n)  # the pads' in-element momentum on the rail's DOFs, last step
        for step in range(steps):
            k = step % kb
            if k == 0:
                geo = self.geometry(step, min(step + kb, steps))
                g_w, g_i12, g_i4, g_nsc, g_den, g_mom, g_idt = (geo[t] for t in (
                    "wrow", "idx12", "idx4", "nsc", "den", "mom", "idt"))
                g_s1, g_lo, g_m = geo["s1"], geo["lo"], geo["m"]
                if layer:
                    g_alpha, g_q = geo["alpha"], geo["q"]
            s1, lo, m = g_s1[k], g_lo[k], g_m[k]
            w0 = lo - ibase
            if lo > lo_prev:  # left at the rear: far-field rest (the kernel's end neighbour)
                gone = slice(lo_prev - ibase, w0)
                Y[0, gone], Y[1, gone] = ys_far, yb_far
                Vs[:, gone] = 0.0
                As[:, gone] = 0.0
                lo_prev = lo
            w = slice(w0, w0 + m)
            we = slice(w0 - 1, w0 + m + 1)
            # 2. predictor: sleepers, ballast masses (velocities incl. the end neighbours)
            Vp = Vs[:, we] + dt * As[:, we]
            Yw = Y[:, w]
            Yw += dt * Vs[:, w]
            Yw += half * As[:, w]
            ys, yb = Yw
            vsp, vbp = Vp[0, 1:-1], Vp[1, 1:-1]
            # 3. pad forces from the rail's Taylor-predicted state, scattered onto the rail
            Pn = np.einsum("ij,ij->i", g_w[k, :m], Uf[g_i12[k, : 12 * m]].reshape(m, 12))
            if pad0:
                Pn += pad0
            Pn -= k1 * ys
            Pn -= c1 * vsp
            P = Pn / g_den[k, :m]
            # vehicle: Taylor predictor of all DOFs, suspension forces on the wheels
            np.matmul(Tp, Xs, out=Xp)
            fw = (fgw - KCw @ Xpf).tolist()
            # 4. rail: Newmark right-hand side, banded solve
            np.einsum("kij,kij->i", MC, win, out=rhs)
            rhs -= np.bincount(g_i4[k, : 4 * m], (g_nsc[k, :m] * P[:, None]).ravel(),
                               minlength=n)
            rhs -= g_idt[k] * mom
            mom = np.bincount(g_i4[k, : 4 * m], (g_mom[k, :m] * P[:, None]).ravel(), minlength=n)
            if self_weight:
                rhs += Rg
            if tbsv:
                dtbsv(HB, Lb, rhs, lower=1, diag=1, overwrite_x=1)
                y = dtbsv(HB, Ub, rhs, lower=0, overwrite_x=1)
            else:
                y = dgbtrs(gb_lu, HB, HB, rhs, gb_piv)[0]
            # wheels implicit with the rail: Gauss-Seidel over the wheels, Newton per wheel
            yw = y[wdof].tolist()
            xw = Xp[0, nq:].tolist()
            xddw = Xs[2, nq:].tolist()
            for j in range(nw):
                us = xw[j] + (fw[j] * minvw[j] - xddw[j]) / a0
                ustar[j] = us
                irr = 0.0
                if amp != 0.0:
                    irr = amp * math.sin(6.283185307179586 * (s1 - woff[j]) / lam)
                dstar[j] = us - (yw[j] + yr_far) - irr
            for _sweep in range(GS_SWEEPS):
                change = 0.0
                for j in range(nw):
                    cj = dstar[j]
                    for kw, sjk in offdiag[j]:
                        cj -= sjk * F[kw]
                    F0 = F[j]
                    s = S[j][j]
                    solves += 1
                    if cj > 0.0:
                        if linear:
                            Fn = kH * cj / (1.0 + kH * s)
                        else:  # tmem.laws.contact_solve
                            Fn = F0 if F0 > 0.0 else 0.0
                            cs = cj / s
                            iG = 1.0 / G
                            if cs < Fn:
                                Fn = cs
                            for _ in range(NEWTON_MAX):
                                r = cj - s * Fn
                                q = math.sqrt((r if r > 0.0 else 0.0) * iG)
                                Fx = Fn - (Fn - q * q * q) / (1.0 + 1.5 * s * q * iG)
                                if Fx < 0.0:
                                    Fx = 0.0
                                newton += 1
                                done = abs(Fx - Fn) <= tol * (1.0 + Fn)
                                Fn = Fx
                                if done:
                                    break
                    else:
                        Fn = 0.0
                    dF = abs(Fn - F0)
                    if dF > change:
                        change = dF
                    F[j] = Fn
                sweeps += 1
                if change <= GS_TOL or nw == 1:
                    break
            # rail: u = u* + Z F, Newmark update (a = a0 u - w1), history terms
            np.add(y, np.dot(F, Z), out=U[0])
            an = a0 * U[0] - w1
            U[1] += a6 * U[2]
            U[1] += a7 * an
            U[2] = an
            np.matmul(CW, U, out=Wi)
            # 5. wheels: Newmark update
            xdw = Xs[1, nq:].tolist()
            xn, an_w = [0.0] * nw, [0.0] * nw
            for j in range(nw):
                anj = (fw[j] - F[j]) * minvw[j]
                xn[j] = ustar[j] - F[j] * minvw[j] / a0
                xdw[j] = xdw[j] + a6 * xddw[j] + a7 * anj
                an_w[j] = anj
            Xp[0, nq:] = xn
            Xp[1, nq:] = xdw
            Xs[1, nq:] = xdw
            Xs[2, nq:] = an_w
            # sleepers and ballast masses: support, subgrade, shear; velocity Verlet
            d = ys - yb
            dd = vsp - vbp
            if all_tl:  # every support tensionless (tmem.laws.support_force)
                ph, gp = phi_arr[w], gap_arr[w]
                f = np.where(d > gp, np.maximum(ph * (k2 * (d - gp) + c2 * dd), 0.0), 0.0)
            else:
                f = k2 * d
                f += c2 * dd
                for kt, ph, gp, tens in odd:  # the voids
                    if w0 <= kt < w0 + m:
                        jt = kt - w0
                        dj, ddj = float(d[jt]), float(dd[jt])
                        if not tens:
                            f[jt] = ph * (k2 * dj + c2 * ddj)
                            continue
                        ft = 0.0
                        if dj > gp:
                            ft = ph * (k2 * (dj - gp) + c2 * ddj)
                            ft = ft if ft > 0.0 else 0.0
                        f[jt] = ft
            t = P - f
            if gs:
                t += gs
            np.multiply(t, ms_inv, out=An[0, :m])
            ybe, vbe = Y[1, we], Vp[1]
            fb = f + kbs * (ybe[:-2] + ybe[2:])
            fb += cbs * (vbe[:-2] + vbe[2:])
            fb -= kk * yb
            fb -= cc * vbp
            if gb:
                fb += gb
            np.multiply(fb, mb_inv, out=An[1, :m])
            Anw = An[:, :m]
            Vw, Aw = Vs[:, w], As[:, w]
            Aw += Anw
            Aw *= hdt
            Vw += Aw
            if layer:
                Vw *= g_q[k, :m]
                np.multiply(g_alpha[k, :m], Vw, out=Aw)
                np.subtract(Anw, Aw, out=Aw)
            else:
                Aw[:] = Anw
            # upper vehicle DOFs
            anu = (fgu - KCu @ Xpf) * minvu
            Xs[1, :nq] += hdt * (Xs[2, :nq] + anu)
            Xs[2, :nq] = anu
            Xs[0] = Xp[0]
            # statistics over the passage
            if step + 1 >= rec_start:
                for j in range(nw):
                    Fj = F[j]
                    if Fj > fmax[j]:
                        fmax[j] = Fj
                    if Fj < fmin[j]:
                        fmin[j] = Fj
        finite = bool(np.isfinite(U).all() and np.isfinite(Y).all() and np.isfinite(Xs).all())
        return dict(max_contact_force=np.array(fmax), min_contact_force=np.array(fmin),
                    final_rail=U[0].copy(), finite=finite, newton_iters=newton,
                    contact_solves=solves, gs_sweeps=sweeps, steps=steps)


# ------------------------------------------------------------------ public: the baseline
def _instance(sc, steps: int) -> Instance:
    """The instance of ``sc``, run for exactly ``steps`` steps."""
    inst = build_instance(sc)
    if steps <= inst.rec_start:
        raise ValueError(f"steps = {steps}: the passage starts after step {inst.rec_start}")
    inst.n_total = int(steps)
    return inst


def _engine(sc, steps: int):
    """tmem's own engine on the same instance: RunResult (statistics, final rail state)."""
    from tmem import simulate

    return simulate.run_instances([_instance(sc, steps)], record=False, final_state=True)[0]


def _compare(res: dict, eng) -> dict:
    """Baseline vs engine: the peak force per wheel relative to the engine's; the least force
    per wheel (may be 0: loss of contact) and the final rail DOFs relative to their largest
    magnitude."""
    ref = np.asarray(eng.max_contact_force)
    lo = np.asarray(eng.min_contact_force)
    fr = np.asarray(eng.final_rail_deflection)
    peak = np.max(np.abs(ref))
    return dict(
        max_rel_diff_vs_engine=float(np.max(np.abs(res["max_contact_force"] - ref) / np.abs(ref))),
        min_force_rel_diff=float(np.max(np.abs(res["min_contact_force"] - lo)) / peak),
        final_rail_rel_diff=float(np.max(np.abs(res["final_rail"] - fr)) / np.max(np.abs(fr))),
        engine_max_contact_force=ref.tolist())


def check_baseline(sc, steps: int) -> float:
    """Largest relative difference, over the wheels, between the baseline's and the engine's
    peak contact force of a ``steps``-step run of ``sc``."""
    res = _Baseline(_instance(sc, steps)).run(steps)
    return _compare(res, _engine(sc, steps))["max_rel_diff_vs_engine"]


def numpy_baseline(sc, steps: int, repeat: int = 3, check: bool = True,
                   solver: str = "tbsv") -> dict:
    """Time the NumPy/SciPy baseline on ``steps`` steps of ``sc`` (the best of ``repeat``
    runs; setup -- factors, Z, S, bands -- excluded, the sleeper geometry included) and, with
    ``check``, compare it with tmem's engine on the same instance.

    Returns dict(steps, wall_s, steps_per_s, max_rel_diff_vs_engine (None without check),
    ...): also the contact iteration means (``newton_iters``: Newton iterations per
    single-wheel solve, ``gs_sweeps``: Gauss-Seidel sweeps per step), the baseline's peak
    forces and, with ``check``, the engine's, the least-force and final-rail differences."""
    base = _Baseline(_instance(sc, steps), solver=solver)
    walls = []
    for _ in range(max(1, repeat)):
        t = time.perf_counter()
        res = base.run(steps)
        walls.append(time.perf_counter() - t)
    if not res["finite"]:
        raise FloatingPointError("the baseline's state is not finite (diverged)")
    wall = min(walls)
    out = dict(steps=steps, wall_s=wall, steps_per_s=steps / wall, max_rel_diff_vs_engine=None,
               walls_s=walls, solver=solver,
               newton_iters=res["newton_iters"] / res["contact_solves"],
               gs_sweeps=res["gs_sweeps"] / steps,
               max_contact_force=res["max_contact_force"].tolist())
    if check:
        out.update(_compare(res, _engine(sc, steps)))
    return out


def solver_timings(sc, repeat: int = 2000) -> dict:
    """Microseconds per rail solve of the baseline's candidates on the instance of ``sc``:
    the engine's no-pivot factors by two BLAS ``dtbsv`` (used), LAPACK ``dgbtrs`` on a
    ``dgbtrf`` factorisation (partial pivoting), a dense inverse times the vector; best of 5."""
    inst = build_instance(sc)
    b = _Baseline(inst, solver="gbtrs")
    rhs = np.random.default_rng(0).standard_normal(b.n)
    x = rhs.copy()
    LU = effective_factors([inst])[0][0]
    inv = np.linalg.inv(rl.band_to_dense(_keff(inst)))

    def tbsv():
        x[:] = rhs
        dtbsv(HB, b.Lb, x, lower=1, diag=1, overwrite_x=1)
        return dtbsv(HB, b.Ub, x, lower=0, overwrite_x=1)

    def gbtrs():
        x[:] = rhs
        return dgbtrs(b.gb_lu, HB, HB, x, b.gb_piv, overwrite_b=1)[0]

    def dense():
        x[:] = rhs
        return inv @ x

    ref = rl.band_solve(LU, rhs)
    out = {}
    for name, f in (("tbsv", tbsv), ("gbtrs", gbtrs), ("dense_inverse", dense)):
        err = float(np.max(np.abs(f() - ref)) / np.max(np.abs(ref)))
        best = math.inf
        for _ in range(5):
            t = time.perf_counter()
            for _ in range(repeat):
                f()
            best = min(best, (time.perf_counter() - t) / repeat)
        out[name] = dict(us=best * 1e6, rel_err_vs_band_solve=err)
    return out


def _keff(inst: Instance) -> np.ndarray:
    num = inst.scenario.numerics
    c = newmark_constants(num.dt, num.newmark_gamma, num.newmark_beta)
    C, K = rail_damping_stiffness(inst)
    return rl.apply_fixed(K + c["a0"] * inst.bands.M + c["a1"] * C, inst.mesh.fixed_dofs)


# ------------------------------------------------------------------ public: machine peaks
def machine_peak(n: int = 2000, stream_mb: int = 256, repeat: int = 3) -> dict:
    """Roofline probe in this process (a few seconds): f64 DGEMM GFLOP/s of an n x n NumPy
    matmul (2 n^3 flops, BLAS threads as configured, best of ``repeat`` after a warm-up) and
    STREAM-like bandwidth over arrays of ``stream_mb`` MiB each (best of ``repeat``, bytes
    read + written, write-allocate traffic not counted): copy a = b (16 B per element),
    scale a = s b (16 B), add a = b + c (24 B), triad a = b + s c, which NumPy does in two
    passes (a = s c; a += b: 40 B). ``stream_gbs`` is the largest of the four."""
    rng = np.random.default_rng(0)
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, n))
    C = np.empty((n, n))
    np.matmul(A, B, out=C)
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        np.matmul(A, B, out=C)
        best = min(best, time.perf_counter() - t)
    gemm = dict(n=n, best_s=best, gflops=2.0 * n**3 / best / 1e9)
    del A, B, C
    N = stream_mb * 2**20 // 8
    a = np.zeros(N)
    b = np.full(N, 1.0)
    c = np.full(N, 2.0)
    s = 3.0

    def triad():
        np.multiply(c, s, out=a)
        np.add(a, b, out=a)

    kernels = {"copy": (lambda: np.copyto(a, b), 16),
               "scale": (lambda: np.multiply(b, s, out=a), 16),
               "add": (lambda: np.add(b, c, out=a), 24), "triad": (triad, 40)}
    stream = {}
    for name, (f, per) in kernels.items():
        f()
        best = math.inf
        for _ in range(repeat):
            t = time.perf_counter()
            f()
            best = min(best, time.perf_counter() - t)
        stream[name] = dict(bytes=per * N, best_s=best, gbs=per * N / best / 1e9)
    return dict(dgemm_gflops=gemm["gflops"], stream_gbs=max(v["gbs"] for v in stream.values()),
                dgemm=gemm, stream=stream, stream_mib=stream_mb, cpu_count=os.cpu_count(),
                blas_threads=_blas_threads())


def _blas_threads() -> int | None:
    """Threads of NumPy's OpenBLAS (asked through ctypes; None where that fails)."""
    import ctypes

    try:
        with open("/proc/self/maps") as f:
            libs = {ln.split()[-1] for ln in f if "openblas" in ln.lower() and "numpy" in ln}
        for lib in sorted(libs):
            dll = ctypes.CDLL(lib)
            for name in ("scipy_openblas_get_num_threads64_", "openblas_get_num_threads64_",
                         "openblas_get_num_threads"):
                if hasattr(dll, name):
                    return int(getattr(dll, name)())
    except OSError:
        pass
    return None


# ------------------------------------------------------------------ public: operation count
class _Count:
    """A number that counts the arithmetic done with it: every +, -, *, / is one flop,
    ``invariant`` marks the ones whose operands are all loop-invariant (no ``varies``)."""

    flops = 0
    invariant = 0
    __slots__ = ("varies",)

    def __init__(self, varies: bool = False):
        self.varies = varies

    def _op(self, other):
        varies = self.varies or (isinstance(other, _Count) and other.varies)
        _Count.flops += 1
        _Count.invariant += not varies
        return _Count(varies)

    __add__ = __radd__ = __sub__ = __rsub__ = __mul__ = __rmul__ = _op
    __truediv__ = __rtruediv__ = _op

    def __neg__(self):  # a sign flip (folded into a constant or a sign-bit xor): no flop
        return self


def _counted(f, *args) -> tuple[int, int]:
    """(flops, loop-invariant flops) of one call f(*args) with _Count arguments."""
    _Count.flops = _Count.invariant = 0
    f(*args)
    return _Count.flops, _Count.invariant


def law_flops() -> dict:
    """Flops of the kernel's per-sleeper formulas as written, counted by running them on
    counting numbers: ``BatchEngine.shape_y`` (transcribed here as :func:`shape_y`), the
    ``ti.func`` twins ``tmem.rail.compliance_terms`` and ``tmem.laws.pad_force`` (the very
    functions the kernel compiles). Returns {name: (flops, of which loop-invariant)}: only xi
    and the state vary along the sleeper loop; phi, h, EI, kappa GA, k1, c1, V are fixed."""
    from tmem.laws import pad_force

    X, K = (lambda: _Count(True)), (lambda: _Count(False))
    return dict(
        shape_y=_counted(shape_y, X(), K(), K(), K(), K()),
        compliance=_counted(rl.compliance_terms, X(), K(), K(), K()),
        pad_force=_counted(pad_force, X(), X(), X(), X(), X(), K(), K(), K(), X(), X()),
    )


# Contact iterations of the benchmark case (tools/bench.py::bench_scenario(2000): 320 km/h,
# the hanging sleeper ahead), measured by this module's baseline, which runs the kernel's
# iteration: Newton iterations per single-wheel solve, Gauss-Seidel sweeps per step.
# op_count_for measures them for its scenario.
BENCH_NEWTON_ITERS = 1.50
BENCH_GS_SWEEPS = 2.11


def op_count(n_dof: int, n_sleepers: float, n_wheels: int, n_dof_vehicle: int,
             layer_rows: int, winkler: bool = False, *, newton_iters: float = BENCH_NEWTON_ITERS,
             gs_sweeps: float = BENCH_GS_SWEEPS, layer_sleepers: float = 0.0,
             tensionless: float = 0.0, sine: bool = False, phases: int = 0) -> dict:
    """Floating-point operations and bytes of ONE instance-step of ``BatchEngine.step`` as
    written in tmem/engine/kernels.py (ballasted track, smooth rail unless ``sine``,
    statistics only: no recorded rows, no sleeper entering the segment).

    Sizes: n = ``n_dof`` rail DOFs, m = ``n_sleepers`` sleepers in the segment (a mean may be
    fractional), w = ``n_wheels``, d = ``n_dof_vehicle`` (q = d - w upper DOFs),
    L = ``layer_rows`` rail rows per end in the absorbing layers (the kernel's ``lay_rows``;
    0: no layers), ``layer_sleepers`` sleepers inside the layers, ``tensionless`` sleepers
    with a tensionless support (voids) in the segment; I = ``newton_iters`` Newton iterations
    per single-wheel contact solve, S = ``gs_sweeps`` Gauss-Seidel sweeps per step.

    Flops: +, -, *, / and sqrt one each; comparisons, min/max/abs, floor/round, casts and
    integer arithmetic none (``other`` counts the float min/max/abs of the heavy loops); pow
    (layer rate) and sin (sine profile) are counted under ``transcendental``. Counted as
    written: loop-invariant subexpressions (e.g. shape_y's ``2 + phi / 2``) count in every
    iteration (``invariant`` says how many of them a compiler may hoist). Lane-vector
    arithmetic of the rail counts once per lane (instance).

    Terms (per instance-step):

    * rail_rhs   the load sw grav + R (R: the pads' loads) 2, 7 band entries x (M w1, G w2:
      2 mul + 2 add), the G sum scaled by gyro once (2): 32 n; Winkler W w2 (7 x 2) scaled
      by cf (2): + 16 n; absorbing rows A w2 (2 flops x 7) on 2 L rows: 28 L; gyro: 1
    * rail_forward  acc - LU0 y3 - LU1 y2 - LU2 y1:            6 n
    * rail_backward y LU3 - LU6 x3 - LU5 x2 - LU4 x1 (LU4..6 stored divided by the
      diagonal, so that x1, the row before, enters through one multiply-add):  7 n
    * rail_update   u* + Z F (2 w), an (6), vn (4), usum (1), w1 (5), w2 (5): (21 + 2 w) n
    * sleeper_predict  dt^2/2 2, s(n+1) 3, segment 6; per sleeper: vs* 2, ys 4, yb 4, z 4,
      snap 1, xi (twice) 2, shape_y, the rail's predicted state at the 4 element DOFs
      (12 x 4 = 48), compliance, pad_force, scatter onto R (4 x 2 = 8); shape_y, compliance
      and pad_force counted by :func:`law_flops` (this version: 62, 73, 13 flops); the
      in-element inertia 50: r 2, taper 7, four cubics 24, momentum 2 + 2, loads 9 + 4
      (and 6 other: max, min, compare, selects). With ``phases`` = q > 0 (a sleeper spacing
      of p / q elements, tmem.engine.batch.sleeper_phases) z, snap, xi, shape_y, compliance
      and the four cubics are taken once per phase (q times a step), not once per sleeper
    * vehicle_predict  xdp, x: 6 d; wheel suspension forces (4 per K, C pair): 4 w d
    * contact_setup  s(n+1) 3; per wheel u* 4, delta* 3 (sine: + 4 and a sin)
    * contact_gs  per sweep and wheel: off-diagonal S F 2 (w - 1), c / s 1, 1 / G 1,
      change 1; per Newton iteration 16 (q: 4, g: 3, update: 6, test: 3):
      S w (2 w + 1) + S w I 16
    * wheel_correct  un 3, an 2, xd 4:                          9 w
    * sleeper_correct  s(n+1) 3, segment 6; per sleeper (one pass): vs*, vb* 4, d, dd 2,
      support 4 (tensionless + 5), asn 3, the right neighbour's vb* 2 (the left one's is
      carried from its own iteration), fb 15, abn 1;
      velocity Verlet: q 4, vs, as 7, vb, ab 7; with layers + 6 (r, depth) and + 2 (the
      cube) per sleeper (0.5 dt, 3 per sleeper, is loop-invariant); the bounds: sums of y 2
      (and abs, max: other 4)
    * vehicle_upper  per upper DOF: K, C rows 4 d, an 1, xd 4:  q (4 d + 5)
    * stats  per wheel: rail deflection 1, wheel position 1:    2 w

    Bytes (read + written, 8 per f64, 4 per i32) per instance-step, each field element counted
    once per loop that walks it (a value reused within a loop, e.g. w1 by 7 band rows, counts
    once); lane-vector fields (u, v, a, w1, w2, R, y, LU, Z: 32 B per element per group) count
    8 B per instance; the shared band matrices and rail vectors (Mb, Gb, Wb, Ab, grav, fixed:
    read once per group-step) count 1/4 per instance:

    * rail_rhs   grav 2, R 8 + 8 (read, then set to 0 for the next step's pads), Mb 14,
      Gb 14, w1 8, w2 8 (rows p .. p + 5 ride along in registers: one load a row), fixed
      1, LU[0..2] 24, y 8: 95 n; Winkler Wb + 14 n; Ab on the layer rows 14 x 2 L
    * rail_backward  y 8 + 8, LU[3..6] 32:                       48 n
    * rail_update  y 8, Z 8 w, u v a 24, u v a w1 w2 40:        (72 + 8 w) n
    * sleeper_predict  per sleeper: ys yb vs as vb ab 48, ys yb P 24, u v a at 4 DOFs 96,
      R at 4 DOFs read + write 64, the in-element momentum and its element read + write
      40:                                                       272 m
    * sleeper_correct  per sleeper: reads ys yb vs as vb ab P phi gap + tl, writes
      vs as vb ab:                                              108 m
    * vehicle_predict  x xd xdd 24 d, xdp x 16 d, K C wheel rows 16 w d, fg fw 16 w
    * contact  x fw minv xdd y 40 w, xdp zw delta* 24 w, woff 2 w, S 8 w^2,
      F and delta* per sweep 24 S w, Fv 8 w
    * wheel_correct  reads 6, writes 4 f64 per wheel:           80 w
    * vehicle_upper  K C upper rows 16 q d, fg minv xd xdd 32 q, xd xdd 16 q, x xdp 16 d
    * checks, stats  xlim 8 d, lim 16, u at the wheels 8 w, fmax fmin 32 w, dmax fwin 32
    * params  the instance's parameter rows (48 f64 + 12 i32), read every step

    Also returned: ``working_set_per_group`` [bytes], the distinct data one group walks per
    step (its lane fields, its 4 instances' sleeper slots and vehicle data, the shared bands):
    whether the traffic stays in cache or goes to memory.
    """
    n, m, w, d = n_dof, float(n_sleepers), n_wheels, n_dof_vehicle
    q = d - w
    L = layer_rows
    I, S = float(newton_iters), float(gs_sweeps)
    lf = law_flops()
    shp, cmp_, pad = lf["shape_y"], lf["compliance"], lf["pad_force"]
    layer = L > 0
    t = {}  # name: (flops, invariant flops, other, transcendental, bytes)

    def term(name, flops, bytes_, invariant=0.0, other=0.0, trans=0.0):
        t[name] = dict(flops=float(flops), invariant=float(invariant), other=float(other),
                       transcendental=float(trans), bytes=float(bytes_))

    term("rail_rhs", 32 * n + (16 * n if winkler else 0) + 28 * L + 1,
         95 * n + (14 * n if winkler else 0) + 14 * 2 * L)
    term("rail_forward", 6 * n, 0)  # its bytes are in rail_rhs (fused loop)
    term("rail_backward", 7 * n, 48 * n)
    term("rail_update", (21 + 2 * w) * n, (72 + 8 * w) * n, other=2 * n)
    per_xi = 4 + 1 + 2 + shp[0] + cmp_[0] + 24  # what depends on the element coordinate only
    per_sl = 2 + 4 + 4 + 48 + pad[0] + 8 + 50 - 24 + (0 if phases else per_xi)
    term("sleeper_predict", 2 + 3 + 6 + per_sl * m + phases * per_xi, 272 * m,
         invariant=(shp[1] + cmp_[1]) * (phases or m) + pad[1] * m, other=9 * m)
    term("vehicle_predict", 6 * d + 4 * w * d, 40 * d + 16 * w * d + 16 * w)
    term("contact_setup", 3 + 7 * w + (4 * w if sine else 0), 66 * w, trans=w if sine else 0)
    term("contact_gs", S * w * (2 * w + 1) + S * w * I * 16,
         8 * w * w + 24 * S * w + 8 * w, other=S * w * (2 + 3 * I))
    term("wheel_correct", 9 * w, 80 * w)
    per_sc = 4 + 2 + 4 + 3 + 2 + 15 + 1 + 4 + 7 + 7 + (6 if layer else 0)
    term("sleeper_correct", 3 + 6 + (per_sc + 2 + (2 if layer else 0)) * m + 5 * tensionless,
         108 * m, invariant=3 * m, other=(8 if layer else 4) * m + 2 * tensionless)
    term("vehicle_upper", q * (4 * d + 5), 16 * q * d + 48 * q + 16 * d)
    term("stats", 2 * w, 8 * d + 16 + 8 * w + 32 * w + 32, other=4 * w)
    term("params", 0, 8 * len(PARAMS) + 4 * len(IPARAMS))
    tot = {k: sum(v[k] for v in t.values())
           for k in ("flops", "invariant", "other", "transcendental", "bytes")}
    # distinct bytes one group (LANES instances) walks per step
    ns_slots = math.ceil(m) + 3
    lane = 32 * (7 * (n + 2 * HB) + 7 * n + w * n + w)
    shared = 8 * NB * n * (3 + (1 if winkler else 0)) + 12 * n
    per_inst = ((8 * 9 + 4) * ns_slots + 8 * (2 * d * d + 8 * d + w * w + 6 * w)
                + 8 * len(PARAMS) + 4 * len(IPARAMS))
    return dict(flops=tot["flops"], bytes=tot["bytes"], invariant_flops=tot["invariant"],
                other_ops=tot["other"], transcendental=tot["transcendental"],
                intensity=tot["flops"] / tot["bytes"],
                working_set_per_group=lane + shared + LANES * per_inst,
                terms=t, law_flops=lf,
                sizes=dict(n_dof=n, n_sleepers=m, n_wheels=w, n_dof_vehicle=d, layer_rows=L,
                           winkler=winkler, newton_iters=I, gs_sweeps=S,
                           layer_sleepers=layer_sleepers, tensionless=tensionless, sine=sine,
                           phases=phases))


def _segment_means(inst: Instance, steps: int) -> tuple[float, float, float]:
    """Mean over the steps of a run of the number of sleepers in the segment, of them in
    the absorbing layers (layer rate > 0) and with a tensionless support (the kernel's
    ``segment`` and ``layer_rate``, all steps at once)."""
    par, _ = pack(inst)
    p = {k: float(par[k]) for k in par.dtype.names}
    Ls, r_rear, r_front, L = p["Ls"], p["r_rear"], p["r_front"], p["lay_len"]
    s1 = p["s_init"] + p["V"] * (np.arange(1, steps + 1).astype(float) * p["dt"])
    lo = np.floor((s1 + r_rear) / Ls).astype(np.int64) + 1
    hi = np.floor((s1 + r_front) / Ls).astype(np.int64)
    hi -= (hi * Ls - s1 >= r_front)
    m = hi - lo + 1
    layer = 0.0
    if inst.mesh.n_layer:  # depth > 0: i Ls - s1 < r_rear + L or > r_front - L
        rear = np.ceil((s1 + r_rear + L) / Ls).astype(np.int64) - lo
        front = hi - np.floor((s1 + r_front - L) / Ls).astype(np.int64)
        layer = float(np.mean(np.clip(rear, 0, m) + np.clip(front, 0, m)))
    if inst.track.tensionless_ballast:
        tl = float(m.mean())
    else:
        tl = float(sum(np.mean((lo <= v.sleeper) & (v.sleeper <= hi))
                       for v in inst.scenario.voids))
    return float(m.mean()), layer, tl


def op_count_for(sc, steps: int | None = None, measure: bool = True, **override) -> dict:
    """:func:`op_count` with the sizes of the instance of ``sc`` over a ``steps``-step run
    (default: the scenario's): rail DOFs, the mean number of sleepers in the segment, of them
    in the absorbing layers and with a tensionless support, the vehicle; with ``measure`` the
    contact iteration means from a baseline run of those steps (at most 4000), else the
    benchmark case's; ``override``: op_count keywords to use instead."""
    inst = build_instance(sc)
    _require(inst)
    steps = max(int(steps or inst.n_total), inst.rec_start + 1)
    m, layer_sl, tl = _segment_means(inst, steps)
    kw = {}
    if measure and not {"newton_iters", "gs_sweeps"} <= override.keys():
        ms = max(min(steps, 4000), inst.rec_start + 1)
        r = _Baseline(_instance(sc, ms)).run(ms)
        kw = dict(newton_iters=r["newton_iters"] / r["contact_solves"],
                  gs_sweeps=r["gs_sweeps"] / r["steps"])
    mesh = inst.mesh
    kw.update(dict(layer_sleepers=layer_sl, tensionless=tl,
                   sine=sc.irregularity.kind == "sine",
                   phases=sleeper_phases(sc.track.sleeper_spacing, mesh.h)[1]))
    kw.update(override)
    return op_count(mesh.n_dof, m, inst.vehicle.n_wheels, inst.vehicle.n_dof,
                    2 * (mesh.n_layer + 1) if mesh.n_layer else 0,
                    sc.track.kind == "winkler", **kw)


# ------------------------------------------------------------------ command line
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="steps of the benchmark case")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs of the baseline (best)")
    ap.add_argument("--no-check", action="store_true", help="skip the engine comparison")
    ap.add_argument("--no-peak", action="store_true", help="skip the machine probe")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "tools"))
    from bench import bench_scenario

    sc = bench_scenario(args.steps)
    # Taichi's logger writes to file descriptor 1: keep stdout for the report
    sys.stdout.flush()
    stdout_fd = os.dup(1)
    os.dup2(2, 1)
    try:
        base = numpy_baseline(sc, args.steps, repeat=args.repeat, check=not args.no_check)
        solvers = solver_timings(sc)
        ops = op_count_for(sc, args.steps, newton_iters=base["newton_iters"],
                           gs_sweeps=base["gs_sweeps"])
        peak = None if args.no_peak else machine_peak()
    finally:
        sys.stdout.flush()
        os.dup2(stdout_fd, 1)
    report = dict(baseline=base, solvers=solvers, op_count=ops, machine_peak=peak)
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"NumPy baseline, one instance: {base['steps_per_s']:.0f} steps/s "
          f"({base['steps']} steps, best of {len(base['walls_s'])}: {base['wall_s']:.3f} s; "
          f"solver {base['solver']})")
    if base["max_rel_diff_vs_engine"] is not None:
        print(f"  vs engine: peak contact force per wheel within "
              f"{base['max_rel_diff_vs_engine']:.1e} (relative), least force "
              f"{base['min_force_rel_diff']:.1e}, final rail state "
              f"{base['final_rail_rel_diff']:.1e}")
    print(f"  contact: {base['newton_iters']:.3f} Newton iterations per wheel solve, "
          f"{base['gs_sweeps']:.3f} Gauss-Seidel sweeps per step")
    print("  rail solve [us]: " + ", ".join(f"{k} {v['us']:.1f}" for k, v in solvers.items()))
    sz = ops["sizes"]
    print(f"kernel op count per instance-step (n = {sz['n_dof']}, m = {sz['n_sleepers']:.2f}, "
          f"w = {sz['n_wheels']}, d = {sz['n_dof_vehicle']}, L = {sz['layer_rows']}): "
          f"{ops['flops']:.0f} flops ({ops['invariant_flops']:.0f} loop-invariant), "
          f"{ops['bytes']:.0f} bytes, {ops['intensity']:.3f} flop/byte; "
          f"working set per group {ops['working_set_per_group'] / 1024:.0f} KiB")
    for k, v in ops["terms"].items():
        print(f"  {k:16s} {v['flops']:9.0f} flops {v['bytes']:9.0f} B")
    if peak:
        st = peak["stream"]
        print(f"machine: DGEMM {peak['dgemm_gflops']:.1f} GFLOP/s (n = {peak['dgemm']['n']}, "
              f"{peak['blas_threads']} BLAS threads of {peak['cpu_count']} CPUs), "
              f"stream {peak['stream_gbs']:.1f} GB/s (copy {st['copy']['gbs']:.1f}, scale "
              f"{st['scale']['gbs']:.1f}, add {st['add']['gbs']:.1f}, triad "
              f"{st['triad']['gbs']:.1f}; {peak['stream_mib']} MiB arrays)")


if __name__ == "__main__":
    main()
