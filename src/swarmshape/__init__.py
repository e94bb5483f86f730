"""swarmshape: drone-swarm formation control with optimal Kuhn–Munkres slot assignment.

The public API: the assignment (``assign``, ``verify``, ``verify_points``, ``cost_matrix``,
``linear_sum_assignment``, ``Assignment``, ``Objective``, ``Transform``), and — loaded on first use
— the simulator (``simulate``, ``SimResult``, ``SimulationError``) and scenarios (``Scenario``,
``ScenarioError``, ``load_scenario``, ``resolve_scenario``). The sub-packages: ``assignment``,
``model``, ``sim``, ``safety``, ``analysis``, ``shows``, ``serve``, ``viz``, ``sweep``, ``io``,
``cli`` (README, "Where things are").
"""

from swarmshape import legacy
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

_LAZY = {"simulate": "swarmshape.sim", "SimResult": "swarmshape.sim", "SimulationError": "swarmshape.sim",
         "Scenario": "swarmshape.model", "ScenarioError": "swarmshape.model", "load_scenario": "swarmshape.model",
         "resolve_scenario": "swarmshape.model"}

__all__ = ["Assignment", "Objective", "Transform", "assign", "cost_matrix", "linear_sum_assignment", "verify",
           "verify_points", *_LAZY, "__version__"]

legacy.install()


def __getattr__(name):
    """The simulator's and the scenarios' names, imported when first asked for (keeps ``import swarmshape`` light)."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'swarmshape' has no attribute {name!r}")
