"""The dodge task over a batch of twins: episodes, hits, dodges, falls and rewards.

One implementation serves both environments: the gymnasium env runs a batch of one, the
SB3 vector env a batch of many, so their semantics cannot drift. Each simulation draws its
throws from its own random generator, so simulation i of a batch seeded s replays the
single env seeded s + i exactly.

An episode: the rig stands at neutral; after the launch delay the sphere is thrown (a
sampled throw, or one given); every control step with the sphere in flight the policy's
action becomes joint targets (the neutral pose otherwise: ``ActionMap.hold_neutral``), the
servo setpoints move toward them as the servos' profile moves them (speed and acceleration
limits: ``ActionMap.step_setpoints``) and the physics advances. The
episode ends when the sphere hits a part (terminal hit reward), when the CoM leaves the
support polygon (fall), or ``settle_s`` after the sphere passed untouched (dodge reward at
the pass; the sphere is then gone and the body goes back to neutral, which measures how
long that takes); it is truncated at the time limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from sim.config import DodgeConfig
from sim.geometry import GRAVITY, ballistic_points, part_distances, path_samples
from sim.observation import SphereState, observe, sphere_clearance
from sim.perturbation import Perturbation, Randomization, SeenSphere, TwinChanges
from sim.rewards import (
    REWARD_TERMS,
    STEP_TERMS,
    RewardBodies,
    hit_reward,
    step_rewards,
)
from sim.throws import Throw, ThrowSampler
from sim.twin import BodyPose, Twin

RUNNING, DODGED, HIT, FELL, TIMEOUT = 0, 1, 2, 3, 4
OUTCOMES = ("running", "dodged", "hit", "fell", "timeout")
ALL = slice(None)
THROW_CHUNK = 32
"""Throws a simulation's queue is refilled with; each simulation's sequence depends on its
seed only, whenever it is drawn, so every simulation short of throws refills at once."""
THROW_LOW = 8
"""A simulation with fewer throws queued than this refills when any simulation runs out."""
PATH_SPACING_M = 0.01
"""Spacing of the hit checks along the sphere's path: fine enough to tell which of two
adjacent parts it touches first, and far below the thinnest part plus a sphere's diameter."""
REACH_MARGIN_M = 0.25
"""How much further than at neutral a pose can reach horizontally (a full waist pitch
brings the head about 0.25 m forward on the rig)."""
BODY_MOTION_BOUND_M = 0.1
"""Upper bound of how far any part moves in one control step (5 rad/s at 1 m for 20 ms)."""


@dataclass
class StepResult:
    """What one batched step returns: arrays over the batch's simulations (n,)."""

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    terms: dict[str, np.ndarray]
    outcome: np.ndarray
    hit_part: np.ndarray
    clearance: np.ndarray


class DodgeTask:
    """``n`` dodge episodes stepped together on a ``mujoco.batch.Batch``."""

    def __init__(self, twin: Twin, config: DodgeConfig, n: int, nthread: int = 1,
                 variation: Perturbation | Randomization | None = None) -> None:
        self.twin, self.config, self.n = twin, config, n
        self.variation = variation if variation is not None else Perturbation()
        desc = twin.desc
        self.dt = desc.control_period
        self.h = twin.model.opt.timestep
        still = twin.still_pose
        self.sampler = ThrowSampler(config.throws, twin.shapes,
                                    (still.part_centers, still.part_rotations))
        self.batch = mjbatch.Batch(twin.model, n, nthread=nthread, persistent=True)
        b = self.batch
        self.qpos, self.qvel = b.bind("qpos"), b.bind("qvel")
        self.act, self.ctrl = b.bind("act"), b.bind("ctrl")
        self.geom_xpos, self.geom_xmat = b.bind("geom_xpos"), b.bind("geom_xmat")
        self.xmat, self.subtree_com = b.bind("xmat"), b.bind("subtree_com")
        self.ncon = b.bind("ncon")
        self.geom_size = b.expand("geom_size")
        self.geom_rbound = b.expand("geom_rbound")
        self.geom_aabb = b.expand("geom_aabb")
        shapes = twin.shapes
        self.bodies = RewardBodies(
            thighs=tuple(shapes.index(x) for x in desc.legs), torso=shapes.index(desc.torso),
            waist=shapes.index(desc.waist_parent), head=shapes.index(desc.head))
        self.max_rank = int(shapes.vulnerability.max())
        ep = config.episode
        self.max_steps = round(ep.time_limit_s / self.dt)
        self.settle_steps = round(ep.settle_s / self.dt)
        self.neutral_com_z = float(twin.pose(np.zeros(twin.n_joints)).com[2])
        self.reach_xy = float(np.linalg.norm(
            np.abs(shapes.neutral_centers[:, :2] - twin.polygon.center)
            + shapes.sizes.max(axis=1)[:, None], axis=1).max()) + REACH_MARGIN_M
        """How far (m) the body reaches horizontally from its centre, in any pose."""
        bounds = (self.variation.bounds if isinstance(self.variation, Randomization)
                  else self.variation)
        self.changes = TwinChanges(twin, b, self.variation)
        self.seen = SeenSphere(n, self.dt, self.max_steps, bounds)
        self.delay = np.zeros(n, dtype=int)
        self.target_history = np.zeros((n, bounds.action_delay_ticks + 1, twin.n_joints))
        """The last targets (n, max delay + 1, n_joints) rad, the newest at ``step_count``."""
        self.servo_lag = np.zeros(n, dtype=int)
        """Physics steps (n,) each simulation's motors follow their setpoints late."""
        self.commanded: np.ndarray | None = None
        """With a servo delay: the setpoints (n, n_joints) rad, ahead of the actuators'
        activations, and ``lagged_ctrl``, the last tick's setpoint velocities rad/s."""
        self.lagged_ctrl = np.zeros((n, twin.n_joints))
        if bounds.servo_delay_ms > 0:
            if self.variation.varies("jitter_ms"):
                raise ValueError("servo_delay_ms with jitter_ms: the delayed setpoints "
                                 "assume whole physics steps; perturb one of them")
            self.commanded = np.zeros((n, twin.n_joints))
        self.jitter = np.zeros((n, self.max_steps + 1))
        """Each tick's physics time step (n, max_steps + 1) as a fraction of the nominal."""
        self.timestep = b.expand("opt.timestep") if self.variation.varies("jitter_ms") else None
        # Per-simulation episode state.
        self.seed(list(range(n)))
        self.step_count = np.zeros(n, dtype=int)
        self.launch_step = np.zeros(n, dtype=int)
        self.settle_left = np.full(n, -1)
        self.launched = np.zeros(n, dtype=bool)
        self.throw_pos = np.zeros((n, 3))
        self.throw_vel = np.zeros((n, 3))
        self.radius = np.full(n, config.throws.radius_m[0])
        self.min_clearance = np.full(n, np.inf)
        self.throws: list[Throw | None] = [None] * n
        self.near_miss = np.zeros(n, dtype=bool)
        """(n,) the episode's sampled throw is a near miss (it would miss the still body)."""
        self.last_gap = np.full(n, np.inf)
        self.setpoint_vel = np.zeros((n, twin.n_joints))
        """The servo setpoints' velocities (n, n_joints) rad/s (the profile's state)."""
        self.episode_terms = {name: np.zeros(n) for name in REWARD_TERMS}

    # -- episode control -------------------------------------------------------------------

    def seed(self, seeds: list[int]) -> None:
        """Seed each simulation's generators: of its throws, of its episodes' launch
        delays, of its episodes' perturbations (independent, so that when a throw is drawn
        changes nothing)."""
        self.rngs = [np.random.default_rng(s) for s in seeds]
        self.episode_rngs = [np.random.default_rng([s, 1]) for s in seeds]
        self.variation_rngs = [np.random.default_rng([s, 2]) for s in seeds]
        self.queued: list[list[Throw]] = [[] for _ in range(self.n)]

    def _next_throw(self, i: int) -> Throw:
        """Return simulation i's next sampled throw (drawn in chunks for many simulations at
        once: sampling is batched)."""
        if not self.queued[i]:
            short = [k for k in range(self.n) if len(self.queued[k]) < THROW_LOW]
            drawn = self.sampler.sample_each([self.rngs[k] for k in short], THROW_CHUNK)
            for k, throws in zip(short, drawn, strict=True):
                self.queued[k] = throws[::-1] + self.queued[k]
        return self.queued[i].pop()

    def reset(self, ids: np.ndarray, throws: list[Throw | None] | None = None) -> np.ndarray:
        """Start new episodes in simulations ``ids``; return their observations (k, N_OBS).

        ``throws`` gives each a throw (None: sample one from its generator).
        """
        ids = np.asarray(ids, dtype=int)
        self.batch.reset(ids)
        if self.commanded is not None:
            self.commanded[ids] = self.act[ids]
            self.lagged_ctrl[ids] = 0.0
        ep = self.config.episode
        chosen = []
        for k, i in enumerate(ids):
            given = throws[k] if throws is not None else None
            throw = given if given is not None else self._next_throw(i)
            self.throws[i] = throw
            self.near_miss[i] = throw.target == "" and given is None
            chosen.append(throw)
            self.launch_step[i] = round(
                self.episode_rngs[i].uniform(*ep.launch_delay_s) / self.dt)
            self._perturb(int(i))
        if chosen:
            self.throw_pos[ids] = [t.position for t in chosen]
            self.throw_vel[ids] = [t.velocity for t in chosen]
            radius = np.array([t.radius for t in chosen])
            self.radius[ids] = radius
            ball = self.twin.ball_geom
            self.geom_size[ids, ball, 0] = radius
            self.geom_rbound[ids, ball] = radius
            self.geom_aabb[ids, ball, 3:] = radius[:, None]
        self.step_count[ids] = 0
        self.settle_left[ids] = -1
        self.launched[ids] = False
        self.min_clearance[ids] = np.inf
        self.last_gap[ids] = np.inf
        self.setpoint_vel[ids] = 0.0
        for total in self.episode_terms.values():
            total[ids] = 0.0
        self.qpos[np.ix_(ids, self.twin.joint_qpos)] = self.twin.still_q
        self._park(ids)
        self.batch.forward(ids)
        return self._observe(ids)[0]

    def _perturb(self, i: int) -> None:
        """Draw simulation i's perturbation for its new episode and apply it."""
        rng = self.variation_rngs[i]
        p = self.variation.draw(rng)
        self.changes.apply(i, p)
        self.seen.reset(i, p, rng)
        self.delay[i] = p.action_delay_ticks
        self.servo_lag[i] = round(p.servo_delay_ms / 1000 / self.h)
        if self.servo_lag[i] >= self.twin.desc.n_substeps:
            raise ValueError(f"servo_delay_ms={p.servo_delay_ms:g}: must be under the "
                             f"{self.dt * 1000:g} ms tick; add action_delay_ticks for whole "
                             "ticks")
        self.target_history[i] = 0.0
        if self.timestep is not None:
            self.jitter[i] = 1 + rng.uniform(-1, 1, self.max_steps + 1) * (
                p.jitter_ms / 1000 / self.dt)

    def _park(self, ids: np.ndarray) -> None:
        """Hold the sphere out of reach, still, in simulations ``ids``."""
        qa, da = self.twin.ball_qpos, self.twin.ball_dof
        self.qpos[ids, qa:qa + 3] = self.twin.parking
        self.qpos[ids, qa + 3:qa + 7] = (1, 0, 0, 0)
        self.qvel[ids, da:da + 6] = 0

    def _step_lagged(self, ctrl: np.ndarray) -> None:
        """Advance one control step with the motors ``servo_lag`` physics steps late: the
        first of a tick's physics steps go on with the last tick's setpoint velocities
        (n, n_joints) rad/s, the rest take this tick's ``ctrl``."""
        for k in range(self.twin.desc.n_substeps):
            self.ctrl[:] = np.where((k < self.servo_lag)[:, None], self.lagged_ctrl, ctrl)
            self.batch.step(nstep=1, stage=mujoco.mjtStage.mjSTAGE_POS)
        self.lagged_ctrl = ctrl

    def _flying(self) -> np.ndarray:
        """Return (n,) bool: the sphere is in the air (launched, not yet past)."""
        return self.launched & (self.settle_left < 0)

    def _pose(self, ids: np.ndarray | slice = ALL) -> BodyPose:
        return self.twin.pose_of(self.geom_xpos[ids], self.geom_xmat[ids], self.xmat[ids],
                                 self.subtree_com[ids])

    def _sphere(self, ids: np.ndarray | slice = ALL) -> SphereState:
        """Return the sphere's true state in simulations ``ids``."""
        qa = self.twin.ball_qpos
        return SphereState(self.qpos[ids, qa:qa + 3], self._sphere_velocity(ids),
                           self.radius[ids], self._flying()[ids])

    def _sphere_velocity(self, ids: np.ndarray | slice = ALL) -> np.ndarray:
        """Return (k, 3) m/s: the velocity of the sphere's parabola in simulations ``ids``
        (MuJoCo's state lags it by g h / 2: see the launch in ``step``)."""
        da = self.twin.ball_dof
        return self.qvel[ids, da:da + 3] + 0.5 * GRAVITY * self.h

    def true_observation(self, ids: np.ndarray | slice = ALL) -> np.ndarray:
        """Return observations (k, N_OBS) of simulations ``ids`` with the sphere's true state
        (a privileged teacher's view; the policy's may be late, noisy or lost)."""
        return self._observe(ids, as_seen=False)[0]

    def _observe(self, ids: np.ndarray | slice = ALL, as_seen: bool = True
                 ) -> tuple[np.ndarray, BodyPose, np.ndarray]:
        """Return observations, poses and per-part sphere gaps of simulations ``ids`` (the
        gaps to the true sphere; the observation holds the sphere as the policy sees it,
        or with ``as_seen`` False as it is)."""
        pose = self._pose(ids)
        sphere = self._sphere(ids)
        gaps = sphere_clearance(pose, sphere.position, sphere.radius, self.twin.shapes)
        seen, seen_gaps = sphere, gaps
        if self.seen.active and as_seen:
            position, velocity, visible = self.seen.view(ids)
            seen = SphereState(position, velocity, sphere.radius, visible)
            seen_gaps = sphere_clearance(pose, position, sphere.radius, self.twin.shapes)
        q = self.qpos[ids][:, self.twin.joint_qpos]
        qd = self.qvel[ids][:, self.twin.joint_dof]
        obs = observe(q, qd, pose, seen, seen_gaps, self.twin.actions, self.twin.polygon,
                      self.neutral_com_z)
        return obs, pose, gaps

    # -- stepping --------------------------------------------------------------------------

    def step(self, action: np.ndarray) -> StepResult:
        """Advance every simulation one control step under ``action`` (n, 7)."""
        twin, n = self.twin, self.n
        targets = twin.actions.hold_neutral(twin.actions.targets(action), self._flying())
        if self.target_history.shape[1] > 1:  # the servos get the targets of delay ticks ago
            depth = self.target_history.shape[1]
            rows = np.arange(n)
            self.target_history[rows, self.step_count % depth] = targets
            targets = self.target_history[rows, (self.step_count - self.delay) % depth]
        if self.timestep is not None:
            tick = np.minimum(self.step_count, self.max_steps)
            self.timestep[:] = self.h * self.jitter[np.arange(n), tick]
        start = self.act if self.commanded is None else self.commanded
        setpoint, self.setpoint_vel = twin.actions.step_setpoints(
            start, self.setpoint_vel, targets, self.dt)
        ctrl = (setpoint - start) / self.dt
        if self.commanded is None:
            self.ctrl[:] = ctrl
        else:
            self.commanded = setpoint

        launch = self.step_count == self.launch_step
        self.launched |= launch
        qa, da = twin.ball_qpos, twin.ball_dof
        if launch.any():
            self.qpos[launch, qa:qa + 3] = self.throw_pos[launch]
            # MuJoCo's semi-implicit Euler puts a free sphere g h t / 2 below the parabola of
            # its initial velocity after t s (h the time step: 2.5 cm after 0.5 s); launched
            # g h / 2 faster upward, its positions lie on the throw's own parabola.
            self.qvel[launch, da:da + 3] = self.throw_vel[launch] - 0.5 * GRAVITY * self.h
        flying = self._flying()
        if (~flying).any():
            self._park(np.nonzero(~flying)[0])
        before = self._pose()
        before_centers = before.part_centers.copy()
        before_rot = before.part_rotations.copy()
        start_pos = self.qpos[:, qa:qa + 3].copy()
        start_vel = self._sphere_velocity()

        if self.commanded is None:
            self.batch.step(nstep=twin.desc.n_substeps, stage=mujoco.mjtStage.mjSTAGE_POS)
        else:
            self._step_lagged(ctrl)
        if self.seen.active:
            self.seen.push(self.qpos[:, qa:qa + 3], self._sphere_velocity(), flying)
        obs, pose, gaps = self._observe()

        # Hits along the sphere's unobstructed path through this step, against the body's
        # pose blended from the step's start to its end (just the start's where the sphere
        # already pushed the body in this step); only where the sphere was close enough at
        # the start of the step to touch anything by its end.
        reach = np.linalg.norm(start_vel, axis=1) * self.dt + BODY_MOTION_BOUND_M
        near = np.nonzero(flying & ((self.last_gap < reach) | launch))[0]
        hit = np.zeros(n, dtype=bool)
        hit_part = np.full(n, -1)
        if len(near):
            # Path samples at the fastest of these spheres (its speed can grow by g dt).
            top_speed = float(np.linalg.norm(start_vel[near], axis=1).max()) + 9.81 * self.dt
            n_path = path_samples(top_speed, self.dt, PATH_SPACING_M)
            path = ballistic_points(start_pos[near], start_vel[near], self.dt, n_path)
            frac = (np.arange(1, n_path + 1) / n_path)[None, :, None] * (
                self.ncon[near].reshape(-1, 1, 1) == 0)
            d0, d1 = part_distances(  # at the step's start and end poses, in one call
                path, np.stack([before_centers[near], pose.part_centers[near]]),
                np.stack([before_rot[near], pose.part_rotations[near]]), twin.shapes)
            path_gaps = (1 - frac) * d0 + frac * d1 - self.radius[near, None, None]
            touching = (path_gaps < 0).any(axis=2)
            hit[near] = touching.any(axis=1)
            first = np.argmax(touching, axis=1)
            hit_part[near] = np.where(
                hit[near], np.argmin(path_gaps[np.arange(len(near)), first], axis=1), -1)
            self.min_clearance[near] = np.minimum(self.min_clearance[near],
                                                  path_gaps.min(axis=(1, 2)))
        self.last_gap = np.where(flying, gaps.min(axis=1), np.inf)
        self.min_clearance = np.where(flying, np.minimum(self.min_clearance, self.last_gap),
                                      self.min_clearance)

        sphere = self._sphere()
        com_margin = obs[:, 10]
        # Past: below the floor, or moving away from the body horizontally (the horizontal
        # speed is constant in flight), beyond its horizontal reach and clear of every part
        # (a lob rising above the head still comes down, so height does not count).
        rel = sphere.position[:, :2] - pose.com[:, :2]
        receding = (np.einsum("ij,ij->i", rel, sphere.velocity[:, :2]) > 0) & (
            np.linalg.norm(rel, axis=1) > self.reach_xy + sphere.radius)
        passed = flying & ~hit & (
            (sphere.position[:, 2] < -sphere.radius)
            | (receding & (gaps.min(axis=1) > self.config.episode.pass_clearance_m)))
        fell = (com_margin < 0) & ~hit

        terms = step_rewards(pose, self.bodies, twin.polygon, self.config.rewards)
        # Motion for a sphere that would miss the still body is needless: priced higher.
        price = np.where(self.near_miss, self.config.rewards.near_miss_step_scale, 1.0)
        for name in STEP_TERMS:
            terms[name] = terms[name] * price
        rank = np.where(hit, twin.shapes.vulnerability[np.maximum(hit_part, 0)], 0)
        terms["hit"] = np.where(hit, hit_reward(rank, self.max_rank, self.config.rewards), 0.0)
        terms["fall"] = np.where(fell, self.config.rewards.fall, 0.0)
        terms["dodge"] = np.where(passed, self.config.rewards.dodge, 0.0)
        reward = sum(terms[name] for name in REWARD_TERMS)
        for name in REWARD_TERMS:
            self.episode_terms[name] += terms[name]

        self.step_count += 1
        self.settle_left = np.where(passed, self.settle_steps, self.settle_left)
        settled = self.settle_left == 0
        self.settle_left = np.where(self.settle_left > 0, self.settle_left - 1, self.settle_left)
        if passed.any():
            # The sphere is past: it leaves the scene and the policy sees no sphere.
            gone = np.nonzero(passed)[0]
            self._park(gone)
            self.seen.forget(gone)
            self.batch.forward(gone, stage=mujoco.mjtStage.mjSTAGE_POS)
            obs[gone] = self._observe(gone)[0]
        dodged = passed & (self.settle_steps == 0) | settled
        terminated = hit | fell | dodged
        truncated = ~terminated & (self.step_count >= self.max_steps)
        outcome = np.select([hit, fell, dodged, truncated], [HIT, FELL, DODGED, TIMEOUT], RUNNING)
        return StepResult(obs, np.asarray(reward, dtype=float), terminated, truncated, terms,
                          outcome, hit_part, self.min_clearance.copy())
