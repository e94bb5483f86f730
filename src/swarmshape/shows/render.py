"""Skybrush Studio's render input (the show the plugin's ``export()`` sends) to a ``.skyc`` or a zipped CSV.

The input, as ``sbstudio/api/studio.py`` ``export()`` in skybrush-io/studio-blender builds it
(``data["input"]["data"]``)::

    {"version": 1, "environment": {"type": "outdoor", ...}, "settings": {"cues": {...},
     "validation": {"maxAltitude", "maxVelocityXY", "maxVelocityZ", "minDistance", "minNavAltitude",
                    "maxVelocityZUp"?}},
     "swarm": {"drones": [{"type": "generic", "settings": {"name", "lights": {"version": 1, "data": [...]},
                                                           "trajectory": {"version": 0 | 1 | 2, "points": ...}}}]},
     "meta": {"title"?, ...}, "media": {...}}

Trajectories (``sbstudio/model/trajectory.py`` ``Trajectory.as_dict``): version 2 (the plugin's
default) is ``points``: base64 of little-endian float32 ``t, x, y, z`` per sample; version 0 the same
samples as ``[[t, x, y, z], ...]``; version 1 keypoints ``[[t, [x, y, z], [control points]], ...]``
(read by :func:`~swarmshape.shows.skyc_read.show_from_spec`, Skybrush's rules). Samples (versions 0
and 2) are the positions of the drone at those times, straight between them as the plugin says; a
``production`` render fits cubic Bézier keypoints within ``max_deviation_m`` (default 5 cm) of them
(:func:`~swarmshape.shows.skyc.fit_samples`), a ``draft`` keeps every sample as a straight keypoint
(exact, no fitting, larger file). Lights (``sbstudio/model/light_program.py``): ``data`` is
``[[t, [r, g, b], is_fade], ...]``; written as Skybrush's LED bytecode (``libskybrush``
``src/lights/commands.h``): ``0x04 r g b d`` set and hold, ``0x08 r g b d`` fade to, over ``d``
20 ms ticks (LEB128), ticks from absolute times so they do not drift; a point with ``is_fade`` is
reached by fading from the previous one. A light program already in bytecode (a base64 string) is
kept as it is.

Everything is validated first, with one line naming the drone: no drones, mixed trajectory
versions, a sample list that is not ``t, x, y, z`` floats, non-finite numbers, times that go back or
stand still (:class:`~swarmshape.shows.keyframes.ShowFormatError`).
"""

from __future__ import annotations

import base64
import binascii
import io
import json
import math
import zipfile
from dataclasses import dataclass, field

import numpy as np

from swarmshape.shows.keyframes import Show, ShowFormatError, drone_names, make_show
from swarmshape.shows.skyc import fit_samples, varuint
from swarmshape.shows.skyc_read import show_from_spec
from swarmshape.shows.skyc_text import skyc_bytes

__all__ = ["RenderShow", "parse_render_show", "render_skyc", "render_csv", "encode_lights", "lights_at",
           "RENDER_MODES", "CHECK_MEMBER"]

RENDER_MODES = ("production", "draft")
CHECK_MEMBER = "swarmshape/show-check.json"  # the show check's report inside a rendered .skyc
TICKS_PER_S = 50
_PREFIX = b'{"version":1,"environment":{"type":"outdoor"},'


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
        table = np.frombuffer(raw, "<f4").reshape(-1, 4).astype(np.float64)
    else:
        if not isinstance(points, list) or not all(isinstance(p, list) and len(p) == 4 and
                                                   all(type(v) in (int, float) for v in p) for p in points):
            _fail(f"drone {name!r}: trajectory version 0: points must be [t, x, y, z] numbers")
        table = np.asarray(points, np.float64).reshape(-1, 4)
    if table.shape[0] == 0:
        _fail(f"drone {name!r}: trajectory has no points")
    return table[:, 0], table[:, 1:]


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
    try:
        ok = all(isinstance(p, list) and len(p) in (2, 3) and type(p[0]) in (int, float) and isinstance(p[1], list)
                 and len(p[1]) == 3 and all(type(c) is int and 0 <= c <= 255 for c in p[1]) for p in data)
    except TypeError:
        ok = False
    if not ok:
        _fail(f"drone {name!r}: lights.data must be [t, [r, g, b] integers 0-255, is_fade] entries")
    times = np.array([p[0] for p in data], float)
    if not np.isfinite(times).all() or (np.diff(times) < 0).any():
        _fail(f"drone {name!r}: lights.data: times must be finite and never go back")
    rgb = np.array([p[1] for p in data], np.uint8)
    fade = np.array([bool(p[2]) if len(p) == 3 else False for p in data])
    return times, rgb, fade


def parse_render_show(data, *, mode: str = "production", max_deviation_m: float = 0.05) -> RenderShow:
    """The show of a render input (module docstring).

    Parameters
    ----------
    data : dict
        ``input.data`` of the plugin's request.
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
    default = drone_names(len(drones))
    names, versions, lights = [], [], []
    for index, drone in enumerate(drones):
        own = drone.get("settings") if isinstance(drone, dict) else None
        if not isinstance(own, dict):
            _fail(f"drone {index + 1}: no settings")
        name = own.get("name")
        name = str(name) if isinstance(name, (str, int)) and str(name) else default[index]
        trajectory = own.get("trajectory")
        if not isinstance(trajectory, dict) or trajectory.get("version") not in (0, 1, 2):
            _fail(f"drone {name!r}: trajectory must be an object of version 0, 1 or 2, got "
                  f"{trajectory.get('version') if isinstance(trajectory, dict) else trajectory!r:.40}")
        names.append(name)
        versions.append(trajectory["version"])
        lights.append(_light_steps(name, own.get("lights")))
    if len(set(versions)) > 1:
        other = next(k for k, v in enumerate(versions) if v != versions[0])
        _fail(f"drones {names[0]!r} and {names[other]!r} have trajectory versions {versions[0]} and "
              f"{versions[other]}; one version per show")
    if len(set(names)) != len(names):
        _fail(f"two drones are named {next(n for n in names if names.count(n) > 1)!r}")
    if versions[0] == 1:
        show = show_from_spec({"version": 1, "swarm": {"drones": [
            {"settings": {"name": n, "trajectory": d["settings"]["trajectory"]}} for n, d in zip(names, drones)]},
            "settings": {"validation": validation}}, "input.data")
        sampled = False
    else:
        times, positions = zip(*(_samples(n, d["settings"]["trajectory"]) for n, d in zip(names, drones)))
        if mode == "draft":
            show = make_show(names, times, positions, validation=validation)
        else:
            samples = make_show(names, times, positions)  # names the drone of a bad sample before fitting
            del samples
            show, _ = fit_samples(names, times, positions, max_deviation_m=max_deviation_m)
            show = Show(show.names, show.offsets, show.time_s, show.position_m, show.control_of, show.controls_m,
                        dict(validation), None)
        sampled = True
    programs = tuple(encode_lights(steps, show.end_s) if isinstance(steps, tuple) else steps for steps in lights)
    show = Show(show.names, show.offsets, show.time_s, show.position_m, show.control_of, show.controls_m,
                dict(validation), programs)
    environment = data.get("environment") if isinstance(data.get("environment"), dict) else {"type": "outdoor"}
    meta = data.get("meta") if isinstance(data.get("meta"), dict) else {}
    cues = settings.get("cues") if isinstance(settings.get("cues"), dict) else None
    return RenderShow(show, tuple(lights), environment, meta, cues, sampled)


def encode_lights(steps, end_s: float) -> str:
    """Base64 LED bytecode of light steps.

    Parameters
    ----------
    steps : (ndarray, ndarray, ndarray)
        ``times_s`` (k,), ``rgb`` (k, 3) 0-255 and ``fade`` (k,) bool: a point with ``fade`` is
        reached by fading from the previous point's colour, else set at its time.
    end_s : float
        s: the last colour is held until then.

    Returns
    -------
    str
        Black until the first point (module docstring for the commands).
    """
    times, rgb, fade = steps
    ticks = np.round(np.append(times, max(float(end_s), float(times[-1]))) * TICKS_PER_S).astype(np.int64)
    program = bytearray()
    if ticks[0] > 0:
        program += b"\x02" + varuint(int(ticks[0]))
    for k in range(len(times)):
        hold = int(max(ticks[k + 1] - ticks[k], 0))
        colour = bytes(int(c) for c in rgb[k])
        fades_next = k + 1 < len(times) and bool(fade[k + 1])
        if fades_next:
            if k == 0 or not fade[k]:
                program += b"\x04" + colour + b"\x00"
            program += b"\x08" + bytes(int(c) for c in rgb[k + 1]) + varuint(hold)
        elif k > 0 and fade[k] and hold == 0:
            continue
        else:
            program += b"\x04" + colour + varuint(hold)
    program.append(0x00)
    return base64.b64encode(bytes(program)).decode("ascii")


def lights_at(steps, time_s) -> np.ndarray:
    """(T, 3) int: the colour of light ``steps`` (as :func:`encode_lights` takes them, or None:
    white) at ``time_s`` (T,): black before the first point, faded linearly where a point fades."""
    time_s = np.asarray(time_s, float)
    if steps is None or isinstance(steps, str):
        return np.full((time_s.size, 3), 255, np.int64)
    times, rgb, fade = steps
    k = np.searchsorted(times, time_s, side="right") - 1
    out = np.zeros((time_s.size, 3))
    on = k >= 0
    out[on] = rgb[k[on]]
    nxt = np.minimum(k + 1, len(times) - 1)
    fading = on & (k + 1 < len(times)) & fade[nxt]
    if fading.any():
        a, b = times[k[fading]], times[nxt[fading]]
        u = np.where(b > a, (time_s[fading] - a) / np.where(b > a, b - a, 1.0), 1.0)[:, None]
        out[fading] = rgb[k[fading]] + u * (rgb[nxt[fading]].astype(float) - rgb[k[fading]])
    return np.round(out).astype(np.int64)


def _show_json(render: RenderShow) -> bytes:
    title = render.meta.get("title") if isinstance(render.meta.get("title"), str) else "swarmshape"
    text = skyc_bytes(render.show, title)
    if not text.startswith(_PREFIX):  # skyc_bytes's fixed head, replaced by the input's environment and settings
        raise AssertionError("skyc_bytes changed its head")
    settings = {"validation": render.show.validation}
    if render.cues is not None:
        settings["cues"] = render.cues
    head = json.dumps({"environment": render.environment, "settings": settings}, allow_nan=False)[1:-1].encode()
    return b'{"version":1,' + head + b"," + text[len(_PREFIX):]


def render_skyc(render: RenderShow, check=None) -> bytes:
    """The ``.skyc`` bytes of ``render``: ``show.json`` (version 1; the input's environment,
    ``settings.validation`` and cues) and, when ``check`` (a
    :class:`~swarmshape.shows.show_check.ShowCheck`) is given, its full report as
    :data:`CHECK_MEMBER` (JSON)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        archive.writestr("show.json", _show_json(render))
        if check is not None:
            archive.writestr(CHECK_MEMBER, json.dumps(check.to_dict(), allow_nan=False, default=float))
    return buffer.getvalue()


def render_csv(render: RenderShow, fps: float = 4.0) -> bytes:
    """Skybrush's zipped CSV of ``render`` (the layout of the plugin's importer and of
    :func:`~swarmshape.shows.skybrush.export_skybrush`): one ``NAME.csv`` per drone, header
    ``Time_msec,X,Y,Z,R,G,B``, rows every ``1 / fps`` s from the show's start to its end (and at the
    end), positions of the written curves to the mm, colours of the light program."""
    if not (isinstance(fps, (int, float)) and not isinstance(fps, bool) and math.isfinite(fps) and 0 < fps <= 1000):
        raise ShowFormatError(f"parameters.fps: must be a number in (0, 1000], got {fps!r}")
    show = render.show
    times = np.arange(show.start_s, show.end_s + 1e-9, 1.0 / fps)
    if times[-1] < show.end_s - 1e-9:
        times = np.append(times, show.end_s)
    ms = np.round(times * 1000.0).astype(np.int64)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for start in range(0, show.n_drones, 256):
            block = np.arange(start, min(start + 256, show.n_drones))
            positions = show.positions_at(times, block)
            for j, i in enumerate(block):
                rgb = lights_at(render.lights[i], times)
                table = np.column_stack([ms, np.round(positions[j] * 1000.0).astype(np.int64), rgb])
                rows = "\n".join(f"{r[0]},{r[1] / 1000:.3f},{r[2] / 1000:.3f},{r[3] / 1000:.3f},{r[4]},{r[5]},{r[6]}"
                                 for r in table.tolist())
                archive.writestr(f"{show.names[i]}.csv", "Time_msec,X,Y,Z,R,G,B\n" + rows + "\n")
    return buffer.getvalue()
