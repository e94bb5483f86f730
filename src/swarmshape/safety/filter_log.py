"""What the safety filter did in a run: every step where a drone's problem had no solution, every
barrier already violated when a step began, and the figures ``summary.json`` reports."""

from __future__ import annotations

import numpy as np

__all__ = ["FilterLog", "StallWatch", "LISTED", "TURN_DEG", "describe", "sideways"]

TURN_DEG = 60.0  # the tie-break turns a stalled drone's way to its slot this far to the right

LISTED = 50  # steps listed in full in the report (all are counted)


class FilterLog:
    """Collects :class:`~swarmshape.safety.barrier.FilterStep` records of one run (``add``) and
    reports them (``report``). ``mode`` is the run's ``safety.filter``; ``authority`` its
    :class:`~swarmshape.safety.barrier.Authority` (None: no barrier filter)."""

    def __init__(self, mode: str, authority=None, leader_accel_mps2: float = 0.0, period_s: float = 0.0):
        self.mode, self.authority = mode, authority
        self.leader_accel_mps2, self.period_s = leader_accel_mps2, period_s
        self.steps = self.infeasible_steps = self.infeasible_drone_steps = self.changed_drone_steps = 0
        self.most_pairs = 0
        self.infeasible, self.violated = [], []
        self.violated_steps = 0
        self.given_pairs, self.given_walls = set(), set()
        self.still_pairs, self.still_walls = set(), set()  # given ones not yet recovered
        self.seconds = 0.0
        self.proven_steps = 0  # steps a safe transition's own CAPT proof covered (the filter stood aside)

    def add(self, t: float, step, seconds: float = 0.0, first: bool = False) -> None:
        """One control step at ``t`` s; ``first``: the run's first step (violations there are given)."""
        self.steps += 1
        self.seconds += seconds
        self.changed_drone_steps += step.changed
        self.most_pairs = max(self.most_pairs, step.pairs)
        if step.infeasible.size:
            self.infeasible_steps += 1
            self.infeasible_drone_steps += int(step.infeasible.size)
            if len(self.infeasible) < LISTED:
                self.infeasible.append({"at_s": round(float(t), 6), "drones": step.infeasible[:20].tolist(),
                                        "count": int(step.infeasible.size)})
        violated_pairs = set(map(tuple, step.given_pairs.tolist()))
        violated_walls = set(step.given_walls.tolist())
        if first:
            self.given_pairs.update(violated_pairs)
            self.given_walls.update(violated_walls)
            self.still_pairs, self.still_walls = set(violated_pairs), set(violated_walls)
            return
        # a barrier given at the start stays excused while it is still being recovered, not after
        self.still_pairs &= violated_pairs
        self.still_walls &= violated_walls
        if violated_pairs or violated_walls:
            pairs = sorted(violated_pairs - self.still_pairs)
            walls = sorted(violated_walls - self.still_walls)
            if pairs or walls:
                self.violated_steps += 1
                if len(self.violated) < LISTED:
                    self.violated.append({"at_s": round(float(t), 6), "pairs": [list(p) for p in pairs[:10]],
                                          "walls": walls[:10]})

    def timing(self) -> dict:
        """Wall time of the filter (``summary.json["safety_filter_ms"]``, apart: it differs run to run)."""
        return {"total": round(1e3 * self.seconds, 3), "mean": round(1e3 * self.seconds / self.steps, 4) if self.steps else 0.0}

    def report(self) -> dict:
        """The ``safety_filter`` section of ``summary.json``."""
        out = {"mode": self.mode, "steps": self.steps}
        if self.authority is None:
            return out
        a = self.authority
        out.update({
            "braking_authority_mps2": round(a.braking_mps2, 6), "up_mps2": round(a.up_mps2, 6),
            "down_mps2": round(a.down_mps2, 6), "largest_mps2": round(a.largest_mps2, 6),
            "leader_accel_mps2": round(float(self.leader_accel_mps2), 6), "hold_s": self.period_s,
            "infeasible_steps": self.infeasible_steps, "infeasible_drone_steps": self.infeasible_drone_steps,
            "infeasible": self.infeasible,
            "given_pairs": sorted(list(p) for p in self.given_pairs)[:LISTED], "given_pair_count": len(self.given_pairs),
            "given_walls": sorted(self.given_walls)[:LISTED], "given_wall_count": len(self.given_walls),
            "violated_steps": self.violated_steps, "violated": self.violated,
            "changed_drone_steps": self.changed_drone_steps, "most_pair_constraints": self.most_pairs,
            "capt_steps": self.proven_steps,
            "guarantee": self.infeasible_steps == 0 and self.violated_steps == 0,
        })
        return out


class StallWatch:
    """Drones the filter holds back from their slots (barrier deadlocks: head-on pairs, crowds).

    A drone is *stalled* when for ``stall_s`` seconds it has come no closer to its slot (by 0.5 m or
    2 %), is farther than ``tolerance_m`` from it, and the filter held it by a pair constraint in at
    least half of those steps. Each episode is reported once, with when it began and how far the drone was."""

    def __init__(self, n_drones: int, stall_s: float, tolerance_m: float):
        self.stall_s, self.tolerance_m = stall_s, tolerance_m
        self.best = np.full(n_drones, np.inf)
        self.since = np.zeros(n_drones)
        self.held_steps = np.zeros(n_drones)
        self.steps = np.zeros(n_drones)
        self.open = np.zeros(n_drones, dtype=bool)
        self.episodes, self.count = [], 0
        self.resolved = 0  # episodes that ended with the drone making progress again
        self.tie_breaks = 0  # drone-steps given the sideways preference (:func:`sideways`)

    def update(self, t: float, distance_m: np.ndarray, held: np.ndarray) -> None:
        """``distance_m`` (N,) each drone's distance to its slot now (NaN: none); ``held`` (N,) bool."""
        known = np.isfinite(distance_m)
        improved = ~known | (distance_m < self.best - np.maximum(0.5, 0.02 * np.where(np.isfinite(self.best), self.best, 0)))
        self.best = np.where(improved, np.where(known, distance_m, np.inf), self.best)
        self.since = np.where(improved, t, self.since)
        self.held_steps = np.where(improved, 0, self.held_steps + held)
        self.steps = np.where(improved, 0, self.steps + 1)
        self.resolved += int((self.open & improved & known).sum())
        self.open &= ~improved
        stalled = (known & ~self.open & (t - self.since >= self.stall_s) & (distance_m > self.tolerance_m)
                   & (self.held_steps >= 0.5 * np.maximum(self.steps, 1)))
        for drone in np.nonzero(stalled)[0][: max(0, LISTED - len(self.episodes))]:
            self.episodes.append({"drone": int(drone), "from_s": round(float(self.since[drone]), 6),
                                  "distance_m": round(float(distance_m[drone]), 3)})
        self.count += int(stalled.sum())
        self.open |= stalled

    @property
    def stalled(self) -> np.ndarray:
        """(N,) bool: the drones stalled now (an episode begun and not yet ended by progress)."""
        return self.open

    def break_ties(self, accel, goal, goal_accel=None, turn_deg: float = TURN_DEG) -> np.ndarray:
        """The nominal commands (N, 3) m/s² with the stalled drones' turned sideways (:func:`sideways`),
        counted in the report."""
        self.tie_breaks += int((self.open & np.isfinite(goal).all(axis=1)).sum())
        return sideways(accel, goal, self.open, turn_deg, goal_accel=goal_accel)

    def report(self) -> dict:
        return {"stall_s": self.stall_s, "stalls": self.count, "resolved": self.resolved,
                "tie_break_drone_steps": self.tie_breaks, "stalled": self.episodes}


def sideways(accel, goal, stalled, turn_deg: float = TURN_DEG, goal_accel=None) -> np.ndarray:
    """The tie-break for stalled drones: the correction each one's law asks for, ``accel − a_slot``
    (its command (N, 3) m/s² less its slot's own acceleration ``goal_accel``, default 0), turned
    ``turn_deg`` to the right about the vertical (clockwise seen from above); the slot's acceleration
    and the vertical part stay. Every stalled drone turns the same way round its own path, so drones
    blocking each other head-on, or a ring crossing through its centre, pass one another as in a
    roundabout, while a drone whose slot flies on keeps flying with it. Only the nominal command
    changes: the filter still keeps every barrier, and the drone keeps the preference until it makes
    progress again (:class:`StallWatch`). ``goal`` (N, 3) m, each drone's slot: drones without one
    (NaN) are left alone."""
    stalled = np.asarray(stalled, bool) & np.isfinite(goal).all(axis=1)
    if not stalled.any():
        return accel
    base = np.zeros((int(stalled.sum()), 3)) if goal_accel is None else np.nan_to_num(
        np.asarray(goal_accel, float)[stalled])
    correction = np.asarray(accel, float)[stalled] - base
    turn = -np.radians(turn_deg)  # to the right: clockwise
    cos, sin = np.cos(turn), np.sin(turn)
    turned = np.column_stack([cos * correction[:, 0] - sin * correction[:, 1],
                              sin * correction[:, 0] + cos * correction[:, 1], correction[:, 2]])
    out = np.array(accel, float, copy=True)
    out[stalled] = base + turned
    return out


def describe(report: dict, timing: dict | None = None) -> list[str]:
    """The report's lines for ``swarmshape check`` (``timing``: ``summary.json["safety_filter_ms"]``)."""
    if not report or report.get("mode") != "barrier":
        mode = report.get("mode", "none") if report else "none"
        return [f"safety filter: {mode} (no barrier: nothing keeps drones apart or above the floor by construction)"]
    lines = [f"safety filter: barrier, a_b = {report['braking_authority_mps2']:.2f} m/s² in every direction, "
             f"floor {report['up_mps2']:.2f} m/s² up, leader within {report['leader_accel_mps2']:.2f} m/s², "
             f"{report['steps']} steps" + (f" ({timing['mean']:.2f} ms each)" if timing else "")]
    capt = report.get("capt_steps", 0)
    if report["guarantee"]:
        lines.append("  every step feasible: the barrier theorem holds for the whole run (swarmshape.safety.barrier)"
                     + (f", CAPT's proof for the {capt} steps of safe transitions whose precondition held" if capt else ""))
    else:
        lines.append(f"  NO GUARANTEE: {report['infeasible_steps']} steps with an infeasible drone "
                     f"({report['infeasible_drone_steps']} drone-steps), {report['violated_steps']} steps began "
                     "with a barrier violated")
        for item in report["infeasible"][:10]:
            lines.append(f"    t = {item['at_s']:.2f} s: {item['count']} drones infeasible, e.g. {item['drones'][:8]}")
        for item in report["violated"][:10]:
            lines.append(f"    t = {item['at_s']:.2f} s: violated pairs {item['pairs'][:5]}, walls {item['walls'][:5]}")
    stalls = report.get("stalls")
    if stalls is not None:
        lines.append(f"  stalls (no progress to the slot for {stalls['stall_s']:g} s while the filter held it): "
                     f"{stalls['stalls']}" + (f", {stalls['resolved']} resolved by the sideways tie-break "
                                              f"({stalls['tie_break_drone_steps']} drone-steps)"
                                              if stalls.get("stalls") and "resolved" in stalls else "")
                     + "".join(f"; drone {e['drone']} from t = {e['from_s']:.2f} s at "
                               f"{e['distance_m']:.1f} m" for e in stalls["stalled"][:5]))
    if report["given_pair_count"] or report["given_wall_count"]:
        lines.append(f"  given at the start (not caused): {report['given_pair_count']} pairs closer than the barrier "
                     f"allows, {report['given_wall_count']} drones past a wall; the filter brakes them apart first")
    return lines
