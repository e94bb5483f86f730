"""Pure functions of results: a run's metrics and summary, statistics over a sweep's runs."""

from swarmshape.analysis.metrics import (frame_blocks, median_slot_distance, phase_metrics, settle_time, slot_error,
                                         summarize, tracked_follower, worst_slot_distance)
from swarmshape.analysis.sweep_stats import cell_label, cell_statistics, cells, numeric_keys, param_keys, \
    wilson_interval

__all__ = ["frame_blocks", "median_slot_distance", "phase_metrics", "settle_time", "slot_error", "summarize",
           "tracked_follower", "worst_slot_distance", "cell_label", "cell_statistics", "cells", "numeric_keys",
           "param_keys", "wilson_interval"]
