"""Emulated motion through the real SDK: profile, velocity limit, watchdog, faults."""

from __future__ import annotations

import numpy as np
import pytest

from hil.dynamixel.bus import BusState, DynamixelBus
from hil.dynamixel.control_table import Reg
from hil.dynamixel.errors import HardwareAlertError
from hil.dynamixel.units import (
    RAD_S2_PER_ACCELERATION_UNIT,
    RAD_S_PER_VELOCITY_UNIT,
    ticks_to_rad,
)
from hil.emulator.chain import EmulatedChain
from hil.emulator.faults import Fault, FaultKind
from hil.emulator.motion import IdealMotion, profile_step
from tests.dynamixel_fixtures import ManualClock, emulated_bus, rig_firmware

# left_ankle_pitch (XM540-W270): Profile Velocity 99 units, Profile Acceleration 100,
# Velocity Limit 117.
V_MAX = 99 * RAD_S_PER_VELOCITY_UNIT
V_LIMIT = 117 * RAD_S_PER_VELOCITY_UNIT
A_MAX = 100 * RAD_S2_PER_ACCELERATION_UNIT


def move_first_joint(goal: float) -> tuple[DynamixelBus, EmulatedChain, ManualClock]:
    clock = ManualClock()
    bus, chain, _ = emulated_bus(clock=clock)
    bus.set_torque(True)
    goals = np.zeros(12)
    goals[0] = goal
    bus.write_goal_positions(goals)
    return bus, chain, clock


def ticks(bus: DynamixelBus, clock: ManualClock, duration: float) -> BusState:
    """Read every 20 ms for ``duration`` s, as a control loop does; return the last read."""
    steps = round(duration / 0.02)
    for _ in range(steps - 1):
        clock.advance(0.02)
        bus.read_state()
    clock.advance(duration - 0.02 * (steps - 1))
    return bus.read_state()


def test_profile_accelerates_cruises_and_stops_on_the_goal() -> None:
    bus, _, clock = move_first_joint(0.5)
    ramp = V_MAX / A_MAX  # s to reach cruise speed
    total = 2 * ramp + (0.5 - V_MAX * ramp) / V_MAX
    clock.advance(ramp / 2)
    early = bus.read_state()
    assert early.velocities[0] == pytest.approx(A_MAX * ramp / 2, rel=0.05)
    middle = ticks(bus, clock, total / 2 - ramp / 2)  # read on, or the watchdog stops it
    assert middle.velocities[0] == pytest.approx(V_MAX, rel=0.02)
    assert 0.1 < middle.positions[0] < 0.4
    assert ticks(bus, clock, total / 2 - 0.02).positions[0] < 0.5
    end = ticks(bus, clock, 0.04)
    assert end.positions[0] == pytest.approx(0.5, abs=0.002)
    assert end.velocities[0] == 0.0
    assert np.all(end.positions[1:] == 0.0)  # the others hold


def test_velocity_limit_caps_an_unlimited_profile() -> None:
    bus, chain, clock = move_first_joint(0.0)
    servo = chain.servo(1)
    servo.set(Reg.PROFILE_VELOCITY, 0)
    servo.set(Reg.PROFILE_ACCELERATION, 0)
    goals = np.zeros(12)
    goals[0] = 0.7
    bus.write_goal_positions(goals)
    clock.advance(0.08)
    state = bus.read_state()
    assert state.positions[0] == pytest.approx(0.08 * V_LIMIT, abs=0.003)


def test_profile_step_snaps_to_goal_and_handles_unlimited() -> None:
    p, v = profile_step(
        np.zeros(2),
        np.zeros(2),
        np.array([0.3, -0.2]),
        np.full(2, np.inf),
        np.full(2, np.inf),
        0.01,
    )
    np.testing.assert_array_equal(p, [0.3, -0.2])
    np.testing.assert_array_equal(v, [0.0, 0.0])


def test_bus_watchdog_stops_a_silent_host_and_refuses_goals() -> None:
    bus, chain, clock = move_first_joint(0.7)
    clock.advance(0.05)
    moving = bus.read_state()
    clock.advance(0.3)  # silence beyond the 100 ms watchdog
    state = bus.read_state()
    servo = chain.servo(1)
    assert servo.get(Reg.BUS_WATCHDOG) == -1
    stopped_at = state.positions[0]
    assert moving.positions[0] < stopped_at < 0.7
    assert stopped_at == pytest.approx(moving.positions[0] + 0.1 * V_MAX, abs=0.02)
    goals = np.zeros(12)
    goals[0] = 0.7
    bus.write_goal_positions(goals)
    clock.advance(0.05)
    assert bus.read_state().positions[0] == stopped_at
    assert servo.get(Reg.PROFILE_VELOCITY) == 0  # the trip left the profile unlimited
    bus.set_torque(True)  # clears and re-arms the watchdog, writes the profile again
    assert servo.get(Reg.BUS_WATCHDOG) == 5
    assert servo.get(Reg.PROFILE_VELOCITY) == rig_firmware().servos[0].profile_velocity


def test_stuck_servo_stops_moving_at_the_chosen_time() -> None:
    bus, chain, clock = move_first_joint(0.5)
    chain.inject(Fault(FaultKind.STUCK, 1, at_s=chain.elapsed_s + 0.05))
    clock.advance(0.04)
    bus.read_state()
    clock.advance(0.04)
    first = bus.read_state()
    clock.advance(0.04)
    later = bus.read_state()
    assert 0.0 < first.positions[0] == later.positions[0] < 0.5
    assert later.velocities[0] == 0.0


def test_hardware_error_at_a_chosen_time_shuts_the_servo_down() -> None:
    bus, chain, clock = move_first_joint(0.0)
    chain.inject(
        Fault(FaultKind.HARDWARE_ERROR, 9, at_s=chain.elapsed_s + 0.05, hardware_error=0x04)
    )
    clock.advance(0.04)
    assert not bus.read_state().hardware_errors.any()
    clock.advance(0.02)
    state = bus.read_state()
    assert state.hardware_errors[8] == 0x04 and state.hardware_errors.sum() == 0x04
    assert not chain.servo(9).torque_enabled
    with pytest.raises(
        HardwareAlertError,
        match=r"servo 'waist_roll' \(id 9\): hardware error "
        r"0x04 \(overheating error\)",
    ):
        bus.raise_for_alerts(state)
    bus.reboot(9)
    assert not bus.read_state().hardware_errors.any()


class LaggingMotion:
    """A motion model that closes 50 % of the gap to the target per step of 2 ms or more."""

    def __init__(self) -> None:
        self.positions = np.zeros(12)
        self.calls = 0

    def step(
        self, dt: float, targets: np.ndarray, torque_enabled: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        self.calls += 1
        old = self.positions.copy()
        if dt > 0:
            self.positions = np.where(torque_enabled, old + 0.5 * (targets - old), old)
        return self.positions.copy(), (self.positions - old) / dt if dt > 0 else old * 0


def test_a_custom_motion_model_drives_present_positions() -> None:
    motion = LaggingMotion()
    clock = ManualClock()
    bus, chain, _ = emulated_bus(clock=clock, motion=motion)
    bus.set_torque(True)
    goals = np.zeros(12)
    goals[2] = 0.3
    bus.write_goal_positions(goals)
    clock.advance(0.06)
    state = bus.read_state()
    trajectory = ticks_to_rad(chain.servo(3).get(Reg.POSITION_TRAJECTORY))
    assert motion.calls > 30
    assert 0.0 < state.positions[2] < trajectory  # lags the profile's trajectory
    assert state.positions[2] == pytest.approx(motion.positions[2], abs=0.002)


def test_ideal_motion_holds_without_torque() -> None:
    motion = IdealMotion(np.array([0.1, 0.2]))
    positions, velocities = motion.step(0.01, np.array([1.0, 1.0]), np.array([False, True]))
    np.testing.assert_array_equal(positions, [0.1, 1.0])
    assert velocities[1] == pytest.approx(80.0)
