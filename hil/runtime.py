"""The runtime of ``hil run``: a run built from its runtime config and options, then run.

``prepare`` builds everything a run needs from ``RunOptions`` (the flags of ``hil run`` as
values) and the runtime config (``hil.run_config``) whose fields they override: the twin,
the policy runner (probed), the backend, the safety limits, the tracker (``hil.tracker``,
the simulated thrower of ``hil.thrower``), the estimator, the clock and the run log
(``hil.runlog``). ``PreparedRun.run`` then drives the rig inside ``hil.backend.guarded``,
so that every exit ends in the configured safe state: the start-up ramp to neutral, the
tracker begun, the loop (``hil.loop``) with the referee of simulated throws; it returns a
``RunOutcome`` (exit code, message, summary) however the run ended. ``hil run``
(``hil.commands.run``), the tools and the tests build their runs here.

The order is part of the safety case: the policy is probed before the backend is even
built, so a bad policy never gets torque; everything the policy phase needs (the tracker's
socket, the planned throws, the log file) is ready before the rig is opened, so nothing
slow runs between the start-up ramp and the first tick (the servos' Bus Watchdog is fed
by ticks only); the backend arms that watchdog last, in its ``enable``.

Exit codes (``RunOutcome.code``; every one with the summary logged, the rig in its safe
state): 0 a normal end; 2 refused to start (``RunRefused`` from ``prepare``: bad option,
policy or policy probe, config, bus file; or at the rig: start pose, bus not matching the
config, Bus Watchdog); 3 stopped by a fault (bus error past its timeout, port lost,
hardware alert, a stuck joint, policy output not finite, overruns); 4 stopped because
the run log could not be written (disk full: the log ends at its last whole line); 70
stopped by an internal error (a bug; the log has the traceback); 130 Ctrl-C; 143 SIGTERM.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import math
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from dynamixel_sdk import PortHandler

from hil.backend import (
    Backend,
    ExitBehaviour,
    GuardedBackend,
    ShutdownError,
    Terminated,
    guarded,
)
from hil.backends.dynamixel import DynamixelBackend
from hil.backends.sim import SimBackend
from hil.dynamixel.config import DEFAULT_BUS_FILE, load_firmware_config
from hil.dynamixel.errors import DynamixelError, PortError, ServoMismatchError, VerifyError
from hil.dynamixel.latency import latency_warning
from hil.estimator import BallisticEstimator
from hil.loop import (
    Clock,
    LoopStats,
    OverrunError,
    PolicyFaultError,
    RealClock,
    TickHook,
    VirtualClock,
    run_loop,
)
from hil.policy_runner import PolicyProbeError, PolicyRunner
from hil.referee import Referee, ThrowOutcome
from hil.run_config import (
    DEFAULT_RUN_CONFIG,
    RunConfig,
    config_record,
    load_run_config,
    with_overrides,
)
from hil.runlog import DEFAULT_KEEP, DEFAULT_MAX_BYTES, RunLog, RunLogError
from hil.safety import SafetyLimits, StartPoseError, StuckJointError
from hil.thrower import OnDemandThrows, ThrowSource, plan_throws, sampler_for, sim_feed
from hil.tracker import (
    ReplayFeed,
    ReplaySpec,
    SimSpec,
    ThrowSchedule,
    TrackerFeed,
    TrackerImperfections,
    TrackerSpec,
    UdpConfig,
    UdpFeed,
    UdpSpec,
    load_key,
    load_replay,
    parse_tracker_spec,
    sequence_file_for,
)
from sim.actions import ACTION_NAMES
from sim.config import DodgeConfig, load_config
from sim.description import Description
from sim.export import PolicyMismatchError
from sim.observation import OBSERVATION_NAMES
from sim.policy import BASELINES, load_policy
from sim.resources import shipped
from sim.throws import Throw, ThrowFileError
from sim.twin import Twin

DEFAULT_POLICY = shipped("hil", "policies", "rig.onnx")
"""The shipped policy, package data of ``hil`` (any working directory, any install)."""
EXIT_REFUSED = 2
EXIT_FAULT = 3
EXIT_LOG = 4
EXIT_INTERNAL = 70
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143
START_DELAY_S = 0.5
"""Time from the end of the start-up ramp to the first simulated throw, s."""
PAUSE_S = 1.0
"""Time between a sphere landing and the next throw, s."""
NEUTRAL_TIMEOUT_S = 15.0
"""The start-up ramp to neutral gives up after this long, s."""


class RunRefused(ValueError):
    """A run refused before the rig was touched (exit 2); the message names the input and
    the fix."""


@dataclass(frozen=True)
class RunOptions:
    """What one run is asked for beyond its runtime config: ``hil run``'s flags, as values.

    ``backend`` ``"sim"`` or ``"dynamixel"``; ``port`` the bus's serial device (None: the
    bus file's); ``policy`` an ONNX file or a baseline name; ``tracker`` ``sim``,
    ``udp://HOST:PORT`` or ``replay:FILE.csv``, with ``tracker_key`` (signed datagrams)
    and ``tracker_allow`` (source addresses) for UDP; ``throw`` ``PART:SIDE`` names and
    ``throws`` a CSV of simulated throws; ``log`` the run log (None: a timestamped file
    under ``runs/hil``), rotated past ``log_max_bytes`` bytes keeping ``log_keep`` parts;
    ``run_config`` the runtime config file and ``bus_config`` the firmware bus file;
    ``realtime`` False: a virtual clock (sim backend and tracker only); ``viewer`` MuJoCo's
    viewer; ``seed`` of the random throws and tracker noise. The rest override the runtime
    config's fields where not None: ``rate_hz`` Hz and ``duration_s`` s (``loop``),
    ``on_exit`` (``exit.behaviour``), ``tracker_latency_s`` s (``estimator.latency_s``),
    ``fault_timeout_s`` s (``dynamixel.fault_timeout_s``).
    """

    backend: str = "sim"
    port: str | None = None
    policy: str = str(DEFAULT_POLICY)
    tracker: str = "sim"
    tracker_key: Path | None = None
    tracker_allow: tuple[str, ...] = ()
    throw: tuple[str, ...] = ()
    throws: Path | None = None
    log: Path | None = None
    log_max_bytes: int = DEFAULT_MAX_BYTES
    log_keep: int = DEFAULT_KEEP
    run_config: Path = DEFAULT_RUN_CONFIG
    bus_config: Path = DEFAULT_BUS_FILE
    realtime: bool = True
    viewer: bool = False
    seed: int = 0
    rate_hz: float | None = None
    duration_s: float | None = None
    on_exit: ExitBehaviour | None = None
    tracker_latency_s: float | None = None
    fault_timeout_s: float | None = None

    def configured(self, config: RunConfig) -> RunConfig:
        """Return ``config`` with the fields these options override replaced (ValueError
        from the part's own checks)."""
        return with_overrides(
            config,
            loop=with_overrides(config.loop, rate_hz=self.rate_hz, duration_s=self.duration_s),
            estimator=with_overrides(config.estimator, latency_s=self.tracker_latency_s),
            exit=with_overrides(config.exit, behaviour=self.on_exit),
            dynamixel=with_overrides(config.dynamixel, fault_timeout_s=self.fault_timeout_s))


def _check_options(options: RunOptions, tracker: TrackerSpec) -> None:
    sim_tracker = isinstance(tracker, SimSpec)
    if (options.tracker_allow or options.tracker_key) and not isinstance(tracker, UdpSpec):
        raise RunRefused("--tracker-allow and --tracker-key are for UDP datagrams; use "
                         "them with --tracker udp://HOST:PORT")
    if (options.throw or options.throws) and not sim_tracker:
        raise RunRefused("--throw/--throws fly simulated throws; use them with --tracker sim")
    if not options.realtime and not (options.backend == "sim" and sim_tracker):
        raise RunRefused("--no-realtime needs --backend sim and --tracker sim (real "
                         "hardware and trackers run on the real clock)")
    if options.viewer and (options.backend != "sim" or not options.realtime
                           or not sim_tracker):
        raise RunRefused("--viewer needs --backend sim, --tracker sim and real time")
    if options.viewer and (options.throw or options.throws):
        raise RunRefused("--viewer throws at the parts you double-click; drop --throw/--throws")


def _load_policy(spec: str, desc: Description) -> Any:
    if spec not in BASELINES and not Path(spec).exists():
        fix = ("pass --policy FILE.onnx (or still/reflex), e.g. one exported with `hil train`, "
               "then `hil export --run RUN`, which writes RUN/rig.onnx")
        raise RunRefused(f"policy file {spec} not found; {fix}")
    try:
        return load_policy(spec, desc)
    except PolicyMismatchError as exc:
        raise RunRefused(f"{exc}") from exc


def _backend(options: RunOptions, config: RunConfig, desc: Description,
             period: float) -> Backend:
    if options.backend == "sim":
        return SimBackend(desc, period)
    try:
        firmware = load_firmware_config(options.bus_config)
    except DynamixelError as exc:
        raise RunRefused(str(exc)) from exc
    if firmware.description.sha256 != desc.sha256:
        raise RunRefused(f"{options.bus_config} is for description "
                         f"{firmware.description.name!r}, not {desc.name!r}")
    port = options.port or firmware.bus.port
    warning = latency_warning(port)
    if warning is not None:
        print(f"warning: {warning}", flush=True)
    return DynamixelBackend(firmware, PortHandler(port),
                            fault_timeout_s=config.dynamixel.fault_timeout_s)


@dataclass
class _Tracking:
    """The tracker, prepared before the rig is touched; ``begin`` starts simulated throws.

    ``feed``: an external feed, ready (None for simulated throws until ``begin``);
    ``throws``: the planned simulated throws (None: on demand, the viewer's); ``finite``:
    they end; ``source``: the true sphere, for simulated throws once begun.
    """

    feed: TrackerFeed | None
    imperfections: TrackerImperfections = field(default_factory=TrackerImperfections)
    throws: Iterable[Throw] | None = None
    finite: bool = False
    source: ThrowSource | None = None

    def begin(self, now: float, rng: np.random.Generator) -> TrackerFeed:
        """Return the feed; simulated throws start at ``now`` s (the first one a bit later)."""
        if self.feed is None:
            self.source = (OnDemandThrows() if self.throws is None else
                           ThrowSchedule(self.throws, start=now + START_DELAY_S, pause_s=PAUSE_S))
            self.feed = sim_feed(self.source, self.imperfections, rng, now)
        return self.feed

    def close(self) -> None:
        """Release the feed's socket, if any."""
        if self.feed is not None:
            self.feed.close()


def _tracking(options: RunOptions, tracker: TrackerSpec, twin: Twin, task: DodgeConfig,
              rng: np.random.Generator, imperfections: TrackerImperfections) -> _Tracking:
    """Return the tracker prepared from the options (RunRefused naming a bad input)."""
    if isinstance(tracker, UdpSpec):
        try:
            key_file = options.tracker_key
            key = load_key(key_file) if key_file is not None else None
            marks = sequence_file_for(key_file) if key_file is not None else None
            return _Tracking(UdpFeed(UdpConfig(tracker.host, tracker.port, key=key,
                                               allow=options.tracker_allow,
                                               sequence_file=marks)))
        except (OSError, ValueError) as exc:
            raise RunRefused(str(exc)) from exc
    if isinstance(tracker, ReplaySpec):
        try:
            return _Tracking(ReplayFeed(load_replay(tracker.path)))
        except ValueError as exc:
            raise RunRefused(str(exc)) from exc
    if options.viewer:
        return _Tracking(None, imperfections)
    try:
        throws = plan_throws(sampler_for(twin, task), rng, options.throw, options.throws)
    except (ValueError, ThrowFileError) as exc:
        raise RunRefused(str(exc)) from exc
    return _Tracking(None, imperfections, throws, finite=bool(options.throw or options.throws))


def _default_log() -> Path:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs/hil") / f"run-{stamp}.log.jsonl"


def prepare(options: RunOptions, backend: Backend | None = None) -> PreparedRun:
    """Return the run ``options`` ask for, built and checked, the rig not yet touched.

    ``backend`` replaces the one ``options.backend`` would build, with its own settings
    (tests and tools pass the dynamixel backend on an in-process emulator). Raises
    RunRefused naming the bad option, config field, policy or file. The prepared run holds
    the tracker's socket and the open log: ``run`` it (once), which releases both.
    """
    try:
        tracker = parse_tracker_spec(options.tracker)
        file_config, desc = load_run_config(options.run_config)
        config = options.configured(file_config)
    except ValueError as exc:
        raise RunRefused(str(exc)) from exc
    _check_options(options, tracker)
    twin = Twin(desc)
    policy = _load_policy(options.policy, desc)
    task = load_config(desc.name)
    runner = PolicyRunner(policy, twin, float(np.mean(task.throws.radius_m)),
                          task.episode.guard_lookahead_s)
    try:
        runner.probe()  # before the backend exists: a bad policy never gets torque
    except PolicyProbeError as exc:
        raise RunRefused(f"refused to start: {exc}") from exc
    period = config.loop.period
    if not math.isclose(period, desc.control_period):
        print(f"note: the policy was trained at {1 / desc.control_period:g} Hz; running at "
              f"{config.loop.rate_hz:g} Hz")
    backend = backend or _backend(options, config, desc, period)
    limits = SafetyLimits.from_description(desc, config.safety)
    clock = RealClock() if options.realtime else VirtualClock()
    rng = np.random.default_rng(options.seed)
    tracking = _tracking(options, tracker, twin, task, rng, config.tracker)
    log_path = options.log or _default_log()
    header = {"joint_names": desc.joint_names, "observation_names": OBSERVATION_NAMES,
              "action_names": ACTION_NAMES, "rate_hz": config.loop.rate_hz,
              "backend": options.backend, "policy": options.policy,
              "tracker": options.tracker, "tracker_signed": options.tracker_key is not None,
              "throw": options.throw, "throws": options.throws, "seed": options.seed,
              "on_exit": config.exit.behaviour.value, "realtime": options.realtime,
              "run_config": str(options.run_config), "config": config_record(config)}
    try:
        log = RunLog(log_path, header, max_bytes=options.log_max_bytes, keep=options.log_keep)
    except OSError as exc:
        tracking.close()
        raise RunRefused(str(exc)) from exc
    return PreparedRun(options, config, twin, task, runner, backend, limits, clock, rng,
                       tracking, BallisticEstimator(config.estimator), log)


@dataclass(frozen=True)
class RunOutcome:
    """How a run ended: exit ``code`` (module docstring) and ``message`` (empty after a
    normal end), the end-of-run ``summary`` (as logged), the ``log_path`` and the error
    that cut the log short (None: it is complete)."""

    code: int
    message: str
    summary: dict[str, Any]
    log_path: Path
    log_failed: RunLogError | None


@dataclass
class PreparedRun:
    """A run built by ``prepare``, the rig not yet touched; ``run`` drives it to its end.

    ``runner`` and ``tracking.feed`` (an external tracker's, ready) are there for tools
    that watch the run (``tools/bench_runtime.py``).
    """

    options: RunOptions
    config: RunConfig
    twin: Twin
    task: DodgeConfig
    runner: PolicyRunner
    backend: Backend
    limits: SafetyLimits
    clock: Clock
    rng: np.random.Generator
    tracking: _Tracking
    estimator: BallisticEstimator
    log: RunLog

    def run(self, on_tick: TickHook | None = None) -> RunOutcome:
        """Run the rig from the start-up ramp to its safe state; return how it ended.

        ``on_tick`` is called after every tick (a tool's probe; the viewer has its own).
        Every ending, Ctrl-C and SIGTERM included, becomes the outcome's code and message
        (module docstring), the rig in its safe state and the summary logged.
        """
        assert on_tick is None or not self.options.viewer, "the viewer has its own on_tick"
        progress = _Progress(self.tracking)
        sleep: Callable[[float], None] = time.sleep if self.options.realtime else _no_sleep
        period = self.config.loop.period
        log = self.log
        with log:
            try:
                with guarded(self.backend, self.limits, period, self.config.exit,
                             sleep=sleep) as rig:
                    progress.rig = rig
                    ticks, reached = rig.ramp_to(np.zeros(self.twin.n_joints),
                                                 NEUTRAL_TIMEOUT_S)
                    log.event("ramp", to="neutral", ticks=ticks, reached=reached)
                    if not reached:
                        raise StartPoseError("the start-up ramp did not reach the neutral pose "
                                             f"in {NEUTRAL_TIMEOUT_S:g} s; check for a stuck "
                                             "joint")
                    self._policy_phase(rig, progress, on_tick)
            except (StartPoseError, ServoMismatchError, VerifyError, PortError) as exc:
                progress.end(EXIT_REFUSED, f"refused to start: {exc}", noted=False)
            except RunLogError as exc:
                progress.end(EXIT_LOG, f"stopped: {exc}")
            except (DynamixelError, OverrunError, PolicyFaultError, StuckJointError) as exc:
                progress.end(EXIT_FAULT, f"stopped: {exc}")
            except ShutdownError as exc:
                progress.end(EXIT_FAULT, "the run ended but the safe-state shutdown did not "
                             f"complete: {exc}", noted=False)
            except KeyboardInterrupt:
                progress.end(EXIT_INTERRUPTED, "interrupted (Ctrl-C)")
            except Terminated as exc:
                progress.end(EXIT_TERMINATED, f"terminated ({exc})")
            except Exception as exc:  # a bug: still the summary, the log and the safe state
                progress.end(EXIT_INTERNAL, f"stopped by an internal error "
                             f"({type(exc).__name__}: {exc}); this is a bug: please report "
                             "it with the run log")
                with contextlib.suppress(RunLogError):
                    log.event("internal_error", traceback=traceback.format_exc())
            finally:
                progress.tracking.close()
            summary = progress.summary()
            with contextlib.suppress(RunLogError):  # the log failed: the summary is printed
                log.summary(summary)
        return RunOutcome(progress.code, progress.message, summary, log.path, log.failed)

    def _policy_phase(self, rig: GuardedBackend, progress: _Progress,
                      on_tick: TickHook | None) -> None:
        """Start the tracker, run the loop into ``progress.stats`` (all else is built before).

        Nothing slow happens between the start-up ramp and the first tick: the servos' Bus
        Watchdog (100 ms) is fed by every tick only.
        """
        clock = self.clock
        if isinstance(clock, VirtualClock):
            clock.t = time.monotonic()  # the start-up ramp took real time; stay monotonic
        tracking = progress.tracking
        feed = tracking.begin(clock.now(), self.rng)
        viewer = None
        if self.options.viewer:
            from hil.viewer import OnlineViewer  # needs a display: imported only when asked

            assert isinstance(self.backend, SimBackend)
            assert isinstance(tracking.source, OnDemandThrows)
            viewer = OnlineViewer(self.backend, tracking.source,
                                  sampler_for(self.twin, self.task))
            on_tick = viewer.on_tick
        if tracking.source is not None:
            progress.referee = Referee(tracking.source, self.twin.shapes)
        referee = progress.referee

        def finished() -> bool:
            if viewer is not None:
                return not viewer.running
            return (tracking.finite and tracking.source is not None
                    and tracking.source.finished and referee is not None
                    and referee.pending == 0)

        try:
            progress.stats = run_loop(rig, self.runner, feed, self.estimator, self.log,
                                      self.config.loop, clock, referee=referee,
                                      on_outcome=_print_outcome, finished=finished,
                                      on_tick=on_tick, stats=progress.stats)
        finally:
            if viewer is not None:
                viewer.close()


def run(options: RunOptions, backend: Backend | None = None) -> RunOutcome:
    """Prepare and run ``options`` (``prepare``'s ``backend`` and RunRefused); return how
    it ended."""
    return prepare(options, backend).run()


def _no_sleep(seconds: float) -> None:
    del seconds


def _print_outcome(outcome: ThrowOutcome) -> None:
    print(outcome.line(), flush=True)


@dataclass
class _Progress:
    """What a run did, filled in as it goes, for the summary however it ends."""

    tracking: _Tracking
    rig: GuardedBackend | None = None
    referee: Referee | None = None
    stats: LoopStats = field(default_factory=LoopStats)
    code: int = 0
    message: str = ""

    def end(self, code: int, message: str, noted: bool = True) -> None:
        """Record the exit ``code`` and ``message``, followed if ``noted`` by what the
        safe-state shutdown reached."""
        self.code, self.message = code, message + (self.exit_note() if noted else "")

    def exit_note(self) -> str:
        """Return what the safe-state shutdown did, to end a message: reached, or not."""
        report = self.rig.exit_report if self.rig is not None else None
        if report is None:
            return ""
        if report.errors:
            return f"; the safe state was not fully reached: {'; '.join(report.errors)}"
        reached = {ExitBehaviour.HOLD: "holding the last command",
                   ExitBehaviour.REST: "ramped to rest, torque off",
                   ExitBehaviour.OFF: "torque off"}[report.behaviour]
        if report.ramp_skipped:
            reached = "torque off at once: no rest ramp over a failed bus"
        return f"; safe state reached ({reached})"

    def summary(self) -> dict[str, Any]:
        """Return the end-of-run figures (logged, and printed by ``hil run``)."""
        stats = self.stats
        out: dict[str, Any] = {
            "ticks": stats.ticks, "overruns": stats.overruns,
            "worst_overrun_streak": stats.worst_overrun_streak,
            "compute_p50_ms": stats.percentile_ms(stats.compute_s, 50),
            "compute_p99_ms": stats.percentile_ms(stats.compute_s, 99),
            "bus_p50_ms": stats.percentile_ms(stats.bus_s, 50),
            "bus_p99_ms": stats.percentile_ms(stats.bus_s, 99),
            "non_finite_ticks": stats.non_finite_ticks,
            "off_balance_ticks": stats.off_balance_ticks,
            "first_off_balance_s": stats.first_off_balance_s,
            "guarded_ticks": stats.guarded_ticks, "code": self.code,
            "message": self.message,
        }
        if self.rig is not None and self.rig.limiter is not None:
            counter = self.rig.limiter.counter
            out["limiter"] = {k: v.tolist() for k, v in counter.counts.items()}
            out["limiter_text"] = counter.summary()
        if self.rig is not None and self.rig.exit_report is not None:
            out["exit"] = dataclasses.asdict(self.rig.exit_report)
        if self.rig is not None and isinstance(self.rig.backend, DynamixelBackend):
            out["bus"] = dataclasses.asdict(self.rig.backend.bus.stats)
        feed = self.tracking.feed
        if feed is not None:
            out["tracker"] = {"accepted": feed.accepted,
                              "drops": {str(k): v for k, v in feed.drops.items()}}
        if self.referee is not None:
            outcomes = self.referee.outcomes
            out["throws"] = {"decided": len(outcomes),
                             "dodged": sum(o.dodged for o in outcomes),
                             "hit": sum(not o.dodged for o in outcomes),
                             "undecided": self.referee.pending,
                             "hit_parts": [o.hit_part for o in outcomes if not o.dodged]}
        return out
