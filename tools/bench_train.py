"""Benchmark: end-to-end PPO training throughput, batched twin against SB3's DummyVecEnv.

    python tools/bench_train.py [--description rig] [--steps 200000] [--repeats 3]
                                [--json OUT.json]
    python tools/bench_train.py --threads [--steps 50000] [--json OUT.json]
    python tools/bench_train.py --rsl-rl [--steps 200000] [--repeats 3] [--json OUT.json]

Trains the same PPO (the shipped training config, with its randomisation) for ``--steps``
steps over ``DodgeVecEnv`` (one ``mujoco.batch`` for all simulations) and a quarter as
many over SB3's ``DummyVecEnv`` of 14 single ``DodgeEnv``s (the paper's 14 scenes),
interleaved and repeated, and prints the medians of each (stepping plus updates), their
ratio and the load average before and after; for the batched runs the time in rollouts
(stepping and the policy's inference) and in updates: the updates alone bound the rate a
faster twin could reach; and what one minibatch of the updates costs in the network alone
(forward pass, and forward, backward and Adam step), against SB3's whole update per
minibatch. ``--json`` writes ``ppo_steps_per_s``, ``sb3_dummy_steps_per_s``,
``ppo_over_sb3_dummy`` and the runs. Figures and the machine are in docs/training.md.

``--rsl-rl`` adds a third learner to the interleaved runs: rsl-rl's PPO (``rsl-rl-lib``, the
legged-robot community's PPO for batched simulation; ``pip install ".[bench]"``) over the
same ``DodgeVecEnv``, with the same rollout, minibatches, epochs, network and thread counts;
``--json`` then also writes ``rsl_rl_steps_per_s``.

``--threads`` measures instead the batched PPO with 1 and 2 PyTorch threads for the
updates and 1 and 2 MuJoCo threads for the physics, each on a quiet machine and beside a
CPU-bound process it starts (a lab PC's other job), interleaved; ``--json`` then writes
``thread_matrix`` (one row per cell) and, per condition, the fastest cell.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import itertools
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

from sim.env import DodgeEnv
from sim.train import TrainConfig, thread_phases
from sim.vec_env import DodgeVecEnv


class RolloutTimer(BaseCallback):
    """Sums the wall time (s) PPO spends collecting rollouts; the rest of a run is updates."""

    def __init__(self) -> None:
        super().__init__()
        self.seconds = 0.0
        self.rollouts = 0
        self._start = 0.0

    def _on_rollout_start(self) -> None:
        self.rollouts += 1
        self._start = time.perf_counter()

    def _on_rollout_end(self) -> None:
        self.seconds += time.perf_counter() - self._start

    def _on_step(self) -> bool:
        return True


def rate(env: Any, config: TrainConfig, steps: int) -> tuple[float, float, float, float]:
    """Train at least ``steps`` steps (whole rollouts); return steps/s, the seconds in
    rollouts and in updates, and the ms of SB3's update per minibatch."""
    env = VecNormalize(VecMonitor(env), gamma=config.gamma)
    model = PPO("MlpPolicy", env, n_steps=config.n_steps, batch_size=config.batch_size,
                n_epochs=config.n_epochs, learning_rate=config.learning_rate,
                policy_kwargs={"net_arch": list(config.net_arch)}, device="cpu", seed=0)
    model.learn(config.n_steps * config.n_envs, callback=thread_phases(config))  # warm-up
    timer = RolloutTimer()
    start = model.num_timesteps
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False,
                callback=CallbackList([thread_phases(config), timer]))
    wall = time.perf_counter() - t0
    updates = wall - timer.seconds
    minibatches = timer.rollouts * config.n_epochs * math.ceil(
        config.n_steps * env.num_envs / config.batch_size)
    return ((model.num_timesteps - start) / wall, timer.seconds, updates,
            1e3 * updates / minibatches)


class RslRlEnv:
    """``DodgeVecEnv`` as rsl-rl's ``VecEnv``: torch tensors in and out, the observations in
    one group ("policy") that actor and critic share, time-outs apart from terminations."""

    def __init__(self, env: DodgeVecEnv) -> None:
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = int(env.action_space.shape[0])
        self.max_episode_length = 10_000  # episodes end themselves; rsl-rl only reads it
        self.episode_length_buf = torch.zeros(env.num_envs, dtype=torch.long)
        self.device = "cpu"
        self.cfg: dict[str, Any] = {}
        self._obs = self._group(env.reset())

    @staticmethod
    def _group(obs: Any) -> Any:
        from tensordict import TensorDict
        return TensorDict({"policy": torch.as_tensor(obs, dtype=torch.float32)},
                          batch_size=[len(obs)])

    def get_observations(self) -> Any:
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[Any, torch.Tensor, torch.Tensor, dict]:
        obs, rewards, dones, infos = self.env.step(actions.clamp(-1.0, 1.0).numpy())
        self._obs = self._group(obs)
        time_outs = torch.tensor([bool(info.get("TimeLimit.truncated")) for info in infos])
        return (self._obs, torch.as_tensor(rewards), torch.as_tensor(dones, dtype=torch.long),
                {"time_outs": time_outs})


def rsl_rl_rate(env: DodgeVecEnv, config: TrainConfig, steps: int) -> float:
    """Train rsl-rl's PPO for at least ``steps`` steps (whole rollouts) after one warm-up
    rollout, with SB3's settings of ``config`` (rollout length, minibatch count, epochs,
    network, initial std; observations normalised as VecNormalize does, rewards not);
    return its steps/s."""
    from rsl_rl.runners import OnPolicyRunner

    wrapped = RslRlEnv(env)
    model = {"class_name": "MLPModel", "hidden_dims": list(config.net_arch),
             "activation": "tanh", "obs_normalization": True}
    cfg = {
        "num_steps_per_env": config.n_steps, "save_interval": 10**9,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "algorithm": {
            "class_name": "PPO", "num_learning_epochs": config.n_epochs,
            "num_mini_batches": max(1, config.n_steps * env.num_envs // config.batch_size),
            "clip_param": config.clip_range, "gamma": config.gamma, "lam": config.gae_lambda,
            "value_loss_coef": config.vf_coef, "entropy_coef": config.ent_coef,
            "learning_rate": config.learning_rate, "max_grad_norm": config.max_grad_norm,
            "schedule": "fixed"},
        "actor": {**model, "distribution_cfg": {
            "class_name": "GaussianDistribution", "init_std": math.exp(config.log_std_init)}},
        "critic": model,
    }
    with contextlib.redirect_stdout(io.StringIO()):  # its printout of the models
        runner = OnPolicyRunner(wrapped, cfg, log_dir=None, device="cpu")
    runner.learn(1)  # warm-up
    iterations = math.ceil(steps / (config.n_steps * env.num_envs))
    t0 = time.perf_counter()
    runner.learn(iterations)
    return iterations * config.n_steps * env.num_envs / (time.perf_counter() - t0)


def minibatch_ms(env: Any, config: TrainConfig, repeats: int = 50) -> tuple[float, float]:
    """Return the median ms of a fresh policy for ``env``'s spaces: its forward pass over one
    minibatch of random normalised observations, and that pass with a PPO-like loss's
    backward and the Adam step."""
    policy = ActorCriticPolicy(env.observation_space, env.action_space,
                               lambda _: config.learning_rate, net_arch=list(config.net_arch))
    obs = torch.randn(config.batch_size, *env.observation_space.shape)
    actions = torch.randn(config.batch_size, *env.action_space.shape)

    def forward() -> torch.Tensor:
        values, log_prob, entropy = policy.evaluate_actions(obs, actions)
        assert entropy is not None  # a Gaussian policy has one
        return values.pow(2).mean() - log_prob.mean() - config.ent_coef * entropy.mean()

    def update() -> None:
        loss = forward()
        policy.optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), config.max_grad_norm)
        policy.optimizer.step()

    medians = []
    for run in (forward, update):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            run()
            times.append(time.perf_counter() - t0)
        medians.append(1e3 * sorted(times)[repeats // 2])
    return medians[0], medians[1]


DUMMY_ENVS = 14
"""Single envs in SB3's DummyVecEnv: the paper's 14 scenes."""


THREADS = (1, 2)
"""The thread counts ``--threads`` tries for PyTorch's updates and for MuJoCo's physics."""


def thread_matrix(description: str, config: TrainConfig, steps: int) -> list[dict[str, Any]]:
    """Return, for each condition (quiet, and beside a CPU-bound process) and each pair of
    PyTorch update threads and MuJoCo threads, PPO's steps/s and its seconds in rollouts
    and in updates (``rate``); the cells run interleaved, each condition in turn."""
    cells = []
    for busy, (torch_threads, nthread) in itertools.product(
            (False, True), itertools.product(THREADS, THREADS)):
        cell_config = dataclasses.replace(config, torch_threads=torch_threads, nthread=nthread)
        burner = (subprocess.Popen([sys.executable, "-c", "while True: pass"])
                  if busy else None)
        try:
            env = DodgeVecEnv(config.n_envs, description, nthread=nthread,
                              variation=config.randomization)
            steps_per_s, rollouts, updates, _ = rate(env, cell_config, steps)
        finally:
            if burner is not None:
                burner.kill()
                burner.wait()
        cells.append({"beside_cpu_bound": busy, "torch_threads": torch_threads,
                      "mujoco_threads": nthread, "ppo_steps_per_s": steps_per_s,
                      "rollouts_s": rollouts, "updates_s": updates,
                      "load_average": os.getloadavg()[0]})
        print(f"{'beside a CPU-bound process' if busy else 'quiet':>26}: torch {torch_threads}, "
              f"mujoco {nthread}: {steps_per_s:>7,.0f} steps/s ({rollouts:.1f} s rollouts, "
              f"{updates:.1f} s updates), load {cells[-1]['load_average']:.2f}")
    return cells


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--description", default="rig")
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", action="store_true",
                        help="the thread matrix, quiet and beside a CPU-bound process")
    parser.add_argument("--rsl-rl", action="store_true",
                        help="also rsl-rl's PPO over the same batched env (the bench extra)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    config = TrainConfig.load(args.description)
    if args.threads:
        cells = thread_matrix(args.description, config, args.steps)
        best = {("beside_cpu_bound" if busy else "quiet"): max(
            (c for c in cells if c["beside_cpu_bound"] == busy),
            key=lambda c: c["ppo_steps_per_s"]) for busy in (False, True)}
        for name, cell in best.items():
            print(f"fastest {name}: torch {cell['torch_threads']}, mujoco "
                  f"{cell['mujoco_threads']}, {cell['ppo_steps_per_s']:,.0f} steps/s")
        if args.json:
            args.json.write_text(json.dumps({"thread_matrix": cells, "fastest": best},
                                            indent=2) + "\n")
        return
    torch.set_num_threads(config.torch_threads)
    load_before = os.getloadavg()[0]
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python "
          f"{platform.python_version()}; {config.n_envs} envs, minibatch {config.batch_size}, "
          f"{args.repeats} interleaved runs; load average {load_before:.2f}")
    runs: dict[str, list[float]] = {"ppo": [], "sb3_dummy": []}
    if args.rsl_rl:
        runs["rsl_rl"] = []
    for _ in range(args.repeats):
        batched = DodgeVecEnv(config.n_envs, args.description, nthread=config.nthread,
                              variation=config.randomization)
        fast, rollouts, updates, per_minibatch = rate(batched, config, args.steps)
        runs["ppo"].append(fast)
        print(f"batched DodgeVecEnv: {fast:>9,.0f} steps/s ({rollouts:.1f} s in rollouts, "
              f"{updates:.1f} s in updates; the updates alone allow "
              f"{fast * (rollouts + updates) / updates:,.0f} steps/s; {per_minibatch:.1f} ms "
              "per minibatch)")
        dummy = DummyVecEnv([lambda: DodgeEnv(args.description)] * DUMMY_ENVS)
        slow, *_ = rate(dummy, config, max(args.steps // 4, config.n_steps * DUMMY_ENVS))
        runs["sb3_dummy"].append(slow)
        print(f"DummyVecEnv of {DUMMY_ENVS} DodgeEnv: {slow:>9,.0f} steps/s")
        if args.rsl_rl:
            runs["rsl_rl"].append(rsl_rl_rate(
                DodgeVecEnv(config.n_envs, args.description, nthread=config.nthread,
                            variation=config.randomization), config, args.steps))
            print(f"rsl-rl PPO, batched DodgeVecEnv: {runs['rsl_rl'][-1]:>9,.0f} steps/s")
    forward, update = minibatch_ms(batched, config)
    print(f"one minibatch of {config.batch_size}: {update:.1f} ms for the network's forward, "
          f"backward and Adam step ({forward:.1f} ms forward)")
    ppo, dummy_rate = statistics.median(runs["ppo"]), statistics.median(runs["sb3_dummy"])
    load_after = os.getloadavg()[0]
    print(f"medians: PPO {ppo:,.0f} steps/s, over DummyVecEnv {dummy_rate:,.0f} steps/s: "
          f"{ppo / dummy_rate:.1f}x; load average {load_after:.2f} after")
    extra = {}
    if args.rsl_rl:
        extra["rsl_rl_steps_per_s"] = statistics.median(runs["rsl_rl"])
        print(f"median rsl-rl PPO {extra['rsl_rl_steps_per_s']:,.0f} steps/s, "
              f"{extra['rsl_rl_steps_per_s'] / ppo:.2f}x SB3's over the same env")
    if args.json:
        args.json.write_text(json.dumps({
            "ppo_steps_per_s": ppo, "sb3_dummy_steps_per_s": dummy_rate,
            "ppo_over_sb3_dummy": ppo / dummy_rate, **extra, "runs": runs,
            "load_average": [load_before, load_after],
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs"}, indent=2) + "\n")


if __name__ == "__main__":
    main()
