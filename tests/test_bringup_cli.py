"""``hil calibrate``, ``hil jog`` and ``hil run`` as a user runs them, a scripted user at the
prompts. The commands open their port by name; here the name opens the SDK's own
``PortHandler`` on the in-process emulator (``EmulatedPortHandler``), so that a loaded
machine cannot starve a pseudo-terminal's server thread into timeouts; and their bus file
sets the longest Bus Watchdog (2.54 s, not 100 ms), so that a test process stalled by
others' load does not trip it between two transfers."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from hil.cli import main
from hil.dynamixel.config import FirmwareConfig, load_firmware_config
from hil.emulator.chain import EmulatedChain
from hil.emulator.mounting import Mounting, uncalibrate
from hil.emulator.serial_port import EmulatedPortHandler
from tests.test_calibration import copied_config


@pytest.fixture
def config(tmp_path: Path) -> FirmwareConfig:
    copied_config(tmp_path)
    bus = tmp_path / "bus.yaml"
    bus.write_text(bus.read_text().replace("bus_watchdog_ms: 100\n", "bus_watchdog_ms: 2540\n"))
    loaded = load_firmware_config(bus)
    assert loaded.bus.bus_watchdog_ms == 2540
    return loaded


def serve_in_process(monkeypatch: pytest.MonkeyPatch, chain: EmulatedChain) -> str:
    """Make the commands' ``PortHandler(name)`` open ``chain``; return the name to pass."""
    for module in ("hil.commands.bringup", "hil.runtime"):
        monkeypatch.setattr(f"{module}.PortHandler", lambda name: EmulatedPortHandler(chain))
    return "emulated"


@pytest.fixture
def uncalibrated_rig(config: FirmwareConfig, monkeypatch: pytest.MonkeyPatch
                     ) -> tuple[str, EmulatedChain, list[Mounting]]:
    chain = EmulatedChain.from_config(config)
    mountings = uncalibrate(chain.servos, seed=11)
    return serve_in_process(monkeypatch, chain), chain, mountings


class ScriptedUser:
    """Answers ``hil calibrate``'s prompts, moving the emulated joints as asked."""

    def __init__(self, chain: EmulatedChain, config: FirmwareConfig, confirm: str = "y",
                 quit_at: str | None = None) -> None:
        self.chain, self.desc = chain, config.description
        self.confirm, self.quit_at = confirm, quit_at
        self.prompts: list[str] = []

    def __call__(self, prompt: str = "") -> str:
        self.prompts.append(prompt)
        if self.quit_at is not None and self.quit_at in prompt:
            return "q"
        q = np.zeros(len(self.desc.joints))
        held = re.search(r"(\w+) \(id \d+\): hold it at its (lower|upper) end", prompt)
        if held:
            index = self.desc.joint_names.index(held[1])
            joint = self.desc.joints[index]
            q[index] = joint.lower if held[2] == "lower" else joint.upper
        if "Write Drive Mode" in prompt:
            return self.confirm
        self.chain.motion.positions[:] = q  # type: ignore[attr-defined]
        return ""


def test_calibrate_check_and_run_from_an_uncalibrated_rig(
    uncalibrated_rig: tuple[str, EmulatedChain, list[Mounting]], config: FirmwareConfig,
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    path, chain, mountings = uncalibrated_rig
    user = ScriptedUser(chain, config)
    monkeypatch.setattr("builtins.input", user)
    assert main(["calibrate", "--port", path, "--config", str(config.source)]) == 0
    out = capsys.readouterr().out
    assert "calibrated 12 servos" in out and "+++ rig_servos.yaml (calibrated)" in out
    assert len(user.prompts) == 1 + 24 + 1 + 1
    saved = load_firmware_config(config.source)
    assert [s.mounting for s in EmulatedChain.from_config(saved).servos] == mountings
    # Calibrate, check, run: the policy now drives the rig the guide built.
    assert main(["config", "check", str(config.source)]) == 0
    log = config.source.parent / "run.log.jsonl"
    assert main(["run", "--backend", "dynamixel", "--port", path, "--config",
                 str(config.source), "--duration", "1", "--log", str(log)]) == 0
    assert not any(s.torque_enabled for s in chain.servos)


@pytest.mark.parametrize(("quit_at", "confirm"), [("left_knee (id 2)", "y"), (None, "n")])
def test_calibrate_stopped_or_declined_writes_nothing(
    uncalibrated_rig: tuple[str, EmulatedChain, list[Mounting]], config: FirmwareConfig,
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
    quit_at: str | None, confirm: str,
) -> None:
    path, chain, _ = uncalibrated_rig
    before = config.servo_file.read_text()
    eeprom = [bytes(s.memory[:64]) for s in chain.servos]
    monkeypatch.setattr("builtins.input", ScriptedUser(chain, config, confirm, quit_at))
    assert main(["calibrate", "--port", path, "--config", str(config.source)]) == 1
    assert "nothing was written" in capsys.readouterr().err
    assert config.servo_file.read_text() == before
    assert [bytes(s.memory[:64]) for s in chain.servos] == eeprom


@pytest.fixture
def calibrated_rig(config: FirmwareConfig, monkeypatch: pytest.MonkeyPatch
                   ) -> tuple[str, EmulatedChain]:
    chain = EmulatedChain.from_config(config)
    return serve_in_process(monkeypatch, chain), chain


def test_jog_to_moves_one_joint_and_stops_at_the_soft_limit(
    calibrated_rig: tuple[str, EmulatedChain], config: FirmwareConfig,
    capsys: pytest.CaptureFixture[str],
) -> None:
    path, chain = calibrated_rig
    assert main(["jog", "--port", path, "--config", str(config.source), "--joint", "neck_roll",
                 "--to", "90"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "neck_roll: 90 deg is outside the soft limits; going to 28.00 deg"
    status = r"target +28\.00 +command +28\.00 +present +2[78]\.\d\d deg +\d+\.\d %load +30 C$"
    assert re.search(status, out[-1])
    assert abs(np.degrees(chain.servos[11].present_rad) - 28) < 0.5
    assert all(abs(s.present_rad) < 1e-3 for s in chain.servos[:11])
    assert not any(s.torque_enabled for s in chain.servos)  # --on-exit off


def test_jog_refuses_half_an_order(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["jog", "--port", "/dev/null", "--joint", "neck_roll"]) == 2
    assert "give both --joint NAME and --to DEG" in capsys.readouterr().err
