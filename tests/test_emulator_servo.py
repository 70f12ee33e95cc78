"""Properties of one emulated servo's write rules."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from hil.dynamixel.control_table import XM430_W350, Access, Area, Reg, Register
from hil.dynamixel.units import to_unsigned
from hil.emulator.protocol import ErrorNumber
from hil.emulator.servo import EmulatedServo

TABLE = XM430_W350.table_size


@settings(max_examples=300)
@given(
    st.integers(0, TABLE + 4),
    st.binary(min_size=1, max_size=12),
    st.booleans(),
)
def test_a_write_is_all_or_nothing_and_leaves_values_in_range(
    address: int, data: bytes, torque: bool
) -> None:
    servo = EmulatedServo(XM430_W350, 1)
    servo.set(Reg.TORQUE_ENABLE, int(torque))
    before = bytes(servo.memory)
    error = servo.write(address, data)
    if error is not ErrorNumber.NONE:
        assert bytes(servo.memory) == before
        return
    low, high = servo.get(Reg.MIN_POSITION_LIMIT), servo.get(Reg.MAX_POSITION_LIMIT)
    for reg in XM430_W350.registers.values():
        touched = address <= reg.address < address + len(data)
        if not touched:
            continue
        assert reg.access is Access.RW
        assert not (torque and reg.area is Area.EEPROM)
        value = servo.get(reg.name)
        if reg.name is Reg.GOAL_POSITION:
            assert low <= value <= high
        else:
            assert reg.low <= value <= reg.high


RW_REGISTERS = [r for r in XM430_W350.registers.values() if r.access is Access.RW]


@given(st.sampled_from(RW_REGISTERS), st.data(), st.booleans())
def test_an_in_range_write_succeeds_unless_eeprom_with_torque_on(
    reg: Register, data: st.DataObject, torque: bool
) -> None:
    servo = EmulatedServo(XM430_W350, 1)
    servo.set(Reg.TORQUE_ENABLE, int(torque))
    low, high = reg.low, reg.high
    if reg.name is Reg.BUS_WATCHDOG:
        low = 0  # -1 is only ever read
    elif reg.name in (Reg.GOAL_PWM, Reg.GOAL_CURRENT, Reg.GOAL_VELOCITY):
        limit = {Reg.GOAL_PWM: Reg.PWM_LIMIT, Reg.GOAL_CURRENT: Reg.CURRENT_LIMIT}.get(
            reg.name, Reg.VELOCITY_LIMIT
        )
        high = servo.get(limit)
        low = -high
    value = data.draw(st.integers(low, high))
    if reg.name is Reg.OPERATING_MODE:
        value = data.draw(st.sampled_from(sorted(XM430_W350.operating_modes)))
    if reg.name is Reg.TORQUE_ENABLE and torque:
        value = 1  # turning torque off would make the EEPROM case moot
    error = servo.write(reg.address, to_unsigned(value, reg.size).to_bytes(reg.size, "little"))
    if torque and reg.area is Area.EEPROM:
        assert error is ErrorNumber.ACCESS
    else:
        assert error is ErrorNumber.NONE
        if reg.name is not Reg.GOAL_POSITION and reg.name is not Reg.TORQUE_ENABLE:
            assert servo.get(reg.name) == value
