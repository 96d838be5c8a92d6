"""Sensitivity indices (tmem.gsa, ``tmem sensitivity``): the estimators recover known indices
of the Ishigami function; on the engine, an ensemble where only the speed varies gives the
speed (almost) all of the variance, an input the passage does not depend on gets zero, a
Sobol design resumes to the same indices; bad input exits 2 with the key, file and line."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import tmem
from tmem import gsa
from tmem.cli import app
from tmem.ensemble import Distribution

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "scenarios" / "sensitivity_track.toml"
COARSE = ["numerics.element_length_m=0.5", "numerics.run_in_m=12.0", "numerics.passage_m=28.0"]
runner = CliRunner()


def _cli(*args):
    return runner.invoke(app, [str(a) for a in args], prog_name="tmem")


def _sets(items):
    return [a for item in items for a in ("--set", item)]


# ------------------------------------------------------------------------ the estimators
A, B = 7.0, 0.1  # Ishigami: f = sin x1 + a sin^2 x2 + b x3^4 sin x1, x_i ~ U(-pi, pi)


def _ishigami(X):
    return np.sin(X[:, 0]) + A * np.sin(X[:, 1]) ** 2 + B * X[:, 2] ** 4 * np.sin(X[:, 0])


def _ishigami_indices():
    """Analytic first-order and total indices (Ishigami & Homma 1990; Sobol' & Levitan 1999)."""
    pi = math.pi
    V = A**2 / 8 + B * pi**4 / 5 + B**2 * pi**8 / 18 + 0.5
    V1 = 0.5 * (1 + B * pi**4 / 5) ** 2
    V2 = A**2 / 8
    V13 = B**2 * pi**8 * (1 / 18 - 1 / 50)
    return np.array([V1, V2, 0.0]) / V, np.array([V1 + V13, V2, V13]) / V


def _by(rows, index):
    rows = [r for r in rows if r["index"] == index]
    return {r["input"]: r for r in rows}


def test_rbd_fast_recovers_ishigami_first_order_indices_given_data():
    """From 2000 random (given-data) points, RBD-FAST's first-order indices of Ishigami
    contain the analytic S1 = (0.314, 0.442, 0) within their 95 % intervals."""
    rng = np.random.default_rng(11)
    X = rng.uniform(-math.pi, math.pi, (2000, 3))
    rows = gsa.given_data(X, _ishigami(X), ["x1", "x2", "x3"], resamples=100, seed=3)
    s1, _ = _ishigami_indices()
    got = _by(rows, "S1 (RBD-FAST)")
    for name, true in zip(("x1", "x2", "x3"), s1):
        assert got[name]["lo"] <= true <= got[name]["hi"], (name, got[name], true)


def test_sobol_design_recovers_ishigami_first_order_and_total_indices():
    """A Saltelli design of N = 1024 (design_matrix, as a scenario's [sensitivity] table
    draws it) gives Sobol indices whose 95 % intervals contain the analytic S1 and ST."""
    pi = math.pi
    spec = gsa.DesignSpec(1024, 5, 256, 100, tuple((f"x{i}", Distribution("uniform", low=-pi,
                                                                          high=pi))
                                                   for i in (1, 2, 3)))
    X = gsa.design_matrix(spec)
    assert X.shape == (1024 * 5, 3) and spec.samples == len(X)
    rows = gsa.sobol_indices(_ishigami(X), spec.names, spec.problem(), seed=5)
    s1, st = _ishigami_indices()
    for index, true in (("S1", s1), ("ST", st)):
        got = _by(rows, index)
        for name, value in zip(spec.names, true):
            assert got[name]["lo"] <= value <= got[name]["hi"], (index, name, got[name], value)


def test_delta_separates_an_active_input_from_one_that_does_nothing():
    """Y = X1 + 2 X2 with X3 unused: delta ranks X2 > X1 > X3 and X3's interval overlaps the
    noise input's (the given-data floor), while X1's lies above it; delta and both
    first-order indices are unchanged by a change of the output's unit (Y -> 1e3 Y + 5)."""
    rng = np.random.default_rng(4)
    X = rng.standard_normal((1000, 3))
    noise = rng.random(1000)
    Xn = np.column_stack([X, noise])
    names = ["x1", "x2", "x3", gsa.NOISE]
    Y = X[:, 0] + 2 * X[:, 1]
    rows = gsa.given_data(Xn, Y, names, resamples=30, seed=2)
    d = _by(rows, "delta")
    assert d["x2"]["estimate"] > d["x1"]["estimate"] > d["x3"]["estimate"]
    assert d["x1"]["lo"] > d[gsa.NOISE]["hi"]
    assert d["x3"]["lo"] <= d[gsa.NOISE]["hi"] and d[gsa.NOISE]["lo"] <= d["x3"]["hi"]
    scaled = gsa.given_data(Xn, 1e3 * Y + 5.0, names, resamples=30, seed=2)
    for a, b in zip(rows, scaled):
        assert a["estimate"] == pytest.approx(b["estimate"], abs=1e-9), (a, b)


# ------------------------------------------------------------------ given data from the engine
SPEED_ONLY = {  # one void of fixed shape: only the speed varies between the samples
    "montecarlo.voids.layout": "independent", "montecarlo.voids.window": [0, 0],
    "montecarlo.voids.count": {"distribution": "fixed", "value": 1},
    "montecarlo.voids.gap_m": {"distribution": "fixed", "value": 1e-3},
    "montecarlo.voids.loss": {"distribution": "fixed", "value": 0.0},
    "montecarlo.tensionless_ballast_probability": 0.0,
    "numerics.element_length_m": 0.5, "numerics.run_in_m": 12.0,
    "numerics.run_in_coarse_s": 0.1,
    "montecarlo.speed_kmh": {"distribution": "uniform", "low": 200.0, "high": 350.0},
    # the default scenario's rail profile, the same realisation in every sample
    "montecarlo.irregularity.realisation": "fixed",
}


@pytest.fixture(scope="module")
def speed_only(tmp_path_factory):
    out = tmp_path_factory.mktemp("mc") / "speed_only"
    tmem.montecarlo(samples=64, seed=3, out=out, **SPEED_ONLY)
    return out


def test_when_only_the_speed_varies_it_carries_the_variance(speed_only, tmp_path):
    """``tmem sensitivity RUN_DIR``: the other inputs are constant (said, no index); the
    speed's RBD-FAST first-order index is at least 0.9 (the DAF is a function of the speed
    alone: its S1 is 1, less the estimator's smoothing) and its delta lies above the noise
    input's; the files hold the same indices as --json."""
    out = tmp_path / "sa"
    result = _cli("sensitivity", speed_only, "--out", out, "--json", "--resamples", 40)
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc == json.loads((out / "sensitivity.json").read_text())
    assert doc["samples"] == 64 and doc["ranking"]["daf"][0] == "speed_kmh"
    assert any(n.startswith("n_voids: the same in every sample") for n in doc["notes"])
    assert set(doc["inputs"]) == {"speed_kmh", gsa.NOISE}
    rows = [r for r in doc["indices"] if r["output"] == "daf"]
    assert _by(rows, "S1 (RBD-FAST)")["speed_kmh"]["estimate"] >= 0.9
    d = _by(rows, "delta")
    assert d["speed_kmh"]["lo"] > d[gsa.NOISE]["hi"]
    csv = (out / "sensitivity.csv").read_text().splitlines()
    assert csv[0] == "output,input,index,estimate,lo,hi" and len(csv) == 1 + len(doc["indices"])
    assert (out / "sensitivity.png").stat().st_size > 10_000
    assert doc["tmem"]["command"] == "sensitivity"
    assert doc["tmem"]["scenario"]["name"] == "montecarlo_default"


def test_diverged_samples_are_left_out_and_said(speed_only, tmp_path):
    """A run with diverged samples: they are excluded, the count and ids are in the notes;
    with fewer than MIN_SAMPLES usable ones the command exits 2 and says why; a folder
    without samples.parquet exits 2."""
    table = pq.read_table(speed_only / "samples.parquet").to_pandas()
    table.loc[[3, 7], "status"] = "diverged"
    table.loc[[3, 7], "daf"] = np.nan
    a = gsa.from_samples(table, "t", resamples=20)
    assert a.meta["samples"] == 62 and a.meta["diverged_excluded"] == 2
    assert any("2 diverged sample(s) left out: ids [3, 7]" in n for n in a.notes)
    few = tmp_path / "few"
    few.mkdir()
    table.iloc[:40].to_parquet(few / "samples.parquet")
    result = _cli("sensitivity", few, "--out", tmp_path / "o1")
    assert result.exit_code == 2 and "need at least 50" in result.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    result = _cli("sensitivity", empty, "--out", tmp_path / "o2")
    assert result.exit_code == 2 and "holds no samples.parquet" in result.stderr
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists()


# ------------------------------------------------------------------------- a Sobol design
IDLE_GAP = COARSE + ["voids[0].loss=1.0"]  # a sleeper with no support: its gap does nothing


def _design_indices(folder: Path) -> list[dict]:
    return json.loads((folder / "sensitivity.json").read_text())["indices"]


def test_sobol_design_resumes_to_the_same_indices_and_an_idle_input_gets_zero(tmp_path):
    """N = 8 on (speed, gap of a sleeper without support): interrupted after its first
    batch of 8 runs and resumed, it gives the indices of the uninterrupted run at another
    batch size, bit for bit; the gap, which the passage does not depend on (loss 1),
    gets S1 = ST = 0 to round-off, and the speed's S1 and ST are close to 1."""
    whole = tmp_path / "whole"
    tmem.sensitivity(SCENARIO, sobol=8, out=whole, batch_size=32, sets=IDLE_GAP)
    part = tmp_path / "part"

    def stop(done: int, total: int) -> None:
        if 8 <= done < total:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        tmem.sensitivity(SCENARIO, sobol=8, out=part, batch_size=8, sets=IDLE_GAP,
                         progress=stop)
    assert len(list((part / "batches").glob("batch_*.parquet"))) < 4
    assert json.loads((part / "sensitivity.json").read_text())["indices"] == []
    result = _cli("sensitivity", SCENARIO, "--sobol", 8, "--batch-size", 8, "--out", part,
                  "--resume", *_sets(IDLE_GAP), "--json")
    assert result.exit_code == 0, result.output
    assert _design_indices(part) == _design_indices(whole)
    rows = [r for r in _design_indices(whole) if r["output"] == "daf"]
    for index in ("S1", "ST"):
        got = _by(rows, index)
        assert abs(got["voids[0].gap_m"]["estimate"]) < 1e-9, got
        assert got["speed_kmh"]["estimate"] > 0.7, got
    design = pq.read_table(whole / "design.parquet")
    assert design.num_rows == 8 * 4 and set(design.column("status").to_pylist()) == {"ok"}
    meta = json.loads(design.schema.metadata[b"tmem"])
    assert meta["scenario"]["sensitivity"]["inputs"]["speed_kmh"]["low"] == 250.0
    # a resume with other settings is refused, naming them
    other = _cli("sensitivity", SCENARIO, "--sobol", 16, "--batch-size", 8, "--out", part,
                 "--resume", *_sets(IDLE_GAP))
    assert other.exit_code == 2 and "design" in other.stderr and "samples" in other.stderr


@pytest.mark.parametrize("table, key, message", [
    ('samples = 100', "sensitivity.samples", "power of 2"),
    ('samples = 8\n[sensitivity.inputs."track.pad_stifness_N_m"]\ndistribution = "uniform"\n'
     'low = 1e8\nhigh = 2e8', "track.pad_stifness_N_m", "unknown key"),
    ('samples = 8\n[sensitivity.inputs."voids[0].gap_m"]\ndistribution = "uniform"\n'
     'low = -1e-3\nhigh = 1e-3', "voids[0].gap_m", "run "),
    ('samples = 8\n[sensitivity.inputs.speed_kmh]\ndistribution = "normal"\nmean = 300',
     "sensitivity.inputs.speed_kmh.distribution", "unknown distribution"),
])
def test_bad_design_exits_2_naming_key_file_and_line(tmp_path, table, key, message):
    """A bad [sensitivity] table exits 2 before any simulation, naming the key and the file
    (with its line where the key is written); nothing is written."""
    text = SCENARIO.read_text().split("\n[sensitivity]\n")[0]
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n[sensitivity]\n" + table + "\n")
    result = _cli("sensitivity", path, "--out", tmp_path / "out")
    assert result.exit_code == 2, result.output
    assert key in result.stderr and message in result.stderr and str(path) in result.stderr
    assert not (tmp_path / "out").exists()


def test_given_data_refuses_design_options(speed_only, tmp_path):
    """--sobol on a Monte Carlo folder is a usage error (exit 2), not silently ignored."""
    result = _cli("sensitivity", speed_only, "--sobol", 8, "--out", tmp_path / "x")
    assert result.exit_code == 2 and "--sobol needs a scenario" in result.stderr
    shutil.rmtree(tmp_path, ignore_errors=True)
