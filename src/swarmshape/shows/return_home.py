"""Smart return to home: every drone to its home on its own path, staggered, collision-free.

``plan_smart_rth(source, target, ...)`` answers Skybrush Studio's ``operations/plan-smart-rth``
(model ``"straight_line_with_neck"``): drone ``i`` flies from ``source[i]`` to ``target[i]`` (or,
with ``matching="optimal"``, to the home :func:`swarmshape.assignment.assign` gives it at the least
total squared distance). The plugin draws the answer as LINEAR keyframes — ``(0, p)``,
``(start, p)``, the inner points ``[t, x, y, z]``, ``(start + duration, q)`` — then lands each
drone straight down (``sbstudio/plugin/operators/return_to_home.py``), so a drone's motion *is*
the piecewise-linear path through those points, and that is what is planned and checked.

**Path.** A straight line from the source to the *neck* point ``min_distance`` above the home,
then straight down to the home (one vertical segment when the source is already above or below
it): the last ``min_distance`` of every approach is vertical, so no drone sweeps sideways over
its neighbours' homes.

**Profile.** Each segment is flown rest to rest with the time-optimal trapezoid under the speed
limit along it (horizontal speed ``<= max_velocity_xy``, vertical ``<= max_velocity_z``) and
``max_acceleration``; the accelerating and braking parts are cut into equal pieces of at most
``knot_interval_s`` and the cruise is one piece. Between knots a drone moves at the piece's
average speed (within the limits), and the velocity interpolated between the midpoints of
consecutive pieces (from rest before the start to rest after the end) changes at most
``max_acceleration`` per second: a sampled check at the knot spacing sees the limit, no more.

**Schedule (prioritised planning).** Only pieces (knot to knot) of two paths that come within
``min_distance`` of each other can bring their drones that close: paths are cut into straight
chunks at most ``2 · min_distance`` long, compared in a uniform grid, then by exact segment
distances. A drone may be scheduled only after every drone whose source lies near its path (it
must not be hovering there when this one passes) and every drone whose path passes near its home
(it must not be hovering there yet); among those free, the longest flights go first. Each takes
the earliest start ``>= 0`` outside its **forbidden intervals**: for a close piece pair, the
starts at which the two come within the distance form one interval, exactly — in the piece's own
time ``τ`` and the absolute time ``t`` the relative position is affine, so the close set is the
intersection of a box with a (possibly degenerate) ellipse, convex, and ``s = t − τ`` ranges over
an interval whose ends lie at the box's corners, where its edges cross the ellipse, or where
``s`` is extreme on the ellipse (all solved in closed form); a hover against a piece gives a
half-line. A sweep over the sorted intervals finds the earliest free start. Where a cycle of
sources on each other's paths leaves no start free, the drones standing in the way are taken
out, this drone placed ever later (0.25 s steps) and they put back, until all fit. Finally every
close pair's closest approach is computed again, exactly (per interval between both drones'
knots, the minimum of a quadratic); a plan that fails is not returned (``ValueError``).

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
from swarmshape.shows.point_pairs import check_distinct, heap_pop, heap_push

__all__ = ["SmartRTHPlan", "plan_smart_rth", "timeline_clearance", "RTH_MODELS", "KNOT_INTERVAL_S",
           "MAX_CANDIDATE_PIECE_PAIRS", "TOLERANCE_M"]

RTH_MODELS = ("straight_line_with_neck",)
KNOT_INTERVAL_S = 0.25
MAX_CANDIDATE_PIECE_PAIRS = 40_000_000  # pairs of close path pieces planned with at most (memory)
_REPAIR_ATTEMPTS = 4000
_REPAIR_STEP_S = 0.25
_SHRINK_M = 0.5 * 1e-9  # forbidden intervals: closer than the distance to keep less this (rounding)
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
        owner = np.repeat(np.arange(self.start_times_s.shape[0]), np.diff(self.knot_offsets))
        rows = np.column_stack([self.start_times_s[owner] + self.knot_times_s, self.knot_positions_m]).tolist()
        return [rows[a + 1:b - 1] if b - a > 2 else [] for a, b in zip(self.knot_offsets[:-1].tolist(),
                                                                      self.knot_offsets[1:].tolist())]

    def to_wire(self) -> dict:
        """The ``plan-smart-rth`` answer as Skybrush Studio reads it, plus clearance and limits."""
        wire = {"version": 1, "start_times": self.start_times_s.tolist(), "durations": self.durations_s.tolist(),
                "inner_points": self.inner_points(), "clearance": self.clearance_m,
                "total_duration": self.total_duration_s}
        if self.mapping is not None:
            wire["mapping"] = self.mapping
        return wire


# ----------------------------------------------------------------------------------------- paths


@njit(cache=True)
def _segment_knots(length, speed, accel, dt, out_t, out_s, at):
    """Append the knots (time, distance) after 0 of a rest-to-rest trapezoid; return the new count."""
    if length <= 0.0:
        return at
    if length >= speed * speed / accel:
        ta, tc, vp = speed / accel, length / speed - speed / accel, speed
    else:
        ta = np.sqrt(length / accel)
        tc, vp = 0.0, accel * np.sqrt(length / accel)
    m = max(1, int(np.ceil(ta / dt - 1e-9)))
    t0 = out_t[at - 1]
    for k in range(1, m + 1):
        tau = k * ta / m
        out_t[at] = t0 + tau
        out_s[at] = 0.5 * accel * tau * tau
        at += 1
    cruise_end = 0.5 * accel * ta * ta + vp * tc
    if tc > 0.0:
        out_t[at] = t0 + ta + tc
        out_s[at] = cruise_end
        at += 1
    for k in range(1, m + 1):
        tau = k * ta / m
        out_t[at] = t0 + ta + tc + tau
        out_s[at] = cruise_end + vp * tau - 0.5 * accel * tau * tau if k < m else length
        at += 1
    return at


@njit(cache=True)
def _segment_limit(d, vxy, vz):
    """Largest speed along the unit direction ``d`` with horizontal <= vxy and vertical <= vz."""
    h = np.sqrt(d[0] * d[0] + d[1] * d[1])
    limit = np.inf
    if h > 1e-12:
        limit = vxy / h
    if abs(d[2]) > 1e-12:
        limit = min(limit, vz / abs(d[2]))
    return limit


@njit(cache=True)
def _build_paths(vertices, vertex_offsets, vxy, vz, accel, dt):
    """Knot times and positions of every drone's polyline flown segment by segment, rest to rest."""
    n = vertex_offsets.shape[0] - 1
    counts = np.ones(n, dtype=np.int64)
    for i in range(n):
        for v in range(vertex_offsets[i], vertex_offsets[i + 1] - 1):
            d = vertices[v + 1] - vertices[v]
            length = np.sqrt((d * d).sum())
            if length > 0.0:
                speed = _segment_limit(d / length, vxy, vz)
                ta = min(speed / accel, np.sqrt(length / accel))
                counts[i] += 2 * max(1, int(np.ceil(ta / dt - 1e-9))) + 1
    offsets = np.zeros(n + 1, dtype=np.int64)
    offsets[1:] = np.cumsum(counts)
    times = np.zeros(offsets[-1])
    positions = np.zeros((offsets[-1], 3))
    distance = np.zeros(offsets[-1])
    ends = np.zeros(n + 1, dtype=np.int64)
    vmax = np.zeros(n)
    for i in range(n):
        at = offsets[i]
        times[at] = 0.0
        positions[at] = vertices[vertex_offsets[i]]
        at += 1
        for v in range(vertex_offsets[i], vertex_offsets[i + 1] - 1):
            d = vertices[v + 1] - vertices[v]
            length = np.sqrt((d * d).sum())
            if length <= 0.0:
                continue
            u = d / length
            speed = _segment_limit(u, vxy, vz)
            vmax[i] = max(vmax[i], min(speed, np.sqrt(length * accel)))
            begin = at
            at = _segment_knots(length, speed, accel, dt, times, distance, at)
            for k in range(begin, at):
                positions[k] = vertices[v] + u * distance[k]
            positions[at - 1] = vertices[v + 1]
        ends[i] = at
    # compact (the counts were upper bounds: cruise pieces are optional)
    keep = np.zeros(offsets[-1], dtype=np.bool_)
    for i in range(n):
        keep[offsets[i]:ends[i]] = True
    new_offsets = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        new_offsets[i + 1] = new_offsets[i] + ends[i] - offsets[i]
    return new_offsets, times[keep], positions[keep], vmax


# ----------------------------------------------------------------------------------------- geometry


@njit(cache=True)
def _point_segment(p, a, b):
    d = b - a
    dd = (d * d).sum()
    t = 0.0
    if dd > 0.0:
        t = min(1.0, max(0.0, ((p - a) * d).sum() / dd))
    r = a + t * d - p
    return np.sqrt((r * r).sum())


@njit(cache=True)
def _segment_segment(p1, q1, p2, q2):
    """Distance between segments [p1, q1] and [p2, q2] (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = (d1 * d1).sum(), (d2 * d2).sum(), (d2 * r).sum()
    if a <= 1e-18 and e <= 1e-18:
        return np.sqrt((r * r).sum())
    if a <= 1e-18:
        s, t = 0.0, min(1.0, max(0.0, f / e))
    else:
        c = (d1 * r).sum()
        if e <= 1e-18:
            t, s = 0.0, min(1.0, max(0.0, -c / a))
        else:
            b = (d1 * d2).sum()
            denom = a * e - b * b
            s = min(1.0, max(0.0, (b * f - c * e) / denom)) if denom > 1e-18 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t, s = 0.0, min(1.0, max(0.0, -c / a))
            elif t > 1.0:
                t, s = 1.0, min(1.0, max(0.0, (b - c) / a))
    w = p1 + d1 * s - (p2 + d2 * t)
    return np.sqrt((w * w).sum())


@njit(cache=True)
def _point_path(p, vertices, begin, end):
    best = np.inf
    for v in range(begin, end - 1):
        best = min(best, _point_segment(p, vertices[v], vertices[v + 1]))
    if end - begin == 1:
        r = vertices[begin] - p
        best = np.sqrt((r * r).sum())
    return best


@njit(cache=True)
def _chunks(times, positions, offsets, longest):
    """Straight chunks at most ``longest`` long covering every path: runs of consecutive collinear
    pieces, and a long piece in several parts. Each names its pieces ``first..last`` (knot indices
    of their starts); a drone that does not move is one point, named by its only knot."""
    n = offsets.shape[0] - 1
    cap = n
    for k in range(times.shape[0] - 1):  # an upper bound: every piece in its own parts
        d = positions[k + 1] - positions[k]
        cap += int(np.ceil(np.sqrt((d * d).sum()) / longest)) + 1
    a = np.empty((cap, 3))
    b = np.empty((cap, 3))
    lo = np.empty(cap, dtype=np.int64)
    hi = np.empty(cap, dtype=np.int64)
    owner = np.empty(cap, dtype=np.int64)
    m = 0
    for i in range(n):
        k0, k1 = offsets[i], offsets[i + 1] - 1  # knots; pieces k0 .. k1 - 1
        if k1 == k0:
            a[m], b[m], lo[m], hi[m], owner[m] = positions[k0], positions[k0], k0, k0, i
            m += 1
            continue
        k = k0
        while k < k1:
            d = positions[k + 1] - positions[k]
            length = np.sqrt((d * d).sum())
            if length > longest:  # one piece in parts
                parts = int(np.ceil(length / longest))
                for q in range(parts):
                    a[m] = positions[k] + d * (q / parts)
                    b[m] = positions[k] + d * ((q + 1) / parts)
                    lo[m], hi[m], owner[m] = k, k, i
                    m += 1
                k += 1
                continue
            last = k  # a run of collinear pieces while it stays short enough
            total = length
            while last + 1 < k1:
                e = positions[last + 2] - positions[last + 1]
                el = np.sqrt((e * e).sum())
                if total + el > longest or (d * e).sum() < (1.0 - 1e-9) * length * el:
                    break
                last += 1
                total += el
            a[m], b[m], lo[m], hi[m], owner[m] = positions[k], positions[last + 1], k, last, i
            m += 1
            k = last + 1
    return a[:m], b[:m], lo[:m], hi[:m], owner[:m]


@njit(cache=True)
def _grow(out, m):
    if m < out.shape[0]:
        return out
    grown = np.empty(2 * out.shape[0] + 16, dtype=np.int64)
    grown[:m] = out[:m]
    return grown


@njit(cache=True)
def _close_piece_pairs(chunk_a, chunk_b, lo, hi, owner, positions, last_knot, limit):
    """Piece pairs (knot indices of their starts) of two drones exactly closer than ``limit``.

    Chunks (each at most ``2 · limit`` long) go into a uniform grid of cells ``3 · limit`` wide
    by their midpoints, so two chunks within ``limit`` are in the same or neighbouring cells; a
    pair is examined once (the later chunk in cell order), rejected by its midpoints' distance,
    then by the exact segment distance, and only then are its pieces compared. Nothing holds the
    pairs of chunks, only the close pieces found. A knot that starts no piece (a drone that does
    not move) is a point."""
    c = chunk_a.shape[0]
    mid = 0.5 * (chunk_a + chunk_b)
    half = np.empty(c)
    for x in range(c):
        d = chunk_b[x] - chunk_a[x]
        half[x] = 0.5 * np.sqrt((d * d).sum())
    cell = 3.0 * limit
    low = np.empty(3)
    for axis in range(3):
        low[axis] = mid[:, axis].min()
    cells = np.empty((c, 3), dtype=np.int64)
    keys = np.empty(c, dtype=np.int64)
    width = np.int64(1) << np.int64(21)
    for x in range(c):
        for axis in range(3):
            cells[x, axis] = np.int64((mid[x, axis] - low[axis]) / cell)
        keys[x] = (cells[x, 0] * width + cells[x, 1]) * width + cells[x, 2]
    order = np.argsort(keys)
    sorted_keys = keys[order]
    out_x = np.empty(4 * c + 16, dtype=np.int64)
    out_y = np.empty(4 * c + 16, dtype=np.int64)
    m = 0
    for rank in range(c):
        x = order[rank]
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    cx, cy, cz = cells[x, 0] + dx, cells[x, 1] + dy, cells[x, 2] + dz
                    if cx < 0 or cy < 0 or cz < 0:
                        continue
                    key = (cx * width + cy) * width + cz
                    first = np.searchsorted(sorted_keys, key)
                    for other in range(first, c):
                        if sorted_keys[other] != key:
                            break
                        if other <= rank:
                            continue  # each pair once
                        y = order[other]
                        if owner[x] == owner[y]:
                            continue
                        r = mid[x] - mid[y]
                        reach = limit + half[x] + half[y]
                        if (r * r).sum() >= reach * reach:
                            continue
                        if _segment_segment(chunk_a[x], chunk_b[x], chunk_a[y], chunk_b[y]) >= limit:
                            continue
                        u_, w_ = (x, y) if owner[x] < owner[y] else (y, x)
                        for u in range(lo[u_], hi[u_] + 1):
                            u1 = u if last_knot[u] else u + 1
                            for w in range(lo[w_], hi[w_] + 1):
                                w1 = w if last_knot[w] else w + 1
                                if _segment_segment(positions[u], positions[u1], positions[w], positions[w1]) < limit:
                                    out_x = _grow(out_x, m)
                                    out_y = _grow(out_y, m)
                                    out_x[m], out_y[m] = u, w
                                    m += 1
    return out_x[:m], out_y[:m]


def _close_pieces(times, positions, offsets, limit_m):
    """Every pair of pieces (knot to knot) of two drones' paths closer than ``limit_m``: paths cut
    into straight chunks at most ``2 · limit_m`` long (:func:`_chunks`), compared in a grid
    (:func:`_close_piece_pairs`).

    Returns (P,) arrays: drone ``i < j`` and the global knot index of each one's piece start (of
    its only knot for a drone that does not move).
    """
    n = offsets.shape[0] - 1
    owner_of_knot = np.repeat(np.arange(n), np.diff(offsets))
    chunk_a, chunk_b, lo, hi, owner = _chunks(times, positions, offsets, 2.0 * limit_m)
    last_knot = np.zeros(times.size, dtype=np.bool_)
    last_knot[offsets[1:] - 1] = True
    code_x, code_y = _close_piece_pairs(chunk_a, chunk_b, lo, hi, owner, positions, last_knot, limit_m)
    if code_x.size > MAX_CANDIDATE_PIECE_PAIRS:
        raise ValueError(f"plan-smart-rth: the {n:,} paths pass too close together to plan ({code_x.size:,} pairs "
                         f"of path pieces within {limit_m:g} m, at most {MAX_CANDIDATE_PIECE_PAIRS:,})")
    keys = np.unique(code_x * times.size + code_y)
    code_i, code_j = keys // times.size, keys % times.size
    return owner_of_knot[code_i], owner_of_knot[code_j], code_i, code_j


@njit(cache=True)
def _hover_codes(offsets, drone, code, out):
    """The hover points a piece holds into ``out`` (-1 source, -2 home): their count, and the piece's
    code (-1 for a drone that does not move, whose one point is both)."""
    if offsets[drone + 1] - offsets[drone] == 1:
        out[0], out[1] = -1, -2
        return 2, -1
    count = 0
    if code == offsets[drone]:
        out[count] = -1
        count += 1
    if code == offsets[drone + 1] - 2:
        out[count] = -2
        count += 1
    return count, code


@njit(cache=True)
def _hover_pairs(times, positions, offsets, first, second, code_i, code_j, limit):
    """The piece pairs plus, where a piece starts or ends a path, its hover point against the
    other piece (and both hover points against each other): codes ``-1`` hover at the source,
    ``-2`` hover at home. A point on a piece is no farther from another piece than the piece."""
    out_i = np.empty(9 * first.shape[0], dtype=np.int64)
    out_j = np.empty(9 * first.shape[0], dtype=np.int64)
    out_p = np.empty(9 * first.shape[0], dtype=np.int64)
    hi = np.empty(2, dtype=np.int64)
    hj = np.empty(2, dtype=np.int64)
    m = 0
    for k in range(first.shape[0]):
        i, j = first[k], second[k]
        ni, a = _hover_codes(offsets, i, code_i[k], hi)
        nj, b = _hover_codes(offsets, j, code_j[k], hj)
        if a >= 0 and b >= 0:
            out_p[m], out_i[m], out_j[m] = k, a, b
            m += 1
        for u in range(ni):
            point = positions[offsets[i]] if hi[u] == -1 else positions[offsets[i + 1] - 1]
            if b >= 0 and _point_segment(point, positions[b], positions[b + 1]) < limit:
                out_p[m], out_i[m], out_j[m] = k, hi[u], b
                m += 1
            for w in range(nj):
                if hi[u] == hj[w]:
                    continue  # source to source and home to home: never closer than kept
                other = positions[offsets[j]] if hj[w] == -1 else positions[offsets[j + 1] - 1]
                if np.sqrt(((point - other) ** 2).sum()) < limit:
                    out_p[m], out_i[m], out_j[m] = k, hi[u], hj[w]
                    m += 1
        for w in range(nj):
            point = positions[offsets[j]] if hj[w] == -1 else positions[offsets[j + 1] - 1]
            if a >= 0 and _point_segment(point, positions[a], positions[a + 1]) < limit:
                out_p[m], out_i[m], out_j[m] = k, a, hj[w]
                m += 1
    return out_p[:m], out_i[:m], out_j[:m]


# ----------------------------------------------------------------------------------------- timelines


@njit(cache=True)
def _position(times, positions, begin, end, start, t, k):
    """Position ``(x, y, z)`` at absolute time ``t`` of a timeline whose knots are ``begin:end``
    shifted by ``start``, and the piece it is on (``k``, a hint from the last call, never behind)."""
    if t <= start + times[begin]:
        return positions[begin, 0], positions[begin, 1], positions[begin, 2], begin
    if t >= start + times[end - 1]:
        return positions[end - 1, 0], positions[end - 1, 1], positions[end - 1, 2], end - 1
    while k + 1 < end and start + times[k + 1] <= t:
        k += 1
    t0, t1 = start + times[k], start + times[k + 1]
    w = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
    return (positions[k, 0] + w * (positions[k + 1, 0] - positions[k, 0]),
            positions[k, 1] + w * (positions[k + 1, 1] - positions[k, 1]),
            positions[k, 2] + w * (positions[k + 1, 2] - positions[k, 2]), k)


@njit(cache=True)
def _clearance(times, positions, bi, ei, si, bj, ej, sj):
    """Exact closest approach of two piecewise-linear timelines (hover before and after)."""
    ki, kj = bi, bj
    ii, jj = bi, bj  # merge pointers over both knot times
    px = positions[bi, 0] - positions[bj, 0]
    py = positions[bi, 1] - positions[bj, 1]
    pz = positions[bi, 2] - positions[bj, 2]
    best = px * px + py * py + pz * pz
    while ii < ei or jj < ej:
        ti = si + times[ii] if ii < ei else np.inf
        tj = sj + times[jj] if jj < ej else np.inf
        if ti <= tj:
            t = ti
            ii += 1
            if tj == ti:
                jj += 1
        else:
            t = tj
            jj += 1
        xi, yi, zi, ki = _position(times, positions, bi, ei, si, t, ki)
        xj, yj, zj, kj = _position(times, positions, bj, ej, sj, t, kj)
        cx, cy, cz = xi - xj, yi - yj, zi - zj
        dx, dy, dz = cx - px, cy - py, cz - pz
        ss = dx * dx + dy * dy + dz * dz
        tau = 0.0
        if ss > 0.0:
            tau = min(1.0, max(0.0, -(px * dx + py * dy + pz * dz) / ss))
        rx, ry, rz = px + tau * dx, py + tau * dy, pz + tau * dz
        best = min(best, rx * rx + ry * ry + rz * rz)
        px, py, pz = cx, cy, cz
    return np.sqrt(best)


@njit(cache=True)
def _pair_rules(vertices, vertex_offsets, sources, targets, first, second, min_distance):
    """Per candidate pair ``(i, j)``: the distance to keep, and the clearance when one flies wholly
    before the other (``i_before``: ``i`` moves while ``j`` hovers at its source, then hovers at
    home while ``j`` moves; ``j_before`` the mirror image). Where one of them is short, the other
    drone must be scheduled first: it may not be hovering on this one's path, nor this one at
    home on its path."""
    p = first.shape[0]
    keep = np.empty(p)
    i_before = np.empty(p)
    j_before = np.empty(p)
    for k in range(p):
        i, j = first[k], second[k]
        ds = np.sqrt(((sources[i] - sources[j]) ** 2).sum())
        dt = np.sqrt(((targets[i] - targets[j]) ** 2).sum())
        keep[k] = min(min_distance, ds, dt)
        bi, ei = vertex_offsets[i], vertex_offsets[i + 1]
        bj, ej = vertex_offsets[j], vertex_offsets[j + 1]
        i_before[k] = min(_point_path(sources[j], vertices, bi, ei), _point_path(targets[i], vertices, bj, ej))
        j_before[k] = min(_point_path(sources[i], vertices, bj, ej), _point_path(targets[j], vertices, bi, ei))
    return keep, i_before, j_before


@njit(cache=True)
def _within(cx, cy, cz, vx, vy, vz, radius, length):
    """Sub-interval of ``[0, length]`` where ``|C + V u| <= radius``: (lo, hi), empty when lo > hi."""
    a = vx * vx + vy * vy + vz * vz
    b = 2.0 * (cx * vx + cy * vy + cz * vz)
    c = cx * cx + cy * cy + cz * cz - radius * radius
    if a <= 1e-300:
        return (0.0, length) if c <= 0.0 else (1.0, 0.0)
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return 1.0, 0.0
    root = np.sqrt(disc)
    u1 = (-b - root) / (2.0 * a)
    u2 = (-b + root) / (2.0 * a)
    return max(u1, 0.0), min(u2, length)


@njit(cache=True)
def _piece_of(times, positions, offsets, drone, code):
    """(start point, velocity, start time, duration) of a piece; a hover has velocity 0."""
    if code == -1:
        k = offsets[drone]
        return positions[k], np.zeros(3), 0.0, 0.0
    if code == -2:
        k = offsets[drone + 1] - 1
        return positions[k], np.zeros(3), times[k], 0.0
    tau = times[code + 1] - times[code]
    return positions[code], (positions[code + 1] - positions[code]) / tau, times[code], tau


@njit(cache=True)
def _moving_pair(k_, u, la, w, lb, radius):
    """Range of ``t' − τ'`` over ``{(τ', t') in [0, la] × [0, lb] : |K + U τ' − W t'| <= R}``
    (convex: a ball's preimage in a box), from the box's corners, the edges' crossings of the
    boundary and the two points where ``t' − τ'`` is extreme on it; (lo, hi), empty when lo > hi."""
    lo, hi = np.inf, -np.inf
    for tau in (0.0, la):
        c = k_ + u * tau
        a0, a1 = _within(c[0], c[1], c[2], -w[0], -w[1], -w[2], radius, lb)
        if a0 <= a1:
            lo, hi = min(lo, a0 - tau, a1 - tau), max(hi, a0 - tau, a1 - tau)
    for t in (0.0, lb):
        c = k_ - w * t
        a0, a1 = _within(c[0], c[1], c[2], u[0], u[1], u[2], radius, la)
        if a0 <= a1:
            lo, hi = min(lo, t - a0, t - a1), max(hi, t - a0, t - a1)
    uu, ww, uw = (u * u).sum(), (w * w).sum(), (u * w).sum()
    det = uu * ww - uw * uw
    if det > 1e-12 * uu * ww and det > 0.0:
        uk, wk = (u * k_).sum(), -(w * k_).sum()
        z0 = -(ww * uk + uw * wk) / det
        z1 = -(uw * uk + uu * wk) / det
        r0 = k_ + u * z0 - w * z1
        rho2 = radius * radius - (r0 * r0).sum()
        d = u - w
        q = (d * d).sum() / det
        if rho2 > 0.0 and q > 0.0:
            g0, g1 = (-ww + uw) / det, (-uw + uu) / det
            scale = np.sqrt(rho2 / q)
            for sign in (-1.0, 1.0):
                tau, t = z0 + sign * scale * g0, z1 + sign * scale * g1
                if -1e-12 <= tau <= la + 1e-12 and -1e-12 <= t <= lb + 1e-12:
                    lo, hi = min(lo, t - tau), max(hi, t - tau)
    return lo, hi


@njit(cache=True)
def _forbidden(times, positions, offsets, durations, pick, a, other, b, s_other, radius):
    """Starts ``s`` of ``pick`` at which its piece ``a`` comes within ``radius`` of ``other``'s piece
    ``b`` (``other`` starting at ``s_other``): one open interval (lo, hi), empty when lo >= hi.
    Codes: a knot index for the piece from it to the next knot, -1 hover at the source (before
    the start), -2 hover at home (after the arrival)."""
    pa, ua, ta, la = _piece_of(times, positions, offsets, pick, a)
    pb, ub, tb, lb = _piece_of(times, positions, offsets, other, b)
    da, db = durations[pick], durations[other]
    if a >= 0 and b >= 0:
        lo, hi = _moving_pair(pa - pb, ua, la, ub, lb, radius)
        shift = s_other + tb - ta
        return lo + shift, hi + shift
    if a < 0 and b < 0:  # two hover points: only source against home can be closer than kept
        if ((pa - pb) ** 2).sum() >= radius * radius:
            return 0.0, 0.0
        if a == -1:  # pick waits at its source while other is home: pick starting after other arrives
            return s_other + db - 1e-7, np.inf
        return -np.inf, s_other - da + 1e-7  # pick home while other still waits at its source
    if a < 0:  # pick hovers at a point, other moves: when is other within radius of it?
        c = pb - pa
        u0, u1 = _within(c[0], c[1], c[2], ub[0], ub[1], ub[2], radius, lb)
        if u0 > u1:
            return 0.0, 0.0
        if a == -1:  # pick still there at some such moment
            return s_other + tb + u0, np.inf
        return -np.inf, s_other + tb + u1 - da
    c = pa - pb  # other hovers, pick moves
    u0, u1 = _within(c[0], c[1], c[2], ua[0], ua[1], ua[2], radius, la)
    if u0 > u1:
        return 0.0, 0.0
    if b == -1:  # other waits at its source until s_other
        return -np.inf, s_other - ta - u0
    return s_other + db - ta - u1, np.inf


@njit(cache=True)
def _collect(times, positions, offsets, durations, pick, start, done, adj_offsets, adj_other, adj_pair,
             pair_first, pp_offsets, pp_a, pp_b, keep, lo_buf, hi_buf, who_buf):
    """The forbidden start intervals of ``pick`` from every scheduled neighbour (which one in ``who_buf``)."""
    m = 0
    for e in range(adj_offsets[pick], adj_offsets[pick + 1]):
        j = adj_other[e]
        if not done[j]:
            continue
        k = adj_pair[e]
        radius = keep[k] - _SHRINK_M
        mine_first = pair_first[k] == pick
        for q in range(pp_offsets[k], pp_offsets[k + 1]):
            a, b = (pp_a[q], pp_b[q]) if mine_first else (pp_b[q], pp_a[q])
            lo, hi = _forbidden(times, positions, offsets, durations, pick, a, j, b, start[j], radius)
            if lo < hi:
                lo_buf[m], hi_buf[m], who_buf[m] = lo, hi, j
                m += 1
    return m


@njit(cache=True)
def _earliest_start(times, positions, offsets, durations, pick, start, done, adj_offsets, adj_other, adj_pair,
                    pair_first, pp_offsets, pp_a, pp_b, keep, lo_buf, hi_buf, who_buf, floor):
    """Earliest start >= ``floor`` of drone ``pick`` outside every scheduled neighbour's forbidden
    intervals (exact, to rounding): inf when there is none."""
    m = _collect(times, positions, offsets, durations, pick, start, done, adj_offsets, adj_other, adj_pair,
                 pair_first, pp_offsets, pp_a, pp_b, keep, lo_buf, hi_buf, who_buf)
    order = np.argsort(lo_buf[:m])
    s = floor
    for q in order:
        if lo_buf[q] >= s:
            break
        if hi_buf[q] > s:
            s = hi_buf[q]
    return s


@njit(cache=True)
def _blockers(times, positions, offsets, durations, pick, start, done, adj_offsets, adj_other, adj_pair,
              pair_first, pp_offsets, pp_a, pp_b, keep, lo_buf, hi_buf, who_buf):
    """Scheduled neighbours that forbid every late enough start of ``pick``."""
    m = _collect(times, positions, offsets, durations, pick, start, done, adj_offsets, adj_other, adj_pair,
                 pair_first, pp_offsets, pp_a, pp_b, keep, lo_buf, hi_buf, who_buf)
    return np.unique(who_buf[:m][hi_buf[:m] == np.inf])


@njit(cache=True)
def _schedule(times, positions, offsets, durations, adj_offsets, adj_other, adj_pair, pair_first, pp_offsets,
              pp_a, pp_b, keep, dep_offsets, dep_after, indegree):
    """Prioritised planning: free drones, longest first, each at its earliest safe start."""
    n = durations.shape[0]
    start = np.zeros(n)
    done = np.zeros(n, dtype=np.bool_)
    remaining = indegree.copy()
    rank = np.empty(n, dtype=np.int64)
    rank[np.argsort(-durations, kind="mergesort")] = np.arange(n)
    heap = np.empty(n + 1, dtype=np.int64)
    size = 0
    for v in range(n):
        if remaining[v] == 0:
            size = heap_push(heap, size, rank[v] * n + v)
    most = 0
    for v in range(n):
        total = 0
        for e in range(adj_offsets[v], adj_offsets[v + 1]):
            total += pp_offsets[adj_pair[e] + 1] - pp_offsets[adj_pair[e]]
        most = max(most, total)
    lo_buf, hi_buf, who_buf = np.empty(most + 1), np.empty(most + 1), np.empty(most + 1, dtype=np.int64)
    failed = 0
    for _ in range(n):
        if size > 0:
            key, size = heap_pop(heap, size)
            pick = key % n
        else:  # a cycle: the drone with the fewest unscheduled predecessors (the final check decides)
            pick, fewest = -1, n + 1
            for v in range(n):
                if not done[v] and remaining[v] < fewest:
                    pick, fewest = v, remaining[v]
        s = _earliest_start(times, positions, offsets, durations, pick, start, done, adj_offsets, adj_other,
                            adj_pair, pair_first, pp_offsets, pp_a, pp_b, keep, lo_buf, hi_buf, who_buf, 0.0)
        if np.isfinite(s):
            start[pick] = s
            done[pick] = True
        else:
            # no start works while some scheduled neighbours stand in the way for good (a source on
            # a path, both ways: a cycle the order cannot break): take those out and place this
            # drone and then them again, this one ever later until all of them fit
            redo = _blockers(times, positions, offsets, durations, pick, start, done, adj_offsets, adj_other,
                             adj_pair, pair_first, pp_offsets, pp_a, pp_b, keep, lo_buf, hi_buf, who_buf)
            done[redo] = False
            floor = 0.0
            placed = False
            for _attempt in range(_REPAIR_ATTEMPTS):
                s = _earliest_start(times, positions, offsets, durations, pick, start, done, adj_offsets,
                                    adj_other, adj_pair, pair_first, pp_offsets, pp_a, pp_b, keep, lo_buf, hi_buf,
                                    who_buf, floor)
                if not np.isfinite(s):
                    break
                start[pick] = s
                done[pick] = True
                fits = 0
                for j in redo:
                    t = _earliest_start(times, positions, offsets, durations, j, start, done, adj_offsets,
                                        adj_other, adj_pair, pair_first, pp_offsets, pp_a, pp_b, keep, lo_buf,
                                        hi_buf, who_buf, 0.0)
                    if not np.isfinite(t):
                        break
                    start[j] = t
                    done[j] = True
                    fits += 1
                if fits == redo.shape[0]:
                    placed = True
                    break
                done[redo] = False
                done[pick] = False
                floor = s + _REPAIR_STEP_S
            if not placed:  # give up: the final check names the pair
                failed += 1
                start[pick] = 0.0
                done[pick] = True
                done[redo] = True
        for e in range(dep_offsets[pick], dep_offsets[pick + 1]):
            w = dep_after[e]
            remaining[w] -= 1
            if remaining[w] == 0 and not done[w]:
                size = heap_push(heap, size, rank[w] * n + w)
    return start, failed


@njit(cache=True)
def _all_clearances(times, positions, offsets, start, first, second):
    out = np.empty(first.shape[0])
    for k in range(first.shape[0]):
        i, j = first[k], second[k]
        out[k] = _clearance(times, positions, offsets[i], offsets[i + 1], start[i], offsets[j], offsets[j + 1],
                            start[j])
    return out


def timeline_clearance(knot_times_s, knot_positions_m, start_s, other_times_s, other_positions_m, other_start_s):
    """Exact closest approach (m) of two drones flying piecewise-linear timelines.

    Each timeline: knot times (s, from 0, increasing) and positions (m); the drone hovers at the
    first knot until ``start_s`` and at the last after ``start_s + times[-1]``.
    """
    times = np.concatenate([np.asarray(knot_times_s, float), np.asarray(other_times_s, float)])
    positions = np.concatenate([np.asarray(knot_positions_m, float), np.asarray(other_positions_m, float)])
    k = len(knot_times_s)
    return float(_clearance(times, positions, 0, k, float(start_s), k, times.shape[0], float(other_start_s)))


# ----------------------------------------------------------------------------------------- the planner


def _positive(name, value):
    if value is None or not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name}: must be a finite number > 0, got {value}")
    return float(value)


def _motion_limits(times, positions, offsets):
    """Largest horizontal and vertical piece speeds and midpoint-interpolated acceleration."""
    if times.size < 2:
        return 0.0, 0.0, 0.0
    tau = np.diff(times)
    inside = np.ones(times.size - 1, dtype=bool)
    inside[offsets[1:-1] - 1] = False  # from one drone's last knot to the next drone's first
    moving = np.diff(offsets) > 1
    v = np.where(inside[:, None], np.diff(positions, axis=0) / np.where(inside, tau, 1.0)[:, None], 0.0)
    half = np.where(inside, tau, 0.0) / 2.0
    # velocity changes between consecutive pieces of a drone, and from and to rest at its ends
    change = np.linalg.norm(np.diff(v, axis=0), axis=1)
    span = half[:-1] + half[1:]
    joins = inside[:-1] & inside[1:]
    accel = (change[joins] / span[joins]).max(initial=0.0)
    first = offsets[:-1][moving]
    last = offsets[1:][moving] - 2
    ends = np.concatenate([np.linalg.norm(v[first], axis=1) / half[first], np.linalg.norm(v[last], axis=1) / half[last]])
    accel = max(accel, ends.max(initial=0.0))
    speed_xy = np.hypot(v[:, 0], v[:, 1]).max(initial=0.0)
    return float(speed_xy), float(np.abs(v[:, 2]).max(initial=0.0)), float(accel)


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
        if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] == 0:
            raise ValueError(f"{name}: expected a non-empty (N, 3) array, got shape {points.shape}")
        if not np.isfinite(points).all():
            raise ValueError(f"{name}: point {int(np.argmin(np.isfinite(points).all(axis=1)))} is not finite")
        check_distinct(points, name)
    mapping = None
    if matching == "optimal":
        if source.shape[0] > homes.shape[0]:
            raise ValueError(f"target: {homes.shape[0]} homes for {source.shape[0]} drones")
        slot_of = assign(source, homes, objective="sum_squared").slot_of
        drone_of = np.full(homes.shape[0], -1, dtype=np.int64)
        drone_of[slot_of] = np.arange(source.shape[0])
        used = np.nonzero(drone_of >= 0)[0]
        mapping = [int(d) if d >= 0 else None for d in drone_of]
        starts, goals = source[drone_of[used]], homes[used]
    else:
        if source.shape[0] != homes.shape[0]:
            raise ValueError(f"target: {homes.shape[0]} homes for {source.shape[0]} drones (one each, in order)")
        used = np.arange(homes.shape[0])
        starts, goals = source, homes
    n = starts.shape[0]
    necks = goals + [0.0, 0.0, distance]
    above = np.hypot(*(starts[:, :2] - goals[:, :2]).T) <= 1e-9
    counts = np.where(above, 2, 3)
    vertex_offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=vertex_offsets[1:])
    vertices = np.empty((int(vertex_offsets[-1]), 3))
    vertices[vertex_offsets[:-1]] = starts
    vertices[vertex_offsets[1:] - 1] = goals
    vertices[vertex_offsets[:-1][~above] + 1] = necks[~above]
    offsets, times, positions, vmax = _build_paths(vertices, vertex_offsets, vxy, vz, accel, dt)
    durations = times[offsets[1:] - 1]
    piece_i, piece_j, code_i, code_j = _close_pieces(times, positions, offsets, distance)
    pair_keys, pair_of_piece = np.unique(piece_i * n + piece_j, return_inverse=True)
    first, second = pair_keys // n, pair_keys % n
    rows, code_a, code_b = _hover_pairs(times, positions, offsets, piece_i, piece_j, code_i, code_j,
                                        distance)
    total = times.size + 2
    triple = np.unique((pair_of_piece[rows] * total + (code_a + 2)) * total + (code_b + 2))
    pp_pair = triple // (total * total)
    pp_a, pp_b = (triple // total) % total - 2, triple % total - 2
    pp_offsets = np.zeros(first.size + 1, dtype=np.int64)
    np.cumsum(np.bincount(pp_pair, minlength=first.size), out=pp_offsets[1:])
    keep, i_before, j_before = _pair_rules(vertices, vertex_offsets, starts, goals, first, second, distance)
    # adjacency in both directions, each entry naming its pair
    both_i = np.concatenate([first, second])
    by = np.argsort(both_i, kind="stable")
    adj_offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(both_i, minlength=n), out=adj_offsets[1:])
    adj_other = np.concatenate([second, first])[by].astype(np.int64)
    adj_pair = np.concatenate([np.arange(first.size), np.arange(first.size)])[by].astype(np.int64)
    # precedence: where i wholly before j is short, j goes first (and the mirror image)
    j_first = i_before < keep - TOLERANCE_M
    i_first = j_before < keep - TOLERANCE_M
    one_way = j_first ^ i_first
    edges_from = np.concatenate([first[one_way & i_first], second[one_way & j_first]])
    edges_to = np.concatenate([second[one_way & i_first], first[one_way & j_first]])
    by_from = np.argsort(edges_from, kind="stable")
    dep_offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(edges_from, minlength=n), out=dep_offsets[1:])
    indegree = np.bincount(edges_to, minlength=n).astype(np.int64)
    start, _failed = _schedule(times, positions, offsets, durations, adj_offsets, adj_other, adj_pair,
                         first.astype(np.int64), pp_offsets, pp_a.astype(np.int64), pp_b.astype(np.int64), keep,
                         dep_offsets, edges_to[by_from].astype(np.int64), indegree)
    gaps = _all_clearances(times, positions, offsets, start, first, second)
    short = gaps < keep - TOLERANCE_M
    if short.any():
        k = int(np.argmax(keep - gaps))
        i, j = int(used[first[k]]), int(used[second[k]])
        raise ValueError(f"plan-smart-rth: no collision-free schedule found: the drones going to homes {i} and {j} "
                         f"come {gaps[k]:.3f} m close (need {keep[k]:.3f} m); their paths cross each other's start "
                         f"or home")
    clearance = float(min(distance, gaps.min())) if gaps.size else distance
    speed_xy, speed_z, accel_seen = _motion_limits(times, positions, offsets)
    m = homes.shape[0]
    full_start, full_duration = np.zeros(m), np.zeros(m)
    full_start[used], full_duration[used] = start, durations
    knot_counts = np.zeros(m, dtype=np.int64)
    knot_counts[used] = np.diff(offsets)
    full_offsets = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(knot_counts, out=full_offsets[1:])
    return SmartRTHPlan(full_start, full_duration, full_offsets, times, positions, mapping, clearance,
                        float((start + durations).max()), int(first.size), speed_xy, speed_z, accel_seen)
