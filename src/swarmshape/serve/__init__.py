"""``swarmshape serve``: Skybrush Studio for Blender's planning server API over :mod:`swarmshape.shows`."""

from swarmshape.serve.app import (API_VERSION, MAX_BODY_BYTES, MAX_POINTS, BadRequest, MatchPointsRequest,
                                  PlanTransitionRequest, create_app, run_server)

__all__ = ["API_VERSION", "MAX_BODY_BYTES", "MAX_POINTS", "BadRequest", "MatchPointsRequest", "PlanTransitionRequest",
           "create_app", "run_server"]
