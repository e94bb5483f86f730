"""Transition planning between two point sets, as drone-show tools ask for it.

``match_points(source, target)`` — the squared-distance (CAPT) optimum, certified over all pairs
(``verify_points``), with the *true* minimum clearance of the synchronized straight-line
transition: for every pair the closest approach ``min over β in [0, 1] of |a + β d|`` (``a`` the
start gap, ``d`` the change of the gap), computed exactly for all pairs in a compiled loop.

``plan_transition(source, target, max_velocity_xy=..., ...)`` — the same matching, and one
duration for every drone: all start at 0 and move on straight lines under the same smooth-step
profile ``β(s) = 3s² − 2s³`` (constant jerk), so CAPT's argument holds (any common monotone
profile keeps it). The duration is the shortest that keeps every drone within the limits:
peak horizontal speed ``1.5 |Δxy| / T``, peak vertical speed ``1.5 |Δz| / T`` (upwards against
``max_velocity_z_up`` when given), peak acceleration ``6 |Δ| / T²``. Drones are not staggered:
a stagger breaks the common profile that the proof needs, so it is left out.

A point given twice in the source or the target is refused (``ValueError`` naming both indices).
Both follow Skybrush Studio's wire conventions: ``mapping[j]`` is the index of the source point
that target ``j`` is matched to, or ``None`` for a target left empty (more targets than sources);
a source without a target (more sources than targets) stays where it is, and counts in the
clearance as a fixed point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from swarmshape.assignment import assign, validate_points, verify_points
from swarmshape.shows.point_pairs import check_distinct

__all__ = ["MatchResult", "TransitionPlan", "match_points", "plan_transition", "transition_clearance",
           "MATCHING_METHODS", "TRANSITION_METHODS"]

MATCHING_METHODS = ("optimal",)
TRANSITION_METHODS = ("const_jerk",)


@dataclass(frozen=True)
class MatchResult:
    mapping: list  # per target: source index or None
    clearance_m: float  # closest approach of two drones during the transition, minus 2 radii
    certified: bool  # verify_points proved the matching optimal over all pairs
    total_squared_m2: float

    def to_wire(self) -> dict:
        """The ``match-points`` answer as Skybrush Studio reads it (an unbounded clearance is null),
        plus ``certified``."""
        return {"version": 1, "mapping": self.mapping, "clearance": _finite_or_none(self.clearance_m),
                "certified": self.certified}


@dataclass(frozen=True)
class TransitionPlan:
    start_times_s: list  # per target
    durations_s: list  # per target
    mapping: list
    clearance_m: float
    certified: bool

    def to_wire(self) -> dict:
        """The ``plan-transition`` answer as Skybrush Studio reads it (an unbounded clearance is null),
        plus ``certified``."""
        return {"version": 1, "start_times": self.start_times_s, "durations": self.durations_s,
                "mapping": self.mapping, "clearance": _finite_or_none(self.clearance_m), "certified": self.certified}


def _finite_or_none(value: float):
    """JSON has no inf: an unbounded clearance (fewer than two drones) is None."""
    return value if math.isfinite(value) else None


@njit(cache=True, parallel=True)
def _closest_approach(start, move):
    """Smallest distance, over all pairs, of drones moving ``start + β move`` for β in [0, 1]."""
    n = start.shape[0]
    best = np.full(n, np.inf)
    for i in prange(n):
        local = np.inf
        for j in range(i + 1, n):
            ax = start[i, 0] - start[j, 0]
            ay = start[i, 1] - start[j, 1]
            az = start[i, 2] - start[j, 2]
            dx = move[i, 0] - move[j, 0]
            dy = move[i, 1] - move[j, 1]
            dz = move[i, 2] - move[j, 2]
            dd = dx * dx + dy * dy + dz * dz
            beta = 0.0
            if dd > 0.0:
                beta = -(ax * dx + ay * dy + az * dz) / dd
                beta = min(1.0, max(0.0, beta))
            rx, ry, rz = ax + beta * dx, ay + beta * dy, az + beta * dz
            gap = rx * rx + ry * ry + rz * rz
            if gap < local:
                local = gap
        best[i] = local
    return math.sqrt(best.min()) if n > 1 else np.inf


def transition_clearance(start, goal) -> float:
    """Exact closest approach (m) of any two drones flying ``start -> goal`` (K, 3) synchronized."""
    start = np.ascontiguousarray(start, dtype=float)
    move = np.ascontiguousarray(np.asarray(goal, dtype=float) - start)
    centre = start.mean(axis=0)
    return float(_closest_approach(start - centre, move))


def _match(source, target):
    source = validate_points(source, "source", "point")
    target = validate_points(target, "target", "point")
    check_distinct(source, "source")  # two drones in one place: the clearance would be 0 without a word
    check_distinct(target, "target")
    result = assign(source, target, objective="sum_squared")
    goal = source.copy()
    has = result.slot_of >= 0
    goal[has] = target[result.slot_of[has]]
    mapping = [None] * target.shape[0]
    for drone in np.nonzero(has)[0]:
        mapping[int(result.slot_of[drone])] = int(drone)
    return source, target, result, goal, mapping


def match_points(source, target, radius=None) -> MatchResult:
    """Squared-distance optimum of ``source`` (N, 3) to ``target`` (M, 3), m, and its clearance.

    ``radius`` (m, optional): each drone's radius, deducted twice from the clearance, as Skybrush
    Studio reports it. Raises ``ValueError`` naming the field for bad input.
    """
    if radius is not None and not (math.isfinite(radius) and radius >= 0):
        raise ValueError(f"radius: must be a finite number >= 0, got {radius}")
    source, target, result, goal, mapping = _match(source, target)
    clearance = transition_clearance(source, goal) - 2 * (radius or 0.0)
    return MatchResult(mapping, clearance, bool(verify_points(source, target, result)), float(result.cost))


def _positive(name, value):
    if value is None or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name}: must be a finite number > 0, got {value}")
    return float(value)


def plan_transition(source, target, *, max_velocity_xy, max_velocity_z, max_acceleration,
                    max_velocity_z_up=None, matching_method="optimal", transition_method="const_jerk"):
    """Matching, start times and durations (s) of a synchronized straight-line transition.

    Parameters
    ----------
    source, target : (N, 3), (M, 3) — m
    max_velocity_xy, max_velocity_z : m/s — horizontal and vertical (downwards) speed limits
    max_velocity_z_up : m/s, optional — upwards limit when it differs
    max_acceleration : m/s²
    matching_method : "optimal" — squared-distance optimum (what CAPT needs)
    transition_method : "const_jerk" — the smooth step ``3s² − 2s³``
    """
    if matching_method not in MATCHING_METHODS:
        raise ValueError(f"matching_method: {matching_method!r} is not provided by swarmshape "
                         f"(only {', '.join(map(repr, MATCHING_METHODS))})")
    if transition_method not in TRANSITION_METHODS:
        raise ValueError(f"transition_method: {transition_method!r} is not provided by swarmshape "
                         f"(only {', '.join(map(repr, TRANSITION_METHODS))})")
    vxy = _positive("max_velocity_xy", max_velocity_xy)
    vz_down = _positive("max_velocity_z", max_velocity_z)
    vz_up = vz_down if max_velocity_z_up is None else _positive("max_velocity_z_up", max_velocity_z_up)
    accel = _positive("max_acceleration", max_acceleration)
    source, target, result, goal, mapping = _match(source, target)
    move = goal - source
    horizontal = np.hypot(move[:, 0], move[:, 1])
    vertical = np.where(move[:, 2] > 0, move[:, 2] / vz_up, -move[:, 2] / vz_down)
    length = np.linalg.norm(move, axis=1)
    duration = float(max((1.5 * horizontal / vxy).max(), (1.5 * vertical).max(),
                         np.sqrt(6.0 * length / accel).max(), 0.0))
    start_times = [0.0] * len(mapping)
    durations = [duration if drone is not None else 0.0 for drone in mapping]
    return TransitionPlan(start_times, durations, mapping, transition_clearance(source, goal),
                          bool(verify_points(source, target, result)))
