"""Write a ``Session`` operation as a script line: the inverse of the parser.

A session driven from Python (a program, the console) keeps a transcript in the script
format, so what was done interactively can be saved, read, and replayed by ``station run``
to bit-identical frames. ``parse_line(format_step(m, kw))`` gives back ``m`` and ``kw``.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Sequence
from datetime import datetime
from typing import Any

from protocol.commands import AluOp, DisplayMode, ErrorCode, LutKind, Route, Source

__all__ = ["format_step", "format_values"]


def _num(value: float) -> str:
    """A float as short as it reads back exactly (``repr``), integers without ``.0``."""
    value = float(value)
    return str(int(value)) if value.is_integer() and abs(value) < 1e15 else repr(value)


def format_values(values: Sequence[int]) -> str:
    """``1,2,3`` with runs as ``N*V`` (a 256-entry zero table is ``256*0``)."""
    items: list[str] = []
    i = 0
    values = [int(v) for v in values]
    while i < len(values):
        j = i
        while j + 1 < len(values) and values[j + 1] == values[i]:
            j += 1
        n = j - i + 1
        items.append(f"{n}*{values[i]}" if n > 2 else ",".join([str(values[i])] * n))
        i = j + 1
    return ",".join(items)


def _path(value: Any) -> str:
    return shlex.quote(str(value))


def _lut(kw: dict[str, Any]) -> str:
    kind = "input" if LutKind(kw["kind"]) == LutKind.INPUT else "output"
    parts = ["lut", kind, str(kw["processor"]), str(kw["index"])]
    if kw.get("offset"):
        parts.append(f"offset={kw['offset']}")
    if kw.get("values") is not None:
        parts.append(f"values={format_values(kw['values'])}")
    elif kw.get("file") is not None:
        parts.append(f"file={_path(kw['file'])}")
    else:
        fn = kw["fn"]
        parts.append(f"fn=const={kw.get('const', 0)}" if fn == "const" else f"fn={fn}")
        if kw.get("scale", 1.0) != 1.0:
            parts.append(f"scale={_num(kw['scale'])}")
        if kw.get("bias", 0.0) != 0.0:
            parts.append(f"bias={_num(kw['bias'])}")
        if kw.get("entries") is not None:
            parts.append(f"entries={kw['entries']}")
    return " ".join(parts)


def _selector(kw: dict[str, Any]) -> str:
    source = Source(kw["source"])
    head = f"selector {kw['processor']} {kw['path']}"
    if source == Source.BANK:
        return f"{head} bank {kw.get('index', 0)}"
    if source == Source.PREVIOUS:
        return f"{head} previous {kw.get('index', 0)}"
    return f"{head} pair {kw.get('index', 0)} {kw.get('index2', 0)}"


def _bank(kw: dict[str, Any]) -> str:
    if kw.get("file") is not None:
        return f"bank {kw['bank']} file={_path(kw['file'])}"
    if kw.get("fill") is not None:
        return f"bank {kw['bank']} fill={kw['fill']}"
    axis = kw.get("ramp") or "x"
    return f"bank {kw['bank']} ramp" + ("" if axis == "x" else f" axis={axis}")


def _expect_stats(kw: dict[str, Any]) -> str:
    words = {"rmse": "rms", "p99": "p99", "max": "max"}
    bounds = [f"error-{words[k]}<={_num(v)}" for k, v in kw.items() if v is not None]
    return "expect " + " ".join(bounds)


def _albedo_value(value: Any) -> str:
    if isinstance(value, str):
        return value
    return ",".join(_num(c) for c in value)


def _scene(kw: dict[str, Any]) -> str:
    parts = ["scene", _path(kw["spec"])]
    for key in ("coding", "view"):
        if kw.get(key) is not None:
            parts.append(f"{key}={kw[key]}")
    if kw.get("albedo") is not None:
        parts.append(f"albedo={_albedo_value(kw['albedo'])}")
    return " ".join(parts)


def _time(when: datetime) -> str:
    return when.isoformat()


def format_step(method: str, kw: dict[str, Any]) -> str:
    """The script line of ``Session.<method>(**kw)`` (keyword arguments as the parser makes)."""
    if method == "reset":
        w, h = kw.get("width", 0), kw.get("height", 0)
        return f"reset {w}x{h}" if w and h else "reset"
    if method == "bank":
        return _bank(kw)
    if method == "lut":
        return _lut(kw)
    if method == "selector":
        return _selector(kw)
    if method == "alu":
        op = "add" if AluOp(kw["op"]) == AluOp.ADD else "sub"
        shift = kw.get("shift", 0)
        return f"alu {kw['processor']} {op}" + (f" shift={shift}" if shift else "")
    if method == "route":
        if Route(kw["route"]) == Route.DISPLAY:
            return f"route {kw['processor']} display"
        return f"route {kw['processor']} writeback {kw.get('channel', 0)} {kw.get('bank', 0)}"
    if method == "display":
        if DisplayMode(kw["mode"]) == DisplayMode.LIVE:
            return f"display live {kw.get('processor', 0)}"
        return "display banks " + " ".join(str(b) for b in kw.get("banks", (0, 0, 0)))
    if method == "trigger_pass":
        return f"pass {kw['processor']}"
    if method == "read_frame":
        return "readframe" + (f" file={_path(kw['file'])}" if kw.get("file") else "")
    if method == "expect_frame":
        return f"expect frame crc=0x{kw['crc']:08x}"
    if method == "expect_bank":
        return f"expect bank {kw['bank']} crc=0x{kw['crc']:08x}"
    if method == "expect_refusal":
        return f"expect error {ErrorCode(kw['code']).name}"
    if method == "expect_error_stats":
        return _expect_stats(kw)
    if method == "scene":
        return _scene(kw)
    if method == "sun":
        return f"sun {_num(kw['azimuth'])} {_num(kw['elevation'])}"
    if method == "time":
        return f"time {_time(kw['when'])}"
    if method == "place":
        return f"place {_num(kw['lat'])} {_num(kw['lon'])}"
    if method == "haze":
        v = float(kw["visibility_km"])
        return "haze off" if math.isinf(v) else f"haze {_num(v)}"
    if method == "method":
        return f"method {kw['name']}"
    if method in ("shadows", "skylight"):
        return f"{method} {'on' if kw.get('on', True) else 'off'}"
    if method == "albedo":
        colour = kw.get("colour")
        return f"albedo {_albedo_value(colour) if colour is not None else kw['source']}"
    if method == "snapshot":
        return f"snapshot {_path(kw['file'])}"
    if method == "echo":
        text = str(kw.get("text", ""))
        return f"echo {shlex.quote(text)}" if text else "echo"
    if method in ("commit", "status", "apply"):
        return method
    raise ValueError(f"no script command for Session.{method}")
