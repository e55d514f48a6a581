"""The console's tests run offscreen: the platform is chosen before Qt is first imported."""

from __future__ import annotations

import os

os.environ["QT_QPA_PLATFORM"] = "offscreen"
