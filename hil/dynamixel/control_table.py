"""Control tables of the Dynamixel X-series models the rig uses, as data.

Each model's table maps a ``Reg`` to a ``Register`` (address, size in bytes, access,
EEPROM/RAM area, unit, writable range, factory default), following the ROBOTIS e-manual
pages of the XM430-W350, XM540-W270 and XL430-W250 (Protocol 2.0 control tables).
EEPROM registers can only be written while Torque Enable is 0. The bit meanings of the
status packet's error byte and of Hardware Error Status (70) live here too.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum, IntEnum, StrEnum
from types import MappingProxyType


class Access(Enum):
    """Whether a register can be written (RW) or only read (R)."""

    R = "R"
    RW = "RW"


class Area(Enum):
    """Where a register lives: EEPROM (kept over power cycles) or RAM (reset at boot)."""

    EEPROM = "EEPROM"
    RAM = "RAM"


class Reg(StrEnum):
    """Register names, exactly as the e-manual spells them."""

    MODEL_NUMBER = "Model Number"
    MODEL_INFORMATION = "Model Information"
    FIRMWARE_VERSION = "Firmware Version"
    ID = "ID"
    BAUD_RATE = "Baud Rate"
    RETURN_DELAY_TIME = "Return Delay Time"
    DRIVE_MODE = "Drive Mode"
    OPERATING_MODE = "Operating Mode"
    SECONDARY_ID = "Secondary ID"
    PROTOCOL_TYPE = "Protocol Type"
    HOMING_OFFSET = "Homing Offset"
    MOVING_THRESHOLD = "Moving Threshold"
    TEMPERATURE_LIMIT = "Temperature Limit"
    MAX_VOLTAGE_LIMIT = "Max Voltage Limit"
    MIN_VOLTAGE_LIMIT = "Min Voltage Limit"
    PWM_LIMIT = "PWM Limit"
    CURRENT_LIMIT = "Current Limit"
    VELOCITY_LIMIT = "Velocity Limit"
    MAX_POSITION_LIMIT = "Max Position Limit"
    MIN_POSITION_LIMIT = "Min Position Limit"
    SHUTDOWN = "Shutdown"
    TORQUE_ENABLE = "Torque Enable"
    LED = "LED"
    STATUS_RETURN_LEVEL = "Status Return Level"
    REGISTERED_INSTRUCTION = "Registered Instruction"
    HARDWARE_ERROR_STATUS = "Hardware Error Status"
    VELOCITY_I_GAIN = "Velocity I Gain"
    VELOCITY_P_GAIN = "Velocity P Gain"
    POSITION_D_GAIN = "Position D Gain"
    POSITION_I_GAIN = "Position I Gain"
    POSITION_P_GAIN = "Position P Gain"
    FEEDFORWARD_2ND_GAIN = "Feedforward 2nd Gain"
    FEEDFORWARD_1ST_GAIN = "Feedforward 1st Gain"
    BUS_WATCHDOG = "Bus Watchdog"
    GOAL_PWM = "Goal PWM"
    GOAL_CURRENT = "Goal Current"
    GOAL_VELOCITY = "Goal Velocity"
    PROFILE_ACCELERATION = "Profile Acceleration"
    PROFILE_VELOCITY = "Profile Velocity"
    GOAL_POSITION = "Goal Position"
    REALTIME_TICK = "Realtime Tick"
    MOVING = "Moving"
    MOVING_STATUS = "Moving Status"
    PRESENT_PWM = "Present PWM"
    PRESENT_CURRENT = "Present Current"
    PRESENT_LOAD = "Present Load"
    PRESENT_VELOCITY = "Present Velocity"
    PRESENT_POSITION = "Present Position"
    VELOCITY_TRAJECTORY = "Velocity Trajectory"
    POSITION_TRAJECTORY = "Position Trajectory"
    PRESENT_INPUT_VOLTAGE = "Present Input Voltage"
    PRESENT_TEMPERATURE = "Present Temperature"


@dataclass(frozen=True)
class Register:
    """One control-table entry.

    ``address`` and ``size`` (1, 2 or 4 bytes, little endian); ``low``..``high`` is the
    range a write must lie in (for R registers: the range of values read); ``signed``
    says how to decode the bytes; ``default`` is the factory value.
    """

    name: Reg
    address: int
    size: int
    access: Access
    area: Area
    unit: str
    low: int
    high: int
    default: int
    signed: bool = False


# Status packet error byte (Protocol 2.0): bit 7 is the Alert flag (a hardware error is
# latched in Hardware Error Status); bits 0..6 hold one error number.
ALERT_BIT = 0x80
STATUS_ERRORS: Mapping[int, str] = MappingProxyType(
    {
        1: "Result Fail (the instruction could not be processed)",
        2: "Instruction Error (undefined instruction, or Action without Reg Write)",
        3: "CRC Error (the instruction packet's CRC does not match)",
        4: "Data Range Error (value outside the register's range)",
        5: "Data Length Error (fewer bytes than the register needs)",
        6: "Data Limit Error (value beyond a limit register)",
        7: "Access Error (read-only register, or EEPROM while torque is on)",
    }
)

# Hardware Error Status (70) bits; the Shutdown register (63) uses the same bits to say
# which of them turn the torque off until reboot.
HARDWARE_ERRORS: Mapping[int, str] = MappingProxyType(
    {
        0x01: "input voltage error",
        0x04: "overheating error",
        0x08: "motor encoder error",
        0x10: "electrical shock error",
        0x20: "overload error",
    }
)

# Drive Mode (10) bit 0: reverse the direction of rotation (Normal: CCW positive).
DRIVE_MODE_REVERSE = 0x01
HOMING_OFFSET_POSITION_MODE_TICKS = 1024
"""|Homing Offset| honoured in Position Control Mode; larger ones are ignored (e-manual)."""


class OperatingMode(IntEnum):
    """Operating Mode (11) values (e-manual, X-series control table, Operating Mode(11)).

    https://emanual.robotis.com/docs/en/dxl/x/xm430-w350/#operating-mode11
    """

    CURRENT = 0
    VELOCITY = 1
    POSITION = 3  # single turn, within Min/Max Position Limit; the factory setting
    EXTENDED_POSITION = 4  # multi-turn, +-256 rev, position limits not applied
    CURRENT_BASED_POSITION = 5  # multi-turn, position limits not applied
    PWM = 16


# Operating modes of the XM430/XM540 (all six) and of the XL430 (no current sensing).
ALL_OPERATING_MODES = frozenset(OperatingMode)
XL430_OPERATING_MODES = frozenset(
    (OperatingMode.VELOCITY, OperatingMode.POSITION, OperatingMode.EXTENDED_POSITION,
     OperatingMode.PWM)
)
EXTENDED_POSITION_TICKS = 1_048_575
"""|Goal Position| allowed in the multi-turn position modes, ticks (256 rev)."""
# Baud Rate (8) register value -> bits per second.
BAUD_RATES: Mapping[int, int] = MappingProxyType(
    {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000}
)
# Return Delay Time (9) and Bus Watchdog (98) unit sizes.
RETURN_DELAY_UNIT_US = 2
BUS_WATCHDOG_UNIT_MS = 20
POSITION_TICKS_PER_REV = 4096


@dataclass(frozen=True)
class IndirectBlock:
    """``count`` Indirect Address registers (2 bytes each, from ``address``) and the
    Indirect Data bytes (from ``data``) they point; each address register's factory value
    points at its own data byte."""

    address: int
    data: int
    count: int


# X-series Protocol 2.0: Indirect Address 1..28 (168..) / Data 1..28 (224..) and
# Address 29..56 (578..) / Data 29..56 (634..); an address may point at 64..661 (RAM).
# https://emanual.robotis.com/docs/en/dxl/x/xm430-w350/#indirect-address
INDIRECT_BLOCKS = (IndirectBlock(168, 224, 28), IndirectBlock(578, 634, 28))
INDIRECT_TARGETS = (64, 661)
VELOCITY_UNIT_RPM = 0.229
PROFILE_ACCELERATION_UNIT_RPM2 = 214.577
CURRENT_UNIT_MA = 2.69


@dataclass(frozen=True)
class ModelSpec:
    """A servo model: its model number, control table and unit sizes.

    ``fast_sync_read_firmware`` is the lowest firmware version that answers Fast Sync Read
    (ROBOTIS added it to the X-series in firmware v45), ``clear_firmware`` the lowest that
    knows the Clear instruction (v42, Protocol 2.0 e-manual, Clear).
    """

    name: str
    model_number: int
    registers: Mapping[Reg, Register] = field(repr=False)
    operating_modes: frozenset[OperatingMode] = ALL_OPERATING_MODES
    indirect: tuple[IndirectBlock, ...] = INDIRECT_BLOCKS
    fast_sync_read_firmware: int = 45
    clear_firmware: int = 42

    def register(self, name: Reg) -> Register:
        """Return the register ``name``; KeyError naming the model if it has none."""
        try:
            return self.registers[name]
        except KeyError:
            raise KeyError(f"the {self.name} has no {name.value} register") from None

    def has(self, name: Reg) -> bool:
        """Return whether this model has the register ``name``."""
        return name in self.registers

    @property
    def table_size(self) -> int:
        """Return the number of bytes from address 0 to the end of the last register."""
        ends = [r.address + r.size for r in self.registers.values()]
        ends += [b.data + b.count for b in self.indirect]
        return max(ends)


E, R = Area.EEPROM, Area.RAM
_INT32 = (-(2**31), 2**31 - 1)

# (name, address, size, access, area, unit, low, high, default, signed) common to the three
# models; per-model values (defaults, current registers) are patched in below.
_COMMON: tuple[tuple[Reg, int, int, Access, Area, str, int, int, int, bool], ...] = (
    (Reg.MODEL_NUMBER, 0, 2, Access.R, E, "-", 0, 65535, 0, False),
    (Reg.MODEL_INFORMATION, 2, 4, Access.R, E, "-", 0, 2**32 - 1, 0, False),
    (Reg.FIRMWARE_VERSION, 6, 1, Access.R, E, "-", 0, 255, 0, False),
    (Reg.ID, 7, 1, Access.RW, E, "-", 0, 252, 1, False),
    (Reg.BAUD_RATE, 8, 1, Access.RW, E, "-", 0, 7, 1, False),
    (Reg.RETURN_DELAY_TIME, 9, 1, Access.RW, E, "2 us", 0, 254, 250, False),
    (Reg.DRIVE_MODE, 10, 1, Access.RW, E, "bits", 0, 13, 0, False),
    (Reg.OPERATING_MODE, 11, 1, Access.RW, E, "-", 0, 16, 3, False),
    (Reg.SECONDARY_ID, 12, 1, Access.RW, E, "-", 0, 255, 255, False),
    (Reg.PROTOCOL_TYPE, 13, 1, Access.RW, E, "-", 1, 2, 2, False),
    (Reg.HOMING_OFFSET, 20, 4, Access.RW, E, "tick", -1044479, 1044479, 0, True),
    (Reg.MOVING_THRESHOLD, 24, 4, Access.RW, E, "0.229 rpm", 0, 1023, 10, False),
    (Reg.TEMPERATURE_LIMIT, 31, 1, Access.RW, E, "1 degC", 0, 100, 80, False),
    (Reg.MAX_VOLTAGE_LIMIT, 32, 2, Access.RW, E, "0.1 V", 95, 160, 160, False),
    (Reg.MIN_VOLTAGE_LIMIT, 34, 2, Access.RW, E, "0.1 V", 95, 160, 95, False),
    (Reg.PWM_LIMIT, 36, 2, Access.RW, E, "0.113 %", 0, 885, 885, False),
    (Reg.VELOCITY_LIMIT, 44, 4, Access.RW, E, "0.229 rpm", 0, 1023, 200, False),
    (Reg.MAX_POSITION_LIMIT, 48, 4, Access.RW, E, "tick", 0, 4095, 4095, False),
    (Reg.MIN_POSITION_LIMIT, 52, 4, Access.RW, E, "tick", 0, 4095, 0, False),
    (Reg.SHUTDOWN, 63, 1, Access.RW, E, "bits", 0, 255, 52, False),
    (Reg.TORQUE_ENABLE, 64, 1, Access.RW, R, "-", 0, 1, 0, False),
    (Reg.LED, 65, 1, Access.RW, R, "-", 0, 1, 0, False),
    (Reg.STATUS_RETURN_LEVEL, 68, 1, Access.RW, R, "-", 0, 2, 2, False),
    (Reg.REGISTERED_INSTRUCTION, 69, 1, Access.R, R, "-", 0, 1, 0, False),
    (Reg.HARDWARE_ERROR_STATUS, 70, 1, Access.R, R, "bits", 0, 255, 0, False),
    (Reg.VELOCITY_I_GAIN, 76, 2, Access.RW, R, "-", 0, 16383, 1920, False),
    (Reg.VELOCITY_P_GAIN, 78, 2, Access.RW, R, "-", 0, 16383, 100, False),
    (Reg.POSITION_D_GAIN, 80, 2, Access.RW, R, "-", 0, 16383, 0, False),
    (Reg.POSITION_I_GAIN, 82, 2, Access.RW, R, "-", 0, 16383, 0, False),
    (Reg.POSITION_P_GAIN, 84, 2, Access.RW, R, "-", 0, 16383, 800, False),
    (Reg.FEEDFORWARD_2ND_GAIN, 88, 2, Access.RW, R, "-", 0, 16383, 0, False),
    (Reg.FEEDFORWARD_1ST_GAIN, 90, 2, Access.RW, R, "-", 0, 16383, 0, False),
    (Reg.BUS_WATCHDOG, 98, 1, Access.RW, R, "20 ms", -1, 127, 0, True),
    (Reg.GOAL_PWM, 100, 2, Access.RW, R, "0.113 %", -885, 885, 0, True),
    (Reg.GOAL_VELOCITY, 104, 4, Access.RW, R, "0.229 rpm", -1023, 1023, 0, True),
    (Reg.PROFILE_ACCELERATION, 108, 4, Access.RW, R, "214.577 rev/min^2", 0, 32767, 0, False),
    (Reg.PROFILE_VELOCITY, 112, 4, Access.RW, R, "0.229 rpm", 0, 32767, 0, False),
    (Reg.GOAL_POSITION, 116, 4, Access.RW, R, "tick", 0, 4095, 0, True),
    (Reg.REALTIME_TICK, 120, 2, Access.R, R, "1 ms", 0, 32767, 0, False),
    (Reg.MOVING, 122, 1, Access.R, R, "-", 0, 1, 0, False),
    (Reg.MOVING_STATUS, 123, 1, Access.R, R, "bits", 0, 255, 0, False),
    (Reg.PRESENT_PWM, 124, 2, Access.R, R, "0.113 %", -885, 885, 0, True),
    (Reg.PRESENT_VELOCITY, 128, 4, Access.R, R, "0.229 rpm", *_INT32, 0, True),
    (Reg.PRESENT_POSITION, 132, 4, Access.R, R, "tick", *_INT32, 0, True),
    (Reg.VELOCITY_TRAJECTORY, 136, 4, Access.R, R, "0.229 rpm", *_INT32, 0, True),
    (Reg.POSITION_TRAJECTORY, 140, 4, Access.R, R, "tick", *_INT32, 0, True),
    (Reg.PRESENT_INPUT_VOLTAGE, 144, 2, Access.R, R, "0.1 V", 0, 65535, 120, False),
    (Reg.PRESENT_TEMPERATURE, 146, 1, Access.R, R, "1 degC", 0, 255, 30, False),
)


def _table(
    overrides: Mapping[Reg, Mapping[str, int]],
    extra: tuple[Register, ...],
) -> Mapping[Reg, Register]:
    table: dict[Reg, Register] = {}
    for name, address, size, access, area, unit, low, high, default, signed in _COMMON:
        fields = {"low": low, "high": high, "default": default} | dict(overrides.get(name, {}))
        table[name] = Register(name, address, size, access, area, unit, signed=signed, **fields)
    for reg in extra:
        table[reg.name] = reg
    return MappingProxyType(dict(sorted(table.items(), key=lambda item: item[1].address)))


def _current_registers(limit: int) -> tuple[Register, ...]:
    return (
        Register(Reg.CURRENT_LIMIT, 38, 2, Access.RW, E, "2.69 mA", 0, limit, limit),
        Register(Reg.GOAL_CURRENT, 102, 2, Access.RW, R, "2.69 mA", -limit, limit, 0, True),
        Register(Reg.PRESENT_CURRENT, 126, 2, Access.R, R, "2.69 mA", -limit, limit, 0, True),
    )


XM430_W350 = ModelSpec(
    "XM430-W350",
    1020,
    _table({Reg.VELOCITY_LIMIT: {"default": 200}}, _current_registers(1193)),
)
XM540_W270 = ModelSpec(
    "XM540-W270",
    1120,
    _table({Reg.VELOCITY_LIMIT: {"default": 128}}, _current_registers(2047)),
)
XL430_W250 = ModelSpec(
    "XL430-W250",
    1060,
    _table(
        {
            Reg.VELOCITY_LIMIT: {"default": 265},
            Reg.MAX_VOLTAGE_LIMIT: {"low": 60, "high": 140, "default": 140},
            Reg.MIN_VOLTAGE_LIMIT: {"low": 60, "high": 140, "default": 60},
            Reg.VELOCITY_I_GAIN: {"default": 1000},
            Reg.POSITION_P_GAIN: {"default": 640},
        },
        (Register(Reg.PRESENT_LOAD, 126, 2, Access.R, R, "0.1 %", -1000, 1000, 0, True),),
    ),
    operating_modes=XL430_OPERATING_MODES,
)

MODELS: Mapping[str, ModelSpec] = MappingProxyType(
    {m.name: m for m in (XM430_W350, XM540_W270, XL430_W250)}
)
MODELS_BY_NUMBER: Mapping[int, ModelSpec] = MappingProxyType(
    {m.model_number: m for m in MODELS.values()}
)


def model_named(name: str) -> ModelSpec:
    """Return the model called ``name``; KeyError listing the known models otherwise."""
    try:
        return MODELS[name]
    except KeyError:
        raise KeyError(f"unknown Dynamixel model {name!r}; known: {', '.join(MODELS)}") from None
