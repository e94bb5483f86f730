"""Writing a run's results: ``summary.json`` and its trajectories, each file atomically.

A run recorded in memory gets ``trajectories.npz`` (every history array, float64) and the tidy
table as ``trajectories.csv`` (up to ``CSV_MAX_ROWS`` rows, else ``trajectories.parquet``). A
streamed run already has ``trajectories.h5`` (:mod:`swarmshape.sim.recorder`); its tidy table is
written to ``trajectories.parquet`` block by block (pyarrow), never whole in memory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmshape.io.atomic import write_atomic
from swarmshape.io.jsonable import to_json

__all__ = ["write_summary", "write_trajectories", "write_csv_table", "write_parquet_table", "CSV_MAX_ROWS", "TABLE_COLUMNS"]

CSV_MAX_ROWS = 2_000_000  # drones x frames; beyond, the tidy table goes to Parquet
TABLE_COLUMNS = ("time_s", "drone", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "slot")


def write_summary(summary: dict, out_dir: Path) -> Path:
    text = to_json(summary, indent=2).encode() + b"\n"
    return write_atomic(Path(out_dir) / "summary.json", lambda h: h.write(text))


def write_trajectories(result, out_dir: Path) -> tuple[Path, Path]:
    """The run's arrays and its tidy table (one row per drone and frame); returns both paths.

    In memory: ``trajectories.npz`` and ``trajectories.csv`` (or ``.parquet`` above
    ``CSV_MAX_ROWS`` rows). Streamed: ``trajectories.h5`` (written by the run) and
    ``trajectories.parquet``.
    """
    out_dir = Path(out_dir)
    n_frames, n_drones = result.slot_of.shape
    if result.recording is not None or n_frames * n_drones > CSV_MAX_ROWS:
        arrays = Path(result.recording) if result.recording is not None else _write_npz(result, out_dir)
        return arrays, write_parquet_table(result, out_dir / "trajectories.parquet")
    return _write_npz(result, out_dir), write_csv_table(result, out_dir / "trajectories.csv")


def _write_npz(result, out_dir: Path) -> Path:
    arrays = dict(time_s=result.time, position_m=result.position, velocity_mps=result.velocity,
                  accel_mps2=result.accel, accel_achieved_mps2=result.accel_achieved, thrust_n=result.thrust, slot_of=result.slot_of,
                  slot_position_m=result.slot_position, formation_index=result.formation_index,
                  formation_names=np.array(result.formation_names), slot_changes=result.slot_changes,
                  close_pairs=result.close_pairs, path_length_m=result.path_length_m,
                  leader_id=result.leader_id, alive=result.alive, rotor_speed_max_radps=result.rotor_speed_max)
    return write_atomic(out_dir / "trajectories.npz", lambda h: np.savez_compressed(h, **arrays))


def write_csv_table(result, path: Path) -> Path:
    """The tidy table as CSV (whole in memory: for runs up to ``CSV_MAX_ROWS`` rows)."""
    n_frames, n_drones = result.slot_of.shape
    table = np.column_stack([
        np.repeat(np.asarray(result.time), n_drones), np.tile(np.arange(n_drones), n_frames),
        np.asarray(result.position).reshape(-1, 3), np.asarray(result.velocity).reshape(-1, 3),
        np.asarray(result.slot_of).reshape(-1),
    ])
    header = "time_s,drone,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,slot"
    fmt = ["%.3f", "%d", "%.3f", "%.3f", "%.3f", "%.3f", "%.3f", "%.3f", "%d"]
    return write_atomic(Path(path), lambda h: np.savetxt(h, table, delimiter=",", header=header, comments="", fmt=fmt))


def write_parquet_table(result, path: Path) -> Path:
    """The tidy table (columns ``TABLE_COLUMNS``; float32 positions and velocities in m, m/s,
    world ENU) as Parquet, written a block of frames at a time."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from swarmshape.analysis import frame_blocks

    n_frames, n_drones = result.slot_of.shape
    schema = pa.schema([("time_s", pa.float64()), ("drone", pa.int32())]
                       + [(name, pa.float32()) for name in TABLE_COLUMNS[2:8]] + [("slot", pa.int32())])
    times = np.asarray(result.time)

    def write(handle):
        with pq.ParquetWriter(handle, schema, compression="zstd") as writer:
            for block in frame_blocks(result, values_per_frame=8 * n_drones):
                position = np.asarray(result.position[block], np.float32).reshape(-1, 3)
                velocity = np.asarray(result.velocity[block], np.float32).reshape(-1, 3)
                count = position.shape[0] // max(n_drones, 1)
                columns = [np.repeat(times[block], n_drones), np.tile(np.arange(n_drones, dtype=np.int32), count),
                           *position.T, *velocity.T, np.asarray(result.slot_of[block], np.int32).reshape(-1)]
                writer.write_table(pa.Table.from_arrays([pa.array(c) for c in columns], schema=schema))

    return write_atomic(Path(path), write)
