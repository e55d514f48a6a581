"""The Python API of a scripted protocol session: every script command as a method.

A ``Session`` holds a link to a device and, once a scene is chosen, a ``Station`` (the
compiler/controller) for it.  Low-level methods forward to the link one command each, so a
script can exercise the protocol exactly; high-level methods edit a *pending aspect* that
``apply`` compiles and sends through the station (only what changed).  ``snapshot`` and
``expect_error_stats`` apply pending edits first, so they never judge a stale picture.

Low-level commands bypass the station's mirror of the device state; after one, the next
``apply`` starts a fresh station that reloads everything, so mixing both levels stays
correct.

Every top-level operation is also logged in ``transcript`` as a script line (``writer``),
so a session driven from Python can be saved with ``transcript_text()`` and replayed by
``station run``; ``record_frames`` adds the frame CRCs that make the replay check itself.

Examples
--------
>>> with Session.open() as s:  # doctest: +SKIP
...     s.scene("sample:jacksboro")
...     s.sun(135, 30)
...     s.apply()
...     s.expect_error_stats(rmse=1.0)
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Concatenate, ParamSpec, TypeVar

import numpy as np

from protocol.commands import (
    AluOp,
    DisplayMode,
    ErrorCode,
    LutKind,
    Route,
    Source,
    StatusReply,
)
from protocol.profile import Profile
from station.aspect import Aspect
from station.compiler.metrics import ErrorStats
from station.controller import Station, UpdateReport
from station.errors import DeviceRejectedError, LinkError, ScriptError
from station.files.images import load_image, load_table, save_image
from station.physics.tone import ToneCurve
from station.sessions.parser import FRAME_CHANGING
from station.sessions.tables import bank_ramp, lut_function, lut_range
from station.sessions.writer import format_step
from station.transport.connect import DeviceConnection, connect
from station.transport.link import Link
from station.transport.video import VideoReader

if TYPE_CHECKING:
    from station.scene.bundle import SceneBundle

__all__ = ["Session", "SessionStats", "DEFAULT_SUN"]

#: The sun of a fresh session: the cartographers' hillshade light (north-west, 45 degrees).
DEFAULT_SUN = (315.0, 45.0)
_WAIT_S = 5.0  # longest wait for a committed frame to be displayed


@dataclass(frozen=True)
class SessionStats:
    """What a session has done so far (the runner prints it as its summary)."""

    commands: int  #: session operations carried out
    bytes_sent: int
    bytes_received: int
    frames_read: int  #: frames read back over the link
    device_frame: int  #: the device's frame counter at the last status
    updates: int  #: aspect updates applied through the station


_P = ParamSpec("_P")
_R = TypeVar("_R")


def _recorded(fn: Callable[Concatenate[Session, _P], _R]) -> Callable[Concatenate[Session, _P], _R]:
    """Log a top-level call in the session's transcript, as a script line, once it is done.

    Calls made inside another (``snapshot`` applying pending edits) are not logged: the
    replayed outer command does them again. A call the device refuses is logged too, so
    the replay meets the same refusal (after the ``expect error`` logged before it).
    """
    name = fn.__name__
    signature = inspect.signature(fn)

    @functools.wraps(fn)
    def wrapper(self: Session, /, *args: _P.args, **kwargs: _P.kwargs) -> _R:
        if self._depth:
            return fn(self, *args, **kwargs)
        bound = signature.bind(self, *args, **kwargs)
        bound.apply_defaults()
        arguments = dict(bound.arguments)
        arguments.pop("self")
        updates = len(self.updates)
        self._depth += 1
        try:
            result = fn(self, *args, **kwargs)
        except DeviceRejectedError:
            self.transcript.append(format_step(name, arguments))
            raise
        finally:
            self._depth -= 1
        self.transcript.append(format_step(name, arguments))
        if self.record_frames and (name in FRAME_CHANGING or len(self.updates) > updates):
            self.transcript.append(format_step("expect_frame", {"crc": self.frame_crc()}))
        return result

    return wrapper


class Session:
    """One device, driven by script-like operations.

    Parameters
    ----------
    link
        A connected, identified ``Link``.
    video
        The device's ``VideoReader``, handed to the station so ``apply`` returns when the
        new frame is on the monitor.
    tone
        The tone curve of the station's output LUTs and of the reference.
    input_dir, output_dir
        Relative input paths (bank and LUT files) are read from ``input_dir``; relative
        output paths (snapshots, read frames) are written under ``output_dir``.
    record_frames
        Also log the displayed frame's CRC after every commit, pass and aspect update in
        ``transcript``, as ``expect frame`` lines, so a replay is checked frame by frame.
    """

    def __init__(
        self,
        link: Link,
        *,
        video: VideoReader | None = None,
        tone: ToneCurve | None = None,
        input_dir: str | Path = ".",
        output_dir: str | Path = ".",
        record_frames: bool = False,
    ) -> None:
        if link.profile is None:
            raise LinkError("the link has not identified the device")
        self.link = link
        self.record_frames = record_frames
        self.transcript: list[str] = []  #: every top-level operation, as script lines
        self._depth = 0
        self.video = video
        self.tone = tone or ToneCurve()
        self.input_dir = Path(input_dir)
        self.output_dir = Path(output_dir)
        self.profile: Profile = link.profile
        self.width = int(self.profile.width)
        self.height = int(self.profile.height)
        self.updates: list[UpdateReport] = []  #: every report of ``apply``, in order
        self._station: Station | None = None
        self._scene: SceneBundle | None = None
        self._scene_args: tuple[str, str | None, str | None] = ("", None, None)
        self._scene_photo = False
        self._fields: dict[str, Any] = {
            "sun_azimuth": DEFAULT_SUN[0],
            "sun_elevation": DEFAULT_SUN[1],
        }
        self._pending = False
        self._station_stale = False
        self._commit_frame = -1
        self._device_frame = 0
        self._frames_read = 0
        self._commands = 0
        self._device: DeviceConnection | None = None

    # ------------------------------------------------------------------ life cycle

    @classmethod
    def open(
        cls,
        port: str | None = None,
        *,
        profile: str = "gmr270",
        timing: str = "fast",
        tone: ToneCurve | None = None,
        input_dir: str | Path = ".",
        output_dir: str | Path = ".",
        record_frames: bool = False,
    ) -> Session:
        """Connect to ``port``, or start a ``devicesim serve`` of our own when it is None.

        ``profile`` and ``timing`` are those of a device we start (``connect``).
        """
        device = connect(port, profile=profile, timing=timing)
        try:
            session = cls(
                device.link,
                video=device.video,
                tone=tone,
                input_dir=input_dir,
                output_dir=output_dir,
                record_frames=record_frames,
            )
        except BaseException:
            device.close()
            raise
        session._device = device
        return session

    def close(self) -> None:
        """Close what ``open`` opened: video, link, device process (idempotent)."""
        device, self._device = self._device, None
        if device is not None:
            device.close()

    @property
    def station(self) -> Station:
        """The station of the chosen scene (``ScriptError`` before ``scene``)."""
        if self._station is None:
            raise ScriptError("needs a scene first (scene sample:jacksboro)")
        return self._station

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def stats(self) -> SessionStats:
        link_stats = self.link.stats
        return SessionStats(
            commands=self._commands,
            bytes_sent=link_stats.bytes_sent,
            bytes_received=link_stats.bytes_received,
            frames_read=self._frames_read,
            device_frame=self._device_frame,
            updates=len(self.updates),
        )

    def transcript_text(self) -> str:
        """The session so far as a script that ``station run`` replays."""
        head = f"# session transcript ({self.profile.name} profile)"
        return "\n".join([head, *self.transcript]) + "\n"

    # ------------------------------------------------------------------ low level

    def _low_level(self) -> None:
        self._commands += 1
        if self._station is not None:
            self._station_stale = True  # the device no longer matches the station's mirror

    @_recorded
    def reset(self, width: int = 0, height: int = 0) -> None:
        """Clear the device; ``width``/``height`` 0 keep the current frame size."""
        self._low_level()
        self.link.reset(width, height)
        self.width = width or self.width
        self.height = height or self.height
        self._commit_frame = -1

    @_recorded
    def bank(
        self,
        bank: int,
        *,
        file: str | Path | None = None,
        fill: int | None = None,
        ramp: str | None = None,
    ) -> None:
        """Load a whole bank from a file, a constant ``fill`` or a ``ramp`` along an axis."""
        shape = (self.height, self.width)
        if sum(x is not None for x in (file, fill, ramp)) != 1:
            raise ScriptError("bank: give exactly one of file, fill, ramp")
        if fill is not None:
            data = np.full(shape, fill, dtype=np.uint8)
        elif ramp is not None:
            data = bank_ramp(self.width, self.height, ramp)
        else:
            assert file is not None  # exactly one of the three is given
            data = load_image(self.input_dir / Path(file))
            if data.shape != shape:
                raise ScriptError(f"bank file {file}: shape {data.shape}, the frame is {shape}")
        self._low_level()
        self.link.load_bank(bank, np.ascontiguousarray(data, dtype=np.uint8))

    @_recorded
    def lut(
        self,
        kind: LutKind,
        processor: int,
        index: int,
        *,
        values: Sequence[int] | np.ndarray | None = None,
        file: str | Path | None = None,
        fn: str | None = None,
        const: int = 0,
        scale: float = 1.0,
        bias: float = 0.0,
        entries: int | None = None,
        offset: int = 0,
    ) -> None:
        """Stage a LUT slice from explicit ``values``, a table ``file`` or a generator ``fn``."""
        if sum(x is not None for x in (values, file, fn)) != 1:
            raise ScriptError("lut: give exactly one of values, file, fn")
        lo, hi = lut_range(kind, self.profile)
        if fn is not None:
            size = entries if entries is not None else self._lut_entries(kind)
            table = lut_function(fn, kind, size, self.profile, const=const, scale=scale, bias=bias)[
                offset:
            ]
            if table.size == 0:
                raise ScriptError(f"lut: offset {offset} is past the {size}-entry table")
        else:
            if values is not None:
                raw: Sequence[int] | np.ndarray = values
            else:
                assert file is not None  # exactly one of the three is given
                raw = load_table(self.input_dir / Path(file))
            table = np.asarray(raw, dtype=np.int64).reshape(-1)
            bad = table[(table < lo) | (table > hi)]
            if bad.size:
                raise ScriptError(f"lut: value {int(bad[0])} outside {lo}..{hi}")
        dtype = np.int16 if kind == LutKind.INPUT else np.uint8
        self._low_level()
        self.link.load_lut(kind, processor, index, table.astype(dtype), offset=offset)

    def _lut_entries(self, kind: LutKind) -> int:
        if kind == LutKind.INPUT:
            return int(self.profile.input_lut_entries)
        return int(self.profile.output_lut_entries)

    @_recorded
    def selector(
        self, processor: int, path: int, source: Source, index: int = 0, index2: int = 0
    ) -> None:
        """Stage what an input path reads: a bank, the previous processor, or a bank pair."""
        self._low_level()
        self.link.set_selector(processor, path, source, index, index2)

    @_recorded
    def alu(self, processor: int, op: AluOp, shift: int = 0) -> None:
        self._low_level()
        self.link.set_alu(processor, op, shift)

    @_recorded
    def route(self, processor: int, route: Route, channel: int = 0, bank: int = 0) -> None:
        self._low_level()
        self.link.set_routing(processor, route, channel, bank)

    @_recorded
    def display(
        self, mode: DisplayMode, processor: int = 0, banks: tuple[int, int, int] = (0, 0, 0)
    ) -> None:
        self._low_level()
        self.link.set_display(mode, processor, banks)

    @_recorded
    def commit(self) -> int:
        """Make the staged state live; returns the first frame that shows it."""
        self._low_level()
        self._commit_frame = int(self.link.commit())
        return self._commit_frame

    @_recorded
    def trigger_pass(self, processor: int) -> int:
        self._low_level()
        frame = int(self.link.trigger_pass(processor))
        self._commit_frame = max(self._commit_frame, frame)
        return frame

    @_recorded
    def status(self) -> StatusReply:
        self._commands += 1
        return self._status()

    def _status(self) -> StatusReply:
        reply = self.link.status()
        self._device_frame = int(reply.frame)
        return reply

    def _settled_status(self) -> StatusReply:
        """The status once the last commit is on screen (faithful timing waits a frame)."""
        deadline = time.monotonic() + _WAIT_S
        while True:
            reply = self._status()
            if (
                reply.frame >= self._commit_frame and not reply.committing
            ) or time.monotonic() > deadline:
                return reply
            time.sleep(0.002)

    @_recorded
    def read_frame(self, file: str | Path | None = None) -> np.ndarray:
        """The displayed frame read back over the link, optionally saved (.png or .npy)."""
        self._settled_status()
        self._commands += 1
        frame = np.asarray(self.link.read_frame())
        self._frames_read += 1
        if file is not None:
            save_image(self.output_dir / Path(file), frame)
        return frame

    def frame_crc(self) -> int:
        """CRC-32 of the displayed frame, as the device reports it."""
        return int(self._settled_status().frame_crc)

    @_recorded
    def expect_frame(self, crc: int) -> None:
        self._commands += 1
        if self._pending:
            self.apply()
        got = self.frame_crc()
        if got != crc:
            raise ScriptError(f"expected frame crc={crc:08x}, the device shows crc={got:08x}")

    @_recorded
    def expect_bank(self, bank: int, crc: int) -> None:
        self._commands += 1
        got = int(self.link.bank_checksum(bank)) & 0xFFFFFFFF
        if got != crc:
            raise ScriptError(f"expected bank {bank} crc={crc:08x}, the device has crc={got:08x}")

    @_recorded
    @contextlib.contextmanager
    def expect_refusal(self, code: ErrorCode) -> Iterator[None]:
        """The command in the ``with`` block must be refused by the device with ``code``."""
        try:
            yield
        except DeviceRejectedError as exc:
            got = getattr(exc.code, "name", exc.code)
            if exc.code != code:
                raise ScriptError(
                    f"expected refusal {code.name}, the device answered {got}: {exc.device_message}"
                ) from None
        else:
            raise ScriptError(f"expected refusal {code.name}, the device accepted the command")

    @_recorded
    def echo(self, text: str) -> str:
        return text

    # ------------------------------------------------------------------ high level

    @_recorded
    def scene(
        self,
        spec: str,
        *,
        coding: str | None = None,
        view: str | None = None,
        albedo: str | tuple[float, float, float] | None = None,
    ) -> None:
        """Choose the scene (a bundle path or ``sample:NAME``); loaded by the next ``apply``.

        ``albedo`` ``"photo"`` builds a sample scene with the deshaded photograph's albedo;
        without ``albedo`` the new scene is shown with a constant white albedo.
        """
        self._commands += 1
        if not spec.startswith("sample:") and not Path(spec).is_absolute():
            candidate = self.input_dir / spec
            spec = str(candidate) if candidate.exists() else spec
        self._scene_args = (spec, coding, view)
        self._load_scene(photo=albedo == "photo")
        self._set_albedo(albedo if albedo is not None else "constant")
        if albedo is None:
            self._fields.pop("colour", None)

    def _load_scene(self, photo: bool) -> None:
        # The scene package pulls in SciPy and scikit-image: only a session with a scene
        # pays for them (parsing a script, or low-level commands, do not).
        from station.scene.bundle import load_scene

        spec, coding, view = self._scene_args
        kwargs = {k: v for k, v in (("coding", coding), ("view", view)) if v is not None}
        if photo:
            kwargs["albedo"] = "photo"
        self._scene = load_scene(spec, **kwargs)
        self._scene_photo = photo
        self._station = Station(self.link, self._scene, tone=self.tone, video=self.video)
        self._station_stale = False
        self._pending = True

    def _edit(self, **fields: Any) -> None:
        self._commands += 1
        self._fields.update(fields)
        self._pending = True

    @_recorded
    def sun(self, azimuth: float, elevation: float) -> None:
        """Put the sun at an azimuth/elevation (clears a date/time given before)."""
        self._edit(sun_azimuth=float(azimuth), sun_elevation=float(elevation), time=None)

    @_recorded
    def time(self, when: datetime) -> None:
        """Place the sun by date and time (with ``place``); naive times are UTC."""
        self._edit(time=when, sun_azimuth=None, sun_elevation=None)

    @_recorded
    def place(self, lat: float, lon: float) -> None:
        self._edit(lat=float(lat), lon=float(lon))

    @_recorded
    def haze(self, visibility_km: float) -> None:
        """Visibility in km; ``math.inf`` switches the haze off."""
        self._edit(visibility_km=float(visibility_km))

    @_recorded
    def method(self, name: str) -> None:
        self._edit(method=name)

    @_recorded
    def shadows(self, on: bool = True) -> None:
        """Cast shadows on or off: the sun tested against the horizon of its azimuth sector
        (a sample scene gets its horizon banks at the next ``apply``)."""
        self._edit(shadows=bool(on))

    @_recorded
    def skylight(self, on: bool = True) -> None:
        """Sky light on or off: a share of the light from the open sky, by each cell's
        sky-view factor (a sample scene gets its banks at the next ``apply``)."""
        self._edit(skylight=bool(on))

    @_recorded
    def albedo(self, source: str, colour: tuple[float, float, float] | None = None) -> None:
        """``photo`` (the deshaded photograph) or ``constant`` (of ``colour``).

        A sample scene chosen without its photograph is rebuilt with it for ``photo``.
        """
        self._commands += 1
        if (
            source == "photo"
            and self._scene is not None
            and not self._scene_photo
            and self._scene_args[0].startswith("sample:")
        ):
            self._load_scene(photo=True)
        self._set_albedo(source if colour is None else colour)

    def _set_albedo(self, value: str | tuple[float, float, float]) -> None:
        if isinstance(value, str):
            self._fields["albedo"] = value
        else:
            self._fields.update(albedo="constant", colour=tuple(float(c) for c in value))
        self._pending = True

    @property
    def aspect(self) -> Aspect:
        """The pending aspect (what ``apply`` would send)."""
        fields = dict(self._fields)
        if fields.get("time") is None:
            fields.pop("time", None)
        try:
            return Aspect(**fields)
        except (TypeError, ValueError) as exc:
            raise ScriptError(f"incomplete or invalid aspect: {exc}") from None

    @_recorded
    def apply(self) -> UpdateReport:
        """Compile the pending aspect and send what changed; returns the ``UpdateReport``."""
        self._commands += 1
        if self._scene is None or self._station is None:
            raise ScriptError("apply needs a scene first (scene sample:jacksboro)")
        if self._station_stale:
            self._station = Station(self.link, self._scene, tone=self.tone, video=self.video)
            self._station_stale = False
        report = self._station.apply(self.aspect)  # a sample scene gets horizon banks there
        self._pending = False
        profile = self._profile()  # a station's reset may have changed the frame size
        self.width, self.height = int(profile.width), int(profile.height)
        self.updates.append(report)
        self._commit_frame = max(self._commit_frame, int(report.frame))
        return report

    def reconnect(self, port: str | None = None) -> UpdateReport | None:
        """Reconnect after the device went away (same port, or ``port``) and restore the
        picture last applied, as a clean render; returns that update's report, if any."""
        self.link.reconnect(port)
        if self._station is None or self._station_stale or self._station.aspect is None:
            self._station_stale = self._station is not None
            return None
        return self._station.reconnect(self.link)

    def _profile(self) -> Profile:
        """The link's profile now, with the frame size last configured."""
        profile = self.link.profile
        if profile is None:
            raise LinkError("the link has not identified the device")
        return profile

    def _need_picture(self) -> Station:
        station = self.station
        if self._pending or station.aspect is None:
            self.apply()
        return self.station

    @_recorded
    def snapshot(self, file: str | Path) -> np.ndarray:
        """Save the scene's frame (read back over the link, cropped to the scene)."""
        station = self._need_picture()
        self._commands += 1
        frame = np.asarray(station.frame())
        self._frames_read += 1
        save_image(self.output_dir / Path(file), frame)
        return frame

    def error_stats(self) -> ErrorStats:
        """The displayed frame against the float64 reference (``ErrorStats`` in DN): the
        station's prediction of it, verified by the frame CRC (no read-back; ``readframe``
        reads the frame back when a script asks)."""
        station = self._need_picture()
        return station.error()

    @_recorded
    def expect_error_stats(
        self, rmse: float | None = None, p99: float | None = None, max: float | None = None
    ) -> ErrorStats:  # noqa: A002
        """Fail unless the frame's error against the reference is within the given bounds."""
        stats = self.error_stats()
        self._commands += 1
        for name, bound, got in (
            ("rms", rmse, stats.rmse),
            ("p99", p99, stats.p99),
            ("max", max, stats.max),
        ):
            if bound is None:
                continue
            if not (got <= bound) or not math.isfinite(got):
                raise ScriptError(f"error-{name} is {got:.3f} DN, expected <= {bound:g}")
        return stats
