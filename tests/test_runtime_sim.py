"""``hil run --backend sim``: throws at the twin, what is printed, the log, bad inputs."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hil import runtime
from hil.backend import JointCommand, JointState
from hil.backends.sim import SimBackend
from hil.cli import main
from hil.loop import VirtualClock
from hil.runlog import read_log
from hil.safety import limit
from sim.observation import N_OBS
from sim.throws import Throw, write_throws
from tests.policy_fixtures import (  # noqa: F401
    linear_policy,
    nan_off_neutral_policy,
    write_linear_policy,
)
from tests.runtime_fixtures import rig_limits, run_hil


def test_named_throws_at_the_still_twin_hit_their_parts(tmp_path: Path, capsys) -> None:
    result = run_hil(["--policy", "still", "--no-realtime", "--throw", "head:left",
                      "--throw", "abdomen:front"], tmp_path / "run.log.jsonl", capsys)
    assert result.code == 0, result.message
    lines = [line for line in result.out.splitlines() if line.startswith("throw ")]
    assert lines == [
        "throw 1 at head from the left (radius 5.0 cm, 5.0 m/s): HIT head",
        "throw 2 at abdomen from the front (radius 5.0 cm, 5.0 m/s): HIT abdomen",
    ]
    summary = result.summary
    assert summary["throws"]["hit"] == 2 and summary["throws"]["undecided"] == 0
    assert summary["exit"]["torque_off"] and summary["exit"]["behaviour"] == "rest"


def test_a_throw_that_misses_is_dodged(tmp_path: Path, capsys) -> None:
    wide = tmp_path / "wide.csv"
    write_throws(wide, [Throw((3.0, 1.5, 1.0), (-5.0, 0.0, 2.0), 0.05)])
    result = run_hil(["--policy", "still", "--no-realtime", "--throws", str(wide)],
                     tmp_path / "run.log.jsonl", capsys)
    assert result.code == 0, result.message
    assert "dodged" in result.out and result.summary["throws"]["dodged"] == 1


class UptimeClock(VirtualClock):
    """The virtual clock of a machine up for four months: it sums periods onto 1e7 s."""

    def __init__(self) -> None:
        super().__init__(start=1e7)


def test_a_prepared_run_calls_its_tick_hook_every_tick(tmp_path: Path, capsys) -> None:
    prepared = runtime.prepare(runtime.RunOptions(
        policy="still", realtime=False, duration_s=0.2, log=tmp_path / "run.log.jsonl"))
    seen: list[float] = []
    outcome = prepared.run(on_tick=lambda now, decision, estimate: seen.append(now))
    assert outcome.code == 0 and outcome.message == "" and outcome.log_failed is None
    assert len(seen) == outcome.summary["ticks"] == 10
    assert read_log(outcome.log_path)[-1] == {"kind": "summary", **outcome.summary}


@pytest.mark.parametrize("clock", [VirtualClock, UptimeClock])
def test_ten_seconds_of_policy_run_without_realtime(tmp_path: Path, capsys, monkeypatch,
                                                    linear_policy: Path,  # noqa: F811
                                                    clock: type[VirtualClock]) -> None:
    monkeypatch.setattr(runtime, "VirtualClock", clock)
    result = run_hil(["--policy", str(linear_policy), "--no-realtime", "--duration", "10",
                      "--seed", "3"], tmp_path / "run.log.jsonl", capsys)
    assert result.code == 0, result.message
    ticks = result.ticks
    assert len(ticks) == result.summary["ticks"] == 500
    decided = result.summary["throws"]["dodged"] + result.summary["throws"]["hit"]
    printed = [line for line in result.out.splitlines() if line.startswith("throw ")]
    assert decided >= 3 and len(printed) == decided
    assert result.summary["overruns"] == 0
    # The log replays the run: observations, commands inside the limits, time in steps.
    obs = np.array([t["obs"] for t in ticks])
    commands = np.array([t["command"] for t in ticks])
    limits = rig_limits()
    assert obs.shape == (500, N_OBS)
    assert np.all(commands >= limits.lower) and np.all(commands <= limits.upper)
    steps = np.abs(np.diff(commands, axis=0))
    assert np.all(steps <= limits.max_velocity * 0.02 + 1e-12)
    np.testing.assert_allclose(np.diff([t["t"] for t in ticks]), 0.02, atol=1e-9)
    for before, tick in itertools.pairwise(ticks):  # the limiter, replayed
        replayed, _ = limit(np.array(before["command"]), np.array(tick["desired"]),
                            np.array(tick["q"]), 0.02, limits)
        np.testing.assert_array_equal(replayed, tick["command"])
    assert any(t["sphere"] is not None for t in ticks)
    assert result.log[0]["kind"] == "header" and result.log[0]["rate_hz"] == 50


def test_200_hz_on_the_twin(tmp_path: Path, capsys, linear_policy: Path) -> None:  # noqa: F811
    result = run_hil(["--policy", str(linear_policy), "--no-realtime", "--duration", "1",
                      "--rate", "200"], tmp_path / "run.log.jsonl", capsys)
    assert result.code == 0, result.message
    assert result.summary["ticks"] == 200
    assert "trained at 50 Hz" in result.out


def test_a_policy_going_nan_is_held_and_stops_the_run(
        tmp_path: Path, capsys, nan_off_neutral_policy: Path) -> None:  # noqa: F811
    result = run_hil(["--policy", str(nan_off_neutral_policy), "--no-realtime",
                      "--duration", "5"],
                     tmp_path / "run.log.jsonl", capsys)
    assert result.code == 3
    assert "non-finite" in result.message
    assert "safe state reached (ramped to rest, torque off)" in result.message
    ticks = result.ticks
    assert len(ticks) == 5
    assert all(all(t["non_finite"]) for t in ticks)
    first = np.array(ticks[0]["command"])
    for t in ticks:
        np.testing.assert_array_equal(t["command"], first)  # held
    assert result.summary["exit"]["torque_off"]


def test_a_missing_policy_names_the_file_and_the_fix(tmp_path: Path, capsys) -> None:
    code = main(["run", "--policy", str(tmp_path / "none.onnx"), "--no-realtime"])
    err = capsys.readouterr().err
    assert code == 2
    assert f"policy file {tmp_path / 'none.onnx'} not found" in err
    assert "hil export" in err


def test_a_policy_for_another_rig_is_refused_naming_the_field(tmp_path: Path, capsys) -> None:
    def edit(metadata: dict[str, str]) -> None:
        metadata["control_period_s"] = "0.01"

    path = write_linear_policy(tmp_path / "other.onnx", metadata_edit=edit)
    code = main(["run", "--policy", str(path), "--no-realtime"])
    err = capsys.readouterr().err
    assert code == 2 and "control_period_s" in err


@pytest.mark.parametrize("argv, needle", [
    (["--tracker", "udp://", "--throw", "head:left"], "--tracker sim"),
    (["--backend", "dynamixel", "--no-realtime"], "--no-realtime needs"),
    (["--throw", "nose:left"], "no part 'nose'"),
    (["--throw", "head:up"], "PART:SIDE"),
    (["--rate", "0"], "--rate"),
    (["--tracker", "tcp://x"], "is not a tracker"),
    (["--tracker-allow", "127.0.0.1"], "--tracker-allow and --tracker-key are for UDP"),
    (["--tracker", "udp://127.0.0.1:0", "--tracker-allow", "not-an-ip"], "not-an-ip"),
    (["--tracker-latency-ms", "-5"], "argument --tracker-latency-ms: expected a number >= 0"),
    (["--backend", "dynamixel", "--fault-timeout-ms", "-1"],
     "argument --fault-timeout-ms: expected a number >= 0"),
])
def test_bad_options_say_what_to_do(argv: list[str], needle: str, capsys) -> None:
    code = main(["run", "--policy", "still", *argv])
    assert code == 2
    assert needle in capsys.readouterr().err


def test_the_log_survives_a_kill(tmp_path: Path, linear_policy: Path) -> None:  # noqa: F811
    """Every line is flushed as written: a SIGKILL mid-run leaves a readable log."""
    log = tmp_path / "killed.log.jsonl"
    process = subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "run", "--policy", str(linear_policy),
         "--log", str(log)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = 60.0
        start = time.monotonic()
        while time.monotonic() - start < deadline:
            if log.exists() and sum(1 for _ in log.open()) > 20:
                break
            time.sleep(0.1)
        process.kill()
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    records = read_log(log)
    assert records[0]["kind"] == "header"
    ticks = [r for r in records if r["kind"] == "tick"]
    assert len(ticks) >= 15
    assert all(math.isfinite(v) for v in ticks[-1]["command"])
    json.dumps(records)  # plain data



class _SlowTwin(SimBackend):
    """The twin on a machine too slow for the rate: every write takes 30 ms."""

    def write(self, command: JointCommand) -> None:
        super().write(command)
        time.sleep(0.03)


def test_too_many_overruns_in_a_row_stop_the_run(tmp_path: Path, capsys,
                                                 linear_policy: Path) -> None:  # noqa: F811
    result = run_hil(["--policy", str(linear_policy), "--duration", "20", "--on-exit", "off"],
                     tmp_path / "run.log.jsonl", capsys, backend=_SlowTwin("rig", 0.02))
    assert result.code == 3
    assert "26 ticks in a row missed their 20.0 ms deadline" in result.message
    assert result.summary["overruns"] == 26 and result.summary["exit"]["torque_off"]
    assert [t["overrun"] for t in result.ticks] == [1] * 26


def test_a_joint_outside_its_limits_refuses_to_enable(tmp_path: Path, capsys) -> None:
    start = np.zeros(12)
    start[1] = rig_limits().upper[1] + np.radians(8)  # left_knee, beyond the 5 deg tolerance
    backend = SimBackend("rig", 0.02, start_q=start)
    result = run_hil(["--policy", "still"], tmp_path / "run.log.jsonl", capsys, backend)
    assert result.code == 2
    assert "refusing to enable" in result.message and "'left_knee'" in result.message
    assert not backend.enabled and result.summary["ticks"] == 0



class _LeaningTwin(SimBackend):
    """The twin as a miscalibrated rig would report it once running: the left ankle reads
    17 deg more (after the start-up ramp's few ticks)."""

    def read(self) -> JointState:
        state = super().read()
        positions = state.positions.copy()
        if self.steps >= 3:
            positions[0] += np.radians(17)  # left_ankle_pitch: leaning forward over the toes
        return JointState(positions, state.velocities, state.faults, state.timestamp_ns)


def test_a_centre_of_mass_outside_the_support_polygon_is_reported(tmp_path: Path,
                                                                  capsys) -> None:
    result = run_hil(["--policy", "still", "--no-realtime", "--duration", "0.2",
                      "--on-exit", "off"], tmp_path / "run.log.jsonl", capsys,
                     _LeaningTwin("rig", 0.02))
    assert result.code == 0, result.message
    off = [t["obs"][10] < 0 for t in result.ticks]  # com_margin, as the policy saw it
    assert sum(off) >= 5 and result.summary["off_balance_ticks"] == sum(off)
    assert result.summary["first_off_balance_s"] == result.ticks[off.index(True)]["t"]
    assert [r["name"] for r in result.log if r["kind"] == "event"] == ["ramp", "off_balance"]
    assert f"outside the support polygon in {sum(off)} ticks" in result.out
    # The lean arrives as a drop of the margin: the balance guard holds the last command
    # on that tick, and the log and the summary say so.
    guarded = [t["guarded"] for t in result.ticks]
    assert 1 <= sum(guarded) == result.summary["guarded_ticks"]
    assert guarded.index(1) == off.index(True)
    assert (f"balance guard: held the body where its centre of mass headed out of the feet "
            f"in {sum(guarded)} ticks") in result.out


def test_a_file_that_is_not_onnx_is_refused(tmp_path: Path, capsys) -> None:
    garbage = tmp_path / "rig.onnx"
    garbage.write_bytes(b"\x00PK\x03\x04 not a model" * 10)
    assert main(["run", "--policy", str(garbage), "--no-realtime"]) == 2
    assert f"{garbage}: not a readable ONNX policy" in capsys.readouterr().err
