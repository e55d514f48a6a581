"""Parse a session script (format: ``FORMAT.md`` beside this file) into typed steps.

The parser knows the syntax of every command and converts its arguments to Python values,
so a malformed script fails before anything is sent to the device, with the line number.
Each ``Step`` names the ``Session`` method that carries it out and the keyword arguments
to call it with; the runner only dispatches.
"""

from __future__ import annotations

import math
import re
import shlex
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from protocol.commands import AluOp, DisplayMode, ErrorCode, LutKind, Route, Source
from station.aspect import METHODS
from station.errors import ScriptError

__all__ = ["Step", "parse_script", "parse_line", "COMMANDS", "FRAME_CHANGING"]

_OPTION = re.compile(r"^([a-z][a-z0-9_]*)=(.*)$")
_BOUND = re.compile(r"^error-(rms|p99|max)<=(.+)$")
_SIZE = re.compile(r"^(\d+)x(\d+)$")


@dataclass(frozen=True)
class Step:
    """One script command, ready to dispatch: ``getattr(session, method)(**kwargs)``."""

    line: int  #: 1-based line number in the script
    command: str  #: the script's command word (``bank``, ``sun``, ...)
    method: str  #: the ``Session`` method that carries it out
    kwargs: dict[str, Any] = field(default_factory=dict)
    text: str = ""  #: the source line, without its comment


class _Args:
    """The tokens of one line: positionals and ``key=value`` options, consumed by a parser."""

    def __init__(self, command: str, tokens: list[str]) -> None:
        self.command = command
        self.positional: list[str] = []
        self.options: dict[str, str] = {}
        for token in tokens:
            match = _OPTION.match(token)
            if match:
                key, value = match.groups()
                if key in self.options:
                    raise ValueError(f"option {key}= given twice")
                self.options[key] = value
            else:
                self.positional.append(token)

    def pop(self, what: str) -> str:
        if not self.positional:
            raise ValueError(f"{self.command}: missing {what}")
        return self.positional.pop(0)

    def peek(self) -> str | None:
        return self.positional[0] if self.positional else None

    def option(self, key: str) -> str | None:
        return self.options.pop(key, None)

    def done(self) -> None:
        """Refuse anything left over: a typo must not be ignored silently."""
        if self.positional:
            raise ValueError(f"{self.command}: unexpected argument(s) {' '.join(self.positional)}")
        if self.options:
            raise ValueError(
                f"{self.command}: unknown option(s) {', '.join(k + '=' for k in self.options)}"
            )


# --------------------------------------------------------------------------- values


def parse_int(text: str, what: str, lo: int | None = None, hi: int | None = None) -> int:
    """A decimal or ``0x`` hexadecimal integer, optionally within ``lo..hi``."""
    try:
        value = int(text, 0)
    except ValueError:
        raise ValueError(f"{what} must be an integer, not {text!r}") from None
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ValueError(f"{what}={value} not in {lo}..{hi}")
    return value


def parse_float(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{what} must be a number, not {text!r}") from None
    if math.isnan(value):
        raise ValueError(f"{what} must be a number, not NaN")
    return value


def parse_crc(text: str) -> int:
    """A CRC-32 in hexadecimal, with or without ``0x``."""
    digits = text[2:] if text.lower().startswith("0x") else text
    if not re.fullmatch(r"[0-9a-fA-F]{1,8}", digits):
        raise ValueError(f"crc must be up to 8 hexadecimal digits, not {text!r}")
    return int(digits, 16)


def parse_values(text: str) -> tuple[int, ...]:
    """``1,2,3`` with ``N*V`` for N copies of V (``256*0`` is a zero table)."""
    values: list[int] = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            raise ValueError("values: empty item")
        if "*" in item:
            count, value = item.split("*", 1)
            values.extend([parse_int(value, "value")] * parse_int(count, "repeat count", 0))
        else:
            values.append(parse_int(item, "value"))
    if not values:
        raise ValueError("values: no values")
    return tuple(values)


def _choice(text: str, what: str, choices: dict[str, Any]) -> Any:
    try:
        return choices[text.lower()]
    except KeyError:
        raise ValueError(f"{what} must be one of {'|'.join(choices)}, not {text!r}") from None


def _error_code(text: str) -> ErrorCode:
    if text.isdigit():
        try:
            return ErrorCode(int(text))
        except ValueError:
            pass
    try:
        return ErrorCode[text.upper()]
    except KeyError:
        names = "|".join(c.name for c in ErrorCode)
        raise ValueError(
            f"error code must be one of {names} (or its number), not {text!r}"
        ) from None


def _visibility(text: str) -> float:
    if text.lower() in ("off", "inf", "none", "clear"):
        return math.inf
    value = parse_float(text, "visibility (km)")
    if value <= 0:
        raise ValueError(f"visibility must be > 0 km (or off), not {text}")
    return value


def _colour(text: str) -> tuple[float, float, float]:
    parts = [parse_float(p, "albedo") for p in text.split(",")]
    if len(parts) == 1:
        parts = parts * 3
    if len(parts) != 3 or not all(0.0 <= p <= 1.0 for p in parts):
        raise ValueError(f"albedo colour must be V or R,G,B in 0..1, not {text!r}")
    return (parts[0], parts[1], parts[2])


# --------------------------------------------------------------------------- commands

_Parsed = tuple[str, dict[str, Any]]


def _reset(a: _Args) -> _Parsed:
    size = a.peek()
    width = height = 0
    if size is not None:
        match = _SIZE.match(a.pop("size"))
        if not match:
            raise ValueError(f"reset: size must be WxH (e.g. 64x48), not {size!r}")
        width, height = int(match[1]), int(match[2])
    return "reset", {"width": width, "height": height}


def _bank(a: _Args) -> _Parsed:
    bank = parse_int(a.pop("bank number"), "bank", 0, 255)
    kwargs: dict[str, Any] = {"bank": bank}
    sources = 0
    if (path := a.option("file")) is not None:
        kwargs["file"] = path
        sources += 1
    if (fill := a.option("fill")) is not None:
        kwargs["fill"] = parse_int(fill, "fill", 0, 255)
        sources += 1
    if a.peek() == "ramp":
        a.pop("ramp")
        axis = a.option("axis") or "x"
        kwargs["ramp"] = _choice(axis, "axis", {"x": "x", "y": "y", "xy": "xy"})
        sources += 1
    if sources != 1:
        raise ValueError("bank: give exactly one of file=PATH, fill=V, ramp [axis=x|y|xy]")
    return "bank", kwargs


_LUT_FNS = ("identity", "zero", "ramp", "const")


def _lut(a: _Args) -> _Parsed:
    kind = _choice(
        a.pop("input|output"), "lut kind", {"input": LutKind.INPUT, "output": LutKind.OUTPUT}
    )
    processor = parse_int(a.pop("processor"), "processor", 0, 255)
    index = parse_int(a.pop("path or channel"), "index", 0, 255)
    kwargs: dict[str, Any] = {"kind": kind, "processor": processor, "index": index}
    if (offset := a.option("offset")) is not None:
        kwargs["offset"] = parse_int(offset, "offset", 0)
    sources = 0
    if (values := a.option("values")) is not None:
        kwargs["values"] = parse_values(values)
        sources += 1
    if (path := a.option("file")) is not None:
        kwargs["file"] = path
        sources += 1
    if (fn := a.option("fn")) is not None:
        sources += 1
        name, _, arg = fn.replace(":", "=", 1).partition("=")
        if name not in _LUT_FNS:
            raise ValueError(f"lut: fn must be one of identity|zero|ramp|const=V, not {fn!r}")
        if (name == "const") != bool(arg):
            raise ValueError("lut: fn=const needs a value (fn=const=V); the others take none")
        kwargs["fn"] = name
        if arg:
            kwargs["const"] = parse_int(arg, "const")
        if (entries := a.option("entries")) is not None:
            kwargs["entries"] = parse_int(entries, "entries", 1)
        if (scale := a.option("scale")) is not None:
            kwargs["scale"] = parse_float(scale, "scale")
        if (bias := a.option("bias")) is not None:
            kwargs["bias"] = parse_float(bias, "bias")
    if sources != 1:
        raise ValueError("lut: give exactly one of values=..., file=PATH, fn=NAME")
    return "lut", kwargs


def _selector(a: _Args) -> _Parsed:
    processor = parse_int(a.pop("processor"), "processor", 0, 255)
    path = parse_int(a.pop("path"), "path", 0, 255)
    source = _choice(
        a.pop("bank|previous|pair"),
        "selector source",
        {"bank": Source.BANK, "previous": Source.PREVIOUS, "pair": Source.BANK_PAIR},
    )
    index = parse_int(a.pop("bank or channel"), "index", 0, 255)
    index2 = parse_int(a.pop("low bank"), "low bank", 0, 255) if source == Source.BANK_PAIR else 0
    return "selector", {
        "processor": processor,
        "path": path,
        "source": source,
        "index": index,
        "index2": index2,
    }


def _alu(a: _Args) -> _Parsed:
    processor = parse_int(a.pop("processor"), "processor", 0, 255)
    op = _choice(a.pop("add|sub"), "alu op", {"add": AluOp.ADD, "sub": AluOp.SUB})
    shift = parse_int(a.option("shift") or "0", "shift", 0, 15)
    return "alu", {"processor": processor, "op": op, "shift": shift}


def _route(a: _Args) -> _Parsed:
    processor = parse_int(a.pop("processor"), "processor", 0, 255)
    route = _choice(
        a.pop("display|writeback"),
        "route",
        {"display": Route.DISPLAY, "writeback": Route.WRITEBACK},
    )
    kwargs: dict[str, Any] = {"processor": processor, "route": route}
    if route == Route.WRITEBACK:
        kwargs["channel"] = parse_int(a.pop("channel"), "channel", 0, 255)
        kwargs["bank"] = parse_int(a.pop("bank"), "bank", 0, 255)
    return "route", kwargs


def _display(a: _Args) -> _Parsed:
    mode = _choice(
        a.pop("live|banks"), "display mode", {"live": DisplayMode.LIVE, "banks": DisplayMode.BANKS}
    )
    if mode == DisplayMode.LIVE:
        return "display", {
            "mode": mode,
            "processor": parse_int(a.pop("processor"), "processor", 0, 255),
        }
    banks = tuple(parse_int(a.pop(f"bank {c}"), "bank", 0, 255) for c in "RGB")
    return "display", {"mode": mode, "banks": banks}


def _no_args(method: str) -> Callable[[_Args], _Parsed]:
    return lambda a: (method, {})


def _pass(a: _Args) -> _Parsed:
    return "trigger_pass", {"processor": parse_int(a.pop("processor"), "processor", 0, 255)}


def _readframe(a: _Args) -> _Parsed:
    path = a.option("file")
    if path is not None and not path.lower().endswith((".png", ".npy")):
        raise ValueError(f"readframe: file must end in .png or .npy, not {path!r}")
    return "read_frame", {"file": path}


def _expect(a: _Args) -> _Parsed:
    what = a.pop("frame|bank|error|error-rms<=X")
    if what == "frame":
        crc = a.option("crc")
        if crc is None:
            raise ValueError("expect frame: needs crc=HEX")
        return "expect_frame", {"crc": parse_crc(crc)}
    if what == "bank":
        bank = parse_int(a.pop("bank number"), "bank", 0, 255)
        crc = a.option("crc")
        if crc is None:
            raise ValueError("expect bank: needs crc=HEX")
        return "expect_bank", {"bank": bank, "crc": parse_crc(crc)}
    if what == "error":
        return "expect_refusal", {"code": _error_code(a.pop("error code"))}
    bounds: dict[str, float] = {}
    tokens = [what] + [a.pop("bound") for _ in range(len(a.positional))]
    for token in tokens:
        match = _BOUND.match(token)
        if not match:
            raise ValueError(
                f"expect: unknown expectation {token!r} (frame crc=, bank N crc=, "
                "error CODE, error-rms<=X, error-p99<=X, error-max<=X)"
            )
        key = {"rms": "rmse", "p99": "p99", "max": "max"}[match[1]]
        bounds[key] = parse_float(match[2], f"error-{match[1]} bound")
    return "expect_error_stats", bounds


def _scene(a: _Args) -> _Parsed:
    kwargs: dict[str, Any] = {"spec": a.pop("scene (a bundle path or sample:NAME)")}
    for key in ("coding", "view"):
        if (value := a.option(key)) is not None:
            kwargs[key] = value
    if (albedo := a.option("albedo")) is not None:
        kwargs["albedo"] = albedo if albedo in ("photo", "constant") else _colour(albedo)
    return "scene", kwargs


def _sun(a: _Args) -> _Parsed:
    az = parse_float(a.pop("azimuth (degrees)"), "azimuth")
    el = parse_float(a.pop("elevation (degrees)"), "elevation")
    if not -90.0 <= el <= 90.0:
        raise ValueError(f"sun: elevation {el} not in -90..90")
    return "sun", {"azimuth": az % 360.0, "elevation": el}


def _time(a: _Args) -> _Parsed:
    text = a.pop("time (ISO 8601)")
    try:
        when = datetime.fromisoformat(text)
    except ValueError:
        raise ValueError(f"time: not an ISO 8601 date and time: {text!r}") from None
    return "time", {"when": when}


def _place(a: _Args) -> _Parsed:
    lat = parse_float(a.pop("latitude"), "latitude")
    lon = parse_float(a.pop("longitude"), "longitude")
    if not (-90 <= lat <= 90 and -180 <= lon <= 360):
        raise ValueError(f"place: latitude {lat} / longitude {lon} out of range")
    return "place", {"lat": lat, "lon": lon}


def _haze(a: _Args) -> _Parsed:
    return "haze", {"visibility_km": _visibility(a.pop("visibility (km) or off"))}


def _method(a: _Args) -> _Parsed:
    return "method", {"name": _choice(a.pop("method"), "method", {m: m for m in METHODS})}


_SWITCH = {"on": True, "off": False}


def _shadows(a: _Args) -> _Parsed:
    return "shadows", {"on": _choice(a.pop("on|off"), "shadows", _SWITCH)}


def _skylight(a: _Args) -> _Parsed:
    return "skylight", {"on": _choice(a.pop("on|off"), "skylight", _SWITCH)}


def _albedo(a: _Args) -> _Parsed:
    value = a.pop("photo|constant|V|R,G,B")
    if value in ("photo", "constant"):
        return "albedo", {"source": value}
    return "albedo", {"source": "constant", "colour": _colour(value)}


def _snapshot(a: _Args) -> _Parsed:
    path = a.pop("file (.png or .npy)")
    if not path.lower().endswith((".png", ".npy")):
        raise ValueError(f"snapshot: file must end in .png or .npy, not {path!r}")
    return "snapshot", {"file": path}


def _echo(a: _Args) -> _Parsed:
    text = " ".join(a.positional + [f"{k}={v}" for k, v in a.options.items()])
    a.positional.clear()
    a.options.clear()
    return "echo", {"text": text}


#: Script command word -> parser of its arguments (returns the Session method and kwargs).
COMMANDS: dict[str, Callable[[_Args], _Parsed]] = {
    "reset": _reset,
    "bank": _bank,
    "lut": _lut,
    "selector": _selector,
    "alu": _alu,
    "route": _route,
    "display": _display,
    "commit": _no_args("commit"),
    "pass": _pass,
    "readframe": _readframe,
    "expect": _expect,
    "status": _no_args("status"),
    "scene": _scene,
    "sun": _sun,
    "time": _time,
    "place": _place,
    "haze": _haze,
    "method": _method,
    "shadows": _shadows,
    "skylight": _skylight,
    "albedo": _albedo,
    "apply": _no_args("apply"),
    "snapshot": _snapshot,
    "echo": _echo,
}

#: Session methods after which the displayed frame may have changed (recorded CRCs go there).
FRAME_CHANGING = frozenset({"commit", "trigger_pass", "apply"})


def parse_line(text: str, line: int = 1) -> Step | None:
    """One line of a script as a ``Step`` (``None`` for blank and comment lines)."""
    try:
        tokens = shlex.split(text, comments=True, posix=True)
    except ValueError as exc:
        raise ScriptError(f"cannot split the line: {exc}", line) from None
    if not tokens:
        return None
    word = tokens[0].lower()
    parse = COMMANDS.get(word)
    if parse is None:
        raise ScriptError(f"unknown command {tokens[0]!r} (known: {', '.join(COMMANDS)})", line)
    try:
        args = _Args(word, tokens[1:])
        method, kwargs = parse(args)
        args.done()
    except ValueError as exc:
        raise ScriptError(str(exc), line) from None
    return Step(
        line=line, command=word, method=method, kwargs=kwargs, text=text.split("#", 1)[0].strip()
    )


def iter_steps(text: str) -> Iterator[Step]:
    for number, line in enumerate(text.splitlines(), start=1):
        step = parse_line(line, number)
        if step is not None:
            yield step


def parse_script(text: str) -> list[Step]:
    """Every step of a script; the first malformed line raises ``ScriptError`` with its number.

    An ``expect error CODE`` must be followed by a command it can apply to.
    """
    steps = list(iter_steps(text))
    for step, following in zip(steps, steps[1:] + [None], strict=True):
        if step.method == "expect_refusal" and (
            following is None or following.method.startswith("expect") or following.method == "echo"
        ):
            raise ScriptError(
                "expect error must be followed by the command to be refused", step.line
            )
    return steps
