"""A show as every drone's trajectory: keypoints in time with optional cubic Bézier control points.

:class:`Show` is what the Skybrush readers give (:func:`~swarmshape.shows.skyc.read_skyc`, the zipped
CSV), what a run folder becomes (:func:`show_from_frames`, linear between recorded frames, as its
CSV export is flown), and what :func:`~swarmshape.shows.show_check.check_show` checks. Conventions in
:mod:`swarmshape.shows.bezier`: show time in s, positions in the show's x, y, z in m (z up), the
segment ending at a keypoint straight or a cubic with two control points (a quadratic is stored
degree-elevated), a drone holding its first position before its first keypoint and its last after.

Every constructor validates: at least one drone, names and keypoints in equal numbers, finite
numbers, times strictly increasing by at least a millisecond (Skybrush's rule: a segment must last
1 ms or more once rounded to ms), distinct names (a reader that met the same name twice would
otherwise check one drone and drop the other), and bounds that keep every later step bounded in time
and memory: every coordinate (keypoints and control points) within ``MAX_COORDINATE_M`` = 1,000 km of
the origin (far inside every integer conversion: millimetres in int64, 16-bit firmware units are
issue 32's rule) and every time within ``MAX_SHOW_S`` = 24 h of 0 (the checks sample each drone's
duration). A problem is a :class:`ShowFormatError`, one line naming the drone and the keypoint.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from swarmshape.shows.bezier import positions_at

__all__ = ["Show", "ShowFormatError", "make_show", "show_from_frames", "join_shows", "sample_tangents", "drone_names",
           "MIN_STEP_S", "MAX_COORDINATE_M", "MAX_SHOW_S", "frame_counts", "flatten_frames"]

MIN_STEP_S = 0.0005  # a segment rounds to at least 1 ms (skybrush-server rounds each dt to 3 decimals, 0 refused)
MAX_COORDINATE_M = 1.0e6  # m: |x|, |y|, |z| of every keypoint and control point (module docstring)
MAX_SHOW_S = 86_400.0  # s: |t| of every keypoint, 24 h


class ShowFormatError(ValueError):
    """A show that cannot be read or built (one line naming what and where)."""


def drone_names(n: int) -> list[str]:
    """``drone_000`` … — the names swarmshape's exports give a run's drones."""
    width = max(3, len(str(n - 1)))
    return [f"drone_{i:0{width}d}" for i in range(n)]


@dataclass(frozen=True, eq=False)
class Show:
    """Every drone's keypoints, flat: drone ``i`` owns rows ``offsets[i]:offsets[i + 1]`` of ``time_s``
    (K,) s and ``position_m`` (K, 3) m (float32 or float64); ``control_of`` (K,) int32 is the row of
    ``controls_m`` (C, 2, 3) m holding the two control points of the segment ending at that keypoint,
    -1 for a straight segment (an empty ``control_of``: all straight). ``validation``: the show file's
    ``settings.validation`` (Skybrush's names), ``lights``: each drone's light program as stored
    (base64 bytecode) or None. Build with :func:`make_show` or :func:`show_from_frames`."""

    names: tuple
    offsets: np.ndarray
    time_s: np.ndarray
    position_m: np.ndarray
    control_of: np.ndarray
    controls_m: np.ndarray
    validation: dict = field(default_factory=dict)
    lights: tuple | None = None

    @property
    def n_drones(self) -> int:
        return len(self.names)

    @property
    def n_keypoints(self) -> int:
        return int(self.time_s.shape[0])

    @property
    def curved(self) -> bool:
        """Whether any segment has control points."""
        return bool(self.control_of.size) and bool((self.control_of >= 0).any())

    @property
    def start_s(self) -> float:
        return float(self.time_s[self.offsets[:-1]].min())

    @property
    def end_s(self) -> float:
        return float(self.time_s[self.offsets[1:] - 1].max())

    def arrays(self) -> tuple:
        """``(offsets, time, position, control_of, controls)`` as the compiled kernels take them."""
        return self.offsets, self.time_s, self.position_m, self.control_of, self.controls_m

    def positions_at(self, time_s, drones=None) -> np.ndarray:
        """(D, T, 3) m: the ``drones`` (default all) at ``time_s`` (T,) s."""
        drones = np.arange(self.n_drones) if drones is None else np.asarray(drones, np.int64).ravel()
        return positions_at(*self.arrays(), drones, np.atleast_1d(np.asarray(time_s, float)))

    def keypoints(self, drone: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One drone's ``(time_s (k,), position_m (k, 3), controls_m (k, 2, 3))``, NaN controls on
        straight segments and on the first keypoint."""
        lo, hi = self.offsets[drone], self.offsets[drone + 1]
        controls = np.full((hi - lo, 2, 3), np.nan)
        if self.control_of.size:
            rows = self.control_of[lo:hi]
            controls[rows >= 0] = self.controls_m[rows[rows >= 0]]
        return self.time_s[lo:hi], np.asarray(self.position_m[lo:hi], float), controls


def _check(names, offsets, time_s, position_m, control_of, controls_m) -> None:
    if len(names) == 0:
        raise ShowFormatError("the show has no drones")
    counts = np.diff(offsets)
    if (counts < 1).any():
        raise ShowFormatError(f"drone {names[int(np.argmax(counts < 1))]!r}: no keypoints")
    if len(set(names)) != len(names):
        twice = [name for name, count in Counter(names).items() if count > 1]
        raise ShowFormatError(f"drone names must be distinct: {', '.join(map(repr, twice[:5]))} "
                              f"{'is' if len(twice) == 1 else 'are'} there more than once")
    if not np.isfinite(time_s).all():
        _fail(names, offsets, int(np.argmax(~np.isfinite(time_s))), "time is not a finite number")
    if (np.abs(time_s) > MAX_SHOW_S).any():
        row = int(np.argmax(np.abs(time_s) > MAX_SHOW_S))
        _fail(names, offsets, row, f"time {float(time_s[row]):.6g} s is beyond {MAX_SHOW_S:.0f} s (24 h), the "
                                   "longest show read")
    bad = ~np.isfinite(position_m).all(axis=1)
    if bad.any():
        _fail(names, offsets, int(np.argmax(bad)), "position is not three finite numbers")
    far = (np.abs(position_m) > MAX_COORDINATE_M).any(axis=1)
    if far.any():
        row = int(np.argmax(far))
        _fail(names, offsets, row, f"position {np.asarray(position_m[row], float).tolist()} m is beyond "
                                   f"{MAX_COORDINATE_M:.0e} m of the origin")
    if control_of.size and (control_of >= 0).any():
        rows = np.flatnonzero(control_of >= 0)
        if (np.isin(rows, offsets[:-1])).any():
            _fail(names, offsets, int(rows[np.isin(rows, offsets[:-1])][0]), "the first keypoint has control points")
        bad = ~np.isfinite(controls_m[control_of[rows]]).all(axis=(1, 2))
        if bad.any():
            _fail(names, offsets, int(rows[np.argmax(bad)]), "control points are not finite numbers")
        far = (np.abs(controls_m[control_of[rows]]) > MAX_COORDINATE_M).any(axis=(1, 2))
        if far.any():
            _fail(names, offsets, int(rows[np.argmax(far)]), f"a control point is beyond {MAX_COORDINATE_M:.0e} m "
                                                            "of the origin")
    steps = np.diff(time_s)
    steps[offsets[1:-1] - 1] = 1.0  # between drones
    short = steps < MIN_STEP_S
    if short.any():
        k = int(np.argmax(short)) + 1
        previous = time_s[k - 1]
        _fail(names, offsets, k, f"time {'goes back' if time_s[k] < previous else 'stands still'} "
                                 f"({previous:.3f} s -> {time_s[k]:.3f} s; times must increase by 1 ms or more)")


def _fail(names, offsets, row: int, message: str):
    drone = int(np.searchsorted(offsets, row, side="right")) - 1
    raise ShowFormatError(f"drone {names[drone]!r}: keypoint {row - offsets[drone] + 1}: {message}")


def make_show(names, times, positions, controls=None, *, validation=None, lights=None) -> Show:
    """A :class:`Show` from per-drone lists.

    Parameters
    ----------
    names : sequence of str
        One per drone.
    times, positions : sequences of array_like
        ``times[i]`` (k_i,) s and ``positions[i]`` (k_i, 3) m: drone ``i``'s keypoints (float32
        positions stay float32 when every drone's are).
    controls : sequence of array_like, optional
        ``controls[i]`` (k_i, 2, 3) m: the control points of the segment ending at each keypoint,
        NaN rows for straight segments (row 0 must be NaN).
    validation : dict, optional
        The show file's ``settings.validation``.
    lights : tuple, optional
        Each drone's light program (base64) or None.

    Returns
    -------
    Show

    Raises
    ------
    ShowFormatError
        Naming the drone (and keypoint): no drones, unequal lengths, non-finite numbers, times that
        do not increase by 1 ms or more, control points on a first keypoint.
    """
    names = tuple(str(name) for name in names)
    if len(names) == 0:
        raise ShowFormatError("the show has no drones")
    if not (len(times) == len(positions) == len(names)) or (controls is not None and len(controls) != len(names)):
        raise ShowFormatError(f"{len(names)} names but {len(times)} time lists and {len(positions)} position lists")
    flat_t, flat_p, flat_c = [], [], []
    for i, name in enumerate(names):
        try:
            t = np.asarray(times[i], float).reshape(-1)
            p = np.asarray(positions[i])
            p = p if p.dtype == np.float32 else np.asarray(p, float)
            c = None if controls is None else np.asarray(controls[i], float)
        except (TypeError, ValueError):
            raise ShowFormatError(f"drone {name!r}: times and positions must be numbers") from None
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] != t.shape[0]:
            raise ShowFormatError(f"drone {name!r}: {t.shape[0]} times but positions of shape {p.shape} "
                                  f"(need {t.shape[0]} x 3)")
        if c is not None and c.shape != (t.shape[0], 2, 3):
            raise ShowFormatError(f"drone {name!r}: controls of shape {c.shape}, need {t.shape[0]} x 2 x 3")
        flat_t.append(t)
        flat_p.append(p)
        flat_c.append(c)
    offsets = np.concatenate([[0], np.cumsum([t.shape[0] for t in flat_t])]).astype(np.int64)
    time_s, position_m = np.concatenate(flat_t), np.concatenate(flat_p)
    del flat_t, flat_p
    control_of, controls_m = np.zeros(0, np.int32), np.zeros((0, 2, 3))
    if controls is not None:
        every = np.concatenate(flat_c)
        curved = ~np.isnan(every).all(axis=(1, 2))
        if curved.any():
            control_of = np.full(time_s.shape[0], -1, np.int32)
            control_of[curved] = np.arange(int(curved.sum()), dtype=np.int32)
            controls_m = every[curved]
    _check(names, offsets, time_s, position_m, control_of, controls_m)
    return Show(names, offsets, time_s, position_m, control_of, controls_m, dict(validation or {}), lights)


@njit(cache=True)
def _tangents(offsets, time_s, position_m, out):
    for i in range(offsets.size - 1):
        lo, hi = offsets[i], offsets[i + 1]
        if hi - lo < 2:
            continue
        for c in range(3):
            out[lo, c] = (float(position_m[lo + 1, c]) - float(position_m[lo, c])) / (time_s[lo + 1] - time_s[lo])
            out[hi - 1, c] = (float(position_m[hi - 1, c]) - float(position_m[hi - 2, c])) / \
                (time_s[hi - 1] - time_s[hi - 2])
        for k in range(lo + 1, hi - 1):
            before, after = time_s[k] - time_s[k - 1], time_s[k + 1] - time_s[k]
            a = -after / (before * (before + after))
            b = (after - before) / (before * after)
            w = before / (after * (before + after))
            for c in range(3):
                out[k, c] = (a * float(position_m[k - 1, c]) + b * float(position_m[k, c])
                             + w * float(position_m[k + 1, c]))


def sample_tangents(offsets, time_s, position_m) -> np.ndarray:
    """(K, 3) m/s: each drone's velocity at its samples, as :func:`numpy.gradient` gives it per drone
    (second-order differences inside, one-sided at both ends, zero for a single sample), for every
    drone at once on the flat layout of :class:`Show` (compiled; float32 positions give float32)."""
    position_m = np.asarray(position_m)
    if position_m.dtype != np.float32:
        position_m = np.asarray(position_m, float)
    out = np.zeros(position_m.shape, position_m.dtype)
    _tangents(np.asarray(offsets, np.int64), np.asarray(time_s, float), position_m, out)
    return out


def join_shows(shows, *, validation=None, lights=None) -> Show:
    """One :class:`Show` of the drones of ``shows`` (a sequence), in order (validation and lights
    as in :func:`make_show`)."""
    shows = list(shows)
    if not shows:
        raise ShowFormatError("the show has no drones")
    if len(shows) == 1:
        only = shows[0]
        return Show(only.names, only.offsets, only.time_s, only.position_m, only.control_of, only.controls_m,
                    dict(validation or {}), lights)
    keypoints = np.cumsum([0] + [show.n_keypoints for show in shows])
    controls = np.cumsum([0] + [show.controls_m.shape[0] for show in shows])
    offsets = np.concatenate([shows[0].offsets[:1]] + [show.offsets[1:] + base for show, base in
                                                       zip(shows, keypoints[:-1])]).astype(np.int64)
    control_of = np.zeros(0, np.int32)
    if any(show.curved for show in shows):
        control_of = np.concatenate([np.where(show.control_of >= 0, show.control_of + base, -1) if show.control_of.size
                                     else np.full(show.n_keypoints, -1) for show, base in zip(shows, controls[:-1])])
        control_of = control_of.astype(np.int32)
    return Show(tuple(name for show in shows for name in show.names), offsets,
                np.concatenate([show.time_s for show in shows]), np.concatenate([show.position_m for show in shows]),
                control_of, np.concatenate([show.controls_m.reshape(-1, 2, 3) for show in shows]),
                dict(validation or {}), lights)


def frame_counts(alive, n_frames: int, n_drones: int) -> np.ndarray:
    """(N,) frames each drone flies: up to (not including) its first frame not ``alive`` (T, N), at
    least one; all ``n_frames`` when ``alive`` is None."""
    if alive is None:
        return np.full(n_drones, n_frames, np.int64)
    dead = ~np.asarray(alive, bool)
    return np.maximum(np.where(dead.any(axis=0), np.argmax(dead, axis=0), n_frames), 1).astype(np.int64)


def flatten_frames(frames, offsets, dtype=np.float64) -> np.ndarray:
    """(K, 3): ``frames`` (T, N, 3) (an array or an h5py dataset, read 64 frames at a time) laid out
    drone after drone, drone ``i`` keeping its first ``offsets[i + 1] - offsets[i]`` frames."""
    out = np.empty((int(offsets[-1]), 3), dtype)
    counts = np.diff(offsets)
    n_frames = frames.shape[0]
    full = bool((counts == n_frames).all())
    by_drone = out.reshape(len(counts), n_frames, 3) if full else None
    for start in range(0, n_frames, 64):
        block = np.asarray(frames[start:start + 64], dtype)  # (F, N, 3)
        stop = start + block.shape[0]
        if full:
            by_drone[:, start:stop] = block.transpose(1, 0, 2)
            continue
        for i in np.flatnonzero(counts > start):
            end = min(stop, counts[i])
            out[offsets[i] + start:offsets[i] + end] = block[:end - start, i]
    return out


def show_from_frames(names, time_s, position_m, alive=None, *, validation=None, lights=None) -> Show:
    """A :class:`Show` of drones sharing one timeline, straight between frames.

    Parameters
    ----------
    names : sequence of str
        One per drone.
    time_s : array_like
        (T,) s, strictly increasing.
    position_m : array or h5py dataset
        (T, N, 3) m; float32 stays float32.
    alive : array_like, optional
        (T, N) bool: a drone's trajectory ends at the frame before its first frame not alive (a
        lost drone then holds where it was lost).
    validation, lights
        As in :func:`make_show`.

    Returns
    -------
    Show
    """
    time_s = np.asarray(time_s, float).reshape(-1)
    frames = position_m.shape[0] if hasattr(position_m, "shape") else len(position_m)
    if frames != time_s.shape[0] or len(position_m.shape) != 3 or position_m.shape[2] != 3:
        raise ShowFormatError(f"{time_s.shape[0]} times but positions of shape {tuple(position_m.shape)} "
                              "(need frames x drones x 3)")
    names = tuple(str(name) for name in names)
    n = position_m.shape[1]
    if n != len(names):
        raise ShowFormatError(f"{len(names)} names for {n} drones")
    if n == 0:
        raise ShowFormatError("the show has no drones")
    dtype = np.float32 if np.asarray(position_m[:1]).dtype == np.float32 else np.float64
    counts = frame_counts(alive, time_s.shape[0], n)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    position = flatten_frames(position_m, offsets, dtype)
    times = np.concatenate([time_s[:count] for count in counts]) if alive is not None else np.tile(time_s, n)
    empty = np.zeros(0, np.int32)
    _check(names, offsets, times, position, empty, np.zeros((0, 2, 3)))
    return Show(names, offsets, times, position, empty, np.zeros((0, 2, 3)), dict(validation or {}), lights)
