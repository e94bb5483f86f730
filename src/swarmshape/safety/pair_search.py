"""Which pairs the safety filter must hold this step: a compiled grid search that tests every pair by its
own closing rate (numba).

A pair ``(i, j)`` at distance ``d`` closing at ``c = max(0, −ḋ)`` needs no constraint when

    ``d >= D_s + c·T + a_m·T²/2 + (c + a_m·T + ε)² / (2A)``                                    (1)

(``a_m`` the bound on their relative acceleration, ``A`` the pair's braking authority (below), ``ε`` the
turning margin, :func:`~swarmshape.safety.barrier.pair_margin`): even the relative acceleration
``−a_m`` held for ``T`` keeps the pair beyond ``D_s`` and ends inside its braking set, since along the
pair's direction the closing rate grows by at most ``a_m·T`` within the hold. Every pair that fails (1)
is returned; the filter then builds the exact constraint (or finds none needed) for those alone.

The search finds every pair that can fail (1) without reading all pairs: the movable drones are
split in halves at the median of the widest axis (a k-d tree) whose every node keeps the box of its
drones' positions and the box of their velocities. Two nodes are passed over when no pair between
them can fail (1): their distance is at least the boxes' distance, and their closing rate at most
``max(−n₀ᵀΔv) + |n − n₀|·max|Δv|`` over the velocity boxes' difference, ``n₀`` the direction between
the nodes' centres and ``|n − n₀| <= sqrt(2 − 2·cos θ)``, ``sin θ = (r_a + r_b)/|c_b − c_a|`` (``r`` the
boxes' half diagonals): every direction between the nodes lies within ``θ`` of ``n₀``. Nodes that
cannot be passed over are split until their drones are tested pair by pair. Obstacles (the leader,
lost drones: weaker authority, their own acceleration bound) each descend the same tree as a point.
A pair counts on both drones' braking (``A = 2·a_b/k``) unless one of them is *pinned* (pushed by an
obstacle or a wall this step, :class:`~swarmshape.safety.barrier.BarrierFilter`): then on one drone's
(``A = a_b/k``); the obstacles' pairs are searched first, so that the pinned drones are known.
A swarm that flies together (a show) and a cloud converging on its slots (drones near each other
fly alike) are both passed over in blocks; the search reads pairs only where motion is disordered.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmshape.safety import pair_tree

__all__ = ["PairSearch", "candidate_pairs"]

TASKS = 256  # node pairs the descent is cut into, for two cores (fewer balance worse)


@dataclass(frozen=True, eq=False)
class PairSearch:
    """The search tree of one control step over the movable drones (built once, read twice).

    ``position`` (N, 3) m and ``velocity`` (N, 3) m/s, world; ``movable`` (N,) bool (the others are
    obstacles)."""

    position: np.ndarray
    velocity: np.ndarray
    movable: np.ndarray
    order: np.ndarray  # movable drones' ids in the tree's order
    nodes: tuple  # (start, stop, low, high, slow, fast)

    @classmethod
    def build(cls, position, velocity, movable) -> "PairSearch":
        position = np.ascontiguousarray(position, dtype=float)
        velocity = np.ascontiguousarray(velocity, dtype=float)
        movable = np.asarray(movable, bool)
        drones = np.nonzero(movable)[0]
        if drones.size == 0:
            return cls(position, velocity, movable, drones, ())
        order, *nodes = pair_tree.build(position[drones], velocity[drones])
        return cls(position, velocity, movable, drones[order], tuple(nodes))

    def obstacle_pairs(self, cap, own_mps2, braking_mps2, safety_distance_m, period_s) -> np.ndarray:
        """(P, 2) pairs ``(i, j)``, ``i < j``, sorted, of an obstacle and a drone that fail (1):
        ``cap`` (N,) m/s² each obstacle's acceleration bound over the hold, ``own_mps2`` a drone's
        (``a_cap``), ``braking_mps2`` one drone's part of a pair's braking (``a_b/k``)."""
        obstacles = np.nonzero(~self.movable)[0]
        if obstacles.size == 0 or self.order.size == 0:
            return np.zeros((0, 2), np.int64)
        tree = (*self.nodes, np.zeros(self.nodes[0].size, np.bool_))
        pairs = pair_tree.obstacle_pairs(self.position, self.velocity, obstacles, np.ascontiguousarray(cap, float),
                                         float(own_mps2), float(braking_mps2), float(safety_distance_m),
                                         float(period_s), tree, self.order)
        return _sorted(pairs, self.position.shape[0])

    def drone_pairs(self, pinned, own_mps2, braking_mps2, safety_distance_m, period_s) -> np.ndarray:
        """(P, 2) pairs ``(i, j)``, ``i < j``, sorted, of two drones that fail (1): a pair with a
        ``pinned`` (N,) bool drone counts on ``braking_mps2`` (``a_b/k``), any other on twice that."""
        if self.order.size < 2:
            return np.zeros((0, 2), np.int64)
        ordered_pinned = np.ascontiguousarray(np.asarray(pinned, bool)[self.order])
        tree = (*self.nodes, pair_tree.mark_held(self.nodes[0], self.nodes[1], ordered_pinned))
        drones = (np.ascontiguousarray(self.position[self.order]), np.ascontiguousarray(self.velocity[self.order]),
                  ordered_pinned, self.order)
        limits = (2.0 * float(own_mps2), float(braking_mps2), float(safety_distance_m), float(period_s))
        pairs = pair_tree.descend_all(pair_tree.tasks(tree, limits, TASKS), tree, drones, limits)
        return _sorted(pairs, self.position.shape[0])


def candidate_pairs(position, velocity, movable, cap, own_mps2, braking_mps2, safety_distance_m, period_s,
                    pinned=None) -> np.ndarray:
    """(P, 2) int64 pairs ``i < j``, each once, sorted by ``(i, j)``: every pair that fails (1) of the
    module docstring (pairs of two obstacles left out). Arguments as for :class:`PairSearch`;
    ``pinned`` (N,) bool, default none."""
    search = PairSearch.build(position, velocity, movable)
    pinned = np.zeros(search.position.shape[0], bool) if pinned is None else pinned
    pairs = np.vstack([search.obstacle_pairs(cap, own_mps2, braking_mps2, safety_distance_m, period_s),
                       search.drone_pairs(pinned, own_mps2, braking_mps2, safety_distance_m, period_s)])
    return _sorted(pairs, search.position.shape[0])


def _sorted(pairs: np.ndarray, count: int) -> np.ndarray:
    """``pairs`` (P, 2) ``(min, max)`` each once, sorted."""
    if pairs.shape[0] == 0:
        return np.zeros((0, 2), np.int64)
    key = np.unique(pairs[:, 0] * count + pairs[:, 1])
    return np.column_stack([key // count, key % count])
