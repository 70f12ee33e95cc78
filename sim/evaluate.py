"""Judge a policy by numbers: run throws through the twin and measure every one.

Per throw: the outcome (dodged, hit with the part hit, fell, timeout), the time to the
closest approach, the clearance (closest gap between the sphere and any part, m; negative
for a hit), the effort (total joint travel, rad), the peak joint speed as a fraction of
its limit and how long any joint moved faster than its limit (s), the RMS jerk (rad/s³)
and the time to return to the neutral pose after a dodge. The summary: dodge rate with a
95% Wilson interval, hits by part, a vulnerability-weighted hit score, balance failures,
mean effort, peak speed and time over the speed limit, and the motion variety
(the paper's fifth criterion: spread of joint trajectories over near-identical throws).

Evaluation episodes launch the sphere 0.1 s after the start; after a dodge they run on for
the task's ``settle_s`` (as in training), in which the return to neutral is measured.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.config import DodgeConfig
from sim.dodge import DODGED, FELL, HIT, OUTCOMES, DodgeTask
from sim.policy import Policy
from sim.throws import Scenario, Throw, ThrowSampler
from sim.twin import Twin

EVAL_LAUNCH_DELAY_S = 0.1
NEUTRAL_TOLERANCE_RAD = math.radians(3.0)
"""A joint within this of its still pose counts as back at neutral."""
MAX_BATCH = 64


@dataclass
class ThrowResult:
    """The measured episode of one throw (units in the field names; SI otherwise)."""

    index: int
    target: str
    side: str
    outcome: str
    hit_part: str
    time_to_closest_s: float
    clearance_m: float
    effort_rad: float
    peak_speed_fraction: float
    over_speed_s: float
    jerk_rms_rad_s3: float
    return_time_s: float | None
    scenario: int | None = None
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    """Joint positions (steps, n_joints) rad from the start of the episode."""

    def record(self) -> dict[str, Any]:
        """Return the JSON record (without the trajectory)."""
        out = dataclasses.asdict(self)
        del out["trajectory"]
        return out


def eval_config(config: DodgeConfig) -> DodgeConfig:
    """Return ``config`` with the evaluation's fixed launch delay."""
    episode = dataclasses.replace(config.episode, launch_delay_s=(EVAL_LAUNCH_DELAY_S,) * 2)
    return dataclasses.replace(config, episode=episode)


FrameHook = Callable[[DodgeTask, int, str], None]
"""Called with (task, simulation, moment) at 'launch' and 'closest' (for contact sheets)."""


def run_throws(twin: Twin, config: DodgeConfig, policy: Policy, throws: list[Throw],
               nthread: int = 2, on_frame: FrameHook | None = None,
               progress: Callable[[int], None] | None = None) -> list[ThrowResult]:
    """Run each throw once under ``policy``; return the measured results in order."""
    config = eval_config(config)
    results: list[ThrowResult] = []
    for start in range(0, len(throws), MAX_BATCH):
        chunk = throws[start:start + MAX_BATCH]
        results += _run_chunk(twin, config, policy, chunk, start, nthread, on_frame)
        if progress is not None:
            progress(len(chunk))
    return results


def _run_chunk(twin: Twin, config: DodgeConfig, policy: Policy, throws: list[Throw],
               offset: int, nthread: int, on_frame: FrameHook | None) -> list[ThrowResult]:
    n = len(throws)
    task = DodgeTask(twin, config, n, nthread=min(nthread, n))
    obs = task.reset(np.arange(n), list(throws))
    dt = task.dt
    q = [task.qpos[:, twin.joint_qpos].copy()]
    speed = [np.zeros((n, twin.n_joints))]  # |joint velocity| / its limit; at rest at reset
    closest_gap = np.full(n, np.inf)
    closest_step = np.zeros(n, dtype=int)
    passed_step = np.full(n, -1)
    done_step = np.full(n, -1)
    outcome = np.zeros(n, dtype=int)
    hit_part = np.full(n, -1)
    clearance = np.full(n, np.inf)
    running = np.ones(n, dtype=bool)
    step = 0
    while running.any():
        launching = running & (task.step_count == task.launch_step)
        if on_frame is not None:
            for i in np.nonzero(launching)[0]:
                on_frame(task, int(i), "launch")
        action = policy(obs)
        result = task.step(np.where(running[:, None], action, 0.0))
        step += 1
        obs = result.obs
        q.append(task.qpos[:, twin.joint_qpos].copy())
        speed.append(np.abs(task.qvel[:, twin.joint_dof]) / twin.desc.max_speed)
        gap = np.where(task.launched & (passed_step < 0), task.last_gap, np.inf)
        closer = running & (gap < closest_gap)
        closest_gap[closer], closest_step[closer] = gap[closer], step
        if on_frame is not None:
            for i in np.nonzero(closer)[0]:
                on_frame(task, int(i), "closest")
        passed_step = np.where(running & (passed_step < 0) & (result.terms["dodge"] > 0),
                               step, passed_step)
        finished = running & (result.terminated | result.truncated)
        outcome[finished] = result.outcome[finished]
        hit_part[finished] = result.hit_part[finished]
        clearance[finished] = result.clearance[finished]
        done_step[finished] = step
        running &= ~finished
    trajectory = np.stack(q, axis=1)  # (n, steps + 1, n_joints)
    speeds = np.stack(speed, axis=1)
    return [_measure(twin, task, throws[i], offset + i, trajectory[i, :done_step[i] + 1],
                     speeds[i, :done_step[i] + 1], OUTCOMES[outcome[i]], int(hit_part[i]),
                     float(clearance[i]), (closest_step[i] - task.launch_step[i]) * dt,
                     int(passed_step[i]), dt) for i in range(n)]


def _measure(twin: Twin, task: DodgeTask, throw: Throw, index: int, traj: np.ndarray,
             speed: np.ndarray, outcome: str, hit_part: int, clearance: float,
             closest_s: float, passed_step: int, dt: float) -> ThrowResult:
    """Measure one episode from its joint positions ``traj`` (steps + 1, n_joints) rad and
    joint speeds ``speed`` (steps + 1, n_joints) as fractions of their limits, both sampled
    at the start and after every control step of ``dt`` s."""
    effort = float(np.abs(np.diff(traj, axis=0)).sum())
    jerk = np.diff(traj, n=3, axis=0) / dt**3 if len(traj) > 3 else np.zeros((1, traj.shape[1]))
    back: float | None = None
    if passed_step >= 0:
        away = np.abs(traj[passed_step:] - twin.still_q).max(axis=1) > NEUTRAL_TOLERANCE_RAD
        settled = np.nonzero(~away)[0]
        if len(settled):
            back = round(float(settled[0] * dt), 4)
    return ThrowResult(
        index=index, target=throw.target, side=throw.side, outcome=outcome,
        hit_part=twin.shapes.names[hit_part] if hit_part >= 0 else "",
        time_to_closest_s=round(closest_s, 4), clearance_m=round(clearance, 5),
        effort_rad=round(effort, 5), peak_speed_fraction=round(float(speed.max()), 4),
        over_speed_s=round(float((speed > 1.0).any(axis=1).sum() * dt), 4),
        jerk_rms_rad_s3=round(float(np.sqrt(np.mean(jerk**2))), 3), return_time_s=back,
        trajectory=traj,
    )


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Return the 95% Wilson score interval of a proportion."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(results: list[ThrowResult], twin: Twin) -> dict[str, Any]:
    """Return the summary of a set of results (see the module docstring)."""
    n = len(results)
    dodged = sum(r.outcome == OUTCOMES[DODGED] for r in results)
    hits = [r for r in results if r.outcome == OUTCOMES[HIT]]
    max_rank = int(twin.shapes.vulnerability.max())
    weight = {name: (max_rank + 1 - int(rank)) / max_rank
              for name, rank in zip(twin.shapes.names, twin.shapes.vulnerability, strict=True)}
    returns = [r.return_time_s for r in results if r.return_time_s is not None]
    dodges = [r for r in results if r.outcome == OUTCOMES[DODGED]]
    lo, hi = wilson_interval(dodged, n)
    return {
        "throws": n,
        "dodge_rate": dodged / n if n else 0.0,
        "dodge_rate_ci95": [round(lo, 4), round(hi, 4)],
        "hits_by_part": dict(Counter(r.hit_part for r in hits)),
        "hit_score": round(sum(weight[r.hit_part] for r in hits) / n, 4) if n else 0.0,
        "balance_failures": sum(r.outcome == OUTCOMES[FELL] for r in results),
        "timeouts": sum(r.outcome == "timeout" for r in results),
        "mean_effort_rad": round(float(np.mean([r.effort_rad for r in results])), 4),
        "mean_peak_speed_fraction": round(float(np.mean([r.peak_speed_fraction
                                                         for r in results])), 4),
        "over_speed_limit": sum(r.peak_speed_fraction > 1.0 for r in results),
        "mean_over_speed_s": round(float(np.mean([r.over_speed_s for r in results])), 4),
        "mean_jerk_rms_rad_s3": round(float(np.mean([r.jerk_rms_rad_s3 for r in results])), 2),
        "median_clearance_dodged_m": (round(float(np.median([r.clearance_m for r in dodges])), 4)
                                      if dodges else None),
        "returned_to_neutral": len(returns),
        "mean_return_time_s": round(float(np.mean(returns)), 3) if returns else None,
    }


def motion_variety(twin: Twin, config: DodgeConfig, policy: Policy, throws: list[Throw],
                   copies: int, rng: np.random.Generator, nthread: int = 2) -> dict[str, Any]:
    """Measure how different the motions are for near-identical throws.

    Each throw is repeated ``copies`` times with its start moved by ~2 cm and its velocity
    scaled by ~2% (standard deviations); the variety is the mean pairwise RMS difference
    (rad) of the joint trajectories over the first second after launch, averaged over
    the throws. Zero means identical copies.
    """
    spreads = []
    horizon = round((EVAL_LAUNCH_DELAY_S + 1.0) / twin.desc.control_period)
    for throw in throws:
        perturbed = [dataclasses.replace(
            throw, position=tuple(np.asarray(throw.position) + rng.normal(0, 0.02, 3)),
            velocity=tuple(np.asarray(throw.velocity) * (1 + rng.normal(0, 0.02))))
            for _ in range(copies)]
        results = run_throws(twin, config, policy, perturbed, nthread)
        trajs = np.stack([_pad(r.trajectory, horizon) for r in results])
        diffs = [np.sqrt(np.mean((trajs[a] - trajs[b]) ** 2))
                 for a in range(copies) for b in range(a + 1, copies)]
        spreads.append(float(np.mean(diffs)))
    return {"throws": len(throws), "copies": copies,
            "mean_pairwise_rms_rad": round(float(np.mean(spreads)), 5),
            "per_throw_rad": [round(s, 5) for s in spreads]}


def _pad(traj: np.ndarray, steps: int) -> np.ndarray:
    """Return ``traj`` cut or padded (holding its last pose) to ``steps`` rows."""
    if len(traj) >= steps:
        return traj[:steps]
    return np.concatenate([traj, np.repeat(traj[-1:], steps - len(traj), axis=0)])


def scenario_throws(scenarios: tuple[Scenario, ...], sampler: ThrowSampler) -> list[Throw]:
    """Return the named throw of each scenario."""
    return [sampler.named(s.part, s.side) for s in scenarios]
