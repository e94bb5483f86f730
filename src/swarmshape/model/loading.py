"""Loading scenarios: TOML files, ``key.path=value`` overrides, the built-in scenarios."""

from __future__ import annotations

import copy
import sys
from pathlib import Path

from swarmshape.model.schema import Scenario, ScenarioError, scenario_from_dict

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["load_scenario", "builtin_scenarios", "resolve_scenario", "read_scenario_data", "apply_overrides",
           "parse_toml", "TOMLDecodeError", "SCENARIO_DIR"]

TOMLDecodeError = tomllib.TOMLDecodeError
parse_toml = tomllib.loads

# Installed wheels carry the files inside the package; a source checkout has them at the top.
_PACKAGE = Path(__file__).resolve().parents[1]  # swarmshape/
SCENARIO_DIR = next((d for d in (_PACKAGE / "scenarios", _PACKAGE.parents[1] / "scenarios") if d.is_dir()),
                    _PACKAGE / "scenarios")
BUILTIN = {"exp1": "exp1-v-formation.toml", "exp2": "exp2-circle-to-lines.toml", "show16k": "show16k.toml",
           "show25k": "show25k.toml"}


def read_scenario_data(path: str | Path) -> dict:
    """Parse a TOML scenario file into a dict (not yet validated)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ScenarioError([f"cannot read: {error.strerror}"], str(path)) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError([f"not valid TOML: {error}"], str(path)) from None


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply ``key.path=value`` overrides (value in TOML syntax, bare words as strings) to a copy."""
    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError([f"--set {item!r}: expected key.path=value"])
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        node = data
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ScenarioError([f"--set {key}: {part} is not a table"])
        node[parts[-1]] = value
    return data


def load_scenario(path: str | Path, overrides: list[str] = ()) -> Scenario:
    """Read and validate a TOML scenario file, with optional ``key=value`` overrides."""
    path = Path(path)
    data = apply_overrides(read_scenario_data(path), list(overrides))
    scenario = scenario_from_dict(data, str(path))
    return _resolve_csv_paths(scenario, path.parent)


def _resolve_csv_paths(scenario: Scenario, base: Path) -> Scenario:
    formations = {}
    for name, formation in scenario.formations.items():
        if formation.path and not Path(formation.path).is_absolute():
            formation = formation.model_copy(update={"path": str(base / formation.path)})
        formations[name] = formation
    return scenario.model_copy(update={"formations": formations})


def builtin_scenarios() -> dict[str, Path]:
    """Built-in scenario names and their files."""
    return {name: SCENARIO_DIR / file for name, file in BUILTIN.items()}


def resolve_scenario(name_or_path: str, overrides: list[str] = ()) -> Scenario:
    """A built-in name (``exp1``, ``exp2``) or a TOML path -> validated :class:`Scenario`."""
    builtin = builtin_scenarios()
    if name_or_path in builtin:
        return load_scenario(builtin[name_or_path], overrides)
    path = Path(name_or_path)
    if not path.is_file():
        raise ScenarioError([f"no such file, and not a built-in scenario ({', '.join(builtin)})"], name_or_path)
    return load_scenario(path, overrides)
