"""Firmware configs: the bus file and its servo file, loaded into validated frozen objects.

The bus file (``hil/firmware_configs/bus.yaml``) holds the port, baud rate, protocol, Return
Delay Time, Bus Watchdog, retry count and the name of the servo file; the servo file holds
one entry per joint of the rig description. Every check runs before any byte is sent; an
error names the file, the servo and the field. Values are in register units, named by
their suffix (``_ticks``) or by the register (velocity and profile in the register's
0.229 rpm / 214.577 rev/min^2 units, current in 2.69 mA units).

Direction is the Drive Mode reverse bit and the zero offset is the Homing Offset register,
both applied by the firmware, so Goal/Present Position ticks are joint-frame ticks.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from hil.dynamixel.control_table import (
    BAUD_RATES,
    BUS_WATCHDOG_UNIT_MS,
    DRIVE_MODE_REVERSE,
    RETURN_DELAY_UNIT_US,
    ModelSpec,
    OperatingMode,
    Reg,
    model_named,
)
from hil.dynamixel.errors import FirmwareConfigError
from hil.dynamixel.units import RAD_S_PER_VELOCITY_UNIT, rad_to_ticks, ticks_to_rad
from sim.description import Description, DescriptionError, load_description
from sim.resources import shipped
from sim.yamlfile import load_yaml

CONFIG_DIR = shipped("hil", "firmware_configs")
DEFAULT_BUS_FILE = CONFIG_DIR / "bus.yaml"

# Servo-file keys that are register values, with the register each one is written to.
REGISTER_FIELDS: Mapping[str, Reg] = {
    "homing_offset_ticks": Reg.HOMING_OFFSET,
    "min_position_ticks": Reg.MIN_POSITION_LIMIT,
    "max_position_ticks": Reg.MAX_POSITION_LIMIT,
    "velocity_limit": Reg.VELOCITY_LIMIT,
    "current_limit": Reg.CURRENT_LIMIT,
    "profile_velocity": Reg.PROFILE_VELOCITY,
    "profile_acceleration": Reg.PROFILE_ACCELERATION,
    "position_p_gain": Reg.POSITION_P_GAIN,
    "position_i_gain": Reg.POSITION_I_GAIN,
    "position_d_gain": Reg.POSITION_D_GAIN,
}
SERVO_KEYS = ("joint", "id", "model", "direction", *REGISTER_FIELDS)
BUS_KEYS = (
    "description",
    "servos",
    "port",
    "baud_rate",
    "protocol_version",
    "return_delay_time_us",
    "bus_watchdog_ms",
    "fast_sync_read",
    "retries",
)


@dataclass(frozen=True)
class BusSettings:
    """The bus: port name, baud (bit/s), Return Delay Time (us), Bus Watchdog (ms, 0 off),
    whether to use Fast Sync Read, and how many times a failed transfer is retried."""

    port: str
    baud_rate: int
    return_delay_time_us: int
    bus_watchdog_ms: int
    fast_sync_read: bool
    retries: int


@dataclass(frozen=True)
class ServoConfig:
    """One servo: the joint it drives, its ID and model, and its settings.

    ``direction`` is +1 or -1 (-1 sets the Drive Mode reverse bit); position values are
    joint-frame ticks; ``velocity_limit``/``profile_velocity`` are 0.229 rpm units,
    ``profile_acceleration`` 214.577 rev/min^2 units (0 means unlimited for both profile
    values); ``current_limit`` 2.69 mA units, ``None`` for models without that register.
    """

    joint: str
    id: int
    model: ModelSpec
    direction: int
    homing_offset_ticks: int
    min_position_ticks: int
    max_position_ticks: int
    velocity_limit: int
    profile_velocity: int
    profile_acceleration: int
    position_p_gain: int
    position_i_gain: int
    position_d_gain: int
    current_limit: int | None

    def eeprom_values(self, bus: BusSettings) -> tuple[tuple[Reg, int], ...]:
        """Return the EEPROM (register, value) pairs apply writes with torque off."""
        values = [
            (Reg.RETURN_DELAY_TIME, bus.return_delay_time_us // RETURN_DELAY_UNIT_US),
            (Reg.DRIVE_MODE, DRIVE_MODE_REVERSE if self.direction < 0 else 0),
            (Reg.OPERATING_MODE, int(OperatingMode.POSITION)),
            (Reg.HOMING_OFFSET, self.homing_offset_ticks),
            (Reg.VELOCITY_LIMIT, self.velocity_limit),
            (Reg.MAX_POSITION_LIMIT, self.max_position_ticks),
            (Reg.MIN_POSITION_LIMIT, self.min_position_ticks),
        ]
        if self.current_limit is not None:
            values.append((Reg.CURRENT_LIMIT, self.current_limit))
        return tuple(values)

    def ram_values(self) -> tuple[tuple[Reg, int], ...]:
        """Return the RAM (register, value) pairs apply writes after the EEPROM ones."""
        return (
            (Reg.PROFILE_ACCELERATION, self.profile_acceleration),
            (Reg.PROFILE_VELOCITY, self.profile_velocity),
            (Reg.POSITION_P_GAIN, self.position_p_gain),
            (Reg.POSITION_I_GAIN, self.position_i_gain),
            (Reg.POSITION_D_GAIN, self.position_d_gain),
        )


@dataclass(frozen=True)
class FirmwareConfig:
    """A validated bus with its servos in the description's canonical joint order."""

    source: Path
    servo_file: Path
    description: Description
    bus: BusSettings
    servos: tuple[ServoConfig, ...]

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Return the joint names in canonical order."""
        return tuple(s.joint for s in self.servos)

    @property
    def ids(self) -> tuple[int, ...]:
        """Return the servo IDs in canonical joint order."""
        return tuple(s.id for s in self.servos)


def load_firmware_config(
    path: str | Path = DEFAULT_BUS_FILE, description: Description | None = None
) -> FirmwareConfig:
    """Load and validate a bus file and the servo file it names.

    ``description`` defaults to the one the bus file names (``description: rig``).
    Raises FirmwareConfigError naming file, servo and field on the first problem.
    """
    path = Path(path)
    raw = _read_yaml(path)
    fields = _Fields(path, "bus file")
    if isinstance(raw.get("servos"), list):
        raise FirmwareConfigError(
            f"{path}: this is a servo file (a list of servos); give the bus file that names "
            f"it in `servos:` (port, baud rate, description), e.g. {DEFAULT_BUS_FILE}"
        )
    fields.check_keys(raw, BUS_KEYS, BUS_KEYS)
    if description is None:
        try:
            description = load_description(fields.get(raw, "description", str))
        except DescriptionError as exc:
            raise fields.fail("description", str(exc)) from exc
    bus = _parse_bus(fields, raw)
    servo_file = (path.parent / fields.get(raw, "servos", str)).resolve()
    servos = _parse_servos(servo_file, _read_yaml(servo_file), description)
    return FirmwareConfig(path, servo_file, description, bus, servos)


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        raw = load_yaml(path.read_text())
    except OSError as exc:
        raise FirmwareConfigError(f"{path}: cannot read: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise FirmwareConfigError(f"{path}: not valid YAML: {exc}") from exc
    if not isinstance(raw, dict):
        raise FirmwareConfigError(f"{path}: expected a mapping of `key: value` at the top")
    return raw


class _Fields:
    """Typed access to a mapping's fields; failures name the file and where."""

    def __init__(self, path: Path, where: str) -> None:
        self.path = path
        self.where = where

    def fail(self, key: str, problem: str) -> FirmwareConfigError:
        return FirmwareConfigError(f"{self.path}: {self.where}: {key}: {problem}")

    def check_keys(
        self, raw: Mapping[str, Any], allowed: tuple[str, ...], required: tuple[str, ...]
    ) -> None:
        for key in raw:
            if key not in allowed:
                raise self.fail(str(key), f"unknown key; allowed keys: {', '.join(allowed)}")
        for key in required:
            if key not in raw:
                raise self.fail(key, "missing; add it")

    def get(self, raw: Mapping[str, Any], key: str, kind: type) -> Any:
        value = raw[key]
        # bool is an int in Python; a YAML `true` must not pass for a number.
        wrong = isinstance(value, bool) and kind is not bool
        if kind is float and isinstance(value, int) and not wrong:
            value = float(value)
        if wrong or not isinstance(value, kind):
            raise self.fail(key, f"expected {kind.__name__}, got {type(value).__name__} {value!r}")
        return value


def _parse_bus(fields: _Fields, raw: Mapping[str, Any]) -> BusSettings:
    baud = fields.get(raw, "baud_rate", int)
    if baud not in BAUD_RATES.values():
        allowed = ", ".join(str(b) for b in BAUD_RATES.values())
        raise fields.fail("baud_rate", f"{baud} is not a Dynamixel baud rate; use one of {allowed}")
    if fields.get(raw, "protocol_version", float) != 2.0:
        raise fields.fail("protocol_version", "only Protocol 2.0 is supported; write 2.0")
    delay = fields.get(raw, "return_delay_time_us", int)
    if not 0 <= delay <= 254 * RETURN_DELAY_UNIT_US or delay % RETURN_DELAY_UNIT_US:
        raise fields.fail("return_delay_time_us", f"{delay} us is not an even number 0..508")
    watchdog = fields.get(raw, "bus_watchdog_ms", int)
    if not 0 <= watchdog <= 127 * BUS_WATCHDOG_UNIT_MS or watchdog % BUS_WATCHDOG_UNIT_MS:
        raise fields.fail(
            "bus_watchdog_ms", f"{watchdog} ms is not a multiple of 20 in 0..2540 (0: off)"
        )
    retries = fields.get(raw, "retries", int)
    if not 0 <= retries <= 10:
        raise fields.fail("retries", f"{retries} is outside 0..10")
    return BusSettings(
        port=fields.get(raw, "port", str),
        baud_rate=baud,
        return_delay_time_us=delay,
        bus_watchdog_ms=watchdog,
        fast_sync_read=fields.get(raw, "fast_sync_read", bool),
        retries=retries,
    )


def _parse_servos(
    path: Path, raw: Mapping[str, Any], description: Description
) -> tuple[ServoConfig, ...]:
    top = _Fields(path, "servo file")
    top.check_keys(raw, ("servos",), ("servos",))
    entries = top.get(raw, "servos", list)
    by_joint: dict[str, ServoConfig] = {}
    by_id: dict[int, str] = {}
    for index, entry in enumerate(entries):
        servo = _parse_servo(path, index, entry, description)
        if servo.id in by_id:
            raise FirmwareConfigError(
                f"{path}: servo {servo.joint!r} (id {servo.id}): id: duplicate ID, "
                f"already used by {by_id[servo.id]!r}; give each servo its own ID"
            )
        if servo.joint in by_joint:
            raise FirmwareConfigError(
                f"{path}: servo {servo.joint!r} (id {servo.id}): joint: listed twice"
            )
        by_id[servo.id] = servo.joint
        by_joint[servo.joint] = servo
    missing = [name for name in description.joint_names if name not in by_joint]
    if missing:
        raise FirmwareConfigError(
            f"{path}: servos: no servo for joint(s) {', '.join(missing)} of description "
            f"{description.name!r}; add one entry per joint"
        )
    return tuple(by_joint[name] for name in description.joint_names)


def _parse_servo(path: Path, index: int, entry: Any, description: Description) -> ServoConfig:
    fields = _Fields(path, f"servos[{index}]")
    if not isinstance(entry, dict):
        raise fields.fail("entry", "expected a mapping of `key: value`")
    joint_name = entry.get("joint")
    if isinstance(joint_name, str) and joint_name not in description.joint_names:
        raise fields.fail(
            "joint",
            f"{joint_name!r} is not a joint of description {description.name!r}; "
            f"use one of {', '.join(description.joint_names)}",
        )
    if isinstance(joint_name, str) and isinstance(entry.get("id"), int):
        fields = _Fields(path, f"servo {joint_name!r} (id {entry['id']})")
    try:
        model = model_named(fields.get(entry, "model", str)) if "model" in entry else None
    except KeyError as exc:
        raise fields.fail("model", str(exc.args[0])) from None
    optional = () if model is None or model.has(Reg.CURRENT_LIMIT) else ("current_limit",)
    allowed = tuple(k for k in SERVO_KEYS if k not in optional)
    fields.check_keys(entry, allowed, allowed)
    assert model is not None
    joint = description.joint(fields.get(entry, "joint", str))
    servo_id = fields.get(entry, "id", int)
    if not 0 <= servo_id <= 252:
        raise fields.fail("id", f"{servo_id} is outside the Dynamixel ID range 0..252")
    if joint.servo is not None and joint.servo != model.name:
        raise fields.fail(
            "model",
            f"{model.name} differs from the description's {joint.servo} for joint "
            f"{joint.name!r}; fix one of the two",
        )
    direction = fields.get(entry, "direction", int)
    if direction not in (1, -1):
        raise fields.fail("direction", f"{direction} must be 1 or -1 (Drive Mode reverse)")
    values: dict[str, int] = {}
    for key, reg_name in REGISTER_FIELDS.items():
        if key in optional:
            continue
        value = fields.get(entry, key, int)
        reg = model.register(reg_name)
        if not reg.low <= value <= reg.high:
            unit = " ticks" if key.endswith("_ticks") else ""
            raise fields.fail(
                key,
                f"{reg.name.value} {value}{unit} is outside the {model.name} range "
                f"{reg.low}..{reg.high}",
            )
        values[key] = value
    _check_against_twin(fields, values, joint.name, joint.lower, joint.upper, joint.max_speed,
                        description.profile_speed_fraction)
    return ServoConfig(
        joint=joint.name,
        id=servo_id,
        model=model,
        direction=direction,
        current_limit=values.pop("current_limit", None),
        **values,
    )


def _check_against_twin(
    fields: _Fields,
    values: Mapping[str, int],
    joint: str,
    lower: float,
    upper: float,
    max_speed: float,
    profile_fraction: float,
) -> None:
    low, high = values["min_position_ticks"], values["max_position_ticks"]
    if low >= high:
        raise fields.fail(
            "min_position_ticks",
            f"Min Position Limit {low} ticks is not below Max Position Limit {high} ticks",
        )
    # The servo's window must lie inside the twin's joint range, so that nothing the
    # firmware allows is beyond what the policy was trained on.
    if ticks_to_rad(low) < lower - 1e-9:
        raise fields.fail(
            "min_position_ticks",
            f"Min Position Limit {low} ticks ({math.degrees(ticks_to_rad(low)):.1f} deg) is "
            f"below the twin's lower limit {math.degrees(lower):.1f} deg for {joint!r}; "
            f"use at least {rad_to_ticks(lower) + (ticks_to_rad(rad_to_ticks(lower)) < lower)}",
        )
    if ticks_to_rad(high) > upper + 1e-9:
        raise fields.fail(
            "max_position_ticks",
            f"Max Position Limit {high} ticks ({math.degrees(ticks_to_rad(high)):.1f} deg) is "
            f"above the twin's upper limit {math.degrees(upper):.1f} deg for {joint!r}; "
            f"use at most {rad_to_ticks(upper) - (ticks_to_rad(rad_to_ticks(upper)) > upper)}",
        )
    velocity = values["velocity_limit"]
    if velocity * RAD_S_PER_VELOCITY_UNIT < max_speed:
        needed = math.ceil(max_speed / RAD_S_PER_VELOCITY_UNIT)
        raise fields.fail(
            "velocity_limit",
            f"Velocity Limit {velocity} (x0.229 rpm = {velocity * RAD_S_PER_VELOCITY_UNIT:.2f} "
            f"rad/s) is below the description's max_speed {max_speed:.2f} rad/s for {joint!r}; "
            f"use at least {needed}",
        )
    profile = values["profile_velocity"]
    if profile > velocity:
        raise fields.fail(
            "profile_velocity",
            f"Profile Velocity {profile} is above the Velocity Limit {velocity} (both x0.229 "
            "rpm): the profile asks for a speed the limit never allows, so the twin's and the "
            f"servo's motions differ; use at most {velocity} (0: up to the limit)",
        )
    # The twin's setpoints cruise at the description's profile speed; a servo whose profile
    # differs moves otherwise than every motion the policy was trained and judged on.
    twin_profile = round(max_speed * profile_fraction / RAD_S_PER_VELOCITY_UNIT)
    if profile != twin_profile:
        raise fields.fail(
            "profile_velocity",
            f"Profile Velocity {profile} (x0.229 rpm = {profile * RAD_S_PER_VELOCITY_UNIT:.2f} "
            f"rad/s) is not the twin's profile speed for {joint!r}, "
            f"{max_speed * profile_fraction:.2f} rad/s (the description's "
            f"profile_speed_fraction {profile_fraction:g} of max_speed {max_speed:.2f}); "
            f"use {twin_profile}",
        )
