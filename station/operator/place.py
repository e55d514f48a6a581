"""Where a scene is on the Earth, from what its bundle records of the DEM's georeferencing.

The DEM reader (``station.scene.dem``) records, for a geographic grid (degrees), its central
latitude and, where the source gives it, the centre longitude, the bounds or the top-left
origin; a projected grid records no latitude this module can trust (no projection library
here), so it has no place and the caller keeps its default.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from station.scene.bundle import SceneBundle

__all__ = ["scene_place"]


def _number(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def _pair(value: object) -> tuple[float, float] | None:
    if not isinstance(value, (list, tuple)) or len(value) < 2:
        return None
    a, b = _number(value[0]), _number(value[1])
    return None if a is None or b is None else (a, b)


def _longitude(dem: Mapping[str, object]) -> float | None:
    lon = _number(dem.get("longitude"))
    if lon is not None:
        return lon
    bounds = dem.get("bounds")
    if isinstance(bounds, (list, tuple)) and len(bounds) == 4:
        west, east = _number(bounds[0]), _number(bounds[2])
        if west is not None and east is not None:
            return 0.5 * (west + east)
    origin, cell, shape = _pair(dem.get("origin")), _pair(dem.get("cell_deg")), dem.get("shape")
    if origin is not None and cell is not None and isinstance(shape, (list, tuple)):
        width = _number(shape[1]) if len(shape) >= 2 else None
        if width is not None:
            return origin[0] + 0.5 * cell[0] * width
    return None


def scene_place(scene: SceneBundle) -> tuple[float, float] | None:
    """``(lat, lon)`` of the scene's centre in degrees, or ``None`` when the bundle's DEM is
    not geographic or does not say where it is."""
    dem = scene.meta.get("dem")
    if not isinstance(dem, Mapping) or dem.get("crs") != "geographic":
        return None
    lat, lon = _number(dem.get("latitude")), _longitude(dem)
    if lat is None or lon is None or not -90.0 <= lat <= 90.0:
        return None
    lon = (lon + 180.0) % 360.0 - 180.0
    return (lat, lon)
