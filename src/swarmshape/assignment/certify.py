"""Optimality certificates of an :class:`~swarmshape.assignment.api.Assignment`, without re-solving.

Both certificates, :func:`verify` (the matrix) and :func:`verify_points` (the coordinates), are
sound by construction:

* a NaN (or ``-inf``) cost is a ``ValueError`` naming the entry; ``+inf`` is a forbidden pair;
* non-finite duals or a non-finite claimed cost are a rejection (``False``), since every comparison
  with NaN is False and would otherwise pass every test;
* each pair's tolerance is relative to *its own* cost, ``rtol · max(1, |C_ij|)``, not to the
  largest cost (one drone 1,000 km away must not widen the others' tolerance), plus the float64
  rounding of duals of that size, whose total must stay below ``rtol`` of the matching's cost (so
  duals shifted by 1e13 cannot buy slack); the reduced costs ``C_ij - u_i - v_j`` are computed
  exactly (two-sum, :mod:`swarmshape.assignment.reduced`), so no duals can pass by rounding;
* the claimed ``cost`` is checked against the matched costs, ``n_slots`` against the problem;
* the bottleneck's "nothing shorter" test handles a zero threshold (no pair is shorter than 0).

A passing certificate proves, for any other complete matching ``σ``,
``cost(ours) - cost(σ) <= rtol · (Σ max(1, C_ours) + Σ max(1, C_σ) + max(1, cost(ours)) + 2·M·max(1, C̄))``
with ``C̄`` the mean matched cost (the last term is the rectangular sign conditions' allowance):
a bound relative to the costs alone.
"""

from __future__ import annotations

import numpy as np

from swarmshape.assignment.api import Assignment, validate_points
from swarmshape.assignment.costs import Objective, Transform, cost_matrix, paper_weights
from swarmshape.assignment.dense import has_matching_below
from swarmshape.assignment.reduced import dual_allowances, relative_slack, worst_points_slack
from swarmshape.assignment.sparse import saturates_within

__all__ = ["verify", "verify_points"]


def verify(cost, assignment: Assignment, *, rtol: float = 1e-9) -> bool:
    """Certify that ``assignment`` is optimal for ``cost``, without re-solving.

    For ``SUM`` and ``SUM_SQUARED`` (and the paper's transform) the certificate is the duals, in
    O(N·M): each drone has at most one slot and each slot at most one drone, ``min(N, M)`` pairs
    are matched, dual feasibility ``C_ij - u_i - v_j >= -tol_ij`` on every allowed pair,
    ``|C_ij - u_i - v_j| <= tol_ij`` on matched pairs (complementary slackness),
    ``tol_ij = rtol · max(1, |C_ij|)`` and the difference computed exactly, and, for rectangular problems, zero labels on the
    unmatched side with all labels on that side <= 0. Together these prove the matching's total
    is minimal (LP duality). The claimed ``assignment.cost`` must be the matched pairs' total.

    For ``BOTTLENECK`` it checks, in this order, that the claimed ``assignment.cost`` is the
    matching's own longest entry ``t``; that no complete matching uses only entries below ``t``
    (one Hopcroft–Karp maximum matching on the pairs ``C_ij < t - rtol · max(1, t)``, which proves ``t`` is
    the least achievable longest move; for ``t = 0`` no entry qualifies); and, with the duals,
    that the total is minimal among matchings whose entries are all ``<= t`` (the tie-break).

    What can never pass (see the module): non-finite duals or claimed cost, a claimed cost that
    is not the matching's, duals that violate a pair by more than that pair's own tolerance
    (computed exactly, so neither large duals nor one far-away drone's large costs can widen it).

    Parameters
    ----------
    cost : (N, M) array_like
        ``cost_matrix(positions, slots, assignment.objective)``, with ``+inf`` for forbidden
        pairs. For ``transform="paper"`` the paper's weights are derived from it.
    assignment : Assignment
        A result of :func:`assign` made without ``slot_priority``.
    rtol : float
        Tolerance relative to each pair's own cost: ``tol_ij = rtol · max(1, |C_ij|)`` plus the
        duals' rounding (see the module); the sign conditions on labels allow
        ``rtol · max(1, mean matched cost)``.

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
    if not _claimed_cost_holds(objective_costs, assignment, rtol):
        return False
    if assignment.objective is Objective.BOTTLENECK:
        longest = float(objective_costs.max()) if assigned.size else 0.0
        if has_matching_below(cost, longest - rtol * max(1.0, longest)):
            return False
        cost = np.where(cost <= longest + rtol * max(1.0, longest), cost, np.inf)
    allowances = _checkable_allowances(u, v, objective_costs, rtol)
    if allowances is None:
        return False
    drone_allowance, slot_allowance = allowances
    slack = relative_slack(cost, u[:, None], v[None, :], drone_allowance[:, None] + slot_allowance[None, :])
    if slack.size and slack.min() < -rtol:
        return False
    if assigned.size and relative_slack(cost[assigned, slots_used], u[assigned], v[slots_used],
                                        drone_allowance[assigned] + slot_allowance[slots_used], matched=True).max() > rtol:
        return False
    return _rectangular_signs(u, v, slot_of, slots_used, _label_tolerance(objective_costs, rtol))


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


def _claimed_cost_holds(matched_costs, assignment, rtol) -> bool:
    """``assignment.cost`` is the matched pairs' longest (``BOTTLENECK``) or total, within ``rtol``
    of its own size (at least 1)."""
    if assignment.objective is Objective.BOTTLENECK:
        longest = float(matched_costs.max(initial=0.0))
        return abs(longest - assignment.cost) <= rtol * max(1.0, abs(longest))
    total = float(matched_costs.sum())
    return abs(total - assignment.cost) <= rtol * max(1.0, float(np.abs(matched_costs).sum()))


def _checkable_allowances(u, v, matched_costs, rtol):
    """The duals' rounding allowances (:func:`~swarmshape.assignment.reduced.dual_allowances`), or
    None when their total exceeds ``rtol`` of the matching's cost: duals that large (a common
    shift by 1e13, say) leave float64 no digits to certify the costs with."""
    drone_allowance, slot_allowance = dual_allowances(u, v)
    total = 2.0 * (float(drone_allowance.sum()) + float(slot_allowance.sum()))
    if total > rtol * max(1.0, float(np.abs(matched_costs).sum())):
        return None
    return drone_allowance, slot_allowance


def _label_tolerance(matched_costs, rtol) -> float:
    """The sign conditions' allowance on a label: ``rtol`` times the mean matched cost's size (at least 1)."""
    mean = float(np.abs(matched_costs).mean()) if matched_costs.size else 0.0
    return rtol * max(1.0, mean)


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
    :func:`verify` — a valid matching, the claimed cost, dual feasibility ``C_ij - u_i - v_j >= -tol_ij``
    for every pair (a compiled loop over all slots per drone, computing ``C_ij`` from the
    coordinates), equality on matched pairs and the rectangular sign conditions. For
    ``bottleneck`` also: the claimed cost is the matching's longest move ``t``, no row-saturating
    matching uses only pairs shorter than ``t - rtol · max(1, t)`` (Hopcroft–Karp over the implicit graph of
    those pairs, O(N·M) time per phase, O(N + M) memory; for ``t = 0`` no pair is shorter), and the
    duals are checked on the pairs within ``t`` only (the tie-break's allowance,
    ``t + rtol · max(1, t)``, as its solver's). The paper's transform builds the matrix and calls
    :func:`verify`.

    Non-finite duals or claimed cost are a rejection (False); reduced costs are computed exactly
    (see :func:`verify`).

    Parameters
    ----------
    positions : (N, 3) array_like — m;  slots : (M, 3) array_like — m
    assignment : Assignment
    rtol : float
        Tolerance relative to each pair's own cost, ``tol_ij = rtol · max(1, C_ij)`` (m or m²),
        never to the duals (whose common shift is free) nor to the largest cost.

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
    gap = positions[assigned] - slots[slots_used]
    matched_costs = np.einsum("ij,ij->i", gap, gap)
    matched_costs = matched_costs if squared else np.sqrt(matched_costs)
    if not _claimed_cost_holds(matched_costs, assignment, rtol):
        return False
    allowances = _checkable_allowances(u, v, matched_costs, rtol)
    if allowances is None:
        return False
    drone_allowance, slot_allowance = allowances
    if assigned.size and relative_slack(matched_costs, u[assigned], v[slots_used],
                                        drone_allowance[assigned] + slot_allowance[slots_used], matched=True).max() > rtol:
        return False
    longest = np.inf
    if assignment.objective is Objective.BOTTLENECK:
        longest = float(matched_costs.max(initial=0.0))
        if _shorter_matching_exists(local_p, local_s, assignment, longest - rtol * max(1.0, longest)):
            return False
        longest += rtol * max(1.0, longest)
    worst = worst_points_slack(local_p, local_s, u, v, allowances, squared, longest)
    if worst.size and worst.min() < -rtol:
        return False
    return _rectangular_signs(u, v, np.asarray(assignment.slot_of), slots_used, _label_tolerance(matched_costs, rtol))
