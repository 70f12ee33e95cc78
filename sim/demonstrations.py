"""Held-pose demonstrations, and cloning them into a PPO policy before it trains.

A shoulder throw from the shoulder's own side is dodged only by a full waist pitch, mostly
with a crouch, started at the launch; PPO alone rarely finds that manoeuvre, but holding
the right extreme pose from the launch finds it for most such throws that can be dodged at
all (``tools/dodge_ceiling.py``). So before PPO trains, each of a number of training
throws is run against every pose of a grid in one batch, and the dodging pose with the
best return (the cheapest in the step rewards) is that throw's demonstration: the
observations before each step of its episode and the held action. The observation
normalisation starts from the demonstrations' statistics and the actor's mean is fitted to
them (mean squared error); PPO then trains from there. Figures: hil/policies/MODEL_CARD.md.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm import tqdm

from sim.action_levels import COUNTS, is_level_policy, nearest_levels
from sim.actions import ACTION_NAMES
from sim.config import DodgeConfig
from sim.dodge import DODGED, DodgeTask
from sim.observation import N_OBS, OBSERVATION_NAMES
from sim.perturbation import Randomization
from sim.progress import ProgressLines
from sim.throws import Throw, ThrowSampler
from sim.twin import Twin

if TYPE_CHECKING:
    from sim.planner import PlannerPolicy

DEMO_NEUTRAL_JOINTS = ("neck_yaw", "neck_roll")
"""Joints the demonstrations' grid leaves at neutral (they move no part out of a path
that the other joints do not): 2 x 3^4 = 162 poses."""
PLANNER_BATCH = 128
"""Throws the planner is recorded on at once (one batch of the twin)."""
VISIBLE = OBSERVATION_NAMES.index("sphere_visible")
CLONE_BATCH = 512
"""Observation-action pairs per cloning step."""
CLONE_LEARNING_RATE = 1e-3
"""Adam step size of the cloning (PPO's own optimizer is left untouched)."""


def pose_grid(neutral: tuple[str, ...]) -> np.ndarray:
    """Return held actions (n_poses, 7): the crouch off (0) or full (1), the joints in
    ``neutral`` at 0, every other at -1, 0 or 1 (its lower limit, neutral, upper limit)."""
    levels = [(0.0, 1.0) if name == "crouch" else (0.0,) if name in neutral else
              (-1.0, 0.0, 1.0) for name in ACTION_NAMES]
    return np.array(list(itertools.product(*levels)), dtype=np.float32)


def judged_at_the_pass(config: DodgeConfig) -> DodgeConfig:
    """Return ``config`` with no settling after a pass: a held pose is judged there."""
    return dataclasses.replace(config, episode=dataclasses.replace(config.episode,
                                                                   settle_s=0.0))


@dataclass
class HeldRun:
    """One throw run against every pose of a grid, held from the launch.

    ``dodged`` (n_poses,) bool: the pose dodged without a fall; ``returns`` (n_poses,): the
    episode's summed reward; ``lengths`` (n_poses,): its control steps; ``observations``
    (steps, n_poses, N_OBS): the observation before each step (rows past a pose's length
    are not its episode's).
    """

    dodged: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    observations: np.ndarray


def hold_poses(task: DodgeTask, throw: Throw, poses: np.ndarray) -> HeldRun:
    """Run ``throw`` against each of ``poses`` (n_poses, 7), one simulation per pose.

    ``task`` has one simulation per pose (``task.n == len(poses)``).
    """
    n = len(poses)
    obs = task.reset(np.arange(n), [throw] * n)
    dodged = np.zeros(n, dtype=bool)
    running = np.ones(n, dtype=bool)
    returns = np.zeros(n)
    lengths = np.zeros(n, dtype=int)
    observations = []
    while running.any():
        observations.append(obs)
        result = task.step(poses)
        returns += np.where(running, result.reward, 0.0)
        ended = running & (result.terminated | result.truncated)
        dodged |= ended & (result.outcome == DODGED)
        lengths[ended] = len(observations)
        running &= ~ended
        obs = result.obs
    return HeldRun(dodged, returns, lengths, np.stack(observations))


@dataclass
class Demonstrations:
    """Observation-action pairs from a teacher: ``observations`` (m, N_OBS) raw,
    ``actions`` (m, 7); ``throws`` demonstrated of ``tried``."""

    observations: np.ndarray
    actions: np.ndarray
    throws: int
    tried: int

    def joined(self, other: Demonstrations) -> Demonstrations:
        """Return these pairs and ``other``'s together."""
        return Demonstrations(np.concatenate([self.observations, other.observations]),
                              np.concatenate([self.actions, other.actions]),
                              self.throws + other.throws, self.tried + other.tried)


def demonstrate(twin: Twin, config: DodgeConfig, count: int, rng: np.random.Generator,
                nthread: int = 2) -> Demonstrations:
    """Draw ``count`` training throws from ``rng`` and demonstrate each a held pose dodges.

    Throws no pose of the grid dodges give no demonstration.
    """
    poses = pose_grid(DEMO_NEUTRAL_JOINTS)
    task = DodgeTask(twin, judged_at_the_pass(config), len(poses), nthread=nthread)
    observations = [np.zeros((0, N_OBS), dtype=np.float32)]  # the observations' dtype
    actions = [np.zeros((0, len(ACTION_NAMES)), dtype=np.float32)]
    shown = 0
    lines = ProgressLines("demonstrations", count, "throw")
    for k, throw in enumerate(tqdm(task.sampler.sample_many(rng, count), desc="demonstrations",
                                   unit="throw", disable=None)):
        lines.update(k)
        run = hold_poses(task, throw, poses)
        if not run.dodged.any():
            continue
        best = int(np.argmax(np.where(run.dodged, run.returns, -np.inf)))
        steps = run.lengths[best]
        # A copy: a view would keep the whole run's observations of every pose alive.
        observations.append(run.observations[:steps, best].copy())
        actions.append(np.repeat(poses[best][None], steps, axis=0))
        shown += 1
    return Demonstrations(np.concatenate(observations), np.concatenate(actions), shown, count)


def planner_demonstrations(twin: Twin, config: DodgeConfig, count: int,
                           rng: np.random.Generator, nthread: int = 2,
                           student: Callable[[np.ndarray], np.ndarray] | None = None,
                           planner: PlannerPolicy | None = None,
                           variation: Randomization | None = None) -> Demonstrations:
    """Draw ``count`` training throws from ``rng`` and record the planner on each.

    The planner (``sim.planner``) is the model-based reference: it steers, tick by tick,
    to the cheapest pose that clears the predicted path, stays still for a sphere that
    would miss, and lets go once the sphere has passed. Every tick of every episode is a
    pair, the ones it does not dodge too (its best effort, where no pose clears).

    With a ``student`` (raw observations (n, N_OBS) to actions (n, 7)) the student drives
    and the planner only labels what it would do in the student's states (DAgger: the
    student then learns to recover from its own mistakes, which the planner's own
    episodes never show). ``throws`` then counts the student's dodges. ``planner``
    reuses one already built (building its candidates takes seconds).

    With a ``variation`` (training's randomisation, drawn per episode from ``rng``) the
    servos and the sphere as seen change as in training; the planner is then a privileged
    teacher: it sees the sphere as it is, the student as the tracker would. Ticks where
    the planner sees a sphere that the student does not yet are left out (the body holds
    neutral then whatever the action).
    """
    if planner is None:
        from sim.planner import PlannerPolicy  # builds its candidates: imported when asked

        planner = PlannerPolicy(twin)
    still = twin.still_pose
    sampler = ThrowSampler(config.throws, twin.shapes, (still.part_centers, still.part_rotations))
    throws = sampler.sample_many(rng, count)
    observations = [np.zeros((0, N_OBS), dtype=np.float32)]
    actions = [np.zeros((0, len(ACTION_NAMES)), dtype=np.float32)]
    dodged = 0
    lines = ProgressLines("planner demonstrations", count, "throw")
    with tqdm(total=count, desc="planner demonstrations", unit="throw", disable=None) as bar:
        for start in range(0, count, PLANNER_BATCH):
            chunk = throws[start:start + PLANNER_BATCH]
            task = DodgeTask(twin, config, len(chunk), nthread=nthread, variation=variation)
            task.seed([int(s) for s in rng.integers(2**31, size=len(chunk))])
            obs = task.reset(np.arange(len(chunk)), list(chunk))
            running = np.ones(len(chunk), dtype=bool)
            while running.any():
                seen = task.true_observation() if task.seen.active else obs
                action = planner(seen)
                kept = running & ((obs[:, VISIBLE] > 0.5) | (seen[:, VISIBLE] < 0.5))
                observations.append(obs[kept])
                actions.append(action[kept])
                result = task.step(action if student is None else student(obs))
                ended = running & (result.terminated | result.truncated)
                dodged += int((ended & (result.outcome == DODGED)).sum())
                running &= ~ended
                obs = result.obs
            bar.update(len(chunk))
            lines.update(start + len(chunk))
    return Demonstrations(np.concatenate(observations), np.concatenate(actions), dodged,
                          len(throws))


class Cloning:
    """Fits the actor of SB3 PPO ``model`` to ``demos`` (its mean by squared error, or with
    level actions its choices by cross-entropy), a minibatch at a time, with its own Adam
    (PPO's optimizer, the critic and the log std are left as they are).

    Each minibatch is normalised with the model's ``VecNormalize`` statistics of the
    moment, so cloning can go on between PPO's updates while those statistics move.
    Uses torch's global generator (seeded by PPO) to draw the pairs.
    """

    def __init__(self, model: Any, demos: Demonstrations) -> None:
        import torch

        self.normalize = model.get_vec_normalize_env()
        self.observations = demos.observations
        self.levels = is_level_policy(model)
        self.actions = (torch.as_tensor(nearest_levels(demos.actions)) if self.levels
                        else torch.as_tensor(demos.actions, dtype=torch.float32))
        policy = model.policy
        self.actor = torch.nn.Sequential(policy.mlp_extractor.policy_net, policy.action_net)
        self.optimizer = torch.optim.Adam(self.actor.parameters(), lr=CLONE_LEARNING_RATE)

    def fit(self, rows: Any) -> float:
        """Take one gradient step on the pairs ``rows`` (a torch index); return its loss:
        the MSE of the actions, or with levels the summed cross-entropy of the actions'
        level choices (the actor's output is then their logits, one block per action)."""
        import torch
        from torch.nn.functional import cross_entropy, mse_loss

        x = torch.as_tensor(self.normalize.normalize_obs(self.observations[rows.numpy()]),
                            dtype=torch.float32)
        out, target = self.actor(x), self.actions[rows]
        if self.levels:
            blocks = out.split(list(COUNTS), dim=1)
            loss = sum((cross_entropy(logits, target[:, k]) for k, logits in enumerate(blocks)),
                       torch.zeros(()))
        else:
            loss = mse_loss(out, target)
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return float(loss.item())

    def epoch(self) -> float:
        """Pass once over every pair in a random order; return the pass's mean loss."""
        import torch

        total = 0.0
        for rows in torch.randperm(len(self.actions)).split(CLONE_BATCH):
            total += self.fit(rows) * len(rows)
        return total / len(self.actions)

    def minibatches(self, count: int) -> None:
        """Take ``count`` steps on minibatches drawn with replacement."""
        import torch

        for _ in range(count):
            self.fit(torch.randint(len(self.actions), (CLONE_BATCH,)))


def clone(model: Any, demos: Demonstrations, epochs: int) -> tuple[float, Cloning | None]:
    """Fit the actor of SB3 PPO ``model`` to ``demos`` for ``epochs`` passes; return the
    last pass's loss (``Cloning.fit``) and the ``Cloning`` (None: no pairs), which can go
    on fitting.

    The model's ``VecNormalize`` statistics are set to the demonstrations' first, so that
    the actor learns on the observations as PPO will normalise them.
    """
    if not len(demos.observations):
        return float("nan"), None
    stats = model.get_vec_normalize_env().obs_rms
    stats.mean = demos.observations.mean(axis=0)
    stats.var = demos.observations.var(axis=0)
    stats.count = float(len(demos.observations))
    cloning = Cloning(model, demos)
    loss = float("nan")
    desc = f"cloning {len(demos.actions):,} pairs"
    lines = ProgressLines(desc, epochs, "epoch")
    with tqdm(total=epochs, desc=desc, unit="epoch", disable=None) as bar:
        for k in range(epochs):
            loss = cloning.epoch()
            bar.set_postfix(loss=f"{loss:.4f}", refresh=False)
            bar.update()
            lines.update(k + 1, f"loss {loss:.4f}")
    return loss, cloning
