"""Identification recovers a twin-driven emulated rig made different from its twin.

The "rig" is emulated servos (the real SDK over the byte-level emulator) moved by the
twin with kp x0.8, kv (damping) x1.6 and a 10 ms actuation delay; the fit starts from the
unperturbed description and must land within 10% of every perturbed value. The fast test
perturbs the excited servo only (the rest of the rig is then as the fit assumes); the
slow ones every servo, fitted in two passes (``fit_all``), the second with the rig's one
delay that the first found; on the twin so identified, the shipped rig policy must dodge
within 2 points as often as on the true rig (the issue's target).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from hil.backend import guarded
from hil.cli import main
from hil.identify import Perturbation, capture, excitation_groups, group_named, sim_rig
from hil.safety import SafetyConfig, SafetyLimits
from sim.config import load_config
from sim.evaluate import run_throws, summarize
from sim.evaluation_run import EvalRequest, throw_sets
from sim.identify import Fit, Recording, excitation, fit, fit_all, simulate, with_servo
from sim.perturbation import Perturbation as SimPerturbation
from sim.policy import load_policy
from sim.resources import shipped
from sim.throws import ThrowSampler
from sim.twin import Twin
from tests.dynamixel_fixtures import rig_firmware

PERTURBED = Perturbation(kp=0.8, kv=1.6, delay_s=0.010)
PERIOD = 0.01


def capture_groups(joints: list[str], steps_s: float, chirp_s: float,
                   perturbation: Perturbation) -> list[Recording]:
    config = rig_firmware()
    desc = config.description
    backend, clock = sim_rig(config, perturbation)
    limits = SafetyLimits.from_description(desc, SafetyConfig())
    with guarded(backend, limits, PERIOD, sleep=clock.advance) as rig:
        return [capture(rig, backend, group_named(desc, j), PERIOD,
                        lambda: clock.advance(PERIOD), clock, steps_s, chirp_s)
                for j in joints]


def assert_recovered(result_values: dict[str, float], joint: str, free: tuple[str, ...]) -> None:
    desc = rig_firmware().description
    nominal = desc.joint(joint)
    truth = {"kp": nominal.kp * PERTURBED.kp, "kv": nominal.kv * PERTURBED.kv,
             "delay": PERTURBED.delay_s}
    for parameter in free:
        if parameter in truth:
            assert result_values[parameter] == pytest.approx(truth[parameter], rel=0.10), (
                joint, parameter, result_values)


def test_identification_recovers_gain_damping_and_delay_within_10_percent() -> None:
    only = Perturbation(PERTURBED.kp, PERTURBED.kv, PERTURBED.delay_s, ("waist_pitch",))
    (recording,) = capture_groups(["waist_pitch"], 1.2, 1.6, only)
    free = ("kp", "kv", "delay")
    result = fit(rig_firmware().description, recording, free, max_iter=15)
    (joint,) = result.joints
    assert_recovered(joint.values, "waist_pitch", free)
    assert np.degrees(joint.rms_rad) < 0.2
    assert all(0 < joint.intervals[p] < 0.1 * joint.values[p] for p in free)


def test_a_fit_of_its_own_rollout_is_exact() -> None:
    desc = rig_firmware().description
    j = desc.joint_names.index("neck_yaw")
    targets = excitation(desc.lower[j], desc.upper[j], PERIOD, steps_s=0.6, chirp_s=0.8, rest_s=0.2)
    setpoints = np.zeros((len(targets), len(desc.joints)))
    for k in range(1, len(targets)):  # a setpoint the servo can follow: at most 1.5 rad/s
        step = np.clip(targets[k] - setpoints[k - 1, j], -1.5 * PERIOD, 1.5 * PERIOD)
        setpoints[k, j] = setpoints[k - 1, j] + step
    times = np.arange(len(targets)) * PERIOD
    truth = {"neck_yaw": {"kp": 15.0, "kv": 1.4, "delay": 0.006}}
    positions = simulate(desc, Recording((j,), times, setpoints, setpoints), truth)
    result = fit(desc, Recording((j,), times, setpoints, positions), ("kp", "kv", "delay"))
    for parameter, value in truth["neck_yaw"].items():
        assert result.joints[0].values[parameter] == pytest.approx(value, rel=1e-3)


def test_excitation_stays_inside_its_limits_and_legs_move_in_pairs() -> None:
    targets = excitation(-0.05, 2.06, PERIOD)
    assert targets.min() >= -0.05 and targets.max() <= 2.06 and targets[0] == targets[-1] == 0
    desc = rig_firmware().description
    groups = excitation_groups(desc)
    assert len(groups) == 9 and sorted(j for g in groups for j in g) == list(range(12))
    assert [desc.joint_names[j] for j in group_named(desc, "right_knee")] == [
        "left_knee", "right_knee"]
    with pytest.raises(ValueError, match="'kd=3': write kp=X, kv=X or delay_ms=X"):
        Perturbation.parse("kp=0.8,kd=3")


def test_identify_command_writes_overlay_report_and_plots(tmp_path: Path) -> None:
    code = main(["identify", "--backend", "sim", "--joint", "neck_pitch", "--free", "kp,delay",
                 "--steps-s", "0.8", "--chirp-s", "1.0", "--out", str(tmp_path)])
    assert code == 0
    overlay = yaml.safe_load((tmp_path / "identify.yaml").read_text())
    fitted = overlay["joints"]["neck_pitch"]
    assert fitted["kp"] == pytest.approx(20.0, rel=0.1) and fitted["delay_s"] < 0.002
    low, high = overlay["randomisation"]["neck_pitch"]["kp"]
    assert low < fitted["kp"] / 20.0 < high
    training = overlay["training_randomization"]  # as train_rig.yaml's randomization: keys
    assert set(training) == {"kp_scale", "action_delay_ticks"}
    assert training["kp_scale"] == [low, high] and training["action_delay_ticks"][0] == 0
    assert (tmp_path / "fit_neck_pitch.png").stat().st_size > 1000
    assert "| neck_pitch | kp | 20 |" in (tmp_path / "report.md").read_text()
    assert set(np.load(tmp_path / "captures.npz")) == {
        f"neck_pitch/{k}" for k in ("times", "setpoints", "positions", "simulated")}


@pytest.fixture(scope="module")
def every_servo_differs() -> list[Fit]:
    """Fit kp, kv and delay of a rig whose every servo differs (all nine groups, two
    passes)."""
    desc = rig_firmware().description
    joints = [desc.joint_names[g[0]] for g in excitation_groups(desc)]
    return fit_all(desc, capture_groups(joints, 4.0, 6.0, PERTURBED), ("kp", "kv", "delay"))


@pytest.mark.slow
def test_identification_of_a_rig_whose_every_servo_differs(
    every_servo_differs: list[Fit],
) -> None:
    # the yaw joints included: without load they show only a lag, recovered with the
    # delay the loaded joints determine (sim.identify.fit_all's shared_delay)
    desc = rig_firmware().description
    misses = []
    for joint in (j for f in every_servo_differs for j in f.joints):
        nominal = desc.joint(joint.joint)
        truth = {"kp": nominal.kp * PERTURBED.kp, "kv": nominal.kv * PERTURBED.kv,
                 "delay": PERTURBED.delay_s}
        misses += [f"{joint.joint} {p} {joint.values[p]:.4g} ± {joint.intervals[p]:.2g} for "
                   f"{t:.4g}" for p, t in truth.items() if abs(joint.values[p] - t) > 0.1 * t]
    assert sum(len(f.joints) for f in every_servo_differs) == 12 and not misses, misses


@pytest.mark.slow
def test_the_policy_dodges_on_the_identified_twin_as_on_the_true_rig(
    every_servo_differs: list[Fit],
) -> None:
    # the target: within 2 points of dodge rate (tools/check_identified_twin.py)
    desc = rig_firmware().description
    fitted = with_servo(desc, {j.joint: j.values for f in every_servo_differs
                               for j in f.joints})
    delay_ms = 1e3 * every_servo_differs[0].joints[0].values["delay"]
    config = load_config(desc.name)
    twin = Twin(desc)
    still = twin.still_pose
    sampler = ThrowSampler(config.throws, twin.shapes, (still.part_centers, still.part_rotations))
    (throws,) = throw_sets(EvalRequest(desc.name, (), scenarios=False, random=300, seed=7),
                           sampler, ()).values()
    policy = load_policy(shipped("hil", "policies", "rig.onnx"), desc)
    rates = [summarize(run_throws(Twin(rig), config, policy, throws,
                                  perturbation=SimPerturbation(servo_delay_ms=ms)),
                       twin)["dodge_rate"]
             for rig, ms in ((PERTURBED.apply(desc), 1e3 * PERTURBED.delay_s),
                             (fitted, delay_ms))]
    assert abs(rates[1] - rates[0]) <= 0.02, rates
