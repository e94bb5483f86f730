"""The request bodies ``swarmshape serve`` accepts, as strict pydantic models, and their errors.

Field names, versions and defaults are those the plugin's client sends
(``sbstudio/api/studio.py`` in skybrush-io/studio-blender: ``match_points``, ``plan_transition``,
``plan_takeoff``, ``decompose_points``, ``plan_landing``, ``plan_smart_rth``). Input is strict:
every coordinate and parameter is a JSON number (an integer or a float; a string ``"1"``, a
boolean or ``null`` is refused), finite, coordinates within ``COORDINATE_BOUND_M`` of the origin,
each point exactly three numbers, at most ``MAX_POINTS`` points per set — counted before any
field is validated (:func:`check_sizes`), so an oversized request costs no work beyond reading
it. Unknown fields are ignored (newer plugins may send more). A rejected request is one line:
the field's path and what is wrong (:func:`one_line`).
"""

from __future__ import annotations

from typing import Annotated, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, StrictStr, ValidationError

__all__ = ["MAX_POINTS", "COORDINATE_BOUND_M", "POINT_FIELDS", "MatchPointsRequest", "PlanTransitionRequest",
           "DecomposeRequest", "PlanTakeoffRequest", "PlanLandingRequest", "PlanSmartRTHRequest", "check_sizes",
           "one_line", "StaticFormationRequest", "MAX_SVG_BYTES"]

#: Most points in one set (``queries/limits`` reports it as ``num_drones``): the largest show
#: flown had 22,580 drones.
MAX_POINTS = 25_000
#: Largest absolute coordinate accepted, m: a 2,000 km cube, far beyond any show, and small enough
#: that every squared distance and clearance stays finite.
COORDINATE_BOUND_M = 1e6
POINT_FIELDS = ("source", "target", "points")

Coordinate = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-COORDINATE_BOUND_M,
                                    le=COORDINATE_BOUND_M)]
Point = Annotated[list[Coordinate], Field(min_length=3, max_length=3)]
Points = Annotated[list[Point], Field(min_length=1, max_length=MAX_POINTS)]
Positive = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=COORDINATE_BOUND_M)]
NonNegative = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=COORDINATE_BOUND_M)]
Altitude = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-COORDINATE_BOUND_M, le=COORDINATE_BOUND_M)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="ignore", strict=True)
    version: Literal[1] = 1


class _TwoSets(_Strict):
    source: Points
    target: Points


class MatchPointsRequest(_TwoSets):
    """``operations/match-points``: ``{version: 1, source, target, radius?}``."""
    radius: Optional[NonNegative] = None


class PlanTransitionRequest(_TwoSets):
    """``operations/plan-transition``: the plugin sends ``transition_method: "const_jerk"``."""
    max_velocity_xy: Positive
    max_velocity_z: Positive
    max_velocity_z_up: Optional[Positive] = None
    max_acceleration: Positive
    transition_method: StrictStr = "const_jerk"
    matching_method: StrictStr = "optimal"


class DecomposeRequest(_Strict):
    """``operations/decompose``: ``{version: 1, method, min_distance, points}``."""
    method: StrictStr = "greedy"
    min_distance: Positive
    points: Points


class PlanTakeoffRequest(_Strict):
    """``operations/plan-takeoff``: ``{version: 1, min_distance, points}``."""
    min_distance: Positive
    points: Points


class PlanLandingRequest(_Strict):
    """``operations/plan-landing``: ``{version: 1, points, min_distance, velocity, target_altitude,
    spindown_time}``."""
    points: Points
    min_distance: Positive
    velocity: Positive
    target_altitude: Altitude = 0.0
    spindown_time: NonNegative = 5.0


class PlanSmartRTHRequest(_TwoSets):
    """``operations/plan-smart-rth``; ``matching_method`` ("optimal") is swarmshape's own: homes
    by least total squared distance instead of drone ``i`` to home ``i``."""
    max_velocity_xy: Positive
    max_velocity_z: Positive
    max_acceleration: Positive
    min_distance: Positive
    rth_model: StrictStr = "straight_line_with_neck"
    matching_method: Optional[StrictStr] = None


#: Largest SVG source of ``create-static-formation``.
MAX_SVG_BYTES = 8 * 1024 * 1024


class SvgParameters(_Strict):
    source: Annotated[StrictStr, Field(min_length=1, max_length=MAX_SVG_BYTES)]
    n: Annotated[int, Field(strict=True, ge=1, le=MAX_POINTS)]
    size: Positive = 100.0
    angle: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=180)] = 30.0


class StaticFormationRequest(_Strict):
    """``operations/create-static-formation``: ``{version: 1, method: "svg", parameters: {version: 1,
    source, n, size, angle}}`` (``create_formation_from_svg`` in the plugin's client)."""
    method: Literal["svg"] = "svg"
    parameters: SvgParameters


def check_sizes(data: dict) -> None:
    """Raise ``ValueError`` for a point set of more than ``MAX_POINTS`` points, before any validation."""
    for name in POINT_FIELDS:
        value = data.get(name)
        if isinstance(value, list) and len(value) > MAX_POINTS:
            raise ValueError(f"{name}: {len(value):,} points, at most {MAX_POINTS:,} (queries/limits: num_drones)")


def one_line(error: ValidationError) -> str:
    """The first problem of a validation error as ``path: message (got value)``, and how many more."""
    first = error.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or "body"
    got = first.get("input")
    shown = "" if isinstance(got, (dict, list)) or first["type"] == "missing" else f" (got {got!r:.60})"
    more = f" (and {error.error_count() - 1} more)" if error.error_count() > 1 else ""
    return f"{where}: {first['msg']}{shown}{more}"
