"""The display processor's model (SPEC section 1), shared by the device and the host.

The emulated device (``devicesim``) runs this model behind its serial endpoint; the station
runs a second copy as its *shadow*: every state-changing command it sends is fed to the
shadow too, so it knows, bit for bit, the frame it programmed and can check it against the
CRC that STATUS reports instead of reading 786 KB back over the line.  One model for both
ends keeps one implementation of the semantics: a host-side evaluator written apart from the
device's could agree with the specification and still disagree with the device.  The package
is pure: it imports only ``protocol``, NumPy and the standard library, does no I/O and keeps
no clock (the fast engine's optional thread pool aside); ``devicesim`` and ``station`` may
both import it, never each other.

``Device`` is the facade, one method per command (and ``execute`` for a command object);
``engine="staged"`` evaluates stage by stage (the reference), ``engine="fast"`` through
composed tables and caches, with the same bytes.  Banks are allocated on their first write,
so a shadow holds only the banks its host loaded.
"""

from .device import ENGINES, Device, rgb_from_rgbx
from .errors import DeviceFault
from .fast import FastEngine
from .reference import ReferenceEngine
from .state import Alu, Banks, Config, DeviceState, Display, Routing, Selector

__all__ = [
    "Device",
    "DeviceFault",
    "ENGINES",
    "FastEngine",
    "ReferenceEngine",
    "DeviceState",
    "Banks",
    "Config",
    "Selector",
    "Alu",
    "Routing",
    "Display",
    "rgb_from_rgbx",
]
