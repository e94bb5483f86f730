"""A warm start from a matching alone (no duals): ``assign(..., initial_matching=slot_of)``.

A matching decided elsewhere — a planned, collision-free transition's final slots — is where the
drones are when formation keeping takes over, but it carries no dual labels. Labels are what a
warm start needs only as a starting point: the solvers free every pair that is not tight under
them and re-augment it, so *any* finite labels give an exact result; good ones give it fast. The
natural ones price every slot alike (``v = 0``: a drone's reduced costs are then its distances,
or for ``sum_squared`` — solved on the centred kernel ``-2 p̃·s̃`` — ``v = -|s̃|²``, which makes them
its squared distances up to a row constant). Under them a matching in which every drone holds its
nearest slot is optimal as it is, which is what a finished transition hands over.
"""

from __future__ import annotations

import numpy as np

from swarmshape.assignment.costs import Objective

__all__ = ["matching_start"]


def _validated(initial_matching, n: int, m: int) -> np.ndarray:
    """``initial_matching`` as an (n,) int64 matching of ``min(n, m)`` pairs, or a one-line ``ValueError``."""
    slot_of = np.asarray(initial_matching)
    if slot_of.shape != (n,) or slot_of.dtype.kind not in "iu":
        raise ValueError(f"initial_matching: expected {n} integer slot indices, got {slot_of.dtype} {slot_of.shape}")
    slot_of = slot_of.astype(np.int64)
    if n and (slot_of.min() < -1 or slot_of.max() >= m):
        bad = int(np.argmax((slot_of < -1) | (slot_of >= m)))
        raise ValueError(f"initial_matching: drone {bad} has slot {int(slot_of[bad])}, not in -1..{m - 1}")
    held = slot_of[slot_of >= 0]
    if np.unique(held).size != held.size:
        raise ValueError("initial_matching: a slot is given to more than one drone")
    if held.size != min(n, m):
        raise ValueError(f"initial_matching: {held.size} drones have a slot, expected min(N, M) = {min(n, m)}")
    return slot_of


def matching_start(initial_matching, slots, objective: Objective, n: int, m: int):
    """The warm state of a matching: ``(slot_of, drone labels, slot labels, solver slot labels)``.

    Parameters
    ----------
    initial_matching : (n,) array_like of int — slot of each drone, -1 for none (only when n > m)
    slots : (m, 3) float64 — m, validated
    objective : Objective
    n, m : int — drones and slots

    Returns
    -------
    slot_of : (n,) int64; drone labels (n,) and slot labels (m,) — zeros; solver slot labels (m,)
    — the natural labels of the form the solver minimises (m or m²)

    Raises
    ------
    ValueError
        Not a matching of ``min(n, m)`` pairs over these drones and slots.
    """
    slot_of = _validated(initial_matching, n, m)
    solver_labels = np.zeros(m)
    if objective is Objective.SUM_SQUARED and n == m:  # square sum_squared solves the centred kernel
        centred = slots - slots.mean(axis=0)
        solver_labels = -np.einsum("ij,ij->i", centred, centred)
    return slot_of, np.zeros(n), np.zeros(m), solver_labels
