"""What every output file says about itself: one ``tmem`` metadata convention.

Every Parquet file (``timeseries.parquet``, ``samples.parquet``, ``sweep.parquet``) carries a
schema-metadata key ``tmem``, and every ``summary.json`` a top-level key ``tmem``, holding the
same JSON object (:func:`file_metadata`):

``tmem_version``
    the version that wrote the file;
``git_commit``
    ``git rev-parse HEAD`` of the checkout tmem was imported from, or null when tmem is not
    running from a git checkout (an installed wheel);
``command``
    ``run``, ``montecarlo`` or ``sweep``;
``scenario``
    the resolved scenario (every default filled) with the keys of a scenario file, so that
    it can be written back as TOML (``tmem.config.to_toml``) and loaded again: ``tmem run``
    keeps the speed as ``speed_kmh`` only; ``tmem montecarlo`` has no ``speed_kmh`` and no
    ``voids`` (the ``[montecarlo]`` table draws them) and its ``[montecarlo]`` table in the
    file's keys; ``tmem sweep`` the base scenario (its voids and speed are replaced per row);
``settings``
    the command's settings that are not scenario keys (``run``: ``dt_s``, ``n_steps``;
    ``montecarlo``: ``samples``, ``seed``, ``batch_size``, ``run_id``; ``sweep``: ``cases``,
    ``speeds_kmh``, ``figure_speed_kmh``);
``wheel_order``
    how the wheels are numbered: wheel 1 is the front wheel, then front to rear (the
    ``_w1`` ... ``_wN`` columns and every per-wheel list).

Parquet columns also carry their unit as field metadata (``unit``: ``N``, ``m``, ``s``,
``rad``, ``km/h``; ``-`` for dimensionless values such as the DAF, and for indices, counts,
flags and labels), read from the column name (:func:`unit_of`).

The keys that files had before this convention stay: ``tmem_version`` and ``tmem_scenario``
in ``timeseries.parquet``, ``metadata`` in ``summary.json``, and in ``samples.parquet`` the
run's identity (``samples``, ``seed``, ``batch_size``, ``run_id``, ``input``) beside the
convention's keys, with the earlier ``tmem`` object whole as ``tmem_run`` (run.json's form).
"""

from __future__ import annotations

import functools
import json
import re
import subprocess
from pathlib import Path

import pyarrow as pa

from .. import __version__
from .files import json_ready

__all__ = ["KEY", "WHEEL_ORDER", "git_commit", "scenario_keys", "file_metadata", "unit_of",
           "with_units", "schema_metadata"]

KEY = "tmem"
WHEEL_ORDER = "wheel 1 = front wheel, numbered front to rear (columns and lists _w1 ... _wN)"


@functools.cache
def git_commit() -> str | None:
    """``git rev-parse HEAD`` of the checkout holding this tmem package, None if it is not
    in one (or git is missing)."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():  # a directory, or a file in a git worktree
        return None
    try:
        proc = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    commit = proc.stdout.strip()
    return commit if proc.returncode == 0 and re.fullmatch(r"[0-9a-f]{40}", commit) else None


def scenario_keys(resolved: dict) -> dict:
    """The resolved scenario with the keys of a scenario file: ``speed_mps`` is left out
    where ``speed_kmh`` gives the speed (a file gives one of them), and the ``input`` of a
    Monte Carlo run (kept in run.json) too."""
    out = {k: v for k, v in resolved.items() if k != "input"}
    if "speed_kmh" in out:
        out.pop("speed_mps", None)
    return json_ready(out)


def file_metadata(command: str, scenario: dict, settings: dict) -> dict:
    """The ``tmem`` object of an output file (see the module docstring); ``scenario`` in the
    file's keys (:func:`scenario_keys`)."""
    return json_ready({
        "tmem_version": __version__,
        "git_commit": git_commit(),
        "command": command,
        "scenario": scenario,
        "settings": settings,
        "wheel_order": WHEEL_ORDER,
    })


# column-name suffix (after a per-wheel _w<j> or per-sleeper _s<i>) -> unit
_SUFFIX_UNITS = (("_N", "N"), ("_m", "m"), ("_s", "s"), ("_rad", "rad"), ("_kmh", "km/h"),
                 ("_mps", "m/s"))


def unit_of(column: str) -> str:
    """The unit of a column, from its name: ``contact_force_N_w1`` -> ``N``,
    ``void_sleeper_displacement_m_s0`` -> ``m``, ``t_s`` -> ``s``, ``speed_kmh`` ->
    ``km/h``; ``-`` for the rest (DAF, losses, ids, counts, flags, status)."""
    name = re.sub(r"_(?:w|s)\d+$", "", column)
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return "-"


def with_units(table: pa.Table) -> pa.Table:
    """``table`` with a ``unit`` entry in every field's metadata (:func:`unit_of`)."""
    fields = [f.with_metadata({**(f.metadata or {}), b"unit": unit_of(f.name).encode()})
              for f in table.schema]
    schema = pa.schema(fields, metadata=table.schema.metadata)
    return pa.Table.from_arrays(table.columns, schema=schema)


def schema_metadata(meta: dict, **old: str) -> dict[bytes, bytes]:
    """Schema metadata: ``tmem`` (the convention's object as JSON) and the older keys."""
    out = {KEY.encode(): json.dumps(meta, allow_nan=False).encode()}
    out.update({k.encode(): v.encode() for k, v in old.items()})
    return out
