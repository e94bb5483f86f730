"""Writing results: ``summary.json``, trajectories (``.npz`` and tidy CSV), atomically."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["write_atomic", "write_summary", "write_trajectories"]


def write_atomic(path: Path, write) -> Path:
    """Call ``write(handle)`` on a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # mkstemp makes 0600; give the usual permissions
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise
    return path


def write_summary(summary: dict, out_dir: Path) -> Path:
    text = json.dumps(_finite(summary), indent=2, allow_nan=False, default=_plain).encode() + b"\n"
    return write_atomic(Path(out_dir) / "summary.json", lambda h: h.write(text))


def _finite(value):
    """JSON has no inf/NaN: write them as null."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, (float, np.floating)) and not np.isfinite(value):
        return None
    return value


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def write_trajectories(result, out_dir: Path) -> tuple[Path, Path]:
    """``trajectories.npz`` (every history array) and ``trajectories.csv`` (one row per drone and frame)."""
    out_dir = Path(out_dir)
    arrays = dict(time_s=result.time, position_m=result.position, velocity_mps=result.velocity,
                  accel_mps2=result.accel, thrust_n=result.thrust, slot_of=result.slot_of,
                  slot_position_m=result.slot_position, formation_index=result.formation_index,
                  formation_names=np.array(result.formation_names), slot_changes=result.slot_changes,
                  close_pairs=result.close_pairs, path_length_m=result.path_length_m,
                  leader_id=result.leader_id, alive=result.alive, rotor_speed_max_radps=result.rotor_speed_max)
    npz = write_atomic(out_dir / "trajectories.npz", lambda h: np.savez_compressed(h, **arrays))
    n_frames, n_drones = result.slot_of.shape
    table = np.column_stack([
        np.repeat(result.time, n_drones), np.tile(np.arange(n_drones), n_frames),
        result.position.reshape(-1, 3), result.velocity.reshape(-1, 3), result.slot_of.reshape(-1),
    ])
    header = "time_s,drone,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,slot"
    fmt = ["%.3f", "%d", "%.3f", "%.3f", "%.3f", "%.3f", "%.3f", "%.3f", "%d"]
    csv = write_atomic(out_dir / "trajectories.csv",
                       lambda h: np.savetxt(h, table, delimiter=",", header=header, comments="", fmt=fmt))
    return npz, csv
