#!/usr/bin/env bash
# Remake the GeoTIFF fixtures of tests/station/scene/test_geotiff.py from base.asc with
# GDAL's gdal_translate (Debian's gdal-bin; these were made with GDAL 3.6.2).
# base.asc is a 40 x 36 crop of matplotlib's Jacksboro DEM (3 arc-second cells), with
# quarter-metre fractions added (never .5, so rounding to integers is unambiguous) and
# three nodata cells (-9999); `./make.sh base` remakes it too (needs the project's venv).
set -euo pipefail
cd "$(dirname "$0")"

if [[ "${1:-}" == base ]]; then
    ../../../.venv/bin/python - <<'PY'
import numpy as np
from matplotlib import cbook

with np.load(cbook.get_sample_data("jacksboro_fault_dem.npz", asfileobj=False)) as d:
    z = d["elevation"][100:136, 120:160].astype(np.float64)
    dx, dy = float(d["dx"]), float(d["dy"])
    west, north = float(d["xmin"]) + 120 * dx, float(d["ymin"]) - 100 * dy
r, c = np.indices(z.shape)
z += np.array([0.0, 0.25, 0.75])[(r + 2 * c) % 3]
z[10, 12] = z[20, 30] = z[21, 30] = -9999.0
with open("base.asc", "w") as f:
    f.write(f"ncols {z.shape[1]}\nnrows {z.shape[0]}\n")
    f.write(f"xllcorner {west!r}\nyllcorner {north - z.shape[0] * dy!r}\n")
    f.write(f"cellsize {dx!r}\nNODATA_value -9999\n")
    for row in z:
        f.write(" ".join(f"{v:g}" for v in row) + "\n")
PY
fi

t() { gdal_translate -q -a_srs "$1" base.asc "$2" "${@:3}"; }
geo=EPSG:4326
# The same grid placed on UTM zone 17N with 30 m cells (a projected CRS in metres).
utm=(-a_ullr 745000 4070000 746200 4068920)

t $geo lzw_int16.tif -ot Int16 -co COMPRESS=LZW
t $geo deflate_pred2_int16.tif -ot Int16 -co COMPRESS=DEFLATE -co PREDICTOR=2
t $geo deflate_pred3_float32.tif -ot Float32 -co COMPRESS=DEFLATE -co PREDICTOR=3
t EPSG:32617 zstd_float32_utm.tif "${utm[@]}" -ot Float32 -co COMPRESS=ZSTD -co PREDICTOR=3
t EPSG:32617 tiled_lzw_float32_utm.tif "${utm[@]}" -ot Float32 -co TILED=YES \
    -co BLOCKXSIZE=16 -co BLOCKYSIZE=16 -co COMPRESS=LZW -co PREDICTOR=2
t $geo bigtiff_deflate_float64.tif -ot Float64 -co BIGTIFF=YES -co COMPRESS=DEFLATE \
    -co PREDICTOR=3
t $geo point_int16.tif -ot Int16 -mo AREA_OR_POINT=Point -co COMPRESS=LZW
t $geo cog_int16.tif -of COG -ot Int16 -co COMPRESS=DEFLATE -co PREDICTOR=YES \
    -co BLOCKSIZE=128 -co OVERVIEW_COUNT=2 -co OVERVIEWS=AUTO
