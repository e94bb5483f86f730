"""Reduced costs ``C_ij - u_i - v_j`` computed without cancellation, relative to each pair's cost.

The certificates (:mod:`swarmshape.assignment.certify`) accept a pair when
``C_ij - u_i - v_j >= -(rtol · max(1, |C_ij|) + a_ij)``: the tolerance of a pair is its own
cost's, so a far-away drone whose costs are a million times the others' cannot widen the others'
tolerance (one global ``rtol · max C`` let a random permutation hundreds of times worse pass).
The difference is computed with error-free transformations (Knuth's two-sum): it is the exact
difference of the three float64 numbers given, up to one rounding of the result, so no duals can
pass by rounding, however large.

``a_ij = DUAL_ULPS · eps · (|u_i| + |v_j|)`` is the rounding that float64 duals of that size
carry (a far drone makes the solver's duals ~1e7 for pairs costing 0.1 m², whose own tolerance
is then below the duals' last digit). The certificates require the allowances' total,
``2 · (Σ a_u + Σ a_v)``, to stay below ``rtol`` of the matching's cost, so duals made large for
nothing (a common shift ``u + c``, ``v - c`` by 1e13) cannot buy slack: they are rejected.
What a passing certificate proves, for any other complete matching ``σ`` of a square problem:
``cost(ours) - cost(σ) <= rtol · (Σ_ours max(1, C) + Σ_σ max(1, C) + max(1, cost(ours)))``,
a bound relative to the costs alone.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["DUAL_ULPS", "dual_allowances", "pair_cost", "relative_slack", "worst_points_slack"]

#: Machine epsilons of a label's size allowed for its rounding (measured: the solvers' duals are within 1)
DUAL_ULPS = 16
_ROUNDING = 4 * np.finfo(np.float64).eps  # bound on the plain evaluation's error, per unit of |c| + |u| + |v|


def dual_allowances(u, v):
    """Per-drone and per-slot rounding allowances ``DUAL_ULPS · eps · |u_i|`` and ``DUAL_ULPS · eps · |v_j|``."""
    unit = DUAL_ULPS * np.finfo(np.float64).eps
    return unit * np.abs(np.asarray(u, float)), unit * np.abs(np.asarray(v, float))


def relative_slack(cost, u, v, allowance=0.0, matched=False):
    """``(C_ij - u_i - v_j + a_ij) / max(1, |C_ij|)`` elementwise, the difference computed
    exactly (two-sum); with ``matched``, ``(|C_ij - u_i - v_j| - a_ij) / max(1, |C_ij|)``.
    ``+inf`` (``-inf`` with ``matched``) where ``cost`` is ``+inf``.

    ``cost`` : array; ``u``, ``v`` and the allowance ``a`` broadcast against it (``u[:, None]``, ``v[None, :]``).
    """
    cost, u, v, allowance = np.broadcast_arrays(np.asarray(cost, float), np.asarray(u, float), np.asarray(v, float),
                                                np.asarray(allowance, float))
    allowed = np.isfinite(cost)
    c = np.where(allowed, cost, 0.0)
    first, first_error = _two_sum(c, -u)
    second, second_error = _two_sum(first, -v)
    slack = second + (first_error + second_error)
    slack = np.abs(slack) - allowance if matched else slack + allowance
    return np.where(allowed, slack / np.maximum(1.0, np.abs(c)), -np.inf if matched else np.inf)


def _two_sum(a, b):
    """``(s, e)`` with ``s = fl(a + b)`` and ``a + b = s + e`` exactly (Knuth)."""
    s = a + b
    b_part = s - a
    a_part = s - b_part
    return s, (a - a_part) + (b - b_part)


@njit(cache=True, inline="always")
def pair_cost(positions, i, slots, j, squared):
    """``|p_i - s_j|`` (m), or its square (m²) when ``squared``."""
    dx = positions[i, 0] - slots[j, 0]
    dy = positions[i, 1] - slots[j, 1]
    dz = positions[i, 2] - slots[j, 2]
    c = dx * dx + dy * dy + dz * dz
    return c if squared else np.sqrt(c)


@njit(cache=True, inline="always")
def _slack_one(c, u, v, allowance):
    s = c - u
    b_part = s - c
    first_error = (c - (s - b_part)) + (-u - b_part)
    t = s - v
    b_part = t - s
    second_error = (s - (t - b_part)) + (-v - b_part)
    return (t + (first_error + second_error) + allowance) / max(1.0, abs(c))


@njit(cache=True, parallel=True)
def _worst_points_kernel(positions, slots, u, v, drone_allowance, slot_allowance, squared, longest):
    count = positions.shape[0]
    worst = np.empty(count)
    for i in prange(count):
        smallest = np.inf
        for j in range(slots.shape[0]):
            c = pair_cost(positions, i, slots, j, squared)
            if c > longest:  # never for squared costs (longest is inf)
                continue
            allowance = drone_allowance[i] + slot_allowance[j]
            plain = c - u[i] - v[j] + allowance  # within 4 eps (|c| + |u| + |v|) of the exact value
            if plain - _ROUNDING * (abs(c) + abs(u[i]) + abs(v[j])) >= smallest * max(1.0, abs(c)):
                continue  # cannot be the row's least: skip the exact evaluation
            slack = _slack_one(c, u[i], v[j], allowance)
            if slack < smallest:
                smallest = slack
        worst[i] = smallest
    return worst


def worst_points_slack(positions, slots, u, v, allowances, squared: bool, longest: float = np.inf):
    """Each drone's smallest :func:`relative_slack` over *every* slot (``allowances`` as
    :func:`dual_allowances` returns them), costs from the coordinates
    (``|p_i - s_j|`` m, or its square m²): O(N·M) time in a compiled parallel loop, O(N) memory.
    With ``longest`` (distance costs only, m) longer pairs are not allowed and skipped."""
    return _worst_points_kernel(np.ascontiguousarray(positions, dtype=float), np.ascontiguousarray(slots, dtype=float),
                                np.asarray(u, float), np.asarray(v, float), np.asarray(allowances[0], float),
                                np.asarray(allowances[1], float), bool(squared), float(longest))
