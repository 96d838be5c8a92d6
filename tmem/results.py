"""What a simulation returns: recorded series and passage statistics of one instance."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import Scenario


@dataclass
class RunResult:
    """Result of one instance.

    Series are recorded every ``numerics.record_every`` steps over the passage (after run-in).

    t : ndarray, shape (n_rec,) [s], time since the start of the run
    position : ndarray, shape (n_rec,) [m], x of the front wheel along the fixed track
    contact_force : ndarray, shape (n_rec, n_wheels) [N]
    rail_deflection : ndarray, shape (n_rec, n_wheels) [m], rail under each wheel
    wheel_displacement : ndarray, shape (n_rec, n_wheels) [m]
    void_sleeper_displacement : ndarray, shape (n_rec, n_voids) [m]; NaN while that
        sleeper is outside the truncated segment
    static_wheel_load : ndarray, shape (n_wheels,) [N], contact force in static equilibrium
    max_contact_force, min_contact_force : ndarray, shape (n_wheels,) [N], over every step
        of the passage (not only the recorded ones)
    max_rail_deflection : float [m], under any wheel during the passage
    max_void_sleeper_displacement : float [m] (NaN without voids)
    diverged : bool, the solution blew up (NaN or runaway); statistics are then meaningless
    """

    scenario: Scenario
    t: np.ndarray
    position: np.ndarray
    contact_force: np.ndarray
    rail_deflection: np.ndarray
    wheel_displacement: np.ndarray
    void_sleeper_displacement: np.ndarray
    static_wheel_load: np.ndarray
    max_contact_force: np.ndarray
    min_contact_force: np.ndarray
    max_rail_deflection: float
    max_void_sleeper_displacement: float
    diverged: bool
    dt: float
    n_steps: int
    wall_time_s: float

    @property
    def daf(self) -> np.ndarray:
        """Dynamic amplification factor per wheel: max contact force / static wheel load."""
        return self.max_contact_force / self.static_wheel_load
