"""A Monte Carlo campaign on disk: batches as checkpoints, resume, merged outputs.

Layout of the output directory::

    run.json                  what is being run (tmem version, resolved scenario, seed, ...)
    batches/batch_00000.parquet   one file per finished batch, written atomically
    samples.parquet           all finished samples, one row each, sorted by sample id
    summary.json              DAF statistics (see tmem.stats.summarize) and run metadata
    *.png                     histogram, DAF vs speed, exceedance curve, P95 convergence

A batch file appears only once its batch is complete (temporary name, then rename), so a
kill at any moment leaves every finished batch intact. ``resume`` skips the batches on disk
and runs the rest; since a sample depends only on the seed and its id, the merged table is
the one an uninterrupted run gives. The merged outputs are rewritten from the batch files at
the end, and also after an interrupt (covering the batches done so far).
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .ensemble import (MonteCarloSpec, atomic_write_bytes, batch_ids, load_montecarlo,
                       n_batches, run_metadata, run_samples)


class CampaignError(Exception):
    """The output directory cannot be used for this run (exit code 2)."""


class InProcessExecutor:
    """The default executor: runs each batch in this process (Taichi uses every core)."""

    def map_batches(self, fn, batches: Sequence[range], on_done, progress=None):
        for k, ids in batches:
            rows = fn(ids, (lambda f, k=k: progress(k, f)) if progress else None)
            on_done(k, rows)


_TYPES = {
    "sample_id": pa.int64(), "n_voids": pa.int64(), "void_sleepers": pa.list_(pa.int64()),
    "void_gaps_m": pa.list_(pa.float64()), "void_losses": pa.list_(pa.float64()),
    "tensionless_ballast": pa.bool_(), "contact_lost": pa.bool_(), "status": pa.string(),
}


def _table(rows: list[dict], meta: dict) -> pa.Table:
    """Rows -> table with a fixed schema (a batch whose samples have no voids must still
    give list<int64> void columns, or batches would not concatenate)."""
    names = list(rows[0]) if rows else []
    schema = pa.schema([(k, _TYPES.get(k, pa.float64())) for k in names],
                       metadata={b"tmem": json.dumps(meta).encode()})
    return pa.Table.from_pylist(rows, schema=schema)


def _write_parquet(path: Path, table: pa.Table) -> None:
    buf = io.BytesIO()
    pq.write_table(table, buf)
    atomic_write_bytes(path, buf.getvalue())


def prepare(path, overrides: Sequence[str], out: Path, resume: bool):
    """Validate the scenario and the output directory; returns (base, spec, resolved, meta).
    Nothing is written."""
    base, spec, resolved = load_montecarlo(path, overrides)
    meta = run_metadata(resolved, spec)
    run_file = out / "run.json"
    if run_file.exists():
        old = json.loads(run_file.read_text())
        if not resume:
            raise CampaignError(f"{out} already holds a Monte Carlo run: pass --resume to "
                                "complete it, or choose another --out")
        if old != json.loads(json.dumps(meta)):
            diff = sorted(k for k in meta if old.get(k) != json.loads(json.dumps(meta)).get(k))
            raise CampaignError(f"{out} holds a different run (differs in: {', '.join(diff)}); "
                                "resume needs the same scenario, seed, samples and batch size")
    elif out.exists() and any(out.iterdir()) and not resume:
        raise CampaignError(f"{out} exists and is not empty: choose another --out")
    return base, spec, resolved, meta


def run(base: dict, spec: MonteCarloSpec, resolved: dict, meta: dict, out: Path,
        progress: Callable[[int, int], None] | None = None, executor=None) -> None:
    """Run every batch not yet on disk. ``progress(samples_done, samples_total)``."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "run.json", json.dumps(meta, indent=2).encode())
    bdir = out / "batches"
    bdir.mkdir(exist_ok=True)
    todo = [(k, batch_ids(spec, k)) for k in range(n_batches(spec))
            if not (bdir / f"batch_{k:05d}.parquet").exists()]
    done_before = spec.samples - sum(len(ids) for _, ids in todo)
    finished = [done_before]
    sizes = dict(todo)

    def on_done(k, rows):
        _write_parquet(bdir / f"batch_{k:05d}.parquet", _table(rows, meta))
        finished[0] += len(rows)
        if progress:
            progress(finished[0], spec.samples)

    def part(k, fraction):
        if progress:
            progress(finished[0] + int(fraction * len(sizes[k])), spec.samples)

    if progress:
        progress(finished[0], spec.samples)
    ex = executor or InProcessExecutor()
    ex.map_batches(lambda ids, cb: run_samples(base, spec, ids, cb), todo, on_done, part)


def finalize(out: Path, spec: MonteCarloSpec, meta: dict) -> dict:
    """Merge the batch files into samples.parquet, compute the summary, write summary.json
    and the plots. Works on a partial run (covers the batches on disk)."""
    from .plots import write_plots
    from .stats import summarize

    files = sorted((out / "batches").glob("batch_*.parquet"))
    tables = [pq.read_table(f) for f in files]
    if tables:
        table = pa.concat_tables(tables).sort_by("sample_id")
    else:
        table = pa.table({"sample_id": pa.array([], pa.int64())})
    _write_parquet(out / "samples.parquet", table.replace_schema_metadata(
        {b"tmem": json.dumps(meta).encode()}))
    n = table.num_rows
    summary: dict = dict(samples_done=n, samples_requested=spec.samples,
                         complete=n == spec.samples)
    if n:
        ok = np.array(table.column("status").to_pylist()) == "ok"
        daf = np.asarray(table.column("daf").to_numpy(zero_copy_only=False))[ok]
        speed = np.asarray(table.column("speed_kmh").to_numpy(zero_copy_only=False))[ok]
        lost = np.asarray(table.column("contact_lost").to_pylist(), dtype=bool)[ok]
        ids = np.asarray(table.column("sample_id").to_numpy())[ok]
        summary["diverged"] = int((~ok).sum())
        summary["diverged_sample_ids"] = [int(i) for i in
                                          np.asarray(table.column("sample_id").to_numpy())[~ok]]
        if ok.any():
            w = spec.speed_band_width_kmh
            edges = np.arange(np.floor(speed.min() / w) * w, np.ceil(speed.max() / w) * w + w, w)
            if len(edges) < 2:
                edges = np.array([edges[0], edges[0] + w])
            stats = summarize(daf, speed, lost, thresholds=spec.thresholds,
                              band_edges_kmh=edges, sample_id=ids)
            summary.update(stats)
            write_plots(out, daf, speed, stats, spec.thresholds)
    summary["metadata"] = meta
    atomic_write_bytes(out / "summary.json", json.dumps(summary, indent=2, default=_json).encode())
    return summary


def _json(o):
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o))
