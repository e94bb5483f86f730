"""``swarmshape serve``: Skybrush Studio for Blender's planning server API over :mod:`swarmshape.shows`."""

from swarmshape.serve.app import (API_VERSION, FEATURES, MAX_BODY_BYTES, BadRequest, create_app, run_server,
                                  warm_up)
from swarmshape.serve.requests import (COORDINATE_BOUND_M, MAX_POINTS, DecomposeRequest, MatchPointsRequest,
                                       PlanLandingRequest, PlanSmartRTHRequest, PlanTakeoffRequest,
                                       PlanTransitionRequest)

__all__ = ["API_VERSION", "FEATURES", "MAX_BODY_BYTES", "MAX_POINTS", "COORDINATE_BOUND_M", "BadRequest",
           "DecomposeRequest", "MatchPointsRequest", "PlanLandingRequest", "PlanSmartRTHRequest",
           "PlanTakeoffRequest", "PlanTransitionRequest", "create_app", "run_server", "warm_up"]
