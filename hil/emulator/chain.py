"""A chain of emulated servos on one bus: instructions in, status packets out.

``EmulatedChain.receive(data)`` takes the bytes a host wrote, advances the servos'
motion to the present moment of the chain's clock, carries out every complete
instruction packet and returns the replies, each with the clock time from which it may
be read (Return Delay Time and injected delays). Everything happens synchronously inside
``receive``; nothing runs in the background. Instructions: ping (and broadcast ping),
read, write, reg write, action, factory reset, reboot, clear, sync read/write, fast sync
read, bulk read/write and fast bulk read. The fast variants answer with one packet built by
all the servos in turn (each block ``error, id, data, CRC`` with the CRC running over
everything before it, the last one being the packet's CRC); like the SDK that reads it,
it is not byte-stuffed.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from hil.dynamixel.config import FirmwareConfig
from hil.dynamixel.control_table import (
    BUS_WATCHDOG_UNIT_MS,
    RETURN_DELAY_UNIT_US,
    OperatingMode,
    Reg,
)
from hil.dynamixel.units import (
    acceleration_units_to_rad_s2,
    rad_s_to_velocity_units,
    velocity_units_to_rad_s,
)
from hil.emulator.faults import REPLY_FAULTS, Fault, FaultKind
from hil.emulator.motion import IdealMotion, MotionModel, profile_step, velocity_step
from hil.emulator.mounting import Mounting
from hil.emulator.protocol import (
    BROADCAST_ID,
    HEADER,
    STATUS,
    CorruptPacket,
    ErrorNumber,
    Instruction,
    Packet,
    PacketReader,
    crc16,
    encode_status,
)
from hil.emulator.servo import EmulatedServo


@dataclass(frozen=True)
class Wire:
    """How long bytes take between the host and the servos.

    ``baud_rate`` bit/s: each byte is 10 bits on the wire (start, 8 data, stop), both
    ways. ``latency_s`` s: the USB adapter's latency timer. An FTDI chip (the U2D2's)
    holds the bytes it receives until its buffer fills (62 bytes) or the timer runs out
    with the line quiet, so a short status packet reaches the host this long after its
    last byte left the servo: 16 ms by default, 1 ms when set as ``docs/dynamixel.md``
    says (FTDI AN232B-04, "Data Throughput, Latency and Handshaking").
    """

    baud_rate: int
    latency_s: float = 0.0

    def __post_init__(self) -> None:
        if not (self.baud_rate > 0 and 0 <= self.latency_s < 1):
            raise ValueError(f"wire {self}: give a baud rate > 0 bit/s and a latency in "
                             "[0, 1) s")

    def byte_s(self, count: int) -> float:
        """Return the time ``count`` bytes take on the wire, s."""
        return count * 10 / self.baud_rate


@dataclass(frozen=True)
class Reply:
    """Bytes the chain sends back, readable from clock time ``ready_at`` (s)."""

    ready_at: float
    data: bytes


@dataclass
class _ActiveFault:
    fault: Fault
    remaining: int | None
    applied: bool = False


class EmulatedChain:
    """Servos sharing one bus, a motion model and a clock (``time.monotonic`` by default).

    The motion model's arrays follow the order of ``servos`` (canonical joint order when
    built ``from_config``); it is stepped with ``dt`` of at most ``max_substep_s``.
    ``wire``: the time bytes take on the bus and through the USB adapter (None: none, the
    replies are ready after the Return Delay Time alone).
    """

    def __init__(
        self,
        servos: Sequence[EmulatedServo],
        motion: MotionModel | None = None,
        clock: Callable[[], float] = time.monotonic,
        max_substep_s: float = 0.002,
        wire: Wire | None = None,
    ) -> None:
        ids = [s.id for s in servos]
        if len(set(ids)) != len(ids):
            raise ValueError(f"duplicate servo IDs in {ids}")
        self.servos = list(servos)
        self.clock = clock
        self.max_substep_s = max_substep_s
        self.wire = wire
        self.start_time = self._time = clock()
        self._reader = PacketReader()
        self._deferred: list[Callable[[], object]] = []
        self._faults: list[_ActiveFault] = []
        self._last_heard = {id(s): self._time for s in self.servos}
        self._stuck_at: dict[int, float] = {}
        initial = np.array([s.present_rad for s in self.servos])
        self.motion: MotionModel = motion if motion is not None else IdealMotion(initial)
        self._store_motion(*self.motion.step(0.0, initial, np.zeros(len(servos), bool)))

    @classmethod
    def from_config(
        cls,
        config: FirmwareConfig,
        *,
        preconfigured: bool = True,
        motion: MotionModel | None = None,
        clock: Callable[[], float] = time.monotonic,
        firmware_version: int | None = None,
        max_substep_s: float = 0.002,
        wire: Wire | None = None,
    ) -> EmulatedChain:
        """Return a chain with one servo per configured joint, in canonical order.

        Each servo has its configured ID and baud rate; with ``preconfigured`` its EEPROM
        and RAM settings are those of the config too (as after ``hil config apply``),
        otherwise factory values (Return Delay Time 500 us, full position range).
        """
        servos = []
        for servo_config in config.servos:
            kwargs = {} if firmware_version is None else {"firmware_version": firmware_version}
            servo = EmulatedServo(
                servo_config.model, servo_config.id, config.bus.baud_rate, **kwargs
            )
            if preconfigured:
                for reg, value in servo_config.eeprom_values(config.bus):
                    servo.set(reg, value)
                for reg, value in servo_config.ram_values():
                    servo.set(reg, value)
            servo.mounting = Mounting.calibrated_for(
                servo_config.direction, servo_config.homing_offset_ticks
            )
            servo.hold()
            servos.append(servo)
        return cls(servos, motion=motion, clock=clock, max_substep_s=max_substep_s, wire=wire)

    # -- access for tests and tools ---------------------------------------------------
    def servo(self, servo_id: int) -> EmulatedServo:
        """Return the servo whose ID register is ``servo_id``."""
        for servo in self.servos:
            if servo.id == servo_id:
                return servo
        raise KeyError(f"no emulated servo has id {servo_id}")

    @property
    def elapsed_s(self) -> float:
        """Return the emulator time: seconds of the clock since the chain was made."""
        return self._time - self.start_time

    def inject(self, fault: Fault) -> None:
        """Schedule ``fault`` (its ``at_s`` counts from the chain's start)."""
        self.servo(fault.servo_id)  # KeyError for an unknown servo
        self._faults.append(_ActiveFault(fault, fault.count))

    # -- the bus ----------------------------------------------------------------------
    def receive(self, data: bytes, baud_rate: int | None = None) -> list[Reply]:
        """Process the host's ``data``; return the replies in the order they go out.

        ``baud_rate`` (bit/s) is the host's: servos set to another rate hear nothing;
        ``None`` (a pseudo-terminal has no rate) reaches every servo.
        """
        now = self.clock()
        self.advance(now)
        replies: list[Reply] = []
        # The instruction has been heard once its last byte is on the wire.
        heard = now + (self.wire.byte_s(len(data)) if self.wire is not None else 0.0)
        for packet in self._reader.feed(data):
            listening = [
                s
                for s in self.servos
                if not self._active(s, FaultKind.MISSING)
                and (baud_rate is None or s.baud_rate == baud_rate)
            ]
            replies.extend(self._timed(heard, self._dispatch(packet, listening)))
            for deferred in self._deferred:
                deferred()
            self._deferred.clear()
        return replies

    def _dispatch(
        self, packet: Packet | CorruptPacket, listening: list[EmulatedServo]
    ) -> list[tuple[EmulatedServo, bytes]]:
        by_id = {s.id: s for s in listening}
        if isinstance(packet, CorruptPacket):
            target = by_id.get(packet.id)
            if target is None:
                return []
            return [(target, encode_status(target.id, target.error_byte(ErrorNumber.CRC)))]
        if packet.id == BROADCAST_ID:
            return self._broadcast(packet, listening, by_id)
        servo = by_id.get(packet.id)
        if servo is None:
            return []
        self._heard([servo])
        return self._unicast(servo, packet)

    def _unicast(self, servo: EmulatedServo, packet: Packet) -> list[tuple[EmulatedServo, bytes]]:
        inst, params = packet.instruction, packet.params
        level = servo.get(Reg.STATUS_RETURN_LEVEL)
        if inst == Instruction.PING:
            data = servo.model.model_number.to_bytes(2, "little") + bytes((servo.firmware_version,))
            return [(servo, encode_status(servo.id, servo.error_byte(), data))]
        if inst == Instruction.READ and len(params) == 4:
            error, data = servo.read(_word(params, 0), _word(params, 2))
            if level < 1:
                return []
            return [(servo, encode_status(servo.id, servo.error_byte(error), data))]
        if inst == Instruction.WRITE and len(params) > 2:
            error = servo.write(_word(params, 0), params[2:])
        elif inst == Instruction.REG_WRITE and len(params) > 2:
            error = servo.reg_write(_word(params, 0), params[2:])
        elif inst == Instruction.ACTION:
            error = servo.action()
        elif inst == Instruction.REBOOT:
            # The servo answers first (with its old state and timing), then restarts.
            self._deferred.append(servo.reboot)
            error = ErrorNumber.NONE
        elif inst == Instruction.CLEAR:
            error = servo.clear(params)
        elif inst == Instruction.FACTORY_RESET and len(params) == 1:
            error = servo.check_factory_reset(params[0])
            if error is ErrorNumber.NONE:
                self._deferred.append(functools.partial(servo.factory_reset, params[0]))
        elif inst in (Instruction.READ, Instruction.WRITE, Instruction.REG_WRITE):
            error = ErrorNumber.DATA_LENGTH
        else:
            error = ErrorNumber.INSTRUCTION
        if level < 2:
            return []
        return [(servo, encode_status(servo.id, servo.error_byte(error)))]

    def _broadcast(
        self, packet: Packet, listening: list[EmulatedServo], by_id: dict[int, EmulatedServo]
    ) -> list[tuple[EmulatedServo, bytes]]:
        inst, params = packet.instruction, packet.params
        if inst == Instruction.PING:
            self._heard(listening)
            ordered = sorted(listening, key=lambda s: s.id)
            return [reply for s in ordered for reply in self._unicast(s, packet)]
        if inst in _BROADCAST_COMMANDS:
            self._heard(listening)
            for servo in listening:
                self._unicast(servo, packet)
            return []
        if inst in _FAST_READS and any(
            s.firmware_version < s.model.fast_sync_read_firmware for s in listening
        ):
            return []  # older firmware does not know the instruction (and cannot say so)
        if inst in (Instruction.SYNC_READ, Instruction.FAST_SYNC_READ) and len(params) > 4:
            address, length = _word(params, 0), _word(params, 2)
            items = [(by_id.get(i), address, length) for i in params[4:]]
            return self._read_many(items, fast=inst == Instruction.FAST_SYNC_READ)
        if inst in (Instruction.BULK_READ, Instruction.FAST_BULK_READ) and len(params) % 5 == 0:
            items = [
                (by_id.get(params[k]), _word(params, k + 1), _word(params, k + 3))
                for k in range(0, len(params), 5)
            ]
            return self._read_many(items, fast=inst == Instruction.FAST_BULK_READ)
        if inst == Instruction.SYNC_WRITE and len(params) > 4:
            address, length = _word(params, 0), _word(params, 2)
            for k in range(4, len(params) - length, length + 1):
                self._write_listed(by_id.get(params[k]), address, params[k + 1 : k + 1 + length])
        elif inst == Instruction.BULK_WRITE:
            k = 0
            while k + 5 <= len(params):
                length = _word(params, k + 3)
                data = params[k + 5 : k + 5 + length]
                self._write_listed(by_id.get(params[k]), _word(params, k + 1), data)
                k += 5 + length
        return []

    def _write_listed(self, servo: EmulatedServo | None, address: int, data: bytes) -> None:
        if servo is not None:
            self._heard([servo])
            servo.write(address, data)

    def _read_many(
        self, items: list[tuple[EmulatedServo | None, int, int]], fast: bool
    ) -> list[tuple[EmulatedServo, bytes]]:
        """Answer a sync/bulk read: one status per servo, or one packet if ``fast``."""
        self._heard([s for s, _, _ in items if s is not None])
        if not fast:
            replies = []
            for servo, address, length in items:
                if servo is None:
                    continue  # a missing servo leaves a gap; the others still answer
                error, data = servo.read(address, length)
                replies.append((servo, encode_status(servo.id, servo.error_byte(error), data)))
            return replies
        total = 1 + sum(length + 4 for _, _, length in items)
        stream = bytearray(HEADER + bytes((BROADCAST_ID, total & 0xFF, total >> 8, STATUS)))
        spans: list[tuple[EmulatedServo, int, int]] = []
        for servo, address, length in items:
            if servo is None:
                break  # the servos after a missing one never get their turn
            error, data = servo.read(address, length)
            start = len(stream)
            stream += bytes((servo.error_byte(error), servo.id)) + data.ljust(length, b"\0")
            crc = crc16(stream)
            stream += bytes((crc & 0xFF, crc >> 8))
            spans.append((servo, start, len(stream)))
        if not spans:
            return []
        # Faults of each servo act on its own block of the shared packet.
        first = spans[0][0]
        data_out = bytes(stream[: spans[0][1]])
        for servo, start, end in spans:
            block = self._apply_reply_faults(servo, bytes(stream[start:end]), data_start=2)
            if block is None:
                break
            data_out += block
        return [(first, data_out)]

    # -- timing and faults ------------------------------------------------------------
    def _timed(self, now: float, replies: Iterable[tuple[EmulatedServo, bytes]]) -> list[Reply]:
        out = []
        at = now
        for servo, data in replies:
            at += servo.get(Reg.RETURN_DELAY_TIME) * RETURN_DELAY_UNIT_US * 1e-6
            faulted = data if data[4] == BROADCAST_ID else self._apply_reply_faults(servo, data)
            if faulted is None:
                continue
            delay = self._take(servo, FaultKind.DELAY_REPLY)
            at += delay.fault.delay_s if delay is not None else 0.0
            ready = at
            if self.wire is not None:
                # Replies follow one another on the wire; each waits in the adapter for
                # its latency timer.
                at += self.wire.byte_s(len(faulted))
                ready = at + self.wire.latency_s
            out.append(Reply(ready, faulted))
        return out

    def _apply_reply_faults(
        self, servo: EmulatedServo, data: bytes, data_start: int = 9
    ) -> bytes | None:
        """Return ``data`` as the servo's faults leave it (None: dropped)."""
        if self._take(servo, FaultKind.DROP_REPLY) is not None:
            return None
        out = bytearray(data)
        if self._take(servo, FaultKind.GARBLE_BYTE) is not None:
            out[min(data_start, len(out) - 3)] ^= 0x5A
        if self._take(servo, FaultKind.CORRUPT_CRC) is not None:
            out[-1] ^= 0xFF
        return bytes(out)

    def _active(self, servo: EmulatedServo, kind: FaultKind) -> _ActiveFault | None:
        for active in self._faults:
            fault = active.fault
            if (
                fault.kind is kind
                and fault.servo_id == servo.id
                and self.elapsed_s >= fault.at_s
                and active.remaining != 0
            ):
                return active
        return None

    def _take(self, servo: EmulatedServo, kind: FaultKind) -> _ActiveFault | None:
        active = self._active(servo, kind)
        if active is not None and kind in REPLY_FAULTS and active.remaining is not None:
            active.remaining -= 1
        return active

    def _heard(self, servos: Iterable[EmulatedServo]) -> None:
        for servo in servos:
            self._last_heard[id(servo)] = self._time

    # -- motion -----------------------------------------------------------------------
    def advance(self, now: float) -> None:
        """Move every servo from the last moment to ``now`` (clock s), firing due events."""
        while self._time < now:
            event_at, event = self._next_event(now)
            self._integrate(event_at)
            if event is not None:
                event()

    def _next_event(self, until: float) -> tuple[float, Callable[[], None] | None]:
        best: tuple[float, Callable[[], None] | None] = (until, None)
        for active in self._faults:
            fault = active.fault
            at = self.start_time + fault.at_s
            if active.applied or fault.kind not in (FaultKind.HARDWARE_ERROR, FaultKind.STUCK):
                continue
            if at <= best[0]:
                best = (max(at, self._time), functools.partial(self._apply_fault, active))
        for servo in self.servos:
            # e-manual, Bus Watchdog (98): it "monitors the communication interval (time)
            # between the controller and DYNAMIXEL when Torque Enable(64) is '1'", the
            # communication being "all the Instruction Packet[s]" (here: those that
            # address the servo, its ID or a broadcast it obeys).
            watchdog = servo.get(Reg.BUS_WATCHDOG)
            if watchdog > 0 and servo.torque_enabled:
                at = self._last_heard[id(servo)] + watchdog * BUS_WATCHDOG_UNIT_MS * 1e-3
                if at <= best[0]:
                    best = (max(at, self._time), servo.trip_watchdog)
        return best

    def _apply_fault(self, active: _ActiveFault) -> None:
        active.applied = True
        servo = self.servo(active.fault.servo_id)
        if active.fault.kind is FaultKind.HARDWARE_ERROR:
            servo.latch_hardware_error(active.fault.hardware_error)
        else:
            self._stuck_at[id(servo)] = servo.present_rad

    def _integrate(self, until: float) -> None:
        span = until - self._time
        if span <= 0:
            return
        servos = self.servos
        driven = np.array([s.driven for s in servos])
        goals = np.array([s.joint_rad(s.get(Reg.GOAL_POSITION)) for s in servos])
        # Velocity Control Mode follows Goal Velocity under Profile Acceleration (e-manual,
        # Goal Velocity(104)); the position modes follow Goal Position.
        velocity_mode = np.array([s.operating_mode == OperatingMode.VELOCITY for s in servos])
        goal_velocities = velocity_units_to_rad_s(
            np.array([s.register_velocity_sign() * s.get(Reg.GOAL_VELOCITY) for s in servos],
                     float)
        )
        limit = np.array([s.get(Reg.VELOCITY_LIMIT) for s in servos], float)
        profile = np.array([s.get(Reg.PROFILE_VELOCITY) for s in servos], float)
        accel = np.array([s.get(Reg.PROFILE_ACCELERATION) for s in servos], float)
        inf = np.inf
        max_velocity = velocity_units_to_rad_s(
            np.minimum(np.where(profile > 0, profile, inf), np.where(limit > 0, limit, inf))
        )
        max_acceleration = np.where(accel > 0, acceleration_units_to_rad_s2(accel), inf)
        trajectory = np.array([s.trajectory_rad for s in servos])
        velocity = np.array([s.trajectory_velocity for s in servos])
        steps = max(1, math.ceil(span / self.max_substep_s - 1e-9))
        dt = span / steps
        for _ in range(steps):
            by_position = profile_step(
                trajectory, velocity, goals, max_velocity, max_acceleration, dt
            )
            by_velocity = velocity_step(trajectory, velocity, goal_velocities,
                                        max_acceleration, dt)
            trajectory = np.where(velocity_mode, by_velocity[0], by_position[0])
            velocity = np.where(velocity_mode, by_velocity[1], by_position[1])
            positions, velocities = self.motion.step(dt, trajectory, driven)
        for servo, traj, vel in zip(servos, trajectory, velocity, strict=True):
            servo.trajectory_rad, servo.trajectory_velocity = float(traj), float(vel)
        self._time = until
        self._store_motion(positions, velocities)

    def _store_motion(self, positions: np.ndarray, velocities: np.ndarray) -> None:
        tick_ms = int(self.elapsed_s * 1000) % 32768
        positions = positions.astype(float)
        velocities = velocities.astype(float)
        for i, servo in enumerate(self.servos):
            stuck = self._stuck_at.get(id(servo))
            if stuck is not None:
                positions[i], velocities[i] = stuck, 0.0
            servo.present_rad = float(positions[i])
            if not servo.driven:
                servo.trajectory_rad, servo.trajectory_velocity = servo.present_rad, 0.0
        # Registers are in each servo's firmware frame (Drive Mode, Homing Offset).
        sign = np.array([s.register_velocity_sign() for s in self.servos])
        trajectory_velocity = np.array([s.trajectory_velocity for s in self.servos])
        columns = zip(
            self.servos,
            [s.register_ticks(p) for s, p in zip(self.servos, positions, strict=True)],
            rad_s_to_velocity_units(sign * velocities).tolist(),
            [s.register_ticks(s.trajectory_rad) for s in self.servos],
            rad_s_to_velocity_units(sign * trajectory_velocity).tolist(),
            strict=True,
        )
        for servo, ticks, units, trajectory_ticks, trajectory_units in columns:
            servo.set(Reg.PRESENT_POSITION, ticks)
            servo.set(Reg.PRESENT_VELOCITY, units)
            servo.set(Reg.POSITION_TRAJECTORY, trajectory_ticks)
            servo.set(Reg.VELOCITY_TRAJECTORY, trajectory_units)
            servo.set(Reg.MOVING, int(abs(units) > servo.get(Reg.MOVING_THRESHOLD)))
            servo.set(Reg.REALTIME_TICK, tick_ms)


_FAST_READS = (Instruction.FAST_SYNC_READ, Instruction.FAST_BULK_READ)
_BROADCAST_COMMANDS = (
    Instruction.WRITE,
    Instruction.REG_WRITE,
    Instruction.ACTION,
    Instruction.REBOOT,
)


def _word(data: bytes, offset: int) -> int:
    return data[offset] | (data[offset + 1] << 8)
