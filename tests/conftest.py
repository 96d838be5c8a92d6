"""Shared test set-up: keep Taichi's banner quiet and locate the bundled scenarios."""

import os

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def scenarios_dir() -> Path:
    """The repository's scenarios/ directory."""
    return REPO_ROOT / "scenarios"
