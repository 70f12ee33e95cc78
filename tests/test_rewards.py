"""The paper's rewards: Equation 1 as we read it, each term by hand, and the sum."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config import load_config
from sim.dodge import DodgeTask
from sim.env import DodgeEnv
from sim.rewards import REWARD_TERMS, RewardConfig, equation1, hit_reward, step_alphas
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
