"""What a run needs, estimated from the scenario before anything is allocated: time steps
and memory (the engine's recorded series, the series handed to the outputs, the dense static
start). Scenario validation refuses a run beyond :data:`MAX_STEPS` or beyond the memory of
the machine, naming what it would need (exit code 2) instead of failing hours later.
"""

from __future__ import annotations

import math
import os

from .model import Scenario

__all__ = ["MAX_STEPS", "Needs", "estimate", "available_memory", "check_budget"]

MAX_STEPS = 10**9  # [steps] per instance: about a day of one core
MEMORY_SHARE = 0.8  # of the machine's physical memory a run may plan to use


class Needs:
    """Steps and bytes of one recorded run (``tmem run``)."""

    def __init__(self, steps: int, rows: int, channels: int, dofs: int, memory_bytes: float):
        self.steps, self.rows, self.channels, self.dofs = steps, rows, channels, dofs
        self.memory_bytes = memory_bytes


def _pow2(n: float) -> float:
    return 2.0 ** math.ceil(math.log2(max(n, 1.0)))


def estimate(sc: Scenario) -> Needs:
    """Steps and memory of a recorded run of ``sc``, as tmem.simulate would allocate them."""
    from .engine.batch import REC_RING
    from .engine.layout import LANES, n_channels
    from .vehicle import vehicle_system

    num = sc.numerics
    veh = vehicle_system(sc.vehicle)
    steps = (num.run_in + num.passage) / sc.step_length  # unrounded: may be huge
    if sc.coarse_run_in:  # fewer steps: the coarse part's distance at its longer step
        steps += sc.coarse_steps - sc.coarse_length / sc.step_length
    rows = sc.passage_steps / num.record_every + 1.0
    nw, nq = veh.n_wheels, veh.n_upper
    nv = _pow2(max(len(sc.voids), 8))
    channels = n_channels(nw, nv, nq)
    wheelbase = float(max(veh.wheel_offsets, default=0.0))
    layers = 2.0 * num.absorbing_length if num.absorbing_rate > 0 else 0.0
    span = num.length_ahead + num.length_behind + wheelbase + layers  # the mesh [m]
    nodes = span / num.element_length + 1.0
    dofs = 2.0 * nodes
    slots = span / sc.track.sleeper_spacing + 4.0 \
        if sc.track.has_sleepers else 0.0
    lanes = LANES  # a single run fills one lane group
    # the engine's record ring and its copy on the host, and the gathered series
    ring = lanes * REC_RING * channels * 8.0
    engine = 2.0 * ring + lanes * rows * channels * 8.0
    series = 3.0 * rows * channels * 8.0  # RunResult arrays and the Parquet table
    static = 2.0 * (dofs + 2.0 * slots) ** 2 * 8.0  # dense static system and its factor
    return Needs(int(min(steps, 2**62)), int(min(rows, 2**62)), channels, int(dofs),
                 engine + series + static)


def available_memory() -> float:
    """Physical memory of this machine [bytes] (infinite where it cannot be read)."""
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def format_bytes(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n / 1e3:.3g} kB"


def check_budget(sc: Scenario) -> str | None:
    """None if a recorded run of ``sc`` fits, else why not."""
    needs = estimate(sc)
    if needs.steps > MAX_STEPS:
        return (f"the run would need {needs.steps:.3g} time steps ((run_in_m + passage_m) / "
                f"(speed * dt_s)), more than {MAX_STEPS:.0e}: shorten the run or raise dt_s")
    limit = MEMORY_SHARE * available_memory()
    if needs.memory_bytes > limit:
        return (f"the run would need {format_bytes(needs.memory_bytes)} of memory "
                f"({needs.rows:.3g} recorded rows x {needs.channels} channels, "
                f"{needs.dofs} rail DOFs), this machine has {format_bytes(limit / MEMORY_SHARE)}: "
                "raise numerics.record_every or shorten numerics.passage_m")
    return None
