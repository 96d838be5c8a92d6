"""What a simulation returns: recorded series and passage statistics of one instance."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .model import Scenario


@dataclass
class Frames:
    """Snapshots of the whole truncated segment at some recorded rows (``run(...,
    frame_every=k)``: every k-th row), for pictures of the passage.

    rows : ndarray, shape (nf,), indices into the recorded series (``RunResult.t[rows]``)
    node_r : ndarray, shape (n_nodes,) [m], rail nodes in the moving frame, relative to the
        front wheel (negative behind it); the node at r is at x = position + r on the track
    rail_deflection : ndarray, shape (nf, n_nodes) [m]
    sleeper_used : ndarray, shape (nf, n_slots), bool: the slot holds a sleeper of the
        segment (the used slots of a frame come first, rear to front)
    sleeper_index : ndarray, shape (nf, n_slots), int, the sleepers in the segment (track
        index, x = index * sleeper spacing; negative behind the reference sleeper); 0 where
        unused (look at ``sleeper_used``)
    sleeper_displacement, ballast_displacement : ndarray, shape (nf, n_slots) [m], NaN
        for unused slots (ballast: NaN on tracks without ballast masses)
    """

    rows: np.ndarray
    node_r: np.ndarray
    rail_deflection: np.ndarray
    sleeper_used: np.ndarray
    sleeper_index: np.ndarray
    sleeper_displacement: np.ndarray
    ballast_displacement: np.ndarray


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
    void_ballast_displacement : ndarray, shape (n_rec, n_voids) [m], the ballast mass under
        each void's sleeper (NaN outside the segment, and on tracks without ballast masses)
    irregularity : ndarray, shape (n_rec, n_wheels) [m], the rail profile under each wheel
        (downward positive)
    vehicle_upper : ndarray, shape (n_rec, n_upper), the upper vehicle DOFs (tmem.vehicle
        order: ten_dof car body bounce [m], pitch [rad], front bogie, rear bogie; wheel with
        a sprung mass: its displacement [m]; downward and nose-down positive)
    static_wheel_load : ndarray, shape (n_wheels,) [N], contact force in static equilibrium
    max_contact_force, min_contact_force : ndarray, shape (n_wheels,) [N], over every step
        of the passage (not only the recorded ones)
    max_rail_deflection : float [m], under any wheel during the passage
    max_void_sleeper_displacement : float [m] (NaN without voids)
    max_contact_force_near_voids : float [N], the largest contact force of any wheel while
        it is near the voids (tmem.instance.void_window; NaN without a window), the force
        linear between the steps: the window's edges included
    diverged : bool, the solution blew up (NaN or runaway); statistics are then meaningless
    diverged_reason : str or None, what left its bound at which step (tmem.stability)
    final_rail_deflection : ndarray, shape (n_dof,) [m] or None, the rail DOFs (node-ordered
        [y, psi], relative to the far field) after the last step, with ``final_state=True``

    The series' names, units and column order are ``tmem.engine.layout.CHANNELS``.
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
    void_ballast_displacement: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    vehicle_upper: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    irregularity: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    frames: Frames | None = None
    diverged_reason: str | None = None
    final_rail_deflection: np.ndarray | None = None
    max_contact_force_near_voids: float = float("nan")

    @property
    def daf(self) -> np.ndarray:
        """Dynamic amplification factor per wheel: max contact force / static wheel load."""
        return self.max_contact_force / self.static_wheel_load
