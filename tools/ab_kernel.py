"""A/B of the kernel's speed between two checkouts of tmem, measured side by side.

On a shared machine, one command run twice in a row moves by 20 % or more. Two processes
that run at the same time, one thread each, see the same machine, so their ratio holds to
about 1-2 %. Each round starts both checkouts at once (after each compiled its kernels and
ran a warm-up batch), each simulating the same ``--samples`` samples of the default Monte
Carlo (full passages, statistics only, one batch) again and again for ``--window`` seconds.
Printed: each checkout's median instance-steps per second over the batches it finished in
the window, and their ratio, per round and the median; and whether the two checkouts'
largest contact forces agree bitwise.

    python tools/ab_kernel.py CHECKOUT_A CHECKOUT_B [--samples 32] [--rounds 2] [--window 20]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = r"""
import json, os, sys, time
from pathlib import Path
import numpy as np
from tmem import simulate
from tmem.ensemble import draw_sample, load_montecarlo, sample_scenario
root, n, sync = Path(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3])
base, spec, _ = load_montecarlo(root / "scenarios" / "montecarlo_default.toml")
scs = [sample_scenario(base, draw_sample(spec, i)) for i in range(n)]
simulate.run_batch(scs, record=False)  # compile (or load) this batch shape, warm caches
(sync / f"ready_{os.getpid()}").touch()
while not (sync / "go").exists():
    time.sleep(0.01)
rates = []
while True:  # runs that end before the stop flag count: the other checkout ran meanwhile
    res = simulate.run_batch(scs, record=False)
    if (sync / "stop").exists():
        break
    rates.append(simulate.timing["instance_steps"] / simulate.timing["kernel_s"])
peaks = [float(r.max_contact_force.max()) for r in res]
print(json.dumps(dict(rate=float(np.median(rates)) if rates else float("nan"), runs=len(rates),
                      peaks=peaks)))
"""


def one_round(roots: list[Path], samples: int, window: float) -> list[dict]:
    """Both checkouts at once, one thread each, running batches for ``window`` seconds; the
    median rate of the batches each finished in the window, in the order of ``roots``."""
    with tempfile.TemporaryDirectory() as tmp:
        sync = Path(tmp)
        procs = []
        for root in roots:
            env = dict(os.environ, PYTHONPATH=str(root), TMEM_THREADS="1",
                       ENABLE_TAICHI_HEADER_PRINT="False",
                       TMEM_TAICHI_CACHE=str(Path(tempfile.gettempdir())
                                             / f"tmem_ab_cache_{root.resolve().name}"))
            procs.append(subprocess.Popen(
                [sys.executable, "-c", CHILD, str(root), str(samples), str(sync)], env=env,
                cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        while len(list(sync.glob("ready_*"))) < len(roots):
            if any(p.poll() not in (None, 0) for p in procs):
                break
            time.sleep(0.05)
        (sync / "go").touch()
        time.sleep(window)
        (sync / "stop").touch()
        out = []
        for p in procs:
            stdout, stderr = p.communicate()
            if p.returncode != 0:
                raise RuntimeError(stderr[-2000:])
            out.append(json.loads(stdout.strip().splitlines()[-1]))
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path, help="checkout A (the baseline)")
    ap.add_argument("b", type=Path, help="checkout B")
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--window", type=float, default=20.0, metavar="S",
                    help="seconds that both run batches in a round")
    args = ap.parse_args()
    ratios = []
    same = True
    args.a, args.b = args.a.resolve(), args.b.resolve()
    for k in range(args.rounds):
        # alternate who starts first: neither gets the head start every time
        roots = [args.a, args.b] if k % 2 == 0 else [args.b, args.a]
        res = dict(zip(map(str, roots), one_round(roots, args.samples, args.window)))
        ra, rb = res[str(args.a)], res[str(args.b)]
        same = same and ra["peaks"] == rb["peaks"]
        ratios.append(rb["rate"] / ra["rate"])
        print(f"round {k + 1}: A {ra['rate']:.0f} ({ra['runs']} batches)  B {rb['rate']:.0f} "
              f"({rb['runs']}) instance-steps/s per thread, B / A {ratios[-1]:.3f}", flush=True)
    print(f"median B / A {statistics.median(ratios):.3f} over {args.rounds} rounds; largest "
          f"contact forces {'bitwise the same' if same else 'differ'}")


if __name__ == "__main__":
    main()
