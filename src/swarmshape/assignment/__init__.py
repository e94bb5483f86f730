"""The matching engine: followers to formation slots at minimum cost (the paper's core).

Public API
----------
linear_sum_assignment
    Drop-in for ``scipy.optimize.linear_sum_assignment``, solved by our Kuhn–Munkres.
assign
    Drones ``(N, 3)`` to slots ``(M, 3)`` with an :class:`Objective`, optional forbidden pairs,
    slot priorities and warm starts; returns an :class:`Assignment` with dual potentials.
verify
    Certifies an :class:`Assignment`'s optimality from its duals in O(N·M).
verify_points
    The same certificate over all pairs from the coordinates, without the N×M matrix.

From ``SPARSE_MIN_DRONES`` drones or slots on, problems are solved on a sparse candidate graph
and certified over all pairs, so 16,000 drones need no 16,000 × 16,000 matrix: square ``sum`` /
``sum_squared`` (:mod:`.sparse.scale`), rectangular ones and slot priorities
(:mod:`.sparse.rectangular`), ``bottleneck`` (:mod:`.sparse.bottleneck`); warm formation keeping,
every objective, uses :mod:`.sparse.keeping` (and :mod:`.sparse.bottleneck_warm`), and a
matching without duals starts a solve through :mod:`.start`. Forbidden pairs and the paper's
transform use the dense matrix (:mod:`.dense`).
cost_matrix
    The cost matrix an objective minimises.
validate_points
    A finite ``(K, 3)`` float64 array from any array_like, or a one-line ``ValueError``.
SolverLimitError
    What an iterative solver stage raises past its bound (a ``RuntimeError``, never a result).
"""

from swarmshape.assignment.api import SPARSE_MIN_DRONES, Assignment, assign, validate_points
from swarmshape.assignment.certify import verify, verify_points
from swarmshape.assignment.costs import PAPER_EPSILON_M, Objective, Transform, cost_matrix
from swarmshape.assignment.dense import linear_sum_assignment
from swarmshape.assignment.limits import SolverLimitError

__all__ = [
    "Assignment",
    "Objective",
    "PAPER_EPSILON_M",
    "SPARSE_MIN_DRONES",
    "SolverLimitError",
    "Transform",
    "assign",
    "cost_matrix",
    "linear_sum_assignment",
    "validate_points",
    "verify",
    "verify_points",
]
