"""The display-processor emulation core: the shared model ``dpmodel``, re-exported.

The model moved to the top-level ``dpmodel`` package so that the station can run the same
model as its shadow of the device (see ``dpmodel``); the device's code keeps importing it
from here.
"""

from dpmodel import (
    ENGINES,
    Alu,
    Config,
    Device,
    DeviceState,
    Display,
    FastEngine,
    ReferenceEngine,
    Routing,
    Selector,
)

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
