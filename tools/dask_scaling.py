"""Speed-up of ``tmem montecarlo`` on Dask local workers, against one worker and in-process.

One small campaign (the bundled default Monte Carlo scenario on coarse numerics: 0.5 m
elements, dt = 5e-5 s, 12 m run-in, 28 m passage from -5 m; void window sleepers 0..2), run
end to end by the CLI in a fresh process for each configuration:

- ``--local-workers 1`` with TMEM_THREADS=1 (one worker, one Taichi thread);
- ``--local-workers 2`` with TMEM_THREADS=1 each;
- in-process (the default executor) with TMEM_THREADS=2, for comparison.

For each it prints the wall time of the whole command (imports, cluster start, Taichi
compile on every worker, the run, the merge and the plots), the steady rate in samples/s
(from the batch files' modification times: samples written after the first batch of every
worker, over the time they took, so compile and start-up are left out), and the speed-up of
both against one worker: medians over --repeat runs, interleaved so that a slow spell of a
shared machine hits every configuration, with every run listed. Every run's samples.parquet
is checked to have all samples; the Dask runs' tables are compared bit for bit.

It first measures what the machine's cores deliver in parallel: a CPU-bound pure-Python loop
in one process, then in as many processes as cores at once; their aggregate throughput
against one process is the ceiling of any speed-up here (a shared or quota-limited VM may
give well under the number of cores); it is measured before and after the runs.

    python tools/dask_scaling.py [--samples 192] [--batch 8] [--repeat 1] [--json]
    python tools/dask_scaling.py --samples 384 --repeat 5   # docs/cluster.md
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COARSE = ["numerics.dt_s=5e-5", "numerics.element_length_m=0.5", "numerics.run_in_m=12",
          "numerics.run_in_coarse_s=0.1",
          "numerics.passage_m=28", "numerics.start_m=-5", "montecarlo.voids.window=[0,2]"]
CONFIGS = [  # (label, extra CLI arguments, TMEM_THREADS, workers running batches)
    ("dask, 1 worker x 1 thread", ["--local-workers", "1"], "1", 1),
    ("dask, 2 workers x 1 thread", ["--local-workers", "2"], "1", 2),
    ("in-process, 2 threads", [], "2", 1),
]


def run_one(extra: list[str], threads: str, workers: int, samples: int, batch: int,
            out: Path) -> dict:
    env = dict(os.environ, TMEM_THREADS=threads, ENABLE_TAICHI_HEADER_PRINT="False")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    cmd = [sys.executable, "-m", "tmem.cli", "montecarlo", "--samples", str(samples),
           "--batch", str(batch), "--out", str(out), "--json", *extra]
    for s in COARSE:
        cmd += ["--set", s]
    t0 = time.time()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.time() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    summary = json.loads(proc.stdout)
    assert summary["complete"] and summary["samples_done"] == samples, summary
    files = sorted((out / "batches").glob("batch_*.parquet"), key=lambda p: p.stat().st_mtime)
    times = [p.stat().st_mtime for p in files]
    # the first batch of every worker carries its Taichi compile: the steady rate starts
    # when the last of those is written
    first = min(workers, len(files) - 1)
    n_after = samples - first * batch
    rate = n_after / (times[-1] - times[first - 1]) if times[-1] > times[first - 1] else float("nan")
    return dict(wall_s=wall, steady_samples_per_s=rate, batches=len(files))


def differences(ref: Path, out: Path, name: str) -> str:
    """'' if the two samples.parquet are bit for bit equal, else which samples and columns
    differ (the run directory is then kept under the system's temporary directory)."""
    import pyarrow.parquet as pq

    a, b = pq.read_table(ref / "samples.parquet"), pq.read_table(out / "samples.parquet")
    if a.column_names != b.column_names or a.num_rows != b.num_rows:
        return f"{name}: other columns or row count"
    cols, ids = [], set()
    for c in a.column_names:
        x, y = a.column(c).to_pylist(), b.column(c).to_pylist()
        # repr of a float64 identifies it exactly (and NaN equals NaN here)
        bad = [k for k, (u, v) in enumerate(zip(x, y)) if repr(u) != repr(v)]
        if bad:
            cols.append(c)
            ids.update(bad)
    if not cols:
        return ""
    keep = Path(tempfile.gettempdir()) / f"dask_scaling_mismatch_{os.getpid()}"
    keep.mkdir(exist_ok=True)
    for d in (ref, out):
        subprocess.run(["cp", "-r", str(d), str(keep / d.name)], check=False)
    return f"{name}: samples {sorted(ids)[:20]} differ in {cols} (kept in {keep})"


_SPIN = "import time\nt = time.perf_counter()\ns = 0\nfor i in range(15_000_000): s += i\nprint(time.perf_counter() - t)"


def parallel_capacity(n: int) -> float:
    """Aggregate throughput of n CPU-bound processes at once over one alone."""
    def spin(k):
        procs = [subprocess.Popen([sys.executable, "-c", _SPIN], stdout=subprocess.PIPE, text=True)
                 for _ in range(k)]
        return [float(p.communicate()[0]) for p in procs]

    one = spin(1)[0]
    many = spin(n)
    return sum(one / t for t in many)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=192)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=1,
                    help="runs per configuration, interleaved (medians reported)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    cores = os.cpu_count() or 1
    capacity = parallel_capacity(cores)
    runs: dict[str, list[dict]] = {label: [] for label, *_ in CONFIGS}
    with tempfile.TemporaryDirectory() as tmp:
        dask_tables = []
        for r in range(args.repeat):  # interleaved, so that a slow spell hits every config
            for i, (label, extra, threads, workers) in enumerate(CONFIGS):
                out = Path(tmp) / f"{i}_{r}"
                runs[label].append(run_one(extra, threads, workers, args.samples, args.batch, out))
                if extra:
                    dask_tables.append((f"{label}, run {r + 1}", out))
        mismatches = [differences(dask_tables[0][1], out, name) for name, out in dask_tables[1:]]
        mismatches = [m for m in mismatches if m]
        dask_equal = not mismatches
        for m in mismatches:
            print(f"MISMATCH against {dask_tables[0][0]}: {m}", file=sys.stderr)
    capacity_after = parallel_capacity(cores)
    rows = []
    for label, _, threads, _ in CONFIGS:
        walls = [x["wall_s"] for x in runs[label]]
        rates = [x["steady_samples_per_s"] for x in runs[label]]
        rows.append(dict(config=label, TMEM_THREADS=threads,
                         wall_s=statistics.median(walls),
                         steady_samples_per_s=statistics.median(rates),
                         all_wall_s=[round(w, 2) for w in walls],
                         all_steady_samples_per_s=[round(r, 2) for r in rates]))
    base = rows[0]
    for r in rows:  # speed-ups of the medians
        r["speedup_wall"] = base["wall_s"] / r["wall_s"]
        r["speedup_steady"] = r["steady_samples_per_s"] / base["steady_samples_per_s"]
    info = dict(samples=args.samples, batch=args.batch, cores=cores,
                parallel_capacity=[capacity, capacity_after],
                machine=platform.processor() or platform.machine(), python=platform.python_version(),
                dask_tables_bitwise_equal=dask_equal, rows=rows)
    if args.json:
        print(json.dumps(info, indent=2))
        return
    print(f"tmem montecarlo, {args.samples} samples in batches of {args.batch} (coarse default "
          f"scenario), {cores} cores, median of {args.repeat} run(s)")
    print(f"parallel capacity: {cores} CPU-bound processes at once deliver {capacity:.2f}x "
          f"(before) and {capacity_after:.2f}x (after) the throughput of one")
    print(f"{'configuration':30} {'wall [s]':>9} {'steady [samples/s]':>19} "
          f"{'speed-up wall':>14} {'speed-up steady':>16}")
    for r in rows:
        print(f"{r['config']:30} {r['wall_s']:9.1f} {r['steady_samples_per_s']:19.2f} "
              f"{r['speedup_wall']:14.2f} {r['speedup_steady']:16.2f}")
    for r in rows:
        print(f"  {r['config']:28} every run: wall {r['all_wall_s']} s, "
              f"steady {r['all_steady_samples_per_s']} samples/s")
    print(f"Dask runs' samples.parquet bit for bit equal: {dask_equal}")


if __name__ == "__main__":
    main()
