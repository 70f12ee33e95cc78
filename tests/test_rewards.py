"""The paper's rewards: Equation 1 as we read it, each term by hand, and the sum."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.config import load_config
from sim.dodge import DodgeTask
from sim.env import DodgeEnv
from sim.rewards import (
    REWARD_TERMS,
    RewardConfig,
    equation1,
    flight_clearance,
    hit_reward,
    neutral_reward,
    step_alphas,
)
from sim.twin import Twin


def test_equation1_reading() -> None:
    np.testing.assert_allclose(equation1(np.array([0.0, 100.0, 50.0])),
                               [0.0, -math.e / 100, -math.exp(0.5) / 100])


def _alphas(twin: Twin, q: np.ndarray) -> dict[str, float]:
    task = DodgeTask(twin, load_config(twin.desc.name), 1)
    alphas = step_alphas(twin.pose(q), task.bodies, twin.polygon, RewardConfig())
    return {k: float(v) for k, v in alphas.items()}


def test_neutral_pose_costs_only_the_com_offset(rig: Twin) -> None:
    alphas = _alphas(rig, np.zeros(12))
    assert alphas["crouch"] == pytest.approx(0.0, abs=1e-9)
    assert alphas["torso"] == pytest.approx(0.0, abs=1e-6)
    assert alphas["neck"] == pytest.approx(0.0, abs=1e-6)
    com = rig.pose(np.zeros(12)).com
    expected_cm = 100 * np.linalg.norm(com[:2] - rig.polygon.center)
    assert alphas["com"] == pytest.approx(expected_cm)


def test_hand_computed_alphas(rig: Twin) -> None:
    q = rig.desc.crouch_pose.copy()           # full crouch: each thigh tilts back by 50 deg
    q[rig.desc.joint_names.index("waist_pitch")] = math.radians(20)
    q[rig.desc.joint_names.index("neck_yaw")] = math.radians(30)
    alphas = _alphas(rig, q)
    assert alphas["crouch"] == pytest.approx(3 * (50 + 50), rel=1e-6)
    assert alphas["torso"] == pytest.approx(20, rel=1e-6)
    assert alphas["neck"] == pytest.approx(0.5 * 30, rel=1e-6)


def test_hit_penalty_follows_vulnerability() -> None:
    np.testing.assert_allclose(hit_reward(np.array([1, 3, 5]), 5, RewardConfig()), [-5, -3, -1])


def test_reward_is_the_sum_of_its_terms_every_step() -> None:
    env = DodgeEnv("rig")
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    seen_terminal = False
    for _ in range(400):
        _, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 7))
        assert reward == pytest.approx(sum(info[f"reward_{t}"] for t in REWARD_TERMS))
        if terminated or truncated:
            seen_terminal |= info["reward_hit"] != 0 or info["reward_dodge"] != 0 or (
                info["reward_fall"] != 0)
            env.reset()
    assert seen_terminal


@pytest.mark.parametrize("height_m, expected_m, tolerance_m",
                         [(1.04, 0.03, 0.005), (0.89, -0.12 + 0.013, 0.014)])
def test_flight_clearance_of_a_throw_over_and_through_the_head(
        rig: Twin, height_m: float, expected_m: float, tolerance_m: float) -> None:
    # From 1 m to the left at 5 m/s, at the top of its arc when it passes the head (centre
    # 0.89 m, radius 7 cm): 3 cm over it, or straight through its centre (-12 cm; samples
    # 5.2 cm apart may miss the centre by up to 2.6 cm, so -12 to -9.4 cm).
    pose = rig.still_pose
    t_pass = 0.2
    start = np.array([[0.0, 1.0, height_m - 0.5 * 9.81 * t_pass**2]])
    velocity = np.array([[0.0, -5.0, 9.81 * t_pass]])
    clearance = flight_clearance(pose.part_centers[None], pose.part_rotations[None], start,
                                 velocity, np.array([0.05]), np.array([t_pass]), rig.shapes)
    assert clearance[0] == pytest.approx(expected_m, abs=tolerance_m)


def test_clearance_shaping_sums_to_zero_over_each_episode(rig: Twin) -> None:
    config = load_config("rig")
    config = dataclasses.replace(
        config, rewards=dataclasses.replace(config.rewards, clearance_per_m=20.0))
    n = 16
    task = DodgeTask(rig, config, n)
    task.seed(list(range(n)))
    task.reset(np.arange(n))
    rng = np.random.default_rng(1)
    total, largest = np.zeros(n), np.zeros(n)
    running = np.ones(n, dtype=bool)
    while running.any():
        result = task.step(rng.uniform(-1, 1, (n, 7)))
        shaping = np.where(running, result.terms["clearance"], 0.0)
        total += shaping
        largest = np.maximum(largest, np.abs(shaping))
        running &= ~(result.terminated | result.truncated)
    timed_out = task.step_count >= task.max_steps
    np.testing.assert_allclose(total[~timed_out], 0.0, atol=1e-9)
    assert (largest > 0.1).all()  # it did pay and charge along the way


def test_neutral_term_charges_the_farthest_joint_only_with_no_sphere_in_flight() -> None:
    config = RewardConfig(neutral_per_rad=0.5)
    neutral = np.array([0.0, 0.1, 0.0])
    q = np.array([[0.2, 0.1, -0.3], [0.2, 0.1, -0.3], [0.0, 0.1, 0.0]])
    reward = neutral_reward(q, neutral, np.array([False, True, False]), config)
    np.testing.assert_allclose(reward, [-0.15, 0.0, 0.0])
