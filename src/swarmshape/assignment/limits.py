"""The error every iterative solver stage raises past its bound, instead of running forever.

Each loop of the matching engine that repeats until a condition holds (the sparse
grow-and-certify rounds, the bottleneck bisection and its strict tests, Hopcroft–Karp's phases,
a Kuhn–Munkres search's tree and its augmenting path) has a bound derived from the problem's size
(or from float64's range) that a correct run never reaches; past it the stage raises
:class:`SolverLimitError` naming itself, the bound and the size. Loops bounded by their
structure (one pass per row, a heap's depth) need no counter and are noted where they are.
"""

from __future__ import annotations

__all__ = ["SolverLimitError", "stage_limit_message"]


class SolverLimitError(RuntimeError):
    """An iterative solver stage went past its bound (a bug or a pathological input, never a result)."""


def stage_limit_message(stage: str, bound: int, detail: str) -> str:
    """``"<stage>: no end after <bound> steps (<detail>) ..."``, the one wording of these errors."""
    return f"{stage}: no end after {bound} steps ({detail}), a bound no correct run reaches"
