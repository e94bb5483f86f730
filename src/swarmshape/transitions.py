"""Collision-safe transitions (CAPT) and the reactive separation layer.

CAPT (Turpin, Michael & Kumar, "Concurrent assignment and planning of trajectories"): assign by
minimum total *squared* distance, then move every follower on a straight line from its start to
its goal under one shared time profile ``β(τ)``. For robots of radius ``R`` whose starts and
goals are pairwise at least ``2√2 R`` apart, no two ever come closer than ``2R``. Here
``R = safety_distance_m / 2``, so the guarantee is "never closer than the safety distance".

The lines are drawn in the formation frame (relative to the leader), so the swarm keeps flying
with the leader while it reconfigures. The profile is the smooth step ``β(s) = 3s² − 2s³``,
``s = τ / T``, whose peak acceleration is ``6 D / T²`` for the longest move ``D``; ``T`` is sized
so that this uses ``ACCEL_SHARE`` of ``a_max`` (the rest is left for the leader's own motion and
for tracking corrections).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.distance import pdist

from .assignment import assign

__all__ = ["SafeTransition", "plan_safe_transition", "reactive_separation", "ACCEL_SHARE"]

ACCEL_SHARE = 0.5


@dataclass(frozen=True, eq=False)
class SafeTransition:
    """One planned CAPT reconfiguration (offsets in the formation frame, m)."""

    start_s: float
    duration_s: float
    start_offsets: np.ndarray  # (K, 3)
    goal_offsets: np.ndarray  # (K, 3)
    slot_of: np.ndarray  # (K,)
    precondition_holds: bool
    min_start_gap_m: float
    min_goal_gap_m: float

    def reference(self, t: float):
        """Offsets (K, 3) m, their velocity (m/s) and acceleration (m/s^2) at ``t`` s."""
        s = min(max((t - self.start_s) / self.duration_s, 0.0), 1.0) if self.duration_s > 0 else 1.0
        move = self.goal_offsets - self.start_offsets
        beta = 3 * s * s - 2 * s**3
        if self.duration_s <= 0 or s >= 1.0:
            return self.goal_offsets, np.zeros_like(move), np.zeros_like(move)
        d_beta = (6 * s - 6 * s * s) / self.duration_s
        dd_beta = (6 - 12 * s) / self.duration_s**2
        return self.start_offsets + beta * move, d_beta * move, dd_beta * move

    def done(self, t: float) -> bool:
        return t >= self.start_s + self.duration_s

    def report(self) -> dict:
        return {"at_s": self.start_s, "duration_s": self.duration_s,
                "capt_precondition": bool(self.precondition_holds),
                "min_start_gap_m": self.min_start_gap_m, "min_goal_gap_m": self.min_goal_gap_m}


def _min_gap(points) -> float:
    return float(pdist(points).min()) if points.shape[0] > 1 else math.inf


def plan_safe_transition(t: float, start_offsets, slot_offsets, safety_distance_m: float,
                         max_accel_mps2: float) -> SafeTransition:
    """Assign by squared distance and size the shared profile; check CAPT's precondition."""
    start_offsets = np.asarray(start_offsets, float)
    result = assign(start_offsets, slot_offsets, objective="sum_squared")
    goals = slot_offsets[result.slot_of]
    longest = float(np.linalg.norm(goals - start_offsets, axis=1).max())
    duration = math.sqrt(6 * longest / (ACCEL_SHARE * max_accel_mps2)) if longest > 0 else 0.0
    need = 2 * math.sqrt(2) * safety_distance_m / 2
    start_gap, goal_gap = _min_gap(start_offsets), _min_gap(goals)
    return SafeTransition(t, duration, start_offsets, goals, result.slot_of,
                          start_gap >= need and goal_gap >= need, start_gap, goal_gap)


def reactive_separation(position, velocity, accel, safety_distance_m: float, max_accel_mps2: float):
    """Adjust accelerations (N, 3) so that no pair closes faster than it can still brake.

    For each pair closer than twice the safety distance and approaching, the allowed closing
    speed is ``sqrt(2 · a_max/2 · (d − d_safe))`` (0 inside the safety distance); any excess is
    removed along the line between the two, half by each, within one second. Only pairs that need
    it are touched, and only along their axis: the smallest change to the nominal command.
    """
    from scipy.spatial import cKDTree

    pairs = cKDTree(position).query_pairs(2 * safety_distance_m, output_type="ndarray")
    if pairs.size == 0:
        return accel
    i, j = pairs[:, 0], pairs[:, 1]
    gap = position[j] - position[i]
    distance = np.maximum(np.linalg.norm(gap, axis=1), 1e-9)
    axis = gap / distance[:, None]
    closing = -np.einsum("ij,ij->i", velocity[j] - velocity[i], axis)
    allowed = np.sqrt(np.maximum(0.0, 2 * (max_accel_mps2 / 2) * (distance - safety_distance_m)))
    excess = np.maximum(0.0, closing - allowed)
    push = (excess / 1.0 / 2)[:, None] * axis
    adjusted = accel.copy()
    np.add.at(adjusted, i, -push)
    np.add.at(adjusted, j, push)
    norm = np.linalg.norm(adjusted, axis=1, keepdims=True)
    return adjusted * np.minimum(1.0, max_accel_mps2 / np.maximum(norm, 1e-12))
