"""``tmem sweep`` and ``tmem verify``: bad input (exit 2, nothing written), a small real sweep
and its files, the verification table, its JSON and its exit codes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

import tmem.verify as verify
from tmem.cli import app
from tmem.paper_cases import CSV_COLUMNS, GridError, parse_cases, parse_speeds

REPO_ROOT = Path(__file__).resolve().parent.parent
CASE1 = REPO_ROOT / "scenarios" / "paper_4_2_case1.toml"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# coarse and short: cases 1 and 2 (voids at x = 0, 1.2 m) are crossed while recording
COARSE = ["--set", "numerics.dt_s=5e-5", "--set", "numerics.element_length_m=0.5",
          "--set", "numerics.run_in_m=11", "--set", "numerics.passage_m=28"]

runner = CliRunner()


def _sweep(*args):
    return runner.invoke(app, ["sweep", *map(str, args)], prog_name="tmem")


@pytest.mark.parametrize("cases, expected", [
    ("1-9", list(range(1, 10))), ("1,2,4", [1, 2, 4]), ("1-3, 7", [1, 2, 3, 7]), ("4", [4]),
])
def test_parse_cases(cases, expected):
    assert parse_cases(cases) == expected


@pytest.mark.parametrize("speeds, expected", [
    ("200:400:20", [200.0 + 20 * k for k in range(11)]), ("320", [320.0]),
    ("250, 320", [250.0, 320.0]), ("300:310:20", [300.0]),
])
def test_parse_speeds(speeds, expected):
    assert parse_speeds(speeds) == pytest.approx(expected)


@pytest.mark.parametrize("option, value, message", [
    ("--cases", "0-3", "case numbers start at 1"),
    ("--cases", "5-2", "empty range"),
    ("--cases", "one", 'expected case numbers like "1-9"'),
    ("--cases", "1-30", "case 18"),  # sleeper 18 at 10.8 m: the last wheel stops at 10.5 m
    ("--speeds-kmh", "400:200:20", "stop 200 is below start 400"),
    ("--speeds-kmh", "200:400:0", "step must be > 0"),
    ("--speeds-kmh", "fast", "expected start:stop:step"),
    ("--speeds-kmh", "-5", "speeds must be > 0"),
    ("--figure-speed-kmh", "333", "not one of the grid speeds"),
])
def test_bad_grid_exits_2_and_writes_nothing(tmp_path, option, value, message):
    """A malformed or impossible grid exits 2 before any simulation, names the option and the
    problem on stderr, prints nothing on stdout and creates no output directory."""
    out = tmp_path / "out"
    result = _sweep(CASE1, "--out", out, option, value)
    assert result.exit_code == 2, result.output
    assert f"error: {option}: " in result.stderr and message in result.stderr
    assert result.stdout == ""
    assert not out.exists()


def test_bad_override_exits_2(tmp_path):
    result = _sweep(CASE1, "--out", tmp_path / "out", "--set", "track.sleeper_mass_kg=-1")
    assert result.exit_code == 2
    assert "--set: track.sleeper_mass_kg: must be > 0" in result.stderr
    assert not (tmp_path / "out").exists()


def test_grid_error_is_a_value_error():
    with pytest.raises(GridError):
        parse_speeds("1:2")


def test_small_sweep_writes_csv_figures_and_table(tmp_path):
    """Cases 1-2 x 300, 320 km/h (coarse numerics): sweep.csv holds one row per grid point with
    exactly the documented columns, n_between empty for case 1 and 1 for case 2, DAF = max
    force / static load; both figures are PNGs; the DAF table goes to stdout and the progress
    to stderr."""
    out = tmp_path / "sweep"
    result = _sweep(CASE1, "--out", out, "--cases", "1-2", "--speeds-kmh", "300:320:20", *COARSE)
    assert result.exit_code == 0, result.output
    with (out / "sweep.csv").open() as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames) == CSV_COLUMNS
        rows = list(reader)
    assert [(r["case"], r["speed_kmh"]) for r in rows] == [
        ("1", "300"), ("2", "300"), ("1", "320"), ("2", "320")]
    assert [r["n_between"] for r in rows] == ["", "1", "", "1"]
    for r in rows:
        f, s, d = (float(r[k]) for k in ("max_contact_force_N", "static_wheel_load_N", "daf"))
        assert s == pytest.approx(82.45e3, rel=2e-3)
        assert d == pytest.approx(f / s, rel=1e-12) and d > 1.0
        assert 0.0 <= float(r["min_contact_force_N"]) < s
    for name in ("fig6_contact_force.png", "fig7_daf.png"):
        data = (out / name).read_bytes()
        assert data[:8] == PNG_SIGNATURE and len(data) > 10_000
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
    assert "speed_kmh" in result.stdout and "case 2" in result.stdout
    assert "4 instances in one batch" in result.stderr


def _verify(*args):
    return runner.invoke(app, ["verify", *map(str, args)], prog_name="tmem")


def test_verify_static_rung_prints_table_and_passes():
    """``tmem verify --rung 2`` (the static rung: no time stepping) prints a table with the
    columns check, measured, expected, tolerance, pass and exits 0."""
    result = _verify("--rung", "2")
    assert result.exit_code == 0, result.output
    header = result.stdout.splitlines()[0].split()
    assert header == ["rung", "check", "measured", "expected", "tolerance", "pass"]
    assert "5 of 5 checks passed" in result.stdout
    assert "rung 2" in result.stderr


def test_verify_json_lists_every_check():
    result = _verify("--rung", "2", "--json")
    assert result.exit_code == 0, result.output
    checks = json.loads(result.stdout)
    assert len(checks) == 5 and all(c["passed"] for c in checks)
    assert set(checks[0]) == {"rung", "name", "measured", "expected", "lo", "hi", "unit",
                              "tolerance", "passed"}


def test_verify_exits_1_when_a_check_fails(monkeypatch):
    """A failing check makes ``tmem verify`` exit 1 and mark the row FAIL."""
    bad = verify.Check(1, "a check that fails", 2.0, 0.0, -1.0, 1.0, "%", "within 1 %")
    monkeypatch.setitem(verify.RUNGS, 1, ("failing rung", lambda: [bad]))
    result = _verify("--rung", "1")
    assert result.exit_code == 1
    assert "FAIL" in result.stdout and "1 FAILED" in result.stdout


def test_verify_unknown_rung_exits_2():
    result = _verify("--rung", "9")
    assert result.exit_code == 2
    assert "--rung: no rung 9" in result.stderr
