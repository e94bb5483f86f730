"""The text of a ``.skyc``'s ``show.json`` (format in :mod:`swarmshape.shows.skyc`), written fast:
the keypoints of every drone go into one byte buffer in compiled code, numbers as milli-units
(times in ms, positions in mm) printed as fixed-point decimals, the rest with :mod:`json`.
"""

from __future__ import annotations

import json

import numpy as np
from numba import njit

from swarmshape.shows.keyframes import Show

__all__ = ["skyc_bytes"]

_DIGITS = np.frombuffer(b"0123456789", np.uint8)


@njit(cache=True)
def _put_milli(buf, at, value):
    """Write ``value`` thousandths as a JSON number (``-12.5``, ``3``)."""
    if value < 0:
        buf[at] = 45  # '-'
        at += 1
        value = -value
    whole, frac = value // 1000, value % 1000
    n, rest = 1, whole
    while rest >= 10:
        rest //= 10
        n += 1
    for d in range(n - 1, -1, -1):
        buf[at + d] = _DIGITS[whole % 10]
        whole //= 10
    at += n
    if frac:
        buf[at] = 46  # '.'
        at += 1
        scale = 100
        while frac:
            buf[at] = _DIGITS[frac // scale]
            at += 1
            frac %= scale
            scale //= 10
    return at


@njit(cache=True)
def _put(buf, at, text):
    for b in range(text.size):
        buf[at + b] = text[b]
    return at + text.size


@njit(cache=True)
def _point(buf, at, values, row):
    buf[at] = 91  # '['
    at += 1
    for c in range(3):
        if c:
            buf[at] = 44  # ','
            at += 1
        at = _put_milli(buf, at, values[row, c])
    buf[at] = 93  # ']'
    return at + 1


@njit(cache=True)
def _trajectories(offsets, t_ms, p_mm, control_of, c_mm, head, tail, buf, starts):
    """Each drone's ``{"version":1,"points":[...]}`` into ``buf``; ``starts`` (N + 1,) its byte ranges."""
    at = 0
    for i in range(offsets.size - 1):
        starts[i] = at
        at = _put(buf, at, head)
        for k in range(offsets[i], offsets[i + 1]):
            if k > offsets[i]:
                buf[at] = 44
                at += 1
            buf[at] = 91
            at = _put_milli(buf, at + 1, t_ms[k])
            buf[at] = 44
            at = _point(buf, at + 1, p_mm, k)
            buf[at], buf[at + 1] = 44, 91  # ',['
            at += 2
            row = control_of[k] if control_of.size else -1
            if row >= 0:
                at = _point(buf, at, c_mm[row], 0)
                buf[at] = 44
                at = _point(buf, at + 1, c_mm[row], 1)
            buf[at], buf[at + 1] = 93, 93  # ']]'
            at += 2
        at = _put(buf, at, tail)
    starts[offsets.size - 1] = at
    return at


def skyc_bytes(show: Show, title: str = "swarmshape") -> bytes:
    """The ``show.json`` text of ``show``.

    Parameters
    ----------
    show : Show
        Its names, keypoints (times to whole ms, positions to mm) and light programs.
    title : str
        ``meta.title``.

    Returns
    -------
    bytes
        UTF-8 JSON: version 1, outdoor, one generic drone per drone with ``name``, ``home`` (its
        first keypoint), trajectory version 1 and, when it has one, its light program.
    """
    t_ms = np.round(show.time_s * 1000.0).astype(np.int64)
    p_mm = np.round(np.asarray(show.position_m, float) * 1000.0).astype(np.int64)
    c_mm = np.round(show.controls_m * 1000.0).astype(np.int64).reshape(-1, 2, 3)
    largest = max(int(np.abs(t_ms).max()), int(np.abs(p_mm).max()), int(np.abs(c_mm).max()) if c_mm.size else 0)
    width = len(str(largest)) + 3  # digits, sign, point
    buf = np.empty(show.n_keypoints * (10 * width + 16) + show.n_drones * 64, np.uint8)
    starts = np.empty(show.n_drones + 1, np.int64)
    head, tail = np.frombuffer(b'{"version":1,"points":[', np.uint8), np.frombuffer(b"]}", np.uint8)
    _trajectories(show.offsets, t_ms, p_mm, show.control_of, c_mm, head, tail, buf, starts)
    text = buf.tobytes()
    drones = []
    for i, name in enumerate(show.names):
        home = [round(float(x), 3) for x in show.position_m[show.offsets[i]]]
        settings = b'{"name":' + json.dumps(name).encode() + b',"home":' + json.dumps(home).encode()
        settings += b',"trajectory":' + text[starts[i]:starts[i + 1]]
        if show.lights is not None and show.lights[i] is not None:
            settings += b',"lights":{"version":1,"data":"' + show.lights[i].encode("ascii") + b'"}'
        drones.append(b'{"type":"generic","settings":' + settings + b"}}")
    meta = json.dumps({"title": title, "generator": "swarmshape"}).encode()
    return (b'{"version":1,"environment":{"type":"outdoor"},"meta":' + meta + b',"swarm":{"drones":['
            + b",".join(drones) + b"]}}")
