"""The float64 reference renderer of equations (3)-(5): the ground truth for every error figure.

Per pixel and channel ``k`` (Hügli & Frei 1982):

- (3) ``I'_k = R_k * direct * max(0, S . N)``
- (4) ``I''_k = H_k + (I'_k - H_k) * exp(-Z_k D)`` with ``H_k = I_k00 * sky``
- output ``DN = tone.apply(I''_k)`` (unrounded float64).

Without haze (``atmosphere`` None or clear) only equation (3) is evaluated.

Cast shadows and sky light (``station.physics.shadows``): ``sun_visible`` (the share of the
sun's disc each pixel sees) multiplies the direct term, and with ``sky_view`` (the sky-view
factor) a share of the light comes from the sky:
``I'_k = R_k ((1 - s) direct max(0, S.N) v + s sky V)``, ``s = SKY_SHARE``.

``shading=False`` is the paper's case 2 (visibility alone): equation (3) is replaced by
``I'_k = R_k`` (no sun term: neither ``direct`` nor ``S . N``), e.g. haze over an aerial
photograph that carries its own illumination; equation (4) and the sky are as above.

Sky pixels (``mask`` False: no terrain, or nodata) are rendered as terrain of zero albedo at
infinite depth, i.e. the limit of equation (4) as ``D -> inf``: ``H_k`` in every channel that
scatters (``Z_k > 0``), and 0 (black) in a clear atmosphere. This is what the device gives
when the sky is coded with zero albedo and the depth bank's "far" code, so the compiler can
reproduce it exactly; a clear sky is black as in the paper's pictures.

Arrays first, options as keywords (as scikit-image's functions are): the renderer takes the
four attribute arrays, not a scene object, so physics needs nothing of the layers above it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from station.physics.atmosphere import Atmosphere
from station.physics.lighting import Lighting
from station.physics.shadows import light_weights
from station.physics.tone import ToneCurve

__all__ = ["render_radiance", "render_reference"]

_WHITE = (1.0, 1.0, 1.0)


def _albedo(
    albedo: ArrayLike | None,
    constant_albedo: tuple[float, float, float] | None,
    shape: tuple[int, ...],
) -> NDArray[np.float64]:
    """The (H, W, 3) albedo in 0..1 (NaN as 0): the array, or the constant everywhere."""
    if albedo is not None:
        if constant_albedo is not None:
            raise ValueError("give an albedo array or constant_albedo, not both")
        refl = np.asarray(albedo, dtype=np.float64)
        if refl.shape != shape + (3,):
            raise ValueError(f"albedo must be {shape + (3,)}, not {refl.shape}")
    else:
        const = np.asarray(
            _WHITE if constant_albedo is None else constant_albedo, dtype=np.float64
        ).reshape(3)
        refl = np.broadcast_to(const, shape + (3,))
    return np.clip(np.nan_to_num(refl, nan=0.0), 0.0, 1.0)


def render_radiance(
    normals: ArrayLike,
    albedo: ArrayLike | None,
    depth: ArrayLike,
    mask: ArrayLike,
    *,
    lighting: Lighting,
    atmosphere: Atmosphere | None = None,
    constant_albedo: tuple[float, float, float] | None = None,
    shading: bool = True,
    sun_visible: ArrayLike | None = None,
    sky_view: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Equations (3)-(5) in relative radiance, shape (H, W, 3) float64, before the tone curve.

    Parameters are those of :func:`render_reference` (without ``tone``).
    """
    n = np.asarray(normals, dtype=np.float64)
    terrain = np.asarray(mask, dtype=bool)
    if n.ndim != 3 or n.shape[2] != 3 or terrain.shape != n.shape[:2]:
        raise ValueError(
            f"normals must be (H, W, 3) and mask (H, W); got {n.shape}, {terrain.shape}"
        )
    shape = terrain.shape
    refl = _albedo(albedo, constant_albedo, shape)

    if shading:
        # (3): Lambert shading. Off-terrain normals may be anything (NaN included): ignored.
        cos_i = np.where(terrain, np.nan_to_num(n @ lighting.sun, nan=0.0), 0.0)
        shade = lighting.direct * np.clip(cos_i, 0.0, 1.0)
        if sun_visible is not None:  # cast shadows
            shade = shade * np.clip(np.asarray(sun_visible, dtype=np.float64), 0.0, 1.0)
        if sky_view is not None:  # sky light
            w_sun, w_sky = light_weights(True)
            sv = np.clip(np.nan_to_num(np.asarray(sky_view, dtype=np.float64)), 0.0, 1.0)
            shade = w_sun * shade + w_sky * lighting.sky * sv
        lit: NDArray[np.float64] = refl * shade[..., None]
    else:  # case 2: the intensity is the albedo itself
        lit = np.array(refl, dtype=np.float64)
    lit[~terrain] = 0.0

    if atmosphere is None or atmosphere.is_clear:
        return lit

    # (4): haze towards the (twilight-scaled) horizon radiance; sky at infinite depth.
    d = np.asarray(depth, dtype=np.float64)
    if d.shape != shape:
        raise ValueError(f"depth must be {shape}, not {d.shape}")
    d = np.where(terrain, np.nan_to_num(d, nan=np.inf), np.inf)
    trans = atmosphere.transmittance(d)
    horizon = np.asarray(atmosphere.horizon, dtype=np.float64) * lighting.sky
    hazy: NDArray[np.float64] = horizon + (lit - horizon) * trans
    return hazy


def render_reference(
    normals: ArrayLike,
    albedo: ArrayLike | None,
    depth: ArrayLike,
    mask: ArrayLike,
    *,
    lighting: Lighting,
    atmosphere: Atmosphere | None = None,
    tone: ToneCurve,
    constant_albedo: tuple[float, float, float] | None = None,
    shading: bool = True,
    sun_visible: ArrayLike | None = None,
    sky_view: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Render the aspect in float64 DN on unquantised attributes (the device's ground truth).

    Parameters
    ----------
    normals : (H, W, 3) array
        Unit world-frame normals; ignored off the terrain (may be NaN there).
    albedo : (H, W, 3) array or None
        R, G, B albedo in 0..1; None for a scene without albedo banks, whose terrain is
        ``constant_albedo`` everywhere.
    depth : (H, W) array
        Metres from the observer; read only when the atmosphere scatters.
    mask : (H, W) bool array
        True on terrain, False on sky and nodata.
    lighting : Lighting
        Sun direction and direct/sky scales.
    atmosphere : Atmosphere or None
        Haze of equation (4); None or clear = equation (3) only.
    tone : ToneCurve
        Radiance to DN (the same curve the device's output LUTs hold).
    constant_albedo : tuple of 3 floats, optional
        R, G, B albedo when ``albedo`` is None (default white); giving both is an error.
    shading : bool
        True: equation (3). False: case 2, ``I'_k = R_k`` (``lighting`` then matters only
        through ``sky``, the scale of the horizon radiance).
    sun_visible, sky_view : (H, W) arrays, optional
        Cast shadows (share of the sun's disc seen, 0..1) and sky light (sky-view factor);
        see the module docstring. Read only with ``shading``.

    Returns
    -------
    numpy.ndarray
        (H, W, 3) float64 DN in [0, 255], unrounded; finite for every input in range.

    Raises
    ------
    ValueError
        Shapes that do not agree, or both ``albedo`` and ``constant_albedo``.

    Examples
    --------
    >>> up = np.array([[[0.0, 0.0, 1.0]]])
    >>> out = render_reference(up, np.full((1, 1, 3), 0.5), np.zeros((1, 1)), np.ones((1, 1), bool),
    ...                        lighting=Lighting.from_sun(0.0, 90.0), tone=ToneCurve())
    >>> out[0, 0].tolist()
    [127.5, 127.5, 127.5]
    """
    radiance = render_radiance(
        normals,
        albedo,
        depth,
        mask,
        lighting=lighting,
        atmosphere=atmosphere,
        constant_albedo=constant_albedo,
        shading=shading,
        sun_visible=sun_visible,
        sky_view=sky_view,
    )
    return tone.apply(radiance)
