"""Reading a Skybrush compiled show (``.skyc``) back, with the rules of Skybrush's own readers.

``skybrush.js`` (``packages/show-format/src/validation.ts``, ``compiled.ts``, ``trajectory.ts``) and
``skybrush-server`` (``src/flockwave/server/show/trajectory.py``) refuse, and so do we, with one
line naming the drone and keypoint: a ZIP without ``show.json`` (``$ref`` objects naming another
JSON member of the ZIP are resolved, as the JSON-reference parser there does); a show whose
``version`` is missing or not 1; no drones; a drone without ``settings.trajectory``; a trajectory
whose ``version`` is not 1, whose ``points`` are not a non-empty list, or whose ``takeoffTime`` is
not a number; a keypoint that is not ``[t, [x, y, z], [control points]]`` of finite numbers (the
control points may be left out, as the JS reader allows); more than two control points; control
points on the first keypoint; times that do not increase by at least a millisecond once rounded
(the server rounds each step to 3 decimals and refuses zero or negative). Times are
``takeoffTime + t``. Names are ``settings.name``, else ``drone_000`` … by position.
"""

from __future__ import annotations

import base64
import json
import math
import zipfile
from pathlib import Path

import numpy as np

from swarmshape.shows.keyframes import Show, drone_names, make_show
from swarmshape.shows.skybrush import SkybrushFormatError, read_member

__all__ = ["read_skyc", "show_from_spec", "keypoint_trajectory", "decode_light_program", "is_skyc"]

NUMBER = (int, float)


def is_skyc(path) -> bool:
    """Whether ``path`` is a ZIP holding ``show.json``."""
    path = Path(path)
    if not path.is_file() or not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        return "show.json" in archive.namelist()


def _resolve(node, archive, name: str, depth: int = 0):
    """``node`` with every ``{"$ref": "member.json"}`` replaced by that member of ``archive``."""
    if depth > 16:
        raise SkybrushFormatError(f"{name}: $ref nested too deeply")
    if isinstance(node, dict):
        if set(node) == {"$ref"} and isinstance(node["$ref"], str):
            member = node["$ref"].split("#", 1)[0].removeprefix("./")
            try:
                return _resolve(json.loads(read_member(archive, member, name)), archive, name, depth + 1)
            except KeyError:
                raise SkybrushFormatError(f"{name}: $ref to {member!r}, which the file does not hold") from None
            except ValueError as error:
                raise SkybrushFormatError(f"{name}: {member} is not valid JSON ({error})") from None
        return {key: _resolve(value, archive, name, depth) for key, value in node.items()}
    if isinstance(node, list) and node and isinstance(node[0], dict):  # drones, not keypoints
        return [_resolve(value, archive, name, depth) for value in node]
    return node


def read_skyc(path) -> Show:
    """The show in a Skybrush compiled show file.

    Parameters
    ----------
    path : path-like
        A ``.skyc`` (a ZIP holding ``show.json``).

    Returns
    -------
    Show
        Names, keypoints (times ``takeoffTime + t``), control points, ``settings.validation`` and
        each drone's light program.

    Raises
    ------
    SkybrushFormatError
        One line naming the file, drone and keypoint, for a file Skybrush's readers would refuse
        (module docstring).
    """
    path = Path(path)
    if not path.is_file():
        raise SkybrushFormatError(f"{path}: no such file")
    try:
        with zipfile.ZipFile(path) as archive:
            try:
                raw = read_member(archive, "show.json", path)
            except KeyError:
                raise SkybrushFormatError(f"{path}: no show.json inside (not a Skybrush compiled show)") from None
            try:
                spec = json.loads(raw)
            except ValueError as error:
                raise SkybrushFormatError(f"{path}: show.json is not valid JSON ({error})") from None
            spec = _resolve(spec, archive, str(path))
    except zipfile.BadZipFile:
        raise SkybrushFormatError(f"{path}: not a .skyc (not a ZIP file)") from None
    return show_from_spec(spec, str(path))


def _numbers(values, what: str, count: int | None = None) -> np.ndarray:
    """``values`` as floats, refusing anything but JSON numbers (no strings, no booleans)."""
    if not isinstance(values, list) or (count is not None and len(values) != count) or \
            not all(type(v) in NUMBER for v in values):
        raise ValueError(f"{what} must be {'a list of' if count is None else str(count)} numbers, got {values!r:.60}")
    array = np.asarray(values, float)
    if not np.isfinite(array).all():
        raise ValueError(f"{what} must be finite numbers, got {values!r:.60}")
    return array


def keypoint_trajectory(trajectory, name: str):
    """``(times_s (k,), positions_m (k, 3), controls_m (k, 2, 3), NaN rows for straight segments)`` of
    a version 1 trajectory object; ValueError (one line, the keypoint named) if it breaks the rules."""
    if not isinstance(trajectory, dict):
        raise ValueError("trajectory must be an object")
    if trajectory.get("version") != 1:
        raise ValueError(f"trajectory version must be 1, got {trajectory.get('version')!r}")
    points = trajectory.get("points")
    if not isinstance(points, list) or not points:
        raise ValueError("trajectory points must be a non-empty list")
    offset = trajectory.get("takeoffTime")
    if offset is None:
        offset = 0.0
    elif type(offset) not in NUMBER or not math.isfinite(offset):
        raise ValueError(f"takeoffTime must be a number, got {offset!r}")
    if not all(isinstance(p, list) and len(p) in (2, 3) for p in points):
        k = next(k for k, p in enumerate(points) if not (isinstance(p, list) and len(p) in (2, 3)))
        raise ValueError(f"keypoint {k + 1}: must be [t, [x, y, z], [control points]], got {points[k]!r:.60}")
    times = _numbers([p[0] for p in points], "keypoint times")
    try:
        positions = np.asarray([p[1] for p in points], float)
        if positions.shape != (len(points), 3) or \
                not all(isinstance(p[1], list) and all(type(v) in NUMBER for v in p[1]) for p in points):
            raise ValueError
    except (TypeError, ValueError):
        k = next(k for k, p in enumerate(points)
                 if not (isinstance(p[1], list) and len(p[1]) == 3 and all(type(v) in NUMBER for v in p[1])))
        raise ValueError(f"keypoint {k + 1}: position must be [x, y, z] numbers, got {points[k][1]!r:.60}") from None
    controls = np.full((len(points), 2, 3), np.nan)
    for k, point in enumerate(points):
        extra = point[2] if len(point) == 3 else []
        if not isinstance(extra, list):
            raise ValueError(f"keypoint {k + 1}: control points must be a list, got {extra!r:.60}")
        if not extra:
            continue
        if k == 0:
            raise ValueError("keypoint 1: the first keypoint must have no control points")
        if len(extra) > 2:
            raise ValueError(f"keypoint {k + 1}: {len(extra)} control points (at most 2: quadratic or cubic)")
        via = np.array([_numbers(c, f"keypoint {k + 1}: control point", 3) for c in extra])
        if len(via) == 1:  # quadratic: the same curve as the cubic with these two
            via = np.array([positions[k - 1] + 2 / 3 * (via[0] - positions[k - 1]),
                            positions[k] + 2 / 3 * (via[0] - positions[k])])
        controls[k] = via
    return times + float(offset), positions, controls


def show_from_spec(spec, source: str = "show.json") -> Show:
    """The show of a parsed ``show.json``.

    Parameters
    ----------
    spec : dict
        The show specification (``$ref`` objects already resolved).
    source : str
        What the messages name as the file.

    Returns
    -------
    Show

    Raises
    ------
    SkybrushFormatError
        As :func:`read_skyc`.
    """
    if not isinstance(spec, dict):
        raise SkybrushFormatError(f"{source}: the show specification must be a JSON object")
    if "version" not in spec:
        raise SkybrushFormatError(f"{source}: no version number in the show specification")
    if spec["version"] != 1:
        raise SkybrushFormatError(f"{source}: show version must be 1 (only version 1 files are supported), "
                                  f"got {spec['version']!r}")
    drones = (spec.get("swarm") or {}).get("drones") if isinstance(spec.get("swarm"), dict) else None
    if not isinstance(drones, list) or not drones:
        raise SkybrushFormatError(f"{source}: the show contains no drones")
    default = drone_names(len(drones))
    names, times, positions, controls, lights = [], [], [], [], []
    for index, drone in enumerate(drones):
        settings = drone.get("settings") if isinstance(drone, dict) else None
        name = settings.get("name") if isinstance(settings, dict) else None
        name = str(name) if isinstance(name, (str, int)) and str(name) else default[index]
        if not isinstance(settings, dict) or settings.get("trajectory") is None:
            raise SkybrushFormatError(f"{source}: drone {name!r}: no settings.trajectory")
        try:
            t, p, c = keypoint_trajectory(settings["trajectory"], name)
        except ValueError as error:
            raise SkybrushFormatError(f"{source}: drone {name!r}: {error}") from None
        names.append(name)
        times.append(t)
        positions.append(p)
        controls.append(c)
        program = settings.get("lights")
        lights.append(program.get("data") if isinstance(program, dict) and isinstance(program.get("data"), str)
                      else None)
    if len(set(names)) != len(names):
        duplicate = next(n for n in names if names.count(n) > 1)
        raise SkybrushFormatError(f"{source}: two drones are named {duplicate!r}")
    validation = (spec.get("settings") or {}).get("validation") if isinstance(spec.get("settings"), dict) else None
    try:
        return make_show(names, times, positions, controls,
                         validation=validation if isinstance(validation, dict) else {}, lights=tuple(lights))
    except ValueError as error:
        raise SkybrushFormatError(f"{source}: {error}") from None


def _varuint(data: bytes, at: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        if at >= len(data):
            raise SkybrushFormatError("light program: ends inside a number")
        byte = data[at]
        value |= (byte & 0x7F) << shift
        at, shift = at + 1, shift + 7
        if not byte & 0x80:
            return value, at


def decode_light_program(data: str) -> list[tuple[float, tuple[int, int, int]]]:
    """The colour steps of a light program.

    Parameters
    ----------
    data : str
        Base64 LED bytecode using the set-colour, set-gray / black / white, sleep, no-op and end
        commands (``libskybrush`` ``src/lights/commands.h``).

    Returns
    -------
    list of (float, (int, int, int))
        ``(time_s, (r, g, b))``: each colour from when it is set.

    Raises
    ------
    SkybrushFormatError
        For any other command, or a program that ends inside a number.
    """
    program = base64.b64decode(data)
    steps, ticks, at = [], 0, 0
    while at < len(program):
        command = program[at]
        at += 1
        if command == 0x00:
            break
        if command == 0x01:
            continue
        if command == 0x04:
            colour = tuple(program[at:at + 3])
            at += 3
        elif command == 0x05:
            colour = (program[at],) * 3
            at += 1
        elif command in (0x06, 0x07):
            colour = (0, 0, 0) if command == 0x06 else (255, 255, 255)
        elif command != 0x02:
            raise SkybrushFormatError(f"light program: command 0x{command:02x} is not read here")
        if command != 0x02:
            steps.append((ticks / 50.0, colour))
        duration, at = _varuint(program, at)
        ticks += duration
    return steps
