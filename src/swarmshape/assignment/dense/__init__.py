"""The dense path: assignment on the full N×M cost matrix (below ``SPARSE_MIN_DRONES``, forbidden pairs,
the paper's transform, bottleneck with slot priorities).

Modules
-------
:mod:`.km`
    Kuhn–Munkres on a dense matrix: Jonker–Volgenant start, shortest augmenting paths, warm starts.
:mod:`.augment`
    The steps of Kuhn–Munkres that do not depend on the cost layout (shared with the sparse solver).
:mod:`.lsa`
    ``linear_sum_assignment`` with scipy's semantics; :func:`solve_oriented` for either orientation.
:mod:`.bottleneck`
    Hopcroft–Karp (on a boolean matrix or on the implicit graph of point pairs within a distance)
    and the bottleneck threshold search.

What other modules may import
-----------------------------
solve_cold, solve_warm, InfeasibleError
    The dense solver, from scratch or from a previous matching and labels (``n <= m``).
augment_path, reduction_step
    The augment-along-the-path kernel and the row-reduction step, shared with the sparse solver
    (:mod:`.augment`).
solve_oriented, linear_sum_assignment, as_cost_matrix
    Matrices of either orientation; the scipy-compatible entry and its input validation.
bottleneck_threshold, has_matching_below, hopcroft_karp
    The bottleneck search, its certificate, and the matching kernel both use.
"""

from swarmshape.assignment.dense.augment import augment_path, reduction_step
from swarmshape.assignment.dense.bottleneck import bottleneck_threshold, has_matching_below, hopcroft_karp
from swarmshape.assignment.dense.km import InfeasibleError, solve_cold, solve_warm
from swarmshape.assignment.dense.lsa import as_cost_matrix, linear_sum_assignment, solve_oriented

__all__ = [
    "InfeasibleError",
    "as_cost_matrix",
    "augment_path",
    "bottleneck_threshold",
    "has_matching_below",
    "hopcroft_karp",
    "linear_sum_assignment",
    "reduction_step",
    "solve_cold",
    "solve_oriented",
    "solve_warm",
]
