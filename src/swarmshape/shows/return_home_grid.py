"""Drone pairs of smart-return-to-home paths with segments closer than a distance, from a grid.

**Drone pairs** (:func:`close_drone_pairs`): each segment is registered in every cell of a uniform
grid (``CELL_FACTOR`` distances wide; a hash of the cell where the box of the paths holds many
more cells than that) that its capsule of radius ``ρ/2`` may meet. Two segments closer than ``ρ``
both lie within ``ρ/2`` of the midpoint ``m`` of their closest points, so both are registered in
``m``'s cell, and the pair is reported by that cell only: once, however many cells the two paths
share, nothing to remove afterwards. In a cell, one branch-free pass over each segment's partners
(on vectors) drops the pairs whose lines are farther apart than ``ρ`` (a lower bound of the
segments' distance) or whose lines' closest points lie well inside both segments with the
midpoint, beyond rounding, in another cell; the exact segment distance and midpoint decide the
rest. The reports of one pair of drones (one per close pair of their segments) merge into one
pair and a mask of those segment pairs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmshape.shows.blocks import in_blocks
from swarmshape.shows.return_home_geometry import MOST_SEGMENTS, SEGMENT_PAIRS, segment_closest

__all__ = ["close_drone_pairs", "CELL_FACTOR"]

CELL_FACTOR = 5.0  # grid cell width in units of the distance (work only: any width finds every pair)
_PAD = 4  # vector lanes times unrolling, for the branch-free pass


@njit(cache=True, nogil=True)
def _cell_of(x, y, z, low, cell, shape, table):
    """Bucket of the cell holding ``(x, y, z)``: its index in the box, or a hash of it into ``table``
    buckets when the box has more cells (two cells in one bucket cost work, never a pair)."""
    cx = np.int64((x - low[0]) / cell)
    cy = np.int64((y - low[1]) / cell)
    cz = np.int64((z - low[2]) / cell)
    if shape[0] * shape[1] * shape[2] <= table:
        cx, cy, cz = min(max(cx, 0), shape[0] - 1), min(max(cy, 0), shape[1] - 1), min(max(cz, 0), shape[2] - 1)
        return (cx * shape[1] + cy) * shape[2] + cz
    h = (cx * np.int64(73856093)) ^ (cy * np.int64(19349663)) ^ (cz * np.int64(83492791))
    return h & (table - 1)


@njit(cache=True, nogil=True, error_model="numpy")
def _slab(offset, d, half, lo, hi):
    """The part of ``[lo, hi]`` where ``|offset + d t| <= half`` (empty: lo > hi)."""
    if d == 0.0:
        return (lo, hi) if abs(offset) <= half else (1.0, 0.0)
    t0, t1 = (-half - offset) / d, (half - offset) / d
    return max(lo, min(t0, t1)), min(hi, max(t0, t1))


@njit(cache=True, nogil=True, error_model="numpy")
def _register(lo, hi, positions, seg_k0, seg_k1, low, cell, shape, table, reach):
    """(bucket, segment) of every cell the segments ``lo:hi`` may come within ``reach`` of, each
    bucket once a segment: per part of a segment at most a cell long, the cells of its box widened
    by ``reach`` whose centre lies within ``reach`` plus half a cell diagonal of the part."""
    guess = 0
    for g in range(lo, hi):
        d = positions[seg_k1[g]] - positions[seg_k0[g]]
        guess += 16 * (int(np.sqrt((d * d).sum()) / cell) + 2)
    out_b = np.empty(guess, dtype=np.int32)
    out_g = np.empty(guess, dtype=np.int32)
    m = 0
    local = np.empty(64, dtype=np.int64)
    bound = reach + 0.5 * np.sqrt(3.0) * cell
    half = 0.5 * cell + reach + 1e-9 * cell
    for g in range(lo, hi):
        a, b = seg_k0[g], seg_k1[g]
        ax, ay, az = positions[a, 0], positions[a, 1], positions[a, 2]
        dx, dy, dz = positions[b, 0] - ax, positions[b, 1] - ay, positions[b, 2] - az
        dd = dx * dx + dy * dy + dz * dz
        parts = max(1, int(np.ceil(np.sqrt(dd) / cell)))
        count = 0
        for q in range(parts):
            s0, s1 = q / parts, (q + 1) / parts
            x0, y0, z0 = ax + dx * s0, ay + dy * s0, az + dz * s0
            x1, y1, z1 = ax + dx * s1, ay + dy * s1, az + dz * s1
            c0x = np.int64((min(x0, x1) - reach - low[0]) / cell)
            c0y = np.int64((min(y0, y1) - reach - low[1]) / cell)
            c0z = np.int64((min(z0, z1) - reach - low[2]) / cell)
            c1x = np.int64((max(x0, x1) + reach - low[0]) / cell)
            c1y = np.int64((max(y0, y1) + reach - low[1]) / cell)
            c1z = np.int64((max(z0, z1) + reach - low[2]) / cell)
            need = count + (c1x - c0x + 1) * (c1y - c0y + 1) * (c1z - c0z + 1)
            if need > local.shape[0]:
                grown = np.empty(2 * need, dtype=np.int64)
                grown[:count] = local[:count]
                local = grown
            for cx in range(c0x, c1x + 1):
                px = low[0] + (cx + 0.5) * cell
                xa, xb = _slab(ax - px, dx, half, s0, s1)
                for cy in range(c0y, c1y + 1):
                    py = low[1] + (cy + 0.5) * cell
                    ya, yb = _slab(ay - py, dy, half, xa, xb)
                    if ya > yb:
                        continue
                    for cz in range(c0z, c1z + 1):
                        pz = low[2] + (cz + 0.5) * cell
                        za, zb = _slab(az - pz, dz, half, ya, yb)
                        if za > zb:
                            continue  # the part misses the cell's box widened by reach
                        t = 0.0  # the centre's distance to the part
                        if dd > 0.0:
                            t = min(s1, max(s0, ((px - ax) * dx + (py - ay) * dy + (pz - az) * dz) / dd))
                        rx, ry, rz = ax + dx * t - px, ay + dy * t - py, az + dz * t - pz
                        if rx * rx + ry * ry + rz * rz <= bound * bound:
                            local[count] = _cell_of(px, py, pz, low, cell, shape, table)
                            count += 1
        cells = np.unique(local[:count])
        if m + cells.shape[0] > out_b.shape[0]:
            size = 2 * (m + cells.shape[0])
            grown_b, grown_g = np.empty(size, dtype=np.int32), np.empty(size, dtype=np.int32)
            grown_b[:m], grown_g[:m] = out_b[:m], out_g[:m]
            out_b, out_g = grown_b, grown_g
        out_b[m:m + cells.shape[0]] = cells
        out_g[m:m + cells.shape[0]] = g
        m += cells.shape[0]
    return out_b[:m], out_g[:m]


@njit(cache=True, nogil=True)
def _starts(keys, size):
    """Where each key's run begins in ``keys`` sorted (counting sort): (size + 1,) int64."""
    starts = np.zeros(size + 1, dtype=np.int64)
    for key in keys:
        starts[key + 1] += 1
    for key in range(size):
        starts[key + 1] += starts[key]
    return starts


@njit(cache=True)
def _bucket_order(buckets, table):
    """Counting sort: the registrations by bucket (in their order within one), and bucket starts."""
    if buckets.shape[0] >= 2 ** 31:
        raise ValueError("plan-smart-rth: too many grid cells along the paths")
    starts = _starts(buckets, table)
    fill = starts[:-1].copy()
    order = np.empty(buckets.shape[0], dtype=np.int32)
    for r in range(buckets.shape[0]):
        order[fill[buckets[r]]] = r
        fill[buckets[r]] += 1
    return order, starts


@njit(cache=True, nogil=True, error_model="numpy")
def _maybe_here(x, count, ax, ay, az, ux, uy, uz, uu, rho2, box, edge, near):
    """``near[y]`` for members ``y > x`` of a bucket: False only where the exact rule cannot report
    the pair here — the lines are farther apart than ``rho`` (a lower bound of the segments'
    distance), or their closest points lie well inside both segments with the midpoint, beyond
    rounding (``edge`` cells), outside the cell ``box`` (its corner in cells; ``box[0] < 0``: the
    bucket may hold several cells, do not judge). Near parallel lines are always kept. (One pass
    without branches, so that it runs on vectors, over whole vectors: the arrays hold ``_PAD`` more
    entries, whose results nobody reads.)"""
    bx, by, bz = box[0], box[1], box[2]
    judge = bx >= 0.0
    for y in range(x + 1, x + 1 + (count - x - 1 + _PAD - 1) // _PAD * _PAD):
        nx = uy[x] * uz[y] - uz[x] * uy[y]
        ny = uz[x] * ux[y] - ux[x] * uz[y]
        nz = ux[x] * uy[y] - uy[x] * ux[y]
        nn = nx * nx + ny * ny + nz * nz
        rx, ry, rz = ax[x] - ax[y], ay[x] - ay[y], az[x] - az[y]
        rn = rx * nx + ry * ny + rz * nz
        skew = nn > 1e-6 * uu[x] * uu[y]
        b = ux[x] * ux[y] + uy[x] * uy[y] + uz[x] * uz[y]
        c = ux[x] * rx + uy[x] * ry + uz[x] * rz
        f = ux[y] * rx + uy[y] * ry + uz[y] * rz
        inv = 1.0 / nn  # inf or nan where not skew: unused then
        s = (b * f - c * uu[y]) * inv
        t = (uu[x] * f - b * c) * inv
        wx = 0.5 * (ax[x] + s * ux[x] + ax[y] + t * ux[y]) - bx
        wy = 0.5 * (ay[x] + s * uy[x] + ay[y] + t * uy[y]) - by
        wz = 0.5 * (az[x] + s * uz[x] + az[y] + t * uz[y]) - bz
        inside = (s > 1e-6) & (s < 1.0 - 1e-6) & (t > 1e-6) & (t < 1.0 - 1e-6)
        away = (wx < -edge) | (wx > 1.0 + edge) | (wy < -edge) | (wy > 1.0 + edge) | (wz < -edge) | (wz > 1.0 + edge)
        far = rn * rn >= rho2 * nn
        near[y] = not (skew and (far or (judge and inside and away)))


@njit(cache=True, nogil=True, error_model="numpy")
def _bucket_pairs(lo, hi, busy, starts, members, positions, seg_k0, seg_k1, seg_owner, drone_segs, low, cell, shape,
                  table, rho, tol):
    """The reports of buckets ``busy[lo:hi]``: per pair of segments of two drones closer than ``rho``
    with the midpoint of their closest points in the bucket, the first drone ``i`` and the key
    ``j · SEGMENT_PAIRS + bit`` (:func:`_merge_pairs`). :func:`_maybe_here` rejects most pairs
    first; the exact segment distance and midpoint (with the lower drone's segment first, the same
    in every bucket) decide the rest."""
    size, guess = 1, 0
    for z in range(lo, hi):
        count = starts[busy[z] + 1] - starts[busy[z]]
        size, guess = max(size, count), guess + count * (count - 1) // 16
    out_i = np.empty(guess + 256, dtype=np.int32)
    out_j = np.empty(guess + 256, dtype=np.int32)
    m = 0
    ax, ay, az = np.zeros(size + _PAD), np.zeros(size + _PAD), np.zeros(size + _PAD)
    ux, uy, uz, uu = np.zeros(size + _PAD), np.zeros(size + _PAD), np.zeros(size + _PAD), np.zeros(size + _PAD)
    owner = np.empty(size, dtype=np.int64)
    near = np.zeros(size + _PAD, dtype=np.bool_)
    dense = shape[0] * shape[1] * shape[2] <= table
    box = np.full(3, -1.0)
    edge = tol / cell
    rho2 = (rho / cell) ** 2  # in cells, for the lines
    exact2 = rho * rho
    for z in range(lo, hi):
        bucket = busy[z]
        first, count = starts[bucket], starts[bucket + 1] - starts[bucket]
        for x in range(count):  # in cells from the grid's corner
            g = members[first + x]
            a, b = seg_k0[g], seg_k1[g]
            ax[x], ay[x], az[x] = ((positions[a, 0] - low[0]) / cell, (positions[a, 1] - low[1]) / cell,
                                   (positions[a, 2] - low[2]) / cell)
            ux[x], uy[x], uz[x] = ((positions[b, 0] - positions[a, 0]) / cell,
                                   (positions[b, 1] - positions[a, 1]) / cell, (positions[b, 2] - positions[a, 2]) / cell)
            uu[x] = ux[x] * ux[x] + uy[x] * uy[x] + uz[x] * uz[x]
            owner[x] = seg_owner[g]
        if dense:
            box[0] = bucket // (shape[1] * shape[2])
            box[1] = (bucket // shape[2]) % shape[1]
            box[2] = bucket % shape[2]
        for x in range(count):
            _maybe_here(x, count, ax, ay, az, ux, uy, uz, uu, rho2, box, edge, near)
            for y in range(x + 1, count):
                if not near[y] or owner[x] == owner[y]:
                    continue
                gx, gy = members[first + x], members[first + y]
                g, h = (gx, gy) if owner[x] < owner[y] else (gy, gx)
                p0, p1, q0, q1 = seg_k0[g], seg_k1[g], seg_k0[h], seg_k1[h]
                s, t, d2 = segment_closest(positions, p0, p1, q0, q1)
                if d2 >= exact2:
                    continue
                mx = 0.5 * (positions[p0, 0] + s * (positions[p1, 0] - positions[p0, 0])
                            + positions[q0, 0] + t * (positions[q1, 0] - positions[q0, 0]))
                my = 0.5 * (positions[p0, 1] + s * (positions[p1, 1] - positions[p0, 1])
                            + positions[q0, 1] + t * (positions[q1, 1] - positions[q0, 1]))
                mz = 0.5 * (positions[p0, 2] + s * (positions[p1, 2] - positions[p0, 2])
                            + positions[q0, 2] + t * (positions[q1, 2] - positions[q0, 2]))
                if _cell_of(mx, my, mz, low, cell, shape, table) != bucket:
                    continue  # reported by the bucket of the midpoint
                i, j = seg_owner[g], seg_owner[h]
                if m == out_i.shape[0]:
                    grown_i, grown_j = np.empty(2 * m, dtype=np.int32), np.empty(2 * m, dtype=np.int32)
                    grown_i[:m], grown_j[:m] = out_i, out_j
                    out_i, out_j = grown_i, grown_j
                out_i[m], out_j[m] = i, j * SEGMENT_PAIRS + (g - drone_segs[i]) * MOST_SEGMENTS + h - drone_segs[j]
                m += 1
    return out_i[:m], out_j[:m]


@njit(cache=True, nogil=True)
def _merge_pairs(first, keys, n):
    """Drone pairs sorted by (first, second), each once, with the mask of their close segment pairs
    (bit ``a · MOST_SEGMENTS + b``: segment ``a`` of the first drone, ``b`` of the second), from one
    report per close segment pair (``keys``: second drone · SEGMENT_PAIRS + bit)."""
    starts = _starts(first, n)
    fill = starts[:-1].copy()
    ordered = np.empty(keys.shape[0], dtype=np.int32)
    for k in range(first.shape[0]):
        ordered[fill[first[k]]] = keys[k]
        fill[first[k]] += 1
    out_i = np.empty(first.shape[0], dtype=np.int32)
    out_j = np.empty(first.shape[0], dtype=np.int32)
    mask = np.zeros(first.shape[0], dtype=np.int8)
    m = 0
    for i in range(n):
        run = np.sort(ordered[starts[i]:starts[i + 1]])
        for k in range(run.shape[0]):
            j = run[k] // SEGMENT_PAIRS
            if k == 0 or j != out_j[m - 1]:
                out_i[m], out_j[m] = i, j
                m += 1
            mask[m - 1] |= np.int8(1) << (run[k] % SEGMENT_PAIRS)
    return out_i[:m], out_j[:m], mask[:m]


def close_drone_pairs(positions, seg_k0, seg_k1, seg_owner, drone_segs, limit, slack):
    """Every pair of drones ``(i < j)`` with segments closer than ``limit + slack``, each once,
    sorted, and the mask of those segment pairs (see :func:`_merge_pairs`, the module docstring)."""
    n = drone_segs.shape[0] - 1
    rho = limit + slack
    reach = 0.5 * rho + slack
    ends = np.concatenate([positions[seg_k0], positions[seg_k1]])
    low = ends.min(axis=0) - reach
    extent = float((ends.max(axis=0) + reach - low).max())
    cell = max(CELL_FACTOR * limit, extent / 2.0 ** 20)
    shape = (np.floor((ends.max(axis=0) + reach - low) / cell).astype(np.int64) + 1)
    lengths = np.linalg.norm(positions[seg_k1] - positions[seg_k0], axis=1)
    estimate = int((np.ceil(lengths / cell) + 1).sum() * 9)
    table = 1 << max(16, int(np.ceil(np.log2(max(4 * estimate, 2)))))
    if int(np.prod(shape)) <= 4 * estimate:
        table = max(int(np.prod(shape)), 1)
    parts = in_blocks(_register, np.ceil(lengths / cell) + 1, positions, seg_k0, seg_k1, low, cell, shape, table,
                      reach)
    buckets = np.concatenate([b for b, _ in parts])
    members = np.concatenate([g for _, g in parts])
    order, starts = _bucket_order(buckets, table)
    members = members[order]
    sizes = np.diff(starts)
    busy = np.nonzero(sizes > 1)[0]
    tol = 1e-6 * (1.0 + float(np.abs(ends).max()))  # far beyond the rounding of a midpoint
    found = in_blocks(_bucket_pairs, sizes[busy].astype(np.float64) ** 2, busy, starts, members, positions, seg_k0,
                      seg_k1, seg_owner, drone_segs, low, cell, shape, table, rho, tol)
    return _merge_pairs(np.concatenate([f for f, _ in found]), np.concatenate([k for _, k in found]), n)
