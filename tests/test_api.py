"""The Python interface (``tmem.api``): it goes through the commands' code, so it gives
their numbers bit for bit; overrides mean what ``--set`` strings mean; ``montecarlo`` leaves
nothing on disk unless asked; the quick-start example runs and prints its table.

Every run uses the coarse numerics of docs/examples/quickstart.py (0.5 m elements, dt =
4e-5 s, an 8 m run-in, 3 m of rail ahead of the front wheel and behind the last): the same
settings here and there, so the kernels compile once for the whole file. With the default
passage (recording from x = -5 m for 30 m) the last wheel passes both voids of case 4
(sleepers 0 and 4, x = 0 and 2.4 m) while recording: it reaches -5 + 30 - 20.5 = 4.5 m.
"""

from __future__ import annotations

import json
import math
import os
import runpy
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import tmem
from tmem.api import _prepare, override_strings, toml_literal
from tmem.campaign import CampaignError
from tmem.cli import app
from tmem.model import Scenario
from tmem.io.outdir import OutDirError
from tmem.scenario import ScenarioError, load_scenario
from tmem.vehicle import vehicle_system

REPO_ROOT = Path(__file__).resolve().parent.parent
CASE4 = REPO_ROOT / "scenarios" / "paper_4_2_case4.toml"
QUICKSTART = REPO_ROOT / "docs" / "examples" / "quickstart.py"

COARSE = {  # as in docs/examples/quickstart.py
    "numerics.element_length_m": 0.5,
    "numerics.dt_s": 4e-5,
    "numerics.run_in_m": 8.0,
    "numerics.length_ahead_m": 3.0,
    "numerics.length_behind_m": 3.0,
}
COARSE_SETS = ["numerics.element_length_m=0.5", "numerics.dt_s=4e-5", "numerics.run_in_m=8.0",
               "numerics.length_ahead_m=3.0", "numerics.length_behind_m=3.0"]
MC = {"numerics.element_length_m": 0.5}  # the quick start's
MC_SETS = ["numerics.element_length_m=0.5"]
MC_SAMPLES, MC_SEED = 16, 7

runner = CliRunner()


def _sets(items: list[str]) -> list[str]:
    return [arg for item in items for arg in ("--set", item)]


def _cli(*args) -> object:
    result = runner.invoke(app, [str(a) for a in args], prog_name="tmem")
    assert result.exit_code == 0, result.output
    return result


def _bits(values) -> bytes:
    return np.asarray(values, dtype=np.float64).tobytes()


def _without_wall_time(summary: dict) -> dict:
    summary = json.loads(json.dumps(summary))
    summary["metadata"].pop("wall_time_s")
    return summary


# ------------------------------------------------------------------------------ overrides


@pytest.mark.parametrize("value", [
    True, False, 0, -7, 2**40, 300.0, 4e-5, 1e-300, 0.1 + 0.2, -0.0, math.inf, -math.inf,
    "ten_dof", "my case", 'say "hi"', "back\\slash", "tab\there\nnewline", "ünïcødé ✓",
    [], [0, 3], [1.5, "a", True], [[1, 2], [3]], {}, {"sleeper": 0, "gap_m": 1e-3},
    {"odd key": 1, "nested": {"x": [1, 2]}}, [{"sleeper": 0}, {"sleeper": 4, "loss": 0.5}],
    np.float64(0.1), np.int64(3), np.bool_(True), np.array([1.0, 2.5]),
])
def test_toml_literal_reads_back_as_the_same_value(value):
    """Every Python value an override may hold is written as a TOML literal that TOML reads
    back exactly (the same double, bools lowercase, strings quoted and escaped, lists and
    dicts as arrays and inline tables)."""
    back = tomllib.loads("v = " + toml_literal(value))["v"]
    expected = value.tolist() if isinstance(value, np.ndarray) else value
    expected = expected.item() if isinstance(expected, np.generic) else expected
    assert back == expected
    assert type(back) is type(expected)
    if isinstance(expected, float):
        assert math.copysign(1.0, back) == math.copysign(1.0, expected)


def test_toml_literal_nan_and_refusals():
    """NaN is TOML's nan; None (TOML has no null) and other objects are refused by name."""
    assert math.isnan(tomllib.loads("v = " + toml_literal(math.nan))["v"])
    with pytest.raises(TypeError, match="null"):
        toml_literal(None)
    with pytest.raises(TypeError, match="track.sleeper_mass_kg"):
        override_strings({"track.sleeper_mass_kg": object()})


def test_load_overrides_are_the_set_strings():
    """Keyword overrides load the same model and resolved scenario as the --set strings of
    the command line, dotted and indexed keys included."""
    overrides = {"speed_kmh": 300, "track.self_weight": True, "voids[1].gap_m": 1e-3,
                 "irregularity": {"kind": "sine", "amplitude_m": 1e-4, "wavelength_m": 2.4},
                 "name": 'case "4" at 300'}
    sets = ["speed_kmh=300", "track.self_weight=true", "voids[1].gap_m=1e-3",
            'irregularity={kind="sine", amplitude_m=1e-4, wavelength_m=2.4}',
            'name="case \\"4\\" at 300"']
    assert override_strings(overrides)[:2] == sets[:2]
    expected, resolved = load_scenario(CASE4, sets)
    scenario = tmem.load(CASE4, **overrides)
    assert scenario == expected
    assert _prepare(scenario, {}) == (scenario, resolved)
    assert scenario.track.self_weight and scenario.voids[1].gap == 1e-3
    assert scenario.speed == 300 / 3.6


def test_load_bundled_names_and_further_overrides():
    """A bundled scenario loads by its name, with or without .toml; a scenario from load
    takes further overrides on top of its own; an unknown name lists the bundled ones."""
    expected, _ = load_scenario(CASE4)
    assert tmem.load("paper_4_2_case4") == expected
    assert tmem.load("paper_4_2_case4.toml") == expected
    assert "paper_4_2_case4" in tmem.bundled_scenarios()

    first = tmem.load("paper_4_2_case4", speed_kmh=300)
    both, resolved = _prepare(first, {"track.self_weight": True})
    assert (both, resolved) == load_scenario(CASE4, ["speed_kmh=300", "track.self_weight=true"])

    with pytest.raises(ScenarioError, match="bundled: .*paper_4_2_case4"):
        tmem.load("no_such_case")
    with pytest.raises(ScenarioError) as err:
        tmem.load("paper_4_2_case4", **{"track.sleeper_mass_kg": -3})
    assert (err.value.file, err.value.key) == ("--set", "track.sleeper_mass_kg")
    bare = Scenario(name="x", speed=80.0, track=expected.track, vehicle=expected.vehicle)
    with pytest.raises(TypeError, match="tmem.load"):
        _prepare(bare, {"speed_kmh": 300})


# ------------------------------------------------------------------------------ one run


@pytest.fixture(scope="module")
def case4(tmp_path_factory):
    """Case 4 through the API, and through ``tmem run --json`` into a folder."""
    out = tmp_path_factory.mktemp("cli") / "case4"
    cli = _cli("run", CASE4, "--out", out, *_sets(COARSE_SETS), "--json")
    return tmem.run("paper_4_2_case4", **COARSE), json.loads(cli.stdout), out


def test_run_daf_is_the_cli_daf(case4):
    """run() gives the DAF, per-wheel DAF and contact-force extremes of ``tmem run --json``,
    bit for bit, and summary() is its summary.json (all but the wall time)."""
    result, cli, out = case4
    assert not result.diverged
    assert result.daf == cli["daf"]
    assert _bits(result.daf_per_wheel) == _bits(cli["daf_per_wheel"])
    assert result.max_contact_force == cli["max_contact_force_N"]
    assert result.static_wheel_load == cli["static_wheel_load_N"]
    assert result.daf == max(result.daf_per_wheel) == \
        result.max_contact_force / result.static_wheel_load
    assert _without_wall_time(result.summary()) == _without_wall_time(cli)
    assert result.resolved["numerics"]["element_length_m"] == 0.5
    assert 1.0 < result.daf < 2.0  # two hanging sleepers amplify the static load


def test_to_pandas_is_timeseries_parquet(case4):
    """to_pandas() has the columns of timeseries.parquet, in order, with the same values."""
    result, _, out = case4
    frame = result.to_pandas()
    table = pq.read_table(out / "timeseries.parquet")
    assert list(frame.columns) == table.column_names
    pd.testing.assert_frame_equal(frame, table.to_pandas(), check_exact=True)
    assert len(frame) == len(result.t)


def test_peak_is_the_largest_recorded_contact_force(case4):
    """peak names the wheel (1-based, front to rear), its x on the track, the front wheel's
    x and the time of the largest recorded contact force; with every step recorded
    (record_every = 1) that is the passage maximum."""
    result, _, _ = case4
    frame = result.to_pandas()
    forces = frame[[f"contact_force_N_w{j}" for j in range(1, 5)]].to_numpy()
    row, col = np.unravel_index(np.argmax(forces), forces.shape)
    peak = result.peak
    assert peak.wheel == col + 1
    assert peak.contact_force_N == forces[row, col] == result.max_contact_force
    assert peak.time_s == frame["t_s"][row]
    assert peak.front_wheel_position_m == frame["position_m"][row]
    offset = vehicle_system(result.scenario.vehicle).wheel_offsets[col]
    assert peak.position_m == peak.front_wheel_position_m - offset
    assert -0.6 <= peak.position_m <= 3.6  # at the voids (x = 0 and 2.4 m), not elsewhere


def test_write_writes_the_cli_files(case4, tmp_path):
    """write() writes the files of ``tmem run --out`` with the same tables and summary, and
    follows the --out rules: a second write needs overwrite."""
    result, cli, cli_out = case4
    out = tmp_path / "api"
    summary = result.write(out)
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in cli_out.iterdir())
    mine, theirs = (pq.read_table(d / "timeseries.parquet") for d in (out, cli_out))
    assert mine.schema.equals(theirs.schema, check_metadata=True)  # the resolved scenario too
    pd.testing.assert_frame_equal(mine.to_pandas(), theirs.to_pandas(), check_exact=True)
    assert _without_wall_time(json.loads((out / "summary.json").read_text())) == \
        _without_wall_time(summary) == _without_wall_time(cli)
    with pytest.raises(OutDirError, match="overwrite"):
        result.write(out)
    result.write(out, overwrite=True)


def test_run_many_is_run_of_each(case4):
    """run_many() runs the scenarios as one batch, results in input order, each bit for bit
    what run() gives it alone; shared overrides apply to every one."""
    result, _, _ = case4
    many = tmem.run_many([tmem.load(CASE4, speed_kmh=300), "paper_4_2_case4"], **COARSE)
    assert [r.resolved["speed_kmh"] for r in many] == [300.0, 320.0]
    assert many[1].daf == result.daf
    assert _bits(many[1].contact_force) == _bits(result.contact_force)
    assert many[0].daf != result.daf


def test_frames_and_record(case4, tmp_path):
    """run(frames=True) keeps at most 1000 snapshots of the segment (frame_every=k: every
    k-th recorded row) without changing the numbers; record() writes a Rerun file."""
    result, _, _ = case4
    framed = tmem.run(CASE4, frames=True, **COARSE)
    assert framed.daf == result.daf
    assert framed.frames is not None and 0 < len(framed.frames.rows) <= 1000
    every = tmem.run(CASE4, frame_every=500, **COARSE)
    assert np.array_equal(every.frames.rows, np.arange(0, len(every.t), 500))
    path = tmem.record(framed, tmp_path / "case4.rrd")
    assert path == tmp_path / "case4.rrd" and path.stat().st_size > 100_000


# ------------------------------------------------------------------------------ Monte Carlo


@pytest.fixture(scope="module")
def mc_cli(tmp_path_factory):
    """``tmem montecarlo --json`` of the quick start's small ensemble: (folder, stdout)."""
    out = tmp_path_factory.mktemp("cli") / "mc"
    cli = _cli("montecarlo", "--samples", MC_SAMPLES, "--seed", MC_SEED, "--out", out,
               *_sets(MC_SETS), "--json")
    return out, json.loads(cli.stdout)


def test_montecarlo_without_out_is_the_cli_run_and_writes_nothing(mc_cli, tmp_path,
                                                                   monkeypatch):
    """montecarlo() without out gives the samples of ``tmem montecarlo`` (the DAF column bit
    for bit) and its summary, and leaves nothing behind: not in the working directory, not
    in the temporary directory."""
    out, cli_summary = mc_cli
    cwd, tmp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir()
    tmp.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    mc = tmem.montecarlo(samples=MC_SAMPLES, seed=MC_SEED, **MC)
    assert os.listdir(cwd) == [] and os.listdir(tmp) == [] and mc.out is None
    cli_samples = pq.read_table(out / "samples.parquet").to_pandas()
    assert list(mc.samples.columns) == list(cli_samples.columns)
    assert _bits(mc.samples["daf"]) == _bits(cli_samples["daf"])
    pd.testing.assert_frame_equal(mc.samples, cli_samples, check_exact=True)
    assert mc.summary == json.loads((out / "summary.json").read_text()) == cli_summary
    assert len(mc.samples) == MC_SAMPLES and mc.summary["n"] == len(mc.daf)


def test_montecarlo_with_out_writes_the_cli_folder(mc_cli, tmp_path):
    """montecarlo(out=DIR) writes the folder of ``tmem montecarlo --out DIR``: the same
    files, samples.parquet (metadata included) and summary.json; a second run into it is
    refused without overwrite."""
    out, _ = mc_cli
    mine = tmp_path / "mc"
    mc = tmem.montecarlo("montecarlo_default", MC_SAMPLES, MC_SEED, mine, **MC)
    assert mc.out == mine

    def files(d: Path) -> list[str]:
        return sorted(str(p.relative_to(d)) for p in d.rglob("*"))

    assert files(mine) == files(out)
    mine_t, theirs = (pq.read_table(d / "samples.parquet") for d in (mine, out))
    assert mine_t.schema.equals(theirs.schema, check_metadata=True)  # run.json's identity
    pd.testing.assert_frame_equal(mine_t.to_pandas(), theirs.to_pandas(), check_exact=True)
    assert (mine / "summary.json").read_text() == (out / "summary.json").read_text()
    with pytest.raises(CampaignError, match="overwrite"):
        tmem.montecarlo(samples=MC_SAMPLES, seed=MC_SEED, out=mine, **MC)


def test_montecarlo_interrupted_then_resumed_is_the_whole_run(mc_cli, tmp_path):
    """Ctrl-C during montecarlo(out=...) raises tmem.Interrupted (a KeyboardInterrupt) with
    the finished batches merged; resume=True completes the run, and its samples are those of
    the uninterrupted command at another batch size, bit for bit; resume refuses another
    seed."""
    out, _ = mc_cli
    mine = tmp_path / "mc"

    def stop(done: int, total: int) -> None:
        if 8 <= done < total:  # batch 0 of 4 is on disk by then
            raise KeyboardInterrupt

    with pytest.raises(tmem.Interrupted) as caught:
        tmem.montecarlo(samples=MC_SAMPLES, seed=MC_SEED, out=mine, batch_size=4,
                        progress=stop, **MC)
    partial = caught.value.result
    assert isinstance(caught.value, KeyboardInterrupt)
    assert not partial.summary["complete"] and 4 <= len(partial.samples) < MC_SAMPLES
    with pytest.raises(CampaignError, match="seed"):
        tmem.montecarlo(seed=MC_SEED + 1, out=mine, resume=True)
    messages: list[str] = []
    mc = tmem.montecarlo(out=mine, resume=True, report=messages.append)
    assert mc.summary["complete"] and len(mc.samples) == MC_SAMPLES
    whole = pq.read_table(out / "samples.parquet").to_pandas()
    assert _bits(mc.samples["daf"]) == _bits(whole["daf"])
    pd.testing.assert_frame_equal(mc.samples, whole, check_exact=True)
    assert mc.spec.batch_size == 4 and mc.base is not None


# ------------------------------------------------------------------------------ the example


def test_quickstart_runs_and_prints_its_table(case4, mc_cli, tmp_path, monkeypatch, capsys):
    """docs/examples/quickstart.py runs (in an empty folder), prints case 4's DAF and peak
    as run() gives them, and the DAF quantiles by speed band of the CLI's samples."""
    result, _, _ = case4
    out, _ = mc_cli
    monkeypatch.chdir(tmp_path)
    names = runpy.run_path(str(QUICKSTART), run_name="__main__")
    printed = capsys.readouterr().out
    assert names["COARSE"] == COARSE
    assert names["result"].daf == result.daf
    peak = result.peak
    assert f"DAF {result.daf:.4f}: " in printed
    assert f"peak: wheel {peak.wheel} at x = {peak.position_m:.2f} m, t = {peak.time_s:.4f} s" \
        in printed

    samples = pq.read_table(out / "samples.parquet").to_pandas()
    ok = samples[samples["status"] == "ok"]
    assert _bits(names["mc"].samples["daf"]) == _bits(samples["daf"])
    table = names["table"]
    assert table.round(4).to_string() in printed
    assert list(table.columns) == ["n", "P50", "P95", "max"]
    assert table["n"].sum() == len(ok)
    for band, row in table.iterrows():
        daf = ok["daf"][(ok["speed_kmh"] >= band.left) & (ok["speed_kmh"] < band.right)]
        assert row["n"] == len(daf) and row["max"] == daf.max()
        assert row["P50"] == np.quantile(daf, 0.5) and row["P95"] == np.quantile(daf, 0.95)
