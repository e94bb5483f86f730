"""Follower control laws: slot targets and the swarm's state in, acceleration commands out.

Both laws work on whole ``(N, 3)`` arrays and return accelerations with ``|a| <= a_max``.

``paper`` — the paper's thrust calculation, exactly:

    d_i = p'_pi(i) - p_i(t)                    (target slot at t + Δt, Step 1)
    v_des = d_i / Δt
    a_req = min(|v_des - v_i| / Δt, a_max) · (v_des - v_i) / (|v_des - v_i| + eps)

It asks for the average velocity that reaches the slot in one Δt, so under saturation it arrives
fast and overshoots (it has no notion of braking distance).

``braking`` (the default) — a velocity command that can always be stopped in time:

    e = slot_now - p,   v_cmd = v_slot + ê · min(sqrt(2 η a_max |e|), k_p |e|)
    a = a_slot + k_v (v_cmd - v), capped at a_max, direction kept; for a multirotor (within its
    thrust cone) the vertical part keeps at least min(|a_z|, s·a_max) (``control.vertical_share``
    s, default 0.8) and the horizontal part gets what is left

``sqrt(2 η a_max |e|)`` is the speed from which the drone can still brake to rest at the slot
with a fraction ``η`` of its acceleration limit, the linear part ``k_p |e|`` settles the last
metres without chatter, and the slot's own velocity and acceleration (the leader's) are fed
forward, so a follower at its slot needs no error to keep up. A multirotor's cap guards the
vertical part: a follower that cannot keep up sideways (a leader braking harder than it can)
still brakes its climb or descent, where a cap of the whole vector starved the vertical part
and Experiment 2's followers dove 963 m below their lines. Measured (Experiment 1 with the cone:
V assembled, closest approach; Experiment 2: deepest dive below the leader): share 0 (the whole
vector) 58.5 s, 8.24 m, 963 m; 0.7: 59.2 s, 3.43 m, 143 m; 0.8: 59.0 s, 4.74 m, 72 m; 1 (full
vertical priority, as flight stacks): 76.3 s, 2.12 m, 9.4 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmshape.sim.dynamics import validate_state

__all__ = ["VehicleParams", "BrakingGains", "paper_law", "braking_law", "cap_norm", "cap_vertical_first"]

_EPSILON = 1e-9


@dataclass(frozen=True)
class VehicleParams:
    """A homogeneous multirotor's point-mass parameters.

    mass_kg : kg;  max_accel_mps2 : m/s^2 (the paper's |a_max|);  max_speed_mps : m/s
    """

    mass_kg: float = 5.0
    max_accel_mps2: float = 100.0
    max_speed_mps: float = 400.0


@dataclass(frozen=True)
class BrakingGains:
    """Gains of the braking law: ``k_p`` (1/s), ``k_v`` (1/s), braking fraction ``η`` (0-1], and
    the share of ``a_max`` its vertical part keeps when the cap would starve it (multirotors)."""

    position_gain_per_s: float = 2.0
    velocity_gain_per_s: float = 8.0
    braking_fraction: float = 0.7
    vertical_share: float = 0.8


def cap_norm(vectors: np.ndarray, limit: float) -> np.ndarray:
    """Scale each row of ``vectors`` (N, 3) down to norm ``<= limit``; direction kept."""
    norm = np.linalg.norm(vectors, axis=1, keepdims=True)
    scale = np.minimum(1.0, limit / np.maximum(norm, _EPSILON))
    return vectors * scale


def cap_vertical_first(vectors: np.ndarray, limit: float, vertical_share: float = 1.0) -> np.ndarray:
    """Each row of ``vectors`` (N, 3) within norm ``limit``, direction kept (:func:`cap_norm`),
    except that its z part keeps at least ``min(|z|, vertical_share · limit)``; the horizontal part
    of such a row is shortened (direction kept) to what is left, ``sqrt(limit² - z²)``.
    ``vertical_share`` 1 is a flight stack's full vertical priority, 0 the plain cap."""
    capped = cap_norm(vectors, limit)
    floor = np.minimum(np.abs(vectors[:, 2]), vertical_share * limit)
    starved = np.abs(capped[:, 2]) < floor
    if not starved.any():
        return capped
    vertical = np.copysign(floor[starved], vectors[starved, 2])
    horizontal = vectors[starved, :2]
    room = np.sqrt(np.maximum(limit * limit - vertical * vertical, 0.0))[:, None]
    size = np.linalg.norm(horizontal, axis=1, keepdims=True)
    capped[starved, :2] = horizontal * np.minimum(1.0, room / np.maximum(size, _EPSILON))
    capped[starved, 2] = vertical
    return capped


def paper_law(position, velocity, target, lookahead_s: float, params: VehicleParams, *,
              check: bool = True) -> np.ndarray:
    """The paper's acceleration ``a_req`` (N, 3), m/s^2, world frame.

    Parameters
    ----------
    position, velocity : (N, 3) — m, m/s, world frame
    target : (N, 3) — m, each follower's assigned slot at ``t + lookahead_s`` (the paper's p')
    lookahead_s : float — the paper's Δt, s
    check : bool — raise ``ValueError`` naming the drone for a non-finite input (default)
    """
    if check:
        validate_state(position, velocity)
        validate_state(target, names=("target",))
    desired_velocity = (target - position) / lookahead_s
    change = desired_velocity - velocity
    size = np.linalg.norm(change, axis=1, keepdims=True)
    magnitude = np.minimum(size / lookahead_s, params.max_accel_mps2)
    return magnitude * change / (size + _EPSILON)


def braking_law(position, velocity, slot_position, slot_velocity, slot_acceleration,
                params: VehicleParams, gains: BrakingGains = BrakingGains(), *, vertical_first: bool = True,
                check: bool = True) -> np.ndarray:
    """Acceleration (N, 3), m/s^2, world frame, that brakes in time and feeds the slot's motion forward.

    Parameters
    ----------
    position, velocity : (N, 3) — m, m/s, world frame
    slot_position : (N, 3) — m, each follower's slot *now* (not projected)
    slot_velocity, slot_acceleration : (3,) or (N, 3) — m/s, m/s^2, the slots' motion (the leader's)
    vertical_first : bool — cap a multirotor's way, guarding z (:func:`cap_vertical_first` with
        ``gains.vertical_share``); False: the whole vector, direction kept (:func:`cap_norm`), for a
        vehicle without a thrust cone
    """
    if check:
        validate_state(position, velocity)
    error = slot_position - position
    distance = np.linalg.norm(error, axis=1, keepdims=True)
    approach = np.minimum(np.sqrt(2 * gains.braking_fraction * params.max_accel_mps2 * distance),
                          gains.position_gain_per_s * distance)
    commanded_velocity = slot_velocity + approach * error / np.maximum(distance, _EPSILON)
    accel = slot_acceleration + gains.velocity_gain_per_s * (commanded_velocity - velocity)
    if vertical_first:
        return cap_vertical_first(accel, params.max_accel_mps2, gains.vertical_share)
    return cap_norm(accel, params.max_accel_mps2)
