"""Reliability: divergence that cannot pass unnoticed, range and budget checks naming the key
the user wrote, output directories checked and locked before any simulation, resume from
run.json, damaged batch files, strict JSON."""

from __future__ import annotations

import fcntl
import json
import math
import os
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from tmem.cli import app
from tmem.scenario import RANGES, ScenarioError, load_scenario
from tmem.stability import explicit_dt_limit

REPO_ROOT = Path(__file__).resolve().parent.parent
CASE1 = REPO_ROOT / "scenarios" / "paper_4_2_case1.toml"
MC_FILE = REPO_ROOT / "scenarios" / "montecarlo_default.toml"
SMALL = ["numerics.passage_m=26", "numerics.run_in_m=11", "numerics.dt_s=5e-5",
         "numerics.element_length_m=0.5"]
MC_SMALL = ["numerics.dt_s=5e-5", "numerics.element_length_m=0.5", "numerics.run_in_m=12",
            "numerics.run_in_coarse_s=0.1",
            "numerics.passage_m=28", "montecarlo.voids.window=[0,2]"]
runner = CliRunner()


def _sets(items):
    return [a for item in items for a in ("--set", item)]


def _tmem(*args):
    return runner.invoke(app, [str(a) for a in args], prog_name="tmem")


def _error(overrides, path=CASE1) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides)
    return info.value


# ------------------------------------------------------------------ 1. divergence
@pytest.mark.slow
def test_known_blow_up_is_flagged_with_step_and_quantity(tmp_path, monkeypatch):
    """dt = 1.25e-4 s at 349.9 km/h on case 1 blows up (a DAF of 974 was once reported):
    the run exits 3, summary.json has diverged true, a null DAF and the reason, which names
    the quantity and the step. (Validation now refuses that step, beyond the rail-under-a-pad
    limit: the check is lifted here to let the blow-up happen.)"""
    import tmem.stability as stability

    monkeypatch.setattr(stability, "_pad_on_rail_limit", lambda *args: math.inf)
    out = tmp_path / "o"
    r = _tmem("run", CASE1, "--out", out, *_sets(["numerics.dt_s=1.25e-4", "speed_kmh=349.9"]))
    assert r.exit_code == 3, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["diverged"] is True
    assert summary["daf"] is None and summary["max_contact_force_N"] is None
    assert "out of bounds" in summary["diverged_reason"] and "at step" in summary["diverged_reason"]
    assert "diverged" in r.stderr


def test_divergence_bounds_are_multiples_of_the_static_state():
    """The bounds scale with the case: contact force 20 x the static wheel load; track
    displacement 50 x the largest static one (plus gaps and roughness)."""
    from tmem.instance import build_instance
    from tmem.stability import divergence_bounds

    sc, _ = load_scenario(CASE1, SMALL)
    inst = build_instance(sc)
    force, track, xlim = divergence_bounds(inst)
    assert force == pytest.approx(20 * 82448.145)
    assert 0.02 < track < 0.2  # about 1.3 mm static deflection
    assert len(xlim) == 10 and all(x > 0 for x in xlim)


def test_time_step_beyond_the_explicit_limit_is_refused():
    """A dt beyond the explicit part's stability limit is refused naming numerics.dt_s and
    stating the limit; every dt the bundled scenarios use is below it. On Table 3's track
    with 0.25 m elements the limit is that of the rail under a pad (about 0.1 ms, the pad
    damper on half an element's mass); the sleeper on pad and ballast alone allows 0.94 ms.
    The step of a run-in's coarse part is checked the same way."""
    from tmem.stability import _explicit_limit

    sc, _ = load_scenario(CASE1)
    limit, what = explicit_dt_limit(sc)
    assert 9e-5 < limit < 1.1e-4 and what == "rail under a pad"
    tr = sc.track
    assert 9e-4 < _explicit_limit(tr.m_s, tr.k1 + tr.k2, tr.c1 + tr.c2) < 1e-3
    err = _error([f"numerics.dt_s={limit * 1.01}"])
    assert err.key == "numerics.dt_s" and f"{limit:.3g}" in err.message
    load_scenario(CASE1, ["numerics.run_in_coarse_s=0.1", "numerics.run_in_coarse_factor=4"])
    err = _error(["numerics.run_in_coarse_s=0.1", "numerics.run_in_coarse_factor=5"])  # 1e-4 s
    assert err.key == "numerics.run_in_coarse_factor" and f"{limit:.3g}" in err.message
    for name in ("paper_4_2_case1.toml", "paper_4_2_case4.toml", "sheng_4_1.toml", "winkler.toml"):
        load_scenario(REPO_ROOT / "scenarios" / name)


@pytest.mark.parametrize("factor,diverges", [(0.95, False), (1.25, True)])
def test_the_rail_under_a_pad_limit_is_where_the_engine_blows_up(factor, diverges):
    """The rail-under-a-pad limit is real, and tight: at 5 km/h (pads linger at the worst
    point of their elements) case 1 runs at 0.95 times the limit and blows up at 1.25 times
    it (measured: from 1.08 times). The scenarios are changed past validation, which would
    refuse the second."""
    import dataclasses

    from tmem.simulate import run_batch

    sc, _ = load_scenario(CASE1, ["speed_kmh=5", "numerics.run_in_m=0.3", "numerics.start_m=-0.2",
                                  "numerics.passage_m=1.5", "voids=[]"])
    limit, _ = explicit_dt_limit(sc)
    sc = dataclasses.replace(sc, numerics=dataclasses.replace(sc.numerics, dt=factor * limit))
    assert run_batch([sc], record=False)[0].diverged is diverges


def test_all_samples_diverged_exits_3(tmp_path, monkeypatch):
    """An ensemble whose every sample diverged exits 3 and says so; summary.json is valid
    JSON with null statistics and a reason."""
    import tmem.stability as stability

    monkeypatch.setattr(stability, "FORCE_MULTIPLE", 0.5)  # every contact force trips
    out = tmp_path / "mc"
    r = _tmem("montecarlo", MC_FILE, "--samples", 4, "--batch", 4, "--out", out, *_sets(MC_SMALL))
    assert r.exit_code == 3, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["diverged"] == 4 and summary["statistics"] is None
    assert summary["statistics_reason"] == "every sample diverged"


# ------------------------------------------------------------------ 2. ranges and budget
@pytest.mark.parametrize("override,key", [
    ("numerics.passage_m=1e6", "numerics.passage_m"),
    ("speed_kmh=1e-300", "speed_kmh"),
    ("speed_kmh=1e300", "speed_kmh"),
    ("numerics.dt_s=1e-300", "numerics.dt_s"),
    ("numerics.element_length_m=1e-300", "numerics.element_length_m"),
    ("vehicle.half_wheelbase_m=1e-300", "vehicle.half_wheelbase_m"),
    ("numerics.run_in_m=1e300", "numerics.run_in_m"),
    ("track.rail.youngs_modulus_Pa=1e-300", "track.rail.youngs_modulus_Pa"),
    ("contact.hertz_constant_m_N23=1e300", "contact.hertz_constant_m_N23"),
    ("contact.hertz_constant_m_N23=1e-300", "contact.hertz_constant_m_N23"),
    ("vehicle.car_mass_kg=1e-300", "vehicle.car_mass_kg"),
    ("vehicle.primary_stiffness_N_m=1e300", "vehicle.primary_stiffness_N_m"),
    ("vehicle.secondary_damping_Ns_m=1e300", "vehicle.secondary_damping_Ns_m"),
])
def test_absurd_values_are_refused_naming_the_key_written(override, key):
    """Finite absurd values (which once gave tracebacks or silent garbage) are refused with
    the key the user wrote and its accepted range."""
    err = _error([override])
    assert err.key == key and err.file == "--set"
    assert "must be in [" in err.message


def test_every_numeric_key_of_the_schema_has_a_range():
    """Each range is a proper interval, and every numeric key of the bundled scenarios has
    one."""
    assert all(lo < hi for lo, hi in RANGES.values())
    import tomllib

    def numeric(d, prefix=""):
        for k, v in d.items():
            full = f"{prefix}.{k}" if prefix else k
            if isinstance(v, dict):
                yield from numeric(v, full)
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    yield from numeric(item, full)
            elif isinstance(v, (int, float)) and not isinstance(v, bool):
                yield full
    for name in ("paper_4_2_case1.toml", "sheng_4_1.toml", "winkler.toml"):
        data = tomllib.loads((REPO_ROOT / "scenarios" / name).read_text())
        missing = set(numeric(data)) - set(RANGES)
        assert not missing, (name, missing)


def test_memory_is_estimated_before_allocation(monkeypatch):
    """A run whose recorded series would not fit in memory is refused before anything is
    allocated, saying how much it would need."""
    import tmem.budget as budget

    monkeypatch.setattr(budget, "available_memory", lambda: 8e9)
    err = _error(["numerics.passage_m=1e5"])
    assert err.key == "numerics.passage_m"
    assert "would need" in err.message and "GB" in err.message and "8 GB" in err.message


def test_step_count_is_capped():
    """A run of more than 1e9 steps is refused with the count."""
    err = _error(["numerics.passage_m=9e4", "numerics.dt_s=1e-7"])
    assert "time steps" in err.message and err.key in ("numerics.passage_m", "numerics.dt_s")


def test_several_key_error_names_the_key_the_user_set():
    """newmark_gamma = 1 with the file's beta = 0.25 is only conditionally stable: the error
    names the overridden gamma, not the file's beta."""
    err = _error(["numerics.newmark_gamma=1"])
    assert err.key == "numerics.newmark_gamma" and err.file == "--set"


def test_malformed_set_value_is_refused():
    """--set name="abc (unterminated) is refused, not taken as a string; bare words still
    are strings."""
    err = _error(['name="abc'])
    assert err.key == "name" and "malformed value" in err.message
    sc, _ = load_scenario(CASE1, ["name=my run"])
    assert sc.name == "my run"


def test_montecarlo_bad_values_are_refused(tmp_path):
    """NaN or inf in a table distribution, a huge lognormal sigma, a huge Poisson mean, a
    NaN band width, an infinite threshold and a binary file are refused with exit 2."""
    cases = [
        ("montecarlo.voids.count={distribution = \"table\", values = [1, 2], weights = [nan, 1.0]}",
         "montecarlo.voids.count.weights"),
        ("montecarlo.speed_kmh={distribution = \"table\", values = [inf, 300.0], weights = [0.5, 0.5]}",
         "montecarlo.speed_kmh.values"),
        ("montecarlo.voids.gap_m={distribution = \"lognormal\", median = 2e-4, sigma = 1000}",
         "montecarlo.voids.gap_m.sigma"),
        ("montecarlo.voids.count={distribution = \"poisson\", mean = 1e300}",
         "montecarlo.voids.count.mean"),
        ("montecarlo.speed_band_width_kmh=nan", "montecarlo.speed_band_width_kmh"),
        ("montecarlo.thresholds=[inf]", "montecarlo.thresholds"),
    ]
    for item, key in cases:
        r = _tmem("montecarlo", MC_FILE, "--out", tmp_path / "o", "--dry-run", "--set", item)
        assert r.exit_code == 2 and f": {key}:" in r.stderr, (item, r.output)
    binary = tmp_path / "b.toml"
    binary.write_bytes(bytes(range(256)))
    r = _tmem("montecarlo", binary, "--out", tmp_path / "o")
    assert r.exit_code == 2 and "cannot read scenario file" in r.stderr
    assert not (tmp_path / "o").exists()


def test_sweep_speed_grid_is_capped(tmp_path):
    """--speeds-kmh 1:1e9:1 is refused at once (it once ran out of memory after 26 s)."""
    r = _tmem("sweep", CASE1, "--out", tmp_path / "s", "--speeds-kmh", "1:1e9:1")
    assert r.exit_code == 2 and "more than 1000" in r.stderr


# ------------------------------------------------------------------ 3. output directories
def _run_dry(out, *extra):
    return _tmem("run", CASE1, "--out", out, "--dry-run", *_sets(SMALL), *extra)


def test_out_that_is_a_file_or_under_a_file_is_refused(tmp_path):
    """--out an existing file, a path below a file, or /dev/null: exit 2 before any
    simulation."""
    f = tmp_path / "file"
    f.write_text("x")
    for out in (f, f / "sub", Path("/dev/null")):
        r = _run_dry(out)
        assert r.exit_code == 2 and "--out" in r.stderr, (out, r.output)


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_unwritable_out_is_refused(tmp_path):
    """A read-only --out is refused before the simulation."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        r = _run_dry(ro)
        assert r.exit_code == 2 and "not writable" in r.stderr
    finally:
        ro.chmod(0o700)


def test_non_empty_out_is_refused_unless_overwrite(tmp_path):
    """A directory with a previous run's outputs needs --overwrite; foreign files or another
    command's outputs are refused even with it; summary.json as a directory is refused."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    (out / "timeseries.parquet").write_text("")
    assert _run_dry(out).exit_code == 2
    assert _run_dry(out, "--overwrite").exit_code == 0
    (out / "notes.txt").write_text("mine")
    r = _run_dry(out, "--overwrite")
    assert r.exit_code == 2 and "notes.txt" in r.stderr
    mc = tmp_path / "mc"
    mc.mkdir()
    (mc / "run.json").write_text("{}")
    r = _run_dry(mc, "--overwrite")
    assert r.exit_code == 2 and "tmem montecarlo" in r.stderr
    d = tmp_path / "d"
    (d / "summary.json").mkdir(parents=True)
    r = _run_dry(d, "--overwrite")
    assert r.exit_code == 2 and "is a directory" in r.stderr


def test_locked_out_is_refused(tmp_path):
    """A second command into a directory whose lock another process holds exits 2."""
    out = tmp_path / "o"
    out.mkdir()
    fd = os.open(out / ".tmem.lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    os.write(fd, b"12345\n")
    try:
        r = _tmem("run", CASE1, "--out", out, *_sets(SMALL))
        assert r.exit_code == 2 and "another tmem process (pid 12345)" in r.stderr
    finally:
        os.close(fd)
    assert not (out / "summary.json").exists()


def test_resume_of_missing_or_foreign_directory_is_refused(tmp_path):
    """--resume on a missing directory, one without run.json, or a truncated run.json exits
    2 (and never starts afresh)."""
    r = _tmem("montecarlo", "--resume", "--out", tmp_path / "none")
    assert r.exit_code == 2 and "nothing to resume" in r.stderr
    assert not (tmp_path / "none").exists()
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "summary.json").write_text("{}")
    r = _tmem("montecarlo", "--resume", "--out", run_dir)
    assert r.exit_code == 2
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "run.json").write_text('{"tmem_version": ')
    r = _tmem("montecarlo", "--resume", "--out", bad)
    assert r.exit_code == 2 and "run.json cannot be read" in r.stderr


# ------------------------------------------------------------------ 4. resume and batches
@pytest.fixture(scope="module")
def mc_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("mc") / "run"
    r = _tmem("montecarlo", MC_FILE, "--samples", 8, "--batch", 4, "--seed", 7, "--out", out,
              *_sets(MC_SMALL))
    assert r.exit_code == 0, r.output
    return out


def test_resume_takes_the_run_from_run_json(mc_run):
    """--resume --out DIR alone completes the run from run.json (nothing left to do: the
    samples are unchanged); a differing --samples is refused naming it and both values."""
    before = pq.read_table(mc_run / "samples.parquet").column("daf").to_pylist()
    r = _tmem("montecarlo", "--resume", "--out", mc_run)
    assert r.exit_code == 0, r.output
    assert pq.read_table(mc_run / "samples.parquet").column("daf").to_pylist() == before
    r = _tmem("montecarlo", "--resume", "--out", mc_run, "--samples", 10)
    assert r.exit_code == 2 and "--samples (8 in the run, 10 given)" in r.stderr
    assert "scenario" not in r.stderr


def test_damaged_or_foreign_batch_is_recomputed(mc_run, tmp_path):
    """A truncated batch file and a valid batch of another run (other seed) are reported
    and recomputed on --resume; the merged samples equal the original ones."""
    before = pq.read_table(mc_run / "samples.parquet").to_pylist()
    b0 = mc_run / "batches" / "batch_00000.parquet"
    b0.write_bytes(b0.read_bytes()[:200])
    other = tmp_path / "other"
    r = _tmem("montecarlo", MC_FILE, "--samples", 8, "--batch", 4, "--seed", 8, "--out", other,
              *_sets(MC_SMALL))
    assert r.exit_code == 0
    (mc_run / "batches" / "batch_00001.parquet").write_bytes(
        (other / "batches" / "batch_00001.parquet").read_bytes())
    (mc_run / "batches" / "batch_00001.parquet.tmp-99999").write_bytes(b"stale")
    r = _tmem("montecarlo", "--resume", "--out", mc_run)
    assert r.exit_code == 0, r.output
    assert "batch_00000.parquet: unreadable" in r.stderr
    assert "batch_00001.parquet: belongs to another run" in r.stderr
    assert "removed" in r.stderr and not list(mc_run.rglob("*.tmp-*"))
    after = pq.read_table(mc_run / "samples.parquet").to_pylist()
    assert json.dumps(after, default=str) == json.dumps(before, default=str)


def test_summary_json_is_strict_json(mc_run):
    """summary.json parses with a parser that rejects NaN and Infinity."""
    def reject(token):
        raise ValueError(token)

    json.loads((mc_run / "summary.json").read_text(), parse_constant=reject)
    assert math.isfinite(json.loads((mc_run / "summary.json").read_text())["mean"])
