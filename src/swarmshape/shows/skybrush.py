"""Exports of a finished run to the tools that fly drones, and the Skybrush import.

* **Skybrush** (``export_skybrush``, ``read_skybrush``, ``skybrush_keyframe``): the zipped CSV
  show format that Skybrush Studio for Blender writes and imports — one CSV per drone (the
  drone's name is the file's stem), a header ``Time_msec,X,Y,Z,R,G,B``, then one row per sample:
  time in integer milliseconds, x, y, z in metres (Blender's world frame: z up, as ours) and the
  colour as three integers 0–255. References: ``src/addons/io_export_skybrush_csv.py`` (the
  writer, header and rounding to 3 decimals) and
  ``src/modules/sbstudio/plugin/operators/add_markers_from_zipped_csv.py`` (the importer: a
  ``.zip`` of CSVs, an optional first row starting with ``Time_msec``, colour columns optional,
  default white) in github.com/skybrush-io/studio-blender. A folder of such CSVs is read too.
* **Crazyswarm2 / Crazyflie** (:mod:`swarmshape.shows.crazyflie`): piecewise 7th-order polynomials.
* ``csv`` / ``parquet``: the tidy table (time, drone, position, velocity, slot).
"""

from __future__ import annotations

import io
import warnings
import zipfile
from pathlib import Path

import numpy as np

from swarmshape.io import write_atomic
from swarmshape.io import RunFiles
from swarmshape.shows.keyframes import ShowFormatError, drone_names

__all__ = ["SKYBRUSH_HEADER", "export_skybrush", "read_skybrush", "skybrush_keyframe", "SkybrushFormatError",
           "write_points_csv"]

SKYBRUSH_HEADER = "Time_msec,X,Y,Z,R,G,B"
ROLE_COLOURS = {"leader": (255, 140, 0), "follower": (255, 255, 255)}


class SkybrushFormatError(ShowFormatError):
    """A Skybrush show (CSV or ``.skyc``) that cannot be read (one line naming the file, row and problem)."""


MAX_MEMBER_BYTES = 512 << 20  # the most one member of a show archive may inflate to, bytes (read in blocks)


def read_member(archive: zipfile.ZipFile, member: str, where, limit: int | None = None) -> bytearray:
    """One member of ``archive``, read in blocks and refused as soon as it inflates past ``limit``
    bytes (default ``MAX_MEMBER_BYTES``; the size the archive states is not trusted: a 2.6 KB zip
    inflated to 3 GB)."""
    limit = MAX_MEMBER_BYTES if limit is None else limit
    data = bytearray()
    with archive.open(member) as handle:
        while block := handle.read(1 << 20):
            if len(data) + len(block) > limit:
                raise SkybrushFormatError(f"{where}: {member} inflates to more than {limit} bytes; not read")
            data += block
    return data


def skybrush_tables(run: RunFiles) -> dict[str, str]:
    """Per drone name, its CSV text: every recorded frame while it flies (a lost drone's file
    ends at its loss), the leader orange and followers white."""
    names = drone_names(run.n_drones)
    times_ms = np.round(np.asarray(run.time) * 1000).astype(np.int64)
    alive = np.asarray(run.alive)
    leader = np.asarray(run.leader_id)
    rows = {name: [SKYBRUSH_HEADER] for name in names}
    for start in range(0, run.n_frames, 64):
        block = np.asarray(run.position[start:start + 64], float)
        for k in range(block.shape[0]):
            frame = start + k
            for i in np.nonzero(alive[frame])[0]:
                colour = ROLE_COLOURS["leader" if i == leader[frame] else "follower"]
                x, y, z = block[k, i]
                rows[names[i]].append(f"{times_ms[frame]},{x:.3f},{y:.3f},{z:.3f},{colour[0]},{colour[1]},{colour[2]}")
    return {name: "\n".join(lines) + "\n" for name, lines in rows.items()}


def export_skybrush(run: RunFiles, path) -> Path:
    """Write the run as Skybrush's zipped CSV show (``path`` ending in ``.zip``) or as a folder of
    CSVs (any other ``path``). Returns the path."""
    path = Path(path)
    tables = skybrush_tables(run)
    if path.suffix.lower() == ".zip":
        def write(handle):
            with zipfile.ZipFile(handle, "w", zipfile.ZIP_DEFLATED) as archive:
                for name, text in tables.items():
                    archive.writestr(f"{name}.csv", text)

        return write_atomic(path, write)
    path.mkdir(parents=True, exist_ok=True)
    for name, text in tables.items():
        write_atomic(path / f"{name}.csv", lambda handle, text=text: handle.write(text.encode()))
    return path


def _parse_fast(text: str):
    """The rows of a well-formed CSV at numpy speed, or None (then :func:`_parse` reads it row by row and
    names the row that is wrong)."""
    body = text.strip()
    if body[:9].lower() == "time_msec":
        body = body.split("\n", 1)[1].strip() if "\n" in body else ""
    body = body.replace("\r\n", "\n")
    if not body:
        return None
    columns = body.split("\n", 1)[0].count(",") + 1
    if columns not in (4, 7):
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        try:
            values = np.fromstring(body.replace("\n", ","), sep=",")
        except (ValueError, DeprecationWarning):
            return None
    rows = body.count("\n") + 1
    if values.size != rows * columns or not np.isfinite(values).all():
        return None
    table = values.reshape(rows, columns)
    times = table[:, 0] / 1000.0
    if rows > 1 and (np.diff(times) <= 0).any():
        return None
    colours = table[:, 4:7] if columns == 7 else np.full((rows, 3), 255.0)
    if (colours != np.round(colours)).any():
        return None
    return times, table[:, 1:4].copy(), colours.astype(int)


def _parse(name: str, text: str):
    fast = _parse_fast(text)
    if fast is not None:
        return fast
    times, points, colours = [], [], []
    for number, line in enumerate(text.splitlines(), start=1):
        row = [cell.strip() for cell in line.split(",")]
        if not line.strip():
            continue
        if number == 1 and row[0].lower().startswith("time_msec"):
            continue
        try:
            times.append(float(row[0]) / 1000.0)
            points.append([float(v) for v in row[1:4]])
            colours.append([int(v) for v in row[4:7]] if len(row) > 4 else [255, 255, 255])
            if len(points[-1]) != 3 or len(colours[-1]) != 3:
                raise ValueError("expected time, x, y, z and optionally R, G, B")
            if not np.isfinite([times[-1], *points[-1]]).all():
                raise ValueError("time and position must be finite numbers")
            if len(times) > 1 and times[-1] <= times[-2]:
                raise ValueError(f"time {'goes back' if times[-1] < times[-2] else 'stands still'} "
                                 f"({times[-2] * 1000:g} ms -> {times[-1] * 1000:g} ms)")
        except (ValueError, IndexError) as error:
            raise SkybrushFormatError(f"{name}: row {number}: {line.strip()!r}: {error}") from None
    if not times:
        raise SkybrushFormatError(f"{name}: no rows")
    return np.array(times), np.array(points, float), np.array(colours, int)


def read_skybrush(path) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """A Skybrush show (``.zip`` or a folder of ``*.csv``) as ``{name: (time_s (K,), position_m
    (K, 3), colour (K, 3))}``, names in natural order."""
    path = Path(path)
    texts, texts_from = {}, {}
    if path.is_file() and zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as archive:
            for member in archive.namelist():
                if member.lower().endswith(".csv"):
                    name = Path(member).stem
                    if name in texts:  # two members, one drone name: one drone would be lost unseen
                        raise SkybrushFormatError(f"{path}: drone {name!r} is there more than once "
                                                  f"({texts_from[name]} and {member}): names must be distinct")
                    texts_from[name] = member
                    texts[name] = read_member(archive, member, path).decode("ascii", errors="replace")
    elif path.is_dir():
        texts = {file.stem: file.read_text(errors="replace") for file in path.glob("*.csv")}
    else:
        raise SkybrushFormatError(f"{path}: not a .zip of Skybrush CSVs or a folder of them")
    if not texts:
        raise SkybrushFormatError(f"{path}: holds no .csv file")
    return {name: _parse(name, texts[name]) for name in sorted(texts, key=_natural)}


def _natural(name: str):
    import re

    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def skybrush_keyframe(path, at_s: float | None = None) -> np.ndarray:
    """(M, 3) m: every drone's position at ``at_s`` (default its first row; linear between rows,
    as Skybrush interpolates) — a shape designed in Skybrush Studio, as formation slots."""
    show = read_skybrush(path)
    points = []
    for name, (times, positions, _) in show.items():
        if at_s is None:
            points.append(positions[0])
        else:
            points.append([np.interp(at_s, times, positions[:, axis]) for axis in range(3)])
    return np.array(points, float)


def write_points_csv(points, path) -> Path:
    """Slots as the ``x,y,z`` CSV a ``shape = "csv"`` formation reads (m, formation frame)."""
    buffer = io.StringIO()
    np.savetxt(buffer, np.asarray(points, float), delimiter=",", header="x,y,z", comments="", fmt="%.4f")
    return write_atomic(Path(path), lambda handle: handle.write(buffer.getvalue().encode()))
