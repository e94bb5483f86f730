"""Continuous separation: the closest approach of drone pairs over an interval, exactly.

Between two recorded states a simulated drone moves under one constant acceleration
(:func:`swarmshape.sim.dynamics.step`), so over a step of ``Δt`` its path is the quadratic through
``p0`` with velocity ``v0`` that ends at ``p1``: ``a = 2 (p1 − p0 − v0 Δt) / Δt²``. For a pair
the relative path ``r(τ) = r0 + v τ + a τ² / 2`` has ``|r|²`` minimal at ``τ = 0``, ``τ = Δt``
or a root of the cubic ``r·r' = r0·v + (r0·a + v·v) τ + 1.5 (v·a) τ² + 0.5 (a·a) τ³``; the
cubic's monotone pieces (split at the roots of its derivative) are bisected to machine
precision. So a pair that touches between two samples is not missed, whatever ``Δt`` is.

Which pairs: every pair of a small swarm; above a size, the pairs a k-d tree finds within
``max(safety, closest so far) + 2 e`` at the interval's start, where ``e`` bounds how far any drone
strays from its start within the interval (``|p_s − p_0| + |v_s| Δt + |a_s| Δt² / 2`` over its
steps): a pair further apart cannot come closer than that during the interval.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["interval_closest", "excursion_bound"]


@njit(cache=True, inline="always")
def _at(r0, v, a, tau):
    x = r0[0] + tau * (v[0] + 0.5 * tau * a[0])
    y = r0[1] + tau * (v[1] + 0.5 * tau * a[1])
    z = r0[2] + tau * (v[2] + 0.5 * tau * a[2])
    return x * x + y * y + z * z


@njit(cache=True, inline="always")
def _slope(c0, c1, c2, c3, tau):
    return c0 + tau * (c1 + tau * (c2 + tau * c3))


@njit(cache=True)
def _bisect(c0, c1, c2, c3, low, high):
    g_low = _slope(c0, c1, c2, c3, low)
    for _ in range(80):
        mid = 0.5 * (low + high)
        g_mid = _slope(c0, c1, c2, c3, mid)
        if (g_mid < 0) == (g_low < 0):
            low, g_low = mid, g_mid
        else:
            high = mid
        if high - low <= 1e-15 * max(1.0, high):
            break
    return 0.5 * (low + high)


@njit(cache=True)
def segment_minimum(r0, v, a, dt):
    """(|r|² at its minimum over [0, dt], τ of it) for ``r(τ) = r0 + v τ + a τ² / 2``."""
    best, best_tau = _at(r0, v, a, 0.0), 0.0
    end = _at(r0, v, a, dt)
    if end < best:
        best, best_tau = end, dt
    c0 = r0[0] * v[0] + r0[1] * v[1] + r0[2] * v[2]
    c1 = r0[0] * a[0] + r0[1] * a[1] + r0[2] * a[2] + v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    c2 = 1.5 * (v[0] * a[0] + v[1] * a[1] + v[2] * a[2])
    c3 = 0.5 * (a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    cuts = np.empty(4)
    cuts[0], count = 0.0, 1
    # roots of the cubic's derivative c1 + 2 c2 τ + 3 c3 τ² split [0, dt] into monotone pieces
    qa, qb, qc = 3.0 * c3, 2.0 * c2, c1
    if qa != 0.0:
        disc = qb * qb - 4.0 * qa * qc
        if disc > 0.0:
            root = np.sqrt(disc)
            first, second = (-qb - root) / (2.0 * qa), (-qb + root) / (2.0 * qa)
            if first > second:
                first, second = second, first
            if 0.0 < first < dt:
                cuts[count] = first
                count += 1
            if 0.0 < second < dt:
                cuts[count] = second
                count += 1
    elif qb != 0.0:
        tau = -qc / qb
        if 0.0 < tau < dt:
            cuts[count] = tau
            count += 1
    cuts[count] = dt
    count += 1
    for k in range(count - 1):
        low, high = cuts[k], cuts[k + 1]
        if _slope(c0, c1, c2, c3, low) < 0.0 <= _slope(c0, c1, c2, c3, high):
            tau = _bisect(c0, c1, c2, c3, low, high)
            value = _at(r0, v, a, tau)
            if value < best:
                best, best_tau = value, tau
    return best, best_tau


@njit(cache=True)
def _first_under(r0, v, a, limit2, tau_under):
    """A τ in [0, tau_under] where |r|² crosses ``limit2`` (|r(0)|² >= limit2 > |r(tau_under)|²)."""
    low, high = 0.0, tau_under
    for _ in range(80):
        mid = 0.5 * (low + high)
        if _at(r0, v, a, mid) >= limit2:
            low = mid
        else:
            high = mid
    return high


@njit(cache=True)
def interval_closest(positions, velocities, dts, pairs, limit, best_so_far, excursion):
    """Closest approach over an interval of ``S`` steps for the given pairs.

    positions : (S + 1, K, 3) m; velocities : (S, K, 3) m/s at each step's start; dts : (S,) s;
    pairs : (P, 2) int; limit : the safety distance, m; best_so_far : the run's closest so far, m;
    excursion : (K,) m, each drone's :func:`excursion_bound` (a pair whose start distance minus both
    reaches is above the threshold is skipped whole).

    Returns ``(best, i, j, step, tau, close)``: the closest distance found below ``best_so_far``
    (else ``inf``) with its pair, step and time into the step, and ``close`` (C, 8) rows ``i, j,
    min distance, step of min, τ of min, step first under, τ first under, was under at start`` for
    every pair closer than ``limit`` at some moment. Segments that cannot matter are skipped by the
    bound ``|r0| − |v| Δt − |a| Δt² / 2``.
    """
    n_steps = dts.shape[0]
    threshold = max(limit, best_so_far)
    best, best_i, best_j, best_step, best_tau = np.inf, -1, -1, -1, 0.0
    close = np.empty((16, 8))
    n_close = 0
    r0 = np.empty(3)
    v = np.empty(3)
    a = np.empty(3)
    limit2 = limit * limit
    for p in range(pairs.shape[0]):
        i, j = pairs[p, 0], pairs[p, 1]
        dx = positions[0, j, 0] - positions[0, i, 0]
        dy = positions[0, j, 1] - positions[0, i, 1]
        dz = positions[0, j, 2] - positions[0, i, 2]
        if np.sqrt(dx * dx + dy * dy + dz * dz) - excursion[i] - excursion[j] >= threshold:
            continue
        pair_min, pair_step, pair_tau = np.inf, -1, 0.0
        first_step, first_tau, under_at_start = -1, 0.0, 0.0
        for s in range(n_steps):
            dt = dts[s]
            speed = 0.0
            reach = 0.0
            for c in range(3):
                r0[c] = positions[s, j, c] - positions[s, i, c]
                v[c] = velocities[s, j, c] - velocities[s, i, c]
                r1 = positions[s + 1, j, c] - positions[s + 1, i, c]
                a[c] = 2.0 * (r1 - r0[c] - v[c] * dt) / (dt * dt)
                speed += v[c] * v[c]
                reach += a[c] * a[c]
            lower = np.sqrt(r0[0] * r0[0] + r0[1] * r0[1] + r0[2] * r0[2]) - np.sqrt(speed) * dt - 0.5 * np.sqrt(reach) * dt * dt
            if lower >= threshold:
                continue
            d2, tau = segment_minimum(r0, v, a, dt)
            if d2 < pair_min * pair_min:
                pair_min, pair_step, pair_tau = np.sqrt(d2), s, tau
            if d2 < limit2 and first_step < 0:
                start2 = r0[0] * r0[0] + r0[1] * r0[1] + r0[2] * r0[2]
                first_step = s
                if start2 < limit2:
                    under_at_start = 1.0 if s == 0 else 0.0
                    first_tau = 0.0
                else:
                    first_tau = _first_under(r0, v, a, limit2, tau)
        if pair_min < best and pair_min < best_so_far:
            best, best_i, best_j, best_step, best_tau = pair_min, i, j, pair_step, pair_tau
        if first_step >= 0:
            if n_close == close.shape[0]:
                grown = np.empty((2 * n_close, 8))
                grown[:n_close] = close
                close = grown
            row = close[n_close]
            row[0], row[1], row[2], row[3] = i, j, pair_min, pair_step
            row[4], row[5], row[6], row[7] = pair_tau, first_step, first_tau, under_at_start
            n_close += 1
    return best, best_i, best_j, best_step, best_tau, close[:n_close]


def excursion_bound(positions, velocities, dts) -> np.ndarray:
    """(K,) m: how far each drone can be from ``positions[0]`` at any moment of the interval."""
    offsets = np.linalg.norm(positions[:-1] - positions[0], axis=2)  # (S, K) at each step's start
    accel = 2 * (positions[1:] - positions[:-1] - velocities * dts[:, None, None]) / (dts[:, None, None] ** 2)
    within = (np.linalg.norm(velocities, axis=2) * dts[:, None]
              + 0.5 * np.linalg.norm(accel, axis=2) * dts[:, None] ** 2)
    return (offsets + within).max(axis=0)
