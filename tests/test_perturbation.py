"""Perturbations of the twin and of what the policy sees, fixed and randomised per episode."""

from __future__ import annotations

import numpy as np
import pytest

from sim.config import load_config
from sim.dodge import DodgeTask
from sim.observation import OBSERVATION_NAMES
from sim.perturbation import (
    ROBUSTNESS_MATRIX,
    Perturbation,
    Randomization,
    SeenSphere,
    parse_perturbations,
)
from sim.twin import Twin

SPHERE = OBSERVATION_NAMES.index("sphere_visible")
VISIBLE = OBSERVATION_NAMES.index("sphere_visible")
SPHERE_X = OBSERVATION_NAMES.index("sphere_x")


@pytest.fixture(scope="module")
def rig() -> Twin:
    return Twin("rig")


def _run(rig: Twin, variation: Perturbation | Randomization | None, steps: int = 20,
         action: float = 0.0, seeds: list[int] | None = None) -> tuple[np.ndarray, DodgeTask]:
    """Return the observations (steps + 1, n, N_OBS) of the head:front throw."""
    seeds = seeds or [0]
    task = DodgeTask(rig, load_config("rig"), len(seeds), variation=variation)
    task.seed(seeds)
    throw = task.sampler.named("head", "front")
    obs = [task.reset(np.arange(len(seeds)), [throw] * len(seeds))]
    for _ in range(steps):
        obs.append(task.step(np.full((len(seeds), 7), action)).obs)
    return np.stack(obs), task


def test_specs_parse_into_a_perturbation_and_bad_ones_name_the_fix() -> None:
    p = parse_perturbations(["latency_ms=40", "action_delay_ticks=2", "kp_scale=0.8"])
    assert p == Perturbation(latency_ms=40, action_delay_ticks=2, kp_scale=0.8)
    assert p.label == "latency_ms=40,kp_scale=0.8,action_delay_ticks=2"
    assert Perturbation().label == "clean"
    for bad, match in [("latency=40", "NAME one of"), ("kp_scale=x", "not a number"),
                       ("kp_scale=0", "must be > 0"), ("dropout=1", "below 1"),
                       ("action_delay_ticks=1.5", "whole number"), ("jitter_ms=-1", ">= 0")]:
        with pytest.raises(ValueError, match=match):
            parse_perturbations([bad])
    assert ROBUSTNESS_MATRIX[0] == ("clean", Perturbation())
    assert len({p for _, p in ROBUSTNESS_MATRIX}) == len(ROBUSTNESS_MATRIX)


def test_latency_shows_the_sphere_late_and_the_joints_fresh(rig: Twin) -> None:
    clean, _ = _run(rig, None)
    late, _ = _run(rig, Perturbation(latency_ms=40))  # two control ticks
    np.testing.assert_allclose(late[:, 0, :SPHERE], clean[:, 0, :SPHERE])
    # The sphere's position and velocity are two ticks old (its gap and pass point are
    # taken against the present pose, which does not move here).
    np.testing.assert_allclose(late[3:, 0, SPHERE_X:SPHERE_X + 6],
                               clean[1:-2, 0, SPHERE_X:SPHERE_X + 6], atol=1e-5)
    assert late[1:3, 0, VISIBLE].sum() == 0 and clean[1, 0, VISIBLE] == 1


def test_the_true_observation_shows_the_sphere_as_it_is(rig: Twin) -> None:
    clean, _ = _run(rig, None, steps=5)
    late, task = _run(rig, Perturbation(latency_ms=40, tracker_noise_mm=20), steps=5)
    assert not np.allclose(late[-1, 0], clean[-1, 0])  # late and noisy, as the policy sees
    np.testing.assert_allclose(task.true_observation()[0], clean[-1, 0], atol=1e-5)


@pytest.mark.parametrize("told_ms", [0.0, 40.0])
def test_a_latency_the_estimator_is_told_of_is_made_up_for(told_ms: float) -> None:
    """No tracker, 40 ms late: seen as it was 40 ms ago, or, told of the latency, carried
    along its arc to now (exact in free flight)."""
    late = Perturbation(latency_ms=40, estimator_latency_ms=told_ms)
    seen = SeenSphere(1, 0.02, 20, late)
    seen.reset(0, late, np.random.default_rng(0))
    g = np.array([0.0, 0.0, -9.81])
    p0, v0 = np.array([3.0, 0.0, 1.0]), np.array([-5.0, 0.0, 2.0])
    for k in range(10):
        t = k * 0.02
        seen.push((p0 + v0 * t + 0.5 * g * t * t)[None], (v0 + g * t)[None], np.array([True]))
        pos, vel, vis = seen.view(slice(None))
        assert bool(vis[0]) == (k >= 2)
        if vis[0]:
            shown = t - 0.04 + told_ms / 1000
            np.testing.assert_allclose(pos[0], p0 + v0 * shown + 0.5 * g * shown**2, atol=1e-9)
            np.testing.assert_allclose(vel[0], v0 + g * shown, atol=1e-9)


def test_a_slow_noisy_tracker_is_seen_after_four_samples_and_carried_between_them() -> None:
    seen = SeenSphere(1, 0.02, 50, Perturbation(tracker_hz=25))
    seen.reset(0, Perturbation(tracker_hz=25, tracker_noise_mm=0), np.random.default_rng(0))
    g = np.array([0.0, 0.0, -9.81])
    p0, v0 = np.array([3.0, 0.0, 1.0]), np.array([-5.0, 0.0, 2.0])
    visible = []
    for k in range(12):
        t = k * 0.02
        seen.push((p0 + v0 * t + 0.5 * g * t * t)[None], (v0 + g * t)[None], np.array([True]))
        pos, vel, vis = seen.view(slice(None))
        visible.append(bool(vis[0]))
        if vis[0]:
            # Without noise, the fit of the samples carried along its arc is the true state.
            np.testing.assert_allclose(pos[0], p0 + v0 * t + 0.5 * g * t * t, atol=1e-9)
            np.testing.assert_allclose(vel[0], v0 + g * t, atol=1e-9)
    # 25 Hz: samples at ticks 0, 2, 4, 6 (every 40 ms); the fourth makes it visible.
    assert visible == [False] * 6 + [True] * 6


@pytest.mark.parametrize("rate_hz, latency_ms, told_ms, lost",
                         [(50, 0, 0, ()), (100, 20, 0, ()), (30, 30, 0, ()), (120, 10, 10, ()),
                          (100, 20, 20, ()), (60, 40, 20, ()), (50, 0, 0, range(8, 17)),
                          (100, 20, 20, range(10, 14))])
def test_a_noisy_tracker_is_seen_as_the_runtime_estimator_sees_it(
        rate_hz: float, latency_ms: float, told_ms: float, lost: range) -> None:
    """At the tracker's own rate, under or over the 50 Hz control rate, late: the twin's
    view is the runtime estimator's fit of the same samples, the estimator told of a
    latency of ``told_ms`` (``estimator_latency_ms``: none, all of it, or some). Samples
    ``lost`` (numbered from the first): 9 at 50 Hz are a gap of 0.2 s, over the estimator's
    staleness (the track ends, the next sample starts another); 4 at 100 Hz are not."""
    from hil.estimator import BallisticEstimator, EstimatorConfig
    from hil.tracker import TrackerSample
    from sim.geometry import GRAVITY

    dt, ticks, latency = 0.02, 30, latency_ms / 1000
    tracker = Perturbation(tracker_hz=rate_hz, tracker_noise_mm=20, latency_ms=latency_ms,
                           estimator_latency_ms=told_ms)
    seen = SeenSphere(1, dt, ticks, tracker)
    seen.reset(0, tracker, np.random.default_rng(3))
    seen.lost[0, list(lost)] = True
    estimator = BallisticEstimator(EstimatorConfig(latency_s=told_ms / 1000))
    p0, v0 = np.array([3.0, 0.0, 1.0]), np.array([-5.0, 0.0, 2.0])

    def true_state(t: float) -> tuple[np.ndarray, np.ndarray]:
        return p0 + v0 * t + 0.5 * GRAVITY * t * t, v0 + GRAVITY * t

    errors, shown, drawn, sampled, first = [], [], 0, 0, 0
    for k in range(ticks):
        t = k * dt
        true_p, true_v = true_state(t)
        seen.push(true_p[None], true_v[None], np.array([True]))
        # The tracker's samples (number m arrives at m / rate_hz) that arrived since the
        # last tick, once the sphere is seen (``latency`` after the throw), each its
        # numbered noise draw; those captured before the throw hold no sphere.
        last = int(np.floor(t * rate_hz + 1e-9))
        if t < latency - 1e-9:
            first = last + 1
            continue
        arrivals, first = [m / rate_hz for m in range(first, last + 1)], last + 1
        for arrived in arrivals:
            if arrived - latency >= -1e-9 and drawn not in lost:
                estimator.add([TrackerSample(arrived, true_state(arrived - latency)[0]
                                             + seen.noise[0, drawn])], now=t)
                sampled += 1
            drawn += 1
        pos, vel, vis = seen.view(slice(None))
        estimate = estimator.estimate(t)
        assert bool(vis[0]) == (estimate is not None)
        shown.append(bool(vis[0]))
        if estimate is not None:
            np.testing.assert_allclose(pos[0], estimate.position, atol=1e-9)
            np.testing.assert_allclose(vel[0], estimate.velocity, atol=1e-9)
            assert seen.seen_velocity_sd[0] == pytest.approx(estimate.velocity_sd, abs=1e-9)
            assert seen.seen_position_sd[0] == pytest.approx(estimate.position_sd, abs=1e-9)
            assert estimate.velocity_sd > 0 and estimate.position_sd > 0
            errors.append(float(np.abs(vel[0] - true_state(t - latency + told_ms / 1000)[1])
                                .max()))
    # Sampled at the tracker's rate, not the control rate's.
    assert sampled == pytest.approx(rate_hz * ((ticks - 1) * dt - latency) - len(lost), abs=1.5)
    # A gap over the staleness hides the sphere until a new track has its samples; a
    # shorter one does not.
    seen_then_hidden = "10" in "".join(str(int(s)) for s in shown)
    assert seen_then_hidden == (len(lost) / rate_hz > 0.15)
    # 20 mm of noise: the velocity is far off at first sight (4 samples) and comes closer
    # as the window fills (0.3 s of samples).
    assert errors[0] > 2 * max(errors[-5:])


def test_servo_changes_reach_only_their_simulation(rig: Twin) -> None:
    task = DodgeTask(rig, load_config("rig"), 2,
                     variation=Randomization(kp_scale=(0.7, 1.3), damping_scale=(0.7, 2.0),
                                             mass_scale=(0.8, 1.2)))
    task.reset(np.arange(2))
    gain = task.batch.expand("actuator_gainprm")[:, rig.actuators, 0] / rig.model.actuator_gainprm[
        rig.actuators, 0]
    damping = task.batch.expand("dof_damping")[:, rig.joint_dof] / rig.model.dof_damping[
        rig.joint_dof]
    assert np.allclose(gain, gain[:, :1]) and np.allclose(damping, damping[:, :1])
    assert gain[0, 0] != gain[1, 0] and gain.min() >= 0.7 and gain.max() <= 1.3
    assert damping.min() >= 0.7 and damping.max() <= 2.0
    mass = task.batch.expand("body_mass")[:, rig.part_bodies].sum(axis=1)
    assert np.all((mass > 0.79 * rig.model.body_mass[rig.part_bodies].sum())
                  & (mass < 1.21 * rig.model.body_mass[rig.part_bodies].sum()))


def test_an_action_delay_moves_the_joints_that_many_ticks_later(rig: Twin) -> None:
    clean, _ = _run(rig, None, steps=8, action=1.0)
    late, _ = _run(rig, Perturbation(action_delay_ticks=2), steps=8, action=1.0)
    waist_yaw = OBSERVATION_NAMES.index("waist_yaw")
    moved = np.abs(clean[:, 0, waist_yaw]) > 1e-3
    first = int(np.argmax(moved))
    assert moved.any() and not (np.abs(late[:first + 2, 0, waist_yaw]) > 1e-3).any()
    assert abs(late[first + 2, 0, waist_yaw]) > 1e-3


def test_a_servo_delay_moves_the_motors_one_physics_step_later(rig: Twin) -> None:
    def activations(variation: Perturbation | None) -> np.ndarray:
        task = DodgeTask(rig, load_config("rig"), 1, variation=variation)
        task.seed([0])
        task.reset(np.arange(1), [task.sampler.named("head", "front")])
        acts = [task.act[0, rig.actuators].copy()]
        for _ in range(12):
            task.step(np.full((1, 7), 1.0))
            acts.append(task.act[0, rig.actuators].copy())
        return np.array(acts)

    clean, late = activations(None), activations(Perturbation(servo_delay_ms=10))
    assert np.abs(clean[-1] - clean[0]).max() > 0.05
    # 10 ms is one of the tick's two physics steps: each tick ends where the clean setpoint
    # ramp stood half a tick earlier
    np.testing.assert_allclose(late[1:], 0.5 * (clean[:-1] + clean[1:]), atol=1e-12)
    with pytest.raises(ValueError, match="under the 20 ms tick"):
        activations(Perturbation(servo_delay_ms=20))


def test_randomised_episodes_replay_by_seed_and_jitter_changes_the_ticks(rig: Twin) -> None:
    spread = Randomization(latency_ms=(0, 80), tracker_hz=(30, 120), tracker_noise_mm=(0, 20),
                           dropout=(0, 0.1), damping_scale=(0.7, 2.0), kp_scale=(0.7, 1.3),
                           action_delay_ticks=(0, 2), jitter_ms=(0, 5))
    pair, _ = _run(rig, spread, steps=25, action=0.5, seeds=[4, 5])
    single, task = _run(rig, spread, steps=25, action=0.5, seeds=[5])
    np.testing.assert_allclose(pair[:, 1], single[:, 0], atol=1e-6)
    assert not np.allclose(pair[:, 0], pair[:, 1])
    assert task.timestep is not None and task.timestep[0] != rig.model.opt.timestep
    clean, _ = _run(rig, None, steps=25, action=0.5)
    assert not np.allclose(single, clean)
    with pytest.raises(ValueError, match="low <= high"):
        Randomization(kp_scale=(1.3, 0.7))
