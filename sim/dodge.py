"""The dodge task over a batch of twins: episodes, hits, dodges, falls and rewards.

One implementation serves both environments: the gymnasium env runs a batch of one, the
SB3 vector env a batch of many, so their semantics cannot drift. Each simulation draws its
throws from its own random generator, so simulation i of a batch seeded s replays the
single env seeded s + i exactly.

An episode: the rig stands at neutral; after the launch delay the sphere is thrown (a
sampled throw, or one given); every control step with the sphere in flight the policy's
action becomes joint targets once the sphere it sees threatens the body (the neutral pose
otherwise: ``ActionMap.hold_neutral``, ``sim.threat``), the servo setpoints move toward
them as the servos' profile moves them (speed and acceleration limits:
``ActionMap.step_setpoints``) and the physics advances. The episode ends when the sphere
hits a part (terminal hit reward: its free path through the step touches a part, or MuJoCo
bent its path off one, or it ends the step on one), when the CoM leaves the support
polygon (fall), or ``settle_s`` after the sphere passed untouched (dodge reward at the
pass; the sphere is then gone and the body goes back to neutral, which measures how long
that takes); it is truncated at the time limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from sim.balance_guard import guard_targets
from sim.batch_observation import BatchLayout, observe_batch
from sim.config import DodgeConfig
from sim.geometry import GRAVITY, held_clearance, part_distances, path_samples, swept_contact
from sim.observation import OBSERVATION_NAMES
from sim.perturbation import Perturbation, Randomization, SeenSphere, TwinChanges
from sim.rewards import REWARD_TERMS, RewardBodies, held_clearance_potential
from sim.step_outcome import OutcomeRules, step_outcome
from sim.threat import ThreatTest
from sim.throws import Throw, ThrowSampler
from sim.twin import BodyPose, Twin

COM_MARGIN = OBSERVATION_NAMES.index("com_margin")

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
BODY_MOTION_BOUND_M = 0.1
"""Upper bound of how far any part moves in one control step (5 rad/s at 1 m for 20 ms)."""
BOUNCE_M_S = 0.05
"""A sphere whose velocity changed over a step by more than this beyond gravity's, m/s, has
touched the body (only the body's parts collide with it). A tick's jitter moves the free
flight's change by a hundredth of that; the grazes it catches bend the path by 1-3 m/s."""
HELD_POINTS = 32
"""Points sampling the stretch of a sphere's path near the body for the held-clearance
shaping (about 4 cm apart for the envelope's throws: a price, not a hit check)."""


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
        self.arrays = (self.qpos, self.qvel, self.geom_xpos, self.geom_xmat, self.xmat,
                       self.subtree_com)
        """What ``observe_batch`` reads of the batch."""
        self.all_ids = np.arange(n)
        self.state = b.state
        """The simulations' physics states (n, nstate), live: ``mujoco.batch`` integrates it."""
        b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.qpos[:, twin.joint_qpos] = twin.still_q
        self._park(ALL)
        self.start_state = self.state[0].copy()
        """An episode's first state (nstate,): the reset model's, at the still pose, the
        sphere parked; copied in at each reset (a reset of the data costs several times
        more)."""
        self.geom_size = b.expand("geom_size")
        self.geom_rbound = b.expand("geom_rbound")
        self.geom_aabb = b.expand("geom_aabb")
        shapes = twin.shapes
        self.bodies = RewardBodies(
            thighs=tuple(shapes.index(x) for x in desc.legs), torso=shapes.index(desc.torso),
            waist=shapes.index(desc.waist_parent), head=shapes.index(desc.head))
        ep = config.episode
        self.max_steps = round(ep.time_limit_s / self.dt)
        self.settle_steps = round(ep.settle_s / self.dt)
        self.neutral_com_z = float(twin.pose(np.zeros(twin.n_joints)).com[2])
        self.layout = BatchLayout.of(twin, self.neutral_com_z)
        self.reach_xy = twin.reach_xy
        """How far (m) the body reaches horizontally from its centre, in any pose."""
        bounds = (self.variation.bounds if isinstance(self.variation, Randomization)
                  else self.variation)
        self.changes = TwinChanges(twin, b, self.variation)
        self.seen = SeenSphere(n, self.dt, self.max_steps, bounds)
        self.delay = np.zeros(n, dtype=int)
        self.target_history = np.zeros((n, bounds.action_delay_ticks + 1, twin.n_joints))
        """The last targets (n, max delay + 1, n_joints) rad, the newest at ``step_count``."""
        self.hold_history = np.ones(self.target_history.shape[:2], dtype=bool)
        """Whether each of those targets was the neutral hold (n, max delay + 1)."""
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
        self.potential = np.zeros(n)
        """The held-clearance shaping potential (n,) after each simulation's last step."""
        self.threat = ThreatTest.of(twin)
        self.engaged = np.zeros(n, dtype=bool)
        """(n,) the sphere of the episode has been seen to threaten the body: the policy
        acts (``sim.threat``)."""
        self.margin = np.zeros(n)
        """(n,) m the centre of mass's margin inside the support polygon at the last
        observation, and at the one before it (the balance guard's, ``sim.balance_guard``)."""
        self.previous_margin = np.zeros(n)
        self.guarded = np.zeros(n, dtype=bool)
        """(n,) the balance guard held the body at the last step."""
        self.episode_totals = np.zeros((n, len(REWARD_TERMS)))
        """Each episode's sum of each reward term so far (n, 8), in ``REWARD_TERMS`` order."""
        self.episode_terms = {name: self.episode_totals[:, k]
                              for k, name in enumerate(REWARD_TERMS)}
        """The same by name (views)."""
        self.rules = OutcomeRules.of(twin, self.bodies, config.rewards, self.reach_xy,
                                     config.episode.pass_clearance_m)
        self.end_pose = BodyPose(*(np.repeat(x[None], n, axis=0) for x in (
            still.part_centers, still.part_rotations, still.body_rotations, still.com)))
        """The body's pose at the end of each simulation's last step or reset: the next
        step's start (nothing but the physics moves the body)."""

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
        self.state[ids] = self.start_state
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
        self.potential[ids] = 0.0
        self.engaged[ids] = False
        self.episode_totals[ids] = 0.0
        self.batch.forward(ids, stage=mujoco.mjtStage.mjSTAGE_POS)
        obs, pose, _ = self._observe(ids)
        self.margin[ids] = self.previous_margin[ids] = obs[:, COM_MARGIN]
        self.guarded[ids] = False
        self.end_pose.part_centers[ids] = pose.part_centers
        self.end_pose.part_rotations[ids] = pose.part_rotations
        return obs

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
        self.hold_history[i] = True
        if self.timestep is not None:
            self.jitter[i] = 1 + rng.uniform(-1, 1, self.max_steps + 1) * (
                p.jitter_ms / 1000 / self.dt)

    def _park(self, ids: np.ndarray | slice) -> None:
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

    def _sphere_velocity(self, ids: np.ndarray | slice = ALL) -> np.ndarray:
        """Return (k, 3) m/s: the velocity of the sphere's parabola in simulations ``ids``
        (MuJoCo's state lags it by g h / 2: see the launch in ``step``)."""
        da = self.twin.ball_dof
        return self.qvel[ids, da:da + 3] + self.layout.velocity_lag

    def true_observation(self, ids: np.ndarray | slice = ALL) -> np.ndarray:
        """Return observations (k, N_OBS) of simulations ``ids`` with the sphere's true state
        (a privileged teacher's view; the policy's may be late, noisy or lost)."""
        return self._observe(ids, as_seen=False)[0]

    def _observe(self, ids: np.ndarray | slice = ALL, as_seen: bool = True
                 ) -> tuple[np.ndarray, BodyPose, np.ndarray]:
        """Return observations, poses and the nearest gaps (k,) m to the true sphere of
        simulations ``ids``; the observation holds the sphere as the policy sees it, or
        with ``as_seen`` False as it is."""
        seen = ((self.seen.seen_pos, self.seen.seen_vel, self.seen.seen_vis)
                if self.seen.active and as_seen else None)
        return observe_batch(self.layout, self.all_ids[ids], self.arrays, self.radius,
                             self._flying(), seen)

    def _engage(self, flying: np.ndarray) -> None:
        """Mark the simulations whose flying (n,) sphere, as the policy saw it at the last
        observation, now threatens the still body."""
        check = np.nonzero(flying & ~self.engaged)[0]
        if not len(check):
            return
        if self.seen.active:
            position, velocity = self.seen.seen_pos[check], self.seen.seen_vel[check]
            visible = self.seen.seen_vis[check]
            position_sd = self.seen.seen_position_sd[check]
            velocity_sd = self.seen.seen_velocity_sd[check]
        else:
            qa = self.twin.ball_qpos
            position, velocity = self.qpos[check, qa:qa + 3], self._sphere_velocity(check)
            visible = np.ones(len(check), dtype=bool)
            position_sd = velocity_sd = np.zeros(len(check))
        self.engaged[check] = visible & self.threat.threatens(
            position, velocity, self.radius[check], position_sd, velocity_sd)

    def _held_potential(self, which: np.ndarray, position: np.ndarray, velocity: np.ndarray,
                        pose: BodyPose) -> np.ndarray:
        """Return the held-clearance potential (k,) of the simulations ``which`` (n,) bool,
        their spheres at ``position``, ``velocity`` (k, 3) m, m/s against ``pose``'s rows."""
        gap = held_clearance(position, velocity, self.radius[which],
                             self.twin.polygon.center, self.reach_xy,
                             (pose.part_centers[which], pose.part_rotations[which]),
                             self.twin.shapes, HELD_POINTS)
        return held_clearance_potential(gap, self.config.rewards)

    # -- stepping --------------------------------------------------------------------------

    def step(self, action: np.ndarray) -> StepResult:
        """Advance every simulation one control step under ``action`` (n, 7)."""
        twin, n = self.twin, self.n
        flying = self._flying()
        self._engage(flying)
        acting = flying & self.engaged
        targets = twin.actions.hold_neutral(twin.actions.targets(action), acting)
        start = self.act if self.commanded is None else self.commanded
        targets, self.guarded = guard_targets(targets, start, self.margin,
                                              self.previous_margin, self.dt,
                                              self.config.episode.guard_lookahead_s)
        holding = ~acting
        if self.target_history.shape[1] > 1:  # the servos get the targets of delay ticks ago
            depth = self.target_history.shape[1]
            rows = np.arange(n)
            self.target_history[rows, self.step_count % depth] = targets
            self.hold_history[rows, self.step_count % depth] = holding
            targets = self.target_history[rows, (self.step_count - self.delay) % depth]
            holding = self.hold_history[rows, (self.step_count - self.delay) % depth]
        if self.timestep is not None:
            tick = np.minimum(self.step_count, self.max_steps)
            self.timestep[:] = self.h * self.jitter[np.arange(n), tick]
        setpoint, self.setpoint_vel = twin.actions.step_setpoints(
            start, self.setpoint_vel, targets, self.dt, returning=holding)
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
            self.qvel[launch, da:da + 3] = self.throw_vel[launch] - self.layout.velocity_lag
        flying = self._flying()
        if (~flying).any():
            self._park(np.nonzero(~flying)[0])
        before = self.end_pose
        shaped = self.config.rewards.held_clearance_weight != 0
        if shaped and launch.any():
            self.potential[launch] = self._held_potential(
                launch, self.throw_pos[launch], self.throw_vel[launch], before)
        start_pos = self.qpos[:, qa:qa + 3].copy()
        start_vel = self._sphere_velocity()

        if self.commanded is None:
            self.batch.step(nstep=twin.desc.n_substeps, stage=mujoco.mjtStage.mjSTAGE_POS)
        else:
            self._step_lagged(ctrl)
        end_vel = self._sphere_velocity()
        if self.seen.active:
            self.seen.push(self.qpos[:, qa:qa + 3], end_vel, flying)
        obs, pose, gaps = self._observe()

        # Hits along the sphere's unobstructed path through this step, against the body's
        # pose blended from the step's start to its end (just the start's where the sphere
        # already pushed the body in this step); only where the sphere was close enough at
        # the start of the step to touch anything by its end.
        speed = np.linalg.norm(start_vel, axis=1)
        near = np.nonzero(flying & ((self.last_gap < speed * self.dt + BODY_MOTION_BOUND_M)
                                    | launch))[0]
        hit = np.zeros(n, dtype=bool)
        hit_part = np.full(n, -1)
        if len(near):
            # Path samples at the fastest of these spheres (its speed can grow by g dt).
            top_speed = float(speed[near].max()) + 9.81 * self.dt
            n_path = path_samples(top_speed, self.dt, PATH_SPACING_M)
            hit[near], hit_part[near], path_gap = swept_contact(
                start_pos[near], start_vel[near], self.dt, n_path,
                (before.part_centers[near], before.part_rotations[near]),
                (pose.part_centers[near], pose.part_rotations[near]),
                self.ncon[near] == 0, self.radius[near], twin.shapes)
            self.min_clearance[near] = np.minimum(self.min_clearance[near], path_gap)
        # A sphere that MuJoCo pushed off a part touched it, whatever the free path's samples
        # against the blended poses say: its velocity changed by more than gravity's, or it
        # ends the step on the part. Grazes pass those samples a fraction of a millimetre
        # outside (a held pose grazed the chest 0.4 mm deep); without this they counted as
        # dodges, the sphere bouncing away (4 of the 108 throws that the ceiling's held poses
        # dodged among the first 100 of each held-out family).
        step_s = self.dt if self.timestep is None else twin.desc.n_substeps * self.timestep
        bent = np.abs(end_vel - start_vel - GRAVITY * np.reshape(step_s, (-1, 1))).max(axis=1)
        inside = np.nonzero(flying & ~hit & ((gaps < 0) | (bent > BOUNCE_M_S)))[0]
        if len(inside):
            touched = part_distances(self.qpos[inside, None, qa:qa + 3],
                                     pose.part_centers[inside], pose.part_rotations[inside],
                                     twin.shapes)[:, 0, :]
            hit[inside], hit_part[inside] = True, np.argmin(touched, axis=1)
        self.end_pose = pose
        self.last_gap = np.where(flying, gaps, np.inf)
        self.min_clearance = np.where(flying, np.minimum(self.min_clearance, self.last_gap),
                                      self.min_clearance)

        reached = np.zeros(n)
        if shaped and flying.any():
            reached[flying] = self._held_potential(flying, self.qpos[flying, qa:qa + 3],
                                                   end_vel[flying], pose)
        passed, fell, term_array, reward = step_outcome(
            self.rules, pose, (self.qpos[:, qa:qa + 3], end_vel, self.radius),
            flying, gaps, obs[:, COM_MARGIN], hit, hit_part, self.near_miss, self.potential,
            reached)
        self.episode_totals += term_array
        self.previous_margin, self.margin = self.margin, obs[:, COM_MARGIN].astype(float)
        terms = {name: term_array[:, k] for k, name in enumerate(REWARD_TERMS)}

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
        outcome = np.full(n, RUNNING)
        for happened, code in ((truncated, TIMEOUT), (dodged, DODGED), (fell, FELL), (hit, HIT)):
            outcome[happened] = code  # the last written wins: a hit before a fall, ...
        return StepResult(obs, np.asarray(reward, dtype=float), terminated, truncated, terms,
                          outcome, hit_part, self.min_clearance.copy())
