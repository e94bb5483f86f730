"""``swarmshape animate RUN_DIR --out run.mp4`` (or ``.gif``): the run as a video for papers and slides.

Three panels per frame — the 3-D view and the XOY and XOZ planes — with the time stamp and the
active formation in the title; leader orange, followers blue, lost drones gray, slots as faint
rings. Rendered with matplotlib; MP4 through the ffmpeg that ``imageio-ffmpeg`` ships (no system
ffmpeg needed), GIF through Pillow. At thousands of drones the points shrink and turn
translucent so the shape reads as a density. Axes are fixed to the run's bounding box (or, for a
swarm much smaller than its flight, to a box around the leader that moves with it).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from swarmshape.io import load_run  # noqa: E402

__all__ = ["animate", "AnimationError"]

COLOURS = {"leader": "#e8730c", "follower": "#1f5fb4", "lost": "#999999"}


class AnimationError(ValueError):
    """Bad animation arguments or an unusable output path (one line)."""


def _frames(n_frames: int, fps: float, speed: float, times) -> np.ndarray:
    """Recorded frames to show so that the video runs ``speed`` × real time at ``fps``."""
    duration = float(times[-1] - times[0]) if n_frames > 1 else 0.0
    count = max(1, int(round(duration / speed * fps)) + 1)
    wanted = times[0] + np.arange(count) * speed / fps
    return np.unique(np.clip(np.searchsorted(times, wanted - 1e-9), 0, n_frames - 1))


def _style(n_drones: int):
    size = 6.0 if n_drones <= 500 else max(0.3, 6.0 * 500 / n_drones)
    alpha = 1.0 if n_drones <= 2000 else 0.5
    return size, alpha


def animate(run_dir, out, *, fps: float = 20.0, speed: float = 1.0, dpi: int = 100, progress=True) -> Path:
    """Write the animation of the run in ``run_dir`` to ``out`` (.mp4 or .gif); returns the path."""
    out = Path(out)
    if out.suffix.lower() not in (".mp4", ".gif"):
        raise AnimationError(f"--out: {out.name}: the video must end in .mp4 or .gif")
    if not (fps > 0 and np.isfinite(fps)) or not (speed > 0 and np.isfinite(speed)):
        raise AnimationError(f"--fps / --speed: must be positive numbers, got {fps}, {speed}")
    run = load_run(run_dir)
    frames = _frames(run.n_frames, fps, speed, run.time)
    size, alpha = _style(run.n_drones)
    figure = plt.figure(figsize=(12, 4.6))
    view3d = figure.add_subplot(1, 3, 1, projection="3d")
    planes = [figure.add_subplot(1, 3, 2), figure.add_subplot(1, 3, 3)]
    low, high, radius = _bounds(run)
    first = np.asarray(run.position[0], float)
    scatter3d = view3d.scatter(*first.T, s=size, alpha=alpha, depthshade=False)
    ghosts = [ax.scatter([], [], s=size * 3, facecolors="none", edgecolors="#bbbbbb", linewidths=0.5) for ax in planes]
    dots = [ax.scatter([], [], s=size, alpha=alpha) for ax in planes]
    for ax, (a, b) in zip(planes, [(0, 1), (0, 2)]):
        ax.set_xlabel(f"{'xyz'[a]} (m)")
        ax.set_ylabel(f"{'xyz'[b]} (m)")
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"{('XOY', 'XOZ')[b - 1]} plane", fontsize=9)
    view3d.set_xlabel("x (m)")
    view3d.set_ylabel("y (m)")
    view3d.set_zlabel("z (m)")
    title = figure.suptitle("")
    figure.tight_layout(rect=(0, 0, 1, 0.92))
    writer = _writer(out, fps)
    alive = np.asarray(run.alive)
    from tqdm import tqdm

    out.parent.mkdir(parents=True, exist_ok=True)
    with writer.saving(figure, str(out), dpi):
        for k in tqdm(frames, desc=f"animate {out.name}", unit="frame", disable=not progress):
            position = np.asarray(run.position[k], float)
            slots = np.asarray(run.slot_position[k], float)
            leader = int(run.leader_id[k])
            colours = np.where(alive[k], COLOURS["follower"], COLOURS["lost"]).astype(object)
            if leader >= 0:
                colours[leader] = COLOURS["leader"]
            centre = position[max(leader, 0)] if low is None else None
            scatter3d._offsets3d = (position[:, 0], position[:, 1], position[:, 2])
            scatter3d.set_color(colours)
            for ax, ghost, dot, (a, b) in zip(planes, ghosts, dots, [(0, 1), (0, 2)]):
                has_slot = np.isfinite(slots[:, a])
                ghost.set_offsets(slots[has_slot][:, [a, b]])
                dot.set_offsets(position[:, [a, b]])
                dot.set_color(colours)
                _limits(ax, a, b, low, high, centre, radius)
            _limits3d(view3d, low, high, centre, radius)
            name = run.formation_names[run.formation_index[k]] if run.formation_names else ""
            title.set_text(f"{run.summary.get('scenario', '')}  ·  t = {run.time[k]:6.1f} s  ·  {name}  ·  "
                           f"{int(alive[k].sum())} drones")
            writer.grab_frame()
    plt.close(figure)
    return out


def _writer(out: Path, fps: float):
    from matplotlib import animation

    if out.suffix.lower() == ".gif":
        return animation.PillowWriter(fps=fps)
    import imageio_ffmpeg

    matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
    return animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])


def _bounds(run):
    """The run's box (m), or None when the swarm is small against its flight (then follow the leader)."""
    from swarmshape.viz.viewer import quantisation, swarm_radius

    low, step = quantisation(run)
    high = low + 65534 * step
    radius = swarm_radius(run)
    if 8 * radius < float((high - low).max()):
        return None, None, radius
    pad = 0.05 * (high - low) + 1.0
    return low - pad, high + pad, radius


def _limits(ax, a, b, low, high, centre, radius):
    if low is None:
        r = 1.3 * radius
        ax.set_xlim(centre[a] - r, centre[a] + r)
        ax.set_ylim(centre[b] - r, centre[b] + r)
    else:
        ax.set_xlim(low[a], high[a])
        ax.set_ylim(low[b], high[b])


def _limits3d(ax, low, high, centre, radius):
    if low is None:
        r = 1.3 * radius
        low, high = centre - r, centre + r
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_zlim(low[2], high[2])
