"""From a world acceleration command to rotor speeds: thrust cone, geometric SE(3) attitude control, mixer.

Conventions: world x east, y north, z up, gravity along -z; body x forward, y left, z up;
quaternions ``(x, y, z, w)`` (scalar last, as RotorPy and SciPy), rotating body vectors into
the world frame. Every public function here works on the whole swarm at once — ``(N, 3)``
arrays — and its per-drone core is a branch-free scalar numba function that the fused kernel of
:mod:`swarmshape.sim.dynamics.quadrotor` inlines into its loops over SIMD lanes.

The attitude law is Lee, Leok & McClamroch, "Geometric tracking control of a quadrotor UAV on
SE(3)" (CDC 2010): body z is turned toward the desired thrust direction with the error
``e_R = vee(R_dᵀ R - Rᵀ R_d) / 2``, torque ``M = J(-k_R e_R - k_ω ω) + ω × J ω`` (desired body
rates zero: the acceleration command is piecewise constant), collective thrust ``m f·b3``.
About body z the same law is run as a rate loop whose rate is limited (``max_yaw_rate_radps``).
The desired thrust ``f`` is the command plus gravity minus the vehicle's own estimate of its drag
(optional), projected into the thrust cone; the mixer then spends the rotors' range on thrust and
roll/pitch first and gives up yaw first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from swarmshape.sim.dynamics.quadrotor_params import (
    GRAVITY_MPS2, P_ALLOCATION_INVERSE, P_BODY_DRAG, P_GRAVITY, P_INDUCED_INFLOW, P_INERTIA, P_MASS,
    KERNEL_OPTIONS, P_MAX_ROTOR_SPEED, P_MIN_ROTOR_SPEED, P_ROTOR_DRAG, P_THRUST_COEFFICIENT, P_TRANSLATIONAL_LIFT,
    RigidQuadrotorParams)

__all__ = ["GeometricController", "project_to_thrust_cone", "attitude_control", "mix", "rotation_matrices", "control_one",
           "mix_one", "rotation_from_quaternion"]

# Layout of GeometricController.packed(params)
G_ATTITUDE, G_RATE, G_YAW_ATTITUDE, G_YAW_RATE, G_TAN_TILT, G_MIN_FORCE, G_MAX_FORCE, G_COMPENSATE = range(8)
G_MAX_YAW_RATE = 8
GAINS_SIZE = 9
_CUT_TOLERANCE = 1e-12  # relative: a horizontal part this close to its limit counts as inside


@dataclass(frozen=True)
class GeometricController:
    """Gains and limits of the geometric SE(3) attitude controller.

    Parameters
    ----------
    attitude_gain_per_s2, rate_gain_per_s : float
        Roll/pitch ``k_R`` (1/s²) and ``k_ω`` (1/s); torques are ``J`` times these (so the gains
        do not depend on the vehicle's size).
    yaw_attitude_gain_per_s2, yaw_rate_gain_per_s : float
        The same about body z.
    max_tilt_rad : float
        Largest angle of the thrust axis from vertical, in (0, π/2).
    max_yaw_rate_radps : float
        The yaw error asks for at most this rate, rad/s (as PX4's yaw-rate limit): a large turn
        goes at a steady rate instead of saturating the weak yaw torque for seconds.
    compensate_drag : bool
        Add the vehicle's rotor and body drag at its ground velocity (still air assumed) to the
        thrust it asks for, so the commanded acceleration is what flies in still air.
    """

    attitude_gain_per_s2: float
    rate_gain_per_s: float
    yaw_attitude_gain_per_s2: float
    yaw_rate_gain_per_s: float
    max_tilt_rad: float = math.radians(45.0)
    max_yaw_rate_radps: float = math.radians(60.0)
    compensate_drag: bool = True

    def __post_init__(self):
        if not (0.0 < float(self.max_tilt_rad) < math.pi / 2):
            raise ValueError(f"max_tilt_rad: must be in (0, 90) deg, got {math.degrees(self.max_tilt_rad):g} deg")
        for field in ("attitude_gain_per_s2", "rate_gain_per_s", "yaw_attitude_gain_per_s2", "yaw_rate_gain_per_s",
                      "max_yaw_rate_radps"):
            value = float(getattr(self, field))
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{field}: must be a positive finite number, got {value!r}")

    @classmethod
    def for_vehicle(cls, params: RigidQuadrotorParams, max_tilt_rad: float = math.radians(45.0),
                    bandwidth_radps: float = 25.0, max_yaw_rate_radps: float = math.radians(60.0),
                    compensate_drag: bool = True) -> "GeometricController":
        """Gains placing the attitude loop's poles with the motor lag τ taken into account.

        The linearised loop ``J θ̈ = M`` behind a first-order motor has the characteristic
        polynomial ``τ s³ + s² + k_ω s + k_R``; the gains make it ``τ (s + p)(s + a)²`` with
        ``a = min(bandwidth, 1/(3τ))`` (a double real pole: no overshoot) and ``p = 1/τ - 2a``
        (the motor). Yaw uses half the bandwidth: its torque comes from the weak ``k_m`` term.
        """
        if not (0.0 < bandwidth_radps and math.isfinite(bandwidth_radps)):
            raise ValueError(f"bandwidth_radps: must be a positive finite number, got {bandwidth_radps!r}")
        tau = params.motor_time_constant_s

        def gains(bandwidth):
            a = min(bandwidth, 1.0 / (3.0 * tau))
            p = 1.0 / tau - 2.0 * a
            return tau * p * a * a, tau * (2.0 * a * p + a * a)

        attitude, rate = gains(bandwidth_radps)
        yaw_attitude, yaw_rate = gains(0.5 * bandwidth_radps)
        return cls(attitude, rate, yaw_attitude, yaw_rate, max_tilt_rad, max_yaw_rate_radps, compensate_drag)

    def packed(self, params: RigidQuadrotorParams) -> tuple:
        """The gains and the vehicle's thrust limits as the flat tuple of floats the kernels read."""
        gains = np.zeros(GAINS_SIZE)
        gains[G_ATTITUDE], gains[G_RATE] = self.attitude_gain_per_s2, self.rate_gain_per_s
        gains[G_YAW_ATTITUDE], gains[G_YAW_RATE] = self.yaw_attitude_gain_per_s2, self.yaw_rate_gain_per_s
        gains[G_TAN_TILT] = math.tan(self.max_tilt_rad)
        gains[G_MIN_FORCE] = params.min_specific_force_mps2
        gains[G_MAX_FORCE] = params.max_specific_force_mps2
        gains[G_COMPENSATE] = 1.0 if self.compensate_drag else 0.0
        gains[G_MAX_YAW_RATE] = self.max_yaw_rate_radps
        return tuple(gains.tolist())


# --- per-drone scalar cores ------------------------------------------------------------------
@intrinsic
def _sqrt(typingctx, value):
    """``llvm.sqrt`` itself: unlike a libm call (which may set errno) LLVM vectorises it over drones."""
    def codegen(context, builder, signature, args):
        function = builder.module.declare_intrinsic("llvm.sqrt", [ir.DoubleType()])
        return builder.call(function, args)
    return types.float64(types.float64), codegen


@njit(inline="always", **KERNEL_OPTIONS)
def rotation_from_quaternion(qx, qy, qz, qw):
    """Body-to-world rotation matrix of a (not necessarily unit) quaternion, row-major 9-tuple."""
    s = 2.0 / (qx * qx + qy * qy + qz * qz + qw * qw)
    xx, yy, zz = s * qx * qx, s * qy * qy, s * qz * qz
    xy, xz, yz = s * qx * qy, s * qx * qz, s * qy * qz
    wx, wy, wz = s * qw * qx, s * qw * qy, s * qw * qz
    return (1.0 - yy - zz, xy - wz, xz + wy,
            xy + wz, 1.0 - xx - zz, yz - wx,
            xz - wy, yz + wx, 1.0 - xx - yy)


@njit(inline="always", **KERNEL_OPTIONS)
def _project_one(ax, ay, az, tan_tilt, min_force, max_force, gravity):
    """One drone's achievable acceleration inside the thrust cone, and whether it was cut.

    A command within ``_CUT_TOLERANCE`` (relative to ``max_force + g``) of the boundary counts as
    inside and comes back bit for bit: that makes the projection idempotent despite rounding.
    """
    slack = _CUT_TOLERANCE * (max_force + gravity)
    force_z = az + gravity
    low, high = force_z < min_force - slack, force_z > max_force + slack
    clipped_z = min_force if low else (max_force if high else force_z)
    horizontal = _sqrt(ax * ax + ay * ay)
    # (f_max - f_z)(f_max + f_z), not f_max² - f_z²: exactly 0 at f_z = f_max even with FMA contraction
    limit = min(clipped_z * tan_tilt, _sqrt(max((max_force - clipped_z) * (max_force + clipped_z), 0.0)))
    shorten = horizontal > limit * (1.0 + _CUT_TOLERANCE) + slack
    scale = limit / horizontal if shorten else 1.0
    az_out = clipped_z - gravity if (low or high) else az
    return ax * scale, ay * scale, az_out, low or high or shorten


@njit(inline="always", **KERNEL_OPTIONS)
def _drag_estimate(rotation, vx, vy, vz, rotor_sum, pv):
    """The controller's model of the aerodynamic force per unit mass, world frame, m/s², and the
    body-z airspeed ``v_b,z`` (m/s) for the mixer.

    Rotor drag ``-Σω k_d v_b,xy`` in the rotor plane, translational lift ``4 k_h |v_b,xy|²`` along
    body z and body drag, at the hub-independent body airspeed ``v_b = Rᵀ v`` (still air). The
    rotors' induced inflow ``-k_z ω v_b,z`` is left to the mixer, which inverts each rotor's thrust
    with it (:func:`mix_one`).
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
    bx = r00 * vx + r10 * vy + r20 * vz
    by = r01 * vx + r11 * vy + r21 * vz
    bz = r02 * vx + r12 * vy + r22 * vz
    speed = _sqrt(bx * bx + by * by + bz * bz)
    fx = -rotor_sum * pv[P_ROTOR_DRAG] * bx - speed * pv[P_BODY_DRAG] * bx
    fy = -rotor_sum * pv[P_ROTOR_DRAG] * by - speed * pv[P_BODY_DRAG + 1] * by
    fz = -speed * pv[P_BODY_DRAG + 2] * bz + 4.0 * pv[P_TRANSLATIONAL_LIFT] * (bx * bx + by * by)
    inverse_mass = 1.0 / pv[P_MASS]
    return ((r00 * fx + r01 * fy + r02 * fz) * inverse_mass, (r10 * fx + r11 * fy + r12 * fz) * inverse_mass,
            (r20 * fx + r21 * fy + r22 * fz) * inverse_mass, bz)


@njit(inline="always", **KERNEL_OPTIONS)
def _desired_frame(fx, fy, fz, cos_yaw, sin_yaw, r02, r12, r22):
    """Columns b1, b2, b3 of the desired attitude: b3 along the force, b1 toward the heading."""
    norm = _sqrt(fx * fx + fy * fy + fz * fz)
    if norm > 1e-9:
        b3x, b3y, b3z = fx / norm, fy / norm, fz / norm
    else:
        b3x, b3y, b3z = r02, r12, r22
    cx, cy = cos_yaw, sin_yaw
    b2x, b2y, b2z = -b3z * cy, b3z * cx, b3x * cy - b3y * cx   # b3 × (cos ψ, sin ψ, 0)
    n2 = _sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
    if n2 < 1e-9:  # thrust along the heading: keep the body's current y axis direction
        b2x, b2y, b2z = -b3z * cx, -b3z * cy, b3x * cx + b3y * cy
        n2 = _sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
    b2x, b2y, b2z = b2x / n2, b2y / n2, b2z / n2
    b1x, b1y, b1z = b2y * b3z - b2z * b3y, b2z * b3x - b2x * b3z, b2x * b3y - b2y * b3x
    return b1x, b1y, b1z, b2x, b2y, b2z, b3x, b3y, b3z


@njit(inline="always", **KERNEL_OPTIONS)
def control_one(ax, ay, az, cos_yaw, sin_yaw, qx, qy, qz, qw, wx, wy, wz, vx, vy, vz, rotor_sum, pv, gv):
    """One drone: collective thrust (N), body torques (N m), the cone-cut flag and the body-z
    airspeed (m/s) the mixer inverts the rotors' inflow with (0 without drag compensation)."""
    rotation = rotation_from_quaternion(qx, qy, qz, qw)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
    dx, dy, dz, airspeed_z = _drag_estimate(rotation, vx, vy, vz, rotor_sum, pv)
    compensate = gv[G_COMPENSATE]
    ax, ay, az = ax - compensate * dx, ay - compensate * dy, az - compensate * dz
    gravity = pv[P_GRAVITY]
    ax, ay, az, cut = _project_one(ax, ay, az, gv[G_TAN_TILT], gv[G_MIN_FORCE], gv[G_MAX_FORCE], gravity)
    fx, fy, fz = ax, ay, az + gravity
    thrust = pv[P_MASS] * (fx * r02 + fy * r12 + fz * r22)
    b1x, b1y, b1z, b2x, b2y, b2z, b3x, b3y, b3z = _desired_frame(fx, fy, fz, cos_yaw, sin_yaw, r02, r12, r22)
    # E = R_dᵀ R: E_ij = (column i of R_d) · (column j of R); e_R = vee(E - Eᵀ) / 2
    e01 = b1x * r01 + b1y * r11 + b1z * r21
    e02 = b1x * r02 + b1y * r12 + b1z * r22
    e10 = b2x * r00 + b2y * r10 + b2z * r20
    e12 = b2x * r02 + b2y * r12 + b2z * r22
    e20 = b3x * r00 + b3y * r10 + b3z * r20
    e21 = b3x * r01 + b3y * r11 + b3z * r21
    ex, ey, ez = 0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01)
    alpha_x = -gv[G_ATTITUDE] * ex - gv[G_RATE] * wx
    alpha_y = -gv[G_ATTITUDE] * ey - gv[G_RATE] * wy
    # about z as a rate loop, k_ω (ω_des - ω) with ω_des = -(k_R / k_ω) e_R, the rate limited
    yaw_rate_wanted = min(max(-gv[G_YAW_ATTITUDE] / gv[G_YAW_RATE] * ez, -gv[G_MAX_YAW_RATE]), gv[G_MAX_YAW_RATE])
    alpha_z = gv[G_YAW_RATE] * (yaw_rate_wanted - wz)
    j = P_INERTIA
    hx = pv[j] * wx + pv[j + 1] * wy + pv[j + 2] * wz
    hy = pv[j + 3] * wx + pv[j + 4] * wy + pv[j + 5] * wz
    hz = pv[j + 6] * wx + pv[j + 7] * wy + pv[j + 8] * wz
    mx = pv[j] * alpha_x + pv[j + 1] * alpha_y + pv[j + 2] * alpha_z + (wy * hz - wz * hy)
    my = pv[j + 3] * alpha_x + pv[j + 4] * alpha_y + pv[j + 5] * alpha_z + (wz * hx - wx * hz)
    mz = pv[j + 6] * alpha_x + pv[j + 7] * alpha_y + pv[j + 8] * alpha_z + (wx * hy - wy * hx)
    return thrust, mx, my, mz, cut, compensate * airspeed_z


@njit(inline="always", **KERNEL_OPTIONS)
def _yaw_room(base, yaw_part, low, high):
    """Largest share in [0, 1] of a rotor's yaw part that keeps its thrust within [low, high]."""
    limit = high if yaw_part > 0.0 else low
    room = (limit - base) / yaw_part if yaw_part != 0.0 else 1.0
    return min(1.0, max(0.0, room))


@njit(inline="always", **KERNEL_OPTIONS)
def mix_one(thrust, mx, my, mz, airspeed_z, pv):
    """One drone's rotor-speed commands (rad/s) for a thrust (N) and torques (N m), and a saturation flag.

    Priority: collective thrust and roll/pitch torque first, yaw torque reduced first. Roll/pitch
    keep their full value when the collective can be shifted to make room for them (the thrust
    moves as little as needed); beyond the rotors' whole range roll/pitch are scaled down. Then the
    largest share of yaw that fits is added.

    A rotor in an axial airflow ``airspeed_z`` (m/s, body z, positive when the air comes from
    above) gives ``T(ω) = k_f ω² - k_z ω u_z`` (its induced inflow); each rotor thrust is inverted
    on the rising branch, ``ω = (k_z u_z + sqrt((k_z u_z)² + 4 k_f T)) / (2 k_f)``, and lies within
    ``[T(max(ω_min, ω*)), T(ω_max)]``, ``ω* = k_z u_z / (2 k_f)`` the speed of least thrust. Below
    ``ω*`` more speed gives *less* thrust: a mixer that ignores the inflow reverses roll and pitch
    there (from ~65 m/s of axial airspeed with the default rotor drag) and the vehicle tumbles.
    With ``airspeed_z = 0`` this is ``ω = sqrt(T / k_f)`` within ``[k_f ω_min², k_f ω_max²]``.
    Written without branches (selects only) so that LLVM vectorises it over drones.
    """
    kf, slowest, fastest = pv[P_THRUST_COEFFICIENT], pv[P_MIN_ROTOR_SPEED], pv[P_MAX_ROTOR_SPEED]
    inflow = pv[P_INDUCED_INFLOW] * airspeed_z  # N per rad/s
    least = min(max(slowest, 0.5 * inflow / kf), fastest)
    low = kf * least * least - inflow * least
    high = max(kf * fastest * fastest - inflow * fastest, low)
    a = P_ALLOCATION_INVERSE
    base = min(max(0.25 * thrust, low), high)
    p1 = pv[a + 1] * mx + pv[a + 2] * my
    p2 = pv[a + 5] * mx + pv[a + 6] * my
    p3 = pv[a + 9] * mx + pv[a + 10] * my
    p4 = pv[a + 13] * mx + pv[a + 14] * my
    span = max(max(p1, p2), max(p3, p4)) - min(min(p1, p2), min(p3, p4))
    scale = (high - low) / span if span > high - low else 1.0
    p1, p2, p3, p4 = p1 * scale, p2 * scale, p3 * scale, p4 * scale
    low_part, high_part = min(min(p1, p2), min(p3, p4)), max(max(p1, p2), max(p3, p4))
    shift = min(max(0.0, low - base - low_part), high - base - high_part)
    f1, f2, f3, f4 = base + shift + p1, base + shift + p2, base + shift + p3, base + shift + p4
    y1, y2, y3, y4 = pv[a + 3] * mz, pv[a + 7] * mz, pv[a + 11] * mz, pv[a + 15] * mz
    share = min(min(_yaw_room(f1, y1, low, high), _yaw_room(f2, y2, low, high)),
                min(_yaw_room(f3, y3, low, high), _yaw_room(f4, y4, low, high)))
    saturated = (base != 0.25 * thrust) or (scale < 1.0) or (shift != 0.0) or (share < 1.0)
    f1 = min(max(f1 + share * y1, low), high)
    f2 = min(max(f2 + share * y2, low), high)
    f3 = min(max(f3 + share * y3, low), high)
    f4 = min(max(f4 + share * y4, low), high)
    return (_rotor_speed(f1, kf, inflow, least), _rotor_speed(f2, kf, inflow, least),
            _rotor_speed(f3, kf, inflow, least), _rotor_speed(f4, kf, inflow, least), saturated)


@njit(inline="always", **KERNEL_OPTIONS)
def _rotor_speed(thrust, kf, inflow, least):
    """rad/s on the rising branch of ``k_f ω² - inflow·ω = thrust``, at least ``least``."""
    return max((inflow + _sqrt(max(inflow * inflow + 4.0 * kf * thrust, 0.0))) / (2.0 * kf), least)


# --- swarm kernels ---------------------------------------------------------------------------
@njit(**KERNEL_OPTIONS)
def _project_kernel(accel, tan_tilt, min_force, max_force, gravity, out, cut):
    for i in range(accel.shape[0]):
        out[i, 0], out[i, 1], out[i, 2], cut[i] = _project_one(
            accel[i, 0], accel[i, 1], accel[i, 2], tan_tilt, min_force, max_force, gravity)


@njit(**KERNEL_OPTIONS)
def _control_kernel(accel, yaw, quaternion, body_rates, velocity, rotor_speeds, pv, gv, thrust, torque, cut,
                    airspeed_z):
    for i in range(accel.shape[0]):
        rotor_sum = rotor_speeds[i, 0] + rotor_speeds[i, 1] + rotor_speeds[i, 2] + rotor_speeds[i, 3]
        thrust[i], torque[i, 0], torque[i, 1], torque[i, 2], cut[i], airspeed_z[i] = control_one(
            accel[i, 0], accel[i, 1], accel[i, 2], math.cos(yaw[i]), math.sin(yaw[i]), quaternion[i, 0],
            quaternion[i, 1], quaternion[i, 2], quaternion[i, 3], body_rates[i, 0], body_rates[i, 1], body_rates[i, 2],
            velocity[i, 0], velocity[i, 1], velocity[i, 2], rotor_sum, pv, gv)


@njit(**KERNEL_OPTIONS)
def _mix_kernel(thrust, torque, airspeed_z, pv, command, saturated):
    for i in range(thrust.shape[0]):
        command[i, 0], command[i, 1], command[i, 2], command[i, 3], saturated[i] = mix_one(
            thrust[i], torque[i, 0], torque[i, 1], torque[i, 2], airspeed_z[i], pv)


@njit(**KERNEL_OPTIONS)
def _rotation_kernel(quaternion, out):
    for i in range(quaternion.shape[0]):
        r = rotation_from_quaternion(quaternion[i, 0], quaternion[i, 1], quaternion[i, 2], quaternion[i, 3])
        for k in range(9):
            out[i, k // 3, k % 3] = r[k]


# --- public wrappers -------------------------------------------------------------------------
def _vectors(name, value, n=None, width=3):
    array = np.ascontiguousarray(value, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != width or (n is not None and array.shape[0] != n):
        raise ValueError(f"{name}: expected shape ({'N' if n is None else n}, {width}), got {array.shape}")
    return array


def project_to_thrust_cone(accel, max_tilt_rad: float, min_specific_force: float, max_specific_force: float,
                           gravity_mps2: float = GRAVITY_MPS2):
    """The part of a world acceleration command a multirotor can fly, and where it was cut.

    The thrust per unit mass ``f = a + g ẑ`` (m/s², world) is limited vertical component first:
    ``f_z`` is clipped to ``[min_specific_force, max_specific_force]``; then the horizontal part
    keeps its direction and is shortened to at most ``f_z tan(max_tilt)`` and
    ``sqrt(f_max² - f_z²)``. The result lies in the cone, its magnitude in ``[f_min, f_max]``
    (the lower bound acts on ``f_z``: sideways thrust cannot make up a missing vertical one), a
    command already inside comes back unchanged (bit for bit) and the projection is idempotent;
    "inside" allows 1e-12 of ``f_max + g`` for rounding.

    Parameters
    ----------
    accel : (N, 3) array — commanded acceleration, m/s², world frame (gravity not included).
    max_tilt_rad : float — in (0, π/2). min_specific_force, max_specific_force : float — m/s².

    Returns
    -------
    achievable : (N, 3) array, m/s², world frame; cut : (N,) bool, True where it differs.
    """
    if not (0.0 < max_tilt_rad < math.pi / 2):
        raise ValueError(f"max_tilt_rad: must be in (0, 90) deg, got {math.degrees(max_tilt_rad):g} deg")
    if not (0.0 <= min_specific_force < max_specific_force and math.isfinite(max_specific_force)):
        raise ValueError(f"min_specific_force: need 0 <= min < max finite, got {min_specific_force!r}, "
                         f"{max_specific_force!r}")
    accel = _vectors("accel", accel)
    out, cut = np.empty_like(accel), np.empty(accel.shape[0], dtype=np.bool_)
    _project_kernel(accel, math.tan(max_tilt_rad), float(min_specific_force), float(max_specific_force),
                    float(gravity_mps2), out, cut)
    return out, cut


def attitude_control(accel, yaw, quaternion, body_rates, params: RigidQuadrotorParams,
                     controller: GeometricController, velocity=None, rotor_speeds=None):
    """Collective thrust (N,) in N, body torques (N, 3) in N m and the cone-cut flag (N,).

    ``accel`` (N, 3) m/s² world; ``yaw`` rad, scalar or (N,); ``quaternion`` (N, 4) ``(x, y, z, w)``
    body to world; ``body_rates`` (N, 3) rad/s body frame; ``velocity`` (N, 3) m/s world and
    ``rotor_speeds`` (N, 4) rad/s feed the drag compensation (zero when omitted).
    """
    accel = _vectors("accel", accel)
    n = accel.shape[0]
    quaternion = _vectors("quaternion", quaternion, n, 4)
    body_rates = _vectors("body_rates", body_rates, n)
    velocity = np.zeros((n, 3)) if velocity is None else _vectors("velocity", velocity, n)
    rotor_speeds = np.zeros((n, 4)) if rotor_speeds is None else _vectors("rotor_speeds", rotor_speeds, n, 4)
    yaw = np.ascontiguousarray(np.broadcast_to(np.asarray(yaw, dtype=np.float64), (n,)))
    thrust, torque, cut = np.empty(n), np.empty((n, 3)), np.empty(n, dtype=np.bool_)
    _control_kernel(accel, yaw, quaternion, body_rates, velocity, rotor_speeds, params.packed(),
                    controller.packed(params), thrust, torque, cut, np.empty(n))
    return thrust, torque, cut


def mix(thrust, torque, params: RigidQuadrotorParams, airspeed_z=None):
    """Rotor-speed commands (N, 4), rad/s, within the rotor limits, and a (N,) saturation flag.

    ``thrust`` (N,) collective thrust, N; ``torque`` (N, 3) body torques, N m; ``airspeed_z``
    (N,) m/s, the body-z airspeed whose induced inflow each rotor's thrust is inverted with (0
    when omitted). Thrust and roll/pitch come first, yaw is reduced first (see :func:`mix_one`).
    """
    thrust = np.ascontiguousarray(thrust, dtype=np.float64).reshape(-1)
    torque = _vectors("torque", torque, thrust.shape[0])
    airspeed_z = np.zeros(thrust.shape[0]) if airspeed_z is None else np.ascontiguousarray(
        np.broadcast_to(np.asarray(airspeed_z, dtype=np.float64), thrust.shape))
    command, saturated = np.empty((thrust.shape[0], 4)), np.empty(thrust.shape[0], dtype=np.bool_)
    _mix_kernel(thrust, torque, airspeed_z, params.packed(), command, saturated)
    return command, saturated


def rotation_matrices(quaternion) -> np.ndarray:
    """(N, 3, 3) body-to-world rotation matrices of (N, 4) ``(x, y, z, w)`` quaternions."""
    quaternion = _vectors("quaternion", quaternion, width=4)
    out = np.empty((quaternion.shape[0], 3, 3))
    _rotation_kernel(quaternion, out)
    return out
