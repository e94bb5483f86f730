"""What every drone can always do inside its thrust cone: the polytope the barrier filter keeps
commands in, its braking authority ``a_b`` and its largest acceleration ``a_cap``
(:mod:`swarmshape.safety.barrier` states how they follow from the cone and why).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Authority", "GRAVITY_MPS2"]

GRAVITY_MPS2 = 9.80665  # m/s², the simulator's (swarmshape.model.GRAVITY_MPS2)
_SIDES = 16


@dataclass(frozen=True, eq=False)
class Authority:
    """What every drone can always do (m/s², world): ``braking_mps2`` (``a_b``, in every direction),
    ``up_mps2`` / ``down_mps2`` (straight up or down), ``largest_mps2`` (``a_cap``, the largest ``|a|``)
    and the polytope ``rows @ a <= bounds`` (K, 3), (K,) that every filtered command lies in."""

    braking_mps2: float
    up_mps2: float
    down_mps2: float
    largest_mps2: float
    rows: np.ndarray
    bounds: np.ndarray

    @classmethod
    def from_cone(cls, max_tilt_rad: float, min_specific_force_mps2: float, max_specific_force_mps2: float,
                  accel_limit_mps2: float, gravity_mps2: float = GRAVITY_MPS2) -> "Authority":
        """Inside the thrust cone (tilt from +z, ``f_min <= f_z``, ``|f| <= f_max``) and the laws'
        limit ``accel_limit_mps2``."""
        g, shrink = gravity_mps2, math.cos(math.pi / _SIDES)
        slope = math.tan(max_tilt_rad) * shrink
        # the top f_z <= F: every point of the polytope there (radius at most min(F·tan(tilt), a_lim)) has |f| <= f_max
        f_max, limit = max_specific_force_mps2, accel_limit_mps2
        top = f_max * math.cos(max_tilt_rad)
        widest = limit / math.cos(math.pi / _SIDES)  # the laws' 16-gon reaches this far at its corners
        if f_max > widest and math.sqrt(f_max ** 2 - widest ** 2) * math.tan(max_tilt_rad) > widest:
            top = max(top, math.sqrt(f_max ** 2 - widest ** 2))
        if not (min_specific_force_mps2 < g < top):
            raise ValueError(f"vehicle.max_rotor_speed_radps: the rotors' f_max = {f_max:.5g} m/s² leaves no upward "
                             f"braking inside the {math.degrees(max_tilt_rad):g}° cone (safety.filter = \"barrier\" "
                             f"needs f_min < g = {g:.5g} < {top:.5g} m/s²): faster rotors, or safety.filter = \"none\"")
        angles = 2 * np.pi * np.arange(_SIDES) / _SIDES
        horizontal = np.column_stack([np.cos(angles), np.sin(angles)])
        cone = np.column_stack([horizontal, np.full(_SIDES, -slope)])  # c·a_h − slope·a_z <= slope·g
        prism = np.column_stack([horizontal, np.zeros(_SIDES)])
        rows = np.vstack([cone, prism, [[0, 0, -1.0], [0, 0, 1.0]]])
        down, up = min(g - min_specific_force_mps2, limit), min(top - g, limit)
        # the laws' limit: a 16-gon around the disc |a_h| <= a_lim (the laws cap |a| there: no law command is
        # cut by it; it is not physical, the cone's facets are), and |a_z| <= a_lim
        bounds = np.concatenate([np.full(_SIDES, slope * g), np.full(_SIDES, limit), [down, up]])
        braking = min(g * math.sin(math.atan(slope)), down, up, limit)
        return cls(braking, up, down, _largest(rows, bounds), rows, bounds)

    @classmethod
    def from_limit(cls, accel_limit_mps2: float) -> "Authority":
        """Any acceleration up to ``accel_limit_mps2`` (the paper's point mass): an inscribed prism."""
        side = accel_limit_mps2 / math.sqrt(2.0)
        shrink = math.cos(math.pi / _SIDES)
        angles = 2 * np.pi * np.arange(_SIDES) / _SIDES
        rows = np.vstack([np.column_stack([np.cos(angles), np.sin(angles), np.zeros(_SIDES)]),
                          [[0, 0, -1.0], [0, 0, 1.0]]])
        bounds = np.concatenate([np.full(_SIDES, side * shrink), [side, side]])
        return cls(side * shrink, side, side, _largest(rows, bounds), rows, bounds)

    def contains(self, accel: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
        """(N,) bool: which accelerations (N, 3) lie in the polytope."""
        return (np.asarray(accel) @ self.rows.T <= self.bounds + tolerance).all(axis=1)


def _largest(rows, bounds) -> float:
    """The largest ``|a|`` over the polytope: at a vertex (every triple of planes, kept if inside)."""
    triples = np.array(list(itertools.combinations(range(rows.shape[0]), 3)))
    matrices = rows[triples]
    regular = np.abs(np.linalg.det(matrices)) >= 1e-9
    points = np.linalg.solve(matrices[regular], bounds[triples[regular]][..., None])[..., 0]
    inside = (points @ rows.T <= bounds + 1e-7).all(axis=1)
    return float(np.linalg.norm(points[inside], axis=1).max(initial=0.0))
