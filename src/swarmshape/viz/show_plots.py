"""Validation plots of a show as one PDF: the ``plot`` output of ``operations/render``.

Skybrush Studio for Blender asks for them with ``{"format": "plot", "parameters": {"plots":
"stats,pos,vel,drift,nn", "fps": 4, "single_file": true}}``. Pages, in the order asked:

* ``stats`` — the continuous-time check's report (:func:`~swarmshape.shows.check_show`: the judge;
  the plots below are drawn from samples and only show where to look);
* ``pos`` — x, y and altitude over time: every drone up to :data:`LINES_UP_TO` drones, else the
  swarm's lowest, mean and highest value per sample;
* ``vel`` — horizontal speed and vertical velocity from the samples (differences at ``fps``),
  fastest drone and mean per sample, with the validation limits;
* ``nn`` — the distance from each sample's closest pair and the mean nearest-neighbour
  distance, with the minimum distance; ``nnall`` — each drone's nearest-neighbour distance (up to
  :data:`LINES_UP_TO` drones; beyond, its 1 %, 10 % and 50 % points per sample);
* ``indiv`` — one page per drone (position and speed), for the first :data:`INDIVIDUAL_UP_TO`;
* ``drift`` — not drawn: Skybrush's projected-drift model is not published; its page says so.

Cues (``settings.cues``) are drawn as vertical lines. Samples are taken in blocks of time, so
memory stays at a few blocks of ``(N, T, 3)`` whatever the show's length.
"""

from __future__ import annotations

import io

import numpy as np

__all__ = ["PLOTS", "validation_plots", "LINES_UP_TO", "INDIVIDUAL_UP_TO"]

PLOTS = ("stats", "pos", "vel", "drift", "nn", "nnall", "indiv")
LINES_UP_TO = 50
INDIVIDUAL_UP_TO = 100
_TIMES_PER_BLOCK = 32


def _parse_plots(plots) -> list[str]:
    names = plots.split(",") if isinstance(plots, str) else plots
    if not isinstance(names, (list, tuple)) or not all(isinstance(name, str) for name in names):
        raise ValueError(f"parameters.plots: must be a comma-separated string of plot names, got {plots!r}")
    names = [name.strip() for name in names if name.strip()]
    unknown = [name for name in names if name not in PLOTS]
    if unknown:
        raise ValueError(f"parameters.plots: {unknown[0]!r} is not a plot (known: {', '.join(PLOTS)})")
    return names or ["stats"]


def sample_times(show, fps: float) -> np.ndarray:
    """Sample times from the show's start to its end (and at the end), s."""
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (0 < fps <= 100):
        raise ValueError(f"parameters.fps: must be a number in (0, 100], got {fps!r}")
    times = np.arange(show.start_s, show.end_s + 1e-9, 1.0 / fps)
    return times if times[-1] >= show.end_s - 1e-9 else np.append(times, show.end_s)


def swarm_series(show, times: np.ndarray, keep: int) -> dict:
    """Per sample: lowest/mean/highest x, y, z; fastest and mean horizontal speed, highest and
    lowest vertical velocity (differences between samples, m/s); closest pair and mean
    nearest-neighbour distance (m); and the first ``keep`` drones' positions and nearest distances."""
    from scipy.spatial import cKDTree

    n, count = show.n_drones, times.size
    out = {name: np.full((count, 3), np.nan) for name in ("low", "mean", "high")}
    out.update({name: np.full(count, np.nan) for name in ("speed_max", "speed_mean", "up_max", "down_max",
                                                          "closest", "nearest_mean")})
    out["nearest_quantiles"] = np.full((count, 3), np.nan)
    out["kept_position"] = np.full((min(keep, n), count, 3), np.nan)
    out["kept_nearest"] = np.full((min(keep, n), count), np.nan)
    previous = None
    for lo in range(0, count, _TIMES_PER_BLOCK):
        block = np.arange(lo, min(lo + _TIMES_PER_BLOCK, count))
        positions = show.positions_at(times[block])  # (N, T, 3)
        out["low"][block], out["high"][block] = positions.min(axis=0), positions.max(axis=0)
        out["mean"][block] = positions.mean(axis=0)
        out["kept_position"][:, block] = positions[:keep]
        chain = positions if previous is None else np.concatenate([previous, positions], axis=1)
        step_times = times[block] if previous is None else np.concatenate([[times[lo - 1]], times[block]])
        if chain.shape[1] > 1:
            velocity = np.diff(chain, axis=1) / np.diff(step_times)[None, :, None]
            at = block[-velocity.shape[1]:]
            horizontal = np.hypot(velocity[..., 0], velocity[..., 1])
            out["speed_max"][at], out["speed_mean"][at] = horizontal.max(axis=0), horizontal.mean(axis=0)
            out["up_max"][at], out["down_max"][at] = velocity[..., 2].max(axis=0), velocity[..., 2].min(axis=0)
        previous = positions[:, -1:]
        if n > 1:
            for k, t in enumerate(block):
                nearest = cKDTree(positions[:, k]).query(positions[:, k], k=2, workers=-1)[0][:, 1]
                out["closest"][t], out["nearest_mean"][t] = nearest.min(), nearest.mean()
                out["nearest_quantiles"][t] = np.quantile(nearest, [0.01, 0.1, 0.5])
                out["kept_nearest"][:, t] = nearest[:keep]
    return out


def _cues(axis, cues):
    for t in cues:
        axis.axvline(t, color="0.6", linewidth=0.6, linestyle=":")


def _text_page(pdf, title, lines):
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(8.27, 11.69))
    figure.text(0.06, 0.96, title, fontsize=14, weight="bold", va="top")
    figure.text(0.06, 0.92, "\n".join(lines), fontsize=8, va="top", family="monospace", wrap=True)
    pdf.savefig(figure)
    plt.close(figure)


def _pos_page(pdf, times, series, cues, lines):
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(3, 1, figsize=(11.69, 8.27), sharex=True)
    for k, (axis, label) in enumerate(zip(axes, ("x, m", "y, m", "altitude z, m"))):
        if lines:
            axis.plot(times, series["kept_position"][:, :, k].T, linewidth=0.5)
        else:
            axis.fill_between(times, series["low"][:, k], series["high"][:, k], color="C0", alpha=0.25,
                              label="lowest to highest drone")
            axis.plot(times, series["mean"][:, k], color="C0", linewidth=0.8, label="mean")
            axis.legend(loc="upper right", fontsize=7)
        axis.set_ylabel(label)
        _cues(axis, cues)
    axes[-1].set_xlabel("time, s")
    figure.suptitle("Positions")
    pdf.savefig(figure)
    plt.close(figure)


def _vel_page(pdf, times, series, limits, cues):
    import matplotlib.pyplot as plt

    figure, (top, bottom) = plt.subplots(2, 1, figsize=(11.69, 8.27), sharex=True)
    top.plot(times, series["speed_max"], label="fastest drone", color="C3", linewidth=0.8)
    top.plot(times, series["speed_mean"], label="mean", color="C0", linewidth=0.8)
    top.axhline(limits.max_velocity_xy_mps, color="k", linestyle="--", linewidth=0.8, label="limit")
    top.set_ylabel("horizontal speed, m/s")
    bottom.plot(times, series["up_max"], label="fastest up", color="C3", linewidth=0.8)
    bottom.plot(times, series["down_max"], label="fastest down", color="C2", linewidth=0.8)
    bottom.axhline(limits.up_mps, color="k", linestyle="--", linewidth=0.8, label="limits")
    bottom.axhline(-limits.max_velocity_z_mps, color="k", linestyle="--", linewidth=0.8)
    bottom.set_ylabel("vertical velocity, m/s")
    bottom.set_xlabel("time, s")
    for axis in (top, bottom):
        axis.legend(loc="upper right", fontsize=7)
        _cues(axis, cues)
    figure.suptitle("Velocities (differences between samples)")
    pdf.savefig(figure)
    plt.close(figure)


def _nn_page(pdf, times, series, limits, cues, every_drone, lines):
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(11.69, 8.27))
    if every_drone and lines:
        axis.plot(times, series["kept_nearest"].T, linewidth=0.5)
    elif every_drone:
        for q, label in enumerate(("1 % of drones", "10 %", "50 %")):
            axis.plot(times, series["nearest_quantiles"][:, q], linewidth=0.8, label=f"nearest neighbour, {label}")
    else:
        axis.plot(times, series["closest"], color="C3", linewidth=0.8, label="closest pair")
        axis.plot(times, series["nearest_mean"], color="C0", linewidth=0.8, label="mean nearest neighbour")
    axis.axhline(limits.min_distance_m, color="k", linestyle="--", linewidth=0.8, label="minimum distance")
    axis.set_xlabel("time, s")
    axis.set_ylabel("distance, m")
    axis.legend(loc="upper right", fontsize=7)
    _cues(axis, cues)
    figure.suptitle("Nearest neighbours (at the samples; the check is continuous)")
    pdf.savefig(figure)
    plt.close(figure)


def _individual_pages(pdf, show, times, series, cues):
    import matplotlib.pyplot as plt

    for i in range(series["kept_position"].shape[0]):
        position = series["kept_position"][i]
        figure, (top, bottom) = plt.subplots(2, 1, figsize=(11.69, 8.27), sharex=True)
        for k, label in enumerate("xyz"):
            top.plot(times, position[:, k], linewidth=0.8, label=label)
        top.set_ylabel("position, m")
        top.legend(loc="upper right", fontsize=7)
        speed = np.linalg.norm(np.diff(position, axis=0), axis=1) / np.diff(times) if times.size > 1 else []
        bottom.plot(times[1:], speed, linewidth=0.8)
        bottom.set_ylabel("speed, m/s")
        bottom.set_xlabel("time, s")
        for axis in (top, bottom):
            _cues(axis, cues)
        figure.suptitle(show.names[i])
        pdf.savefig(figure)
        plt.close(figure)


def validation_plots(render, check, plots="stats,pos,vel,drift,nn", fps: float = 4.0) -> bytes:
    """The PDF (bytes) of ``plots`` (names of :data:`PLOTS`, comma-separated) of the
    :class:`~swarmshape.shows.render.RenderShow` ``render``, with ``check`` its
    :class:`~swarmshape.shows.show_check.ShowCheck`, sampled at ``fps`` per second.

    Raises
    ------
    ValueError
        An unknown plot name or an ``fps`` outside (0, 100] (one line, naming the parameter).
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_pdf import PdfPages

    names = _parse_plots(plots)
    show = render.show
    times = sample_times(show, fps)
    lines = show.n_drones <= LINES_UP_TO
    keep = INDIVIDUAL_UP_TO if "indiv" in names else (LINES_UP_TO if lines else 1)
    series = swarm_series(show, times, keep)
    cues = [float(t) for t in _cue_times(render.cues)]
    buffer = io.BytesIO()
    with PdfPages(buffer, metadata={"Creator": "swarmshape", "CreationDate": None}) as pdf:
        for name in names:
            if name == "stats":
                notes = [f"samples: {times.size} at {fps:g} per second; plots: {', '.join(names)}"]
                if "indiv" in names and show.n_drones > INDIVIDUAL_UP_TO:
                    notes.append(f"indiv: the first {INDIVIDUAL_UP_TO} of {show.n_drones} drones are drawn")
                _text_page(pdf, "Show check (continuous time)", check.lines(listed=20) + [""] + notes)
            elif name == "pos":
                _pos_page(pdf, times, series, cues, lines)
            elif name == "vel":
                _vel_page(pdf, times, series, check.limits, cues)
            elif name in ("nn", "nnall"):
                _nn_page(pdf, times, series, check.limits, cues, name == "nnall", lines)
            elif name == "indiv":
                _individual_pages(pdf, show, times, series, cues)
            else:
                _text_page(pdf, "Projected drift", ["not drawn by swarmshape: Skybrush's projected-drift model "
                                                    "is not published, and a guess would look like a check"])
    return buffer.getvalue()


def _cue_times(cues) -> list:
    """The times (s) of the show's cues, as the plugin sends them (``{"items": [{"time": ...}]}``)."""
    if not isinstance(cues, dict):
        return []
    items = cues.get("items", [])
    return [item["time"] for item in items if isinstance(item, dict)
            and isinstance(item.get("time"), (int, float)) and not isinstance(item.get("time"), bool)]
