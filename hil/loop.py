"""The fixed-rate control loop: read, estimate, observe, infer, limit, write, log.

``run_loop`` runs ticks every ``1 / rate_hz`` s on a monotonic clock (``RealClock``), or
back to back on a ``VirtualClock`` that advances one period a tick (``--no-realtime``:
the sim backend as fast as the machine goes, everything else unchanged). Each tick:

1. ``read`` the measured joint state (the bus wait, timed apart);
2. poll the tracker feed and update the estimator; estimate the sphere at the tick time;
3. the policy runner builds the observation, infers and rate-limits (``PolicyRunner``);
4. the safety limiter and ``write`` (``GuardedBackend.command``; the write timed apart);
5. the referee checks simulated throws against the measured pose; the tick is logged.

Between ticks the loop waits in the tracker feed (``TrackerFeed.wait_until``), so a UDP
feed reads its datagrams as they come rather than letting a flood fill the socket buffer.
A tick that ends after its deadline is an overrun (counted; the schedule restarts from
now rather than racing to catch up); more than ``max_overruns_in_row`` in a row stop the
run (``OverrunError``). A policy whose output is non-finite for ``max_non_finite_in_row``
ticks in a row stops it too (``PolicyFaultError``; meanwhile the limiter holds). Backend
errors propagate: the caller's ``guarded`` brings the rig to its safe state.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hil.backend import GuardedBackend
from hil.estimator import BallisticEstimator, SphereEstimate
from hil.policy_runner import Decision, PolicyRunner
from hil.referee import Referee, ThrowOutcome
from hil.runlog import RunLog
from hil.tracker import TrackerFeed, TrackerSample
from sim.observation import OBSERVATION_NAMES

COM_MARGIN = OBSERVATION_NAMES.index("com_margin")
"""The observation entry: how far the CoM's projection is inside the support polygon, m."""


class RealClock:
    """``time.monotonic`` and sleeping until a time (real-time runs)."""

    def now(self) -> float:
        """Return the monotonic time, s."""
        return time.monotonic()

    def sleep_until(self, t: float, wait: Callable[[float], None] | None = None) -> None:
        """Sleep until monotonic time ``t`` s (return at once when it has passed).

        ``wait(t)`` does the sleeping when given (the tracker feed, reading its socket).
        """
        if wait is not None:
            wait(t)
            return
        delay = t - time.monotonic()
        if delay > 0:
            time.sleep(delay)


class VirtualClock:
    """A clock that jumps to each tick's deadline instead of waiting (``--no-realtime``)."""

    def __init__(self, start: float | None = None) -> None:
        self.t = time.monotonic() if start is None else start

    def now(self) -> float:
        """Return the virtual time, s."""
        return self.t

    def sleep_until(self, t: float, wait: Callable[[float], None] | None = None) -> None:
        """Move the time to ``t`` s at once (``wait`` is not called: nothing waits)."""
        del wait
        self.t = max(self.t, t)


Clock = RealClock | VirtualClock


class OverrunError(RuntimeError):
    """Too many ticks in a row missed their deadline."""


class PolicyFaultError(RuntimeError):
    """The policy emitted non-finite output for too many ticks in a row."""


@dataclass(frozen=True)
class LoopConfig:
    """Settings of the loop.

    ``rate_hz`` Hz; ``duration_s`` s of policy run, to the nearest tick (None: until
    stopped, or until every planned throw is decided); ``max_overruns_in_row`` and
    ``max_non_finite_in_row`` ticks: see the module docstring.
    """

    rate_hz: float = 50.0
    duration_s: float | None = None
    max_overruns_in_row: int = 25
    max_non_finite_in_row: int = 5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 0 < self.rate_hz <= 1000):
            raise ValueError(f"--rate {self.rate_hz}: give a rate in (0, 1000] Hz")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ValueError(f"--duration {self.duration_s}: give a positive number of seconds")

    @property
    def period(self) -> float:
        """Return the control period, s."""
        return 1.0 / self.rate_hz


@dataclass
class LoopStats:
    """What the loop did: ``ticks``, ``overruns``, the longest run of overruns in a row,
    per-tick ``compute_s`` (everything but the bus wait) and ``bus_s`` (read + write),
    ``samples`` tracker samples accepted, ``estimated_ticks`` ticks with a sphere,
    ``non_finite_ticks`` ticks whose policy output was not finite, ``off_balance_ticks``
    ticks whose measured centre of mass was outside the support polygon (training's fall),
    ``first_off_balance_s`` s since the start when that first happened (None: never) and
    ``guarded_ticks`` ticks the balance guard held the body (``sim.balance_guard``)."""

    ticks: int = 0
    overruns: int = 0
    worst_overrun_streak: int = 0
    compute_s: list[float] = field(default_factory=list)
    bus_s: list[float] = field(default_factory=list)
    samples: int = 0
    estimated_ticks: int = 0
    non_finite_ticks: int = 0
    off_balance_ticks: int = 0
    first_off_balance_s: float | None = None
    guarded_ticks: int = 0

    def percentile_ms(self, values: list[float], q: float) -> float:
        """Return the ``q``-th percentile of ``values`` (s) in ms (nan when empty)."""
        return float(np.percentile(values, q) * 1000) if values else math.nan


TickHook = Callable[[float, Decision, SphereEstimate | None], None]
"""Called after every tick with (time s, decision, estimate): the viewer's refresh."""


def _estimate_record(estimate: SphereEstimate | None) -> dict[str, object] | None:
    if estimate is None:
        return None
    return {"p": estimate.position, "v": estimate.velocity, "r": estimate.radius}


def _sample_record(sample: TrackerSample, start: float) -> dict[str, object]:
    return {"t": sample.time - start, "p": sample.position, "r": sample.radius}


def run_loop(rig: GuardedBackend, runner: PolicyRunner, feed: TrackerFeed,
             estimator: BallisticEstimator, log: RunLog, config: LoopConfig, clock: Clock,
             referee: Referee | None = None,
             on_outcome: Callable[[ThrowOutcome], None] | None = None,
             finished: Callable[[], bool] | None = None,
             on_tick: TickHook | None = None, stats: LoopStats | None = None) -> LoopStats:
    """Run the policy on ``rig`` until the duration is over or ``finished()``; return stats.

    ``referee`` (simulated throws) decides throws, each passed to ``on_outcome`` and
    logged. ``stats`` (filled in place, so the caller has it when the loop raises)
    defaults to a new one. Raises OverrunError, PolicyFaultError, or what the backend
    raises; ticks already run are in ``log`` either way.
    """
    period = config.period
    stats = LoopStats() if stats is None else stats
    start = clock.now()
    deadline = start
    overrun_streak = non_finite_streak = 0
    if rig.limiter is None:
        raise RuntimeError("run_loop() needs an enabled rig; run it inside guarded()")
    limiter = rig.limiter
    while True:
        now = clock.now()
        # Half a period of slack: the run ends at the tick nearest its duration, whatever
        # the rounding of a clock that sums periods onto a large start (the uptime).
        if config.duration_s is not None and now - start >= config.duration_s - period / 2:
            break
        if finished is not None and finished():
            break
        t0 = time.perf_counter()
        state = rig.read()
        t1 = time.perf_counter()
        samples = feed.poll(now)
        estimator.add(samples, now)
        estimate = estimator.estimate(now)
        decision = runner.decide(state, estimate, limiter.command, limiter.velocity, period)
        t2 = time.perf_counter()
        command, report = rig.command(decision.desired, state.positions)
        t3 = time.perf_counter()
        outcomes = referee.update(now, decision.pose) if referee is not None else []
        if on_tick is not None:
            on_tick(now, decision, estimate)
        deadline += period
        overrun = clock.now() > deadline
        t4 = time.perf_counter()
        compute = (t2 - t1) + (t4 - t3)
        stats.ticks += 1
        stats.compute_s.append(compute)
        stats.bus_s.append((t1 - t0) + (t3 - t2))
        stats.samples += len(samples)
        stats.estimated_ticks += estimate is not None
        stats.guarded_ticks += decision.guarded
        if decision.obs[COM_MARGIN] < 0:
            stats.off_balance_ticks += 1
            if stats.first_off_balance_s is None:
                stats.first_off_balance_s = now - start
                log.event("off_balance", t=now - start, com_margin_m=decision.obs[COM_MARGIN])
        log.tick({
            "t": now - start, "obs": decision.obs, "action": decision.action,
            "target": decision.targets, "desired": decision.desired, "command": command,
            "q": state.positions, "qd": state.velocities, "faults": state.faults.astype(int),
            "guarded": int(decision.guarded),
            "limited": report.limited.astype(int), "non_finite": report.non_finite.astype(int),
            "blind": report.blind.astype(int), "sphere": _estimate_record(estimate),
            "samples": len(samples), "tracker": [_sample_record(s, start) for s in samples],
            "compute_s": compute, "overrun": int(overrun),
        })
        for outcome in outcomes:
            log.event("outcome", index=outcome.index, target=outcome.throw.target,
                      side=outcome.throw.side, hit_part=outcome.hit_part,
                      min_clearance_m=outcome.min_clearance_m, t=outcome.decided_at - start)
            if on_outcome is not None:
                on_outcome(outcome)
        if decision.finite:
            non_finite_streak = 0
        else:
            stats.non_finite_ticks += 1
            non_finite_streak += 1
            if non_finite_streak >= config.max_non_finite_in_row:
                raise PolicyFaultError(
                    f"the policy emitted non-finite output for {non_finite_streak} ticks in a "
                    "row (the limiter held the last command); check the policy file, or "
                    "re-export it with `hil export`")
        if overrun:
            stats.overruns += 1
            overrun_streak += 1
            stats.worst_overrun_streak = max(stats.worst_overrun_streak, overrun_streak)
            if overrun_streak > config.max_overruns_in_row:
                raise OverrunError(
                    f"{overrun_streak} ticks in a row missed their {period * 1000:.1f} ms "
                    f"deadline; lower --rate, or free the CPU (other processes, --viewer)")
            deadline = clock.now()
        else:
            overrun_streak = 0
            clock.sleep_until(deadline, feed.wait_until)
    return stats
