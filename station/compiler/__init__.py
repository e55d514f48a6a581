"""The aspect compiler: scene + device profile + aspect -> device program (fixed point).

``compile_aspect(scene, profile, aspect, tone)`` plans the evaluations within the profile's
banks and processors (``plan``), fills their LUTs (``luts``, ``build``) over the scene's
reachable codes (``prepare``) and returns a ``DeviceProgram`` (``program``); the controller
(``station.controller.Station``) sends only its difference from the device's state
(``diff``).  ``metrics.error_stats`` measures a frame against the float64 reference.
The programs built on it (``station render``, ``station report``) are in ``station.apps``.
"""

from station.compiler.build import compile_aspect, frame_for
from station.compiler.metrics import ErrorStats, error_stats
from station.compiler.program import DeviceProgram
from station.errors import PlanError

__all__ = ["compile_aspect", "frame_for", "DeviceProgram", "PlanError", "ErrorStats", "error_stats"]
