"""The float64 reference renderer of equations (3)-(5): the ground truth for every error figure.

Per pixel and channel ``k`` (Hügli & Frei 1982):

- (3) ``I'_k = R_k * direct * max(0, S . N)``
- (4) ``I''_k = H_k + (I'_k - H_k) * exp(-Z_k D)`` with ``H_k = I_k00 * sky``
- output ``DN = tone.apply(I''_k)`` (unrounded float64).

Without haze (``atmosphere`` None or clear) only equation (3) is evaluated.

``shading=False`` is the paper's case 2 (visibility alone): equation (3) is replaced by
``I'_k = R_k`` (no sun term: neither ``direct`` nor ``S . N``), e.g. haze over an aerial
photograph that carries its own illumination; equation (4) and the sky are as above.

Sky pixels (``mask`` False: no terrain, or nodata) are rendered as terrain of zero albedo at
infinite depth, i.e. the limit of equation (4) as ``D -> inf``: ``H_k`` in every channel that
scatters (``Z_k > 0``), and 0 (black) in a clear atmosphere. This is what the device gives
when the sky is coded with zero albedo and the depth bank's "far" code, so the compiler can
reproduce it exactly; a clear sky is black as in the paper's pictures.
"""

from __future__ import annotations

from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike

from station.physics.atmosphere import Atmosphere
from station.physics.lighting import Lighting
from station.physics.tone import ToneCurve

__all__ = ["render_radiance", "render_reference", "SceneArrays"]


class SceneArrays(Protocol):
    """What the renderer reads of a scene (``station.scene.attributes.SceneAttributes`` has
    it; physics sits below the scene layer, so it names only the arrays)."""

    @property
    def normals(self) -> ArrayLike: ...
    @property
    def albedo(self) -> ArrayLike: ...
    @property
    def depth(self) -> ArrayLike: ...
    @property
    def mask(self) -> ArrayLike: ...


def render_radiance(attrs: SceneArrays, lighting: Lighting, atmosphere: Atmosphere | None,
                    albedo: Literal["photo", "constant"] = "photo",
                    constant_albedo: tuple[float, float, float] = (1.0, 1.0, 1.0),
                    shading: bool = True) -> np.ndarray:
    """Equations (3)-(5) in relative radiance, shape (H, W, 3) float64, before the tone curve.

    Parameters are those of :func:`render_reference`.
    """
    normals = np.asarray(attrs.normals, dtype=np.float64)
    mask = np.asarray(attrs.mask, dtype=bool)
    if normals.ndim != 3 or normals.shape[2] != 3 or mask.shape != normals.shape[:2]:
        raise ValueError(f"normals must be (H, W, 3) and mask (H, W); got {normals.shape}, "
                         f"{mask.shape}")
    shape = mask.shape

    if albedo == "photo":
        refl = np.asarray(attrs.albedo, dtype=np.float64)
        if refl.shape != shape + (3,):
            raise ValueError(f"albedo must be {shape + (3,)}, not {refl.shape}")
    elif albedo == "constant":
        const = np.asarray(constant_albedo, dtype=np.float64).reshape(3)
        refl = np.broadcast_to(const, shape + (3,))
    else:
        raise ValueError(f"albedo must be 'photo' or 'constant', not {albedo!r}")
    refl = np.clip(np.nan_to_num(refl, nan=0.0), 0.0, 1.0)

    if shading:
        # (3): Lambert shading. Off-terrain normals may be anything (NaN included): ignored.
        cos_i = np.where(mask, np.nan_to_num(normals @ lighting.sun, nan=0.0), 0.0)
        shade = lighting.direct * np.clip(cos_i, 0.0, 1.0)
        lit = refl * shade[..., None]
    else:  # case 2: the intensity is the albedo itself
        lit = np.array(refl, dtype=np.float64)
    lit[~mask] = 0.0

    if atmosphere is None or atmosphere.is_clear:
        return lit

    # (4): haze towards the (twilight-scaled) horizon radiance; sky at infinite depth.
    depth = np.asarray(attrs.depth, dtype=np.float64)
    if depth.shape != shape:
        raise ValueError(f"depth must be {shape}, not {depth.shape}")
    depth = np.where(mask, np.nan_to_num(depth, nan=np.inf), np.inf)
    trans = atmosphere.transmittance(depth)
    horizon = np.asarray(atmosphere.horizon, dtype=np.float64) * lighting.sky
    return horizon + (lit - horizon) * trans


def render_reference(attrs: SceneArrays, lighting: Lighting, atmosphere: Atmosphere | None,
                     tone: ToneCurve, albedo: Literal["photo", "constant"] = "photo",
                     constant_albedo: tuple[float, float, float] = (1.0, 1.0, 1.0),
                     shading: bool = True) -> np.ndarray:
    """Render the aspect in float64 DN on unquantised attributes (the device's ground truth).

    Parameters
    ----------
    attrs : SceneAttributes
        ``normals`` (H, W, 3) unit, ``albedo`` (H, W, 3) 0..1, ``depth`` (H, W) metres,
        ``mask`` (H, W) True on terrain.
    lighting : Lighting
        Sun direction and direct/sky scales.
    atmosphere : Atmosphere or None
        Haze of equation (4); None or clear = equation (3) only.
    tone : ToneCurve
        Radiance to DN (the same curve the device's output LUTs hold).
    albedo : {"photo", "constant"}
        Use ``attrs.albedo``, or ``constant_albedo`` everywhere (a scene without albedo bank).
    constant_albedo : tuple of 3 floats
        R, G, B albedo of the constant mode.
    shading : bool
        True: equation (3). False: case 2, ``I'_k = R_k`` (``lighting`` then matters only
        through ``sky``, the scale of the horizon radiance).

    Returns
    -------
    numpy.ndarray
        (H, W, 3) float64 DN in [0, 255], unrounded; finite for every input in range.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> flat = SimpleNamespace(normals=np.tile([0.0, 0.0, 1.0], (1, 1, 1)),
    ...                        albedo=np.full((1, 1, 3), 0.5), depth=np.zeros((1, 1)),
    ...                        mask=np.ones((1, 1), bool))
    >>> render_reference(flat, Lighting.from_sun(0.0, 90.0), None, ToneCurve())[0, 0].tolist()
    [127.5, 127.5, 127.5]
    """
    radiance = render_radiance(attrs, lighting, atmosphere, albedo, constant_albedo, shading)
    return tone.apply(radiance)
