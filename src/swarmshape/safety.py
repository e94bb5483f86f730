"""Safety monitor: closest approach, close pairs, speed, acceleration and altitude limits.

:class:`SafetyMonitor` is updated once per integration step with the whole swarm's ``(N, 3)``
arrays. A drone with a non-finite position fails the separation check (it is reported with the
first time it happened) and is left out of the distances, which NaN would otherwise hide. Distances come from a compiled all-pairs loop for small swarms and from a k-d tree
(``scipy.spatial.cKDTree``) above ``PDIST_MAX_DRONES``; nothing loops over drones in Python
except over the (rare) pairs that are actually closer than the safety distance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

__all__ = ["SafetyLimits", "SafetyMonitor", "PDIST_MAX_DRONES"]

PDIST_MAX_DRONES = 400  # above this, a k-d tree finds close pairs faster than all distances


@njit(cache=True, inline="always")
def _squared_gap(position, i, j):
    dx = position[i, 0] - position[j, 0]
    dy = position[i, 1] - position[j, 1]
    dz = position[i, 2] - position[j, 2]
    return dx * dx + dy * dy + dz * dz


@njit(cache=True)
def _all_pairs(position, safety):
    """Closest pair and every pair closer than ``safety`` by checking all pairs (small swarms).

    Returns ``(distance, i, j, close)`` with ``close`` a (P, 3) array of ``i, j, distance``. A
    first pass finds the closest pair and counts the close ones (usually none), a second pass,
    only when there are some, fills them in: no per-step allocation of all pair distances.
    """
    n = position.shape[0]
    best, best_i, best_j = np.inf, -1, -1
    count = 0
    limit = safety * safety
    for i in range(n):
        for j in range(i + 1, n):
            d2 = _squared_gap(position, i, j)
            if d2 < best:
                best, best_i, best_j = d2, i, j
            if d2 < limit:
                count += 1
    close = np.empty((count, 3))
    k = 0
    for i in range(n if count else 0):
        for j in range(i + 1, n):
            d2 = _squared_gap(position, i, j)
            if d2 < limit:
                close[k, 0], close[k, 1], close[k, 2] = i, j, np.sqrt(d2)
                k += 1
    return np.sqrt(best), best_i, best_j, close


@dataclass(frozen=True)
class SafetyLimits:
    """Limits a run is checked against; ``None`` means not checked.

    distance_m : minimum separation of any two drones, m
    max_speed_mps : m/s;  max_accel_mps2 : m/s^2;  min_altitude_m, max_altitude_m : z, m
    """

    distance_m: float
    max_speed_mps: float | None = None
    max_accel_mps2: float | None = None
    min_altitude_m: float | None = None
    max_altitude_m: float | None = None


class SafetyMonitor:
    """Running safety figures of one simulation (drone ids are indices into the swarm arrays)."""

    def __init__(self, n: int, limits: SafetyLimits):
        self.n, self.limits = n, limits
        self.min_separation_m, self.min_separation_at_s = math.inf, math.nan
        self.closest_pair = (-1, -1)
        self.pairs: dict[tuple[int, int], dict] = {}
        self.non_finite: dict | None = None  # first step with a non-finite position: time and drones
        self.worst = {"speed": (0.0, math.nan, -1), "accel": (0.0, math.nan, -1),
                      "low": (math.inf, math.nan, -1), "high": (-math.inf, math.nan, -1)}

    def update(self, t: float, position, velocity, accel, active=None):
        """Record one step. ``active`` (N,) bool selects the drones still flying (default all)."""
        if active is None:
            ids = np.arange(self.n)
        else:
            ids = np.nonzero(active)[0]
            position, velocity, accel = position[ids], velocity[ids], accel[ids]
        finite = np.isfinite(position).all(axis=1)
        if not finite.all():  # a drone whose position is unknown cannot be shown to be apart
            if self.non_finite is None:
                self.non_finite = {"at_s": t, "drones": ids[~finite].tolist()}
            ids, position, velocity, accel = ids[finite], position[finite], velocity[finite], accel[finite]
        if ids.size >= 2:
            self._separation(t, position, ids)
        self._extreme("speed", t, np.sqrt(np.einsum("ij,ij->i", velocity, velocity)), ids, np.argmax)
        self._extreme("accel", t, np.sqrt(np.einsum("ij,ij->i", accel, accel)), ids, np.argmax)
        self._extreme("low", t, position[:, 2], ids, np.argmin)
        self._extreme("high", t, position[:, 2], ids, np.argmax)

    def _extreme(self, key, t, values, ids, pick):
        if values.size == 0:
            return
        k = int(pick(values))
        value = float(values[k])
        better = value > self.worst[key][0] if pick is np.argmax else value < self.worst[key][0]
        if better:
            self.worst[key] = (value, t, int(ids[k]))

    def _separation(self, t, position, ids):
        safety = self.limits.distance_m
        if ids.size <= PDIST_MAX_DRONES:
            closest, a, b, close = _all_pairs(np.ascontiguousarray(position), safety)
            pair = (int(ids[a]), int(ids[b]))
            found = ((ids[int(i)], ids[int(j)], d) for i, j, d in close)
        else:
            tree = cKDTree(position)
            nearest, index = tree.query(position, k=2)
            k = int(np.argmin(nearest[:, 1]))
            closest, pair = float(nearest[k, 1]), tuple(sorted((int(ids[k]), int(ids[index[k, 1]]))))
            local = tree.query_pairs(safety, output_type="ndarray") if closest < safety else np.empty((0, 2), int)
            gaps = np.linalg.norm(position[local[:, 0]] - position[local[:, 1]], axis=1) if local.size else []
            found = ((ids[a], ids[b], d) for (a, b), d in zip(local, gaps))
        if closest < self.min_separation_m:
            self.min_separation_m, self.min_separation_at_s, self.closest_pair = closest, t, pair
        found = list(found)
        lookup = {int(d): k for k, d in enumerate(ids)} if found and ids.size != self.n else None
        for a, b, gap in found:
            a, b = int(min(a, b)), int(max(a, b))
            record = self.pairs.get((a, b))
            if record is None or gap < record["min_distance_m"]:
                la, lb = (a, b) if lookup is None else (lookup[a], lookup[b])
                where = ((position[la] + position[lb]) / 2).tolist()
                first = t if record is None else record["first_at_s"]
                self.pairs[(a, b)] = {"drones": [a, b], "first_at_s": first, "min_distance_m": float(gap),
                                      "min_at_s": t, "where_m": where}

    def report(self) -> dict:
        """The ``safety`` section of ``summary.json``: figures, and pass/fail per limit."""
        limits = self.limits
        speed, accel, low, high = (self.worst[k] for k in ("speed", "accel", "low", "high"))
        checks = {"separation": self.min_separation_m >= limits.distance_m and self.non_finite is None}
        if limits.max_speed_mps is not None:
            checks["speed"] = speed[0] <= limits.max_speed_mps * (1 + 1e-9)
        if limits.max_accel_mps2 is not None:
            checks["acceleration"] = accel[0] <= limits.max_accel_mps2 * (1 + 1e-9)
        if limits.min_altitude_m is not None:
            checks["altitude_floor"] = low[0] >= limits.min_altitude_m
        if limits.max_altitude_m is not None:
            checks["altitude_ceiling"] = high[0] <= limits.max_altitude_m
        closest = sorted(self.pairs.values(), key=lambda r: r["min_distance_m"])
        return {
            "passed": all(checks.values()),
            "checks": checks,
            "limits": {k: v for k, v in vars(limits).items()},
            "min_separation_m": self.min_separation_m,
            "min_separation_at_s": self.min_separation_at_s,
            "closest_pair": list(self.closest_pair),
            "non_finite_position": self.non_finite,
            "close_pairs": len(self.pairs),
            "closest_pairs": closest[:20],
            "max_speed": {"value_mps": speed[0], "at_s": speed[1], "drone": speed[2]},
            "max_accel": {"value_mps2": accel[0], "at_s": accel[1], "drone": accel[2]},
            "min_altitude": {"value_m": low[0], "at_s": low[1], "drone": low[2]},
            "max_altitude": {"value_m": high[0], "at_s": high[1], "drone": high[2]},
        }

    def close_pairs(self) -> np.ndarray:
        return np.array(sorted(self.pairs), dtype=np.int64).reshape(-1, 2)
