"""The batched task's compiled observation against the runtime's own functions."""

from __future__ import annotations

import numpy as np

from sim.observation import SphereState, observe, sphere_clearance
from sim.perturbation import Randomization
from sim.vec_env import DodgeVecEnv


def test_the_batched_observation_is_the_runtimes_bit_for_bit() -> None:
    # Spheres in flight, seen late and noisy (the randomised tracker), bodies moving: every
    # observation, pose and gap the task computes in one compiled pass equals what
    # Twin.pose_of, sphere_clearance and observe give on the same MuJoCo arrays.
    env = DodgeVecEnv(16, seed=3, variation=Randomization(latency_ms=(0, 60),
                                                          tracker_hz=(30, 120),
                                                          tracker_noise_mm=(0, 20)))
    env.reset()
    task, twin = env.task, env.twin
    rng = np.random.default_rng(0)
    compared = 0
    for _ in range(60):
        env.step(rng.uniform(-1, 1, (16, 7)))
        obs, pose, nearest = task._observe()
        reference = twin.pose_of(task.geom_xpos, task.geom_xmat, task.xmat, task.subtree_com)
        for field in ("part_centers", "part_rotations", "body_rotations", "com"):
            np.testing.assert_array_equal(getattr(pose, field), getattr(reference, field))
        qa = twin.ball_qpos
        true_gaps = sphere_clearance(reference, task.qpos[:, qa:qa + 3], task.radius,
                                     twin.shapes)
        np.testing.assert_array_equal(nearest, true_gaps.min(axis=1))
        seen = SphereState(task.seen.seen_pos, task.seen.seen_vel, task.radius,
                           task.seen.seen_vis)
        seen_gaps = sphere_clearance(reference, seen.position, task.radius, twin.shapes)
        expected = observe(task.qpos[:, twin.joint_qpos], task.qvel[:, twin.joint_dof],
                           reference, seen, seen_gaps, twin.actions, twin.polygon,
                           task.neutral_com_z)
        np.testing.assert_array_equal(obs, expected)
        compared += int(seen.visible.sum())
    assert compared > 100  # many of those observations hold a sphere
