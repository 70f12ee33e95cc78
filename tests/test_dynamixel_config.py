"""Firmware config loading: the shipped files validate; each bad file fails, naming
file, servo and field, before any byte is sent."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from hil.dynamixel.config import load_firmware_config
from hil.dynamixel.control_table import DRIVE_MODE_REVERSE, Reg
from hil.dynamixel.errors import FirmwareConfigError
from hil.dynamixel.units import (
    RAD_S2_PER_ACCELERATION_UNIT,
    RAD_S_PER_VELOCITY_UNIT,
    ticks_to_rad,
)
from sim.description import load_description
from tests.dynamixel_fixtures import edited_config, rig_firmware


def test_shipped_config_matches_the_rig_description() -> None:
    config = rig_firmware()
    description = load_description("rig")
    assert config.joint_names == description.joint_names
    assert len(set(config.ids)) == len(config.ids) == 12
    for servo, joint in zip(config.servos, description.joints, strict=True):
        assert servo.model.name == joint.servo
        limit = servo.model.register(Reg.MAX_POSITION_LIMIT)
        assert limit.low <= servo.min_position_ticks < servo.max_position_ticks <= limit.high
        assert ticks_to_rad(servo.min_position_ticks) >= joint.lower
        assert ticks_to_rad(servo.max_position_ticks) <= joint.upper
        assert servo.velocity_limit * RAD_S_PER_VELOCITY_UNIT >= joint.max_speed
        # The twin's setpoints accelerate as the servo's profile does.
        assert servo.profile_acceleration * RAD_S2_PER_ACCELERATION_UNIT == pytest.approx(
            joint.max_acceleration, rel=1e-3)


def test_eeprom_values_carry_direction_and_return_delay() -> None:
    config = rig_firmware()
    servo = config.servos[0]
    values = dict(servo.eeprom_values(config.bus))
    assert values[Reg.RETURN_DELAY_TIME] == config.bus.return_delay_time_us // 2
    assert values[Reg.MIN_POSITION_LIMIT] == servo.min_position_ticks
    reversed_servo = type(servo)(**{**servo.__dict__, "direction": -1})
    assert dict(reversed_servo.eeprom_values(config.bus))[Reg.DRIVE_MODE] == DRIVE_MODE_REVERSE


def _set(index: int, **changes: Any):  # type: ignore[no-untyped-def]
    def edit(servos: list[dict[str, Any]]) -> None:
        servos[index].update(changes)

    return edit


SERVO_CASES = [
    (
        _set(1, max_position_ticks=5000),
        "servo 'left_knee' (id 2): max_position_ticks: Max Position Limit 5000 ticks is "
        "outside the XM540-W270 range 0..4095",
    ),
    (
        _set(1, id=1),
        "servo 'left_knee' (id 1): id: duplicate ID, already used by 'left_ankle_pitch'",
    ),
    (
        _set(0, min_position_ticks=2700),
        "servo 'left_ankle_pitch' (id 1): min_position_ticks: Min Position Limit 2700 ticks is "
        "not below Max Position Limit 2673 ticks",
    ),
    (
        _set(1, min_position_ticks=1900),
        "servo 'left_knee' (id 2): min_position_ticks: Min Position Limit 1900 ticks (-13.0 deg) "
        "is below the twin's lower limit",
    ),
    (
        _set(9, max_position_ticks=4000),
        "servo 'neck_yaw' (id 10): max_position_ticks: Max Position Limit 4000 ticks",
    ),
    (_set(0, colour="red"), "servo 'left_ankle_pitch' (id 1): colour: unknown key"),
    (
        _set(0, velocity_limit=True),
        "servo 'left_ankle_pitch' (id 1): velocity_limit: expected int, got bool True",
    ),
    (_set(0, id="one"), "servos[0]: id: expected int, got str 'one'"),
    (_set(0, model="XM430-W999"), "model: unknown Dynamixel model 'XM430-W999'"),
    (
        _set(6, model="XM540-W270"),
        "servo 'waist_yaw' (id 7): model: XM540-W270 differs from the description's XM430-W350",
    ),
    (
        _set(0, velocity_limit=100),
        "servo 'left_ankle_pitch' (id 1): velocity_limit: Velocity Limit 100 (x0.229 rpm = 2.40 "
        "rad/s) is below the description's max_speed 2.80 rad/s for 'left_ankle_pitch'; use at "
        "least 117",
    ),
    (_set(9, current_limit=500), "servo 'neck_yaw' (id 10): current_limit: unknown key"),
    (_set(0, direction=0), "direction: 0 must be 1 or -1"),
    (_set(0, joint="left_elbow"), "servos[0]: joint: 'left_elbow' is not a joint of description"),
    (lambda servos: servos.pop(3), "servos: no servo for joint(s) right_hip_pitch"),
    (lambda servos: servos[0].pop("profile_velocity"), "profile_velocity: missing"),
    (_set(0, velocity_limit=120, profile_velocity=121),
     "profile_velocity: Profile Velocity 121 is above the Velocity Limit 120"),
    (_set(6, profile_velocity=180),
     "servo 'waist_yaw' (id 7): profile_velocity: Profile Velocity 180 (x0.229 rpm = 4.32 "
     "rad/s) is not the twin's profile speed for 'waist_yaw', 3.65 rad/s (the description's "
     "profile_speed_fraction 0.85 of max_speed 4.30); use 152"),
    (_set(0, profile_velocity=0), "profile_velocity: Profile Velocity 0 (x0.229 rpm = 0.00"),
]


@pytest.mark.parametrize(("edit", "message"), SERVO_CASES)
def test_bad_servo_file_is_refused_naming_file_servo_and_field(
    tmp_path: Path, edit: Any, message: str
) -> None:
    path = edited_config(tmp_path, servo_edit=edit)
    with pytest.raises(FirmwareConfigError, match=re.escape(message)) as info:
        load_firmware_config(path)
    assert str(info.value).startswith(str(tmp_path / "servos.yaml"))


BUS_CASES = [
    ({"baud_rate": 1_234_567}, "bus file: baud_rate: 1234567 is not a Dynamixel baud rate"),
    ({"protocol_version": 1.0}, "protocol_version: only Protocol 2.0 is supported"),
    ({"return_delay_time_us": 3}, "return_delay_time_us: 3 us is not an even number 0..508"),
    ({"bus_watchdog_ms": 30}, "bus_watchdog_ms: 30 ms is not a multiple of 20"),
    ({"retries": -1}, "retries: -1 is outside 0..10"),
    ({"speed": 3}, "bus file: speed: unknown key"),
    ({"fast_sync_read": "yes"}, "fast_sync_read: expected bool, got str 'yes'"),
    ({"description": "robot_dog"}, "bus file: description: "),
]


@pytest.mark.parametrize(("change", "message"), BUS_CASES)
def test_bad_bus_file_is_refused(tmp_path: Path, change: dict[str, Any], message: str) -> None:
    path = edited_config(tmp_path, bus_edit=lambda raw: raw.update(change))
    with pytest.raises(FirmwareConfigError, match=re.escape(message)) as info:
        load_firmware_config(path)
    assert str(info.value).startswith(str(path))


def test_a_servo_file_given_for_the_bus_file_is_explained(tmp_path: Path) -> None:
    servo_file = tmp_path / "servos.yaml"
    edited_config(tmp_path)
    with pytest.raises(FirmwareConfigError, match=r"servos\.yaml: this is a servo file .* give "
                       r"the bus file that names it"):
        load_firmware_config(servo_file)


def test_a_key_written_twice_is_refused(tmp_path: Path) -> None:
    path = edited_config(tmp_path)
    path.write_text(path.read_text() + "retries: 5\n")
    with pytest.raises(FirmwareConfigError, match=r"bus\.yaml: not valid YAML: key 'retries' "
                       r"appears twice \(lines \d+ and \d+\); keep one"):
        load_firmware_config(path)


def test_unreadable_and_malformed_files_are_named(tmp_path: Path) -> None:
    with pytest.raises(FirmwareConfigError, match=r"nothere\.yaml: cannot read"):
        load_firmware_config(tmp_path / "nothere.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("port: [unclosed\n")
    with pytest.raises(FirmwareConfigError, match=r"bad\.yaml: not valid YAML"):
        load_firmware_config(bad)
