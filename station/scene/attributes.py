"""The unquantised per-pixel attributes of a view: the ground truth the banks approximate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SceneAttributes"]


@dataclass
class SceneAttributes:
    """Per picture pixel, float64 (CONTRACTS): what the reference renderer shades.

    ``normals`` (H, W, 3) unit world-frame normals (x east, y north, z up; (0, 0, 1) on sky);
    ``albedo`` (H, W, 3) in 0..1; ``depth`` (H, W) metres from the observer (finite
    everywhere; on sky the farthest terrain depth); ``mask`` (H, W) True on terrain, False
    on sky and nodata; ``elevation`` (H, W) metres of a plan view's cells, or None: kept only
    with horizon banks, for the exact shadow and sky-view reference (``station.scene.horizon``).
    """

    normals: np.ndarray
    albedo: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    elevation: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.normals = np.asarray(self.normals, dtype=np.float64)
        self.albedo = np.asarray(self.albedo, dtype=np.float64)
        self.depth = np.asarray(self.depth, dtype=np.float64)
        self.mask = np.asarray(self.mask, dtype=bool)
        if self.elevation is not None:
            self.elevation = np.asarray(self.elevation, dtype=np.float64)
            if self.elevation.shape != self.depth.shape:
                raise ValueError(f"elevation {self.elevation.shape} is not {self.depth.shape}")
        h, w = self.depth.shape if self.depth.ndim == 2 else (-1, -1)
        if (
            h < 1
            or self.normals.shape != (h, w, 3)
            or self.albedo.shape != (h, w, 3)
            or (self.mask.shape != (h, w))
        ):
            raise ValueError(
                "inconsistent attribute shapes: normals "
                f"{self.normals.shape}, albedo {self.albedo.shape}, depth {self.depth.shape}, "
                f"mask {self.mask.shape}"
            )

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the picture."""
        return (int(self.depth.shape[0]), int(self.depth.shape[1]))
