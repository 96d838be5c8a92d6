"""The ``tmem montecarlo`` command: reproducibility, agreement with single runs, statistics,
checkpoints and resume, bad input, divergence, and its JSON output.

Every run is the bundled default Monte Carlo scenario, made small and coarse (a few seconds
a run on two cores): 0.5 m elements, dt = 5e-5 s, 12 m run-in, 28 m passage. With a 28 m
passage the last wheel reaches x = start + passage - wheelbase = -5 + 28 - 20.5 = 2.5 m while
recording, so the void window shrinks to sleepers 0..2: clusters of up to 3 reach sleeper 4
(x = 2.4 m); the truncated segment starts with its front at -5 - 12 + 15 = -2 m, behind
sleeper 0. The statistics themselves (intervals, quantiles) are checked against known
distributions in tests/test_stats.py; here only the plumbing around them is.

The engine compiles one kernel per batch capacity (batches round up to a power of two, at
least 4), so the batch sizes below are chosen to reuse the capacities 4, 8 and 32.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from tmem.cli import app
from tmem.ensemble import SAMPLE_COLUMNS, draw_sample, load_montecarlo
from tmem.stats import summarize

REPO_ROOT = Path(__file__).resolve().parent.parent
MC_FILE = REPO_ROOT / "scenarios" / "montecarlo_default.toml"

COARSE = [
    "numerics.dt_s=5e-5",
    "numerics.element_length_m=0.5",
    "numerics.run_in_m=12",
    "numerics.run_in_coarse_s=0.1",  # 9.7 m at 350 km/h, at the file's 8e-5 s
    "numerics.passage_m=28",
]
WINDOW = "montecarlo.voids.window=[0,2]"
N_SAMPLES = 24  # 6 batches of 4 for the interrupt tests


def _sets(items: list[str]) -> list[str]:
    return [arg for item in items for arg in ("--set", item)]


# The file's seed (20261212) is kept: its first 24 samples include tensionless ones and
# clusters reaching the window's last sleeper.
ENSEMBLE = [str(MC_FILE), "--samples", str(N_SAMPLES), *_sets(COARSE + [WINDOW])]

runner = CliRunner()


def _mc(*args) -> object:
    """``tmem montecarlo ARGS`` in this process (kernels compiled once per process)."""
    return runner.invoke(app, ["montecarlo", *map(str, args)], prog_name="tmem")


def _env(threads: int | None = None) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO_ROOT), env.get("PYTHONPATH")) if p)
    env["ENABLE_TAICHI_HEADER_PRINT"] = "False"
    if threads is not None:
        env["TMEM_THREADS"] = str(threads)
    return env


def _spawn(args, stdout: Path, stderr: Path, threads: int | None = None) -> subprocess.Popen:
    """``python -m tmem.cli montecarlo ARGS`` as a child process, output into files (a
    full pipe must not stall it)."""
    return subprocess.Popen(
        [sys.executable, "-m", "tmem.cli", "montecarlo", *map(str, args)],
        cwd=REPO_ROOT, env=_env(threads), stdout=stdout.open("w"), stderr=stderr.open("w"),
        # Ctrl-C reaches the child even when the tests themselves run in the background (a
        # shell starts background jobs with SIGINT ignored, and children inherit that)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


# ------------------------------------------------------------------------- comparisons
def _bits(arr: pa.Array):
    """A column's content in a form whose equality is bitwise: float64 as their uint64
    patterns, lists as (lengths, flattened values)."""
    assert arr.null_count == 0
    if pa.types.is_list(arr.type):
        return ("list", arr.value_lengths().to_numpy(zero_copy_only=False), _bits(arr.flatten()))
    if pa.types.is_floating(arr.type):
        return ("float", _f64_bits(arr.to_numpy(zero_copy_only=False)))
    return ("other", np.asarray(arr.to_pylist(), dtype=object))


def _same(a, b) -> bool:
    if isinstance(a, tuple):
        return len(a) == len(b) and a[0] == b[0] and all(_same(x, y) for x, y in zip(a[1:], b[1:]))
    return a.shape == b.shape and np.array_equal(a, b)


def assert_bitwise_equal(t1: pa.Table, t2: pa.Table) -> None:
    """Same columns, same order, same types, every value bit for bit (metadata ignored)."""
    assert t1.column_names == t2.column_names
    assert t1.num_rows == t2.num_rows
    for name in t1.column_names:
        c1, c2 = t1.column(name).combine_chunks(), t2.column(name).combine_chunks()
        assert c1.type == c2.type, f"column {name}: {c1.type} != {c2.type}"
        assert _same(_bits(c1), _bits(c2)), f"column {name} differs"


def _f64_bits(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64).view(np.uint64)


def _samples(out: Path) -> pa.Table:
    return pq.read_table(out / "samples.parquet")


# ------------------------------------------------------------------------- shared runs
@pytest.fixture(scope="module")
def ensemble(tmp_path_factory):
    """``ensemble(batch)``: the 24-sample ensemble run in this process with that batch
    size (each run once per module)."""
    root = tmp_path_factory.mktemp("montecarlo")
    results: dict[int, object] = {}

    def get(batch: int) -> Path:
        out = root / f"batch_{batch}"
        if batch not in results:
            results[batch] = _mc(*ENSEMBLE, "--batch", batch, "--out", out)
            assert results[batch].exit_code == 0, results[batch].output
        return out

    get.results = results  # the CliRunner result of each run
    return get


@pytest.fixture(scope="module")
def threaded(tmp_path_factory):
    """The same ensemble in two child processes at once, ``TMEM_THREADS=1`` and ``=2``,
    batches of 8 (two lane groups of 4, so two threads really split a batch), with --json.
    Returns {threads: (out, stdout, stderr, returncode)}."""
    root = tmp_path_factory.mktemp("threads")
    procs = {}
    for threads in (1, 2):
        out = root / f"t{threads}"
        so, se = root / f"t{threads}.stdout", root / f"t{threads}.stderr"
        procs[threads] = (out, so, se, _spawn([*ENSEMBLE, "--batch", 8, "--out", out, "--json"],
                                              so, se, threads=threads))
    res = {}
    for threads, (out, so, se, proc) in procs.items():
        rc = proc.wait(timeout=300)
        res[threads] = (out, so.read_text(), se.read_text(), rc)
    return res


# ------------------------------------------------------------------------- 1. seeds
@pytest.mark.parametrize("batch", [1, 4, 7])
def test_samples_do_not_depend_on_batch_size(ensemble, batch):
    """Each sample draws from its own seed stream and no arithmetic mixes instances, so
    samples.parquet is bit for bit the same with batches of 1, 4 and 7 as with one batch
    of 64 (that holds all 24 samples): same columns, inputs and forces."""
    ref = _samples(ensemble(64))
    table = _samples(ensemble(batch))
    assert table.column("sample_id").to_pylist() == list(range(N_SAMPLES))
    assert_bitwise_equal(table, ref)


def test_samples_do_not_depend_on_thread_count(ensemble, threaded):
    """Child processes with TMEM_THREADS=1 and =2 give samples.parquet bit for bit equal to
    each other and to the run in this process (one batch, all cores)."""
    for threads, (out, _, stderr, rc) in threaded.items():
        assert rc == 0, f"TMEM_THREADS={threads}: {stderr}"
    t1, t2 = _samples(threaded[1][0]), _samples(threaded[2][0])
    assert_bitwise_equal(t1, t2)
    assert_bitwise_equal(t1, _samples(ensemble(64)))


def test_samples_table_has_every_column(ensemble):
    """samples.parquet has one row per sample, the documented columns plus the per-wheel
    maximum contact forces and the random profile's seed, level and RMS (the default
    scenario draws a profile per sample), and every sample of this ensemble is ok; the
    realisations differ from sample to sample and their RMS is that of the spectrum's band
    (1.58 mm over 1-50 m) to within the scatter of a ~70 m stretch."""
    table = _samples(ensemble(64))
    assert table.column_names == SAMPLE_COLUMNS + [f"max_contact_force_N_w{j}" for j in range(1, 5)] \
        + ["irregularity_seed", "irregularity_scale", "irregularity_rms_m"]
    seeds = table.column("irregularity_seed").to_pylist()
    assert len(set(seeds)) == len(seeds)
    rms = np.array(table.column("irregularity_rms_m").to_pylist())
    assert 0.7e-3 < np.median(rms) < 2.0e-3 and np.all(rms > 0)
    assert set(table.column("status").to_pylist()) == {"ok"}
    daf = table.column("daf").to_numpy()
    assert np.all(np.isfinite(daf)) and np.all(daf > 1.0)
    meta = json.loads(table.schema.metadata[b"tmem"])
    assert meta["samples"] == N_SAMPLES and meta["batch_size"] == 64


# ------------------------------------------------------------------------- 2. single runs
SAMPLE_IDS = (0, 1, 12, 13)  # tensionless; bilateral; 4 voids; a cluster on sleepers 2..4


def test_samples_equal_single_tmem_runs(ensemble, tmp_path):
    """A sample is the scenario that draw_sample describes: ``tmem run`` of that scenario
    (speed, voids with their gaps and losses, tensionless flag, same numerics) gives the
    same static load, extreme contact forces, DAF, rail and void-sleeper extremes, bit for
    bit, although ``tmem run`` records series and the ensemble does not; the rail profile is
    the sample's realisation: ``irregularity.seed`` = the recorded irregularity_seed."""
    _, spec, _ = load_montecarlo(MC_FILE, COARSE + [WINDOW, f"montecarlo.samples={N_SAMPLES}"])
    text = MC_FILE.read_text()
    assert "\n[montecarlo]\n" in text
    base = tmp_path / "base.toml"  # the file without its [montecarlo] tables
    base.write_text(text.split("\n[montecarlo]\n")[0])
    table = _samples(ensemble(64)).to_pylist()

    draws = [draw_sample(spec, i) for i in SAMPLE_IDS]
    assert {d["tensionless_ballast"] for d in draws} == {True, False}
    assert max(len(d["void_sleepers"]) for d in draws) >= 4
    for d in draws:
        row = table[d["sample_id"]]
        assert row["sample_id"] == d["sample_id"]
        for key in ("speed_kmh", "void_sleepers", "void_gaps_m", "void_losses",
                    "tensionless_ballast"):
            assert row[key] == d[key], key
        voids = ", ".join(f"{{sleeper = {k}, loss = {loss!r}, gap_m = {gap!r}}}" for k, loss, gap
                          in zip(d["void_sleepers"], d["void_losses"], d["void_gaps_m"]))
        out = tmp_path / f"sample_{d['sample_id']}"
        result = runner.invoke(app, [
            "run", str(base), "--out", str(out), "--json", *_sets(COARSE),
            "--set", f"speed_kmh={d['speed_kmh']!r}", "--set", f"voids=[{voids}]",
            "--set", f"track.tensionless_ballast={str(d['tensionless_ballast']).lower()}",
            "--set", f"irregularity.seed={row['irregularity_seed']}",
        ], prog_name="tmem")
        assert result.exit_code == 0, result.output
        single = json.loads(result.stdout)
        assert single["diverged"] is False
        assert single["metadata"]["scenario"]["speed_kmh"] == pytest.approx(d["speed_kmh"])
        for key in ("max_contact_force_N", "daf", "static_wheel_load_N", "min_contact_force_N",
                    "max_rail_deflection_m", "max_void_sleeper_displacement_m"):
            assert np.array_equal(_f64_bits(single[key]), _f64_bits(row[key])), \
                f"sample {d['sample_id']}: {key} {single[key]!r} != {row[key]!r}"
        per_wheel = [row[f"max_contact_force_N_w{j}"] for j in range(1, 5)]
        assert np.array_equal(_f64_bits(single["max_contact_force_N_per_wheel"]),
                              _f64_bits(per_wheel))
        assert single["contact_lost"] == row["contact_lost"]


# ------------------------------------------------------------------------- 4. interrupts
def _wait_for_batch(proc: subprocess.Popen, bdir: Path, timeout_s: float = 240.0) -> None:
    t0 = time.monotonic()
    while not list(bdir.glob("batch_*.parquet")):
        assert proc.poll() is None, "the run ended before its first batch file appeared"
        assert time.monotonic() - t0 < timeout_s, "no batch file appeared"
        time.sleep(0.01)


def test_kill_then_resume_equals_uninterrupted_run(ensemble, tmp_path):
    """SIGKILL after the first checkpoint leaves only whole, readable batch files (4 rows,
    the batch's ids); --resume runs the rest, and the merged samples.parquet is bit for
    bit the uninterrupted run's: ids 0..23 once each, in order."""
    out = tmp_path / "killed"
    proc = _spawn([*ENSEMBLE, "--batch", 4, "--out", out], tmp_path / "so", tmp_path / "se")
    try:
        _wait_for_batch(proc, out / "batches")
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    files = sorted((out / "batches").glob("batch_*.parquet"))
    assert 1 <= len(files) < 6, "the run finished before it could be killed"
    for f in files:
        k = int(f.stem.split("_")[1])
        ids = pq.read_table(f).column("sample_id").to_pylist()
        assert ids == list(range(4 * k, 4 * k + 4))
    assert not (out / "samples.parquet").exists()

    result = _mc(*ENSEMBLE, "--batch", 4, "--out", out, "--resume")
    assert result.exit_code == 0, result.output
    assert len(list((out / "batches").glob("batch_*.parquet"))) == 6
    table = _samples(out)
    assert table.column("sample_id").to_pylist() == list(range(N_SAMPLES))
    assert_bitwise_equal(table, _samples(ensemble(4)))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True and summary["samples_done"] == N_SAMPLES


def test_ctrl_c_exits_130_with_partial_outputs(ensemble, tmp_path):
    """SIGINT (Ctrl-C) after the first checkpoint: exit code 130, a readable
    samples.parquet and summary.json covering exactly the finished batches (rows equal to
    the uninterrupted run's), and stderr says how to resume."""
    out = tmp_path / "interrupted"
    so, se = tmp_path / "so", tmp_path / "se"
    proc = _spawn([*ENSEMBLE, "--batch", 4, "--out", out], so, se)
    try:
        _wait_for_batch(proc, out / "batches")
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=120)
    finally:
        proc.kill()
        proc.wait(timeout=60)
    stderr = se.read_text()
    assert rc == 130, stderr
    assert f"--resume --out {out}" in stderr
    n_files = len(list((out / "batches").glob("batch_*.parquet")))
    assert 1 <= n_files < 6, "the run finished before it could be interrupted"
    table = _samples(out)
    ids = table.column("sample_id").to_pylist()
    assert len(ids) == 4 * n_files and ids == sorted(set(ids))
    ref = _samples(ensemble(4)).take(pa.array(ids))
    assert_bitwise_equal(table, ref)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["samples_done"] == len(ids)
    assert summary["samples_requested"] == N_SAMPLES
    assert summary["complete"] is False
    assert summary["n"] == len(ids)


# ------------------------------------------------------------------------- 3. statistics
def _check_summary_matches_rows(out: Path) -> dict:
    table = _samples(out)
    summary = json.loads((out / "summary.json").read_text())
    ok = np.array(table.column("status").to_pylist()) == "ok"
    expected = summarize(
        table.column("daf").to_numpy()[ok], table.column("speed_kmh").to_numpy()[ok],
        np.array(table.column("contact_lost").to_pylist(), dtype=bool)[ok],
        thresholds=summary["thresholds"], sample_id=table.column("sample_id").to_numpy()[ok],
    )
    assert summary["n"] == expected["n"] == int(ok.sum())
    assert summary["percentiles"]["P95"] == expected["percentiles"]["P95"]
    assert summary["exceedance"] == expected["exceedance"]
    for key in ("percentiles", "mean", "std", "mean_ci", "contact_loss", "worst"):
        assert summary[key] == expected[key], key
    return summary


def test_summary_is_summarize_of_the_samples(ensemble):
    """summary.json's P95, exceedance probabilities (with their intervals) and the other
    ensemble statistics are exactly tmem.stats.summarize of samples.parquet's rows."""
    summary = _check_summary_matches_rows(ensemble(64))
    assert summary["complete"] is True and summary["diverged"] == 0
    assert [e["threshold"] for e in summary["exceedance"]] == [1.2, 1.3, 1.5]


# ------------------------------------------------------------------------- 7. divergence
# Found by scanning dt: with dt = 1.75e-4 s (just below the explicit part's limit on 0.5 m
# elements, 1.76e-4 s) the integration blows up at 1000 km/h (from about 1.7e-4 s) but stays
# stable at 300 km/h (up to about 1.95e-4 s). The speed is
# the only per-sample input that moves the stability limit, so a two-valued speed table
# makes some samples diverge and others not, in one kernel batch.
DIVERGING = [
    str(MC_FILE), "--samples", 8, "--batch", 8,
    *_sets(["numerics.dt_s=1.75e-4", *COARSE[1:], WINDOW,
            'montecarlo.speed_kmh={distribution = "table", values = [300.0, 1000.0], '
            'weights = [0.5, 0.5]}',
            "numerics.run_in_coarse_s=0"]),  # at 1000 km/h 0.1 s would cover 28 m
]


@pytest.fixture(scope="module")
def diverging(tmp_path_factory):
    out = tmp_path_factory.mktemp("diverging") / "run"
    result = _mc(*DIVERGING, "--out", out)
    return out, result


def test_diverged_sample_is_flagged_and_excluded(diverging):
    """Samples whose integration blows up are kept in samples.parquet with status
    "diverged" and NaN results, counted and listed in summary.json, left out of the
    statistics, and warned about on stderr; the run still succeeds."""
    out, result = diverging
    assert result.exit_code == 0, result.output
    table = _samples(out)
    status = np.array(table.column("status").to_pylist())
    speed = table.column("speed_kmh").to_numpy()
    diverged = status == "diverged"
    assert set(status) == {"ok", "diverged"}
    assert np.array_equal(diverged, speed == 1000.0)
    for col in ("daf", "max_contact_force_N", "min_contact_force_N"):
        values = table.column(col).to_numpy()
        assert np.all(np.isnan(values[diverged])) and np.all(np.isfinite(values[~diverged]))
    assert not any(np.array(table.column("contact_lost").to_pylist())[diverged])
    ids = table.column("sample_id").to_numpy()
    summary = _check_summary_matches_rows(out)
    assert summary["diverged"] == int(diverged.sum())
    assert summary["diverged_sample_ids"] == ids[diverged].tolist()
    assert summary["n"] == int((~diverged).sum())
    assert summary["samples_done"] == 8 and summary["complete"] is True
    assert "diverged and were excluded" in result.stderr


# ------------------------------------------------------------------------- 8. --json
def test_json_prints_only_the_summary(threaded):
    """With --json, stdout of the process (file descriptor 1, where Taichi's native logger
    writes too) is exactly one JSON document, the summary.json content, with no progress
    bar on either stream."""
    for threads, (out, stdout, stderr, rc) in threaded.items():
        assert rc == 0, stderr
        assert stdout.count("\n") == 1 and stdout.endswith("\n")
        doc = json.loads(stdout)
        assert doc == json.loads((out / "summary.json").read_text())
        assert doc["samples_done"] == N_SAMPLES
        assert "samples/s" not in stdout + stderr and "━" not in stdout + stderr


def test_human_output_and_progress_on_the_right_streams(ensemble):
    """Without --json, stdout has the readable summary (P95, exceedances, written files)
    and the progress bar (samples done of total) goes to stderr."""
    ensemble(64)
    result = ensemble.results[64]
    assert "P95" in result.stdout and "P(DAF > 1.2)" in result.stdout
    assert "samples.parquet" in result.stdout
    assert "━" not in result.stdout
    assert f"{N_SAMPLES}/{N_SAMPLES}" in result.stderr


# ------------------------------------------------------------------------- 5. bad input
BAD = [
    ("montecarlo.speed_kmh.high=200", "montecarlo.speed_kmh.high", "negative width"),
    ("montecarlo.voids.count.weights=[0.5, 0.3, 0.3]", "montecarlo.voids.count.weights",
     "must sum to 1"),
    ('montecarlo.voids.gap_m.distribution="gamma"', "montecarlo.voids.gap_m.distribution",
     "unknown distribution 'gamma'"),
    ("montecarlo.sample=10", "montecarlo.sample", "unknown key"),
    ("montecarlo.voids.spread=2", "montecarlo.voids.spread", "unknown key"),
    ("montecarlo.voids.window=[0, 20]", "montecarlo.voids.window",
     "a void on sleeper 22 would be invalid"),
    ("montecarlo.voids.window=[-10, 2]", "montecarlo.voids.window",
     "a void on sleeper -10 would be invalid"),
    ("montecarlo.voids.loss.high=1.5", "montecarlo.voids.loss.high", "must lie in [0, 1]"),
    ('montecarlo.voids.loss={distribution = "fixed", value = -0.1}',
     "montecarlo.voids.loss.value", "must lie in [0, 1]"),
]


@pytest.mark.parametrize("override, key, message", BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_bad_distribution_exits_2_and_writes_nothing(tmp_path, override, key, message):
    """An invalid [montecarlo] value exits 2 before any simulation, names --set, the key
    and the reason on stderr, prints nothing on stdout and creates no --out directory (nor
    a progress bar: it shows with the run's first progress)."""
    out = tmp_path / "out"
    result = _mc(*ENSEMBLE, "--out", out, "--set", override)
    assert result.exit_code == 2, result.output
    assert f"--set: {key}: " in result.stderr
    assert message in result.stderr
    assert result.stdout == ""
    assert not out.exists()
    assert "0/?" not in result.stderr and "\u2501" not in result.stderr


def test_bad_key_in_file_names_file_and_line(tmp_path):
    """A misspelt key in the [montecarlo] table of a file exits 2 with file:line: key."""
    text = MC_FILE.read_text().replace("[montecarlo]\n", "[montecarlo]\nsample = 10\n")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    line = text.splitlines().index("sample = 10") + 1
    out = tmp_path / "out"
    result = _mc(path, "--out", out, *_sets(COARSE + [WINDOW]))
    assert result.exit_code == 2
    assert f"{path}:{line}: montecarlo.sample: unknown key" in result.stderr
    assert not out.exists()


# ------------------------------------------------------------------------- 6. --out reuse
def _snapshot(d: Path) -> dict:
    return {p.relative_to(d): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_resume_of_a_different_run_exits_2(ensemble):
    """--resume into a directory that holds a run with another seed exits 2, says which
    settings differ, and leaves the directory untouched."""
    out = ensemble(64)
    before = _snapshot(out)
    result = _mc(*ENSEMBLE, "--batch", 64, "--seed", 1, "--out", out, "--resume")
    assert result.exit_code == 2, result.output
    assert "holds a different run" in result.stderr and "seed" in result.stderr
    assert _snapshot(out) == before


def test_reusing_an_output_directory_needs_resume(ensemble, tmp_path):
    """The same run into a directory that already holds it, without --resume, exits 2
    (nothing is overwritten); so does any non-empty directory that is not a run."""
    out = ensemble(64)
    before = _snapshot(out)
    result = _mc(*ENSEMBLE, "--batch", 64, "--out", out)
    assert result.exit_code == 2, result.output
    assert "--resume" in result.stderr
    assert _snapshot(out) == before

    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    result = _mc(*ENSEMBLE, "--out", other)
    assert result.exit_code == 2, result.output
    assert "not tmem montecarlo outputs (notes.txt)" in result.stderr
    assert _snapshot(other) == {Path("notes.txt"): b"mine"}


# ------------------------------------------------------------------------- schema
def test_batches_without_voids_merge_with_the_others(tmp_path):
    """A Poisson void count gives some samples no void at all. The merged samples.parquet
    must still come out (exit 0), one row per sample, with the void columns typed as lists
    of sleeper indices and of floats whatever batch a void-free sample fell into."""
    out = tmp_path / "poisson"
    result = _mc(str(MC_FILE), "--samples", 8, "--batch", 1, "--out", out,
                 *_sets(COARSE + [WINDOW, 'montecarlo.voids.count={distribution = "poisson", '
                                          'mean = 1.0}']))
    assert result.exit_code == 0, result.output
    table = _samples(out)
    n_voids = table.column("n_voids").to_pylist()
    assert 0 in n_voids and max(n_voids) > 0
    assert table.schema.field("void_sleepers").type == pa.list_(pa.int64())
    assert table.schema.field("void_gaps_m").type == pa.list_(pa.float64())
    assert table.schema.field("void_losses").type == pa.list_(pa.float64())


def test_table_draws_are_those_of_numpy_choice():
    """A table distribution's draw is rng.choice(len(values), p=weights)'s, the same index
    from the same random numbers (so the samples' inputs do not depend on how it is drawn),
    zero weights included."""
    from tmem.ensemble import Distribution

    for weights in [(0.5, 0.3, 0.2), (0.0, 0.25, 0.0, 0.75), (1.0,)]:
        d = Distribution("table", values=tuple(range(len(weights))), weights=weights)
        for seed in range(200):
            r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
            for _ in range(5):
                assert d.draw(r1) == int(r2.choice(len(weights), p=np.asarray(weights)))
            assert r1.random() == r2.random()
