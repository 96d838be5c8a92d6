"""The documentation: the site builds without a warning, and its cross-references hold.

* ``mkdocs build --strict`` (mkdocs.yml: docs/*.md and the API reference that mkdocstrings
  generates from the docstrings) succeeds: no broken link, no missing page, no docstring the
  API reference cannot render.
* Code comments, docstrings, scenario notes and pages refer to the model and its readings of
  the source paper as ``docs/model.md, "Section heading"``; every such reference, and every
  link to an anchor of docs/model.md, names a heading that docs/model.md has.
* Nothing in the repository refers to an internal note instead of docs/model.md, and the
  source paper is cited by its title, not by a file name.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "docs" / "model.md"
SEARCHED = ("tmem", "tests", "scenarios", "tools", "docs")
TEXT_SUFFIXES = {".py", ".toml", ".md", ".sh", ".yml", ".yaml", ".js", ".cff", ".txt"}

# Written in pieces so that this file does not contain what it looks for.
DESIGN_NOTE = re.compile(r"\b" + "S" + "PEC" + r"\b")
PAPER_FILE = "hanging-sleepers" + "-mem-paper"
# docs/model.md, "Heading" -- the quoted heading may wrap onto the next comment line
REFERENCE = re.compile(r'docs/model\.md,\s*"([^"]+)"')
ANCHOR_LINK = re.compile(r"\((?:docs/)?model\.md#([^)\s]+)\)")
SELF_LINK = re.compile(r"\]\(#([^)\s]+)\)")


def _files() -> list[Path]:
    files = [ROOT / "README.md", ROOT / "mkdocs.yml", ROOT / "CITATION.cff"]
    for top in SEARCHED:
        files += [p for p in sorted((ROOT / top).rglob("*"))
                  if p.is_file() and p.suffix in TEXT_SUFFIXES and "__pycache__" not in p.parts]
    return [p for p in files if p.exists()]


def _headings() -> list[str]:
    text = MODEL.read_text(encoding="utf-8")
    text = re.sub(r"```.*?```", "", text, flags=re.S)  # no headings inside code blocks
    return [m.group(1).strip() for m in re.finditer(r"^#{1,6}\s+(.+?)\s*#*\s*$", text, flags=re.M)]


def _slug(heading: str) -> str:
    """The anchor Python-Markdown's toc extension gives a heading (its default slugify)."""
    value = unicodedata.normalize("NFKD", heading).encode("ascii", "ignore").decode("ascii")
    value = re.sub(r"[^\w\s-]", "", value).strip().lower()
    return re.sub(r"[-\s]+", "-", value)


def _normalise(name: str) -> str:
    """A heading quoted across lines: drop the line break, the comment marker and indent."""
    return re.sub(r"\s*\n\s*(?:#\s*)?", " ", name).strip()


def test_mkdocs_build_strict(tmp_path):
    """The site builds with --strict: any warning (a broken link or anchor target, a page
    missing from the nav, a docstring mkdocstrings cannot render) fails the build."""
    pytest.importorskip("mkdocs", reason="mkdocs is not installed (pip install '.[docs]')")
    site = tmp_path / "site"
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
         str(ROOT / "mkdocs.yml"), "--site-dir", str(site)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for page in ("index.html", "model/index.html", "api/index.html"):
        assert (site / page).is_file(), page
    api = (site / "api" / "index.html").read_text(encoding="utf-8")
    for name in ("load_scenario", "run_batch", "RunResult", "quantile_ci", "Scenario"):
        assert name in api, f"API reference lacks {name}"


def test_model_md_has_every_referenced_section():
    """Every ``docs/model.md, "..."`` reference and every link to docs/model.md#anchor in the
    repository names a heading of docs/model.md."""
    headings = _headings()
    slugs = {_slug(h) for h in headings}
    missing, n_refs = [], 0
    for path in _files():
        if path == Path(__file__).resolve():  # its docstrings show the pattern, not references
            continue
        text = path.read_text(encoding="utf-8", errors="replace")
        rel = path.relative_to(ROOT)
        for m in REFERENCE.finditer(text):
            n_refs += 1
            name = _normalise(m.group(1))
            if name not in headings:
                line = text.count("\n", 0, m.start()) + 1
                missing.append(f'{rel}:{line}: docs/model.md, "{name}"')
        links = list(ANCHOR_LINK.finditer(text))
        if path == MODEL:
            links += list(SELF_LINK.finditer(text))
        for m in links:
            if m.group(1) not in slugs:
                line = text.count("\n", 0, m.start()) + 1
                missing.append(f"{rel}:{line}: model.md#{m.group(1)}")
    assert not missing, "no such section in docs/model.md:\n" + "\n".join(missing)
    assert n_refs >= 30, f"only {n_refs} references found: is the pattern still right?"


def test_model_md_headings_are_unique():
    """A reference by heading (and an anchor) must name one section only."""
    headings = _headings()
    dupes = sorted({h for h in headings if headings.count(h) > 1})
    assert not dupes, f"repeated headings in docs/model.md: {dupes}"


def test_no_reference_to_a_design_note_or_a_paper_file():
    """Cross-references point at docs/model.md, and the paper is cited by its title."""
    hits = []
    for path in _files():
        if path == Path(__file__).resolve():
            continue
        for k, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if DESIGN_NOTE.search(line) or PAPER_FILE in line:
                hits.append(f"{path.relative_to(ROOT)}:{k}: {line.strip()}")
    assert not hits, "\n".join(hits)
