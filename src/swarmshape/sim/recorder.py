"""Recorders: where a run's histories go, one frame every ``record_period_s``.

:class:`MemoryRecorder` keeps float64 arrays in memory (small runs, the default of
:func:`~swarmshape.sim.loop.simulate`). :class:`StreamRecorder` writes float32 frames to an
HDF5 file in chunks as the run goes, so memory does not grow with drones × frames: a
16,000-drone frame is 0.2 MB per array and at most ``chunk_frames`` of them are held.

Why HDF5 (h5py): one self-describing file per run (every array with its units as attributes),
chunked and compressed, resizable along time (a run stopped early keeps what it recorded), read
lazily by frame or by drone from Python, MATLAB, Julia or C — and a dataset slices like a numpy
array, so the metrics and figures read memory and stream recordings through the same code.
(zarr would do too, but writes one file per chunk — thousands per run.)

Both recorders hold the same arrays (see :class:`~swarmshape.sim.results.SimResult`): ``time``
(T,) s; ``position``, ``velocity``, ``accel``, ``thrust``, ``slot_position`` (T, N, 3) m, m/s,
m/s², N, m (world ENU); ``slot_distance`` (T, N) m, each drone's distance to its slot computed
from the float64 state before any rounding (NaN: no slot); ``rotor_speed_max`` (T, N) rad/s;
``slot_of`` (T, N) int, ``alive`` (T, N) bool, ``leader_id`` and ``formation_index`` (T,) int.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["MemoryRecorder", "StreamRecorder", "open_recording", "choose_recorder", "streams_by_default", "VECTORS",
           "PER_DRONE", "PER_FRAME", "STREAM_MIN_DRONES", "STREAM_MIN_BYTES", "RECORD_CHOICES"]

VECTORS = {"position": "m", "velocity": "m/s", "accel": "m/s^2", "accel_achieved": "m/s^2", "thrust": "N",
           "slot_position": "m"}
PER_DRONE = {"slot_distance": ("m", np.float64), "rotor_speed_max": ("rad/s", np.float64),
             "slot_of": ("slot index, -1 none", np.int64), "alive": ("bool", np.bool_)}
PER_FRAME = {"time": ("s", np.float64), "leader_id": ("drone, -1 none", np.int64),
             "formation_index": ("index into formation_names", np.int64)}


def _frame(t, state: dict) -> dict:
    """One frame's arrays, with the distance to the slot derived here (float64)."""
    frame = dict(state)
    frame["time"] = t
    frame["slot_distance"] = np.linalg.norm(state["position"] - state["slot_position"], axis=1)
    return frame


class MemoryRecorder:
    """Preallocated float64 histories in memory, filled frame by frame."""

    def __init__(self, n_frames: int, n_drones: int):
        self.arrays = {k: np.empty((n_frames, n_drones, 3)) for k in VECTORS}
        self.arrays.update({k: np.empty((n_frames, n_drones), dtype=d) for k, (_, d) in PER_DRONE.items()})
        self.arrays.update({k: np.empty(n_frames, dtype=d) for k, (_, d) in PER_FRAME.items()})
        self.count = 0

    @property
    def recorded(self) -> int:
        """Frames recorded so far."""
        return self.count

    def record(self, t: float, **state):
        """Store one frame: keyword arrays named as in the module docstring (``time`` is ``t``)."""
        for key, value in _frame(t, state).items():
            self.arrays[key][self.count] = value
        self.count += 1

    def finish(self, attributes: dict | None = None, extras: dict | None = None) -> dict:
        """The recorded arrays, trimmed to the frames recorded."""
        return {k: v[: self.count] for k, v in self.arrays.items()}


class StreamRecorder:
    """Frames written to ``path`` (HDF5) as float32 (``slot_distance`` float64, so the metrics
    equal an in-memory run's), ``chunk_frames`` at a time.

    The file is complete and readable after :meth:`finish` (also after an interrupted or failed
    run: it then holds the frames up to the stop). Every per-frame dataset always ends with the same
    number of frames: a write cut short (an interrupt within :meth:`record`, a full disk) is written
    again by ``finish``, and where the disk is full every dataset is cut back to the frames written
    whole (``count``), the file closed, and the error kept as ``write_error`` instead of raised.
    ``finish`` returns the datasets opened read-only, which slice like numpy arrays (``position[k]``
    is frame k, ``position[:, ids]`` drones ids); called again, it only opens them again.
    """

    def __init__(self, path, n_frames: int, n_drones: int, chunk_frames: int | None = None):
        import h5py

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.n_frames, self.n_drones = n_frames, n_drones
        self.chunk_frames = chunk_frames or max(1, min(64, (4 << 20) // max(1, 12 * n_drones)))
        self.file = h5py.File(self.path, "w")
        self.count = 0
        self.buffer: list[dict] = []
        self.write_error: OSError | None = None
        for key, unit in VECTORS.items():
            self._dataset(key, (n_drones, 3), np.float32, unit)
        for key, (unit, dtype) in PER_DRONE.items():
            # distances stay float64: the summary's figures are then those of a run in memory
            stored = np.float32 if dtype == np.float64 and key != "slot_distance" else dtype
            self._dataset(key, (n_drones,), stored, unit)
        for key, (unit, dtype) in PER_FRAME.items():
            self._dataset(key, (), dtype, unit)

    def _dataset(self, key, shape, dtype, unit):
        chunks = (self.chunk_frames, *shape)
        compression = "gzip" if shape else None
        dataset = self.file.create_dataset(key, shape=(0, *shape), maxshape=(None, *shape), dtype=dtype,
                                           chunks=chunks, compression=compression, compression_opts=1 if shape else None)
        dataset.attrs["unit"] = unit

    @property
    def recorded(self) -> int:
        """Frames recorded so far (written, and buffered)."""
        return self.count + len(self.buffer)

    def record(self, t: float, **state):
        self.buffer.append({k: np.array(v, copy=True) for k, v in _frame(t, state).items()})
        if len(self.buffer) >= self.chunk_frames:
            self._flush()

    def _flush(self):
        """Write the buffered frames after the ``count`` written whole; ``count`` moves on only once
        every dataset holds them (so a flush cut short is done again in full by the next)."""
        if not self.buffer:
            return
        start, stop = self.count, self.count + len(self.buffer)
        for key, dataset in self.file.items():
            dataset.resize(stop, axis=0)
            dataset[start:stop] = np.stack([frame[key] for frame in self.buffer]).astype(dataset.dtype, copy=False)
        self.count, self.buffer = stop, []

    def finish(self, attributes: dict | None = None, extras: dict | None = None) -> dict:
        """Write what is buffered, the run's ``attributes`` (str/number/list values) and
        ``extras`` (whole arrays: slot changes, close pairs, path lengths), close the writer, and
        return the per-frame datasets of the file opened read-only."""
        import h5py

        if not self.file:  # closed already: finished before
            return open_recording(self.path)
        try:
            self._flush()
            for key, value in (attributes or {}).items():
                self.file.attrs[key] = value
            for key, value in (extras or {}).items():
                self.file.create_dataset(f"run/{key}", data=np.asarray(value))
        except OSError as error:  # a full disk: keep the frames written whole, in every dataset alike
            self.write_error, self.buffer = error, []
            try:
                for dataset in self.file.values():
                    if isinstance(dataset, h5py.Dataset):
                        dataset.resize(self.count, axis=0)
            except OSError:
                pass
        finally:
            try:
                self.file.close()
            except OSError as error:
                self.write_error = self.write_error or error
        return open_recording(self.path)


def open_recording(path) -> dict:
    """The arrays of a stream recording (``trajectories.h5``) as read-only h5py datasets."""
    import h5py

    handle = h5py.File(Path(path), "r")
    return {key: handle[key] for key in handle if isinstance(handle[key], h5py.Dataset)}


STREAM_MIN_DRONES = 2000
STREAM_MIN_BYTES = 256 << 20
MEMORY_BYTES_PER_DRONE_FRAME = 8 * (3 * len(VECTORS) + len(PER_DRONE))  # the in-memory float64 arrays
RECORD_CHOICES = ("auto", "memory", "stream")


def streams_by_default(scenario) -> bool:
    """The ``record = "auto"`` rule: stream from ``STREAM_MIN_DRONES`` drones, or when the
    in-memory history (``MEMORY_BYTES_PER_DRONE_FRAME`` bytes per drone and frame) would pass ``STREAM_MIN_BYTES``."""
    frames = int(round(scenario.duration_s / scenario.record_period_s)) + 1
    drones = scenario.swarm.n_drones
    return drones >= STREAM_MIN_DRONES or MEMORY_BYTES_PER_DRONE_FRAME * frames * drones > STREAM_MIN_BYTES


def choose_recorder(scenario, record: str = "auto", recording_path=None):
    """The recorder factory ``(n_frames, n_drones) -> recorder`` for ``record`` (see
    :func:`~swarmshape.sim.simulate`): :class:`StreamRecorder` on ``recording_path`` when streaming,
    else :class:`MemoryRecorder`. ``"auto"`` without a path keeps the run in memory."""
    if record not in RECORD_CHOICES:
        raise ValueError(f"record: must be one of {', '.join(RECORD_CHOICES)}, got {record!r}")
    if record == "stream" and recording_path is None:
        raise ValueError("recording_path: record='stream' needs the HDF5 file to stream to")
    stream = record == "stream" or (record == "auto" and recording_path is not None and streams_by_default(scenario))
    if not stream:
        return MemoryRecorder
    return lambda n_frames, n_drones: StreamRecorder(recording_path, n_frames, n_drones)
