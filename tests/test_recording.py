"""Rerun recordings: what is written is what was simulated, read back from the .rrd file.

Every test reads the file with ``rerun.chunk.RrdReader`` (no viewer). ``RERUN=off`` in the
environment makes the Rerun SDK write nothing at all, so the tests unset it for themselves
and check that the file exists; one test checks that ``RERUN=off`` is refused loudly.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from tmem.io import recording as rec_mod
from tmem.cli import app
from tmem.scenario import load_scenario

REPO_ROOT = Path(__file__).resolve().parent.parent
CASE1 = REPO_ROOT / "scenarios" / "paper_4_2_case1.toml"
MC_DEFAULT = REPO_ROOT / "scenarios" / "montecarlo_default.toml"
# coarse and short (a few seconds): the void at x = 0 is crossed by all four wheels
COARSE = ["numerics.dt_s=5e-5", "numerics.element_length_m=0.5", "numerics.run_in_m=11",
          "numerics.passage_m=26"]
SET = [a for kv in COARSE for a in ("--set", kv)]
MC_SET = [*SET[:6], "--set", "numerics.run_in_coarse_s=0.1"]  # 9.7 m of the 11 m at 350 km/h

runner = CliRunner()


@pytest.fixture(scope="module", autouse=True)
def _rerun_enabled():
    """Rerun must be enabled here: with RERUN=off the SDK writes no file at all."""
    saved = os.environ.pop("RERUN", None)
    yield
    if saved is not None:
        os.environ["RERUN"] = saved


@pytest.fixture(scope="module")
def case1(tmp_path_factory, _rerun_enabled):
    """The coarse case 1 simulated once with frames at the recording's default 3-D
    decimation (as the CLI runs it), and its recording (default options)."""
    from tmem.simulate import n_recorded, run

    model, _ = load_scenario(CASE1, COARSE)
    result = run(model, frame_every=rec_mod.frame_every_for(n_recorded(model)))
    path = tmp_path_factory.mktemp("rec") / "case1.rrd"
    rec_mod.write_recording(result, path)
    return result, path


# ------------------------------------------------------------------------------ reading
def _chunks(path: Path, entity: str):
    from rerun.chunk import RrdReader

    assert path.exists() and path.stat().st_size > 0, f"{path} was not written"
    return [ch for ch in RrdReader(str(path)).stream().collect().stream()
            if ch.entity_path == entity]


def _entities(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return {ch.entity_path for ch in RrdReader(str(path)).stream().collect().stream()}


def _temporal(path: Path, entity: str, column: str):
    """Rows of the temporal chunks of ``entity``, sorted by time: (time [s], position_mm,
    values as a list of per-row lists)."""
    ts, ps, vs = [], [], []
    for ch in _chunks(path, entity):
        if ch.is_static:
            continue
        rb = ch.to_record_batch()
        ts.append(rb.column("time").cast(pa.int64()).to_numpy() * 1e-9)
        ps.append(rb.column("position_mm").to_numpy())
        vs.extend(rb.column(column).to_pylist())
    assert ts, f"no temporal rows on {entity}"
    t, p = np.concatenate(ts), np.concatenate(ps)
    o = np.argsort(t, kind="stable")
    return t[o], p[o], [vs[k] for k in o]


def _series(path: Path, entity: str):
    t, p, v = _temporal(path, entity, "Scalars:scalars")
    return t, p, np.array(v, dtype=float)


def _static(path: Path, entity: str, column: str):
    chunks = [ch for ch in _chunks(path, entity) if ch.is_static]
    assert len(chunks) == 1, f"{entity}: {len(chunks)} static chunks"
    return chunks[0].to_record_batch().column(column).to_pylist()[0]


def _scale(path: Path, entity: str = "/world/rail") -> float:
    """The exaggeration factor stated in the rail's label ("rail, ... x{scale} ...")."""
    label = _static(path, entity, "LineStrips3D:labels")[0]
    return float(label.split(" x", 1)[1].split()[0])


# Rerun stores positions as float32: a drawn coordinate is the exact one to within half an
# ulp of float32, a relative 2^-24; compare with twice that.
F32 = 2.0 ** -23


# ------------------------------------------------------------------------------ tests
def test_cli_run_recording_without_rerun_every_draws_the_default_frames(tmp_path):
    """`tmem run --rerun FILE` alone (README's command) runs with frames and draws the
    default number of 3-D frames (tmem.io.recording.frame_every_for)."""
    from tmem.simulate import n_recorded

    out, rrd = tmp_path / "out", tmp_path / "case1.rrd"
    r = runner.invoke(app, ["run", str(CASE1), "--out", str(out), *SET, "--rerun", str(rrd)],
                      prog_name="tmem")
    assert r.exit_code == 0, r.output
    n = n_recorded(load_scenario(CASE1, COARSE)[0])
    _, _, strips = _temporal(rrd, "/world/rail", "LineStrips3D:strips")
    assert len(strips) == math.ceil(n / rec_mod.frame_every_for(n)) > 100


def test_cli_run_recording_holds_the_simulated_contact_forces(tmp_path, monkeypatch):
    """`tmem run --rerun` writes a file whose contact-force series is bit for bit the
    simulated one (the run's timeseries.parquet), on the `time` and `position_mm`
    timelines; `--spawn` without a display only writes the file and says so."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out, rrd = tmp_path / "out", tmp_path / "case1.rrd"
    r = runner.invoke(app, ["run", str(CASE1), "--out", str(out), *SET, "--rerun", str(rrd),
                            "--rerun-every", "20", "--spawn"], prog_name="tmem")
    assert r.exit_code == 0, r.output
    assert rrd.exists() and rrd.stat().st_size > 0, "no recording written"
    assert "no display" in r.stderr
    ts = pq.read_table(out / "timeseries.parquet")
    t, pos, force = _series(rrd, "/series/contact_force_N")
    expected = np.column_stack([ts.column(f"contact_force_N_w{j}").to_numpy() for j in range(1, 5)])
    assert force.shape == expected.shape
    assert np.array_equal(force, expected)
    assert np.allclose(t, ts.column("t_s").to_numpy(), rtol=0, atol=1e-9)  # ns resolution
    assert np.array_equal(pos, np.round(ts.column("position_m").to_numpy() * 1e3).astype(np.int64))
    # the 3-D frames are decimated, the series are not; the run kept frames for them
    _, _, strips = _temporal(rrd, "/world/rail", "LineStrips3D:strips")
    assert len(strips) == math.ceil(len(t) / 20)
    assert "nodal deflection" in _static(rrd, "/world/rail", "LineStrips3D:labels")[0]
    _, _, body = _series(rrd, "/series/body_bounce_m")
    assert np.array_equal(body[:, 0], ts.column("car_body_displacement_m").to_numpy())


def test_recording_series_equal_the_result(case1):
    """Every recorded channel of RunResult is in the file unchanged (float64): the wheel
    channels, the car body and bogie DOFs (recorded by the engine, not reconstructed), the
    void sleeper and the ballast mass under it; a sleeper or ballast mass outside the
    truncated segment (NaN) would show its far-field rest value (0)."""
    result, path = case1
    q = result.vehicle_upper
    for entity, values in [("/series/contact_force_N", result.contact_force),
                           ("/series/rail_deflection_m", result.rail_deflection),
                           ("/series/wheel_displacement_m", result.wheel_displacement),
                           ("/series/body_bounce_m", q[:, 0::2]),
                           ("/series/body_pitch_rad", q[:, 1::2])]:
        _, _, v = _series(path, entity)
        assert v.shape == values.shape and np.array_equal(v, values), entity
    assert np.ptp(q[:, 0]) > 0  # the car body moves
    for entity, raw in [("/series/void_sleeper_displacement_m", result.void_sleeper_displacement),
                        ("/series/void_ballast_displacement_m", result.void_ballast_displacement)]:
        _, _, v = _series(path, entity)
        assert np.all(np.isfinite(raw)) or np.any(np.isnan(raw))  # NaN only outside
        assert np.array_equal(v, np.where(np.isnan(raw), 0.0, raw)), entity
    names = _static(path, "/series/contact_force_N", "SeriesLines:names")
    assert names == ["wheel 1", "wheel 2", "wheel 3", "wheel 4"]
    assert _static(path, "/series/body_bounce_m", "SeriesLines:names") == [
        "car body", "front bogie", "rear bogie"]
    assert _static(path, "/series/void_ballast_displacement_m", "SeriesLines:names") == [
        "ballast under sleeper 0"]


def test_rail_line_is_the_computed_nodal_deflection(case1):
    """The 3-D rail at every frame passes through the engine's rail nodes: x = position +
    node_r, z = -scale x nodal deflection (frames.rail_deflection), to float32 round-off;
    the 3-D frames are the engine's frames."""
    result, path = case1
    fr = result.frames
    t, pos_mm, strips = _temporal(path, "/world/rail", "LineStrips3D:strips")
    assert np.allclose(t, result.t[fr.rows], rtol=0, atol=1e-9)
    strips = np.array(strips)  # (frames, 1 strip, n_nodes, 3)
    assert strips.shape == (len(fr.rows), 1, len(fr.node_r), 3)
    s = _scale(path)
    x = result.position[fr.rows][:, None] + fr.node_r[None, :]
    z = -s * fr.rail_deflection
    assert np.allclose(strips[:, 0, :, 0], x, rtol=F32, atol=0)
    assert np.allclose(strips[:, 0, :, 2], z, rtol=F32, atol=0)
    assert np.max(np.abs(z)) > 0.05  # drawn exaggerated, not flat


def test_sleepers_and_ballast_move_with_the_frames(case1):
    """One box per sleeper the segment passes over: inside the segment at its frame
    displacement (scaled), outside at rest; the void sleeper 0 is 'hanging' throughout
    (support fully lost), every other sleeper 'supported'. The ballast boxes move with the
    ballast masses of the frames; the one under the void is marked."""
    result, path = case1
    fr, ls = result.frames, result.scenario.track.sleeper_spacing
    s = _scale(path)
    _, _, centers = _temporal(path, "/world/sleepers", "Boxes3D:centers")
    _, _, colors = _temporal(path, "/world/sleepers", "Boxes3D:colors")
    _, _, labels = _temporal(path, "/world/sleepers", "Boxes3D:labels")
    _, _, ballast = _temporal(path, "/world/ballast", "Boxes3D:centers")
    centers, colors, ballast = np.array(centers), np.array(colors), np.array(ballast)
    nf, ns, _ = centers.shape
    assert nf == len(fr.rows) and ballast.shape == centers.shape
    idx = np.round(centers[0, :, 0] / ls).astype(int)
    assert np.array_equal(idx, np.arange(idx[0], idx[0] + ns))  # consecutive sleepers
    assert np.allclose(centers[:, :, 0], idx * ls, rtol=F32, atol=0)
    # drawn heights at zero displacement (the far field of this weightless track; gap 0)
    z_rest = rec_mod._SLEEPER_TOP - rec_mod._SLEEPER_HALF[2]
    zb_rest = z_rest - rec_mod._SLEEPER_HALF[2] - rec_mod._BALLAST_HALF[2]
    drawn = np.full((nf, ns), np.nan)
    drawn_b = np.full((nf, ns), np.nan)
    used = fr.sleeper_used
    for k in range(nf):
        col = fr.sleeper_index[k, used[k]] - idx[0]
        drawn[k, col] = fr.sleeper_displacement[k, used[k]]
        drawn_b[k, col] = fr.ballast_displacement[k, used[k]]
    inside = np.isfinite(drawn)
    assert inside.sum() > 0.5 * inside.size and not inside.all()
    z = np.where(inside, z_rest - s * np.nan_to_num(drawn), z_rest)
    zb = np.where(inside, zb_rest - s * np.nan_to_num(drawn_b), zb_rest)
    assert np.allclose(centers[:, :, 2], z, rtol=F32, atol=F32)
    assert np.allclose(ballast[:, :, 2], zb, rtol=F32, atol=F32)
    void = int(np.nonzero(idx == 0)[0][0])
    assert np.ptp(centers[:, void, 2]) > 0.01  # the hanging sleeper visibly moves
    hanging = rec_mod._pack_rgba(rec_mod.SUPPORT_COLORS["hanging"])
    supported = rec_mod._pack_rgba(rec_mod.SUPPORT_COLORS["supported"])
    assert set(colors[:, void]) == {hanging}
    assert set(np.delete(colors, void, axis=1).ravel()) == {supported}
    assert {row[void] for row in labels} == {"sleeper 0: hanging"}
    ballast_labels = _static(path, "/world/ballast", "Boxes3D:labels")
    assert ballast_labels[void].startswith("void under sleeper 0")
    half = _static(path, "/world/sleepers", "Boxes3D:half_sizes")  # one, for every box
    assert np.allclose(half, [rec_mod._SLEEPER_HALF], rtol=F32, atol=0)


def test_bodies_move_with_the_recorded_upper_dofs(case1):
    """The car body and bogie boxes bounce with vehicle_upper (scaled) and pitch by
    atan(scale x angle) about the lateral axis."""
    result, path = case1
    s, f = _scale(path), result.frames.rows
    _, _, centers = _temporal(path, "/world/vehicle/bodies", "Boxes3D:centers")
    _, _, quats = _temporal(path, "/world/vehicle/bodies", "Boxes3D:quaternions")
    centers, quats = np.array(centers), np.array(quats)  # (frames, 3 bodies, 3 or 4)
    q = result.vehicle_upper[f]
    assert np.allclose(centers[:, :, 2] - centers[:1, :, 2], -s * (q[:, 0::2] - q[:1, 0::2]),
                       rtol=0, atol=1e-6)
    assert np.allclose(2 * np.arctan2(quats[..., 1], quats[..., 3]),
                       np.arctan(s * q[:, 1::2]), rtol=0, atol=1e-6)
    assert _static(path, "/world/vehicle/bodies", "Boxes3D:labels") == [
        "car body", "front bogie", "rear bogie"]


def test_a_result_without_frames_is_refused(case1, tmp_path):
    """The recording draws the engine's frames and computes no mechanics of its own: a
    result with recorded rows but no frames is refused with a message that says how to run
    it, and nothing is written."""
    result = dataclasses.replace(case1[0], frames=None)
    path = tmp_path / "no_frames.rrd"
    with pytest.raises(ValueError, match="frame_every"):
        rec_mod.write_recording(result, path)
    assert not path.exists() and not list(tmp_path.iterdir())


def test_static_parts_are_static(case1):
    """What does not move is logged once, as static data (no timeline): the rail at rest,
    the text, and the fixed appearance of the moving parts (half sizes, fixed colours and
    labels); their positions and the series are temporal on both timelines."""
    _, path = case1
    for entity in ("/world/rail_undeformed", "/about"):
        chunks = _chunks(path, entity)
        assert chunks and all(ch.is_static for ch in chunks), entity
        assert sum(ch.num_rows for ch in chunks) == 1, entity
    for entity, moving in [("/world/rail", "LineStrips3D:strips"),
                           ("/world/sleepers", "Boxes3D:centers"),
                           ("/world/ballast", "Boxes3D:centers"),
                           ("/world/vehicle/wheels", "Boxes3D:centers"),
                           ("/world/vehicle/bodies", "Boxes3D:centers"),
                           ("/series/contact_force_N", "Scalars:scalars")]:
        chunks = _chunks(path, entity)
        static = [ch for ch in chunks if ch.is_static]
        temporal = [ch for ch in chunks if not ch.is_static]
        assert temporal and len(static) == 1 and static[0].num_rows == 1, entity
        assert moving not in static[0].to_record_batch().schema.names, entity
        assert all(set(ch.timeline_names) == {"time", "position_mm"} for ch in temporal), entity


def test_support_state_gap_closed_when_compression_exceeds_the_gap(case1):
    """A void with a gap and some support left is 'gap closed' exactly while its sleeper
    has moved down relative to its ballast mass by more than the gap (the engine's support
    law); a fully lost support stays 'hanging'."""
    from tmem.model import Void

    result, _ = case1
    sc = dataclasses.replace(result.scenario, voids=(Void(0, loss=0.5, gap=2e-4),
                                                     Void(3, loss=1.0, gap=0.0)))
    ys = np.array([[np.nan, np.nan], [1e-4, 1e-4], [3e-4, 3e-4], [1e-4, 5e-4], [3e-4, 3e-4]])
    yb = np.array([[np.nan, np.nan], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [2e-4, 0.0]])
    syn = dataclasses.replace(result, scenario=sc, void_sleeper_displacement=ys,
                              void_ballast_displacement=yb)
    shown, shown_b, closed = rec_mod.support_states(syn)
    assert np.array_equal(closed, [[0, 0], [0, 0], [1, 0], [0, 0], [0, 0]])
    assert np.array_equal(shown[0], [0.0, 0.0]) and np.array_equal(shown_b[0], [0.0, 0.0])


def test_several_results_are_separate_trees(case1, tmp_path):
    """write_recording with several results (what `tmem sweep` calls) keeps each under
    its own root, with its own series and geometry."""
    result, _ = case1
    every = 10 * int(result.frames.rows[1])  # a multiple of the frames' decimation
    path = rec_mod.write_recording([result, result], tmp_path / "two.rrd",
                                   names=["case_1", "case_3"], every=every)
    ents = _entities(path)
    for root in ("/case_1", "/case_3"):
        assert f"{root}/series/contact_force_N" in ents
        assert f"{root}/world/sleepers" in ents
        _, _, v = _series(path, f"{root}/series/contact_force_N")
        assert np.array_equal(v, result.contact_force)
        _, _, strips = _temporal(path, f"{root}/world/rail", "LineStrips3D:strips")
        assert len(strips) == math.ceil(len(result.t) / every)
    assert not any(e.startswith("/series") for e in ents)


def test_every_must_be_a_multiple_of_the_frames(case1, tmp_path):
    """3-D frames between the engine's frames do not exist: such an ``every`` is refused
    before anything is written."""
    result, _ = case1
    with pytest.raises(ValueError, match="multiple"):
        rec_mod.write_recording(result, tmp_path / "bad.rrd", every=int(result.frames.rows[1]) + 1)
    assert not (tmp_path / "bad.rrd").exists()


def test_rerun_off_is_refused_loudly(case1, tmp_path, monkeypatch):
    """With RERUN=off the SDK would silently write nothing: write_recording raises, and
    `tmem run --rerun` exits 2 before simulating."""
    result, _ = case1
    monkeypatch.setenv("RERUN", "off")
    with pytest.raises(rec_mod.RecordingError, match="RERUN"):
        rec_mod.write_recording(result, tmp_path / "off.rrd")
    assert not (tmp_path / "off.rrd").exists()
    out = tmp_path / "out"
    r = runner.invoke(app, ["run", str(CASE1), "--out", str(out), *SET, "--rerun",
                            str(tmp_path / "x.rrd")], prog_name="tmem")
    assert r.exit_code == 2 and "RERUN" in r.stderr
    assert not out.exists()


def test_montecarlo_records_the_most_severe_samples(tmp_path):
    """`tmem montecarlo --rerun` re-runs the samples of largest DAF with recording on: the
    recorded peak force is the table's (same sample, same arithmetic), and the DAF of every
    sample is in /ensemble/daf on the `sample` timeline."""
    out, rrd = tmp_path / "mc", tmp_path / "mc.rrd"
    r = runner.invoke(app, ["montecarlo", str(MC_DEFAULT), "--samples", "4", "--batch", "4",
                            "--out", str(out), *MC_SET, "--rerun", str(rrd),
                            "--rerun-samples", "2", "--rerun-every", "50"], prog_name="tmem")
    assert r.exit_code == 0, r.output
    assert rrd.exists() and rrd.stat().st_size > 0, "no recording written"
    table = pq.read_table(out / "samples.parquet")
    ids = np.asarray(table.column("sample_id").to_numpy())
    daf = np.asarray(table.column("daf").to_numpy())
    fmax = np.asarray(table.column("max_contact_force_N").to_numpy())
    worst = ids[np.argsort(-daf, kind="stable")[:2]]
    ents = _entities(rrd)
    recorded = {e.split("/")[1] for e in ents if e.startswith("/sample_")}
    assert recorded == {f"sample_{i}" for i in worst}
    for i in worst:
        _, _, force = _series(rrd, f"/sample_{i}/series/contact_force_N")
        assert force.max() == fmax[ids == i][0]
        assert "nodal deflection" in _static(rrd, f"/sample_{i}/world/rail",
                                             "LineStrips3D:labels")[0]
        _, _, strips = _temporal(rrd, f"/sample_{i}/world/rail", "LineStrips3D:strips")
        assert len(strips) == math.ceil(len(force) / 50)
    from rerun.chunk import RrdReader

    rows = []
    for ch in RrdReader(str(rrd)).stream().collect().stream():
        if ch.entity_path == "/ensemble/daf" and not ch.is_static:
            rb = ch.to_record_batch()
            rows += list(zip(rb.column("sample").to_pylist(),
                             rb.column("Scalars:scalars").flatten().to_pylist()))
    assert sorted(rows) == sorted(zip(ids.tolist(), daf.tolist()))


def test_sweep_records_the_figure_cases_and_the_daf_table(tmp_path):
    """`tmem sweep --rerun` re-runs the contact-force figure's cases with every step recorded:
    each case's recorded peak force is the one in sweep.csv (same scenario, same arithmetic;
    only the series are kept more densely), and /sweep holds the DAF of every grid point:
    against the speed on the `speed_kmh` timeline and as bars per case."""
    out, rrd = tmp_path / "sweep", tmp_path / "sweep.rrd"
    r = runner.invoke(app, ["sweep", str(CASE1), "--out", str(out), "--cases", "1,2",
                            "--speeds-kmh", "300,320", *SET[:6], "--rerun", str(rrd),
                            "--rerun-every", "50"], prog_name="tmem")
    assert r.exit_code == 0, r.output
    assert rrd.exists() and rrd.stat().st_size > 0, "no recording written"
    import csv

    rows = list(csv.DictReader((out / "sweep.csv").open()))
    ents = _entities(rrd)
    for case in (1, 2):
        row = next(x for x in rows if int(x["case"]) == case and float(x["speed_kmh"]) == 320)
        _, _, force = _series(rrd, f"/case_{case}_320kmh/series/contact_force_N")
        assert force.max() == float(row["max_contact_force_N"])
        got = []
        for ch in _chunks(rrd, f"/sweep/daf/case_{case}"):
            if not ch.is_static:
                rb = ch.to_record_batch()
                got += list(zip(rb.column("speed_kmh").to_pylist(),
                                rb.column("Scalars:scalars").flatten().to_pylist()))
        expected = sorted((round(float(x["speed_kmh"])), float(x["daf"])) for x in rows
                          if int(x["case"]) == case)
        assert sorted(got) == expected
    assert not any(e.startswith("/case_1_300kmh") for e in ents)  # only the figure's speed
    bars = np.asarray(_static(rrd, "/sweep/daf_by_case", "BarChart:values")[0]["buffer"],
                      dtype=float)
    assert np.allclose(bars, [float(next(x["daf"] for x in rows if int(x["case"]) == c
                                         and float(x["speed_kmh"]) == 320)) for c in (1, 2)])
