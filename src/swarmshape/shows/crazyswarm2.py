"""A run as a Crazyswarm2 show, checked against the Crazyflie before anything is written.

:func:`export_crazyswarm2` scales the run into a room (:func:`~swarmshape.shows.crazyflie.room_transform`),
fits each drone's path with piecewise 7th-order polynomials (:func:`~swarmshape.shows.crazyflie.fit_poly7`),
checks the fitted polynomials — what the Crazyflie's high-level commander flies — against
:class:`CrazyflieLimits` (:func:`check_flights`), and writes one ``cf_NNN.csv`` per drone, each
atomically, only when the check passes (or ``force=True``). A refused show raises
:class:`CrazyflieLimitError` and leaves nothing on disk.

The check itself is :mod:`~swarmshape.shows.crazyflie_check`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from swarmshape.io import write_atomic
from swarmshape.shows.crazyflie import CRAZYFLIE_MAX_PIECES, HEADER, fit_poly7, room_transform, run_bounding_box
from swarmshape.shows.crazyflie_check import (CRAZYFLIE_LIMITS, GRID_PER_SAMPLE, CrazyflieLimits, FlightCheck,
                                              check_flights)

# the check this export runs is importable from here too, where it was written first
__all__ = ["Crazyswarm2Report", "CrazyflieLimitError", "export_crazyswarm2", "CRAZYFLIE_LIMITS", "GRID_PER_SAMPLE",
           "CrazyflieLimits", "FlightCheck", "check_flights"]


@dataclass(frozen=True)
class Crazyswarm2Report:
    """What :func:`export_crazyswarm2` wrote (``written``) or would write to ``out_dir``: the number
    of ``trajectories``, pieces per drone ``pieces_min``..``pieces_max``, the largest deviation of the
    polynomials from the scaled path (m) and its limit, ``over_memory`` drones needing more than the
    Crazyflie's ~30 pieces, and the ``check``."""

    out_dir: Path
    written: bool
    scale: float
    trajectories: int
    pieces_min: int
    pieces_max: int
    max_deviation_m: float
    deviation_limit_m: float
    over_memory: int
    check: FlightCheck

    def lines(self) -> list[str]:
        """The report as the CLI prints it: what was (or would be) written, the limits, the numbers."""
        verb = "wrote" if self.written else "would write"
        fit = (f"{verb} {self.trajectories} trajectories to {self.out_dir}: pieces per drone "
               f"{self.pieces_min}-{self.pieces_max}, max deviation {self.max_deviation_m * 100:.2f} cm "
               f"(limit {self.deviation_limit_m * 100:g} cm)")
        if self.over_memory:
            fit += (f"; {self.over_memory} need more than the Crazyflie's ~{CRAZYFLIE_MAX_PIECES} pieces of memory: "
                    "upload in parts")
        return [fit, f"limits: {self.check.limits.describe()}", self.check.describe()]


class CrazyflieLimitError(ValueError):
    """The scaled show breaks the Crazyflie's limits; nothing was written. ``report`` holds the check."""

    def __init__(self, report: Crazyswarm2Report):
        self.report = report
        kinds = "; ".join(v.describe() for v in report.check.violations)
        super().__init__(f"the show at scale {report.scale:g} breaks the Crazyflie's limits: {kinds}")


def _flights(run, scale, origin, max_deviation_m, progress):
    """Each flying drone's id, its start (s, show time) and its fit, scaled into the room."""
    low, high = run_bounding_box(run)
    reference, origin = room_transform(low, high, scale, origin)
    position, velocity = np.asarray(run.position, float), np.asarray(run.velocity, float)
    alive = np.asarray(run.alive)
    drones, starts, fits = [], [], []
    indices = range(run.n_drones)
    if progress:
        from tqdm import tqdm

        indices = tqdm(indices, desc="crazyswarm2", unit="drone", disable=run.n_drones < 50)
    for drone in indices:
        flying = np.nonzero(alive[:, drone])[0]
        if flying.size < 2:
            continue
        frames = flying[: int(np.argmax(np.diff(np.append(flying, -1)) != 1)) + 1]  # until it is lost
        room = origin + scale * (position[frames, drone] - reference)
        fits.append(fit_poly7(run.time[frames] - run.time[frames[0]], room, scale * velocity[frames, drone],
                              max_deviation_m))
        drones.append(drone)
        starts.append(float(run.time[frames[0]]))
    return np.array(drones, int), np.array(starts), fits


def export_crazyswarm2(run, out_dir, *, scale: float = 1.0, origin=(0.0, 0.0, 0.0), max_deviation_m: float = 0.05,
                       limits: CrazyflieLimits = CRAZYFLIE_LIMITS, force: bool = False,
                       progress: bool = False) -> Crazyswarm2Report:
    """Write ``run`` (a :class:`~swarmshape.io.RunFiles`) as Crazyswarm2 trajectories ``cf_NNN.csv``
    in ``out_dir``: ``p' = origin + scale · (p − reference)`` (m, room frame; the reference is the run's
    floor centre), fitted within ``max_deviation_m`` (m), checked against ``limits``.

    Raises :class:`CrazyflieLimitError` (nothing written) when the show breaks a limit, unless
    ``force``; ``ValueError`` for a bad argument or a run where no drone flies two samples.
    """
    origin = np.asarray(origin, float)
    if not (scale > 0 and math.isfinite(scale)):
        raise ValueError(f"scale: must be a positive number, got {scale!r}")
    if origin.shape != (3,) or not np.isfinite(origin).all():
        raise ValueError(f"origin: expected x, y, z in metres, got {origin!r}")
    drones, starts, fits = _flights(run, scale, origin, max_deviation_m, progress)
    if not fits:
        raise ValueError("run: no drone flies for two recorded samples or more; nothing to export")
    pieces = np.array([len(fit.durations) for fit in fits])
    check = check_flights(drones, starts, fits, np.asarray(run.time, float), limits)
    report = Crazyswarm2Report(Path(out_dir), False, float(scale), len(fits), int(pieces.min()), int(pieces.max()),
                               max(fit.max_deviation_m for fit in fits), float(max_deviation_m),
                               int((pieces > CRAZYFLIE_MAX_PIECES).sum()), check)
    if check.violations and not force:
        raise CrazyflieLimitError(report)
    for drone, fit in zip(drones, fits):
        text = HEADER + "\n" + "\n".join(",".join(f"{value:.9g}" for value in row) for row in fit.rows()) + "\n"
        write_atomic(Path(out_dir) / f"cf_{drone:03d}.csv", lambda handle, text=text: handle.write(text.encode()))
    return replace(report, written=True)
