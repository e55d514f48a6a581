"""The picture of ``station bench accuracy``: time per update against RMS error, per case.

One panel per case: every configuration a point (colour: coding, shape: profile and frame
size, filled: cascade, hollow: multipass) with a short label, placed where it overlaps no
other label or point (with a leader line when it had to move away); the Pareto front as a
staircase; the software baselines as black markers. Time is on a log axis (it spans
decades); error too where it spans more than a factor of 4, else on a linear one (errors
near the 0.29 DN rounding floor differ by hundredths). A case with cast shadows or sky light
has its panel titled with its low sun and its wrong-side share, and each of its points a
hollow triangle below it, joined by a dotted line: the same configuration and sun without
them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from station.apps.bench.accuracy import NO_CODING, pareto, update_time

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.transforms import Bbox

__all__ = ["plot", "label"]

COLOURS = {
    "paper44": "#1f77b4",
    "palette": "#ff7f0e",
    "linear3": "#2ca02c",
    "pair88": "#d62728",
    NO_CODING: "#9467bd",
}
SHORT = {"paper44": "p44", "palette": "pal", "linear3": "lin3", "pair88": "p88", NO_CODING: "c2"}
TARGET_MARKERS = {"gmr270:512": ("o", "g"), "extended:512": ("s", "e"), "extended:1024": ("D", "E")}
BASELINE_MARKERS = {
    "float64 reference": ("*", "f64 ref"),
    "float32 NumPy": ("X", "f32 NumPy"),
    "matplotlib LightSource.shade": ("P", "mpl shade"),
}
FLOOR_DN = 0.29  #: the RMS error of rounding alone
_FONT = 7.0


def label(row: dict[str, Any]) -> str:
    """A configuration's label: coding, method and target in a few characters
    (``pal-c-E``: palette, cascade, extended at 1024^2)."""
    target = TARGET_MARKERS.get(f"{row['profile']}:{row['size']}", ("o", "?"))[1]
    return f"{SHORT.get(row['coding'], row['coding'])}-{row['method'][0]}-{target}"


def _overlap(a: Bbox, b: Bbox) -> float:
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return w * h if w > 0 and h > 0 else 0.0


def _place_labels(ax: Axes, points: Sequence[tuple[float, float, str]]) -> None:
    """Label each point where its text overlaps nothing placed so far (greedy)."""
    from matplotlib.transforms import Bbox

    to_px = ax.transData.transform
    frame = ax.get_window_extent()
    marks = []
    for x, y, _ in points:
        px, py = to_px((x, y))
        marks.append(Bbox.from_extents(px - 4, py - 4, px + 4, py + 4))
    placed: list[Bbox] = []
    dpi = ax.figure.dpi / 72.0
    for (x, y, text), mark in zip(points, marks, strict=True):
        probe = ax.annotate(text, (x, y), fontsize=_FONT)
        box = probe.get_window_extent()
        probe.remove()
        w, h = box.width, box.height
        px, py = to_px((x, y))
        best: tuple[float, float, float] | None = None
        for radius in (6.0, 14.0, 24.0, 36.0, 50.0):
            for ang in range(0, 360, 30):
                dx = radius * math.cos(math.radians(ang)) * dpi
                dy = radius * math.sin(math.radians(ang)) * dpi
                x0 = px + dx - (w if dx < 0 else 0.0)
                y0 = py + dy - h / 2
                cand = Bbox.from_extents(x0 - 2, y0 - 1, x0 + w + 2, y0 + h + 1)  # a margin
                cost = sum(_overlap(cand, b) for b in placed)
                cost += sum(_overlap(cand, m) for m in marks if m is not mark)
                if not frame.contains(cand.x0, cand.y0) or not frame.contains(cand.x1, cand.y1):
                    cost += w * h * 4
                cost += radius * 0.05  # prefer close, all else equal
                if best is None or cost < best[0]:
                    best = (cost, dx, dy)
            if best is not None and best[0] < radius * 0.05 + 1e-6:
                break
        assert best is not None
        _, dx, dy = best
        far = math.hypot(dx, dy) > 10.0 * dpi
        ax.annotate(
            text,
            (x, y),
            xytext=(dx / dpi, dy / dpi),
            textcoords="offset points",
            fontsize=_FONT,
            ha="right" if dx < 0 else "left",
            va="center",
            arrowprops=dict(arrowstyle="-", lw=0.4, color="0.5", shrinkA=0, shrinkB=3)
            if far
            else None,
        )
        x0 = px + dx - (w if dx < 0 else 0.0)
        placed.append(Bbox.from_extents(x0, py + dy - h / 2, x0 + w, py + dy + h / 2))


def _panel(
    ax: Axes, title: str, rows: Sequence[dict[str, Any]], baselines: Sequence[dict[str, Any]]
) -> list[tuple[float, float, str]]:
    """Draw one case's points, front and baselines; returns the points to label."""
    from matplotlib.ticker import FuncFormatter, LogLocator

    pts = [r for r in rows if r.get("ok") and r.get("error") and update_time(r)]
    labelled: list[tuple[float, float, str]] = []
    xs: list[float] = []
    ys: list[float] = []
    for r in pts:
        x, y = float(update_time(r) or 0.0), max(float(r["error"]["rmse"]), 0.05)
        marker = TARGET_MARKERS.get(f"{r['profile']}:{r['size']}", ("o", "?"))[0]
        colour = COLOURS.get(r["coding"], "0.3")
        filled = r["plan"]["method"] == "cascade"
        without = (r.get("error_plain") or {}).get("rmse")
        if without is not None:  # the same sun without shadows and sky light
            yp = max(float(without), 0.05)
            ax.plot([x, x], [y, yp], ls=":", lw=0.8, color=colour, zorder=2)
            ax.scatter([x], [yp], s=24, marker="v", facecolors="white", edgecolors=colour, zorder=3)
            ys.append(yp)
        ax.scatter(
            [x],
            [y],
            s=30,
            marker=marker,
            facecolors=colour if filled else "white",
            edgecolors=colour,
            linewidths=1.2,
            zorder=3,
        )
        labelled.append((x, y, label(r)))
        xs.append(x)
        ys.append(y)
    for b in baselines:
        marker, name = BASELINE_MARKERS.get(b["name"], ("^", b["name"]))
        x, y = float(b["ms"]), max(float(b["error"]["rmse"]), 0.05)
        ax.scatter([x], [y], s=70, marker=marker, color="black", zorder=4)
        labelled.append((x, y, name))
        xs.append(x)
        ys.append(y)
    front = pareto(pts)
    if front:
        fx = [float(update_time(r) or 0.0) for r in front]
        fy = [float(r["error"]["rmse"]) for r in front]
        ax.step(
            [*fx, max(xs) * 3],
            [*fy, fy[-1]],
            where="post",
            color="0.25",
            lw=1.0,
            ls="--",
            zorder=2,
        )
    ax.set_xscale("log")
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    ax.xaxis.set_major_formatter(plain)
    ax.xaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
    if xs:
        ax.set_xlim(min(xs) / 2.5, max(xs) * 2.5)
        lo, hi = min(ys), max(ys)
        if hi / lo > 4.0:  # errors over decades: log
            ax.set_yscale("log")
            ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.yaxis.set_major_formatter(plain)
            ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
            ax.set_ylim(lo / 1.5, hi * 1.6)
        else:  # a narrow band (near the rounding floor): linear, so the points spread out
            pad = 0.2 * (hi - lo) + 0.01
            ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(f"RMS error (DN{', log' if hi / lo > 4.0 else ''})", fontsize=8)
        if ax.get_ylim()[0] < FLOOR_DN < ax.get_ylim()[1]:
            ax.axhline(FLOOR_DN, color="0.6", lw=0.6, ls=":")
    ax.set_title(_light_title(title, pts), fontsize=9)
    ax.grid(True, which="major", lw=0.3, color="0.85")
    ax.tick_params(labelsize=7)
    return labelled


def _light_title(title: str, rows: Sequence[dict[str, Any]]) -> str:
    """A shadow case's title gains its sun and the range of its wrong-side shares."""
    lit = [r for r in rows if r.get("shadows") or r.get("skylight")]
    if not lit:
        return title
    az, el = lit[0].get("sun") or (0.0, 0.0)
    shares = [
        100 * float(r["shadow"]["wrong_side_share"]) for r in lit if r.get("shadow") is not None
    ]
    wrong = ""
    if shares:
        lo, hi = min(shares), max(shares)
        wrong = (
            f"; wrong side {lo:.2f} %" if hi - lo < 0.005 else f"; wrong side {lo:.2f}-{hi:.2f} %"
        )
    return f"{title}\nsun az {az:g} el {el:g}{wrong}; v: the same without them"


def _legend(ax: Axes, report: dict[str, Any]) -> None:
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], marker="o", ls="", color=c, label=f"{SHORT[k]}: {k}")
        for k, c in COLOURS.items()
        if k != NO_CODING
    ]
    handles.append(
        Line2D([], [], marker="o", ls="", color=COLOURS[NO_CODING], label="c2: no orientation")
    )
    handles += [
        Line2D([], [], marker=m, ls="", color="0.3", mfc="white", label=f"-{t}: {name}")
        for name, (m, t) in TARGET_MARKERS.items()
    ]
    handles += [
        Line2D([], [], marker="o", ls="", color="0.3", label="-c-: cascade (filled)"),
        Line2D([], [], marker="o", ls="", color="0.3", mfc="white", label="-m-: multipass"),
    ]
    handles += [
        Line2D([], [], marker=m, ls="", color="black", label=f"{n} (software)")
        for m, n in BASELINE_MARKERS.values()
    ]
    if any(r.get("error_plain") for r in report["rows"]):
        handles.append(
            Line2D(
                [],
                [],
                marker="v",
                ls=":",
                color="0.3",
                mfc="white",
                label="same sun without shadows and sky light",
            )
        )
    handles += [
        Line2D([], [], color="0.25", ls="--", label="Pareto front"),
        Line2D([], [], color="0.6", ls=":", label=f"rounding floor {FLOOR_DN} DN"),
    ]
    ax.legend(handles=handles, loc="upper left", fontsize=8, frameon=False)
    ax.axis("off")
    picks = report.get("recommendations") or {}
    text = "\n".join(f"{k.replace('_', ' ')}: {v}" for k, v in picks.items() if v)
    ax.text(0.0, 0.02, text, fontsize=7.5, transform=ax.transAxes, va="bottom")


def plot(report: dict[str, Any], path: Path) -> Path:
    """Draw ``report`` (``run``'s dict) as a PNG at ``path``; returns the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cases: list[tuple[str, str]] = []
    for r in report["rows"]:
        if (r["case"], r["case_label"]) not in cases:
            cases.append((r["case"], r["case_label"]))
    ncols = 4
    nrows = max(1, math.ceil((len(cases) + 1) / ncols))
    fig = Figure(figsize=(6.2 * ncols, 5.0 * nrows), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)  # attaches itself to fig: Agg draws the text extents and the PNG
    axes = fig.subplots(nrows, ncols, squeeze=False).reshape(-1)
    fig.suptitle(
        f"station bench accuracy: time per update against RMS error ({report['scene']}; "
        "x: median of the sun moves, case 2: of the haze changes, fast timing; "
        "y: RMS DN against float64)",
        fontsize=10,
    )
    points = []
    for ax, (key, title) in zip(axes, cases, strict=False):
        ax.set_xlabel("time per update (ms, log)", fontsize=8)
        rows = [r for r in report["rows"] if r["case"] == key]
        base = [b for b in report.get("baselines", []) if b["case"] == key]
        points.append(_panel(ax, title, rows, base))
    _legend(axes[len(cases)], report)
    for ax in axes[len(cases) + 1 :]:
        ax.axis("off")
    fig.draw_without_rendering()  # fix the layout, then place labels in display coordinates
    fig.set_layout_engine("none")
    for ax, labelled in zip(axes, points, strict=False):
        _place_labels(ax, labelled)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
