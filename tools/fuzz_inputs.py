"""A fuzz campaign of bad inputs against the CLI: mutated bundled scenarios (the strategies
of tests/fuzz_inputs.py), each validated with ``--dry-run``; the ones that validate are then
simulated (``tmem run`` scenarios, in batches) to look for unflagged garbage: a run that is
neither flagged diverged nor gives a finite DAF in [0.2, 20].

    python tools/fuzz_inputs.py --n 1000 --seed 1            # validation and simulation
    python tools/fuzz_inputs.py --n 1000 --no-simulate       # validation only

Prints the counts: tried / clean exit 2 / exit 0 / traceback / message without a key of the
input / wrote under --out / unflagged garbage, and lists each bad case.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from hypothesis import HealthCheck, given, settings  # noqa: E402

from fuzz_inputs import check_exit, scenario_inputs  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="inputs to try")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-simulate", action="store_true", help="validation only")
    args = ap.parse_args()

    cases: list[tuple[str, str, bytes, dict]] = []

    @settings(max_examples=args.n, deadline=None, database=None, phases=["generate"],
              suppress_health_check=list(HealthCheck))
    @given(scenario_inputs())
    def collect(case):
        name, what, body = case
        with tempfile.TemporaryDirectory() as tmp:
            cases.append((name, what, body, check_exit(name, body, Path(tmp))))

    import random

    random.seed(args.seed)
    t0 = time.perf_counter()
    collect()
    counts = dict(tried=len(cases), exit2=0, exit0=0, other=0, traceback=0, no_key=0,
                  written=0, garbage=0, simulated=0)
    bad: list[str] = []
    valid_runs = []
    for name, what, body, r in cases:
        if r["traceback"]:
            counts["traceback"] += 1
            bad.append(f"traceback  {name}: {what}: {r['exception']}")
        elif r["exit"] == 2:
            counts["exit2"] += 1
        elif r["exit"] == 0:
            counts["exit0"] += 1
            if not name.startswith("montecarlo"):
                valid_runs.append((name, what, body))
        else:
            counts["other"] += 1
            bad.append(f"exit {r['exit']}     {name}: {what}: {r['message']}")
        if r["exit"] == 2 and not r["key_ok"]:
            counts["no_key"] += 1
            bad.append(f"no key     {name}: {what}: {r['message']}")
        if r["written"]:
            counts["written"] += 1
            bad.append(f"written    {name}: {what}")
    if valid_runs and not args.no_simulate:
        counts["simulated"], garbage = _simulate(valid_runs)
        counts["garbage"] = len(garbage)
        bad += garbage
    wall = time.perf_counter() - t0
    print(f"tried {counts['tried']}: clean exit 2 {counts['exit2']}, exit 0 {counts['exit0']} "
          f"(simulated {counts['simulated']}), other exit {counts['other']}, traceback "
          f"{counts['traceback']}, message without a key of the input {counts['no_key']}, "
          f"wrote under --out {counts['written']}, unflagged garbage {counts['garbage']} "
          f"({wall:.0f} s)")
    for line in bad:
        print("  " + line)
    return 1 if bad else 0


def _simulate(runs) -> tuple[int, list[str]]:
    """Simulate the runs that validated (one batch per structure); list the unflagged
    garbage."""
    from tmem.scenario import load_scenario
    from tmem.simulate import run_batch

    scs, labels = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (name, what, body) in enumerate(runs):
            path = Path(tmp) / f"{k}_{name}"
            path.write_bytes(body)
            scs.append(load_scenario(path)[0])
            labels.append(f"{name}: {what}")
    results = run_batch(scs, record=False)
    garbage = []
    for label, r in zip(labels, results):
        if r.diverged:
            continue
        daf = float(max(r.daf))
        if not (math.isfinite(daf) and 0.2 <= daf <= 20.0 and math.isfinite(r.max_rail_deflection)):
            garbage.append(f"garbage    {label}: DAF {daf:g}, not flagged")
    return len(results), garbage


if __name__ == "__main__":
    raise SystemExit(main())
