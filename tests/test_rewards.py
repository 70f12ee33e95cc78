"""The paper's rewards: Equation 1 as we read it, each term by hand, and the sum."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.config import load_config
from sim.dodge import DODGED, HELD_POINTS, HIT, DodgeTask
from sim.env import DodgeEnv
from sim.geometry import held_clearance
from sim.rewards import (
    REWARD_TERMS,
    RewardConfig,
    equation1,
    held_clearance_potential,
    hit_cost,
    step_alphas,
)
from sim.step_outcome import OutcomeRules, step_outcome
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
    np.testing.assert_allclose(hit_cost(np.array([1, 3, 5]), 5, RewardConfig().hit_per_rank),
                               [-5, -3, -1])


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


def test_the_batched_step_prices_every_pose_as_the_reward_functions_do(rig: Twin) -> None:
    # The task's compiled step outcome against the plain functions, on random poses, with
    # near misses priced higher and hits on every part.
    rewards = RewardConfig(crouch_scale=2.0, near_miss_step_scale=3.0, hit_per_rank=1.5,
                           deviation_weight=0.002, held_clearance_discount=0.9)
    task = DodgeTask(rig, load_config("rig"), 1)
    rules = OutcomeRules.of(rig, task.bodies, rewards, task.reach_xy, 0.05)
    rng = np.random.default_rng(8)
    n, n_parts = 40, len(rig.shapes.names)
    poses = [rig.pose(rng.uniform(rig.desc.lower, rig.desc.upper)) for _ in range(n)]
    pose = type(poses[0])(*(np.stack([getattr(p, f) for p in poses]) for f in
                            ("part_centers", "part_rotations", "body_rotations", "com")))
    hit, hit_part = rng.random(n) < 0.5, rng.integers(n_parts, size=n)
    near_miss = rng.random(n) < 0.3
    sphere = (rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), np.full(n, 0.05))
    flying = rng.random(n) < 0.9
    before, reached = rng.uniform(-4, 1, n), rng.uniform(-4, 1, n)
    potential = before.copy()
    passed, fell, terms, reward = step_outcome(
        rules, pose, sphere, flying, rng.uniform(-0.1, 0.3, n), rng.uniform(-0.1, 0.1, n),
        hit, np.where(hit, hit_part, -1), near_miss, potential, reached)
    alphas = step_alphas(pose, task.bodies, rig.polygon, rewards)
    price = np.where(near_miss, 3.0, 1.0)
    for k, name in enumerate(("crouch", "torso", "neck", "com")):
        np.testing.assert_allclose(terms[:, k], equation1(alphas[name]) * price, rtol=1e-12)
    expected_hit = hit_cost(rig.shapes.vulnerability[hit_part],
                            rig.shapes.vulnerability.max(), rewards.hit_per_rank)
    np.testing.assert_allclose(terms[:, 4], np.where(hit, expected_hit, 0.0))
    np.testing.assert_array_equal(terms[:, 5], np.where(fell, rewards.fall, 0.0))
    np.testing.assert_array_equal(terms[:, 6], np.where(passed, rewards.dodge, 0.0))
    # The shaping potential is kept where the sphere still flies, 0 where the episode's
    # sphere is gone (passed, hit, fallen); the term is its change.
    going = flying & ~passed & ~hit & ~fell
    np.testing.assert_array_equal(potential, np.where(going, reached, 0.0))
    np.testing.assert_array_equal(terms[:, 8], 0.9 * potential - before)
    angles = sum(alphas[name] for name in ("crouch", "torso", "neck"))
    np.testing.assert_allclose(terms[:, 7], -0.002 * angles * price, rtol=1e-12)
    assert going.any() and (~going).any()
    assert not (passed & hit).any() and not (fell & hit).any() and fell.any()
    np.testing.assert_allclose(reward, terms.sum(axis=1), rtol=1e-12)


def test_the_held_clearance_shaping_sums_to_minus_the_launch_potential(rig: Twin) -> None:
    # Potential-based shaping: whatever the policy does, an episode's shaping terms,
    # discounted as the learner discounts, add up to minus the potential of the still body
    # against the throw at its launch, so it moves credit in time and never changes what
    # an episode is worth. Hits, dodges and falls all end with the potential at 0.
    base = load_config("rig")
    config = dataclasses.replace(base, rewards=dataclasses.replace(
        base.rewards, held_clearance_weight=20.0))
    n = 32
    task = DodgeTask(rig, config, n)
    task.reset(np.arange(n))
    rng = np.random.default_rng(3)

    def launch_potential(ids: np.ndarray) -> np.ndarray:
        gap = held_clearance(task.throw_pos[ids], task.throw_vel[ids], task.radius[ids],
                             rig.polygon.center, task.reach_xy,
                             (task.end_pose.part_centers[ids],
                              task.end_pose.part_rotations[ids]), rig.shapes, HELD_POINTS)
        return held_clearance_potential(gap, config.rewards)

    start = launch_potential(np.arange(n))
    assert (start < 0).any() and (start > 0).any()  # hits and near misses both drawn
    discounted, weight = np.zeros(n), np.ones(n)
    ended: set[int] = set()
    for _ in range(200):
        result = task.step(rng.uniform(-1, 1, (n, 7)))
        discounted += weight * result.terms["held_clearance"]
        weight *= config.rewards.held_clearance_discount
        done = np.nonzero(result.terminated)[0]
        np.testing.assert_allclose(discounted[done], -start[done], atol=1e-9)
        ended |= set(result.outcome[done].tolist())
        finished = np.nonzero(result.terminated | result.truncated)[0]
        if len(finished):
            task.reset(finished)
            start[finished] = launch_potential(finished)
            discounted[finished], weight[finished] = 0.0, 1.0
    assert {DODGED, HIT} <= ended
