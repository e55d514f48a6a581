"""The ``Device`` facade, re-exported from the shared model (``dpmodel.device``)."""

from dpmodel.device import ENGINES, Device, rgb_from_rgbx

__all__ = ["Device", "ENGINES", "rgb_from_rgbx"]
