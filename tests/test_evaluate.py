"""Evaluation metrics against hand-made trajectories, and the baselines' behaviour."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from sim.config import load_config
from sim.dodge import DodgeTask
from sim.evaluate import ThrowResult, _measure, summarize, wilson_interval
from sim.observation import N_OBS, OBSERVATION_NAMES
from sim.policy import ReflexPolicy, StillPolicy
from sim.throws import Throw
from sim.twin import Twin

THROW = Throw((2.0, 0.0, 0.9), (-5.0, 0.0, 2.0), 0.05, target="head", side="front")


def test_effort_speed_jerk_and_return_time_of_a_hand_made_trajectory(rig: Twin) -> None:
    dt = 0.02
    steps = 40
    traj = np.tile(rig.still_q, (steps, 1))
    # waist roll goes out 0.02 rad per step for 10 steps, holds, then jumps back at step 25
    roll = rig.desc.joint_names.index("waist_roll")
    traj[1:11, roll] += 0.02 * np.arange(1, 11)
    traj[11:25, roll] += 0.2
    # speeds as fractions of the limits: the waist roll at 1.1 of its limit for steps 3-5,
    # the neck yaw exactly at its limit (not over) for step 6
    speed = np.zeros_like(traj)
    speed[3:6, roll] = 1.1
    speed[6, rig.desc.joint_names.index("neck_yaw")] = 1.0
    task = DodgeTask(rig, load_config("rig"), 1)
    result = _measure(rig, task, THROW, 0, traj, speed, "dodged", -1, 0.05, 0.3,
                      passed_step=20, guarded_steps=3, dt=dt)
    assert result.guarded_s == pytest.approx(3 * dt)
    assert result.peak_speed_fraction == pytest.approx(1.1)
    assert result.over_speed_s == pytest.approx(3 * dt)
    assert result.effort_rad == pytest.approx(0.4)
    assert result.return_time_s == pytest.approx(5 * dt)  # back at step 25
    # third difference is non-zero only around the kinks: constant velocity has no jerk
    jerk = np.diff(traj[:, roll], n=3) / dt**3
    assert result.jerk_rms_rad_s3 == pytest.approx(np.sqrt(np.mean(jerk**2) / 12), rel=1e-3)


def _result(outcome: str, part: str = "", clearance: float = 0.1,
            guarded_s: float = 0.0) -> ThrowResult:
    return ThrowResult(0, "head", "front", outcome, part, 0.3, clearance, 1.0, 0.5, 0.0, 10.0,
                       None, guarded_s=guarded_s)


def test_summary_counts_and_vulnerability_weighted_score(rig: Twin) -> None:
    results = [_result("dodged"), _result("dodged", guarded_s=0.04),
               _result("hit", "head", -0.01), _result("hit", "left_foot", -0.02),
               _result("fell", guarded_s=0.1)]
    s = summarize(results, rig)
    assert s["dodge_rate"] == pytest.approx(0.4)
    assert s["hits_by_part"] == {"head": 1, "left_foot": 1}
    # head (rank 1 of 5) weighs 5/5, a foot (rank 5) 1/5; averaged over 5 throws
    assert s["hit_score"] == pytest.approx((1.0 + 0.2) / 5)
    assert s["balance_failures"] == 1
    assert s["guarded_throws"] == 2
    assert s["median_clearance_dodged_m"] == pytest.approx(0.1)


def test_wilson_interval() -> None:
    lo, hi = wilson_interval(95, 100)
    assert lo == pytest.approx(0.8882, abs=1e-3) and hi == pytest.approx(0.9785, abs=1e-3)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_baselines() -> None:
    obs = np.zeros((3, N_OBS), dtype=np.float32)
    visible, vx, vy = (OBSERVATION_NAMES.index(n) for n in ("sphere_visible", "sphere_vx",
                                                            "sphere_vy"))
    obs[:, visible] = [0, 1, 1]
    obs[1, vx] = -5.0           # from the front: crouch
    obs[2, vy] = -5.0           # from the left (moving to -y): lean right
    action = ReflexPolicy()(obs)
    np.testing.assert_array_equal(action[0], 0)
    assert action[1, 0] == 1 and action[1, 3] == 0
    assert action[2, 0] == 0 and action[2, 3] == 1 and action[2, 6] == 1
    assert not StillPolicy()(obs).any()


@pytest.mark.slow
def test_report_folder_has_summary_plots_and_contact_sheet(tmp_path) -> None:
    from hil.cli import main

    report = tmp_path / "report"
    assert main(["eval", "--policy", "still", "--policy", "reflex", "--scenarios", "paper17",
                 "--report", str(report)]) == 0
    names = {p.name for p in report.iterdir()}
    assert {"summary.md", "outcomes_paper17.png", "trajectories_paper17.png",
            "contact_sheet.png", "clearance.png", "effort.png"} <= names
    text = (report / "summary.md").read_text()
    assert "| 17 | left_thigh | left |" in text and "## Motion variety" in text
    assert "## all throws" not in text and text.count("## paper17") == 1  # one set, one table
    assert "mean_jerk_rms_rad_s3" not in text and "| RMS jerk (rad/s³) |" in text
    assert (report / "contact_sheet.png").stat().st_size > 50_000  # 51 rendered frames


def _eval_in_fresh_process(tmp_path, gl: str | None) -> subprocess.CompletedProcess[str]:
    """Run ``hil eval --report`` in a process without a display, MUJOCO_GL as given."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    if gl is not None:
        env["MUJOCO_GL"] = gl
    code = ("import sys; from hil.cli import main; sys.exit(main(['eval', '--policy', 'still', "
            f"'--scenarios', 'paper17', '--report', {str(tmp_path / 'report')!r}]))")
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.slow
def test_report_renders_without_a_display_or_mujoco_gl(tmp_path) -> None:
    done = _eval_in_fresh_process(tmp_path, None)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "report" / "contact_sheet.png").exists()


def test_report_names_the_fix_when_rendering_is_impossible(tmp_path) -> None:
    done = _eval_in_fresh_process(tmp_path, "glfw")  # GLFW needs a display
    assert done.returncode != 0
    assert "run with MUJOCO_GL=egl" in done.stderr and "Traceback" not in done.stderr


def test_contact_sheet_frames_are_before_at_and_after_the_pass(rig: Twin) -> None:
    from sim.evaluate import run_throws
    from sim.policy import ReflexPolicy
    from sim.report import FrameGrabber

    grabber = FrameGrabber(rig, {0, 1})
    throws = [THROW, dataclasses.replace(THROW, position=(0.0, 2.0, 0.9),
                                         velocity=(0.0, -5.0, 2.0), side="left")]
    results = run_throws(rig, load_config("rig"), ReflexPolicy(), throws, 1, grabber)
    frames = grabber.render(results)
    assert sorted(frames) == [0, 1]
    for sim, triple in frames.items():
        labels = [f[0] for f in triple]
        assert labels[:2] == ["before", "at the pass"] and labels[2] in ("after", "end")
        times = [f[1] for f in triple]
        assert times[0] < times[1] <= times[2]
        assert times[1] == pytest.approx(results[sim].time_to_closest_s, abs=0.021)
        assert not np.array_equal(triple[0][2], triple[1][2])  # the sphere has moved


def test_one_table_per_set_and_one_over_all_only_for_several(tmp_path, capsys) -> None:
    from hil.cli import main

    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", "still", "--family", "near", "--n", "6", "--seed", "3",
                 "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.count("near6_seed3 (6 throws)") == 1 and "all throws" not in text
    assert "near misses with needless motion" in text and "dodge rate  " not in text
    doc = json.loads(out.read_text())
    summary = doc["sets"]["near6_seed3"]["summary"]
    assert summary["near_misses"] == 6 and summary["needless_motion_rate"] == 0.0
    assert sum(g["throws"] for g in summary["groups"]["side"].values()) == 6
    assert main(["eval", "--policy", "still", "--family", "near", "--family", "grid",
                 "--n", "4", "--seed", "3"]) == 0
    text = capsys.readouterr().out
    assert text.count("all throws (8 throws)") == 1 and text.count("grid4_seed3 (4") == 1
    assert "dodge rate by part" in text


def test_near_misses_are_the_training_samplers_own_and_all_miss_a_still_body(
        tmp_path, capsys) -> None:
    # The development set for needless motion: drawn by the training sampler (not the
    # held-out family's code), every one missing the still body, so "still" never moves
    # for them and is never hit.
    from hil.cli import main

    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", "still", "--near-misses", "8", "--seed", "4",
                 "--json", str(out)]) == 0
    assert "nearmiss8_seed4 (8 throws)" in capsys.readouterr().out
    summary = json.loads(out.read_text())["sets"]["nearmiss8_seed4"]["summary"]
    assert summary["near_misses"] == 8 and summary["near_misses_hit"] == 0
    assert summary["needless_motion_rate"] == 0.0


def test_eval_refuses_an_unknown_family_and_a_bad_n(capsys) -> None:
    from hil.cli import main

    assert main(["eval", "--policy", "still", "--family", "lob"]) == 2
    assert "invalid choice: 'lob'" in capsys.readouterr().err
    assert main(["eval", "--policy", "still", "--family", "aim", "--n", "0"]) == 2
    assert "expected a whole number > 0" in capsys.readouterr().err


def test_motion_summary_fields(rig: Twin) -> None:
    fast = dataclasses.replace(_result("dodged"), over_speed_s=0.1, duration_s=1.0,
                               peak_speed_fraction=1.3, return_time_s=0.4)
    slow = dataclasses.replace(_result("dodged"), duration_s=1.0, return_time_s=None)
    near = dataclasses.replace(_result("dodged"), duration_s=2.0, still_gap_m=0.1,
                               peak_excursion_rad=0.1)
    still_near = dataclasses.replace(near, peak_excursion_rad=0.01)
    s = summarize([fast, slow, near, still_near], rig)
    assert s["max_peak_speed_fraction"] == pytest.approx(1.3)
    assert s["over_speed_tick_fraction"] == pytest.approx(0.1 / 6.0, abs=1e-4)
    assert s["dodges_back_in_1s"] == pytest.approx(0.5)  # of the 2 real dodges, one back
    assert s["near_misses"] == 2 and s["still_body_hits"] == 2
    assert s["needless_motion_rate"] == pytest.approx(0.5)


def test_a_perturbation_changes_the_episodes_and_the_same_one_repeats(rig: Twin) -> None:
    from sim.evaluate import run_throws
    from sim.perturbation import Perturbation
    from sim.policy import ReflexPolicy

    throws = [THROW, dataclasses.replace(THROW, position=(0.0, 2.0, 0.9),
                                         velocity=(0.0, -5.0, 2.0), side="left")]
    config = load_config("rig")
    clean = run_throws(rig, config, ReflexPolicy(), throws, 1)
    heavy = Perturbation(damping_scale=2.0, tracker_hz=30, tracker_noise_mm=20)
    once = run_throws(rig, config, ReflexPolicy(), throws, 1, perturbation=heavy)
    again = run_throws(rig, config, ReflexPolicy(), throws, 1, perturbation=heavy)
    assert not np.allclose(clean[0].trajectory[:20], once[0].trajectory[:20])
    for a, b in zip(once, again, strict=True):
        np.testing.assert_array_equal(a.trajectory, b.trajectory)


def test_robustness_matrix_runs_every_row_on_the_same_throws(tmp_path, capsys) -> None:
    from hil.cli import main
    from sim.evaluation_run import robustness_table
    from sim.perturbation import ROBUSTNESS_MATRIX
    from sim.report import write_robustness

    report, out = tmp_path / "report", tmp_path / "eval.json"
    assert main(["eval", "--policy", "still", "--family", "grid", "--family", "near",
                 "--n", "1", "--seed", "3", "--robustness", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "robustness: dodge rate" in text and "damping x2" in text
    matrix = json.loads(out.read_text())["robustness"]
    assert list(matrix) == [label for label, _ in ROBUSTNESS_MATRIX]
    for row in matrix.values():  # a still body: hit by every threat, never moved
        assert row["still"]["throws"] == 2 and row["still"]["dodge_rate"] == 0.0
        assert row["still"]["needless_motion_rate"] == 0.0
        assert row["still"]["dodge_rate_change_points"] == 0.0
    assert matrix["damping x2"]["changes"] == {"damping_scale": 2.0}
    write_robustness(report, matrix, ["still"], robustness_table(matrix, ["still"], True))
    md = (report / "robustness.md").read_text()
    assert md.count("\n| ") == len(ROBUSTNESS_MATRIX) + 1  # header and one line per row
    assert (report / "robustness.png").stat().st_size > 10_000


def test_perturb_flags_are_checked(capsys) -> None:
    from hil.cli import main

    assert main(["eval", "--policy", "still", "--perturb", "latency=40"]) == 2
    assert "latency_ms" in capsys.readouterr().err
    assert main(["eval", "--policy", "still", "--perturb", "latency_ms=40",
                 "--robustness"]) == 2
    assert "give one" in capsys.readouterr().err


def test_a_throw_file_is_named_by_the_part_a_still_body_is_hit_at(tmp_path, capsys) -> None:
    from hil.cli import main
    from sim.throws import write_throws

    throws = tmp_path / "throws.csv"
    write_throws(throws, [THROW])  # at the head from the front, 2 m away
    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", "still", "--throws", str(throws), "--json", str(out)]) == 0
    record = json.loads(out.read_text())["sets"]["throws.csv"]["throws"][0]
    assert (record["target"], record["side"], record["outcome"]) == ("head", "front", "hit")
    assert 0.3 < record["flight_time_s"] < 0.45 and record["still_gap_m"] < 0
    assert capsys.readouterr().out.count("throws.csv (1 throws)") == 1
