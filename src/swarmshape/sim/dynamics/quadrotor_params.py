"""Physical parameters of a rigid-body X-quadrotor, and the packed vector the numba kernels read.

Frames: world x east, y north, z up; body x forward, y left, z up (along the rotor thrust).
Rotors are numbered as in RotorPy's parameter files (``rotorpy/vehicles/crazyflie_params.py``,
``rotorpy/vehicles/hummingbird_params.py``): 1 front-left (+x, +y), 2 front-right (+x, -y),
3 rear-right (-x, -y), 4 rear-left (-x, +y); rotor ``k`` turning at ω_k (rad/s) gives thrust
``k_f ω_k²`` (N) along body z and a yaw torque ``direction_k k_m ω_k²`` (N m) about body z.

The aerodynamic terms are those of RotorPy's ``Multirotor`` with ``aero=True`` (re-derived from
its equations, not copied): with ``u_k`` the air velocity at rotor ``k`` in the body frame,
rotor drag ``-ω_k diag(k_d, k_d, k_z) u_k`` at each hub, translational lift
``k_h (u_kx² + u_ky²)`` added to each rotor's thrust, a flapping moment ``-k_flap ω_k (u_k × z)``
and a parasitic body drag ``-|v_b| diag(c_Dx, c_Dy, c_Dz) v_b`` at the centre of mass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmshape.model import GRAVITY_MPS2
#: RotorPy's ``Multirotor`` uses g = 9.81 m/s² (hard-coded); :meth:`from_rotorpy` keeps it.
ROTORPY_GRAVITY_MPS2 = 9.81

__all__ = ["GRAVITY_MPS2", "RigidQuadrotorParams", "PACKED_SIZE"]

# Layout of RigidQuadrotorParams.packed(), read by the numba kernels (module-level constants are
# frozen into the compiled code).
P_MASS, P_GRAVITY = 0, 1
P_INERTIA = 2            # 9 values, row-major, kg m^2
P_INVERSE_INERTIA = 11   # 9 values, row-major, 1/(kg m^2)
P_ROTOR_POSITION = 20    # 4 x 3 values, body frame, m
P_ROTOR_DIRECTION = 32   # 4 values, +1 or -1
P_THRUST_COEFFICIENT = 36
P_DRAG_TORQUE_COEFFICIENT = 37
P_MOTOR_TIME_CONSTANT = 38
P_MIN_ROTOR_SPEED, P_MAX_ROTOR_SPEED = 39, 40
P_ROTOR_DRAG, P_INDUCED_INFLOW, P_TRANSLATIONAL_LIFT, P_FLAPPING = 41, 42, 43, 44
P_BODY_DRAG = 45         # 3 values, N/(m/s)^2
P_ALLOCATION_INVERSE = 48  # 4 x 4 values: rotor thrusts (N) from [T, τx, τy, τz]
PACKED_SIZE = 64

#: Options of every numba kernel of the quadrotor model: cached; no Python error checks in the hot
#: loops (they stop LLVM from vectorising over drones); FMA contraction and reciprocals allowed,
#: but NaN and infinity keep their meaning.
KERNEL_OPTIONS = {"cache": True, "error_model": "numpy", "fastmath": {"contract", "arcp", "nsz"}}

_X_LAYOUT = np.array([[1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]]) / math.sqrt(2.0)
_X_DIRECTIONS = (1.0, -1.0, 1.0, -1.0)

# RotorPy's two stock vehicles both have I_xx ≈ I_yy ≈ 0.255 m d², I_zz ≈ 0.50 m d² (Crazyflie:
# 0.258 / 0.521, Hummingbird: 0.253 / 0.487): the default for a vehicle given only mass and arm.
_INERTIA_PER_MASS_ARM2 = (0.255, 0.255, 0.50)
# Rotor drag as a deceleration per unit airspeed at hover, 4 k_d ω_hover / m, in 1/s: RotorPy's
# Crazyflie has 0.24, its Hummingbird 0.45; the default sits between them.
_DEFAULT_ROTOR_DRAG_RATE_PER_S = 0.3
# A mid-size brushless motor and propeller: RotorPy's Hummingbird has 5 ms (small props), its
# brushed Crazyflie 72 ms; 20 ms is typical of identified 5-10 inch propulsion units.
_DEFAULT_MOTOR_TIME_CONSTANT_S = 0.02


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name}: must be a positive finite number, got {value!r}")
    return value


def _non_negative(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name}: must be a non-negative finite number, got {value!r}")
    return value


@dataclass(frozen=True)
class RigidQuadrotorParams:
    """A rigid-body X-quadrotor: inertial, rotor, motor and aerodynamic constants (SI units).

    Parameters
    ----------
    mass_kg : float
        Mass, kg.
    inertia_kgm2 : tuple of 3 tuples of 3 floats
        Full inertia tensor about the centre of mass, body frame, kg m²; symmetric positive definite.
    rotor_positions_m : tuple of 4 tuples of 3 floats
        Rotor hubs relative to the centre of mass, body frame, m (order: see the module docstring).
    rotor_directions : tuple of 4 floats
        +1 or -1: the sign of each rotor's yaw reaction torque about body +z.
    thrust_coefficient : float
        k_f, N s² (thrust ``k_f ω²`` with ω in rad/s).
    drag_torque_coefficient : float
        k_m, N m s² (yaw torque ``k_m ω²``).
    motor_time_constant_s : float
        First-order lag of the rotor speed behind its command, s.
    min_rotor_speed_radps, max_rotor_speed_radps : float
        Rotor speed limits, rad/s; commands are clipped to them.
    rotor_drag_coefficient, induced_inflow_coefficient : float
        k_d and k_z, N/(rad/s · m/s): in-plane and axial linear rotor drag.
    translational_lift_coefficient : float
        k_h, N/(m/s)².
    flapping_coefficient : float
        k_flap, N m/(rad/s · m/s).
    body_drag_coefficients : tuple of 3 floats
        c_Dx, c_Dy, c_Dz: quadratic parasitic drag along the body axes, N/(m/s)².
    gravity_mps2 : float
        Gravity along world -z, m/s².
    name : str
        Label for reports.
    """

    mass_kg: float
    inertia_kgm2: tuple
    rotor_positions_m: tuple
    rotor_directions: tuple
    thrust_coefficient: float
    drag_torque_coefficient: float
    motor_time_constant_s: float
    min_rotor_speed_radps: float
    max_rotor_speed_radps: float
    rotor_drag_coefficient: float = 0.0
    induced_inflow_coefficient: float = 0.0
    translational_lift_coefficient: float = 0.0
    flapping_coefficient: float = 0.0
    body_drag_coefficients: tuple = (0.0, 0.0, 0.0)
    gravity_mps2: float = GRAVITY_MPS2
    name: str = "quadrotor"

    def __post_init__(self):
        _positive("mass_kg", self.mass_kg)
        _positive("gravity_mps2", self.gravity_mps2)
        inertia = np.asarray(self.inertia_kgm2, dtype=float)
        if inertia.shape != (3, 3) or not np.isfinite(inertia).all():
            raise ValueError(f"inertia_kgm2: expected a finite 3x3 matrix, got shape {inertia.shape}")
        if not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-15):
            raise ValueError("inertia_kgm2: must be symmetric")
        eigenvalues = np.linalg.eigvalsh(inertia)
        if eigenvalues.min() <= 0:
            raise ValueError(f"inertia_kgm2: must be positive definite, got eigenvalues {eigenvalues.tolist()}")
        positions = np.asarray(self.rotor_positions_m, dtype=float)
        if positions.shape != (4, 3) or not np.isfinite(positions).all():
            raise ValueError(f"rotor_positions_m: expected 4 finite (x, y, z) positions, got shape {positions.shape}")
        directions = np.asarray(self.rotor_directions, dtype=float)
        if directions.shape != (4,) or not np.isin(directions, (-1.0, 1.0)).all():
            raise ValueError(f"rotor_directions: expected four values of +1 or -1, got {self.rotor_directions!r}")
        for field in ("thrust_coefficient", "drag_torque_coefficient", "motor_time_constant_s",
                      "max_rotor_speed_radps"):
            _positive(field, getattr(self, field))
        for field in ("min_rotor_speed_radps", "rotor_drag_coefficient", "induced_inflow_coefficient",
                      "translational_lift_coefficient", "flapping_coefficient"):
            _non_negative(field, getattr(self, field))
        if len(self.body_drag_coefficients) != 3:
            raise ValueError("body_drag_coefficients: expected (c_Dx, c_Dy, c_Dz)")
        for value in self.body_drag_coefficients:
            _non_negative("body_drag_coefficients", value)
        if self.min_rotor_speed_radps >= self.max_rotor_speed_radps:
            raise ValueError(f"min_rotor_speed_radps: {self.min_rotor_speed_radps} must be below "
                             f"max_rotor_speed_radps {self.max_rotor_speed_radps}")
        if self.max_rotor_speed_radps <= self.hover_rotor_speed_radps:
            raise ValueError(f"max_rotor_speed_radps: {self.max_rotor_speed_radps} rad/s is not above the hover "
                             f"speed {self.hover_rotor_speed_radps:.1f} rad/s")
        if abs(np.linalg.det(self.allocation_matrix)) < 1e-12 * self.thrust_coefficient:
            raise ValueError("rotor_positions_m: the rotors cannot produce independent roll, pitch and yaw torques")
        balance = self.allocation_matrix @ np.ones(4)
        if np.abs(balance[1:3]).max() > 1e-9 * self.arm_length_m or abs(balance[3]) > 1e-9 * abs(balance[0]):
            raise ValueError("rotor_positions_m: the rotors must be balanced about the centre of mass, with "
                             "directions summing to 0 (the mixer shares thrust equally)")

    # --- derived numbers -------------------------------------------------------------------
    @property
    def inertia(self) -> np.ndarray:
        """(3, 3) inertia tensor, body frame, kg m²."""
        return np.array(self.inertia_kgm2, dtype=float)

    @property
    def rotor_positions(self) -> np.ndarray:
        """(4, 3) rotor hub positions, body frame, m."""
        return np.array(self.rotor_positions_m, dtype=float)

    @property
    def arm_length_m(self) -> float:
        """Mean distance of the rotor hubs from the centre of mass, m."""
        return float(np.linalg.norm(self.rotor_positions, axis=1).mean())

    @property
    def hover_rotor_speed_radps(self) -> float:
        """Rotor speed that holds the vehicle up at rest, ``sqrt(m g / (4 k_f))``, rad/s."""
        return math.sqrt(self.mass_kg * self.gravity_mps2 / (4.0 * self.thrust_coefficient))

    @property
    def max_specific_force_mps2(self) -> float:
        """Largest collective thrust per unit mass, ``4 k_f ω_max² / m``, m/s²."""
        return 4.0 * self.thrust_coefficient * self.max_rotor_speed_radps ** 2 / self.mass_kg

    @property
    def min_specific_force_mps2(self) -> float:
        """Smallest collective thrust per unit mass, ``4 k_f ω_min² / m``, m/s²."""
        return 4.0 * self.thrust_coefficient * self.min_rotor_speed_radps ** 2 / self.mass_kg

    @property
    def allocation_matrix(self) -> np.ndarray:
        """(4, 4) map from rotor thrusts (N) to [collective thrust N, τx, τy, τz N m], body frame."""
        positions = self.rotor_positions
        ratio = self.drag_torque_coefficient / self.thrust_coefficient
        return np.vstack([np.ones(4), positions[:, 1], -positions[:, 0],
                          ratio * np.asarray(self.rotor_directions, dtype=float)])

    def packed(self) -> tuple:
        """The parameters as the flat tuple of floats the numba kernels read (layout: ``P_*``).

        A tuple, not an array: numba passes it by value, so the per-drone loops carry no
        reference counting and LLVM vectorises them. Computed once per instance.
        """
        cached = self.__dict__.get("_packed")
        if cached is None:
            cached = self._pack()
            object.__setattr__(self, "_packed", cached)
        return cached

    def _pack(self) -> tuple:
        vector = np.zeros(PACKED_SIZE)
        vector[P_MASS], vector[P_GRAVITY] = self.mass_kg, self.gravity_mps2
        vector[P_INERTIA:P_INERTIA + 9] = self.inertia.ravel()
        vector[P_INVERSE_INERTIA:P_INVERSE_INERTIA + 9] = np.linalg.inv(self.inertia).ravel()
        vector[P_ROTOR_POSITION:P_ROTOR_POSITION + 12] = self.rotor_positions.ravel()
        vector[P_ROTOR_DIRECTION:P_ROTOR_DIRECTION + 4] = self.rotor_directions
        vector[P_THRUST_COEFFICIENT] = self.thrust_coefficient
        vector[P_DRAG_TORQUE_COEFFICIENT] = self.drag_torque_coefficient
        vector[P_MOTOR_TIME_CONSTANT] = self.motor_time_constant_s
        vector[P_MIN_ROTOR_SPEED] = self.min_rotor_speed_radps
        vector[P_MAX_ROTOR_SPEED] = self.max_rotor_speed_radps
        vector[P_ROTOR_DRAG] = self.rotor_drag_coefficient
        vector[P_INDUCED_INFLOW] = self.induced_inflow_coefficient
        vector[P_TRANSLATIONAL_LIFT] = self.translational_lift_coefficient
        vector[P_FLAPPING] = self.flapping_coefficient
        vector[P_BODY_DRAG:P_BODY_DRAG + 3] = self.body_drag_coefficients
        vector[P_ALLOCATION_INVERSE:P_ALLOCATION_INVERSE + 16] = np.linalg.inv(self.allocation_matrix).ravel()
        return tuple(vector.tolist())

    # --- constructors ----------------------------------------------------------------------
    @classmethod
    def from_rotorpy(cls, quad_params: dict, name: str = "rotorpy") -> "RigidQuadrotorParams":
        """The numbers of a RotorPy ``quad_params`` dictionary, gravity 9.81 m/s² as RotorPy has it.

        Reads the keys of ``rotorpy/vehicles/crazyflie_params.py`` and ``hummingbird_params.py``
        (RotorPy 3.0.0): ``mass``, ``Ixx`` ... ``Ixz``, ``rotor_pos`` (``r1`` ... ``r4``),
        ``rotor_directions``, ``k_eta``, ``k_m``, ``tau_m``, ``rotor_speed_min/max``, and the
        optional aerodynamic ``k_d``, ``k_z``, ``k_h``, ``k_flap``, ``c_Dx/y/z`` (0 when absent,
        as RotorPy reads them). ``motor_noise_std`` is not modelled (must be 0 or absent).
        """
        if quad_params.get("num_rotors", 4) != 4:
            raise ValueError(f"num_rotors: only quadrotors are modelled, got {quad_params['num_rotors']}")
        if quad_params.get("motor_noise_std", 0.0):
            raise ValueError("motor_noise_std: motor noise is not modelled; set it to 0")
        q = quad_params
        inertia = ((q["Ixx"], q["Ixy"], q["Ixz"]), (q["Ixy"], q["Iyy"], q["Iyz"]), (q["Ixz"], q["Iyz"], q["Izz"]))
        positions = tuple(tuple(float(x) for x in q["rotor_pos"][key]) for key in ("r1", "r2", "r3", "r4"))
        return cls(mass_kg=float(q["mass"]), inertia_kgm2=inertia, rotor_positions_m=positions,
                   rotor_directions=tuple(float(d) for d in q["rotor_directions"]),
                   thrust_coefficient=float(q["k_eta"]), drag_torque_coefficient=float(q["k_m"]),
                   motor_time_constant_s=float(q["tau_m"]), min_rotor_speed_radps=float(q["rotor_speed_min"]),
                   max_rotor_speed_radps=float(q["rotor_speed_max"]),
                   rotor_drag_coefficient=float(q.get("k_d", 0.0)),
                   induced_inflow_coefficient=float(q.get("k_z", 0.0)),
                   translational_lift_coefficient=float(q.get("k_h", 0.0)),
                   flapping_coefficient=float(q.get("k_flap", 0.0)),
                   body_drag_coefficients=(float(q.get("c_Dx", 0.0)), float(q.get("c_Dy", 0.0)),
                                           float(q.get("c_Dz", 0.0))),
                   gravity_mps2=ROTORPY_GRAVITY_MPS2, name=name)

    @classmethod
    def from_vehicle(cls, mass_kg: float, thrust_coefficient: float, drag_coefficient: float,
                     arm_length_m: float, max_rotor_speed_radps: float, *, inertia_kgm2=None,
                     motor_time_constant_s: float = _DEFAULT_MOTOR_TIME_CONSTANT_S,
                     rotor_drag_coefficient: float | None = None, min_rotor_speed_radps: float = 0.0,
                     rotor_drag_rate_per_s: float = _DEFAULT_ROTOR_DRAG_RATE_PER_S,
                     name: str = "vehicle") -> "RigidQuadrotorParams":
        """A quadrotor from a point-mass scenario's ``[vehicle]`` numbers.

        ``drag_coefficient`` is the scenario's rotor yaw-torque coefficient k_m (N m s²). Defaults:
        the inertia is ``diag(0.255, 0.255, 0.50) m d²`` (RotorPy's Crazyflie and Hummingbird both
        fit it within 4 %), the motor time constant 20 ms (a mid-size brushless unit, between
        RotorPy's 5 ms Hummingbird and 72 ms brushed Crazyflie), the rotor drag ``k_d = k_z`` such
        that ``4 k_d ω_hover / m = rotor_drag_rate_per_s`` (default 0.3 /s: Crazyflie 0.24, Hummingbird
        0.45), no translational
        lift, flapping or body drag, rotors in RotorPy's X layout, minimum rotor speed 0 (a
        scenario's idle specific thrust f_min maps to ``ω_min = sqrt(f_min m / (4 k_f))``).
        """
        mass_kg, arm_length_m = _positive("mass_kg", mass_kg), _positive("arm_length_m", arm_length_m)
        thrust_coefficient = _positive("thrust_coefficient", thrust_coefficient)
        if inertia_kgm2 is None:
            diagonal = np.array(_INERTIA_PER_MASS_ARM2) * mass_kg * arm_length_m ** 2
            inertia_kgm2 = tuple(tuple(row) for row in np.diag(diagonal).tolist())
        if rotor_drag_coefficient is None:
            hover = math.sqrt(mass_kg * GRAVITY_MPS2 / (4.0 * thrust_coefficient))
            rotor_drag_coefficient = rotor_drag_rate_per_s * mass_kg / (4.0 * hover)
        positions = tuple(tuple(row) for row in (arm_length_m * _X_LAYOUT).tolist())
        return cls(mass_kg=mass_kg, inertia_kgm2=inertia_kgm2, rotor_positions_m=positions,
                   rotor_directions=_X_DIRECTIONS, thrust_coefficient=thrust_coefficient,
                   drag_torque_coefficient=drag_coefficient, motor_time_constant_s=motor_time_constant_s,
                   min_rotor_speed_radps=min_rotor_speed_radps, max_rotor_speed_radps=max_rotor_speed_radps,
                   rotor_drag_coefficient=rotor_drag_coefficient, induced_inflow_coefficient=rotor_drag_coefficient,
                   name=name)
