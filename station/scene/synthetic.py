"""Synthetic fractal terrain of any size (spectral synthesis), for scaling and stress tests.

White Gaussian noise is filtered in the Fourier domain by ``|f| ** (-beta / 2)``, giving a
fractional-Brownian surface with power spectrum ``|f| ** -beta`` (beta = 2 H + 2; the
default 3.2 is close to measured real terrain). Deterministic for a seed.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from station.errors import SceneError
from station.scene.grid import MAX_CELLS, Dem, check_shape

__all__ = ["fractal_terrain", "synthetic_dem"]


def fractal_terrain(
    shape: tuple[int, int],
    *,
    seed: int = 0,
    beta: float = 3.2,
    relief: float = 1000.0,
    base: float = 200.0,
) -> np.ndarray:
    """Spectral fractal elevation (H, W) float64 in metres, spanning ``base .. base + relief``.

    Examples
    --------
    >>> z = fractal_terrain((64, 80), seed=1)
    >>> z.shape, float(z.min()), round(float(z.max()))
    ((64, 80), 200.0, 1200)
    """
    h, w = int(shape[0]), int(shape[1])
    if h < 2 or w < 2:
        raise ValueError(f"terrain must be at least 2x2, got {h}x{w}")
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((h, w)).astype(np.float32)
    spec = np.fft.rfft2(noise)
    fy = np.fft.fftfreq(h).astype(np.float32)[:, None]
    fx = np.fft.rfftfreq(w).astype(np.float32)[None, :]
    f2 = fx * fx + fy * fy
    f2[0, 0] = np.inf  # no mean component
    spec *= f2 ** np.float32(-beta / 4.0)  # amplitude |f|^(-beta/2)
    z = np.fft.irfft2(spec, s=(h, w)).astype(np.float64)
    z -= z.min()
    top = z.max()
    z *= relief / top if top > 0 else 0.0
    return z + base


_SPEC = re.compile(r"^synthetic:(\d+)x(\d+)(?::(\d+))?$")


def synthetic_dem(
    spec: str | tuple[int, int],
    *,
    seed: int = 0,
    cell: float = 30.0,
    relief: float = 1000.0,
    max_cells: int = MAX_CELLS,
) -> Dem:
    """A :class:`Dem` of fractal terrain: ``"synthetic:WxH[:SEED]"`` or a (H, W) shape.

    Cells are ``cell`` metres square (projected); no nodata.
    """
    if isinstance(spec, str):
        m = _SPEC.match(spec)
        if not m:
            raise SceneError(f"bad synthetic DEM spec {spec!r}; use synthetic:WxH[:SEED]")
        w, h = int(m.group(1)), int(m.group(2))
        seed = int(m.group(3)) if m.group(3) else seed
        source = spec
    else:
        h, w = int(spec[0]), int(spec[1])
        source = f"synthetic:{w}x{h}:{seed}"
    check_shape((h, w), max_cells, repr(source))
    z = fractal_terrain((h, w), seed=seed, relief=relief)
    meta: dict[str, Any] = {
        "source": source,
        "synthetic": {"seed": seed, "beta": 3.2, "relief": relief},
        "crs": "projected",
        "shape": [h, w],
        "nodata_cells": 0,
        "cell_m": [cell, cell],
    }
    return Dem(
        elevation=z, nodata=np.zeros((h, w), dtype=bool), cell_x=cell, cell_y=cell, meta=meta
    )
