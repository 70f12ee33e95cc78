"""Train the dodge policy with PPO (stable-baselines3) on the batched twin.

Read top to bottom: the hyperparameters (``TrainConfig``, one line of meaning each, defaults
per description in ``sim/configs/train_<description>.yaml``), the callbacks that show and
log progress, then ``train``, which builds the vector env with observation normalisation,
clones held-pose demonstrations into the actor where the config asks for them
(``sim.demonstrations``), runs PPO with periodic checkpoints, and on Ctrl-C saves a
checkpoint and stops cleanly.

A run directory holds ``model.zip`` (the policy), ``vecnormalize.pkl`` (the observation
statistics, which ``sim.export`` bakes into the ONNX file), ``checkpoints/``, ``tb/``
(TensorBoard) and ``summary.json`` (command, seed, steps, wall time, steps/s, commit; from
the start with what is known then and ``running: true``, replaced when the run ends).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from sim.config import CONFIG_DIR, ConfigError
from sim.dodge import OUTCOMES
from sim.perturbation import Randomization
from sim.progress import ProgressLines
from sim.yamlfile import build_dataclass, load_yaml

if TYPE_CHECKING:
    from sim.demonstrations import Cloning

MODEL_FILE, NORMALIZE_FILE, SUMMARY_FILE = "model.zip", "vecnormalize.pkl", "summary.json"
DEMO_STREAM = 1
"""Second entropy word of the demonstrations' generator (the first is the run's seed)."""
DEMO_TEACHERS = ("held_poses", "planner")
"""Who demonstrates: the best held pose of a grid per throw, or the planner tick by tick."""
DEMO_STEPS_PER_THROW = 3_000
"""PPO steps per demonstrated throw at most: a short run demonstrates fewer throws."""
PROGRESS_EVERY_S = 10.0
"""Seconds between plain progress lines when the output is not a terminal."""


@dataclass(frozen=True)
class TrainConfig:
    """PPO hyperparameters and run settings (one line each)."""

    steps: int = 4_000_000              # total environment steps to train for
    n_envs: int = 256                   # simulations stepped together in one batch
    nthread: int = 2                    # MuJoCo threads for the batch (one per core)
    torch_threads: int = 2              # PyTorch threads for the updates
    rollout_torch_threads: int = 1      # PyTorch threads for the policy while stepping
    n_steps: int = 16                   # steps per simulation between updates
    batch_size: int = 2048              # minibatch; large is fast on a CPU (64 was 5x slower)
    n_epochs: int = 5                   # passes over each rollout
    learning_rate: float = 3e-4         # Adam step size
    gamma: float = 0.99                 # discount per 20 ms control step
    gae_lambda: float = 0.95            # GAE bias/variance trade-off
    clip_range: float = 0.2             # PPO ratio clip
    ent_coef: float = 0.0               # entropy bonus
    vf_coef: float = 0.5                # value loss weight
    max_grad_norm: float = 0.5          # gradient clip
    net_arch: tuple[int, ...] = (128, 128)  # hidden layers of policy and value networks
    log_std_init: float = -1.0         # initial log std of the Gaussian policy
    norm_reward: bool = True            # scale rewards by a running return std
    checkpoint_every: int = 500_000     # steps between checkpoints
    demo_throws: int = 0                # throws demonstrated before PPO (0: none)
    demo_epochs: int = 40               # passes of cloning over the demonstrations
    demo_teacher: str = "held_poses"    # held_poses or planner: who demonstrates
    demo_rounds: int = 1                # planner only: rounds after the 1st, the student drives
    action_levels: bool = False         # pick each action among levels (sim.action_levels)
    guide_minibatches: int = 0          # cloning steps on the demonstrations per PPO update
    guide_fraction: float = 0.5         # share of the run over which those decay to none
    critic_warmup_steps: int = 0        # first PPO steps after demonstrations: critic only
    level_temperature: float = 1.0      # level policies: cloned logits divided by this
    randomization: Randomization = field(default_factory=Randomization)  # per episode (YAML)

    def __post_init__(self) -> None:
        positive = ("steps", "n_envs", "nthread", "torch_threads", "rollout_torch_threads",
                    "n_steps", "batch_size", "n_epochs", "learning_rate", "checkpoint_every")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name}: must be > 0, got {getattr(self, name)}")
        if self.demo_throws < 0 or self.demo_epochs < 0 or self.guide_minibatches < 0:
            raise ConfigError("demo_throws, demo_epochs and guide_minibatches: must be >= 0")
        if self.critic_warmup_steps < 0 or not self.level_temperature > 0:
            raise ConfigError("critic_warmup_steps: must be >= 0; level_temperature: > 0")
        if not 0.0 < self.guide_fraction <= 1.0:
            raise ConfigError(f"guide_fraction: must be in (0, 1], got {self.guide_fraction}")
        if self.demo_teacher not in DEMO_TEACHERS:
            raise ConfigError(f"demo_teacher: {self.demo_teacher!r}; use one of "
                              f"{', '.join(DEMO_TEACHERS)}")
        if self.demo_rounds < 1 or (self.demo_rounds > 1 and self.demo_teacher != "planner"):
            raise ConfigError(f"demo_rounds: {self.demo_rounds}; must be >= 1, and more than "
                              "1 only with demo_teacher: planner (a held pose cannot label "
                              "the states the student reaches)")
        if not self.net_arch or min(self.net_arch) <= 0:
            raise ConfigError(f"net_arch: expected layer sizes > 0, got {self.net_arch}")

    @property
    def demonstrations(self) -> int:
        """Return how many throws to demonstrate: ``demo_throws``, fewer for a run shorter
        than the configured one's share (a quick look needs no 1,200 demonstrations)."""
        return min(self.demo_throws, self.steps // DEMO_STEPS_PER_THROW)

    @classmethod
    def load(cls, path_or_description: str | Path) -> TrainConfig:
        """Load the YAML config of a description name (its default) or a path."""
        path = Path(path_or_description)
        if not path.suffix:
            path = CONFIG_DIR / f"train_{path_or_description}.yaml"
        try:
            raw = load_yaml(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f"{path}: cannot read training config: {exc}") from exc
        return cls().replace(raw, str(path))

    def replace(self, changes: dict[str, Any], where: str = "override") -> TrainConfig:
        """Return a copy with ``changes`` applied, each checked against the field's type."""
        fields = {f.name: f for f in dataclasses.fields(self)}
        values: dict[str, Any] = {}
        for key, value in changes.items():
            if key not in fields:
                raise ConfigError(f"{where}: {key}: unknown setting; use one of "
                                  f"{', '.join(fields)}")
            default = getattr(self, key)
            if isinstance(default, Randomization):  # NAME: [low, high]; errors name the range
                values[key] = build_dataclass(Randomization, value, f"{where}: {key}")
                continue
            try:
                if isinstance(default, tuple):
                    values[key] = tuple(int(v) for v in value)
                elif isinstance(default, bool):
                    if not isinstance(value, bool):
                        raise TypeError
                    values[key] = value
                else:
                    values[key] = type(default)(value)
            except (TypeError, ValueError):
                raise ConfigError(f"{where}: {key}: expected {type(default).__name__}, "
                                  f"got {value!r}") from None
        return dataclasses.replace(self, **values)


def source_commit() -> str:
    """Return the git commit of the source tree ('unknown' outside a checkout)."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True,
                             text=True, cwd=Path(__file__).parent, timeout=5, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, cwd=Path(__file__).parent,
                               timeout=5).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def thread_phases(config: TrainConfig) -> Any:
    """Return an SB3 callback that runs the rollouts on ``rollout_torch_threads`` PyTorch
    threads and the updates on ``torch_threads``.

    The policy's forward pass over one step's batch (256 x 31) is too small to share
    between threads, and idle OpenMP workers compete with the physics threads for the
    cores: one thread while stepping trained 10% faster on 2 cores, with bit-identical
    results (a forward pass gives the same numbers on one thread or two).
    """
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    class ThreadPhases(BaseCallback):
        def _on_rollout_start(self) -> None:
            torch.set_num_threads(config.rollout_torch_threads)

        def _on_rollout_end(self) -> None:
            torch.set_num_threads(config.torch_threads)

        def _on_step(self) -> bool:
            return True

    return ThreadPhases()


def guidance(cloning: Cloning, config: TrainConfig) -> Any:
    """Return an SB3 callback that, before each rollout after the critic's warm-up, clones
    the demonstrations for ``guide_minibatches`` steps, fewer as the run goes on, none
    after ``guide_fraction`` of its steps.

    PPO alone drifts from what the demonstrations taught while its critic is still
    learning (guided only for the first half, a cloned level policy went from 34.0% of
    the development throws at 0.5M steps to 24.0% at 3M: docs/training.md); the
    guidance keeps it close to the teacher (the demonstration term of DAPG, Rajeswaran
    et al. 2018, as alternating steps). Before the rollout, not
    after: the rollout's log-probabilities are then those of the policy PPO updates.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class Guidance(BaseCallback):
        def _on_rollout_start(self) -> None:
            if self.num_timesteps < config.critic_warmup_steps:
                return  # the actor is held as cloned (critic_warmup)
            left = 1.0 - self.num_timesteps / (config.guide_fraction * config.steps)
            cloning.minibatches(round(config.guide_minibatches * max(0.0, left)))

        def _on_step(self) -> bool:
            return True

    return Guidance()


def critic_warmup(config: TrainConfig) -> Any:
    """Return an SB3 callback that keeps the actor fixed for the first
    ``critic_warmup_steps`` of PPO, so that only the critic learns.

    A cloned actor meets a critic that knows nothing: the first advantages are noise, and
    PPO's first updates would move the actor away from what it was taught on no evidence.
    Frozen parameters get no gradient, so PPO's Adam leaves them alone.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class CriticWarmup(BaseCallback):
        def _actor(self) -> list[Any]:
            policy: Any = self.model.policy
            return [*policy.mlp_extractor.policy_net.parameters(),
                    *policy.action_net.parameters()]

        def _on_training_start(self) -> None:
            for p in self._actor():
                p.requires_grad_(False)

        def _on_rollout_start(self) -> None:
            if self.num_timesteps >= config.critic_warmup_steps:
                for p in self._actor():
                    p.requires_grad_(True)

        def _on_step(self) -> bool:
            return True

    return CriticWarmup()


def _callbacks(total_steps: int, out: Path, config: TrainConfig, start_steps: int,
               cloning: Cloning | None) -> Any:
    """Return SB3 callbacks: thread phases, guidance by the demonstrations (where there
    are some), a progress bar, TensorBoard task metrics and checkpoints."""
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList
    from tqdm import tqdm

    class TaskMetrics(BaseCallback):
        """Progress bar (steps/s, ETA, episode reward, dodge rate) and TensorBoard logs of
        every reward term and the dodge, hit and fall rates over the last 1,000 episodes."""

        def __init__(self) -> None:
            super().__init__()
            self.outcomes: deque[str] = deque(maxlen=1000)
            self.returns: deque[float] = deque(maxlen=1000)
            self.terms: dict[str, deque[float]] = {}
            self.bar = tqdm(total=total_steps, initial=start_steps, unit="step",
                            unit_scale=True, dynamic_ncols=True, desc="train",
                            disable=None, file=sys.stderr)
            self.last = start_steps
            self.lines = ProgressLines("train", total_steps, "step", PROGRESS_EVERY_S,
                                       start_steps)

        def rate(self, outcome: str) -> float:
            return self.outcomes.count(outcome) / max(1, len(self.outcomes))

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "outcome" not in info:
                    continue
                self.outcomes.append(info["outcome"])
                terms = info["episode_terms"]
                self.returns.append(sum(terms.values()))
                for name, value in terms.items():
                    self.terms.setdefault(name, deque(maxlen=1000)).append(value)
            self.bar.update(self.num_timesteps - self.last)
            self.last = self.num_timesteps
            self.lines.update(self.num_timesteps, f"dodge {self.rate('dodged'):.1%}, "
                                                  f"falls {self.rate('fell'):.1%}")
            return True

        def _on_rollout_end(self) -> None:
            if not self.outcomes:
                return
            for outcome in OUTCOMES[1:]:
                self.logger.record(f"task/{outcome}_rate", self.rate(outcome))
            for name, values in self.terms.items():
                self.logger.record(f"reward/{name}", float(np.mean(values)))
            self.bar.set_postfix(ep_reward=f"{np.mean(self.returns):.2f}",
                                 dodge=f"{self.rate('dodged'):.1%}", refresh=False)

        def _on_training_end(self) -> None:
            self.bar.close()

    class Checkpoints(BaseCallback):
        """Save the model and the normalisation statistics every ``checkpoint_every``."""

        def __init__(self) -> None:
            super().__init__()
            self.next = (start_steps // config.checkpoint_every + 1) * config.checkpoint_every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                save_run(self.model, out / "checkpoints" / f"step_{self.num_timesteps}")
                self.next += config.checkpoint_every
            return True

    metrics = TaskMetrics()
    guided = [guidance(cloning, config)] if cloning and config.guide_minibatches else []
    warmup = [critic_warmup(config)] if cloning and config.critic_warmup_steps else []
    return CallbackList([thread_phases(config), *warmup, *guided, metrics, Checkpoints()]
                        ), metrics


def save_run(model: Any, folder: Path) -> None:
    """Write ``model.zip`` and ``vecnormalize.pkl`` into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    model.save(folder / MODEL_FILE)
    model.get_vec_normalize_env().save(str(folder / NORMALIZE_FILE))


def make_env(description: str, config: TrainConfig, seed: int) -> Any:
    """Return the normalised, monitored batched vector env used for training."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from sim.vec_env import DodgeVecEnv

    task_env = DodgeVecEnv(config.n_envs, description, nthread=config.nthread, seed=seed,
                           variation=config.randomization, levels=config.action_levels)
    rewards = task_env.config.rewards
    if rewards.held_clearance_weight and rewards.held_clearance_discount != config.gamma:
        raise ConfigError(
            f"rewards.held_clearance_discount is {rewards.held_clearance_discount:g} but PPO's "
            f"gamma is {config.gamma:g}: the shaping leaves the best policy unchanged only "
            "with the learner's discount; set one to the other")
    env = VecMonitor(task_env)
    return VecNormalize(env, norm_obs=True, norm_reward=config.norm_reward, gamma=config.gamma,
                        clip_obs=10.0)


def train(description: str, config: TrainConfig, seed: int, out: Path,
          resume: Path | None = None, command: str = "") -> dict[str, Any]:
    """Train a policy into run folder ``out``; return the summary (also in summary.json).

    ``resume`` is a run or checkpoint folder to continue from. Ctrl-C stops after saving
    a checkpoint; the summary then says ``interrupted``.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(config.torch_threads)
    commit = source_commit()  # the code this run trains with
    out.mkdir(parents=True, exist_ok=True)
    provenance = {"description": description, "seed": seed, "command": command,
                  "config": dataclasses.asdict(config),
                  "resumed_from": str(resume) if resume else None,
                  "source_commit": commit, "machine": _machine()}
    # Written before anything trains and replaced at the end: a run that dies (a fault, a
    # kill) still says what it was, and its checkpoints export (sim.export.run_description).
    (out / SUMMARY_FILE).write_text(json.dumps({**provenance, "running": True}, indent=2)
                                    + "\n")
    env = make_env(description, config, seed)
    if resume is not None:
        env = VecNormalize.load(str(resume / NORMALIZE_FILE), env.venv)
        model = PPO.load(resume / MODEL_FILE, env=env, device="cpu",
                         tensorboard_log=str(out / "tb"))
        start = model.num_timesteps
    else:
        model = PPO(
            "MlpPolicy", env, n_steps=config.n_steps, batch_size=config.batch_size,
            n_epochs=config.n_epochs, learning_rate=config.learning_rate, gamma=config.gamma,
            gae_lambda=config.gae_lambda, clip_range=config.clip_range,
            ent_coef=config.ent_coef, vf_coef=config.vf_coef,
            max_grad_norm=config.max_grad_norm, seed=seed, device="cpu",
            policy_kwargs={"net_arch": list(config.net_arch),
                           "log_std_init": config.log_std_init},
            tensorboard_log=str(out / "tb"), verbose=0,
        )
        start = 0
    interrupted = False
    # Ctrl-C (SIGINT) checkpoints even where it was inherited ignored (a background run).
    in_main = threading.current_thread() is threading.main_thread()
    previous_interrupt = (signal.signal(signal.SIGINT, signal.default_int_handler)
                          if in_main else None)
    t0 = time.perf_counter()
    try:
        # Ctrl-C while demonstrating leaves nothing trained to save: it just stops.
        demos, cloning = (_demonstrate(model, env, config, seed) if resume is None
                          else (None, None))
        if demos is not None:  # what the teacher taught, before PPO: to compare with
            sharpen(model, config.level_temperature)
            save_run(model, out / "checkpoints" / "step_0_demonstrated")
        callbacks, metrics = _callbacks(config.steps, out, config, start, cloning)
        try:
            model.learn(total_timesteps=max(0, config.steps - start), callback=callbacks,
                        reset_num_timesteps=resume is None, tb_log_name="ppo")
        except KeyboardInterrupt:
            interrupted = True
            metrics.bar.close()
            save_run(model, out / "checkpoints" / f"step_{model.num_timesteps}_interrupted")
    finally:
        if in_main:
            signal.signal(signal.SIGINT, previous_interrupt or signal.default_int_handler)
    wall = time.perf_counter() - t0
    save_run(model, out)
    summary = {
        **provenance, "steps": int(model.num_timesteps),
        "steps_this_run": int(model.num_timesteps - start), "wall_time_s": round(wall, 1),
        "steps_per_s": round((model.num_timesteps - start) / max(wall, 1e-9), 1),
        "dodge_rate_last_1000": round(metrics.rate("dodged"), 4),
        "fall_rate_last_1000": round(metrics.rate("fell"), 4),
        "demonstrations": demos, "interrupted": interrupted,
    }
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _demonstrate(model: Any, env: Any, config: TrainConfig, seed: int
                 ) -> tuple[dict[str, Any] | None, Cloning | None]:
    """Clone ``config.demo_throws`` demonstrations of ``config.demo_teacher`` into
    ``model``'s actor (``sim.demonstrations``); return what they were and the cloning,
    which PPO's guidance goes on with (None, None: no demonstrations).

    With the planner and ``demo_rounds`` > 1, each later round lets the cloned student
    drive ``demo_throws`` new throws while the planner labels its states, and clones the
    aggregate into a fresh actor (DAgger). The planner's episodes are randomised as
    training's are, the planner seeing the true sphere and the student the tracked one.
    """
    if config.demonstrations <= 0:
        return None, None
    from sim.demonstrations import clone, demonstrate, planner_demonstrations
    from sim.planner import PlannerPolicy

    task_env = env.unwrapped  # the DodgeVecEnv under the normalisation and the monitor
    twin, task_config = task_env.twin, task_env.config
    t0 = time.perf_counter()
    # Their own stream of the run's seed: the simulations draw from seed + i.
    rng = np.random.default_rng((seed, DEMO_STREAM))
    if config.demo_teacher == "held_poses":
        demos = demonstrate(twin, task_config, config.demonstrations, rng, config.nthread)
    else:
        planner = PlannerPolicy(twin)
        demos = planner_demonstrations(twin, task_config, config.demonstrations, rng,
                                       config.nthread, planner=planner,
                                       variation=config.randomization)
    rounds = [demos.throws / max(1, demos.tried)]  # who drove each round dodged this many
    # The policy as PPO built it: each round's actor is fitted afresh to the aggregate, as
    # DAgger does (going on from the last round's actor: 22.7% against 25.7% of the
    # development throws, docs/training.md). The critic and log std are not cloned.
    untrained = copy.deepcopy(model.policy.state_dict())
    loss, cloning = clone(model, demos, config.demo_epochs)
    for k in range(1, config.demo_rounds):
        print(f"DAgger round {k + 1} of {config.demo_rounds}: the student cloned from "
              f"{len(demos.actions):,} pairs drives {config.demonstrations} throws, the "
              "planner labels them", file=sys.stderr, flush=True)
        more = planner_demonstrations(twin, task_config, config.demonstrations, rng,
                                      config.nthread, student=student_of(model),
                                      planner=planner, variation=config.randomization)
        rounds.append(more.throws / max(1, more.tried))
        demos = demos.joined(more)
        model.policy.load_state_dict(untrained)  # in place: PPO's optimizer keeps its tensors
        loss, cloning = clone(model, demos, config.demo_epochs)
    return {"teacher": config.demo_teacher, "throws": demos.tried, "demonstrated": demos.throws,
            "pairs": len(demos.actions), "clone_mse": round(loss, 5),
            "driver_dodge_rate_per_round": [round(r, 4) for r in rounds],
            "time_s": round(time.perf_counter() - t0, 1)}, cloning


def sharpen(model: Any, temperature: float) -> None:
    """Divide a level policy's logits by ``temperature`` (nothing for a Gaussian policy).

    Cloned by cross-entropy, a level policy is as unsure as its teacher's labels: sampled
    each tick, its levels chatter between choices. A temperature below 1 keeps each
    level's rank (the same deterministic policy) and makes PPO explore around it.
    """
    import torch

    from sim.action_levels import is_level_policy

    if temperature == 1.0 or not is_level_policy(model):
        return
    with torch.no_grad():
        for p in model.policy.action_net.parameters():
            p /= temperature


def student_of(model: Any) -> Any:
    """Return SB3 ``model``'s deterministic actor on raw observations (n, N_OBS) -> actions
    (n, 7) in [-1, 1] (level indices mapped to their values)."""
    from sim.action_levels import is_level_policy, level_values

    normalize = model.get_vec_normalize_env()
    levels = is_level_policy(model)

    def act(obs: np.ndarray) -> np.ndarray:
        action = model.predict(normalize.normalize_obs(obs), deterministic=True)[0]
        return level_values(action) if levels else action

    return act


def _machine() -> str:
    import os
    import platform

    return f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}"
