"""Show formats and show planning: Skybrush Studio's zipped CSV (:mod:`~swarmshape.shows.skybrush`),
Crazyswarm2's piecewise polynomials (:mod:`~swarmshape.shows.crazyflie`) and their export checked
against the Crazyflie (:mod:`~swarmshape.shows.crazyswarm2`), and transition planning between point
sets as show tools ask for it (:mod:`~swarmshape.shows.planning`)."""

from swarmshape.shows.crazyflie import CRAZYFLIE_MAX_PIECES, HEADER as CRAZYFLIE_HEADER, Poly7Fit, Poly7Table, \
    evaluate, fit_poly7, room_transform, run_bounding_box
from swarmshape.shows.crazyflie_check import CRAZYFLIE_LIMITS, CrazyflieLimits, FlightCheck, check_flights
from swarmshape.shows.crazyswarm2 import CrazyflieLimitError, Crazyswarm2Report, export_crazyswarm2
from swarmshape.shows.planning import (MATCHING_METHODS, TRANSITION_METHODS, MatchResult, TransitionPlan,
                                       match_points, plan_transition, transition_clearance)
from swarmshape.shows.takeoff import DECOMPOSE_METHODS, Decomposition, TakeoffPlan, decompose_points, plan_takeoff
from swarmshape.shows.landing import LandingPlan, plan_landing
from swarmshape.shows.return_home import RTH_MODELS, SmartRTHPlan, plan_smart_rth, timeline_clearance
from swarmshape.shows.point_pairs import check_distinct, close_pairs
from swarmshape.shows.skybrush import (SKYBRUSH_HEADER, SkybrushFormatError, export_skybrush, read_skybrush,
                                       skybrush_keyframe, write_points_csv)
from swarmshape.shows.keyframes import Show, ShowFormatError, make_show, show_from_frames
from swarmshape.shows.show_check import STUDIO_LIMITS, ShowCheck, ShowLimits, Violation, check_show, sampled_misses
from swarmshape.shows.show_files import load_show, show_from_run, show_keyframe
from swarmshape.shows.skyc import SkycReport, export_skyc, write_skyc
from swarmshape.shows.skyc_text import skyc_bytes
from swarmshape.shows.skyc_read import decode_light_program, read_skyc, show_from_spec
from swarmshape.shows.svg_points import MAX_SVG_POINTS, SvgPoints, svg_points
from swarmshape.shows.render import (CHECK_MEMBER, RENDER_MODES, DroneInput, RenderShow, drone_input, encode_lights,
                                     lights_at, parse_render_show, render_csv, render_skyc)

__all__ = ["CRAZYFLIE_MAX_PIECES", "CRAZYFLIE_HEADER", "Poly7Fit", "Poly7Table", "evaluate", "fit_poly7",
           "room_transform", "run_bounding_box", "CRAZYFLIE_LIMITS", "CrazyflieLimitError", "CrazyflieLimits",
           "Crazyswarm2Report", "FlightCheck", "check_flights", "export_crazyswarm2", "MATCHING_METHODS",
           "TRANSITION_METHODS", "MatchResult", "TransitionPlan", "match_points", "plan_transition",
           "transition_clearance", "SKYBRUSH_HEADER", "SkybrushFormatError", "export_skybrush", "read_skybrush",
           "skybrush_keyframe", "write_points_csv"]
__all__ += ["Show", "ShowFormatError", "make_show", "show_from_frames", "STUDIO_LIMITS", "ShowCheck", "ShowLimits",
            "Violation", "check_show", "sampled_misses", "load_show", "show_from_run", "show_keyframe", "SkycReport",
            "export_skyc", "write_skyc", "skyc_bytes", "decode_light_program", "read_skyc", "show_from_spec"]
__all__ += ["DECOMPOSE_METHODS", "Decomposition", "TakeoffPlan", "decompose_points", "plan_takeoff", "LandingPlan",
            "plan_landing", "RTH_MODELS", "SmartRTHPlan", "plan_smart_rth", "timeline_clearance", "check_distinct",
            "close_pairs"]
__all__ += ["CHECK_MEMBER", "RENDER_MODES", "DroneInput", "RenderShow", "drone_input", "encode_lights", "lights_at",
            "parse_render_show",
            "render_csv", "render_skyc"]
__all__ += ["MAX_SVG_POINTS", "SvgPoints", "svg_points"]
