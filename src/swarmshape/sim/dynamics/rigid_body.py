"""The rigid-body quadrotor's numba kernels, over blocks of ``LANES`` drones (see
:mod:`~swarmshape.sim.dynamics.quadrotor` for the state, the forces and the integrator).

Inside a block every quantity is a row of ``LANES`` values in a flat array, so that LLVM turns
each loop over the lanes into SIMD instructions; the swarm kernels run the blocks in parallel
(``prange``), and a single block runs without threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from swarmshape.sim.dynamics.attitude_control import control_one, mix_one, rotation_from_quaternion
from swarmshape.sim.dynamics.quadrotor_params import (
    KERNEL_OPTIONS, P_BODY_DRAG, P_DRAG_TORQUE_COEFFICIENT, P_FLAPPING, P_GRAVITY, P_INDUCED_INFLOW, P_INERTIA,
    P_INVERSE_INERTIA, P_MASS, P_MAX_ROTOR_SPEED, P_MIN_ROTOR_SPEED, P_MOTOR_TIME_CONSTANT, P_ROTOR_DIRECTION,
    P_ROTOR_DRAG, P_ROTOR_POSITION, P_THRUST_COEFFICIENT, P_TRANSLATIONAL_LIFT)

__all__ = ["LANES", "STATE_ROWS", "fly_block", "fly_kernel", "fly_serial", "integrate_block", "integrate_kernel"]


# --- the model over a block of LANES drones ------------------------------------------------------
# Inside a block every quantity is a row of LANES values in a flat array (row r, drone i at
# r * LANES + i), so that LLVM turns each loop over the lanes into SIMD instructions.
LANES = 64
STATE_ROWS = 13  # p (3), v (3), q (4), ω (3)
_P, _V, _Q, _W = 0, 3 * LANES, 6 * LANES, 10 * LANES


@njit(**KERNEL_OPTIONS)
def _rotor_wrench(speed, rx, ry, rz, direction, bx, by, bz, wx, wy, wz, kf, km, kd, kz, kh, kflap):
    """Force (N) and moment (N m) of one rotor about the centre of mass, body frame."""
    ux = bx + wy * rz - wz * ry          # air velocity at the hub: v_b + ω × r
    uy = by + wz * rx - wx * rz
    uz = bz + wx * ry - wy * rx
    squared = speed * speed
    fx = -speed * kd * ux
    fy = -speed * kd * uy
    fz = kf * squared + kh * (ux * ux + uy * uy) - speed * kz * uz
    flap = kflap * speed
    mx = ry * fz - rz * fy - flap * uy
    my = rz * fx - rx * fz + flap * ux
    mz = rx * fy - ry * fx + direction * km * squared
    return fx, fy, fz, mx, my, mz


@njit(**KERNEL_OPTIONS)
def _derivative_lanes(state, rotors, wind, out, pv):
    """Time derivative of (p, v, q, ω) for every lane, under rotor speeds (rad/s) and a wind (m/s)."""
    kf, km = pv[P_THRUST_COEFFICIENT], pv[P_DRAG_TORQUE_COEFFICIENT]
    kd, kz, kh, kflap = pv[P_ROTOR_DRAG], pv[P_INDUCED_INFLOW], pv[P_TRANSLATIONAL_LIFT], pv[P_FLAPPING]
    r = P_ROTOR_POSITION
    x1, y1, z1, x2, y2, z2 = pv[r], pv[r + 1], pv[r + 2], pv[r + 3], pv[r + 4], pv[r + 5]
    x3, y3, z3, x4, y4, z4 = pv[r + 6], pv[r + 7], pv[r + 8], pv[r + 9], pv[r + 10], pv[r + 11]
    d = P_ROTOR_DIRECTION
    d1, d2, d3, d4 = pv[d], pv[d + 1], pv[d + 2], pv[d + 3]
    cx, cy, cz = pv[P_BODY_DRAG], pv[P_BODY_DRAG + 1], pv[P_BODY_DRAG + 2]
    inverse_mass, gravity = 1.0 / pv[P_MASS], pv[P_GRAVITY]
    j, k = P_INERTIA, P_INVERSE_INERTIA
    j0, j1, j2, j3, j4, j5, j6, j7, j8 = (pv[j], pv[j + 1], pv[j + 2], pv[j + 3], pv[j + 4], pv[j + 5],
                                          pv[j + 6], pv[j + 7], pv[j + 8])
    k0, k1, k2, k3, k4, k5, k6, k7, k8 = (pv[k], pv[k + 1], pv[k + 2], pv[k + 3], pv[k + 4], pv[k + 5],
                                          pv[k + 6], pv[k + 7], pv[k + 8])
    for i in range(LANES):
        vx, vy, vz = state[_V + i], state[_V + LANES + i], state[_V + 2 * LANES + i]
        qx, qy, qz, qw = state[_Q + i], state[_Q + LANES + i], state[_Q + 2 * LANES + i], state[_Q + 3 * LANES + i]
        wx, wy, wz = state[_W + i], state[_W + LANES + i], state[_W + 2 * LANES + i]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_from_quaternion(qx, qy, qz, qw)
        ax, ay, az = vx - wind[i], vy - wind[LANES + i], vz - wind[2 * LANES + i]
        bx = r00 * ax + r10 * ay + r20 * az     # airspeed in the body frame, Rᵀ (v - wind)
        by = r01 * ax + r11 * ay + r21 * az
        bz = r02 * ax + r12 * ay + r22 * az
        f1 = _rotor_wrench(rotors[i], x1, y1, z1, d1, bx, by, bz, wx, wy, wz, kf, km, kd, kz, kh, kflap)
        f2 = _rotor_wrench(rotors[LANES + i], x2, y2, z2, d2, bx, by, bz, wx, wy, wz, kf, km, kd, kz, kh, kflap)
        f3 = _rotor_wrench(rotors[2 * LANES + i], x3, y3, z3, d3, bx, by, bz, wx, wy, wz, kf, km, kd, kz, kh, kflap)
        f4 = _rotor_wrench(rotors[3 * LANES + i], x4, y4, z4, d4, bx, by, bz, wx, wy, wz, kf, km, kd, kz, kh, kflap)
        speed = math.sqrt(bx * bx + by * by + bz * bz)
        fx = f1[0] + f2[0] + f3[0] + f4[0] - speed * cx * bx
        fy = f1[1] + f2[1] + f3[1] + f4[1] - speed * cy * by
        fz = f1[2] + f2[2] + f3[2] + f4[2] - speed * cz * bz
        mx = f1[3] + f2[3] + f3[3] + f4[3]
        my = f1[4] + f2[4] + f3[4] + f4[4]
        mz = f1[5] + f2[5] + f3[5] + f4[5]
        out[_P + i], out[_P + LANES + i], out[_P + 2 * LANES + i] = vx, vy, vz
        out[_V + i] = (r00 * fx + r01 * fy + r02 * fz) * inverse_mass
        out[_V + LANES + i] = (r10 * fx + r11 * fy + r12 * fz) * inverse_mass
        out[_V + 2 * LANES + i] = (r20 * fx + r21 * fy + r22 * fz) * inverse_mass - gravity
        out[_Q + i] = 0.5 * (qw * wx + qy * wz - qz * wy)               # q̇ = q ⊗ (ω, 0) / 2
        out[_Q + LANES + i] = 0.5 * (qw * wy + qz * wx - qx * wz)
        out[_Q + 2 * LANES + i] = 0.5 * (qw * wz + qx * wy - qy * wx)
        out[_Q + 3 * LANES + i] = -0.5 * (qx * wx + qy * wy + qz * wz)
        hx, hy, hz = j0 * wx + j1 * wy + j2 * wz, j3 * wx + j4 * wy + j5 * wz, j6 * wx + j7 * wy + j8 * wz
        tx, ty, tz = mx - (wy * hz - wz * hy), my - (wz * hx - wx * hz), mz - (wx * hy - wy * hx)
        out[_W + i] = k0 * tx + k1 * ty + k2 * tz                       # ω̇ = J⁻¹ (M - ω × J ω)
        out[_W + LANES + i] = k3 * tx + k4 * ty + k5 * tz
        out[_W + 2 * LANES + i] = k6 * tx + k7 * ty + k8 * tz


@njit(**KERNEL_OPTIONS)
def _motor_lag(start, command, decay, out):
    """Rotor speeds after a held command: c + (ω₀ - c) e^{-t/τ}, all four rows."""
    for k in range(4 * LANES):
        out[k] = command[k] + (start[k] - command[k]) * decay


@njit(**KERNEL_OPTIONS)
def _rk4_lanes(work, rotors, command, wind, pv, h, decay_half, decay_full):
    """One RK4 step of h s for every lane; ``work`` rows: state, stage, derivative, sum.

    The four stages share one call site of the derivative (one compiled copy, not four).
    """
    n = STATE_ROWS * LANES
    state, stage, slope, total = work[0:n], work[n:2 * n], work[2 * n:3 * n], work[3 * n:4 * n]
    stage_rotors = rotors[4 * LANES:8 * LANES]
    for k in range(n):
        stage[k] = state[k]
        total[k] = 0.0
    for k in range(4 * LANES):
        stage_rotors[k] = rotors[k]
    for index in range(4):
        _derivative_lanes(stage, stage_rotors, wind, slope, pv)
        weight = 1.0 if index == 0 or index == 3 else 2.0
        advance = 0.5 * h if index < 2 else h
        for k in range(n):
            total[k] += weight * slope[k]
            stage[k] = state[k] + advance * slope[k]
        _motor_lag(rotors, command, decay_half if index < 2 else decay_full, stage_rotors)
    for k in range(n):
        state[k] += h / 6.0 * total[k]
    _motor_lag(rotors, command, decay_full, rotors)
    for i in range(LANES):
        qx, qy, qz, qw = state[_Q + i], state[_Q + LANES + i], state[_Q + 2 * LANES + i], state[_Q + 3 * LANES + i]
        inverse_norm = 1.0 / math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        for c in range(4):
            state[_Q + c * LANES + i] *= inverse_norm


@njit(**KERNEL_OPTIONS)
def _control_lanes(state, rotors, command_in, out, pv, gv):
    """Controller and mixer for every lane: rotor commands in ``out`` rows 0-3, flags ORed into 4-5."""
    for i in range(LANES):
        collective, mx, my, mz, cut, airspeed_z = control_one(
            command_in[i], command_in[LANES + i], command_in[2 * LANES + i], command_in[3 * LANES + i],
            command_in[4 * LANES + i], state[_Q + i], state[_Q + LANES + i], state[_Q + 2 * LANES + i],
            state[_Q + 3 * LANES + i], state[_W + i], state[_W + LANES + i], state[_W + 2 * LANES + i],
            state[_V + i], state[_V + LANES + i], state[_V + 2 * LANES + i],
            rotors[i] + rotors[LANES + i] + rotors[2 * LANES + i] + rotors[3 * LANES + i], pv, gv)
        c1, c2, c3, c4, saturated = mix_one(collective, mx, my, mz, airspeed_z, pv)
        out[i], out[LANES + i], out[2 * LANES + i], out[3 * LANES + i] = c1, c2, c3, c4
        out[4 * LANES + i] = max(out[4 * LANES + i], 1.0 if cut else 0.0)
        out[5 * LANES + i] = max(out[5 * LANES + i], 1.0 if saturated else 0.0)


@njit(**KERNEL_OPTIONS)
def _gather(arrays_start, count, position, velocity, quaternion, body_rates, rotor_speeds, wind, work, rotors,
            wind_lanes):
    """Copy drones ``arrays_start ...`` into the block; lanes past ``count`` repeat the first drone."""
    for i in range(LANES):
        d = arrays_start + (i if i < count else 0)
        for c in range(3):
            work[_P + c * LANES + i] = position[d, c]
            work[_V + c * LANES + i] = velocity[d, c]
            work[_W + c * LANES + i] = body_rates[d, c]
            wind_lanes[c * LANES + i] = wind[d, c]
        for c in range(4):
            work[_Q + c * LANES + i] = quaternion[d, c]
            rotors[c * LANES + i] = rotor_speeds[d, c]


@njit(**KERNEL_OPTIONS)
def _scatter(arrays_start, count, work, rotors, position, velocity, quaternion, body_rates, rotor_speeds):
    for i in range(count):
        d = arrays_start + i
        for c in range(3):
            position[d, c] = work[_P + c * LANES + i]
            velocity[d, c] = work[_V + c * LANES + i]
            body_rates[d, c] = work[_W + c * LANES + i]
        for c in range(4):
            quaternion[d, c] = work[_Q + c * LANES + i]
            rotor_speeds[d, c] = rotors[c * LANES + i]


@njit(**KERNEL_OPTIONS)
def integrate_block(start, count, position, velocity, quaternion, body_rates, rotor_speeds, command, wind, pv,
                     h, steps):
    work, rotors = np.empty(4 * STATE_ROWS * LANES), np.empty(8 * LANES)
    wind_lanes, command_lanes = np.empty(3 * LANES), np.empty(4 * LANES)
    _gather(start, count, position, velocity, quaternion, body_rates, rotor_speeds, wind, work, rotors, wind_lanes)
    low, high = pv[P_MIN_ROTOR_SPEED], pv[P_MAX_ROTOR_SPEED]
    for i in range(LANES):
        d = start + (i if i < count else 0)
        for c in range(4):
            command_lanes[c * LANES + i] = min(max(command[d, c], low), high)
    tau = pv[P_MOTOR_TIME_CONSTANT]
    decay_half, decay_full = math.exp(-0.5 * h / tau), math.exp(-h / tau)
    for _ in range(steps):
        _rk4_lanes(work, rotors, command_lanes, wind_lanes, pv, h, decay_half, decay_full)
    _scatter(start, count, work, rotors, position, velocity, quaternion, body_rates, rotor_speeds)


@njit(**KERNEL_OPTIONS)
def fly_block(start, count, position, velocity, quaternion, body_rates, rotor_speeds, accel, yaw, wind, pv, gv,
               h, steps, substeps, achieved_accel, cut, thrust, tilt, saturated):
    work, rotors = np.empty(4 * STATE_ROWS * LANES), np.empty(8 * LANES)
    wind_lanes, command_in, out = np.empty(3 * LANES), np.empty(5 * LANES), np.zeros(6 * LANES)
    _gather(start, count, position, velocity, quaternion, body_rates, rotor_speeds, wind, work, rotors, wind_lanes)
    for i in range(LANES):
        d = start + (i if i < count else 0)
        for c in range(3):
            command_in[c * LANES + i] = accel[d, c]
        command_in[3 * LANES + i], command_in[4 * LANES + i] = math.cos(yaw[d]), math.sin(yaw[d])
    step, tau = h / substeps, pv[P_MOTOR_TIME_CONSTANT]
    decay_half, decay_full = math.exp(-0.5 * step / tau), math.exp(-step / tau)
    for _ in range(steps):
        _control_lanes(work, rotors, command_in, out, pv, gv)
        for _ in range(substeps):
            _rk4_lanes(work, rotors, out, wind_lanes, pv, step, decay_half, decay_full)
    duration, kf = h * steps, pv[P_THRUST_COEFFICIENT]
    for i in range(count):
        d = start + i
        for c in range(3):
            achieved_accel[d, c] = (work[_V + c * LANES + i] - velocity[d, c]) / duration
        cut[d], saturated[d] = out[4 * LANES + i] > 0.0, out[5 * LANES + i] > 0.0
        w1, w2, w3, w4 = rotors[i], rotors[LANES + i], rotors[2 * LANES + i], rotors[3 * LANES + i]
        thrust[d] = kf * (w1 * w1 + w2 * w2 + w3 * w3 + w4 * w4)
        qx, qy = work[_Q + i], work[_Q + LANES + i]
        tilt[d] = math.acos(min(1.0, max(-1.0, 1.0 - 2.0 * (qx * qx + qy * qy))))
    _scatter(start, count, work, rotors, position, velocity, quaternion, body_rates, rotor_speeds)


# --- swarm kernels (in place, parallel over blocks; a single block runs without threads) ------
@njit(parallel=True, **KERNEL_OPTIONS)
def integrate_kernel(position, velocity, quaternion, body_rates, rotor_speeds, command, wind, pv, h, steps):
    n = position.shape[0]
    for block in prange((n + LANES - 1) // LANES):
        start = block * LANES
        integrate_block(start, min(LANES, n - start), position, velocity, quaternion, body_rates, rotor_speeds,
                         command, wind, pv, h, steps)


@njit(**KERNEL_OPTIONS)
def fly_serial(position, velocity, quaternion, body_rates, rotor_speeds, accel, yaw, wind, pv, gv, h, steps,
               substeps, achieved_accel, cut, thrust, tilt, saturated):
    """:func:`fly_kernel` on the calling thread: for a few blocks, where waking a thread pool
    costs more than it gives (and, with the other core busy, up to 100x more)."""
    n = position.shape[0]
    for block in range((n + LANES - 1) // LANES):
        start = block * LANES
        fly_block(start, min(LANES, n - start), position, velocity, quaternion, body_rates, rotor_speeds, accel,
                   yaw, wind, pv, gv, h, steps, substeps, achieved_accel, cut, thrust, tilt, saturated)


@njit(parallel=True, **KERNEL_OPTIONS)
def fly_kernel(position, velocity, quaternion, body_rates, rotor_speeds, accel, yaw, wind, pv, gv, h, steps,
                substeps, achieved_accel, cut, thrust, tilt, saturated):
    n = position.shape[0]
    for block in prange((n + LANES - 1) // LANES):
        start = block * LANES
        fly_block(start, min(LANES, n - start), position, velocity, quaternion, body_rates, rotor_speeds, accel,
                   yaw, wind, pv, gv, h, steps, substeps, achieved_accel, cut, thrust, tilt, saturated)
