"""Vehicle models over the whole swarm: the paper's point mass (:mod:`~swarmshape.sim.dynamics.point_mass`)."""

from swarmshape.sim.dynamics.point_mass import SwarmState, step, validate_state

__all__ = ["SwarmState", "step", "validate_state"]
