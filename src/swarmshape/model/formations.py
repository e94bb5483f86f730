"""Formation templates: slot offsets relative to the leader, in the formation frame.

The formation frame has ``x`` forward (the leader's heading), ``y`` to the left and ``z`` up, in
metres. Offsets never include the leader's own position (0, 0, 0).

Interpretation of the paper's "layers" (Tables 2 and 3 leave it open): a *layer* is a copy of
the planar pattern stacked **upwards** by ``layer_spacing_m`` (layer 0 at the leader's altitude).
Upwards, so that no slot lies below the leader: Experiment 1's target altitude is z = 0 m.
Followers are spread over the layers as evenly as the geometry allows: round-robin for V and
lines, in proportion to the circumference for circles (equal arc spacing on every ring).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmshape.model.points import read_points_csv

__all__ = [
    "make_formation",
    "Formation",
    "v_formation",
    "circle_formation",
    "lines_formation",
    "grid_formation",
    "sphere_formation",
    "torus_formation",
    "custom_formation",
    "yaw_rotation",
    "heading_yaw",
    "slot_positions",
]


@dataclass(frozen=True, eq=False)
class Formation:
    """A named set of slot offsets.

    Attributes
    ----------
    name : str
    offsets : (M, 3) float64 ndarray — m, formation frame (x forward, y left, z up)
    """

    name: str
    offsets: np.ndarray

    @property
    def n_slots(self) -> int:
        return int(self.offsets.shape[0])


def _positive(value: float, name: str) -> float:
    if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name}: must be a positive finite number, got {value!r}")
    return float(value)


def _count(value: int, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _round_robin(n_slots: int, n_groups: int):
    """Group index and rank within the group for slots dealt round-robin over ``n_groups``."""
    k = np.arange(n_slots)
    return k % n_groups, k // n_groups


def v_formation(n_slots: int, *, angle_deg: float = 60.0, layers: int = 3,
                layer_spacing_m: float = 50.0, spacing_m: float = 100.0) -> Formation:
    """Multi-layer V: two arms trailing the leader at ``±angle_deg / 2`` from the rear axis.

    In each layer, slots alternate left and right arm; the ``r``-th slot of an arm sits
    ``r * spacing_m`` (r = 1, 2, ...) from the apex (the leader) along the arm.
    """
    n_slots = _count(n_slots, "n_slots")
    layers = _count(layers, "layers")
    if not (isinstance(angle_deg, (int, float)) and 0 < angle_deg < 180):
        raise ValueError(f"angle_deg: must be in (0, 180), got {angle_deg!r}")
    layer_spacing_m = _positive(layer_spacing_m, "layer_spacing_m")
    spacing_m = _positive(spacing_m, "spacing_m")
    layer, rank = _round_robin(n_slots, layers)
    side = np.where(rank % 2 == 0, 1.0, -1.0)  # left, right, left, ...
    reach = (rank // 2 + 1) * spacing_m
    half = math.radians(angle_deg) / 2
    offsets = np.stack([-reach * math.cos(half), side * reach * math.sin(half), layer * layer_spacing_m], axis=1)
    return Formation("v", offsets)


def circle_formation(n_slots: int, *, layers: int = 3, layer_spacing_m: float = 50.0,
                     radius_m: float = 200.0, radius_step_m: float = 200.0) -> Formation:
    """Multi-layer circle: layer ``l`` is a horizontal ring of radius ``radius_m + l*radius_step_m``.

    Slots are split over the rings in proportion to their circumference (largest remainder), so
    the arc spacing is as equal as possible; each ring starts at the formation's forward axis.
    ``radius_step_m = 0`` gives identical stacked rings.
    """
    n_slots = _count(n_slots, "n_slots")
    layers = _count(layers, "layers")
    layer_spacing_m = _positive(layer_spacing_m, "layer_spacing_m")
    radius_m = _positive(radius_m, "radius_m")
    if not (math.isfinite(radius_step_m) and radius_step_m >= 0):
        raise ValueError(f"radius_step_m: must be a finite number >= 0, got {radius_step_m!r}")
    radii = radius_m + radius_step_m * np.arange(layers)
    counts = _split_proportionally(n_slots, radii)
    pieces = []
    for layer, (radius, count) in enumerate(zip(radii, counts)):
        angle = 2 * np.pi * np.arange(count) / max(count, 1)
        pieces.append(np.stack([radius * np.cos(angle), radius * np.sin(angle),
                                np.full(count, layer * layer_spacing_m)], axis=1))
    return Formation("circle", np.concatenate(pieces, axis=0))


def _split_proportionally(total: int, weights: np.ndarray) -> np.ndarray:
    share = total * weights / weights.sum()
    counts = np.floor(share).astype(int)
    remainder_order = np.argsort(-(share - counts), kind="stable")
    counts[remainder_order[: total - counts.sum()]] += 1
    return counts


def lines_formation(n_slots: int, *, lines: int = 3, line_spacing_m: float = 50.0,
                    spacing_m: float = 100.0) -> Formation:
    """Parallel lines (columns) trailing the leader, side by side ``line_spacing_m`` apart.

    The lines are centred on the leader's track; slot ``r`` of a line is ``(r+1) * spacing_m``
    behind the leader. Slots are dealt round-robin over the lines.
    """
    n_slots = _count(n_slots, "n_slots")
    lines = _count(lines, "lines")
    line_spacing_m = _positive(line_spacing_m, "line_spacing_m")
    spacing_m = _positive(spacing_m, "spacing_m")
    line, rank = _round_robin(n_slots, lines)
    lateral = (line - (lines - 1) / 2) * line_spacing_m
    offsets = np.stack([-(rank + 1) * spacing_m, lateral, np.zeros(n_slots)], axis=1)
    return Formation("lines", offsets)


def grid_formation(n_slots: int, *, columns: int = 10, spacing_m: float = 50.0) -> Formation:
    """A horizontal grid trailing the leader: ``columns`` wide, rows ``spacing_m`` apart."""
    n_slots = _count(n_slots, "n_slots")
    columns = _count(columns, "columns")
    spacing_m = _positive(spacing_m, "spacing_m")
    k = np.arange(n_slots)
    row, column = k // columns, k % columns
    offsets = np.stack([-(row + 1) * spacing_m, (column - (columns - 1) / 2) * spacing_m,
                        np.zeros(n_slots)], axis=1)
    return Formation("grid", offsets)


def sphere_formation(n_slots: int, *, radius_m: float = 200.0) -> Formation:
    """A spherical shell around the leader: Fibonacci-lattice points (near-uniform spacing)."""
    n_slots = _count(n_slots, "n_slots")
    radius_m = _positive(radius_m, "radius_m")
    k = np.arange(n_slots) + 0.5
    z = 1 - 2 * k / n_slots
    azimuth = np.pi * (1 + 5 ** 0.5) * k
    ring = np.sqrt(1 - z * z)
    offsets = radius_m * np.stack([ring * np.cos(azimuth), ring * np.sin(azimuth), z], axis=1)
    return Formation("sphere", offsets)


def _torus_rings(radius_m, tube_radius_m, spacing_m):
    """Points on the torus in rings around the tube, rings ``spacing · √3/2`` apart along it and
    points ``spacing`` apart along each ring, alternate rings shifted by half (a hexagonal pattern)."""
    n_rings = max(3, int(round(2 * np.pi * tube_radius_m / (spacing_m * 3 ** 0.5 / 2))))
    points = []
    for i, tube in enumerate(2 * np.pi * np.arange(n_rings) / n_rings):
        spoke = radius_m + tube_radius_m * np.cos(tube)
        count = max(1, int(np.floor(2 * np.pi * spoke / spacing_m)))
        ring = 2 * np.pi * (np.arange(count) + 0.5 * (i % 2)) / count
        points.append(np.stack([spoke * np.cos(ring), spoke * np.sin(ring),
                                np.full(count, tube_radius_m * np.sin(tube))], axis=1))
    return np.vstack(points)


def torus_formation(n_slots: int, *, radius_m: float = 200.0, tube_radius_m: float = 50.0) -> Formation:
    """A torus around the leader (axis vertical): ring radius ``radius_m``, tube radius
    ``tube_radius_m`` (< ``radius_m``), points spread evenly over its surface on a near-hexagonal
    pattern of rings around the tube; the spacing is the largest that gives ``n_slots`` points
    (the few extra ones are dropped evenly)."""
    n_slots = _count(n_slots, "n_slots")
    radius_m = _positive(radius_m, "radius_m")
    tube_radius_m = _positive(tube_radius_m, "tube_radius_m")
    if tube_radius_m >= radius_m:
        raise ValueError(f"tube_radius_m: must be smaller than radius_m ({radius_m}), got {tube_radius_m}")
    area = 4 * np.pi ** 2 * radius_m * tube_radius_m
    spacing = (area / n_slots / (3 ** 0.5 / 2)) ** 0.5
    points = _torus_rings(radius_m, tube_radius_m, spacing)
    while points.shape[0] < n_slots:
        spacing *= 0.995
        points = _torus_rings(radius_m, tube_radius_m, spacing)
    keep = np.round(np.linspace(0, points.shape[0] - 1, n_slots)).astype(int)
    return Formation("torus", points[np.unique(keep)])


def custom_formation(offsets, *, name: str = "custom") -> Formation:
    """Any ``(M, 3)`` offsets (m, formation frame), e.g. read from a CSV by :mod:`swarmshape.io`."""
    array = np.asarray(offsets, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3 or array.shape[0] == 0:
        raise ValueError(f"offsets: expected shape (M, 3) with M >= 1, got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"offsets: slot {int(np.argmin(np.isfinite(array).all(axis=1)))} is not finite")
    return Formation(name, array)


def yaw_rotation(yaw_rad: float) -> np.ndarray:
    """(3, 3) rotation about world z by ``yaw_rad`` (formation frame -> world frame)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def heading_yaw(velocity, fallback_rad: float = 0.0, min_speed_mps: float = 1e-6) -> float:
    """Yaw (rad, from world x towards y) of a velocity's horizontal part; ``fallback_rad`` if ~0."""
    vx, vy = float(velocity[0]), float(velocity[1])
    if math.hypot(vx, vy) < min_speed_mps:
        return fallback_rad
    return math.atan2(vy, vx)


def slot_positions(formation: Formation, leader_position, leader_velocity, lookahead_s: float,
                   yaw_rad: float) -> np.ndarray:
    """World slot targets ``p_L(t) + v_L(t)·Δt + R(yaw)·d_j`` (the paper's Step 1).

    Parameters
    ----------
    leader_position : (3,) — m, world frame;  leader_velocity : (3,) — m/s, world frame
    lookahead_s : float — s, the paper's Δt;  yaw_rad : float — formation frame's yaw
    Returns
    -------
    (M, 3) ndarray — m, world frame
    """
    projected = np.asarray(leader_position) + np.asarray(leader_velocity) * lookahead_s
    return projected[None, :] + formation.offsets @ yaw_rotation(yaw_rad).T


def make_formation(config, n_slots: int, name: str = "formation") -> "Formation":
    """Build the :class:`~swarmshape.model.formations.Formation` a config describes, with ``n_slots`` slots.

    A ``csv`` formation reads its offsets (m, formation frame; columns x, y, z; ``#`` comments and
    one header line allowed) and keeps all of them whatever ``n_slots`` is: with more slots than
    followers the first rows are filled first, with fewer the extra followers are spares (no slot;
    the simulation parks them above the formation, and they take a slot when a drone is lost).
    """
    formation = _template(config, n_slots, name)
    if not config.centre and not any(config.offset_m):
        return formation
    offsets = formation.offsets - (formation.offsets.mean(axis=0) if config.centre else 0.0) + config.offset_m
    return custom_formation(offsets, name=formation.name)


def _template(config, n_slots: int, name: str) -> "Formation":
    if config.shape == "v":
        return v_formation(n_slots, angle_deg=config.angle_deg, layers=config.layers,
                             layer_spacing_m=config.layer_spacing_m, spacing_m=config.spacing_m)
    if config.shape == "circle":
        return circle_formation(n_slots, layers=config.layers, layer_spacing_m=config.layer_spacing_m,
                                  radius_m=config.radius_m, radius_step_m=config.radius_step_m)
    if config.shape == "lines":
        return lines_formation(n_slots, lines=config.lines, line_spacing_m=config.line_spacing_m,
                                 spacing_m=config.spacing_m)
    if config.shape == "grid":
        return grid_formation(n_slots, columns=config.columns, spacing_m=config.spacing_m)
    if config.shape == "sphere":
        return sphere_formation(n_slots, radius_m=config.radius_m)
    if config.shape == "torus":
        return torus_formation(n_slots, radius_m=config.radius_m, tube_radius_m=config.tube_radius_m)
    return custom_formation(read_points_csv(config.path, f"formations.{name}.path"), name=name)
