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

from tmem import recording as rec_mod
from tmem.cli import app
from tmem.scenario import load_scenario

REPO_ROOT = Path(__file__).resolve().parent.parent
CASE1 = REPO_ROOT / "scenarios" / "paper_4_2_case1.toml"
MC_DEFAULT = REPO_ROOT / "scenarios" / "montecarlo_default.toml"
# coarse and short (a few seconds): the void at x = 0 is crossed by all four wheels
COARSE = ["numerics.dt_s=5e-5", "numerics.element_length_m=0.5", "numerics.run_in_m=11",
          "numerics.passage_m=26"]
SET = [a for kv in COARSE for a in ("--set", kv)]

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
    """The coarse case 1 simulated once, and its recording (default options)."""
    from tmem.simulate import run

    model, _ = load_scenario(CASE1, COARSE)
    result = run(model)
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


# ------------------------------------------------------------------------------ tests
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
    # the 3-D frames are decimated, the series are not
    _, _, strips = _temporal(rrd, "/world/rail", "LineStrips3D:strips")
    assert len(strips) == math.ceil(len(t) / 20)


def test_recording_series_equal_the_result(case1):
    """Every recorded channel of RunResult is in the file unchanged (float64); a void
    sleeper outside the truncated segment (NaN) would show its far-field rest value (0)."""
    result, path = case1
    for entity, values in [("/series/contact_force_N", result.contact_force),
                           ("/series/rail_deflection_m", result.rail_deflection),
                           ("/series/wheel_displacement_m", result.wheel_displacement)]:
        _, _, v = _series(path, entity)
        assert np.array_equal(v, values), entity
    _, _, ys = _series(path, "/series/void_sleeper_displacement_m")
    raw = result.void_sleeper_displacement
    assert np.array_equal(ys, np.where(np.isnan(raw), 0.0, raw))
    names = _static(path, "/series/contact_force_N", "SeriesLines:names")
    assert names == ["wheel 1", "wheel 2", "wheel 3", "wheel 4"]


def test_void_sleepers_are_marked(case1):
    """Case 1's void (sleeper 0, support fully lost) is drawn apart from the supported
    sleepers, moving with its recorded displacement and coloured 'hanging' throughout; the
    ballast under it is marked as a void."""
    result, path = case1
    ls = result.scenario.track.sleeper_spacing
    supported = np.array(_static(path, "/world/sleepers", "Boxes3D:centers"))
    assert not np.any(np.isclose(supported[:, 0], 0.0, atol=1e-4))
    assert np.any(np.isclose(supported[:, 0], ls, atol=1e-4))
    assert np.any(np.isclose(supported[:, 0], -ls, atol=1e-4))
    _, _, centers = _temporal(path, "/world/void_sleepers", "Boxes3D:centers")
    _, _, colors = _temporal(path, "/world/void_sleepers", "Boxes3D:colors")
    _, _, labels = _temporal(path, "/world/void_sleepers", "Boxes3D:labels")
    centers = np.array(centers)  # (frames, 1, 3)
    assert centers.shape[1:] == (1, 3) and np.allclose(centers[:, 0, 0], 0.0, atol=1e-6)
    assert np.ptp(centers[:, 0, 2]) > 0  # it moves (drawn displacement)
    hanging = rec_mod._pack_rgba(rec_mod.SUPPORT_COLORS["hanging"])
    assert {c for row in colors for c in row} == {hanging}
    assert {lab for row in labels for lab in row} == {"sleeper 0: hanging"}
    ballast_x = np.array(_static(path, "/world/ballast", "Boxes3D:centers"))[:, 0]
    ballast_labels = _static(path, "/world/ballast", "Boxes3D:labels")
    void_label = [lab for x, lab in zip(ballast_x, ballast_labels) if abs(x) < 1e-4]
    assert void_label and void_label[0].startswith("void under sleeper 0")


def test_static_parts_are_static(case1):
    """Track geometry that does not move is logged once, as static data (no timeline);
    the moving parts and the series are temporal on both timelines."""
    _, path = case1
    for entity in ("/world/rail_undeformed", "/world/sleepers", "/world/ballast", "/about"):
        chunks = _chunks(path, entity)
        assert chunks and all(ch.is_static for ch in chunks), entity
        assert sum(ch.num_rows for ch in chunks) == 1, entity
    for entity in ("/world/rail", "/world/void_sleepers", "/world/vehicle/wheels",
                   "/world/vehicle/bodies", "/series/contact_force_N"):
        temporal = [ch for ch in _chunks(path, entity) if not ch.is_static]
        assert temporal, entity
        assert all(set(ch.timeline_names) == {"time", "position_mm"} for ch in temporal), entity


def test_drawn_rail_passes_through_the_deflection_under_each_wheel(case1):
    """The 3-D rail line is fitted to the recorded rail deflection: exact under every
    wheel, back to the far field far from the train."""
    result, _ = case1
    offs = np.array([0.0, 2.5, 18.0, 20.5])
    y = rec_mod.rail_line(result, -offs)
    assert np.allclose(y, result.rail_deflection, rtol=1e-10, atol=1e-15)
    far = rec_mod.rail_line(result, np.array([15.0, -35.5]))
    assert np.max(np.abs(far)) < 1e-3 * np.max(result.rail_deflection)


def test_body_motion_matches_the_suspension_frequency_response(case1):
    """The car body and bogie motion reconstructed from wheel displacements
    w_j = w0 + W sin(omega t - phi_j) tends to the steady state of the suspension rows of
    Eq. 2a, (K_qq - omega^2 M + i omega C_qq) Q = -(K_qw + i omega C_qw) W_hat."""
    from tmem.vehicle import vehicle_system

    result, _ = case1
    veh = vehicle_system(result.scenario.vehicle)
    h, n, f_hz, amp, w0 = 1e-3, 15001, 3.0, 1e-3, 8e-4
    om = 2 * np.pi * f_hz
    t = np.arange(n) * h
    phi = om * veh.wheel_offsets / result.scenario.speed
    w = w0 + amp * np.sin(om * t[:, None] - phi[None, :])
    syn = dataclasses.replace(result, t=t, position=np.zeros(n), wheel_displacement=w,
                              contact_force=np.zeros((n, 4)), rail_deflection=np.zeros((n, 4)),
                              void_sleeper_displacement=np.zeros((n, 0)))
    q = rec_mod.body_motion(syn)
    nq = veh.n_upper
    M, K, C = np.diag(veh.mass[:nq]), veh.K, veh.C
    Q = np.linalg.solve(K[:nq, :nq] - om ** 2 * M + 1j * om * C[:nq, :nq],
                        -(K[:nq, nq:] + 1j * om * C[:nq, nq:]) @ (amp * np.exp(-1j * phi)))
    steady = (veh.static_upper(np.full(4, w0))[None, :]
              + np.imag(Q[None, :] * np.exp(1j * om * t[:, None])))
    last = t > t[-1] - 1.0
    err = np.max(np.abs(q[last] - steady[last]), axis=0)
    assert np.all(err <= 1e-3 * np.abs(Q) + 1e-12), (err, np.abs(Q))


def test_support_state_gap_closed_when_displacement_exceeds_the_gap(case1):
    """A void with a gap and some support left is 'gap closed' exactly while its sleeper
    has moved down by more than the gap; a fully lost support stays 'hanging'."""
    from tmem.model import Void

    result, _ = case1
    sc = dataclasses.replace(result.scenario, voids=(Void(0, loss=0.5, gap=2e-4),
                                                     Void(3, loss=1.0, gap=0.0)))
    ys = np.array([[np.nan, np.nan], [1e-4, 1e-4], [3e-4, 3e-4], [1e-4, 5e-4]])
    syn = dataclasses.replace(result, scenario=sc, void_sleeper_displacement=ys)
    shown, closed = rec_mod.support_states(syn)
    assert np.array_equal(closed, [[0, 0], [0, 0], [1, 0], [0, 0]])
    assert np.array_equal(shown[0], [0.0, 0.0])


def test_several_results_are_separate_trees(case1, tmp_path):
    """write_recording with several results (what `tmem sweep` calls) keeps each under
    its own root, with its own series and geometry."""
    result, _ = case1
    path = rec_mod.write_recording([result, result], tmp_path / "two.rrd",
                                   names=["case_1", "case_3"], every=100)
    ents = _entities(path)
    for root in ("/case_1", "/case_3"):
        assert f"{root}/series/contact_force_N" in ents
        assert f"{root}/world/void_sleepers" in ents
        _, _, v = _series(path, f"{root}/series/contact_force_N")
        assert np.array_equal(v, result.contact_force)
    assert not any(e.startswith("/series") for e in ents)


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
                            "--out", str(out), *SET[:6], "--rerun", str(rrd),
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
    from rerun.chunk import RrdReader

    rows = []
    for ch in RrdReader(str(rrd)).stream().collect().stream():
        if ch.entity_path == "/ensemble/daf" and not ch.is_static:
            rb = ch.to_record_batch()
            rows += list(zip(rb.column("sample").to_pylist(),
                             rb.column("Scalars:scalars").flatten().to_pylist()))
    assert sorted(rows) == sorted(zip(ids.tolist(), daf.tolist()))
