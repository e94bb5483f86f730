"""Cost matrices between drones and formation slots, and the objectives they encode.

The paper (Step 2) weighs the edge between follower ``i`` at ``p_i`` and slot ``j`` at ``p'_j``
by the Euclidean distance ``w_ij = ||p'_j - p_i||``. We also offer its square, whose minimum-sum
matching is the CAPT assignment (Turpin, Michael & Kumar): under synchronised straight-line motion
its paths never cross.
"""

from __future__ import annotations

import enum

import numpy as np
from numba import njit, prange

__all__ = ["Objective", "Transform", "cost_matrix", "centred_terms", "paper_weights", "PAPER_EPSILON_M"]

#: The ``epsilon`` of the paper's reciprocal transform ``1 / (w + epsilon)``, in metres.
PAPER_EPSILON_M = 1e-6


class _ConfigChoice(enum.Enum):
    """An enum read from configuration: :meth:`parse` maps a member or its value (any case) to it."""

    @classmethod
    def parse(cls, value):
        """The member for ``value`` (a member, or its value as a string in any case).

        Raises ``ValueError`` naming the setting (the class name in lower case) and the values it takes.
        """
        if isinstance(value, cls):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            names = ", ".join(repr(member.value) for member in cls)
            raise ValueError(f"{cls.__name__.lower()}: unknown value {value!r}; expected one of {names}") from None


class Objective(_ConfigChoice):
    """What a slot assignment minimises (``Objective.parse("sum_squared")`` reads a config string)."""

    #: Total distance ``sum_i ||p'_pi(i) - p_i||`` (m): the paper's objective.
    SUM = "sum"
    #: Total squared distance ``sum_i ||p'_pi(i) - p_i||^2`` (m^2): CAPT, non-crossing paths.
    SUM_SQUARED = "sum_squared"
    #: Longest single distance ``max_i ||p'_pi(i) - p_i||`` (m), i.e. the reconfiguration
    #: makespan at equal speeds; ties broken by the smallest total distance.
    BOTTLENECK = "bottleneck"



class Transform(_ConfigChoice):
    """How the minimum-cost problem is handed to the matching solver (``Transform.parse("paper")``)."""

    #: Minimise the cost directly (equivalent to maximising ``C - w``): exact.
    EXACT = "exact"
    #: The paper's Step 3: maximise ``sum 1 / (w + epsilon)``. *Not* equivalent to minimising
    #: ``sum w``: it favours making a few distances tiny over keeping the total small. Kept only
    #: to reproduce the paper and measure its excess (``benchmarks/bench_paper_transform.py``).
    PAPER = "paper"


def distance_matrix(positions: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """Euclidean distances ``w_ij = ||slots_j - positions_i||``.

    Parameters
    ----------
    positions : (N, 3) ndarray — m, world frame
    slots : (M, 3) ndarray — m, world frame

    Returns
    -------
    (N, M) float64 ndarray — m
    """
    return _pair_distances(np.ascontiguousarray(positions, dtype=np.float64),
                           np.ascontiguousarray(slots, dtype=np.float64), True)


def squared_distance_matrix(positions: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """Squared distances ``||slots_j - positions_i||^2`` (m^2), shape ``(N, M)``.

    Computed by explicit differences (not the ``|a|^2 - 2ab + |b|^2`` expansion), so coincident
    points give exactly 0 and nearby points keep their precision; compiled, rows on the worker
    threads, with no (N, M, 3) temporary.
    """
    return _pair_distances(np.ascontiguousarray(positions, dtype=np.float64),
                           np.ascontiguousarray(slots, dtype=np.float64), False)


#: From this many pairs the matrices are filled on the worker threads (below it waking them costs more)
PARALLEL_MIN_PAIRS = 1 << 18


def _pair_distances(positions, slots, root):
    """``|s_j - p_i|²``, or with ``root`` its square root (the same bits as ``np.sqrt`` of it), in
    one pass: no second (N, M) array (2,000 × 2,000: 20.5 ms as squares then ``np.sqrt``, 3.6 ms)."""
    out = np.empty((positions.shape[0], slots.shape[0]))
    fill = _fill_parallel if out.size >= PARALLEL_MIN_PAIRS else _fill_serial
    fill(positions, slots, root, out)
    return out


@njit(cache=True, inline="always")
def _fill_row(positions, slots, root, out, i):
    px, py, pz = positions[i, 0], positions[i, 1], positions[i, 2]
    row = out[i]
    if root:
        for j in range(slots.shape[0]):
            dx, dy, dz = slots[j, 0] - px, slots[j, 1] - py, slots[j, 2] - pz
            row[j] = np.sqrt(dx * dx + dy * dy + dz * dz)
    else:
        for j in range(slots.shape[0]):
            dx, dy, dz = slots[j, 0] - px, slots[j, 1] - py, slots[j, 2] - pz
            row[j] = dx * dx + dy * dy + dz * dz


@njit(cache=True, parallel=True)
def _fill_parallel(positions, slots, root, out):
    for i in prange(positions.shape[0]):
        _fill_row(positions, slots, root, out, i)


@njit(cache=True)
def _fill_serial(positions, slots, root, out):
    for i in range(positions.shape[0]):
        _fill_row(positions, slots, root, out, i)


def cost_matrix(positions: np.ndarray, slots: np.ndarray, objective: Objective | str = Objective.SUM) -> np.ndarray:
    """The ``(N, M)`` cost matrix whose minimum-sum matching the objective asks for.

    ``SUM`` and ``BOTTLENECK`` give distances (m); ``SUM_SQUARED`` gives squared distances (m^2).
    Inputs are trusted (validated by :func:`swarmshape.assignment.assign`).
    """
    objective = Objective.parse(objective)
    positions = np.asarray(positions, dtype=np.float64)
    slots = np.asarray(slots, dtype=np.float64)
    if objective is Objective.SUM_SQUARED:
        return squared_distance_matrix(positions, slots)
    return distance_matrix(positions, slots)


def paper_weights(distances: np.ndarray, epsilon: float = PAPER_EPSILON_M) -> np.ndarray:
    """The paper's Step 3 weights ``w'_ij = 1 / (w_ij + epsilon)``, to be *maximised*."""
    with np.errstate(divide="ignore"):
        return 1.0 / (distances + epsilon)


def centred_terms(positions: np.ndarray, slots: np.ndarray):
    """Squared distances split as ``|p_i - s_j|² = K_ij + r_i + q_j``, with ``K_ij = -2 p̃_i·s̃_j``.

    ``p̃, s̃`` are the drones and slots centred on their own means, ``D = p̄ - s̄``,
    ``r_i = |p̃_i|² + 2 D·p̃_i + |D|²`` and ``q_j = |s̃_j|² - 2 D·s̃_j`` (m²). When every row and every
    column is matched once (square problems), the row and column terms do not change which matching
    is optimal, and ``K`` does not change when the swarm or the formation translates: so square
    ``sum_squared`` problems are solved on ``K`` (formed by the dense path, edge by edge by the sparse
    one), and a warm start after the formation moved 20 m finds its old matching still tight; the
    objective's own duals are the solver's plus ``r`` and ``q``.

    Parameters
    ----------
    positions : (N, 3) float64 ndarray — m
    slots : (M, 3) float64 ndarray — m

    Returns
    -------
    p̃ : (N, 3), s̃ : (M, 3) — m; r : (N,), q : (M,) — m²
    """
    p_mean, s_mean = positions.mean(axis=0), slots.mean(axis=0)
    p_c, s_c, offset = positions - p_mean, slots - s_mean, p_mean - s_mean
    row = np.einsum("ij,ij->i", p_c, p_c) + 2.0 * p_c @ offset + offset @ offset
    col = np.einsum("ij,ij->i", s_c, s_c) - 2.0 * s_c @ offset
    return p_c, s_c, row, col
