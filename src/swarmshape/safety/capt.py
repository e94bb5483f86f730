"""Collision-safe transitions: CAPT legs, with a detour wherever a straight path would pass the leader.

CAPT (Turpin, Michael & Kumar, "Concurrent assignment and planning of trajectories"): assign by
minimum total *squared* distance, then move every follower on a straight line under one shared
time profile. Here a transition is a short sequence of such *legs* in the formation frame (the
leader at the origin), each from a configuration ``A`` to ``B`` (drone order fixed) under the
smooth step ``β(s) = 3s² − 2s³``, ``s = τ / T``. ``R = safety_distance_m / 2``.

Why no two drones come closer than the safety distance ``2R`` (per leg)
-------------------------------------------------------------------------
For drones ``i, j`` let ``a = A_i − A_j``, ``b = B_i − B_j``; their gap is
``r(β) = (1 − β) a + β b`` and

    |r|² = (1 − β)² |a|² + β² |b|² + 2 β (1 − β) a·b  >=  ((1 − β)² + β²) · 8R²  >=  4R²

whenever ``a·b >= 0`` and ``|a|, |b| >= 2√2 R``. ``a·b >= 0`` holds for every pair if the leg's
matching minimises total squared distance (otherwise swapping ``i`` and ``j`` would be cheaper),
and trivially for a common translation (``b = a``) or a scaling about the leader (``b = λ a``,
``λ > 0``). The leader stays at the origin, so each drone's segment ``A_i → B_i`` must pass it
at ``>= 2R``: this is computed exactly for every segment of every leg. The plan is accepted
(``precondition_holds``) only when every leg meets all three conditions.

Routes, tried in this order (``S`` starts, ``G`` goals in the optimal order, ``u`` a unit
direction in the upper half-space, ``h > 0``, ``λ > 1``):

* ``direct`` — ``S → G``: plain CAPT.
* ``lift`` — ``S → S + hu → G + hu → G``: translate away from the leader, CAPT, translate back.
* ``expand-lift`` — ``S → λS → λS + hu → λG + hu → λG → G``: first spread out radially, which
  shrinks the cone of directions blocked by the leader, then as ``lift``.

Scaling and translating change nothing in the squared-distance matching, so the CAPT leg uses the
optimal matching of ``S → G``. Among the candidates that clear the leader the quickest plan is
kept, and for it the direction ``u`` with the most clearance. Each leg's duration is sized by its
longest move: peak acceleration ``6 D / T²`` within ``ACCEL_SHARE`` of ``a_max`` and peak relative
speed ``1.5 D / T`` within 80 % of the speed room above the leader.

Spares (more followers than slots) park in a layer above the formation, ``1.1 · 2√2 R`` apart
and as far above its highest slot: the parking places are goals of the same CAPT problem, so the
spares are covered by the proof; ``slot_of`` is ``-1`` for them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from swarmshape.assignment import assign

__all__ = ["SafeTransition", "plan_safe_transition", "parking_offsets", "leader_clearance", "ACCEL_SHARE", "PARKING_SPACING"]

ACCEL_SHARE = 0.5
SPEED_SHARE = 0.8
PARKING_SPACING = 1.1  # spares park 1.1 x 2√2 R apart: the proof's spacing plus room for tracking error
EXPANSIONS = (1.0, 1.5, 2.0, 3.0, 5.0, 8.0, 13.0)
LIFT_FRACTIONS = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 0.7, 1.0, 1.5)


def _directions(count: int = 400) -> np.ndarray:
    """Unit vectors spread over the upper half-sphere (z >= 0), the horizontal axes included."""
    k = np.arange(count)
    z = (k + 0.5) / count
    angle = k * math.pi * (3.0 - math.sqrt(5.0))
    ring = np.sqrt(1 - z * z)
    spiral = np.column_stack([ring * np.cos(angle), ring * np.sin(angle), z])
    axes = np.array([[0, 0, 1.0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    return np.vstack([axes, spiral])


DIRECTIONS = _directions()


@dataclass(frozen=True, eq=False)
class SafeTransition:
    """A planned reconfiguration: legs between waypoint configurations (formation frame, m).

    ``waypoints[0]`` are the starts and ``waypoints[-1]`` the goals, each (K, 3) in drone order;
    leg ``k`` moves every drone from ``waypoints[k]`` to ``waypoints[k + 1]`` in
    ``leg_durations_s[k]``. ``slot_of`` (K,) is each drone's slot, -1 for a spare.
    """

    start_s: float
    waypoints: tuple
    leg_durations_s: tuple
    slot_of: np.ndarray
    route: str
    precondition_holds: bool
    min_start_gap_m: float
    min_goal_gap_m: float
    min_leader_clearance_m: float
    lift_m: float = 0.0
    expansion: float = 1.0
    safety_distance_m: float = 0.0

    @property
    def tolerated_spread_m(self) -> float:
        """m: how far the followers' tracking errors may spread with the safety distance still kept.

        The proof's bound with the plan's actual gaps ``g`` (starts and goals) instead of ``2√2 R``:
        the references of two drones stay ``>= g / √2`` apart. With tracking errors
        ``e_i = p_i - ref_i`` all within ``r`` of a common vector (a lag the whole formation shares
        costs nothing), two drones are ``>= g / √2 - 2r`` apart: safe while ``r <= (g / √2 - 2R) / 2``.
        Zero when the precondition fails. (The leader: a drone is ``>= c - |e_i|`` from it when its
        segments clear it by ``c``; that distance is in the continuous separation check.)
        """
        if not self.precondition_holds:
            return 0.0
        gap = min(self.min_start_gap_m, self.min_goal_gap_m) / math.sqrt(2)
        return max(0.0, (gap - self.safety_distance_m) / 2)

    @property
    def start_offsets(self) -> np.ndarray:
        return self.waypoints[0]

    @property
    def goal_offsets(self) -> np.ndarray:
        return self.waypoints[-1]

    @property
    def duration_s(self) -> float:
        return float(sum(self.leg_durations_s))

    def reference(self, t: float):
        """Offsets (K, 3) m, their velocity (m/s) and acceleration (m/s^2) at ``t`` s."""
        elapsed = t - self.start_s
        for k, duration in enumerate(self.leg_durations_s):
            if elapsed < duration:
                s = max(elapsed, 0.0) / duration
                move = self.waypoints[k + 1] - self.waypoints[k]
                beta = 3 * s * s - 2 * s**3
                d_beta = (6 * s - 6 * s * s) / duration
                dd_beta = (6 - 12 * s) / duration**2
                return self.waypoints[k] + beta * move, d_beta * move, dd_beta * move
            elapsed -= duration
        zero = np.zeros_like(self.goal_offsets)
        return self.goal_offsets, zero, zero

    def done(self, t: float) -> bool:
        return t >= self.start_s + self.duration_s

    def report(self) -> dict:
        return {"at_s": self.start_s, "duration_s": self.duration_s, "route": self.route,
                "legs": len(self.leg_durations_s), "lift_m": self.lift_m, "expansion": self.expansion,
                "capt_precondition": bool(self.precondition_holds),
                "min_start_gap_m": self.min_start_gap_m, "min_goal_gap_m": self.min_goal_gap_m,
                "min_leader_clearance_m": self.min_leader_clearance_m, "tolerated_spread_m": self.tolerated_spread_m}


def _min_gap(points) -> float:
    """Smallest distance between two of ``points`` (K, 3), m (a k-d tree query, O(K log K))."""
    if points.shape[0] < 2:
        return math.inf
    return float(cKDTree(points).query(points, k=2)[0][:, 1].min())


def leader_clearance(start_offsets, goal_offsets) -> float:
    """Closest any straight path ``s_i -> g_i`` (formation frame) comes to the leader at the origin, m."""
    move = goal_offsets - start_offsets
    length2 = np.maximum(np.einsum("ij,ij->i", move, move), 1e-300)
    beta = np.clip(-np.einsum("ij,ij->i", start_offsets, move) / length2, 0.0, 1.0)
    return float(np.linalg.norm(start_offsets + beta[:, None] * move, axis=1).min())


def parking_offsets(slot_offsets, count: int, spacing_m: float) -> np.ndarray:
    """``count`` places (count, 3) on a square grid ``spacing_m`` apart, ``spacing_m`` above the
    highest slot (and above the leader), centred over the formation: where spares wait."""
    columns = max(1, math.ceil(math.sqrt(count)))
    k = np.arange(count)
    grid = np.column_stack([k // columns, k % columns, np.zeros(count)]).astype(float) * spacing_m
    grid[:, :2] -= grid[:, :2].mean(axis=0)
    centre = slot_offsets[:, :2].mean(axis=0)
    top = max(float(slot_offsets[:, 2].max()), 0.0) + spacing_m
    return grid + [centre[0], centre[1], top]


def _leg_time(longest_m: float, max_accel_mps2: float, speed_room_mps: float) -> float:
    if longest_m <= 0:
        return 0.0
    duration = math.sqrt(6 * longest_m / (ACCEL_SHARE * max_accel_mps2))
    if speed_room_mps < math.inf:
        duration = max(duration, 1.5 * longest_m / (SPEED_SHARE * max(speed_room_mps, 1e-3)))
    return duration


def _clearance_translate(points, directions, h):
    """(D,) closest approach to the origin of ``points`` (K, 3) translated by ``h * u`` for each ``u``."""
    dot = directions @ points.T  # (D, K): p·u
    t = np.clip(-dot / h, 0.0, 1.0)
    squared = np.einsum("ij,ij->i", points, points)[None, :] + 2 * t * h * dot + (t * h) ** 2
    return np.sqrt(np.maximum(squared, 0.0)).min(axis=1)


def _clearance_shifted_segments(starts, ends, directions, h):
    """(D,) closest approach to the origin of the segments ``starts + hu -> ends + hu``."""
    move = ends - starts
    length2 = np.maximum(np.einsum("ij,ij->i", move, move), 1e-300)
    p_move = np.einsum("ij,ij->i", starts, move)[None, :] + h * (directions @ move.T)  # (D, K)
    p_p = np.einsum("ij,ij->i", starts, starts)[None, :] + 2 * h * (directions @ starts.T) + h * h
    t = np.clip(-p_move / length2, 0.0, 1.0)
    squared = p_p + 2 * t * p_move + t * t * length2
    return np.sqrt(np.maximum(squared, 0.0)).min(axis=1)


def _detour(starts, goals, clearance_m, max_accel_mps2, speed_room_mps):
    """The quickest ``lift`` / ``expand-lift`` plan whose every segment clears the leader, or None."""
    radius = float(max(np.linalg.norm(starts, axis=1).max(), np.linalg.norm(goals, axis=1).max()))
    longest = float(np.linalg.norm(goals - starts, axis=1).max())
    near_start = float(np.linalg.norm(starts, axis=1).min())
    near_goal = float(np.linalg.norm(goals, axis=1).min())
    far_start = float(np.linalg.norm(starts, axis=1).max())
    far_goal = float(np.linalg.norm(goals, axis=1).max())
    candidates = []
    for expansion in EXPANSIONS:
        if expansion > 1 and min(near_start, near_goal) < clearance_m:
            break  # a radial move passes within the start's or goal's own distance of the leader
        spread = (_leg_time((expansion - 1) * far_start, max_accel_mps2, speed_room_mps)
                  + _leg_time((expansion - 1) * far_goal, max_accel_mps2, speed_room_mps))
        for fraction in LIFT_FRACTIONS:
            lift = fraction * (expansion * radius + clearance_m)
            total = spread + 2 * _leg_time(lift, max_accel_mps2, speed_room_mps) \
                + _leg_time(expansion * longest, max_accel_mps2, speed_room_mps)
            candidates.append((total, expansion, lift))
    for total, expansion, lift in sorted(candidates):
        wide_starts, wide_goals = expansion * starts, expansion * goals
        clearance = np.minimum.reduce([
            _clearance_translate(wide_starts, DIRECTIONS, lift),
            _clearance_shifted_segments(wide_starts, wide_goals, DIRECTIONS, lift),
            _clearance_translate(wide_goals, DIRECTIONS, lift),
        ])
        best = int(np.argmax(clearance))
        if clearance[best] >= clearance_m:
            if expansion > 1:
                clearance[best] = min(clearance[best], near_start, near_goal)
            return expansion, lift, DIRECTIONS[best], float(clearance[best])
    return None


def plan_safe_transition(t: float, start_offsets, slot_offsets, safety_distance_m: float,
                         max_accel_mps2: float, speed_room_mps: float = math.inf,
                         tracking_margin_m: float = 0.0, vertical_scale: float = 1.0) -> SafeTransition:
    """Assign by squared distance and plan the legs; check every condition of the proof.

    Parameters
    ----------
    t : float — s, when the transition starts
    start_offsets : (K, 3) — m, the followers' positions in the formation frame (leader at 0)
    slot_offsets : (M, 3) — m, the new formation's slots; with ``M < K`` the extra followers are
        spares and park above the formation (``slot_of`` -1); ``M > K`` leaves slots empty
    safety_distance_m : float — m, ``2R``
    max_accel_mps2 : float — m/s^2, the followers' limit (the profile uses ``ACCEL_SHARE`` of it)
    speed_room_mps : float — m/s, how much faster than the leader a follower may fly
    tracking_margin_m : float — m, plan for ``safety_distance_m + 2 · tracking_margin_m`` so that
        the proof still holds for tracking errors spread up to this margin (``tolerated_spread_m``)
    vertical_scale : float — the downwash metric's ``s`` (``safety.vertical_scale``): the plan is made
        in the scaled frame ``(x, y, z/s)``, where straight synchronised legs stay straight and
        synchronised and the proof holds for ``sqrt(Δx² + Δy² + (Δz/s)²)``; gaps, clearances and the
        lift are reported in that metric, waypoints and leg durations in the world

    Returns
    -------
    SafeTransition
        ``precondition_holds`` is True when starts and goals are ``2√2 R`` apart and every leg's
        segments clear the leader by ``2R``: then no two drones (the leader included) come closer
        than the safety distance on the planned references. Otherwise the plan is the direct one
        and the caller needs a fallback (the reactive layer).
    """
    if not (math.isfinite(tracking_margin_m) and tracking_margin_m >= 0):
        raise ValueError(f"tracking_margin_m: must be a finite number >= 0, got {tracking_margin_m!r}")
    if not (math.isfinite(vertical_scale) and vertical_scale > 0):
        raise ValueError(f"vertical_scale: must be a finite number > 0, got {vertical_scale!r}")
    metric = np.array([1.0, 1.0, 1.0 / vertical_scale])
    plan = _plan(t, np.asarray(start_offsets, float) * metric, np.asarray(slot_offsets, float) * metric,
                 safety_distance_m, max_accel_mps2, speed_room_mps, tracking_margin_m)
    if vertical_scale == 1.0:
        return plan
    waypoints = tuple(points / metric for points in plan.waypoints)
    durations = tuple(_leg_time(float(np.linalg.norm(b - a, axis=1).max()), max_accel_mps2, speed_room_mps)
                      for a, b in zip(waypoints, waypoints[1:]))
    return replace(plan, waypoints=waypoints, leg_durations_s=durations)


def _plan(t, start_offsets, slot_offsets, safety_distance_m, max_accel_mps2, speed_room_mps, tracking_margin_m):
    """:func:`plan_safe_transition` in the (scaled) frame where the metric is Euclidean."""
    kept_m, safety_distance_m = safety_distance_m, safety_distance_m + 2 * tracking_margin_m
    need = math.sqrt(2) * safety_distance_m  # 2√2 R
    n_slots = slot_offsets.shape[0]
    spares = start_offsets.shape[0] - n_slots
    targets = slot_offsets if spares <= 0 else np.vstack([slot_offsets, parking_offsets(slot_offsets, spares,
                                                                                           PARKING_SPACING * need)])
    result = assign(start_offsets, targets, objective="sum_squared")
    goals = targets[result.slot_of]
    slot_of = np.where(result.slot_of < n_slots, result.slot_of, -1)
    start_gap, goal_gap = _min_gap(start_offsets), _min_gap(goals)
    gaps_hold = min(start_gap, goal_gap) >= need * (1 - 1e-9)  # rounding of positions that sit exactly 2√2 R apart
    direct_clearance = leader_clearance(start_offsets, goals)
    common = dict(slot_of=slot_of, min_start_gap_m=start_gap, min_goal_gap_m=goal_gap,
                  safety_distance_m=float(kept_m))

    def leg(length):
        return _leg_time(length, max_accel_mps2, speed_room_mps)

    detour = None
    if gaps_hold and direct_clearance < safety_distance_m:
        detour = _detour(start_offsets, goals, safety_distance_m, max_accel_mps2, speed_room_mps)
    if detour is None:
        longest = float(np.linalg.norm(goals - start_offsets, axis=1).max())
        holds = gaps_hold and direct_clearance >= safety_distance_m
        return SafeTransition(t, (start_offsets, goals), (leg(longest),), route="direct", precondition_holds=holds,
                              min_leader_clearance_m=direct_clearance, **common)
    expansion, lift, direction, clearance = detour
    shift = lift * direction
    wide_starts, wide_goals = expansion * start_offsets, expansion * goals
    points = [start_offsets, wide_starts, wide_starts + shift, wide_goals + shift, wide_goals, goals]
    if expansion == 1.0:
        points = [start_offsets, start_offsets + shift, goals + shift, goals]
    durations = tuple(leg(float(np.linalg.norm(b - a, axis=1).max())) for a, b in zip(points, points[1:]))
    return SafeTransition(t, tuple(points), durations, route="lift" if expansion == 1.0 else "expand-lift",
                          precondition_holds=True, min_leader_clearance_m=clearance, lift_m=lift,
                          expansion=expansion, **common)
