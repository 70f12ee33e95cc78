"""The bus on the real SDK against the emulator: connect, config, per-tick I/O, errors."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

from hil.dynamixel.bus import (
    HOST_JITTER_MS,
    STATE_LENGTH,
    STATUS_BYTES,
    SYNC_READ_BYTES,
    DynamixelBus,
)
from hil.dynamixel.control_table import XL430_W250, XM430_W350, Reg
from hil.dynamixel.errors import (
    CommTimeoutError,
    CorruptPacketError,
    HardwareAlertError,
    ServoMismatchError,
    StatusPacketError,
    VerifyError,
)
from hil.dynamixel.units import rad_to_ticks
from hil.emulator.chain import EmulatedChain, Wire
from hil.emulator.faults import Fault, FaultKind
from hil.emulator.serial_port import EmulatedPortHandler
from hil.emulator.servo import EmulatedServo
from tests.dynamixel_fixtures import ManualClock, bytes_on_wire, emulated_bus, rig_firmware

N = 12


def test_connect_pings_every_servo_and_reports_models() -> None:
    bus, _, _ = emulated_bus(connect=False)
    infos = bus.connect(scan_for_unexpected=False)
    assert list(infos) == list(rig_firmware().joint_names)
    assert infos["waist_yaw"].model_name == "XM430-W350"
    assert infos["neck_roll"].firmware_version == 46
    assert bus.fast_sync_read


def test_connect_names_missing_servo() -> None:
    bus, chain, _ = emulated_bus(connect=False)
    chain.inject(Fault(FaultKind.MISSING, 4))
    with pytest.raises(ServoMismatchError, match=r"servo 'right_hip_pitch' \(id 4\): missing"):
        bus.connect(scan_for_unexpected=False)


def test_connect_names_wrong_model_and_unexpected_servo() -> None:
    config = rig_firmware()
    servos = [EmulatedServo(XL430_W250 if s.id == 7 else s.model, s.id) for s in config.servos]
    servos.append(EmulatedServo(XM430_W350, 20))
    for servo in servos:
        servo.set(Reg.RETURN_DELAY_TIME, 0)
    bus = DynamixelBus(config, EmulatedPortHandler(EmulatedChain(servos)))
    with pytest.raises(ServoMismatchError) as info:
        bus.connect()
    message = str(info.value)
    assert "servo 'waist_yaw' (id 7): is a XL430-W250, the config says XM430-W350" in message
    assert "servo id 20: unexpected XM430-W350 on the bus" in message


def test_apply_config_writes_factory_servos_and_verifies() -> None:
    bus, chain, _ = emulated_bus(preconfigured=False)
    with pytest.raises(
        VerifyError,
        match=re.escape(
            "servo 'left_ankle_pitch' (id 1): Velocity Limit reads 128, the config says 117"
        ),
    ):
        bus.verify_config()
    chain.servo(1).set(Reg.TORQUE_ENABLE, 1)  # EEPROM writes need torque off: apply does it
    bus.apply_config()
    bus.verify_config()
    for servo in rig_firmware().servos:
        emulated = chain.servo(servo.id)
        assert emulated.get(Reg.MIN_POSITION_LIMIT) == servo.min_position_ticks
        assert emulated.get(Reg.MAX_POSITION_LIMIT) == servo.max_position_ticks
        assert emulated.get(Reg.RETURN_DELAY_TIME) == 0
        assert not emulated.torque_enabled


def test_torque_on_holds_present_pose_and_arms_watchdog() -> None:
    bus, chain, _ = emulated_bus(clock=ManualClock())
    chain.servo(5).present_rad = 0.25
    bus.set_torque(True)
    for servo in chain.servos:
        assert servo.torque_enabled
        assert servo.get(Reg.BUS_WATCHDOG) == rig_firmware().bus.bus_watchdog_ms // 20
    assert chain.servo(5).get(Reg.GOAL_POSITION) == rad_to_ticks(0.25)
    bus.set_torque(False)
    assert not any(s.torque_enabled or s.get(Reg.BUS_WATCHDOG) for s in chain.servos)


def test_broadcast_torque_off_reaches_every_servo() -> None:
    bus, chain, _ = emulated_bus(clock=ManualClock())
    bus.set_torque(True)
    bus.broadcast_torque_off()
    assert not any(s.torque_enabled for s in chain.servos)


@pytest.mark.parametrize(("fast", "expected"), [(False, 328), (True, 252)])
def test_bytes_per_tick_are_the_protocol_minimum(fast: bool, expected: int) -> None:
    bus, _, port = emulated_bus(clock=ManualClock())
    bus.fast_sync_read = fast
    before = bytes_on_wire(port)
    bus.write_goal_positions(np.zeros(N))
    bus.read_state()
    assert bytes_on_wire(port) - before == expected
    # goal sync write 14 + 12 x 5 = 74; request 14 + 12 = 26; replies 12 x 19 or 8 + 12 x 12
    assert bus.stats.fast_fallbacks == 0


def test_goals_are_clamped_rounded_and_returned() -> None:
    bus, chain, _ = emulated_bus(clock=ManualClock())
    goals = np.linspace(-2.0, 2.0, N)
    sent = bus.write_goal_positions(goals)
    for i, servo in enumerate(rig_firmware().servos):
        ticks = chain.servo(servo.id).get(Reg.GOAL_POSITION)
        assert servo.min_position_ticks <= ticks <= servo.max_position_ticks
        assert rad_to_ticks(float(sent[i])) == ticks


def test_non_finite_or_misshapen_goals_send_nothing() -> None:
    bus, _, port = emulated_bus(clock=ManualClock())
    before = bytes_on_wire(port)
    bad = np.zeros(N)
    bad[3] = np.nan
    with pytest.raises(ValueError, match="12 finite angles"):
        bus.write_goal_positions(bad)
    with pytest.raises(ValueError, match="12 finite angles"):
        bus.write_goal_positions(np.zeros(11))
    assert bytes_on_wire(port) == before


def test_dropped_replies_time_out_after_counted_retries() -> None:
    bus, chain, _ = emulated_bus()
    bus.patience_s = None  # as once started (connect is patient: nothing moves yet)
    chain.inject(Fault(FaultKind.DROP_REPLY, 3, count=None))
    with pytest.raises(
        CommTimeoutError,
        match=r"servo 'left_hip_pitch' \(id 3\): state read failed after 3 tries: "
        r"There is no status packet",
    ):
        bus.read_state()
    # The first try's fast read comes back short (one servo's block missing), the
    # retries are plain sync reads, which wait for each servo and name the silent one.
    assert bus.stats.retries == 2
    assert bus.stats.corrupt == 1 and bus.stats.timeouts == 2
    assert bus.stats.fast_fallbacks == 1


def test_a_bus_where_no_servo_answers_is_retried_and_named_not_left_busy() -> None:
    # No reply at all (the servos' power off): each try waits for a first reply that never
    # comes, and frees the port for the next, so the tries time out and name the first
    # servo; the SDK's busy flag left set made the last try fail with "Port is in use!".
    bus, chain, _ = emulated_bus()
    bus.patience_s = None
    for servo in chain.servos:
        chain.inject(Fault(FaultKind.DROP_REPLY, servo.id, count=None))
    with pytest.raises(CommTimeoutError, match=r"\(id 1\): state read failed after 3 tries: "
                       r"There is no status packet"):
        bus.read_state()
    assert not bus.port.is_using and bus.stats.timeouts == 2


def test_a_silent_servo_is_named_within_persist_s_however_many_retries() -> None:
    bus, chain, _ = emulated_bus()
    chain.inject(Fault(FaultKind.DROP_REPLY, 3, count=None))
    start = time.monotonic()
    with pytest.raises(CommTimeoutError, match=r"'left_hip_pitch' \(id 3\): state read failed "
                       r"after \d+ tries"):
        bus.read_state(persist_s=0.05)
    elapsed = time.monotonic() - start
    # With the SDK's own timeout (34 ms a missing reply, twice a try: fast, then plain
    # sync read) the three tries took 216 ms; now a try gives the silent servo up once
    # the replies after the first had time to come (its own and the 9 after it, at the
    # measured latency), not after the whole read's wait, so the waits for replies that
    # never came add up to persist_s at most: no try is begun that could not end by it.
    # (The wall clock bound is loose: a loaded machine holds the test up, not the bus.)
    failed = bus.stats.timeouts + bus.stats.corrupt
    assert bus.stats.retries >= 2 and failed == bus.stats.retries + 1
    rest_s = bus.rest_timeout_ms((STATUS_BYTES + STATE_LENGTH) * 10, 10) / 1000
    reply_s = bus.reply_timeout_ms(SYNC_READ_BYTES + N, (STATUS_BYTES + STATE_LENGTH) * N) / 1000
    assert rest_s == pytest.approx(reply_s - HOST_JITTER_MS / 1000 - (26 + 38) * 1e-5)
    assert failed * rest_s < 0.05 + 2 * rest_s < 0.15
    assert elapsed < 1.0, elapsed


def test_a_servo_silent_among_answering_ones_is_waited_for_as_long_as_the_rest_need() -> None:
    bus, chain, port = emulated_bus()
    bus.patience_s = None
    chain.inject(Fault(FaultKind.DROP_REPLY, 3, count=None))
    waits_ms: list[float] = []
    set_timeout = port.setPacketTimeoutMillis

    def recorded(ms: float) -> None:
        waits_ms.append(ms)
        set_timeout(ms)

    port.setPacketTimeoutMillis = recorded  # type: ignore[method-assign]
    with pytest.raises(CommTimeoutError, match=r"\(id 3\): state read failed after 3 tries"):
        bus.read_state()
    status = STATUS_BYTES + STATE_LENGTH
    first = bus.reply_timeout_ms(SYNC_READ_BYTES + N, status * N)
    # Each plain try waits long for the first reply only, then for servo 3's reply and
    # the 9 after it as long as their bytes and the latency need: no host jitter again.
    rest = bus.rest_timeout_ms(status * 10, 10)
    assert waits_ms[-4:] == [first, bus.rest_timeout_ms(status * N, N),
                             bus.rest_timeout_ms(status * 11, 11), rest]
    assert rest < first - HOST_JITTER_MS


@pytest.mark.parametrize("latency_s", [0.0, 0.016])
def test_the_state_read_waits_as_long_as_the_measured_latency_needs(latency_s: float) -> None:
    config = rig_firmware()
    chain = EmulatedChain.from_config(config, wire=Wire(config.bus.baud_rate, latency_s))
    bus = DynamixelBus(config, EmulatedPortHandler(chain))
    bus.connect(scan_for_unexpected=False)
    # The pings at connect measured the latency timer (and a loaded host's delays).
    assert latency_s * 1000 <= bus.latency_ms < latency_s * 1000 + 20
    timeout = bus.reply_timeout_ms(SYNC_READ_BYTES + N, (STATUS_BYTES + STATE_LENGTH) * N)
    assert timeout == pytest.approx((26 + 228) * 0.01 + 2 * bus.latency_ms + 2
                                     + HOST_JITTER_MS)
    for _ in range(25):  # healthy replies are never given up on (no false faults)
        bus.read_state(persist_s=0.05)
    assert bus.stats.timeouts == bus.stats.retries == bus.stats.fast_fallbacks == 0


def test_the_latency_measured_at_connect_is_the_replies_not_the_emulators_catch_up() -> None:
    # The servos ran 10 s without a client; catching their motion up takes the emulator
    # ~0.2 s, which real servos never spend: opening the port does it, not the first ping.
    clock = ManualClock()
    chain = EmulatedChain.from_config(rig_firmware(), clock=clock)
    clock.advance(10.0)
    bus = DynamixelBus(rig_firmware(), EmulatedPortHandler(chain))
    bus.connect(scan_for_unexpected=False)
    assert chain.elapsed_s == 10.0
    assert bus.latency_ms < 50


def test_an_isolated_servo_is_off_and_left_out_of_the_per_tick_transfers() -> None:
    bus, chain, _ = emulated_bus()
    bus.set_torque(True)
    goal = chain.servo(8).get(Reg.GOAL_POSITION)
    bus.isolate(8)
    assert [s.torque_enabled for s in chain.servos] == [True] * 7 + [False] + [True] * 4
    bus.write_goal_positions(np.full(N, 0.1))
    state = bus.read_state()
    assert np.isnan(state.positions[7]) and np.isnan(state.velocities[7])
    assert np.all(np.isfinite(np.delete(state.positions, 7)))
    assert chain.servo(8).get(Reg.GOAL_POSITION) == goal  # it got no goal
    assert chain.servo(1).get(Reg.GOAL_POSITION) == rad_to_ticks(0.1)
    assert bus.isolated.tolist() == [False] * 7 + [True] + [False] * 4
    assert bus.stats.fast_fallbacks == 0  # the fast sync read asks the other 11 only
    bus.connect(scan_for_unexpected=False)
    assert not bus.isolated.any()


def test_a_corrupt_crc_is_retried_and_counted() -> None:
    bus, chain, _ = emulated_bus()
    chain.inject(Fault(FaultKind.CORRUPT_CRC, 2, count=1))
    assert bus.read_register(rig_firmware().servos[1], Reg.VELOCITY_LIMIT) == 117
    assert (bus.stats.corrupt, bus.stats.retries) == (1, 1)


def test_a_garbled_fast_read_falls_back_to_sync_read() -> None:
    bus, chain, _ = emulated_bus()
    chain.inject(Fault(FaultKind.GARBLE_BYTE, 6, count=1))
    state = bus.read_state()
    assert state.positions.shape == (N,)
    assert bus.stats.fast_fallbacks == 1 and bus.stats.retries == 1  # the retry: plain


def test_persistent_garbling_raises_corrupt_packet_naming_the_servo() -> None:
    bus, chain, _ = emulated_bus()
    chain.inject(Fault(FaultKind.GARBLE_BYTE, 11, count=None))
    with pytest.raises(CorruptPacketError, match=r"servo 'neck_pitch' \(id 11\): read Velocity"):
        bus.read_register(rig_firmware().servos[10], Reg.VELOCITY_LIMIT)


def test_a_late_reply_is_retried() -> None:
    bus, chain, _ = emulated_bus()
    chain.inject(Fault(FaultKind.DELAY_REPLY, 12, count=1, delay_s=0.2))
    assert bus.read_register(rig_firmware().servos[11], Reg.ID) == 12
    assert (bus.stats.timeouts, bus.stats.retries) == (1, 1)


def test_status_error_is_decoded_and_not_retried() -> None:
    bus, _, _ = emulated_bus()
    with pytest.raises(
        StatusPacketError,
        match=r"servo 'left_ankle_pitch' \(id 1\): write Velocity Limit = 5000 failed: "
        r"Data Range Error",
    ):
        bus.write_register(rig_firmware().servos[0], Reg.VELOCITY_LIMIT, 5000)
    assert bus.stats.retries == 0 and bus.stats.status_errors == 1


def test_hardware_alert_is_read_and_decoded() -> None:
    bus, chain, _ = emulated_bus(clock=ManualClock())
    chain.servo(10).latch_hardware_error(0x21)
    state = bus.read_state()
    assert state.hardware_errors[9] == 0x21
    assert bus.stats.alerts == 1
    with pytest.raises(
        HardwareAlertError,
        match=r"servo 'neck_yaw' \(id 10\): hardware error 0x21 \(input voltage error, "
        r"overload error\); fix the cause, then reboot the servo \(`hil reboot --id 10`\)",
    ):
        bus.raise_for_alerts(state)
    assert bus.read_hardware_errors()["neck_yaw"] == 0x21
    info = bus.reboot(10)
    assert info.model_name == "XL430-W250"
    assert bus.read_hardware_errors()["neck_yaw"] == 0


def test_old_firmware_uses_plain_sync_read() -> None:
    bus, _, port = emulated_bus(clock=ManualClock(), firmware_version=44)
    assert not bus.fast_sync_read
    before = bytes_on_wire(port)
    bus.write_goal_positions(np.zeros(N))
    bus.read_state()
    assert bytes_on_wire(port) - before == 328


def test_with_block_closes_the_port() -> None:
    bus, _, port = emulated_bus(clock=ManualClock())
    with bus:
        bus.read_state()
    assert not port.is_open


def test_torque_on_is_refused_while_a_servo_has_a_hardware_error() -> None:
    bus, chain, _ = emulated_bus(clock=ManualClock())
    chain.servo(2).latch_hardware_error(0x10)
    with pytest.raises(HardwareAlertError, match=r"'left_knee' \(id 2\).*electrical shock"):
        bus.set_torque(True)
    assert not any(s.torque_enabled for s in chain.servos)
