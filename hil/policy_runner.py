"""The policy as the loop runs it: measured state and sphere in, desired joint pose out.

Each tick, in training's order and with training's own functions:

1. kinematics: the measured joint angles through the twin's model (``Twin.pose``);
2. observation: ``sim.observation.observe`` on the measured positions and velocities and
   the estimated sphere (``SphereState(visible=False)`` when there is none);
3. inference: the ONNX policy (or a baseline) gives the action (7,) and joint targets,
   replaced by the neutral pose while no sphere is seen, and while the one seen has not
   yet threatened the still body (``ActionMap.hold_neutral``, ``sim.threat``), and by the
   last command where the centre of mass heads out of the feet (``sim.balance_guard``);
4. the servo profile (``ActionMap.step_setpoints``: speed and acceleration limits) from the
   last command sent and its velocity toward the targets, with the crouch kept
   coordinated: what the policy saw in training.

The result goes to the safety limiter next (``GuardedBackend.command``). A policy that
emits NaN/inf gives non-finite targets and a non-finite desired pose, which the limiter
turns into a hold; ``Decision.finite`` says so and the loop stops after a few such ticks.

``PolicyRunner.probe`` runs before the rig is touched (``hil run`` calls it before
``connect``): an ONNX policy's graph must have the one input and two outputs the exporter
writes, with the sizes its metadata names, and a forward pass on a few observations (the
neutral pose, without a sphere and with spheres on their way to the head, the torso and
the legs from each side) must give finite actions in [-1, 1] and joint targets inside the
joint limits. ``PolicyProbeError`` names what is wrong and the fix.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from hil.backend import JointState
from hil.estimator import SphereEstimate
from sim.actions import ACTION_NAMES
from sim.balance_guard import GUARD_LOOKAHEAD_S, guard_targets
from sim.observation import OBSERVATION_NAMES, SphereState, observe, sphere_clearance
from sim.policy import OnnxPolicy, Policy
from sim.threat import ThreatTest
from sim.twin import BodyPose, Twin

_VISIBLE = OBSERVATION_NAMES.index("sphere_visible")
_COM_MARGIN = OBSERVATION_NAMES.index("com_margin")
INPUT_NAME = "obs"
OUTPUT_NAMES = ("action", "joint_targets")
"""The exporter's graph: ``obs`` (batch, N_OBS) in; ``action`` (batch, 7), ``joint_targets``
(batch, n) rad out."""
_PROBE_TOLERANCE = 1e-5  # float32 rounding of actions and targets at their bounds
_PROBE_SPHERE_SPEED = 8.0  # m/s, a throw's speed
_PROBE_AIM_HEIGHTS = (0.3, 0.6, 0.9)  # m: legs, torso, head of the rig, roughly


class PolicyProbeError(ValueError):
    """The policy failed the probe before torque on; the message names the fault and fix."""


@dataclass(frozen=True, eq=False)
class Decision:
    """One tick's policy output.

    ``obs`` (N_OBS,) float32; ``action`` (7,) the policy's; ``targets`` (n,) rad its joint
    targets (neutral with no sphere seen, the last command where ``guarded``); ``desired``
    (n,) rad after the rate limit; ``pose`` the measured body pose; ``guarded`` the balance
    guard held the body (``sim.balance_guard``).
    """

    obs: np.ndarray
    action: np.ndarray
    targets: np.ndarray
    desired: np.ndarray
    pose: BodyPose
    guarded: bool = False

    @property
    def finite(self) -> bool:
        """Return whether the policy's action and targets are all finite."""
        return bool(np.isfinite(self.action).all() and np.isfinite(self.targets).all())


class PolicyRunner:
    """Runs ``policy`` for the rig of ``twin`` (its model is the kinematics engine).

    ``default_radius_m`` m: the sphere radius the observation uses when the tracker does
    not report one; ``guard_lookahead_s`` s the balance guard's lookahead (the task config's
    ``episode.guard_lookahead_s``).
    """

    def __init__(self, policy: Policy, twin: Twin, default_radius_m: float,
                 guard_lookahead_s: float = GUARD_LOOKAHEAD_S) -> None:
        self.policy = policy
        self.guard_lookahead_s = guard_lookahead_s
        self.twin = twin
        self.default_radius_m = default_radius_m
        self.neutral_com_z = float(twin.pose(np.zeros(twin.n_joints)).com[2])
        self._no_sphere = SphereState(np.zeros(3), np.zeros(3), np.asarray(default_radius_m),
                                      np.asarray(False))
        self._no_gaps = np.zeros(len(twin.shapes.names))
        self.threat = ThreatTest.of(twin)
        self.engaged = False
        """The sphere seen now has threatened the still body since it was first seen: the
        policy acts (``sim.threat``); False again once no sphere is seen."""
        self.previous_margin: float | None = None
        """The centre of mass's margin, m, inside the support polygon at the last tick
        (None before the first): the balance guard's (``sim.balance_guard``)."""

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

    def _engage(self, estimate: SphereEstimate | None) -> None:
        """Update ``engaged`` for this tick's sphere ``estimate`` (None: none seen)."""
        if estimate is None:
            self.engaged = False
        elif not self.engaged:
            sphere = self.sphere_state(estimate)
            self.engaged = bool(self.threat.threatens(
                np.asarray(sphere.position, dtype=float)[None],
                np.asarray(sphere.velocity, dtype=float)[None],
                np.asarray(sphere.radius, dtype=float)[None], estimate.position_sd,
                estimate.velocity_sd)[0])

    def infer(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the action (7,) and joint targets (n,) rad for ``obs`` (N_OBS,)."""
        batch = obs[None, :]
        if isinstance(self.policy, OnnxPolicy):
            action, targets = self.policy.run(batch)
            return np.asarray(action[0], float), np.asarray(targets[0], float)
        action = np.asarray(self.policy(batch)[0], float)
        return action, self.twin.actions.targets(action)

    def probe(self) -> None:
        """Check the policy before the rig moves (module docstring); PolicyProbeError if not."""
        if isinstance(self.policy, OnnxPolicy):
            self._check_graph(self.policy)
        n = self.twin.n_joints
        state = JointState(np.zeros(n), np.zeros(n), np.zeros(n, bool))
        actions = self.twin.actions
        for estimate in (None, *self._probe_spheres()):
            obs, _ = self.observe(state, estimate)
            where = "with no sphere" if estimate is None else (
                f"with a sphere at {np.round(estimate.position, 2).tolist()} m")
            try:
                action, targets = self.infer(obs)
            except Exception as exc:  # onnxruntime raises its own untyped errors
                raise PolicyProbeError(f"{self._name}: inference failed {where}: {exc}; "
                                       "re-export the policy with `hil export`") from exc
            problem = None
            if action.shape != (len(ACTION_NAMES),) or targets.shape != (n,):
                problem = (f"gives {action.shape[-1:]} actions and {targets.shape[-1:]} "
                           f"targets, not ({len(ACTION_NAMES)},) and ({n},)")
            elif not (np.isfinite(action).all() and np.isfinite(targets).all()):
                problem = "gives non-finite output (NaN or inf weights?)"
            elif np.any(np.abs(action) > 1 + _PROBE_TOLERANCE):
                problem = f"gives actions {np.round(action, 3).tolist()} outside [-1, 1]"
            elif np.any(targets < actions.lower - _PROBE_TOLERANCE) or np.any(
                    targets > actions.upper + _PROBE_TOLERANCE):
                problem = "gives joint targets outside the joint limits"
            if problem is not None:
                raise PolicyProbeError(f"{self._name}: {problem} {where}; it was not run on "
                                       "the rig: retrain or re-export it (`hil export`)")

    @property
    def _name(self) -> str:
        policy = self.policy
        return f"policy {policy.path}" if isinstance(policy, OnnxPolicy) else "policy"

    def _probe_spheres(self) -> list[SphereEstimate]:
        """Return spheres 1.5 m out on their way to the legs, torso and head, per side."""
        spheres = []
        for height in _PROBE_AIM_HEIGHTS:
            aim = np.array([0.0, 0.0, height])
            for direction in ((0.0, 1.0), (0.0, -1.0), (1.0, 0.0)):  # left, right, front
                start = aim + 1.5 * np.array([*direction, 0.0])
                velocity = (aim - start) / 1.5 * _PROBE_SPHERE_SPEED
                spheres.append(SphereEstimate(start, velocity, None, 0.0, 10, 0.0))
        return spheres

    def _check_graph(self, policy: OnnxPolicy) -> None:
        """Check the graph's input and outputs against the exporter's and the metadata."""
        metadata = policy.metadata
        n_obs = len(json.loads(metadata["observation_names"]))
        n_act = len(json.loads(metadata["action_names"]))
        n_joints = len(json.loads(metadata["joint_names"]))
        inputs = policy.session.get_inputs()
        outputs = policy.session.get_outputs()
        expected_in = [(INPUT_NAME, n_obs)]
        expected_out = list(zip(OUTPUT_NAMES, (n_act, n_joints), strict=True))

        def described(args: list[tuple[str, int]]) -> str:
            return ", ".join(f"{name!r} (batch, {size})" for name, size in args)

        def matches(args: list, expected: list[tuple[str, int]]) -> bool:
            return len(args) == len(expected) and all(
                arg.name == name and len(arg.shape) == 2 and arg.shape[1] == size
                and arg.type == "tensor(float)"
                for arg, (name, size) in zip(args, expected, strict=True))

        for kind, args, expected in (("input", inputs, expected_in),
                                     ("outputs", outputs, expected_out)):
            if not matches(args, expected):
                got = ", ".join(f"{a.name!r} {a.shape} {a.type}" for a in args)
                raise PolicyProbeError(
                    f"{self._name}: its {kind} {got} differ from {described(expected)} "
                    "float32, which its metadata names; it was not exported by `hil export` "
                    "for this rig: re-export it")

    def decide(self, state: JointState, estimate: SphereEstimate | None,
               last_command: np.ndarray, last_velocity: np.ndarray, dt: float) -> Decision:
        """Return the tick's decision over ``dt`` s from the last command sent (n,) rad and
        its velocity (n,) rad/s."""
        obs, pose = self.observe(state, estimate)
        action, targets = self.infer(obs)
        self._engage(estimate)
        # As in training: with no sphere seen, or none that threatens, the body holds
        # neutral, whatever the policy says; but a policy emitting NaN/inf is held and
        # stops the run, sphere or not.
        acting = bool(obs[_VISIBLE] > 0.5 and self.engaged)
        margin = float(obs[_COM_MARGIN])
        previous = margin if self.previous_margin is None else self.previous_margin
        self.previous_margin = margin
        guarded = False
        if np.isfinite(action).all() and np.isfinite(targets).all():
            targets = self.twin.actions.hold_neutral(targets, np.asarray(acting))
            targets, held = guard_targets(targets, last_command, np.asarray(margin),
                                          np.asarray(previous), dt, self.guard_lookahead_s)
            guarded = bool(held)
        desired, _ = self.twin.actions.step_setpoints(last_command, last_velocity, targets, dt,
                                                      returning=np.asarray(not acting))
        return Decision(obs, action, targets, desired, pose, guarded)
