"""Results of a simulation: :class:`SimResult`, :class:`SimulationError`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarmshape.model import LeaderPlan
from swarmshape.model import Scenario

__all__ = ["SimResult", "SimulationError"]


@dataclass(frozen=True, eq=False)
class SimResult:
    """Histories of one run, recorded every ``scenario.record_period_s``.

    The (T, ...) histories are numpy arrays (float64) for a run recorded in memory, or read-only
    h5py datasets (float32) of ``trajectories.h5`` for a streamed run
    (:mod:`swarmshape.sim.recorder`): both slice the same way (``position[k]``, ``position[:, ids]``);
    use ``np.asarray`` to load a whole streamed array.

    Attributes
    ----------
    time : (T,) — s
    position, velocity, accel : (T, N, 3) — m, m/s, m/s^2, world frame (accel: the command)
    accel_achieved : (T, N, 3) — m/s^2, world: what flew (the command within the thrust cone)
    thrust : (T, N, 3) — N, world frame, of what flew (includes m·g along z with gravity compensation)
    slot_of : (T, N) int — follower's slot in the active formation; -1 for leader, lost, spare
    slot_position : (T, N, 3) — m, world: the assigned slot *now*, a spare's parking place (NaN: none)
    slot_distance : (T, N) — m, ``|position - slot_position|`` from the float64 state (NaN: none)
    leader_id : (T,) int — the drone leading (-1 while leaderless);  alive : (T, N) bool
    formation_index : (T,) int — index into ``formation_names`` of the active formation
    phases : list of (formation name, start_s) — a new phase at each formation change or fault
    faults, transitions : lists of dicts (see ``summary()``)
    slot_changes : (K, 4) float — rows ``(t_s, drone, old_slot, new_slot)`` after the first assignment
    assignment_solve_s : (S,) — wall seconds of each assignment solve
    safety : dict — the safety monitor's report (separation checked continuously, see
        :mod:`swarmshape.safety.monitor`; speed, acceleration, altitude every dt step)
    close_pairs : (P, 2) int — distinct pairs that came closer than ``safety_distance_m``
    path_length_m : (N,) — m, distance flown by each drone
    rotor_speed_max : (T, N) — rad/s, each drone's fastest rotor for the command held then (NaN: not flying)
    actuators : dict — the actuator chain's figures (max rotor speed, saturation, tilt)
    safety_filter : dict — what the safety filter did (:class:`~swarmshape.safety.FilterLog`): infeasible
        steps, barriers violated when a step began, whether the barrier theorem holds for the run
    completed : bool — False for a run stopped early (``stop_reason`` says why)
    """

    scenario: Scenario
    leader_plan: LeaderPlan
    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    accel: np.ndarray
    accel_achieved: np.ndarray
    thrust: np.ndarray
    slot_of: np.ndarray
    slot_position: np.ndarray
    slot_distance: np.ndarray
    leader_id: np.ndarray
    alive: np.ndarray
    formation_index: np.ndarray
    formation_names: list
    phases: list
    faults: list
    transitions: list
    slot_changes: np.ndarray
    assignment_solve_s: np.ndarray
    safety: dict
    close_pairs: np.ndarray
    path_length_m: np.ndarray
    rotor_speed_max: np.ndarray
    actuators: dict
    safety_filter: dict = field(default_factory=dict)
    safety_filter_ms: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    completed: bool = True
    stop_reason: str | None = None
    recording: str | None = None  # path of trajectories.h5 for a streamed run, None in memory
    extra: dict = field(default_factory=dict)

    @property
    def min_separation_m(self) -> float:
        return self.safety["min_separation_m"]

    @property
    def min_separation_at_s(self) -> float:
        return self.safety["min_separation_at_s"]

    def summary(self) -> dict:
        """The summary contract (what ``summary.json`` holds); see :func:`swarmshape.analysis.metrics.summarize`."""
        from swarmshape.analysis import summarize

        return summarize(self)


class SimulationError(RuntimeError):
    """The simulation could not go on; ``partial`` holds everything recorded up to then."""

    def __init__(self, message: str, partial: SimResult | None = None, interrupted: bool = False):
        super().__init__(message)
        self.partial, self.interrupted = partial, interrupted
