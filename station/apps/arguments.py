"""The command line's argument types: one rule per quantity, the same in every command.

A value outside its quantity's range is refused by argparse, before any file is read or
device started, as one line naming the option and the range (exit status 2)::

    station shade: error: argument --alt: '91': expected a sun elevation in -90..90 degrees

The rules chosen once for all commands: an azimuth is any finite number of degrees, taken
modulo 360; a longitude is in -180..360 degrees east (as :class:`station.aspect.Aspect`
takes it); a visibility is > 0 km and ``inf`` means a clear sky; an output file's format is
its extension, and an extension the command cannot write is refused (no PNG bytes under a
``.jpg`` name).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from protocol.profile import PROFILES

__all__ = [
    "StationParser",
    "StationHelpFormatter",
    "Number",
    "Integer",
    "Numbers",
    "PictureSize",
    "OutputFile",
    "ELEVATION",
    "AZIMUTH",
    "LATITUDE",
    "LONGITUDE",
    "Z_FACTOR",
    "MAX_Z_FACTOR",
    "CELL_SIZE",
    "VISIBILITY",
    "FIELD_OF_VIEW",
    "PITCH",
    "COLOUR",
    "POSITION",
    "EYE",
    "OBSERVER",
    "LOOK",
    "PHOTO_SUN",
    "PROFILE_NAMES",
    "profile_help",
    "MAX_PICTURE",
    "SCENE_SIZE",
    "IMAGE_FILE",
    "PNG_FILE",
    "JSON_FILE",
    "SCENE_FILE",
    "SHADE_FILE",
]


class StationHelpFormatter(argparse.HelpFormatter):
    """Help lines that state the default, unless the text already does or there is none."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            "default" in text
            or default in (None, False, argparse.SUPPRESS)
            or not action.option_strings
        ):
            return text
        shown = " ".join(str(v) for v in default) if isinstance(default, tuple) else "%(default)s"
        return f"{text} (default {shown})" if text else f"default {shown}"


class StationParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block), exit status 2.

    Its help states every default; an :class:`OutputFile` option brings ``--mkdir``, and
    an output file whose folder is missing is refused unless ``--mkdir`` is given (one
    rule for every command: nothing is created where the user did not ask).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", StationHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def add_argument(self, *args: Any, **kwargs: Any) -> argparse.Action:
        """As ``ArgumentParser.add_argument``; the first output file adds ``--mkdir``."""
        action = super().add_argument(*args, **kwargs)
        if isinstance(action.type, OutputFile) and "--mkdir" not in self._option_string_actions:
            super().add_argument(
                "--mkdir",
                action="store_true",
                help="create the output file's missing folders (else a missing folder is an error)",
            )
        return action

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        ns, rest = super().parse_known_args(args, namespace)
        if not getattr(ns, "mkdir", False):
            for action in self._actions:
                value = getattr(ns, action.dest, None)
                if isinstance(action.type, OutputFile) and isinstance(value, Path):
                    folder = value.parent
                    if not folder.is_dir():
                        why = "is not a folder" if folder.exists() else "does not exist"
                        self.error(
                            f"argument {'/'.join(action.option_strings)}: the folder "
                            f"'{folder}' {why} (create it, or pass --mkdir)"
                        )
        return ns, rest


def _num(v: float) -> str:
    return "inf" if math.isinf(v) else f"{v:g}"


@dataclass(frozen=True)
class Number:
    """An argparse type: a float in ``lo..hi`` (ends open when asked), finite unless
    ``allow_inf``; with ``wrap`` the value is taken modulo ``wrap`` instead of bounded."""

    rule: str  #: what the error says is expected, e.g. "a sun elevation in -90..90 degrees"
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    allow_inf: bool = False
    wrap: float | None = None

    def check(self, value: float) -> float:
        """``value`` if it obeys the rule (wrapped when ``wrap``), else ``ValueError``."""
        if math.isnan(value) or (math.isinf(value) and not self.allow_inf):
            raise ValueError(self.rule)
        if self.wrap is not None:
            return value % self.wrap
        below = value <= self.lo if self.lo_open else value < self.lo
        above = value >= self.hi if self.hi_open else value > self.hi
        if below or above:
            raise ValueError(self.rule)
        return value

    def __call__(self, text: str) -> float:
        try:
            return self.check(float(text))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {self.rule}") from None


@dataclass(frozen=True)
class Integer:
    """An argparse type: an integer in ``lo..hi``."""

    rule: str
    lo: int
    hi: int

    def __call__(self, text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = self.lo - 1
        if not self.lo <= value <= self.hi:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {self.rule}")
        return value


@dataclass(frozen=True)
class Numbers:
    """An argparse type: comma-separated numbers, each checked by its own :class:`Number`."""

    rule: str  #: e.g. "X,Y,Z: three finite numbers of metres within +-1e+07"
    parts: tuple[Number, ...]

    def __call__(self, text: str) -> tuple[float, ...]:
        fields = text.split(",")
        try:
            if len(fields) != len(self.parts):
                raise ValueError(self.rule)
            return tuple(p.check(float(f)) for p, f in zip(self.parts, fields, strict=True))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {self.rule}") from None


@dataclass(frozen=True)
class PictureSize:
    """An argparse type: ``WxH`` in pixels, each side 1..the maximum (checked before any
    picture is allocated)."""

    max_width: int
    max_height: int
    why: str  #: where the maximum comes from

    def __call__(self, text: str) -> tuple[int, int]:
        rule = f"WxH, e.g. 512x384, at most {self.max_width}x{self.max_height} ({self.why})"
        try:
            w, h = (int(v) for v in text.lower().split("x"))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {rule}") from None
        if not (1 <= w <= self.max_width and 1 <= h <= self.max_height):
            raise argparse.ArgumentTypeError(f"{text!r}: expected {rule}")
        return w, h


@dataclass(frozen=True)
class OutputFile:
    """An argparse type: a file to write, its format given by one of ``suffixes``."""

    suffixes: tuple[str, ...]
    what: str  #: e.g. "an image"

    def __call__(self, text: str) -> Path:
        path = Path(text)
        if path.suffix.lower() not in self.suffixes or not path.stem:
            names = " or ".join(self.suffixes)
            raise argparse.ArgumentTypeError(
                f"{text!r}: expected a {names} file ({self.what}; the format is the extension)"
            )
        return path


#: Steeper than this and Horn's slopes of an ordinary DEM (relief of km over m cells) leave
#: the float64 range of the shading long before; 1e6 is far beyond any useful exaggeration.
MAX_Z_FACTOR = 1e6
#: Largest coordinate of a camera or observer, metres (ten times the Earth's radius is plenty;
#: squares of it stay far inside float64).
_MAX_METRES = 1e8

ELEVATION = Number("a sun elevation in -90..90 degrees", -90.0, 90.0)
AZIMUTH = Number("a finite azimuth in degrees (taken modulo 360)", wrap=360.0)
LATITUDE = Number("a latitude in -90..90 degrees", -90.0, 90.0)
LONGITUDE = Number("a longitude in -180..360 degrees east", -180.0, 360.0)
Z_FACTOR = Number(f"a z factor > 0 and at most {MAX_Z_FACTOR:g}", 0.0, MAX_Z_FACTOR, lo_open=True)
CELL_SIZE = Number("a cell size in 1e-06..1e+07 m", 1e-6, 1e7)
VISIBILITY = Number(
    "a visibility > 0 km (inf = clear)", 0.0, math.inf, lo_open=True, allow_inf=True
)
FIELD_OF_VIEW = Number("a field of view in (0, 179) degrees", 0.0, 179.0, True, True)
PITCH = Number("a pitch in (-90, 90) degrees", -90.0, 90.0, True, True)
COLOUR = Number("an albedo in 0..1", 0.0, 1.0)
POSITION = Number(f"a position within +-{_MAX_METRES:g} m", -_MAX_METRES, _MAX_METRES)

_XYZ = f"X,Y,Z: three finite numbers of metres within +-{_MAX_METRES:g}"
EYE = Numbers(_XYZ, (POSITION, POSITION, POSITION))
OBSERVER = Numbers(_XYZ, (POSITION, POSITION, POSITION))
LOOK = Numbers("AZ,PITCH: a finite azimuth and a pitch in (-90, 90) degrees", (AZIMUTH, PITCH))
PHOTO_SUN = Numbers(
    "AZ,EL: a finite azimuth and an elevation in -90..90 degrees", (AZIMUTH, ELEVATION)
)

#: The device profiles a self-started device can take (``--profile``).
PROFILE_NAMES: tuple[str, ...] = tuple(PROFILES)
#: The largest picture any device profile shows: a scene bigger than this cannot be rendered.
MAX_PICTURE = (
    max(p.max_width for p in PROFILES.values()),
    max(p.max_height for p in PROFILES.values()),
)
SCENE_SIZE = PictureSize(*MAX_PICTURE, "the largest device frame")

IMAGE_FILE = OutputFile((".png", ".npy"), "an image: PNG, or a NumPy array")
PNG_FILE = OutputFile((".png",), "a PNG image")
JSON_FILE = OutputFile((".json",), "JSON")
SCENE_FILE = OutputFile((".scene",), "a scene bundle")
SHADE_FILE = OutputFile((".png", ".npy"), "PNG 0..255, or float64 .npy")


def profile_help(default: str | None = None) -> str:
    """The ``--profile`` help text, listing the names."""
    tail = f" (default {default})" if default else ""
    return f"profile of a device we start: {', '.join(PROFILE_NAMES)}{tail}"
