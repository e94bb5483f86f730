"""Matplotlib figures from a SimResult (the only module that imports matplotlib)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pathlib import Path  # noqa: E402

from swarmshape.analysis import median_slot_distance, worst_slot_distance  # noqa: E402

__all__ = ["plot_trajectories", "plot_tracking_error", "plot_snapshots", "plot_formation_error",
           "plot_formations", "save_figures", "save_figure"]

_AXES = {"xy": (0, 1), "xz": (0, 2)}
TRACKS_SHOWN = 400  # above this many followers, an evenly spaced sample of tracks is drawn


def track_sample(n_drones: int) -> np.ndarray:
    """Followers whose tracks are drawn: all up to ``TRACKS_SHOWN``, else an even sample (sorted)."""
    followers = np.arange(1, n_drones)
    if followers.size <= TRACKS_SHOWN:
        return followers
    return np.unique(np.linspace(1, n_drones - 1, TRACKS_SHOWN).round().astype(int))


def _point_size(n_drones: int, small: float) -> float:
    """Marker size that keeps thousands of drones readable as a density."""
    return small if n_drones <= 2000 else max(0.2, small * 2000 / n_drones)


def plot_trajectories(result, plane: str = "xy", ax=None):
    """Every drone's path in the XOY or XOZ plane (an even sample of ``TRACKS_SHOWN`` above that
    many followers); the leader in black; every drone at the start (gray) and the end (red)."""
    ax = ax or plt.figure(figsize=(7, 6)).gca()
    a, b = _AXES[plane]
    n_drones = int(result.slot_of.shape[1])
    shown = track_sample(n_drones)
    tracks = np.asarray(result.position[:, shown])
    ax.plot(tracks[:, :, a], tracks[:, :, b], lw=0.4, alpha=0.6)
    leader_id = np.asarray(result.leader_id)
    leaders = np.unique(leader_id[leader_id >= 0])
    leader_tracks = np.asarray(result.position[:, leaders]) if leaders.size else np.empty((leader_id.size, 0, 3))
    frames = np.nonzero(leader_id >= 0)[0]
    leader_path = leader_tracks[frames, np.searchsorted(leaders, leader_id[frames])]
    ax.plot(leader_path[:, a], leader_path[:, b], "k.", ms=1.5, label="leader")
    first, last = np.asarray(result.position[0]), np.asarray(result.position[-1])
    ax.scatter(first[1:, a], first[1:, b], s=_point_size(n_drones, 4), c="gray", label="followers at t = 0")
    ax.scatter(last[:, a], last[:, b], s=_point_size(n_drones, 6), c="red", label=f"t = {result.time[-1]:.0f} s")
    ax.set_xlabel(f"{'xyz'[a]} (m)")
    ax.set_ylabel(f"{'xyz'[b]} (m)")
    sampled = "" if shown.size == n_drones - 1 else f" ({shown.size} of {n_drones - 1} tracks)"
    ax.set_title(f"{result.scenario.name}: trajectories{sampled}, {plane.upper()} plane")
    ax.legend(loc="best", fontsize=8)
    ax.set_aspect("equal", adjustable="datalim")
    return ax


def plot_tracking_error(result, drone: int | None = None, ax=None):
    """The paper's Figure 5: one follower's error to its slot on x, y, z over time."""
    drone = result.scenario.tracked_follower if drone is None else drone
    ax = ax or plt.figure(figsize=(7, 4)).gca()
    error = np.asarray(result.position[:, drone], float) - np.asarray(result.slot_position[:, drone], float)
    for axis, name in enumerate("xyz"):
        ax.plot(result.time, error[:, axis], label=f"{name} error")
    tol = result.scenario.tolerance_m
    ax.axhspan(-tol, tol, color="green", alpha=0.15, label=f"±{tol:g} m tolerance")
    return _time_axes(ax, result, "position - slot (m)", f"follower {drone}: error to its slot")


def _time_axes(ax, result, ylabel, title):
    """Phase starts as dashed lines, time on x, labels and legend."""
    for _, start in result.phases[1:]:
        ax.axvline(start, color="k", ls="--", lw=0.6)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    return ax


def plot_snapshots(result, times, plane: str = "xy"):
    """Formation snapshots in the leader's frame (m relative to the leader) at the given times."""
    fig, axes = plt.subplots(1, len(times), figsize=(4.5 * len(times), 4.2), squeeze=False)
    a, b = _AXES[plane]
    for ax, t in zip(axes[0], times):
        k = int(np.argmin(np.abs(result.time - t)))
        leader = max(int(result.leader_id[k]), 0)
        position = np.asarray(result.position[k], float)
        relative = position - position[leader]
        slots = np.asarray(result.slot_position[k], float) - position[leader]
        flying = np.asarray(result.alive[k]).copy()
        flying[leader] = False
        n_drones = flying.size
        ax.scatter(slots[flying, a], slots[flying, b], s=_point_size(n_drones, 18), facecolors="none",
                   edgecolors="gray", linewidths=0.5 if n_drones > 2000 else 1.0, label="slots")
        ax.scatter(relative[flying, a], relative[flying, b], s=_point_size(n_drones, 5), c="tab:blue", label="followers")
        ax.scatter([0], [0], s=30, c="k", marker="^", label="leader")
        ax.set_title(f"t = {result.time[k]:.1f} s ({result.formation_names[result.formation_index[k]]})")
        ax.set_xlabel(f"{'xyz'[a]} - leader (m)")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0][0].set_ylabel(f"{'xyz'[b]} - leader (m)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_formation_error(result, ax=None):
    """Followers' distance to their slots over time (max and median, log scale), faults marked."""
    ax = ax or plt.figure(figsize=(7, 4)).gca()
    worst, median = worst_slot_distance(result), median_slot_distance(result)
    ax.semilogy(result.time, np.maximum(worst, 1e-3), label="max over followers")
    ax.semilogy(result.time, np.maximum(median, 1e-3), label="median")
    ax.axhline(result.scenario.tolerance_m, color="green", ls=":", label=f"tolerance {result.scenario.tolerance_m:g} m")
    for fault in result.faults:
        label = f"lost {len(fault['lost'])}" if fault["lost"] else f"drone {fault['new_leader']} leads"
        ax.axvline(fault["at_s"], color="red", lw=0.8)
        ax.annotate(label, (fault["at_s"], ax.get_ylim()[1]), fontsize=7, rotation=90, va="top", ha="right", color="red")
    return _time_axes(ax, result, "distance to slot (m)", f"{result.scenario.name}: formation error")


def plot_formations(formations, plane: str = "xy"):
    """Every template's slots (formation frame) side by side; ``formations`` is a list of Formation."""
    fig, axes = plt.subplots(2, len(formations), figsize=(3.6 * len(formations), 6.5), squeeze=False)
    for col, formation in enumerate(formations):
        for row, (a, b) in enumerate([(0, 1), (0, 2)]):
            ax = axes[row][col]
            ax.scatter(formation.offsets[:, a], formation.offsets[:, b], s=6, c=formation.offsets[:, 2], cmap="viridis")
            ax.scatter([0], [0], c="k", marker="^", s=30)
            ax.set_title(f"{formation.name} ({formation.n_slots} slots), {'xyz'[a]}{'xyz'[b]}", fontsize=9)
            ax.set_aspect("equal", adjustable="datalim")
    fig.tight_layout()
    return fig


def save_figures(result, out_dir) -> list:
    """The paper's figures as PNG: XOY and XOZ trajectories, the tracked error, snapshots if reconfigured."""
    from pathlib import Path

    out_dir = Path(out_dir)
    written = []
    for plane in ("xy", "xz"):
        ax = plot_trajectories(result, plane)
        written.append(save_figure(ax.figure, out_dir / f"trajectories_{plane}.png"))
    written.append(save_figure(plot_tracking_error(result).figure, out_dir / "tracking_error.png"))
    written.append(save_figure(plot_formation_error(result).figure, out_dir / "formation_error.png"))
    starts = sorted({start for _, start in result.phases[1:]})
    if len(starts) == 1:  # the paper's Figure 7: before, at and after the switch, and the end
        switch = starts[0]
        fig = plot_snapshots(result, [max(switch - 1.0, 0.0), switch, switch + 3.0, result.time[-1]])
        written.append(save_figure(fig, out_dir / "snapshots.png"))
    elif starts:  # a show: each shape just before the next begins, and the last one
        fig = plot_snapshots(result, [max(start - 0.5, 0.0) for start in starts[:5]] + [result.time[-1]])
        written.append(save_figure(fig, out_dir / "snapshots.png"))
    return written


def save_figure(fig, path) -> Path:
    """Write ``fig`` as a PNG to ``path`` (atomically) and close it; returns ``path``."""
    from swarmshape.io import write_atomic

    write_atomic(path, lambda h: fig.savefig(h, format="png", dpi=110))
    plt.close(fig)
    return path
