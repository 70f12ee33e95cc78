"""The real dynamixel-sdk client against the emulator, one instruction at a time."""

from __future__ import annotations

import pytest
from dynamixel_sdk import (
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupBulkRead,
    GroupBulkWrite,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
)

from hil.dynamixel.control_table import ALERT_BIT, Reg
from hil.emulator.chain import EmulatedChain
from hil.emulator.protocol import ErrorNumber
from hil.emulator.serial_port import EmulatedPortHandler
from tests.dynamixel_fixtures import ManualClock, rig_firmware

PRESENT_POSITION, GOAL_POSITION, TORQUE_ENABLE, VELOCITY_LIMIT = 132, 116, 64, 44


@pytest.fixture
def sdk() -> tuple[EmulatedPortHandler, PacketHandler, EmulatedChain]:
    chain = EmulatedChain.from_config(rig_firmware(), clock=ManualClock())
    port = EmulatedPortHandler(chain)
    assert port.openPort()
    return port, PacketHandler(2.0), chain


Sdk = tuple[EmulatedPortHandler, PacketHandler, EmulatedChain]


def test_ping_returns_model_number(sdk: Sdk) -> None:
    port, ph, _ = sdk
    assert ph.ping(port, 1) == (1120, COMM_SUCCESS, 0)
    assert ph.ping(port, 7) == (1020, COMM_SUCCESS, 0)
    assert ph.ping(port, 12) == (1060, COMM_SUCCESS, 0)
    assert ph.ping(port, 40)[1] == COMM_RX_TIMEOUT


def test_broadcast_ping_finds_every_servo(sdk: Sdk) -> None:
    port, ph, _ = sdk
    found, result = ph.broadcastPing(port)
    assert result == COMM_SUCCESS
    assert sorted(found) == list(range(1, 13))
    assert found[7] == [1020, 46]


def test_read_and_write(sdk: Sdk) -> None:
    port, ph, chain = sdk
    assert ph.read4ByteTxRx(port, 2, VELOCITY_LIMIT) == (117, COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 2, VELOCITY_LIMIT, 200) == (COMM_SUCCESS, 0)
    assert chain.servo(2).get(Reg.VELOCITY_LIMIT) == 200
    assert ph.read1ByteTxRx(port, 2, 6) == (46, COMM_SUCCESS, 0)  # firmware version


def test_eeprom_write_refused_while_torque_is_on(sdk: Sdk) -> None:
    port, ph, chain = sdk
    assert ph.write1ByteTxRx(port, 3, TORQUE_ENABLE, 1) == (COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 3, VELOCITY_LIMIT, 200) == (COMM_SUCCESS, ErrorNumber.ACCESS)
    assert chain.servo(3).get(Reg.VELOCITY_LIMIT) == 117


def test_range_length_and_read_only_errors(sdk: Sdk) -> None:
    port, ph, _ = sdk
    assert ph.write4ByteTxRx(port, 1, VELOCITY_LIMIT, 2000)[1] == ErrorNumber.DATA_RANGE
    assert ph.write2ByteTxRx(port, 1, VELOCITY_LIMIT, 200)[1] == ErrorNumber.DATA_LENGTH
    assert ph.write4ByteTxRx(port, 1, PRESENT_POSITION, 0)[1] == ErrorNumber.ACCESS


def test_reg_write_waits_for_action(sdk: Sdk) -> None:
    port, ph, chain = sdk
    assert ph.regWriteTxRx(port, 4, 65, 1, [1]) == (COMM_SUCCESS, 0)
    assert chain.servo(4).get(Reg.LED) == 0
    assert chain.servo(4).get(Reg.REGISTERED_INSTRUCTION) == 1
    assert ph.action(port, 4) == COMM_SUCCESS
    assert chain.servo(4).get(Reg.LED) == 1
    assert chain.servo(4).get(Reg.REGISTERED_INSTRUCTION) == 0


def test_sync_write_then_sync_read(sdk: Sdk) -> None:
    port, ph, _ = sdk
    writer = GroupSyncWrite(port, ph, 65, 1)
    for servo_id in (1, 5, 9):
        assert writer.addParam(servo_id, [1])
    assert writer.txPacket() == COMM_SUCCESS
    reader = GroupSyncRead(port, ph, 65, 1)
    for servo_id in (1, 2, 5, 9):
        reader.addParam(servo_id)
    assert reader.txRxPacket() == COMM_SUCCESS
    assert [reader.getData(i, 65, 1) for i in (1, 2, 5, 9)] == [1, 0, 1, 1]


def test_fast_sync_read_returns_every_servo(sdk: Sdk) -> None:
    port, ph, chain = sdk
    chain.servo(6).set(Reg.PRESENT_POSITION, 2222)
    reader = GroupSyncRead(port, ph, 128, 8)
    for servo_id in range(1, 13):
        reader.addParam(servo_id)
    assert reader.fastSyncRead() == COMM_SUCCESS
    assert reader.getData(6, PRESENT_POSITION, 4) == 2222
    assert reader.getData(12, PRESENT_POSITION, 4) == 2048


def test_bulk_write_then_bulk_and_fast_bulk_read(sdk: Sdk) -> None:
    port, ph, _ = sdk
    writer = GroupBulkWrite(port, ph)
    assert writer.addParam(1, 65, 1, [1])
    assert writer.addParam(2, 112, 4, [50, 0, 0, 0])
    assert writer.txPacket() == COMM_SUCCESS
    reader = GroupBulkRead(port, ph)
    assert reader.addParam(1, 65, 1)
    assert reader.addParam(2, 112, 4)
    assert reader.txRxPacket() == COMM_SUCCESS
    assert (reader.getData(1, 65, 1), reader.getData(2, 112, 4)) == (1, 50)
    assert reader.fastBulkRead() == COMM_SUCCESS
    assert (reader.getData(1, 65, 1), reader.getData(2, 112, 4)) == (1, 50)


def test_reboot_clears_a_hardware_error_and_ram(sdk: Sdk) -> None:
    port, ph, chain = sdk
    servo = chain.servo(8)
    ph.write1ByteTxRx(port, 8, TORQUE_ENABLE, 1)
    servo.latch_hardware_error(0x20)
    assert not servo.torque_enabled
    # torque stays off until reboot; every status carries the Alert bit
    assert ph.write1ByteTxRx(port, 8, TORQUE_ENABLE, 1) == (
        COMM_SUCCESS,
        ALERT_BIT | ErrorNumber.RESULT_FAIL,
    )
    assert ph.reboot(port, 8) == (COMM_SUCCESS, ALERT_BIT)
    assert ph.read1ByteTxRx(port, 8, 70) == (0, COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 8, TORQUE_ENABLE, 1) == (COMM_SUCCESS, 0)
    assert servo.get(Reg.VELOCITY_LIMIT) == 117  # EEPROM survives a reboot


def test_factory_reset_keeps_what_the_option_says() -> None:
    # a real clock: after the reset the servo answers 500 us late (factory Return Delay)
    chain = EmulatedChain.from_config(rig_firmware())
    port = EmulatedPortHandler(chain)
    assert port.openPort()
    ph = PacketHandler(2.0)
    assert ph.factoryReset(port, 5, 0x02) == (COMM_SUCCESS, 0)
    servo = chain.servo(5)
    assert servo.get(Reg.VELOCITY_LIMIT) == 128  # XM540-W270 factory value
    assert servo.get(Reg.RETURN_DELAY_TIME) == 250
    assert servo.id == 5
    assert ph.factoryReset(port, 5, 0xFF) == (COMM_SUCCESS, 0)
    assert servo.id == 1  # factory ID; the servo now clashes with id 1


def test_status_return_level_zero_answers_only_ping(sdk: Sdk) -> None:
    port, ph, _ = sdk
    ph.write1ByteTxRx(port, 9, 68, 0)
    assert ph.read1ByteTxRx(port, 9, 68)[1] == COMM_RX_TIMEOUT
    assert ph.ping(port, 9)[1] == COMM_SUCCESS


def test_corrupted_instruction_is_answered_with_crc_error(sdk: Sdk) -> None:
    port, _, chain = sdk
    packet = bytearray.fromhex("FF FF FD 00 01 03 00 01 19 4E")
    packet[-1] ^= 0xFF
    replies = chain.receive(bytes(packet), port.baudrate)
    assert [r.data[8] for r in replies] == [ErrorNumber.CRC]


def test_servos_at_another_baud_rate_do_not_hear(sdk: Sdk) -> None:
    port, ph, _ = sdk
    assert port.setBaudRate(57600)
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
    assert port.setBaudRate(1_000_000)
    assert ph.ping(port, 1)[1] == COMM_SUCCESS


def test_status_with_a_header_pattern_is_stuffed_and_the_sdk_unstuffs_it(sdk: Sdk) -> None:
    port, ph, chain = sdk
    chain.servo(3).set(Reg.MODEL_INFORMATION, 0x00FDFFFF)  # bytes FF FF FD 00
    assert port.ser is not None
    before = port.ser.bytes_read
    assert ph.read4ByteTxRx(port, 3, 2) == (0x00FDFFFF, COMM_SUCCESS, 0)
    assert port.ser.bytes_read - before == 11 + 4 + 1  # one stuffing byte
