"""Level actions end to end: the mapping, the env, DAgger with the planner, guidance by
the demonstrations during PPO, and the export of a categorical policy."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import pytest
import torch

from hil.cli import main
from sim.action_levels import COUNTS, LEVELS, level_values, nearest_levels
from sim.config import ConfigError
from sim.description import load_description
from sim.export import load_run, parity
from sim.policy import OnnxPolicy
from sim.train import TrainConfig, train
from sim.vec_env import DodgeVecEnv

SMALL = {"steps": 6144, "n_envs": 16, "n_steps": 64, "batch_size": 512, "n_epochs": 2,
         "checkpoint_every": 4096, "net_arch": (32, 32), "demo_throws": 2, "demo_epochs": 5,
         "demo_teacher": "planner", "demo_rounds": 2, "action_levels": True,
         "guide_minibatches": 3, "critic_warmup_steps": 0}


def test_levels_map_to_values_and_back() -> None:
    rng = np.random.default_rng(0)
    indices = np.stack([rng.integers(0, n, 50) for n in COUNTS], axis=-1)
    values = level_values(indices)
    assert values.shape == (50, 7) and values.dtype == np.float32
    assert np.array_equal(nearest_levels(values), indices)
    # a value between two levels goes to the nearer one; beyond the ends to the end
    assert np.array_equal(level_values(nearest_levels(np.array([[0.3, 0.8, -0.2, 0.6, 1.5,
                                                                  -7.0, 0.0]]))),
                          [[0.5, 1.0, 0.0, 0.5, 1.0, -1.0, 0.0]])
    assert all(values[0] == 0.0 for values in LEVELS[:1])  # the crouch's first level stands


def test_the_env_takes_level_indices() -> None:
    levels = DodgeVecEnv(2, "rig", seed=4, levels=True)
    plain = DodgeVecEnv(2, "rig", seed=4)
    assert levels.action_space == gym.spaces.MultiDiscrete(list(COUNTS))
    levels.reset()
    plain.reset()
    indices = np.array([[2, 4, 0, 2, 2, 3, 1]] * 2)
    for _ in range(5):
        a, *_ = levels.step(indices)
        b, *_ = plain.step(level_values(indices))
    np.testing.assert_array_equal(a, b)


class LevelsRun(NamedTuple):
    """A short level run with two DAgger rounds: its folder, and each round's actor as the
    cloning found it (parameter name -> tensor)."""

    path: Path
    actors_before_cloning: list[dict[str, Any]]


@pytest.fixture(scope="module")
def levels_run(tmp_path_factory: pytest.TempPathFactory) -> LevelsRun:
    import sim.demonstrations

    out = tmp_path_factory.mktemp("levels")
    config = TrainConfig.load("rig").replace(SMALL)
    starts: list[dict[str, Any]] = []
    clone = sim.demonstrations.clone

    def recorded(model: Any, *args: Any) -> Any:
        starts.append({k: v.detach().clone() for k, v in model.policy.named_parameters()})
        return clone(model, *args)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(sim.demonstrations, "clone", recorded)
        summary = train("rig", config, seed=2, out=out, command="test")
    assert summary["steps"] >= 6144
    return LevelsRun(out, starts)


def test_dagger_rounds_aggregate_the_planners_labels(levels_run: LevelsRun) -> None:
    demos = json.loads((levels_run.path / "summary.json").read_text())["demonstrations"]
    # two rounds of two throws: the planner drove the first, the cloned student the second
    assert demos["teacher"] == "planner" and demos["throws"] == 4
    assert len(demos["driver_dodge_rate_per_round"]) == 2
    assert demos["pairs"] >= 4 and np.isfinite(demos["clone_mse"])


def test_each_dagger_round_fits_a_fresh_actor(levels_run: LevelsRun) -> None:
    first, second = levels_run.actors_before_cloning
    actor = [k for k in first if k.startswith(("mlp_extractor.policy_net", "action_net"))]
    assert actor and all(torch.equal(first[k], second[k]) for k in actor)
    cloned, _ = load_run(levels_run.path / "checkpoints" / "step_0_demonstrated")
    now = dict(cloned.policy.named_parameters())
    assert not all(torch.equal(first[k], now[k]) for k in actor)  # and the cloning moved it


def test_a_level_policy_exports_its_most_likely_levels(levels_run: LevelsRun,
                                                       tmp_path: Path) -> None:
    out = tmp_path / "levels.onnx"
    assert main(["export", "--run", str(levels_run.path), "--out", str(out)]) == 0
    desc = load_description("rig")
    assert parity(levels_run.path, out, desc, n=2000, seed=3) == 0.0
    action, targets = OnnxPolicy(out, desc).run(
        np.random.default_rng(1).normal(size=(64, 31)).astype(np.float32))
    allowed = [set(values) for values in LEVELS]
    assert all(set(action[:, k].tolist()) <= allowed[k] for k in range(7))
    assert np.all(targets >= desc.lower - 1e-6) and np.all(targets <= desc.upper + 1e-6)


def test_guidance_clones_before_each_rollout_fewer_as_the_run_goes_on() -> None:
    from stable_baselines3 import PPO

    from sim.config import load_config
    from sim.demonstrations import Cloning, planner_demonstrations
    from sim.train import guidance, make_env

    config = TrainConfig.load("rig").replace({**SMALL, "steps": 1000, "guide_minibatches": 10,
                                              "guide_fraction": 0.5})
    env = make_env("rig", config, 0)
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=64,
                policy_kwargs={"net_arch": [32, 32]}, device="cpu", seed=0)
    demos = planner_demonstrations(env.unwrapped.twin, load_config("rig"), 2,
                                   np.random.default_rng(3), nthread=1)
    cloning = Cloning(model, demos)
    losses: list[float] = []
    fit = cloning.fit

    def counted(rows: Any) -> float:
        losses.append(fit(rows))
        return losses[-1]

    cloning.fit = counted  # type: ignore[method-assign]
    callback = guidance(cloning, config)
    callback.init_callback(model)
    counts = []
    for steps in (0, 250, 500, 900):
        callback.num_timesteps = steps
        before = len(losses)
        callback.on_rollout_start()
        counts.append(len(losses) - before)
    assert counts == [10, 5, 0, 0]
    waiting = guidance(cloning, config.replace({"critic_warmup_steps": 400}))
    waiting.init_callback(model)
    before = len(losses)
    waiting.on_rollout_start()  # at step 0, inside the warm-up: the actor is held
    assert len(losses) == before
    assert losses[-1] < losses[0]  # the cross-entropy of the planner's levels falls


def test_rounds_need_the_planner() -> None:
    with pytest.raises(ConfigError, match="demo_rounds"):
        TrainConfig.load("rig").replace({"demo_rounds": 2, "demo_teacher": "held_poses"})


def test_sharpening_keeps_the_choices_and_narrows_the_sampling() -> None:
    from stable_baselines3 import PPO

    from sim.train import make_env, sharpen

    config = TrainConfig.load("rig").replace(SMALL)
    model = PPO("MlpPolicy", make_env("rig", config, 0), n_steps=16, batch_size=64,
                policy_kwargs={"net_arch": [32, 32]}, device="cpu", seed=0)
    obs = torch.as_tensor(np.random.default_rng(0).normal(size=(256, 31)), dtype=torch.float32)
    torch.manual_seed(0)
    with torch.no_grad():  # an actor with opinions (a new one's logits are all near 0)
        for p in model.policy.action_net.parameters():
            p.normal_()

    def choices_and_entropy() -> tuple[np.ndarray, float]:
        with torch.no_grad():
            dist = model.policy.get_distribution(obs)
            return dist.mode().numpy(), float(dist.entropy().mean())

    choices, entropy = choices_and_entropy()
    sharpen(model, 0.25)
    sharp_choices, sharp_entropy = choices_and_entropy()
    np.testing.assert_array_equal(sharp_choices, choices)
    assert sharp_entropy < 0.9 * entropy


def test_a_warming_critic_leaves_the_cloned_actor_as_it_was(tmp_path: Path) -> None:
    config = TrainConfig.load("rig").replace({**SMALL, "demo_rounds": 1,
                                              "guide_minibatches": 0,
                                              "critic_warmup_steps": 10**6})
    train("rig", config, seed=6, out=tmp_path)
    cloned, _ = load_run(tmp_path / "checkpoints" / "step_0_demonstrated")
    trained, _ = load_run(tmp_path)
    for part, moved in (("mlp_extractor.policy_net", False), ("action_net", False),
                        ("mlp_extractor.value_net", True), ("value_net", True)):
        before = dict(cloned.policy.named_parameters())
        after = dict(trained.policy.named_parameters())
        same = all(torch.equal(before[k], after[k]) for k in before if k.startswith(part))
        assert same != moved, part
