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
* ``POST operations/render`` ``{input: {format: "json", data: show}, output: {format, mode?,
  parameters?}}`` -> the ``.skyc`` (``application/octet-stream``) or zipped CSV
  (``application/zip``); ``multi-render`` (``outputs: [...]``) -> a ZIP of them
  (:func:`~swarmshape.serve.work.render`; the show is checked against its validation settings and
  the verdict rides along: header ``X-Swarmshape-Show-Check``, and inside the .skyc);
* ``POST operations/create-static-formation`` ``{version: 1, method: "svg", parameters}`` ->
  ``{version: 1, points, colors}`` (:func:`~swarmshape.shows.svg_points`);
* everything else: status 400 with a ``detail`` saying what swarmshape does not provide.

Routes answer both at the root and under ``/api/v1/`` (the public server's prefix). Every
malformed request gets status 400 and a one-line ``detail``: bodies are limited to
``MAX_BODY_BYTES`` (compressed and decompressed; a render's to ``MAX_RENDER_BYTES``, spooled to a
temporary file as it arrives and read by the worker as a stream, deleted once answered), point
sets to ``MAX_POINTS`` (counted before anything is validated), coordinates to
``COORDINATE_BOUND_M``; numbers must be JSON numbers and a point given twice in one set is
refused with both indices. Starlette is the framework (the
ASGI core FastAPI is built on, kept by Encode; routing and error handling without FastAPI's own 422
error format, which the plugin would not show) and uvicorn the server. The event loop only reads
bodies and answers queries: everything else (decompressing, parsing, computing:
:func:`~swarmshape.serve.work.handle`) runs in a :class:`~swarmshape.serve.pool.WorkerPool` of
processes when one is given (``swarmshape serve``), else in Starlette's thread pool.

**Keys and the log.** With ``keys`` (:class:`~swarmshape.serve.auth.ApiKeys`) every request must
carry a matching ``X-Skybrush-API-Key``, else status 403 and a one-line ``detail`` (the plugin shows
400, 403 and 500 details; ``base.py``). A busy pool answers 500 with a ``detail`` and
``Retry-After`` (never 413: the plugin shows that as the community server's licence limit; 503 and
429 would be shown without the detail). ``log`` gets one line per request: time, client address,
operation, points, status, seconds (never bodies or keys).

**Version.** The plugin refuses servers older than 2.31.3 (``MINIMUM_BACKEND_VERSION``,
``sbstudio/api/constants.py``) and gates one feature on the version: from 2.43.0 its layered
take-off calls ``operations/plan-takeoff`` (downwash minimised) instead of ``operations/decompose``
(``plan_takeoff_with_api`` in ``sbstudio/plugin/operators/takeoff.py``). We serve both, so we report
2.43.0, the lowest version with which the plugin uses every planning operation served here; render
(.skyc, CSV and validation plots as a PDF, ``plot``: :mod:`swarmshape.viz.show_plots`) and SVG
formations are served too, and ``queries/limits`` lists exactly the features and export formats served.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time

from swarmshape.serve.auth import KEY_HEADER
from swarmshape.serve.pool import Busy
from swarmshape.serve.requests import COORDINATE_BOUND_M, MAX_POINTS
from swarmshape.serve.work import (MAX_BODY_BYTES, MAX_RENDER_BYTES, OPERATIONS, RENDERS, BadRequest, Spooled,
                                   body_limit, handle, warm_up)

__all__ = ["create_app", "run_server", "MAX_POINTS", "MAX_BODY_BYTES", "MAX_RENDER_BYTES", "API_VERSION",
           "COORDINATE_BOUND_M", "FEATURES", "EXPORT_FORMATS", "BadRequest", "warm_up", "request_log_line"]

#: What queries/version reports: the plugin's version gate for plan-takeoff (see the module docstring).
API_VERSION = "2.43.0"
FEATURES = ("match-points", "plan-transition", "plan-takeoff", "decompose", "plan-landing", "plan-smart-rth",
            "render", "multi-render", "create-static-formation")
EXPORT_FORMATS = ("skyc", "csv", "plot")


def request_log_line(record: dict, as_json: bool) -> str:
    """One operations-log line of ``record`` (time, client, method, operation, points, status, seconds)."""
    if as_json:
        return json.dumps(record, separators=(",", ":"))
    return (f"{record['time']} {record['client']} {record['method']} {record['operation']} points={record['points']} "
            f"status={record['status']} {record['seconds']:.3f}s")


class _Guard:
    """ASGI middleware: the API key (403) and the operations log."""

    def __init__(self, app, keys, log, log_json):
        self.app, self.keys, self.log, self.log_json = app, keys, log, log_json

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        begin = time.perf_counter()
        status = [0]
        logged = [False]

        def write_log():
            # Once per request, before the answer's last body message goes out: a client that has the whole
            # answer can read its line (the line was written in a `finally` after the body; a test reading the
            # log as soon as the answer arrived found the previous request's line about half the time).
            if self.log is None or logged[0]:
                return
            logged[0] = True
            client = scope.get("client") or ("-", 0)
            record = {"time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime()) + "Z",
                      "client": f"{client[0]}:{client[1]}", "method": scope.get("method", "-"),
                      "operation": scope.get("path", "").removeprefix("/api/v1").lstrip("/") or "/",
                      "points": scope.get("state", {}).get("points", 0), "status": status[0] or 500,
                      "seconds": round(time.perf_counter() - begin, 4)}
            try:
                self.log.write(request_log_line(record, self.log_json) + "\n")
                self.log.flush()
            except (OSError, ValueError):
                pass

        async def sending(message):
            if message["type"] == "http.response.start":
                status[0] = message["status"]
            elif message["type"] == "http.response.body" and not message.get("more_body", False):
                write_log()
            await send(message)

        try:
            if self.keys is not None:
                given = None
                for name, value in scope.get("headers", ()):
                    if name == KEY_HEADER.lower().encode():
                        given = value.decode("latin-1")
                if not self.keys.accepts(given):
                    why = "missing" if given is None else "not accepted by this server"
                    body = json.dumps({"detail": f"API key {why}: set this server's key in Skybrush Studio's "
                                                 "preferences (API key), as its operator gave it to you"}).encode()
                    await sending({"type": "http.response.start", "status": 403,
                                   "headers": [(b"content-type", b"application/json"),
                                               (b"content-length", str(len(body)).encode())]})
                    await sending({"type": "http.response.body", "body": body})
                    return
            await self.app(scope, receive, sending)
        finally:
            write_log()  # an answer that never completed (the client left, the app raised) is logged here


def create_app(*, keys=None, pool=None, log=None, log_json: bool = False):
    """The ASGI application (Starlette).

    Parameters
    ----------
    keys : ApiKeys, optional
        Accepted API keys; None: no key needed.
    pool : WorkerPool, optional
        Where the operations run; None: Starlette's thread pool, in this process.
    log : text stream, optional
        The operations log (one line per request); None: no log.
    log_json : bool
        Log lines as JSON objects.
    """
    from starlette.applications import Starlette
    from starlette.concurrency import run_in_threadpool
    from starlette.requests import ClientDisconnect
    from starlette.responses import JSONResponse, Response
    from starlette.routing import Route

    async def version(request):
        major, minor, patch = (int(p) for p in API_VERSION.split("."))
        return JSONResponse({"version": API_VERSION, "major": major, "minor": minor, "patch": patch,
                             "server": "swarmshape"})

    async def limits(request):
        return JSONResponse({"num_drones": MAX_POINTS, "features": list(FEATURES),
                             "export_formats": list(EXPORT_FORMATS), "coordinate_bound": COORDINATE_BOUND_M,
                             "max_body_bytes": MAX_BODY_BYTES, "max_render_body_bytes": MAX_RENDER_BYTES,
                             "max_seconds": pool.max_seconds if pool is not None else None})

    async def _body(request, limit: int) -> bytes:
        chunks, size = [], 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > limit:
                raise BadRequest(f"request body: larger than {limit} bytes")
            chunks.append(chunk)
        return b"".join(chunks)

    async def _spool(request, limit: int) -> Spooled:
        """A render body written to a temporary file as it arrives (the worker reads it as a stream)."""
        descriptor, path = tempfile.mkstemp(prefix="swarmshape-render-", suffix=".body")
        size = 0
        try:
            with os.fdopen(descriptor, "wb") as spool:
                async for chunk in request.stream():
                    size += len(chunk)
                    if size > limit:
                        raise BadRequest(f"request body: larger than {limit} bytes")
                    spool.write(chunk)
        except BaseException:
            os.unlink(path)
            raise
        return Spooled(path)

    def _busy():
        return JSONResponse({"detail": f"swarmshape serve is busy: {pool.workers} requests are running "
                                       f"and {pool.queue_size} waiting; try again in a few seconds"},
                            status_code=500, headers={"Retry-After": "5"})

    def gone():  # the client left mid-upload: nobody reads this; the operations log has its one line
        return JSONResponse({"detail": "request body: the client disconnected before sending it whole"},
                            status_code=400)

    def operation(name):
        async def route(request):
            if pool is not None and pool.full:  # admission before any body is read or spooled
                return _busy()
            try:
                raw = await (_body if name not in RENDERS else _spool)(request, body_limit(name))
            except ClientDisconnect:
                return gone()
            if name not in RENDERS:
                return await _answer(request, raw)
            try:
                return await _answer(request, raw)
            finally:
                os.unlink(raw.path)

        async def _answer(request, raw):
            encoding = request.headers.get("content-encoding", "")
            if pool is None:
                answer = await run_in_threadpool(handle, name, raw, encoding)
            else:
                try:
                    answer = await pool.submit(name, raw, encoding)
                except Busy:
                    return _busy()
            request.scope.setdefault("state", {})["points"] = answer.points
            return Response(answer.body, status_code=answer.status, media_type=answer.media_type,
                            headers=answer.headers)
        return route

    async def not_provided(request):
        path = request.path_params.get("path", "") or request.url.path.lstrip("/")
        return JSONResponse({"detail": f"{path}: not provided by swarmshape serve (it serves "
                                       f"{', '.join(FEATURES)})"}, status_code=400)

    async def bad_request(request, error):
        return JSONResponse({"detail": str(error)}, status_code=400)

    async def internal(request, error):  # never a traceback to the client
        return JSONResponse({"detail": f"internal error: {type(error).__name__}: {error}"}, status_code=500)

    routes = []
    for prefix in ("", "/api/v1"):
        routes += [Route(f"{prefix}/queries/version", version, methods=["GET"]),
                   Route(f"{prefix}/queries/limits", limits, methods=["GET"])]
        routes += [Route(f"{prefix}/operations/{name}", operation(name), methods=["POST"]) for name in OPERATIONS]
    routes.append(Route("/{path:path}", not_provided, methods=["GET", "POST", "PUT", "DELETE", "PATCH"]))
    app = Starlette(routes=routes, exception_handlers={BadRequest: bad_request, Exception: internal})
    return _Guard(app, keys, log, log_json) if keys is not None or log is not None else app


def run_server(host: str = "127.0.0.1", port: int = 8000, log_level: str = "warning", *, keys=None,
               workers: int | None = None, queue: int | None = None, max_seconds: float = 600.0,
               memory_mb: int | None = None, log_json: bool = False, on_ready=None,
               threads_per_worker: int | None = None) -> None:
    """Serve until interrupted (loopback by default): ``workers`` processes (default: the cores),
    ``queue`` waiting requests (default: twice the workers), ``max_seconds`` per request,
    ``memory_mb`` per worker, ``threads_per_worker`` compiled-kernel threads in each (default:
    the cores shared out, at least 1); the operations log on stderr. SIGHUP re-reads the key file."""
    import os
    import signal

    import uvicorn

    from swarmshape.serve.pool import WorkerPool

    workers = workers or os.cpu_count() or 1
    pool = WorkerPool(workers, 2 * workers if queue is None else queue, max_seconds, memory_mb,
                      threads_per_worker).start()
    if keys is not None and hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, lambda *_: print(keys.reload(), file=sys.stderr, flush=True))
    if on_ready is not None:
        on_ready(pool)
    try:
        uvicorn.run(create_app(keys=keys, pool=pool, log=sys.stderr, log_json=log_json), host=host, port=port,
                    log_level=log_level)
    finally:
        pool.close()
