"""The joint-command interface every backend implements, and the guard around a run.

A backend (the MuJoCo twin, the Dynamixel rig) follows one lifecycle::

    connect() -> enable() -> [read() / write(cmd)]* -> disable() -> close()

``connect`` opens the link and may read state but moves nothing; only ``enable`` powers
the joints, and it must not move them either (a servo backend sets each goal to the present
position before it turns torque on). ``disable`` turns torque off; ``close`` releases the
link and is safe to call after a failed or partial ``connect``.

``guarded`` is the context manager every run goes through: it connects, refuses to enable
when the measured pose is outside the limits, enables, commands the present pose, and on
every exit path (normal, exception, Ctrl-C, SIGTERM) leaves the rig in the configured safe
state (``ExitBehaviour``). Inside it, commands reach the backend only through
``GuardedBackend.command``, which runs the safety limiter first.
"""

from __future__ import annotations

import enum
import logging
import math
import signal
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import FrameType

import numpy as np

from hil.safety import (
    Limiter,
    LimitReport,
    Ramp,
    SafetyLimits,
    StuckMonitor,
    check_start_pose,
)

log = logging.getLogger(__name__)


def _read_only(values: np.ndarray, dtype: type) -> np.ndarray:
    array: np.ndarray = np.array(values, dtype=dtype)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class JointState:
    """Measured joint state in canonical joint order.

    ``positions`` (n,) rad; ``velocities`` (n,) rad/s; ``faults`` (n,) bool, True where the
    joint's servo reports a fault (hardware alert, lost, no reply); ``timestamp_ns`` the
    ``time.monotonic_ns()`` at which the state was read. Arrays are read-only copies.
    """

    positions: np.ndarray
    velocities: np.ndarray
    faults: np.ndarray
    timestamp_ns: int = field(default_factory=time.monotonic_ns)

    def __post_init__(self) -> None:
        positions = _read_only(self.positions, float)
        if positions.ndim != 1:
            raise ValueError(f"JointState: positions has shape {positions.shape}, expected (n,)")
        object.__setattr__(self, "positions", positions)  # frozen: normalise once, here
        object.__setattr__(self, "velocities", _read_only(self.velocities, float))
        object.__setattr__(self, "faults", _read_only(self.faults, bool))
        if self.velocities.shape != positions.shape or self.faults.shape != positions.shape:
            raise ValueError(
                f"JointState: positions {positions.shape}, velocities {self.velocities.shape} "
                f"and faults {self.faults.shape} must have the same shape (n,)"
            )


@dataclass(frozen=True, eq=False)
class JointCommand:
    """Target joint positions ``positions`` (n,) rad in canonical joint order (read-only)."""

    positions: np.ndarray

    def __post_init__(self) -> None:
        positions = _read_only(self.positions, float)
        if positions.ndim != 1:
            raise ValueError(f"JointCommand: positions has shape {positions.shape}, expected (n,)")
        object.__setattr__(self, "positions", positions)


class Backend(ABC):
    """A rig that takes joint commands: the twin or the hardware (see the module docstring)."""

    @property
    @abstractmethod
    def joint_names(self) -> tuple[str, ...]:
        """Return the joint names in canonical order (the rig description's)."""

    @abstractmethod
    def connect(self) -> None:
        """Open the link and check the rig answers; move nothing, leave torque as it is."""

    @abstractmethod
    def enable(self) -> None:
        """Power the joints holding their present positions (no motion)."""

    @abstractmethod
    def read(self) -> JointState:
        """Return the present joint state (allowed before ``enable``)."""

    @abstractmethod
    def write(self, command: JointCommand) -> None:
        """Send target positions; the caller has already passed them through the limiter."""

    @abstractmethod
    def disable(self) -> None:
        """Turn torque off on every joint."""

    @abstractmethod
    def close(self) -> None:
        """Release the link; safe after a failed or partial ``connect`` and when repeated."""


class ExitBehaviour(enum.StrEnum):
    """What the rig does when a run ends, however it ends (``--on-exit``)."""

    HOLD = "hold"  # keep torque on, holding the last command
    REST = "rest"  # ramp slowly to the rest pose, then torque off
    OFF = "off"  # torque off at once (the rig goes limp)


@dataclass(frozen=True)
class ExitConfig:
    """How a run ends.

    ``behaviour``: see ExitBehaviour. ``rest_pose`` (n,) rad or None for the neutral pose
    (all zeros); it must be inside the soft limits. ``ramp_timeout_s`` s: the rest ramp
    gives up after this long (a stuck joint) and torque goes off anyway.
    """

    behaviour: ExitBehaviour = ExitBehaviour.REST
    rest_pose: tuple[float, ...] | None = None
    ramp_timeout_s: float = 10.0


@dataclass
class ExitReport:
    """What the guard did at the end of a run (for the summary and the log).

    ``cause``: ``"normal"`` or the exception type that ended the run. ``ramp_ticks``: rest
    ramp ticks sent; ``ramp_completed``: it reached the rest pose; ``ramp_skipped``: a
    LinkFault ended the run, so torque went off without a ramp. ``torque_off``: disable
    succeeded. ``errors``: failures during the shutdown itself, in order.
    """

    behaviour: ExitBehaviour
    cause: str
    ramp_ticks: int = 0
    ramp_completed: bool = False
    ramp_skipped: bool = False
    torque_off: bool = False
    closed: bool = False
    errors: list[str] = field(default_factory=list)


class Terminated(BaseException):
    """Raised in the main thread by SIGTERM while ``guarded`` runs (exit code 143).

    A BaseException, like KeyboardInterrupt, so that ``except Exception`` in a loop does
    not swallow it.
    """


class LinkFault(Exception):
    """Marks an error of the link itself (a lost port, a transfer to all joints failing).

    No ramp can be carried over a failed link: when such an error ends a run, the
    shutdown skips the rest ramp and turns torque off at once (``ExitReport.ramp_skipped``).
    A fault of some joints only is not one: the backend turns those off and reports them
    in ``JointState.faults``, and the rest ramp holds them while the others ramp.
    """


class ShutdownError(RuntimeError):
    """The safe-state shutdown itself failed after an otherwise normal run."""


class GuardedBackend:
    """The backend as the loop sees it inside ``guarded``: reads, limited commands, ramps.

    ``initial_state`` is the state read at connect. ``limiter`` holds the last command sent
    and the limiter counters. ``exit_report`` is set when the guard has shut down.
    """

    def __init__(self, backend: Backend, limits: SafetyLimits, dt: float,
                 sleep: Callable[[float], None]) -> None:
        self.backend = backend
        self.limits = limits
        self.dt = dt
        self._sleep = sleep
        self.initial_state: JointState | None = None
        self.limiter: Limiter | None = None
        self.stuck = StuckMonitor(limits, dt)
        self.exit_report: ExitReport | None = None

    def read(self) -> JointState:
        """Return the backend's present state."""
        return self.backend.read()

    def command(self, desired: np.ndarray, measured: np.ndarray) -> tuple[np.ndarray, LimitReport]:
        """Limit ``desired`` (n,) rad given ``measured`` (n,) rad, send it, return both.

        Returns the command actually sent (n,) rad and the limiter's report. Raises
        StuckJointError when a joint has not followed its command for too long.
        """
        if self.limiter is None:
            raise RuntimeError("command() before the rig was enabled; use it inside guarded()")
        previous = self.limiter.command
        command, report = self.limiter(desired, measured)
        self.backend.write(JointCommand(command))
        self.stuck.update(previous, measured)  # the command the measurement answers
        return command, report

    def ramp_to(self, target: np.ndarray, timeout_s: float) -> tuple[int, bool]:
        """Ramp to ``target`` (n,) rad at the limits' ramp speed, one tick per ``dt``.

        Returns the ticks sent and whether the target was reached within ``timeout_s``.
        Used for the start-up ramp to neutral and the rest ramp at exit. Joints the first
        read reports faulted (a servo torqued off after its fault) hold their command: the
        others ramp, and the held ones count as reached and not as stuck.
        """
        if self.limiter is None:
            raise RuntimeError("ramp_to() before the rig was enabled; use it inside guarded()")
        state = self.read()
        held = state.faults
        ramp = Ramp(self.limiter, np.where(held, self.limiter.command, target))
        max_ticks = max(1, math.ceil(timeout_s / self.dt - 1e-9))
        deadline = time.monotonic()
        ticks = 0
        while not ramp.done and ticks < max_ticks:
            if ticks:  # the first tick uses the read that found the held joints
                state = self.read()
            previous = self.limiter.command
            command, _ = ramp.step(state.positions)
            self.backend.write(JointCommand(command))
            self.stuck.update(previous, state.positions, held)
            ticks += 1
            deadline += self.dt
            self._sleep(max(0.0, deadline - time.monotonic()))
        return ticks, ramp.done


def _rest_target(limits: SafetyLimits, config: ExitConfig) -> np.ndarray:
    """Return the rest pose (n,) rad, checked against the limits before anything moves."""
    target = np.zeros(limits.n_joints) if config.rest_pose is None else config.rest_pose
    return limits.require_inside(np.asarray(target, dtype=float), "exit config: rest pose")


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    del frame
    raise Terminated(f"signal {signal.Signals(signum).name}")


@contextmanager
def guarded(
    backend: Backend,
    limits: SafetyLimits,
    dt: float,
    on_exit: ExitConfig | None = None,
    sleep: Callable[[float], None] = time.sleep,
) -> Iterator[GuardedBackend]:
    """Run ``backend`` so that every exit path ends in ``on_exit``'s safe state.

    ``dt`` s is the control period (the limiter's and the ramps'). ``sleep`` paces ramps
    (pass a no-op to run them as fast as possible). Connects, reads, refuses to enable a
    rig outside its limits (StartPoseError naming the joint, nothing enabled), enables,
    commands the present pose projected into the limits, and yields. While it runs in the
    main thread, SIGTERM raises Terminated there and SIGINT KeyboardInterrupt (even where
    the process inherited it ignored); the previous handlers are restored after.
    The shutdown never hides the exception that ended the run (its own failures are added
    as notes); after a normal run a failed shutdown raises ShutdownError.
    """
    config = on_exit or ExitConfig()
    if tuple(backend.joint_names) != limits.joint_names:
        raise ValueError(f"backend joints {backend.joint_names} differ from the safety limits' "
                         f"{limits.joint_names}; build both from the same rig description")
    rest = _rest_target(limits, config)
    rig = GuardedBackend(backend, limits, dt, sleep)
    in_main = threading.current_thread() is threading.main_thread()
    previous_handler = signal.signal(signal.SIGTERM, _raise_terminated) if in_main else None
    # SIGINT too, even where it was inherited ignored (a run started in the background):
    # an interrupt always stops the rig safely.
    previous_interrupt = (signal.signal(signal.SIGINT, signal.default_int_handler)
                          if in_main else None)
    if not in_main:
        log.warning("guarded() outside the main thread: SIGTERM will not stop this run "
                    "in the safe state; run the control loop in the main thread")
    stage = "start"
    cause: BaseException | None = None
    try:
        stage = "connect"
        backend.connect()
        rig.initial_state = backend.read()
        check_start_pose(rig.initial_state.positions, limits)
        stage = "enable"
        backend.enable()
        rig.limiter = Limiter(limits, rig.initial_state.positions, dt)
        backend.write(JointCommand(rig.limiter.command))
        stage = "run"
        yield rig
    except BaseException as exc:
        cause = exc
        raise
    finally:
        report = _shut_down(rig, config, rest, stage,
                            "normal" if cause is None else type(cause).__name__,
                            link_failed=isinstance(cause, LinkFault))
        rig.exit_report = report
        if in_main:
            # None: the old handler was not set from Python; the default is the best guess.
            signal.signal(signal.SIGTERM, previous_handler or signal.SIG_DFL)
            signal.signal(signal.SIGINT, previous_interrupt or signal.default_int_handler)
        if cause is not None:
            for error in report.errors:
                cause.add_note(f"during the safe-state shutdown: {error}")
        elif report.errors:
            raise ShutdownError("; ".join(report.errors))


def _shut_down(rig: GuardedBackend, config: ExitConfig, rest: np.ndarray, stage: str,
               cause: str, link_failed: bool = False) -> ExitReport:
    """Bring the rig to the safe state for ``stage`` reached; never raise, record errors.

    Every step catches BaseException: a second Ctrl-C or SIGTERM during the rest ramp
    cuts the ramp short but still turns torque off and closes the link. ``link_failed``
    (a LinkFault ended the run): no rest ramp, torque off at once.
    """
    report = ExitReport(config.behaviour, cause)

    def attempt(what: str, action: Callable[[], object], tries: int = 1) -> bool:
        for _ in range(tries):
            try:
                action()
            except BaseException as exc:
                error = f"{what} failed: {type(exc).__name__}: {exc}"
                log.error("safe-state shutdown: %s", error)
            else:
                return True
        report.errors.append(error)
        return False

    backend = rig.backend
    if stage in ("enable", "run"):
        enabled = stage == "run"
        report.ramp_skipped = config.behaviour is ExitBehaviour.REST and link_failed
        if config.behaviour is ExitBehaviour.REST and enabled and not link_failed:
            def ramp() -> None:
                report.ramp_ticks, report.ramp_completed = rig.ramp_to(rest,
                                                                       config.ramp_timeout_s)
            attempt("rest ramp", ramp)
            if not report.ramp_completed:
                report.errors.append(f"rest ramp stopped after {report.ramp_ticks} ticks "
                                     "before reaching the rest pose")
        # Holding needs a fully enabled rig; a failed enable goes limp instead.
        if config.behaviour is not ExitBehaviour.HOLD or not enabled:
            # Two tries: the first may be cut short by a second interrupt or a bus glitch.
            report.torque_off = attempt("disable", backend.disable, tries=2)
    if stage != "start":
        report.closed = attempt("close", backend.close)
    return report
