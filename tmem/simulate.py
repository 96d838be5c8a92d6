"""One entry point: ``run_batch(scenarios)`` simulates many instances in Taichi batches.

Instances are grouped by structure (mesh, rail section, vehicle layout); each group is one
batch whose instances differ in speed, voids and parameters. Results do not depend on how
instances are grouped or on the thread count: no arithmetic mixes instances.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from .engine.batch import n_recorded_rows, run_group, structure_key, timing
from .instance import Instance, build_instance
from .model import Scenario
from .results import RunResult

__all__ = ["run", "run_batch", "run_instances", "n_recorded", "timing"]


def run(scenario: Scenario, frame_every: int = 0) -> RunResult:
    """Simulate one instance (a batch of one); ``frame_every=k > 0`` also keeps snapshots of
    the whole segment at every k-th recorded row (``RunResult.frames``)."""
    return run_batch([scenario], frame_every=frame_every)[0]


def run_batch(scenarios: Sequence[Scenario], progress: Callable[[int, int], None] | None = None,
              chunk_steps: int = 4096, batch_size: int | None = None,
              record: bool = True, frame_every: int = 0,
              final_state: bool = False) -> list[RunResult]:
    """Simulate every scenario; returns results in input order.

    progress(done, total) is called between kernel chunks with instance-steps done/total.
    ``batch_size`` caps the instances per kernel batch (default: all of a group at once).
    ``record=False`` keeps only the passage statistics (no series): what ensembles need.
    ``frame_every=k > 0`` keeps snapshots of the whole segment (rail, sleepers, ballast) at
    every k-th recorded row (``RunResult.frames``). ``final_state`` keeps the rail's DOFs
    after the last step (``RunResult.final_rail_deflection``).
    """
    return run_instances([build_instance(sc) for sc in scenarios], progress, chunk_steps,
                         batch_size, record, frame_every, final_state)


def run_instances(insts: Sequence[Instance], progress: Callable[[int, int], None] | None = None,
                  chunk_steps: int = 4096, batch_size: int | None = None,
                  record: bool = True, frame_every: int = 0,
                  final_state: bool = False) -> list[RunResult]:
    """:func:`run_batch` of instances already discretised (``tmem.instance.build_instance``)."""
    groups: dict = {}
    for k, inst in enumerate(insts):
        groups.setdefault(structure_key(inst), []).append(k)
    total = sum(i.n_total for i in insts)
    done = [0]
    out: list[RunResult | None] = [None] * len(insts)
    for idx in groups.values():
        bs = batch_size or len(idx)
        for c in range(0, len(idx), bs):
            # lane-mates advance together until the longest is done: put instances of similar
            # length side by side (results do not depend on lanes or order)
            part = sorted(idx[c : c + bs], key=lambda k: insts[k].n_total)
            res = run_group([insts[k] for k in part], progress, chunk_steps, done, total,
                            record, frame_every if record else 0, final_state)
            for k, r in zip(part, res):
                out[k] = r
    return out  # type: ignore[return-value]


def n_recorded(scenario: Scenario) -> int:
    """Rows of the recorded series of a run of ``scenario`` (``RunResult.t``)."""
    return n_recorded_rows(build_instance(scenario))
