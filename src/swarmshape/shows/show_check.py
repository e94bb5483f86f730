"""Skybrush's show checks in continuous time: :func:`check_show` gives one :class:`ShowCheck`.

Checked between keypoints, not at samples (straight segments as Skybrush plays CSV keyframes, the
Bézier curves of a ``.skyc``): the closest approach of every pair of drones
(:mod:`~swarmshape.shows.pair_check`: exact for straight pieces; for curves a certified lower bound
refined until no approach under the minimum distance can be missed and each reported one is within
1 mm), and per drone (:mod:`~swarmshape.shows.drone_peaks`, exact) the horizontal speed, the
vertical speed up and down, the acceleration, the altitude ceiling, and the floor: no sideways
motion below the minimum navigation altitude.

Limits (:class:`ShowLimits`) default to Skybrush Studio for Blender's (``SafetyCheckProperties`` in
``src/modules/sbstudio/plugin/model/safety_check.py`` of github.com/skybrush-io/studio-blender):
proximity warning 3 m, horizontal speed 10 m/s, vertical speed 2 m/s (up the same unless set
apart), acceleration 4 m/s², altitude warning 150 m, minimum navigation altitude 2.5 m; and, as
there, distances are checked only between drones at or above the minimum navigation altitude
(``proximity_warning_target`` "ABOVE_MIN_NAV_ALT"; ``proximity_all`` checks every moment). A show
file's ``settings.validation`` (``minDistance``, ``maxVelocityXY``, ``maxVelocityZ``,
``maxVelocityZUp``, ``maxAltitude``, and ``maxAcceleration`` / ``minNavAltitude`` if present) replaces
the defaults, as Skybrush Viewer does; what the caller passes replaces both.

Comparisons are Skybrush Studio's: a distance under the minimum (less a 1 µm numerical allowance), a
speed or acceleration over its limit, an altitude at or above the ceiling. Findings are aggregated:
the worst moment per drone pair (proximity) or per drone, with counts.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from swarmshape.shows.drone_peaks import PEAK_KINDS, SIDEWAYS_MPS, drone_peaks
from swarmshape.shows.keyframes import Show
from swarmshape.shows.pair_check import ALLOWANCE_M, pair_pass

__all__ = ["ShowLimits", "STUDIO_LIMITS", "Violation", "ShowCheck", "check_show", "check_windows", "sampled_misses",
           "KINDS"]

REFINE_M = 1e-3  # reported closest approaches are within 1 mm of the true minimum
MAX_WINDOW_S = 0.5  # curved or ragged shows: pair-check windows at most this long

KINDS = {  # kind: (what, unit, how it breaks the limit)
    "proximity": ("pairs of drones", "m", "closer than"),
    "velocity_xy": ("drones", "m/s", "faster horizontally than"),
    "velocity_z_up": ("drones", "m/s", "faster upwards than"),
    "velocity_z_down": ("drones", "m/s", "faster downwards than"),
    "acceleration": ("drones", "m/s²", "accelerating harder than"),
    "altitude": ("drones", "m", "at or above"),
    "floor": ("drones", "m", "moving sideways below the minimum navigation altitude of"),
}
_FROM_FILE = {"minDistance": "min_distance_m", "maxVelocityXY": "max_velocity_xy_mps",
              "maxVelocityZ": "max_velocity_z_mps", "maxVelocityZUp": "max_velocity_z_up_mps",
              "maxAltitude": "max_altitude_m", "maxAcceleration": "max_acceleration_mps2",
              "minNavAltitude": "min_nav_altitude_m"}


@dataclass(frozen=True)
class ShowLimits:
    """What a show must keep to (m, m/s, m/s²); see the module docstring for the defaults' source.
    ``max_velocity_z_up_mps`` None: the same as ``max_velocity_z_mps`` (Skybrush's rule)."""

    min_distance_m: float = 3.0
    max_velocity_xy_mps: float = 10.0
    max_velocity_z_mps: float = 2.0
    max_velocity_z_up_mps: float | None = None
    max_acceleration_mps2: float = 4.0
    max_altitude_m: float = 150.0
    min_nav_altitude_m: float = 2.5
    proximity_all: bool = False
    #: the downwash metric (``safety.vertical_scale``): distances are ``sqrt(Δx² + Δy² + (Δz/s)²)``;
    #: 1 (Skybrush's own check): Euclidean
    vertical_scale: float = 1.0

    def __post_init__(self):
        for item in fields(self):
            value = getattr(self, item.name)
            if item.name == "proximity_all" or value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{item.name}: must be a finite number, got {value!r}")
            if item.name not in ("max_altitude_m", "min_nav_altitude_m") and value <= 0:
                raise ValueError(f"{item.name}: must be positive, got {value!r}")

    @property
    def up_mps(self) -> float:
        return self.max_velocity_z_mps if self.max_velocity_z_up_mps is None else self.max_velocity_z_up_mps

    def with_file(self, validation: dict) -> "ShowLimits":
        """These limits with a show file's ``settings.validation`` (camelCase, or snake_case as some
        files have it) replacing them where given."""
        given = {}
        for key, name in _FROM_FILE.items():
            snake = name.rsplit("_", 1)[0]
            value = validation.get(key, validation.get(snake))
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                given[name] = float(value)
        try:
            return replace(self, **given)
        except ValueError as error:
            raise ValueError(f"settings.validation: {error}") from None

    def describe(self) -> str:
        up = "" if self.max_velocity_z_up_mps is None else f" (up {self.max_velocity_z_up_mps:g})"
        target = "every moment" if self.proximity_all else f"drones at or above {self.min_nav_altitude_m:g} m"
        metric = "" if self.vertical_scale == 1.0 else f", downwash metric vertical scale {self.vertical_scale:g}"
        return (f"min distance {self.min_distance_m:g} m ({target}{metric}), horizontal speed {self.max_velocity_xy_mps:g} "
                f"m/s, vertical speed {self.max_velocity_z_mps:g}{up} m/s, acceleration "
                f"{self.max_acceleration_mps2:g} m/s², altitude {self.max_altitude_m:g} m, min navigation altitude "
                f"{self.min_nav_altitude_m:g} m")


STUDIO_LIMITS = ShowLimits()


@dataclass(frozen=True, eq=False)
class Violation:
    """One kind of limit broken (:data:`KINDS`): ``drones`` (V,) indices, or (V, 2) pairs for
    proximity, each with its worst ``values`` (V,) and the ``times`` (V,) s of them, worst first;
    ``names`` are the show's. ``uncertain`` (V,) marks pairs whose closeness was not decided at the
    subdivision limit (counted, conservatively)."""

    kind: str
    limit: float
    drones: np.ndarray
    values: np.ndarray
    times: np.ndarray
    names: tuple
    uncertain: np.ndarray | None = None

    @property
    def count(self) -> int:
        return int(self.values.shape[0])

    def who(self, k: int) -> str:
        if self.drones.ndim == 2:
            return f"{self.names[self.drones[k, 0]]} & {self.names[self.drones[k, 1]]}"
        return self.names[self.drones[k]]

    def describe(self, listed: int = 5) -> str:
        """One line: how many break the limit, and the ``listed`` worst with time and value."""
        what, unit, how = KINDS[self.kind]
        involved = (f" ({np.unique(self.drones).size} drones)" if self.drones.ndim == 2 else "")
        head = f"{self.kind}: {self.count} {what}{involved} {how} {self.limit:g} {unit}"
        if listed <= 0:
            return head + " (none listed)"
        worst = "; ".join(f"{self.who(k)} {self.values[k]:.3f} {unit} at {self.times[k]:.3f} s"
                          + (" (not decided at the subdivision limit)" if self.uncertain is not None
                             and self.uncertain[k] else "") for k in range(min(listed, self.count)))
        more = f"; and {self.count - listed} more" if self.count > listed else ""
        return f"{head}: {worst}{more}"

    def to_dict(self) -> dict:
        rows = [{"drones": [self.names[i] for i in np.atleast_1d(self.drones[k])], "time_s": float(self.times[k]),
                 "value": float(self.values[k])} for k in range(self.count)]
        return {"kind": self.kind, "limit": self.limit, "count": self.count, "worst": rows}


@dataclass(frozen=True, eq=False)
class ShowCheck:
    """The result of :func:`check_show`: the ``limits`` used, the show's size and span, the
    ``closest`` approach found (``(drone a, drone b, time_s, distance_m)`` by name, or None when no
    two drones ever came within the minimum distance's reach; the true closest when under the
    minimum distance, else the closest of the pairs that came within reach), each kind's ``peaks`` over all drones
    (``{kind: (value, drone name, time_s)}``), and the ``violations``, in :data:`KINDS` order."""

    limits: ShowLimits
    n_drones: int
    start_s: float
    end_s: float
    keypoints: int
    curved: bool
    windows: int
    closest: tuple | None
    peaks: dict
    violations: tuple

    @property
    def passed(self) -> bool:
        return not self.violations

    def violation(self, kind: str) -> Violation | None:
        return next((v for v in self.violations if v.kind == kind), None)

    def lines(self, listed: int = 5) -> list[str]:
        """The report as ``swarmshape check-show`` prints it."""
        segments = "Bézier curves" if self.curved else "straight between keypoints"
        out = [f"show: {self.n_drones} drones, {self.start_s:.3f}-{self.end_s:.3f} s, {self.keypoints} keypoints "
               f"({segments}); checked in continuous time over {self.windows} windows",
               f"limits: {self.limits.describe()}"]
        if self.closest is None:
            out.append(f"closest approach: no two drones ever within reach of {self.limits.min_distance_m:g} m")
        elif self.closest[3] >= self.limits.min_distance_m:
            a, b, t, dist = self.closest
            out.append(f"closest approach: no two drones closer than {self.limits.min_distance_m:g} m (the closest "
                       f"pair checked: {dist:.3f} m, {a} & {b} at {t:.3f} s)")
        else:
            a, b, t, dist = self.closest
            out.append(f"closest approach: {dist:.3f} m ({a} & {b} at {t:.3f} s)")
        peak = self.peaks
        out.append("peaks: " + ", ".join(
            f"{label} {peak[kind][0]:.3f} {unit} ({peak[kind][1]} at {peak[kind][2]:.3f} s)"
            for kind, label, unit in (("velocity_xy", "horizontal speed", "m/s"), ("velocity_z_up", "up", "m/s"),
                                      ("velocity_z_down", "down", "m/s"), ("acceleration", "acceleration", "m/s²"),
                                      ("altitude_max", "altitude", "m"))))
        out += [v.describe(listed) for v in self.violations]
        out.append("PASS: every limit holds" if self.passed else
                   f"FAIL: {', '.join(f'{v.kind} ({v.count})' for v in self.violations)}")
        return out

    def to_dict(self) -> dict:
        """The whole result as JSON-able data (every violation, not only the worst few)."""
        return {"passed": self.passed, "limits": asdict(self.limits), "n_drones": self.n_drones,
                "start_s": self.start_s, "end_s": self.end_s, "keypoints": self.keypoints, "windows": self.windows,
                "closest": None if self.closest is None else dict(zip(("first", "second", "time_s", "distance_m"),
                                                                      self.closest)),
                "peaks": {k: {"value": v[0], "drone": v[1], "time_s": v[2]} for k, v in self.peaks.items()},
                "violations": [v.to_dict() for v in self.violations]}


def check_windows(show: Show, max_window_s: float = MAX_WINDOW_S) -> np.ndarray:
    """The times (s) the pair check cuts the show at: the keyframe times when every drone shares
    them and every segment is straight; otherwise their union (or, when that is more than four times
    one drone's count, a grid at the median segment duration, at least 0.05 s), with every window
    longer than ``max_window_s`` cut into equal parts (short windows keep the curves' boxes tight)."""
    counts = np.diff(show.offsets)
    first = show.time_s[:counts[0]]
    if (counts == counts[0]).all() and not show.curved and \
            (show.time_s.reshape(show.n_drones, counts[0]) == first).all():
        windows = first
    else:
        union = np.unique(np.round(show.time_s * 1000.0)) / 1000.0
        if union.size <= 4 * counts.max():
            windows = union
        else:
            steps = np.diff(show.time_s)
            steps[show.offsets[1:-1] - 1] = np.nan
            width = float(max(np.nanmedian(steps) if np.isfinite(steps).any() else 1.0, 0.05))
            windows = np.append(np.arange(show.start_s, show.end_s, width), show.end_s)
        parts = np.ceil(np.diff(windows) / max_window_s).astype(np.int64)
        long = np.flatnonzero(parts > 1)
        windows = np.unique(np.concatenate([windows] + [np.linspace(windows[k], windows[k + 1], parts[k] + 1)[1:-1]
                                                        for k in long]))
    if windows.size < 2:
        windows = np.array([show.start_s, show.start_s + 1.0])
    return np.asarray(windows, float)


def _per_drone(kind, limit, values, times, names, over) -> Violation | None:
    hits = np.flatnonzero(over)
    if not hits.size:
        return None
    order = hits[np.argsort(values[hits] if kind == "floor" else -values[hits], kind="stable")]
    return Violation(kind, float(limit), order, values[order], times[order], names)


def check_show(show: Show, limits: ShowLimits | None = None) -> ShowCheck:
    """Check ``show`` against ``limits`` in continuous time (module docstring). Pure: no I/O.

    Parameters
    ----------
    show : Show
        From :func:`~swarmshape.shows.show_files.load_show` or built in memory.
    limits : ShowLimits, optional
        Default: Skybrush Studio's, replaced by the show file's ``settings.validation``.

    Returns
    -------
    ShowCheck
        ``passed``, the ``violations`` (worst per pair or drone, by name, with counts), the closest
        approach and every kind's peak; ``lines()`` is the CLI's report, ``to_dict()`` all of it.
    """
    limits = STUDIO_LIMITS.with_file(show.validation) if limits is None else limits
    arrays = show.arrays()
    floor = limits.min_nav_altitude_m
    windows = check_windows(show)
    # distances in the downwash metric: the curves in the frame (x, y, z/s), affine maps keep Béziers Béziers
    metric = np.array([1.0, 1.0, 1.0 / limits.vertical_scale])
    offsets, time_s, position, control_of, controls = arrays
    scaled = (offsets, time_s, position * metric, control_of, controls * metric)
    rows, closest = pair_pass(*scaled, windows, float(limits.min_distance_m),
                              -np.inf if limits.proximity_all else floor * metric[2], REFINE_M)
    values, times = drone_peaks(*arrays, float(floor))
    names = show.names
    found = []
    if rows.shape[0]:
        order = np.argsort(rows[:, 2], kind="stable")
        rows = rows[order]
        found.append(Violation("proximity", limits.min_distance_m, rows[:, :2].astype(np.int64), rows[:, 2], rows[:, 3],
                               names, rows[:, 2] >= limits.min_distance_m - ALLOWANCE_M))
    column = {kind: k for k, kind in enumerate(PEAK_KINDS)}
    for kind, limit, over in (
            ("velocity_xy", limits.max_velocity_xy_mps, values[:, 0] > limits.max_velocity_xy_mps),
            ("velocity_z_up", limits.up_mps, values[:, 1] > limits.up_mps),
            ("velocity_z_down", limits.max_velocity_z_mps, values[:, 2] > limits.max_velocity_z_mps),
            ("acceleration", limits.max_acceleration_mps2, values[:, 3] > limits.max_acceleration_mps2),
            ("altitude", limits.max_altitude_m, values[:, 4] >= limits.max_altitude_m),
            ("floor", floor, np.isfinite(values[:, 6]))):
        source = column["altitude_max" if kind == "altitude" else kind]
        violation = _per_drone(kind, limit, values[:, source], times[:, source], names, over)
        if violation is not None:
            found.append(violation)
    peaks = {}
    for kind in PEAK_KINDS[:5]:
        k = column[kind]
        worst = int(np.argmax(values[:, k]))
        peaks[kind] = (float(values[worst, k]), names[worst], float(times[worst, k]))
    near = None if not np.isfinite(closest[0]) else (names[int(closest[1])], names[int(closest[2])],
                                                     float(closest[3]), float(closest[0]))
    return ShowCheck(limits, show.n_drones, show.start_s, show.end_s, show.n_keypoints, show.curved,
                     int(windows.size - 1), near, peaks, tuple(found))


def sampled_misses(show: Show, check: ShowCheck, rate_hz: float = 5.0) -> dict:
    """How many of ``check``'s violators a check at samples would not have flagged.

    Parameters
    ----------
    show : Show
        The show ``check`` is of.
    check : ShowCheck
        Its continuous-time check.
    rate_hz : float
        Samples per second from the show's start (Skybrush Viewer validates at 5): positions there,
        velocities as the forward difference over 1 ms, accelerations as the difference of sampled
        velocities over the sample interval (the Viewer's estimate).

    Returns
    -------
    dict
        ``{kind: (missed, found)}`` for each kind of violation ``check`` has.
    """
    samples = np.arange(show.start_s, show.end_s + 1e-9, 1.0 / rate_hz)
    limits = check.limits
    missed = {}
    for violation in check.violations:
        seen = np.zeros(violation.count, bool)
        if violation.kind == "proximity":
            for begin in range(0, violation.count, 512):
                pairs = violation.drones[begin:begin + 512]
                first, second = show.positions_at(samples, pairs[:, 0]), show.positions_at(samples, pairs[:, 1])
                gap = (first - second) * [1.0, 1.0, 1.0 / limits.vertical_scale]
                close = np.linalg.norm(gap, axis=-1) < limits.min_distance_m - ALLOWANCE_M
                if not limits.proximity_all:
                    close &= (first[..., 2] >= limits.min_nav_altitude_m) & (second[..., 2] >= limits.min_nav_altitude_m)
                seen[begin:begin + 512] = close.any(axis=1)
        for begin in range(0, violation.count if violation.kind != "proximity" else 0, 256):
            block = violation.drones[begin:begin + 256]
            p = show.positions_at(samples, block)
            v = (show.positions_at(samples + 1e-3, block) - p) / 1e-3
            z, vxy = p[..., 2], np.linalg.norm(v[..., :2], axis=-1)
            test = {"velocity_xy": vxy > limits.max_velocity_xy_mps, "velocity_z_up": v[..., 2] > limits.up_mps,
                    "velocity_z_down": -v[..., 2] > limits.max_velocity_z_mps,
                    "acceleration": np.linalg.norm(np.diff(v, axis=1), axis=-1) * rate_hz > limits.max_acceleration_mps2,
                    "altitude": z >= limits.max_altitude_m,
                    "floor": (z < limits.min_nav_altitude_m) & (vxy > SIDEWAYS_MPS)}[violation.kind]
            seen[begin:begin + 256] = test.any(axis=1)
        missed[violation.kind] = (int((~seen).sum()), violation.count)
    return missed
