"""Optimality certificates of an :class:`~swarmshape.assignment.api.Assignment`, without re-solving."""

from __future__ import annotations

import numpy as np

from swarmshape.assignment.api import Assignment, validate_points
from swarmshape.assignment.costs import Objective, Transform, cost_matrix, paper_weights
from swarmshape.assignment.dense import has_matching_below
from swarmshape.assignment.sparse import all_pairs_violations, saturates_within

__all__ = ["verify", "verify_points"]


def verify(cost, assignment: Assignment, *, rtol: float = 1e-9) -> bool:
    """Certify that ``assignment`` is optimal for ``cost``, without re-solving.

    For ``SUM`` and ``SUM_SQUARED`` (and the paper's transform) the certificate is the duals, in
    O(N·M): each drone has at most one slot and each slot at most one drone, ``min(N, M)`` pairs
    are matched, dual feasibility ``u_i + v_j <= C_ij`` on every allowed pair, equality on
    matched pairs (complementary slackness) and, for rectangular problems, zero labels on the
    unmatched side with all labels on that side <= 0. Together these prove the matching's total
    is minimal (LP duality).

    For ``BOTTLENECK`` it checks, in this order, that the claimed ``assignment.cost`` is the
    matching's own longest entry ``t``; that no complete matching uses only entries below ``t``
    (one Hopcroft–Karp maximum matching on the pairs ``C_ij < t - tol``, which proves ``t`` is
    the least achievable longest move); and, with the duals, that the total is minimal among
    matchings whose entries are all ``<= t`` (the tie-break).

    Parameters
    ----------
    cost : (N, M) array_like
        ``cost_matrix(positions, slots, assignment.objective)``, with ``+inf`` for forbidden
        pairs. For ``transform="paper"`` the paper's weights are derived from it.
    assignment : Assignment
        A result of :func:`assign` made without ``slot_priority``.
    rtol : float
        Tolerance relative to the largest finite cost.

    Returns
    -------
    bool
        False for any violated condition, including a ``slot_of`` that is out of range,
        repeats a slot, or has the wrong shape.
    """
    if assignment.drone_duals is None or assignment.slot_duals is None:
        raise ValueError("assignment: has no duals (made with slot_priority), cannot be certified")
    cost = np.array(cost, dtype=np.float64)
    if cost.ndim != 2:
        raise ValueError(f"cost: expected a matrix (2-D array), got a {cost.ndim}-D array")
    n, m = cost.shape
    matched = _matched_pairs(assignment, n, m)
    if matched is None:
        return False
    assigned, slots_used = matched
    u, v, slot_of = assignment.drone_duals, assignment.slot_duals, assignment.slot_of
    if assignment.transform is Transform.PAPER:
        cost = -paper_weights(cost)
    finite = np.isfinite(cost)
    scale = rtol * max(1.0, float(np.abs(cost[finite]).max()) if finite.any() else 1.0)
    if assignment.objective is Objective.BOTTLENECK:
        longest = float(cost[assigned, slots_used].max()) if assigned.size else 0.0
        if not abs(longest - assignment.cost) <= scale or has_matching_below(cost, longest - scale):
            return False
        cost = np.where(cost <= longest + scale, cost, np.inf)
        finite = np.isfinite(cost)
    reduced = np.where(finite, cost - u[:, None] - v[None, :], np.inf)
    if reduced.min() < -scale:
        return False
    if np.abs(reduced[assigned, slots_used]).max() > scale:
        return False
    return _rectangular_signs(u, v, slot_of, slots_used, scale)


def _matched_pairs(assignment, n, m):
    """(drones, their slots) of a valid matching of ``min(n, m)`` pairs, or None (shape, range, repeats)."""
    slot_of = np.asarray(assignment.slot_of)
    u, v = assignment.drone_duals, assignment.slot_duals
    if slot_of.shape != (n,) or u.shape != (n,) or v.shape != (m,) or slot_of.dtype.kind not in "iu":
        return None
    if slot_of.size and (slot_of.min() < -1 or slot_of.max() >= m):
        return None
    assigned = np.nonzero(slot_of >= 0)[0]
    slots_used = slot_of[assigned]
    if assigned.size != min(n, m) or np.unique(slots_used).size != slots_used.size:
        return None
    return assigned, slots_used


def _rectangular_signs(u, v, slot_of, slots_used, scale) -> bool:
    """The unmatched side's labels are 0 and that side's labels all <= 0 (rectangular problems)."""
    n, m = u.size, v.size
    if n < m:
        empty = np.ones(m, dtype=bool)
        empty[slots_used] = False
        return bool(np.all(np.abs(v[empty]) <= scale) and np.all(v <= scale))
    if n > m:
        spare = slot_of < 0
        return bool(np.all(np.abs(u[spare]) <= scale) and np.all(u <= scale))
    return True


def _shorter_matching_exists(positions, slots, assignment, threshold):
    """True if ``min(N, M)`` pairs all shorter than ``threshold`` (m) can be matched."""
    if positions.shape[0] <= slots.shape[0]:
        return saturates_within(positions, slots, threshold, assignment.slot_of, strict=True)[0]
    return saturates_within(slots, positions, threshold, assignment.drone_of_slot(slots.shape[0]), strict=True)[0]


def verify_points(positions, slots, assignment: Assignment, *, rtol: float = 1e-9) -> bool:
    """:func:`verify` over *all* pairs without the N×M matrix: O(N·M) time, O(N + M) memory.

    For every objective (dense or sparse, square or not) it checks the same conditions as
    :func:`verify` — a valid matching, dual feasibility ``C_ij - u_i - v_j >= -tol`` for every
    pair (a compiled loop over all slots per drone, computing ``C_ij`` from the coordinates),
    equality on matched pairs and the rectangular sign conditions. For ``bottleneck`` also: the
    claimed cost is the matching's longest move ``t``, no row-saturating matching uses only pairs
    shorter than ``t`` (Hopcroft–Karp over the implicit graph of those pairs, O(N·M) time per
    phase, O(N + M) memory), and the duals are checked on the pairs ``<= t`` only (the
    tie-break). The paper's transform builds the matrix and calls :func:`verify`.

    Parameters
    ----------
    positions : (N, 3) array_like — m;  slots : (M, 3) array_like — m
    assignment : Assignment
    rtol : float — tolerance relative to the largest matched cost (at least 1)
    """
    positions = validate_points(positions, "positions", "drone")
    slots = validate_points(slots, "slots", "slot")
    if assignment.transform is Transform.PAPER:
        return verify(cost_matrix(positions, slots, assignment.objective), assignment, rtol=rtol)
    if assignment.drone_duals is None or assignment.slot_duals is None:
        raise ValueError("assignment: has no duals (made with slot_priority), cannot be certified")
    matched = _matched_pairs(assignment, positions.shape[0], slots.shape[0])
    if matched is None:
        return False
    assigned, slots_used = matched
    u, v = assignment.drone_duals, assignment.slot_duals
    squared = assignment.objective is Objective.SUM_SQUARED
    origin = slots.mean(axis=0)  # a common translation changes no cost and keeps the numbers small
    gap = positions[assigned] - slots[slots_used]
    matched = np.einsum("ij,ij->i", gap, gap)
    matched = matched if squared else np.sqrt(matched)
    scale = rtol * max(1.0, float(np.abs(matched).max(initial=0.0)), float(np.abs(u).max()), float(np.abs(v).max()))
    if np.abs(matched - u[assigned] - v[slots_used]).max(initial=0.0) > scale:
        return False
    longest = np.inf
    if assignment.objective is Objective.BOTTLENECK:
        longest = float(matched.max(initial=0.0))
        if not abs(longest - assignment.cost) <= scale or _shorter_matching_exists(
                positions - origin, slots - origin, assignment, longest - scale):
            return False
        longest += scale
    worst, _ = all_pairs_violations(positions - origin, slots - origin, u, v, squared, scale, keep=1,
                                    longest=longest)
    if worst.min() < -scale:
        return False
    return _rectangular_signs(u, v, np.asarray(assignment.slot_of), slots_used, scale)
