"""Seeing a run: matplotlib figures (:mod:`~swarmshape.viz.plotting`), videos
(:mod:`~swarmshape.viz.animation`), the offline three.js viewer (:mod:`~swarmshape.viz.viewer`) and
a show's validation plots (:mod:`~swarmshape.viz.show_plots`)."""

from swarmshape.viz.animation import AnimationError, animate
from swarmshape.viz.plotting import (plot_formation_error, plot_formations, plot_snapshots, plot_tracking_error,
                                     plot_trajectories, save_figure, save_figures)
from swarmshape.viz.show_plots import validation_plots
from swarmshape.viz.viewer import decode_track, encode_track, quantisation, swarm_radius, write_viewer

__all__ = ["AnimationError", "animate", "plot_formation_error", "plot_formations", "plot_snapshots",
           "plot_tracking_error", "plot_trajectories", "save_figure", "save_figures", "decode_track", "encode_track",
           "quantisation", "swarm_radius", "write_viewer", "validation_plots"]
