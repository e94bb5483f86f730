"""Vertical landings at one speed, staggered so that no two running drones come too close.

``plan_landing(points, min_distance_m, velocity_mps, target_altitude_m, spindown_time_s)`` answers
Skybrush Studio's ``operations/plan-landing``: drone ``i`` hovers at ``points[i]`` until its start
time, descends straight down at ``velocity_mps`` to ``target_altitude_m`` and its motors run for
``spindown_time_s`` more; while the motors of two drones run they must stay ``min_distance_m``
apart (the plugin's ``plan_landing`` docstring, ``sbstudio/api/studio.py``).

**The schedule is exact.** Write ``H_i`` for a drone's height above the target altitude, ``L_i``
for its landing time and ``h`` for the horizontal distance of a pair. Drones ``h >= D`` apart
never come closer than ``D``. For a closer pair the vertical gap must stay ``c = √(D² − h²)``,
and since one speed keeps the gap of two descending drones constant, the pair is safe if and only
if the higher one (larger ``H``, ties by index) lands at least ``S + c / v`` after the lower one
(``S`` the spin-down): then its height above the target is at least the lower one's plus ``c``
until the lower one's motors stop; landing earlier puts it within ``c`` of the lower one during
that spin-down, and landing first would make them pass each other. These constraints form a
DAG ordered by height, so every drone's earliest landing time is its longest path
(``L_i = max(H_i / v, max over lower neighbours j of L_j + S + c_ij / v)``), computed in one
pass in height order: each drone lands as early as any safe schedule allows, so the whole
landing is as short as possible. A pair that already starts closer than ``D`` (vertical gap
``g < c``) is kept at least as far apart as it starts, with ``g`` in place of ``c``.

Times are continuous; the plugin rounds start times up and durations down to whole frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from swarmshape.shows.point_pairs import check_distinct, close_pairs

__all__ = ["LandingPlan", "plan_landing"]


@dataclass(frozen=True)
class LandingPlan:
    """Start times and durations of vertical landings, per drone.

    Attributes
    ----------
    start_times_s, durations_s : (N,) float64 ndarrays — s; drone ``i`` descends during
        ``[start, start + duration]``
    landing_times_s : (N,) float64 ndarray — s, ``start + duration``
    total_duration_s : float — s, the last landing (without its spin-down)
    close_pairs : int — pairs closer than ``min_distance_m`` horizontally (the ones scheduled)
    closer_at_start : int — of those, pairs that start closer than ``min_distance_m`` (kept at
        least as far apart as they start)
    """

    start_times_s: np.ndarray
    durations_s: np.ndarray
    landing_times_s: np.ndarray
    total_duration_s: float
    close_pairs: int
    closer_at_start: int

    def to_wire(self) -> dict:
        """The ``plan-landing`` answer as Skybrush Studio reads it, plus the total duration."""
        return {"version": 1, "start_times": self.start_times_s.tolist(), "durations": self.durations_s.tolist(),
                "total_duration": self.total_duration_s}


@njit(cache=True)
def _longest_path(order, offsets, lower, wait, earliest):
    """Landing times in height order: each after all its lower neighbours' plus their waits."""
    landing = earliest.copy()
    for v in order:
        for e in range(offsets[v], offsets[v + 1]):
            t = landing[lower[e]] + wait[e]
            if t > landing[v]:
                landing[v] = t
    return landing


def plan_landing(points, min_distance_m: float, velocity_mps: float, target_altitude_m: float = 0.0,
                 spindown_time_s: float = 5.0) -> LandingPlan:
    """Earliest safe start times of vertical landings at ``velocity_mps``.

    Parameters
    ----------
    points : (N, 3) array_like — m, where the drones hover; none below ``target_altitude_m``
    min_distance_m : float — m, > 0, kept between drones whose motors run
    velocity_mps : float — m/s, > 0, the descent speed
    target_altitude_m : float — m, where the drones land
    spindown_time_s : float — s, >= 0, motors run this long after touching down

    Returns
    -------
    LandingPlan

    Raises
    ------
    ValueError
        A bad shape or number, a repeated point, or a point below the target altitude (naming it).
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] == 0:
        raise ValueError(f"points: expected a non-empty (N, 3) array, got shape {points.shape}")
    for name, value, low in (("min_distance", min_distance_m, 0.0), ("velocity", velocity_mps, 0.0)):
        if not (np.isfinite(value) and value > low):
            raise ValueError(f"{name}: must be a finite number > 0, got {value}")
    if not (np.isfinite(spindown_time_s) and spindown_time_s >= 0):
        raise ValueError(f"spindown_time: must be a finite number >= 0, got {spindown_time_s}")
    if not np.isfinite(target_altitude_m):
        raise ValueError(f"target_altitude: must be finite, got {target_altitude_m}")
    if not np.isfinite(points).all():
        raise ValueError(f"points: point {int(np.argmin(np.isfinite(points).all(axis=1)))} is not finite")
    check_distinct(points, "points")
    height = points[:, 2] - target_altitude_m
    if (height < 0).any():
        k = int(np.argmin(height))
        raise ValueError(f"points: point {k} is {-height[k]:.3f} m below target_altitude {target_altitude_m:g} m")
    n = points.shape[0]
    first, second, horizontal = close_pairs(points, min_distance_m, horizontal=True)
    # the higher of each pair (larger height, then larger index) lands after the lower one
    first_higher = (height[first] > height[second]) | ((height[first] == height[second]) & (first > second))
    upper = np.where(first_higher, first, second)
    low = np.where(first_higher, second, first)
    needed = np.sqrt(np.maximum(min_distance_m**2 - horizontal**2, 0.0))
    gap = height[upper] - height[low]
    closer = gap < needed
    wait = spindown_time_s + np.minimum(needed, gap) / velocity_mps
    by_upper = np.argsort(upper, kind="stable")
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(upper, minlength=n), out=offsets[1:])
    order = np.lexsort((np.arange(n), height)).astype(np.int64)
    duration = height / velocity_mps
    landing = _longest_path(order, offsets, low[by_upper].astype(np.int64), wait[by_upper], duration)
    start = landing - duration
    return LandingPlan(start, duration, landing, float(landing.max()), int(first.size), int(closer.sum()))
