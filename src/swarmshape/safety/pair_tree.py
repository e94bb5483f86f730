"""The compiled kernels of the safety filter's pair search (numba): the k-d tree of positions and
velocities, its bounds, and the descent that tests pairs. :mod:`swarmshape.safety.pair_search` says what
they compute and why no pair that matters is missed.

Arguments travel as tuples: ``tree = (start, stop, low, high, slow, fast, held)`` (per node: its range
of the drones' order, the boxes of positions, m, and velocities, m/s, and whether it holds a drone whose
pairs count on one drone's braking), ``drones = (position, velocity, pinned, ids)`` in the tree's
order, and ``limits = (across, braking, safety_distance, period)``: ``a_m`` between two drones (m/s²),
one drone's braking part ``a_b/k`` (m/s²), ``D_s`` (m), the hold ``T`` (s).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["LEAF", "build", "descend_all", "mark_held", "obstacle_pairs", "radius", "tasks"]

LEAF = 8  # drones per leaf of the search tree (at most; at least half as many)
TASK_CAPACITY = 256  # pairs a parallel descent keeps; one that finds more is run again alone


@njit(cache=True, inline="always")
def radius(closing_mps, across_mps2, authority_mps2, safety_distance_m, period_s):
    """The right-hand side of (1), m (with 1 µm to spare)."""
    margin = 17.0 / 16.0 * across_mps2 * across_mps2 * period_s * period_s * period_s / safety_distance_m
    speed = closing_mps + across_mps2 * period_s + margin
    return (safety_distance_m + closing_mps * period_s + 0.5 * across_mps2 * period_s * period_s
            + speed * speed / (2.0 * authority_mps2) + 1e-6)


@njit(cache=True, inline="always")
def _needed(p, q, position, velocity, across_mps2, authority_mps2, safety_distance_m, period_s):
    """Whether the pair of rows ``p``, ``q`` fails (1) of :mod:`~swarmshape.safety.pair_search`."""
    gx = position[q, 0] - position[p, 0]
    gy = position[q, 1] - position[p, 1]
    gz = position[q, 2] - position[p, 2]
    distance = np.sqrt(gx * gx + gy * gy + gz * gz)
    if distance < 1e-12:
        return True
    rate = ((velocity[q, 0] - velocity[p, 0]) * gx + (velocity[q, 1] - velocity[p, 1]) * gy
            + (velocity[q, 2] - velocity[p, 2]) * gz) / distance
    return distance < radius(max(0.0, -rate), across_mps2, authority_mps2, safety_distance_m, period_s)


@njit(cache=True)
def _select(order, first, last, middle, key):
    """Reorder ``order[first:last]`` so that ``order[middle]`` holds the drone of the middle ``key`` and
    those before it have keys no larger, those after no smaller (Hoare's selection, median of three)."""
    lo, hi = first, last - 1
    while hi > lo:
        mid = (lo + hi) // 2
        a, b, c = key[order[lo]], key[order[mid]], key[order[hi]]
        pivot = max(min(a, b), min(max(a, b), c))
        i, j = lo, hi
        while i <= j:
            while key[order[i]] < pivot:
                i += 1
            while key[order[j]] > pivot:
                j -= 1
            if i <= j:
                order[i], order[j] = order[j], order[i]
                i += 1
                j -= 1
        if middle <= j:
            hi = j
        elif middle >= i:
            lo = i
        else:
            return


@njit(cache=True, parallel=True)
def build(position, velocity):
    """The search tree (a k-d tree) over all rows of ``position``: ``order`` (the drones, each node's
    contiguous), and per node (heap numbered, root 0, children 2k+1, 2k+2; a node's halves split its
    widest axis of its region at the median) its range ``[start, stop)`` of ``order`` and the boxes ``low``/``high``
    (positions, m) and ``slow``/``fast`` (velocities, m/s)."""
    n = position.shape[0]
    order = np.arange(n)
    depth = 0
    while (n >> depth) > LEAF:
        depth += 1
    nodes = (1 << (depth + 1)) - 1
    start = np.zeros(nodes, np.int64)
    stop = np.zeros(nodes, np.int64)
    start[0], stop[0] = 0, n
    key = np.empty(n)
    region_low = np.empty((nodes, 3))  # each node's region: its parent's, cut at the parent's median
    region_high = np.empty((nodes, 3))
    for axis in range(3):
        region_low[0, axis], region_high[0, axis] = position[:, axis].min(), position[:, axis].max()
    for level in range(depth):  # internal nodes, a level at a time: split the region's widest axis at the median
        for k in prange((1 << level) - 1, (1 << (level + 1)) - 1):
            axis_of = 0
            for axis in range(1, 3):
                if region_high[k, axis] - region_low[k, axis] > region_high[k, axis_of] - region_low[k, axis_of]:
                    axis_of = axis
            for a in range(start[k], stop[k]):
                key[order[a]] = position[order[a], axis_of]
            middle = (start[k] + stop[k]) // 2
            if stop[k] - start[k] > 1:
                _select(order, start[k], stop[k], middle, key)
            cut = key[order[middle]] if stop[k] > start[k] else region_low[k, axis_of]
            for child in (2 * k + 1, 2 * k + 2):
                for axis in range(3):
                    region_low[child, axis], region_high[child, axis] = region_low[k, axis], region_high[k, axis]
            region_high[2 * k + 1, axis_of] = cut
            region_low[2 * k + 2, axis_of] = cut
            start[2 * k + 1], stop[2 * k + 1] = start[k], middle
            start[2 * k + 2], stop[2 * k + 2] = middle, stop[k]
    low = np.full((nodes, 3), np.inf)
    high = np.full((nodes, 3), -np.inf)
    slow = np.full((nodes, 3), np.inf)
    fast = np.full((nodes, 3), -np.inf)
    for k in range(nodes - 1, -1, -1):
        if 2 * k + 1 >= nodes:  # a leaf: its drones
            for a in range(start[k], stop[k]):
                i = order[a]
                for axis in range(3):
                    low[k, axis] = min(low[k, axis], position[i, axis])
                    high[k, axis] = max(high[k, axis], position[i, axis])
                    slow[k, axis] = min(slow[k, axis], velocity[i, axis])
                    fast[k, axis] = max(fast[k, axis], velocity[i, axis])
        else:
            for axis in range(3):
                low[k, axis] = min(low[2 * k + 1, axis], low[2 * k + 2, axis])
                high[k, axis] = max(high[2 * k + 1, axis], high[2 * k + 2, axis])
                slow[k, axis] = min(slow[2 * k + 1, axis], slow[2 * k + 2, axis])
                fast[k, axis] = max(fast[2 * k + 1, axis], fast[2 * k + 2, axis])
    return order, start, stop, low, high, slow, fast


@njit(cache=True)
def mark_held(start, stop, pinned):
    """(nodes,) bool: whether a node holds a drone with ``pinned`` (in the tree's order) true."""
    nodes = start.size
    held = np.zeros(nodes, np.bool_)
    for k in range(nodes - 1, -1, -1):
        if 2 * k + 1 >= nodes:
            for a in range(start[k], stop[k]):
                held[k] = held[k] or pinned[a]
        else:
            held[k] = held[2 * k + 1] or held[2 * k + 2]
    return held


@njit(cache=True, inline="always")
def reach(low, high, slow, fast, a, b, across_mps2, authority_mps2, safety_distance_m, period_s):
    """``(d, R)``: a lower bound on the distance of any pair between boxes ``a`` and ``b`` of positions
    (``low``, ``high``) and velocities (``slow``, ``fast``), and (1)'s radius at an upper bound on its
    closing rate (:mod:`swarmshape.safety.pair_search`); no pair between them fails (1) when ``d >= R``."""
    gap_square = 0.0
    largest_square = 0.0
    for axis in range(3):
        gap = max(low[b, axis] - high[a, axis], low[a, axis] - high[b, axis], 0.0)
        gap_square += gap * gap
        largest = max(abs(fast[b, axis] - slow[a, axis]), abs(slow[b, axis] - fast[a, axis]))
        largest_square += largest * largest
    distance, largest = np.sqrt(gap_square), np.sqrt(largest_square)
    bound = radius(largest, across_mps2, authority_mps2, safety_distance_m, period_s)
    if distance >= bound:
        return distance, bound
    # closer than the bound on |Δv| allows: the bound along the direction between them
    centre_square = 0.0
    radius_a = 0.0
    radius_b = 0.0
    for axis in range(3):
        offset = 0.5 * (low[b, axis] + high[b, axis] - low[a, axis] - high[a, axis])
        centre_square += offset * offset
        radius_a += 0.25 * (high[a, axis] - low[a, axis]) * (high[a, axis] - low[a, axis])
        radius_b += 0.25 * (high[b, axis] - low[b, axis]) * (high[b, axis] - low[b, axis])
    centre, reach = np.sqrt(centre_square), np.sqrt(radius_a) + np.sqrt(radius_b)  # r_a + r_b
    if centre <= reach:
        return distance, bound
    sine = reach / centre
    turn = np.sqrt(max(2.0 - 2.0 * np.sqrt(1.0 - sine * sine), 0.0))
    along = 0.0
    for axis in range(3):
        direction = 0.5 * (low[b, axis] + high[b, axis] - low[a, axis] - high[a, axis]) / centre
        # the most of −n₀ᵀΔv over Δv in [slow_b − fast_a, fast_b − slow_a]
        along += max(-direction * (slow[b, axis] - fast[a, axis]), -direction * (fast[b, axis] - slow[a, axis]))
    closing = max(min(largest, along + turn * largest), 0.0)
    return max(distance, centre - reach), radius(closing, across_mps2, authority_mps2, safety_distance_m, period_s)


@njit(cache=True)
def _room(rows, count, extra):
    """``rows`` (M, 2) with room for ``extra`` more after its first ``count`` (doubled when full)."""
    if count + extra <= rows.shape[0]:
        return rows
    grown = np.empty((max(2 * rows.shape[0], count + extra), 2), np.int64)
    grown[:count] = rows[:count]
    return grown


@njit(cache=True)
def _push(out, count, i, j):
    """Append ``(min, max)`` to ``out`` (grown by doubling); returns the array and the new count."""
    out = _room(out, count, 1)
    out[count, 0] = min(i, j)
    out[count, 1] = max(i, j)
    return out, count + 1


@njit(cache=True)
def _leaf_pairs(a, b, reach_m, tree, drones, limits, out, found):
    """Test (1) on every pair between leaves ``a`` and ``b`` (or within ``a``), skipping at once those
    farther than ``reach_m``."""
    start, stop = tree[0], tree[1]
    position, velocity, pinned, ids = drones
    across, braking, safety_distance_m, period_s = limits
    reach_square = reach_m * reach_m
    for p in range(start[a], stop[a]):
        for q in range(p + 1 if a == b else start[b], stop[b]):
            gx = position[q, 0] - position[p, 0]
            gy = position[q, 1] - position[p, 1]
            gz = position[q, 2] - position[p, 2]
            if gx * gx + gy * gy + gz * gz >= reach_square:
                continue
            authority = braking if pinned[p] or pinned[q] else 2.0 * braking
            if _needed(p, q, position, velocity, across, authority, safety_distance_m, period_s):
                out, found = _push(out, found, ids[p], ids[q])
    return out, found


@njit(cache=True, inline="always")
def _expand(a, b, tree, limits, children):
    """What becomes of the node pair ``(a, b)`` in the descent: writes up to three pairs to ``children``
    and returns how many (0: passed over, −1: two leaves, to be tested pair by pair) and the pair's
    bound ``R`` (:func:`reach`)."""
    start, stop, low, high, slow, fast, held = tree
    across, braking, safety_distance_m, period_s = limits
    nodes = start.size
    leaf_a, leaf_b = 2 * a + 1 >= nodes, 2 * b + 1 >= nodes
    if a == b and not leaf_a:  # a node with itself: each half with itself, and the halves together
        children[0, 0], children[0, 1] = 2 * a + 1, 2 * a + 1
        children[1, 0], children[1, 1] = 2 * a + 2, 2 * a + 2
        children[2, 0], children[2, 1] = 2 * a + 1, 2 * a + 2
        return 3, 0.0
    authority = braking if held[a] or held[b] else 2.0 * braking
    distance, bound = reach(low, high, slow, fast, a, b, across, authority, safety_distance_m, period_s)
    if distance >= bound:
        return 0, bound
    if leaf_a and leaf_b:
        return -1, bound
    if leaf_b or (not leaf_a and stop[a] - start[a] >= stop[b] - start[b]):  # split the larger
        children[0, 0], children[0, 1], children[1, 0], children[1, 1] = 2 * a + 1, b, 2 * a + 2, b
    else:
        children[0, 0], children[0, 1], children[1, 0], children[1, 1] = a, 2 * b + 1, a, 2 * b + 2
    return 2, bound


@njit(cache=True)
def _descend(first_a, first_b, tree, drones, limits):
    """Every pair failing (1) below the node pair ``(first_a, first_b)``, as (P, 2) ``(min, max)`` ids."""
    out = np.empty((64, 2), np.int64)
    found = 0
    stack = np.empty((256, 2), np.int64)
    stack[0, 0], stack[0, 1] = first_a, first_b
    size = 1
    children = np.empty((3, 2), np.int64)
    while size:
        size -= 1
        a, b = stack[size, 0], stack[size, 1]
        count, bound = _expand(a, b, tree, limits, children)
        if count < 0:
            out, found = _leaf_pairs(a, b, bound, tree, drones, limits, out, found)
            continue
        stack = _room(stack, size, count)
        for c in range(count):
            stack[size, 0], stack[size, 1] = children[c, 0], children[c, 1]
            size += 1
    return out[:found]


@njit(cache=True)
def tasks(tree, limits, wanted):
    """About ``wanted`` node pairs whose descents together find every pair (the first levels breadth first)."""
    queue = np.empty((4 * wanted + 8, 2), np.int64)
    queue[0, 0], queue[0, 1] = 0, 0
    head, tail = 0, 1
    children = np.empty((3, 2), np.int64)
    done = np.empty((4 * wanted + 8, 2), np.int64)  # leaf pairs met on the way: tasks of their own
    finished = 0
    while head < tail and tail - head < wanted:
        a, b = queue[head, 0], queue[head, 1]
        head += 1
        count, _ = _expand(a, b, tree, limits, children)
        if count < 0:
            done = _room(done, finished, 1)
            done[finished, 0], done[finished, 1] = a, b
            finished += 1
            continue
        if tail + count > queue.shape[0]:  # compact, then grow
            queue[:tail - head] = queue[head:tail].copy()
            tail, head = tail - head, 0
            queue = _room(queue, tail, count)
        for c in range(count):
            queue[tail, 0], queue[tail, 1] = children[c, 0], children[c, 1]
            tail += 1
    return np.vstack((queue[head:tail], done[:finished]))


@njit(cache=True, parallel=True)
def descend_all(work, tree, drones, limits):
    """The descents of all node pairs ``work`` (:func:`tasks`), two cores at a time, as (P, 2) ids."""
    counts = np.zeros(work.shape[0], np.int64)
    kept = np.empty((work.shape[0], TASK_CAPACITY, 2), np.int64)
    for t in prange(work.shape[0]):
        pairs = _descend(work[t, 0], work[t, 1], tree, drones, limits)
        counts[t] = pairs.shape[0]
        if pairs.shape[0] <= TASK_CAPACITY:
            kept[t, :pairs.shape[0]] = pairs
    out = np.empty((counts.sum(), 2), np.int64)
    offset = 0
    for t in range(work.shape[0]):
        if counts[t] <= TASK_CAPACITY:
            out[offset:offset + counts[t]] = kept[t, :counts[t]]
        else:
            out[offset:offset + counts[t]] = _descend(work[t, 0], work[t, 1], tree, drones, limits)
        offset += counts[t]
    return out


@njit(cache=True)
def obstacle_pairs(position, velocity, obstacles, cap, own_mps2, braking_mps2, safety_distance_m, period_s, tree,
                   ids):
    """Every pair failing (1) between an obstacle (rows ``obstacles`` of ``position``, acceleration bound
    ``cap``) and a drone of the tree: each obstacle descends it as a box of one point (after the nodes)."""
    start, stop, low, high, slow, fast, _ = tree
    nodes = start.size
    out = np.empty((64, 2), np.int64)
    found = 0
    low, high = np.vstack((low, position[obstacles])), np.vstack((high, position[obstacles]))
    slow, fast = np.vstack((slow, velocity[obstacles])), np.vstack((fast, velocity[obstacles]))
    stack = np.empty((256, 2), np.int64)  # node ids in column 0 (the rows' shape :func:`_room` grows)
    for index in range(obstacles.size):
        o = obstacles[index]
        across = own_mps2 + cap[o]
        authority = max(braking_mps2 - cap[o], 0.1 * braking_mps2)
        size = 1
        stack[0, 0] = 0
        while size:
            size -= 1
            k = stack[size, 0]
            distance, bound = reach(low, high, slow, fast, nodes + index, k, across, authority, safety_distance_m,
                                    period_s)
            if distance >= bound:
                continue
            if 2 * k + 1 >= nodes:
                for p in range(start[k], stop[k]):
                    if _needed(o, ids[p], position, velocity, across, authority, safety_distance_m, period_s):
                        out, found = _push(out, found, o, ids[p])
                continue
            stack = _room(stack, size, 2)
            stack[size, 0], stack[size + 1, 0] = 2 * k + 1, 2 * k + 2
            size += 2
    return out[:found]
