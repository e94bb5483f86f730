"""``swarmshape serve``: the transition planning of Skybrush Studio's server API, locally, no drone cap.

Skybrush Studio for Blender (the plugin) talks to its server with ``urllib``: GET for
``queries/…``, POST with a gzip-compressed JSON body for ``operations/…``; it accepts only
``application/json`` answers with status 200, and on status 400 shows the body's ``detail``
string to the user (any other status becomes "HTTP error N, a server-side issue"). This server
speaks that subset (the wire format is the plugin's public client, ``sbstudio/api/studio.py``,
``base.py`` and ``types.py`` in skybrush-io/studio-blender):

* ``GET queries/version`` and ``GET queries/limits`` (no ``num_drones``: no cap);
* ``POST operations/match-points`` ``{version: 1, source, target, radius?}`` ->
  ``{version: 1, mapping, clearance}`` (:func:`swarmshape.shows.planning.match_points`);
* ``POST operations/plan-transition`` ``{version: 1, source, target, max_velocity_xy,
  max_velocity_z, max_velocity_z_up?, max_acceleration, transition_method, matching_method}`` ->
  ``{version: 1, start_times, durations, mapping, clearance}``
  (:func:`swarmshape.shows.planning.plan_transition`);
* everything else: status 400 with a ``detail`` saying swarmshape does not provide it.

Routes answer both at the root and under ``/api/v1/`` (the public server's prefix). Every
malformed request gets status 400 and a one-line ``detail``; bodies are limited to
``MAX_BODY_BYTES`` (compressed and decompressed) and point sets to ``MAX_POINTS``. Starlette is
the framework (the ASGI core FastAPI is built on, kept by Encode; routing, thread pool and error
handling without FastAPI's own 422 error format, which the plugin would not show) and uvicorn
the server. The planning runs in Starlette's thread pool, so the event loop keeps answering.
"""

from __future__ import annotations

import gzip
import json
import math
import zlib
from typing import Annotated, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

__all__ = ["create_app", "run_server", "MAX_POINTS", "MAX_BODY_BYTES", "API_VERSION", "BadRequest", "MatchPointsRequest",
           "PlanTransitionRequest"]

MAX_POINTS = 20_000
MAX_BODY_BYTES = 64 * 1024 * 1024
API_VERSION = "2.99.0"  # what queries/version reports: above the plugin's minimum backend version

Coordinate = Annotated[list[float], Field(min_length=3, max_length=3)]


class _Request(BaseModel):
    model_config = ConfigDict(extra="ignore")
    version: Literal[1] = 1
    source: Annotated[list[Coordinate], Field(min_length=1, max_length=MAX_POINTS)]
    target: Annotated[list[Coordinate], Field(min_length=1, max_length=MAX_POINTS)]

    @field_validator("source", "target")
    @classmethod
    def _finite(cls, points):
        for k, point in enumerate(points):
            if not all(math.isfinite(c) for c in point):
                raise ValueError(f"point {k} has a non-finite coordinate")
        return points


class MatchPointsRequest(_Request):
    radius: Optional[Annotated[float, Field(ge=0, allow_inf_nan=False)]] = None


class PlanTransitionRequest(_Request):
    max_velocity_xy: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    max_velocity_z: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    max_velocity_z_up: Optional[Annotated[float, Field(gt=0, allow_inf_nan=False)]] = None
    max_acceleration: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    transition_method: str = "const_jerk"
    matching_method: str = "optimal"


class BadRequest(Exception):
    """Answered with status 400 and ``{"detail": message}``."""


def _one_line(error: ValidationError) -> str:
    first = error.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or "body"
    more = f" (and {error.error_count() - 1} more)" if error.error_count() > 1 else ""
    return f"{where}: {first['msg']}{more}"


async def _json_body(request) -> dict:
    body = b""
    async for chunk in request.stream():
        body += chunk
        if len(body) > MAX_BODY_BYTES:
            raise BadRequest(f"request body: larger than {MAX_BODY_BYTES} bytes")
    if request.headers.get("content-encoding", "").lower() == "gzip":
        try:
            inflater = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)
            body = inflater.decompress(body, MAX_BODY_BYTES)
            if inflater.unconsumed_tail:
                raise BadRequest(f"request body: more than {MAX_BODY_BYTES} bytes once decompressed")
        except (zlib.error, EOFError, gzip.BadGzipFile) as error:
            raise BadRequest(f"request body: not valid gzip ({error})") from None
    try:
        data = json.loads(body)
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise BadRequest(f"request body: not valid JSON ({error.__class__.__name__}: {error})") from None
    if not isinstance(data, dict):
        raise BadRequest("request body: expected a JSON object")
    return data


def _parse(model, data):
    try:
        return model.model_validate(data)
    except ValidationError as error:
        raise BadRequest(_one_line(error)) from None


def create_app():
    """The ASGI application (Starlette)."""
    from starlette.applications import Starlette
    from starlette.concurrency import run_in_threadpool
    from starlette.responses import JSONResponse
    from starlette.routing import Route

    from swarmshape.shows import match_points, plan_transition

    async def version(request):
        major, minor, patch = (int(p) for p in API_VERSION.split("."))
        return JSONResponse({"version": API_VERSION, "major": major, "minor": minor, "patch": patch,
                             "server": "swarmshape"})

    async def limits(request):
        return JSONResponse({"features": ["match-points", "plan-transition"], "max_points": MAX_POINTS})

    async def match(request):
        body = _parse(MatchPointsRequest, await _json_body(request))
        try:
            result = await run_in_threadpool(match_points, body.source, body.target, body.radius)
        except ValueError as error:
            raise BadRequest(str(error)) from None
        return JSONResponse(result.to_wire())

    async def transition(request):
        body = _parse(PlanTransitionRequest, await _json_body(request))
        try:
            plan = await run_in_threadpool(
                lambda: plan_transition(body.source, body.target, max_velocity_xy=body.max_velocity_xy,
                                        max_velocity_z=body.max_velocity_z, max_acceleration=body.max_acceleration,
                                        max_velocity_z_up=body.max_velocity_z_up,
                                        matching_method=body.matching_method,
                                        transition_method=body.transition_method))
        except ValueError as error:
            raise BadRequest(str(error)) from None
        return JSONResponse(plan.to_wire())

    async def not_provided(request):
        path = request.path_params.get("path", "")
        return JSONResponse({"detail": f"{path or request.url.path}: not provided by swarmshape serve "
                                       "(it serves match-points and plan-transition)"}, status_code=400)

    async def bad_request(request, error):
        return JSONResponse({"detail": str(error)}, status_code=400)

    async def internal(request, error):  # never a traceback to the client
        return JSONResponse({"detail": f"internal error: {type(error).__name__}: {error}"}, status_code=500)

    routes = []
    for prefix in ("", "/api/v1"):
        routes += [Route(f"{prefix}/queries/version", version, methods=["GET"]),
                   Route(f"{prefix}/queries/limits", limits, methods=["GET"]),
                   Route(f"{prefix}/operations/match-points", match, methods=["POST"]),
                   Route(f"{prefix}/operations/plan-transition", transition, methods=["POST"])]
    routes.append(Route("/{path:path}", not_provided, methods=["GET", "POST", "PUT", "DELETE", "PATCH"]))
    return Starlette(routes=routes, exception_handlers={BadRequest: bad_request, Exception: internal})


def run_server(host: str = "127.0.0.1", port: int = 8000, log_level: str = "warning") -> None:
    """Serve until interrupted (loopback by default)."""
    import uvicorn

    from swarmshape.assignment import assign
    import numpy as np

    assign(np.zeros((2, 3)), np.eye(3)[:2])  # load the compiled solver before the first request
    uvicorn.run(create_app(), host=host, port=port, log_level=log_level)
