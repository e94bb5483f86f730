"""Smart-return-to-home paths: each drone's polyline and the knots of its rest-to-rest profile.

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
``max_acceleration`` per second: a sampled check at the knot spacing sees the limit, no more
(:func:`motion_limits` measures it).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["drone_paths", "motion_limits"]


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
    """Knot times and positions of every drone's polyline flown segment by segment, rest to rest,
    and the knot at each vertex."""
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
    vertex_knots = np.zeros(vertex_offsets[-1], dtype=np.int64)
    for i in range(n):
        at = offsets[i]
        times[at] = 0.0
        positions[at] = vertices[vertex_offsets[i]]
        vertex_knots[vertex_offsets[i]] = at
        at += 1
        for v in range(vertex_offsets[i], vertex_offsets[i + 1] - 1):
            d = vertices[v + 1] - vertices[v]
            length = np.sqrt((d * d).sum())
            vertex_knots[v + 1] = at - 1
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
            vertex_knots[v + 1] = at - 1
        ends[i] = at
    # compact (the counts were upper bounds: cruise pieces are optional)
    keep = np.zeros(offsets[-1], dtype=np.bool_)
    for i in range(n):
        keep[offsets[i]:ends[i]] = True
    new_offsets = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        new_offsets[i + 1] = new_offsets[i] + ends[i] - offsets[i]
        for v in range(vertex_offsets[i], vertex_offsets[i + 1]):
            vertex_knots[v] += new_offsets[i] - offsets[i]
    return new_offsets, times[keep], positions[keep], vmax, vertex_knots


def motion_limits(times, positions, offsets):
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


def drone_paths(starts, goals, vxy, vz, accel, distance, dt):
    """Every drone's polyline (source, neck ``distance`` above the home unless straight above or below
    it, home) and its knots: ``(vertices, vertex_offsets, offsets, times, positions, vertex_knots)``."""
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
    offsets, times, positions, _vmax, vertex_knots = _build_paths(vertices, vertex_offsets, vxy, vz, accel, dt)
    return vertices, vertex_offsets, offsets, times, positions, vertex_knots
