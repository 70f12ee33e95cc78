"""The runtime config file of ``hil run``: shipped defaults, a lab's own values, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hil.backends.dynamixel import DynamixelBackend
from hil.cli import build_parser, main
from hil.commands.run import options
from hil.emulator.chain import EmulatedChain
from hil.emulator.serial_port import EmulatedPortHandler
from hil.run_config import DEFAULT_RUN_CONFIG, RunConfig, load_run_config
from hil.runtime import prepare
from sim.description import load_description
from tests.dynamixel_fixtures import rig_firmware


def test_the_shipped_file_says_exactly_the_defaults() -> None:
    config, desc = load_run_config(DEFAULT_RUN_CONFIG)
    assert config == RunConfig() and desc.name == "rig"


def _header(log: Path) -> dict:
    return json.loads(log.read_text().splitlines()[0])


def test_a_config_file_sets_the_run_and_flags_override_it(tmp_path: Path) -> None:
    path = tmp_path / "stiff_rig.yaml"
    path.write_text("safety: {velocity_scale: 0.5}\nloop: {rate_hz: 25}\n"
                    "exit: {behaviour: 'off'}\n")
    log = tmp_path / "run.log.jsonl"
    assert main(["run", "--no-realtime", "--duration", "3", "--throw", "head:left",
                 "--run-config", str(path), "--log", str(log)]) == 0
    header = _header(log)
    assert header["rate_hz"] == 25 and header["on_exit"] == "off"
    assert header["config"]["safety"]["velocity_scale"] == 0.5
    assert header["config"]["estimator"] == RunConfig().estimator.__dict__
    ticks = [json.loads(line) for line in log.read_text().splitlines()
             if '"kind": "tick"' in line]
    steps = np.abs(np.diff([t["command"] for t in ticks], axis=0))
    bound = 0.5 * load_description("rig").max_speed / 25
    assert steps.max() > 0.9 * bound.min() and np.all(steps <= bound + 1e-9)
    log2 = tmp_path / "run2.log.jsonl"
    assert main(["run", "--no-realtime", "--duration", "0.2", "--rate", "50", "--on-exit",
                 "hold", "--run-config", str(path), "--log", str(log2)]) == 0
    assert _header(log2)["rate_hz"] == 50 and _header(log2)["config"]["exit"]["behaviour"] \
        == "hold"


@pytest.mark.parametrize(("text", "message"), [
    ("safety: {velocity_scal: 0.5}\n", "bad.yaml: safety.velocity_scal: unknown field; use "
     "one of soft_margin, velocity_scale"),
    ("loop: {rate_hz: fast}\n", "bad.yaml: loop.rate_hz: expected a number, got 'fast'"),
    ("loop: {rate_hz: 5000}\n", "bad.yaml: loop: --rate 5000.0: give a rate in (0, 1000] Hz"),
    ("exit: {behaviour: limp}\n", "bad.yaml: exit.behaviour: 'limp' is not one of hold, rest"),
    ("exit: {rest_pose: [0, 0]}\n", "bad.yaml: exit.rest_pose: 2 angles for the 12 joints"),
    ("exit: {rest_pose: [3, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]}\n",
     "bad.yaml: exit.rest_pose: outside the soft limits for left_ankle_pitch"),
    ("description: nothere.yaml\n", "bad.yaml: description: "),
    ("tracker: {dropout: 1.5}\n", "bad.yaml: tracker: tracker imperfections"),
    ("dynamixel: {fault_timeout_s: -0.01}\n",
     "bad.yaml: dynamixel: fault_timeout_s -0.01: give a time >= 0 s"),
    ("dynamixel: {fault_timeout_s: .inf}\n",
     "bad.yaml: dynamixel.fault_timeout_s: expected a finite number"),
    ("seed: 3\n", "bad.yaml: seed: unknown field; use one of description, safety"),
    ("loop: {rate_hz: 50}\nloop: {rate_hz: 25}\n", "key 'loop' appears twice (lines 1 and 2)"),
])
def test_a_bad_config_is_one_line_naming_file_and_field(
        text: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["run", "--no-realtime", "--run-config", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_the_fault_timeout_is_the_configs_and_the_flag_overrides_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    chain = EmulatedChain.from_config(rig_firmware())
    monkeypatch.setattr("hil.runtime.PortHandler", lambda name: EmulatedPortHandler(chain))
    path = tmp_path / "slow_bus.yaml"
    path.write_text("dynamixel: {fault_timeout_s: 0.08}\n")
    log = tmp_path / "run.log.jsonl"
    for flags, timeout in (([], 0.08), (["--fault-timeout-ms", "120"], 0.12)):
        args = build_parser().parse_args(
            ["run", "--backend", "dynamixel", "--policy", "still", "--duration", "0.2",
             "--run-config", str(path), "--log", str(log), *flags])
        prepared = prepare(options(args))
        assert isinstance(prepared.backend, DynamixelBackend)
        assert prepared.backend.fault_timeout_s == timeout
        outcome = prepared.run()
        assert outcome.code == 0, outcome.message
        assert _header(log)["config"]["dynamixel"] == {"fault_timeout_s": timeout}
