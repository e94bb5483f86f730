"""The show in a render request of Skybrush Studio for Blender, drone by drone, to a :class:`RenderShow`.

The input, as ``sbstudio/api/studio.py`` ``export()`` in skybrush-io/studio-blender builds it
(``data["input"]["data"]``)::

    {"version": 1, "environment": {"type": "outdoor", ...}, "settings": {"cues": {...},
     "validation": {"maxAltitude", "maxVelocityXY", "maxVelocityZ", "minDistance", "minNavAltitude",
                    "maxVelocityZUp"?}},
     "swarm": {"drones": [{"type": "generic", "settings": {"name", "lights": {"version": 1, "data": [...]},
                                                           "trajectory": {"version": 0 | 1 | 2, "points": ...}}}]},
     "meta": {"title"?, ...}, "media": {...}}

Trajectories (``sbstudio/model/trajectory.py`` ``Trajectory.as_dict``): version 2 (the plugin's
default) is ``points``: base64 of little-endian float32 ``t, x, y, z`` per sample (the positions are
kept as float32, as sent); version 0 the same samples as ``[[t, x, y, z], ...]``; version 1
keypoints ``[[t, [x, y, z], [control points]], ...]`` (Skybrush's rules,
:func:`~swarmshape.shows.skyc_read.keypoint_trajectory`). Samples (versions 0 and 2) are the
positions of the drone at those times, straight between them as the plugin says; a ``production``
render fits cubic Bézier keypoints within ``max_deviation_m`` (default 5 cm) of them
(:func:`~swarmshape.shows.skyc.fit_samples`, :data:`FIT_BLOCK` drones at a time, so that only the
samples as sent are held whole), a ``draft`` keeps every sample as a straight keypoint
(exact, no fitting, larger file). Lights (``sbstudio/model/light_program.py``): ``data`` is
``[[t, [r, g, b], is_fade], ...]``, kept as light steps (:mod:`swarmshape.shows.light_steps` writes
them); a light program already in bytecode (a base64 string) is kept as it is.

:func:`drone_input` reads one drone (what a streamed request does as each drone arrives, so that
its text is not held); :func:`parse_render_show` the whole show. Everything is validated, with one
line naming the drone: no drones, mixed trajectory versions, a sample list that is not
``t, x, y, z`` floats, non-finite numbers, times that go back or stand still
(:class:`~swarmshape.shows.keyframes.ShowFormatError`).
"""

from __future__ import annotations

import base64
import binascii
import itertools
from dataclasses import dataclass, field

import numpy as np

from swarmshape.shows.keyframes import Show, ShowFormatError, drone_names, join_shows, make_show
from swarmshape.shows.light_steps import encode_lights
from swarmshape.shows.skyc import fit_samples
from swarmshape.shows.skyc_read import keypoint_trajectory

__all__ = ["RenderShow", "DroneInput", "drone_input", "parse_render_show", "RENDER_MODES"]

RENDER_MODES = ("production", "draft")
FIT_BLOCK = 1024  # drones fitted at a time: their flat samples and tangents are all a fit holds


@dataclass(frozen=True, eq=False)
class RenderShow:
    """A render input, validated: the ``show`` as it will be written (its ``validation`` the input's
    ``settings.validation``), each drone's light steps ``(times_s (k,), rgb (k, 3) uint8, fade (k,)
    bool)`` or a bytecode string, and the parts copied into the file."""

    show: Show
    lights: tuple
    environment: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    cues: dict | None = None
    sampled: bool = False


@dataclass(frozen=True, eq=False)
class DroneInput:
    """One drone of a render input, validated: its ``name`` (None: unnamed, named by its place in
    the show), trajectory ``version``, ``time_s`` (k,) s, ``position_m`` (k, 3) m (float32 for
    version 2: views of the samples as sent), ``controls_m`` (k, 2, 3) m for version 1 (NaN rows:
    straight), and ``lights`` (light steps, a bytecode string or None)."""

    name: str | None
    version: int
    time_s: np.ndarray
    position_m: np.ndarray
    controls_m: np.ndarray | None
    lights: object


def _fail(message: str):
    raise ShowFormatError(message)


def _samples(name: str, trajectory: dict):
    version, points = trajectory.get("version"), trajectory.get("points")
    if version == 2:
        if not isinstance(points, str):
            _fail(f"drone {name!r}: trajectory version 2: points must be a base64 string")
        try:
            raw = base64.b64decode(points, validate=True)
        except (binascii.Error, ValueError):
            _fail(f"drone {name!r}: trajectory version 2: points are not valid base64")
        if len(raw) % 16:
            _fail(f"drone {name!r}: trajectory version 2: {len(raw) // 4} floats, not whole t, x, y, z samples")
        table = np.frombuffer(raw, "<f4").reshape(-1, 4)  # kept as sent: 16 bytes a sample
        times, positions = table[:, 0], table[:, 1:]
    else:
        if not isinstance(points, list) or not all(isinstance(p, list) and len(p) == 4 and
                                                   all(type(v) in (int, float) for v in p) for p in points):
            _fail(f"drone {name!r}: trajectory version 0: points must be [t, x, y, z] numbers")
        try:
            table = np.asarray(points, np.float64).reshape(-1, 4)
        except OverflowError:
            _fail(f"drone {name!r}: trajectory version 0: a number is too large for a float")
        times, positions = table[:, 0].copy(), table[:, 1:].copy()
    if times.shape[0] == 0:
        _fail(f"drone {name!r}: trajectory has no points")
    return times, positions


def _colours(data: list):
    """(k, 3) uint8 of light points ``[t, [r, g, b], is_fade?]`` (t a number, r, g, b integers 0-255;
    the types checked a list at a time), None if one is not."""
    if set(map(type, data)) != {list} or not set(map(len, data)) <= {2, 3}:
        return None
    colours = [p[1] for p in data]
    if not set(map(type, [p[0] for p in data])) <= {int, float} or set(map(type, colours)) != {list} \
            or set(map(len, colours)) != {3}:
        return None
    flat = list(itertools.chain.from_iterable(colours))
    if set(map(type, flat)) != {int}:
        return None
    try:
        rgb = np.array(flat, np.int64).reshape(-1, 3)
    except OverflowError:
        return None
    return rgb.astype(np.uint8) if ((rgb >= 0) & (rgb <= 255)).all() else None


def _light_steps(name: str, lights):
    if lights is None:
        return None
    if not isinstance(lights, dict):
        _fail(f"drone {name!r}: lights must be an object")
    data = lights.get("data")
    if isinstance(data, str):
        return data
    if not isinstance(data, list):
        _fail(f"drone {name!r}: lights.data must be a list of [t, [r, g, b], is_fade]")
    if not data:
        return None
    rgb = _colours(data)
    if rgb is None:
        _fail(f"drone {name!r}: lights.data must be [t, [r, g, b] integers 0-255, is_fade] entries")
    try:
        times = np.array([p[0] for p in data], float)
    except OverflowError:
        times = np.array([np.inf])
    if not np.isfinite(times).all() or (np.diff(times) < 0).any():
        _fail(f"drone {name!r}: lights.data: times must be finite and never go back")
    fade = np.array([bool(p[2]) if len(p) == 3 else False for p in data])
    return times, rgb, fade


def drone_input(index: int, drone) -> DroneInput:
    """Drone ``index`` (from 0) of ``input.data.swarm.drones``, validated (module docstring).

    Raises
    ------
    ShowFormatError
        One line naming the drone (by its name, else its place from 1).
    """
    own = drone.get("settings") if isinstance(drone, dict) else None
    if not isinstance(own, dict):
        _fail(f"drone {index + 1}: no settings")
    given = own.get("name")
    name = str(given) if isinstance(given, (str, int)) and str(given) else None
    called = name if name is not None else f"#{index + 1} (unnamed)"
    trajectory = own.get("trajectory")
    if not isinstance(trajectory, dict) or type(trajectory.get("version")) is not int \
            or trajectory.get("version") not in (0, 1, 2):  # true is not version 1
        _fail(f"drone {called!r}: trajectory must be an object of version 0, 1 or 2, got "
              f"{trajectory.get('version') if isinstance(trajectory, dict) else trajectory!r:.40}")
    version, controls = trajectory["version"], None
    if version == 1:
        try:
            times, positions, controls = keypoint_trajectory(trajectory, called)
        except OverflowError:
            _fail(f"input.data: drone {called!r}: a number is too large for a float")
        except ValueError as error:
            _fail(f"input.data: drone {called!r}: {error}")
    else:
        times, positions = _samples(called, trajectory)
    return DroneInput(name, version, times, positions, controls, _light_steps(called, own.get("lights")))


def parse_render_show(data, *, mode: str = "production", max_deviation_m: float = 0.05) -> RenderShow:
    """The show of a render input (module docstring).

    Parameters
    ----------
    data : dict
        ``input.data`` of the plugin's request; its drones as the plugin sends them, or already read
        (:class:`DroneInput`, as a streamed request holds them).
    mode : str
        ``production`` (samples fitted as Bézier keypoints) or ``draft`` (samples kept, straight).
    max_deviation_m : float
        For ``production``: how far the curves may be from the samples, m.

    Returns
    -------
    RenderShow

    Raises
    ------
    ShowFormatError
        One line naming what and which drone.
    """
    if mode not in RENDER_MODES:
        _fail(f"mode: {mode!r} is not one of {', '.join(RENDER_MODES)}")
    if not isinstance(data, dict):
        _fail("input.data: the show must be a JSON object")
    if data.get("version") != 1:
        _fail(f"input.data.version: must be 1, got {data.get('version')!r}")
    swarm = data.get("swarm")
    drones = swarm.get("drones") if isinstance(swarm, dict) else None
    if not isinstance(drones, list) or not drones:
        _fail("input.data: the show contains no drones")
    settings = data.get("settings") if isinstance(data.get("settings"), dict) else {}
    validation = settings.get("validation") if isinstance(settings.get("validation"), dict) else {}
    entries = [d if isinstance(d, DroneInput) else drone_input(k, d) for k, d in enumerate(drones)]
    default = drone_names(len(entries))
    names = [e.name if e.name is not None else default[k] for k, e in enumerate(entries)]
    versions = [e.version for e in entries]
    if len(set(versions)) > 1:
        other = next(k for k, v in enumerate(versions) if v != versions[0])
        _fail(f"drones {names[0]!r} and {names[other]!r} have trajectory versions {versions[0]} and "
              f"{versions[other]}; one version per show")
    if len(set(names)) != len(names):
        seen = set()
        _fail(f"two drones are named {next(n for n in names if n in seen or seen.add(n))!r}")
    times, positions = [e.time_s for e in entries], [e.position_m for e in entries]
    if versions[0] == 1:
        try:
            show = make_show(names, times, positions, [e.controls_m for e in entries])
        except ShowFormatError as error:
            _fail(f"input.data: {error}")
    elif mode == "draft":
        show = make_show(names, times, positions)
    else:
        show = join_shows(fit_samples(names[lo:lo + FIT_BLOCK], times[lo:lo + FIT_BLOCK], positions[lo:lo + FIT_BLOCK],
                                      max_deviation_m=max_deviation_m)[0] for lo in range(0, len(names), FIT_BLOCK))
    del times, positions
    lights = tuple(e.lights for e in entries)
    end_s = show.end_s
    programs = tuple(encode_lights(steps, end_s) if isinstance(steps, tuple) else steps for steps in lights)
    show = Show(show.names, show.offsets, show.time_s, show.position_m, show.control_of, show.controls_m,
                dict(validation), programs)
    environment = data.get("environment") if isinstance(data.get("environment"), dict) else {"type": "outdoor"}
    meta = data.get("meta") if isinstance(data.get("meta"), dict) else {}
    cues = settings.get("cues") if isinstance(settings.get("cues"), dict) else None
    return RenderShow(show, lights, environment, meta, cues, versions[0] != 1)
