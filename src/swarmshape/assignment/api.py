"""``assign(positions, slots)``: drones to formation slots, with objectives, warm starts, certificates."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from swarmshape.assignment.costs import Objective, Transform, centred_terms, cost_matrix, paper_weights
from swarmshape.assignment.dense import InfeasibleError, bottleneck_threshold, solve_cold, solve_oriented
from swarmshape.assignment.start import matching_start
from swarmshape.assignment.sparse import (extended_state, keeping_nearest, pair_lengths, solve_bottleneck_points,
                                         solve_bottleneck_warm, solve_geometric, solve_rectangular)

__all__ = ["Assignment", "assign", "validate_points", "SPARSE_MIN_DRONES"]

#: From this many drones or slots on (all three objectives, square or rectangular, slot
#: priorities except with ``bottleneck``; not with forbidden pairs or the paper's transform)
#: ``assign`` solves on a sparse candidate graph with an all-pairs certificate instead of the
#: dense matrix: measured crossover, see ``benchmarks/bench_scale.py``.
SPARSE_MIN_DRONES = 1000
#: Warm starts of the ``sum`` objective stay dense up to this size unless they keep a formation
#: (square, almost every drone on its nearest slot: :func:`.sparse.keeping_nearest`, 0.3 ms against
#: 8 ms dense at 1,000 drones): far from their slots the sparse certificate needs more rounds, and
#: the dense warm start is faster below it (measured).
SPARSE_WARM_DISTANCE_MIN = 3000


@dataclass(frozen=True, eq=False)
class Assignment:
    """The result of :func:`assign`.

    Attributes
    ----------
    slot_of : (N,) int64 ndarray
        Slot index of each drone, ``-1`` for a spare drone (only when N > M).
    cost : float
        The objective's value: total distance (m) for ``SUM`` (also with ``transform="paper"``),
        total squared distance (m^2) for ``SUM_SQUARED``, longest distance (m) for ``BOTTLENECK``.
    objective : Objective
    transform : Transform
    drone_duals : (N,) float64 ndarray or None
        Labels ``u`` of the drones (the paper's ``l(a_i)``) for the minimisation actually solved;
        ``None`` when ``slot_priority`` was used (the duals then belong to an extended problem).
    slot_duals : (M,) float64 ndarray or None
        Labels ``v`` of the slots (the paper's ``l(b_j)``).
    total_distance_m, max_distance_m : float
        Sum and maximum of the assigned drones' straight-line distances to their slots.
    n_reaugmented : int
        Rows the solver had to augment: all of them for a cold solve, only the pairs that stopped
        being tight for a warm start.
    n_slots : int
        The problem's number of slots ``M``, empty ones included (also when the duals are ``None``).
    method : str
        ``"dense"`` (the N×M matrix) or ``"sparse"`` (candidate graph + all-pairs certificate).
    """

    slot_of: np.ndarray
    cost: float
    objective: Objective
    transform: Transform
    drone_duals: np.ndarray | None
    slot_duals: np.ndarray | None
    total_distance_m: float
    max_distance_m: float
    n_reaugmented: int
    n_slots: int
    #: Slot labels of the matrix the solver actually saw (see :func:`.costs.centred_terms`), for warm starts.
    solver_slot_duals: np.ndarray | None = field(default=None, repr=False)
    method: str = "dense"

    @property
    def n_drones(self) -> int:
        return int(self.slot_of.size)

    def drone_of_slot(self, n_slots: int | None = None) -> np.ndarray:
        """(n_slots,) int64 ndarray: the drone in each slot, ``-1`` for an empty slot (default: all
        ``self.n_slots`` slots)."""
        drone = np.full(self.n_slots if n_slots is None else n_slots, -1, dtype=np.int64)
        assigned = self.slot_of >= 0
        drone[self.slot_of[assigned]] = np.nonzero(assigned)[0]
        return drone


#: Largest |coordinate| accepted (m, ~7 astronomical units): squared distances of such points stay
#: far below float64 overflow (coordinates of 1e200 m gave an infinite cost or a false "forbidden")
MAX_COORDINATE_M = 1e12


def validate_points(points, name: str, what: str) -> np.ndarray:
    """Return ``points`` as a finite ``(K, 3)`` float64 array within ``±MAX_COORDINATE_M`` or
    raise a one-line ``ValueError``."""
    array = np.asarray(points)
    if array.dtype.kind not in "biuf":
        raise ValueError(f"{name}: expected numbers, got dtype {array.dtype}")
    array = array.astype(np.float64, copy=False)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (K, 3), got {array.shape}")
    if array.shape[0] == 0:
        raise ValueError(f"{name}: is empty (0 {what}s)")
    finite = np.isfinite(array).all(axis=1)
    if not finite.all():
        k = int(np.argmin(finite))
        raise ValueError(f"{name}: {what} {k} has a non-finite coordinate {array[k].tolist()}")
    far = (np.abs(array) > MAX_COORDINATE_M).any(axis=1)
    if far.any():
        k = int(np.argmax(far))
        raise ValueError(f"{name}: {what} {k} has a coordinate beyond ±{MAX_COORDINATE_M:g} m {array[k].tolist()} "
                         "(squared distances would overflow or lose every digit)")
    return array


def _solver_cost(positions, slots, objective, transform, forbidden):
    """The matrix to minimise, the objective's matrix, distances (m), and dual shifts (or None)."""
    base = cost_matrix(positions, slots, objective)
    distances = base if objective is not Objective.SUM_SQUARED else np.sqrt(base)
    shifts = None
    if transform is Transform.PAPER:
        solver = -paper_weights(distances)
    elif objective is Objective.SUM_SQUARED and positions.shape[0] == slots.shape[0]:
        p_c, s_c, row, col = centred_terms(positions, slots)
        solver, shifts = -2.0 * (p_c @ s_c.T), (row, col)
    else:  # the solvers only read it: a copy only where forbidden pairs are written in
        solver = base.copy() if forbidden is not None else base
    if forbidden is not None:
        solver[forbidden] = np.inf
    return np.ascontiguousarray(solver), base, distances, shifts


def _priority_solve(cost, priority):
    """N < M with slot priorities: the N most important slots are filled first, exactly.

    Slots ranked strictly above the N-th highest priority must be filled; those tied with it may
    be; lower ones stay empty. Dummy drones that may take only the optional slots make this a
    square problem whose optimum is the lexicographic one.
    """
    n, m = cost.shape
    columns, optional = _priority_columns(priority, n)
    n_dummy = columns.size - n
    dummy_rows = np.where(optional[columns], 0.0, np.inf)[None, :].repeat(n_dummy, axis=0)
    extended = np.ascontiguousarray(np.vstack([cost[:, columns], dummy_rows]))
    match, _, _ = solve_cold(extended)
    return columns[match[:n]]


def assign(positions, slots, *, objective: Objective | str = Objective.SUM,
           transform: Transform | str = Transform.EXACT, forbidden=None, slot_priority=None,
           warm_start: Assignment | None = None, initial_matching=None) -> Assignment:
    """Match drones to formation slots at minimum cost (the paper's Steps 2–7).

    Parameters
    ----------
    positions : (N, 3) array_like — m, world frame
        Current drone positions ``p_i(t)``.
    slots : (M, 3) array_like — m, world frame
        Target slot positions ``p'_j``.
    objective : Objective or {"sum", "sum_squared", "bottleneck"}, default "sum"
        ``sum``: minimise ``sum_i ||p'_pi(i) - p_i||``. ``sum_squared``: minimise the sum of
        squares (CAPT). ``bottleneck``: minimise the longest distance, then the total among those
        optima (exact).
    transform : Transform or {"exact", "paper"}, default "exact"
        ``paper`` maximises ``sum 1/(w + 1e-6 m)`` as the paper's Step 3 does; only with
        ``objective="sum"``. It does not minimise total distance.
    forbidden : (N, M) bool array_like, optional
        True where drone ``i`` must not take slot ``j``.
    slot_priority : (M,) array_like of float, optional
        With fewer drones than slots, slots of higher priority are filled first.
    warm_start : Assignment, optional
        A previous result for the same N and M (typically the last control step): its duals and
        matching are reused and only pairs that are no longer tight are re-augmented. The result
        is exact. For ``bottleneck`` (square, from ``SPARSE_MIN_DRONES``) its matching bounds the
        new bottleneck and the search runs on the pairs shorter than that bound only
        (:mod:`.sparse.bottleneck_warm`; drones far from their slots are solved cold). Ignored for
        ``paper`` solves, for the dense ``bottleneck``, and for ``slot_priority`` solves below
        ``SPARSE_MIN_DRONES`` (above it, a sparse result with the same priorities is used).
    initial_matching : (N,) array_like of int, optional
        Instead of ``warm_start``: a matching decided elsewhere (slot of each drone, -1 for a
        spare drone), e.g. a planned transition's final slots, to start from with natural labels
        (:mod:`.start`). The result is exact whatever the matching; near the optimum (drones on
        their slots) it costs what a warm start costs. Ignored where a warm start is.

    Returns
    -------
    Assignment
        ``method`` says which path solved it: ``"dense"`` (the N×M matrix, below
        ``SPARSE_MIN_DRONES`` drones and slots, or with ``forbidden`` or ``transform="paper"``)
        or ``"sparse"`` (candidate graph and all-pairs certificate, every objective, square or
        rectangular, with or without priorities — except ``bottleneck`` with priorities).

    Raises
    ------
    ValueError
        A bad shape, a non-finite coordinate (naming the drone or slot), a bad option, an
        ``initial_matching`` that is not a matching (or given with ``warm_start``), or no
        assignment that respects ``forbidden``.

    Notes
    -----
    From 2^18 drone-slot pairs (512 × 512) the solve runs compiled loops on numba's worker
    threads. Calls from several Python threads at once need a thread-safe numba threading layer
    (``omp`` or ``tbb``, chosen by default where installed); under ``workqueue`` numba aborts the
    process on concurrent use (the sparse path's scans always ran there). The project's own
    parallel callers use processes: a sweep's own cluster one thread per worker process, the
    server's worker pool one process per request (start external ``dask worker`` processes with
    ``--nthreads 1`` where only ``workqueue`` is available).
    """
    positions = validate_points(positions, "positions", "drone")
    slots = validate_points(slots, "slots", "slot")
    objective = Objective.parse(objective)
    transform = Transform.parse(transform)
    n, m = positions.shape[0], slots.shape[0]
    if transform is Transform.PAPER and objective is not Objective.SUM:
        raise ValueError(f"transform: 'paper' applies to objective 'sum' only, not {objective.value!r}")
    if forbidden is not None:
        forbidden = np.asarray(forbidden)
        if forbidden.shape != (n, m) or forbidden.dtype != np.bool_:
            raise ValueError(f"forbidden: expected a bool array of shape ({n}, {m}), got "
                             f"{forbidden.dtype} {forbidden.shape}")
    priority = _validate_priority(slot_priority, m)
    if initial_matching is not None:
        if warm_start is not None:
            raise ValueError("initial_matching: give it or warm_start, not both")
        slot_of, drone_labels, slot_labels, solver_labels = matching_start(initial_matching, slots, objective, n, m)
        warm_start = Assignment(slot_of=slot_of, cost=np.nan, objective=objective, transform=transform,
                                drone_duals=drone_labels, slot_duals=slot_labels, total_distance_m=np.nan,
                                max_distance_m=np.nan, n_reaugmented=0, n_slots=m, solver_slot_duals=solver_labels,
                                method="sparse" if max(n, m) >= SPARSE_MIN_DRONES else "dense")
    warm = _usable_warm_start(warm_start, n, m, objective, transform, priority)
    nearest = None  # a formation kept on distances below SPARSE_WARM_DISTANCE_MIN: its nearest slots
    if (warm is not None and objective is Objective.SUM and n == m and SPARSE_MIN_DRONES <= n < SPARSE_WARM_DISTANCE_MIN
            and warm.method == "sparse" and forbidden is None and priority is None):
        nearest = keeping_nearest(positions, slots, warm.slot_of)
    sparse_size = max(n, m) >= SPARSE_MIN_DRONES and (warm is None or objective is not Objective.SUM
                                                      or n >= SPARSE_WARM_DISTANCE_MIN or nearest is not None)
    by_priority = priority is not None and n < m
    if sparse_size and forbidden is None and transform is Transform.EXACT:
        if by_priority:
            if objective is not Objective.BOTTLENECK:  # bottleneck with priorities stays dense
                return _sparse_priority_assign(positions, slots, objective, priority, warm_start)
        elif objective is Objective.BOTTLENECK:
            return _sparse_bottleneck_assign(positions, slots, warm)
        elif n == m:
            return _sparse_assign(positions, slots, objective, warm, nearest)
        else:
            return _sparse_rectangular_assign(positions, slots, objective, warm)
    cost, base, distances, shifts = _solver_cost(positions, slots, objective, transform, forbidden)
    try:
        if by_priority:
            slot_of, drone_duals, slot_duals = _priority_solve(cost, priority), None, None
            n_reaugmented = n
        else:
            if objective is Objective.BOTTLENECK:
                inner = cost if n <= m else cost.T
                threshold = bottleneck_threshold(np.ascontiguousarray(inner))
                cost = np.where(cost <= threshold, cost, np.inf)
            previous = None
            if warm is not None and objective is not Objective.BOTTLENECK:
                previous = (warm.slot_of, warm.drone_duals, warm.solver_slot_duals)
            slot_of, drone_duals, slot_duals, n_reaugmented = solve_oriented(cost, previous)
    except InfeasibleError:
        raise ValueError("forbidden: no assignment avoids every forbidden (drone, slot) pair") from None
    solver_slot_duals = slot_duals
    if shifts is not None:  # report duals of the objective's own matrix
        drone_duals, slot_duals = drone_duals + shifts[0], slot_duals + shifts[1]
    return _result(slot_of, base, distances, objective, transform, drone_duals, slot_duals, n_reaugmented,
                   solver_slot_duals)


def _sparse_assign(positions, slots, objective, warm, nearest=None):
    previous = None if warm is None else (warm.slot_of, warm.solver_slot_duals)
    slot_of, drone_duals, slot_duals, solver_duals, stats = solve_geometric(positions, slots, objective, previous,
                                                                            nearest=nearest)
    return _oriented_result(positions, slots, objective, False, slot_of, drone_duals, slot_duals,
                            int(stats["augmented"]), solver_duals)


def _sparse_rectangular_assign(positions, slots, objective, warm):
    """N != M on the sparse path: the smaller set are the rows (see :mod:`.sparse.rectangular`)."""
    transposed = positions.shape[0] > slots.shape[0]
    rows, columns = (slots, positions) if transposed else (positions, slots)
    previous = None
    if warm is not None:
        col_of_row = warm.drone_of_slot(slots.shape[0]) if transposed else warm.slot_of
        labels = warm.drone_duals if transposed else warm.slot_duals
        previous = (extended_state(col_of_row, columns.shape[0]), labels)
    col_of_row, row_duals, column_duals, _, stats = solve_rectangular(rows, columns, objective, previous)
    return _oriented_result(positions, slots, objective, transposed, col_of_row, row_duals, column_duals,
                            int(stats["augmented"]))


def _priority_columns(priority, n):
    """Slots that must be filled (above the n-th highest priority) and those that may (tied with it)."""
    cutoff = np.sort(priority)[::-1][n - 1]
    required, optional = priority > cutoff, priority == cutoff
    return np.nonzero(required | optional)[0], optional


def _sparse_priority_assign(positions, slots, objective, priority, warm_start):
    """N < M with priorities on the sparse path: the required and the tied slots only, the tied
    ones optional (dummy rows may take only them, :mod:`.sparse.rectangular`). Warm-started from a
    previous sparse result of the same problem (same priorities)."""
    n = positions.shape[0]
    columns, optional = _priority_columns(priority, n)
    place = np.full(slots.shape[0], -1, dtype=np.int64)
    place[columns] = np.arange(columns.size)
    held = None
    if (isinstance(warm_start, Assignment) and warm_start.method == "sparse" and warm_start.objective is objective
            and warm_start.drone_duals is None and warm_start.solver_slot_duals is not None
            and warm_start.slot_of.size == n and warm_start.solver_slot_duals.size == slots.shape[0]):
        held = place[warm_start.slot_of]
        held = held if bool(np.all(held >= 0)) else None
    if columns.size == n:  # no ties at the cut: a square problem on the n most important slots
        warm = None if held is None else replace(warm_start, slot_of=held,
                                                  solver_slot_duals=warm_start.solver_slot_duals[columns])
        inner = _sparse_assign(positions, slots[columns], objective, warm)
        col_of_row, labels, augmented = inner.slot_of, inner.solver_slot_duals, inner.n_reaugmented
    else:
        previous = None if held is None else (extended_state(held, columns.size), warm_start.solver_slot_duals[columns])
        col_of_row, _, labels, _, stats = solve_rectangular(positions, slots[columns], objective, previous,
                                                            optional=optional[columns])
        augmented = int(stats["augmented"])
    full_labels = np.zeros(slots.shape[0])
    full_labels[columns] = labels
    return _oriented_result(positions, slots, objective, False, columns[col_of_row], None, None, augmented,
                            full_labels)


def _sparse_bottleneck_assign(positions, slots, warm=None):
    """The bottleneck objective without a matrix (see :mod:`.sparse.bottleneck`), warm for square
    problems near their previous matching (:mod:`.sparse.bottleneck_warm`)."""
    transposed = positions.shape[0] > slots.shape[0]
    rows, columns = (slots, positions) if transposed else (positions, slots)
    solved = None
    if warm is not None and positions.shape[0] == slots.shape[0] and warm.method == "sparse":
        solved = solve_bottleneck_warm(rows, columns, (warm.slot_of, warm.solver_slot_duals))
    col_of_row, row_duals, column_duals, _, stats = solved or solve_bottleneck_points(rows, columns)
    return _oriented_result(positions, slots, Objective.BOTTLENECK, transposed, col_of_row, row_duals,
                            column_duals, int(stats["tie_break"]["augmented"]))


def _oriented_result(positions, slots, objective, transposed, col_of_row, row_duals, column_duals, augmented,
                     solver_slot_duals=None):
    """A sparse solve's :class:`Assignment`: rows were the slots when ``transposed``; costs and
    distances from the coordinates; ``solver_slot_duals`` (default the slot labels) for warm starts."""
    if transposed:
        slot_of = np.full(positions.shape[0], -1, dtype=np.int64)
        slot_of[col_of_row] = np.arange(slots.shape[0])
        drone_duals, slot_duals = column_duals, row_duals
    else:
        slot_of, drone_duals, slot_duals = col_of_row.astype(np.int64), row_duals, column_duals
    assigned = np.nonzero(slot_of >= 0)[0]
    moved = pair_lengths(assigned, slot_of[assigned], positions, slots)
    if objective is Objective.SUM_SQUARED:
        cost = np.dot(moved, moved)
    else:
        cost = moved.sum() if objective is Objective.SUM else moved.max()
    return Assignment(slot_of=slot_of, cost=float(cost), objective=objective, transform=Transform.EXACT,
                      drone_duals=drone_duals, slot_duals=slot_duals, total_distance_m=float(moved.sum()),
                      max_distance_m=float(moved.max()), n_reaugmented=augmented, n_slots=int(slots.shape[0]),
                      solver_slot_duals=slot_duals if solver_slot_duals is None else solver_slot_duals,
                      method="sparse")


def _validate_priority(slot_priority, m):
    if slot_priority is None:
        return None
    priority = np.asarray(slot_priority, dtype=np.float64)
    if priority.shape != (m,):
        raise ValueError(f"slot_priority: expected shape ({m},), got {priority.shape}")
    if not np.isfinite(priority).all():
        raise ValueError(f"slot_priority: slot {int(np.argmin(np.isfinite(priority)))} is not finite")
    return priority


def _usable_warm_start(warm_start, n, m, objective, transform, priority):
    if warm_start is None:
        return None
    if not isinstance(warm_start, Assignment):
        raise ValueError(f"warm_start: expected an Assignment, got {type(warm_start).__name__}")
    if warm_start.slot_of.size != n or (warm_start.slot_duals is not None and warm_start.slot_duals.size != m):
        raise ValueError(f"warm_start: was made for {warm_start.slot_of.size} drones and "
                         f"{warm_start.n_slots} slots, not {n} and {m}")
    if transform is Transform.PAPER or priority is not None:
        return None
    if warm_start.slot_duals is None or warm_start.objective is not objective or warm_start.transform is not transform:
        return None
    return warm_start


def _result(slot_of, base, distances, objective, transform, drone_duals, slot_duals, n_reaugmented,
            solver_slot_duals):
    assigned = np.nonzero(slot_of >= 0)[0]
    moved = distances[assigned, slot_of[assigned]]
    if objective is Objective.BOTTLENECK:
        cost = float(moved.max()) if moved.size else 0.0
    else:
        cost = float(base[assigned, slot_of[assigned]].sum())
    return Assignment(
        slot_of=slot_of.astype(np.int64), cost=cost, objective=objective, transform=transform,
        drone_duals=drone_duals, slot_duals=slot_duals,
        total_distance_m=float(moved.sum()), max_distance_m=float(moved.max()) if moved.size else 0.0,
        n_reaugmented=int(n_reaugmented), n_slots=int(base.shape[1]), solver_slot_duals=solver_slot_duals,
    )
