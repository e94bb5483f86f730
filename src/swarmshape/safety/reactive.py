"""The reactive separation layer: a fallback that brakes approaching pairs in time.

Used where no safe transition plan exists (see :mod:`swarmshape.safety.capt`) and everywhere
with ``safety.reactive = true``. It is a heuristic, not a proof: pairs are found with a k-d tree
and only the pairs that need it are touched.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["reactive_separation", "RESPONSE_S", "MARGIN"]

RESPONSE_S = 0.5  # the reactive layer removes an excess closing speed within this time at least
MARGIN = 1.5  # the reactive layer aims to keep pairs this many safety distances apart


def reactive_separation(position, velocity, accel, safety_distance_m: float, max_accel_mps2: float,
                        movable=None, control_period_s: float = 0.0):
    """Adjust accelerations (N, 3) so that no pair closes faster than it can still brake.

    Each pair keeps a buffer ``d_keep = MARGIN · safety_distance_m`` (the command is held for a
    control period, so a pair aimed exactly at the safety distance would cross it). For an
    approaching pair at distance ``d`` the allowed closing speed ``v`` is the one that can still
    be braked at ``a_max / 2`` after one more control period ``T`` at the current speed:
    ``v T + v² / a_max = d − d_keep`` (0 inside ``d_keep``); a pair over it brakes along the
    line between the two with the larger of ``excess / RESPONSE_S`` and the deceleration that
    stops it short of ``d_keep`` (capped at ``a_max``), half by each, or all by one when the other
    is not ``movable`` (a leader on its plan). Pairs are looked at out to the distance from which
    the fastest possible closing speed can still be braked. The push has priority: the nominal
    command's component against the push is turned sideways (a roundabout, so that a drone whose
    path runs through another goes around it) and the result keeps only the acceleration budget
    that is left. Only pairs that need it are touched, and only along their axis: the smallest change to
    the nominal command.
    """
    n = position.shape[0]
    movable = np.ones(n, dtype=bool) if movable is None else np.asarray(movable, bool)
    spread = float(np.linalg.norm(velocity - velocity.mean(axis=0), axis=1).max())
    keep = MARGIN * safety_distance_m
    radius = 2 * keep + (2 * spread) ** 2 / max_accel_mps2
    pairs = cKDTree(position).query_pairs(radius, output_type="ndarray")
    if pairs.size == 0:
        return accel
    i, j = pairs[:, 0], pairs[:, 1]
    gap = position[j] - position[i]
    distance = np.maximum(np.linalg.norm(gap, axis=1), 1e-9)
    axis = gap / distance[:, None]
    closing = -np.einsum("ij,ij->i", velocity[j] - velocity[i], axis)
    room = np.maximum(0.0, distance - keep)
    period = control_period_s
    allowed = (max_accel_mps2 / 2) * (np.sqrt(period**2 + 4 * room / max_accel_mps2) - period)
    excess = np.maximum(0.0, closing - allowed)
    if not excess.any():
        return accel
    share_i = np.where(movable[j], 0.5, 1.0) * movable[i]
    share_j = np.where(movable[i], 0.5, 1.0) * movable[j]
    # Brake at least as hard as stopping short of the safety distance needs (a_max inside it).
    needed = closing**2 / (2 * np.maximum(distance - keep, 1e-9))
    magnitude = np.where(excess > 0, np.minimum(max_accel_mps2, np.maximum(excess / RESPONSE_S, needed)), 0.0)
    push = magnitude[:, None] * axis
    total = np.zeros_like(accel)
    np.add.at(total, i, -share_i[:, None] * push)
    np.add.at(total, j, share_j[:, None] * push)
    push_norm = np.linalg.norm(total, axis=1, keepdims=True)
    total *= np.minimum(1.0, max_accel_mps2 / np.maximum(push_norm, 1e-12))
    # The nominal command may not fight the push: its component against the push is turned
    # sideways instead (both drones of a pair to opposite sides, a roundabout), so a drone whose
    # straight path runs through another goes around it rather than waiting behind it forever.
    direction = total / np.maximum(push_norm, 1e-12)
    against = np.minimum(0.0, np.einsum("ij,ij->i", accel, direction))[:, None]
    side = np.cross(axis, [0.0, 0.0, 1.0])
    vertical = np.linalg.norm(side, axis=1) < 1e-6
    side[vertical] = np.cross(axis[vertical], [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    active = (magnitude > 0).astype(float)[:, None]
    sideways = np.zeros_like(accel)
    np.add.at(sideways, i, -active * share_i[:, None] * side)
    np.add.at(sideways, j, active * share_j[:, None] * side)
    sideways /= np.maximum(np.linalg.norm(sideways, axis=1, keepdims=True), 1e-12)
    nominal = accel - against * direction - against * sideways
    budget = max_accel_mps2 - np.minimum(push_norm, max_accel_mps2)
    nominal_norm = np.linalg.norm(nominal, axis=1, keepdims=True)
    adjusted = total + nominal * np.minimum(1.0, budget / np.maximum(nominal_norm, 1e-12))
    return np.where(movable[:, None], adjusted, accel)
