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
RESPONSE_S = 0.5  # the reactive layer removes an excess closing speed within this time at least
MARGIN = 1.5  # the reactive layer aims to keep pairs this many safety distances apart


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
    min_leader_clearance_m: float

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
                "min_start_gap_m": self.min_start_gap_m, "min_goal_gap_m": self.min_goal_gap_m,
                "min_leader_clearance_m": self.min_leader_clearance_m}


def _min_gap(points) -> float:
    return float(pdist(points).min()) if points.shape[0] > 1 else math.inf


def leader_clearance(start_offsets, goal_offsets) -> float:
    """Closest any straight path ``s_i -> g_i`` (formation frame) comes to the leader at the origin, m."""
    move = goal_offsets - start_offsets
    length2 = np.maximum(np.einsum("ij,ij->i", move, move), 1e-300)
    beta = np.clip(-np.einsum("ij,ij->i", start_offsets, move) / length2, 0.0, 1.0)
    return float(np.linalg.norm(start_offsets + beta[:, None] * move, axis=1).min())


def plan_safe_transition(t: float, start_offsets, slot_offsets, safety_distance_m: float,
                         max_accel_mps2: float, speed_room_mps: float = math.inf) -> SafeTransition:
    """Assign by squared distance and size the shared profile; check CAPT's precondition.

    The leader stays at the origin of the formation frame and is not part of the assignment, so
    CAPT's pairwise argument does not cover it: its clearance from every straight path is checked
    exactly instead, and the precondition holds only if that clearance is at least the safety
    distance too. (A circle around the leader reconfiguring into lines behind it fails this: the
    front followers' paths cross the leader.)

    ``speed_room_mps`` is how much faster than the leader a follower may fly (its speed limit
    minus the leader's speed now): the profile's peak relative speed ``1.5 D / T`` stays within
    80 % of it, so no follower is held back by its speed limit and leaves its line.
    """
    start_offsets = np.asarray(start_offsets, float)
    result = assign(start_offsets, slot_offsets, objective="sum_squared")
    goals = slot_offsets[result.slot_of]
    longest = float(np.linalg.norm(goals - start_offsets, axis=1).max())
    duration = math.sqrt(6 * longest / (ACCEL_SHARE * max_accel_mps2)) if longest > 0 else 0.0
    if longest > 0 and speed_room_mps < math.inf:
        duration = max(duration, 1.5 * longest / (0.8 * max(speed_room_mps, 1e-3)))
    need = 2 * math.sqrt(2) * safety_distance_m / 2
    start_gap, goal_gap = _min_gap(start_offsets), _min_gap(goals)
    clearance = leader_clearance(start_offsets, goals)
    holds = start_gap >= need and goal_gap >= need and clearance >= safety_distance_m
    return SafeTransition(t, duration, start_offsets, goals, result.slot_of, holds, start_gap, goal_gap, clearance)


def reactive_separation(position, velocity, accel, safety_distance_m: float, max_accel_mps2: float,
                        movable=None, control_period_s: float = 0.0):
    """Adjust accelerations (N, 3) so that no pair closes faster than it can still brake.

    Each pair keeps a buffer ``d_keep = MARGIN · safety_distance_m`` (the command is held for a
    control period, so a pair aimed exactly at the safety distance would cross it). For an
    approaching pair at distance ``d`` the allowed closing speed ``v`` is the one that can still
    be braked at ``a_max / 2`` after one more control period ``T`` at the current speed:
    ``v T + v² / a_max = d − d_keep`` (0 inside ``d_keep``); a pair over it brakes along the
    line between the two with the larger of ``excess / RESPONSE_S`` and the deceleration that
    stops it short of ``d_keep`` (capped at ``a_max``), half by each, or all by one when the other
    is not ``movable`` (a leader on its plan). Pairs are looked at out to the distance from which
    the fastest possible closing speed can still be braked. The push has priority: the nominal
    command's component against the push is turned sideways (a roundabout, so that a drone whose
    path runs through another goes around it) and the result keeps only the acceleration budget
    that is left. Only pairs that need it are touched, and only along their axis: the smallest change to
    the nominal command.
    """
    from scipy.spatial import cKDTree

    n = position.shape[0]
    movable = np.ones(n, dtype=bool) if movable is None else np.asarray(movable, bool)
    spread = float(np.linalg.norm(velocity - velocity.mean(axis=0), axis=1).max())
    keep = MARGIN * safety_distance_m
    radius = 2 * keep + (2 * spread) ** 2 / max_accel_mps2
    pairs = cKDTree(position).query_pairs(radius, output_type="ndarray")
    if pairs.size == 0:
        return accel
    i, j = pairs[:, 0], pairs[:, 1]
    gap = position[j] - position[i]
    distance = np.maximum(np.linalg.norm(gap, axis=1), 1e-9)
    axis = gap / distance[:, None]
    closing = -np.einsum("ij,ij->i", velocity[j] - velocity[i], axis)
    room = np.maximum(0.0, distance - keep)
    period = control_period_s
    allowed = (max_accel_mps2 / 2) * (np.sqrt(period**2 + 4 * room / max_accel_mps2) - period)
    excess = np.maximum(0.0, closing - allowed)
    if not excess.any():
        return accel
    share_i = np.where(movable[j], 0.5, 1.0) * movable[i]
    share_j = np.where(movable[i], 0.5, 1.0) * movable[j]
    # Brake at least as hard as stopping short of the safety distance needs (a_max inside it).
    needed = closing**2 / (2 * np.maximum(distance - keep, 1e-9))
    magnitude = np.where(excess > 0, np.minimum(max_accel_mps2, np.maximum(excess / RESPONSE_S, needed)), 0.0)
    push = magnitude[:, None] * axis
    total = np.zeros_like(accel)
    np.add.at(total, i, -share_i[:, None] * push)
    np.add.at(total, j, share_j[:, None] * push)
    push_norm = np.linalg.norm(total, axis=1, keepdims=True)
    total *= np.minimum(1.0, max_accel_mps2 / np.maximum(push_norm, 1e-12))
    # The nominal command may not fight the push: its component against the push is turned
    # sideways instead (both drones of a pair to opposite sides, a roundabout), so a drone whose
    # straight path runs through another goes around it rather than waiting behind it forever.
    direction = total / np.maximum(push_norm, 1e-12)
    against = np.minimum(0.0, np.einsum("ij,ij->i", accel, direction))[:, None]
    side = np.cross(axis, [0.0, 0.0, 1.0])
    vertical = np.linalg.norm(side, axis=1) < 1e-6
    side[vertical] = np.cross(axis[vertical], [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    active = (magnitude > 0).astype(float)[:, None]
    sideways = np.zeros_like(accel)
    np.add.at(sideways, i, -active * share_i[:, None] * side)
    np.add.at(sideways, j, active * share_j[:, None] * side)
    sideways /= np.maximum(np.linalg.norm(sideways, axis=1, keepdims=True), 1e-12)
    nominal = accel - against * direction - against * sideways
    budget = max_accel_mps2 - np.minimum(push_norm, max_accel_mps2)
    nominal_norm = np.linalg.norm(nominal, axis=1, keepdims=True)
    adjusted = total + nominal * np.minimum(1.0, budget / np.maximum(nominal_norm, 1e-12))
    return np.where(movable[:, None], adjusted, accel)
