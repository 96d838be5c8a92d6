"""``tmem montecarlo`` on Dask distributed (--scheduler, --local-workers): the samples do not
depend on the executor, the worker or the batch size; a worker lost mid-run costs only a
recomputation; resume works as in-process; bad set-ups exit 2 before anything is written.

One LocalCluster of 2 worker processes (one thread each, TMEM_THREADS=1) serves the module;
each worker compiles the Taichi kernels on its first batch (a few seconds). The ensemble is
the bundled default Monte Carlo scenario on tests/test_montecarlo.py's coarse numerics, 12
samples. Batches of 2, 3, 4 and 5 all use kernel
capacities 4 or 8 (batches round up to a power of two, at least 4), which every process
compiles once.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

distributed = pytest.importorskip("distributed")

from tmem.campaign import DaskExecutor, finalize, prepare, run as run_campaign  # noqa: E402
from tmem.cli import app  # noqa: E402

from test_montecarlo import MC_FILE, _sets, assert_bitwise_equal  # noqa: E402

N = 12
# Coarse and short, with the start pinned (the bundled file's numerics may change): the
# segment's front starts at -5 - 0.15 s V + 3 <= -12 m, behind sleeper 0; the last wheel reaches
# -5 + 28 - 20.5 = 2.5 m, so voids on sleepers 0..2 (clusters up to 4, x = 2.4 m) are crossed.
COARSE = ["numerics.dt_s=5e-5", "numerics.element_length_m=0.5", "numerics.run_in_m=12",
          "numerics.run_in_coarse_s=0.1",
          "numerics.passage_m=28", "numerics.start_m=-5", "montecarlo.voids.window=[0,2]"]
ENSEMBLE = [str(MC_FILE), "--samples", str(N), *_sets(COARSE)]
OVERRIDES = COARSE + [f"montecarlo.samples={N}"]

runner = CliRunner()


def _mc(*args):
    return runner.invoke(app, ["montecarlo", *map(str, args)], prog_name="tmem")


def _samples(out: Path):
    return pq.read_table(out / "samples.parquet")


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("dask")


@pytest.fixture(scope="module")
def reference(root) -> Path:
    """The in-process run (the default executor, in this process: Taichi and BLAS on every
    core), batches of 4."""
    out = root / "inprocess"
    result = _mc(*ENSEMBLE, "--batch", 4, "--out", out)
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def cluster(reference):
    """One LocalCluster of 2 spawned worker processes for the module, started by the same
    code as ``--local-workers 2``, after this process has run Taichi (the reference run; a
    forked worker would hang). Records what each worker held before its first task."""
    old = os.environ.pop("TMEM_THREADS", None)
    environ = dict(os.environ)
    try:
        ex = DaskExecutor.start(local_workers=2)
    finally:
        if old is not None:
            os.environ["TMEM_THREADS"] = old
    # __DASK_PARENT_PID (for process titles only) may stay
    ex.environ_kept = all(os.environ.get(k) == environ.get(k) for k in set(os.environ) | set(environ)
                          if k != "TMEM_THREADS" and not k.startswith("__DASK"))
    ex.fresh = ex.client.run(lambda: ("taichi" in sys.modules, os.environ.get("TMEM_THREADS"),
                                      os.environ.get("OPENBLAS_NUM_THREADS")))
    yield ex
    ex.close()


def test_workers_are_spawned_fresh_processes(cluster):
    """Workers are spawned, never forked from this process that has run Taichi: before its
    first task no worker has Taichi imported. Each has one Dask thread, TMEM_THREADS = cores
    // workers (at least 1) for its Taichi threads, and Dask's single BLAS thread. What the
    nanny sets in this process's environment for its workers does not stay there (later
    child processes would inherit it)."""
    assert distributed.utils.get_mp_context().get_start_method() == "spawn"
    assert len(cluster.fresh) == 2
    expected = str(max(1, (os.cpu_count() or 1) // 2))
    for addr, (taichi_loaded, threads, blas) in cluster.fresh.items():
        assert taichi_loaded is False, addr
        assert threads == expected
        assert blas == "1"
    assert cluster.environ_kept, "starting the cluster changed this process's environment"
    info = cluster.client.scheduler_info()["workers"]
    assert sorted(w["nthreads"] for w in info.values()) == [1, 1]
    assert "2 worker(s) of 1 thread(s)" in cluster.describe()


@pytest.fixture(scope="module")
def dask_runs(cluster, reference, root):
    """``tmem montecarlo --scheduler ADDRESS`` with batches of 2 and 5 (6 and 3 tasks)."""
    address = cluster.client.scheduler.address
    outs = {}
    for batch in (2, 5):
        out = root / f"dask_batch{batch}"
        result = _mc(*ENSEMBLE, "--batch", batch, "--out", out, "--scheduler", address)
        assert result.exit_code == 0, result.output
        assert f"dask: scheduler {address}, 2 worker(s)" in result.stderr
        outs[batch] = out
    return outs


@pytest.mark.parametrize("batch", [2, 5])
def test_dask_run_equals_in_process_run(dask_runs, reference, batch):
    """On 2 workers, with batches of 2 or 5 whose results come back in any order, the merged
    samples.parquet is bit for bit the in-process run's with batches of 4: ids 0..11 once
    each, every column equal; the summary's statistics are equal too. (The workers run one
    Taichi and one BLAS thread each, this process as many as cores.)"""
    table = _samples(dask_runs[batch])
    assert table.column("sample_id").to_pylist() == list(range(N))
    assert_bitwise_equal(table, _samples(reference))
    s_dask = json.loads((dask_runs[batch] / "summary.json").read_text())
    s_ref = json.loads((reference / "summary.json").read_text())
    for key in ("n", "mean", "std", "percentiles", "exceedance", "worst"):
        assert s_dask[key] == s_ref[key], key
    assert len(list((dask_runs[batch] / "batches").glob("batch_*.parquet"))) == -(-N // batch)


def _processing_counts(dask_scheduler) -> dict:
    """How many times each tmem batch task was sent to a worker (scheduler side)."""
    counts: dict = {}
    for t in dask_scheduler.transition_log:
        if str(t[0]).startswith("tmem-batch") and t[2] == "processing":
            counts[t[0]] = counts.get(t[0], 0) + 1
    return counts


def test_killed_worker_batches_are_recomputed(cluster, reference, tmp_path):
    """SIGKILL of a worker right after the first batch came back, while it holds another:
    the scheduler sends that batch again (to the other worker, or to the one its nanny
    restarts) and the run completes with every sample once, bit for bit the in-process run's."""
    client = cluster.client
    out = tmp_path / "killed"
    base, spec, resolved, meta = prepare(MC_FILE, OVERRIDES + ["montecarlo.batch_size=2"], out,
                                         resume=False)
    before = client.run_on_scheduler(_processing_counts)
    killed = {}

    def progress(done, total):
        if done and not killed:
            busy = {a: ts for a, ts in client.processing().items() if ts}
            assert busy, "no batch in flight to lose"
            addr = max(busy, key=lambda a: len(busy[a]))
            pid = client.run(os.getpid, workers=[addr])[addr]
            os.kill(pid, signal.SIGKILL)
            killed.update(addr=addr, pid=pid, keys=busy[addr])

    run_campaign(base, spec, resolved, meta, out, progress=progress, executor=cluster)
    summary = finalize(out, spec, meta)
    assert killed, "no worker was killed"
    counts = client.run_on_scheduler(_processing_counts)
    sent = {k: c - before.get(k, 0) for k, c in counts.items() if c > before.get(k, 0)}
    assert len(sent) == 6 and all(k.startswith("tmem-batch-") for k in sent)
    assert max(sent[k] for k in killed["keys"]) >= 2, "the lost batch was not sent again"
    assert summary["complete"] is True and summary["samples_done"] == N
    assert_bitwise_equal(_samples(out), _samples(reference))
    # the nanny restarts the lost worker: the module's later tests get 2 workers again
    client.wait_for_workers(2, timeout=60)
    assert killed["pid"] not in client.run(os.getpid).values()


def test_resume_on_dask_skips_the_batches_on_disk(cluster, reference, tmp_path):
    """--resume with --scheduler runs only the batches not on disk: the 2 batch files left
    by an interrupted run stay byte for byte, and the completed table is the in-process one."""
    out = tmp_path / "resumed"
    (out / "batches").mkdir(parents=True)
    shutil.copy(reference / "run.json", out / "run.json")
    kept = {}
    for k in (0, 2):
        name = f"batch_{k:05d}.parquet"
        shutil.copy(reference / "batches" / name, out / "batches" / name)
        kept[name] = ((out / "batches" / name).read_bytes(),
                      (out / "batches" / name).stat().st_mtime_ns)
    result = _mc(*ENSEMBLE, "--batch", 4, "--out", out, "--resume",
                 "--scheduler", cluster.client.scheduler.address)
    assert result.exit_code == 0, result.output
    for name, (data, mtime) in kept.items():
        assert (out / "batches" / name).read_bytes() == data
        assert (out / "batches" / name).stat().st_mtime_ns == mtime
    assert sorted(p.name for p in (out / "batches").glob("*.parquet")) == [
        f"batch_{k:05d}.parquet" for k in range(3)]
    assert_bitwise_equal(_samples(out), _samples(reference))


def test_local_workers_flag(reference, tmp_path):
    """``--local-workers 2 --json`` starts its own 2-process cluster, prints only the summary
    JSON on stdout and gives the in-process samples (batches of 3: 4 tasks)."""
    out = tmp_path / "local"
    result = _mc(*ENSEMBLE, "--batch", 3, "--out", out, "--local-workers", 2, "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout) == json.loads((out / "summary.json").read_text())
    assert "dask: LocalCluster" in result.stderr
    assert_bitwise_equal(_samples(out), _samples(reference))


# ------------------------------------------------------------------------- bad set-ups
def test_dask_missing_exits_2(monkeypatch, reference, tmp_path):
    """Without Dask installed, --local-workers and --scheduler exit 2 with the install hint
    and write nothing; the default in-process run needs no Dask."""
    for name in ("dask", "distributed"):
        monkeypatch.setitem(sys.modules, name, None)  # import -> ImportError
    for flag, value in (("--local-workers", 2), ("--scheduler", "tcp://127.0.0.1:9")):
        out = tmp_path / flag.strip("-")
        result = _mc(*ENSEMBLE, "--out", out, flag, value)
        assert result.exit_code == 2, result.output
        assert f"error: {flag} needs Dask distributed" in result.stderr
        assert "pip install '.[dask]'" in result.stderr
        assert not out.exists()
    out = tmp_path / "inprocess"
    result = _mc(*ENSEMBLE, "--batch", 4, "--out", out)
    assert result.exit_code == 0, result.output
    assert_bitwise_equal(_samples(out), _samples(reference))


def test_unreachable_scheduler_exits_2(tmp_path):
    """A scheduler that does not answer: exit 2 naming the address, nothing written."""
    import dask

    out = tmp_path / "out"
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        result = _mc(*ENSEMBLE, "--out", out, "--scheduler", "tcp://127.0.0.1:9")
    assert result.exit_code == 2, result.output
    assert "--scheduler: cannot connect to tcp://127.0.0.1:9" in result.stderr
    assert not out.exists()


def test_scheduler_and_local_workers_exclude_each_other(tmp_path):
    """Both flags at once: exit 2, nothing written."""
    out = tmp_path / "out"
    result = _mc(*ENSEMBLE, "--out", out, "--scheduler", "tcp://127.0.0.1:9",
                 "--local-workers", 2)
    assert result.exit_code == 2
    assert "exclude each other" in result.stderr
    assert not out.exists()

