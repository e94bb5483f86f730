"""Smart return to home: every drone to its home on its own path, staggered, collision-free.

``plan_smart_rth(source, target, ...)`` answers Skybrush Studio's ``operations/plan-smart-rth``
(model ``"straight_line_with_neck"``): drone ``i`` flies from ``source[i]`` to ``target[i]`` (or,
with ``matching="optimal"``, to the home :func:`swarmshape.assignment.assign` gives it at the least
total squared distance). The plugin draws the answer as LINEAR keyframes — ``(0, p)``,
``(start, p)``, the inner points ``[t, x, y, z]``, ``(start + duration, q)`` — then lands each
drone straight down (``sbstudio/plugin/operators/return_to_home.py``), so a drone's motion *is*
the piecewise-linear path through those points, and that is what is planned and checked.

**Path and profile** (:mod:`~swarmshape.shows.return_home_paths`): a straight line to the *neck*
``min_distance`` above the home, then straight down, each segment flown rest to rest.

**Close pairs.** Only pieces (knot to knot) of two paths that come within ``min_distance`` of each
other can bring their drones that close: they are found once per pair of drones, from the few
straight segments of each path (:mod:`~swarmshape.shows.return_home_pairs`: a grid that reports
each close pair of segments once, then the pieces near the other segment, then exact segment
distances).

**Schedule** (:mod:`~swarmshape.shows.return_home_schedule`): prioritised planning, each drone at
the earliest start outside its forbidden intervals.

**Check** (:mod:`~swarmshape.shows.return_home_check`). Finally every close pair's closest approach
is computed again, exactly (over the times both are on a close piece pair or hover point, one
interval between knots each, the minimum of a quadratic: elsewhere they are farther apart than the
distance); a plan that fails is not returned (``ValueError``).

Pairs that start or end closer than ``min_distance`` (a home grid tighter than it) are held to
their distance at the start or end instead. Hovering at home is conservative for the plugin's
vertical landing that follows: a path that stays above the home altitude is at least as far from
a drone below its home as from the home itself. The plugin truncates times to whole frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from swarmshape.assignment import assign
from swarmshape.shows.point_pairs import check_distinct
from swarmshape.shows.return_home_check import pair_rules, piece_clearances, timeline_clearance
from swarmshape.shows.return_home_pairs import close_path_pairs
from swarmshape.shows.return_home_paths import drone_paths, motion_limits
from swarmshape.shows.return_home_schedule import schedule_starts

__all__ = ["SmartRTHPlan", "plan_smart_rth", "timeline_clearance", "RTH_MODELS", "KNOT_INTERVAL_S",
           "MAX_CANDIDATE_PIECE_PAIRS", "TOLERANCE_M"]

RTH_MODELS = ("straight_line_with_neck",)
KNOT_INTERVAL_S = 0.25
MAX_CANDIDATE_PIECE_PAIRS = 40_000_000  # pairs of close path pieces planned with at most (memory)
TOLERANCE_M = 1e-9  # distances this much short of the one to keep count as kept (rounding)


@dataclass(frozen=True)
class SmartRTHPlan:
    """Per home (target index): start time, duration and the knots of the path between.

    Attributes
    ----------
    start_times_s, durations_s : (M,) float64 ndarrays — s
    knot_offsets : (M + 1,) int64 ndarray — knots of home ``j`` are ``knot_offsets[j]:[j + 1]``
    knot_times_s : (K,) float64 ndarray — s after the drone's start, the first 0, the last its duration
    knot_positions_m : (K, 3) float64 ndarray — m, the first the source, the last the home
    mapping : list or None — source index per home when the request left the matching open
    clearance_m : float — m, closest approach of any two drones, capped at ``min_distance_m``
        (pairs whose paths never come that close are not measured)
    total_duration_s : float — s, the last arrival
    candidate_pairs : int — pairs whose paths come within ``min_distance_m``
    max_speed_xy_mps, max_speed_z_mps, max_acceleration_mps2 : float — the largest horizontal and
        vertical piece speeds and the largest change of the midpoint-interpolated velocity
    """

    start_times_s: np.ndarray
    durations_s: np.ndarray
    knot_offsets: np.ndarray
    knot_times_s: np.ndarray
    knot_positions_m: np.ndarray
    mapping: list | None
    clearance_m: float
    total_duration_s: float
    candidate_pairs: int
    max_speed_xy_mps: float
    max_speed_z_mps: float
    max_acceleration_mps2: float

    def inner_points(self) -> list:
        """Per home, ``[t, x, y, z]`` of the knots strictly between start and arrival (t from 0)."""
        counts = np.diff(self.knot_offsets)
        owner = np.repeat(np.arange(self.start_times_s.shape[0]), counts)
        inner = np.ones(self.knot_times_s.shape[0], dtype=bool)
        inner[self.knot_offsets[:-1][counts > 0]] = False
        inner[self.knot_offsets[1:][counts > 0] - 1] = False
        rows = np.column_stack([self.start_times_s[owner[inner]] + self.knot_times_s[inner],
                                self.knot_positions_m[inner]]).tolist()
        ends = np.cumsum(np.maximum(counts - 2, 0)).tolist()
        return [rows[a:b] for a, b in zip([0] + ends[:-1], ends)]

    def to_wire(self) -> dict:
        """The ``plan-smart-rth`` answer as Skybrush Studio reads it, plus clearance and limits."""
        wire = {"version": 1, "start_times": self.start_times_s.tolist(), "durations": self.durations_s.tolist(),
                "inner_points": self.inner_points(), "clearance": self.clearance_m,
                "total_duration": self.total_duration_s}
        if self.mapping is not None:
            wire["mapping"] = self.mapping
        return wire


@njit(cache=True)
def _worst(gaps, keep, tolerance):
    """The pair most short of its distance (the first of equals), whether any is short by more than
    ``tolerance``, and the least gap."""
    worst, excess, short, closest = -1, -np.inf, False, np.inf
    for k in range(gaps.shape[0]):
        if keep[k] - gaps[k] > excess:
            worst, excess = k, keep[k] - gaps[k]
        short |= gaps[k] < keep[k] - tolerance
        closest = min(closest, gaps[k])
    return worst, short, closest


# ----------------------------------------------------------------------------------------- the planner


def _positive(name, value):
    if value is None or not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name}: must be a finite number > 0, got {value}")
    return float(value)


def _check_points(points, name):
    """Raise ``ValueError`` unless ``points`` is a non-empty finite (N, 3) array of distinct points."""
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] == 0:
        raise ValueError(f"{name}: expected a non-empty (N, 3) array, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError(f"{name}: point {int(np.argmin(np.isfinite(points).all(axis=1)))} is not finite")
    check_distinct(points, name)


def _matched(source, homes, matching):
    """The drones' sources and homes in planning order: ``(mapping, used, starts, goals)`` — the
    source per home (or None), the homes used, and per planned drone its source and home (m)."""
    if matching == "optimal":
        if source.shape[0] > homes.shape[0]:
            raise ValueError(f"target: {homes.shape[0]} homes for {source.shape[0]} drones")
        slot_of = assign(source, homes, objective="sum_squared").slot_of
        drone_of = np.full(homes.shape[0], -1, dtype=np.int64)
        drone_of[slot_of] = np.arange(source.shape[0])
        used = np.nonzero(drone_of >= 0)[0]
        mapping = [int(d) if d >= 0 else None for d in drone_of]
        return mapping, used, source[drone_of[used]], homes[used]
    if source.shape[0] != homes.shape[0]:
        raise ValueError(f"target: {homes.shape[0]} homes for {source.shape[0]} drones (one each, in order)")
    return None, np.arange(homes.shape[0]), source, homes


def _checked_clearance(gaps, keep, first, second, used, distance):
    """The plan's clearance (m); ``ValueError`` naming the worst pair where one is short of its distance."""
    k, short, closest = _worst(gaps, keep, TOLERANCE_M)
    if short:
        i, j = int(used[first[k]]), int(used[second[k]])
        raise ValueError(f"plan-smart-rth: no collision-free schedule found: the drones going to homes {i} and {j} "
                         f"come {gaps[k]:.3f} m close (need {keep[k]:.3f} m); their paths cross each other's start "
                         f"or home")
    return float(min(distance, closest))


def _per_home(m, used, start, durations, offsets):
    """Start times (s), durations (s) and knot offsets per home, empty homes at 0 with no knots."""
    full_start, full_duration = np.zeros(m), np.zeros(m)
    full_start[used], full_duration[used] = start, durations
    knot_counts = np.zeros(m, dtype=np.int64)
    knot_counts[used] = np.diff(offsets)
    full_offsets = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(knot_counts, out=full_offsets[1:])
    return full_start, full_duration, full_offsets


def plan_smart_rth(source, target, *, max_velocity_xy_mps, max_velocity_z_mps, max_acceleration_mps2,
                   min_distance_m, rth_model="straight_line_with_neck", matching=None,
                   knot_interval_s=KNOT_INTERVAL_S) -> SmartRTHPlan:
    """Start times, durations and inner points of a collision-free return to home.

    Parameters
    ----------
    source : (N, 3) array_like — m, where the drones are
    target : (M, 3) array_like — m, the homes; ``M == N`` unless ``matching="optimal"`` (then
        ``M >= N`` and homes left over stay empty)
    max_velocity_xy_mps, max_velocity_z_mps : float — m/s, horizontal and vertical speed limits
    max_acceleration_mps2 : float — m/s²
    min_distance_m : float — m, kept between every two drones (or their distance at the start or
        end, where that is less); also the height of the vertical neck above each home
    rth_model : "straight_line_with_neck"
    matching : None or "optimal" — None: drone ``i`` goes to home ``i`` (the plugin's request);
        "optimal": least total squared distance, and the plan is per home with a ``mapping``
    knot_interval_s : float — s, longest piece of an accelerating or braking part

    Returns
    -------
    SmartRTHPlan
    """
    if rth_model not in RTH_MODELS:
        raise ValueError(f"rth_model: {rth_model!r} is not provided by swarmshape (only "
                         f"{', '.join(map(repr, RTH_MODELS))})")
    if matching not in (None, "optimal"):
        raise ValueError(f"matching_method: {matching!r} is not provided by swarmshape (only 'optimal')")
    vxy = _positive("max_velocity_xy", max_velocity_xy_mps)
    vz = _positive("max_velocity_z", max_velocity_z_mps)
    accel = _positive("max_acceleration", max_acceleration_mps2)
    distance = _positive("min_distance", min_distance_m)
    dt = _positive("knot_interval", knot_interval_s)
    source = np.asarray(source, dtype=np.float64)
    homes = np.asarray(target, dtype=np.float64)
    for name, points in (("source", source), ("target", homes)):
        _check_points(points, name)
    mapping, used, starts, goals = _matched(source, homes, matching)
    vertices, vertex_offsets, offsets, times, positions, vertex_knots = drone_paths(starts, goals, vxy, vz, accel,
                                                                                    distance, dt)
    durations = times[offsets[1:] - 1]
    first, second, pp_offsets, pp_a, pp_b = close_path_pairs(times, positions, offsets, vertex_knots, vertex_offsets,
                                                             distance, MAX_CANDIDATE_PIECE_PAIRS)
    keep, flags = pair_rules(vertices, vertex_offsets, starts, goals, first, second, distance, TOLERANCE_M)
    start, _failed = schedule_starts(times, positions, offsets, durations, first, second, pp_offsets, pp_a, pp_b,
                                     keep, flags)
    gaps = piece_clearances(times, positions, offsets, start, first, second, pp_offsets, pp_a, pp_b)
    clearance = _checked_clearance(gaps, keep, first, second, used, distance)
    speed_xy, speed_z, accel_seen = motion_limits(times, positions, offsets)
    full_start, full_duration, full_offsets = _per_home(homes.shape[0], used, start, durations, offsets)
    return SmartRTHPlan(full_start, full_duration, full_offsets, times, positions, mapping, clearance,
                        float((start + durations).max()), int(first.size), speed_xy, speed_z, accel_seen)
