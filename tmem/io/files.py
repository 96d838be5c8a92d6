"""Writing files so that a reader never sees half of one, and values as plain JSON.

Every file tmem writes goes to ``<name>.tmp-<pid>`` beside its final path and is moved into
place with ``os.replace`` (atomic on one file system); an exception or an interrupt removes
the temporary file, and ``tmem.io.outdir`` clears any that a killed process left.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["replace_atomically", "atomic_write_bytes", "atomic_write_text", "json_ready",
           "TMP_MARK"]

TMP_MARK = ".tmp-"  # in the name of every temporary file (tmem.io.outdir recognises them)


def replace_atomically(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """Call ``write(tmp)`` to write the file's content to a temporary path, then move it to
    ``path``. Returns ``path``."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}{TMP_MARK}{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    return replace_atomically(path, lambda p: p.write_bytes(data))


def atomic_write_text(path: str | Path, text: str) -> Path:
    return replace_atomically(path, lambda p: p.write_text(text, encoding="utf-8"))


def json_ready(value: Any) -> Any:
    """Plain JSON types; NaN and infinities become None (JSON null)."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return [json_ready(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.str_):
        return str(value)
    return value
