"""The package's architecture as rules a change can break: imports, core purity, old paths, recording rule."""

import ast
import importlib
from pathlib import Path

import numpy as np
import pytest

import swarmshape
from swarmshape.legacy import MOVED

PACKAGE = Path(swarmshape.__file__).resolve().parent
SOURCES = sorted(PACKAGE.rglob("*.py"))
CORE = ("assignment", "model", "sim", "safety", "analysis")
EDGE = ("cli", "serve", "viz", "sweep", "shows", "io")


def _module_of(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path):
    """(importing module, imported module, names) for every ``from swarmshape... import`` in ``path``."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("swarmshape"):
            yield _module_of(path), node.module, [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level:
            yield _module_of(path), "." * node.level + (node.module or ""), [alias.name for alias in node.names]


def _package_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_no_relative_imports_and_no_private_names_across_modules():
    problems = []
    for path in SOURCES:
        for importer, imported, names in _imports(path):
            if imported.startswith("."):
                problems.append(f"{importer}: relative import {imported}")
            private = [name for name in names if name.startswith("_")]
            if private and imported != importer:
                problems.append(f"{importer}: imports {private} from {imported}")
    assert problems == []


def test_other_packages_import_through_each_packages_init():
    """``from swarmshape.sim.loop import simulate`` only inside ``sim``; elsewhere ``from swarmshape.sim import``."""
    problems = []
    for path in SOURCES:
        for importer, imported, names in _imports(path):
            target = _package_of(imported)
            if target and target != _package_of(importer) and imported.count(".") > 1 and _package_of(importer):
                problems.append(f"{importer}: from {imported} import {', '.join(names)}")
    assert problems == []


@pytest.mark.parametrize("package", CORE)
def test_core_packages_never_print_plot_or_reach_up(package):
    """Core code is free of I/O and plotting, and never imports the edge packages above it."""
    problems = []
    for path in sorted((PACKAGE / package).rglob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
                problems.append(f"{path.name}:{node.lineno}: print")
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                modules = [alias.name for alias in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                for module in modules:
                    if module.startswith("matplotlib") or _package_of(module) in EDGE and module.startswith("swarmshape"):
                        problems.append(f"{path.name}:{node.lineno}: imports {module}")
    assert problems == []


@pytest.mark.parametrize("old", sorted(MOVED))
def test_old_module_paths_are_the_new_modules(old):
    assert importlib.import_module(old) is importlib.import_module(MOVED[old])


def test_public_api_from_the_top():
    from swarmshape import (Assignment, Scenario, ScenarioError, SimResult, SimulationError, assign, cost_matrix,
                            linear_sum_assignment, load_scenario, resolve_scenario, simulate, verify, verify_points)
    from swarmshape.model import resolve_scenario as resolved
    from swarmshape.sim import simulate as simulated

    assert simulate is simulated and resolve_scenario is resolved
    assert all(callable(f) for f in (assign, cost_matrix, linear_sum_assignment, load_scenario, verify, verify_points))
    assert {Assignment, Scenario, ScenarioError, SimResult, SimulationError} <= {getattr(swarmshape, n) for n in swarmshape.__all__
                                                                                 if n[0].isupper()}
    with pytest.raises(AttributeError, match="no attribute 'simulation_loop'"):
        swarmshape.simulation_loop  # noqa: B018


def test_recording_rule_lives_in_the_library(tmp_path):
    from swarmshape.model import resolve_scenario
    from swarmshape.sim import MemoryRecorder, simulate, streams_by_default
    from swarmshape.sim.recorder import choose_recorder

    large = resolve_scenario("exp1", ["swarm.n_drones=2000"])
    small = resolve_scenario("exp1", ["swarm.n_drones=12", "duration_s=0.3"])
    assert streams_by_default(large) and not streams_by_default(small)
    assert choose_recorder(large, "auto") is MemoryRecorder  # no file to stream to: memory
    assert choose_recorder(large, "auto", tmp_path / "a.h5") is not MemoryRecorder
    assert choose_recorder(small, "auto", tmp_path / "a.h5") is MemoryRecorder
    with pytest.raises(ValueError, match="^record: must be one of auto, memory, stream"):
        choose_recorder(small, "disk")
    with pytest.raises(ValueError, match="^recording_path: record='stream' needs"):
        simulate(small, record="stream")
    streamed = simulate(small, record="stream", recording_path=tmp_path / "run.h5")
    in_memory = simulate(small)
    assert streamed.recording == str(tmp_path / "run.h5") and in_memory.recording is None
    np.testing.assert_allclose(np.asarray(streamed.position), in_memory.position, rtol=0, atol=1e-3)  # float32


def test_faults_stage_returns_a_new_fleet_and_leaves_its_input_alone():
    from swarmshape.model import resolve_scenario
    from swarmshape.sim.setup import Setup
    from swarmshape.sim.stages import Fleet, apply_faults

    scenario = resolve_scenario("exp1", ["swarm.n_drones=5", "faults.losses=[{at_s=1.0, lose=[0, 3]}]",
                                         "faults.failover_delay_s=0.5"])
    setup = Setup.from_scenario(scenario)
    position = np.array([[0.0, 0, 0], [5, 0, 0], [2, 0, 0], [1, 0, 0], [9, 0, 0]])
    rng = np.random.default_rng(0)
    fleet = Fleet(np.ones(5, dtype=bool))
    before = apply_faults(fleet, setup, 0, 0.5, position, rng)
    assert before.losses_done == 0 and before.records == () and before.fleet.leader == 0
    lost = apply_faults(fleet, setup, 0, 1.0, position, rng)
    assert fleet.alive.all() and fleet.leader == 0  # the input is unchanged
    assert lost.losses_done == 1 and lost.fleet.alive.tolist() == [False, True, True, False, True]
    assert lost.fleet.leader == -1 and not lost.fleet.leader_kinematic and lost.fleet.lost_leader[0] == 1.0
    assert lost.records == ({"at_s": 1.0, "lost": [0, 3], "leader_lost": True, "new_leader": None},)
    waiting = apply_faults(lost.fleet, setup, 1, 1.4, position, rng)
    assert waiting.fleet.leader == -1 and waiting.records == ()
    promoted = apply_faults(lost.fleet, setup, 1, 1.5, position, rng)
    assert promoted.fleet.leader == 2  # the alive drone closest to the lost leader's last position
    assert promoted.fleet.followers().tolist() == [1, 4]
    assert promoted.records[0]["new_leader"] == 2 and promoted.records[0]["time_without_leader_s"] == 0.5


def test_an_old_path_leaves_the_new_module_its_own_spec():
    import importlib.resources

    import swarmshape.viewer  # noqa: F401  (the old path, loaded first)
    import swarmshape.viz.viewer as viewer

    assert viewer.__spec__.name == "swarmshape.viz.viewer" and viewer.__spec__.submodule_search_locations
    assert (importlib.resources.files("swarmshape.viz.viewer") / "template.html").is_file()
