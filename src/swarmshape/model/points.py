"""Points from a CSV file: x, y, z rows in metres (a CSV formation, ``plan-transition``'s inputs)."""

from __future__ import annotations

import numpy as np

from swarmshape.model.schema import ScenarioError

__all__ = ["read_points_csv"]


def _numeric_row(line: str) -> bool:
    try:
        [float(x) for x in line.split(",")]
    except ValueError:
        return False
    return True


def read_points_csv(path: str, field: str):
    """Points (K, 3), m, from a CSV of x, y, z rows (``#`` comments and one header line allowed)."""
    try:
        with open(path, encoding="utf-8") as handle:
            lines = [line for line in handle if line.strip() and not line.lstrip().startswith("#")]
    except OSError as error:
        raise ScenarioError([f"{field}: cannot read {path}: {error.strerror}"]) from None
    if lines and not _numeric_row(lines[0]):
        lines = lines[1:]  # a header (not "any letter": 1.5e+01 is a number)
    try:
        offsets = np.array([[float(x) for x in line.split(",")] for line in lines], dtype=float)
    except ValueError as error:
        raise ScenarioError([f"{field}: not numeric CSV ({error})"]) from None
    if offsets.ndim != 2 or offsets.shape[0] == 0 or offsets.shape[1] != 3 or not np.isfinite(offsets).all():
        raise ScenarioError([f"{field}: expected rows of 3 finite numbers x, y, z"])
    unique, first, counts = np.unique(offsets, axis=0, return_index=True, return_counts=True)
    if (counts > 1).any():  # two slots in one place: two drones sent to one point
        row = int(first[np.argmax(counts > 1)])
        raise ScenarioError([f"{field}: the point {offsets[row].tolist()} (row {row + 1}) is there "
                             f"{int(counts.max())} times: points must be distinct"])
    return offsets
