"""The balance guard: the body stops where it is when its centre of mass heads out of the feet."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hil.backend import JointState
from hil.policy_runner import PolicyRunner
from sim import dodge
from sim.balance_guard import GUARD_LOOKAHEAD_S, GUARD_MARGIN_M, guard_targets
from sim.config import EpisodeConfig, load_config
from sim.dodge import FELL, DodgeTask
from sim.evaluate import run_throws, summarize
from sim.observation import OBSERVATION_NAMES
from sim.perturbation import Perturbation
from sim.policy import load_policy
from sim.throws import ThrowSampler
from sim.twin import Twin

COM_MARGIN = OBSERVATION_NAMES.index("com_margin")
DT = 0.02
LEANING = np.array([1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0], dtype=np.float32)
"""A full crouch with the waist and neck pitched fully forward."""


def _throws_at_the_body(rig: Twin, n: int) -> list:
    """Return ``n`` throws of the rig's envelope that hit the still body (seed 5)."""
    config = load_config("rig").throws
    still = rig.still_pose
    sampler = ThrowSampler(dataclasses.replace(config, near_miss_fraction=0.0), rig.shapes,
                           (still.part_centers, still.part_rotations))
    return sampler.sample_many(np.random.default_rng(5), n)


def test_only_a_margin_shrinking_under_the_floor_within_the_lookahead_is_held() -> None:
    targets = np.array([[1.0, 2.0]] * 4)
    hold = np.array([[0.5, np.nan]] * 4)
    ticks = GUARD_LOOKAHEAD_S / DT
    drop = 0.002  # m per tick
    margin = np.array([
        GUARD_MARGIN_M + drop * ticks - 0.001,  # shrinking, under the floor within the lookahead
        GUARD_MARGIN_M + drop * ticks + 0.001,  # shrinking, still above it by then
        GUARD_MARGIN_M - 0.01,  # under the floor but growing
        -0.01,  # outside the polygon and not moving: nothing to brake
    ])
    previous = margin + np.array([drop, drop, -drop, 0.0])
    guarded_targets, guarded = guard_targets(targets, hold, margin, previous, DT,
                                             GUARD_LOOKAHEAD_S)
    np.testing.assert_array_equal(guarded, [True, False, False, False])
    np.testing.assert_array_equal(guarded_targets[0], [0.5, 2.0])  # a non-finite hold keeps
    np.testing.assert_array_equal(guarded_targets[1:], targets[1:])


def _run_leaning(rig: Twin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ask for ``LEANING`` at 16 throws at the body, under twice the damping; return
    whether each fell, its least margin, m, and its largest joint excursion, deg."""
    task = DodgeTask(rig, load_config("rig"), 16, variation=Perturbation(damping_scale=2.0))
    obs = task.reset(np.arange(16), _throws_at_the_body(rig, 16))
    running = np.ones(16, dtype=bool)
    fell = np.zeros(16, dtype=bool)
    least = obs[:, COM_MARGIN].astype(float)
    moved = np.zeros(16)
    for _ in range(60):
        result = task.step(np.repeat(LEANING[None], 16, axis=0))
        least = np.where(running, np.minimum(least, result.obs[:, COM_MARGIN]), least)
        q = np.degrees(np.abs(task.qpos[:, rig.joint_qpos] - rig.still_q).max(axis=1))
        moved = np.where(running, np.maximum(moved, q), moved)
        fell |= running & (result.outcome == FELL)
        running &= ~(result.terminated | result.truncated)
    return fell, least, moved


def test_a_policy_asking_for_a_motion_out_of_balance_does_not_fall(
        rig: Twin, monkeypatch: pytest.MonkeyPatch) -> None:
    # Held, the pose itself is balanced (by less than a centimetre), but the way there
    # under twice the damping is not: the knees lag the crouch's other joints while the
    # waist pitches. Unguarded the twin falls; guarded it stops short, still balanced,
    # having gone most of the way.
    fell, least, moved = _run_leaning(rig)
    assert not fell.any() and least.min() > 0.0
    assert moved.min() > 20.0
    monkeypatch.setattr(dodge, "guard_targets", lambda targets, *_: (targets, None))
    fell, least, _ = _run_leaning(rig)
    assert fell.sum() >= 8 and least.min() < 0.0


def test_evaluation_counts_the_throws_the_guard_held(rig: Twin) -> None:
    # The leaning policy through the evaluation: the guard holds the body in most throws
    # (one may be hit before its lean gets far), none falls, and the summary says so.
    class Leaning:
        name = "leaning"

        def __call__(self, obs: np.ndarray) -> np.ndarray:
            return np.repeat(LEANING[None], len(obs), axis=0)

    results = run_throws(rig, load_config("rig"), Leaning(), _throws_at_the_body(rig, 8),
                         nthread=1, perturbation=Perturbation(damping_scale=2.0))
    held = sum(r.guarded_s > 0 for r in results)
    summary = summarize(results, rig)
    assert held >= 6 and summary["guarded_throws"] == held
    assert summary["balance_failures"] == 0


def test_the_runtime_holds_the_last_command_when_the_margin_runs_out(rig: Twin) -> None:
    runner = PolicyRunner(load_policy("still", rig.desc), rig, 0.05)
    n = rig.n_joints
    leaning = rig.actions.targets(np.array([0.6, 0.0, 0.9, 0.0, 0.0, 0.8, 0.0]))
    last = leaning + 0.01
    quiet = runner.decide(JointState(rig.still_q, np.zeros(n), np.zeros(n, bool)), None,
                          np.zeros(n), np.zeros(n), DT)
    assert not quiet.guarded and not quiet.targets.any()
    # One tick later the body is measured far forward (its margin fell by centimetres):
    # the targets are the last command, not the neutral pose the still policy asks for.
    decision = runner.decide(JointState(leaning, np.zeros(n), np.zeros(n, bool)), None, last,
                             np.zeros(n), DT)
    assert decision.obs[COM_MARGIN] < quiet.obs[COM_MARGIN] - 0.01
    assert decision.guarded
    np.testing.assert_array_equal(decision.targets, last)
    # Measured there again, the margin no longer shrinks: the policy's targets come back.
    again = runner.decide(JointState(leaning, np.zeros(n), np.zeros(n, bool)), None, last,
                          np.zeros(n), DT)
    assert not again.guarded and not again.targets.any()


def test_the_lookahead_comes_from_the_task_config(rig: Twin) -> None:
    # The same shrinking margin, 4 cm and falling by 5 mm a tick: guarded with the
    # config's 0.1 s of lookahead, not with none; a negative lookahead is refused by name.
    assert load_config("rig").episode.guard_lookahead_s == GUARD_LOOKAHEAD_S
    targets, hold = np.zeros((1, 2)), np.ones((1, 2))
    margin, previous = np.array([0.04]), np.array([0.045])
    assert guard_targets(targets, hold, margin, previous, DT, GUARD_LOOKAHEAD_S)[1][0]
    assert not guard_targets(targets, hold, margin, previous, DT, 0.0)[1][0]
    n = rig.n_joints
    leaning = rig.actions.targets(np.array([0.5, 0.0, 0.7, 0.0, 0.0, 0.5, 0.0]))
    guarded = []
    for lookahead in (GUARD_LOOKAHEAD_S, 0.0):  # the runtime's, from the run's task config
        runner = PolicyRunner(load_policy("still", rig.desc), rig, 0.05,
                              guard_lookahead_s=lookahead)
        runner.decide(JointState(rig.still_q, np.zeros(n), np.zeros(n, bool)), None,
                      np.zeros(n), np.zeros(n), DT)
        decision = runner.decide(JointState(leaning, np.zeros(n), np.zeros(n, bool)), None,
                                 leaning, np.zeros(n), DT)
        assert decision.obs[COM_MARGIN] > GUARD_MARGIN_M
        guarded.append(decision.guarded)
    assert guarded == [True, False]
    with pytest.raises(ValueError, match="guard_lookahead_s"):
        EpisodeConfig(guard_lookahead_s=-0.1)
