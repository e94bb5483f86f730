"""The coarse start of the sparse solvers: the same problem on every third point gives the labels.

From ``MULTISCALE_MIN`` rows on, :mod:`.scale` and :mod:`.rectangular` start their fine solve
from the labels and candidate edges of an exact solve of a subsample (recursively: the subsample
is itself solved by the same solvers, with its own coarse start once it is large enough).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from swarmshape.assignment.costs import Objective

__all__ = ["COARSE_FACTOR", "MULTISCALE_MIN", "coarse_start"]

MULTISCALE_MIN = 2000  # from this size on, a coarse solve on every COARSE_FACTOR-th point gives the start
COARSE_FACTOR = 3  # measured: 3 gives the 16,000-drone show transition in about half the time of 8
#: An oblique direction: the order along it spreads every COARSE_FACTOR-th point over the whole set
SUBSAMPLE_DIRECTION = np.array([0.5377, 0.8012, 0.2623])


def _objective_costs(objective, a, b):
    """``|a_i - b_i|`` (m), or its square (m²) for ``sum_squared``, row by row."""
    gap = a - b
    squared = np.einsum("ij,ij->i", gap, gap)
    return squared if objective is Objective.SUM_SQUARED else np.sqrt(squared)


def coarse_start(positions, slots, objective, k, solve):
    """Initial slot labels and candidate edges from the same problem on a subsample.

    Every ``COARSE_FACTOR``-th drone and slot (in their order along ``SUBSAMPLE_DIRECTION``, so
    the subsample is spread out) are matched exactly first, by ``solve(drones, slots)`` (any solver
    returning ``col_of_row, drone labels, ...``). A fine slot ``j`` then starts with the label it
    would have if the coarse drone ``i*`` matched to its nearest coarse slot took it:
    ``V_j = C(i*, j) - U_i*`` (the coarse potential's tangent, exact at the coarse slots), or 0 when
    that coarse slot stays empty (rectangular problems); and each fine drone gets the ``k`` fine
    slots nearest the coarse partner of its nearest coarse drone as candidates. With labels that
    already price the regions of the formation, the shortest paths of the fine solve stay short.

    Parameters
    ----------
    positions : (n, 3) float64 — m; slots : (m, 3) float64 — m
    objective : Objective.SUM or Objective.SUM_SQUARED
    k : int — candidate slots per drone
    solve : callable — ``solve(drones, slots)`` for the subsample

    Returns
    -------
    labels : (m,) — ``V``, labels of the objective's own matrix (m or m²)
    rows, cols : (n·k,) int64 — the candidate edges
    """
    n, m = positions.shape[0], slots.shape[0]
    count_p, count_s = n // COARSE_FACTOR, m // COARSE_FACTOR
    sub_p = np.argsort(positions @ SUBSAMPLE_DIRECTION, kind="stable")[::COARSE_FACTOR][:count_p]
    sub_s = np.argsort(slots @ SUBSAMPLE_DIRECTION, kind="stable")[::COARSE_FACTOR][:count_s]
    col_c, u_c = solve(positions[sub_p], slots[sub_s])[:2]
    drone_of_coarse_slot = np.full(count_s, -1, dtype=np.int64)
    drone_of_coarse_slot[col_c] = np.arange(count_p)
    _, nearest_coarse_slot = cKDTree(slots[sub_s]).query(slots, workers=-1)
    owner = drone_of_coarse_slot[nearest_coarse_slot]
    owned = owner >= 0
    labels = np.zeros(m)
    labels[owned] = _objective_costs(objective, positions[sub_p[owner[owned]]], slots[owned]) - u_c[owner[owned]]
    _, nearest_coarse_drone = cKDTree(positions[sub_p]).query(positions, workers=-1)
    anchor = sub_s[col_c[nearest_coarse_drone]]
    _, around = cKDTree(slots).query(slots[anchor], k=min(k, m), workers=-1)
    around = around.reshape(n, -1)
    return labels, np.repeat(np.arange(n), around.shape[1]), around.reshape(-1)
