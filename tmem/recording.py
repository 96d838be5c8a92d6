"""Rerun (``.rrd``) recordings of runs: time series and the moving track and vehicle.

``write_recording(results, path)`` writes one or several ``RunResult`` (each its own entity
tree) into one file with a default layout: the 3-D track and vehicle beside the contact-force
and deflection plots. ``record_worst_samples`` re-runs the most severe Monte Carlo samples
with recording on and adds the DAF distribution of the ensemble.

Recorded and derived. Every series is a channel of ``RunResult`` unchanged (float64, every
recorded step). The 3-D view draws the engine's frames (``RunResult.frames``, kept by
``run(..., frame_every=k)``): the rail's nodal deflections, every sleeper and ballast mass
of the truncated segment. Whoever records asks the run for frames at the 3-D decimation
(``frame_every_for(scenario, every)``; the CLI does), so each 3-D frame is an engine frame.
Derived here, for display only: the vertical exaggeration, the drawn shapes, the support
state colours, the body boxes' rest heights, and the far-field rest value where the engine
does not simulate a sleeper or ballast mass (outside the truncated segment). A result
without frames falls back to a rail line fitted to the deflection under the wheels and to
sleepers at rest (only the void sleepers move), labelled so.

Timelines (both on every temporal row):

``time``
    Time since the start of the run [s] (``RunResult.t``; a duration timeline).
``position_mm``
    ``x`` of the front wheel along the fixed track [mm] (``RunResult.position``; Rerun
    timelines are integers or times, so millimetres). Sleeper ``i`` lies at ``i L_s``.

Entities under each result's root ``R`` (``""`` for a single result, ``/case_k`` or the
given names otherwise). Units are in the names; downward displacement is positive.

``R/series/contact_force_N``, ``rail_deflection_m``, ``wheel_displacement_m`` (n_wheels)
``R/series/void_sleeper_displacement_m``, ``void_ballast_displacement_m`` (n_voids)
    The sleeper of each void and the ballast mass under it (ballast: ballasted tracks
    only). Outside the truncated segment the engine does not simulate them (NaN in
    ``RunResult``); the recording shows their far-field rest value there.
``R/series/body_bounce_m``, ``R/series/body_pitch_rad``
    ``RunResult.vehicle_upper`` (``tmem.vehicle.UPPER_COLUMNS``): ten_dof car body, front
    and rear bogie bounce [m] and pitch [rad, nose-down positive]; a wheel with a sprung
    mass: its bounce. Absolute displacements, the static suspension compression included.
``R/world/...`` (x along the track, y lateral, z up; vertical displacements exaggerated
by ``scale``, stated in the labels and the view name)
    ``rail_undeformed`` (static); ``rail``: a line strip through the rail nodes of the
    truncated (moving) segment, at ``x = position + node_r``, ``z = -scale * deflection``.
    ``sleepers``: one box per sleeper the segment passes over while recording, at its
    displacement in the frame (far-field rest value outside the segment), coloured by
    support state (``SUPPORT_COLORS``; gap closed: support compression ``y_s - y_b``
    beyond the gap and some support left, the engine's support law, ``tmem.track``).
    ``ballast`` (ballasted tracks): the ballast mass under every sleeper, moving with its
    displacement; under a void darker and lowered by the gap (same exaggeration).
    ``vehicle/wheels``: recorded displacement. ``vehicle/bodies``: car body and bogies (or
    the sprung mass) bouncing and pitching with ``vehicle_upper`` less the static suspension
    compression (``static_upper`` at zero wheel displacement), so that at static equilibrium
    they sit on their wheels as drawn; pitch drawn as ``atan(scale * angle)``.
    Without frames: ``rail`` is a superposition of Winkler influence lines, one per wheel,
    fitted to the recorded deflection under every wheel; ``sleepers`` and ``ballast`` are
    static, at rest; ``void_sleepers`` move with their recorded displacement.
    Appearance that does not change (half sizes, fill mode, fixed colours and labels) is
    logged once as static; positions and support states per frame.
``R/about`` (static text): what is shown, the scale, what is recorded and what derived.

With several results the default layout has one tab per result. ``RERUN=off`` in the
environment disables the Rerun SDK (it would silently write nothing): ``write_recording``
then raises ``RecordingError``.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .model import Scenario
from .results import RunResult

__all__ = ["write_recording", "record_worst_samples", "EnsembleDAF", "RecordingError",
           "check_enabled", "frame_every_for", "SUPPORT_COLORS", "MAX_AUTO_FRAMES"]

MAX_AUTO_FRAMES = 1000  # 3-D frames when ``every`` is not given
RAIL_POINT_SPACING = 0.2  # [m] between the points of the fitted rail line (no frames)
SUPPORT_COLORS = {  # RGBA of a sleeper box by support state
    "supported": (150, 150, 150, 255),
    "hanging": (230, 80, 40, 255),  # void, support not engaged
    "gap closed": (60, 140, 230, 255),  # void, compression beyond its gap, support (1-loss) > 0
}
_STATES = ("supported", "hanging", "gap closed")
_BALLAST = (140, 105, 70, 255)
_BALLAST_VOID = (90, 60, 40, 255)
_RAIL = (220, 220, 230, 255)
_RAIL_REST = (110, 110, 120, 255)
_WHEEL = (240, 240, 240, 255)
_BODY = (120, 200, 120, 255)

# Drawn dimensions [m] (only for display; x along the track, y lateral, z up)
_SLEEPER_HALF = (0.14, 0.40, 0.10)
_SLEEPER_TOP = -0.18  # below the rail head at z = 0
_BALLAST_HALF = (0.28, 0.50, 0.15)
_WHEEL_RADIUS = 0.46
_WHEEL_HALF_WIDTH = 0.07
_BOGIE_HALF = (0.40, 0.35, 0.15)  # half length beyond the wheelbase, lateral, vertical
_CAR_HALF = (3.50, 0.60, 1.00)  # half length beyond the bogie centres, lateral, vertical
_SPRUNG_HALF = (0.60, 0.45, 0.30)  # the sprung mass above a single wheel


class RecordingError(Exception):
    """The recording cannot be written (Rerun disabled, nothing written)."""


@dataclass(frozen=True)
class EnsembleDAF:
    """DAF of every sample of an ensemble, logged on a ``sample`` sequence timeline.

    sample_id : ndarray, shape (n,) int; daf : ndarray, shape (n,) [-];
    speed_kmh : ndarray, shape (n,) [km/h]; thresholds : DAF thresholds of the summary.
    """

    sample_id: np.ndarray
    daf: np.ndarray
    speed_kmh: np.ndarray
    thresholds: tuple[float, ...] = ()


def check_enabled() -> None:
    """Raise RecordingError when the environment disables Rerun (e.g. ``RERUN=off``)."""
    import rerun as rr

    if not rr.RecordingStream("tmem-check", send_properties=False).is_enabled():
        raise RecordingError(
            f"Rerun logging is disabled by the environment (RERUN={os.environ.get('RERUN')!r}), "
            "so no recording would be written: unset RERUN")


def display_available() -> bool:
    """Whether a viewer window can open (on Linux: an X11 or Wayland display is set)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def _auto_every(n_rec: int) -> int:
    """Recorded rows per 3-D frame that keep at most ``MAX_AUTO_FRAMES`` frames."""
    return max(1, math.ceil(n_rec / MAX_AUTO_FRAMES))


def frame_every_for(scenario: Scenario, every: int | None = None) -> int:
    """Recorded rows per 3-D frame of a recording of ``scenario``: ``every`` when given,
    else ``write_recording``'s default (at most ``MAX_AUTO_FRAMES`` frames). Pass it as
    ``frame_every`` to the run that feeds the recording: its frames are then the 3-D frames.

    Memory: a frame holds n_nodes + 2 n_slots doubles (case 4: 377; its 965 default frames
    are 2.9 MB in RunResult, and the whole recording is 9 MB)."""
    if every is not None:
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        return int(every)
    from .simulate import n_recorded

    return _auto_every(n_recorded(scenario))


# ------------------------------------------------------------------------------ physics
def _foundation_beta(result: RunResult) -> float:
    """Wavenumber beta = (k / 4 EI)^(1/4) [1/m] of the rail on the equivalent continuous
    foundation: pad, ballast and subgrade in series per sleeper bay (or the Winkler k)."""
    tr = result.scenario.track
    if tr.kind == "winkler":
        k = tr.winkler_k
    else:
        springs = [tr.k1, tr.k2] + ([tr.k3] if tr.kind == "ballasted" else [])
        k = 1.0 / sum(1.0 / s for s in springs if s > 0) / tr.sleeper_spacing
    return (k / (4.0 * tr.rail.EI)) ** 0.25


def _winkler_shape(beta: float, r: np.ndarray) -> np.ndarray:
    """Static deflection of a beam on a Winkler foundation under a unit-peak point load."""
    z = beta * np.abs(r)
    return np.exp(-z) * (np.cos(z) + np.sin(z))


def rail_line(result: RunResult, r: np.ndarray) -> np.ndarray:
    """Fitted rail deflection [m] at moving coordinates ``r`` [m], shape (n_rec, len(r)), for
    results without frames: Winkler influence lines, one per wheel, superposed and fitted to
    the recorded deflection under every wheel (exact there); the far-field deflection away
    from the train."""
    from .track import far_field
    from .vehicle import vehicle_system

    offs = vehicle_system(result.scenario.vehicle).wheel_offsets
    rw = -np.asarray(offs, dtype=float)
    beta = _foundation_beta(result)
    y_far = far_field(result.scenario.track)[0]
    a = _winkler_shape(beta, rw[:, None] - rw[None, :])  # (n_w, n_w)
    g = _winkler_shape(beta, r[:, None] - rw[None, :])  # (n_r, n_w)
    p = g @ np.linalg.inv(a)
    return y_far + (result.rail_deflection - y_far) @ p.T


def _gap_closed(ys: np.ndarray, yb: np.ndarray, gap: np.ndarray, can: np.ndarray) -> np.ndarray:
    """Whether a void's support is engaged: compression ``ys - yb`` [m] beyond the ``gap``
    [m] and some support left (``can``: loss < 1), the engine's tensionless support law
    (tmem.track.support_force). Arrays broadcast together."""
    return (ys - yb > gap) & can


def support_states(result: RunResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Void sleepers' and their ballast masses' displacement [m], shape (n_rec, n_voids)
    each, with NaN (outside the segment; ballast: a track without ballast masses) replaced
    by the far-field rest value, and their support state index into ``("hanging", "gap
    closed")``, shape (n_rec, n_voids) int."""
    from .track import far_field

    sc = result.scenario
    far = far_field(sc.track)
    ys = np.array(result.void_sleeper_displacement, dtype=float)
    ys = np.where(np.isfinite(ys), ys, far[1])
    yb = np.array(result.void_ballast_displacement, dtype=float)
    yb = np.where(np.isfinite(yb), yb, far[2]) if yb.shape == ys.shape else np.full_like(
        ys, far[2])
    gap = np.array([v.gap for v in sc.voids], dtype=float)
    can = np.array([v.loss < 1.0 for v in sc.voids], dtype=bool)
    return ys, yb, _gap_closed(ys, yb, gap[None, :], can[None, :]).astype(np.int64)


def _auto_scale(result: RunResult) -> float:
    """A round exaggeration factor (1, 2 or 5 times a power of ten) that draws the
    largest recorded track or wheel displacement about 0.25 m tall."""
    arrays = [result.rail_deflection, result.wheel_displacement,
              result.void_sleeper_displacement]
    if result.frames is not None:
        arrays += [result.frames.rail_deflection, result.frames.sleeper_displacement]
    peak = 0.0
    for arr in arrays:
        finite = np.abs(arr[np.isfinite(arr)])  # a diverged run holds NaN and inf
        if finite.size:
            peak = max(peak, float(finite.max()))
    if not peak > 0:
        return 1.0
    raw = 0.25 / peak
    e = 10.0 ** math.floor(math.log10(raw))
    return max(m * e for m in (1.0, 2.0, 5.0) if m * e <= raw)


# ------------------------------------------------------------------------------ logging
def _quat_y(angle: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotations by ``angle`` [rad] about +y. Positive pitch is
    nose-down (tmem.vehicle): rotating +x about +y by a positive angle lowers the front."""
    half = 0.5 * np.asarray(angle, dtype=float)
    z = np.zeros_like(half)
    return np.stack([z, np.sin(half), z, np.cos(half)], axis=-1)


def _pack_rgba(c) -> int:
    r, g, b, a = c
    return (r << 24) | (g << 16) | (b << 8) | a


def _upper_names(kind: str, n_upper: int) -> tuple[list[int], list[int], list[str]]:
    """Columns of ``vehicle_upper`` that are bounce [m] and pitch [rad], and the body name
    of every column (``car_body_pitch_rad`` -> ``car body``)."""
    from .vehicle import UPPER_COLUMNS

    cols = UPPER_COLUMNS[kind][:n_upper]
    bounce = [k for k, c in enumerate(cols) if c.endswith("_displacement_m")]
    pitch = [k for k, c in enumerate(cols) if c.endswith("_pitch_rad")]
    return bounce, pitch, [c.rsplit("_", 2)[0].replace("_", " ") for c in cols]


class _Tree:
    """Logs one RunResult under the entity root ``root``."""

    def __init__(self, result: RunResult, root: str, every: int | None, scale: float | None):
        import rerun as rr

        self.rr, self.rec, self.res, self.root = rr, None, result, root.rstrip("/")
        sc = result.scenario
        self.n = len(result.t)
        self.scale = float(scale) if scale else _auto_scale(result)
        fr = result.frames
        self.fr = fr if fr is not None and self.n and len(fr.rows) else None
        if self.fr is None:
            self.every = every or _auto_every(self.n)
            self.frames = np.arange(0, self.n, self.every) if self.n else np.arange(0)
        else:  # the 3-D frames are (a subset of) the engine's frames
            rows = np.asarray(self.fr.rows)
            step = int(rows[1] - rows[0]) if len(rows) > 1 else self.n
            self.every = every or step
            self.frames = np.arange(0, self.n, self.every)
            self.sel = np.minimum(np.searchsorted(rows, self.frames), len(rows) - 1)
            if not np.array_equal(rows[self.sel], self.frames):
                raise ValueError(
                    f"every = {every}: the result holds frames every {step} recorded rows, so "
                    f"every must be a multiple of {step} (or None); run with frame_every = "
                    "frame_every_for(scenario, every)")
        from .rail import mesh_for
        from .vehicle import vehicle_system

        self.veh = vehicle_system(sc.vehicle)
        self.mesh = mesh_for(sc.numerics, self.veh.wheel_offsets)
        q = np.asarray(result.vehicle_upper, dtype=float)
        self.q = q if q.ndim == 2 and q.shape[1] and q.shape[0] == self.n else None

    def path(self, p: str) -> str:
        return f"{self.root}/{p}"

    def index(self, rows: np.ndarray):
        rr, res = self.rr, self.res
        return [rr.TimeColumn("time", duration=res.t[rows]),
                rr.TimeColumn("position_mm", sequence=np.round(res.position[rows] * 1e3)
                              .astype(np.int64))]

    def series(self, name: str, values: np.ndarray, labels: list[str]) -> None:
        rr = self.rr
        if values.size == 0:
            return
        self.rec.log(self.path(f"series/{name}"), rr.SeriesLines(names=labels), static=True)
        rows = np.arange(self.n)
        self.rec.send_columns(self.path(f"series/{name}"), indexes=self.index(rows),
                              columns=rr.Scalars.columns(scalars=np.ascontiguousarray(values)))

    def log(self, rec) -> None:
        self.rec = rec
        res, sc = self.res, self.res.scenario
        nw = res.contact_force.shape[1]
        wheels = [f"wheel {j + 1}" for j in range(nw)]
        self.series("contact_force_N", res.contact_force, wheels)
        self.series("rail_deflection_m", res.rail_deflection, wheels)
        self.series("wheel_displacement_m", res.wheel_displacement, wheels)
        if sc.voids:
            ys, yb, _ = support_states(res)
            self.series("void_sleeper_displacement_m", ys,
                        [f"sleeper {v.sleeper} (gap {v.gap * 1e3:.2f} mm, loss {v.loss:.2f})"
                         for v in sc.voids])
            if sc.track.has_ballast_mass:
                self.series("void_ballast_displacement_m", yb,
                            [f"ballast under sleeper {v.sleeper}" for v in sc.voids])
        if self.q is not None:
            bounce, pitch, names = _upper_names(sc.vehicle.kind, self.q.shape[1])
            self.series("body_bounce_m", self.q[:, bounce], [names[k] for k in bounce])
            self.series("body_pitch_rad", self.q[:, pitch],
                        [f"{names[k]} (nose-down +)" for k in pitch])
        self.static_world()
        if self.n:
            self.rail_world()
            if self.fr is not None:
                self.track_frames_world()
            else:
                self.void_sleepers_world()
            self.vehicle_world()
        self.about()

    # --- static geometry
    def sleeper_range(self) -> np.ndarray:
        """Indices of the sleepers the truncated segment passes over while recording."""
        sc, res = self.res.scenario, self.res
        ls = sc.track.sleeper_spacing
        x0 = float(res.position.min()) + self.mesh.r_rear if self.n else 0.0
        x1 = float(res.position.max()) + self.mesh.r_front if self.n else 0.0
        return np.arange(math.ceil(x0 / ls), math.floor(x1 / ls) + 1)

    def ballast_rest(self, idx: np.ndarray) -> tuple[np.ndarray, list, list[str]]:
        """Drawn centre height [m] of the ballast box under each sleeper ``idx`` at zero
        displacement (under a void lowered by its gap, to the same exaggeration as the
        displacements), and its colour and label."""
        voids = {v.sleeper: v for v in self.res.scenario.voids}
        zc = np.full(len(idx), _SLEEPER_TOP - 2 * _SLEEPER_HALF[2] - _BALLAST_HALF[2])
        colors, labels = [], []
        for k, i in enumerate(idx):
            v = voids.get(int(i))
            if v is None:
                colors.append(_BALLAST)
                labels.append("")
            else:
                zc[k] -= self.scale * v.gap
                colors.append(_BALLAST_VOID)
                labels.append(f"void under sleeper {i}: gap {v.gap * 1e3:.2f} mm, "
                              f"support loss {v.loss * 100:.0f} %")
        return zc, colors, labels

    def static_world(self) -> None:
        rr, rec, sc = self.rr, self.rec, self.res.scenario
        pos = self.res.position if self.n else np.zeros(1)
        x0, x1 = float(pos.min()) + self.mesh.r_rear, float(pos.max()) + self.mesh.r_front
        rec.log(self.path("world/rail_undeformed"),
                rr.LineStrips3D([[[x0, 0.0, 0.0], [x1, 0.0, 0.0]]], colors=[_RAIL_REST],
                                radii=0.01, labels=["rail at rest"]), static=True)
        if not sc.track.has_sleepers:
            return
        ls = sc.track.sleeper_spacing
        idx = self.sleeper_range()
        if self.fr is not None and self.n:  # the moving parts: their fixed appearance
            rec.log(self.path("world/sleepers"), rr.Boxes3D.from_fields(
                half_sizes=[_SLEEPER_HALF], fill_mode="solid"), static=True)
            if sc.track.has_ballast_mass:
                _, colors, labels = self.ballast_rest(idx)
                rec.log(self.path("world/ballast"), rr.Boxes3D.from_fields(
                    half_sizes=[_BALLAST_HALF], colors=colors, labels=labels,
                    fill_mode="solid"), static=True)
            return
        # without frames: supported sleepers and all ballast at rest
        voids = {v.sleeper for v in sc.voids}
        sup = np.array([i for i in idx if i not in voids], dtype=float)
        zc = _SLEEPER_TOP - _SLEEPER_HALF[2]
        rec.log(self.path("world/sleepers"), rr.Boxes3D(
            centers=np.column_stack([sup * ls, 0 * sup, zc + 0 * sup]),
            half_sizes=[_SLEEPER_HALF], colors=[SUPPORT_COLORS["supported"]], fill_mode="solid",
            labels=["sleepers at rest (no frames recorded)"] if len(sup) else None),
            static=True)
        if sc.track.has_ballast_mass:
            xb = idx * ls
            zb, colors, labels = self.ballast_rest(idx)
            rec.log(self.path("world/ballast"), rr.Boxes3D(
                centers=np.column_stack([xb, 0 * xb, zb]),
                half_sizes=[_BALLAST_HALF], colors=colors, labels=labels, fill_mode="solid"),
                static=True)

    def rail_points(self) -> np.ndarray:
        """Moving coordinates [m] of the fitted rail line (no frames): every
        ``RAIL_POINT_SPACING`` near the wheels (within 6 / beta, where the influence lines
        exceed 0.25 % of their peak), and the two ends of the truncated segment."""
        reach = 6.0 / _foundation_beta(self.res)
        r = np.arange(self.mesh.r_rear, self.mesh.r_front + 1e-9, RAIL_POINT_SPACING)
        near = np.min(np.abs(r[:, None] + self.veh.wheel_offsets[None, :]), axis=1) <= reach
        near[[0, -1]] = True
        return r[near]

    # --- animated geometry (every ``self.every``-th recorded step)
    def rail_world(self) -> None:
        """The rail over the truncated moving segment: through the nodal deflections of the
        frames, or (no frames) the Winkler fit to the deflection under the wheels."""
        rr, rec, res, s = self.rr, self.rec, self.res, self.scale
        f = self.frames
        pos = res.position[f]
        if self.fr is not None:
            r = np.asarray(self.fr.node_r, dtype=float)
            y = np.asarray(self.fr.rail_deflection)[self.sel]
            label = f"rail, nodal deflection x{s:g}"
        else:
            r = self.rail_points()
            y = rail_line(res, r)[f]
            label = (f"rail, deflection x{s:g} (no frames recorded: fitted to the deflection "
                     "under the wheels)")
        strips = np.stack([pos[:, None] + r[None, :], np.zeros_like(y), -s * y], axis=-1)
        rec.log(self.path("world/rail"), rr.LineStrips3D.from_fields(
            colors=[_RAIL], radii=[0.015], labels=[label]), static=True)
        rec.send_columns(self.path("world/rail"), indexes=self.index(f),
                         columns=rr.LineStrips3D.columns(strips=list(strips.astype(np.float32))))

    def track_frames_world(self) -> None:
        """Every sleeper (coloured by support state) and ballast mass the segment passes
        over, at its displacement in the frame, or at the far-field rest value while
        outside the segment (not simulated there)."""
        from .track import far_field

        rr, rec, sc, s = self.rr, self.rec, self.res.scenario, self.scale
        tr = sc.track
        if not tr.has_sleepers:
            return
        fr, sel = self.fr, self.sel
        idx = self.sleeper_range()
        nf, ns = len(sel), len(idx)
        far = far_field(tr)
        ys, yb = np.full((nf, ns), far[1]), np.full((nf, ns), far[2])
        index = np.asarray(fr.sleeper_index)[sel]
        fys = np.asarray(fr.sleeper_displacement, dtype=float)[sel]
        fyb = np.asarray(fr.ballast_displacement, dtype=float)[sel]
        col = index - (idx[0] if ns else 0)
        used = np.asarray(fr.sleeper_used)[sel] & (col >= 0) & (col < ns)
        fi, si = np.nonzero(used)
        ys[fi, col[fi, si]] = np.where(np.isfinite(fys[fi, si]), fys[fi, si], far[1])
        yb[fi, col[fi, si]] = np.where(np.isfinite(fyb[fi, si]), fyb[fi, si], far[2])

        voids = {v.sleeper: v for v in sc.voids}
        is_void = np.array([int(i) in voids for i in idx], dtype=bool)
        gap = np.array([voids[int(i)].gap if int(i) in voids else 0.0 for i in idx])
        can = np.array([voids[int(i)].loss < 1.0 if int(i) in voids else True for i in idx])
        state = np.where(is_void[None, :],
                         1 + _gap_closed(ys, yb, gap[None, :], can[None, :]), 0)
        palette = np.array([_pack_rgba(SUPPORT_COLORS[k]) for k in _STATES], dtype=np.uint32)
        labels = np.where(is_void[None, :],
                          np.char.add([f"sleeper {i}: " for i in idx],
                                      np.array(_STATES)[state]), "")
        ix = self.index(self.frames)
        xs = np.broadcast_to(idx * tr.sleeper_spacing, (nf, ns))
        zs = _SLEEPER_TOP - _SLEEPER_HALF[2] - s * ys
        rec.send_columns(self.path("world/sleepers"), indexes=ix, columns=rr.Boxes3D.columns(
            centers=np.stack([xs, np.zeros_like(zs), zs], axis=-1).reshape(-1, 3),
            colors=palette[state].ravel(), labels=labels.ravel().tolist(),
        ).partition([ns] * nf))
        if tr.has_ballast_mass:
            zb = self.ballast_rest(idx)[0][None, :] - s * yb
            rec.send_columns(self.path("world/ballast"), indexes=ix, columns=rr.Boxes3D.columns(
                centers=np.stack([xs, np.zeros_like(zb), zb], axis=-1).reshape(-1, 3),
            ).partition([ns] * nf))

    def void_sleepers_world(self) -> None:
        """Without frames: the void sleepers alone move, with their recorded displacement."""
        rr, rec, res, sc, s = self.rr, self.rec, self.res, self.res.scenario, self.scale
        if not (sc.voids and sc.track.has_sleepers):
            return
        f = self.frames
        nf = len(f)
        ys, _, closed = support_states(res)
        ys, closed = ys[f], closed[f]
        nv = len(sc.voids)
        xs = np.array([v.sleeper for v in sc.voids], dtype=float) * sc.track.sleeper_spacing
        zc = _SLEEPER_TOP - _SLEEPER_HALF[2] - s * ys
        centers = np.stack([np.broadcast_to(xs, ys.shape), np.zeros_like(ys), zc], axis=-1)
        states = np.array(_STATES[1:])[closed]
        colors = np.array([_pack_rgba(SUPPORT_COLORS[k]) for k in states.ravel()],
                          dtype=np.uint32)
        labels = [f"sleeper {v.sleeper}: {st}" for row in states for v, st in zip(sc.voids, row)]
        rec.log(self.path("world/void_sleepers"), rr.Boxes3D.from_fields(
            half_sizes=[_SLEEPER_HALF], fill_mode="solid"), static=True)
        rec.send_columns(self.path("world/void_sleepers"), indexes=self.index(f),
                         columns=rr.Boxes3D.columns(centers=centers.reshape(-1, 3),
                                                    colors=colors, labels=labels,
                                                    ).partition([nv] * nf))

    def vehicle_world(self) -> None:
        """Wheels at their recorded displacement (absolute, like the rail they sit on); car
        body and bogies (or the sprung mass) with the recorded upper DOFs less the static
        suspension compression."""
        rr, rec, res, sc, s = self.rr, self.rec, self.res, self.res.scenario, self.scale
        f = self.frames
        nf = len(f)
        ix = self.index(f)
        pos = res.position[f]
        nw = self.veh.n_wheels
        w = res.wheel_displacement[f]
        xw = pos[:, None] - self.veh.wheel_offsets[None, :]
        rec.log(self.path("world/vehicle/wheels"), rr.Boxes3D.from_fields(
            half_sizes=[(_WHEEL_RADIUS, _WHEEL_HALF_WIDTH, _WHEEL_RADIUS)], colors=[_WHEEL],
            labels=[f"wheel {j + 1}" for j in range(nw)]), static=True)
        rec.send_columns(self.path("world/vehicle/wheels"), indexes=ix, columns=rr.Boxes3D.columns(
            centers=np.stack([xw, np.zeros_like(xw), _WHEEL_RADIUS - s * w],
                             axis=-1).reshape(-1, 3),
        ).partition([nw] * nf))
        if self.q is None:
            return
        # at zero wheel displacement the static state compresses the suspension only
        dq = self.q[f] - self.veh.static_upper(np.zeros(nw))[None, :]
        z_top = 2 * _WHEEL_RADIUS + 0.05
        if sc.vehicle.kind == "ten_dof":
            v = sc.vehicle
            offs = np.array([v.l1 + v.l2, v.l2, 2 * v.l1 + v.l2])
            half = [(v.l1 + _CAR_HALF[0], _CAR_HALF[1], _CAR_HALF[2]),
                    (v.l2 + _BOGIE_HALF[0], _BOGIE_HALF[1], _BOGIE_HALF[2]),
                    (v.l2 + _BOGIE_HALF[0], _BOGIE_HALF[1], _BOGIE_HALF[2])]
            z_bogie = z_top + _BOGIE_HALF[2]
            z0 = np.array([z_bogie + _BOGIE_HALF[2] + 0.3 + _CAR_HALF[2], z_bogie, z_bogie])
            bounce, pitch = dq[:, 0::2], dq[:, 1::2]
        else:  # a sprung mass above a single wheel
            offs, half = np.zeros(1), [_SPRUNG_HALF]
            z0 = np.array([z_top + 0.2 + _SPRUNG_HALF[2]])
            bounce, pitch = dq[:, :1], np.zeros((nf, 1))
        nb = len(offs)
        _, _, names = _upper_names(sc.vehicle.kind, self.q.shape[1])
        rec.log(self.path("world/vehicle/bodies"), rr.Boxes3D.from_fields(
            half_sizes=half, colors=[_BODY], labels=list(dict.fromkeys(names))), static=True)
        xb = pos[:, None] - offs[None, :]
        rec.send_columns(self.path("world/vehicle/bodies"), indexes=ix, columns=rr.Boxes3D.columns(
            centers=np.stack([xb, np.zeros_like(xb), z0[None, :] - s * bounce],
                             axis=-1).reshape(-1, 3),
            quaternions=_quat_y(np.arctan(s * pitch)).reshape(-1, 4),
        ).partition([nb] * nf))

    def about(self) -> None:
        res, sc = self.res, self.res.scenario
        daf = res.daf
        framed = self.fr is not None
        lines = [
            f"# {sc.name} at {sc.speed * 3.6:.1f} km/h",
            "",
            f"Static wheel load {res.static_wheel_load[0] / 1e3:.2f} kN; max contact force "
            f"{np.max(res.max_contact_force) / 1e3:.2f} kN; DAF {np.max(daf):.3f} "
            f"(per wheel {', '.join(f'{d:.3f}' for d in daf)})"
            + ("; **the solution diverged**" if res.diverged else "") + ".",
            "",
            "Voids: " + (", ".join(f"sleeper {v.sleeper} (gap {v.gap * 1e3:.2f} mm, loss "
                                   f"{v.loss:.2f})" for v in sc.voids) or "none") + ".",
            "",
            "Timelines: `time` [s] since the start of the run; `position_mm` = x of the front "
            "wheel [mm] (sleeper i at x = i x "
            f"{sc.track.sleeper_spacing:g} m). Downward displacement is positive.",
            "",
            "Plots: the simulated channels unchanged, every recorded step: contact force, rail "
            "deflection and wheel displacement under each wheel, the void sleepers and the "
            "ballast masses under them (their far-field rest value while outside the "
            "simulated segment), car body and bogie bounce and pitch (absolute, the static "
            "suspension compression included).",
            "",
            f"3-D view: vertical displacements exaggerated x{self.scale:g}; one frame every "
            f"{self.every} recorded step(s)"
            + (", each a snapshot of the whole simulated segment" if framed else
               " (no frames of the segment were recorded with this result)") + ".",
            "",
        ]
        gap_rule = ("blue = gap closed (the sleeper has moved down relative to its ballast by "
                    "more than the gap and some support remains: the support is engaged)")
        if framed:
            lines += [
                "* Rail: a line through the computed nodal deflections of the truncated "
                "segment that moves with the train.",
                "* Sleepers: every sleeper at its computed displacement; grey = supported, "
                f"void sleepers orange = hanging, {gap_rule}.",
                "* Ballast masses: under every sleeper, at their computed displacement; under "
                "a void darker and lowered by the gap (same exaggeration)."
                if sc.track.has_ballast_mass else "* No ballast masses on this track.",
                "* Outside the truncated segment the model does not simulate the track: "
                "sleepers and ballast are drawn there at their far-field rest position.",
            ]
        else:
            lines += [
                "* Rail: drawn over the truncated segment that moves with the train. This "
                "result holds the rail deflection under the wheels only; the line is a "
                "superposition of Winkler influence lines (one per wheel, equivalent "
                "foundation of pad, ballast and subgrade in series) fitted to the recorded "
                "deflection under every wheel; it is not the computed rail profile between "
                "and beyond the wheels (run with frames for that).",
                "* Sleepers: grey = supported, at rest (not in this result); void sleepers "
                f"move with their recorded displacement, orange = hanging, {gap_rule}. "
                "Outside the truncated segment a void sleeper is drawn at rest.",
                "* Ballast masses: static boxes at rest; under a void darker and lowered by "
                "the gap (same exaggeration).",
            ]
        lines.append(
            "* Wheels: recorded displacement. Car body and bogies: the recorded upper vehicle "
            "DOFs, drawn less the static suspension compression so that at rest they sit on "
            "their wheels; pitch drawn as atan(scale x angle).")
        self.rec.log(self.path("about"), self.rr.TextDocument("\n".join(lines),
                                                              media_type="text/markdown"),
                     static=True)

    def blueprint(self, name: str | None = None):
        import rerun.blueprint as rrb

        p, sc = self.path, self.res.scenario
        tabs = []
        if sc.voids:
            tabs.append(rrb.TimeSeriesView(origin=p("series/void_sleeper_displacement_m"),
                                           name="Void sleepers [m]"))
            if sc.track.has_ballast_mass:
                tabs.append(rrb.TimeSeriesView(origin=p("series/void_ballast_displacement_m"),
                                               name="Ballast under the voids [m]"))
        tabs.append(rrb.TimeSeriesView(origin=p("series/wheel_displacement_m"),
                                       name="Wheel displacement [m]"))
        if self.q is not None:
            tabs.append(rrb.TimeSeriesView(origin=p("series/body_bounce_m"),
                                           name="Car body / bogie bounce [m]"))
            if _upper_names(sc.vehicle.kind, self.q.shape[1])[1]:
                tabs.append(rrb.TimeSeriesView(origin=p("series/body_pitch_rad"),
                                               name="Car body / bogie pitch [rad]"))
        tabs.append(rrb.TextDocumentView(origin=p("about"), name="About"))
        # camera beside the track, framing the vehicle at the start and the voids ahead
        x0 = float(self.res.position[0])
        x_lo = x0 - float(self.veh.wheel_offsets[-1]) - 4.0
        x_hi = max([x0 + 4.0] + [v.sleeper * sc.track.sleeper_spacing + 2.0 for v in sc.voids
                                 if sc.track.has_sleepers])
        x_mid, span = 0.5 * (x_lo + x_hi), x_hi - x_lo
        eye = rrb.EyeControls3D(position=[x_mid, -0.95 * span, 0.3 * span],
                                look_target=[x_mid, 0.0, 0.0], eye_up=[0.0, 0.0, 1.0])
        return rrb.Horizontal(
            rrb.Spatial3DView(origin=p("world"), eye_controls=eye,
                              name=f"Track and vehicle (vertical x{self.scale:g})"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin=p("series/contact_force_N"), name="Contact force [N]"),
                rrb.TimeSeriesView(origin=p("series/rail_deflection_m"),
                                   name="Rail deflection under the wheels [m]"),
                rrb.Tabs(*tabs),
            ),
            column_shares=[3, 2], name=name or sc.name,
        )


def _log_ensemble(rec, ens: EnsembleDAF) -> None:
    import rerun as rr

    ids = np.asarray(ens.sample_id, dtype=np.int64)
    daf = np.asarray(ens.daf, dtype=float)
    ok = np.isfinite(daf)
    ids, daf, speed = ids[ok], daf[ok], np.asarray(ens.speed_kmh, dtype=float)[ok]
    if not len(daf):
        return
    o = np.argsort(ids, kind="stable")
    rec.log("/ensemble/daf", rr.SeriesPoints(names=["DAF"], marker_sizes=[2.0]), static=True)
    rec.send_columns("/ensemble/daf", indexes=[rr.TimeColumn("sample", sequence=ids[o])],
                     columns=rr.Scalars.columns(scalars=daf[o]))
    rec.log("/ensemble/speed_kmh", rr.SeriesPoints(names=["speed [km/h]"], marker_sizes=[2.0]),
            static=True)
    rec.send_columns("/ensemble/speed_kmh", indexes=[rr.TimeColumn("sample", sequence=ids[o])],
                     columns=rr.Scalars.columns(scalars=speed[o]))
    lo, hi = float(daf.min()), float(daf.max())
    n_bins = int(min(50, max(5, math.ceil(math.sqrt(len(daf))))))
    counts, edges = np.histogram(daf, bins=n_bins, range=(lo, hi if hi > lo else lo + 1e-3))
    rec.log("/ensemble/daf_histogram", rr.BarChart(counts.astype(np.float64),
                                                   abscissa=0.5 * (edges[1:] + edges[:-1])),
            static=True)
    thr = ", ".join(f"P(DAF > {t:g}) = {np.mean(daf > t):.3f}" for t in ens.thresholds)
    rec.log("/ensemble/about", rr.TextDocument(
        f"# DAF over {len(daf)} samples\n\nmin {lo:.3f}, median {np.median(daf):.3f}, "
        f"max {hi:.3f}. {thr}\n\n`/ensemble/daf` on the `sample` timeline (sample id); "
        "`/ensemble/daf_histogram`: counts per DAF bin (x axis: bin centre DAF). The other "
        "tabs are the most severe samples, re-run with recording on.",
        media_type="text/markdown"), static=True)


def _ensemble_blueprint():
    import rerun.blueprint as rrb

    return rrb.Horizontal(
        rrb.Vertical(rrb.BarChartView(origin="/ensemble/daf_histogram",
                                      name="DAF distribution (counts)"),
                     rrb.TextDocumentView(origin="/ensemble/about", name="Summary")),
        rrb.Vertical(rrb.TimeSeriesView(origin="/ensemble/daf",
                                        name="DAF per sample (timeline sample)"),
                     rrb.TimeSeriesView(origin="/ensemble/speed_kmh",
                                        name="Speed per sample (timeline sample)")),
        name="ensemble")


def write_recording(results: RunResult | Sequence[RunResult], path: str | Path, *,
                    names: Sequence[str] | None = None, every: int | None = None,
                    scale: float | None = None, spawn: bool = False,
                    ensemble: EnsembleDAF | None = None, sweep: Sequence | None = None,
                    spawn_port: int = 9876) -> Path:
    """Write ``results`` (one RunResult, or several as separate entity trees) to ``path``.

    names
        Entity roots, one per result (default: the root for a single result, ``case_k``
        for several; ``/`` and spaces are replaced).
    every
        One 3-D frame per ``every`` recorded steps; the time series keep every recorded
        step. Default: the result's frames (``RunResult.frames``), or without frames at most
        ``MAX_AUTO_FRAMES`` frames. With frames, ``every`` must be a multiple of their
        decimation (ValueError otherwise): run with ``frame_every=frame_every_for(scenario,
        every)``.
    scale
        Vertical exaggeration of the 3-D view (default: a round factor per result).
    spawn
        Also stream to a Rerun viewer (``rr.spawn``) when a display is available; without a
        display only the file is written.
    ensemble
        DAF of every sample of a Monte Carlo run, logged under ``/ensemble``.
    sweep
        Rows of a ``tmem sweep`` grid (``tmem.sweep.SweepRow``): DAF per case against the
        speed, logged under ``/sweep`` on the ``speed_kmh`` timeline (km/h, rounded).

    A result without frames is drawn with a fitted rail line and sleepers at rest (labelled
    so). Returns the path. Raises RecordingError if Rerun is disabled or nothing was written.
    The file appears complete or not at all (written under a temporary name, then moved).
    """
    import rerun as rr
    import rerun.blueprint as rrb

    if isinstance(results, RunResult):
        results = [results]
    results = list(results)
    if names is None:
        names = [""] if len(results) == 1 else [f"case_{k}" for k in range(len(results))]
    if len(names) != len(results):
        raise ValueError(f"{len(names)} names for {len(results)} results")
    roots = ["/" + str(n).strip("/").replace("/", "_").replace(" ", "_") if n else ""
             for n in names]
    if len(set(roots)) != len(roots):
        raise ValueError(f"entity roots must differ: {roots}")
    if every is not None and every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    path = Path(path)
    check_enabled()
    trees = [_Tree(r, root, every, scale) for r, root in zip(results, roots)]
    views = ([_ensemble_blueprint()] if ensemble is not None else []) + (
        [_sweep_blueprint()] if sweep else []) + [
        t.blueprint(name=(root.strip("/") or None)) for t, root in zip(trees, roots)]
    layout = views[0] if len(views) == 1 else rrb.Tabs(*views)
    bp = rrb.Blueprint(layout, rrb.TimePanel(timeline="position_mm"), collapse_panels=False)

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    rec = rr.RecordingStream("tmem")
    viewer = spawn and display_available()
    if viewer:
        rr.spawn(port=spawn_port, connect=False)
        rec.set_sinks(rr.FileSink(str(tmp)),
                      rr.GrpcSink(f"rerun+http://127.0.0.1:{spawn_port}/proxy"),
                      default_blueprint=bp)
    else:
        rec.save(str(tmp), default_blueprint=bp)
    if len(results) == 1:
        rec.send_recording_name(results[0].scenario.name)
    try:
        if ensemble is not None:
            _log_ensemble(rec, ensemble)
        if sweep:
            _log_sweep(rec, sweep)
        for t in trees:
            t.log(rec)
    finally:
        rec.flush(timeout_sec=30.0)
        rec.disconnect()
    if not tmp.exists() or tmp.stat().st_size == 0:
        raise RecordingError(f"Rerun wrote nothing to {path} (is RERUN={os.environ.get('RERUN')!r} "
                             "set?)")
    os.replace(tmp, path)
    return path


def spawn_note(spawn: bool) -> str | None:
    """A message for ``--spawn`` without a display (None when there is nothing to say)."""
    if spawn and not display_available():
        return ("no display (DISPLAY/WAYLAND_DISPLAY unset): the recording was only written; "
                "open it with `rerun FILE.rrd`" + ("" if shutil.which("rerun") else
                                                  " or `python -m rerun FILE.rrd`"))
    return None


# ------------------------------------------------------------------------------ sweeps
def _log_sweep(rec, rows) -> None:
    import rerun as rr

    cases = sorted({r.case for r in rows})
    speeds = sorted({r.speed_kmh for r in rows})
    daf = {(r.case, r.speed_kmh): r.daf for r in rows}
    for case in cases:
        pts = [(v, daf[(case, v)]) for v in speeds
               if (case, v) in daf and np.isfinite(daf[(case, v)])]
        if not pts:
            continue
        v, d = (np.array(a) for a in zip(*pts))
        rec.log(f"/sweep/daf/case_{case}", rr.SeriesLines(names=[f"case {case}"]), static=True)
        rec.send_columns(f"/sweep/daf/case_{case}",
                         indexes=[rr.TimeColumn("speed_kmh", sequence=np.rint(v).astype(np.int64))],
                         columns=rr.Scalars.columns(scalars=d))
    # bars per case at the speed nearest 320 km/h (the paper's Fig. 6): seen on any timeline
    v0 = min(speeds, key=lambda v: (abs(v - 320.0), v))
    bars = np.array([daf.get((c, v0), np.nan) for c in cases], dtype=float)
    rec.log("/sweep/daf_by_case", rr.BarChart(np.nan_to_num(bars), abscissa=np.array(cases, float)),
            static=True)
    head = "| km/h | " + " | ".join(f"case {c}" for c in cases) + " |"
    table = [head, "|" + "---|" * (len(cases) + 1)] + [
        f"| {v:g} | " + " | ".join(f"{daf.get((c, v), np.nan):.3f}" for c in cases) + " |"
        for v in speeds]
    rec.log("/sweep/about", rr.TextDocument(
        f"# Sweep: {len(cases)} void patterns x {len(speeds)} speeds\n\n"
        "DAF = max contact force / static wheel load. Case 1: one hanging sleeper; case "
        "k >= 2: two, with k - 1 supported sleepers between.\n\n" + "\n".join(table) + "\n\n"
        f"Bars: the DAF of each case at {v0:g} km/h. The DAF-against-speed plot uses the "
        "`speed_kmh` timeline (km/h, rounded): pick it in the time panel (the other tabs, the "
        "cases re-run with recording on, use `position_mm` or `time`).",
        media_type="text/markdown"), static=True)


def _sweep_blueprint():
    import rerun.blueprint as rrb

    return rrb.Horizontal(
        rrb.Vertical(rrb.BarChartView(origin="/sweep/daf_by_case", name="DAF per case"),
                     rrb.TimeSeriesView(origin="/sweep/daf",
                                        name="DAF against speed (timeline speed_kmh)")),
        rrb.TextDocumentView(origin="/sweep/about", name="DAF table"), name="sweep")


def record_sweep(points: Sequence, rows: Sequence, path: str | Path, *,
                 every: int | None = None, spawn: bool = False) -> tuple[Path, list]:
    """Re-run the grid points that the sweep's contact-force figure shows (``SweepPoint.
    recorded``; without any, the three with the largest DAF) with every step recorded and
    frames on, and write them with the DAF of every grid point (``rows``) to ``path``.
    Returns (path, the re-run points)."""
    import dataclasses

    from .simulate import run_batch

    check_enabled()
    chosen = [p for p in points if p.recorded]
    if not chosen:
        daf = {(r.case, r.speed_kmh): r.daf for r in rows}
        ranked = sorted((p for p in points if np.isfinite(daf[(p.case, p.speed_kmh)])),
                        key=lambda p: -daf[(p.case, p.speed_kmh)])
        chosen = ranked[:3]
    scenarios = [dataclasses.replace(p.scenario, numerics=dataclasses.replace(
        p.scenario.numerics, record_every=1)) for p in chosen]
    frame_every = max((frame_every_for(sc, every) for sc in scenarios), default=1)
    results = run_batch(scenarios, record=True, frame_every=frame_every) if chosen else []
    names = [f"case_{p.case}_{p.speed_kmh:g}kmh".replace(".", "_") for p in chosen]
    write_recording(results, path, names=names, every=every, spawn=spawn, sweep=rows)
    return Path(path), chosen


# ------------------------------------------------------------------------------ ensembles
def worst_samples(samples_file: str | Path, n: int) -> list[int]:
    """Ids of the ``n`` samples with the largest DAF (diverged samples excluded)."""
    import pyarrow.parquet as pq

    t = pq.read_table(samples_file, columns=["sample_id", "daf", "status"])
    ids = np.asarray(t.column("sample_id").to_numpy())
    daf = np.asarray(t.column("daf").to_numpy(zero_copy_only=False), dtype=float)
    ok = (np.array(t.column("status").to_pylist()) == "ok") & np.isfinite(daf)
    ids, daf = ids[ok], daf[ok]
    order = np.lexsort((ids, -daf))  # largest DAF first, ties by id
    return [int(i) for i in ids[order[:n]]]


def record_worst_samples(out_dir: str | Path, base: dict, spec, path: str | Path, n: int = 3, *,
                         every: int | None = None, spawn: bool = False) -> tuple[Path, list[int]]:
    """Re-run the ``n`` most severe samples of the Monte Carlo run in ``out_dir`` (from its
    samples.parquet) with recording and frames on (``every``: recorded rows per 3-D frame,
    default one decimation for all that keeps each at most ``MAX_AUTO_FRAMES`` frames), and
    write them with the DAF distribution of all samples to ``path``. A sample depends only
    on the seed and its id, so the re-run is the sample of the table. Returns (path, sample
    ids recorded, most severe first)."""
    import pyarrow.parquet as pq

    from .ensemble import draw_sample, sample_scenario
    from .simulate import run_batch

    out_dir = Path(out_dir)
    samples_file = out_dir / "samples.parquet"
    ids = worst_samples(samples_file, n)
    check_enabled()
    draws = [draw_sample(spec, i) for i in ids]
    scenarios = [sample_scenario(base, d) for d in draws]
    frame_every = max((frame_every_for(sc, every) for sc in scenarios), default=1)
    results = run_batch(scenarios, record=True, frame_every=frame_every) if ids else []
    t = pq.read_table(samples_file, columns=["sample_id", "daf", "speed_kmh"])
    ens = EnsembleDAF(np.asarray(t.column("sample_id").to_numpy()),
                      np.asarray(t.column("daf").to_numpy(zero_copy_only=False), dtype=float),
                      np.asarray(t.column("speed_kmh").to_numpy(zero_copy_only=False), dtype=float),
                      tuple(spec.thresholds))
    write_recording(results, path, names=[f"sample_{i}" for i in ids], every=every, spawn=spawn,
                    ensemble=ens)
    return Path(path), ids
