"""Taichi batch integrator: B independent instances advanced by many steps per kernel call.

Every ``ti.`` call of tmem lives in this module. One kernel call advances a batch by a chunk of
steps: parallel over instances (the outermost loop), serial in time inside, so an instance's
state stays in cache across steps.

Explicit-implicit step n -> n+1 (train position s = s_init + V t):

1. sleepers entering the segment at the front are put in the far-field rest state;
2. sleepers, ballast masses and the upper vehicle DOFs: explicit Taylor predictor
   y += dt v + dt^2/2 a (velocity-Verlet positions);
3. pad forces (Eq. 1a/1c) from the rail's Taylor-predicted state at the sleeper points,
   P = k1 (y_r - y_s) + c1 (dy_r/dt|x - v_s), with dy/dt|x = y_t - V y_r (the pad stays at
   fixed x); scattered through the element shape functions onto the rail;
4. rail: Newmark (gamma, beta) with the constant effective matrix factorised once per
   instance (banded LU, half-bandwidth 3), wheels implicit with it; the contact forces solve
   F_j = H(delta*_j - sum_k S_jk F_k) (Hertz or linear, tensionless) by Gauss-Seidel-Newton on
   the few wheels, with S the contact compliance from the precomputed unit responses Z;
5. sleepers, ballast masses and upper vehicle DOFs: new accelerations from the step's forces,
   velocities by the trapezoidal rule (velocity Verlet); damping forces use predicted velocities.
"""



import os

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

import numpy as np  # noqa: E402
import taichi as ti  # noqa: E402

_initialised: dict = {}


def init(threads: int | None = None, debug: bool | None = None) -> None:
    """Initialise Taichi once per process (CPU, float64). ``threads`` defaults to the
    ``TMEM_THREADS`` environment variable, else all cores; ``debug`` (bounds checks) to
    ``TMEM_TAICHI_DEBUG``."""
    if _initialised:
        return
    if threads is None:
        env = os.environ.get("TMEM_THREADS")
        threads = int(env) if env else (os.cpu_count() or 1)
    if debug is None:
        debug = os.environ.get("TMEM_TAICHI_DEBUG", "") not in ("", "0")
    ti.init(
        arch=ti.cpu, default_fp=ti.f64, default_ip=ti.i32, cpu_max_num_threads=threads,
        make_cpu_multithreading_loop=False, offline_cache=True, debug=debug,
        log_level=ti.WARN,
    )
    _initialised.update(threads=threads, debug=debug)


HB = 3  # half bandwidth of the rail matrices
CONTACT_PRESCRIBED, CONTACT_HERTZ, CONTACT_LINEAR = 0, 1, 2
SLOT_OFFSET = 1 << 20


@ti.data_oriented
class BatchEngine:
    """Fields for one batch shape. Allocate once per shape and reuse: a new field in a
    template kernel would recompile it.

    Shapes: B instances, n rail DOFs, ns sleeper slots, nd vehicle DOFs (nq upper + nw
    wheels), nv void slots, nrec recorded rows, nch = 3 nw + nv recorded channels.
    """

    def __init__(self, B, n, ns, nq, nw, nv, nrec):
        init()
        self.shape = (B, n, ns, nq, nw, nv, nrec)
        nd = nq + nw
        nv1 = max(nv, 1)
        nch = 3 * nw + nv1
        self.B, self.n, self.ns, self.nq, self.nw, self.nd, self.nv = B, n, ns, nq, nw, nd, nv1
        self.nch = nch
        f64, i32 = ti.f64, ti.i32
        # shared by the batch
        self.Mb = ti.field(f64, shape=(n, 2 * HB + 1))
        self.Gb = ti.field(f64, shape=(n, 2 * HB + 1))
        self.Wb = ti.field(f64, shape=(n, 2 * HB + 1))
        self.grav = ti.field(f64, shape=n)
        self.fixed = ti.field(i32, shape=n)
        self.wdof = ti.field(i32, shape=nw)
        self.woff = ti.field(f64, shape=nw)
        # rail state and factors, per instance
        self.u = ti.field(f64)
        self.v = ti.field(f64)
        self.a = ti.field(f64)
        self.R = ti.field(f64)
        self.y = ti.field(f64)
        ti.root.dense(ti.ij, (B, n)).place(self.u, self.v, self.a, self.R, self.y)
        self.LU = ti.field(f64, shape=(B, n, 2 * HB + 1))
        self.Z = ti.field(f64, shape=(B, nw, n))
        self.S = ti.field(f64, shape=(B, nw, nw))
        # scalar parameters per instance, packed: see PARAMS
        self.par = ti.field(f64, shape=(B, len(PARAMS)))
        self.ipar = ti.field(i32, shape=(B, len(IPARAMS)))
        # sleeper slots
        self.ys = ti.field(f64)
        self.vs = ti.field(f64)
        self.as_ = ti.field(f64)
        self.yb = ti.field(f64)
        self.vb = ti.field(f64)
        self.ab = ti.field(f64)
        self.P = ti.field(f64)
        self.asn = ti.field(f64)
        self.abn = ti.field(f64)
        self.phi = ti.field(f64)
        self.gap = ti.field(f64)
        self.tl = ti.field(i32)
        ti.root.dense(ti.ij, (B, ns)).place(self.ys, self.vs, self.as_, self.yb, self.vb, self.ab,
                                            self.P, self.asn, self.abn, self.phi, self.gap, self.tl)
        self.vidx = ti.field(i32, shape=(B, nv1))
        self.vphi = ti.field(f64, shape=(B, nv1))
        self.vgap = ti.field(f64, shape=(B, nv1))
        # vehicle
        self.Kv = ti.field(f64, shape=(B, nd, nd))
        self.Cv = ti.field(f64, shape=(B, nd, nd))
        self.minv = ti.field(f64, shape=(B, nd))
        self.fg = ti.field(f64, shape=(B, nd))
        self.x = ti.field(f64, shape=(B, nd))
        self.xd = ti.field(f64, shape=(B, nd))
        self.xdd = ti.field(f64, shape=(B, nd))
        self.xdp = ti.field(f64, shape=(B, nd))
        self.F = ti.field(f64, shape=(B, nw))
        self.dstar = ti.field(f64, shape=(B, nw))
        self.fw = ti.field(f64, shape=(B, nw))
        # statistics and records
        self.fmax = ti.field(f64, shape=(B, nw))
        self.fmin = ti.field(f64, shape=(B, nw))
        self.dmax = ti.field(f64, shape=B)
        self.vmax = ti.field(f64, shape=B)
        self.hist = ti.field(f64, shape=(B, max(nrec, 1), nch))

    # ------------------------------------------------------------------ kernel pieces
    @ti.func
    def shape_y(self, xi, h, phi, k):
        """Deflection shape function k of the interdependent element and its r-derivative."""
        c = 1.0 / (1.0 + phi)
        x2 = xi * xi
        x3 = x2 * xi
        n = 0.0
        dn = 0.0
        if k == 0:
            n = c * (2 * x3 - 3 * x2 - phi * xi + 1 + phi)
            dn = c / h * (6 * x2 - 6 * xi - phi)
        elif k == 1:
            n = c * h * (x3 - (2 + phi / 2) * x2 + (1 + phi / 2) * xi)
            dn = c * (3 * x2 - (4 + phi) * xi + (1 + phi / 2))
        elif k == 2:
            n = c * (-2 * x3 + 3 * x2 + phi * xi)
            dn = c / h * (-6 * x2 + 6 * xi + phi)
        else:
            n = c * h * (x3 - (1 - phi / 2) * x2 - (phi / 2) * xi)
            dn = c * (3 * x2 - (2 - phi) * xi - phi / 2)
        return n, dn

    @ti.func
    def support(self, d, dd, k2, c2, phi, gap, tl):
        f = phi * (k2 * d + c2 * dd)
        if tl != 0:
            f = 0.0
            if d > gap:
                f = ti.max(0.0, phi * (k2 * (d - gap) + c2 * dd))
        return f

    @ti.func
    def hertz_solve(self, c, s, G, kH, kind, F0):
        """Solve F = H(c - s F) for one wheel (H tensionless Hertz or linear)."""
        F = 0.0
        if c > 0.0:
            if kind == CONTACT_LINEAR:
                F = kH * c / (1.0 + kH * s)
            else:
                F = ti.min(ti.max(F0, 0.0), c / s)
                for _ in range(50):
                    d = ti.max(c - s * F, 0.0)
                    q = ti.sqrt(d / G)
                    g = F - q * q * q
                    dg = 1.0 + 1.5 * s * q / G
                    Fn = ti.max(F - g / dg, 0.0)
                    done = ti.abs(Fn - F) <= 1e-10 * (1.0 + F)
                    F = Fn
                    if done:
                        break
        return F

    @ti.func
    def step(self, b, n, nd_, n_rec_rows):
        dt = self.par[b, PIDX["dt"]]
        V = self.par[b, PIDX["V"]]
        h = self.par[b, PIDX["h"]]
        phi_r = self.par[b, PIDX["phi"]]
        r_rear = self.par[b, PIDX["r_rear"]]
        r_front = self.par[b, PIDX["r_front"]]
        Ls = self.par[b, PIDX["Ls"]]
        k1 = self.par[b, PIDX["k1"]]
        c1 = self.par[b, PIDX["c1"]]
        k2 = self.par[b, PIDX["k2"]]
        c2 = self.par[b, PIDX["c2"]]
        k3 = self.par[b, PIDX["k3"]]
        c3 = self.par[b, PIDX["c3"]]
        kbs = self.par[b, PIDX["kbs"]]
        cbs = self.par[b, PIDX["cbs"]]
        ms_inv = self.par[b, PIDX["ms_inv"]]
        mb_inv = self.par[b, PIDX["mb_inv"]]
        gs = self.par[b, PIDX["gs"]]
        gb = self.par[b, PIDX["gb"]]
        sw = self.par[b, PIDX["sw"]]
        cf = self.par[b, PIDX["cf"]]
        yr_far = self.par[b, PIDX["yr_far"]]
        ys_far = self.par[b, PIDX["ys_far"]]
        yb_far = self.par[b, PIDX["yb_far"]]
        a0 = self.par[b, PIDX["a0"]]
        a1 = self.par[b, PIDX["a1"]]
        a2 = self.par[b, PIDX["a2"]]
        a3 = self.par[b, PIDX["a3"]]
        a4 = self.par[b, PIDX["a4"]]
        a5 = self.par[b, PIDX["a5"]]
        a6 = self.par[b, PIDX["a6"]]
        a7 = self.par[b, PIDX["a7"]]
        G = self.par[b, PIDX["G"]]
        kH = self.par[b, PIDX["kH"]]
        amp = self.par[b, PIDX["amp"]]
        lam = self.par[b, PIDX["lam"]]
        s_init = self.par[b, PIDX["s_init"]]
        kind = self.ipar[b, IIDX["contact"]]
        ns = self.ns
        nv = self.ipar[b, IIDX["nvoid"]]
        nq = self.nq
        nw = self.nw
        n_el = self.ipar[b, IIDX["n_elem"]]
        has_sl = self.ipar[b, IIDX["sleepers"]]
        tl_all = self.ipar[b, IIDX["tensionless"]]
        rec_start = self.ipar[b, IIDX["rec_start"]]
        rec_every = self.ipar[b, IIDX["rec_every"]]
        nr = self.n
        half = 0.5 * dt * dt

        s1 = s_init + V * (ti.cast(n + 1, ti.f64) * dt)
        lo = 0
        hi = -1
        if has_sl != 0:
            # 1. sleepers in the segment; entering ones start at far-field rest
            lo = ti.cast(ti.floor((s1 + r_rear) / Ls), ti.i32) + 1
            hi = ti.cast(ti.floor((s1 + r_front) / Ls), ti.i32)
            if hi * Ls - s1 >= r_front:
                hi -= 1
            hprev = self.ipar[b, IIDX["hi_prev"]]
            for i in range(hprev + 1, hi + 1):
                sl = (i + SLOT_OFFSET * ns) % ns
                self.ys[b, sl] = ys_far
                self.vs[b, sl] = 0.0
                self.as_[b, sl] = 0.0
                self.yb[b, sl] = yb_far
                self.vb[b, sl] = 0.0
                self.ab[b, sl] = 0.0
                ph = 1.0
                gp = 0.0
                tl = tl_all
                for k in range(nv):
                    if self.vidx[b, k] == i:
                        ph = self.vphi[b, k]
                        gp = self.vgap[b, k]
                        tl = 1
                self.phi[b, sl] = ph
                self.gap[b, sl] = gp
                self.tl[b, sl] = tl
            self.ipar[b, IIDX["hi_prev"]] = hi
            # 2. explicit predictor of sleepers and ballast
            for i in range(lo, hi + 1):
                sl = (i + SLOT_OFFSET * ns) % ns
                self.ys[b, sl] = self.ys[b, sl] + dt * self.vs[b, sl] + half * self.as_[b, sl]
                self.yb[b, sl] = self.yb[b, sl] + dt * self.vb[b, sl] + half * self.ab[b, sl]
        # rail load vector: self-weight, then pad forces
        for p in range(nr):
            self.R[b, p] = sw * self.grav[p]
        if has_sl != 0:
            for i in range(lo, hi + 1):
                sl = (i + SLOT_OFFSET * ns) % ns
                z = (i * Ls - s1 - r_rear) / h
                e = ti.min(ti.max(ti.cast(ti.floor(z), ti.i32), 0), n_el - 1)
                xi = z - e
                d0 = 2 * e
                yr = yr_far
                vr = 0.0
                sr = 0.0
                for k in ti.static(range(4)):
                    nk, dnk = self.shape_y(xi, h, phi_r, k)
                    up = self.u[b, d0 + k] + dt * self.v[b, d0 + k] + half * self.a[b, d0 + k]
                    vp = self.v[b, d0 + k] + dt * self.a[b, d0 + k]
                    yr += nk * up
                    vr += nk * vp
                    sr += dnk * up
                vsp = self.vs[b, sl] + dt * self.as_[b, sl]
                # Eq. 1a/1c: the pad damper sees dy/dt at fixed x = y_t - V y_r
                P = k1 * (yr - self.ys[b, sl]) + c1 * (vr - V * sr - vsp)
                self.P[b, sl] = P
                for k in ti.static(range(4)):
                    nk, dnk = self.shape_y(xi, h, phi_r, k)
                    self.R[b, d0 + k] = self.R[b, d0 + k] - nk * P
        # 3. vehicle: predictor of all DOFs, suspension forces on the wheels
        for k in range(nd_):
            self.xdp[b, k] = self.xd[b, k] + dt * self.xdd[b, k]
            self.x[b, k] = self.x[b, k] + dt * self.xd[b, k] + half * self.xdd[b, k]
        for j in range(nw):
            r = nq + j
            f = self.fg[b, r]
            for k in range(nd_):
                f -= self.Kv[b, r, k] * self.x[b, k] + self.Cv[b, r, k] * self.xdp[b, k]
            self.fw[b, j] = f
        # 4. rail right-hand side and banded solve (forward sweep)
        for p in range(nr):
            acc = self.R[b, p]
            for j in ti.static(range(2 * HB + 1)):
                q = p + j - HB
                if q >= 0 and q < nr:
                    cq = -2.0 * V * self.Gb[p, j] + cf * self.Wb[p, j]
                    acc += self.Mb[p, j] * (a0 * self.u[b, q] + a2 * self.v[b, q] + a3 * self.a[b, q])
                    acc += cq * (a1 * self.u[b, q] + a4 * self.v[b, q] + a5 * self.a[b, q])
            if self.fixed[p] != 0:
                acc = 0.0
            for j in ti.static(range(1, HB + 1)):
                if p - j >= 0:
                    acc -= self.LU[b, p, HB - j] * self.y[b, p - j]
            self.y[b, p] = acc
        for pp in range(nr):  # back substitution, result u* in y
            p = nr - 1 - pp
            acc = self.y[b, p]
            for j in ti.static(range(1, HB + 1)):
                if p + j < nr:
                    acc -= self.LU[b, p, HB + j] * self.y[b, p + j]
            self.y[b, p] = acc * self.LU[b, p, HB]
        # wheels (implicit with the rail). x holds the Taylor prediction x_n + dt v + dt^2/2 a,
        # so the Newmark predictor is x - beta dt^2 a = x - a / a0; then u_w = u_w* - F / (a0 m_w)
        for j in range(nw):
            r = nq + j
            ustar = self.x[b, r] + (self.fw[b, j] * self.minv[b, r] - self.xdd[b, r]) / a0
            self.dstar[b, j] = ustar
            xw = s1 - self.woff[j]
            irr = 0.0
            if amp != 0.0:
                irr = amp * ti.sin(6.283185307179586 * xw / lam)
            self.dstar[b, j] = ustar - (self.y[b, self.wdof[j]] + yr_far) - irr
            self.xdp[b, r] = ustar  # u_w* until the contact is solved
        # contact forces: Gauss-Seidel over wheels, scalar Newton per wheel
        if kind == CONTACT_PRESCRIBED:
            for j in range(nw):
                self.F[b, j] = self.fg[b, nq + j]
        else:
            for _sweep in range(30):
                change = 0.0
                for j in range(nw):
                    c = self.dstar[b, j]
                    for k in range(nw):
                        if k != j:
                            c -= self.S[b, j, k] * self.F[b, k]
                    Fn = self.hertz_solve(c, self.S[b, j, j], G, kH, kind, self.F[b, j])
                    change = ti.max(change, ti.abs(Fn - self.F[b, j]))
                    self.F[b, j] = Fn
                if change <= 1e-7 or nw == 1:
                    break
        # 5. rail update u = u* + Z F, Newmark accelerations and velocities
        for p in range(nr):
            un = self.y[b, p]
            for k in range(nw):
                un += self.Z[b, k, p] * self.F[b, k]
            an = a0 * (un - self.u[b, p]) - a2 * self.v[b, p] - a3 * self.a[b, p]
            self.v[b, p] = self.v[b, p] + a6 * self.a[b, p] + a7 * an
            self.a[b, p] = an
            self.u[b, p] = un
        if kind != CONTACT_PRESCRIBED:
            for j in range(nw):
                r = nq + j
                un = self.xdp[b, r] - self.F[b, j] * self.minv[b, r] / a0
                an = (self.fw[b, j] - self.F[b, j]) * self.minv[b, r]
                self.xd[b, r] = self.xd[b, r] + a6 * self.xdd[b, r] + a7 * an
                self.xdd[b, r] = an
                self.x[b, r] = un
                self.xdp[b, r] = self.xd[b, r]
        # 6. sleepers and ballast: new accelerations, velocity Verlet
        if has_sl != 0:
            for i in range(lo, hi + 1):
                sl = (i + SLOT_OFFSET * ns) % ns
                vsp = self.vs[b, sl] + dt * self.as_[b, sl]
                vbp = self.vb[b, sl] + dt * self.ab[b, sl]
                f = self.support(self.ys[b, sl] - self.yb[b, sl], vsp - vbp, k2, c2,
                                 self.phi[b, sl], self.gap[b, sl], self.tl[b, sl])
                self.asn[b, sl] = (self.P[b, sl] - f + gs) * ms_inv
                ybl = yb_far
                vbl = 0.0
                ybr = yb_far
                vbr = 0.0
                if i - 1 >= lo:
                    sll = (i - 1 + SLOT_OFFSET * ns) % ns
                    ybl = self.yb[b, sll]
                    vbl = self.vb[b, sll] + dt * self.ab[b, sll]
                if i + 1 <= hi:
                    slr = (i + 1 + SLOT_OFFSET * ns) % ns
                    ybr = self.yb[b, slr]
                    vbr = self.vb[b, slr] + dt * self.ab[b, slr]
                yb = self.yb[b, sl]
                fb = f - k3 * yb - c3 * vbp - kbs * (2 * yb - ybl - ybr) - cbs * (2 * vbp - vbl - vbr) + gb
                self.abn[b, sl] = fb * mb_inv
            for i in range(lo, hi + 1):
                sl = (i + SLOT_OFFSET * ns) % ns
                self.vs[b, sl] = self.vs[b, sl] + 0.5 * dt * (self.as_[b, sl] + self.asn[b, sl])
                self.as_[b, sl] = self.asn[b, sl]
                self.vb[b, sl] = self.vb[b, sl] + 0.5 * dt * (self.ab[b, sl] + self.abn[b, sl])
                self.ab[b, sl] = self.abn[b, sl]
        # upper vehicle DOFs: accelerations from suspension forces with the new wheel state
        for r in range(nq):
            f = self.fg[b, r]
            for k in range(nd_):
                f -= self.Kv[b, r, k] * self.x[b, k] + self.Cv[b, r, k] * self.xdp[b, k]
            an = f * self.minv[b, r]
            self.xd[b, r] = self.xd[b, r] + 0.5 * dt * (self.xdd[b, r] + an)
            self.xdd[b, r] = an
        # 7. statistics and records over the passage
        if n + 1 >= rec_start:
            bad = 0
            for j in range(nw):
                Fj = self.F[b, j]
                if not (ti.abs(Fj) < 1e12):
                    bad = 1
                self.fmax[b, j] = ti.max(self.fmax[b, j], Fj)
                self.fmin[b, j] = ti.min(self.fmin[b, j], Fj)
                dj = self.u[b, self.wdof[j]] + yr_far
                if not (ti.abs(dj) < 1.0):
                    bad = 1
                self.dmax[b] = ti.max(self.dmax[b], dj)
            for k in range(nv):
                i = self.vidx[b, k]
                if i >= lo and i <= hi:
                    self.vmax[b] = ti.max(self.vmax[b], self.ys[b, (i + SLOT_OFFSET * ns) % ns])
            if bad != 0:
                self.ipar[b, IIDX["diverged"]] = 1
            m = n + 1 - rec_start
            if m % rec_every == 0:
                row = m // rec_every
                if row < n_rec_rows:
                    for j in range(nw):
                        self.hist[b, row, j] = self.F[b, j]
                        self.hist[b, row, nw + j] = self.u[b, self.wdof[j]] + yr_far
                        xw = self.u[b, self.wdof[j]] + yr_far
                        if kind != CONTACT_PRESCRIBED:
                            xw = self.x[b, nq + j]
                        self.hist[b, row, 2 * nw + j] = xw
                    for k in range(nv):
                        i = self.vidx[b, k]
                        val = ti.math.nan
                        if i >= lo and i <= hi:
                            val = self.ys[b, (i + SLOT_OFFSET * ns) % ns]
                        self.hist[b, row, 3 * nw + k] = val

    @ti.kernel
    def advance(self, n0: ti.i32, n1: ti.i32):
        """Advance every instance from step n0 to n1 (each stops at its own n_total)."""
        ti.loop_config(block_dim=1)
        for b in range(self.B):
            n_total = self.ipar[b, IIDX["n_total"]]
            nrows = self.hist.shape[1]
            for n in range(n0, n1):
                if n < n_total and self.ipar[b, IIDX["diverged"]] == 0:
                    self.step(b, n, self.nd, nrows)


PARAMS = ("dt V h phi r_rear r_front Ls k1 c1 k2 c2 k3 c3 kbs cbs ms_inv mb_inv gs gb sw cf "
          "yr_far ys_far yb_far a0 a1 a2 a3 a4 a5 a6 a7 G kH amp lam s_init").split()
IPARAMS = "contact nvoid n_elem sleepers tensionless rec_start rec_every hi_prev n_total diverged".split()
PIDX = {k: i for i, k in enumerate(PARAMS)}
IIDX = {k: i for i, k in enumerate(IPARAMS)}
