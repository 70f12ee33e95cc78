"""Benchmark: dodge-env control steps per second against the physics alone, in one run.

    python tools/bench_env.py [--description rig] [--envs 64] [--threads 2] [--seconds 5]
                              [--repeats 3] [--json OUT.json]

Random actions; episodes reset as they end. Measures, interleaved and repeated, the
batch's bare physics (no task code: the ceiling), the batched vector env over the same
number of simulations, and SB3's stock ``DummyVecEnv`` of as many gymnasium envs (at most
16: it is slow), and prints the medians with the load average before and after (the
machine is shared: a loaded run misleads). ``--json`` writes ``physics_steps_per_s``,
``env_steps_per_s``, ``env_over_physics``, ``sb3_dummy_steps_per_s``,
``task_cpu_us_per_step`` (the env's CPU time outside MuJoCo's step, per simulation step)
and the runs. Figures and the machine are recorded in docs/training.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

from sim.env import DodgeEnv
from sim.vec_env import DodgeVecEnv

SB3_ENVS = 16


def timed(step: object, n: int, seconds: float) -> float:
    """Call ``step()`` (which advances ``n`` simulations) for ``seconds``; return steps/s."""
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step()  # type: ignore[operator]
        steps += n
    return steps / (time.perf_counter() - t0)


def task_cpu_us(env: DodgeVecEnv, rng: np.random.Generator, steps: int) -> float:
    """Return the process CPU time (µs) per simulation step that ``env`` spends outside
    MuJoCo's step: the task's own cost, which a loaded machine inflates far less than it
    does wall time. (With one MuJoCo thread: a second one's wait after each step would be
    counted too.)"""
    env.reset()
    batch, physics = env.task.batch, [0.0]
    step = batch.step

    def timed_step(*args: object, **kwargs: object) -> None:
        t = time.process_time()
        step(*args, **kwargs)
        physics[0] += time.process_time() - t

    batch.step = timed_step
    try:
        t0 = time.process_time()
        for _ in range(steps):
            env.step(rng.uniform(-1, 1, (env.num_envs, 7)))
        total = time.process_time() - t0
    finally:
        batch.step = step
    return 1e6 * (total - physics[0]) / (steps * env.num_envs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--description", default="rig")
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    n = args.envs
    rng = np.random.default_rng(0)
    env = DodgeVecEnv(n, args.description, nthread=args.threads)
    env.reset()
    batch, substeps = env.task.batch, env.twin.desc.n_substeps
    k = min(n, SB3_ENVS)
    dummy = DummyVecEnv([lambda: DodgeEnv(args.description)] * k)
    dummy.reset()
    runs: dict[str, list[float]] = {"physics": [], "env": [], "sb3_dummy": []}
    load_before = os.getloadavg()[0]
    for _ in range(args.repeats):
        runs["physics"].append(timed(lambda: batch.step(nstep=substeps), n, args.seconds))
        runs["env"].append(timed(lambda: env.step(rng.uniform(-1, 1, (n, 7))), n,
                                 args.seconds))
        runs["sb3_dummy"].append(timed(lambda: dummy.step(rng.uniform(-1, 1, (k, 7))), k,
                                       args.seconds / 2))
    # As many steps again as one of the env's timed runs took.
    task_us = task_cpu_us(DodgeVecEnv(n, args.description, nthread=1), rng,
                          max(1, round(args.seconds * runs["env"][-1] / n)))
    load_after = os.getloadavg()[0]
    med = {name: statistics.median(v) for name, v in runs.items()}
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python "
          f"{platform.python_version()}; {args.description}, {n} envs, {args.threads} "
          f"threads, {args.repeats} interleaved runs of {args.seconds:g} s; load average "
          f"{load_before:.2f} before, {load_after:.2f} after")
    for name, label in [("physics", "physics alone"), ("env", "batched DodgeVecEnv"),
                        ("sb3_dummy", f"SB3 DummyVecEnv of {k} DodgeEnv")]:
        spread = ", ".join(f"{v:,.0f}" for v in runs[name])
        print(f"{label:>28}: {med[name]:>9,.0f} steps/s (runs {spread})")
    print(f"{'env / physics':>28}: {med['env'] / med['physics']:.0%}")
    print(f"{'task CPU outside the physics':>28}: {task_us:.1f} µs per simulation step "
          "(one MuJoCo thread)")
    if args.json:
        args.json.write_text(json.dumps({
            "physics_steps_per_s": med["physics"], "env_steps_per_s": med["env"],
            "env_over_physics": med["env"] / med["physics"],
            "sb3_dummy_steps_per_s": med["sb3_dummy"], "task_cpu_us_per_step": task_us,
            "envs": n, "threads": args.threads,
            "runs": runs, "load_average": [load_before, load_after],
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs"}, indent=2) + "\n")


if __name__ == "__main__":
    main()
