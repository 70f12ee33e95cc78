"""``hil run --backend dynamixel`` against emulated servos with injected faults.

Every run goes through the real dynamixel-sdk to the in-process emulator. For each fault:
what the servos saw (no goal outside the soft limits, no step above the velocity bound),
the safe state reached (torque off on every servo that can hear), the message naming the
servo and cause, the exit code, and the log flushed up to the end.
"""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hil.backends.dynamixel import DynamixelBackend
from hil.dynamixel.control_table import Reg
from hil.emulator.faults import Fault, FaultKind
from hil.emulator.motion import IdealMotion
from hil.emulator.serial_port import EmulatedPortHandler, EmulatedSerial
from tests.dynamixel_fixtures import rig_firmware
from tests.policy_fixtures import linear_policy, nan_off_neutral_policy  # noqa: F401
from tests.runtime_fixtures import (
    RecordingChain,
    RunResult,
    assert_servos_saw_safe_goals,
    emulated_backend,
    free_udp_port,
    rig_limits,
    run_hil,
)

FAULT_AT_S = 0.6
"""Emulator time of the injected faults: after connect and start-up, during the policy run."""


def _run(tmp_path: Path, capsys: pytest.CaptureFixture[str], policy: Path,
         faults: tuple[Fault, ...] = (), extra: tuple[str, ...] = (),
         duration: float = 1.2):
    backend, chain, port = emulated_backend()
    for fault in faults:
        chain.inject(fault)
    result = run_hil(["--backend", "dynamixel", "--policy", str(policy),
                      "--duration", str(duration), *extra], tmp_path / "run.log.jsonl",
                     capsys, backend=backend)
    return result, chain, port


def _assert_ended_safely(result: RunResult, chain, code: int, *needles: str) -> None:
    assert result.code == code, result.message
    for needle in needles:
        assert needle in result.message
    assert_servos_saw_safe_goals(chain, 50.0)
    summary = result.summary  # the log was flushed through to its last line
    assert summary["code"] == code
    assert result.log[0]["kind"] == "header"


def _torque_off_everywhere(chain) -> bool:
    return not any(s.torque_enabled for s in chain.servos)


def test_a_clean_run_ramps_to_rest_and_turns_torque_off(tmp_path, capsys,
                                                        linear_policy) -> None:  # noqa: F811
    result, chain, _ = _run(tmp_path, capsys, linear_policy)
    _assert_ended_safely(result, chain, 0)
    assert _torque_off_everywhere(chain)
    np.testing.assert_allclose(chain.goals[-1], 0.0, atol=2e-3)  # the rest pose
    assert result.summary["exit"]["ramp_completed"]
    assert len(result.ticks) == result.summary["ticks"] >= 55


@pytest.mark.parametrize("kind", [FaultKind.DROP_REPLY, FaultKind.CORRUPT_CRC,
                                  FaultKind.GARBLE_BYTE])
def test_a_transient_bus_error_is_retried_within_the_tick(tmp_path, capsys, kind,
                                                          linear_policy) -> None:  # noqa: F811
    fault = Fault(kind, servo_id=5, at_s=FAULT_AT_S, count=2)
    result, chain, _ = _run(tmp_path, capsys, linear_policy, (fault,))
    _assert_ended_safely(result, chain, 0)
    assert _torque_off_everywhere(chain)
    bus = result.summary["bus"]
    # Two bad replies: the fast sync read falls back to a plain one, which is retried.
    assert bus["retries"] >= 1 and bus["fast_fallbacks"] >= 1
    assert bus["timeouts" if kind is FaultKind.DROP_REPLY else "corrupt"] >= 1  # garbled: CRC
    assert f"{bus['retries']} retries" in result.out


@pytest.mark.parametrize("kind, cause", [(FaultKind.DROP_REPLY, "no reply (timeout)"),
                                         (FaultKind.CORRUPT_CRC, "corrupt reply (crc error")])
def test_a_persisting_bus_error_stops_the_run_naming_the_servo(
        tmp_path, capsys, kind, cause, linear_policy) -> None:  # noqa: F811
    fault = Fault(kind, servo_id=5, at_s=FAULT_AT_S, count=None)
    result, chain, _ = _run(tmp_path, capsys, linear_policy, (fault,))
    _assert_ended_safely(result, chain, 3, "servo 'right_knee' (id 5)",
                         "still failing after 50 ms", "torque off on that servo at once",
                         # its torque off cannot be confirmed over its failing replies
                         "the safe state was not fully reached: disable failed")
    assert cause in result.message.lower()
    # One servo failed, not the bus: the others ramped to rest.
    assert result.summary["exit"]["ramp_completed"]
    assert not result.summary["exit"]["ramp_skipped"]
    assert _torque_off_everywhere(chain)


def _torque_off_times(chain: RecordingChain, servo_id: int) -> tuple[float, float]:
    """Return when (emulator s) servo ``servo_id``'s torque went off, and every other's."""
    index = [s.id for s in chain.servos].index(servo_id)
    others = np.arange(len(chain.servos)) != index
    faulty = next(t for t, torque in zip(chain.torque_at, chain.torque, strict=True)
                  if t >= FAULT_AT_S and not torque[index])
    rest = next(t for t, torque in zip(chain.torque_at, chain.torque, strict=True)
                if t >= FAULT_AT_S and not torque[others].any())
    return faulty, rest


def test_a_silent_servo_is_torqued_off_within_the_fault_timeout(
        tmp_path, capsys, linear_policy) -> None:  # noqa: F811
    # waist_pitch hears but stops answering: it obeys the torque off sent to it alone.
    fault = Fault(FaultKind.DROP_REPLY, servo_id=8, at_s=FAULT_AT_S, count=None)
    result, chain, _ = _run(tmp_path, capsys, linear_policy, (fault,))
    assert result.code == 3 and "servo 'waist_pitch' (id 8)" in result.message
    off, _ = _torque_off_times(chain, 8)
    # The target is the fault timeout (50 ms) plus one tick (20 ms); the bound leaves
    # room for a loaded machine (figures: tools/bench_fault_reaction.py). It was 270 ms
    # with the SDK's 34 ms wait for each missing reply and three tries of two reads.
    assert off - FAULT_AT_S < 0.2, off - FAULT_AT_S


@pytest.mark.parametrize("kind", [FaultKind.DROP_REPLY, FaultKind.CORRUPT_CRC,
                                  FaultKind.HARDWARE_ERROR])
def test_the_healthy_servos_ramp_to_rest_while_the_faulty_one_goes_off_at_once(
        tmp_path, capsys, kind, linear_policy) -> None:  # noqa: F811
    # A rest pose away from neutral, where the policy holds the rig: a ramp of ~1 s.
    limits = rig_limits()
    rest_pose = np.clip(0.3, limits.lower + 0.05, limits.upper - 0.05)
    config = tmp_path / "run.yaml"
    config.write_text(f"exit: {{rest_pose: {rest_pose.tolist()}}}\n")
    fault = Fault(kind, servo_id=8, at_s=FAULT_AT_S, count=None)
    result, chain, _ = _run(tmp_path, capsys, linear_policy, (fault,),
                            extra=("--run-config", str(config)))
    assert result.code == 3 and "servo 'waist_pitch' (id 8)" in result.message
    off, rest = _torque_off_times(chain, 8)
    exit_report = result.summary["exit"]
    assert exit_report["ramp_completed"] and not exit_report["ramp_skipped"]
    ramp_s = exit_report["ramp_ticks"] / 50.0
    # The others kept torque on for the whole rest ramp after the faulty one went off.
    assert rest - off >= ramp_s > 0.5, (rest - off, ramp_s)
    healthy = np.array([s.id != 8 for s in chain.servos])
    present = np.array([s.present_rad for s in chain.servos])
    np.testing.assert_allclose(present[healthy], rest_pose[healthy], atol=0.01)  # at rest
    assert abs(present[7] - rest_pose[7]) > 0.1  # waist_pitch did not follow the ramp
    assert_servos_saw_safe_goals(chain, 50.0)
    assert _torque_off_everywhere(chain)


def test_a_servo_going_missing_stops_the_run(tmp_path, capsys,
                                             linear_policy) -> None:  # noqa: F811
    fault = Fault(FaultKind.MISSING, servo_id=8, at_s=FAULT_AT_S, count=None)
    result, chain, _ = _run(tmp_path, capsys, linear_policy, (fault,))
    _assert_ended_safely(result, chain, 3, "servo 'waist_pitch' (id 8)")
    others = [s for s in chain.servos if s.id != 8]
    assert not any(s.torque_enabled for s in others)
    assert "torque off not confirmed" in " ".join(result.summary["exit"]["errors"])


def test_a_servo_missing_at_start_refuses_to_start(tmp_path, capsys,
                                                   linear_policy) -> None:  # noqa: F811
    fault = Fault(FaultKind.MISSING, servo_id=3, count=None)
    result, chain, _ = _run(tmp_path, capsys, linear_policy, (fault,))
    assert result.code == 2
    assert "refused to start" in result.message
    assert "servo 'left_hip_pitch' (id 3): missing" in result.message
    assert not chain.torque or not any(t.any() for t in chain.torque)  # never enabled
    assert result.summary["ticks"] == 0


def test_a_hardware_alert_stops_the_run_with_the_decoded_cause(
        tmp_path, capsys, linear_policy) -> None:  # noqa: F811
    fault = Fault(FaultKind.HARDWARE_ERROR, servo_id=7, at_s=FAULT_AT_S, hardware_error=0x24)
    result, chain, _ = _run(tmp_path, capsys, linear_policy, (fault,))
    _assert_ended_safely(result, chain, 3, "servo 'waist_yaw' (id 7)", "hardware error 0x24",
                         "hil reboot --id 7")
    assert "overheating" in result.message.lower() and "overload" in result.message.lower()
    assert _torque_off_everywhere(chain)


class _VanishingSerial(EmulatedSerial):
    """The emulated port, unplugged at ``at`` (monotonic s): every access raises OSError."""

    at = float("inf")

    def write(self, data: bytes | bytearray | list[int]) -> int:
        if time.monotonic() >= self.at:
            raise OSError(5, "Input/output error")
        return super().write(data)

    @property
    def in_waiting(self) -> int:
        if time.monotonic() >= self.at:
            raise OSError(5, "Input/output error")
        return super().in_waiting


def test_the_port_vanishing_stops_the_run(tmp_path, capsys, linear_policy) -> None:  # noqa: F811
    backend, chain, port = emulated_backend()
    original = port.setupPort

    def setup(cflag_baud: int) -> bool:
        ok = original(cflag_baud)
        assert port.ser is not None
        port.ser.__class__ = _VanishingSerial
        return ok

    port.setupPort = setup  # type: ignore[method-assign]
    _VanishingSerial.at = time.monotonic() + 1.0
    try:
        result = run_hil(["--backend", "dynamixel", "--policy", str(linear_policy),
                          "--duration", "3"], tmp_path / "run.log.jsonl", capsys,
                         backend=backend)
    finally:
        _VanishingSerial.at = float("inf")
    _assert_ended_safely(result, chain, 3, "the port failed (OSError",
                         "Input/output error", "unplugged", "the safe state was not fully reached")
    assert result.summary["ticks"] >= 10
    # Nothing reaches the servos any more: their Bus Watchdog stops them on their own.
    assert all(s.torque_enabled for s in chain.servos)
    assert "Bus Watchdog stops them 100 ms after the last packet" in result.message
    chain.advance(time.monotonic() + 0.1)
    assert all(s.watchdog_tripped for s in chain.servos)


def test_a_policy_going_nan_holds_then_stops(tmp_path, capsys,
                                             nan_off_neutral_policy) -> None:  # noqa: F811
    result, chain, _ = _run(tmp_path, capsys, nan_off_neutral_policy, duration=3.0)
    _assert_ended_safely(result, chain, 3, "non-finite")
    ticks = result.ticks
    first = next(i for i, t in enumerate(ticks) if all(t["non_finite"]))
    assert first >= 1 and len(ticks) == first + 5  # five held ticks in a row stop it
    held = np.array([t["command"] for t in ticks[first - 1:]])
    assert np.ptp(held, axis=0).max() == 0.0
    assert _torque_off_everywhere(chain)


def test_a_flood_of_malformed_datagrams_is_dropped_and_counted(
        tmp_path, capsys, linear_policy) -> None:  # noqa: F811
    port = free_udp_port()
    stop = threading.Event()
    sent = [0]
    garbage = [b"\xff" * 40, b'{"t": "x", "p": [1, 2, 3]}', b"{" * 300,
               b'{"t": 1, "p": [1e999, 0, 0]}', b'{"t": 1, "p": [99, 0, 0]}', b""]

    def flood() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            while not stop.is_set():
                for data in garbage:
                    sender.sendto(data, ("127.0.0.1", port))
                    sent[0] += 1
                time.sleep(0.0005)

    thread = threading.Thread(target=flood, daemon=True)
    thread.start()
    try:
        result, chain, _ = _run(tmp_path, capsys, linear_policy,
                                extra=("--tracker", f"udp://127.0.0.1:{port}"))
    finally:
        stop.set()
        thread.join(timeout=5)
    _assert_ended_safely(result, chain, 0)
    drops = result.summary["tracker"]["drops"]
    assert sum(drops.values()) > 500 and sent[0] > 500
    assert {"malformed", "oversize", "non_finite", "out_of_range"} <= drops.keys()
    assert result.summary["tracker"]["accepted"] == 0
    assert all(t["sphere"] is None for t in result.ticks)  # the policy saw no sphere


def test_a_servo_outside_its_limits_at_start_is_never_enabled(tmp_path, capsys,
                                                              linear_policy) -> None:  # noqa: F811
    start = np.zeros(12)
    start[8] = np.radians(-55)  # waist_roll: 17 deg beyond its soft limit
    chain = RecordingChain.from_config(rig_firmware(), motion=IdealMotion(start))
    backend = DynamixelBackend(rig_firmware(), EmulatedPortHandler(chain),
                               scan_for_unexpected=False)
    result = run_hil(["--backend", "dynamixel", "--policy", str(linear_policy), "--duration", "1"],
                     tmp_path / "run.log.jsonl", capsys, backend=backend)
    assert result.code == 2
    assert "refusing to enable: joint 'waist_roll' is at -55.0 deg" in result.message
    assert not any(t.any() for t in chain.torque)
    assert all(np.array_equal(g, chain.goals[0]) for g in chain.goals)  # no goal was sent


def test_a_servo_whose_own_limits_differ_from_the_config_refuses_to_start(
        tmp_path, capsys, linear_policy) -> None:  # noqa: F811
    backend, chain, _ = emulated_backend()
    chain.servo(2).set(Reg.MAX_POSITION_LIMIT, 3500)  # left_knee: beyond the config's 3072
    result = run_hil(["--backend", "dynamixel", "--policy", str(linear_policy),
                      "--duration", "1"], tmp_path / "run.log.jsonl", capsys, backend=backend)
    assert result.code == 2
    assert "refused to start" in result.message and "hil config apply" in result.message
    assert "servo 'left_knee' (id 2): Max Position Limit reads 3500" in result.message
    assert not any(t.any() for t in chain.torque)


def test_a_stuck_joint_is_a_fault_and_torque_goes_off(tmp_path, capsys,
                                                      linear_policy) -> None:  # noqa: F811
    # waist_pitch starts at 0.6 rad and is stuck there: the start-up ramp to neutral
    # commands it away; it used to be counted as tracking, tick after tick, for 15 s.
    start = np.zeros(12)
    start[7] = 0.6
    chain = RecordingChain.from_config(rig_firmware(), motion=IdealMotion(start))
    chain.inject(Fault(FaultKind.STUCK, servo_id=8, count=None))
    backend = DynamixelBackend(rig_firmware(), EmulatedPortHandler(chain),
                               scan_for_unexpected=False)
    result = run_hil(["--backend", "dynamixel", "--policy", str(linear_policy),
                      "--duration", "1"], tmp_path / "run.log.jsonl", capsys, backend=backend)
    _assert_ended_safely(result, chain, 3, "not following their command by more than 17 deg "
                         "for 1 s: waist_pitch (commanded")
    assert _torque_off_everywhere(chain)
