"""Crazyswarm2 / Crazyflie trajectories: each drone's recorded path as piecewise 7th-order
polynomials, the CSV that Crazyswarm2's ``uav_trajectory.Trajectory.loadcsv`` reads and
``cf.uploadTrajectory`` sends to the Crazyflie's high-level commander.

Layout (github.com/whoenig/uav_trajectories, Crazyswarm2's ``crazyflie_py/uav_trajectory.py``):
a header row ``Duration,x^0,...,x^7,y^0,...,y^7,z^0,...,z^7,yaw^0,...,yaw^7``, then one row per
piece: its duration in s, then for x, y, z (m) and yaw (rad, here 0) the coefficients of
``t^0 … t^7``, ``t`` in seconds from the piece's start.

Fit: pieces are grown greedily over the recorded samples; on each, per axis, a least-squares fit
to the samples under four equality constraints — position and velocity at both ends equal the
recording — so consecutive pieces join with continuous position and velocity. A piece is accepted
when the polynomial stays within ``max_deviation_m`` of the recorded path at every sample and at
every midpoint between samples (there the path is the cubic through the two samples' positions
and velocities); otherwise it is halved. The largest deviation found is returned with the fit.
The Crazyflie holds about 30 pieces in its trajectory memory (4 KB): longer recordings need
uploading in parts, which the report says.

Peaks (:func:`derivative_peaks`): the largest norm of a derivative of the fitted polynomials (what
the Crazyflie flies), sampled on a grid inside each piece and bounded between the grid points:
for a function whose second derivative is at most ``M`` in norm, the distance to the straight
chord between two grid points ``δ`` apart is at most ``M δ² / 8``; applied to the derivatives of
orders ``m``, ``m + 2``, … up to the seventh (constant on a piece), that gives a certified upper
bound on each piece. Pieces join with continuous position and velocity only, so acceleration and
above are bounded piece by piece, never across a join.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["HEADER", "Poly7Fit", "fit_poly7", "evaluate", "room_transform", "run_bounding_box", "CRAZYFLIE_MAX_PIECES",
           "PieceGrid", "piece_grid", "derivative_samples", "segment_argmax",
           "derivative_peaks", "Poly7Table"]

HEADER = "Duration," + ",".join(f"{axis}^{k}" for axis in ("x", "y", "z", "yaw") for k in range(8))
CRAZYFLIE_MAX_PIECES = 30
MAX_PIECE_SAMPLES = 40


@dataclass(frozen=True)
class Poly7Fit:
    """``durations`` (P,) s and ``coefficients`` (P, 3, 8) (x, y, z; ascending powers of t in s);
    ``max_deviation_m`` the largest distance to the recording at the checked points."""

    durations: np.ndarray
    coefficients: np.ndarray
    max_deviation_m: float

    def rows(self) -> np.ndarray:
        """(P, 33) the CSV rows: duration, x^0..x^7, y^0..y^7, z^0..z^7, yaw^0..yaw^7 (yaw 0)."""
        yaw = np.zeros((len(self.durations), 8))
        return np.column_stack([self.durations, self.coefficients.reshape(len(self.durations), 24), yaw])


def _basis(s, derivative=0):
    """Rows of s^k (k = 0..7) or their derivative in s, for normalised time s in [0, 1]."""
    s = np.atleast_1d(np.asarray(s, float))
    k = np.arange(8)
    if derivative == 0:
        return s[:, None] ** k
    factor = np.where(k >= 1, k, 0)
    return factor * np.where(k >= 1, s[:, None] ** np.maximum(k - 1, 0), 0.0)


def _fit_piece(t, p, v):
    """Constrained least squares on one piece; returns (coefficients (3, 8) in seconds, deviation)."""
    duration = t[-1] - t[0]
    s = (t - t[0]) / duration
    design = _basis(s)
    constraints = np.vstack([_basis(0.0), _basis(1.0), _basis(0.0, 1), _basis(1.0, 1)])
    ridge = 1e-10 * np.eye(8)
    kkt = np.block([[2 * design.T @ design + ridge, constraints.T], [constraints, np.zeros((4, 4))]])
    coefficients = np.empty((3, 8))
    for axis in range(3):
        target = np.array([p[0, axis], p[-1, axis], v[0, axis] * duration, v[-1, axis] * duration])
        solution = np.linalg.solve(kkt, np.concatenate([2 * design.T @ p[:, axis], target]))
        coefficients[axis] = solution[:8]
    # the path between samples: the cubic Hermite through both samples' positions and velocities
    mid_s = (s[:-1] + s[1:]) / 2
    h = np.diff(t)[:, None]
    reference_mid = (p[:-1] + p[1:]) / 2 + h * (v[:-1] - v[1:]) / 8
    fitted = np.stack([_basis(s) @ coefficients[a] for a in range(3)], axis=1)
    fitted_mid = np.stack([_basis(mid_s) @ coefficients[a] for a in range(3)], axis=1)
    deviation = max(float(np.linalg.norm(fitted - p, axis=1).max()),
                    float(np.linalg.norm(fitted_mid - reference_mid, axis=1).max()) if mid_s.size else 0.0)
    in_seconds = coefficients / duration ** np.arange(8)
    return in_seconds, deviation


def fit_poly7(time_s, position_m, velocity_mps, max_deviation_m: float = 0.05) -> Poly7Fit:
    """Fit one drone's recording (K samples: time (K,) s increasing, position and velocity (K, 3))."""
    t = np.asarray(time_s, float)
    p, v = np.asarray(position_m, float), np.asarray(velocity_mps, float)
    if t.ndim != 1 or t.size < 2 or p.shape != (t.size, 3) or v.shape != (t.size, 3):
        raise ValueError(f"time_s, position_m, velocity_mps: need K >= 2 samples as (K,), (K, 3), (K, 3); "
                         f"got {t.shape}, {p.shape}, {v.shape}")
    if not (np.isfinite(t).all() and np.isfinite(p).all() and np.isfinite(v).all()) or (np.diff(t) <= 0).any():
        raise ValueError("time_s: must increase strictly, and every value be finite")
    if not (max_deviation_m > 0 and math.isfinite(max_deviation_m)):
        raise ValueError(f"max_deviation_m: must be a positive number of metres, got {max_deviation_m!r}")
    durations, pieces, worst = [], [], 0.0
    start = 0
    while start < t.size - 1:
        end = min(start + MAX_PIECE_SAMPLES, t.size - 1)
        while True:
            coefficients, deviation = _fit_piece(t[start:end + 1], p[start:end + 1], v[start:end + 1])
            if deviation <= max_deviation_m or end == start + 1:
                break
            end = start + max(1, (end - start) // 2)
        durations.append(t[end] - t[start])
        pieces.append(coefficients)
        worst = max(worst, deviation)
        start = end
    return Poly7Fit(np.array(durations), np.array(pieces), worst)


def evaluate(fit: Poly7Fit, time_s) -> np.ndarray:
    """(K, 3) positions of the piecewise polynomial at ``time_s`` (s from its start; clamped)."""
    t = np.clip(np.atleast_1d(np.asarray(time_s, float)), 0.0, float(fit.durations.sum()))
    starts = np.concatenate([[0.0], np.cumsum(fit.durations)[:-1]])
    piece = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(fit.durations) - 1)
    local = t - starts[piece]
    powers = local[:, None] ** np.arange(8)
    return np.einsum("kp,kap->ka", powers, fit.coefficients[piece])


def run_bounding_box(run) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) (3,) m, world frame: the box of every finite position and slot of a run (the
    viewer's box; high exceeds low by at least 1 µm; (0, 1) when nothing is finite)."""
    boxes = []
    for array in (run.position, run.slot_position):
        points = np.asarray(array, float).reshape(-1, 3)
        points = points[np.isfinite(points).all(axis=1)]
        if points.size:
            boxes.append((points.min(axis=0), points.max(axis=0)))
    if not boxes:
        return np.zeros(3), np.ones(3)
    low = np.min([box[0] for box in boxes], axis=0)
    return low, low + np.maximum(np.max([box[1] for box in boxes], axis=0) - low, 1e-6)


def room_transform(positions_box_low, positions_box_high, scale: float, origin) -> tuple[np.ndarray, np.ndarray]:
    """``(reference, origin)`` of ``p' = origin + scale · (p − reference)``: the reference is the
    run's bounding-box centre in x, y and its floor in z, so a scaled show stands on the room's
    floor around ``origin`` (m)."""
    low, high = np.asarray(positions_box_low, float), np.asarray(positions_box_high, float)
    reference = np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, low[2]])
    return reference, np.asarray(origin, float)


@dataclass(frozen=True)
class PieceGrid:
    """Points inside each piece of a fit: ``piece`` (Q,) the piece of each point, ``local_s`` (Q,) s
    from that piece's start (both ends included), ``time_s`` (Q,) s from the fit's start,
    ``starts`` (P,) the index of each piece's first point and ``step_s`` (P,) its spacing."""

    piece: np.ndarray
    local_s: np.ndarray
    time_s: np.ndarray
    starts: np.ndarray
    step_s: np.ndarray


def piece_grid(fit: Poly7Fit, step_s: float) -> PieceGrid:
    """Evenly spaced points in each piece, at most ``step_s`` (s) apart, both ends included."""
    if not (step_s > 0 and math.isfinite(step_s)):
        raise ValueError(f"step_s: must be a positive number of seconds, got {step_s!r}")
    intervals = np.maximum(1, np.ceil(fit.durations / step_s - 1e-9).astype(int))
    counts = intervals + 1
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    piece = np.repeat(np.arange(len(fit.durations)), counts)
    spacing = fit.durations / intervals
    local = (np.arange(counts.sum()) - starts[piece]) * spacing[piece]
    piece_start = np.concatenate([[0.0], np.cumsum(fit.durations)[:-1]])
    return PieceGrid(piece, local, piece_start[piece] + local, starts, spacing)


def derivative_samples(fit: Poly7Fit, grid: PieceGrid, order: int) -> np.ndarray:
    """(Q, 3) the ``order``-th time derivative (m/s^order) of the polynomials at the grid's points
    (one-sided at the joins: each piece's own ends)."""
    if not 0 <= order <= 7:
        raise ValueError(f"order: a derivative of a 7th-order polynomial, 0..7, got {order!r}")
    values = np.empty((grid.piece.size, 3))
    counts = np.diff(np.append(grid.starts, grid.piece.size))
    powers = np.arange(8 - order)
    falling = np.array([math.perm(k, order) for k in range(order, 8)], float)
    for count in np.unique(counts):  # pieces with as many points share one normalised grid
        pieces = np.flatnonzero(counts == count)
        basis = falling * np.linspace(0.0, 1.0, count)[:, None] ** powers  # (count, 8 - order)
        scaled = fit.coefficients[pieces, :, order:] * fit.durations[pieces, None, None] ** powers
        rows = grid.starts[pieces][:, None] + np.arange(count)
        values[rows.ravel()] = (scaled @ basis.T).transpose(0, 2, 1).reshape(-1, 3)
    return values


def segment_argmax(values, starts) -> np.ndarray:
    """Index of the first largest of ``values`` (Q,) in each contiguous segment beginning at
    ``starts`` (S,) (every segment non-empty)."""
    values = np.asarray(values)
    segment = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(values))))
    best = np.flatnonzero(values == np.maximum.reduceat(values, starts)[segment])
    return best[np.unique(segment[best], return_index=True)[1]]


def derivative_peaks(fit: Poly7Fit, grid: PieceGrid, orders=(1, 2)) -> dict:
    """Per requested order (1..7), ``(sampled, bound, at)`` (P,) each: per piece, the largest norm
    of that derivative at the grid's points, a certified upper bound of it over the whole piece
    (the chord argument of the module's docstring, through orders ``order + 2``, ... ≤ 7), and the
    grid index where the sampled largest is. Each derivative is evaluated once."""
    norms = {m: np.linalg.norm(derivative_samples(fit, grid, m), axis=1)
             for m in sorted({m for order in orders for m in range(order, 8, 2)})}
    sampled = {m: np.maximum.reduceat(values, grid.starts) for m, values in norms.items()}
    peaks = {}
    for order in orders:
        bound = np.zeros(len(fit.durations))
        for m in range(7 - (7 - order) % 2, order - 1, -2):
            bound = sampled[m] + bound * grid.step_s ** 2 / 8
        peaks[order] = (sampled[order], bound, segment_argmax(norms[order], grid.starts))
    return peaks


class Poly7Table:
    """Several drones' fits in one table, evaluated for many (drone, time) pairs at once: drone
    ``k`` flies ``fits[k]`` from show time ``start_s[k]`` (s), holding its first point before and its
    last point after (as the Crazyflie's high-level commander does)."""

    def __init__(self, fits, start_s):
        self.pieces = np.array([len(fit.durations) for fit in fits])
        self.first = np.concatenate([[0], np.cumsum(self.pieces)[:-1]])
        self.coefficients = np.concatenate([fit.coefficients for fit in fits])
        self.piece_start = np.concatenate([np.concatenate([[0.0], np.cumsum(fit.durations)[:-1]]) for fit in fits])
        self.start_s = np.asarray(start_s, float)
        self.total_s = np.array([float(fit.durations.sum()) for fit in fits])
        self._span = float(self.total_s.max()) + 1.0
        self._keys = np.repeat(np.arange(len(fits)), self.pieces) * self._span + self.piece_start

    def at(self, drone, time_s) -> np.ndarray:
        """(..., 3) positions (m) of ``drone`` (int array) at show time ``time_s`` (s), broadcast."""
        drone, time_s = np.broadcast_arrays(np.asarray(drone, int), np.asarray(time_s, float))
        local = np.clip(time_s - self.start_s[drone], 0.0, self.total_s[drone])
        piece = np.searchsorted(self._keys, drone * self._span + local, side="right") - 1
        piece = np.clip(piece, self.first[drone], self.first[drone] + self.pieces[drone] - 1)
        local = (local - self.piece_start[piece])[..., None]
        values = np.zeros(drone.shape + (3,))
        for k in range(7, -1, -1):
            values = values * local + self.coefficients[piece, :, k]
        return values
