"""The simulator: :func:`simulate` turns a :class:`~swarmshape.model.Scenario` into a :class:`SimResult`.

Core package: no printing, no plotting; it writes only the HDF5 recording it is asked to stream to.

* :mod:`~swarmshape.sim.loop` — the loop over time, the only writer of the run state;
* :mod:`~swarmshape.sim.setup` — what a run fixes before its first step (plan, vehicle, formations);
* :mod:`~swarmshape.sim.stages` — the control step's stages, functions of small frozen records;
* :mod:`~swarmshape.sim.matching_policy` — when to re-match, warm starts, hysteresis;
* :mod:`~swarmshape.sim.control`, :mod:`~swarmshape.sim.dynamics`, :mod:`~swarmshape.sim.actuators`,
  :mod:`~swarmshape.sim.faults` — laws, point-mass integration, thrust to rotor speeds, faults;
* :mod:`~swarmshape.sim.recorder`, :mod:`~swarmshape.sim.results` — histories and the result.
"""

from swarmshape.sim.actuators import GRAVITY_MPS2, QuadrotorParams, actuator_commands, rotor_speeds, thrust_vector
from swarmshape.sim.control import BrakingGains, VehicleParams, braking_law, paper_law
from swarmshape.sim.dynamics import SwarmState, step, validate_state
from swarmshape.sim.loop import simulate
from swarmshape.sim.matching_policy import MatchingPolicy
from swarmshape.sim.recorder import (RECORD_CHOICES, STREAM_MIN_DRONES, MemoryRecorder, StreamRecorder,
                                     open_recording, streams_by_default)
from swarmshape.sim.results import SimResult, SimulationError
from swarmshape.sim.setup import plan_for, vehicle_notes

__all__ = ["simulate", "SimResult", "SimulationError", "plan_for", "GRAVITY_MPS2", "QuadrotorParams",
           "actuator_commands", "rotor_speeds", "thrust_vector", "BrakingGains", "VehicleParams", "braking_law",
           "paper_law", "SwarmState", "step", "validate_state", "MatchingPolicy", "RECORD_CHOICES",
           "STREAM_MIN_DRONES", "MemoryRecorder", "StreamRecorder", "open_recording", "streams_by_default",
           "vehicle_notes"]
