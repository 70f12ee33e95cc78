"""Actions chosen among levels: a categorical choice per action instead of a Gaussian.

A dodge is a choice among a few whole manoeuvres (lean left or right, pitch, crouch or
not), and where two throws call for opposite ones the right action jumps. A Gaussian
policy fitted to such choices (by PPO or by cloning the planner) averages them near the
jump, to a pose that dodges neither way: cloned from the same 131k planner labels, a
regressor of the same size dodged 25.7% of the development throws and a per-action
classifier 37.3% (hil/policies/MODEL_CARD.md). So a policy may instead pick, per action,
one of ``LEVELS`` (an SB3 ``MultiDiscrete`` space; PPO then trains a categorical policy);
the servos' own profile (``sim.actions.step_setpoints``) still makes the motion smooth.

The levels include the half-way values so that a small dodge stays small: the planner
uses only the ends and neutral, but PPO's effort terms can prefer less.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim.actions import ACTION_NAMES

LEVELS: tuple[tuple[float, ...], ...] = tuple(
    (0.0, 0.5, 1.0) if name == "crouch" else (-1.0, -0.5, 0.0, 0.5, 1.0)
    for name in ACTION_NAMES)
"""Values each action (in ``ACTION_NAMES`` order) can take: the crouch 0..1, the others
from their lower limit (-1) through neutral (0) to their upper limit (1)."""
COUNTS = tuple(len(values) for values in LEVELS)
"""Number of levels of each action (the ``MultiDiscrete`` space's ``nvec``)."""


def is_level_policy(model: Any) -> bool:
    """Return whether SB3 ``model`` picks levels (a ``MultiDiscrete`` action space)."""
    from gymnasium.spaces import MultiDiscrete

    return isinstance(model.action_space, MultiDiscrete)


def level_values(indices: np.ndarray) -> np.ndarray:
    """Return actions (..., 7) float32 for level indices (..., 7) (each < its count)."""
    indices = np.asarray(indices, dtype=int)
    return np.stack([np.asarray(values, dtype=np.float32)[indices[..., k]]
                     for k, values in enumerate(LEVELS)], axis=-1)


def nearest_levels(actions: np.ndarray) -> np.ndarray:
    """Return the level indices (..., 7) int64 nearest to actions (..., 7)."""
    actions = np.asarray(actions, dtype=float)
    return np.stack([np.abs(actions[..., k, None] - np.asarray(values)).argmin(axis=-1)
                     for k, values in enumerate(LEVELS)], axis=-1)
