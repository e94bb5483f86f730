"""``swarmshape serve``: Skybrush Studio for Blender's planning server API over :mod:`swarmshape.shows`."""

from swarmshape.serve.app import (API_VERSION, EXPORT_FORMATS, FEATURES, MAX_BODY_BYTES, MAX_RENDER_BYTES, BadRequest,
                                  create_app, request_log_line, run_server, warm_up)
from swarmshape.serve.auth import KEY_HEADER, ApiKeys, KeyFileError, read_key_file
from swarmshape.serve.pool import Busy, WorkerPool
from swarmshape.serve.requests import (COORDINATE_BOUND_M, MAX_POINTS, DecomposeRequest, MatchPointsRequest,
                                       PlanLandingRequest, PlanSmartRTHRequest, PlanTakeoffRequest,
                                       PlanTransitionRequest, StaticFormationRequest)
from swarmshape.serve.work import Answer, handle

__all__ = ["API_VERSION", "EXPORT_FORMATS", "FEATURES", "MAX_BODY_BYTES", "MAX_RENDER_BYTES", "MAX_POINTS",
           "COORDINATE_BOUND_M", "BadRequest", "DecomposeRequest", "MatchPointsRequest", "PlanLandingRequest",
           "PlanSmartRTHRequest", "PlanTakeoffRequest", "PlanTransitionRequest", "StaticFormationRequest",
           "create_app", "request_log_line", "run_server", "warm_up", "KEY_HEADER", "ApiKeys", "KeyFileError",
           "read_key_file", "Busy", "WorkerPool", "Answer", "handle"]
