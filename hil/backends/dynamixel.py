"""The Dynamixel rig as a backend: joints mapped to servos by ``hil/firmware_configs/``.

Lifecycle on the bus (``hil.dynamixel.bus.DynamixelBus``):

- ``connect``: open the port, ping every servo and check its model, then read every
  configured setting back (``verify_config``): the servos' own position limits, velocity
  limit and profile are a second line of defence behind the software limiter, so a
  servo whose EEPROM differs from the config refuses the run (``VerifyError``: run
  ``hil config apply``). Moves nothing.
- ``enable``: goals := present positions, torque on, and last the Bus Watchdog armed in
  one sync write and read back in one sync read (a servo that would not stop by itself
  when the host falls silent refuses the run; one that tripped in between says the host
  or adapter was too slow).
- ``read``/``write``: one sync read / one sync write a tick. A failed transfer is
  retried by the bus (``retries`` in the bus file, and more while one more try still ends
  within ``fault_timeout_s`` of the first), each waiting for its replies as long as the
  measured adapter latency needs (``DynamixelBus.reply_timeout_ms`` for the first,
  ``rest_timeout_ms`` for the others). Then the reaction is in proportion to the
  fault: a servo that stays silent or garbled, or reports a hardware alert, is torqued
  off at once and left out (``DynamixelBus.isolate``): it reads NaN with ``faults`` set,
  so the shutdown's rest ramp holds it while the healthy servos ramp to rest, and the
  run stops with ``ServoFaultError`` (or ``HardwareAlertError``, decoded, with the
  recovery) naming servo and cause. A failure no one servo explains (the port lost, a
  transfer to all) raises ``BusFaultError``: a ``LinkFault``, so torque goes off
  everywhere without a ramp.
- ``disable``: one broadcast Torque Enable = 0 (every servo obeys, even one whose replies
  are lost), then torque and watchdog off servo by servo, confirming each; servos that do
  not confirm are named.
"""

from __future__ import annotations

import contextlib
import termios
import time
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import serial
from dynamixel_sdk import PortHandler

from hil.backend import Backend, JointCommand, JointState, LinkFault
from hil.dynamixel.bus import DynamixelBus
from hil.dynamixel.config import FirmwareConfig
from hil.dynamixel.control_table import Reg
from hil.dynamixel.errors import (
    CommTimeoutError,
    CorruptPacketError,
    DynamixelError,
    PortLostError,
    StatusPacketError,
)

T = TypeVar("T")

DEFAULT_FAULT_TIMEOUT_S = 0.05
"""How long a bus error may persist before the run stops, s (2.5 ticks at 50 Hz)."""


class BusFaultError(DynamixelError, LinkFault):
    """The bus itself failed: the port is lost, or a transfer to every servo kept failing
    past the fault timeout. The shutdown skips the rest ramp (``LinkFault``)."""


class ServoFaultError(DynamixelError):
    """One servo's replies kept failing past the fault timeout; it was torqued off and left
    out, and the shutdown ramps the others to rest. The message names servo and cause."""


def _cause(exc: BaseException) -> str:
    """Return ``exc`` as a message saying what kind of bus failure it is."""
    if isinstance(exc, CommTimeoutError):
        return f"no reply (timeout): {exc}"
    if isinstance(exc, CorruptPacketError):
        return f"corrupt reply (CRC error or garbled bytes): {exc}"
    if isinstance(exc, DynamixelError):
        return str(exc)
    return f"serial port error ({type(exc).__name__}): {exc}"


class DynamixelBackend(Backend):
    """The servos of ``config`` on ``port_handler`` (see the module docstring).

    ``fault_timeout_s`` s: how long failing transfers are retried within a tick.
    ``scan_for_unexpected``: at connect, also broadcast-ping for servos the config does
    not list (~0.8 s). ``clock`` s: monotonic time for the fault timeout (the bus's).
    """

    def __init__(self, config: FirmwareConfig, port_handler: PortHandler,
                 fault_timeout_s: float = DEFAULT_FAULT_TIMEOUT_S,
                 scan_for_unexpected: bool = True,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not fault_timeout_s >= 0:
            raise ValueError(f"fault timeout {fault_timeout_s} s; give a time >= 0")
        self.config = config
        self.bus = DynamixelBus(config, port_handler, clock=clock)
        self.fault_timeout_s = fault_timeout_s
        self.scan_for_unexpected = scan_for_unexpected
        self.sent: np.ndarray | None = None  # the goals last sent, (n,) rad

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Return the joints in the config's (the description's canonical) order."""
        return self.config.joint_names

    def connect(self) -> None:
        """Open, ping, check models and verify every configured servo setting."""
        self.bus.connect(scan_for_unexpected=self.scan_for_unexpected)
        self.bus.verify_config()

    def enable(self) -> None:
        """Torque on holding the present positions, then the Bus Watchdog armed and checked."""
        self.bus.set_torque(True)

    def read(self) -> JointState:
        """Return the servos' state; raise on a persisting bus error or any hardware alert.

        Servos torqued off after a fault read NaN, with ``faults`` set.
        """
        state = self._persist(lambda: self.bus.read_state(self.fault_timeout_s))
        alerts = [i for i in np.flatnonzero(state.hardware_errors) if not self.bus.isolated[i]]
        if alerts:
            for i in alerts:
                self._isolate(self.config.servos[i].id)
            self.bus.raise_for_alerts(state)
        return JointState(state.positions, state.velocities,
                          self.bus.isolated | (state.hardware_errors != 0), state.timestamp_ns)

    def write(self, command: JointCommand) -> None:
        """Send the goal positions in one sync write (retried up to the fault timeout)."""
        self.sent = self._persist(
            lambda: self.bus.write_goal_positions(command.positions, self.fault_timeout_s))

    def _persist(self, transfer: Callable[[], T]) -> T:
        """Run ``transfer`` (retried by the bus up to the fault timeout); react to its failure.

        A failure the bus pins on one servo torques that servo off and raises
        ServoFaultError; any other raises BusFaultError.
        """
        self._release_port()  # one thread: a transfer starting now has none in flight
        try:
            return transfer()
        except (CommTimeoutError, CorruptPacketError, StatusPacketError) as exc:
            self._isolate(exc.servo_id)
            raise ServoFaultError(
                f"{_cause(exc)} (still failing after {self.fault_timeout_s * 1000:.0f} ms): "
                "torque off on that servo at once, the others ramp to rest; check the "
                "servo's cable, power and ID") from exc
        except PortLostError as exc:
            raise BusFaultError(str(exc)) from exc  # no retry brings a port back
        except DynamixelError as exc:
            raise BusFaultError(
                f"{_cause(exc)} (still failing after {self.fault_timeout_s * 1000:.0f} ms); "
                "check the bus adapter, the cable to the first servo and the servo power"
            ) from exc

    def _isolate(self, servo_id: int) -> None:
        """Torque servo ``servo_id`` off at once and leave it out (BusFaultError if the
        port is lost meanwhile)."""
        try:
            self.bus.isolate(servo_id)
        except PortLostError as exc:
            raise BusFaultError(str(exc)) from exc

    def _release_port(self) -> None:
        """Clear the SDK's busy flag on the port.

        A transfer cut short inside the SDK (a serial error, or Ctrl-C/SIGTERM raised in
        the middle of it) leaves ``is_using`` set, and every later transfer then fails
        with "Port is in use!": the shutdown could not turn torque off.
        """
        self.bus.port.is_using = False

    def disable(self) -> None:
        """Broadcast torque off, then switch torque and watchdog off servo by servo."""
        self._release_port()  # the run may have been interrupted inside a transfer
        problems = []
        try:
            self.bus.broadcast_torque_off()
            for servo in self.config.servos:
                try:
                    self.bus.write_register(servo, Reg.TORQUE_ENABLE, 0)
                    self.bus.write_register(servo, Reg.BUS_WATCHDOG, 0)
                except PortLostError:
                    raise
                except (DynamixelError, serial.SerialException, OSError) as exc:
                    problems.append(str(exc))
        except PortLostError as exc:
            ms = self.config.bus.bus_watchdog_ms
            raise BusFaultError(f"torque off not sent: {exc}; the servos' Bus Watchdog stops "
                                f"them {ms} ms after the last packet (holding where they "
                                "are, torque on): switch the servo power off") from exc
        if problems:
            raise BusFaultError("torque off not confirmed: " + "; ".join(problems)
                                + "; switch the servo power off")

    def close(self) -> None:
        """Close the port (torque is left as it is)."""
        with contextlib.suppress(serial.SerialException, OSError, termios.error):  # port gone
            self.bus.close()
