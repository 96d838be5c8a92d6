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


# The longest test files (measured: tens of seconds to minutes each) go first, so that the
# two worker processes (pytest-xdist, --dist loadfile) finish at about the same time.
LONGEST_FIRST = ("test_reference.py", "test_convergence.py", "test_absorbing_ends.py",
                 "test_sheng.py", "test_montecarlo.py", "test_dask.py", "test_determinism.py",
                 "test_api.py", "test_recording.py", "test_paper.py")


def pytest_collection_modifyitems(session, config, items):
    """Order the test files longest first (a stable sort: tests keep their order in a file)."""
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
