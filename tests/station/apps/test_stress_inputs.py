"""Inputs the stress matrix found: each is handled or refused in the user's terms."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

from station.apps.cli import main
from station.apps.render import aspect_from_args, error_warnings
from station.aspect import Aspect
from station.physics.atmosphere import MAX_SCATTERING, Atmosphere


def _args(**kw: object) -> argparse.Namespace:
    base: dict[str, object] = dict(
        sun_az=None, sun_el=None, time=None, lat=None, lon=None, visibility=math.inf,
        albedo="constant", colour=(1.0, 1.0, 1.0), method="auto", monochrome=False,
        no_shading=False,
    )  # fmt: skip
    base.update(kw)
    return argparse.Namespace(**base)


def test_sun_angles_and_time_together_are_refused():
    with pytest.raises(ValueError, match="not both"):
        aspect_from_args(
            _args(sun_az=10.0, sun_el=30.0, time="2024-06-21T12:00", lat=45.0, lon=9.0)
        )


@pytest.mark.parametrize("km", [5e-324, 1e-320, 1e-12])
def test_a_vanishing_visibility_is_the_dense_fog_limit(km):
    atm = Atmosphere.from_visibility(km)
    assert all(math.isfinite(z) and 0 < z <= 1.3 * MAX_SCATTERING for z in atm.scattering)
    t = atm.transmittance(np.array([0.0, 1.0, 1e6]))
    assert t[0].tolist() == [1.0, 1.0, 1.0] and not t[1:].any()
    assert Aspect(sun_azimuth=0.0, sun_elevation=30.0, visibility_km=km).atmosphere() is not None


def test_render_warns_when_the_coding_bound_is_exceeded():
    shaded = Aspect(sun_azimuth=0.0, sun_elevation=30.0)
    assert error_warnings("paper44", shaded, 5.0) == []
    (line,) = error_warnings("paper44", shaded, 40.0)
    assert "40.00 DN rms exceeds the 8 DN rms" in line and "linear3" in line
    assert error_warnings("linear3", shaded.with_(shading=False), 40.0) == []


def test_scene_info_json_of_a_nan_nodata_grid(tmp_path, capsys):
    rows = ["ncols 5", "nrows 4", "xllcorner 0", "yllcorner 0", "cellsize 30", "NODATA_value nan"]
    rows += [" ".join("nan" if (r, c) == (1, 2) else str(100 + 3 * r + 2 * c) for c in range(5))
             for r in range(4)]  # fmt: skip
    (tmp_path / "g.asc").write_text("\n".join(rows) + "\n")
    scene = tmp_path / "g.scene"
    assert main(["scene", "build", "--dem", str(tmp_path / "g.asc"), "--out", str(scene)]) == 0
    capsys.readouterr()
    assert main(["scene", "info", str(scene), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)  # valid JSON: no NaN token
    assert "NaN" not in json.dumps(info)
