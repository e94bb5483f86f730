"""The work of one ``operations/…`` request, from its raw body to its answer: what a worker process runs.

:func:`handle` takes the body as it came off the wire (gzip or not) and returns an :class:`Answer`
(status, media type, body bytes, headers, points): decompressing, JSON parsing, validating and
computing all happen here, so a server that runs :func:`handle` in worker processes does none of it
in its event loop. :func:`worker_main` is a worker process's loop (``swarmshape.serve.pool``).

Operations and their request shapes: :mod:`swarmshape.serve.requests` (plan-*, match-points),
:func:`render` (``render``, ``multi-render``), :func:`static_formation` (``create-static-formation``).
"""

from __future__ import annotations

import gzip
import io
import json
import os
import zlib
from typing import NamedTuple

from pydantic import ValidationError

from swarmshape.serve.requests import (DecomposeRequest, MatchPointsRequest, PlanLandingRequest,
                                       PlanSmartRTHRequest, PlanTakeoffRequest, PlanTransitionRequest,
                                       StaticFormationRequest, check_sizes, one_line)

__all__ = ["Answer", "BadRequest", "Spooled", "handle", "worker_main", "warm_up", "MAX_BODY_BYTES", "MAX_RENDER_BYTES",
           "OPERATIONS", "RENDERS", "body_limit", "json_answer"]

#: Largest body of a planning request, compressed and decompressed.
MAX_BODY_BYTES = 64 * 1024 * 1024
#: Largest body of a render request (a whole show), compressed and decompressed: 25,000 drones for
#: 10 minutes at 4 samples per second as the plugin sends them (version 2, base64 float32, 1.28 GB)
#: fit. The server spools it to a file and the worker reads it as a stream (:func:`render_data`), so
#: neither holds its text: what the worker holds is the show's samples as sent (16 bytes each).
MAX_RENDER_BYTES = 2 * 1024 * 1024 * 1024
RENDERS = ("render", "multi-render")
#: Where the drones of a render request are: each is read (and its text dropped) as it arrives.
RENDER_DRONES = ("input", "data", "swarm", "drones")
OUTPUT_NAMES = {"skyc": "show.skyc", "csv": "show.zip", "plot": "show.pdf"}


class Answer(NamedTuple):
    """One response: ``status``, ``media_type``, ``body`` bytes, extra ``headers``, and the
    request's ``points`` (drones or points, for the operations log)."""

    status: int
    media_type: str
    body: bytes
    headers: dict
    points: int


class BadRequest(Exception):
    """Answered with status 400 and ``{"detail": message}``."""


class Spooled(NamedTuple):
    """A request body that the server wrote to the file at ``path`` (a render's), read as a stream."""

    path: str


def json_answer(data, status: int = 200, points: int = 0, headers=None) -> Answer:
    return Answer(status, "application/json", json.dumps(data, allow_nan=False).encode(), dict(headers or {}), points)


def body_limit(operation: str) -> int:
    return MAX_RENDER_BYTES if operation in RENDERS else MAX_BODY_BYTES


def _decode(raw: bytes, encoding: str, limit: int) -> dict:
    if encoding.lower() == "gzip":
        try:
            inflater = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)
            raw = inflater.decompress(raw, limit)
            if inflater.unconsumed_tail:
                raise BadRequest(f"request body: more than {limit} bytes once decompressed")
        except (zlib.error, EOFError, gzip.BadGzipFile) as error:
            raise BadRequest(f"request body: not valid gzip ({error})") from None
        if not inflater.eof:  # as the render operation: a stream cut short is not a request
            raise BadRequest("request body: not valid gzip (the stream ends before its end)")
        if inflater.unused_data:
            raise BadRequest(f"request body: not valid gzip ({len(inflater.unused_data)} bytes after the stream)")
    try:
        data = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise BadRequest(f"request body: not valid JSON ({error.__class__.__name__}: {error})") from None
    except RecursionError:
        raise BadRequest("request body: JSON nested too deep") from None
    if not isinstance(data, dict):
        raise BadRequest("request body: expected a JSON object")
    return data


class _Inflated:
    """``read(n)`` of a body, gunzipped if ``encoding`` says so (zlib on blocks of a MiB, so that it
    runs without the GIL), refused past ``limit`` bytes."""

    BLOCK = 1 << 20

    def __init__(self, source, encoding: str, limit: int):
        self.source, self.limit, self.total = source, limit, 0
        self.gzip = encoding.lower() == "gzip"
        self.inflater = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS) if self.gzip else None
        self.pending = b""

    def _inflate(self, size: int) -> bytes:
        while True:
            if not self.pending:
                self.pending = self.source.read(self.BLOCK)
                if not self.pending:
                    if not self.inflater.eof:
                        raise BadRequest("request body: not valid gzip (it ends before its end-of-stream marker)")
                    return b""
            if self.inflater.eof:  # another gzip member follows
                self.inflater = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)
            try:
                data = self.inflater.decompress(self.pending, size)
            except zlib.error as error:
                raise BadRequest(f"request body: not valid gzip ({error})") from None
            self.pending = self.inflater.unconsumed_tail or self.inflater.unused_data
            if data:
                return data

    def read(self, size: int) -> bytes:
        data = self._inflate(size) if self.gzip else self.source.read(size)
        self.total += len(data)
        if self.total > self.limit:
            raise BadRequest(f"request body: more than {self.limit} bytes once decompressed")
        return data


def render_data(raw, encoding: str = "", limit: int = MAX_RENDER_BYTES) -> dict:
    """A render request's JSON read as a stream from ``raw`` (bytes or :class:`Spooled`): as
    :func:`json.loads` reads it, but each drone of ``input.data.swarm.drones`` already read by
    :func:`~swarmshape.shows.drone_input` as it arrives (its text never held, a bad drone refused
    at once); the body is inflated on a thread while it is parsed (:class:`ReadAhead`)."""
    from swarmshape.io import JSONStreamError, ReadAhead, read_json_stream
    from swarmshape.shows import drone_input

    with open(raw.path, "rb") if isinstance(raw, Spooled) else io.BytesIO(raw) as source, \
            ReadAhead(_Inflated(source, encoding, limit)) as stream:
        try:
            data = read_json_stream(stream, RENDER_DRONES, drone_input)
        except JSONStreamError as error:
            raise BadRequest(f"request body: not valid JSON ({error})") from None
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


def _planner(model, plan):
    def run(data):
        body = _parse(model, data)
        count = max(len(getattr(body, name, None) or ()) for name in ("source", "target", "points"))
        return json_answer(plan(body).to_wire(), points=count)
    return run


def _operations():
    from swarmshape.shows import (decompose_points, match_points, plan_landing, plan_smart_rth, plan_takeoff,
                                  plan_transition)

    return {
        "match-points": _planner(MatchPointsRequest, lambda b: match_points(_points(b.source), _points(b.target),
                                                                            b.radius)),
        "plan-transition": _planner(PlanTransitionRequest, lambda b: plan_transition(
            _points(b.source), _points(b.target), max_velocity_xy=b.max_velocity_xy, max_velocity_z=b.max_velocity_z,
            max_acceleration=b.max_acceleration, max_velocity_z_up=b.max_velocity_z_up,
            matching_method=b.matching_method, transition_method=b.transition_method)),
        "plan-takeoff": _planner(PlanTakeoffRequest, lambda b: plan_takeoff(_points(b.points), b.min_distance)),
        "decompose": _planner(DecomposeRequest, lambda b: decompose_points(_points(b.points), b.min_distance,
                                                                           b.method)),
        "plan-landing": _planner(PlanLandingRequest, lambda b: plan_landing(
            _points(b.points), b.min_distance, b.velocity, b.target_altitude, b.spindown_time)),
        "plan-smart-rth": _planner(PlanSmartRTHRequest, lambda b: plan_smart_rth(
            _points(b.source), _points(b.target), max_velocity_xy_mps=b.max_velocity_xy,
            max_velocity_z_mps=b.max_velocity_z, max_acceleration_mps2=b.max_acceleration,
            min_distance_m=b.min_distance, rth_model=b.rth_model, matching=b.matching_method)),
        "render": lambda data: render(data, multi=False),
        "multi-render": lambda data: render(data, multi=True),
        "create-static-formation": static_formation,
    }


OPERATIONS = ("match-points", "plan-transition", "plan-takeoff", "decompose", "plan-landing", "plan-smart-rth",
              "render", "multi-render", "create-static-formation")
_TABLE = {}


def handle(operation: str, raw, encoding: str = "") -> Answer:
    """The answer to ``POST operations/<operation>`` with body ``raw`` (bytes, or for a render a
    :class:`Spooled` file; ``Content-Encoding`` ``encoding``).

    Malformed or refused input is status 400 with a one-line ``detail``; a computation that fails on
    valid input is status 500 with one line (never a traceback)."""
    if not _TABLE:
        _TABLE.update(_operations())
    try:
        limit = body_limit(operation)
        try:
            data = render_data(raw, encoding, limit) if operation in RENDERS else _decode(raw, encoding, limit)
            return _TABLE[operation](data)
        except ValueError as error:  # the library's one-line refusals (ShowFormatError is one)
            raise BadRequest(str(error).replace("\n", " ")) from None
    except BadRequest as error:
        return json_answer({"detail": str(error)}, 400)
    except MemoryError:
        return json_answer({"detail": f"operations/{operation}: needs more memory than this server's per-worker "
                                      f"bound ({os.environ.get('SWARMSHAPE_WORKER_MEMORY_MB', 'unbounded')} MB)"}, 500)
    except Exception as error:  # noqa: BLE001 — one line to the client, never a traceback
        return json_answer({"detail": f"internal error: {type(error).__name__}: {error}".replace("\n", " ")}, 500)


def _header_text(text: str) -> str:
    return text.replace("²", "^2").encode("ascii", "backslashreplace").decode("ascii")[:2000]


def _output(spec, where: str):
    if not isinstance(spec, dict):
        raise BadRequest(f"{where}: must be an object with a format")
    fmt = spec.get("format")
    if fmt not in OUTPUT_NAMES:
        raise BadRequest(f"{where}.format: {fmt!r} is not served (swarmshape serve renders 'skyc', 'csv' and 'plot')")
    parameters = spec.get("parameters") or {}
    if not isinstance(parameters, dict):
        raise BadRequest(f"{where}.parameters: must be an object")
    mode = spec.get("mode", "draft" if fmt == "csv" else "production")
    return fmt, mode, parameters


def render(data: dict, multi: bool) -> Answer:
    """``operations/render`` (``output``) and ``multi-render`` (``outputs``): the show of
    ``input.data`` as each output, checked against its ``settings.validation``
    (:func:`~swarmshape.shows.check_show`); the check's verdict is the ``X-Swarmshape-Show-Check``
    header (one line) and, in a .skyc, its full report (``swarmshape/show-check.json``). A show that
    breaks its limits is still rendered, as Skybrush renders it; it is never silent."""
    import io
    import zipfile

    from swarmshape.shows import check_show, parse_render_show, render_csv, render_skyc

    source = data.get("input")
    if not isinstance(source, dict):
        raise BadRequest("input: must be an object {format, data}")
    if source.get("format") != "json":
        raise BadRequest(f"input.format: {source.get('format')!r} is not served (only 'json': the show as Skybrush "
                         "Studio for Blender exports it)")
    if multi:
        outputs = data.get("outputs")
        if not isinstance(outputs, list) or not outputs:
            raise BadRequest("outputs: must be a non-empty list of {format, mode, parameters}")
        wanted = [_output(spec, f"outputs.{k}") for k, spec in enumerate(outputs)]
    else:
        wanted = [_output(data.get("output"), "output")]
    shows, files = {}, []
    check = None
    for fmt, mode, parameters in wanted:
        fit = "draft" if fmt == "csv" else mode
        deviation = parameters.get("max_deviation", 0.05)
        if type(deviation) not in (int, float):
            raise BadRequest(f"parameters.max_deviation: must be a number of metres, got {deviation!r}")
        key = (fit, float(deviation))
        if key not in shows:
            shows[key] = parse_render_show(source.get("data"), mode=fit, max_deviation_m=float(deviation))
        shown = shows[key]
        if check is None:
            check = check_show(shown.show)
        if fmt == "skyc":
            files.append((OUTPUT_NAMES[fmt], render_skyc(shown, check), "application/octet-stream"))
        elif fmt == "plot":
            from swarmshape.viz import validation_plots

            pdf = validation_plots(shown, check, parameters.get("plots", "stats,pos,vel,drift,nn"),
                                   parameters.get("fps", 4))
            files.append((OUTPUT_NAMES[fmt], pdf, "application/pdf"))
        else:
            files.append((OUTPUT_NAMES[fmt], render_csv(shown, parameters.get("fps", 4)), "application/zip"))
    verdict = check.lines(listed=3)
    summary = verdict[-1] + ("" if check.passed else "; " + "; ".join(v.describe(3) for v in check.violations))
    headers = {"X-Swarmshape-Show-Check": _header_text(summary)}
    drones = next(iter(shows.values())).show.n_drones
    if not multi:
        name, body, media = files[0]
        return Answer(200, media, body, headers, drones)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as archive:
        used = set()
        for k, (name, body, _) in enumerate(files):
            archive.writestr(name if name not in used else f"{k}-{name}", body)
            used.add(name)
    return Answer(200, "application/zip", buffer.getvalue(), headers, drones)


def static_formation(data: dict) -> Answer:
    """``operations/create-static-formation``: ``{version: 1, method: "svg", parameters: {version: 1,
    source, n, size, angle}}`` -> ``{version: 1, points, colors}``
    (:func:`~swarmshape.shows.svg_points`)."""
    from swarmshape.shows import svg_points

    body = _parse(StaticFormationRequest, data)
    p = body.parameters
    result = svg_points(p.source, p.n, size=p.size, angle_deg=p.angle)
    return json_answer({"version": 1, "points": result.points.tolist(), "colors": result.colors.tolist()},
                       points=p.n)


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


def worker_main(connection, memory_mb=None) -> None:
    """A worker process: bound its address space to ``memory_mb`` (if given), warm up, say
    ``"ready"``, then answer ``(operation, raw, encoding)`` jobs with :class:`Answer` tuples until
    the connection closes."""
    if memory_mb:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (int(memory_mb) << 20, int(memory_mb) << 20))
    warm_up()
    connection.send("ready")
    while True:
        try:
            job = connection.recv()
        except (EOFError, OSError):
            return
        connection.send(tuple(handle(*job)))
