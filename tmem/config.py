"""The one TOML layer: files and ``--set`` overrides -> dicts with provenance.

Both the scenario (``tmem.scenario``) and the Monte Carlo spec (``tmem.ensemble``) read
their files through here:

* :func:`read_toml` reads a file (a :class:`ScenarioError` with the line for a file that is
  missing, not UTF-8 or not TOML);
* :func:`apply_override` applies one ``--set dotted.key=value`` (the value read as TOML,
  else as a bare word);
* :func:`file_failer` gives the ``fail(key, message)`` that every check raises through: it
  names the key, and the file and line where the key was written, or ``--set`` when an
  override wrote it;
* :class:`Table` reads one table with typed getters, unknown-key checks with "did you mean"
  suggestions, and the resolved values (defaults filled) that outputs record.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["ScenarioError", "OVERRIDE_SOURCE", "REQUIRED", "Table", "read_toml",
           "apply_override", "file_failer", "covers", "key_lines", "find_line", "suggest",
           "positive", "non_negative", "unit_interval", "type_name"]

OVERRIDE_SOURCE = "--set"
REQUIRED = object()


class ScenarioError(Exception):
    """An invalid scenario. ``key`` is dotted (``track.rail.EI_Nm2``, ``voids[1].sleeper``),
    ``file`` the scenario path (or ``"--set"`` for a command-line override) and ``line`` the
    1-based line in that file, when it could be found."""

    def __init__(self, key: str, message: str, file: str = "<dict>", line: int | None = None):
        super().__init__(message)
        self.key = key
        self.message = message
        self.file = file
        self.line = line

    def __str__(self) -> str:
        where = self.file if self.line is None else f"{self.file}:{self.line}"
        return f"{where}: {self.key}: {self.message}"


# ---------------------------------------------------------------------------------------
# Checks on single values


def positive(v: float) -> str | None:
    return None if v > 0 else f"must be > 0, got {v:g}"


def non_negative(v: float) -> str | None:
    return None if v >= 0 else f"must be >= 0, got {v:g}"


def unit_interval(v: float) -> str | None:
    return None if 0.0 <= v <= 1.0 else f"must be in [0, 1], got {v:g}"


def any_value(v: float) -> str | None:
    return None


def type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, str):
        return "string"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "float"
    if isinstance(value, dict):
        return "table"
    if isinstance(value, list):
        return "array"
    return type(value).__name__


class Table:
    """Reads one TOML table: :meth:`known` rejects unknown keys, typed getters check and
    record each value (``resolved``, defaults included), :meth:`finish` rejects the keys
    that the chosen kind does not use. Every error is ``fail(dotted key, message)``, which
    knows the file, the line and the overrides (:func:`file_failer`). Subclasses add range
    checks of the values a file gives (:meth:`range_problem`)."""

    def range_problem(self, key: str, value: float) -> str | None:
        """A message when ``value`` given for ``key`` is out of its plausible range."""
        return None

    def __init__(self, data: Any, path: str, fail: Callable[[str, str], ScenarioError]):
        self.path = path
        self.fail = fail
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise fail(path, f"expected a table, got {type_name(data)}")
        self.data = data
        self.read: set[str] = set()
        self.resolved: dict[str, Any] = {}

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def _get(self, name: str, default: Any) -> Any:
        self.read.add(name)
        if name in self.data:
            return self.data[name]
        if default is REQUIRED:
            raise self.fail(self.key(name), "required key is missing")
        return default

    def number(self, name: str, default: Any = REQUIRED, check=None,
               range_key: str | None = None) -> float:
        value = self._get(name, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(self.key(name), f"expected a number, got {type_name(value)} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(self.key(name), f"must be finite, got {value}")
        problem = (check or positive)(value)
        if problem:
            raise self.fail(self.key(name), problem)
        if name in self.data:  # derived defaults are checked through the keys they come from
            problem = self.range_problem(range_key or self.key(name), value)
            if problem:
                raise self.fail(self.key(name), problem)
        self.resolved[name] = value
        return value

    def integer(self, name: str, default: Any = REQUIRED, minimum: int | None = None) -> int:
        value = self._get(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(self.key(name), f"expected an integer, got {type_name(value)} {value!r}")
        if minimum is not None and value < minimum:
            raise self.fail(self.key(name), f"must be >= {minimum}, got {value}")
        problem = self.range_problem(self.key(name), value)
        if problem:
            raise self.fail(self.key(name), problem)
        self.resolved[name] = value
        return value

    def boolean(self, name: str, default: Any = REQUIRED) -> bool:
        value = self._get(name, default)
        if not isinstance(value, bool):
            raise self.fail(self.key(name), f"expected a boolean (true/false), got {type_name(value)} {value!r}")
        self.resolved[name] = value
        return value

    def string(self, name: str, default: Any = REQUIRED) -> str:
        value = self._get(name, default)
        if not isinstance(value, str):
            raise self.fail(self.key(name), f"expected a string, got {type_name(value)} {value!r}")
        self.resolved[name] = value
        return value

    def choice(self, name: str, options: Sequence[str], default: Any = REQUIRED) -> str:
        value = self.string(name, default)
        if value not in options:
            listed = ", ".join(f'"{o}"' for o in options)
            raise self.fail(self.key(name), f'must be one of {listed}, got "{value}"' + suggest(value, options))
        return value

    def known(self, all_keys: Sequence[str]) -> None:
        """Fail on the first unknown key (before reading, so that a misspelt key is
        reported as such rather than as its correct spelling missing)."""
        for name in self.data:
            if name not in all_keys:
                raise self.fail(self.key(name), "unknown key" + suggest(name, all_keys, self.path))

    def finish(self, unused_by: str) -> None:
        """Fail on the first key (in file order) that was not read: after :meth:`known`, a
        key of the schema that the chosen kind does not use (``unused_by`` names the kind)."""
        for name in self.data:
            if name not in self.read:
                raise self.fail(self.key(name), f"not used by {unused_by}")


def suggest(name: str, options: Sequence[str], path: str = "") -> str:
    match = difflib.get_close_matches(name, list(options), n=1, cutoff=0.6)
    if not match:
        return ""
    full = f"{path}.{match[0]}" if path else match[0]
    return f" (did you mean {full}?)"


# ---------------------------------------------------------------------------------------
# Files


def read_toml(path: str | Path) -> tuple[dict, str]:
    """(data, text) of a TOML file; ScenarioError for a file that cannot be read (missing,
    binary, not UTF-8) or is not TOML (with the line)."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or exc
        raise ScenarioError("<file>", f"cannot read scenario file: {reason}", source) from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"line (\d+)", str(exc))
        raise ScenarioError("<toml>", f"invalid TOML: {exc}", source,
                            int(match.group(1)) if match else None) from None


def file_failer(data: dict, source: str, text: str = "", overrides: Sequence[str] = ()
                ) -> tuple[Callable[[str, str], ScenarioError], list[str]]:
    """Apply ``overrides`` to ``data`` in place and return (``fail``, the keys the overrides
    wrote): ``fail(key, message)`` is the ScenarioError for ``key``, located in ``source``
    at the line of ``text`` where the key (or its table) is written, or at ``--set``."""
    overridden = [apply_override(data, item) for item in overrides]
    lines = key_lines(text)

    def fail(key: str, message: str) -> ScenarioError:
        if any(covers(o, key) for o in overridden):
            return ScenarioError(key, message, OVERRIDE_SOURCE, None)
        return ScenarioError(key, message, source, find_line(lines, key))

    fail.overridden = overridden  # type: ignore[attr-defined]  (keys the user set by --set)
    return fail, overridden


# ---------------------------------------------------------------------------------------
# Overrides

_PART = re.compile(r"^([A-Za-z0-9_\-]+)(?:\[(\d+)\])?$")


def split_key(key: str) -> list[tuple[str, int | None]]:
    parts = []
    for part in key.split("."):
        m = _PART.match(part.strip())
        if not m:
            raise ScenarioError(key, "malformed key (expected dotted.key or voids[k].key)", OVERRIDE_SOURCE)
        parts.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return parts


_BARE_WORD = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\- ]*$")


def parse_value(text: str, key: str = "") -> Any:
    """A ``--set`` value as TOML; unquoted words (``kind=ten_dof``, ``name=my run``) are a
    string. Anything else that is not valid TOML (``name="abc``, ``x=[1,``) is refused."""
    try:
        return tomllib.loads("v = " + text)["v"]
    except tomllib.TOMLDecodeError as exc:
        if _BARE_WORD.match(text) and text.lower() not in ("nan", "inf", "true", "false"):
            return text
        reason = str(exc).split(" (at ")[0]
        raise ScenarioError(key or text, f"malformed value {text!r}: not a TOML value ({reason}); "
                            'quote strings with spaces or symbols, e.g. name="my case"',
                            OVERRIDE_SOURCE) from None


def apply_override(data: dict, item: str) -> str:
    """Set ``data[dotted.key] = value`` in place; return the dotted key that now holds
    override data (the outermost table the override had to create, else the key itself)."""
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(item, 'expected --set dotted.key=value (e.g. "speed_kmh=300")', OVERRIDE_SOURCE)
    parts = split_key(key)
    value = parse_value(raw.strip(), key)

    node: Any = data
    walked: list[str] = []
    created: str | None = None
    for i, (name, index) in enumerate(parts):
        last = i == len(parts) - 1
        walked.append(name)
        if not isinstance(node, dict):
            raise ScenarioError(".".join(walked[:-1]), "is not a table: cannot set a key inside it", OVERRIDE_SOURCE)
        if index is None:
            if last:
                node[name] = value
            else:
                if name not in node:
                    node[name] = {}
                    created = created or ".".join(walked)
                node = node[name]
            continue
        array = node.get(name)
        label = f"{name}[{index}]"
        walked[-1] = label
        if not isinstance(array, list) or index >= len(array):
            have = len(array) if isinstance(array, list) else 0
            raise ScenarioError(".".join(walked), f"no such entry ({name} has {have})", OVERRIDE_SOURCE)
        if last:
            array[index] = value
        else:
            node = array[index]

    # The speed is given in exactly one unit: overriding one replaces the other.
    if key == "speed_kmh":
        data.pop("speed_mps", None)
    elif key == "speed_mps":
        data.pop("speed_kmh", None)
    return created or ".".join(walked)


def covers(override: str, key: str) -> bool:
    """Whether an error on ``key`` stems from the overridden ``override`` key."""
    return key == override or key.startswith(override + ".") or key.startswith(override + "[")


# ---------------------------------------------------------------------------------------
# Line numbers (best effort: table headers and key names; no multi-line values)

_ARRAY_HEADER = re.compile(r"^\s*\[\[\s*([^\]]+?)\s*\]\]")
_HEADER = re.compile(r"^\s*\[\s*([^\]\[]+?)\s*\]")
_ASSIGN = re.compile(r"^\s*([A-Za-z0-9_\-.\"' ]+?)\s*=")


def _clean(dotted: str) -> str:
    return ".".join(p.strip().strip("\"'") for p in dotted.split("."))


def key_lines(text: str) -> dict[str, int]:
    lines: dict[str, int] = {}
    table = ""
    array_counts: dict[str, int] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if m := _ARRAY_HEADER.match(line):
            name = _clean(m.group(1))
            k = array_counts.get(name, 0)
            array_counts[name] = k + 1
            table = f"{name}[{k}]"
            lines.setdefault(name, number)
        elif m := _HEADER.match(line):
            table = _clean(m.group(1))
        elif m := _ASSIGN.match(line):
            key = _clean(m.group(1))
            key = f"{table}.{key}" if table else key
            lines.setdefault(key, number)
            continue
        else:
            continue
        lines.setdefault(table, number)
    return lines


def find_line(lines: dict[str, int], key: str) -> int | None:
    """The line of ``key``, else of the nearest enclosing table that appears in the file."""
    candidate = key
    while candidate:
        if candidate in lines:
            return lines[candidate]
        if candidate.endswith("]"):
            candidate = candidate[: candidate.rindex("[")]
        elif "." in candidate:
            candidate = candidate.rsplit(".", 1)[0]
        else:
            break
    return None
