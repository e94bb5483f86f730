"""A sweep's plan: the cross product of grid values and seeds, each a normal scenario run.

``SweepPlan.runs()`` lists one :class:`RunSpec` per (grid cell, seed). A run's identity
(``run_id``) is a hash of the scenario, its overrides and its seed, so a sweep started again with
the same command finds the runs it already has.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path

from swarmshape.model import ScenarioError, TOMLDecodeError, parse_toml, resolve_scenario

__all__ = ["RunSpec", "SweepPlan", "SweepError", "parse_seeds", "parse_grid", "plan_from_file"]


class SweepError(ValueError):
    """A bad sweep definition; ``problems`` holds one line per problem, each naming the field."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: ``swarmshape run SCENARIO --set OVERRIDE ... --set seed=SEED``."""

    run_id: str
    scenario: str
    overrides: tuple
    seed: int
    params: tuple  # ((grid key, value as given), ...)

    def all_overrides(self) -> list[str]:
        return list(self.overrides) + [f"seed={self.seed}"]


@dataclass(frozen=True)
class SweepPlan:
    scenario: str
    seeds: tuple
    grid: tuple = ()  # ((key, (value, ...)), ...) in the order given
    overrides: tuple = ()
    label: str = field(default="sweep")

    def cells(self):
        """Each grid cell as ((key, value), ...); one empty cell without a grid."""
        keys = [key for key, _ in self.grid]
        for values in itertools.product(*(values for _, values in self.grid)):
            yield tuple(zip(keys, values))

    def runs(self) -> list[RunSpec]:
        out = []
        for cell in self.cells():
            overrides = tuple(self.overrides) + tuple(f"{key}={value}" for key, value in cell)
            for seed in self.seeds:
                out.append(RunSpec(run_identity(self.scenario, overrides, seed), self.scenario, overrides, int(seed), cell))
        return out

    def validate(self) -> None:
        """Resolve every grid cell's scenario once (first seed) before anything runs.

        Raises :class:`SweepError` naming the grid key (or ``--set``) and the field at fault.
        """
        problems = []
        try:
            resolve_scenario(self.scenario, list(self.overrides) + [f"seed={self.seeds[0]}"])
        except ScenarioError as error:
            raise SweepError([f"{self.scenario}: {p}" for p in error.problems]) from None
        for key, values in self.grid:
            for value in values:
                try:
                    resolve_scenario(self.scenario, list(self.overrides) + [f"{key}={value}", f"seed={self.seeds[0]}"])
                except ScenarioError as error:
                    problems += [f"--grid {key}={value}: {p}" for p in error.problems]
        if problems:
            raise SweepError(problems)


def run_identity(scenario: str, overrides, seed: int) -> str:
    """A stable id of a run: its scenario (a built-in name or the file's resolved path and content),
    overrides and seed."""
    path = Path(scenario)
    source = scenario
    if path.is_file():
        source = str(path.resolve()) + ":" + hashlib.sha1(path.read_bytes()).hexdigest()
    text = json.dumps([source, list(overrides), int(seed)], separators=(",", ":"))
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def parse_seeds(text: str) -> tuple:
    """``"0:1000"`` (a Python range, ``start:stop[:step]``) or ``"3,7,9"`` -> seeds."""
    text = str(text).strip()
    try:
        if ":" in text:
            parts = [int(p) for p in text.split(":")]
            if len(parts) not in (2, 3):
                raise ValueError
            seeds = tuple(range(*parts))
        else:
            seeds = tuple(int(p) for p in text.split(",") if p.strip())
    except ValueError:
        raise SweepError([f"--seeds {text!r}: expected start:stop[:step] or a list like 3,7,9"]) from None
    if not seeds:
        raise SweepError([f"--seeds {text!r}: no seeds"])
    if any(seed < 0 for seed in seeds):
        raise SweepError([f"--seeds {text!r}: seeds must be >= 0"])
    if len(set(seeds)) != len(seeds):
        raise SweepError([f"--seeds {text!r}: a seed is repeated"])
    return seeds


def _split_values(text: str) -> list[str]:
    """Split on commas that are not inside brackets, braces or quotes (``[1, 2],[3, 4]`` -> 2 values)."""
    values, depth, quote, current = [], 0, None, ""
    for char in text:
        if quote:
            quote = None if char == quote else quote
        elif char in "\"'":
            quote = char
        elif char in "[{":
            depth += 1
        elif char in "]}":
            depth -= 1
        elif char == "," and depth == 0:
            values.append(current.strip())
            current = ""
            continue
        current += char
    values.append(current.strip())
    return values


def parse_grid(items) -> tuple:
    """``["control.law=paper,braking", ...]`` -> ((key, (value, ...)), ...)."""
    grid, problems, seen = [], [], set()
    for item in items:
        key, sep, raw = str(item).partition("=")
        key = key.strip()
        values = _split_values(raw) if sep else []
        if not sep or not key:
            problems.append(f"--grid {item!r}: expected key.path=value1,value2,...")
        elif not values or any(v == "" for v in values):
            problems.append(f"--grid {key}: an empty value in {raw!r}")
        elif key in seen:
            problems.append(f"--grid {key}: given twice")
        elif key == "seed":
            problems.append("--grid seed: use --seeds")
        elif len(set(values)) != len(values):
            problems.append(f"--grid {key}: a value is repeated in {raw!r}")
        else:
            seen.add(key)
            grid.append((key, tuple(values)))
    if problems:
        raise SweepError(problems)
    return tuple(grid)


def plan_from_file(path: str | Path, scenario_override: str | None = None) -> SweepPlan:
    """A sweep file (TOML)::

        scenario = "exp1"                  # built-in name or path (relative to this file)
        seeds = "0:200"                    # or a list [3, 7, 9]
        set = ["duration_s=20.0"]          # optional fixed overrides
        [grid]
        "control.law" = ["paper", "braking"]
        "assignment.objective" = ["sum", "sum_squared"]
    """
    path = Path(path)
    try:
        data = parse_toml(path.read_text(encoding="utf-8"))
    except (OSError, TOMLDecodeError) as error:
        raise SweepError([f"{path}: not a readable sweep file ({error})"]) from None
    unknown = set(data) - {"scenario", "seeds", "set", "grid", "label"}
    if unknown:
        raise SweepError([f"{path}: {key}: unknown key" for key in sorted(unknown)])
    scenario = scenario_override or data.get("scenario")
    if not scenario:
        raise SweepError([f"{path}: scenario: missing"])
    if scenario not in ("exp1", "exp2") and not Path(scenario).is_absolute() and (path.parent / scenario).is_file():
        scenario = str(path.parent / scenario)
    seeds = data.get("seeds", "0:1")
    seeds = parse_seeds(",".join(str(s) for s in seeds) if isinstance(seeds, list) else seeds)
    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        raise SweepError([f"{path}: grid: expected a table of key = [values]"])
    items = []
    for key, values in grid.items():
        values = values if isinstance(values, list) else [values]
        items.append(f"{key}=" + ",".join(_literal(v) for v in values))
    overrides = data.get("set", [])
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        raise SweepError([f"{path}: set: expected a list of \"key=value\" strings"])
    return SweepPlan(scenario, seeds, parse_grid(items), tuple(overrides), str(data.get("label", path.stem)))


def _literal(value) -> str:
    if isinstance(value, str):
        return value
    return json.dumps(value)
