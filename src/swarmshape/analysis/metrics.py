"""Pure functions of a :class:`~swarmshape.sim.loop.SimResult`: errors, convergence, the summary.

Every figure is computed over blocks of frames (:func:`frame_blocks`), so a streamed 16,000-drone
recording is read a few megabytes at a time, never loaded whole; an in-memory run of the paper's
size is one block, computed exactly as before.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["slot_error", "frame_blocks", "worst_slot_distance", "median_slot_distance", "settle_time",
           "phase_metrics", "tracked_follower", "summarize"]

BLOCK_VALUES = 1 << 22  # values per block of frames (32 MB of float64)


def frame_blocks(result, values_per_frame: int | None = None):
    """Slices of frame indices covering the run, each holding at most ``BLOCK_VALUES`` values."""
    n_frames = int(result.time.shape[0])
    per_frame = values_per_frame or max(1, int(result.slot_distance.shape[1]) * 3)
    size = max(1, BLOCK_VALUES // per_frame)
    return [slice(start, min(start + size, n_frames)) for start in range(0, n_frames, size)] or [slice(0, 0)]


def worst_slot_distance(result) -> np.ndarray:
    """(T,) — m: the largest distance of a drone to its slot per frame (0 when no drone has one)."""
    parts = []
    for block in frame_blocks(result):
        distance = np.asarray(result.slot_distance[block], dtype=float)
        parts.append(np.where(np.isnan(distance), 0.0, distance).max(axis=1, initial=0.0))
    return np.concatenate(parts)


def median_slot_distance(result) -> np.ndarray:
    """(T,) — m: the median distance to the slot over the drones with one (NaN: none)."""
    parts = []
    for block in frame_blocks(result):
        distance = np.asarray(result.slot_distance[block], dtype=float)
        with np.errstate(all="ignore"):
            parts.append(np.full(distance.shape[0], np.nan) if distance.shape[1] == 0 or np.isnan(distance).all()
                         else _nanmedian_rows(distance))
    return np.concatenate(parts)


def _nanmedian_rows(distance):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(distance, axis=1)


def slot_error(result) -> np.ndarray:
    """(T, N, 3) — m, world frame: each drone's position minus its slot's (NaN without a slot).
    Loads the whole history: for small runs and tests; the metrics below read blocks."""
    return np.asarray(result.position) - np.asarray(result.slot_position)


def settle_time(time: np.ndarray, error: np.ndarray, tolerance: float) -> float | None:
    """Time (from ``time[0]``) after which ``|error| <= tolerance`` for the rest of the series.

    ``error`` is (T,) or (T, K) (then every column must be within tolerance); NaN counts as
    outside. Returns ``None`` when the last sample is still outside, 0.0 when it never left.
    """
    magnitude = np.abs(error) if error.ndim == 1 else np.abs(error).max(axis=1)
    outside = ~(magnitude <= tolerance)
    if not outside.any():
        return 0.0
    last = int(np.nonzero(outside)[0][-1])
    if last == time.size - 1:
        return None
    return float(time[last + 1] - time[0])


def phase_metrics(result) -> list[dict]:
    """One dict per formation phase: ``formation, start_s, assembled_s, max_error_after_assembly_m``."""
    tolerance = result.scenario.tolerance_m
    worst_all = worst_slot_distance(result)
    phases = []
    for k, (name, start) in enumerate(result.phases):
        end = result.phases[k + 1][1] if k + 1 < len(result.phases) else math.inf
        frames = np.nonzero((result.time >= start - 1e-9) & (result.time < end - 1e-9))[0]
        if frames.size == 0:
            continue
        worst = worst_all[frames]
        assembled = settle_time(result.time[frames], worst, tolerance)
        after = worst[result.time[frames] - result.time[frames[0]] >= assembled - 1e-9] if assembled is not None else []
        phases.append({
            "formation": name,
            "start_s": round(float(start), 6),
            "assembled_s": None if assembled is None else round(assembled, 6),
            "max_error_after_assembly_m": None if assembled is None else float(np.max(after)),
            "final_max_error_m": float(worst[-1]),
        })
    return phases


def tracked_follower(result) -> dict:
    """The paper's Figure 5: one follower's error per axis, within the first phase."""
    drone = result.scenario.tracked_follower
    end = result.phases[1][1] if len(result.phases) > 1 else math.inf
    frames = np.asarray(result.time) < end - 1e-9
    error = (np.asarray(result.position[:, drone], dtype=float) - np.asarray(result.slot_position[:, drone], dtype=float))[frames]
    convergence = [settle_time(result.time[frames], error[:, axis], result.scenario.tolerance_m) for axis in range(3)]
    return {
        "id": int(drone),
        "initial_error_m": [float(x) for x in error[0]],
        "convergence_s": [None if c is None else round(c, 6) for c in convergence],
    }


def fault_recovery(result, phases: list[dict]) -> list[dict]:
    """Each fault with its recovery time: the ``assembled_s`` of the phase it started."""
    by_start = {p["start_s"]: p for p in phases}

    def assembled(at_s):
        phase = by_start.get(round(float(at_s), 6))
        return None if phase is None else phase["assembled_s"]

    out = []
    for k, fault in enumerate(result.faults):
        recovery = assembled(fault["at_s"])
        if fault["leader_lost"]:  # recovered once the re-formed swarm around the new leader is assembled
            promotion = next((f for f in result.faults[k + 1:] if f["new_leader"] is not None), None)
            after = None if promotion is None else assembled(promotion["at_s"])
            recovery = None if after is None else promotion["at_s"] - fault["at_s"] + after
        out.append({**fault, "recovery_s": recovery})
    return out


def steady_error(result, phases: list[dict]) -> dict:
    """Followers' distance to their slots (m) after the first phase assembled: mean, p95, max."""
    first = phases[0]["assembled_s"] if phases else None
    after = np.asarray(result.time) >= (first if first is not None else 0.0) + (phases[0]["start_s"] if phases else 0.0)
    blocks = [b for b in frame_blocks(result) if after[b].any()]

    def values(block):
        distance = np.asarray(result.slot_distance[block], dtype=float)[after[block]]
        return distance[~np.isnan(distance)]

    if len(blocks) == 1:  # the whole selection fits one block: exactly numpy's figures
        v = values(blocks[0])
        if v.size == 0:
            return {"mean_m": None, "p95_m": None, "max_m": None}
        return {"mean_m": float(v.mean()), "p95_m": float(np.percentile(v, 95)), "max_m": float(v.max())}
    count, total, low, high = 0, 0.0, math.inf, -math.inf
    for block in blocks:
        v = values(block)
        if v.size:
            count, total = count + v.size, total + float(v.sum())
            low, high = min(low, float(v.min())), max(high, float(v.max()))
    if count == 0:
        return {"mean_m": None, "p95_m": None, "max_m": None}
    return {"mean_m": total / count, "p95_m": _percentile_blocks(blocks, values, count, low, high, 95),
            "max_m": high}


def _percentile_blocks(blocks, values, count, low, high, q):
    """numpy's (linear) ``q``-th percentile of values spread over blocks, exactly, in two passes:
    a histogram finds the bins holding the two ranks needed, then only those values are kept."""
    position = (count - 1) * q / 100
    ranks = sorted({int(math.floor(position)), int(math.ceil(position))})
    edges = np.linspace(low, high, 4097) if high > low else np.array([low, low + 1.0])
    counts = sum(np.histogram(values(b), bins=edges)[0] for b in blocks)
    before = np.concatenate([[0], np.cumsum(counts)])
    picked = {}
    for rank in ranks:
        k = int(np.searchsorted(before, rank, side="right")) - 1
        lo_edge, hi_edge = edges[k], edges[k + 1]
        last = k == len(counts) - 1
        inside = np.sort(np.concatenate([v[(v >= lo_edge) & ((v <= hi_edge) if last else (v < hi_edge))]
                                         for v in map(values, blocks)]))
        picked[rank] = float(inside[rank - before[k]])
    below, above = picked[ranks[0]], picked[ranks[-1]]
    return below + (above - below) * (position - math.floor(position))


def summarize(result) -> dict:
    """The ``summary.json`` contract of ``swarmshape run``."""
    s = result.scenario
    solve_ms = result.assignment_solve_s * 1e3
    phases = phase_metrics(result)
    safety = result.safety
    return {
        "scenario": s.name,
        "completed": bool(result.completed),
        "stop_reason": result.stop_reason,
        "seed": s.seed,
        "n_drones": s.swarm.n_drones,
        "duration_s": s.duration_s,
        "dt_s": s.dt_s,
        "control_period_s": s.control_period_s,
        "tolerance_m": s.tolerance_m,
        "control_law": s.control.law,
        "objective": s.assignment.objective,
        "transform": s.assignment.transform,
        "assignment_policy": s.assignment.policy,
        "leader_arrival_s": round(result.leader_plan.arrival_s, 6),
        "phases": phases,
        "tracked_follower": tracked_follower(result),
        "formation_error_after_assembly": steady_error(result, phases),
        "min_separation_m": float(safety["min_separation_m"]),
        "min_separation_at_s": round(float(safety["min_separation_at_s"]), 6),
        "safety_distance_m": s.safety_distance_m,
        "close_pairs": int(result.close_pairs.shape[0]),
        "safety": safety,
        "safety_filter": result.safety_filter,
        "safety_filter_ms": result.safety_filter_ms,
        "faults": fault_recovery(result, phases),
        "transitions": result.transitions,
        "reassignments": int(result.slot_changes.shape[0]),
        "assignment_solves": int(solve_ms.size),
        "assignment_solve_ms": {"mean": float(solve_ms.mean()) if solve_ms.size else 0.0,
                                "median": float(np.median(solve_ms)) if solve_ms.size else 0.0,
                                "max": float(solve_ms.max()) if solve_ms.size else 0.0},
        "total_path_length_m": float(result.path_length_m[1:].sum()),
        "max_path_length_m": float(result.path_length_m[1:].max()),
        "actuators": result.actuators,
        "max_thrust_n": _max_norm(result, result.thrust),
        "max_speed_mps": float(safety["max_speed"]["value_mps"]),
        "wall_time_s": round(float(result.wall_time_s), 3),
    }


def _max_norm(result, vectors) -> float:
    """Largest ``|v|`` over every frame and drone of a (T, N, 3) history (0 for an empty run)."""
    best = 0.0
    for block in frame_blocks(result):
        chunk = np.asarray(vectors[block], dtype=float)
        if chunk.size:
            best = max(best, float(np.linalg.norm(chunk, axis=2).max()))
    return best
