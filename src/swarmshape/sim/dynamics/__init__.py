"""Vehicle models over the whole swarm, struct-of-arrays: the paper's point mass with its thrust
cone (:mod:`~swarmshape.sim.dynamics.point_mass`) and the rigid-body quadrotor
(:mod:`~swarmshape.sim.dynamics.quadrotor`: parameters in :mod:`~.quadrotor_params`, geometric
attitude control and the priority mixer in :mod:`~.attitude_control`)."""

from swarmshape.sim.dynamics.attitude_control import (GeometricController, attitude_control, mix,
                                                      project_to_thrust_cone, rotation_matrices)
from swarmshape.sim.dynamics.point_mass import (Achieved, SwarmState, ThrustCone, achieved_acceleration, step,
                                                validate_state)
from swarmshape.sim.dynamics.quadrotor import (DEFAULT_INNER_STEP_S, Quadrotor, QuadrotorAchieved, QuadrotorState,
                                               integrate)
from swarmshape.sim.dynamics.quadrotor_params import RigidQuadrotorParams

__all__ = ["GeometricController", "attitude_control", "mix", "project_to_thrust_cone", "rotation_matrices",
           "Achieved", "SwarmState", "ThrustCone", "achieved_acceleration", "step", "validate_state",
           "DEFAULT_INNER_STEP_S", "Quadrotor", "QuadrotorAchieved", "QuadrotorState", "integrate",
           "RigidQuadrotorParams"]
