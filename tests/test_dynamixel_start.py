"""Starting the rig on a slow adapter: wire time, the USB latency timer, the Bus Watchdog."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from hil.backends.dynamixel import DynamixelBackend
from hil.dynamixel.bus import START_PATIENCE_S, DynamixelBus
from hil.dynamixel.control_table import Reg
from hil.dynamixel.errors import CommTimeoutError, VerifyError
from hil.dynamixel.latency import latency_timer_ms, latency_warning
from hil.emulator.chain import EmulatedChain, Wire
from hil.emulator.faults import Fault, FaultKind
from hil.emulator.protocol import Instruction, encode
from hil.emulator.serial_port import EmulatedPortHandler
from tests.dynamixel_fixtures import ManualClock, rig_firmware

FTDI_DEFAULT_S = 0.016


def _chain(latency_s: float) -> EmulatedChain:
    config = rig_firmware()
    return EmulatedChain.from_config(config, wire=Wire(config.bus.baud_rate, latency_s))


def test_starts_at_the_ftdi_default_latency_arm_the_watchdog_without_a_race() -> None:
    # Arming servo by servo and reading back after ~35 more transfers of >= 16 ms each
    # tripped every 100 ms watchdog (10 of 10 starts refused with 2 ms a reply).
    chain = _chain(FTDI_DEFAULT_S)
    watchdog = rig_firmware().bus.bus_watchdog_ms // 20
    for _ in range(3):
        backend = DynamixelBackend(rig_firmware(), EmulatedPortHandler(chain),
                                   scan_for_unexpected=False)
        backend.connect()
        backend.read()
        backend.enable()
        assert all(s.get(Reg.BUS_WATCHDOG) == watchdog and s.torque_enabled
                   for s in chain.servos)
        backend.disable()
        backend.close()


def test_each_reply_waits_for_the_latency_timer_and_its_bytes() -> None:
    clock = ManualClock()
    config = rig_firmware()
    chain = EmulatedChain.from_config(config, clock=clock, wire=Wire(57_600, 0.016))
    ping = encode(1, Instruction.PING)
    replies = chain.receive(ping)
    assert len(replies) == 1
    return_delay = chain.servo(1).get(Reg.RETURN_DELAY_TIME) * 2e-6
    expected = (len(ping) + len(replies[0].data)) * 10 / 57_600 + return_delay + 0.016
    assert replies[0].ready_at - clock() == pytest.approx(expected)


def test_the_watchdog_runs_only_while_torque_is_on() -> None:
    clock = ManualClock()
    chain = EmulatedChain.from_config(rig_firmware(), clock=clock)
    port = EmulatedPortHandler(chain)
    bus = DynamixelBus(rig_firmware(), port)
    bus.connect(scan_for_unexpected=False)
    for servo in rig_firmware().servos:
        bus.write_register(servo, Reg.BUS_WATCHDOG, 5)
    clock.advance(1.0)
    chain.advance(clock())
    assert not any(s.watchdog_tripped for s in chain.servos)  # torque off: not monitored
    bus.write_register(rig_firmware().servos[0], Reg.TORQUE_ENABLE, 1)
    clock.advance(0.2)
    chain.advance(clock())
    assert [s.watchdog_tripped for s in chain.servos] == [True] + [False] * 11


def test_a_tripped_watchdog_at_start_blames_the_timing_not_the_config() -> None:
    class SlowHost(EmulatedPortHandler):
        """A host stalled 0.15 s after each arming (a loaded CPU), before reading back."""

        stall = 0.0

        def writePort(self, packet: list[int]) -> int:
            written = super().writePort(packet)
            # The sync write (0x83) arming (value != 0) Bus Watchdog (address 98).
            if packet[7] == 0x83 and packet[8] == 98 and packet[13] != 0:
                self.stall += 0.15
                self.chain.clock = lambda: time.monotonic() + self.stall
            return int(written)

    chain = EmulatedChain.from_config(rig_firmware())
    backend = DynamixelBackend(rig_firmware(), SlowHost(chain), scan_for_unexpected=False)
    backend.connect()
    backend.read()
    with pytest.raises(VerifyError, match=r"tripped while starting, 3 times.*latency timer"
                       ) as info:
        backend.enable()
    assert "hil config apply" not in str(info.value)
    assert backend.bus.stats.watchdog_rearms == 3


def test_a_watchdog_tripped_once_by_a_stall_is_re_armed() -> None:
    class StalledOnce(EmulatedPortHandler):
        """A host stalled 0.15 s once, after the first arming."""

        def writePort(self, packet: list[int]) -> int:
            written = super().writePort(packet)
            if packet[7] == 0x83 and packet[8] == 98 and packet[13] != 0:
                self.chain.clock = lambda: time.monotonic() + 0.15
            return int(written)

    chain = EmulatedChain.from_config(rig_firmware())
    backend = DynamixelBackend(rig_firmware(), StalledOnce(chain), scan_for_unexpected=False)
    backend.connect()
    backend.read()
    backend.enable()
    assert backend.bus.stats.watchdog_rearms == 1
    assert all(s.get(Reg.BUS_WATCHDOG) == 5 and s.torque_enabled for s in chain.servos)
    # The trip left Profile Velocity/Acceleration at 0 (unlimited); they are written again.
    for servo, config in zip(chain.servos, rig_firmware().servos, strict=True):
        assert servo.get(Reg.PROFILE_VELOCITY) == config.profile_velocity
        assert servo.get(Reg.PROFILE_ACCELERATION) == config.profile_acceleration


def test_the_latency_timer_is_read_from_sysfs_and_warned_about_above_1_ms(
        tmp_path: Path) -> None:
    devices = tmp_path / "devices"
    (devices / "ttyUSB0").mkdir(parents=True)
    timer = devices / "ttyUSB0" / "latency_timer"
    by_id = tmp_path / "usb-FTDI_USB__-__Serial_Converter-if00-port0"
    by_id.symlink_to(tmp_path / "ttyUSB0")  # as /dev/serial/by-id/... -> ../../ttyUSB0
    timer.write_text("16\n")
    assert latency_timer_ms(str(by_id), devices) == 16
    warning = latency_warning(str(by_id), devices)
    assert warning is not None and "16 ms" in warning
    assert f"echo 1 | sudo tee {timer}" in warning
    timer.write_text("1\n")
    assert latency_warning(str(by_id), devices) is None
    assert latency_timer_ms("/dev/pts/7", devices) is None  # a pty: no timer to check


def test_a_start_waits_out_a_stalled_moment_and_a_started_run_does_not() -> None:
    # Five replies in a row lost (a host or an emulator process starved for ~100 ms) used
    # to refuse the start after three tries; while starting nothing moves, so the bus
    # retries for START_PATIENCE_S. Once started, the same silence is a fault again.
    chain = _chain(0.0)
    backend = DynamixelBackend(rig_firmware(), EmulatedPortHandler(chain),
                               scan_for_unexpected=False)
    chain.inject(Fault(FaultKind.DROP_REPLY, 3, count=5))
    backend.connect()
    backend.enable()
    assert backend.bus.stats.retries >= 5 and backend.bus.patience_s is None
    assert START_PATIENCE_S >= 0.25
    chain.inject(Fault(FaultKind.DROP_REPLY, 3, count=None))
    with pytest.raises(CommTimeoutError, match="after 3 tries"):
        backend.bus.read_state()  # the retries of the bus file, no patience
