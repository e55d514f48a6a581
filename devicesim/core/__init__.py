"""The display-processor emulation core: a pure library (no I/O, no clock).

``Device`` is the facade the endpoint drives, one method per command (SPEC section 1);
``engine="staged"`` evaluates stage by stage (the reference), ``engine="fast"`` through
composed tables and caches, with the same bytes.
"""

from .device import ENGINES, Device
from .fast import FastEngine
from .reference import ReferenceEngine
from .state import Alu, Config, DeviceState, Display, Routing, Selector

__all__ = [
    "Device",
    "ENGINES",
    "FastEngine",
    "ReferenceEngine",
    "DeviceState",
    "Config",
    "Selector",
    "Alu",
    "Routing",
    "Display",
]
