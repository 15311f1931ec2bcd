"""The closed loop: the mission state machine, the runner that flies it, the flight log and replay.

=============  ===============================================================================
``config``     :class:`MissionConfig` (every setting with its unit), :func:`max_cruise_speed`
``events``     what goes into the state machine and what comes out
``navigation`` dead reckoning from navdata, the velocity controller
``table``      :class:`State` and the transition table (rendered into docs/flying.md)
``states``     one handler per state: enter / on_event / on_tick / exit
``machine``    :class:`Mission`, the pure state machine (no I/O, time passed in)
``runner``     :class:`Runner`: Link + ARDrone + vision Analyzer around the machine, 25 Hz
``flightlog``  the flight folder's JSONL log
``pictures``   trigger frames, the trajectory picture
``replay``     :func:`replay`: the vision and the state machine again, offline, from a flight folder
=============  ===============================================================================
"""

from .config import MissionConfig, check_nano_config, max_cruise_speed
from .events import (Abort, CameraSighting, CommandResult, DecisionResult, DroneCommand, Finished, FrameResult,
                     LogEvent, NanoCommand, NanoMessage, NavSample, Operator, RequestFrame, Tick)
from .machine import Mission
from .table import State

__all__ = ["MissionConfig", "check_nano_config", "max_cruise_speed", "Mission", "State", "Abort",
           "CameraSighting", "CommandResult", "DecisionResult", "DroneCommand", "Finished", "FrameResult",
           "LogEvent", "NanoCommand", "NanoMessage", "NavSample", "Operator", "RequestFrame", "Tick"]
