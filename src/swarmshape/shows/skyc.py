"""A run as a Skybrush compiled show (``.skyc``): cubic Bézier keypoints fitted within a stated
deviation, role colours as light programs.

The file, as Skybrush's readers take it (github.com/skybrush-io: ``skybrush.js``
``packages/show-format/src/{compiled,validation,trajectory}.ts``, ``skybrush-server``
``src/flockwave/server/show/trajectory.py``; read there, not copied): a ZIP holding ``show.json``::

    {"version": 1, "environment": {"type": "outdoor"}, "meta": {...},
     "swarm": {"drones": [{"type": "generic", "settings": {"name": "drone_000", "home": [x, y, z],
         "trajectory": {"version": 1, "points": [[t, [x, y, z], []], [t, [x, y, z], [[x, y, z], [x, y, z]]], ...]},
         "lights": {"version": 1, "data": "<base64 bytecode>"}}}, ...]}}

Each keypoint is ``[t, point, control points]``: ``t`` in s from the show's start (``takeoffTime``
0), the point in the show's x, y, z in m exactly as the run has them (z up, no axis swap), and the
control points of the cubic Bézier from the previous keypoint to this one (none: a straight line;
never on the first keypoint; at most two), the curve's parameter uniform in time. Times are whole
milliseconds and strictly increasing, positions are rounded to the millimetre.

**Fit** (:func:`fit_keypoints`, compiled, all drones in one call): each segment is the cubic
Hermite curve between two recorded samples through their positions and velocities (``P1 = p_a +
v_a T / 3``, ``P2 = p_b − v_b T / 3``), so consecutive segments join with continuous position and
velocity. Per drone, the samples are cut into runs of at most 120, and a segment is split at its
worst sample (Douglas–Peucker) until it lies within the tolerance of the recorded path at every
sample and at every midpoint between samples (there the path is the Hermite cubic of the two
samples). The tolerance is ``max_deviation_m`` less the millimetre rounding (√3 · 0.5 mm) and
0.1 mm for segments written as straight lines; the deviation of the rounded file is then measured
at the same points and reported (:class:`SkycReport`).

**Lights** (:func:`light_program`): the role colours of the CSV export (leader orange, followers
white, following the leader as it changes) as a light program: Skybrush's LED bytecode
(``libskybrush`` ``src/lights/commands.h`` and ``executor.cpp``): ``0x04 r g b d`` sets a colour and
holds it for ``d`` (an unsigned LEB128 count of 20 ms ticks), ``0x00`` ends; durations come from
absolute times rounded to ticks, so they do not drift.
"""

from __future__ import annotations

import base64
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from swarmshape.io import write_atomic
from swarmshape.shows.bezier import cubic_point, piece
from swarmshape.shows.keyframes import (MIN_STEP_S, Show, drone_names, flatten_frames, frame_counts, make_show,
                                        sample_tangents)
from swarmshape.shows.skybrush import ROLE_COLOURS
from swarmshape.shows.skyc_text import skyc_bytes

__all__ = ["fit_keypoints", "light_program", "varuint", "TICKS_PER_S", "write_skyc", "export_skyc", "SkycReport",
           "measure_deviation", "fit_samples", "ROUNDING_M", "RUN_SAMPLES"]

ROUNDING_M = math.sqrt(3) * 0.0005  # positions and control points rounded to 1 mm: the curve moves at most this
STRAIGHT_M = 1e-4  # a segment whose control points are this close to the line's is written as a line
RUN_SAMPLES = 120  # samples per initial run of the fit
TICKS_PER_S = 50  # the LED bytecode counts 20 ms ticks


@njit(cache=True)
def _hermite(t, p, v, a, b, out):
    """Bézier control points (4, 3) of the Hermite cubic between samples ``a`` and ``b``."""
    span = t[b] - t[a]
    for c in range(3):
        out[0, c], out[3, c] = p[a, c], p[b, c]
        out[1, c] = p[a, c] + v[a, c] * span / 3.0
        out[2, c] = p[b, c] - v[b, c] * span / 3.0


@njit(cache=True)
def _worst(t, p, v, a, b, ctrl):
    """(largest distance, the sample to split at) of the Hermite cubic from ``a`` to ``b`` to the
    recorded path, at the samples between and the midpoints between samples."""
    _hermite(t, p, v, a, b, ctrl)
    span = t[b] - t[a]
    worst, split = -1.0, a + 1
    for k in range(a, b):
        for half in range(2):
            if half == 0:
                if k == a:
                    continue
                u = (t[k] - t[a]) / span
            else:
                u = (0.5 * (t[k] + t[k + 1]) - t[a]) / span
            s = 1.0 - u
            d2 = 0.0
            for c in range(3):
                x = (s * s * s * ctrl[0, c] + 3 * s * s * u * ctrl[1, c] + 3 * s * u * u * ctrl[2, c]
                     + u * u * u * ctrl[3, c])
                if half == 0:
                    target = p[k, c]
                else:
                    target = 0.5 * (p[k, c] + p[k + 1, c]) + (v[k, c] - v[k + 1, c]) * (t[k + 1] - t[k]) / 8.0
                d2 += (x - target) ** 2
            if d2 > worst:
                worst, split = d2, k if (half == 0 or k > a) else k + 1
    return np.sqrt(worst), split


@njit(cache=True)
def _fit(offsets, t, p, v, tolerance, run, keep):
    longest = int(np.max(offsets[1:] - offsets[:-1]))
    stack = np.empty((longest + 2 * run + 8, 2), np.int64)
    ctrl = np.empty((4, 3))
    for i in range(offsets.size - 1):
        lo, hi = offsets[i], offsets[i + 1]
        keep[lo] = True
        keep[hi - 1] = True
        depth = 0
        for a in range(lo, hi - 1, run):
            b = min(a + run, hi - 1)
            keep[b] = True
            stack[depth, 0], stack[depth, 1] = a, b
            depth += 1
        while depth:
            depth -= 1
            a, b = stack[depth, 0], stack[depth, 1]
            if b - a < 2:
                continue
            worst, m = _worst(t, p, v, a, b, ctrl)
            if worst > tolerance:
                keep[m] = True
                stack[depth, 0], stack[depth, 1] = a, m
                stack[depth + 1, 0], stack[depth + 1, 1] = m, b
                depth += 2


def fit_keypoints(offsets, time_s, position_m, velocity_mps, tolerance_m: float) -> np.ndarray:
    """Which samples become keypoints (module docstring: Hermite cubics, split at the worst sample).

    Parameters
    ----------
    offsets : array_like
        (N + 1,): drone ``i`` owns samples ``offsets[i]:offsets[i + 1]``.
    time_s : array_like
        (K,) s.
    position_m, velocity_mps : ndarray
        (K, 3) m and m/s, float32 or float64.
    tolerance_m : float
        Largest distance of the curves from the recorded path at the samples and midpoints, m.

    Returns
    -------
    ndarray
        (K,) bool; every drone's first and last samples are kept.
    """
    keep = np.zeros(len(time_s), bool)
    _fit(np.asarray(offsets, np.int64), np.asarray(time_s, float), position_m, velocity_mps, float(tolerance_m),
         RUN_SAMPLES, keep)
    return keep


def _keypoint_show(names, offsets, time_s, position_m, velocity_mps, keep, lights) -> Show:
    """The rounded :class:`Show` of the kept samples: Hermite control points, straight lines where
    the control points are the line's, ms times and mm positions."""
    index = np.flatnonzero(keep)
    drone = np.searchsorted(offsets, index, side="right") - 1
    first = np.r_[True, drone[1:] != drone[:-1]]
    t = np.round(time_s[index] * 1000.0) / 1000.0
    p, v = np.asarray(position_m[index], float), np.asarray(velocity_mps[index], float)
    span = np.r_[0.0, np.diff(time_s[index])][:, None]
    c1 = np.roll(p, 1, axis=0) + np.roll(v, 1, axis=0) * span / 3
    c2 = p - v * span / 3
    line1, line2 = (2 * np.roll(p, 1, axis=0) + p) / 3, (np.roll(p, 1, axis=0) + 2 * p) / 3
    curved = ~first & ((np.linalg.norm(c1 - line1, axis=1) > STRAIGHT_M) | (np.linalg.norm(c2 - line2, axis=1) > STRAIGHT_M))
    control_of = np.full(index.size, -1, np.int32)
    control_of[curved] = np.arange(int(curved.sum()), dtype=np.int32)
    controls = np.round(np.stack([c1[curved], c2[curved]], axis=1) * 1000.0) / 1000.0
    new_offsets = np.searchsorted(index, offsets).astype(np.int64)
    if (np.diff(t)[~first[1:]] < MIN_STEP_S).any():
        raise ValueError("time: two recorded samples less than 1 ms apart; cannot write millisecond keypoints")
    return Show(tuple(names), new_offsets, t, np.round(p * 1000.0) / 1000.0, control_of, controls, {}, lights)


@njit(cache=True)
def _measure(offsets, t, p, v, k_offsets, kt, kp, k_control, k_controls):
    """Largest distance of the keypoint curves from the samples and the Hermite midpoints between them."""
    point, ctrl, work = np.empty(3), np.empty((4, 3)), np.empty((2, 4, 3))
    worst = 0.0
    for i in range(offsets.size - 1):
        lo, hi = k_offsets[i], k_offsets[i + 1]
        k, loaded = lo, -1  # the first keypoint after the time looked at; the segment in ``ctrl``
        for s in range(offsets[i], offsets[i + 1]):
            for half in range(2):
                if half == 1 and s + 1 == offsets[i + 1]:
                    break
                at = t[s] if half == 0 else 0.5 * (t[s] + t[s + 1])
                while k < hi and kt[k] <= at:
                    k += 1
                if k != loaded:
                    piece(kt, kp, k_control, k_controls, lo, hi, k, kt[max(k - 1, lo)], kt[min(k, hi - 1)], ctrl, work)
                    loaded = k
                if k == lo or k == hi:
                    point[0], point[1], point[2] = ctrl[0, 0], ctrl[0, 1], ctrl[0, 2]
                else:
                    cubic_point(ctrl, (at - kt[k - 1]) / (kt[k] - kt[k - 1]), point)
                d2 = 0.0
                for c in range(3):
                    target = p[s, c] if half == 0 else (0.5 * (p[s, c] + p[s + 1, c])
                                                        + (v[s, c] - v[s + 1, c]) * (t[s + 1] - t[s]) / 8.0)
                    d2 += (point[c] - target) ** 2
                worst = max(worst, d2)
    return np.sqrt(worst)


def measure_deviation(offsets, time_s, position_m, velocity_mps, show: Show) -> float:
    """The largest distance of ``show``'s curves from a recorded path.

    Parameters
    ----------
    offsets, time_s, position_m, velocity_mps
        The samples, as in :func:`fit_keypoints`.
    show : Show
        The same drones' keypoints.

    Returns
    -------
    float
        m, over every sample and every midpoint between samples (there the path is the Hermite
        cubic of the two samples).
    """
    return float(_measure(np.asarray(offsets, np.int64), np.asarray(time_s, float), position_m, velocity_mps,
                          *show.arrays()))


def varuint(value: int) -> bytes:
    """``value`` (>= 0) as the LED bytecode's variable-length unsigned integer, 7 bits a byte."""
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def light_program(times_s, colours, end_s: float) -> str:
    """A light program of colour steps.

    Parameters
    ----------
    times_s : array_like
        (C,) s, increasing, show time: when each colour starts.
    colours : sequence of (int, int, int)
        r, g, b in 0–255, held until the next one.
    end_s : float
        s: until when the last colour is held.

    Returns
    -------
    str
        Base64 LED bytecode (black before the first colour; module docstring).
    """
    program = bytearray()
    ticks = np.round(np.append(np.asarray(times_s, float), end_s) * TICKS_PER_S).astype(np.int64)
    if ticks[0] > 0:
        program += b"\x02" + varuint(int(ticks[0]))  # sleep until the first colour
    for k, colour in enumerate(colours):
        program += bytes([0x04, *(int(c) for c in colour)]) + varuint(int(max(ticks[k + 1] - ticks[k], 0)))
    program.append(0x00)
    return base64.b64encode(bytes(program)).decode("ascii")


def _role_lights(run, counts) -> tuple:
    """Each drone's light program: leader orange, followers white, over the frames it flies."""
    time = np.asarray(run.time, float)
    leader = np.asarray(run.leader_id)
    leaders = set(np.unique(leader).tolist())
    white, orange = ROLE_COLOURS["follower"], ROLE_COLOURS["leader"]
    plain = light_program([time[0]], [white], time[-1])
    programs = []
    for i, count in enumerate(counts):
        end = float(time[count - 1])
        if i not in leaders:
            programs.append(plain if count == len(time) else light_program([time[0]], [white], end))
            continue
        is_leader = leader[:count] == i
        change = np.flatnonzero(np.r_[True, is_leader[1:] != is_leader[:-1]])
        programs.append(light_program(time[change], [orange if is_leader[k] else white for k in change], end))
    return tuple(programs)


def write_skyc(show: Show, path, title: str = "swarmshape") -> Path:
    """Write ``show`` as a ``.skyc``.

    Parameters
    ----------
    show : Show
        Keypoints (rounded to ms and mm on writing) and, if any, light programs.
    path : path-like
        Written atomically: whole or not at all.
    title : str
        ``meta.title``.

    Returns
    -------
    Path
    """
    data = skyc_bytes(show, title)

    def write(handle):
        with zipfile.ZipFile(handle, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
            archive.writestr("show.json", data)

    return write_atomic(Path(path), write)


@dataclass(frozen=True)
class SkycReport:
    """What :func:`export_skyc` wrote: ``drones``, ``keypoints`` in all (``per_drone_min``..``max``),
    ``samples`` of the run they replace, the largest deviation measured in the written file and
    its limit (m), and whether light programs were written."""

    path: Path
    drones: int
    keypoints: int
    per_drone_min: int
    per_drone_max: int
    samples: int
    max_deviation_m: float
    deviation_limit_m: float
    lights: bool

    def line(self) -> str:
        return (f"wrote {self.path}: {self.drones} drones, {self.keypoints} keypoints ({self.per_drone_min}-"
                f"{self.per_drone_max} per drone, from {self.samples} samples), max deviation "
                f"{self.max_deviation_m * 100:.2f} cm (limit {self.deviation_limit_m * 100:g} cm); "
                + ("role colours as light programs (leader orange, followers white)" if self.lights else "no lights"))


def _checked_deviation(max_deviation_m: float) -> float:
    if not (math.isfinite(max_deviation_m) and max_deviation_m > 2 * ROUNDING_M + STRAIGHT_M):
        raise ValueError(f"max_deviation_m: must be a number of metres above "
                         f"{(2 * ROUNDING_M + STRAIGHT_M) * 1000:.1f} mm, got {max_deviation_m!r}")
    return float(max_deviation_m)


def _fitted(names, offsets, time_s, position, velocity, max_deviation_m, lights) -> tuple[Show, float]:
    """The rounded keypoint show within ``max_deviation_m`` of the samples, and its measured deviation."""
    tolerance = max_deviation_m - ROUNDING_M - STRAIGHT_M
    for _ in range(4):  # a tighter fit if rounding the times to ms moved the curves further
        keep = fit_keypoints(offsets, time_s, position, velocity, tolerance)
        show = _keypoint_show(names, offsets, time_s, position, velocity, keep, lights)
        measured = measure_deviation(offsets, time_s, position, velocity, show)
        if measured <= max_deviation_m:
            break
        tolerance -= measured - max_deviation_m + 1e-4
    return show, measured


def export_skyc(run, path, *, max_deviation_m: float = 0.05, lights: bool = True) -> SkycReport:
    """Write ``run`` (a :class:`~swarmshape.io.RunFiles`) as a Skybrush ``.skyc`` at ``path``.

    Parameters
    ----------
    run : RunFiles
        Every drone is written over the frames it flies (a lost drone's trajectory ends where it
        was lost), with its recorded velocities as the curves' tangents.
    path : path-like
        The ``.skyc`` file, written atomically (whole or not at all).
    max_deviation_m : float
        Largest distance of the written curves from the recorded path, m (> 2 mm; module docstring).
    lights : bool
        Role colours as light programs (leader orange, followers white), else none.

    Returns
    -------
    SkycReport

    Raises
    ------
    ValueError
        A bad argument, non-finite positions or samples under 1 ms apart; nothing is written.
    """
    max_deviation_m = _checked_deviation(max_deviation_m)
    time = np.asarray(run.time, float)
    counts = frame_counts(run.alive, len(time), run.n_drones)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    samples_t = np.tile(time, run.n_drones) if (counts == len(time)).all() else \
        np.concatenate([time[:count] for count in counts])
    dtype = np.float32 if np.asarray(run.position[:1]).dtype == np.float32 else np.float64
    position, velocity = flatten_frames(run.position, offsets, dtype), flatten_frames(run.velocity, offsets, dtype)
    if not (np.isfinite(position).all() and np.isfinite(velocity).all()):
        raise ValueError("run: positions or velocities are not finite numbers")
    programs = _role_lights(run, counts) if lights else None
    show, measured = _fitted(drone_names(run.n_drones), offsets, samples_t, position, velocity, max_deviation_m,
                             programs)
    write_skyc(show, path, title=str(run.summary.get("scenario", "swarmshape")))
    per_drone = np.diff(show.offsets)
    return SkycReport(Path(path), show.n_drones, show.n_keypoints, int(per_drone.min()), int(per_drone.max()),
                      int(offsets[-1]), measured, float(max_deviation_m), lights)


def fit_samples(names, times, positions, velocities=None, *, max_deviation_m: float = 0.05,
                lights=None) -> tuple[Show, float]:
    """The keypoint :class:`~swarmshape.shows.keyframes.Show` a ``.skyc`` holds for sampled paths.

    Parameters
    ----------
    names : sequence of str
        The drones' names.
    times, positions : sequences of arrays
        Per drone its sample times (k,) s, strictly increasing, and positions (k, 3) m.
    velocities : sequence of arrays, optional
        Per drone (k, 3) m/s, the curves' tangents; default: central differences of the samples
        (one-sided at the ends).
    max_deviation_m : float
        As in :func:`export_skyc`.
    lights : tuple, optional
        Each drone's light program (:func:`light_program`) or None.

    Returns
    -------
    (Show, float)
        The show (write it with :func:`write_skyc`) and its measured deviation from the samples, m.
    """
    max_deviation_m = _checked_deviation(max_deviation_m)
    samples = make_show(names, times, positions)  # validates: lengths, finite numbers, increasing times
    t, p = samples.time_s, samples.position_m  # float32 positions stay float32 (a show of millions of samples)
    if velocities is None:
        v = sample_tangents(samples.offsets, t, p)
    else:
        v = np.concatenate([np.asarray(each, p.dtype).reshape(-1, 3) for each in velocities])
        if v.shape != p.shape or not np.isfinite(v).all():
            raise ValueError(f"velocities: need finite (k, 3) arrays matching the positions, got {v.shape} values")
    return _fitted(samples.names, samples.offsets, t, p, v, max_deviation_m, lights)
