"""swarmshape: drone-swarm formation control with optimal Kuhn–Munkres slot assignment."""

from swarmshape.assignment import (
    Assignment,
    Objective,
    Transform,
    assign,
    cost_matrix,
    linear_sum_assignment,
    verify,
    verify_points,
)

__version__ = "0.1.0"

__all__ = [
    "Assignment",
    "Objective",
    "Transform",
    "assign",
    "cost_matrix",
    "linear_sum_assignment",
    "verify",
    "verify_points",
    "__version__",
]
