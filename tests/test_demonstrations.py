"""Held-pose demonstrations and cloning them into a PPO policy."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sim.actions import ACTION_NAMES
from sim.config import load_config
from sim.demonstrations import (
    DEMO_NEUTRAL_JOINTS,
    clone,
    demonstrate,
    hold_poses,
    judged_at_the_pass,
    pose_grid,
)
from sim.dodge import DodgeTask
from sim.observation import N_OBS, OBSERVATION_NAMES
from sim.train import TrainConfig, make_env
from sim.twin import Twin


@pytest.fixture(scope="module")
def twin() -> Twin:
    return Twin("rig")


def test_the_grid_holds_extremes_and_leaves_the_named_joints_neutral() -> None:
    poses = pose_grid(DEMO_NEUTRAL_JOINTS)
    assert poses.shape == (162, len(ACTION_NAMES))
    assert len({tuple(p) for p in poses}) == 162
    columns = {name: set(poses[:, k]) for k, name in enumerate(ACTION_NAMES)}
    assert columns["crouch"] == {0.0, 1.0}
    assert columns["neck_yaw"] == columns["neck_roll"] == {0.0}
    assert columns["waist_pitch"] == {-1.0, 0.0, 1.0}
    assert pose_grid(("neck_yaw",)).shape == (486, len(ACTION_NAMES))


def test_holding_poses_dodges_a_head_throw_that_the_still_body_takes(twin: Twin) -> None:
    config = judged_at_the_pass(load_config("rig"))
    poses = pose_grid(DEMO_NEUTRAL_JOINTS)
    task = DodgeTask(twin, config, len(poses))
    throw = task.sampler.named("head", "front")
    run = hold_poses(task, throw, poses)
    neutral = int(np.nonzero(~poses.any(axis=1))[0][0])
    assert not run.dodged[neutral]  # throws are aimed at the still body
    assert run.dodged.sum() > 10   # a crouch or a lean takes the head away
    assert run.returns[run.dodged].min() > run.returns[neutral]
    assert run.observations.shape == (run.lengths.max(), len(poses), N_OBS)
    assert np.isfinite(run.observations).all() and (run.lengths >= 1).all()


def test_demonstrations_pair_each_episode_step_with_its_held_pose(twin: Twin) -> None:
    demos = demonstrate(twin, load_config("rig"), 3, np.random.default_rng(5), nthread=1)
    assert demos.tried == 3 and 1 <= demos.throws <= 3
    assert demos.observations.shape == (len(demos.actions), N_OBS)
    grid = {tuple(p) for p in pose_grid(DEMO_NEUTRAL_JOINTS)}
    assert {tuple(a) for a in demos.actions.astype(np.float32)} <= grid
    # a throw's demonstration holds one pose throughout
    assert len({tuple(a) for a in demos.actions}) <= demos.throws


def test_cloning_fits_the_actor_and_takes_the_demonstrations_statistics(twin: Twin) -> None:
    from stable_baselines3 import PPO

    demos = demonstrate(twin, load_config("rig"), 6, np.random.default_rng(1), nthread=1)
    assert demos.throws >= 2
    config = TrainConfig.load("rig").replace({"n_envs": 4, "net_arch": (32, 32),
                                              "action_levels": False})
    model = PPO("MlpPolicy", make_env("rig", config, 0), n_steps=16, batch_size=64,
                policy_kwargs={"net_arch": [32, 32]}, device="cpu", seed=0)
    normalize = model.get_vec_normalize_env()
    critic = [p.detach().clone() for p in model.policy.mlp_extractor.value_net.parameters()]

    def error() -> float:
        x = torch.as_tensor(normalize.normalize_obs(demos.observations), dtype=torch.float32)
        with torch.no_grad():
            mean = model.policy.action_net(model.policy.mlp_extractor.policy_net(x))
        return float(((mean.numpy() - demos.actions) ** 2).mean())

    before = error()
    final, _ = clone(model, demos, epochs=150)
    assert np.allclose(normalize.obs_rms.mean, demos.observations.mean(axis=0))
    assert final == pytest.approx(error(), rel=0.5)
    assert error() < 0.2 * before
    after = list(model.policy.mlp_extractor.value_net.parameters())
    assert all(torch.equal(a, b) for a, b in zip(critic, after, strict=True))


def test_the_planner_demonstrates_every_tick_of_its_episodes(twin: Twin) -> None:
    from sim.demonstrations import planner_demonstrations

    demos = planner_demonstrations(twin, load_config("rig"), 3, np.random.default_rng(2),
                                   nthread=1)
    assert demos.tried == 3 and 0 <= demos.throws <= 3
    assert demos.observations.shape == (len(demos.actions), N_OBS)
    assert len(demos.actions) >= 3  # at least one tick per episode
    assert np.abs(demos.actions).max() <= 1.0
    # Before the sphere flies there is nothing to dodge: the planner holds still.
    unseen = demos.observations[:, OBSERVATION_NAMES.index("sphere_visible")] < 0.5
    assert unseen.any() and not demos.actions[unseen].any()


def test_a_privileged_planner_labels_only_what_the_student_can_see(twin: Twin) -> None:
    """Under 80 ms of latency the planner sees the sphere four ticks before the student:
    those ticks are left out, so no pair asks for a dodge of a sphere the student cannot
    see, and the student's view lags the planner's."""
    from sim.demonstrations import planner_demonstrations
    from sim.perturbation import Randomization

    late = Randomization(latency_ms=(80.0, 80.0))
    demos = planner_demonstrations(twin, load_config("rig"), 3, np.random.default_rng(2),
                                   nthread=1, variation=late)
    plain = planner_demonstrations(twin, load_config("rig"), 3, np.random.default_rng(2),
                                   nthread=1)
    unseen = demos.observations[:, OBSERVATION_NAMES.index("sphere_visible")] < 0.5
    assert unseen.any() and not demos.actions[unseen].any()
    assert len(demos.actions) < len(plain.actions)  # the ticks before the student sees
