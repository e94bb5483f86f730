"""The safety layer: the barrier filter and its proof, the monitor and its continuous separation check, CAPT transitions with their
proof, the reactive separation layer, and the pre-flight report's text.

Core package: no printing, no plotting, no files.
"""

from swarmshape.safety.authority import Authority
from swarmshape.safety.barrier import BarrierFilter, FilterStep
from swarmshape.safety.filter_log import FilterLog, StallWatch, describe as describe_filter
from swarmshape.safety.capt import (PARKING_SPACING, SafeTransition, leader_clearance, parking_offsets,
                                    plan_safe_transition)
from swarmshape.safety.monitor import MAX_INTERVAL_STEPS, PDIST_MAX_DRONES, SafetyLimits, SafetyMonitor
from swarmshape.safety.reactive import reactive_separation
from swarmshape.safety.report import format_safety
from swarmshape.safety.separation import excursion_bound, interval_closest

__all__ = ["Authority", "BarrierFilter", "FilterLog", "FilterStep", "StallWatch", "describe_filter", "PARKING_SPACING", "SafeTransition", "leader_clearance", "parking_offsets", "plan_safe_transition",
           "MAX_INTERVAL_STEPS", "PDIST_MAX_DRONES", "SafetyLimits", "SafetyMonitor", "reactive_separation", "format_safety", "excursion_bound",
           "interval_closest"]
