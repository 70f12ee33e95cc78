"""The policy's actions and how they become joint targets.

Actions are 7 numbers in [-1, 1]:

=====  ============  =====================================================================
index  name          joint targets
=====  ============  =====================================================================
0      crouch        ``max(a, 0) * crouch_pose``: hips, knees and ankles of both legs move
                     together so the pelvis goes straight down; ``a <= 0`` stands
1-3    waist yaw,    the waist joint: ``a * upper`` for ``a > 0``, ``-a * lower`` below, so
       pitch, roll   0 is the neutral pose and +-1 the joint limits
4-6    neck yaw,     the neck joints, mapped likewise
       pitch, roll
=====  ============  =====================================================================

The paper's spherical waist and neck take an axis and an angle; the rig realises each with
three servos (yaw, pitch, roll), so three angles replace the axis-angle pair here.

While no sphere is seen the body holds the neutral pose whatever the policy says
(``hold_neutral``): in training, in evaluation and on the rig. A policy is a dodge
controller; trained policies otherwise waited in a turned "ready" pose before the throw and
stayed leaned after it (a return-to-neutral reward of 0.1/rad did not bring them back
within 20 deg in 6M steps).

``step_setpoints`` moves servo setpoints toward targets at each joint's speed limit and
keeps the crouch coordinated: all leg joints are slowed by the same factor, so the legs
stay in the straight-down crouch even when one joint limits the speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.description import Description

UPPER_JOINTS = ("waist_yaw", "waist_pitch", "waist_roll", "neck_yaw", "neck_pitch", "neck_roll")
ACTION_NAMES = ("crouch", *UPPER_JOINTS)


@dataclass(frozen=True)
class ActionMap:
    """Maps actions (..., 7) to joint targets (..., n_joints) rad for one description.

    ``crouch_pose`` (n,) rad; ``upper_index`` (6,) canonical indices of the waist and neck
    joints; ``lower``/``upper`` (n,) rad joint limits; ``max_speed`` (n,) rad/s.
    """

    crouch_pose: np.ndarray
    crouch_index: np.ndarray
    upper_index: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    max_speed: np.ndarray

    @classmethod
    def from_description(cls, desc: Description) -> ActionMap:
        return cls(
            crouch_pose=np.array(desc.crouch_pose),
            crouch_index=np.nonzero(desc.crouch_pose)[0],
            upper_index=np.array([desc.joint_names.index(n) for n in UPPER_JOINTS]),
            lower=desc.lower, upper=desc.upper, max_speed=desc.max_speed,
        )

    @property
    def n_joints(self) -> int:
        return len(self.lower)

    def targets(self, action: np.ndarray) -> np.ndarray:
        """Return joint targets (..., n_joints) rad for actions (..., 7), clipped to [-1, 1]."""
        a = np.clip(np.nan_to_num(np.asarray(action, dtype=float), nan=0.0), -1.0, 1.0)
        crouch = np.clip(a[..., :1], 0.0, 1.0)
        out = crouch * self.crouch_pose
        upper = a[..., 1:]
        idx = self.upper_index
        out[..., idx] = np.where(upper > 0, upper * self.upper[idx], -upper * self.lower[idx])
        return out

    def crouch_amount(self, q: np.ndarray) -> np.ndarray:
        """Return the crouch (...,) in [0, 1] of joint positions q (..., n): a projection."""
        pose = self.crouch_pose
        return np.clip((q @ pose) / (pose @ pose), 0.0, 1.0)

    def hold_neutral(self, targets: np.ndarray, sphere_seen: np.ndarray) -> np.ndarray:
        """Return ``targets`` (..., n) rad, the neutral pose (0) where ``sphere_seen`` (...,)
        is False."""
        return np.where(np.asarray(sphere_seen, dtype=bool)[..., None], targets, 0.0)

    def step_setpoints(self, setpoint: np.ndarray, target: np.ndarray, dt: float) -> np.ndarray:
        """Return setpoints (..., n) rad moved toward ``target`` within max speed × dt.

        The crouch joints share one slow-down factor so that the crouch stays coordinated.
        """
        delta = target - setpoint
        reach = self.max_speed * dt
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(np.abs(delta) > reach, reach / np.abs(delta), 1.0)
        group = ratio[..., self.crouch_index].min(axis=-1, keepdims=True)
        ratio[..., self.crouch_index] = group
        return setpoint + delta * ratio
