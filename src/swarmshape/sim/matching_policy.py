"""The assignment policy of a simulation: when to solve, warm starts, hysteresis, the slot-change log."""

from __future__ import annotations

import time

import numpy as np

from swarmshape.assignment import Assignment, Objective, assign

__all__ = ["MatchingPolicy", "slot_priority", "distance_norm"]


def slot_priority(targets) -> np.ndarray:
    """Slot priorities when followers are fewer than slots: earlier slots in the template first.

    Every built-in template lists the slots nearest the leader first (V and lines by rank along
    the arm or line, circles inner ring first, grids front row first); a CSV's row order is its
    priority."""
    return -np.arange(len(targets), dtype=float)


def distance_norm(positions, targets, slot_of, objective) -> float:
    """The objective of a matching as a length, m: what ``hysteresis_m`` is compared with.

    The assigned drones' straight-line distances ``d_i`` reduced by the norm that each objective
    minimises: ``sum`` -> ``Σ d_i`` (L1), ``sum_squared`` -> ``sqrt(Σ d_i²)`` (L2),
    ``bottleneck`` -> ``max d_i`` (L∞). Each is monotone in its objective, so "better by more than
    ``hysteresis_m`` metres" means the same thing whatever the objective.
    """
    has = slot_of >= 0
    distances = np.linalg.norm(targets[slot_of[has]] - positions[has], axis=1)
    objective = Objective.parse(objective)
    if objective is Objective.SUM:
        return float(distances.sum())
    if objective is Objective.SUM_SQUARED:
        return float(np.sqrt(np.dot(distances, distances)))
    return float(distances.max(initial=0.0))


class MatchingPolicy:
    """Keeps every drone's slot (``slot_of``, (N,) with -1 for no slot) across control steps.

    ``key`` identifies the problem (formation name and the ids of the followers): while it stays
    the same, solves are warm-started (policy ``every_step``) or skipped (``on_change``); when it
    changes, the next solve is cold, except right after :meth:`adopt`, where it starts from the
    adopted matching. Slot changes of followers present before and after are logged.

    Hysteresis (``config.hysteresis_m``, m): within the same problem a new optimum replaces the
    held matching only if it shortens :func:`distance_norm` (total, root-sum-square or longest
    distance, by objective) by more than ``hysteresis_m``.

    With safe transitions (``config.transition = "safe"``) the slots are kept by squared distance
    whatever ``config.objective`` says (:meth:`objective`): a plan ends on the squared-distance
    optimum, and a common shift of the slots (the look-ahead ``v_L·Δt``) leaves that optimum where
    it is, so the keeping goes on with the plan's matching; by total distance every two drones in a
    line along the shift tie, and a swap between parked spares sent them head-on into each other.
    """

    def __init__(self, config, n_drones: int):
        self.config = config
        self.previous: Assignment | None = None  # for warm starts
        self.slot_of = np.full(n_drones, -1, dtype=np.int64)
        self.key = None
        self.changes: list[np.ndarray] = []  # (k, 4) blocks of (t_s, drone, old_slot, new_slot), one per change
        self.solve_seconds: list[float] = []

    def update(self, t, key, followers: np.ndarray, positions, targets) -> np.ndarray:
        """Slots (len(followers),) of ``followers`` at ``positions`` (K, 3) for ``targets`` (M, 3)."""
        same_problem = key == self.key
        if same_problem and self.config.policy == "on_change":
            return self.slot_of[followers]
        start = time.perf_counter()
        priority = slot_priority(targets) if len(positions) < len(targets) else None
        objective, transform = self.objective()
        if same_problem:
            begin = {"warm_start": self.previous}
        elif self.key == ("adopted",) + tuple(key):  # the first solve after a plan starts from its matching
            begin = {"initial_matching": self.slot_of[followers]}
        else:
            begin = {}
        result = assign(positions, targets, objective=objective, transform=transform, slot_priority=priority,
                        **begin)
        self.solve_seconds.append(time.perf_counter() - start)
        new = result.slot_of
        if same_problem and self.config.hysteresis_m > 0:
            held = self.slot_of[followers]
            gain = (distance_norm(positions, targets, held, result.objective)
                    - distance_norm(positions, targets, new, result.objective))
            if gain <= self.config.hysteresis_m:
                new = held
        self.previous = result
        self._set(t, key, followers, new)
        return new

    def objective(self) -> tuple[str, str]:
        """(objective, transform) of the solves: the scenario's, except with safe transitions, where
        slots are kept by squared distance, the objective the transitions are planned and proved with."""
        if self.config.transition == "safe":
            return "sum_squared", "exact"
        return self.config.objective, self.config.transform

    def adopt(self, t, key, followers, slot_of):
        """Take a matching decided elsewhere (a planned safe transition); the next solve of the same
        problem starts from it (``assign(..., initial_matching=)``: exact whatever it is, and as
        fast as a warm start when the plan has put every drone on its slot)."""
        self.previous = None
        self._set(t, key, followers, np.asarray(slot_of, dtype=np.int64))
        self.key = ("adopted",) + tuple(key)

    def _set(self, t, key, followers, new):
        if self.key is not None:
            old = self.slot_of[followers]
            moved = np.nonzero((new != old) & (old >= 0))[0]
            if moved.size:
                drones = np.asarray(followers)[moved]
                self.changes.append(np.column_stack([np.full(moved.size, float(t)), drones, old[moved], new[moved]])
                                    .astype(float))
        self.slot_of = np.full(self.slot_of.size, -1, dtype=np.int64)
        self.slot_of[followers] = new
        self.key = key

    def changes_array(self) -> np.ndarray:
        return np.concatenate(self.changes) if self.changes else np.zeros((0, 4))

