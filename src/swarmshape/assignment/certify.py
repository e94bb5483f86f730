"""Optimality certificates of an :class:`~swarmshape.assignment.api.Assignment`, without re-solving.

Both certificates, :func:`verify` (the matrix) and :func:`verify_points` (the coordinates), are
sound by construction:

* a NaN (or ``-inf``) cost is a ``ValueError`` naming the entry; ``+inf`` is a forbidden pair;
* non-finite duals or a non-finite claimed cost are a rejection (``False``), since every comparison
  with NaN is False and would otherwise pass every test;
* the tolerance is ``rtol`` times the *costs'* scale, never the duals': the duals' common shift
  (``u + c``, ``v - c``) is free and must not widen it; duals so large that float64 rounding of
  ``C_ij - u_i - v_j`` exceeds the tolerance cannot be checked and are rejected;
* the claimed ``cost`` is checked against the matched costs, ``n_slots`` against the problem;
* the bottleneck's "nothing shorter" test handles a zero threshold (no pair is shorter than 0).
"""

from __future__ import annotations

import numpy as np

from swarmshape.assignment.api import Assignment, validate_points
from swarmshape.assignment.costs import Objective, Transform, cost_matrix, paper_weights
from swarmshape.assignment.dense import has_matching_below
from swarmshape.assignment.sparse import all_pairs_violations, saturates_within

__all__ = ["verify", "verify_points", "ROUNDING_ULPS"]

#: Float64 rounding of ``C_ij - u_i - v_j`` stays below this many machine epsilons of ``|C| + |u| + |v|``
ROUNDING_ULPS = 8


def verify(cost, assignment: Assignment, *, rtol: float = 1e-9) -> bool:
    """Certify that ``assignment`` is optimal for ``cost``, without re-solving.

    For ``SUM`` and ``SUM_SQUARED`` (and the paper's transform) the certificate is the duals, in
    O(N·M): each drone has at most one slot and each slot at most one drone, ``min(N, M)`` pairs
    are matched, dual feasibility ``u_i + v_j <= C_ij`` on every allowed pair, equality on
    matched pairs (complementary slackness) and, for rectangular problems, zero labels on the
    unmatched side with all labels on that side <= 0. Together these prove the matching's total
    is minimal (LP duality). The claimed ``assignment.cost`` must be the matched pairs' total.

    For ``BOTTLENECK`` it checks, in this order, that the claimed ``assignment.cost`` is the
    matching's own longest entry ``t``; that no complete matching uses only entries below ``t``
    (one Hopcroft–Karp maximum matching on the pairs ``C_ij < t - tol``, which proves ``t`` is
    the least achievable longest move; for ``t = 0`` no entry qualifies); and, with the duals,
    that the total is minimal among matchings whose entries are all ``<= t`` (the tie-break).

    What can never pass (see the module): non-finite duals or claimed cost, a claimed cost that
    is not the matching's, duals so large that float64 rounding of ``C_ij - u_i - v_j`` exceeds the
    tolerance; the tolerance is relative to the costs, so shifting the duals cannot widen it.

    Parameters
    ----------
    cost : (N, M) array_like
        ``cost_matrix(positions, slots, assignment.objective)``, with ``+inf`` for forbidden
        pairs. For ``transform="paper"`` the paper's weights are derived from it.
    assignment : Assignment
        A result of :func:`assign` made without ``slot_priority``.
    rtol : float
        Tolerance relative to the largest finite cost (at least 1): ``tol = rtol · max(1, max |C|)``.

    Returns
    -------
    bool
        False for any violated condition, including a ``slot_of`` that is out of range,
        repeats a slot, or has the wrong shape, a wrong ``n_slots``, and non-finite duals.

    Raises
    ------
    ValueError
        ``cost`` is not a matrix, or has a NaN or ``-inf`` entry (named; ``+inf`` is a forbidden
        pair), or ``assignment`` has no duals (made with ``slot_priority``).
    """
    _require_duals(assignment)
    cost = _cost_input(cost)
    n, m = cost.shape
    matched = _matched_pairs(assignment, n, m)
    if matched is None or not _finite_claims(assignment):
        return False
    assigned, slots_used = matched
    u, v, slot_of = assignment.drone_duals, assignment.slot_duals, assignment.slot_of
    allowed = np.isfinite(cost)  # +inf: a forbidden pair
    objective_costs = cost[assigned, slots_used]  # the claimed cost's units (distances for the paper's transform)
    if assignment.transform is Transform.PAPER:
        cost = np.where(allowed, -paper_weights(cost), np.inf)
    cost_scale = float(np.abs(cost[allowed]).max()) if allowed.any() else 0.0
    scale = rtol * max(1.0, cost_scale)
    if not _decidable(scale, cost_scale, u, v) or not _claimed_cost_holds(objective_costs, assignment, scale, rtol):
        return False
    if assignment.objective is Objective.BOTTLENECK:
        longest = float(objective_costs.max()) if assigned.size else 0.0
        if has_matching_below(cost, longest - scale):
            return False
        cost = np.where(cost <= longest + scale, cost, np.inf)
        allowed = np.isfinite(cost)
    reduced = np.where(allowed, cost - u[:, None] - v[None, :], np.inf)
    if reduced.min() < -scale:
        return False
    if np.abs(reduced[assigned, slots_used]).max() > scale:
        return False
    return _rectangular_signs(u, v, slot_of, slots_used, scale)


def _require_duals(assignment):
    if assignment.drone_duals is None or assignment.slot_duals is None:
        raise ValueError("assignment: has no duals (made with slot_priority), cannot be certified")


def _cost_input(cost):
    """``cost`` as a float64 matrix; a NaN or ``-inf`` entry is a ``ValueError`` naming it."""
    cost = np.array(cost, dtype=np.float64)
    if cost.ndim != 2:
        raise ValueError(f"cost: expected a matrix (2-D array), got a {cost.ndim}-D array")
    bad = np.isnan(cost) | (cost == -np.inf)
    if bad.any():
        i, j = (int(k) for k in np.argwhere(bad)[0])
        raise ValueError(f"cost: entry ({i}, {j}) is {cost[i, j]}; costs must be numbers, +inf for a forbidden pair")
    return cost


def _finite_claims(assignment) -> bool:
    """The duals and the claimed cost are finite numbers (NaN would pass every ``<`` test unseen)."""
    u, v = np.asarray(assignment.drone_duals, float), np.asarray(assignment.slot_duals, float)
    return bool(np.isfinite(u).all() and np.isfinite(v).all() and np.isfinite(assignment.cost))


def _decidable(tol, cost_scale, u, v) -> bool:
    """Whether float64 can decide ``C_ij - u_i - v_j >= -tol``: its rounding error, at most
    ``ROUNDING_ULPS`` machine epsilons of ``|C| + |u| + |v|``, must stay below the tolerance.
    Duals shifted far beyond the costs (``u + c``, ``v - c``) leave no digits to check and fail."""
    size = cost_scale + float(np.abs(u).max(initial=0.0)) + float(np.abs(v).max(initial=0.0))
    return ROUNDING_ULPS * np.finfo(np.float64).eps * size <= tol


def _claimed_cost_holds(matched_costs, assignment, tol, rtol) -> bool:
    """``assignment.cost`` is the matched pairs' longest (``BOTTLENECK``, within ``tol``) or total
    (within ``rtol`` of the total's size)."""
    if assignment.objective is Objective.BOTTLENECK:
        return abs(float(matched_costs.max(initial=0.0)) - assignment.cost) <= tol
    total = float(matched_costs.sum())
    return abs(total - assignment.cost) <= rtol * max(1.0, float(np.abs(matched_costs).sum()))


def _matched_pairs(assignment, n, m):
    """(drones, their slots) of a valid matching of ``min(n, m)`` pairs, or None (shape, range, repeats)."""
    slot_of = np.asarray(assignment.slot_of)
    u, v = assignment.drone_duals, assignment.slot_duals
    if slot_of.shape != (n,) or u.shape != (n,) or v.shape != (m,) or slot_of.dtype.kind not in "iu":
        return None
    if assignment.n_slots != m:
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
    :func:`verify` — a valid matching, the claimed cost, dual feasibility ``C_ij - u_i - v_j >= -tol``
    for every pair (a compiled loop over all slots per drone, computing ``C_ij`` from the
    coordinates), equality on matched pairs and the rectangular sign conditions. For
    ``bottleneck`` also: the claimed cost is the matching's longest move ``t``, no row-saturating
    matching uses only pairs shorter than ``t - tol`` (Hopcroft–Karp over the implicit graph of
    those pairs, O(N·M) time per phase, O(N + M) memory; for ``t = 0`` no pair is shorter), and the
    duals are checked on the pairs within ``t`` only (the tie-break's allowance,
    ``t + rtol · max(1, t)``, as its solver's). The paper's transform builds the matrix and calls
    :func:`verify`.

    Non-finite duals or claimed cost are a rejection (False), as are duals too large for float64
    to check against the tolerance (see :func:`verify`).

    Parameters
    ----------
    positions : (N, 3) array_like — m;  slots : (M, 3) array_like — m
    assignment : Assignment
    rtol : float
        Tolerance relative to the costs: ``tol = rtol · max(1, Ĉ)`` with ``Ĉ`` the largest cost any
        pair can have (``(max_i |p_i - o| + max_j |s_j - o|)``, squared for ``sum_squared``; ``o``
        the slots' mean), never to the duals, whose common shift is free.

    Returns
    -------
    bool

    Raises
    ------
    ValueError
        A bad shape or a non-finite coordinate (named), or an assignment without duals.
    """
    positions = validate_points(positions, "positions", "drone")
    slots = validate_points(slots, "slots", "slot")
    if assignment.transform is Transform.PAPER:
        return verify(cost_matrix(positions, slots, assignment.objective), assignment, rtol=rtol)
    _require_duals(assignment)
    matched = _matched_pairs(assignment, positions.shape[0], slots.shape[0])
    if matched is None or not _finite_claims(assignment):
        return False
    assigned, slots_used = matched
    u, v = assignment.drone_duals, assignment.slot_duals
    squared = assignment.objective is Objective.SUM_SQUARED
    origin = slots.mean(axis=0)  # a common translation changes no cost and keeps the numbers small
    local_p, local_s = positions - origin, slots - origin
    cost_scale = _largest_pair_cost(local_p, local_s, squared)
    scale = rtol * max(1.0, cost_scale)
    gap = positions[assigned] - slots[slots_used]
    matched_costs = np.einsum("ij,ij->i", gap, gap)
    matched_costs = matched_costs if squared else np.sqrt(matched_costs)
    if not _decidable(scale, cost_scale, u, v) or not _claimed_cost_holds(matched_costs, assignment, scale, rtol):
        return False
    if np.abs(matched_costs - u[assigned] - v[slots_used]).max(initial=0.0) > scale:
        return False
    longest = np.inf
    if assignment.objective is Objective.BOTTLENECK:
        longest = float(matched_costs.max(initial=0.0))
        if _shorter_matching_exists(local_p, local_s, assignment, longest - scale):
            return False
        longest += rtol * max(1.0, longest)
    worst, _ = all_pairs_violations(local_p, local_s, u, v, squared, scale, keep=1, longest=longest)
    if worst.min() < -scale:
        return False
    return _rectangular_signs(u, v, np.asarray(assignment.slot_of), slots_used, scale)


def _largest_pair_cost(local_p, local_s, squared) -> float:
    """An upper bound (within 2x) of every pair's cost: ``max |p| + max |s|`` (m), or its square (m²)."""
    reach = float(np.sqrt(np.einsum("ij,ij->i", local_p, local_p).max())
                  + np.sqrt(np.einsum("ij,ij->i", local_s, local_s).max()))
    return reach * reach if squared else reach
