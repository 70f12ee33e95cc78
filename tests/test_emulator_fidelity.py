"""Firmware rules that matter to safety, through the real dynamixel-sdk, as the e-manual says.

Goal Position against the position limits, Operating Mode changes, the Bus Watchdog,
Indirect Address/Data and the Clear instruction (citations in ``hil.emulator.servo``).
"""

from __future__ import annotations

import pytest
from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler

from hil.dynamixel.control_table import OperatingMode, Reg
from hil.emulator.chain import EmulatedChain
from hil.emulator.protocol import ErrorNumber
from hil.emulator.serial_port import EmulatedPortHandler
from tests.dynamixel_fixtures import ManualClock, rig_firmware

OPERATING_MODE, TORQUE_ENABLE, BUS_WATCHDOG = 11, 64, 98
GOAL_PWM, GOAL_VELOCITY, PROFILE_ACCELERATION, PROFILE_VELOCITY = 100, 104, 108, 112
GOAL_POSITION, PRESENT_POSITION = 116, 132
INDIRECT_ADDRESS_1, INDIRECT_DATA_1 = 168, 224
INDIRECT_ADDRESS_29, INDIRECT_DATA_29 = 578, 634
KNEE, WAIST_YAW, XL430_ID = 2, 7, 12  # XM540-W270, XM430-W350, XL430-W250

Rig = tuple[EmulatedPortHandler, PacketHandler, EmulatedChain, ManualClock]


@pytest.fixture
def rig() -> Rig:
    clock = ManualClock()
    chain = EmulatedChain.from_config(rig_firmware(), clock=clock)
    port = EmulatedPortHandler(chain)
    assert port.openPort()
    return port, PacketHandler(2.0), chain, clock


def ok(result: tuple[int, int]) -> None:
    assert result == (COMM_SUCCESS, ErrorNumber.NONE)


def present(rig: Rig, servo_id: int) -> int:
    port, ph, _, _ = rig
    value, result, error = ph.read4ByteTxRx(port, servo_id, PRESENT_POSITION)
    assert (result, error) == (COMM_SUCCESS, 0)
    return int(value) - (1 << 32) if value >= 1 << 31 else int(value)


def to_mode(rig: Rig, servo_id: int, mode: OperatingMode) -> None:
    port, ph, _, _ = rig
    ok(ph.write1ByteTxRx(port, servo_id, TORQUE_ENABLE, 0))
    ok(ph.write1ByteTxRx(port, servo_id, OPERATING_MODE, mode))


def move_to(rig: Rig, servo_id: int, goal_ticks: int, seconds: float = 5.0) -> None:
    """Send a goal (ticks) and let the emulated time run until the servo stops there."""
    port, ph, _, clock = rig
    ok(ph.write4ByteTxRx(port, servo_id, GOAL_POSITION, goal_ticks & 0xFFFFFFFF))
    for _ in range(int(seconds / 0.05)):  # a read each 50 ms keeps the watchdog fed
        clock.advance(0.05)
        if present(rig, servo_id) == goal_ticks:
            return
    raise AssertionError(f"servo {servo_id} did not reach {goal_ticks}")


# -- Goal Position and the position limits ---------------------------------------------
def test_a_goal_outside_the_position_limits_is_refused_and_the_old_goal_kept(rig: Rig) -> None:
    port, ph, chain, _ = rig
    limits = rig_firmware().servos[KNEE - 1]
    ok(ph.write4ByteTxRx(port, KNEE, GOAL_POSITION, 3000))
    assert ph.write4ByteTxRx(port, KNEE, GOAL_POSITION, limits.max_position_ticks + 1) == (
        COMM_SUCCESS, ErrorNumber.DATA_RANGE)
    assert ph.write4ByteTxRx(port, KNEE, GOAL_POSITION, limits.min_position_ticks - 1) == (
        COMM_SUCCESS, ErrorNumber.DATA_RANGE)
    assert chain.servo(KNEE).get(Reg.GOAL_POSITION) == 3000
    ok(ph.write4ByteTxRx(port, KNEE, GOAL_POSITION, limits.max_position_ticks))


def test_a_sync_write_outside_the_limits_is_dropped_without_a_word(rig: Rig) -> None:
    # A sync write has no status packet: the host never learns its goal was refused.
    port, ph, chain, _ = rig
    writer = GroupSyncWrite(port, ph, GOAL_POSITION, 4)
    writer.addParam(KNEE, list((3000).to_bytes(4, "little")))
    writer.addParam(WAIST_YAW, list((4000).to_bytes(4, "little")))  # limit 3072
    assert writer.txPacket() == COMM_SUCCESS
    assert chain.servo(KNEE).get(Reg.GOAL_POSITION) == 3000
    assert chain.servo(WAIST_YAW).get(Reg.GOAL_POSITION) == 2048


def test_the_position_limits_do_not_bind_in_extended_position_mode(rig: Rig) -> None:
    port, ph, _, _ = rig
    to_mode(rig, WAIST_YAW, OperatingMode.EXTENDED_POSITION)
    ok(ph.write1ByteTxRx(port, WAIST_YAW, TORQUE_ENABLE, 1))
    move_to(rig, WAIST_YAW, 5000)  # beyond Max Position Limit 3072, and beyond one turn
    assert ph.write4ByteTxRx(port, WAIST_YAW, GOAL_POSITION, 1_048_576) == (
        COMM_SUCCESS, ErrorNumber.DATA_RANGE)


# -- Operating Mode -----------------------------------------------------------------------
def test_operating_mode_changes_only_with_torque_off_and_only_to_a_mode_the_model_has(
    rig: Rig,
) -> None:
    port, ph, chain, _ = rig
    ok(ph.write1ByteTxRx(port, KNEE, TORQUE_ENABLE, 1))
    assert ph.write1ByteTxRx(port, KNEE, OPERATING_MODE, OperatingMode.VELOCITY) == (
        COMM_SUCCESS, ErrorNumber.ACCESS)
    ok(ph.write1ByteTxRx(port, KNEE, TORQUE_ENABLE, 0))
    assert ph.write1ByteTxRx(port, KNEE, OPERATING_MODE, 2)[1] == ErrorNumber.DATA_RANGE
    # The XL430 has no current sensing: no Current nor Current-based Position mode.
    for mode in (OperatingMode.CURRENT, OperatingMode.CURRENT_BASED_POSITION):
        assert ph.write1ByteTxRx(port, XL430_ID, OPERATING_MODE, mode)[1] == (
            ErrorNumber.DATA_RANGE)
    assert chain.servo(XL430_ID).operating_mode == OperatingMode.POSITION
    ok(ph.write1ByteTxRx(port, XL430_ID, OPERATING_MODE, OperatingMode.PWM))


def test_a_mode_change_resets_the_profile_and_goal_pwm(rig: Rig) -> None:
    port, ph, chain, _ = rig
    servo = chain.servo(KNEE)
    assert servo.get(Reg.PROFILE_VELOCITY) == 99  # rig_servos.yaml
    ok(ph.write1ByteTxRx(port, KNEE, OPERATING_MODE, OperatingMode.POSITION))  # no change
    assert servo.get(Reg.PROFILE_VELOCITY) == 99  # rig_servos.yaml
    ok(ph.write2ByteTxRx(port, KNEE, GOAL_PWM, 100))
    to_mode(rig, KNEE, OperatingMode.VELOCITY)
    assert ph.read4ByteTxRx(port, KNEE, PROFILE_VELOCITY)[0] == 0
    assert ph.read4ByteTxRx(port, KNEE, PROFILE_ACCELERATION)[0] == 0
    assert servo.get(Reg.GOAL_PWM) == servo.get(Reg.PWM_LIMIT)
    assert servo.get(Reg.GOAL_CURRENT) == servo.get(Reg.CURRENT_LIMIT)


def test_velocity_mode_follows_goal_velocity_past_the_position_limits(rig: Rig) -> None:
    port, ph, _, clock = rig
    to_mode(rig, WAIST_YAW, OperatingMode.VELOCITY)
    ok(ph.write4ByteTxRx(port, WAIST_YAW, PROFILE_ACCELERATION, 100))
    ok(ph.write1ByteTxRx(port, WAIST_YAW, TORQUE_ENABLE, 1))
    start = present(rig, WAIST_YAW)
    ok(ph.write4ByteTxRx(port, WAIST_YAW, GOAL_VELOCITY, 100))  # 22.9 rpm
    assert ph.write4ByteTxRx(port, WAIST_YAW, GOAL_VELOCITY, 181)[1] == ErrorNumber.DATA_RANGE
    positions = []
    for _ in range(30):
        clock.advance(0.1)
        positions.append(present(rig, WAIST_YAW))
    # 22.9 rpm is 1563 ticks/s, reached after 0.064 s at 100 x 214.577 rev/min^2.
    assert positions[-1] - positions[-11] == pytest.approx(1563, rel=0.01)
    assert positions[-1] > start + 4096 > 3072  # no position limit, no turn limit
    ok(ph.write4ByteTxRx(port, WAIST_YAW, GOAL_VELOCITY, 0))
    clock.advance(0.2)
    stopped = present(rig, WAIST_YAW)
    clock.advance(0.2)
    assert present(rig, WAIST_YAW) == stopped


def test_current_and_pwm_modes_are_not_driven_toward_a_goal(rig: Rig) -> None:
    port, ph, _, clock = rig
    to_mode(rig, KNEE, OperatingMode.PWM)
    ok(ph.write1ByteTxRx(port, KNEE, TORQUE_ENABLE, 1))
    start = present(rig, KNEE)
    ok(ph.write4ByteTxRx(port, KNEE, GOAL_POSITION, 3000))
    clock.advance(0.5)
    assert present(rig, KNEE) == start


def test_switching_to_position_mode_brings_present_position_within_one_turn(rig: Rig) -> None:
    port, ph, _, _ = rig
    to_mode(rig, WAIST_YAW, OperatingMode.EXTENDED_POSITION)
    ok(ph.write1ByteTxRx(port, WAIST_YAW, TORQUE_ENABLE, 1))
    move_to(rig, WAIST_YAW, 5000)
    to_mode(rig, WAIST_YAW, OperatingMode.POSITION)
    assert present(rig, WAIST_YAW) == 5000 - 4096


# -- Bus Watchdog ---------------------------------------------------------------------------
def test_the_watchdog_runs_only_with_torque_on(rig: Rig) -> None:
    port, ph, _, clock = rig
    ok(ph.write1ByteTxRx(port, KNEE, BUS_WATCHDOG, 5))  # 100 ms
    clock.advance(1.0)
    assert ph.read1ByteTxRx(port, KNEE, BUS_WATCHDOG)[0] == 5
    ok(ph.write1ByteTxRx(port, KNEE, TORQUE_ENABLE, 1))
    clock.advance(0.09)
    ph.ping(port, KNEE)  # any instruction packet to the servo feeds it
    clock.advance(0.09)
    ph.ping(port, WAIST_YAW)  # one to another servo does not
    clock.advance(0.02)
    assert ph.read1ByteTxRx(port, KNEE, BUS_WATCHDOG)[0] == 0xFF  # -1: it fired first


def test_a_tripped_watchdog_leaves_the_profile_at_zero(rig: Rig) -> None:
    # The host that clears the watchdog must write its profile again, or the next goal
    # is taken at the servo's full speed.
    port, ph, _, clock = rig
    ok(ph.write1ByteTxRx(port, KNEE, TORQUE_ENABLE, 1))
    ok(ph.write1ByteTxRx(port, KNEE, BUS_WATCHDOG, 5))
    clock.advance(0.2)
    assert ph.read1ByteTxRx(port, KNEE, BUS_WATCHDOG)[0] == 0xFF  # -1
    assert ph.write4ByteTxRx(port, KNEE, GOAL_POSITION, 3000)[1] == ErrorNumber.DATA_RANGE
    assert ph.read4ByteTxRx(port, KNEE, PROFILE_VELOCITY)[0] == 0
    assert ph.read4ByteTxRx(port, KNEE, PROFILE_ACCELERATION)[0] == 0
    ok(ph.write1ByteTxRx(port, KNEE, BUS_WATCHDOG, 0))
    ok(ph.write4ByteTxRx(port, KNEE, GOAL_POSITION, 3000))


def test_a_tripped_watchdog_stops_a_servo_in_velocity_mode(rig: Rig) -> None:
    port, ph, _, clock = rig
    to_mode(rig, WAIST_YAW, OperatingMode.VELOCITY)
    ok(ph.write1ByteTxRx(port, WAIST_YAW, TORQUE_ENABLE, 1))
    ok(ph.write4ByteTxRx(port, WAIST_YAW, GOAL_VELOCITY, 50))
    ok(ph.write1ByteTxRx(port, WAIST_YAW, BUS_WATCHDOG, 5))
    clock.advance(0.3)
    stopped = present(rig, WAIST_YAW)
    ok(ph.write1ByteTxRx(port, WAIST_YAW, BUS_WATCHDOG, 0))
    clock.advance(0.3)
    assert present(rig, WAIST_YAW) == stopped  # until a new Goal Velocity comes


# -- Indirect Address / Indirect Data ---------------------------------------------------------
def indirect_map(rig: Rig, servo_id: int, entry: int, targets: range) -> None:
    port, ph, _, _ = rig
    for n, target in enumerate(targets):
        ok(ph.write2ByteTxRx(port, servo_id, entry + 2 * n, target))


def test_indirect_data_writes_the_register_it_points_at_with_its_rules(rig: Rig) -> None:
    port, ph, chain, _ = rig
    indirect_map(rig, KNEE, INDIRECT_ADDRESS_1, range(GOAL_POSITION, GOAL_POSITION + 4))
    ok(ph.write4ByteTxRx(port, KNEE, INDIRECT_DATA_1, 3000))
    assert chain.servo(KNEE).get(Reg.GOAL_POSITION) == 3000
    assert ph.write4ByteTxRx(port, KNEE, INDIRECT_DATA_1, 4000)[1] == ErrorNumber.DATA_RANGE
    assert ph.write2ByteTxRx(port, KNEE, INDIRECT_DATA_1, 0)[1] == ErrorNumber.DATA_LENGTH
    assert chain.servo(KNEE).get(Reg.GOAL_POSITION) == 3000
    indirect_map(rig, KNEE, INDIRECT_ADDRESS_29, range(PRESENT_POSITION, PRESENT_POSITION + 4))
    assert ph.write4ByteTxRx(port, KNEE, INDIRECT_DATA_29, 0)[1] == ErrorNumber.ACCESS


def test_indirect_data_reads_and_sync_reads_what_it_points_at(rig: Rig) -> None:
    port, ph, chain, _ = rig
    for servo_id in (KNEE, WAIST_YAW):
        indirect_map(rig, servo_id, INDIRECT_ADDRESS_1, range(TORQUE_ENABLE, TORQUE_ENABLE + 1))
        indirect_map(rig, servo_id, INDIRECT_ADDRESS_1 + 2,
                     range(PRESENT_POSITION, PRESENT_POSITION + 4))
    ok(ph.write1ByteTxRx(port, WAIST_YAW, INDIRECT_DATA_1, 1))  # Torque Enable through it
    assert chain.servo(WAIST_YAW).torque_enabled
    chain.servo(KNEE).set(Reg.PRESENT_POSITION, 2500)
    chain.servo(WAIST_YAW).set(Reg.PRESENT_POSITION, 1500)
    reader = GroupSyncRead(port, ph, INDIRECT_DATA_1, 5)
    for servo_id in (KNEE, WAIST_YAW):
        reader.addParam(servo_id)
    assert reader.txRxPacket() == COMM_SUCCESS
    assert reader.getData(KNEE, INDIRECT_DATA_1, 1) == 0
    assert reader.getData(KNEE, INDIRECT_DATA_1 + 1, 4) == 2500
    assert reader.getData(WAIST_YAW, INDIRECT_DATA_1, 1) == 1
    assert reader.getData(WAIST_YAW, INDIRECT_DATA_1 + 1, 4) == 1500


def test_indirect_addresses_point_only_into_ram_and_reset_on_reboot(rig: Rig) -> None:
    port, ph, chain, clock = rig
    assert ph.write2ByteTxRx(port, KNEE, INDIRECT_ADDRESS_1, 63)[1] == ErrorNumber.DATA_RANGE
    assert ph.write2ByteTxRx(port, KNEE, INDIRECT_ADDRESS_1, 662)[1] == ErrorNumber.DATA_RANGE
    assert ph.write1ByteTxRx(port, KNEE, INDIRECT_ADDRESS_1, 65)[1] == ErrorNumber.DATA_LENGTH
    assert ph.read2ByteTxRx(port, KNEE, INDIRECT_ADDRESS_29)[0] == INDIRECT_DATA_29
    indirect_map(rig, KNEE, INDIRECT_ADDRESS_1, range(65, 66))  # LED
    ok(ph.write1ByteTxRx(port, KNEE, INDIRECT_DATA_1, 1))
    assert ph.reboot(port, KNEE) == (COMM_SUCCESS, 0)
    clock.advance(0.1)
    assert ph.read2ByteTxRx(port, KNEE, INDIRECT_ADDRESS_1)[0] == INDIRECT_DATA_1
    assert ph.read1ByteTxRx(port, KNEE, INDIRECT_DATA_1)[0] == 0
    assert chain.servo(KNEE).get(Reg.LED) == 0


# -- Clear ------------------------------------------------------------------------------------
def test_clear_brings_a_stopped_servo_within_one_turn_and_refuses_a_moving_one(
    rig: Rig,
) -> None:
    port, ph, _, clock = rig
    to_mode(rig, WAIST_YAW, OperatingMode.EXTENDED_POSITION)
    ok(ph.write1ByteTxRx(port, WAIST_YAW, TORQUE_ENABLE, 1))
    move_to(rig, WAIST_YAW, -3000)
    ok(ph.write4ByteTxRx(port, WAIST_YAW, GOAL_POSITION, 0))
    clock.advance(0.2)
    assert ph.clearMultiTurn(port, WAIST_YAW) == (COMM_SUCCESS, ErrorNumber.RESULT_FAIL)
    clock.advance(3.0)
    assert present(rig, WAIST_YAW) == 0
    move_to(rig, WAIST_YAW, 9000)
    clock.advance(0.05)  # Moving reads 0 once the last step is over
    ok(ph.clearMultiTurn(port, WAIST_YAW))
    assert present(rig, WAIST_YAW) == 9000 - 2 * 4096
    clock.advance(0.5)
    assert present(rig, WAIST_YAW) == 9000 - 2 * 4096  # held where it is


def test_clear_is_unknown_to_firmware_before_v42() -> None:
    chain = EmulatedChain.from_config(rig_firmware(), clock=ManualClock(), firmware_version=41)
    port = EmulatedPortHandler(chain)
    assert port.openPort()
    assert PacketHandler(2.0).clearMultiTurn(port, KNEE) == (COMM_SUCCESS,
                                                            ErrorNumber.INSTRUCTION)
