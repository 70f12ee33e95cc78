"""``DodgeVecEnv``: the dodge task as an SB3 ``VecEnv`` over one ``mujoco.batch.Batch``.

All simulations step in one native call (on ``nthread`` threads) and the task's numpy code
runs once for the whole batch, which is what makes training fast on a small CPU. The
semantics are the single env's (``sim.env.DodgeEnv``): environment i seeded ``s + i``
replays ``DodgeEnv`` seeded ``s + i``. Finished episodes reset automatically; their last
observation is in ``info["terminal_observation"]`` and a truncation is flagged by
``info["TimeLimit.truncated"]``, as SB3 expects; ``info["episode_terms"]`` holds the
episode's sum of each reward term. With ``levels`` the actions are level indices
(``sim.action_levels``, a ``MultiDiscrete`` space) instead of values in [-1, 1].
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from sim.action_levels import COUNTS, level_values
from sim.actions import ACTION_NAMES
from sim.config import DodgeConfig, load_config
from sim.dodge import DodgeTask
from sim.env import step_info
from sim.observation import N_OBS
from sim.perturbation import Perturbation, Randomization
from sim.twin import Twin


class DodgeVecEnv(VecEnv):
    """``num_envs`` dodge episodes stepped as one batch."""

    render_mode = None

    def __init__(self, num_envs: int, description: str = "rig",
                 config: DodgeConfig | str | None = None, nthread: int = 2,
                 seed: int = 0, variation: Perturbation | Randomization | None = None,
                 levels: bool = False) -> None:
        self.twin = Twin(description)
        if config is None or isinstance(config, str):
            config = load_config(config or self.twin.desc.name)
        self.config = config
        self.task = DodgeTask(self.twin, config, num_envs, nthread=nthread, variation=variation)
        observation_space = gym.spaces.Box(-np.inf, np.inf, (N_OBS,), np.float32)
        action_space: gym.Space[Any] = (
            gym.spaces.MultiDiscrete(list(COUNTS)) if levels
            else gym.spaces.Box(-1.0, 1.0, (len(ACTION_NAMES),), np.float32))
        self.levels = levels
        super().__init__(num_envs, observation_space, action_space)
        self._seed = seed
        self._actions = np.zeros((num_envs, len(ACTION_NAMES)))

    def reset(self) -> VecEnvObs:
        seeds = self._seeds if self._seeds and self._seeds[0] is not None else None
        base = self._seed if seeds is None else int(seeds[0])  # type: ignore[arg-type]
        self.task.seed([base + i for i in range(self.num_envs)])
        self._reset_seeds()
        return self.task.reset(np.arange(self.num_envs))

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = (level_values(actions) if self.levels
                         else np.asarray(actions, dtype=float))

    def step_wait(self) -> VecEnvStepReturn:
        result = self.task.step(self._actions)
        done = result.terminated | result.truncated
        obs = result.obs
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        finished = np.nonzero(done)[0]
        for i in finished:
            info = step_info(result, int(i), self.twin)
            info["terminal_observation"] = obs[i].copy()
            info["TimeLimit.truncated"] = bool(result.truncated[i] and not result.terminated[i])
            info["episode_terms"] = {k: float(v[i]) for k, v in self.task.episode_terms.items()}
            infos[i] = info
        if len(finished):
            obs = obs.copy()
            obs[finished] = self.task.reset(finished)
        return obs, result.reward.astype(np.float32), done, infos

    def close(self) -> None:
        """Nothing to release: the batch is freed with the object."""

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        return [getattr(self, method_name)(*method_args, **method_kwargs)
                for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _indices(self, indices: int | Iterable[int] | None) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)
