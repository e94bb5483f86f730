"""Optimality certificates of an :class:`~swarmshape.assignment.api.Assignment`, without re-solving.

Both certificates, :func:`verify` (the matrix) and :func:`verify_points` (the coordinates), are
sound by construction:

* a NaN (or ``-inf``) cost is a ``ValueError`` naming the entry; ``+inf`` is a forbidden pair, and
  a matching that uses one is a rejection;
* non-finite duals or a non-finite claimed cost are a rejection (``False``), since every comparison
  with NaN is False and would otherwise pass every test;
* what the duals fail by is added up into a bound on the optimality gap
  (:mod:`swarmshape.assignment.reduced`): the slack of the matched pairs, each row's worst
  violation over *all* slots, and the rectangular sign conditions' shortfall. The certificate
  passes when that bound is at most ``rtol · Σ max(1, |C_i,ours(i)|)``, i.e. the total is within
  ``rtol`` of the optimum relative to the costs (a floor of 1 m or m² per matched pair), never to
  the duals; every reduced cost is computed exactly (two-sum), so no duals pass by rounding and a
  common dual shift counts for exactly the rounding it causes;
* the claimed ``cost`` is checked against the matched costs, ``n_slots`` against the problem;
* the bottleneck's "nothing shorter" test handles a zero threshold (no pair is shorter than 0).
"""

from __future__ import annotations

import numpy as np

from swarmshape.assignment.api import Assignment, validate_points
from swarmshape.assignment.costs import Objective, Transform, cost_matrix, paper_weights
from swarmshape.assignment.dense import has_matching_below
from swarmshape.assignment.reduced import reduced_costs, row_least_reduced
from swarmshape.assignment.sparse import saturates_within

__all__ = ["verify", "verify_points"]


def verify(cost, assignment: Assignment, *, rtol: float = 1e-9) -> bool:
    """Certify that ``assignment`` is optimal for ``cost``, without re-solving.

    For ``SUM`` and ``SUM_SQUARED`` (and the paper's transform) the certificate is the duals, in
    O(N·M): each drone has at most one slot and each slot at most one drone, ``min(N, M)`` pairs
    are matched, none of them forbidden, and the LP bound on the optimality gap — the matched
    pairs' ``|C_ij - u_i - v_j|``, each row's ``max(0, -min_j (C_ij - u_i - v_j))`` over every
    allowed pair and, for rectangular problems, how far the unmatched side's labels are from 0 and
    that side's matched labels above 0, every difference computed exactly — is at most
    ``rtol · Σ max(1, |C_matched|)``: the matching's total is then within ``rtol`` of the minimum.
    The claimed ``assignment.cost`` must be the matched pairs' total.

    For ``BOTTLENECK`` it checks, in this order, that the claimed ``assignment.cost`` is the
    matching's own longest entry ``t``; that no complete matching uses only entries below ``t``
    (one Hopcroft–Karp maximum matching on the pairs ``C_ij < t - rtol · max(1, t)``, which proves
    ``t`` is the least achievable longest move; for ``t = 0`` no entry qualifies); and, with the
    duals, that the total is minimal among matchings whose entries are all ``<= t`` (to rounding;
    the tie-break).

    What can never pass (see the module): non-finite duals or claimed cost, a claimed cost that
    is not the matching's, a forbidden pair matched, duals whose violations (computed exactly, so
    a dual shift counts for the rounding it causes) add up to more than ``rtol`` of the total.

    Parameters
    ----------
    cost : (N, M) array_like
        ``cost_matrix(positions, slots, assignment.objective)``, with ``+inf`` for forbidden
        pairs. For ``transform="paper"`` the paper's weights are derived from it.
    assignment : Assignment
        A result of :func:`assign` made without ``slot_priority``.
    rtol : float
        The optimality gap allowed, relative to the matched costs: ``rtol · Σ max(1, |C_matched|)``.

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
    u, v, slot_of = _duals(assignment) + (assignment.slot_of,)
    allowed = np.isfinite(cost)  # +inf: a forbidden pair
    objective_costs = cost[assigned, slots_used]  # the claimed cost's units (distances for the paper's transform)
    if assignment.transform is Transform.PAPER:
        cost = np.where(allowed, -paper_weights(cost), np.inf)
    if not np.isfinite(objective_costs).all() or not _claimed_cost_holds(objective_costs, assignment, rtol):
        return False  # a forbidden pair matched, or a cost that is not the matching's
    if assignment.objective is Objective.BOTTLENECK:
        longest = float(objective_costs.max()) if assigned.size else 0.0
        if has_matching_below(cost, longest - rtol * max(1.0, longest)):
            return False
        cost = np.where(cost <= _tie_limit(longest), cost, np.inf)
    reduced = reduced_costs(cost, u[:, None], v[None, :])
    least = reduced.min(axis=1) if m else np.zeros(n)
    gap = _gap_bound(least, reduced[assigned, slots_used], u, v, slot_of, slots_used)
    return gap <= _allowed_gap(cost[assigned, slots_used], rtol)


def _require_duals(assignment):
    if assignment.drone_duals is None or assignment.slot_duals is None:
        raise ValueError("assignment: has no duals (made with slot_priority), cannot be certified")


def _duals(assignment):
    """The duals as float64 arrays (a list is taken as given)."""
    return np.asarray(assignment.drone_duals, float), np.asarray(assignment.slot_duals, float)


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
    u, v = _duals(assignment)
    return bool(np.isfinite(u).all() and np.isfinite(v).all() and np.isfinite(assignment.cost))


def _claimed_cost_holds(matched_costs, assignment, rtol) -> bool:
    """``assignment.cost`` is the matched pairs' longest (``BOTTLENECK``) or total, within ``rtol``
    of its own size (at least 1)."""
    if assignment.objective is Objective.BOTTLENECK:
        longest = float(matched_costs.max(initial=0.0))
        return abs(longest - assignment.cost) <= rtol * max(1.0, abs(longest))
    total = float(matched_costs.sum())
    return abs(total - assignment.cost) <= rtol * max(1.0, float(np.abs(matched_costs).sum()))


def _tie_limit(longest: float) -> float:
    """The bottleneck tie-break's pairs: up to the matching's own longest move, plus its rounding
    (the solvers keep every pair within their threshold; ``rtol`` more would admit matchings that
    are longer than the optimum and cheaper, which the solver rightly did not consider)."""
    return longest + 16 * np.finfo(np.float64).eps * max(1.0, abs(longest))


def _gap_bound(least, matched_reduced, u, v, slot_of, slots_used) -> float:
    """An upper bound of ``cost(ours) - cost(σ)`` over every complete matching ``σ`` (LP duality):
    the matched pairs' slack, each row's worst violation, and the rectangular sign shortfall
    (N < M: unmatched slots' labels must be 0 and matched ones <= 0; N > M: the same for drones)."""
    n, m = u.size, v.size
    gap = float(np.abs(matched_reduced).sum()) + float(np.maximum(0.0, -least).sum())
    if n < m:
        empty = np.ones(m, dtype=bool)
        empty[slots_used] = False
        gap += float(np.abs(v[empty]).sum()) + float(np.maximum(0.0, v[~empty]).sum())
    elif n > m:
        spare = np.asarray(slot_of) < 0
        gap += float(np.abs(u[spare]).sum()) + float(np.maximum(0.0, u[~spare]).sum())
    return gap


def _allowed_gap(matched_costs, rtol) -> float:
    """``rtol · Σ max(1, |C|)`` over the matched pairs: ``rtol`` of the total, at least ``rtol`` per pair."""
    return rtol * float(np.maximum(1.0, np.abs(matched_costs)).sum())


def _matched_pairs(assignment, n, m):
    """(drones, their slots) of a valid matching of ``min(n, m)`` pairs, or None (shape, range, repeats)."""
    slot_of = np.asarray(assignment.slot_of)
    u, v = np.asarray(assignment.drone_duals), np.asarray(assignment.slot_duals)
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


def _shorter_matching_exists(positions, slots, assignment, threshold):
    """True if ``min(N, M)`` pairs all shorter than ``threshold`` (m) can be matched."""
    if positions.shape[0] <= slots.shape[0]:
        return saturates_within(positions, slots, threshold, assignment.slot_of, strict=True)[0]
    return saturates_within(slots, positions, threshold, assignment.drone_of_slot(slots.shape[0]), strict=True)[0]


def verify_points(positions, slots, assignment: Assignment, *, rtol: float = 1e-9) -> bool:
    """:func:`verify` over *all* pairs without the N×M matrix: O(N·M) time, O(N + M) memory.

    For every objective (dense or sparse, square or not) it checks the same conditions as
    :func:`verify` — a valid matching, the claimed cost, the gap bound with each row's least
    reduced cost over every slot (a compiled loop over all slots per drone, computing ``C_ij`` from
    the coordinates). For ``bottleneck`` also: the claimed cost is the matching's longest move
    ``t``, no row-saturating matching uses only pairs shorter than ``t - rtol · max(1, t)``
    (Hopcroft–Karp over the implicit graph of those pairs, O(N·M) time per phase, O(N + M) memory;
    for ``t = 0`` no pair is shorter), and the duals are checked on the pairs within ``t`` (to
    rounding) only. The paper's transform builds the matrix and calls :func:`verify`.

    Non-finite duals or claimed cost are a rejection (False); reduced costs are computed exactly
    (see :func:`verify`).

    Parameters
    ----------
    positions : (N, 3) array_like — m;  slots : (M, 3) array_like — m
    assignment : Assignment
    rtol : float
        The optimality gap allowed, ``rtol · Σ max(1, C_matched)`` (m or m²), relative to the
        costs, never to the duals (whose common shift is free).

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
    u, v = _duals(assignment)
    squared = assignment.objective is Objective.SUM_SQUARED
    origin = slots.mean(axis=0)  # a common translation changes no cost and keeps the numbers small
    local_p, local_s = positions - origin, slots - origin
    moves = positions[assigned] - slots[slots_used]
    matched_costs = np.einsum("ij,ij->i", moves, moves)
    matched_costs = matched_costs if squared else np.sqrt(matched_costs)
    if not _claimed_cost_holds(matched_costs, assignment, rtol):
        return False
    longest = np.inf
    if assignment.objective is Objective.BOTTLENECK:
        longest = float(matched_costs.max(initial=0.0))
        if _shorter_matching_exists(local_p, local_s, assignment, longest - rtol * max(1.0, longest)):
            return False
        longest = _tie_limit(longest)
    least = row_least_reduced(local_p, local_s, u, v, squared, longest)
    matched_reduced = reduced_costs(matched_costs, u[assigned], v[slots_used])
    gap = _gap_bound(least, matched_reduced, u, v, assignment.slot_of, slots_used)
    return gap <= _allowed_gap(matched_costs, rtol)
