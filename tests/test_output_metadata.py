"""What the output files say about themselves (tmem.io.metadata), and ``tmem init``.

Every Parquet file and summary.json carries one ``tmem`` object: version, git commit, the
command, the resolved scenario with the file's keys (it loads back to the same model) and
the settings; Parquet columns carry their unit; the location of the largest contact force
is in ``tmem run``'s summary.json (wheel, x, t) and, as far as a sample without series
knows it (the wheel), in samples.parquet; ``tmem sweep`` also writes sweep.parquet and
prints JSON with ``--json``; ``tmem init NAME`` writes a template that validates and runs.
"""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import tmem
from tmem.cli import app
from tmem.ensemble import load_montecarlo, montecarlo_from_data
from tmem.io.metadata import unit_of
from tmem.paper_cases import CSV_COLUMNS, PARQUET_COLUMNS
from tmem.scenario import load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parent.parent
CASE1 = ROOT / "scenarios" / "paper_4_2_case1.toml"
MC_FILE = ROOT / "scenarios" / "montecarlo_default.toml"
COARSE = ["numerics.dt_s=5e-5", "numerics.element_length_m=0.5", "numerics.run_in_m=11",
          "numerics.passage_m=26"]
MC_COARSE = [*COARSE[:3], "numerics.run_in_coarse_s=0.1"]  # 9.7 m of the 11 m at 350 km/h

runner = CliRunner()


def _sets(items):
    return [a for item in items for a in ("--set", item)]


def _tmem(*args):
    result = runner.invoke(app, [str(a) for a in args], prog_name="tmem")
    assert result.exit_code == 0, result.output
    return result


def _check_convention(meta: dict, command: str) -> None:
    assert meta["tmem_version"] == tmem.__version__
    assert meta["command"] == command
    assert "wheel 1 = front" in meta["wheel_order"]
    # the commit of the checkout tmem was imported from; None for an installed package
    # (what .ci/run tests: `pip install .` copies tmem out of the checkout)
    package = Path(tmem.__file__).resolve().parent.parent
    head = subprocess.run(["git", "-C", str(package), "rev-parse", "HEAD"], capture_output=True,
                          text=True)
    from_checkout = (package / ".git").exists() and head.returncode == 0
    assert meta["git_commit"] == (head.stdout.strip() if from_checkout else None)
    assert isinstance(meta["settings"], dict) and isinstance(meta["scenario"], dict)


def _units(table) -> dict[str, str]:
    return {f.name: f.metadata[b"unit"].decode() for f in table.schema}


@pytest.fixture(scope="module")
def run_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("meta") / "run"
    _tmem("run", CASE1, "--out", out, *_sets(COARSE), "--set", "speed_kmh=300")
    return out


def test_run_files_follow_the_convention(run_out):
    """timeseries.parquet and summary.json hold the same ``tmem`` object; its scenario has
    the file's keys (speed_kmh only) and loads back to the model that ran; the old keys
    stay."""
    table = pq.read_table(run_out / "timeseries.parquet")
    meta = json.loads(table.schema.metadata[b"tmem"])
    summary = json.loads((run_out / "summary.json").read_text())
    _check_convention(meta, "run")
    assert summary["tmem"] == meta
    assert meta["settings"] == {"dt_s": 5e-5, "n_steps": summary["metadata"]["n_steps"]}
    assert "speed_mps" not in meta["scenario"] and meta["scenario"]["speed_kmh"] == 300.0
    model, _ = load_scenario(CASE1, [*COARSE, "speed_kmh=300"])
    assert scenario_from_dict(meta["scenario"])[0] == model
    assert b"tmem_version" in table.schema.metadata and b"tmem_scenario" in table.schema.metadata


def test_timeseries_columns_carry_units(run_out):
    units = _units(pq.read_table(run_out / "timeseries.parquet"))
    assert units["t_s"] == "s" and units["position_m"] == "m"
    assert units["contact_force_N_w1"] == "N" and units["rail_deflection_m_w4"] == "m"
    assert units["void_sleeper_displacement_m_s0"] == "m"
    assert units["car_body_pitch_rad"] == "rad" and units["car_body_displacement_m"] == "m"


def test_summary_locates_the_largest_contact_force(run_out):
    """The location is the row and wheel of the recorded maximum; its x is the front-wheel
    position minus the wheel's offset (2.5 m per wheelset in a bogie, 18 m between bogies),
    and it lies at the void (sleeper 0, x = 0) within a sleeper spacing or two."""
    summary = json.loads((run_out / "summary.json").read_text())
    loc = summary["max_contact_force_location"]
    frame = pq.read_table(run_out / "timeseries.parquet").to_pandas()
    forces = frame[[f"contact_force_N_w{j}" for j in range(1, 5)]].to_numpy()
    row, col = np.unravel_index(np.argmax(forces), forces.shape)
    assert loc["wheel"] == col + 1
    assert loc["time_s"] == frame["t_s"][row]
    assert loc["front_wheel_position_m"] == frame["position_m"][row]
    assert loc["contact_force_N"] == forces[row, col] <= summary["max_contact_force_N"]
    offsets = [0.0, 2.5, 18.0, 20.5]
    assert loc["position_m"] == pytest.approx(loc["front_wheel_position_m"] - offsets[col])
    assert -0.6 <= loc["position_m"] <= 1.8


def test_unit_of_reads_the_column_name():
    assert [unit_of(c) for c in ("daf", "speed_kmh", "max_contact_force_N_w3",
                                 "void_gaps_m", "n_voids", "status", "t_s")] == \
        ["-", "km/h", "N", "m", "-", "-", "s"]


@pytest.fixture(scope="module")
def mc_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("meta") / "mc"
    _tmem("montecarlo", MC_FILE, "--samples", 4, "--batch-size", 4, "--out", out,
          *_sets([*MC_COARSE, "numerics.passage_m=28", "montecarlo.voids.window=[0,2]"]))
    return out


def test_samples_follow_the_convention(mc_out):
    """samples.parquet and summary.json carry the same ``tmem`` object, whose scenario (with
    the [montecarlo] table in the file's keys) loads back to the same base and spec; the
    run's identity stays beside it and the earlier object whole as tmem_run."""
    table = pq.read_table(mc_out / "samples.parquet")
    meta = json.loads(table.schema.metadata[b"tmem"])
    summary = json.loads((mc_out / "summary.json").read_text())
    _check_convention(meta, "montecarlo")
    assert summary["tmem"] == {k: meta[k] for k in summary["tmem"]}
    run = json.loads((mc_out / "run.json").read_text())
    assert json.loads(table.schema.metadata[b"tmem_run"]) == run
    assert (meta["samples"], meta["seed"], meta["batch_size"]) == (4, 20261212, 4)
    assert meta["settings"] == {k: run[k] for k in ("samples", "seed", "batch_size", "run_id")}
    base, spec, _ = montecarlo_from_data(meta["scenario"], "<metadata>")
    base0, spec0, _ = load_montecarlo(MC_FILE, [*MC_COARSE, "numerics.passage_m=28",
                                                "montecarlo.voids.window=[0,2]",
                                                "montecarlo.samples=4", "montecarlo.batch_size=4"])
    assert (base, spec) == (base0, spec0)


def test_samples_have_units_and_the_governing_wheel(mc_out):
    """Units per column; max_contact_force_wheel is the wheel (1 = front) whose maximum is
    the sample's maximum contact force."""
    table = pq.read_table(mc_out / "samples.parquet")
    units = _units(table)
    assert units["speed_kmh"] == "km/h" and units["daf"] == "-"
    assert units["max_contact_force_N"] == units["max_contact_force_N_w2"] == "N"
    assert units["void_gaps_m"] == "m" and units["max_contact_force_wheel"] == "-"
    frame = table.to_pandas()
    per_wheel = frame[[f"max_contact_force_N_w{j}" for j in range(1, 5)]].to_numpy()
    assert list(frame["max_contact_force_wheel"]) == list(np.argmax(per_wheel, axis=1) + 1)
    assert np.array_equal(per_wheel.max(axis=1), frame["max_contact_force_N"])


@pytest.fixture(scope="module")
def sweep_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("meta") / "sweep"
    result = _tmem("sweep", CASE1, "--out", out, "--cases", "1-2", "--speeds-kmh", "320",
                   "--json", *_sets([*COARSE[:3], "numerics.passage_m=28"]))
    return out, result


def test_sweep_json_and_parquet_match_the_csv(sweep_out):
    """--json prints only JSON: the rows of sweep.parquet and its ``tmem`` object;
    sweep.parquet holds the CSV's rows and columns, with more columns after them."""
    out, result = sweep_out
    printed = json.loads(result.stdout)
    table = pq.read_table(out / "sweep.parquet")
    assert table.column_names == list(PARQUET_COLUMNS)
    assert table.column_names[:len(CSV_COLUMNS)] == list(CSV_COLUMNS)
    assert printed["rows"] == table.to_pylist()
    with (out / "sweep.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    for r, p in zip(rows, printed["rows"]):
        assert float(r["daf"]) == p["daf"] and int(r["case"]) == p["case"]
        assert p["max_contact_force_wheel"] in (1, 2, 3, 4) and p["diverged"] is False
    assert [p["n_between"] for p in printed["rows"]] == [None, 1]


def test_sweep_parquet_follows_the_convention(sweep_out):
    out, result = sweep_out
    table = pq.read_table(out / "sweep.parquet")
    meta = json.loads(table.schema.metadata[b"tmem"])
    _check_convention(meta, "sweep")
    assert json.loads(result.stdout)["tmem"] == meta
    assert meta["settings"] == {"cases": [1, 2], "speeds_kmh": [320.0], "figure_speed_kmh": 320.0}
    model, _ = load_scenario(CASE1, [*COARSE[:3], "numerics.passage_m=28"])
    assert scenario_from_dict(meta["scenario"])[0] == model  # the base scenario
    units = _units(table)
    assert units["speed_kmh"] == "km/h" and units["daf"] == "-"
    assert units["max_contact_force_N"] == units["static_wheel_load_N"] == "N"


# ------------------------------------------------------------------------------ tmem init
def test_init_writes_a_template_that_validates_and_runs(tmp_path, monkeypatch):
    """``tmem init my_line`` writes my_line.toml: comments, every key; load_scenario reads it
    to the bundled case 1 under another name, and ``tmem run my_line.toml --dry-run``
    passes."""
    monkeypatch.chdir(tmp_path)
    result = _tmem("init", "my_line")
    path = tmp_path / "my_line.toml"
    assert "written            my_line.toml" in result.stdout
    text = path.read_text()
    assert text.startswith("# my_line: a tmem scenario") and "# accepted" in text
    model, resolved = load_scenario(path)
    case1, _ = load_scenario(CASE1)
    assert model.name == "my_line" == resolved["name"]
    assert model == __import__("dataclasses").replace(case1, name="my_line")
    dry = _tmem("run", "my_line.toml", "--dry-run")
    assert dry.stdout.startswith("valid: ")
    assert not (tmp_path / "out").exists()


def test_init_refuses_an_existing_file_unless_force(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "my_line.toml"
    path.write_text("# mine\n")
    result = runner.invoke(app, ["init", "my_line"], prog_name="tmem")
    assert result.exit_code == 2
    assert "error: init: my_line.toml exists" in result.stderr and "--force" in result.stderr
    assert path.read_text() == "# mine\n"
    _tmem("init", "my_line.toml", "--force")  # a name given with .toml is the same file
    assert path.read_text().startswith("# my_line:")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my_line.toml"]
