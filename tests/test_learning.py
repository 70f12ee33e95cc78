"""The learning pipeline end to end: train, checkpoint, resume, export, parity, eval."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import pytest

from hil.cli import main
from sim.description import load_description
from sim.export import PolicyMismatchError, check_metadata, parity
from sim.policy import OnnxPolicy
from sim.train import TrainConfig, thread_phases, train

SMALL = {"steps": 4096, "n_envs": 16, "n_steps": 64, "batch_size": 512, "n_epochs": 2,
         "checkpoint_every": 2048, "net_arch": (32, 32), "demo_throws": 2}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run")
    config = TrainConfig.load("rig").replace(SMALL)
    summary = train("rig", config, seed=3, out=out, command="test")
    assert summary["steps"] == 4096 and not summary["interrupted"]
    return out


def test_training_writes_model_statistics_checkpoints_and_summary(run_dir: Path) -> None:
    assert (run_dir / "model.zip").exists() and (run_dir / "vecnormalize.pkl").exists()
    # the policy as the demonstrations left it, then PPO's checkpoints
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == [
        "step_0_demonstrated", "step_2048", "step_4096"]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["seed"] == 3 and summary["steps_per_s"] > 0
    assert "running" not in summary  # the summary at the start, replaced at the end
    # demo_throws 2, but a 4,096-step run demonstrates one throw per 3,000 steps at most,
    # in each of the rig's DAgger rounds
    rounds = TrainConfig.load("rig").demo_rounds
    assert summary["demonstrations"]["throws"] == rounds
    assert len(summary["demonstrations"]["driver_dodge_rate_per_round"]) == rounds
    assert list((run_dir / "tb").glob("*/events.out.tfevents.*"))


def test_resume_continues_from_a_checkpoint(run_dir: Path, tmp_path: Path) -> None:
    config = TrainConfig.load("rig").replace({**SMALL, "steps": 6144})
    summary = train("rig", config, seed=3, out=tmp_path,
                    resume=run_dir / "checkpoints" / "step_4096")
    assert summary["steps"] == 6144 and summary["steps_this_run"] == 2048
    assert summary["demonstrations"] is None  # the resumed policy is not cloned again


def test_export_matches_the_sb3_policy_and_carries_metadata(run_dir: Path,
                                                           tmp_path: Path) -> None:
    out = tmp_path / "rig.onnx"
    assert main(["export", "--run", str(run_dir), "--out", str(out)]) == 0
    desc = load_description("rig")
    assert parity(run_dir, out, desc, n=3000, seed=1) <= 1e-5
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert json.loads(meta["joint_names"]) == list(desc.joint_names)
    assert meta["training_steps"] == "4096" and meta["seed"] == "3"
    assert meta["description_sha256"] == desc.sha256
    policy = OnnxPolicy(out, desc)
    action, targets = policy.run(np.zeros((5, 31), dtype=np.float32))
    assert action.shape == (5, 7) and np.all(np.abs(action) <= 1)
    assert np.all(targets >= desc.lower - 1e-6) and np.all(targets <= desc.upper + 1e-6)


def test_runtime_refuses_a_policy_for_another_rig(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "rig.onnx"
    main(["export", "--run", str(run_dir), "--out", str(out)])
    with pytest.raises(PolicyMismatchError, match="'description_sha256'"):
        OnnxPolicy(out, load_description("human"))
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    meta["control_period_s"] = "0.01"
    with pytest.raises(PolicyMismatchError, match=r"'control_period_s' is '0\.01'"):
        check_metadata(meta, load_description("rig"), "x.onnx")


def test_eval_on_a_few_throws_writes_json(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "rig.onnx"
    main(["export", "--run", str(run_dir), "--out", str(out)])
    report = tmp_path / "eval.json"
    assert main(["eval", "--policy", str(out), "--policy", "still", "--random", "6",
                 "--seed", "5", "--json", str(report)]) == 0
    doc = json.loads(report.read_text())
    assert 0.0 <= doc["dodge_rate"] <= 1.0
    records = doc["sets"]["random6_seed5"]["throws"]
    assert len(records) == 6 and {"outcome", "clearance_m", "effort_rad"} <= set(records[0])
    assert doc["compared"]["still"]["dodge_rate"] == 0.0


def test_rollouts_and_updates_run_on_their_own_thread_counts() -> None:
    import torch

    before = torch.get_num_threads()
    phases = thread_phases(TrainConfig(torch_threads=2, rollout_torch_threads=1))
    try:
        phases.on_rollout_start()
        assert torch.get_num_threads() == 1
        phases.on_rollout_end()
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_bad_override_is_named() -> None:
    with pytest.raises(ValueError, match="n_envs: expected int"):
        TrainConfig().replace({"n_envs": "many"})
    with pytest.raises(ValueError, match="learning_rat: unknown setting"):
        TrainConfig().replace({"learning_rat": 1e-3})


def test_ctrl_c_saves_a_checkpoint_and_exits_cleanly(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "hil.cli", "train", "--steps", "5000000", "--n-envs", "16",
           "--n-steps", "64", "--batch-size", "512", "--n-epochs", "1", "--demo-throws", "0",
           "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "tb").glob("*/events.*")) and time.monotonic() < deadline:
            time.sleep(0.5)
        time.sleep(3)  # let it train a little
        proc.send_signal(signal.SIGINT)
        output, _ = proc.communicate(timeout=120)
    finally:
        proc.kill()  # a failed test leaves no 5M-step run behind (a no-op once it exited)
    assert proc.returncode == 130, output
    assert "interrupted, checkpoint saved" in output
    assert list((out / "checkpoints").glob("step_*_interrupted/model.zip"))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and 0 < summary["steps"] < 5_000_000


def test_a_run_that_dies_still_says_what_it_was_and_its_checkpoint_exports(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from stable_baselines3 import PPO

    def dies(*args: object, **kwargs: object) -> None:
        raise RuntimeError("the machine went away")

    monkeypatch.setattr(PPO, "learn", dies)  # after the demonstrations' checkpoint
    with pytest.raises(RuntimeError, match="went away"):
        train("rig", TrainConfig.load("rig").replace(SMALL), seed=4, out=tmp_path / "run",
              command="hil train --seed 4")
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["running"] and summary["description"] == "rig" and summary["seed"] == 4
    assert summary["command"] == "hil train --seed 4" and summary["config"]["steps"] == 4096
    checkpoint = tmp_path / "run" / "checkpoints" / "step_0_demonstrated"
    assert main(["export", "--run", str(checkpoint), "--out", str(tmp_path / "p.onnx")]) == 0
    assert (tmp_path / "p.onnx").exists()  # no --description: the run's summary names it


def test_a_training_config_with_a_key_twice_or_a_bad_range_is_refused(tmp_path: Path) -> None:
    from sim.config import ConfigError

    twice = tmp_path / "twice.yaml"
    twice.write_text("steps: 100\nsteps: 200\n")
    with pytest.raises(ConfigError, match="'steps' appears twice"):
        TrainConfig.load(twice)
    backwards = tmp_path / "backwards.yaml"
    backwards.write_text("randomization:\n  kp_scale: [1.3, 0.7]\n")
    with pytest.raises(ConfigError, match="kp_scale: need low <= high"):
        TrainConfig.load(backwards)
    with pytest.raises(ConfigError, match="steps: must be > 0"):
        TrainConfig().replace({"steps": 0})
