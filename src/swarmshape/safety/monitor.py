"""Safety monitor: closest approach, close pairs, speed, acceleration and altitude limits.

:class:`SafetyMonitor` is updated once per integration step with the whole swarm's ``(N, 3)``
arrays; speed, acceleration and altitude are checked at each update. Separation is checked
*continuously*: the updates are buffered and, once per interval (the simulation closes one every
control period; ``report`` closes the last), the exact closest approach of every candidate pair
along the piecewise-quadratic paths through the recorded states is found
(:mod:`swarmshape.safety.separation`), so a pair that touches between two samples is not missed.
Candidate pairs: all pairs up to ``PDIST_MAX_DRONES`` drones, beyond that a k-d tree
(``scipy.spatial.cKDTree``) query once per interval, O(N log N). Times are exact moments (the
closest approach, the first crossing of the safety distance), not sample times.

Separation is measured in the downwash metric ``sqrt(Δx² + Δy² + (Δz/s)²)`` (``vertical_scale``
``s``: the safety region an ellipsoid ``s`` times as tall as it is wide; 1, the default, is the
Euclidean distance): the monitor checks the paths in the scaled frame ``(x, y, z/s)``, where quadratic
paths stay quadratic. Distances it reports are in that metric; places (``where_m``) in the world.

A drone with a non-finite position fails the separation check (it is reported with the first
time it happened) and is left out of the distances, which NaN would otherwise hide.

Lost drones (not ``active``: falling, or at rest on the ground) stay in the checks that concern
the drones still flying: their closest approach to a flying drone is checked continuously like
any pair and reported apart (``falling`` in the report, its own check ``separation_falling``,
which fails the verdict when a lost drone passes closer than the safety distance to a flying one),
and their altitude counts in the altitude floor and ceiling. Speed and acceleration limits are the
flying vehicles' (a falling drone is not commanded), and two lost drones are no pair to check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from swarmshape.safety.separation import excursion_bound, interval_closest

__all__ = ["SafetyLimits", "SafetyMonitor", "PDIST_MAX_DRONES"]

PDIST_MAX_DRONES = 400  # above this, a k-d tree picks the candidate pairs instead of all pairs
MAX_INTERVAL_STEPS = 64  # an interval is checked at least every this many updates
#: m: the floor and ceiling checks allow the barrier filter's own rounding (it holds walls to 1 nm,
#: swarmshape.safety.barrier_kernels.TOLERANCE_M, and positions round in the integration): drones the
#: paper's law pressed onto the floor sat up to 1.002 nm under it (200 seeds of Experiment 1)
ALTITUDE_TOLERANCE_M = 1e-6


@dataclass(frozen=True)
class SafetyLimits:
    """Limits a run is checked against; ``None`` means not checked.

    distance_m : minimum separation of any two drones, m (in the downwash metric)
    max_speed_mps : m/s;  max_accel_mps2 : m/s^2;  min_altitude_m, max_altitude_m : z, m
    vertical_scale : the ratio of the vertical to the horizontal safety radius (module docstring)
    """

    distance_m: float
    max_speed_mps: float | None = None
    max_accel_mps2: float | None = None
    min_altitude_m: float | None = None
    max_altitude_m: float | None = None
    vertical_scale: float = 1.0


class SafetyMonitor:
    """Running safety figures of one simulation (drone ids are indices into the swarm arrays)."""

    def __init__(self, n: int, limits: SafetyLimits, ground_z_m: float | None = None):
        self.n, self.limits, self.ground_z_m = n, limits, ground_z_m
        self.min_separation_m, self.min_separation_at_s = math.inf, math.nan
        self.closest_pair = (-1, -1)
        self.pairs: dict[tuple[int, int], dict] = {}
        self.non_finite: dict | None = None  # first step with a non-finite position: time and drones
        self._all_ids = np.arange(n)
        self._metric = np.array([1.0, 1.0, 1.0 / limits.vertical_scale])  # separation in the scaled frame
        self._samples: list = []  # (t, ids, position, velocity) of the open interval
        self._flying = None  # (K,) bool over the open interval's ids: the drones flying (None: all)
        self._triu = None
        # lost drones against flying ones: the closest approach, its time and pair, the close pairs
        self.lost = np.zeros(n, dtype=bool)
        self.on_ground = 0
        self.falling = {"min_m": math.inf, "at_s": math.nan, "pair": (-1, -1), "pairs": {}}
        self.worst = {"speed": (0.0, math.nan, -1), "accel": (0.0, math.nan, -1),
                      "low": (math.inf, math.nan, -1), "high": (-math.inf, math.nan, -1)}

    def update(self, t: float, position, velocity, accel, active=None):
        """Record one step. ``active`` (N,) bool selects the drones still flying (default all); the
        others are lost drones, checked against the flying ones and for altitude (module docstring)."""
        ids = self._all_ids
        finite = np.isfinite(position).all(axis=1)
        if not finite.all():  # a drone whose position is unknown cannot be shown to be apart
            flown = finite if active is None else finite | ~np.asarray(active, bool)
            if self.non_finite is None and not flown.all():
                self.non_finite = {"at_s": t, "drones": ids[~flown].tolist()}
            ids, position, velocity, accel = ids[finite], position[finite], velocity[finite], accel[finite]
        flying = None
        if active is not None:
            flying = np.asarray(active, bool)[ids]
            self.lost[ids[~flying]] = True
            if self.ground_z_m is not None:
                self.on_ground = int(np.count_nonzero(position[~flying, 2] <= self.ground_z_m))
        self._buffer_sample(t, ids, position * self._metric, velocity * self._metric, flying)
        moving = slice(None) if flying is None else flying
        self._extreme("speed", t, np.sqrt(np.einsum("ij,ij->i", velocity[moving], velocity[moving])), ids[moving],
                      np.argmax)
        self._extreme("accel", t, np.sqrt(np.einsum("ij,ij->i", accel[moving], accel[moving])), ids[moving], np.argmax)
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

    def _buffer_sample(self, t, ids, position, velocity, flying=None):
        """Add a sample to the open interval. A sample at the time of the last one replaces it
        (the interval was ended there by :meth:`end_interval`, and the drones may have changed);
        a change of the drones (or of who flies) within an interval closes it for the drones of both first."""
        samples = self._samples
        if samples and samples[-1][0] == t:
            samples.pop()
        changed = samples and not np.array_equal(samples[0][1], ids)
        if samples and not changed and not _same_mask(self._flying, flying):
            self._samples.append((t, ids, np.array(position, float), np.array(velocity, float)))
            self.close_interval()
            self._samples = []
        elif changed:
            both = np.intersect1d(samples[0][1], ids)
            if both.size:
                keep_old = np.isin(samples[0][1], both)
                keep_new = np.isin(ids, both)
                self._samples = [(ts, both, p[keep_old], v[keep_old]) for ts, _, p, v in samples]
                self._samples.append((t, both, position[keep_new], velocity[keep_new]))
                if self._flying is not None:
                    self._flying = self._flying[keep_old]
                self.close_interval()
            self._samples = []
        if not self._samples:
            self._flying = None if flying is None or flying.all() else flying.copy()
        self._samples.append((t, ids, np.array(position, float), np.array(velocity, float)))
        if len(self._samples) > MAX_INTERVAL_STEPS:
            self.close_interval()

    def end_interval(self, t: float, position, velocity):
        """End the open interval at ``t`` with the swarm's (N, 3) state then, for the drones the
        interval holds, and check it (the simulation calls this at every control step, before a
        fault may change who flies)."""
        if self._samples and t > self._samples[-1][0]:
            ids = self._samples[0][1]
            self._samples.append((t, ids, np.array(position[ids], float) * self._metric,
                                  np.array(velocity[ids], float) * self._metric))
        self.close_interval()

    def close_interval(self):
        """Check the buffered interval's separation continuously; keep its last sample as the
        next interval's first."""
        samples = self._samples
        if not samples:
            return
        ids = samples[0][1]
        if ids.size >= 2:
            self._separation(samples, ids)
        self._samples = [samples[-1]]

    def _separation(self, samples, ids):
        times = np.array([s[0] for s in samples])
        positions = np.stack([s[2] for s in samples])
        velocities = np.stack([s[3] for s in samples[:-1]]) if len(samples) > 1 else np.zeros((0, ids.size, 3))
        dts = np.diff(times)
        if dts.size == 0:  # one sample: a point check, as a degenerate step of zero motion
            positions, velocities, dts = np.stack([positions[0], positions[0]]), np.zeros((1, ids.size, 3)), np.ones(1)
            times = np.array([times[0], times[0] + 1.0])
        single = len(samples) == 1
        flying = self._flying
        if flying is None:
            self._flying_pairs(times, positions, velocities, dts, ids, single)
            return
        fly, fall = np.nonzero(flying)[0], np.nonzero(~flying)[0]
        if fly.size >= 2:  # the flying drones alone, as if the lost ones were not there
            self._flying_pairs(times, positions[:, fly], velocities[:, fly], dts, ids[fly], single)
        if fly.size and fall.size:
            self._falling_pairs(times, positions, velocities, dts, ids, fly, fall, single)

    def _flying_pairs(self, times, positions, velocities, dts, ids, single):
        reach = excursion_bound(positions, velocities, dts)
        pairs = self._candidates(positions, reach, ids.size)
        if pairs.shape[0] == 0:
            return
        best, a, b, step, tau, close = interval_closest(positions, velocities, dts, pairs, self.limits.distance_m,
                                                        self.min_separation_m, reach)
        if a >= 0 and best < self.min_separation_m:
            when = times[0] if single else times[step] + min(tau, times[step + 1] - times[step])
            self.min_separation_m, self.min_separation_at_s = float(best), float(when)
            self.closest_pair = tuple(sorted((int(ids[a]), int(ids[b]))))
        for row in close:
            self._close_pair(self.pairs, single, ids, positions, velocities, dts, times, row)

    def _falling_pairs(self, times, positions, velocities, dts, ids, fly, fall, single):
        """Every lost drone against every flying one (a k-d tree of the flying drones beyond
        ``PDIST_MAX_DRONES`` drones: the pairs within reach of the closest such distance so far)."""
        record, safety = self.falling, self.limits.distance_m
        reach = excursion_bound(positions, velocities, dts)
        if ids.size <= PDIST_MAX_DRONES:
            pairs = np.column_stack([np.repeat(fall, fly.size), np.tile(fly, fall.size)]).astype(np.int64)
        else:
            flying_tree, start = cKDTree(positions[0, fly]), positions[0, fall]
            nearest = float(flying_tree.query(start, k=1)[0].min())
            radius = max(safety, min(record["min_m"], nearest)) + reach[fly].max() + reach[fall].max() + 1e-9
            near = cKDTree(start).sparse_distance_matrix(flying_tree, radius, output_type="ndarray")
            pairs = np.column_stack([fall[near["i"]], fly[near["j"]]]).astype(np.int64)
        if pairs.shape[0] == 0:
            return
        best, a, b, step, tau, close = interval_closest(positions, velocities, dts, pairs, safety, record["min_m"],
                                                        reach)
        if a >= 0 and best < record["min_m"]:
            when = times[0] if single else times[step] + min(tau, times[step + 1] - times[step])
            record.update(min_m=float(best), at_s=float(when), pair=tuple(sorted((int(ids[a]), int(ids[b])))))
        for row in close:
            self._close_pair(record["pairs"], single, ids, positions, velocities, dts, times, row)

    def _candidates(self, positions, reach, n):
        if n <= PDIST_MAX_DRONES:
            if self._triu is None or self._triu[0] != n:
                self._triu = (n, np.column_stack(np.triu_indices(n, 1)).astype(np.int64))
            return self._triu[1]
        start = positions[0]
        tree = cKDTree(start)
        reach = float(reach.max()) if reach.size else 0.0
        threshold = max(self.limits.distance_m, self.min_separation_m)
        if not np.isfinite(threshold):  # nothing measured yet: the nearest neighbours bound it
            threshold = max(self.limits.distance_m, float(tree.query(start, k=2)[0][:, 1].min()))
        return tree.query_pairs(threshold + 2 * reach + 1e-9, output_type="ndarray").astype(np.int64)

    def _close_pair(self, pairs, single, ids, positions, velocities, dts, times, row):
        """Keep in ``pairs`` the closest moment (and the first under the distance) of one close row of
        :func:`~swarmshape.safety.separation.interval_closest`."""
        i, j, gap, step_min, tau_min, step_first, tau_first = int(row[0]), int(row[1]), float(row[2]), int(row[3]), \
            float(row[4]), int(row[5]), float(row[6])
        a, b = int(ids[i]), int(ids[j])
        key = (min(a, b), max(a, b))

        def where(step, tau):
            point = lambda k: positions[step, k] + velocities[step, k] * tau + 0.5 * tau * tau * (  # noqa: E731
                2 * (positions[step + 1, k] - positions[step, k] - velocities[step, k] * dts[step]) / dts[step] ** 2)
            return ((point(i) + point(j)) / 2 / self._metric).tolist()  # in the world

        at_min = times[0] if single else times[step_min] + tau_min
        first = times[0] if single else times[step_first] + tau_first
        record = pairs.get(key)
        if record is None or gap < record["min_distance_m"]:
            pairs[key] = {"drones": list(key), "first_at_s": float(first) if record is None else record["first_at_s"],
                          "min_distance_m": gap, "min_at_s": float(at_min),
                          "where_m": where(step_min, 0.0 if single else tau_min)}

    def report(self) -> dict:
        """The ``safety`` section of ``summary.json``: figures, and pass/fail per limit (closes
        the open interval first)."""
        self.close_interval()
        limits = self.limits
        speed, accel, low, high = (self.worst[k] for k in ("speed", "accel", "low", "high"))
        checks = {"separation": self.min_separation_m >= limits.distance_m and self.non_finite is None}
        if limits.max_speed_mps is not None:
            checks["speed"] = speed[0] <= limits.max_speed_mps * (1 + 1e-9)
        if limits.max_accel_mps2 is not None:
            checks["acceleration"] = accel[0] <= limits.max_accel_mps2 * (1 + 1e-9)
        if limits.min_altitude_m is not None:
            checks["altitude_floor"] = low[0] >= limits.min_altitude_m - ALTITUDE_TOLERANCE_M
        if limits.max_altitude_m is not None:
            checks["altitude_ceiling"] = high[0] <= limits.max_altitude_m + ALTITUDE_TOLERANCE_M
        closest = sorted(self.pairs.values(), key=lambda r: r["min_distance_m"])
        falling = None
        if self.lost.any():  # lost drones against the flying ones, apart from the flying pairs (never left out)
            record = self.falling
            checks["separation_falling"] = record["min_m"] >= limits.distance_m
            falling = {"ground_z_m": self.ground_z_m, "lost_drones": np.nonzero(self.lost)[0].tolist(),
                       "on_ground": self.on_ground, "min_separation_m": record["min_m"],
                       "min_separation_at_s": record["at_s"], "closest_pair": list(record["pair"]),
                       "close_pairs": len(record["pairs"]),
                       "closest_pairs": sorted(record["pairs"].values(), key=lambda r: r["min_distance_m"])[:20]}
        report = {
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
        if falling is not None:
            report["falling"] = falling
        return report

    def close_pairs(self) -> np.ndarray:
        self.close_interval()
        return np.array(sorted(self.pairs), dtype=np.int64).reshape(-1, 2)


def _same_mask(a, b) -> bool:
    """Whether two ``flying`` masks (None: all fly) say the same."""
    if a is None or b is None:
        return (a is None or a.all()) and (b is None or b.all())
    return a.shape == b.shape and bool(np.array_equal(a, b))
