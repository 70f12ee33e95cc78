"""One emulated X-series servo: its control table and the firmware's rules for it.

The table is the model's bytes (``ModelSpec.table_size``), little endian. Writes are
checked as the firmware does: read-only registers and EEPROM while torque is on give an
Access Error, values outside a register's range a Data Range Error, a write that covers
part of a register a Data Length Error. A latched hardware error whose bit is in Shutdown
turns the torque off and keeps it off until reboot; a tripped Bus Watchdog reads -1 and
refuses goal writes (Data Range Error) until 0 is written to it. Motion state (Present
Position etc.) is written by the chain. What the ROBOTIS e-manual says, and where
(X-series pages: https://emanual.robotis.com/docs/en/dxl/x/xm430-w350/):

- Goal Position(116): its range is Min..Max Position Limit in Position Control Mode, and
  -1,048,575..1,048,575 in the multi-turn modes, where the limits "do not apply"
  (#goal-position116, #max-position-limit48); a goal outside gives a Data Range Error
  ("Data to be written ... is outside the range of the minimum/maximum value",
  https://emanual.robotis.com/docs/en/dxl/protocol2/#error) and the servo keeps its goal.
- Operating Mode(11) (#operating-mode11): EEPROM, so only with torque off; a value the
  model lacks is a Data Range Error; a change resets "the profile generator and limits":
  Profile Velocity and Acceleration to 0, Goal PWM and Goal Current to PWM Limit and
  Current Limit (the mode's own PID gains are not modelled: the manual does not list them).
  Present Position is brought within one turn on a switch to Position Control Mode, on
  torque on in that mode and on reboot (#present-position132).
- Bus Watchdog(98) (#bus-watchdog98): when it fires the servo stops and "the Profile
  Acceleration(108) and Profile Velocity(112) are set to '0'".
- Indirect Address/Data (#indirect-address, #indirect-data): Indirect Data n stands for
  the byte its Indirect Address n (64..661) points at and "inherits all the features and
  properties" of it: size, range and access; the factory value points at itself.
- Clear (0x10, https://emanual.robotis.com/docs/en/dxl/protocol2/#clear): option 0x01
  (with 44 58 4C 22) resets Present Position to within one turn; Result Fail while the
  servo moves; firmware v42 or later.
"""

from __future__ import annotations

from hil.dynamixel.control_table import (
    ALERT_BIT,
    BAUD_RATES,
    DRIVE_MODE_REVERSE,
    EXTENDED_POSITION_TICKS,
    HOMING_OFFSET_POSITION_MODE_TICKS,
    INDIRECT_TARGETS,
    POSITION_TICKS_PER_REV,
    Access,
    Area,
    ModelSpec,
    OperatingMode,
    Reg,
    Register,
)
from hil.dynamixel.units import to_signed, to_unsigned
from hil.emulator.mounting import Mounting
from hil.emulator.protocol import CLEAR_MULTI_TURN, ErrorNumber

GOAL_REGISTERS = (Reg.GOAL_PWM, Reg.GOAL_CURRENT, Reg.GOAL_VELOCITY, Reg.GOAL_POSITION)
# Goal registers whose range is +-(a limit register), per the e-manual.
_LIMITED_BY = {
    Reg.GOAL_PWM: Reg.PWM_LIMIT,
    Reg.GOAL_CURRENT: Reg.CURRENT_LIMIT,
    Reg.GOAL_VELOCITY: Reg.VELOCITY_LIMIT,
}
# Factory reset options of the instruction's parameter.
RESET_ALL, RESET_KEEP_ID, RESET_KEEP_ID_AND_BAUD = 0xFF, 0x01, 0x02
DEFAULT_FIRMWARE_VERSION = 46
# Modes whose command (current, voltage) the emulator does not model: not driven.
_UNDRIVEN_MODES = (OperatingMode.CURRENT, OperatingMode.PWM)


class EmulatedServo:
    """A servo's control table and its write rules; ``id`` is its current ID register."""

    def __init__(
        self,
        model: ModelSpec,
        servo_id: int,
        baud_rate: int = 1_000_000,
        firmware_version: int = DEFAULT_FIRMWARE_VERSION,
    ) -> None:
        self.model = model
        self.firmware_version = firmware_version
        self.memory = bytearray(model.table_size)
        self.registered: tuple[int, bytes] | None = None
        # Motion state in joint radians, kept as floats by the chain (the registers hold
        # the same values rounded to ticks / velocity units).
        self.present_rad = 0.0
        self.trajectory_rad = 0.0
        self.trajectory_velocity = 0.0
        self.mounting = Mounting()  # how it sits in the rig (see hil.emulator.mounting)
        # Whole turns the firmware has counted out of Present Position (see _single_turn).
        self.turns = 0
        self.factory_reset(RESET_ALL)
        self.set(Reg.ID, servo_id)
        self.set(Reg.BAUD_RATE, {b: i for i, b in BAUD_RATES.items()}[baud_rate])

    # -- raw access -------------------------------------------------------------------
    def get(self, name: Reg) -> int:
        """Return register ``name``'s value (signed where the register is)."""
        reg = self.model.register(name)
        raw = int.from_bytes(self.memory[reg.address : reg.address + reg.size], "little")
        return to_signed(raw, reg.size) if reg.signed else raw

    def set(self, name: Reg, value: int) -> None:
        """Store ``value`` in register ``name`` without any firmware check."""
        reg = self.model.register(name)
        encoded = to_unsigned(value, reg.size).to_bytes(reg.size, "little")
        self.memory[reg.address : reg.address + reg.size] = encoded

    @property
    def id(self) -> int:
        """Return the servo's ID register."""
        return self.get(Reg.ID)

    @property
    def baud_rate(self) -> int:
        """Return the bit rate the servo listens at (from its Baud Rate register)."""
        return BAUD_RATES.get(self.get(Reg.BAUD_RATE), 0)

    @property
    def torque_enabled(self) -> bool:
        """Return whether Torque Enable is 1."""
        return self.get(Reg.TORQUE_ENABLE) == 1

    @property
    def operating_mode(self) -> int:
        """Return the Operating Mode register."""
        return self.get(Reg.OPERATING_MODE)

    @property
    def driven(self) -> bool:
        """Return whether the motor follows the profile: torque on, not current or PWM mode.

        Current and PWM Control Modes command a current or a voltage, which the emulator
        does not model: such a servo is left to itself, as with torque off.
        """
        return self.torque_enabled and self.operating_mode not in _UNDRIVEN_MODES

    @property
    def watchdog_tripped(self) -> bool:
        """Return whether the Bus Watchdog reads -1 (it fired)."""
        return self.get(Reg.BUS_WATCHDOG) == -1

    def error_byte(self, number: ErrorNumber = ErrorNumber.NONE) -> int:
        """Return the status error byte: ``number`` plus the Alert bit when latched."""
        return int(number) | (ALERT_BIT if self.get(Reg.HARDWARE_ERROR_STATUS) else 0)

    # -- instructions -----------------------------------------------------------------
    def read(self, address: int, length: int) -> tuple[ErrorNumber, bytes]:
        """Return (error, bytes) of ``length`` bytes from ``address``."""
        if length == 0 or address + length > len(self.memory):
            return ErrorNumber.ACCESS, b""
        return ErrorNumber.NONE, bytes(self.memory[t] for t in self._targets(address, length))

    def check_write(self, address: int, data: bytes) -> ErrorNumber:
        """Return the error writing ``data`` at ``address`` would give (NONE if allowed)."""
        if not data or address + len(data) > len(self.memory):
            return ErrorNumber.ACCESS
        for run_address, run in self._runs(address, data):
            error = self._check_run(run_address, run)
            if error is not ErrorNumber.NONE:
                return error
        return ErrorNumber.NONE

    def _targets(self, address: int, length: int) -> list[int]:
        """Return the address each of ``length`` bytes from ``address`` stands for.

        A byte of Indirect Data stands for the byte its Indirect Address points at;
        every other byte for itself.
        """
        targets = list(range(address, address + length))
        for block in self.model.indirect:
            for data_address in range(max(address, block.data),
                                      min(address + length, block.data + block.count)):
                entry = block.address + 2 * (data_address - block.data)
                targets[data_address - address] = int.from_bytes(
                    self.memory[entry : entry + 2], "little"
                )
        return targets

    def _runs(self, address: int, data: bytes) -> list[tuple[int, bytes]]:
        """Return a write of ``data`` at ``address`` as (address, bytes) runs of its targets."""
        runs: list[tuple[int, bytearray]] = []
        for target, byte in zip(self._targets(address, len(data)), data, strict=True):
            if runs and runs[-1][0] + len(runs[-1][1]) == target:
                runs[-1][1].append(byte)
            else:
                runs.append((target, bytearray((byte,))))
        return [(start, bytes(run)) for start, run in runs]

    def _check_run(self, address: int, data: bytes) -> ErrorNumber:
        end = address + len(data)
        for reg in self.model.registers.values():
            if reg.address + reg.size <= address or reg.address >= end:
                continue
            if reg.address < address or reg.address + reg.size > end:
                return ErrorNumber.DATA_LENGTH
            error = self._check_register(reg, data[reg.address - address :][: reg.size])
            if error is not ErrorNumber.NONE:
                return error
        for block in self.model.indirect:
            first = max(0, (address - block.address) // 2)
            for entry in range(block.address + 2 * first, block.address + 2 * block.count, 2):
                if entry >= end:
                    break
                if entry < address or entry + 2 > end:
                    return ErrorNumber.DATA_LENGTH
                target = int.from_bytes(data[entry - address : entry - address + 2], "little")
                if not INDIRECT_TARGETS[0] <= target <= INDIRECT_TARGETS[1]:
                    return ErrorNumber.DATA_RANGE
        return ErrorNumber.NONE

    def _check_register(self, reg: Register, raw: bytes) -> ErrorNumber:
        if reg.access is Access.R:
            return ErrorNumber.ACCESS
        if reg.area is Area.EEPROM and self.torque_enabled:
            return ErrorNumber.ACCESS
        value = int.from_bytes(raw, "little")
        value = to_signed(value, reg.size) if reg.signed else value
        if reg.name in GOAL_REGISTERS and self.watchdog_tripped:
            return ErrorNumber.DATA_RANGE
        if reg.name is Reg.OPERATING_MODE and value not in self.model.operating_modes:
            return ErrorNumber.DATA_RANGE
        if reg.name is Reg.GOAL_POSITION:
            low, high = self._goal_position_range()
        elif reg.name is Reg.BUS_WATCHDOG:
            low, high = 0, reg.high  # -1 is what it reads when tripped, not a valid write
        elif reg.name in _LIMITED_BY:
            high = self.get(_LIMITED_BY[reg.name])
            low = -high
        else:
            low, high = reg.low, reg.high
        if not low <= value <= high:
            return ErrorNumber.DATA_RANGE
        if reg.name is Reg.TORQUE_ENABLE and value == 1 and self._shut_down():
            return ErrorNumber.RESULT_FAIL
        return ErrorNumber.NONE

    def _goal_position_range(self) -> tuple[int, int]:
        if self.operating_mode == OperatingMode.POSITION:
            return self.get(Reg.MIN_POSITION_LIMIT), self.get(Reg.MAX_POSITION_LIMIT)
        return -EXTENDED_POSITION_TICKS, EXTENDED_POSITION_TICKS

    def write(self, address: int, data: bytes) -> ErrorNumber:
        """Write ``data`` at ``address`` if every register in it allows; return the error."""
        error = self.check_write(address, data)
        if error is not ErrorNumber.NONE:
            return error
        for run_address, run in self._runs(address, data):
            self._store(run_address, run)
        return ErrorNumber.NONE

    def _store(self, address: int, data: bytes) -> None:
        was_enabled, was_mode = self.torque_enabled, self.operating_mode
        self.memory[address : address + len(data)] = data
        if self.operating_mode != was_mode:
            self._mode_changed()
        turned_on = self.torque_enabled and not was_enabled
        if turned_on and self.operating_mode == OperatingMode.POSITION:
            self._single_turn()
        if turned_on or self._frame_written(address, len(data)):
            self.hold()  # torque on holds the present position; a new frame re-reads it

    def _mode_changed(self) -> None:
        # "The profile generator and limits will also be reset" (Operating Mode(11)).
        self.set(Reg.PROFILE_VELOCITY, 0)
        self.set(Reg.PROFILE_ACCELERATION, 0)
        self.set(Reg.GOAL_PWM, self.get(Reg.PWM_LIMIT))
        if self.model.has(Reg.GOAL_CURRENT):
            self.set(Reg.GOAL_CURRENT, self.get(Reg.CURRENT_LIMIT))
        if self.operating_mode == OperatingMode.POSITION:
            self._single_turn()

    def reg_write(self, address: int, data: bytes) -> ErrorNumber:
        """Check and hold a write until Action; return the error."""
        error = self.check_write(address, data)
        if error is ErrorNumber.NONE:
            self.registered = (address, data)
            self.set(Reg.REGISTERED_INSTRUCTION, 1)
        return error

    def action(self) -> ErrorNumber:
        """Carry out the held write; Instruction Error if there is none."""
        if self.registered is None:
            return ErrorNumber.INSTRUCTION
        address, data = self.registered
        self.registered = None
        self.set(Reg.REGISTERED_INSTRUCTION, 0)
        return self.write(address, data)

    def clear(self, params: bytes) -> ErrorNumber:
        """Carry out a Clear instruction with ``params``; return the error.

        Only the multi-turn clear is defined (the other options are "Reserved": a Data
        Range Error here); a servo that moves answers Result Fail, firmware before v42
        does not know the instruction.
        """
        if self.firmware_version < self.model.clear_firmware:
            return ErrorNumber.INSTRUCTION
        if params != CLEAR_MULTI_TURN:
            return ErrorNumber.DATA_RANGE
        if self.get(Reg.MOVING) or self.trajectory_velocity != 0.0:
            return ErrorNumber.RESULT_FAIL
        self._single_turn()
        self.hold()
        return ErrorNumber.NONE

    def reboot(self) -> None:
        """Restart: RAM back to defaults (hardware error cleared), EEPROM kept."""
        for reg in self.model.registers.values():
            if reg.area is Area.RAM:
                self.set(reg.name, reg.default)
        self._reset_indirect()
        self._single_turn()  # the absolute encoder is read afresh
        self.hold()
        self.registered = None

    def _reset_indirect(self) -> None:
        """Point every Indirect Address at its own Indirect Data byte, holding 0 (RAM)."""
        for block in self.model.indirect:
            for n in range(block.count):
                entry = block.address + 2 * n
                self.memory[entry : entry + 2] = (block.data + n).to_bytes(2, "little")
            self.memory[block.data : block.data + block.count] = bytes(block.count)

    def check_factory_reset(self, option: int) -> ErrorNumber:
        """Return the error a Factory Reset with ``option`` would give (NONE if allowed)."""
        if option not in (RESET_ALL, RESET_KEEP_ID, RESET_KEEP_ID_AND_BAUD):
            return ErrorNumber.DATA_RANGE
        return ErrorNumber.ACCESS if self.torque_enabled else ErrorNumber.NONE

    def factory_reset(self, option: int) -> None:
        """Restore factory values (``option``: 0xFF all, 0x01 keep ID, 0x02 keep ID+baud)."""
        kept = {Reg.ID: self.get(Reg.ID), Reg.BAUD_RATE: self.get(Reg.BAUD_RATE)}
        for reg in self.model.registers.values():
            self.set(reg.name, reg.default)
        self._reset_indirect()
        self.set(Reg.MODEL_NUMBER, self.model.model_number)
        self.set(Reg.FIRMWARE_VERSION, self.firmware_version)
        if option in (RESET_KEEP_ID, RESET_KEEP_ID_AND_BAUD):
            self.set(Reg.ID, kept[Reg.ID])
        if option == RESET_KEEP_ID_AND_BAUD:
            self.set(Reg.BAUD_RATE, kept[Reg.BAUD_RATE])
        self.hold()

    # -- the firmware's position frame ------------------------------------------------
    def _homing_offset(self) -> int:
        offset = self.get(Reg.HOMING_OFFSET)
        # Position Control Mode ignores an out-of-range Homing Offset (e-manual).
        if self.operating_mode == OperatingMode.POSITION:
            return offset if abs(offset) <= HOMING_OFFSET_POSITION_MODE_TICKS else 0
        return offset

    def _frame(self) -> tuple[bool, int]:
        """Return (reverse, offset ticks): Homing Offset less the whole turns counted out."""
        reverse = bool(self.get(Reg.DRIVE_MODE) & DRIVE_MODE_REVERSE)
        return reverse, self._homing_offset() - POSITION_TICKS_PER_REV * self.turns

    def _frame_written(self, address: int, length: int) -> bool:
        names = (Reg.DRIVE_MODE, Reg.OPERATING_MODE, Reg.HOMING_OFFSET)
        return any(
            address < reg.address + reg.size and reg.address < address + length
            for reg in (self.model.register(name) for name in names)
        )

    def _single_turn(self) -> None:
        """Count whole turns out of Present Position: its actual position (before Homing
        Offset) comes back within 0..4095, as the firmware reads its absolute encoder."""
        actual = self.register_ticks(self.present_rad) - self._homing_offset()
        self.turns += actual // POSITION_TICKS_PER_REV

    def register_ticks(self, joint_rad: float) -> int:
        """Return the position register value (ticks) at joint angle ``joint_rad``."""
        return round(self.mounting.register_ticks(joint_rad, *self._frame()))

    def joint_rad(self, register_ticks: float) -> float:
        """Return the joint angle (rad) of a position register value ``register_ticks``."""
        return self.mounting.joint_rad(register_ticks, *self._frame())

    def register_velocity_sign(self) -> int:
        """Return +1 if velocity registers have the joint velocity's sign, else -1."""
        return self.mounting.velocity_sign(self._frame()[0])

    def hold(self) -> None:
        """Set goal and trajectory to the present position, at rest."""
        self.trajectory_rad = self.present_rad
        self.trajectory_velocity = 0.0
        ticks = self.register_ticks(self.present_rad)
        for name in (Reg.PRESENT_POSITION, Reg.GOAL_POSITION, Reg.POSITION_TRAJECTORY):
            self.set(name, ticks)
        self.set(Reg.VELOCITY_TRAJECTORY, 0)

    # -- faults and watchdog ----------------------------------------------------------
    def _shut_down(self) -> bool:
        return bool(self.get(Reg.HARDWARE_ERROR_STATUS) & self.get(Reg.SHUTDOWN))

    def latch_hardware_error(self, bits: int) -> None:
        """Latch Hardware Error Status ``bits``; torque off if Shutdown includes them."""
        self.set(Reg.HARDWARE_ERROR_STATUS, self.get(Reg.HARDWARE_ERROR_STATUS) | bits)
        if self._shut_down():
            self.set(Reg.TORQUE_ENABLE, 0)

    def trip_watchdog(self) -> None:
        """Fire the Bus Watchdog: stop where it is, goals read-only until it is cleared.

        Profile Velocity and Acceleration are left at 0 (the e-manual's Bus Watchdog
        example), so a host that clears the watchdog must write its profile again.
        """
        self.set(Reg.BUS_WATCHDOG, -1)
        self.set(Reg.PROFILE_VELOCITY, 0)
        self.set(Reg.PROFILE_ACCELERATION, 0)
        self.set(Reg.GOAL_VELOCITY, 0)  # stops a servo in Velocity Control Mode too
        self.hold()
