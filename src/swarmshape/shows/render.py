"""Skybrush Studio's render outputs: a :class:`~swarmshape.shows.render_input.RenderShow` (the show the
plugin's ``export()`` sends, read by :mod:`swarmshape.shows.render_input`) to a ``.skyc`` or a zipped CSV
(the light programs: :mod:`swarmshape.shows.light_steps`).
"""

from __future__ import annotations

import io
import json
import math
import zipfile

import numpy as np
from numba import njit

from swarmshape.shows.keyframes import ShowFormatError
from swarmshape.shows.light_steps import encode_lights, lights_at
from swarmshape.shows.render_input import RENDER_MODES, DroneInput, RenderShow, drone_input, parse_render_show
from swarmshape.shows.skyc_text import skyc_bytes

__all__ = ["RenderShow", "DroneInput", "drone_input", "parse_render_show", "render_skyc", "render_csv",
           "encode_lights", "lights_at", "RENDER_MODES", "CHECK_MEMBER"]

CSV_HEADER = b"Time_msec,X,Y,Z,R,G,B\n"
CHECK_MEMBER = "swarmshape/show-check.json"  # the show check's report inside a rendered .skyc
_PREFIX = b'{"version":1,"environment":{"type":"outdoor"},'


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


@njit(cache=True)
def _digits(value, out, at):
    """``value`` >= 0 in decimal at ``out[at:]``; the position after it."""
    if value == 0:
        out[at] = 48
        return at + 1
    start = at
    while value > 0:
        out[at] = 48 + value % 10
        value //= 10
        at += 1
    out[start:at] = out[start:at][::-1].copy()
    return at


@njit(cache=True)
def _rows(table, out):
    at = 0
    for r in range(table.shape[0]):
        for c in range(7):
            value = table[r, c]
            if value < 0:
                out[at] = 45  # "-"
                at += 1
                value = -value
            if 1 <= c <= 3:  # millimetres as metres with three decimals
                at = _digits(value // 1000, out, at)
                out[at] = 46  # "."
                fraction = value % 1000
                out[at + 1] = 48 + fraction // 100
                out[at + 2] = 48 + fraction // 10 % 10
                out[at + 3] = 48 + fraction % 10
                at += 4
            else:
                at = _digits(value, out, at)
            out[at] = 44 if c < 6 else 10  # "," or a new line
            at += 1
    return at


def csv_rows(table) -> bytes:
    """The CSV rows ``ms,x,y,z,r,g,b`` (a new line after each) of ``table`` (T, 7) int64: time in ms,
    position in mm (written in metres to three decimals, as ``f"{mm / 1000:.3f}"`` writes it), colour;
    compiled (no Python formatting per row)."""
    table = np.ascontiguousarray(table, np.int64)
    out = np.empty(table.shape[0] * 7 * 21 + 1, np.uint8)  # an int64 is at most 20 digits and a sign
    return out[:_rows(table, out)].tobytes()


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
                archive.writestr(f"{show.names[i]}.csv", CSV_HEADER + csv_rows(table))
    return buffer.getvalue()
