"""Reading a finished run's folder: ``summary.json`` and its histories, whichever way they were
recorded (``trajectories.h5`` streamed, or ``trajectories.npz`` in memory).

Used by the viewer and the exports; everything is read lazily where the format allows, so a
16,000-drone run is read a block of frames at a time.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["RunFiles", "load_run", "RunReadError"]


class RunReadError(ValueError):
    """A folder that does not hold a readable run (one line naming the file and the problem)."""


@dataclass(frozen=True, eq=False)
class RunFiles:
    """A run's histories: ``time`` (T,) s; ``position``, ``slot_position`` (T, N, 3) m, world ENU;
    ``slot_of`` (T, N) int; ``alive`` (T, N) bool; ``leader_id``, ``formation_index`` (T,) int;
    ``formation_names``; and ``summary`` (the parsed summary.json). The (T, N, ...) arrays are
    numpy arrays or h5py datasets: index them by frames."""

    path: Path
    summary: dict
    time: np.ndarray
    position: object
    velocity: object
    slot_position: object
    slot_of: object
    alive: object
    leader_id: np.ndarray
    formation_index: np.ndarray
    formation_names: list

    @property
    def n_frames(self) -> int:
        return int(self.time.shape[0])

    @property
    def n_drones(self) -> int:
        return int(self.position.shape[1])


def load_run(run_dir) -> RunFiles:
    """Open the run in ``run_dir``. Raises :class:`RunReadError` for a missing or unreadable folder."""
    run_dir = Path(run_dir)
    summary_path = run_dir / "summary.json"
    try:
        summary = json.loads(summary_path.read_text())
    except (OSError, ValueError) as error:
        raise RunReadError(f"{summary_path}: not a readable run summary ({error})") from None
    h5, npz = run_dir / "trajectories.h5", run_dir / "trajectories.npz"
    try:
        if h5.exists():
            from swarmshape.sim import open_recording

            arrays = open_recording(h5)
            names = [str(n) for n in arrays["position"].file.attrs.get("formation_names", [])]
            get = arrays.__getitem__
        elif npz.exists():
            data = np.load(npz)
            names = [str(n) for n in data["formation_names"]]
            renamed = {"position": "position_m", "velocity": "velocity_mps", "slot_position": "slot_position_m",
                       "time": "time_s"}
            get = lambda key: data[renamed.get(key, key)]  # noqa: E731
        else:
            raise RunReadError(f"{run_dir}: no trajectories.h5 or trajectories.npz (run it with swarmshape run)")
        return RunFiles(run_dir, summary, np.asarray(get("time")), get("position"), get("velocity"),
                        get("slot_position"), get("slot_of"), get("alive"), np.asarray(get("leader_id")),
                        np.asarray(get("formation_index")), names)
    except (OSError, KeyError) as error:
        raise RunReadError(f"{run_dir}: trajectories unreadable ({error})") from None
