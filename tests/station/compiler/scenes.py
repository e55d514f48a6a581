"""Small synthetic scene bundles for the compiler tests (fast to build, every feature)."""

from __future__ import annotations

import numpy as np

from station.scene.attributes import SceneAttributes
from station.scene.bundle import SceneBundle
from station.scene.codings import AlbedoCoding, DepthCoding, fit_orientation
from station.scene.orientation import horn_normals


def terrain(h: int = 48, w: int = 64, seed: int = 1) -> np.ndarray:
    """Smooth random relief with a cliff, in metres (30 m cells)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w].astype(float)
    z = 300 * np.sin(x / 9.0) * np.cos(y / 7.0) + 200 * np.sin((x + 2 * y) / 13.0)
    z += rng.normal(0, 2, size=(h, w))
    z[:, w // 2 :] += 120.0  # a cliff
    return z


def make_scene(
    coding: str = "paper44",
    photo: bool = False,
    sky: bool = False,
    h: int = 48,
    w: int = 64,
    seed: int = 1,
) -> SceneBundle:
    """A bundle like build_scene's: orientation banks, depth, albedo banks if ``photo``.

    ``sky``: the top rows are sky (mask False, as in a perspective view).
    """
    z = terrain(h, w, seed)
    normals = horn_normals(z, 30.0, 30.0)
    mask = np.ones((h, w), dtype=bool)
    if sky:
        mask[: h // 5] = False
        normals[~mask] = (0.0, 0.0, 1.0)
    rng = np.random.default_rng(seed + 7)
    if photo:
        base = np.stack([0.15 + 0.5 * rng.random((h, w)) for _ in range(3)], axis=-1)
        base[h // 2 : h // 2 + 3, :] = 0.0  # a black road: albedo 0
        base[:4, -4:] = 1.0  # full albedo
        albedo = np.round(base * 255) / 255
    else:
        albedo = np.ones((h, w, 3))
    y, x = np.mgrid[0:h, 0:w].astype(float)
    depth = 2000.0 + 60.0 * y + 5.0 * x + (z - z.min())
    depth[~mask] = depth[mask].max()
    attrs = SceneAttributes(normals=normals, albedo=albedo, depth=depth, mask=mask)
    orient = fit_orientation(coding, normals, mask)
    banks = dict(orient.encode(normals))
    codings = dict(orient.bank_codings())
    if photo:
        for k, ch in enumerate("rgb"):
            ac = AlbedoCoding(ch)
            banks[f"albedo_{ch}"] = ac.encode(albedo[..., k])
            codings[f"albedo_{ch}"] = ac
    dc = DepthCoding.fit(depth, mask)
    banks["depth"] = dc.encode(depth, mask)
    codings["depth"] = dc
    return SceneBundle(
        attributes=attrs, banks=banks, codings=codings, meta={"orientation": coding, "view": "test"}
    )
