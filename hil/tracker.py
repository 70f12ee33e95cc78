"""Tracker feeds: timestamped rig-frame sphere positions for the estimator.

Every feed has ``poll(now) -> list[TrackerSample]``, called once a tick with the loop's
``time.monotonic()`` seconds; it returns the samples that arrived since the last call, in
order, and never blocks or raises on bad input (bad input is dropped and counted in
``drops``, per ``DropReason``).

A sample's ``time`` is its arrival on the local monotonic clock; the capture-to-arrival
latency (camera exposure, processing, network) is the estimator's ``latency_s`` setting.

Feeds, chosen by ``--tracker`` (``parse_tracker_spec``):

- ``udp://HOST:PORT`` (``udp://127.0.0.1:9870`` by default), with ``--tracker-key FILE``:
  one sample per signed datagram (``SIGNED``, 68 bytes: ``b"SPS1"``, uint64 sequence
  number, float64 t, float32 x, y, z, radius with 0 for none, then the HMAC-SHA256 of
  those 36 bytes under the shared key; little-endian; ``encode_signed`` writes it,
  ``tools/track_send.py`` is a client to copy). A datagram whose sequence number is not
  above the last accepted one is a replay and is refused, before its MAC is computed (a
  flood of replays costs a header check each); with ``sequence_file`` the last accepted
  number outlives the run, so a datagram recorded in one run is a replay in the next.
  Without a key the feed listens only on a
  loopback address (any other is refused: unauthenticated input never comes from the
  network) and takes unsigned datagrams, JSON
  ``{"t": 12.345, "p": [x, y, z]}`` or ``{"t": 12.345, "p": [x, y, z], "r": 0.04}``: ``t``
  the capture time in seconds on the sender's clock (any origin, strictly increasing), ``p``
  the sphere centre in the rig frame (m), ``r`` the radius (m, optional), no other keys; or
  the same in 28 bytes (``BINARY``: ``b"SPH1"``, float64 t, float32 x, y, z, radius with 0
  for none, little-endian). ``encode_datagram`` writes either. The sender's clock is mapped
  onto the local one by the smallest ``arrival - t`` over the recent datagrams (so network
  and tick jitter do not enter the timestamps); a datagram whose ``t`` jumps ahead of the
  sender's clock so learnt (by more than ``max_ahead_s``) is dropped (``ahead``), so a few
  of them cannot blind the feed to the samples that follow.

  A flood costs bounded time: ``poll`` reads at most ``max_per_poll`` datagrams, and the
  loop's wait for the next tick drains the socket too (``wait_until``), so the kernel's
  buffer does not overflow and the real tracker's datagrams get through; what the kernel
  still drops is counted (``overflow``, from ``SO_RXQ_OVFL``).
- ``replay:FILE.csv``: a recording with header ``t,x,y,z`` (or ``t,x,y,z,radius``); the
  first sample arrives at the first poll, the others at their recorded offsets from it.
  Samples outside the ranges UDP datagrams must lie in (``Plausible``) are dropped and
  counted, as datagrams are.
- ``sim``: the simulated thrower, a few lines from the pieces here::

      schedule = ThrowSchedule(throws, start=now, pause_s=1.0)
      feed = CorruptedFeed(schedule.position, TrackerImperfections(), rng, start=now)

  ``CorruptedFeed`` adds a real tracker's rate, noise, latency and dropouts to any
  function of time giving the true position.
"""

from __future__ import annotations

import collections
import enum
import hmac
import ipaddress
import json
import math
import os
import select
import socket
import struct
import sys
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np

from sim.csvfile import read_numeric_csv
from sim.geometry import GRAVITY
from sim.throws import Throw

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 9870


@dataclass(frozen=True, eq=False)
class TrackerSample:
    """One sphere observation.

    ``time`` s: arrival on the local ``time.monotonic()`` clock. ``position`` (3,) m: the
    sphere centre in the rig frame (read-only). ``radius`` m, or None when not reported.
    """

    time: float
    position: np.ndarray
    radius: float | None = None

    def __post_init__(self) -> None:
        position = np.array(self.position, dtype=float)
        if position.shape != (3,):
            raise ValueError(f"TrackerSample: position has shape {position.shape}, expected (3,)")
        position.setflags(write=False)
        object.__setattr__(self, "position", position)  # frozen: normalise once, here


class DropReason(enum.StrEnum):
    """Why a datagram was dropped."""

    OVERSIZE = "oversize"  # longer than max_bytes
    SOURCE = "source"  # sender not in the allowlist
    MALFORMED = "malformed"  # not UTF-8 JSON of the documented shape
    NON_FINITE = "non_finite"  # NaN or infinite number
    OUT_OF_RANGE = "out_of_range"  # implausible position or radius
    NON_MONOTONIC = "non_monotonic"  # t not after the last accepted t
    AHEAD = "ahead"  # t jumps ahead of the sender's clock as learnt
    UNSIGNED = "unsigned"  # not a signed datagram, and the feed has a key
    NO_KEY = "no_key"  # a signed datagram, and the feed has no key to check it
    BAD_MAC = "bad_mac"  # the MAC does not match (another key, or forged)
    REPLAYED = "replayed"  # sequence number not above the last accepted one
    OVERFLOW = "overflow"  # dropped by the kernel: the socket buffer was full


@dataclass(frozen=True)
class Plausible:
    """Ranges a sample must lie in (rig frame, m): a tracker glitch outside them is dropped."""

    x: tuple[float, float] = (-15.0, 15.0)
    y: tuple[float, float] = (-15.0, 15.0)
    z: tuple[float, float] = (-0.5, 10.0)
    radius: tuple[float, float] = (0.005, 0.5)

    def contains(self, position: np.ndarray, radius: float | None) -> bool:
        """Return whether ``position`` (3,) m and ``radius`` m (or None) are plausible."""
        for value, (lo, hi) in zip(position, (self.x, self.y, self.z), strict=True):
            if not lo <= value <= hi:
                return False
        return radius is None or self.radius[0] <= radius <= self.radius[1]


class TrackerFeed(ABC):
    """A source of TrackerSamples, polled once a tick (see the module docstring).

    ``accepted``: samples returned so far; ``drops``: count of rejected input per reason.
    """

    def __init__(self) -> None:
        self.accepted = 0
        self.drops: collections.Counter[DropReason] = collections.Counter()

    @abstractmethod
    def poll(self, now: float) -> list[TrackerSample]:
        """Return the samples that arrived up to ``now`` (s, monotonic) since the last poll."""

    def wait_until(self, deadline: float) -> None:
        """Sleep until monotonic ``deadline`` s (a socket feed reads while it waits)."""
        delay = deadline - time.monotonic()
        if delay > 0:
            time.sleep(delay)

    def close(self) -> None:  # noqa: B027 (a no-op by default: most feeds hold nothing)
        """Release what the feed holds (sockets); the default holds nothing."""


# --- option strings ---------------------------------------------------------------------


@dataclass(frozen=True)
class SimSpec:
    """``--tracker sim``: the simulated thrower."""


@dataclass(frozen=True)
class UdpSpec:
    """``--tracker udp://HOST:PORT``: datagrams from an external tracker."""

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT


@dataclass(frozen=True)
class ReplaySpec:
    """``--tracker replay:FILE.csv``: a recording of samples."""

    path: Path


TrackerSpec = SimSpec | UdpSpec | ReplaySpec


def parse_tracker_spec(text: str) -> TrackerSpec:
    """Parse a ``--tracker`` value: ``sim``, ``udp://HOST:PORT`` or ``replay:FILE.csv``.

    ``udp://`` alone or ``udp://:PORT`` take the loopback host and/or port 9870. Raises
    ValueError naming the problem and the accepted forms.
    """
    forms = "use sim, udp://HOST:PORT (e.g. udp://127.0.0.1:9870) or replay:FILE.csv"
    if text == "sim":
        return SimSpec()
    if text.startswith("replay:"):
        path = text.removeprefix("replay:")
        if not path:
            raise ValueError(f"--tracker {text!r}: no file after 'replay:'; {forms}")
        return ReplaySpec(Path(path))
    if text.startswith("udp://"):
        parts = urlsplit(text)
        try:
            port = parts.port
        except ValueError:
            raise ValueError(f"--tracker {text!r}: the port must be 0..65535; {forms}") from None
        if parts.path or parts.query or parts.fragment or parts.username:
            raise ValueError(f"--tracker {text!r}: only a host and a port may follow udp://; "
                             f"{forms}")
        host = parts.hostname or DEFAULT_HOST
        return UdpSpec(host, DEFAULT_PORT if port is None else port)
    raise ValueError(f"--tracker {text!r} is not a tracker; {forms}")


# --- UDP --------------------------------------------------------------------------------


@dataclass(frozen=True)
class UdpConfig:
    """Settings of the UDP feed.

    ``host``/``port``: where to listen (port 0 picks a free one, see ``UdpFeed.address``);
    without ``key`` the host must be a loopback address. ``key``: the shared HMAC-SHA256
    key (``load_key``; None: unsigned datagrams, loopback only). ``max_bytes``: longer
    datagrams are dropped. ``allow``: sender IP addresses accepted (empty: any; a filter,
    not authentication: a source address is easily forged). ``max_per_poll``: datagrams
    read per poll or per wake-up of ``wait_until`` at most, so a flood cannot stall a
    tick. ``receive_buffer``: bytes of socket buffer asked for (the kernel caps it at
    ``net.core.rmem_max``). ``clock_window``: datagrams over which the sender-clock offset
    is the minimum delay. ``max_ahead_s`` s: a ``t`` further ahead of the learnt sender
    clock is dropped (``ahead``). ``resync_after``: this many consecutive well-formed
    datagrams with an earlier ``t``, or ahead, (a restarted tracker, a clock step) make the
    feed accept the sender's new clock. ``sequence_file``: where the high-water mark of
    signed sequence numbers is kept between runs (``open_high_water``; ``hil run`` keeps it
    beside the key file, ``sequence_file_for``); None: for this feed's life only, so a
    datagram recorded in an earlier run would be taken once at the start of this one.
    """

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    key: bytes | None = field(default=None, repr=False)
    max_bytes: int = 256
    allow: tuple[str, ...] = ()
    max_per_poll: int = 256
    receive_buffer: int = 4 * 2**20
    clock_window: int = 256
    max_ahead_s: float = 0.25
    resync_after: int = 50
    plausible: Plausible = field(default_factory=Plausible)
    sequence_file: Path | None = None

    def __post_init__(self) -> None:
        if self.key is None and not _is_loopback(self.host):
            raise ValueError(
                f"--tracker udp://{self.host}:{self.port} without --tracker-key: any host on "
                "the network could move the rig; give --tracker-key FILE (a shared key, see "
                "docs/runtime.md; tools/track_send.py --make-key FILE makes one) or listen "
                f"on loopback (udp://127.0.0.1:{self.port})")
        if self.key is not None and len(self.key) < MIN_KEY_BYTES:
            raise ValueError(f"tracker key: {len(self.key)} bytes; give at least "
                             f"{MIN_KEY_BYTES} (tools/track_send.py --make-key FILE)")


MIN_KEY_BYTES = 16


def sequence_file_for(key_file: Path) -> Path:
    """Return where ``hil run`` keeps the sequence high-water mark of ``key_file``'s key."""
    return key_file.with_name(key_file.name + ".seq")


def open_high_water(path: Path) -> tuple[int, int]:
    """Open (or create, owner-only) a sequence high-water mark; return (descriptor, mark).

    The file holds, as 8 little-endian bytes, the lowest sequence number still acceptable
    (the last accepted one + 1; 0 when new). It is written back at once, so the later
    updates (``os.pwrite`` over the same 8 bytes) never need disk space mid-run.
    """
    try:
        descriptor = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError as exc:
        raise OSError(exc.errno, f"tracker: cannot keep the sequence numbers seen in {path} "
                      f"({exc.strerror}); make its directory writable") from exc
    stored = os.pread(descriptor, 8, 0)
    mark = int.from_bytes(stored, "little") if len(stored) == 8 else 0
    os.pwrite(descriptor, mark.to_bytes(8, "little"), 0)
    return descriptor, mark
SO_RXQ_OVFL = 40  # Linux: ancillary count of datagrams the kernel dropped (socket(7))


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def load_key(path: Path) -> bytes:
    """Return the shared tracker key in ``path`` (its bytes, surrounding whitespace removed).

    ValueError naming the file and the fix when it cannot be read, is short, or others
    may read it (``chmod 600``).
    """
    try:
        mode = path.stat().st_mode
        key = path.read_bytes().strip()
    except OSError as exc:
        raise ValueError(f"--tracker-key {path}: cannot read it ({exc.strerror}); make one "
                         "with `python tools/track_send.py --make-key FILE`") from exc
    if mode & 0o077:
        raise ValueError(f"--tracker-key {path}: others may read the key (mode "
                         f"{mode & 0o777:o}); run `chmod 600 {path}`")
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(f"--tracker-key {path}: {len(key)} bytes; give at least "
                         f"{MIN_KEY_BYTES} (tools/track_send.py --make-key FILE)")
    return key


BINARY_MAGIC = b"SPH1"
BINARY = struct.Struct("<4sd4f")
"""The binary datagram: magic, t (float64 s), x, y, z (float32 m), radius (float32 m, 0: none)."""


SIGNED_MAGIC = b"SPS1"
SIGNED_BODY = struct.Struct("<4sQd4f")
"""The signed datagram's body: magic, sequence number (uint64), t (float64 s), x, y, z
(float32 m), radius (float32 m, 0: none); 32 bytes of HMAC-SHA256 over it follow."""
MAC_BYTES = 32
SIGNED_BYTES = SIGNED_BODY.size + MAC_BYTES


def encode_signed(key: bytes, sequence: int, t: float, position: Sequence[float],
                  radius: float | None = None) -> bytes:
    """Return the signed datagram (68 bytes) of a sample; ``sequence`` must grow each time."""
    body = SIGNED_BODY.pack(SIGNED_MAGIC, sequence, t, *position,
                            0.0 if radius is None else radius)
    return body + hmac.digest(key, body, "sha256")


def encode_datagram(t: float, position: Sequence[float], radius: float | None = None,
                    binary: bool = False) -> bytes:
    """Return the datagram for a sample: JSON, or the 28-byte binary form (for senders)."""
    if binary:
        return BINARY.pack(BINARY_MAGIC, t, *position, 0.0 if radius is None else radius)
    message: dict[str, object] = {"t": t, "p": [float(v) for v in position]}
    if radius is not None:
        message["r"] = radius
    return json.dumps(message).encode()


def _decode(data: bytes) -> list[float] | None:
    """Return ``[t, x, y, z]`` or ``[t, x, y, z, radius]`` from either format, or None."""
    if data.startswith(BINARY_MAGIC):
        if len(data) != BINARY.size:
            return None
        _, t, x, y, z, radius = BINARY.unpack(data)
        return [t, x, y, z] if radius == 0.0 else [t, x, y, z, radius]
    try:
        message = json.loads(data)
    except (ValueError, RecursionError):  # UnicodeDecodeError and JSONDecodeError included
        return None
    if not isinstance(message, dict) or not {"t", "p"} <= message.keys() <= {"t", "p", "r"}:
        return None
    p = message["p"]
    if not (isinstance(p, list) and len(p) == 3):
        return None
    numbers = [message["t"], *p, *([message["r"]] if "r" in message else [])]
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in numbers):
        return None
    return [_as_float(v) for v in numbers]


def _as_float(value: float) -> float:
    """Return ``value`` as a float; an integer beyond float range becomes inf."""
    try:
        return float(value)
    except OverflowError:
        return math.inf


def parse_datagram(data: bytes, plausible: Plausible
                   ) -> tuple[float, np.ndarray, float | None] | DropReason:
    """Return ``(t, position (3,), radius or None)`` from one unsigned datagram, or why not.

    Size and source are the feed's checks; this checks shape, finiteness and ranges.
    """
    return _checked_values(_decode(data), plausible)


def _checked_values(values: list[float] | None, plausible: Plausible
                    ) -> tuple[float, np.ndarray, float | None] | DropReason:
    if values is None:
        return DropReason.MALFORMED
    if not all(math.isfinite(v) for v in values):
        return DropReason.NON_FINITE
    position = np.array(values[1:4])
    radius = values[4] if len(values) == 5 else None
    if not plausible.contains(position, radius):
        return DropReason.OUT_OF_RANGE
    return values[0], position, radius


class UdpFeed(TrackerFeed):
    """Samples from datagrams on a non-blocking UDP socket (format: the module docstring).

    ``address``: where it listens. ``resyncs``: times the sender's clock was re-learnt.
    """

    def __init__(self, config: UdpConfig) -> None:
        super().__init__()
        self.config = config
        self._allow = frozenset(str(ipaddress.ip_address(a)) for a in config.allow)
        self._socket = socket.socket(socket.AF_INET6 if ":" in config.host else socket.AF_INET,
                                     socket.SOCK_DGRAM)
        try:
            self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, config.receive_buffer)
            self._socket.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            self._socket.bind((config.host, config.port))
        except OSError as exc:
            self._socket.close()
            raise OSError(f"tracker: cannot listen on udp://{config.host}:{config.port}: "
                          f"{exc.strerror}; choose another port or stop the other listener"
                          ) from exc
        self._socket.setblocking(False)
        self._ancillary = socket.CMSG_SPACE(4)
        self._kernel_drops = 0
        self._last_t = -math.inf
        self._last_sequence = -1
        self._high_water: int | None = None
        if config.sequence_file is not None:
            try:
                self._high_water, next_sequence = open_high_water(config.sequence_file)
            except OSError:
                self._socket.close()
                raise
            self._last_sequence = next_sequence - 1
        self._delays: collections.deque[float] = collections.deque(maxlen=config.clock_window)
        self._backwards = 0  # consecutive NON_MONOTONIC drops
        self._ahead = 0  # consecutive AHEAD drops
        self._pending: list[tuple[float, np.ndarray, float | None]] = []
        self._ready: list[TrackerSample] = []
        self.resyncs = 0

    @property
    def address(self) -> tuple[str, int]:
        """Return the (host, port) the feed listens on."""
        host, port = self._socket.getsockname()[:2]
        return host, port

    def poll(self, now: float) -> list[TrackerSample]:
        """Read pending datagrams (up to ``max_per_poll``); return the valid ones since last."""
        self._drain(now)
        out = self._ready + self._to_local(self._pending)
        self._ready, self._pending = [], []
        self.accepted += len(out)
        return out

    def wait_until(self, deadline: float) -> None:
        """Sleep until monotonic ``deadline`` s, reading datagrams as they arrive.

        Each wake-up reads at most ``max_per_poll`` datagrams; the wait never ends late
        by more than one such batch.
        """
        while (left := deadline - time.monotonic()) > 0:
            readable, _, _ = select.select([self._socket], [], [], left)
            if readable:
                self._drain()

    def _drain(self, now: float | None = None) -> None:
        """Read up to ``max_per_poll`` datagrams, checking each at its arrival time.

        Arrival: ``now`` s (a poll's time) for all of them, or ``time.monotonic()`` as each
        is read (None: while waiting between ticks).
        """
        size = self.config.max_bytes + 1
        for _ in range(self.config.max_per_poll):
            try:
                data, ancillary, _, sender = self._socket.recvmsg(size, self._ancillary)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP errors reported on the socket: not a datagram
                continue
            for level, kind, value in ancillary:
                if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(value) >= 4:
                    total = int.from_bytes(value[:4], sys.byteorder)
                    if total > self._kernel_drops:
                        self.drops[DropReason.OVERFLOW] += total - self._kernel_drops
                        self._kernel_drops = total
            self._take(data, sender[0], time.monotonic() if now is None else now)

    def _take(self, data: bytes, sender: str, arrival: float) -> None:
        """Check one datagram that arrived at ``arrival`` s; keep it or count its drop."""
        parsed = self._check(data, sender)
        if not isinstance(parsed, DropReason) and self._delays and (
                min(self._delays) - (arrival - parsed[0]) > self.config.max_ahead_s):
            parsed = DropReason.AHEAD
        if parsed in (DropReason.NON_MONOTONIC, DropReason.AHEAD):
            if parsed is DropReason.AHEAD:
                self._ahead, self._backwards = self._ahead + 1, 0
            else:
                self._backwards, self._ahead = self._backwards + 1, 0
            if max(self._backwards, self._ahead) >= self.config.resync_after:
                # The tracker restarted or its clock stepped: learn its new clock; the
                # next datagram starts it.
                self._ready += self._to_local(self._pending)
                self._pending = []
                self._last_t = -math.inf
                self._delays.clear()
                self._backwards = self._ahead = 0
                self.resyncs += 1
        if isinstance(parsed, DropReason):
            self.drops[parsed] += 1
            return
        self._backwards = self._ahead = 0
        self._last_t = parsed[0]
        self._delays.append(arrival - parsed[0])
        self._pending.append(parsed)

    def _to_local(self, parsed: list[tuple[float, np.ndarray, float | None]]
                  ) -> list[TrackerSample]:
        """Map sender times to local ones by the least-delayed recent datagram's offset.

        The datagram whose arrival was the closest to its capture fixes the offset, so
        jitter does not enter the times.
        """
        if not parsed:
            return []
        offset = min(self._delays)
        return [TrackerSample(t + offset, p, r) for t, p, r in parsed]

    def _check(self, data: bytes, sender: str
               ) -> tuple[float, np.ndarray, float | None] | DropReason:
        if len(data) > self.config.max_bytes:
            return DropReason.OVERSIZE
        if self._allow and sender not in self._allow:
            return DropReason.SOURCE
        key = self.config.key
        signed = data.startswith(SIGNED_MAGIC)
        if key is None:
            parsed = DropReason.NO_KEY if signed else parse_datagram(data, self.config.plausible)
        elif not signed or len(data) != SIGNED_BYTES:
            return DropReason.UNSIGNED if not signed else DropReason.MALFORMED
        else:
            body = data[:SIGNED_BODY.size]
            _, sequence, t, x, y, z, radius = SIGNED_BODY.unpack(body)
            if sequence <= self._last_sequence:
                return DropReason.REPLAYED  # before the MAC: replays cost a header check
            if not hmac.compare_digest(hmac.digest(key, body, "sha256"),
                                       data[SIGNED_BODY.size:]):
                return DropReason.BAD_MAC
            self._last_sequence = sequence  # authentic: even a sample dropped below is spent
            if self._high_water is not None:
                os.pwrite(self._high_water, (sequence + 1).to_bytes(8, "little"), 0)
            values = [t, x, y, z] if radius == 0.0 else [t, x, y, z, radius]
            parsed = _checked_values(values, self.config.plausible)
        if not isinstance(parsed, DropReason) and not parsed[0] > self._last_t:
            return DropReason.NON_MONOTONIC
        return parsed

    def close(self) -> None:
        """Close the socket, and the high-water mark once it is on disk."""
        self._socket.close()
        if self._high_water is not None:
            os.fsync(self._high_water)
            os.close(self._high_water)
            self._high_water = None


# --- replay -----------------------------------------------------------------------------


class TrackerFileError(ValueError):
    """A tracker recording is malformed; the message names the file and the line."""


REPLAY_HEADERS = (("t", "x", "y", "z"), ("t", "x", "y", "z", "radius"))


def load_replay(path: Path) -> list[TrackerSample]:
    """Read a recording (header ``t,x,y,z[,radius]``); ``time`` is the recorded ``t`` s.

    Raises TrackerFileError naming the file and line of a bad header, a wrong number of
    values, a non-number, a non-finite value or a ``t`` not after the previous one.
    """
    rows = read_numeric_csv(path, REPLAY_HEADERS, TrackerFileError)
    samples: list[TrackerSample] = []
    for line, values in rows:
        if samples and values[0] <= samples[-1].time:
            raise TrackerFileError(f"{path}:{line}: t = {values[0]} is not after the previous "
                                   f"t = {samples[-1].time}; sort the file by time")
        radius = values[4] if len(values) == 5 else None
        samples.append(TrackerSample(values[0], np.array(values[1:4]), radius))
    if not samples:
        raise TrackerFileError(f"{path}: no samples after the header")
    return samples


class ReplayFeed(TrackerFeed):
    """Replays recorded samples in real time from the first poll (see ``load_replay``).

    Samples outside ``plausible`` (the ranges UDP datagrams are held to: a sphere 1 km
    away, a negative or 1 m radius) are dropped and counted (``drops``) at once;
    TrackerFileError when none is left.
    """

    def __init__(self, samples: Sequence[TrackerSample],
                 plausible: Plausible | None = None) -> None:
        super().__init__()
        plausible = plausible or Plausible()
        self._samples = [s for s in samples if plausible.contains(s.position, s.radius)]
        if len(self._samples) < len(samples):
            self.drops[DropReason.OUT_OF_RANGE] += len(samples) - len(self._samples)
        if samples and not self._samples:
            raise TrackerFileError(f"replay: all {len(samples)} samples are outside the "
                                   f"plausible ranges {plausible}; check the file's units "
                                   "(m, rig frame)")
        self._next = 0
        self._start: float | None = None

    @property
    def finished(self) -> bool:
        """Return whether every sample has been returned."""
        return self._next >= len(self._samples)

    def poll(self, now: float) -> list[TrackerSample]:
        """Return the samples whose offset from the first is due by ``now``, re-timed."""
        if self._start is None:
            self._start = now
        origin = self._samples[0].time
        out = []
        while not self.finished and self._samples[self._next].time - origin <= now - self._start:
            sample = self._samples[self._next]
            out.append(TrackerSample(self._start + sample.time - origin, sample.position,
                                     sample.radius))
            self._next += 1
        self.accepted += len(out)
        return out


# --- simulated tracker ------------------------------------------------------------------


@dataclass(frozen=True)
class TrackerImperfections:
    """How a simulated tracker differs from the truth.

    ``rate_hz``: samples per second. ``noise_m``: standard deviation of the Gaussian noise
    per axis, m. ``latency_s``: capture-to-arrival delay, s. ``dropout``: probability that a
    sample is lost.
    """

    rate_hz: float = 100.0
    noise_m: float = 0.003
    latency_s: float = 0.02
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if not (self.rate_hz > 0 and self.noise_m >= 0 and self.latency_s >= 0
                and 0 <= self.dropout < 1):
            raise ValueError(f"tracker imperfections {self}: need rate_hz > 0, noise_m >= 0, "
                             "latency_s >= 0 and 0 <= dropout < 1")


class CorruptedFeed(TrackerFeed):
    """Samples of ``truth`` as a real tracker would deliver them.

    ``truth(t)`` returns the true sphere centre (3,) m at monotonic time ``t`` s, or None
    when there is no sphere in view. Captures happen every ``1 / rate_hz`` s from ``start``;
    each arrives ``latency_s`` later with noise added, unless dropped.
    """

    def __init__(self, truth: Callable[[float], np.ndarray | None],
                 imperfections: TrackerImperfections, rng: np.random.Generator,
                 start: float, radius: float | None = None) -> None:
        super().__init__()
        self.truth = truth
        self.imperfections = imperfections
        self._rng = rng
        self._start = start
        self._radius = radius
        self._k = 0

    def poll(self, now: float) -> list[TrackerSample]:
        """Return the samples that arrived by ``now``."""
        spec = self.imperfections
        out = []
        while (capture := self._start + self._k / spec.rate_hz) + spec.latency_s <= now:
            self._k += 1
            position = self.truth(capture)
            if position is None or self._rng.random() < spec.dropout:
                continue
            noisy = np.asarray(position, dtype=float) + self._rng.normal(0.0, spec.noise_m, 3)
            out.append(TrackerSample(capture + spec.latency_s, noisy, self._radius))
        self.accepted += len(out)
        return out


def landing_time(throw: Throw) -> float:
    """Return the flight time s until ``throw``'s sphere touches the ground (free flight)."""
    g = -float(GRAVITY[2])
    z0, vz = throw.position[2] - throw.radius, throw.velocity[2]
    return (vz + math.sqrt(max(vz * vz + 2 * g * z0, 0.0))) / g


def ballistic_truth(throw: Throw, launch_time: float) -> Callable[[float], np.ndarray | None]:
    """Return the true centre (3,) m at time t of ``throw`` launched at ``launch_time`` s.

    The sphere flies freely (no rig, no air drag) until it touches the ground; before
    launch and after landing there is no sphere (None).
    """
    p0, v0 = np.array(throw.position), np.array(throw.velocity)
    flight = landing_time(throw)

    def truth(t: float) -> np.ndarray | None:
        tau = t - launch_time
        if not 0 <= tau <= flight:
            return None
        return p0 + v0 * tau + 0.5 * GRAVITY * tau**2

    return truth


class ThrowSchedule:
    """The simulated thrower: throws launched one after another, as a truth for the feed.

    The first throw leaves at ``start`` s; each next one ``pause_s`` after the previous
    sphere landed. Queries must come in non-decreasing time (as ``CorruptedFeed`` makes
    them); the throws iterable may be endless (e.g. a sampler). Before contact with the
    rig the twin's free sphere follows the same parabola, so this truth serves the sim
    backend as well as the hardware one. ``launched`` lists ``(launch_time, throw)``.
    """

    def __init__(self, throws: Iterable[Throw], start: float, pause_s: float = 1.0) -> None:
        if not pause_s > 0:
            raise ValueError(f"throw schedule: pause_s = {pause_s} s; give a positive pause")
        self._throws = iter(throws)
        self.pause_s = pause_s
        self.launched: list[tuple[float, Throw]] = []
        self._next_launch = start
        self._truth: Callable[[float], np.ndarray | None] = lambda t: None
        self.finished = False

    def position(self, t: float) -> np.ndarray | None:
        """Return the true sphere centre (3,) m at ``t`` s, or None between throws."""
        while not self.finished and t >= self._next_launch:
            throw = next(self._throws, None)
            if throw is None:
                self.finished = True
                break
            launch = self._next_launch
            self.launched.append((launch, throw))
            self._truth = ballistic_truth(throw, launch)
            self._next_launch = launch + landing_time(throw) + self.pause_s
        return self._truth(t)
