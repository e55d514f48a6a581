"""The DEM value every source produces, and the size limits every source obeys.

Kept apart from the readers (``station.scene.dem``) so that a source of terrain that is not
a file (``station.scene.synthetic``) can make a :class:`Dem` without importing them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from station.errors import SceneError

__all__ = ["MAX_CELLS", "MIN_SIDE", "Dem", "check_shape"]

#: Largest DEM accepted (cells). 8192^2 float64 is 512 MB before any attribute is derived.
MAX_CELLS = 8192 * 8192
#: Smallest side accepted: Horn's 3x3 operator needs a 3x3 neighbourhood.
MIN_SIDE = 3


@dataclass
class Dem:
    """A north-up elevation grid in metres with its cell size and provenance.

    ``elevation`` (H, W) float64, holes filled; ``nodata`` (H, W) bool, True where the source
    had no value; ``cell_x``/``cell_y`` the east-west and north-south spacing in metres;
    ``meta`` what was read (source, coordinate system, latitude, original cell size...);
    ``warnings`` one line per doubtful guess made in reading it (a nodata sentinel taken
    as such), for the program to print.
    """

    elevation: np.ndarray
    nodata: np.ndarray
    cell_x: float
    cell_y: float
    meta: dict[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.elevation.shape[0]), int(self.elevation.shape[1]))


def check_shape(shape: tuple[int, ...], max_cells: int, what: str) -> None:
    """Refuse a grid that is not 2-D, is smaller than 3x3 or has more than ``max_cells``.

    ``what`` names the source in the message (``DEM <what>: ...``).
    """
    if len(shape) != 2:
        raise SceneError(f"DEM {what}: expected a 2-D grid, got shape {tuple(shape)}")
    h, w = int(shape[0]), int(shape[1])
    if h < MIN_SIDE or w < MIN_SIDE:
        raise SceneError(f"DEM {what}: {h}x{w} is too small (at least {MIN_SIDE}x{MIN_SIDE})")
    if h * w > max_cells:
        raise SceneError(f"DEM {what}: {h}x{w} = {h * w} cells exceeds the limit of {max_cells}")
