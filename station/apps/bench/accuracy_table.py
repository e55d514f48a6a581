"""The printed report of ``station bench accuracy``: one table per kind of figure (error,
wire, timing, shadows), the skips it checked and the picks (``accuracy.run`` makes the
report, ``accuracy_plot`` draws it)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from station.apps.bench.accuracy import LOW_SUN, row_name
from station.apps.bench.harness import blas_note, table
from station.controller import BAUD_RATES

__all__ = ["format_table"]


def _g(row: dict[str, Any], *path: str) -> Any:
    value: Any = row
    for key in path:
        if not isinstance(value, dict):
            return None
        value = value.get(key)
    return value


#: The first columns of a row's table, and their cells (:func:`_head`).
HEAD = ("case", "coding", "method", "profile")


def _head(r: dict[str, Any]) -> list[Any]:
    """A row's case, coding, method as planned (``auto`` resolved) and profile:size."""
    return [r["case"], r["coding"], r["plan"]["method"], f"{r['profile']}:{r['size']}"]


def _pct(value: float | None) -> str | None:
    return None if value is None else f"{100 * value:.1f}%"


def format_table(report: dict[str, Any]) -> str:
    """The report as readable tables (the structure ``--json`` writes)."""
    rows = report["rows"]
    ok = [r for r in rows if r.get("ok")]
    parts = [
        table(
            [
                *HEAD,
                "rmse",
                "p99",
                "max",
                ">1DN",
                "sun ms",
                "p99",
                "haze ms",
                "p99",
                "sun fr",
                "haze fr",
                "load ms",
                "load fr",
            ],
            [
                [
                    *_head(r),
                    _g(r, "error", "rmse"),
                    _g(r, "error", "p99"),
                    _g(r, "error", "max"),
                    _pct(_g(r, "error", "share_gt1")),
                    _g(r, "update_ms", "sun"),
                    _g(r, "update_p99_ms", "sun"),
                    _g(r, "update_ms", "haze"),
                    _g(r, "update_p99_ms", "haze"),
                    _g(r, "update_frames", "sun"),
                    _g(r, "update_frames", "haze"),
                    r["load_ms"],
                    _g(r, "update_frames", "load"),
                ]
                for r in ok
            ],
            title="error (DN, against float64) and time per update (ms median, p99: fast "
            "timing; fr: video frames, faithful timing)",
            align="lllllrrrrrrrrrrrrr"[:16],
        ),
        table(
            [
                *HEAD,
                "sun B",
                "luts",
                "banks",
                "passes",
                "haze B",
                "luts",
                "passes",
                "sun s@9600",
                "@115200",
                "@1M",
                "load B",
                "night B",
            ],
            [
                [
                    *_head(r),
                    _g(r, "update_bytes", "sun"),
                    _g(r, "update_wire", "sun", "luts"),
                    _g(r, "update_wire", "sun", "banks"),
                    _g(r, "update_wire", "sun", "passes"),
                    _g(r, "update_bytes", "haze"),
                    _g(r, "update_wire", "haze", "luts"),
                    _g(r, "update_wire", "haze", "passes"),
                    *(_g(r, "update_wire", "sun", "line_s", str(b)) for b in BAUD_RATES),
                    r["load_bytes"],
                    r["night"]["move_bytes"],
                ]
                for r in ok
            ],
            title="wire per update (median bytes both ways, LUT slices, banks, passes; seconds "
            "of a sun move on a serial line; load: the first full load; night: a sun move "
            "below the fade zone)",
            align="llll" + "r" * 12,
        ),
    ]
    lit = [r for r in ok if r.get("shadows") or r.get("skylight")]
    if lit:
        parts.append(_shadow_table(lit, report))
    failed = [r for r in rows if not r.get("ok")]
    if failed:
        parts.append("  not built:")
        parts += [f"    {row_name(r)}: {_clip(r['note'], 150)}" for r in failed]
    frames = report.get("device_frame") or {}
    if frames:
        parts.append(
            table(
                ["device frame", "fast (LIVE) ms", "cascade ms", "pass ms", "np.copyto ms"],
                [
                    [
                        f"{n}^2",
                        f.get("fast_ms"),
                        f.get("cascade_ms"),
                        f.get("pass_ms"),
                        f.get("copy_ms"),
                    ]
                    for n, f in frames.items()
                ],
                title="device frame time (python -m devicesim.bench_frame)",
            )
        )
    parts.append(
        table(
            ["baseline", "case", "ms", "p99 ms", "rmse", "p99", "max", ">1DN", "against"],
            [
                [
                    b["name"],
                    b["case"],
                    b["ms"],
                    b["p99_ms"],
                    b["error"]["rmse"],
                    b["error"]["p99"],
                    b["error"]["max"],
                    _pct(b["error"]["share_gt1"]),
                    b["against"],
                ]
                for b in report["baselines"]
            ],
            title="software baselines on the same scene and aspects (one whole frame each)",
            align="ll" + "r" * 6 + "l",
        )
    )
    parts.append(
        table(
            [
                "case",
                "coding",
                "method",
                "update",
                "incr B",
                "naive B",
                "x bytes",
                "incr ms",
                "naive ms",
                "x time",
                "passes",
                "naive passes",
            ],
            [
                [
                    n["case"],
                    n["coding"],
                    n["method"],
                    n["update"],
                    n["incremental_bytes"],
                    n["naive_bytes"],
                    n["bytes_ratio"] if n["incremental_bytes"] else "all (incr. 0 B)",
                    n["incremental_ms"],
                    n["naive_ms"],
                    n["ms_ratio"],
                    n["incremental_passes"],
                    n["naive_passes"],
                ]
                for n in report["naive"]
            ],
            title="incremental update against naive (reset + every bank, LUT and pass), "
            + (
                f"{report['naive'][0]['profile']}:{report['naive'][0]['size']}"
                if report["naive"]
                else ""
            ),
            align="llll" + "r" * 8,
        )
    )
    parts.append(
        table(
            ["skip", "configurations", "ok", "missing in"],
            [
                [
                    k["check"],
                    k["configurations"],
                    k["ok"],
                    _clip(", ".join(k["failed"]), 90) if k["failed"] else "",
                ]
                for k in report["skips"]
            ],
            title="the planner's skips",
            align="lrll",
        )
    )
    parts.append("  Pareto front (update time, RMS error), fastest first:")
    for case, front in report["pareto"].items():
        parts.append(f"    {case}: " + "; ".join(front))
    parts.append("  pick: " + "; ".join(f"{k}: {v}" for k, v in report["recommendations"].items()))
    parts.append(f"  {len(rows)} configurations in {report['elapsed_s']:.0f} s")
    note = blas_note()
    if note is not None:
        parts.append(note)
    return "\n".join(parts)


def _shadow_table(rows: Sequence[dict[str, Any]], report: dict[str, Any]) -> str:
    """The shadow cases: error with and without the light, wrong-side share, the banks."""

    def ratio(r: dict[str, Any]) -> float | None:
        plain = _g(r, "error_plain", "rmse")
        return None if not plain else float(r["error"]["rmse"]) / float(plain)

    def share(r: dict[str, Any]) -> str | None:
        value = _g(r, "shadow", "wrong_side_share")
        return None if value is None else f"{100 * value:.2f}%"

    az, el = report.get("low_sun") or LOW_SUN
    return table(
        [
            *HEAD,
            "rmse",
            "p99",
            "max",
            "plain rmse",
            "x plain",
            "wrong side",
            "load banks",
            "in-sector B",
            "n",
            "new sector B",
            "banks",
            "n",
        ],
        [
            [
                *_head(r),
                _g(r, "error", "rmse"),
                _g(r, "error", "p99"),
                _g(r, "error", "max"),
                _g(r, "error_plain", "rmse"),
                ratio(r),
                share(r),
                r.get("load_banks"),
                _g(r, "sun_sectors", "within", "bytes"),
                _g(r, "sun_sectors", "within", "moves"),
                _g(r, "sun_sectors", "across", "bytes"),
                _g(r, "sun_sectors", "across", "banks"),
                _g(r, "sun_sectors", "across", "moves"),
            ]
            for r in rows
        ],
        title=f"cast shadows and sky light, sun from azimuth {az:g} elevation {el:g} (error "
        "DN against the float64 reference with the same light; plain: the same sun without "
        "them; wrong side: pixels whose shadow test differs from the exact one; sun moves "
        "within a sector and into a new one, median bytes, n moves)",
        align="llll" + "r" * 12,
    )


def _clip(text: str, n: int) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


# ------------------------------------------------------------------ command line
