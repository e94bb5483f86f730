"""The module paths from before the sub-package layout (``swarmshape.simulation``,
``swarmshape.formations``, ...), kept importable: each old path is the new module itself, so
``from swarmshape.scenario import resolve_scenario`` and ``import swarmshape.simulation`` keep
working. New code imports from the sub-packages (``from swarmshape.model import resolve_scenario``).
What an old module only imported from elsewhere (``swarmshape.simulation.VehicleParams``) is not kept;
the stages of ``swarmshape.stages`` take their inputs explicitly now, with new signatures.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

__all__ = ["MOVED", "install"]

#: old module path -> the module that holds its contents now
MOVED = {
    "swarmshape.scenario": "swarmshape.model",
    "swarmshape.formations": "swarmshape.model.formations",
    "swarmshape.leader": "swarmshape.model.leader",
    "swarmshape.simulation": "swarmshape.sim.loop",
    "swarmshape.stages": "swarmshape.sim.stages",
    "swarmshape.dynamics": "swarmshape.sim.dynamics",
    "swarmshape.control": "swarmshape.sim.control",
    "swarmshape.actuators": "swarmshape.sim.actuators",
    "swarmshape.faults": "swarmshape.sim.faults",
    "swarmshape.assigner": "swarmshape.sim.matching_policy",
    "swarmshape.recorder": "swarmshape.sim.recorder",
    "swarmshape.results": "swarmshape.sim.results",
    "swarmshape.separation": "swarmshape.safety.separation",
    "swarmshape.transitions": "swarmshape.safety.capt",
    "swarmshape.reactive": "swarmshape.safety.reactive",
    "swarmshape.report": "swarmshape.cli.check",
    "swarmshape.metrics": "swarmshape.analysis.metrics",
    "swarmshape.exports": "swarmshape.shows.skybrush",
    "swarmshape.crazyflie": "swarmshape.shows.crazyflie",
    "swarmshape.planning": "swarmshape.shows.planning",
    "swarmshape.plotting": "swarmshape.viz.plotting",
    "swarmshape.animation": "swarmshape.viz.animation",
    "swarmshape.viewer": "swarmshape.viz.viewer",
    "swarmshape.runs": "swarmshape.io.runs",
    "swarmshape.export_command": "swarmshape.cli.export",
    "swarmshape.planning_command": "swarmshape.cli.serve",
    "swarmshape.sweep.command": "swarmshape.cli.sweep",
    "swarmshape.sweep.stats": "swarmshape.analysis.sweep_stats",
    "swarmshape.assignment.km": "swarmshape.assignment.dense.km",
    "swarmshape.assignment.lsa": "swarmshape.assignment.dense.lsa",
    "swarmshape.assignment.bottleneck": "swarmshape.assignment.dense.bottleneck",
    "swarmshape.assignment.scale": "swarmshape.assignment.sparse.scale",
    "swarmshape.assignment.sparse_km": "swarmshape.assignment.sparse.km",
    "swarmshape.assignment.rectangular": "swarmshape.assignment.sparse.rectangular",
    "swarmshape.assignment.bottleneck_scale": "swarmshape.assignment.sparse.bottleneck",
    "swarmshape.assignment.keeping": "swarmshape.assignment.sparse.keeping",
    "swarmshape.assignment.violations": "swarmshape.assignment.sparse.violations",
}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds an old path and loads it as the new module (one module object under two names)."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        module = importlib.import_module(MOVED[spec.name])
        self._specs = getattr(self, "_specs", {})
        self._specs[spec.name] = module.__spec__  # importlib overwrites it with the alias's spec
        return module

    def exec_module(self, module):
        """Nothing to run (the new module is already executed): give it back its own spec."""
        module.__spec__ = self._specs.pop(module.__spec__.name)


def install() -> None:
    """Put the old paths on ``sys.meta_path`` (once)."""
    if not any(isinstance(finder, _Alias) for finder in sys.meta_path):
        sys.meta_path.append(_Alias())
