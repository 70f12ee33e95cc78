"""The model-based planner baseline (``sim.planner``): it dodges what the still body takes,
holds its dodge through a long lob, moves not at all for a throw that misses, and says why."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sim.config import DodgeConfig
from sim.evaluate import run_throws
from sim.geometry import GRAVITY
from sim.observation import N_OBS
from sim.planner import PlannerPolicy, candidate_grid
from sim.policy import BASELINES, StillPolicy, load_policy
from sim.throws import Throw, ThrowSampler
from sim.twin import Twin


@pytest.fixture(scope="module")
def planner(rig: Twin) -> PlannerPolicy:
    return PlannerPolicy(rig)


def _aimed(rig: Twin, aim: np.ndarray, start: np.ndarray, flight_s: float,
           radius: float = 0.05, side: str = "left") -> Throw:
    """Return the throw from ``start`` that passes ``aim`` (3,) m after ``flight_s`` s in the
    twin, whose semi-implicit Euler step h puts the sphere g h t / 2 below the parabola."""
    h = rig.model.opt.timestep
    velocity = (aim - start - 0.5 * GRAVITY * flight_s * (flight_s + h)) / flight_s
    return Throw(tuple(start), tuple(velocity), radius, target="head", side=side)


def _head(rig: Twin) -> np.ndarray:
    return np.asarray(rig.still_pose.part_centers[rig.part_index("head")])


def test_grid_starts_at_neutral_and_holds_the_ceiling_poses() -> None:
    grid = candidate_grid()
    assert grid.shape == (3 * 3**5, 7)  # the crouch off, half, full; 5 joints at 3 levels
    assert not grid[0].any()
    assert len(np.unique(grid, axis=0)) == len(grid)


def test_registered_as_a_baseline(rig: Twin) -> None:
    assert "planner" in BASELINES
    policy = load_policy("planner", rig.desc)
    assert isinstance(policy, PlannerPolicy) and policy.name == "planner"


def test_lobbed_head_throw_is_dodged_and_held_to_the_pass(
        rig: Twin, rig_config: DodgeConfig, planner: PlannerPolicy) -> None:
    # From 4 m at the CoM's height: a farther or higher start would rise away from the
    # CoM, which the task takes for a sphere that has passed.
    lob = _aimed(rig, _head(rig), _head(rig) + [0.0, 4.0, -0.35], flight_s=1.2)
    still, planned = (run_throws(rig, rig_config, p, [lob])[0]
                      for p in (StillPolicy(), planner))
    assert still.outcome == "hit" and still.hit_part == "head"
    assert planned.outcome == "dodged", planner.explain()
    first = planner.decisions[0][0]
    assert first.reason == "dodge" and first.clearance_m > planner.choose_margin_m
    assert abs(first.radius_m - lob.radius) < 1e-3  # read off the observed gap


def test_named_head_throw_is_dodged_as_predicted(
        rig: Twin, rig_config: DodgeConfig, planner: PlannerPolicy) -> None:
    still_pose = rig.still_pose
    sampler = ThrowSampler(rig_config.throws, rig.shapes,
                           (still_pose.part_centers, still_pose.part_rotations))
    throw = sampler.named("head", "left")
    still, planned = (run_throws(rig, rig_config, p, [throw])[0]
                      for p in (StillPolicy(), planner))
    assert still.outcome == "hit"
    assert planned.outcome == "dodged", planner.explain()
    first = planner.decisions[0][0]
    # The prediction is the twin's own motion: the measured clearance is the planned one.
    assert abs(planned.clearance_m - first.clearance_m) < 0.01
    assert "dodge" in first.explain() and "cm" in first.explain()


def test_no_motion_for_a_throw_that_misses_the_still_body(
        rig: Twin, rig_config: DodgeConfig, planner: PlannerPolicy) -> None:
    aim = _head(rig) + [0.0, 0.30, 0.05]
    miss = _aimed(rig, aim, aim + [2.5, 0.0, -0.2], flight_s=0.5, side="front")
    still, planned = (run_throws(rig, rig_config, p, [miss])[0]
                      for p in (StillPolicy(), planner))
    assert still.outcome == "dodged" and still.clearance_m > 0.10
    assert planned.outcome == "dodged"
    assert planned.effort_rad == still.effort_rad  # the very same motion: none
    assert {c.reason for c in planner.decisions[0]} <= {"clear", "held", "passed"}


def test_actions_are_a_policy_batch(rig: Twin, planner: PlannerPolicy) -> None:
    obs = np.zeros((3, 31), dtype=np.float32)
    action = planner(obs)
    assert action.shape == (3, 7) and action.dtype == np.float32
    assert not action.any()  # no sphere: neutral
    assert planner.explain(0) == "no sphere seen yet"


def test_demo_explains_each_throw(capsys: pytest.CaptureFixture[str]) -> None:
    from sim.planner import main

    main(["--random", "2", "--seed", "7"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2
    assert all("clearance" in line and "effort" in line for line in lines)


def test_way_back_from_a_deep_crouch_is_checked_behind_the_balance_guard(
        human: Twin, monkeypatch: pytest.MonkeyPatch) -> None:
    import sim.planner
    from sim.perturbation import Perturbation
    from sim.planner import AS_DESCRIBED, ways_back

    # Full crouch, waist pitched back: let go while the crouch still goes down, and the
    # return would tip the body over; behind the task's balance guard, which the recorded
    # motion goes through as the task's does, it keeps the feet (the setpoints stop).
    pose = np.array([1, 0, -1, 0, 0, 0, 0], dtype=np.float32)
    release = np.array([0.4, 0.8])
    [guarded], _ = ways_back(human, pose[None], release, variants=(AS_DESCRIBED,))
    assert (guarded > 0).all()
    # A heavier body sags further: the check holds for it too, and it comes closer.
    heavier = (AS_DESCRIBED, Perturbation(mass_scale=1.2))
    assert ways_back(human, pose[None], release, variants=heavier)[0].min() < guarded.min()
    with monkeypatch.context() as m:
        m.setattr(sim.planner, "guard_targets", lambda targets, *args: (targets, None))
        [[early, late]], _ = ways_back(human, pose[None], release, variants=(AS_DESCRIBED,))
    assert early < 0 < late


def _observed(rig: Twin, q: np.ndarray, position: np.ndarray, velocity: np.ndarray,
              radius: float, qd: np.ndarray | None = None) -> np.ndarray:
    """Return the observation (N_OBS,) of the body at joint angles ``q`` (n,) rad moving at
    ``qd`` (n,) rad/s (None: at rest) and a sphere at ``position`` (3,) m flying at
    ``velocity`` (3,) m/s."""
    from sim.observation import SphereState, observe, sphere_clearance

    pose = rig.pose(q)
    sphere = SphereState(position, velocity, np.asarray(radius), np.asarray(True))
    gaps = sphere_clearance(pose, position, sphere.radius, rig.shapes)
    neutral_z = float(rig.pose(np.zeros(rig.n_joints)).com[2])
    return observe(q, np.zeros(rig.n_joints) if qd is None else qd, pose, sphere, gaps,
                   rig.actions, rig.polygon, neutral_z)


def test_sphere_found_again_mid_dodge_is_planned_from_where_the_body_is(
        rig: Twin, planner: PlannerPolicy) -> None:
    q = np.zeros(rig.n_joints)
    q[rig.desc.joint_names.index("waist_roll")] = 0.5  # leaning right, on its way back
    head = rig.pose(q).part_centers[rig.part_index("head")]
    radius = 0.05
    obs = _observed(rig, q, head + [0.0, 1.5, 0.0], np.array([0.0, -5.0, 1.0]), radius)
    planner(np.zeros((2, obs.shape[0]), dtype=np.float32))  # a fresh batch of two
    planner(np.stack([obs, obs]))
    first = planner.decisions[0][0]
    assert abs(first.radius_m - radius) < 0.005  # read off the leaning body, not the still one
    assert first.reason in ("dodge", "best effort")


def test_a_held_best_effort_is_kept_until_some_candidate_clears(
        rig: Twin, planner: PlannerPolicy) -> None:
    n = len(planner.candidates.actions)
    allowed, steps = np.ones(n, dtype=bool), np.array([10])
    clearance = np.full(n, -0.05)
    clearance[[3, 7]] = -0.01, 0.02  # 7 comes closest to clearing (by 3 cm more), none clears
    first = np.where(clearance < 0, rig.part_index("chest"), -1)
    assert planner._choose(clearance, first, allowed, 0.05, 5, None, steps).candidate == 7
    kept = planner._choose(clearance, first, allowed, 0.05, 5, 3, steps)
    assert (kept.candidate, kept.reason) == (3, "best effort")
    allowed[3] = False  # struck off (it would fall): the closest to clearing instead
    assert planner._choose(clearance, first, allowed, 0.05, 5, 3, steps).candidate == 7
    allowed[3], clearance[9] = True, planner.choose_margin_m + 0.01  # one clears: take it
    first[9] = -1
    dodge = planner._choose(clearance, first, allowed, 0.05, 5, 3, steps)
    assert (dodge.candidate, dodge.reason) == (9, "dodge")


def test_a_hit_no_pose_escapes_is_taken_on_the_least_vulnerable_part(
        rig: Twin, planner: PlannerPolicy) -> None:
    n = len(planner.candidates.actions)
    allowed, steps = np.ones(n, dtype=bool), np.array([10])
    clearance = np.full(n, -0.05)
    first = np.full(n, rig.part_index("head"))
    clearance[[3, 7, 8]] = -0.01, -0.04, -0.03  # 3 comes closest, but on the head
    first[[7, 8]] = rig.part_index("left_shin"), rig.part_index("left_shin")
    choice = planner._choose(clearance, first, allowed, 0.05, 5, None, steps)
    # The shin is the least vulnerable part: of the two taking it there, the closer.
    assert (choice.candidate, choice.reason, choice.hit_part) == (8, "best effort", "left_shin")
    assert "taken on the left shin" in choice.explain()
    clearance[5], first[5] = 0.005, -1  # one that misses, if by less than the margin, first
    assert planner._choose(clearance, first, allowed, 0.05, 5, None, steps).candidate == 5


def test_a_joint_already_on_its_way_to_a_pose_costs_that_pose_no_wait(
        rig: Twin, planner: PlannerPolicy) -> None:
    roll = rig.desc.joint_names.index("waist_roll")
    toward = planner._targets[:, roll] > 0
    waits = []
    for lean in (0.25, 0.5):
        q = np.zeros(rig.n_joints)
        q[roll] = lean  # leaning right, the other joints at neutral
        head = rig.pose(q).part_centers[rig.part_index("head")]
        obs = _observed(rig, q, head + [0.0, 1.5, 0.0], np.array([0.0, -5.0, 1.0]), 0.05)
        wait = planner._catch_up_steps(obs)
        # A pose that leans right too starts on its recorded motion at once; one that
        # leans left or stands upright waits for the roll to come back to neutral.
        assert (wait[toward] == 0).all()
        assert (wait[~toward] == wait[0]).all() and wait[0] > 0
        waits.append(wait[0])
    assert waits[0] < waits[1]


def test_a_held_best_effort_measures_the_grid_again_in_turn_against_each_new_estimate(
        rig: Twin, planner: PlannerPolicy, monkeypatch: pytest.MonkeyPatch) -> None:
    from sim.planner import LOOK_AGAIN

    chest = rig.still_pose.part_centers[rig.part_index("chest")]
    still, dt = np.zeros(rig.n_joints), rig.desc.control_period
    position, velocity = chest + [0.0, 2.4, 0.0], np.array([0.0, -12.0, 0.6])  # 0.2 s away
    planner(np.zeros((1, N_OBS), dtype=np.float32))  # a fresh batch of one
    planner(_observed(rig, still, position, velocity, 0.05)[None])
    first = planner.last_choice[0]
    assert first is not None and first.reason == "best effort", planner.explain()
    measured: list[np.ndarray] = []
    clearances = planner.clearances

    def recorded(points: np.ndarray, steps: np.ndarray, radius: float,
                 candidates: np.ndarray, *args: Any) -> np.ndarray:
        measured.append(candidates)
        return clearances(points, steps, radius, candidates, *args)

    monkeypatch.setattr(planner, "clearances", recorded)
    looks = -(-int(planner.allowed.sum()) // LOOK_AGAIN)
    moving = np.full(rig.n_joints, 0.5)  # the body has begun its motion (rad/s)
    for k in range(1, looks + 1):
        # Each tick the noisy estimate has moved by 3 mm: the held pose clears no better.
        seen = position + velocity * k * dt + 0.5 * GRAVITY * (k * dt) ** 2
        planner(_observed(rig, still, seen + [0.003 * (-1) ** k, 0.0, 0.0],
                          velocity + GRAVITY * k * dt, 0.05, moving)[None])
        assert planner.last_choice[0] is not None
        assert planner.last_choice[0].candidate == first.candidate
    # (The held pose's own clearance is measured every tick too.)
    looked = np.concatenate([np.zeros(0, dtype=int), *(
        m for m in measured if not np.array_equal(m, [first.candidate]))])
    others = np.nonzero(planner.allowed)[0]
    assert set(looked) == set(others[others != first.candidate])


def test_a_body_the_threat_gate_holds_is_planned_for_from_the_still_pose_again(
        rig: Twin, planner: PlannerPolicy) -> None:
    # A noisy first estimate puts the sphere on the head; the gate holds the body at neutral
    # (it moves only for a threat it is sure of), and the next estimate passes 40 cm over
    # the head. The planner must not take the body to be a tick into the dodge it chose:
    # that dodge clears the new path too, and would be held, where the still body clears it.
    still, dt = np.zeros(rig.n_joints), rig.desc.control_period
    position, velocity = _head(rig) + [0.0, 3.0, 0.0], np.array([0.0, -5.0, 2.94])  # 0.6 s
    planner(np.zeros((2, N_OBS), dtype=np.float32))  # a fresh batch of two
    planner(np.stack([_observed(rig, still, position, velocity, 0.05)] * 2))
    first = planner.last_choice[0]
    assert first is not None and first.reason == "dodge", planner.explain()
    over = position + velocity * dt + [0.0, 0.0, 0.4]
    at_rest = _observed(rig, still, over, velocity + GRAVITY * dt, 0.05)
    begun = _observed(rig, still, over, velocity + GRAVITY * dt, 0.05,
                      np.sign(planner._targets[first.candidate]) * 0.5)
    planner(np.stack([at_rest, begun]))
    held, moving = planner.last_choice[0], planner.last_choice[1]
    assert held is not None and (held.candidate, held.reason) == (0, "clear"), planner.explain()
    # A body on its way holds the dodge it began, which still clears.
    assert moving is not None and moving.candidate == first.candidate, planner.explain(1)


def test_a_pose_whose_joints_push_each_other_past_their_speed_limit_is_not_chosen(
        rig: Twin, rig_config: DodgeConfig, planner: PlannerPolicy) -> None:
    from sim.planner import MAX_SPEED_FRACTION

    fast = planner.candidates.peak_speed > MAX_SPEED_FRACTION
    assert fast.any() and not (planner.allowed & fast).any()
    # Development throw 108 (head, 0.45 s): the cheapest pose that clears it (a half crouch,
    # the waist turned, pitched and rolled) runs a joint to 1.004 of its limit; the one
    # chosen instead, as cheap, peaks at 0.88.
    throw = Throw((-0.2396, 1.5137, 1.6210), (0.4623, -3.1202, 0.6644), 0.0584,
                  target="head", side="left")
    result = run_throws(rig, rig_config, planner, [throw])[0]
    assert result.outcome == "dodged"
    assert result.peak_speed_fraction <= 1.0


def test_a_pose_whose_way_back_runs_a_joint_past_its_speed_limit_is_not_chosen(
        planner: PlannerPolicy) -> None:
    from sim.planner import MAX_SPEED_FRACTION, RELEASE_S, RELEASE_WINDOW_S

    c = planner.candidates
    windows = np.abs(RELEASE_S[:, None] - RELEASE_S[None, :]) <= RELEASE_WINDOW_S + 1e-9
    steady = np.array([[c.return_margins[k, w].min() > planner.balance_margin_m
                        for w in windows] for k in range(len(c.actions))])
    fast = np.array([[c.return_peaks[k, w].max() > MAX_SPEED_FRACTION for w in windows]
                     for k in range(len(c.actions))])
    # Poses held in balance whose way back keeps its balance when let go at one release time
    # but runs a joint past the limit (a knee, from a crouch with the waist turned), and at
    # another keeps within it: the speed alone decides.
    both = planner.allowed & (steady & fast).any(axis=1) & (steady & ~fast).any(axis=1)
    assert both.sum() >= 1
    for k in np.nonzero(both)[0][:5]:
        for j in range(len(RELEASE_S)):
            if steady[k, j]:
                steps = np.array([round(RELEASE_S[j] / c.step_s)])
                assert planner._safe_return(int(k), steps) is not fast[k, j]


def test_clearance_is_the_path_s_distance_to_each_pose_when_it_gets_there(
        rig: Twin, planner: PlannerPolicy) -> None:
    from sim.geometry import part_distances

    c = planner.candidates
    head = _head(rig)
    points, steps = planner.path(head + [0.1, 2.0, -0.2], np.array([0.0, -5.0, 1.5]), 0.05)
    assert len(steps) > 3
    rng = np.random.default_rng(3)
    candidates = rng.choice(len(c.actions), 12, replace=False)
    start, delay = rng.integers(0, 20, 12), rng.integers(0, 30, 12)
    q = np.zeros(rig.n_joints)
    q[rig.desc.joint_names.index("waist_pitch")] = 0.3
    hold = rig.pose(q)
    touched = 0
    for held in (None, hold):
        got, first = planner.contacts(points, steps, 0.05, candidates, start, delay, held)
        for j, k in enumerate(candidates):
            least, part = np.inf, -1
            for g, step in enumerate(steps):
                if held is not None and step < delay[j]:
                    pose = (held.part_centers, held.part_rotations)
                else:
                    s = min(max(start[j] + step - delay[j], 0), c.n_steps - 1)
                    pose = (c.centers[k, s], c.rotations[k, s])
                gaps = part_distances(points[g], *pose, rig.shapes).min(axis=0)  # (n,)
                least = min(least, float(gaps.min()))
                if part < 0 and gaps.min() < 0.05:
                    part = int(np.argmin(gaps))  # the part the sphere reaches first
            assert got[j] == pytest.approx(least - 0.05, abs=1e-5)
            assert first[j] == part
            touched += part >= 0
    assert 0 < touched < 2 * len(candidates)  # both kinds were checked


def test_way_back_is_recorded_once_and_then_read_from_the_cache(
        rig: Twin, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sim.planner
    from sim.planner import RELEASE_S, record_candidates, ways_back

    monkeypatch.setenv("HIL_DODGE_CACHE", str(tmp_path))
    actions = candidate_grid()[[0, 1, 100, 700]]
    first = record_candidates(rig, actions)
    assert first.return_margins.shape == (4, len(RELEASE_S))
    held = first.min_com_margin > 0
    margins, peaks = ways_back(rig, actions[held])
    np.testing.assert_allclose(first.return_margins[held], margins)
    np.testing.assert_allclose(first.return_peaks[held], peaks)
    assert (first.return_margins[~held] == -np.inf).all()
    assert (first.return_peaks[~held] == np.inf).all()

    def refuse(*args: object, **kwargs: object) -> np.ndarray:
        raise AssertionError("measured again")

    monkeypatch.setattr(sim.planner, "ways_back", refuse)
    again = record_candidates(rig, actions)
    np.testing.assert_array_equal(again.return_margins, first.return_margins)
    with pytest.raises(AssertionError, match="measured again"):
        record_candidates(rig, candidate_grid()[[0, 1, 100]])  # other inputs, other key
    # The same model with the servos' Profile Velocity lower: its ways back differ.
    slower = Twin(dataclasses.replace(rig.desc, profile_speed_fraction=0.7))
    assert slower.spec.to_xml() == rig.spec.to_xml()
    with pytest.raises(AssertionError, match="measured again"):
        record_candidates(slower, actions)


def test_a_candidate_s_recorded_motion_is_the_task_s_behind_the_balance_guard(
        rig: Twin, monkeypatch: pytest.MonkeyPatch) -> None:
    import sim.planner
    from sim.config import load_config
    from sim.dodge import DodgeTask
    from sim.evaluate import eval_config
    from sim.planner import record_candidates

    # A full crouch with the waist turned, pitched forward and rolled: the guard stops it
    # short of its targets, as the task does, or the planner predicts a pose never reached.
    poses = np.array([[0, 0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 0, -1, 1]], dtype=np.float32)
    head = rig.part_index("head")
    recorded = record_candidates(rig, poses).centers[1, :, head]
    task = DodgeTask(rig, eval_config(load_config("rig")), 1, nthread=1)
    start, flight = _head(rig) + np.array([3.0, 0.5, 0.3]), 0.9
    task.reset(np.arange(1), [_aimed(rig, _head(rig), start, flight)])
    moved: list[np.ndarray] = []
    for _ in range(40):
        task.step(poses[1:])
        centre = task.end_pose.part_centers[0, head].copy()
        if moved or np.abs(centre - _head(rig)).max() > 1e-6:
            moved.append(centre)  # the body acts from the first tick the sphere threatens
    substeps = rig.desc.n_substeps
    ticks = np.arange(1, 30)
    np.testing.assert_allclose(np.array(moved)[ticks - 1], recorded[ticks * substeps],
                               atol=1e-4)
    with monkeypatch.context() as m:
        m.setattr(sim.planner, "guard_targets", lambda targets, *args: (targets, None))
        unguarded = record_candidates(rig, poses).centers[1, :, head]
    assert np.abs(unguarded[ticks * substeps] - recorded[ticks * substeps]).max() > 0.05
