"""The rig's Dynamixel bus on dynamixel-sdk: connect, configure, torque, per-tick I/O.

Everything goes through the SDK's ``PortHandler``, ``Protocol2PacketHandler``,
``GroupSyncWrite``, ``GroupSyncRead`` (including Fast Sync Read) and ``GroupBulkRead``;
the bus adds joint names, units, typed errors and bounded, counted retries. Pass a
``port_handler`` to run the same code over another port (the emulator's, in tests).

The per-tick state read waits for its replies as long as the adapter needs, not longer:
the SDK's packet timeout is the bytes on the wire plus ``2 * LATENCY_TIMER + 2`` ms with
``LATENCY_TIMER`` fixed at 16 ms (``dynamixel_sdk.port_handler.setPacketTimeout``), 34 ms
of waiting for every reply that does not come, whatever the adapter. The bus uses the
same formula with the latency it has: the kernel's latency timer of the port where it
shows one, or the longest the pings at connect took beyond their bytes, whichever is larger,
and ``HOST_JITTER_MS`` more, for the first byte of the replies. Once that came, the rest
are waited for as long as their bytes, Return Delay Times and the latency need, without
the jitter: so a servo that stays silent among others that answer fails a try in a few ms,
and the retries fill the fault timeout instead of three long waits overrunning it.
"""

from __future__ import annotations

import functools
import termios
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np
import serial
from dynamixel_sdk import (
    BROADCAST_ID,
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupBulkRead,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)
from dynamixel_sdk.port_handler import LATENCY_TIMER

from hil.dynamixel.config import FirmwareConfig, ServoConfig
from hil.dynamixel.control_table import (
    ALERT_BIT,
    BUS_WATCHDOG_UNIT_MS,
    MODELS_BY_NUMBER,
    Reg,
    Register,
)
from hil.dynamixel.errors import (
    CommTimeoutError,
    CorruptPacketError,
    HardwareAlertError,
    PortError,
    PortLostError,
    ServoMismatchError,
    StatusPacketError,
    TransferError,
    VerifyError,
)
from hil.dynamixel.latency import latency_timer_ms
from hil.dynamixel.units import (
    rad_to_ticks,
    ticks_to_rad,
    to_signed,
    to_unsigned,
    velocity_units_to_rad_s,
)

# Present Velocity (128, 4 bytes) and Present Position (132, 4 bytes) are adjacent, so
# one read of 8 bytes from 128 gets both.
STATE_ADDRESS = 128
STATE_LENGTH = 8
GOAL_ADDRESS = 116
GOAL_LENGTH = 4
# Bytes of the packets (Protocol 2.0): a ping and its status; a (fast) sync read of
# STATE_LENGTH bytes from n servos is SYNC_READ_BYTES + n bytes, answered by n status
# packets of STATUS_BYTES + STATE_LENGTH, or by one packet of FAST_HEADER_BYTES plus
# STATE_LENGTH + 4 (error, ID, CRC) a servo.
PING_BYTES = 10
PING_STATUS_BYTES = 14
SYNC_READ_BYTES = 14
STATUS_BYTES = 11
FAST_HEADER_BYTES = 8
SDK_SLACK_MS = 2.0
"""The SDK's slack over twice the latency timer in its packet timeout, ms."""
START_PATIENCE_S = 0.5
"""How long a transfer is retried while starting (from ``connect`` until the Bus Watchdog
is armed), s: nothing moves then, so a host or an emulator process starved for a moment
(three 18 ms timeouts in a row refused starts at load 7-8 on 2 cores) delays the start
instead of refusing it."""
HOST_JITTER_MS = 10.0
"""More waiting for the first byte of a read's replies, for the host's scheduling and the
far end's, ms: with the SDK's slack alone, healthy runs over the emulator's pty at load
1.3-1.5 on 2 cores timed out three reads in a row in 3 of 8 runs; with 10 ms more, none in
4. The rest of the replies are not given it again (``rest_timeout_ms``)."""
# Status error number 3: the servo saw a corrupted instruction, so sending it again helps.
_RETRYABLE_STATUS = 3


@dataclass(frozen=True)
class ServoInfo:
    """What a ping returns: ID, model number (and name if known), firmware version."""

    id: int
    model_number: int
    firmware_version: int

    @property
    def model_name(self) -> str:
        """Return the model's name, or ``unknown model N``."""
        model = MODELS_BY_NUMBER.get(self.model_number)
        return model.name if model else f"unknown model {self.model_number}"


@dataclass(frozen=True)
class BusState:
    """One read of every servo, canonical joint order.

    ``positions`` (n,) rad, ``velocities`` (n,) rad/s, ``hardware_errors`` (n,) Hardware
    Error Status per servo (0 when the Alert bit was clear), ``timestamp_ns`` from
    ``time.monotonic_ns()`` when the read completed.
    """

    positions: np.ndarray
    velocities: np.ndarray
    hardware_errors: np.ndarray
    timestamp_ns: int


@dataclass
class BusStats:
    """Counters since connect: transfers tried, retries, and what made them fail;
    ``watchdog_rearms``: Bus Watchdogs that tripped while being armed and were re-armed."""

    transfers: int = 0
    retries: int = 0
    timeouts: int = 0
    corrupt: int = 0
    status_errors: int = 0
    alerts: int = 0
    fast_fallbacks: int = 0
    watchdog_rearms: int = 0


@dataclass
class _Attempt:
    result: int
    error: int = 0
    value: Any = None
    servo_id: int | None = None


def open_port(port_handler: PortHandler, baud_rate: int) -> None:
    """Open ``port_handler`` at ``baud_rate`` bit/s; PortError naming port and fix."""
    name = port_handler.getPortName()
    try:
        opened = port_handler.openPort() and port_handler.setBaudRate(baud_rate)
    except (serial.SerialException, OSError) as exc:
        raise PortError(
            f"cannot open {name}: {exc}; check the adapter is plugged in, the path, and that "
            "you may use it (e.g. the dialout group)"
        ) from exc
    if not opened:
        raise PortError(f"cannot open {name} at {baud_rate} bit/s")


def scan(port_handler: PortHandler, baud_rates: Iterable[int]) -> dict[int, list[ServoInfo]]:
    """Broadcast-ping at each of ``baud_rates``; return the servos found per rate."""
    packet = PacketHandler(2.0)
    found: dict[int, list[ServoInfo]] = {}
    for baud in baud_rates:
        open_port(port_handler, baud)
        replies, _ = packet.broadcastPing(port_handler)
        found[baud] = [ServoInfo(i, m, fw) for i, (m, fw) in sorted(replies.items())]
    port_handler.closePort()
    return found


class DynamixelBus:
    """The configured servos on one port, addressed by joint in canonical order.

    Lifecycle: ``connect()`` (opens and checks, moves nothing) -> ``apply_config()``
    when needed -> ``set_torque(True)`` -> per tick ``write_goal_positions(q)`` and
    ``read_state()`` -> ``set_torque(False)`` -> ``close()``; a ``with`` block closes.

    ``latency_ms`` ms: the adapter latency the state read allows for (the SDK's 16 ms until
    ``connect`` measures it). ``isolated`` (n,) bool: servos ``isolate`` turned off and
    left out of the per-tick reads and writes (until the next ``connect``). ``sleep`` and
    ``clock`` (monotonic s) pace reboots and time ``persist_s``.
    """

    def __init__(
        self,
        config: FirmwareConfig,
        port_handler: PortHandler | None = None,
        sleep: Callable[[float], None] = time.sleep,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        self.port = port_handler if port_handler is not None else PortHandler(config.bus.port)
        self.packet = PacketHandler(2.0)
        self.stats = BusStats()
        self.fast_sync_read = config.bus.fast_sync_read
        self.latency_ms = float(LATENCY_TIMER)
        self.patience_s: float | None = None
        """While starting ``START_PATIENCE_S``: transfers without a ``persist_s`` of their
        own are retried for that long (``_retry``); None once the Bus Watchdog is armed."""
        self._sleep = sleep
        self._clock = clock
        self._ids = np.array(config.ids)
        self._joint_of = {s.id: s.joint for s in config.servos}
        self._lower = np.array([s.min_position_ticks for s in config.servos])
        self._upper = np.array([s.max_position_ticks for s in config.servos])
        self._ping_latencies_ms: list[float] = []
        self._include(np.zeros(len(self._ids), dtype=bool))

    def _include(self, isolated: np.ndarray) -> None:
        """Build the per-tick groups of the servos not ``isolated`` (n,) bool."""
        self.isolated = isolated
        self._active_ids = [int(i) for i in self._ids[~isolated]]
        self._goal_group = GroupSyncWrite(self.port, self.packet, GOAL_ADDRESS, GOAL_LENGTH)
        self._state_group = GroupSyncRead(self.port, self.packet, STATE_ADDRESS, STATE_LENGTH)
        for servo_id in self._active_ids:
            self._goal_group.addParam(servo_id, [0] * GOAL_LENGTH)
            self._state_group.addParam(servo_id)

    # -- lifecycle ----------------------------------------------------------------------
    def __enter__(self) -> DynamixelBus:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def connect(self, scan_for_unexpected: bool = True) -> dict[str, ServoInfo]:
        """Open the port, ping every servo and check its model; return info by joint.

        Raises ServoMismatchError naming every missing servo, wrong model and (with
        ``scan_for_unexpected``, one broadcast ping, ~0.8 s) unexpected ID. Clears a
        tripped Bus Watchdog (writes 0), which moves nothing.
        """
        open_port(self.port, self.config.bus.baud_rate)
        self.patience_s = START_PATIENCE_S
        self.stats = BusStats()
        self._include(np.zeros(len(self._ids), dtype=bool))
        self._ping_latencies_ms = []
        infos: dict[str, ServoInfo] = {}
        problems: list[str] = []
        for servo in self.config.servos:
            try:
                # Patient once one servo answered (the bus works): a wrong baud rate is
                # still named within a few tries a servo.
                info = self._ping(servo.id, persist_s=None if infos else 0.0)
            except (CommTimeoutError, CorruptPacketError):
                problems.append(
                    f"servo {servo.joint!r} (id {servo.id}): missing (no answer to ping at "
                    f"{self.config.bus.baud_rate} bit/s)"
                )
                continue
            if info.model_number != servo.model.model_number:
                problems.append(
                    f"servo {servo.joint!r} (id {servo.id}): is a {info.model_name}, the "
                    f"config says {servo.model.name}"
                )
            infos[servo.joint] = info
        if scan_for_unexpected:
            replies, _ = self.packet.broadcastPing(self.port)
            for servo_id, (model_number, _fw) in sorted(replies.items()):
                if servo_id not in self._joint_of:
                    name = ServoInfo(servo_id, model_number, 0).model_name
                    problems.append(f"servo id {servo_id}: unexpected {name} on the bus")
        if problems:
            raise ServoMismatchError(
                f"{self.port.getPortName()}: the bus does not match {self.config.servo_file}: "
                + "; ".join(problems)
            )
        if any(
            infos[s.joint].firmware_version < s.model.fast_sync_read_firmware
            for s in self.config.servos
        ):
            self.fast_sync_read = False
        # The longest: the timeout must cover the far end's jitter, not only its typical
        # latency (the emulator, a process of its own on a loaded host, answers a pty round
        # trip in 3.7 ms p50, 12 ms p99: the median let three reads in a row time out).
        measured = max(self._ping_latencies_ms)
        self.latency_ms = max(measured, latency_timer_ms(self.port.getPortName()) or 0)
        self._sync_write_register(Reg.BUS_WATCHDOG, [0] * len(self._ids))
        return infos

    def close(self) -> None:
        """Close the port (torque is left as it is)."""
        if self.port.is_open:
            self.port.closePort()

    # -- configuration ------------------------------------------------------------------
    def apply_config(self) -> None:
        """Torque off, write every EEPROM and RAM setting of the config, then verify."""
        self.set_torque(False)
        for servo in self.config.servos:
            for reg, value in (*servo.eeprom_values(self.config.bus), *servo.ram_values()):
                self.write_register(servo, reg, value)
        self.verify_config()

    def verify_config(self) -> None:
        """Read every configured setting back (one bulk read); VerifyError lists mismatches."""
        group = GroupBulkRead(self.port, self.packet)
        spans: dict[int, tuple[int, int]] = {}
        for servo in self.config.servos:
            regs = self._configured_registers(servo)
            start = min(r.address for r in regs)
            end = max(r.address + r.size for r in regs)
            spans[servo.id] = (start, end - start)
            group.addParam(servo.id, start, end - start)
        self._retry("verify (bulk read)", None, lambda: _Attempt(group.txRxPacket()))
        mismatches = []
        for servo in self.config.servos:
            expected = (*servo.eeprom_values(self.config.bus), *servo.ram_values())
            for reg_name, value in expected:
                reg = servo.model.register(reg_name)
                raw = group.getData(servo.id, reg.address, reg.size)
                got = to_signed(raw, reg.size) if reg.signed else raw
                if got != value:
                    mismatches.append(
                        f"servo {servo.joint!r} (id {servo.id}): {reg.name.value} reads {got}, "
                        f"the config says {value}"
                    )
        if mismatches:
            raise VerifyError(
                "settings differ from the config (run `hil config apply`): " + "; ".join(mismatches)
            )

    def _configured_registers(self, servo: ServoConfig) -> list[Register]:
        pairs = (*servo.eeprom_values(self.config.bus), *servo.ram_values())
        return [servo.model.register(name) for name, _ in pairs]

    # -- torque, watchdog, reboot ---------------------------------------------------------
    def set_torque(self, enabled: bool) -> None:
        """Turn every servo's torque on or off, arming or disarming the Bus Watchdog.

        On: HardwareAlertError if a servo has a latched hardware error (reboot it first);
        goals are set to the present positions (nothing jumps), the configured profile is
        written (``write_profile``), a tripped watchdog is
        cleared, torque goes on servo by servo (each confirmed), and only then is the Bus
        Watchdog armed, in one sync write, and read back in one sync read
        (``arm_watchdog``): so no transfer to other servos can race a servo's armed
        watchdog, however slow the adapter. Off: torque off, then watchdog 0.
        """
        if enabled:
            state = self.read_state()
            self.raise_for_alerts(state)
            self.write_goal_positions(state.positions)
            self.write_profile()
            for servo in self.config.servos:
                self.write_register(servo, Reg.BUS_WATCHDOG, 0)  # clears a tripped one
                self.write_register(servo, Reg.TORQUE_ENABLE, 1)
            self.arm_watchdog()
            self.patience_s = None  # started: from now on a silence is a fault
        else:
            for servo in self.config.servos:
                self.write_register(servo, Reg.TORQUE_ENABLE, 0)
                self.write_register(servo, Reg.BUS_WATCHDOG, 0)

    def write_profile(self) -> None:
        """Write every servo's configured Profile Acceleration and Velocity (two sync writes).

        A Bus Watchdog that fired leaves both at 0, no limit (e-manual, Bus Watchdog(98)
        example): cleared without this, the watchdog would let the next goal run at the
        servo's full speed and acceleration.
        """
        servos = self.config.servos
        self._sync_write_register(Reg.PROFILE_ACCELERATION,
                                  [s.profile_acceleration for s in servos])
        self._sync_write_register(Reg.PROFILE_VELOCITY, [s.profile_velocity for s in servos])

    def arm_watchdog(self, attempts: int = 3) -> None:
        """Arm every servo's Bus Watchdog in one sync write and read it back in one sync read.

        VerifyError when a servo reads something else: -1 means it tripped (the host was
        silent to it for longer than ``bus_watchdog_ms`` between the two packets: a slow
        adapter or a stalled process, not the config), which is cleared and tried again,
        up to ``attempts`` times in all; any other value means the firmware did not take
        it.
        """
        watchdog = self.config.bus.bus_watchdog_ms // BUS_WATCHDOG_UNIT_MS
        reg = self.config.servos[0].model.register(Reg.BUS_WATCHDOG)
        group = GroupSyncRead(self.port, self.packet, reg.address, reg.size)
        for servo_id in self.config.ids:
            group.addParam(servo_id)
        for _ in range(attempts):
            self._sync_write_register(Reg.BUS_WATCHDOG, [watchdog] * len(self._ids))
            self._retry("read back Bus Watchdog (sync read)", None,
                        lambda: _Attempt(group.txRxPacket()))
            tripped, wrong = [], []
            for servo in self.config.servos:
                got = to_signed(group.getData(servo.id, reg.address, reg.size), reg.size)
                if got == -1:
                    tripped.append(f"servo {servo.joint!r} (id {servo.id})")
                elif got != watchdog:
                    wrong.append(f"servo {servo.joint!r} (id {servo.id}) reads {got}")
            if not tripped:
                break
            self.stats.watchdog_rearms += 1
            self._sync_write_register(Reg.BUS_WATCHDOG, [0] * len(self._ids))  # clears it
            self.write_profile()
        ms = self.config.bus.bus_watchdog_ms
        if tripped:
            raise VerifyError(
                f"Bus Watchdog ({ms} ms) tripped while starting, {attempts} times in a row, "
                f"on {', '.join(tripped)}: "
                f"more than {ms} ms passed between two packets to it; the host or the USB "
                "adapter is too slow (set the adapter's latency timer to 1 ms, see "
                "docs/dynamixel.md, or free the CPU) and start again"
            )
        if wrong:
            raise VerifyError(
                f"Bus Watchdog should be {watchdog} ({ms} ms) after torque on: "
                f"{'; '.join(wrong)}; check the servo firmware supports the Bus Watchdog "
                "(firmware v38 or later) and run `hil config apply`"
            )

    def broadcast_torque_off(self) -> None:
        """Send one broadcast Torque Enable = 0 that every servo on the bus obeys (no reply)."""
        reg = self.config.servos[0].model.register(Reg.TORQUE_ENABLE)
        self._retry("broadcast torque off", None, lambda: _Attempt(
            self.packet.write1ByteTxOnly(self.port, BROADCAST_ID, reg.address, 0)))

    def reboot(self, servo_id: int, wait_s: float = 2.0) -> ServoInfo:
        """Reboot servo ``servo_id`` (clears a hardware error) and wait until it answers."""
        joint = self._joint_of.get(servo_id)

        def attempt() -> _Attempt:
            result, error = self.packet.reboot(self.port, servo_id)
            return _Attempt(result, error, servo_id=servo_id)

        self._retry("reboot", servo_id, attempt)
        deadline = time.monotonic() + wait_s
        while True:
            try:
                return self._ping(servo_id)
            except (CommTimeoutError, CorruptPacketError):
                if time.monotonic() > deadline:
                    raise CommTimeoutError(
                        joint, servo_id, f"did not answer within {wait_s} s of reboot"
                    ) from None
                self._sleep(0.05)

    def read_hardware_errors(self) -> dict[str, int]:
        """Return Hardware Error Status (70) of every servo, by joint."""
        return {
            s.joint: self.read_register(s, Reg.HARDWARE_ERROR_STATUS) for s in self.config.servos
        }

    # -- per tick -----------------------------------------------------------------------
    def write_goal_positions(self, positions: np.ndarray,
                             persist_s: float | None = None) -> np.ndarray:
        """Send goal positions (n,) rad, canonical order, in one sync write.

        Goals are rounded to ticks and clamped to each servo's position limits (the
        firmware refuses a goal beyond them, and a sync write has no reply to say so: the
        servo would keep its old goal); returns the goals sent, (n,) rad. Isolated servos get
        none. ValueError for a wrong shape or a non-finite value: nothing is sent.
        ``persist_s``: see ``_retry``.
        """
        goals = np.asarray(positions, dtype=float)
        if goals.shape != self._ids.shape or not np.all(np.isfinite(goals)):
            raise ValueError(
                f"goal positions must be {self._ids.shape[0]} finite angles (rad) in the "
                f"order {', '.join(self.config.joint_names)}; got {positions!r}"
            )
        ticks = np.clip(rad_to_ticks(goals), self._lower, self._upper)
        for servo_id, value in zip(self._ids[~self.isolated], ticks[~self.isolated],
                                   strict=True):
            self._goal_group.changeParam(int(servo_id), list(int(value).to_bytes(4, "little")))
        if self._active_ids:
            self._retry("goal sync write", None, lambda: _Attempt(self._goal_group.txPacket()),
                        persist_s)
        return ticks_to_rad(ticks.astype(float))

    def read_state(self, persist_s: float | None = None) -> BusState:
        """Read present position and velocity of every servo in one (fast) sync read.

        A servo whose status carries the Alert bit has its Hardware Error Status read as
        well (one more transfer, only then). After a failed fast read the retries are plain
        sync reads, which name the servo that does not answer. Each waits
        ``reply_timeout_ms`` for the first of its replies, then ``rest_timeout_ms`` for the
        rest. Isolated servos are not read: NaN position and velocity. ``persist_s``: see
        ``_retry``.
        """
        data: dict[int, bytes] = {}
        errors: dict[int, int] = {}
        if self._active_ids:
            # The fast read on the first try only: after it failed, the retries are plain
            # reads, which name a silent servo, each try one wait, not a fast and a plain.
            first = [True]

            def attempt() -> _Attempt:
                fast, first[0] = self.fast_sync_read and first[0], False
                return self._read_once(fast, fallback=self.config.bus.retries == 0)

            data, errors = self._retry("state read", None, attempt, persist_s)
        positions = np.full(len(self._ids), np.nan)
        velocities = np.full(len(self._ids), np.nan)
        hardware = np.zeros(len(self._ids), dtype=np.int64)
        for i, servo in enumerate(self.config.servos):
            if self.isolated[i]:
                continue
            raw = data[servo.id]
            velocities[i] = to_signed(int.from_bytes(raw[0:4], "little"), 4)
            positions[i] = to_signed(int.from_bytes(raw[4:8], "little"), 4)
            if errors[servo.id] & ALERT_BIT:
                self.stats.alerts += 1
                hardware[i] = self.read_register(servo, Reg.HARDWARE_ERROR_STATUS)
        return BusState(
            positions=ticks_to_rad(positions),
            velocities=velocity_units_to_rad_s(velocities),
            hardware_errors=hardware,
            timestamp_ns=time.monotonic_ns(),
        )

    def reply_timeout_ms(self, request_bytes: int, reply_bytes: int) -> float:
        """Return how long a read waits for the first of its replies, ms, from the end of
        the request.

        The SDK's packet timeout with the measured ``latency_ms`` for its fixed 16 ms: the
        request's and replies' bytes on the wire, twice the latency (a reply can straddle
        two runs of an FTDI latency timer) and 2 ms, plus each replying servo's Return
        Delay Time and ``HOST_JITTER_MS``.
        """
        wire_ms = self.port.tx_time_per_byte * (request_bytes + reply_bytes)
        delay_ms = len(self._active_ids) * self.config.bus.return_delay_time_us / 1000
        return wire_ms + delay_ms + 2 * self.latency_ms + SDK_SLACK_MS + HOST_JITTER_MS

    def rest_timeout_ms(self, reply_bytes: int, servos: int) -> float:
        """Return how long a read waits for the rest of its replies once their first byte
        came, ms: ``reply_bytes`` still to come from ``servos`` servos.

        Their bytes on the wire and Return Delay Times, twice the latency and the SDK's 2
        ms, without ``HOST_JITTER_MS``: once the first servo answered, the others answer
        one after another at the wire's pace (a fast read's replies are one packet); a
        host held up meanwhile finds the bytes waiting (``_receive``). So a servo that does
        not answer among others that do is given up on after a few ms, not after the whole
        read's wait.
        """
        wire_ms = self.port.tx_time_per_byte * reply_bytes
        delay_ms = servos * self.config.bus.return_delay_time_us / 1000
        return wire_ms + delay_ms + 2 * self.latency_ms + SDK_SLACK_MS

    def isolate(self, servo_id: int) -> None:
        """Turn torque off on servo ``servo_id`` at once and leave it out from now on.

        One sync write of Torque Enable = 0 to that servo alone: a sync write has no status
        packet (e-manual, Protocol 2.0: only Ping, Sync Read and Bulk Read answer the
        broadcast ID), so a servo that hears but no longer answers obeys it, nothing waits
        for a reply that will not come, and the others keep their torque. From then on the
        per-tick reads and writes skip it (``isolated``) until the next ``connect``.
        """
        index = self.config.ids.index(servo_id)
        self._sync_write_register(Reg.TORQUE_ENABLE, [0], ids=[servo_id])
        isolated = self.isolated.copy()
        isolated[index] = True
        self._include(isolated)

    def raise_for_alerts(self, state: BusState) -> None:
        """Raise HardwareAlertError for the first servo of ``state`` with a hardware error."""
        for servo, bits in zip(self.config.servos, state.hardware_errors, strict=True):
            if bits:
                raise HardwareAlertError(servo.joint, servo.id, int(bits))

    def _read_once(self, fast: bool, fallback: bool) -> _Attempt:
        """One try of the state read: the fast sync read if ``fast``, else (or after it
        failed, with ``fallback``) the plain sync read."""
        # The SDK's GroupSyncRead sends the request, but its receive side drops each
        # servo's error byte, where the Alert bit arrives; so the replies are taken with
        # the packet handler's own readRx / fastSyncReadRx.
        # The SDK sets its own packet timeout in the request's Tx; each is replaced here,
        # before the replies are waited for (see the module docstring).
        n = len(self._active_ids)
        request = SYNC_READ_BYTES + n
        if fast:
            reply = FAST_HEADER_BYTES + (STATE_LENGTH + 4) * n
            result = self._state_group.fastSyncReadTxPacket()
            if result == COMM_SUCCESS:
                result = self._first_reply(self.reply_timeout_ms(request, reply))
            if result == COMM_SUCCESS:
                timeout_ms = self.rest_timeout_ms(reply, n)
                self.port.setPacketTimeoutMillis(timeout_ms)
                raw, result, _ = self._receive(timeout_ms, lambda: self.packet.fastSyncReadRx(
                    self.port, BROADCAST_ID, (STATE_LENGTH + 4) * n))
            if result == COMM_SUCCESS:
                return self._parse_fast(bytes(raw))
            self.stats.fast_fallbacks += 1
            if not fallback:
                return _Attempt(result)
        status = STATUS_BYTES + STATE_LENGTH
        result = self._state_group.txPacket()
        if result != COMM_SUCCESS:
            return _Attempt(result)
        result = self._first_reply(self.reply_timeout_ms(request, status * n))
        if result != COMM_SUCCESS:
            return _Attempt(result, servo_id=self._active_ids[0])
        data: dict[int, bytes] = {}
        errors: dict[int, int] = {}
        for index, servo_id in enumerate(self._active_ids):
            # This servo's reply and the ones after it are still to come, one after another.
            timeout_ms = self.rest_timeout_ms(status * (n - index), n - index)
            self.port.setPacketTimeoutMillis(timeout_ms)
            raw, result, error = self._receive(timeout_ms, functools.partial(
                self.packet.readRx, self.port, servo_id, STATE_LENGTH))
            if result == COMM_SUCCESS:
                data[servo_id], errors[servo_id] = bytes(raw), error
                if error & ~ALERT_BIT:
                    return _Attempt(result, error, servo_id=servo_id)
            else:
                return _Attempt(result, servo_id=servo_id)
        return _Attempt(result, value=(data, errors))

    def _first_reply(self, timeout_ms: float) -> int:
        """Wait up to ``timeout_ms`` ms for the first byte of a read's replies; return
        COMM_SUCCESS once it is in the port, COMM_RX_TIMEOUT if none came (the port then
        free again, as the SDK's receive, not called, would have left it)."""
        self.port.setPacketTimeoutMillis(timeout_ms)
        while not self.port.getBytesAvailable():
            # A host held up between the two calls finds the byte that came meanwhile.
            if self.port.isPacketTimeout() and not self.port.getBytesAvailable():
                # The request's Tx set the SDK's busy flag and only a receive clears it:
                # left set, every retry failed with "Port is in use!".
                self.port.is_using = False
                return COMM_RX_TIMEOUT
        return COMM_SUCCESS

    def _receive(self, timeout_ms: float, receive: Callable[[], tuple[Any, int, int]]
                 ) -> tuple[Any, int, int]:
        """Return ``receive()`` (an SDK receive: data, result, error), taken once more when
        it timed out with bytes waiting, with a new packet timeout of ``timeout_ms`` ms.

        The SDK reads the port, then looks at its timeout: a host held up between the two
        (a loaded CPU: 7% of the reads at 2 ms of slack, load 3 on 2 cores) gives up on a
        reply that arrived meanwhile. Those bytes are still in the port; only a reply that
        has not come is a timeout.
        """
        raw, result, error = receive()
        if result == COMM_RX_TIMEOUT and self.port.getBytesAvailable():
            self.port.setPacketTimeoutMillis(timeout_ms)
            raw, result, error = receive()
        return raw, result, error

    def _parse_fast(self, raw: bytes) -> _Attempt:
        data: dict[int, bytes] = {}
        errors: dict[int, int] = {}
        block = STATE_LENGTH + 4  # error, id, data, CRC
        n = len(self._active_ids)
        if len(raw) < block * n:
            # The SDK can report success with too little data (a stale or cut reply).
            return _Attempt(COMM_RX_CORRUPT)
        for k in range(n):
            error, servo_id = raw[k * block], raw[k * block + 1]
            if servo_id not in self._active_ids:
                return _Attempt(COMM_RX_CORRUPT)
            data[servo_id] = raw[k * block + 2 : k * block + 2 + STATE_LENGTH]
            errors[servo_id] = error
            if error & ~ALERT_BIT:
                return _Attempt(COMM_SUCCESS, error, servo_id=servo_id)
        if len(data) != n:
            return _Attempt(COMM_RX_CORRUPT)
        return _Attempt(COMM_SUCCESS, value=(data, errors))

    # -- single registers ---------------------------------------------------------------
    def write_register(self, servo: ServoConfig, name: Reg, value: int) -> None:
        """Write ``value`` (register units) to register ``name`` of ``servo``; check status."""
        reg = servo.model.register(name)
        writer = {
            1: self.packet.write1ByteTxRx,
            2: self.packet.write2ByteTxRx,
            4: self.packet.write4ByteTxRx,
        }[reg.size]
        encoded = to_unsigned(value, reg.size)

        def attempt() -> _Attempt:
            result, error = writer(self.port, servo.id, reg.address, encoded)
            return _Attempt(result, error, servo_id=servo.id)

        self._retry(f"write {reg.name.value} = {value}", servo.id, attempt)

    def read_register(self, servo: ServoConfig, name: Reg) -> int:
        """Return register ``name`` of ``servo`` (signed where the register is)."""
        return self._read(servo.id, servo.model.register(name))

    def _read(self, servo_id: int, reg: Register) -> int:
        reader = {
            1: self.packet.read1ByteTxRx,
            2: self.packet.read2ByteTxRx,
            4: self.packet.read4ByteTxRx,
        }[reg.size]

        def attempt() -> _Attempt:
            value, result, error = reader(self.port, servo_id, reg.address)
            return _Attempt(result, error, value=value, servo_id=servo_id)

        raw = self._retry(f"read {reg.name.value}", servo_id, attempt)
        return to_signed(raw, reg.size) if reg.signed else raw

    def _sync_write_register(self, name: Reg, values: Sequence[int],
                             ids: Sequence[int] | None = None) -> None:
        """Write one register of every servo (or of ``ids``) in one sync write (no replies)."""
        reg = self.config.servos[0].model.register(name)
        group = GroupSyncWrite(self.port, self.packet, reg.address, reg.size)
        for servo_id, value in zip(self.config.ids if ids is None else ids, values,
                                   strict=True):
            group.addParam(
                servo_id, list(to_unsigned(value, reg.size).to_bytes(reg.size, "little"))
            )
        self._retry(f"sync write {reg.name.value}", None, lambda: _Attempt(group.txPacket()))

    def _ping(self, servo_id: int, persist_s: float | None = None) -> ServoInfo:
        """Ping ``servo_id`` and read its firmware version; note how late the reply was
        (``persist_s``: see ``_retry``)."""
        def attempt() -> _Attempt:
            start = time.perf_counter()
            model, result, error = self.packet.ping(self.port, servo_id)
            if result == COMM_SUCCESS:
                # Beyond its bytes: the adapter's latency (and the host's, the emulator's).
                wire_ms = self.port.tx_time_per_byte * (PING_BYTES + PING_STATUS_BYTES)
                self._ping_latencies_ms.append(
                    max(0.0, (time.perf_counter() - start) * 1000 - wire_ms
                        - self.config.bus.return_delay_time_us / 1000))
            return _Attempt(result, error & ~ALERT_BIT, value=model, servo_id=servo_id)

        model_number = self._retry("ping", servo_id, attempt, persist_s)
        model = MODELS_BY_NUMBER.get(model_number)
        version = self._read(servo_id, model.register(Reg.FIRMWARE_VERSION)) if model else 0
        return ServoInfo(servo_id, model_number, version)

    # -- retries ------------------------------------------------------------------------
    def _retry(self, operation: str, servo_id: int | None, attempt: Callable[[], _Attempt],
               persist_s: float | None = None) -> Any:
        """Run ``attempt`` until it succeeds; return its value or raise typed.

        It is tried 1 + ``retries`` times (bus file), and with ``persist_s`` s for longer
        while another try, taking as long as the longest so far, still ends within
        ``persist_s`` of the first one's start: ``persist_s`` is a deadline, so a try that
        could not end by it is not begun. A state read's tries take a few ms when one servo
        among answering ones is silent or garbled, ~15 ms when none answers (1 ms latency
        timer), so a persistent fault is raised within a 50 ms ``persist_s``; with a 16 ms
        timer a try takes ~75 ms and the retries are kept: one reply held up by the host (a
        loaded CPU) is not a fault. Without a ``persist_s`` of its own a transfer persists
        for ``patience_s`` (while starting).
        """
        tries = 1 + self.config.bus.retries
        persist_s = self.patience_s if persist_s is None else persist_s
        start = self._clock()
        longest = 0.0
        number = 0
        while True:
            self.stats.transfers += 1
            if number:
                self.stats.retries += 1
            number += 1
            begun = self._clock()
            try:
                outcome = attempt()
            except (serial.SerialException, OSError, termios.error) as exc:
                # An unplugged adapter (or a closed pty) fails in the SDK's serial calls;
                # pyserial raises termios.error (EIO), OSError or SerialException.
                self.port.is_using = False
                raise PortLostError(
                    f"{self.port.getPortName()}: {operation}: the port failed "
                    f"({type(exc).__name__}: {exc}); the adapter was unplugged or lost "
                    "power (or the emulator stopped): plug it back, check `hil scan`, "
                    "and start again"
                ) from exc
            ended = self._clock()
            longest = max(longest, ended - begun)
            last = number >= tries and (persist_s is None
                                        or ended + longest - start > persist_s)
            who = outcome.servo_id if outcome.servo_id is not None else servo_id
            joint = self._joint_of.get(who) if who is not None else None
            if outcome.result == COMM_SUCCESS and not outcome.error & ~ALERT_BIT:
                return outcome.value
            if outcome.result == COMM_SUCCESS:
                self.stats.status_errors += 1
                if outcome.error & ~ALERT_BIT != _RETRYABLE_STATUS or last:
                    raise StatusPacketError(joint, who or 0, operation, outcome.error)
                continue
            if outcome.result == COMM_RX_TIMEOUT:
                self.stats.timeouts += 1
            elif outcome.result == COMM_RX_CORRUPT:
                self.stats.corrupt += 1
            if last:
                break
        cause = self.packet.getTxRxResult(outcome.result).removeprefix("[TxRxResult] ")
        where = f" after {number} tries" if number > 1 else ""
        if who is None:
            raise TransferError(f"{operation} failed{where}: {cause}")
        error_type = CorruptPacketError if outcome.result == COMM_RX_CORRUPT else CommTimeoutError
        raise error_type(joint, who, f"{operation} failed{where}: {cause}")
