"""A show from a file or folder, whichever Skybrush form it has: ``.skyc``, zipped CSV, or a run.

* a ``.skyc`` (a ZIP holding ``show.json``): :func:`~swarmshape.shows.skyc_read.read_skyc`;
* a ZIP of Skybrush CSVs, or a folder of them: :func:`~swarmshape.shows.skybrush.read_skybrush`,
  each CSV row a keypoint, straight between rows (as Skybrush Studio imports them);
* a run folder (``summary.json`` and its trajectories): the recorded frames as keypoints, straight
  between frames — the show its Skybrush CSV export describes — a lost drone holding where it
  was lost.

Every problem is a :class:`~swarmshape.shows.keyframes.ShowFormatError` of one line.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from swarmshape.io import RunReadError, load_run
from swarmshape.shows.keyframes import Show, ShowFormatError, drone_names, make_show, show_from_frames
from swarmshape.shows.skybrush import read_skybrush
from swarmshape.shows.skyc_read import is_skyc, read_skyc

__all__ = ["load_show", "show_from_run", "show_keyframe"]


def show_from_run(run) -> Show:
    """The show a run (:class:`~swarmshape.io.RunFiles`) records: its frames, straight between."""
    return show_from_frames(drone_names(run.n_drones), run.time, run.position, run.alive)


def load_show(path) -> Show:
    """The show at ``path``.

    Parameters
    ----------
    path : path-like
        A ``.skyc``, a ZIP of Skybrush CSVs or a folder of them, or a run folder.

    Returns
    -------
    Show

    Raises
    ------
    ShowFormatError
        One line naming the file (and drone, row or keypoint) for anything unreadable.
    """
    path = Path(path)
    if not path.exists():
        raise ShowFormatError(f"{path}: no such file or folder")
    if path.is_dir() and (path / "summary.json").exists():
        try:
            return show_from_run(load_run(path))
        except RunReadError as error:
            raise ShowFormatError(str(error)) from None
    if path.is_file() and is_skyc(path):
        return read_skyc(path)
    if path.is_dir() or (path.is_file() and zipfile.is_zipfile(path)):
        tables = read_skybrush(path)
        try:
            return make_show(list(tables), [t for t, _, _ in tables.values()], [p for _, p, _ in tables.values()])
        except ShowFormatError as error:
            raise ShowFormatError(f"{path}: {error}") from None
    raise ShowFormatError(f"{path}: not a .skyc, a zipped Skybrush CSV show, a folder of CSVs or a run folder")


def show_keyframe(path, at_s: float | None = None) -> np.ndarray:
    """Every drone's position at one moment of the show at ``path`` (a shape designed in Skybrush
    Studio, as formation slots).

    Parameters
    ----------
    path : path-like
        As in :func:`load_show`.
    at_s : float, optional
        Show time, s; default each drone's first keypoint.

    Returns
    -------
    ndarray
        (M, 3) m, in the show's drone order.
    """
    show = load_show(path)
    if at_s is None:
        return np.asarray(show.position_m[show.offsets[:-1]], float)
    if not np.isfinite(at_s):
        raise ShowFormatError(f"--at: must be a finite time in seconds, got {at_s}")
    return show.positions_at([float(at_s)])[:, 0]
