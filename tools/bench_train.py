"""Benchmark: end-to-end PPO training throughput, batched twin against SB3's DummyVecEnv.

    python tools/bench_train.py [--description rig] [--steps 200000]

Trains the same PPO (the shipped training config) for ``--steps`` steps twice in one run:
over ``DodgeVecEnv`` (one ``mujoco.batch`` for all simulations) and over SB3's
``DummyVecEnv`` of single ``DodgeEnv``s, and prints steps/s of each (stepping plus updates)
and their ratio. Figures and the machine are recorded in docs/training.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from typing import Any

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

from sim.env import DodgeEnv
from sim.train import TrainConfig, thread_phases
from sim.vec_env import DodgeVecEnv


def rate(env: Any, config: TrainConfig, steps: int) -> float:
    env = VecNormalize(VecMonitor(env), gamma=config.gamma)
    model = PPO("MlpPolicy", env, n_steps=config.n_steps, batch_size=config.batch_size,
                n_epochs=config.n_epochs, learning_rate=config.learning_rate,
                policy_kwargs={"net_arch": list(config.net_arch)}, device="cpu", seed=0)
    model.learn(config.n_steps * config.n_envs, callback=thread_phases(config))  # warm-up
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False, callback=thread_phases(config))
    return steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--description", default="rig")
    parser.add_argument("--steps", type=int, default=200_000)
    args = parser.parse_args()
    config = TrainConfig.load(args.description)
    torch.set_num_threads(config.torch_threads)
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python "
          f"{platform.python_version()}; {config.n_envs} envs, minibatch {config.batch_size}")
    fast = rate(DodgeVecEnv(config.n_envs, args.description, nthread=config.nthread),
                config, args.steps)
    print(f"batched DodgeVecEnv: {fast:>9,.0f} steps/s")
    slow = rate(DummyVecEnv([lambda: DodgeEnv(args.description)] * config.n_envs), config,
                max(args.steps // 4, config.n_steps * config.n_envs))
    print(f"DummyVecEnv of DodgeEnv: {slow:>9,.0f} steps/s")
    print(f"ratio: {fast / slow:.1f}x")


if __name__ == "__main__":
    main()
