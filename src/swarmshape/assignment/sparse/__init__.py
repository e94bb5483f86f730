"""The sparse path: exact assignment at show scale, without the N×M matrix, certified over all pairs.

From ``SPARSE_MIN_DRONES`` drones or slots (no forbidden pairs, no paper transform) ``assign``
solves on a candidate graph that a certificate over all pairs grows until it proves the matching
optimal. One loop, :func:`.scale.grow_and_certify`, serves the square problem and the
rectangular one (extended by dummy rows).

Modules
-------
:mod:`.scale`
    The grow-and-certify loop and the square problem (``sum``, ``sum_squared``).
:mod:`.rectangular`
    N != M and slot priorities: the same loop with dummy rows for the empty columns.
:mod:`.bottleneck`
    The bottleneck objective: bisection with an implicit Hopcroft–Karp, then a ``sum`` tie-break.
:mod:`.bottleneck_warm`
    The bottleneck kept warm: the previous matching's longest move bounds the search, which runs
    on the explicit graph of the pairs shorter than it.
:mod:`.candidates`, :mod:`.coarse`
    The candidate graph's pairs (sorted keys); the coarse start from every third point.
:mod:`.km`
    Kuhn–Munkres on a sparse graph (CSR, a heap per search).
:mod:`.violations`, :mod:`.keeping`
    Which pairs violate the duals, over all pairs (4-D queries, bounds, compiled scans); the
    nearest-slot query of formation keeping.

What other modules may import
-----------------------------
solve_geometric, solve_rectangular, extended_state, keeping_nearest
    The square and rectangular solvers, the warm state of a rectangular result, and whether a
    square warm start keeps a formation (each drone's nearest slots, for ``solve_geometric``).
pair_lengths
    ``|a_i - b_j|`` of given pairs (m), compiled, without gathering the points.
solve_bottleneck_points, saturates_within, solve_bottleneck_warm
    The bottleneck solver, its matrix-free "matching within a distance" test, its warm start.
all_pairs_violations
    The exact all-pairs dual check (``verify_points``).
sparse_solve
    The sparse Kuhn–Munkres on given edges.
"""

from swarmshape.assignment.sparse.bottleneck import saturates_within, solve_bottleneck_points
from swarmshape.assignment.sparse.bottleneck_warm import solve_bottleneck_warm
from swarmshape.assignment.sparse.candidates import extended_state, pair_lengths
from swarmshape.assignment.sparse.km import sparse_solve
from swarmshape.assignment.sparse.rectangular import solve_rectangular
from swarmshape.assignment.sparse.scale import keeping_nearest, solve_geometric
from swarmshape.assignment.sparse.violations import all_pairs_violations

__all__ = [
    "all_pairs_violations",
    "extended_state",
    "keeping_nearest",
    "pair_lengths",
    "saturates_within",
    "solve_bottleneck_points",
    "solve_bottleneck_warm",
    "solve_geometric",
    "solve_rectangular",
    "sparse_solve",
]
