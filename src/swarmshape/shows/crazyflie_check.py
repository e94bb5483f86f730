"""The scaled show checked against the Crazyflie: collision in continuous time, speed, acceleration, tilt.

The check, in the room frame (m, s; z up):

* **collision** — each Crazyflie is the firmware's collision ellipsoid, radii (0.3, 0.3, 0.9) m
  by default (``ellipsoidRadii`` in ``src/modules/src/collision_avoidance.c`` of
  github.com/bitcraze/crazyflie-firmware; tall for the downwash). Two drones collide when their
  ellipsoids overlap: with ``r`` the radii and ``d`` the offset between centres,
  ``‖d / r‖ < 2`` (the firmware's buffered Voronoi cells keep each drone one such unit from the
  bisector, so centres 0.6 m apart side by side, 1.8 m one above the other). The polynomials
  are sampled at the recorded times; between two samples ``δ`` apart each drone stays within
  ``A δ² / 8`` of its chord (``A`` its certified peak acceleration), so the chords' closest
  approach less both margins is a certified lower bound over continuous time; intervals where
  it is under 2 but the chord plus the margins is not are checked again on 16 sub-chords of the
  polynomials. Candidate pairs come from a k-d tree per sample, its radius covering every pair
  that could come that close before the next sample.
* **speed, acceleration, tilt** — the largest norm of the first and second derivatives, bounded
  over continuous time (:func:`~swarmshape.shows.crazyflie.derivative_peaks`); tilt is the angle
  between ``a + g ẑ`` and ``ẑ`` (the thrust direction the acceleration needs), bounded the same
  way. A drone before its trajectory starts or after it ends holds its end point (the
  high-level commander's behaviour), so a drone lost in the run still occupies the room.

Reported: certified upper bounds of speed, acceleration and tilt; for the closest approach, the
distance the polynomials reach at the worst moment found. A pair the bound cannot clear counts
as a collision even if the distance reached is (just) enough.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from swarmshape.model import GRAVITY_MPS2
from swarmshape.shows.crazyflie import (Poly7Fit, Poly7Table, derivative_peaks, derivative_samples, piece_grid,
                                        segment_argmax)

__all__ = ["CrazyflieLimits", "CRAZYFLIE_LIMITS", "Peak", "ClosestApproach", "Breach", "Violation", "FlightCheck",
           "check_flights"]

GRID_PER_SAMPLE = 4  # polynomial grid points per recorded interval, for the peaks
NAMED = 3  # drones (or pairs) named per kind of violation
MAX_CANDIDATES = 4_000_000  # close pairs listed for the collision check, over all frames


@dataclass(frozen=True)
class CrazyflieLimits:
    """What a Crazyflie 2.x flying a Crazyswarm2 trajectory can do (room frame, m, s, degrees).

    ``ellipsoid_radii_m``: the firmware's default collision ellipsoid (``colAv.ellipsoidX/Y/Z``,
    ``collision_avoidance.c``): radii x, y, z of each drone's volume. ``max_speed_mps`` 1.0: the
    default PID position controller commands at most ``PID_POS_VEL_{X,Y,Z}_MAX`` = 1 m/s
    (``platform_defaults_cf2.h``). ``max_acceleration_mps2`` 2.0: the figure Crazyswarm's author
    gives for planning Crazyflie trajectories ("2 m/s² and 0.5 m/s, pretty conservative",
    github.com/orgs/bitcraze/discussions/23). ``max_tilt_deg`` 20: the velocity controller's
    roll and pitch limit ``PID_VEL_ROLL_MAX`` / ``PID_VEL_PITCH_MAX`` (``platform_defaults_cf2.h``).
    """

    ellipsoid_radii_m: tuple = (0.3, 0.3, 0.9)
    max_speed_mps: float = 1.0
    max_acceleration_mps2: float = 2.0
    max_tilt_deg: float = 20.0

    def __post_init__(self):
        radii = tuple(float(r) for r in np.ravel(self.ellipsoid_radii_m))
        if len(radii) != 3 or not all(r > 0 and math.isfinite(r) for r in radii):
            raise ValueError(f"ellipsoid_radii_m: need three positive radii in metres, got {self.ellipsoid_radii_m!r}")
        object.__setattr__(self, "ellipsoid_radii_m", radii)
        for name in ("max_speed_mps", "max_acceleration_mps2"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name}: must be a positive number, got {value!r}")
        if not 0 < self.max_tilt_deg < 90:
            raise ValueError(f"max_tilt_deg: must be between 0 and 90 degrees, got {self.max_tilt_deg!r}")

    def describe(self) -> str:
        x, y, z = self.ellipsoid_radii_m
        return (f"collision ellipsoid radii {x:g} x {y:g} x {z:g} m, speed {self.max_speed_mps:g} m/s, "
                f"acceleration {self.max_acceleration_mps2:g} m/s², tilt {self.max_tilt_deg:g}°")


CRAZYFLIE_LIMITS = CrazyflieLimits()


@dataclass(frozen=True)
class Peak:
    """The largest ``value`` of one quantity (m/s, m/s² or degrees) over every drone: which
    ``drone`` and at what ``time_s`` (s from the show's start; the sampled maximum's time)."""

    value: float
    drone: int
    time_s: float


@dataclass(frozen=True)
class ClosestApproach:
    """Two ``drones`` at ``time_s``, ``distance_m`` apart (centres, m), where their ellipsoids
    would just touch at ``required_m`` in that direction."""

    drones: tuple
    time_s: float
    distance_m: float
    required_m: float

    @property
    def clearance(self) -> float:
        """``distance_m / required_m``: at least 1 when the ellipsoids stay apart."""
        return self.distance_m / self.required_m


@dataclass(frozen=True)
class Breach:
    """One drone (or pair) over a limit: ``value`` against ``limit`` at ``time_s``."""

    drones: tuple
    time_s: float
    value: float
    limit: float


@dataclass(frozen=True)
class Violation:
    """One kind of limit broken (``collision``, ``speed``, ``acceleration``, ``tilt``): ``count``
    drones (pairs, for collisions) break it; ``worst`` names up to three, worst first. Not
    ``complete``: the show was too tightly packed to list every close pair (``count`` at least)."""

    kind: str
    count: int
    worst: tuple
    complete: bool = True

    def describe(self) -> str:
        if not self.complete:
            return (f"collision: {'at least ' + str(self.count) if self.count else 'not ruled out for'} pairs of "
                    f"drones; over {MAX_CANDIDATES:,} pairs come within reach of each other, too many to check"
                    + "".join(
                        f"; drones {b.drones[0]} and {b.drones[1]} at {b.time_s:.2f} s ({_length(b.value)} apart)"
                        for b in self.worst))
        if self.kind == "collision":
            named = ", ".join(f"drones {b.drones[0]} and {b.drones[1]} at {b.time_s:.2f} s "
                              f"({_length(b.value)} apart, their ellipsoids need {_length(b.limit)}"
                              + ("; too close to certify" if b.value >= b.limit else "") + ")" for b in self.worst)
            return f"collision: {self.count} pair{'s' * (self.count != 1)} of drones; {named}"
        unit = _UNITS[self.kind]
        named = ", ".join(f"drone {b.drones[0]} at {b.time_s:.2f} s ({b.value:.3g}{unit})" for b in self.worst)
        return (f"{self.kind}: {self.count} drone{'s' * (self.count != 1)} over {self.worst[0].limit:g}{unit}; "
                f"{named}")


_UNITS = {"speed": " m/s", "acceleration": " m/s²", "tilt": "°"}


@dataclass(frozen=True)
class FlightCheck:
    """The check of a scaled show against ``limits``: the ``closest`` approach (None with fewer
    than two drones), the peak ``speed``, ``acceleration`` and ``tilt``, and the ``violations``."""

    limits: CrazyflieLimits
    closest: ClosestApproach | None
    speed: Peak
    acceleration: Peak
    tilt: Peak
    violations: tuple

    @property
    def flyable(self) -> bool:
        return not self.violations

    def describe(self) -> str:
        unchecked = any(not v.complete for v in self.violations)
        closest = (("closest approach not checked" if unchecked else "no pair of drones") if self.closest is None else
                   f"closest approach {_length(self.closest.distance_m)} (drones {self.closest.drones[0]} and "
                   f"{self.closest.drones[1]} at {self.closest.time_s:.2f} s; their ellipsoids need "
                   f"{_length(self.closest.required_m)})")
        peaks = ", ".join(f"max {name} {peak.value:.3g}{_UNITS[name]} (drone {peak.drone} at {peak.time_s:.2f} s)"
                          for name, peak in (("speed", self.speed), ("acceleration", self.acceleration),
                                             ("tilt", self.tilt)))
        return f"scaled show: {closest}, {peaks}"


def _length(metres: float) -> str:
    if metres < 0.01:
        return f"{metres * 1000:.2g} mm"
    return f"{metres * 100:.3g} cm" if metres < 1 else f"{metres:.3g} m"


def _drone_peaks(fits, start_s, step_s):
    """Per drone (M,): ``{name: (certified peak, time of its sampled maximum (s, show time))}`` for
    speed, acceleration and tilt (rad), from all pieces of all drones at once."""
    pieces = np.array([len(fit.durations) for fit in fits])
    every = Poly7Fit(np.concatenate([f.durations for f in fits]), np.concatenate([f.coefficients for f in fits]), 0.0)
    grid = piece_grid(every, step_s)
    within = np.concatenate([np.concatenate([[0.0], np.cumsum(f.durations)[:-1]]) for f in fits])
    time = (np.repeat(np.asarray(start_s, float), pieces) + within)[grid.piece] + grid.local_s
    peaks = derivative_peaks(every, grid, orders=(1, 2, 4))
    acceleration = derivative_samples(every, grid, 2)
    tilt = np.arctan2(np.linalg.norm(acceleration[:, :2], axis=1), acceleration[:, 2] + GRAVITY_MPS2)
    margin = peaks[4][1] * grid.step_s ** 2 / 8  # acceleration's distance to its chord between grid points
    room = GRAVITY_MPS2 - peaks[2][0]  # |a + g ẑ| along the chord is at least this
    tilt_at = segment_argmax(tilt, grid.starts)
    tilt_bound = np.minimum(np.pi, tilt[tilt_at] + np.where(
        margin < room, np.arcsin(np.clip(margin / np.maximum(room, 1e-12), 0, 1)), np.pi))
    first_piece = np.concatenate([[0], np.cumsum(pieces)[:-1]])
    found = {}
    for name, bound, at in (("speed", peaks[1][1], peaks[1][2]), ("acceleration", peaks[2][1], peaks[2][2]),
                            ("tilt", tilt_bound, tilt_at)):
        worst = segment_argmax(bound, first_piece)
        found[name] = (bound[worst], time[at][worst])
    return found


def _limit_violations(peaks, drones, limits) -> list:
    limit_of = {"speed": limits.max_speed_mps, "acceleration": limits.max_acceleration_mps2,
                "tilt": limits.max_tilt_deg}
    found = []
    for name, (values, times) in peaks.items():
        values = np.degrees(values) if name == "tilt" else values
        over = np.nonzero(values > limit_of[name])[0]
        if over.size:
            order = over[np.argsort(-values[over])][:NAMED]
            found.append(Violation(name, int(over.size), tuple(
                Breach((int(drones[k]),), float(times[k]), float(values[k]), limit_of[name]) for k in order)))
    return found


def _candidate_pairs(stretched, chord_error):
    """(frame, i, j) of every pair that could come within max(closest sampled, 2) (ellipsoid units)
    during the interval after each frame (a k-d tree per frame), and whether all were listed
    (at most ``MAX_CANDIDATES``: a show packed tighter stops there)."""
    frames, drones = stretched.shape[:2]
    sampled = min(float(cKDTree(points).query(points, k=2)[0][:, 1].min()) for points in stretched)
    moves = np.linalg.norm(np.diff(stretched, axis=0), axis=2).max(axis=1) if frames > 1 else np.zeros(1)
    found, total = [np.zeros((0, 3), int)], 0
    for k in range(max(frames - 1, 1)):
        radius = max(sampled, 2.0) + 4 * chord_error[k] + 2 * moves[k] + 1e-9
        tree = cKDTree(stretched[k])
        total += (int(tree.count_neighbors(tree, radius)) - drones) // 2
        if total > MAX_CANDIDATES:
            return np.concatenate(found), False
        pairs = tree.query_pairs(radius, output_type="ndarray")
        found.append(np.column_stack([np.full(len(pairs), k), pairs]))
    return np.concatenate(found).astype(int), True


def _chord_lower(start, end, margin):
    """Closest approach to 0 of the straight chords from ``start`` to ``end`` (..., 3) less
    ``margin``: (lower bound, fraction of the chord where it is)."""
    motion = end - start
    squared = np.einsum("...a,...a->...", motion, motion)
    fraction = np.clip(-np.einsum("...a,...a->...", start, motion) / np.where(squared > 0, squared, 1.0), 0.0, 1.0)
    return np.linalg.norm(start + fraction[..., None] * motion, axis=-1) - margin, fraction


def _collisions(time_s, table, accel_bound, drones, limits):
    """The closest approach and the collision violation (or None) of the drones in ``table``
    sampled at ``time_s`` (T,) s, each within ``accel_bound`` (M,) m/s², in the ellipsoid metric."""
    radii = np.asarray(limits.ellipsoid_radii_m)
    stretched = table.at(np.arange(len(drones))[None, :], time_s[:, None]) / radii  # (T, M, 3)
    step = np.diff(time_s) if len(time_s) > 1 else np.zeros(1)
    candidates, complete = _candidate_pairs(stretched, accel_bound.max() * step ** 2 / 8 / radii.min())
    frame, i, j = candidates.T
    if not frame.size:  # packed so tight that even the first frame has too many pairs to list
        return None, Violation("collision", 0, (), complete=False)
    later, step = np.minimum(frame + 1, len(time_s) - 1), step[np.minimum(frame, len(step) - 1)]
    margin = (accel_bound[i] + accel_bound[j]) * step ** 2 / 8 / radii.min()
    lower, fraction = _chord_lower(stretched[frame, j] - stretched[frame, i], stretched[later, j] - stretched[later, i],
                                   margin)
    moment = time_s[frame] + fraction * step
    unsure = np.flatnonzero((lower < 2.0) & (lower + 2 * margin >= 2.0))  # neither cleared nor certain
    refine = np.union1d(unsure, np.argpartition(lower, min(NAMED, lower.size - 1))[:NAMED + 1])
    lower[refine], moment[refine] = _refined(table, radii, accel_bound, i[refine], j[refine], time_s[frame[refine]],
                                             step[refine])
    key = i * len(drones) + j
    ordered = np.argsort(lower, kind="stable")
    first = ordered[np.sort(np.unique(key[ordered], return_index=True)[1])]  # each pair's worst interval, worst first
    reach = lambda k: _approach(table, drones, i[k], j[k], moment[k], radii)  # noqa: E731
    closest = min((reach(k) for k in first[:NAMED + 1]), key=lambda approach: approach.clearance)
    colliding = first[lower[first] < 2.0]
    if complete and not colliding.size:
        return closest, None
    breaches = tuple(Breach(a.drones, a.time_s, a.distance_m, a.required_m) for a in map(reach, colliding[:NAMED]))
    return closest, Violation("collision", int(colliding.size), breaches, complete)


def _refined(table, radii, accel_bound, i, j, begin_s, step_s, parts=16):
    """The certified lower bound and its moment over each interval again, on ``parts`` sub-chords
    of the polynomials (the margin shrinks by ``parts²``)."""
    times = begin_s[:, None] + step_s[:, None] * np.linspace(0.0, 1.0, parts + 1)
    offset = (table.at(j[:, None], times) - table.at(i[:, None], times)) / radii  # (R, parts + 1, 3)
    margin = (accel_bound[i] + accel_bound[j]) * (step_s / parts) ** 2 / 8 / radii.min()
    lower, fraction = _chord_lower(offset[:, :-1], offset[:, 1:], margin[:, None])
    worst = np.argmin(lower, axis=1)
    rows = np.arange(len(i))
    return lower[rows, worst], times[rows, worst] + fraction[rows, worst] * step_s / parts


def _approach(table, drones, first, second, time_s, radii) -> ClosestApproach:
    offset = table.at(second, time_s) - table.at(first, time_s)
    distance, scaled = float(np.linalg.norm(offset)), float(np.linalg.norm(offset / radii))
    required = 2 * distance / scaled if scaled > 0 else 2 * float(radii.min())
    return ClosestApproach((int(drones[first]), int(drones[second])), float(time_s), distance, required)


def check_flights(drones, start_s, fits, time_s, limits: CrazyflieLimits = CRAZYFLIE_LIMITS) -> FlightCheck:
    """Check drones flying ``fits`` (room frame, m), the ``k``-th from show time ``start_s[k]`` (s),
    against ``limits``; collisions are sampled at ``time_s`` (T,) s, show time, and bounded between.
    ``drones`` (M,) are the names the findings use."""
    time_s, drones = np.asarray(time_s, float), np.asarray(drones, int)
    if not fits:
        raise ValueError("fits: no trajectory to check")
    spacing = np.diff(time_s)
    step = (spacing[spacing > 0].min() if (spacing > 0).any() else 0.1) / GRID_PER_SAMPLE
    peaks = _drone_peaks(fits, start_s, step)
    violations = _limit_violations(peaks, drones, limits)
    summary = {name: Peak(float(np.degrees(v[k]) if name == "tilt" else v[k]), int(drones[k]), float(t[k]))
               for name, (v, t) in peaks.items() for k in [int(np.argmax(v))]}
    closest = None
    if len(fits) > 1:
        table = Poly7Table(fits, start_s)
        closest, collision = _collisions(time_s, table, peaks["acceleration"][0], drones, limits)
        violations = ([collision] if collision else []) + violations
    return FlightCheck(limits, closest, summary["speed"], summary["acceleration"], summary["tilt"], tuple(violations))
