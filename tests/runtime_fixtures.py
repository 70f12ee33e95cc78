"""Helpers for the runtime tests: recorded emulated servos, backends, in-process runs."""

from __future__ import annotations

import math
import socket
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hil.backend import Backend
from hil.backends.dynamixel import DynamixelBackend
from hil.cli import build_parser
from hil.commands import CommandError
from hil.commands.run import execute
from hil.dynamixel.bus import GOAL_ADDRESS
from hil.dynamixel.control_table import Reg
from hil.dynamixel.units import ticks_to_rad
from hil.emulator.chain import EmulatedChain
from hil.emulator.serial_port import EmulatedPortHandler
from hil.emulator.servo import EmulatedServo
from hil.run_config import load_run_config
from hil.runlog import read_log
from hil.safety import SafetyLimits
from tests.dynamixel_fixtures import rig_firmware


class RecordingChain(EmulatedChain):
    """An emulated chain that records the goals the host sent and every servo's torque.

    ``goals``: (n,) rad in canonical order, appended after each packet that changed a goal
    the host wrote (the firmware's own holds, e.g. a tripped Bus Watchdog, are not host
    goals and are left out); ``torque``: (n,) bool, appended whenever it changed.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._index = {s.id: i for i, s in enumerate(self.servos)}
        self._sent = ticks_to_rad(np.array([s.get(Reg.GOAL_POSITION) for s in self.servos],
                                           float))
        self.goals: list[np.ndarray] = [self._sent.copy()]
        self.torque: list[np.ndarray] = []
        self.torque_at: list[float] = []  # emulator time s of each torque change

    def _write_listed(self, servo: EmulatedServo | None, address: int, data: bytes) -> None:
        super()._write_listed(servo, address, data)
        if servo is not None and address == GOAL_ADDRESS and len(data) == 4:
            ticks = int.from_bytes(data, "little", signed=True)
            self._sent[self._index[servo.id]] = ticks_to_rad(float(ticks))

    def receive(self, data: bytes, baud_rate: int | None = None) -> Any:
        """Process the host's bytes, then record the host's goals and torque if changed."""
        replies = super().receive(data, baud_rate)
        if not np.array_equal(self._sent, self.goals[-1]):
            self.goals.append(self._sent.copy())
        torque = np.array([s.torque_enabled for s in self.servos])
        if not self.torque or not np.array_equal(torque, self.torque[-1]):
            self.torque.append(torque)
            self.torque_at.append(self.elapsed_s)
        return replies


def emulated_backend(fault_timeout_s: float = 0.05) -> tuple[DynamixelBackend, RecordingChain,
                                                             EmulatedPortHandler]:
    """Return the dynamixel backend on the real SDK over a recording in-process emulator."""
    chain = RecordingChain.from_config(rig_firmware())
    port = EmulatedPortHandler(chain)
    backend = DynamixelBackend(rig_firmware(), port, fault_timeout_s=fault_timeout_s,
                               scan_for_unexpected=False)
    return backend, chain, port


def free_udp_port() -> int:
    """Return a loopback UDP port nobody listens on (for a tracker feed)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def rig_limits() -> SafetyLimits:
    """Return the safety limits ``hil run`` uses for the rig (the shipped runtime config's)."""
    config, desc = load_run_config()
    return SafetyLimits.from_description(desc, config.safety)


@dataclass
class RunResult:
    """An in-process ``hil run``: exit ``code``, error ``message``, printed ``out``, the log."""

    code: int
    message: str
    out: str
    log: list[dict[str, Any]]

    @property
    def summary(self) -> dict[str, Any]:
        """Return the log's summary record (the run's last line)."""
        assert self.log[-1]["kind"] == "summary", "the log has no summary line"
        return self.log[-1]

    @property
    def ticks(self) -> list[dict[str, Any]]:
        """Return the log's tick records."""
        return [r for r in self.log if r["kind"] == "tick"]


def run_hil(argv: Sequence[str], log: Path, capsys: Any, backend: Backend | None = None
            ) -> RunResult:
    """Run ``hil run ARGV --log LOG`` in process (on ``backend`` if given); return the result."""
    args = build_parser().parse_args(["run", *argv, "--log", str(log)])
    try:
        code, message = execute(args, backend), ""
    except CommandError as exc:
        code, message = exc.exit_code, str(exc)
    out = capsys.readouterr().out
    return RunResult(code, message, out, read_log(log))


def assert_servos_saw_safe_goals(chain: RecordingChain, rate_hz: float) -> None:
    """Assert every goal the servos got was inside the soft limits and within the speed bound.

    One goal change per sync write; a step may exceed ``max_velocity / rate_hz`` by the
    rounding to ticks only. The first recorded goals are the registers before the run and
    those set at torque on (the present positions, before the limiter).
    """
    limits = rig_limits()
    tick = 2 * math.pi / 4096
    goals = np.array(chain.goals)
    assert len(goals) >= 1, "the emulator recorded no goals"
    assert np.all(goals >= limits.lower - tick) and np.all(goals <= limits.upper + tick)
    steps = np.abs(np.diff(goals[1:], axis=0))
    assert np.all(steps <= limits.max_velocity / rate_hz + 1.01 * tick), steps.max(axis=0)
