"""The safety filter: braking barriers for every close pair, the floor, the ceiling and a geofence,
kept in discrete time by each drone's own least-squares problem (``safety.filter = "barrier"``).

The model
---------
Point masses ``p̈_i = a_i``; each control step every drone's command ``a_i`` is held for the
control period ``T`` (zero-order hold) and integrated exactly. A command inside the vehicle's
reachable set flies unchanged; the filter keeps every command inside an inscribed polytope ``P``
of that set (:class:`Authority`): the thrust cone's 16 facets ``|f_h| <= f_z·tan(tilt)·cos(π/16)``
(``f = a + g ẑ``), ``f_min <= f_z <= F`` (``F`` the highest level at which every point is within
``|f| <= f_max``), and a 16-sided prism around the control laws' own limit ``|a| <= a_lim``. Two numbers
follow from ``P``:

* the braking authority ``a_b``, the largest acceleration every drone can produce in *every*
  direction: the radius of the largest ball about 0 inside ``P``, i.e.
  ``a_b = min(g·sin(tilt'), g − f_min, F − g, a_lim)`` with
  ``tan(tilt') = tan(tilt)·cos(π/16)`` (45°, f_min = 2 m/s²: 6.87 m/s²);
* ``a_cap``, the largest ``|a|`` in ``P`` (a vertex), which bounds what a neighbour can do.

Barriers
--------
A pair ``(i, j)`` at distance ``d``, ``n = (p_j − p_i)/d``, is safe when
``h = d − D_s − max(0, −ḋ)²/(2A) >= 0`` (the braking-distance barrier of Wang, Ames and Egerstedt,
2017, with ``A = 2·a_b`` for two drones, ``a_b − a_O`` against an obstacle whose acceleration
stays within ``ρ`` of a known ``c`` over the hold, ``a_O = |c| + ρ``: the leader on its plan, a lost
drone falling). Within one hold the filter looks along
the *fixed* direction ``n``: ``s(τ) = nᵀΔp(τ)`` is a lower bound on the distance, and a one-dimensional
double integrator with the relative acceleration ``u = nᵀ(a_j − a_i)``. The pair's constraint is
``u >= u_min``, the least ``u`` for which (:func:`~.barrier_kernels.holds`)

(a) ``s(τ) − D_s >= 0`` for every ``τ`` in ``[0, T]``, and
(b) ``s(T) − D_s >= (max(0, −ṡ(T)) + ε)² / (2A)``, ``ε = (17/16)·a_m²·T³ / D_s``,

where ``a_m`` bounds the relative acceleration across ``n`` (``a_cap`` per drone, ``a_O`` per
obstacle). Each drone takes half of ``u_min`` against a drone, all of it against an obstacle, whose
own part along ``n`` is taken at its least, ``nᵀc − ρ``.

**Theorem** (one hold). If at a control step every drone's command satisfies all of its
constraints (its problem is *feasible*), then during the next ``T`` seconds every pair whose
constraint was built stays at least ``D_s`` apart, every drone stays above the floor (below the
ceiling, inside the fence), and every pair ends with ``h >= 0``. Pairs not built are farther than
the radius from which no command can bring them within ``D_s`` in ``T`` (nor out of ``h >= 0``).
*Proof sketch.* ``|Δp(τ)| >= s(τ) >= D_s`` by (a). At ``T``, write the relative state across
``n`` as ``q = v⊥T + e_q``, ``r = v⊥ + e_r`` with ``|e_q| <= a_m·T²/2``, ``|e_r| <= a_m·T``;
then ``q·r >= T|v⊥|² − (3/2)·a_m·T²·|v⊥| − a_m²T³/2 >= −(17/16)·a_m²·T³``, so
``−ḋ(T) = (s·(−ṡ) − q·r)/d <= max(0, −ṡ(T)) + ε`` (``d >= s >= D_s``), and ``d(T) − D_s >= s(T) − D_s``:
(b) gives ``h(T) >= 0``. Walls are exact one-dimensional barriers (their direction does not turn).
The assumptions: commands inside ``P`` fly exactly (point mass with its cone; no wind, no speed
clip), neighbours' positions and velocities are known, and obstacles keep within their bounds.

Feasibility. A pair's own constraint alone is met by braking along ``n`` at ``a_b`` whenever it
starts with ``h`` at least ``ε``-inside; constraints can still conflict (a drone between two
others, a pair against the floor). A drone whose problem has no solution falls back in the stated
priority — walls, then pairs, then the formation: the polytope and the walls hold and it brakes away
from its pairs at ``a_b`` — and the step is recorded (:class:`FilterStep`). A run without such a
step carries the theorem's guarantee at every step. Pairs or walls already violated (a start
closer than ``D_s``) cannot be held; they get full braking and are recorded as *given*.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmshape.safety.authority import GRAVITY_MPS2, Authority
from swarmshape.safety.barrier_kernels import least_accels, project_drones
from swarmshape.safety.pair_search import PairSearch

__all__ = ["Authority", "BarrierFilter", "FilterStep", "GRAVITY_MPS2", "pair_margin"]

NEGOTIATION_ROUNDS = 4  # rounds in which stuck drones hand their part of a pair to a neighbour


def pair_margin(across_mps2: float, period_s: float, safety_distance_m: float) -> float:
    """``ε = (17/16)·a_m²·T³ / D_s`` (m/s): how much faster a pair can close at the end of a hold than
    along the direction it started with, when ``a_m`` bounds the relative acceleration across it."""
    return 17.0 / 16.0 * across_mps2 ** 2 * period_s ** 3 / safety_distance_m


@dataclass(frozen=True, eq=False)
class FilterStep:
    """One control step of the filter: ``accel`` (N, 3) m/s² world, the filtered commands;
    ``infeasible`` the drones whose problem had no solution (they flew the backup); ``given_pairs``
    (P, 2) and ``given_walls`` (drone ids) the barriers already violated before the step (full
    braking); ``pairs`` how many pair constraints were built; ``changed`` how many commands moved;
    ``held`` (N,) bool the drones with a pair constraint this step."""

    accel: np.ndarray
    infeasible: np.ndarray
    given_pairs: np.ndarray
    given_walls: np.ndarray
    pairs: int
    changed: int
    held: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class BarrierFilter:
    """The filter's fixed parts: ``safety_distance_m`` (``D_s``), ``period_s`` (the hold ``T``),
    ``authority`` (:class:`Authority`), walls ``floor_m`` / ``ceiling_m`` (world z, None: none) and
    ``fence_m`` ``(x_min, x_max, y_min, y_max)`` (None: none), ``crowd`` (``k``) and
    ``vertical_scale`` (``s``: pairs are kept apart in the downwash metric
    ``sqrt(Δx² + Δy² + (Δz/s)²) >= D_s``, an ellipsoid ``s`` times as tall as it is wide).

    The metric: pairs are held in the scaled frame ``q = M p``, ``M = diag(1, 1, 1/s)``, where it is
    the Euclidean distance. There the commands are ``M a``: every drone still has ``a_b·min(1, 1/s)``
    in every direction and at most ``a_cap·max(1, 1/s)``, and the theorem holds unchanged with those
    bounds; a pair's row on the command itself is ``M n`` (``n`` its scaled direction). Walls are
    in world coordinates."""

    safety_distance_m: float
    period_s: float
    authority: Authority
    floor_m: float | None = None
    ceiling_m: float | None = None
    fence_m: tuple | None = None
    crowd: float = 1.0
    vertical_scale: float = 1.0

    @property
    def metric(self) -> np.ndarray:
        """(3,): ``M``'s diagonal, ``(1, 1, 1/s)``."""
        return np.array([1.0, 1.0, 1.0 / self.vertical_scale])

    @property
    def braking_mps2(self) -> float:
        """m/s²: ``a_b`` in the scaled frame, ``a_b·min(1, 1/s)``."""
        return self.authority.braking_mps2 * min(1.0, 1.0 / self.vertical_scale)

    @property
    def largest_mps2(self) -> float:
        """m/s²: ``a_cap`` in the scaled frame, ``a_cap·max(1, 1/s)``."""
        return self.authority.largest_mps2 * max(1.0, 1.0 / self.vertical_scale)

    def apply(self, position, velocity, nominal, movable, obstacle_accel_mps2=None, obstacle_spread_mps2=None) -> FilterStep:
        """Filter the nominal commands (N, 3) m/s², world, of the ``movable`` (N,) bool drones; the
        others (the leader on its plan, lost drones) are obstacles whose acceleration over the hold
        stays within ``obstacle_spread_mps2`` (N,) m/s² of ``obstacle_accel_mps2`` (N, 3) m/s²
        (default 0 and 0: at rest). ``position`` (N, 3) m and ``velocity`` (N, 3) m/s, world."""
        nominal, movable = np.asarray(nominal, float), np.asarray(movable, bool)
        walls, pairs = self.constraints(position, velocity, movable, obstacle_accel_mps2, obstacle_spread_mps2)
        return self._solve(nominal, movable, walls, pairs)

    def constraints(self, position, velocity, movable, obstacle_accel_mps2=None, obstacle_spread_mps2=None):
        """The walls ``(drone ids, rows (K, 3), bounds (K,), given drone ids)`` and the pairs
        (:class:`_Pairs`) of a step. Arguments as for :meth:`apply`."""
        position, velocity = np.asarray(position, float), np.asarray(velocity, float)
        movable = np.asarray(movable, bool)
        n = position.shape[0]
        centre = np.zeros((n, 3)) if obstacle_accel_mps2 is None else np.asarray(obstacle_accel_mps2, float)
        spread = np.zeros(n) if obstacle_spread_mps2 is None else np.asarray(obstacle_spread_mps2, float)
        metric = self.metric
        centre = np.where(movable[:, None], 0.0, centre) * metric  # pairs live in the scaled frame
        spread = np.where(movable, 0.0, spread) * metric.max()
        cap = np.where(movable, self.largest_mps2, np.linalg.norm(centre, axis=1) + spread)
        walls = self._wall_rows(position, velocity, movable)
        pairs = self._pair_rows(position * metric, velocity * metric, movable, cap, centre, spread, walls[0])
        return walls, pairs.on_commands(metric)

    def constraint_rows(self, position, velocity, movable, obstacle_accel_mps2=None, obstacle_spread_mps2=None):
        """As :meth:`constraints`, the pairs as ``(drone ids, rows, bounds, given)`` with the first
        round's shares (what each drone solves before any negotiation)."""
        walls, pairs = self.constraints(position, velocity, movable, obstacle_accel_mps2, obstacle_spread_mps2)
        return walls, (*pairs.rows(pairs.share_i, pairs.share_j), pairs.given)

    # -- constraints ------------------------------------------------------------------------------
    def _pair_rows(self, position, velocity, movable, cap, centre, spread, walled):
        """Every pair constraint with each drone's share of it (:class:`_Pairs`). The obstacles' pairs
        come first: they say which drones are pinned, and so how the drones' own pairs are searched."""
        none, nothing = np.zeros(0, np.int64), np.zeros(0)
        empty = _Pairs(none, none, np.zeros((0, 3)), none.astype(bool), none.astype(bool), none.astype(bool), nothing,
                       nothing, nothing, np.zeros((0, 2), np.int64))
        if position.shape[0] < 2:
            return empty
        own, b = self.largest_mps2, self.braking_mps2
        b_pair = b / self.crowd
        search = PairSearch.build(position, velocity, movable)
        against = search.obstacle_pairs(cap, own, b_pair, self.safety_distance_m, self.period_s)
        # A drone that must push away from an obstacle or a wall this step ("pinned") cannot also brake
        # for a neighbour: a pair with a pinned drone is held as if only the other one braked (A = a_b/k),
        # and that one takes the whole pair (below), so it gives way in time.
        pinned = np.zeros(movable.size, dtype=bool)
        pinned[walled] = True
        if against.size:
            i, j, *_, along, least = self._least(position, velocity, movable, cap, centre, spread, against)
            pushing = np.isfinite(least) & (least - along > 0)
            pinned[np.where(movable[i], i, j)[pushing]] = True
        among = search.drone_pairs(pinned, own, b_pair, self.safety_distance_m, self.period_s)
        pairs = np.vstack([against, among])
        if pairs.size == 0:
            return empty
        i, j, gap_m, rate, axis, both, lowest, highest, margin, along, least = self._least(
            position, velocity, movable, cap, centre, spread, pairs)
        given = np.isinf(least) & (least > 0)  # outside its barrier already: full braking (below), reported
        hampered = both & (pinned[i] | pinned[j]) & ~given
        if hampered.any():  # A = the free drone's own part a_b/k; outside that tighter set: full braking, not reported
            alone = least_accels(gap_m[hampered], rate[hampered], np.full(int(hampered.sum()), b_pair),
                                 margin[hampered], lowest[hampered], highest[hampered], self.period_s)
            least[hampered] = np.where(np.isposinf(alone), np.maximum(least[hampered], 2 * b), alone)
        least = np.where(given, np.where(both, 2 * b, b + along), least)  # full braking: the most it can do
        built = np.isfinite(least)
        i, j, axis, least, both, along = i[built], j[built], axis[built], least[built], both[built], along[built]
        # Shares of u >= u_min: half each between two drones, except that a pinned drone leaves the whole
        # pair to the other one, which is free to give way (the sum is u_min either way: the proof holds).
        share_i = np.where(both, np.where(pinned[i] == pinned[j], 0.5, np.where(pinned[i], 0.0, 1.0)) * least,
                           least - along)
        share_j = np.where(both, least - np.where(both, share_i, 0.0), least - along)
        given_pairs = pairs[given].astype(np.int64)
        return _Pairs(i, j, axis, movable[i], movable[j], both, share_i, share_j, least, given_pairs)

    def _least(self, position, velocity, movable, cap, centre, spread, pairs):
        """Per pair (P, 2) of at least one movable drone: ``(i, j, gap_m, rate, axis, both, lowest,
        highest, margin, along, least)``, ``least`` the pair's ``u_min`` at ``A = 2·a_b/k`` between two
        drones (−inf: no constraint, +inf: not even full braking holds it)."""
        i, j = pairs[:, 0], pairs[:, 1]
        gap = position[j] - position[i]
        distance = np.maximum(np.linalg.norm(gap, axis=1), 1e-12)
        axis = gap / distance[:, None]
        rate = np.einsum("ij,ij->i", velocity[j] - velocity[i], axis)
        both = movable[i] & movable[j]
        # an obstacle's least push along the axis (towards the movable drone counts against it):
        # j obstacle: nᵀa_j >= nᵀc_j − ρ_j; i obstacle: −nᵀa_i >= −nᵀc_i − ρ_i
        along = np.where(movable[i], np.einsum("ij,ij->i", centre[j], axis) - spread[j],
                         -np.einsum("ij,ij->i", centre[i], axis) - spread[i])
        along = np.where(both, 0.0, along)
        own = self.largest_mps2
        other = np.where(movable[i], cap[j], cap[i])
        # A drone near several others brakes for all of them with one command: each pair counts on
        # a_b/k of it, k = ``crowd`` fixed for the run (a k changing with the state would move the safe set).
        b_pair = self.braking_mps2 / self.crowd
        authority = np.where(both, 2 * b_pair, np.maximum(b_pair - other, 0.1 * b_pair))
        lowest = np.where(both, -2 * own, -own + along)
        highest = np.where(both, 2 * own, own + along)
        margin = pair_margin(cap[i] + cap[j], self.period_s, self.safety_distance_m)
        gap_m = distance - self.safety_distance_m
        least = least_accels(gap_m, rate, authority, margin, lowest, highest, self.period_s)
        return i, j, gap_m, rate, axis, both, lowest, highest, margin, along, least

    def _wall_rows(self, position, velocity, movable):
        """(drone, row, bound, given) for the floor, ceiling and fence of every movable drone."""
        a = self.authority
        walls = []  # (axis index, sign, wall position, authority towards it)
        if self.floor_m is not None:
            walls.append((2, 1.0, self.floor_m, a.up_mps2))
        if self.ceiling_m is not None:
            walls.append((2, -1.0, self.ceiling_m, a.down_mps2))
        if self.fence_m is not None:
            x_min, x_max, y_min, y_max = self.fence_m
            walls += [(0, 1.0, x_min, a.braking_mps2), (0, -1.0, x_max, a.braking_mps2),
                      (1, 1.0, y_min, a.braking_mps2), (1, -1.0, y_max, a.braking_mps2)]
        ids = np.nonzero(movable)[0]
        drones, rows, bounds, given = [], [], [], []
        for axis, sign, wall, authority in walls:
            gap = sign * (position[ids, axis] - wall)
            rate = sign * velocity[ids, axis]
            count = ids.size
            least = least_accels(gap, rate, np.full(count, authority), np.zeros(count), np.full(count, -a.largest_mps2),
                                 np.full(count, authority), self.period_s)
            broken = np.isinf(least) & (least > 0)
            least = np.where(broken, authority, least)
            built = np.isfinite(least)
            row = np.zeros(3)
            row[axis] = -sign  # sign·a_axis >= least
            drones.append(ids[built])
            rows.append(np.broadcast_to(row, (int(built.sum()), 3)))
            bounds.append(-least[built])
            given.append(ids[broken])
        if not walls:
            return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64)
        return (np.concatenate(drones), np.concatenate(rows), np.concatenate(bounds),
                np.unique(np.concatenate(given)))

    def _solve(self, nominal, movable, wall_rows, pairs) -> FilterStep:
        """Each movable drone's problem; then up to ``NEGOTIATION_ROUNDS`` rounds in which a drone whose
        problem has no solution hands its part of each pair to a neighbour that solved its own (the
        neighbour takes up to its whole ``a_b``, the shares of every pair still sum to ``u_min``) and
        both solve again. Last, every pair and wall is checked on the commands themselves (the
        theorem's premise): the drones of any that fails are reported."""
        ids = np.nonzero(movable)[0]
        solved = np.empty((ids.size, 3))
        feasible = np.empty(ids.size, dtype=np.bool_)
        share_i, share_j = pairs.share_i.copy(), pairs.share_j.copy()
        moved = np.zeros(share_i.size, dtype=bool)
        b = self.braking_mps2
        for _ in range(NEGOTIATION_ROUNDS + 1):
            self._project(nominal, ids, wall_rows, pairs.rows(share_i, share_j), solved, feasible)
            stuck = np.zeros(nominal.shape[0], dtype=bool)
            stuck[ids[~feasible]] = True
            give_i = pairs.both & ~moved & stuck[pairs.i] & ~stuck[pairs.j] & (share_i > pairs.least - b)
            give_j = pairs.both & ~moved & stuck[pairs.j] & ~stuck[pairs.i] & (share_j > pairs.least - b)
            if not (give_i.any() or give_j.any()):
                break
            # the stuck drone solves with the most its neighbour could leave it (the neighbour braking
            # at a_b), then keeps the part it takes in that solution and leaves only the rest
            relaxed_i = np.where(give_i, pairs.least - b, share_i)
            relaxed_j = np.where(give_j, pairs.least - b, share_j)
            self._project(nominal, ids, wall_rows, pairs.rows(relaxed_i, relaxed_j), solved, feasible)
            accel = nominal.copy()
            accel[ids] = solved
            part_i = -np.einsum("ij,ij->i", pairs.axis, accel[pairs.i])
            part_j = np.einsum("ij,ij->i", pairs.axis, accel[pairs.j])
            share_i = np.where(give_i, np.maximum(part_i, pairs.least - b), share_i)
            share_j = np.where(give_i, pairs.least - share_i, share_j)
            share_j = np.where(give_j, np.maximum(part_j, pairs.least - b), share_j)
            share_i = np.where(give_j, pairs.least - share_j, share_i)
            moved |= give_i | give_j
        accel = nominal.copy()
        accel[ids] = solved
        failed = self._unmet(accel, movable, wall_rows, pairs)
        failed[ids[~feasible]] = True
        changed = int((np.abs(solved - nominal[ids]) > 1e-12).any(axis=1).sum())
        held = np.zeros(nominal.shape[0], dtype=bool)
        held[pairs.i[pairs.movable_i]] = True
        held[pairs.j[pairs.movable_j]] = True
        return FilterStep(accel, np.nonzero(failed)[0], pairs.given, wall_rows[3], int(pairs.i.size), changed, held)

    def _unmet(self, accel, movable, wall_rows, pairs, tolerance: float = 1e-9) -> np.ndarray:
        """(N,) bool: drones in a pair or at a wall whose constraint the commands ``accel`` do not meet."""
        failed = np.zeros(accel.shape[0], dtype=bool)
        drones, rows, bounds, _ = wall_rows
        failed[drones[np.einsum("ij,ij->i", rows, accel[drones]) > bounds + tolerance]] = True
        part_i = -np.einsum("ij,ij->i", pairs.axis, accel[pairs.i])
        part_j = np.einsum("ij,ij->i", pairs.axis, accel[pairs.j])
        unmet = np.where(pairs.both, part_i + part_j < pairs.least - tolerance,  # an obstacle's side: its least push
                         np.where(pairs.movable_i, part_i < pairs.share_i - tolerance, part_j < pairs.share_j - tolerance))
        failed[pairs.i[unmet & pairs.movable_i]] = True
        failed[pairs.j[unmet & pairs.movable_j]] = True
        return failed & movable

    def _project(self, nominal, ids, wall_rows, pair_rows, solved, feasible):
        """Solve the problems of the drones ``ids`` (writes ``solved``, ``feasible``)."""
        n = nominal.shape[0]
        wall_drones, wall_row, wall_bound, _ = wall_rows
        pair_drones, pair_row, pair_bound = pair_rows
        drones = np.concatenate([wall_drones, pair_drones])
        kind = np.concatenate([np.zeros(wall_drones.size), np.ones(pair_drones.size)])  # walls first per drone
        order = np.lexsort((kind, drones))
        rows = np.ascontiguousarray(np.concatenate([wall_row, pair_row])[order])
        bounds = np.concatenate([wall_bound, pair_bound])[order]
        offsets = np.zeros(n + 1, np.int64)
        np.cumsum(np.bincount(drones, minlength=n), out=offsets[1:])
        hard = np.bincount(wall_drones, minlength=n).astype(np.int64)
        # rows belong to movable drones only, sorted by drone: the movable drones' slices are contiguous
        sub_offsets = np.append(offsets[ids], offsets[-1])
        project_drones(np.ascontiguousarray(nominal[ids]), self.authority.rows, self.authority.bounds, sub_offsets,
                       rows, bounds, hard[ids], self.authority.braking_mps2, solved, feasible)


@dataclass(frozen=True, eq=False)
class _Pairs:
    """The pair constraints of a step: pairs ``(i, j)``, their axes ``n`` (from i to j), which side
    is movable, ``least`` (``u_min``), each side's share and the pairs already given (violated)."""

    i: np.ndarray
    j: np.ndarray
    axis: np.ndarray
    movable_i: np.ndarray
    movable_j: np.ndarray
    both: np.ndarray
    share_i: np.ndarray
    share_j: np.ndarray
    least: np.ndarray
    given: np.ndarray

    def on_commands(self, metric) -> "_Pairs":
        """These pairs with their axes on the commands themselves: ``M n`` (``metric`` M's diagonal)."""
        if np.all(metric == 1.0):
            return self
        return _Pairs(self.i, self.j, self.axis * metric, self.movable_i, self.movable_j, self.both, self.share_i,
                      self.share_j, self.least, self.given)

    def rows(self, share_i, share_j):
        """(drone ids, rows (K, 3), bounds (K,)): i: ``nᵀa_i <= −share_i``, j: ``−nᵀa_j <= −share_j``."""
        mi, mj = self.movable_i, self.movable_j
        return (np.concatenate([self.i[mi], self.j[mj]]), np.concatenate([self.axis[mi], -self.axis[mj]]),
                np.concatenate([-share_i[mi], -share_j[mj]]))
