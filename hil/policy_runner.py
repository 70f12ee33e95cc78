"""The policy as the loop runs it: measured state and sphere in, desired joint pose out.

Each tick, in training's order and with training's own functions:

1. kinematics: the measured joint angles through the twin's model (``Twin.pose``);
2. observation: ``sim.observation.observe`` on the measured positions and velocities and
   the estimated sphere (``SphereState(visible=False)`` when there is none);
3. inference: the ONNX policy (or a baseline) gives the action (7,) and joint targets,
   replaced by the neutral pose while no sphere is seen (``ActionMap.hold_neutral``);
4. the servo profile (``ActionMap.step_setpoints``: speed and acceleration limits) from the
   last command sent and its velocity toward the targets, with the crouch kept
   coordinated: what the policy saw in training.

The result goes to the safety limiter next (``GuardedBackend.command``). A policy that
emits NaN/inf gives non-finite targets and a non-finite desired pose, which the limiter
turns into a hold; ``Decision.finite`` says so and the loop stops after a few such ticks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.backend import JointState
from hil.estimator import SphereEstimate
from sim.observation import OBSERVATION_NAMES, SphereState, observe, sphere_clearance
from sim.policy import OnnxPolicy, Policy
from sim.twin import BodyPose, Twin

_VISIBLE = OBSERVATION_NAMES.index("sphere_visible")


@dataclass(frozen=True, eq=False)
class Decision:
    """One tick's policy output.

    ``obs`` (N_OBS,) float32; ``action`` (7,) the policy's; ``targets`` (n,) rad its joint
    targets (neutral with no sphere seen); ``desired`` (n,) rad after the rate limit;
    ``pose`` the measured body pose.
    """

    obs: np.ndarray
    action: np.ndarray
    targets: np.ndarray
    desired: np.ndarray
    pose: BodyPose

    @property
    def finite(self) -> bool:
        """Return whether the policy's action and targets are all finite."""
        return bool(np.isfinite(self.action).all() and np.isfinite(self.targets).all())


class PolicyRunner:
    """Runs ``policy`` for the rig of ``twin`` (its model is the kinematics engine).

    ``default_radius_m`` m: the sphere radius the observation uses when the tracker does
    not report one.
    """

    def __init__(self, policy: Policy, twin: Twin, default_radius_m: float) -> None:
        self.policy = policy
        self.twin = twin
        self.default_radius_m = default_radius_m
        self.neutral_com_z = float(twin.pose(np.zeros(twin.n_joints)).com[2])
        self._no_sphere = SphereState(np.zeros(3), np.zeros(3), np.asarray(default_radius_m),
                                      np.asarray(False))
        self._no_gaps = np.zeros(len(twin.shapes.names))

    def sphere_state(self, estimate: SphereEstimate | None) -> SphereState:
        """Return the observation's sphere for ``estimate`` (None: no sphere)."""
        if estimate is None:
            return self._no_sphere
        radius = self.default_radius_m if estimate.radius is None else estimate.radius
        return SphereState(estimate.position, estimate.velocity, np.asarray(radius),
                           np.asarray(True))

    def observe(self, state: JointState, estimate: SphereEstimate | None
                ) -> tuple[np.ndarray, BodyPose]:
        """Return the observation (N_OBS,) float32 and the measured pose."""
        twin = self.twin
        q = np.where(np.isfinite(state.positions), state.positions, 0.0)
        qd = np.where(np.isfinite(state.velocities), state.velocities, 0.0)
        pose = twin.pose(q)
        sphere = self.sphere_state(estimate)
        gaps = (self._no_gaps if estimate is None  # observe() zeroes them with no sphere
                else sphere_clearance(pose, sphere.position, sphere.radius, twin.shapes))
        obs = observe(q, qd, pose, sphere, gaps, twin.actions, twin.polygon, self.neutral_com_z)
        return obs, pose

    def infer(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the action (7,) and joint targets (n,) rad for ``obs`` (N_OBS,)."""
        batch = obs[None, :]
        if isinstance(self.policy, OnnxPolicy):
            action, targets = self.policy.run(batch)
            return np.asarray(action[0], float), np.asarray(targets[0], float)
        action = np.asarray(self.policy(batch)[0], float)
        return action, self.twin.actions.targets(action)

    def decide(self, state: JointState, estimate: SphereEstimate | None,
               last_command: np.ndarray, last_velocity: np.ndarray, dt: float) -> Decision:
        """Return the tick's decision over ``dt`` s from the last command sent (n,) rad and
        its velocity (n,) rad/s."""
        obs, pose = self.observe(state, estimate)
        action, targets = self.infer(obs)
        # As in training: with no sphere seen the body holds neutral, whatever the policy
        # says; but a policy emitting NaN/inf is held and stops the run, sphere or not.
        if np.isfinite(action).all() and np.isfinite(targets).all():
            targets = self.twin.actions.hold_neutral(targets, obs[_VISIBLE] > 0.5)
        desired, _ = self.twin.actions.step_setpoints(last_command, last_velocity, targets, dt)
        return Decision(obs, action, targets, desired, pose)
