"""A model-based dodge planner: the reference a learned policy must match or beat.

``PlannerPolicy`` needs no training. Each control tick, for each simulation of the batch:

1. It rebuilds the sphere's rig-frame state from the observation (the CoM from its offsets
   to the support polygon's centre and the neutral height, the sphere from its offset to
   the CoM) and reads the sphere's radius off ``sphere_distance`` at first sight, when the
   body still stands in its still pose (the runtime's default radius where the tracker
   reports none). It predicts the sphere's ballistic path over the rest of its flight.
2. It knows what each of a few hundred candidate poses does over time: when the planner
   is built, each candidate's targets are held from the still pose in the physics twin
   itself, the setpoints moving as the servos' profile moves them (speed and acceleration
   limits, the crouch coordinated) behind the balance guard, as in ``sim.dodge``, and the
   part poses, the CoM's margin in the support polygon and the fastest joint's speed are
   recorded every physics step. Each candidate's effort is the paper's step price of holding it
   (``sim.rewards.step_alphas`` through Equation 1, less the still pose's), plus a little
   per radian of joint travel to break ties.
3. The clearance of each candidate is the closest its parts come to the predicted path
   (``sim.geometry.part_distances``), each path point measured against the pose the
   candidate will have reached at the time the sphere gets there.
4. It chooses: the still body (no motion) when the path clears it by ``choose_margin_m``;
   otherwise the cheapest candidate that clears by that much, keeps the CoM
   ``balance_margin_m`` inside the polygon and every joint within ``MAX_SPEED_FRACTION`` of
   its speed limit; if none does, the one that clears most, or,
   where every one would be hit, the one closest to clearing of those the sphere would
   first touch on the least vulnerable part (the hit score's weights: a forearm rather
   than the chest); mid-flight the one held so far (swapping one that does not clear for
   another sends the body back and forth as a noisy estimate flips, and a body sent so can
   fall). The candidates are measured cheapest first, a chunk at a time, and the search
   stops at the first chunk with one that clears. Balance counts the way back too: the
   task returns the body to neutral once the sphere has passed, and a return begun while
   a deep crouch still goes down can tip the human over, so every candidate is also let
   go in the twin at 0.1-0.9 s in 0.1 s steps when the candidates are recorded
   (``ways_back``), and a choice whose release near the time the sphere will leave the
   body falls, or runs a joint past that speed, is struck off for the throw.
5. It holds the choice while the sphere flies (checked again every tick with the new
   estimate; a choice that still clears by ``keep_margin_m`` is kept: hysteresis), and
   lets go once the sphere's remaining path no longer comes near the body; with no sphere
   seen the body holds neutral anyway (``ActionMap.hold_neutral``).

A new choice made mid-flight (the estimate changed and the held one no longer clears, or
the sphere is seen again after the tracker lost it while the body was away from neutral)
assumes that the body first holds its current pose (``Twin.pose`` of the observed joint
angles) for as long as its servos would need to bring back to neutral the joints the
candidate moves the other way or not at all, then moves as the candidate does from the
still pose; the held choice itself continues along its own recorded motion. While a best
effort is held (nothing cleared), a few more candidates are measured against each new
estimate, in turn, and the first that clears is taken.

``last_choice`` holds each simulation's latest ``Choice`` (the pose, its predicted
clearance and effort, and why), ``decisions`` each episode's choices other than "held";
``explain(i)`` says the latest in one line, and ``python -m sim.planner`` prints the first
choice and the outcome of each of a set of throws.

What limits it: a candidate is one pose held from the moment it is chosen, so the planner
cannot reach what only a change of pose in flight dodges (the shipped rig policy dodges the
paper's scenarios 8 and 9, which no held pose does), nor poses between the grid's levels;
its prediction is exact in the twin (true sphere state, the twin's own motion) but not on a
real rig, whose servos differ from the twin's and whose tracker is noisy.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numba
import numpy as np
from mujoco import batch as mjbatch

import sim.actions
import sim.balance_guard
import sim.perturbation
from sim import cache
from sim.actions import ACTION_NAMES
from sim.balance_guard import guard_targets
from sim.config import load_config
from sim.description import Description
from sim.geometry import BOX, CAPSULE, GRAVITY, part_distances, posed_part_distance
from sim.observation import OBSERVATION_NAMES, PASS_HORIZON_S
from sim.perturbation import Perturbation, TwinChanges
from sim.rewards import RewardBodies, equation1, step_alphas
from sim.twin import BodyPose, Twin

PLANNER_FIXED_JOINTS = ("neck_yaw",)
"""Joints the candidate grid leaves at neutral (turning the head about the vertical moves
no part out of a path), as ``tools/dodge_ceiling.py``'s grid does."""
LEVELS = (-1.0, 0.0, 1.0)
"""Action levels of each waist and neck joint in the candidate grid (their limits, neutral).
Halves too for the waist pitch and roll (2,025 candidates rather than 729) dodged 31.7% of
300 development throws against 31.3%: the grid's resolution is not what limits the planner."""
CROUCH_LEVELS = (0.0, 0.5, 1.0)
"""Crouch levels of the candidate grid. The half crouch kept some dodges a damped servo
could not balance in full, when the balance was checked for one (``BALANCE_VARIANTS``):
with it the planner dodged 33.0% of the development throws, without it 30.3%. Since, it
neither gains nor costs (39.2% of the 600 with it, 39.7% without; 8.0 against 8.2 rad of
joint travel per throw; 0.5 points is a quarter of a standard error): kept."""
CHOOSE_MARGIN_M = 0.03
"""A candidate (the still body included) must clear the predicted path by this to be chosen:
above the path sampling's error (about 1 cm) and the twin's servo sag."""
KEEP_MARGIN_M = 0.015
"""A held choice is kept while it still clears the newest prediction by this (hysteresis)."""
BALANCE_MARGIN_M = 0.01
"""A candidate's CoM must stay this far inside the support polygon over its whole motion
(recorded behind the balance guard, ``sim.balance_guard``, whose 2 cm floor trims the last
of many motions). Before the recorded motions went through the guard, at 2 cm it dodged
32.5% of the 600 development throws rather than 34.8%; since, at 0.5 cm the same 41.8%."""
PATH_SPACING_M = 0.02
"""Largest spacing of the predicted path's points (a point sits at most half a spacing from
the path's closest approach)."""
NEAR_M = 0.05
"""Path points farther than this (plus the sphere's radius) from every place a part can reach
are left out of the clearance: they cannot touch anything."""
TRAJECTORY_S = 1.0
"""How long each candidate's motion from the still pose is recorded; every candidate has
arrived and settled by then, and later path points meet its final pose."""
REPLAN_DROP_M = 0.01
"""A held best effort (one that clears by less than ``KEEP_MARGIN_M``) is chosen again from
all candidates only when the newest prediction puts it this much closer than when it was
chosen; otherwise it is kept, and ``LOOK_AGAIN`` more candidates are measured each tick."""
LOOK_AGAIN = 64
"""Candidates measured each tick, in turn round the grid cheapest first, while a best effort
is held: a later, better estimate may show one that clears. The whole grid each tick would
dodge a little more under a noisy tracker (27.3% rather than 27.0% of the development
throws at 30 Hz with 20 mm) but a whole search takes 7-8 ms of ``hil run``'s 20 ms tick
(25-40 ms at load 2 before the clearances were compiled)."""
STILL_TOLERANCE_RAD = math.radians(3.0)
"""At first sight a body whose joints are all this close to neutral stands still (in its
recorded still pose); otherwise the track was lost and found again mid-dodge."""
AT_REST_RAD_S = 0.05
"""A body still at neutral whose joints all move slower than this, rad/s (the crouch in
shares/s), has not begun the chosen motion: the threat gate holds it. One tick after a
command the servos' profile has them at 0.5-0.8 rad/s; a Dynamixel's present velocity
comes in steps of 0.024 rad/s. A body read as moving when it is not is planned for as
before this check: as if into its motion."""
PREDICTED_M = 0.002
PREDICTED_M_S = 0.02
"""A sphere this close (m, m/s) to where the last tick's prediction put it flies as
predicted: the held choice's clearance is unchanged and is not measured again."""
EVALUATE_CHUNK = 64
"""Candidates measured at a time, cheapest first: the search stops at the first chunk with
one that clears, whose cheapest is then the cheapest of all that clear."""
RELEASE_S = np.round(np.arange(0.1, 1.0, 0.1), 2)
"""Times after the choice at which a chosen candidate's balance is also checked on the way
back to neutral (spheres pass 0.2-1.5 s after the launch; by 1 s every pose has settled)."""
RETURN_S = 1.0
"""How long the way back is followed. The human's falls in the twin as described come within
0.3 s of letting go; under twice the damping the way back is slower, and followed for 0.6 s
only, the rig's planner fell in 2 of 200 development throws at damping x2 (none with 1.0)."""
RELEASE_WINDOW_S = 0.15
"""The release times checked are those this close to the sphere's leaving the body's
reach: the task lets go at its pass, which is about then."""
AS_DESCRIBED = Perturbation()
"""The twin as its description builds it (no change)."""
BALANCE_VARIANTS = (Perturbation(mass_scale=1.2),)
"""Changes of the twin that every balance check also holds for (each alone; the top of
training's randomisation). A body 20% heavier: a rig heavier than its description; under
it the human's planner fell in 9 of 200 development throws, in none with this check
(42.5% dodged clean either way). Twice the damping (a warm servo's back-EMF, under which
the legs lag the waist and a crouch with a full waist pitch fell in 26 of 64 development
throws) was checked too until the balance guard (``sim.balance_guard``) stopped those
falls: it refused that crouch and the ways back from it, and the rig's planner dodged
34.8% of the 600 development throws clean rather than 39.2% now, 33.2% at damping x2
rather than 36.5%, with no falls either way over the robustness matrix. The price, under
twice the damping only: the ways back from its deeper poses are slower and the guard
holds some of them a while, and 69% of those dodges are back at neutral within 1 s (100%
with the check). The human's planner is unchanged by it."""
MAX_SPEED_FRACTION = 0.99
"""A candidate whose recorded motion from the still pose takes a joint past this fraction of
its speed limit is not chosen. The servos' profile runs at 0.85 of each limit, but in 46 of
the rig's 636 balanced poses (20 of the human's 490), every one of the rig's with the
waist turned, pitched and rolled at once, the joints push each other to 0.99-1.02 of it.
Struck off, the rig's planner dodged the same 41.8% of the 600 development throws, with the
same hit score, and peaked at 0.99 of a limit rather than 1.01 (5 throws over 1.0 before,
none after). A way back near the time the sphere leaves must keep within it too
(``_safe_return``): let go at some release time, 26 of the rig's allowed poses ran a knee to
up to 1.04 (from a crouch with the waist turned). With both the planner peaks at 0.96-0.99
on every held-out family, the rig's and the human's."""
TRAVEL_COST_PER_RAD = 0.001
"""Effort per radian of joint travel (breaks ties between poses of equal step price)."""

_VISIBLE = OBSERVATION_NAMES.index("sphere_visible")
_SPHERE = OBSERVATION_NAMES.index("sphere_x")
_SPHERE_V = OBSERVATION_NAMES.index("sphere_vx")
_DISTANCE = OBSERVATION_NAMES.index("sphere_distance")
_COM = OBSERVATION_NAMES.index("com_x")
_COM_DZ = OBSERVATION_NAMES.index("com_dz")
_UPPER = slice(OBSERVATION_NAMES.index("waist_yaw"), OBSERVATION_NAMES.index("neck_roll") + 1)
_RATES = slice(OBSERVATION_NAMES.index("crouch_rate"), OBSERVATION_NAMES.index("neck_roll_vel") + 1)
_CROUCH = OBSERVATION_NAMES.index("crouch")


def candidate_grid(fixed: tuple[str, ...] = PLANNER_FIXED_JOINTS,
                   levels: tuple[float, ...] = LEVELS,
                   crouch_levels: tuple[float, ...] = CROUCH_LEVELS) -> np.ndarray:
    """Return candidate actions (n, 7): every combination of ``crouch_levels`` and, for each
    waist and neck joint not in ``fixed`` (held at 0), ``levels``; the first is neutral."""
    grid = [crouch_levels if name == "crouch" else (0.0,) if name in fixed else levels
            for name in ACTION_NAMES]
    actions = np.array(list(itertools.product(*grid)), dtype=np.float32)
    neutral = np.nonzero(~actions.any(axis=1))[0]
    if not len(neutral):
        raise ValueError("the candidate grid must contain the neutral pose (level 0)")
    order = np.r_[neutral[:1], np.delete(np.arange(len(actions)), neutral[:1])]
    return actions[order]


@dataclass(frozen=True)
class Candidates:
    """Candidate poses and their recorded motion from the still pose.

    ``actions`` (c, 7); ``centers`` (c, s, n_parts, 3) m and ``rotations`` (c, s, n_parts,
    3, 3) the parts' poses after 0 .. s-1 physics steps of ``step_s`` s holding the
    candidate's targets; ``min_com_margin`` (c,) m the CoM's least margin inside the support
    polygon over that motion; ``peak_speed`` (c,) the fastest joint's peak speed over it, a
    fraction of that joint's limit; ``effort`` (c,) the price of holding the pose (0 for the
    neutral candidate, index 0); ``reach_centers``, ``reach_half`` (n_parts, 3) m the box
    each part's centre stays in over every recorded pose and ``reach_bound`` (n_parts,) m
    how far the part reaches from its centre; ``return_margins`` (c, len(RELEASE_S)) m the
    CoM's least margin on the way back to neutral when let go at each of ``RELEASE_S``
    (``ways_back``; -inf for a candidate that does not keep its balance held) and
    ``return_peaks`` (c, len(RELEASE_S)) the fastest joint's peak speed over that motion, a
    fraction of its limit (inf for such a candidate).
    """

    actions: np.ndarray
    centers: np.ndarray
    rotations: np.ndarray
    min_com_margin: np.ndarray
    peak_speed: np.ndarray
    effort: np.ndarray
    step_s: float
    reach_centers: np.ndarray
    reach_half: np.ndarray
    reach_bound: np.ndarray
    return_margins: np.ndarray
    return_peaks: np.ndarray

    @property
    def n_steps(self) -> int:
        return self.centers.shape[1]


def _guard_lookahead(twin: Twin) -> float:
    """Return the balance guard's lookahead, s, of ``twin``'s task config."""
    return load_config(twin.desc.name).episode.guard_lookahead_s


def _rollout(twin: Twin, targets: np.ndarray, release_s: np.ndarray, duration_s: float,
             on_step: Callable[[Callable[[], BodyPose], np.ndarray], None],
             lookahead_s: float, nthread: int = 1, variant: Perturbation = AS_DESCRIBED
             ) -> np.ndarray:
    """Hold ``targets`` (k, n_joints) rad from the still pose in the twin, each simulation
    until its ``release_s`` (k,) s and then neutral, for ``duration_s``; call ``on_step``
    after every physics step with a function that returns the poses and with the CoMs
    (k, 3) m. ``lookahead_s`` is the balance guard's (``_guard_lookahead``). Return (k,)
    the fastest joint's peak speed over the motion, a fraction of that joint's limit, at
    every physics step (``sim.evaluate`` samples it after each control step).

    The setpoints move as in ``sim.dodge.DodgeTask.step`` (the servos' profile, behind the
    balance guard), one simulation per row on a
    ``mujoco.batch.Batch``; the sphere stays parked. The twin's servos and body are changed
    by ``variant`` (``sim.perturbation.TwinChanges``).
    """
    k = len(targets)
    desc = twin.desc
    dt, substeps = desc.control_period, desc.n_substeps
    b = mjbatch.Batch(twin.model, k, nthread=nthread, persistent=True)
    changes = TwinChanges(twin, b, variant)
    for i in range(k):
        changes.apply(i, variant)
    qpos, qvel, act, ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("act"), b.bind("ctrl")
    geom_xpos, geom_xmat = b.bind("geom_xpos"), b.bind("geom_xmat")
    xmat, subtree_com = b.bind("xmat"), b.bind("subtree_com")
    ids = np.arange(k)
    b.reset(ids)
    qpos[np.ix_(ids, twin.joint_qpos)] = twin.still_q
    qa, da = twin.ball_qpos, twin.ball_dof

    def park() -> None:
        qpos[:, qa:qa + 3] = twin.parking
        qpos[:, qa + 3:qa + 7] = (1, 0, 0, 0)
        qvel[:, da:da + 6] = 0

    park()
    b.forward(ids)
    velocity = np.zeros((k, twin.n_joints))

    def pose() -> BodyPose:
        return twin.pose_of(geom_xpos, geom_xmat, xmat, subtree_com)

    root = twin.root_body
    limit = np.asarray(desc.max_speed, dtype=float)
    peak = np.zeros(k)
    on_step(pose, subtree_com[:, root])
    margin = previous_margin = twin.polygon.signed_margin(subtree_com[:, root, :2])
    for step in range(round(duration_s / dt)):
        released = step * dt >= release_s
        goal, _ = guard_targets(np.where(released[:, None], 0.0, targets), act, margin,
                                previous_margin, dt, lookahead_s)
        setpoint, velocity = twin.actions.step_setpoints(act, velocity, goal, dt,
                                                         returning=released)
        ctrl[:] = (setpoint - act) / dt
        park()
        for _ in range(substeps):
            b.step(nstep=1, stage=mujoco.mjtStage.mjSTAGE_POS)
            on_step(pose, subtree_com[:, root])
            np.maximum(peak, (np.abs(qvel[:, twin.joint_dof]) / limit).max(axis=1), out=peak)
        previous_margin, margin = margin, twin.polygon.signed_margin(subtree_com[:, root, :2])
    return peak


def record_candidates(twin: Twin, actions: np.ndarray, duration_s: float = TRAJECTORY_S,
                      nthread: int = 1) -> Candidates:
    """Hold each of ``actions`` (c, 7) from the still pose in the twin; record the motion
    (``_rollout``) every physics step for ``duration_s``, and the way back to neutral of
    each candidate that keeps its balance held (``ways_back``)."""
    targets = twin.actions.targets(actions)
    centers, rotations, margins = [], [], []
    final: list[BodyPose] = []

    def record(get_pose: Callable[[], BodyPose], com: np.ndarray) -> None:
        pose = get_pose()
        centers.append(pose.part_centers.astype(np.float32))
        rotations.append(pose.part_rotations.astype(np.float32))
        margins.append(twin.polygon.signed_margin(pose.com[:, :2]))
        final[:] = [BodyPose(pose.part_centers.copy(), pose.part_rotations.copy(),
                             pose.body_rotations.copy(), pose.com.copy())]

    lookahead_s = _guard_lookahead(twin)
    peak = _rollout(twin, targets, np.full(len(targets), np.inf), duration_s, record,
                    lookahead_s, nthread)
    least = np.stack(margins, axis=1).min(axis=1)
    for variant in BALANCE_VARIANTS:  # the balance must hold for a changed twin too
        margins.clear()
        _rollout(twin, targets, np.full(len(targets), np.inf), duration_s,
                 lambda get_pose, com: margins.append(twin.polygon.signed_margin(com[:, :2])),
                 lookahead_s, nthread, variant)
        least = np.minimum(least, np.stack(margins, axis=1).min(axis=1))
    c = np.stack(centers, axis=1)
    r = np.stack(rotations, axis=1)
    shapes = twin.shapes
    bound = np.where(shapes.types == BOX, np.linalg.norm(shapes.sizes, axis=1),
                     shapes.sizes[:, 0] + np.where(shapes.types == CAPSULE, shapes.sizes[:, 1], 0))
    low, high = c.min(axis=(0, 1)), c.max(axis=(0, 1))
    return_margins, return_peaks = _ways_back(twin, np.asarray(actions), least > 0,
                                              lookahead_s, nthread)
    return Candidates(
        actions=np.asarray(actions, dtype=np.float32), centers=c, rotations=r,
        min_com_margin=least, peak_speed=peak,
        effort=holding_effort(twin, final[0], targets),
        step_s=twin.desc.control_period / twin.desc.n_substeps,
        reach_centers=(low + high) / 2, reach_half=(high - low) / 2, reach_bound=bound,
        return_margins=return_margins, return_peaks=return_peaks)


def _ways_back(twin: Twin, actions: np.ndarray, held: np.ndarray, lookahead_s: float,
               nthread: int) -> tuple[np.ndarray, np.ndarray]:
    """Return ``Candidates.return_margins`` and ``return_peaks`` for ``actions`` (c, 7), of
    which those ``held`` (c,) keep their balance: ``ways_back`` (20-45 s for the default
    grid), kept in
    ``sim.cache`` under the twin's model, its setpoints' paces, the guard's ``lookahead_s``,
    the inputs and this code."""
    # The setpoints' profile and return speeds (the description's fractions) are not in the
    # model's XML, and they shape every way back.
    paces = b"".join(np.ascontiguousarray(getattr(twin.actions, f.name), dtype=float).tobytes()
                     for f in dataclasses.fields(twin.actions))
    key = cache.cache_key(twin.spec.to_xml(), paces, actions.tobytes(), held.tobytes(),
                          RELEASE_S.tobytes(), repr((RETURN_S, BALANCE_VARIANTS)),
                          mujoco.__version__,
                          repr(lookahead_s),
                          modules=(sys.modules[__name__], sim.actions, sim.perturbation,
                                   sim.balance_guard))
    shape = (2, len(actions), len(RELEASE_S))
    both = cache.load("planner-returns", key, shape)
    if both is None:
        print(f"planner: letting each of {int(held.sum())} {twin.desc.name} poses go in the twin "
              f"to check its way back to neutral (once; kept in {cache.cache_dir()})",
              file=sys.stderr, flush=True)
        both = np.stack([np.full(shape[1:], -np.inf), np.full(shape[1:], np.inf)])
        both[0, held], both[1, held] = ways_back(twin, actions[held], nthread=nthread)
        cache.store("planner-returns", key, both)
    return both[0], both[1]


def ways_back(twin: Twin, actions: np.ndarray, release_s: np.ndarray = RELEASE_S,
              return_s: float = RETURN_S,
              variants: tuple[Perturbation, ...] = (AS_DESCRIBED, *BALANCE_VARIANTS),
              nthread: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Return (c, k) m the CoM's least margin in the support polygon when each of
    ``actions`` (c, 7) is held from the still pose and let go at each of ``release_s`` (k,)
    s, followed ``return_s`` s on the way back to neutral, and (c, k) the fastest joint's
    peak speed over that motion, a fraction of its limit. The task brings the body back once
    the sphere has passed, and a return begun while a deep crouch still goes down can tip it
    over (the human's, let go 0.25-0.5 s into a full crouch with the waist pitched), or run
    a knee past its speed limit (the rig's, from a crouch with the waist turned). The least
    margin and the highest peak over the twin changed by each of ``variants``; one batch of
    c simulations per release time and variant."""
    targets = twin.actions.targets(np.asarray(actions))
    lookahead_s = _guard_lookahead(twin)
    least = np.full((len(targets), len(release_s)), np.inf)
    peak = np.zeros_like(least)
    for j, release in enumerate(np.asarray(release_s, dtype=float)):
        column = least[:, j]

        def track(get_pose: Callable[[], BodyPose], com: np.ndarray,
                  column: np.ndarray = column) -> None:
            np.minimum(column, twin.polygon.signed_margin(com[:, :2]), out=column)

        for variant in variants:
            peak[:, j] = np.maximum(peak[:, j], _rollout(
                twin, targets, np.full(len(targets), release), release + return_s, track,
                lookahead_s, nthread, variant))
    return least, peak


_RECORDED: dict[str, Candidates] = {}


def grid_candidates(twin: Twin) -> Candidates:
    """Return ``record_candidates`` of the default ``candidate_grid`` for ``twin``'s
    description, recorded once per process and description file on two MuJoCo threads
    (the arrays are shared: a planner does not change them)."""
    key = twin.desc.sha256
    if key not in _RECORDED:
        _RECORDED[key] = record_candidates(twin, candidate_grid(), nthread=2)
    return _RECORDED[key]


def holding_effort(twin: Twin, pose: BodyPose, targets: np.ndarray) -> np.ndarray:
    """Return (c,) the price of holding each pose: the paper's step price (Equation 1 summed
    over its terms, with the task's weights) less the first pose's, plus joint travel.

    ``pose`` holds the c poses; ``targets`` (c, n_joints) rad their joint targets.
    """
    desc = twin.desc
    shapes = twin.shapes
    bodies = RewardBodies(thighs=tuple(shapes.index(x) for x in desc.legs),
                          torso=shapes.index(desc.torso), waist=shapes.index(desc.waist_parent),
                          head=shapes.index(desc.head))
    rewards = load_config(desc.name).rewards
    alphas = step_alphas(pose, bodies, twin.polygon, rewards)
    price = -np.sum([equation1(a) for a in alphas.values()], axis=0)
    price = np.maximum(price - price[0], 0.0)
    return np.asarray(price + TRAVEL_COST_PER_RAD * np.abs(targets).sum(axis=1))


@dataclass(frozen=True)
class Choice:
    """One simulation's choice at one tick.

    ``candidate`` the index into the planner's candidates; ``action`` (7,); ``clearance_m``
    its predicted clearance (inf: the path comes near no part); ``still_clearance_m`` the
    still body's; ``effort`` its price; ``feasible`` how many candidates cleared the choice
    margin among the ``measured`` cheapest (the search stops at the first chunk of
    candidates with one that clears); ``reason`` one of ``clear`` (no motion needed),
    ``dodge``, ``best effort`` (none clears; the one that comes closest to clearing, or
    takes the hit on the least vulnerable part),
    ``held`` (kept from a tick before), ``passed`` (the sphere's path no longer comes near
    the body); ``hit_part`` the part a best effort expects the sphere on ("" for none).
    """

    candidate: int
    action: np.ndarray
    clearance_m: float
    still_clearance_m: float
    effort: float
    feasible: int
    reason: str
    tick: int
    radius_m: float
    measured: int = 1
    hit_part: str = ""

    def describe_pose(self) -> str:
        """Return the pose in words: the joints it moves and to which level."""
        moved = [f"{name} {value:+.1f}" for name, value in zip(ACTION_NAMES, self.action,
                                                                strict=True) if value != 0]
        return ", ".join(moved) if moved else "still"

    def explain(self) -> str:
        """Return one line: what the planner chose and why."""
        def cm(x: float) -> str:
            return "never near" if not math.isfinite(x) else f"{100 * x:+.1f} cm"

        head = (f"tick {self.tick}: {self.reason}: {self.describe_pose()} "
                f"(clearance {cm(self.clearance_m)}, effort {self.effort:.3f}; still body "
                f"{cm(self.still_clearance_m)}; sphere radius {100 * self.radius_m:.1f} cm")
        if self.reason == "dodge":
            head += (f"; the cheapest pose that clears: {self.feasible} of the "
                     f"{self.measured} cheapest do")
        if self.hit_part:
            head += f"; taken on the {self.hit_part.replace('_', ' ')}"
        return head + ")"


@dataclass
class _Row:
    """One simulation's plan: the held candidate, when it was chosen, the sphere's radius."""

    candidate: int = 0
    ticks_held: int = 0
    tick: int = 0
    radius_m: float = float("nan")
    committed: bool = False
    expected_m: float = float("inf")
    moved: bool = False
    begun: bool = False
    last_near: int = -1
    looked: int = 0
    next_position: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    next_velocity: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))


class PlannerPolicy:
    """The planner as a ``Policy``: observations (batch, N_OBS) to actions (batch, 7).

    It keeps a plan per row of the batch: rows are taken to be the same simulations from
    call to call (as ``hil eval``'s batches and the runtime's batch of one are); a row's
    plan is dropped when it sees no sphere, which every episode starts with, and all plans
    are dropped when the batch size changes.
    """

    name = "planner"

    def __init__(self, desc: Description | Twin | str, candidates: Candidates | None = None,
                 choose_margin_m: float = CHOOSE_MARGIN_M,
                 keep_margin_m: float = KEEP_MARGIN_M,
                 balance_margin_m: float = BALANCE_MARGIN_M) -> None:
        self.twin = desc if isinstance(desc, Twin) else Twin(desc)
        twin = self.twin
        self.candidates = candidates if candidates is not None else grid_candidates(twin)
        self.choose_margin_m = choose_margin_m
        self.keep_margin_m = keep_margin_m
        self.balance_margin_m = balance_margin_m
        self.allowed = ((self.candidates.min_com_margin > balance_margin_m)
                        & (self.candidates.peak_speed <= MAX_SPEED_FRACTION))
        """(c,) the candidates a choice may take: balanced by ``balance_margin_m`` over their
        motion, and within ``MAX_SPEED_FRACTION`` of every joint's speed limit."""
        self.allowed[0] = True  # the still body
        self._targets = twin.actions.targets(self.candidates.actions)  # (c, n_joints) rad
        self._hit_weight = twin.shapes.hit_weights
        self._order = np.nonzero(self.allowed)[0][np.argsort(
            self.candidates.effort[self.allowed], kind="stable")]
        self._last_near = -1
        self.neutral_com_z = float(twin.pose(np.zeros(twin.n_joints)).com[2])
        self.default_radius_m = float(load_config(twin.desc.name).throws.radius_m[1])
        self.control_steps = twin.desc.n_substeps
        self._rows: list[_Row] = []
        self.decisions: list[list[Choice]] = []
        """Per simulation, this episode's choices other than ``held`` (first sight, new
        choices, the pass)."""
        self.last_choice: list[Choice | None] = []

    # -- the policy ---------------------------------------------------------------------

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        n = obs.shape[0]
        if len(self._rows) != n:
            self._rows = [_Row() for _ in range(n)]
            self.last_choice = [None] * n
            self.decisions = [[] for _ in range(n)]
        action = np.zeros((n, len(ACTION_NAMES)), dtype=np.float32)
        for i in range(n):
            row = self._rows[i]
            if obs[i, _VISIBLE] < 0.5:
                if row.tick:
                    self._rows[i] = _Row()
                continue
            if not row.tick:
                self.decisions[i] = []
            choice = self._decide(obs[i], row)
            self.last_choice[i] = choice
            past = self.decisions[i]
            if choice.reason != "held" and not (choice.reason == "passed" and past
                                                and past[-1].reason == "passed"):
                past.append(choice)
            action[i] = choice.action
        return action

    def explain(self, i: int = 0) -> str:
        """Return simulation ``i``'s latest choice in one line."""
        choice = self.last_choice[i] if i < len(self.last_choice) else None
        return "no sphere seen yet" if choice is None else choice.explain()

    # -- reading the observation --------------------------------------------------------

    def sphere_state(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the sphere's rig-frame position (3,) m and velocity (3,) m/s in ``obs``."""
        com = np.r_[self.twin.polygon.center + obs[_COM:_COM + 2],
                    self.neutral_com_z + obs[_COM_DZ]]
        return com + obs[_SPHERE:_SPHERE + 3], obs[_SPHERE_V:_SPHERE_V + 3].copy()

    def _radius(self, obs: np.ndarray, position: np.ndarray, pose: BodyPose | None) -> float:
        """Return the sphere's radius m: its centre's distance to the body (``pose``, None:
        the recorded still pose) less the observed gap, or the default if that is absurd."""
        c = self.candidates
        centers, rotations = ((c.centers[0, 0], c.rotations[0, 0]) if pose is None
                              else (pose.part_centers, pose.part_rotations))
        d = part_distances(position[None, :], centers, rotations, self.twin.shapes)
        radius = float(d.min()) - float(obs[_DISTANCE])
        return radius if 0.0 < radius < 1.0 else self.default_radius_m

    def _at_rest(self, obs: np.ndarray) -> bool:
        """Return whether the body in ``obs`` stands still at neutral (``AT_REST_RAD_S``)."""
        return bool(np.abs(self._joint_q(obs)).max() <= STILL_TOLERANCE_RAD
                    and np.abs(obs[_RATES]).max() < AT_REST_RAD_S)

    def _joint_q(self, obs: np.ndarray) -> np.ndarray:
        """Return the joint angles (n_joints,) rad in ``obs`` (crouch as its pose's share)."""
        am = self.twin.actions
        q = obs[_CROUCH] * am.crouch_pose
        q[am.upper_index] = obs[_UPPER]
        return np.asarray(q)

    # -- planning -----------------------------------------------------------------------

    def path(self, position: np.ndarray, velocity: np.ndarray, radius: float
             ) -> tuple[np.ndarray, np.ndarray]:
        """Return the predicted path near the body: points (u, m, 3) m grouped by the
        physics step (u,) each group is nearest, counted from now.

        Points are ``PATH_SPACING_M`` apart or closer, up to ``PASS_HORIZON_S`` or the
        sphere's touching the floor; groups with no point near where a part can be are
        dropped.
        """
        c = self.candidates
        h = c.step_s
        steps = np.arange(round(PASS_HORIZON_S / h) + 1)
        t = steps * h
        coarse = self.sphere_at(position, velocity, t)
        floor = np.nonzero(coarse[:, 2] < radius)[0]
        if len(floor):
            steps, coarse = steps[:floor[0] + 1], coarse[:floor[0] + 1]
        # A group spans half a step either side: near if its centre is within half a
        # step's travel of a part's reach.
        speed = np.linalg.norm(velocity + GRAVITY * (steps * h)[:, None], axis=1)
        near = (self._reach_gap(coarse) < (radius + NEAR_M + 0.5 * h * speed)[:, None]).any(axis=1)
        steps = steps[near]
        if not len(steps):
            return np.zeros((0, 1, 3), dtype=np.float32), steps
        m = max(1, math.ceil(float(speed[near].max()) * h / PATH_SPACING_M))
        t = np.maximum((steps[:, None] - 0.5 + (np.arange(m) + 0.5) / m) * h, 0.0)
        return self.sphere_at(position, velocity, t).astype(np.float32), steps

    def sphere_at(self, position: np.ndarray, velocity: np.ndarray, t: np.ndarray
                  ) -> np.ndarray:
        """Return the sphere's positions (..., 3) m at times ``t`` (...) s from now.

        The parabola of the observed state: the twin's sphere lies on it at every physics
        step (``sim.dodge``: its launch and its observed velocity make up for MuJoCo's
        semi-implicit Euler step), as the runtime's estimator fits it.
        """
        tt = np.asarray(t)[..., None]
        return position + velocity * tt + 0.5 * GRAVITY * tt * tt

    def _reach_gap(self, points: np.ndarray) -> np.ndarray:
        """Return (..., n_parts) m: a lower bound of each part's distance from ``points``
        (..., 3) m over every recorded pose (the box its centres span, less its size)."""
        c = self.candidates
        outside = np.maximum(np.abs(points[..., None, :] - c.reach_centers) - c.reach_half, 0.0)
        return np.asarray(np.sqrt((outside**2).sum(axis=-1)) - c.reach_bound)

    def clearances(self, points: np.ndarray, steps: np.ndarray, radius: float,
                   candidates: np.ndarray, start: np.ndarray, delay: np.ndarray | None = None,
                   hold: BodyPose | None = None) -> np.ndarray:
        """Return (k,) m: each candidate's clearance of the path ``points`` (u, m, 3) m
        (``contacts``' first half)."""
        return self.contacts(points, steps, radius, candidates, start, delay, hold)[0]

    def contacts(self, points: np.ndarray, steps: np.ndarray, radius: float,
                 candidates: np.ndarray, start: np.ndarray, delay: np.ndarray | None = None,
                 hold: BodyPose | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Return each candidate's clearance (k,) m of the path ``points`` (u, m, 3) m and
        the part (k,) the sphere of ``radius`` m would touch first (-1: none).

        A path group at physics step ``steps`` (u,) from now meets candidate
        ``candidates[j]`` at its recorded step ``start[j] + steps`` (its last beyond the
        record), or, for the first ``delay[j]`` steps, the pose ``hold`` the body is in now.
        """
        c = self.candidates
        n = len(candidates)
        untouched = (np.full(n, np.inf), np.full(n, -1))
        if not len(steps):
            return untouched
        parts = np.nonzero((self._reach_gap(points) < radius + NEAR_M).any(axis=(0, 1)))[0]
        if not len(parts):
            return untouched
        out, first = np.empty(n), np.empty(n, dtype=np.int64)
        # The held pose in the recorded poses' precision (the kernel takes either in turn).
        held_centers, held_rotations = (c.centers[0, 0], c.rotations[0, 0]) if hold is None \
            else (hold.part_centers.astype(np.float32), hold.part_rotations.astype(np.float32))
        _path_clearances(
            np.ascontiguousarray(points), steps, candidates, start,
            np.zeros(n, dtype=np.int64) if delay is None else delay,
            delay is not None and hold is not None, held_centers, held_rotations, c.centers,
            c.rotations, parts, self.twin.shapes.types, self.twin.shapes.sizes, radius, out,
            first)
        return out - radius, first

    def plan(self, position: np.ndarray, velocity: np.ndarray, radius: float,
             tick: int = 0) -> Choice:
        """Return the choice for a body standing still and a sphere at ``position`` (3,) m
        moving at ``velocity`` (3,) m/s with ``radius`` m."""
        points, steps = self.path(position, velocity, radius)
        n = len(self.candidates.actions)
        return self._search(points, steps, radius, tick, np.zeros(n, dtype=int))

    def _search(self, points: np.ndarray, steps: np.ndarray, radius: float, tick: int,
                start: np.ndarray, delay: np.ndarray | None = None,
                hold: BodyPose | None = None, held: int | None = None) -> Choice:
        """Return the choice among the candidates (``_evaluate``'s arguments); a choice
        whose way back to neutral tips the body over (``_safe_return``) is struck off and
        the search goes on."""
        allowed = self.allowed.copy()
        clearance = np.full(len(self.candidates.actions), np.nan)
        first = np.full(len(self.candidates.actions), -1)
        while True:
            self._evaluate(clearance, first, allowed, points, steps, radius, start, delay,
                           hold, held)
            choice = self._choose(clearance, first, allowed, radius, tick, held, steps)
            if self._safe_return(choice.candidate, steps):
                return choice
            allowed[choice.candidate] = False

    def _safe_return(self, candidate: int, steps: np.ndarray) -> bool:
        """Return whether the body keeps its balance, and its joints within
        ``MAX_SPEED_FRACTION`` of their limits, on the way back from ``candidate`` if let go
        when the sphere leaves: at the release times within ``RELEASE_WINDOW_S`` of the last
        step of ``steps`` (the path's near the body), the last one if that is later
        (``Candidates.return_margins``, ``return_peaks``)."""
        if candidate == 0:
            return True
        c = self.candidates
        leaves = float(steps.max(initial=0)) * c.step_s
        window = np.abs(RELEASE_S - min(leaves, float(RELEASE_S[-1]))) <= RELEASE_WINDOW_S + 1e-9
        return bool(c.return_margins[candidate, window].min() > self.balance_margin_m
                    and c.return_peaks[candidate, window].max() <= MAX_SPEED_FRACTION)

    def _evaluate(self, clearance: np.ndarray, first: np.ndarray, allowed: np.ndarray,
                  points: np.ndarray, steps: np.ndarray, radius: float, start: np.ndarray,
                  delay: np.ndarray | None = None, hold: BodyPose | None = None,
                  held: int | None = None) -> None:
        """Fill ``clearance`` (c,) m and ``first`` (c,) (the part first touched, -1: none)
        for the ``allowed`` (c,) candidates not yet measured (NaN), cheapest first, in chunks
        until one clears by ``choose_margin_m``; those left unmeasured cost more than one that
        clears. ``start``, ``delay``, ``hold`` as in ``contacts``, per candidate; ``held`` is
        measured first."""
        order = self._order
        if held is not None:
            order = np.r_[held, order[order != held]]
        order = order[allowed[order]]
        if (clearance[order] > self.choose_margin_m).any():
            return
        order = order[np.isnan(clearance[order])]
        for lo in range(0, len(order), EVALUATE_CHUNK):
            chunk = order[lo:lo + EVALUATE_CHUNK]
            clearance[chunk], first[chunk] = self.contacts(
                points, steps, radius, chunk, start[chunk],
                None if delay is None else delay[chunk], hold)
            if (clearance[chunk] > self.choose_margin_m).any():
                break

    def _choose(self, clearance: np.ndarray, first: np.ndarray, allowed: np.ndarray,
                radius: float, tick: int, held: int | None, steps: np.ndarray) -> Choice:
        """Return the cheapest ``allowed`` candidate that clears, else the ``held`` one (the
        candidate held so far, None at first sight) if allowed, else the one closest to
        clearing of those the sphere would first touch on the least vulnerable part
        (``first``, -1 for one it would miss; NaN ``clearance``: not measured)."""
        c = self.candidates
        still = float(clearance[0])
        measured = int((~np.isnan(clearance)).sum())
        ok = allowed & (clearance > self.choose_margin_m)
        if ok[0]:
            best, reason = 0, "clear"
        elif ok.any():
            best, reason = int(np.argmin(np.where(ok, c.effort, np.inf))), "dodge"
        elif held is not None and allowed[held]:
            # Nothing clears: keep the held pose rather than swap it for another that does
            # not clear either. Under a noisy tracker the closest to clearing flips from tick
            # to tick (the waist pitched forward, then back), and a body sent back and forth
            # mid-flight falls: with the swap the human fell in 17 of 200 development throws
            # at 60 Hz with 10 mm of noise, 11 at 30 Hz with 20 mm; without it 7 and 6.
            best, reason = held, "best effort"
        else:
            # A miss weighs nothing, so one that clears by less than the margin still wins.
            measured_allowed = allowed & ~np.isnan(clearance)
            weight = np.where(first >= 0, self._hit_weight[first], 0.0)
            score = np.where(measured_allowed, clearance, -np.inf)
            best = int(np.lexsort((-score, np.where(measured_allowed, weight, np.inf)))[0])
            reason = "best effort"
        choice = self._choice(best, float(clearance[best]), still, int(ok.sum()), reason, tick,
                              radius, measured, int(first[best]))
        self._last_near = tick * self.control_steps + int(steps.max(initial=0))
        return choice

    def _choice(self, candidate: int, clearance: float, still: float, feasible: int,
                reason: str, tick: int, radius: float, measured: int = 1,
                hit_part: int = -1) -> Choice:
        c = self.candidates
        return Choice(candidate, c.actions[candidate].copy(), clearance, still,
                      float(c.effort[candidate]), feasible, reason, tick, radius, measured,
                      self.twin.shapes.names[hit_part] if hit_part >= 0 else "")

    def _decide(self, obs: np.ndarray, row: _Row) -> Choice:
        """Return this tick's choice for one simulation, updating its plan ``row``."""
        position, velocity = self.sphere_state(obs)
        tick = row.tick
        row.tick += 1
        if not row.committed:
            row.committed = True
            self._expect(row, position, velocity)
            q = self._joint_q(obs)
            if np.abs(q).max() <= STILL_TOLERANCE_RAD:
                # First sight, the body still (it holds neutral until the sphere flies).
                row.radius_m = self._radius(obs, position, None)
                choice = self.plan(position, velocity, row.radius_m, tick)
                self._hold(row, choice)
                return choice
            # Seen again after the track was lost (the body was on its way back to neutral):
            # every candidate starts once the body could be back.
            now = self.twin.pose(q)
            row.radius_m = self._radius(obs, position, now)
            row.moved = True
            points, steps = self.path(position, velocity, row.radius_m)
            n = len(self.candidates.actions)
            choice = self._search(points, steps, row.radius_m, tick, np.zeros(n, dtype=int),
                                  self._catch_up_steps(obs), now)
            self._hold(row, choice)
            return choice
        radius = row.radius_m
        if row.candidate != 0 and not row.begun:
            row.begun = not self._at_rest(obs)
            if not row.begun:
                # The chosen motion has not begun: the threat gate holds the body at neutral
                # until the sphere as seen threatens it (at 30 Hz with 20 mm of noise 11
                # ticks after first sight on average), or the command is still on its way
                # (an action delay). Choose again from the still pose with the newest
                # estimate rather than take the body to be that far into its recorded motion.
                self._expect(row, position, velocity)
                row.moved = False
                choice = self.plan(position, velocity, radius, tick)
                self._hold(row, choice)
                return choice
        held, at = row.candidate, min(row.ticks_held * self.control_steps,
                                      self.candidates.n_steps - 1)
        row.ticks_held += 1
        as_predicted = (np.abs(position - row.next_position).max() < PREDICTED_M
                        and np.abs(velocity - row.next_velocity).max() < PREDICTED_M_S)
        self._expect(row, position, velocity)
        if as_predicted and tick * self.control_steps <= row.last_near:
            # The sphere flies as predicted and the body moves as recorded: nothing changed.
            return self._choice(held, row.expected_m, np.nan, 0, "held", tick, radius)
        points, steps = self.path(position, velocity, radius)
        if not len(steps):
            choice = self._choice(0, np.inf, np.inf, 0, "passed", tick, radius)
            if held != 0:
                self._hold(row, choice)
            row.last_near = -1
            return choice
        row.last_near = tick * self.control_steps + int(steps.max())
        mine = float(self.clearances(points, steps, radius, np.array([held]),
                                     np.array([at]))[0])
        if mine > self.keep_margin_m:
            # Still clears: hold it.
            row.expected_m = mine
            return self._choice(held, mine, np.nan, 0, "held", tick, radius)
        if mine > row.expected_m - REPLAN_DROP_M:
            # A best effort, no worse than expected: hold it unless one of the next few
            # candidates clears.
            better = self._look_again(row, obs, points, steps, tick)
            if better is None:
                row.expected_m = mine
                return self._choice(held, mine, np.nan, 0, "held", tick, radius)
            self._hold(row, better)
            return better
        # The held choice no longer clears: choose again from where the body is.
        n = len(self.candidates.actions)
        start = np.zeros(n, dtype=int)
        if not row.moved:
            # Still standing: every candidate starts from the still pose now.
            choice = self._search(points, steps, radius, tick, start)
        else:
            delay = self._catch_up_steps(obs)
            delay[held] = 0
            start[held] = at
            choice = self._search(points, steps, radius, tick, start, delay,
                                  self.twin.pose(self._joint_q(obs)), held)
        if choice.candidate != held:
            self._hold(row, choice)
        else:
            row.expected_m = choice.clearance_m
        return choice

    def _look_again(self, row: _Row, obs: np.ndarray, points: np.ndarray, steps: np.ndarray,
                    tick: int) -> Choice | None:
        """Return the cheapest of the next ``LOOK_AGAIN`` candidates (in turn round the
        allowed ones, cheapest first; the held one left out) that clears the path
        ``points``, ``steps`` by ``choose_margin_m`` from where the body is in ``obs`` and
        comes back in balance, or None."""
        order = self._order[self._order != row.candidate]
        chunk = np.roll(order, -(row.looked % len(order)))[:LOOK_AGAIN]
        row.looked += len(chunk)
        delay, hold = ((self._catch_up_steps(obs)[chunk], self.twin.pose(self._joint_q(obs)))
                       if row.moved else (None, None))
        clearance = self.clearances(points, steps, row.radius_m, chunk,
                                    np.zeros(len(chunk), dtype=int), delay, hold)
        for j in np.nonzero(clearance > self.choose_margin_m)[0]:
            if self._safe_return(int(chunk[j]), steps):
                self._last_near = tick * self.control_steps + int(steps.max())
                return self._choice(int(chunk[j]), float(clearance[j]), np.nan, 1, "dodge",
                                    tick, row.radius_m, len(chunk))
        return None

    def _expect(self, row: _Row, position: np.ndarray, velocity: np.ndarray) -> None:
        """Store where the sphere will be at the next tick if it flies freely."""
        dt = self.twin.desc.control_period
        row.next_position = self.sphere_at(position, velocity, np.asarray(dt))
        row.next_velocity = velocity + GRAVITY * dt

    def _hold(self, row: _Row, choice: Choice) -> None:
        """Start holding ``choice`` in ``row`` (its first step is the coming one)."""
        row.candidate, row.ticks_held, row.expected_m = choice.candidate, 1, choice.clearance_m
        row.moved |= choice.candidate != 0
        row.last_near = self._last_near

    def _catch_up_steps(self, obs: np.ndarray) -> np.ndarray:
        """Return (c,) the physics steps each candidate's recorded motion from the still pose
        waits, the body holding its pose in ``obs``, before it stands for the body's motion.

        A joint the candidate moves the other way, or holds at neutral, must first come back
        to neutral: the time its servo needs for that from rest, at its profile speed and
        acceleration limit (the planner still acts, so not at the slower
        ``ActionMap.return_speed`` of the hold). A joint already on its way to the
        candidate's target is taken to be on the recorded motion, where it is, if anything,
        ahead. Waiting for the slowest joint for every candidate alike, a replan after a
        first, noisy choice found nothing that cleared and held a best effort to the pass
        (``hil/policies/MODEL_CARD.md``, "The planner under a noisy tracker").
        """
        q = self._joint_q(obs)
        d = np.abs(q)
        v, a = self.twin.actions.profile_speed, self.twin.actions.max_acceleration
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.nan_to_num(np.where(d < v * v / a, 2 * np.sqrt(d / a), d / v + v / a))
        on_its_way = (np.sign(self._targets) == np.sign(q)) & (self._targets != 0)
        back = np.where(on_its_way, 0.0, t).max(axis=1)
        return np.ceil(back / self.candidates.step_s).astype(int)


@numba.njit(cache=True, nogil=True)
def _path_clearances(points: np.ndarray, steps: np.ndarray, candidates: np.ndarray,
                     start: np.ndarray, delay: np.ndarray, waiting: bool,
                     hold_centers: np.ndarray, hold_rotations: np.ndarray,
                     centers: np.ndarray, rotations: np.ndarray, parts: np.ndarray,
                     types: np.ndarray, sizes: np.ndarray, radius: float, out: np.ndarray,
                     first: np.ndarray) -> None:
    """Fill ``out`` (k,) with the least distance m of the path ``points`` (u, m, 3) to the
    ``parts`` of each of ``candidates`` (k,) (``PlannerPolicy.clearances``, before the
    radius), and ``first`` (k,) with the part the path touches first (the nearest of the
    first path group within ``radius`` m of one; -1 where none is): path group g meets
    candidate j's recorded pose ``centers``, ``rotations`` (c, s, n, 3[, 3]) at step
    ``start[j] + steps[g] - delay[j]`` (at least 0, at most the last), or, ``waiting`` and
    ``steps[g] < delay[j]``, the held pose ``hold_centers``, ``hold_rotations`` (n, 3[, 3]).
    Compiled: one pass, no gathered copies of the poses."""
    last = centers.shape[1] - 1
    for j in range(candidates.shape[0]):
        best = np.inf
        first[j] = -1
        for g in range(steps.shape[0]):
            held = waiting and steps[g] < delay[j]
            s = min(max(start[j] + steps[g] - delay[j], 0), last)
            nearest, nearest_part = np.inf, -1
            for p in parts:
                if held:
                    cen, rot = hold_centers[p], hold_rotations[p]
                else:
                    cen, rot = centers[candidates[j], s, p], rotations[candidates[j], s, p]
                least = np.inf
                for m in range(points.shape[1]):
                    least = min(least, posed_part_distance(
                        points[g, m, 0], points[g, m, 1], points[g, m, 2], cen, rot,
                        types[p], sizes[p]))
                if least < nearest:
                    nearest, nearest_part = least, p
            best = min(best, nearest)
            if first[j] < 0 and nearest < radius:
                first[j] = nearest_part
        out[j] = best


def main(argv: list[str] | None = None) -> None:
    """Print, for each throw, what the planner chose at first sight and what happened.

    ``python -m sim.planner [--description rig] [--random 10 --seed 7] [--scenarios]``
    """
    import argparse

    from sim.evaluate import MAX_BATCH, run_throws, scenario_throws
    from sim.throws import ThrowSampler, load_scenarios

    parser = argparse.ArgumentParser(description=main.__doc__.splitlines()[0] if main.__doc__
                                     else None)
    parser.add_argument("--description", default="rig")
    parser.add_argument("--random", type=int, default=10, metavar="N")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--scenarios", action="store_true", help="the paper's 17 instead")
    args = parser.parse_args(argv)
    twin = Twin(args.description)
    config = load_config(twin.desc.name)
    still = twin.still_pose
    sampler = ThrowSampler(config.throws, twin.shapes, (still.part_centers, still.part_rotations))
    throws = (scenario_throws(load_scenarios(), sampler) if args.scenarios else
              sampler.sample_many(np.random.default_rng(args.seed), args.random))
    planner = PlannerPolicy(twin)
    for lo in range(0, len(throws), MAX_BATCH):
        results = run_throws(twin, config, planner, throws[lo:lo + MAX_BATCH])
        for i, result in enumerate(results):
            decisions = planner.decisions[i]
            why = decisions[0].explain() if decisions else "never saw the sphere"
            print(f"{lo + i:>4} {result.target}:{result.side} {result.outcome}"
                  f"{' ' + result.hit_part if result.hit_part else ''}"
                  f" (clearance {100 * result.clearance_m:+.1f} cm): {why}")


if __name__ == "__main__":
    main()
