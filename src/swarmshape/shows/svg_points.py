"""Points sampled evenly along the paths of an SVG drawing: Skybrush Studio's ``create-static-formation``.

The SVG is parsed by svgpathtools (``Document.from_svg_string`` and ``flattened_paths``: ``path``,
``line``, ``polyline``, ``polygon``, ``rect``, ``circle``, ``ellipse``, in groups at any depth), with
every ``transform`` of the element and of its groups applied (an unreadable transform is an error). Every path's corners —
its ends, unless it is closed, and every node where the direction turns by more than ``angle_deg``
— get a point first (when there are more corners than points, an even choice of them); the other
points go to the pieces between corners in proportion to their length (largest remainders) and are
spaced evenly by arc length inside each piece. Each point takes its path's colour: ``stroke``, else
``fill`` (attribute or ``style``, the element's own, else its nearest group's), as ``#rgb``, ``#rrggbb``, ``rgb(r, g, b)`` or a basic colour name;
white otherwise.

Coordinates: the drawing is centred on its bounding box and scaled so that its larger extent is
``size`` m; a point is ``[up, across, 0]`` — ``up`` the drawing's vertical (SVG y points down, so
``up = -y``), ``across`` its horizontal — because the plugin places the answer's ``(x, y)`` at
Blender's ``(z, y)`` ("rotate from XY to ZY plane", ``add_markers_from_svg.py`` in
skybrush-io/studio-blender).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

__all__ = ["SvgPoints", "svg_points", "MAX_SVG_POINTS"]

MAX_SVG_POINTS = 25_000
_NAMED = {"black": (0, 0, 0), "white": (255, 255, 255), "red": (255, 0, 0), "lime": (0, 255, 0),
          "green": (0, 128, 0), "blue": (0, 0, 255), "yellow": (255, 255, 0), "cyan": (0, 255, 255),
          "aqua": (0, 255, 255), "magenta": (255, 0, 255), "fuchsia": (255, 0, 255), "orange": (255, 165, 0),
          "purple": (128, 0, 128), "gray": (128, 128, 128), "grey": (128, 128, 128), "pink": (255, 192, 203)}


@dataclass(frozen=True, eq=False)
class SvgPoints:
    """``points`` (n, 3) m and ``colors`` (n, 3) int 0-255; ``corners``: how many points sit on corners."""

    points: np.ndarray
    colors: np.ndarray
    corners: int


def _colour(chain):
    """The first colour that ``chain`` (the element's attributes, then its groups', innermost first) gives."""
    for attributes in chain:
        colour = _own_colour(attributes)
        if colour is not None:
            return colour
    return (255, 255, 255)


def _own_colour(attributes: dict):
    style = dict(part.split(":", 1) for part in attributes.get("style", "").split(";") if ":" in part)
    style = {k.strip(): v.strip() for k, v in style.items()}
    for key in ("stroke", "fill"):
        value = (style.get(key) or attributes.get(key) or "").strip().lower()
        if not value or value in ("none", "transparent"):
            continue
        if re.fullmatch(r"#[0-9a-f]{6}", value):
            return tuple(int(value[k:k + 2], 16) for k in (1, 3, 5))
        if re.fullmatch(r"#[0-9a-f]{3}", value):
            return tuple(int(c * 2, 16) for c in value[1:])
        match = re.fullmatch(r"rgb\(\s*(\d+)\s*,\s*(\d+)\s*,\s*(\d+)\s*\)", value)
        if match:
            return tuple(min(int(v), 255) for v in match.groups())
        if value in _NAMED:
            return _NAMED[value]
    return None


def _drawn_paths(source: str):
    """(path with every transform applied, the colour chain of its element) for each drawable element."""
    from svgpathtools import Document
    from svgpathtools.document import flattened_paths

    document = Document.from_svg_string(source)
    root = document.tree.getroot()
    parents = {child: parent for parent in root.iter() for child in parent}
    drawn = []
    for path in flattened_paths(root, strict_transform_parsing=True):
        chain, element = [], path.element
        while element is not None:
            chain.append(element.attrib)
            element = parents.get(element)
        drawn.append((path, chain))
    return drawn


def _pieces(path, angle_deg: float):
    """The path cut at its corners: a list of (segments, is_closed_loop) runs and the corner points."""
    segments = [s for s in path if s.length() > 1e-12]
    if not segments:
        return [], []
    closed = abs(segments[0].start - segments[-1].end) < 1e-9
    cut = []
    for k in range(1, len(segments) + (1 if closed else 0)):
        before, after = segments[k - 1], segments[k % len(segments)]
        a, b = before.unit_tangent(1.0), after.unit_tangent(0.0)
        turn = math.degrees(abs(math.atan2((a.conjugate() * b).imag, (a.conjugate() * b).real)))
        if turn > angle_deg:
            cut.append(k % len(segments))
    if not closed:
        runs = [segments[i:j] for i, j in zip([0] + cut, cut + [len(segments)]) if j > i]
        corners = [segments[0].start] + [segments[k].start for k in cut] + [segments[-1].end]
        return runs, corners
    if not cut:
        return [segments], []  # a smooth loop: no corner
    order = segments[cut[0]:] + segments[:cut[0]]
    shifted = [k - cut[0] if k >= cut[0] else k - cut[0] + len(segments) for k in cut]
    runs = [order[i:j] for i, j in zip(shifted, shifted[1:] + [len(segments)])]
    return runs, [segments[k].start for k in cut]


def _along(run, count: int, with_ends: bool):
    """``count`` points evenly by arc length strictly inside ``run`` (or, ``with_ends``, over all of it)."""
    lengths = np.array([s.length() for s in run])
    total = lengths.sum()
    at = np.linspace(0.0, total, count) if with_ends else (np.arange(1, count + 1) / (count + 1)) * total
    edges = np.concatenate([[0.0], np.cumsum(lengths)])
    out = []
    for s in at:
        k = min(int(np.searchsorted(edges, s, side="right")) - 1, len(run) - 1)
        local = (s - edges[k]) / lengths[k] if lengths[k] > 0 else 0.0
        seg = run[k]
        out.append(seg.point(seg.ilength(min(max(local, 0.0), 1.0) * lengths[k], s_tol=1e-6))
                   if 0 < local < 1 else seg.point(min(max(local, 0.0), 1.0)))
    return out


def svg_points(source: str, n: int, *, size: float = 100.0, angle_deg: float = 30.0) -> SvgPoints:
    """``n`` points along the paths of the SVG ``source`` (module docstring).

    Parameters
    ----------
    source : str
        The SVG document's text.
    n : int
        How many points, 1 to :data:`MAX_SVG_POINTS`.
    size : float
        The larger extent of the result, m (> 0).
    angle_deg : float
        A node where the direction turns by more than this is a corner.

    Returns
    -------
    SvgPoints

    Raises
    ------
    ValueError
        One line: no drawable path, an unparsable document, bad arguments.
    """
    from xml.etree.ElementTree import ParseError
    from xml.parsers.expat import ExpatError

    if not (isinstance(n, int) and 1 <= n <= MAX_SVG_POINTS):
        raise ValueError(f"n: must be an integer from 1 to {MAX_SVG_POINTS}, got {n!r}")
    if not (math.isfinite(size) and size > 0) or not math.isfinite(angle_deg):
        raise ValueError(f"size and angle: must be finite numbers, size positive (got {size!r}, {angle_deg!r})")
    try:
        drawn = _drawn_paths(source)
    except (ParseError, ExpatError, ValueError, IndexError, KeyError, TypeError, AttributeError) as error:
        raise ValueError(f"source: not an SVG document svgpathtools can read ({type(error).__name__}: "
                         f"{str(error).splitlines()[0] if str(error) else ''})") from None
    runs, corners = [], []  # runs: (segments, colour, length); corners: (point, colour)
    for path, chain in drawn:
        colour = _colour(chain)
        pieces, ends = _pieces(path, float(angle_deg))
        runs += [(piece, colour, sum(s.length() for s in piece), not ends) for piece in pieces]
        corners += [(point, colour) for point in ends]
    total = sum(r[2] for r in runs)
    if not runs or total <= 0:
        raise ValueError("source: the SVG has no path of any length to sample")
    if len(corners) >= n:
        chosen = np.round(np.linspace(0, len(corners) - 1, n)).astype(int) if n > 1 else [0]
        placed = [corners[k] for k in chosen]
        kept = n
    else:
        placed, rest = list(corners), n - len(corners)
        share = np.array([r[2] for r in runs]) / total * rest
        counts = np.floor(share).astype(int)
        for k in np.argsort(-(share - counts), kind="stable")[:rest - counts.sum()]:
            counts[k] += 1
        for (piece, colour, _, loop), count in zip(runs, counts):
            if count:
                placed += [(p, colour) for p in _along(piece, count + (1 if loop else 0), with_ends=loop)
                           [:count]] if loop else [(p, colour) for p in _along(piece, count, with_ends=False)]
        kept = len(corners)
    xy = np.array([[p.real, p.imag] for p, _ in placed])
    low, high = xy.min(axis=0), xy.max(axis=0)
    extent = float((high - low).max())
    scale = size / extent if extent > 0 else 1.0
    centred = (xy - (low + high) / 2) * scale
    points = np.column_stack([-centred[:, 1], centred[:, 0], np.zeros(len(xy))])
    colours = np.array([c for _, c in placed], np.int64)
    return SvgPoints(points, colours, kept)
