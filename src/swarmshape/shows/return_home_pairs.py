"""Close pairs of smart-return-to-home paths and their close pieces, for the planner.

The geometry behind :func:`swarmshape.shows.return_home.plan_smart_rth`. A drone's path is a
polyline of at most two straight *segments* (source to neck, neck to home), each cut into
*pieces* (knot to knot) by its rest-to-rest profile; only pieces of two paths closer than the
distance can bring their drones that close. ``ρ`` below is the distance plus a rounding slack
(``1e-9`` of the coordinates' size): every test before the exact one keeps what is within ``ρ``.

:func:`close_path_pairs` runs the steps, each in its own module: the segments of the paths
(:mod:`~swarmshape.shows.return_home_geometry`), the drone pairs with close segments from a grid
(:mod:`~swarmshape.shows.return_home_grid`), their close pieces and hover points
(:mod:`~swarmshape.shows.return_home_pieces`). The rules and the exact continuous check of the
pairs are in :mod:`~swarmshape.shows.return_home_check`, the threaded blocks the kernels run in
in :mod:`~swarmshape.shows.blocks`; this module names them all again, as before.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmshape.shows.blocks import in_blocks
from swarmshape.shows.return_home_check import knot_of, pair_rules, piece_clearances, timeline_clearance
from swarmshape.shows.return_home_geometry import MOST_SEGMENTS, SEGMENT_PAIRS, path_segments, within
from swarmshape.shows.return_home_grid import CELL_FACTOR, close_drone_pairs
from swarmshape.shows.return_home_pieces import close_piece_triples

__all__ = ["close_path_pairs", "close_drone_pairs", "close_piece_triples", "pair_rules", "piece_clearances",
           "timeline_clearance", "path_segments", "knot_of", "in_blocks", "within", "CELL_FACTOR"]


def close_path_pairs(times, positions, offsets, vertex_knots, vertex_offsets, limit, max_piece_pairs):
    """The drone pairs ``(i < j)`` with pieces closer than ``limit`` (sorted), and per pair, CSR, the
    codes of their close pieces and hover points: ``(first, second, pp_offsets, pp_a, pp_b)``.
    More than ``max_piece_pairs`` close piece pairs: ``ValueError`` (memory)."""
    n = offsets.shape[0] - 1
    seg_k0, seg_k1, seg_owner, drone_segs = path_segments(offsets, vertex_knots, vertex_offsets)
    if np.diff(drone_segs).max() > MOST_SEGMENTS or n * SEGMENT_PAIRS >= 2 ** 31:
        raise ValueError(f"plan-smart-rth: at most {MOST_SEGMENTS} segments a path and {2 ** 31 // SEGMENT_PAIRS:,} "
                         "drones are planned")
    slack = 1e-9 * (1.0 + limit + float(np.abs(positions).max()))  # rounding of knots off their segment
    first, second, mask = close_drone_pairs(positions, seg_k0, seg_k1, seg_owner, drone_segs, limit, slack)
    if first.size > max_piece_pairs:
        _too_many(n, first.size, limit, max_piece_pairs)
    pieces, pp_offsets, pp_a, pp_b = close_piece_triples(first, second, mask, positions, offsets, seg_k0, seg_k1,
                                                         drone_segs, limit, slack)
    if pieces.sum(dtype=np.int64) > max_piece_pairs:
        _too_many(n, int(pieces.sum(dtype=np.int64)), limit, max_piece_pairs)
    m = _drop_empty(first, second, pieces, pp_offsets)  # segments within the slack, no pieces within the distance
    return first[:m], second[:m], pp_offsets[:m + 1], pp_a, pp_b


@njit(cache=True)
def _drop_empty(first, second, pieces, pp_offsets):
    """Remove, in place, the pairs without a close piece pair (they hold no codes); the new count."""
    m = 0
    for k in range(first.shape[0]):
        if pieces[k] > 0:
            first[m], second[m], pp_offsets[m + 1] = first[k], second[k], pp_offsets[k + 1]
            m += 1
    return m


def _too_many(n, count, limit, most):
    raise ValueError(f"plan-smart-rth: the {n:,} paths pass too close together to plan ({count:,} pairs of path "
                     f"pieces within {limit:g} m, at most {most:,})")
