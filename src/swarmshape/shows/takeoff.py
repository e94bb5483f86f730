"""Groups of drones that may share a take-off layer: ``decompose_points`` and ``plan_takeoff``.

Skybrush Studio for Blender takes off in layers when the take-off grid is tighter than the
safety distance: every drone climbs straight up above its ground position, the drones of group
``g`` (of ``K``) to ``base_altitude + (K - 1 - g) * layer_height``, so group 0 flies highest, and
all arrive together (``sbstudio/plugin/operators/takeoff.py``,
``create_helper_formation_for_takeoff_and_landing``). A group must therefore hold drones that are
``min_distance`` apart, and fewer groups mean a lower, shorter take-off.

That is graph colouring of the conflict graph (an edge between two points closer than
``min_distance``), which is NP-hard in general, so the colouring is heuristic but checked:

1. **Conflicts** from a k-d tree (:func:`~swarmshape.shows.point_pairs.close_pairs`, counted first).
2. **DSatur** (Brélaz 1979): colour next the vertex with the most distinct colours among its
   neighbours, ties by degree, each with the smallest free colour; then **iterated greedy**
   (Culberson 1992): recolour greedily with the colour classes as blocks in a new order, which
   never needs more colours and often fewer, until ``ITERATED_GREEDY_ROUNDS`` rounds bring none;
   the distinct colourings met with the fewest colours are kept for the downwash step.
3. **A lower bound**: the largest clique found greedily from the highest-degree vertices. When
   the number of groups equals it the result is *proven minimal* (``minimal``); else both are
   reported. On take-off grids (spacing ``s < min_distance <= s·√2`` gives the king's graph)
   DSatur's 4 groups equal the 4-clique of a 2 × 2 block.

``plan_takeoff`` measures conflicts horizontally (the layers sit straight above the ground
positions, so two drones of one layer are as far apart as their x, y) and then **minimises
downwash** without adding groups: the drones of a lower layer fly in the wake of every closer
drone above them, whose dynamic pressure falls like the inverse square of the height between
them, so the cost is ``Σ 1 / Δ²`` over the pairs closer than ``min_distance`` horizontally, ``Δ``
the number of layers between them. The order of the layers is chosen exactly for up to
``EXACT_ORDER_MAX`` groups (all permutations) and by pairwise swaps above, and single drones move
to another layer wherever it is conflict-free and lowers the cost; both repeat until nothing
improves, for each kept colouring; the least downwash wins. ``decompose_points`` measures in 3-D as Skybrush's ``operations/decompose`` does, with
``method="balanced"`` also evening out the group sizes (single conflict-free moves from larger
to smaller groups, the number of groups unchanged).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numba import njit

from swarmshape.shows.point_pairs import check_distinct, close_pairs, csr_adjacency, heap_pop, heap_push

__all__ = ["Decomposition", "TakeoffPlan", "decompose_points", "plan_takeoff", "downwash_cost",
           "DECOMPOSE_METHODS", "EXACT_ORDER_MAX", "ITERATED_GREEDY_ROUNDS"]

DECOMPOSE_METHODS = ("greedy", "balanced")
EXACT_ORDER_MAX = 8  # 8! = 40,320 layer orders, evaluated at once
ITERATED_GREEDY_ROUNDS = 12
_MOVE_PASSES = 50
_CLIQUE_BUDGET = 30_000_000  # adjacency tests spent on the lower bound


@dataclass(frozen=True)
class Decomposition:
    """Groups of points whose members are at least ``min_distance_m`` apart.

    Attributes
    ----------
    groups : (N,) int64 ndarray — the group of each point, ``0 .. num_groups - 1``, none empty
    num_groups : int
    lower_bound : int — no decomposition has fewer groups (size of a clique of close points)
    minimal : bool — ``num_groups == lower_bound``: proven to be the fewest groups
    close_pairs : int — pairs closer than ``min_distance_m`` (all in different groups)
    min_distance_m : float
    """

    groups: np.ndarray
    num_groups: int
    lower_bound: int
    minimal: bool
    close_pairs: int
    min_distance_m: float

    def to_wire(self) -> dict:
        """The ``decompose`` answer as Skybrush Studio reads it (``groups``), plus the bound."""
        return {"version": 1, "groups": self.groups.tolist(), "num_groups": self.num_groups,
                "lower_bound": self.lower_bound, "minimal": self.minimal}


@dataclass(frozen=True)
class TakeoffPlan(Decomposition):
    """A :class:`Decomposition` into take-off layers (group 0 highest) with its downwash.

    Attributes
    ----------
    downwash : float — ``Σ 1/Δ²`` over pairs closer than ``min_distance_m`` horizontally, ``Δ``
        the layers between them (the minimised cost)
    adjacent_layer_pairs : int — of those pairs, how many are in neighbouring layers (``Δ = 1``)
    """

    downwash: float = 0.0
    adjacent_layer_pairs: int = 0

    def to_wire(self) -> dict:
        """The ``plan-takeoff`` answer as Skybrush Studio reads it (``groups``), plus the measures."""
        return {**super().to_wire(), "downwash": self.downwash, "adjacent_layer_pairs": self.adjacent_layer_pairs}


# ----------------------------------------------------------------------------------------- colouring


@njit(cache=True)
def _dsatur(offsets, neighbours):
    """DSatur colouring: the most saturated uncoloured vertex next, ties by degree then index."""
    n = offsets.shape[0] - 1
    degree = offsets[1:] - offsets[:-1]
    max_degree = degree.max() if n > 0 else 0
    words = (max_degree + 2 + 63) // 64
    seen = np.zeros((n, words), dtype=np.uint64)
    saturation = np.zeros(n, dtype=np.int64)
    colours = np.full(n, -1, dtype=np.int64)
    scale = max_degree + 1
    heap = np.empty(n + neighbours.shape[0] + 1, dtype=np.int64)
    size = 0
    for v in range(n):
        size = heap_push(heap, size, -(degree[v]) * n + v)
    coloured = 0
    while coloured < n:
        key, size = heap_pop(heap, size)
        v = key % n
        priority = -((key - v) // n)
        if colours[v] >= 0 or priority != saturation[v] * scale + degree[v]:
            continue  # stale entry
        colour = 0
        for w in range(words):  # smallest colour not among the neighbours'
            free = ~seen[v, w]
            if free != 0:
                bit = 0
                while (free >> np.uint64(bit)) & np.uint64(1) == 0:
                    bit += 1
                colour = w * 64 + bit
                break
        colours[v] = colour
        coloured += 1
        word, bit = colour // 64, np.uint64(colour % 64)
        for k in range(offsets[v], offsets[v + 1]):
            u = neighbours[k]
            if colours[u] < 0 and (seen[u, word] >> bit) & np.uint64(1) == 0:
                seen[u, word] |= np.uint64(1) << bit
                saturation[u] += 1
                size = heap_push(heap, size, -(saturation[u] * scale + degree[u]) * n + u)
    return colours


@njit(cache=True)
def _greedy_in_order(offsets, neighbours, order, limit):
    """Greedy colouring visiting ``order``: each vertex takes the smallest colour its coloured
    neighbours leave free (at most ``limit`` colours are ever needed)."""
    n = order.shape[0]
    colours = np.full(n, -1, dtype=np.int64)
    stamp = np.full(limit + 1, -1, dtype=np.int64)
    for v in order:
        for k in range(offsets[v], offsets[v + 1]):
            c = colours[neighbours[k]]
            if c >= 0:
                stamp[c] = v
        c = 0
        while stamp[c] == v:
            c += 1
        colours[v] = c
    return colours


def _iterated_greedy(offsets, neighbours, colours, rng):
    """Culberson's iterated greedy: colour classes as blocks, reordered; never more colours.

    Returns every distinct colouring met with the fewest colours (DSatur's first), for the
    downwash step to choose among."""
    best_k = int(colours.max()) + 1
    found = [colours]
    stale = 0
    for round_index in range(4 * ITERATED_GREEDY_ROUNDS):
        k = int(colours.max()) + 1
        sizes = np.bincount(colours, minlength=k)
        strategy = round_index % 3
        if strategy == 0:
            class_order = np.arange(k)[::-1]
        elif strategy == 1:
            class_order = np.argsort(-sizes, kind="stable")
        else:
            class_order = rng.permutation(k)
        rank = np.empty(k, dtype=np.int64)
        rank[class_order] = np.arange(k)
        order = np.argsort(rank[colours], kind="stable").astype(np.int64)
        colours = _greedy_in_order(offsets, neighbours, order, k)
        new_k = int(colours.max()) + 1
        if new_k < best_k:
            best_k, found, stale = new_k, [colours], 0
        else:
            if new_k == best_k and len(found) < ITERATED_GREEDY_ROUNDS:
                found.append(colours)
            stale += 1
            if stale >= ITERATED_GREEDY_ROUNDS:
                break
    return found


@njit(cache=True)
def _adjacent(offsets, neighbours, a, b):
    lo, hi = offsets[a], offsets[a + 1]
    while lo < hi:  # neighbour lists are sorted
        mid = (lo + hi) // 2
        if neighbours[mid] < b:
            lo = mid + 1
        else:
            hi = mid
    return lo < offsets[a + 1] and neighbours[lo] == b


@njit(cache=True)
def _clique_bound(offsets, neighbours, by_degree, budget):
    """Size of the largest clique grown greedily from each vertex (highest degree first)."""
    best = 1 if by_degree.shape[0] > 0 else 0
    members = np.empty(offsets.shape[0], dtype=np.int64)
    spent = 0
    for v in by_degree:
        if offsets[v + 1] - offsets[v] + 1 <= best or spent > budget:
            break  # sorted by degree: no later vertex can be in a larger clique
        size = 1
        members[0] = v
        for k in range(offsets[v], offsets[v + 1]):
            u = neighbours[k]
            joins = True
            for m in range(1, size):
                spent += 1
                if not _adjacent(offsets, neighbours, u, members[m]):
                    joins = False
                    break
            if joins:
                members[size] = u
                size += 1
        best = max(best, size)
    return best


def _colour(n, first, second, seed=0):
    """Colourings with the fewest colours found for the graph with edges ``(first, second)``
    (the first is DSatur's or better), and a lower bound on the number of colours."""
    offsets, neighbours = csr_adjacency(n, first, second)
    colourings = [_dsatur(offsets, neighbours)]
    if first.size:
        colourings = _iterated_greedy(offsets, neighbours, colourings[0], np.random.default_rng(seed))
    degree = np.diff(offsets)
    bound = int(_clique_bound(offsets, neighbours, np.argsort(-degree, kind="stable").astype(np.int64),
                              _CLIQUE_BUDGET))
    return offsets, neighbours, colourings, bound


@njit(cache=True)
def _balance(offsets, neighbours, colours, k):
    """Conflict-free single moves from a larger to a smaller group until none helps."""
    n = colours.shape[0]
    sizes = np.zeros(k, dtype=np.int64)
    for v in range(n):
        sizes[colours[v]] += 1
    stamp = np.full(k, -1, dtype=np.int64)
    for _ in range(_MOVE_PASSES):
        moved = 0
        for v in range(n):
            for e in range(offsets[v], offsets[v + 1]):
                stamp[colours[neighbours[e]]] = v
            here = colours[v]
            target = here
            for c in range(k):
                if stamp[c] != v and sizes[c] < sizes[target]:
                    target = c
            if sizes[target] + 1 < sizes[here]:
                sizes[here] -= 1
                sizes[target] += 1
                colours[v] = target
                moved += 1
        if moved == 0:
            break
    return colours


# ----------------------------------------------------------------------------------------- downwash


def downwash_cost(layers, first, second) -> float:
    """``Σ 1/Δ²`` over the pairs ``(first, second)``, ``Δ = |layers[first] - layers[second]|`` (≥ 1)."""
    gap = np.abs(layers[first] - layers[second]).astype(np.float64)
    return float((1.0 / gap**2).sum()) if gap.size else 0.0


def _class_weights(layers, first, second, k):
    weights = np.zeros((k, k))
    np.add.at(weights, (layers[first], layers[second]), 1.0)
    return weights + weights.T


def _best_order(weights):
    """Layer of each colour class minimising ``Σ W_ab / (layer_a - layer_b)²``."""
    k = weights.shape[0]
    a, b = np.triu_indices(k, 1)
    w = weights[a, b]
    if k <= EXACT_ORDER_MAX:
        orders = np.array(list(itertools.permutations(range(k))), dtype=np.int64)
        if k < 2:
            return orders[0]
        cost = (w / (orders[:, a] - orders[:, b]) ** 2).sum(axis=1)
        return orders[int(np.argmin(cost))]
    order = np.arange(k)

    def cost_of(o):
        return float((w / (o[a] - o[b]) ** 2).sum())

    best = cost_of(order)
    improved = True
    while improved:
        improved = False
        for x in range(k):
            for y in range(x + 1, k):
                trial = order.copy()
                trial[[x, y]] = trial[[y, x]]
                c = cost_of(trial)
                if c < best - 1e-12:
                    order, best, improved = trial, c, True
    return order


@njit(cache=True)
def _downwash_moves(offsets, neighbours, layers, k):
    """Move single drones to a conflict-free layer wherever that lowers ``Σ 1/Δ²``."""
    n = layers.shape[0]
    count = np.zeros(k, dtype=np.int64)
    total = 0
    for _ in range(_MOVE_PASSES):
        moved = 0
        for v in range(n):
            if offsets[v + 1] == offsets[v]:
                continue
            count[:] = 0
            for e in range(offsets[v], offsets[v + 1]):
                count[layers[neighbours[e]]] += 1
            here = layers[v]
            current = 0.0
            for other in range(k):
                if count[other] > 0:
                    current += count[other] / float((here - other) * (here - other))
            best_layer, best_cost = here, current
            for c in range(k):
                if c == here or count[c] > 0:
                    continue
                cost = 0.0
                for other in range(k):
                    if count[other] > 0:
                        cost += count[other] / float((c - other) * (c - other))
                if cost < best_cost - 1e-12:
                    best_layer, best_cost = c, cost
            if best_layer != here:
                layers[v] = best_layer
                moved += 1
        total += moved
        if moved == 0:
            break
    return total


def _least_downwash(offsets, neighbours, layers, first, second):
    """Best layer order, then single conflict-free moves, repeated while either improves."""
    for _ in range(4):
        k = int(layers.max()) + 1
        before = downwash_cost(layers, first, second)
        order = _best_order(_class_weights(layers, first, second, k))
        layers = order[layers]
        _downwash_moves(offsets, neighbours, layers, k)
        layers = _compact(layers)
        if downwash_cost(layers, first, second) >= before - 1e-12 and int(layers.max()) + 1 == k:
            break
    return layers


def _compact(layers):
    """Renumber the non-empty layers ``0 .. K-1`` in their order."""
    used = np.unique(layers)
    remap = np.full(int(layers.max()) + 1, -1, dtype=np.int64)
    remap[used] = np.arange(used.size)
    return remap[layers]


# ----------------------------------------------------------------------------------------- the planners


def _validated(points, min_distance_m):
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] == 0:
        raise ValueError(f"points: expected a non-empty (N, 3) array, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError(f"points: point {int(np.argmin(np.isfinite(points).all(axis=1)))} is not finite")
    if not (np.isfinite(min_distance_m) and min_distance_m > 0):
        raise ValueError(f"min_distance: must be a finite number > 0, got {min_distance_m}")
    check_distinct(points, "points")
    return points


def decompose_points(points, min_distance_m: float, method: str = "greedy") -> Decomposition:
    """Split points into the fewest groups found whose members are ≥ ``min_distance_m`` apart (3-D).

    Parameters
    ----------
    points : (N, 3) array_like — m, no point twice
    min_distance_m : float — m, > 0
    method : {"greedy", "balanced"} — fewest groups; ``balanced`` also evens out their sizes

    Returns
    -------
    Decomposition
    """
    if method not in DECOMPOSE_METHODS:
        raise ValueError(f"method: {method!r} is not provided by swarmshape (only "
                         f"{', '.join(map(repr, DECOMPOSE_METHODS))})")
    points = _validated(points, min_distance_m)
    first, second, _ = close_pairs(points, min_distance_m)
    offsets, neighbours, colourings, bound = _colour(points.shape[0], first, second)
    colours = colourings[0]
    k = int(colours.max()) + 1
    if method == "balanced" and k > 1:
        colours = _balance(offsets, neighbours, colours.copy(), k)
    return Decomposition(colours, k, bound, k == bound, int(first.size), float(min_distance_m))


def plan_takeoff(points, min_distance_m: float) -> TakeoffPlan:
    """Layers for Skybrush Studio's layered take-off: fewest groups found, then least downwash.

    Parameters
    ----------
    points : (N, 3) array_like — m, the take-off positions, no point twice
    min_distance_m : float — m, > 0; members of a group are at least this far apart in x, y
        (hence also in 3-D)

    Returns
    -------
    TakeoffPlan
        ``groups[i]`` is drone ``i``'s layer, 0 the highest (as the plugin stacks them).
    """
    points = _validated(points, min_distance_m)
    first, second, _ = close_pairs(points, min_distance_m, horizontal=True)
    offsets, neighbours, colourings, bound = _colour(points.shape[0], first, second)
    best = None
    for colours in colourings:  # each colouring with the fewest groups, ordered and refined; the least downwash
        layers = _least_downwash(offsets, neighbours, colours.copy(), first, second)
        key = (int(layers.max()) + 1, downwash_cost(layers, first, second))
        if best is None or key < best[0]:
            best = key, layers
    layers = best[1]
    k = int(layers.max()) + 1
    gap = np.abs(layers[first] - layers[second])
    return TakeoffPlan(layers, k, bound, k == bound, int(first.size), float(min_distance_m),
                       downwash_cost(layers, first, second), int((gap == 1).sum()))
