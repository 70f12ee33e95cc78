"""Judge a policy by numbers: run throws through the twin and measure every one.

Per throw: the outcome (dodged, hit with the part hit, fell, timeout), the time to the
closest approach, the clearance (closest gap between the sphere and any part, m; negative
for a hit), the effort (total joint travel, rad), the peak joint speed as a fraction of
its limit and how long any joint moved faster than its limit (s), the RMS jerk (rad/s³),
the time to return to the neutral pose after a dodge, the peak excursion of any joint from
the still pose (rad), how long the balance guard held the body (``sim.balance_guard``), and
how the throw meets a body that holds still
(``sim.throw_families.still_paths``: the flight time to the first touch or the closest
approach, the least gap, the part it would hit first). The summary: dodge rate over the
throws that would hit a still body, with a 95% Wilson interval, hits by part, a
vulnerability-weighted hit score, balance failures and the throws the balance guard held
the body in, mean effort, peak speed and the share
of ticks over the speed limit, the share of dodges back at neutral within 1 s of the
pass; for throws that miss the still body (near misses), the share that moved a joint
more than 3° (needless motion); the dodge rate per target part, the upper body, side and
flight-time bin; and the motion variety (the paper's fifth criterion: spread of joint
trajectories over near-identical throws).

Evaluation episodes launch the sphere 0.1 s after the start; after a dodge they run on for
``RETURN_WINDOW_S`` (1 s; the task's ``settle_s`` if longer), in which the return to
neutral is measured (a fall in that time is a fall, not a dodge).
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
from sim.perturbation import Perturbation
from sim.policy import Policy
from sim.throw_families import (
    FLIGHT_TIME_LABELS,
    UPPER_BODY,
    flight_time_bin,
    side_of,
    still_paths,
    twin_body,
)
from sim.throws import SIDES, Scenario, Throw, ThrowSampler
from sim.twin import Twin

EVAL_LAUNCH_DELAY_S = 0.1
NEUTRAL_TOLERANCE_RAD = math.radians(3.0)
"""A joint within this of its still pose counts as back at neutral; a near miss that moves
any joint further has caused needless motion."""
RETURN_WINDOW_S = 1.0
"""A dodge should be back at neutral this long after the pass (issue 14's target)."""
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
    peak_excursion_rad: float = 0.0
    """The largest distance of any joint from its still pose during the episode."""
    duration_s: float = 0.0
    """The episode's length after its start."""
    flight_time_s: float | None = None
    """When the sphere would touch the still body (or pass closest to it), after launch."""
    still_gap_m: float | None = None
    """The least gap between the sphere and the still body (negative: it would be hit)."""
    guarded_s: float = 0.0
    """How long the balance guard held the body during the episode (``sim.balance_guard``)."""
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


def _return_window(config: DodgeConfig) -> DodgeConfig:
    """Return ``config`` running ``RETURN_WINDOW_S`` after a pass (the time limit with it)."""
    ep = config.episode
    extra = max(0.0, RETURN_WINDOW_S - ep.settle_s)
    episode = dataclasses.replace(ep, settle_s=ep.settle_s + extra,
                                  time_limit_s=ep.time_limit_s + extra)
    return dataclasses.replace(config, episode=episode)


FrameHook = Callable[[DodgeTask, int, str], None]
"""Called with (task, simulation, moment): 'launch' before the launching step, 'closest'
when the sphere comes closer than before, 'step' after every step (for contact sheets)."""


def run_throws(twin: Twin, config: DodgeConfig, policy: Policy, throws: list[Throw],
               nthread: int = 2, on_frame: FrameHook | None = None,
               progress: Callable[[int], None] | None = None,
               perturbation: Perturbation | None = None) -> list[ThrowResult]:
    """Run each throw once under ``policy``; return the measured results in order.

    ``perturbation`` changes the twin's servos and body and what the policy sees
    (``sim.perturbation``); its random parts (tracker noise, dropouts, tick jitter) are
    drawn per throw from the throw's index, so the same throws meet the same noise.
    """
    config = _return_window(eval_config(config))
    paths = still_paths(np.array([t.position for t in throws]),
                        np.array([t.velocity for t in throws]),
                        np.array([t.radius for t in throws]),
                        twin_body(twin, config.episode.pass_clearance_m))
    results: list[ThrowResult] = []
    for start in range(0, len(throws), MAX_BATCH):
        chunk = throws[start:start + MAX_BATCH]
        results += _run_chunk(twin, config, policy, chunk, start, nthread, on_frame,
                              perturbation)
        if progress is not None:
            progress(len(chunk))
    names = twin.shapes.names
    for r, throw, part, nearest, time_s, gap in zip(
            results, throws, paths.part, paths.nearest, paths.time_s, paths.min_gap_m,
            strict=True):
        r.flight_time_s = round(float(time_s), 4)
        r.still_gap_m = round(float(gap), 4) if np.isfinite(gap) else None
        if not r.target:  # a throw from a file: named by the part it would hit first
            r.target = names[part] if part >= 0 else names[nearest] if nearest >= 0 else ""
        if not r.side:
            r.side = side_of(np.array([throw.position]))[0]
    return results


def _run_chunk(twin: Twin, config: DodgeConfig, policy: Policy, throws: list[Throw],
               offset: int, nthread: int, on_frame: FrameHook | None,
               perturbation: Perturbation | None = None) -> list[ThrowResult]:
    n = len(throws)
    task = DodgeTask(twin, config, n, nthread=min(nthread, n), variation=perturbation)
    task.seed(list(range(offset, offset + n)))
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
    guarded = np.zeros(n, dtype=int)  # steps the balance guard held each body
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
        guarded += running & task.guarded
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
        if on_frame is not None:
            for i in np.nonzero(running)[0]:
                on_frame(task, int(i), "step")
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
                     int(passed_step[i]), int(guarded[i]), dt) for i in range(n)]


def _measure(twin: Twin, task: DodgeTask, throw: Throw, index: int, traj: np.ndarray,
             speed: np.ndarray, outcome: str, hit_part: int, clearance: float,
             closest_s: float, passed_step: int, guarded_steps: int, dt: float
             ) -> ThrowResult:
    """Measure one episode from its joint positions ``traj`` (steps + 1, n_joints) rad and
    joint speeds ``speed`` (steps + 1, n_joints) as fractions of their limits, both sampled
    at the start and after every control step of ``dt`` s, and the ``guarded_steps`` the
    balance guard held the body."""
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
        peak_excursion_rad=round(float(np.abs(traj - twin.still_q).max()), 5),
        duration_s=round((len(traj) - 1) * dt, 4), guarded_s=round(guarded_steps * dt, 4),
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
    threats, near = _split_near_misses(results)
    dodged = sum(r.outcome == OUTCOMES[DODGED] for r in threats)
    hits = [r for r in results if r.outcome == OUTCOMES[HIT]]
    weight = dict(zip(twin.shapes.names, twin.shapes.hit_weights.tolist(), strict=True))
    returns = [r.return_time_s for r in results if r.return_time_s is not None]
    dodges = [r for r in results if r.outcome == OUTCOMES[DODGED]]
    lo, hi = wilson_interval(dodged, len(threats))
    ticks = sum(r.duration_s for r in results)
    real_dodges = [r for r in threats if r.outcome == OUTCOMES[DODGED]]
    summary: dict[str, Any] = {
        "throws": n,
        "dodge_rate": dodged / len(threats) if threats else None,
        "dodge_rate_ci95": [round(lo, 4), round(hi, 4)],
        "hits_by_part": dict(Counter(r.hit_part for r in hits)),
        "hit_score": round(sum(weight[r.hit_part] for r in hits) / n, 4) if n else 0.0,
        "balance_failures": sum(r.outcome == OUTCOMES[FELL] for r in results),
        "guarded_throws": sum(r.guarded_s > 0 for r in results),
        "timeouts": sum(r.outcome == "timeout" for r in results),
        "mean_effort_rad": round(float(np.mean([r.effort_rad for r in results])), 4),
        "mean_peak_speed_fraction": round(float(np.mean([r.peak_speed_fraction
                                                         for r in results])), 4),
        "max_peak_speed_fraction": round(max(r.peak_speed_fraction for r in results), 4),
        "over_speed_limit": sum(r.peak_speed_fraction > 1.0 for r in results),
        "mean_over_speed_s": round(float(np.mean([r.over_speed_s for r in results])), 4),
        "over_speed_tick_fraction": (round(sum(r.over_speed_s for r in results) / ticks, 4)
                                     if ticks else 0.0),
        "mean_jerk_rms_rad_s3": round(float(np.mean([r.jerk_rms_rad_s3 for r in results])), 2),
        "median_clearance_dodged_m": (round(float(np.median([r.clearance_m for r in dodges])), 4)
                                      if dodges else None),
        "returned_to_neutral": len(returns),
        "mean_return_time_s": round(float(np.mean(returns)), 3) if returns else None,
        "dodges_back_in_1s": (round(sum(r.return_time_s is not None
                                        and r.return_time_s <= RETURN_WINDOW_S
                                        for r in real_dodges) / len(real_dodges), 4)
                              if real_dodges else None),
        "still_body_hits": len(threats),
        "near_misses": len(near),
    }
    if near:
        moved = sum(_moved(r) for r in near)
        lo, hi = wilson_interval(moved, len(near))
        summary |= {"needless_motion_rate": round(moved / len(near), 4),
                    "needless_motion_ci95": [round(lo, 4), round(hi, 4)],
                    "near_misses_hit": sum(r.outcome == OUTCOMES[HIT] for r in near)}
    summary["groups"] = groups(results)
    return summary


def _split_near_misses(results: list[ThrowResult]) -> tuple[list[ThrowResult],
                                                           list[ThrowResult]]:
    """Return (throws that would hit the still body, those that would miss it)."""
    miss = [r.still_gap_m is not None and r.still_gap_m > 0 for r in results]
    return ([r for r, m in zip(results, miss, strict=True) if not m],
            [r for r, m in zip(results, miss, strict=True) if m])


def _moved(r: ThrowResult) -> bool:
    """Return whether a throw's episode moved a joint beyond the neutral tolerance."""
    return r.peak_excursion_rad > NEUTRAL_TOLERANCE_RAD


GROUP_KINDS = ("upper body", "part", "side", "flight time")

METRIC_LABELS = {
    "throws": "throws",
    "dodge_rate": "dodge rate",
    "dodge_rate_ci95": "dodge rate, 95% interval",
    "hits_by_part": "hits by part",
    "hit_score": "hit score (vulnerability-weighted, 0-1)",
    "balance_failures": "falls",
    "guarded_throws": "throws the balance guard held the body in",
    "timeouts": "timeouts (sphere never past)",
    "mean_effort_rad": "effort: joint travel per throw (rad)",
    "mean_peak_speed_fraction": "peak joint speed / limit, mean",
    "max_peak_speed_fraction": "peak joint speed / limit, max",
    "over_speed_limit": "throws with a joint over its speed limit",
    "mean_over_speed_s": "time over a speed limit per throw (s)",
    "over_speed_tick_fraction": "share of ticks with a joint over its speed limit",
    "mean_jerk_rms_rad_s3": "RMS jerk (rad/s³)",
    "median_clearance_dodged_m": "median clearance of the dodges (m)",
    "returned_to_neutral": "throws back at neutral after the pass",
    "mean_return_time_s": "time back to neutral after the pass (s)",
    "dodges_back_in_1s": "dodges back at neutral within 1 s",
    "still_body_hits": "throws that would hit a still body",
    "near_misses": "near misses (would miss a still body)",
    "needless_motion_rate": "near misses with needless motion (a joint > 3°)",
    "needless_motion_ci95": "needless motion, 95% interval",
    "near_misses_hit": "near misses hit",
}
"""Human names of the summary's keys, for tables and reports."""


def groups(results: list[ThrowResult]) -> dict[str, dict[str, dict[str, Any]]]:
    """Return per kind of group (``GROUP_KINDS``) and group label: the throws, and the
    dodges with their rate and 95% interval over the throws that would hit the still body;
    for those that would miss it (near misses, labelled by the part they pass closest
    to), how many moved a joint by more than 3° (needless motion) and the rate."""
    threats, near = _split_near_misses(results)
    key: dict[str, Callable[[ThrowResult], str | None]] = {
        "upper body": lambda r: "upper body" if r.target in UPPER_BODY else None,
        "part": lambda r: r.target or "?",
        "side": lambda r: r.side or "?",
        "flight time": lambda r: (flight_time_bin(r.flight_time_s)
                                  if r.flight_time_s is not None else "?"),
    }
    order = {"side": list(SIDES), "flight time": list(FLIGHT_TIME_LABELS)}
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for kind, label_of in key.items():
        table: dict[str, dict[str, Any]] = {}
        for subset, near_misses in ((threats, False), (near, True)):
            members: dict[str, list[ThrowResult]] = {}
            for r in subset:
                label = label_of(r)
                if label is not None:
                    members.setdefault(label, []).append(r)
            for label, rs in members.items():
                name = f"{label} (near miss)" if near_misses and threats else label
                table[name] = _group(rs, near_misses)
        rank = order.get(kind, [])
        out[kind] = dict(sorted(table.items(), key=lambda kv: (
            rank.index(kv[0].split(" (")[0]) if kv[0].split(" (")[0] in rank else len(rank),
            kv[0])))
    return out


def _group(rs: list[ThrowResult], near_misses: bool) -> dict[str, Any]:
    if near_misses:
        moved = sum(_moved(r) for r in rs)
        lo, hi = wilson_interval(moved, len(rs))
        return {"throws": len(rs), "moved": moved, "needless_motion_rate": moved / len(rs),
                "ci95": [round(lo, 4), round(hi, 4)]}
    dodged = sum(r.outcome == OUTCOMES[DODGED] for r in rs)
    lo, hi = wilson_interval(dodged, len(rs))
    return {"throws": len(rs), "dodged": dodged, "dodge_rate": dodged / len(rs),
            "ci95": [round(lo, 4), round(hi, 4)]}


def motion_variety(twin: Twin, config: DodgeConfig, policy: Policy, throws: list[Throw],
                   copies: int, rng: np.random.Generator, nthread: int = 2,
                   perturbation: Perturbation | None = None) -> dict[str, Any]:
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
        results = run_throws(twin, config, policy, perturbed, nthread,
                             perturbation=perturbation)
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
