"""The safety limiter: pure functions between the policy and every backend.

``limit`` turns a desired joint pose into a command the rig may execute. The stages, in
order (each is a clip of every joint to an interval):

1. non-finite desired values hold the previous command (exactly: no later stage moves a
   held joint, whatever the measurement);
2. clip to the soft position limits (the hard limits of the description shrunk by a margin);
3. clip the change of velocity per tick to ``max_acceleration * dt`` (optional);
4. clip to ``measured ± max_tracking_error`` (joints whose measurement is non-finite hold
   the previous command instead: the limiter does not move a joint it cannot see);
5. clip to the soft position limits intersected with ``previous ± max_velocity * dt``.

Guarantees, for any inputs of the right shape (NaN, inf, huge, oscillating) and any valid
``SafetyLimits`` and ``dt > 0``. Let ``p`` be the previous command projected into the soft
limits (``p = previous`` when ``previous`` is finite and inside them; a non-finite entry is
replaced by the measured position, or by the middle of the soft range when that is not
finite either, then clipped). The command ``c`` then satisfies, per joint:

- ``soft_lower <= c <= soft_upper`` exactly;
- ``|c - p| <= max_velocity * dt`` (up to one rounding of ``p ± max_velocity * dt``,
  below 1e-12 rad for the rig's ranges). When the previous command was already inside
  the limits (every tick after the first) this is the per-tick velocity bound itself; on
  a first tick from a previous command outside the soft limits, the step from it may be
  larger by the projection distance;
- ``|c - measured| <= max_tracking_error`` (up to the same rounding) whenever the desired
  value is finite and that window meets the window of the last stage (stage 5 is last,
  so the position and velocity bounds win a conflict);
- ``c = p`` where the desired value or the measurement is not finite (held).

The acceleration limit is best effort: stages 4 and 5 override it (a joint moving fast
towards a limit is stopped by the limit, not by a smooth deceleration).

Start-up: ``check_start_pose`` refuses a measured pose outside the limits by more than a
tolerance, naming the joint; ``Ramp`` moves the command to a target pose at a slow speed,
every step through ``limit``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.description import Description

# Names of the per-joint amounts in a LimitReport, in stage order (used by the counter).
LIMIT_KINDS = ("position", "acceleration", "tracking", "velocity")


class StartPoseError(RuntimeError):
    """The measured pose is outside the limits: the rig must not be enabled."""


class StuckJointError(RuntimeError):
    """A joint stayed far from its command for too long: stuck, blocked, or not obeying."""


@dataclass(frozen=True)
class SafetyConfig:
    """User settings of the limiter (from the runtime config).

    ``soft_margin`` rad: the soft limits sit this far inside the hard ones.
    ``velocity_scale``: fraction (0, 1] of each joint's ``max_speed`` the command may move.
    ``max_tracking_error`` rad: the most the command may lead the measured position.
    ``max_acceleration`` rad/s² or None: optional bound on the change of command velocity.
    ``start_tolerance`` rad: how far outside the soft limits a joint may be at start-up.
    ``ramp_speed`` rad/s: speed of the start-up and rest ramps (capped by the velocity limit).
    ``stuck_error`` rad and ``stuck_time_s`` s: a joint whose command leads its measured
    position by more than ``stuck_error`` for ``stuck_time_s`` is stuck (a fault). Keep it
    below ``max_tracking_error`` (the limiter keeps the lead under that, so a larger value
    never fires); the twin
    running the shipped policy leads by up to 0.31 rad, above 0.3 rad for 0.4 s at most.
    """

    soft_margin: float = math.radians(2.0)
    velocity_scale: float = 1.0
    max_tracking_error: float = 0.35
    max_acceleration: float | None = None
    start_tolerance: float = math.radians(5.0)
    ramp_speed: float = 0.3
    stuck_error: float = 0.3
    stuck_time_s: float = 1.0

    def __post_init__(self) -> None:
        checks = {
            "soft_margin": self.soft_margin >= 0,
            "velocity_scale": 0 < self.velocity_scale <= 1,
            "max_tracking_error": self.max_tracking_error > 0,
            "max_acceleration": self.max_acceleration is None or self.max_acceleration > 0,
            "start_tolerance": self.start_tolerance >= 0,
            "ramp_speed": self.ramp_speed > 0,
            "stuck_error": self.stuck_error > 0,
            "stuck_time_s": self.stuck_time_s > 0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not ok or (value is not None and not math.isfinite(value)):
                raise ValueError(
                    f"safety config: {name} = {value!r} is invalid; give a finite value "
                    "(margins and tolerances >= 0, speeds and errors > 0, 0 < velocity_scale <= 1)"
                )


def _clip(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Return ``x`` clipped elementwise to [lower, upper] (finite ``x``; faster than np.clip)."""
    return np.minimum(np.maximum(x, lower), upper)


def _frozen(values: np.ndarray | float, n: int, name: str) -> np.ndarray:
    """Return a read-only float array (n,) broadcast from ``values``; check it is finite."""
    array = np.array(np.broadcast_to(np.asarray(values, dtype=float), (n,)))
    if not np.all(np.isfinite(array)):
        raise ValueError(f"safety limits: {name} must be finite, got {array}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class SafetyLimits:
    """Per-joint limits the limiter enforces, in canonical joint order.

    ``lower``/``upper`` (n,) rad are the soft position limits; ``max_velocity`` (n,) rad/s;
    ``max_tracking_error`` (n,) rad; ``max_acceleration`` (n,) rad/s² or None;
    ``start_tolerance`` rad; ``ramp_speed`` rad/s; ``stuck_error`` rad and ``stuck_time_s``
    s (``StuckMonitor``). Arrays are read-only.
    """

    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    max_velocity: np.ndarray
    max_tracking_error: np.ndarray
    max_acceleration: np.ndarray | None = None
    start_tolerance: float = 0.0
    ramp_speed: float = 0.3
    stuck_error: float = 0.3
    stuck_time_s: float = 1.0

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        set_ = object.__setattr__  # frozen: normalise the arrays once, here
        for name in ("lower", "upper", "max_velocity", "max_tracking_error"):
            set_(self, name, _frozen(getattr(self, name), n, name))
        if self.max_acceleration is not None:
            set_(self, "max_acceleration", _frozen(self.max_acceleration, n, "max_acceleration"))
        for i, joint in enumerate(self.joint_names):
            if not self.lower[i] < self.upper[i]:
                raise ValueError(
                    f"safety limits: joint {joint!r}: soft range [{self.lower[i]:.4f}, "
                    f"{self.upper[i]:.4f}] rad is empty; reduce the soft margin"
                )
        positive = [("max_velocity", self.max_velocity),
                    ("max_tracking_error", self.max_tracking_error)]
        if self.max_acceleration is not None:
            positive.append(("max_acceleration", self.max_acceleration))
        for name, values in positive:
            if np.any(values <= 0):
                raise ValueError(f"safety limits: {name} must be > 0, got {values}")

    @property
    def n_joints(self) -> int:
        """Return the number of joints."""
        return len(self.joint_names)

    @classmethod
    def from_description(cls, description: Description, config: SafetyConfig) -> SafetyLimits:
        """Build the limits from the rig description's hard limits and speeds and ``config``."""
        lower = description.lower + config.soft_margin
        upper = description.upper - config.soft_margin
        for i, joint in enumerate(description.joint_names):
            if lower[i] >= upper[i]:
                raise ValueError(
                    f"safety config: soft_margin {math.degrees(config.soft_margin):.1f} deg "
                    f"leaves no range for joint {joint!r} (hard range "
                    f"[{math.degrees(description.lower[i]):.1f}, "
                    f"{math.degrees(description.upper[i]):.1f}] deg); reduce soft_margin"
                )
        return cls(
            joint_names=description.joint_names,
            lower=lower,
            upper=upper,
            max_velocity=description.max_speed * config.velocity_scale,
            max_tracking_error=np.full(len(lower), config.max_tracking_error),
            max_acceleration=(None if config.max_acceleration is None
                              else np.full(len(lower), config.max_acceleration)),
            start_tolerance=config.start_tolerance,
            ramp_speed=config.ramp_speed,
            stuck_error=config.stuck_error,
            stuck_time_s=config.stuck_time_s,
        )

    def require_inside(self, pose: np.ndarray, what: str) -> np.ndarray:
        """Return ``pose`` (n,) rad as an array; raise ValueError naming joints outside."""
        pose = _checked(what, pose, self.n_joints)
        outside = ~((self.lower <= pose) & (pose <= self.upper))
        if outside.any():
            names = ", ".join(self.joint_names[i] for i in np.flatnonzero(outside))
            raise ValueError(f"{what} is outside the soft limits for {names}; "
                             "choose a pose inside the limits")
        return pose

    def project(self, pose: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
        """Return ``pose`` (n,) rad clipped into the soft limits.

        Non-finite entries take ``fallback``'s value where that is finite, else the middle
        of the soft range.
        """
        pose = np.asarray(pose, dtype=float)
        finite = np.isfinite(pose)
        if not finite.all():
            middle = 0.5 * (self.lower + self.upper)
            if fallback is not None:
                middle = np.where(np.isfinite(fallback), fallback, middle)
            pose = np.where(finite, pose, middle)
        return _clip(pose, self.lower, self.upper)


@dataclass(frozen=True, eq=False)
class LimitReport:
    """What ``limit`` changed in one tick, per joint (arrays (n,)).

    ``limited``: the command is not the desired value (held, clipped, or both).
    ``non_finite``: the desired value was NaN/inf and the previous command was held.
    ``blind``: the measured value was NaN/inf and the previous command was held.
    ``position``, ``acceleration``, ``tracking``, ``velocity`` rad: how far each stage moved
    the value (0 where it did not act); position counts both soft-limit clips, and two
    stages may cancel (tracking pushes out of the soft range, position brings it back).
    ``projected`` rad: how far the previous command had to move into the limits (nonzero
    only on a first tick from outside; inf where it was not finite).
    """

    limited: np.ndarray
    non_finite: np.ndarray
    blind: np.ndarray
    position: np.ndarray
    acceleration: np.ndarray
    tracking: np.ndarray
    velocity: np.ndarray
    projected: np.ndarray

    @property
    def any(self) -> bool:
        """Return whether any joint's command is not its desired value this tick."""
        return bool(self.limited.any())


def _checked(name: str, values: np.ndarray, n: int) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.shape != (n,):
        raise ValueError(f"limit: {name} has shape {array.shape}, expected ({n},)")
    return array


def limit(
    previous_command: np.ndarray,
    desired: np.ndarray,
    measured: np.ndarray,
    dt: float,
    limits: SafetyLimits,
    previous_velocity: np.ndarray | None = None,
) -> tuple[np.ndarray, LimitReport]:
    """Return the safe command (n,) rad for ``desired`` (n,) rad and what was limited.

    ``previous_command`` (n,) rad is the last command sent; ``measured`` (n,) rad the
    measured positions; ``dt`` s the control period (pass the nominal period, not a
    measured one: a late tick must not earn a larger step); ``previous_velocity`` (n,)
    rad/s the last command velocity, used only by the acceleration limit (None: at rest).
    See the module docstring for the stages and the guarantees. Raises ValueError on
    wrong shapes or a ``dt`` that is not finite and positive.
    """
    n = limits.n_joints
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"limit: dt = {dt!r} s; pass the control period, a positive number")
    previous = _checked("previous_command", previous_command, n)
    wanted = _checked("desired", desired, n)
    seen = _checked("measured", measured, n)

    p = limits.project(previous, fallback=seen)
    with np.errstate(invalid="ignore"):  # inf - inf in the report of a non-finite previous
        projected = np.where(np.isfinite(previous), np.abs(previous - p), np.inf)
    non_finite = ~np.isfinite(wanted)
    x0 = np.where(non_finite, p, wanted)

    x1 = _clip(x0, limits.lower, limits.upper)

    x2 = x1
    if limits.max_acceleration is not None:
        v0 = np.zeros(n) if previous_velocity is None else _checked(
            "previous_velocity", previous_velocity, n)
        v0 = np.where(np.isfinite(v0), v0, 0.0)
        dv = limits.max_acceleration * dt
        x2 = _clip(x1, p + (v0 - dv) * dt, p + (v0 + dv) * dt)

    blind = ~np.isfinite(seen)
    m = np.where(blind, p, seen)
    e = limits.max_tracking_error
    # A held joint (non-finite desired, or measurement) stays exactly where it was: the
    # tracking window must not pull it toward a measurement far from the command.
    x3 = np.where(blind | non_finite, p, _clip(x2, m - e, m + e))

    x4 = _clip(x3, limits.lower, limits.upper)
    step = limits.max_velocity * dt
    command = _clip(x4, p - step, p + step)

    with np.errstate(over="ignore"):  # a desired 1e308 was clipped by 1e308: report inf
        report = LimitReport(
            limited=command != wanted,  # NaN != anything: a held non-finite value counts
            non_finite=non_finite,
            blind=blind,
            position=np.abs(x1 - x0) + np.abs(x4 - x3),
            acceleration=np.abs(x2 - x1),
            tracking=np.abs(x3 - x2),
            velocity=np.abs(command - x4),
            projected=projected,
        )
    return command, report


@dataclass
class LimitCounter:
    """Accumulates LimitReports for the log and the end-of-run summary.

    ``ticks``: reports seen. ``counts[kind]`` (n,) int: ticks each joint was limited by
    ``kind`` (``limited``: the net effect; ``non_finite``, ``blind``, ``projected`` and the
    ``LIMIT_KINDS``);
    ``largest[kind]`` (n,) rad: the largest amount seen (LIMIT_KINDS and projected).
    """

    joint_names: tuple[str, ...]
    ticks: int = 0
    counts: dict[str, np.ndarray] = field(default_factory=dict)
    largest: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        amounts = (*LIMIT_KINDS, "projected")
        self.counts = {k: np.zeros(n, dtype=np.int64)
                       for k in ("limited", "non_finite", "blind", *amounts)}
        self.largest = {k: np.zeros(n) for k in amounts}

    def add(self, report: LimitReport) -> None:
        """Count one tick's report."""
        self.ticks += 1
        self.counts["limited"] += report.limited
        self.counts["non_finite"] += report.non_finite
        self.counts["blind"] += report.blind
        for kind in self.largest:
            amount = getattr(report, kind)
            self.counts[kind] += amount > 0
            np.maximum(self.largest[kind], amount, out=self.largest[kind])

    def summary(self) -> str:
        """Return a few lines: per kind, the joints limited, in how many ticks, by how much."""
        lines = [f"limiter: {self.ticks} ticks"]
        for kind, counts in self.counts.items():
            hit = np.flatnonzero(counts)
            if hit.size == 0:
                continue
            parts = []
            for i in hit:
                part = f"{self.joint_names[i]} {counts[i]}"
                if kind in self.largest:
                    part += f" (max {math.degrees(self.largest[kind][i]):.2f} deg)"
                parts.append(part)
            lines.append(f"  {kind}: " + ", ".join(parts))
        if len(lines) == 1:
            lines.append("  nothing limited")
        return "\n".join(lines)


class Limiter:
    """``limit`` with its state: the last command, its velocity and a counter.

    ``start`` (n,) rad is the first previous command (usually the measured pose at
    start-up; it is projected into the limits). ``dt`` s is the control period.
    """

    def __init__(self, limits: SafetyLimits, start: np.ndarray, dt: float) -> None:
        self.limits = limits
        self.dt = dt
        self.command = limits.project(_checked("start", start, limits.n_joints))
        self.velocity = np.zeros(limits.n_joints)
        self.counter = LimitCounter(limits.joint_names)

    def __call__(self, desired: np.ndarray, measured: np.ndarray) -> tuple[np.ndarray, LimitReport]:
        """Return the limited command (n,) rad for ``desired`` and the tick's report."""
        command, report = limit(self.command, desired, measured, self.dt, self.limits,
                                self.velocity)
        self.velocity = (command - self.command) / self.dt
        self.command = command
        self.counter.add(report)
        return command, report


def check_start_pose(measured: np.ndarray, limits: SafetyLimits) -> None:
    """Raise StartPoseError unless every joint of ``measured`` (n,) rad is within limits.

    A joint may be up to ``limits.start_tolerance`` outside the soft limits (the first
    command then moves it onto the limit at once, a step of at most the tolerance). The
    message names every offending joint, its angle and range in degrees, and the fix.
    """
    measured = _checked("measured", measured, limits.n_joints)
    tol = limits.start_tolerance
    problems = []
    for i, joint in enumerate(limits.joint_names):
        q, lo, hi = measured[i], limits.lower[i], limits.upper[i]
        if math.isfinite(q) and lo - tol <= q <= hi + tol:
            continue
        where = "not a finite reading" if not math.isfinite(q) else (
            f"at {math.degrees(q):.1f} deg, {math.degrees(max(lo - q, q - hi)):.1f} deg outside")
        problems.append(
            f"joint {joint!r} is {where} its limits [{math.degrees(lo):.1f}, "
            f"{math.degrees(hi):.1f}] deg (tolerance {math.degrees(tol):.1f} deg)"
        )
    if problems:
        raise StartPoseError(
            "refusing to enable: " + "; ".join(problems)
            + "; with torque off, move the joint(s) by hand into range (or check the servo "
            "calibration in hil/firmware_configs/) and start again"
        )


class StuckMonitor:
    """Raise StuckJointError for a joint that does not follow its command.

    ``update(command, measured)`` once a tick, after the command was sent: a joint whose
    measured position (n,) rad stays more than ``limits.stuck_error`` from the command it
    was sent (n,) rad for ``limits.stuck_time_s`` (in ticks of ``dt`` s) is stuck or
    blocked, or its servo has stopped obeying (a tripped Bus Watchdog holds it where it
    is). The limiter alone would only keep counting tracking ticks. Non-finite
    measurements count as far, except on the joints ``held`` (n,) bool: those whose fault
    the backend has reported already (their servo off and not read).
    """

    def __init__(self, limits: SafetyLimits, dt: float) -> None:
        self.limits = limits
        self.dt = dt
        self.ticks_needed = max(1, math.ceil(limits.stuck_time_s / dt - 1e-9))
        self.far_ticks = np.zeros(limits.n_joints, dtype=np.int64)

    def update(self, command: np.ndarray, measured: np.ndarray,
               held: np.ndarray | None = None) -> None:
        """Count this tick; StuckJointError naming the joints past the time."""
        with np.errstate(invalid="ignore"):
            far = ~(np.abs(np.asarray(command) - np.asarray(measured))
                    <= self.limits.stuck_error)
        if held is not None:
            far &= ~held
        self.far_ticks = np.where(far, self.far_ticks + 1, 0)
        stuck = np.flatnonzero(self.far_ticks >= self.ticks_needed)
        if stuck.size:
            joints = ", ".join(
                f"{self.limits.joint_names[i]} (commanded {math.degrees(command[i]):.1f} deg, "
                f"at {math.degrees(measured[i]):.1f} deg)" for i in stuck)
            raise StuckJointError(
                f"joint(s) not following their command by more than "
                f"{math.degrees(self.limits.stuck_error):.0f} deg for "
                f"{self.limits.stuck_time_s:g} s: {joints}; check for an obstacle or a "
                "blocked joint, the servo's power, and its Bus Watchdog (a host stall "
                "over its time stops the servo)")


class Ramp:
    """Move a limiter's command in a straight line to ``target`` at ``ramp_speed``.

    All joints start and arrive together; no joint exceeds ``limits.ramp_speed`` (nor its
    velocity limit). Every step goes through the limiter, so the tracking bound can slow
    the ramp down when the rig lags. ``target`` (n,) rad must be inside the soft limits.
    """

    def __init__(self, limiter: Limiter, target: np.ndarray) -> None:
        limits = limiter.limits
        target = limits.require_inside(target, "ramp target")
        self.limiter = limiter
        self.start = limiter.command.copy()
        self.target = target
        speed = np.minimum(limits.ramp_speed, limits.max_velocity)
        self.n_steps = max(1, math.ceil(float(np.max(np.abs(target - self.start) / speed))
                                        / limiter.dt))
        self.k = 0

    @property
    def done(self) -> bool:
        """Return whether the command has reached the target."""
        return self.k >= self.n_steps and bool(np.allclose(self.limiter.command, self.target,
                                                           rtol=0, atol=1e-9))

    def step(self, measured: np.ndarray) -> tuple[np.ndarray, LimitReport]:
        """Return the next limited command (n,) rad given the ``measured`` pose (n,) rad."""
        self.k += 1
        fraction = min(self.k / self.n_steps, 1.0)
        return self.limiter(self.start + (self.target - self.start) * fraction, measured)
