"""Property-based bad input: a bundled scenario with one mutation (tests/fuzz_inputs.py)
either validates (exit 0) or is refused cleanly (exit 2): never a traceback, the message
names a key the input has, and nothing is written under --out. Validation only (--dry-run),
so the CI profile runs in well under a minute; tools/fuzz_inputs.py runs a long campaign.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings

from fuzz_inputs import check_exit, scenario_inputs

settings.register_profile("ci", max_examples=150, deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=2000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("TMEM_HYPOTHESIS_PROFILE", "ci"))


@given(scenario_inputs())
def test_mutated_scenario_exits_0_or_2_cleanly(case):
    """Any mutated scenario: exit 0 or 2, no traceback, an exit-2 message names a key of the
    input, and --out stays empty."""
    name, what, body = case
    with tempfile.TemporaryDirectory() as tmp:
        r = check_exit(name, body, Path(tmp))
    assert not r["traceback"], (what, r["exception"])
    assert r["exit"] in (0, 2), (what, r)
    assert r["key_ok"], (what, r["message"])
    assert not r["written"], (what, r)
