"""Statistics of a sweep table: per-cell groups, medians and spreads, a binomial confidence interval."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["wilson_interval", "cells", "cell_label", "cell_statistics", "numeric_keys", "param_keys"]


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval (95 % by default) for a binomial proportion; (0, 1) without trials.

    Unlike the normal approximation it stays inside [0, 1] and is sensible for 0 or all
    successes (0 violations in 200 runs gives [0, 1.9 %], not [0, 0]).
    """
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def param_keys(columns) -> list[str]:
    return [c for c in columns if c.startswith("param.")]


def cells(rows: dict, keys: list[str]):
    """{cell (tuple of values): row indices} in first-seen order; ``rows`` maps column -> list."""
    groups: dict = {}
    count = len(rows["run_id"])
    for index in range(count):
        cell = tuple(rows[key][index] for key in keys)
        groups.setdefault(cell, []).append(index)
    return groups


def cell_label(keys, cell) -> str:
    return ", ".join(f"{key.removeprefix('param.')}={value}" for key, value in zip(keys, cell)) or "all runs"


def _median_iqr(values):
    values = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if values.size == 0:
        return None, None, None
    q1, median, q3 = np.percentile(values, [25, 50, 75])
    return float(median), float(q1), float(q3)


def cell_statistics(rows: dict, keys: list[str], metrics: list[str]) -> list[dict]:
    """One dict per cell: runs, failed, P(separation violated) with its Wilson interval, and for
    each metric its median, quartiles and how many runs had a value."""
    out = []
    for cell, index in cells(rows, keys).items():
        errors = [rows["error"][i] for i in index]
        ok = [i for i, e in zip(index, errors) if e is None]
        violated = sum(bool(rows["separation_violated"][i]) for i in ok)
        low, high = wilson_interval(violated, len(ok))
        entry = {"cell": cell_label(keys, cell), "values": dict(zip(keys, cell)), "runs": len(index),
                 "failed": len(index) - len(ok), "violations": violated,
                 "p_violation": violated / len(ok) if ok else math.nan, "p_violation_ci": (low, high)}
        for metric in metrics:
            values = [rows[metric][i] for i in ok]
            median, q1, q3 = _median_iqr(values)
            entry[metric] = {"median": median, "q1": q1, "q3": q3,
                             "count": int(sum(v is not None and np.isfinite(v) for v in values))}
        out.append(entry)
    return out


def numeric_keys(rows: dict, keys: list[str]) -> list[str]:
    """Grid keys whose every value reads as a number (for metric-against-parameter figures)."""
    numeric = []
    for key in keys:
        try:
            [float(v) for v in rows[key]]
        except (TypeError, ValueError):
            continue
        if len(set(rows[key])) > 1:
            numeric.append(key)
    return numeric
