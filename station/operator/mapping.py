"""The trackball's meaning: mouse packets and keys to aspect changes, as pure functions.

The operator of the paper rolled the sun around the sky and the haze in and out with a
trackball; this module is that mapping, with no threads and no I/O, so every button and
mode is tested on plain values. The state it works on, :class:`OperatorState`, is the
aspect plus what the mapping needs to remember: the mode, the buttons last held, and the
date, time and place the date-time mode moves.

What a packet does (counts are the trackball's ``dx``/``dy``, ``dy`` positive up):

===================  ==============================  ================================
held                  x                               y
===================  ==============================  ================================
nothing, SUN mode    sun azimuth (wraps at 360)      sun elevation, clamped -10..90
nothing, DATETIME    time of day (wraps at 24 h)     day of year (wraps at the year)
left (either mode)   time of day                     visibility, logarithmic
===================  ==============================  ================================

Pressing right toggles SUN / DATETIME mode (the paper's direct sun versus its diurnal and
seasonal changes); pressing middle (a Logitech or Mouse Systems trackball) toggles colour /
monochrome. Visibility runs from 0.05 km to :attr:`TrackballMapping.max_visibility_km`;
rolling past the top clears the haze (infinite visibility), rolling down from clear starts
at the top again.

The keyboard does the same (:data:`KEYS`): arrows move like the ball, ``page_up`` /
``page_down`` the haze, ``[`` / ``]`` the time of day, ``m`` the mode, ``c`` the colour.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Protocol

from station.aspect import Aspect
from station.errors import StationError

__all__ = [
    "Mode",
    "MouseLike",
    "OperatorState",
    "TrackballMapping",
    "UnknownKeyError",
    "KEYS",
    "MIN_VISIBILITY_KM",
    "MIN_ELEVATION",
    "MAX_ELEVATION",
    "DEFAULT_PLACE",
    "DEFAULT_WHEN",
]

MIN_VISIBILITY_KM = 0.05
MIN_ELEVATION = -10.0  #: a little below the horizon: dusk and dawn
MAX_ELEVATION = 90.0
#: Where the date-time mode puts the sun when neither the aspect nor the scene says.
DEFAULT_PLACE = (36.7, -84.4)
DEFAULT_WHEN = datetime(2026, 6, 21, 12, 0, tzinfo=UTC)

#: The keys :meth:`TrackballMapping.key` knows, with what each does.
KEYS: dict[str, str] = {
    "left": "like the ball moving left (azimuth or time of day down)",
    "right": "like the ball moving right (azimuth or time of day up)",
    "up": "like the ball moving up (elevation or day of year up)",
    "down": "like the ball moving down (elevation or day of year down)",
    "page_up": "visibility up (as left held, ball up)",
    "page_down": "visibility down (as left held, ball down)",
    "]": "time of day later (as left held, ball right)",
    "[": "time of day earlier (as left held, ball left)",
    "m": "toggle SUN / DATETIME mode (the right button)",
    "c": "toggle colour / monochrome (the middle button)",
}


class UnknownKeyError(StationError, ValueError):
    """A key name the mapping does not know."""


class MouseLike(Protocol):
    """A trackball packet (``protocol.trackball.MouseEvent``): ``dy`` positive up."""

    @property
    def dx(self) -> int: ...
    @property
    def dy(self) -> int: ...
    @property
    def left(self) -> bool: ...
    @property
    def middle(self) -> bool: ...
    @property
    def right(self) -> bool: ...


class Mode(enum.Enum):
    """What the ball moves with no button held: the sun directly, or date and time."""

    SUN = "sun"
    DATETIME = "datetime"


@dataclass(frozen=True)
class OperatorState:
    """The aspect and what the mapping remembers between packets.

    Attributes
    ----------
    aspect : Aspect
        What the operator wants to see.
    mode : Mode
        SUN (ball moves azimuth/elevation) or DATETIME (time of day / day of year).
    buttons : (left, middle, right)
        The buttons of the last packet: a press is a change from up to down.
    when : datetime
        The date and time the DATETIME mode moves (tz-aware; the aspect's when it has one).
    place : (lat, lon)
        Where the sun is computed in DATETIME mode.
    """

    aspect: Aspect
    mode: Mode = Mode.SUN
    buttons: tuple[bool, bool, bool] = (False, False, False)
    when: datetime = DEFAULT_WHEN
    place: tuple[float, float] = DEFAULT_PLACE

    def __post_init__(self) -> None:
        if self.when.tzinfo is None:
            object.__setattr__(self, "when", self.when.replace(tzinfo=UTC))
        lat, lon = (float(v) for v in self.place)
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 360.0):
            raise ValueError(f"place out of range: {lat}, {lon}")
        object.__setattr__(self, "place", (lat, lon))

    @classmethod
    def of(cls, aspect: Aspect, place: tuple[float, float] | None = None) -> OperatorState:
        """The state of an aspect: DATETIME mode when its sun is given by time and place."""
        if aspect.time is not None and aspect.lat is not None and aspect.lon is not None:
            return cls(aspect, Mode.DATETIME, when=aspect.time, place=(aspect.lat, aspect.lon))
        return cls(aspect, place=place or DEFAULT_PLACE)


@dataclass(frozen=True)
class TrackballMapping:
    """Gains of the trackball (per count; a 1200-baud ball sends up to ~127 counts a packet).

    Attributes
    ----------
    azimuth_deg : float
        Degrees of sun azimuth per x count (default 0.5: a 720-count sweep goes round).
    elevation_deg : float
        Degrees of sun elevation per y count.
    visibility_log : float
        Natural-log change of visibility per y count with left held (0.02: a factor e in
        50 counts, 0.05 km to 200 km in ~415 counts).
    time_minutes : float
        Minutes of time of day per x count (DATETIME mode, or left held).
    day_days : float
        Days of the year per y count (DATETIME mode).
    key_counts : int
        Counts one key press stands for.
    max_visibility_km : float
        Top of the haze range; past it the air is clear (infinite visibility).
    """

    azimuth_deg: float = 0.5
    elevation_deg: float = 0.25
    visibility_log: float = 0.02
    time_minutes: float = 2.0
    day_days: float = 0.5
    key_counts: int = 10
    max_visibility_km: float = 200.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = float(getattr(self, f.name))
            if not math.isfinite(v) or v <= 0:
                raise ValueError(f"gain {f.name} must be finite and > 0, not {v}")
        if self.max_visibility_km <= MIN_VISIBILITY_KM:
            raise ValueError(f"max_visibility_km must exceed {MIN_VISIBILITY_KM} km")

    # ------------------------------------------------------------------ packets

    def mouse(self, state: OperatorState, event: MouseLike) -> OperatorState:
        """The state after one trackball packet (presses first, then the movement)."""
        was_left, was_middle, was_right = state.buttons
        if event.right and not was_right:
            state = self.toggle_mode(state)
        if event.middle and not was_middle:
            state = self.toggle_monochrome(state)
        state = dataclasses.replace(state, buttons=(event.left, event.middle, event.right))
        return self.move(state, int(event.dx), int(event.dy), held_left=event.left)

    def move(
        self, state: OperatorState, dx: int, dy: int, *, held_left: bool = False
    ) -> OperatorState:
        """A movement of ``dx``, ``dy`` counts (``held_left``: as with the left button)."""
        if held_left:
            if dy:
                state = self.visibility(state, dy)
            if dx:
                state = self.time_of_day(state, dx)
            return state
        if state.mode is Mode.DATETIME:
            if dx:
                state = self.time_of_day(state, dx)
            if dy:
                state = self.day_of_year(state, dy)
            return state
        if dx or dy:
            state = self.sun(state, dx, dy)
        return state

    # ------------------------------------------------------------------ single changes

    def sun(self, state: OperatorState, dx: int, dy: int) -> OperatorState:
        """Move the sun directly: azimuth wraps, elevation clamps to -10..90 degrees."""
        az, el = state.aspect.sun()
        az = (az + self.azimuth_deg * dx) % 360.0
        el = min(MAX_ELEVATION, max(MIN_ELEVATION, el + self.elevation_deg * dy))
        return dataclasses.replace(
            state, aspect=state.aspect.with_(sun_azimuth=az, sun_elevation=el)
        )

    def visibility(self, state: OperatorState, dy: int) -> OperatorState:
        """Haze in or out, logarithmically, within 0.05 km .. clear."""
        v = state.aspect.visibility_km
        top = self.max_visibility_km
        if math.isinf(v):
            if dy >= 0:
                return state
            v, dy = top, dy + 1  # the first count down leaves "clear" for the top
        log_v = math.log(v) + self.visibility_log * dy  # in logs: no overflow
        if log_v > math.log(top):
            v = math.inf
        else:
            v = max(MIN_VISIBILITY_KM, math.exp(log_v))
        return dataclasses.replace(state, aspect=state.aspect.with_(visibility_km=v))

    def time_of_day(self, state: OperatorState, dx: int) -> OperatorState:
        """Later or earlier the same day (wraps at midnight); the sun follows the time (the
        mode stays: in SUN mode the next ball move goes on from where the time put the sun)."""
        when = state.when
        midnight = when.replace(hour=0, minute=0, second=0, microsecond=0)
        seconds = ((when - midnight).total_seconds() + self.time_minutes * 60.0 * dx) % 86400.0
        return self._at(state, midnight + timedelta(seconds=seconds))

    def day_of_year(self, state: OperatorState, dy: int) -> OperatorState:
        """Later or earlier in the year at the same time of day (wraps within the year)."""
        when = state.when
        start = when.replace(month=1, day=1, hour=0, minute=0, second=0, microsecond=0)
        days_in_year = (start.replace(year=start.year + 1) - start).days
        midnight = when.replace(hour=0, minute=0, second=0, microsecond=0)
        day = ((midnight - start).days + round(self.day_days * dy)) % days_in_year
        return self._at(state, start + timedelta(days=day) + (when - midnight))

    def toggle_mode(self, state: OperatorState) -> OperatorState:
        """SUN <-> DATETIME: DATETIME puts the sun at ``when`` and ``place``; SUN keeps the
        sun where the date and time had it (clamped to -10..90)."""
        if state.mode is Mode.SUN:
            return self._at(state, state.when, Mode.DATETIME)
        az, el = state.aspect.sun()
        el = min(MAX_ELEVATION, max(MIN_ELEVATION, el))
        aspect = state.aspect.with_(sun_azimuth=az, sun_elevation=el)
        return dataclasses.replace(state, aspect=aspect, mode=Mode.SUN)

    def toggle_monochrome(self, state: OperatorState) -> OperatorState:
        return dataclasses.replace(
            state, aspect=state.aspect.with_(monochrome=not state.aspect.monochrome)
        )

    def _at(self, state: OperatorState, when: datetime, mode: Mode | None = None) -> OperatorState:
        lat, lon = state.place
        aspect = state.aspect.with_(time=when, lat=lat, lon=lon)
        return dataclasses.replace(state, aspect=aspect, when=when, mode=mode or state.mode)

    # ------------------------------------------------------------------ keyboard

    def key(self, state: OperatorState, name: str) -> OperatorState:
        """The state after a key press (names in :data:`KEYS`, case-insensitive)."""
        k = name.lower() if len(name) > 1 else name
        n = int(self.key_counts)
        moves = {"left": (-n, 0), "right": (n, 0), "up": (0, n), "down": (0, -n)}
        if k in moves:
            dx, dy = moves[k]
            return self.move(state, dx, dy)
        if k == "page_up":
            return self.visibility(state, n)
        if k == "page_down":
            return self.visibility(state, -n)
        if k == "]":
            return self.time_of_day(state, n)
        if k == "[":
            return self.time_of_day(state, -n)
        if k in ("m", "M"):
            return self.toggle_mode(state)
        if k in ("c", "C"):
            return self.toggle_monochrome(state)
        raise UnknownKeyError(f"unknown key {name!r}; known: {', '.join(KEYS)}")
