"""``swarmshape serve``: the planning operations of Skybrush Studio's server API, locally, exact.

Skybrush Studio for Blender (the plugin) talks to its server with ``urllib``: GET for
``queries/…``, POST with a gzip-compressed JSON body for ``operations/…``; it accepts only
``application/json`` answers with status 200, and on status 400 shows the body's ``detail``
string to the user (any other status becomes "HTTP error N, a server-side issue"). This server
speaks that subset (the wire format is the plugin's public client, ``sbstudio/api/studio.py``,
``base.py`` and ``types.py`` in skybrush-io/studio-blender); each route parses a strict request
(:mod:`swarmshape.serve.requests`) and calls one library function of :mod:`swarmshape.shows`:

* ``GET queries/version`` -> ``{version: API_VERSION, ...}``; ``GET queries/limits`` ->
  ``{num_drones: MAX_POINTS, features}``;
* ``POST operations/match-points`` ``{version: 1, source, target, radius?}`` ->
  ``{version: 1, mapping, clearance}`` (:func:`~swarmshape.shows.match_points`);
* ``POST operations/plan-transition`` ``{version: 1, source, target, max_velocity_xy,
  max_velocity_z, max_velocity_z_up?, max_acceleration, transition_method, matching_method}`` ->
  ``{version: 1, start_times, durations, mapping, clearance}`` (:func:`~swarmshape.shows.plan_transition`);
* ``POST operations/plan-takeoff`` ``{version: 1, min_distance, points}`` -> ``{version: 1, groups}``
  (:func:`~swarmshape.shows.plan_takeoff`);
* ``POST operations/decompose`` ``{version: 1, method, min_distance, points}`` -> ``{version: 1, groups}``
  (:func:`~swarmshape.shows.decompose_points`);
* ``POST operations/plan-landing`` ``{version: 1, points, min_distance, velocity, target_altitude,
  spindown_time}`` -> ``{version: 1, start_times, durations}`` (:func:`~swarmshape.shows.plan_landing`);
* ``POST operations/plan-smart-rth`` ``{version: 1, source, target, max_velocity_xy, max_velocity_z,
  max_acceleration, min_distance, rth_model}`` -> ``{version: 1, start_times, durations,
  inner_points}`` (:func:`~swarmshape.shows.plan_smart_rth`);
* ``operations/render`` and ``multi-render`` (export), ``create-static-formation`` (SVG) and
  everything else: status 400 with a ``detail`` saying what swarmshape does not provide, and why.

Routes answer both at the root and under ``/api/v1/`` (the public server's prefix). Every
malformed request gets status 400 and a one-line ``detail``: bodies are limited to
``MAX_BODY_BYTES`` (compressed and decompressed), point sets to ``MAX_POINTS`` (counted before
anything is validated), coordinates to ``COORDINATE_BOUND_M``; numbers must be JSON numbers and
a point given twice in one set is refused with both indices. Starlette is the framework (the
ASGI core FastAPI is built on, kept by Encode; routing, thread pool and error handling without
FastAPI's own 422 error format, which the plugin would not show) and uvicorn the server. The
planning runs in Starlette's thread pool, so the event loop keeps answering.

**Version.** The plugin refuses servers older than 2.31.3 (``MINIMUM_BACKEND_VERSION``,
``sbstudio/api/constants.py``) and gates one feature on the version: from 2.43.0 its layered
take-off calls ``operations/plan-takeoff`` (downwash minimised) instead of ``operations/decompose``
(``plan_takeoff_with_api`` in ``sbstudio/plugin/operators/takeoff.py``). We serve both, so we report
2.43.0, the lowest version with which the plugin uses every planning operation served here. No
version says "no export": every server the plugin accepts renders, so ``render`` answers a 400
that names what is missing, and ``queries/limits`` lists exactly the features served.
"""

from __future__ import annotations

import gzip
import json
import zlib

from pydantic import ValidationError

from swarmshape.serve.requests import (COORDINATE_BOUND_M, MAX_POINTS, DecomposeRequest, MatchPointsRequest,
                                       PlanLandingRequest, PlanSmartRTHRequest, PlanTakeoffRequest,
                                       PlanTransitionRequest, check_sizes, one_line)

__all__ = ["create_app", "run_server", "MAX_POINTS", "MAX_BODY_BYTES", "API_VERSION", "COORDINATE_BOUND_M",
           "FEATURES", "BadRequest", "warm_up"]

MAX_BODY_BYTES = 64 * 1024 * 1024
#: What queries/version reports: the plugin's version gate for plan-takeoff (see the module docstring).
API_VERSION = "2.43.0"
FEATURES = ("match-points", "plan-transition", "plan-takeoff", "decompose", "plan-landing", "plan-smart-rth")
NOT_PROVIDED = {
    "render": "exporting (.skyc, CSV, plots) is not served yet",
    "multi-render": "exporting (.skyc, CSV, plots) is not served yet",
    "create-static-formation": "sampling SVG paths needs an SVG parser (such as svgpathtools), which swarmshape "
                               "does not depend on",
}


class BadRequest(Exception):
    """Answered with status 400 and ``{"detail": message}``."""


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
        check_sizes(data)
        return model.model_validate(data)
    except ValueError as error:  # pydantic's ValidationError is one
        raise BadRequest(one_line(error) if isinstance(error, ValidationError) else str(error)) from None


def _points(values):
    import numpy as np

    return np.asarray(values, dtype=np.float64).reshape(-1, 3)


def create_app():
    """The ASGI application (Starlette)."""
    from starlette.applications import Starlette
    from starlette.concurrency import run_in_threadpool
    from starlette.responses import JSONResponse
    from starlette.routing import Route

    from swarmshape.shows import (decompose_points, match_points, plan_landing, plan_smart_rth, plan_takeoff,
                                  plan_transition)

    async def version(request):
        major, minor, patch = (int(p) for p in API_VERSION.split("."))
        return JSONResponse({"version": API_VERSION, "major": major, "minor": minor, "patch": patch,
                             "server": "swarmshape"})

    async def limits(request):
        return JSONResponse({"num_drones": MAX_POINTS, "features": list(FEATURES),
                             "coordinate_bound": COORDINATE_BOUND_M})

    def operation(model, plan):
        """A route: parse ``model`` from the body, run ``plan(body)`` in the thread pool, answer its wire form."""
        async def route(request):
            body = _parse(model, await _json_body(request))
            try:
                result = await run_in_threadpool(plan, body)
            except ValueError as error:
                raise BadRequest(str(error)) from None
            return JSONResponse(result.to_wire())
        return route

    match = operation(MatchPointsRequest, lambda b: match_points(_points(b.source), _points(b.target), b.radius))
    transition = operation(PlanTransitionRequest, lambda b: plan_transition(
        _points(b.source), _points(b.target), max_velocity_xy=b.max_velocity_xy, max_velocity_z=b.max_velocity_z,
        max_acceleration=b.max_acceleration, max_velocity_z_up=b.max_velocity_z_up,
        matching_method=b.matching_method, transition_method=b.transition_method))
    takeoff = operation(PlanTakeoffRequest, lambda b: plan_takeoff(_points(b.points), b.min_distance))
    decompose = operation(DecomposeRequest, lambda b: decompose_points(_points(b.points), b.min_distance, b.method))
    landing = operation(PlanLandingRequest, lambda b: plan_landing(
        _points(b.points), b.min_distance, b.velocity, b.target_altitude, b.spindown_time))
    rth = operation(PlanSmartRTHRequest, lambda b: plan_smart_rth(
        _points(b.source), _points(b.target), max_velocity_xy_mps=b.max_velocity_xy,
        max_velocity_z_mps=b.max_velocity_z, max_acceleration_mps2=b.max_acceleration, min_distance_m=b.min_distance,
        rth_model=b.rth_model, matching=b.matching_method))

    async def not_provided(request):
        path = request.path_params.get("path", "") or request.url.path.lstrip("/")
        name = path.rstrip("/").rsplit("/", 1)[-1]
        why = f": {NOT_PROVIDED[name]}" if name in NOT_PROVIDED else ""
        return JSONResponse({"detail": f"{path}: not provided by swarmshape serve{why} (it serves "
                                       f"{', '.join(FEATURES)})"}, status_code=400)

    async def bad_request(request, error):
        return JSONResponse({"detail": str(error)}, status_code=400)

    async def internal(request, error):  # never a traceback to the client
        return JSONResponse({"detail": f"internal error: {type(error).__name__}: {error}"}, status_code=500)

    routes = []
    for prefix in ("", "/api/v1"):
        routes += [Route(f"{prefix}/queries/version", version, methods=["GET"]),
                   Route(f"{prefix}/queries/limits", limits, methods=["GET"]),
                   Route(f"{prefix}/operations/match-points", match, methods=["POST"]),
                   Route(f"{prefix}/operations/plan-transition", transition, methods=["POST"]),
                   Route(f"{prefix}/operations/plan-takeoff", takeoff, methods=["POST"]),
                   Route(f"{prefix}/operations/decompose", decompose, methods=["POST"]),
                   Route(f"{prefix}/operations/plan-landing", landing, methods=["POST"]),
                   Route(f"{prefix}/operations/plan-smart-rth", rth, methods=["POST"])]
    routes.append(Route("/{path:path}", not_provided, methods=["GET", "POST", "PUT", "DELETE", "PATCH"]))
    return Starlette(routes=routes, exception_handlers={BadRequest: bad_request, Exception: internal})


def warm_up() -> None:
    """Run every planner once on a few points, so that their compiled kernels are loaded (or built
    and cached, the first time) before the first request."""
    import numpy as np

    from swarmshape.shows import decompose_points, plan_landing, plan_smart_rth, plan_takeoff, plan_transition

    grid = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [2.0, 2.0, 0.0]])
    sky = grid * 3.0 + [0.0, 0.0, 20.0]
    plan_transition(grid, sky, max_velocity_xy=5.0, max_velocity_z=2.0, max_acceleration=3.0)
    plan_takeoff(grid, 3.0)
    decompose_points(grid, 3.0, "balanced")
    plan_landing(sky, 3.0, 1.0)
    plan_smart_rth(sky, grid * 2.0 + [0.0, 0.0, 5.0], max_velocity_xy_mps=4.0, max_velocity_z_mps=2.0,
                   max_acceleration_mps2=3.0, min_distance_m=3.0)


def run_server(host: str = "127.0.0.1", port: int = 8000, log_level: str = "warning") -> None:
    """Serve until interrupted (loopback by default), the planners warmed up first."""
    import uvicorn

    warm_up()
    uvicorn.run(create_app(), host=host, port=port, log_level=log_level)
