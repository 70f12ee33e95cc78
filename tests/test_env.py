"""The gymnasium env and the batched SB3 vector env: checkers, determinism, agreement."""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sim  # noqa: F401  (registers hil/Dodge-v0)
from sim.env import DodgeEnv
from sim.observation import N_OBS, OBSERVATION_NAMES
from sim.throws import Throw
from sim.twin import Twin
from sim.vec_env import DodgeVecEnv


def test_registered_env_steps_the_twin_through_a_thrown_sphere() -> None:
    env = gymnasium.make("hil/Dodge-v0", description="human")
    obs, info = env.reset(seed=0)
    assert obs.shape == (N_OBS,) and isinstance(info["throw"], Throw)
    for _ in range(200):
        obs, _, terminated, truncated, info = env.step(np.zeros(7, dtype=np.float32))
        if terminated or truncated:
            break
    assert info["outcome"] == "hit"  # a still body is hit


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_gymnasium_and_sb3_checkers_pass() -> None:
    check_env(DodgeEnv(), skip_render_check=True)
    sb3_check_env(DodgeEnv())


def test_observation_names_match_the_space() -> None:
    assert len(OBSERVATION_NAMES) == N_OBS == len(set(OBSERVATION_NAMES))
    assert DodgeEnv().observation_space.shape == (N_OBS,)


def _rollout(env: DodgeEnv, seed: int, actions: np.ndarray) -> list[tuple]:
    obs, _ = env.reset(seed=seed)
    out = [(obs,)]
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        out.append((obs, r, te, tr, info["outcome"]))
        if te or tr:
            obs, _ = env.reset()
            out.append((obs,))
    return out


def test_same_seed_same_trajectory() -> None:
    actions = np.random.default_rng(1).uniform(-1, 1, (120, 7))
    a = _rollout(DodgeEnv(), 11, actions)
    b = _rollout(DodgeEnv(), 11, actions)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]


def test_batched_env_replays_single_envs() -> None:
    """Env i of a vector env seeded s behaves exactly as DodgeEnv seeded s + i."""
    n, seed, steps = 3, 40, 90
    actions = np.random.default_rng(2).uniform(-1, 1, (steps, n, 7))
    vec = DodgeVecEnv(n, seed=seed, nthread=1)
    vec_obs = [vec.reset()]
    vec_rew, vec_done, terminal = [], [], {}
    for k in range(steps):
        obs, rew, done, infos = vec.step(actions[k])
        vec_obs.append(obs)
        vec_rew.append(rew)
        vec_done.append(done)
        for i, info in enumerate(infos):
            if "terminal_observation" in info:
                terminal[(k, i)] = info["terminal_observation"]
    assert terminal, "some episodes should end within the rollout"
    for i in range(n):
        env = DodgeEnv()
        obs, _ = env.reset(seed=seed + i)
        np.testing.assert_allclose(obs, vec_obs[0][i], atol=1e-6)
        for k in range(steps):
            obs, rew, te, tr, _ = env.step(actions[k, i])
            assert rew == pytest.approx(vec_rew[k][i], abs=1e-5)
            assert (te or tr) == vec_done[k][i]
            if te or tr:
                np.testing.assert_allclose(obs, terminal[(k, i)], atol=1e-6)
                obs, _ = env.reset()
            np.testing.assert_allclose(obs, vec_obs[k + 1][i], atol=1e-6)


def test_given_throw_is_used() -> None:
    env = DodgeEnv()
    throw = Throw((2.5, 0.0, 0.9), (-5.0, 0.0, 2.4), 0.05)
    _, info = env.reset(seed=0, options={"throw": throw})
    assert info["throw"] == throw


def test_rgb_array_render() -> None:
    env = DodgeEnv(render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    for _ in range(15):
        env.step(np.zeros(7))
    frame = env.render()
    assert frame is not None and frame.shape == (120, 160, 3)
    assert frame.std() > 5  # a scene, not a blank image
    env.close()


def test_bad_task_config_names_file_and_field(tmp_path) -> None:
    import yaml

    from sim.config import CONFIG_DIR, ConfigError, load_config

    raw = yaml.safe_load((CONFIG_DIR / "env_rig.yaml").read_text())
    raw["throws"]["speed_m_s"] = [6.0, 4.0]
    path = tmp_path / "env.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match=r"env\.yaml: throws\.speed_m_s: need finite min <= max"):
        load_config(path)
    raw["throws"]["speed_m_s"] = [4.0, 6.0]
    raw["rewards"]["dodge_bonus"] = 3
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match=r"rewards\.dodge_bonus: unknown field"):
        load_config(path)


def test_body_holds_neutral_while_no_sphere_flies() -> None:
    # A policy that leans fully all the time moves only while the sphere is in flight: the
    # body is at neutral until the launch and goes back once the sphere has passed.
    from sim.config import load_config
    from sim.dodge import DODGED, DodgeTask
    from sim.twin import Twin

    twin = Twin("rig")
    config = load_config("rig")
    config = dataclasses.replace(config, episode=dataclasses.replace(
        config.episode, launch_delay_s=(0.3, 0.3), settle_s=1.5, time_limit_s=4.0))
    task = DodgeTask(twin, config, 1)
    task.reset(np.arange(1), [Throw((0.0, 3.0, 0.7), (0.0, -5.0, 1.5), 0.05)])
    lean = np.zeros((1, 7))
    lean[:, 3] = 1.0  # waist roll to its limit
    roll = twin.desc.joint_names.index("waist_roll")
    angles, flying = [], []
    for _ in range(task.max_steps):
        flying.append(bool(task._flying()[0]))
        result = task.step(lean)
        angles.append(float(task.qpos[0, twin.joint_qpos[roll]]))
        if result.terminated[0] or result.truncated[0]:
            break
    angles_arr, flying_arr = np.array(angles), np.array(flying)
    assert result.outcome[0] == DODGED
    assert np.abs(angles_arr[:14]).max() < 0.01           # before the launch (15 steps)
    assert angles_arr[flying_arr].max() > 0.5              # leaning while it flies
    assert abs(angles_arr[-1] - twin.still_q[roll]) < 0.01  # back after the pass


def test_a_sphere_that_ends_a_step_touching_a_part_has_hit_it(
        rig: Twin, monkeypatch: pytest.MonkeyPatch) -> None:
    import sim.dodge
    from sim.config import load_config
    from sim.dodge import OUTCOMES, DodgeTask
    from sim.evaluate import eval_config
    from sim.geometry import GRAVITY

    # The swept path test blind (as when a graze passes its samples a fraction of a
    # millimetre outside): what MuJoCo did to the sphere must tell the touch, its path bent
    # off the head or the sphere ending a step on it.
    monkeypatch.setattr(sim.dodge, "swept_contact", lambda position, *args: (
        np.zeros(len(position), dtype=bool), np.full(len(position), -1),
        np.full(len(position), np.inf)))
    head = rig.still_pose.part_centers[rig.part_index("head")]
    start, flight = head + np.array([2.0, 0.0, 0.0]), 0.4
    velocity = (head - start - 0.5 * GRAVITY * flight**2) / flight
    task = DodgeTask(rig, eval_config(load_config("rig")), 1, nthread=1)
    task.reset(np.arange(1), [Throw(tuple(start), tuple(velocity), 0.05, "head", "front")])
    still = np.zeros((1, 7), dtype=np.float32)
    for _ in range(task.max_steps):
        result = task.step(still)
        if result.terminated[0] or result.truncated[0]:
            break
    assert OUTCOMES[result.outcome[0]] == "hit"
    assert rig.shapes.names[result.hit_part[0]] == "head"
