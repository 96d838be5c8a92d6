"""Generated bad inputs for the CLI (Hypothesis strategies), shared by
tests/test_fuzz_inputs.py (a short CI profile) and tools/fuzz_inputs.py (a long campaign).

An input is the text of a scenario file: a bundled scenario with one mutation: a numeric
key set to NaN, inf, 0, a negative, huge or tiny number, a string, a boolean or an array; a
key removed; an unknown key added; the text cut short or given a stray character; or raw
bytes. ``check_exit`` runs ``tmem run`` / ``tmem montecarlo --dry-run`` on it and returns
what happened.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

from hypothesis import strategies as st
from typer.testing import CliRunner

from tmem.cli import app

REPO_ROOT = Path(__file__).resolve().parent.parent
BASES = {name: (REPO_ROOT / "scenarios" / name).read_text() for name in (
    "paper_4_2_case1.toml", "paper_4_2_case4.toml", "sheng_4_1.toml", "winkler.toml",
    "montecarlo_default.toml")}

BAD_NUMBERS = ["nan", "inf", "-inf", "0", "0.0", "-1", "-1e300", "1e300", "1e-300", "5e-324",
               "1.7976931348623157e308", "-0.0", "1e12", "1e-12", "3"]
BAD_OTHER = ['"abc"', "true", "[1, 2]", "{ a = 1 }", '""', "1979-05-27"]
_ASSIGN = re.compile(r"^(\s*)([A-Za-z0-9_]+)(\s*=\s*)(.+?)(\s*#.*)?$")


def _numeric_lines(text: str) -> list[int]:
    lines = text.splitlines()
    out = []
    for k, line in enumerate(lines):
        m = _ASSIGN.match(line)
        if m and re.match(r"^[-+0-9.eE_]+$", m.group(4).strip()):
            out.append(k)
    return out


def _set_value(text: str, k: int, value: str) -> str:
    lines = text.splitlines()
    m = _ASSIGN.match(lines[k])
    lines[k] = f"{m.group(1)}{m.group(2)}{m.group(3)}{value}"
    return "\n".join(lines) + "\n"


def _drop_line(text: str, k: int) -> str:
    lines = text.splitlines()
    del lines[k]
    return "\n".join(lines) + "\n"


@st.composite
def scenario_inputs(draw) -> tuple[str, str, bytes]:
    """(base name, what was done, file bytes)."""
    name = draw(st.sampled_from(sorted(BASES)))
    text = BASES[name]
    kind = draw(st.sampled_from(["number", "number", "number", "other", "drop", "unknown",
                                 "truncate", "garble", "binary"]))
    numeric = _numeric_lines(text)
    lines = text.splitlines()
    if kind in ("number", "other"):
        k = draw(st.sampled_from(numeric))
        value = draw(st.sampled_from(BAD_NUMBERS if kind == "number" else BAD_OTHER))
        if kind == "number" and draw(st.booleans()):
            value = repr(draw(st.floats(allow_nan=True, allow_infinity=True)))
            value = {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(value, value)
        return name, f"{lines[k].split('=')[0].strip()} = {value}", _set_value(text, k, value).encode()
    if kind == "drop":
        k = draw(st.sampled_from([i for i, line in enumerate(lines) if _ASSIGN.match(line)]))
        return name, f"drop {lines[k].split('=')[0].strip()}", _drop_line(text, k).encode()
    if kind == "unknown":
        k = draw(st.sampled_from(numeric))
        lines.insert(k + 1, "stiffnes_N_m = 1.0")
        return name, "unknown key", ("\n".join(lines) + "\n").encode()
    if kind == "truncate":
        cut = draw(st.integers(0, len(text)))
        return name, f"cut at {cut}", text[:cut].encode()
    if kind == "garble":
        at = draw(st.integers(0, len(text)))
        ch = draw(st.sampled_from(list("[]{}=\"'#\\\n,.")))
        return name, f"insert {ch!r} at {at}", (text[:at] + ch + text[at:]).encode()
    data = draw(st.binary(min_size=1, max_size=200))
    return name, "binary", data


def _keys_of(data: dict, prefix: str = "") -> set[str]:
    keys = set()
    for k, v in data.items():
        full = f"{prefix}.{k}" if prefix else k
        keys.add(full)
        if isinstance(v, dict):
            keys |= _keys_of(v, full)
        elif isinstance(v, list):
            for i, item in enumerate(v):
                if isinstance(item, dict):
                    keys.add(f"{full}[{i}]")
                    keys |= _keys_of(item, f"{full}[{i}]")
    return keys


_ERROR = re.compile(r"^error: (?P<where>[^:]+(?::\d+)?): (?P<key>[^:\s]+): ", re.M)
_PSEUDO_KEYS = {"<file>", "<toml>"}


def check_exit(name: str, body: bytes, tmp: Path) -> dict:
    """Validate ``body`` as the scenario file (``--dry-run``: no simulation) and return
    ``{"exit": code, "traceback": bool, "key_ok": bool, "written": bool, "message": str}``.
    key_ok: an exit-2 message names a key that the input has (or that a required key is
    missing, or the file's own problem: <file>, <toml>)."""
    path = tmp / name
    path.write_bytes(body)
    out = tmp / "out"
    runner = CliRunner()
    if name.startswith("montecarlo"):
        args = ["montecarlo", str(path), "--out", str(out), "--dry-run", "--samples", "4"]
    else:
        args = ["run", str(path), "--out", str(out), "--dry-run"]
    result = runner.invoke(app, args, prog_name="tmem")
    traceback = result.exception is not None and not isinstance(result.exception, SystemExit)
    message = result.stderr
    key_ok = True
    if result.exit_code == 2:
        m = _ERROR.search(message)
        key_ok = False
        if m:
            key = m.group("key")
            try:
                given = _keys_of(tomllib.loads(body.decode("utf-8")))
            except (UnicodeDecodeError, tomllib.TOMLDecodeError):
                given = set()
            key_ok = (key in _PSEUDO_KEYS or key in given or "missing" in message
                      or key.rsplit(".", 1)[0] in given)
    written = out.exists() and any(out.iterdir())
    return dict(exit=result.exit_code, traceback=traceback, key_ok=key_ok, written=written,
                message=message.strip().splitlines()[-1] if message.strip() else "",
                exception=repr(result.exception) if traceback else "")


def is_finite_number(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)
