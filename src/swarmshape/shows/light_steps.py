"""The plugin's light programs (``sbstudio/model/light_program.py``: ``[[t, [r, g, b], is_fade], ...]``)
as light steps ``(times_s (k,), rgb (k, 3) uint8, fade (k,) bool)``: their LED bytecode and their colours.

The bytecode is Skybrush's (``libskybrush`` ``src/lights/commands.h``): ``0x04 r g b d`` set and
hold, ``0x08 r g b d`` fade to, over ``d`` 20 ms ticks (LEB128), ticks from absolute times so they
do not drift; a point with ``is_fade`` is reached by fading from the previous one.
"""

from __future__ import annotations

import base64
import functools

import numpy as np

from swarmshape.shows.skyc import TICKS_PER_S, varuint

__all__ = ["encode_lights", "lights_at"]


@functools.lru_cache(maxsize=4096)
def _varuint(value: int) -> bytes:
    return varuint(value)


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
    holds = np.maximum(np.diff(ticks), 0).tolist()
    colours = [bytes(c) for c in np.asarray(rgb, np.uint8).tolist()]
    fades = np.asarray(fade, bool).tolist() + [False]
    program = bytearray()
    if ticks[0] > 0:
        program += b"\x02" + _varuint(int(ticks[0]))
    for k, (hold, colour) in enumerate(zip(holds, colours)):
        if fades[k + 1]:  # the next point is faded into
            if k == 0 or not fades[k]:
                program += b"\x04" + colour + b"\x00"
            program += b"\x08" + colours[k + 1] + _varuint(hold)
        elif k > 0 and fades[k] and hold == 0:
            continue
        else:
            program += b"\x04" + colour + _varuint(hold)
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
