"""Packing, upload, kernel calls and decoding for one batch of structurally equal instances.

``run_group(instances, ...)`` is the engine's one entry point: it packs every instance's
parameters into structured rows (``tmem.engine.layout.PARAM_DTYPE``), uploads them and the
initial state into a :class:`~tmem.engine.kernels.BatchEngine` of the batch's shape (one per
shape and process: a new field shape recompiles the kernels), advances it in chunks and
decodes the history into :class:`~tmem.results.RunResult` by the channel table.
"""

from __future__ import annotations

import functools
import math
import time
from fractions import Fraction

import numpy as np
from numpy.lib import recfunctions as rfn

from ..instance import Instance, effective_factors, newmark_constants
from ..laws import slot_of
from ..model import GRAVITY
from ..results import Frames, RunResult
from ..stability import describe, divergence_bounds
from .layout import (CONTACT_HERTZ, CONTACT_LINEAR, CONTACT_PRESCRIBED, HB, IIDX, IPARAM_DTYPE,
                     LANES, MAX_PHASES, PARAM_DTYPE, decode, n_groups)

_ENGINES: dict = {}
# Sizes of the engine's record rings (compile-time constants, the same for any run length):
# recorded rows, and frames; run_group drains them between chunks of steps
REC_RING = 4096
FRAME_RING = 64
timing: dict = {}  # of the last kernel batch: setup_s, kernel_s, instance_steps, engine_bytes


def _engine(shape):
    from .kernels import BatchEngine

    if shape not in _ENGINES:
        _ENGINES[shape] = BatchEngine(*shape)
    return _ENGINES[shape]


def structure_key(inst: Instance):
    """Instances with equal keys share a kernel batch: same mesh, rail section, wheel
    layout, track kind, time integration (the Newmark constants are per batch; a run-in at
    another step changes it at the same step for the whole batch) and the sleepers' phases
    on the mesh (sleeper_phases)."""
    sc = inst.scenario
    num = sc.numerics
    run_in = (sc.run_in_dt, sc.coarse_steps) if sc.coarse_run_in else None
    return (inst.mesh, sc.track.rail, sc.track.kind, inst.n_slots,
            inst.vehicle.n_upper, tuple(inst.vehicle.wheel_offsets), inst.vehicle.prescribed,
            num.dt, num.newmark_gamma, num.newmark_beta, run_in,
            sleeper_phases(sc.track.sleeper_spacing, inst.mesh.h))


def n_recorded_rows(inst: Instance, record: bool = True) -> int:
    """Rows of the recorded series of ``inst`` (0 without recording)."""
    if not record:
        return 0
    return (inst.n_total - inst.rec_start) // inst.scenario.numerics.record_every + 1


@functools.lru_cache(maxsize=256)
def sleeper_phases(spacing: float, h: float) -> tuple[int, int]:
    """(p, q) with spacing = p / q elements of length h and q <= MAX_PHASES, the fraction in
    lowest terms; (0, 0) if there is none (to round-off). Sleeper i = q m + r then lies at
    element coordinate z_r + m p, z_r that of sleeper r: the pads of a step take q
    distinct in-element positions."""
    ratio = Fraction(spacing / h).limit_denominator(MAX_PHASES)
    p, q = ratio.numerator, ratio.denominator
    if p <= 0 or abs(spacing * q - p * h) > 1e-12 * spacing:
        return 0, 0
    return p, q


def step_parameters(inst: Instance, dt: float) -> dict:
    """The parameters of an instance that depend on its time step ``dt``: dt, the Newmark
    constants a0..a7 and s_init (the phase origin of the steps of dt)."""
    num = inst.scenario.numerics
    c = newmark_constants(dt, num.newmark_gamma, num.newmark_beta)
    return dict(dt=dt, s_init=inst.phase_origin(dt),
                **{k: c[k] for k in ("a0", "a1", "a2", "a3", "a4", "a5", "a6", "a7")})


def pack(inst: Instance, dt: float | None = None) -> tuple[np.void, np.void]:
    """The kernel's parameters of one instance for its steps of ``dt`` (default: the
    run-in's): (float row of PARAM_DTYPE, integer row of IPARAM_DTYPE)."""
    sc, tr, num = inst.scenario, inst.scenario.track, inst.scenario.numerics
    dt = sc.run_in_dt if dt is None else dt
    sw = 1.0 if tr.self_weight else 0.0
    ballasted = tr.kind == "ballasted"
    irr = sc.irregularity
    values = dict(
        V=inst.speed, h=inst.mesh.h, phi=inst.bands.phi, r_rear=inst.mesh.r_rear,
        r_front=inst.mesh.r_front, Ls=tr.sleeper_spacing, k1=tr.k1, c1=tr.c1, k2=tr.k2, c2=tr.c2,
        k3=tr.k3 if ballasted else 0.0, c3=tr.c3 if ballasted else 0.0,
        kbs=tr.k_bs if ballasted else 0.0, cbs=tr.c_bs if ballasted else 0.0,
        ms_inv=1.0 / tr.m_s if tr.has_sleepers else 0.0,
        mb_inv=1.0 / tr.m_b if ballasted else 0.0,
        gs=sw * tr.m_s * GRAVITY, gb=sw * tr.m_b * GRAVITY if ballasted else 0.0,
        sw=sw * GRAVITY if tr.kind != "winkler" else 0.0,
        cf=tr.winkler_c if tr.kind == "winkler" else 0.0,
        yr_far=inst.y_far[0], ys_far=inst.y_far[1], yb_far=inst.y_far[2],
        G=sc.contact.G, kH=sc.contact.k_H,
        amp=irr.amplitude if irr.kind == "sine" else 0.0,
        lam=irr.wavelength if irr.kind == "sine" else 1.0,
        EI=tr.rail.EI, kGA=tr.rail.kappa_GA, inv_h=1.0 / inst.mesh.h,
        cphi=1.0 / (1.0 + inst.bands.phi), lay_len=inst.mesh.layer_length,
        lay_rate=inst.mesh.layer_rate, lay_pow=inst.mesh.layer_power,
        irr_x0=inst.profile[0] if inst.profile is not None else 0.0,
        irr_inv_dx=1.0 / inst.profile[1] if inst.profile is not None else 0.0,
        win_lo=inst.window[0] if inst.window else 1.0, win_hi=inst.window[1] if inst.window else 0.0,
        li=1.0 if num.in_element_inertia else 0.0,
        li_len=inst.mesh.taper_length,
        **step_parameters(inst, dt),
    )
    contact = (CONTACT_PRESCRIBED if inst.vehicle.prescribed else
               CONTACT_HERTZ if sc.contact.kind == "hertz" else CONTACT_LINEAR)
    par = np.array(tuple(values[k] for k in PARAM_DTYPE.names), PARAM_DTYPE)
    ivalues = dict(
        contact=contact, nvoid=len(sc.voids), n_elem=inst.mesh.n_elem,
        sleepers=int(tr.has_sleepers), tensionless=int(tr.tensionless_ballast),
        rec_start=inst.rec_start, rec_every=num.record_every, hi_prev=inst.sleeper_hi,
        n_total=inst.n_total, diverged=0, frame_every=0,
        irr_n=len(inst.profile[2]) if inst.profile is not None else 0,
    )
    ivalues["xi_p"], ivalues["xi_q"] = sleeper_phases(tr.sleeper_spacing, inst.mesh.h)
    return par, np.array(tuple(ivalues[k] for k in IPARAM_DTYPE.names), IPARAM_DTYPE)


def _factors(padded: list[Instance], g_active: int, Bp: int, dt: float):
    """effective_factors at step ``dt`` of the active groups' lanes, repeated into the idle
    groups (their lanes are never advanced)."""
    LU, Z, S = effective_factors(padded[: g_active * LANES], dt)
    if Bp == len(LU):
        return LU, Z, S
    return tuple(np.concatenate([m, np.repeat(m[-1:], Bp - len(m), axis=0)]) for m in (LU, Z, S))


def _restep(par: np.ndarray, padded: list[Instance], dt: float) -> None:
    """The parameters that the step sets (step_parameters), in place, for the steps of
    ``dt`` after a coarse part."""
    rows = [step_parameters(inst, dt) for inst in padded]
    for k in rows[0]:
        par[k] = [r[k] for r in rows]


def _chunks(n_max: int, chunk: int, n_c: int):
    """(n0, n1) ranges of at most ``chunk`` steps covering 0..n_max, one starting at n_c
    (0 < n_c < n_max: a change of step there)."""
    n0 = 0
    while n0 < n_max:
        n1 = min(n0 + chunk, n_max)
        if n0 < n_c < n1:
            n1 = n_c
        yield n0, n1
        n0 = n1


def _capacity(n: int, minimum: int) -> int:
    """Round a batch dimension up to a power of two: batches of similar size share one
    compiled kernel (field shapes are compile-time constants)."""
    return max(minimum, 1 << max(0, int(n - 1).bit_length()))


def _lanes(arr: np.ndarray, G: int) -> np.ndarray:
    """Per-instance array (Bp, ...) -> lane layout (G, ..., LANES) of the engine."""
    return np.ascontiguousarray(np.moveaxis(arr.reshape((G, LANES) + arr.shape[1:]), 1, -1))


def task_stride(groups: int, threads: int) -> int:
    """The stride of the kernel's group order (BatchEngine.advance): the first integer from
    about groups / threads up that is coprime with groups (1 for one thread)."""
    if threads <= 1 or groups <= threads:
        return 1
    s = max(1, groups // threads)
    while math.gcd(s, groups) != 1:
        s += 1
    return s


def run_group(insts: list[Instance], progress=None, chunk_steps: int = 4096,
              done: list[int] | None = None, total: int = 0, record: bool = True,
              frame_every: int = 0, final_state: bool = False) -> list[RunResult]:
    """Simulate instances of one structure (equal ``structure_key``) as one kernel batch.

    progress(done, total) is called between chunks of ``chunk_steps`` steps with the
    instance-steps done so far (``done[0]``, shared across groups) out of ``total``;
    ``record=False`` keeps only the passage statistics; ``frame_every=k > 0`` keeps
    snapshots of the segment at every k-th recorded row; ``final_state`` keeps the rail's
    final DOFs (``RunResult.final_rail_deflection``).
    """
    done = [0] if done is None else done
    t0 = time.perf_counter()
    # lanes of a group run the sleepers sleeper by sleeper over the union of their windows:
    # neighbours in speed keep that union to the window (lanes never mix, so the order
    # changes no number)
    order = sorted(range(len(insts)), key=lambda k: (
        insts[k].scenario.track.sleeper_spacing, insts[k].speed, insts[k].s_init))
    insts = [insts[k] for k in order]
    first = insts[0]
    B = len(insts)
    g_active = n_groups(B)
    cap = _capacity(B, LANES)
    G = n_groups(cap)
    Bp = G * LANES
    padded = insts + [insts[-1]] * (Bp - B)  # idle lanes repeat the last instance
    n, ns = first.mesh.n_dof, first.n_slots
    nq, nw = first.vehicle.n_upper, first.vehicle.n_wheels
    nv = _capacity(max(len(i.scenario.voids) for i in insts), 8)
    n_rows = [n_recorded_rows(i, record) for i in insts]
    nrec = REC_RING if max(n_rows) else 0
    winkler = first.scenario.track.kind == "winkler"
    nfr = FRAME_RING if frame_every and nrec else 0
    n_prof = max((len(i.profile[2]) for i in insts if i.profile is not None), default=0)
    nprof = _capacity(n_prof, 1024) if n_prof else 0
    eng = _engine((cap, n, ns, nq, nw, nv, nrec, winkler, nfr, first.mesh.n_layer > 0, nprof))
    nd, nv1 = eng.nd, eng.nv

    b = first.bands
    fixed = np.zeros(n, dtype=np.int32)
    fixed[list(first.mesh.fixed_dofs)] = 1
    eng.upload_shared(*(np.ascontiguousarray(m, dtype=float) for m in (b.M, b.G, b.W, b.A, b.gravity)),
                      fixed, first.wheel_dofs.astype(np.int32),
                      np.ascontiguousarray(first.vehicle.wheel_offsets, dtype=float),
                      2 * (first.mesh.n_layer + 1) if first.mesh.n_layer else 0)

    eng.lic.from_numpy(b.local_inertia)
    sc0 = first.scenario
    LU, Z, S = _factors(padded, g_active, Bp, sc0.run_in_dt)
    par = np.zeros(Bp, PARAM_DTYPE)
    ipar = np.zeros(Bp, IPARAM_DTYPE)
    u = np.zeros((Bp, n + 2 * HB))
    a = np.zeros((Bp, n + 2 * HB))
    slot_f = {k: np.zeros((Bp, ns)) for k in ("ys", "yb", "as_", "phi", "gap")}
    tl = np.zeros((Bp, ns), dtype=np.int32)
    vidx = np.zeros((Bp, nv1), dtype=np.int32)
    vphi = np.ones((Bp, nv1))
    vgap = np.zeros((Bp, nv1))
    Kv = np.zeros((Bp, nd, nd))
    Cv = np.zeros((Bp, nd, nd))
    minv = np.zeros((Bp, nd))
    fg = np.zeros((Bp, nd))
    x = np.zeros((Bp, nd))
    xd = np.zeros((Bp, nd))
    xdd = np.zeros((Bp, nd))
    zp = np.zeros((Bp, max(nprof, 1)))
    F = np.zeros((Bp, nw))
    lim = np.zeros((Bp, 2))
    xlim = np.zeros((Bp, nd))
    for k, inst in enumerate(padded):
        par[k], ipar[k] = pack(inst)
        ipar[k]["frame_every"] = frame_every if nfr else 0
        u[k, HB : HB + n], a[k, HB : HB + n] = inst.u0, inst.a0_rail
        slot_f["ys"][k], slot_f["yb"][k], slot_f["as_"][k] = inst.ys0, inst.yb0, inst.as0
        idx = np.arange(inst.sleeper_lo, inst.sleeper_hi + 1)
        s = slot_of(idx, ns)
        slot_f["phi"][k, s], slot_f["gap"][k, s], tl[k, s] = inst.supports(idx)
        for j, vd in enumerate(inst.scenario.voids):
            vidx[k, j], vphi[k, j], vgap[k, j] = vd.sleeper, 1.0 - vd.loss, vd.gap
        veh = inst.vehicle
        Kv[k], Cv[k], fg[k] = veh.K, veh.C, veh.gravity
        minv[k] = 0.0 if veh.prescribed else 1.0 / veh.mass
        x[k], xd[k], xdd[k], F[k] = inst.x0, inst.xd0, inst.xdd0, inst.F0
        if inst.profile is not None:
            zp[k, : len(inst.profile_coef)] = inst.profile_coef
        f_lim, d_lim, xlim[k] = divergence_bounds(inst)
        lim[k] = f_lim, d_lim
    c = newmark_constants(sc0.run_in_dt, sc0.numerics.newmark_gamma, sc0.numerics.newmark_beta)
    eng.upload_rail(_lanes(LU, G), _lanes(Z, G), _lanes(u, G), _lanes(a, G),
                    _lanes(c["a0"] * u + c["a3"] * a, G), _lanes(c["a1"] * u + c["a5"] * a, G),
                    _lanes(F, G))
    slots = np.ascontiguousarray(np.stack([slot_f[k] for k in ("ys", "yb", "as_", "phi", "gap")],
                                          axis=1))
    eng.upload_instances(np.ascontiguousarray(rfn.structured_to_unstructured(par)),
                         np.ascontiguousarray(rfn.structured_to_unstructured(ipar)), S, slots, tl,
                         vidx, vphi, vgap, Kv, Cv, np.ascontiguousarray(np.stack([minv, fg, x, xd, xdd], axis=1)),
                         F, lim, xlim)
    if nprof:
        eng.upload_profiles(zp)

    n_max = max(i.n_total for i in insts)
    # a chunk writes at most one row per step and one frame per frame_every rows: the rings
    # hold a chunk
    chunk = chunk_steps
    if nrec:
        chunk = min(chunk, REC_RING)
    if nfr:
        every = min(i.scenario.numerics.record_every for i in insts)
        chunk = min(chunk, FRAME_RING * frame_every * every)
    records = _Records(eng, insts, n_rows, frame_every if nfr else 0)
    # a run-in's coarse part: its n_c steps (the same for the whole batch, structure_key),
    # then steps of dt (their parameters, factors and the Newmark history terms of the
    # state reached)
    n_c = sc0.coarse_steps
    t_kernel = time.perf_counter()
    for n0, n1 in _chunks(n_max, chunk, n_c):
        if n_c and n0 == n_c:
            t_switch = time.perf_counter()
            dt = sc0.numerics.dt
            _restep(par, padded, dt)
            LU, Z, S = _factors(padded, g_active, Bp, dt)
            eng.set_step(np.ascontiguousarray(rfn.structured_to_unstructured(par)),
                         _lanes(LU, G), _lanes(Z, G), S)
            t_kernel += time.perf_counter() - t_switch  # setup, not kernel time
        eng.advance(n0, n1, g_active, task_stride(g_active, eng.threads))
        if nrec:
            records.take(n0, n1)
        if progress is not None:
            done[0] += sum(max(0, min(n1, i.n_total) - n0) for i in insts)
            progress(done[0], total)
    wall = time.perf_counter() - t0
    timing.update(setup_s=t_kernel - t0, kernel_s=time.perf_counter() - t_kernel,
                  instance_steps=sum(i.n_total for i in insts), engine_bytes=eng.nbytes(),
                  batch=B, capacity=cap)

    hist = records.hist
    stats = np.zeros((Bp, 2 * nw + 4))
    ip = np.zeros((Bp, len(IIDX)), dtype=np.int32)
    div_step = np.zeros(Bp, dtype=np.int32)
    eng.download(stats, ip, div_step)
    fmax, fmin = stats[:, :nw], stats[:, nw : 2 * nw]
    dmax, vmax, div_value = stats[:, 2 * nw], stats[:, 2 * nw + 1], stats[:, 2 * nw + 2]
    fwin = stats[:, 2 * nw + 3]
    frames = records.frames if nfr else None
    final = eng.rail_deflection() if final_state else None
    out = []
    for k, inst in enumerate(insts):
        nr = n_recorded_rows(inst, record)
        rows = inst.rec_start + np.arange(nr) * inst.scenario.numerics.record_every
        series = decode(hist[k, :nr], nw, nv1, nq, len(inst.scenario.voids))
        if inst.scenario.track.kind != "ballasted":
            series["void_ballast_displacement"][:] = np.nan
        code = int(ip[k, IIDX["diverged"]])
        nvk = len(inst.scenario.voids)
        out.append(RunResult(
            scenario=inst.scenario, t=inst.time(rows), position=inst.position(rows), **series,
            static_wheel_load=inst.vehicle.static_loads.copy(),
            max_contact_force=fmax[k].copy(), min_contact_force=fmin[k].copy(),
            max_rail_deflection=float(dmax[k]),
            max_void_sleeper_displacement=float(vmax[k]) if nvk else float("nan"),
            max_contact_force_near_voids=float(fwin[k]) if np.isfinite(fwin[k]) else float("nan"),
            diverged=bool(code),
            diverged_reason=(describe(code, int(div_step[k]), float(div_value[k]),
                                      float(inst.time(int(div_step[k]))))
                             if code else None),
            dt=inst.dt, n_steps=inst.n_total, wall_time_s=wall,
            frames=_frames(inst, rows, frame_every, *(f[k] for f in frames)) if frames else None,
            final_rail_deflection=final[k].copy() if final is not None else None,
        ))
    back = [None] * len(out)
    for k, res in zip(order, out):
        back[k] = res
    return back


class _Records:
    """The recorded series (and frames) of a batch's instances, gathered from the engine's
    rings after each chunk of steps: row r of instance k's series is ring row r mod REC_RING
    of lane k, frame f (row f frame_every) ring slot f mod FRAME_RING."""

    def __init__(self, eng, insts: list[Instance], n_rows: list[int], frame_every: int):
        self.eng, self.insts, self.n_rows, self.every = eng, insts, n_rows, frame_every
        self.hist = np.full((eng.Bp, max(n_rows), eng.nch), np.nan)
        self.ring = np.zeros((eng.Bp, eng.nrec1, eng.nch))
        if frame_every:
            n_fr = (max(n_rows) - 1) // frame_every + 1
            widths = (eng.n // 2, eng.ns, eng.ns)  # rail nodes, sleeper and ballast slots
            self.frames = tuple(np.zeros((len(insts), n_fr, w)) for w in widths)
            self.fring = tuple(np.zeros((eng.B, FRAME_RING, w)) for w in widths)
        else:
            self.fring = (np.zeros((1, 1, 1)),) * 3

    def take(self, n0: int, n1: int) -> None:
        """Gather the rows that steps n0 .. n1 - 1 recorded (step n records row
        (n + 1 - rec_start) / record_every where that is a whole number)."""
        self.eng.drain(self.ring, *self.fring)
        for k, inst in enumerate(self.insts):
            every = inst.scenario.numerics.record_every
            last = min(n1, inst.n_total) - inst.rec_start  # m = n + 1 - rec_start of the last
            if last < 0 or n0 >= inst.n_total:
                continue
            first = max(0, -(-(n0 + 1 - inst.rec_start) // every))
            rows = np.arange(first, min(last // every, self.n_rows[k] - 1) + 1)
            self.hist[k, rows] = self.ring[k, rows % REC_RING]
            if self.every:
                fr = rows[rows % self.every == 0] // self.every
                for full, ring in zip(self.frames, self.fring):
                    full[k, fr] = ring[k, fr % FRAME_RING]


def _frames(inst: Instance, rows: np.ndarray, every: int, rail, ys, yb) -> Frames:
    """Frames of one instance from the engine's snapshot rows (sleeper slots -> indices)."""
    from ..track import sleepers_in_segment

    keep = np.arange(0, len(rows), every)
    tr = inst.scenario.track
    ns = inst.n_slots
    index = np.zeros((len(keep), ns), dtype=np.int64)
    used = np.zeros((len(keep), ns), dtype=bool)
    ys_out = np.full((len(keep), ns), np.nan)
    yb_out = np.full((len(keep), ns), np.nan)
    for f, row in enumerate(keep):
        if not tr.has_sleepers:
            continue
        lo, hi = sleepers_in_segment(float(inst.position(rows[row])), tr.sleeper_spacing,
                                     inst.mesh.r_rear, inst.mesh.r_front)
        idx = np.arange(lo, hi + 1)
        sl = [slot_of(int(i), ns) for i in idx]
        index[f, : len(idx)] = idx
        used[f, : len(idx)] = True
        ys_out[f, : len(idx)] = ys[f, sl]
        if tr.kind == "ballasted":
            yb_out[f, : len(idx)] = yb[f, sl]
    return Frames(rows=keep, node_r=inst.mesh.r_rear + inst.mesh.h * np.arange(inst.mesh.n_nodes), rail_deflection=rail[: len(keep)].copy(),
                  sleeper_used=used, sleeper_index=index, sleeper_displacement=ys_out, ballast_displacement=yb_out)
