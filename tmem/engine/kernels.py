"""Taichi batch integrator: B independent instances advanced by many steps per kernel call.

Every ``ti.`` call of tmem lives in this module. One kernel call advances a batch by a chunk of
steps: parallel over groups of ``LANES`` instances (the outermost loop), serial in time inside,
so a group's state stays in cache across steps. The rail and sleeper arrays of a group are
stored as ``LANES``-wide vectors (instance b = LANES g + l is lane l of group g): the banded
rail solve, the sleeper phases, the vehicle's predictor and suspension forces and the
contact's Gauss-Seidel run as SIMD over the lanes; the wheels' compressions (the rail profile
under them), their Newmark update, the checks and the records run per lane. A sleeper's slot is the same in every lane, so the sleeper phases walk the union of the
lanes' windows sleeper by sleeper, and a lane takes the results only inside its own window
(the batch puts instances of similar speed side by side, so the union is the window).
The threads take groups a stride apart (``advance``): two groups that run at the same time
never share a cache line of their per-instance values. A band row's entries (and a rail
row's wheel responses) are the members of one cell, so that a row costs one index
computation.

Bitwise, a lane's numbers must not depend on its lane or its lane-mates (fast math lets the
compiler contract and reorder differently where it vectorises only part of the lanes). So the
SIMD phases start from lane-vector loads (``parv``, the per-instance parameters as lane
vectors), gather per lane by loads only (no per-lane arithmetic in unrolled code), and compute
each instance's sleeper window once per step (``wlo``, ``whi``) for every phase.

Explicit-implicit step n -> n+1 (train position s = s_init + V t):

1. sleepers entering the segment at the front are put in the far-field rest state;
2. sleepers, ballast masses and vehicle DOFs: explicit Taylor predictor
   y += dt v + dt^2/2 a (velocity-Verlet positions);
3. pad forces (Eq. 1a/1c) from the rail's Taylor-predicted state at the sleeper points,
   P = k1 (y_r - y_s) + c1 (dy_r/dt|x - v_s), with dy/dt|x = y_t - V y_r (the pad stays at
   fixed x); scattered through the element shape functions onto the rail;
4. rail: Newmark (gamma, beta) with the constant effective matrix factorised once per
   instance (banded LU, half-bandwidth 3; it holds the absorbing layers' damping, whose
   rows are the only ones where the right-hand side carries its band); the wheels are implicit with it: the contact
   forces solve F_j = H(delta*_j - sum_k S_jk F_k) (Hertz or linear, tensionless) by
   Gauss-Seidel-Newton over the wheels, S being the contact compliance from the precomputed
   unit responses Z, and then u = u* + Z F;
5. sleepers, ballast masses and upper vehicle DOFs: new accelerations from the step's forces,
   velocities by the trapezoidal rule (velocity Verlet); damping forces use predicted velocities,
   except the absorbing layers' damping of sleepers and ballast masses, trapezoidal in the
   new velocity (stable for any rate).

No arithmetic mixes instances, so an instance's numbers do not depend on its batch, its lane
or the thread count. An instance past its last step keeps integrating (its lane-mates may
still run) but its statistics and records are frozen.

Every step checks every integrated state of an instance (rail, sleepers, ballast masses,
vehicle DOFs, contact forces) for non-finite values and for its bound (``lim``, ``xlim``:
tmem.stability.divergence_bounds); the first quantity out of bounds marks the instance
diverged with its step, and its lane phases stop (its lane of the rail solve runs on, alone).
"""

import contextlib
import os
import sys

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

import numpy as np  # noqa: E402
import taichi as ti  # noqa: E402

from .. import laws as _laws  # noqa: E402
from .. import rail as _rail  # noqa: E402
from ..laws import CONTACT_NEWTON_TOL, NODE_SNAP, SLOT_OFFSET  # noqa: E402
from .layout import (  # noqa: E402
    CONTACT_LINEAR, CONTACT_PRESCRIBED, DIV_BALLAST, DIV_FORCE, DIV_RAIL, DIV_SLEEPER,
    DIV_VEHICLE, HB, IIDX, IPARAMS, LANES, LIDX, LIMITS, MAX_WHEELS, NB, PARAMS, PIDX,
    channel_slices, n_channels, n_groups,
)

_initialised: dict = {}

CACHE_BYTES = 1 << 30  # the cap on Taichi's offline cache of compiled kernels [bytes]
# what a TextWrapper's result depends on besides the text
_WRAPPER_SETTINGS = ("width", "initial_indent", "subsequent_indent", "expand_tabs", "tabsize",
                     "replace_whitespace", "fix_sentence_endings", "break_long_words",
                     "drop_whitespace", "break_on_hyphens", "max_lines", "placeholder")


def _memoise_source_wrapping() -> None:
    """Taichi's front end turns the kernels' Python into its IR in every process (the
    offline cache keeps the compiled code, not the IR). For every statement and expression
    it visits it formats a position note (file, line, the source line wrapped at 80 columns
    with a marker under the node), wrapping the same source lines again and again: about
    21 000 notes a run, 0.5 s of the front end's 1.1 s. The wrapped lines are memoised by
    their text here: the same strings that Taichi 1.7.4 computes (its error messages are
    unchanged), about 0.3 s less a run. The memo holds a few thousand lines."""
    from taichi.lang.ast import ast_transformer_utils as au

    base = getattr(au, "TextWrapper", None)
    if base is None or getattr(base, "memoised", False):
        return
    memo: dict = {}

    class MemoisedWrapper(base):
        memoised = True

        def wrap(self, text):
            key = (text, *(getattr(self, k) for k in _WRAPPER_SETTINGS))
            lines = memo.get(key)
            if lines is None:
                lines = memo[key] = tuple(base.wrap(self, text))
            return list(lines)

    au.TextWrapper = MemoisedWrapper


_memoise_source_wrapping()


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
    # Compiled kernels are kept between runs (Taichi's offline cache), one set per batch
    # shape, about 0.75 MB each. Taichi's default cap, 100 MiB, drops a quarter of them (the
    # least recently used) whenever a process leaves more: a few dozen shapes (a sweep, the
    # test suite) then recompile, 10-15 s each. 1 GiB keeps about 1400 shapes.
    extra = dict(offline_cache_max_size_of_files=CACHE_BYTES)
    if os.environ.get("TMEM_TAICHI_CACHE"):  # where compiled kernels are kept between runs
        extra["offline_cache_file_path"] = os.environ["TMEM_TAICHI_CACHE"]
    # ti.init prints "[Taichi] Starting on arch=..." on stdout: keep stdout for results
    with contextlib.redirect_stdout(sys.stderr):
        ti.init(
            arch=ti.cpu, default_fp=ti.f64, default_ip=ti.i32, cpu_max_num_threads=threads,
            # the default splits a parallel loop of < 1024 iterations onto one thread
            make_cpu_multithreading_loop=False, offline_cache=True, debug=debug,
            # Taichi's control-flow-graph pass (store forwarding, dead stores) takes about
            # 60 % of the step kernel's compile time, and LLVM does the same work after it:
            # without it the kernel compiles in 6 s instead of 13-16 s, runs about 9 %
            # faster (tools/ab_kernel.py: 1.09, median of 5 rounds) and gives bitwise the same
            # numbers
            cfg_optimization=False,
            log_level=ti.WARN, **extra,
        )
    _initialised.update(threads=threads, debug=debug)



# ---------------------------------------------------------------------- laws (tmem.laws twins)
@ti.func
def support_force(d, dd, k2, c2, phi, gap, tl):
    """Support force under a sleeper: tmem.laws.support_force (scalars or lane vectors,
    branch-free)."""
    f = phi * (k2 * d + c2 * dd)
    f_tl = ti.select(d > gap, ti.max(0.0, phi * (k2 * (d - gap) + c2 * dd)), 0.0)
    return ti.select(tl != 0, f_tl, f)


# pure arithmetic: the kernels compile the NumPy modules' own functions
pad_force = ti.func(_laws.pad_force)  # the pad in series with the in-element compliance
compliance = ti.func(_rail.compliance_terms)  # in-element compliance g and dg/dr
cubic_bspline = ti.func(_laws.cubic_bspline)  # the gridded rail profile between grid points


@ti.func
def contact_solve(c, s, G, kH, kind, F0):
    """Solve F = H(c - s F) for one wheel in every lane, H tensionless Hertz or linear:
    tmem.laws.contact_solve on lane vectors (kind: an integer lane vector). A lane's Newton
    iterations stop when its own step is small, so that each lane does the scalar law's
    arithmetic, whatever its lane-mates do."""
    lin = kind == CONTACT_LINEAR
    iG = 1.0 / G
    F = ti.min(ti.max(F0, 0.0), c / s)
    todo = ti.cast((c > 0.0) & (lin == 0), ti.i32)  # (comparisons are 1-bit: sum as i32)
    for _ in range(50):
        if todo.sum() == 0:
            break
        q = ti.sqrt(ti.max(c - s * F, 0.0) * iG)
        g = F - q * q * q
        Fn = ti.max(F - g / (1.0 + 1.5 * s * q * iG), 0.0)
        done = ti.abs(Fn - F) <= CONTACT_NEWTON_TOL * (1.0 + F)
        F = ti.select(todo != 0, Fn, F)
        todo = todo & ti.cast(done == 0, ti.i32)
    return ti.select(c > 0.0, ti.select(lin != 0, kH * c / (1.0 + kH * s), F), 0.0)


@ti.func
def sine_irregularity(x, amp, lam):
    """tmem.laws.sine_irregularity."""
    return amp * ti.sin(6.283185307179586 * x / lam)


@ti.func
def slot_of(i, slots):
    """tmem.laws.slot_of."""
    return (i + SLOT_OFFSET * slots) % slots


@ti.func
def snap_to_node(z):
    """tmem.laws.snap_to_nodes: on a node up to round-off is on it (the element ahead);
    scalars or lane vectors."""
    return ti.select(ti.abs(z - ti.round(z)) < NODE_SNAP, ti.round(z), z)


@ti.kernel
def _probe_laws(x: ti.types.ndarray(), out: ti.types.ndarray()):
    """Evaluate the law twins row by row (tests/test_laws.py): x[i] = (d, dd, k2, c2, phi,
    gap, tl, yr, vr, sr, ys, vs, k1, c1, V, g, dg, c, s, G, kH, kind, F0, amp, lam, i, slots,
    z); out[i] = (support, pad, contact, irregularity, slot, snapped z)."""
    for i in range(x.shape[0]):
        out[i, 0] = support_force(x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5],
                                  ti.cast(x[i, 6], ti.i32))
        out[i, 1] = pad_force(x[i, 7], x[i, 8], x[i, 9], x[i, 10], x[i, 11], x[i, 12],
                              x[i, 13], x[i, 14], x[i, 15], x[i, 16])
        out[i, 2] = contact_solve(
            ti.Vector([x[i, 17]] * LANES), ti.Vector([x[i, 18]] * LANES),
            ti.Vector([x[i, 19]] * LANES), ti.Vector([x[i, 20]] * LANES),
            ti.Vector([ti.cast(x[i, 21], ti.i32)] * LANES), ti.Vector([x[i, 22]] * LANES))[0]
        out[i, 3] = sine_irregularity(x[i, 25], x[i, 23], x[i, 24])
        out[i, 4] = ti.cast(slot_of(ti.cast(x[i, 25], ti.i32), ti.cast(x[i, 26], ti.i32)),
                            ti.f64)
        out[i, 5] = snap_to_node(x[i, 27])


@ti.func
def profile_cell(x, x0, inv_dx, n):
    """tmem.laws.profile_cell: the cell and the position in it, clamped inside the grid
    (an out-of-range index would read another instance's row, silently)."""
    t = (x - x0) * inv_dx
    i = ti.min(ti.max(ti.cast(ti.floor(t), ti.i32), 1), n - 3)
    return i, ti.min(ti.max(t - i, 0.0), 1.0)


@ti.kernel
def _probe_profile(x: ti.types.ndarray(), z: ti.types.ndarray(), x0: ti.f64, inv_dx: ti.f64,
                   out: ti.types.ndarray()):
    """The kernels' profile reading (BatchEngine.profile_at) at the track positions x."""
    for k in range(x.shape[0]):
        i, f = profile_cell(x[k], x0, inv_dx, z.shape[0])
        out[k] = cubic_bspline(z[i - 1], z[i], z[i + 1], z[i + 2], f)


def probe_profile(x: np.ndarray, x0: float, dx: float, z: np.ndarray) -> np.ndarray:
    """The kernels' twin of tmem.laws.profile_value (tests/test_laws.py); z: spline
    coefficients."""
    init()
    out = np.zeros(len(x))
    _probe_profile(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(z, dtype=np.float64),
                   float(x0), 1.0 / dx, out)
    return out


@ti.kernel
def _band_lu(a: ti.types.ndarray(dtype=ti.f64, ndim=3)):
    """tmem.rail.band_lu of a stack a (B, n, 7) in place, an instance per task: the same
    operations in the same order, so the same factors."""
    n = a.shape[1]
    for b in range(a.shape[0]):
        for k in range(n):
            inv = 1.0 / a[b, k, HB]
            for i in ti.static(range(1, HB + 1)):
                if k + i < n:
                    lik = a[b, k + i, HB - i] * inv
                    a[b, k + i, HB - i] = lik
                    for j in ti.static(range(1, HB + 1)):
                        if k + j < n:
                            a[b, k + i, HB + j - i] -= lik * a[b, k, HB + j]
            a[b, k, HB] = inv


@ti.kernel
def _band_solve(lu: ti.types.ndarray(dtype=ti.f64, ndim=3),
                y: ti.types.ndarray(dtype=ti.f64, ndim=3)):
    """tmem.rail.band_solve of the right-hand sides y (B, m, n) in place with the factors
    lu (B, n, 7), a right-hand side per task: the same operations (fast math may take a
    row's three products in another order: within an ulp of rail.band_solve)."""
    n = lu.shape[1]
    for b, r in ti.ndrange(y.shape[0], y.shape[1]):
        # the last three results ride in registers (w[0] the row just done)
        w = ti.Vector([0.0, 0.0, 0.0])
        for p in range(n):
            acc = y[b, r, p]
            for i in ti.static(range(1, HB + 1)):
                if p - i >= 0:
                    acc -= lu[b, p, HB - i] * w[i - 1]
            y[b, r, p] = acc
            w = ti.Vector([acc, w[0], w[1]])
        w = ti.Vector([0.0, 0.0, 0.0])
        for pp in range(n):
            p = n - 1 - pp
            acc = y[b, r, p]
            for j in ti.static(range(1, HB + 1)):
                if p + j < n:
                    acc -= lu[b, p, HB + j] * w[j - 1]
            acc *= lu[b, p, HB]
            y[b, r, p] = acc
            w = ti.Vector([acc, w[0], w[1]])


def band_lu_stack(band: np.ndarray) -> np.ndarray:
    """tmem.rail.band_lu of a stack (B, n, 7), bitwise the same, compiled: a batch's
    factorisation is part of its setup."""
    init()
    a = np.array(band, dtype=np.float64, order="C")
    _band_lu(a)
    return a


def band_solve_stack(lu: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """tmem.rail.band_solve with the factors of a stack, lu (B, n, 7), of right-hand sides
    (B, m, n), compiled (within an ulp of it)."""
    init()
    y = np.array(rhs, dtype=np.float64, order="C")
    _band_solve(np.ascontiguousarray(lu, dtype=np.float64), y)
    return y


def probe_laws(x: np.ndarray) -> np.ndarray:
    """The kernels' law twins at the rows of ``x`` (see ``_probe_laws``), shape (n, 6)."""
    init()
    x = np.ascontiguousarray(x, dtype=np.float64)
    out = np.zeros((x.shape[0], 6))
    _probe_laws(x, out)
    return out


@ti.data_oriented
class BatchEngine:
    """Fields for one batch shape. Allocate once per shape and reuse (a new field in a
    template kernel would recompile it).

    Shapes: B instances in G = ceil(B / LANES) groups, n rail DOFs, ns sleeper slots, nd
    vehicle DOFs (nq upper + nw wheels), nv void slots, a ring of nrec recorded rows of the
    channels of ``tmem.engine.layout.CHANNELS`` (column ``col_<name> + k`` of a row; row r
    of the series in ring row r mod nrec), and a ring of nfr frames (the rail's nodal
    deflections and every sleeper slot's sleeper and ballast displacement, at every
    ``frame_every``-th recorded row; frame f in ring slot f mod nfr; nfr = 0: none). The
    rings are drained between chunks of steps (:meth:`drain`), so that their sizes, which
    are compile-time constants, do not depend on the length of the run. Lane-vector fields
    (rail): index [g, p]; scalar fields: index [b] with b = LANES g + l. Rail rows are padded
    by HB zeros at both ends (row p of the matrix is row p + HB of a padded field), so band
    loops need no tests.
    """

    def __init__(self, B, n, ns, nq, nw, nv, nrec, winkler, nfr=0, layer=False, nprof=0):
        init()
        self.threads = _initialised["threads"]  # CPU threads the kernels run on
        G = n_groups(B)
        Bp = G * LANES
        if not 1 <= nw <= MAX_WHEELS:
            raise ValueError(f"a batch takes 1 to {MAX_WHEELS} wheels per vehicle, got {nw}")
        nd = nq + nw
        nv1 = max(nv, 1)
        nch = n_channels(nw, nv1, nq)
        for name, cols in channel_slices(nw, nv1, nq).items():  # compile-time column offsets
            setattr(self, f"col_{name}", cols.start)
        self.shape = (B, n, ns, nq, nw, nv, nrec, winkler, nfr, layer, nprof)
        self.layer = int(bool(layer))
        self.B, self.G, self.Bp = B, G, Bp
        self.n, self.ns, self.nq, self.nw, self.nd, self.nv, self.nch = n, ns, nq, nw, nd, nv1, nch
        self.winkler = int(bool(winkler))
        self.npar, self.nipar, self.nrec, self.nrec1 = len(PARAMS), len(IPARAMS), nrec, max(nrec, 1)
        f64, i32 = ti.f64, ti.i32
        npad = n + 2 * HB
        # shared by the batch (band matrices, unpadded rows)
        # [j][p]: entry j of row p; a row's entries are the members of one cell (constant
        # offsets from the row's address); Ab: the absorbing layers (tmem.rail.layer_bands)
        self.Mb, self.Gb, self.Wb, self.Ab = ([ti.field(f64) for _ in range(NB)] for _ in range(4))
        ti.root.dense(ti.i, n).place(*self.Mb, *self.Gb)
        ti.root.dense(ti.i, n).place(*self.Wb, *self.Ab)
        self.lay_rows = ti.field(i32, shape=())  # rows 0..lay_rows-1 and the last lay_rows
        self.grav = ti.field(f64, shape=n)
        self.fixed = ti.field(i32, shape=n)
        self.wdof = ti.field(i32, shape=nw)
        self.woff = ti.field(f64, shape=nw)
        # rail state of a group, lanes: u, v, a; w1 = a0 u + a2 v + a3 a and
        # w2 = a1 u + a4 v + a5 a (the Newmark history terms); R load; y work vector
        vec = lambda: ti.Vector.field(LANES, f64)  # noqa: E731
        self.u, self.v, self.a, self.w1, self.w2, self.R, self.y = (vec() for _ in range(7))
        ti.root.dense(ti.ij, (G, npad)).place(self.u, self.v, self.a, self.w1, self.w2, self.R,
                                              self.y)
        # the cubics m1_0, m1_2, n1_0, n1_2 of tmem.rail.local_inertia_deflection
        self.lic = ti.field(f64, shape=(4, 4))
        # the band LU of each lane, row by row: the NB entries of a row are the members of
        # one cell (constant offsets from the row's address, one index computation a row)
        self.LU = [ti.Vector.field(LANES, f64) for _ in range(NB)]
        ti.root.dense(ti.ij, (G, n)).place(*self.LU)
        # the wheels' unit responses [k][g, p]: a row's nw values are one cell
        self.Z = [ti.Vector.field(LANES, f64) for _ in range(nw)]
        ti.root.dense(ti.ij, (G, n)).place(*self.Z)
        self.Fv = ti.Vector.field(LANES, f64, shape=(G, nw))
        # per-instance scalars
        self.par = ti.field(f64, shape=(Bp, len(PARAMS)))
        self.parv = ti.Vector.field(LANES, f64, shape=(G, len(PARAMS)))  # par, lanes
        self.ipar = ti.field(i32, shape=(Bp, len(IPARAMS)))
        self.S = ti.Vector.field(LANES, f64, shape=(G, nw, nw))  # contact compliance, lanes
        # sleeper slots, lanes (slot_of(i) is the same in every lane: the sleeper phases
        # run as SIMD over the lanes of a group, sleeper by sleeper)
        names = "ys vs as_ yb vb ab P phi gap".split()
        for nm in names:
            setattr(self, nm, vec())
        self.tl = ti.Vector.field(LANES, i32)
        # the momentum of each pad's in-element field at the last step on its element's
        # deflection DOFs (tmem.rail, "Pads moving through the elements"), and that element
        self.mo0, self.mo2 = vec(), vec()
        self.mel = ti.Vector.field(LANES, i32)
        ti.root.dense(ti.ij, (G, ns)).place(*(getattr(self, nm) for nm in names), self.tl,
                                            self.mo0, self.mo2, self.mel)
        # the sleeper window lo..hi of each instance at the step being taken (group_segment)
        self.wlo = ti.field(i32, shape=Bp)
        self.whi = ti.field(i32, shape=Bp)
        self.vidx = ti.field(i32, shape=(Bp, nv1))
        self.vphi = ti.field(f64, shape=(Bp, nv1))
        self.vgap = ti.field(f64, shape=(Bp, nv1))
        # vehicle, lanes: stiffness and damping rows, 1 / mass, gravity loads; state x, x_t,
        # x_tt and xdp (the predicted velocity; for a wheel, its Newmark predictor); fw the
        # suspension forces on the wheels
        self.Kv, self.Cv = vec(), vec()
        ti.root.dense(ti.ijk, (G, nd, nd)).place(self.Kv, self.Cv)
        self.minv, self.fg, self.x, self.xd, self.xdd, self.xdp = (vec() for _ in range(6))
        ti.root.dense(ti.ij, (G, nd)).place(self.minv, self.fg, self.x, self.xd, self.xdd,
                                            self.xdp)
        self.fw = ti.Vector.field(LANES, f64, shape=(G, nw))
        self.F = ti.field(f64, shape=(Bp, nw))
        self.dstar = ti.field(f64, shape=(Bp, nw))  # wheel compressions without contact force
        self.zw = ti.field(f64, shape=(Bp, nw))  # rail profile under each wheel [m]
        # gridded rail profiles (tmem.irregularity), ipar irr_n points each (0: none)
        self.nprof = nprof
        self.zp = ti.field(f64, shape=(Bp, max(nprof, 1)))
        # statistics and records
        self.fmax = ti.field(f64, shape=(Bp, nw))
        self.fmin = ti.field(f64, shape=(Bp, nw))
        self.dmax = ti.field(f64, shape=Bp)
        self.vmax = ti.field(f64, shape=Bp)
        self.fwin = ti.field(f64, shape=Bp)  # largest contact force near the voids
        self.Fold = ti.field(f64, shape=(Bp, nw))  # the previous step's contact forces
        # divergence bounds: lim [force N, track m]; xlim per vehicle DOF [m or rad]; the
        # step and the value that tripped the bound first
        self.lim = ti.field(f64, shape=(Bp, len(LIMITS)))
        self.xlim = ti.field(f64, shape=(Bp, nd))
        self.div_step = ti.field(i32, shape=Bp)
        self.div_value = ti.field(f64, shape=Bp)
        self.hist = ti.field(f64, shape=(Bp, max(nrec, 1), nch))
        self.nfr = nfr
        # frames only for the B real instances (not the idle lanes that pad the last group)
        self.fr_rail = ti.field(f64, shape=(B, max(nfr, 1), n // 2 if nfr else 1))
        self.fr_ys = ti.field(f64, shape=(B, max(nfr, 1), ns if nfr else 1))
        self.fr_yb = ti.field(f64, shape=(B, max(nfr, 1), ns if nfr else 1))

    def nbytes(self) -> int:
        """Bytes held in this batch's fields."""
        total = 0
        fields = [f for v in vars(self).values() for f in (v if isinstance(v, list) else [v])]
        for f in fields:
            if isinstance(f, ti.Field):
                m = f.n * f.m if isinstance(f, ti.MatrixField) else 1
                total += int(np.prod(f.shape)) * m * (8 if f.dtype == ti.f64 else 4)
        return total

    def rail_deflection(self) -> np.ndarray:
        """Rail DOFs u (relative to the far field), shape (B, n): node-ordered [y, psi]."""
        u = self.u.to_numpy()  # (G, n + 2 HB, LANES)
        return np.moveaxis(u, -1, 1).reshape(self.Bp, -1)[: self.B, HB : HB + self.n]

    # ------------------------------------------------------------------ upload, download
    # One kernel per group of fields, taking NumPy arrays (ndarray arguments): a new batch
    # shape compiles these few kernels, not one from_numpy/to_numpy kernel per field.
    @ti.kernel
    def upload_shared(self, M: ti.types.ndarray(), Gy: ti.types.ndarray(),
                      W: ti.types.ndarray(), A: ti.types.ndarray(), grav: ti.types.ndarray(),
                      fixed: ti.types.ndarray(), wdof: ti.types.ndarray(),
                      woff: ti.types.ndarray(), lay_rows: ti.i32):
        """The batch's band matrices (n, NB), gravity load and fixed DOFs (n), wheel DOFs
        and offsets (nw), absorbing-layer rows."""
        for p in range(self.n):
            for j in ti.static(range(NB)):
                self.Mb[j][p] = M[p, j]
                self.Gb[j][p] = Gy[p, j]
                self.Wb[j][p] = W[p, j]
                self.Ab[j][p] = A[p, j]
            self.grav[p] = grav[p]
            self.fixed[p] = fixed[p]
        for j in range(self.nw):
            self.wdof[j] = wdof[j]
            self.woff[j] = woff[j]
        self.lay_rows[None] = lay_rows

    @ti.kernel
    def upload_rail(self, LU: ti.types.ndarray(), Z: ti.types.ndarray(),
                    u: ti.types.ndarray(), a: ti.types.ndarray(), w1: ti.types.ndarray(),
                    w2: ti.types.ndarray(), Fv: ti.types.ndarray()):
        """Lane-layout arrays: LU (G, n, NB, LANES), Z (G, nw, n, LANES); u, a, w1, w2
        (G, n + 2 HB, LANES), padded rows included; Fv (G, nw, LANES). v, R, y start at 0."""
        for g, p in ti.ndrange(self.G, self.n + 2 * HB):
            for l in ti.static(range(LANES)):
                self.u[g, p][l] = u[g, p, l]
                self.a[g, p][l] = a[g, p, l]
                self.w1[g, p][l] = w1[g, p, l]
                self.w2[g, p][l] = w2[g, p, l]
            self.v[g, p] = ti.Vector([0.0] * LANES)
            self.R[g, p] = ti.Vector([0.0] * LANES)
            self.y[g, p] = ti.Vector([0.0] * LANES)
        self.put_factors(LU, Z)
        for g, k in ti.ndrange(self.G, self.nw):
            for l in ti.static(range(LANES)):
                self.Fv[g, k][l] = Fv[g, k, l]

    @ti.kernel
    def upload_instances(self, par: ti.types.ndarray(), ipar: ti.types.ndarray(),
                         S: ti.types.ndarray(), slots: ti.types.ndarray(),
                         tl: ti.types.ndarray(), vidx: ti.types.ndarray(),
                         vphi: ti.types.ndarray(), vgap: ti.types.ndarray(),
                         Kv: ti.types.ndarray(), Cv: ti.types.ndarray(),
                         veh: ti.types.ndarray(), F: ti.types.ndarray(),
                         lim: ti.types.ndarray(), xlim: ti.types.ndarray()):
        """Per instance b < Bp: par (Bp, n_par), ipar (Bp, n_ipar), S (Bp, nw, nw); slots
        (Bp, 5, ns): ys, yb, as_, phi, gap; tl (Bp, ns); vidx, vphi, vgap (Bp, nv); Kv, Cv
        (Bp, nd, nd); veh (Bp, 5, nd): minv, fg, x, xd, xdd; F (Bp, nw); lim (Bp, 2); xlim
        (Bp, nd).
        Every other state, statistic and record starts at rest / empty."""
        for b in range(self.Bp):
            for k in range(self.npar):
                self.par[b, k] = par[b, k]
            for k in range(self.nipar):
                self.ipar[b, k] = ipar[b, k]
            for j in range(self.nw):
                self.F[b, j] = F[b, j]
                self.Fold[b, j] = F[b, j]
                self.zw[b, j] = 0.0
                self.fmax[b, j] = -ti.math.inf
                self.fmin[b, j] = ti.math.inf
            for k in range(self.nv):
                self.vidx[b, k] = vidx[b, k]
                self.vphi[b, k] = vphi[b, k]
                self.vgap[b, k] = vgap[b, k]
            for r in range(self.nd):
                self.xlim[b, r] = xlim[b, r]
            for k in ti.static(range(len(LIMITS))):
                self.lim[b, k] = lim[b, k]
            self.dmax[b] = -ti.math.inf
            self.vmax[b] = -ti.math.inf
            self.fwin[b] = -ti.math.inf
            self.div_step[b] = 0
            self.div_value[b] = 0.0
            for r, c in ti.ndrange(self.nrec1, self.nch):
                self.hist[b, r, c] = ti.math.nan
        self.put_lanes(par, S)
        for g, r, k in ti.ndrange(self.G, self.nd, self.nd):
            for l in ti.static(range(LANES)):
                self.Kv[g, r, k][l] = Kv[g * LANES + l, r, k]
                self.Cv[g, r, k][l] = Cv[g * LANES + l, r, k]
        for g, r in ti.ndrange(self.G, self.nd):
            for l in ti.static(range(LANES)):
                b = g * LANES + l
                self.minv[g, r][l] = veh[b, 0, r]
                self.fg[g, r][l] = veh[b, 1, r]
                self.x[g, r][l] = veh[b, 2, r]
                self.xd[g, r][l] = veh[b, 3, r]
                self.xdd[g, r][l] = veh[b, 4, r]
            self.xdp[g, r] = ti.Vector([0.0] * LANES)
        for g, j in ti.ndrange(self.G, self.nw):
            self.fw[g, j] = ti.Vector([0.0] * LANES)
        # sleeper slots: one task per group and slot (a lane store rewrites its vector)
        for g, i in ti.ndrange(self.G, self.ns):
            for l in ti.static(range(LANES)):
                b = g * LANES + l
                self.ys[g, i][l] = slots[b, 0, i]
                self.yb[g, i][l] = slots[b, 1, i]
                self.as_[g, i][l] = slots[b, 2, i]
                self.phi[g, i][l] = slots[b, 3, i]
                self.gap[g, i][l] = slots[b, 4, i]
                self.tl[g, i][l] = tl[b, i]
            self.vs[g, i] = ti.Vector([0.0] * LANES)
            self.vb[g, i] = ti.Vector([0.0] * LANES)
            self.ab[g, i] = ti.Vector([0.0] * LANES)
            self.P[g, i] = ti.Vector([0.0] * LANES)
            self.mo0[g, i] = ti.Vector([0.0] * LANES)
            self.mo2[g, i] = ti.Vector([0.0] * LANES)
            self.mel[g, i] = ti.Vector([0] * LANES)

    @ti.func
    def put_lanes(self, par: ti.template(), S: ti.template()):
        """The lane-vector copies of par (Bp, n_par) and S (Bp, nw, nw) (ndarrays)."""
        for g, k in ti.ndrange(self.G, self.npar):
            for l in ti.static(range(LANES)):
                self.parv[g, k][l] = par[g * LANES + l, k]
        for g, j, k in ti.ndrange(self.G, self.nw, self.nw):
            for l in ti.static(range(LANES)):
                self.S[g, j, k][l] = S[g * LANES + l, j, k]

    @ti.func
    def put_factors(self, LU: ti.template(), Z: ti.template()):
        """The rail's factors LU (G, n, NB, LANES) and unit-force responses Z (G, nw, n,
        LANES) (ndarrays) into their lane fields. LU's entry 3 of a row is the inverse of
        U's diagonal (tmem.rail.band_lu); the row's entries 4..6 of U are stored multiplied
        by it, so that the back substitution takes the row after through one multiply-add
        (its chain from row to row is what limits it)."""
        for g, p in ti.ndrange(self.G, self.n):
            for j in ti.static(range(NB)):
                for l in ti.static(range(LANES)):
                    if ti.static(j > HB):
                        self.LU[j][g, p][l] = LU[g, p, j, l] * LU[g, p, HB, l]
                    else:
                        self.LU[j][g, p][l] = LU[g, p, j, l]
            for k in ti.static(range(self.nw)):
                for l in ti.static(range(LANES)):
                    self.Z[k][g, p][l] = Z[g, k, p, l]

    @ti.kernel
    def set_step(self, par: ti.types.ndarray(), LU: ti.types.ndarray(),
                 Z: ti.types.ndarray(), S: ti.types.ndarray()):
        """Change the time step between two advance calls: every instance's float
        parameters par (Bp, n_par) (dt, the Newmark constants, s_init), LU (G, n, NB,
        LANES), Z (G, nw, n, LANES) and S (Bp, nw, nw) at the new step, and the rail's
        Newmark history terms w1, w2 of the state reached, with the new constants."""
        for b in range(self.Bp):
            for k in range(self.npar):
                self.par[b, k] = par[b, k]
        self.put_lanes(par, S)
        self.put_factors(LU, Z)
        for g, p in ti.ndrange(self.G, self.n + 2 * HB):
            for l in ti.static(range(LANES)):
                b = g * LANES + l
                un = self.u[g, p][l]
                vn = self.v[g, p][l]
                an = self.a[g, p][l]
                self.w1[g, p][l] = (par[b, PIDX["a0"]] * un + par[b, PIDX["a2"]] * vn
                                    + par[b, PIDX["a3"]] * an)
                self.w2[g, p][l] = (par[b, PIDX["a1"]] * un + par[b, PIDX["a4"]] * vn
                                    + par[b, PIDX["a5"]] * an)

    @ti.kernel
    def upload_profiles(self, zp: ti.types.ndarray()):
        """The instances' profile spline coefficients zp (Bp, nprof) [m]
        (tmem.laws.spline_coefficients)."""
        for b, k in ti.ndrange(self.Bp, self.nprof):
            self.zp[b, k] = zp[b, k]

    @ti.kernel
    def download(self, stats: ti.types.ndarray(),
                 ipar: ti.types.ndarray(), div_step: ti.types.ndarray()):
        """stats (Bp, 2 nw + 4): fmax, fmin per wheel, dmax, vmax,
        div_value, fwin; ipar (Bp, n_ipar); div_step (Bp,)."""
        for b in range(self.Bp):
            for j in range(self.nw):
                stats[b, j] = self.fmax[b, j]
                stats[b, self.nw + j] = self.fmin[b, j]
            stats[b, 2 * self.nw] = self.dmax[b]
            stats[b, 2 * self.nw + 1] = self.vmax[b]
            stats[b, 2 * self.nw + 2] = self.div_value[b]
            stats[b, 2 * self.nw + 3] = self.fwin[b]
            for k in range(self.nipar):
                ipar[b, k] = self.ipar[b, k]
            div_step[b] = self.div_step[b]

    @ti.kernel
    def drain(self, hist: ti.types.ndarray(), fr_rail: ti.types.ndarray(),
              fr_ys: ti.types.ndarray(), fr_yb: ti.types.ndarray()):
        """Copy the rings out and clear them (NaN: a row that a diverged instance no longer
        writes reads NaN): hist (Bp, nrec, nch); fr_rail (B, nfr, n / 2), fr_ys and fr_yb
        (B, nfr, ns), unused without frames."""
        for b, r in ti.ndrange(self.Bp, self.nrec1):
            for c in range(self.nch):
                hist[b, r, c] = self.hist[b, r, c]
                self.hist[b, r, c] = ti.math.nan
        if ti.static(self.nfr > 0):
            for b, f in ti.ndrange(self.B, self.nfr):
                for k in range(self.n // 2):
                    fr_rail[b, f, k] = self.fr_rail[b, f, k]
                for k in range(self.ns):
                    fr_ys[b, f, k] = self.fr_ys[b, f, k]
                    fr_yb[b, f, k] = self.fr_yb[b, f, k]

    # ------------------------------------------------------------------ helpers
    @ti.func
    def shape_y(self, xi, h, inv_h, phi, c):
        """Deflection shape functions N0..N3 of the interdependent element (see tmem.rail)
        and their r-derivatives D0..D3 at local coordinate xi (a scalar or a lane vector);
        inv_h = 1 / h, c = 1 / (1 + phi)."""
        x2 = xi * xi
        x3 = x2 * xi
        return (c * (2 * x3 - 3 * x2 - phi * xi + 1 + phi),
                c * h * (x3 - (2 + phi / 2) * x2 + (1 + phi / 2) * xi),
                c * (-2 * x3 + 3 * x2 + phi * xi),
                c * h * (x3 - (1 - phi / 2) * x2 - (phi / 2) * xi),
                c * inv_h * (6 * x2 - 6 * xi - phi),
                c * (3 * x2 - (4 + phi) * xi + (1 + phi / 2)),
                c * inv_h * (-6 * x2 + 6 * xi + phi),
                c * (3 * x2 - (2 - phi) * xi - phi / 2))

    @ti.func
    def phase_values(self, xi, h, inv_h, phi, c, EI, kGA, cf):
        """What a pad at element coordinate xi needs of its element (lane vectors): the
        shape functions N0..N3, D0..D3 (shape_y), the in-element compliance g, dg
        (tmem.rail.compliance_terms) and the cubics m1_0, m1_2, n1_0, n1_2 of the inertia of
        its in-element field (coefficients cf, tmem.rail.local_inertia_deflection)."""
        N0, N1, N2, N3, D0, D1, D2, D3 = self.shape_y(xi, h, inv_h, phi, c)
        gl, dgl = compliance(xi, h, EI, kGA)
        mp = [ti.Vector([cf[k][3]] * LANES) for k in ti.static(range(4))]
        for kd in ti.static(range(2, -1, -1)):
            for k in ti.static(range(4)):
                mp[k] = mp[k] * xi + cf[k][kd]
        return N0, N1, N2, N3, D0, D1, D2, D3, gl, dgl, mp[0], mp[1], mp[2], mp[3]

    @ti.func
    def layer_rate(self, b, r):
        """Absorbing-layer damping rate alpha(r) [1/s] (tmem.rail.absorbing_rate) at r (a
        lane vector), with instance b's layers. The cube (tmem.rail.layer_profile) by
        multiplications; another power lane by lane: a vector pow may take another path
        when any lane is special, and then a lane's bits would depend on its lane-mates."""
        L = self.par[b, PIDX["lay_len"]]
        depth = ti.max(ti.max(self.par[b, PIDX["r_rear"]] + L - r,
                              r - (self.par[b, PIDX["r_front"]] - L)), 0.0)
        x = ti.min(depth / L, 1.0)
        power = self.par[b, PIDX["lay_pow"]]
        px = x * x * x
        if power != 3.0:
            for l in ti.static(range(LANES)):
                px[l] = ti.pow(x[l], power)
        return ti.select(depth > 0.0, self.par[b, PIDX["lay_rate"]] * px, 0.0)

    @ti.func
    def profile_at(self, b, x):
        """Instance b's gridded rail profile [m] at track position x (tmem.laws.profile_value)."""
        i, f = profile_cell(x, self.par[b, PIDX["irr_x0"]], self.par[b, PIDX["irr_inv_dx"]],
                            self.ipar[b, IIDX["irr_n"]])
        return cubic_bspline(self.zp[b, i - 1], self.zp[b, i], self.zp[b, i + 1],
                             self.zp[b, i + 2], f)

    @ti.func
    def finite(self, x):
        """x is neither NaN nor infinite, by its exponent bits (fast math may fold a
        comparison with NaN)."""
        return (ti.bit_cast(x, ti.i64) >> 52) & 0x7FF != 0x7FF

    @ti.func
    def bounded(self, x, bound):
        return self.finite(x) and ti.abs(x) < bound

    @ti.func
    def trip(self, b, what, n, value):
        """Mark instance b diverged at step n + 1 by quantity ``what`` (first trip wins);
        its lane phases stop and its statistics and records freeze."""
        if self.ipar[b, IIDX["diverged"]] == 0 and n < self.ipar[b, IIDX["n_total"]]:
            self.ipar[b, IIDX["diverged"]] = what
            self.div_step[b] = n + 1
            self.div_value[b] = value

    @ti.func
    def slot(self, i):
        return slot_of(i, self.ns)

    @ti.func
    def group_position(self, g, n):
        """Train positions s1 of the lanes of group g after step n (a lane vector): the one
        source of the sleeper phases' positions."""
        return self.lane_vector(g, "s_init") + self.lane_vector(g, "V") * (
            ti.cast(n + 1, ti.f64) * self.par[g * LANES, PIDX["dt"]])

    @ti.func
    def group_segment(self, g, n):
        """Sleepers lo..hi inside the truncated segment of each lane of group g at step n + 1
        (train positions s1), into wlo, whi: computed once per step, as lane vectors, so
        every phase and every lane sees the same window."""
        b0 = g * LANES
        s1 = self.group_position(g, n)
        Ls = self.lane_vector(g, "Ls")
        r_front = self.par[b0, PIDX["r_front"]]
        lo = ti.cast(ti.floor((s1 + self.par[b0, PIDX["r_rear"]]) / Ls), ti.i32) + 1
        hi = ti.cast(ti.floor((s1 + r_front) / Ls), ti.i32)
        hi -= ti.select(hi * Ls - s1 >= r_front, 1, 0)
        for l in ti.static(range(LANES)):
            b = b0 + l
            if self.ipar[b, IIDX["sleepers"]] == 0:
                self.wlo[b] = 0
                self.whi[b] = -1
            else:
                self.wlo[b] = lo[l]
                self.whi[b] = hi[l]

    @ti.func
    def s_at(self, b, n):
        return self.par[b, PIDX["s_init"]] + self.par[b, PIDX["V"]] * (
            ti.cast(n, ti.f64) * self.par[b, PIDX["dt"]])

    # ------------------------------------------------------------------ per-lane phases
    @ti.func
    def lane_predict(self, g, l, n):
        """Step 1 for instance b = lane l of group g: sleepers entering the segment."""
        b = g * LANES + l
        lo = self.wlo[b]
        hi = self.whi[b]
        hprev = self.ipar[b, IIDX["hi_prev"]]
        for i in range(ti.max(hprev + 1, lo), hi + 1):
            sl = self.slot(i)
            self.ys[g, sl][l] = self.par[b, PIDX["ys_far"]]
            self.vs[g, sl][l] = 0.0
            self.as_[g, sl][l] = 0.0
            self.yb[g, sl][l] = self.par[b, PIDX["yb_far"]]
            self.vb[g, sl][l] = 0.0
            self.ab[g, sl][l] = 0.0
            ph = 1.0
            gp = 0.0
            tl = self.ipar[b, IIDX["tensionless"]]
            for k in range(self.ipar[b, IIDX["nvoid"]]):
                if self.vidx[b, k] == i:
                    ph = self.vphi[b, k]
                    gp = self.vgap[b, k]
                    tl = 1
            self.phi[g, sl][l] = ph
            self.gap[g, sl][l] = gp
            self.tl[g, sl][l] = tl
        if hi > hprev:
            self.ipar[b, IIDX["hi_prev"]] = hi

    @ti.func
    def group_running(self, g):
        """The lanes of group g that have not diverged (a lane vector of 0 / 1)."""
        run = ti.Vector([0] * LANES)
        for l in ti.static(range(LANES)):
            if self.ipar[g * LANES + l, IIDX["diverged"]] == 0:
                run[l] = 1
        return run

    @ti.func
    def group_vehicle_predict(self, g, run):
        """The vehicle's part of steps 2-3 for the lanes run of group g: Taylor predictor of
        all DOFs, suspension forces on the wheels."""
        dt = self.par[g * LANES, PIDX["dt"]]
        half = 0.5 * dt * dt
        on = run != 0
        nd = self.nd
        for k in range(nd):
            xd = self.xd[g, k]
            xdd = self.xdd[g, k]
            self.xdp[g, k] = ti.select(on, xd + dt * xdd, self.xdp[g, k])
            self.x[g, k] = ti.select(on, self.x[g, k] + dt * xd + half * xdd, self.x[g, k])
        for j in range(self.nw):
            r = self.nq + j
            f = self.fg[g, r]
            for k in range(nd):
                f -= self.Kv[g, r, k] * self.x[g, k] + self.Cv[g, r, k] * self.xdp[g, k]
            self.fw[g, j] = ti.select(on, f, self.fw[g, j])

    @ti.func
    def lane_vector(self, g, name: ti.template()):
        """The float parameter ``name`` of the LANES instances of group g, as a lane vector."""
        return self.parv[g, PIDX[name]]

    @ti.func
    def group_window(self, g):
        """Sleeper windows of the lanes of group g (wlo, whi as lane vectors), the lanes
        whose sleeper phases run (not diverged), and the union LO..HI of the running lanes'
        windows (empty: LO > HI)."""
        lo = ti.Vector([0] * LANES)
        hi = ti.Vector([0] * LANES)
        run = self.group_running(g)
        LO = 1 << 30
        HI = -(1 << 30)
        for l in ti.static(range(LANES)):
            b = g * LANES + l
            lo[l] = self.wlo[b]
            hi[l] = self.whi[b]
            if run[l] != 0 and lo[l] <= hi[l]:
                LO = ti.min(LO, lo[l])
                HI = ti.max(HI, hi[l])
        return lo, hi, run, LO, HI

    @ti.func
    def group_predict(self, g, n):
        """Steps 2-3 for the sleepers of group g, SIMD over its lanes: phase by phase, sleeper
        by sleeper of the union of the lanes' windows (a lane takes the results only inside
        its own window), Taylor predictor of sleepers and ballast masses, pad forces from the
        rail's predicted state (gathered per lane), scattered onto the rail's load per lane."""
        b0 = g * LANES
        dt = self.par[b0, PIDX["dt"]]
        half = 0.5 * dt * dt
        # batch-wide (mesh and rail section are part of the batch's structure)
        h = self.par[b0, PIDX["h"]]
        phi_r = self.par[b0, PIDX["phi"]]
        r_rear = self.par[b0, PIDX["r_rear"]]
        EI = self.par[b0, PIDX["EI"]]
        kGA = self.par[b0, PIDX["kGA"]]
        inv_h = self.par[b0, PIDX["inv_h"]]
        cphi = self.par[b0, PIDX["cphi"]]
        n_el = self.ipar[b0, IIDX["n_elem"]]
        # per lane
        V = self.lane_vector(g, "V")
        Ls = self.lane_vector(g, "Ls")
        k1 = self.lane_vector(g, "k1")
        c1 = self.lane_vector(g, "c1")
        yr_far = self.lane_vector(g, "yr_far")
        li = self.lane_vector(g, "li")
        li_len = self.par[b0, PIDX["li_len"]]
        r_front = self.par[b0, PIDX["r_front"]]
        idt = ti.select(n > 0, 1.0 / dt, 0.0)
        inv_li = 1.0 / li_len
        li_rear = r_rear + (li_len + h)  # the tapers' inner edges (tmem.rail.RailMesh)
        li_front = r_front - (li_len + h)
        liv = li * V * inv_h
        cf = [[self.lic[k, kd] for kd in ti.static(range(4))] for k in ti.static(range(4))]
        s1 = self.group_position(g, n)
        lo, hi, run, LO, HI = self.group_window(g)
        # the phases: with a spacing of p / q elements (xi_p, xi_q, the same in every lane of
        # a batch: batch.structure_key), sleeper i = q m + r is at element coordinate
        # z_r + m p, z_r that of sleeper r: the sleepers run phase by phase, each phase's
        # values from the lane's own position alone (a lane's numbers do not depend on its
        # lane-mates). Without phases (q = 0) each lane evaluates its own sleepers.
        q = self.ipar[b0, IIDX["xi_q"]]
        pq = self.ipar[b0, IIDX["xi_p"]]
        qq = ti.max(q, 1)
        for rp in range(qq):
            zr = snap_to_node((rp * Ls - s1 - r_rear) * inv_h)
            er = ti.cast(ti.floor(zr), ti.i32)
            phv = self.phase_values(zr - er, h, inv_h, phi_r, cphi, EI, kGA, cf)
            first = LO + (rp - LO + SLOT_OFFSET * qq) % qq  # the phase's first sleeper >= LO
            count = 0  # the phase's sleepers in LO..HI (none in an empty window, LO > HI)
            if first <= HI:
                count = (HI - first) // qq + 1
            for t in range(count):
                i = first + t * qq
                sl = self.slot(i)
                act = run & (i >= lo) & (i <= hi)
                vs = self.vs[g, sl]
                as_ = self.as_[g, sl]
                vsp = vs + dt * as_
                ys = self.ys[g, sl] + dt * vs + half * as_
                yb = self.yb[g, sl] + dt * self.vb[g, sl] + half * self.ab[g, sl]
                e = er + (i - rp) // qq * pq
                N0, N1, N2, N3, D0, D1, D2, D3 = (phv[0], phv[1], phv[2], phv[3], phv[4], phv[5],
                                                  phv[6], phv[7])
                gl, dgl, m0, m2, n0, n2 = phv[8], phv[9], phv[10], phv[11], phv[12], phv[13]
                # lanes that evaluate their own sleeper: no phases, or a sleeper of their
                # window on an end node of the segment (on the front one its element is the
                # one behind it); outside its window a lane only reads the rail (its results
                # are not taken)
                own = ti.cast((e < 0) | (e > n_el - 1), ti.i32) & ti.cast(act != 0, ti.i32)
                if q == 0:
                    own = ti.Vector([1] * LANES)
                e = ti.min(ti.max(e, 0), n_el - 1)
                if own.sum() > 0:
                    # on a node up to round-off: always the element ahead
                    # (tmem.laws.snap_to_nodes)
                    z = snap_to_node((i * Ls - s1 - r_rear) * inv_h)
                    eo = ti.min(ti.max(ti.cast(ti.floor(z), ti.i32), 0), n_el - 1)
                    o = self.phase_values(z - eo, h, inv_h, phi_r, cphi, EI, kGA, cf)
                    w = own != 0
                    e = ti.select(w, eo, e)
                    N0, N1, N2, N3 = (ti.select(w, o[0], N0), ti.select(w, o[1], N1),
                                      ti.select(w, o[2], N2), ti.select(w, o[3], N3))
                    D0, D1, D2, D3 = (ti.select(w, o[4], D0), ti.select(w, o[5], D1),
                                      ti.select(w, o[6], D2), ti.select(w, o[7], D3))
                    gl, dgl = ti.select(w, o[8], gl), ti.select(w, o[9], dgl)
                    m0, m2, n0, n2 = (ti.select(w, o[10], m0), ti.select(w, o[11], m2),
                                      ti.select(w, o[12], n0), ti.select(w, o[13], n2))
                # the inertia of the pad's in-element field moving through the element
                # (tmem.rail, "Pads moving through the elements"), per unit pad force P (it
                # does not depend on P, so it is off the critical path): momentum
                # mu_a = -w (V / h) m1_a on the element's deflection DOFs a = 0, 2, load
                # (N_a - mu_a / dt + w (V / h) V n1_a) P minus the last step's momentum / dt;
                # w falls to 0 at the clamped ends
                r = i * Ls - s1
                depth = ti.max(ti.max(li_rear - r, r - li_front), 0.0)
                xl = ti.min(depth * inv_li, 1.0)
                wq = liv * (1.0 - xl * xl * xl)
                mu0 = -wq * m0
                mu2 = -wq * m2
                K0 = N0 - idt * mu0 + wq * V * n0
                K2 = N2 - idt * mu2 + wq * V * n2
                # the last step's momentum: here if the pad was in this element, else on its
                # last element (the scatter below)
                mo0 = self.mo0[g, sl]
                mo2 = self.mo2[g, sl]
                mel = self.mel[g, sl]
                same = mel == e
                # the rail's state at the element's 4 DOFs, gathered per lane (loads only: the
                # arithmetic is the same instructions for every lane)
                U0 = ti.Vector([0.0] * LANES)
                U1 = ti.Vector([0.0] * LANES)
                U2 = ti.Vector([0.0] * LANES)
                U3 = ti.Vector([0.0] * LANES)
                W0 = ti.Vector([0.0] * LANES)
                W1 = ti.Vector([0.0] * LANES)
                W2 = ti.Vector([0.0] * LANES)
                W3 = ti.Vector([0.0] * LANES)
                A0 = ti.Vector([0.0] * LANES)
                A1 = ti.Vector([0.0] * LANES)
                A2 = ti.Vector([0.0] * LANES)
                A3 = ti.Vector([0.0] * LANES)
                for l in ti.static(range(LANES)):
                    p0 = 2 * e[l] + HB
                    U0[l] = self.u[g, p0][l]
                    U1[l] = self.u[g, p0 + 1][l]
                    U2[l] = self.u[g, p0 + 2][l]
                    U3[l] = self.u[g, p0 + 3][l]
                    W0[l] = self.v[g, p0][l]
                    W1[l] = self.v[g, p0 + 1][l]
                    W2[l] = self.v[g, p0 + 2][l]
                    W3[l] = self.v[g, p0 + 3][l]
                    A0[l] = self.a[g, p0][l]
                    A1[l] = self.a[g, p0 + 1][l]
                    A2[l] = self.a[g, p0 + 2][l]
                    A3[l] = self.a[g, p0 + 3][l]
                # Taylor predictor of the rail there
                V0 = W0 + dt * A0
                V1 = W1 + dt * A1
                V2 = W2 + dt * A2
                V3 = W3 + dt * A3
                U0 = U0 + dt * W0 + half * A0
                U1 = U1 + dt * W1 + half * A1
                U2 = U2 + dt * W2 + half * A2
                U3 = U3 + dt * W3 + half * A3
                yr = yr_far + N0 * U0 + N1 * U1 + N2 * U2 + N3 * U3
                sr = D0 * U0 + D1 * U1 + D2 * U2 + D3 * U3
                vr = N0 * V0 + N1 * V1 + N2 * V2 + N3 * V3
                # Eq. 1a/1c at the rail point w = N u - g P (the pad in series with the rail's
                # in-element compliance g: exact statics; tmem.laws.pad_force)
                P = pad_force(yr, vr, sr, ys, vsp, k1, c1, V, gl, dgl)
                pt0 = mu0 * P
                pt2 = mu2 * P
                F0 = K0 * P + ti.select(same, idt * mo0, 0.0)
                F1 = N1 * P
                F2 = K2 * P + ti.select(same, idt * mo2, 0.0)
                F3 = N3 * P
                on = act != 0
                self.mo0[g, sl] = ti.select(on, pt0, mo0)
                self.mo2[g, sl] = ti.select(on, pt2, mo2)
                self.mel[g, sl] = ti.select(on, e, mel)
                self.ys[g, sl] = ti.select(on, ys, self.ys[g, sl])
                self.yb[g, sl] = ti.select(on, yb, self.yb[g, sl])
                self.P[g, sl] = ti.select(on, P, self.P[g, sl])
                for l in ti.static(range(LANES)):
                    if act[l] != 0:
                        p0 = 2 * e[l] + HB
                        self.R[g, p0][l] = self.R[g, p0][l] - F0[l]
                        self.R[g, p0 + 1][l] = self.R[g, p0 + 1][l] - F1[l]
                        self.R[g, p0 + 2][l] = self.R[g, p0 + 2][l] - F2[l]
                        self.R[g, p0 + 3][l] = self.R[g, p0 + 3][l] - F3[l]
                        if same[l] == 0:
                            pe = 2 * mel[l] + HB
                            self.R[g, pe][l] = self.R[g, pe][l] - idt * mo0[l]
                            self.R[g, pe + 2][l] = self.R[g, pe + 2][l] - idt * mo2[l]

    @ti.func
    def group_correct(self, g, n):
        """Step 5 for the sleepers and ballast masses of group g, SIMD over its lanes: new
        accelerations from the step's pad forces (velocity Verlet), the
        trapezoidal velocities (absorbing layers' damping implicit)."""
        b0 = g * LANES
        dt = self.par[b0, PIDX["dt"]]
        k2 = self.lane_vector(g, "k2")
        c2 = self.lane_vector(g, "c2")
        k3 = self.lane_vector(g, "k3")
        c3 = self.lane_vector(g, "c3")
        kbs = self.lane_vector(g, "kbs")
        cbs = self.lane_vector(g, "cbs")
        ms_inv = self.lane_vector(g, "ms_inv")
        mb_inv = self.lane_vector(g, "mb_inv")
        Ls = self.lane_vector(g, "Ls")
        gs = self.lane_vector(g, "gs")
        gb = self.lane_vector(g, "gb")
        yb_far = self.lane_vector(g, "yb_far")
        s1 = self.group_position(g, n)
        lo, hi, run, LO, HI = self.group_window(g)
        ns = self.ns
        zero = ti.Vector([0.0] * LANES)
        # the sleepers' and ballast masses' bounds: the largest |y| and the sum of y (NaN and
        # inf propagate through it) of each lane over its window
        ys_max = zero
        ys_sum = zero
        yb_max = zero
        yb_sum = zero
        # one pass in increasing i: the left neighbour's predicted ballast velocity is carried
        # from its own iteration (its vb, ab are already new), the right one is not yet new
        vbp_left = zero
        for i in range(LO, HI + 1):
            sl = self.slot(i)
            act = run & (i >= lo) & (i <= hi)
            on = act != 0
            vs0 = self.vs[g, sl]
            as0 = self.as_[g, sl]
            vb0 = self.vb[g, sl]
            ab0 = self.ab[g, sl]
            ys = self.ys[g, sl]
            yb = self.yb[g, sl]
            vsp = vs0 + dt * as0
            vbp = vb0 + dt * ab0
            f = support_force(ys - yb, vsp - vbp, k2, c2, self.phi[g, sl],
                              self.gap[g, sl], self.tl[g, sl])
            asn = (self.P[g, sl] - f + gs) * ms_inv
            sll = sl - 1
            if sll < 0:
                sll = ns - 1
            slr = sl + 1
            if slr == ns:
                slr = 0
            left = i > lo
            right = i < hi
            ybl = ti.select(left, self.yb[g, sll], yb_far)
            vbl = ti.select(left, vbp_left, zero)
            ybr = ti.select(right, self.yb[g, slr], yb_far)
            vbr = ti.select(right, self.vb[g, slr] + dt * self.ab[g, slr], zero)
            vbp_left = vbp
            # Eq. 1d: support, subgrade, shear coupling to the neighbouring ballast masses
            fb = f - k3 * yb - c3 * vbp - kbs * (2 * yb - ybl - ybr) - cbs * (2 * vbp - vbl - vbr) + gb
            abn = fb * mb_inv
            ysm = ti.select(on, ys, zero)
            ybm = ti.select(on, yb, zero)
            ys_max = ti.max(ys_max, ti.abs(ysm))
            ys_sum += ysm
            yb_max = ti.max(yb_max, ti.abs(ybm))
            yb_sum += ybm
            # in an absorbing layer the sleeper and the ballast mass are damped at the rail's
            # rate alpha too (mass-proportional, tmem.rail), trapezoidal in the new velocity:
            # v1 = v0 + dt/2 (a0 + a* - alpha v1), stable for any alpha dt
            alpha = zero
            if ti.static(self.layer):
                alpha = self.layer_rate(b0, i * Ls - s1)
            q = 1.0 / (1.0 + 0.5 * dt * alpha)
            vs1 = (vs0 + 0.5 * dt * (as0 + asn)) * q
            vb1 = (vb0 + 0.5 * dt * (ab0 + abn)) * q
            self.vs[g, sl] = ti.select(on, vs1, vs0)
            self.as_[g, sl] = ti.select(on, asn - alpha * vs1, as0)
            self.vb[g, sl] = ti.select(on, vb1, vb0)
            self.ab[g, sl] = ti.select(on, abn - alpha * vb1, ab0)
        for l in range(LANES):
            b = b0 + l
            if run[l] != 0:
                dlim = self.lim[b, LIDX["track"]]
                if not (self.finite(ys_sum[l]) and ys_max[l] < dlim):
                    self.trip(b, DIV_SLEEPER, n, ys_max[l] if self.finite(ys_max[l]) else ys_sum[l])
                if not (self.finite(yb_sum[l]) and yb_max[l] < dlim):
                    self.trip(b, DIV_BALLAST, n, yb_max[l] if self.finite(yb_max[l]) else yb_sum[l])

    @ti.func
    def lane_contact(self, g, l, n):
        """Step 4b for instance b = lane l of group g: the wheels' compressions without
        contact force (the wheels are implicit with the rail), for group_contact; a
        prescribed load's forces."""
        b = g * LANES + l
        nq = self.nq
        nw = self.nw
        a0 = self.par[b, PIDX["a0"]]
        amp = self.par[b, PIDX["amp"]]
        lam = self.par[b, PIDX["lam"]]
        yr_far = self.par[b, PIDX["yr_far"]]
        kind = self.ipar[b, IIDX["contact"]]
        s1 = self.s_at(b, n + 1)
        if kind == CONTACT_PRESCRIBED:
            for j in range(nw):
                self.F[b, j] = self.fg[g, nq + j][l]
                self.Fv[g, j][l] = self.F[b, j]
        else:
            for j in range(nw):
                r = nq + j
                # x holds the Taylor prediction x_n + dt v + dt^2/2 a, so the Newmark
                # predictor is x - a / a0; then u_w = u_w* - F / (a0 m_w)
                ustar = self.x[g, r][l] + (self.fw[g, j][l] * self.minv[g, r][l]
                                           - self.xdd[g, r][l]) / a0
                self.xdp[g, r][l] = ustar
                irr = 0.0
                if amp != 0.0:
                    irr = sine_irregularity(s1 - self.woff[j], amp, lam)
                if ti.static(self.nprof > 0):
                    if self.ipar[b, IIDX["irr_n"]] > 0:
                        irr += self.profile_at(b, s1 - self.woff[j])
                self.zw[b, j] = irr
                self.dstar[b, j] = ustar - (self.y[g, self.wdof[j] + HB][l] + yr_far) - irr

    @ti.func
    def group_contact(self, g):
        """Step 4b for the lanes of group g that solve contact (neither diverged nor
        prescribed): the contact forces by Gauss-Seidel over the wheels from the
        compressions of lane_contact, each wheel's law solved in all lanes at once
        (contact_solve); a lane stops sweeping when its own largest change is small, as
        alone."""
        b0 = g * LANES
        Gv = self.lane_vector(g, "G")
        kHv = self.lane_vector(g, "kH")
        kind = ti.Vector([0] * LANES)
        todo = ti.Vector([0] * LANES)
        for l in ti.static(range(LANES)):
            b = b0 + l
            kind[l] = self.ipar[b, IIDX["contact"]]
            if self.ipar[b, IIDX["diverged"]] == 0 and kind[l] != CONTACT_PRESCRIBED:
                todo[l] = 1
        run = todo
        nw = self.nw
        for _sweep in range(30):
            if todo.sum() == 0:
                break
            change = ti.Vector([0.0] * LANES)
            for j in range(nw):
                c = ti.Vector([0.0] * LANES)
                for l in ti.static(range(LANES)):
                    c[l] = self.dstar[b0 + l, j]
                for k in range(nw):
                    if k != j:
                        c -= self.S[g, j, k] * self.Fv[g, k]
                Fn = contact_solve(c, self.S[g, j, j], Gv, kHv, kind, self.Fv[g, j])
                change = ti.max(change, ti.abs(Fn - self.Fv[g, j]))
                self.Fv[g, j] = ti.select(todo != 0, Fn, self.Fv[g, j])
            todo = todo & ti.cast(change > 1e-7, ti.i32)
            if nw == 1:
                break
        for l in ti.static(range(LANES)):
            if run[l] != 0:
                for j in range(nw):
                    self.F[b0 + l, j] = self.Fv[g, j][l]

    @ti.func
    def lane_wheels(self, g, l):
        """Step 5 for the wheels of instance b = lane l of group g: their Newmark update from
        the contact forces."""
        b = g * LANES + l
        a0 = self.par[b, PIDX["a0"]]
        a6 = self.par[b, PIDX["a6"]]
        a7 = self.par[b, PIDX["a7"]]
        if self.ipar[b, IIDX["contact"]] != CONTACT_PRESCRIBED:
            for j in range(self.nw):
                r = self.nq + j
                minv = self.minv[g, r][l]
                un = self.xdp[g, r][l] - self.F[b, j] * minv / a0
                an = (self.fw[g, j][l] - self.F[b, j]) * minv
                xd = self.xd[g, r][l] + a6 * self.xdd[g, r][l] + a7 * an
                self.xd[g, r][l] = xd
                self.xdd[g, r][l] = an
                self.x[g, r][l] = un
                self.xdp[g, r][l] = xd

    @ti.func
    def group_vehicle_correct(self, g, run):
        """Step 5 for the upper vehicle DOFs of the lanes run of group g: new accelerations
        (velocity Verlet, damping at the predicted velocities), trapezoidal velocities."""
        dt = self.par[g * LANES, PIDX["dt"]]
        on = run != 0
        nd = self.nd
        for r in range(self.nq):
            f = self.fg[g, r]
            for k in range(nd):
                f -= self.Kv[g, r, k] * self.x[g, k] + self.Cv[g, r, k] * self.xdp[g, k]
            an = f * self.minv[g, r]
            xdd = self.xdd[g, r]
            self.xd[g, r] = ti.select(on, self.xd[g, r] + 0.5 * dt * (xdd + an), self.xd[g, r])
            self.xdd[g, r] = ti.select(on, an, xdd)

    @ti.func
    def lane_correct(self, g, l, n):
        """Divergence checks, statistics and records of instance b = lane l of group g
        (after lane_wheels, group_vehicle_correct and group_correct)."""
        b = g * LANES + l
        nq = self.nq
        nw = self.nw
        nd = self.nd
        kind = self.ipar[b, IIDX["contact"]]
        s1 = self.s_at(b, n + 1)
        lo = self.wlo[b]
        hi = self.whi[b]
        for j in range(nw):
            if not self.bounded(self.F[b, j], self.lim[b, LIDX["force"]]):
                self.trip(b, DIV_FORCE, n, self.F[b, j])
        for k in range(nd):
            if not self.bounded(self.x[g, k][l], self.xlim[b, k]):
                self.trip(b, DIV_VEHICLE, n, self.x[g, k][l])
        # statistics and records over the passage
        rec_start = self.ipar[b, IIDX["rec_start"]]
        if n + 1 >= rec_start and n < self.ipar[b, IIDX["n_total"]] and \
                self.ipar[b, IIDX["diverged"]] == 0:
            yr_far = self.par[b, PIDX["yr_far"]]
            nv = self.ipar[b, IIDX["nvoid"]]
            win_lo = self.par[b, PIDX["win_lo"]]
            win_hi = self.par[b, PIDX["win_hi"]]
            s0 = self.s_at(b, n)
            for j in range(nw):
                Fj = self.F[b, j]
                dj = self.u[g, self.wdof[j] + HB][l] + yr_far
                xw = s1 - self.woff[j]
                if xw >= win_lo and xw <= win_hi:
                    self.fwin[b] = ti.max(self.fwin[b], Fj)
                # an edge of the window passed in this step: the force there, linear between
                # the steps (else the largest force near the voids misses up to a step's rise
                # of the force at the edge: a first-order error in dt)
                if n >= rec_start and win_lo <= win_hi:  # no window: win_lo > win_hi
                    xp = s0 - self.woff[j]
                    for edge in ti.static((win_lo, win_hi)):
                        if xp < edge and edge <= xw:
                            Fe = self.Fold[b, j] + (Fj - self.Fold[b, j]) * (edge - xp) / (xw - xp)
                            self.fwin[b] = ti.max(self.fwin[b], Fe)
                self.fmax[b, j] = ti.max(self.fmax[b, j], Fj)
                self.fmin[b, j] = ti.min(self.fmin[b, j], Fj)
                self.dmax[b] = ti.max(self.dmax[b], dj)
            for k in range(nv):
                i = self.vidx[b, k]
                if i >= lo and i <= hi:
                    self.vmax[b] = ti.max(self.vmax[b], self.ys[g, self.slot(i)][l])
            m = n + 1 - rec_start
            rec_every = self.ipar[b, IIDX["rec_every"]]
            if m % rec_every == 0:
                row = m // rec_every
                if ti.static(self.nrec > 0):
                    rr = row % self.nrec1
                    for j in range(nw):
                        dj = self.u[g, self.wdof[j] + HB][l] + yr_far
                        self.hist[b, rr, self.col_contact_force + j] = self.F[b, j]
                        self.hist[b, rr, self.col_rail_deflection + j] = dj
                        xw = dj
                        if kind != CONTACT_PRESCRIBED:
                            xw = self.x[g, nq + j][l]
                        self.hist[b, rr, self.col_wheel_displacement + j] = xw
                        self.hist[b, rr, self.col_irregularity + j] = self.zw[b, j]
                    for k in range(nv):
                        i = self.vidx[b, k]
                        val = ti.math.nan
                        valb = ti.math.nan
                        if i >= lo and i <= hi:
                            val = self.ys[g, self.slot(i)][l]
                            valb = self.yb[g, self.slot(i)][l]
                        self.hist[b, rr, self.col_void_sleeper_displacement + k] = val
                        self.hist[b, rr, self.col_void_ballast_displacement + k] = valb
                    for r in range(nq):
                        self.hist[b, rr, self.col_vehicle_upper + r] = self.x[g, r][l]
                if ti.static(self.nfr > 0):
                    fe = self.ipar[b, IIDX["frame_every"]]
                    if fe > 0 and row % fe == 0 and b < self.B:
                        fr = row // fe % self.nfr
                        for k in range(self.n // 2):
                            self.fr_rail[b, fr, k] = self.u[g, 2 * k + HB][l] + yr_far
                        for k in range(self.ns):
                            self.fr_ys[b, fr, k] = self.ys[g, k][l]
                            self.fr_yb[b, fr, k] = self.yb[g, k][l]
        for j in range(nw):
            self.Fold[b, j] = self.F[b, j]

    # ------------------------------------------------------------------ one step of a group
    @ti.func
    def step(self, g, n):
        b0 = g * LANES
        a0 = self.par[b0, PIDX["a0"]]
        a1 = self.par[b0, PIDX["a1"]]
        a2 = self.par[b0, PIDX["a2"]]
        a3 = self.par[b0, PIDX["a3"]]
        a4 = self.par[b0, PIDX["a4"]]
        a5 = self.par[b0, PIDX["a5"]]
        a6 = self.par[b0, PIDX["a6"]]
        a7 = self.par[b0, PIDX["a7"]]
        Vv = self.lane_vector(g, "V")
        swv = self.lane_vector(g, "sw")
        cfv = self.lane_vector(g, "cf")
        nr = self.n
        self.group_segment(g, n)
        for l in range(LANES):
            if self.ipar[b0 + l, IIDX["diverged"]] == 0:
                self.lane_predict(g, l, n)
        self.group_vehicle_predict(g, self.group_running(g))
        self.group_predict(g, n)
        # rail: right-hand side fused with the forward sweep of the banded LU solve
        y1 = ti.Vector([0.0] * LANES)
        y2 = ti.Vector([0.0] * LANES)
        y3 = ti.Vector([0.0] * LANES)
        gyro = -2.0 * Vv
        # the history rows p .. p + 5 of w1 and w2 that row p + 1 reads again ride along in
        # registers (a window moved on by one row a row): one load of each a row, not seven
        ti.static_assert(NB == 7)
        h0, h1, h2 = self.w1[g, 0], self.w1[g, 1], self.w1[g, 2]
        h3, h4, h5 = self.w1[g, 3], self.w1[g, 4], self.w1[g, 5]
        k0, k1, k2 = self.w2[g, 0], self.w2[g, 1], self.w2[g, 2]
        k3, k4, k5 = self.w2[g, 3], self.w2[g, 4], self.w2[g, 5]
        for p in range(nr):
            h6 = self.w1[g, p + 6]
            k6 = self.w2[g, p + 6]
            # the convective (and Winkler) bands are shared and scaled per lane: their sums
            # are taken first and scaled once (two independent chains)
            # R holds the pads' loads of this step (scattered by group_predict onto zeros)
            acc = (swv * self.grav[p] + self.R[g, p + HB] + self.Mb[0][p] * h0 + self.Mb[1][p] * h1
                   + self.Mb[2][p] * h2 + self.Mb[3][p] * h3 + self.Mb[4][p] * h4
                   + self.Mb[5][p] * h5 + self.Mb[6][p] * h6)
            accg = (self.Gb[0][p] * k0 + self.Gb[1][p] * k1 + self.Gb[2][p] * k2
                    + self.Gb[3][p] * k3 + self.Gb[4][p] * k4 + self.Gb[5][p] * k5
                    + self.Gb[6][p] * k6)
            acc += gyro * accg
            if ti.static(self.winkler):
                acc += cfv * (self.Wb[0][p] * k0 + self.Wb[1][p] * k1 + self.Wb[2][p] * k2
                              + self.Wb[3][p] * k3 + self.Wb[4][p] * k4 + self.Wb[5][p] * k5
                              + self.Wb[6][p] * k6)
            if ti.static(self.layer):
                if p < self.lay_rows[None] or p >= nr - self.lay_rows[None]:
                    acc += (self.Ab[0][p] * k0 + self.Ab[1][p] * k1 + self.Ab[2][p] * k2
                            + self.Ab[3][p] * k3 + self.Ab[4][p] * k4 + self.Ab[5][p] * k5
                            + self.Ab[6][p] * k6)
            self.R[g, p + HB] = ti.Vector([0.0] * LANES)
            h0, h1, h2, h3, h4, h5 = h1, h2, h3, h4, h5, h6
            k0, k1, k2, k3, k4, k5 = k1, k2, k3, k4, k5, k6
            if self.fixed[p] != 0:
                acc = ti.Vector([0.0] * LANES)
            yy = acc - self.LU[2][g, p] * y1 - self.LU[1][g, p] * y2 - self.LU[0][g, p] * y3
            self.y[g, p + HB] = yy
            y3 = y2
            y2 = y1
            y1 = yy
        x1 = ti.Vector([0.0] * LANES)
        x2 = ti.Vector([0.0] * LANES)
        x3 = ti.Vector([0.0] * LANES)
        for pp in range(nr):
            p = nr - 1 - pp
            # x = (y - U x) / U_pp with U's off-diagonal entries already divided (put_factors)
            xx = (self.y[g, p + HB] * self.LU[3][g, p] - self.LU[6][g, p] * x3
                  - self.LU[5][g, p] * x2) - self.LU[4][g, p] * x1
            self.y[g, p + HB] = xx
            x3 = x2
            x2 = x1
            x1 = xx
        for l in range(LANES):
            if self.ipar[b0 + l, IIDX["diverged"]] == 0:
                self.lane_contact(g, l, n)
        self.group_contact(g)
        # rail: u = u* + Z F, Newmark update, history terms for the next step; the largest
        # |u| and the sum of u (NaN and inf propagate through it) of each lane
        umax = ti.Vector([0.0] * LANES)
        usum = ti.Vector([0.0] * LANES)
        for p in range(nr):
            un = self.y[g, p + HB]
            for k in ti.static(range(self.nw)):
                un += self.Z[k][g, p] * self.Fv[g, k]
            q = p + HB
            an = a0 * (un - self.u[g, q]) - a2 * self.v[g, q] - a3 * self.a[g, q]
            vn = self.v[g, q] + a6 * self.a[g, q] + a7 * an
            umax = ti.max(umax, ti.abs(un))
            usum += un
            self.u[g, q] = un
            self.v[g, q] = vn
            self.a[g, q] = an
            self.w1[g, q] = a0 * un + a2 * vn + a3 * an
            self.w2[g, q] = a1 * un + a4 * vn + a5 * an
        for l in range(LANES):
            if not (self.finite(usum[l]) and umax[l] < self.lim[b0 + l, LIDX["track"]]):
                self.trip(b0 + l, DIV_RAIL, n, umax[l] if self.finite(umax[l]) else usum[l])
        self.group_correct(g, n)
        for l in range(LANES):
            if self.ipar[b0 + l, IIDX["diverged"]] == 0:
                self.lane_wheels(g, l)
        self.group_vehicle_correct(g, self.group_running(g))
        for l in range(LANES):
            if self.ipar[b0 + l, IIDX["diverged"]] == 0:
                self.lane_correct(g, l, n)

    @ti.kernel
    def advance(self, n0: ti.i32, n1: ti.i32, groups: ti.i32, stride: ti.i32):
        """Advance the first ``groups`` groups from step n0 to n1 (a group stops when all its
        lanes are done or diverged). Task k takes group k * stride mod groups (stride coprime
        with groups, about groups / threads: batch.task_stride): the groups that the threads
        run at the same time lie far apart, so that no cache line holds per-instance values
        of two of them (the lines would bounce between the cores at every step)."""
        ti.loop_config(block_dim=1)
        for k in range(groups):
            g = ti.cast(ti.cast(k, ti.i64) * stride % groups, ti.i32)
            last = 0
            for l in ti.static(range(LANES)):
                last = ti.max(last, self.ipar[g * LANES + l, IIDX["n_total"]])
            for n in range(n0, ti.min(n1, last)):
                running = 0  # lanes neither diverged nor done
                for l in ti.static(range(LANES)):
                    b = g * LANES + l
                    if self.ipar[b, IIDX["diverged"]] == 0 and n < self.ipar[b, IIDX["n_total"]]:
                        running = 1
                if running == 0:
                    break
                self.step(g, n)
